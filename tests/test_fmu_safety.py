"""FMUs that must not hurt simwire: hostile archives, crashing and hanging FMUs.

- ``validate-fmu`` runs the importer's own archive checks, so it refuses what ``simwire
  run`` refuses, in the same words, and never shows a traceback.
- An isolated FMU (``isolate: true``, ``--isolate-fmus``) runs in a worker process: a
  segmentation fault in ``doStep`` is an FMUError naming the FMU, the function, the time and
  the signal, with the results so far kept; a hang is ended by Ctrl-C, SIGTERM or a
  timeout; the extraction folder is removed in every case.  Isolated results equal the
  in-process ones to the last bit.

The faulty FMUs are the lag of tests/fmu_fixtures.py compiled to crash or hang at
``fail_time``; the expected values are the lag's closed form ``1 - exp(-t)`` for u = 1.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.errors import BlockRuntimeError, DiagramError, FMUError, SimulationInterrupted

from conftest import REPO, compile_spec, leftovers, run_spec, wait_for, write_diagram
from fmu_fixtures import calls, fmu_log, fmus, model_description_2  # noqa: F401 - fixtures

H = 0.01
WIRED = ["u.out -> lag.u", "lag.y -> rec.y"]


def _spec(path, stop=1.0, **lag):
    return {"name": "safety", "time": {"stop": stop, "step": H},
            "blocks": {"lag": {"type": "fmu", "path": str(path), **lag},
                       "u": {"type": "source.constant", "value": 1.0}, "rec": {"type": "sink.recorder"}},
            "connect": list(WIRED)}


def _cli(tmp_path, spec, *extra, log=None, wait=True):
    """``simwire run`` in a subprocess whose TMPDIR is private: ``(proc, out, tmpdir)``;
    with ``wait``, run to the end (``proc.err`` is its stderr)."""
    tmpdir = tmp_path / "proc_tmp"
    tmpdir.mkdir(exist_ok=True)
    out = tmp_path / "out"
    env = dict(os.environ, TMPDIR=str(tmpdir))
    if log is not None:
        env["SIMWIRE_TEST_FMU_LOG"] = str(log)
    proc = subprocess.Popen([sys.executable, "-m", "simwire.cli", "run", str(write_diagram(tmp_path, spec)),
                             "-o", str(out), "-q", *extra], cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if wait:
        _out, proc.err = proc.communicate(timeout=120)
    return proc, out, tmpdir




def _fault_pid(log: Path, event: str) -> int:
    """The pid the faulty FMU logged when it crashed or began to hang."""
    lines = [rest for name, rest in calls(log) if name == event]
    assert len(lines) == 1, calls(log)
    return int(lines[0].split()[-1])


def _gone(pid: int) -> bool:
    """No such process any more (a zombie waiting to be reaped counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def _assert_gone(pid: int, timeout: float = 10.0) -> None:
    """The worker that ran the faulty FMU ends within ``timeout`` (killed here if not, so
    that a failing test leaves no hung process behind)."""
    try:
        wait_for(lambda: _gone(pid), f"worker {pid} to go", timeout)
    finally:
        if not _gone(pid):
            os.kill(pid, signal.SIGKILL)


def _rows_kept(out: Path, t_last: float) -> None:
    """results.csv holds t = 0 ... t_last with the lag's closed form for u = 1."""
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    n = int(round(t_last / H)) + 1
    np.testing.assert_allclose(table[:, 0], np.arange(n) * H, rtol=0, atol=1e-12)
    np.testing.assert_allclose(table[:, 1], 1 - np.exp(-table[:, 0]), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- validate-fmu
def _zip_bomb(folder: Path) -> Path:
    """A member of 4 MiB of zeros (packs to a few KiB) listed as 3 GiB: over the 2 GiB
    limit by its declared size, without writing gigabytes."""
    path = folder / "bomb.fmu"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", model_description_2())
        zf.writestr("resources/zeros.bin", bytes(4 * 2**20))
        zf.infolist()[-1].file_size = 3 * 2**30  # what the table of contents will say
    assert path.stat().st_size < 100_000
    return path


def _understated(folder: Path) -> Path:
    """A lag whose resource member unpacks to 4 MiB but declares 1 KiB (a bomb that lies)."""
    path = folder / "understated.fmu"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", model_description_2())
        zf.writestr("resources/zeros.bin", bytes(4 * 2**20))
        zf.infolist()[-1].file_size = 1024
    return path


def _importer_message(tmp_path, path, capsys) -> str:
    from simwire.cli import main
    assert main(["check", str(write_diagram(tmp_path, _spec(path)))]) == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("kind, words", [
    ("dotdot", "is refused as unsafe: member 'resources/../../evil.txt' points outside the archive"),
    ("absolute", "is refused as unsafe: member '/tmp/simwire_evil_absolute.txt' has an absolute path"),
    ("symlink", "is refused as unsafe: member 'resources/link' is a symbolic link"),
    ("bomb", "would unpack to 3.0 GiB, more than the 2 GiB accepted")])
def test_validate_fmu_refuses_what_the_importer_refuses_in_its_words(tmp_path, fmus, capsys, kind, words):
    from simwire.cli import main
    path = _zip_bomb(tmp_path) if kind == "bomb" else fmus.malicious(kind)
    assert main(["validate-fmu", str(path)]) == 1
    captured = capsys.readouterr()
    line = f"{path}: FMU '{path.name}' {words}"
    assert captured.out.splitlines()[0].startswith(line)
    assert "no problems found" not in captured.out and "Traceback" not in captured.out + captured.err
    problem = captured.out.splitlines()[0][len(f"{path}: "):]
    assert problem in _importer_message(tmp_path, path, capsys)  # the same check, the same words


def test_validate_fmu_tests_checksums_as_extraction_does(tmp_path, fmus, capsys, private_tmp):
    from simwire.cli import main
    good = fmus.lag(2).read_bytes()
    damaged = bytearray(good)
    middle = len(damaged) // 3  # inside the compressed library
    damaged[middle:middle + 16] = bytes(16)
    cases = {tmp_path / "damaged.fmu": "binaries/", _understated(tmp_path): "resources/zeros.bin"}
    (tmp_path / "damaged.fmu").write_bytes(bytes(damaged))
    for path, member in cases.items():
        assert main(["validate-fmu", str(path)]) == 1
        out = capsys.readouterr().out
        assert f"{path}: FMU '{path.name}' is damaged: member '{member}" in out
        assert "Bad CRC-32" in out or "Error -3" in out
    # the importer reads the same members when a run starts: an FMUError, nothing left behind
    path = tmp_path / "damaged.fmu"
    with pytest.raises(FMUError, match=r"extract\(\).*cannot extract the archive: is damaged: member "
                                       r"'binaries/"):
        run_spec(tmp_path, _spec(path))
    assert not leftovers(private_tmp)


def test_validate_fmu_on_files_that_are_no_zip_archive(tmp_path, fmus):
    """Not a zip, or cut short: bad input (exit 2), one line, no traceback; the Python
    validator names the importer's problem."""
    from simwire.fmus.export import validate
    text = tmp_path / "text.fmu"
    text.write_text("not a zip archive at all")
    cut = tmp_path / "cut.fmu"
    data = fmus.lag(2).read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    for path, words in ((text, "not a zip archive"), (cut, "a damaged or truncated zip archive")):
        run = subprocess.run([sys.executable, "-m", "simwire.cli", "validate-fmu", str(path)], cwd=REPO,
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 2, run.stderr
        assert "is not an FMU" in run.stderr and "Traceback" not in run.stderr
        assert validate(path) == [f"FMU '{path.name}' is not an FMU: {words}" + (
            " (its table of contents cannot be read)" if path is cut else "")]


def test_validate_fmu_passes_a_sound_fmu(fmus, capsys):
    from fmpy.validation import validate_fmu
    from simwire.cli import main
    path = fmus.lag(3)
    assert validate_fmu(str(path)) == []  # fmpy itself finds nothing: so neither may we
    assert main(["validate-fmu", str(path)]) == 0
    assert capsys.readouterr().out.strip() == f"{path}: no problems found"


# ----------------------------------------------------------------------------- isolated = in process
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("deps", [True, False], ids=["feedthrough", "no-feedthrough"])
def test_an_isolated_run_equals_the_in_process_run_to_the_last_bit(tmp_path, fmus, fmu_log, version, deps):
    spec = _spec(fmus.lag(version, deps=deps), start={"T": 0.3}, step_multiple=2)
    spec["blocks"]["u"] = {"type": "source.ramp", "slope": 2.0}
    spec["blocks"]["h"] = {"type": "source.step", "time": 0.4}
    spec["connect"] += ["h.out -> lag.hold", "lag.yd -> rec.yd", "lag.steps -> rec.steps"]
    spec["connect"] += ["lag.yv -> rec.yv"] if version == 3 else []
    batch = Batch(size=2, values={"lag.start.K": [1.5, -2.0]})
    here = run_spec(tmp_path, spec, batch=batch)
    spec["blocks"]["lag"]["isolate"] = True
    there = run_spec(tmp_path, spec, batch=batch)
    assert here.names == there.names and len(here.time) == 101
    for name in here.names:
        np.testing.assert_array_equal(there.signal(name), here.signal(name), err_msg=name)
    assert np.ptp(here.signal("rec.y")) > 0.1  # the run did something worth comparing
    assert sorted(calls(fmu_log)) == sorted([("instantiate", "lag[0]"), ("instantiate", "lag[1]"),
                                             ("free", "lag[0]"), ("free", "lag[1]")] * 2)


@pytest.mark.parametrize("version", [2, 3])
def test_an_fmu_error_in_a_worker_reads_as_in_process(tmp_path, fmus, fmu_log, private_tmp, version):
    spec = _spec(fmus.lag(version), start={"fail_time": 0.5})
    errors = []
    for isolate in (False, True):
        spec["blocks"]["lag"]["isolate"] = isolate
        with pytest.raises(FMUError) as err:
            run_spec(tmp_path, spec, out_dir=tmp_path / f"o{isolate}")
        errors.append(err.value)
        _rows_kept(tmp_path / f"o{isolate}", 0.5)
    here, there = errors
    assert str(there) == str(here)
    assert (there.fmu, there.function, there.time) == (here.fmu, here.function, here.time)
    assert (here.function, here.time) == (f"fmi{version}DoStep", pytest.approx(0.5))
    assert "the FMU logged: [error] simulated failure at t = 0.5" in str(there)
    assert calls(fmu_log) == [("instantiate", "lag"), ("free", "lag")] * 2
    assert not leftovers(private_tmp)


# ----------------------------------------------------------------------------- crashes
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("how", ["parameter", "flag"])
def test_a_segfault_in_an_isolated_fmu_fails_the_run_and_keeps_its_results(tmp_path, fmus, version, how):
    log = tmp_path / "fmu.log"
    spec = _spec(fmus.faulty(version, "segfault"), start={"fail_time": 0.5},
                 **({"isolate": True} if how == "parameter" else {}))
    proc, out, tmpdir = _cli(tmp_path, spec, *(["--isolate-fmus"] if how == "flag" else []), log=log)
    err = proc.err
    assert proc.returncode == 1, err
    assert f"FMU 'lag{version}_segfault.fmu', fmi{version}DoStep(), t = 0.5 s: the FMU crashed: " \
           f"its worker process was killed by signal 11 (SIGSEGV) (block 'lag', instance 'lag')" in err
    assert "Traceback" not in err
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "failed" and "SIGSEGV" in meta["reason"] and meta["steps_done"] == 50
    _rows_kept(out, 0.5)
    _assert_gone(_fault_pid(log, "crash"))
    assert not list(tmpdir.iterdir())


def test_the_crashing_batch_member_is_named(tmp_path, fmus, fmu_log, private_tmp):
    spec = _spec(fmus.faulty(3, "segfault"), isolate=True)
    batch = Batch(size=3, values={"lag.start.fail_time": [-1, 0.3, -1]})
    with pytest.raises(FMUError) as err:
        run_spec(tmp_path, spec, batch=batch)
    exc = err.value
    assert (exc.function, exc.time, exc.signal) == ("fmi3DoStep", pytest.approx(0.3), "SIGSEGV")
    assert "(block 'lag', instance 'lag[1]')" in str(exc)
    kept = exc.result.signal("rec.y")
    assert kept.shape == (31, 3, 1)  # t = 0 ... 0.3 for every member
    np.testing.assert_allclose(kept[:, :, 0], np.repeat(1 - np.exp(-exc.result.time[:, None]), 3, axis=1),
                               rtol=0, atol=1e-12)
    assert [rest for e, rest in calls(fmu_log) if e == "crash"][0].startswith("lag[1] ")
    assert not leftovers(private_tmp)


def test_a_segfault_in_process_still_ends_simwire(tmp_path, fmus):
    """Without isolation the crash takes the process with it: what ``isolate`` is for."""
    proc, out, _tmpdir = _cli(tmp_path, _spec(fmus.faulty(2, "segfault"), start={"fail_time": 0.5}))
    assert proc.returncode == -signal.SIGSEGV
    assert not (out / "meta.json").exists()


# ----------------------------------------------------------------------------- hangs
@pytest.mark.parametrize("signum, code, status", [(signal.SIGINT, 130, "interrupted"),
                                                  (signal.SIGTERM, 143, "terminated")])
def test_a_hanging_isolated_fmu_is_interrupted_with_results_kept(tmp_path, fmus, signum, code, status):
    log = tmp_path / "fmu.log"
    spec = _spec(fmus.faulty(2, "hang"), start={"fail_time": 0.5}, isolate=True)
    proc, out, tmpdir = _cli(tmp_path, spec, log=log, wait=False)
    try:
        wait_for(lambda: any(e == "hang" for e, _ in calls(log)), "the FMU to hang")
        proc.send_signal(signum)
        _stdout, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in err and "results up to then were kept" in err
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == status and meta["t_end"] == pytest.approx(0.5)
    _rows_kept(out, 0.5)
    _assert_gone(_fault_pid(log, "hang"))
    assert not list(tmpdir.iterdir())


def test_a_hanging_fmu_times_out(tmp_path, fmus, fmu_log, private_tmp):
    spec = _spec(fmus.faulty(3, "hang"), start={"fail_time": 0.3}, isolate={"timeout": 0.5})
    started = time.monotonic()
    with pytest.raises(FMUError) as err:
        run_spec(tmp_path, spec, out_dir=tmp_path / "o")
    exc = err.value
    assert (exc.fmu, exc.function, exc.time) == ("lag3_hang.fmu", "fmi3DoStep", pytest.approx(0.3))
    assert "did not return within 0.5 s (isolate: {timeout: 0.5}); its worker process was killed" in str(exc)
    assert time.monotonic() - started < 60
    _rows_kept(tmp_path / "o", 0.3)
    _assert_gone(_fault_pid(fmu_log, "hang"), 0)
    assert not leftovers(private_tmp)


def test_a_killed_parent_leaves_neither_worker_nor_folder(tmp_path, fmus):
    """SIGKILL gives simwire no chance to clean up: the worker notices and does it."""
    log = tmp_path / "fmu.log"
    proc, _out, tmpdir = _cli(tmp_path, _spec(fmus.faulty(2, "hang"), start={"fail_time": 0.2},
                                              isolate=True), log=log, wait=False)
    try:
        wait_for(lambda: any(e == "hang" for e, _ in calls(log)), "the FMU to hang")
        assert list(tmpdir.iterdir())  # extracted while running
        proc.kill()
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    _assert_gone(_fault_pid(log, "hang"))
    wait_for(lambda: not list(tmpdir.iterdir()), "the folder to be removed", 10)


# ----------------------------------------------------------------------------- cleanup
@pytest.mark.parametrize("how", ["other block fails", "ctrl-c"])
def test_an_isolated_fmu_is_freed_and_its_folder_removed(tmp_path, fmus, fmu_log, private_tmp, how):
    import conftest  # noqa: F401 - registers test.fault
    from test_fmu_import import _InterruptAt  # noqa: F401 - registers test.interrupt_at
    spec = _spec(fmus.lag(2), isolate=True)
    spec["blocks"]["f"] = {"type": "test.fault" if how == "other block fails" else "test.interrupt_at",
                           "time": 0.3}
    spec["connect"] = ["u.out -> lag.u", "lag.y -> f.in", "f.out -> rec.y"]
    expected = BlockRuntimeError if how == "other block fails" else SimulationInterrupted
    with pytest.raises(expected):
        run_spec(tmp_path, spec, batch=Batch(size=2, values={"u.value": [1.0, 2.0]}))
    assert sorted(calls(fmu_log)) == [("free", "lag[0]"), ("free", "lag[1]"),
                                      ("instantiate", "lag[0]"), ("instantiate", "lag[1]")]
    assert not leftovers(private_tmp)


_NEVER_STOPPED = """
import sys
from simwire.compiler import compile
from simwire.diagram import load_diagram
model = compile(load_diagram(sys.argv[1]))
lag = model.graph.blocks["lag"]
lag.start(0.0, 0.01, 1, lag.p)
print(lag._session.folder)
"""


@pytest.mark.parametrize("isolate", [False, True], ids=["in-process", "isolated"])
def test_a_started_fmu_never_stopped_is_cleaned_up_at_exit(tmp_path, fmus, isolate):
    tmpdir = tmp_path / "proc_tmp"
    tmpdir.mkdir()
    path = write_diagram(tmp_path, _spec(fmus.lag(2), isolate=isolate))
    run = subprocess.run([sys.executable, "-c", _NEVER_STOPPED, str(path)], cwd=REPO, capture_output=True,
                         text=True, timeout=120, env=dict(os.environ, TMPDIR=str(tmpdir)))
    assert run.returncode == 0, run.stderr
    folder = Path(run.stdout.strip())
    assert folder.parent == tmpdir  # it was extracted there ...
    wait_for(lambda: not list(tmpdir.iterdir()), "the folder to be removed", 10)  # ... and is gone


@pytest.mark.parametrize("value, words", [
    (3, "expected true, false or {timeout: SECONDS}, got 3"),
    ({"timeot": 1}, "expected true, false or {timeout: SECONDS}"),
    ({"timeout": -1}, "timeout must be a positive number of seconds, got -1"),
    ({"timeout": "abc"}, "timeout must be a positive number of seconds")])
def test_bad_isolate_values_are_diagram_errors(tmp_path, fmus, value, words):
    with pytest.raises(DiagramError, match=r"block 'lag': parameter 'isolate': " + re.escape(words)):
        compile_spec(tmp_path, _spec(fmus.lag(2), isolate=value))

"""A fresh clone without Winter's gait data: what make and pytest do, and which data path they use.

The Makefile targets run against a stand-in virtual environment whose ``python`` and
``simwire`` only log their arguments and environment (and create the ``-o`` file), so the
tests see exactly what ``make`` runs, with which ``SIMWIRE_DATA_PATH``, in a second.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import FMU_EXPORTS, GAIT_FILE, REPO

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="GNU make is not installed")

STAND_IN = """\
#!/bin/sh
printf '%s\\t%s\\t%s\\n' "$(basename "$0") $*" "${SIMWIRE_DATA_PATH-<unset>}" "${SIMWIRE_TEST_FMUS-}" >> LOG
while [ $# -gt 0 ]; do
  if [ "$1" = "-o" ] && [ "$(basename "$0")" = simwire ]; then touch "$2"; fi
  shift
done
"""


@pytest.fixture
def setup(tmp_path):
    """Folders: a stand-in venv, an empty DATA, a data folder, a custom folder, the FMU folder."""
    venv, log = tmp_path / "venv", tmp_path / "log.tsv"
    (venv / "bin").mkdir(parents=True)
    for tool in ("python", "simwire"):
        script = venv / "bin" / tool
        script.write_text(STAND_IN.replace("LOG", shlex.quote(str(log))))
        script.chmod(0o755)
    for stamp in (".installed-run", ".installed-test"):   # "installed": newer than pyproject.toml
        (venv / stamp).touch()
    folders = {name: tmp_path / name for name in ("nodata", "gait", "custom")}
    for folder in folders.values():
        folder.mkdir()
    (folders["gait"] / GAIT_FILE).write_text("frame,time_s\n1,0\n2,0.014\n")
    return {"venv": venv, "log": log, "fmus": tmp_path / "build", **folders}


def make(setup, target, data_path, data="nodata", dry=False):
    """Run ``make target`` with SIMWIRE_DATA_PATH exported; (stdout lines, logged calls)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SIMWIRE_", "MAKE"))}
    if data_path is not None:
        env["SIMWIRE_DATA_PATH"] = str(data_path)
    setup["log"].unlink(missing_ok=True)
    args = ["make", "--no-print-directory", "-C", str(REPO), *(["-n"] if dry else []), target,
            f"VENV={setup['venv']}", f"FMU_DIR={setup['fmus']}", f"DATA={setup[data]}"]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    calls = setup["log"].read_text().splitlines() if setup["log"].exists() else []
    return proc.stdout.splitlines(), [line.split("\t") for line in calls]


def skip_lines(lines):
    return [line for line in lines if line.startswith("skipping")]


def exported(calls):
    """The FMU names the stand-in simwire was asked to export."""
    return [Path(c[0].split(" -o ")[1]).stem for c in calls if c[0].startswith("simwire export-fmu")]


def test_fmus_without_data_build_the_rest_and_skip_knee_in_one_line(setup):
    lines, calls = make(setup, "fmus", setup["custom"])
    assert sorted(exported(calls)) == ["exo_m1", "exo_m2", "exo_m3", "motor"]
    [line] = skip_lines(lines)
    assert "knee_pd.fmu" in line and GAIT_FILE in line and "README.md" in line
    assert f"DATA={setup['nodata']}" in line and f"SIMWIRE_DATA_PATH={setup['custom']}" in line
    # the user's exported path reaches every command unchanged (not overwritten, not dropped)
    assert {c[1] for c in calls} == {str(setup["custom"])}


def test_fmus_are_not_rebuilt_and_the_skip_does_not_fail(setup):
    make(setup, "fmus", setup["custom"])
    lines, calls = make(setup, "fmus", setup["custom"])
    assert calls == [] and len(skip_lines(lines)) == 1


def test_knee_fmu_is_built_from_an_exported_data_path(setup):
    lines, calls = make(setup, "fmus", f"{setup['custom']}:{setup['gait']}")
    assert "knee_pd" in exported(calls) and skip_lines(lines) == []
    assert {c[1] for c in calls} == {f"{setup['custom']}:{setup['gait']}"}


def test_data_folder_goes_in_front_of_the_exported_path(setup):
    _lines, calls = make(setup, "fmus", setup["custom"], data="gait")
    assert "knee_pd" in exported(calls)
    assert {c[1] for c in calls} == {f"{setup['gait']}:{setup['custom']}"}


def test_reproduce_without_data_runs_bldc_and_exo_and_skips_knee(setup):
    lines, calls = make(setup, "reproduce", setup["custom"])
    assert [c[0].split()[2] for c in calls] == ["benchmarks.reproduce_bldc", "benchmarks.reproduce_exo"]
    [line] = skip_lines(lines)
    assert line.startswith("skipping the knee reproduction") and GAIT_FILE in line
    lines, calls = make(setup, "reproduce", setup["gait"])
    assert [c[0].split()[2] for c in calls][0] == "benchmarks.reproduce_knee" and skip_lines(lines) == []
    assert {c[1] for c in calls} == {str(setup["gait"])}


def test_make_test_builds_fmus_then_runs_pytest_with_the_data_path(setup):
    _lines, calls = make(setup, "test", setup["custom"])
    assert calls[-1][0] == "python -m pytest -q" and len(calls) == 5      # 4 FMUs, then pytest
    assert calls[-1][1] == str(setup["custom"]) and calls[-1][2] == str(setup["fmus"])


def test_unset_data_path_stays_empty(setup):
    lines, calls = make(setup, "fmus", None)
    assert {c[1] for c in calls} == {""} and "SIMWIRE_DATA_PATH=(unset)" in skip_lines(lines)[0]


def test_conftest_builds_fmus_with_the_makefile_commands(setup):
    lines, _calls = make(setup, "fmus", setup["gait"], dry=True)
    made = {}
    for line in lines:
        words = shlex.split(line)
        if words[:2] == [f"{setup['venv']}/bin/simwire", "export-fmu"]:
            made[Path(words[-1]).stem] = tuple(words[2:-2])
    assert made == FMU_EXPORTS


# ----------------------------------------------------------------------------- conftest's skip
TESTS = """\
import os
import pytest

def test_folder_from_the_path(winter_dir):
    assert str(winter_dir) == os.environ["EXPECTED"]

def test_also_needs_it(winter_dir):
    assert (winter_dir / "winter_knee_prosthesis_inputs.csv").is_file()

@pytest.mark.winter
def test_marked():
    pass

def test_skips_by_itself():
    pytest.skip("Winter's gait data not on SIMWIRE_DATA_PATH")

def test_needs_nothing():
    pass
"""


def run_pytest(tmp_path, data_path):
    folder = tmp_path / "t"
    folder.mkdir(exist_ok=True)
    shutil.copy(REPO / "tests" / "conftest.py", folder / "conftest.py")
    (folder / "test_needs.py").write_text(textwrap.dedent(TESTS))
    env = {k: v for k, v in os.environ.items() if not k.startswith("SIMWIRE_")}
    env.update(SIMWIRE_DATA_PATH=str(data_path), EXPECTED=str(data_path))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", str(folder)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    return proc.returncode, proc.stdout.splitlines()


def test_every_data_skip_of_a_run_is_one_line(setup, tmp_path):
    code, lines = run_pytest(tmp_path, setup["nodata"])
    assert code == 0 and lines[-1].startswith("1 passed, 4 skipped"), lines
    [line] = [x for x in lines if x.startswith("SKIPPED")]
    assert line.startswith("SKIPPED [4]") and GAIT_FILE in line and "README.md" in line
    assert f"SIMWIRE_DATA_PATH={setup['nodata']}" in line


def test_data_tests_run_on_the_folder_of_the_path(setup, tmp_path):
    code, lines = run_pytest(tmp_path, setup["gait"])
    assert code == 0 and lines[-1].startswith("4 passed, 1 skipped"), lines   # the self-skipping one

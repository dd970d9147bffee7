"""The lean core and its extras: a feature whose extra is missing says which, in one line.

Each check runs a fresh interpreter in which the optional packages cannot be imported
(``sys.modules[name] = None`` makes ``import name`` fail as if it were not installed), so
what a core-only install can do, and what it says for the rest, is tested here without a
second virtualenv.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tomllib

import pytest

from simwire.extras import EXTRAS, MissingExtraError, require

from conftest import REPO

OPTIONAL = sorted(EXTRAS)


def run_without(modules, argv, tmp_path):
    """``simwire argv`` in a fresh interpreter where ``modules`` are not importable, with an
    empty code cache (a robot model derived before is read from the cache without sympy)."""
    code = textwrap.dedent(f"""
        import sys
        sys.modules.update(dict.fromkeys({list(modules)!r}))
        from simwire.cli import main
        sys.exit(main({list(argv)!r}))
    """)
    env = {**os.environ, "SIMWIRE_CACHE": str(tmp_path / "cache")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)


def test_core_runs_a_diagram_without_any_extra(tmp_path):
    proc = run_without(OPTIONAL, ["run", "motor_pid", "-q", "-o", str(tmp_path / "r"),
                                  "--set", "time.stop=0.05", "--engine", "python"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "r" / "results.npz").is_file()


@pytest.mark.parametrize("argv, missing, extra", [
    (["run", "bldc_adaptive", "--set", "time.stop=0.01", "-o", "out"], "sympy", "symbolic"),
    (["check", "exo_pid"], "sympy", "symbolic"),
    (["report", "motor_pid", "--set", "time.stop=0.05", "-o", "out"], "markdown", "report"),
    (["export-fmu", "motor_pid", "--block", "motor", "--backend", "python", "-o", "m.fmu"],
     "pythonfmu", "fmu-python"),
], ids=["arm-sympy", "robot-sympy", "report-markdown", "fmu-pythonfmu"])
def test_missing_extra_is_one_line_naming_it(tmp_path, argv, missing, extra):
    proc = run_without(OPTIONAL, argv, tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert f"needs {missing} " in lines[0] and f"pip install 'simwire[{extra}]'" in lines[0]
    assert "Traceback" not in proc.stderr


def test_scheduler_without_distributed_names_its_extra(tmp_path):
    code = textwrap.dedent("""
        import sys
        sys.modules.update(dict.fromkeys(["dask", "distributed"]))
        from simwire.tune.evaluate import DaskEvaluator
        try:
            DaskEvaluator(None, scheduler="tcp://127.0.0.1:1")
        except Exception as exc:
            print(type(exc).__name__, exc)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert proc.stdout.startswith("MissingExtraError "), proc.stdout + proc.stderr
    assert "pip install 'simwire[distributed]'" in proc.stdout


def test_extras_agree_with_pyproject():
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = meta["optional-dependencies"]
    core = " ".join(meta["dependencies"])
    for module, extra in EXTRAS.items():
        assert any(req.startswith(module) for req in extras[extra]), (module, extra)
        assert module not in core, f"{module} is still a core dependency"
    wanted = {name for name in extras if name not in ("all", "test")}
    assert extras["all"] == [f"simwire[{','.join(sorted(wanted, key=list(extras).index))}]"]
    assert set(EXTRAS.values()) == wanted


def test_require_names_the_extra_of_a_missing_package(monkeypatch):
    monkeypatch.setitem(EXTRAS, "simwire_absent_pkg", "symbolic")
    with pytest.raises(MissingExtraError, match=r"needs simwire_absent_pkg \(for a test\).*"
                                                r"pip install 'simwire\[symbolic\]'"):
        require("simwire_absent_pkg.sub", "a test")


def test_require_does_not_rename_a_broken_dependency(tmp_path, monkeypatch):
    # a package that is installed but fails on a module of its own is a real ImportError
    (tmp_path / "simwire_broken_pkg").mkdir()
    (tmp_path / "simwire_broken_pkg" / "__init__.py").write_text("import simwire_no_such_module\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(EXTRAS, "simwire_broken_pkg", "symbolic")
    with pytest.raises(ImportError) as info:
        require("simwire_broken_pkg", "a test")
    assert not isinstance(info.value, MissingExtraError)
    assert info.value.name == "simwire_no_such_module"

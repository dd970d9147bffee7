"""Start-up cost: heavy libraries are imported where they are used, not by every run.

Listing or compiling any diagram imports every block module (the registry must know
every type), so a block module that imports sympy at module level makes every
``simwire run`` pay for it.  These tests run fresh interpreters and check what got
imported; ``benchmarks/startup_cost.py`` measures what that saves.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np

from simwire.block import registry
from simwire.compiler import compile as compile_model
from simwire.diagram import find_diagram, load_diagram

from conftest import REPO


def fresh(code: str) -> dict:
    """Run ``code`` in a new interpreter; it prints one JSON value last, returned here."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_run_and_block_registry_import_no_sympy(tmp_path):
    # the CLI's own path: every block module registered, then motor_pid compiled and run
    out = fresh(f"""
        import json, sys
        from simwire.block import registry
        from simwire.cli import main
        code = main(["run", "motor_pid", "-q", "--set", "time.stop=0.001", "-o", {str(tmp_path / "r")!r}])
        print(json.dumps({{"code": code, "types": len(registry()), "pint": "pint" in sys.modules,
                           "sympy": "sympy" in sys.modules, "bldc": "simwire.blocks.bldc" in sys.modules}}))
    """)
    assert out["code"] == 0
    assert out["bldc"], "the registry no longer imports the BLDC blocks: the test checks nothing"
    assert out["types"] >= 40
    assert not out["sympy"], "a block module imports sympy at module level again"
    # motor_pid's wires carry units (V, rad), all spelled alike: the unit registry stays unbuilt
    assert not out["pint"], "a run whose connected units agree textually imported pint"


def test_help_does_not_import_pint_and_units_build_it_once():
    out = fresh("""
        import contextlib, io, json, sys
        from simwire.cli import main
        with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
            main(["--help"])
        before = "pint" in sys.modules
        from simwire.units import connection_problem, unit_registry
        problem = connection_problem("a.out", "N*m", "b.in", "Nm")   # two spellings: pint decides
        print(json.dumps({"before": before, "after": "pint" in sys.modules, "problem": problem,
                          "cached": unit_registry() is unit_registry()}))
    """)
    assert not out["before"], "simwire --help imported pint"
    assert out["after"] and out["problem"] is None and out["cached"]


def test_blocks_still_lists_every_type():
    proc = subprocess.run([sys.executable, "-m", "simwire.cli", "blocks", "--all"], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    listed = {line.split()[0] for line in proc.stdout.splitlines() if line.strip()}
    known = registry()
    # this process may hold blocks that other tests defined; the built-ins must all be listed
    builtin = {name for name, cls in known.items() if cls.__module__.startswith("simwire.")}
    assert builtin <= listed, f"missing from `simwire blocks`: {sorted(builtin - listed)}"
    assert listed <= set(known)
    # the lazily built ones among them, by name
    assert {"plant.planar_2link", "control.adaptive_bldc_task_space", "kinematics.serial_fk"} <= listed


def test_cached_serial_arm_compiles_without_sympy():
    # warm the derived-model cache here (derives with sympy on a cold cache) ...
    compile_model(load_diagram(find_diagram("exo_cascade")))
    # ... so a fresh process compiles the exoskeleton from the cache alone
    out = fresh("""
        import json, sys
        from simwire.compiler import compile
        from simwire.diagram import find_diagram, load_diagram
        model = compile(load_diagram(find_diagram("exo_cascade")))
        print(json.dumps({"arm": "simwire.robotics.arm" in sys.modules, "sympy": "sympy" in sys.modules}))
    """)
    assert out["arm"], "exo_cascade no longer loads a serial arm: the test checks nothing"
    assert not out["sympy"]


def test_tune_imports_scipy_only_for_functionals_that_need_it():
    out = fresh("""
        import json, sys
        import numpy as np
        from simwire.tune import functional
        t = np.linspace(0.0, 2.0, 5)
        e = np.ones((5, 1, 1))
        mean_abs = float(functional("mean_abs", t, e)[0, 0])
        before = "scipy" in sys.modules
        iae = float(functional("iae", t, e)[0, 0])
        print(json.dumps({"before": before, "after": "scipy" in sys.modules, "mean_abs": mean_abs,
                          "iae": iae}))
    """)
    assert not out["before"], "importing simwire.tune (PSO, mean_abs) imports scipy again"
    assert out["after"]
    assert out["mean_abs"] == 1.0
    assert np.isclose(out["iae"], 2.0)  # int_0^2 |1| dt

"""Issue 12's acceptance sweep: exported units of the shipped diagrams, both back ends.

For each unit (a block or a sub-diagram of ``diagrams/*.yaml``) three FMUs are exported:
C back end FMI 2.0 (``c2``) and FMI 3.0 (``c3``), Python back end FMI 2.0 (``py2``).
Each must

- pass ``simwire validate-fmu`` (the CLI entry point, exit 0) and fmpy's validation
  (:func:`simwire.fmus.export.validate`: archive checks, then fmpy's ``validate_fmu``);
- run in ``fmpy.simulate_fmu`` from a start time off 0 (the FMU's step grid starts there:
  ``t0 + k h``), with an output interval of 2.5 h (every other communication point off
  the grid) and a stop time off the grid (a last partial step), the unit's inputs driven
  through ``simulate_fmu(input=...)``;
- agree with the other two FMUs of the unit at every output point, and with simwire's
  native run of the same blocks at the common grid points, to 1e-9 (relative to
  ``max(1, max |y|)``).

The input: a smooth signal per scalar input (``bias + amp sin(w t + phase)``) sampled
every 10 h from t0 and held (fmpy's input table repeats each sample time: a step there,
which fmpy applies from that communication point on, ``after_event``; and has a row at
every communication point between, so that the held value is set bit for bit).  The FMUs
then see the same input at every communication point as a native diagram sees it through
``source.sine -> linear.zoh(10 h)``: the native run is the same computation.  A step
split by a communication point off the grid (t_k + r) is completed, its inputs unchanged,
with one whole step from the grid point k (fmu_cs_common.c do_step,
export_runtime.UnitRunner._step_to), so the grid points are those of a run on the grid
(~1e-15 from the native run: its C is compiled apart), not two partial RK4 steps r,
h - r away (up to ~1e-4 for the stiffer units before).  Up to: at the sample times,
outputs with direct feedthrough (the FMU's value there still sees the previous sample):
compared at the other grid points only.

The whole sweep but the BLDC controller (``slow``: its C export takes ~20 s) runs in
about 25 s.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from simwire.cbuild import find_compiler
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.fmus.export import export_fmu, load_unit, validate

from conftest import DIAGRAMS, write_diagram

TOL = 1e-9
STEPS = 160.37   # stop time: t0 + STEPS h (off the grid)
START = 7.3      # start time: START h (off 0 and off the diagram's own grid)
HOLD = 10        # the input's samples: every HOLD steps (every fourth output point)
EXO = {"time.solver": "rk4", "time.step": 0.005}   # as the Makefile exports the exo joints
#: the exo joint at a tenth of that step
EXO_FINE = {"time.solver": "rk4", "time.step": 0.0005}

#: unit id -> (diagram, selection, overrides, input scale or (scale, {input: bias}), marks)
UNITS = {
    "motor": ("motor_pid", {"block": "motor"}, {}, 2.0, []),
    "pid": ("motor_pid", {"block": "pid"}, {}, 0.2, []),
    "err_pid": ("motor_pid", {"subsystem": "err,pid"}, {}, 0.2, []),
    "exo_m2": ("exo_pid", {"block": "m2"}, EXO_FINE, 1.0, []),
    "exo_m2_make": ("exo_pid", {"block": "m2"}, EXO, 1.0, []),
    "exo_pid": ("exo_pid", {"block": "pid"}, EXO, 0.2, []),
    "knee_pd": ("knee_pd", {"block": "pd"}, {}, 0.5, [pytest.mark.winter]),
    # its C export alone takes ~20 s.  Inputs near the arm's start (q = (0, pi/2), x = xd =
    # (l1, l2)): arbitrary ones (q2 near the singular 0) make the open-loop adaptation
    # blow up, to 1e16 within 100 steps
    "bldc_ctrl": ("bldc_adaptive", {"block": "ctrl"}, {}, (0.005, {"xd[0]": 0.127, "xd[1]": 0.127,
                                                                   "q[1]": np.pi / 2}), [pytest.mark.slow]),
}

VARIANTS = {"c2": ("c", 2), "c3": ("c", 3), "py2": ("python", 2)}

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def unit_param():
    """Every unit as a parameter, with its marks."""
    return [pytest.param(u, id=u, marks=UNITS[u][4]) for u in UNITS]


# ----------------------------------------------------------------------------- exports
class Case:
    """One unit: its three FMUs, its interface, the input table and the native reference."""

    def __init__(self, uid, folder):
        self.uid = uid
        name, self.where, self.overrides, self.scale, _marks = UNITS[uid]
        self.path = DIAGRAMS / f"{name}.yaml"
        self.unit = load_unit(self.path, overrides=self.overrides or None, **self.where)
        self.h = float(self.unit.h)
        self.t0 = START * self.h
        self.fmus = {v: export_fmu(self.path, folder / f"{uid}_{v}.fmu", backend=b, fmi_version=f,
                                   overrides=self.overrides or None, **self.where)
                     for v, (b, f) in VARIANTS.items()}
        self.in_names = [n for p in self.unit.inputs for n in p.names()]
        self.scale, self.biases = self.scale if isinstance(self.scale, tuple) else (self.scale, {})
        self.out_names = [n for p in self.unit.outputs for n in p.names()]
        #: the output columns without direct feedthrough
        self.strict = [j for j, p in enumerate(q for q in self.unit.outputs for _ in q.names()) if not p.depends]
        self._runs, self._native = {}, None

    # the smooth input of scalar input i, and its samples
    def amp(self, i):
        return self.scale * (0.5 + 0.1 * i)

    def w(self, i):
        return 2 * np.pi / (60 * self.h) * (1 + 0.13 * i)

    def phase(self, i):
        return 0.3 * i

    def bias(self, i):
        return self.biases.get(self.in_names[i], self.scale * 0.2 * ((i % 3) - 1))

    def f(self, i, t):
        return self.bias(i) + self.amp(i) * np.sin(self.w(i) * np.asarray(t) + self.phase(i))

    def input_table(self, interval):
        """fmpy's input: the samples at t0 + HOLD h m, as fmpy computes its communication
        points (start + n * interval, n = HOLD h m / interval), each a step from the
        previous sample; and the held sample again at every communication point between
        (fmpy interpolates, w0 v + w1 v, which may miss v by an ulp between two rows; at a
        row's own time it is v exactly).  So the FMU sees its inputs unchanged bit for bit
        over a sample, as from a zero-order hold, and completes a step split by a point
        off the grid with a whole step (fmu_cs_common.c do_step)."""
        per = round(HOLD * self.h / interval)   # communication points per sample
        assert abs(per * interval - HOLD * self.h) < 1e-12 * self.h
        m_last = int(np.ceil(STEPS / HOLD)) + 1
        times, rows = [], []
        for m in range(m_last + 1):
            te = self.t0 + (per * m) * interval
            if m:
                times.append(te)
                rows.append([self.f(i, sample) for i in range(len(self.in_names))])
            sample = te
            for n in range(per if m < m_last else 1):
                times.append(self.t0 + (per * m + n) * interval)
                rows.append([self.f(i, sample) for i in range(len(self.in_names))])
        dtype = [("time", np.float64)] + [(n, np.float64) for n in self.in_names]
        return np.array([(t, *r) for t, r in zip(times, rows)], dtype=dtype)

    def run(self, variant, interval=2.5, steps=STEPS):
        """simulate_fmu from t0 to t0 + steps h, output every ``interval`` h (cached)."""
        key = (variant, interval, steps)
        if key not in self._runs:
            res = simulate_fmu(str(self.fmus[variant]), start_time=self.t0, stop_time=self.t0 + steps * self.h,
                               output_interval=interval * self.h, input=self.input_table(interval * self.h),
                               output=self.out_names)
            self._runs[key] = (np.asarray(res["time"]),
                               np.column_stack([np.asarray(res[n], float) for n in self.out_names]))
        return self._runs[key]

    def native(self, folder):
        """simwire's native run of the unit's blocks, each FMU input driven through
        ``source.sine -> linear.zoh(HOLD h)``, from t0 to the last grid point."""
        if self._native is None:
            spec = yaml.safe_load(self.path.read_text())
            blocks, connect, i = {}, [], 0
            step = self.overrides.get("time.step", spec["time"]["step"])  # 1/699 stays exact
            for b in self.unit.blocks:
                blocks[b] = spec["blocks"][b]
            for j, port in enumerate(self.unit.inputs):
                idx = range(i, i + port.width)
                i += port.width
                vec = (lambda g: [g(k) for k in idx]) if port.width > 1 else (lambda g: g(idx[0]))
                blocks[f"src{j}"] = {"type": "source.sine", "amplitude": vec(self.amp), "frequency": vec(self.w),
                                     "phase": vec(self.phase), "bias": vec(self.bias)}
                blocks[f"hold{j}"] = {"type": "linear.zoh", "sample_time": f"{HOLD} * ({step})"}
                connect.append(f"src{j}.out -> hold{j}.in")
                connect.append(f"hold{j}.out -> [" + ", ".join(f"{b}.{p}" for b, p in port.ends) + "]")
            for line in spec["connect"]:   # the unit's own wiring
                src, dst = (side.strip() for side in line.split("->"))
                ends = [e.strip() for e in dst.strip("[]").split(",") if e.strip().split(".")[0] in blocks]
                if src.split(".")[0] in blocks and ends:
                    connect.append(f"{src} -> [" + ", ".join(ends) + "]")
            for j, port in enumerate(self.unit.outputs):
                (b, p), = port.ends
                connect.append(f"{b}.{p} -> rec.y{j}")
            blocks["rec"] = {"type": "sink.recorder"}
            spec["blocks"], spec["connect"] = blocks, connect
            spec.pop("inputs", None)
            spec.pop("outputs", None)
            path = write_diagram(folder, spec, f"{self.uid}_native.yaml")
            n_grid = int(np.floor(STEPS))
            over = {**self.overrides, "time.start": self.t0, "time.stop": self.t0 + n_grid * self.h}
            ref = compile_model(load_diagram(path, overrides=over), engine="native").run()
            cols = [np.asarray(ref[f"rec.y{j}"], float).reshape(len(ref.time), -1)
                    for j in range(len(self.unit.outputs))]
            self._native = (np.asarray(ref.time), np.hstack(cols))
        return self._native


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    made = {}

    def get(uid):
        if uid not in made:
            made[uid] = Case(uid, tmp_path_factory.mktemp(uid))
        return made[uid]
    return get


def scaled(reference, other):
    """max |a - b| per column relative to max(1, max |a|) of that column."""
    size = np.maximum(1.0, np.max(np.abs(reference), axis=0))
    return np.max(np.abs(reference - other) / size, axis=0)


# ----------------------------------------------------------------------------- tests
@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("uid", unit_param())
def test_validates(cases, uid, variant, capsys):
    from simwire.cli import main
    case = cases(uid)
    fmu = case.fmus[variant]
    assert validate_fmu(str(fmu)) == []   # fmpy's own
    assert validate(fmu) == []            # simwire's: the archive checks, then fmpy's
    assert main(["validate-fmu", str(fmu)]) == 0
    assert "no problems found" in capsys.readouterr().out
    md = read_model_description(str(fmu))
    assert md.fmiVersion.startswith(str(VARIANTS[variant][1]))
    assert md.coSimulation.canHandleVariableCommunicationStepSize


def check_against_native(case, t, y, folder):
    """The grid points of an FMU run ``(t, y)`` against the native run, to TOL.

    At the input's sample times t0 + 10 h m an output with direct feedthrough differs by
    construction: the FMU's value at the end of a communication step still sees the input
    set at its start (fmpy sets the new sample after reading the outputs), the native
    run's already the new sample.  Those outputs are compared at the other grid points."""
    k = np.rint((t - case.t0) / case.h).astype(int)
    grid = np.abs(t - (case.t0 + k * case.h)) < 1e-9 * case.h
    ref_t, ref_y = case.native(folder)
    assert len(ref_t) == int(np.floor(STEPS)) + 1
    assert np.max(np.ptp(ref_y, axis=0)) > 1e-6            # driven: something moves
    hit = grid & (k % HOLD == 0)
    err = scaled(ref_y[k[grid & ~hit]], y[grid & ~hit])
    assert np.all(err <= TOL), dict(zip(case.out_names, err))
    if hit.any() and case.strict:
        err = scaled(ref_y[k[hit]][:, case.strict], y[hit][:, case.strict])
        assert np.all(err <= TOL), dict(zip(np.array(case.out_names)[case.strict], err))
    return grid


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("uid", unit_param())
def test_off_the_grid_run_matches_the_native_run(cases, uid, variant, tmp_path):
    """simulate_fmu from t0 = 7.3 h, output every 2.5 h, to t0 + 160.37 h: the grid points
    (every other output point) are simwire's native run to 1e-9."""
    case = cases(uid)
    t, y = case.run(variant)
    assert t[0] == pytest.approx(case.t0, abs=1e-15)
    assert t[-1] == pytest.approx(case.t0 + STEPS * case.h, abs=1e-12)   # reached, not truncated
    assert np.all(np.isfinite(y))
    grid = check_against_native(case, t, y, tmp_path)
    assert 20 <= grid.sum() < len(t) - 20                  # both kinds of point


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("uid", unit_param())
def test_on_the_grid_run_matches_the_native_run(cases, uid, variant, tmp_path):
    """The same from t0 = 7.3 h (off 0), every communication point on the grid (2 h, to
    t0 + 160 h): every unit is the native run to 1e-9."""
    case = cases(uid)
    t, y = case.run(variant, interval=2.0, steps=float(np.floor(STEPS)))
    assert len(t) == int(np.floor(STEPS)) // 2 + 1
    grid = check_against_native(case, t, y, tmp_path)
    assert grid.all()


@pytest.mark.parametrize("variant", ["c3", "py2"])
@pytest.mark.parametrize("uid", unit_param())
def test_back_ends_agree_at_every_output_point(cases, uid, variant):
    """The FMI 3.0 C FMU and the Python FMU against the FMI 2.0 C FMU at every output
    point, on the grid and off it (partial steps), the last one included."""
    case = cases(uid)
    t2, y2 = case.run("c2")
    t, y = case.run(variant)
    np.testing.assert_allclose(t, t2, rtol=0, atol=1e-15)
    err = scaled(y2, y)
    assert np.all(err <= TOL), dict(zip(case.out_names, err))

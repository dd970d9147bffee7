"""Communication points off the step grid (issue 12): a step split there is completed,
inputs unchanged, with one whole step from the grid point, not two partial ones.

An exported FMU keeps the diagram's grid ``t0 + k h``; a communication point
``t_k + r`` is reached with a partial step ``r`` and the grid point ``k`` is kept.  The
next ``doStep`` completes step ``k``:

- inputs (and parameters) unchanged bit for bit since ``t_k``: the kept grid point and
  one whole step, so every grid point is that of a run on the grid, to the bit (not
  RK4's local error away, as two partial steps ``r`` and ``h - r`` would be);
- an input changed at ``t_k + r``: it holds from there (FMI's zero-order hold over a
  communication step), so the rest of step ``k`` is a partial step ``h - r`` with it.

The unit: a fast lag 1 / (tau s + 1), tau = 2 h (lambda h = 0.5: splitting a step moves
the state by ~1e-5 of it), beside an integrator (which RK4 steps exactly, so its values
are the integral of the input, an independent reference).  Each test runs the C back end
for FMI 2.0 and 3.0 and the Python back end (FMI 2.0), driven by fmpy's slaves by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from simwire.cbuild import find_compiler
from simwire.fmus.export import export_fmu, validate

from conftest import write_diagram
from fmu_export_helpers import H, T0, Slave, Slave3

TAU = 2 * H
HOLD = 5           # the input's samples: every HOLD grid steps
TOTAL = 0.06       # seconds of each run (60 steps h)
VARIANTS = {"c2": ("c", 2, Slave), "c3": ("c", 3, Slave3), "py2": ("python", 2, Slave)}
OUTS = ("integ_out", "lag_out")

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
PARAMS = [pytest.param(v, marks=[needs_cc] if VARIANTS[v][0] == "c" else []) for v in VARIANTS]


def unit_diagram():
    """``src -> [integ, lag]``: the exported unit is ``integ, lag`` (its one input, the
    source's signal, and two outputs)."""
    return {"name": "split", "time": {"start": T0, "stop": T0 + TOTAL, "step": H, "solver": "rk4"},
            "blocks": {"src": {"type": "source.constant", "value": 0.0},
                       "integ": {"type": "linear.integrator"},
                       "lag": {"type": "linear.tf", "num": [1.0], "den": [TAU, 1.0]},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["src.out -> [integ.in, lag.in]", "integ.out -> rec.y", "lag.out -> rec.z"]}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("offgrid")
    path = write_diagram(folder, unit_diagram(), "split.yaml")
    made = {}

    def get(variant):
        if variant not in made:
            backend, version, _slave = VARIANTS[variant]
            fmu = export_fmu(path, folder / f"split_{variant}.fmu", subsystem="integ,lag", backend=backend,
                             fmi_version=version)
            assert validate(fmu) == []
            made[variant] = fmu
        return made[variant]
    return get


def sample(j):
    """The input's sample j (held over grid steps HOLD j .. HOLD j + HOLD - 1)."""
    return 1.0 + 0.8 * np.sin(0.9 * j) + 0.1 * j


def held(t):
    """The held input at communication point t (samples change on grid points only)."""
    k = int(np.floor((t - T0) / H + 1e-6))
    return sample(k // HOLD)


def steps_in_samples(seed):
    """Communication steps over TOTAL: every sample boundary (HOLD h) a communication
    point (the input changes there only), each sample cut at 1 or 2 grid points and 1 to
    3 points off the grid (at 0.1 h .. 0.9 h past a grid point)."""
    rng = np.random.default_rng(seed)
    steps = []
    for _ in range(round(TOTAL / (HOLD * H))):
        on = rng.choice(np.arange(1, HOLD), int(rng.integers(1, 3)), replace=False)
        n_off = int(rng.integers(1, 4))
        off = rng.integers(0, HOLD, n_off) + rng.uniform(0.1, 0.9, n_off)
        edges = np.unique(np.concatenate([[0.0, HOLD], on, off]))
        steps += [float(d) * H for d in np.diff(edges)]
    return steps


def state_calls(slave):
    """The slave's get, set, serialize, deserialize and free FMU state calls (FMI 2.0 or
    3.0 names)."""
    names = ("getFMUstate", "setFMUstate", "serializeFMUstate", "deSerializeFMUstate", "freeFMUstate")
    if isinstance(slave, Slave3):
        names = ("getFMUState", "setFMUState", "serializeFMUState", "deserializeFMUState", "freeFMUState")
    return [getattr(slave.fmu, n) for n in names]


def start(fmus, variant, name="inst"):
    _backend, _version, slave_class = VARIANTS[variant]
    fmu = str(fmus(variant))
    slave = slave_class(fmu, name=name)
    (vr_in,) = [v.name for v in read_model_description(fmu).modelVariables if v.causality == "input"]
    return slave, vr_in


def walk(slave, vr_in, steps, value=held):
    """doStep over ``steps``, the input set before each to ``value(t)``; the times and the
    outputs after each."""
    times, out = [], []
    for dt in steps:
        slave.set(**{vr_in: value(slave.t)})
        slave.step(dt)
        times.append(slave.t)
        out.append(slave.get(*OUTS))
    return np.array(times), np.array(out)


def grid_index(t):
    """Grid indices of the times that are grid points (else -1)."""
    k = np.rint((np.asarray(t) - T0) / H).astype(int)
    return np.where(np.abs(np.asarray(t) - (T0 + k * H)) < 1e-9 * H, k, -1)


def rk4_lag(y, u, dt):
    """One RK4 step of tau y' = u - y (u constant): u + (y - u) R(-dt / tau)."""
    z = -dt / TAU
    return u + (y - u) * (1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24)


@pytest.mark.parametrize("variant", PARAMS)
def test_off_the_grid_run_is_the_on_the_grid_run_at_every_grid_point(fmus, variant):
    """Communication steps of 0.1 h .. 5 h, points on the grid and off it, the input
    changing at points on the grid only (samples of 5 h): the grid points are those of the
    run with steps h, bit for bit.  The same run with the input moved by one ulp at every
    point off the grid (a change there: partial completions) misses them by the
    splitting error."""
    slave, vr_in = start(fmus, variant)
    _grid_t, grid_y = walk(slave, vr_in, [H] * round(TOTAL / H))
    slave.free()
    steps = steps_in_samples(seed=5)
    slave, vr_in = start(fmus, variant)
    t, y = walk(slave, vr_in, steps)
    slave.free()
    k = grid_index(t)
    assert 15 < np.sum(k >= 0) < len(t) - 15   # both kinds of point
    np.testing.assert_array_equal(y[k >= 0], grid_y[k[k >= 0] - 1])
    assert np.ptp(grid_y[:, 1]) > 0.5          # driven

    def nudged(tc):  # one ulp up off the grid: an input change at that point
        return held(tc) if grid_index([tc])[0] >= 0 else np.nextafter(held(tc), np.inf)
    slave, vr_in = start(fmus, variant)
    t2, y2 = walk(slave, vr_in, steps, value=nudged)
    slave.free()
    np.testing.assert_array_equal(t2, t)
    split = np.max(np.abs(y2[k >= 0, 1] - grid_y[k[k >= 0] - 1, 1]))
    assert 1e-8 < split < 1e-2, split        # RK4's local error of the split steps, not rounding
    np.testing.assert_allclose(y2[k >= 0, 0], grid_y[k[k >= 0] - 1, 0], rtol=1e-12, atol=1e-15)  # integrator


@pytest.mark.parametrize("variant", PARAMS)
def test_an_input_changed_off_the_grid_holds_from_that_point(fmus, variant):
    """Input u0 over [t0, t_3 + 0.4 h], then u1: the step 3 is split at the change.  The
    integrator is the exact integral (u0 (3.4 h) + u1 (t - t_3 - 0.4 h)), the lag two RK4
    pieces then whole steps, computed here; a run changing to u1 only at t_4 differs."""
    u0, u1, r = 0.7, -1.3, 0.4 * H
    steps = [H, H, H, r, H - r] + [H] * 5 + [0.25 * H, 0.5 * H, 0.25 * H]
    value = lambda tc: u0 if tc < T0 + 3 * H + r - 1e-9 * H else u1  # noqa: E731
    slave, vr_in = start(fmus, variant)
    t, y = walk(slave, vr_in, steps, value)
    slave.free()
    # the integral, exact (RK4 integrates a held input exactly: to rounding)
    exact = np.where(t <= T0 + 3 * H + r + 1e-9 * H, u0 * (t - T0),
                     u0 * (3 * H + r) + u1 * (t - T0 - 3 * H - r))
    np.testing.assert_allclose(y[:, 0], exact, rtol=1e-12, atol=1e-15)
    # the lag: whole RK4 steps, the two pieces r (u0) and h - r (u1) of step 3, then the
    # last step in three pieces with u1 unchanged: it ends on the grid as a whole step
    ref, lag = [], 0.0
    for dt, u in zip([H, H, H, r, H - r] + [H] * 5, [u0] * 4 + [u1] * 6):
        lag = rk4_lag(lag, u, dt)
        ref.append(lag)
    np.testing.assert_allclose(y[:10, 1], ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(y[12, 1], rk4_lag(ref[-1], u1, H), rtol=1e-13, atol=0)
    # changed at the next grid point instead: another result from t_4 on
    late = lambda tc: u0 if tc < T0 + 4 * H - 1e-9 * H else u1  # noqa: E731
    slave, vr_in = start(fmus, variant)
    _t, y_late = walk(slave, vr_in, steps, late)
    slave.free()
    assert np.abs(y_late[4:, 0] - y[4:, 0]).min() > 0.5 * (u0 - u1) * (H - r)
    assert np.abs(y_late[4:10, 1] - y[4:10, 1]).min() > 1e-3


@pytest.mark.parametrize("variant", PARAMS)
def test_state_set_off_the_grid_repeats_the_uninterrupted_run(fmus, variant):
    """The FMU state taken at a point off the grid (a grid point kept), set again after the
    instance went on elsewhere (another grid point kept), and serialized into a new
    instance: the continuation is the uninterrupted run's, bit for bit -- the grid point
    kept is part of the state."""
    steps = steps_in_samples(seed=9)
    slave, vr_in = start(fmus, variant)
    _t_all, y_all = walk(slave, vr_in, steps)
    slave.free()
    cuts = np.cumsum(steps)
    cut = next(j for j in range(8, len(steps)) if grid_index([T0 + cuts[j - 1]])[0] < 0
               and grid_index([T0 + cuts[j]])[0] >= 0)  # off the grid, the next point on it
    slave, vr_in = start(fmus, variant)
    get, put, serialize, _deserialize, free = state_calls(slave)
    walk(slave, vr_in, steps[:cut])
    t1 = slave.t
    state = get()
    blob = bytes(serialize(state))
    _t, y = walk(slave, vr_in, steps[cut:cut + 6])          # on, to other points off the grid
    np.testing.assert_array_equal(y, y_all[cut:cut + 6])
    put(state)
    slave.t = t1
    _t, y = walk(slave, vr_in, steps[cut:])
    np.testing.assert_array_equal(y, y_all[cut:])
    free(state)
    other, vr_other = start(fmus, variant, name="other")
    _get, put, _serialize, deserialize, free = state_calls(other)
    copy = deserialize(blob)
    put(copy)
    free(copy)
    other.t = t1
    _t, y = walk(other, vr_other, steps[cut:])
    np.testing.assert_array_equal(y, y_all[cut:])
    other.free()
    slave.free()

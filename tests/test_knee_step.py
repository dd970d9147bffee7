"""The knee study's step response (seed 002, Sec. 4.2, Figs. 5-6) and its rise time.

Independent references: python-control's discrete closed loops of eqs. (27)-(28) and
their ``step_info``; crossing times interpolated here; the leg angle between samples from
the exact solution of ``theta'' = 3.492 u(t)`` with the torque held or ramped.
"""

from __future__ import annotations

import functools
import importlib.util

import control as ct
import numpy as np
import pytest

import simwire

from conftest import DIAGRAMS, REPO

_spec = importlib.util.spec_from_file_location("reproduce_knee", REPO / "benchmarks" / "reproduce_knee.py")
reproduce_knee = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reproduce_knee)

T = 1 / 69.9
K = 3.492                        # H(s) = K/s^2, eq. (27)
FRAMES = 40
LIMITS = {"10-90 %": (0.1, 0.9), "0-90 %": (0.0, 0.9), "0-100 %": (0.0, 1.0)}


def _loops():
    """Reference -> angle and reference -> torque of the PD loop, per hold (python-control)."""
    H = ct.tf([K], [1, 0, 0])
    D = ct.tf([314 * T + 8, -8], [T, 0], T)          # eq. (28), backward difference
    z = ct.tf([1, 0], [1], T)
    holds = {"foh": ct.sample_system(H, T, "foh"), "zoh": ct.sample_system(H, T, "zoh")}
    holds["foh_delayed"] = holds["foh"] / z          # the ramp u[k-1] -> u[k] over [t_k, t_k+1]
    loops = {name: (ct.feedback(D * Hz, 1), ct.feedback(D, Hz)) for name, Hz in holds.items()}
    loops["eq33"] = (ct.zpk([-3.732, 0.6475, -0.2679], [0.102, 0.6918 + 0.3624j, 0.6918 - 0.3624j],
                            0.096101, T), None)
    return loops


def _samples(sys):
    r = ct.step_response(sys, T * FRAMES)
    return r.time, np.squeeze(r.outputs)


def _first_crossing(t, y, level, interpolate):
    i = int(np.flatnonzero(y >= level)[0])
    if not interpolate or i == 0:
        return t[i]
    return t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1])


def _between_samples(u, ramp, n=4000):
    """Exact leg angle of ``theta'' = K u(t)`` from rest, u[k] held (``ramp`` False) or run
    from u[k-1] to u[k] over [t_k, t_k+1], on n points per frame: a cubic per frame."""
    tau = np.arange(1, n + 1) / n * T
    th = w = 0.0
    u_prev = 0.0
    ts, ys = [0.0], [0.0]
    for k in range(len(u) - 1):
        u0, du = (u_prev, u[k] - u_prev) if ramp else (u[k], 0.0)
        ys.extend(th + w * tau + K * (u0 * tau**2 / 2 + du * tau**3 / (6 * T)))
        ts.extend(k * T + tau)
        th, w = th + w * T + K * T**2 * (u0 / 2 + du / 6), w + K * T * (u0 + du / 2)
        u_prev = u[k]
    return np.array(ts), np.array(ys)


@functools.lru_cache(maxsize=None)
def _run(F, engine="auto"):
    return simwire.simulate(DIAGRAMS / "knee_pd_step.yaml", overrides={"F": F}, engine=engine)


@pytest.mark.parametrize("engine", ["python", "native"])
@pytest.mark.parametrize("F, hold", [(0, "zoh"), (1, "foh_delayed")])
def test_step_diagram_is_the_discrete_loop_at_the_samples(F, hold, engine):
    """Fig. 5's loop run by simwire = python-control's discrete loop at every frame.

    RK4 integrates theta'' = K u(t) exactly when u is constant or linear over a step (the
    solution is a cubic in t), so the two differ by rounding only: 1e-9 of a unit step.
    """
    G, U = _loops()[hold]
    _, y = _samples(G)
    _, u = _samples(U)
    r = _run(F, engine)
    every = int(round(T / float(r.meta["step"])))
    assert np.max(np.abs(r["rec.angle"][::every] - y[:41])) < 1e-9
    assert np.max(np.abs(r["rec.pd"][::every] - u[:41])) < 1e-9 * np.max(np.abs(u))
    assert y.max() > 1.5                       # the comparison is of a real response


def test_paper_closed_loop_eq_33_gives_41_8_percent_overshoot():
    assert ct.step_info(_loops()["eq33"][0])["Overshoot"] == pytest.approx(41.8, abs=0.05)


def test_rise_time_readings_against_python_control():
    """Every reading of the report: sample-quantized = control.step_info, interpolated =
    crossings interpolated here, continuous = the exact cubic between samples."""
    readings = reproduce_knee.rise_time_readings()
    loops = _loops()
    assert {(r["loop"], r["definition"]) for r in readings} == {(n, d) for n in loops for d in LIMITS}
    for r in readings:
        G, U = loops[r["loop"]]
        lo, hi = LIMITS[r["definition"]]
        info = ct.step_info(G, RiseTimeLimits=(lo, hi))
        assert r["quantized"] == pytest.approx(info["RiseTime"], abs=1e-12), r
        t, y = _samples(G)
        yf = float(np.real(ct.dcgain(G)))
        interp = [_first_crossing(t, y, f * yf, True) if f else 0.0 for f in (lo, hi)]
        assert r["interpolated"] == pytest.approx(interp[1] - interp[0], abs=1e-12), r
        if U is None or r["loop"] == "foh":        # the triangle hold needs u[k+1]: no run
            assert np.isnan(r["continuous"])
            continue
        tc, yc = _between_samples(_samples(U)[1], ramp=r["loop"] == "foh_delayed")
        exact = [_first_crossing(tc, yc, f, True) if f else 0.0 for f in (lo, hi)]
        # simwire's run is recorded every T/10 and crossed by linear interpolation, which
        # misplaces a crossing by at most (T/10)^2 max|theta''| / (8 theta') ~ 3e-5 s here
        assert r["continuous"] == pytest.approx(exact[1] - exact[0], abs=5e-5), r


def test_no_reading_of_the_rise_time_gives_the_papers_0_022_s():
    """Measured: nearest 0.0229 s (ZOH loop, 10-90 %, interpolated), 4 % off; the paper's
    own definition (0-90 %) on its loop (eq. 33) gives 0.0247 s, 12 % off."""
    values = []
    for G, _ in _loops().values():
        t, y = _samples(G)
        yf = float(np.real(ct.dcgain(G)))
        for lo, hi in LIMITS.values():
            for interpolate in (False, True):
                start = _first_crossing(t, y, lo * yf, interpolate) if lo else 0.0
                values.append(_first_crossing(t, y, hi * yf, interpolate) - start)
    assert min(abs(v - 0.022) for v in values) > 0.03 * 0.022
    t, y = _samples(_loops()["eq33"][0])
    own = _first_crossing(t, y, 0.9 * float(np.real(ct.dcgain(_loops()["eq33"][0]))), True)
    assert reproduce_knee.chosen_rise(reproduce_knee.rise_time_readings())["interpolated"] == \
        pytest.approx(own, abs=1e-12)
    assert own == pytest.approx(0.0247, abs=5e-5)

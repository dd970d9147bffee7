"""BLDC adaptive closed loop (seed 000) through simwire against a hand-written numpy RK4 loop.

    python -m benchmarks.bldc [--stop 30] [--step 1e-4] [--batch 200] [--hand-stop 3]

Both use the same compiled regressor functions (``simwire.blocks._planar_model.fast``).
simwire runs the diagram on its native engine (the step loop as generated C, the
default for this diagram) and, for comparison, on the Python master.  The hand loop is
timed over ``--hand-stop`` seconds of simulated time (it takes ~1 ms a step) and compared
per step.  Then a Monte Carlo batch of plants (``plant.p`` perturbed by normal(1, 0.2))
against the single plant, on both engines (the Python one over ``--hand-stop`` seconds).

Targets (issue 5): ratio to the hand loop <= 2, 30 s at h = 1e-4 under 20 s, a batch of
200 under 3x the single run.  The last one measures how well a batch amortizes a per-step
cost shared by the members: it holds on the Python master, whose step is mostly
interpreter overhead.  On the native engine a step is the members' own arithmetic, which
runs in lanes (the controller and the arm vectorized across up to 16 members) on every
core; issue 11's targets: 30 s under 1 s, the 200 plants within 40 single runs.  The
machine's speed drifts (up to 2x within minutes on a shared host), so the Monte Carlo is
also timed in ``--rounds`` paired rounds: each batch between six single runs, its ratio to
their median.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from simwire.blocks.bldc import JOINT_LA, JOINT_LB, JOINT_NP, JOINT_R, AdaptiveBLDCTaskSpace, TaskTrajectoryBLDC
from simwire.blocks._planar_model import PAPER_P, fast, two_link_model
from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram


def hand_loop(stop, h):
    """The closed loop written out: state [q, qd, Ia, Ib, thd, thm, tha]; returns (wall, e_end)."""
    f = fast(two_link_model())
    La, Lb, R, Np = (np.array(v) for v in (JOINT_LA, JOINT_LB, JOINT_R, JOINT_NP))
    KT2 = np.sqrt(1.5 * Np * 0.5)
    KT1 = Np * (Lb - La)
    Kr, Ke = np.array([4.0, 3.0]), np.array([3.0, 2.0])
    traj = TaskTrajectoryBLDC.functions(3.0)
    targs = [np.array([0.12, 0.12]), np.array([0.01, 0.01]), np.array([0.05, 0.1]), np.array([0, -np.pi / 2]), 0.01]
    P = np.array(PAPER_P)
    pd, pm, pa = f.pd, f.pm, f.pa

    def rhs(t, s):
        q, qd, ia, ib = s[0:2], s[2:4], s[4:6], s[6:8]
        thd, thm, tha = s[8:8 + pd], s[8 + pd:8 + pd + pm], s[8 + pd + pm:]
        xd = [np.asarray(v, float) + np.zeros(2) for v in traj(t, *targs)]
        o = f.stage_r(np.concatenate([q, qd, ia, *xd[:3], thd, KT2, Kr, Ke, [1.0]])[None])[0]
        e, r, Yr, Iac = o[:2], o[2:4], o[4:4 + 2 * pd].reshape(2, pd), o[4 + 2 * pd:]
        eta = Iac - ia
        thd_dot = Yr.T @ r
        oa = f.stage_a(np.concatenate([q, qd, ia, ib, *xd, thd, thd_dot, eta, La, Lb, R, Np, KT2, Kr, Ke, [1.0]])[None])[0]
        Ya, m = oa[:2 * pa].reshape(2, pa), oa[2 * pa:]
        hh = m @ thm
        va = (Ya @ tha + KT2 * r) / hh
        vb = R * ib - Np * La * ia * qd + KT1 * ia * r
        tau = (KT1 * ib + KT2) * ia
        qdd = f.plant(np.concatenate([q, qd, tau, P])[None])[0, :2]
        dia = (va - R * ia - Np * Lb * ib * qd - KT2 * qd) / La
        dib = (vb - R * ib + Np * La * ia * qd) / Lb
        return np.concatenate([qd, qdd, dia, dib, thd_dot, -m * (va @ eta), Ya.T @ eta]), e

    s = np.zeros(8 + pd + pm + pa)
    s[1] = np.pi / 2
    s[8 + pd:8 + pd + pm] = 1.0
    n = int(round(stop / h))
    start = time.perf_counter()
    for k in range(n):
        t = k * h
        k1, _ = rhs(t, s)
        k2, _ = rhs(t + h / 2, s + h / 2 * k1)
        k3, _ = rhs(t + h / 2, s + h / 2 * k2)
        k4, _ = rhs(t + h, s + h * k3)
        s = s + h / 6 * (k1 + 2 * (k2 + k3) + k4)
    wall = time.perf_counter() - start
    return wall, float(np.linalg.norm(rhs(n * h, s)[1]))


def bldc_model(stop, h, batch=1, seed=0, engine="native"):
    """The diagram compiled (``batch`` > 1: plants perturbed by normal(1, 0.2)) and run once
    (the C generated, compiled and loaded before any clock)."""
    d = load_diagram(find_diagram("bldc_adaptive"), overrides={"time.stop": stop, "time.step": h})
    b = None
    if batch > 1:
        rng = np.random.default_rng(seed)
        b = Batch(size=batch, values={"plant.p": [list(np.array(PAPER_P) * rng.normal(1, 0.2, 5)) for _ in range(batch)]})
    model = compile(d, batch=b, engine=engine)
    model.run(record_every=max(1, int(round(0.01 / h))))
    return model


def timed_run(model):
    """(wall, ||e(end)|| per member) of one run recording every 10th step."""
    start = time.perf_counter()
    res = model.run(record_every=10)
    return time.perf_counter() - start, np.linalg.norm(res.signal("rec.e")[-1], axis=-1)


def simwire_run(stop, h, batch=1, seed=0, engine="native"):
    return timed_run(bldc_model(stop, h, batch, seed, engine))


def monte_carlo_rounds(stop, h, batch, rounds):
    """Per round: the batch run between three single runs before and three after; returns
    (batch walls, single medians, ratios): the ratio of a round divides its batch by the
    median of its own six single runs, so a machine whose speed drifts moves both alike."""
    single, many = bldc_model(stop, h), bldc_model(stop, h, batch)
    walls, medians = [], []
    for _ in range(rounds):
        before = [timed_run(single)[0] for _ in range(3)]
        walls.append(timed_run(many)[0])
        medians.append(float(np.median(before + [timed_run(single)[0] for _ in range(3)])))
    return walls, medians, [w / m for w, m in zip(walls, medians)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop", type=float, default=30.0)
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--hand-stop", type=float, default=3.0, help="simulated seconds of the slow loops")
    ap.add_argument("--rounds", type=int, default=3, help="paired Monte Carlo rounds (batch between single runs)")
    args = ap.parse_args(argv)
    n, nh = int(round(args.stop / args.step)), int(round(args.hand_stop / args.step))
    # the single run is short: the best of five (the batch's ratio to it is then not flattered)
    ts, es = min((simwire_run(args.stop, args.step) for _ in range(5)), key=lambda r: r[0])
    tp, ep = simwire_run(args.hand_stop, args.step, engine="python")
    th, eh = hand_loop(args.hand_stop, args.step)
    tb, eb = simwire_run(args.stop, args.step, args.batch)
    tpb, _ = simwire_run(args.hand_stop, args.step, args.batch, engine="python")
    rate = lambda steps, wall: f"{steps / wall:9.0f} steps/s"  # noqa: E731
    print(f"BLDC adaptive loop, h = {args.step:g}; native runs {args.stop:g} s ({n} steps), "
          f"Python master and hand loop {args.hand_stop:g} s ({nh} steps)")
    print(f"simwire native   {ts:8.2f} s  {rate(n, ts)}  ||e({args.stop:g})|| = {es[0]:.6e}  (target < 1 s)")
    print(f"simwire python   {tp:8.2f} s  {rate(nh, tp)}  ||e({args.hand_stop:g})|| = {ep[0]:.6e}")
    print(f"hand numpy RK4   {th:8.2f} s  {rate(nh, th)}  ||e({args.hand_stop:g})|| = {eh:.6e}")
    print(f"  ratio per step to the hand loop: native {(ts / n) / (th / nh):.3f}, "
          f"python {(tp / nh) / (th / nh):.2f} (target <= 2)")
    print(f"batch {args.batch} native {tb:8.2f} s  = {tb / ts:.1f} x the single native run (target <= 40 at "
          f"batch 200, 2 cores; {tb / ts / args.batch:.3f} x per member); ||e_end|| over members: "
          f"min {eb.min():.3e} max {eb.max():.3e}")
    walls, medians, ratios = monte_carlo_rounds(args.stop, args.step, args.batch, args.rounds)
    print(f"batch {args.batch} native, paired rounds (each batch / the median of the 6 single runs around it): "
          + ", ".join(f"{w:.2f} s / {m:.3f} s = {r:.1f}" for w, m, r in zip(walls, medians, ratios))
          + f"; median {np.median(ratios):.1f} single runs (target <= 40)")
    print(f"batch {args.batch} python {tpb:8.2f} s  = {tpb / tp:.2f} x the single Python run (target < 3); "
          f"native batch per simulated second {tb / args.stop:.2f} s, python {tpb / args.hand_stop:.2f} s")


if __name__ == "__main__":
    main()

"""Master overhead: motor_pid through simwire against the best hand-written loops.

Runs ``diagrams/motor_pid.yaml`` for 10 s at h = 1e-4 (100,000 RK4 steps), recording the
motor angle at every step, and in the same process the same closed loop written by hand
three ways, each recording the angle at every step too:

- ``hand RK4 np``: numpy stepping the four RK4 stages of ``x' = A x + B r`` (the only
  baseline of earlier versions of this script; its ratio columns keep their meaning);
- ``hand coll np``: numpy stepping the RK4 step collapsed into matrices,
  ``x+ = Phi x + G0 r(t) + Gh r(t + h/2) + G1 r(t + h)`` -- the same form simwire's
  default (collapsed) step uses, so ``simwire / hand coll`` is simwire's own overhead;
- ``hand C``: ``benchmarks/hand/motor_pid.c``, the RK4 stages in plain C, built with
  simwire's own compiler flags (:data:`simwire.cbuild.CFLAGS`, through
  :func:`simwire.cbuild.build_cached`) and called through ctypes; for a batch the best of
  members one after another (on one thread, and split over the cores in threads as simwire's
  native engine splits a batch) and members side by side (structure of arrays), with
  subnormals flushed to zero (``ftz``; from t ~ 5 s the C rounding puts theta exactly on
  the reference and the derivative-filter state decays into subnormals, which IEEE
  gradual underflow makes ~5x slower; ``hand C IEEE`` is that loop without the flush);
  ``hand C coll`` is the collapsed step in C (members in turn, on one thread or split over
  the cores), the same arithmetic as simwire's native step of this diagram.

``A`` and ``B`` are written out from the physical equations (state ``[i, w, theta, I, f]``,
PID ``kp e + I + kd N (e - f)``), not taken from simwire; their poles are checked against
python-control's ``feedback`` of the transfer functions.  Then the same with a batch of
1000 swept Kp values.  Prints the best of ``--repeat`` times, the ratios, the largest
angle difference of every loop from the hand C one, and simwire's engine and why.

    python -m benchmarks.master [--stop 10] [--batch 1000] [--repeat 3] [--batch-repeat 1] [--quick]

Targets: issue 2 -- simwire / hand RK4 np <= 2.0 at batch 1 and <= 1.2 at batch 1000;
issue 11 (W1, for the native engine) -- native / hand C <= 1.5, against the hand C of the
same step form (``W1 same form``: the collapsed mat-vec, which simwire's native engine
applies for this diagram, as its Python engine does).  simwire runs on the native
engine (engine auto; which engine and why is printed from the result's meta).  Two W1
ratios: ``simwire/C IEEE`` (both with IEEE gradual underflow, the arithmetic numpy and the
Python engine use) and ``ftz/C`` (both flushing subnormals, the fastest hand C variant).
The hand C multiplies by precomputed 1/L and 1/J where the blocks divide, as numpy does
(simwire's C keeps the Python engine's operations, so that the two engines agree to the
last bit on block-by-block runs).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import control as ct
import numpy as np

from simwire.cbuild import CFLAGS, build_cached
from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.tune.reuse import recording_only

MOTOR = dict(Jm=0.1, Bm=1e-4, Km=0.633, Kb=0.633, Ra=0.3, La=12e-3)
PID = dict(kd=0.4084, ki=55.3120, N=1000.0)
T_STEP = 0.0  # ref: source.step at t = 0, 0 -> 1
HAND_C = Path(__file__).parent / "hand" / "motor_pid.c"
_D = ctypes.POINTER(ctypes.c_double)


# ---------------------------------------------------------------- the closed loop by hand
def closed_loop(kps):
    """``A`` (batch, 5, 5) and ``B`` (batch, 5) of ``x' = A x + B r``, x = [i, w, theta, I, f].

    ``e = r - theta``, ``u = kp e + I + kd N (e - f)``, ``I' = ki e``, ``f' = N (e - f)``,
    ``L i' = u - R i - Kb w``, ``J w' = Km i - B w``, ``theta' = w``.
    """
    m, c = MOTOR, PID
    J, Bm, Km, Kb, R, L = m["Jm"], m["Bm"], m["Km"], m["Kb"], m["Ra"], m["La"]
    ki, kd, N = c["ki"], c["kd"], c["N"]
    A = np.zeros((len(kps), 5, 5))
    B = np.zeros((len(kps), 5))
    for b, kp in enumerate(kps):
        A[b] = [[-R / L, -Kb / L, -(kp + kd * N) / L, 1 / L, -kd * N / L],
                [Km / J, -Bm / J, 0, 0, 0],
                [0, 1, 0, 0, 0],
                [0, 0, -ki, 0, 0],
                [0, 0, -N, 0, -N]]
        B[b] = [(kp + kd * N) / L, 0, 0, ki, N]
    return A, B


def check_poles(kp):
    """The hand ``A`` has the poles of python-control's ``feedback(pid * plant, 1)``."""
    s = ct.tf("s")
    m = MOTOR
    plant = m["Km"] / (s * ((m["Jm"] * s + m["Bm"]) * (m["La"] * s + m["Ra"]) + m["Km"] * m["Kb"]))
    pid = kp + PID["ki"] / s + PID["kd"] * s / (1 + s / PID["N"])
    want = np.sort_complex(ct.poles(ct.feedback(pid * plant, 1)))
    got = np.sort_complex(np.linalg.eigvals(closed_loop([kp])[0][0]))
    assert np.allclose(got, want, rtol=1e-6), (got, want)


def reference(t):
    return np.where(t >= T_STEP, 1.0, 0.0)


def rk4_collapsed(A, B, h):
    """``Phi, G0, Gh, G1`` (batched) of one RK4 step of ``x' = A x + B r(t)``:
    ``x+ = Phi x + G0 r(t) + Gh r(t + h/2) + G1 r(t + h)``.

    Composing the stages ``k1 = A x + B r0``, ``k2 = A (x + h/2 k1) + B rh``,
    ``k3 = A (x + h/2 k2) + B rh``, ``k4 = A (x + h k3) + B r1``,
    ``x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)`` gives ``Phi = I + M + M^2/2 + M^3/6 + M^4/24``
    (``M = h A``), ``G0 = h/6 (I + M + M^2/2 + M^3/4) B``, ``Gh = h/6 (4 I + 2 M + M^2/2) B``,
    ``G1 = h/6 B``; checked here against one stage-by-stage step of unit vectors.
    """
    eye = np.eye(A.shape[-1])
    M = h * A
    M2 = M @ M
    M3 = M2 @ M
    Phi = eye + M + M2 / 2 + M3 / 6 + M3 @ M / 24
    Bc = B[..., None]
    G0 = (h / 6 * (eye + M + M2 / 2 + M3 / 4) @ Bc)[..., 0]
    Gh = (h / 6 * (4 * eye + 2 * M + M2 / 2) @ Bc)[..., 0]
    G1 = h / 6 * B

    def stages(x, r0, rh, r1):  # one RK4 step of member 0, for the check
        f = lambda x, r: A[0] @ x + B[0] * r  # noqa: E731
        k1 = f(x, r0)
        k2 = f(x + h / 2 * k1, rh)
        k3 = f(x + h / 2 * k2, rh)
        k4 = f(x + h * k3, r1)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    n = A.shape[-1]
    probe = np.column_stack([stages(col, 0, 0, 0) for col in eye])
    assert np.allclose(probe, Phi[0], rtol=1e-12, atol=1e-15)
    for G, r in ((G0, (1, 0, 0)), (Gh, (0, 1, 0)), (G1, (0, 0, 1))):
        assert np.allclose(stages(np.zeros(n), *r), G[0], rtol=1e-12, atol=1e-18)
    return Phi, G0, Gh, G1


def _inputs(n_steps, h):
    """``r`` at the start, middle and end of every step (python floats, ahead of the loop)."""
    t = np.arange(n_steps) * h
    return [reference(t + c * h).tolist() for c in (0.0, 0.5, 1.0)]


# ---------------------------------------------------------------- hand numpy loops
def hand_rk4_stages(kps, h, n_steps):
    """numpy, the four RK4 stages every step (the earlier baseline); returns (wall, y)."""
    A, Bv = closed_loop(kps)
    batch, n = Bv.shape
    r0s, rhs, r1s = _inputs(n_steps, h)
    x = np.zeros((batch, n))
    y = np.empty((n_steps + 1, batch))
    if batch == 1:
        AT, b = A[0].T, Bv

        def f(x, r):
            return x @ AT + r * b
    else:
        def f(x, r):  # einsum is numpy's fastest batched small mat-vec here
            return np.einsum("bij,bj->bi", A, x) + r * Bv
    start = time.perf_counter()
    for k in range(n_steps + 1):
        y[k] = x[:, 2]
        if k == n_steps:
            break
        k1 = f(x, r0s[k])
        k2 = f(x + 0.5 * h * k1, rhs[k])
        k3 = f(x + 0.5 * h * k2, rhs[k])
        k4 = f(x + h * k3, r1s[k])
        x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return time.perf_counter() - start, y


def hand_rk4_collapsed(kps, h, n_steps):
    """numpy, the RK4 step as matrices; returns (wall, y).  The input term is rebuilt
    only when ``(r0, rh, r1)`` changes (for the step: once or twice per run)."""
    A, Bv = closed_loop(kps)
    Phi, G0, Gh, G1 = rk4_collapsed(A, Bv, h)
    batch, n = Bv.shape
    r0s, rhs, r1s = _inputs(n_steps, h)
    y = np.empty((n_steps + 1, batch))
    last, g = None, None
    start = time.perf_counter()
    if batch == 1:
        P, G0, Gh, G1 = Phi[0], G0[0], Gh[0], G1[0]
        x = np.zeros(n)
        dot = np.dot
        for k in range(n_steps):
            y[k, 0] = x[2]
            key = (r0s[k], rhs[k], r1s[k])
            if key != last:
                last, g = key, key[0] * G0 + key[1] * Gh + key[2] * G1
            x = dot(P, x) + g
        y[n_steps, 0] = x[2]
    else:  # members along the last axis: einsum's fastest layout for a batched mat-vec
        P = np.ascontiguousarray(Phi.transpose(1, 2, 0))
        G0, Gh, G1 = (np.ascontiguousarray(G.T) for G in (G0, Gh, G1))
        x, nxt = np.zeros((n, batch)), np.empty((n, batch))
        einsum = np.einsum
        for k in range(n_steps):
            y[k] = x[2]
            key = (r0s[k], rhs[k], r1s[k])
            if key != last:
                last, g = key, key[0] * G0 + key[1] * Gh + key[2] * G1
            einsum("ijb,jb->ib", P, x, out=nxt)
            nxt += g
            x, nxt = nxt, x
        y[n_steps] = x[2]
    return time.perf_counter() - start, y


# ---------------------------------------------------------------- hand C
class HandC:
    """``benchmarks/hand/motor_pid.c`` built with simwire's flags and cache."""

    def __init__(self):
        path = build_cached(HAND_C.read_text(), prefix="bench_motor_pid")
        if path is None:
            raise SystemExit("benchmarks.master: no C compiler (cc/gcc/$CC) for the hand C loop")
        self.path = path
        lib = ctypes.CDLL(str(path))
        self.serial = lib.motor_pid_serial
        self.serial.argtypes = [ctypes.c_long, ctypes.c_double, ctypes.c_int, _D, _D, _D, ctypes.c_int]
        self.soa = lib.motor_pid_soa
        self.soa.argtypes = [ctypes.c_long, ctypes.c_double, ctypes.c_int, _D, _D, _D, _D, ctypes.c_long,
                             ctypes.c_int]
        self.coll = lib.motor_pid_collapsed
        self.coll.argtypes = [ctypes.c_long, ctypes.c_double, ctypes.c_int, _D, _D, _D, _D, ctypes.c_int]
        for fn in (self.serial, self.soa, self.coll):
            fn.restype = None
        m, c = MOTOR, PID
        self.P = np.array([m["Jm"], m["Bm"], m["Km"], m["Kb"], m["Ra"], m["La"],
                           c["ki"], c["kd"], c["N"], T_STEP])

    @staticmethod
    def _ptr(a, offset=0):
        return ctypes.cast(int(a.ctypes.data) + 8 * int(offset), _D)

    def run(self, kps, h, n_steps, layout="serial", threads=1, ftz=False):
        """(wall, y) with y shaped (n_steps + 1, batch) (a transposed view unless ``soa``);
        ``ftz``: subnormals flushed to zero inside the C."""
        kp = np.ascontiguousarray(kps, dtype=float)
        batch = len(kp)
        chunks = [c for c in np.array_split(np.arange(batch), threads) if len(c)]
        if layout == "collapsed":  # Phi, G0, Gh, G1 of rk4_collapsed, made before the clock
            Phi, G0, Gh, G1 = rk4_collapsed(*closed_loop(kps), h)
            Phi = np.ascontiguousarray(Phi.reshape(batch, 25))
            G = np.ascontiguousarray(np.stack([G0, Gh, G1], axis=1).reshape(batch, 15))
            y = np.empty((batch, n_steps + 1))
            calls = [(self.coll, n_steps, h, len(c), self._ptr(Phi, 25 * c[0]), self._ptr(G, 15 * c[0]),
                      self._ptr(self.P), self._ptr(y, c[0] * (n_steps + 1)), int(ftz)) for c in chunks]
        elif layout == "serial":
            y = np.empty((batch, n_steps + 1))
            calls = [(self.serial, n_steps, h, len(c), self._ptr(kp, c[0]), self._ptr(self.P),
                      self._ptr(y, c[0] * (n_steps + 1)), int(ftz)) for c in chunks]
        else:
            y = np.empty((n_steps + 1, batch))
            xs = [np.zeros(5 * len(c)) for c in chunks]
            calls = [(self.soa, n_steps, h, len(c), self._ptr(kp, c[0]), self._ptr(self.P),
                      self._ptr(x), self._ptr(y, c[0]), batch, int(ftz)) for c, x in zip(chunks, xs)]
        start = time.perf_counter()
        if len(calls) == 1:
            calls[0][0](*calls[0][1:])
        else:  # ctypes releases the GIL: the chunks run in parallel
            with ThreadPoolExecutor(len(calls)) as pool:
                list(pool.map(lambda call: call[0](*call[1:]), calls))
        wall = time.perf_counter() - start
        return wall, (y if layout == "soa" else y.T)


# ---------------------------------------------------------------- simwire
def simwire_run(kps, stop, h, flush=False):
    overrides = {"time.stop": stop, "time.step": h}
    batch = None
    if len(kps) > 1:
        batch = Batch(size=len(kps), values={"pid.kp": list(kps)})
    else:
        overrides["pid.kp"] = kps[0]
    # the angle alone is recorded, as the hand loops record it (the diagram records four)
    diagram = recording_only(load_diagram(find_diagram("motor_pid"), overrides), {"rec.angle"})
    if flush:  # options: {flush_subnormals: true}, as the hand C's ftz
        diagram.options["flush_subnormals"] = True
    model = compile(diagram, batch=batch)
    result = model.run(quiet=True)
    # W1 excludes the one-off compile: the run's time less generating (or finding cached),
    # compiling and loading the C
    return result.meta["loop_time_s"], result.signal("rec.angle")[:, :, 0], result.meta


def measure(kps, stop, h, repeat, hand_c):
    """Best times of every loop, run in turn so that a drifting machine speed affects all
    alike; the hand C candidates (layout x threads x ftz) are timed separately and the best
    kept.  Each trajectory is compared with the hand C one (serial, 1 thread, IEEE) as soon
    as it is made and then dropped (a batch-1000 trajectory is 800 MB)."""
    n_steps = int(round(stop / h))
    cores = os.cpu_count() or 1
    variants = [("serial", 1, True), ("collapsed", 1, False), ("collapsed", 1, True)]  # + serial, 1, IEEE
    if len(kps) > 1:  # (soa split over threads was slower in every trial: left out)
        variants += [("soa", 1, True)] + ([("serial", cores, True), ("collapsed", cores, False),
                                           ("collapsed", cores, True)] if cores > 1 else [])
    loops = {"simwire": lambda: simwire_run(kps, stop, h),
             "ftz": lambda: simwire_run(kps, stop, h, flush=True),
             "hand_stages": lambda: hand_rk4_stages(kps, h, n_steps),
             "hand_coll": lambda: hand_rk4_collapsed(kps, h, n_steps)}
    for layout, threads, ftz in variants:
        loops[f"C {layout} x{threads}{' ftz' if ftz else ''}"] = (
            lambda lay=layout, thr=threads, f=ftz: hand_c.run(kps, h, n_steps, lay, thr, f))
    best, err, meta, rounds = {}, {}, {}, {}
    for _ in range(repeat):
        wall, ref = hand_c.run(kps, h, n_steps, "serial", 1)
        best["C serial x1"] = min(best.get("C serial x1", np.inf), wall)
        rounds.setdefault("C serial x1", []).append(wall)
        for key, loop in loops.items():
            wall, y, *rest = loop()
            best[key] = min(best.get(key, np.inf), wall)
            rounds.setdefault(key, []).append(wall)
            err[key] = max(err.get(key, 0.0), float(np.max(np.abs(y - ref))))
            if rest:
                meta[key] = rest[0]
            del y, rest
        del ref
    c_keys = [k for k in best if k.startswith("C ") and "collapsed" not in k]
    c_best = min(c_keys, key=best.get)
    c_coll = min((k for k in best if k.startswith("C collapsed") and "ftz" not in k), key=best.get)
    c_coll_ftz = min((k for k in best if k.startswith("C collapsed")), key=best.get)
    best["paired"] = rounds  # every round's times, for ratios within a round
    return best, err, meta, c_best, "C serial x1", c_coll, c_coll_ftz


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop", type=float, default=None, help="simulated seconds (10; 1 with --quick)")
    parser.add_argument("--step", type=float, default=1e-4)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=None, help="best of, at batch 1 (3; 1 with --quick)")
    parser.add_argument("--batch-repeat", type=int, default=1,
                        help="best of, at --batch (1: a batch-1000 round takes ~80 s)")
    parser.add_argument("--quick", action="store_true", help="1 s (10,000 steps), best of 1")
    args = parser.parse_args(argv)
    stop = args.stop if args.stop is not None else (1.0 if args.quick else 10.0)
    repeat = args.repeat if args.repeat is not None else (1 if args.quick else 3)
    check_poles(9.5059)
    hand_c = HandC()
    print(f"motor_pid, {stop:g} s at h = {args.step:g} ({int(round(stop / args.step))} RK4 steps, "
          f"angle recorded every step), best of {repeat} (batch 1) / {args.batch_repeat} "
          f"(batch {args.batch}), {os.cpu_count()} cores")
    print("  simwire      = default compile (engine auto: native, each block's own C, IEEE arithmetic)")
    print("  ftz          = the same with options: {flush_subnormals: true} (the hand C's ftz)")
    print("  hand RK4 np  = numpy, four RK4 stages a step (the earlier sole baseline: 'ratio' and")
    print("                 'ratio stages' divide by it, as before; issue 2 targets 2.0 / 1.2)")
    print("  hand coll np = numpy, the RK4 step as Phi, G0, Gh, G1 (simwire's default form)")
    print(f"  hand C       = benchmarks/hand/motor_pid.c, the RK4 stages in C, cc {' '.join(CFLAGS)}")
    print("                 (simwire.cbuild.CFLAGS, cached by simwire.cbuild.build_cached), ctypes; the best of")
    print("                 members one after another / side by side (soa, 1 thread), on 1 thread / all cores, with")
    print("                 subnormals flushed to zero (ftz: from t ~ 5 s the C rounding settles theta")
    print("                 exactly on 1 and the filter state decays into subnormals, ~5x slower in IEEE)")
    print("  hand C IEEE  = the same RK4 stages in C, 1 thread, IEEE gradual underflow (the max |dy| reference)")
    print("  hand C coll  = the same .c, the collapsed step (Phi x + g, 5x5 mat-vec) in C, members in turn,")
    print("                 on 1 thread / all cores (the form simwire's native step takes here)")
    print("  ratio        = simwire / hand RK4 np (the old column)")
    print("  max |dy|     = largest angle difference from the hand C trajectory (serial, 1 thread),")
    print("                 over all steps and members")
    rows = []
    for batch, target, times in ((1, 2.0, repeat), (args.batch, 1.2, args.batch_repeat)):
        kps = [9.5059] if batch == 1 else list(np.linspace(5, 15, batch))
        rows.append((batch, target) + measure(kps, stop, args.step, times, hand_c))
    print()
    print(f"{'batch':>6} {'simwire':>9} {'ftz':>9} {'hand RK4 np':>12} {'hand coll np':>13} "
          f"{'hand C':>9} {'hand C IEEE':>12} {'hand C coll':>12}   [s, best]")
    for batch, _t, best, _e, _m, cb, c1, cc, _cf in rows:
        print(f"{batch:>6} {best['simwire']:>9.3f} {best['ftz']:>9.3f} {best['hand_stages']:>12.3f} "
              f"{best['hand_coll']:>13.3f} {best[cb]:>9.4f} {best[c1]:>12.4f} {best[cc]:>12.4f}")
    print()
    print(f"{'batch':>6} {'ratio':>7} {'target':>7} {'simwire/coll np':>16} {'simwire/C IEEE':>15} "
          f"{'ftz/C':>7} {'W1 same form':>13} {'W1 target':>10}")
    for batch, target, best, _e, meta, cb, c1, cc, cf in rows:
        tc = best["simwire"]
        same = best["ftz"] / best[cf if meta["simwire"]["step_form"] == "collapsed linear" else cb]
        print(f"{batch:>6} {tc / best['hand_stages']:>7.2f} {target:>7.1f} {tc / best['hand_coll']:>16.3f} "
              f"{tc / best[c1]:>15.2f} {best['ftz'] / best[cb]:>7.2f} {same:>13.2f} {1.5:>10.1f}")
    print()
    print(f"{'batch':>6} {'W1 same form, paired':>21}   (the median over rounds of ftz / the same hand C in that round:")
    for batch, _t, best, _e, meta, cb, _c1, _cc, cf in rows:
        key = cf if meta["simwire"]["step_form"] == "collapsed linear" else cb
        ratios = np.array(best["paired"]["ftz"]) / np.array(best["paired"][key])
        print(f"{batch:>6} {np.median(ratios):>21.2f}   rounds {', '.join(f'{r:.2f}' for r in ratios)})")
    print(" a machine whose speed drifts between rounds moves both alike; the ratio of bests above")
    print(" pairs times taken at different moments)")
    print("(simwire/C IEEE: the same IEEE arithmetic on both sides; ftz/C: both flushing subnormals,")
    print(" against the fastest hand C variant of the RK4 stages; W1 same form: ftz against the")
    print(" fastest hand C of the step simwire takes -- the collapsed mat-vec (with or without the")
    print(" flush) when its step_form is 'collapsed linear', else ftz/C)")
    print()
    print(f"{'batch':>6} {'max |dy|:':>9} {'simwire':>9} {'ftz':>9} {'hand RK4 np':>12} "
          f"{'hand coll np':>13} {'hand C coll':>12} {'other C':>9}")
    for batch, _t, _b, err, _m, _cb, _c1, _cc, _cf in rows:
        other_c = max(v for k, v in err.items() if k.startswith("C ") and "collapsed" not in k)
        coll_c = max(v for k, v in err.items() if k.startswith("C collapsed"))
        print(f"{batch:>6} {'':>9} {err['simwire']:>9.1e} {err['ftz']:>9.1e} {err['hand_stages']:>12.1e} "
              f"{err['hand_coll']:>13.1e} {coll_c:>12.1e} {other_c:>9.1e}")
    print()
    for batch, _t, best, _e, meta, cb, c1, _cc, _cf in rows:
        variants = ", ".join(f"{k[2:]} {v:.4f}" for k, v in best.items() if k.startswith("C "))
        print(f"batch {batch:>4} hand C variants [s]: {variants}  -> hand C = {cb[2:]}")
    for batch, _t, _b, _e, meta, _cb, _c1, _cc, _cf in rows:
        for key in ("simwire", "ftz"):
            m = meta[key]
            print(f"batch {batch:>4} {key:<8} engine={m['engine']} step_form={m['step_form']!r} "
                  f"engine_reason={m['engine_reason']!r}")


if __name__ == "__main__":
    main()

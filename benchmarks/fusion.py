"""Fusing a long chain of first-order blocks: compile and step time against its length.

Builds, for each N of ``--sizes``, the loop ``sine -> sum -> lag_1 -> ... -> lag_N ->
limited integrator -> sum`` (``lag_k``: ``linear.ss`` ``x' = a_k (u - x)``, ``x(0) = 1 +
k/1000``), whose N lags and the sum fuse into one :class:`simwire.fusion.FusedLinear` group
of N states and ~2N nonzeros in its N x N ``A``.  The limited integrator is not linear, so
the step is not collapsed into matrices (``step_form`` "stages": the group's
``derivatives`` and ``outputs`` are what is timed).  The lags start away from zero: from
zero initial states a signal front travels down the chain and leaves the far states
subnormal, which IEEE gradual underflow makes ~100x slower in every engine; that is not
what is measured here.

Runs on the Python engine, in the same process, with the group

- ``dense``: forced dense (construction and products: the code before sparse fusion);
- ``auto``: as simwire chooses (sparse construction and CSR products from
  :data:`simwire.fusion.SPARSE_MIN_STATES` states, when sparse enough);
- ``sparse``: forced sparse (also below the threshold).

and prints the compile time (diagram to model, fusion included; best of ``--repeat``),
the fusion alone, the time per step (a run of ``--steps`` RK4 steps recording every 10th,
best of ``--repeat``), and the growth ratios from the smallest N to the largest (issue 11,
item 7: near-linear growth, i.e. a step ratio near N_max / N_min).  Also checks that the
sparse and dense runs agree (largest difference relative to the signal's size).

    python -m benchmarks.fusion [--sizes 100 300 1000] [--steps 1000] [--batch 1] [--repeat 3]

The dense products of the large groups go through OpenBLAS, whose threads make their time
vary several-fold on a busy machine; ``OPENBLAS_NUM_THREADS=1`` gives steadier numbers.

With ``--batch B`` the sine's frequency is swept over B members: the states are then
``(B, N)``, the group itself is not batched (its matrices are the same for all members)
and the sparse path multiplies all members at once.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from simwire import fusion
from simwire.blas import one_thread
from simwire.compiler import Batch, compile
from simwire.diagram import load_diagram

MODES = {"dense": sys.maxsize, "auto": fusion.SPARSE_MIN_STATES, "sparse": 0}


def chain_spec(n: int, steps: int, h: float = 1e-3) -> dict:
    """The diagram of N first-order lags in a loop closed by a limited integrator."""
    blocks = {"s": {"type": "source.sine", "amplitude": 1.0, "frequency": 2.0},
              "err": {"type": "math.sum", "signs": "+-"},
              "integ": {"type": "linear.integrator", "lower": -0.3, "upper": 0.3},
              "rec": {"type": "sink.recorder"}}
    connect = ["s.out -> err.in1", "err.out -> lag0.in"]
    for k in range(n):
        a = 100.0 / (1 + k % 7)
        blocks[f"lag{k}"] = {"type": "linear.ss", "A": [[-a]], "B": [[a]], "C": [[1.0]],
                             "x0": [1.0 + k / 1000]}
        if k:
            connect.append(f"lag{k - 1}.out -> lag{k}.in")
    connect += [f"lag{n - 1}.out -> [integ.in, rec.y]", "integ.out -> [err.in2, rec.i]",
                f"lag{n // 2}.out -> rec.mid"]
    return {"name": f"chain{n}", "time": {"stop": steps * h, "step": h, "solver": "rk4"},
            "blocks": blocks, "connect": connect}


def fused_group(model):
    (blk,) = [b for b in model.blocks.values() if isinstance(b, fusion.FusedLinear)]
    return blk


def measure(diagram, mode, batch, steps, repeat):
    """``(compile s, fusion s, step s, sparse, result)`` of one chain in one mode."""
    fusion.SPARSE_MIN_STATES = MODES[mode]
    try:
        best_c = best_f = best_s = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            model = compile(diagram, batch=batch, engine="python")
            best_c = min(best_c, time.perf_counter() - t0)
            with one_thread():   # as the compiler fuses
                t0 = time.perf_counter()
                fusion.fuse_linear(model.graph)
            best_f = min(best_f, time.perf_counter() - t0)
        assert model.collapsed_block is None, "the step was collapsed: derivatives are not timed"
        for _ in range(repeat):
            t0 = time.perf_counter()
            result = model.run(record_every=10)
            best_s = min(best_s, (time.perf_counter() - t0) / steps)
        assert result.meta["step_form"] == "stages" and result.meta["engine"] == "python"
        return best_c, best_f, best_s, fused_group(model).sparse, result
    finally:
        fusion.SPARSE_MIN_STATES = MODES["auto"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    args = ap.parse_args(argv)

    folder = Path(tempfile.mkdtemp(prefix="simwire-fusion-bench-"))
    path = folder / "warm.yaml"   # imports and first-call costs out of the first row
    path.write_text(yaml.safe_dump(chain_spec(8, 10), sort_keys=False))
    compile(load_diagram(path), engine="python").run()
    rows = {}
    print(f"chain of N first-order lags, Python engine, RK4, {args.steps} steps, batch {args.batch}, "
          f"SPARSE_MIN_STATES = {MODES['auto']}, SPARSE_MAX_DENSITY = {fusion.SPARSE_MAX_DENSITY}")
    print(f"{'N':>6} {'mode':>7} {'sparse':>6} {'compile s':>10} {'fusion s':>9} {'step us':>9}  diff vs dense")
    for n in args.sizes:
        path = folder / f"chain{n}.yaml"
        path.write_text(yaml.safe_dump(chain_spec(n, args.steps), sort_keys=False))
        diagram = load_diagram(path)
        batch = None
        if args.batch > 1:
            batch = Batch(args.batch, {"s.frequency": list(np.linspace(1.0, 5.0, args.batch))})
        results = {}
        for mode in args.modes:
            c, f, s, sparse, results[mode] = measure(diagram, mode, batch, args.steps, args.repeat)
            rows[n, mode] = (c, f, s)
            diff = ""
            if mode != "dense" and "dense" in results:
                diff = f"{_relative_difference(results[mode], results['dense']):.1e}"
            print(f"{n:>6} {mode:>7} {str(sparse):>6} {c:>10.3f} {f:>9.3f} {s * 1e6:>9.1f}  {diff}", flush=True)
    lo, hi = min(args.sizes), max(args.sizes)
    if lo != hi:
        print(f"\ngrowth from N = {lo} to N = {hi} (linear: {hi / lo:.0f}x, quadratic: {(hi / lo) ** 2:.0f}x)")
        for mode in args.modes:
            c0, f0, s0 = rows[lo, mode]
            c1, f1, s1 = rows[hi, mode]
            print(f"  {mode:>7}: step {s1 / s0:6.1f}x   fusion {f1 / f0:6.1f}x   compile {c1 / c0:6.1f}x")
        if "dense" in args.modes:
            for mode in (m for m in args.modes if m != "dense"):
                print(f"  dense / {mode} at N = {hi}: step {rows[hi, 'dense'][2] / rows[hi, mode][2]:.1f}x, "
                      f"fusion {rows[hi, 'dense'][1] / rows[hi, mode][1]:.1f}x")


def _relative_difference(a, b):
    """Largest difference of the recorded signals, relative to each signal's size."""
    worst = 0.0
    for name in ("rec.y", "rec.i", "rec.mid"):
        x, y = np.asarray(a[name]), np.asarray(b[name])
        worst = max(worst, float(np.max(np.abs(x - y)) / max(np.max(np.abs(y)), 1e-300)))
    return worst


if __name__ == "__main__":
    main()

"""Populations on Dask: a BLDC Monte Carlo with statistics only, 1 and 2 local workers
against the single-process batch.

Runs ``bldc_adaptive`` with every entry of ``plant.p`` scaled by normal(1, 0.2)
(``--members`` plants, seed 1) for ``--stop`` simulated seconds at h = ``--step``,
recording statistics only (mean, std, min, max, p5/p50/p95 every ``--every`` steps,
:mod:`simwire.stats`), three ways, in this one process:

1. the single-process batch: one ``Model.run(statistics=...)`` of all members (the
   native engine's threads over the cores): the baseline;
2. ``run_population`` on a ``LocalCluster`` of 1 worker process (1 thread);
3. the same on 2 worker processes.

It prints each run's wall time, throughput (member-steps per second), peak memory (the
largest resident set of this process plus every worker process, sampled every 0.2 s)
and the ratios: the 2-worker throughput against the baseline (target: within 1.3x) and
the strong scaling 1 -> 2 workers.  Target (issue 16), at the defaults (10,000 members,
30 s at h = 1e-4, every 100 steps): peak memory below 1 GB.

    python -m benchmarks.population [--members 10000] [--stop 30] [--step 1e-4] [--every 100]
                                     [--chunk N] [--runs single,2,1]

The defaults are 3e9 member-steps per run (about an hour each on 2 cores): pass smaller
``--members``/``--stop`` for a quick look; the ratios are per member-step.
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import psutil


def _tree_rss() -> int:
    """Resident bytes of this process and all its descendants (the Dask workers)."""
    me = psutil.Process()
    total = me.memory_info().rss
    for child in me.children(recursive=True):
        try:
            total += child.memory_info().rss
        except psutil.Error:
            pass
    return total


class PeakMemory:
    """The largest :func:`_tree_rss` seen while the ``with`` block runs."""

    def __enter__(self):
        self.peak, self._stop = _tree_rss(), threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(0.2):
            self.peak = max(self.peak, _tree_rss())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _tree_rss())


def population(members, stop, step):
    from simwire.diagram import find_diagram, load_diagram
    from simwire.montecarlo import monte_carlo_batch
    overrides = {"time.step": step, "time.stop": stop}
    diagram = load_diagram(find_diagram("bldc_adaptive"), overrides=overrides)
    return overrides, monte_carlo_batch([f"plant.p=normal(1, 0.2)x{members}"], diagram, seed=1)


def baseline(overrides, batch, every, spec) -> dict:
    from simwire.compiler import compile
    from simwire.diagram import find_diagram, load_diagram
    short, small = population(2, 10 * overrides["time.step"], overrides["time.step"])
    warm = compile(load_diagram(find_diagram("bldc_adaptive"), overrides=short), batch=small)
    warm.run(statistics=spec, record_every=every, failures="alone")  # warm: the C compiled and cached
    model = compile(load_diagram(find_diagram("bldc_adaptive"), overrides=overrides), batch=batch)
    with PeakMemory() as mem:
        started = time.perf_counter()
        result = model.run(statistics=spec, record_every=every, failures="alone")
        wall = time.perf_counter() - started
    return {"wall": wall, "steps": model.n_steps, "peak": mem.peak, "failed": result.meta.get("members_failed", 0),
            "mean": result.statistics.table()["mean"]}


def distributed(overrides, batch, every, spec, workers, chunk) -> dict:
    import logging

    import distributed as dd

    from simwire.population import PopulationJob, run_population
    job = PopulationJob.create("bldc_adaptive", overrides, bundle=True, record_every=every, statistics=spec)
    with dd.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=logging.WARNING) as cluster, dd.Client(cluster) as client:
        _, small = population(2 * workers, overrides["time.stop"], overrides["time.step"])
        run_population(job, small, client=client, chunk=1, progress=False)  # warm: bundles, C on every worker
        with PeakMemory() as mem:
            started = time.perf_counter()
            result = run_population(job, batch, client=client, chunk=chunk, progress=False)
            wall = time.perf_counter() - started
    return {"wall": wall, "peak": mem.peak, "failed": len(result.failures),
            "chunks": result.meta["population"]["chunks"], "mean": result.statistics.table()["mean"]}


def main(argv=None) -> int:
    import numpy as np

    from simwire.stats import StatisticsSpec
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=int, default=10_000)
    parser.add_argument("--stop", type=float, default=30.0)
    parser.add_argument("--step", type=float, default=1e-4)
    parser.add_argument("--every", type=int, default=100, help="record the statistics every N steps")
    parser.add_argument("--chunk", type=int, default=None, help="members per chunk (default: run_population's)")
    parser.add_argument("--runs", default="single,2,1",
                        help="which runs, in order: 'single' (the single-process batch) and worker counts "
                             "(default: single,2,1)")
    parser.add_argument("--skip-baseline", action="store_true", help="only the distributed runs")
    args = parser.parse_args(argv)
    runs = [r.strip() for r in args.runs.split(",") if r.strip()]
    if args.skip_baseline:
        runs = [r for r in runs if r != "single"]
    if any(r != "single" and not r.isdigit() for r in runs):
        parser.error(f"--runs: 'single' or worker counts, got {args.runs!r}")
    spec = StatisticsSpec()
    overrides, batch = population(args.members, args.stop, args.step)
    steps = int(round(args.stop / args.step))
    work = args.members * steps
    print(f"bldc_adaptive Monte Carlo: {args.members} members x {steps} steps (h = {args.step:g} s, "
          f"{args.stop:g} s) = {work:.3g} member-steps, statistics every {args.every} steps; "
          f"{os.cpu_count()} cores")
    print(f"{'run':<24} {'wall [s]':>9} {'member-steps/s':>15} {'peak memory':>12} {'failed':>7}", flush=True)
    rows = {}

    def report(name, r):
        rows[name] = r
        print(f"{name:<24} {r['wall']:9.1f} {work / r['wall']:15.3g} {r['peak'] / 2**20:9.0f} MB {r['failed']:7d}",
              flush=True)

    # each row is printed when its run ends: a long benchmark stopped early still reports
    for run in runs:
        if run == "single":
            report("single process (batch)", baseline(overrides, batch, args.every, spec))
        else:
            workers = int(run)
            report(f"Dask, {workers} worker{'s' * (workers > 1)}",
                   distributed(overrides, batch, args.every, spec, workers, args.chunk))
    base, two, one = (rows.get(k) for k in ("single process (batch)", "Dask, 2 workers", "Dask, 1 worker"))
    if base and two:
        print(f"throughput, single process / 2 workers: {two['wall'] / base['wall']:.2f}x (target <= 1.3x)")
        same = np.allclose(two["mean"], base["mean"], rtol=1e-12, atol=0, equal_nan=True)
        print(f"mean across members, 2 workers vs single process: {'equal to 1e-12' if same else 'DIFFERENT'}")
    if one and two:
        print(f"strong scaling 1 -> 2 workers: {one['wall'] / two['wall']:.2f}x faster")
    if two:
        print(f"peak memory, 2 workers: {two['peak'] / 2**30:.2f} GB (target < 1 GB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

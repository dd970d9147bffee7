"""Evaluating a population: one batched simulation, split across processes or Dask workers.

:class:`SwarmEvaluator` turns a population ``X`` (``(members, d)``) into ONE batched
simulation of the diagram (:class:`simwire.compiler.Batch` over the tuned
``block.param`` s) and the cost of every member.  The diagram is read and compiled once;
each population is applied to the compiled blocks, only the cost's signals are
recorded and time-only blocks (trajectories, the arm's inverse dynamics along them) are
computed in the first run only (:mod:`simwire.tune.reuse`; the costs stay bit-for-bit
those of plain runs; ``benchmarks/tune.py`` measures what is left).  Unstable members
run on as NaN/inf (``Model.run(nonfinite="keep")``) and get the spec's ``penalty``; a
batch in which a block raises is split in halves until the failing members are found.

:class:`ProcessEvaluator` and :class:`DaskEvaluator` split ``X`` into contiguous chunks
evaluated in parallel, each chunk as one batch, by local processes or by the workers
of a Dask cluster (``tcp://host:port``).  Workers keep one evaluator per setup (per
thread), so a diagram is loaded once per worker.  The random numbers stay with the
optimizer: any split gives the same costs, and so the same run, for the same seed.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import pickle
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cluster import DaskCluster
from ..compiler import Batch, compile as compile_model, compile_graph
from ..diagram import find_diagram, load_diagram
from ..errors import BlockRuntimeError, DiagramError, DistributedError, Location, Problem, SimwireError  # noqa: F401 - DistributedError: raised here, imported from here by callers
from ..master import Model
from .cost import check_terms, cost_breakdown, cost_values
from .reuse import TimeOnlyCache, rebatch, recording_only




@dataclass(frozen=True)
class EvaluationSetup:
    """What a worker needs to evaluate populations: the diagram, the spec, the solver.

    ``diagram`` is the resolved path; ``name`` the name as given (a shipped diagram
    such as ``exo_cascade`` is found by name on a worker where the path does not exist).
    """

    diagram: str
    name: str
    spec: object
    solver: str | None = None
    fuse: bool | None = None

    @classmethod
    def create(cls, diagram, spec, solver=None, fuse=None) -> "EvaluationSetup":
        path = find_diagram(diagram)
        resolved = str(path.resolve()) if path.is_file() else str(diagram)
        return cls(resolved, str(diagram), spec, solver, fuse)

    @property
    def key(self) -> str:
        return hashlib.sha256(pickle.dumps((self.diagram, self.name, self.spec, self.solver,
                                            self.fuse))).hexdigest()

    def diagram_ref(self) -> str:
        return self.diagram if Path(self.diagram).is_file() else self.name


class SwarmEvaluator:
    """Costs of a population of parameter vectors, simulated as one batch.

    Parameters
    ----------
    setup : EvaluationSetup
    reuse : bool
        Record only the cost's signals, compile the diagram once and re-apply each
        population, and compute time-only blocks once for all runs
        (:mod:`simwire.tune.reuse`; the costs are the same either way).

    Raises
    ------
    DiagramError
        When the diagram does not load or compile, or the spec names a block,
        parameter or recorder signal the diagram does not have (with the spec's line).

    Attributes
    ----------
    initial : ndarray (d,)
        The diagram's own values of the tuned parameters.
    simulations, failures : int
        Members simulated so far, and how many of them got the penalty.
    compile_time, run_time : float
        Seconds spent compiling and running batches.
    """

    def __init__(self, setup: EvaluationSetup, reuse: bool = True):
        self.setup = setup
        self.spec = spec = setup.spec
        self.diagram = load_diagram(setup.diagram_ref(), overrides=spec.overrides or None)
        base = compile_model(self.diagram, solver=setup.solver, fuse=setup.fuse)
        self.base_values = _check_parameters(spec, base.graph.blocks)
        recorded = {name: width for name, _slot, width, _unit in base.recorded}
        check_terms(spec.cost, recorded, (base.t0, base.t0 + base.n_steps * float(base.h)), spec.file)
        self.initial = np.array([_element(self.base_values[(p.block, p.param)], p.index)
                                 for p in spec.parameters])
        self.cost_diagram = recording_only(self.diagram, {n for t in spec.cost for s in t.signals for n in s.names})
        self.cache = TimeOnlyCache() if reuse else None
        self._graph = None
        self.simulations = self.failures = 0
        self.compile_time = self.run_time = 0.0

    # ------------------------------------------------------------------ batches
    def batch(self, X) -> Batch:
        """The :class:`Batch` of population ``X``: one member per row."""
        X = np.atleast_2d(np.asarray(X, float))
        values: dict = {}
        for j, prm in enumerate(self.spec.parameters):
            key = f"{prm.block}.{prm.param}"
            if prm.index is None:
                values[key] = list(X[:, j])
                continue
            if key not in values:
                base = np.asarray(self.base_values[(prm.block, prm.param)], float)
                values[key] = [base.copy() for _ in range(len(X))]
            for b in range(len(X)):
                values[key][b][prm.index] = X[b, j]
        return Batch(size=len(X), values=values)

    def model(self, X, full=False):
        """The compiled model of population ``X`` (``full``: every recorded signal, no memos)."""
        if full or self.cache is None:
            diagram = self.diagram if full else self.cost_diagram
            return compile_model(diagram, batch=self.batch(X), solver=self.setup.solver, fuse=self.setup.fuse)
        # compile() in two steps, so that the time-only blocks are wrapped before the
        # master binds their outputs; later populations reuse the compiled blocks
        diagram, batch = self.cost_diagram, self.batch(X)
        if self._graph is None:
            graph = compile_graph(diagram, batch)
            self.cache.apply(graph)
            self._graph = graph
        else:
            graph = rebatch(self._graph, batch)
        fuse = self.setup.fuse if self.setup.fuse is not None else bool(diagram.options.get("fuse_linear", True))
        return Model(diagram, graph, solver=self.setup.solver or diagram.time.solver, fuse=fuse)

    def simulate(self, X, nonfinite="keep", full=False):
        """Run population ``X`` as one batch; return its :class:`~simwire.results.Result`.

        Only the cost's signals are recorded unless ``full``.
        """
        started = time.perf_counter()
        model = self.model(X, full)
        compiled = time.perf_counter()
        try:
            return model.run(nonfinite=nonfinite)
        finally:
            self.compile_time += compiled - started
            self.run_time += time.perf_counter() - compiled

    def costs(self, X) -> np.ndarray:
        """The cost of every row of ``X`` (``penalty`` where a run fails or is not finite)."""
        X = np.atleast_2d(np.asarray(X, float))
        try:
            result = self.simulate(X)
        except (BlockRuntimeError, DiagramError):
            if len(X) == 1:  # this member alone fails: it gets the penalty
                self.simulations += 1
                self.failures += 1
                return np.array([self.spec.penalty])
            half = len(X) // 2
            return np.concatenate([self.costs(X[:half]), self.costs(X[half:])])
        self.simulations += len(X)
        with np.errstate(all="ignore"):  # inf/NaN members: their cost is the penalty
            costs = cost_values(result, self.spec.cost)
        bad = ~np.isfinite(costs)
        self.failures += int(bad.sum())
        return np.where(bad, self.spec.penalty, costs)

    __call__ = costs

    def breakdown(self, X):
        """``(result, {term label: costs})`` of population ``X``, for reports."""
        result = self.simulate(X, full=True)
        with np.errstate(all="ignore"):
            return result, cost_breakdown(result, self.spec.cost)

    def close(self):
        pass


def _check_parameters(spec, blocks) -> dict:
    """The diagram's values of the tuned parameters; a DiagramError for unknown ones."""
    from ..block import NUMERIC_KINDS
    problems, values = [], {}
    for prm in spec.parameters:
        where = Location(spec.file, prm.line)
        blk = blocks.get(prm.block)
        if blk is None:
            problems.append(Problem(f"parameter '{prm.key}': the diagram has no block '{prm.block}' "
                                    f"(blocks: {', '.join(blocks)})", where))
            continue
        declared = next((q for q in blk.params if q.name == prm.param), None)
        if declared is None:
            problems.append(Problem(f"parameter '{prm.key}': {blk.type_name} has no parameter "
                                    f"'{prm.param}' (known: {', '.join(q.name for q in blk.params)})", where))
            continue
        if declared.kind not in NUMERIC_KINDS:
            problems.append(Problem(f"parameter '{prm.key}' is a {declared.kind}, not a number that "
                                    f"can be tuned", where))
            continue
        value = np.asarray(getattr(blk.p, prm.param), float)
        if prm.index is None and value.size != 1:
            problems.append(Problem(f"parameter '{prm.key}' has {value.size} elements: tune them one by "
                                    f"one as {prm.key}[0], {prm.key}[1], ...", where))
        elif prm.index is not None and not (value.ndim == 1 and prm.index < value.size):
            problems.append(Problem(f"parameter '{prm.key}': index {prm.index} is outside "
                                    f"{prm.block}.{prm.param} (shape {value.shape})", where))
        values[(prm.block, prm.param)] = value
    if problems:
        raise DiagramError(problems)
    return values


def _element(value, index):
    value = np.asarray(value, float)
    return float(value.reshape(-1)[0] if index is None else value[index])


# ----------------------------------------------------------------------------- workers
_LOCAL = threading.local()


def evaluate_chunk(setup: EvaluationSetup, X) -> tuple:
    """Worker entry point: the costs of ``X`` and the number of failed members.

    One :class:`SwarmEvaluator` per setup is kept per thread (Dask threads share a
    process; compiled blocks must not be shared between concurrent runs).
    """
    cache = getattr(_LOCAL, "evaluators", None)
    if cache is None:
        cache = _LOCAL.evaluators = {}
    evaluator = cache.get(setup.key)
    if evaluator is None:
        evaluator = cache[setup.key] = SwarmEvaluator(setup)
    before = evaluator.failures
    costs = evaluator(X)
    return costs, evaluator.failures - before


def split(X, parts) -> list:
    """Contiguous chunks of the rows of ``X`` (at most ``parts``, none empty)."""
    X = np.atleast_2d(np.asarray(X, float))
    return [c for c in np.array_split(X, max(1, min(int(parts), len(X)))) if len(c)]


class ProcessEvaluator:
    """Evaluate chunks of a population in ``workers`` local processes."""

    def __init__(self, setup: EvaluationSetup, workers: int):
        self.setup, self.workers = setup, int(workers)
        # spawn, not fork: forking a process that runs threads (Dask, BLAS) can deadlock
        self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
        self.failures = 0

    def __call__(self, X) -> np.ndarray:
        futures = [self.pool.submit(evaluate_chunk, self.setup, chunk) for chunk in split(X, self.workers)]
        parts = [f.result() for f in futures]
        self.failures += sum(n for _c, n in parts)
        return np.concatenate([c for c, _n in parts])

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskEvaluator:
    """Evaluate chunks of a population on the workers of a Dask cluster.

    Parameters
    ----------
    setup : EvaluationSetup
    scheduler : str, optional
        The scheduler's address, ``tcp://host:port``.
    client : distributed.Client, optional
        An existing client instead (it is not closed by :meth:`close`).
    chunks : int, optional
        Chunks per population (default: the cluster's total number of worker threads).
    """

    def __init__(self, setup: EvaluationSetup, scheduler=None, client=None, chunks=None, timeout=30):
        self.setup = setup
        self.cluster = DaskCluster(scheduler, client=client, timeout=timeout,
                                   purpose="--scheduler, tuning on a Dask cluster", need_workers=chunks is None)
        self.client = self.cluster.client
        self.chunks = int(chunks or self.cluster.threads)
        self.failures = 0
        self._setup = self.client.scatter(setup, broadcast=True)

    def __call__(self, X) -> np.ndarray:
        futures = [self.client.submit(evaluate_chunk, self._setup, chunk, pure=False)
                   for chunk in split(X, self.chunks)]
        try:
            parts = self.client.gather(futures)
        except SimwireError:
            raise
        except Exception as exc:  # noqa: BLE001 - a worker died or the connection dropped
            raise DistributedError(f"Dask evaluation failed: {type(exc).__name__}: {exc}") from exc
        self.failures += sum(n for _c, n in parts)
        return np.concatenate([c for c, _n in parts])

    def close(self):
        self.cluster.close()


def make_evaluator(setup: EvaluationSetup, workers: int = 1, scheduler=None, client=None, local=None):
    """The evaluator for the chosen backend: in-process, local processes or Dask.

    ``local`` (a :class:`SwarmEvaluator` of the same setup) is reused for the in-process case.
    """
    if scheduler or client is not None:
        return DaskEvaluator(setup, scheduler=scheduler, client=client)
    if workers and int(workers) > 1:
        return ProcessEvaluator(setup, int(workers))
    return local or SwarmEvaluator(setup)

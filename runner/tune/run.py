"""``tune()``: optimize a diagram's parameters for a spec, and the record of the run."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..progress import Progress
from ..results import versions
from .de import differential_evolution
from .evaluate import EvaluationSetup, SwarmEvaluator, make_evaluator
from .pso import PSO, OptimizationResult
from .spec import TuneSpec, load_spec


BOUND_RTOL = 1e-6    # a tuned value this close (relative) to a search bound is "on" it


@dataclass
class TuneResult:
    """What a tuning run found, how it got there and what it cost.

    Attributes
    ----------
    names : list of str
        The tuned ``block.param`` keys, in spec order.
    opt : OptimizationResult
        Best vector and cost, per-iteration history.
    initial, initial_cost
        The diagram's own values and their cost.
    best_check : float
        The best vector's cost re-simulated alone at the end (equals ``opt.cost``).
    """

    diagram: str
    spec: TuneSpec
    names: list
    opt: OptimizationResult
    initial: np.ndarray
    initial_cost: float
    best_check: float
    wall_time: float
    workers: int = 1
    scheduler: str | None = None
    failures: int = 0
    tracking: object = None          # Result of [initial, best] as a batch of two
    breakdown: dict = field(default_factory=dict)

    @property
    def best(self) -> dict:
        return dict(zip(self.names, map(float, self.opt.x)))

    def at_bounds(self, rtol: float = BOUND_RTOL) -> list:
        """The tuned values that sit on a search bound: the optimum may lie beyond it.

        Parameters
        ----------
        rtol : float
            A value is on a bound ``b`` when ``|x - b| <= rtol * max(|b|, high - low)``
            (the span stands in for a bound of 0).

        Returns
        -------
        list of (str, float, str, float)
            ``(name, value, "lower" or "upper", bound)`` in spec order.
        """
        found = []
        for p, x in zip(self.spec.parameters, map(float, self.opt.x)):
            for side, b in (("lower", p.low), ("upper", p.high)):
                if abs(x - b) <= rtol * max(abs(b), p.high - p.low):
                    found.append((p.key, x, side, float(b)))
        return found

    def to_dict(self) -> dict:
        spec = self.spec
        return {
            "diagram": self.diagram, "spec": spec.file, "description": spec.description,
            "optimizer": spec.optimizer, "options": _plain(spec.options), "penalty": spec.penalty,
            "status": self.opt.status, "message": self.opt.message,
            "parameters": [{"name": p.key, "low": p.low, "high": p.high, "initial": float(v0), "best": float(v)}
                           for p, v0, v in zip(spec.parameters, self.initial, self.opt.x)],
            "best": self.best, "best_cost": float(self.opt.cost), "best_cost_rerun": float(self.best_check),
            "at_bounds": [{"name": n, "best": x, "bound": side, "value": b} for n, x, side, b in self.at_bounds()],
            "initial": dict(zip(self.names, map(float, self.initial))), "initial_cost": float(self.initial_cost),
            "cost_terms": {k: [float(x) for x in v] for k, v in self.breakdown.items()},
            "iterations": self.opt.iterations, "simulations": int(self.opt.evaluations),
            "failed_simulations": int(self.failures),
            "wall_time_s": self.wall_time,
            "time_per_simulation_s": self.wall_time / max(1, self.opt.evaluations),
            "workers": self.workers, "scheduler": self.scheduler,
            "history": {"best_cost": self.opt.history_cost.tolist(),
                        "mean_cost": self.opt.history_mean.tolist(),
                        "best": {n: self.opt.history_x[:, j].tolist() for j, n in enumerate(self.names)}},
            "versions": versions(),
        }

    def write_json(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=1, allow_nan=True) + "\n", encoding="utf-8")
        return path


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def run_optimizer(spec: TuneSpec, evaluate, callback=None) -> OptimizationResult:
    """Minimize ``evaluate`` over the spec's bounds with the spec's optimizer and options."""
    low = np.array([p.low for p in spec.parameters])
    high = np.array([p.high for p in spec.parameters])
    o = spec.options
    if spec.optimizer == "pso":
        pso = PSO(low, high, particles=o["particles"], iterations=o["iterations"], c1=o["c1"], c2=o["c2"],
                  inertia=o["inertia"], velocity_clamp=o["velocity_clamp"], seed=o["seed"])
        return pso.minimize(evaluate, callback)
    return differential_evolution(evaluate, low, high, particles=o["particles"], iterations=o["iterations"],
                                  mutation=o["mutation"], recombination=o["recombination"],
                                  strategy=o["strategy"], tol=o["tol"], seed=o["seed"], callback=callback)


def tune(diagram, spec, *, optimizer=None, iterations=None, particles=None, seed=None, workers=1,
         scheduler=None, client=None, quiet=True, progress_stream=None, solver=None, fuse=None) -> TuneResult:
    """Tune a diagram's parameters.

    Parameters
    ----------
    diagram : str or Path
        Diagram file or the name of a shipped diagram.
    spec : TuneSpec or str or Path
        The spec, or its YAML file (:func:`simwire.tune.load_spec`).
    optimizer, iterations, particles, seed
        Override the spec's optimizer (``pso``/``de``) and options.
    workers : int
        Local processes sharing each population (1: in this process).
    scheduler : str, optional
        A Dask scheduler ``tcp://host:port``: populations are split across its workers.
    client : distributed.Client, optional
        An existing Dask client instead of ``scheduler``.
    quiet : bool
        No progress bar (shown on a terminal, with the best cost so far).

    Returns
    -------
    TuneResult

    Raises
    ------
    DiagramError
        Bad spec or diagram (with file:line).
    DistributedError
        The Dask scheduler cannot be reached or a worker failed.
    """
    if not isinstance(spec, TuneSpec):
        spec = load_spec(spec)
    spec = spec.with_optimizer(optimizer, iterations=iterations, particles=particles, seed=seed)
    setup = EvaluationSetup.create(diagram, spec, solver=solver, fuse=fuse)
    local = SwarmEvaluator(setup)  # checks the spec against the diagram here, before any worker starts
    evaluator = make_evaluator(setup, workers=workers, scheduler=scheduler, client=client, local=local)
    progress = Progress(spec.options["iterations"], enabled=not quiet, stream=progress_stream or sys.stderr,
                        label=f"tune {local.diagram.name} ({spec.optimizer})")

    def callback(k, _x, best_cost, _costs):
        progress.update(k + 1, extra=f"best {best_cost:.6g}")

    started = time.perf_counter()
    try:
        opt = run_optimizer(spec, evaluator, callback)
    finally:
        progress.close()
        failures = getattr(evaluator, "failures", 0)
        if evaluator is not local:
            evaluator.close()
    wall = time.perf_counter() - started
    tracking, terms = local.breakdown(np.vstack([local.initial, opt.x]))
    total = np.sum(list(terms.values()), axis=0)
    total = np.where(np.isfinite(total), total, spec.penalty)
    return TuneResult(str(diagram), spec, spec.names, opt, local.initial, float(total[0]), float(total[1]),
                      wall, int(workers or 1), scheduler, int(failures), tracking, terms)

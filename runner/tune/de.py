"""Differential evolution (scipy) as the library alternative to the thesis's PSO.

:func:`scipy.optimize.differential_evolution` runs with ``vectorized=True`` (and so
``updating="deferred"``): scipy hands over the whole population of a generation in one
call, which simwire evaluates as ONE batched simulation, like a PSO iteration.  The
initial population is a Latin hypercube of ``particles`` members drawn from the seed;
``polish`` (a gradient search of single evaluations) is off.  ``iterations`` counts
batched evaluations, the initial population included, so a run costs at most
``particles * iterations`` simulations, as for PSO.
"""

from __future__ import annotations

import inspect

import numpy as np

# scipy.optimize and scipy.stats are imported inside the functions that use them: they
# cost ~0.35 s, which a PSO tune (the default optimizer) would otherwise pay at start-up.
from .pso import History, OptimizationResult


def _rng_keyword(function) -> str:
    """scipy >= 1.15 takes ``rng=``; older versions ``seed=``."""
    return "rng" if "rng" in inspect.signature(function).parameters else "seed"


def initial_population(low, high, particles, rng) -> np.ndarray:
    """A Latin hypercube sample of ``particles`` points inside the bounds."""
    from scipy.stats import qmc
    kw = {_rng_keyword(qmc.LatinHypercube): rng}
    unit = qmc.LatinHypercube(d=len(low), **kw).random(int(particles))
    return qmc.scale(unit, low, high)


def differential_evolution(evaluate, low, high, particles=25, iterations=625, mutation=(0.5, 1.0),
                           recombination=0.7, strategy="best1bin", tol=0.0, seed=None,
                           callback=None) -> OptimizationResult:
    """Minimize with scipy's differential evolution, one batched evaluation per generation.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(X)``, ``X`` of shape ``(members, d)``, returns ``(members,)`` costs.
    low, high : array_like (d,)
    particles : int
        Population size (at least 5).
    iterations : int
        Batched evaluations, the initial population included (``maxiter = iterations - 1``).
    mutation, recombination, strategy, tol
        As for :func:`scipy.optimize.differential_evolution` (``tol = 0``: run all
        generations unless every member has the same cost).
    seed : int, optional
    callback : callable, optional
        ``callback(k, best_x, best_cost, costs)`` after each batched evaluation.

    Returns
    -------
    OptimizationResult
    """
    from scipy.optimize import differential_evolution as _scipy_de
    low, high = np.asarray(low, float), np.asarray(high, float)
    rng = np.random.default_rng(seed)
    init = initial_population(low, high, particles, rng)
    history = History()
    best = {"x": None, "cost": np.inf}

    def batched(xt):  # scipy passes the population as (d, members)
        X = np.ascontiguousarray(np.asarray(xt, float).T)
        costs = np.asarray(evaluate(X), float)
        finite = np.where(np.isfinite(costs), costs, np.inf)   # NaN never wins
        i = int(np.argmin(finite))
        if best["x"] is None or finite[i] < best["cost"]:
            best["x"], best["cost"] = X[i].copy(), float(finite[i])
        history.record(best["x"], best["cost"], costs)
        if callback is not None:
            callback(len(history.cost) - 1, history.x[-1], best["cost"], costs)
        return costs

    mut = tuple(mutation) if isinstance(mutation, (list, tuple)) else float(mutation)
    kw = {_rng_keyword(_scipy_de): rng}
    try:
        res = _scipy_de(batched, list(zip(low, high)), strategy=strategy, maxiter=max(0, int(iterations) - 1),
                        tol=float(tol), mutation=mut, recombination=float(recombination), init=init,
                        polish=False, updating="deferred", vectorized=True, **kw)
    except KeyboardInterrupt:
        if not history.cost:
            raise
        return history.result("interrupted", f"interrupted after {len(history.cost)} generations")
    status = "converged" if res.success and len(history.cost) < int(iterations) else "completed"
    return history.result(status, str(res.message), nit=int(res.nit))

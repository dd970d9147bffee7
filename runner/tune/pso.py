"""Particle swarm optimization as in the exoskeleton thesis (section 3.4.2.2, Table 3.5).

The update of particle ``i`` after iteration ``k`` is eqs. (3.79)-(3.80)::

    V_i(k+1) = w V_i(k) + c1 r1 (Y_best,i - X_i(k)) + c2 r2 (K_best - X_i(k))
    X_i(k+1) = X_i(k) + V_i(k+1)

with ``Y_best,i`` the particle's own best position (pbest), ``K_best`` the swarm's best
(gbest), inertia ``w = 0.5``, ``c1 = 1``, ``c2 = 2`` and ``r1, r2`` uniform in [0, 1)
drawn per particle and per dimension.  The thesis does not say how bounds are kept;
here a position leaving its bounds is put back on the bound and that velocity component
set to zero (as MATLAB's ``particleswarm`` does); an optional velocity clamp limits
``|V|`` to a fraction of each parameter's range.

No library was used on purpose: pyswarms (the best known one) has had no release since
2021, draws from NumPy's global random state instead of a seeded ``Generator`` (so runs
in one process disturb each other), and handles bounds with its own strategies, so it
cannot reproduce these equations exactly; they are four lines of numpy.

Random numbers come from ``numpy.random.default_rng(seed)`` in a fixed order, so a run
is reproducible and independent of how the evaluations are distributed:

1. ``X0 = low + (high - low) * rng.random((n, d))``
2. ``V0 = (high - low) * (2 * rng.random((n, d)) - 1)`` (then clamped, if a clamp is set)
3. after each iteration but the last: ``r1 = rng.random((n, d))``, ``r2 = rng.random((n, d))``.

Each of the ``iterations`` evaluates the whole swarm once (one batched simulation), so a
run costs ``particles * iterations`` simulations: 25 x 625 = 15,625 for Table 3.5.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class OptimizationResult:
    """Best point, its cost and the history of a population-based optimization.

    Attributes
    ----------
    x : ndarray (d,)
        Best parameter vector found.
    cost : float
    history_cost : ndarray (iterations,)
        Best cost after each iteration (each batched evaluation).
    history_x : ndarray (iterations, d)
        Best parameter vector after each iteration.
    history_mean : ndarray (iterations,)
        Mean of the population's finite costs in each iteration.
    evaluations : int
        Simulations run.
    status : str
        ``completed``, ``converged`` (DE tolerance reached) or ``interrupted``.
    """

    x: np.ndarray
    cost: float
    history_cost: np.ndarray
    history_x: np.ndarray
    history_mean: np.ndarray
    evaluations: int
    status: str = "completed"
    message: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def iterations(self) -> int:
        return len(self.history_cost)


class History:
    """Collects the best point after each batched evaluation."""

    def __init__(self):
        self.cost, self.x, self.mean = [], [], []
        self.evaluations = 0

    def record(self, best_x, best_cost, costs):
        finite = costs[np.isfinite(costs)]
        self.cost.append(float(best_cost))
        self.x.append(np.array(best_x, float))
        self.mean.append(float(finite.mean()) if finite.size else float("nan"))
        self.evaluations += len(costs)

    def result(self, status="completed", message="", **extra) -> OptimizationResult:
        i = int(np.argmin(self.cost))
        d = len(self.x[0]) if self.x else 0
        return OptimizationResult(self.x[i] if self.x else np.zeros(0), self.cost[i],
                                  np.array(self.cost), np.array(self.x).reshape(-1, d),
                                  np.array(self.mean), self.evaluations, status, message, extra)


def velocity_update(v, x, pbest, gbest, inertia, c1, c2, r1, r2):
    """Eq. (3.79): ``w V + c1 r1 (pbest - X) + c2 r2 (gbest - X)`` (arrays broadcast)."""
    return inertia * v + c1 * r1 * (pbest - x) + c2 * r2 * (gbest - x)


def position_update(x, v):
    """Eq. (3.80): ``X(k+1) = X(k) + V(k+1)``."""
    return x + v


class PSO:
    """Particle swarm minimizer with the thesis's defaults (Table 3.5).

    Parameters
    ----------
    low, high : array_like (d,)
        Bounds of each parameter.
    particles : int
        Swarm size (25).
    iterations : int
        Batched evaluations of the swarm (625).
    c1, c2 : float
        Acceleration coefficients towards the particle's and the swarm's best (1, 2).
    inertia : float
        ``w`` (0.5).
    velocity_clamp : float, optional
        Limit ``|V|`` to this fraction of each parameter's range (none by default).
    seed : int or numpy.random.Generator, optional
    """

    def __init__(self, low, high, particles=25, iterations=625, c1=1.0, c2=2.0, inertia=0.5,
                 velocity_clamp=None, seed=None):
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        if self.low.shape != self.high.shape or self.low.ndim != 1 or not np.all(self.low < self.high):
            raise ValueError("PSO: low and high must be vectors of equal length with low < high")
        self.n, self.d = int(particles), len(self.low)
        self.iterations = int(iterations)
        self.c1, self.c2, self.inertia = float(c1), float(c2), float(inertia)
        span = self.high - self.low
        self.vmax = None if velocity_clamp is None else float(velocity_clamp) * span
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)

    # ------------------------------------------------------------------ steps
    def initialize(self):
        """Random positions inside the bounds and random velocities (steps 1-2 above)."""
        span = self.high - self.low
        self.x = self.low + span * self.rng.random((self.n, self.d))
        self.v = self._clamp(span * (2.0 * self.rng.random((self.n, self.d)) - 1.0))
        self.pbest = self.x.copy()
        self.pbest_cost = np.full(self.n, np.inf)
        self.gbest = self.x[0].copy()
        self.gbest_cost = np.inf

    def tell(self, costs):
        """Update the particles' and the swarm's best from the costs of ``self.x``.

        Non-finite costs never count as an improvement.
        """
        costs = np.asarray(costs, float)
        costs = np.where(np.isfinite(costs), costs, np.inf)
        better = costs < self.pbest_cost
        self.pbest[better] = self.x[better]
        self.pbest_cost[better] = costs[better]
        i = int(np.argmin(self.pbest_cost))
        if self.pbest_cost[i] < self.gbest_cost:
            self.gbest, self.gbest_cost = self.pbest[i].copy(), float(self.pbest_cost[i])

    def move(self, r1=None, r2=None):
        """Eqs. (3.79)-(3.80) for every particle, then the clamp and the bounds."""
        r1 = self.rng.random((self.n, self.d)) if r1 is None else r1
        r2 = self.rng.random((self.n, self.d)) if r2 is None else r2
        v = self._clamp(velocity_update(self.v, self.x, self.pbest, self.gbest,
                                        self.inertia, self.c1, self.c2, r1, r2))
        x = position_update(self.x, v)
        outside = (x < self.low) | (x > self.high)
        self.x = np.clip(x, self.low, self.high)
        self.v = np.where(outside, 0.0, v)

    def _clamp(self, v):
        return v if self.vmax is None else np.clip(v, -self.vmax, self.vmax)

    # ------------------------------------------------------------------ loop
    def minimize(self, evaluate, callback=None) -> OptimizationResult:
        """Run all iterations.

        Parameters
        ----------
        evaluate : callable
            ``evaluate(X)`` with ``X`` of shape ``(particles, d)`` returns the costs
            ``(particles,)``: the whole swarm at once (one batched simulation).
        callback : callable, optional
            ``callback(k, best_x, best_cost, costs)`` after iteration ``k`` (0-based).

        Returns
        -------
        OptimizationResult
            Ctrl-C after at least one iteration ends the run early with status
            ``interrupted`` and what was found so far.
        """
        self.initialize()
        history = History()
        try:
            for k in range(self.iterations):
                costs = np.asarray(evaluate(self.x), float)
                self.tell(costs)
                history.record(self.gbest, self.gbest_cost, costs)
                if callback is not None:
                    callback(k, self.gbest, self.gbest_cost, costs)
                if k < self.iterations - 1:
                    self.move()
        except KeyboardInterrupt:
            if not history.cost:
                raise
            return history.result("interrupted", f"interrupted after {len(history.cost)} iterations")
        return history.result()

"""Optimization-based tuning of diagram parameters (PSO as in the exoskeleton thesis, scipy DE).

Each iteration evaluates the whole population as ONE batched simulation (the batch axis
of the core); populations can be split across local processes or Dask workers with the
same results for the same seed (the random numbers live in the optimizer)::

    from simwire.tune import load_spec, tune
    result = tune("diagrams/motor_pid.yaml", load_spec("tune.yaml"), iterations=50, seed=1)
    result.best, result.opt.cost

The command line is ``simwire tune DIAGRAM --spec tune.yaml``.
"""

from .cost import cost_breakdown, cost_values, functional, term_value
from .de import differential_evolution
from .evaluate import (DaskEvaluator, DistributedError, EvaluationSetup, ProcessEvaluator, SwarmEvaluator,
                       evaluate_chunk, make_evaluator)
from .pso import PSO, OptimizationResult, position_update, velocity_update
from .run import TuneResult, run_optimizer, tune
from .spec import CostTerm, Signal, TunedParam, TuneSpec, load_spec

__all__ = ["CostTerm", "DaskEvaluator", "DistributedError", "EvaluationSetup", "OptimizationResult", "PSO",
           "ProcessEvaluator", "Signal", "SwarmEvaluator", "TuneResult", "TuneSpec", "TunedParam",
           "cost_breakdown", "cost_values", "differential_evolution", "evaluate_chunk", "functional",
           "load_spec", "make_evaluator", "position_update", "run_optimizer", "term_value", "tune",
           "velocity_update"]

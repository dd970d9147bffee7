"""One exception hierarchy for simwire, built on the builtins.

Every error carries where it happened (file and line, block, port, simulation time) so
that the CLI can print one clear line per problem without a traceback.  Problems found
while loading or compiling a diagram are collected and raised together as one
:class:`DiagramError` holding a list of :class:`Problem`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Location:
    """Where a problem is: a file, a line (1-based) and optionally a block and port."""

    file: str | None = None
    line: int | None = None
    block: str | None = None
    port: str | None = None

    def prefix(self) -> str:
        parts = []
        if self.file:
            parts.append(f"{self.file}:{self.line}" if self.line else self.file)
        elif self.line:
            parts.append(f"line {self.line}")
        if self.block:
            parts.append(f"block '{self.block}'" + (f", port '{self.port}'" if self.port else ""))
        elif self.port:
            parts.append(f"port '{self.port}'")
        return ": ".join(parts)


@dataclass(frozen=True)
class Problem:
    """One problem found in a diagram, with its location."""

    message: str
    where: Location = Location()

    def __str__(self) -> str:
        prefix = self.where.prefix()
        return f"{prefix}: {self.message}" if prefix else self.message


class SimwireError(Exception):
    """Base of every error simwire raises on purpose."""


class SimwireWarning(UserWarning):
    """A diagram that compiles but likely does not do what was meant (a block with
    nothing connected); the message names file:line and block like a :class:`Problem`."""


class DiagramError(SimwireError, ValueError):
    """Bad input: one or more problems in a diagram, its parameters or data files.

    Parameters
    ----------
    problems : list of Problem or str
        Everything wrong, each with its location.  ``str(error)`` lists them all.
    """

    def __init__(self, problems):
        if isinstance(problems, (str, Problem)):
            problems = [problems]
        self.problems = [p if isinstance(p, Problem) else Problem(str(p)) for p in problems]
        super().__init__(self._text())

    def _text(self) -> str:
        if len(self.problems) == 1:
            return str(self.problems[0])
        lines = [f"{len(self.problems)} problems:"]
        lines += [f"  - {p}" for p in self.problems]
        return "\n".join(lines)


class ExpressionError(DiagramError):
    """A parameter expression that cannot be parsed or evaluated safely."""


class BlockRuntimeError(SimwireError, RuntimeError):
    """A block failed (raised, or produced a non-finite value) during a run.

    Attributes
    ----------
    block : str
        The block's name in the (flattened) diagram.
    time : float
        Simulation time of the failure.
    """

    def __init__(self, message: str, *, block: str | None = None, time: float | None = None,
                 port: str | None = None):
        self.block, self.time, self.port = block, time, port
        where = []
        if block is not None:
            where.append(f"block '{block}'" + (f", port '{port}'" if port else ""))
        if time is not None:
            where.append(f"t = {time:.10g} s")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


class NonFiniteError(BlockRuntimeError):
    """A block output or a state became NaN or infinite."""


class SimulationInterrupted(SimwireError, KeyboardInterrupt):
    """The run was interrupted (Ctrl-C); results up to that time were kept."""


class FMUError(SimwireError, RuntimeError):
    """An FMU could not be loaded, or one of its functions returned an error status."""

    def __init__(self, message: str, *, fmu: str | None = None, function: str | None = None,
                 time: float | None = None):
        self.fmu, self.function, self.time = fmu, function, time
        where = []
        if fmu:
            where.append(f"FMU '{fmu}'")
        if function:
            where.append(f"{function}()")
        if time is not None:
            where.append(f"t = {time:.10g} s")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


class DistributedError(SimwireError, RuntimeError):
    """The Dask scheduler could not be reached, or a worker failed."""


class SimulationTerminated(SimwireError):
    """A co-simulation unit (an FMU) asked to end the simulation: a normal end, not a failure.

    FMI lets an FMU end a run: FMI 2.0 ``fmi2DoStep`` returns ``fmi2Discard`` with
    ``fmi2GetBooleanStatus(fmi2Terminated)`` true, FMI 3.0 ``fmi3DoStep`` sets
    ``terminateSimulation``.  The block raises this at the next communication point,
    after that point's outputs were recorded; :meth:`simwire.master.Model.run` ends the
    run there with ``meta["status"] == "terminated"`` and ``meta["terminated_by"]``
    (:meth:`info`), and returns the results (it does not raise).

    Attributes
    ----------
    block, instance : str
        The block and the FMU instance (batch members: ``NAME[b]``) that asked.
    time : float
        Where the FMU got to: its last successful time (FMI 2.0
        ``fmi2LastSuccessfulTime``, FMI 3.0 ``lastSuccessfulTime``).
    step_from : float
        The communication point of the ``doStep`` that asked.
    """

    def __init__(self, message: str, *, block: str | None = None, instance: str | None = None,
                 time: float | None = None, step_from: float | None = None):
        self.block, self.instance, self.time, self.step_from = block, instance, time, step_from
        super().__init__(message)

    def info(self) -> dict:
        """``{"block", "instance", "time", "step_from"}`` for ``meta["terminated_by"]``."""
        return {"block": self.block, "instance": self.instance,
                "time": None if self.time is None else float(self.time),
                "step_from": None if self.step_from is None else float(self.step_from)}


class AlgebraicLoopError(BlockRuntimeError):
    """An algebraic loop's equations were not solved at an output pass.

    Attributes
    ----------
    loop : str
        Its cycle of ``block.port`` names.
    residual : float
        The largest ``|F(z) - z|`` left.
    iterations : int
        Newton iterations done.
    """

    def __init__(self, message, *, loop, residual, iterations, time):
        super().__init__(message, time=time)
        self.loop, self.residual, self.iterations = loop, residual, iterations

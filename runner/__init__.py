"""simwire: block diagrams and FMU co-simulation for control engineers.

Typical use::

    import simwire
    result = simwire.simulate("diagrams/motor_pid.yaml", set={"pid.kp": 12})
    result.plot()
"""

from importlib.metadata import PackageNotFoundError, version as _version

from .errors import (BlockRuntimeError, DiagramError, ExpressionError, FMUError,
                     NonFiniteError, SimulationInterrupted, SimwireError, SimwireWarning)

try:
    __version__ = _version("simwire")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"

__all__ = ["BlockRuntimeError", "DiagramError", "ExpressionError", "FMUError", "NonFiniteError",
           "SimulationInterrupted", "SimwireError", "SimwireWarning", "load", "compile_diagram", "simulate", "__version__"]


def load(path, overrides=None):
    """Load a diagram file (see :func:`simwire.diagram.load_diagram`)."""
    from .diagram import load_diagram
    return load_diagram(path, overrides=overrides)


def compile_diagram(diagram, **options):
    """Compile a loaded diagram into a runnable model (see :func:`simwire.compiler.compile`)."""
    from .compiler import compile as _compile
    return _compile(diagram, **options)


def simulate(path, *, set=None, sweep=None, out_dir=None, quiet=True, **options):
    """Load, compile and run a diagram file; return its :class:`simwire.results.Result`."""
    from .compiler import compile as _compile
    from .diagram import load_diagram
    from .sweep import parse_sweeps
    diagram = load_diagram(path, overrides=set)
    batch = parse_sweeps(sweep or [])
    model = _compile(diagram, batch=batch, **options)
    return model.run(out_dir=out_dir, quiet=quiet)

"""simwire: block diagrams and FMU co-simulation for control engineers.

Typical use::

    import simwire
    result = simwire.simulate("diagrams/motor_pid.yaml", overrides={"pid.kp": 12})
    result.plot()
    frame = result.to_pandas()          # needs pandas

Top-level names: :func:`load`, :func:`compile_diagram`, :func:`simulate`, the compiled
:class:`Model` (:class:`simwire.master.Model`), the run's :class:`Result`
(:class:`simwire.results.Result`) and the exceptions.  ``Model`` and ``Result`` are
imported on first use, so ``import simwire`` stays cheap.
"""

from importlib.metadata import PackageNotFoundError, version as _version

from .errors import (BlockRuntimeError, DiagramError, ExpressionError, FMUError,
                     NonFiniteError, SimulationInterrupted, SimwireError, SimwireWarning)

try:
    __version__ = _version("simwire")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"

__all__ = ["BlockRuntimeError", "DiagramError", "ExpressionError", "FMUError", "NonFiniteError",
           "SimulationInterrupted", "SimwireError", "SimwireWarning", "Model", "Result", "load",
           "compile_diagram", "simulate", "__version__"]

#: top-level name -> module holding it, imported on first access (PEP 562)
_LAZY = {"Model": "master", "Result": "results"}

#: :meth:`simwire.master.Model.run` options that :func:`simulate` forwards
_RUN_OPTIONS = ("record_every", "states", "nonfinite", "csv")


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'simwire' has no attribute {name!r}")
    from importlib import import_module
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def load(path, overrides=None):
    """Load a diagram file.

    Parameters
    ----------
    path : str or Path
        The YAML file, or the name of a diagram shipped with simwire (``"motor_pid"``).
    overrides : dict, optional
        ``{"block.param": value, "time.stop": value, "PARAM": value}``, as
        ``simwire run --set`` takes them (see :func:`simwire.diagram.load_diagram`).

    Returns
    -------
    simwire.diagram.Diagram
        The loaded, flattened diagram: give it to :func:`compile_diagram` or :func:`simulate`.

    Raises
    ------
    DiagramError
        Every problem of the file, with its file:line.
    """
    from .diagram import load_diagram
    return load_diagram(path, overrides=overrides)


def compile_diagram(diagram, **options):
    """Compile a loaded diagram into a runnable model (see :func:`simwire.compiler.compile`).

    Parameters
    ----------
    diagram : simwire.diagram.Diagram
        From :func:`load`.
    **options
        ``batch``, ``solver``, ``fuse``, ``collapse``, ``engine``, ``warn`` of
        :func:`simwire.compiler.compile`.

    Returns
    -------
    Model
    """
    from .compiler import compile as _compile
    return _compile(diagram, **options)


def simulate(diagram, *, overrides=None, sweep=None, out_dir=None, quiet=True, record_every=1,
             states=False, nonfinite="raise", csv=None, **options):
    """Load (unless already loaded), compile and run a diagram.

    Parameters
    ----------
    diagram : str, Path or simwire.diagram.Diagram
        A diagram file, the name of a shipped diagram (``"motor_pid"``), or a diagram
        :func:`load` returned.
    overrides : dict, optional
        ``{"block.param": value, "time.stop": value, ...}`` applied while loading, the
        same argument as :func:`load`'s.  A diagram that is already loaded has had its
        overrides: pass them to :func:`load` instead.
    sweep : list of str, optional
        ``["block.param=VALUES", ...]`` as ``simwire run --sweep`` takes them: the runs
        form one batch (every combination of several sweeps).
    out_dir : str or Path, optional
        Write ``results.csv``, ``results.npz`` and ``meta.json`` there (default: nothing
        is written).
    quiet : bool
        No progress bar (default True).
    record_every : int
        Record every n-th step only.
    states : bool
        Also record every block's states (``block.x``, ``block.xd``).
    nonfinite : {"raise", "keep"}
        Stop at the first NaN or inf (default), or let it run on in the members that
        produce it.
    csv : bool, optional
        Write ``results.csv`` into ``out_dir`` (default: for at most
        :data:`simwire.results.CSV_AUTO_COLUMNS` columns).
    **options
        Compile options of :func:`simwire.compiler.compile`: ``solver``, ``fuse``,
        ``collapse``, ``engine``, ``warn``.  ``set=`` is the deprecated name of
        ``overrides=``.

    Returns
    -------
    Result
        The run's results (the run options are those of :meth:`Model.run`).

    Raises
    ------
    TypeError
        An unknown keyword argument; ``overrides=`` and ``set=`` together; overrides
        for a diagram that is already loaded; ``diagram`` neither a path nor a diagram.
    DiagramError
        A bad diagram, override or sweep.

    Warns
    -----
    DeprecationWarning
        For ``set=``: use ``overrides=``.

    Examples
    --------
    >>> result = simwire.simulate("motor_pid", overrides={"time.stop": 0.1})  # doctest: +SKIP
    >>> result["rec.angle"]  # doctest: +SKIP
    """
    from .diagram import overrides_argument
    overrides = overrides_argument(overrides, options.pop("set", None), "simulate")
    import inspect
    from os import PathLike

    from .compiler import compile as _compile
    from .diagram import Diagram, load_diagram
    from .sweep import parse_sweeps
    allowed = [p for p in inspect.signature(_compile).parameters if p not in ("diagram", "batch")]
    unknown = [k for k in options if k not in allowed]
    if unknown:
        raise TypeError(f"simulate() got unexpected keyword argument(s) "
                        f"{', '.join(map(repr, unknown))}; compile options are "
                        f"{', '.join(allowed)}, run options {', '.join(_RUN_OPTIONS)}")
    if isinstance(diagram, Diagram):
        if overrides:
            raise TypeError(f"simulate(): diagram {diagram.name!r} is already loaded, so "
                            f"overrides= cannot apply; pass them to simwire.load(path, "
                            f"overrides=...) or give simulate() the path")
    elif isinstance(diagram, (str, PathLike)):
        diagram = load_diagram(diagram, overrides=overrides)
    else:
        raise TypeError(f"simulate() takes a diagram path, a shipped diagram's name or a loaded "
                        f"diagram (simwire.load), not {type(diagram).__name__}")
    batch = parse_sweeps(sweep or [])
    model = _compile(diagram, batch=batch, **options)
    return model.run(out_dir=out_dir, quiet=quiet, record_every=record_every, states=states,
                     nonfinite=nonfinite, csv=csv)

"""The ``simwire`` command line.

Exit codes: 0 success, 1 a run that failed (results up to the failure are kept),
2 bad input (diagram, parameters, options, an output path that cannot be written, a
result folder another run is writing), 130 interrupted (Ctrl-C), 143 terminated
(SIGTERM: 128 + 15, what ``timeout`` and schedulers expect); interrupted and terminated
runs keep their results and ``meta.json`` like failed ones.  Output cut short by its
reader (``simwire blocks | head -1``: a closed pipe) is no error: the command stops
quietly with exit code 0.

``-v``/``-vv``/``--log-level LEVEL`` (before or after the command) show simwire's Python
log records (``simwire.*``, FMU messages under ``simwire.fmu``) on stderr.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import textwrap
from pathlib import Path

import numpy as np

from . import __version__
from .errors import DiagramError, SimulationInterrupted, SimwireError
from .results import CSV_AUTO_COLUMNS, OutputPathError, os_reason

EPILOG = """\
examples:
  simwire run motor_pid                          run a shipped diagram, results in out/motor_pid
  simwire run diagrams/motor_pid.yaml -o out/a --plot
  simwire run motor_pid --set pid.kp=12 --set time.stop=2
  simwire run motor_pid --sweep "pid.kp=linspace(1, 20, 100)"   100 gains in ONE vectorized run
  simwire run motor_pid --sweep pid.kp=1:0.5:20  kp = 1, 1.5, ..., 20 (start:step:stop, as MATLAB)
  simwire run motor_pid --sweep pid.kp=[5,10] --sweep pid.kd=0.2:0.2:0.6   a 2x3 grid
  simwire run motor_pid --sets gains.csv         one batch member per CSV row (header: block.param)
  simwire run diagrams/bldc_adaptive.yaml --monte-carlo "plant.p=normal(1, 0.2)x200" --seed 1
  simwire run motor_pid --sweep "pid.kp=linspace(1, 20, 2000)" --workers 4   on 4 local Dask workers -> results.zarr
  simwire workbench diagrams                     the browser workbench over a folder of diagrams
  simwire check diagrams/motor_pid.yaml          validate only
  simwire blocks                                 every block type with ports and parameters
  simwire blocks control.pid                     one block type in full
  simwire draw motor_pid -o motor_pid.svg        the block diagram as a picture
  simwire report motor_pid                       HTML + Markdown report (drawing, plots, tables)
  simwire linearize motor_pid --input motor.voltage --output motor.angle
  simwire design pd --plant "3.492/s^2" --dt 1/69.9 --hold foh --overshoot 20 --rise-time 0.041
  simwire export-fmu diagrams/motor_pid.yaml --block motor --backend c -o motor.fmu
  simwire -v run motor_pid                       also show log messages (FMUs' included); -vv all
each command has its own --help with more examples.
"""


def _parse_set(items) -> dict:
    from .yamlio import load_text
    overrides = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise DiagramError(f"--set {item!r}: expected NAME=VALUE (e.g. pid.kp=300 or time.stop=2)")
        parsed = load_text(value) if value.strip() else None
        if parsed is None:
            raise DiagramError(f"--set {item!r}: no value after '='")
        overrides[key.strip()] = parsed
    return overrides


def _batch(args):
    from .sweep import combine, parse_sweeps, read_parameter_sets
    batch = parse_sweeps(args.sweep or [])
    if args.sets:
        batch = combine(batch, read_parameter_sets(args.sets))
    return batch


def _compile(args, batch=None):
    from .compiler import compile as compile_model
    from .diagram import load_diagram
    diagram = load_diagram(args.diagram, overrides=_parse_set(args.set))
    model = compile_model(diagram, batch=batch, solver=getattr(args, "solver", None),
                          fuse=False if getattr(args, "no_fuse", False) else None,
                          engine=getattr(args, "engine", None), warn=False)
    for problem in model.warnings:  # printed here, once, rather than as Python warnings
        print(f"simwire: warning: {problem}", file=sys.stderr)
    if getattr(args, "isolate_fmus", False):  # every FMU block in its own worker process
        from simwire.fmus.isolated import isolate_fmus; isolate_fmus(model)  # noqa: E702
    if getattr(args, "fmu_log", False):  # every FMU instantiated with loggingOn, its messages shown
        from simwire.fmus.fmu_block import log_fmus; log_fmus(model)  # noqa: E702
    return model


def cmd_run(args) -> int:
    from contextlib import ExitStack
    from .results import OutputLock
    with ExitStack() as held:
        out_dir = Path(args.output) if args.output else None
        if out_dir is not None:  # a bad or busy folder stops us before the compile
            held.enter_context(OutputLock(out_dir))
        if _population_options(args):  # --workers, --scheduler, --chunk, --store, --statistics
            return _run_population(args, out_dir, held)
        model, extra = _run_model(args)
        if out_dir is None:
            out_dir = Path("out") / model.diagram.name
            held.enter_context(OutputLock(out_dir))
        if args.plot:
            _check_plot_path(out_dir / "plot.png")
        if model.engine == "python" and model.requested_engine == "auto":  # once: why it is slower
            print(f"simwire: note: running on the Python engine: {model.engine_reason}", file=sys.stderr)
        try:
            # in a batch a failing member is stopped alone unless --fail-fast
            failures = "alone" if model.batch > 1 and not args.fail_fast else "stop"
            result = model.run(out_dir=out_dir, quiet=args.quiet, record_every=args.every,
                               states=args.states, csv=args.csv, extra_meta=extra, failures=failures)
        except SimwireError as exc:
            if not hasattr(exc, "result"):  # not raised by the run itself (bad input): main() says it
                raise
            return _run_failed(exc, out_dir)
        _print_run(result, out_dir, args)
        ended = result.meta.get("terminated_by") or {}
        if ended.get("block"):  # an FMU ended the run: a normal end, exit 0
            print(f"simwire: note: the run ended early: {result.meta.get('reason')}", file=sys.stderr)
        if result.meta.get("failures"):
            print(f"simwire: note: {result.meta['members_failed']} of {model.batch} members failed alone, "
                  f"the others completed (meta.json: failures; --fail-fast stops at the first)", file=sys.stderr)
        if args.plot and result.names:
            return _write_plot(result, out_dir)
    return 0


def _run_model(args):
    """The compiled model of ``simwire run`` and what meta.json records beyond it."""
    batch, extra = _run_batch(args)
    return _compile(args, batch), extra


def _run_batch(args):
    """The population of ``simwire run`` (--sweep, --sets, --monte-carlo) and what
    meta.json records beyond the model (the Monte Carlo seed and distributions)."""
    batch, extra = _batch(args), {}
    if getattr(args, "monte_carlo", None):
        from .diagram import load_diagram
        from .montecarlo import draw_seed, monte_carlo_batch, monte_carlo_meta
        from .sweep import combine
        # without --seed, one is drawn and recorded: every run can be repeated
        seed = args.seed if args.seed is not None else draw_seed()
        diagram = load_diagram(args.diagram, overrides=_parse_set(args.set))
        batch = combine(batch, monte_carlo_batch(args.monte_carlo, diagram, seed=seed))
        extra["monte_carlo"] = monte_carlo_meta(args.monte_carlo, seed)
    return batch, extra


# ----------------------------------------------------------------------------- populations
#: traces (members x rows x columns x 8 bytes) past which a population run in chunks
#: (--chunk) writes DIR/results.zarr instead of results.npz (``--no-store``:
#: never); --workers/--scheduler always write it.  A plain batch (none of the population
#: options) runs as before: one batch, refused past ``$SIMWIRE_MAX_RECORD_GB``
STORE_AUTO_BYTES = 256 * 2**20
#: the run options that send a population through simwire.population.run_population
POPULATION_OPTIONS = ("workers", "scheduler", "chunk", "store", "statistics")


def _population_options(args) -> list:
    """The population options given (``--store`` counts, ``--no-store`` does not)."""
    given = [name for name in POPULATION_OPTIONS if getattr(args, name, None) not in (None, False)]
    return given


def _run_population(args, out_dir, held) -> int:
    """``simwire run`` of a population in chunks (simwire.population): in this process, on
    ``--workers N`` local Dask workers or on the cluster of ``--scheduler``."""
    from .diagram import load_diagram
    from .population import PopulationJob, run_population, statistics_spec
    from .results import OutputLock, clear_outputs
    given = _population_options(args)
    batch, extra = _run_batch(args)
    if batch.size <= 1 and not batch.values:
        options = ", ".join("--" + n.replace("_", "-") for n in given)
        raise DiagramError(f"{options}: needs a population to split; give --sweep, --sets or --monte-carlo")
    overrides = _parse_set(args.set)
    if out_dir is None:
        out_dir = Path("out") / load_diagram(args.diagram, overrides=overrides).name
        held.enter_context(OutputLock(out_dir))
    distributed = bool(args.workers or args.scheduler)
    spec = statistics_spec(args.statistics) if args.statistics is not None else None
    job = PopulationJob.create(args.diagram, overrides, bundle=distributed, solver=args.solver,
                               engine=args.engine, fuse=False if args.no_fuse else None,
                               record_every=args.every, states=args.states, statistics=spec,
                               failures="stop" if args.fail_fast else "alone",
                               isolate_fmus=args.isolate_fmus, fmu_log=args.fmu_log)
    store = args.store if args.store is not None else \
        distributed or (spec is None and _population_trace_bytes(job, batch) > STORE_AUTO_BYTES)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_outputs(out_dir)
    if not store and (out_dir / "results.zarr").is_dir():  # an earlier population's store
        import shutil
        shutil.rmtree(out_dir / "results.zarr")
    population = run_population(job, batch, scheduler=args.scheduler, workers=args.workers, chunk=args.chunk,
                                store=out_dir / "results.zarr" if store else None,
                                progress=not args.quiet and sys.stderr.isatty(), extra_meta=extra)
    files = _write_population_files(population, out_dir, args)
    print(population.summary())
    if getattr(args, "monte_carlo", None):
        _print_population_envelopes(population)
        print(f"  seed: {population.meta['monte_carlo']['seed']} (--seed repeats these members)")
    print(f"  written: {', '.join(str(out_dir / f) for f in files)}")
    if args.plot and population.status != "interrupted":
        if population.traces is None:
            print("  no plot: the traces are in results.zarr (simwire.results.Result.read reads them)")
        elif _write_plot(population.result(), out_dir):
            return 1
    if population.failures and population.status == "completed":
        print(f"simwire: note: {len(population.failures)} of {batch.size} members failed alone, the others "
              f"completed (meta.json: failures; --fail-fast stops at the first)", file=sys.stderr)
    if population.status == "interrupted":
        print(f"simwire: run interrupted: {population.meta.get('reason')}", file=sys.stderr)
        return 130
    if population.status != "completed":
        print(f"simwire: run failed: {population.meta.get('reason')} (finished chunks kept in {out_dir})",
              file=sys.stderr)
        return 1
    return 0


def _print_population_envelopes(population) -> None:
    """The Monte Carlo table of max |signal| over the run across the members (from the
    statistics' member summaries, or the traces kept in memory; a store is not read back)."""
    from .montecarlo import envelope_table, format_table, statistics_envelope_table
    title = "max |signal| over the run, across members"
    if population.statistics is not None:
        print(format_table(statistics_envelope_table(population.statistics), title + " that completed"))
    elif population.store is None and population.traces is not None:
        result = population.result()
        print(format_table(envelope_table(result, result.names), title))


def _population_trace_bytes(job, batch) -> int:
    from .population import describe
    _model, times, specs = describe(job)
    return 8 * len(times) * batch.size * max(1, sum(w for _n, w, _u in specs))


def _write_population_files(population, out_dir, args) -> list:
    """results.npz (and results.csv when small), or statistics.npz, next to meta.json;
    the store (results.zarr) is written already.  The files written, meta.json last."""
    from .results import write_atomic, write_meta_file
    files = ["results.zarr"] if population.store is not None else []
    if population.store is None and population.traces is not None:
        result = population.result()
        result.to_npz(out_dir / "results.npz")
        files.append("results.npz")
        columns = sum(math.prod(result.signal(n).shape[1:]) for n in result.names)
        if args.csv or (args.csv is None and columns <= CSV_AUTO_COLUMNS):
            result.to_csv(out_dir / "results.csv")
            files.append("results.csv")
    elif population.store is None and population.statistics is not None:
        arrays = population.statistics.to_arrays()
        write_atomic(out_dir / "statistics.npz", lambda f: np.savez(f, **arrays))
        files.append("statistics.npz")
    population.meta["files"] = files + ["meta.json"]
    write_meta_file(out_dir / "meta.json", population.meta)
    return files + ["meta.json"]


def percentages(text) -> tuple:
    """Quantiles in percent, comma-separated (``5,50,95``): each from 0 to 100."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) and 0 <= v <= 100 for v in values):
        raise argparse.ArgumentTypeError(f"expected percentages from 0 to 100 separated by commas "
                                         f"(5,50,95), got {_shown(text)}")
    return values


def add_population_options(parser) -> None:
    """``--statistics`` and ``--fail-fast`` of a command that runs batches (run, report)."""
    parser.add_argument("--statistics", nargs="?", const=(5.0, 50.0, 95.0), type=percentages, metavar="Q,...",
                        help="record statistics across the members instead of traces: mean, std, min, max "
                             "and these quantiles in percent per recorded step (default 5,50,95)")
    parser.add_argument("--fail-fast", action="store_true",
                        help="stop a batch at its first failing member (default: a member that fails or goes "
                             "non-finite is stopped alone and reported, the others run on)")


#: most local worker processes ``--workers`` starts (run, tune): each is a Python with
#: numpy; more only thrash the machine
MAX_WORKERS = 256


def worker_count(text) -> int:
    """A number of local worker processes, 1 to :data:`MAX_WORKERS` (``--workers``)."""
    value = positive_int(text)
    if value > MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_WORKERS} local worker processes, got {value} "
                                         f"(use --scheduler for a cluster)")
    return value


def _check_plot_path(png: Path):
    if png.is_dir():
        raise OutputPathError(f"cannot write the plot {png}: it is a folder")


def _run_failed(exc, out_dir) -> int:
    result = getattr(exc, "result", None)
    kept = f" ({len(result.time)} samples up to t = {result.time[-1]:g} s kept in {out_dir})" \
        if result is not None and len(result.time) else ""
    print(f"simwire: run failed: {exc}{kept}", file=sys.stderr)
    if isinstance(exc, SimulationInterrupted):
        return 143 if getattr(exc, "signal", None) == "SIGTERM" else 130
    return 1


def _print_run(result, out_dir, args):
    print(result.summary())
    if getattr(args, "monte_carlo", None):
        from .montecarlo import envelope_table, format_table
        print(format_table(envelope_table(result, result.names), "max |signal| over the run, across members"))
        print(f"  seed: {result.meta['monte_carlo']['seed']} (--seed repeats these members)")
    files = result.meta.get("files", [])
    print(f"  written: {', '.join(str(out_dir / f) for f in files)}")
    if "results.csv" not in files:
        columns = sum(math.prod(result.signal(n).shape[1:]) for n in result.names)
        print(f"  no results.csv: {columns} columns is over {CSV_AUTO_COLUMNS} (--csv writes it)")


def _write_plot(result, out_dir) -> int:
    from .results import record_file
    png = out_dir / "plot.png"
    try:
        result.plot(file=png)
        record_file(out_dir, "plot.png")
    except OSError as exc:  # the results are on disk; only the picture is missing
        print(f"simwire: run done, but the plot failed: {_os_error(exc)}", file=sys.stderr)
        return 1
    print(f"  plot: {png}")
    return 0


def _os_error(exc: OSError) -> str:
    """``PATH: reason`` of an OSError (no traceback, no errno soup)."""
    names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
    reason = os_reason(exc)
    return f"{' -> '.join(names)}: {reason}" if names else reason


def cmd_check(args) -> int:
    model = _compile(args, _batch(args))
    n_blocks = len(model.graph.blocks)
    print(f"{args.diagram}: ok - {n_blocks} blocks, {len(model.graph.drivers)} connections, "
          f"{model.nx} continuous states, {model.n_steps} steps of {float(model.h):g} s, "
          f"batch {model.batch}")
    print("  order: " + " -> ".join(model.graph.order))
    return 0


def _block_lines(cls, full=False):
    lines = [f"{cls.type_name:<28} {cls.summary()}"]
    if not full:
        return lines
    import inspect
    doc = inspect.getdoc(cls) or ""
    body = "\n".join(doc.splitlines()[1:]).strip()
    if body:
        lines += ["", textwrap.indent(body, "  "), ""]
    lines.append(f"  kind: {cls.kind}")
    for title, ports in (("inputs", cls.inputs), ("outputs", cls.output_ports)):
        if ports:
            lines.append(f"  {title}:")
            for port in ports:
                width = "inherited" if port.width is None else port.width
                extra = ", optional" if port.optional else ""
                alias = f" (also: {', '.join(port.aliases)})" if port.aliases else ""
                unit = f" [{port.unit}]" if port.unit else ""
                lines.append(f"    {port.name}{alias}{unit}  width {width}{extra}  {port.doc}".rstrip())
        elif title == "inputs" and cls.variadic_inputs:
            lines.append("  inputs: any name you wire to it")
        else:
            names = _default_ports(cls, title)
            if names:
                lines.append(f"  {title} (set by the parameters; with the defaults): {', '.join(names)}")
    if cls.params:
        lines.append("  parameters:")
        for prm in cls.params:
            default = "required" if prm.required else repr(prm.default)
            unit = f" [{prm.unit}]" if prm.unit else ""
            choices = f" one of {', '.join(map(str, prm.choices))};" if prm.choices else ""
            lines.append(f"    {prm.name}{unit} ({prm.kind}, default {default}){choices}  {prm.doc}".rstrip())
    return lines


def _default_ports(cls, title):
    """Port names of an instance with default parameters (for blocks whose ports vary)."""
    try:
        blk = cls("example", {})
    except (DiagramError, TypeError, ValueError):
        return []
    return blk.input_names() if title == "inputs" else blk.output_names()


def cmd_blocks(args) -> int:
    from .block import registry
    types = registry()
    if args.type:
        cls = types.get(args.type)
        if cls is None:
            import difflib
            close = difflib.get_close_matches(args.type, list(types), n=3)
            raise DiagramError(f"unknown block type '{args.type}'" +
                               (f"; did you mean {', '.join(close)}?" if close else ""))
        print("\n".join(_block_lines(cls, full=True)))
        return 0
    for name in sorted(n for n, cls in types.items() if args.all or not cls.internal):
        print("\n".join(_block_lines(types[name], full=args.long)))
        if args.long:
            print()
    return 0


def cmd_schema(args) -> int:
    """``simwire schema``: the diagrams' JSON Schema to stdout or ``-o FILE``, or ``--check``."""
    from .diagram_schema import schema_text
    text = schema_text()
    if args.check is not None:
        return _check_schema(text, None if args.check is True else args.check)  # True: shipped
    if not args.output:
        sys.stdout.write(text)
        return 0
    with open(args.output, "w", encoding="utf-8", newline="\n") as out:
        out.write(text)
    print(f"wrote {args.output}")
    return 0


def _check_schema(text, against) -> int:
    """0 if file ``against`` (None: the shipped schema) holds ``text``, else 1 and one line
    naming the command that regenerates it."""
    from .diagram_schema import REGENERATE, shipped_schema_text
    # bytes decoded leniently: a file that is no UTF-8 text differs, it is no crash
    found = Path(against).read_bytes().decode("utf-8", "replace") if against else shipped_schema_text()
    name = against or "the shipped diagram.schema.json"
    if found.replace("\r\n", "\n") != text:  # a CRLF checkout holds the same schema
        command = f"simwire schema -o {against}" if against else REGENERATE
        print(f"simwire: error: {name} differs from what the loader and the block types "
              f"registered now give; regenerate it with: {command}", file=sys.stderr)
        return 1
    print(f"{name}: up to date")
    return 0


SCHEMA_EPILOG = """\
examples:
  simwire schema -o diagram.schema.json     the schema, for your editor
  simwire schema --check                    is the shipped schema up to date? (exit 1 if not)
  simwire schema --check my.schema.json     compare another file
then, as the first line of a diagram (VS Code's YAML extension, or any yaml-language-server):
  # yaml-language-server: $schema=diagram.schema.json
and the editor completes block types and their parameters, and marks unknown ones.
the schema knows the block types registered when it is made: simwire's and the installed
plug-ins' (entry points simwire.blocks); make it again after installing a plug-in.
"""


# ----------------------------------------------------------------------------- option values
# argparse ``type=`` functions: each takes the option's text and returns its value, or
# raises argparse.ArgumentTypeError -- an argparse error (exit 2, the option named, no
# traceback) before any work starts.

#: the largest count or stride an option takes (numpy's int64: they become array sizes)
MAX_COUNT = 2**63 - 1
#: seeds of numpy's generators: non-negative, up to the 128 bits a SeedSequence pools
MAX_SEED = 2**128 - 1


def _shown(text) -> str:
    text = str(text)
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _whole(text, low, high, what) -> int:
    try:
        value = int(str(text).strip(), 10)
    except ValueError:  # also a number of more than 4300 digits
        raise argparse.ArgumentTypeError(f"expected {what}, got {_shown(text)}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"expected {what} from {low} to {high:.3g}, got {_shown(text)}")
    return value


def positive_int(text) -> int:
    """A whole number from 1 to :data:`MAX_COUNT` (``--every``, ``--workers``)."""
    return _whole(text, 1, MAX_COUNT, "a positive whole number")


def seed_int(text) -> int:
    """A random seed numpy accepts: a whole number from 0 to 2**128 - 1."""
    return _whole(text, 0, MAX_SEED, "a seed (a whole number >= 0)")


def finite_float(text) -> float:
    """A finite number (no nan, inf, or overflow such as 1e400)."""
    try:
        value = float(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {_shown(text)}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {_shown(text)}")
    return value


def positive_float(text) -> float:
    """A finite number > 0 (a time, a step, a tolerance)."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {_shown(text)}")
    return value


def nonnegative_float(text) -> float:
    """A finite number >= 0 (a gain of the root locus)."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {_shown(text)}")
    return value


def text_value(text) -> str:
    """A non-blank string (a file name, a block name, a port)."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("expected a non-empty value")
    if "\0" in str(text):
        raise argparse.ArgumentTypeError(f"a NUL character is not allowed in {_shown(text)}")
    return str(text)


#: sample times ``--dt`` takes, in s: beyond them discretizing any plant over- or underflows
SAMPLE_TIME_RANGE = (1e-12, 1e6)


def sample_time(text) -> str:
    """A sample time expression (``1/69.9``) whose value is in :data:`SAMPLE_TIME_RANGE`.

    The text itself is returned, so that the consumer keeps it exact; a text that is no
    expression is left to the consumer too, which says what is wrong with it.
    """
    from .expr import evaluate, to_float
    text = text_value(text)
    try:
        value = to_float(evaluate(text))
    except DiagramError:
        return text
    low, high = SAMPLE_TIME_RANGE
    if np.ndim(value) or not low <= value <= high:
        raise argparse.ArgumentTypeError(f"expected a sample time from {low:g} to {high:g} s, got {_shown(text)}")
    return text


def fraction(text) -> float:
    """A number strictly between 0 and 1 (a relative step)."""
    value = finite_float(text)
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1 (exclusive), got {_shown(text)}")
    return value


def population(text) -> int:
    """A batch size: a positive whole number whose members fit in memory."""
    from .compiler import BATCH_MEMBER_BYTES, check_batch_size
    value = positive_int(text)
    try:
        check_batch_size(value, BATCH_MEMBER_BYTES, "a population of this size")
    except DiagramError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def _add_model_options(p):
    p.add_argument("diagram", type=text_value,
                   help="diagram YAML file, or the name of a shipped diagram (motor_pid)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a value: block.param=V, time.stop=V, time.step=V or a diagram "
                        "parameter NAME=V (repeatable; V may be an expression like 1/69.9)")
    p.add_argument("--sweep", action="append", metavar="block.param=VALUES",
                   help="run a batch in one vectorized simulation: start:step:stop as in MATLAB "
                        "(1:0.5:20; the stop must be on the grid), \"linspace(start, stop, count)\" "
                        "(count values, both ends included) or [v1, v2, ...]; several --sweep form "
                        "a grid. (a:b:n used to mean n values from a to b: that is now "
                        "linspace(a, b, n).)")
    p.add_argument("--sets", type=text_value, metavar="CSV", help="parameter sets, one batch member per row; "
                                                 "header names block.param columns")
    p.add_argument("--solver", choices=("rk4", "heun", "euler", "expm"), help="override time.solver")
    p.add_argument("--engine", choices=("auto", "python", "native"),
                   help="override options.engine: 'native' runs the step loop as generated C "
                        "(accelerator mode; every block needs C), 'python' the Python master, "
                        "'auto' (default) native when possible")
    p.add_argument("--no-fuse", action="store_true",
                   help="integrate linear blocks one by one instead of as one state-space system")


#: the ``--log-level`` names, lowest first
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


def log_level(text) -> str:
    """A ``logging`` level name (case-insensitive), returned in capitals."""
    name = str(text).strip().upper()
    if name not in LOG_LEVELS:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(LOG_LEVELS)}, got {_shown(text)}")
    return name


def _add_logging_options(p, suffix=""):
    """``-v``/``--verbose`` and ``--log-level`` on parser ``p``; ``suffix`` keeps a
    subcommand's copies apart from the top level's (both are honoured, see :func:`_log_levels`)."""
    default = None if suffix else 0
    p.add_argument("-v", "--verbose", dest="verbose" + suffix, action="count", default=default,
                   help="show simwire's log messages on stderr: -v info and every message of "
                        "an FMU (logger simwire.fmu), -vv debug (default: warnings and errors only)")
    p.add_argument("--log-level", dest="log_level" + suffix, type=log_level, metavar="LEVEL",
                   help=f"the lowest level of log message shown: {', '.join(LOG_LEVELS)} "
                        "(overrides -v)")


class _StderrHandler(logging.StreamHandler):
    """A handler writing to the current ``sys.stderr`` (also when it is replaced later)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value):
        pass


#: the handler :func:`configure_logging` puts on the ``simwire`` logger (one, however often
#: :func:`main` runs in a process)
_HANDLER = _StderrHandler()
_HANDLER.setFormatter(logging.Formatter("%(name)s: %(levelname)s: %(message)s"))
# FMU messages logged with ``log: true`` / --fmu-log are printed on the terminal already
_HANDLER.addFilter(lambda record: not hasattr(record, "fmu_block"))


#: the levels of the loggers ``simwire`` and ``simwire.fmu`` before :func:`configure_logging`
_SAVED_LEVELS = [logging.NOTSET, logging.NOTSET]


def _log_levels(args):
    """``(level, fmu_level)`` that ``args`` ask for; ``(None, None)`` without -v and
    --log-level (logging left alone).  -v and -v after the command add up; a
    --log-level after the command wins over one before it, and either over -v."""
    level = getattr(args, "log_level_sub", None) or getattr(args, "log_level", None)
    if level:
        return getattr(logging, level), None
    count = (getattr(args, "verbose", 0) or 0) + (getattr(args, "verbose_sub", None) or 0)
    if not count:
        return None, None
    return (logging.INFO if count == 1 else logging.DEBUG), logging.DEBUG


def configure_logging(level, fmu_level=None) -> None:
    """Show records of the ``simwire`` loggers from ``level`` up on stderr.

    Parameters
    ----------
    level : int or None
        A ``logging`` level; None undoes what an earlier call did (the handler removed,
        the loggers' levels as they were before it) and otherwise leaves logging alone
        (Python's default: warnings and errors through ``logging.lastResort``).
    fmu_level : int, optional
        The level of the FMU messages' logger ``simwire.fmu`` (default ``level``); ``-v``
        makes it DEBUG, since an FMU's OK-status messages are logged at DEBUG.
    """
    logger, fmu = logging.getLogger("simwire"), logging.getLogger("simwire.fmu")
    if _HANDLER not in logger.handlers:
        if level is None:
            return
        _SAVED_LEVELS[:] = [logger.level, fmu.level]
        logger.addHandler(_HANDLER)
    elif level is None:
        logger.removeHandler(_HANDLER)
        logger.setLevel(_SAVED_LEVELS[0])
        fmu.setLevel(_SAVED_LEVELS[1])
        return
    logger.setLevel(level)
    fmu.setLevel(level if fmu_level is None else fmu_level)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="simwire", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Block diagrams and FMU co-simulation for control engineers: "
                    "YAML diagrams on a fixed-step master.", epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"simwire {__version__}")
    _add_logging_options(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="simulate a diagram and write results",
                         description="Simulate a diagram; write results.csv (up to "
                                     f"{CSV_AUTO_COLUMNS} columns unless --csv/--no-csv), results.npz "
                                     "and meta.json to -o DIR (default out/<diagram name>).",
                         formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    _add_model_options(run)
    run.add_argument("-o", "--output", type=text_value, metavar="DIR",
                     help="result folder (default out/<diagram name>)")
    run.add_argument("--plot", action="store_true", help="also write DIR/plot.png of every recorded signal")
    run.add_argument("--every", type=positive_int, default=1, metavar="N", help="record every N-th step only")
    run.add_argument("--states", action="store_true", help="also record every block's states (block.x)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.add_argument("--isolate-fmus", action="store_true", help="run every FMU in a worker process (as "
                     "isolate: true): a crash or hang in an FMU then ends the run as failed, results kept")
    run.add_argument("--fmu-log", action="store_true", help="instantiate every FMU with logging on (as "
                     "log: true) and show its log messages on the terminal (and the Python logger simwire.fmu)")
    csv = run.add_mutually_exclusive_group()
    csv.add_argument("--csv", dest="csv", action="store_const", const=True, default=None,
                     help=f"write DIR/results.csv also for a batch of more than {CSV_AUTO_COLUMNS} "
                          "columns (members x signal elements), which by default writes results.npz only")
    csv.add_argument("--no-csv", dest="csv", action="store_const", const=False,
                     help="write no results.csv (results.npz and meta.json only)")
    run.add_argument("--monte-carlo", action="append", metavar="block.param=DIST(a,b)xN",
                     help="N randomly perturbed members in one batched run: normal(mean, std) or "
                          "uniform(low, high) multiplying each element (normal+/uniform+ add); "
                          "prints min/percentile/max envelopes")
    run.add_argument("--seed", type=seed_int, default=None,
                     help="random seed of --monte-carlo (a whole number from 0 to 2**128 - 1)")
    pop = run.add_argument_group("populations in chunks (README: Populations on a cluster)")
    where = pop.add_mutually_exclusive_group()
    where.add_argument("--workers", type=worker_count, metavar="N",
                       help="split the population over N local worker processes (a Dask LocalCluster; "
                            f"at most {MAX_WORKERS})")
    where.add_argument("--scheduler", type=text_value, metavar="tcp://HOST:PORT",
                       help="split the population over the workers of a running Dask cluster")
    pop.add_argument("--chunk", type=positive_int, metavar="N",
                     help="members per chunk, each one batched simulation (default: 4 chunks per worker, "
                          "at least 64 members, at most 256 MB of traces)")
    pop.add_argument("--store", action=argparse.BooleanOptionalAction, default=None,
                     help="write the traces to DIR/results.zarr chunk by chunk (default: on with --workers/"
                          f"--scheduler, and for traces over {STORE_AUTO_BYTES // 2**20} MB with --chunk)")
    add_population_options(pop)
    run.set_defaults(func=cmd_run)

    check = sub.add_parser("check", help="load and compile a diagram without running it",
                           description="Validate a diagram: every problem is listed with file:line.")
    _add_model_options(check)
    check.set_defaults(func=cmd_check)

    blocks = sub.add_parser("blocks", help="list block types with their ports and parameters")
    blocks.add_argument("type", nargs="?", type=text_value, help="show one block type in full")
    blocks.add_argument("-l", "--long", action="store_true", help="ports and parameters of every type")
    blocks.add_argument("--all", action="store_true",
                        help="also the types simwire makes itself (fmu.export_input, inside exported FMUs)")
    blocks.set_defaults(func=cmd_blocks)

    schema = sub.add_parser("schema", help="write the JSON Schema of diagram files (editor completion)",
                            description="Write the JSON Schema (draft 2020-12) of diagram files, made "
                                        "from the loader and every registered block type (internal ones aside) with its "
                                        "parameters, units and defaults.",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=SCHEMA_EPILOG)
    target = schema.add_mutually_exclusive_group()
    target.add_argument("-o", "--output", type=text_value, metavar="FILE",
                        help="write the schema to FILE (default: standard output)")
    target.add_argument("--check", nargs="?", const=True, type=text_value, metavar="FILE",
                        help="compare with FILE (default: the schema shipped with simwire) and exit 1 "
                             "if it differs")
    schema.set_defaults(func=cmd_schema)
    from .cli_analysis import add_commands; add_commands(sub)  # noqa: E702 - linearize, rlocus, design
    from .cli_report import add_commands as _add_report; _add_report(sub)  # noqa: E702 - draw, report
    from .cli_tune import add_commands as _add_tune; _add_tune(sub)  # noqa: E702 - tune
    from .cli_workbench import add_commands as _add_workbench; _add_workbench(sub)  # noqa: E702 - workbench
    from .cli_fmu import add_commands as _add_fmu; _add_fmu(sub)  # noqa: E702 - export-fmu, validate-fmu
    for command in sub.choices.values():  # simwire run -v ... as well as simwire -v run ...
        _add_logging_options(command, suffix="_sub")
    return parser


def main(argv=None) -> int:
    """Run the ``simwire`` command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code (see the module's docstring); argparse's own errors exit 2 through
        ``SystemExit``.
    """
    try:
        try:
            return _main(argv)
        finally:  # a closed pipe shows here (also after --help), not at the interpreter's exit
            sys.stdout.flush()
    except BrokenPipeError as exc:
        if not _stdout_closed():  # some other pipe (an FMU worker's): a failure, said as one
            print(f"simwire: error: {_os_error(exc)}", file=sys.stderr)
            return 1
        _silence_stdout()  # the reader went away (| head): stop quietly; 0, not 141, so that
        return 0  # a `set -o pipefail` script does not fail on `simwire blocks | head`


def _stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (True where that cannot be asked)."""
    try:
        import select
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _fd, events in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows) or no file behind stdout
        return True


def _silence_stdout() -> None:
    """Point stdout at the null device, so that the interpreter's final flush of what is
    still buffered for a closed pipe raises no second BrokenPipeError at exit."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no real file behind stdout (a test's capture)
        pass


def _main(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(*_log_levels(args))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except BrokenPipeError:  # not bad input: main() ends quietly
        raise
    except DiagramError as exc:
        print(f"simwire: error: {exc}", file=sys.stderr)
        return 2
    except SimwireError as exc:
        print(f"simwire: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("simwire: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # an output path (or input file) the OS refused: bad input
        print(f"simwire: error: {_os_error(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

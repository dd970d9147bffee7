"""Sinks: blocks that take signals out of a diagram (record them, write them to a file,
end the run).  The master handles them itself (``Block.records``, ``Block.stops_run``):
they compute nothing, so they have no C of their own and cost nothing in a step."""

from __future__ import annotations

import re
from pathlib import Path

from simwire.block import Block, Param, Port

#: a file name without folder parts (``sink.to_file`` writes into the run's folder only)
_FILE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*\.(csv|npz)$")


class Recorder(Block):
    """Record every signal wired to it; the input name labels the column (``rec.knee``).

    Any input name may be wired (``- motor.angle -> rec.angle``).  Each recorded signal
    appears in the results as ``recorder.input`` (``recorder.input[i]`` for element ``i``
    of a vector, ``...@k`` for batch member ``k`` in CSV files).
    """

    type_name = "sink.recorder"
    variadic_inputs = True
    records = True
    feedthrough = False

    def configure(self, in_widths):
        return {}

    def check_widths(self, in_widths):
        return []

    def outputs(self, t, x, u, p):
        return ()


class ToFile(Recorder):
    """Write the signals wired to it to a file of their own (Simulink's To File).

    Like ``sink.recorder`` (any input name; the signals are in the run's results as
    ``block.input`` too), and when the run ends -- completed, stopped, or failed, with
    the rows recorded until then -- its signals alone are written, with ``time``, to
    ``file`` in the run's output folder (``out/<diagram>/`` for ``simwire run``): a CSV
    table as ``results.csv``, or an ``.npz`` of the same columns.  ``file`` is a file
    name without folders, so that a diagram writes only where its run writes.  A run
    without an output folder (the Python API without ``out_dir``) writes no file.

    Parameters
    ----------
    file : str
        ``name.csv`` or ``name.npz``.
    """

    type_name = "sink.to_file"
    params = (Param("file", kind="string", doc="file name in the run's output folder, .csv or .npz"),)

    def validate(self, p):
        if not _FILE_NAME.match(str(p.file)):
            raise self.error(f"file must be a file name ending in .csv or .npz, without folders "
                             f"(it is written into the run's output folder), got {p.file!r}")

    def finish(self, result, out_dir):
        """Write this block's columns (and time) to ``out_dir / file``."""
        if out_dir is None:
            return
        from simwire.results import Result, record_file
        names = [n for n in (f"{self.name}.{port}" for port in self.input_names()) if n in result.signals]
        own = Result(result.time, {n: result.signals[n] for n in names},
                     {n: result.units[n] for n in names if n in result.units},
                     batch_values=result.batch_values)
        path = Path(out_dir) / str(self.p.file)
        own.to_npz(path) if path.suffix == ".npz" else own.to_csv(path)
        result.meta["files"] = record_file(out_dir, path.name)


class Stop(Block):
    """End the run when its input becomes nonzero (Simulink's Stop Simulation).

    After each step's outputs (and that step's recording), a nonzero or NaN element of
    the input ends the run normally: the results end at that step (its row recorded
    when the step is one of the recorded ones), ``meta.json`` says ``status:
    terminated`` with ``terminated_by: {block, instance, time}``, and ``simwire run``
    exits 0 with a note.  In a batch the first member whose input becomes nonzero ends
    the run of every member (``instance`` names it, ``stop[3]``), as an FMU asking to
    terminate does.  The stepping API ends there too: ``Model.advance`` raises the
    :class:`~simwire.errors.SimulationTerminated` ``run`` ends with, the state complete
    at that step (``stops="ignore"`` steps on).  An FMU exported with the C back end
    whose blocks compute the input ends its simulation there too (FMI 2.0: ``fmi2DoStep``
    returns ``fmi2Discard`` and ``fmi2GetBooleanStatus(fmi2Terminated)`` is true, FMI 3.0:
    ``terminateSimulation``; :func:`simwire.fmus.export.watched_stops`); a Python FMU
    steps on (pythonfmu's binary has no way to report termination).
    """

    type_name = "sink.stop"
    inputs = (Port("in", None, doc="the run ends at the first step where an element is nonzero"),)
    stops_run = True
    feedthrough = False

    def configure(self, in_widths):
        return {}

    def outputs(self, t, x, u, p):
        return ()

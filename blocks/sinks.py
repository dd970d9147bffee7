"""Sinks: blocks that take signals out of a diagram."""

from __future__ import annotations

from simwire.block import Block


class Recorder(Block):
    """Record every signal wired to it; the input name labels the column (``rec.knee``).

    Any input name may be wired (``- motor.angle -> rec.angle``).  Each recorded signal
    appears in the results as ``recorder.input`` (``recorder.input[i]`` for element ``i``
    of a vector, ``...@k`` for batch member ``k`` in CSV files).
    """

    type_name = "sink.recorder"
    variadic_inputs = True
    feedthrough = False

    def configure(self, in_widths):
        return {}

    def check_widths(self, in_widths):
        return []

    def outputs(self, t, x, u, p):
        return ()

"""Recording a population as statistics while it runs (``Model.run(statistics=...)``).

A :class:`StatisticsStream` takes the place of the :class:`~simwire.results.ResultStream`
that keeps every recorded row: the engines write rows into a small window of rows (the
native engine a chunk of steps at a time, the Python engine row by row), and each full
window is folded into a :class:`simwire.stats.PopulationStatistics` across the members.
A population of any size then needs memory for its statistics (proportional to the
trace length) and one window, not members x trace.  The run's result has no traces:
``result.statistics`` holds the statistics, written to ``statistics.npz`` beside
``meta.json``.
"""

from __future__ import annotations

import numpy as np

from .results import Result, ResultStream

#: rows of the Python engine's window (the native engine's window is its chunk of steps)
PYTHON_WINDOW = 256


class StatisticsStream(ResultStream):
    """The recorded rows of a run folded into population statistics, window by window.

    Parameters
    ----------
    signals, batch, rows, out_dir, meta, batch_values, times
        As :class:`~simwire.results.ResultStream` (``times``: the master's record grid,
        required).
    spec : simwire.stats.StatisticsSpec
        Which statistics.
    """

    def __init__(self, signals, batch, rows, out_dir=None, meta=None, batch_values=None, times=None,
                 spec=None):
        from .stats import PopulationStatistics, StatisticsSpec
        self.spec = spec if spec is not None else StatisticsSpec()
        super().__init__(signals, batch, rows, out_dir, csv=False, meta=meta, batch_values=batch_values,
                         times=times)
        self.stats = PopulationStatistics(self.specs, rows, batch, self.spec, times=self.tbuf)
        self.base = 0  # the row buf[0] holds
        self.consumed = 0  # rows folded into the statistics

    def _allocate(self, rows, times):
        # a window of rows, not the whole run: :meth:`reserve` grows it to a native chunk
        return np.empty((PYTHON_WINDOW, self.batch, self.width)), times[:rows]

    def row(self, i: int) -> np.ndarray:
        if i - self.base >= len(self.buf):
            self._fold()
            self.base = i
        return self.buf[i - self.base]

    def reserve(self, first: int, end: int) -> int:
        self._fold()
        self.base = first
        if end - first > len(self.buf):
            self.buf = np.empty((end - first, self.batch, self.width))
        # the engine writes row r at address + r * batch * width: buf[0] is row `first`
        return self.buf.ctypes.data - first * self.batch * self.width * self.buf.itemsize

    def flush(self):
        """Nothing to stream: the statistics are written when the run ends."""

    def _fold(self):
        """Fold the complete rows still in the window into the statistics."""
        lo, hi = self.consumed, self.fill
        if hi <= lo:
            return
        data = self.buf[lo - self.base:hi - self.base]
        failed_row = np.full(self.batch, np.iinfo(np.int64).max)
        for member, row in self.failed.items():
            failed_row[member] = row
        alive = np.arange(lo, hi)[:, None] < failed_row[None, :]
        self.stats.add(lo, data, alive=alive, times=self.tbuf[lo:hi])
        self.consumed = hi

    def result(self, meta, batch_values=None) -> Result:
        self._fold()
        result = Result(self.tbuf[:self.fill], {}, {n: u for n, _w, u in self.specs}, meta,
                        batch_values or {})
        result.statistics = self.stats
        return result

    def _finish(self, meta, result) -> dict:
        meta["statistics"] = self.spec_meta()
        return super()._finish(meta, result)

    def _final_files(self, result) -> list:
        return [("statistics.npz", lambda f: np.savez(f, **self.stats.to_arrays()))]

    def spec_meta(self) -> dict:
        """What ``meta.json`` says of the statistics."""
        return {"quantiles": [float(q) for q in self.spec.quantiles], "grid": int(self.spec.grid),
                "bounds": {k: float(v) for k, v in dict(self.spec.bounds).items()}}

"""The events of a run: crossings and switches that blocks locate between steps.

A block that declares :attr:`simwire.block.Block.event_outputs` (``(kind, count output,
time output)``: ``discontinuity.hit_crossing``'s ``("crossing", "count", "time")``,
``discontinuity.relay``'s ``("switch", "count", "time")``) has both outputs recorded by
:meth:`simwire.master.Model.run` -- in either engine, as hidden columns: they are no
result signals, no ``results.csv``/``results.npz`` columns -- and every event is listed
in ``result.meta["events"]`` (``meta.json``), in time order::

    {"block": "hc", "kind": "crossing", "member": 0, "time": 0.5235987755982988}

(``"element": i`` too when the block is wider than one element).  An event is a step
where the count output went up; its ``time`` is the time output there (the instant the
block located between the previous hit and this one, not the step's time).  Ties in time
keep the order of the blocks in the diagram, then of the members.

- Every step is seen when every step is recorded (the default).  Recording every ``N``
  steps (``--every N``) sees the count and the time of the recorded rows only: a row
  whose count rose by more than one lists one event (the last, with its time), and the
  others are counted in ``meta["events_missed"]`` (``[{"block", "member", "events"}]``).
- At most :data:`MAX_EVENTS` are listed per block and member (the first ones); the
  ``meta["events_capped"]`` entries ``{"block", "member", "events"}`` give how many
  there were.
- A run that ends early (a fault, a stop block, Ctrl-C) lists the events of the rows it
  kept.  A run that keeps population statistics instead of traces lists none.
"""

from __future__ import annotations

import numpy as np

from .results import CSV_AUTO_COLUMNS, Result, ResultStream

#: events listed per block and batch member at most (the first ones; see the module doc)
MAX_EVENTS = 10_000


class EventLog:
    """The event-declaring blocks of a model, their hidden columns and, after a run, the
    events (:meth:`Model.run` makes one per run: :meth:`stream`, then :meth:`finish`)."""

    def __init__(self, model):
        self.model = model
        self.blocks = []  # (name, kind, count slot, time slot, width)
        for e in model.major:
            spec = getattr(e.block, "event_outputs", None)
            if not spec:
                continue
            kind, count, time = spec
            names = e.block.output_names()
            self.blocks.append((e.name, kind, e.outs[names.index(count)], e.outs[names.index(time)],
                                e.block.out_widths[count]))
        #: the ``(name, slot, width, unit)`` columns the run records after the model's own
        #: :attr:`~simwire.master.Model.recorded` (set by :meth:`stream`; none for a
        #: statistics run): the engines are given both lists, the model is not changed
        self.columns = []

    def stream(self, specs, batch, rows, out_dir=None, **kwargs) -> ResultStream:
        """The run's :class:`~simwire.results.ResultStream` (arguments as its), recording
        the event outputs too when there are any, as :attr:`columns` after the model's own
        recorded signals."""
        if not self.blocks:
            return ResultStream(specs, batch, rows, out_dir, **kwargs)
        hidden = []
        for name, _kind, count_slot, time_slot, width in self.blocks:
            hidden += [(f"{name}.<events:count>", count_slot, width, None),
                       (f"{name}.<events:time>", time_slot, width, None)]
        stream = _HiddenColumns(specs, len(self.model.recorded), [(n, w, u) for n, _s, w, u in hidden], batch,
                                rows, out_dir, **kwargs)
        self.columns = hidden
        return stream

    def finish(self, stream, meta: dict) -> None:
        """Put the events of the rows ``stream`` holds into ``meta`` (``events``, and
        ``events_missed`` / ``events_capped`` when there are such)."""
        if not self.blocks or not isinstance(stream, _HiddenColumns):
            return
        data = stream.hidden()                         # (rows, batch, 2 width per block)
        found, missed, capped = [], [], []
        col = 0
        for order, (name, kind, _c, _t, width) in enumerate(self.blocks):
            counts, times = data[:, :, col:col + width], data[:, :, col + width:col + 2 * width]
            col += 2 * width
            rises = np.diff(counts, axis=0, prepend=np.zeros((1,) + counts.shape[1:]))
            for b in range(counts.shape[1]):
                rows, elements = np.nonzero(rises[:, b, :] > 0)
                at = np.lexsort((elements, rows))
                rows, elements = rows[at], elements[at]
                lost = int(np.sum(rises[rows, b, elements] - 1.0))
                if lost:
                    missed.append({"block": name, "member": b, "events": lost})
                if len(rows) > MAX_EVENTS:
                    capped.append({"block": name, "member": b, "events": int(len(rows) + lost)})
                    rows, elements = rows[:MAX_EVENTS], elements[:MAX_EVENTS]
                for r, i in zip(rows.tolist(), elements.tolist()):
                    entry = {"block": name, "kind": kind, "member": b, "time": float(times[r, b, i])}
                    if width > 1:
                        entry["element"] = i
                    found.append((entry["time"], order, b, i, entry))
        found.sort(key=lambda item: item[:4])
        meta["events"] = [item[4] for item in found]
        if missed:
            meta["events_missed"] = missed
        if capped:
            meta["events_capped"] = capped


class _HiddenColumns(ResultStream):
    """A stream whose buffer rows hold hidden columns after the first ``own`` signals
    (where the engines record the event outputs): the rows are as wide as everything
    recorded (:attr:`width`, :attr:`buf`), the result, ``results.csv``, ``results.npz``
    and ``meta.json`` show the other signals only."""

    def __init__(self, specs, own, hidden, batch, rows, out_dir=None, csv=None, **kwargs):
        specs = list(specs)
        self._public = specs
        self._csv_choice = csv
        self._public_width = sum(w for _n, w, _u in specs)
        start = sum(w for _n, w, _u in specs[:own])
        self._hidden_cols = slice(start, start + sum(w for _n, w, _u in hidden))
        full = specs[:own] + list(hidden) + specs[own:]
        keep, col = [], 0
        for index, (_n, w, _u) in enumerate(full):
            if not own <= index < own + len(hidden):
                keep.extend(range(col, col + w))
            col += w
        self._keep = np.array(keep, dtype=np.intp)
        self._full, self._hidden_names = full, [n for n, _w, _u in hidden]
        super().__init__(full, batch, rows, out_dir, csv=csv, **kwargs)
        self.specs = self._public

    def _start(self):
        self.specs = self._public
        if self._csv_choice is None:  # the choice counts the columns written
            self.write_csv = self.batch * self._public_width <= CSV_AUTO_COLUMNS
        super()._start()

    def hidden(self) -> np.ndarray:
        """The hidden columns of the rows recorded, ``(rows, batch, width)``."""
        return self.buf[:self.fill, :, self._hidden_cols]

    def _member_major(self, data):
        return super()._member_major(data[:, :, self._keep])

    def result(self, meta, batch_values=None) -> Result:
        # the stream's own result over every column (views of the rows), less the hidden
        self.specs = self._full
        try:
            result = super().result(meta, batch_values)
        finally:
            self.specs = self._public
        for name in self._hidden_names:
            result.signals.pop(name, None)
            result.units.pop(name, None)
        return result

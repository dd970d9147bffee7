"""Members of a batch that fail alone (``Model.run(failures="alone")``).

In a population (a Monte Carlo sample, a sweep) one unstable plant should not end the
study: a member whose values go non-finite, or whose block fails, is stopped there and
recorded with its block, port, time and parameter values, and the other members run on.
Members are independent, so stopping one changes nothing in the others: the native
engine skips a failed member from its failure on; the Python engine, which steps every
member together, lets it run on as NaN and records nothing more of it.  Its recorded
rows from the failure on read NaN (statistics leave it out from there).  A block that
raises in the Python engine (rather than producing a non-finite value) fails the whole
batch there, since its numpy code serves every member at once; in the native engine
every block failure is a member's own.
"""

from __future__ import annotations

import numpy as np


class FailureLedger:
    """The members of one run that failed alone, in the order they failed.

    Parameters
    ----------
    batch : int
        Members of the run.
    stream : simwire.results.ResultStream
        Told of each failure (:meth:`~simwire.results.ResultStream.mark_failed`).
    values : dict
        ``{"block.param": [one value per member]}``: what each member ran with.
    labels : list of str, optional
        The members' labels (``pid.kp=2``, ``monte carlo 7``).
    """

    def __init__(self, batch, stream, values=None, labels=None):
        self.stream = stream
        self.values = values or {}
        self.labels = list(labels or [])
        self.failed = np.zeros(int(batch), dtype=bool)
        self.errors = []
        self.entries = []

    @property
    def all_failed(self) -> bool:
        return bool(self.failed.all())

    def record(self, member: int, error, row: int) -> None:
        """Member ``member`` failed with ``error`` (a :class:`~simwire.errors.SimwireError`
        naming block, port and time); its rows from ``row`` on have no values."""
        if self.failed[member]:
            return
        self.failed[member] = True
        self.stream.mark_failed(member, row)
        self.errors.append(error)
        self.entries.append(self.entry(member, error))

    def entry(self, member: int, error) -> dict:
        """What ``meta.json`` lists of one failed member."""
        time = getattr(error, "time", None)
        return {"member": int(member),
                "label": self.labels[member] if member < len(self.labels) else None,
                "time": None if time is None else float(time),
                "block": getattr(error, "block", None), "port": getattr(error, "port", None),
                "error": type(error).__name__, "reason": str(error),
                "parameters": {key: vals[member] for key, vals in self.values.items()
                               if member < len(vals)}}

    def meta(self) -> dict:
        """``{"members_failed": count, "failures": [entry, ...]}`` for ``meta.json``."""
        return {"members_failed": len(self.entries), "failures": list(self.entries)}

    def check_rows(self, model, rows, sig, X, t, row) -> None:
        """Record the members of ``rows`` ``(batch, ...)`` holding a non-finite value (the
        Python engine's check at a recorded row or after a step)."""
        bad = ~np.isfinite(rows.reshape(rows.shape[0], -1)).all(axis=1) & ~self.failed
        for b in np.flatnonzero(bad):
            member_sig = [s[b:b + 1] if s.shape[0] > 1 else s for s in sig]
            self.record(int(b), model.nonfinite_error(member_sig, X[b:b + 1], t), row)


def summary_lines(meta: dict, shown: int = 5) -> list[str]:
    """Lines for the terminal naming the failed members of a run's ``meta`` (none: [])."""
    entries = meta.get("failures") or []
    if not entries:
        return []
    members = meta.get("batch") or meta.get("members_total")
    of = f" of {members}" if isinstance(members, int) else ""
    lines = [f"  {len(entries)}{of} members failed (stopped alone, the others ran on):"]
    for e in entries[:shown]:
        label = f" ({e['label']})" if e.get("label") else ""
        lines.append(f"    member {e['member']}{label}: {e['reason']}")
    if len(entries) > shown:
        lines.append(f"    ... and {len(entries) - shown} more (meta.json lists every one)")
    return lines

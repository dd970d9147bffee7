"""Streaming, mergeable statistics of recorded signals across a population of members.

A Monte Carlo batch or a sweep of thousands of members is simulated in chunks of members
(possibly on different Dask workers) and each chunk is recorded in blocks of rows.  One
:class:`PopulationStatistics` accumulates one chunk block by block (:meth:`~PopulationStatistics.add`);
accumulators of disjoint member ranges are combined with :meth:`~PopulationStatistics.merge`
or :meth:`~PopulationStatistics.merged`, in any order and tree shape.  No member's time
history is kept: the memory depends on the rows, the columns and the members, not on
rows x members.

Layout.  A block is ``data`` of shape ``(R, B, W)``: ``R`` consecutive rows from the
absolute row ``row0``, the ``B`` members of the accumulator, the ``W`` columns of the
recorded signals (``specs``, a list of ``(name, width, unit)``, concatenated).  A value
is *valid* where its member is alive (``alive``, shape ``(R, B)``) and it is finite; every
statistic of a ``(row, column)`` cell is over its valid values only, and ``count`` says
how many there were.  Rows are indices: nothing is interpolated in time.

Algorithms and their accuracy
-----------------------------
count, mean, variance
    Per cell, a block's count, mean and sum of squared deviations M2 are computed
    exactly (two passes over the block's members); accumulators are combined with the
    parallel formula of Chan, Golub and LeVeque (``delta = mean_b - mean_a``,
    ``M2 = M2_a + M2_b + delta**2 n_a n_b / n``).  The result equals a two-pass
    computation over the whole population to rounding (about 1e-15 relative for data of
    one sign and scale).  ``std`` is the population standard deviation
    ``sqrt(M2 / count)`` (``ddof=0``, as :func:`numpy.std`).
min, max
    Exact.
quantiles (``p5``, ``p50``, ...)
    Every accumulator keeps, per cell, a summary: its values at the *knots*, the
    probabilities ``0, 1/(grid-1), ..., 1`` together with the requested quantiles
    ``q/100``, each the exact order-statistic quantile of its valid members
    (:func:`numpy.quantile`, method ``'linear'``).  An accumulator fed directly by
    :meth:`~PopulationStatistics.add` therefore reports the *exact* quantiles of its
    members.  Merging reads each part's summary as a piecewise-linear quantile function
    (equivalently a piecewise-linear CDF, with jumps at tied values), forms the
    count-weighted mixture of the parts' CDFs exactly and summarizes it again on the
    same knots; a merged accumulator reports the mixture's quantiles at the knots.

    Guaranteed accuracy, as a rank error ``e``: the reported ``p`` quantile ``v`` lies
    between the exact quantiles of the merged population at ``p - e`` and ``p + e``
    (:func:`numpy.quantile`, probabilities clipped to [0, 1]), with ::

        e <= D * delta + (P + 1) / N

    where ``delta <= 1/(grid-1)`` is the largest gap between knots, ``D`` the depth of
    the merge tree (one for ``merged(parts)`` of leaves, however many; each pairwise
    level adds one), ``P`` the number of leaf accumulators and ``N`` the cell's count.
    ``delta`` bounds the error of interpolating each summary between its knots (a
    monotone function and its chord stay in the same knot interval); ``(P + 1)/N`` is
    the largest difference between the linearly interpolated CDFs of the parts (each
    within ``1/n_i`` of its empirical CDF, weighted ``n_i/N``) and that of the whole.
    :meth:`~PopulationStatistics.quantile_rank_bound` returns this bound per cell (0
    where the quantiles are exact).  For smooth distributions the error is far smaller
    than the bound (the chord's error is second order in ``delta``): four merged chunks
    of 250 normal samples, ``grid=51``, are within 0.005 in rank (bound 0.025).

    Cost: a block sorts each cell's members, ``O(B log B)``; a merge evaluates every
    part's CDF at the union of the parts' knots, ``O(P**2 K)`` per cell, vectorized over
    all cells in cache-sized chunks (no loop over rows).
per member (:meth:`~PopulationStatistics.members_summary`)
    Exact: the last valid value, the largest ``|x|``, the RMS over the valid rows, the
    time of the first valid ``|x| > bound`` for signals given a bound, and the first
    invalid row.

Memory.  :attr:`~PopulationStatistics.nbytes` is ``8 * (T*W*(5 + K) + M*W*5 + 2*M)``
bytes for ``T`` rows, ``W`` columns, ``M`` members and ``K = len(knots) <= grid +
len(quantiles)`` knots: the five cell statistics (count, mean, M2, min, max), the
summary, and the five per-member arrays (final, max|x|, sum of squares, valid count,
first crossing) with the failed rows and member numbers.  With ``grid=51``, 1,000 rows
and 10 columns that is about 4.6 MB per accumulator, whatever the number of members;
10,000 members add 4 MB.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from numbers import Real

import numpy as np

from .errors import DiagramError

__all__ = ["StatisticsSpec", "PopulationStatistics"]

# union knots x cells per chunk when merging summaries: temporaries of about 1 MB stay in
# the cache (measured twice as fast as 8 MB chunks)
_MERGE_ELEMENTS = 1 << 17


@dataclass(frozen=True)
class StatisticsSpec:
    """What a :class:`PopulationStatistics` computes.

    Parameters
    ----------
    quantiles : tuple of float
        Percentages (0..100) reported as ``p{q:g}`` (``p5``, ``p50``, ``p95``).
    grid : int
        Number of evenly spaced probabilities ``0, 1/(grid-1), ..., 1`` of the
        mergeable quantile summary, at least 2; merged quantiles are accurate to about
        ``1/(grid-1)`` in rank (see the module notes).
    bounds : dict of str to float
        Signal name -> bound ``b`` (finite, >= 0): each member's first time with
        ``|value| > b`` is reported in ``members_summary()["first_cross"]``.
    """

    quantiles: tuple = (5.0, 50.0, 95.0)
    grid: int = 51
    bounds: dict = field(default_factory=dict)

    def __post_init__(self):
        # frozen: the normalized values are set once, here
        object.__setattr__(self, "quantiles", _checked_quantiles(self.quantiles))
        object.__setattr__(self, "grid", _checked_grid(self.grid))
        object.__setattr__(self, "bounds", _checked_bounds(self.bounds))

    @property
    def names(self) -> list:
        """The table names of the quantiles, ``p{q:g}``."""
        return [f"p{q:g}" for q in self.quantiles]

    @property
    def knots(self) -> np.ndarray:
        """The summary's probabilities: the grid and the requested quantiles, sorted."""
        # i/(grid-1) is correctly rounded, so 0.5 or 0.05 from the grid equal q/100
        grid = np.arange(self.grid) / (self.grid - 1)
        return np.unique(np.concatenate([grid, np.divide(self.quantiles, 100.0)]))

    def to_json(self) -> dict:
        """The spec as JSON-able values."""
        return {"quantiles": list(self.quantiles), "grid": self.grid, "bounds": dict(self.bounds)}


def _checked_quantiles(quantiles) -> tuple:
    """``quantiles`` as a tuple of floats in [0, 100] with distinct names."""
    if isinstance(quantiles, (str, bytes, dict)) or np.ndim(quantiles) != 1:
        raise DiagramError(f"statistics: quantiles must be a list of percentages, got {quantiles!r}")
    values = []
    for q in quantiles:
        if isinstance(q, bool) or not isinstance(q, Real) or not 0.0 <= float(q) <= 100.0:
            raise DiagramError(f"statistics: quantile {q!r} is not a percentage in 0..100")
        values.append(float(q))
    names = [f"p{q:g}" for q in values]
    if len(set(names)) != len(names):
        raise DiagramError(f"statistics: quantiles {values} repeat a name ({', '.join(names)})")
    return tuple(values)


def _checked_grid(grid) -> int:
    """``grid`` as an int >= 2."""
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 2:
        raise DiagramError(f"statistics: grid must be an integer of at least 2 (the probabilities "
                           f"0 and 1 and those between), got {grid!r}")
    return int(grid)


def _checked_bounds(bounds) -> dict:
    """``bounds`` as a dict of str to finite float >= 0."""
    if not isinstance(bounds, dict):
        raise DiagramError(f"statistics: bounds must be a dict of signal name -> bound, got {bounds!r}")
    checked = {}
    for name, b in bounds.items():
        if not isinstance(name, str):
            raise DiagramError(f"statistics: bound names must be signal names, got {name!r}")
        if isinstance(b, bool) or not isinstance(b, Real) or not math.isfinite(b) or b < 0:
            raise DiagramError(f"statistics: the bound of {name!r} must be a finite number >= 0, got {b!r}")
        checked[name] = float(b)
    return checked


class PopulationStatistics:
    """Statistics across members of recorded signals, fed in row blocks and mergeable.

    Parameters
    ----------
    specs : list of (name, width, unit)
        The recorded signals; their widths concatenated are the ``W`` columns.
    rows : int
        Recorded rows of the run, ``T``.
    members : int
        Members this accumulator covers (every block has them all).
    spec : StatisticsSpec, optional
        Quantiles, summary grid and bounds.
    member0 : int, optional
        Population index of the first member.
    times : array_like of shape (T,), optional
        Times of the rows, for first-crossing times when :meth:`add` is given none.

    Attributes
    ----------
    member : ndarray of int, shape (M,)
        The population indices of the members covered, increasing.
    next_row : int
        The row the next :meth:`add` starts at (rows added so far).
    depth, leaves : int
        Merge-tree depth (0: fed directly, quantiles exact) and number of leaf
        accumulators merged into this one.

    Notes
    -----
    The algorithms, their accuracy and the memory are described in :mod:`simwire.stats`.
    The raw state (``count``, ``mean``, ``m2``, ``min``, ``max``, ``summary`` and the
    per-member sums) is what :meth:`to_arrays` stores; read results with :meth:`table`,
    :meth:`signal` and :meth:`members_summary`.
    """

    _CELL = ("count", "mean", "m2", "min", "max")
    _MEMBER = ("final", "max_abs", "sumsq", "nvalid", "first_cross")
    #: every array of the state (:meth:`to_arrays`)
    _STATE = _CELL + ("summary",) + _MEMBER + ("failed_row", "member")

    def __init__(self, specs, rows, members, spec=StatisticsSpec(), member0=0, times=None):
        if not isinstance(spec, StatisticsSpec):
            raise DiagramError(f"statistics: spec must be a StatisticsSpec, got {type(spec).__name__}")
        self._layout(specs, rows, spec, times)
        members = _count("members", members, 1)
        self.member = np.arange(members, dtype=np.int64) + _count("member0", member0, 0)
        self._allocate()

    def _layout(self, specs, rows, spec, times):
        """The signals, rows, spec and times; no rows added, a leaf (before any array)."""
        self.specs, self.spec = _checked_specs(specs), spec
        self.rows = _count("rows", rows, 0)
        self.width = sum(w for _, w, _ in self.specs)
        self.times = None if times is None else _checked_times(times, self.rows, "times")
        self._bound_columns = self._bounds_per_column()
        self.next_row, self.depth, self.leaves = 0, 0, 1

    # ------------------------------------------------------------------ set-up
    def _bounds_per_column(self) -> np.ndarray:
        """Per column the bound of its signal, inf (never crossed) where none was given."""
        names = [n for n, _, _ in self.specs]
        unknown = sorted(set(self.spec.bounds) - set(names))
        if unknown:
            raise DiagramError(f"statistics: bounds name unknown signals {unknown}; "
                               f"the signals are {names}")
        return np.concatenate([np.full(w, self.spec.bounds.get(n, np.inf)) for n, w, _ in self.specs]
                              or [np.zeros(0)])

    def _allocate(self):
        """Empty cells (count 0) and members (never valid, never failed)."""
        T, W, M, K = self.rows, self.width, self.members, len(self.spec.knots)
        self.count, self.mean, self.m2 = np.zeros((T, W)), np.zeros((T, W)), np.zeros((T, W))
        self.min, self.max = np.full((T, W), np.nan), np.full((T, W), np.nan)
        self.summary = np.full((T, W, K), np.nan)
        self.final, self.max_abs = np.full((M, W), np.nan), np.full((M, W), np.nan)
        self.sumsq, self.nvalid = np.zeros((M, W)), np.zeros((M, W))
        self.first_cross = np.full((M, W), np.nan)
        self.failed_row = np.full(M, -1, dtype=np.int64)

    @property
    def members(self) -> int:
        """Number of members covered."""
        return len(self.member)

    @property
    def exact(self) -> bool:
        """True when the quantiles are exact (no merge of two or more parts)."""
        return self.depth == 0

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays (see the module notes for the formula)."""
        return sum(a.nbytes for a in self._arrays().values())

    # ------------------------------------------------------------------ adding rows
    def add(self, row0, data, alive=None, times=None):
        """Add the rows ``row0 .. row0+R-1`` of every member.

        Parameters
        ----------
        row0 : int
            Absolute index of the block's first row; blocks come in order without gaps.
        data : array_like of shape (R, B, W)
            The recorded values, ``B`` = :attr:`members`.
        alive : array_like of bool, shape (R, B), optional
            Which members are valid at each row (all when omitted).  Non-finite values
            are invalid too.
        times : array_like of shape (R,), optional
            The rows' times (default: the constructor's ``times``); needed when
            ``spec.bounds`` is given.

        Returns
        -------
        PopulationStatistics
            ``self``.
        """
        row0 = _count("row0", row0, 0)
        data, valid, alive = self._checked_block(row0, data, alive)
        if not len(data):
            return self
        rows = slice(row0, row0 + len(data))
        self._add_cells(rows, data, valid)
        self._add_members(row0, data, valid, alive, self._block_times(rows, times))
        self.next_row = rows.stop
        return self

    def _checked_block(self, row0, data, alive):
        """``(data, valid, alive)`` after checking the block fits the next rows."""
        if not self.exact:
            raise DiagramError("statistics: a merged accumulator takes no more rows; add the rows to "
                               "the parts before merging them")
        data = np.asarray(data, dtype=float)
        if data.ndim != 3 or data.shape[1:] != (self.members, self.width):
            raise DiagramError(f"statistics: a block must have shape (rows, {self.members}, {self.width}) "
                               f"(rows, members, columns), got {data.shape}")
        if row0 != self.next_row or row0 + len(data) > self.rows:
            raise DiagramError(f"statistics: expected the block to start at row {self.next_row} and end by "
                               f"row {self.rows}, got rows {row0}..{row0 + len(data) - 1}")
        alive = np.ones(data.shape[:2], bool) if alive is None else np.asarray(alive, dtype=bool)
        if alive.shape != data.shape[:2]:
            raise DiagramError(f"statistics: alive must have shape {data.shape[:2]}, got {alive.shape}")
        return data, alive[:, :, None] & np.isfinite(data), alive

    def _block_times(self, rows, times):
        """The block's times, or None when neither it nor the constructor gave any."""
        if times is not None:
            return _checked_times(times, rows.stop - rows.start, "add(times=...)")
        return None if self.times is None else self.times[rows]

    def _add_cells(self, rows, data, valid):
        """Exact count, mean, M2, min, max and summary of the block's cells."""
        n = valid.sum(axis=1).astype(float)
        x = np.where(valid, data, 0.0)
        mean = np.divide(x.sum(axis=1), n, out=np.zeros_like(n), where=n > 0)
        # second pass about the block mean: no cancellation of a one-pass sum of squares
        self.m2[rows] = np.square(np.where(valid, data - mean[:, None, :], 0.0)).sum(axis=1)
        self.count[rows], self.mean[rows] = n, mean
        empty = n == 0
        self.min[rows] = np.where(empty, np.nan, np.where(valid, data, np.inf).min(axis=1))
        self.max[rows] = np.where(empty, np.nan, np.where(valid, data, -np.inf).max(axis=1))
        ordered = np.sort(np.where(valid, data, np.nan).transpose(0, 2, 1), axis=-1)
        self.summary[rows] = _sorted_quantiles(ordered, n, self.spec.knots)

    def _add_members(self, row0, data, valid, alive, times):
        """Per member: last valid value, max |x|, sums for the RMS, crossings, failure."""
        some = valid.any(axis=0)
        last = len(data) - 1 - np.argmax(valid[::-1], axis=0)
        self.final = np.where(some, np.take_along_axis(data, last[None], axis=0)[0], self.final)
        block_max = np.where(valid, np.abs(data), -np.inf).max(axis=0)
        self.max_abs = np.where(some, np.fmax(self.max_abs, block_max), self.max_abs)
        self.sumsq += np.square(np.where(valid, data, 0.0)).sum(axis=0)
        self.nvalid += valid.sum(axis=0)
        self._add_crossings(data, valid, times)
        broken = ~(alive & np.isfinite(data).all(axis=2))
        first_broken = row0 + np.argmax(broken, axis=0)
        self.failed_row = np.where((self.failed_row < 0) & broken.any(axis=0), first_broken, self.failed_row)

    def _add_crossings(self, data, valid, times):
        """The first time of a valid ``|x| > bound`` of each member and bounded column."""
        if not self.spec.bounds:
            return
        if times is None:
            raise DiagramError("statistics: bounds need the rows' times; give times= to the "
                               "constructor or to add()")
        cross = valid & (np.abs(data) > self._bound_columns)
        first = times[np.argmax(cross, axis=0)]
        new = np.isnan(self.first_cross) & cross.any(axis=0)
        self.first_cross = np.where(new, first, self.first_cross)

    # ------------------------------------------------------------------ merging
    def merge(self, other) -> "PopulationStatistics":
        """A new accumulator covering the members of ``self`` and ``other``.

        Parameters
        ----------
        other : PopulationStatistics
            Disjoint members, the same signals, rows, spec and rows added so far.

        Returns
        -------
        PopulationStatistics
            The combination; neither part is changed.
        """
        return type(self).merged([self, other])

    @classmethod
    def merged(cls, parts) -> "PopulationStatistics":
        """One accumulator covering all ``parts`` (disjoint members), merged in one level.

        Parameters
        ----------
        parts : sequence of PopulationStatistics
            One part is returned as a copy; the summaries of two or more are mixed at
            once, so a flat merge has merge depth one however many parts there are.

        Returns
        -------
        PopulationStatistics
        """
        parts = list(parts)
        _check_compatible(parts)
        if len(parts) == 1:
            return cls.from_arrays(parts[0].to_arrays())
        out = cls._like(parts)
        for stat in cls._CELL[:3]:
            setattr(out, stat, getattr(parts[0], stat).copy())
        for part in parts[1:]:
            out.count, out.mean, out.m2 = _chan(out.count, out.mean, out.m2, part.count, part.mean, part.m2)
        out.min = _reduce(np.fmin, [p.min for p in parts])
        out.max = _reduce(np.fmax, [p.max for p in parts])
        out.summary = _mix_summaries(parts, out.min, out.max, out.spec.knots)
        out._concatenate_members(parts)
        return out

    @classmethod
    def _like(cls, parts) -> "PopulationStatistics":
        """An accumulator with the parts' layout and merge bookkeeping, before its numbers."""
        first = parts[0]
        out = cls.__new__(cls)
        out.specs, out.spec, out.rows, out.width = first.specs, first.spec, first.rows, first.width
        out.times, out._bound_columns, out.next_row = first.times, first._bound_columns, first.next_row
        out.depth = 1 + max(p.depth for p in parts)
        out.leaves = sum(p.leaves for p in parts)
        return out

    def _concatenate_members(self, parts):
        """The parts' per-member arrays, ordered by member number."""
        member = np.concatenate([p.member for p in parts])
        order = np.argsort(member, kind="stable")
        self.member = member[order]
        for name in self._MEMBER + ("failed_row",):
            setattr(self, name, np.concatenate([getattr(p, name) for p in parts])[order])

    # ------------------------------------------------------------------ results
    def table(self) -> dict:
        """The statistics over the members at every row and column.

        Returns
        -------
        dict of str to ndarray of shape (T, W)
            ``count``, ``mean``, ``std`` (population, ``ddof=0``), ``min``, ``max`` and the
            quantiles ``p{q:g}``; NaN where a cell has no valid value.
        """
        n = self.count
        empty = n == 0
        table = {"count": n.copy(),
                 "mean": np.where(empty, np.nan, self.mean),
                 "std": np.sqrt(np.divide(self.m2, n, out=np.full_like(n, np.nan), where=~empty)),
                 "min": self.min.copy(), "max": self.max.copy()}
        at = np.searchsorted(self.spec.knots, np.divide(self.spec.quantiles, 100.0))
        for name, k in zip(self.spec.names, at):
            table[name] = self.summary[:, :, k].copy()
        return table

    def signal(self, name) -> dict:
        """:meth:`table` for one signal: ``{stat: ndarray of shape (T, width)}``."""
        columns = self._columns(name)
        return {stat: values[:, columns] for stat, values in self.table().items()}

    def _columns(self, name) -> slice:
        """The columns of signal ``name``."""
        start = 0
        for n, w, _ in self.specs:
            if n == name:
                return slice(start, start + w)
            start += w
        raise DiagramError(f"statistics: no signal {name!r}; the signals are {[n for n, _, _ in self.specs]}")

    def members_summary(self) -> dict:
        """Per-member results, ordered by member number.

        Returns
        -------
        dict
            ``member`` (M,) the population indices; ``final``, ``max_abs``, ``rms`` and
            ``first_cross`` (M, W): the last valid value, the largest ``|x|`` and the RMS
            over the valid rows (NaN if none), the time of the first valid ``|x| > bound``
            (NaN for signals without a bound or never crossed); ``failed_row`` (M,) the
            first row where the member was not alive or had a non-finite value, -1 if none.
        """
        rms = np.sqrt(np.divide(self.sumsq, self.nvalid, out=np.full_like(self.sumsq, np.nan),
                                where=self.nvalid > 0))
        return {"member": self.member.copy(), "final": self.final.copy(), "max_abs": self.max_abs.copy(),
                "rms": rms, "first_cross": self.first_cross.copy(), "failed_row": self.failed_row.copy()}

    def quantile_rank_bound(self) -> np.ndarray:
        """The guaranteed rank error of the reported quantiles per cell, shape (T, W).

        ``D * delta + (P + 1) / count`` (module notes), 0 where the quantiles are exact,
        NaN where a cell has no valid value.
        """
        if self.exact:
            return np.where(self.count > 0, 0.0, np.nan)
        delta = np.diff(self.spec.knots).max()
        with np.errstate(divide="ignore"):
            bound = self.depth * delta + (self.leaves + 1) / self.count
        return np.where(self.count > 0, bound, np.nan)

    # ------------------------------------------------------------------ storage
    def _arrays(self) -> dict:
        """The state as arrays, by name."""
        return {name: getattr(self, name) for name in self._STATE}

    def to_arrays(self, copy: bool = True) -> dict:
        """The state as a flat dict of arrays, for npz or zarr files and for pickling.

        Parameters
        ----------
        copy : bool
            False: the accumulator's own arrays, not copies (to hand on and forget it:
            a long trace's summary is tens of MB).

        Returns
        -------
        dict of str to ndarray
            The arrays (``times`` only if known), and ``attrs``: a 0-d string array
            holding the JSON of the signals, spec, rows and merge bookkeeping.
        """
        return self._flat(copy=copy)

    def _flat(self, copy):
        """:meth:`to_arrays`, with the arrays themselves unless ``copy``."""
        attrs = {"specs": [list(s) for s in self.specs], "spec": self.spec.to_json(), "rows": self.rows,
                 "next_row": self.next_row, "depth": self.depth, "leaves": self.leaves}
        arrays = {name: a.copy() if copy else a for name, a in self._arrays().items()}
        if self.times is not None:
            arrays["times"] = self.times.copy() if copy else self.times
        arrays["attrs"] = np.array(json.dumps(attrs))
        return arrays

    @classmethod
    def from_arrays(cls, arrays) -> "PopulationStatistics":
        """The accumulator :meth:`to_arrays` described (a dict, npz file or zarr group).

        Parameters
        ----------
        arrays : mapping of str to array_like
            As :meth:`to_arrays` returned it; ``attrs`` may be its JSON text or a dict.
        """
        attrs = arrays["attrs"]
        attrs = attrs if isinstance(attrs, dict) else json.loads(str(np.asarray(attrs)[()]))
        times = arrays["times"] if "times" in arrays else None
        out = cls.__new__(cls)  # no arrays allocated to be replaced: each is taken as given
        out._layout([tuple(s) for s in attrs["specs"]], attrs["rows"], StatisticsSpec(**attrs["spec"]), times)
        for name in cls._STATE:
            setattr(out, name, _writable(arrays[name], np.int64 if name in ("member", "failed_row") else float))
        if out.members < 1:
            raise DiagramError("statistics: the arrays cover no member")
        out.next_row, out.depth, out.leaves = attrs["next_row"], attrs["depth"], attrs["leaves"]
        return out

    def __reduce__(self):
        # pickles to the flat arrays: cheap to ship to and from Dask workers
        return type(self).from_arrays, (self._flat(copy=False),)

    def __repr__(self) -> str:
        members = f"members {self.member[0]}..{self.member[-1]}" if self.members else "no members"
        return (f"PopulationStatistics({self.rows} rows x {self.width} columns, {members}, "
                f"{self.next_row} rows added, {'exact' if self.exact else f'merged depth {self.depth}'})")


def _writable(values, dtype) -> np.ndarray:
    """``values`` as a writable array of ``dtype``: itself when it is one (no copy of a
    long trace's summary), else a copy."""
    array = np.asarray(values, dtype=dtype)
    return array if array.flags.writeable else array.copy()


# ---------------------------------------------------------------------- checks
def _checked_specs(specs) -> list:
    """``specs`` as a list of ``(name, width, unit)`` with distinct names and widths >= 0."""
    checked = []
    for s in specs:
        try:
            name, width, unit = s
        except (TypeError, ValueError):
            raise DiagramError(f"statistics: a signal must be (name, width, unit), got {s!r}") from None
        unit = None if unit is None else str(unit)  # JSON-able, for to_arrays
        checked.append((str(name), _count(f"the width of {name!r}", width, 0), unit))
    names = [n for n, _, _ in checked]
    if len(set(names)) != len(names):
        raise DiagramError(f"statistics: signal names repeat: {names}")
    return checked


def _count(what, value, least) -> int:
    """``value`` as an int >= ``least``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise DiagramError(f"statistics: {what} must be an integer of at least {least}, got {value!r}")
    return int(value)


def _checked_times(times, n, what) -> np.ndarray:
    """``times`` as a float array of ``n`` values."""
    times = np.asarray(times, dtype=float)
    if times.shape != (n,):
        raise DiagramError(f"statistics: {what} must have {n} values, got shape {times.shape}")
    return times


def _check_compatible(parts):
    """Parts that can be merged: same layout and progress, disjoint members."""
    if not parts:
        raise DiagramError("statistics: nothing to merge")
    first = parts[0]
    for p in parts[1:]:
        if (p.specs, p.rows, p.spec) != (first.specs, first.rows, first.spec):
            raise DiagramError("statistics: only accumulators of the same signals, rows and "
                               "StatisticsSpec can be merged")
        if p.next_row != first.next_row:
            raise DiagramError(f"statistics: the parts were recorded up to different rows "
                               f"({first.next_row} and {p.next_row}); add the same rows to every part "
                               f"(alive=False for members without data) before merging")
    member = np.concatenate([p.member for p in parts])
    if len(np.unique(member)) != len(member):
        raise DiagramError("statistics: the parts to merge share members; each member must be in one part")


# ---------------------------------------------------------------------- numerics
def _chan(na, ma, m2a, nb, mb, m2b):
    """Count, mean and M2 of the union of two sets (Chan, Golub and LeVeque)."""
    n = na + nb
    delta = mb - ma
    share = np.divide(nb, n, out=np.zeros_like(n), where=n > 0)
    mean = np.where(na == 0, mb, np.where(nb == 0, ma, ma + delta * share))
    m2 = m2a + m2b + np.square(delta) * na * share
    return n, mean, m2


def _reduce(op, arrays):
    """``op`` folded over ``arrays``."""
    out = arrays[0]
    for a in arrays[1:]:
        out = op(out, a)
    return out


def _sorted_quantiles(ordered, n, p) -> np.ndarray:
    """Quantiles at probabilities ``p`` of rows sorted with NaN last, ``n`` valid per row.

    The arithmetic of :func:`numpy.quantile` (method ``'linear'``), vectorized over cells
    with a different number of valid values each.  ``ordered`` (..., B), ``n`` (...),
    result (..., len(p)); NaN where ``n`` is 0.
    """
    if ordered.shape[-1] == 0:
        return np.full(n.shape + (len(p),), np.nan)
    virtual = (n[..., None] - 1) * p
    last = np.maximum(n[..., None] - 1, 0).astype(np.intp)
    below = np.clip(np.floor(virtual), 0, None).astype(np.intp)
    below = np.minimum(below, last)
    above = np.minimum(below + 1, last)
    gamma = virtual - np.floor(virtual)
    a = np.take_along_axis(ordered, below, axis=-1)
    b = np.take_along_axis(ordered, above, axis=-1)
    diff = b - a
    # numpy's _lerp: from the nearer end, so t = 1 gives b exactly
    value = np.where(gamma >= 0.5, b - diff * (1 - gamma), a + diff * gamma)
    return np.where(n[..., None] > 0, value, np.nan)


def _mix_summaries(parts, low, high, knots) -> np.ndarray:
    """The summary on ``knots`` of the count-weighted mixture of the parts' summaries."""
    T, W, K = parts[0].summary.shape
    cells = T * W
    counts = np.stack([p.count.reshape(cells) for p in parts])
    low, high = low.reshape(cells), high.reshape(cells)
    # an empty part's knots (NaN) are moved to a knot of the others: weight 0, order kept
    fill = np.where(np.isnan(low), 0.0, low)[:, None]
    summaries = [p.summary.reshape(cells, K) for p in parts]  # views: a chunk of cells at a time
    out = np.empty((cells, K))
    step = max(1, _MERGE_ELEMENTS // (len(parts) * K))
    for start in range(0, cells, step):
        chunk = slice(start, start + step)
        filled = [np.where(np.isnan(s[chunk]), fill[chunk], s[chunk]) for s in summaries]
        out[chunk] = _mixture_quantiles(filled, counts[:, chunk], knots)
    out[:, 0], out[:, -1] = low, high  # the mixture's ends are the exact min and max
    out[np.sum(counts, axis=0) == 0] = np.nan
    return out.reshape(T, W, K)


def _mixture_quantiles(summaries, counts, knots) -> np.ndarray:
    """Quantiles at ``knots`` of the mixture of piecewise-linear quantile functions.

    Each part ``i`` is the quantile function through ``(knots, summaries[i])``, i.e. the
    CDF through ``(summaries[i], knots)`` with jumps at tied values.  The mixture CDF
    ``F = sum n_i F_i / sum n_i`` is piecewise linear between the union of all knots
    ``x_k``; as the polyline through ``(x_k, F(x_k-))`` and ``(x_k, F(x_k))`` it is
    inverted exactly.  All arrays are per cell (rows of the first axis).
    """
    union = np.concatenate(summaries, axis=1)
    order = np.argsort(union, axis=1, kind="stable")
    x, part = _gather(union, order), order // len(knots)
    start, end = _tie_groups(x)
    total = counts.sum(axis=0)[:, None]
    left, right = np.zeros_like(x), np.zeros_like(x)
    seen = np.zeros((len(x), x.shape[1] + 1), dtype=np.intp)
    for i, (s, n) in enumerate(zip(summaries, counts)):
        # part i's knots below x (before x's group of equal values) and up to x (to its end)
        np.cumsum(part == i, axis=1, out=seen[:, 1:])
        left += n[:, None] * _piecewise_cdf(s, knots, x, _gather(seen, start))
        right += n[:, None] * _piecewise_cdf(s, knots, x, _gather(seen, end + 1))
    # sums of n_i are exact integers, so F reaches 1 exactly at the largest knot
    level = np.divide(np.stack([left, right], axis=2).reshape(len(x), -1), total,
                      out=np.zeros((len(x), 2 * x.shape[1])), where=total > 0)
    level = np.maximum.accumulate(level, axis=1)  # rounding must not unsort the polyline
    return _invert(level, np.repeat(x, 2, axis=1), knots)


def _tie_groups(x):
    """Per entry of the rows of sorted ``x``, the first and last index of its equal values."""
    index = np.arange(x.shape[1])
    first = np.ones(x.shape, bool)
    first[:, 1:] = x[:, 1:] != x[:, :-1]
    last = np.ones(x.shape, bool)
    last[:, :-1] = first[:, 1:]
    start = np.maximum.accumulate(np.where(first, index, 0), axis=1)
    end = np.minimum.accumulate(np.where(last, index, len(index))[:, ::-1], axis=1)[:, ::-1]
    return start, end


def _piecewise_cdf(s, p, x, k) -> np.ndarray:
    """The CDF through ``(s, p)`` at ``x``, given ``k``: how many of ``s`` precede each ``x``.

    ``s`` (N, K) sorted per row, ``p`` (K,) from 0 to 1.  With ``k`` counting the knots
    ``< x`` the result is the left limit, with ``<= x`` the (right-continuous) value; 0
    before the first knot, 1 after the last.
    """
    lo = np.minimum(np.maximum(k - 1, 0), len(p) - 2)
    s0, s1 = _gather(s, lo), _gather(s, lo + 1)
    # strict: s0 < x <= s1, else s0 <= x < s1; so s1 > s0 wherever the value is used
    width = np.where(s1 > s0, s1 - s0, 1.0)
    t = np.minimum(np.maximum((x - s0) / width, 0.0), 1.0)
    f = p[lo] + np.diff(p)[lo] * t
    return np.where(k == 0, 0.0, np.where(k == len(p), 1.0, f))


def _gather(a, index) -> np.ndarray:
    """``a[r, index[r, j]]`` for 2-D ``a``: ``take_along_axis`` by flat indices (faster)."""
    rows = np.arange(len(a), dtype=np.intp)[:, None] * a.shape[1]
    return a.reshape(-1)[index + rows]


def _invert(level, where, knots) -> np.ndarray:
    """``inf {x : F(x) >= p}`` at each knot ``p`` of the polyline ``(where, level)``."""
    k = _count_below(level, np.broadcast_to(knots, (len(level), len(knots))), strict=True)
    k = np.clip(k, 1, level.shape[1] - 1)
    f0, f1 = _gather(level, k - 1), _gather(level, k)
    x0, x1 = _gather(where, k - 1), _gather(where, k)
    t = np.divide(knots - f0, f1 - f0, out=np.ones_like(f0), where=f1 > f0)
    return x0 + (x1 - x0) * np.clip(t, 0.0, 1.0)


def _count_below(a, v, strict) -> np.ndarray:
    """Per row, how many of ``a`` are ``< v`` (``strict``) or ``<= v``: a batched searchsorted.

    ``a`` (N, n) and ``v`` (N, m) are sorted per row.  One stable sort of each row's
    concatenation places every ``v`` before (strict) or after the equal ``a``; the number
    of ``a`` before each ``v`` is then a running count.
    """
    n, m = a.shape[1], v.shape[1]
    both = np.concatenate([v, a] if strict else [a, v], axis=1)
    order = np.argsort(both, axis=1, kind="stable")
    is_v = (order < m) if strict else (order >= n)
    before = np.cumsum(~is_v, axis=1)
    # v's entries keep their order (v sorted, stable sort): row-major picks them in order
    return before[is_v].reshape(len(a), m)

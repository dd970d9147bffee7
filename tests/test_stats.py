"""simwire.stats: streaming, mergeable statistics of a population's recorded signals.

Every expected value is computed independently: numpy (nan-)functions over the whole
population array, or a hand loop per member.
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simwire.errors import DiagramError
from simwire.stats import PopulationStatistics, StatisticsSpec

SPECS = [("pos", 2, "m"), ("vel", 1, "m/s")]
W = 3
TOL = dict(rtol=1e-12, atol=1e-12)


def _population(rows=40, members=120, seed=0):
    """Normal values of a different scale and offset per column."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(rows, members, W)) * [1.0, 3.0, 0.5] + [0.0, 10.0, -2.0]


def _fed(data, member0=0, blocks=(1, 6, 13), spec=StatisticsSpec(), alive=None, times=None):
    """An accumulator of ``data`` (rows, members, W) fed in blocks of the given row counts."""
    rows, members, _ = data.shape
    acc = PopulationStatistics(SPECS, rows, members, spec, member0=member0)
    edges = [0, *np.cumsum(blocks)]
    edges = [e for e in edges if e < rows] + [rows]
    for a, b in zip(edges[:-1], edges[1:]):
        acc.add(a, data[a:b], None if alive is None else alive[a:b],
                None if times is None else times[a:b])
    return acc


def _chunks(data, cuts, alive=None, **kw):
    """Accumulators of the member ranges between ``cuts``."""
    edges = [0, *cuts, data.shape[1]]
    return [_fed(data[:, a:b], member0=a, alive=None if alive is None else alive[:, a:b], **kw)
            for a, b in zip(edges[:-1], edges[1:])]


def _with_nan(data, alive):
    """The population with every invalid value NaN, for numpy's nan-functions."""
    return np.where(alive[:, :, None] & np.isfinite(data), data, np.nan)


def _assert_moments(table, whole):
    """count, mean, std, min, max of ``table`` against numpy over ``whole`` (NaN = invalid)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells: NaN expected
        np.testing.assert_array_equal(table["count"], np.sum(~np.isnan(whole), axis=1))
        np.testing.assert_allclose(table["mean"], np.nanmean(whole, axis=1), **TOL)
        np.testing.assert_allclose(table["std"], np.nanstd(whole, axis=1), **TOL)
        np.testing.assert_array_equal(table["min"], np.nanmin(whole, axis=1))
        np.testing.assert_array_equal(table["max"], np.nanmax(whole, axis=1))


def _assert_within_rank(estimate, whole, p, bound):
    """``estimate`` lies between the exact quantiles of ``whole`` at ``p -+ bound`` per cell."""
    rows, _, cols = whole.shape
    for r in range(rows):
        for c in range(cols):
            values = whole[r, :, c][~np.isnan(whole[r, :, c])]
            if values.size == 0:
                assert np.isnan(estimate[r, c])
                continue
            e = bound[r, c]
            low = np.quantile(values, max(p - e, 0.0))
            high = np.quantile(values, min(p + e, 1.0))
            slack = 1e-12 * (1 + abs(low) + abs(high))
            assert low - slack <= estimate[r, c] <= high + slack, (r, c, p, e, low, estimate[r, c], high)


# ----------------------------------------------------------------------------- (a) one accumulator
def test_one_accumulator_in_row_blocks_equals_numpy_over_the_whole_population():
    data = _population()
    acc = _fed(data, blocks=(1, 6, 13, 7))
    assert acc.add(40, data[:0]).next_row == 40  # an empty block changes nothing
    table = acc.table()
    _assert_moments(table, data)
    for q in (5, 50, 95):
        np.testing.assert_allclose(table[f"p{q}"], np.percentile(data, q, axis=1), **TOL)
    assert set(table) == {"count", "mean", "std", "min", "max", "p5", "p50", "p95"}
    assert all(v.shape == (40, W) for v in table.values())


def test_quantiles_of_one_accumulator_are_exact_for_any_requested_percentages():
    spec = StatisticsSpec(quantiles=(0, 2.5, 33.3, 50, 99.9, 100), grid=5)
    data = _population(rows=9, members=37, seed=1)
    acc = _fed(data, spec=spec)
    assert acc.exact
    table = acc.table()
    for q, name in zip(spec.quantiles, spec.names):
        np.testing.assert_allclose(table[name], np.percentile(data, q, axis=1), **TOL)
    np.testing.assert_array_equal(acc.quantile_rank_bound(), 0.0)


def test_signal_picks_the_columns_of_one_signal():
    data = _population(rows=5, members=11)
    acc = _fed(data)
    pos, vel = acc.signal("pos"), acc.signal("vel")
    np.testing.assert_allclose(pos["mean"], data[:, :, :2].mean(axis=1), **TOL)
    np.testing.assert_allclose(vel["p95"], np.percentile(data[:, :, 2:], 95, axis=1), **TOL)
    assert vel["std"].shape == (5, 1)
    with pytest.raises(DiagramError, match=r"no signal 'acc'.*\['pos', 'vel'\]"):
        acc.signal("acc")


# ----------------------------------------------------------------------------- (b) merging
def _tree(parts, shape):
    """Merge ``parts`` flat, as a left or right chain, or as a balanced tree."""
    if shape == "flat":
        return PopulationStatistics.merged(parts)
    if shape == "left":
        out = parts[0]
        for p in parts[1:]:
            out = out.merge(p)
        return out
    if shape == "right":
        out = parts[-1]
        for p in reversed(parts[:-1]):
            out = p.merge(out)
        return out
    while len(parts) > 1:  # balanced: pairs, then pairs of pairs
        parts = [parts[i].merge(parts[i + 1]) if i + 1 < len(parts) else parts[i]
                 for i in range(0, len(parts), 2)]
    return parts[0]


DEPTH = {"flat": lambda n: 1, "left": lambda n: n - 1, "right": lambda n: n - 1,
         "balanced": lambda n: int(np.ceil(np.log2(n)))}


@pytest.mark.parametrize("shape", ["flat", "left", "right", "balanced"])
@pytest.mark.parametrize("cuts", [[60], [10, 70], [1, 2, 90], [17, 40, 41, 100]])
def test_merged_chunks_equal_the_whole_population(cuts, shape):
    data = _population()
    rng = np.random.default_rng(len(cuts))
    parts = _chunks(data, cuts)
    parts = [parts[i] for i in rng.permutation(len(parts))]  # any order
    merged = _tree(parts, shape)
    table = merged.table()
    _assert_moments(table, data)
    assert merged.depth == DEPTH[shape](len(parts)) and merged.leaves == len(parts)
    delta = 1 / 50
    np.testing.assert_allclose(merged.quantile_rank_bound(), merged.depth * delta + (len(parts) + 1) / 120)
    for q in (5, 50, 95):
        _assert_within_rank(table[f"p{q}"], data, q / 100, merged.quantile_rank_bound())
    whole = _fed(data).members_summary()
    for name, value in merged.members_summary().items():
        np.testing.assert_array_equal(value, whole[name], err_msg=name)


def test_four_merged_chunks_of_250_normal_samples_are_within_one_grid_step():
    # the documented bound is 1/50 + 5/1000; on smooth data one grid step holds with room
    rng = np.random.default_rng(7)
    data = rng.normal(size=(30, 1000, W))
    merged = PopulationStatistics.merged(_chunks(data, [250, 500, 750]))
    table, step = merged.table(), 1 / 50
    for q in (5, 50, 95):
        low = np.percentile(data, q - 100 * step, axis=1)
        high = np.percentile(data, q + 100 * step, axis=1)
        assert np.all((low <= table[f"p{q}"]) & (table[f"p{q}"] <= high)), q
    # and far inside it: the rank in the whole's interpolated CDF is off by < 1/4 step
    ordered, levels = np.sort(data, axis=1), np.linspace(0.0, 1.0, 1000)
    for q in (5, 50, 95):
        rank = [np.interp(table[f"p{q}"][r, c], ordered[r, :, c], levels)
                for r in range(30) for c in range(W)]
        assert np.abs(np.subtract(rank, q / 100)).max() < step / 4, q


def test_merged_summary_keeps_exact_min_max_at_its_ends_and_ties_of_single_members():
    data = np.round(_population(rows=6, members=9, seed=3))  # many ties
    merged = PopulationStatistics.merged(_chunks(data, list(range(1, 9))))  # one member each
    table = merged.table()
    np.testing.assert_array_equal(merged.summary[:, :, 0], data.min(axis=1))
    np.testing.assert_array_equal(merged.summary[:, :, -1], data.max(axis=1))
    for q in (5, 50, 95):
        _assert_within_rank(table[f"p{q}"], data, q / 100, merged.quantile_rank_bound())


@settings(max_examples=60, deadline=None)
@given(sizes=st.lists(st.integers(1, 6), min_size=2, max_size=5),
       values=st.lists(st.integers(-3, 3), min_size=30, max_size=30),
       shape=st.sampled_from(["flat", "left", "balanced"]), grid=st.integers(2, 7))
def test_merged_quantiles_keep_the_rank_bound_on_small_tied_chunks(sizes, values, shape, grid):
    # adversarial for the bound: few members, heavy ties, coarse grids, deep trees
    members = sum(sizes)
    data = np.resize(np.array(values, float), (2, members, W))
    spec = StatisticsSpec(quantiles=(10, 50, 90), grid=grid)
    merged = _tree(_chunks(data, list(np.cumsum(sizes)[:-1]), spec=spec), shape)
    table = merged.table()
    for q in spec.quantiles:
        _assert_within_rank(table[f"p{q:g}"], data, q / 100, merged.quantile_rank_bound())


# ----------------------------------------------------------------------------- (c) masked members
def _masked_population(seed=2):
    rng = np.random.default_rng(seed)
    data = _population(rows=30, members=50, seed=seed)
    alive = np.ones((30, 50), bool)
    for member, row in zip(rng.choice(50, 12, replace=False), rng.integers(0, 30, 12)):
        alive[row:, member] = False  # failed from its failure row on
    data[rng.random(data.shape) < 0.03] = np.nan
    data[4, 7, 1], data[9, 3, 0] = np.inf, -np.inf
    alive[20, :] = False  # a row where no member is valid
    return data, alive


@pytest.mark.parametrize("cuts", [[], [13, 31]])
def test_invalid_members_and_values_are_excluded_and_counted(cuts):
    data, alive = _masked_population()
    parts = _chunks(data, cuts, alive=alive) if cuts else [_fed(data, alive=alive)]
    merged = PopulationStatistics.merged(parts)
    table, whole = merged.table(), _with_nan(data, alive)
    _assert_moments(table, whole)
    assert np.all(table["count"][20] == 0) and np.all(np.isnan(table["p50"][20]))
    if not cuts:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            np.testing.assert_allclose(table["p5"], np.nanpercentile(whole, 5, axis=1), **TOL)
    for q in (5, 50, 95):
        _assert_within_rank(table[f"p{q}"], whole, q / 100, merged.quantile_rank_bound())


def test_failed_row_is_the_first_row_not_alive_or_not_finite():
    data, alive = _masked_population()
    summary = _fed(data, alive=alive).members_summary()
    expected = []
    for m in range(50):
        bad = [r for r in range(30) if not alive[r, m] or not np.all(np.isfinite(data[r, m]))]
        expected.append(bad[0] if bad else -1)
    np.testing.assert_array_equal(summary["failed_row"], expected)


# ----------------------------------------------------------------------------- (d) per member
def test_members_summary_equals_a_hand_loop_per_member():
    data, alive = _masked_population(seed=4)
    times = 0.01 * np.arange(30) + 1.0
    spec = StatisticsSpec(bounds={"pos": 1.5})
    parts = _chunks(data, [20], alive=alive, times=times, spec=spec)
    summary = PopulationStatistics.merged(parts).members_summary()
    np.testing.assert_array_equal(summary["member"], np.arange(50))
    for m in range(50):
        for c in range(W):
            valid = [r for r in range(30) if alive[r, m] and np.isfinite(data[r, m, c])]
            x = data[valid, m, c]
            assert summary["final"][m, c] == (x[-1] if valid else np.nan) or not valid
            np.testing.assert_allclose(summary["max_abs"][m, c], np.max(np.abs(x)) if valid else np.nan)
            np.testing.assert_allclose(summary["rms"][m, c], np.sqrt(np.mean(x ** 2)) if valid else np.nan,
                                       rtol=1e-13)
            first = np.nan
            if c < 2:  # pos has the bound, vel none
                for r in valid:
                    if abs(data[r, m, c]) > 1.5:
                        first = times[r]
                        break
            np.testing.assert_array_equal(summary["first_cross"][m, c], first)
    assert np.isfinite(summary["first_cross"][:, :2]).any()  # some crossed, some never


def test_first_crossing_times_from_the_constructor_and_bounds_need_times():
    data = np.zeros((4, 2, W))
    data[2, 1, 2] = -5.0
    times = np.array([0.0, 0.5, 1.0, 1.5])
    spec = StatisticsSpec(bounds={"vel": 4.0})
    acc = PopulationStatistics(SPECS, 4, 2, spec, times=times)
    acc.add(0, data[:3]).add(3, data[3:])
    np.testing.assert_array_equal(acc.members_summary()["first_cross"],
                                  [[np.nan] * 3, [np.nan, np.nan, 1.0]])
    with pytest.raises(DiagramError, match=r"bounds need the rows' times"):
        PopulationStatistics(SPECS, 4, 2, spec).add(0, data)


# ----------------------------------------------------------------------------- (e) storage
def _assert_same(a, b):
    for x, y in ((a.table(), b.table()), (a.members_summary(), b.members_summary())):
        assert x.keys() == y.keys()
        for name in x:
            np.testing.assert_array_equal(x[name], y[name], err_msg=name)


def test_arrays_are_handed_on_without_copies_where_asked_and_safe():
    """A long trace's summary is tens of MB: ``to_arrays(copy=False)`` hands the state on
    and ``from_arrays`` takes writable arrays as they are, copying read-only ones (so the
    restored leaf can still add rows)."""
    data = _population(rows=20, members=30)
    leaf = PopulationStatistics(SPECS, 20, 30).add(0, data[:8])
    flat = leaf.to_arrays(copy=False)
    assert flat["summary"] is leaf.summary and flat["mean"] is leaf.mean
    assert not np.shares_memory(leaf.to_arrays()["summary"], leaf.summary)    # the default copies
    taken = PopulationStatistics.from_arrays(flat)
    assert taken.summary is leaf.summary and taken.count is leaf.count
    frozen = leaf.to_arrays()
    for a in frozen.values():
        a.flags.writeable = False
    thawed = PopulationStatistics.from_arrays(frozen)
    assert thawed.summary.flags.writeable and not np.shares_memory(thawed.summary, frozen["summary"])
    _assert_same(thawed, leaf)
    thawed.add(8, data[8:])
    _assert_same(thawed, _fed(data, blocks=(8,)))


def test_to_arrays_from_arrays_round_trip_through_npz_and_pickle(tmp_path):
    data, alive = _masked_population()
    times = np.arange(30) * 0.1
    spec = StatisticsSpec(quantiles=(10, 90), grid=11, bounds={"vel": 0.1})
    leaf = PopulationStatistics(SPECS, 30, 50, spec, times=times).add(0, data[:12], alive[:12])
    np.savez(tmp_path / "leaf.npz", **leaf.to_arrays())
    with np.load(tmp_path / "leaf.npz") as stored:  # no pickles needed
        restored = PopulationStatistics.from_arrays(stored)
    _assert_same(restored, leaf)
    # the restored leaf goes on as the original would have
    restored.add(12, data[12:], alive[12:])
    _assert_same(restored, _fed(data, blocks=(12,), spec=spec, alive=alive, times=times))
    merged = PopulationStatistics.merged(_chunks(data, [25], spec=spec, alive=alive, times=times))
    again = pickle.loads(pickle.dumps(merged))
    _assert_same(again, merged)
    assert (again.depth, again.leaves, again.exact) == (1, 2, False)
    np.testing.assert_array_equal(again.quantile_rank_bound(), merged.quantile_rank_bound())


def test_nbytes_follows_the_documented_formula():
    spec = StatisticsSpec(quantiles=(5, 50, 95), grid=51)  # 50 on the grid: 53 knots
    acc = PopulationStatistics(SPECS, 200, 1000, spec)
    T, M, K = 200, 1000, 53
    assert len(spec.knots) == K
    assert acc.nbytes == 8 * (T * W * (5 + K) + M * W * 5 + 2 * M)


# ----------------------------------------------------------------------------- (f) bad input
@pytest.mark.parametrize("kwargs, message", [
    (dict(quantiles=(5, 120)), r"quantile 120 is not a percentage in 0\.\.100"),
    (dict(quantiles=(-1,)), r"quantile -1 is not a percentage"),
    (dict(quantiles=(float("nan"),)), r"quantile nan is not a percentage"),
    (dict(quantiles=("50",)), r"quantile '50' is not a percentage"),
    (dict(quantiles=50), r"quantiles must be a list of percentages"),
    (dict(quantiles=(5, 5.0)), r"repeat a name \(p5, p5\)"),
    (dict(grid=1), r"grid must be an integer of at least 2"),
    (dict(grid=2.5), r"grid must be an integer of at least 2"),
    (dict(grid=True), r"grid must be an integer"),
    (dict(bounds={"pos": float("inf")}), r"bound of 'pos' must be a finite number >= 0, got inf"),
    (dict(bounds={"pos": float("nan")}), r"bound of 'pos' must be a finite number"),
    (dict(bounds={"pos": -1.0}), r"bound of 'pos' must be a finite number >= 0"),
    (dict(bounds=[("pos", 1.0)]), r"bounds must be a dict"),
])
def test_bad_specs_give_clear_errors(kwargs, message):
    with pytest.raises(DiagramError, match=message):
        StatisticsSpec(**kwargs)


def test_bad_accumulators_blocks_and_merges_give_clear_errors():
    with pytest.raises(DiagramError, match=r"bounds name unknown signals \['acc'\]"):
        PopulationStatistics(SPECS, 5, 2, StatisticsSpec(bounds={"acc": 1.0}))
    with pytest.raises(DiagramError, match=r"members must be an integer of at least 1"):
        PopulationStatistics(SPECS, 5, 0)
    with pytest.raises(DiagramError, match=r"spec must be a StatisticsSpec, got dict"):
        PopulationStatistics(SPECS, 5, 2, {"grid": 3})
    with pytest.raises(DiagramError, match=r"a signal must be \(name, width, unit\)"):
        PopulationStatistics([("pos", 2)], 5, 2)
    acc = PopulationStatistics(SPECS, 5, 2)
    with pytest.raises(DiagramError, match=r"shape \(rows, 2, 3\)"):
        acc.add(0, np.zeros((2, 3, W)))
    with pytest.raises(DiagramError, match=r"start at row 0"):
        acc.add(1, np.zeros((2, 2, W)))
    acc.add(0, np.zeros((2, 2, W)))
    with pytest.raises(DiagramError, match=r"start at row 2 and end by row 5"):
        acc.add(2, np.zeros((4, 2, W)))
    with pytest.raises(DiagramError, match=r"alive must have shape \(1, 2\)"):
        acc.add(2, np.zeros((1, 2, W)), alive=np.ones(2, bool))
    other = PopulationStatistics(SPECS, 5, 2, member0=1).add(0, np.zeros((2, 2, W)))
    with pytest.raises(DiagramError, match=r"share members"):
        acc.merge(other)
    late = PopulationStatistics(SPECS, 5, 2, member0=2).add(0, np.zeros((1, 2, W)))
    with pytest.raises(DiagramError, match=r"recorded up to different rows \(2 and 1\)"):
        acc.merge(late)
    with pytest.raises(DiagramError, match=r"same signals, rows and StatisticsSpec"):
        acc.merge(PopulationStatistics(SPECS, 5, 2, StatisticsSpec(grid=3), member0=2))
    merged = acc.merge(PopulationStatistics(SPECS, 5, 2, member0=2).add(0, np.zeros((2, 2, W))))
    with pytest.raises(DiagramError, match=r"merged accumulator takes no more rows"):
        merged.add(2, np.zeros((1, 4, W)))


# ----------------------------------------------------------------------------- (g) properties
@st.composite
def _parts(draw):
    """Three accumulators of random sizes, values and failures over the same rows."""
    rows = draw(st.integers(1, 4))
    sizes = draw(st.lists(st.integers(1, 5), min_size=3, max_size=3))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    data = rng.normal(size=(rows, sum(sizes), W)) * 10.0 ** rng.integers(-3, 4)
    alive = rng.random((rows, sum(sizes))) > 0.2
    return data, alive, _chunks(data, list(np.cumsum(sizes)[:-1]), alive=alive)


@settings(max_examples=80, deadline=None)
@given(_parts())
def test_merge_is_associative_for_count_mean_min_max(drawn):
    data, alive, (a, b, c) = drawn
    left, right = a.merge(b).merge(c).table(), a.merge(b.merge(c)).table()
    flat = PopulationStatistics.merged([c, a, b]).table()
    scale = np.nanmax(np.abs(data)) if np.isfinite(data).any() else 1.0
    for name in ("count", "mean", "std", "min", "max"):
        np.testing.assert_allclose(left[name], right[name], rtol=1e-12, atol=1e-12 * scale, err_msg=name)
        np.testing.assert_allclose(flat[name], right[name], rtol=1e-12, atol=1e-12 * scale, err_msg=name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        np.testing.assert_allclose(left["mean"], np.nanmean(_with_nan(data, alive), axis=1),
                                   rtol=1e-12, atol=1e-12 * scale)

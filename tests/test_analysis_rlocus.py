"""Root-locus data against python-control's feedback poles; the figure."""

from __future__ import annotations

import control as ct
import matplotlib
import numpy as np
import pytest

from simwire.analysis import design, gain_at, root_locus_map, root_locus_plot

matplotlib.use("Agg")
T = 1 / 69.9


def matched_distance(a, b):
    """Largest distance between two root sets paired optimally."""
    from scipy.optimize import linear_sum_assignment
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols].max()


@pytest.fixture(scope="module")
def knee():
    d = design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt=T, hold="foh")
    return d, d.open_loop / d.K


@pytest.mark.parametrize("L", [
    ct.tf([1, 2], [1, 3, 0, 0]),
    ct.tf([1], [1, 6, 11, 6]),
    ct.tf([1, 1, 4], [1, 2, 3, 0, 0]),
])
def test_continuous_map_equals_feedback_poles(L):
    data = root_locus_map(L)
    assert data.dt is None and data.gains[0] == 0
    for i in np.linspace(0, len(data.gains) - 1, 12).astype(int):
        k = data.gains[i]
        ref = ct.feedback(k * L, 1).poles() if k else L.poles()  # feedback(0 * L) drops them
        assert matched_distance(data.roots[i], ref) < 1e-6 * max(1.0, np.max(np.abs(ref)))


def test_discrete_map_equals_feedback_poles(knee):
    d, L = knee
    gains = np.concatenate([[0], np.geomspace(1, 1e5, 40)])
    data = root_locus_map(L, gains=gains)
    assert data.dt == pytest.approx(T)
    for k, roots in zip(data.gains, data.roots):
        ref = ct.feedback(k * L, 1).poles() if k else L.poles()
        assert matched_distance(roots, ref) < 1e-7 * max(1.0, np.max(np.abs(ref)))
    np.testing.assert_allclose(sorted(data.poles.real), [0, 1, 1], atol=1e-6)
    np.testing.assert_allclose(sorted(data.zeros.real), [-3.732, -0.2679, 0.6475], atol=5e-4)


def test_branches_are_continuous():
    L = ct.tf([1, 2], [1, 3, 0, 0])
    data = root_locus_map(L, gains=np.linspace(0, 50, 2001))
    steps = np.abs(np.diff(data.roots, axis=0))
    # consecutive points of one branch stay close: no swaps between branches
    assert steps.max() < 0.5


def test_design_gain_lies_on_the_locus(knee):
    d, L = knee
    k, angle_error = gain_at(L, d.point)
    assert abs(angle_error) < 1e-9 and k == pytest.approx(d.K, rel=1e-12)
    data = root_locus_map(L, extra_gains=[d.K])
    i = int(np.argmin(np.abs(data.gains - d.K)))
    assert data.gains[i] == d.K
    assert np.min(np.abs(data.roots[i] - d.point)) < 1e-9
    # a point off the locus has an angle error
    assert abs(gain_at(L, d.point + 0.1)[1]) > 1.0


def test_plot_marks_poles_zeros_and_design_point(tmp_path, knee):
    import matplotlib.pyplot as plt
    d, L = knee
    ax = root_locus_plot(root_locus_map(L), design_point=d.point, gain=d.K)
    labels = [line.get_label() for line in ax.get_lines()]
    assert {"open-loop poles", "open-loop zeros", "design point"} <= set(labels)
    star = next(line for line in ax.get_lines() if line.get_label() == "design point")
    np.testing.assert_allclose(star.get_ydata(), [d.point.imag, -d.point.imag])
    ax.figure.savefig(tmp_path / "rl.png")
    assert (tmp_path / "rl.png").stat().st_size > 10_000
    plt.close(ax.figure)
    ax = root_locus_plot(root_locus_map(ct.tf([1, 2], [1, 3, 0, 0])), zeta_wn_grid=True)
    assert ax.get_xlabel() == "Re s"
    plt.close(ax.figure)

"""Costs of a (batched) simulation result: IAE, ISE, ITAE, mean |e| and the thesis fitness.

Each :class:`~simwire.tune.spec.CostTerm` is ``weight * sum over its signals and their
elements`` of one functional of the error ``e(t)`` over the samples inside the time
window (all samples without one):

``mean_abs``  ``mean_k |e(t_k)|``           (the thesis's per-signal term, appendix G)
``iae``       ``int |e| dt``                 (trapezoidal rule over the recorded samples)
``ise``       ``int e^2 dt``
``itae``      ``int t |e| dt``               (``t`` is simulation time)

A term's ``exclude`` times leave out one sample each (the first at or after the time):
the mean is then over the other samples, and the integrals join the neighbours of a gap.

The thesis fitness (eq. 3.88) is the sum of ``mean_abs`` over the position, velocity
and acceleration error signals of every joint.  Appendix G's MATLAB code computes
``|sum(|ref| - |y|)| / N`` per signal instead, which is not a tracking error (it vanishes
for ``y = -ref``); simwire follows eq. 3.88 and the text, ``mean |ref - y|``.
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError, Location, Problem


def error_signal(result, signal) -> np.ndarray:
    """The signal's samples as ``(n_times, batch, width)``: ``plus``, or ``plus - minus``."""
    data = result.signal(signal.plus)
    if signal.minus is not None:
        data = data - result.signal(signal.minus)
    return data


def window_mask(time, window) -> np.ndarray:
    """Boolean mask of the samples inside ``[start, stop]`` (all of them for None)."""
    if window is None:
        return np.ones(len(time), bool)
    start, stop = window
    tol = 1e-9 * max(1.0, abs(stop))
    return (time >= start - tol) & (time <= stop + tol)


def excluded_samples(time, times) -> np.ndarray:
    """Indices of the first sample at or after each of ``times`` (none past the end).

    A step acting at ``t`` first shows in the sample at ``t`` or, off the grid, in the
    next one; the tolerance takes rounding of ``t0 + k h`` as "at".
    """
    time = np.asarray(time, float)
    picks = []
    for tx in times:
        tol = 1e-9 * max(1.0, abs(tx))
        k = int(np.searchsorted(time, tx - tol, side="left"))
        if k < len(time):
            picks.append(k)
    return np.array(sorted(set(picks)), int)


def term_mask(time, term):
    """The samples a term counts: its window without its excluded samples (a slice for all)."""
    if term.window is None and not term.exclude:
        return slice(None)
    mask = window_mask(time, term.window)
    mask[excluded_samples(time, term.exclude)] = False
    return mask


def functional(kind, t, e) -> np.ndarray:
    """One cost functional of ``e`` (``(n, batch, width)``) over times ``t``: ``(batch, width)``."""
    if kind == "mean_abs":
        return np.mean(np.abs(e), axis=0)
    # imported here, not at module level: scipy.integrate costs ~0.4 s of every tune's
    # start-up, and the mean_abs functional of the thesis never needs it
    from scipy.integrate import trapezoid
    if kind == "iae":
        return trapezoid(np.abs(e), t, axis=0)
    if kind == "ise":
        return trapezoid(e * e, t, axis=0)
    if kind == "itae":
        return trapezoid(t[:, None, None] * np.abs(e), t, axis=0)
    raise ValueError(f"unknown cost functional {kind!r}")


def term_value(result, term) -> np.ndarray:
    """The value of one cost term for every batch member: shape ``(batch,)``."""
    # no window: every sample, without the copy a boolean mask makes (a tuning evaluates
    # 9 terms per iteration)
    mask = term_mask(result.time, term)
    t = result.time[mask]
    total = 0.0
    for signal in term.signals:
        total = total + functional(term.kind, t, error_signal(result, signal)[mask]).sum(axis=-1)
    return term.weight * np.asarray(total, float)


def cost_breakdown(result, terms) -> dict:
    """``{label: (batch,) values}`` of every term (labels made unique), in spec order."""
    out = {}
    for i, term in enumerate(terms):
        label = term.label or term.kind
        if label in out:
            label = f"{label} #{i + 1}"
        out[label] = term_value(result, term)
    return out


def cost_values(result, terms) -> np.ndarray:
    """The total cost of every batch member: the sum of all terms, shape ``(batch,)``."""
    return np.sum([term_value(result, term) for term in terms], axis=0)


def check_terms(terms, recorded: dict, time_span, file=None) -> None:
    """Check a spec's cost signals and windows against a compiled model.

    Parameters
    ----------
    terms : sequence of CostTerm
    recorded : dict
        Recorded signal name -> width.
    time_span : (float, float)
        Start and stop time of the diagram.

    Raises
    ------
    DiagramError
        An unknown recorder signal, a difference of signals of different widths or a
        window (or an excluded time) outside the simulated time, with the spec's file:line.
    """
    problems = []
    known = ", ".join(recorded) or "none"
    for term in terms:
        for signal in term.signals:
            missing = [n for n in signal.names if n not in recorded]
            for name in missing:
                problems.append(Problem(f"cost signal '{name}' is not recorded by the diagram "
                                        f"(recorded: {known})", Location(file, signal.line)))
            if not missing and signal.minus is not None:
                a, b = recorded[signal.plus], recorded[signal.minus]
                if a != b and 1 not in (a, b):
                    problems.append(Problem(f"cost signal '{signal.text}': widths {a} and {b} differ",
                                            Location(file, signal.line)))
        if term.window is not None:
            start, stop = term.window
            if stop < time_span[0] or start > time_span[1]:
                problems.append(Problem(f"cost window [{start:g}, {stop:g}] s lies outside the simulated "
                                        f"time [{time_span[0]:g}, {time_span[1]:g}] s",
                                        Location(file, term.line)))
        for tx in term.exclude:
            if not time_span[0] - 1e-9 * max(1.0, abs(tx)) <= tx <= time_span[1]:
                problems.append(Problem(f"cost exclude time {tx:g} s lies outside the simulated time "
                                        f"[{time_span[0]:g}, {time_span[1]:g}] s", Location(file, term.line)))
    if problems:
        raise DiagramError(problems)

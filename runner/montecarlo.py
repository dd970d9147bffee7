"""Monte Carlo batches (``--monte-carlo plant.p=normal(1, 0.2)x200``) and envelopes.

Syntax: ``block.param=DIST(a, b)xN`` draws N members.  ``DIST`` is ``normal(mean, std)``
or ``uniform(low, high)``, drawn independently for every element of the parameter and
applied as a multiplicative factor on the diagram's value (``normal(1, 0.2)`` perturbs each
entry of ``plant.p`` by 20 % standard deviation); ``normal+``/``uniform+`` add the draw
instead.  Several ``--monte-carlo`` options must agree on N and are drawn together (one
member = one draw of every parameter).  ``--seed`` makes the draws reproducible; without
it the CLI draws a seed (:func:`draw_seed`) and records it, with the distributions
(:func:`monte_carlo_meta`), in ``meta.json``, so every run can be repeated.

:func:`envelope` and :func:`envelope_table` summarize a batched signal (min, max and
percentiles over the members at each time); :func:`plot_envelope` draws it.
"""

from __future__ import annotations

import re
import secrets

import numpy as np

from .compiler import BATCH_MEMBER_BYTES, Batch, check_batch_size
from .errors import DiagramError
from .expr import evaluate, to_float

_SPEC = re.compile(r"^\s*([\w/]+\.\w+)\s*=\s*(normal|uniform)(\+?)\s*\(([^()]*)\)\s*[xX]\s*(\d+)\s*$")


def parse_monte_carlo(spec: str):
    """``(key, dist, additive, (a, b), n)`` from one ``--monte-carlo`` text."""
    m = _SPEC.match(spec)
    if not m:
        raise DiagramError(f"--monte-carlo {spec!r}: expected block.param=normal(mean, std)xN or "
                           f"block.param=uniform(low, high)xN (normal+/uniform+ add instead of multiply)")
    key, dist, plus, body, n = m.groups()
    parts = [p for p in body.split(",")]
    if len(parts) != 2:
        raise DiagramError(f"--monte-carlo {spec!r}: {dist} takes two numbers")
    a, b = (_argument(spec, p) for p in parts)
    # the draws are a + b*z (normal) or a + (b - a)*u (uniform): every term must stay finite
    if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(b - a)):
        raise DiagramError(f"--monte-carlo {spec!r}: {dist} needs finite arguments (got {a:g}, {b:g})")
    if dist == "normal" and b < 0 or dist == "uniform" and b < a:
        raise DiagramError(f"--monte-carlo {spec!r}: bad {dist} arguments ({a:g}, {b:g})")
    if int(n) < 1:
        raise DiagramError(f"--monte-carlo {spec!r}: N must be at least 1")
    check_batch_size(int(n), BATCH_MEMBER_BYTES + 8, f"--monte-carlo {spec!r}")
    return key, dist, bool(plus), (a, b), int(n)


def _argument(spec, text) -> float:
    """One number of ``DIST(a, b)``, or a DiagramError naming the option."""
    try:
        value = to_float(evaluate(text.strip()))
    except DiagramError as exc:
        raise DiagramError(f"--monte-carlo {spec!r}: {exc.problems[0].message}") from None
    if np.ndim(value):
        raise DiagramError(f"--monte-carlo {spec!r}: the arguments must be single numbers, got {text.strip()!r}")
    return float(value)


def draw_seed() -> int:
    """A fresh random seed for a run given none: 63 bits, so that ``--seed`` takes it back."""
    return secrets.randbits(63)


def monte_carlo_meta(specs, seed) -> dict:
    """What ``meta.json`` records of a Monte Carlo batch: the seed and each distribution.

    Parameters
    ----------
    specs : list of str
        ``--monte-carlo`` texts.
    seed : int
        The seed the members were drawn with.

    Returns
    -------
    dict
        ``{"seed": int, "members": N, "distributions": {"block.param": {"distribution":
        "normal" | "uniform", "parameters": [a, b], "applied": "multiplied" | "added",
        "spec": text}}}``.
    """
    parsed = [parse_monte_carlo(s) for s in specs]
    return {"seed": int(seed), "members": parsed[0][-1] if parsed else 0,
            "distributions": {key: {"distribution": dist, "parameters": [a, b],
                                    "applied": "added" if additive else "multiplied", "spec": spec}
                              for spec, (key, dist, additive, (a, b), _n) in zip(specs, parsed)}}


def monte_carlo_batch(specs, diagram, seed=None) -> Batch:
    """A :class:`Batch` of perturbed copies of the diagram's parameter values.

    Parameters
    ----------
    specs : list of str
        ``--monte-carlo`` texts.
    diagram : simwire.diagram.Diagram
        Supplies the nominal values (after ``--set`` overrides).
    seed : int, optional
        Seed of numpy's default generator.
    """
    if not specs:
        return Batch()
    parsed = [parse_monte_carlo(s) for s in specs]
    sizes = {p[-1] for p in parsed}
    if len(sizes) != 1:
        raise DiagramError(f"--monte-carlo: every option needs the same N (got {sorted(sizes)})")
    n = sizes.pop()
    rng = np.random.default_rng(seed)
    values = {}
    for key, dist, additive, (a, b), _ in parsed:
        nominal = _nominal(diagram, key)
        shape = (n,) + nominal.shape
        draw = rng.normal(a, b, shape) if dist == "normal" else rng.uniform(a, b, shape)
        members = nominal + draw if additive else nominal * draw
        values[key] = [m.tolist() if m.ndim else float(m) for m in members]
    labels = [f"monte carlo {k}" for k in range(n)]
    return Batch(size=n, values=values, labels=labels)


def _nominal(diagram, key) -> np.ndarray:
    from .compiler import compile_graph
    block, _, param = key.rpartition(".")
    if block not in diagram.blocks:
        raise DiagramError(f"--monte-carlo {key}: no block '{block}'")
    graph = compile_graph(diagram)
    blk = graph.blocks[block]
    if not hasattr(blk.p, param) or param not in {q.name for q in blk.params}:
        raise DiagramError(f"--monte-carlo {key}: {blk.type_name} has no parameter '{param}'")
    value = getattr(blk.p, param)
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DiagramError(f"--monte-carlo {key}: parameter '{param}' is not numeric") from None


# ----------------------------------------------------------------------------- envelopes
PERCENTILES = (5, 50, 95)


def envelope(data: np.ndarray, percentiles=PERCENTILES) -> dict:
    """Min, max and percentiles over the batch axis of ``data`` shaped ``(n, batch, ...)``."""
    out = {"min": np.min(data, axis=1), "max": np.max(data, axis=1)}
    for q in percentiles:
        out[f"p{q:g}"] = np.percentile(data, q, axis=1)
    return out


def envelope_table(result, names, at=None) -> list[dict]:
    """Rows ``{signal, element, stat: value}`` summarizing each recorded signal's envelope.

    ``at`` picks one time (nearest sample); default: the extremes over the whole run of
    each member (max of |signal| per member, then min/percentiles/max over members).
    """
    rows = []
    for name in names:
        data = result.signal(name)
        for i in range(data.shape[2]):
            x = data[:, :, i]
            per_member = (np.abs(x[np.argmin(np.abs(result.time - at))]) if at is not None
                          else np.max(np.abs(x), axis=0))
            rows.append(_envelope_row(name, i, per_member))
    return rows


def _envelope_row(name, element, per_member) -> dict:
    """One row of an envelope table: min, percentiles and max of ``per_member``."""
    row = {"signal": name, "element": element, "min": float(per_member.min()), "max": float(per_member.max())}
    for q in PERCENTILES:
        row[f"p{q:g}"] = float(np.percentile(per_member, q))
    return row


def statistics_envelope_table(statistics) -> list[dict]:
    """The rows of :func:`envelope_table` (max |signal| over the run per member, then
    min/percentiles/max over the members) from a population recorded as statistics
    (:class:`simwire.stats.PopulationStatistics`: its per-member summaries), the members
    that failed left out."""
    summary = statistics.members_summary()
    ok = summary["failed_row"] < 0
    rows, start = [], 0
    for name, width, _unit in statistics.specs:
        for i in range(width):
            per_member = summary["max_abs"][ok, start + i]
            per_member = per_member[np.isfinite(per_member)]
            if len(per_member):
                rows.append(_envelope_row(name, i, per_member))
        start += width
    return rows


def format_table(rows, title="") -> str:
    """Markdown table of :func:`envelope_table` rows."""
    stats = ["min"] + [f"p{q:g}" for q in PERCENTILES] + ["max"]
    lines = ([f"**{title}**", ""] if title else []) + [
        "| signal | " + " | ".join(stats) + " |", "|---" * (len(stats) + 1) + "|"]
    for r in rows:
        lines.append(f"| {r['signal']}[{r['element']}] | " + " | ".join(f"{r[s]:.4g}" for s in stats) + " |")
    return "\n".join(lines)


def plot_envelope(ax, time, data, label="", color="C0"):
    """Shade min..max and p5..p95 of ``data`` ``(n, batch)`` on ``ax``; draw the median."""
    env = envelope(data)
    ax.fill_between(time, env["min"], env["max"], color=color, alpha=0.15, lw=0)
    ax.fill_between(time, env["p5"], env["p95"], color=color, alpha=0.35, lw=0)
    ax.plot(time, env["p50"], color=color, lw=1, label=label)
    return ax

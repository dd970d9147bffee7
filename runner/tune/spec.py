"""Tuning specs: which parameters to tune within which bounds, the optimizer, the cost.

A spec is a small YAML file, read with the safe loader that keeps line numbers
(:mod:`simwire.yamlio`); unknown keys and malformed values are errors naming file:line::

    description: PID of the thesis's DC motor, tuned for the integral of |e|
    parameters:                     # block.param (or block.param[i]) with [low, high]
      pid.kp: [0, 50]
      pid.ki: {low: 0, high: 100}
      pid.kd: [0, 2]
    optimizer: pso                  # pso (default) or de
    options: {particles: 25, iterations: 625, seed: 1}
    cost:                           # one term, or a list of terms that are added up
      type: iae                     # iae | ise | itae | mean_abs | thesis_fitness
      signals: [rec.reference - rec.angle]
      window: [0, 2]                # optional time window in s
      exclude: [0, 1]               # optional: leave out the first sample at or after each time
      label: tracking               # optional name of the term in reports
    penalty: 1e9                    # cost of a member whose run fails or is non-finite
    set: {time.stop: 2}             # optional overrides applied to the diagram

``thesis_fitness`` is eq. (3.88) of the exoskeleton thesis (seed 001, appendix G): the
sum over joints of the mean absolute position, velocity and acceleration tracking
errors, written ``{type: thesis_fitness, position: [...], velocity: [...],
acceleration: [...]}``.  A signal is a recorded ``recorder.input`` name (an error
signal, summed over its elements) or the difference ``rec.reference - rec.angle`` of two.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import DiagramError, ExpressionError, Location, Problem
from ..expr import evaluate, to_float
from ..yamlio import LocDict, LocList, load_file, load_text

TOP_KEYS = ("description", "parameters", "optimizer", "options", "cost", "penalty", "set")
OPTIMIZERS = ("pso", "de")
COST_TYPES = ("iae", "ise", "itae", "mean_abs", "thesis_fitness")
THESIS_GROUPS = ("position", "velocity", "acceleration")
#: defaults of the thesis's PSO (Table 3.5): 25 particles, 625 iterations, c1 1, c2 2, w 0.5
PSO_DEFAULTS = {"particles": 25, "iterations": 625, "c1": 1.0, "c2": 2.0, "inertia": 0.5,
                "velocity_clamp": None, "seed": None}
DE_DEFAULTS = {"particles": 25, "iterations": 625, "mutation": (0.5, 1.0), "recombination": 0.7,
               "strategy": "best1bin", "tol": 0.0, "seed": None}
DEFAULT_PENALTY = 1e9

_KEY = re.compile(r"^([A-Za-z_][A-Za-z0-9_/]*)\.([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
_SIGNAL = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*\.[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class TunedParam:
    """One tuned parameter: ``block.param`` (``index`` for one element of a vector)."""

    key: str
    block: str
    param: str
    index: int | None
    low: float
    high: float
    line: int | None = None


@dataclass(frozen=True)
class Signal:
    """A cost signal: a recorded name, or the difference ``plus - minus`` of two."""

    text: str
    plus: str
    minus: str | None = None
    line: int | None = None

    @property
    def names(self) -> tuple:
        return (self.plus,) if self.minus is None else (self.plus, self.minus)


@dataclass(frozen=True)
class CostTerm:
    """``weight * sum over signals and elements of kind(signal)`` over the time window.

    ``exclude`` lists times whose sample (the first at or after each) is left out, e.g.
    the instant a step acts, where an error jumps by an amount no parameter can change.
    """

    kind: str                      # iae | ise | itae | mean_abs
    signals: tuple
    weight: float = 1.0
    window: tuple | None = None
    label: str = ""
    line: int | None = None
    exclude: tuple = ()


@dataclass(frozen=True)
class TuneSpec:
    """A parsed tuning spec (plain, picklable data: it travels to worker processes)."""

    parameters: tuple
    cost: tuple
    optimizer: str = "pso"
    options: dict = field(default_factory=dict)
    penalty: float = DEFAULT_PENALTY
    overrides: dict = field(default_factory=dict)
    description: str = ""
    file: str | None = None
    cost_type: str = ""

    @property
    def names(self) -> list:
        return [p.key for p in self.parameters]

    def with_optimizer(self, optimizer=None, **options) -> "TuneSpec":
        """This spec with another optimizer and/or options (None values are ignored).

        Options the other optimizer does not know are dropped; the shared ones
        (``particles``, ``iterations``, ``seed``) are kept.
        """
        name = optimizer or self.optimizer
        if name not in OPTIMIZERS:
            raise DiagramError(f"unknown optimizer '{name}' (known: {', '.join(OPTIMIZERS)})")
        defaults = PSO_DEFAULTS if name == "pso" else DE_DEFAULTS
        merged = dict(defaults)
        merged.update({k: v for k, v in self.options.items() if k in defaults})
        for key, value in options.items():
            if value is not None:
                merged[key] = value
        _check_options(name, merged, Location(self.file))
        return replace(self, optimizer=name, options=merged)


# ----------------------------------------------------------------------------- loading
def load_spec(source, *, text: bool = False) -> TuneSpec:
    """Read a tuning spec from a YAML file (or YAML text with ``text=True``).

    Raises
    ------
    DiagramError
        Every problem found, each with the spec's file:line.
    """
    if text:
        doc, file = load_text(source, "<spec>"), "<spec>"
    else:
        file = str(source)
        if not Path(source).is_file():
            raise DiagramError(Problem(f"tuning spec not found: {source}", Location(file)))
        doc = load_file(source)
    return _SpecReader(file).read(doc)


class _SpecReader:
    def __init__(self, file):
        self.file = file
        self.problems: list[Problem] = []

    def add(self, message, line=None):
        self.problems.append(Problem(message, Location(self.file, line)))

    def read(self, doc) -> TuneSpec:
        if not isinstance(doc, dict):
            raise DiagramError(Problem("a tuning spec must be a mapping with 'parameters' and 'cost'",
                                       Location(self.file, getattr(doc, "line", None))))
        self.unknown_keys(doc, TOP_KEYS, "tuning spec")
        self.duplicates(doc)
        params = self.parameters(doc.get("parameters"), _line(doc, "parameters"))
        optimizer = doc.get("optimizer", "pso")
        if optimizer not in OPTIMIZERS:
            self.add(f"unknown optimizer {optimizer!r} (known: {', '.join(OPTIMIZERS)})",
                     _line(doc, "optimizer"))
            optimizer = "pso"
        options = self.options(optimizer, doc.get("options", {}), _line(doc, "options"))
        cost, cost_type = self.cost(doc.get("cost"), _line(doc, "cost"))
        penalty = self.number(doc.get("penalty", DEFAULT_PENALTY), "penalty", _line(doc, "penalty"))
        overrides = doc.get("set", {}) or {}
        if not isinstance(overrides, dict):
            self.add("'set' must map NAME to VALUE (e.g. {time.stop: 2})", _line(doc, "set"))
            overrides = {}
        description = doc.get("description", "") or ""
        if self.problems:
            raise DiagramError(self.problems)
        return TuneSpec(tuple(params), tuple(cost), optimizer, options, float(penalty),
                        dict(overrides), str(description), self.file, cost_type)

    def duplicates(self, node):
        """A key written twice in any mapping (YAML would silently keep the last one)."""
        if isinstance(node, dict):
            for key, line in getattr(node, "duplicates", []):
                self.add(f"'{key}' is given twice", line)
            for value in node.values():
                self.duplicates(value)
        elif isinstance(node, list):
            for value in node:
                self.duplicates(value)

    def unknown_keys(self, mapping, known, what):
        for key in mapping:
            if key not in known:
                import difflib
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                self.add(f"unknown key '{key}' in {what}{hint} (known: {', '.join(known)})",
                         _line(mapping, key))

    # ------------------------------------------------------------------ values
    def number(self, raw, what, line):
        try:
            value = float(to_float(evaluate(raw)))
        except (ExpressionError, DiagramError, TypeError) as exc:
            self.add(f"{what}: {_message(exc)}", line)
            return math.nan
        if not math.isfinite(value):
            self.add(f"{what} must be finite, got {raw!r}", line)
        return value

    def parameters(self, raw, line):
        if raw is None:
            self.add("missing 'parameters': the block.param names to tune with [low, high] bounds", line)
            return []
        if not isinstance(raw, dict) or not raw:
            self.add("'parameters' must map block.param to [low, high]", line)
            return []
        out = []
        for key, bounds in raw.items():
            at = _line(raw, key)
            match = _KEY.match(str(key))
            if not match:
                self.add(f"parameter '{key}': expected block.param or block.param[i]", at)
                continue
            low, high = self.bounds(key, bounds, at)
            index = int(match.group(3)) if match.group(3) is not None else None
            out.append(TunedParam(str(key), match.group(1), match.group(2), index, low, high, at))
        return out

    def bounds(self, key, raw, line):
        if isinstance(raw, dict):
            self.unknown_keys(raw, ("low", "high"), f"the bounds of '{key}'")
            if "low" not in raw or "high" not in raw:
                self.add(f"parameter '{key}': bounds need both low and high", line)
                return math.nan, math.nan
            raw = [raw["low"], raw["high"]]
        if not isinstance(raw, list) or len(raw) != 2:
            self.add(f"parameter '{key}': expected bounds [low, high], got {raw!r}", line)
            return math.nan, math.nan
        low = self.number(raw[0], f"parameter '{key}': lower bound", line)
        high = self.number(raw[1], f"parameter '{key}': upper bound", line)
        if math.isfinite(low) and math.isfinite(high) and not low < high:
            self.add(f"parameter '{key}': the lower bound {low:g} must be below the upper bound {high:g}", line)
        return low, high

    def options(self, optimizer, raw, line):
        defaults = PSO_DEFAULTS if optimizer == "pso" else DE_DEFAULTS
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            self.add("'options' must be a mapping", line)
            return dict(defaults)
        self.unknown_keys(raw, tuple(defaults), f"the options of {optimizer}")
        merged = dict(defaults)
        merged.update({k: _coerce(raw[k]) for k in raw if k in defaults})
        try:
            _check_options(optimizer, merged, Location(self.file, line), raw)
        except DiagramError as exc:
            self.problems.extend(exc.problems)
        return merged

    # ------------------------------------------------------------------ cost
    def cost(self, raw, line):
        if raw is None:
            self.add("missing 'cost': e.g. {type: iae, signals: [rec.e]} or {type: thesis_fitness, ...}", line)
            return [], ""
        items = raw if isinstance(raw, list) else [raw]
        terms, types = [], []
        for i, item in enumerate(items):
            at = raw.line_of(i) if isinstance(raw, LocList) else line
            if not isinstance(item, dict):
                self.add(f"a cost term must be a mapping with 'type', got {item!r}", at)
                continue
            kind = item.get("type")
            types.append(str(kind))
            at = getattr(item, "line", None) or at
            if kind == "thesis_fitness":
                terms += self.thesis_terms(item, at)
            elif kind in COST_TYPES:
                terms += self.generic_term(item, at)
            else:
                self.add(f"unknown cost type {kind!r} (known: {', '.join(COST_TYPES)})",
                         _line(item, "type", at))
        return terms, "+".join(types)

    def common(self, item, at):
        window = item.get("window")
        if window is not None:
            wline = _line(item, "window", at)
            if not isinstance(window, list) or len(window) != 2:
                self.add(f"window: expected [start, stop] in s, got {window!r}", wline)
                window = None
            else:
                start = self.number(window[0], "window start", wline)
                stop = self.number(window[1], "window stop", wline)
                if math.isfinite(start) and math.isfinite(stop) and not start < stop:
                    self.add(f"window: start {start:g} must be before stop {stop:g}", wline)
                window = (start, stop)
        weight = self.number(item.get("weight", 1.0), "weight", _line(item, "weight", at))
        return window, weight

    def exclude(self, item, at) -> tuple:
        """The optional ``exclude: [t, ...]`` of a term: times in s (an empty tuple without)."""
        raw = item.get("exclude")
        if raw is None:
            return ()
        line = _line(item, "exclude", at)
        if not isinstance(raw, list) or not raw:
            self.add(f"exclude: expected a list of times in s, got {raw!r}", line)
            return ()
        return tuple(self.number(v, "exclude time", line) for v in raw)

    def generic_term(self, item, at):
        self.unknown_keys(item, ("type", "signals", "weight", "window", "exclude", "label"),
                          f"a {item['type']} cost")
        window, weight = self.common(item, at)
        exclude = self.exclude(item, at)
        label = item.get("label", item["type"])
        if not isinstance(label, str) or not label:
            self.add(f"label: expected a name, got {label!r}", _line(item, "label", at))
            label = item["type"]
        signals = self.signals(item.get("signals"), "signals", _line(item, "signals", at))
        return [CostTerm(item["type"], tuple(signals), weight, window, label, at, exclude)] if signals else []

    def thesis_terms(self, item, at):
        self.unknown_keys(item, ("type",) + THESIS_GROUPS + ("weight", "window"), "a thesis_fitness cost")
        window, weight = self.common(item, at)
        terms = []
        for group in THESIS_GROUPS:
            if group not in item:
                continue
            signals = self.signals(item[group], group, _line(item, group, at))
            if signals:
                terms.append(CostTerm("mean_abs", tuple(signals), weight, window, group, _line(item, group, at)))
        if not any(g in item for g in THESIS_GROUPS):
            self.add("thesis_fitness needs at least one of position, velocity, acceleration "
                     "(lists of recorded error signals)", at)
        return terms

    def signals(self, raw, what, line):
        if isinstance(raw, str):
            raw = LocList([raw])
            raw.line, raw.item_lines = line, [line]
        if not isinstance(raw, list) or not raw:
            self.add(f"{what}: expected a list of recorded signals (rec.e or rec.ref - rec.y)", line)
            return []
        out = []
        for i, text in enumerate(raw):
            at = raw.line_of(i) if isinstance(raw, LocList) else line
            parts = [s.strip() for s in text.split("-")] if isinstance(text, str) else []
            if not parts or len(parts) > 2 or not all(_SIGNAL.match(p) for p in parts):
                self.add(f"{what}: {text!r} is not a recorded signal name (recorder.input) "
                         f"or a difference 'rec.a - rec.b'", at)
                continue
            out.append(Signal(str(text), parts[0], parts[1] if len(parts) == 2 else None, at))
        return out


def _check_options(optimizer, options, where, raw=None):
    """Check option values; raise DiagramError naming the option's line."""
    problems = []
    lines = raw.key_lines if isinstance(raw, LocDict) else {}

    def bad(key, message):
        problems.append(Problem(f"option '{key}': {message}", Location(where.file, lines.get(key, where.line))))

    for key in ("particles", "iterations"):
        value = options[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            bad(key, f"expected a positive whole number, got {value!r}")
    if isinstance(options["particles"], int) and optimizer == "de" and options["particles"] < 5:
        bad("particles", "differential evolution needs a population of at least 5")
    if isinstance(options["particles"], int) and optimizer == "pso" and options["particles"] < 2:
        bad("particles", "a swarm needs at least 2 particles")
    seed = options["seed"]
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        bad("seed", f"expected a non-negative whole number or null, got {seed!r}")
    if optimizer == "pso":
        for key in ("c1", "c2", "inertia"):
            if not _real(options[key]) or options[key] < 0:
                bad(key, f"expected a non-negative number, got {options[key]!r}")
        clamp = options["velocity_clamp"]
        if clamp is not None and (not _real(clamp) or not clamp > 0):
            bad("velocity_clamp", f"expected null or a positive fraction of each range, got {clamp!r}")
    else:
        mutation = options["mutation"]
        pair = list(mutation) if isinstance(mutation, (list, tuple)) else [mutation]
        if len(pair) not in (1, 2) or not all(_real(m) and 0 <= m <= 2 for m in pair):
            bad("mutation", f"expected a number or [min, max] within [0, 2], got {mutation!r}")
        if not _real(options["recombination"]) or not 0 <= options["recombination"] <= 1:
            bad("recombination", f"expected a number within [0, 1], got {options['recombination']!r}")
        if not _real(options["tol"]) or options["tol"] < 0:
            bad("tol", f"expected a non-negative number, got {options['tol']!r}")
        if not isinstance(options["strategy"], str):
            bad("strategy", f"expected a scipy strategy name such as best1bin, got {options['strategy']!r}")
    if problems:
        raise DiagramError(problems)


def _coerce(value):
    """YAML reads ``1e-3`` as text: numbers written as expressions become floats."""
    if isinstance(value, str) and value.strip() and value.strip()[0] in "0123456789.+-(":
        try:
            return float(to_float(evaluate(value)))
        except (ExpressionError, DiagramError):
            return value
    if isinstance(value, list):
        return [_coerce(v) for v in value]
    return value


def _real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _line(mapping, key, default=None):
    if isinstance(mapping, LocDict):
        return mapping.key_lines.get(key, mapping.line if default is None else default)
    return default


def _message(exc) -> str:
    if isinstance(exc, DiagramError):
        return "; ".join(p.message for p in exc.problems)
    return str(exc)

"""The workbench's analysis back end: pure functions returning JSON-able dicts.

Each function is the body of one workbench API answer (``/api/linearize``, ``/api/rlocus``,
``/api/rlocus/point``, ``/api/design``, ``/api/export-fmu``, ``/api/report``; see the
workbench API contract).  The work is simwire's own: :func:`simwire.analysis.linearize`
and the CLI's channel reduction (``simwire linearize``), :func:`root_locus_map` as
``simwire rlocus`` calls it, :func:`simwire.analysis.design` with
:func:`~simwire.analysis.present.design_rows` (``simwire design``), the step metrics of
:mod:`simwire.analysis.stepinfo`, :func:`simwire.fmus.export.export_fmu` and
:func:`simwire.report.build_report`.

JSON conventions: lists of Python floats (no numpy types), a complex number as
``[re, im]``, a non-finite number as ``null``.  Every error is a
:class:`simwire.errors.DiagramError` with a message naming the expression, block or port.
"""

from __future__ import annotations

import math
import secrets
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DiagramError
from ..results import json_value

MAX_SESSIONS = 32        # root-locus sessions kept for rlocus_point (least recently used dropped)
BODE_POINTS = 400
MAX_STEP_POINTS = 2000


# ----------------------------------------------------------------------------- JSON helpers
# the answers' numbers in fixed shapes (a real, [re, im], lists of them), through the one
# JSON conversion (results.json_value: non-finite values become None)
def _num(value):
    """A Python float (the real part), or None when not finite."""
    return json_value(float(np.real(value)))


def _pair(value):
    """``[re, im]`` of a complex number (None parts when not finite)."""
    return json_value(complex(value))


def _floats(values):
    return json_value(np.asarray(values, float).ravel())


def _pairs(values):
    return json_value(np.atleast_1d(np.asarray(values, complex)))


# ----------------------------------------------------------------------------- diagrams
def _diagram_source(diagram_path, folder=None):
    """A diagram file path or shipped name from ``shipped:NAME``, ``NAME`` or a path.

    A relative path is taken relative to ``folder`` when given.
    """
    if diagram_path is None:
        raise DiagramError("no diagram given (a path or shipped:NAME)")
    text = str(diagram_path)
    if text.startswith("shipped:"):
        from ..diagram import find_diagram
        name = text[len("shipped:"):]
        path = find_diagram(name)
        if not path.is_file():
            raise DiagramError(f"no shipped diagram named {name!r}")
        return str(path)
    path = Path(text)
    if folder is not None and not path.is_absolute():
        candidate = Path(folder) / path
        if candidate.exists():
            return str(candidate)
    return text


def _overrides(overrides):
    """``{"pid.kp": "12"}`` with YAML texts parsed as ``--set`` parses them."""
    from ..yamlio import load_text
    parsed = {}
    for key, value in (overrides or {}).items():
        if not isinstance(key, str) or not key.strip():
            raise DiagramError(f"override name {key!r}: expected block.param or time.NAME")
        if isinstance(value, str):
            if not value.strip():
                raise DiagramError(f"override {key}: no value")
            try:
                value = load_text(value)
            except DiagramError as exc:
                raise DiagramError(f"override {key}: {exc}") from None
        parsed[key.strip()] = value
    return parsed


# ----------------------------------------------------------------------------- linearize
def _channel(diagram_path, overrides, input, output):
    """The CLI's minimal SISO channel (``simwire linearize``) of a diagram."""
    import control as ct
    from ..analysis import linearize
    from ..cli_analysis import siso_channel
    if not isinstance(input, str) or not isinstance(output, str):
        raise DiagramError("linearize: give one input and one output, each written block.port")
    sys = linearize(_diagram_source(diagram_path), [input], [output], overrides=_overrides(overrides))
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise DiagramError(f"linearize: {input} -> {output} is {sys.ninputs} x {sys.noutputs} "
                           f"(vector ports); the workbench shows one scalar channel")
    return siso_channel(ct, sys, 0, 0, sys.input_labels[0], sys.output_labels[0])


def _default_w(poles, zeros):
    """Log-spaced rad/s over the decades around the non-zero pole and zero magnitudes."""
    mags = [abs(r) for r in list(poles) + list(zeros) if np.isfinite(r) and abs(r) > 1e-9]
    lo, hi = (min(mags), max(mags)) if mags else (1.0, 1.0)
    return np.logspace(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1, BODE_POINTS)


def _bode(sys, w):
    import control as ct
    response = ct.frequency_response(sys, np.asarray(w, float))
    mag = np.squeeze(response.magnitude)
    with np.errstate(divide="ignore"):
        mag_db = 20 * np.log10(mag)
    phase = np.degrees(np.unwrap(np.squeeze(response.phase)))
    return {"w": _floats(response.omega), "mag_db": _floats(mag_db), "phase_deg": _floats(phase)}


def _step(sys, t_end=None):
    """``{"t", "y"}`` of python-control's unit-step response (its horizon unless ``t_end``)."""
    import control as ct
    if t_end is not None and sys.dt:
        t_end = max(t_end, 20 * sys.dt)
    response = ct.step_response(sys, t_end) if t_end else ct.step_response(sys)
    t, y = np.asarray(response.time, float), np.squeeze(response.outputs).astype(float)
    stride = max(1, math.ceil(t.size / MAX_STEP_POINTS))
    return {"t": _floats(t[::stride]), "y": _floats(y[::stride])}


def linearize_view(diagram_path, overrides, input, output, w=None) -> dict:
    """A diagram's transfer function between two ports, with its Bode and step responses.

    Parameters
    ----------
    diagram_path : str or Path
        Diagram file, shipped name, or ``shipped:NAME``.
    overrides : dict or None
        ``{"block.param": YAML text or value}`` as ``--set`` takes them.
    input, output : str
        ``block.port`` (the input opens the loop there, as ``simwire linearize``).
    w : array_like, optional
        Bode frequencies in rad/s (default: log-spaced over the decades around the poles
        and zeros).

    Returns
    -------
    dict
        ``{"input", "output", "num", "den", "dt": None, "poles": [[re, im]...], "zeros",
        "dcgain", "bode": {"w", "mag_db", "phase_deg"}, "step": {"t", "y"}}``; num/den
        of the minimal realization ``simwire linearize`` prints.
    """
    import control as ct
    ch = _channel(diagram_path, overrides, input, output)
    sys = ct.tf(ch["num"], ch["den"])
    return {"input": ch["input"], "output": ch["output"], "num": _floats(ch["num"]),
            "den": _floats(ch["den"]), "dt": None, "poles": _pairs(ch["_poles"]),
            "zeros": _pairs(ch["_zeros"]), "dcgain": _num(ch["dcgain"]),
            "bode": _bode(sys, _default_w(ch["_poles"], ch["_zeros"]) if w is None else w),
            "step": _step(sys)}


# ----------------------------------------------------------------------------- root locus
@dataclass
class _Session:
    """A root-locus loop kept for :func:`rlocus_point`."""

    loop: object          # L = C P
    data: object          # RootLocusData
    dt: float | None


_SESSIONS: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


def _remember(session) -> str:
    key = secrets.token_urlsafe(12)
    with _LOCK:
        _SESSIONS[key] = session
        while len(_SESSIONS) > MAX_SESSIONS:
            _SESSIONS.popitem(last=False)
    return key


def _recall(key) -> _Session:
    with _LOCK:
        session = _SESSIONS.get(key) if isinstance(key, str) else None
        if session is None:
            raise DiagramError(f"unknown or expired root-locus session {key!r}: compute the locus again")
        _SESSIONS.move_to_end(key)
        return session


def _loop(plant, controller, dt, hold, diagram_path, overrides, input, output):
    """``(P, C or None, T)`` as ``simwire rlocus`` builds them (a diagram's plant linearized)."""
    import control as ct
    from ..analysis import as_plant, as_tf
    from ..analysis.tf import sample_time
    if plant is None or (isinstance(plant, str) and not plant.strip()):
        if diagram_path is None:
            raise DiagramError("rlocus: give a plant expression, or a diagram with input and output ports")
        ch = _channel(diagram_path, overrides, input, output)
        plant = ct.tf(ch["num"], ch["den"])
    P = as_plant(plant, sample_time(dt), hold or "zoh")
    T = P.dt or None
    C = as_tf(controller, dt=T) if isinstance(controller, str) and controller.strip() else None
    if C is not None and bool(C.dt) != bool(P.dt):
        raise DiagramError("rlocus: the controller must be in z when the plant is discrete (dt), in s otherwise")
    return P, C, T


def rlocus_view(plant=None, controller=None, dt=None, hold="zoh", diagram_path=None, overrides=None,
                input=None, output=None, gain=None) -> dict:
    """The root locus of ``1 + k C P = 0`` as ``simwire rlocus`` computes it, kept as a session.

    Parameters
    ----------
    plant : str, optional
        Plant expression in ``s`` (or ``z`` with ``dt``), e.g. ``"3.492/s^2"``; without it the
        plant is the diagram's channel ``input -> output`` (see :func:`linearize_view`).
    controller : str, optional
        Controller ``C`` in the plant's variable after sampling (``"(z-0.6475)/z"``); default 1.
    dt : float or str, optional
        Sample time (``"1/69.9"``): a plant in ``s`` is sampled with ``hold``.
    hold : {"zoh", "foh", "tustin", "matched"}
    diagram_path, overrides, input, output
        The diagram and ports of a linearized plant.
    gain : float, optional
        A gain added to the locus (as ``simwire rlocus --gain``).

    Returns
    -------
    dict
        ``{"branches": [[[re, im]...] per branch], "gains", "open_poles", "open_zeros", "dt",
        "open_loop": text, "session"}``; ``branches[j][i]`` is at ``gains[i]``.
    """
    from ..analysis import format_zpk, root_locus_map
    P, C, T = _loop(plant, controller, dt, hold, diagram_path, overrides, input, output)
    L = C * P if C is not None else P
    data = root_locus_map(L, extra_gains=[_gain(gain)] if gain else ())
    return {"branches": [_pairs(data.roots[:, j]) for j in range(data.roots.shape[1])],
            "gains": _floats(data.gains), "open_poles": _pairs(data.poles), "open_zeros": _pairs(data.zeros),
            "dt": T, "open_loop": format_zpk(L), "session": _remember(_Session(L, data, T))}


def _gain(value) -> float:
    """A loop gain: a finite number >= 0."""
    try:
        k = float(value)
    except (TypeError, ValueError):
        raise DiagramError(f"rlocus: the gain must be a number, got {value!r}") from None
    if isinstance(value, bool) or not (math.isfinite(k) and k >= 0):
        raise DiagramError(f"rlocus: the gain must be a finite number >= 0, got {value!r}")
    return k


def _loop_value(L, point):
    num, den = L.num[0][0], L.den[0][0]
    return complex(np.polyval(num, point)), complex(np.polyval(den, point))


def _distance(data, k, point):
    """How far the nearest closed-loop pole at gain ``k`` is from ``point``."""
    roots = data.at(k)
    return float(np.min(np.abs(roots - point))) if roots.size else math.inf


def _gain_candidates(session, point):
    """Gains that may put a pole at ``point``: ``-1/L(p)`` projected, and the locus's nearest, refined."""
    from scipy.optimize import minimize_scalar
    data = session.data
    n, d = _loop_value(session.loop, point)
    candidates = [0.0]
    if n != 0:
        k = -d / n
        candidates += [k.real, abs(k)]
    i, _j = np.unravel_index(np.argmin(np.abs(data.roots - point)), data.roots.shape)
    gains = data.gains
    lo, hi = gains[max(i - 1, 0)], gains[i + 1] if i + 1 < gains.size else 10 * max(gains[-1], 1.0)
    candidates.append(float(gains[i]))
    if hi > lo:
        best = minimize_scalar(lambda k: _distance(data, k, point), bounds=(lo, hi), method="bounded",
                               options={"xatol": 1e-10 * max(hi, 1.0)})
        candidates.append(float(best.x))
    return [k for k in candidates if math.isfinite(k) and k >= 0]


def _gain_at_point(session, point):
    try:
        p = complex(point[0], point[1])
    except (TypeError, ValueError, IndexError):
        raise DiagramError(f"rlocus point: expected [re, im], got {point!r}") from None
    if not (math.isfinite(p.real) and math.isfinite(p.imag)):
        raise DiagramError(f"rlocus point: expected finite [re, im], got {point!r}")
    return min(_gain_candidates(session, p), key=lambda k: _distance(session.data, k, p))


def _closed_loop_step(L, k, poles, dt):
    """``(step, metrics, stable)`` of the unity feedback of ``k L``."""
    import control as ct
    from ..analysis import step_metrics_sys
    closed = ct.feedback(k * L, 1)
    stable = bool(np.all(np.abs(poles) < 1) if dt else np.all(np.real(poles) < 0)) and k > 0
    none = {"overshoot_percent": None, "rise_time": None, "settling_time": None}
    if not stable:
        return {"t": [], "y": []}, none, False
    try:
        m = step_metrics_sys(closed)
    except DiagramError:   # a zero DC gain: no step to measure
        return _step(closed), none, True
    t_end = 3 * m.settling_time if np.isfinite(m.settling_time) and m.settling_time > 0 else None
    metrics = {"overshoot_percent": _num(m.overshoot), "rise_time": _num(m.rise_time),
               "settling_time": _num(m.settling_time), "peak": _num(m.peak), "peak_time": _num(m.peak_time),
               "final": _num(m.steady_state)}
    return _step(closed, t_end), metrics, True


def rlocus_point(session, gain=None, point=None) -> dict:
    """Closed-loop poles and step of a locus session at a gain, or at a dragged pole.

    Parameters
    ----------
    session : str
        The ``session`` of a :func:`rlocus_view` answer.
    gain : float, optional
        Loop gain ``k >= 0``.
    point : [re, im], optional
        A wanted closed-loop pole (in the locus's plane): the gain whose closed-loop pole
        comes nearest to it is used (``-1/L(p)`` when ``p`` is on the locus).

    Returns
    -------
    dict
        ``{"gain", "poles": [[re, im]...], "nearest": [re, im] (with a point), "stable",
        "step": {"t", "y"} (empty when unstable), "metrics": {"overshoot_percent",
        "rise_time", "settling_time", "peak", "peak_time", "final"}}``; the step is the
        unity feedback of ``k C P`` (discrete when the locus is), its metrics 10-90 % rise
        and 2 % settling (:func:`simwire.analysis.step_metrics_sys`).
    """
    s = _recall(session)
    if (gain is None) == (point is None):
        raise DiagramError("rlocus point: give either a gain or a point [re, im]")
    k = _gain_at_point(s, point) if point is not None else _gain(gain)
    poles = s.data.at(k)
    step, metrics, stable = _closed_loop_step(s.loop, k, poles, s.dt)
    answer = {"gain": k, "poles": _pairs(poles), "stable": stable, "step": step, "metrics": metrics}
    if point is not None:
        p = complex(point[0], point[1])
        answer["nearest"] = _pair(poles[np.argmin(np.abs(poles - p))])
    return answer


# ----------------------------------------------------------------------------- design
def design_view(plant, controller_kind="pd", overshoot=None, rise_time=None, dt=None, hold="zoh",
                **kw) -> dict:
    """What ``simwire design`` prints, as JSON: its rows, the gains, the note.

    Parameters
    ----------
    plant : str
        Plant expression (``"3.492/s^2"``).
    controller_kind : {"pd", "pid"}
    overshoot, rise_time : float
        Percent overshoot and rise time in s.
    dt : float or str, optional
        Sample time (``"1/69.9"``); the plant is sampled with ``hold``.
    hold : str
    **kw
        ``formulas``, ``rise``, ``integral_zero`` of :func:`simwire.analysis.design`.

    Returns
    -------
    dict
        ``{"kind", "title", "rows": [[quantity, value text]...], "gains": {...}, "dt",
        "note", "design": Design.as_dict(), "step": {"t", "y"} or None}``.
    """
    from ..analysis import design
    from ..analysis.present import design_rows
    from ..analysis.tf import sample_time
    unknown = set(kw) - {"formulas", "rise", "integral_zero"}
    if unknown:
        raise DiagramError(f"design: unknown option(s) {', '.join(sorted(unknown))}")
    kind = str(controller_kind or "pd").lower()
    T = sample_time(dt)
    d = design(plant, kind, overshoot=_spec(overshoot, "overshoot"), rise_time=_spec(rise_time, "rise_time"),
               dt=T, hold=hold or "zoh", **{k: v for k, v in kw.items() if v is not None})
    title = f"{kind.upper()} design for {plant}" + (f", {hold} at T = {d.dt:.6g} s" if d.dt else ", continuous")
    t_end = 3 * d.step.settling_time if d.step is not None and np.isfinite(d.step.settling_time) else None
    return {"kind": kind, "title": title, "rows": [[k, v] for k, v in design_rows(d)],
            "gains": json_value(d.gains), "dt": d.dt, "note": d.note, "design": json_value(d.as_dict()),
            "step": _step(d.closed_loop, t_end) if d.step is not None else None}


def _spec(value, name):
    if value is None:
        raise DiagramError(f"design: give {name}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise DiagramError(f"design: {name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise DiagramError(f"design: {name} must be finite, got {value!r}")
    return value


def gains_overrides(design_result, block="pid", diagram_path=None) -> dict:
    """The diagram overrides that put a design's gains into a ``control.pid`` block.

    Parameters
    ----------
    design_result : dict or Design
        A :func:`design_view` answer, its ``gains``, or a :class:`simwire.analysis.Design`.
    block : str
        The controller block (its ``kp``, ``ki``, ``kd`` parameters).
    diagram_path : str or Path, optional
        When given, check that the diagram has ``block`` and that its type has the
        parameters (the ``control.pid`` block has ``kp``, ``ki``, ``kd``).

    Returns
    -------
    dict
        ``{"pid.kp": kp, "pid.kd": kd}`` (and ``"pid.ki"`` for a PID).  A discrete PD's
        ``Ko + Kt (1 - z^-1)/T`` maps to ``kp = Ko``, ``kd = Kt``.
    """
    gains = getattr(design_result, "gains", design_result)
    if isinstance(gains, dict) and isinstance(gains.get("gains"), dict):
        gains = gains["gains"]
    if not isinstance(gains, dict) or "kp" not in gains:
        raise DiagramError("apply gains: expected a design (with gains kp, kd, ki)")
    if not isinstance(block, str) or not block.strip() or "." in block:
        raise DiagramError(f"apply gains: bad block name {block!r}")
    overrides = {f"{block}.{k}": float(gains[k]) for k in ("kp", "ki", "kd") if gains.get(k) is not None}
    if diagram_path is not None:
        _check_params(_diagram_source(diagram_path), block, [k.split(".", 1)[1] for k in overrides])
    return overrides


def _check_params(source, block, names):
    """Raise unless the diagram's ``block`` has parameters ``names``."""
    from ..block import registry
    from ..diagram import load_diagram
    spec = load_diagram(source).blocks.get(block)
    if spec is None:
        raise DiagramError(f"apply gains: {source} has no block {block!r}")
    cls = registry().get(spec.type)
    known = {p.name for p in getattr(cls, "params", ())}
    missing = [n for n in names if n not in known]
    if missing:
        raise DiagramError(f"apply gains: block {block!r} ({spec.type}) has no parameter "
                           f"{', '.join(missing)}; use a control.pid block")


# ----------------------------------------------------------------------------- actions
def _inside(folder, path) -> str:
    """``path`` relative to ``folder`` (posix), refusing one outside it."""
    root, target = Path(folder).resolve(), Path(path).resolve()
    if not target.is_relative_to(root):
        raise DiagramError(f"{path} is outside the workbench folder {folder}")
    return target.relative_to(root).as_posix()


def _out_dir(folder, name) -> Path:
    if not name or "/" in name or "\\" in name or name in (".", ".."):
        raise DiagramError(f"bad output name {name!r}")
    out = Path(folder) / "out" / "workbench" / name
    _inside(folder, out)
    return out


def _diagram_name(source, overrides=None) -> str:
    from ..diagram import load_diagram
    return load_diagram(source, overrides=overrides).name.replace("/", "_")


def export_fmu_action(folder, diagram_path, block=None, backend="c", out=None, fmi_version=2) -> dict:
    """Export a block (or the whole diagram) as an FMU under ``FOLDER/out/workbench/``.

    Parameters
    ----------
    folder : str or Path
        The workbench folder.
    diagram_path : str or Path
        Diagram (relative to ``folder``), or ``shipped:NAME``.
    block : str, optional
        The block to export (default: the whole diagram less its recorders).
    backend : {"c", "python"}
    out : str, optional
        File name of the FMU (default ``BLOCK.fmu`` or ``DIAGRAM.fmu``) in
        ``out/workbench/<diagram>/``.
    fmi_version : {2, 3}

    Returns
    -------
    dict
        ``{"file": path relative to folder, "problems": [validation problems]}``.
    """
    from ..fmus.export import export_fmu, validate
    if backend not in ("c", "python"):
        raise DiagramError(f"export FMU: unknown back end {backend!r}; use c or python")
    if out is not None and (not isinstance(out, str) or Path(out).name != out or not out.endswith(".fmu")):
        raise DiagramError(f"export FMU: the output must be a file name ending in .fmu, got {out!r}")
    source = _diagram_source(diagram_path, folder)
    name = _diagram_name(source)
    target = _out_dir(folder, name) / (out or f"{block or name}.fmu")
    rel = _inside(folder, target)
    path = export_fmu(source, target, block=block or None, backend=backend, fmi_version=int(fmi_version))
    return {"file": rel, "problems": [str(p) for p in validate(path)]}


def report_action(folder, diagram_path, overrides=None) -> dict:
    """Run a diagram and write its report under ``FOLDER/out/workbench/<diagram>/report/``.

    Parameters
    ----------
    folder : str or Path
    diagram_path : str or Path
        Diagram (relative to ``folder``), or ``shipped:NAME``.
    overrides : dict, optional
        ``{"block.param": YAML text}``.

    Returns
    -------
    dict
        ``{"file": report.html relative to folder, "markdown": report.md, "status": run status}``.
    """
    from ..report import build_report
    source = _diagram_source(diagram_path, folder)
    parsed = _overrides(overrides)
    out = _out_dir(folder, _diagram_name(source, parsed)) / "report"
    report = build_report(source, out, overrides=parsed)
    return {"file": _inside(folder, report.html), "markdown": _inside(folder, report.markdown),
            "status": report.result.meta.get("status")}

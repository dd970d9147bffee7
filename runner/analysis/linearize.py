"""Numerical linearization of a diagram or a block between named ports.

``linearize(diagram, inputs=["motor.voltage"], outputs=["motor.angle"])`` compiles the
diagram without linear fusion (so every block keeps its name), fixes an operating point
``(t, x0, u0)`` and finite-differences the master's continuous dynamics ``x' = f(x, u)``
and the chosen outputs ``y = g(x, u)``:

- an **input** ``blk.port`` naming an input port is a loop opening, like Simulink's
  "open-loop input": the signal entering that port is replaced by its operating value
  ``u0`` plus the perturbation, so the feedback through it is cut (``open_inputs=False``
  adds the perturbation to the live signal instead, keeping the loop closed).  Naming an
  *output* port perturbs the signal leaving it, seen by every block it drives;
- an **output** ``blk.port`` is an output port, or an input port (the signal arriving at
  it, e.g. a recorder's ``rec.angle``);
- the operating point: the initial states at ``t0``; for a later ``t``, the states of a
  simulation up to ``t`` (a snapshot); or ``x0`` as given.  ``u0`` defaults to the value
  the input's driver has there;
- discrete blocks are held at their outputs of the operating point (zero-order hold: the
  result is the continuous part's linearization); co-simulation units are not supported.

Central differences with steps ``eps * max(1, |value|)`` are taken for all columns at
once by running the perturbations as one batch (block code broadcasts over the batch).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import control as ct
import numpy as np

from ..errors import DiagramError


@dataclass
class _Point:
    """Where a perturbation enters or an output is read."""

    name: str
    width: int
    kind: str            # "in": an input port of `block`, "out": the signal in `slot`
    block: str = ""
    index: int = -1      # position of the port among the block's inputs
    slot: int = -1


# ----------------------------------------------------------------------------- model access
def _model(diagram, overrides=None):
    from ..compiler import compile as compile_model
    from ..diagram import Diagram, load_diagram
    from ..master import Model
    if isinstance(diagram, Model):
        if diagram.fused:
            raise DiagramError("linearize needs a model compiled with fuse=False (fused blocks lose their names)")
        return diagram
    if not isinstance(diagram, Diagram):
        if not isinstance(diagram, (str, Path)):
            raise DiagramError(f"linearize: expected a diagram file, Diagram or Model, got {type(diagram).__name__}")
        diagram = load_diagram(diagram, overrides=overrides)
    elif overrides:
        raise DiagramError("linearize: apply overrides when loading the Diagram")
    model = compile_model(diagram, fuse=False)
    if model.cosim:
        names = ", ".join(e.name for e in model.cosim)
        raise DiagramError(f"linearize does not handle co-simulation units (FMUs): {names}")
    return model


def _split_name(text, what):
    block, dot, port = str(text).strip().rpartition(".")
    if not dot or not block or not port:
        raise DiagramError(f"linearize: {what} {text!r} must be written block.port")
    return block, port


def _block(model, block, text):
    blk = model.blocks.get(block)
    if blk is None:
        import difflib
        close = difflib.get_close_matches(block, list(model.blocks), n=3)
        raise DiagramError(f"linearize: no block '{block}' for {text!r}"
                           + (f"; did you mean {', '.join(close)}?" if close else ""))
    return blk


def _input_slot(model, block, port):
    conn = model.drivers.get((block, port))
    return model.slots[conn.src] if conn else model.slots.get(("", f"{block}.{port}"))


def _resolve_input(model, text):
    block, port = _split_name(text, "input")
    blk = _block(model, block, text)
    if blk.type_name == "sink.recorder":
        raise DiagramError(f"linearize: input {text!r} is a recorder's input; perturb a block's port")
    name = blk.canonical_port(port, "in")
    if name is not None:
        index = blk.input_names().index(name)
        return _Point(text, blk.in_widths[name], "in", block, index)
    name = blk.canonical_port(port, "out")
    if name is not None:
        return _Point(text, blk.out_widths[name], "out", block, slot=model.slots[(block, name)])
    raise DiagramError(f"linearize: {blk.type_name} '{block}' has no port '{port}' (inputs: "
                       f"{', '.join(blk.input_names()) or 'none'}; outputs: {', '.join(blk.output_names())})")


def _resolve_output(model, text):
    block, port = _split_name(text, "output")
    blk = _block(model, block, text)
    name = blk.canonical_port(port, "out")
    if name is not None:
        return _Point(text, blk.out_widths[name], "out", block, slot=model.slots[(block, name)])
    name = blk.canonical_port(port, "in")
    slot = _input_slot(model, block, name) if name is not None else None
    if slot is not None:
        return _Point(text, model.signals0[slot].shape[1], "out", block, slot=slot)
    raise DiagramError(f"linearize: {blk.type_name} '{block}' has no port '{port}' (outputs: "
                       f"{', '.join(blk.output_names()) or 'none'}; inputs: {', '.join(blk.input_names())})")


# ----------------------------------------------------------------------------- operating point
def _snapshot(model, t):
    """States and signals of the master at the grid point nearest ``t`` (simulated up to it)."""
    if not model.h:
        raise DiagramError("linearize: the diagram has no time.step, so it cannot be simulated to t")
    h, t0 = float(model.h), model.t0
    if not t0 - h / 2 <= t <= float(model.diagram.time.stop) + h / 2:
        raise DiagramError(f"linearize: t = {t:g} s is outside the diagram's time span "
                           f"{t0:g} .. {float(model.diagram.time.stop):g} s (--set time.stop=T to go further)")
    # the loop's own steps, so the point is the state run() passes through
    state = model.advance(model.start(), int(round((t - t0) / h)), nonfinite="keep", stops="ignore")
    return state.t, state.X, state.XD, state.signals


def _state_vector(model, x0):
    """``x0`` as a full state row: an array of all states or ``{block: values}``."""
    X = model.x0[:1].copy()
    if isinstance(x0, dict):
        owners = dict(model.state_owner)
        for name, value in x0.items():
            if name not in owners:
                raise DiagramError(f"linearize: x0 names '{name}', which has no continuous state "
                                   f"(blocks with states: {', '.join(owners) or 'none'})")
            sl = owners[name]
            value = np.asarray(value, float).ravel()
            if value.size != sl.stop - sl.start:
                raise DiagramError(f"linearize: x0['{name}'] needs {sl.stop - sl.start} values, got {value.size}")
            X[0, sl] = value
        return X
    value = np.asarray(x0, float).ravel()
    if value.size != model.nx:
        raise DiagramError(f"linearize: x0 needs {model.nx} values (all continuous states), got {value.size}")
    return value.reshape(1, -1)


def _input_values(points, u0, base):
    """Operating input values: ``u0`` as given (list or ``{name: value}``), else ``base``."""
    if u0 is None:
        return base
    if isinstance(u0, dict):
        unknown = set(u0) - {p.name for p in points}
        if unknown:
            raise DiagramError(f"linearize: u0 names {', '.join(sorted(unknown))}, not among the inputs")
        values = [u0.get(p.name) for p in points]
    else:
        values = list(u0)
        if len(values) != len(points):
            raise DiagramError(f"linearize: u0 has {len(values)} values for {len(points)} inputs")
    out = []
    for p, value, default in zip(points, values, base):
        v = default if value is None else np.broadcast_to(np.asarray(value, float).reshape(1, -1), (1, p.width))
        out.append(np.array(v, float))
    return out


# ----------------------------------------------------------------------------- differentiation
def _jacobian(fun, z0, eps):
    """Central differences of ``fun`` (a batch of rows -> ``(dx, y)`` rows) at ``z0``."""
    n = z0.size
    steps = eps * np.maximum(1.0, np.abs(z0))
    Z = np.repeat(z0[None, :], 2 * n, axis=0)
    idx = np.arange(n)
    Z[2 * idx, idx] += steps
    Z[2 * idx + 1, idx] -= steps
    F = fun(Z)
    return ((F[0::2] - F[1::2]) / (2.0 * steps[:, None])).T


def _columns(name, width):
    # python-control reserves '.' in signal names: block.port becomes block:port
    name = name.replace(".", ":")
    return [name] if width == 1 else [f"{name}[{i}]" for i in range(width)]


def _state_names(model):
    names = []
    for block, sl in model.state_owner:
        blk = model.blocks[block]
        for state in blk.states:
            names += _columns(f"{block}.{state.name}", blk.state_widths[state.name])
    return names if len(names) == model.nx else [f"x{i}" for i in range(model.nx)]


def linearize(diagram, inputs, outputs, t=None, x0=None, u0=None, eps=1e-6, overrides=None,
              open_inputs=True, *, set=None):
    """Linear model of a diagram between named ports at an operating point.

    Parameters
    ----------
    diagram : str, Path, Diagram or Model
        A diagram file (or shipped name such as ``motor_pid``), a loaded diagram, or a
        model compiled with ``fuse=False``.
    inputs, outputs : list of str
        ``block.port`` names (see the module docstring).
    t : float, optional
        Time of the operating point (default: the start).  Without ``x0`` the states
        are those of a simulation up to ``t``.
    x0 : array_like or dict, optional
        All continuous states, or ``{block: states}`` for some blocks (others initial).
    u0 : list or dict, optional
        Operating input values (default: what drives each input there).
    eps : float
        Relative finite-difference step.
    overrides : dict, optional
        Overrides applied when loading a diagram file (``{"pid.kp": 12}``), as
        :func:`simwire.load` takes them; ``set=`` is their deprecated name.
    open_inputs : bool
        Inputs open the loop (default) or add to the live signal.

    Returns
    -------
    control.StateSpace
        Inputs, outputs and states named ``block:port`` and ``block:state`` (python-control
        does not allow ``.`` in signal names), with ``[i]`` for vector elements.
    """
    from ..diagram import overrides_argument
    model = _model(diagram, overrides_argument(overrides, set, "linearize"))
    inputs = [inputs] if isinstance(inputs, str) else list(inputs)
    outputs = [outputs] if isinstance(outputs, str) else list(outputs)
    if not inputs or not outputs:
        raise DiagramError("linearize: give at least one input and one output (block.port)")
    ins = [_resolve_input(model, name) for name in inputs]
    outs = [_resolve_output(model, name) for name in outputs]
    t, X, XD, base = _operating_point(model, t, x0)
    U0 = _input_values(ins, u0, [_operating_input(model, p, base) for p in ins])
    z0 = np.concatenate([X[0]] + [u[0] for u in U0])
    fun = _dynamics(model, t, XD, base, ins, outs, U0, open_inputs)
    J = _jacobian(fun, z0, eps)
    nx = model.nx
    A, B, C, D = J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:]
    in_names = sum((_columns(p.name, p.width) for p in ins), [])
    out_names = sum((_columns(p.name, p.width) for p in outs), [])
    return ct.ss(A, B, C, D, inputs=in_names, outputs=out_names, states=_state_names(model) or None)


def _operating_point(model, t, x0):
    """``(t, X, XD, signals)``: a snapshot of a simulation up to ``t``, or ``x0`` at ``t``."""
    t = model.t0 if t is None else float(t)
    if x0 is None and t != model.t0:
        return _snapshot(model, t)
    state = model.start()
    state.t, state.X = t, model.x0[:1].copy() if x0 is None else _state_vector(model, x0)
    state.XD = [x[:1].copy() for x in model.xd0]
    model.refresh(state)  # still k = 0: every discrete block shows its state
    return t, state.X, state.XD, state.signals


def _operating_input(model, point, base):
    if point.kind == "out":
        return np.array(base[point.slot], float)
    entry = next(e for e in model.major if e.name == point.block)
    return np.array(np.broadcast_to(base[entry.ins[point.index]], (1, point.width)), float)


def _dynamics(model, t, XD, base, ins, outs, U0, open_inputs):
    """``Z rows [x, u] -> rows [f(x, u), g(x, u)]`` over one batched pass of the blocks."""
    nx = model.nx
    widths = np.cumsum([0] + [p.width for p in ins])
    at_block = {}
    for i, p in enumerate(ins):
        if p.kind == "in":
            at_block.setdefault(p.block, []).append((i, p.index))
    at_slot = {p.slot: i for i, p in enumerate(ins) if p.kind == "out"}

    def fun(Z):
        N = Z.shape[0]
        X = Z[:, :nx]
        U = [Z[:, nx + widths[i]:nx + widths[i + 1]] for i in range(len(ins))]
        if not open_inputs:
            U = [u - u0 for u, u0 in zip(U, U0)]  # perturbations only, added below
        sig = list(base)

        def read(name, slots):  # a block's inputs, perturbed where they are injection points
            u = [sig[i] for i in slots]
            for i, j in at_block.get(name, ()):
                u[j] = U[i] if open_inputs else u[j] + U[i]
            return u

        for e in model.major:
            u = read(e.name, e.ins)
            if e.mode:  # discrete: held at the operating point's outputs
                y = [base[slot] for slot in e.outs]
            else:
                y = e.outputs(t, None if e.sl is None else X[:, e.sl], u, e.p)
            for slot, value in zip(e.outs, y):
                i = at_slot.get(slot)
                if i is not None:
                    value = U[i] if open_inputs else value + U[i]
                sig[slot] = value
        dX = np.zeros((N, nx))
        for fn, sl, slots, p, name in model.derivs:  # after the pass, as the master does
            dX[:, sl] = np.broadcast_to(fn(t, X[:, sl], read(name, slots), p), (N, sl.stop - sl.start))
        Y = [np.broadcast_to(np.asarray(sig[p.slot], float), (N, p.width)) for p in outs]
        return np.hstack([dX] + Y)
    return fun


# ----------------------------------------------------------------------------- one block
def linearize_block(type_name, params=None, inputs=None, outputs=None, t=0.0, x0=None, u0=None,
                    eps=1e-6, in_widths=None):
    """Linear model of one block at an operating point.

    Parameters
    ----------
    type_name : str
        Registered block type (``"math.product"``).
    params : dict, optional
        Parameter values as in a diagram.
    inputs, outputs : list of str, optional
        Port names (default: all); inputs not listed stay at their ``u0``.
    t : float
        Time of the operating point.
    x0 : array_like, optional
        State (default: the block's initial state).
    u0 : dict, optional
        ``{port: value}`` (default zeros).
    in_widths : dict, optional
        Input widths (default 1).

    Returns
    -------
    control.StateSpace
        Continuous for static and continuous blocks (``A`` empty for static ones); for a
        discrete block, the update map ``x[k+1] = f(x, u)`` with ``dt = sample_time``.
    """
    from ..testing import make_block
    blk = make_block(type_name, params or {}, in_widths=in_widths)
    all_in, all_out = blk.input_names(), blk.output_names()
    inputs = all_in if inputs is None else [blk.canonical_port(n, "in") or _bad_port(blk, n, "in") for n in inputs]
    outputs = all_out if outputs is None else [blk.canonical_port(n, "out") or _bad_port(blk, n, "out")
                                               for n in outputs]
    u_op = {n: np.zeros((1, blk.in_widths[n])) for n in all_in}
    for name, value in (u0 or {}).items():
        port = blk.canonical_port(name, "in") or _bad_port(blk, name, "in")
        u_op[port] = np.array(np.broadcast_to(np.asarray(value, float).reshape(1, -1), (1, blk.in_widths[port])))
    n = blk.n_states if blk.kind in ("continuous", "discrete") else 0
    x_op = np.asarray(blk.initial_state(blk.p, 1) if x0 is None else x0, float).reshape(1, -1)[:, :n]
    widths = np.cumsum([0] + [blk.in_widths[name] for name in inputs])
    step = blk.update if blk.kind == "discrete" else blk.derivatives

    def fun(Z):
        N = Z.shape[0]
        u = {k: np.broadcast_to(v, (N, v.shape[1])) for k, v in u_op.items()}
        for i, name in enumerate(inputs):
            u[name] = Z[:, n + widths[i]:n + widths[i + 1]]
        U = [u[name] for name in all_in]
        x = Z[:, :n] if n else None
        y = blk.outputs(t, x, U, blk.p)
        Y = [np.broadcast_to(np.asarray(y[all_out.index(name)], float), (N, blk.out_widths[name]))
             for name in outputs]
        dx = [np.broadcast_to(step(t, x, U, blk.p), (N, n))] if n else []
        return np.hstack(dx + Y)

    z0 = np.concatenate([x_op[0]] + [u_op[name][0] for name in inputs])
    J = _jacobian(fun, z0, eps)
    A, B, C, D = J[:n, :n], J[:n, n:], J[n:, :n], J[n:, n:]
    dt = float(blk.p.sample_time) if blk.kind == "discrete" else 0
    return ct.ss(A, B, C, D, dt, inputs=sum((_columns(k, blk.in_widths[k]) for k in inputs), []),
                 outputs=sum((_columns(k, blk.out_widths[k]) for k in outputs), []))


def _bad_port(blk, name, direction):
    names = blk.input_names() if direction == "in" else blk.output_names()
    kind = "input" if direction == "in" else "output"
    raise DiagramError(f"{blk.type_name} has no {kind} port '{name}' ({kind}s: {', '.join(names) or 'none'})")

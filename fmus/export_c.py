"""Native FMU export: generated C compiled with the system C compiler, no Python on the target.

For units made of linear and discrete blocks -- ``linear.tf``, ``linear.ss``,
``linear.tf_discrete``, ``linear.ss_discrete``, ``linear.zoh``, ``linear.unit_delay``,
``linear.memory``, ``control.pid``, ``control.pd_discrete``, ``control.pid_discrete``,
``math.gain``, ``math.sum``, ``math.saturation``, ``motor.dc`` -- and any other block
whose ``linear_model`` holds for its parameters.  Each block becomes its matrices
``(A, B, C, D)`` over its stacked inputs and outputs, written as C expressions of the
FMU parameters (sympy derives them from the block's own ``linear_model`` where it can,
so a parameter set on the FMU is realized exactly as simwire realizes it), plus an
output clip for saturations and controller limits.  The generated ``doStep`` follows the
master's schedule at the diagram step: outputs in feedthrough order (discrete blocks on
their hits, held otherwise), discrete updates, one step of the diagram's solver (RK4,
Heun or Euler, the same arithmetic) for the continuous states, FMU inputs held.  At the
same step it therefore reproduces the native master to rounding (< 1e-9).

Not supported here (use ``--backend python``): sources, nonlinear blocks, controllers
with ``bumpless`` or with finite limits and an anti-windup other than ``none`` (the PD
has no integrator: its limits are a plain clip), blocks reading files.

The FMU holds ``binaries/linux64/<id>.so`` (links libc and libm only), the generated
``sources/<id>.c`` and the FMI 2.0 headers it was compiled with (fmpy's copies).
"""

from __future__ import annotations

import os
import shutil
import string
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sympy as sp

from simwire.block import Params
from simwire.errors import DiagramError

from .export import Unit, UnitParam, element_names, identifier, model_description, new_guid, param_doc

_TEMPLATE = Path(__file__).parent / "templates" / "fmu2_cs.c"
SOLVERS = {"euler": 0, "heun": 1, "rk4": 2}


def fmi_headers() -> Path:
    """The folder of fmpy's FMI 2.0 headers (fmi2Functions.h, ...)."""
    import fmpy
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise DiagramError(f"fmpy's FMI headers not found in {folder}")
    return folder


# ----------------------------------------------------------------------------- symbolic models
@dataclass
class SymModel:
    """One block as C-ready matrices of sympy expressions in the FMU parameters."""

    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix
    D: sp.Matrix
    x0: list
    clip: list | None = None            # per output element (lower, upper), or None


@dataclass
class _Symbols:
    """The FMU parameters the expressions use, created on demand per element."""

    block: object
    name: str
    local: str
    single: bool
    params: list = field(default_factory=list)
    symbols: dict = field(default_factory=dict)

    def element(self, param, index=()):
        key = (param, tuple(index))
        if key not in self.symbols:
            prm = next(q for q in self.block.params if q.name == param)
            value = np.asarray(getattr(self.block.p, param), dtype=float)
            base = param if self.single else f"{self.local}.{param}"
            vname = {i: n for n, i in element_names(base, value.shape)}[tuple(index)] if value.shape else base
            sym = sp.Symbol(identifier(f"p_{self.local}_{param}_{'_'.join(map(str, index))}".rstrip("_")))
            self.symbols[key] = sym
            self.params.append((sym, UnitParam(vname, self.name, param, tuple(index),
                                               float(value[tuple(index)]), prm.unit, param_doc(prm))))
        return self.symbols[key]

    def array(self, param):
        value = np.asarray(getattr(self.block.p, param), dtype=float)
        out = np.empty(value.shape, dtype=object)
        for idx in np.ndindex(*value.shape):
            out[idx] = self.element(param, idx)
        return out if value.shape else self.element(param)


def _mat(M, shape):
    M = np.asarray(M, dtype=object).reshape(shape)
    return sp.Matrix(shape[0], shape[1], lambda i, j: sp.nsimplify(M[i, j]) if isinstance(M[i, j], float)
                     and float(M[i, j]).is_integer() else sp.sympify(M[i, j]))


def _shapes(blk):
    n = blk.n_states
    m = sum(blk.in_widths[p] for p in blk.input_names())
    q = sum(blk.out_widths[p] for p in blk.output_names())
    return n, m, q


def _model(blk, A, B, C, D, x0=None, clip=None):
    n, m, q = _shapes(blk)
    x0 = list(np.broadcast_to(np.asarray(x0 if x0 is not None else np.zeros(n), dtype=object), (n,)))
    return SymModel(_mat(A, (n, n)), _mat(B, (n, m)), _mat(C, (q, n)), _mat(D, (q, m)), x0, clip)


def _tf(blk, s):
    num = np.atleast_1d(np.asarray(blk.p.num, dtype=float))
    den = np.atleast_1d(np.asarray(blk.p.den, dtype=float))
    if den[0] == 0 or len(num) > len(den):
        return None  # leading zeros: the numeric realization decides the order
    a = list(np.atleast_1d(s.array("den")))
    b = [0] * (len(den) - len(num)) + list(np.atleast_1d(s.array("num")))
    n = len(den) - 1
    A = np.zeros((n, n), dtype=object)
    A[0, :] = [-a[j + 1] / a[0] for j in range(n)]
    for i in range(1, n):
        A[i, i - 1] = 1
    B = np.zeros((n, 1), dtype=object)
    if n:
        B[0, 0] = 1
    C = np.array([[(b[j + 1] - b[0] * a[j + 1] / a[0]) / a[0] for j in range(n)]], dtype=object)
    return _model(blk, A, B, C, [[b[0] / a[0]]])


def _ss(blk, s):
    mats = [s.array(name) if getattr(blk.p, name) is not None else None for name in ("A", "B", "C", "D")]
    n, m, q = _shapes(blk)
    D = mats[3] if mats[3] is not None else np.zeros((q, m))
    x0 = s.array("x0") if blk.p.x0 is not None else None
    return _model(blk, mats[0], mats[1], mats[2], D, x0)


def _gain(blk, s):
    k = np.asarray(s.array("k"), dtype=object)
    w_in, w_out = blk.in_widths["in"], blk.out_widths["out"]
    if k.ndim == 2:
        D = k
    else:
        diag = np.broadcast_to(k.reshape(-1), (w_out,))
        D = np.diag(diag) if w_in == w_out else np.outer(diag, np.ones(w_in, dtype=object))
    return _model(blk, np.zeros((0, 0)), np.zeros((0, w_in)), np.zeros((w_out, 0)), D)


def _saturation(blk, s):
    w = blk.out_widths["out"]
    lo = np.broadcast_to(np.atleast_1d(s.array("lower")), (w,))
    hi = np.broadcast_to(np.atleast_1d(s.array("upper")), (w,))
    return _model(blk, np.zeros((0, 0)), np.zeros((0, w)), np.zeros((w, 0)), np.eye(w),
                  clip=list(zip(lo, hi)))


def _delay(blk, s):
    A, B, C, D = blk.linear_model(blk.p)
    w = blk.state_widths["x"]
    x0 = np.broadcast_to(np.atleast_1d(s.array("initial")), (w,))
    return _model(blk, A, B, C, D, x0)


def _symbolic_params(blk, s):
    """A copy of the block's parameters with every scalar one a sympy symbol."""
    values = {k: v for k, v in vars(blk.p).items() if k != "batched"}
    for prm in blk.params:
        if prm.kind == "scalar" and values.get(prm.name) is not None and np.isfinite(values[prm.name]):
            values[prm.name] = s.element(prm.name)
    return Params(**values)


def _controller_check(blk):
    p = blk.p
    if getattr(p, "bumpless", False):
        raise blk.error(f"{blk.type_name} with bumpless: true is not supported by the C back end "
                        f"(use --backend python)")
    limited = bool(np.isfinite(p.u_min) or np.isfinite(p.u_max))
    if limited and blk.type_name != "control.pd_discrete" and getattr(p, "anti_windup", "none") != "none":
        raise blk.error(f"{blk.type_name} with output limits and anti_windup: {p.anti_windup} is not "
                        f"supported by the C back end (use anti_windup: none or --backend python)")
    return limited


def _generic(blk, s):
    """Any block whose ``linear_model`` is exact: its matrices with symbolic parameters.

    Falls back to the numeric matrices (parameters then fixed in the C code) when the
    block's arithmetic does not take symbols.
    """
    is_linear = getattr(blk, "is_linear", lambda p: True)
    controller = hasattr(blk, "error_signs")
    limited = _controller_check(blk) if controller else False
    if getattr(blk, "linear_model", None) is None or (not controller and not is_linear(blk.p)):
        return None
    numeric = [np.asarray(M, dtype=float) for M in blk.linear_model(blk.p)]
    trial = _Symbols(blk, s.name, s.local, s.single)
    try:
        model = [np.asarray(M, dtype=object) for M in blk.linear_model(_symbolic_params(blk, trial))]
        subs = {sym: prm.value for sym, prm in trial.params}
        ok = all(np.allclose(np.asarray(sp.Matrix(M).subs(subs), dtype=float).reshape(N.shape), N,
                             rtol=1e-12, atol=1e-12) for M, N in zip(model, numeric) if N.size)
    except Exception:  # noqa: BLE001 - the block's code is not symbolic: bake its numbers
        ok = False
    if ok:
        s.params += trial.params
        s.symbols.update(trial.symbols)
    else:
        model = numeric
    A, B, C, D = model
    if controller:  # the model is from the error e = in + reference - measurement
        signs = [blk.error_signs[name] for name in blk.input_names()]
        B = np.concatenate([sg * B for sg in signs], axis=-1)
        D = np.concatenate([sg * D for sg in signs], axis=-1)
    x0 = np.asarray(blk.initial_state(blk.p, 1), dtype=float).reshape(-1)
    clip = None
    if limited:
        lo, hi = s.element("u_min"), s.element("u_max")
        clip = [(lo, hi)] * blk.out_widths["out"]
    return _model(blk, A, B, C, D, x0, clip)


_HANDLERS = {"linear.tf": _tf, "linear.tf_discrete": _tf, "linear.ss": _ss,
             "linear.ss_discrete": _ss, "math.gain": _gain, "math.saturation": _saturation,
             "linear.unit_delay": _delay, "linear.memory": _delay}


def symbolic_model(blk, s: _Symbols) -> SymModel:
    """The C-ready model of one block, or a DiagramError saying why it has none."""
    if blk.kind not in ("static", "continuous", "discrete"):
        raise blk.error(f"{blk.type_name} ({blk.kind}) cannot be exported with the C back end")
    handler = _HANDLERS.get(blk.type_name)
    model = handler(blk, s) if handler else None
    if model is None:
        model = _generic(blk, s)
    if model is None:
        raise blk.error(f"{blk.type_name} is not linear for these parameters, so the C back end "
                        f"cannot export it; use --backend python")
    return model


# ----------------------------------------------------------------------------- code generation
def _c(expr, names) -> str:
    expr = sp.sympify(expr)
    if expr.is_Number:
        v = float(expr)
        return "INFINITY" if v == np.inf else "(-INFINITY)" if v == -np.inf else repr(v)
    return sp.ccode(expr, user_functions={}).replace("\n", " ")


def _c_value(v) -> str:
    v = float(v)
    return "INFINITY" if v == np.inf else "(-INFINITY)" if v == -np.inf else repr(v)


@dataclass
class _Plan:
    name: str
    blk: object
    model: SymModel
    kind: str
    ins: list            # signal offsets of the stacked input elements
    out: int             # signal offset of the stacked outputs
    off: dict            # matrix offsets in M: A, B, C, D, clip
    xoff: int = 0
    period: int = 1
    offset: int = 0


def generate_c(unit: Unit, guid: str) -> tuple[str, list]:
    """The C source of the native FMU of ``unit`` and the FMU parameters it exports."""
    graph = unit.graph
    if unit.diagram.time.solver not in SOLVERS:
        raise DiagramError(f"the C back end integrates with {', '.join(SOLVERS)}, not with the "
                           f"diagram's solver '{unit.diagram.time.solver}'")
    common = "" if unit.single else _prefix(unit)
    sig, nsig = {}, 0
    for port in unit.inputs:
        sig[("in", port.name)] = nsig
        nsig += port.width
    plans, nm, nx, nxd, symbols = [], 0, 0, 0, []
    for name in unit.blocks:
        blk = graph.blocks[name]
        s = _Symbols(blk, name, identifier(name[len(common):]), unit.single)
        model = symbolic_model(blk, s)
        symbols += s.params
        out = nsig
        for port in blk.output_names():
            sig[(name, port)] = nsig
            nsig += blk.out_widths[port]
        off = {}
        for key, M in (("A", model.A), ("B", model.B), ("C", model.C), ("D", model.D)):
            off[key] = nm
            nm += M.rows * M.cols
        if model.clip:
            off["clip"] = nm
            nm += 2 * len(model.clip)
        plan = _Plan(name, blk, model, blk.kind, [], out, off)
        if blk.kind == "continuous" and model.A.rows:
            plan.xoff, nx = nx, nx + model.A.rows
        elif blk.kind == "discrete":
            plan.xoff, nxd = nxd, nxd + model.A.rows
            plan.period, plan.offset = graph.periods.get(name, (1, 0))
        elif blk.kind == "continuous":
            plan.kind = "static"
        plans.append(plan)
    for plan in plans:
        for port in plan.blk.input_names():
            conn = graph.drivers.get((plan.name, port))
            width = plan.blk.in_widths[port]
            start = sig.get(conn.src) if conn is not None and conn.src[0] in unit.blocks else None
            if start is None:
                item = next(p for p in unit.inputs if (plan.name, port) in p.ends)
                start = sig[("in", item.name)]
            plan.ins += list(range(start, start + width))
    used = set()
    for plan in plans:
        mdl = plan.model
        for M in (mdl.A, mdl.B, mdl.C, mdl.D):
            used |= M.free_symbols
        for e in list(mdl.x0) + [v for pair in (mdl.clip or []) for v in pair]:
            used |= sp.sympify(e).free_symbols
    symbols = [(sym, prm) for sym, prm in symbols if sym in used]
    nu = sum(p.width for p in unit.inputs)
    ny = sum(p.width for p in unit.outputs)
    params = [prm for _sym, prm in symbols]
    vr_of = {sym: nu + ny + i for i, (sym, _prm) in enumerate(symbols)}
    names = {sym: str(sym) for sym, _prm in symbols}
    text = string.Template(_TEMPLATE.read_text()).substitute(
        header=_header(unit, plans, guid),
        defines=_defines(unit, guid, nu, ny, len(params), nx, nxd, nsig, nm, params),
        blocks="\n".join(_block_code(p) for p in plans),
        realize=_realize(plans, symbols, vr_of),
        initial=_initial(plans, symbols, vr_of),
        gather="\n".join(f"    m->sig[{sig[('in', p.name)] + i}] = m->r[{vr}];"
                         for p, i, vr in _input_vrs(unit)) or "    (void) m;",
        major="\n".join(_call_output(p, major=True) for p in plans),
        publish="\n".join(f"    m->r[{vr}] = m->sig[{sig[port.ends[0]] + i}];"
                          for port, i, vr in _output_vrs(unit, nu)),
        minor="\n".join(_call_output(p, major=False) for p in plans if p.kind != "discrete")
        or "    (void) m;",
        derivs="\n".join(f"    der_{identifier(p.name)}(m, x + {p.xoff}, dx + {p.xoff});"
                         for p in plans if p.kind == "continuous") or "    (void) m;",
        updates="\n".join(f"    if (k >= {p.offset} && (k - {p.offset}) % {p.period} == 0) "
                          f"upd_{identifier(p.name)}(m);"
                          for p in plans if p.kind == "discrete" and p.model.A.rows) or "    (void) m;")
    return text, params


def _prefix(unit):
    from .export import _common_prefix
    return _common_prefix(unit.blocks)


def _input_vrs(unit):
    vr = 0
    for port in unit.inputs:
        for i in range(port.width):
            yield port, i, vr
            vr += 1


def _output_vrs(unit, nu):
    vr = nu
    for port in unit.outputs:
        for i in range(port.width):
            yield port, i, vr
            vr += 1


def _header(unit, plans, guid):
    from simwire import __version__
    d = unit.diagram
    lines = [f"/* {unit.model_name}: native FMI 2.0 co-simulation FMU generated by simwire {__version__}.",
             " *",
             f" * diagram   {d.name} ({Path(d.file).name})",
             f" * sha256    {d.hash}",
             f" * guid      {guid}",
             f" * step      h = {float(unit.h)!r} s, solver {d.time.solver}, t0 = {unit.t0!r} s",
             " * blocks (feedthrough order):"]
    for p in plans:
        timing = f", every {p.period} steps from step {p.offset}" if p.kind == "discrete" else ""
        lines.append(f" *   {p.name:<16} {p.blk.type_name:<22} {p.kind}, "
                     f"{p.model.A.rows} states{timing}")
    lines += [" *", " * Generated code: edit the diagram and export again rather than this file.", " */"]
    return "\n".join(lines)


def _defines(unit, guid, nu, ny, np_, nx, nxd, nsig, nm, params):
    starts = [0.0] * (nu + ny) + [prm.value for prm in params]
    body = ", ".join(_c_value(v) for v in starts) or "0.0"
    return "\n".join([
        f'#define MODEL_NAME "{unit.model_name}"',
        f'#define MODEL_GUID "{guid}"',
        f"#define NU {nu}        /* scalar inputs: value references 0 .. NU-1 */",
        f"#define NY {ny}        /* scalar outputs: NU .. NU+NY-1 */",
        f"#define NP {np_}        /* parameters: NU+NY .. NVARS-1 */",
        "#define NVARS (NU + NY + NP)",
        f"#define NX {nx}",
        f"#define NXD {nxd}",
        f"#define NSIG {nsig}",
        f"#define NM {nm}",
        f"#define H_STEP {float(unit.h)!r}",
        f"#define T0 {unit.t0!r}",
        f"#define SOLVER {SOLVERS[unit.diagram.time.solver]}",
        "",
        f"static const double START[NVARS + 1] = {{{body}}};"])


def _ports_text(blk):
    ins = ", ".join(f"{p}[{blk.in_widths[p]}]" for p in blk.input_names())
    outs = ", ".join(f"{p}[{blk.out_widths[p]}]" for p in blk.output_names())
    return ins, outs


def _block_code(p: _Plan) -> str:
    """The output, derivative and update functions of one block."""
    ident = identifier(p.name)
    model, off = p.model, p.off
    n, m, q = model.A.rows, model.B.cols, model.D.rows
    ins, outs = _ports_text(p.blk)
    gather = "\n".join(f"    u[{i}] = m->sig[{s}];" for i, s in enumerate(p.ins))
    u_decl = f"    double u[{max(m, 1)}];\n{gather}" if m else "    const double *u = NULL;"
    state = "x" if p.kind == "continuous" else f"m->xd + {p.xoff}" if n else "NULL"
    lines = [f"/* {p.name}: {p.blk.type_name} ({p.kind}); inputs {ins or 'none'}; outputs {outs} */"]
    arg = "const double *x" if p.kind == "continuous" else "void"
    lines += [f"static void out_{ident}(Model *m{', ' + arg if arg != 'void' else ''})", "{",
              u_decl, f"    double *y = m->sig + {p.out};"]
    if p.kind != "continuous":
        lines.append(f"    const double *x = {state};")
    lines.append(f"    affine(y, m->M + {off['C']}, x, {q}, {n}, m->M + {off['D']}, u, {m});")
    if model.clip:
        lines.append(f"    for (int i = 0; i < {q}; i++) "
                     f"y[i] = clip(y[i], m->M[{off['clip']} + 2 * i], m->M[{off['clip']} + 2 * i + 1]);")
    lines.append("}")
    if n and p.kind == "continuous":
        lines += [f"static void der_{ident}(Model *m, const double *x, double *dx)", "{", u_decl,
                  f"    affine(dx, m->M + {off['A']}, x, {n}, {n}, m->M + {off['B']}, u, {m});", "}"]
    if n and p.kind == "discrete":
        lines += [f"static void upd_{ident}(Model *m)", "{", u_decl,
                  f"    double next[{n}];",
                  f"    affine(next, m->M + {off['A']}, m->xd + {p.xoff}, {n}, {n}, m->M + {off['B']}, u, {m});",
                  f"    memcpy(m->xd + {p.xoff}, next, sizeof next);", "}"]
    return "\n".join(lines) + "\n"


def _call_output(p: _Plan, major: bool) -> str:
    ident = identifier(p.name)
    if p.kind == "continuous":
        return f"    out_{ident}(m, {'m->x' if major else 'x'} + {p.xoff});"
    if p.kind == "discrete":
        return f"    if (k == 0 || (k >= {p.offset} && (k - {p.offset}) % {p.period} == 0)) out_{ident}(m);"
    return f"    out_{ident}(m);"


def _locals(symbols, vr_of, used):
    return [f"    const double {sym} = r[{vr_of[sym]}];  /* {prm.name} */"
            for sym, prm in symbols if sym in used]


def _realize(plans, symbols, vr_of):
    body, used = [], set()
    for p in plans:
        body.append(f"    /* {p.name} */")
        for key in ("A", "B", "C", "D"):
            M = getattr(p.model, key)
            for i in range(M.rows):
                for j in range(M.cols):
                    e = M[i, j]
                    used |= e.free_symbols
                    body.append(f"    m->M[{p.off[key] + i * M.cols + j}] = {_c(e, None)};"
                                f"  /* {key}[{i}][{j}] */")
        for i, (lo, hi) in enumerate(p.model.clip or []):
            for j, e in enumerate((lo, hi)):
                e = sp.sympify(e)
                used |= e.free_symbols
                body.append(f"    m->M[{p.off['clip'] + 2 * i + j}] = {_c(e, None)};"
                            f"  /* {'lower' if j == 0 else 'upper'} limit of output {i} */")
    return "\n".join(_locals(symbols, vr_of, used) + body)


def _initial(plans, symbols, vr_of):
    body, used = [], set()
    for p in plans:
        if not p.model.A.rows:
            continue
        target = "m->x" if p.kind == "continuous" else "m->xd"
        for i, e in enumerate(p.model.x0):
            e = sp.sympify(e)
            used |= e.free_symbols
            body.append(f"    {target}[{p.xoff + i}] = {_c(e, None)};  /* {p.name} */")
    return "\n".join(_locals(symbols, vr_of, used) + body) or "    (void) m;"


# ----------------------------------------------------------------------------- build
def compile_shared(source: Path, output: Path, cc: str | None = None) -> None:
    """Compile the generated C into a shared library (raises DiagramError with the log)."""
    cc = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise DiagramError("no C compiler found (install cc/gcc or set CC) for --backend c")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wno-unused-function",
           f"-I{fmi_headers()}", "-o", str(output), str(source), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise DiagramError(f"compiling {source.name} failed ({' '.join(cmd)}):\n{done.stderr}")


def build_c_fmu(unit: Unit, output: Path, cc: str | None = None) -> Path:
    """Write the native FMU of ``unit`` to ``output``."""
    guid = new_guid(unit, "c")
    source, params = generate_c(unit, guid)
    ident = unit.model_name
    xml = model_description(unit, guid=guid, backend="c", params=params, source_files=[f"{ident}.c"])
    headers = fmi_headers()
    with tempfile.TemporaryDirectory(prefix="simwire_cfmu_") as tmp:
        src = Path(tmp) / f"{ident}.c"
        src.write_text(source)
        lib = Path(tmp) / f"{ident}.so"
        compile_shared(src, lib, cc)
        tmp_fmu = Path(tmp) / "out.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(lib, f"binaries/linux64/{ident}.so")
            z.write(src, f"sources/{ident}.c")
            for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
                z.write(headers / h, f"sources/{h}")
        shutil.move(tmp_fmu, output)
    return output

"""Symbolic planar-arm models and the regressors of the adaptive BLDC task-space controller.

A :class:`PlanarArmModel` holds an n-link planar arm as sympy expressions: forward
kinematics ``x = f(q)``, inertia ``M(q)``, Coriolis/centripetal ``V_m(q, qdot)``, viscous
friction ``F_d`` and gravity ``G(q)``, linear in a vector of dynamic parameters ``p``
(Property 7 of seed 000).  :func:`derive_regressors` derives, from that model alone, the
three regressors of the controller of seed 000 (Unver et al., Pamukkale Univ. J. Eng.
Sci. 31(2), 2025):

``Y_r theta_d`` (eq. 32, with ``xdd_d`` in the ``M J^-1`` term, see below)
    ``M W_j(q, J^-1 xd') xd' + M J^-1 xd'' + V_m(q, J^-1 xd') J^-1 xd' + G + F_d J^-1 xd'``
``m^T theta_m = h = det M`` (eq. 42)
``Y_a theta_a`` (eq. 44)
    ``h L_a dI_ac/dt + h (R I_a + N_p L_b I_B qdot + K_T2 qdot) + 1/2 hdot L_a eta_a``,
    where ``dI_ac/dt`` is the total time derivative of the intermediate current (36);
    the joint acceleration in it is eliminated as ``h qddot = adj(M) (tau - V_m qdot - G
    - F_d qdot)`` (eq. 41), so that only ``q, qdot`` and the phase currents are needed.

Each right side is a polynomial in ``p``.  Its monomials are collected (coefficients by
differentiation at ``p = 0``); monomials whose coefficient vectors are constant multiples
of each other are merged into one parameter, which gives the minimal sets of the paper's
arm: 5 entries of ``theta_d`` (the printed initial vector has 4), 2 of ``theta_m`` and 12
of ``theta_a`` (products of p's appear once everything is multiplied by ``h``).  The
merge is checked to be minimal by the numerical rank of the regressor over random states.

Paper defects handled here: (29)/(32) as printed have ``xd'`` in the ``M J^-1`` term; the
time derivative of ``r`` needs ``xdd_d`` there.  (69) prints the (2,1) entry of ``V_m`` as
``-p3 s2 qdot1``; skew symmetry (19) of ``Mdot - 2 V_m`` needs ``+p3 s2 qdot1``, used by
:func:`two_link_model`.

Derivations are cached in memory per process, keyed by a hash of the model (a few seconds
each for the two-link arm).  Numeric functions are lambdified with common subexpressions
(``cse``) in two forms: numpy over a batch axis, and plain :mod:`math` floats, which is
several times faster for a single batch member.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from simwire.extras import require

from ._bldc_data import PAPER_P  # noqa: F401 - re-exported: the paper's dynamic parameters

sp = require("sympy", "the symbolic arm model of plant.planar_2link and the BLDC controllers")


@dataclass(frozen=True)
class PlanarArmModel:
    """Symbolic model of an n-link planar arm, linear in its dynamic parameters.

    Parameters
    ----------
    q, qd : tuple of sympy.Symbol
        Joint positions and velocities.
    params : tuple of sympy.Symbol
        Dynamic parameters ``p`` (unknown to the controller).
    kinematics : sympy.Matrix
        ``f(q)``, the task-space position (n x 1).
    inertia, coriolis, friction, gravity : sympy.Matrix
        ``M(q)``, ``V_m(q, qd)``, ``F_d``, ``G(q)``; all linear in ``params``.
    nominal : tuple of float
        Default values of ``params`` (the simulated plant's).
    name : str
        For messages.
    """

    q: tuple
    qd: tuple
    params: tuple
    kinematics: sp.Matrix
    inertia: sp.Matrix
    coriolis: sp.Matrix
    friction: sp.Matrix
    gravity: sp.Matrix
    nominal: tuple = ()
    name: str = "planar arm"

    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def key(self) -> str:
        """Hash of every expression (the cache key of the derivation)."""
        text = "|".join(sp.srepr(v) for v in (self.q, self.qd, self.params, self.kinematics,
                                               self.inertia, self.coriolis, self.friction,
                                               self.gravity))
        return hashlib.sha256(f"{text}|sympy {sp.__version__}".encode()).hexdigest()

    def coriolis_at(self, a) -> sp.Matrix:
        """``V_m(q, a)``: the Coriolis matrix with ``qdot`` replaced by ``a``."""
        return self.coriolis.subs(dict(zip(self.qd, a)), simultaneous=True)

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, PlanarArmModel) and self.key == other.key


def _exact(value):
    """A float parameter as an exact rational, so that expressions stay exact."""
    return sp.nsimplify(value, rational=True) if isinstance(value, float) else sp.sympify(value)


def two_link_model(l1=0.127, l2=0.127) -> PlanarArmModel:
    """The 2-DOF planar arm of seed 000, eqs. (66)-(70), horizontal plane (``G = 0``).

    ``V_m`` has ``+p3 s2 qdot1`` in entry (2,1) (the paper prints a minus sign, which
    breaks the skew symmetry (19) that the Lyapunov analysis uses).
    """
    q1, q2, qd1, qd2 = sp.symbols("q1 q2 qd1 qd2", real=True)
    p = sp.symbols("p1:6", real=True)
    l1, l2 = _exact(l1), _exact(l2)
    c2, s2 = sp.cos(q2), sp.sin(q2)
    f = sp.Matrix([l1 * sp.cos(q1) + l2 * sp.cos(q1 + q2), l1 * sp.sin(q1) + l2 * sp.sin(q1 + q2)])
    M = sp.Matrix([[p[0] + 2 * p[2] * c2, p[1] + p[2] * c2], [p[1] + p[2] * c2, p[1]]])
    Vm = sp.Matrix([[-p[2] * s2 * qd2, -p[2] * s2 * (qd1 + qd2)], [p[2] * s2 * qd1, 0]])
    return PlanarArmModel((q1, q2), (qd1, qd2), p, f, M, Vm, sp.diag(p[3], p[4]), sp.zeros(2, 1),
                          PAPER_P, "planar 2-link (seed 000)")


# ----------------------------------------------------------------------------- symbols
@dataclass
class ControllerSymbols:
    """Symbols of the quantities the controller measures, commands or knows."""

    n: int
    pd: int
    Ia: tuple = field(init=False)

    def __post_init__(self):
        vec = lambda name, k=None: tuple(sp.symbols(f"{name}1:{(k or self.n) + 1}", real=True))  # noqa: E731
        self.Ia, self.Ib = vec("Ia"), vec("Ib")
        self.xd = [vec(f"xd{k}_") for k in range(4)]   # x_d and its first three derivatives
        self.thd, self.thd_dot = vec("thd", self.pd), vec("thdd", self.pd)
        self.eta = vec("eta")
        self.La, self.Lb, self.R, self.Np, self.KT2 = (vec(s) for s in ("La", "Lb", "R", "Np", "KT"))
        self.Kr, self.Ke = vec("Kr"), vec("Ke")
        self.ka = sp.Symbol("ka", real=True)
        self.qdd = vec("qdd")


# ----------------------------------------------------------------------------- derivation
def _time_derivative(expr, pairs):
    """Total time derivative of ``expr`` given ``(symbol, its derivative)`` pairs."""
    return sum((expr.diff(s) * ds for s, ds in pairs), sp.zeros(*expr.shape))


def _poly_terms(expr, params):
    """``{monomial: coefficient}`` of a small expression polynomial in ``params``."""
    poly = sp.Poly(sp.expand(expr), *params)
    if any(sum(k) == 0 for k in poly.monoms()):
        raise ValueError("expected no term free of the parameters")
    return {math.prod(s**k for s, k in zip(params, ks)): c for ks, c in poly.terms()}


def _collect(parts, params, n):
    """Monomials of ``sum(poly_i * big_i)``: ``parts`` pairs small polynomial (scalar or
    n-vector, in ``params``) with a parameter-free factor, so that the big factors are
    never expanded: ``{monomial: n x 1 coefficient}``."""
    out = {}
    for small, big in parts:
        if isinstance(small, sp.MatrixBase):  # vector polynomial times a matrix factor
            for j, entry in enumerate(small):
                for mono, c in _poly_terms(entry, params).items():
                    out[mono] = out.get(mono, sp.zeros(n, 1)) + c * big[:, j]
        else:
            for mono, c in _poly_terms(small, params).items():
                out[mono] = out.get(mono, sp.zeros(n, 1)) + c * big
    return out


@dataclass
class Regressor:
    """``Y(args) theta(p)``: regressor matrix (n x k) and its parameter vector (k)."""

    matrix: sp.Matrix
    theta: tuple


def _group(monos: dict, args, rng) -> Regressor:
    """Merge monomials whose coefficient vectors are constant multiples of each other."""
    names = list(monos)
    fn = sp.lambdify(args, [list(monos[k]) for k in names], "math", cse=True, docstring_limit=0)
    samples = np.array([np.ravel(fn(*rng.uniform(-1.3, 1.3, len(args)))) for _ in range(4)]).reshape(4, len(names), -1)
    vecs = samples.transpose(1, 0, 2).reshape(len(names), -1)
    columns, thetas = [], []
    for i, name in enumerate(names):
        for g, (rep, terms) in enumerate(zip(columns, thetas)):
            ref = vecs[rep]
            k = np.dot(vecs[i], ref) / np.dot(ref, ref)
            if np.allclose(vecs[i], k * ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max()):
                terms.append((sp.nsimplify(k, rational=True, tolerance=1e-10), name))
                break
        else:
            columns.append(i)
            thetas.append([(sp.Integer(1), name)])
    matrix = sp.Matrix.hstack(*[monos[names[i]] for i in columns])
    theta = tuple(sum((k * m for k, m in terms), sp.Integer(0)) for terms in thetas)
    return Regressor(matrix, theta)


@dataclass
class Regressors:
    """The derived controller expressions of one model (see the module docstring)."""

    model: PlanarArmModel
    sym: ControllerSymbols
    J: sp.Matrix
    Jinv: sp.Matrix
    Yr: Regressor
    m: Regressor
    Ya: Regressor
    e: sp.Matrix
    r: sp.Matrix
    Iac: sp.Matrix
    hdot: sp.Expr
    args_r: tuple = ()
    args_a: tuple = ()


def _check_linear(model: PlanarArmModel):
    for name in ("inertia", "coriolis", "friction", "gravity"):
        mat = getattr(model, name)
        for s, t in itertools.product(model.params, model.params):
            if any(e.diff(s).diff(t) != 0 for e in mat):
                raise ValueError(f"{model.name}: {name} is not linear in the parameters "
                                 f"({s}, {t}); Property 7 (linear parametrization) is required")


@lru_cache(maxsize=16)
def derive_regressors(model: PlanarArmModel) -> Regressors:
    """Derive Y_r (32), m (42) and Y_a (44) of ``model`` symbolically (cached per process)."""
    _check_linear(model)
    n, q, qd, p = model.n, sp.Matrix(model.q), sp.Matrix(model.qd), model.params
    S = ControllerSymbols(n, len(p))
    xd = [sp.Matrix(v) for v in S.xd]
    J = model.kinematics.jacobian(q)
    # adj(J)/det(J) with the determinant simplified (l1 l2 sin q2 for the two-link arm)
    Jinv = J.adjugate() / sp.simplify(J.det())
    M, Fd, G = model.inertia, model.friction, model.gravity
    rng = np.random.default_rng(0)

    # (32): every xd-dependent qdot replaced by J^-1 xd'; W_j = d/dt J^-1 along that qdot
    a = Jinv * xd[1]
    W = _time_derivative(Jinv, zip(q, a))
    yr_rhs = M * W * xd[1] + M * Jinv * xd[2] + model.coriolis_at(a) * a + G + Fd * a
    args_yr = tuple(q) + S.xd[1] + S.xd[2]
    Yr = _group({s: yr_rhs.diff(s) for s in p}, args_yr, rng)  # linear: columns are derivatives

    h = sp.expand(M.det())
    m = _group(_collect([(h, sp.Matrix([1]))], p, 1), tuple(q), rng)
    hdot = _time_derivative(sp.Matrix([h]), zip(q, qd))[0]

    # (25), (27), (36): errors and the intermediate current, from known quantities only
    Kr, Ke, KT2 = sp.diag(*S.Kr), sp.diag(*S.Ke), sp.diag(*S.KT2)
    e = xd[0] - model.kinematics
    r = Jinv * (xd[1] + Ke * e) - qd
    thd = sp.Matrix(S.thd)
    Iac = KT2.inv() * (Kr * r + J.T * e + S.ka * (e.T * e)[0] * r + Yr.matrix * thd)

    # (44): h L_a dI_ac/dt with h qddot = adj(M) (tau - V_m qdot - G - F_d qdot)
    Ia, Ib = sp.Matrix(S.Ia), sp.Matrix(S.Ib)
    La, Lb, R, Np = (sp.diag(*v) for v in (S.La, S.Lb, S.R, S.Np))
    KT1 = Np * (Lb - La)
    tau = (KT1 * sp.diag(*S.Ib) + KT2) * Ia
    pairs = list(zip(q, qd)) + list(zip(thd, S.thd_dot))
    for k in range(3):
        pairs += list(zip(S.xd[k], S.xd[k + 1]))
    dIac_known = _time_derivative(Iac, pairs)
    h_qdd = M.adjugate() * (tau - model.coriolis * qd - G - Fd * qd)
    known = La * dIac_known + R * Ia + Np * Lb * sp.diag(*S.Ib) * qd + KT2 * qd
    parts = [(h, known), (h_qdd, La * Iac.jacobian(qd)),
             (sp.expand(hdot), sp.Rational(1, 2) * La * sp.Matrix(S.eta))]
    args_a = (tuple(q) + tuple(qd) + S.Ia + S.Ib + sum(S.xd, ()) + S.thd + S.thd_dot + S.eta
              + S.La + S.Lb + S.R + S.Np + S.KT2 + S.Kr + S.Ke + (S.ka,))
    Ya = _group(_collect(parts, p, n), args_a, rng)
    args_r = (tuple(q) + tuple(qd) + S.Ia + sum(S.xd[:3], ()) + S.thd + S.KT2 + S.Kr + S.Ke + (S.ka,))
    return Regressors(model, S, J, Jinv, Yr, m, Ya, e, r, Iac, hdot, args_r, args_a)


def regressor_rank(reg: Regressor, args, samples=40, seed=1) -> int:
    """Numerical column rank of a regressor over random arguments (stacked rows)."""
    fn = sp.lambdify(args, list(reg.matrix), "math", cse=True, docstring_limit=0)
    rng = np.random.default_rng(seed)
    rows = [np.reshape(fn(*rng.uniform(-1.3, 1.3, len(args))), reg.matrix.shape) for _ in range(samples)]
    # each sample scaled to unit size: near a singular pose entries grow like 1/sin(q2)^3
    stacked = np.vstack([r / np.abs(r).max() for r in rows])
    return int(np.linalg.matrix_rank(stacked, tol=1e-9))


# ----------------------------------------------------------------------------- numerics
@dataclass
class Fast:
    """Batched numeric functions of one model: each maps ``(B, n_in)`` rows to ``(B, n_out)``.

    ``stage_r``: ``args_r`` -> ``[e, r, Yr (row-major), Iac]``;
    ``stage_a``: ``args_a`` -> ``[Ya (row-major), m]``;
    ``plant``: ``[q, qd, tau, p]`` -> ``[qddot, x]``;
    ``theta``: ``p`` -> ``[theta_d, theta_m, theta_a]`` (the true parameter vectors);
    ``kinematics``: ``q`` -> ``x`` (the end point alone: the arm's outputs need no dynamics).
    """

    n: int
    pd: int
    pm: int
    pa: int
    stage_r: object
    stage_a: object
    plant: object
    theta: object
    native: bool
    #: the compiled library (its C source lies beside it), for the native engine
    library: str | None = None
    kinematics: object = None


def _numpy_rows(args, exprs):
    fn = sp.lambdify(args, list(exprs), "numpy", cse=True, docstring_limit=0)

    class Rows:
        n_in, n_out = len(args), len(exprs)

        def __call__(self, inp, out=None):
            vals = fn(*inp.T)
            res = np.stack([np.broadcast_to(v, (inp.shape[0],)) for v in vals], axis=1)
            if out is not None:
                out[...] = res
            return res

        def bind(self, inp, out):
            return lambda: self(inp, out)
    return Rows()


def _functions(model: PlanarArmModel) -> dict:
    """``{name: (args, exprs)}`` of the functions listed in :class:`Fast`."""
    reg = derive_regressors(model)
    n, p = model.n, model.params
    tau = sp.Matrix(sp.symbols(f"tau1:{n + 1}", real=True))
    qd = sp.Matrix(model.qd)
    M = model.inertia
    rhs = tau - model.coriolis * qd - model.gravity - model.friction * qd
    qdd = M.adjugate() * rhs / M.det()
    theta = list(reg.Yr.theta) + list(reg.m.theta) + list(reg.Ya.theta)
    return {"stage_r": (reg.args_r, list(reg.e) + list(reg.r) + list(reg.Yr.matrix) + list(reg.Iac)),
            "stage_a": (reg.args_a, list(reg.Ya.matrix) + list(reg.m.matrix)),
            "plant": (tuple(model.q) + tuple(model.qd) + tuple(tau) + tuple(p),
                      list(qdd) + list(model.kinematics)),
            "theta": (tuple(p), theta),
            "kinematics": (tuple(model.q), list(model.kinematics))}


def _sizes_file(model):
    from simwire.cbuild import generator_key
    from . import _compiled
    from ._compiled import cache_dir
    # the generators' own sources are in the key: their old output must not hide a change
    return cache_dir() / f"planar_{model.key[:24]}_{generator_key(__file__, _compiled.__file__)}.json"


@lru_cache(maxsize=16)
def fast(model: PlanarArmModel, native: bool = True) -> Fast:
    """Compiled (C) batched functions of ``model``; numpy lambdas without a compiler.

    The derivation is skipped when a previous process left the compiled functions in the
    cache (their sizes are kept next to them, keyed by the model's hash).
    """
    import json
    from . import _compiled
    sizes = _sizes_file(model)
    if native and sizes.is_file():
        try:
            info = json.loads(sizes.read_text())
            from pathlib import Path
            source_kept = Path(info["library"]).with_suffix(".c").is_file()
            lib = _compiled.load(info["library"], info["functions"]) if source_kept else None
            if lib is not None:
                return Fast(model.n, info["pd"], info["pm"], info["pa"], *(lib[k] for k in
                            ("stage_r", "stage_a", "plant", "theta")), True, info["library"],
                            lib["kinematics"])
        except (OSError, ValueError, KeyError):
            pass
    reg = derive_regressors(model)
    dims = (model.n, len(reg.Yr.theta), len(reg.m.theta), len(reg.Ya.theta))
    funcs = _functions(model)
    lib = _compiled.compile_functions(funcs) if native else None
    if lib is None:
        return Fast(*dims, *(_numpy_rows(*funcs[k]) for k in ("stage_r", "stage_a", "plant", "theta")), False,
                    kinematics=_numpy_rows(*funcs["kinematics"]))
    info = {"pd": dims[1], "pm": dims[2], "pa": dims[3], "library": lib["_path"],
            "functions": {k: [len(a), len(e)] for k, (a, e) in funcs.items()}}
    try:
        tmp = sizes.with_suffix(".tmp")
        tmp.write_text(json.dumps(info))
        tmp.replace(sizes)
    except OSError:
        pass
    return Fast(*dims, *(lib[k] for k in ("stage_r", "stage_a", "plant", "theta")), True, lib["_path"],
                lib["kinematics"])

"""Numeric serial-arm model: the generated functions behind a batch-aware API.

Every method takes joint arrays of shape ``(B, n)`` (or ``(n,)``, or ``(1, n)``
broadcasting against the others) and returns arrays with the batch axis first.  When
every argument is a single member the generated scalar code (:mod:`math`) is used: the
same arithmetic, without numpy's per-call overhead on 1-element arrays.
"""

from __future__ import annotations

import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from . import cache
from .spec import ArmSpec, load_spec

# sympy (and .derive/.codegen, which use it) is imported only when a model is derived, on
# a cache miss: loading a cached model, which is every run after the first, must not pay
# sympy's import.  The cache key reads sympy's version from its package metadata instead.

#: bump when the derivation or the generated code changes (the cache key also hashes the
#: generator modules' sources, so a change there is never hidden by the cache)
GENERATOR_VERSION = "2"
_GENERATORS = [Path(__file__).with_name(n) for n in ("derive.py", "codegen.py", "spec.py")]

_LOADED: dict = {}
_C_LOADED: dict = {}        # key -> C support text (read or generated once per process)
_DERIVED: dict = {}         # key -> the functions derived in this process (C on a cold cache)


def _single(*arrays) -> bool:
    return all(np.ndim(a) == 1 or np.shape(a)[0] == 1 for a in arrays)


class SerialArm:
    """A serial manipulator's kinematics and dynamics as fast numpy functions.

    Build one with :func:`load_arm` (from a model file) or :meth:`from_spec`.

    Attributes
    ----------
    spec : ArmSpec
        The model: frames, inertial data, default gravity.
    n : int
        Number of joints.
    gravity : ndarray
        Default gravity vector (m/s^2, frame 0).
    derive_time : float
        Seconds spent deriving (0 when the generated code came from the cache).
    """

    def __init__(self, spec: ArmSpec, module, derive_time: float = 0.0, key: str | None = None,
                 folder: Path | None = None):
        self.spec, self.n = spec, spec.n
        self.gravity = np.asarray(spec.gravity, dtype=float)
        self.derive_time = derive_time
        self._m = module
        self._key, self._folder = key, folder

    @classmethod
    def from_spec(cls, spec: ArmSpec, folder: Path | None = None) -> "SerialArm":
        """Derive (or load from the cache) the model of ``spec``."""
        from simwire.cbuild import generator_key
        key = spec.key(f"generator {GENERATOR_VERSION} {generator_key(*_GENERATORS)}, sympy {version('sympy')}")
        if key in _LOADED:
            return cls(spec, _LOADED[key], key=key, folder=folder)
        spent = [0.0]

        def generate():
            from .codegen import module_source
            from .derive import Derivation
            start = time.perf_counter()
            header = (f"model {spec.name!r} ({len(spec.frames)} frames, {spec.n} joints)\n"
                      f"generator {GENERATOR_VERSION}, sympy {version('sympy')}; do not edit")
            functions = Derivation(spec).functions()
            _DERIVED[key] = functions
            text = module_source(functions, header)
            spent[0] = time.perf_counter() - start
            return text

        module, _cached = cache.load(key, generate, folder)
        _LOADED[key] = module
        return cls(spec, module, spent[0], key=key, folder=folder)

    # ------------------------------------------------------------------ C (native engine)
    @property
    def c_prefix(self) -> str:
        """Prefix of every C name in :meth:`c_support`: ``sw_arm_`` and 16 digits of the
        model's cache key, so that two different arms in one diagram do not collide."""
        if self._key is None:
            raise ValueError("C of the model needs an arm built by SerialArm.from_spec or load_arm")
        return f"sw_arm_{self._key[:16]}"

    def c_support(self) -> str:
        """File-scope C of the model's functions, for the native engine.

        The same derived expressions as the numpy code, printed by sympy's C printer
        (:func:`simwire.robotics.codegen.c_support_source`) and cached beside the Python
        module under the same key (``arm_<key>.c``): a warm cache reads the file and
        imports no sympy.  Every name starts with :attr:`c_prefix` (``P`` below); one
        model gives one text, so blocks sharing an arm emit it once.

        Returns
        -------
        str
            C defining, for ``n`` joints and ``nf`` frames (pointers to doubles, outputs
            flat and row-major as the numpy functions')::

                P_frames(q, out)                 /* nf x 3 x 4: T(0, i)[:3, :] */
                P_jacobian(q, out)               /* 6 x n */
                P_mass(q, out)                   /* n x n */
                P_coriolis(q, qd, out)           /* n x n */
                P_gravity(q, g, out)             /* n */
                P_potential(q, g, out)           /* 1 */
                P_inverse(q, qd, qdd, g, out)    /* n: M qdd + C qd + G */
                P_mass_bias(q, qd, g, out)       /* n*n + n: M, then C qd + G */
                P_forward(q, qd, tau, g, damping, armature, qdd)

            ``P_forward`` is :meth:`forward` (``damping``, ``armature`` may be NULL),
            solving with LU and partial pivoting as ``numpy.linalg.solve`` does.
        """
        key, prefix = self._key, self.c_prefix     # c_prefix raises for an arm without a key
        if key in _C_LOADED:
            return _C_LOADED[key]
        text = cache.read(key, self._folder, suffix=".c")
        if text is None:
            from .codegen import c_support_source
            from .derive import Derivation
            functions = _DERIVED.pop(key, None) or Derivation(self.spec).functions()
            # no model name here: specs with equal frames share the key, and so the text
            header = (f"simwire.robotics: serial-arm model {key[:16]} ({self.n} joints), generator "
                      f"{GENERATOR_VERSION}, sympy {version('sympy')}; do not edit")
            text = c_support_source(functions, prefix, self.n, header)
            cache.write(key, text, self._folder, suffix=".c")
        _C_LOADED[key] = text
        return text

    # ------------------------------------------------------------------ helpers
    def _g(self, g):
        return self.gravity if g is None else np.asarray(g, dtype=float)

    def _call(self, name, *args):
        """Evaluate generated function ``name``; scalar code for a single member."""
        if _single(*args):
            flat = getattr(self._m, f"{name}_s")(*(np.asarray(a, dtype=float).reshape(-1).tolist()
                                                   for a in args))
            return np.asarray(flat, dtype=float)[None, :]
        return getattr(self._m, name)(*(np.atleast_2d(np.asarray(a, dtype=float)) for a in args))

    # ------------------------------------------------------------------ kinematics
    def frames(self, q) -> np.ndarray:
        """Poses ``T(0, i)`` of frames 1..n_frames: ``(B, n_frames, 4, 4)``."""
        out = self._call("frames", q)
        nf = len(self.spec.frames)
        top = out.reshape(out.shape[0], nf, 3, 4)
        bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (out.shape[0], nf, 1, 4))
        return np.concatenate([top, bottom], axis=2)

    def positions(self, q) -> np.ndarray:
        """Origins of frames 1..n_frames in frame 0 (m): ``(B, n_frames, 3)``."""
        out = self._call("frames", q)
        return out.reshape(out.shape[0], len(self.spec.frames), 3, 4)[..., 3]

    def end_effector(self, q) -> np.ndarray:
        """Origin of the last frame in frame 0 (m): ``(B, 3)``."""
        return self.positions(q)[:, -1, :]

    def jacobian(self, q) -> np.ndarray:
        """Geometric Jacobian ``[v; w] = J qd`` of the last frame's origin: ``(B, 6, n)``."""
        out = self._call("jacobian", q)
        return out.reshape(out.shape[0], 6, self.n)

    # ------------------------------------------------------------------ dynamics
    def mass(self, q) -> np.ndarray:
        """Mass matrix ``M(q)``: ``(B, n, n)``."""
        out = self._call("mass", q)
        return out.reshape(out.shape[0], self.n, self.n)

    def coriolis(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix ``C(q, qd)`` (Christoffel symbols): ``(B, n, n)``."""
        out = self._call("coriolis", q, qd)
        return out.reshape(out.shape[0], self.n, self.n)

    def gravity_torque(self, q, g=None) -> np.ndarray:
        """Gravity torques ``G(q) = dV/dq``: ``(B, n)``."""
        return self._call("gravity", q, self._g(g)).reshape(-1, self.n)

    def potential(self, q, g=None) -> np.ndarray:
        """Potential energy ``V(q) = -sum m_i g . p_ci`` (J): ``(B,)``."""
        return self._call("potential", q, self._g(g)).reshape(-1)

    def kinetic(self, q, qd) -> np.ndarray:
        """Kinetic energy ``qd^T M qd / 2`` (J): ``(B,)``."""
        qd2 = np.atleast_2d(np.asarray(qd, dtype=float))
        return 0.5 * np.einsum("bi,bij,bj->b", qd2, self.mass(q), qd2)

    def inverse(self, q, qd, qdd, g=None) -> np.ndarray:
        """Joint torques ``M qdd + C qd + G`` (recursive Newton-Euler): ``(B, n)``."""
        return self._call("inverse", q, qd, qdd, self._g(g)).reshape(-1, self.n)

    def inverse_single(self, q, qd, qdd, g) -> tuple:
        """:meth:`inverse` of one member given as flat sequences of floats (fast path):
        a tuple of ``n`` torques."""
        return self._m.inverse_s(q, qd, qdd, g)

    def mass_bias(self, q, qd, g=None):
        """``M(q)`` ``(B, n, n)`` and the bias torques ``C qd + G`` ``(B, n)`` together."""
        out = self._call("mass_bias", q, qd, self._g(g))
        n = self.n
        return out[:, :n * n].reshape(-1, n, n), out[:, n * n:]

    def forward(self, q, qd, tau, g=None, damping=None, armature=None) -> np.ndarray:
        """Joint accelerations from torques: ``(M + diag(armature)) qdd = tau - C qd - G
        - damping * qd``: ``(B, n)``."""
        M, bias = self.mass_bias(q, qd, g)
        rhs = np.asarray(tau, dtype=float) - bias
        if damping is not None:
            rhs = rhs - np.asarray(damping, dtype=float) * np.asarray(qd, dtype=float)
        if armature is not None:
            M = M + np.asarray(armature, dtype=float)[..., None, :] * np.eye(self.n)
        return np.linalg.solve(M, rhs[..., None])[..., 0]


def load_arm(path, folder: Path | None = None) -> SerialArm:
    """The :class:`SerialArm` of a model file (derived once, then from the cache)."""
    return SerialArm.from_spec(load_spec(path), folder)

"""Serial-manipulator model files: a modified-DH table with per-link inertial data.

A model file is YAML (safe loader, line numbers kept for messages)::

    name: exo_arm
    gravity: [0, 0, -9.81]            # m/s^2, in frame 0
    frames:                           # one row per frame 1..n, base to tip
      - {joint: revolute, alpha: 0, a: 0, d: 0, theta: 0,
         mass: 0.294, com: [0.0236, 0.0557, 0.0192], inertia: [3.357e-4, 2.57e-4, 2.54e-4]}
      - {joint: revolute, alpha: -pi/2, a: 0, d: 70e-3, theta: pi/2, k: -75e-3, ...}
      - {joint: fixed, alpha: 0, a: 224.8e-3}      # a tool frame

Row ``i`` describes the transform from frame ``i-1`` to frame ``i`` in Craig's modified
Denavit-Hartenberg convention, with an optional shift ``k`` along ``z_{i-1}`` first::

    T(i-1, i) = Trans_z(k) Rot_x(alpha) Trans_x(a) Rot_z(theta) Trans_z(d)

``alpha`` and ``a`` are the table's ``alpha_{i-1}``, ``a_{i-1}``; ``d`` and ``theta``
are ``d_i``, ``theta_i``.  A ``revolute`` joint adds its variable to ``theta`` (which is
then the joint's offset), a ``prismatic`` one to ``d``; a ``fixed`` row has no variable.
Units are SI (m, rad, kg, kg*m^2); every number may be a safe expression
(``-pi/2``, ``deg(90)``, ``335.2e-3``).

Inertial data belong to the body of frame ``i`` (rigidly attached to it): ``mass``,
``com`` (centre of mass in frame ``i``) and ``inertia`` about the centre of mass in axes
parallel to frame ``i``: three numbers ``[Ixx, Iyy, Izz]`` (principal), six
``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` with the products as positive integrals
(``Ixy = int x y dm``, so the tensor holds ``-Ixy``, as the thesis's eq. 3.21) or a 3x3
matrix.  A row without ``mass`` is massless.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from simwire.errors import DiagramError, ExpressionError, Location, Problem
from simwire.expr import evaluate, to_float
from simwire.yamlio import LocDict, load_file

JOINT_TYPES = ("revolute", "prismatic", "fixed")
_ROW_KEYS = ("name", "joint", "alpha", "a", "d", "theta", "k", "mass", "com", "inertia")
_TOP_KEYS = ("name", "description", "gravity", "frames")


@dataclass(frozen=True)
class Frame:
    """One row of the table: the transform to frame ``i`` and the body attached to it."""

    name: str
    joint: str
    alpha: float
    a: float
    d: float
    theta: float
    k: float = 0.0
    mass: float = 0.0
    com: tuple = (0.0, 0.0, 0.0)
    inertia: tuple = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class ArmSpec:
    """A serial manipulator: its frames (base to tip) and default gravity."""

    name: str
    frames: tuple
    gravity: tuple = (0.0, 0.0, -9.81)
    description: str = ""
    file: str | None = None

    @property
    def joints(self) -> list:
        """Indices (into ``frames``) of the frames whose row has a joint variable."""
        return [i for i, f in enumerate(self.frames) if f.joint != "fixed"]

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list:
        return [self.frames[i].name for i in self.joints]

    def key(self, extra: str = "") -> str:
        """sha256 over everything the derived equations depend on (not the gravity value,
        which the generated functions take as an argument)."""
        data = {"frames": [asdict(f) for f in self.frames], "extra": extra}
        text = json.dumps(data, sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()


def inertia_tensor(raw) -> np.ndarray:
    """The 3x3 tensor from 3 principal moments, 6 values or a 3x3 matrix.

    Raises
    ------
    DiagramError
        For another shape, an asymmetric matrix or a tensor that is not positive
        semi-definite (which no body has).
    """
    arr = np.asarray(raw, dtype=float)
    if arr.shape == (3,):
        tensor = np.diag(arr)
    elif arr.shape == (6,):
        ixx, iyy, izz, ixy, ixz, iyz = arr
        tensor = np.array([[ixx, -ixy, -ixz], [-ixy, iyy, -iyz], [-ixz, -iyz, izz]])
    elif arr.shape == (3, 3):
        if not np.allclose(arr, arr.T, rtol=0, atol=1e-15 + 1e-12 * np.abs(arr).max()):
            raise DiagramError("inertia matrix must be symmetric")
        tensor = 0.5 * (arr + arr.T)
    else:
        raise DiagramError(f"inertia must be [Ixx, Iyy, Izz], [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] "
                           f"or a 3x3 matrix, got shape {arr.shape}")
    if np.linalg.eigvalsh(tensor).min() < -1e-12 * max(1.0, np.abs(tensor).max()):
        raise DiagramError("inertia tensor is not positive semi-definite")
    return tensor


class _Reader:
    """Collects every problem of a model file with its line."""

    def __init__(self, file):
        self.file, self.problems = file, []

    def add(self, message, line=None):
        self.problems.append(Problem(message, Location(self.file, line)))

    def number(self, raw, what, line):
        try:
            value = to_float(evaluate(raw))
        except ExpressionError as exc:
            self.add(f"{what}: {exc.problems[0].message if exc.problems else exc}", line)
            return None
        arr = np.asarray(value, dtype=float)
        if arr.ndim or not np.isfinite(arr):
            self.add(f"{what}: expected one finite number, got {raw!r}", line)
            return None
        return float(arr)

    def array(self, raw, what, line):
        try:
            arr = np.asarray(to_float(evaluate(raw)), dtype=float)
        except (ExpressionError, ValueError) as exc:
            self.add(f"{what}: {exc}", line)
            return None
        if not np.all(np.isfinite(arr)):
            self.add(f"{what}: every value must be finite", line)
            return None
        return arr


def _frame(reader: _Reader, i: int, row, line) -> Frame | None:
    if not isinstance(row, dict):
        reader.add(f"frames[{i}]: expected a mapping (joint, alpha, a, d, theta, ...), got {row!r}", line)
        return None
    lines = row.line_of if isinstance(row, LocDict) else (lambda key: line)
    for key in row:
        if key not in _ROW_KEYS:
            reader.add(f"frames[{i}]: unknown key '{key}' (known: {', '.join(_ROW_KEYS)})", lines(key))
    joint = row.get("joint", "revolute")
    if joint not in JOINT_TYPES:
        reader.add(f"frames[{i}]: joint must be one of {', '.join(JOINT_TYPES)}, got {joint!r}", lines("joint"))
    values = {}
    for key in ("alpha", "a", "d", "theta", "k", "mass"):
        values[key] = reader.number(row.get(key, 0), f"frames[{i}].{key}", lines(key))
    com = reader.array(row.get("com", [0, 0, 0]), f"frames[{i}].com", lines("com"))
    if com is not None and com.shape != (3,):
        reader.add(f"frames[{i}].com: expected [x, y, z], got shape {com.shape}", lines("com"))
        com = None
    inertia = reader.array(row.get("inertia", [0, 0, 0]), f"frames[{i}].inertia", lines("inertia"))
    if inertia is not None:
        try:
            inertia = inertia_tensor(inertia)
        except DiagramError as exc:
            reader.add(f"frames[{i}].inertia: {exc.problems[0].message}", lines("inertia"))
            inertia = None
    if values["mass"] is not None and values["mass"] < 0:
        reader.add(f"frames[{i}].mass must not be negative, got {values['mass']}", lines("mass"))
    if None in values.values() or com is None or inertia is None or joint not in JOINT_TYPES:
        return None
    name = str(row.get("name", f"joint{i + 1}" if joint != "fixed" else f"frame{i + 1}"))
    return Frame(name=name, joint=joint, com=tuple(com),
                 inertia=tuple(map(tuple, inertia)), **values)


def parse_spec(doc, file: str | None = None) -> ArmSpec:
    """An :class:`ArmSpec` from a parsed model document (see the module docstring).

    Raises
    ------
    DiagramError
        Listing every problem with file:line.
    """
    reader = _Reader(file)
    if not isinstance(doc, dict):
        raise DiagramError(Problem("a robot model must be a mapping with 'frames'", Location(file, 1)))
    lines = doc.line_of if isinstance(doc, LocDict) else (lambda key: None)
    for key in doc:
        if key not in _TOP_KEYS:
            reader.add(f"unknown key '{key}' (known: {', '.join(_TOP_KEYS)})", lines(key))
    rows = doc.get("frames")
    frames = []
    if not isinstance(rows, list) or not rows:
        reader.add("'frames' must be a non-empty list of DH rows", lines("frames"))
    else:
        for i, row in enumerate(rows):
            line = rows.line_of(i) if hasattr(rows, "line_of") else None
            frame = _frame(reader, i, row, line)
            if frame is not None:
                frames.append(frame)
    gravity = reader.array(doc.get("gravity", [0, 0, -9.81]), "gravity", lines("gravity"))
    if gravity is not None and gravity.shape != (3,):
        reader.add(f"gravity: expected [gx, gy, gz] in m/s^2, got shape {gravity.shape}", lines("gravity"))
    if not reader.problems and not any(f.joint != "fixed" for f in frames):
        reader.add("the model has no joint (every frame is fixed)", lines("frames"))
    if reader.problems:
        raise DiagramError(reader.problems)
    name = str(doc.get("name", Path(file).stem if file else "arm"))
    return ArmSpec(name=name, frames=tuple(frames), gravity=tuple(float(g) for g in gravity),
                   description=str(doc.get("description", "") or ""), file=file)


def load_spec(path) -> ArmSpec:
    """Read a model file (YAML) into an :class:`ArmSpec`."""
    path = Path(path)
    return parse_spec(load_file(path), str(path))

"""Serial manipulators from a robot model file: kinematics, inverse and forward dynamics.

Every block here names a robot model file with ``model: models/exo_arm.yaml`` (found next to
the diagram, then along ``SIMWIRE_DATA_PATH``, like data files).  The file is a
modified-DH table with per-link mass, centre of mass and inertia
(:mod:`simwire.robotics.spec`); the equations are derived symbolically once and cached
(:mod:`simwire.robotics`).  ``n`` below is the model's number of joints; joint signals
are ``n`` wide and in the model's joint variables (rad for revolute joints, m for
prismatic ones).

- ``kinematics.serial_fk``: end-effector and frame positions from joint angles;
- ``dynamics.serial_inverse``: joint torques from angles, rates and accelerations;
- ``plant.serial_arm``: forward dynamics driven by joint torques;
- ``plant.serial_arm_motors``: the arm driven by one geared DC motor per joint
  (armature circuit, rotor inertia reflected as ``n^2 Jm``), voltage inputs.

The thesis's simpler structure (a motor transfer function per joint whose load is the
arm's torque along the reference trajectory) is built from ``motor.dc`` blocks with
``dynamics.serial_inverse`` feeding their ``load`` inputs; see ``diagrams/exo_pid.yaml``.

Per-joint parameters (``q0``, ``friction``, motor constants) take one value for every
joint or a list of ``n``; all of them may vary across a batch.

All four have C for the native engine: the model's functions printed to C from the same
derived expressions as the numpy code and cached beside it
(:meth:`simwire.robotics.SerialArm.c_support`); the blocks' own arithmetic (friction,
motor circuit, units) is written out here to mirror their numpy operation for operation.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, Param, Port, State
from simwire.errors import DiagramError

from ._lti import concat_states
from ._native import index
from ._native import param_rows as _native_params

_MODEL = Param("model", kind="file", doc="robot model file (modified DH + inertial data)")
_GRAVITY = Param("gravity", None, unit="m/s^2", kind="vector",
                 doc="gravity vector in frame 0 (default: the model file's)")
_FRICTION = Param("friction", 0.0, unit="N*m*s/rad", kind="vector",
                  doc="viscous joint friction (one value or one per joint)")


def _memo_key(arrays):
    return tuple((a.shape, a.tobytes()) for a in arrays)


class _ArmBlock(Block):
    """Loads the model; joint-wide ports; per-joint parameters as ``(B or 1, n)`` rows."""

    joint_ports: tuple = ()          # input and output ports that are n wide
    per_joint: tuple = ()            # parameters with one value or one per joint

    def validate(self, p):
        from simwire.robotics import load_spec, SerialArm
        try:
            self.arm = SerialArm.from_spec(load_spec(p.model))
        except DiagramError as exc:
            raise self.error("model: " + "; ".join(str(pr) for pr in exc.problems)) from None
        gravity = getattr(p, "gravity", None)
        if gravity is not None and np.shape(gravity)[-1] != 3:
            raise self.error(f"gravity must be [gx, gy, gz] in m/s^2, got {gravity!r}")
        for name in self.per_joint:
            self._rows(p, name)

    def _rows(self, p, name):
        """Parameter ``name`` as ``(B or 1, n)``; raises for a length other than 1 or n."""
        value = np.asarray(getattr(p, name), dtype=float)
        rows = value if name in p.batched else value.reshape(1, -1)
        rows = rows.reshape(rows.shape[0], -1)
        if rows.shape[1] not in (1, self.arm.n):
            raise self.error(f"{name} has {rows.shape[1]} values; give one for every joint or "
                             f"{self.arm.n} (one per joint of {self.arm.spec.name})")
        return np.broadcast_to(rows, (rows.shape[0], self.arm.n)).copy()

    def prepare(self, p, batch):
        for name in self.per_joint:
            setattr(p, f"{name}_rows", self._rows(p, name))
        gravity = getattr(p, "gravity", None)
        p.g = None if gravity is None else np.asarray(gravity, dtype=float)
        self._memo = (None, None)

    def _width(self, port_name):
        return self.arm.n if port_name in self.joint_ports else None

    def configure(self, in_widths):
        return {name: self._width(name) or self._declared_width(self.port(name, "out"))
                for name in self.output_names()}

    def check_widths(self, in_widths):
        messages = []
        for name, w in in_widths.items():
            want = self._width(name) or self._declared_width(self.port(name, "in"))
            port = self.port(name, "in")
            if port is not None and port.optional and w == 1:
                continue                     # an open optional input reads a zero that broadcasts
            if want is not None and w != want:
                messages.append((name, f"width mismatch: input '{name}' of {self.type_name} "
                                       f"expects width {want} ({self.arm.spec.name} has "
                                       f"{self.arm.n} joints), but is driven by width {w}"))
        return messages

    def _native(self, p, out, der="", P=(), both=""):
        """:class:`~simwire.native.NativeCode` over the arm's generated C (its functions
        are ``{prefix}_frames`` etc., :meth:`SerialArm.c_support`); the first three
        columns of ``P`` are the gravity vector (``P + 0``), then ``P``'s own values."""
        from simwire.native import NativeCode
        g = self.arm.gravity if p.g is None else p.g
        return NativeCode(out, der, _native_params(g, *P), (self.arm.c_support(),), both)

    def memo(self, fn, *arrays):
        """``fn(*arrays)``, remembering the last result: solver stages and the next
        step's output pass often ask again with the very same inputs."""
        key = _memo_key(arrays)
        last_key, last = self._memo
        if key == last_key:
            return last
        value = fn(*arrays)
        self._memo = (key, value)
        return value


class SerialFK(_ArmBlock):
    """Forward kinematics of a serial arm: end-effector and frame positions from joint angles.

    ``position`` is the origin of the model's last frame in frame 0; ``joints`` holds
    the origins of frames 1 .. n_frames one after another (x1, y1, z1, x2, ...);
    ``rotation`` the last frame's rotation matrix row by row.  ``unit`` chooses m or mm
    for the positions.
    """

    type_name = "kinematics.serial_fk"
    inputs = (Port("q", None, doc="joint variables (n)"),)
    output_ports = (Port("position", 3, doc="end-effector position in frame 0 (unit)"),
                    Port("joints", None, doc="origins of frames 1..n_frames, flattened (unit)"),
                    Port("rotation", 9, doc="end-effector rotation matrix, row-major"))
    params = (_MODEL, Param("unit", "m", kind="choice", choices=("m", "mm"), doc="position unit"))
    joint_ports = ("q",)

    def configure(self, in_widths):
        return {"position": 3, "joints": 3 * len(self.arm.spec.frames), "rotation": 9}

    def port(self, name, direction):
        port = super().port(name, direction)
        if port is not None and direction == "out" and name in ("position", "joints"):
            return Port(port.name, port.width, unit=self.p.unit, doc=port.doc)
        return port

    def prepare(self, p, batch):
        super().prepare(p, batch)
        p.scale = 1000.0 if p.unit == "mm" else 1.0

    def outputs(self, t, x, u, p):
        T = self.arm.frames(u[0])
        origins = T[:, :, :3, 3] * p.scale
        return [origins[:, -1, :], origins.reshape(origins.shape[0], -1),
                T[:, -1, :3, :3].reshape(T.shape[0], 9)]

    def native(self, p, batch):
        nf, pre = len(self.arm.spec.frames), self.arm.c_prefix
        last = 12 * (nf - 1)                 # T(0, nf) in the flat (nf, 3, 4) output
        out = (f"  double T[{12 * nf}];\n  {pre}_frames(u[0], T);\n"
               f"  for (int f = 0; f < {nf}; ++f)\n"
               f"    for (int r = 0; r < 3; ++r) y[1][3 * f + r] = T[12 * f + 4 * r + 3] * P[3];\n"
               f"  for (int r = 0; r < 3; ++r) y[0][r] = T[{last} + 4 * r + 3] * P[3];\n"
               f"  for (int r = 0; r < 3; ++r)\n"
               f"    for (int c = 0; c < 3; ++c) y[2][3 * r + c] = T[{last} + 4 * r + c];")
        return self._native(p, out, P=(p.scale,))


class SerialInverse(_ArmBlock):
    """Inverse dynamics of a serial arm: joint torques from angles, rates and accelerations.

    ``torque = M(q) qddot + C(q, qdot) qdot + G(q) + friction * qdot`` (the torque each
    joint's actuator must supply), evaluated by the recursive Newton-Euler equations
    derived from the model file.
    """

    type_name = "dynamics.serial_inverse"
    inputs = (Port("q", None, doc="joint variables (n)"),
              Port("qdot", None, doc="joint rates (n)"),
              Port("qddot", None, doc="joint accelerations (n)"))
    output_ports = (Port("torque", None, unit="N*m", doc="joint torques (n)"),)
    params = (_MODEL, _GRAVITY, _FRICTION)
    joint_ports = ("q", "qdot", "qddot", "torque")
    per_joint = ("friction",)

    def prepare(self, p, batch):
        super().prepare(p, batch)
        p.damped = bool(np.any(p.friction_rows != 0))
        g = self.arm.gravity if p.g is None else p.g
        p.g_list = g.reshape(-1).tolist() if g.ndim == 1 else None

    def outputs(self, t, x, u, p):
        q, qd, qdd = u
        if p.g_list is not None and q.shape[0] == qd.shape[0] == qdd.shape[0] == 1:
            # one member (the thesis's structure: torques along the reference): scalar code
            tau = np.array([self.arm.inverse_single(q[0].tolist(), qd[0].tolist(),
                                                    qdd[0].tolist(), p.g_list)])
        else:
            tau = self.memo(lambda q, qd, qdd: self.arm.inverse(q, qd, qdd, p.g), q, qd, qdd)
        if p.damped:
            tau = tau + p.friction_rows * u[1]
        return [tau]

    def native(self, p, batch):
        n = self.arm.n
        out = f"  {self.arm.c_prefix}_inverse(u[0], u[1], u[2], P, y[0]);"
        if p.damped:                         # as outputs(): no friction term when all are 0
            out += f"\n  for (int i = 0; i < {n}; ++i) y[0][i] = y[0][i] + P[3 + i] * u[1][i];"
        return self._native(p, out, P=(p.friction_rows,))


class SerialArm(_ArmBlock):
    """Serial-arm forward dynamics driven by joint torques (optional viscous friction).

    ``M(q) qddot + C(q, qdot) qdot + G(q) + friction * qdot = torque``; states
    ``[q (n), qdot (n)]`` from ``q0``, ``qdot0``.  ``qddot`` depends on the torque at the
    same instant.
    """

    type_name = "plant.serial_arm"
    kind = "continuous"
    inputs = (Port("torque", None, unit="N*m", doc="joint torques (n)"),)
    output_ports = (Port("q", None, doc="joint variables (n)"),
                    Port("qdot", None, doc="joint rates (n)"),
                    Port("qddot", None, doc="joint accelerations (n)"))
    params = (_MODEL, _GRAVITY, _FRICTION,
              Param("q0", 0.0, kind="vector", doc="initial joint variables"),
              Param("qdot0", 0.0, kind="vector", doc="initial joint rates"))
    states = (State("q", None), State("qdot", None))
    joint_ports = ("torque", "q", "qdot", "qddot")
    per_joint = ("friction", "q0", "qdot0")
    feedthrough = {"qddot": ("torque",)}

    def configure_states(self):
        self.state_widths = {"q": self.arm.n, "qdot": self.arm.n}

    def initial_state(self, p, batch):
        return concat_states([p.q0_rows, p.qdot0_rows])

    def _qdd(self, x, tau, p):
        n = self.arm.n
        return self.memo(lambda x, tau: self.arm.forward(x[:, :n], x[:, n:], tau, p.g, p.friction_rows),
                         x, tau)

    def outputs(self, t, x, u, p):
        n = self.arm.n
        return [x[:, :n], x[:, n:], self._qdd(x, u[0], p)]

    def derivatives(self, t, x, u, p):
        return concat_states([x[:, self.arm.n:], self._qdd(x, u[0], p)])

    def native(self, p, batch):
        n = self.arm.n
        # P: [g (3), friction (n)]; forward() with damping = friction, no armature
        qdd = f"  {self.arm.c_prefix}_forward(x, x + {n}, u[0], P, P + 3, 0, {{dst}});\n"
        copy = f"  for (int i = 0; i < {n}; ++i) {{{{ {{body}} }}}}"
        out = (copy.format(body=f"y[0][i] = x[i]; y[1][i] = x[{n} + i];") + "\n"
               + qdd.format(dst="y[2]"))
        der = copy.format(body=f"dx[i] = x[{n} + i];") + "\n" + qdd.format(dst=f"dx + {n}")
        both = out + copy.format(body=f"dx[i] = x[{n} + i]; dx[{n} + i] = y[2][i];")
        return self._native(p, out, der, (p.friction_rows,), both)


class SerialArmMotors(_ArmBlock):
    """Serial arm driven by a geared DC motor at every joint (voltage inputs).

    Per joint, with gear ratio ``n`` (motor turns per joint turn) and the motor equations
    of the thesis (3.81)-(3.82) written on the joint side::

        La di/dt = V - Ra i - Kb n qdot
        (M(q) + diag(n^2 Jm)) qddot = n Km i - C(q, qdot) qdot - G(q)
                                      - (friction + n^2 Bm) qdot - load

    so the rotor inertia appears reflected as ``n^2 Jm`` and the motor's viscous friction
    as ``n^2 Bm``.  ``load`` is an external torque on each joint opposing its motor (a
    disturbance, as ``motor.dc``'s load).  States ``[q, qdot, current]`` (n each).
    Defaults: the thesis's Table 3.4 motor on every joint, ``n = 1``.
    """

    type_name = "plant.serial_arm_motors"
    kind = "continuous"
    inputs = (Port("voltage", None, unit="V", doc="armature voltages (n)"),
              Port("load", None, unit="N*m", optional=True, doc="external load torques (n)"))
    output_ports = (Port("q", None, doc="joint variables (n)"),
                    Port("qdot", None, doc="joint rates (n)"),
                    Port("qddot", None, doc="joint accelerations (n)"),
                    Port("current", None, unit="A", doc="armature currents (n)"),
                    Port("torque", None, unit="N*m", doc="motor torque at the joint n*Km*i (n)"))
    params = (_MODEL, _GRAVITY, _FRICTION,
              Param("Jm", 0.1, unit="kg*m^2", kind="vector", doc="rotor inertia"),
              Param("Bm", 1e-4, unit="N*m*s/rad", kind="vector", doc="motor viscous friction"),
              Param("Km", 0.633, unit="N*m/A", kind="vector", doc="torque constant"),
              Param("Kb", 0.633, unit="V*s/rad", kind="vector", doc="back-EMF constant"),
              Param("Ra", 0.3, unit="ohm", kind="vector", doc="armature resistance"),
              Param("La", 12e-3, unit="H", kind="vector", doc="armature inductance"),
              Param("n", 1.0, kind="vector", doc="gear ratio (motor turns per joint turn)"),
              Param("q0", 0.0, kind="vector", doc="initial joint variables"),
              Param("qdot0", 0.0, kind="vector", doc="initial joint rates"))
    states = (State("q", None), State("qdot", None), State("current", None, unit="A"))
    joint_ports = ("voltage", "load", "q", "qdot", "qddot", "current", "torque")
    per_joint = ("friction", "Jm", "Bm", "Km", "Kb", "Ra", "La", "n", "q0", "qdot0")
    feedthrough = {"qddot": ("load",)}

    def validate(self, p):
        super().validate(p)
        for name in ("Jm", "La", "n"):
            if np.any(self._rows(p, name) <= 0):
                raise self.error(f"{self.type_name}: {name} must be positive")

    def configure_states(self):
        n = self.arm.n
        self.state_widths = {"q": n, "qdot": n, "current": n}

    def prepare(self, p, batch):
        super().prepare(p, batch)
        g2 = p.n_rows ** 2
        p.armature, p.damping = g2 * p.Jm_rows, p.friction_rows + g2 * p.Bm_rows
        p.gain = p.n_rows * p.Km_rows            # joint torque per ampere

    def initial_state(self, p, batch):
        return concat_states([p.q0_rows, p.qdot0_rows, np.zeros_like(p.q0_rows)])

    def _qdd(self, x, load, p):
        n = self.arm.n

        def accel(x, load):
            tau = p.gain * x[:, 2 * n:] - load
            return self.arm.forward(x[:, :n], x[:, n:2 * n], tau, p.g, p.damping, p.armature)
        return self.memo(accel, x, load)

    def outputs(self, t, x, u, p):
        n = self.arm.n
        i = x[:, 2 * n:]
        return [x[:, :n], x[:, n:2 * n], self._qdd(x, u[1], p), i, p.gain * i]

    def derivatives(self, t, x, u, p):
        n = self.arm.n
        qd, i = x[:, n:2 * n], x[:, 2 * n:]
        di = (u[0] - p.Ra_rows * i - p.Kb_rows * p.n_rows * qd) / p.La_rows
        return concat_states([qd, self._qdd(x, u[1], p), di])

    def native(self, p, batch):
        n, pre = self.arm.n, self.arm.c_prefix
        iv, il = (index(self.in_widths[k], n) for k in ("voltage", "load"))
        # P: [g (3), gain, damping, armature, Ra, Kb, n, La (n each)], rows as prepare() made them
        gain, Ra, Kb, nr, La = (f"P[{3 + k * n} + i]" for k in (0, 3, 4, 5, 6))
        qdd = (f"  double tau[{n}];\n"
               f"  for (int i = 0; i < {n}; ++i) tau[i] = {gain} * x[{2 * n} + i] - u[1][{il}];\n"
               f"  {pre}_forward(x, x + {n}, tau, P, P + {3 + n}, P + {3 + 2 * n}, {{dst}});\n")
        out = (f"  for (int i = 0; i < {n}; ++i) {{\n"
               f"    y[0][i] = x[i]; y[1][i] = x[{n} + i]; y[3][i] = x[{2 * n} + i];\n"
               f"    y[4][i] = {gain} * x[{2 * n} + i];\n  }}\n" + qdd.format(dst="y[2]"))
        di = (f"    dx[{2 * n} + i] = (u[0][{iv}] - {Ra} * x[{2 * n} + i] - {Kb} * {nr} * x[{n} + i]) "
              f"/ {La};\n")
        der = (qdd.format(dst=f"dx + {n}")
               + f"  for (int i = 0; i < {n}; ++i) {{\n    dx[i] = x[{n} + i];\n" + di + "  }")
        both = (out + f"  for (int i = 0; i < {n}; ++i) {{\n"
                f"    dx[i] = x[{n} + i]; dx[{n} + i] = y[2][i];\n" + di + "  }")
        return self._native(p, out, der, (p.gain, p.damping, p.armature, p.Ra_rows, p.Kb_rows,
                                          p.n_rows, p.La_rows), both)

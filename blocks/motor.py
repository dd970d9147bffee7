"""Electric motors.

``motor.dc`` state layout: ``[current i (A), speed w_m (rad/s, motor side),
angle theta_m (rad, motor side)]``.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, Param, Port, State

from ._lti import concat_states, per_member


class DCMotor(Block):
    """Armature-controlled DC motor with a gearbox (exoskeleton thesis eqs. 3.81-3.84).

    ``La di/dt + Ra i = V - Kb w_m``, ``Jm dw_m/dt + Bm w_m = Km i - T_load/n``,
    ``theta_m' = w_m``.  Outputs are on the load side of the gear ratio ``n``
    (``angle = theta_m/n``, ``speed = w_m/n``) except ``torque``, the motor torque
    ``Km i``.  Defaults are the thesis' Table 3.4 (which prints the torque constant under
    the wrong symbol; both constants are 0.633), so ``angle/voltage`` is eq. (3.85)
    divided by ``n``: ``Km / (n s ((Jm s + Bm)(La s + Ra) + Km Kb))``.  (Eq. 3.81 as
    printed has ``Ra di/dt``; the resistive drop is ``Ra i``, as in eq. 3.83.)
    """

    type_name = "motor.dc"
    kind = "continuous"
    inputs = (Port("voltage", 1, unit="V", doc="armature voltage"),
              Port("load", 1, unit="N*m", optional=True, doc="load torque on the load side"))
    output_ports = (Port("angle", 1, unit="rad", doc="load-side angle theta_m/n"),
                    Port("speed", 1, unit="rad/s", doc="load-side speed w_m/n"),
                    Port("current", 1, unit="A", doc="armature current"),
                    Port("torque", 1, unit="N*m", doc="motor torque Km*i (motor side)"))
    params = (Param("Jm", 0.1, unit="kg*m^2", doc="rotor inertia"),
              Param("Bm", 1e-4, unit="N*m*s/rad", doc="viscous friction"),
              Param("Km", 0.633, unit="N*m/A", doc="torque constant"),
              Param("Kb", 0.633, unit="V*s/rad", doc="back-EMF constant"),
              Param("Ra", 0.3, unit="ohm", doc="armature resistance"),
              Param("La", 12e-3, unit="H", doc="armature inductance"),
              Param("n", 1.0, doc="gear ratio (motor turns per load turn)"),
              Param("theta0", 0.0, unit="rad", doc="initial load-side angle"))
    states = (State("current", 1, unit="A"),
              State("speed", 1, unit="rad/s", doc="motor-side speed w_m"),
              State("angle", 1, unit="rad", doc="motor-side angle theta_m"))
    feedthrough = False

    def validate(self, p):
        bad = [name for name in ("Jm", "La", "n") if not getattr(p, name) > 0]
        if bad:
            raise self.error(f"{self.type_name}: {', '.join(bad)} must be positive")

    def initial_state(self, p, batch):
        theta_m = np.asarray(p.n * p.theta0, dtype=float).reshape(-1, 1)
        return np.concatenate([np.zeros_like(theta_m), np.zeros_like(theta_m), theta_m], axis=1)

    def outputs(self, t, x, u, p):
        i, w, th = x[:, 0:1], x[:, 1:2], x[:, 2:3]
        return [th / p.n, w / p.n, i, p.Km * i]

    def derivatives(self, t, x, u, p):
        i, w = x[:, 0:1], x[:, 1:2]
        volt, load = u
        di = (volt - p.Ra * i - p.Kb * w) / p.La
        dw = (p.Km * i - p.Bm * w - load / p.n) / p.Jm
        return concat_states([di, dw, w])

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives`, in the same order of operations."""
        from simwire.native import NativeCode

        from ._native import param_rows
        # P: Jm, Bm, Km, Kb, Ra, La, n
        out = "  y[0][0] = x[2] / P[6]; y[1][0] = x[1] / P[6]; y[2][0] = x[0]; y[3][0] = P[2] * x[0];"
        der = ("  const double i = x[0], w = x[1];\n"
               "  dx[0] = (u[0][0] - P[4] * i - P[3] * w) / P[5];\n"
               "  dx[1] = (P[2] * i - P[1] * w - u[1][0] / P[6]) / P[0];\n"
               "  dx[2] = w;")
        return NativeCode(out, der, param_rows(p.Jm, p.Bm, p.Km, p.Kb, p.Ra, p.La, p.n))

    def _matrices(self, p):
        Jm, Bm, Km, Kb, Ra, La, n = p.Jm, p.Bm, p.Km, p.Kb, p.Ra, p.La, p.n
        A = np.array([[-Ra / La, -Kb / La, 0.0], [Km / Jm, -Bm / Jm, 0.0], [0.0, 1.0, 0.0]])
        B = np.array([[1.0 / La, 0.0], [0.0, -1.0 / (n * Jm)], [0.0, 0.0]])
        C = np.array([[0.0, 0.0, 1.0 / n], [0.0, 1.0 / n, 0.0], [1.0, 0.0, 0.0], [Km, 0.0, 0.0]])
        return A, B, C, np.zeros((4, 2))

    def linear_model(self, p):
        """``(A, B, C, D)``: inputs ``[voltage, load]``, outputs ``[angle, speed, current,
        torque]``, state ``[i, w_m, theta_m]``; batched parameters add a leading axis."""
        return per_member(self, p, self._matrices)

    def is_linear(self, p):
        return True

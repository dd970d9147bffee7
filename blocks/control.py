"""Controllers: continuous PID with anti-windup, discrete PID and discrete PD.

Every controller acts on the error ``e = in + reference - measurement``; each of the
three inputs is optional and reads zeros when undriven, so a diagram wires either an
error signal to ``in`` or a reference and a measurement.  All of them work elementwise
on vector signals (one independent controller per element, shared gains).  The output
``out`` also answers to ``u`` and ``torque``.

State layouts (for the master and the linear-fusion optimizer), ``w`` = signal width:

- ``control.pid``: ``[integral (w), filter (w)]``.  ``integral`` is the integral term in
  output units (``x_i' = ki e``, like Simulink's parallel form), ``filter`` the
  derivative-filtered error (``x_f' = N (e - x_f)``).  Unsaturated output
  ``u = kp e + x_i + kd N (e - x_f)``, i.e. ``C(s) = kp + ki/s + kd s/(1 + s/N)``.
- ``control.pid_discrete``: ``[integral (w), previous_error (w), started (0 or 1)]``.
- ``control.pd_discrete``: ``[previous_error (w), started (0 or 1)]``.

``started`` exists only with ``bumpless: true`` (it marks that ``previous_error`` holds
a real sample).  :meth:`linear_model` always describes the unsaturated controller from
the error ``e`` (multiply its ``B`` by :attr:`error_signs` to get the three ports), with
the state grouped by kind, then element: ``kron(M_siso, I_w)``.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, DiscreteBlock, Param, Port, State

from ._lti import any_nonzero, concat_states, kron_channels, per_member

_OUT = Port("out", None, doc="control signal (saturated)", aliases=("u", "torque"))
_ERROR_INPUTS = (Port("in", None, optional=True, doc="error (added to reference - measurement)"),
                 Port("reference", None, optional=True, doc="set point"),
                 Port("measurement", None, optional=True, doc="measured output (subtracted)"))
_LIMITS = (Param("u_min", -np.inf, doc="lower output limit"),
           Param("u_max", np.inf, doc="upper output limit"))
_BUMPLESS = Param("bumpless", False, kind="bool",
                  doc="first derivative uses e[-1] = e[0] (no derivative kick) instead of e[-1] = 0")


class _ErrorDriven:
    """Shared input handling and limits of the controllers."""

    inputs = _ERROR_INPUTS
    output_ports = (_OUT,)
    #: how each input enters the error ``e`` (for the linear model's input matrix)
    error_signs = {"in": 1.0, "reference": 1.0, "measurement": -1.0}

    def error_signal(self, u):
        """``e = in + reference - measurement`` (undriven inputs arrive as zeros)."""
        return u[0] + u[1] - u[2]

    def _native_error(self, w):
        """The C line defining ``e`` (:meth:`error_signal`) for element ``i`` of ``w``, inside
        a ``for (i < w)`` loop (a width-1 input is read at 0, as numpy broadcasts it)."""
        from ._native import index
        e_in = [f"u[{k}][{index(self.in_widths.get(n, 1), w)}]" for k, n in enumerate(self.input_names())]
        return f"    const double e = {e_in[0]} + {e_in[1]} - {e_in[2]};\n"

    def prepare(self, p, batch):
        # skip clipping and anti-windup on the hot path when there is nothing to clip
        p.limited = bool(np.any(np.isfinite(p.u_min)) or np.any(np.isfinite(p.u_max)))

    def _clip(self, u_unsat, p):
        return np.clip(u_unsat, p.u_min, p.u_max) if getattr(p, "limited", True) else u_unsat

    def check_limits(self, p):
        if p.u_min > p.u_max:
            raise self.error(f"{self.type_name}: u_min ({p.u_min}) exceeds u_max ({p.u_max})")

    def configure_states(self):
        w = self.out_widths["out"]
        self.state_widths = {s.name: (w if s.width is None else s.width) for s in self.states}
        if "started" in self.state_widths:
            self.state_widths["started"] = 1 if self.p.bumpless else 0

    def _split(self, x):
        """The state columns of each named state, in declared order."""
        parts, start = {}, 0
        for s in self.states:
            n = self.state_widths[s.name]
            parts[s.name], start = x[:, start:start + n], start + n
        return parts

    def _direct(self, D):
        """Feeds from the instance's direct term (a pure I controller is not feedthrough)."""
        direct = any_nonzero(D)
        return {o: (set(self.input_names()) if direct else set()) for o in self.output_names()}

    def linear_model(self, p):
        """``(A, B, C, D)`` of the unsaturated controller from the error ``e``.

        Batched gains give a leading batch axis.  With ``bumpless`` the extra ``started``
        state is left out (the model is the controller after its first sample).
        """
        siso = per_member(self, p, self._siso, names={q.name for q in self.params})
        return kron_channels(*siso, self.out_widths.get("out", 1))

    def feeds(self):
        return self._direct(self.linear_model(self.p)[3])

    def state_space(self, p):
        """The linear model over the stacked inputs ``[in, reference, measurement]``."""
        if not self.is_linear(p):
            return None
        A, B, C, D = self.linear_model(p)
        w = self.out_widths.get("out", 1)

        def columns(M, name):
            # a width-1 input (an open optional one reads a 1-wide zero) broadcasts over
            # every channel: its column is the sum of the channel columns
            M = self.error_signs[name] * M
            return M if self.in_widths.get(name, w) == w else M.sum(axis=-1, keepdims=True)
        names = self.input_names()
        return A, np.concatenate([columns(B, n) for n in names], axis=-1), C, \
            np.concatenate([columns(D, n) for n in names], axis=-1)

    def is_linear(self, p):
        """True when :meth:`linear_model` is exact: no finite limit and not ``bumpless``."""
        unlimited = np.all(np.isneginf(p.u_min)) and np.all(np.isposinf(p.u_max))
        return bool(unlimited and not getattr(p, "bumpless", False))


def _outward(u_unsat, u_sat, rate):
    """Where saturation is active and ``rate`` would drive the output further out."""
    return ((u_unsat > u_sat) & (rate > 0)) | ((u_unsat < u_sat) & (rate < 0))


class PID(_ErrorDriven, Block):
    """Continuous PID controller kp + ki/s + kd s/(1 + s/N) with output limits and anti-windup.

    Without active limits it is exactly that LTI controller.  With ``u_min``/``u_max``
    the output saturates and ``anti_windup`` keeps the integral from winding up:
    ``clamping`` (conditional integration: the integral stops while the output is
    saturated and the error drives it further), ``back_calculation`` (the integral also
    integrates ``kb (u_sat - u)``) or ``none``.
    """

    type_name = "control.pid"
    kind = "continuous"
    params = (Param("kp", 1.0, doc="proportional gain"),
              Param("ki", 0.0, unit="1/s", doc="integral gain"),
              Param("kd", 0.0, unit="s", doc="derivative gain"),
              Param("N", 100.0, unit="rad/s", doc="derivative filter pole: kd*s/(1+s/N)"),
              *_LIMITS,
              Param("anti_windup", "clamping", kind="choice",
                    choices=("clamping", "back_calculation", "none"),
                    doc="integrator anti-windup while saturated"),
              Param("kb", 1.0, unit="1/s", doc="back-calculation tracking gain"))
    states = (State("integral", None, doc="integral term ki*int(e) (output units)"),
              State("filter", None, doc="derivative-filtered error"))

    def validate(self, p):
        if not (np.isfinite(p.N) and p.N > 0):
            raise self.error(f"{self.type_name}: N must be a positive finite filter pole "
                             f"(rad/s), got {p.N}; an unfiltered derivative is improper")
        self.check_limits(p)

    def _siso(self, p):
        kp, ki, kd, N = p.kp, p.ki, p.kd, p.N
        return (np.array([[0.0, 0.0], [0.0, -N]]), np.array([[ki], [N]]),
                np.array([[1.0, -kd * N]]), np.array([[kp + kd * N]]))

    def _unsaturated(self, x, e, p):
        s = self._split(x)
        return p.kp * e + s["integral"] + p.kd * p.N * (e - s["filter"]), s

    def outputs(self, t, x, u, p):
        u_unsat, _ = self._unsaturated(x, self.error_signal(u), p)
        return [self._clip(u_unsat, p)]

    def derivatives(self, t, x, u, p):
        e = self.error_signal(u)
        u_unsat, s = self._unsaturated(x, e, p)
        d_int = p.ki * e + np.zeros_like(u_unsat)
        if getattr(p, "limited", True) and p.anti_windup != "none":
            u_sat = np.clip(u_unsat, p.u_min, p.u_max)
            if p.anti_windup == "clamping":
                d_int = np.where(_outward(u_unsat, u_sat, d_int), 0.0, d_int)
            else:
                d_int = d_int + p.kb * (u_sat - u_unsat)
        return concat_states([d_int, p.N * (e - s["filter"])])

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives`, statement for statement: the
        error, the unsaturated output, the clip and the anti-windup of the integral."""
        from simwire.native import NativeCode

        from ._native import CLIP, param_rows
        w = self.out_widths["out"]
        limited = bool(getattr(p, "limited", True))
        # P: kp, ki, kd, N, u_min, u_max, kb (one column each)
        common = (self._native_error(w)
                  + f"    const double uu = P[0] * e + x[i] + P[2] * P[3] * (e - x[{w} + i]);\n")
        out = (f"  for (int i = 0; i < {w}; ++i) {{\n{common}"
               f"    y[0][i] = {'simwire_clip(uu, P[4], P[5])' if limited else 'uu'};\n  }}")
        windup = ""
        if limited and p.anti_windup == "clamping":
            windup = ("    const double us = simwire_clip(uu, P[4], P[5]);\n"
                      "    if ((uu > us && di > 0) || (uu < us && di < 0)) di = 0.0;\n")
        elif limited and p.anti_windup == "back_calculation":
            windup = ("    const double us = simwire_clip(uu, P[4], P[5]);\n"
                      "    di = di + P[6] * (us - uu);\n")
        der = (f"  for (int i = 0; i < {w}; ++i) {{\n{common}"
               "    double di = P[1] * e + 0.0;  /* numpy adds zeros_like(uu): -0.0 becomes 0.0 */\n"
               f"{windup}    dx[i] = di;\n    dx[{w} + i] = P[3] * (e - x[{w} + i]);\n  }}")
        P = param_rows(p.kp, p.ki, p.kd, p.N, p.u_min, p.u_max, p.kb)
        return NativeCode(out, der, P, (CLIP,))


class _DiscreteController(_ErrorDriven, DiscreteBlock):
    """Shared run-time of the discrete PD and PID (backward-difference derivative)."""

    kind = "discrete"

    def validate(self, p):
        if p.sample_time is None or float(p.sample_time) <= 0:
            raise self.error(f"{self.type_name}: sample_time must be positive "
                             f"(the derivative divides by it)")
        self.check_limits(p)

    def _previous(self, s, e):
        """``e[k-1]``; with ``bumpless`` the very first sample uses ``e[0]`` itself."""
        if self.state_widths.get("started"):
            return np.where(s["started"] > 0.5, s["previous_error"], e)
        return s["previous_error"]

    def _next_common(self, s, e):
        parts = [e + np.zeros_like(s["previous_error"])]
        if self.state_widths.get("started"):
            parts.append(np.ones((1, 1)))
        return parts

    def _native_common(self, prev_off):
        """C shared by the discrete controllers' bodies, inside ``for (i < w)``.

        Parameters
        ----------
        prev_off : int
            Where ``previous_error`` starts in the discrete state ``x``.

        Returns
        -------
        w : int
            The signal width (the loop bound).
        head : str
            The C defining ``e`` (:meth:`error_signal`; a width-1 input is read at 0, as
            numpy broadcasts it) on its first line and ``prev`` (:meth:`_previous`: with
            ``bumpless``, ``e`` itself until ``started``) on its second.
        nxt : str
            The C of :meth:`_next_common` inside the loop: ``previous_error = e + 0.0``
            (numpy adds ``zeros_like``, turning -0.0 into 0.0).
        started : str
            The C after the loop setting ``started`` to 1 (empty without ``bumpless``).
        """
        w = self.out_widths["out"]
        started = self.state_widths.get("started", 0)
        prev = (f"x[{prev_off + w}] > 0.5 ? x[{prev_off} + i] : e" if started else f"x[{prev_off} + i]")
        head = self._native_error(w) + f"    const double prev = {prev};\n"
        nxt = f"    xn[{prev_off} + i] = e + 0.0;\n"
        return w, head, nxt, (f"  xn[{prev_off + w}] = 1.0;\n" if started else "")

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`update`, statement for statement.

        Parameters
        ----------
        p : Params
            The bound parameters (batched gains and limits become one ``P`` row each).
        batch : int
            The batch size (unused: the rows carry it).

        Returns
        -------
        NativeCode
            ``outputs``: the controller's terms (``_native_terms``, defining the
            unsaturated ``uu``) and the clip (only when ``limited``); ``update``: the
            controller's own states, ``previous_error`` and ``started``.  ``P`` = the
            gains (``_native_terms``), T, u_min, u_max.
        """
        from simwire.native import NativeCode

        from ._native import CLIP, param_rows
        # previous_error follows the integral (PID), else starts the state (PD)
        w, head, nxt, started = self._native_common(prev_off=self.state_widths.get("integral", 0))
        limited = bool(getattr(p, "limited", True))
        gains, terms, own = self._native_terms(p, head, limited)
        lo = len(gains) + 1                              # P[lo], P[lo + 1]: u_min, u_max
        clip = f"simwire_clip(uu, P[{lo}], P[{lo + 1}])" if limited else "uu"
        loop = f"  for (int i = 0; i < {w}; ++i) {{\n"
        out = f"{loop}{head}{terms}    y[0][i] = {clip};\n  }}"
        upd = f"{loop}{own}{nxt}  }}\n{started}"
        P = param_rows(*gains, float(p.sample_time), p.u_min, p.u_max)
        return NativeCode(out, params=P, support=(CLIP,), update=upd)


class PIDDiscrete(_DiscreteController):
    """Discrete PID kp + ki*T*z/(z-1) + kd*(1 - z^-1)/T with output limits and clamping.

    Backward Euler integral and backward-difference derivative, as in the exoskeleton
    thesis eqs. (3.76)-(3.77): ``I_k = I_{k-1} + ki T e_k``, ``D_k = kd (e_k - e_{k-1})/T``,
    ``u_k = clip(kp e_k + I_k + D_k)``.  No derivative filter.  Clamping anti-windup:
    the integral keeps ``I_{k-1}`` on a step where the output is saturated and
    ``ki e_k`` drives it further.  ``e_{-1} = 0`` unless ``bumpless``.
    """

    type_name = "control.pid_discrete"
    params = (DiscreteBlock.params[0], DiscreteBlock.params[1],
              Param("kp", 1.0, doc="proportional gain"),
              Param("ki", 0.0, unit="1/s", doc="integral gain"),
              Param("kd", 0.0, unit="s", doc="derivative gain"),
              *_LIMITS,
              Param("anti_windup", "clamping", kind="choice", choices=("clamping", "none"),
                    doc="integrator anti-windup while saturated"),
              _BUMPLESS)
    states = (State("integral", None, doc="I_{k-1}, integral term (output units)"),
              State("previous_error", None, doc="e_{k-1}"),
              State("started", 1, doc="1 once previous_error holds a sample (bumpless only)"))

    def _siso(self, p):
        T = float(p.sample_time)
        kp, ki, kd = p.kp, p.ki, p.kd
        return (np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[ki * T], [1.0]]),
                np.array([[1.0, -kd / T]]), np.array([[kp + ki * T + kd / T]]))

    def _terms(self, x, u, p):
        e = self.error_signal(u)
        s = self._split(x)
        T = float(p.sample_time)
        integral = s["integral"] + p.ki * T * e
        u_unsat = p.kp * e + integral + p.kd * (e - self._previous(s, e)) / T
        return e, s, integral, u_unsat

    def outputs(self, t, x, u, p):
        _, _, _, u_unsat = self._terms(x, u, p)
        return [self._clip(u_unsat, p)]

    def update(self, t, x, u, p):
        e, s, integral, u_unsat = self._terms(x, u, p)
        if p.anti_windup == "clamping" and getattr(p, "limited", True):
            u_sat = np.clip(u_unsat, p.u_min, p.u_max)
            pushing = _outward(u_unsat, u_sat, p.ki * e + np.zeros_like(u_unsat))
            integral = np.where(pushing, s["integral"], integral)
        return concat_states([integral] + self._next_common(s, e))

    def _native_terms(self, p, head, limited):
        """The PID's part of :meth:`_DiscreteController.native`.

        Returns
        -------
        gains : tuple
            kp, ki, kd (``P[0:3]``; T is ``P[3]``).
        terms : str
            The integral candidate ``I + (ki T) e`` and the unsaturated output
            ``(kp e + I_k) + kd (e - e_prev) / T``.
        own : str
            ``update``'s loop body before ``previous_error``: ``head``, ``terms``, the
            clamped integral (``anti_windup: clamping`` with limits) into ``xn``.
        """
        terms = ("    double ig = x[i] + P[1] * P[3] * e;\n"
                 "    const double uu = P[0] * e + ig + P[2] * (e - prev) / P[3];\n")
        clamp = ""
        if p.anti_windup == "clamping" and limited:
            clamp = ("    const double us = simwire_clip(uu, P[4], P[5]);\n"
                     "    const double rate = P[1] * e + 0.0;  /* numpy adds zeros_like(uu) */\n"
                     "    if ((uu > us && rate > 0) || (uu < us && rate < 0)) ig = x[i];\n")
        return (p.kp, p.ki, p.kd), terms, head + terms + clamp + "    xn[i] = ig;\n"


class PDDiscrete(_DiscreteController):
    """Discrete PD kp + kd*(1 - z^-1)/T (backward difference, knee-prosthesis paper eq. 28).

    ``u_k = clip(kp e_k + kd (e_k - e_{k-1})/T, u_min, u_max)``; ``e_{-1} = 0`` unless
    ``bumpless`` (then ``e_{-1} = e_0``: no derivative kick on the first sample).
    """

    type_name = "control.pd_discrete"
    params = (DiscreteBlock.params[0], DiscreteBlock.params[1],
              Param("kp", 1.0, doc="proportional gain"),
              Param("kd", 0.0, unit="s", doc="derivative gain"),
              *_LIMITS, _BUMPLESS)
    states = (State("previous_error", None, doc="e_{k-1}"),
              State("started", 1, doc="1 once previous_error holds a sample (bumpless only)"))

    def _siso(self, p):
        T = float(p.sample_time)
        return (np.zeros((1, 1)), np.ones((1, 1)), np.array([[-p.kd / T]]),
                np.array([[p.kp + p.kd / T]]))

    def outputs(self, t, x, u, p):
        e = self.error_signal(u)
        s = self._split(x)
        T = float(p.sample_time)
        u_unsat = p.kp * e + p.kd * (e - self._previous(s, e)) / T
        return [self._clip(u_unsat, p)]

    def update(self, t, x, u, p):
        e = self.error_signal(u)
        s = self._split(x)
        return concat_states(self._next_common(s, e))

    def _native_terms(self, p, head, limited):
        """The PD's part of :meth:`_DiscreteController.native`: gains kp, kd (``P[0:2]``; T
        is ``P[2]``), the output ``kp e + kd (e - e_prev) / T`` and, in ``update``, only
        ``e`` (``head``'s first line)."""
        return ((p.kp, p.kd), "    const double uu = P[0] * e + P[1] * (e - prev) / P[2];\n",
                head.splitlines(True)[0])

"""Simulink's remaining Sources and Sinks: clock, chirp, repeating sequence, piecewise
linear signal, random numbers and the terminator.

The time sources are static blocks without inputs whose output is a function of ``t``
alone (the solver's stages see ``t + h/2`` too); the random source is a discrete block
built on :class:`simwire.blocks.noise.BandLimitedNoise` (Simulink's Band-Limited White
Noise is ``source.noise`` itself).  Every numeric parameter may vary across a batch.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, DiscreteBlock, Param, Port

from ._batch import TIME_TOL, common_length, member_shape, reach_time, row
from .noise import BandLimitedNoise
from .sources import VectorSource

#: 2 pi as the C literal and the numpy factor (one value, so both engines multiply alike)
TWO_PI = 2.0 * np.pi


class Clock(Block):
    """Simulation time: out = t (Simulink's Clock).

    No parameters: a signal of the time alone, 1 wide, in s.  Sweep the blocks it feeds.
    """

    type_name = "source.clock"
    output_ports = (Port("out", 1, unit="s", doc="the simulation time"),)

    def outputs(self, t, x, u, p):
        return (np.full((1, 1), t, dtype=float),)

    def native(self, p, batch):
        """C of :meth:`outputs`: ``t`` copied out."""
        from simwire.native import NativeCode
        return NativeCode("  y[0][0] = t;", "")


class Chirp(VectorSource):
    """Linear frequency sweep, f0 at t = 0 to f1 at target_time (Simulink's Chirp Signal).

    A sine whose frequency rises linearly from ``f0`` at ``t = 0`` to ``f1`` at
    ``target_time``,
    ``out = bias + amplitude * sin(phi(t) + phase)`` with the instantaneous phase
    ``phi(t) = 2 pi (f0 t + (f1 - f0) t^2 / (2 target_time))``, so that the instantaneous
    frequency ``phi'(t) / (2 pi) = f0 + (f1 - f0) t / target_time`` is ``f1`` at
    ``target_time`` (and goes on rising after it, as Simulink's).  It is
    ``scipy.signal.chirp(t, f0, target_time, f1, method="linear", phi=deg(phase) - 90)``
    (scipy's chirp is a cosine).  The defaults are Simulink's (0.1 Hz, 100 s, 1 Hz);
    ``amplitude``, ``phase`` and ``bias`` are additions (Simulink's has unit amplitude).
    The sweep is timed from ``t = 0`` also when a run starts later.

    Parameters
    ----------
    amplitude, bias : float or list of float
        Peak deviation and offset; a list gives a vector signal.
    f0 : float or list of float
        Frequency at ``t = 0`` in Hz.
    f1 : float or list of float
        Frequency at ``target_time`` in Hz.
    target_time : float
        Time in s at which the frequency reaches ``f1`` (> 0).
    phase : float or list of float
        Phase in rad added to ``phi``.
    """

    type_name = "source.chirp"
    output_ports = (Port("out", None, doc="linear chirp"),)
    params = (Param("amplitude", 1.0, kind="vector", doc="amplitude"),
              Param("f0", 0.1, unit="Hz", kind="vector", doc="frequency at t = 0"),
              Param("f1", 1.0, unit="Hz", kind="vector", doc="frequency at the target time"),
              Param("target_time", 100.0, unit="s", doc="time at which the frequency is f1"),
              Param("phase", 0.0, unit="rad", kind="vector", doc="phase added to the sweep's"),
              Param("bias", 0.0, kind="vector", doc="offset"))
    vector_params = ("amplitude", "f0", "f1", "phase", "bias")

    def validate(self, p):
        super().validate(p)
        if np.any(np.asarray(p.target_time) <= 0):
            raise self.error(f"target_time must be positive (s), got {p.target_time}")

    def prepare(self, p, batch):
        super().prepare(p, batch)
        # the sweep rate's half, once, in numpy: the C reads these bits
        p.rate = (row(p.f1) - row(p.f0)) / (2.0 * row(p.target_time))

    def outputs(self, t, x, u, p):
        phi = TWO_PI * (row(p.f0) * t + p.rate * (t * t)) + p.phase
        return (row(p.bias + p.amplitude * np.sin(phi)),)

    def native(self, p, batch):
        """C of :meth:`outputs` (libm's ``sin``; numpy's may differ by an ulp)."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self.out_widths["out"]
        A, F0, K, PH, BI = (f"P[{k * w} + i]" for k in range(5))
        body = (f"  for (int i = 0; i < {w}; ++i)\n"
                f"    y[0][i] = {BI} + {A} * sin({TWO_PI!r} * ({F0} * t + {K} * (t * t)) + {PH});")
        return NativeCode(body, "", param_rows(p.amplitude, p.f0, p.rate, p.phase, p.bias, width=w))


class _Breakpoints(Block):
    """Base of the signals interpolated linearly between ``(times, values)``.

    ``values`` is one list (one signal, 1 wide) or a list of rows, one per signal, all
    over the same ``times`` (as many signals side by side as rows).  A time given twice
    is a step: the second value holds from that time on.  Times are compared as
    :func:`simwire.blocks._batch.reached` does (a grid time on a breakpoint in exact
    arithmetic is at or past it).
    """

    output_ports = (Port("out", None, doc="interpolated signal(s), one per row of values"),)
    params = (Param("times", kind="vector", unit="s", doc="breakpoint times (non-decreasing)"),
              Param("values", kind="array",
                    doc="output at each breakpoint time: a list, or one list per signal"))

    def validate(self, p):
        self._check(p)

    def configure(self, in_widths):
        return {"out": self._signals(self.p)}

    def _signals(self, p) -> int:
        """How many signals ``values`` gives (its rows; 1 for a plain list)."""
        nv = member_shape(p, "values")
        if len(nv) not in (1, 2):
            raise self.error(f"values must be a list or a list of rows (one per signal), "
                             f"got an array of shape {nv}")
        return nv[0] if len(nv) == 2 else 1

    def _rows(self, p) -> np.ndarray:
        """``values`` as ``(1 or B, signals, breakpoints)``."""
        V = np.asarray(p.values, dtype=float)
        return V.reshape((V.shape[0] if "values" in p.batched else 1, self._signals(p), V.shape[-1]))

    def _check(self, p):
        m = self._signals(p)
        nt, nv = member_shape(p, "times"), member_shape(p, "values")
        if nt[0] != nv[-1]:
            each = " each row of" if len(nv) == 2 else ""
            raise self.error(f"times has {nt[0]} elements but{each} values has {nv[-1]}; "
                             f"give one value per time")
        if nt[0] < 2:
            raise self.error(f"times: give at least two breakpoints, got {nt[0]}")
        T = row(p.times)
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(p.values))):
            raise self.error("times and values must be finite")
        back = np.argwhere(np.diff(T, axis=1) < 0)
        if len(back):
            b, k = back[0]
            raise self.error(f"times must not decrease, but {T[b, k + 1]:.10g} s follows {T[b, k]:.10g} s")
        thrice = np.argwhere((T[:, 2:] == T[:, 1:-1]) & (T[:, 1:-1] == T[:, :-2]))
        if len(thrice):
            b, k = thrice[0]
            raise self.error(f"times lists {T[b, k]:.10g} s three times; a step repeats a time once")
        if self.out_widths.get("out") not in (None, m):
            raise self.error(f"batched values give {m} signals, but the output is "
                             f"{self.out_widths['out']} wide")

    def prepare(self, p, batch):
        self._check(p)
        T, V = row(p.times), self._rows(p)
        B, m, n = max(T.shape[0], V.shape[0]), V.shape[1], T.shape[1]
        T, V = np.broadcast_to(T, (B, n)), np.broadcast_to(V, (B, m, n))
        dT, dV = np.diff(T, axis=1), np.diff(V, axis=2)
        # S[:, j, k]: slope of signal j on segment k-1 .. k; 0 before the first and after
        # the last breakpoint (and across a step, never read: the count of times reached
        # never splits a pair)
        S = np.zeros((B, m, n + 1))
        np.divide(dV, dT[:, None, :], out=S[:, :, 1:n], where=dT[:, None, :] > 0)
        p.tab = (reach_time(T), np.ascontiguousarray(T), np.ascontiguousarray(V), S)

    def _at(self, s, p):
        """The signals at ``s`` (a float or a ``(B, 1)`` column) as ``(B, signals)``."""
        R, T, V, S = p.tab
        k = np.sum(R <= s, axis=1, keepdims=True)      # breakpoints reached
        i = np.maximum(k - 1, 0)
        d = s - np.take_along_axis(T, i, 1)
        return (np.take_along_axis(V, i[:, :, None], 2)[:, :, 0]
                + np.take_along_axis(S, k[:, :, None], 2)[:, :, 0] * np.maximum(d, 0.0))

    def _native(self, head):
        """``NativeCode`` of :meth:`_at` at ``s``, which C ``head`` defines from ``t``."""
        from simwire.native import NativeCode

        from ._native import param_rows
        R, T, V, S = self.p.tab
        B, m, n = V.shape
        if m == 1:
            out = f"  y[0][0] = P[{2 * n} + i] + P[{3 * n} + k] * (d < 0.0 ? 0.0 : d);"
        else:  # signal j's values at 2n + j n, its slopes at (2 + m) n + j (n + 1)
            out = (f"  for (int j = 0; j < {m}; ++j)\n"
                   f"    y[0][j] = P[{2 * n} + j * {n} + i] + P[{(2 + m) * n} + j * {n + 1} + k]"
                   " * (d < 0.0 ? 0.0 : d);")
        body = (head + "  long k = 0;\n"
                f"  for (int j = 0; j < {n}; ++j) k += P[j] <= s;\n"
                "  const long i = k > 0 ? k - 1 : 0;\n"
                f"  const double d = s - P[{n} + i];\n" + out)
        return NativeCode(body, "", param_rows(R, T, V.reshape(B, m * n), S.reshape(B, m * (n + 1))))


class PiecewiseLinear(_Breakpoints):
    """Signals through breakpoints (Simulink's Signal Builder, one group).

    Linear between ``(times[k], values[k])``; ``values[0]`` before the first time and
    the last value after the last.  A time listed twice is a step discontinuity: the
    first of its values is reached from the left, the second holds from that time on.
    ``values`` given as a list of rows makes several signals over the one time base
    ``times``, side by side: ``out[j]`` runs through ``(times[k], values[j][k])``, each
    row stepping where a time repeats (``values: [[0, 1, 1], [2, 0, 1]]`` is 2 wide).

    Parameters
    ----------
    times : list of float
        Breakpoint times in s, non-decreasing, none more than twice (at least two).
    values : list of float or list of list of float
        Output at each time (as many as ``times``), or one such list per signal; the
        output is as wide as the rows (1 for a plain list).
    """

    type_name = "source.piecewise_linear"

    def outputs(self, t, x, u, p):
        return (self._at(t, p),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the breakpoints reached counted, then one segment."""
        return self._native("  const double s = t;\n")


class RepeatingSequence(_Breakpoints):
    """A sequence repeated with the last time as period (Simulink's Repeating Sequence).

    Over one period the output is linear between ``(times[k], values[k])``; the period
    is ``times[-1]`` and ``times[0]`` must be 0.  A time listed twice is a step.  The
    period starts as :class:`simwire.blocks.sources.Pulse` finds its cycles: with a
    tolerance of 1e-12 relative to ``t``, so a grid time on a period boundary in exact
    arithmetic starts the new period (``values[0]``).

    ``values`` given as a list of rows makes one signal per row over the same ``times``
    (and period), side by side, as :class:`PiecewiseLinear`'s.

    Parameters
    ----------
    times : list of float
        Times in s within the period, from 0, non-decreasing (at least two; the last > 0).
    values : list of float or list of list of float
        Output at each time (as many as ``times``), or one such list per signal.
    """

    type_name = "source.repeating_sequence"
    params = (Param("times", [0.0, 1.0], kind="vector", unit="s", doc="times in the period, from 0; last = period"),
              Param("values", [0.0, 1.0], kind="array", doc="output at each time, or one list per signal"))

    def _check(self, p):
        super()._check(p)
        T = row(p.times)
        if np.any(T[:, 0] != 0):
            raise self.error(f"times must start at 0, got {T[:, 0].tolist()}")
        if np.any(T[:, -1] <= 0):
            raise self.error("times: the last time (the period) must be positive")

    def outputs(self, t, x, u, p):
        period = p.tab[1][:, -1:]
        tol = TIME_TOL * max(1.0, abs(t)) / period        # the time tolerance, in periods
        s = t - np.floor(t / period + tol) * period
        return (self._at(s, p),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the time in the period, then one segment."""
        n = p.tab[1].shape[1]
        head = (f"  const double period = P[{2 * n - 1}];\n"
                f"  const double tol = {TIME_TOL!r} * (fabs(t) > 1.0 ? fabs(t) : 1.0) / period;\n"
                "  const double s = t - floor(t / period + tol) * period;\n")
        return self._native(head)


class RandomNumber(BandLimitedNoise):
    """Seeded normal or uniform random numbers, held (Simulink's (Uniform) Random Number).

    Held over the sample time, reproducible and independent per batch member.

    ``distribution: normal`` gives ``mean + sqrt(variance) * z``, ``z`` standard normal;
    ``uniform`` gives ``minimum + (maximum - minimum) * v``, ``v`` uniform on [0, 1).
    Sample ``k`` (the one held from ``offset + k sample_time``) of member ``b`` is row
    ``k mod 4096`` of ``np.random.default_rng(np.random.SeedSequence(entropy=seed,
    spawn_key=(b, k // 4096)))``'s ``standard_normal((4096, width))`` (normal) or
    ``random((4096, width))`` (uniform); ``b`` is 0 with ``per_member: false`` or a
    batched ``seed`` (member ``b`` then draws from ``seed[b]``), as ``source.noise``.

    Parameters
    ----------
    sample_time : float
        Time in s between samples (a multiple of the diagram's step).
    distribution : {'normal', 'uniform'}
    mean, variance : float or list of float
        Of the normal numbers (variance >= 0).
    minimum, maximum : float or list of float
        Bounds of the uniform numbers (maximum > minimum).
    seed : int
        Non-negative seed.
    """

    type_name = "source.random"
    params = (Param("sample_time", unit="s", kind="time", doc="time between samples"),
              DiscreteBlock.params[1],
              Param("distribution", "normal", kind="choice", choices=("normal", "uniform"),
                    doc="normal (mean, variance) or uniform (minimum, maximum)"),
              Param("mean", 0.0, kind="vector", doc="mean of the normal numbers"),
              Param("variance", 1.0, kind="vector", doc="variance of the normal numbers"),
              Param("minimum", -1.0, kind="vector", doc="lower bound of the uniform numbers"),
              Param("maximum", 1.0, kind="vector", doc="upper bound of the uniform numbers"),
              Param("seed", 0, doc="non-negative integer seed"),
              Param("per_member", True, kind="bool", doc="an independent stream for every batch member"))

    def validate(self, p):  # no cutoff here: the sample time is given
        if not float(p.sample_time) > 0:
            raise self.error("sample_time must be positive")
        self._check(p)

    def _width_params(self, p):
        return ("mean", "variance") if p.distribution == "normal" else ("minimum", "maximum")

    def _check_distribution(self, p):
        if p.distribution == "normal" and np.any(np.asarray(p.variance) < 0):
            raise self.error(f"variance must not be negative, got {p.variance}")
        if p.distribution == "uniform" and np.any(row(p.maximum) <= row(p.minimum)):
            raise self.error(f"maximum must exceed minimum, got minimum {p.minimum} and maximum {p.maximum}")

    def _offset_scale(self, p):
        if p.distribution == "normal":
            return row(p.mean), np.sqrt(row(p.variance))
        return row(p.minimum), row(p.maximum) - row(p.minimum)

    def _draw(self, rng, shape):
        return rng.standard_normal(shape) if self.p.distribution == "normal" else rng.random(shape)


class Terminator(Block):
    """Ends an unused signal (Simulink's Terminator): any input, ignored.

    Wire an output nothing else reads here and its block no longer draws the compiler's
    "drives nothing" warning.
    """

    type_name = "sink.terminator"
    # optional: left open it draws the compiler's "no input connected" warning, as
    # Simulink's unconnected-input diagnostic, not an error
    inputs = (Port("in", None, doc="any signal (ignored)", optional=True),)
    feedthrough = False

    def outputs(self, t, x, u, p):
        return ()

    def native(self, p, batch):
        """No C to run: an empty body."""
        from simwire.native import NativeCode
        return NativeCode("", "")

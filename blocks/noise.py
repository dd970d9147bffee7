"""Random disturbances: band-limited white noise, reproducible and batch-aware.

(Step, pulse and constant disturbance torques are ``source.step``, ``source.pulse`` and
``source.constant``.)
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from simwire.block import DiscreteBlock, Param, Port, State

from ._batch import common_length, row

#: samples drawn at a time per member (and kept: one chunk per member)
CHUNK = 4096


class BandLimitedNoise(DiscreteBlock):
    """Band-limited white noise (as Simulink's): seeded, independent per batch member.

    A new normal sample every ``sample_time``, held in between, with variance
    ``power / sample_time``: ``power`` is the height of the (two-sided) power spectral
    density the held sequence approximates up to ``1/(2 sample_time)`` Hz.  Give
    ``sample_time``, or ``cutoff`` (Hz) for ``sample_time = 1/(2 cutoff)``.  As for any
    discrete block, the sample time must be a multiple of the diagram's step; pick it
    well below the fastest time constant the noise should excite.

    Reproducible: sample ``k`` of member ``b`` depends only on the seed, ``b`` (with
    ``per_member``) and ``k``, never on the batch size or on the order of the draws.
    With ``per_member: true`` (default) each member of a batch gets its own stream
    (member 0's is that of an unbatched run); ``false`` gives every member the same
    sequence (common random numbers, to compare controllers on one noise).  A batched
    ``seed`` gives member ``b`` the stream of an unbatched run with seed ``seed[b]``.

    Parameters
    ----------
    power : float or list of float
        Noise power (signal unit^2 * s), per element; the output width is the common
        length of ``power`` and ``mean``.
    mean : float or list of float
        Offset added to the noise.
    seed : int
        Non-negative seed.
    """

    type_name = "source.noise"
    output_ports = (Port("out", None, doc="held noise samples"),)
    params = (Param("sample_time", None, unit="s", kind="time", doc="time between samples"),
              DiscreteBlock.params[1],
              Param("power", 1.0, kind="vector", doc="noise power (PSD height); variance = power/sample_time"),
              Param("mean", 0.0, kind="vector", doc="offset"),
              Param("cutoff", None, unit="Hz", doc="band limit: sample_time = 1/(2 cutoff)"),
              Param("seed", 0, doc="non-negative integer seed"),
              Param("per_member", True, kind="bool", doc="an independent stream for every batch member"))
    states = (State("k", 1, doc="index of the sample being held"),)
    feedthrough = False

    def validate(self, p):
        if p.cutoff is not None:
            if not p.cutoff > 0:
                raise self.error(f"cutoff must be positive (Hz), got {p.cutoff}")
            derived = 1 / (2 * Fraction(repr(float(p.cutoff))))
            # (validated again per batch member, with the derived value already set)
            if p.sample_time is not None and p.sample_time != derived:
                raise self.error(f"{self.type_name}: give sample_time or cutoff (one of them)")
            p.sample_time = derived
        if p.sample_time is None:
            raise self.error(f"{self.type_name}: give sample_time or cutoff (one of them)")
        if not float(p.sample_time) > 0:
            raise self.error("sample_time must be positive")
        self._check(p)

    def _check(self, p):
        seeds = np.asarray(p.seed, dtype=float).reshape(-1)
        if np.any(seeds < 0) or np.any(seeds != np.round(seeds)):
            raise self.error(f"seed must be a non-negative whole number, got {p.seed}")
        self._check_distribution(p)
        common_length(self, p, self._width_params(p))

    def _width_params(self, p):
        """The parameters whose common length is the output width."""
        return ("power", "mean")

    def _check_distribution(self, p):
        if np.any(np.asarray(p.power) < 0):
            raise self.error(f"power must not be negative, got {p.power}")

    def configure(self, in_widths):
        return {"out": common_length(self, self.p, self._width_params(self.p))}

    def prepare(self, p, batch):
        self._check(p)
        w = self.out_widths.get("out", 1)
        seeds = np.asarray(p.seed, dtype=float).reshape(-1).astype(int)
        if "seed" in p.batched:
            p.streams = [(int(s), 0) for s in seeds]
        else:
            p.streams = [(int(seeds[0]), b if p.per_member else 0) for b in range(batch)]
        offset, scale = self._offset_scale(p)
        p.scale = np.broadcast_to(scale, (scale.shape[0], w))
        p.offset_row = np.broadcast_to(offset, (offset.shape[0], w))
        self._chunks = {}
        self._width = w

    def _offset_scale(self, p):
        """``(offset, scale)`` rows of the output ``offset + scale * z``."""
        return row(p.mean), row(np.sqrt(np.asarray(p.power, dtype=float) / float(p.sample_time)))

    def _draw(self, rng, shape):
        """One chunk of the numbers ``z`` (standard normal)."""
        return rng.standard_normal(shape)

    def _sample(self, stream, k):
        c, r = divmod(k, CHUNK)
        held = self._chunks.get(stream)
        if held is None or held[0] != c:
            seq = np.random.SeedSequence(entropy=stream[0], spawn_key=(stream[1], c))
            held = (c, self._draw(np.random.default_rng(seq), (CHUNK, self._width)))
            self._chunks[stream] = held
        return held[1][r]

    def samples(self, p, j0: int, j1: int) -> np.ndarray:
        """Samples ``j0 .. j1 - 1`` of every member: ``(members, j1 - j0, width)``, the
        numbers :meth:`outputs` gives (the same chunks of the same streams)."""
        out = np.empty((len(p.streams), j1 - j0, self._width))
        for b, stream in enumerate(p.streams):
            j = j0
            while j < j1:
                r = j % CHUNK
                self._sample(stream, j)  # draws (and keeps) chunk c
                n = min(CHUNK - r, j1 - j)
                out[b, j - j0:j - j0 + n] = self._chunks[stream][1][r:r + n]
                j += n
        return out

    def native(self, p, batch):
        """C of :meth:`outputs`, the normal numbers drawn here (a ``feed``): each chunk
        of steps gets the samples its hits hold, ``F = [first index, samples...]``."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self._width

        def feed(n0, n1):
            z = self.samples(p, n0, n1 + 1)  # the state is n0 .. n1 in this chunk
            return np.concatenate([np.full((z.shape[0], 1), float(n0)), z.reshape(z.shape[0], -1)], axis=1)

        out = ("  const long j = (long)x[0] - (long)F[0];\n"
               f"  for (int i = 0; i < {w}; ++i) y[0][i] = P[i] + P[{w} + i] * F[1 + j * {w} + i];")
        return NativeCode(out, params=param_rows(p.offset_row, p.scale), update="  xn[0] = x[0] + 1.0;",
                          feed=feed)

    def initial_state(self, p, batch):
        return np.zeros((1, 1))

    def outputs(self, t, x, u, p):
        k = int(x[0, 0])
        z = np.array([self._sample(s, k) for s in p.streams])
        return [p.offset_row + p.scale * z]

    def update(self, t, x, u, p):
        return x + 1.0

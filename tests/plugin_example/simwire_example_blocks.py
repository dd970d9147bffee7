"""An example third-party block library: what README.md's "Writing a block" walks through.

Installed, a package registers this module in the ``simwire.blocks`` entry-point group
(``pyproject.toml``: ``[project.entry-points."simwire.blocks"] example = "simwire_example_blocks"``);
simwire imports it when it looks for block types, which registers the classes below.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, Param, Port, State


class LeakyIntegrator(Block):
    """Leaky integrator: ``x' = u - x / tau``, ``y = gain * x``.

    A step ``u = 1`` from ``x(0) = 0`` gives ``y(t) = gain tau (1 - exp(-t / tau))``.
    """

    type_name = "example.leaky_integrator"
    kind = "continuous"
    inputs = (Port("in", 1, doc="u"),)
    output_ports = (Port("out", 1, doc="gain x"),)
    params = (Param("tau", 1.0, unit="s", doc="time constant (> 0)"),
              Param("gain", 1.0, doc="output gain"))
    states = (State("x", 1, doc="the leaky integral"),)
    feedthrough = False

    def validate(self, p):
        if np.any(np.asarray(p.tau) <= 0):
            raise self.error(f"tau must be positive, got {p.tau}")

    def initial_state(self, p, batch):
        return np.zeros((1, 1))

    def outputs(self, t, x, u, p):
        return [np.asarray(p.gain).reshape(-1, 1) * x]

    def derivatives(self, t, x, u, p):
        return np.asarray(u[0], dtype=float) - x / np.asarray(p.tau).reshape(-1, 1)

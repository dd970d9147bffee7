"""Run time of a Python-backed exported FMU: simwire's own master, stepped from outside.

The FMU's resources hold a copy of the simwire sources, ``unit.yaml`` (the exported
blocks as a standalone diagram, one :class:`ExternalInput` block per FMU input) and
``unit.json`` (the FMU variables and where each one lives).  :class:`UnitRunner` compiles
``unit.yaml`` and steps it through the master's stepping API (:meth:`Model.start`,
:meth:`Model.refresh`, :meth:`Model.advance`: the run loop's own pieces), so the FMU
computes exactly what the native master computes for these blocks with inputs held over
each communication step:

- reading outputs at ``t_k`` gives the master's output pass for instant ``k`` (discrete
  blocks on their hits, outputs held otherwise), computed again after an input or a
  parameter is set, so outputs with direct feedthrough see the inputs just set;
- ``doStep(t, H)`` runs ``H / h`` master steps of the diagram step ``h``: discrete
  updates, one solver step (RK4 by default) of the continuous states, the output pass at
  the next instant, with the FMU inputs constant (zero-order hold).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from simwire.block import Block, Param, Port
from simwire.errors import SimwireError


class ExternalInput(Block):
    """Internal: one input of an exported FMU, set by the FMU between steps."""

    type_name = "fmu.export_input"
    output_ports = (Port("out", "width", doc="the FMU input's current value"),)
    params = (Param("width", 1, kind="int", doc="number of scalar FMU inputs"),)
    feedthrough = False

    def prepare(self, p, batch):
        if not hasattr(p, "value"):
            p.value = np.zeros((1, p.width))

    def outputs(self, t, x, u, p):
        # a copy: a block holding its input (a zero-order hold) must not see later changes
        return [p.value.copy()]

    def native(self, p, batch):
        """C of :meth:`outputs`: the value is a parameter row, which whoever steps the
        loop (an exported C FMU) writes between steps."""
        from simwire.native import NativeCode
        from simwire.blocks._native import param_rows
        w = int(p.width)
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = P[i];", params=param_rows(p.value, width=w))


class UnitRunner:
    """The exported blocks of one FMU instance.

    Parameters
    ----------
    folder : str or Path
        The FMU's resources folder (holding ``unit.yaml`` and ``unit.json``).
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.spec = json.loads((self.folder / "unit.json").read_text())
        self.vars = self.spec["variables"]
        self.start = {v["name"]: v.get("start", 0.0) for v in self.vars}
        self.values = dict(self.start)
        self.h = float(self.spec["h"])
        self.t0 = float(self.spec["t0"])
        self.inputs = {}
        self._build()

    # ------------------------------------------------------------------ set-up
    def _overrides(self):
        """``block.param`` overrides for the parameters set away from their start values."""
        changed = {}
        for v in self.vars:
            if v["causality"] == "parameter" and self.values[v["name"]] != self.start[v["name"]]:
                changed.setdefault((v["block"], v["param"]), True)
        out = {}
        for (block, param) in changed:
            elements = [v for v in self.vars if v.get("block") == block and v.get("param") == param]
            shape = tuple(elements[0]["shape"])
            arr = np.zeros(shape)
            for v in elements:
                arr[tuple(v["index"])] = self.values[v["name"]]
            out[f"{block}.{param}"] = float(arr) if shape == () else arr.tolist()
        return out

    def _build(self):
        from simwire.compiler import compile as compile_model
        from simwire.diagram import load_diagram
        diagram = load_diagram(self.folder / "unit.yaml", overrides=self._overrides())
        self.model = m = compile_model(diagram, fuse=False, warn=False)  # its ports are the FMU's
        self.state = m.start()
        self.dirty = True  # the inputs below are not in the outputs start() computed
        self.holders = {name: m.blocks[block].p.value for name, block in self.spec["inputs"].items()}
        for v in self.vars:
            if v["causality"] == "input":
                self.holders[v["port"]][0, v["element"]] = self.values[v["name"]]

    def initialize(self):
        """Apply parameters set before initialization (rebuilds when any was changed)."""
        if self._overrides():
            self._build()

    # ------------------------------------------------------------------ variables
    def get(self, vr: int) -> float:
        v = self.vars[vr]
        if v["causality"] != "output":
            return float(self.values[v["name"]])
        self._refresh()
        slot = self.model.slots[(v["block"], v["port"])]
        value = np.asarray(self.state.signals[slot])
        return float(value[0, v["element"] if value.shape[1] > 1 else 0])

    def _refresh(self):
        """The outputs at the current step, again if an input or parameter changed."""
        if self.dirty:
            self.model.refresh(self.state)
            self.dirty = False

    def set(self, vr: int, value: float) -> None:
        v = self.vars[vr]
        self.values[v["name"]] = float(value)
        self.dirty = True
        if v["causality"] == "input":
            self.holders[v["port"]][0, v["element"]] = float(value)
        elif v["causality"] == "parameter" and v["variability"] == "tunable":
            self._tune(v, float(value))

    def _tune(self, v, value):
        """A tunable parameter changed: update the block's value and prepare it again."""
        blk = self.model.blocks[v["block"]]
        current = getattr(blk.p, v["param"])
        if np.ndim(current) == 0:
            setattr(blk.p, v["param"], value)
        else:
            arr = np.array(current, dtype=float)
            arr[tuple(v["index"])] = value
            setattr(blk.p, v["param"], arr)
        blk.validate(blk.p)
        blk.prepare(blk.p, 1)

    # ------------------------------------------------------------------ stepping
    def do_step(self, t: float, step: float) -> None:
        """Advance from ``t`` to ``t + step`` (a whole number of diagram steps)."""
        n = round(step / self.h)
        if n < 1 or abs(n * self.h - step) > 1e-9 * max(step, self.h):
            raise SimwireError(f"communication step {step:g} s is not a whole multiple of the "
                               f"exported diagram's step {self.h:g} s")
        k = round((t - self.t0) / self.h)
        state = self.state
        if k != state.k:
            raise SimwireError(f"doStep at t = {t:g} s, but the FMU is at t = "
                               f"{self.t0 + state.k * self.h:g} s")
        self._refresh()  # the step starts from the outputs of the inputs set since
        self.model.advance(state, n, nonfinite="keep")
        if self.model.nx and not np.all(np.isfinite(state.X)):
            raise SimwireError(f"a state became non-finite before t = {self.t0 + state.k * self.h:g} s")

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
- ``doStep(t, H)`` runs the master steps of the diagram step ``h`` that fit: discrete
  updates, one solver step (RK4 by default) of the continuous states, the output pass at
  the next instant, with the FMU inputs constant (zero-order hold).

The grid is ``t0 + k*h`` with ``t0`` the experiment's start time (``fmi2SetupExperiment``;
the diagram's own start when none is given).  A communication point ``t_k + r`` off the
grid is reached with a partial step of the continuous states (:meth:`Model.advance_partial`:
discrete states and outputs held; the outputs read there are that step's), and the
grid point ``k`` it left is kept (:meth:`ModelState.copy`, with the variables' values).
The next ``doStep`` first completes that grid interval, so the discrete timing never
drifts: with the inputs and parameters unchanged bit for bit since ``t_k`` (FMI holds
them over each communication step, so they were the same all along), by one whole step
from the kept grid point (:meth:`Model.advance`), so every grid point is exactly where a
run on the grid is; with an input changed at the point off the grid (it holds from
there), by a partial step ``h - r``.  Points within ``1e-9 max(h, step)`` of a grid
point count as on it.

The FMU state (``fmi2GetFMUstate`` / ``fmi2SetFMUstate``, serialized too) is the
model's snapshot (:meth:`ModelState.copy`) with the variables' values, and the kept grid
point if any: setting it back reproduces the outputs bit for bit, and the run from there.
"""

from __future__ import annotations

import io
import json
import struct
import zipfile
from math import floor, isfinite
from pathlib import Path

import numpy as np

from simwire.block import Block, Param, Port
from simwire.errors import SimwireError


class ExternalInput(Block):
    """Internal: one input of an exported FMU, set by the FMU between steps."""

    type_name = "fmu.export_input"
    internal = True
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


#: first bytes of a serialized FMU state (:func:`state_to_bytes`), with its format version
STATE_MAGIC = b"simwire-fmu-state/1\n"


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
        self.t0 = self.t0_unit = float(self.spec["t0"])  # t0: the experiment's, once set up
        self.inputs = {}
        #: the grid point k a partial step left, while off the grid: (ModelState copy,
        #: the variables' values then); None: none kept (see _step_to)
        self.grid = None
        self._build()

    # ------------------------------------------------------------------ set-up
    def _overrides(self):
        """``block.param`` overrides for the parameters set away from their start values,
        and the start time when the experiment moved it."""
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
        if self.t0 != self.t0_unit:
            # repr: the shortest decimal of the float, which the loader reads back exactly;
            # the stop only has to be >= start (the stepping API ignores it)
            out["time.start"] = out["time.stop"] = repr(self.t0)
        return out

    def _build(self):
        from simwire.compiler import compile as compile_model
        from simwire.diagram import load_diagram
        diagram = load_diagram(self.folder / "unit.yaml", overrides=self._overrides())
        from .export_c import output_slot
        # its ports are the FMU's: its linear blocks fused only where its solver needs it
        self.model = m = compile_model(diagram, warn=False)
        self.out_slots = {vr: output_slot(m, v["block"], v["port"]) for vr, v in enumerate(self.vars)
                          if v["causality"] == "output"}
        with np.errstate(all="ignore"):  # the inputs are still zero: 1/u would warn
            self.state = m.start()
        self.grid = None
        self.dirty = True  # the inputs below are not in the outputs start() computed
        self.holders = {name: m.blocks[block].p.value for name, block in self.spec["inputs"].items()}
        self._apply_inputs()

    def _apply_inputs(self):
        for v in self.vars:
            if v["causality"] == "input":
                self.holders[v["port"]][0, v["element"]] = self.values[v["name"]]

    def setup(self, start_time: float) -> None:
        """``fmi2SetupExperiment``: the internal grid starts at ``start_time``.

        Raises
        ------
        SimwireError
            ``start_time`` is not a finite number.
        """
        start = float(start_time)
        if not isfinite(start):
            raise SimwireError(f"start time {start!r} s is not a finite number")
        if start != self.t0:
            self.t0 = start
            self._build()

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
        value = np.asarray(self.state.signals[self.out_slots[vr]])
        return float(value[0, v["element"] if value.shape[1] > 1 else 0])

    @property
    def time(self) -> float:
        """Where the FMU is: a grid time ``t0 + k*h`` or, after an off-grid communication
        point, that point."""
        return self.state.t

    def _on_grid(self) -> bool:
        m, state = self.model, self.state
        return state.t == m.t0 + state.k * float(m.h)

    def _refresh(self):
        """The outputs at the current time, again if an input or parameter changed."""
        if self.dirty:
            with np.errstate(all="ignore"):  # a NaN output is the master's to judge
                if self._on_grid():
                    self.model.refresh(self.state)
                else:  # off the grid: discrete outputs stay held until the next grid point
                    self.model.advance_partial(self.state, 0.0)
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
        """Advance from ``t`` to ``t + step``, any ``step > 0``.

        Whole master steps on the grid ``t0 + k*h``; an end point off the grid is
        reached with a partial step of the continuous states, and a start point off
        the grid first completes its grid interval (:meth:`Model.advance_partial`).
        End points within ``1e-9 max(h, step)`` (and rounding) of a grid point are that
        grid point.  On failure the FMU is back where it was before the call.

        Raises
        ------
        SimwireError
            ``t`` is not the FMU's time, ``step`` is not a positive time, or a block
            failed (:class:`BlockRuntimeError`, naming the block and the time).
        """
        t, step = float(t), float(step)
        if not (isfinite(step) and step > 0 and isfinite(t + step)):
            raise SimwireError(f"communication step {step!r} s: expected a positive time")
        tol = self._tolerance(t + step, step)
        if not abs(t - self.state.t) <= tol:
            raise SimwireError(f"doStep at t = {t!r} s, but the FMU is at t = {self.state.t!r} s")
        self._refresh()  # the step starts from the outputs of the inputs set since
        backup = None if self.model.cosim else self.state.copy()
        grid = self.grid  # replaced, never changed in place
        if grid is not None and not self._on_grid() and not self._same_as_kept():
            self.grid = None  # an input changed off the grid: step k is split there
        try:
            self._step_to(t + step, tol)
        except BaseException:
            if backup is not None:  # a failed step leaves nothing half done
                self.state, self.grid = backup, grid
            raise

    def _same_as_kept(self) -> bool:
        """The inputs and parameters bit for bit as at the kept grid point."""
        if self.grid is None:
            return False
        kept = self.grid[1]
        return all(_bits(kept[n]) == _bits(v) for n, v in self.values.items())

    def _tolerance(self, end, step):
        """How near a time counts as a grid point or as the FMU's time: ``1e-9`` of the
        larger of ``h`` and the step, and the rounding of times near ``end`` (the C back
        end's rule, so both agree on which points are on the grid)."""
        return 1e-9 * max(self.h, step) + 16.0 * np.finfo(float).eps * (abs(end) + abs(self.t0))

    def _step_to(self, end, tol):
        """Whole grid steps and partial steps from the FMU's time to ``end``."""
        m, state = self.model, self.state
        h, t0 = float(m.h), m.t0
        k_end = round((end - t0) / h)
        if abs(t0 + k_end * h - end) > tol:
            k_end = None  # off the grid
        while True:
            k = state.k
            if self._on_grid():  # on the grid point k
                if k_end is not None and k >= k_end:
                    return
                whole = (k_end if k_end is not None else floor((end - t0) / h)) - k
                if whole > 0:
                    # pythonfmu cannot report fmi2Terminated: a Python FMU steps on past sink.stop
                    m.advance(state, whole, stops="ignore")
                    continue
                if not m.cosim:  # (a model with units has no partial steps: it refuses)
                    self.grid = (state.copy(), dict(self.values))  # before the step's passes
                m.advance_partial(state, end - state.t)  # short of the next grid point
                return
            t_next = t0 + (k + 1) * h  # off the grid: finish this interval first
            if (k_end is not None and k_end > k) or (k_end is None and end > t_next):
                if self._same_as_kept():  # as on the grid: one whole step from t_k
                    state = self.state = self.grid[0].copy()
                    self.grid = None
                    m.advance(state, 1, stops="ignore")
                else:  # an input changed at the point off the grid: the rest of step k
                    self.grid = None
                    m.advance_partial(state, t_next - state.t)
                continue
            m.advance_partial(state, end - state.t)
            return

    # ------------------------------------------------------------------ FMU state
    def get_state(self) -> dict:
        """``fmi2GetFMUstate``: a snapshot of the model (:meth:`ModelState.copy`) and of
        every variable's value, independent of this instance's later steps."""
        grid = None if self.grid is None else {"state": self.grid[0].copy(), "values": dict(self.grid[1])}
        return {"model": self.spec["model"], "t0": self.t0, "values": dict(self.values),
                "state": self.state.copy(), "grid": grid}

    def set_state(self, snap: dict) -> None:
        """``fmi2SetFMUstate``: go back (or on) to ``snap`` (from :meth:`get_state` or
        :func:`state_from_bytes`); ``snap`` stays usable for another set.

        Raises
        ------
        SimwireError
            ``snap`` is the state of another FMU or does not fit this one's model.
        """
        if snap.get("model") != self.spec["model"]:
            raise SimwireError(f"an FMU state of '{snap.get('model')}' cannot be set on "
                               f"'{self.spec['model']}'")
        values, old = dict(snap["values"]), self.values
        if set(values) != set(old):
            raise SimwireError("the FMU state's variables are not this FMU's")
        grid = snap.get("grid")  # absent in a state of an FMU before the kept grid point
        self._check_fits(snap["state"])  # before anything changes
        if grid is not None:
            self._check_fits(grid["state"])
            if set(grid["values"]) != set(old):
                raise SimwireError("the FMU state's variables are not this FMU's")
        fixed = any(values[v["name"]] != old[v["name"]] for v in self.vars
                    if v["causality"] == "parameter" and v["variability"] != "tunable")
        self.values = values
        if fixed or float(snap["t0"]) != self.t0:
            self.t0 = float(snap["t0"])
            self._build()  # applies parameters and inputs
        else:
            for v in self.vars:
                if (v["causality"] == "parameter" and v["variability"] == "tunable"
                        and values[v["name"]] != old[v["name"]]):
                    self._tune(v, values[v["name"]])
            self._apply_inputs()
        self.state = self._adopt(snap["state"])
        self.grid = None if grid is None else (self._adopt(grid["state"]), dict(grid["values"]))
        self.dirty = True  # recomputing the outputs at the state is exact (same inputs)

    def _check_fits(self, st):
        """Refuse a (deserialized) model state whose arrays are not this model's."""
        now = self.state
        X, XD, signals = np.asarray(st.X), list(st.XD), list(st.signals)
        if (X.shape != now.X.shape or len(XD) != len(now.XD) or len(signals) != len(now.signals)
                or any(np.shape(a) != b.shape for a, b in zip(XD, now.XD))
                or any(np.shape(a)[1:] != b.shape[1:] for a, b in zip(signals, now.signals))):
            raise SimwireError("the FMU state does not fit this FMU's model (another version?)")

    def _adopt(self, st):
        """A copy of ``st`` (a ModelState or a deserialized one) as a state of this model."""
        if getattr(st, "model", None) is self.model:
            return st.copy()
        with np.errstate(all="ignore"):
            state = self.model.start()  # the frame filled below
        state.k, state.t = int(st.k), float(st.t)
        state.X = np.array(st.X, float)
        state.XD = [np.array(a, float) for a in st.XD]
        state.signals = [np.array(a, float) for a in st.signals]
        return state


class _Detached:
    """A deserialized model state: where :class:`ModelState` keeps it, without a model."""

    def __init__(self, k, t, X, XD, signals):
        self.k, self.t, self.X, self.XD, self.signals = k, t, X, XD, signals


def state_to_bytes(snap: dict) -> bytes:
    """``fmi2SerializeFMUstate``: ``snap`` (:meth:`UnitRunner.get_state`) as bytes.

    :data:`STATE_MAGIC`, then an ``.npz`` archive (no pickles) of the states and signals
    with a JSON header: step, time, start time and variable values (floats in JSON
    round-trip exactly).
    """
    st, grid = snap["state"], snap.get("grid")
    meta = {"model": snap["model"], "t0": float(snap["t0"]), "values": snap["values"],
            "k": int(st.k), "t": float(st.t), "nxd": len(st.XD), "nsig": len(st.signals)}
    arrays = _state_arrays(st, "")
    if grid is not None:  # the kept grid point: its step, time and values, arrays g*
        g = grid["state"]
        meta["grid"] = {"k": int(g.k), "t": float(g.t), "values": grid["values"]}
        arrays.update(_state_arrays(g, "g"))
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
    return STATE_MAGIC + buf.getvalue()


def state_from_bytes(data: bytes) -> dict:
    """``fmi2DeSerializeFMUstate``: the snapshot :func:`state_to_bytes` wrote, to pass to
    :meth:`UnitRunner.set_state`.

    Raises
    ------
    SimwireError
        ``data`` is not a serialized simwire FMU state (of this format version).
    """
    data = bytes(data)
    if not data.startswith(STATE_MAGIC):
        raise SimwireError("not a serialized simwire FMU state (or of another format version)")
    try:
        with np.load(io.BytesIO(data[len(STATE_MAGIC):]), allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            st = _detached(z, meta, meta, "")
            g = meta.get("grid")
            grid = None if g is None else {"state": _detached(z, meta, g, "g"), "values": g["values"]}
    except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise SimwireError(f"a damaged serialized FMU state: {exc}") from exc
    return {"model": meta["model"], "t0": meta["t0"], "values": meta["values"], "state": st, "grid": grid}


def _state_arrays(st, prefix):
    """The arrays of a model state for :func:`state_to_bytes`, names prefixed."""
    arrays = {f"{prefix}X": np.asarray(st.X, float)}
    arrays.update({f"{prefix}xd{i}": np.asarray(a, float) for i, a in enumerate(st.XD)})
    arrays.update({f"{prefix}sig{i}": np.asarray(a, float) for i, a in enumerate(st.signals)})
    return arrays


def _detached(z, meta, where, prefix):
    """The model state ``prefix`` of a loaded archive ``z``: step and time from ``where``,
    the array counts from ``meta`` (a kept grid point has the state's shapes)."""
    return _Detached(where["k"], where["t"], z[f"{prefix}X"], [z[f"{prefix}xd{i}"] for i in range(meta["nxd"])],
                     [z[f"{prefix}sig{i}"] for i in range(meta["nsig"])])


def _bits(value) -> bytes:
    """A float's bytes: values compared bit for bit (-0.0 is not 0.0, a NaN is itself)."""
    return struct.pack("<d", float(value))

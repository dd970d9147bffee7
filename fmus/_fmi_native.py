"""The C of an FMU block's exchange, for the native engine.

The generated loop calls the FMU's own get/set functions and ``doStep`` through the
addresses fmpy loaded, in the order :class:`~simwire.fmus._fmi_exchange.Exchange` makes
the calls: the early inputs and every output at a communication point, the late inputs
and ``doStep`` after the discrete updates.  Values are converted as the exchange converts
them (integers rounded with ``rint``, booleans ``value != 0``, outputs to double).  A
status above warning stops the member; the run then raises the error of the exchange's
own choke point (:meth:`Exchange.native_error`), naming FMU, function and time.

A unit's row of addresses (:meth:`Exchange.native_table`) is ``[doStep, instance]``
followed by ``[function, value references]`` of every group of :func:`groups`, early
inputs first, then late inputs, then outputs, then ``[state, ExitInitializationMode]``
and for FMI 2.0 ``[fmi2GetBooleanStatus, fmi2GetRealStatus]``.  ``state`` is the unit's
float64 row (:attr:`simwire.fmus._fmi_units.Unit.state`) that C and Python both keep:
initialization left, a termination request (when, where the FMU got to), an integer input
out of range (its value and position).

As in Python: initialization mode is left at the first communication point after the
early inputs were set when there are no late inputs, else in the first update after the
late inputs were set, just before the first ``doStep``; a ``doStep`` asking to end the simulation is noted in ``state`` and
the next update returns the code of :data:`TERMINATE` before stepping (the outputs of
that point recorded); an integer input whose rounded value is outside its type returns
:data:`RANGE` instead of being wrapped.
"""

from __future__ import annotations

import numpy as np

# the columns of the unit's state row (not the failure status TERMINATE below)
from ._fmi_units import (BAD_INPUT as _BAD_INPUT, BAD_VALUE as _BAD_VALUE, INITIALIZED as _INITIALIZED,
                         REACHED as _REACHED, STEP_FROM as _STEP_FROM, TERMINATE as _TERMINATE,
                         integer_range, make_groups)

#: a body's failure code is ``16 * (call + 1) + status``; status 15: the FMU asked (in its
#: last step) to end the simulation, 14: an integer input out of its type's range
TERMINATE = 15
RANGE = 14
#: C ranges of the integer types: lowest value, one past the highest (exact doubles)
_RANGE_C = {np.dtype(t): integer_range(t)
            for t in (np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32, np.int64, np.uint64)}

#: C type of each buffer dtype (FMI 2 Boolean is an int)
_CTYPE = {np.dtype(np.float64): "double", np.dtype(np.float32): "float", np.dtype(np.int8): "int8_t",
          np.dtype(np.uint8): "uint8_t", np.dtype(np.int16): "int16_t", np.dtype(np.uint16): "uint16_t",
          np.dtype(np.int32): "int32_t", np.dtype(np.uint32): "uint32_t", np.dtype(np.int64): "int64_t",
          np.dtype(np.uint64): "uint64_t", np.dtype(np.bool_): "bool"}

SUPPORT = """#include <stddef.h>
#include <stdint.h>
#include <stdbool.h>
typedef int (*simwire_fmi2_do_step)(void *, double, double, int);
typedef int (*simwire_fmi3_do_step)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*simwire_fmi_exit_init)(void *);
typedef int (*simwire_fmi2_boolean_status)(void *, int, int *);
typedef int (*simwire_fmi2_real_status)(void *, int, double *);
#define SIMWIRE_UNIT(U) ((void *)(uintptr_t)(U)[1])
"""


def groups(plan, variables) -> list:
    """``[(role, group, members)]``: the value groups of ``plan`` in call order, ``role``
    ``"early"``, ``"late"`` or ``"out"``, ``members`` ``[(position, slice)]`` (position in
    ``u`` for inputs, the output index for outputs; slice: where in the group's values)."""
    out = []
    for role, entries in (("early", plan.early), ("late", plan.late),
                          ("out", [(j, n, w) for j, (n, w) in enumerate(plan.outputs)])):
        found, placed = make_groups(plan.version, [variables[n] for _i, n, _w in entries],
                                    [w for _i, _n, w in entries])
        for group in found:
            members = [(entry[0], sl) for entry, (g, sl) in zip(entries, placed) if g is group]
            out.append((role, group, members))
    return out


def unit_width(layout, version: int = 3) -> int:
    """Entries of a unit's row of addresses (see the module's description)."""
    return 2 + 2 * len(layout) + 2 + (2 if version == 2 else 0)


def _convert(group, value):
    """C of a double input as the group's type (the exchange's ``_CONVERT``)."""
    if group.kind == "Boolean":
        return f"({value} != 0)"
    if group.kind in ("Real", "Float64", "Float32"):
        return value
    return f"rint({value})"


def _call(version, group, index, direction, buffer, call):
    const = "const " if direction == "set" else ""
    ctype = _CTYPE[np.dtype(group.dtype)]
    tail = ", size_t" if version == 3 else ""
    fn = f"((int (*)(void *, const unsigned *, size_t, {const}{ctype} *{tail}))(uintptr_t)U[{2 + 2 * index}])"
    vrs = f"(const unsigned *)(uintptr_t)U[{3 + 2 * index}]"
    n_values = f", {group.n_values}" if version == 3 else ""
    return (f"  st = {fn}(SIMWIRE_UNIT(U), {vrs}, {group.n_vrs}, {buffer}{n_values});\n"
            f"  if (st > 1) return {16 * (call + 1)} + st;")


def _set_values(group, buffer, members, call) -> list:
    """C copying the inputs ``members`` into ``buffer`` as the group's type; an integer
    value outside the type is noted in the state row and returns :data:`RANGE`."""
    ctype = _CTYPE[np.dtype(group.dtype)]
    limits = _RANGE_C.get(np.dtype(group.dtype)) if group.kind != "Boolean" else None
    if limits is None:
        return [f"  for (int j = 0; j < {sl.stop - sl.start}; ++j) "
                f"{buffer}[{sl.start} + j] = ({ctype}){_convert(group, f'u[{i}][j]')};" for i, sl in members]
    low, high = (repr(v) for v in limits)
    return [f"  for (int j = 0; j < {sl.stop - sl.start}; ++j) {{ double r = rint(u[{i}][j]);\n"
            f"    if (!(r >= {low} && r < {high})) {{ F[{_BAD_VALUE}] = u[{i}][j]; F[{_BAD_INPUT}] = {i}; "
            f"return {16 * (call + 1) + RANGE}; }}\n"
            f"    {buffer}[{sl.start} + j] = ({ctype})r; }}" for i, sl in members]


def bodies(plan, layout) -> tuple[str, str]:
    """``(outputs, update)`` C bodies of an exchange ``plan`` with groups ``layout``."""
    version = plan.version
    n = len(layout)
    state = f"  double *const F = (double *)(uintptr_t)U[{2 + 2 * n}]; (void)F;"
    step_code, exit_code = 16 * (n + 1), 16 * (n + 2)
    leave_init = [f"  if (F[{_INITIALIZED}] == 0.0) {{",
                  f"    st = ((simwire_fmi_exit_init)(uintptr_t)U[{3 + 2 * n}])(SIMWIRE_UNIT(U));",
                  f"    if (st > 1) return {exit_code} + st;",
                  f"    F[{_INITIALIZED}] = 1.0;", "  }"]
    out, upd = ["  int st = 0; (void)st; (void)H;", state], ["  int st = 0; (void)st;", state]
    upd += [f"  if (F[{_TERMINATE}] != 0.0) return {step_code + TERMINATE};"]
    # as the exchange: with late inputs, initialization mode is left in the update, after
    # they were set (the t0 outputs are read in initialization mode); else before the outputs
    late = any(role == "late" for role, _group, _members in layout)
    left = late
    for index, (role, group, members) in enumerate(layout):
        ctype = _CTYPE[np.dtype(group.dtype)]
        buffer = f"v{index}"
        lines = [f"  {ctype} {buffer}[{group.n_values}];"]
        if role == "out":
            if not left:  # the early inputs are set: leave initialization mode
                out += leave_init
                left = True
            lines.append(_call(version, group, index, "get", buffer, index))
            lines += [f"  for (int i = 0; i < {sl.stop - sl.start}; ++i) y[{j}][i] = (double){buffer}[{sl.start} + i];"
                      for j, sl in members]
        else:
            lines += _set_values(group, buffer, members, index)
            lines.append(_call(version, group, index, "set", buffer, index))
        (upd if role == "late" else out).extend(lines)
    if not left:
        out += leave_init
    upd += leave_init  # after the late inputs, before doStep (a no-op once left)
    note = (f"F[{_TERMINATE}] = 1.0; F[{_STEP_FROM}] = t; "
            f"F[{_REACHED}] = (last >= t && last <= t + H * (1 + 1e-9)) ? last : t + H;")
    if version == 2:
        upd += ["  st = ((simwire_fmi2_do_step)(uintptr_t)U[0])(SIMWIRE_UNIT(U), t, H, 1);",
                "  if (st == 2) {  /* discard: does the FMU ask to end the simulation? */",
                "    int terminated = 0; double last = t + H;",
                f"    if (((simwire_fmi2_boolean_status)(uintptr_t)U[{4 + 2 * n}])(SIMWIRE_UNIT(U), 3, "
                "&terminated) <= 1 && terminated) {",
                f"      if (((simwire_fmi2_real_status)(uintptr_t)U[{5 + 2 * n}])(SIMWIRE_UNIT(U), 2, &last) > 1)"
                " last = t + H;",
                f"      {note} st = 0;",
                "    }",
                "  }",
                f"  if (st > 1) return {step_code} + st;"]
    else:
        upd += ["  bool event = 0, terminate = 0, early = 0; double last = 0.0;",
                "  st = ((simwire_fmi3_do_step)(uintptr_t)U[0])(SIMWIRE_UNIT(U), t, H, 1, &event, &terminate, "
                "&early, &last);",
                f"  if (st > 1) return {step_code} + st;",
                f"  if (terminate) {{ {note} }}"]
    return "\n".join(out), "\n".join(upd)


def function_of(version: int, layout, code: int) -> tuple[str, int]:
    """``(FMI function, status)`` of a body's failure ``code`` (status -1: the FMU asked to
    end the simulation, -2: an integer input out of range)."""
    call, status = divmod(code, 16)
    if call - 1 < len(layout):
        role, group, _members = layout[call - 1]
        name = group.getter if role == "out" else group.setter
    elif call - 1 == len(layout):
        name = f"fmi{version}DoStep"
    else:
        name = f"fmi{version}ExitInitializationMode"
    return name, {TERMINATE: -1, RANGE: -2}.get(status, status)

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
inputs first, then late inputs, then outputs.
"""

from __future__ import annotations

import numpy as np

from ._fmi_units import make_groups

#: a body's failure code is ``16 * (call + 1) + status``; status 15: FMI 3 asked to terminate
TERMINATE = 15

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


def unit_width(layout) -> int:
    return 2 + 2 * len(layout)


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


def bodies(plan, layout) -> tuple[str, str]:
    """``(outputs, update)`` C bodies of an exchange ``plan`` with groups ``layout``."""
    version = plan.version
    out, upd = ["  int st = 0; (void)st; (void)H;"], ["  int st = 0; (void)st;"]
    for index, (role, group, members) in enumerate(layout):
        ctype = _CTYPE[np.dtype(group.dtype)]
        buffer = f"v{index}"
        lines = [f"  {ctype} {buffer}[{group.n_values}];"]
        if role == "out":
            lines.append(_call(version, group, index, "get", buffer, index))
            lines += [f"  for (int i = 0; i < {sl.stop - sl.start}; ++i) y[{j}][i] = (double){buffer}[{sl.start} + i];"
                      for j, sl in members]
        else:
            lines += [f"  for (int j = 0; j < {sl.stop - sl.start}; ++j) "
                      f"{buffer}[{sl.start} + j] = ({ctype}){_convert(group, f'u[{i}][j]')};" for i, sl in members]
            lines.append(_call(version, group, index, "set", buffer, index))
        (upd if role == "late" else out).extend(lines)
    step_code = 16 * (len(layout) + 1)
    if version == 2:
        upd += ["  st = ((simwire_fmi2_do_step)(uintptr_t)U[0])(SIMWIRE_UNIT(U), t, H, 1);",
                f"  if (st > 1) return {step_code} + st;"]
    else:
        upd += ["  bool event = 0, terminate = 0, early = 0; double last = 0.0;",
                "  st = ((simwire_fmi3_do_step)(uintptr_t)U[0])(SIMWIRE_UNIT(U), t, H, 1, &event, &terminate, "
                "&early, &last);",
                f"  if (st > 1) return {step_code} + st;",
                f"  if (terminate) return {step_code + TERMINATE};"]
    return "\n".join(out), "\n".join(upd)


def function_of(version: int, layout, code: int) -> tuple[str, int]:
    """``(FMI function, status)`` of a body's failure ``code`` (status -1: terminate)."""
    call, status = divmod(code, 16)
    if call - 1 < len(layout):
        role, group, _members = layout[call - 1]
        name = group.getter if role == "out" else group.setter
    else:
        name = f"fmi{version}DoStep"
    return name, -1 if status == TERMINATE else status

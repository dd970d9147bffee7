"""Unit conversion for table columns, port checks and general use.

Table driven: every unit has a dimension, a factor to the SI unit of that dimension and
(for temperatures only) an offset, so that ``value_SI = factor * value + offset``.  A
conversion between two units of the same dimension is then one affine map.  There is no
unit algebra (no parser for ``kg*m^2/s``): compound units used in practice are listed
explicitly, which keeps the module small and its errors precise.

Examples
--------
>>> factor("cm", "m")
0.01
>>> scale, offset = conversion("deg->rad")
>>> conversion("rpm->rad/s")(60.0)   # doctest: +ELLIPSIS
6.283185307...
"""

from __future__ import annotations

import difflib
import math
from typing import NamedTuple

from .errors import DiagramError

_PI = math.pi

#: unit -> (dimension, factor to SI, offset to SI)
_TABLE: dict[str, tuple[str, float, float]] = {}


def _add(dimension: str, entries: dict[str, float], offsets: dict[str, float] | None = None):
    for name, scale in entries.items():
        _TABLE[name] = (dimension, float(scale), float((offsets or {}).get(name, 0.0)))


_add("dimensionless", {"1": 1.0, "%": 0.01})
_add("length", {"m": 1.0, "km": 1e3, "cm": 1e-2, "mm": 1e-3, "um": 1e-6,
                "in": 0.0254, "ft": 0.3048})
_add("angle", {"rad": 1.0, "mrad": 1e-3, "deg": _PI / 180.0, "rev": 2.0 * _PI})
_add("time", {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0, "h": 3600.0})
_add("frequency", {"Hz": 1.0, "kHz": 1e3, "1/s": 1.0})
_add("angular velocity", {"rad/s": 1.0, "deg/s": _PI / 180.0, "rpm": 2.0 * _PI / 60.0,
                          "rev/s": 2.0 * _PI})
_add("angular acceleration", {"rad/s^2": 1.0, "rad/s2": 1.0, "deg/s^2": _PI / 180.0,
                              "deg/s2": _PI / 180.0})
_add("velocity", {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3, "km/h": 1.0 / 3.6})
_add("acceleration", {"m/s^2": 1.0, "m/s2": 1.0, "cm/s^2": 1e-2, "mm/s^2": 1e-3})
_add("mass", {"kg": 1.0, "g": 1e-3})
_add("inertia", {"kg*m^2": 1.0, "kg.m^2": 1.0, "kg*m2": 1.0, "g*cm^2": 1e-7})
_add("force", {"N": 1.0, "kN": 1e3, "mN": 1e-3})
_add("torque", {"N*m": 1.0, "N.m": 1.0, "Nm": 1.0, "mN*m": 1e-3, "mNm": 1e-3, "N*mm": 1e-3})
_add("energy", {"J": 1.0, "kJ": 1e3})
_add("power", {"W": 1.0, "kW": 1e3, "mW": 1e-3})
_add("voltage", {"V": 1.0, "mV": 1e-3, "kV": 1e3})
_add("current", {"A": 1.0, "mA": 1e-3})
_add("resistance", {"ohm": 1.0, "Ohm": 1.0, "kohm": 1e3, "mohm": 1e-3})
_add("inductance", {"H": 1.0, "mH": 1e-3, "uH": 1e-6})
_add("temperature", {"K": 1.0, "degC": 1.0, "degF": 5.0 / 9.0},
     offsets={"degC": 273.15, "degF": 459.67 * 5.0 / 9.0})


class Conversion(NamedTuple):
    """An affine unit conversion ``y = scale * x + offset``; call it to apply it."""

    scale: float
    offset: float

    def __call__(self, x):
        return self.scale * x + self.offset if self.offset else self.scale * x


def known_units() -> list[str]:
    """Every unit name the table knows."""
    return sorted(_TABLE)


def dimension(unit: str) -> str:
    """The dimension of ``unit`` (``"angle"`` for ``"deg"``).

    Raises
    ------
    DiagramError
        For a unit the table does not know.
    """
    return _lookup(unit)[0]


def _lookup(unit: str) -> tuple[str, float, float]:
    key = str(unit).strip()
    entry = _TABLE.get(key)
    if entry is None:
        close = difflib.get_close_matches(key, known_units(), n=3)
        hint = f"did you mean {', '.join(close)}?" if close else f"known: {', '.join(known_units())}"
        raise DiagramError(f"unknown unit '{unit}'; {hint}")
    return entry


def _convert(source: str, target: str) -> Conversion:
    dim_s, scale_s, off_s = _lookup(source)
    dim_t, scale_t, off_t = _lookup(target)
    if dim_s != dim_t:
        raise DiagramError(f"cannot convert '{source.strip()}' ({dim_s}) to "
                           f"'{target.strip()}' ({dim_t})")
    # x -> SI: scale_s*x + off_s; SI -> target: (y - off_t)/scale_t
    return Conversion(scale_s / scale_t, (off_s - off_t) / scale_t)


def parse_spec(spec: str) -> tuple[str, str]:
    """Split ``"deg->rad"`` into ``("deg", "rad")``.

    Raises
    ------
    DiagramError
        If ``spec`` is not of the form ``FROM->TO``.
    """
    parts = str(spec).split("->") if isinstance(spec, str) else []
    if len(parts) != 2 or not all(p.strip() for p in parts):
        raise DiagramError(f"bad unit conversion {spec!r}: expected 'FROM->TO', e.g. 'deg->rad'")
    return parts[0].strip(), parts[1].strip()


def conversion(spec: str) -> Conversion:
    """The affine map of a conversion spec such as ``"deg->rad"`` or ``"degC->K"``.

    Parameters
    ----------
    spec : str
        ``"FROM->TO"`` with two units of the same dimension.

    Returns
    -------
    Conversion
        A ``(scale, offset)`` named tuple; calling it converts a value or an array.

    Raises
    ------
    DiagramError
        For a malformed spec, an unknown unit or units of different dimensions.
    """
    source, target = parse_spec(spec)
    try:
        return _convert(source, target)
    except DiagramError as exc:
        raise DiagramError(f"unit conversion '{spec}': {exc}") from None


def factor(from_unit: str, to_unit: str) -> float:
    """The multiplicative factor from ``from_unit`` to ``to_unit`` (``factor("cm", "m") == 0.01``).

    Raises
    ------
    DiagramError
        For unknown or incompatible units, and for conversions that need an offset
        (temperatures in degC/degF); use :func:`conversion` for those.
    """
    conv = _convert(from_unit, to_unit)
    if conv.offset:
        raise DiagramError(f"converting '{from_unit}' to '{to_unit}' needs an offset, not just "
                           f"a factor; use conversion('{from_unit}->{to_unit}')")
    return conv.scale

"""Units: one pint registry for simwire's unit checks, conversions and FMU unit definitions.

Every unit text simwire meets -- a port's or parameter's ``unit=``, a table column's
``deg->rad``, an FMU's modelDescription -- is parsed by one :mod:`pint` registry, built on
first use and cached (importing pint and building the registry take about 0.9 s, which
``simwire --help`` and a diagram whose connected units agree textually never pay).  pint
parses unit algebra (``N*m/A``, ``kg*m^2``, ``V*s/rad``) with its own parser, never with
Python's ``eval``.  On top of pint's units the registry knows the engineering and FMI
(Modelica) spellings simwire accepts (:func:`known_units`): ``Nm``, ``mNm``, ``Ohm``,
``rev``, and in any unit ``.`` between names as a product (``N.m``, ``kg.m^2``) and a
trailing number as a power (``kg*m2``, ``m/s2``, ``s-1``).

Radians.  pint makes the radian dimensionless; here it is a base dimension ``[angle]``,
as in FMI 2.0's ``BaseUnit`` (whose exponents are kg, m, s, A, K, mol, cd and rad) and as
simwire always treated it.  So ``rad`` and ``1`` differ in dimension, as do ``rad/s``
and ``1/s`` (or ``Hz``), and ``rpm`` converts to ``rad/s`` (by 2 pi / 60) but not to
``Hz`` -- where pint's dimensionless radian would have turned 1 rpm into 0.105 Hz
instead of 1/60 Hz.  An angle enters a non-angle quantity only through a unit that says
so (``V*s/rad``).

Same unit.  Two units are the same when they have one dimension and convert with scale 1
and no offset: ``N*m``, ``Nm`` and ``N.m`` are, and so, as pint cannot tell them apart,
are ``N*m`` and ``J``.  Of one dimension but another scale (``rad/s`` and ``rpm``) they
differ, and a diagram converts explicitly (``math.unit_convert``).

Unknown units.  Unit text the registry cannot read -- an FMU's modelDescription may
declare anything -- is no error by itself: it matches the same text only, as all units
did before this registry (:func:`connection_problem`), and an exported FMU declares it
without a ``BaseUnit`` (:func:`fmi_base_unit`).  Conversions refuse it, with a hint.

Examples
--------
>>> factor("cm", "m")
0.01
>>> scale, offset = conversion("deg->rad")
>>> conversion("rpm->rad/s")(60.0)   # doctest: +ELLIPSIS
6.283185307...
>>> dimension("N.m")
'[mass] * [length] ** 2 / [time] ** 2'
"""

from __future__ import annotations

import difflib
import functools
import math
import re
from typing import NamedTuple

from .errors import DiagramError

#: the unit names simwire guarantees (engineering spellings and the compounds blocks
#: declare); the hints of an unknown unit come from these
_NAMES = (
    "1", "%", "m", "km", "cm", "mm", "um", "in", "ft", "rad", "mrad", "deg", "rev",
    "s", "ms", "us", "min", "h", "Hz", "kHz", "1/s", "rad/s", "deg/s", "rpm", "rev/s",
    "rad/s^2", "rad/s2", "deg/s^2", "deg/s2", "m/s", "cm/s", "mm/s", "km/h", "m/s^2", "m/s2",
    "cm/s^2", "mm/s^2", "kg", "g", "kg*m^2", "kg.m^2", "kg*m2", "g*cm^2", "N", "kN", "mN",
    "N*m", "N.m", "Nm", "mN*m", "mNm", "N*mm", "J", "kJ", "W", "kW", "mW", "V", "mV", "kV",
    "A", "mA", "ohm", "Ohm", "kohm", "mohm", "H", "mH", "uH", "K", "degC", "degF",
    "N*m/A", "V*s/rad", "N*m*s/rad",
)

#: what simwire adds to pint's units; ``Nm`` replaces the textile unit pint calls Nm
#: (``number_meter = kilometer / kilogram``): in a block diagram it is a newton metre
_DEFINITIONS = ("Nm = newton * meter", "rev = revolution", "Ohm = ohm")

#: FMI 2.0 ``BaseUnit`` attribute of each base dimension
_FMI_BASE = {"[mass]": "kg", "[length]": "m", "[time]": "s", "[current]": "A",
             "[temperature]": "K", "[substance]": "mol", "[luminosity]": "cd", "[angle]": "rad"}
_SI = {"kg": "kilogram", "m": "meter", "s": "second", "A": "ampere", "K": "kelvin",
       "mol": "mole", "cd": "candela", "rad": "radian"}

_RADIAN = re.compile(r"^radian\s*=\s*\[\]", re.MULTILINE)
_PRODUCT_DOT = re.compile(r"(?<=[A-Za-z0-9)])\.(?=[A-Za-z(])")      # N.m, kg.m^2
_TRAILING_POWER = re.compile(r"(?<=[A-Za-z])(-?\d+)\b")             # m2, s-1 (not H2O)


class Conversion(NamedTuple):
    """An affine unit conversion ``y = scale * x + offset``; call it to apply it."""

    scale: float
    offset: float

    def __call__(self, x):
        return self.scale * x + self.offset if self.offset else self.scale * x


class BaseUnit(NamedTuple):
    """A unit in SI base units as FMI 2.0 writes it: ``value_SI = factor * value + offset``
    in ``kg^kg * m^m * ... * rad^rad`` (``exponents`` holds the non-zero ones)."""

    exponents: dict
    factor: float
    offset: float


@functools.cache
def unit_registry():
    """The one pint registry of simwire (built on first use, then cached).

    pint's own definitions with the radian as the base dimension ``[angle]`` and
    simwire's spellings added (see the module docstring).
    """
    import importlib.resources

    import pint  # here, not at module level: simwire --help must not pay for it
    files = importlib.resources.files("pint")
    text = (files / "default_en.txt").read_text(encoding="utf-8")
    text = text.replace("@import constants_en.txt", (files / "constants_en.txt").read_text(encoding="utf-8"))
    text, found = _RADIAN.subn("radian = [angle]", text)
    if found != 1:
        raise RuntimeError("pint's definitions no longer declare 'radian = []': simwire cannot "
                           "make the radian a base dimension")
    reg = pint.UnitRegistry(None, on_redefinition="ignore")  # _DEFINITIONS replace pint's Nm
    reg.load_definitions(text.splitlines())
    for definition in _DEFINITIONS:
        reg.define(definition)
    return reg


def _pint_text(unit: str) -> str:
    """``unit`` in pint's syntax: ``1`` dimensionless, ``N.m`` a product, ``m2`` a power."""
    text = str(unit).strip()
    if text == "1":
        return "dimensionless"
    return _TRAILING_POWER.sub(r"^\1", _PRODUCT_DOT.sub("*", text))


@functools.lru_cache(maxsize=1024)
def _parse(unit: str):
    """The pint unit of ``unit``, or None for text the registry cannot read."""
    text = _pint_text(unit)
    if not text:
        return None
    try:
        return unit_registry().parse_units(text)
    except Exception:  # noqa: BLE001 - pint's parser raises many types on malformed text
        return None


def _unit(unit: str):
    """The pint unit of ``unit``; a DiagramError with a hint for an unknown one."""
    parsed = _parse(str(unit).strip())
    if parsed is None:
        key = str(unit).strip()
        close = difflib.get_close_matches(key, known_units(), n=3)
        hint = f"did you mean {', '.join(close)}?" if close else f"known: {', '.join(known_units())}"
        raise DiagramError(f"unknown unit '{unit}'; {hint}")
    return parsed


def is_known(unit: str) -> bool:
    """Whether the registry reads ``unit``."""
    return _parse(str(unit).strip()) is not None


def known_units() -> list[str]:
    """The unit names simwire guarantees (pint's own units, e.g. ``furlong``, also work)."""
    return sorted(_NAMES)


def dimension(unit: str) -> str:
    """The dimension of ``unit`` as pint writes it (``"[angle]"`` for ``"deg"``).

    Raises
    ------
    DiagramError
        For a unit the registry does not know.
    """
    return str(_unit(unit).dimensionality)


def _to_root(unit) -> tuple[float, float]:
    """``(scale, offset)`` of a parsed unit to pint's root units (g, m, s, ..., rad):
    ``value_root = scale * value + offset`` (an offset for degC and degF only)."""
    reg = unit_registry()
    scale, _root = reg.get_root_units(unit)
    return float(scale), float(reg.Quantity(0.0, unit).to_root_units().magnitude)


def _convert(source: str, target: str) -> Conversion:
    src, dst = _unit(source), _unit(target)
    if src.dimensionality != dst.dimensionality:
        raise DiagramError(f"cannot convert '{source.strip()}' ({src.dimensionality}) to "
                           f"'{target.strip()}' ({dst.dimensionality})")
    (scale_s, off_s), (scale_t, off_t) = _to_root(src), _to_root(dst)
    # x -> root: scale_s*x + off_s; root -> target: (y - off_t)/scale_t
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


def connection_problem(source: str, out_unit: str, target: str, in_unit: str) -> str | None:
    """Why output ``source`` in ``out_unit`` cannot drive input ``target`` in ``in_unit``.

    Parameters
    ----------
    source, target : str
        How the message names the ports (``"sensor.out"``, ``"pid.in"``).
    out_unit, in_unit : str
        The declared units.

    Returns
    -------
    str or None
        None when the units are the same (``N*m`` and ``Nm`` are); else the problem: of
        different dimensions, or of one dimension but another scale (with the
        ``math.unit_convert`` that fixes it).  Unit text the registry cannot read (an
        FMU's units may be anything) matches only the same text.
    """
    if out_unit == in_unit:
        return None  # no registry needed: most connections stop here
    unknown = [u for u in (out_unit, in_unit) if not is_known(u)]
    if unknown:
        return (f"unit mismatch: {source} is in {out_unit}, but {target} expects {in_unit} "
                f"(simwire does not know the unit '{unknown[0]}', so only the same unit text matches)")
    dim_out, dim_in = dimension(out_unit), dimension(in_unit)
    if dim_out != dim_in:
        return (f"unit mismatch: cannot connect {source} ({out_unit}, {dim_out}) to "
                f"{target} ({in_unit}, {dim_in})")
    conv = _convert(out_unit, in_unit)
    if math.isclose(conv.scale, 1.0, rel_tol=1e-12) and abs(conv.offset) < 1e-12:
        return None
    how = (f"1 {out_unit} = {conv.scale:.6g} {in_unit}" if not conv.offset else
           f"x {out_unit} = ({conv.scale:.6g} x + {conv.offset:.6g}) {in_unit}")
    return (f"unit mismatch: {source} is in {out_unit}, but {target} expects {in_unit} "
            f"(both {dim_out}: {how}); convert explicitly with a block "
            f"{{type: math.unit_convert, from: {out_unit}, to: {in_unit}}} between them")


def fmi_base_unit(unit: str) -> BaseUnit | None:
    """``unit`` in SI base units for an FMI 2.0 ``<BaseUnit>``.

    Parameters
    ----------
    unit : str
        Any unit the registry knows.

    Returns
    -------
    BaseUnit or None
        Integer exponents of kg, m, s, A, K, mol, cd and rad (the radian is a base
        dimension here, as in FMI), with ``factor`` and ``offset``; None for a unit the
        registry does not know or one outside those base units (a currency, a bit).
    """
    parsed = _parse(str(unit).strip())
    if parsed is None:
        return None
    exponents = {}
    for dim, power in parsed.dimensionality.items():
        if dim not in _FMI_BASE or power != int(power):
            return None
        exponents[_FMI_BASE[dim]] = int(power)
    exponents = {name: exponents[name] for name in _SI if exponents.get(name)}  # FMI's order
    reg = unit_registry()
    si = reg.parse_units(" * ".join(f"{_SI[k]} ** {v}" for k, v in exponents.items()) or "dimensionless")
    scale, offset = _to_root(parsed)
    root_to_si = float(reg.Quantity(1.0, reg.get_root_units(parsed)[1]).to(si).magnitude)  # g -> kg
    return BaseUnit(exponents, scale * root_to_si, offset * root_to_si)

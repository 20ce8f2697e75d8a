"""Units of declarations and element ports: parse, compare and convert unit strings.

The unit of a declaration is the ``unit=`` string of ``m.state``,
``m.algebraic``, ``m.input`` or ``m.parameter``; an element of
:mod:`lpre_sym.model.elements` declares the unit of each of its ports and
parameters, and refuses a declared symbol whose unit differs (a pressure in
Pa connected to a port in MPa) — or multiplies it by the conversion factor
when the element was created with ``convert=True``.

With pint installed (``pip install 'lpre_sym[units]'``) two units are the
same when pint finds the same quantity for both (``"kg m^2"`` and
``"m^2*kg"``, ``"rad/s"`` and ``"1/s"``), and a conversion factor is pint's.
A unit string may carry a scale: ``"1e-3 m^2"`` is a unit of 10⁻³ m².
A string pint cannot parse is compared as text.

Without pint the unit strings are normalised (spaces, ``**`` for ``^``,
``*`` for a space) and compared exactly: ``"Pa"`` and ``"MPa"`` still differ
and are refused, but so are ``"kg m^2"`` and ``"m^2 kg"``, and no conversion
is possible (``convert=True`` then raises
:class:`~lpre_sym.errors.MissingDependencyError` when a factor is needed).

Examples
--------
>>> normalise(" kg *  m**2 ")
'kg m^2'
>>> unit_factor("MPa", "MPa")
1.0
>>> unit_factor("1e-3 m^2", "1e-3 m^2")
1.0
"""

from __future__ import annotations

import functools
import math
import re
from typing import Any, Optional

import casadi as ca
import numpy as np

from ..core.validate import _as_real, _shown, check_bool
from ..errors import ModelError, require

__all__ = ["normalise", "have_pint", "unit_factor", "same_unit", "declared_unit", "check_unit", "RULES",
           "check_number", "check_parameter", "check_port", "check_length_scale", "Element"]


def normalise(unit: str) -> str:
    """A unit string in one spelling: single spaces, ``^`` for powers, a space for ``*``, none around ``/``.

    Parameters
    ----------
    unit : str
        The unit as written.

    Returns
    -------
    str
        The normalised string (the text the fallback comparison uses).

    Examples
    --------
    >>> normalise("m**3 / MPa"), normalise("N*m")
    ('m^3/MPa', 'N m')
    """
    text = str(unit).strip().replace("**", "^").replace("*", " ").replace("·", " ")
    text = re.sub(r"\s+", " ", text)
    return re.sub(r"\s*([/^])\s*", r"\1", text)


@functools.lru_cache(maxsize=1)
def _registry():
    """pint's unit registry of lpre_sym (a private one), or None without pint."""
    try:
        import pint
    except ImportError:
        return None
    return pint.UnitRegistry()


def have_pint() -> bool:
    """True when pint is installed (units are then compared by pint, not as text).

    Examples
    --------
    >>> isinstance(have_pint(), bool)
    True
    """
    return _registry() is not None


@functools.lru_cache(maxsize=512)
def _quantity(unit: str) -> Optional[Any]:
    """One ``unit`` as a pint Quantity (a scale included), or None (no pint, or a string pint does not parse)."""
    reg = _registry()
    if reg is None:
        return None
    text = normalise(unit)
    try:
        q = reg.parse_expression(text if text not in ("", "1", "-") else "dimensionless")
        return q if hasattr(q, "dimensionality") else reg.Quantity(float(q), "dimensionless")
    except Exception:  # noqa: BLE001 - pint's parse errors are many classes; an unparsed unit is compared as text
        return None


def unit_factor(given: str, expected: str) -> Optional[float]:
    """The factor ``f`` with ``value in expected = f · value in given``, or None when they cannot be converted.

    None for two different dimensions, and, without pint, for two strings
    that differ once normalised (then nothing can be said but "different").

    Parameters
    ----------
    given : str
        The unit a value is declared in.
    expected : str
        The unit a port or parameter wants.

    Returns
    -------
    float or None

    Examples
    --------
    >>> unit_factor("kg/s", "kg/s")
    1.0
    >>> unit_factor("Pa", "MPa") in (1e-06, None)     # None without pint
    True
    """
    if normalise(given) == normalise(expected):
        return 1.0
    qg, qe = _quantity(given), _quantity(expected)
    if qg is None or qe is None:
        return None
    try:
        ratio = (qg / qe).to("dimensionless")
    except Exception:  # noqa: BLE001 - pint's DimensionalityError: different dimensions
        return None
    return float(ratio.magnitude)


def same_unit(given: str, expected: str) -> bool:
    """True when ``given`` and ``expected`` are the same unit (factor 1 to rounding).

    Examples
    --------
    >>> same_unit("m^3/MPa", "m**3 / MPa"), same_unit("Pa", "MPa")
    (True, False)
    """
    f = unit_factor(given, expected)
    return f is not None and abs(f - 1.0) <= 1e-12


def declared_unit(c, value):
    """``(name, unit)`` of ``value`` when it is one declared symbol of the model of ``c`` with a unit, else None.

    An expression (``p + dp``), a number or a symbol without a declared unit
    has no unit to check.

    Parameters
    ----------
    c : Model or Component
        Where the symbol may be declared.
    value : object
        What was passed to a port or parameter.

    Returns
    -------
    (str, str) or None

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("u"); p = m.input("p", 1.0, unit="Pa")
    >>> declared_unit(m, p), declared_unit(m, 2 * p), declared_unit(m, 3.0)
    (('p', 'Pa'), None, None)
    """
    if not isinstance(value, ca.SX) or value.numel() != 1 or not value.is_symbolic():
        return None
    model = c._model()
    name = value.name()
    if name not in model:
        return None
    try:
        sym, info = model[name], model.info(name)
    except (KeyError, ValueError):   # a name the model cannot describe: no unit to check
        return None
    if not isinstance(sym, ca.SX) or sym.element_hash() != value.element_hash():
        return None
    unit = info.get("unit")
    return (name, unit) if unit else None


def check_unit(given: str, expected: str, where: str, *, convert: bool = False, what: str = "") -> float:
    """1.0 when ``given`` is ``expected``; the factor when ``convert``; else a :class:`ModelError`.

    Parameters
    ----------
    given : str
        The unit the value was declared in.
    expected : str
        The unit of the port or parameter.
    where : str
        The element and the port, for the message (``"Line 'suc': port p_in"``).
    convert : bool
        Return the conversion factor instead of refusing (needs pint when the
        strings differ).
    what : str
        The name the value was declared under, for the message.

    Returns
    -------
    float
        The factor that converts the value into ``expected`` (1.0 when the same).

    Raises
    ------
    ModelError
        Another unit and not ``convert``, or a unit pint cannot convert (another dimension).
    MissingDependencyError
        ``convert`` and two different strings without pint installed.

    Examples
    --------
    >>> check_unit("MPa", "MPa", "Line 'suc': port p_in")
    1.0
    >>> check_unit("Pa", "MPa", "Line 'suc': port p_in", what="P1")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: Line 'suc': port p_in is in MPa, but 'P1' is declared in Pa: declare it in MPa, or create the element with convert=True to have it converted
    """
    if same_unit(given, expected):
        return 1.0
    shown = f"{what!r} is declared in {given}" if what else f"the value is declared in {given}"
    factor = unit_factor(given, expected)
    parsed = have_pint() and _quantity(given) is not None and _quantity(expected) is not None
    why = "" if factor is not None or not have_pint() else (
        " (the dimensions differ)" if parsed else " (a unit pint does not know)")
    if factor is None and not have_pint() and convert:
        require("pint", "units", f"{where}: converting {given} to {expected}")
    if factor is None or not convert:
        hint = "" if why else ", or create the element with convert=True to have it converted"
        raise ModelError(f"{where} is in {expected}, but {shown}{why}: declare it in {expected}{hint}")
    return factor


# ---------------------------------------------------------------------------
# the parameters and ports of an element: value and unit
# ---------------------------------------------------------------------------

#: rule name -> (test of a float, what the message asks for)
RULES = {
    "positive": (lambda v: v > 0, "a positive finite number"),
    "nonneg": (lambda v: v >= 0, "a non-negative finite number"),
    "finite": (lambda v: True, "a finite number"),
    "kappa": (lambda v: v > 1, "a finite number > 1 (an adiabatic index)"),
    "kappa_iso": (lambda v: v >= 1, "a finite number >= 1 (an adiabatic index; 1: isothermal)"),
    "fraction": (lambda v: 0 <= v <= 1, "a number in [0, 1]"),
    "efficiency": (lambda v: 0 < v <= 1, "a number in (0, 1]"),
    "sign": (lambda v: v in (1.0, -1.0), "+1 or -1"),
}


def _plain_number(value) -> Optional[float]:
    """``float(value)`` of a real scalar number (not a bool, a string or a symbol), else None."""
    if isinstance(value, bool):
        return None
    return _as_real(value)


def _parameter_value(c, sx) -> Optional[float]:
    """The value of an SX expression of the model's parameters only (with their values), else None."""
    if sx.is_constant():
        return float(ca.DM(sx))
    model = c._model()
    syms, vals = ca.symvar(sx), []
    for s in syms:
        name = s.name()
        if name not in model:
            return None
        info = model.info(name)
        if info.get("kind") != "parameter" or model[name].element_hash() != s.element_hash():
            return None
        vals.append(float(info["value"]))
    return float(ca.evalf(ca.substitute(sx, ca.vertcat(*syms), ca.DM(vals))))


def _refuse_kind(where, name, unit, rule, value, symbols: bool):
    need = RULES[rule][1] + (f" ({unit})" if unit else "")
    also = " or a parameter of the model (an SX symbol or expression)" if symbols else ""
    raise ModelError(f"{where}: `{name}` must be {need}{also}; got {_shown(value)}")


def check_number(value, name: str, who: str, *, unit: str = "", rule: str = "positive"):
    """The checks of a keyword of an element *function* (:func:`~lpre_sym.model.elements.pump_rise`, …).

    A number (or a numeric array, element by element) must satisfy ``rule``;
    a CasADi expression is taken as it is (a function does not know the
    model, so neither its value nor its unit can be looked up); anything
    else is refused. Returns ``value`` unchanged.

    Parameters
    ----------
    value : object
        The argument.
    name, who : str
        The argument's and the function's names, for the message.
    unit : str
        The argument's unit, for the message.
    rule : str
        A key of :data:`RULES`.

    Returns
    -------
    object
        ``value`` itself.

    Examples
    --------
    >>> check_number(0.7, "eta", "pump_power", rule="efficiency")
    0.7
    >>> check_number(0.0, "rho", "pump_power", unit="kg/m^3")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: pump_power: `rho` (kg/m^3) must be a positive finite number; got 0.0
    """
    if isinstance(value, (ca.SX, ca.MX)):
        return value
    v = _plain_number(value)
    if v is None and isinstance(value, np.ndarray) and value.dtype.kind in "iuf" and value.size:
        bad = [float(x) for x in value.ravel() if not (math.isfinite(x) and RULES[rule][0](float(x)))]
        if bad:
            v = bad[0]
        else:
            return value
    if v is None:
        _refuse_kind(who, name, unit, rule, value, symbols=True)
    assert v is not None
    if not (math.isfinite(v) and RULES[rule][0](v)):
        raise ModelError(f"{who}: `{name}`{f' ({unit})' if unit else ''} must be {RULES[rule][1]}; got {v!r}")
    return value


def check_parameter(c, value, name: str, where: str, *, unit: str, rule: str = "positive", convert: bool = False):
    """The checks of a parameter of an element *class*: its kind, its value and, for a declared symbol, its unit.

    * a number must satisfy ``rule`` (finite, and positive for ``"positive"``, …);
    * an SX expression of the model's parameters is evaluated with their
      values and must satisfy ``rule`` too; an expression of states or
      inputs is taken as it is;
    * one declared symbol with a ``unit=`` must be in ``unit``, or is
      multiplied by pint's factor when ``convert`` (see :func:`check_unit`);
    * anything else (a string, None, a bool, an MX) is refused.

    Parameters
    ----------
    c : Model or Component
        Where the element is declared (its model holds the parameters).
    value : object
        The parameter as given.
    name : str
        The keyword of the element (``"L"``).
    where : str
        The element, for the message (``"Line 'ox.suc'"``).
    unit : str
        The unit the element's equations take it in.
    rule : str
        A key of :data:`RULES`.
    convert : bool
        Convert a declared symbol of another unit instead of refusing it.

    Returns
    -------
    object
        ``value``, or ``value`` times the conversion factor.

    Raises
    ------
    ModelError
        Naming the element, the parameter, its value and what is expected.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("v"); V = m.parameter("V", 30.0, unit="L")
    >>> check_parameter(m, 0.03, "V", "GasVolume 'v'", unit="m^3")
    0.03
    >>> check_parameter(m, -1.0, "V", "GasVolume 'v'", unit="m^3")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: GasVolume 'v': `V` (m^3) must be a positive finite number; got -1.0
    """
    test, need = RULES[rule]
    if isinstance(value, ca.SX) and value.numel() == 1:
        v = _parameter_value(c, value)
        decl = declared_unit(c, value)
        label = f"{decl[0]!r}" if decl else ("parameter " + repr(value.name()) if value.is_symbolic() else
                                              "the expression " + repr(str(value)[:40]))
        if v is not None and not (math.isfinite(v) and test(v)):
            raise ModelError(f"{where}: `{name}` ({unit}) must be {need}; got {label} = {v!r} "
                             "(give the parameter another value)")
        if decl:
            factor = check_unit(decl[1], unit, f"{where}: parameter `{name}`", convert=convert, what=decl[0])
            return value if factor == 1.0 else value * factor
        return value
    v = _plain_number(value)
    if v is None:
        _refuse_kind(where, name, unit, rule, value, symbols=True)
    assert v is not None
    if not (math.isfinite(v) and test(v)):
        raise ModelError(f"{where}: `{name}` ({unit}) must be {need}; got {v!r}")
    return value


def check_port(c, value, name: str, where: str, *, unit: str, convert: bool = False):
    """The checks of a value connected to a port of an element: a finite number, or an SX expression, whose
    declared unit (one declared symbol with ``unit=``) must be the port's — or is converted when ``convert``.

    Parameters
    ----------
    c : Model or Component
        Where the element is declared.
    value : object
        What is connected.
    name : str
        The port (``"p_in"``).
    where : str
        The element, for the message.
    unit : str
        The port's unit.
    convert : bool
        Multiply a symbol of another unit by the factor instead of refusing it.

    Returns
    -------
    object
        ``value``, or ``value`` times the conversion factor.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("f"); P1 = m.input("P1", 5e5, unit="Pa")
    >>> check_port(m, P1, "p_in", "Line 'l'", unit="MPa")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: Line 'l': port p_in is in MPa, but 'P1' is declared in Pa: declare it in MPa, or create the element with convert=True to have it converted
    """
    if isinstance(value, ca.SX):
        decl = declared_unit(c, value)
        if decl:
            factor = check_unit(decl[1], unit, f"{where}: port {name}", convert=convert, what=decl[0])
            return value if factor == 1.0 else value * factor
        return value
    v = _plain_number(value)
    if v is None or not math.isfinite(v):
        raise ModelError(f"{where}: port {name} ({unit}) takes a finite number or an SX expression of the "
                         f"model; got {_shown(value)}")
    return value


def check_length_scale(c, x, x_scale, where: str) -> None:
    """Refuse a position whose declared unit is not ``x_scale`` metres (``"mm"`` with ``x_scale=1.0``).

    ``x`` is a declared symbol of the model of ``c``, or (``c`` None) the
    unit string itself. Nothing is checked without a unit, for a unit that
    is not a length, or without pint for a unit other than ``"m"``.

    Parameters
    ----------
    c : Model, Component or None
        Where ``x`` is declared (None: ``x`` is a unit string).
    x : object
        The position (or its unit).
    x_scale : float
        Metres per unit of the position.
    where : str
        The element and the port, for the message.

    Examples
    --------
    >>> check_length_scale(None, "m", 1.0, "SpoolPiston 'X'")
    >>> check_length_scale(None, "m", 1e-3, "SpoolPiston 'X'")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: SpoolPiston 'X': the position is declared in m, 1 m per unit, but x_scale = 0.001: give x_scale=1 or declare it in the unit of x_scale metres
    """
    if c is None:
        unit, what = x, "the position"
    else:
        decl = declared_unit(c, x)
        if not decl:
            return
        what, unit = repr(decl[0]), decl[1]
    scale = _plain_number(x_scale)
    if not isinstance(unit, str) or not unit or scale is None:
        return
    factor = unit_factor(unit, "m")
    if factor is not None and abs(factor - scale) > 1e-9 * abs(factor):
        raise ModelError(f"{where}: {what} is declared in {unit}, {factor:g} m per unit, but x_scale = {scale:g}: "
                         f"give x_scale={factor:g} or declare it in the unit of x_scale metres")


class Element:
    """The base of the element classes: where an element is declared, and the checks of its parameters and ports.

    ``_place(c, convert, name)`` records the Model or Component and the
    element's label for messages; ``_par`` is :func:`check_parameter` and
    ``_port`` :func:`check_port` with the element's ``convert``.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> class Gain(Element):
    ...     def __init__(self, c, *, k, convert=False):
    ...         self._place(c, convert)
    ...         self.k = self._par(k, "k", "1")
    >>> Gain(ls.Model("g"), k=-2.0)
    Traceback (most recent call last):
    ...
    lpre_sym.errors.ModelError: Gain in model 'g': `k` (1) must be a positive finite number; got -2.0
    """

    c: Any = None
    convert: bool = False
    _where: str = ""

    def _place(self, c, convert, name=None):
        kind = type(self).__name__
        if not (hasattr(c, "_model") and hasattr(c, "state")):
            raise ModelError(f"{kind}: `c` must be the Model or Component to declare the element in; "
                             f"got {_shown(c)}")
        self.c = c
        prefix = getattr(c, "prefix", None)
        label = ".".join(x for x in (prefix, name) if x)
        self._where = f"{kind} {label!r}" if label else f"{kind} in model {c._model().name!r}"
        self.convert = check_bool(convert, "convert", self._where, error=ModelError)

    def _par(self, value, name, unit, rule="positive"):
        return check_parameter(self.c, value, name, self._where, unit=unit, rule=rule, convert=self.convert)

    def _port(self, value, name, unit):
        return check_port(self.c, value, name, self._where, unit=unit, convert=self.convert)

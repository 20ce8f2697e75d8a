"""The registry of integration methods by name: the data every path (simulate, jit, codegen, fmu, CLI) reads.

:data:`METHODS` maps a name to its coefficients (a
:class:`~lpre_sym.integrate.tableaux.ButcherTableau` or a
:class:`~lpre_sym.integrate.linear_multistep.LinearMultistep`);
:func:`method` looks one up. :func:`register` adds a method: a new tableau is
one call (or one entry of the tables), and every path that takes a method name
takes it (the integrators of :mod:`lpre_sym.integrate.integrators` derive from
this registry; no message lists method names by hand).
"""

from __future__ import annotations

from typing import Dict, Union

from ..errors import SpecError
from .linear_multistep import LINEAR_MULTISTEP, LinearMultistep
from .tableaux import RUNGE_KUTTA, ButcherTableau

__all__ = ["METHODS", "method", "method_names", "runge_kutta_names", "pair_names", "register", "PAPER_ROWS",
           "ADAPTIVE_SUFFIX"]

Coefficients = Union[ButcherTableau, LinearMultistep]

#: The registry of methods by name (``euler``, ``rk2``, ``heun``, ``rk4``, ``merson``, ``bs32``, ``rk2-pc``,
#: ``dopri5``, then the multistep methods ``ab2`` … ``bdf2``).
METHODS: Dict[str, Coefficients] = {m.name: m for m in RUNGE_KUTTA + LINEAR_MULTISTEP}

#: The name of a tableau's error-controlled variant is the tableau's name with this suffix.
ADAPTIVE_SUFFIX = "-adaptive"

#: The rows of paper 2's table of methods.
PAPER_ROWS = ("euler", "rk2", "rk4", "merson")


def register(coefficients: Coefficients, *, replace: bool = False) -> Coefficients:
    """Add a method to the registry under its name; returns it.

    Parameters
    ----------
    coefficients : ButcherTableau or LinearMultistep
        The method (validated when it was built).
    replace : bool, keyword-only
        Replace a registered method of the same name (otherwise that is refused).

    Raises
    ------
    SpecError
        Not a method, or its name is taken (and ``replace`` is false).

    Examples
    --------
    >>> from lpre_sym.integrate.tableaux import ButcherTableau
    >>> ralston = ButcherTableau("ralston2", A=[[0, 0], [2 / 3, 0]], b=[0.25, 0.75])
    >>> register(ralston).order, method("ralston2") is ralston
    (2, True)
    >>> _ = METHODS.pop("ralston2")
    """
    if not isinstance(coefficients, (ButcherTableau, LinearMultistep)):
        raise SpecError(f"register takes a ButcherTableau or a LinearMultistep; got {type(coefficients).__name__}")
    name = coefficients.name
    if name in METHODS and not replace and METHODS[name] is not coefficients:
        raise SpecError(f"a method named {name!r} is registered already; pass replace=True to replace it")
    METHODS[name] = coefficients
    return coefficients


def runge_kutta_names():
    """The registered Runge–Kutta (one-step, explicit) method names.

    Examples
    --------
    >>> from lpre_sym.methods import runge_kutta_names
    >>> runge_kutta_names()
    ('euler', 'rk2', 'heun', 'rk4', 'merson', 'bs32', 'rk2-pc', 'dopri5')
    """
    return tuple(n for n, m in METHODS.items() if isinstance(m, ButcherTableau))


def method_names():
    """The registered method names, in registry order.

    Examples
    --------
    >>> from lpre_sym.methods import method_names
    >>> method_names()[:5]
    ('euler', 'rk2', 'heun', 'rk4', 'merson')
    """
    return tuple(METHODS)


def method(name):
    """Return a registered method (case-insensitive), or pass a tableau through.

    Parameters
    ----------
    name : str or ButcherTableau

    Raises
    ------
    SpecError
        Unknown name; the message repeats it and lists the valid names.

    Examples
    --------
    >>> import lpre_sym.methods as lm
    >>> lm.method("RK4").stages
    4
    """
    if isinstance(name, (ButcherTableau, LinearMultistep)):
        return name
    if not isinstance(name, str):
        raise SpecError(
            f"method must be a name, a ButcherTableau or a LinearMultistep; got {type(name).__name__} "
            f"(valid names: {', '.join(METHODS)})"
        )
    key = name.strip().lower()
    try:
        return METHODS[key]
    except KeyError:
        raise SpecError(
            f"unknown integration method {name!r}; valid names: {', '.join(METHODS)}"
        ) from None



def pair_names():
    """The error-controlled methods: ``NAME-adaptive`` for every registered tableau with an embedded estimate.

    Registering a tableau (:func:`register`, or an entry of
    :data:`~lpre_sym.integrate.tableaux.RUNGE_KUTTA`) gives its fixed-step
    method ``NAME`` and, with an embedded estimate, ``NAME-adaptive``.
    ``"dopri5-adaptive"`` (Dormand–Prince 5(4)) is the recommended one: its
    global error follows ``rtol`` on nonlinear problems with exact delays,
    where Merson's does not (its estimate is O(h⁵) only for linear problems
    with constant coefficients) and Bogacki–Shampine 3(2) needs many times
    the steps, its error ratio growing as the tolerance tightens; measured by
    ``tests/test_dopri5.py`` (see
    :func:`lpre_sym.integrate.dde_adaptive.run_adaptive`).

    Examples
    --------
    >>> pair_names()
    ('merson-adaptive', 'bs32-adaptive', 'dopri5-adaptive')
    """
    return tuple(f"{n}{ADAPTIVE_SUFFIX}" for n, m in METHODS.items()
                 if isinstance(m, ButcherTableau) and m.has_error_estimate)

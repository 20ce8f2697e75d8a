"""Argument checks shared by the public functions: every numeric or mapping argument goes through these.

Each check names the argument (and the function, ``who``), says what is
expected and shows what was given; a CasADi symbol is called a symbol, not
``nan``. Errors are :class:`~lpre_sym.errors.SpecError` unless the caller asks
for another class of the family (``error=``).
"""

from __future__ import annotations

from typing import Optional

from ..errors import ArgumentTypeError, LpreDeprecationWarning, ModelError, SpecError, warn

__all__ = ["check_real", "check_int", "check_range", "check_bool", "check_frequencies", "check_mapping",
           "check_tolerance", "check_budget", "memory_budget", "size_text", "renamed", "MAX_FREQUENCIES"]

#: The most frequencies one response or grid may hold (a (ny, nu) complex matrix per frequency).
MAX_FREQUENCIES = 1_000_000

_UNSET = object()


def _shown(value) -> str:
    """A bad value as a message shows it: a short repr, or what a CasADi expression is."""
    if (type(value).__module__ or "").startswith("casadi"):
        text = str(value)
        text = text if len(text) <= 60 else text[:57] + "..."
        kind = type(value).__name__
        try:
            symbolic = not value.is_constant() if hasattr(value, "is_constant") else kind == "MX"
            scalar = value.numel() == 1
        except Exception:  # noqa: BLE001 - a CasADi object of another kind
            symbolic, scalar = True, False
        why = ("a symbolic value, where a number is needed" if symbolic else
               "not a scalar" if not scalar else "a CasADi value")
        return f"the CasADi {kind} {text!r} ({why})"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _as_real(value):
    """``float(value)`` for a real scalar (Python, numpy, 0-d array, constant CasADi scalar), else None."""
    if isinstance(value, (bool, str, bytes, complex)) or value is None:
        return None
    if (type(value).__module__ or "").startswith("casadi"):
        try:
            if value.numel() != 1 or not value.is_constant():
                return None
        except AttributeError:  # a DM has no is_constant: every DM is a number
            if getattr(value, "numel", lambda: 2)() != 1:
                return None
        try:
            return float(value)
        except Exception:  # noqa: BLE001 - not convertible: reported by the caller
            return None
    if getattr(value, "shape", ()) != ():
        return None
    if getattr(getattr(value, "dtype", None), "kind", "f") in "cOUSVb":
        return None
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return None


def check_real(value, name: str, who: str = "", *, positive: bool = False, nonneg: bool = False,
               finite: bool = True, allow_none: bool = False, error=None):
    """``value`` as a float, else an error (``SpecError`` unless ``error=``) naming ``name``.

    The one check of a real-valued argument: the message names the argument
    (and the function, ``who``), says what is expected and shows what was
    given — a CasADi symbol is called a symbol, not "nan".

    Examples
    --------
    >>> check_real(0.5, "h", positive=True)
    0.5
    >>> check_real("abc", "h", "simulate", positive=True)
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: simulate: `h` must be a positive finite number; got 'abc'
    """
    if value is None and allow_none:
        return None
    error = SpecError if error is None else error
    need = ("a positive" if positive else "a non-negative" if nonneg else "a") + (
        " finite" if finite else "") + (" number" if positive or nonneg else " real number")
    if allow_none:
        need += " (or None)"
    where = f"{who}: `{name}`" if who else f"`{name}`"
    v = _as_real(value)
    if v is None:
        raise error(f"{where} must be {need}; got {_shown(value)}")
    import math

    if (finite and not math.isfinite(v)) or math.isnan(v) or (positive and not v > 0) or (nonneg and not v >= 0):
        raise error(f"{where} must be {need}; got {v!r}")
    return v


def check_int(value, name: str, who: str = "", *, minimum: int = 1, maximum: Optional[int] = None,
              allow_none: bool = False, error=None):
    """``value`` as an int in ``[minimum, maximum]``, else an error (``SpecError`` unless ``error=``) naming ``name``.

    An integral float (``3.0``) is accepted; ``2.5``, ``nan``, strings and bools are not.

    Examples
    --------
    >>> check_int(4.0, "chunk_size")
    4
    >>> check_int(2.5, "chunk_size", "sweep")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: sweep: `chunk_size` must be an integer >= 1; got 2.5
    >>> check_int(10**8, "points_per_decade", "margins", minimum=10, maximum=10**4)
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: margins: `points_per_decade` must be an integer in [10, 10000]; got 100000000
    """
    if value is None and allow_none:
        return None
    error = SpecError if error is None else error
    where = f"{who}: `{name}`" if who else f"`{name}`"
    need = (f"an integer >= {minimum}" if maximum is None else f"an integer in [{minimum}, {maximum}]") + (
        " (or None)" if allow_none else "")
    import numbers

    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        n = int(value)
    else:
        v = _as_real(value)
        if v is None or not v.is_integer():
            raise error(f"{where} must be {need}; got {_shown(value)}")
        n = int(v)
    if n < minimum or (maximum is not None and n > maximum):
        raise error(f"{where} must be {need}; got {n}")
    return n


def check_range(value, name: str, who: str = "", *, lo: float, hi: float, lo_open: bool = False,
                hi_open: bool = False, unit: str = "", why: str = "", allow_none: bool = False, error=None):
    """``value`` as a float in the interval from ``lo`` to ``hi``, else an error naming ``name`` and the interval.

    ``lo_open``/``hi_open`` leave the ends out; ``unit`` follows the interval
    in the message and ``why`` (a clause) explains it.

    Examples
    --------
    >>> check_range(1e-8, "xtol", "margins", lo=0.0, hi=1e-2, lo_open=True)
    1e-08
    >>> check_range(1e300, "xtol", "margins", lo=0.0, hi=1e-2, lo_open=True)
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: margins: `xtol` must be a number in (0, 0.01]; got 1e+300
    """
    if value is None and allow_none:
        return None
    error = SpecError if error is None else error
    where = f"{who}: `{name}`" if who else f"`{name}`"
    interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}" + (f" {unit}" if unit else "")
    need = f"a number in {interval}" + (" (or None)" if allow_none else "") + (f" ({why})" if why else "")
    v = _as_real(value)
    if v is None:
        raise error(f"{where} must be {need}; got {_shown(value)}")
    above = v > lo if lo_open else v >= lo
    below = v < hi if hi_open else v <= hi
    if not (above and below):   # nan fails both
        raise error(f"{where} must be {need}; got {v!r}")
    return v


def check_bool(value, name: str, who: str = "", *, error=None) -> bool:
    """``value`` as a bool (True, False or a numpy bool), else an error naming ``name``.

    Examples
    --------
    >>> check_bool(False, "validate")
    False
    >>> check_bool("yes", "validate", "stability")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: stability: `validate` must be True or False; got 'yes'
    """
    import numpy as np

    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    where = f"{who}: `{name}`" if who else f"`{name}`"
    raise (SpecError if error is None else error)(f"{where} must be True or False; got {_shown(value)}")


def check_frequencies(value, name: str, who: str = "", *, hi: float = 1e12, max_count: int = MAX_FREQUENCIES,
                      error=None):
    """``value`` (a frequency or a 1-D sequence of them, Hz) as a float array, else an error naming ``name``.

    Every frequency must be a finite number in [0, ``hi``] Hz (not a bool, not
    a string), and there may be at most ``max_count`` of them.

    Examples
    --------
    >>> check_frequencies([0.0, 1.5], "freqs_hz")
    array([0. , 1.5])
    >>> check_frequencies([1.0, -2.0], "freqs_hz", "freqresp")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: freqresp: `freqs_hz` must be finite frequencies in [0, 1e+12] Hz; got -2.0 among them
    """
    import numpy as np

    error = SpecError if error is None else error
    where = f"{who}: `{name}`" if who else f"`{name}`"
    need = f"finite frequencies in [0, {hi:g}] Hz"
    try:
        raw = np.asarray(value)
        ok = raw.dtype.kind in "iuf" and raw.ndim <= 1
        f = np.atleast_1d(raw.astype(float)) if ok else None
    except (TypeError, ValueError):
        ok, f = False, None
    if not ok or f is None:
        raise error(f"{where} must be {need} (a number or a 1-D sequence of numbers); got {_shown(value)}")
    if f.size > max_count:
        raise error(f"{where} holds {f.size} frequencies, more than {max_count}: give fewer")
    bad = f[~(np.isfinite(f) & (f >= 0) & (f <= hi))]
    if bad.size:
        raise error(f"{where} must be {need}; got {float(bad[0])!r} among them")
    return f


def check_mapping(value, name: str, who: str = "", *, error=None) -> dict:
    """``value`` (a mapping, or None for empty) as a dict, else an error naming ``name``.

    Examples
    --------
    >>> check_mapping(None, "inputs")
    {}
    >>> check_mapping([1.0], "inputs", "simulate")
    Traceback (most recent call last):
    ...
    lpre_sym.errors.SpecError: simulate: `inputs` must be a dict {name: value}; got [1.0]
    """
    from collections.abc import Mapping

    if value is None:
        return {}
    if not isinstance(value, Mapping) and hasattr(value, "keys") and hasattr(value, "__getitem__"):
        return {k: value[k] for k in value.keys()}  # mapping-like (an OperatingPoint)
    if not isinstance(value, Mapping):
        where = f"{who}: `{name}`" if who else f"`{name}`"
        raise (SpecError if error is None else error)(f"{where} must be a dict {{name: value}}; got {_shown(value)}")
    return dict(value)



def check_tolerance(value, name: str, who: str) -> float:
    """``value`` as a finite positive float, else a :class:`ModelError` naming ``name``."""
    return check_real(value, name, who, positive=True, error=ModelError)


def check_budget(value, name: str, who: str) -> int:
    """``value`` as a positive int, else a :class:`ModelError` naming ``name``."""
    return check_int(value, name, who, minimum=1, error=ModelError)



def memory_budget() -> float:
    """Bytes one computation may take: half the available physical memory (2 GiB when unknown).

    The one memory probe of every size guard (simulation output, delay
    history, spectrum search).

    Examples
    --------
    >>> memory_budget() > 0
    True
    """
    import os

    try:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 2.0 ** 31
    try:  # MemAvailable counts reclaimable caches, which SC_AVPHYS_PAGES leaves out
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = max(avail, int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError, IndexError):  # pragma: no cover - no /proc
        pass
    return 0.5 * float(avail)


def size_text(nbytes: float) -> str:
    """A byte count for a message: ``'3.2 GiB'``, ``'512 MiB'``.

    Examples
    --------
    >>> size_text(3 * 2**30)
    '3 GiB'
    """
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes:.0f} B"



def renamed(value, old_value, name: str, old: str, who: str, default=None):
    """The value of keyword ``name``, also accepted under its earlier name ``old`` (which warns).

    ``old_value`` is what the caller passed as ``old`` (None: not passed).
    Both given is an :class:`~lpre_sym.errors.ArgumentTypeError`; the old one
    alone warns with an :class:`~lpre_sym.errors.LpreDeprecationWarning`
    that names the new keyword.

    Examples
    --------
    >>> renamed(None, None, "delays", "approx", "sweep") is None
    True
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as w:
    ...     warnings.simplefilter("always")
    ...     renamed(None, "pade:2", "delays", "approx", "sweep")
    'pade:2'
    >>> str(w[0].message)
    "sweep: `approx=` is the earlier name of `delays=`; write delays='pade:2'"
    """
    if old_value is None:
        return default if value is None else value
    if value is not None and value is not default:
        raise ArgumentTypeError(f"{who}: give `{name}=` or its earlier name `{old}=`, not both")
    warn(f"{who}: `{old}=` is the earlier name of `{name}=`; write {name}={old_value!r}", LpreDeprecationWarning)
    return old_value

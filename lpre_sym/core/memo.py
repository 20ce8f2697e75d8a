"""The one memo rule of the package: what is derived from a frozen system is memoised on it.

Every CasADi Function, stepper, map, plan, step check and compiled library
derived from a model is kept on that model's frozen
:class:`~lpre_sym.model.System` (in its ``__dict__``; a frozen dataclass still
has one), or on an object memoised there (a stepper's compiled library and
mapaccum chunks live on the stepper; the model's Functions are cached
properties of its :class:`~lpre_sym.core.kernels.Kernels`, memoised on the
System), through :func:`memo`. A model that is edited freezes into a new
System, so an edited model never sees a value built for its old equations or
values, and nothing derived outlives the System it came from. Tables that key
on call values (start points, spans, inputs) keep only their ``keep`` most
recent entries. (The on-disk cache of compiled libraries,
:mod:`lpre_sym.core.cache`, is the only store beyond a System, and it verifies
every file before it is loaded; facts of the process, not of a model, such as
the C compiler's identity and the exact approximant coefficients of a spec,
are ``functools`` caches.)
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable, Hashable, Optional

__all__ = ["memo"]

_MISSING = object()


def memo(owner: Any, table: Hashable, key: Hashable, build: Callable[[], Any], keep: Optional[int] = None) -> Any:
    """``build()`` memoised on ``owner`` (a frozen System) in ``table`` under ``key``.

    Parameters
    ----------
    owner : object
        What the value is derived from; it must have a ``__dict__``.
    table : hashable
        The kind of value (one table per kind: ``"stepper"``, ``"step_check"``, …).
    key : hashable
        What the value depends on besides ``owner``.
    build : callable
        ``build()`` computes the value on a miss.
    keep : int, optional
        Keep only the ``keep`` most recently used keys of the table (default: all).

    Examples
    --------
    >>> class Owner: pass
    >>> o = Owner(); calls = []
    >>> memo(o, "square", 3, lambda: calls.append(3) or 9), memo(o, "square", 3, lambda: calls.append(3) or 9)
    (9, 9)
    >>> calls
    [3]
    """
    tables = owner.__dict__.setdefault("_lpre_memo", {})
    cache = tables.get(table)
    if cache is None:
        cache = tables[table] = OrderedDict()
    val = cache.get(key, _MISSING)
    if val is not _MISSING:
        if keep is not None:
            cache.move_to_end(key)
        return val
    val = build()
    cache[key] = val
    if keep is not None:
        while len(cache) > keep:
            cache.popitem(last=False)
    return val

"""Inputs of a run: numbers, or callables of t traced into CasADi expressions (or sampled where they cannot be).

A callable is traced with a CasADi symbol when it accepts one (``np.sin``,
``lambda t: 1 + 0.1*ca.sin(t)``), so that the integrators see the exact
input; otherwise it is sampled. The traced inputs' Functions are memoised on
the frozen system by their structure. An input given as
:func:`lpre_sym.steps` is traced too, and keeps its jump times
(``_Input.steps``): the runs split their steps there
(:mod:`lpre_sym.integrate.piecewise`), and each step takes the value of the
piece it lies in (:func:`_sample_pieces`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, Callable, List, Optional

import casadi as ca
import numpy as np

from ..core.memo import memo
from ..core.validate import _as_real, _shown
from ..errors import ModelError, suggest as _suggest
from ..model import System
from .piecewise import Steps

__all__ = []


@dataclass
class _Input:
    name: str
    const: Optional[float] = None
    traced: Any = None       # SX expression of the time symbol
    sampled: Optional[Callable] = None
    fn: Any = None
    key: Any = None          # the traced expression's serialisation (the memo key of its Function)
    steps: Any = None        # (times, values) of an input given as ls.steps: values[0] before times[0]


def _trace(fun, tsym):
    """Call fun with a CasADi symbol; return an SX scalar or None when it cannot be traced."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = fun(tsym)
    except Exception:  # noqa: BLE001 - any failure means "not traceable"
        return None
    if isinstance(out, (ca.SX, ca.DM)):
        out = ca.SX(out)
        return out if out.numel() == 1 else None
    if isinstance(out, np.ndarray) and out.dtype == object and out.size == 1:
        item = out.ravel()[0]
        return ca.SX(item) if isinstance(item, ca.SX) else None
    try:
        v = float(out)
    except (TypeError, ValueError):
        return None
    # math.sin(SX) silently gives nan: only a finite constant counts as traced
    return ca.SX(v) if math.isfinite(v) else None


def _parse_inputs(s: System, inputs, start_u):
    # one time symbol per system, so that a traced input's expression is the same from call to call and
    # its Function (and maps) can be memoised by its serialisation; a name of its own, so that an expression
    # of another symbol (a user's ca.SX.sym("t")) never serialises like one of it
    tsym = s.cached("simulate.tsym", lambda: ca.SX.sym(_T_NAME))
    items = dict(inputs) if inputs else {}
    unknown = [n for n in items if n not in s.u_names]
    if unknown:
        raise ModelError(f"inputs: {', '.join(repr(n) for n in unknown)} "
                         f"{'is' if len(unknown) == 1 else 'are'} not input(s) of model {s.name!r} "
                         f"(inputs: {', '.join(s.u_names) or 'none'})" + _suggest(unknown[0], s.u_names))
    out = []
    for i, n in enumerate(s.u_names):
        v = items.get(n, start_u[i])
        if isinstance(v, Steps):
            out.append(_steps_input(s, i, n, v, tsym))
        elif callable(v):
            ex = _trace(v, tsym)
            if ex is not None and ex.is_constant():
                out.append(_Input(n, const=_finite(float(ca.DM(ex)), f"input {n!r}")))
            elif ex is not None:
                key = ex.serialize()
                fn = memo(s, "input_fn", (i, key), lambda: _input_function(i, n, tsym, ex), 32)
                out.append(_Input(n, traced=ex, fn=fn, key=key))
            else:
                out.append(_Input(n, sampled=v))
        else:
            out.append(_Input(n, const=_finite(v, f"input {n!r}")))
    return out, tsym


_T_NAME = "t@lpre_sym"


def _steps_input(s: System, i: int, name: str, v: Steps, tsym) -> _Input:
    """The :class:`_Input` of an input given as steps: checked (the message names it), traced as a chain of
    ``if_else`` (the integrators' u(t) and the outputs), with its jump times; a constant without jumps."""
    times, values = v.checked(f"input {name!r}")
    if not times.size:
        return _Input(name, const=float(values[0]))
    ex = v(tsym)
    key = ex.serialize()
    fn = memo(s, "input_fn", (i, key), lambda: _input_function(i, name, tsym, ex), 32)
    return _Input(name, traced=ex, fn=fn, key=key, steps=(times, values))


def _input_function(i, name, tsym, ex):
    """The traced input ``ex`` as a Function of t; refused, naming them, when it has other symbols."""
    try:
        return ca.Function(f"u_{i}", [tsym], [ex])
    except RuntimeError:
        other = sorted({str(v) for v in ca.symvar(ex) if not ca.is_equal(v, tsym)})
        raise ModelError(f"input {name!r}: the callable returns an expression of the CasADi symbol(s) "
                         f"{', '.join(other)} besides its argument t; give a function of t only") from None


def _mapped(fn, n: int):
    """``fn.map(n)``, memoised on the Function (a memoised input or output Function is mapped over the
    same number of points call after call; building a map costs tens of µs)."""
    return memo(fn, "maps", int(n), lambda: fn.map(n), 8)


def _eval_scalar(fn, times: np.ndarray) -> np.ndarray:
    """A scalar Function of t at every point of ``times``: its memoised map, called on numpy's memory
    through a buffer of its own (no element-wise conversion to DM, about half the time of a plain call)."""
    a = np.ascontiguousarray(times, dtype=float).ravel()
    out = np.empty(a.size)
    if a.size:
        buf, run = _mapped(fn, a.size).buffer()
        buf.set_arg(0, a.data)
        buf.set_res(0, out.data)
        run()
    return out.reshape(np.shape(times))


def _finite(v, what):
    f = _as_real(v)
    if f is None:
        raise ModelError(f"{what}: expected a number or a callable of t, got {_shown(v)}")
    if not math.isfinite(f):
        raise ModelError(f"{what} is {f}; give a finite value")
    return f


def _sample(inp: _Input, times: np.ndarray) -> np.ndarray:
    if inp.const is not None:
        return np.full(times.shape, inp.const)
    if inp.steps is not None:   # (right-continuous, as its if_else chain)
        times_k, values = inp.steps
        return values[np.searchsorted(times_k, np.asarray(times, float), "right")]
    if inp.fn is not None:
        return _eval_scalar(inp.fn, times)
    f = inp.sampled
    if f is None:
        raise ModelError(f"input {inp.name!r} has no value: a constant, a CasADi expression or a callable is needed")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vals = np.asarray(f(times), dtype=float)
        if vals.shape != times.shape:
            raise ValueError
    except Exception:  # noqa: BLE001 - a scalar-only callable: evaluate point by point
        vals = np.array([float(f(float(ti))) for ti in times.ravel()]).reshape(times.shape)
    if not np.all(np.isfinite(vals)):
        i = int(np.flatnonzero(~np.isfinite(vals.ravel()))[0])
        raise ModelError(f"input {inp.name!r} is {vals.ravel()[i]} at t = {times.ravel()[i]:g}; "
                         "give a finite input")
    return vals


def _sample_pieces(inp: _Input, stage_times: np.ndarray, t_start: Any, h: Any) -> np.ndarray:
    """An input at the stage times of steps that start at ``t_start`` with lengths ``h`` (broadcast against
    ``stage_times``): a step input takes, at every stage, the value of the piece its step lies in (at the
    step's midpoint: right of a jump for the step that starts there, left of it for the step that ends there;
    a step of zero length takes the value right of its time); any other input its value at the stage time."""
    if inp.steps is None:
        return _sample(inp, stage_times)
    mid = np.asarray(t_start, float) + 0.5 * np.asarray(h, float)
    return np.broadcast_to(_sample(inp, mid), np.broadcast(stage_times, mid).shape)


def _stage_function(ufun, ins: List[_Input]):
    """``u(t, tm)``: the inputs at ``t`` with the step inputs at ``tm`` instead (the midpoint of the step that
    ``t`` is a stage of, :func:`_sample_pieces`), for the steps of the adaptive methods and the pieces of the
    integrators; None when no input is given as steps."""
    which = [k for k, inp in enumerate(ins) if inp.steps is not None]
    if not which:
        return None

    def build():
        SYM = ca.SX if ufun.is_a("SXFunction") else ca.MX
        t, tm = SYM.sym("t"), SYM.sym("tm")
        a, b = ufun(t), ufun(tm)
        return ca.Function("u_stage", [t, tm], [ca.vertcat(*[b[k] if k in which else a[k] for k in range(len(ins))])])
    return memo(ufun, "stage_function", tuple(which), build, 4)


def _u_function(s: System, ins: List[_Input], tsym, t0, t_end, dt):
    """u(t) as a CasADi Function for adaptive methods and integrators; sampled callables interpolated."""
    sampled = [i for i in ins if i.sampled is not None]
    if not sampled:
        def build():
            ex = ca.vertcat(*[ca.SX(i.const) if i.const is not None else i.traced for i in ins]) if ins \
                else ca.SX(0, 1)
            return ca.Function("u_of_t", [tsym], [ex])
        # memoised by the inputs' structure (constants by value, traced expressions by serialisation)
        key = tuple(("c", i.const.hex()) if i.const is not None else ("x", i.key) for i in ins)
        return memo(s, "input_u_of_t", key, build, 32), False
    grid = np.linspace(t0, t_end, max(2, int(math.ceil((t_end - t0) / dt)) + 1))
    tm = ca.MX.sym("t")
    parts = []
    for i in ins:
        if i.sampled is not None:
            vals = _sample(i, grid)
            interp = ca.interpolant(f"u_{i.name}", "linear", [grid], vals)
            parts.append(interp(tm))
        elif i.const is not None:
            parts.append(ca.MX(i.const))
        else:
            parts.append(i.fn(tm))
    return ca.Function("u_of_t", [tm], [ca.vertcat(*parts)]), True


"""Transients: fixed-step runs in the CasADi graph, Merson with step control, CVODES/IDAS.

:func:`simulate` is the public entry point (docs: "Transients and step choice").
Fixed-step methods iterate the step of :func:`lpre_sym.stepper.build_stepper`
with ``mapaccum`` (in chunks for long runs with long delay registers), so no
Python code runs per step. ``"merson-adaptive"`` runs Merson's method with its
standard error estimate and step control, one compiled CasADi call per step.
``"cvodes"`` / ``"idas"`` go through ``casadi.integrator`` on the output grid.
Exact delays are simulated as delay differential equations (:mod:`lpre_sym.dde`:
a numeric Hermite history, steps landing on the breaking points) by the
fixed-step methods (when h is at most the shortest delay) and by
``"merson-adaptive"`` / ``"bs32-adaptive"``.

Before a fixed-step run the undelayed model is linearised at the start point
(algebraic variables eliminated) and a :class:`~lpre_sym.errors.StepSizeWarning`
names every eigenvalue whose ``hλ`` lies outside the method's stability
region, and every unstable eigenvalue the region covers (it would look
stable), with the largest stable step (paper 2).
"""

from __future__ import annotations

import math
import re
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional

import casadi as ca
import numpy as np

from ._numerics import kernels
from .errors import (
    CompilerError,
    DelayError,
    InputSamplingWarning,
    LpreWarning,
    ModelError,
    SimulationError,
    SpecError,
    StepSizeWarning,
)
from .errors import LpreError, UnknownNameError, _as_real, _shown, check_int, check_mapping, check_real
from .methods import METHODS, ButcherTableau, method as _method, step_advice
from .model import Model, System, _suggest
from .stepper import Stepper, build_stepper, consistent_z

__all__ = ["simulate", "SimulationResult", "inflation_check", "InflationReport", "FIXED_METHODS",
           "ADAPTIVE_METHODS", "INTEGRATORS"]

FIXED_METHODS = tuple(METHODS)
ADAPTIVE_METHODS = ("merson-adaptive", "bs32-adaptive")
INTEGRATORS = ("cvodes", "idas")
_ALL_METHODS = FIXED_METHODS + ADAPTIVE_METHODS + INTEGRATORS

# doubles of delay register carried per mapaccum chunk (hist is an accumulated output)
_CHUNK_DOUBLES = 4_000_000


# ---------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------

@dataclass
class SimulationResult:
    """A computed transient.

    Attributes
    ----------
    t : numpy.ndarray
        Output times.
    values : dict
        name -> numpy array over ``t``, for states, algebraic variables,
        outputs and inputs; also ``res[name]``.
    names : dict
        ``{"states": [...], "algebraics": [...], "outputs": [...], "inputs": [...]}``.
    cost : dict
        ``steps`` (accepted), ``rhs_evals``, ``rejected``.
    method : str
    h : float or None
        The fixed step (the first step for adaptive methods, None for integrators).
    notes : list of str
        What the run did that the caller should know (sampled inputs, …).
    status : numpy.ndarray or None
        Per-step status of a fixed-step run (0 clean, 1 Newton not converged);
        with ``t_out``, per output time the largest code since the previous one.
    """

    t: np.ndarray
    values: Dict[str, np.ndarray]
    names: Dict[str, List[str]]
    cost: Dict[str, int]
    method: str
    h: Optional[float]
    notes: List[str] = field(default_factory=list)
    status: Optional[np.ndarray] = None
    model: str = ""
    units: Dict[str, Optional[str]] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[name]
        except KeyError:
            raise UnknownNameError(f"{name!r} is not a variable of this result" + _suggest(name, self.values)) from None

    def __contains__(self, name):
        return name in self.values

    def keys(self):
        return self.values.keys()

    def to_dict(self) -> dict:
        """Plain lists and numbers (JSON-ready)."""
        return {"model": self.model, "method": self.method, "h": self.h, "t": self.t.tolist(),
                "values": {k: np.asarray(v).tolist() for k, v in self.values.items()},
                "names": {k: list(v) for k, v in self.names.items()}, "cost": dict(self.cost),
                "notes": list(self.notes)}

    def __repr__(self):
        return (f"<SimulationResult {self.model!r} {self.method}: {len(self.t)} points, "
                f"t = {self.t[0]:g} … {self.t[-1]:g}, {self.cost.get('steps', 0)} steps>")

    # -- export (pandas, figures, notebooks) ---------------------------------------
    def _columns(self) -> List[str]:
        order = [n for kind in ("states", "algebraics", "outputs", "inputs") for n in self.names.get(kind, [])]
        return [n for n in order if n in self.values] + [n for n in self.values if n not in order]

    def to_pandas(self):
        """The transient as a :class:`pandas.DataFrame`: index ``t``, one column per name.

        Columns are the states, algebraic variables, outputs and inputs, in
        that order. ``df.attrs["units"]`` maps each column (and ``"t"``) to
        its unit from the model (None where the model gives none);
        ``df.attrs`` also holds ``model``, ``method`` and ``h``.

        Raises
        ------
        MissingDependencyError
            pandas is not installed (``pip install 'lpre_sym[pandas]'``).

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("lag"); x = m.state("x", 0.0, unit="m"); u = m.input("u", 1.0)
        >>> m.ode(x, (u - x) / 0.1)
        >>> df = simulate(m, 0.01, method="rk4", h=1e-3).to_pandas()
        >>> df.index.name, list(df.columns), df.attrs["units"]["x"]
        ('t', ['x', 'u'], 'm')
        """
        from .errors import require

        pd = require("pandas", "pandas", "SimulationResult.to_pandas()")
        cols = self._columns()
        df = pd.DataFrame({n: np.asarray(self.values[n], dtype=float) for n in cols},
                          index=pd.Index(np.asarray(self.t, dtype=float), name="t"))
        units = {"t": "s"}
        units.update({n: self.units.get(n) for n in cols})
        df.attrs.update(units=units, model=self.model, method=self.method, h=self.h)
        return df

    def plot(self, names=None, ax=None, **kwargs):
        """Plot variables against time (see :func:`lpre_sym.plots.plot_transient`).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots import plot_transient

        return plot_transient(self, names, ax=ax, **kwargs)

    def _repr_html_(self) -> str:
        import html

        rows = []
        for n in self._columns():
            v = np.asarray(self.values[n], dtype=float)
            kind = next((k[:-1] for k, ns in self.names.items() if n in ns), "")
            fin = v[np.isfinite(v)]
            lo, hi = (f"{fin.min():.6g}", f"{fin.max():.6g}") if fin.size else ("", "")
            rows.append(f"<tr><td>{html.escape(n)}</td><td>{html.escape(kind)}</td>"
                        f"<td>{html.escape(self.units.get(n) or '')}</td><td>{v[0]:.6g}</td><td>{v[-1]:.6g}</td>"
                        f"<td>{lo}</td><td>{hi}</td></tr>")
        h = "" if self.h is None else f", h = {self.h:g} s"
        head = (f"<b>SimulationResult</b> {html.escape(self.model)}: {html.escape(str(self.method))}{h}, "
                f"{len(self.t)} points, t = {self.t[0]:g} … {self.t[-1]:g} s, {self.cost.get('steps', 0)} steps")
        notes = "".join(f"<li>{html.escape(x)}</li>" for x in self.notes)
        return (f"<div>{head}<table><thead><tr><th>name</th><th>kind</th><th>unit</th><th>first</th>"
                f"<th>last</th><th>min</th><th>max</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
                + (f"<ul>{notes}</ul>" if notes else "") + "</div>")


# ---------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------

@dataclass
class _Input:
    name: str
    const: Optional[float] = None
    traced: Any = None       # SX expression of the time symbol
    sampled: Optional[Callable] = None
    fn: Any = None
    key: Any = None          # the traced expression's serialisation (the memo key of its Function)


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


def _parameter_vector(s: System, delay_system: System, params, notes):
    """The model's parameter values with ``params`` (name -> number) in their place.

    A parameter that sets a delay time is refused (``delay_system``: the model before its delays were
    approximated): the exact-delay histories, the register buffers and the approximants are sized or
    built from the delay times of the model's own values.
    """
    p = s.p0.copy()
    if not params:
        return p
    unknown = [n for n in params if n not in s.p_names]
    if unknown:
        raise ModelError(f"params: {', '.join(repr(n) for n in unknown)} "
                         f"{'is' if len(unknown) == 1 else 'are'} not parameter(s) of model {s.name!r} "
                         f"(parameters: {', '.join(s.p_names) or 'none'})" + _suggest(unknown[0], s.p_names))
    ds = delay_system
    sets_delay = {}
    for k, idx in enumerate(ds.delay_parameters()):
        for j in sorted(idx):
            sets_delay.setdefault(ds.p_names[j], []).append(ds.d_names[k])
    changed = []
    for name, val in params.items():
        v = _as_real(val)
        if v is None or not math.isfinite(v):
            raise ModelError(f"params: the value of parameter {name!r} must be a finite number; got {val!r}")
        i = s.p_names.index(name)
        if v == p[i]:
            continue
        if name in sets_delay:
            raise DelayError(f"params: parameter {name!r} sets the delay time of "
                             f"{', '.join(repr(d) for d in sets_delay[name])}, whose history (or approximant) is "
                             "built for the model's own value; build the model with that value instead (e.g. "
                             "ls.load_model(..., " + name + "=...) or a new Model)")
        changed.append(f"{name} = {v:g} (model: {p[i]:g})")
        p[i] = v
    if changed:
        notes.append("parameters: " + ", ".join(changed))
    return p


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
        if callable(v):
            ex = _trace(v, tsym)
            if ex is not None and ex.is_constant():
                out.append(_Input(n, const=_finite(float(ca.DM(ex)), f"input {n!r}")))
            elif ex is not None:
                key = ex.serialize()
                fn = _memo(s, "input_fn", (i, key), lambda: _input_function(i, n, tsym, ex), 32)
                out.append(_Input(n, traced=ex, fn=fn, key=key))
            else:
                out.append(_Input(n, sampled=v))
        else:
            out.append(_Input(n, const=_finite(v, f"input {n!r}")))
    return out, tsym


_T_NAME = "t@lpre_sym"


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
    maps = fn.__dict__.setdefault("_lpre_maps", {})
    F = maps.get(n)
    if F is None:
        if len(maps) >= 8:
            maps.pop(next(iter(maps)))
        F = maps[n] = fn.map(n)
    return F


def _eval_scalar(fn, times: np.ndarray) -> np.ndarray:
    """A scalar Function of t at every point of ``times``: its memoised map, called on numpy's memory
    through a buffer of its own (no element-wise conversion to DM, about half the time of a plain call)."""
    a = np.ascontiguousarray(times, dtype=float).ravel()
    out = np.empty(a.size)
    if a.size:
        buf, run = _mapped(fn, a.size).buffer()
        buf.set_arg(0, memoryview(a))
        buf.set_res(0, memoryview(out))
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
    if inp.fn is not None:
        return _eval_scalar(inp.fn, times)
    f = inp.sampled
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vals = np.asarray(f(times), float)
        if vals.shape != times.shape:
            raise ValueError
    except Exception:  # noqa: BLE001 - a scalar-only callable: evaluate point by point
        vals = np.array([float(f(float(ti))) for ti in times.ravel()]).reshape(times.shape)
    if not np.all(np.isfinite(vals)):
        i = int(np.flatnonzero(~np.isfinite(vals.ravel()))[0])
        raise ModelError(f"input {inp.name!r} is {vals.ravel()[i]} at t = {times.ravel()[i]:g}; "
                         "give a finite input")
    return vals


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
        return _memo(s, "input_u_of_t", key, build, 32), False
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


# ---------------------------------------------------------------------------
# start point and checks
# ---------------------------------------------------------------------------

def _start(s: System, start):
    x0, z0, u0 = s.x0.copy(), s.z0.copy(), s.u0.copy()
    if start is None:
        return x0, z0, u0
    if hasattr(start, "x") and hasattr(start, "z") and hasattr(start, "system"):
        vals = start.as_dict() if hasattr(start, "as_dict") else dict(start.values)
    elif isinstance(start, Mapping):
        vals = dict(start)
        pool = s.x_names + s.z_names + s.u_names
        bad = [n for n in vals if n not in pool]
        if bad:
            raise ModelError(f"start: {', '.join(repr(b) for b in bad)} not a state, algebraic variable or input "
                             f"of model {s.name!r}" + _suggest(bad[0], pool))
    else:
        raise ModelError(f"start must be a dict of values by name or an OperatingPoint, got {type(start).__name__}")
    for names, arr in ((s.x_names, x0), (s.z_names, z0), (s.u_names, u0)):
        for i, n in enumerate(names):
            if n in vals:
                arr[i] = check_real(vals[n], f"start[{n!r}]", "simulate", error=ModelError)
    return x0, z0, u0


def _jacobian_eigs(s: System, x0, z0, u0, p, idx=None):
    """Eigenvalues of the undelayed model linearised at the start point, z eliminated by the core
    (of the diagonal block of states ``idx`` when given); None where the matrix is not finite,
    LinAlgError where dg/dz is singular."""
    A, ok = kernels(s).state_matrix(x0, z0, u0, p)
    if not ok:
        raise np.linalg.LinAlgError(f"model {s.name!r}: the algebraic Jacobian is singular at the start point")
    if not np.all(np.isfinite(A)):
        return None
    if idx is not None:
        A = A[np.ix_(idx, idx)]
    return np.linalg.eigvals(A) if A.size else np.zeros(0, complex)


def _fmt(lam):
    lam = complex(lam)
    return f"{lam.real:.4g}" if lam.imag == 0 else f"{lam.real:.4g}{lam.imag:+.4g}j"


def _step_check(s, method_name, h, x0, z0, u0, p, notes, substeps=None, *, stacklevel=4):
    """Warn (StepSizeWarning) and note the eigenvalues a fixed step h treats wrongly (paper 2).

    The messages are memoised per (model, method, h, start point, substeps): a repeated run with
    nothing changed costs a dictionary lookup."""
    key = (method_name, float(h), *(np.asarray(v, float).tobytes() for v in (x0, z0, u0, p)),
           repr(sorted((substeps or {}).items())))
    msgs = _memo(s, "step_check", key, lambda: _step_messages(s, method_name, h, x0, z0, u0, p, substeps))
    for note, warning in msgs:
        notes.append(note)
        if warning is not None:
            warnings.warn(warning, StepSizeWarning, stacklevel=stacklevel)


def _step_messages(s, method_name, h, x0, z0, u0, p, substeps):
    out = []
    if substeps:
        # multirate: each group's diagonal block against its own step, the rest against h
        taken = []
        for prefix, k in substeps.items():
            idx = [i for i, n in enumerate(s.x_names) if n.startswith(prefix) and i not in taken]
            taken += idx
            out += _step_check_block(s, method_name, h / k, x0, z0, u0, p, idx, f" (states {prefix}*, h/{k})")
        rest = [i for i in range(s.nx) if i not in taken]
        if rest:
            out += _step_check_block(s, method_name, h, x0, z0, u0, p, rest, " (the other states)")
        out.append(("multirate step check: diagonal blocks of the Jacobian only", None))
        return tuple(out)
    return tuple(_step_check_block(s, method_name, h, x0, z0, u0, p, None, ""))


def _step_check_block(s, method_name, h, x0, z0, u0, p, idx, where):
    try:
        eigs = _jacobian_eigs(s, x0, z0, u0, p, idx)
    except np.linalg.LinAlgError:
        return [("step check skipped: the algebraic Jacobian is singular at the start point", None)]
    if eigs is None or eigs.size == 0:
        return []
    # the classification at this h is one vectorised evaluation; the advice (largest stable step,
    # a scan per eigenvalue) only when there is something to report
    tab = _method(method_name)
    inside = np.asarray(tab.stable(h * eigs), dtype=bool)
    unstable = eigs.real > 0
    if not np.any(~unstable & ~inside) and not np.any(unstable & inside):
        return []
    adv = step_advice(eigs, method=method_name)
    chk = adv.check(h)
    msgs = []
    if chk.outside_stability:
        msgs.append(f"h = {h:g}: h·λ of eigenvalue(s) {', '.join(_fmt(v) for v in chk.outside_stability)} lies "
                    f"outside the stability region of {adv.method.label}: the transient will show a numerical "
                    f"instability that looks physical; the largest stable step is h = {adv.h_stable:.4g}")
    if chk.hidden_unstable:
        msgs.append(f"h = {h:g}: the unstable eigenvalue(s) {', '.join(_fmt(v) for v in chk.hidden_unstable)} "
                    f"fall inside the stability region of {adv.method.label}: the physically unstable system will "
                    "look stable; use a smaller step or a method whose region does not reach into the right "
                    f"half-plane (largest stable step for the stable eigenvalues h = {adv.h_stable:.4g})")
    return [(m + where, f"model {s.name!r}{where}: {m}") for m in msgs]


# ---------------------------------------------------------------------------
# the public function
# ---------------------------------------------------------------------------

def _real(v, name, *, positive=False, nonneg=False, allow_none=False):
    """:func:`~lpre_sym.errors.check_real` for simulate, a plain finite float let through at once."""
    if type(v) is float and v - v == 0.0 and (v > 0.0 if positive else v >= 0.0 if nonneg else True):
        return v
    return check_real(v, name, "simulate", positive=positive, nonneg=nonneg, allow_none=allow_none)


def _int(v, name, minimum):
    """:func:`~lpre_sym.errors.check_int` for simulate, a plain int let through at once."""
    if type(v) is int and v >= minimum:
        return v
    return check_int(v, name, "simulate", minimum=minimum)


def simulate(model, t_end, *, method="euler", h=1e-3, inputs=None, delays=None, step_lag=(), substeps=None,
             t_out=None, start=None, past=None, t0=0.0, jit=False, rtol=1e-6, atol=1e-8, warn=True,
             newton_iters=4, newton_tol=1e-8, max_steps=1_000_000, h_min=None, f_max=50.0,
             delay_history="dense", params=None) -> SimulationResult:
    """Simulate a transient.

    Parameters
    ----------
    model : Model
    t_end : float
        End time (s).
    method : str, keyword-only
        ``"euler"``, ``"rk2"``, ``"heun"``, ``"rk4"``, ``"merson"``, ``"rk2-pc"`` (fixed step),
        the multistep methods ``"ab2"``, ``"ab3"``, ``"ab4"``, ``"implicit-euler"``,
        ``"trapezoid"``, ``"bdf2"`` (fixed step, delay-free models, ``jit=True`` too; see
        :mod:`lpre_sym.multistep`),
        ``"bs32"`` (fixed step), ``"merson-adaptive"`` (Merson with error control), ``"bs32-adaptive"``
        (Bogacki–Shampine 3(2) with error control), ``"cvodes"`` (ODEs),
        ``"idas"`` (DAEs and ODEs).
    h : float, keyword-only
        The fixed step; the first step of the adaptive methods; the default
        output spacing of the integrators.
    inputs : dict, keyword-only
        ``name -> number or callable(t)``. A callable is traced with a CasADi
        symbol when it accepts one (``np.sin``, ``lambda t: 1 + 0.1*ca.sin(t)``)
        so that integrators see the exact input; otherwise it is sampled
        (at the stage times for fixed-step methods, on a grid of spacing
        ``h/10`` linearly interpolated otherwise) with an
        :class:`~lpre_sym.errors.InputSamplingWarning` and a note.
    delays : None or approximant spec, keyword-only
        None: exact delays, simulated as a delay differential equation
        (:mod:`lpre_sym.dde`: a numeric Hermite history, steps landing on the
        breaking points, so the method keeps its order with τ off the step
        grid) by every fixed-step method and by the adaptive methods.
        A spec (``"pade:4"``, ``"auto"``, a dict by delay name): the model is
        first passed through :func:`lpre_sym.transform.approximate`.
    step_lag : sequence of str or dict, keyword-only
        Algebraic variables that take the previous step's value (paper 2's
        step-lagging), fixed-step methods only.
    substeps : dict, keyword-only
        ``{prefix: k}`` multirate integration (fixed-step methods only).
    t_out : array_like, keyword-only
        Output times (within [t0, t_end]); default: every step of a fixed-step
        run, the accepted steps of ``"merson-adaptive"``, a grid of spacing
        ``h`` for the integrators. Fixed-step values are linearly
        interpolated onto ``t_out`` (noted); a fixed-step run stores only the
        steps next to the output times while it runs (its memory does not
        grow with the number of steps), and ``status`` then holds, per output
        time, the largest code of the steps since the previous one.
    start : dict or OperatingPoint, keyword-only
        Start values by name (states, algebraic guesses, inputs' held values).
    past : callable or dict, keyword-only
        The past of the delayed expressions (see
        :meth:`lpre_sym.stepper.Stepper.initial_history`); default constant.
    t0 : float, keyword-only
    jit : bool, keyword-only
        Compile the step to C (:func:`lpre_sym.codegen.jit_stepper`); states,
        algebraic variables and outputs (delay-dependent ones included) come
        from the compiled loop. The stepper, the step check and the compiled
        library are memoised per model, method, h and options, the inputs'
        Functions by their structure, and the exact-delay runs' plans (breaking
        points, start point, the C loop's arguments) by the call's values, all
        on the model's frozen system (an edited model starts afresh), so a
        repeated call costs little more than the C loop.
        With exact delays (h at most the shortest delay): the delay step and,
        for a constant past, the whole fixed-step loop with its Hermite
        history (:mod:`lpre_sym.dde`); with the adaptive methods the whole
        loop (step control, landing on ``t_out`` and breaking points, the
        history, the output) in C, taking the same steps as ``jit=False``.
    rtol, atol : float, keyword-only
        Tolerances of the adaptive methods and the integrators.
    warn : bool, keyword-only
        Run the step-size check before a fixed-step run.
    newton_iters, newton_tol : keyword-only
        The unrolled Newton iterations for the algebraic variables.
    max_steps : int, keyword-only
        Step budget of ``"merson-adaptive"``.
    h_min : float, keyword-only
        Smallest step of ``"merson-adaptive"`` (default ``1e-12·max(1, |t_end|)``).
    f_max : float, keyword-only
        With ``delays="auto"``: the band (Hz) whose modes the approximants
        must reproduce (see :func:`lpre_sym.approximate`).
    delay_history : "dense" or "register", keyword-only
        Exact delays in a fixed-step run: ``"dense"`` (default) the delay
        differential equation of :mod:`lpre_sym.dde`; ``"register"`` the
        shift registers inside the step (:func:`lpre_sym.stepper.build_stepper`),
        which the C code and co-simulation FMUs compile by default, to
        compare with them; it loses order when a delay is not a multiple of
        h. ``codegen``/``fmu`` with ``delay_history="dense"`` compile the
        dense one, step for step.
    params : dict, keyword-only
        ``name -> number``: parameter values for this run in place of the
        model's, without rebuilding it (the step, its compiled library and
        the step check are the model's, called with these values; the
        result's ``notes`` list the values changed). A parameter that sets a
        delay time is refused (``DelayError``): the delay's history or
        approximant is built for the model's own value.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        A value became NaN/Inf (the message gives time, step and the first
        variable; ``.result`` holds the transient up to there), the adaptive
        step collapsed, or an integrator failed.
    DelayError
        Exact delays with an integrator (use an adaptive method, or pass ``delays=SPEC``).
    ModelError, SpecError
        Unknown input names, bad options.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> from lpre_sym.simulate import simulate
    >>> m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 1.0)
    >>> m.ode(x, (u - x) / 0.1)
    >>> res = simulate(m, 1.0, method="rk4", h=1e-3)
    >>> round(float(res["x"][-1]), 6) == round(1 - math.exp(-10), 6)
    True

    The same model with another time constant, without rebuilding it:

    >>> m2 = ls.Model("lag2"); x2 = m2.state("x", 0.0); T = m2.parameter("T", 0.1)
    >>> m2.ode(x2, (1.0 - x2) / T)
    >>> res = simulate(m2, 1.0, method="rk4", h=1e-3, params={"T": 0.5})
    >>> round(float(res["x"][-1]), 6) == round(1 - math.exp(-2), 6), res.notes[-1]
    (True, 'parameters: T = 0.5 (model: 0.1)')
    """
    if not isinstance(model, Model):
        raise ModelError(f"simulate expects an lpre_sym Model, got {type(model).__name__}")
    if delay_history not in ("dense", "register"):
        raise SpecError(f"delay_history must be 'dense' or 'register'; got {delay_history!r}")
    mname = str(method).strip().lower() if isinstance(method, str) else method
    if not isinstance(mname, str) or mname not in _ALL_METHODS:
        raise SpecError(f"unknown simulation method {method!r}; valid: "
                        f"{', '.join(FIXED_METHODS + ADAPTIVE_METHODS + INTEGRATORS)}")
    who = "simulate"
    t0 = _real(t0, "t0")
    t_end = _real(t_end, "t_end")
    if not t_end > t0:
        raise SpecError(f"`t_end` must be after t0 = {t0:g}; got {t_end:g}")
    h = _real(h, "h", positive=True)
    rtol, atol = _real(rtol, "rtol", positive=True), _real(atol, "atol", nonneg=True)
    newton_iters = _int(newton_iters, "newton_iters", 0)
    newton_tol = _real(newton_tol, "newton_tol", positive=True)
    max_steps = _int(max_steps, "max_steps", 1)
    h_min = None if h_min is None else _real(h_min, "h_min", positive=True, allow_none=True)
    f_max = _real(f_max, "f_max", positive=True)
    for flag, val in (("jit", jit), ("warn", warn)):
        if not isinstance(val, (bool, np.bool_)):
            raise SpecError(f"{who}: `{flag}` must be True or False; got {val!r}")
    inputs = check_mapping(inputs, "inputs", who, error=ModelError) or None
    params = check_mapping(params, "params", who, error=ModelError) or None
    notes: List[str] = []
    delay_system = model.system() if params else None
    if delays is not None:
        from .transform import approximate

        if model.delays:
            model = approximate(model, delays, f_max=f_max)
            notes.append(f"delays replaced by approximants: {model.meta.get('approximation', delays)}")
        else:
            notes.append("delays= ignored: the model has no delays")
    s = model.system()
    if mname not in FIXED_METHODS:
        if s.nd and mname in INTEGRATORS:
            raise DelayError(f"model {s.name!r} has delays ({', '.join(s.d_names)}): method {mname!r} does not "
                             "support exact delays; use method='merson-adaptive' or 'bs32-adaptive' (exact delays "
                             "with error control), pass delays=SPEC (e.g. delays='pade:4') to simulate an "
                             "approximated model, or use a fixed-step method")
        if step_lag or substeps:
            raise SpecError(f"step_lag and substeps are fixed-step features; method {mname!r} does not take them")
    if mname == "cvodes" and s.nz:
        raise SpecError(f"model {s.name!r} has algebraic variables ({', '.join(s.z_names)}): CVODES integrates "
                        "ODEs only; use method='idas'")
    x0, z0, u_start = _start(s, start)
    ins, tsym = _parse_inputs(s, inputs, u_start)
    u0 = np.array([i.const if i.const is not None else _sample(i, np.array([t0]))[0] for i in ins]) if ins \
        else np.zeros(0)
    p = _parameter_vector(s, delay_system, params, notes) if params else s.p0.copy()
    if t_out is not None:
        try:
            t_out = np.asarray(t_out, float).ravel()
        except (TypeError, ValueError):
            raise SpecError(f"{who}: `t_out` must be an array of times; got {t_out!r}") from None
        if t_out.size == 0 or not np.isfinite(t_out).all() or (t_out[1:] <= t_out[:-1]).any():
            raise SpecError("`t_out` must be a non-empty increasing array of finite times")
        if t_out[0] < t0 - 1e-12 or t_out[-1] > t_end + 1e-9 * max(1, abs(t_end)):
            raise SpecError(f"`t_out` must lie within [t0, t_end] = [{t0:g}, {t_end:g}]")
    if mname in FIXED_METHODS:
        # the exact-delay path sizes its history and output itself (dde.check_memory)
        exact_delays = bool(s.nd and delay_history == "dense" and not substeps
                            and h <= float(np.min(s.tau0)) * (1 + 1e-12)
                            and isinstance(_method(mname), ButcherTableau))
        _check_run_size(s, mname, h, t0, t_end, t_out, exact_delays)
    names = {kind: list(ns) for kind, ns in _names(s)}
    sampled = [i.name for i in ins if i.sampled is not None]
    if mname in FIXED_METHODS:
        if sampled:
            msg = (f"input(s) {', '.join(sampled)} could not be traced with a CasADi symbol: sampled at the "
                   "stage times of each step")
            notes.append(msg)
            warnings.warn(msg, InputSamplingWarning, stacklevel=2)
        if not isinstance(_method(mname), ButcherTableau):
            return _multistep(model, s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, step_lag, substeps, past,
                              jit, warn, newton_iters, newton_tol, notes, names)
        return _fixed(model, s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, step_lag, substeps, past, jit,
                      warn, newton_iters, newton_tol, notes, names, delay_history)
    ufun, interp = _u_function(s, ins, tsym, t0, t_end, h / 10)
    if interp:
        msg = (f"input(s) {', '.join(sampled)} could not be traced with a CasADi symbol: sampled every "
               f"{h / 10:g} s and linearly interpolated")
        notes.append(msg)
        warnings.warn(msg, InputSamplingWarning, stacklevel=2)
    if mname in ADAPTIVE_METHODS and (s.nd or mname != "merson-adaptive"):
        from .dde import run_adaptive

        return run_adaptive(s, mname, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past, newton_iters,
                            newton_tol, max_steps, h_min, notes, names, jit=jit)
    z0 = consistent_z(s, x0, z0, u0, p)
    if mname == "merson-adaptive":
        return _adaptive(s, h, ufun, x0, z0, p, t0, t_end, t_out, rtol, atol, newton_iters, newton_tol,
                         max_steps, h_min, notes, names)
    return _integrator(s, mname, h, ufun, x0, z0, p, t0, t_end, t_out, rtol, atol, notes, names)


def _names(s: System):
    """The result's name lists by kind (each result gets its own copies)."""
    return s.cached("simulate.names", lambda: (("states", s.x_names), ("algebraics", s.z_names),
                                               ("outputs", s.y_names), ("inputs", s.u_names)))


# ---------------------------------------------------------------------------
# fixed step
# ---------------------------------------------------------------------------

_MISSING = object()


def _memo(s: System, table: str, key, build, size: int = 8):
    """``build()`` memoised on the System under ``key`` (the last ``size`` keys of ``table`` kept):
    steppers, step checks and compiled libraries are derived from (model, method, h, options) only.
    The memo lives on the System, which the model rebuilds when it is edited: an edited model never sees
    a value built for its old equations or values."""
    cache = s.cached(("lru", table), OrderedDict)
    val = cache.get(key, _MISSING)
    if val is not _MISSING:
        cache.move_to_end(key)
        return val
    val = build()
    cache[key] = val
    while len(cache) > size:
        cache.popitem(last=False)
    return val


def _cached_stepper(s, mname, h, *, step_lag, substeps, newton_iters, newton_tol, input_mode):
    key = (mname, float(h), repr(step_lag), repr(sorted((substeps or {}).items())), int(newton_iters),
           float(newton_tol), input_mode)
    if not isinstance(_method(mname), ButcherTableau):
        from .multistep import multistep_stepper

        return _memo(s, "stepper", key, lambda: multistep_stepper(
            s, mname, h, newton_iters=newton_iters, newton_tol=newton_tol, input_mode=input_mode))
    return _memo(s, "stepper", key, lambda: build_stepper(
        s, mname, h, delays="exact", step_lag=step_lag, substeps=substeps, newton_iters=newton_iters,
        newton_tol=newton_tol, input_mode=input_mode))


MAX_STEPS = 10**9   # most steps of one fixed-step run
_ALWAYS_FITS = 64 * 1024   # bytes of output below which the memory is not probed (a Python process has more)


def _check_run_size(s, mname, h, t0, t_end, t_out, exact_delays=False):
    """Refuse, before any work, a fixed-step run with no step, too many steps, or an output that
    cannot fit in memory (the points stored times the values per point, 8 bytes each)."""
    from .errors import memory_budget, size_text

    span = t_end - t0
    steps = math.ceil(span / h - 1e-9) if math.isfinite(span / h) else math.inf
    if steps < 1:
        raise SpecError(f"simulate: t_end - t0 = {span:g} s is below one step h = {h:g} s (it gives no step): "
                        "use a smaller h or a later t_end")
    if exact_delays and math.isfinite(steps):
        return
    if steps > MAX_STEPS:
        raise SpecError(f"simulate: t_end - t0 = {span:g} s at h = {h:g} s is {steps:.3g} steps, more than the "
                        f"limit of {MAX_STEPS:.0e} for method {mname!r}: use a larger h, a shorter run, or an "
                        "adaptive method (method='merson-adaptive')")
    stored = steps + 1 if t_out is None else min(steps + 1, 2 * len(t_out))
    nbytes = 8.0 * stored * (s.nx + s.nz + s.ny + 1)
    if nbytes <= _ALWAYS_FITS:   # (the probe reads /proc/meminfo: more than a short run's whole C loop)
        return
    budget = memory_budget()
    if nbytes > budget:
        raise SimulationError(
            f"simulate: model {s.name!r} over {steps:.3g} steps stores {stored:.3g} points of "
            f"{s.nx + s.nz + s.ny} values ({size_text(nbytes)}), more than the {size_text(budget)} available: "
            "pass t_out= with fewer output times (only the points around them are kept), "
            "a larger h, or a shorter run")


def _stored_points(n_steps, t0, h, t_out):
    """The grid points (0..n_steps) a run must keep: all (None), or those around each of ``t_out``."""
    if t_out is None:
        return None
    pos = (np.asarray(t_out, float) - t0) / h
    lo = np.clip(np.floor(pos + 1e-9), 0, n_steps).astype(np.int64)
    on = np.abs(pos - lo) <= 1e-9
    hi = np.minimum(lo + 1, n_steps)
    return np.unique(np.concatenate([lo, hi[~on]]))


def _fixed(model, s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, step_lag, substeps, past, jit, warn,
           newton_iters, newton_tol, notes, names, delay_history="dense"):
    n_steps = int(math.ceil((t_end - t0) / h - 1e-9))
    if abs(n_steps * h - (t_end - t0)) > 1e-9 * max(1.0, abs(t_end)):
        notes.append(f"t_end - t0 = {t_end - t0:g} is not a multiple of h = {h:g}: the run ends at "
                     f"t = {t0 + n_steps * h:.12g}")
    varying = any(i.const is None for i in ins)
    dense = delay_history == "dense"
    if s.nd and dense and not substeps and h <= float(np.min(s.tau0)) * (1 + 1e-12):
        from .dde import simulate_fixed

        return simulate_fixed(s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, step_lag, past, warn,
                              newton_iters, newton_tol, notes, names, jit=jit)
    if s.nd and dense and not substeps:
        notes.append(f"h = {h:g} is longer than the shortest delay ({float(np.min(s.tau0)):g} s): shift-register "
                     "history with extrapolated stencils; with h at most the shortest delay the run is a delay "
                     "differential equation that keeps the method's order")
    stepper = _cached_stepper(s, mname, h, step_lag=step_lag, substeps=substeps,
                              newton_iters=newton_iters, newton_tol=newton_tol,
                              input_mode="stages" if varying else "hold")
    notes.extend(stepper.notes)
    # consistent start: algebraic variables solved with the delays' values at t0
    hist_tmp = stepper.initial_history(x0, z0, u0, p, past, t0=t0)
    d0 = stepper.delays_at(hist_tmp, t0)
    z0 = consistent_z(s, x0, z0, u0, p, d0)
    if warn:
        _step_check(s, mname, h, x0, z0, u0, p, notes, substeps)
    hist0 = stepper.initial_history(x0, z0, u0, p, past, t0=t0)
    ncol = stepper.n_ucols

    def u_block(a, b):
        """Inputs of steps a..b-1: one row per step, column j*nu + i the input i at stage time j."""
        times = t0 + h * np.arange(a, b)[None, :] + h * stepper.u_times[:, None]   # ncol x (b - a)
        blk = np.zeros((b - a, ncol, s.nu))
        for i, inp in enumerate(ins):
            blk[:, :, i] = _sample(inp, times).T
        return blk.reshape(b - a, ncol * s.nu)

    # the stored points: every step, or only those t_out needs (decimation while running)
    pts = _stored_points(n_steps, t0, h, t_out)
    n_pts = n_steps + 1 if pts is None else pts.size
    X = np.empty((n_pts, s.nx))
    Z = np.empty((n_pts, s.nz))
    Y = np.empty((n_pts, s.ny))
    S = np.zeros(n_pts, dtype=np.intc)
    first = 1 if pts is None or pts[0] == 0 else 0   # row of the first point a step produces
    if first:
        X[0], Z[0], Y[0] = x0, z0, _outputs_at(s, x0, z0, u0, p, d0)
    keep = None if pts is None else pts[first:] - 1
    out = (X[first:], Z[first:], Y[first:], S[first:])
    uc = u0 if not varying else None
    ub = u_block if varying else None
    if jit:
        done, last, hist_end = _run_jit(stepper, x0, hist0, p, t0, n_steps, keep, uc, ub, out, notes)
    else:
        done, last, hist_end = _run_mapaccum(stepper, x0, hist0, p, t0, n_steps, keep, uc, ub, out)
    t_pts = t0 + h * (np.arange(n_steps + 1) if pts is None else pts)
    cost = stepper.run_cost(done, hist_end)   # a multistep stepper counts its starter steps in the history
    notes.extend(stepper.run_notes(hist_end))

    def build(upto):
        vals = dict(zip(s.x_names, X[:upto].T))
        vals.update(zip(s.z_names, Z[:upto].T))
        vals.update(zip(s.y_names, Y[:upto].T))
        for i, inp in enumerate(ins):
            vals[s.u_names[i]] = _sample(inp, t_pts[:upto])
        return vals

    if last is not None:
        k = done - 1  # step k produced point k+1
        col = k + 1
        culprit, value = "a state before its physical limits", float("nan")
        for names_, arr in zip((s.x_names, s.z_names, s.y_names), last):
            nf = [(n, arr[i]) for i, n in enumerate(names_) if not np.isfinite(arr[i])]
            if nf:
                culprit, value = repr(nf[0][0]), nf[0][1]
                break
        upto = col if pts is None else int(np.searchsorted(pts, col))
        st_part = S[1:upto].astype(float) if pts is None else S[:upto].astype(float)
        part = SimulationResult(t_pts[:upto], build(upto), names, {**cost, "steps": k}, mname, h, notes,
                                st_part, s.name)
        raise SimulationError(
            f"model {s.name!r}: the transient became non-finite at t = {t0 + col * h:.6g} (step {k + 1} of "
            f"{n_steps}, method {mname}, h = {h:g}): {culprit} is {value}. "
            "Check the step against the stability limit (lpre_sym.methods.step_advice) and the model's domain; "
            "the result up to there is in the exception's .result", part)
    if pts is None:
        status = S[1:].astype(float)
    else:
        # per output time: the largest code of the steps since the previous output time
        pos = (t_out - t0) / h
        ceil_pt = np.minimum(np.ceil(pos - 1e-9), n_steps).astype(np.int64)
        c = np.searchsorted(pts, ceil_pt)
        cs = np.concatenate([[0], np.cumsum(S >= 1)])
        prev = np.concatenate([[-1], c[:-1]])
        status = (cs[c + 1] - cs[prev + 1] > 0).astype(float)
    nb = int(np.count_nonzero(status == 1))
    if nb:
        first_t = float((t_pts[1:] if pts is None else t_out)[int(np.flatnonzero(status == 1)[0])])
        where = "step(s)" if pts is None else "output interval(s)"
        what = (f"of {stepper.method.label} (its step equations and algebraic variables)"
                if getattr(stepper.method, "implicit", False) else "for the algebraic variables")
        msg = (f"the {newton_iters} Newton iterations {what} did not converge in {nb} {where} "
               f"(first at t = {first_t:.6g}); raise newton_iters or reduce h")
        notes.append(msg)
        warnings.warn(f"model {s.name!r}: {msg}", LpreWarning, stacklevel=3)
    vals = build(n_pts)
    t = t_pts
    if t_out is not None:
        vals = {n: np.interp(t_out, t_pts, v) for n, v in vals.items()}
        on_grid = _on_grid(t_out, t0, h)
        if not on_grid:
            notes.append("t_out is off the step grid: values linearly interpolated between steps")
        t = t_out
    return SimulationResult(t, vals, names, cost, mname, h, notes, status, s.name)


def _on_grid(t_out, t0, h) -> bool:
    """Every output time on the step grid: ``np.allclose(k, round(k), atol=1e-9)`` for ``k = (t_out - t0) / h``
    (finite), without allclose's generality (a tenth of its time)."""
    k = (t_out - t0) / h
    r = np.round(k)
    return bool(np.all(np.abs(k - r) <= 1e-9 + 1e-5 * np.abs(r)))


def _outputs_at(s, x, z, u, p, d):
    if s.ny == 0:
        return np.zeros(0)
    return np.array(kernels(s).outputs(x, z, u, p, d)).ravel()


def _chunk_fun(stepper: Stepper, n_in: int):
    """The step iterated n_in times (mapaccum). Building one mapaccum costs O(N) and nesting them
    is slower still, so long runs call this chunk repeatedly (a Python loop over chunks, not steps)."""
    cache = stepper.__dict__.setdefault("_chunks", {})
    if n_in not in cache:
        cache[n_in] = stepper.step.mapaccum("steps", n_in, 2)
    return cache[n_in]


def _mat(v, rows, cols):
    """A CasADi result as a (rows, cols) array, also when rows == 0."""
    if rows == 0:
        return np.zeros((0, cols))
    a = v.full() if isinstance(v, ca.DM) else np.array(v, dtype=float)   # .full() is the fast copy
    return a.reshape(rows, cols, order="F") if a.shape != (rows, cols) else a


_CHUNK_STEPS = 2000


def _store(keep, a, stop, src, dst, S, So):
    """Copy the kept steps among a..a+stop-1 of one chunk (src: (n, n_in) arrays) into dst rows;
    So[row] gets the largest code of the steps since the previous kept one."""
    if keep is None:
        for A, D in zip(src, dst):
            D[a:a + stop] = A[:, :stop].T
        So[a:a + stop] = S[:stop]
        return
    lo, hi = np.searchsorted(keep, [a, a + stop])
    sel = keep[lo:hi] - a
    for A, D in zip(src, dst):
        D[lo:hi] = A[:, sel].T
    seg = np.searchsorted(keep, np.arange(a, a + stop))
    ok = seg < keep.size
    np.maximum.at(So, seg[ok], S[:stop][ok].astype(So.dtype))


def _run_mapaccum(stepper: Stepper, x0, hist0, p, t0, n, keep, u_const, u_block, out):
    """Step with CasADi's mapaccum in chunks, storing only ``keep`` (see ``_fixed``); returns
    (steps done, (x, z, y) of the failing step or None, the history after the last step done)."""
    n_in = max(1, min(n, _CHUNK_STEPS, _CHUNK_DOUBLES // max(1, stepper.nhist)))
    F = _chunk_fun(stepper, n_in)
    nu, ncol = stepper.nu, stepper.n_ucols
    Xo, Zo, Yo, So = out
    x, hist = x0, hist0
    for a in range(0, n, n_in):
        m = min(n_in, n - a)
        if u_block is None:
            Um = np.repeat(np.asarray(u_const, float).reshape(nu, 1), n_in, 1) if nu else np.zeros((0, n_in))
        else:
            blk = u_block(a, a + m)
            if m < n_in:  # pad the last chunk; the extra steps are discarded
                blk = np.vstack([blk, np.repeat(blk[-1:], n_in - m, 0)])
            # the nu x ncol matrix of each step, steps side by side
            Um = blk.reshape(n_in, ncol, nu).transpose(2, 0, 1).reshape(nu, n_in * ncol)
        tk = t0 + stepper.h * np.arange(a, a + n_in)
        with np.errstate(all="ignore"):
            Xc, Hc, Zc, Sc, Yc = F(x, hist, Um, p, tk.reshape(1, -1))
        Xm, Zm, Ym = _mat(Xc, stepper.nx, n_in), _mat(Zc, stepper.nz, n_in), _mat(Yc, stepper.ny, n_in)
        Sm = np.array(Sc, dtype=float).ravel()[:m]
        bad = np.flatnonzero(Sm >= 2)
        stop = int(bad[0]) + 1 if bad.size else m
        _store(keep, a, stop, (Xm, Zm, Ym), (Xo, Zo, Yo), Sm, So)
        Hm = _mat(Hc, stepper.nhist, n_in)
        if bad.size:
            j = stop - 1
            return a + stop, (Xm[:, j], Zm[:, j], Ym[:, j]), Hm[:, j]
        x = Xm[:, m - 1] if stepper.nx else x
        hist = Hm[:, m - 1] if stepper.nhist else hist
    return n, None, np.asarray(hist, float).ravel()


def _jit_for(stepper):
    """The compiled library of a stepper, built (or loaded from the disk cache) once per stepper."""
    js = stepper.__dict__.get("_jit")
    if js is None:
        try:
            from .codegen import jit_stepper
        except ImportError as exc:
            raise CompilerError(f"jit=True needs lpre_sym.codegen.jit_stepper, which is not available ({exc}); "
                                "run with jit=False") from None
        js = stepper.__dict__["_jit"] = jit_stepper(stepper)
    return js


def _run_jit(stepper, x0, hist0, p, t0, n, keep, u_const, u_block, out, notes):
    compiled = _jit_for(stepper)
    p = np.asarray(p, float)
    for name, val in compiled.frozen.items():
        if p[list(stepper.p_names).index(name)] != val:
            raise SpecError(f"parameter {name!r} sets a delay time and is frozen in the compiled step at {val}; "
                            "run with jit=False to change it")
    hist_end = np.zeros(compiled.nhist)
    _, _, _, _, done, last = compiled.run_sampled(x0, hist0, p[compiled.p_index], t0, n, keep, u=u_const,
                                                  u_block=u_block, out=out, history_out=hist_end)
    notes.append("jit: compiled step (lpre_sym.codegen)")
    return done, last, hist_end


def _multistep(model, s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, step_lag, substeps, past, jit, warn,
               newton_iters, newton_tol, notes, names):
    """Linear multistep methods (lpre_sym.multistep): delay-free models, the fixed-step run of ``_fixed``."""
    if step_lag or substeps:
        raise SpecError(f"step_lag and substeps are Runge–Kutta features; the multistep method {mname!r} "
                        "does not take them")
    if s.nd:   # before _fixed, which would take a model with delays to the DDE path
        from .multistep import delays_refused

        raise delays_refused(s, mname)
    if past is not None:
        raise SpecError(f"`past` sets the history of delays; the multistep method {mname!r} runs delay-free "
                        "models and starts with its starter")
    return _fixed(model, s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, (), None, None, jit, warn,
                  newton_iters, newton_tol, notes, names)


# ---------------------------------------------------------------------------
# Merson with step control
# ---------------------------------------------------------------------------

def _adaptive(s, h, ufun, x0, z0, p, t0, t_end, t_out, rtol, atol, newton_iters, newton_tol, max_steps, h_min,
              notes, names):
    from .methods import explicit_step

    tab = _method("merson")
    from .stepper import _Builder

    B = _Builder(s, tab, 1.0, order=4, tau=np.zeros(0), breaks=[], newton_iters=newton_iters,
                 newton_tol=newton_tol, lag=(list(range(s.nz)), list(range(s.nz)), [], []))
    X = ca.MX.sym("x", s.nx)
    Zp = ca.MX.sym("z", s.nz)
    P = ca.MX.sym("p", s.np_)
    T = ca.MX.sym("t")
    Hm = ca.MX.sym("h")
    # SX core: stage inputs as arguments, wrapped in MX so that interpolated inputs work too
    xs, zs, ps, ts, hs = (ca.SX.sym("x", s.nx), ca.SX.sym("z", s.nz), ca.SX.sym("p", s.np_), ca.SX.sym("t"),
                          ca.SX.sym("h"))
    cs = [float(c) for c in tab.c] + [1.0]
    Us = ca.SX.sym("u", s.nu, len(cs))
    zrun = [zs]
    calls = [0]
    empty = ca.SX(0, 1)

    def rhs(t_i, x_i):
        i = calls[0]
        calls[0] += 1
        z = B.solve_z(x_i, zrun[0], zs, Us[:, i], ps, empty)
        zrun[0] = z
        return B.Ff(x_i, z, Us[:, i], ps, empty)

    res = explicit_step(tab, rhs, ts, xs, hs, return_stages=True)
    x_new = res.x_next
    zn = B.solve_z(x_new, zrun[0], zs, Us[:, -1], ps, empty, final=True)
    flags = ca.SX(0)
    for fl in B.flags:
        flags = ca.fmax(flags, fl)
    core = ca.Function("merson_core", [xs, zs, Us, ps, ts, hs], [x_new, res.error, zn, flags])
    Ustack = ca.horzcat(*[ufun(T + c * Hm) for c in cs]) if s.nu else ca.MX(0, len(cs))
    step = ca.Function("merson_step", [X, Zp, P, T, Hm], core(X, Zp, Ustack, P, T, Hm))
    Fy = kernels(s).outputs

    if h_min is None:
        h_min = 1e-12 * max(1.0, abs(t_end))
    targets = list(t_out) if t_out is not None else []
    ts_out, xs_out, zs_out = [t0], [x0.copy()], [z0.copy()]
    t, x, z, hc = t0, x0.copy(), z0.copy(), h
    steps = rejected = 0
    newton_bad = 0
    ti = 0
    while targets and ti < len(targets) and targets[ti] <= t0 + 1e-15:
        ti += 1
    while t < t_end - 1e-13 * max(1.0, abs(t_end)):
        h_try = min(hc, t_end - t)
        if targets and ti < len(targets):
            h_try = min(h_try, targets[ti] - t)
        xn, err, zn, fl = step(x, z, p, t, h_try)
        xn = np.array(xn).ravel()
        errv = np.array(err).ravel()
        scale = atol + rtol * np.maximum(np.abs(x), np.abs(xn))
        en = float(np.max(np.abs(errv) / scale)) if s.nx else 0.0
        if not np.isfinite(en) or not np.all(np.isfinite(xn)):
            en = np.inf
        if en <= 1.0:
            steps += 1
            t = t + h_try
            x, z = xn, np.array(zn).ravel()
            newton_bad += int(float(fl) > 0)
            if targets:
                if ti < len(targets) and abs(t - targets[ti]) <= 1e-12 * max(1.0, abs(t)):
                    ts_out.append(t); xs_out.append(x); zs_out.append(z)
                    ti += 1
            else:
                ts_out.append(t); xs_out.append(x); zs_out.append(z)
            fac = 5.0 if en == 0 else min(5.0, max(0.2, 0.9 * en ** (-0.2)))
            hc = h_try * fac if h_try >= hc * (1 - 1e-12) or fac < 1 else hc
        else:
            rejected += 1
            fac = 0.2 if not np.isfinite(en) else max(0.1, 0.9 * en ** (-0.2))
            hc = h_try * fac
        if steps + rejected >= max_steps or hc < h_min:
            why = (f"the step collapsed to h = {hc:.3g} < h_min = {h_min:.3g}" if hc < h_min
                   else f"the step budget max_steps = {max_steps} was used up")
            part = _adaptive_result(s, Fy, ts_out, xs_out, zs_out, ufun, p, steps, rejected, h, notes, names)
            raise SimulationError(
                f"model {s.name!r}, merson-adaptive: {why} at t = {t:.6g} after {steps} accepted and {rejected} "
                "rejected steps: the model is stiff for an explicit method (its fast roots need no accuracy, but "
                "the error control resolves them); use a fixed-step method with a stable h, or 'cvodes'/'idas'",
                part)
    if newton_bad:
        notes.append(f"Newton iterations for the algebraic variables did not converge in {newton_bad} step(s)")
    return _adaptive_result(s, Fy, ts_out, xs_out, zs_out, ufun, p, steps, rejected, h, notes, names)


def _adaptive_result(s, Fy, ts, xs, zs, ufun, p, steps, rejected, h, notes, names):
    t = np.array(ts)
    X = np.array(xs).reshape(len(ts), s.nx).T
    Z = np.array(zs).reshape(len(ts), s.nz).T
    U = _mat(ufun.map(len(ts))(t.reshape(1, -1)), s.nu, len(ts))
    Y = _mat(Fy.map(len(ts))(X, Z, U, p, np.zeros((0, len(ts)))), s.ny, len(ts))
    vals = {}
    for names_, arr in ((s.x_names, X), (s.z_names, Z), (s.y_names, Y), (s.u_names, U)):
        for i, n in enumerate(names_):
            vals[n] = arr[i]
    cost = {"steps": steps, "rhs_evals": 5 * (steps + rejected), "rejected": rejected}
    return SimulationResult(t, vals, names, cost, "merson-adaptive", h, notes, None, s.name)


# ---------------------------------------------------------------------------
# CasADi integrators
# ---------------------------------------------------------------------------

def _quiet(call):
    """Run ``call()`` with the C-level stderr (SUNDIALS' and CasADi's own printing) captured:
    (its value or None, the exception or None, the captured text)."""
    import contextlib
    import io
    import os
    import sys
    import tempfile
    # CasADi writes through Python's sys.stdout / sys.stderr, SUNDIALS may write to the C stderr
    sys.stderr.flush()
    py_out, py_err = io.StringIO(), io.StringIO()
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        out = exc = None
        try:
            with np.errstate(all="ignore"), contextlib.redirect_stdout(py_out), contextlib.redirect_stderr(py_err):
                out = call()
        except RuntimeError as e:
            exc = e
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        said = tmp.read().decode("utf-8", "replace")
    return out, exc, py_out.getvalue() + py_err.getvalue() + said


_SUNDIALS_T = re.compile(r"\bt\s*=\s*([-+0-9.eE]+)")


def _integrator(s, mname, h, ufun, x0, z0, p, t0, t_end, t_out, rtol, atol, notes, names):
    if t_out is None:
        n = int(math.ceil((t_end - t0) / h - 1e-9))
        grid = t0 + h * np.arange(n + 1)
        grid[-1] = min(grid[-1], t_end) if n else t_end
    else:
        grid = t_out
    X = ca.MX.sym("x", s.nx)
    Z = ca.MX.sym("z", s.nz)
    P = ca.MX.sym("p", s.np_)
    T = ca.MX.sym("t")
    u = ufun(T) if s.nu else ca.MX(0, 1)
    Ff = ca.Function("f", [s.x, s.z, s.u, s.p], [s.f, s.g])
    f, g = Ff(X, Z, u, P)
    dae = {"x": X, "p": P, "t": T, "ode": f}
    if s.nz:
        dae.update(z=Z, alg=g)
    # SUNDIALS and CasADi print their own warnings (hundreds of lines when a run fails): the
    # evaluation warnings are switched off, the rest is captured and the essential line reported
    opts = {"reltol": float(rtol), "abstol": float(atol), "show_eval_warnings": False}

    def run(upto):
        """Integrate over the output grid points before index ``upto`` of ``grid``."""
        pts = grid[:upto]
        pts = pts[pts > t0 + 1e-14 * max(1.0, abs(t0))]
        if not pts.size:
            return pts, None, None, None, ""
        try:
            I = ca.integrator("I", mname, dae, float(t0), pts.tolist(), opts)
        except RuntimeError as exc:
            msg = str(exc).strip().splitlines()
            raise SimulationError(f"model {s.name!r}: {mname} could not be set up ({msg[-1] if msg else exc}); "
                                  "check the model's equations") from None
        sol, exc, said = _quiet(lambda: I(x0=x0, z0=z0, p=p))
        return pts, I, sol, exc, said

    def result(upto, pts, I, sol):
        gr = grid[:upto]
        Xo = _mat(sol["xf"], s.nx, pts.size) if pts.size else np.zeros((s.nx, 0))
        Zo = _mat(sol["zf"], s.nz, pts.size) if pts.size else np.zeros((s.nz, 0))
        if pts.size < gr.size:
            Xo = np.hstack([x0[:, None], Xo])
            Zo = np.hstack([z0[:, None], Zo])
        st = I.stats() if I is not None else {}
        cost = {"steps": int(st.get("nsteps", 0) or 0), "rhs_evals": int(st.get("nfevals", 0) or 0),
                "rejected": int(st.get("netfails", 0) or 0)}
        Fy = kernels(s).outputs
        U = _mat(ufun.map(gr.size)(gr.reshape(1, -1)), s.nu, gr.size)
        Y = _mat(Fy.map(gr.size)(Xo, Zo, U, p, np.zeros((0, gr.size))), s.ny, gr.size)
        vals = {}
        for names_, arr in ((s.x_names, Xo), (s.z_names, Zo), (s.y_names, Y), (s.u_names, U)):
            for i, n in enumerate(names_):
                vals[n] = arr[i]
        return SimulationResult(gr, vals, names, cost, mname, None, notes, None, s.name)

    pts, I, sol, exc, said = run(grid.size)
    if exc is None:
        res = result(grid.size, pts, I, sol)
        if not all(np.all(np.isfinite(v)) for v in res.values.values()):
            raise SimulationError(f"model {s.name!r}: {mname} returned non-finite values", None)
        return res
    # failed: the time SUNDIALS reached (its last "t = ..." line), and the transient up to there by a
    # second run over the output points before it (a few runs at most, each shorter)
    lines = [ln.strip() for ln in said.splitlines() if ln.strip()]
    found = [m for ln in lines for m in _SUNDIALS_T.findall(ln)]
    why = re.sub(r",\s*,", ",", next((ln for ln in reversed(lines) if "t =" in ln), ""))
    code = re.search(r'returned "([A-Z_]+)"', str(exc))
    code = code.group(1) if code else (str(exc).strip().splitlines() or ["failed"])[-1]
    t_fail = _as_float(found[-1]) if found else None
    upto = int(np.searchsorted(grid, t_fail, side="left")) if t_fail is not None else grid.size // 2
    part = None
    for _ in range(20):
        upto = min(upto, grid.size - 1)
        if upto <= 0:
            break
        pts2, I2, sol2, exc2, said2 = run(upto)
        if exc2 is None:
            cand = result(upto, pts2, I2, sol2)
            if all(np.all(np.isfinite(v)) for v in cand.values.values()):
                part = cand
                break
        upto //= 2
    reached = f"t = {t_fail:.6g}" if t_fail is not None else "an unknown time"
    kept = (f"SimulationError.result holds the transient up to t = {part.t[-1]:.6g}" if part is not None
            else "nothing could be kept")
    raise SimulationError(
        f"model {s.name!r}: {mname} failed at {reached} (between t = {t0:g} and {t_end:g}; {code}"
        f"{': ' + why if why else ''}); {kept}. The solution may grow without bound there or leave the "
        "model's domain: check the model, or try a fixed-step method to see where it goes bad", part)


def _as_float(text):
    try:
        return float(text)
    except ValueError:
        return None


# ---------------------------------------------------------------------------
# inflation check (paper 2)
# ---------------------------------------------------------------------------

@dataclass
class InflationReport:
    """Result of :func:`inflation_check`.

    Attributes
    ----------
    differences : dict
        name -> largest absolute difference of the low-pass filtered transients.
    relative : dict
        name -> that difference over the variable's range in the reference run.
    worst : str
        The variable with the largest relative difference.
    max_relative : float
    ok : bool
        ``max_relative <= tol``.
    base, reference : SimulationResult
        The run as given, and the control run (h and inflated factors divided).
    factor, f_cut, tol : float
    """

    differences: Dict[str, float]
    relative: Dict[str, float]
    worst: str
    max_relative: float
    ok: bool
    base: SimulationResult
    reference: SimulationResult
    factor: float
    f_cut: float
    tol: float

    def __str__(self):
        return (f"inflation check (step and inflated factors / {self.factor:g}, low-pass {self.f_cut:g} Hz): "
                f"largest relative difference {100 * self.max_relative:.3g} % in {self.worst!r} -> "
                f"{'OK' if self.ok else 'SIGNIFICANT'} (tolerance {100 * self.tol:g} %)")


def _lowpass(t, v, f_cut):
    from scipy.signal import butter, sosfiltfilt

    fs = 1.0 / (t[1] - t[0])
    if f_cut >= 0.45 * fs or v.size < 16:
        return v
    sos = butter(2, f_cut / (0.5 * fs), output="sos")
    return sosfiltfilt(sos, v)


def inflation_check(build, t_end, *, factor=5, inflated=(), params=None, f_cut=50.0, tol=0.05, names=None,
                    method="euler", h=1e-3, **sim_kw) -> InflationReport:
    """Paper 2's check of artificially inflated small factors.

    Reruns the transient with the step and the inflated parameters (spool
    mass, compressibility volume, …) both divided by ``factor``, and reports
    the largest difference of the low-frequency content (both runs low-pass
    filtered at ``f_cut`` on the base grid).

    Parameters
    ----------
    build : callable or Model
        ``build(**params) -> Model``, or a model (its parameters are changed
        with ``with_parameters``).
    t_end : float
    factor : float, keyword-only
        The reduction ratio (the paper: 5 … 10).
    inflated : sequence of str, keyword-only
        Names of the inflated parameters.
    params : dict, keyword-only
        Parameter values (or build arguments) of the base run.
    f_cut : float, keyword-only
        Cut-off of the low-frequency content (Hz).
    tol : float, keyword-only
        Relative difference (to each variable's range) under which the
        inflation is judged harmless.
    names : sequence of str, keyword-only
        Variables compared (default: states and outputs).
    method, h, **sim_kw
        Passed to :func:`simulate`.

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> def build(m_s=1e-3):
    ...     m = Model("spool"); x = m.state("x", 0.0); v = m.state("v", 0.0); k = m.parameter("m_s", m_s)
    ...     m.ode(x, v); m.ode(v, (1 - x - 2 * v) / k); return m
    >>> rep = inflation_check(build, 2.0, factor=5, inflated=["m_s"], params={"m_s": 0.01}, h=1e-3, f_cut=5.0)
    >>> rep.ok
    True
    """
    params = dict(params or {})
    factor = float(factor)
    if not factor > 1:
        raise SpecError(f"factor must be above 1; got {factor}")

    def make(pv):
        if isinstance(build, Model):
            return build.with_parameters(**pv) if pv else build
        if callable(build):
            return build(**pv)
        raise ModelError(f"build must be a Model or a callable returning one, got {type(build).__name__}")

    base_model = make(params)
    known = base_model.parameters
    bad = [n for n in inflated if n not in known and n not in params]
    if bad:
        raise ModelError(f"inflated: {', '.join(repr(b) for b in bad)} not parameter(s) of model "
                         f"{base_model.name!r}" + _suggest(bad[0], known))
    ref_params = dict(params)
    for n in inflated:
        ref_params[n] = float(params.get(n, known.get(n))) / factor
    ref_model = make(ref_params)
    base = simulate(base_model, t_end, method=method, h=h, **sim_kw)
    ref = simulate(ref_model, t_end, method=method, h=h / factor, **sim_kw)
    if names is None:
        names = base.names["states"] + base.names["outputs"]
        names = [n for n in names if n in ref.values]
    t = base.t
    diffs, rel = {}, {}
    for n in names:
        a = _lowpass(t, base[n], f_cut)
        b = _lowpass(t, np.interp(t, ref.t, ref[n]), f_cut)
        dmax = float(np.max(np.abs(a - b)))
        span = float(np.ptp(b)) or max(float(np.max(np.abs(b))), 1e-300)
        diffs[n], rel[n] = dmax, dmax / span
    worst = max(rel, key=rel.get) if rel else ""
    mr = rel.get(worst, 0.0)
    return InflationReport(diffs, rel, worst, mr, mr <= tol, base, ref, factor, float(f_cut), float(tol))


# ---------------------------------------------------------------------------
# units: every result carries the units its model declares
# ---------------------------------------------------------------------------

def _model_units(model) -> Dict[str, Optional[str]]:
    """Unit of every declared name of ``model`` (None where not given); a copy of the one memoised on
    the model's System (rebuilt when the model changes)."""
    if isinstance(model, Model):
        try:
            s = model.system()
        except LpreError:   # (an unbalanced model's run raised already: its units from the model)
            return _units_of(model)
        return dict(s.cached("simulate.units", lambda: _units_of(model)))
    return {}


def _units_of(model) -> Dict[str, Optional[str]]:
    out = {}
    if isinstance(model, Model):
        for n in list(model._vars) + list(model.outputs):
            try:
                out[n] = model.info(n).get("unit")
            except (KeyError, AttributeError):
                out[n] = None
    return out


def _with_units(run):
    import functools

    @functools.wraps(run)
    def simulate(model, *args, **kwargs):
        try:
            res = run(model, *args, **kwargs)
        except SimulationError as exc:
            if isinstance(getattr(exc, "result", None), SimulationResult):
                exc.result.units = _model_units(model)
            raise
        res.units = _model_units(model)
        return res

    return simulate


simulate = _with_units(simulate)

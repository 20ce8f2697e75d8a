"""Transients with linear multistep methods: Adams–Bashforth, implicit Euler, trapezoid, BDF2.

A k-step method ``Σ_j α_j x_{n+j} = h Σ_j β_j f_{n+j}`` needs the k − 1
points before the current one.  Paper 2 (Nei, 2022) stresses what that
costs: a *starting procedure* at every start from a steady state, and again
whenever a moving element leaves or reaches a stop, because the history
before the switch belongs to other equations.

The step follows the :class:`lpre_sym.Stepper` protocol,
``step(x, hist, u, p, t) -> (x_next, hist_next, z_next, status, y_next)``, so
that :func:`lpre_sym.simulate`, the compiled path (``jit=True``),
:func:`lpre_sym.codegen` and co-simulation FMUs take it like a
Runge–Kutta step.  Its history is

    ``hist = (x_{n-1}, …, x_{n-k+1}, f_{n-1}, …, f_{n-k+1}, z_n, c, n_starter, n_starts)``

with ``c`` the number of valid points and two counters: the steps the starter
took and the starts (steps taken with ``c = 1``).  While ``c < k`` the
starter (RK4 by default, the method's
:attr:`~lpre_sym.LinearMultistep.starter`) takes the step.  A state
that reaches a stop sets ``c = 1``; while it rests there its derivative in
the history is 0 (the trajectory does not move); the step in which it leaves
the stop (a kink of the solution) is the starter's, and the history restarts
from there; an implicit formula, whose derivative is taken at the new point,
can leave the stop in a step of its own, and then the history restarts from
the point after it.  The two branches are separate Functions chosen per step by
``casadi.Function.conditional``, so a starter step costs its own
right-hand-side evaluations and an Adams step one; the generated C branches
the same way (:func:`lpre_sym.codegen`).

Implicit methods solve ``x − hβ_k f(x, z) = known``, ``g(x, z) = 0`` for the
new point with ``newton_iters`` Newton iterations (unrolled in the graph,
started from the explicit Euler predictor); ``status == 1`` marks a step
whose last Newton increment was above ``newton_tol``.  Inputs are held over
the step (``input_mode="hold"``, one column of ``u``) or taken at
``t_n``, ``t_n + h/2`` and ``t_n + h`` (``"stages"``, three columns: the
starter's stage times and the new point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List

import casadi as ca
import numpy as np

from ..core.graph_newton import unrolled_newton
from ..core.kernels import kernels
from ..core.validate import check_real
from ..errors import DelayError, SpecError
from ..model import as_system
from .explicit import Stepper
from .linear_multistep import LinearMultistep
from .registry import method as _method
from .tableaux import ButcherTableau

__all__ = ["multistep_stepper", "MultistepStepper"]

_INF = float("inf")


@dataclass(repr=False)
class MultistepStepper(Stepper):
    """One step of a linear multistep method with its starter (see the module docstring).

    A :class:`lpre_sym.Stepper` whose ``method`` is a
    :class:`~lpre_sym.LinearMultistep` and whose ``step`` is an MX
    Function (the starter and multistep branches chosen per step).

    Attributes
    ----------
    starter : ButcherTableau
        The one-step method of the first ``k − 1`` steps and of every restart.
    hist_slices : dict
        ``"x_past"``, ``"f_past"``, ``"z"``, ``"count"``, ``"starter_steps"``, ``"starts"``.
    """

    starter: Any = None

    @property
    def steps(self) -> int:
        """k, the number of points the formula uses."""
        return int(self.method.steps)

    @property
    def lmm_evals(self) -> int:
        """Right-hand-side evaluations of a multistep (non-starter) step."""
        return 1 + (self.newton_iters if self.method.implicit else 0)

    def initial_history(self, x0, z0, u0, p, past=None, *, t0: float = 0.0) -> np.ndarray:
        """The history at a start: only the current point is valid (``c = 1``), counters at 0.

        ``past`` must be None: a multistep method starts with its starter, whatever came before.

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("lag"); x = m.state("x", 1.0); m.ode(x, -x)
        >>> multistep_stepper(m, "ab3", 0.1).initial_history([1.0], [], [], []).tolist()
        [1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
        """
        if past is not None:
            raise SpecError(f"the multistep method {self.method.name!r} starts with its starter "
                            f"({self.starter.name}) from the start point: `past` is for delays, which a "
                            "multistep run does not keep")
        return np.array(self.start_history(x0, z0), float).ravel()

    def start_history(self, x, z):
        """The start history of :meth:`initial_history` for numbers or CasADi symbols ``x``, ``z``
        (the generated C's ``NAME_init`` uses the same expression)."""
        def col(v):
            return v if isinstance(v, (ca.SX, ca.MX)) else ca.DM(np.asarray(v, float).reshape(-1, 1))
        k, s = self.steps, self.system
        x, z = col(x), col(z)[: s.nz]
        return ca.vertcat(*([x] * (k - 1)), ca.DM.zeros((k - 1) * s.nx), z, ca.DM([1.0, 0.0, 0.0]))

    def _counter(self, hist_last, key: str) -> int:
        """A counter of the history after a run's last step (``"starter_steps"`` or ``"starts"``)."""
        if hist_last is None:
            raise SpecError(f"{self.method.name}: a multistep run's counters are read from the history after its "
                            "last step; pass hist_last")
        return int(round(float(np.asarray(hist_last, float).ravel()[self.hist_slices[key]][0])))

    def run_cost(self, n_steps: int, hist_last=None) -> Dict[str, int]:
        """Steps, right-hand-side evaluations and starter steps of a run from its last history."""
        n_start = self._counter(hist_last, "starter_steps")
        return {"steps": int(n_steps), "rejected": 0, "starter_steps": n_start,
                "rhs_evals": n_start * int(self.starter.stages) + (int(n_steps) - n_start) * self.lmm_evals}

    def run_notes(self, hist_last=None) -> List[str]:
        """What a run's counters say: the starter steps and the starts."""
        n_start, starts = self._counter(hist_last, "starter_steps"), self._counter(hist_last, "starts")
        return [f"{self.method.label}: {n_start} starter step(s) with {self.starter.label}"
                + (f" ({starts} start(s): the first, then after a stop was reached or left, or at a jump of an "
                   "input given as steps)" if starts > 1 else "")]

    def __repr__(self):
        return (f"<MultistepStepper {self.system.name!r}: {self.method.name} (starter {self.starter.name}), "
                f"h={self.h:g}, nx={self.nx}, nz={self.nz}, nu={self.nu}, nhist={self.nhist}>")


class _Kernels:
    """The model's Functions a multistep step calls, and the unrolled Newton solve of its algebraic variables."""

    def __init__(self, s, newton_iters: int, newton_tol: float):
        self.nz = s.nz
        self.iters, self.tol = newton_iters, newton_tol
        self.Ff = ca.Function("f", [s.x, s.z, s.u, s.p], [s.f])
        self.Fy_core = kernels(s).outputs            # (x, z, u, p, d): no delays here, d is empty
        self.G = ca.Function("g", [s.x, s.z, s.u, s.p], [s.g, ca.jacobian(s.g, s.z)]) if s.nz else None

    def outputs(self, x, z, u, p):
        """The outputs at ``(x, z, u, p)``."""
        return self.Fy_core(x, z, u, p, ca.MX(0, 1))

    def solve_z(self, x, zg, u, p, flags):
        """The algebraic variables at ``x`` by Newton from ``zg``; the iteration's flag goes to ``flags``."""
        if not self.nz:
            return zg
        z, flag = unrolled_newton(self.G, zg, range(self.nz), lambda zk: (x, zk, u, p), self.iters, self.tol)
        flags.append(flag)
        return z


def _history_layout(k: int, nx: int, nz: int):
    """``(slices by name, offset of z, length)`` of the history (module docstring)."""
    sl = {"x_past": slice(0, (k - 1) * nx), "f_past": slice((k - 1) * nx, 2 * (k - 1) * nx)}
    o = 2 * (k - 1) * nx
    sl["z"] = slice(o, o + nz)
    for i, key in enumerate(("count", "starter_steps", "starts")):
        sl[key] = slice(o + nz + i, o + nz + i + 1)
    return sl, o, o + nz + 3


@dataclass
class _StepSymbols:
    """The step's MX inputs and what is read from them at the current point ``x_n``."""

    xn: Any
    hist: Any
    U: Any
    p: Any
    t: Any
    X: List       # x_n, x_{n-1}, …
    Fp: List      # f_{n-1}, …
    zn: Any
    c: Any        # the valid points, 1 when a state leaves its stop in this step
    n_st: Any
    n_starts: Any
    ucol: Dict    # the inputs by stage time (fraction of h)
    fn: Any       # f_n, 0 for the states resting at a stop


def _step_symbols(s, kern: _Kernels, k: int, ncol: int, sl, o: int, nhist: int) -> _StepSymbols:
    """The step's inputs, the history's parts and the derivative at the current point."""
    nx = s.nx
    xn = ca.MX.sym("x", nx)
    hist = ca.MX.sym("hist", nhist)
    U = ca.MX.sym("u", s.nu, ncol)
    p = ca.MX.sym("p", s.np_)
    t = ca.MX.sym("t")
    X = [xn] + [hist[j * nx:(j + 1) * nx] for j in range(k - 1)]
    Fp = [hist[o // 2 + j * nx: o // 2 + (j + 1) * nx] for j in range(k - 1)]
    zn = hist[sl["z"]] if s.nz else ca.MX(0, 1)
    c_in, n_st, n_starts = hist[sl["count"]], hist[sl["starter_steps"]], hist[sl["starts"]]
    u0, uh, u1 = (U[:, 0], U[:, 1], U[:, 2]) if ncol == 3 else (U[:, 0],) * 3
    fn = kern.Ff(xn, zn, u0, p)
    # at a stop the trajectory rests: its derivative there is 0, not f; leaving a stop is a kink
    # in the solution, so that step is the starter's (paper 2: a start from a steady state)
    fn, departing = _at_stops(xn, fn, s.limits)
    c = ca.if_else(departing, 1, c_in)
    return _StepSymbols(xn, hist, U, p, t, X, Fp, zn, c, n_st, n_starts, {0.0: u0, 0.5: uh, 1.0: u1}, fn)


def _starter_step(kern: _Kernels, starter: ButcherTableau, h: float, v: _StepSymbols):
    """``(x, z, Newton flags)`` at the new point by one explicit Runge–Kutta step of the starter."""
    start_flags: List = []
    stages = [v.fn]
    zi = v.zn
    for i in range(1, starter.stages):
        xi = v.xn
        for j in range(i):
            aij = float(starter.A[i, j])
            if aij != 0.0:
                xi = xi + (aij * h) * stages[j]
        ui = v.ucol[float(starter.c[i])]
        zi = kern.solve_z(xi, zi, ui, v.p, start_flags)
        stages.append(kern.Ff(xi, zi, ui, v.p))
    x_start = v.xn
    for bi, Ki in zip(starter.b, stages):
        if float(bi) != 0.0:
            x_start = x_start + (float(bi) * h) * Ki
    z_start = kern.solve_z(x_start, zi, v.ucol[1.0], v.p, start_flags)
    return x_start, z_start, start_flags


def _formula_step(s, kern: _Kernels, lmm: LinearMultistep, h: float, v: _StepSymbols):
    """``(x, z, Newton flags)`` at the new point by the multistep formula (Newton on an implicit one)."""
    k, nx, nz = lmm.steps, s.nx, s.nz
    u1 = v.ucol[1.0]
    al, be = lmm.alpha, lmm.beta
    xs = [v.X[k - 1 - j] for j in range(k)]          # x_{n-k+1+j}, j = 0 … k-1
    fs = [v.Fp[k - 2 - j] for j in range(k - 1)] + [v.fn]
    known = ca.MX.zeros(nx)
    for j in range(k):
        if al[j] != 0.0:
            known = known - float(al[j]) * xs[j]
        if be[j] != 0.0:
            known = known + (float(be[j]) * h) * fs[j]
    lmm_flags: List = []
    if lmm.implicit:
        Fr = _newton_residual(s, float(be[k]) * h)
        wv = ca.vertcat(v.xn + h * v.fn, v.zn)               # Euler predictor
        wv, flag = unrolled_newton(Fr, wv, range(nx + nz), lambda wk: (wk, known, u1, v.p), kern.iters, kern.tol)
        lmm_flags.append(flag)
        x_lmm, z_lmm = wv[:nx], (wv[nx:] if nz else ca.MX(0, 1))
    else:
        x_lmm = known
        z_lmm = kern.solve_z(x_lmm, v.zn, u1, v.p, lmm_flags)
    return x_lmm, z_lmm, lmm_flags


def _branch(name: str, s, kern: _Kernels, k: int, v: _StepSymbols, x_new, z_new, fl, is_start: bool):
    """One branch of the step, ``(x, hist, u, p) -> (x_next, hist_next, z_next, status, y_next)``, from its new
    point: status, limits, the shifted history and the counters (``is_start``: the starter's branch)."""
    u1, p, xn, c = v.ucol[1.0], v.p, v.xn, v.c
    y_new = kern.outputs(x_new, z_new, u1, p)
    allv = ca.vertcat(*[w for w in (x_new, z_new, y_new) if w.numel()])
    finite = (ca.sum1(ca.fabs(allv) < _INF) >= allv.numel()) if allv.numel() else ca.MX(1)
    bad = ca.MX(0)
    for f in fl:
        bad = ca.fmax(bad, f)
    status = ca.if_else(finite, bad, 2)
    # limits after the finiteness check; reaching a stop restarts the history, and so does leaving
    # one inside a step of the formula (an implicit formula can, from the derivative at the new point)
    x_cl, arrived = _clamp(x_new, xn, s.limits)
    if x_cl is not x_new:
        y_new = kern.outputs(x_cl, z_new, u1, p)
    if not is_start:
        arrived = ca.logic_or(arrived, _left(xn, x_cl, s.limits))
    c_new = ca.if_else(arrived, 1, ca.fmin(c + 1, k))
    counters = [v.n_st + 1, v.n_starts + (c < 1.5)] if is_start else [v.n_st, v.n_starts]
    parts = v.X[:k - 1] + ([v.fn] + v.Fp[:k - 2] if k > 1 else []) + [z_new, c_new] + counters
    return ca.Function(name, [xn, v.hist, v.U, p], [x_cl, ca.vertcat(*parts), z_new, status, y_new])


def _build(s, lmm: LinearMultistep, starter: ButcherTableau, h: float, newton_iters: int, newton_tol: float,
           input_mode: str) -> MultistepStepper:
    """The step of ``lmm`` with its ``starter`` (the arguments checked by :func:`multistep_stepper`)."""
    k = lmm.steps
    ncol = 3 if input_mode == "stages" else 1
    kern = _Kernels(s, newton_iters, newton_tol)
    sl, o, nhist = _history_layout(k, s.nx, s.nz)
    v = _step_symbols(s, kern, k, ncol, sl, o, nhist)
    x_start, z_start, start_flags = _starter_step(kern, starter, h, v)
    x_lmm, z_lmm, lmm_flags = _formula_step(s, kern, lmm, h, v)
    f_start = _branch("starter", s, kern, k, v, x_start, z_start, start_flags, True)
    f_lmm = _branch(lmm.name.replace("-", "_"), s, kern, k, v, x_lmm, z_lmm, lmm_flags, False)
    sw = ca.Function.conditional("switch", [f_start], f_lmm)
    outs = sw(ca.if_else(v.c < k - 0.5, 0, 1), v.xn, v.hist, v.U, v.p)
    step = ca.Function(f"{s.name}_{lmm.name.replace('-', '_')}_step", [v.xn, v.hist, v.U, v.p, v.t], outs,
                       ["x", "hist", "u", "p", "t"], ["x_next", "hist_next", "z_next", "status", "y_next"])
    return MultistepStepper(
        step=step, method=lmm, h=h, system=s, nhist=nhist, hist_slices=sl, hist_len={}, tau=np.zeros(0),
        u_times=np.array([0.0, 0.5, 1.0]) if ncol == 3 else np.array([0.0]), input_mode=input_mode,
        rhs_evals_per_step=1 + (newton_iters if lmm.implicit else 0), newton_iters=newton_iters,
        newton_tol=newton_tol, starter=starter)


def _newton_residual(s, hb: float) -> ca.Function:
    """``(w = (x, z), known, u, p) -> (R, dR/dw)`` of an implicit step ``x − hβ_k f = known``, ``g = 0``.

    The generated C calls the same Function (:func:`lpre_sym.codegen`)."""
    nx, nz = s.nx, s.nz
    w = ca.SX.sym("w", nx + nz)
    kn = ca.SX.sym("known", nx)
    xw, zw = w[:nx], w[nx:]
    fw = ca.substitute([s.f, s.g], [s.x, s.z], [xw, zw]) if nz else [ca.substitute(s.f, s.x, xw), ca.SX(0, 1)]
    R = ca.vertcat(xw - hb * fw[0] - kn, fw[1])
    return ca.Function("newton_step", [w, kn, s.u, s.p], [R, ca.jacobian(R, w)], ["w", "known", "u", "p"],
                       ["r", "J"])


def _at_stops(xn, fn, limits):
    """(f with 0 for states resting at a stop, whether a state leaves its stop in this step)."""
    if not limits:
        return fn, ca.MX(0)
    parts = [fn[i] for i in range(fn.numel())]
    departing = ca.MX(0)
    for i, lo, hi in limits:
        rest = ca.MX(0)
        if math.isfinite(lo):
            rest = ca.logic_or(rest, ca.logic_and(xn[i] <= lo, parts[i] <= 0))
            departing = ca.logic_or(departing, ca.logic_and(xn[i] <= lo, parts[i] > 0))
        if math.isfinite(hi):
            rest = ca.logic_or(rest, ca.logic_and(xn[i] >= hi, parts[i] >= 0))
            departing = ca.logic_or(departing, ca.logic_and(xn[i] >= hi, parts[i] < 0))
        parts[i] = ca.if_else(rest, 0, parts[i])
    return ca.vertcat(*parts), departing


def _left(x_old, x_new, limits):
    """Whether a state that was at a stop is off it after the step."""
    out = ca.MX(0)
    for i, lo, hi in limits:
        if math.isfinite(lo):
            out = ca.logic_or(out, ca.logic_and(x_old[i] <= lo, x_new[i] > lo))
        if math.isfinite(hi):
            out = ca.logic_or(out, ca.logic_and(x_old[i] >= hi, x_new[i] < hi))
    return out


def _clamp(x_new, x_old, limits):
    """Clamp to the limits; also whether a state reached a stop it was not at."""
    if not limits:
        return x_new, ca.MX(0)
    parts = [x_new[i] for i in range(x_new.numel())]
    arrived = ca.MX(0)
    for i, lo, hi in limits:
        v = parts[i]
        if math.isfinite(lo):
            arrived = ca.logic_or(arrived, ca.logic_and(v < lo, x_old[i] > lo))
            v = ca.fmax(v, lo)
        if math.isfinite(hi):
            arrived = ca.logic_or(arrived, ca.logic_and(v > hi, x_old[i] < hi))
            v = ca.fmin(v, hi)
        parts[i] = v
    return ca.vertcat(*parts), arrived


def delays_refused(s, method_name: str) -> DelayError:
    """The error for a model with exact delays given to a multistep method (simulate, codegen, FMUs)."""
    return DelayError(f"model {s.name!r} has delays ({', '.join(s.d_names)}): the multistep method "
                      f"{method_name!r} runs delay-free models only; pass delays=SPEC (e.g. delays='pade:4') "
                      "or use a Runge–Kutta method, which keeps exact delays")


def multistep_stepper(system, method, h, *, newton_iters=4, newton_tol=1e-8,
                      input_mode: str = "hold") -> MultistepStepper:
    """Build the step of a linear multistep method (see the module docstring).

    Parameters
    ----------
    system : System or Model
        Without delays (approximate them first).
    method : str or LinearMultistep
        ``"ab2"``, ``"ab3"``, ``"ab4"``, ``"implicit-euler"``, ``"trapezoid"``, ``"bdf2"`` or a method.
    h : float
        The step, s.
    newton_iters, newton_tol : keyword-only
        Newton iterations of the implicit step and of the algebraic variables, and the tolerance on
        the last increment behind ``status == 1``.
    input_mode : "hold" or "stages", keyword-only
        One column of ``u`` held over the step, or three at ``t_n``, ``t_n + h/2``, ``t_n + h``.

    Returns
    -------
    MultistepStepper

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("lag"); x = m.state("x", 1.0); m.ode(x, -x)
    >>> st = multistep_stepper(m, "ab2", 0.1)
    >>> st.nhist    # x_{n-1}, f_{n-1}, c, starter steps, starts
    5
    >>> st.step.name_in()
    ['x', 'hist', 'u', 'p', 't']
    """
    s = as_system(system, "multistep_stepper")
    lmm = _method(method)
    if not isinstance(lmm, LinearMultistep):
        raise SpecError(f"{lmm.name!r} is not a multistep method; lpre_sym.build_stepper builds "
                        "Runge–Kutta steps")
    h = check_real(h, "h", "multistep_stepper", positive=True)
    if s.nd:
        raise delays_refused(s, lmm.name)
    starter = _method(lmm.starter)
    if not isinstance(starter, ButcherTableau) or not set(float(c) for c in starter.c) <= {0.0, 0.5, 1.0}:
        raise SpecError(f"the starter {lmm.starter!r} of {lmm.name!r} must be an explicit Runge–Kutta method "
                        "with stage times 0, h/2 and h")
    if isinstance(newton_iters, bool) or not isinstance(newton_iters, (int, np.integer)) or newton_iters < 1:
        raise SpecError(f"`newton_iters` must be a positive integer; got {newton_iters!r}")
    if input_mode not in ("hold", "stages"):
        raise SpecError(f"input_mode must be 'hold' or 'stages'; got {input_mode!r}")
    tol = check_real(newton_tol, "newton_tol", "multistep_stepper", positive=True)
    return _build(s, lmm, starter, h, int(newton_iters), float(tol), input_mode)

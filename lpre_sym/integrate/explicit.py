"""One fixed-step step of a model as a pure-SX CasADi Function.

:func:`build_stepper` is the single place where a model's time step is put
together; :func:`lpre_sym.simulate` iterates it with ``mapaccum``
and the C generator compiles it. One step follows paper 2's organisation
(A. V. Nei, CIAM, 2022, "Recommended organisation of one time step"):

1. integrate all states over the step with the explicit Runge–Kutta method
   (:func:`lpre_sym.explicit_step`), solving the algebraic
   equations at every stage by a fixed number of Newton iterations unrolled
   in the graph ("computational decoupling": no rootfinder node, so the step
   can be code-generated);
2. clamp the integrated states against their physical limits;
3. evaluate the algebraic variables at the new states;
4. (the derivatives are those of the next step's first stage.)

The ``step`` Function
---------------------
``step(x, hist, u, p, t) -> (x_next, hist_next, z_next, status, y_next)``

``x`` (nx)
    States at ``t``.
``hist`` (nhist)
    The memory carried from step to step, laid out as described by
    :attr:`Stepper.hist_slices`: ``"t_start"`` (1 entry, only with delays;
    the time the run started, used to locate the breaking points of the
    delay solution), ``"z"`` (nz entries, only for DAEs: the algebraic
    variables at ``t``, start of the Newton iterations and the value the
    step-lagged variables take), then one shift register per delay ``k``
    holding its expression ``e_k`` at ``t, t-h, …, t-(L_k-1)h`` (most recent
    first). Empty for an ODE without delays.
``u`` (nu × len(u_times))
    Inputs. With ``input_mode="hold"`` (default, what C code uses) one
    column: the inputs at ``t``, held over the step (zero-order hold). With
    ``input_mode="stages"`` one column per entry of :attr:`Stepper.u_times`:
    the inputs at ``t + u_times[i]·h`` (every stage time, then ``t + h``),
    which keeps the method's order for time-varying inputs.
``p`` (np), ``t`` (1)
    Parameters and the time at the step's start.
``status``
    0 when the step is clean; 1 when a Newton solve of the algebraic
    variables ended with an increment above ``newton_tol·(1 + |z|)``; 2 when
    a state, algebraic variable or output of the new point is NaN or Inf.
``y_next``
    The outputs at ``t + h`` (an addition to the minimal interface).

Exact delays
------------
The value of delay ``k`` at a stage time ``t + c h`` is ``e_k(t + c h − τ_k)``,
interpolated from the shift register by a Lagrange polynomial of degree
equal to the method's order (weights are constants, since h and τ are
fixed when the step is built: a parameter-dependent τ is evaluated at the
model's parameter values, or at ``tau=`` values). Stencils are centred on
the target when possible; when the target lies within a step or two of the
present (τ < a few h), the stencil uses the latest known points and
*extrapolates* explicitly. Extrapolation keeps the formal order on smooth
solutions but has larger error constants, and for τ < h the coupling through
the delay is explicit (it may lose the stability of the undelayed method).
The solution of a delay equation with a constant past has breaking points:
a jump of the first derivative at the start and of the second at
``t_start + τ_k``. When those fall on the step grid (τ_k a multiple of h),
stencils that would straddle them are replaced by one-sided stencils (chosen
in the graph from ``t``), so the method keeps its order up to 4. When τ_k is
not a multiple of h, ``t_start + τ_k`` falls inside a step whose right-hand
side has a kink there, and the global order drops to 2 (measured: RK4 on
x' = -x/2 - x(t-0.7) converges with order 2 for h = 1/12 … 1/96); choose h
dividing the delays for higher accuracy.

This shift-register step is the one the C generator compiles (fixed h, the
history inside the step). :func:`lpre_sym.simulate` uses it only when
a delay is shorter than h (or with ``substeps``); otherwise it runs
:func:`build_dde_step` over a numeric history (:mod:`lpre_sym.integrate.history`): the graph
does not grow with τ/h, the steps are split at the breaking points, and the
method keeps its order with τ off the grid.

Examples
--------
>>> from lpre_sym.model import Model
>>> from lpre_sym.integrate.explicit import build_stepper
>>> m = Model("lag"); x = m.state("x", 1.0); m.ode(x, -x)
>>> st = build_stepper(m, "euler", 0.1)
>>> float(st.step(1.0, [], 0, [], 0.0)[0])
0.9
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..core.graph_newton import unrolled_newton
from ..core.kernels import kernels
from ..errors import DelayError, ModelError, SpecError
from ..model import System, as_system
from .history import past_reader
from .registry import METHODS, method as _method
from .step_lag import lag_partition
from .tableaux import ButcherTableau

__all__ = ["Stepper", "build_stepper", "explicit_step", "StepResult"]

_Array = np.ndarray   # (the Stepper has an attribute named np: its parameter count)

_INF = float("inf")


class StepResult(NamedTuple):
    """What :func:`explicit_step` returns with ``return_stages=True``."""

    x_next: Any
    stages: Tuple[Any, ...]
    error: Any  # h·Σ e_i F_i, or None without an embedded estimate


def explicit_step(tableau, rhs: Callable, t, x, h, *, return_stages=False):
    """One step of an explicit Runge–Kutta method, numerically or symbolically.

    Only arithmetic is used (``+``, ``*`` with Python floats), so ``x``, ``t``
    and ``h`` may be numpy arrays/floats or CasADi ``SX``/``MX`` expressions;
    zero tableau entries are skipped, which keeps symbolic graphs small.

    Parameters
    ----------
    tableau : ButcherTableau or str
    rhs : callable
        ``rhs(t, x)`` returning ``dx/dt`` of the same shape/type as ``x``.
    t, x, h
        Time, state and step.
    return_stages : bool, keyword-only
        Also return the stage derivatives ``F_i`` and, for tableaux with an
        embedded estimate (Merson), the local error estimate
        ``E = h·Σ e_i F_i`` (``None`` otherwise).

    Returns
    -------
    x_next, or StepResult(x_next, stages, error)

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym import explicit_step
    >>> float(explicit_step("euler", lambda t, x: -x, 0.0, np.array(1.0), 0.1))
    0.9
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> x1 = explicit_step("rk2", lambda t, x: -x, 0, x, 0.5)   # SX expression
    >>> float(ca.Function("f", [x], [x1])(1.0))                  # R(-0.5)
    0.625
    """
    tab = _method(tableau)
    if not isinstance(tab, ButcherTableau):
        raise SpecError(f"explicit_step takes a Runge–Kutta method; {tab.name!r} is a multistep method "
                        "(lpre_sym.simulate runs it with its starting procedure)")
    if isinstance(x, (list, tuple)):
        x = np.asarray(x, dtype=float)
    A, b, c = tab.A, tab.b, tab.c
    stages: List[Any] = []
    for i in range(tab.stages):
        xi = x
        for j in range(i):
            aij = float(A[i, j])
            if aij != 0.0:
                xi = xi + (aij * h) * stages[j]
        ci = float(c[i])
        ti = t if ci == 0.0 else t + ci * h
        stages.append(rhs(ti, xi))
    x_next = x + h * _combine(b, stages)
    if not return_stages:
        return x_next
    err = None
    if tab.error_weights is not None:
        err = h * _combine(tab.error_weights, stages)
    return StepResult(x_next, tuple(stages), err)


def _combine(weights, stages):
    acc = None
    for wi, fi in zip(weights, stages):
        wi = float(wi)
        if wi == 0.0:
            continue
        term = fi if wi == 1.0 else wi * fi
        acc = term if acc is None else acc + term
    return 0.0 * stages[0] if acc is None else acc



@dataclass
class Stepper:
    """A fixed-step step of a model; see the module docstring for ``step``.

    Attributes
    ----------
    step : casadi.Function
        ``step(x, hist, u, p, t) -> (x_next, hist_next, z_next, status, y_next)``, pure SX.
    method : ButcherTableau
    h : float
    nx, nz, nu, np, nd, ny, nhist : int
    hist_slices : dict
        ``name -> slice`` of ``hist``: ``"t_start"``, ``"z"``, and each delay's name.
    hist_len : dict
        Shift-register length ``L_k`` per delay name.
    tau : numpy.ndarray
        The delays used (seconds).
    u_times : numpy.ndarray
        Fractions of h at which the columns of ``u`` are taken.
    input_mode : str
    x_names, z_names, u_names, p_names, d_names, y_names : tuple of str
    rhs_evals_per_step : int
        Right-hand-side evaluations per step (stages × (1 + Σ substeps)).
    step_lag : tuple of str
    lag_equations : tuple of str
        The equations that update the lagged variables.
    substeps : dict
        ``prefix -> k`` (multirate groups).
    system : System
    """

    step: Any
    method: Any
    h: float
    system: System
    nhist: int
    hist_slices: Dict[str, slice]
    hist_len: Dict[str, int]
    tau: np.ndarray
    u_times: np.ndarray
    input_mode: str
    rhs_evals_per_step: int
    step_lag: Tuple[str, ...] = ()
    lag_equations: Tuple[str, ...] = ()
    substeps: Dict[str, int] = field(default_factory=dict)
    newton_iters: int = 4
    newton_tol: float = 1e-8
    notes: Tuple[str, ...] = ()
    _d0: Any = None   # (hist, t) -> the delays at the first stage (delays_at); None without delays

    # sizes and names --------------------------------------------------------
    nx = property(lambda self: self.system.nx)
    nz = property(lambda self: self.system.nz)
    nu = property(lambda self: self.system.nu)
    np = property(lambda self: self.system.np_)
    nd = property(lambda self: self.system.nd)
    ny = property(lambda self: self.system.ny)
    x_names = property(lambda self: self.system.x_names)
    z_names = property(lambda self: self.system.z_names)
    u_names = property(lambda self: self.system.u_names)
    p_names = property(lambda self: self.system.p_names)
    d_names = property(lambda self: self.system.d_names)
    y_names = property(lambda self: self.system.y_names)

    @property
    def n_ucols(self) -> int:
        """Number of input columns the step takes."""
        return len(self.u_times)

    def initial_history(self, x0, z0, u0, p, past=None, *, t0: float = 0.0) -> _Array:
        """The ``hist`` vector at the start of a run.

        Parameters
        ----------
        x0, z0, u0, p : array_like
            Start states, (consistent) algebraic variables, inputs and parameters.
        past : callable or dict, optional
            The past for the delays. None: constant at the start values.
            A callable ``past(t)`` returning a dict of values by name (states,
            algebraic variables, inputs) or an array of the states; or a dict
            ``name -> number or callable(t)``. Names not given keep their start
            value. In the past, delays inside delayed expressions take their
            undelayed value.
        t0 : float, keyword-only
            The start time.

        Examples
        --------
        >>> from lpre_sym.model import Model
        >>> m = Model("d"); x = m.state("x", 1.0); m.ode(x, -m.delay(x, 0.2, name="d1"))
        >>> st = build_stepper(m, "euler", 0.1)
        >>> st.initial_history([1.0], [], [], [], past=lambda t: {"x": 1 + t}).round(3).tolist()
        [0.0, 1.0, 0.9, 0.8]
        """
        s = self.system
        x0 = np.asarray(x0, float).ravel()
        z0 = np.asarray(z0, float).ravel()
        u0 = np.asarray(u0, float).ravel()
        p = np.asarray(p, float).ravel()
        hist = np.zeros(self.nhist)
        if "t_start" in self.hist_slices:
            hist[self.hist_slices["t_start"]] = t0
        if "z" in self.hist_slices:
            hist[self.hist_slices["z"]] = z0
        if s.nd == 0:
            return hist
        eu, fe = kernels(s).delayed_at_rest, kernels(s).delayed

        values_at = past_reader(s, x0, z0, u0, past)

        L = max(self.hist_len.values())
        past_e = np.zeros((L, s.nd))
        for i in range(1, L):
            xi, zi, ui = values_at(t0 - i * self.h)
            past_e[i] = np.array(eu(xi, zi, ui, p)).ravel()
        # the present point: start values, delays from the past at t0 - tau_k
        d0 = np.zeros(s.nd)
        for k in range(s.nd):
            xi, zi, ui = values_at(t0 - self.tau[k])
            d0[k] = np.array(eu(xi, zi, ui, p)).ravel()[k]
        past_e[0] = np.array(fe(x0, z0, u0, p, d0)).ravel()
        if not np.all(np.isfinite(past_e)):
            raise DelayError(f"model {s.name!r}: a delayed expression is not finite in the given past")
        for k, name in enumerate(s.d_names):
            hist[self.hist_slices[name]] = past_e[: self.hist_len[name], k]
        return hist

    def run_cost(self, n_steps: int, hist_last=None) -> Dict[str, int]:
        """Steps, right-hand-side evaluations and rejected steps of a run.

        Parameters
        ----------
        n_steps : int
            The steps the run took.
        hist_last : array_like (nhist,), optional
            The history after the run's last step: not read by a Runge–Kutta step; a multistep
            stepper reads its starter's counters from it.
        """
        return {"steps": int(n_steps), "rhs_evals": int(n_steps) * self.rhs_evals_per_step, "rejected": 0}

    def run_notes(self, hist_last=None) -> List[str]:
        """Notes a run adds from its last history (none for a Runge–Kutta step).

        Parameters
        ----------
        hist_last : array_like (nhist,), optional
            The history after the run's last step (not read by a Runge–Kutta step).
        """
        return []

    def delays_at(self, hist, t) -> _Array:
        """The delay values ``d(t)`` a step uses at its first stage (empty without delays).

        Parameters
        ----------
        hist : array_like (nhist,)
            The memory at the step's start, laid out as :attr:`hist_slices` (e.g. from
            :meth:`initial_history`).
        t : float
            The time at the step's start.
        """
        if self.nd == 0:
            return np.zeros(0)
        return np.array(self._d0(hist, t)).ravel()

    def __repr__(self):
        return (f"<Stepper {self.system.name!r}: {self.method.name}, h={self.h:g}, nx={self.nx}, nz={self.nz}, "
                f"nu={self.nu}, nhist={self.nhist}>")


def _lagrange_weights(s: float, pts: Sequence[int]) -> np.ndarray:
    pts = list(pts)
    for m, j in enumerate(pts):
        if abs(s - j) < 1e-12:
            w = np.zeros(len(pts))
            w[m] = 1.0
            return w
    w = np.ones(len(pts))
    for m, jm in enumerate(pts):
        for l_, jl in enumerate(pts):
            if l_ != m:
                w[m] *= (s - jl) / (jm - jl)
    return w


def _stencil(s: float, q: int, jmax: int) -> List[int]:
    """Points (relative step indices <= jmax) of a degree-q Lagrange stencil for target s."""
    if abs(s - round(s)) < 1e-12 and round(s) <= jmax:
        return [int(round(s))]
    lo = math.floor(s) - q // 2
    lo = min(lo, jmax - q)
    return list(range(lo, lo + q + 1))


class _Builder:
    def __init__(self, s: System, tab, h, *, order, tau, breaks, newton_iters, newton_tol, lag):
        self.s, self.tab, self.h = s, tab, h
        self.q = order
        self.tau = tau
        self.breaks = breaks
        self.iters, self.tol = newton_iters, newton_tol
        args = [s.x, s.z, s.u, s.p, s.d]
        self.Ff = ca.Function("f", args, [s.f])
        self.Fy = ca.Function("y", args, [s.y])
        self.Fe = ca.Function("e", args, [s.e])
        self.Fg = ca.Function("g", args, [s.g])
        self.lag = lag  # (ia, ea, ib, eb)
        self.blocks: List[Optional[ca.Function]] = []
        ia, ea, ib, eb = lag
        for vi, ei in ((ia, ea), (ib, eb)):
            if vi:
                gsub = s.g[ei]
                J = ca.jacobian(gsub, s.z[vi])
                self.blocks.append(ca.Function("newton_blk", args, [gsub, J]))
            else:
                self.blocks.append(None)
        self.needed_lo = {k: 0 for k in range(s.nd)}  # most negative point used per delay
        self.flags: List[Any] = []

    # -- algebraic variables --------------------------------------------------
    def _newton(self, blk, vi, x, z, u, p, d):
        if blk is None:
            return z
        z, flag = unrolled_newton(blk, z, vi, lambda zk: (x, zk, u, p, d), self.iters, self.tol)
        self.flags.append(flag)
        return z

    def solve_z(self, x, z_guess, z_prev, u, p, d, final=False):
        """Stage solve: lagged variables at z_prev, the rest by Newton; at the step's end the
        lagged ones are then updated from their own equations (Gauss–Seidel, the paper's practice)."""
        if self.s.nz == 0:
            return z_guess
        ia, ea, ib, eb = self.lag
        if ib:
            z = _with(z_guess, ib, z_prev[ib])
        else:
            z = z_guess
        z = self._newton(self.blocks[0], ia, x, z, u, p, d)
        if final and ib:
            z = self._newton(self.blocks[1], ib, x, z, u, p, d)
        return z

    # -- delays ---------------------------------------------------------------------
    def _interp_points(self, k, pts, s_rel, bufs, extra):
        w = _lagrange_weights(s_rel, pts)
        val = 0
        for wi, j in zip(w, pts):
            if wi == 0.0:
                continue
            v = extra[k] if j == 1 else bufs[k][-j]
            self.needed_lo[k] = min(self.needed_lo[k], j)
            val = val + (v if wi == 1.0 else float(wi) * v)
        return val

    def delay_value(self, k, c, bufs, nstep, jmax=0, extra=None):
        """e_k at t + c h - tau_k from the shift register (relative target s = c - tau/h)."""
        s_rel = c - self.tau[k] / self.h
        pts = _stencil(s_rel, self.q, jmax)
        val = self._interp_points(k, pts, s_rel, bufs, extra)
        if len(pts) == 1:
            return val
        for b in self.breaks:
            for b_rel in range(pts[0] + 1, pts[-1]):
                if s_rel >= b_rel:
                    alt = list(range(b_rel, min(b_rel + self.q, jmax) + 1))
                else:
                    alt = list(range(b_rel - self.q, b_rel + 1))
                if alt == pts:
                    continue
                alt_val = self._interp_points(k, alt, s_rel, bufs, extra)
                # this stencil applies at the step whose index is b - b_rel
                val = ca.if_else(ca.fabs(nstep - (b - b_rel)) < 0.5, alt_val, val)
        return val

    def delays_at(self, c, bufs, nstep):
        return ca.vertcat(*[self.delay_value(k, c, bufs, nstep) for k in range(self.s.nd)]) \
            if self.s.nd else ca.SX(0, 1)


def _with(v, idx, new):
    """``v`` with the entries ``idx`` replaced by ``new``: one assignment of the graph's elements (a
    Python loop with ``list.index`` per entry made the build quadratic in the model size)."""
    out = type(v)(v)
    out[list(idx)] = new
    return out


def _checked_options(s: System, method, h, delays, input_mode, newton_iters, tau):
    """The checked options of :func:`build_stepper`: ``(tableau, h, newton_iters, tau)``.

    Raises
    ------
    SpecError
        A multistep method, a bad h, input mode, delays option or Newton iteration count.
    DelayError
        Delays with ``delays=None``, or τ of the wrong size or not positive.
    """
    tab = _method(method)
    if not hasattr(tab, "A"):  # a linear multistep method: its own stepper, no C code yet
        raise SpecError(f"{tab.name!r} is a multistep method: build_stepper builds one-step Runge–Kutta "
                        f"steps ({', '.join(n for n, m in METHODS.items() if hasattr(m, 'A'))}); "
                        "simulate, jit, codegen and fmu run multistep methods through their integrator "
                        "(lpre_sym.integrate.integrators.integrator)")
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise SpecError(f"`h` must be a positive number; got {h!r}") from None
    if not (math.isfinite(h) and h > 0):
        raise SpecError(f"`h` must be positive and finite; got {h!r}")
    if input_mode not in ("hold", "stages"):
        raise SpecError(f"input_mode must be 'hold' or 'stages'; got {input_mode!r}")
    if delays not in ("exact", None):
        raise SpecError(f"delays must be 'exact' or None for a stepper; got {delays!r} (to use an approximant, "
                        "pass the model through lpre_sym.approximate first)")
    if s.nd and delays is None:
        raise DelayError(f"model {s.name!r} has delays ({', '.join(s.d_names)}) but delays=None; use "
                         "delays='exact' or approximate them first (lpre_sym.approximate)")
    newton_iters = int(newton_iters)
    if newton_iters < 1:
        raise SpecError(f"newton_iters must be at least 1; got {newton_iters}")
    tau_v = np.asarray(s.tau0 if tau is None else tau, float).ravel()
    if tau_v.size != s.nd:
        raise DelayError(f"tau: expected {s.nd} values (delays {', '.join(s.d_names)}), got {tau_v.size}")
    for k in range(s.nd):
        if not (math.isfinite(tau_v[k]) and tau_v[k] > 0):
            raise DelayError(f"delay {s.d_names[k]!r}: tau = {tau_v[k]} must be positive and finite")
    return tab, h, newton_iters, tau_v


def _multirate_groups(s: System, substeps):
    """``(groups, slow)``: ``(prefix, k, state indices)`` per multirate group, and the other states.

    Raises
    ------
    SpecError
        A substep count that is not a positive integer.
    ModelError
        A prefix that names no (not yet grouped) state.
    """
    groups: List[Tuple[str, int, List[int]]] = []
    taken = set()
    for prefix, k in (substeps or {}).items():
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 1:
            raise SpecError(f"substeps[{prefix!r}] must be a positive integer; got {k!r}")
        idx = [i for i, n in enumerate(s.x_names) if n.startswith(prefix) and i not in taken]
        if not idx:
            raise ModelError(f"substeps: no state of model {s.name!r} starts with {prefix!r} "
                             f"(states: {', '.join(s.x_names)})")
        taken.update(idx)
        groups.append((prefix, int(k), idx))
    slow = [i for i in range(s.nx) if i not in taken]
    return groups, slow


def _grid_breaks(s: System, tau_v, h: float) -> List[int]:
    """The breaking points of the delay solution that fall on the step grid (step indices from the start)."""
    breaks = [0] if s.nd else []
    for k in range(s.nd):
        r = tau_v[k] / h
        if abs(r - round(r)) < 1e-9 * max(1.0, r) and round(r) not in breaks:
            breaks.append(int(round(r)))
    return breaks


def _input_times(c: List[float], slow, groups, input_mode: str) -> np.ndarray:
    """The fractions of h at which the columns of ``u`` are taken: the stage times (and 0, 1) with
    ``"stages"``, the step's start with ``"hold"``."""
    stage_times = set(c) if slow else set()
    for _, k, _ in groups:
        for j in range(k):
            stage_times.update((j + ci) / k for ci in c)
    if input_mode == "hold":
        return np.array([0.0])
    return np.array(sorted(stage_times | {0.0, 1.0}))


def _delay_notes(s: System, tau_v, h: float, q: int) -> List[str]:
    """Notes on delays off the step grid and on delays shorter than the interpolation stencil."""
    notes = []
    if s.nd:
        off = [s.d_names[k] for k in range(s.nd) if tau_v[k] / h % 1 > 1e-9 and 1 - tau_v[k] / h % 1 > 1e-9]
        if off:
            notes.append(f"delay(s) {', '.join(off)} are not multiples of h: breaking points fall inside steps, "
                         "which limits the global order to 2; choose h dividing the delays")
        short = [s.d_names[k] for k in range(s.nd) if tau_v[k] < (q // 2 + 1) * h]
        if short:
            notes.append(f"delay(s) {', '.join(short)} span less than the interpolation stencil: their values "
                         "are extrapolated from past points (explicit coupling)")
    return notes


class _StepAssembly:
    """The step's expressions over the symbols ``x, u, p, t``, for delay registers of given lengths.

    :meth:`assemble` may run more than once (the first pass, with generous registers, finds the points
    the stencils use); each pass makes its own ``hist`` symbol.
    """

    def __init__(self, s: System, tab, h: float, builder: _Builder, slow, groups, u_times, input_mode: str):
        self.s, self.tab, self.h, self.B = s, tab, h, builder
        self.slow, self.groups = slow, groups
        self.u_times, self.input_mode = u_times, input_mode
        self.c = [float(ci) for ci in tab.c]
        # the current pass's registers, step index since the start and algebraic variables (set by assemble)
        self.bufs: List[Any] = []
        self.nstep: Any = 0
        self.z_prev: Any = None
        self.z_run: Any = None
        self.X = ca.SX.sym("x", s.nx)
        self.U = ca.SX.sym("u", s.nu, len(u_times))
        self.P = ca.SX.sym("p", s.np_)
        self.T = ca.SX.sym("t")

    def ucol(self, cf):
        """The column of ``u`` for the stage time ``cf`` (fraction of h)."""
        if self.input_mode == "hold":
            return self.U[:, 0]
        j = int(np.argmin(np.abs(self.u_times - cf)))
        return self.U[:, j]

    def assemble(self, L):
        """``(hist, slices, nhist, [x_next, hist_next, z_next, status, y_next], d0)`` for registers of
        lengths ``L`` (dict k -> L_k)."""
        s, B = self.s, self.B
        Hs, slices, nh, bufs = self._history(L)
        B.flags = []
        self.bufs = bufs
        self.nstep = (self.T - Hs[0]) / self.h if s.nd else 0
        self.z_prev = Hs[slices["z"]] if s.nz else ca.SX(0, 1)
        self.z_run = self.z_prev
        x_next, raw = self._integrate()
        z_next, y_next, e_next = self._end_point(x_next)
        hist_next = self._next_history(Hs, z_next, e_next, L)
        status = self._status(raw, z_next, y_next)
        d0 = B.delays_at(0.0, bufs, self.nstep)
        return Hs, slices, nh, [x_next, hist_next, z_next, status, y_next], d0

    def _history(self, L):
        """``(hist symbol, slices, length, one register view per delay)`` (the layout of the module docstring)."""
        s = self.s
        nh = (1 if s.nd else 0) + s.nz + sum(L.values())
        Hs = ca.SX.sym("hist", nh)
        off = 0
        slices = {}
        if s.nd:
            slices["t_start"] = slice(0, 1)
            off = 1
        if s.nz:
            slices["z"] = slice(off, off + s.nz)
            off += s.nz
        bufs = []
        for k, dn in enumerate(s.d_names):
            slices[dn] = slice(off, off + L[k])
            bufs.append(Hs[off:off + L[k]])
            off += L[k]
        return Hs, slices, nh, bufs

    def _stage_rhs(self, cscale, coffset, group_idx, x_hold):
        """``(rhs, calls)`` for :func:`explicit_step`: stage i is the i-th call (explicit_step calls in stage
        order); the states outside ``group_idx`` are held at ``x_hold``."""
        calls = [0]

        def rhs(t_i, x_i):
            i = calls[0]
            calls[0] += 1
            cf = coffset + cscale * self.c[i]
            xf = x_hold
            if group_idx is not None:
                xf = _with(x_hold, group_idx, x_i)
            d = self.B.delays_at(cf, self.bufs, self.nstep)
            u_i = self.ucol(cf)
            z = self.B.solve_z(xf, self.z_run, self.z_prev, u_i, self.P, d)
            self.z_run = z
            fval = self.B.Ff(xf, z, u_i, self.P, d)
            return fval[group_idx] if group_idx is not None else fval
        return rhs, calls

    def _integrate(self):
        """``(x_next clamped, the unclamped values to check for finiteness)``: one step of h for the slow
        states, k steps of h/k per multirate group."""
        s, tab, h, X, T = self.s, self.tab, self.h, self.X, self.T
        x_new = [None] * s.nx
        raw = []
        if self.slow:
            rhs, calls = self._stage_rhs(1.0, 0.0, self.slow, X)
            xs = explicit_step(tab, rhs, T, X[self.slow], h)
            if calls[0] != tab.stages:  # pragma: no cover - guards the stage-order assumption
                raise RuntimeError("explicit_step did not evaluate the stages in order")
            for a, j in enumerate(self.slow):
                x_new[j] = xs[a]
        for prefix, k, idx in self.groups:
            xg = X[idx]
            hk = h / k
            for jsub in range(k):
                rhs, calls = self._stage_rhs(1.0 / k, jsub / k, idx, X)
                xg = explicit_step(tab, rhs, T + jsub * hk, xg, hk)
                raw.append(xg)  # checked before the limits: fmax/fmin would hide a NaN
                pos = {j: a for a, j in enumerate(idx)}
                xg = _clamp(xg, [(pos[i], lo, hi) for i, lo, hi in s.limits if i in pos])
            for a, j in enumerate(idx):
                x_new[j] = xg[a]
        x_next = ca.vertcat(*x_new) if s.nx else ca.SX(0, 1)
        raw.append(x_next)
        return _clamp(x_next, s.limits), raw

    def _end_point(self, x_next):
        """``(z, y, e)`` at t + h: delays there (stencils may use the new point), algebraics, outputs."""
        s, B, bufs, nstep = self.s, self.B, self.bufs, self.nstep
        u_end = self.ucol(1.0)
        d_end = []
        e_pre = []
        for k in range(s.nd):
            dk_partial = ca.vertcat(*(d_end + [ca.SX(0)] * (s.nd - k)))
            e_pre.append(B.Fe(x_next, self.z_run, u_end, self.P, dk_partial)[k])
            d_end.append(B.delay_value(k, 1.0, bufs, nstep, jmax=1, extra=e_pre))
        d_end = ca.vertcat(*d_end) if s.nd else ca.SX(0, 1)
        z_next = B.solve_z(x_next, self.z_run, self.z_prev, u_end, self.P, d_end, final=True)
        y_next = B.Fy(x_next, z_next, u_end, self.P, d_end)
        e_next = B.Fe(x_next, z_next, u_end, self.P, d_end)
        return z_next, y_next, e_next

    def _next_history(self, Hs, z_next, e_next, L):
        """``hist_next``: the start time, the new algebraics, each register shifted with ``e_k(t + h)`` in front."""
        s = self.s
        parts = []
        if s.nd:
            parts.append(Hs[0])
        if s.nz:
            parts.append(z_next)
        for k in range(s.nd):
            parts.append(e_next[k])
            if L[k] > 1:
                parts.append(self.bufs[k][: L[k] - 1])
        return ca.vertcat(*parts) if parts else ca.SX(0, 1)

    def _status(self, raw, z_next, y_next):
        """2 where a value of the new point is not finite, else 1 where a Newton solve did not converge, else 0."""
        newton_bad = ca.SX(0)
        for fl in self.B.flags:
            newton_bad = ca.fmax(newton_bad, fl)
        allv = ca.vertcat(*raw, z_next, y_next)
        n_all = allv.numel()
        finite = (ca.sum1(ca.fabs(allv) < _INF) >= n_all) if n_all else ca.SX(1)
        return ca.if_else(finite, newton_bad, 2)


def _sized_assembly(asm: _StepAssembly, tau_v):
    """``(L, asm.assemble(L))`` with each delay register just long enough for the points its stencils use
    (found by a first pass with generous registers)."""
    s, B, h = asm.s, asm.B, asm.h
    if s.nd:
        L0 = {k: int(math.ceil(tau_v[k] / h)) + 3 * B.q + 4 for k in range(s.nd)}
        asm.assemble(L0)
        L = {k: max(1, -B.needed_lo[k] + 1) for k in range(s.nd)}
        B.needed_lo = {k: 0 for k in range(s.nd)}
    else:
        L = {}
    parts = asm.assemble(L)
    if s.nd:
        used = {k: -B.needed_lo[k] + 1 for k in range(s.nd)}
        if any(used[k] > L[k] for k in L):  # pragma: no cover - the first pass bounds the second
            raise RuntimeError("delay register sizing failed")
    return L, parts


def build_stepper(model_or_system, method="rk4", h=1e-3, *, delays="exact", step_lag=(), substeps=None,
                  newton_iters: int = 4, newton_tol: float = 1e-8, input_mode: str = "hold",
                  tau=None, name: Optional[str] = None) -> Stepper:
    """Build one fixed step of a model as a pure-SX CasADi Function.

    Parameters
    ----------
    model_or_system : Model or System
    method : str or ButcherTableau
        ``"euler"``, ``"rk2"``, ``"heun"``, ``"rk4"``, ``"merson"`` or a tableau.
    h : float
        The step (s).
    delays : "exact" or None, keyword-only
        ``"exact"``: delays from shift registers (see the module docstring).
        None: the model must have no delays.
    step_lag : sequence of str or dict, keyword-only
        Algebraic variables that take the previous step's value during the
        step (paper 2's step-lagging); see :func:`lag_partition`.
    substeps : dict, keyword-only
        ``{prefix: k}``: states whose names start with ``prefix`` are
        integrated with ``h/k`` (k inner steps) while the other states are
        held at their values at the step's start; the other states take one
        step of h with these held at theirs (multirate).
    newton_iters, newton_tol : keyword-only
        Newton iterations per algebraic solve (unrolled in the graph), and the
        tolerance on the last increment behind ``status == 1``.
    input_mode : "hold" or "stages", keyword-only
        Layout of ``u``: see the module docstring.
    tau : array_like, keyword-only
        Delay values (s) overriding those at the model's parameter values.
    name : str, keyword-only
        Name of the CasADi Function (default ``"<model>_step"``).

    Returns
    -------
    Stepper

    Raises
    ------
    DelayError
        The model has delays and ``delays`` is None, or a τ is not positive.
    SpecError
        Unknown method, bad h, bad options.

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> m = Model("osc"); x = m.state("x", 1.0); v = m.state("v", 0.0)
    >>> m.ode(x, v); m.ode(v, -x)
    >>> st = build_stepper(m, "rk4", 0.01)
    >>> st.step.name_in(), st.nhist
    (['x', 'hist', 'u', 'p', 't'], 0)
    """
    s = as_system(model_or_system, "build_stepper")
    tab, h, newton_iters, tau_v = _checked_options(s, method, h, delays, input_mode, newton_iters, tau)
    groups, slow = _multirate_groups(s, substeps)
    lag = lag_partition(s, step_lag) if step_lag else (list(range(s.nz)), list(range(s.nz)), [], [])
    lag_names = tuple(s.z_names[i] for i in lag[2])
    lag_eqs = tuple(s.g_names[i] for i in lag[3])
    B = _Builder(s, tab, h, order=max(1, int(tab.order)), tau=tau_v, breaks=_grid_breaks(s, tau_v, h),
                 newton_iters=newton_iters, newton_tol=float(newton_tol), lag=lag)
    u_times = _input_times([float(ci) for ci in tab.c], slow, groups, input_mode)
    asm = _StepAssembly(s, tab, h, B, slow, groups, u_times, input_mode)
    L, (Hs, slices, nh, outs, d0) = _sized_assembly(asm, tau_v)
    fname = name or f"{s.name}_step"
    step = ca.Function(fname, [asm.X, Hs, asm.U, asm.P, asm.T], outs, ["x", "hist", "u", "p", "t"],
                       ["x_next", "hist_next", "z_next", "status", "y_next"])
    nst = tab.stages * ((1 if slow else 0) + sum(k for _, k, _ in groups))
    notes = _delay_notes(s, tau_v, h, B.q)
    st = Stepper(step=step, method=tab, h=h, system=s, nhist=nh, hist_slices=slices,
                 hist_len={s.d_names[k]: L[k] for k in range(s.nd)}, tau=tau_v, u_times=u_times,
                 input_mode=input_mode, rhs_evals_per_step=nst, step_lag=lag_names, lag_equations=lag_eqs,
                 substeps={p: k for p, k, _ in groups}, newton_iters=newton_iters,
                 newton_tol=float(newton_tol), notes=tuple(notes),
                 _d0=ca.Function("d0", [Hs, asm.T], [d0]) if s.nd else None)
    return st


def _clamp(x, limits):
    if not limits:
        return x
    parts = [x[i] for i in range(x.numel())]
    for i, lo, hi in limits:
        v = parts[i]
        if math.isfinite(lo):
            v = ca.fmax(v, lo)
        if math.isfinite(hi):
            v = ca.fmin(v, hi)
        parts[i] = v
    return ca.vertcat(*parts)


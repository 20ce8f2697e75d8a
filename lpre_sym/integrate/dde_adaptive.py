"""Embedded Runge–Kutta pairs with step control, with or without exact delays (``"NAME-adaptive"``).

The step is the delay step of :func:`lpre_sym.integrate.dde_step.build_dde_step`
over the dense Hermite history (no delays: an empty history); steps land on
the output times and the breaking points and are at most the shortest
delay, so every delayed value is known. ``jit=False``: one CasADi call per
step in a Python loop (step control needs the error first), the reference;
``jit=True``: the same loop in C (:mod:`lpre_sym.integrate.dde_native`),
taking the same steps.

The history's accuracy follows the method's order. Up to order 4 it is the
cubic Hermite interpolant of the steps' ends (error O(h⁴)). A method of
order 5 (``"dopri5-adaptive"``) with the cubic one would be as accurate as
the history, not as its tolerance (measured by ``tests/test_dopri5.py``);
the same call then also takes the half step from the step's start, and the
history reads each step by the quintic Hermite interpolant of its start,
midpoint and end (:class:`~lpre_sym.integrate.history.DenseHistory` with
``degree=5``), at twice the evaluations of a step. The tableau's continuous
extension (:attr:`~lpre_sym.integrate.tableaux.ButcherTableau.dense`) is not
used: the history is never read inside the step being taken (steps are at
most the shortest delay), its stages stay inside the step's Function, and
on past steps it is measured less accurate than the half step's quintic
(``tests/test_dopri5.py``).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import List

import casadi as ca
import numpy as np

from ..core.kernels import kernels
from ..core.memo import memo
from ..errors import SpecError

from .adaptive import _adaptive_failure, _adaptive_notes, _step_exponent, _why
from .base import Transient, _mat
from .dde_fixed import _cached_few, _dde_step, _start_point
from .dde_native import _ADAPT_DRIVER, _AdaptFrame, _compiled_start, _Driver, _run_adaptive_driver
from .history import DenseHistory, breaking_points, effective_delays, jump_breaks
from .piecewise import jumping_delays, snap_tolerance

__all__ = ["run_adaptive"]


def run_adaptive(s, mname, tab, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past, newton_iters,
                 newton_tol, max_steps, h_min, notes, names, jit=False, jumps=None, ustage=None, stepped=()):
    """Run an embedded pair with step control, with or without exact delays (``"NAME-adaptive"``).

    ``"dopri5-adaptive"`` (Dormand–Prince 5(4)) is the recommended method: its
    global error follows ``rtol`` on nonlinear problems, exact delays included
    (measured by ``tests/test_dopri5.py``). Merson's estimate is O(h⁵) only for
    linear problems with constant coefficients (O(h⁴) otherwise: its embedded
    solution is of order 3) while its step control assumes O(h⁵), so on a
    nonlinear problem its error drifts away from the tolerance as the
    tolerance tightens, far from it at the tight ones. Bogacki–Shampine
    3(2) controls a 2nd-order estimate: its error ratio grows as the
    tolerance tightens, and it needs many times the steps. Both measured on
    Hutchinson's equation by ``tests/test_dopri5.py``.

    The step is accepted when the error norm
    ``max_i |err_i| / (atol + rtol·max(|x_i|, |x_next,i|))`` (a max norm over
    the states) is at most 1. The next step is the last one times a safety
    factor times ``norm^(-1/(q+1))``, ``q`` the tableau's
    :attr:`~lpre_sym.integrate.tableaux.ButcherTableau.error_order` (at most its
    order ``p``: the exponent is ``1/(min(p, q)+1)``), within a growth limit
    (only when the step was not shortened by a landing) and cut limits, a
    rejected step retried shorter, a non-finite one shorter still (the
    constants: :func:`_new_step_size`). Steps land on the output times and the
    breaking points and are at most the shortest delay (every delayed value is
    then known); the history is cubic, or quintic with the steps' midpoints
    for a method of order 5 (the module docstring). ``jit=False``: one CasADi
    call per step in a Python loop; ``jit=True``: the same loop in C
    (:func:`_run_adaptive_driver`), taking the same steps.

    Parameters
    ----------
    s : System
        The model.
    mname : str
        The method's name, for results and messages.
    tab : ButcherTableau
        The pair (with an embedded estimate).
    h : float
        The first step tried, s.
    ufun : casadi.Function
        ``u(t)``.
    x0, z0, u0, p : numpy.ndarray
        Start values and parameters.
    t0, t_end : float
        The span.
    t_out : array_like or None
        Output times (the steps land on them); None: every accepted step.
    rtol, atol : float
        The tolerances of the error norm.
    past : None, callable or dict
        The past of the delays (None: constant).
    newton_iters, newton_tol
        The algebraic solve of the step.
    max_steps : int
        Steps (accepted and rejected) at most.
    h_min : float or None
        The smallest step (default relative to ``t_end``).
    notes : list of str
        Appended to.
    names : dict
        The result's names.
    jit : bool
        The loop in C.
    jumps : numpy.ndarray, optional
        The jump times of the inputs given as steps (:func:`lpre_sym.steps`) in ``(t0, t_end]``:
        breaking points (with those they make through the delays); at each (and where a delayed
        expression jumps with them) a step of zero length takes the values right of the jump (the
        algebraic variables, the history's second point there).
    ustage : casadi.Function, optional
        ``u(t, tm)`` (:func:`lpre_sym.integrate.inputs._stage_function`): the step inputs at the
        midpoint ``tm`` of the step a stage belongs to.
    stepped : sequence of int
        The indices of the step inputs.

    Returns
    -------
    Transient

    Raises
    ------
    SimulationError
        The step collapsed below ``h_min`` or ``max_steps`` was used up (with the partial result).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("hutchinson"); x = m.state("x", 0.5); m.ode(x, 1.2 * x * (1 - m.delay(x, 1.0)))
    >>> r = ls.simulate(m, 5.0, method="dopri5-adaptive", h=0.01, rtol=1e-8, atol=1e-10)
    >>> float(r.t[-1]), r.cost["rejected"] < r.cost["steps"]
    (5.0, True)
    """
    ds = _dde_step(s, tab, (), newton_iters, newton_tol)
    c, nc = ds.c, ds.ncol
    expo = _step_exponent(tab)
    jumps = np.zeros(0) if jumps is None else np.asarray(jumps, float)
    if jit:
        return _run_adaptive_jit(s, ds, tab, mname, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past,
                                 max_steps, h_min, expo, notes, names, (jumps, ustage, stepped))
    step, Udf, ukey = _adaptive_step(s, ds, ufun, ustage=ustage)

    def call(v):
        return step(ca.DM(v)).full().ravel()
    nx, nz, nd = s.nx, s.nz, s.nd
    H = _new_history(s, tab, t0, h)
    mid = H.degree == 5
    o_st, per_step = nx + nz + 3 * nd + nx, ds.rhs_evals_per_step * (2 if mid else 1)
    h_min, eps = _step_floors(h_min, t_end)
    tau, tau_min, breaks = _delay_parts(s, tab, t0, t_end)
    breaks, vjumps, H.snap = _with_jumps(s, tab, breaks, jumps, t0, t_end)
    _jump_note(s, jumps, notes)
    udot0 = np.array(Udf(t0)).ravel() if s.nu else np.zeros(0)
    z0, d0 = _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past)
    kk = np.repeat(np.arange(nd), nc)
    targets = list(t_out) if t_out is not None else []
    run = _LoopState(t0, x0.copy(), z0.copy(), h, [t0], [x0.copy()], [z0.copy()], [d0])
    while targets and run.ti < len(targets) and targets[run.ti] <= t0 + 1e-15:
        run.ti += 1
    while run.t < t_end - eps or _jump_due(run, vjumps, eps):
        if _jump_due(run, vjumps, eps):   # a step of zero length: the values right of the jump
            _zero_step(run, H, call, p, c, tau, kk, (nx, nz, nd, nc), mid)
            continue
        h_try, land = _landing(run, t_end, targets, breaks, eps, tau_min)
        D, Dd = _delays_over_step(H, run.t, h_try, c, tau, kk, nd, nc)
        w = [run.x, run.z, D.ravel(order="F"), Dd, p, (run.t, h_try)]
        if mid:   # the half step's delays
            Dm, Ddm = _delays_over_step(H, run.t, 0.5 * h_try, c, tau, kk, nd, nc)
            w += [Dm.ravel(order="F"), Ddm]
        out = call(np.concatenate(w))
        xn, zn = out[:nx], out[nx:nx + nz]
        en, edl, edr = (out[nx + nz + k * nd:nx + nz + (k + 1) * nd] for k in range(3))
        errv, fl = out[nx + nz + 3 * nd:o_st], out[o_st]
        e_norm = _error_norm(errv, run.x, xn, fl, rtol, atol, nx)
        if e_norm <= 1.0:
            t_start = run.t
            _advance(run, h_try, land, xn, zn, fl)
            if mid:   # (e, its slopes) at the half step's end
                H.append1(t_start + 0.5 * h_try, *(out[o_st + 1 + k * nd:o_st + 1 + (k + 1) * nd] for k in range(3)),
                          mid=True)
            if nd:
                H.append1(run.t, en, edl, edr)
            _record(run, targets, D)
        else:
            run.rejected += 1
        run.hc = _new_step_size(e_norm, h_try, run.hc, expo)
        if run.steps + run.rejected >= max_steps or run.hc < h_min:
            part = _adaptive_result(s, mname, run.ts, run.xs, run.zs, run.ds, ufun, p, run.steps, run.rejected,
                                    per_step, h, notes, names)
            raise _adaptive_failure(s, mname, _why(run.hc, h_min, max_steps), run.t, run.steps, run.rejected, part)
    _adaptive_notes(notes, run.newton_bad, nd, breaks, tau_min, H.degree)
    return _adaptive_result(s, mname, run.ts, run.xs, run.zs, run.ds, ufun, p, run.steps, run.rejected,
                            per_step, h, notes, names)


@dataclass
class _LoopState:
    """The Python loop's state: the current point, the step to try, the recorded points and the counters."""

    t: float
    x: np.ndarray
    z: np.ndarray
    hc: float                  # the step the controller proposes
    ts: List[float]
    xs: List[np.ndarray]
    zs: List[np.ndarray]
    ds: List[np.ndarray]       # the delays at the recorded points
    steps: int = 0
    rejected: int = 0
    newton_bad: int = 0        # accepted steps whose Newton solve did not converge
    ti: int = 0                # the next output time
    bi: int = 0                # the next breaking point
    ji: int = 0                # the next jump of a step input (a step of zero length there)


def _midpoints(s, tab) -> bool:
    """True when a run of ``tab`` keeps the steps' midpoints in a quintic history: delays and a method of order
    5 or more (see the module docstring)."""
    return bool(s.nd) and int(tab.order) >= 5


def _new_history(s, tab, t0, h):
    """An empty Hermite history for a run of ``tab`` from ``t0`` with steps up to about ``h`` (quintic with the
    midpoints, :func:`_midpoints`, else cubic)."""
    tau_max = float(s.tau0.max()) if s.nd else 0.0
    return DenseHistory(s.nd, t0, None, 1024, tau_max + 2 * h, degree=5 if _midpoints(s, tab) else 3)


def _step_floors(h_min, t_end):
    """``(h_min, eps)``: the smallest step allowed (default relative to ``t_end``) and the time tolerance."""
    if h_min is None:
        h_min = 1e-12 * max(1.0, abs(t_end))
    return h_min, 1e-13 * max(1.0, abs(t_end))


def _delay_parts(s, tab, t0, t_end):
    """``(tau, shortest tau or inf, breaking points in (t0, t_end])`` of the run (the breaking points cached)."""
    nd = s.nd
    tau_a = np.asarray(s.tau0, float)
    lv = int(tab.order) + 1
    brk = _cached_few(s, "dde_breaks", (tuple(tau_a.tolist()), float(t0), float(t_end), lv),
                      lambda: breaking_points(effective_delays(s, tau_a), t0, t_end, lv)) if nd else np.zeros(0)
    return tau_a, (float(tau_a.min()) if nd else math.inf), brk


def _landing(run: _LoopState, t_end, targets, breaks, eps, tau_min):
    """``(h_try, land)``: the proposed step shortened to land on ``t_end``, the next output time or breaking
    point (``land``, the time the step's end snaps to), and at most the shortest delay (``land`` None).
    Advances ``run.bi`` past the breaking points already reached."""
    t = run.t
    h_try, land = min(run.hc, t_end - t), t_end
    if targets and run.ti < len(targets) and targets[run.ti] - t <= h_try:
        h_try, land = targets[run.ti] - t, targets[run.ti]
    while run.bi < breaks.size and breaks[run.bi] <= t + eps:
        run.bi += 1
    if run.bi < breaks.size and breaks[run.bi] - t <= h_try:
        h_try, land = breaks[run.bi] - t, breaks[run.bi]
    if h_try > tau_min:
        h_try, land = tau_min, None
    return h_try, land


def _with_jumps(s, tab, breaks, jumps, t0, t_end):
    """``(breaks, value jumps, tolerance)``: the run's breaking points with those of the jumps of step inputs
    (:func:`~lpre_sym.integrate.history.jump_breaks`), the times of its steps of zero length, and the time
    within which a history read counts as at a stored point (``DenseHistory.snap``)."""
    if not jumps.size:
        return breaks, np.zeros(0), 0.0
    tau = np.asarray(s.tau0, float) if s.nd else np.zeros(0)
    jb, vj = jump_breaks(s, tau, jumps, t_end, int(tab.order) + 1)
    snap = snap_tolerance(t0, t_end, float(tau.max()) if tau.size else 0.0)
    allb = np.sort(np.concatenate([breaks, jb]))
    keep = np.concatenate([[True], np.diff(allb) > snap]) if allb.size else np.zeros(0, bool)
    return allb[keep], vj, snap


def _jump_note(s, jumps, notes) -> None:
    if len(jumps):
        notes.append(f"step inputs: {len(jumps)} jump(s) integrated exactly (the steps land on them"
                     + (" and on the breaking points they make through the delays" if s.nd else "") + ")")


def _jump_due(run: _LoopState, vjumps, eps) -> bool:
    """Whether the run stands at the next jump time (those passed are skipped)."""
    while run.ji < vjumps.size and vjumps[run.ji] < run.t - eps:
        run.ji += 1
    return run.ji < vjumps.size and vjumps[run.ji] <= run.t + eps


def _zero_step(run: _LoopState, H, call, p, c, tau, kk, dims, mid):
    """A step of zero length at a jump time: the algebraic variables solved with the inputs right of it, the
    history's second point there (the limits of a delayed expression that jumps), the recorded point's values
    right of the jump."""
    nx, nz, nd, nc = dims
    D, Dd = _delays_over_step(H, run.t, 0.0, c, tau, kk, nd, nc)
    w = [run.x, run.z, D.ravel(order="F"), Dd, p, (run.t, 0.0)] + ([D.ravel(order="F"), Dd] if mid else [])
    out = call(np.concatenate(w))
    run.z = out[nx:nx + nz]
    if nd:
        H.append1(run.t, *(out[nx + nz + k * nd:nx + nz + (k + 1) * nd] for k in range(3)))
    if run.ts[-1] == run.t:
        run.zs[-1], run.ds[-1] = run.z, D[:, -1]
    run.ji += 1


def _delays_over_step(H, t, h_try, c, tau, kk, nd, nc):
    """``(D, Dd)``: the delays at the step's stage times (nd, nc) and their slopes at its end, from the left
    and from the right (read from the history ``H``). With jumps of step inputs (``H.snap``) a stage after the
    step's start reads from the left (the step ends at a breaking point at most), the start and a step of
    zero length from the right."""
    if not nd:
        return np.zeros((0, nc)), np.zeros(0)
    tq = (t + h_try * c[None, :] - tau[:, None]).ravel()
    if H.snap:
        left = np.broadcast_to((c[None, :] > 0) & (h_try > 0), (nd, nc)).ravel()
        end, ke = tq[nc - 1::nc], kk[nc - 1::nc]
        v = H(tq, kk, left)[0]
        return v.reshape(nd, nc), np.concatenate([H(end, ke, np.ones(nd, bool))[1], H(end, ke, np.zeros(nd, bool))[1]])
    v, dv = H(tq, kk)
    dl = H(tq[nc - 1::nc], kk[nc - 1::nc], "left")[1]
    return v.reshape(nd, nc), np.concatenate([dl, dv[nc - 1::nc]])


def _advance(run: _LoopState, h_try, land, xn, zn, fl):
    """Move ``run`` to the end of an accepted step, ``(xn, zn)``; its time snaps to ``land`` within rounding."""
    run.steps += 1
    t = run.t
    run.t = land if (land is not None and abs(t + h_try - land) <= 1e-12 * max(1.0, abs(land))) else t + h_try
    run.x, run.z = xn, zn
    run.newton_bad += int(fl > 0)


def _record(run: _LoopState, targets, D):
    """Record the point reached, with the delays at the step's end (last column of ``D``): at the next output
    time only when there are output times, else every point."""
    t = run.t
    if targets:
        if not (run.ti < len(targets) and abs(t - targets[run.ti]) <= 1e-12 * max(1.0, abs(t))):
            return
        run.ti += 1
    run.ts.append(t); run.xs.append(run.x); run.zs.append(run.z); run.ds.append(D[:, -1])


def _error_norm(errv, x, xn, fl, rtol, atol, nx):
    """The step's error norm, max |err| / (atol + rtol·max(|x|, |x_next|)); inf where the new point is not
    finite or the step's status is 2 (a step accepted when this is at most 1)."""
    scale = atol + rtol * np.maximum(np.abs(x), np.abs(xn))
    e_norm = float(np.max(np.abs(errv) / scale)) if nx else 0.0
    if not np.isfinite(e_norm) or not np.all(np.isfinite(xn)) or fl >= 2:
        e_norm = np.inf
    return e_norm


def _new_step_size(e_norm, h_try, hc, expo):
    """The next proposed step after a step of ``h_try`` with error norm ``e_norm`` (accepted when <= 1): grown
    at most 5× (only when the step was not shortened by a landing, or shrinking), cut at least to a tenth."""
    if e_norm <= 1.0:
        fac = 5.0 if e_norm == 0 else min(5.0, max(0.2, 0.9 * e_norm ** (-expo)))
        return h_try * fac if h_try >= hc * (1 - 1e-12) or fac < 1 else hc
    fac = 0.2 if not np.isfinite(e_norm) else max(0.1, 0.9 * e_norm ** (-expo))
    return h_try * fac


def _run_adaptive_jit(s, ds, tab, mname, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past, max_steps,
                      h_min, expo, notes, names, steps_info=(np.zeros(0), None, ())):
    """:func:`run_adaptive`'s loop in C (:func:`_run_adaptive_driver`) with the start point and fixed part of
    the run (:class:`_AdaptFrame`) computed here, memoised for a constant past. ``steps_info``: the jumps, the
    stage inputs and the indices of the step inputs (:func:`run_adaptive`); the C loop lands on the jumps and
    their breaking points, and records the values right of a jump (:func:`_adaptive_step`); it keeps no second
    point in the history, so a delayed expression that jumps with a step input is refused."""
    jumps, ustage, stepped = steps_info
    _refuse_jumping_delays(s, stepped, jumps)
    _jump_note(s, jumps, notes)
    step, Udf, first, start, ukey = _adaptive_step(s, ds, ufun, record=True, ustage=ustage)
    drv = _cached_few(s, "dde_adapt_driver", (id(ds), ukey),
                      lambda: _Driver(step, s.name, _ADAPT_DRIVER, "lpre_dde_adapt", extra=(start,)))
    notes.append("jit: the adaptive loop (step control, landing, the Hermite history, the output) in C "
                 "around the CasADi-generated step")
    nd = s.nd
    H = _new_history(s, tab, t0, h)
    h_min, eps = _step_floors(h_min, t_end)
    work, keep = drv.workspace()
    try:
        def frame(Hb):
            """The run's fixed part from its values (start point, output times, the C loop's arguments)."""
            tau, tau_min, breaks = _delay_parts(s, tab, t0, t_end)
            breaks = _with_jumps(s, tab, breaks, jumps, t0, t_end)[0]   # (no delayed expression jumps)
            if past is None and not s.nz:   # the start point in one compiled call
                z_0, d_0, yu0 = _compiled_start(drv, work, s, Hb, x0, z0, u0, p, t0)
            else:
                udot0 = np.array(Udf(t0)).ravel() if s.nu else np.zeros(0)
                z_0, d_0 = _start_point(s, ds, Hb, x0, z0, u0, udot0, p, t0, tau, past)
                yu0 = np.array(first(t0, x0, z_0, p, d_0)).ravel() if s.ny + s.nu else np.zeros(0)
            tgt = np.ascontiguousarray(t_out, dtype=float) if t_out is not None else np.zeros(0)
            ti = int(np.searchsorted(tgt, t0 + 1e-15, "right"))   # (the output times at t0: the start)
            return _AdaptFrame(s, ds, Hb, yu0, x0, z_0, d_0, p, t0, t_end, h, eps, tgt, ti, breaks, tau, rtol,
                               atol, tau_min, h_min, expo, max_steps, past)
        if past is None and not s.nz:
            # a constant past: everything but the loop depends on the call's values only (memoised)
            f = lambda a: np.asarray(a, float).tobytes()  # noqa: E731
            key = (id(ds), ukey, mname, float(h), float(t0), float(t_end), float(rtol), float(atol),
                   float(h_min), int(max_steps), f(x0), f(z0), f(u0), f(p),
                   None if t_out is None else f(t_out))
            fr = _cached_few(s, "dde_adapt_frame", key,
                             lambda: frame(DenseHistory(nd, t0, None, 4, H.window, degree=H.degree)))
            H.append(fr.T0, fr.E0, fr.dE0)
        else:
            fr = frame(H)
        return _run_adaptive_driver(drv, work, fr, H, s, ds, mname, h, notes, names)
    finally:
        drv.release(work, keep)


def _refuse_jumping_delays(s, stepped, jumps) -> None:
    """The compiled adaptive loop keeps one point per time in its history: refuse a run in which a delayed
    expression jumps with a step input (it depends on one, directly or through the algebraic variables)."""
    found = jumping_delays(s, stepped) if s.nd and len(jumps) else []
    if found:
        d, u = found[0]
        raise SpecError(f"simulate(jit=True): the delayed expression {d!r} jumps with the input {u!r} (given as "
                        f"steps, first jump at t = {float(jumps[0]):g}); the compiled adaptive loop cannot keep "
                        "both limits of a jump in its history: run with jit=False (the same steps in Python, "
                        "exact), or with a fixed-step Runge–Kutta method (jit=True)")


def _right_of_end(step, w, out, s, nc, nw):
    """The record of a step with step inputs (:func:`_adaptive_step`): a step of zero length at the step's end
    (the inputs right of it) gives the algebraic variables recorded and carried, and the history's slope from
    the right there; the rest of ``out`` is the step's own. The compiled loop keeps one point per time, so at a
    jump the history then has the slopes from both sides (what the Python loop's two points there hold)."""
    nx, nz, nd = s.nx, s.nz, s.nd
    iD = nx + nz
    ip = iD + nd * nc + 2 * nd
    xn, zn = out[:nx], out[nx:nx + nz]
    ends, dd = ca.vec(ca.repmat(w[iD + (nc - 1) * nd:iD + nc * nd], 1, nc)), w[iD + nd * nc:ip]
    w0 = [xn, zn, ends, dd, w[ip:ip + s.np_], w[nw], 0] + ([ends, dd] if nw > ip + s.np_ + 2 else [])
    out0 = step(ca.vertcat(*w0))
    zr = out0[nx:nx + nz]
    edr = out0[iD + 2 * nd:iD + 3 * nd]   # (the history's [e; left slope; right slope] start at iD)
    return xn, zr, ca.vertcat(xn, zr, out[iD:iD + 2 * nd], edr, out[iD + 3 * nd:])


def _adaptive_step(s, ds, ufun, record=False, ustage=None):
    """The adaptive step with the inputs inside, all results in one vector (fewer conversions per step):
    ``(w = [x; z; vec(d); vec(ddot); p; t; h]) -> [x_next; z_next; e; vec(edot); err; status]``, and the
    inputs' slope ``udot(t)``; SX unless an input is interpolated (MX). Cached per step and input. With the
    midpoints (:func:`_midpoints`) ``w`` ends with the half step's ``[vec(d); vec(ddot)]`` and the results with
    its ``[e; vec(edot)]`` (the status is the worse of the two steps').
    ``record``: for the C loop, ``w`` with the time the step's end is recorded at (the landing point it
    snaps to) appended and the outputs and inputs there appended to the results (``[...; y; u]``), as
    :func:`_adaptive_result` computes them; a third Function ``(t, x, z, p, d) -> [y; u]`` for the first point.
    ``ustage``: the inputs at the stages with the step inputs at the step's midpoint
    (:func:`lpre_sym.integrate.inputs._stage_function`); the recorded algebraic variables and outputs are
    then those of a step of zero length at the step's end (the values right of a jump there)."""
    ukey = None
    if s.nu:   # (simulate memoises u(t) by the inputs' structure: hashed once per Function)
        ukey = memo(ufun, "structure_hash", None, lambda: hashlib.sha256(ufun.serialize().encode()).hexdigest())
    if ustage is not None:
        ukey += "/" + memo(ustage, "structure_hash", None,
                           lambda: hashlib.sha256(ustage.serialize().encode()).hexdigest())

    def uat(t, tm):
        """The inputs at the stage time ``t`` of a step with midpoint ``tm``."""
        return ufun(t) if ustage is None else ustage(t, tm)

    def build_record():
        step, Udf = _cached_few(s, "dde_adaptive_step", (id(ds), ukey), build)
        nc = ds.ncol
        SYM = ca.SX if ufun.is_a("SXFunction") else ca.MX
        nw = step.size1_in(0)
        w = SYM.sym("w", nw + 1)               # [the step's w; the time the step's end is recorded at]
        iD = s.nx + s.nz
        D = ca.reshape(w[iD:iD + s.nd * nc], s.nd, nc)
        ip = iD + s.nd * nc + 2 * s.nd
        u_end = ufun(w[nw]) if s.nu else SYM(0, 1)
        out = step(w[:nw])
        xn, zn = out[:s.nx], out[s.nx:s.nx + s.nz]
        if ustage is not None and (s.nz or s.nd):
            xn, zn, out = _right_of_end(step, w, out, s, nc, nw)
        Fy = kernels(s).outputs
        y_end = Fy(xn, zn, u_end, w[ip:ip + s.np_], D[:, nc - 1]) if s.ny else SYM(0, 1)
        rec = ca.Function("dde_adaptive", [w], [ca.vertcat(out, y_end, u_end)])
        tm, xm, zm = SYM.sym("t"), SYM.sym("x", s.nx), SYM.sym("z", s.nz)
        pm, dm = SYM.sym("p", s.np_), SYM.sym("d", s.nd)
        um = ufun(tm) if s.nu else SYM(0, 1)
        ym = Fy(xm, zm, um, pm, dm) if s.ny else SYM(0, 1)
        first = ca.Function("dde_first", [tm, xm, zm, pm, dm], [ca.vertcat(ym, um)])
        # the start point for a constant past without algebraic variables (_start_point's values)
        u0m = SYM.sym("u0", s.nu)
        eu = ca.Function("e_past", [s.x, s.z, s.u, s.p], [s.undelayed_e()])(xm, zm, u0m, pm)
        udm = Udf(tm) if s.nu else SYM(0, 1)
        e0, ed0 = ds.edot(xm, zm, u0m, pm, eu, udm, SYM.zeros(s.nd, 2))
        y0 = Fy(xm, zm, um, pm, eu) if s.ny else SYM(0, 1)
        start = ca.Function("dde_start", [ca.vertcat(tm, xm, zm, u0m, pm)],
                            [ca.vertcat(eu, e0, ed0[:, 1] if s.nd else SYM(0, 1), y0, um)])
        return rec, Udf, first, start

    def build():
        nc = ds.ncol
        SYM = ca.SX if ufun.is_a("SXFunction") else ca.MX
        xm, zm = SYM.sym("x", s.nx), SYM.sym("z", s.nz)
        Dm, Ddm = SYM.sym("d", s.nd, nc), SYM.sym("ddot", s.nd, 2)
        pm, tm, hm = SYM.sym("p", s.np_), SYM.sym("t"), SYM.sym("h")
        if s.nu:
            Um = ca.horzcat(*[uat(tm + float(ci) * hm, tm + 0.5 * hm) for ci in ds.c])
            te = SYM.sym("te")
            Udf = ca.Function("udot", [te], [ca.jacobian(ufun(te), te)])
            Udm = Udf(tm + hm)
        else:
            Um, Udm, Udf = SYM(0, nc), SYM(0, 1), None
        xn_, zn_, en_, edn_, err_, fl_, _ = ds.step(xm, zm, Dm, Ddm, Um, Udm, pm, tm, hm)
        w = ca.vertcat(xm, zm, ca.vec(Dm), ca.vec(Ddm), pm, tm, hm)
        out = [xn_, zn_, en_, ca.vec(edn_), err_, fl_]
        if _midpoints(s, ds.method):   # the half step from the same start: the history's midpoint
            hh = 0.5 * hm
            Dh, Ddh = SYM.sym("dh", s.nd, nc), SYM.sym("ddoth", s.nd, 2)
            Uh = ca.horzcat(*[uat(tm + float(ci) * hh, tm + 0.5 * hm) for ci in ds.c]) if s.nu else SYM(0, nc)
            Udh = Udf(tm + hh) if s.nu else SYM(0, 1)
            _, _, eh_, edh_, _, flh_, _ = ds.step(xm, zm, Dh, Ddh, Uh, Udh, pm, tm, hh)
            w = ca.vertcat(w, ca.vec(Dh), ca.vec(Ddh))
            out[5] = ca.fmax(fl_, flh_)
            out += [eh_, ca.vec(edh_)]
        return ca.Function("dde_adaptive", [w], [ca.vertcat(*out)]), Udf
    if record:
        return _cached_few(s, "dde_adaptive_record", (id(ds), ukey), build_record) + (ukey,)
    return _cached_few(s, "dde_adaptive_step", (id(ds), ukey), build) + (ukey,)


def _adaptive_result(s, mname, ts, xs, zs, ds_, ufun, p, steps, rejected, per_step, h, notes, names):
    n = len(ts)
    t = np.array(ts)
    X = np.array(xs).reshape(n, s.nx).T
    Z = np.array(zs).reshape(n, s.nz).T
    U = _mat(ufun.map(n)(t.reshape(1, -1)), s.nu, n)
    Dv = np.array(ds_).reshape(n, s.nd).T
    Fy = kernels(s).outputs
    Y = _mat(Fy.map(n)(X, Z, U, p, Dv), s.ny, n)
    vals = {}
    for names_, arr in ((s.x_names, X), (s.z_names, Z), (s.y_names, Y), (s.u_names, U)):
        for i, nm in enumerate(names_):
            vals[nm] = arr[i]
    cost = {"steps": steps, "rhs_evals": per_step * (steps + rejected), "rejected": rejected}
    return Transient(t, vals, names, cost, mname, h, notes, None, s.name)


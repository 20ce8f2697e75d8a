"""Embedded Runge–Kutta pairs with step control, with or without exact delays (``"NAME-adaptive"``).

The step is the delay step of :func:`lpre_sym.integrate.dde_step.build_dde_step`
over the dense Hermite history (no delays: an empty history); steps land on
the output times and the breaking points and are at most the shortest
delay, so every delayed value is known. ``jit=False``: one CasADi call per
step in a Python loop (step control needs the error first), the reference;
``jit=True``: the same loop in C (:mod:`lpre_sym.integrate.dde_native`),
taking the same steps.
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

from .adaptive import _adaptive_failure, _adaptive_notes, _why
from .base import Transient, _mat
from .dde_fixed import _cached_few, _dde_step, _start_point
from .dde_native import _ADAPT_DRIVER, _AdaptFrame, _compiled_start, _Driver, _run_adaptive_driver
from .history import DenseHistory, breaking_points, effective_delays

__all__ = ["run_adaptive"]


def run_adaptive(s, mname, tab, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past, newton_iters,
                 newton_tol, max_steps, h_min, notes, names, jit=False):
    """An embedded pair with step control over the Hermite history; steps land on breaking points
    and are at most the shortest delay (every delayed value is then known). ``jit=False``: one CasADi call
    per step in a Python loop; ``jit=True``: the same loop in C (:func:`_run_adaptive_driver`)."""
    ds = _dde_step(s, tab, (), newton_iters, newton_tol)
    c, nc = ds.c, ds.ncol
    expo = 1.0 / (int(tab.error_order) + 1)
    if jit:
        return _run_adaptive_jit(s, ds, tab, mname, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past,
                                 max_steps, h_min, expo, notes, names)
    step, Udf, ukey = _adaptive_step(s, ds, ufun)

    def call(v):
        return step(ca.DM(v)).full().ravel()
    nx, nz, nd = s.nx, s.nz, s.nd
    H = _new_history(s, t0, h)
    h_min, eps = _step_floors(h_min, t_end)
    tau, tau_min, breaks = _delay_parts(s, tab, t0, t_end)
    udot0 = np.array(Udf(t0)).ravel() if s.nu else np.zeros(0)
    z0, d0 = _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past)
    kk = np.repeat(np.arange(nd), nc)
    targets = list(t_out) if t_out is not None else []
    run = _LoopState(t0, x0.copy(), z0.copy(), h, [t0], [x0.copy()], [z0.copy()], [d0])
    while targets and run.ti < len(targets) and targets[run.ti] <= t0 + 1e-15:
        run.ti += 1
    while run.t < t_end - eps:
        h_try, land = _landing(run, t_end, targets, breaks, eps, tau_min)
        D, Dd = _delays_over_step(H, run.t, h_try, c, tau, kk, nd, nc)
        out = call(np.concatenate([run.x, run.z, D.ravel(order="F"), Dd, p, (run.t, h_try)]))
        xn, zn = out[:nx], out[nx:nx + nz]
        en, edl, edr = out[nx + nz:nx + nz + nd], out[nx + nz + nd:nx + nz + 2 * nd], \
            out[nx + nz + 2 * nd:nx + nz + 3 * nd]
        errv, fl = out[nx + nz + 3 * nd:-1], out[-1]
        e_norm = _error_norm(errv, run.x, xn, fl, rtol, atol, nx)
        if e_norm <= 1.0:
            _advance(run, h_try, land, xn, zn, fl)
            if nd:
                H.append1(run.t, en, edl, edr)
            _record(run, targets, D)
        else:
            run.rejected += 1
        run.hc = _new_step_size(e_norm, h_try, run.hc, expo)
        if run.steps + run.rejected >= max_steps or run.hc < h_min:
            part = _adaptive_result(s, mname, run.ts, run.xs, run.zs, run.ds, ufun, p, run.steps, run.rejected,
                                    ds.rhs_evals_per_step, h, notes, names)
            raise _adaptive_failure(s, mname, _why(run.hc, h_min, max_steps), run.t, run.steps, run.rejected, part)
    _adaptive_notes(notes, run.newton_bad, nd, breaks, tau_min)
    return _adaptive_result(s, mname, run.ts, run.xs, run.zs, run.ds, ufun, p, run.steps, run.rejected,
                            ds.rhs_evals_per_step, h, notes, names)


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


def _new_history(s, t0, h):
    """An empty Hermite history for a run from ``t0`` with steps up to about ``h``."""
    tau_max = float(s.tau0.max()) if s.nd else 0.0
    return DenseHistory(s.nd, t0, None, 1024, tau_max + 2 * h)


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


def _delays_over_step(H, t, h_try, c, tau, kk, nd, nc):
    """``(D, Dd)``: the delays at the step's stage times (nd, nc) and their slopes at its end, from the left
    and from the right (read from the history ``H``)."""
    if not nd:
        return np.zeros((0, nc)), np.zeros(0)
    tq = (t + h_try * c[None, :] - tau[:, None]).ravel()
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
                      h_min, expo, notes, names):
    """:func:`run_adaptive`'s loop in C (:func:`_run_adaptive_driver`) with the start point and fixed part of
    the run (:class:`_AdaptFrame`) computed here, memoised for a constant past."""
    step, Udf, first, start, ukey = _adaptive_step(s, ds, ufun, record=True)
    drv = _cached_few(s, "dde_adapt_driver", (id(ds), ukey),
                      lambda: _Driver(step, s.name, _ADAPT_DRIVER, "lpre_dde_adapt", extra=(start,)))
    notes.append("jit: the adaptive loop (step control, landing, the Hermite history, the output) in C "
                 "around the CasADi-generated step")
    nd = s.nd
    H = _new_history(s, t0, h)
    h_min, eps = _step_floors(h_min, t_end)
    work, keep = drv.workspace()
    try:
        def frame(Hb):
            """The run's fixed part from its values (start point, output times, the C loop's arguments)."""
            tau, tau_min, breaks = _delay_parts(s, tab, t0, t_end)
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
            fr = _cached_few(s, "dde_adapt_frame", key, lambda: frame(DenseHistory(nd, t0, None, 4, H.window)))
            H.append(fr.T0, fr.E0, fr.dE0)
        else:
            fr = frame(H)
        return _run_adaptive_driver(drv, work, fr, H, s, ds, mname, h, notes, names)
    finally:
        drv.release(work, keep)


def _adaptive_step(s, ds, ufun, record=False):
    """The adaptive step with the inputs inside, all results in one vector (fewer conversions per step):
    ``(w = [x; z; vec(d); vec(ddot); p; t; h]) -> [x_next; z_next; e; vec(edot); err; status]``, and the
    inputs' slope ``udot(t)``; SX unless an input is interpolated (MX). Cached per step and input.
    ``record``: for the C loop, ``w`` with the time the step's end is recorded at (the landing point it
    snaps to) appended and the outputs and inputs there appended to the results (``[...; y; u]``), as
    :func:`_adaptive_result` computes them; a third Function ``(t, x, z, p, d) -> [y; u]`` for the first point."""
    ukey = None
    if s.nu:   # (simulate memoises u(t) by the inputs' structure: hashed once per Function)
        ukey = memo(ufun, "structure_hash", None, lambda: hashlib.sha256(ufun.serialize().encode()).hexdigest())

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
            Um = ca.horzcat(*[ufun(tm + float(ci) * hm) for ci in ds.c])
            te = SYM.sym("te")
            Udf = ca.Function("udot", [te], [ca.jacobian(ufun(te), te)])
            Udm = Udf(tm + hm)
        else:
            Um, Udm, Udf = SYM(0, nc), SYM(0, 1), None
        xn_, zn_, en_, edn_, err_, fl_, _ = ds.step(xm, zm, Dm, Ddm, Um, Udm, pm, tm, hm)
        w = ca.vertcat(xm, zm, ca.vec(Dm), ca.vec(Ddm), pm, tm, hm)
        return ca.Function("dde_adaptive", [w], [ca.vertcat(xn_, zn_, en_, ca.vec(edn_), err_, fl_)]), Udf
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


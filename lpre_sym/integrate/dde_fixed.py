"""Fixed-step runs with exact delays by the method of steps over the dense history.

A fixed step that contains a breaking point is split there; the run advances
in chunks of the steps whose delayed values are all known (those within the
shortest delay of the chunk's start): one ``mapaccum`` call per chunk, so
there is no Python per step. With ``jit=True`` and a constant past the whole
loop is C (:mod:`lpre_sym.integrate.dde_native`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..core.kernels import consistent_z
from ..core.memo import memo
from ..core.native import compiled
from ..errors import LpreWarning, SimulationError, warn
from .base import Run, Transient, _mat, _on_grid, _outputs_at
from .dde_native import _Driver, _run_driver
from .dde_step import build_dde_step
from .history import (DenseHistory, breaking_points, check_memory, effective_delays, fixed_grid, jump_breaks,
                      past_function)
from .inputs import _sample, _sample_pieces
from .piecewise import run_jumps, snap_tolerance
from .registry import METHODS, method as _method
from .step_check import _step_check

__all__ = ["run_fixed", "simulate_fixed"]

# steps per mapaccum chunk (at most; the shortest delay bounds it too)
_CHUNK_STEPS = 2000


def _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past):
    """Consistent z0 and the history's first point (e, de/dt at t0+). A constant past is the start rule of
    :mod:`lpre_sym.core.start`: z0 at rest, Newton on g with every delay equal to its undelayed
    expression (as the generated C's NAME_init). With a given past the past of the algebraic variables
    defaults to their start values, which depend on the delays' values: a short fixed point."""
    kk = np.arange(s.nd)
    if past is None and s.nz:
        z0 = consistent_z(s, x0, z0, u0, p, at_rest=True)
    for _ in range(8 if past is not None else 1):
        H.past = past_function(s, x0, z0, u0, p, past)
        d0, dd0 = H(t0 - tau, kk)
        z_new = consistent_z(s, x0, z0, u0, p, d0)
        done = s.nz == 0 or np.max(np.abs(z_new - z0)) <= 1e-12 * (1 + np.max(np.abs(z_new)))
        z0 = z_new
        if done:
            break
    if s.nz:  # (without algebraic variables the past above is already the final one)
        H.past = past_function(s, x0, z0, u0, p, past)
        d0, dd0 = H(t0 - tau, kk)
    dd0 = np.column_stack([dd0, dd0])
    e0, ed0 = ds.edot(x0, z0, u0, p, d0, udot0, dd0)
    e0, ed0 = np.array(e0).ravel(), np.array(ed0).reshape(s.nd, 2)[:, 1]
    if not np.all(np.isfinite(e0)):  # (a non-finite slope shows up as a non-finite first step)
        raise SimulationError(f"model {s.name!r}: the delayed expressions are not finite at the start point")
    H.append(np.array([t0]), e0[None, :], ed0[None, :])
    return z0, d0


def _memo_start(s, ds, H, x0, z0, u0, udot0, p, t0, tau):
    """:func:`_start_point` for a constant past, memoised by the start values (a repeated run from the same
    point costs a lookup): fills ``H`` the same way; returns ``(z0, d0, the delays' constant past)``."""
    f = lambda a: np.asarray(a, float).tobytes()  # noqa: E731
    key = (id(ds), f(x0), f(z0), f(u0), f(udot0), f(p), float(t0))

    def build():
        Hs = DenseHistory(s.nd, t0, None, 4, 1.0)
        zs, ds0 = _start_point(s, ds, Hs, x0, z0, u0, udot0, p, t0, tau, None)
        return zs, ds0, s.delay_values(x0, zs, u0, p), Hs.past, Hs.T[:1].copy(), Hs.E[:1].copy(), Hs.dE[:1].copy()
    zs, ds0, epast, past_fn, T, E, dE = _cached_few(s, "dde_start", key, build)
    H.past = past_fn
    H.append(T, E, dE)
    return zs.copy(), ds0.copy(), epast


def _dde_step(s, mname, step_lag, newton_iters, newton_tol):
    # a registered tableau is known by its name; any other by its full coefficients
    tab = _method(mname)
    label = tab.name if METHODS.get(tab.name) is tab else repr(tab)
    key = ("dde_step", label, repr(step_lag), int(newton_iters), float(newton_tol))
    return s.cached(key, lambda: build_dde_step(s, mname, step_lag=step_lag, newton_iters=newton_iters,
                                                newton_tol=newton_tol))


def _udot(sample_u, times, nu, stepped=None):
    """Input slopes by central differences (the inputs are callables of t); 0 for the inputs given as steps
    (``stepped``, a mask: constant on each step)."""
    dt = 1e-6 * np.maximum(1.0, np.abs(times))
    if not nu:
        return np.zeros((0,) + times.shape)
    out = (sample_u(times + dt) - sample_u(times - dt)) / (2 * dt)
    if stepped is not None and np.any(stepped):
        out[np.asarray(stepped, bool)] = 0.0
    return out


def run_fixed(s, mname, h, t0, n_steps, x0, z0, u0, p, sample_u, varying, past, step_lag, newton_iters,
              newton_tol, jit=False, jumps=None, stepped=None):
    """A fixed-step run with exact delays over a numeric history (see the module docstring).

    ``sample_u(times, starts=None, lengths=None) -> (nu, *times.shape)`` (with the steps' starts and lengths:
    a step input at the midpoint of its step). ``jumps``: the jump times of the step inputs (``stepped``,
    their mask), breaking points like the start, each with a step of zero length (the values right of it).
    Returns ``(X, Z, Y, status, z0, d0, steps, rhs_evals)`` on the uniform grid ``t0 + k h`` (k = 1 … n_steps;
    status per uniform step, the worst of its parts).
    """
    tab = _method(mname)
    tau = np.asarray(s.tau0, float)
    tau_max = float(tau.max())
    span = n_steps * h
    npts = check_memory(s.name, s.nd, tau_max, h, span, n_out=n_steps + 1,
                        per_out=2 * (s.nx + s.nz + s.ny) + s.nu + 2 + 6 * s.nd)   # results + the C loop's history
    ds = _dde_step(s, mname, step_lag, newton_iters, newton_tol)
    jumps = np.zeros(0) if jumps is None else np.asarray(jumps, float)
    breaks, grid, ipos, ts, hs, starts, M = _cached_few(
        s, "dde_fixed_plan", (int(tab.order), float(t0), float(h), int(n_steps), jumps.tobytes()),
        lambda: _fixed_plan(s, tau, int(tab.order), t0, h, n_steps, jumps))
    N, c, nc = hs.size, ds.c, ds.ncol
    n_zero = int(np.count_nonzero(hs == 0.0)) if jumps.size else 0
    F = s.cached(("dde_chunk", id(ds), M, bool(jit)), lambda: _chunk_function(ds, M, jit))
    H = DenseHistory(s.nd, t0, None, 2 * (npts + breaks.size) + M + 4, tau_max + 2 * h)
    if jumps.size:
        H.snap = snap_tolerance(t0, t0 + n_steps * h, tau_max)
    nd, nu = s.nd, s.nu
    if nu:
        Uall = sample_u(ts[None, :] + hs[None, :] * c[:, None], ts[None, :], hs[None, :]).transpose(2, 1, 0) \
            .reshape(N, nc * nu)
        Udall = _udot(sample_u, grid[1:], nu, stepped).T if varying else np.zeros((N, nu))
    else:
        Uall, Udall = np.zeros((N, 0)), np.zeros((N, 0))
    udot0 = _udot(sample_u, np.array([t0]), nu, stepped)[:, 0] if (nu and varying) else np.zeros(nu)
    epast = None
    if past is None:
        z0, d0, epast = _memo_start(s, ds, H, x0, z0, u0, udot0, p, t0, tau)
    else:
        z0, d0 = _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past)
    if jit and past is None:  # the whole loop in C
        drv = s.cached(("dde_driver", id(ds)), lambda: _Driver(_packed_step(ds), s.name))
        Xd, Zd, Od, _ = _run_driver(drv, ds, ts, hs, Uall, Udall, p, tau, epast, x0, z0,
                                    H.E[H.lo], H.dEr[H.lo], t0, H.snap)
        S = Od[3 * nd].copy()
        S[~np.isfinite(S)] = 2.0
        return _finish(Xd, Zd, Od[3 * nd + 1:], S, ipos, z0, d0, N, ds, n_zero)
    kk = np.broadcast_to(np.arange(nd)[None, None, :], (M, nc, nd)).ravel()
    kend = np.broadcast_to(np.arange(nd)[None, :], (M, nd)).ravel()
    X = np.full((s.nx, N), np.nan)
    Z = np.full((s.nz, N), np.nan)
    Y = np.full((s.ny, N), np.nan)
    S = np.full(N, 2.0)
    x, z = x0, z0
    o_e, o_st = nd, 3 * nd                       # rows of the packed output: e, edot (left, right), status, y
    for i, j in starts:
        n = j - i
        st = np.arange(i, i + M).clip(max=j - 1)                          # padded with the last step
        v, dl, dr = _chunk_reads(H, ts[st], hs[st], c, tau, kk, kend)
        hpad = hs[st].copy()
        hpad[n:] = 0.0                                                    # padding steps do nothing
        W = np.hstack([v.reshape(M, nc * nd), dl.reshape(M, nd), dr.reshape(M, nd),
                       Uall[st], Udall[st], ts[st][:, None], hpad[:, None]])
        with np.errstate(all="ignore"):
            Xc, Zc, Oc = F(x, z, W.T, p)
        Xc, Zc, Oc = _mat(Xc, s.nx, M), _mat(Zc, s.nz, M), _mat(Oc, 3 * nd + 1 + s.ny, M)
        Sc = Oc[o_st]
        X[:, i:j], Z[:, i:j], Y[:, i:j], S[i:j] = Xc[:, :n], Zc[:, :n], Oc[o_st + 1:, :n], Sc[:n]
        if np.any(Sc[:n] >= 2):
            break
        H.append(grid[i + 1:j + 1], Oc[:o_e, :n].T, Oc[o_e:o_e + nd, :n].T, Oc[o_e + nd:o_st, :n].T)
        x = Xc[:, n - 1]
        z = Zc[:, n - 1] if s.nz else z
    return _finish(X, Z, Y, S, ipos, z0, d0, N, ds, n_zero)


def _chunk_reads(H, ts, hs, c, tau, kk, kend):
    """The delays a chunk of steps (starts ``ts``, lengths ``hs``) reads at its stage times, (M, nc, nd)
    flattened, and their slopes at the steps' ends from before and from after. With jumps of step inputs
    (``H.snap``) a stage after a step's start reads from the left (the step ends at a breaking point at most),
    the start and a step of zero length from the right."""
    tq = ts[:, None, None] + hs[:, None, None] * c[None, :, None] - tau[None, None, :]
    end = tq[:, -1, :].ravel()
    if not H.snap:
        v, dv = H(tq.ravel(), kk)                                        # (M, nc, nd) flattened
        dl = H(end, kend, "left")[1]                                     # slopes at the steps' ends, from before
        return v, dl, dv.reshape(tq.shape)[:, -1, :]
    left = np.broadcast_to((c[None, :, None] > 0) & (hs[:, None, None] > 0), tq.shape).ravel()
    v = H(tq.ravel(), kk, left)[0]
    dl = H(end, kend, np.ones(end.size, bool))[1]
    dr = H(end, kend, np.zeros(end.size, bool))[1]
    return v, dl, dr


def _fixed_plan(s, tau, order, t0, h, n_steps, jumps=None):
    """What a fixed-step run's grid depends on (the delays, the method's order, t0, h, the steps, the jumps of
    step inputs), memoised: the breaking points, the grid with them inserted, the uniform points' positions,
    the step starts and lengths, and the chunks (the steps whose delayed values are all known at the chunk's
    start)."""
    tau_min = float(np.min(tau))
    t_last = t0 + n_steps * h
    breaks = breaking_points(effective_delays(s, tau), t0, t_last, order + 1)
    jb = jump_breaks(s, tau, jumps, t_last, order + 1) if jumps is not None and jumps.size else None
    grid, ipos = fixed_grid(t0, h, n_steps, breaks, jb)
    if jb is not None:
        breaks = np.concatenate([breaks, jb[0]])
    ts, hs = grid[:-1], np.diff(grid)
    N = hs.size
    starts = []
    i = 0
    while i < N:
        j = int(np.searchsorted(grid, grid[i] + tau_min + 1e-9 * h, "right")) - 1
        j = min(max(j, i + 1), N, i + _CHUNK_STEPS)
        starts.append((i, j))
        i = j
    M = max(j - i for i, j in starts)
    for a in (breaks, grid, ipos, ts, hs):   # shared by the runs that hit the memo
        a.flags.writeable = False
    return breaks, grid, ipos, ts, hs, tuple(starts), M


def _finish(X, Z, Y, S, ipos, z0, d0, N, ds, n_zero=0):
    """The split steps' results on the uniform grid; status per uniform step, the worst of its parts. The steps
    counted without the ``n_zero`` of zero length (at the jumps of step inputs)."""
    cols = ipos[1:] - 1
    status = np.maximum.reduceat(S, ipos[:-1]) if N else S
    bad = np.flatnonzero(status >= 2)
    if bad.size:
        status[bad[0]:] = 2.0
    return (_columns(X, cols), _columns(Z, cols), _columns(Y, cols), status, z0, d0, N - n_zero,
            N * ds.rhs_evals_per_step)


def _columns(A, cols):
    """``A[:, cols]``; for the transposed view of a row-major block (the compiled loop's), as a gather of its
    rows (contiguous copies instead of a strided walk of the whole block)."""
    if A.ndim == 2 and A.strides[0] < A.strides[1]:
        return A.T[cols].T
    return A[:, cols]


def _prepend(col, A):
    """``np.hstack([col[:, None], A])`` into a row-major block (each variable's row contiguous, as the result's
    arrays and np.interp want them)."""
    out = np.empty((A.shape[0], A.shape[1] + 1))
    out[:, 0] = col
    out[:, 1:] = A
    return out


def _packed_step(ds) -> ca.Function:
    """The step with one packed column of per-step data: ``(x, z, w, p) -> (x_next, z_next, out)``,
    ``w = [vec(d); vec(ddot); vec(u); udot; t; h]``, ``out = [e; vec(edot); status; y]``."""
    s, nc = ds.system, ds.ncol
    nd, nu = s.nd, s.nu
    sizes = [nd * nc, 2 * nd, nu * nc, nu, 1, 1]
    w = ca.SX.sym("w", sum(sizes))
    parts = ca.vertsplit(w, list(np.cumsum([0] + sizes)))
    D, Dd, U = ca.reshape(parts[0], nd, nc), ca.reshape(parts[1], nd, 2), ca.reshape(parts[2], nu, nc)
    x, z, p = ca.SX.sym("x", s.nx), ca.SX.sym("z", s.nz), ca.SX.sym("p", s.np_)
    xn, zn, e, ed, _, status, y = ds.step(x, z, D, Dd, U, parts[3], p, parts[4], parts[5])
    return ca.Function("dde_packed", [x, z, w, p], [xn, zn, ca.vertcat(e, ca.vec(ed), status, y)])


def _chunk_function(ds, M: int, jit: bool):
    """The packed step iterated M times (mapaccum): three arguments per chunk instead of nine (the
    numpy -> CasADi conversions are the overhead)."""
    F = _packed_step(ds).mapaccum("steps", M, 2)
    return compiled(F, ds.system.name) if jit else F


def _cached_few(s, name, key, build, keep=8):
    """``build()`` memoised on the system for the last ``keep`` keys (inputs and spans vary between runs):
    the one memo of :func:`lpre_sym.simulate` (``_memo``), dropped with the system when the model changes."""
    return memo(s, name, key, build, keep)


def simulate_fixed(run: Run) -> Transient:
    """A fixed-step Runge–Kutta run with exact delays by the method of steps (h ≤ min τ)."""
    s, mname, h, ins, p, t0, t_out, notes = run.system, run.method, run.h, run.inputs, run.p, run.t0, run.t_out, \
        run.notes
    x0, z0, u0, t_end, names = run.x0, run.z0, run.u0, run.t_end, run.names
    jit, newton_iters = run.jit, run.newton_iters
    n_steps = int(math.ceil((t_end - t0) / h - 1e-9))   # (the caller notes a t_end off the grid)
    varying = any(i.const is None for i in ins)
    jumps = run_jumps(ins, t0, t0 + n_steps * h, 1e-9 * h)

    def sample_u(times, starts=None, lengths=None):
        if not ins:
            return np.zeros((0,) + np.shape(times))
        if starts is None:
            return np.stack([_sample(inp, times) for inp in ins])
        return np.stack([_sample_pieces(inp, times, starts, lengths) for inp in ins])

    X, Z, Y, status, z0, d0, nst, nrhs = run_fixed(s, mname, h, t0, n_steps, x0, z0, u0, p, sample_u, varying,
                                                   run.past, run.step_lag, newton_iters, run.newton_tol, jit,
                                                   jumps, [i.steps is not None for i in ins])
    if jit:
        notes.append("jit: the DDE step compiled to C (CasADi code generation)")
    if run.warn:
        _step_check(s, mname, h, x0, z0, u0, p, notes, None, check=run.check)
    if nst > n_steps:
        notes.append(f"exact delays: {nst - n_steps} step(s) split at breaking points of the delay solution"
                     + (" (and of the jumps of step inputs)" if jumps.size else ""))
    if jumps.size:
        notes.append(f"step inputs: {jumps.size} jump(s) integrated exactly (breaking points, the history "
                     "keeping both limits)")
    t = t0 + h * np.arange(n_steps + 1)
    y0 = _outputs_at(s, x0, z0, u0, p, d0)
    X, Z, Y = _prepend(x0, X), _prepend(z0, Z), _prepend(y0, Y)
    uvals = np.vstack([_sample(inp, t) for inp in ins]) if s.nu else np.zeros((0, n_steps + 1))
    cost = {"steps": nst, "rhs_evals": nrhs, "rejected": 0}

    def build(upto):
        return s.by_name(X, Z, Y, uvals, upto)

    bad = np.flatnonzero(status >= 2)
    if bad.size:
        k = int(bad[0])
        col = k + 1
        culprit, value = "?", float("nan")
        for names_, arr in ((s.x_names, X), (s.z_names, Z), (s.y_names, Y)):
            nf = [i for i in range(len(names_)) if not np.isfinite(arr[i, col])]
            if nf:
                culprit, value = names_[nf[0]], arr[nf[0], col]
                break
        part = Transient(t[:col], build(col), names, {**cost, "steps": k}, mname, h, notes, status[:k],
                                s.name)
        raise SimulationError(
            f"model {s.name!r}: the transient became non-finite at t = {t[col]:.6g} (step {k + 1} of {n_steps}, "
            f"method {mname}, h = {h:g}): {culprit!r} is {value}. "
            "Check the step against the stability limit (lpre_sym.step_advice) and the model's domain; "
            "the result up to there is in the exception's .result", part)
    nb = int(np.count_nonzero(status == 1))
    if nb:
        first = float(t[int(np.flatnonzero(status == 1)[0]) + 1])
        msg = (f"the {newton_iters} Newton iterations for the algebraic variables did not converge in {nb} step(s) "
               f"(first at t = {first:.6g}); raise newton_iters or reduce h")
        notes.append(msg)
        warn(f"model {s.name!r}: {msg}", LpreWarning)
    vals = build(n_steps + 1)
    if t_out is not None:
        vals = {nm: np.interp(t_out, t, v) for nm, v in vals.items()}
        # per output time, the largest code of the steps since the previous one
        hi = np.clip(np.ceil((t_out - t0) / h - 1e-9), 0, n_steps).astype(int)
        lo = np.concatenate([[0], hi[:-1]])
        if status.size:
            idx = np.minimum(np.concatenate([lo, hi[-1:]]), status.size - 1)
            worst = np.maximum.reduceat(status, idx)[:-1]
            status = np.where(hi > lo, worst, 0.0)
        else:
            status = np.zeros(t_out.size)
        if not _on_grid(t_out, t0, h):
            notes.append("t_out is off the step grid: values linearly interpolated between steps")
        t = t_out
    return Transient(t, vals, names, cost, mname, h, notes, status, s.name)


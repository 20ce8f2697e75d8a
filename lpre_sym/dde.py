"""Exact delays as delay differential equations: breaking points, a dense numeric history, the runs.

:func:`lpre_sym.simulate.simulate` sends a model with exact delays here (fixed
step methods with ``h`` no longer than the shortest delay, and the adaptive
methods). The organisation is the method of steps:

* the step is a CasADi Function (:func:`lpre_sym.stepper.build_dde_step`)
  that takes the delayed values at its stage times as *inputs* and returns
  the delayed expressions ``e_k`` and their time derivatives at its end;
* the history is a numeric store of ``(t, e, de/dt)`` (:class:`DenseHistory`),
  read by cubic Hermite interpolation in batched numpy. Its size is the
  points within the longest delay, not graph symbols, so τ/h = 10⁶ costs
  memory only; a history that does not fit in memory is refused before the
  run (:func:`check_memory`);
* the solution of a delay equation is non-smooth at the breaking points
  ``t0 + Σ k_i τ_i`` (:func:`breaking_points`). Steps land on them: a fixed
  step that contains one is split there, and the adaptive step is cut to
  reach it. With that, and the Hermite history (error O(h⁴)), RK4 keeps
  order 4 with τ off the step grid;
* fixed-step runs advance in chunks of the steps whose delayed values are all
  known (those within the shortest delay of the chunk's start): one
  ``mapaccum`` call per chunk, so there is no Python per step. Adaptive runs
  take one CasADi call per step in a Python loop (step control needs the
  error first), the reference; with ``jit=True`` that whole loop is C around
  the generated step (:data:`_ADAPT_DRIVER`), taking the same steps;
* :func:`lpre_sym.codegen.codegen` with ``delay_history="dense"`` emits the
  fixed-step loop as embeddable C (a ring sized for the longest delay, the
  same Hermite C, the same steps).

Examples
--------
>>> from lpre_sym.dde import breaking_points
>>> breaking_points([1.0, 1.5], 0.0, 3.2, levels=2).tolist()
[1.0, 1.5, 2.0, 2.5, 3.0]
"""

from __future__ import annotations

import ctypes
import math
import os
from typing import Callable, List

import casadi as ca
import numpy as np

from ._numerics import kernels
from .errors import DelayError, SimulationError, memory_budget as _memory_budget

__all__ = ["breaking_points", "effective_delays", "DenseHistory", "check_memory", "history_points"]

# a breaking point closer than this fraction of h to a grid point is taken as on it
_SNAP = 1e-6
# steps per mapaccum chunk (at most; the shortest delay bounds it too)
_CHUNK_STEPS = 2000
# bytes of history and output below which the memory is not probed (a Python process has more)
_ALWAYS_FITS = 64 * 1024


def breaking_points(tau, t0: float, t_end: float, levels: int) -> np.ndarray:
    """The discontinuity times ``t0 + Σ k_i τ_i`` with ``1 <= Σ k_i <= levels`` inside ``(t0, t_end)``.

    A constant (or any) past generally joins the solution with a jump of the
    first derivative at ``t0``; the delays propagate it, one derivative
    higher per level. ``levels = order + 1`` covers every jump a method of
    that order can see.

    Parameters
    ----------
    tau : array_like
        The delays (s), positive.
    t0, t_end : float
    levels : int

    Returns
    -------
    numpy.ndarray
        Sorted, without duplicates (relative 1e-12).

    Examples
    --------
    >>> breaking_points([0.7], 0.0, 3.0, levels=5).round(6).tolist()
    [0.7, 1.4, 2.1, 2.8]
    """
    tau = np.unique(np.asarray(tau, float).ravel())
    if tau.size and not np.all(tau > 0):
        raise DelayError(f"breaking points need positive delays; got {tau.tolist()}")
    span = float(t_end) - float(t0)
    pts = np.zeros(1)
    found = []
    for _ in range(int(levels)):
        if tau.size == 0:
            break
        nxt = _unique((pts[:, None] + tau[None, :]).ravel())
        nxt = nxt[nxt < span * (1 - 1e-12)]
        if nxt.size == 0:
            break
        found.append(nxt)
        pts = nxt
    out = _unique(np.concatenate(found)) if found else np.zeros(0)
    return float(t0) + out


def effective_delays(s, tau) -> np.ndarray:
    """The delays through which a jump reaches the states in one pass: each τ_k, and for a delayed
    expression that uses another delay's value, the sums along that chain (a jump travels through
    ``e_k`` unchanged in order, so the chain acts as one delay for the breaking points)."""
    tau = np.asarray(tau, float)
    eff: List[set] = []
    for k in range(s.nd):
        mine = {float(tau[k])}
        for j in range(k):
            if ca.depends_on(s.e[k], s.d[j]):
                mine |= {float(tau[k]) + t for t in eff[j]}
        eff.append(mine)
    return np.array(sorted(set().union(*eff))) if eff else np.zeros(0)


def _unique(v: np.ndarray) -> np.ndarray:
    v = np.sort(v)
    if v.size < 2:
        return v
    keep = np.concatenate([[True], np.diff(v) > 1e-12 * np.maximum(1.0, np.abs(v[1:]))])
    return v[keep]


# ---------------------------------------------------------------------------
# memory
# ---------------------------------------------------------------------------

def history_points(tau_max: float, h: float, span: float) -> int:
    """Points the history holds at most: those within the longest delay (or the run) at step h."""
    return int(math.ceil(min(float(tau_max), float(span)) / float(h))) + 2


def check_memory(model_name: str, nd: int, tau_max: float, h: float, span: float, *, n_out: int = 0,
                 per_out: int = 0) -> int:
    """Refuse, before a run, a history (or output) that cannot fit in memory.

    Returns the number of history points.

    Raises
    ------
    SimulationError
        The history within the longest delay (``(1 + 2 nd)`` doubles per point,
        doubled for the sliding store) or the output would exceed half the
        available memory; the message gives the sizes and what to change.

    Examples
    --------
    >>> check_memory("m", 1, 1000.0, 1e-3, 10.0)
    10002
    """
    pts = history_points(tau_max, h, span)
    need = 2.0 * 8.0 * (1 + 2 * nd) * pts
    out = 8.0 * n_out * per_out
    if need + out <= _ALWAYS_FITS:   # (the probe reads /proc/meminfo: more than a short run's C loop)
        return pts
    budget = _memory_budget()
    if need + out > budget:
        raise SimulationError(
            f"model {model_name!r}: exact delays with τ_max = {tau_max:g} s at h = {h:g} need a history of "
            f"{pts:.3g} points ({need / 2**30:.3g} GiB){f' and an output of {out / 2**30:.3g} GiB' if out else ''}, "
            f"more than the {budget / 2**30:.3g} GiB available: use a larger h, or approximate the long delays "
            "(delays='auto' with f_max, or a dict by delay name)")
    return pts


# ---------------------------------------------------------------------------
# the history
# ---------------------------------------------------------------------------

class DenseHistory:
    """The delayed expressions' history: ``(t, e, de/dt)`` read by cubic Hermite interpolation.

    Points are appended in time order; points older than ``window`` before
    the newest are dropped when the store is compacted (a sliding buffer of
    fixed capacity, contiguous so that lookups are one ``searchsorted``).
    Targets before ``t0`` are read from ``past(times) -> (e, de/dt)``.

    Parameters
    ----------
    nd : int
    t0 : float
    past : callable
        ``past(times) -> (E, dE)``, arrays (nd, len(times)).
    capacity : int
        Points kept at most (grown when a run needs more, adaptive steps).
    window : float
        Time span that must stay readable behind the newest point.

    Examples
    --------
    >>> import numpy as np
    >>> H = DenseHistory(1, 0.0, lambda t: (np.zeros((1, t.size)), np.zeros((1, t.size))), 8, 10.0)
    >>> tt = np.linspace(0, 1, 5); H.append(tt, np.sin(tt)[:, None], np.cos(tt)[:, None])
    >>> v, dv = H(np.array([0.3, -1.0]), np.array([0, 0]))
    >>> round(float(v[0]), 5), float(v[1])
    (0.29552, 0.0)
    """

    def __init__(self, nd: int, t0: float, past: Callable, capacity: int, window: float):
        cap = max(4, int(capacity))
        self.nd, self.t0, self.past, self.window = nd, float(t0), past, float(window)
        self.T = np.empty(cap)
        self.E = np.empty((cap, nd))
        self.dE = np.empty((cap, nd))    # slope from the left at each point
        self.dEr = np.empty((cap, nd))   # slope from the right (differs at a kink of e itself)
        self.lo = 0
        self.n = 0

    def __len__(self):
        return self.n - self.lo

    @property
    def t_last(self) -> float:
        return float(self.T[self.n - 1])

    def append(self, T, E, dE, dEr=None):
        """Add points ``T`` (m,) with values ``E`` and slopes ``dE`` (left), ``dEr`` (right; default dE),
        arrays (m, nd)."""
        m = len(T)
        if self.n + m > self.T.size:
            self._compact(m)
        self.T[self.n:self.n + m] = T
        self.E[self.n:self.n + m] = E
        self.dE[self.n:self.n + m] = dE
        self.dEr[self.n:self.n + m] = dE if dEr is None else dEr
        self.n += m

    def append1(self, t, e, de, der):
        """Add one point."""
        if self.n + 1 > self.T.size:
            self._compact(1)
        self.T[self.n] = t
        self.E[self.n] = e
        self.dE[self.n] = de
        self.dEr[self.n] = der
        self.n += 1

    def _compact(self, m):
        if self.n > self.lo:
            newest = self.T[self.n - 1]
            keep = int(np.searchsorted(self.T[self.lo:self.n], newest - self.window, "right")) - 1 + self.lo
            keep = max(self.lo, keep)
        else:
            keep = self.lo
        live = self.n - keep
        if live + m > self.T.size:  # grow (adaptive steps smaller than planned)
            cap = max(2 * self.T.size, live + m)
            if 8.0 * cap * (1 + 3 * self.nd) > _memory_budget():
                raise SimulationError(
                    f"the delay history needs {cap:.3g} points within {self.window:g} s, more than the memory "
                    "available: the steps are too small for the delays; use a larger h_min or rtol, or "
                    "approximate the long delays (delays='auto' with f_max)")
            for name in ("T", "E", "dE", "dEr"):
                old = getattr(self, name)
                new = np.empty((cap,) + old.shape[1:])
                new[:live] = old[keep:self.n]
                setattr(self, name, new)
        else:
            self.T[:live] = self.T[keep:self.n]
            self.E[:live] = self.E[keep:self.n]
            self.dE[:live] = self.dE[keep:self.n]
            self.dEr[:live] = self.dEr[keep:self.n]
        self.lo, self.n = 0, live

    def __call__(self, tq: np.ndarray, k: np.ndarray, side: str = "right"):
        """Values and derivatives of ``e_k`` at times ``tq`` (flat arrays of equal length); at a stored
        point, ``side`` says which limit of the slope (the piece after it, or before it)."""
        T = self.T[self.lo:self.n]
        right = side == "right"
        if T.size >= 2 and (tq.min() >= self.t0 if right else tq.min() > self.t0):
            return self._hermite(T, tq, k, side)
        v = np.empty(tq.size)
        dv = np.empty(tq.size)
        pastm = tq < self.t0 if right else tq <= self.t0
        if np.any(pastm):
            Ep, dEp = self.past(tq[pastm])
            kk = k[pastm]
            cols = np.arange(kk.size)
            v[pastm] = Ep[kk, cols]
            dv[pastm] = dEp[kk, cols]
        now = ~pastm
        if not np.any(now):
            return v, dv
        tn, kn = tq[now], k[now]
        if T.size == 1:
            v[now] = self.E[self.lo, kn]
            dv[now] = self.dEr[self.lo, kn]
            return v, dv
        v[now], dv[now] = self._hermite(T, tn, kn, side)
        return v, dv

    def _hermite(self, T, tn, kn, side="right"):
        i = np.minimum(np.maximum(np.searchsorted(T, tn, side) - 1, 0), T.size - 2)   # (np.clip is slow)
        t_a, t_b = T[i], T[i + 1]
        hh = t_b - t_a
        s = (tn - t_a) / hh
        j = i + self.lo
        y0, y1 = self.E[j, kn], self.E[j + 1, kn]
        d0, d1 = self.dEr[j, kn] * hh, self.dE[j + 1, kn] * hh
        s2 = s * s
        s3 = s2 * s
        return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * d0 + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * d1,
                ((6 * s2 - 6 * s) * (y0 - y1) + (3 * s2 - 4 * s + 1) * d0 + (3 * s2 - 2 * s) * d1) / hh)


def past_function(s, x0, z0, u0, p, past) -> Callable:
    """``past_e(times) -> (E, dE)``: the delayed expressions in the past (t < t0), and their slope.

    None: constant at the start values. Otherwise a past as for
    :meth:`lpre_sym.stepper.Stepper.initial_history` (delays inside delayed
    expressions take their undelayed value there); slopes by central
    differences.
    """
    e0 = s.delay_values(x0, z0, u0, p)
    if past is None:
        def const(times):
            m = np.size(times)
            return np.repeat(e0[:, None], m, 1), np.zeros((s.nd, m))
        return const
    from .stepper import _past_reader

    values_at = _past_reader(s, np.asarray(x0, float), np.asarray(z0, float), np.asarray(u0, float), past)
    eu = s.cached("dde_eu", lambda: ca.Function("e_undelayed", [s.x, s.z, s.u, s.p], [s.undelayed_e()]))

    def at(times):
        pts = [values_at(float(t)) for t in times]
        X, Z, U = (np.stack([np.asarray(q[i], float) for q in pts], axis=1) for i in range(3))
        E = np.array(eu.map(len(times))(X, Z, U, p)).reshape(s.nd, -1)
        return E

    def fun(times):
        times = np.asarray(times, float).ravel()
        dt = 1e-6 * np.maximum(1.0, np.abs(times))
        E = at(times)
        dE = (at(times + dt) - at(times - dt)) / (2 * dt)
        if not (np.all(np.isfinite(E)) and np.all(np.isfinite(dE))):
            raise DelayError(f"model {s.name!r}: a delayed expression is not finite in the given past")
        return E, dE
    return fun


# ---------------------------------------------------------------------------
# shared pieces of the runs
# ---------------------------------------------------------------------------

def _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past):
    """Consistent z0 and the history's first point (e, de/dt at t0+). The past of the algebraic
    variables defaults to their start values, which depend on the delays' values: a short fixed point."""
    from .stepper import consistent_z

    kk = np.arange(s.nd)
    for _ in range(8):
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


def fixed_grid(t0: float, h: float, n_steps: int, breaks: np.ndarray):
    """The uniform grid with the breaking points inserted; returns (grid, index of each uniform point)."""
    uni = t0 + h * np.arange(n_steps + 1)
    if breaks.size:
        j = np.clip(np.searchsorted(uni, breaks), 1, n_steps)
        near = np.minimum(np.abs(uni[j] - breaks), np.abs(uni[j - 1] - breaks))
        extra = breaks[near > _SNAP * h]
    else:
        extra = np.zeros(0)
    if extra.size == 0:
        return uni, np.arange(n_steps + 1)
    grid = np.concatenate([uni, extra])
    order = np.argsort(grid, kind="stable")
    grid = grid[order]
    pos = np.empty(order.size, int)
    pos[order] = np.arange(order.size)
    return grid, pos[: n_steps + 1]


def _dde_step(s, mname, step_lag, newton_iters, newton_tol):
    from .stepper import build_dde_step

    key = ("dde_step", str(mname), repr(step_lag), int(newton_iters), float(newton_tol))
    return s.cached(key, lambda: build_dde_step(s, mname, step_lag=step_lag, newton_iters=newton_iters,
                                                newton_tol=newton_tol))


def compiled(F: ca.Function, model_name: str) -> "CFunction":
    """``F`` as C: CasADi's code generation and the system compiler, called through ctypes.

    Cached in the JIT cache directory (:func:`lpre_sym.codegen.cache_dir`) under
    ``<model>-dde-<hash>.so``, the hash of the Function and the compiler, through
    :func:`lpre_sym.codegen.cached_library` (verified by its record before it is loaded).

    Raises
    ------
    CompilerError
        No working C compiler, or the generated code did not compile.
    """
    import hashlib
    import re

    from .codegen import _compiler_identity, c_compiler, cached_library

    cc = c_compiler()
    flags = ["-O2", "-ffp-contract=off", "-shared", "-fPIC"]   # no fused multiply-adds: the same rounding as numpy
    key = hashlib.sha256("\0".join([ca.__version__, F.serialize(), _compiler_identity(tuple(cc)), " ".join(cc),
                                     " ".join(flags)]).encode()).hexdigest()[:24]
    base = re.sub(r"[^A-Za-z0-9_]", "_", model_name) or "model"

    def write_sources(work):
        src = f"dde_{key}.c"
        cg = ca.CodeGenerator(src)
        cg.add(F)
        cg.generate(work + os.sep)
        return [src]

    path, _ = cached_library(f"{base}-dde", key, write_sources, (F.name(),), cc=cc, flags=flags)
    return CFunction(F, path)


class CFunction:
    """A code-generated CasADi Function called with pointers to numpy arrays (dense arguments).

    CasADi's own call converts every double between numpy and DM (about 0.1 µs each), which dominates a
    compiled step; here the arguments are passed in place and the results written into numpy arrays.
    Calling returns the results as arrays of the Function's output shapes.
    """

    def __init__(self, F: ca.Function, path: str):
        import ctypes

        self.F, self.path = F, path
        self.lib = ctypes.CDLL(path)
        name = F.name()
        self.fn = getattr(self.lib, name)
        work = getattr(self.lib, f"{name}_work")
        ll = ctypes.c_longlong
        n = [ll(), ll(), ll(), ll()]
        work(*[ctypes.byref(v) for v in n])
        self.n_arg, self.n_res = max(n[0].value, F.n_in()), max(n[1].value, F.n_out())
        self.iw = np.zeros(max(1, n[2].value), dtype=np.int64)
        self.w = np.zeros(max(1, n[3].value))
        P = ctypes.POINTER(ctypes.c_double)
        self.fn.argtypes = [ctypes.POINTER(P), ctypes.POINTER(P), ctypes.POINTER(ll), P, ctypes.c_int]
        self.fn.restype = ctypes.c_int
        self._P, self._ct = P, ctypes
        self.shapes_in = [(F.size1_in(i), F.size2_in(i)) for i in range(F.n_in())]
        self.shapes_out = [(F.size1_out(i), F.size2_out(i)) for i in range(F.n_out())]
        for i in range(F.n_in()):
            if not F.sparsity_in(i).is_dense():  # pragma: no cover - our Functions are dense
                raise TypeError("CFunction needs dense inputs")

    def __call__(self, *args):
        ct, P = self._ct, self._P
        keep = []
        argv = (P * self.n_arg)()
        for i, (a, (r, c)) in enumerate(zip(args, self.shapes_in)):
            a = np.asarray(a, dtype=float)
            a = np.asfortranarray(a.reshape(r, c, order="F") if a.size == r * c and a.shape != (r, c) else a)
            if a.shape != (r, c):
                raise ValueError(f"argument {i}: shape {a.shape}, expected {(r, c)}")
            keep.append(a)
            argv[i] = a.ctypes.data_as(P) if a.size else None
        outs = [np.empty((c, r)) for r, c in self.shapes_out]  # C order (c, r) = column-major (r, c)
        resv = (P * self.n_res)()
        for i, o in enumerate(outs):
            resv[i] = o.ctypes.data_as(P) if o.size else None
        iw, w = np.zeros_like(self.iw), np.zeros_like(self.w)   # per call: calls in threads overlap
        rc = self.fn(argv, resv, iw.ctypes.data_as(ct.POINTER(ct.c_longlong)), w.ctypes.data_as(P), 0)
        if rc:  # pragma: no cover - generated code returns 0
            raise RuntimeError(f"the compiled function {self.F.name()} returned {rc}")
        return [o.T for o in outs]


def _udot(sample_u, times, nu):
    """Input slopes by central differences (the inputs are callables of t)."""
    dt = 1e-6 * np.maximum(1.0, np.abs(times))
    return (sample_u(times + dt) - sample_u(times - dt)) / (2 * dt) if nu else np.zeros((0,) + times.shape)


# ---------------------------------------------------------------------------
# fixed step
# ---------------------------------------------------------------------------

def run_fixed(s, mname, h, t0, n_steps, x0, z0, u0, p, sample_u, varying, past, step_lag, newton_iters,
              newton_tol, jit=False):
    """A fixed-step run with exact delays over a numeric history (see the module docstring).

    ``sample_u(times) -> (nu, *times.shape)``. Returns ``(X, Z, Y, status, z0, d0, steps, rhs_evals)`` on
    the uniform grid ``t0 + k h`` (k = 1 … n_steps; status per uniform step, the worst of its parts).
    """
    from .methods import method as _method

    tab = _method(mname)
    tau = np.asarray(s.tau0, float)
    tau_min, tau_max = float(tau.min()), float(tau.max())
    span = n_steps * h
    npts = check_memory(s.name, s.nd, tau_max, h, span, n_out=n_steps + 1,
                        per_out=2 * (s.nx + s.nz + s.ny) + s.nu + 2 + 6 * s.nd)   # results + the C loop's history
    ds = _dde_step(s, mname, step_lag, newton_iters, newton_tol)
    breaks, grid, ipos, ts, hs, starts, M = _cached_few(
        s, "dde_fixed_plan", (int(tab.order), float(t0), float(h), int(n_steps)),
        lambda: _fixed_plan(s, tau, int(tab.order), t0, h, n_steps))
    N, c, nc = hs.size, ds.c, ds.ncol
    F = s.cached(("dde_chunk", id(ds), M, bool(jit)), lambda: _chunk_function(ds, M, jit))
    H = DenseHistory(s.nd, t0, None, 2 * (npts + breaks.size) + M + 4, tau_max + 2 * h)
    nd, nu = s.nd, s.nu
    if nu:
        Uall = sample_u(ts[None, :] + hs[None, :] * c[:, None]).transpose(2, 1, 0).reshape(N, nc * nu)
        Udall = _udot(sample_u, grid[1:], nu).T if varying else np.zeros((N, nu))
    else:
        Uall, Udall = np.zeros((N, 0)), np.zeros((N, 0))
    udot0 = _udot(sample_u, np.array([t0]), nu)[:, 0] if (nu and varying) else np.zeros(nu)
    epast = None
    if past is None:
        z0, d0, epast = _memo_start(s, ds, H, x0, z0, u0, udot0, p, t0, tau)
    else:
        z0, d0 = _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past)
    if jit and past is None:  # the whole loop in C
        drv = s.cached(("dde_driver", id(ds)), lambda: _Driver(_packed_step(ds), s.name))
        Xd, Zd, Od, _ = _run_driver(drv, ds, ts, hs, Uall, Udall, p, tau, epast, x0, z0,
                                    H.E[H.lo], H.dEr[H.lo], t0)
        S = Od[3 * nd].copy()
        S[~np.isfinite(S)] = 2.0
        return _finish(Xd, Zd, Od[3 * nd + 1:], S, ipos, z0, d0, N, ds)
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
        tq = ts[st][:, None, None] + hs[st][:, None, None] * c[None, :, None] - tau[None, None, :]
        v, dv = H(tq.ravel(), kk)                                        # (M, nc, nd) flattened
        dl = H(tq[:, -1, :].ravel(), kend, "left")[1]                    # slopes at the steps' ends, from before
        hpad = hs[st].copy()
        hpad[n:] = 0.0                                                    # padding steps do nothing
        W = np.hstack([v.reshape(M, nc * nd), dl.reshape(M, nd), dv.reshape(M, nc, nd)[:, -1, :],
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
    return _finish(X, Z, Y, S, ipos, z0, d0, N, ds)


def _fixed_plan(s, tau, order, t0, h, n_steps):
    """What a fixed-step run's grid depends on (the delays, the method's order, t0, h, the steps), memoised:
    the breaking points, the grid with them inserted, the uniform points' positions, the step starts and
    lengths, and the chunks (the steps whose delayed values are all known at the chunk's start)."""
    tau_min = float(np.min(tau))
    breaks = breaking_points(effective_delays(s, tau), t0, t0 + n_steps * h, order + 1)
    grid, ipos = fixed_grid(t0, h, n_steps, breaks)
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


def _finish(X, Z, Y, S, ipos, z0, d0, N, ds):
    """The split steps' results on the uniform grid; status per uniform step, the worst of its parts."""
    cols = ipos[1:] - 1
    status = np.maximum.reduceat(S, ipos[:-1]) if N else S
    bad = np.flatnonzero(status >= 2)
    if bad.size:
        status[bad[0]:] = 2.0
    return _columns(X, cols), _columns(Z, cols), _columns(Y, cols), status, z0, d0, N, N * ds.rhs_evals_per_step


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


def _mat(v, rows, cols):
    if rows == 0:
        return np.zeros((0, cols))
    a = v.full() if isinstance(v, ca.DM) else np.array(v, dtype=float)
    return a.reshape(rows, cols, order="F") if a.shape != (rows, cols) else a


# ---------------------------------------------------------------------------
# adaptive
# ---------------------------------------------------------------------------

def run_adaptive(s, mname, h, ufun, x0, z0, u0, p, t0, t_end, t_out, rtol, atol, past, newton_iters,
                 newton_tol, max_steps, h_min, notes, names, jit=False):
    """An embedded pair with step control over the Hermite history; steps land on breaking points
    and are at most the shortest delay (every delayed value is then known). ``jit=False``: one CasADi call
    per step in a Python loop; ``jit=True``: the same loop in C (:func:`_run_adaptive_driver`)."""
    from .methods import method as _method

    tab = _method(mname.replace("-adaptive", ""))
    ds = _dde_step(s, tab.name, (), newton_iters, newton_tol)
    c, nc = ds.c, ds.ncol
    est_order = int(tab.order) if tab.name == "merson" else int(tab.order) - 1
    expo = 1.0 / (est_order + 1)
    if jit:
        step, Udf, first, start, ukey = _adaptive_step(s, ds, ufun, record=True)
        drv = _cached_few(s, "dde_adapt_driver", (id(ds), ukey),
                          lambda: _Driver(step, s.name, _ADAPT_DRIVER, "lpre_dde_adapt", extra=(start,)))
        notes.append("jit: the adaptive loop (step control, landing, the Hermite history, the output) in C "
                     "around the CasADi-generated step")
    else:
        step, Udf, ukey = _adaptive_step(s, ds, ufun)

        def call(v):
            return step(ca.DM(v)).full().ravel()
    nx, nz = s.nx, s.nz
    tau = s.tau0
    nd = s.nd
    tau_max = float(tau.max()) if nd else 0.0
    H = DenseHistory(nd, t0, None, 1024, tau_max + 2 * h)
    if h_min is None:
        h_min = 1e-12 * max(1.0, abs(t_end))
    eps = 1e-13 * max(1.0, abs(t_end))

    def delay_parts():
        tau_a = np.asarray(tau, float)
        lv = int(tab.order) + 1
        brk = _cached_few(s, "dde_breaks", (tuple(tau_a.tolist()), float(t0), float(t_end), lv),
                          lambda: breaking_points(effective_delays(s, tau_a), t0, t_end, lv)) if nd else np.zeros(0)
        return tau_a, (float(tau_a.min()) if nd else math.inf), brk
    if jit:
        work, keep = drv.workspace()
        try:
            def frame(Hb):
                """The run's fixed part from its values (start point, output times, the C loop's arguments)."""
                tau, tau_min, breaks = delay_parts()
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
    tau, tau_min, breaks = delay_parts()
    udot0 = np.array(Udf(t0)).ravel() if s.nu else np.zeros(0)
    z0, d0 = _start_point(s, ds, H, x0, z0, u0, udot0, p, t0, tau, past)
    kk = np.repeat(np.arange(nd), nc)
    targets = list(t_out) if t_out is not None else []
    ts_out, xs_out, zs_out, d_out = [t0], [x0.copy()], [z0.copy()], [d0]
    t, x, z, hc = t0, x0.copy(), z0.copy(), h
    steps = rejected = newton_bad = ti = bi = 0
    while targets and ti < len(targets) and targets[ti] <= t0 + 1e-15:
        ti += 1
    while t < t_end - eps:
        h_try, land = min(hc, t_end - t), t_end
        if targets and ti < len(targets) and targets[ti] - t <= h_try:
            h_try, land = targets[ti] - t, targets[ti]
        while bi < breaks.size and breaks[bi] <= t + eps:
            bi += 1
        if bi < breaks.size and breaks[bi] - t <= h_try:
            h_try, land = breaks[bi] - t, breaks[bi]
        if h_try > tau_min:
            h_try, land = tau_min, None
        if nd:
            tq = (t + h_try * c[None, :] - tau[:, None]).ravel()
            v, dv = H(tq, kk)
            dl = H(tq[nc - 1::nc], kk[nc - 1::nc], "left")[1]
            D, Dd = v.reshape(nd, nc), np.concatenate([dl, dv[nc - 1::nc]])
        else:
            D, Dd = np.zeros((0, nc)), np.zeros(0)
        out = call(np.concatenate([x, z, D.ravel(order="F"), Dd, p, (t, h_try)]))
        xn, zn = out[:nx], out[nx:nx + nz]
        en, edl, edr = out[nx + nz:nx + nz + nd], out[nx + nz + nd:nx + nz + 2 * nd], \
            out[nx + nz + 2 * nd:nx + nz + 3 * nd]
        errv, fl = out[nx + nz + 3 * nd:-1], out[-1]
        scale = atol + rtol * np.maximum(np.abs(x), np.abs(xn))
        e_norm = float(np.max(np.abs(errv) / scale)) if s.nx else 0.0
        if not np.isfinite(e_norm) or not np.all(np.isfinite(xn)) or fl >= 2:
            e_norm = np.inf
        if e_norm <= 1.0:
            steps += 1
            t_new = land if (land is not None and abs(t + h_try - land) <= 1e-12 * max(1.0, abs(land))) \
                else t + h_try
            t, x, z = t_new, xn, zn
            newton_bad += int(fl > 0)
            if nd:
                H.append1(t, en, edl, edr)
            if targets:
                if ti < len(targets) and abs(t - targets[ti]) <= 1e-12 * max(1.0, abs(t)):
                    ts_out.append(t); xs_out.append(x); zs_out.append(z); d_out.append(D[:, -1])
                    ti += 1
            else:
                ts_out.append(t); xs_out.append(x); zs_out.append(z); d_out.append(D[:, -1])
            fac = 5.0 if e_norm == 0 else min(5.0, max(0.2, 0.9 * e_norm ** (-expo)))
            hc = h_try * fac if h_try >= hc * (1 - 1e-12) or fac < 1 else hc
        else:
            rejected += 1
            fac = 0.2 if not np.isfinite(e_norm) else max(0.1, 0.9 * e_norm ** (-expo))
            hc = h_try * fac
        if steps + rejected >= max_steps or hc < h_min:
            part = _adaptive_result(s, mname, ts_out, xs_out, zs_out, d_out, ufun, p, steps, rejected,
                                    ds.rhs_evals_per_step, h, notes, names)
            raise _adaptive_failure(s, mname, _why(hc, h_min, max_steps), t, steps, rejected, part)
    _adaptive_notes(notes, newton_bad, nd, breaks, tau_min)
    return _adaptive_result(s, mname, ts_out, xs_out, zs_out, d_out, ufun, p, steps, rejected,
                            ds.rhs_evals_per_step, h, notes, names)


def _adaptive_notes(notes, newton_bad, nd, breaks, tau_min):
    if newton_bad:
        notes.append(f"Newton iterations for the algebraic variables did not converge in {newton_bad} step(s)")
    if nd:
        notes.append(f"exact delays: method of steps over a cubic Hermite history, steps landing on "
                     f"{breaks.size} breaking point(s), at most the shortest delay {tau_min:g} s")


def _adaptive_failure(s, mname, why, t, steps, rejected, part):
    return SimulationError(
        f"model {s.name!r}, {mname}: {why} at t = {t:.6g} after {steps} accepted and {rejected} "
        "rejected steps: the model is stiff for an explicit method, or non-smooth; use a fixed-step "
        "method with a stable h", part)


def _why(hc, h_min, max_steps):
    return (f"the step collapsed to h = {hc:.3g} < h_min = {h_min:.3g}" if hc < h_min
            else f"the step budget max_steps = {max_steps} was used up")


def _adaptive_step(s, ds, ufun, record=False):
    """The adaptive step with the inputs inside, all results in one vector (fewer conversions per step):
    ``(w = [x; z; vec(d); vec(ddot); p; t; h]) -> [x_next; z_next; e; vec(edot); err; status]``, and the
    inputs' slope ``udot(t)``; SX unless an input is interpolated (MX). Cached per step and input.
    ``record``: for the C loop, ``w`` with the time the step's end is recorded at (the landing point it
    snaps to) appended and the outputs and inputs there appended to the results (``[...; y; u]``), as
    :func:`_adaptive_result` computes them; a third Function ``(t, x, z, p, d) -> [y; u]`` for the first point."""
    import hashlib

    ukey = None
    if s.nu:   # (simulate memoises u(t) by the inputs' structure: hashed once per Function)
        ukey = getattr(ufun, "_lpre_ukey", None)
        if ukey is None:
            ukey = ufun._lpre_ukey = hashlib.sha256(ufun.serialize().encode()).hexdigest()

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


def _cached_few(s, name, key, build, keep=8):
    """``build()`` memoised on the system for the last ``keep`` keys (inputs and spans vary between runs):
    the one memo of :mod:`lpre_sym.simulate` (``_memo``), dropped with the system when the model changes."""
    from .simulate import _memo

    return _memo(s, name, key, build, keep)


def _adaptive_result(s, mname, ts, xs, zs, ds_, ufun, p, steps, rejected, per_step, h, notes, names):
    from .simulate import SimulationResult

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
    return SimulationResult(t, vals, names, cost, mname, h, notes, None, s.name)


def simulate_fixed(s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, step_lag, past, warn, newton_iters,
                   newton_tol, notes, names, jit=False):
    """:func:`lpre_sym.simulate.simulate` for a fixed-step method with exact delays (h ≤ min τ)."""
    import warnings

    from .errors import LpreWarning
    from .simulate import SimulationResult, _on_grid, _outputs_at, _sample, _step_check

    n_steps = int(math.ceil((t_end - t0) / h - 1e-9))   # (the caller notes a t_end off the grid)
    varying = any(i.const is None for i in ins)

    def sample_u(times):
        return np.stack([_sample(inp, times) for inp in ins]) if ins else np.zeros((0,) + np.shape(times))

    X, Z, Y, status, z0, d0, nst, nrhs = run_fixed(s, mname, h, t0, n_steps, x0, z0, u0, p, sample_u, varying,
                                                   past, step_lag, newton_iters, newton_tol, jit)
    if jit:
        notes.append("jit: the DDE step compiled to C (CasADi code generation)")
    if warn:
        _step_check(s, mname, h, x0, z0, u0, p, notes, None)
    if nst > n_steps:
        notes.append(f"exact delays: {nst - n_steps} step(s) split at breaking points of the delay solution")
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
        part = SimulationResult(t[:col], build(col), names, {**cost, "steps": k}, mname, h, notes, status[:k],
                                s.name)
        raise SimulationError(
            f"model {s.name!r}: the transient became non-finite at t = {t[col]:.6g} (step {k + 1} of {n_steps}, "
            f"method {mname}, h = {h:g}): {culprit!r} is {value}. "
            "Check the step against the stability limit (lpre_sym.methods.step_advice) and the model's domain; "
            "the result up to there is in the exception's .result", part)
    nb = int(np.count_nonzero(status == 1))
    if nb:
        first = float(t[int(np.flatnonzero(status == 1)[0]) + 1])
        msg = (f"the {newton_iters} Newton iterations for the algebraic variables did not converge in {nb} step(s) "
               f"(first at t = {first:.6g}); raise newton_iters or reduce h")
        notes.append(msg)
        warnings.warn(f"model {s.name!r}: {msg}", LpreWarning, stacklevel=4)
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
    return SimulationResult(t, vals, names, cost, mname, h, notes, status, s.name)


# ---------------------------------------------------------------------------
# jit: the whole fixed-step loop in C (constant past)
# ---------------------------------------------------------------------------

# the cubic Hermite interpolant of the history (value and slope at tq in [T[i], T[i+1]]), as DenseHistory reads it
_HERMITE_C = r"""
static void lpre_herm(const double *T, const double *E, const double *Dl, const double *Dr, int nd, long long i,
                      int k, double tq, double *v, double *dv) {
  double ta = T[i], hh = T[i + 1] - ta, s = (tq - ta) / hh, s2 = s * s, s3 = s2 * s;
  double y0 = E[i * nd + k], y1 = E[(i + 1) * nd + k], d0 = Dr[i * nd + k] * hh, d1 = Dl[(i + 1) * nd + k] * hh;
  *v = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * d0 + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * d1;
  *dv = ((6 * s2 - 6 * s) * (y0 - y1) + (3 * s2 - 4 * s + 1) * d0 + (3 * s2 - 2 * s) * d1) / hh;
}
"""

# numpy's searchsorted of the history's times (the adaptive driver and codegen's dense history)
_COUNT_C = r"""
/* the number of T[0..n) at or before tq (right) or before it (left): numpy's searchsorted */
static long long lpre_count(const double *T, long long n, double tq, int right) {
  long long lo = 0, hi = n, mid;
  while (lo < hi) {
    mid = lo + (hi - lo) / 2;
    if (right ? T[mid] <= tq : T[mid] < tq) lo = mid + 1; else hi = mid;
  }
  return lo;
}
"""

_DRIVER = _HERMITE_C + r"""
/* lpre_sym DDE driver: the fixed-step loop with the cubic Hermite history, around dde_packed. */

CASADI_SYMBOL_EXPORT long long lpre_dde_run(long long N, int nx, int nz, int nd, int nu, int nc, int ny,
    const double *ts, const double *hs, const double *UU, const double *p, const double *tau, const double *c,
    const double *epast, double *x, double *z, double *HT, double *HE, double *HDl, double *HDr,
    double *X, double *Z, double *O, casadi_int *iw, casadi_real *wk, double *wv, long long *ptr) {
  long long n = 1, i, *q;
  int j, k, nw = nd * nc + 2 * nd + nu * nc + nu + 2, no = 3 * nd + 1 + ny, nuu = nu * nc + nu;
  double t0 = HT[0], t, h, tq, v, dv;
  const casadi_real *arg[4];
  casadi_real *res[3];
  for (i = 0; i < N; ++i) {
    t = ts[i];
    h = hs[i];
    for (j = 0; j < nc; ++j) {
      for (k = 0; k < nd; ++k) {
        tq = t + c[j] * h - tau[k];
        if (tq < t0) { v = epast[k]; dv = 0.0; }
        else if (n == 1) { v = HE[k]; dv = HDr[k]; }
        else {
          q = &ptr[k * (nc + 1) + j];
          while (*q < n - 2 && HT[*q + 1] <= tq) ++*q;
          lpre_herm(HT, HE, HDl, HDr, nd, *q, k, tq, &v, &dv);
        }
        wv[j * nd + k] = v;
        if (j == nc - 1) wv[nd * nc + nd + k] = dv;
      }
    }
    for (k = 0; k < nd; ++k) {               /* the slope at the step's end, from before */
      tq = t + h - tau[k];
      if (tq <= t0) dv = 0.0;
      else if (n == 1) dv = HDr[k];
      else {
        q = &ptr[k * (nc + 1) + nc];
        while (*q < n - 2 && HT[*q + 1] < tq) ++*q;
        lpre_herm(HT, HE, HDl, HDr, nd, *q, k, tq, &v, &dv);
      }
      wv[nd * nc + k] = dv;
    }
    for (j = 0; j < nuu; ++j) wv[nd * nc + 2 * nd + j] = UU[i * nuu + j];
    wv[nw - 2] = t;
    wv[nw - 1] = h;
    arg[0] = x; arg[1] = z; arg[2] = wv; arg[3] = p;
    res[0] = X + i * nx; res[1] = Z + i * nz; res[2] = O + i * no;
    if (dde_packed(arg, res, iw, wk, 0)) return -1;
    for (j = 0; j < nx; ++j) x[j] = X[i * nx + j];
    for (j = 0; j < nz; ++j) z[j] = Z[i * nz + j];
    HT[n] = t + h;
    for (k = 0; k < nd; ++k) {
      HE[n * nd + k] = O[i * no + k];
      HDl[n * nd + k] = O[i * no + nd + k];
      HDr[n * nd + k] = O[i * no + 2 * nd + k];
    }
    ++n;
    if (!(O[i * no + 3 * nd] < 2.0)) return i + 1;   /* non-finite: stop */
  }
  return N;
}
"""


class _Driver:
    """A compiled loop: the step (CasADi code generation, with ``extra`` Functions) and a hand-written driver,
    :data:`_DRIVER` (the fixed-step loop, ``lpre_dde_run``) or :data:`_ADAPT_DRIVER` (``lpre_dde_adapt``)."""

    def __init__(self, one: ca.Function, model_name: str, source: str = _DRIVER, symbol: str = "lpre_dde_run",
                 extra=()):
        import ctypes
        import hashlib
        import re

        from .codegen import _compiler_identity, c_compiler, cached_library

        cc = c_compiler()
        flags = ["-O2", "-ffp-contract=off", "-shared", "-fPIC"]   # no fused multiply-adds: the same rounding as numpy
        funs = [one, *extra]
        key = hashlib.sha256("\0".join([ca.__version__, *[F.serialize() for F in funs], source,
                                         _compiler_identity(tuple(cc)), " ".join(cc), " ".join(flags)]
                                        ).encode()).hexdigest()[:24]
        base = re.sub(r"[^A-Za-z0-9_]", "_", model_name) or "model"

        def write_sources(work):
            src = f"dde_{key}.c"
            cg = ca.CodeGenerator(src)
            for F in funs:
                cg.add(F)
            cg.generate(work + os.sep)
            with open(os.path.join(work, src), "a") as fh:
                fh.write(source)
            return [src]

        so, self.lib = cached_library(f"{base}-dde", key, write_sources, (symbol,), cc=cc, flags=flags)
        self.run = getattr(self.lib, symbol)
        self.run.restype = ctypes.c_longlong if symbol == "lpre_dde_run" else ctypes.c_int
        if symbol == "lpre_dde_run":   # the pointers as numpy's .ctypes.data (an int)
            self.run.argtypes = [ctypes.c_longlong] + [ctypes.c_int] * 6 + [ctypes.c_void_p] * 20
        self.sz_arg = max(1, *[F.sz_arg() for F in funs])
        self.sz_res = max(1, *[F.sz_res() for F in funs])
        if symbol == "lpre_dde_adapt":  # every argument a pointer (numpy's .ctypes.data, an int)
            self.run.argtypes = [ctypes.c_void_p] * 31
            self.start = self.lib.lpre_dde_start
            self.start.argtypes = [ctypes.c_void_p] * 6
            self.start.restype = ctypes.c_int
        self.iw = np.zeros(max(1, *[F.sz_iw() for F in funs]), dtype=np.int64)
        self.wk = np.zeros(max(1, *[F.sz_w() for F in funs]))
        self.path = so
        self._spare = []   # workspaces of finished runs (see workspace)

    def workspace(self):
        """Work arrays and argument tables for one run: ``(iw, w, arg, res)`` as addresses, and the objects to
        keep. ctypes releases the GIL during the C call, so runs in threads must not share them: a run takes
        one from the driver's spares (a list: pop and append are atomic), or new ones, and gives them back
        with :meth:`release` (a run nested in a callable past finds none spare and gets its own)."""
        try:
            return self._spare.pop()
        except IndexError:
            pass
        iw, wk = np.zeros_like(self.iw), np.zeros_like(self.wk)
        argv, resv = (ctypes.c_void_p * self.sz_arg)(), (ctypes.c_void_p * self.sz_res)()
        return (_addr(iw), _addr(wk), ctypes.addressof(argv), ctypes.addressof(resv)), \
            (iw, wk, argv, resv)

    def release(self, work, keep):
        """Give back a :meth:`workspace` after its run (a few are kept)."""
        if len(self._spare) < 4:
            self._spare.append((work, keep))


def _addr(a: np.ndarray) -> int:
    """The address of a C-contiguous array's data, through the buffer protocol (a quarter of the time of
    ``a.ctypes.data``, which builds a ctypes object per call); empty and read-only arrays through ``.ctypes``."""
    if a.size and a.flags.writeable:
        try:
            return ctypes.addressof(ctypes.c_char.from_buffer(a))
        except (ValueError, TypeError, BufferError):   # pragma: no cover - not C-contiguous
            pass
    return a.ctypes.data


def _run_driver(drv, ds, ts, hs, Uall, Udall, p, tau, epast, x0, z0, e0, ed0, t0):
    """Run the compiled loop; returns (X, Z, O) as (rows, N) arrays (O: e, edot left/right, status, y)."""
    s = ds.system
    N, nc = hs.size, ds.ncol
    nd, nu, ny = s.nd, s.nu, s.ny
    no = 3 * nd + 1 + ny
    f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    UU = f64(np.hstack([Uall, Udall]) if nu else np.zeros((N, 0)))
    HT = np.empty(N + 1)
    HE, HDl, HDr = np.empty((N + 1, nd)), np.empty((N + 1, nd)), np.empty((N + 1, nd))
    HT[0], HE[0], HDl[0], HDr[0] = t0, e0, ed0, ed0
    X, Z, O = np.empty((N, s.nx)), np.empty((N, s.nz)), np.empty((N, no))   # (rows the loop did not reach: NaN)
    x, z = f64(x0).copy(), f64(z0).copy()
    wv = np.zeros(nd * nc + 2 * nd + nu * nc + nu + 2)
    ptr = np.zeros(nd * (nc + 1), dtype=np.int64)
    iw, wk = np.zeros_like(drv.iw), np.zeros_like(drv.wk)   # per run: runs in threads overlap
    arrays = [f64(ts), f64(hs), UU, f64(p), f64(tau), f64(ds.c), f64(epast), x, z, HT, HE, HDl, HDr, X, Z, O]
    ptrs = [_addr(a) for a in arrays]
    done = drv.run(N, s.nx, s.nz, nd, nu, nc, ny, *ptrs, _addr(iw), _addr(wk), _addr(wv), _addr(ptr))
    if done < 0:  # pragma: no cover - generated code returns 0
        raise RuntimeError("the compiled DDE step failed")
    for A in (X, Z, O):   # the loop writes every row of the steps it did
        A[done:] = np.nan
    return X.T, Z.T, O.T, int(done)


# ---------------------------------------------------------------------------
# jit: the whole adaptive loop in C
# ---------------------------------------------------------------------------

_ADAPT_CHUNK = 1 << 18   # steps (accepted or not) per call of the C loop: Python sees Ctrl-C between calls

_ADAPT_DRIVER = "#include <string.h>\n" + _HERMITE_C + _COUNT_C + r"""
/* lpre_sym DDE adaptive driver: run_adaptive's loop (step control, landing, the sliding Hermite history,
   the output) around dde_adaptive. Resumable: it returns to Python when the output or the history needs
   more room (1, 2), when the run failed (3), for the values of a callable past (4), after a chunk of steps
   (5: Python sees an interrupt between calls), and when it is done (0). */

/* the history of the delayed expressions (DenseHistory.__call__). A callable past (past = 1) is read by
   Python: a first pass collects the step's times in the past (collect = 1), the run returns to Python,
   which evaluates them in one call, and the step is taken again, reading them back in the same order. */
typedef struct {
  const double *HT, *HE, *HDl, *HDr, *epast, *qv, *qdv;
  double t0, *qt, *qk;
  long long n, nq;
  int nd, past, collect;
} lpre_hist;

/* *cur: where this (delay, column) read last time, a hint (the reads move forward with the steps) */
static void lpre_look(lpre_hist *H, int k, double tq, int right, long long *cur, double *v, double *dv) {
  long long i = *cur, n = H->n;
  const double *T = H->HT;
  if (right ? tq < H->t0 : tq <= H->t0) {
    if (!H->past) { *v = H->epast[k]; *dv = 0.0; }
    else if (H->collect) { H->qt[H->nq] = tq; H->qk[H->nq] = k; ++H->nq; *v = 0.0; *dv = 0.0; }
    else { *v = H->qv[H->nq]; *dv = H->qdv[H->nq]; ++H->nq; }
  } else if (n == 1) { *v = H->HE[k]; *dv = H->HDr[k]; }
  else {
    /* the last point at or before tq (right) or before it (left), -1 if none: numpy's searchsorted - 1 */
    if (i >= 0 && i < n && (right ? T[i] <= tq : T[i] < tq)) {
      while (i + 1 < n && (right ? T[i + 1] <= tq : T[i + 1] < tq)) ++i;
    } else i = lpre_count(T, n, tq, right) - 1;
    *cur = i;
    if (i < 0) i = 0;
    if (i > n - 2) i = n - 2;
    lpre_herm(H->HT, H->HE, H->HDl, H->HDr, H->nd, i, k, tq, v, dv);
  }
}

/* the start point (constant past, no algebraic variables): [t0; x; z; u; p] -> [e_past; e; de/dt; y; u(t0)] */
CASADI_SYMBOL_EXPORT int lpre_dde_start(const double *in, double *out, casadi_int *iw, casadi_real *wk,
                                        const casadi_real **arg, casadi_real **res) {
  arg[0] = in;
  res[0] = out;
  return dde_start(arg, res, iw, wk, 0);
}

CASADI_SYMBOL_EXPORT int lpre_dde_adapt(const long long *dims, const double *prm, double *st, long long *ist,
    double *x, double *z, const double *p, const double *tau, const double *c, const double *epast,
    const double *tgt, const double *brk, double *HT, double *HE, double *HDl, double *HDr,
    double *OT, double *OX, double *OZ, double *OYU, casadi_int *iw, casadi_real *wk, double *wv, double *ov,
    double *qt, double *qk, const double *qv, const double *qdv, long long *cur, const casadi_real **arg,
    casadi_real **res) {
  int nx = (int)dims[0], nz = (int)dims[1], nd = (int)dims[2], np = (int)dims[3], nc = (int)dims[4];
  long long max_steps = dims[5], nt = dims[6], nb = dims[7], hcap = dims[8], ocap = dims[9];
  double t0 = prm[0], t_end = prm[1], eps = prm[2], rtol = prm[3], atol = prm[4], tau_min = prm[5];
  double h_min = prm[6], expo = prm[7], window = prm[8];
  double t = st[0], hc = st[1], h_try, land, tq, v, dv, e_norm, r, sc, a, fac, tn, fl;
  long long steps = ist[0], rejected = ist[1], newton_bad = ist[2], ti = ist[3], bi = ist[4], nh = ist[5];
  long long nout = ist[6], keep, live, chunk = dims[12], iters = 0;
  int j, k, i, has_land, bad, rc = 0, iD = nx + nz, iDd = nx + nz + nd * nc, ip = iDd + 2 * nd;
  int nyu = (int)dims[11];
  const double *xn, *zn, *en, *edl, *edr, *errv, *yu;
  lpre_hist Hs;
  Hs.HT = HT; Hs.HE = HE; Hs.HDl = HDl; Hs.HDr = HDr; Hs.epast = epast; Hs.qv = qv; Hs.qdv = qdv;
  Hs.t0 = t0; Hs.qt = qt; Hs.qk = qk; Hs.nd = nd; Hs.past = (int)dims[10];
  xn = ov; zn = ov + nx; en = zn + nz; edl = en + nd; edr = edl + nd; errv = edr + nd; yu = errv + nx + 1;
  while (t < t_end - eps) {
    if (++iters > chunk) { rc = 5; break; }
    if (nout >= ocap) { rc = 1; break; }
    if (nd && nh + 1 > hcap) {             /* compact: drop the points older than the window */
      keep = lpre_count(HT, nh, HT[nh - 1] - window, 1) - 1;
      if (keep < 0) keep = 0;
      live = nh - keep;
      if (live + 1 > hcap) { rc = 2; break; }
      memmove(HT, HT + keep, (size_t)live * sizeof(double));
      memmove(HE, HE + keep * nd, (size_t)(live * nd) * sizeof(double));
      memmove(HDl, HDl + keep * nd, (size_t)(live * nd) * sizeof(double));
      memmove(HDr, HDr + keep * nd, (size_t)(live * nd) * sizeof(double));
      nh = live;
      for (i = 0; i < nd * (nc + 1); ++i) cur[i] -= keep;
    }
    h_try = hc < t_end - t ? hc : t_end - t;
    land = t_end;
    has_land = 1;
    if (nt && ti < nt && tgt[ti] - t <= h_try) { h_try = tgt[ti] - t; land = tgt[ti]; }
    while (bi < nb && brk[bi] <= t + eps) ++bi;
    if (bi < nb && brk[bi] - t <= h_try) { h_try = brk[bi] - t; land = brk[bi]; }
    if (h_try > tau_min) { h_try = tau_min; has_land = 0; }
    Hs.n = nh;
    Hs.nq = 0;
    Hs.collect = Hs.past && !ist[7];
    for (k = 0; k < nd; ++k) {
      for (j = 0; j < nc; ++j) {
        tq = t + h_try * c[j] - tau[k];
        lpre_look(&Hs, k, tq, 1, cur + k * (nc + 1) + j, &v, &dv);
        wv[iD + j * nd + k] = v;
        if (j == nc - 1) {
          wv[iDd + nd + k] = dv;
          lpre_look(&Hs, k, tq, 0, cur + k * (nc + 1) + nc, &v, &dv);
          wv[iDd + k] = dv;
        }
      }
    }
    if (Hs.collect && Hs.nq) { ist[8] = Hs.nq; rc = 4; break; }   /* Python reads the past; then again */
    ist[7] = 0;
    for (i = 0; i < nx; ++i) wv[i] = x[i];
    for (i = 0; i < nz; ++i) wv[nx + i] = z[i];
    for (i = 0; i < np; ++i) wv[ip + i] = p[i];
    wv[ip + np] = t;
    wv[ip + np + 1] = h_try;
    tn = t + h_try;                         /* where the step's end is recorded if accepted */
    if (has_land && fabs(t + h_try - land) <= 1e-12 * (fabs(land) > 1.0 ? fabs(land) : 1.0)) tn = land;
    wv[ip + np + 2] = tn;
    arg[0] = wv;
    res[0] = ov;
    if (dde_adaptive(arg, res, iw, wk, 0)) { rc = -1; break; }
    fl = errv[nx];
    e_norm = 0.0;
    bad = 0;
    for (i = 0; i < nx; ++i) {
      a = fabs(x[i]) > fabs(xn[i]) ? fabs(x[i]) : fabs(xn[i]);
      sc = atol + rtol * a;
      r = fabs(errv[i]) / sc;
      if (r != r || xn[i] != xn[i] || x[i] != x[i]) bad = 1;
      else if (r > e_norm) e_norm = r;
      if (!isfinite(xn[i])) bad = 1;
    }
    if (bad || !isfinite(e_norm) || fl >= 2) e_norm = INFINITY;
    if (e_norm <= 1.0) {
      ++steps;
      t = tn;
      for (i = 0; i < nx; ++i) x[i] = xn[i];
      for (i = 0; i < nz; ++i) z[i] = zn[i];
      if (fl > 0) ++newton_bad;
      if (nd) {
        HT[nh] = t;
        for (k = 0; k < nd; ++k) {
          HE[nh * nd + k] = en[k]; HDl[nh * nd + k] = edl[k]; HDr[nh * nd + k] = edr[k];
        }
        ++nh;
      }
      if (!nt || (ti < nt && fabs(t - tgt[ti]) <= 1e-12 * (fabs(t) > 1.0 ? fabs(t) : 1.0))) {
        OT[nout] = t;
        for (i = 0; i < nx; ++i) OX[nout * nx + i] = x[i];
        for (i = 0; i < nz; ++i) OZ[nout * nz + i] = z[i];
        for (i = 0; i < nyu; ++i) OYU[nout * nyu + i] = yu[i];
        ++nout;
        if (nt) ++ti;
      }
      if (e_norm == 0.0) fac = 5.0;
      else {
        fac = 0.9 * pow(e_norm, -expo);
        fac = fac > 0.2 ? fac : 0.2;
        fac = fac < 5.0 ? fac : 5.0;
      }
      if (h_try >= hc * (1 - 1e-12) || fac < 1) hc = h_try * fac;
    } else {
      ++rejected;
      if (isinf(e_norm)) fac = 0.2;
      else {
        fac = 0.9 * pow(e_norm, -expo);
        fac = fac > 0.1 ? fac : 0.1;
      }
      hc = h_try * fac;
    }
    if (steps + rejected >= max_steps || hc < h_min) { rc = 3; break; }
  }
  st[0] = t; st[1] = hc;
  ist[0] = steps; ist[1] = rejected; ist[2] = newton_bad; ist[3] = ti; ist[4] = bi; ist[5] = nh; ist[6] = nout;
  return rc;
}
"""


def _compiled_start(drv, work, s, H, x0, z0, u0, p, t0):
    """:func:`_start_point` for a constant past without algebraic variables, and the first output row, in
    one call of the compiled library: ``(z0, d0, [y0; u0])``."""
    nd, ny, nu = s.nd, s.ny, s.nu
    w0 = np.concatenate([[t0], x0, z0, u0, p]).astype(float)

    def build():
        out = np.empty(3 * nd + ny + nu)
        if drv.start(_addr(w0), _addr(out), *work):
            raise RuntimeError("the compiled DDE start failed")  # pragma: no cover - generated code returns 0
        if not np.all(np.isfinite(out[nd:2 * nd])):
            raise SimulationError(f"model {s.name!r}: the delayed expressions are not finite at the start point")
        return out
    out = build()
    eu, e0, ed0 = out[:nd], out[nd:2 * nd], out[2 * nd:3 * nd]
    H.append(np.array([t0]), e0[None, :], ed0[None, :])
    return np.array(z0, float), eu.copy(), out[3 * nd:].copy()


class _AdaptFrame:
    """The fixed part of a compiled adaptive run, from its values: the C loop's small arguments as two
    template blocks (floats, integers) and their offsets, the first output row, and what the result needs.
    Fills ``H`` with the start point; memoised for a constant past (a repeated call copies two blocks)."""

    def __init__(self, s, ds, H, yu0, x0, z0, d0, p, t0, t_end, h, eps, targets, ti, breaks, tau, rtol, atol,
                 tau_min, h_min, expo, max_steps, past):
        nx, nz, nd, nc, ny, nu = s.nx, s.nz, s.nd, ds.ncol, s.ny, s.nu
        self.cap = len(targets) + 1 if len(targets) else min(max(int(max_steps), 1) + 1, 4096)
        self.t0, self.x0, self.z0, self.yu0 = t0, np.array(x0, float), np.array(z0, float), np.array(yu0, float)
        self.h_min, self.max_steps, self.breaks, self.tau_min = h_min, max_steps, breaks, tau_min
        self.T0, self.E0, self.dE0 = H.T[H.n - 1:H.n].copy(), H.E[H.n - 1:H.n].copy(), H.dE[H.n - 1:H.n].copy()
        nw = nx + nz + nd * nc + 2 * nd + s.np_ + 3
        nq = max(1, nd * (nc + 1))               # the past's values a step reads at most
        # the small arguments as views of one float and one integer block: two pointers to take from numpy
        # (each .ctypes costs a µs), the others at their offsets
        parts = (("prm", 9), ("st", 2), ("x", nx), ("z", nz), ("p", s.np_), ("tau", nd), ("c", nc), ("epast", nd),
                 ("tgt", len(targets)), ("brk", len(breaks)), ("wv", nw), ("ov", nx + nz + 3 * nd + nx + 1 + ny + nu),
                 ("qt", nq), ("qk", nq), ("qv", nq), ("qdv", nq))
        fb = np.zeros(sum(n for _, n in parts))
        F, off, o = {}, {}, 0
        for name, n in parts:
            F[name], off[name] = fb[o:o + n], 8 * o
            o += n
        F["prm"][:] = (t0, t_end, eps, rtol, atol, tau_min, h_min, expo, H.window)
        F["st"][:] = (t0, h)
        F["x"][:], F["z"][:], F["p"][:], F["tau"][:], F["c"][:] = x0, z0, p, tau, ds.c
        if past is None:
            F["epast"][:] = d0                   # a constant past: the delays' start values
        F["tgt"][:], F["brk"][:] = targets, breaks
        ncur = max(1, nd * (nc + 1))             # the history reads' hints (C)
        ib = np.zeros(13 + 9 + ncur, dtype=np.int64)
        ib[:13] = (nx, nz, nd, s.np_, nc, max_steps, len(targets), len(breaks), 0, self.cap,
                   int(past is not None and nd > 0), ny + nu, _ADAPT_CHUNK)   # (8: the history's size, per run)
        ib[13:22] = (0, 0, 0, ti, 0, 0, 1, 0, 0)                              # (18: its points, per run)
        self.fb, self.ib = fb, ib
        self.off = off
        self.head = [off[n] for n in ("prm", "st")], [off[n] for n in ("x", "z", "p", "tau", "c", "epast", "tgt",
                                                                       "brk")]
        self.tail = [off[n] for n in ("wv", "ov", "qt", "qk", "qv", "qdv")]
        self.q = [(off[n] // 8, nq) for n in ("qt", "qk", "qv", "qdv")]


def _run_adaptive_driver(drv, work, fr, H, s, ds, mname, h, notes, names):
    """run_adaptive's loop in :data:`_ADAPT_DRIVER`: the same steps, history (``H``'s arrays, compacted in C)
    and results. The C loop returns here only when the output or the history needs more room (rare), and for
    each step that reads a callable past (its values in one vectorised call, as the Python loop does)."""
    nx, nz, nd, ny, nu = s.nx, s.nz, s.nd, s.ny, s.nu
    cap = fr.cap
    OT, OX, OZ, OYU = np.empty(cap), np.empty((cap, nx)), np.empty((cap, nz)), np.empty((cap, ny + nu))
    OT[0], OX[0], OZ[0] = fr.t0, fr.x0, fr.z0
    OYU[0] = fr.yu0
    fb, ib = fr.fb.copy(), fr.ib.copy()          # (the loop writes into them)
    fbase, ibase = _addr(fb), _addr(ib)
    dims, ist, cur = ib[:13], ib[13:22], ib[22:]
    dims[8], ist[5] = H.T.size, H.n
    st = fb[fr.off["st"] // 8:fr.off["st"] // 8 + 2]
    (a_prm, a_st), mid = fr.head
    ptrs = [ibase, fbase + a_prm, fbase + a_st, ibase + 8 * 13] + [fbase + o for o in mid] \
        + [_addr(a) for a in (H.T, H.E, H.dE, H.dEr, OT, OX, OZ, OYU)] + list(work[:2]) \
        + [fbase + o for o in fr.tail] + [ibase + 8 * 22] + list(work[2:])
    while True:
        rc = drv.run(*ptrs)
        H.n = int(ist[5])
        if rc == 1:                              # more room for the output
            OT, OX, OZ, OYU = (np.concatenate([a, np.empty_like(a)]) for a in (OT, OX, OZ, OYU))
            dims[9] = OT.size
            ptrs[16:20] = [_addr(a) for a in (OT, OX, OZ, OYU)]
        elif rc == 2:                            # the history grows (or the memory error of DenseHistory)
            H._compact(1)
            if H.lo:  # pragma: no cover - DenseHistory keeps lo = 0
                raise RuntimeError("the DDE history is not compact")
            cur[:] = -1                          # (the hints start again with a search)
            dims[8] = H.T.size
            ptrs[12:16] = [_addr(a) for a in (H.T, H.E, H.dE, H.dEr)]
        elif rc == 4:                            # the step's times in a callable past, in one call
            qt, qk, qv, qdv = (fb[o:o + n] for o, n in fr.q)
            m = int(ist[8])
            E, dE = H.past(qt[:m])
            cols, kq = np.arange(m), qk[:m].astype(int)
            qv[:m], qdv[:m] = E[kq, cols], dE[kq, cols]
            ist[7] = 1
        elif rc != 5:                            # 5: a chunk of steps done (Python may see a KeyboardInterrupt)
            break
    if rc == -1:  # pragma: no cover - generated code returns 0
        raise RuntimeError("the compiled DDE step failed")
    from .simulate import SimulationResult

    steps, rejected, newton_bad, nout = int(ist[0]), int(ist[1]), int(ist[2]), int(ist[6])
    # one transposed copy per block: each variable a contiguous row of it
    vals = dict(zip(s.x_names, OX[:nout].T.copy()))
    vals.update(zip(s.z_names, OZ[:nout].T.copy()))
    YU = OYU[:nout].T.copy()
    vals.update(zip(s.y_names, YU[:ny]))
    vals.update(zip(s.u_names, YU[ny:]))
    cost = {"steps": steps, "rhs_evals": ds.rhs_evals_per_step * (steps + rejected), "rejected": rejected}

    def result():
        return SimulationResult(OT[:nout].copy(), vals, names, cost, mname, h, notes, None, s.name)
    if rc == 3:
        raise _adaptive_failure(s, mname, _why(float(st[1]), fr.h_min, fr.max_steps), float(st[0]), steps, rejected,
                                result())
    _adaptive_notes(notes, newton_bad, nd, fr.breaks, fr.tau_min)
    return result()

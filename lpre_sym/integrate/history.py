"""Exact delays as delay differential equations: breaking points, a dense numeric history, the runs.

:func:`lpre_sym.simulate` sends a model with exact delays here (fixed
step methods with ``h`` no longer than the shortest delay, and the adaptive
methods). The organisation is the method of steps:

* the step is a CasADi Function (:func:`lpre_sym.integrate.dde_step.build_dde_step`)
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
* a jump of an input given as steps (:func:`lpre_sym.steps`) at ``T`` is a
  discontinuity source like the start: ``T + Σ k_i τ_i`` are breaking points
  too (:func:`jump_breaks`), and where a delayed expression, a delay or its
  slope jumps with it a step of zero length adds the limit from the right as
  a second point at the same time (reads then take a side: a step's start from
  the right, its later stages from the left);
* fixed-step runs advance in chunks of the steps whose delayed values are all
  known (those within the shortest delay of the chunk's start): one
  ``mapaccum`` call per chunk, so there is no Python per step. Adaptive runs
  take one CasADi call per step in a Python loop (step control needs the
  error first), the reference; with ``jit=True`` that whole loop is C around
  the generated step (:data:`_ADAPT_DRIVER`), taking the same steps;
* :func:`lpre_sym.codegen` with ``delay_history="dense"`` emits the
  fixed-step loop as embeddable C (a ring sized for the longest delay, the
  same Hermite C, the same steps).

Examples
--------
>>> from lpre_sym.integrate.history import breaking_points
>>> breaking_points([1.0, 1.5], 0.0, 3.2, levels=2).tolist()
[1.0, 1.5, 2.0, 2.5, 3.0]
"""
from __future__ import annotations

import math
from typing import Callable, List

import casadi as ca
import numpy as np

from ..core import validate
from ..core.kernels import kernels
from ..errors import DelayError, ModelError, SimulationError, suggest as _suggest

__all__ = ["breaking_points", "effective_delays", "jump_breaks", "DenseHistory", "check_memory", "history_points",
           "past_function", "past_reader", "fixed_grid"]

# a breaking point closer than this fraction of h to a grid point is taken as on it
_SNAP = 1e-6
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
    eff = _effective_sets(s, tau)
    return np.array(sorted(set().union(*eff))) if eff else np.zeros(0)


def _effective_sets(s, tau) -> List[set]:
    """Per delay k, the delays (sums along chains) through which a jump reaches ``d_k``."""
    tau = np.asarray(tau, float)
    eff: List[set] = []
    for k in range(s.nd):
        mine = {float(tau[k])}
        for j in range(k):
            if ca.depends_on(s.e[k], s.d[j]):
                mine |= {float(tau[k]) + t for t in eff[j]}
        eff.append(mine)
    return eff


def jump_breaks(s, tau, jumps: np.ndarray, t_end: float, levels: int):
    """``(breaks, value_jumps)`` of the jumps of step inputs at times ``jumps``: every jump time ``T`` and
    ``T + Σ k_i τ_i`` (``1 <= Σ k_i <= levels``, effective delays) inside ``(T, t_end)``, where the solution
    is not smooth; and the times where the inputs or the delays may jump in value (``T`` and ``T`` plus each
    effective delay), where the history keeps both limits of the delayed expressions and their slopes (the
    right one from the right-hand side with the values right of the jump).

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> m = Model("d"); x = m.state("x", 0.0); u = m.input("u", 0.0)
    >>> m.ode(x, m.delay(u, 0.25, name="du") - x)
    >>> b, v = jump_breaks(m.system(), [0.25], np.array([0.5]), 1.2, levels=2)
    >>> b.tolist(), v.tolist()
    ([0.5, 0.75, 1.0], [0.5, 0.75])
    """
    jumps = np.asarray(jumps, float)
    if not jumps.size:
        return np.zeros(0), np.zeros(0)
    allv = effective_delays(s, tau) if s.nd else np.zeros(0)
    parts = [jumps] + ([breaking_points(allv, T, t_end, levels) for T in jumps] if allv.size else [])
    vj = _unique(np.concatenate([jumps] + [T + allv for T in jumps]))
    return _unique(np.concatenate(parts)), vj[vj <= t_end + 1e-12 * max(1.0, abs(t_end))]


def _unique(v: np.ndarray) -> np.ndarray:
    v = np.sort(v)
    if v.size < 2:
        return v
    keep = np.concatenate([[True], np.diff(v) > 1e-12 * np.maximum(1.0, np.abs(v[1:]))])
    return v[keep]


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
    budget = validate.memory_budget()
    if need + out > budget:
        raise SimulationError(
            f"model {model_name!r}: exact delays with τ_max = {tau_max:g} s at h = {h:g} need a history of "
            f"{pts:.3g} points ({need / 2**30:.3g} GiB){f' and an output of {out / 2**30:.3g} GiB' if out else ''}, "
            f"more than the {budget / 2**30:.3g} GiB available: use a larger h, or approximate the long delays "
            "(delays='auto' with f_max, or a dict by delay name)")
    return pts


class DenseHistory:
    """The delayed expressions' history: ``(t, e, de/dt)`` read by Hermite interpolation.

    Points are appended in time order; points older than ``window`` before
    the newest are dropped when the store is compacted (a sliding buffer of
    fixed capacity, contiguous so that lookups are one ``searchsorted``).
    Targets before ``t0`` are read from ``past(times) -> (e, de/dt)``.

    ``degree=3``: the cubic Hermite interpolant of the interval's two ends
    (error O(h⁴), enough for methods up to order 4). ``degree=5``: each step
    appends its midpoint (``mid=True``) before its end, and an interval is read
    by the quintic Hermite interpolant of its step's three points (start,
    midpoint, end; error O(h⁶), what a 5th-order method needs). A step never
    straddles a breaking point (steps land on them), so neither does a
    stencil; an interval without a midpoint next to it (points appended
    without) is read by the cubic one.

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
    degree : {3, 5}, keyword-only
        The interpolant's degree.

    Examples
    --------
    >>> import numpy as np
    >>> H = DenseHistory(1, 0.0, lambda t: (np.zeros((1, t.size)), np.zeros((1, t.size))), 8, 10.0)
    >>> tt = np.linspace(0, 1, 5); H.append(tt, np.sin(tt)[:, None], np.cos(tt)[:, None])
    >>> v, dv = H(np.array([0.3, -1.0]), np.array([0, 0]))
    >>> round(float(v[0]), 5), float(v[1])
    (0.29552, 0.0)
    """

    def __init__(self, nd: int, t0: float, past: Callable, capacity: int, window: float, *, degree: int = 3):
        if degree not in (3, 5):
            raise SimulationError(f"DenseHistory: degree must be 3 or 5; got {degree!r}")
        cap = max(4, int(capacity))
        self.nd, self.t0, self.past, self.window, self.degree = nd, float(t0), past, float(window), degree
        self.T = np.empty(cap)
        self.E = np.empty((cap, nd))
        self.dE = np.empty((cap, nd))    # slope from the left at each point
        self.dEr = np.empty((cap, nd))   # slope from the right (differs at a kink of e itself)
        self.M = np.zeros(cap)           # 1 at a step's midpoint (degree 5): the quintic stencils' centres
        self.lo = 0
        self.n = 0
        #: a run with jumps of step inputs: the time within which a read counts as at a stored point (0: none)
        self.snap = 0.0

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
        self.M[self.n:self.n + m] = 0.0
        self.n += m

    def append1(self, t, e, de, der, mid=False):
        """Add one point (``mid``: a step's midpoint, see the class docstring)."""
        if self.n + 1 > self.T.size:
            self._compact(1)
        self.T[self.n] = t
        self.E[self.n] = e
        self.dE[self.n] = de
        self.dEr[self.n] = der
        self.M[self.n] = float(bool(mid))
        self.n += 1

    def _compact(self, m):
        if self.n > self.lo:
            newest = self.T[self.n - 1]
            keep = int(np.searchsorted(self.T[self.lo:self.n], newest - self.window, "right")) - 1 + self.lo
            keep = max(self.lo, keep)
            if keep > self.lo and self.M[keep]:   # (a midpoint keeps its step's start: the stencil)
                keep -= 1
        else:
            keep = self.lo
        live = self.n - keep
        if live + m > self.T.size:  # grow (adaptive steps smaller than planned)
            cap = max(2 * self.T.size, live + m)
            if 8.0 * cap * (1 + 3 * self.nd) > validate.memory_budget():
                raise SimulationError(
                    f"the delay history needs {cap:.3g} points within {self.window:g} s, more than the memory "
                    "available: the steps are too small for the delays; use a larger h_min or rtol, or "
                    "approximate the long delays (delays='auto' with f_max)")
            for name in ("T", "E", "dE", "dEr", "M"):
                old = getattr(self, name)
                new = np.empty((cap,) + old.shape[1:])
                new[:live] = old[keep:self.n]
                setattr(self, name, new)
        else:
            self.T[:live] = self.T[keep:self.n]
            self.E[:live] = self.E[keep:self.n]
            self.dE[:live] = self.dE[keep:self.n]
            self.dEr[:live] = self.dEr[keep:self.n]
            self.M[:live] = self.M[keep:self.n]
        self.lo, self.n = 0, live

    def __call__(self, tq: np.ndarray, k: np.ndarray, side="right"):
        """Values and derivatives of ``e_k`` at times ``tq`` (flat arrays of equal length); at a stored
        point, ``side`` says which limit of the slope (the piece after it, or before it). ``side`` may be
        a boolean array, True for the reads from the left: the reads of a run with jumps of step inputs
        (:meth:`_mixed`)."""
        if not isinstance(side, str):
            return self._mixed(tq, k, np.asarray(side, bool))
        T = self.T[self.lo:self.n]
        right = side == "right"
        if T.size >= 2 and (tq.min() >= self.t0 if right else tq.min() > self.t0):
            return self._read(T, tq, k, side)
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
        v[now], dv[now] = self._read(T, tn, kn, side)
        return v, dv

    def _read(self, T, tn, kn, side):
        return self._quintic(T, tn, kn, side) if self.degree == 5 and T.size >= 3 else \
            self._hermite(T, tn, kn, side)

    def _mixed(self, tq, k, left):
        """The reads of a history with jumps (two points at one time, the limits from the left and from the
        right): a side per target (``left`` True: from the left), a stored point within :attr:`snap` of a
        target taken as at it (the targets are sums of rounded times), the zero-length piece between the two
        points of a jump read as its right point. The compiled loops read the same way."""
        T = self.T[self.lo:self.n]
        v = np.empty(tq.size)
        dv = np.empty(tq.size)
        pastm = np.where(left, tq <= self.t0, tq < self.t0)
        if np.any(pastm):
            Ep, dEp = self.past(tq[pastm])
            cols = np.arange(int(np.count_nonzero(pastm)))
            v[pastm], dv[pastm] = Ep[k[pastm], cols], dEp[k[pastm], cols]
        now = ~pastm
        if not np.any(now):
            return v, dv
        tn, kn, ln = tq[now], k[now], left[now]
        if T.size == 1:
            v[now], dv[now] = self.E[self.lo, kn], self.dEr[self.lo, kn]
            return v, dv
        snap = self.snap
        i = np.where(ln, np.searchsorted(T, tn - snap, "left"), np.searchsorted(T, tn + snap, "right")) - 1
        i = np.minimum(np.maximum(i, 0), T.size - 2)
        hh = T[i + 1] - T[i]
        zero = hh == 0.0
        vv, dd = self._piece(T, i, np.where(zero, 1.0, hh), tn, kn)
        if self.degree == 5 and T.size >= 3:   # the quintic over the interval's step, as _quintic chooses it
            M = self.M[self.lo:self.n]
            a = np.where(M[i + 1] != 0.0, i, i - 1)
            ok = (a >= 0) & (a + 2 < T.size) & ((M[i + 1] != 0.0) | (M[i] != 0.0)) & ~zero
            if np.any(ok):
                a, io = np.minimum(np.maximum(a[ok], 0), T.size - 3), kn[ok]
                ja = a + self.lo
                vv[ok], dd[ok] = _quintic_hermite(T[a], T[a + 1], T[a + 2], self.E[ja, io], self.E[ja + 1, io],
                                                  self.E[ja + 2, io], self.dEr[ja, io], self.dE[ja + 1, io],
                                                  self.dE[ja + 2, io], tn[ok])
        j = i + 1 + self.lo
        v[now] = np.where(zero, self.E[j, kn], vv)
        dv[now] = np.where(zero, self.dEr[j, kn], dd)
        return v, dv

    def _piece(self, T, i, hh, tn, kn):
        """The cubic Hermite value and slope on piece ``i`` (of length ``hh``) at ``tn``."""
        s = (tn - T[i]) / hh
        j = i + self.lo
        y0, y1 = self.E[j, kn], self.E[j + 1, kn]
        d0, d1 = self.dEr[j, kn] * hh, self.dE[j + 1, kn] * hh
        s2 = s * s
        s3 = s2 * s
        return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * d0 + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * d1,
                ((6 * s2 - 6 * s) * (y0 - y1) + (3 * s2 - 4 * s + 1) * d0 + (3 * s2 - 2 * s) * d1) / hh)

    def _hermite(self, T, tn, kn, side="right"):
        i = np.minimum(np.maximum(np.searchsorted(T, tn, side) - 1, 0), T.size - 2)   # (np.clip is slow)
        return self._piece(T, i, T[i + 1] - T[i], tn, kn)

    def _quintic(self, T, tn, kn, side):
        """The quintic Hermite read (``degree=5``; see the class docstring): the stencil is the interval's step,
        from the point before the midpoint; the cubic read where the interval has no midpoint at an end. The
        same arithmetic as the C twin, ``lpre_quint`` of :mod:`lpre_sym.integrate.dde_native`."""
        i = np.minimum(np.maximum(np.searchsorted(T, tn, side) - 1, 0), T.size - 2)
        M = self.M[self.lo:self.n]
        a = np.where(M[i + 1] != 0.0, i, i - 1)
        ok = (a >= 0) & (a + 2 < T.size) & ((M[i + 1] != 0.0) | (M[i] != 0.0))
        a = np.minimum(np.maximum(a, 0), T.size - 3)
        j = a + self.lo
        v, dv = _quintic_hermite(T[a], T[a + 1], T[a + 2], self.E[j, kn], self.E[j + 1, kn], self.E[j + 2, kn],
                                 self.dEr[j, kn], self.dE[j + 1, kn], self.dE[j + 2, kn], tn)
        if not np.all(ok):
            cubic = ~ok
            v[cubic], dv[cubic] = self._hermite(T, tn[cubic], kn[cubic], side)
        return v, dv


def _quintic_hermite(x0, x1, x2, y0, y1, y2, d0, d1, d2, t):
    """Value and slope at ``t`` of the quintic with values ``y`` and slopes ``d`` at ``x0 < x1 < x2``: the Newton
    form on the doubled nodes (x0, x0, x1, x1, x2, x2), by Horner (the C twin does the same operations)."""
    h1, h2, h02 = x1 - x0, x2 - x1, x2 - x0
    f01, f12 = (y1 - y0) / h1, (y2 - y1) / h2
    f001, f011 = (f01 - d0) / h1, (d1 - f01) / h1
    f112, f122 = (f12 - d1) / h2, (d2 - f12) / h2
    c3 = (f011 - f001) / h1
    f0112 = (f112 - f011) / h02
    f1122 = (f122 - f112) / h2
    c4 = (f0112 - c3) / h02
    c5 = ((f1122 - f0112) / h02 - c4) / h02
    u0, u1, u2 = t - x0, t - x1, t - x2
    q = c4 + u2 * c5
    dq = c5
    dq = q + u1 * dq
    q = c3 + u1 * q
    dq = q + u1 * dq
    q = f001 + u1 * q
    dq = q + u0 * dq
    q = d0 + u0 * q
    dq = q + u0 * dq
    return y0 + u0 * q, dq



def past_reader(s, x0, z0, u0, past):
    """``values_at(t) -> (x, z, u)`` of a past given as None, a callable or a dict (see
    :meth:`Stepper.initial_history`); names not given keep their start value."""
    def values_at(t):
        if past is None:
            return x0, z0, u0
        x, z, u = x0.copy(), z0.copy(), u0.copy()
        got = past(t) if callable(past) else {n: (v(t) if callable(v) else v) for n, v in past.items()}
        if not isinstance(got, dict):
            arr = np.asarray(got, float).ravel()
            if arr.size != s.nx:
                raise ModelError(f"past(t) returned {arr.size} values; expected the {s.nx} states "
                                 f"{', '.join(s.x_names)} or a dict by name")
            return arr, z, u
        for n, v in got.items():
            for names, arr in ((s.x_names, x), (s.z_names, z), (s.u_names, u)):
                if n in names:
                    arr[names.index(n)] = float(v)
                    break
            else:
                pool = s.x_names + s.z_names + s.u_names
                raise ModelError(f"past: {n!r} is not a state, algebraic variable or input of model "
                                 f"{s.name!r}" + _suggest(n, pool))
        return x, z, u
    return values_at



def past_function(s, x0, z0, u0, p, past) -> Callable:
    """``past_e(times) -> (E, dE)``: the delayed expressions in the past (t < t0), and their slope.

    None: constant at the start values. Otherwise a past as for
    :meth:`lpre_sym.Stepper.initial_history` (delays inside delayed
    expressions take their undelayed value there); slopes by central
    differences.
    """
    e0 = s.delay_values(x0, z0, u0, p)
    if past is None:
        def const(times):
            m = np.size(times)
            return np.repeat(e0[:, None], m, 1), np.zeros((s.nd, m))
        return const
    values_at = past_reader(s, np.asarray(x0, float), np.asarray(z0, float), np.asarray(u0, float), past)
    eu = kernels(s).delayed_at_rest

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


def fixed_grid(t0: float, h: float, n_steps: int, breaks: np.ndarray, jumps=None):
    """The uniform grid with the breaking points inserted; returns (grid, index of each uniform point).

    ``jumps``: ``(breaks, value_jumps)`` of step inputs (:func:`jump_breaks`), inserted unless within
    ``1e-9 h`` of a grid point (then they are on it); each value jump's point is there twice (a step of
    zero length between them takes the values right of the jump), and a uniform point's index is its
    last copy (the values right of a jump there)."""
    uni = t0 + h * np.arange(n_steps + 1)
    if jumps is not None and jumps[0].size:
        return _grid_with_jumps(uni, h, n_steps, breaks, *jumps)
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



def _grid_with_jumps(uni, h, n_steps, breaks, jbreaks, vjumps):
    """:func:`fixed_grid` with the breaking points and value jumps of step inputs."""
    t0 = uni[0]

    def snapped(v):
        k = np.rint((v - t0) / h)
        on = (np.abs(v - (t0 + h * k)) <= 1e-9 * h) & (k >= 0) & (k <= n_steps)
        return np.where(on, uni[np.clip(k, 0, n_steps).astype(np.int64)], v), on

    jb, jb_on = snapped(np.asarray(jbreaks, float))
    extra = np.zeros(0)
    if breaks.size:   # the start's breaking points: on the grid within _SNAP h, and not where a jump's one is
        j = np.clip(np.searchsorted(uni, breaks), 1, n_steps)
        near = np.minimum(np.abs(uni[j] - breaks), np.abs(uni[j - 1] - breaks))
        extra = breaks[near > _SNAP * h]
        if extra.size:
            i = np.clip(np.searchsorted(jb, extra), 1, max(1, jb.size - 1))
            close = np.minimum(np.abs(jb[np.minimum(i, jb.size - 1)] - extra), np.abs(jb[i - 1] - extra))
            extra = extra[close > 1e-9 * h]
    grid0 = np.sort(np.concatenate([uni, extra, jb[~jb_on]]))
    vj = np.asarray(vjumps, float)
    i = np.clip(np.searchsorted(grid0, vj), 1, grid0.size - 1)
    nearest = np.where(np.abs(grid0[i] - vj) <= np.abs(grid0[i - 1] - vj), i, i - 1)
    grid = np.sort(np.concatenate([grid0, grid0[nearest]]))
    return grid, np.searchsorted(grid, uni, "right") - 1

"""The one numeric Newton iteration, batched over N points, and pseudo-transient continuation.

* :func:`newton` — the damped Newton iteration, batched over N points
  (N = 1 for :func:`lpre_sym.steady_state`, N points for :func:`lpre_sym.sweep`):
  scale-free residuals with an absolute floor, Armijo backtracking, a
  Levenberg–Marquardt step (and a null-direction probe) where the Jacobian is
  singular, a bounded budget of evaluations per point, one failure report.
* :func:`pseudo_transient` — pseudo-transient continuation (linearly implicit
  Euler in pseudo-time), batched over N points like :func:`newton`.
* :func:`steady` — the steady-state procedure: Newton from the start values,
  and where it fails the pseudo-transient continuation and Newton from where
  it settles; the one procedure of :func:`lpre_sym.steady_state` (N = 1) and
  :func:`lpre_sym.sweep` (N points), each point independent of the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional, Sequence, Union

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["newton", "NewtonResult", "pseudo_transient", "TransientResult", "steady", "SteadyResult", "failure_report",
           "newton_dense_or_sparse", "singular_directions", "Singular", "OK", "NONFINITE_START", "NEWTON_FAILED",
           "NOT_CONVERGED"]

# status of a point after newton()
OK, NONFINITE_START, NEWTON_FAILED, NOT_CONVERGED = 0, 1, 2, 3

_DENSE_MAX = 200       # unknowns up to which the N = 1 solve is dense (LU of a small matrix beats splu)
_BACKTRACK = 10        # step halvings per iteration (λ ≥ 2⁻¹⁰)
_STALL = 6             # iterations without a 1 % decrease of the worst scaled residual: given up
_NEWTON, _LM, _PROBE = 0, 1, 2
_ESCAPES = 2          # nonmonotone jumps out of a local minimum of the merit, per point
_ACCEPT = 1e-8         # a stopped iteration still counts as converged below max(tol, this)
_SVD_MAX = 1000        # unknowns up to which a failure report checks the Jacobian's rank by a dense SVD
_RANK_RTOL = 1e-10     # singular values below this times the largest count as zero (scaled Jacobian)


class _Dense:
    """A batch of dense Jacobians (k, n, n)."""

    def __init__(self, J):
        self.J = J

    def take(self, idx):
        return _Dense(self.J[idx])

    def put(self, idx, other):
        self.J[idx] = other.J

    def finite(self):
        return np.isfinite(self.J).all((1, 2))

    def abs_dot(self, size):
        return np.einsum("kij,kj->ki", np.abs(self.J), size)

    def shifted(self, nx, inv_delta):
        """The matrices D/δ − J of pseudo-transient steps (D = 1 on the nx state rows), one δ per point."""
        M = -self.J
        i = np.arange(nx)
        M[:, i, i] += np.asarray(inv_delta, dtype=float)[:, None]
        return _Dense(M)

    def newton(self, R):
        """Newton steps, NaN rows where a matrix is singular."""
        try:
            with np.errstate(all="ignore"):
                return np.linalg.solve(self.J, -R[..., None])[..., 0]
        except np.linalg.LinAlgError:
            out = np.full(R.shape, np.nan)
            ok = np.flatnonzero(_nonsingular(self.J))
            try:
                with np.errstate(all="ignore"):
                    out[ok] = np.linalg.solve(self.J[ok], -R[ok][..., None])[..., 0]
            except np.linalg.LinAlgError:  # a well-conditioned estimate, yet an exact zero pivot: one by one
                for k in ok:
                    out[k] = _solve_or_nan(self.J[k], -R[k])
            return out

    def lm(self, R, rs, cs):
        """Levenberg–Marquardt steps of the scaled system (μ = ‖r̂‖)."""
        Jh = self.J / rs[:, :, None] * cs[:, None, :]
        rh = R / rs
        with np.errstate(all="ignore"):
            U, S, Vt = np.linalg.svd(Jh)
            mu = np.linalg.norm(rh, axis=1)[:, None]
            filt = S / (S ** 2 + mu)
            d = -np.einsum("kji,kj->ki", Vt, filt * np.einsum("kji,kj->ki", U, rh))
        return d * cs

    def null(self, rs, cs):
        """The least singular direction of each scaled Jacobian (unscaled back)."""
        Jh = self.J / rs[:, :, None] * cs[:, None, :]
        return np.linalg.svd(Jh)[2][:, -1, :] * cs


def _solve_or_nan(J, rhs):
    """``J \\ rhs``, NaN where J is singular."""
    try:
        with np.errstate(all="ignore"):
            return np.linalg.solve(J, rhs)
    except np.linalg.LinAlgError:
        return np.full(rhs.shape, np.nan)


def _nonsingular(J):
    with np.errstate(all="ignore"):
        c = np.linalg.cond(J)
    return np.isfinite(c) & (c <= 1e16)


class _Sparse:
    """A list of scipy.sparse Jacobians (for N = 1 on a large sparse model)."""

    def __init__(self, mats):
        self.mats = list(mats)

    def take(self, idx):
        return _Sparse([self.mats[i] for i in np.arange(len(self.mats))[idx]])

    def put(self, idx, other):
        for i, m in zip(np.arange(len(self.mats))[idx], other.mats):
            self.mats[i] = m

    def finite(self):
        return np.array([bool(np.all(np.isfinite(m.data))) for m in self.mats], dtype=bool)

    def abs_dot(self, size):
        return np.stack([abs(m) @ sz for m, sz in zip(self.mats, size)]) if self.mats else size.copy()

    def shifted(self, nx, inv_delta):
        out = []
        for m, c in zip(self.mats, np.asarray(inv_delta, dtype=float)):
            d = np.zeros(m.shape[0])
            d[:nx] = c
            out.append((sp.diags(d) - m).tocsc())
        return _Sparse(out)

    def newton(self, R):
        out = np.full(R.shape, np.nan)
        for k, m in enumerate(self.mats):
            try:
                with np.errstate(all="ignore"):
                    out[k] = spla.splu(m.tocsc()).solve(-R[k])
            except RuntimeError:  # exactly singular
                pass
        return out

    def lm(self, R, rs, cs):
        steps = np.zeros(R.shape)
        for k, m in enumerate(self.mats):
            Jh = sp.diags(1.0 / rs[k]) @ m @ sp.diags(cs[k])
            rh = R[k] / rs[k]
            mu = float(np.linalg.norm(rh))
            A = (Jh.T @ Jh + mu * sp.identity(m.shape[0])).tocsc()
            with np.errstate(all="ignore"):
                steps[k] = spla.spsolve(A, -(Jh.T @ rh)) * cs[k]
        return steps

    def null(self, rs, cs):
        # the least singular vector, dense: a rare fallback (a stationary point of the merit)
        return np.stack([np.linalg.svd((sp.diags(1.0 / rs[k]) @ m @ sp.diags(cs[k])).toarray())[2][-1] * cs[k]
                         for k, m in enumerate(self.mats)])


@dataclass
class NewtonResult:
    """What :func:`newton` returns, per point."""

    W: np.ndarray          # (N, n) final iterates
    R: np.ndarray          # (N, n) residuals there
    J: Any                 # the Jacobians there (dense (N, n, n) array or list of sparse)
    status: np.ndarray     # (N,) OK, NONFINITE_START, NEWTON_FAILED or NOT_CONVERGED
    worst: np.ndarray      # (N,) largest scaled residual (inf where not finite)
    scaled: np.ndarray     # (N, n) scaled residuals
    iterations: np.ndarray  # (N,) accepted Newton steps
    evaluations: np.ndarray  # (N,) residual/Jacobian evaluations spent on each point


def _size(W, floor):
    return np.maximum(np.abs(W), floor)


def _row_scale(J, W, floor):
    rs = J.abs_dot(_size(W, floor))
    return np.where(np.isfinite(rs) & (rs > 0), rs, 1.0)


def newton(evaluate: Callable, W0, *, tol: float, max_iter: int, floor=None, sparse: bool = False,
           polish: bool = True) -> NewtonResult:
    """The damped Newton iteration on N independent systems r(w) = 0 at once.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(W, rows) -> (R, J)`` for iterates W (k, n) of the points
        ``rows``: residuals (k, n) and Jacobians, a (k, n, n) array (or, with
        ``sparse=True``, a list of k scipy.sparse matrices).
    W0 : (N, n) array
        Start values.
    tol : float
        Converged when every scaled residual |r_i| / Σ_j |J_ij| size_j is at
        most tol.
    max_iter : int
        Newton iterations per point. Each tries at most 11 step lengths,
        and a point is given up after 6 iterations in which its largest
        scaled residual did not beat its best by 1 %, so a failing point
        costs about what a converging one does.
    floor : (N, n) or (n,) array, optional
        The absolute floor of each unknown's size: size_j = max(|w_j|,
        floor_j). Default: |w0_j|, or 1 where w0_j = 0 — so a variable whose
        solution is exactly 0 keeps a meaningful scale.
    sparse : bool
        The Jacobians are scipy.sparse matrices (N = 1 on a large model).
    polish : bool
        After convergence, up to two more Newton steps while they lower the
        residual (to rounding level: :func:`steady` polishes, so the steady
        state of a sweep point equals ``steady_state``'s to rounding).

    Notes
    -----
    The points are independent: each point's iterates, status and cost are
    what the same call on that point alone gives (no budget, tolerance or
    start is shared across the batch).

    The step is Newton's where the Jacobian is regular and its step passes
    the line search. Otherwise it is the Levenberg–Marquardt step of the
    scaled system (μ = ‖r̂‖); where that vanishes too (a stationary point
    of ‖r‖ that is not a root, e.g. x³ = 2 from x = 0), a probe along the
    Jacobian's least singular direction, both signs, half a size long.
    """
    b = _start(evaluate, W0, tol, floor, sparse)
    for _ in range(max_iter):
        act = np.flatnonzero(~b.done)
        if act.size == 0:
            break
        it = _active(b, act)
        dw, probe = _steps(it, b.mode)
        accepted, lam = _line_search(b, it, dw, probe)
        _after_failed_steps(b, it, accepted)
        _after_accepted_steps(b, it, accepted, lam, dw, probe, tol)
    if polish:
        _polish(b, tol)
    return _result(b, tol)


@dataclass
class _Batch:
    """The state of :func:`newton` over all N points; the arrays are updated in place."""

    evaluate: Callable
    sparse: bool
    W: np.ndarray          # (N, n) iterates
    floor: np.ndarray      # (N, n) absolute floors of the unknowns' sizes
    R: np.ndarray          # (N, n) residuals at W
    J: Union[_Dense, _Sparse]  # the Jacobians at W
    status: np.ndarray
    iters: np.ndarray      # accepted steps (escapes included)
    evals: np.ndarray      # residual/Jacobian evaluations
    done: np.ndarray
    mode: np.ndarray       # the step to try next: _NEWTON, _LM or _PROBE
    stall: np.ndarray      # iterations since the best scaled residual last improved by 1 %
    best: np.ndarray       # the best largest scaled residual so far
    escapes: np.ndarray    # nonmonotone jumps taken
    rescues: np.ndarray    # probes forced after a stall

    def ev(self, Wk, rows):
        """``(R, J)`` at the iterates ``Wk`` of the points ``rows``."""
        return _evaluated(self.evaluate, self.sparse, Wk, rows)


def _evaluated(evaluate, sparse, Wk, rows):
    """``evaluate(Wk, rows)`` as a residual array and wrapped Jacobians (:class:`_Dense` or :class:`_Sparse`)."""
    R, J = evaluate(Wk, rows)
    return np.asarray(R, dtype=float), (_Sparse(J) if sparse else _Dense(J))


def _scaled(R, J, W, fl):
    """The scaled residuals |r_i| / Σ_j |J_ij| size_j."""
    with np.errstate(all="ignore"):
        return np.abs(R) / _row_scale(J, W, fl)


def _start(evaluate, W0, tol, floor, sparse) -> _Batch:
    """The state at the start values: floors, the first evaluation, the points done already (converged or
    not finite, NONFINITE_START)."""
    W = np.array(W0, dtype=float)
    N, n = W.shape
    if floor is None:
        floor = np.where(W != 0, np.abs(W), 1.0)
    floor = np.broadcast_to(np.asarray(floor, dtype=float), (N, n)).copy()
    floor = np.where(floor > 0, floor, 1.0)
    R, J = _evaluated(evaluate, sparse, W, np.arange(N))
    status = np.full(N, OK)
    finite = np.isfinite(R).all(1) & J.finite()
    status[~finite] = NONFINITE_START
    sc = _scaled(R, J, W, floor)
    done = ~finite | (np.max(sc, axis=1, initial=0.0) <= tol)
    best = np.where(np.isfinite(sc).all(1), np.max(sc, axis=1, initial=0.0), np.inf)
    zeros = lambda: np.zeros(N, dtype=int)  # noqa: E731
    return _Batch(evaluate, sparse, W, floor, R, J, status, iters=zeros(), evals=np.ones(N, dtype=int), done=done,
                  mode=zeros(), stall=zeros(), best=best, escapes=zeros(), rescues=zeros())


@dataclass
class _Active:
    """The points still iterating (``act``) at the start of an iteration: copies of their iterates,
    residuals and Jacobians, sizes, row scales and merits ‖r / rs‖."""

    act: np.ndarray
    W: np.ndarray
    R: np.ndarray
    J: Union[_Dense, _Sparse]
    size: np.ndarray
    rs: np.ndarray
    m0: np.ndarray


def _active(b: _Batch, act) -> _Active:
    """The :class:`_Active` view of the points ``act``."""
    Wa, Ra, Ja, fa = b.W[act], b.R[act], b.J.take(act), b.floor[act]
    size = _size(Wa, fa)
    rs = _row_scale(Ja, Wa, fa)
    with np.errstate(all="ignore"):     # finite residuals near the overflow limit
        m0 = np.linalg.norm(Ra / rs, axis=1)
    return _Active(act, Wa, Ra, Ja, size, rs, m0)


def _steps(it: _Active, mode):
    """The step of each active point by the kind its ``mode`` says (updated: a singular Newton step falls
    to LM, a vanishing LM step to the probe, in the same iteration); NaN rows where there is none. Returns
    ``(dw, probe)``, ``probe`` where the step is the probe's."""
    dw = np.full(it.W.shape, np.nan)
    ma = mode[it.act]
    _newton_steps(it, ma, dw)
    _lm_steps(it, ma, dw)
    _probe_steps(it, ma, dw)
    mode[it.act] = ma
    return dw, ma == _PROBE


def _newton_steps(it: _Active, ma, dw):
    """Newton's steps into ``dw`` where ``ma`` is _NEWTON; singular ones switch to _LM."""
    sel = ma == _NEWTON
    if sel.any():
        dw[sel] = it.J.take(sel).newton(it.R[sel])
    ma[(ma == _NEWTON) & ~np.isfinite(dw).all(1)] = _LM     # singular: LM at once


def _lm_steps(it: _Active, ma, dw):
    """Levenberg–Marquardt steps into ``dw`` where ``ma`` is _LM; vanishing ones switch to _PROBE."""
    sel = ma == _LM
    if sel.any():
        st = it.J.take(sel).lm(it.R[sel], it.rs[sel], it.size[sel])
        tiny = ~(np.max(np.abs(st) / it.size[sel], axis=1) > 1e-10)   # also NaN
        dw[sel] = st
        ma[np.flatnonzero(sel)[tiny]] = _PROBE                  # a stationary point of the merit


def _probe_steps(it: _Active, ma, dw):
    """Probes along the least singular direction, half a size long, into ``dw`` where ``ma`` is _PROBE."""
    sel = ma == _PROBE
    if sel.any():
        dw[sel] = 0.5 * it.J.take(sel).null(it.rs[sel], it.size[sel])


def _line_search(b: _Batch, it: _Active, dw, probe):
    """The line search on the merit ‖r / rs‖ (row weights of the current iterate); accepted points are
    moved in ``b``. Returns ``(accepted, lam)``; ``dw`` holds the probes' final signs."""
    act = it.act
    lam = np.ones(act.size)
    flipped = np.zeros(act.size, dtype=bool)
    pending = np.isfinite(dw).all(1)
    accepted = np.zeros(act.size, dtype=bool)
    for _try in range(_BACKTRACK + 1):
        idx = np.flatnonzero(pending)
        if idx.size == 0:
            break
        Wt = it.W[idx] + lam[idx, None] * dw[idx]
        Rt, Jt = b.ev(Wt, act[idx])
        b.evals[act[idx]] += 1
        ok = np.isfinite(Rt).all(1) & Jt.finite()
        with np.errstate(all="ignore"):
            mt = np.linalg.norm(Rt / it.rs[idx], axis=1)
        acc = ok & (mt <= (1 - 1e-4 * np.minimum(lam[idx], 1.0)) * it.m0[idx])
        if acc.any():
            rows = act[idx[acc]]
            b.W[rows], b.R[rows] = Wt[acc], Rt[acc]
            b.J.put(rows, Jt.take(acc))
            accepted[idx[acc]] = True
            pending[idx[acc]] = False
        _next_tries(idx[~acc], probe, dw, lam, flipped, pending)
    return accepted, lam


def _next_tries(rej, probe, dw, lam, flipped, pending):
    """After rejected tries ``rej``: Newton and LM halve the step; the probe tries the other sign, then both
    signs 4× longer; ``pending`` ends where the step is out of range."""
    pr = rej[probe[rej]]
    dw[pr] = -dw[pr]
    grow = pr[flipped[pr]]
    lam[grow] *= 4.0
    flipped[pr] = ~flipped[pr]
    pending[grow[lam[grow] > 4.0 ** 4]] = False
    halve = rej[~probe[rej]]
    lam[halve] *= 0.5
    pending[halve[lam[halve] < 2.0 ** -_BACKTRACK]] = False


def _after_failed_steps(b: _Batch, it: _Active, accepted):
    """Where the line search failed: the next step kind at the same iterate (one iteration each), after the
    probe an escape (:func:`_escape`), and without one the point is given up (NEWTON_FAILED)."""
    act = it.act
    failed = np.flatnonzero(~accepted)
    nxt = failed[b.mode[act[failed]] < _PROBE]
    b.mode[act[nxt]] += 1
    stuck = failed[b.mode[act[failed]] == _PROBE]
    stuck = np.setdiff1d(stuck, nxt)
    esc = _escape(b, it, stuck[b.escapes[act[stuck]] < _ESCAPES])
    give_up = act[np.setdiff1d(stuck, esc)]
    b.status[give_up] = NEWTON_FAILED
    b.done[give_up] = True


def _escape(b: _Batch, it: _Active, esc):
    """A nonmonotone jump along the full Newton step, the sign of lower merit, from the active points ``esc``
    (a local minimum of the merit that is not a root, the Jacobian singular nearby); returns those that
    jumped (a finite Newton step and a finite point)."""
    if esc.size:
        dn = it.J.take(esc).newton(it.R[esc])
        esc, dn = esc[np.isfinite(dn).all(1)], dn[np.isfinite(dn).all(1)]
    if not esc.size:
        return esc
    act, rs = it.act, it.rs
    # near a fold the Newton step's sign flips across the singular set: try both signs
    # and keep the lower merit
    Wp, Wm = it.W[esc] + dn, it.W[esc] - dn
    Rp, Jp = b.ev(Wp, act[esc])
    Rm, Jm = b.ev(Wm, act[esc])
    b.evals[act[esc]] += 2
    with np.errstate(all="ignore"):
        mp = np.where(np.isfinite(Rp).all(1) & Jp.finite(), np.linalg.norm(Rp / rs[esc], axis=1), np.inf)
        mm = np.where(np.isfinite(Rm).all(1) & Jm.finite(), np.linalg.norm(Rm / rs[esc], axis=1), np.inf)
    minus = mm < mp
    Wt = np.where(minus[:, None], Wm, Wp)
    Rt = np.where(minus[:, None], Rm, Rp)
    Jt = Jp
    Jt.put(minus, Jm.take(minus))
    ok = np.isfinite(np.minimum(mp, mm))
    esc, Wt, Rt, Jt = esc[ok], Wt[ok], Rt[ok], Jt.take(ok)
    rows = act[esc]
    b.W[rows], b.R[rows] = Wt, Rt
    b.J.put(rows, Jt)
    b.escapes[rows] += 1
    b.iters[rows] += 1
    b.mode[rows] = _NEWTON
    b.stall[rows] += 1
    return esc


def _after_accepted_steps(b: _Batch, it: _Active, accepted, lam, dw, probe, tol):
    """Where the line search accepted a step: back to Newton, convergence, progress and stalls (a stalled
    point tries the probe a few times, then is given up, NOT_CONVERGED)."""
    a = np.flatnonzero(accepted)
    if not a.size:
        return
    rows = it.act[a]
    b.iters[rows] += 1
    b.mode[rows] = _NEWTON
    sc_rows = _scaled(b.R[rows], b.J.take(rows), b.W[rows], b.floor[rows])
    worst_rows = np.max(sc_rows, axis=1, initial=0.0)
    conv = worst_rows <= tol
    # progress is the largest scaled residual (comparable across iterates) beating its best
    better = worst_rows < 0.99 * b.best[rows]
    b.stall[rows] = np.where(better, 0, b.stall[rows] + 1)
    b.best[rows] = np.minimum(b.best[rows], worst_rows)
    step = lam[a, None] * dw[a]
    small = ~probe[a] & np.all(np.abs(step) <= 1e-14 * _size(b.W[rows], b.floor[rows]), axis=1)
    b.done[rows[conv | small]] = True
    # stalled: try the probe (and, failing that, an escape) a few times, then give up
    st_ = (b.stall[rows] >= _STALL) & ~conv
    retry = st_ & (b.rescues[rows] < _ESCAPES)
    b.mode[rows[retry]] = _PROBE
    b.rescues[rows[retry]] += 1
    b.stall[rows[retry]] = 0
    b.status[rows[st_ & ~retry]] = NOT_CONVERGED
    b.done[rows[st_ & ~retry]] = True


def _polish(b: _Batch, tol):
    """Up to two more Newton steps on the converged points while they lower the merit (Newton converges
    quadratically, so a step or two more reaches rounding level)."""
    for _ in range(2):
        sc = _scaled(b.R, b.J, b.W, b.floor)
        cand = np.flatnonzero((b.status == OK) & (np.max(sc, axis=1, initial=0.0) <= tol))
        if cand.size == 0:
            break
        Jc = b.J.take(cand)
        dw = Jc.newton(b.R[cand])
        fin = np.isfinite(dw).all(1)
        cand, dw = cand[fin], dw[fin]
        if cand.size == 0:
            break
        rs = _row_scale(b.J.take(cand), b.W[cand], b.floor[cand])
        Wt = b.W[cand] + dw
        Rt, Jt = b.ev(Wt, cand)
        b.evals[cand] += 1
        with np.errstate(all="ignore"):
            better = (np.isfinite(Rt).all(1) & Jt.finite()
                      & (np.linalg.norm(Rt / rs, axis=1) < np.linalg.norm(b.R[cand] / rs, axis=1)))
        if not better.any():
            break
        rows = cand[better]
        b.W[rows], b.R[rows] = Wt[better], Rt[better]
        b.J.put(rows, Jt.take(better))


def _result(b: _Batch, tol) -> NewtonResult:
    """The result; a point stopped above max(tol, _ACCEPT) is NOT_CONVERGED."""
    sc = _scaled(b.R, b.J, b.W, b.floor)
    sc = np.where(np.isfinite(sc), sc, np.inf)
    worst = np.max(sc, axis=1, initial=0.0)
    b.status[(b.status == OK) & (worst > max(tol, _ACCEPT))] = NOT_CONVERGED
    return NewtonResult(b.W, b.R, b.J.J if isinstance(b.J, _Dense) else b.J.mats, b.status, worst, sc, b.iters,
                        b.evals)


@dataclass
class TransientResult:
    """What :func:`pseudo_transient` returns, per point (arrays over the N points)."""

    W: np.ndarray           # (N, n) the last iterates
    R: np.ndarray           # (N, n) the residuals there
    J: Any                  # the Jacobians there (dense (N, n, n) array or list of sparse)
    worst: np.ndarray       # (N,) the largest scaled residual there
    iterations: np.ndarray  # (N,) accepted pseudo-time steps
    reached: np.ndarray     # (N,) worst <= the hand-over level
    pseudo_time: np.ndarray  # (N,) the pseudo-time covered (s)


def pseudo_transient(evaluate: Callable, W0, nx: int, *, handover: float = 1e-6, max_iter: int = 2000,
                     floor=None, sparse: bool = False) -> TransientResult:
    """Pseudo-transient continuation toward the steady state that the dynamics approach from ``W0``, on N
    independent points at once.

    Linearly implicit Euler steps in pseudo-time of x' = f(x, z), 0 = g(x, z):
    (D/δ − J) Δw = r, with D = diag(1 on the nx state rows, 0 on the algebraic
    ones) and r = (f, g). The pseudo-time step δ is controlled by the change
    it makes: a step that moves some unknown by more than its size
    (max |Δw_i| / size_i > 1) or reaches a non-finite point is refused and δ
    quartered; an accepted one doubles δ when that change was below 0.1.
    (The residual-ratio rule δ ← δ·m_old/m_new stalls on lightly damped
    oscillatory transients, whose residual does not fall monotonically.) As δ
    grows the step becomes Newton's. It starts at δ₀ = 0.1 / (the largest rate
    Σ_j |J_ij| size_j / size_i of a state row), so the first steps follow the
    transient, which a stable operating point attracts even where Newton's
    method from the same start diverges (C. T. Kelley and D. E. Keyes,
    "Convergence analysis of pseudo-transient continuation", SIAM J. Numer.
    Anal. 35, 1998). A point stops (not reached) when its pseudo-time no
    longer advances (t + δ = t in floating point: the transient blows up in
    finite time, as x' = −1 − x² does, or cannot move). Each point has its
    own δ and budget: its result is what the same call on that point alone
    gives.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(W, rows) -> (R, J)`` as for :func:`newton`.
    W0 : (N, n) array
        Start values, states first.
    nx : int
        The number of state rows (the rest are algebraic).
    handover : float
        Stop once the largest scaled residual |r_i| / Σ_j |J_ij| size_j is
        below this (the caller finishes with :func:`newton`).
    max_iter : int
        Pseudo-time steps allowed per point (and twice as many tries).
    floor : (N, n) or (n,) array, optional
        Absolute sizes as in :func:`newton` (default: |w0|, 1 where w0 = 0).
    sparse : bool
        The Jacobians are scipy.sparse matrices.

    Examples
    --------
    >>> import numpy as np
    >>> ev = lambda W, rows: (1.0 - W ** 3, (-3.0 * W ** 2)[:, :, None])
    >>> res = pseudo_transient(ev, np.array([[0.0], [5.0]]), 1, handover=1e-12)
    >>> res.reached.tolist(), np.round(res.W[:, 0], 9).tolist()
    ([True, True], [1.0, 1.0])
    """
    W = np.array(W0, dtype=float)
    N, n = W.shape
    floor = np.where(W != 0, np.abs(W), 1.0) if floor is None else np.asarray(floor, dtype=float)
    floor = np.broadcast_to(np.where(floor > 0, floor, 1.0), (N, n)).copy()
    # a transient that runs away meets non-finite values: those steps are refused, not warned about
    with np.errstate(all="ignore"):
        R, J = _evaluated(evaluate, sparse, W, np.arange(N))
        worst = np.max(_scaled(R, J, W, floor), axis=1, initial=0.0)
        size = _size(W, floor)
        rate = J.abs_dot(size)[:, :nx] / size[:, :nx]
        rate = np.where(np.isfinite(rate), rate, -np.inf)
        top = np.max(rate, axis=1, initial=-np.inf)
        delta = np.where(top > 0, 0.1 / np.where(top > 0, top, 1.0), 1e-3)
        t, it, tries = np.zeros(N), np.zeros(N, dtype=int), np.zeros(N, dtype=int)
        while True:
            # a pseudo-time that no longer advances (t + δ == t: a transient that blows up in finite
            # time, or cannot move) ends the point's continuation
            act = np.flatnonzero((it < max_iter) & (tries < 2 * max_iter) & (worst > handover)
                                 & np.isfinite(worst) & (delta > 1e-300) & (t + delta > t))
            if act.size == 0:
                break
            tries[act] += 1
            dw = J.take(act).shifted(nx, 1.0 / delta[act]).newton(-R[act])
            change = np.max(np.abs(dw) / _size(W[act], floor[act]), axis=1, initial=0.0)
            ok = np.isfinite(change) & (change <= 1.0)
            tried = np.flatnonzero(ok)
            if tried.size:
                Wt = W[act[tried]] + dw[tried]
                Rt, Jt = _evaluated(evaluate, sparse, Wt, act[tried])
                fin = np.isfinite(Rt).all(1) & Jt.finite()
                ok[tried[~fin]] = False
                rows, keep = act[tried[fin]], np.flatnonzero(fin)
                W[rows], R[rows] = Wt[keep], Rt[keep]
                J.put(rows, Jt.take(keep))
                t[rows] += delta[rows]
                it[rows] += 1
                worst[rows] = np.max(_scaled(R[rows], J.take(rows), W[rows], floor[rows]), axis=1, initial=0.0)
                delta[rows[change[tried[fin]] < 0.1]] *= 2.0
            delta[act[~ok]] *= 0.25
    return TransientResult(W, R, J.J if isinstance(J, _Dense) else J.mats, worst, it, worst <= handover, t)


@dataclass
class SteadyResult:
    """What :func:`steady` returns, per point: the final iterates (as in :class:`NewtonResult`), how they
    were found, and the attempts (for a failure report)."""

    W: np.ndarray
    R: np.ndarray
    J: Any
    status: np.ndarray        # OK, NONFINITE_START, NEWTON_FAILED or NOT_CONVERGED
    worst: np.ndarray
    scaled: np.ndarray
    iterations: np.ndarray    # Newton iterations (and, where the transient found the point, its steps)
    by_transient: np.ndarray  # (N,) bool: found by the pseudo-transient continuation and Newton from there
    first: Optional[NewtonResult]        # Newton from the start values (None with method="transient")
    tried: np.ndarray                    # the points the pseudo-transient continuation ran on
    transient: Optional[TransientResult]  # its result on them (None if it ran on none)
    after: Optional[NewtonResult]        # Newton from where it settled (on tried[transient.reached])


def steady(evaluate: Callable, W0, nx: int, *, tol: float, max_iter: int, floor=None, sparse: bool = False,
           method: str = "auto") -> SteadyResult:
    """The steady state of N independent points: the one procedure of :func:`lpre_sym.steady_state` (N = 1)
    and :func:`lpre_sym.sweep` (a chunk of points).

    ``method="auto"``: :func:`newton` (polished) from ``W0``; where it fails (not where the start is not
    finite), :func:`pseudo_transient` from ``W0`` (hand-over at max(tol, 1e-6), 20 × max_iter steps) and
    Newton from where it settles. ``"newton"``: Newton only; ``"transient"``: the continuation first. Every
    point is independent of the others (its result is that of the same call on it alone).

    Parameters
    ----------
    evaluate : callable
        ``evaluate(W, rows) -> (R, J)`` as for :func:`newton`.
    W0 : (N, n) array
        Start values, states first.
    nx : int
        The number of state rows.
    tol, max_iter, floor, sparse
        As for :func:`newton`.
    method : {"auto", "newton", "transient"}

    Examples
    --------
    >>> import numpy as np
    >>> ev = lambda W, rows: (W - W ** 3, (1.0 - 3.0 * W ** 2)[:, :, None])   # roots -1, 0, 1
    >>> res = steady(ev, np.array([[0.5], [0.5]]), 1, tol=1e-12, max_iter=50, method="transient")
    >>> res.W[:, 0].round(12).tolist(), res.by_transient.tolist()
    ([1.0, 1.0], [True, True])
    """
    W0 = np.array(W0, dtype=float)
    N, n = W0.shape
    floor = np.where(W0 != 0, np.abs(W0), 1.0) if floor is None else np.asarray(floor, dtype=float)
    floor = np.broadcast_to(floor, (N, n))
    first: Optional[NewtonResult] = None
    tr: Optional[TransientResult] = None
    after: Optional[NewtonResult] = None
    out: Optional[Dict[str, Any]] = None
    if method == "transient":
        tried = np.arange(N)
    else:
        first = newton(evaluate, W0, tol=tol, max_iter=max_iter, floor=floor, sparse=sparse)
        out = _copy_result(first)
        retry = (first.status != OK) & (first.status != NONFINITE_START) if method == "auto" else np.zeros(N, bool)
        tried = np.flatnonzero(retry)
    by_tr = np.zeros(N, dtype=bool)
    if tried.size:
        sub = lambda Wk, rows: evaluate(Wk, tried[rows])  # noqa: E731
        tr = pseudo_transient(sub, W0[tried], nx, handover=max(tol, 1e-6), max_iter=20 * max_iter,
                              floor=floor[tried], sparse=sparse)
        if out is None:   # method="transient": where it does not settle, its last iterate
            out = _from_transient(tr, floor, tol)
        reached = np.flatnonzero(tr.reached)
        if reached.size:
            sub2 = lambda Wk, rows: evaluate(Wk, tried[reached][rows])  # noqa: E731
            after = newton(sub2, tr.W[reached], tol=tol, max_iter=max_iter, floor=floor[tried[reached]],
                           sparse=sparse)
            good = np.flatnonzero(after.status == OK)
            rows = tried[reached[good]]
            _put(out, rows, after, good)
            out["iterations"][rows] = after.iterations[good] + tr.iterations[reached[good]]
            by_tr[rows] = True
    assert out is not None
    return SteadyResult(by_transient=by_tr, first=first, tried=tried, transient=tr, after=after, **out)


def _copy_result(res: NewtonResult) -> dict:
    """The per-point fields of a :class:`NewtonResult`, copied (for :func:`_put`)."""
    J = res.J.copy() if isinstance(res.J, np.ndarray) else list(res.J)
    return dict(W=res.W.copy(), R=res.R.copy(), J=J, status=res.status.copy(), worst=res.worst.copy(),
                scaled=res.scaled.copy(), iterations=res.iterations.copy())


def _from_transient(tr: TransientResult, floor, tol) -> dict:
    """The per-point fields at the transient's last iterates (NOT_CONVERGED where they are not a root)."""
    wrapped = _Dense(tr.J) if isinstance(tr.J, np.ndarray) else _Sparse(tr.J)
    with np.errstate(all="ignore"):
        sc = _scaled(tr.R, wrapped, tr.W, floor)
    sc = np.where(np.isfinite(sc), sc, np.inf)
    worst = np.max(sc, axis=1, initial=0.0)
    status = np.where(worst <= tol, OK, NOT_CONVERGED)
    J = tr.J.copy() if isinstance(tr.J, np.ndarray) else list(tr.J)
    return dict(W=tr.W.copy(), R=tr.R.copy(), J=J, status=status, worst=worst, scaled=sc,
                iterations=tr.iterations.copy())


def _put(out: dict, rows, res: NewtonResult, sel):
    """Rows ``rows`` of ``out`` from rows ``sel`` of ``res``."""
    for key, src in (("W", res.W), ("R", res.R), ("status", res.status), ("worst", res.worst),
                     ("scaled", res.scaled), ("iterations", res.iterations)):
        out[key][rows] = src[sel]
    if isinstance(out["J"], np.ndarray):
        out["J"][rows] = res.J[sel]
    else:
        for r, k in zip(rows, sel):
            out["J"][r] = res.J[k]


def newton_dense_or_sparse(n: int) -> bool:
    """True where a single solve should use scipy.sparse (large models)."""
    return n > _DENSE_MAX


def failure_report(equations: Sequence[str], scaled: np.ndarray, residual: np.ndarray, k: int = 3) -> str:
    """'equation a (scaled residual 1e-3), …': the ``k`` worst equations of one point."""
    res = np.nan_to_num(np.asarray(scaled, dtype=float), nan=np.inf)
    order = np.argsort(-res, kind="stable")[:k]
    return ", ".join(f"{equations[i]} (scaled residual {res[i]:.2e}, residual {residual[i]:.2e})" for i in order)


@dataclass
class Singular:
    """What :func:`singular_directions` finds: the rank of the scaled Jacobian and its null vectors."""

    rank: Optional[int]    # None where only exactly zero rows and columns were looked for
    n: int
    right: np.ndarray      # (k, n) unit null vectors over the unknowns, each relative to its size
    left: np.ndarray       # (k, n) unit left null vectors over the scaled equations
    checked: str           # how: "svd", or why only zero rows and columns were looked for


def singular_directions(J, w, floor=None, *, rtol: float = _RANK_RTOL) -> Optional[Singular]:
    """The null directions of a singular Jacobian, for a failure report (not run on the normal path).

    The Jacobian is scaled as :func:`newton` scales it (each unknown by its
    size max(|w_j|, floor_j), each equation by Σ_j |J_ij| size_j) and its
    singular values below ``rtol`` times the largest count as zero: their
    right vectors are the free directions of the unknowns (the equations do
    not change along them), the left ones the combinations of equations
    that no unknown moves. Above ``_SVD_MAX`` unknowns no SVD is made: only the
    exactly zero columns (unknowns no equation depends on) and rows
    (equations that depend on no unknown) are found, and ``checked`` says so.

    Parameters
    ----------
    J : (n, n) array or scipy.sparse matrix
    w : (n,) array
        Where J was evaluated.
    floor : (n,) array, optional
        The unknowns' absolute sizes (default: 1).
    rtol : float
        The relative threshold of a zero singular value.

    Returns
    -------
    Singular or None
        None where J is regular (or no zero row or column was found above
        the SVD's size).

    Examples
    --------
    >>> import numpy as np
    >>> J = np.array([[0.0, 0.0], [1.0, 2.0]])      # the first equation depends on nothing
    >>> sv = singular_directions(J, np.array([1.0, 1.0]))
    >>> sv.rank, np.round(np.abs(sv.left[0]), 6).tolist()
    (1, [1.0, 0.0])
    >>> singular_directions(np.eye(2), np.ones(2)) is None
    True
    """
    w = np.asarray(w, dtype=float)
    n = w.size
    cs = _size(w, np.ones(n) if floor is None else np.where(np.asarray(floor, float) > 0, floor, 1.0))
    big = n > _SVD_MAX
    if sp.issparse(J):
        Js = sp.csr_matrix(J)
        if big:
            return _zero_lines(Js, n)
        J = Js.toarray()
    J = np.asarray(J, dtype=float)
    if big:
        return _zero_lines(sp.csr_matrix(J), n)
    rs = np.abs(J) @ cs
    rs = np.where(np.isfinite(rs) & (rs > 0), rs, 1.0)
    Jh = J / rs[:, None] * cs[None, :]
    if not np.all(np.isfinite(Jh)):
        return None
    U, S, Vt = np.linalg.svd(Jh)
    zero = S <= rtol * S[0] if n and S[0] > 0 else np.ones(n, dtype=bool)
    if not zero.any():
        return None
    return Singular(int(n - zero.sum()), n, Vt[zero], U[:, zero].T, "svd")


def _zero_lines(J, n) -> Optional[Singular]:
    """:class:`Singular` of the exactly zero columns and rows of a large sparse J (no SVD)."""
    A = abs(J)
    cols = np.flatnonzero(np.asarray(A.sum(axis=0)).ravel() == 0)
    rows = np.flatnonzero(np.asarray(A.sum(axis=1)).ravel() == 0)
    if not (cols.size or rows.size):
        return None
    right, left = np.zeros((cols.size, n)), np.zeros((rows.size, n))
    right[np.arange(cols.size), cols] = 1.0
    left[np.arange(rows.size), rows] = 1.0
    return Singular(None, n, right, left,
                    f"zero rows and columns only, no SVD above {_SVD_MAX} unknowns")

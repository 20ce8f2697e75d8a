"""The numerical core: what every analysis of a frozen :class:`~lpre_sym.model.System` calls.

One floor above ``model.py`` and below everything else (``steady``,
``linear``, ``stepper``; ``spectrum``, ``simulate``, ``sweep`` above them):

* :func:`kernels` — the CasADi Functions of a frozen system (steady residual
  and its Jacobian, the linearisation blocks, the outputs, the delays), built
  once per system and memoised in :meth:`System.cached`; their ``map``\\ s are
  memoised on the kernel. :class:`ResidualKernel` is the picklable part (for
  executors): the residual Function as a ``serialize()`` string.
* :func:`newton` — the one damped Newton iteration, batched over N points
  (N = 1 for :func:`lpre_sym.steady_state`, N points for :func:`lpre_sym.sweep`):
  scale-free residuals with an absolute floor, Armijo backtracking, a
  Levenberg–Marquardt step (and a null-direction probe) where the Jacobian is
  singular, a bounded budget of evaluations per point, one failure report.
* :func:`pseudo_transient` — pseudo-transient continuation (linearly implicit
  Euler in pseudo-time), the fallback of :func:`lpre_sym.steady_state` where
  Newton's method from the start values fails.
* :func:`schur` / :func:`index1_condition` — the one index-1 elimination
  ``P − Q S⁻¹ R`` (dense and batched, or scipy.sparse).
* :func:`decrements` / :func:`band_metrics` — frequencies and logarithmic
  decrements of eigenvalues, and the least-damped mode of a band.
* :func:`transfer_matrix` — the response protocol: W(λ) = C M(λ)⁻¹ R(λ) + D as
  a full (…, ny, nu) matrix, batched over λ; a SISO response is a slice.
* :func:`check_tolerance` / :func:`check_budget` — argument validation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Dict, Optional, Sequence, Tuple

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import ModelError
from .errors import check_int, check_real

__all__ = ["kernels", "Kernels", "ResidualKernel", "newton", "NewtonResult", "pseudo_transient", "TransientResult",
           "failure_report", "schur",
           "index1_condition", "decrements", "band_metrics", "transfer_matrix", "check_tolerance",
           "check_budget", "consistent_z", "OK", "NONFINITE_START", "NEWTON_FAILED", "NOT_CONVERGED", "COND_MAX"]

#: Above this condition number dg/dz counts as singular (the DAE is not index 1 there).
COND_MAX = 1e14

# status of a point after newton()
OK, NONFINITE_START, NEWTON_FAILED, NOT_CONVERGED = 0, 1, 2, 3

_DENSE_MAX = 200       # unknowns up to which the N = 1 solve is dense (LU of a small matrix beats splu)
_BACKTRACK = 10        # step halvings per iteration (λ ≥ 2⁻¹⁰)
_STALL = 6             # iterations without a 1 % decrease of the worst scaled residual: given up
_NEWTON, _LM, _PROBE = 0, 1, 2
_ESCAPES = 2          # nonmonotone jumps out of a local minimum of the merit, per point
_ACCEPT = 1e-8         # a stopped iteration still counts as converged below max(tol, this)


# -- argument checks ----------------------------------------------------------------------

def check_tolerance(value, name: str, who: str) -> float:
    """``value`` as a finite positive float, else a :class:`ModelError` naming ``name``."""
    return check_real(value, name, who, positive=True, error=ModelError)


def check_budget(value, name: str, who: str) -> int:
    """``value`` as a positive int, else a :class:`ModelError` naming ``name``."""
    return check_int(value, name, who, minimum=1, error=ModelError)


# -- the kernels of a frozen system --------------------------------------------------------

class ResidualKernel:
    """The steady residual r(w, u, p) = [f; g] (delays undelayed) and its Jacobian, picklable.

    ``evaluate(W, U, P)`` runs one mapped call over N points (zero-copy
    through ``Function.buffer()``); pickling ships ``Function.serialize()``
    and rebuilds the maps in the receiving process.
    """

    def __init__(self, F: ca.Function, nx: int, nz: int, n_threads: int = 1):
        self.F = F
        self.nx, self.nz = int(nx), int(nz)
        self.n_threads = int(n_threads)
        self._maps: Dict[Tuple[int, int], ca.Function] = {}

    @property
    def n(self) -> int:
        return self.nx + self.nz

    def __getstate__(self):
        state = {k: v for k, v in self.__dict__.items() if k not in ("F", "_maps")}
        state["F_serialized"] = self.F.serialize()
        return state

    def __setstate__(self, state):
        state = dict(state)
        self.F = ca.Function.deserialize(state.pop("F_serialized"))
        self.__dict__.update(state)
        self._maps = {}

    def evaluate(self, W, U, P):
        """Residuals (N, n) and Jacobians (N, n, n) at N points, one mapped call."""
        N, n = W.shape
        key = (N, self.n_threads)
        fm = self._maps.get(key)
        if fm is None:
            fm = self.F.map(N, "thread", self.n_threads) if self.n_threads > 1 and N > 1 else self.F.map(N)
            self._maps[key] = fm
        args = [np.ascontiguousarray(a, dtype=float) for a in (W, U, P)]
        R = np.empty((N, n))
        J = np.empty((N, n, n))
        buf, run = fm.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(R))
        buf.set_res(1, memoryview(J))
        run()
        return R, J.transpose(0, 2, 1)  # column-major blocks: J[k] holds J_k transposed


class Kernels:
    """The CasADi Functions of one frozen system (get them with :func:`kernels`), each built on first use."""

    def __init__(self, s):
        self.system = s
        #: the names of the residual's rows, for reports
        self.equations = [f"ODE of {n}" for n in s.x_names] + [f"equation {n}" for n in s.g_names]
        self._maps: Dict[Tuple[str, int], ca.Function] = {}

    @cached_property
    def _residual(self):
        s = self.system
        f, g, y = s.undelayed()
        w = ca.vertcat(s.x, s.z)
        r = ca.vertcat(f, g)
        return w, r, ca.jacobian(r, w), y

    @cached_property
    def steady(self) -> ca.Function:
        """(w, u, p) -> (r, J sparse, y), delays at their constant-past values."""
        w, r, J, y = self._residual
        return ca.Function("steady_residual", [w, self.system.u, self.system.p], [r, J, y])

    @cached_property
    def steady_dense(self) -> ca.Function:
        """(w, u, p) -> (r, J) densified (for ``map`` and zero-copy buffers)."""
        w, r, J, _ = self._residual
        return ca.Function("steady_residual_dense", [w, self.system.u, self.system.p],
                           [ca.densify(r), ca.densify(J)])

    @cached_property
    def outputs(self) -> ca.Function:
        """(x, z, u, p, d) -> y."""
        s = self.system
        return ca.Function("y", [s.x, s.z, s.u, s.p, s.d], [s.y])

    @cached_property
    def blocks(self) -> ca.Function:
        """(x, z, u, p, d) -> the 16 blocks d{f,g,h,e}/d{x,z,u,d} (sparse)."""
        s = self.system
        return ca.Function("lin_jacobians", [s.x, s.z, s.u, s.p, s.d],
                           [ca.jacobian(ex, v) for ex in (s.f, s.g, s.y, s.e) for v in (s.x, s.z, s.u, s.d)])

    @cached_property
    def taus(self) -> ca.Function:
        """p -> tau."""
        return ca.Function("tau", [self.system.p], [self.system.tau])

    @cached_property
    def algebraic(self) -> ca.Function:
        """(x, z, u, p, d) -> (g, dg/dz) with the delays as arguments (consistent algebraic values)."""
        s = self.system
        return ca.Function("g_gz", [s.x, s.z, s.u, s.p, s.d], [s.g, ca.jacobian(s.g, s.z)])

    def state_matrix(self, x, z, u, p):
        """(A, ok): the undelayed model's state matrix f_x − f_z g_z⁻¹ g_x at one point (ok False where
        dg/dz is singular, A then NaN)."""
        s = self.system
        nx = s.nx
        _, J, _ = self.steady_sparse(np.concatenate([np.ravel(x), np.ravel(z)]), u, p)
        J = J.toarray()
        return schur(J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:])

    def mapped(self, name: str, N: int) -> ca.Function:
        """``getattr(self, name).map(N)``, built once."""
        key = (name, int(N))
        if key not in self._maps:
            self._maps[key] = getattr(self, name).map(int(N))
        return self._maps[key]

    def residual_kernel(self, n_threads: int = 1) -> ResidualKernel:
        return ResidualKernel(self.steady_dense, self.system.nx, self.system.nz, n_threads)

    def steady_sparse(self, w, u, p):
        """(r, J as scipy CSC, y) at one point."""
        r, J, y = self.steady(w, u, p)
        return np.asarray(r.full()).ravel(), J.sparse().tocsc(), np.asarray(y.full()).ravel()

    def block_values(self, x, z, u, p, d, *, sparse: bool = False) -> Dict[str, object]:
        """The Jacobian blocks by key ``"fx"``, ``"gz"``, … (dense arrays, or scipy CSC)."""
        keys = [f"{a}{b}" for a in "fghe" for b in "xzud"]
        vals = self.blocks(x, z, u, p, d)
        if sparse:
            return {k: v.sparse().tocsc() for k, v in zip(keys, vals)}
        return {k: np.asarray(v.full()) for k, v in zip(keys, vals)}


def kernels(s) -> Kernels:
    """The :class:`Kernels` of a frozen system, built once (memoised on the system)."""
    return s.cached("_numerics.kernels", lambda: Kernels(s))


# -- Jacobians: dense batches and single sparse matrices ---------------------------------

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

    def newton(self, R):
        """Newton steps, NaN rows where a matrix is singular."""
        try:
            with np.errstate(all="ignore"):
                return np.linalg.solve(self.J, -R[..., None])[..., 0]
        except np.linalg.LinAlgError:
            out = np.full(R.shape, np.nan)
            ok = _nonsingular(self.J)
            if ok.any():
                out[ok] = np.linalg.solve(self.J[ok], -R[ok][..., None])[..., 0]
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
    J: object              # the Jacobians there (dense (N, n, n) array or list of sparse)
    status: np.ndarray     # (N,) OK, NONFINITE_START, NEWTON_FAILED or NOT_CONVERGED
    worst: np.ndarray      # (N,) largest scaled residual (inf where not finite)
    scaled: np.ndarray     # (N, n) scaled residuals
    iterations: np.ndarray  # (N,) accepted Newton steps
    evaluations: Optional[np.ndarray] = None  # (N,) residual/Jacobian evaluations spent on each point


def _size(W, floor):
    return np.maximum(np.abs(W), floor)


def _row_scale(J, W, floor):
    rs = J.abs_dot(_size(W, floor))
    return np.where(np.isfinite(rs) & (rs > 0), rs, 1.0)


def newton(evaluate: Callable, W0, *, tol: float, max_iter: int, floor=None, sparse: bool = False,
           polish: bool = True, max_evals: Optional[int] = None) -> NewtonResult:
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
        residual (to rounding level; a sweep that only needs the tolerance
        leaves them out).
    max_evals : int, optional
        A point still iterating after ``max(max_evals, 3 × e)`` evaluations
        (line-search tries included), e the most any point of this call
        needed to converge, is given up (NOT_CONVERGED): a batch of failing
        points then costs a few times what converging ones do (a sweep sets
        it from the cost of the model's nominal point). Default: no cap.

    Notes
    -----
    The step is Newton's where the Jacobian is regular and its step passes
    the line search. Otherwise it is the Levenberg–Marquardt step of the
    scaled system (μ = ‖r̂‖); where that vanishes too (a stationary point
    of ‖r‖ that is not a root, e.g. x³ = 2 from x = 0), a probe along the
    Jacobian's least singular direction, both signs, half a size long.
    """
    W = np.array(W0, dtype=float)
    N, n = W.shape
    if floor is None:
        floor = np.where(W != 0, np.abs(W), 1.0)
    floor = np.broadcast_to(np.asarray(floor, dtype=float), (N, n)).copy()
    floor = np.where(floor > 0, floor, 1.0)
    wrap = (lambda J: _Sparse(J)) if sparse else (lambda J: _Dense(J))

    def ev(Wk, rows):
        R, J = evaluate(Wk, rows)
        return np.asarray(R, dtype=float), wrap(J)

    rows_all = np.arange(N)
    R, J = ev(W, rows_all)
    status = np.full(N, OK)
    iters = np.zeros(N, dtype=int)
    evals = np.ones(N, dtype=int)
    finite = np.isfinite(R).all(1) & J.finite()
    status[~finite] = NONFINITE_START

    def scaled_of(R, J, W, fl):
        with np.errstate(all="ignore"):
            return np.abs(R) / _row_scale(J, W, fl)

    sc = scaled_of(R, J, W, floor)
    done = ~finite | (np.max(sc, axis=1, initial=0.0) <= tol)
    mode = np.zeros(N, dtype=int)       # the step to try next: _NEWTON, _LM or _PROBE
    stall = np.zeros(N, dtype=int)      # iterations since the best scaled residual last improved by 1 %
    best = np.where(np.isfinite(sc).all(1), np.max(sc, axis=1, initial=0.0), np.inf)
    escapes = np.zeros(N, dtype=int)
    rescues = np.zeros(N, dtype=int)
    for _ in range(max_iter):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        if max_evals is not None:
            cap = max(int(max_evals), 3 * int(evals[done & (status == OK)].max(initial=0)))
        Wa, Ra, Ja, fa = W[act], R[act], J.take(act), floor[act]
        size = _size(Wa, fa)
        rs = _row_scale(Ja, Wa, fa)
        with np.errstate(all="ignore"):     # finite residuals near the overflow limit
            m0 = np.linalg.norm(Ra / rs, axis=1)
        dw = np.full(Wa.shape, np.nan)
        ma = mode[act]
        sel = ma == _NEWTON
        if sel.any():
            dw[sel] = Ja.take(sel).newton(Ra[sel])
        ma[(ma == _NEWTON) & ~np.isfinite(dw).all(1)] = _LM     # singular: LM at once
        sel = ma == _LM
        if sel.any():
            st = Ja.take(sel).lm(Ra[sel], rs[sel], size[sel])
            tiny = ~(np.max(np.abs(st) / size[sel], axis=1) > 1e-10)   # also NaN
            dw[sel] = st
            ma[np.flatnonzero(sel)[tiny]] = _PROBE                  # a stationary point of the merit
        sel = ma == _PROBE
        if sel.any():
            dw[sel] = 0.5 * Ja.take(sel).null(rs[sel], size[sel])
        mode[act] = ma
        probe = ma == _PROBE
        # line search on the merit ‖r / rs‖ (row weights of the current iterate): Newton and LM
        # halve the step; the probe tries both signs, then a 4× longer step
        lam = np.ones(act.size)
        flipped = np.zeros(act.size, dtype=bool)
        pending = np.isfinite(dw).all(1)
        accepted = np.zeros(act.size, dtype=bool)
        mnew = np.full(act.size, np.inf)
        for _try in range(_BACKTRACK + 1):
            idx = np.flatnonzero(pending)
            if idx.size == 0:
                break
            Wt = Wa[idx] + lam[idx, None] * dw[idx]
            Rt, Jt = ev(Wt, act[idx])
            evals[act[idx]] += 1
            if max_evals is not None:
                pending[idx[evals[act[idx]] >= cap]] = False  # the cap ends the line search too
            ok = np.isfinite(Rt).all(1) & Jt.finite()
            with np.errstate(all="ignore"):
                mt = np.linalg.norm(Rt / rs[idx], axis=1)
            acc = ok & (mt <= (1 - 1e-4 * np.minimum(lam[idx], 1.0)) * m0[idx])
            if acc.any():
                rows = act[idx[acc]]
                W[rows], R[rows] = Wt[acc], Rt[acc]
                J.put(rows, Jt.take(acc))
                accepted[idx[acc]] = True
                mnew[idx[acc]] = mt[acc]
                pending[idx[acc]] = False
            rej = idx[~acc]
            pr = rej[probe[rej]]
            dw[pr] = -dw[pr]
            grow = pr[flipped[pr]]
            lam[grow] *= 4.0
            flipped[pr] = ~flipped[pr]
            pending[grow[lam[grow] > 4.0 ** 4]] = False
            halve = rej[~probe[rej]]
            lam[halve] *= 0.5
            pending[halve[lam[halve] < 2.0 ** -_BACKTRACK]] = False
        failed = np.flatnonzero(~accepted)
        # a failed step: try the next kind at the same iterate (one iteration each) ...
        nxt = failed[mode[act[failed]] < _PROBE]
        mode[act[nxt]] += 1
        # ... and after the probe, a nonmonotone jump along the full Newton step (a local minimum
        # of the merit that is not a root, the Jacobian singular nearby), at most _ESCAPES times
        stuck = failed[mode[act[failed]] == _PROBE]
        stuck = np.setdiff1d(stuck, nxt)
        esc = stuck[escapes[act[stuck]] < _ESCAPES]
        if esc.size:
            dn = Ja.take(esc).newton(Ra[esc])
            esc, dn = esc[np.isfinite(dn).all(1)], dn[np.isfinite(dn).all(1)]
        if esc.size:
            # near a fold the Newton step's sign flips across the singular set: try both signs
            # and keep the lower merit
            Wp, Wm = Wa[esc] + dn, Wa[esc] - dn
            Rp, Jp = ev(Wp, act[esc])
            Rm, Jm = ev(Wm, act[esc])
            evals[act[esc]] += 2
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
            W[rows], R[rows] = Wt, Rt
            J.put(rows, Jt)
            escapes[rows] += 1
            iters[rows] += 1
            mode[rows] = _NEWTON
            stall[rows] += 1
        give_up = act[np.setdiff1d(stuck, esc)]
        status[give_up] = NEWTON_FAILED
        done[give_up] = True
        a = np.flatnonzero(accepted)
        if a.size:
            rows = act[a]
            iters[rows] += 1
            mode[rows] = _NEWTON
            sc_rows = scaled_of(R[rows], J.take(rows), W[rows], floor[rows])
            worst_rows = np.max(sc_rows, axis=1, initial=0.0)
            conv = worst_rows <= tol
            # progress is the largest scaled residual (comparable across iterates) beating its best
            better = worst_rows < 0.99 * best[rows]
            stall[rows] = np.where(better, 0, stall[rows] + 1)
            best[rows] = np.minimum(best[rows], worst_rows)
            step = lam[a, None] * dw[a]
            small = ~probe[a] & np.all(np.abs(step) <= 1e-14 * _size(W[rows], floor[rows]), axis=1)
            done[rows[conv | small]] = True
            # stalled: try the probe (and, failing that, an escape) a few times, then give up
            st_ = (stall[rows] >= _STALL) & ~conv
            retry = st_ & (rescues[rows] < _ESCAPES)
            mode[rows[retry]] = _PROBE
            rescues[rows[retry]] += 1
            stall[rows[retry]] = 0
            status[rows[st_ & ~retry]] = NOT_CONVERGED
            done[rows[st_ & ~retry]] = True
        if max_evals is not None:
            over = np.flatnonzero(~done & (evals >= cap))
            status[over] = NOT_CONVERGED
            done[over] = True
    # polish: Newton converges quadratically, so a step or two more reaches rounding level
    for _ in range(2 if polish else 0):
        sc = scaled_of(R, J, W, floor)
        cand = np.flatnonzero((status == OK) & (np.max(sc, axis=1, initial=0.0) <= tol))
        if cand.size == 0:
            break
        Jc = J.take(cand)
        dw = Jc.newton(R[cand])
        fin = np.isfinite(dw).all(1)
        cand, dw = cand[fin], dw[fin]
        if cand.size == 0:
            break
        rs = _row_scale(J.take(cand), W[cand], floor[cand])
        Wt = W[cand] + dw
        Rt, Jt = ev(Wt, cand)
        evals[cand] += 1
        with np.errstate(all="ignore"):
            better = (np.isfinite(Rt).all(1) & Jt.finite()
                      & (np.linalg.norm(Rt / rs, axis=1) < np.linalg.norm(R[cand] / rs, axis=1)))
        if not better.any():
            break
        rows = cand[better]
        W[rows], R[rows] = Wt[better], Rt[better]
        J.put(rows, Jt.take(better))
    sc = scaled_of(R, J, W, floor)
    sc = np.where(np.isfinite(sc), sc, np.inf)
    worst = np.max(sc, axis=1, initial=0.0)
    status[(status == OK) & (worst > max(tol, _ACCEPT))] = NOT_CONVERGED
    return NewtonResult(W, R, J.J if isinstance(J, _Dense) else J.mats, status, worst, sc, iters, evals)


@dataclass
class TransientResult:
    """What :func:`pseudo_transient` returns (one point)."""

    w: np.ndarray          # the last iterate
    worst: float           # its largest scaled residual
    iterations: int        # accepted pseudo-time steps
    reached: bool          # worst <= the hand-over level
    pseudo_time: float     # the pseudo-time covered (s)


def pseudo_transient(evaluate: Callable, w0, nx: int, *, handover: float = 1e-6, max_iter: int = 2000,
                     floor=None) -> TransientResult:
    """Pseudo-transient continuation toward the steady state that the dynamics approach from ``w0``.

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
    Anal. 35, 1998).

    Parameters
    ----------
    evaluate : callable
        ``evaluate(w) -> (r, J)`` with J a scipy.sparse matrix.
    w0 : (n,) array
        Start values, states first.
    nx : int
        The number of state rows (the rest are algebraic).
    handover : float
        Stop once the largest scaled residual |r_i| / Σ_j |J_ij| size_j is
        below this (the caller finishes with :func:`newton`).
    max_iter : int
        Pseudo-time steps allowed.
    floor : (n,) array, optional
        Absolute sizes as in :func:`newton` (default: |w0|, 1 where w0 = 0).

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> ev = lambda w: (np.array([1.0 - w[0] ** 3]), sp.csc_matrix([[-3.0 * w[0] ** 2]]))
    >>> res = pseudo_transient(ev, np.array([0.0]), 1, handover=1e-12)
    >>> res.reached, round(float(res.w[0]), 9)
    (True, 1.0)
    """
    w = np.array(w0, dtype=float)
    n = w.size
    floor = np.where(w != 0, np.abs(w), 1.0) if floor is None else np.asarray(floor, dtype=float)
    floor = np.where(floor > 0, floor, 1.0)
    D = sp.diags(np.r_[np.ones(nx), np.zeros(n - nx)]).tocsc()

    def worst_scaled(r, J, w):
        rs = abs(J) @ np.maximum(np.abs(w), floor)
        rs = np.where(np.isfinite(rs) & (rs > 0), rs, 1.0)
        return float(np.max(np.abs(r) / rs, initial=0.0))

    # a transient that runs away meets non-finite values: those steps are refused, not warned about
    with np.errstate(all="ignore"):
        r, J = evaluate(w)
        J = sp.csc_matrix(J)
        worst = worst_scaled(r, J, w)
        size = np.maximum(np.abs(w), floor)
        rate = (abs(J[:nx]) @ size) / size[:nx] if nx else np.zeros(0)
        rate = rate[np.isfinite(rate)]
        delta = 0.1 / float(np.max(rate)) if rate.size and np.max(rate) > 0 else 1e-3
        t, it, tries = 0.0, 0, 0
        while it < max_iter and tries < 2 * max_iter and worst > handover and np.isfinite(worst) and delta > 1e-300:
            tries += 1
            try:
                dw = spla.splu((D / delta - J).tocsc()).solve(r)
            except RuntimeError:        # exactly singular (a step too long at a fold): a shorter one
                dw = np.full(n, np.nan)
            change = float(np.max(np.abs(dw) / np.maximum(np.abs(w), floor), initial=0.0))
            ok = bool(np.isfinite(change) and change <= 1.0)
            if ok:
                rt, Jt = evaluate(w + dw)
                Jt = sp.csc_matrix(Jt)
                ok = bool(np.all(np.isfinite(rt)) and np.all(np.isfinite(Jt.data)))
            if not ok:
                delta *= 0.25
                continue
            w, r, J, t, it = w + dw, rt, Jt, t + delta, it + 1
            worst = worst_scaled(r, J, w)
            if change < 0.1:
                delta *= 2.0
    return TransientResult(w, worst, it, bool(worst <= handover), t)


def newton_dense_or_sparse(n: int) -> bool:
    """True where a single solve should use scipy.sparse (large models)."""
    return n > _DENSE_MAX


def failure_report(equations: Sequence[str], scaled: np.ndarray, residual: np.ndarray, k: int = 3) -> str:
    """'equation a (scaled residual 1e-3), …': the ``k`` worst equations of one point."""
    res = np.nan_to_num(np.asarray(scaled, dtype=float), nan=np.inf)
    order = np.argsort(-res, kind="stable")[:k]
    return ", ".join(f"{equations[i]} (scaled residual {res[i]:.2e}, residual {residual[i]:.2e})" for i in order)


# -- index-1 elimination --------------------------------------------------------------------

def index1_condition(S) -> np.ndarray:
    """Condition numbers of dg/dz (batched dense: 2-norm; scipy.sparse: a 1-norm estimate)."""
    if sp.issparse(S):
        n = S.shape[0]
        if n == 0:
            return np.float64(1.0)
        try:
            lu = spla.splu(S.tocsc())
        except RuntimeError:
            return np.float64(np.inf)
        inv = spla.LinearOperator(S.shape, matvec=lu.solve, rmatvec=lambda v: lu.solve(v, trans="T"),
                                  dtype=float)
        with np.errstate(all="ignore"):
            c = spla.onenormest(S) * spla.onenormest(inv)
        return np.float64(c if np.isfinite(c) else np.inf)
    S = np.asarray(S)
    if S.shape[-1] == 0:
        return np.ones(S.shape[:-2])
    with np.errstate(all="ignore"):
        try:
            c = np.linalg.cond(S)
        except np.linalg.LinAlgError:
            c = np.full(S.shape[:-2], np.inf)
    return np.where(np.isfinite(c), c, np.inf)


def schur(P, Q, R, S, *, cond_max: float = COND_MAX):
    """The index-1 elimination ``P − Q S⁻¹ R`` and where it is defined.

    Batched over leading axes for dense arrays (S: (..., nz, nz)); for
    scipy.sparse blocks (one system), ``S⁻¹ R`` is a sparse LU solve and the
    result dense. Returns ``(X, ok)``: ``ok`` False where cond(S) >
    ``cond_max`` (those X are NaN).
    """
    if sp.issparse(S) or sp.issparse(P):
        Pd = P.toarray() if sp.issparse(P) else np.asarray(P)
        if S.shape[0] == 0:
            return Pd, True
        cond = index1_condition(S)
        if not (cond <= cond_max):
            return np.full(Pd.shape, np.nan), False
        Rd = R.toarray() if sp.issparse(R) else np.asarray(R)
        K = spla.splu(sp.csc_matrix(S)).solve(Rd) if Rd.size else np.zeros(Rd.shape)
        K = K.reshape(Rd.shape)
        return Pd - (Q @ K if sp.issparse(Q) else np.asarray(Q) @ K), True
    P, Q, R, S = (np.asarray(a) for a in (P, Q, R, S))
    if S.shape[-1] == 0:
        return P.copy(), np.ones(P.shape[:-2], dtype=bool)
    ok = index1_condition(S) <= cond_max
    X = np.full(np.broadcast_shapes(P.shape, (Q @ R).shape), np.nan, dtype=np.result_type(P, Q, R, S))
    if np.ndim(ok) == 0:
        if ok:
            X = P - Q @ np.linalg.solve(S, R)
        return X, bool(ok)
    if ok.any():
        X[ok] = P[ok] - Q[ok] @ np.linalg.solve(S[ok], R[ok])
    return X, ok


# -- modes and decrements -------------------------------------------------------------------

def decrements(eig) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eig with near-real roots snapped real, frequency in Hz, decrement δ = −Re λ / f), batched by rows.

    A root with |Im λ| ≤ 1e-12 max(1, max |λ| of its row) is real; a real
    root's decrement is +inf if it decays, −inf if it grows (0 at λ = 0).
    """
    eig = np.atleast_2d(np.asarray(eig, dtype=complex))
    finite = np.isfinite(eig)
    mag = np.where(finite, np.abs(eig), 0.0)
    scale = np.maximum(1.0, mag.max(axis=1, keepdims=True, initial=0.0))
    im = np.where(np.abs(eig.imag) <= 1e-12 * scale, 0.0, eig.imag)
    re = eig.real
    freq = im / (2 * np.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        dec = np.where(freq != 0, -re / np.where(freq != 0, freq, 1.0),
                       np.where(re < 0, np.inf, np.where(re > 0, -np.inf, 0.0)))
    return re + 1j * im, freq, dec


def band_metrics(eig: np.ndarray, f_max: float):
    """(margin, least-damped eigenvalue) per row: the smallest decrement over the modes 0 ≤ f ≤ f_max.

    Ties (e.g. several decaying real roots, δ = +inf) go to the rightmost root.
    """
    eig = np.asarray(eig, dtype=complex)
    N = eig.shape[0]
    if eig.shape[1] == 0:
        return np.full(N, np.nan), np.full(N, np.nan + 1j * np.nan)
    snapped, freq, dec = decrements(eig)
    inband = np.isfinite(eig) & (freq >= 0) & (freq <= f_max)
    dec = np.where(inband, dec, np.nan)
    has = inband.any(axis=1)
    key = np.where(inband, dec, np.inf)
    key_tie = np.where(inband, -eig.real, np.inf)
    order = np.lexsort((key_tie, key), axis=-1)[:, 0]
    rows = np.arange(N)
    margin = np.where(has, dec[rows, order], np.nan)
    least = np.where(has, eig[rows, order], np.nan + 1j * np.nan)
    return margin, least


# -- the response protocol ------------------------------------------------------------------

def transfer_matrix(M, Rin, C, D) -> np.ndarray:
    """W(λ) = C M(λ)⁻¹ R(λ) + D for a batch of λ: (N, n, n), (N, n, nu), (ny, n), (ny, nu) → (N, ny, nu)."""
    M = np.asarray(M, dtype=complex)
    Rin = np.asarray(Rin, dtype=complex)
    N, n = M.shape[0], M.shape[-1]
    nu = Rin.shape[-1]
    C = np.asarray(C, dtype=complex).reshape(-1, n)
    D = np.asarray(D, dtype=complex).reshape(C.shape[0], nu)
    if n == 0:
        return np.broadcast_to(D, (N,) + D.shape).copy()
    X = np.linalg.solve(M, np.broadcast_to(Rin, (N, n, nu)))
    return np.einsum("on,knu->kou", C, X) + D[None]


# -- consistent algebraic values -------------------------------------------------------------

def consistent_z(s, x, z_guess, u, p, d=None, *, tol: float = 1e-10, max_iter: int = 50) -> np.ndarray:
    """Solve g(x, z, u, p, d) = 0 for z with :func:`newton` (the delays ``d`` given, default 0).

    Raises
    ------
    ConvergenceError
        Naming the worst equations.

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> m = Model("a"); x = m.state("x", 2.0); z = m.algebraic("z", 1.0)
    >>> m.ode(x, -z); m.alg(z**2 - x)
    >>> consistent_z(m.system(), [2.0], [1.0], [], []).round(6).tolist()
    [1.414214]
    """
    from .errors import ConvergenceError
    z = np.asarray(z_guess, dtype=float).ravel().copy()
    if s.nz == 0:
        return z
    d = np.zeros(s.nd) if d is None else np.asarray(d, dtype=float).ravel()
    G = kernels(s).algebraic

    def evaluate(Z, rows):
        out = [G(x, zk, u, p, d) for zk in Z]
        return (np.stack([np.asarray(r.full()).ravel() for r, _ in out]),
                np.stack([np.asarray(J.full()) for _, J in out]))

    res = newton(evaluate, z[None], tol=tol, max_iter=max_iter)
    if res.status[0] != OK:
        names = [f"equation {n!r}" for n in s.g_names]
        raise ConvergenceError(f"model {s.name!r}: the algebraic equations have no solution near the start values "
                               f"(worst: {failure_report(names, res.scaled[0], res.R[0], k=2)}); give better start "
                               "values of the algebraic variables")
    return res.W[0]

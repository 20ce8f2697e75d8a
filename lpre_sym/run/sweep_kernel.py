"""The picklable numerical kernel of a sweep: a chunk of points to steady states, eigenvalues and status.

Everything a chunk needs travels without the model: the core's residual
kernel (:class:`lpre_sym.core.kernels.ResidualKernel`, CasADi Functions as
``serialize()`` strings) and arrays. The damped Newton of the numerical core
(:func:`lpre_sym.core.newton.newton`, the one ``steady_state`` runs with N = 1)
runs on all of a chunk's points at once; the state matrices come from the
core's index-1 elimination, their eigenvalues from batched numpy.
"""

from __future__ import annotations

import copy
from typing import Mapping, Optional, Tuple

import casadi as ca
import numpy as np

from ..analysis.auto import approximate
from ..analysis.steady import _input_vector
from ..core.kernels import ResidualKernel, kernels
from ..core.linalg import schur
from ..core.memo import memo
from ..core.newton import newton
from ..errors import DelayError
from ..results.sweep import _EXECUTOR_FAILED, _NONFINITE_JAC, _OK, _SINGULAR_GZ

__all__ = []

_MIN_EVALS = 16  # the floor of the per-point evaluation cap: more than an iteration with a full line search


class _Kernel(ResidualKernel):
    """Everything a chunk needs, without the model: the core's residual kernel and arrays.

    Pickles as ``Function.serialize()`` strings (:class:`lpre_sym.core.kernels.ResidualKernel`);
    the mapped Functions are rebuilt lazily in the process that evaluates them.
    """

    def __init__(self, F: ca.Function, *, nx: int, nz: int, w0, u0, p0, cols, tol: float,
                 max_iter: int, linear: bool, n_threads: int):
        super().__init__(F, nx, nz, n_threads)
        self.w0 = np.asarray(w0, dtype=float)
        self.u0 = np.asarray(u0, dtype=float)
        self.p0 = np.asarray(p0, dtype=float)
        self.cols = list(cols)  # per point column: ("p" | "u", index)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.linear = bool(linear)
        self.max_evals = self._nominal_cost()

    def _nominal_cost(self) -> Optional[int]:
        """The Newton evaluation cap per point: 3 × what the model's nominal point (its start
        values, default parameters and inputs) needs to converge, at least _MIN_EVALS
        evaluations; None (no cap) if the nominal point does not converge."""
        floor = np.where(self.w0 != 0, np.abs(self.w0), 1.0)
        res = newton(lambda Wk, rows: self.evaluate(Wk, self.u0[None], self.p0[None]), self.w0[None],
                     tol=self.tol, max_iter=self.max_iter, floor=floor, polish=False)
        return max(3 * int(res.evaluations[0]), _MIN_EVALS) if res.status[0] == _OK else None

    def single_threaded(self) -> "_Kernel":
        k = copy.copy(self)
        k.n_threads = 1
        k._maps = {}
        return k

    def full_inputs(self, Q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(U, P) rows for points Q (npoints, ncols)."""
        N = Q.shape[0]
        U = np.tile(self.u0, (N, 1))
        P = np.tile(self.p0, (N, 1))
        for j, (kind, i) in enumerate(self.cols):
            (U if kind == "u" else P)[:, i] = Q[:, j]
        return U, P


def _newton(k: _Kernel, W, U, P):
    """The core's damped Newton (:func:`lpre_sym.core.newton.newton`) on every row at once; the
    size floor of each unknown comes from the model's start values, as in steady_state."""
    floor = np.where(k.w0 != 0, np.abs(k.w0), 1.0)
    res = newton(lambda Wk, rows: k.evaluate(Wk, U[rows], P[rows]), W, tol=k.tol, max_iter=k.max_iter,
                 floor=floor, polish=False, max_evals=getattr(k, "max_evals", None))
    worst_eq = np.argmax(np.nan_to_num(res.scaled, nan=np.inf), axis=1) if W.shape[1] else np.zeros(len(W), int)
    return res.W, res.R, res.J, res.status, res.worst, res.iterations, worst_eq


def _nearest(Qn, solved, targets):
    """Index (into rows of Qn) of the nearest solved row for each target row."""
    S = Qn[solved]
    best = np.empty(targets.size, dtype=int)
    for lo in range(0, targets.size, 512):  # bounded memory, vectorised per block
        T = Qn[targets[lo:lo + 512]]
        d = ((T[:, None, :] - S[None, :, :]) ** 2).sum(-1)
        best[lo:lo + 512] = solved[np.argmin(d, axis=1)]
    return best


def _sort_rows(ev):
    order = np.lexsort((-ev.imag, -ev.real), axis=-1)
    return np.take_along_axis(ev, order, axis=-1)


def _run_chunk(k: _Kernel, Q: np.ndarray, scale: np.ndarray, W0: Optional[np.ndarray] = None) -> dict:
    """Steady states, state matrices' eigenvalues and status for the points Q of one chunk."""
    Q = np.asarray(Q, dtype=float)
    N = Q.shape[0]
    U, P = k.full_inputs(Q)
    W = np.tile(k.w0, (N, 1)) if W0 is None else np.array(W0, dtype=float)
    W, R, J, status, worst, iters, worst_eq = _newton(k, W, U, P)
    # retry failures from the nearest solved point, while that helps
    Qn = Q / scale
    for _ in range(8):
        failed = np.flatnonzero(status != _OK)
        solved = np.flatnonzero(status == _OK)
        if failed.size == 0 or solved.size == 0:
            break
        src = _nearest(Qn, solved, failed)
        W2, R2, J2, st2, wo2, it2, _ = _newton(k, W[src], U[failed], P[failed])
        fixed = st2 == _OK
        if not fixed.any():
            break
        rows = failed[fixed]
        W[rows], R[rows], J[rows], status[rows] = W2[fixed], R2[fixed], J2[fixed], _OK
        worst[rows], iters[rows] = wo2[fixed], iters[rows] + it2[fixed]
    nx = k.nx
    eig = np.full((N, nx), np.nan + 1j * np.nan)
    ok = np.flatnonzero(status == _OK)
    if k.linear and ok.size and nx:
        Jo = J[ok]
        finite = np.isfinite(Jo).all((1, 2))
        status[ok[~finite]] = _NONFINITE_JAC
        ok, Jo = ok[finite], Jo[finite]
        A, regular = schur(Jo[:, :nx, :nx], Jo[:, :nx, nx:], Jo[:, nx:, :nx], Jo[:, nx:, nx:])
        status[ok[~regular]] = _SINGULAR_GZ
        ok, A = ok[regular], A[regular]
        if ok.size:
            eig[ok] = _sort_rows(np.linalg.eigvals(A).astype(complex))
    elif k.linear and nx == 0:
        eig = np.zeros((N, 0), dtype=complex)
    return dict(W=W, status=status, residual=worst, iterations=iters, eigenvalues=eig, worst_eq=worst_eq)


def _build_kernel(system, cols, *, tol, max_iter, linear, inputs, n_threads):

    F = kernels(system).steady_dense
    u0 = _input_vector(system, inputs)
    return _Kernel(F, nx=system.nx, nz=system.nz, w0=np.concatenate([system.x0, system.z0]), u0=u0,
                   p0=system.p0, cols=cols, tol=tol, max_iter=max_iter, linear=linear, n_threads=n_threads)


def _cached_kernel(model, s0, approx, f_max, cols, *, tol, max_iter, linear, inputs, n_threads):
    """The kernel and the approximated system, cached on the frozen system (until the model changes)."""
    if isinstance(approx, Mapping):
        akey = tuple(sorted((str(k), str(v)) for k, v in approx.items()))
    else:
        akey = approx
    auto = "auto" in repr(akey)  # "auto" picks approximants by f_max
    key = (akey, float(f_max) if auto else None, tuple(cols), float(tol), int(max_iter), linear,
           tuple(sorted((inputs or {}).items())), n_threads)
    try:
        hash(key)
    except TypeError:  # unhashable input values: no memo
        return _new_kernel(model, s0, approx, f_max, cols, tol=tol, max_iter=max_iter, linear=linear,
                           inputs=inputs, n_threads=n_threads)
    return memo(s0, "sweep.kernels", key, lambda: _new_kernel(
        model, s0, approx, f_max, cols, tol=tol, max_iter=max_iter, linear=linear, inputs=inputs,
        n_threads=n_threads), 16)


def _new_kernel(model, s0, approx, f_max, cols, *, tol, max_iter, linear, inputs, n_threads):
    """(the kernel, the approximated system) of a sweep."""
    if approx is not None and s0.nd:
        work = approximate(model, approx, f_max=f_max)
        if work.system().nd:
            raise DelayError(f"sweep: the scheme {approx!r} keeps delay(s) {', '.join(work.system().d_names)} "
                             "exact; approximate every delay (or use exact=True without approx)")
    else:
        work = model
    sw = work.system()
    kernel = _build_kernel(sw, cols, tol=tol, max_iter=max_iter, linear=linear, inputs=inputs, n_threads=n_threads)
    return kernel, sw


def _lost_chunk(kernel, n: int) -> dict:
    """A chunk's result for n points the executor lost: NaN rows, status 'executor failed'."""
    nw = kernel.nx + kernel.nz
    return dict(W=np.full((n, nw), np.nan), status=np.full(n, _EXECUTOR_FAILED, dtype=int),
                residual=np.full(n, np.nan), iterations=np.zeros(n, dtype=int),
                eigenvalues=np.full((n, kernel.nx), np.nan + 1j * np.nan), worst_eq=np.zeros(n, dtype=int))


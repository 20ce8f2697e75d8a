"""The picklable numerical kernel of a sweep: a chunk of points to steady states, eigenvalues and status.

Everything a chunk needs travels without the model: the core's residual
kernels (:class:`lpre_sym.core.kernels.ResidualKernel`, CasADi Functions as
``serialize()`` strings) and arrays. Every point's steady state is what
:func:`lpre_sym.steady_state` computes there: the core's steady-state
procedure (:func:`lpre_sym.core.newton.steady`: Newton from the model's start
values, the pseudo-transient fallback where it fails), on the model's own
equations (delays equal to their expressions), run on all of a chunk's
points at once, each point independent of the others. With approximated
delays the approximants' states are then set at rest (ξ = −A⁻¹B e of the
delayed expression e there, the start rule of the delay replacement), and
the approximated model's Jacobian there gives the state matrix: the core's
index-1 elimination, its eigenvalues from batched numpy.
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
from ..core.newton import steady
from ..delays.approximants import approximant
from ..errors import DelayError
from ..results.sweep import _EXECUTOR_FAILED, _NONFINITE_JAC, _OK, _SINGULAR_GZ

__all__ = []


class _Rest:
    """The approximated system's unknowns from the model's steady state: where each of the model's unknowns
    goes, and each approximant state as ξ_unit · e_k (its link at rest for the delayed expression e_k)."""

    def __init__(self, s0, sw, specs):
        names = list(sw.x_names) + list(sw.z_names)
        self.n = len(names)
        self.nx = sw.nx
        self.model_pos = np.array([names.index(n) for n in list(s0.x_names) + list(s0.z_names)], dtype=int)
        pos, delay, unit = [], [], []
        for k, d in enumerate(s0.d_names):
            A, B, _, _ = (np.asarray(v, dtype=float) for v in approximant(specs[d]).realization())
            nk = A.shape[0]
            xi_unit = np.linalg.lstsq(A, -B.reshape(nk), rcond=None)[0] if nk else np.zeros(0)
            for i in range(nk):
                pos.append(names.index(f"{d}.x{i + 1}"))
                delay.append(k)
                unit.append(float(xi_unit[i]))
        self.pos, self.delay, self.unit = np.array(pos, int), np.array(delay, int), np.array(unit)
        missing = sorted(set(range(self.n)) - set(self.model_pos) - set(self.pos))
        if missing:
            raise DelayError(f"sweep: the approximated model has unknowns {[names[i] for i in missing]} that are "
                             "neither the model's nor an approximant's states")
        self.E = kernels(s0).delayed_at_rest   # (x, z, u, p) -> the delayed expressions, every delay at rest
        self.nx0 = s0.nx

    def __getstate__(self):
        state = dict(self.__dict__)
        state["E"] = self.E.serialize()
        return state

    def __setstate__(self, state):
        state = dict(state)
        state["E"] = ca.Function.deserialize(state["E"])
        self.__dict__.update(state)

    def unknowns(self, W, U, P) -> np.ndarray:
        """(N, n) unknowns of the approximated system at the model's steady states W (N, nx0 + nz0)."""
        N = W.shape[0]
        Wa = np.zeros((N, self.n))
        Wa[:, self.model_pos] = W
        if self.pos.size and N:
            e = np.asarray(self.E.map(N)(W[:, :self.nx0].T, W[:, self.nx0:].T, U.T, P.T)).reshape(-1, N).T
            Wa[:, self.pos] = e[:, self.delay] * self.unit
        return Wa


class _Kernel(ResidualKernel):
    """Everything a chunk needs, without the model: the model's residual kernel (the steady state), the
    approximated model's (its linearisation) and the approximants' states at rest.

    Pickles as ``Function.serialize()`` strings (:class:`lpre_sym.core.kernels.ResidualKernel`);
    the mapped Functions are rebuilt lazily in the process that evaluates them.
    """

    def __init__(self, F: ca.Function, *, nx: int, nz: int, w0, u0, p0, cols, tol: float,
                 max_iter: int, linear: bool, n_threads: int, approx: Optional[ResidualKernel] = None,
                 rest: Optional[_Rest] = None):
        super().__init__(F, nx, nz, n_threads)
        self.w0 = np.asarray(w0, dtype=float)
        self.u0 = np.asarray(u0, dtype=float)
        self.p0 = np.asarray(p0, dtype=float)
        self.cols = list(cols)  # per point column: ("p" | "u", index)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.linear = bool(linear)
        self.approx = approx    # the approximated model's residual kernel (None: the model's own)
        self.rest = rest

    def single_threaded(self) -> "_Kernel":
        k = copy.copy(self)
        k.n_threads = 1
        k._maps = {}
        if k.approx is not None:
            k.approx = copy.copy(k.approx)
            k.approx.n_threads = 1
            k.approx._maps = {}
        return k

    @property
    def n_out(self) -> Tuple[int, int]:
        """(states, unknowns) of the system whose eigenvalues and steady states the sweep reports."""
        return (self.approx.nx, self.approx.n) if self.approx is not None else (self.nx, self.n)

    def full_inputs(self, Q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(U, P) rows for points Q (npoints, ncols)."""
        N = Q.shape[0]
        U = np.tile(self.u0, (N, 1))
        P = np.tile(self.p0, (N, 1))
        for j, (kind, i) in enumerate(self.cols):
            (U if kind == "u" else P)[:, i] = Q[:, j]
        return U, P


def _sort_rows(ev):
    order = np.lexsort((-ev.imag, -ev.real), axis=-1)
    return np.take_along_axis(ev, order, axis=-1)


_EIG_BLOCK = 256   # points per block of the state matrices' elimination and eigenvalues (each point on its own)


def _eigen_block(Jo, rows, nx, status, eig) -> None:
    """The state matrices' eigenvalues at the points ``rows`` (converged) from their Jacobians ``Jo`` (one per
    row), into ``eig``; a non-finite Jacobian or a singular dg/dz marks its point's ``status``."""
    finite = np.isfinite(Jo).all((1, 2))
    if not finite.all():
        status[rows[~finite]] = _NONFINITE_JAC
        rows, Jo = rows[finite], Jo[finite]
    A, regular = schur(Jo[:, :nx, :nx], Jo[:, :nx, nx:], Jo[:, nx:, :nx], Jo[:, nx:, nx:])
    del Jo
    if not np.all(regular):
        status[rows[~regular]] = _SINGULAR_GZ
        rows, A = rows[regular], A[regular]
    if rows.size:
        eig[rows] = _sort_rows(np.linalg.eigvals(A).astype(complex))


def _run_chunk(k: _Kernel, Q: np.ndarray, scale=None, W0=None) -> dict:
    """Steady states, state matrices' eigenvalues and status for the points Q of one chunk.

    Every point starts from the model's start values (``scale`` and ``W0`` are accepted for the
    executors' calling convention and not used: no point's answer depends on another's).
    """
    if W0 is not None:
        raise TypeError("_run_chunk: every point starts from the model's start values; W0 is not accepted")
    Q = np.asarray(Q, dtype=float)
    N = Q.shape[0]
    U, P = k.full_inputs(Q)
    floor = np.where(k.w0 != 0, np.abs(k.w0), 1.0)   # as steady_state: the sizes of the start values
    res = steady(lambda Wk, rows: k.evaluate(Wk, U[rows], P[rows]), np.tile(k.w0, (N, 1)), k.nx, tol=k.tol,
                 max_iter=k.max_iter, floor=floor)
    status, J = res.status.copy(), res.J
    W = np.where((status == _OK)[:, None], res.W, np.nan)   # no steady state: no values (the residual says how far)
    worst_eq = np.argmax(np.nan_to_num(res.scaled, nan=np.inf), axis=1) if W.shape[1] else np.zeros(N, int)
    if k.approx is not None and k.rest is not None:
        Wa = np.full((N, k.approx.n), np.nan)
        ok = np.flatnonzero(status == _OK)
        if ok.size == N:   # every point converged (the usual case): no copies of the rows
            Wa = k.rest.unknowns(W, U, P)
        elif ok.size:
            Wa[ok] = k.rest.unknowns(W[ok], U[ok], P[ok])
        W = Wa

        def jac(rows):   # the approximated model's Jacobians at these points, block by block
            return k.approx.evaluate(Wa[rows], U[rows], P[rows])[1]
    else:
        def jac(rows):
            return J[rows]
    nx = k.n_out[0]
    eig = np.full((N, nx), np.nan + 1j * np.nan)
    ok = np.flatnonzero(status == _OK)
    if k.linear and ok.size and nx:
        for a in range(0, ok.size, _EIG_BLOCK):   # by blocks of rows: the Jacobians' and the elimination's
            rows = ok[a:a + _EIG_BLOCK]            # temporaries stay those of a block (each point on its own)
            _eigen_block(jac(rows), rows, nx, status, eig)
    elif k.linear and nx == 0:
        eig = np.zeros((N, 0), dtype=complex)
    return dict(W=W, status=status, residual=res.worst, iterations=res.iterations, eigenvalues=eig,
                worst_eq=worst_eq)


def _build_kernel(system, cols, *, tol, max_iter, linear, inputs, n_threads, approx_system=None, specs=None):
    """The kernel of the model's steady state (``system``) and, given, of the linearisation of the
    approximated model (``approx_system``, its spec per delay ``specs``)."""
    F = kernels(system).steady_dense
    u0 = _input_vector(system, inputs)
    approx = rest = None
    if approx_system is not None:
        approx = kernels(approx_system).residual_kernel(n_threads)
        rest = _Rest(system, approx_system, specs)
    return _Kernel(F, nx=system.nx, nz=system.nz, w0=np.concatenate([system.x0, system.z0]), u0=u0,
                   p0=system.p0, cols=cols, tol=tol, max_iter=max_iter, linear=linear, n_threads=n_threads,
                   approx=approx, rest=rest)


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
    work = model
    if approx is not None and s0.nd:
        work = approximate(model, approx, f_max=f_max)
        if work.system().nd:
            raise DelayError(f"sweep: the scheme {approx!r} keeps delay(s) {', '.join(work.system().d_names)} "
                             "exact; approximate every delay (or use exact=True without approx)")
    sw = work.system()
    approximated = work is not model
    kernel = _build_kernel(s0, cols, tol=tol, max_iter=max_iter, linear=linear, inputs=inputs, n_threads=n_threads,
                           approx_system=sw if approximated else None,
                           specs=dict(work.meta["approximation"]) if approximated else None)
    return kernel, sw


def _lost_chunk(kernel, n: int) -> dict:
    """A chunk's result for n points the executor lost: NaN rows, status 'executor failed'."""
    nx, nw = kernel.n_out
    return dict(W=np.full((n, nw), np.nan), status=np.full(n, _EXECUTOR_FAILED, dtype=int),
                residual=np.full(n, np.nan), iterations=np.zeros(n, dtype=int),
                eigenvalues=np.full((n, nx), np.nan + 1j * np.nan), worst_eq=np.zeros(n, dtype=int))

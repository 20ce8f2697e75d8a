"""Stability maps: steady state, linearisation and eigenvalues over many points.

:func:`sweep` evaluates a model at every point of a parameter grid (or an
explicit list of points) without a Python loop per point:

1. the delays are replaced once, symbolically (:func:`lpre_sym.approximate`),
   so a delay given as a parameter expression stays a parameter;
2. one CasADi Function gives the steady-state residual [f; g] and its
   Jacobian as functions of (w = [x; z], u, p); ``Function.map(N, "thread")``
   evaluates it over a chunk of points, and the damped Newton iteration of
   the numerical core (``_numerics.newton``, the one ``steady_state`` runs
   with N = 1) runs on all the chunk's points at once. Points that fail from
   the model's start values are retried from the solution of their nearest
   solved neighbour;
3. the Jacobian at the solution holds the blocks f_x, f_z, g_x, g_z: the
   core's index-1 elimination A = f_x − f_z g_z⁻¹ g_x (``_numerics.schur``)
   and the eigenvalues are batched numpy on stacked (N, n, n) arrays.

Chunks of points are independent tasks, so ``executor=`` can spread them over
a ``concurrent.futures`` executor or a ``dask.distributed.Client``; the CasADi
Functions travel as ``Function.serialize()`` strings (SX expressions do not
pickle), the model itself is never shipped. A chunk's result does not depend
on where it runs, so a distributed sweep equals the local one.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ._io import atomic_write
from ._numerics import (NEWTON_FAILED, NONFINITE_START, NOT_CONVERGED, OK, ResidualKernel, band_metrics,
                        check_budget, check_tolerance, kernels, newton, schur)
from .errors import (ConvergenceError, DelayError, ExecutorError, ModelError, OutputExistsError, SpecError,
                     SpectrumError, suggest)
from .errors import ArgumentTypeError, check_int, check_real
from .model import Model

__all__ = ["sweep", "SweepResult", "sweep_cli_args", "DEFAULT_CHUNK_SIZE"]

#: Points per task. Fixed (not derived from the machine) so that a sweep's
#: result does not depend on where it runs: the neighbour warm start stays
#: within a chunk.
DEFAULT_CHUNK_SIZE = 1024

_MAX_ITER = 100
_MIN_EVALS = 16  # the floor of the per-point evaluation cap: more than an iteration with a full line search
MAX_POINTS = 10**7   # default most points of one sweep (max_points=, --max-points)


def _check_points(n, max_points, what, option):
    """Refuse, before any allocation, more than ``max_points`` points."""
    if n > max_points:
        raise SpecError(f"sweep: {what} has {n:.4g} points, more than max_points = {max_points:.4g}: use fewer "
                        f"values per axis, or raise the limit with {option}")


# failure codes of a point (SweepResult.status): the core Newton's, then the linearisation's
_OK, _NONFINITE_START, _NEWTON_FAILED, _NOT_CONVERGED = OK, NONFINITE_START, NEWTON_FAILED, NOT_CONVERGED
_SINGULAR_GZ, _NONFINITE_JAC, _EXACT_FAILED, _EXECUTOR_FAILED = 4, 5, 6, 7
_REASONS = {
    _OK: "ok",
    _NONFINITE_START: "the equations are not finite at the start values",
    _NEWTON_FAILED: "the Newton step or line search failed (singular Jacobian or non-finite residual)",
    _NOT_CONVERGED: "Newton did not reach the residual tolerance",
    _SINGULAR_GZ: "the algebraic Jacobian dg/dz is singular at the steady state (not index 1 there)",
    _NONFINITE_JAC: "the Jacobian is not finite at the steady state",
    _EXACT_FAILED: "the exact spectrum could not be computed",
    _EXECUTOR_FAILED: "the executor failed on this point's chunk (a worker died or the task was lost)",
}


# -- the picklable numerical kernel ------------------------------------------------

class _Kernel(ResidualKernel):
    """Everything a chunk needs, without the model: the core's residual kernel and arrays.

    Pickles as ``Function.serialize()`` strings (:class:`lpre_sym._numerics.ResidualKernel`);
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
    """The core's damped Newton (:func:`lpre_sym._numerics.newton`) on every row at once; the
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
    nx, nz = k.nx, k.nz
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


# -- inputs: grids, points, names ---------------------------------------------------

def _as_values(name, vals) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(vals, dtype=float))
    except (TypeError, ValueError):
        raise ModelError(f"sweep: the values of {name!r} must be numbers, got {vals!r}") from None
    if arr.ndim != 1:
        raise ModelError(f"sweep: the values of {name!r} must be a 1-D sequence, got shape {arr.shape}")
    if arr.size == 0:
        raise ModelError(f"sweep: no values given for {name!r}; give at least one")
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][0]
        raise ModelError(f"sweep: the values of {name!r} include {bad}; give finite numbers")
    return arr


def _parse_points(grid, points, names, max_points=MAX_POINTS):
    """(names, Q (npoints, ncols), axes or None)."""
    if grid is not None and points is not None:
        raise ArgumentTypeError("sweep: give either a grid (all combinations) or points= (an explicit list), not both")
    if grid is None and points is None:
        raise ArgumentTypeError("sweep: give a grid {name: values} or points=")
    if grid is not None:
        if names is not None:
            raise ArgumentTypeError("sweep: names= goes with points= given as an array; a grid names its own axes")
        if not isinstance(grid, Mapping) or not grid:
            raise ModelError(f"sweep: the grid must be a non-empty dict {{parameter name: values}}, got {grid!r}")
        names = [str(n) for n in grid]
        axes = {n: _as_values(n, v) for n, v in zip(names, grid.values())}
        _check_points(math.prod(a.size for a in axes.values()), max_points,
                      "the grid " + " x ".join(f"{n} ({a.size})" for n, a in axes.items()), "max_points=")
        mesh = np.meshgrid(*axes.values(), indexing="ij")  # first key varies slowest
        Q = np.stack([m.ravel() for m in mesh], axis=1)
        return names, Q, axes
    if isinstance(points, Mapping):  # paired columns (e.g. Monte-Carlo samples)
        if names is not None:
            raise ArgumentTypeError("sweep: points= given as a dict names its own columns; leave out names=")
        names = [str(n) for n in points]
        cols = [_as_values(n, v) for n, v in zip(names, points.values())]
        lens = {len(c) for c in cols}
        if len(lens) != 1:
            raise ModelError("sweep: the columns of points= must have equal lengths, got "
                             + ", ".join(f"{n}: {len(c)}" for n, c in zip(names, cols)))
        return names, np.stack(cols, axis=1), None
    if isinstance(points, (list, tuple)) and points and all(isinstance(p, Mapping) for p in points):
        if names is not None:
            raise ArgumentTypeError("sweep: points= given as dicts names its own columns; leave out names=")
        names = [str(n) for n in points[0]]
        for i, p in enumerate(points):
            if set(p) != set(names):
                raise ModelError(f"sweep: point {i} sets {sorted(p)}, but point 0 sets {sorted(names)}; "
                                 "every point must set the same parameters")
        Q = np.array([[float(p[n]) for n in names] for p in points], dtype=float)
    else:
        if names is None:
            raise ArgumentTypeError("sweep: points= given as an array needs names= (one per column)")
        names = [str(n) for n in ([names] if isinstance(names, str) else names)]
        try:
            Q = np.asarray(points, dtype=float)
        except (TypeError, ValueError):
            raise ModelError("sweep: points= must be an (npoints, nparams) array of numbers") from None
        if Q.ndim == 1 and len(names) == 1:
            Q = Q[:, None]
        if Q.ndim != 2 or Q.shape[1] != len(names):
            raise ModelError(f"sweep: points= has shape {Q.shape}; expected (npoints, {len(names)}) for the "
                             f"names {names}")
    if Q.shape[0] == 0:
        raise ModelError("sweep: points= is empty; give at least one point")
    if not np.all(np.isfinite(Q)):
        i, j = np.argwhere(~np.isfinite(Q))[0]
        raise ModelError(f"sweep: point {i} has {names[j]} = {Q[i, j]}; give finite numbers")
    return names, Q, None


def _columns(model: Model, names):
    s = model.system()
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ModelError(f"sweep: {', '.join(map(repr, dup))} appear(s) twice among the swept names")
    unknown = [n for n in names if n not in s.p_names and n not in s.u_names]
    if unknown:
        pool = list(s.p_names) + list(s.u_names)
        raise ModelError(
            f"sweep: {', '.join(map(repr, unknown))} {'is' if len(unknown) == 1 else 'are'} not a parameter or "
            f"input of model {s.name!r} (parameters: {', '.join(s.p_names) or 'none'}; inputs: "
            f"{', '.join(s.u_names) or 'none'})" + suggest(unknown[0], pool))
    return [("p", s.p_names.index(n)) if n in s.p_names else ("u", s.u_names.index(n)) for n in names]


def _check_taus(model: Model, names, cols, Q):
    """Every delay must stay positive at every point (checked before any numerics)."""
    s = model.system()
    if not s.nd or not any(kind == "p" for kind, _ in cols):
        return
    ftau = kernels(s).taus
    P = np.tile(s.p0, (Q.shape[0], 1))
    for j, (kind, i) in enumerate(cols):
        if kind == "p":
            P[:, i] = Q[:, j]
    taus = np.asarray(ftau.map(Q.shape[0])(P.T)).reshape(s.nd, -1).T
    bad = ~(np.isfinite(taus) & (taus > 0))
    if bad.any():
        i, kd = np.argwhere(bad)[0]
        where = ", ".join(f"{n}={Q[i, j]:g}" for j, n in enumerate(names))
        raise DelayError(f"sweep: delay {s.d_names[kd]!r} has tau = {taus[i, kd]:g} s at point {i} ({where}); "
                         f"{int(bad.any(1).sum())} point(s) give a non-positive or non-finite delay — keep the "
                         "swept parameters where every delay is positive")


def _build_kernel(system, cols, *, tol, max_iter, linear, inputs, n_threads):
    from .steady import _input_vector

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
    cache = s0.cached("sweep.kernels", dict)  # the one memo of a frozen system
    try:
        hit = cache.get(key)
    except TypeError:  # unhashable input values: no caching
        key, hit = None, None
    if hit is not None:
        return hit
    if approx is not None and s0.nd:
        from .transform import approximate
        work = approximate(model, approx, f_max=f_max)
        if work.system().nd:
            raise DelayError(f"sweep: the scheme {approx!r} keeps delay(s) {', '.join(work.system().d_names)} "
                             "exact; approximate every delay (or use exact=True without approx)")
    else:
        work = model
    sw = work.system()
    kernel = _build_kernel(sw, cols, tol=tol, max_iter=max_iter, linear=linear, inputs=inputs, n_threads=n_threads)
    if key is not None:
        if len(cache) > 16:
            cache.clear()
        cache[key] = (kernel, sw)
    return kernel, sw


# -- executors and progress ---------------------------------------------------------

def _is_dask_client(ex) -> bool:
    mod = type(ex).__module__ or ""
    return mod.split(".")[0] == "distributed" and hasattr(ex, "scatter") and hasattr(ex, "gather")


def _progress_bar(progress, total, *, long: bool, desc: str):
    show = bool(progress) if progress is not None else (long and hasattr(sys.stderr, "isatty")
                                                         and sys.stderr.isatty())
    if not show:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is an optional extra
        if progress:
            raise ImportError("progress=True needs tqdm: pip install 'lpre_sym[progress]'") from None
        return None
    return tqdm(total=total, desc=desc, unit="pt", file=sys.stderr, leave=False)


def _lost(exc: BaseException) -> str:
    """One line for an executor's failure: its type and first line."""
    text = (str(exc).strip().splitlines() or [""])[0]
    text = text if len(text) <= 160 else text[:157] + "..."
    return f"{type(exc).__name__}" + (f": {text}" if text else "")


def _collect(futs, result):
    """Each future's value, or None and the failure (a dead worker, a lost or cancelled task)."""
    out, errors = [], {}
    for i, f in enumerate(futs):
        try:
            out.append(result(f))
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # the executor's own, whatever its library: kept as data
            out.append(None)
            errors[i] = _lost(exc)
    return out, errors


def _dispatch(kernel, chunks, scale, executor, bar):
    """The chunks' results, None for a chunk the executor lost, and {chunk index: why}."""
    if executor is None:
        out = []
        for c in chunks:
            out.append(_run_chunk(kernel, c, scale))
            if bar is not None:
                bar.update(len(c))
        return out, {}
    remote = kernel.single_threaded()  # the executor provides the parallelism
    if _is_dask_client(executor):
        from distributed import as_completed as dask_completed
        try:
            kf = executor.scatter(remote, broadcast=True)
            futs = [executor.submit(_run_chunk, kf, c, scale, pure=False) for c in chunks]
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # no worker to take the tasks
            return [None] * len(chunks), {i: _lost(exc) for i in range(len(chunks))}
        # each result is fetched as soon as it is ready: a worker that dies later takes nothing with it
        where = {f.key: i for i, f in enumerate(futs)}
        out, errors = [None] * len(futs), {}
        for f in dask_completed(futs):
            i = where[f.key]
            got, err = _collect([f], lambda g: g.result())
            out[i] = got[0]
            if err:
                errors[i] = err[0]
            if bar is not None:
                bar.update(len(chunks[i]))
        return out, errors
    if not hasattr(executor, "submit"):
        raise ArgumentTypeError(f"executor= must be a concurrent.futures executor or a dask.distributed.Client, "
                        f"got {type(executor).__name__}")
    from concurrent.futures import as_completed
    futs, refused = [], {}
    for i, c in enumerate(chunks):
        try:
            futs.append(executor.submit(_run_chunk, remote, c, scale))
        except RuntimeError as exc:  # a broken or shut-down pool refuses new tasks
            refused = {j: _lost(exc) for j in range(i, len(chunks))}
            break
    if bar is not None:
        sizes = {id(f): len(c) for f, c in zip(futs, chunks)}
        for f in as_completed(futs):
            bar.update(sizes[id(f)])
    out, errors = _collect(futs, lambda f: f.result())
    errors.update(refused)
    return out + [None] * len(refused), errors


def _lost_chunk(kernel, n: int) -> dict:
    """A chunk's result for n points the executor lost: NaN rows, status 'executor failed'."""
    nw = kernel.nx + kernel.nz
    return dict(W=np.full((n, nw), np.nan), status=np.full(n, _EXECUTOR_FAILED, dtype=int),
                residual=np.full(n, np.nan), iterations=np.zeros(n, dtype=int),
                eigenvalues=np.full((n, kernel.nx), np.nan + 1j * np.nan), worst_eq=np.zeros(n, dtype=int))


# -- the result ---------------------------------------------------------------------

_band_metrics = band_metrics  # the core's: the smallest decrement over the modes in the band, per row


@dataclass
class SweepResult:
    """A stability map: per point, the steady state, the eigenvalues and their summary.

    Attributes
    ----------
    names : list of str
        The swept parameters (or inputs), in column order.
    points : numpy.ndarray
        (npoints, nparams) values. For a grid, every combination, the first
        key varying slowest (``points.reshape(*shape, nparams)`` is the grid).
    eigenvalues : numpy.ndarray
        (npoints, nstates) complex, each row sorted by descending real part
        (then descending imaginary part); NaN rows at failed points. With
        ``exact=True`` and no ``approx``, the exact roots (upper half-plane,
        in the window) padded with NaN.
    stable : numpy.ndarray
        (npoints,) bool: converged and every eigenvalue with Re λ < 0; with
        ``exact=True`` the certified verdict of :func:`lpre_sym.stability`
        per point (no root of the exact system in the whole half-plane
        Re λ ≥ 0, not only in the window).
    converged : numpy.ndarray
        (npoints,) bool: the steady state, linearisation (and exact spectrum)
        succeeded there.
    status : numpy.ndarray
        (npoints,) int failure code, 0 where converged (:meth:`reason`).
    rightmost : numpy.ndarray
        The largest real part per point (s⁻¹).
    margin : numpy.ndarray
        The decrement δ = −Re λ / f of the least-damped mode within
        0 ≤ f ≤ f_max per point (−inf for a growing real root, +inf when the
        band holds only decaying real roots, NaN if it holds no root).
    least_damped : numpy.ndarray
        That mode's eigenvalue per point (complex, NaN where none).
    steady : numpy.ndarray
        (npoints, nx + nz) steady states, columns ``steady_names``.
    residual, iterations : numpy.ndarray
        Final scaled residual and Newton iterations per point.
    exact_eigenvalues : numpy.ndarray or None
        With ``exact=True``: (npoints, kmax) complex exact roots per point,
        padded with NaN (:meth:`exact_roots` gives row i without padding).
    axes : dict or None
        For a grid: the values of each axis, by name.
    notes : list of str
        What the run should tell the caller (chunks an executor lost).
    """

    names: List[str]
    points: np.ndarray
    eigenvalues: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    steady: np.ndarray
    steady_names: List[str]
    states: List[str]
    residual: np.ndarray
    iterations: np.ndarray
    f_max: float
    approx: Any = None
    axes: Optional[Dict[str, np.ndarray]] = None
    exact_eigenvalues: Optional[np.ndarray] = None
    model_name: str = ""
    _evaluator: Any = field(default=None, repr=False, compare=False)
    units: Dict[str, Optional[str]] = field(default_factory=dict)
    exact_stable: Optional[np.ndarray] = None
    notes: List[str] = field(default_factory=list)

    def __post_init__(self):
        ev = self.eigenvalues
        with np.errstate(invalid="ignore"):
            re = np.where(np.isfinite(ev), ev.real, -np.inf)
            self.rightmost = np.where(self.converged, re.max(axis=1, initial=-np.inf), np.nan)
            if ev.shape[1] == 0:
                self.rightmost = np.where(self.converged, -np.inf, np.nan)
        self.stable = self.converged & (np.nan_to_num(self.rightmost, nan=np.inf) < 0)
        if self.exact_stable is not None:
            # exact=True: the certified verdict on the whole half-plane (lpre_sym.stability), not the window
            self.stable = self.converged & np.asarray(self.exact_stable, dtype=bool)
        self.margin, self.least_damped = _band_metrics(ev, self.f_max)
        self.margin = np.where(self.converged, self.margin, np.nan)

    def __getstate__(self):
        # the boundary refiner holds the model (CasADi SX does not pickle): a pickled result drops it
        return {k: v for k, v in self.__dict__.items() if k != "_evaluator"}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._evaluator = None

    # -- views ------------------------------------------------------------------
    @property
    def npoints(self) -> int:
        return self.points.shape[0]

    @property
    def shape(self) -> Optional[Tuple[int, ...]]:
        """The grid's shape (len of each axis, in key order), or None for points=."""
        return None if self.axes is None else tuple(len(v) for v in self.axes.values())

    def __len__(self):
        return self.npoints

    def reason(self, i: int) -> str:
        """Why point ``i`` failed ('ok' if it did not)."""
        return _REASONS[int(self.status[i])]

    def point(self, i: int) -> Dict[str, float]:
        """Point ``i`` as {name: value}."""
        return {n: float(v) for n, v in zip(self.names, self.points[i])}

    def modes(self, i: int, f_max: Optional[float] = None):
        """The modes of point ``i`` with 0 ≤ f ≤ f_max (default: the sweep's f_max): a
        :class:`lpre_sym.linear.ModeTable` sorted by frequency. With ``exact=True`` the modes of
        the approximated model are checked against the point's exact roots: each has ``.match``
        and ``.artefact``, and the table lists the exact roots it misses."""
        from .linear import modes
        ev = self.eigenvalues[i]
        fm = self.f_max if f_max is None else f_max
        if self.exact_eigenvalues is None:
            return modes(ev[np.isfinite(ev)], fm)
        return modes(ev[np.isfinite(ev)], fm, exact=self.exact_roots(i), re_min=-10.0 * self.f_max)

    @property
    def artefacts(self) -> np.ndarray:
        """With ``exact=True``: per point, the number of the approximated model's oscillatory modes in
        0..f_max that no exact root reproduces (artefacts of the approximation); −1 where the point
        did not converge. None without exact roots."""
        if self.exact_eigenvalues is None:
            return None
        out = np.full(self.npoints, -1, dtype=int)
        for i in np.flatnonzero(self.converged):
            out[i] = sum(1 for mo in self.modes(int(i)) if mo.artefact and mo.freq > 0)
        return out

    def exact_roots(self, i: int) -> np.ndarray:
        """The exact roots of point ``i`` (``exact=True`` only), without padding."""
        if self.exact_eigenvalues is None:
            raise SpecError("this sweep was run without exact=True; rerun with exact=True for exact roots")
        ev = self.exact_eigenvalues[i]
        return ev[np.isfinite(ev)]

    def grid(self, values) -> np.ndarray:
        """Per-point ``values`` reshaped to the grid (axes in key order)."""
        if self.axes is None:
            raise SpecError("this sweep was run on points=, not a grid; it has no grid shape")
        values = np.asarray(values)
        return values.reshape(self.shape + values.shape[1:])

    # -- the stability boundary --------------------------------------------------------
    def _plane(self, param_x, param_y):
        if self.axes is None:
            raise ModelError("boundary: needs a sweep over a grid of two parameters, not points=")
        for p in (param_x, param_y):
            if p not in self.axes:
                raise ModelError(f"boundary: {p!r} is not an axis of this sweep (axes: "
                                 f"{', '.join(self.axes)})" + suggest(p, self.axes))
        if param_x == param_y:
            raise ModelError("boundary: param_x and param_y must differ")
        others = [n for n in self.axes if n not in (param_x, param_y) and len(self.axes[n]) > 1]
        if others:
            raise ModelError(f"boundary: the grid also varies {', '.join(map(repr, others))}; sweep two "
                             "parameters (the others fixed) for a boundary in their plane")
        names = list(self.axes)
        ix, iy = names.index(param_x), names.index(param_y)
        shape = self.shape
        idx = np.arange(self.npoints).reshape(shape)
        sel = [slice(None) if k in (ix, iy) else 0 for k in range(len(shape))]
        idx = idx[tuple(sel)]
        if ix > iy:
            idx = idx.T
        return idx, ix, iy  # idx[i, j]: point with axes[param_x][i], axes[param_y][j]

    def boundary(self, param_x: str, param_y: str, *, xtol: float = 1e-9, max_bisect: int = 60) -> np.ndarray:
        """The points where the rightmost root crosses the imaginary axis, in the (x, y) plane.

        For every pair of grid neighbours (along either axis) whose stability
        differs, the segment between them is bisected: each step is a steady
        state and the eigenvalues at the midpoint, all segments at once. The
        bracket shrinks to ``xtol`` times the segment's length.

        Parameters
        ----------
        param_x, param_y : str
            Two axes of the grid (the others must have one value).
        xtol : float, keyword-only
            Relative size of the final bracket.
        max_bisect : int, keyword-only
            Bisection steps at most.

        Returns
        -------
        numpy.ndarray
            (M, 2) crossing points (x, y), one per grid edge that changes
            stability (edges along x first, then along y; each in grid order).
            Edges whose midpoint steady state fails are left out.

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); a = m.parameter("a", -1.0); b = m.parameter("b", 0.0)
        >>> x = m.state("x"); m.ode(x, a * x + b)
        >>> sw = sweep(m, {"a": [-1.0, 0.5], "b": [0.0, 1.0]})
        >>> bd = sw.boundary("a", "b")       # a = 0 crosses, at b = 0 and b = 1
        >>> np.allclose(bd, [[0.0, 0.0], [0.0, 1.0]], atol=1e-8)
        True
        """
        idx, ix, iy = self._plane(param_x, param_y)
        if self._evaluator is None:
            raise SpecError("this result has no model attached (loaded from a file?); rerun sweep() to refine")
        st, cv = self.stable, self.converged
        pairs = []
        for axis in (0, 1):
            a = idx[:-1, :] if axis == 0 else idx[:, :-1]
            b = idx[1:, :] if axis == 0 else idx[:, 1:]
            a, b = a.ravel(), b.ravel()
            ch = cv[a] & cv[b] & (st[a] != st[b])
            pairs.extend(zip(a[ch], b[ch]))
        cx, cy = self.names.index(param_x), self.names.index(param_y)
        if not pairs:
            return np.zeros((0, 2))
        ia = np.array([p[0] for p in pairs])
        ib = np.array([p[1] for p in pairs])
        lo = self.points[ia].copy()  # the stable end
        hi = self.points[ib].copy()
        swap = ~st[ia]
        lo[swap], hi[swap] = self.points[ib[swap]], self.points[ia[swap]]
        W_lo = np.where(swap[:, None], self.steady[ib], self.steady[ia])
        W_hi = np.where(swap[:, None], self.steady[ia], self.steady[ib])
        alive = np.ones(len(pairs), dtype=bool)
        length0 = np.linalg.norm(hi - lo, axis=1)
        for _ in range(max_bisect):
            length = np.linalg.norm(hi - lo, axis=1)
            todo = np.flatnonzero(alive & (length > xtol * length0))
            if todo.size == 0:
                break
            mid = 0.5 * (lo[todo] + hi[todo])
            stable_mid, conv_mid, W_mid = self._evaluator(mid, W_lo[todo])
            alive[todo[~conv_mid]] = False
            s_ = todo[conv_mid & stable_mid]
            u_ = todo[conv_mid & ~stable_mid]
            lo[s_], W_lo[s_] = mid[conv_mid & stable_mid], W_mid[conv_mid & stable_mid]
            hi[u_], W_hi[u_] = mid[conv_mid & ~stable_mid], W_mid[conv_mid & ~stable_mid]
        out = 0.5 * (lo + hi)[alive]
        return out[:, [cx, cy]]

    # -- figures and files ------------------------------------------------------------
    def plot(self, ax=None, *, param_x: Optional[str] = None, param_y: Optional[str] = None, boundary: bool = True,
             levels: Optional[Sequence[float]] = None, path=None, overwrite: bool = False):
        """The map as a figure: stable / unstable regions, decrement contours, the boundary.

        See :func:`lpre_sym.plots.plot_sweep` (which draws it); ``path`` also
        writes the figure there (atomically, replacing a file only with
        ``overwrite=True``).

        Returns
        -------
        matplotlib.axes.Axes
        """
        from .plots import plot_sweep, savefig_atomic
        ax = plot_sweep(self, ax=ax, param_x=param_x, param_y=param_y, boundary=boundary, levels=levels)
        if path is not None:
            savefig_atomic(ax.figure, path, overwrite=overwrite)
        return ax

    def as_dict(self) -> Dict[str, Any]:
        """Plain arrays by name (what :meth:`save` writes)."""
        d = dict(names=np.array(self.names), points=self.points, eigenvalues=self.eigenvalues,
                 stable=self.stable, converged=self.converged, status=self.status, rightmost=self.rightmost,
                 margin=self.margin, least_damped=self.least_damped, steady=self.steady,
                 steady_names=np.array(self.steady_names), states=np.array(self.states),
                 residual=self.residual, iterations=self.iterations, f_max=np.array(self.f_max))
        if self.axes is not None:
            for n, v in self.axes.items():
                d[f"axis:{n}"] = v
        if self.exact_eigenvalues is not None:
            d["exact_eigenvalues"] = self.exact_eigenvalues
        d["model_name"] = np.array(self.model_name)
        d["approx"] = np.array(json.dumps(self.approx, default=str))
        d["units"] = np.array(json.dumps(self.units))
        return d

    def save(self, path, *, format: Optional[str] = None, overwrite: bool = False) -> str:
        """Write the map to ``.npz``, ``.csv`` or ``.json`` (by suffix), atomically.

        CSV: one row per point — the swept values, converged, stable,
        rightmost, margin, then ``re_k``/``im_k`` of each eigenvalue. JSON: the
        arrays of :meth:`as_dict` as lists, complex numbers as [re, im], NaN
        and inf as null and "inf"/"-inf". An existing file is kept unless
        ``overwrite=True`` (then it is replaced atomically).

        Returns
        -------
        str
            The path written.

        Raises
        ------
        OutputExistsError
            ``path`` exists and ``overwrite`` is false (also a ``FileExistsError``).

        Examples
        --------
        >>> sw.save("map.npz")   # doctest: +SKIP
        """
        path = str(path)
        fmt = (format or Path(path).suffix.lstrip(".")).lower()
        if not overwrite and os.path.lexists(path):   # before the work of formatting
            raise OutputExistsError(f"SweepResult.save: {path!r} exists; pass overwrite=True to replace it, "
                                    "or choose another path")
        if fmt == "npz":
            d = self.as_dict()
            _atomic_write(path, lambda f: np.savez(f, **d), binary=True, overwrite=overwrite)
        elif fmt == "csv":
            buf = io.StringIO()
            w = csv.writer(buf)
            ncol = self.eigenvalues.shape[1]
            w.writerow(list(self.names) + ["converged", "stable", "rightmost", "margin"]
                       + [f"{p}_{k + 1}" for k in range(ncol) for p in ("re", "im")])
            for i in range(self.npoints):
                ev = self.eigenvalues[i]
                w.writerow([repr(float(v)) for v in self.points[i]]
                           + [int(self.converged[i]), int(self.stable[i]), repr(float(self.rightmost[i])),
                              repr(float(self.margin[i]))]
                           + [repr(float(x)) for e in ev for x in (e.real, e.imag)])
            _atomic_write(path, lambda f: f.write(buf.getvalue()), binary=False, overwrite=overwrite)
        elif fmt == "json":
            text = json.dumps({k: _jsonable(v) for k, v in self.as_dict().items()}, allow_nan=False)
            _atomic_write(path, lambda f: f.write(text), binary=False, overwrite=overwrite)
        else:
            raise SpecError(f"cannot save a sweep as {fmt!r} ({path!r}): use a path ending in .npz, .csv or .json "
                            "(or format='npz' | 'csv' | 'json')")
        return path

    def __repr__(self):
        return (f"<SweepResult {self.model_name!r}: {self.npoints} points over {', '.join(self.names)}; "
                f"{int(self.stable.sum())} stable, {int((~self.converged).sum())} failed>")

    # -- labelled arrays, files, notebooks ------------------------------------------------
    def to_xarray(self):
        """The map as an :class:`xarray.Dataset`, one coordinate per swept parameter.

        For a grid the dimensions are the swept names (the grid's axes, in key
        order) and every per-point quantity is reshaped onto them; for
        ``points=`` the dimension is ``point`` and each swept name is a
        coordinate along it. Data variables: ``stable``, ``converged``,
        ``status``, ``rightmost``, ``margin``, ``least_damped``, ``residual``,
        ``iterations``, ``eigenvalues`` (with a ``mode`` dimension), ``steady``
        (with a ``variable`` dimension named by :attr:`steady_names`) and, with
        ``exact=True``, ``exact_eigenvalues`` (dimension ``exact_mode``).
        Units of the swept parameters are in each coordinate's ``attrs``.

        Raises
        ------
        MissingDependencyError
            xarray is not installed (``pip install 'lpre_sym[xarray]'``).

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); a = m.parameter("a", -1.0, unit="1/s"); b = m.parameter("b", 0.0)
        >>> x = m.state("x"); m.ode(x, a * x + b)
        >>> ds = sweep(m, {"a": [-1.0, 0.5], "b": [0.0, 1.0, 2.0]}).to_xarray()
        >>> dict(ds.sizes), ds["a"].attrs["units"]
        ({'a': 2, 'b': 3, 'mode': 1, 'variable': 1}, '1/s')
        >>> ds["stable"].sel(a=-1.0).values.tolist()
        [True, True, True]
        """
        from .errors import require

        xr = require("xarray", "xarray", "SweepResult.to_xarray()")
        if self.axes is not None:
            dims = list(self.axes)
            coords = {n: (n, np.asarray(self.axes[n], dtype=float)) for n in dims}

            def shaped(v):
                return self.grid(v)
        else:
            dims = ["point"]
            coords = {"point": ("point", np.arange(self.npoints))}
            coords.update({n: ("point", self.points[:, j]) for j, n in enumerate(self.names)})

            def shaped(v):
                return np.asarray(v)
        data = {k: (dims, shaped(getattr(self, k))) for k in
                ("stable", "converged", "status", "rightmost", "margin", "least_damped", "residual", "iterations")}
        data["eigenvalues"] = (dims + ["mode"], shaped(self.eigenvalues))
        data["steady"] = (dims + ["variable"], shaped(self.steady))
        coords["mode"] = ("mode", np.arange(self.eigenvalues.shape[1]))
        coords["variable"] = ("variable", np.array(self.steady_names, dtype=str))
        if self.exact_eigenvalues is not None:
            data["exact_eigenvalues"] = (dims + ["exact_mode"], shaped(self.exact_eigenvalues))
        ds = xr.Dataset(data, coords=coords,
                        attrs={"model": self.model_name, "f_max_hz": self.f_max,
                               "approx": json.dumps(self.approx, default=str)})
        for n in self.names:
            if self.units.get(n):
                ds[n].attrs["units"] = self.units[n]
        ds["rightmost"].attrs["units"] = "1/s"
        ds["margin"].attrs["long_name"] = "decrement of the least-damped mode in the band"
        ds["status"].attrs["meaning"] = "; ".join(f"{k}: {v}" for k, v in _REASONS.items())
        return ds

    @classmethod
    def load(cls, path) -> "SweepResult":
        """Read a map written by :meth:`save` (``.npz`` or ``.json``).

        The loaded result has every array :meth:`save` wrote (the derived
        ``stable``, ``margin`` … are recomputed from them and equal the saved
        ones) but no model attached, so :meth:`boundary` needs a new
        :func:`sweep`. A ``.csv`` holds only the summary columns and cannot be
        loaded back.

        Raises
        ------
        SpecError
            An unknown suffix, a CSV file, or a file that is not a saved sweep.

        Examples
        --------
        >>> import os, tempfile
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); a = m.parameter("a", -1.0); x = m.state("x"); m.ode(x, a * x)
        >>> sw = sweep(m, {"a": [-1.0, 0.5]})
        >>> path = sw.save(os.path.join(tempfile.mkdtemp(), "map.json"))
        >>> SweepResult.load(path).stable.tolist()
        [True, False]
        """
        path = os.fspath(path)
        fmt = Path(path).suffix.lstrip(".").lower()
        if fmt == "csv":
            raise SpecError(f"{path!r}: a CSV sweep holds only the summary columns and cannot be loaded back; "
                            "save as .npz or .json to load it again")
        if fmt not in ("npz", "json"):
            raise SpecError(f"cannot load a sweep from {path!r}: use a .npz or .json file written by save()")
        try:
            if fmt == "npz":
                with np.load(path, allow_pickle=False) as f:
                    d = {k: f[k] for k in f.files}
            else:
                with open(path) as fh:
                    d = json.load(fh)
        except (OSError, ValueError) as exc:
            if isinstance(exc, FileNotFoundError):
                raise
            raise SpecError(f"{path!r} is not a saved sweep ({type(exc).__name__}: {exc})") from None
        need = ("names", "points", "eigenvalues", "converged", "status", "steady", "steady_names", "states",
                "residual", "iterations", "f_max")
        missing = [k for k in need if k not in d]
        if missing:
            raise SpecError(f"{path!r} is not a saved sweep: it lacks {', '.join(missing)}")
        names = [str(v) for v in np.atleast_1d(np.asarray(d["names"]))] if len(d["names"]) else []
        N = int(np.asarray(d["converged"]).shape[0])

        def real(k, dtype=float):
            return np.array(d[k], dtype=dtype) if fmt == "npz" else np.array(_unjson(d[k]), dtype=dtype)

        def cplx(k, ndim):
            if fmt == "npz":
                return np.array(d[k], dtype=complex)
            a = np.array(_unjson(d[k]), dtype=float)
            if a.ndim == ndim:  # no columns at all
                return np.zeros(a.shape, dtype=complex)
            return a[..., 0] + 1j * a[..., 1]

        def text(k, default=""):
            if k not in d:
                return default
            v = d[k]
            return str(v.item() if hasattr(v, "item") else v)

        def names_of(k):
            v = d[k]
            return [str(x) for x in (v.tolist() if hasattr(v, "tolist") else v)]

        points = real("points").reshape(N, len(names))
        eig = cplx("eigenvalues", 2).reshape(N, -1)
        steady = real("steady").reshape(N, len(names_of("steady_names")))
        axes = None
        if all(f"axis:{n}" in d for n in names) and names:
            axes = {n: np.atleast_1d(real(f"axis:{n}")) for n in names}
        exact = cplx("exact_eigenvalues", 2).reshape(N, -1) if "exact_eigenvalues" in d else None
        approx = json.loads(text("approx", "null"))
        units = json.loads(text("units", "{}"))
        return cls(names=names, points=points, eigenvalues=eig, converged=real("converged", bool).reshape(N),
                   status=real("status", int).reshape(N), steady=steady, steady_names=names_of("steady_names"),
                   states=names_of("states"), residual=real("residual").reshape(N),
                   iterations=real("iterations", int).reshape(N), f_max=float(real("f_max")), approx=approx,
                   axes=axes, exact_eigenvalues=exact, model_name=text("model_name"), units=units)

    def _repr_html_(self) -> str:
        import html

        rows = []
        for j, n in enumerate(self.names):
            col = self.points[:, j]
            u = self.units.get(n) or ""
            rows.append(f"<tr><td>{html.escape(n)}</td><td>{html.escape(u)}</td><td>{col.min():.6g}</td>"
                        f"<td>{col.max():.6g}</td><td>{len(np.unique(col))}</td></tr>")
        shape = "points" if self.axes is None else "grid " + " × ".join(str(k) for k in self.shape)
        return (f"<div><b>SweepResult</b> {html.escape(self.model_name)}: {self.npoints} points ({shape}), "
                f"{int(self.stable.sum())} stable, {int((~self.stable & self.converged).sum())} unstable, "
                f"{int((~self.converged).sum())} failed; band 0…{self.f_max:g} Hz, approximation "
                f"{html.escape(str(self.approx))}<table><thead><tr><th>parameter</th><th>unit</th><th>min</th>"
                f"<th>max</th><th>values</th></tr></thead><tbody>{''.join(rows)}</tbody></table></div>")


def _jsonable(v):
    a = np.asarray(v)

    def num(x):
        x = float(x)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x

    if a.dtype.kind == "c":
        return np.vectorize(lambda z: [num(z.real), num(z.imag)], otypes=[object])(a).tolist()
    if a.dtype.kind in "fi":
        return np.vectorize(num, otypes=[object])(a).tolist() if a.ndim else num(a)
    if a.dtype.kind == "b":
        return a.tolist()
    return a.tolist()


def _unjson(v):
    """Undo :func:`_jsonable` for numbers: null -> nan, "inf"/"-inf" -> ±inf (nested lists)."""
    if isinstance(v, list):
        return [_unjson(x) for x in v]
    if v is None:
        return math.nan
    if isinstance(v, str) and v in ("inf", "-inf"):
        return math.inf if v == "inf" else -math.inf
    return v


_atomic_write = atomic_write


# -- the public functions -----------------------------------------------------------

def sweep(model: Model, grid: Optional[Mapping[str, Sequence[float]]] = None, *, points=None, names=None,
          approx=None, f_max: float = 50.0, exact: bool = False, executor=None, chunk_size: Optional[int] = None,
          progress: Optional[bool] = None, inputs: Optional[Mapping[str, float]] = None, tol: float = 1e-10,
          max_iter: int = _MAX_ITER, on_error: str = "raise", n_threads: Optional[int] = None,
          exact_options: Optional[Mapping[str, Any]] = None, max_points: int = MAX_POINTS) -> SweepResult:
    """Steady state, linearisation and eigenvalues at every point of a parameter grid.

    Parameters
    ----------
    model : Model
    grid : dict, optional
        ``{name: values}`` of parameters (or inputs): every combination is a
        point, the first key varying slowest (C order, like
        ``numpy.meshgrid(..., indexing="ij")``).
    points : array or list of dict or dict, keyword-only
        Instead of a grid: an (npoints, nparams) array with ``names=``, a list
        of ``{name: value}``, or ``{name: column}`` of equal lengths (paired,
        e.g. Monte-Carlo samples).
    approx : str or dict, keyword-only
        A scheme for :func:`lpre_sym.approximate`; required if the model has
        delays (unless ``exact=True``). A delay whose tau is a parameter
        expression stays symbolic, so the delay itself can be swept.
    f_max : float, keyword-only
        Band (Hz) of :attr:`SweepResult.margin` and of the exact spectrum.
    exact : bool, keyword-only
        Also compute the exact spectrum of the delay system per point
        (:func:`lpre_sym.spectrum.exact_spectrum`, in this process, one point
        at a time), into ``exact_eigenvalues``; without ``approx`` the exact
        roots are the eigenvalues.
    executor : concurrent.futures.Executor or dask.distributed.Client, keyword-only
        Runs the chunks (default: here, CasADi ``map`` threads over the cores).
        If it fails on some chunks (a killed worker, a broken pool, a lost
        task), the chunks it completed are kept: their points are in the
        result as computed, the lost ones have status 7 ("executor failed",
        :meth:`SweepResult.reason`), ``converged`` False and NaN eigenvalues,
        and ``notes`` says which chunks were lost and why. With
        ``on_error="raise"`` that result comes as ``ExecutorError.partial``;
        with ``"mask"`` it is returned. The executor's own exception is never
        raised.
    chunk_size : int, keyword-only
        Points per task (default :data:`DEFAULT_CHUNK_SIZE`). Results depend
        on it only through the neighbour warm start of failed points.
    progress : bool, keyword-only
        A tqdm bar: True always, False never, None when stderr is a terminal
        and the sweep has more than two chunks (or is exact).
    inputs : dict, keyword-only
        Input values held at every point (unless swept).
    tol : float, keyword-only
        Scaled residual tolerance of the steady state.
    max_iter : int, keyword-only
        Newton iterations per point.
    on_error : {"raise", "mask"}, keyword-only
        Points where the steady state (or linearisation) fails raise
        :class:`ConvergenceError` listing them; ``"mask"`` returns them with
        ``converged`` False, ``stable`` False and NaN eigenvalues instead.
    n_threads : int, keyword-only
        CasADi map threads for local runs (default: the machine's cores).
    exact_options : dict, keyword-only
        Passed to ``exact_spectrum`` (e.g. ``re_min``).
    max_points : int, keyword-only
        Most points of the sweep (default ``MAX_POINTS``, 10⁷): a larger grid
        is refused before anything is allocated.

    Returns
    -------
    SweepResult

    Raises
    ------
    ModelError
        Unknown or repeated names, empty or non-finite values.
    DelayError
        Delays and neither ``approx`` nor ``exact``; a delay that becomes
        non-positive at some point.
    ConvergenceError
        Failed points (unless ``on_error="mask"``).
    ExecutorError
        The executor lost chunks (unless ``on_error="mask"``); ``.partial``
        holds the result of the others.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); k = m.parameter("k", 1.0); T = m.parameter("T", 0.5)
    >>> x = m.state("x", 0.0)
    >>> m.ode(x, -k * m.delay(x, T, name="d"))
    >>> sw = sweep(m, {"k": [0.5, 1.0, 4.0], "T": [0.1, 0.5]}, approx="pade:4")
    >>> sw.points.shape, sw.eigenvalues.shape
    ((6, 2), (6, 5))
    >>> sw.stable.tolist()     # k T < pi/2 is stable
    [True, True, True, True, True, False]
    """
    if not isinstance(model, Model):
        raise ArgumentTypeError(f"sweep: model must be an lpre_sym Model, got {type(model).__name__}")
    if on_error not in ("raise", "mask"):
        raise SpecError(f"sweep: `on_error` must be 'raise' or 'mask', got {on_error!r}")
    if executor is not None and not (_is_dask_client(executor) or callable(getattr(executor, "submit", None))):
        raise ArgumentTypeError(f"sweep: `executor` must be a concurrent.futures executor or a dask.distributed.Client "
                                f"(an object with submit()), got {type(executor).__name__}")
    f_max = check_real(f_max, "f_max", "sweep", nonneg=True)
    chunk_size = check_int(chunk_size, "chunk_size", "sweep", allow_none=True)
    n_threads = check_int(n_threads, "n_threads", "sweep", allow_none=True)
    if progress is not None and not isinstance(progress, (bool, np.bool_)):
        raise SpecError(f"sweep: `progress` must be True, False or None; got {progress!r}")
    tol = check_tolerance(tol, "tol", "sweep")
    max_iter = check_budget(max_iter, "max_iter", "sweep")
    model.check()
    max_points = check_int(max_points, "max_points", "sweep")
    names, Q, axes = _parse_points(grid, points, names, max_points)
    _check_points(Q.shape[0], max_points, "points=", "max_points=")
    cols = _columns(model, names)
    s0 = model.system()
    if s0.nd and approx is None and not exact:
        raise DelayError(f"sweep: model {s0.name!r} has {s0.nd} delay(s) ({', '.join(s0.d_names)}): pass "
                         "approx='pade:4' (or another scheme) to map the approximated model, or exact=True for "
                         "the exact spectrum")
    _check_taus(model, names, cols, Q)
    linear = approx is not None or s0.nd == 0
    threads = int(n_threads) if n_threads is not None else (os.cpu_count() or 1)
    kernel, sw = _cached_kernel(model, s0, approx, f_max, cols, tol=tol, max_iter=max_iter, linear=linear,
                                inputs=inputs, n_threads=threads)
    cs = int(chunk_size or DEFAULT_CHUNK_SIZE)
    chunks = [Q[i:i + cs] for i in range(0, Q.shape[0], cs)]
    span = np.ptp(Q, axis=0)
    scale = np.where(span > 0, span, np.maximum(np.abs(Q).max(axis=0), 1.0))
    bar = _progress_bar(progress, Q.shape[0] * (2 if exact else 1), long=len(chunks) > 2 or exact,
                        desc=f"sweep {s0.name}")
    try:
        parts, lost = _dispatch(kernel, chunks, scale, executor, bar)
        parts = [p if p is not None else _lost_chunk(kernel, len(c)) for p, c in zip(parts, chunks)]
        res = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        exact_eigs = ex_stable = None
        if exact:
            exact_eigs, ex_ok, ex_stable = _exact_spectra(model, names, cols, Q, res, sw, s0, kernel, f_max,
                                                          exact_options or {}, bar)
            res["status"][(res["status"] == _OK) & ~ex_ok] = _EXACT_FAILED
    finally:
        if bar is not None:
            bar.close()
    status = res["status"]
    if not linear:
        res["eigenvalues"] = exact_eigs
    converged = status == _OK
    if on_error == "raise" and not converged.all() and not lost:
        bad = np.flatnonzero(~converged)
        lines = "; ".join(f"point {i} ({', '.join(f'{n}={Q[i, j]:g}' for j, n in enumerate(names))}): "
                          f"{_REASONS[int(status[i])]}{_worst(sw, res, i)}" for i in bad[:5])
        more = f" (and {bad.size - 5} more)" if bad.size > 5 else ""
        raise ConvergenceError(f"sweep of model {s0.name!r}: {bad.size} of {Q.shape[0]} point(s) failed — {lines}"
                               f"{more}. Pass on_error='mask' to get them as NaN rows with converged=False, or give "
                               "start values closer to the operating points")
    eig = res["eigenvalues"].copy()
    eig[~converged] = np.nan + 1j * np.nan
    if exact_eigs is not None:
        exact_eigs = exact_eigs.copy()
        exact_eigs[~converged] = np.nan + 1j * np.nan

    def evaluator(Qm, W0):
        r = _run_chunk(kernel, Qm, scale, W0)
        ok = r["status"] == _OK
        if linear:
            ev = r["eigenvalues"]
            if exact:
                _, eok, est = _exact_spectra(model, names, cols, Qm, r, sw, s0, kernel, f_max, exact_options or {},
                                             None)
                ok &= eok
        else:
            ev, eok, est = _exact_spectra(model, names, cols, Qm, r, sw, s0, kernel, f_max, exact_options or {},
                                          None)
            ok &= eok
        with np.errstate(invalid="ignore"):
            st = ok & np.all(np.where(np.isfinite(ev), ev.real, -np.inf) < 0, axis=1)
        if exact:
            st = ok & est
        return st, ok, r["W"]

    out = SweepResult(
        names=list(names), points=Q, eigenvalues=eig, converged=converged, status=status, steady=res["W"],
        steady_names=list(sw.x_names) + list(sw.z_names), states=list(sw.x_names), residual=res["residual"],
        iterations=res["iterations"], f_max=float(f_max), approx=approx, axes=axes, exact_eigenvalues=exact_eigs,
        model_name=s0.name, _evaluator=evaluator, exact_stable=ex_stable)
    if lost:
        out.notes = _executor_note(lost, chunks, cs)
        if on_error == "raise":
            raise ExecutorError(f"sweep of model {s0.name!r}: {out.notes[0]}. ExecutorError.partial holds the "
                                f"result with those points masked (status {_EXECUTOR_FAILED}, converged False, NaN "
                                "eigenvalues); rerun them (partial.points[partial.status == "
                                f"{_EXECUTOR_FAILED}]) on a working executor, or pass on_error='mask' to get the "
                                "masked result returned", out)
    return out


def _executor_note(lost, chunks, cs) -> List[str]:
    """'the executor failed on k of n chunk(s) (m points: …)' and the first failures, per chunk."""
    npts = sum(len(chunks[i]) for i in lost)
    first = sorted(lost)[:3]
    where = "; ".join(f"points {i * cs}–{i * cs + len(chunks[i]) - 1}: {lost[i]}" for i in first)
    more = f"; and {len(lost) - 3} more chunk(s)" if len(lost) > 3 else ""
    return [f"the executor failed on {len(lost)} of {len(chunks)} chunk(s) ({npts} point(s) lost — {where}{more}); "
            f"the {len(chunks) - len(lost)} other chunk(s) are kept"]


def _worst(sw, res, i) -> str:
    """' (worst: ODE of x, scaled residual …)' for a point where Newton failed, else ''."""
    if int(res["status"][i]) not in (_NEWTON_FAILED, _NOT_CONVERGED) or not (sw.nx + sw.nz):
        return ""
    return (f" (worst: {kernels(sw).equations[int(res['worst_eq'][i])]}, largest scaled residual "
            f"{res['residual'][i]:.2e})")


def _exact_spectra(model, names, cols, Q, res, sw, s0, kernel, f_max, options, bar):
    """Exact roots per converged point (one exact_spectrum call per point), padded with NaN, and
    the certified verdict per point (lpre_sym.stability)."""
    try:
        from .spectrum import exact_spectrum
        from .certificate import stability
    except ImportError:
        raise SpectrumError("exact=True needs lpre_sym.spectrum.exact_spectrum, which this installation lacks; "
                            "use approx= for an approximated map") from None
    U, P = kernel.full_inputs(Q)
    wn = list(sw.x_names) + list(sw.z_names)
    rows: List[np.ndarray] = []
    ok = np.zeros(Q.shape[0], dtype=bool)
    stable = np.zeros(Q.shape[0], dtype=bool)
    for i in range(Q.shape[0]):
        if res["status"][i] != _OK:
            rows.append(np.zeros(0, dtype=complex))
            continue
        params = {n: float(P[i, k]) for k, n in enumerate(s0.p_names)}
        mi = model.with_parameters(**params)
        op = {n: float(v) for n, v in zip(wn, res["W"][i])}
        op.update(params)
        op.update({n: float(U[i, k]) for k, n in enumerate(s0.u_names)})
        try:
            roots = np.asarray(exact_spectrum(mi, f_max=f_max, op=op, **options), dtype=complex).ravel()
            stable[i] = stability(mi, op=op).stable
            ok[i] = True
        except SpectrumError:
            roots = np.zeros(0, dtype=complex)
        rows.append(_sort_rows(roots[None, :])[0] if roots.size else roots)
        if bar is not None:
            bar.update(1)
    width = max((r.size for r in rows), default=0)
    out = np.full((Q.shape[0], width), np.nan + 1j * np.nan)
    for i, r in enumerate(rows):
        out[i, :r.size] = r
    return out, ok, stable


_SPEC = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*=\s*(.+?)\s*$")


def sweep_cli_args(specs: Sequence[str], *, max_points: int = MAX_POINTS) -> Dict[str, np.ndarray]:
    """A grid from command-line specs ``NAME=START:STOP:N`` (or ``NAME=V1,V2,...``).

    ``START:STOP:N`` is ``numpy.linspace(START, STOP, N)`` (both ends
    included); a comma list gives the values themselves; a single number is a
    one-value axis.

    Raises
    ------
    SpecError
        A malformed spec (the message repeats it and shows the forms), a
        name given twice, or a grid of more than ``max_points`` points
        (refused before the values are made).

    Examples
    --------
    >>> g = sweep_cli_args(["k=0:1:3", "tau=0.1,0.2"])
    >>> {n: v.tolist() for n, v in g.items()}
    {'k': [0.0, 0.5, 1.0], 'tau': [0.1, 0.2]}
    """
    if isinstance(specs, str):
        specs = [specs]
    forms = "NAME=START:STOP:N (N evenly spaced values, ends included), NAME=V1,V2,... or NAME=VALUE"
    grid: Dict[str, np.ndarray] = {}
    total = 1
    for spec in specs:
        m = _SPEC.match(str(spec))
        if not m:
            raise SpecError(f"--param {spec!r}: expected {forms}")
        name, rhs = m.group(1), m.group(2)
        if name in grid:
            raise SpecError(f"--param {spec!r}: {name!r} is given twice")
        try:
            if ":" in rhs:
                parts = rhs.split(":")
                if len(parts) != 3:
                    raise ValueError
                start, stop = float(parts[0]), float(parts[1])
                if not re.match(r"^\s*[0-9]+\s*$", parts[2]) or int(parts[2]) < 1:
                    raise SpecError(f"--param {spec!r}: N must be a positive integer, got {parts[2]!r}")
                n = int(parts[2])
                total *= n
                _check_points(total, max_points, "the grid of --param " + " ".join(map(repr, specs)),
                              "--max-points")
                if not (math.isfinite(start) and math.isfinite(stop)):
                    raise SpecError(f"--param {spec!r}: the values must be finite")
                vals = np.linspace(start, stop, n)
            else:
                vals = np.array([float(v) for v in rhs.split(",")])
        except SpecError:
            raise
        except ValueError:
            raise SpecError(f"--param {spec!r}: cannot read the values {rhs!r}; expected {forms}") from None
        if not np.all(np.isfinite(vals)):
            raise SpecError(f"--param {spec!r}: the values must be finite")
        grid[name] = vals
    if not grid:
        raise SpecError(f"no --param given; give at least one as {forms}")
    return grid


def _with_units(run):
    import functools

    @functools.wraps(run)
    def sweep(model, *args, **kwargs):
        res = run(model, *args, **kwargs)
        for n in res.names:
            try:
                res.units[n] = model.info(n).get("unit")
            except (KeyError, AttributeError):
                res.units[n] = None
        return res

    return sweep


sweep = _with_units(sweep)

"""Stability maps: steady state, linearisation and eigenvalues over many points.

:func:`sweep` evaluates a model at every point of a parameter grid (or an
explicit list of points) without a Python loop per point:

1. the delays are replaced once, symbolically (:func:`lpre_sym.approximate`),
   so a delay given as a parameter expression stays a parameter;
2. one CasADi Function gives the model's steady-state residual [f; g]
   (delays equal to their expressions) and its Jacobian as functions of
   (w = [x; z], u, p); ``Function.map(N, "thread")`` evaluates it over a
   chunk of points, and the steady-state procedure of the numerical core
   (:func:`lpre_sym.core.newton.steady`, the one ``steady_state`` runs with
   N = 1: Newton from the model's start values, the pseudo-transient
   continuation where it fails, the same tolerance and budget) runs on all
   the chunk's points at once. Every point starts from the model's start
   values, never from a neighbour's solution, so its status and steady state
   are ``steady_state``'s there (to rounding) whatever the grid around it;
3. with approximated delays the approximants' states are set at rest there;
   the Jacobian of the (approximated) model holds the blocks f_x, f_z, g_x,
   g_z: the core's index-1 elimination A = f_x − f_z g_z⁻¹ g_x
   (:func:`lpre_sym.core.linalg.schur`) and the eigenvalues are batched
   numpy on stacked (N, n, n) arrays.

Chunks of points are independent tasks, so ``executor=`` can spread them over
a ``concurrent.futures`` executor or a ``dask.distributed.Client``; the CasADi
Functions travel as ``Function.serialize()`` strings (SX expressions do not
pickle), the model itself is never shipped. A chunk's result does not depend
on where it runs, so a distributed sweep equals the local one.

The result's arrays are allocated once, for all the points, and each chunk's
result is written into them as soon as it arrives (here, from a pool or from
Dask alike) and then dropped; the summaries (margins, verdicts) are made by
blocks of rows. So a sweep's memory peaks at about its result's own, plus one
chunk's work (``python -m benchmarks sweep`` measures it on a large sweep of the bundled engine).
"""
from __future__ import annotations

import math
import os
import re
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

from ..analysis.certificate import stability
from ..analysis.spectrum import exact_spectrum
from ..core.kernels import kernels
from ..core.validate import check_budget, check_int, check_real, check_tolerance, memory_budget, renamed, size_text
from ..errors import ArgumentTypeError, ConvergenceError, DelayError, ExecutorError, ModelError, SpecError, \
    SpectrumError, suggest
from ..model import Model
from ..results.sweep import _EXACT_FAILED, _EXECUTOR_FAILED, _NEWTON_FAILED, _NOT_CONVERGED, _OK, _REASONS, \
    _TASK_FAILED, SweepResult
from .executors import Dispatched, _dispatch, _is_dask_client, _progress_bar
from .sweep_kernel import _cached_kernel, _lost_chunk, _run_chunk, _sort_rows

__all__ = ["sweep", "sweep_cli_args", "DEFAULT_CHUNK_SIZE"]

#: Points per task. The result does not depend on it (every point is solved
#: on its own, from the model's start values); it only sets the work of one task.
DEFAULT_CHUNK_SIZE = 1024

_MAX_ITER = 100
MAX_POINTS = 10**7   # default most points of one sweep (max_points=, --max-points)
_TAU_BLOCK = 8192    # points per evaluation of the delays' taus (their check before the work)


#: Default estimated seconds of one sweep (``budget=``): more is refused before the work.
SWEEP_BUDGET = 3600.0
#: Seconds per n³ of one dense eigenvalue computation without vectors (the reference 2-core machine).
_T_EIGVALS = 2e-9
#: Bytes the result keeps per point and state (complex eigenvalues) and per unknown (steady values).
_BYTES_PER_STATE, _BYTES_PER_UNKNOWN = 16 + 8, 8


def _check_work(name, n_out, npoints, threads, budget):
    """Refuse, before any point is computed, a sweep whose result does not fit in memory or whose eigenvalue
    work is estimated beyond ``budget`` seconds."""
    nx, n = n_out
    nbytes = npoints * (nx * _BYTES_PER_STATE + n * _BYTES_PER_UNKNOWN)
    mem = memory_budget()
    if nbytes > mem:
        raise SpecError(f"sweep of model {name!r}: {npoints:.4g} points of {nx} states need about "
                        f"{size_text(nbytes)} for the result alone, more than the {size_text(mem)} available: "
                        "sweep fewer points (or in parts)")
    seconds = npoints * _T_EIGVALS * float(nx) ** 3 / max(1, threads)
    if seconds > budget:
        raise SpecError(f"sweep of model {name!r}: {npoints:.4g} eigenvalue problems of {nx} states are estimated "
                        f"at {seconds:.3g} s, more than the budget of {budget:g} s: sweep fewer points, spread "
                        "them with executor=, or raise budget= (estimated seconds; math.inf for none)")


def _check_points(n, max_points, what, option):
    """Refuse, before any allocation, more than ``max_points`` points."""
    if n > max_points:
        raise SpecError(f"sweep: {what} has {n:.4g} points, more than max_points = {max_points:.4g}: use fewer "
                        f"values per axis, or raise the limit with {option}")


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
    N = Q.shape[0]
    block = min(N, _TAU_BLOCK)
    fmap = ftau.map(block)
    first, nbad = None, 0
    for a in range(0, N, block):   # by blocks: the parameter rows of all points at once would be N x np
        b = min(a + block, N)
        P = np.tile(s.p0, (block, 1))
        for j, (kind, i) in enumerate(cols):
            if kind == "p":
                P[:b - a, i] = Q[a:b, j]
        taus = np.asarray(fmap(P.T)).reshape(s.nd, -1).T[:b - a]
        bad = ~(np.isfinite(taus) & (taus > 0))
        if bad.any():
            nbad += int(bad.any(1).sum())
            if first is None:
                i, kd = np.argwhere(bad)[0]
                first = (a + i, kd, taus[i, kd])
    if first is not None:
        i, kd, tau = first
        where = ", ".join(f"{n}={Q[i, j]:g}" for j, n in enumerate(names))
        raise DelayError(f"sweep: delay {s.d_names[kd]!r} has tau = {tau:g} s at point {i} ({where}); "
                         f"{nbad} point(s) give a non-positive or non-finite delay — keep the "
                         "swept parameters where every delay is positive")


def sweep(model: Model, grid: Optional[Mapping[str, Sequence[float]]] = None, *, points=None, names=None,
          delays=None, f_max: float = 50.0, exact: bool = False, executor=None, chunk_size: Optional[int] = None,
          progress: Optional[bool] = None, inputs: Optional[Mapping[str, float]] = None, tol: float = 1e-10,
          max_iter: int = _MAX_ITER, on_error: str = "raise", n_threads: Optional[int] = None,
          exact_options: Optional[Mapping[str, Any]] = None, max_points: int = MAX_POINTS,
          budget: Optional[float] = None, approx=None) -> SweepResult:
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
    names : str or sequence of str, keyword-only
        The columns of ``points=`` given as an array.
    delays : str or dict, keyword-only
        A scheme for :func:`lpre_sym.approximate`; required if the model has
        delays (unless ``exact=True``). A delay whose tau is a parameter
        expression stays symbolic, so the delay itself can be swept.
    approx : str or dict, keyword-only
        The earlier name of ``delays`` (warns).
    f_max : float, keyword-only
        Band (Hz) of :attr:`SweepResult.margin` and of the exact spectrum.
    exact : bool, keyword-only
        Also compute the exact spectrum of the delay system per point
        (:func:`lpre_sym.exact_spectrum`, in this process, one point
        at a time), into ``exact_eigenvalues``; without ``delays`` the exact
        roots are the eigenvalues.
    executor : concurrent.futures.Executor or dask.distributed.Client, keyword-only
        Runs the chunks (default: here, CasADi ``map`` threads over the cores).
        Chunks lost with a worker are computed again, only those: a broken
        ``ProcessPoolExecutor`` is replaced by a new one of the same size (one
        of the sweep's own if the pool was given: it cannot be repaired, and
        the notes say so), a Dask cluster gets the kernel with each
        resubmitted task (the scattered copy may have died with its
        workers), for at most ``MAX_RETRY_ROUNDS`` rounds
        (``lpre_sym.run.executors``);
        ``notes`` says how many chunks were resubmitted and in how many
        rounds. A chunk whose task raised an ordinary exception is not
        resubmitted: its points have status 8. Chunks still lost after the
        last round have status 7 ("executor failed", never computed,
        :meth:`SweepResult.reason`); such points have ``converged`` False,
        :attr:`SweepResult.verdict` ``"failed"`` and NaN eigenvalues, the
        chunks computed are kept as computed, and ``notes`` says which chunks
        were lost and why. With ``on_error="raise"`` that result comes as
        ``ExecutorError.partial``; with ``"mask"`` it is returned. The
        executor's own exception is never raised.
    chunk_size : int, keyword-only
        Points per task (default :data:`DEFAULT_CHUNK_SIZE`). Results do not
        depend on it.
    progress : bool, keyword-only
        A tqdm bar: True always, False never, None when stderr is a terminal
        and the sweep has more than two chunks (or is exact).
    inputs : dict, keyword-only
        Input values held at every point (unless swept).
    tol : float, keyword-only
        Scaled residual tolerance of the steady state (as ``steady_state``'s).
    max_iter : int, keyword-only
        Newton iterations per point (as ``steady_state``'s, whose
        pseudo-transient fallback has 20× as many steps).
    on_error : {"raise", "mask"}, keyword-only
        Points where the steady state (or linearisation) fails raise
        :class:`ConvergenceError` listing them; ``"mask"`` returns them with
        ``converged`` False, ``stable`` False, :attr:`SweepResult.verdict`
        ``"failed"`` and NaN eigenvalues instead (``stable`` False there
        means "not shown stable", not "unstable").
    n_threads : int, keyword-only
        CasADi map threads for local runs (default: the machine's cores).
    exact_options : dict, keyword-only
        Passed to ``exact_spectrum`` (e.g. ``re_min``).
    max_points : int, keyword-only
        Most points of the sweep (default ``MAX_POINTS``, 10⁷): a larger grid
        is refused before anything is allocated.
    budget : float, keyword-only
        Estimated seconds the sweep may take (default :data:`SWEEP_BUDGET`;
        ``math.inf`` for none). Before any point is computed, the result's
        arrays are sized against the memory available and the eigenvalue
        work (``_T_EIGVALS · n³`` per point for ``n`` states, over the
        threads) is estimated; a sweep beyond either is refused with a
        :class:`SpecError` naming what to change.

    Returns
    -------
    SweepResult

    Raises
    ------
    ModelError
        Unknown or repeated names, empty or non-finite values.
    DelayError
        Delays and neither ``delays`` nor ``exact``; a delay that becomes
        non-positive at some point.
    ConvergenceError
        Failed points (unless ``on_error="mask"``).
    ExecutorError
        The executor lost chunks even after the retries, or a chunk's task
        raised (unless ``on_error="mask"``); ``.partial`` holds the result of
        the others.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); k = m.parameter("k", 1.0); T = m.parameter("T", 0.5)
    >>> x = m.state("x", 0.0)
    >>> m.ode(x, -k * m.delay(x, T, name="d"))
    >>> sw = sweep(m, {"k": [0.5, 1.0, 4.0], "T": [0.1, 0.5]}, delays="pade:4")
    >>> sw.points.shape, sw.eigenvalues.shape
    ((6, 2), (6, 5))
    >>> sw.stable.tolist()     # k T < pi/2 is stable
    [True, True, True, True, True, False]
    """
    approx = renamed(delays, approx, "delays", "approx", "sweep")
    opts = _checked_options(model, on_error, executor, f_max, chunk_size, n_threads, progress, tol, max_iter,
                            max_points)
    budget = SWEEP_BUDGET if budget is None else check_real(budget, "budget", "sweep", positive=True, finite=False)
    names, Q, axes = _parse_points(grid, points, names, opts["max_points"])
    _check_points(Q.shape[0], opts["max_points"], "points=", "max_points=")
    cols = _columns(model, names)
    s0 = model.system()
    if s0.nd and approx is None and not exact:
        raise DelayError(f"sweep: model {s0.name!r} has {s0.nd} delay(s) ({', '.join(s0.d_names)}): pass "
                         "delays='pade:4' (or another scheme) to map the approximated model, or exact=True for "
                         "the exact spectrum")
    linear = approx is not None or s0.nd == 0
    f_max = opts["f_max"]
    kernel, sw = _cached_kernel(model, s0, approx, f_max, cols, tol=opts["tol"], max_iter=opts["max_iter"],
                                linear=linear, inputs=inputs, n_threads=opts["threads"])
    _check_work(model.name, kernel.n_out, Q.shape[0], opts["threads"], budget)
    _check_taus(model, names, cols, Q)
    cs = int(opts["chunk_size"] or DEFAULT_CHUNK_SIZE)
    chunks = [Q[i:i + cs] for i in range(0, Q.shape[0], cs)]
    job = _Job(model, names, cols, Q, sw, s0, kernel, f_max, dict(exact_options or {}), linear, bool(exact))
    res, exact_eigs, ex_stable, done = _compute(job, chunks, executor, progress)
    lost = {**done.lost, **done.raised}
    status = res["status"]
    if not linear:
        res["eigenvalues"] = exact_eigs
    converged = status == _OK
    if on_error == "raise" and not converged.all() and not lost:
        raise _failed_points(job, res, converged)
    eig = res["eigenvalues"]   # the sweep's own arrays (filled chunk by chunk): masked in place, not copied
    if eig is exact_eigs:
        eig = eig.copy()
    eig[~converged] = np.nan + 1j * np.nan
    if exact_eigs is not None:
        exact_eigs[~converged] = np.nan + 1j * np.nan
        ex_stable = np.ma.masked_array(ex_stable & converged, mask=~converged)   # no verdict where it failed
    out = SweepResult(
        names=list(names), points=Q, eigenvalues=eig, converged=converged, status=status, steady=res["W"],
        steady_names=list(sw.x_names) + list(sw.z_names), states=list(sw.x_names), residual=res["residual"],
        iterations=res["iterations"], f_max=float(f_max), approx=approx, axes=axes, exact_eigenvalues=exact_eigs,
        model_name=s0.name, _evaluator=job.evaluate, exact_stable=ex_stable)
    out.notes = list(done.notes) + _executor_note(done, chunks, cs)
    if lost and on_error == "raise":
        raise ExecutorError(f"sweep of model {s0.name!r}: {'; '.join(out.notes)}. ExecutorError.partial holds the "
                            f"result with those points masked (status {_EXECUTOR_FAILED} or {_TASK_FAILED}, "
                            "converged False, NaN eigenvalues, verdict 'failed'); rerun them (partial.points["
                            f"partial.status >= {_EXECUTOR_FAILED}]) on a working executor, or pass on_error='mask' "
                            "to get the masked result returned", out)
    return out


def _checked_options(model, on_error, executor, f_max, chunk_size, n_threads, progress, tol, max_iter, max_points):
    """sweep's options, checked before any work (each error names the argument)."""
    if not isinstance(model, Model):
        raise ArgumentTypeError(f"sweep: model must be an lpre_sym Model, got {type(model).__name__}")
    if on_error not in ("raise", "mask"):
        raise SpecError(f"sweep: `on_error` must be 'raise' or 'mask', got {on_error!r}")
    if executor is not None and not (_is_dask_client(executor) or callable(getattr(executor, "submit", None))):
        raise ArgumentTypeError(f"sweep: `executor` must be a concurrent.futures executor or a dask.distributed.Client "
                                f"(an object with submit()), got {type(executor).__name__}")
    out = dict(f_max=check_real(f_max, "f_max", "sweep", nonneg=True),
               chunk_size=check_int(chunk_size, "chunk_size", "sweep", allow_none=True))
    n_threads = check_int(n_threads, "n_threads", "sweep", allow_none=True)
    if progress is not None and not isinstance(progress, (bool, np.bool_)):
        raise SpecError(f"sweep: `progress` must be True, False or None; got {progress!r}")
    out.update(tol=check_tolerance(tol, "tol", "sweep"), max_iter=check_budget(max_iter, "max_iter", "sweep"))
    model.check()
    out["max_points"] = check_int(max_points, "max_points", "sweep")
    out["threads"] = int(n_threads) if n_threads is not None else (os.cpu_count() or 1)
    return out


class _Job:
    """What a sweep computes at its points, and at points between them (the boundary refinement)."""

    def __init__(self, model, names, cols, Q, sw, s0, kernel, f_max, exact_options, linear, exact):
        self.model, self.names, self.cols, self.Q, self.sw, self.s0 = model, names, cols, Q, sw, s0
        self.kernel, self.f_max, self.exact_options = kernel, f_max, exact_options
        self.linear, self.exact = linear, exact

    def exact_spectra(self, Qm, r, bar):
        """:func:`_exact_spectra` of the points ``Qm`` with their chunk result ``r``."""
        return _exact_spectra(self.model, self.names, self.cols, Qm, r, self.sw, self.s0, self.kernel, self.f_max,
                              self.exact_options, bar)

    def evaluate(self, Qm):
        """(stable, converged, steady states) at the points ``Qm``, each solved as the grid's points are."""
        r = _run_chunk(self.kernel, Qm)
        ok = r["status"] == _OK
        if self.linear:
            ev = r["eigenvalues"]
            if self.exact:
                _, eok, est = self.exact_spectra(Qm, r, None)
                ok &= eok
        else:
            ev, eok, est = self.exact_spectra(Qm, r, None)
            ok &= eok
        with np.errstate(invalid="ignore"):
            st = ok & np.all(np.where(np.isfinite(ev), ev.real, -np.inf) < 0, axis=1)
        if self.exact:
            st = ok & est
        return st, ok, r["W"]


def _compute(job: _Job, chunks, executor, progress):
    """(the chunks' results joined, exact roots, certified verdicts, what the executor did): the sweep's work."""
    Q = job.Q
    bar = _progress_bar(progress, Q.shape[0] * (2 if job.exact else 1), long=len(chunks) > 2 or job.exact,
                        desc=f"sweep {job.s0.name}")
    # the result arrays, allocated once as "never computed" (status 7, NaN) and filled in place chunk by chunk
    # as the results arrive: no list of chunk results, no concatenation (peak memory ~ the result's own)
    res = _lost_chunk(job.kernel, Q.shape[0])
    starts = np.cumsum([0] + [len(c) for c in chunks])

    def sink(i, r):
        a, b = starts[i], starts[i + 1]
        for key, arr in res.items():
            arr[a:b] = r[key]
    try:
        done = _dispatch(job.kernel, chunks, None, executor, bar, sink=sink)
        for i in done.raised:   # computed nowhere: its task raised
            res["status"][starts[i]:starts[i + 1]] = _TASK_FAILED
        exact_eigs = ex_stable = None
        if job.exact:
            exact_eigs, ex_ok, ex_stable = job.exact_spectra(Q, res, bar)
            res["status"][(res["status"] == _OK) & ~ex_ok] = _EXACT_FAILED
    finally:
        if bar is not None:
            bar.close()
    return res, exact_eigs, ex_stable, done


def _failed_points(job: _Job, res, converged) -> ConvergenceError:
    """The error that lists the points whose steady state (or linearisation) failed."""
    Q, names, status = job.Q, job.names, res["status"]
    bad = np.flatnonzero(~converged)
    lines = "; ".join(f"point {i} ({', '.join(f'{n}={Q[i, j]:g}' for j, n in enumerate(names))}): "
                      f"{_REASONS[int(status[i])]}{_worst(job.s0, res, i)}" for i in bad[:5])
    more = f" (and {bad.size - 5} more)" if bad.size > 5 else ""
    return ConvergenceError(f"sweep of model {job.s0.name!r}: {bad.size} of {Q.shape[0]} point(s) failed — {lines}"
                            f"{more}. Pass on_error='mask' to get them as NaN rows with converged=False, or give "
                            "start values closer to the operating points")


def _executor_note(done: Dispatched, chunks, cs) -> List[str]:
    """'the executor failed on k of n chunk(s) (m points: …)' and the first failures, per chunk; the same for
    chunks whose task raised."""
    notes = []
    for failed, what, code in ((done.lost, "the executor failed on", _EXECUTOR_FAILED),
                               (done.raised, "the task raised on", _TASK_FAILED)):
        if not failed:
            continue
        npts = sum(len(chunks[i]) for i in failed)
        why: Dict[str, List[str]] = {}   # the first three chunks, grouped by their failure
        for i in sorted(failed)[:3]:
            why.setdefault(failed[i], []).append(f"{i * cs}–{i * cs + len(chunks[i]) - 1}")
        where = "; ".join(f"points {', '.join(spans)}: {w}" for w, spans in why.items())
        more = f"; and {len(failed) - 3} more chunk(s)" if len(failed) > 3 else ""
        after = (f" after {done.rounds} retry round(s)" if code == _EXECUTOR_FAILED and done.rounds else
                 " (not resubmitted: it would raise again)" if code == _TASK_FAILED else "")
        notes.append(f"{what} {len(failed)} of {len(chunks)} chunk(s){after} ({npts} point(s) never computed, "
                     f"status {code} — {where}{more})")
    if notes:
        kept = len(chunks) - len(done.lost) - len(done.raised)
        notes[-1] += f"; the {kept} other chunk(s) are kept"
    return notes


def _worst(s0, res, i) -> str:
    """' (worst: ODE of x, scaled residual …)' for a point where Newton failed, else '' (the model's equations:
    the steady state is solved on them)."""
    if int(res["status"][i]) not in (_NEWTON_FAILED, _NOT_CONVERGED) or not (s0.nx + s0.nz):
        return ""
    return (f" (worst: {kernels(s0).equations[int(res['worst_eq'][i])]}, largest scaled residual "
            f"{res['residual'][i]:.2e})")


def _exact_spectra(model, names, cols, Q, res, sw, s0, kernel, f_max, options, bar):
    """Exact roots per converged point (one exact_spectrum call per point), padded with NaN, and
    the certified verdict per point (lpre_sym.stability)."""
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

    Parameters
    ----------
    specs : str or sequence of str
        One spec per swept parameter (``--param`` of ``lpre_sym sweep``).
    max_points : int, optional
        The largest grid accepted (the product of the axes' lengths).

    Returns
    -------
    dict of str to numpy.ndarray
        Each parameter's values, in the order given.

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

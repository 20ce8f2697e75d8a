"""Fixed-step runs of a stepper: ``mapaccum`` in chunks (no Python per step), or its compiled library.

The stepper's step (:func:`lpre_sym.integrate.explicit.build_stepper` or
:func:`lpre_sym.integrate.multistep.multistep_stepper`) is iterated with
``mapaccum`` in chunks for long runs with long delay registers; a run stores
only the steps next to the output times it returns, so its memory does not
grow with the number of steps.

Inputs given as steps (:func:`lpre_sym.steps`): the run goes piece by piece
(:func:`_run_pieces`). A jump on the step grid is taken between two steps; a
step that contains one is split in two, each part a step of its own length
(a stepper of that length, called once); at the jump the algebraic variables
are solved with the new input and a multistep method restarts with its
starter (after the split step too).
"""

from __future__ import annotations

import math
import numpy as np

from ..core.kernels import consistent_z
from ..core.memo import memo
from ..core import validate
from ..core.validate import size_text
from ..errors import CompilerError, LpreWarning, SimulationError, SpecError, warn
from .base import Run, Transient, _mat, _on_grid, _outputs_at
from .explicit import Stepper
from .fixed_pieces import _run_pieces
from .inputs import _sample, _sample_pieces
from .piecewise import run_jumps
from .registry import pair_names
from .step_check import _step_check

__all__ = ["run_stepper", "check_run_size"]

# doubles of delay register carried per mapaccum chunk (hist is an accumulated output)
_CHUNK_DOUBLES = 4_000_000


MAX_STEPS = 10**9   # most steps of one fixed-step run


_ALWAYS_FITS = 64 * 1024   # bytes of output below which the memory is not probed (a Python process has more)


def check_run_size(s, mname, h, t0, t_end, t_out, exact_delays=False):
    """Refuse, before any work, a fixed-step run with no step, too many steps, or an output that
    cannot fit in memory (the points stored times the values per point, 8 bytes each)."""
    span = t_end - t0
    steps = math.ceil(span / h - 1e-9) if math.isfinite(span / h) else math.inf
    if steps < 1:
        raise SpecError(f"simulate: t_end - t0 = {span:g} s is below one step h = {h:g} s (it gives no step): "
                        "use a smaller h or a later t_end")
    if exact_delays and math.isfinite(steps):
        return
    if steps > MAX_STEPS:
        raise SpecError(f"simulate: t_end - t0 = {span:g} s at h = {h:g} s is {steps:.3g} steps, more than the "
                        f"limit of {MAX_STEPS:.0e} for method {mname!r}: use a larger h, a shorter run, or a "
                        f"method with error control ({', '.join(pair_names())})")
    stored = steps + 1 if t_out is None else min(steps + 1, 2 * len(t_out))
    nbytes = 8.0 * stored * (s.nx + s.nz + s.ny + 1)
    if nbytes <= _ALWAYS_FITS:   # (the probe reads /proc/meminfo: more than a short run's whole C loop)
        return
    budget = validate.memory_budget()   # (the one probe, looked up at call time)
    if nbytes > budget:
        raise SimulationError(
            f"simulate: model {s.name!r} over {steps:.3g} steps stores {stored:.3g} points of "
            f"{s.nx + s.nz + s.ny} values ({size_text(nbytes)}), more than the {size_text(budget)} available: "
            "pass t_out= with fewer output times (only the points around them are kept), "
            "a larger h, or a shorter run")


def _stored_points(n_steps, t0, h, t_out):
    """The grid points (0..n_steps) a run must keep: all (None), or those around each of ``t_out``."""
    if t_out is None:
        return None
    pos = (np.asarray(t_out, float) - t0) / h
    lo = np.clip(np.floor(pos + 1e-9), 0, n_steps).astype(np.int64)
    on = np.abs(pos - lo) <= 1e-9
    hi = np.minimum(lo + 1, n_steps)
    return np.unique(np.concatenate([lo, hi[~on]]))


def run_stepper(run: Run, stepper: Stepper) -> Transient:
    """A fixed-step run of ``stepper`` (mapaccum in chunks, or its compiled library with ``run.jit``).

    The algebraic variables start consistent with the delays' values at t0;
    the step check runs on the start point; only the steps next to the output
    times are stored.
    """
    s, h, t0 = run.system, run.h, run.t0
    n_steps = int(math.ceil((run.t_end - t0) / h - 1e-9))
    if abs(n_steps * h - (run.t_end - t0)) > 1e-9 * max(1.0, abs(run.t_end)):
        run.notes.append(f"t_end - t0 = {run.t_end - t0:g} is not a multiple of h = {h:g}: the run ends at "
                         f"t = {t0 + n_steps * h:.12g}")
    run.notes.extend(stepper.notes)
    # consistent start: a constant past at rest (lpre_sym.core.start, as NAME_init); else the algebraic
    # variables solved with the delays' values at t0 of the given past
    if s.nd and run.past is None:
        z0 = consistent_z(s, run.x0, run.z0, run.u0, run.p, at_rest=True)
    else:
        hist_tmp = stepper.initial_history(run.x0, run.z0, run.u0, run.p, run.past, t0=t0)
        z0 = consistent_z(s, run.x0, run.z0, run.u0, run.p, stepper.delays_at(hist_tmp, t0))
    if run.warn:
        _step_check(s, run.method, h, run.x0, z0, run.u0, run.p, run.notes, run.substeps, check=run.check)
    hist0 = stepper.initial_history(run.x0, z0, run.u0, run.p, run.past, t0=t0)
    d0 = stepper.delays_at(hist0, t0)
    # the stored points: every step, or only those t_out needs (decimation while running)
    pts = _stored_points(n_steps, t0, h, run.t_out)
    n_pts = n_steps + 1 if pts is None else pts.size
    X, Z, Y = np.empty((n_pts, s.nx)), np.empty((n_pts, s.nz)), np.empty((n_pts, s.ny))
    S = np.zeros(n_pts, dtype=np.intc)
    first = 1 if pts is None or pts[0] == 0 else 0   # row of the first point a step produces
    if first:
        X[0], Z[0], Y[0] = run.x0, z0, _outputs_at(s, run.x0, z0, run.u0, run.p, d0)
    keep = None if pts is None else pts[first:] - 1
    out = (X[first:], Z[first:], Y[first:], S[first:])
    uc, ub = (None, _u_block(run, stepper)) if run.varying else (run.u0, None)
    loop = _run_jit if run.jit else _run_mapaccum
    jumps = run_jumps(run.inputs, t0, t0 + n_steps * h, 1e-9 * h)
    if jumps.size:
        done, last, hist_end, extra = _run_pieces(run, stepper, loop, hist0, n_steps, keep, ub, out, jumps,
                                                  _chunk_steps(n_steps, stepper))
    else:
        (done, last, hist_end), extra = loop(run, stepper, hist0, n_steps, keep, uc, ub, out), 0
    t_pts = t0 + h * (np.arange(n_steps + 1) if pts is None else pts)
    cost = stepper.run_cost(done + extra, hist_end)   # a multistep stepper counts its starter steps in the history
    run.notes.extend(stepper.run_notes(hist_end))
    arrays = (X, Z, Y, S, t_pts, pts)
    if last is not None:
        raise _nonfinite(run, arrays, cost, done, last, n_steps)
    status = _status_per_output(run, S, pts, n_steps)
    _newton_notes(run, stepper, status, t_pts, pts)
    vals = _values(run, arrays, n_pts)
    t = t_pts
    if run.t_out is not None:
        vals = {n: np.interp(run.t_out, t_pts, v) for n, v in vals.items()}
        if not _on_grid(run.t_out, t0, h):
            run.notes.append("t_out is off the step grid: values linearly interpolated between steps")
        t = run.t_out
    return Transient(t, vals, run.names, cost, run.method, h, run.notes, status, s.name)


def _u_block(run: Run, stepper: Stepper):
    """``u_block(a, b)``: the inputs of steps a..b-1, one row per step, column j*nu + i the input i at
    stage time j."""
    s, ncol = run.system, stepper.n_ucols

    def u_block(a, b):
        starts = run.t0 + run.h * np.arange(a, b)[None, :]
        times = starts + run.h * stepper.u_times[:, None]   # ncol x (b - a)
        blk = np.zeros((b - a, ncol, s.nu))
        for i, inp in enumerate(run.inputs):
            blk[:, :, i] = _sample_pieces(inp, times, starts, run.h).T
        return blk.reshape(b - a, ncol * s.nu)
    return u_block


def _values(run: Run, arrays, upto: int) -> dict:
    """The run's values by name at its first ``upto`` stored points (inputs sampled there)."""
    s = run.system
    X, Z, Y, _, t_pts, _ = arrays
    vals = dict(zip(s.x_names, X[:upto].T))
    vals.update(zip(s.z_names, Z[:upto].T))
    vals.update(zip(s.y_names, Y[:upto].T))
    for i, inp in enumerate(run.inputs):
        vals[s.u_names[i]] = _sample(inp, t_pts[:upto])
    return vals


def _nonfinite(run: Run, arrays, cost, done, last, n_steps) -> SimulationError:
    """The error of a run that became non-finite, with the transient up to there."""
    s, h = run.system, run.h
    X, Z, Y, S, t_pts, pts = arrays
    k = done - 1  # step k produced point k+1
    col = k + 1
    culprit, value = "a state before its physical limits", float("nan")
    for names_, arr in zip((s.x_names, s.z_names, s.y_names), last):
        nf = [(n, arr[i]) for i, n in enumerate(names_) if not np.isfinite(arr[i])]
        if nf:
            culprit, value = repr(nf[0][0]), nf[0][1]
            break
    upto = col if pts is None else int(np.searchsorted(pts, col))
    st_part = S[1:upto].astype(float) if pts is None else S[:upto].astype(float)
    part = Transient(t_pts[:upto], _values(run, arrays, upto), run.names, {**cost, "steps": k}, run.method, h,
                     run.notes, st_part, s.name)
    return SimulationError(
        f"model {s.name!r}: the transient became non-finite at t = {run.t0 + col * h:.6g} (step {k + 1} of "
        f"{n_steps}, method {run.method}, h = {h:g}): {culprit} is {value}. "
        "Check the step against the stability limit (lpre_sym.step_advice) and the model's domain; "
        "the result up to there is in the exception's .result", part)


def _status_per_output(run: Run, S, pts, n_steps) -> np.ndarray:
    """Each step's status, or per output time the largest code of the steps since the previous one."""
    if pts is None or run.t_out is None:
        return S[1:].astype(float)
    pos = (run.t_out - run.t0) / run.h
    ceil_pt = np.minimum(np.ceil(pos - 1e-9), n_steps).astype(np.int64)
    c = np.searchsorted(pts, ceil_pt)
    cs = np.concatenate([[0], np.cumsum(S >= 1)])
    prev = np.concatenate([[-1], c[:-1]])
    return (cs[c + 1] - cs[prev + 1] > 0).astype(float)


def _newton_notes(run: Run, stepper: Stepper, status, t_pts, pts) -> None:
    """Note and warn of the steps whose unrolled Newton iterations did not converge."""
    nb = int(np.count_nonzero(status == 1))
    if not nb:
        return
    times = t_pts[1:] if pts is None or run.t_out is None else run.t_out
    first_t = float(times[int(np.flatnonzero(status == 1)[0])])
    where = "step(s)" if pts is None else "output interval(s)"
    what = (f"of {stepper.method.label} (its step equations and algebraic variables)"
            if getattr(stepper.method, "implicit", False) else "for the algebraic variables")
    msg = (f"the {run.newton_iters} Newton iterations {what} did not converge in {nb} {where} "
           f"(first at t = {first_t:.6g}); raise newton_iters or reduce h")
    run.notes.append(msg)
    warn(f"model {run.system.name!r}: {msg}", LpreWarning)


def _chunk_fun(stepper: Stepper, n_in: int):
    """The step iterated n_in times (mapaccum). Building one mapaccum costs O(N) and nesting them
    is slower still, so long runs call this chunk repeatedly (a Python loop over chunks, not steps)."""
    return memo(stepper, "chunks", n_in, lambda: stepper.step.mapaccum("steps", n_in, 2))


_CHUNK_STEPS = 2000


def _store(keep, a, stop, src, dst, S, So):
    """Copy the kept steps among a..a+stop-1 of one chunk (src: (n, n_in) arrays) into dst rows;
    So[row] gets the largest code of the steps since the previous kept one."""
    if keep is None:
        for A, D in zip(src, dst):
            D[a:a + stop] = A[:, :stop].T
        So[a:a + stop] = S[:stop]
        return
    lo, hi = np.searchsorted(keep, [a, a + stop])
    sel = keep[lo:hi] - a
    for A, D in zip(src, dst):
        D[lo:hi] = A[:, sel].T
    seg = np.searchsorted(keep, np.arange(a, a + stop))
    ok = seg < keep.size
    np.maximum.at(So, seg[ok], S[:stop][ok].astype(So.dtype))


def _chunk_steps(n: int, stepper: Stepper) -> int:
    """The steps of one mapaccum chunk of a run of ``n`` steps."""
    return max(1, min(n, _CHUNK_STEPS, _CHUNK_DOUBLES // max(1, stepper.nhist)))


def _run_mapaccum(run: Run, stepper: Stepper, hist0, n, keep, u_const, u_block, out, chunk=None):
    """Step with CasADi's mapaccum in chunks, storing only ``keep`` (see :func:`run_stepper`); returns
    (steps done, (x, z, y) of the failing step or None, the history after the last step done). ``chunk``: the
    steps per chunk (default :func:`_chunk_steps`)."""
    x0, p, t0 = run.x0, run.p, run.t0
    n_in = chunk or _chunk_steps(n, stepper)
    F = _chunk_fun(stepper, n_in)
    nu, ncol = stepper.nu, stepper.n_ucols
    Xo, Zo, Yo, So = out
    x, hist = x0, hist0
    for a in range(0, n, n_in):
        m = min(n_in, n - a)
        if u_block is None:
            Um = np.repeat(np.asarray(u_const, float).reshape(nu, 1), n_in, 1) if nu else np.zeros((0, n_in))
        else:
            blk = u_block(a, a + m)
            if m < n_in:  # pad the last chunk; the extra steps are discarded
                blk = np.vstack([blk, np.repeat(blk[-1:], n_in - m, 0)])
            # the nu x ncol matrix of each step, steps side by side
            Um = blk.reshape(n_in, ncol, nu).transpose(2, 0, 1).reshape(nu, n_in * ncol)
        tk = t0 + stepper.h * np.arange(a, a + n_in)
        with np.errstate(all="ignore"):
            Xc, Hc, Zc, Sc, Yc = F(x, hist, Um, p, tk.reshape(1, -1))
        Xm, Zm, Ym = _mat(Xc, stepper.nx, n_in), _mat(Zc, stepper.nz, n_in), _mat(Yc, stepper.ny, n_in)
        Sm = np.array(Sc, dtype=float).ravel()[:m]
        bad = np.flatnonzero(Sm >= 2)
        stop = int(bad[0]) + 1 if bad.size else m
        _store(keep, a, stop, (Xm, Zm, Ym), (Xo, Zo, Yo), Sm, So)
        Hm = _mat(Hc, stepper.nhist, n_in)
        if bad.size:
            j = stop - 1
            return a + stop, (Xm[:, j], Zm[:, j], Ym[:, j]), Hm[:, j]
        x = Xm[:, m - 1] if stepper.nx else x
        hist = Hm[:, m - 1] if stepper.nhist else hist
    return n, None, np.asarray(hist, float).ravel()


def _run_jit(run: Run, stepper: Stepper, hist0, n, keep, u_const, u_block, out, chunk=None):
    """The steps in the stepper's compiled library (built, or loaded from the disk cache, once per stepper;
    ``chunk`` is for the mapaccum loop's signature)."""
    compile_stepper = run.compile_stepper
    if compile_stepper is None:
        raise CompilerError("jit=True needs the C code generator (lpre_sym.jit_stepper); run with jit=False")
    compiled = memo(stepper, "jit", None, lambda: compile_stepper(stepper))
    p = np.asarray(run.p, float)
    for name, val in compiled.frozen.items():
        if p[list(stepper.p_names).index(name)] != val:
            raise SpecError(f"parameter {name!r} sets a delay time and is frozen in the compiled step at {val}; "
                            "run with jit=False to change it")
    hist_end = np.zeros(compiled.nhist)
    _, _, _, _, done, last = compiled.run_sampled(run.x0, hist0, p[compiled.p_index], run.t0, n, keep, u=u_const,
                                                  u_block=u_block, out=out, history_out=hist_end)
    note = "jit: compiled step (lpre_sym.codegen)"
    if note not in run.notes:   # (a run through the jumps of step inputs calls it once per piece)
        run.notes.append(note)
    return done, last, hist_end

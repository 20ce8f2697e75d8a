"""Fixed-step runs of a stepper through the jumps of step inputs (:func:`lpre_sym.steps`), piece by piece.

Between jumps the run's own loop (``mapaccum`` or the compiled library) takes
the uniform steps; each step takes the value of the piece it lies in. At a
jump time on the step grid the algebraic variables are solved with the new
inputs (the stored point there shows the values right of the jump) and a
multistep method restarts with its starter. A step that contains a jump is
split there: each part is one step of a stepper of the part's length (built
once per length and memoised on the run's stepper, called as a CasADi
Function also with ``jit=True``), a multistep method restarting before each
part and after the split step (its uniform grid is broken there). Exact delays
in shift registers need the uniform grid: a jump off it is refused there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Optional

import numpy as np

from ..core.kernels import consistent_z
from ..core.memo import memo
from ..errors import LpreWarning, SpecError, warn
from .base import Run, _outputs_at
from .explicit import Stepper, build_stepper
from .inputs import _sample, _sample_pieces
from .multistep import MultistepStepper, multistep_stepper
from .piecewise import jumping_delays, on_grid

__all__ = []


@dataclass
class _Pieces:
    """The state between the pieces: the point reached, the codes of the steps after the last stored point,
    the steps added by splits."""

    x: Any
    hist: Any
    pending: int = 0
    extra: int = 0


def _run_pieces(run: Run, stepper: Stepper, loop, hist0, n: int, keep, u_block, out, jumps: np.ndarray,
                chunk: int):
    """The run of :func:`lpre_sym.integrate.fixed.run_stepper` through the jump times ``jumps`` (in
    ``(t0, t0 + n h]``); ``loop`` is its loop (``_run_mapaccum`` or ``_run_jit``), ``chunk`` its mapaccum chunk
    for the whole run. Returns (uniform steps done,
    (x, z, y) of the failing step or None, the history after the last step, the steps added by splits)."""
    s, h, t0 = run.system, run.h, run.t0
    k_on, J = on_grid(jumps, t0, h, n)
    kstep = np.where(k_on >= 0, k_on, np.floor((J - t0) / h).astype(np.int64)).clip(0, n)
    off = k_on < 0
    if s.nd and np.any(off):
        T = float(J[off][0])
        raise SpecError(f"input {_owner(run, T)!r} jumps at t = {T:.12g}, inside a step of h = {h:g}: the delays' "
                        "shift registers (h longer than the shortest delay, delay_history='register' or "
                        "substeps) need the uniform step grid; put the jump on it (t0 + k h), or use h at most "
                        "the shortest delay with delay_history='dense', which splits the step")
    found = jumping_delays(s, [i for i, inp in enumerate(run.inputs) if inp.steps is not None]) if s.nd else []
    if found:
        msg = (f"the delayed expression {found[0][0]!r} jumps with the step input {found[0][1]!r}: the shift "
               "registers interpolate across the jump (first order there); with h at most the shortest delay "
               "and delay_history='dense' the jump is kept exact")
        run.notes.append(msg)
        warn(msg, LpreWarning)
    st = _Pieces(np.asarray(run.x0, float), np.asarray(hist0, float))
    a = 0
    for k in np.unique(kstep):
        k = int(k)
        if k > a:
            done, last = _segment(run, stepper, loop, st, a, k, keep, u_block, out, chunk)
            if last is not None:
                return a + done, last, st.hist, st.extra
        if np.any((kstep == k) & ~off):
            _jump(run, stepper, st, t0 + k * h, _row(keep, k - 1), out)
        a = k
        inner = np.sort(J[(kstep == k) & off])
        if inner.size:
            last = _split_step(run, stepper, st, k, inner, keep, out)
            if last is not None:
                return k + 1, last, st.hist, st.extra
            a = k + 1
    if a < n:
        done, last = _segment(run, stepper, loop, st, a, n, keep, u_block, out, chunk)
        if last is not None:
            return a + done, last, st.hist, st.extra
    _notes(run, stepper, jumps.size, int(np.unique(kstep[off]).size))
    return n, None, st.hist, st.extra


def _notes(run: Run, stepper: Stepper, n_jumps: int, n_split: int) -> None:
    what = f"step inputs: {n_jumps} jump(s) integrated exactly"
    if run.system.nd:
        what = (f"step inputs: {n_jumps} jump(s) taken between steps (the delays' shift registers do not land on "
                "the breaking points T + τ they make; with h at most the shortest delay and "
                "delay_history='dense' they do)")
    if n_split:
        what += f", {n_split} step(s) split at them"
    if isinstance(stepper, MultistepStepper) and stepper.steps > 1:
        what += f"; {stepper.method.label} restarted with its starter after each"
    run.notes.append(what)


def _owner(run: Run, T: float) -> str:
    """The name of the (first) input that jumps at ``T``."""
    best = min((float(np.min(np.abs(inp.steps[0] - T))), inp.name) for inp in run.inputs if inp.steps is not None)
    return best[1]


def _row(keep, j: int) -> Optional[int]:
    """The row of ``out`` that holds the point after step ``j`` (None: not stored)."""
    if j < 0:
        return None
    if keep is None:
        return j
    i = int(np.searchsorted(keep, j))
    return i if i < keep.size and keep[i] == j else None


def _segment(run: Run, stepper: Stepper, loop, st: _Pieces, a: int, b: int, keep, u_block, out, chunk: int):
    """The uniform steps ``a .. b-1`` by the run's loop from ``st`` (its point at ``t0 + a h``); the stored points
    into ``out``; ``st`` moves to the end. Returns (steps done, (x, z, y) of the failing step or None)."""
    s, h = run.system, run.h
    sub = replace(run, x0=st.x, t0=run.t0 + a * h)

    def ub(i, j):
        return u_block(i + a, j + a)
    m = b - a
    # mapaccum chunks of a power of two (at most the run's): a few chunk Functions for pieces of any length
    n_in = min(chunk, 1 << max(0, math.ceil(math.log2(m))))
    if keep is None:
        views = tuple(A[a:b] for A in out)
        done, last, hist_end = loop(sub, stepper, st.hist, m, None, None, ub, views, chunk=n_in)
        if done:
            st.x = out[0][a + done - 1].copy()
    else:
        lo, hi = np.searchsorted(keep, [a, b])
        ksel = keep[lo:hi] - a
        kk = np.union1d(ksel, [m - 1]).astype(np.int64)   # (the segment's last point: where the next one starts)
        tmp = (np.empty((kk.size, s.nx)), np.empty((kk.size, s.nz)), np.empty((kk.size, s.ny)),
               np.zeros(kk.size, dtype=np.intc))
        done, last, hist_end = loop(sub, stepper, st.hist, m, kk, None, ub, tmp, chunk=n_in)
        rows = np.searchsorted(kk, ksel)
        for A, T in zip(out[:3], tmp[:3]):
            A[lo:hi] = T[rows]
        S = tmp[3][rows].copy()
        if S.size:   # the codes of the steps since the stored point before this piece
            S[0] = max(int(S[0]), st.pending)
            st.pending = 0
        out[3][lo:hi] = np.maximum(out[3][lo:hi], S)
        if not (ksel.size and ksel[-1] == m - 1):
            st.pending = max(st.pending, int(tmp[3][-1]))
        st.x = tmp[0][-1].copy()
    st.hist = np.asarray(hist_end, float).ravel()
    return done, last


def _inputs_at(run: Run, t: float) -> np.ndarray:
    """The inputs at ``t`` (a step input's value right of a jump there)."""
    return np.array([_sample(inp, np.array([t]))[0] for inp in run.inputs]) if run.inputs else np.zeros(0)


def _jump(run: Run, stepper: Stepper, st: _Pieces, t: float, row: Optional[int], out) -> None:
    """At a jump time ``t``: the algebraic variables solved with the new inputs (into the history), a multistep
    method restarted, the stored point there (``row``) given the values right of the jump."""
    s = run.system
    u = _inputs_at(run, t)
    hist = st.hist.copy()
    d = stepper.delays_at(hist, t)
    zsl = stepper.hist_slices.get("z")
    z = np.zeros(0)
    if s.nz:
        z = consistent_z(s, st.x, hist[zsl] if zsl is not None else run.z0, u, run.p, d)
        if zsl is not None:
            hist[zsl] = z
    _restart(stepper, hist)
    st.hist = hist
    if row is not None:
        out[1][row] = z
        out[2][row] = _outputs_at(s, st.x, z, u, run.p, d)


def _restart(stepper: Stepper, hist: np.ndarray) -> None:
    """A multistep method takes its starter from the point of ``hist`` on (one valid point)."""
    if isinstance(stepper, MultistepStepper):
        hist[stepper.hist_slices["count"]] = 1.0


def _split_step(run: Run, stepper: Stepper, st: _Pieces, k: int, inner: np.ndarray, keep, out):
    """Step ``k`` split at the jump times ``inner`` inside it, each part one step of its length; the stored
    point at its end. Returns (x, z, y) of a failing part, or None."""
    h, t0 = run.h, run.t0
    pts = np.concatenate([[t0 + k * h], inner, [t0 + (k + 1) * h]])
    worst = 0
    _restart(stepper, st.hist)
    xn = zn = yn = None
    for i in range(pts.size - 1):
        if i:
            _jump(run, stepper, st, float(pts[i]), None, out)
        xn, zn, status, yn = _partial(run, stepper, st, float(pts[i]), float(pts[i + 1]))
        worst = max(worst, status)
        if status >= 2:
            return xn, zn, yn
    _restart(stepper, st.hist)
    st.extra += pts.size - 2
    r = _row(keep, k)
    if r is None:
        st.pending = max(st.pending, worst)
        return None
    out[0][r], out[1][r], out[2][r] = xn, zn, yn
    out[3][r] = max(worst, st.pending) if keep is not None else worst
    st.pending = 0
    return None


def _partial(run: Run, stepper: Stepper, st: _Pieces, ta: float, tb: float):
    """One step from ``ta`` to ``tb`` by a stepper of that length; ``st`` moves to ``tb``. Returns
    (x, z, status, y) there."""
    s = run.system
    hh = tb - ta
    sp = memo(stepper, "partial_steppers", float(hh), lambda: _stepper_of_length(run, stepper, hh), 16)
    U = np.zeros((s.nu, sp.n_ucols))
    for i, inp in enumerate(run.inputs):
        U[i] = _sample_pieces(inp, ta + hh * sp.u_times, ta, hh)
    with np.errstate(all="ignore"):
        xn, hn, zn, status, yn = sp.step(st.x, st.hist, U, run.p, ta)
    st.x = np.array(xn, dtype=float).ravel()
    st.hist = np.array(hn, dtype=float).ravel()
    return st.x, np.array(zn, dtype=float).ravel(), int(float(status)), np.array(yn, dtype=float).ravel()


def _stepper_of_length(run: Run, stepper: Stepper, hh: float) -> Stepper:
    """The run's stepper with the step ``hh`` (the same method, options and history layout)."""
    if isinstance(stepper, MultistepStepper):
        return multistep_stepper(run.system, stepper.method, hh, newton_iters=stepper.newton_iters,
                                 newton_tol=stepper.newton_tol, input_mode=stepper.input_mode)
    return build_stepper(run.system, stepper.method, hh, step_lag=run.step_lag, substeps=run.substeps,
                         newton_iters=stepper.newton_iters, newton_tol=stepper.newton_tol,
                         input_mode=stepper.input_mode)

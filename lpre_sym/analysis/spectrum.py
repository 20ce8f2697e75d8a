"""The exact spectrum of the linearised delay system.

The roots λ of the delay system are the zeros of det M(λ), M the augmented
characteristic matrix of :class:`lpre_sym.DelayedLinearization` in
w = [δx; δz; δd] (ODEs, index-1 DAEs, delays of algebraic variables, of
inputs and of other delays alike). :func:`exact_spectrum` finds *all* of them
in a window of the complex plane in three steps:

1. **Seeds.** The eigenvalues of the linear system with every delay replaced
   by a chain of Padé P_{6,6} links (realised link by link, so it stays well
   conditioned), the number of links per delay chosen from |λ|τ over the box
   so that every link sees |λτ/k| ≤ 3, where P_{6,6} matches e^{−z} to
   about 1e-7. For more than 40 states, where that eigenproblem would cost
   several eigen-analyses of the model, the eigenvalues of the delay-free
   part A0 near the window and a grid of starts instead.
2. **Refinement.** Batched Newton on log Δ: λ ← λ − 1/(d log Δ/dλ), to a
   relative step of ``tol``; converged roots are folded to Im λ ≥ 0, roots
   within rounding of the real axis made exactly real, duplicates merged.
3. **Certificate.** The number of roots in the symmetric box
   re_min ≤ Re λ ≤ re_max, |Im λ| ≤ ω_max is counted by the argument
   principle; Δ(λ̄) = conj Δ(λ) makes the winding along the lower half the
   mirror of the upper half, so only the upper half path is sampled,
   adaptively (a segment is halved while the phase of Δ changes by more
   than π/4 along it or |d log Δ/dλ| times its length exceeds π/2). The box
   edges are nudged away from roots. If fewer roots were found than
   counted, strips of the box with a deficit are halved and counted again,
   and narrow ones get grids of Newton starts; if the counts still differ,
   :class:`SpectrumError`.

The sampled count is a heuristic: a cluster of roots near the path between
two samples can fool it. :func:`lpre_sym.stability` therefore
*validates* its counts (:mod:`lpre_sym.analysis.validated`): on each
segment of the sampled path, with midpoint m, half-length r and constant
positive diagonal scalings D1, D2 of the (x, d) characteristic matrix N(λ)
(det N = Δ), an a-priori bound Lr ≥ ‖D1(N(λ) − N(m))D2‖₂ for |λ − m| ≤ r
and q = Lr/σ_min(D1N(m)D2) ≤ 1/2 prove N nonsingular on the segment, and
bound its phase change (Σ Arg(1 + x_j), |x_j| ≤ q the eigenvalues of
(D1N(m)D2)⁻¹D1(N(λ) − N(m))D2), so the phase change is exact; a segment
that fails is cut. The derivation and the rounding margin are in
:mod:`lpre_sym.analysis.certificate`.

Δ is the determinant of the *reduced* characteristic matrix (algebraic
variables eliminated by the constant index-1 Schur complement), evaluated by
:class:`lpre_sym.analysis.determinant._Det` in one of two forms chosen per
point so that neither overflow nor cancellation can corrupt its phase: the
delay form det(λI − A0)·det(I − E(λ)(Ed + Ex(λI − A0)⁻¹F)) through one
eigen-decomposition of A0 (O(n_x n_d²) per point), and the state form
det(λI − A0 − Σ_p e^{−λθ_p}A_p) with rows scaled by e^{−max(0, −Re λ)·T_i} —
the one that stays exact far in the left half-plane, where several delays
behind one variable make the augmented matrix cancel to e^{−700} of its
entries.

Large models (more than :data:`lpre_sym.analysis.sparse_det.SPARSE_MIN`
unknowns n_x + n_z + n_d) take the sparse path of
:mod:`lpre_sym.analysis.sparse_det`: Δ from a sparse LU of the augmented
matrix M(λ) (no dense matrix, no eigen-decomposition), roots refined by a
Rayleigh-functional iteration, Newton starts from shift-invert eigen-solves
of the sparse Padé-chain model. Before any evaluation the search is costed
(:func:`lpre_sym.analysis.contour._work_estimate`) and refused above
``budget``.

The pieces live in :mod:`lpre_sym.analysis.determinant` (Δ and the a-priori
bounds), :mod:`lpre_sym.analysis.contour` (region, seeds, Newton, counts) and
:mod:`lpre_sym.analysis.validated` (the validated count); this module holds
the search that joins them and the public functions.

The default window follows the band: ``re_min = −10·f_max`` holds every mode
in 0..f_max with a logarithmic decrement up to 10, and the window searched
is returned in ``info["window"]``. For the verdict on the whole half-plane
see :func:`lpre_sym.stability`.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from ..core.validate import MAX_FREQUENCIES, _shown, check_bool, check_int, check_range
from ..errors import SpecError, SpectrumError
from .contour import (_check_box_budget, _count_box, _dedupe, _multiplicity, _newton, _region,
                      _seeds, _snap_real)
from .determinant import _Det, re_bound
from .equilibrate import equilibrated
from .linear import DelayedLinearization, delayed_linearization

__all__ = ["exact_spectrum", "characteristic_function", "re_bound"]


# ---------------------------------------------------------------------------
# public functions
# ---------------------------------------------------------------------------

def exact_spectrum(model, f_max: float = 50.0, op=None, *, re_min: Optional[float] = None,
                   re_max: Optional[float] = None, tol: float = 1e-12, seeds=None,
                   return_info: bool = False, max_points: int = 200_000, validate: bool = False,
                   budget: Optional[float] = None):
    """All characteristic roots of the exact (unapproximated) delay system in a box.

    Finds every root λ of det M(λ) = 0 — equivalently of
    det(λE − J₀ − Σ_k J_k e^{−λτ_k}) for the model linearised at ``op`` —
    with ``0 ≤ Im λ ≤ 2π f_max`` and ``re_min ≤ Re λ ≤ re_max``, and checks
    that none is missing by the argument principle (see the module
    docstring for the method): by default the phase of det M is followed by
    adaptive sampling; with ``validate=True`` every segment of the contour
    is proved free of roots with its exact phase change, as in
    :func:`lpre_sym.stability` (whose whole-half-plane verdict is validated
    by default).

    Parameters
    ----------
    model : Model or System
        With or without delays (without: the eigenvalues in the box); ODEs
        or index-1 DAEs.
    f_max : float
        Upper frequency in Hz (a finite number > 0; the box it sets must be
        countable within ``max_points``).
    op : OperatingPoint or dict, optional
        Default: ``steady_state(model)``.
    re_min : float, optional
        Left edge of the real-part window, s⁻¹, negative. Default
        ``−10·f_max``: every mode in 0..f_max with a logarithmic decrement up
        to 10 (Re λ = −δ f ≥ −10 f) is inside.
    re_max : float, optional
        Right edge. Default: the a-priori bound of :func:`re_bound` (no root
        lies to its right) plus a margin, so no root is left out on the
        right.
    tol : float
        Newton stops at a relative step ``|Δλ| ≤ tol·max(1, |λ|)``; in (0, 1e-3).
    seeds : array_like of complex, optional
        Newton starts to use *instead of* the automatic seeding (and with no
        retries); the completeness certificate still applies, so too few
        seeds raise :class:`SpectrumError`. Meant for tests and for users
        who know where the roots are.
    return_info : bool
        Also return a dict: ``window`` (the window searched: ``re_min``,
        ``re_max``, ``im_min``, ``im_max`` in s⁻¹ and rad/s, ``f_max``),
        ``count`` (argument-principle count in the symmetric box), ``found``
        (roots found there, conjugates and multiplicities included), ``box``
        (re_lo, re_hi, ω of the counting box), ``contour_points``, ``seeds``
        (number of Newton starts), ``counts``, ``residuals`` (σ_min of the
        reduced characteristic matrix at each returned root relative to the
        size of its terms), ``re_bound``, ``validated`` and ``segments``
        (see ``validate``).
    max_points : int
        Budget of contour points per count, in [1000, 10⁸].
    validate : bool
        Validate each count segment by segment (models of up to 60 unknowns
        n_x + n_d; ``info["validated"]`` says whether it was done, and
        ``info["segments"]`` on how many segments). Slower (``python -m benchmarks
        spectrum`` prints the ratio on the bundled LPRE model); a count that cannot be validated raises
        :class:`SpectrumError` as a failed count does.
    budget : float, optional
        Work budget in estimated seconds (> 0, ``math.inf`` for none; default
        :data:`lpre_sym.analysis.contour.WORK_BUDGET`). Before any evaluation the
        search is costed from the size of the model (unknowns, nonzeros of
        M(λ) and the fill of its sparse LU) and the contour points the box
        needs; a search estimated above the budget raises
        :class:`SpectrumError` naming what to change. Models above
        :data:`lpre_sym.analysis.sparse_det.SPARSE_MIN` unknowns are evaluated
        through a sparse LU of M(λ) (:mod:`lpre_sym.analysis.sparse_det`).

    Returns
    -------
    numpy.ndarray of complex
        The roots, sorted by imaginary part then real part; real roots have
        an imaginary part of exactly 0; a multiple root is repeated.

    Raises
    ------
    SpectrumError
        When the roots found and the argument-principle count differ after
        every retry (the message gives both counts), or when the phase of Δ
        cannot be followed along an edge of the box (the message names the
        edge and what to change).
        Before any evaluation, when the estimated work exceeds ``budget``.
    SpecError
        For a bad ``f_max``, ``re_min`` (it must be negative), ``re_max``
        (it must exceed ``re_min``), ``tol`` or ``budget``; before any evaluation, for a
        box whose roots (about ``2 f_max Στ`` chain roots) need more than
        ``max_points`` contour points, or dense matrices beyond the memory
        available (the message gives the size).
    ModelError
        For an ``op`` computed for another model (other parameters or
        parameter values, inputs or variables): compute
        ``steady_state(model)``.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x")
    >>> m.ode(x, -m.delay(x, 1.0, name="d"))        # λ + e^{−λ} = 0
    >>> lam = exact_spectrum(m, f_max=1.0, re_min=-5.0)
    >>> complex(lam[0].round(6))
    (-0.318132+1.337236j)
    """
    f_max, re_min, re_max, tol, max_points, validate, seeds = _check_arguments(
        f_max, re_min, re_max, tol, max_points, validate, seeds)
    check_bool(return_info, "return_info", "exact_spectrum")
    budget = check_range(budget, "budget", "exact_spectrum", lo=0.0, hi=math.inf, lo_open=True, hi_open=False,
                         unit="s", why="the work budget in estimated seconds", allow_none=True)

    dl = model if isinstance(model, DelayedLinearization) else delayed_linearization(model, op)
    w_max = 2 * np.pi * f_max
    _check_box_budget(dl, "exact_spectrum", w_max, re_min, max_points,
                      "lower f_max, or raise max_points", budget)
    dl = equilibrated(dl)   # counted in equilibrated variables: the units change no count
    cm = _Det(dl)
    rb = _region(cm, 0.0, shifts=False)
    if rb["ok"]:
        # no root has Re λ ≥ 0 outside the disc |λ| ≤ R
        bound = 0.0 if rb["empty"] else max(0.0, rb["re_hi"])
        if cm.nx <= 60:
            bound = min(bound, re_bound(dl))
    else:
        bound = re_bound(dl)
    re_hi_user = re_max if re_max is not None else bound + max(1.0, 0.05 * abs(bound))
    if re_hi_user <= re_min:
        # every root lies left of re_min: an empty box, still counted
        re_hi_user = re_min + 1.0
    size = math.hypot(re_hi_user - re_min, w_max)
    tau_sum = float(np.sum(dl.taus)) if dl.system.nd else 0.0
    h0 = min(size / 64, 0.5 / tau_sum if tau_sum > 0 else size / 64)
    margin = 1e-3 * size
    # the counting box (re_lo, re_hi, ω), slightly larger than the requested one
    box = [re_min - margin, re_hi_user + margin, w_max + margin]
    st = _Search(cm, box, size, h0, tol, max_points, validate=validate)

    if seeds is not None:
        st.newton(seeds)
    else:
        st.newton(_seeds(dl, cm, box))
    count = st.count_all()
    if st.n_found(count) < count and seeds is None:
        st.subdivide(count, tau_sum)
        count = st.count_all()
    n_found = st.n_found(count)
    if n_found != count:
        raise SpectrumError(
            f"exact_spectrum of model {dl.system.name!r}: the argument principle counts {count} roots in "
            f"the box {box[0]:.6g} < Re λ < {box[1]:.6g}, |Im λ| < {box[2]:.6g} (conjugates included) but "
            f"{n_found} were found from {st.n_seeds} Newton starts; the spectrum is not returned incomplete — "
            + ("give seeds near the missing roots, or a window with re_min closer to 0" if seeds is None
               else "give more seeds"))
    inside, mult = st.inside()
    roots = np.repeat(inside, mult)
    hi = re_max if re_max is not None else np.inf
    sel = (roots.imag >= 0) & (roots.imag <= w_max) & (roots.real >= re_min) & (roots.real <= hi)
    roots = roots[sel]
    roots = roots[np.lexsort((roots.real, roots.imag))]
    if not return_info:
        return roots
    info = dict(count=count, found=n_found, box=tuple(box), contour_points=st.points, seeds=st.n_seeds,
                counts=st.n_counts, residuals=cm.residuals(roots), re_bound=bound,
                validated=bool(st.vstats is not None and st.vstats["validated"]),
                segments=int(st.vstats["segments"]) if st.vstats else 0,
                window=dict(re_min=re_min, re_max=re_hi_user if re_max is None else re_max,
                            im_min=0.0, im_max=w_max, f_max=f_max))
    return roots, info


#: The largest ``max_points`` (contour points per count).
MAX_POINTS_CAP = 10 ** 8


def _check_arguments(f_max, re_min, re_max, tol, max_points, validate, seeds):
    """The numeric arguments of :func:`exact_spectrum`, checked before any evaluation."""
    who = "exact_spectrum"
    # no cap on f_max and re_min here: _check_box_budget refuses a box too large to count (or not finite)
    f_max = check_range(f_max, "f_max", who, lo=0.0, hi=math.inf, lo_open=True, hi_open=True, unit="Hz")
    if re_min is None:
        re_min = -10.0 * f_max
    else:
        re_min = check_range(re_min, "re_min", who, lo=-math.inf, hi=0.0, lo_open=True, hi_open=True, unit="s^-1",
                             why="the left edge of the window: the roots with Re λ >= 0 are all found by the "
                                 "default window, and for a verdict on the whole half-plane use ls.stability(model)")
    re_max = check_range(re_max, "re_max", who, lo=re_min, hi=math.inf, lo_open=True, hi_open=True, unit="s^-1",
                         why="the right edge of the window, above re_min", allow_none=True)
    tol = check_range(tol, "tol", who, lo=0.0, hi=1e-3, lo_open=True, hi_open=True,
                      why="the relative Newton step of the roots")
    max_points = check_int(max_points, "max_points", who, minimum=1000, maximum=MAX_POINTS_CAP)
    validate = check_bool(validate, "validate", who)
    if seeds is not None:
        given = seeds
        try:
            arr = np.asarray(seeds)
            seeds = arr.astype(complex).ravel() if arr.dtype.kind in "iufc" else None
        except (TypeError, ValueError):
            seeds = None
        if seeds is None:
            raise SpecError(f"{who}: `seeds` must be an array of complex numbers; got {_shown(given)}")
        if not np.all(np.isfinite(seeds)):
            raise SpecError(f"{who}: `seeds` must be finite; got {seeds[~np.isfinite(seeds)][0]!r} among them")
        if seeds.size > MAX_FREQUENCIES:
            raise SpecError(f"{who}: `seeds` holds {seeds.size} Newton starts, more than {MAX_FREQUENCIES}: give fewer")
    return f_max, re_min, re_max, tol, max_points, validate, seeds


class _Search:
    """The state of one search: known roots, the counting box, statistics."""

    def __init__(self, cm, box, size, h0, tol, max_points, validate=False):
        self.cm, self.box, self.size, self.h0, self.tol = cm, box, size, h0, tol
        self.max_points = max_points
        # validated counts (see _validated_phase): statistics, "validated" False once a count was not
        self.vstats = dict(validated=True, segments=0) if validate else None
        self.roots = np.zeros(0, complex)
        self.mult = None
        self.n_seeds = 0
        self.points = 0
        self.n_counts = 0

    def newton(self, starts, maxit=60):
        box = self.box
        # seeds far outside the box only find roots outside it
        L = 0.25 * max(1.0, box[2], abs(box[0]))
        st = np.asarray(starts, dtype=complex).ravel()
        st = st[np.isfinite(st)]
        st = st[(st.real > box[0] - L) & (st.real < box[1] + L) & (np.abs(st.imag) < box[2] + L)]
        self.n_seeds += st.size
        new = _newton(self.cm, st, box, self.tol, maxit=maxit)
        if new.size and getattr(self.cm, "polish", False):
            pol = _newton(self.cm, new, box, self.tol, maxit=4, form="A")
            if pol.size == new.size:
                new = pol
        if new.size:
            new = _snap_real(self.cm, new, box, self.tol)
            self.roots = _dedupe(np.concatenate([self.roots, new]))
            self.mult = None

    def _clear(self, value, axis, outward):
        """Move an edge value away from the known roots (outward = +1 / −1)."""
        gap = 1e-4 * self.size
        r = self.roots.real if axis == "re" else self.roots.imag
        for _ in range(50):
            if not np.any(np.abs(r - value) < gap):
                break
            value += outward * 10 * gap
        return value

    def count(self, re_lo, re_hi, w):
        """Argument-principle count in the symmetric box; nudges the edges
        outward (returned) when a root sits on the contour."""
        where = None
        for attempt in range(6):
            re_lo = self._clear(re_lo, "re", -1)
            re_hi = self._clear(re_hi, "re", +1)
            w = self._clear(w, "im", +1)
            c, used, ok, where = _count_box(self.cm, re_lo, re_hi, w, self.h0, self.max_points, self.vstats)
            self.points += used
            self.n_counts += 1
            if ok:
                return int(round(c)), re_lo, re_hi, w
            re_lo -= 0.0123 * self.size * (attempt + 1) * 0.1
            re_hi += 0.0071 * self.size * (attempt + 1) * 0.1
            w += 0.0093 * self.size * (attempt + 1) * 0.1
        hint = {"left": "move the left edge (re_min) by a few per cent",
                "right": "give re_max (every root lies left of it) a different value",
                "top": "change f_max by a few per cent"}
        key = where.split()[1] if where else "left"
        raise SpectrumError(f"model {getattr(self.cm, 'name', '?')!r}: the argument-principle count could not be "
                            f"resolved on {where}: the phase of det M could not be followed there after six "
                            f"shifts of the edges (a root on that edge, or a cluster of roots very near it); "
                            f"{hint.get(key, hint['left'])}")

    def count_all(self):
        c, self.box[0], self.box[1], self.box[2] = self.count(*self.box)
        return c

    def _in(self, lo, hi, w):
        r = self.roots
        return (r.real > lo) & (r.real < hi) & (r.imag < w)

    def inside(self):
        sel = self._in(*self.box)
        r = self.roots[sel]
        m = self.mult[sel] if self.mult is not None else np.ones(r.size, int)
        return r, m

    def n_found(self, count=None, lo=None, hi=None, w=None):
        lo = self.box[0] if lo is None else lo
        hi = self.box[1] if hi is None else hi
        w = self.box[2] if w is None else w
        sel = self._in(lo, hi, w)
        weights = np.where(self.roots.imag > 0, 2, 1)
        mult = self.mult if self.mult is not None else np.ones(self.roots.size, int)
        n = int(np.sum((weights * mult)[sel]))
        if count is not None and n < count and self.mult is None and self.roots.size:
            # a multiple root counts more than once: find multiplicities
            self.mult = _multiplicity(self.cm, self.roots, self.max_points, self.vstats is not None)
            n = int(np.sum((weights * self.mult)[sel]))
        return n

    def subdivide(self, count, tau_sum, depth=16):
        """Strips in Re with a deficit of roots are halved (counted again);
        once narrow — a few 1/τ_max wide — they get a grid of Newton starts,
        denser at each pass, until every strip's count is matched."""
        box = self.box
        taus = np.asarray(getattr(self.cm, "taus", np.zeros(0)), dtype=float)
        wg = 3.0 / float(np.max(taus)) if taus.size else np.inf
        strips = [(box[0], box[1], 0)]
        for level in range(depth):
            todo = []
            for lo, hi, g in strips:
                c, lo2, hi2, _ = self.count(lo, hi, box[2])
                if self.n_found(c, lo2, hi2, box[2]) < c:
                    todo.append((lo, hi, g, c))
            if not todo:
                return
            strips = []
            for lo, hi, g, c in todo:
                nre = 6 + 2 * g
                if hi - lo <= nre * wg or level >= depth - 4 or len(todo) > 8:
                    nim = max(8, 3 * c, int(math.ceil(box[2] * tau_sum / 2)) + 4) * (g + 1)
                    gr = np.linspace(lo, hi, nre + 2)[1:-1]
                    gi = np.linspace(0.0, box[2], nim)
                    self.newton((gr[:, None] + 1j * gi[None, :]).ravel(), maxit=30)
                    g += 1
                mid = self._clear(0.5 * (lo + hi), "re", 1)
                strips += [(lo, mid, g), (mid, hi, g)]


def characteristic_function(model, op=None) -> Callable:
    """The characteristic function λ ↦ det M(λ) of the linearised delay system.

    det M(λ) = det(λE − J₀ − Σ_k J_k e^{−λτ_k}) up to the constant factor
    det(−∂g/∂z) of the algebraic block — for an ODE model it is the monic
    characteristic quasi-polynomial; its zeros are the roots
    :func:`exact_spectrum` returns. Vectorised over arrays of λ; computed
    from the reduced matrix in the form that stays exact at the point (see
    the module docstring), so it does not overflow in the intermediate steps.

    Parameters
    ----------
    model : Model, System or DelayedLinearization
        The delay system; a DelayedLinearization is used as it is (``op`` is then ignored).
    op : OperatingPoint or dict, optional
        Where to linearise. Default: ``steady_state(model)``.

    Returns
    -------
    callable
        ``det(lam)``: det M at a complex number (a complex) or an array of them (an array of the same
        shape); its attribute ``linearization`` is the DelayedLinearization used.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x")
    >>> m.ode(x, -2 * x + 3 * m.delay(x, 0.5, name="d"))
    >>> F = characteristic_function(m)
    >>> bool(abs(F(1j) - (1j + 2 - 3 * np.exp(-0.5j))) < 1e-12)
    True
    """
    dl = model if isinstance(model, DelayedLinearization) else delayed_linearization(model, op)
    return _CharacteristicFunction(dl)


class _CharacteristicFunction:
    """λ ↦ det M(λ) (see :func:`characteristic_function`), with the linearisation it is of."""

    def __init__(self, dl: DelayedLinearization):
        self.linearization = dl
        self._det = _Det(dl)
        self._const = float(np.linalg.det(-dl.blocks["gz"])) if dl.system.nz else 1.0   # det M = det(−g_z)·Δ

    def __call__(self, lam):
        lam_arr = np.asarray(lam, dtype=complex)
        sign, logabs = self._det.slogdet(lam_arr)
        val = self._const * sign * np.exp(logabs)
        return val.reshape(lam_arr.shape) if lam_arr.ndim else complex(val[0])

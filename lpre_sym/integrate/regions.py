"""Stability and accuracy regions in the hλ plane, rays through them, and step advice (paper 2).

* the regions on grids (:func:`stability_region`, :func:`accuracy_region`),
  optionally in the equal-cost plane ``hλ/N_f``;
* the boundary along a ray (:func:`boundary_along_ray`) and every interval of
  a ray inside a region (:func:`intervals_along_ray`);
* :func:`step_advice`: the largest stable and accurate fixed step for a set
  of Jacobian eigenvalues (paper 2, Fig. 4), :func:`stiffness` and
  :func:`rounding_limit` (paper 2, "Rounding limit");
* :func:`methods_table`: paper 2's table of integration methods.

``z`` always denotes ``hλ`` (or ``hλ/w`` in a cost-normalised plane, where the
method is evaluated at ``z = w·u``). The regions are symmetric about the real
axis because every method has real coefficients.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Tuple

import numpy as np

from ..core.validate import check_int
from ..errors import SpecError
from .registry import PAPER_ROWS, method
from .tableaux import _EPS, ButcherTableau, _check_tols, _positive, _weight

__all__ = ["stability_region", "accuracy_region", "boundary_along_ray", "intervals_along_ray", "StepAdvice",
           "StepCheck", "RoundingCheck", "step_advice", "stiffness", "rounding_limit", "methods_table",
           "ROUNDING_ERROR"]

#: Relative rounding error δ the paper uses for single and double precision.
ROUNDING_ERROR = {"single": 1e-6, "double": 1e-15}

_lookup = method


def _check_kind(kind):
    if kind not in ("stability", "accuracy"):
        raise SpecError(f"unknown region kind {kind!r}; use 'stability' or 'accuracy'")
    return kind


def _grid(re, im):
    re = np.asarray(re, dtype=float)
    im = np.asarray(im, dtype=float)
    if re.ndim == 1 and im.ndim == 1:
        RE, IM = np.meshgrid(re, im)
    else:
        RE, IM = np.broadcast_arrays(re, im)
    return RE + 1j * IM


def stability_region(method, re, im, *, normalize=None):
    """Boolean grid of the stability region ``|R(z)| <= 1``.

    Parameters
    ----------
    method : str or ButcherTableau
    re, im : array_like
        1-D axes (a ``(len(im), len(re))`` meshgrid is built, rows = imaginary
        part, as ``matplotlib.contour`` expects) or broadcastable arrays of
        points.
    normalize : None, "stages", "paper" or float, keyword-only
        Interpret the plane as ``hλ/w`` (``w = N_f``, the paper's cost weight,
        or the float): the method is evaluated at ``z = w·(re + i·im)``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym.methods import stability_region
    >>> m = stability_region("euler", np.array([-1.5, 0.5]), np.array([0.0]))
    >>> m.tolist()
    [[True, False]]
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    return tab.stable(w * _grid(re, im))


def accuracy_region(method, re, im, tol=0.10, damping_tol=0.01, *, normalize=None):
    """Boolean grid of the accuracy region (paper 2's criteria).

    Real points (``im == 0``): ``|T_D/T - 1| <= tol`` and ``R > 0``; complex
    points: natural frequency within ``tol`` (relative) and damping ratio
    within ``damping_tol`` (absolute).  Grid and ``normalize`` as in
    :func:`stability_region`.

    Parameters
    ----------
    method : str or ButcherTableau or LinearMultistep
    re, im : array_like
        Axes of the grid, or broadcastable arrays of points (as for :func:`stability_region`).
    tol : float
        Relative tolerance on time constants (real points) and natural frequencies.
    damping_tol : float
        Absolute tolerance on the damping ratio (complex points).
    normalize : None, "stages", "paper" or float, keyword-only
        The equal-cost plane ``hλ/w`` (see :func:`stability_region`).

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym.methods import accuracy_region
    >>> accuracy_region("euler", np.array([-0.3, -0.1]), np.array([0.0])).tolist()
    [[False, True]]
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    return tab.accurate(w * _grid(re, im), tol, damping_tol)


def _default_rmax(tab):
    """A radius beyond which |R(z)| > 1 (Cauchy bound for R(z) = e^{iφ})."""
    if hasattr(tab, "scan_radius"):  # multistep methods: the boundary locus
        return tab.scan_radius()
    a = np.abs(tab.stability_polynomial)
    lead = a[-1]
    lower = a[:-1].copy()
    lower[0] += 1.0
    return float(1.0 + lower.max() / lead)


def _direction(direction):
    try:
        d = complex(direction)
    except (TypeError, ValueError):
        raise SpecError(f"`direction` must be a complex number; got {direction!r}") from None
    if not (math.isfinite(d.real) and math.isfinite(d.imag)) or d == 0:
        raise SpecError(f"`direction` must be a finite non-zero complex number; got {direction!r}")
    if d.imag == 0:
        return complex(math.copysign(1.0, d.real), 0.0)
    if d.real == 0:
        return complex(0.0, math.copysign(1.0, d.imag))
    return d / abs(d)


def _inside_fun(tab, kind, tol, damping_tol, w, d):
    if kind == "stability":
        return lambda r: tab.stable(w * r * d)
    return lambda r: tab.accurate(w * r * d, tol, damping_tol)


def _scan(tab, d, kind, tol, damping_tol, w, r_max, n_scan):
    kind = _check_kind(kind)
    tol, damping_tol = _check_tols(tol, damping_tol)
    if r_max is None:
        r_max = _default_rmax(tab) / w
    else:
        r_max = _positive(r_max, "r_max")
    n = check_int(n_scan, "n_scan", minimum=16)
    r = np.union1d(np.geomspace(r_max * 1e-15, r_max, n), np.linspace(0.0, r_max, n)[1:])
    inside = _inside_fun(tab, kind, tol, damping_tol, w, d)
    mask = np.asarray(inside(r), dtype=bool)
    return r, mask, inside


def _bisect(inside, lo, hi, lo_in):
    """Boundary between lo (inside == lo_in) and hi (inside != lo_in).

    Vectorised multisection: 64 interior points per round, so a handful of
    rounds reaches rounding level.
    """
    for _ in range(40):
        if hi - lo <= 4 * _EPS * hi:
            break
        r = np.linspace(lo, hi, 66)[1:-1]
        m = np.asarray(inside(r), dtype=bool) != lo_in
        k = int(np.argmax(m)) if m.any() else r.size
        new_lo = r[k - 1] if k > 0 else lo
        new_hi = r[k] if k < r.size else hi
        if new_lo == lo and new_hi == hi:
            break
        lo, hi = new_lo, new_hi
    return lo if lo_in else hi


def boundary_along_ray(method, direction, kind="stability", *, tol=0.10, damping_tol=0.01,
                       normalize=None, r_max=None, n_scan=2000):
    """First ``|z|`` along the ray ``z = r·direction`` where the region is left.

    A fine scan (geometric near 0 plus uniform, ``2·n_scan`` points up to
    ``r_max``) finds the first point outside; bisection refines it to rounding.

    Parameters
    ----------
    method : str or ButcherTableau
    direction : complex
        Direction of the ray (only its argument matters), e.g. ``-1`` for the
        negative real axis or ``λ`` itself.
    kind : {"stability", "accuracy"}
    tol, damping_tol : float, keyword-only
        Accuracy criteria (``kind="accuracy"``).
    normalize : None, "stages", "paper" or float, keyword-only
        Return ``|hλ|/w`` in the cost-normalised plane.
    r_max : float, optional
        Scan limit (in the returned units); default a bound beyond which
        ``|R| > 1``.
    n_scan : int

    Returns
    -------
    float
        The boundary radius.  ``0.0`` when the ray leaves the region at once,
        i.e. no segment ``(0, r)`` of it is inside: this is the case for the
        stability region along directions with ``Re > 0`` (for small ``h``,
        ``|R(hλ)| ≈ e^{h Re λ} > 1``) and for Euler/RK2 on the imaginary axis,
        even when the region (RK4, Merson) contains points of that ray farther
        out — use :func:`intervals_along_ray` for those.  ``inf`` if the ray is
        still inside at ``r_max``.

    Examples
    --------
    >>> from lpre_sym.methods import boundary_along_ray
    >>> round(boundary_along_ray("euler", -1), 12), round(boundary_along_ray("rk4", 1j), 6)
    (2.0, 2.828427)
    >>> boundary_along_ray("euler", 1j)
    0.0
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    d = _direction(direction)
    r, mask, inside = _scan(tab, d, kind, tol, damping_tol, w, r_max, n_scan)
    if not mask[0]:
        return 0.0
    out = np.flatnonzero(~mask)
    if out.size == 0:
        return math.inf
    k = int(out[0])
    return float(_bisect(inside, r[k - 1], r[k], True))


def intervals_along_ray(method, direction, kind="stability", *, tol=0.10, damping_tol=0.01,
                        normalize=None, r_max=None, n_scan=2000):
    """All intervals ``[r_lo, r_hi]`` of the ray ``z = r·direction`` inside a region.

    Same scan and units as :func:`boundary_along_ray`; each transition is
    refined by bisection.  An interval starting at the origin has
    ``r_lo = 0.0``; an interval still open at ``r_max`` ends with ``inf``.

    Parameters
    ----------
    method : str, ButcherTableau or LinearMultistep
        A registered method name or the method's coefficients.
    direction : complex
        Direction of the ray (only its argument matters), e.g. ``λ`` itself.
    kind : {"stability", "accuracy"}
        The region whose intervals are returned.
    tol, damping_tol : float, keyword-only
        Accuracy criteria (``kind="accuracy"``): relative tolerance on time constants and natural
        frequencies, absolute tolerance on the damping ratio.
    normalize : None, "stages", "paper" or float, keyword-only
        Return radii ``|hλ|/w`` in the cost-normalised plane (as :func:`boundary_along_ray`).
    r_max : float, optional, keyword-only
        Scan limit (in the returned units); default a bound beyond which ``|R| > 1``.
    n_scan : int, keyword-only
        Resolution of the scan (``2·n_scan`` points up to ``r_max``).

    Examples
    --------
    >>> from lpre_sym.methods import intervals_along_ray
    >>> [(round(a, 3), round(b, 3)) for a, b in intervals_along_ray("rk4", 0.1 + 2.5j)]
    [(1.499, 2.722)]
    >>> intervals_along_ray("euler", 0.1 + 2.5j)
    []
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    d = _direction(direction)
    r, mask, inside = _scan(tab, d, kind, tol, damping_tol, w, r_max, n_scan)
    edges = np.flatnonzero(mask[1:] != mask[:-1])
    intervals = []
    start = 0.0 if mask[0] else None
    for k in edges:
        k = int(k)
        if mask[k]:  # leaving
            intervals.append((start, float(_bisect(inside, r[k], r[k + 1], True))))
            start = None
        else:  # entering
            start = float(_bisect(inside, r[k], r[k + 1], False))
    if start is not None:
        intervals.append((start, math.inf))
    return intervals


def _eigs(eigenvalues, what="eigenvalues"):
    try:
        lam = np.asarray(eigenvalues, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise SpecError(f"`{what}` must be an array of (complex) numbers") from None
    if not np.all(np.isfinite(lam)):
        bad = lam[~np.isfinite(lam)][0]
        raise SpecError(f"all `{what}` must be finite; got {bad}")
    return lam


def _dedup_pairs(lam, rtol=1e-9):
    """Map to the closed upper half-plane and drop (near-)duplicates."""
    up = np.where(lam.imag < 0, lam.conj(), lam)
    up = up[np.lexsort((up.imag, up.real))]
    keep = []
    for v in up:
        if keep and abs(v - keep[-1]) <= rtol * max(abs(v), abs(keep[-1])):
            continue
        keep.append(complex(v))
    return keep


def stiffness(eigenvalues, *, atol=0.0):
    """Stiffness ratio ``ρ = max|λ| / min|λ|`` ignoring zero eigenvalues.

    Parameters
    ----------
    eigenvalues : array_like
    atol : float, keyword-only
        Eigenvalues with ``|λ| <= atol`` count as zero (default: exact zeros).

    Examples
    --------
    >>> from lpre_sym.methods import stiffness
    >>> round(stiffness([-17, -0.9, 0.0]), 3)
    18.889
    """
    lam = _eigs(eigenvalues)
    mag = np.abs(lam)
    mag = mag[mag > float(atol)]
    if mag.size == 0:
        raise SpecError("stiffness needs at least one non-zero eigenvalue")
    return float(mag.max() / mag.min())


def _fmt_eig(v):
    if v.imag == 0:
        return f"{v.real:.6g}"
    return f"{v.real:.6g}±{abs(v.imag):.6g}j"


def _fmt_h(h):
    return "inf" if math.isinf(h) else f"{h:.4g}"


@dataclass(frozen=True)
class StepCheck:
    """Where the ``hλ_j`` of a given step fall (see :meth:`StepAdvice.check`)."""

    h: float
    outside_stability: Tuple[complex, ...]  # stable eigenvalues made unstable by the method
    hidden_unstable: Tuple[complex, ...]    # unstable eigenvalues that look stable at this h
    inaccurate: Tuple[complex, ...]

    @property
    def ok(self) -> bool:
        """True iff nothing is outside, hidden or inaccurate."""
        return not (self.outside_stability or self.hidden_unstable or self.inaccurate)


@dataclass(frozen=True)
class StepAdvice:
    """Largest fixed steps for a set of eigenvalues; see :func:`step_advice`.

    Attributes
    ----------
    method : ButcherTableau
    h_stable : float
        Largest h with every ``hλ`` (``Re λ <= 0``) in the stability region
        (``inf`` if no such eigenvalue).
    h_accurate : float
        Largest h with every ``hλ`` in the accuracy region (unstable
        eigenvalues included: their growth rate should be right too).
    limiting, limiting_stable : complex or None
        The eigenvalues that set ``h_accurate`` and ``h_stable``.
    table : tuple of (eigenvalue, h_stable_j, h_accurate_j)
        One row per eigenvalue (conjugate pairs once, ``Im >= 0``), fastest
        first; ``h_stable_j`` is ``nan`` for unstable eigenvalues.
    unstable : tuple of complex
        Eigenvalues with ``Re λ > 0``.
    unstable_covered : tuple of (eigenvalue, intervals)
        The unstable eigenvalues the method's stability region covers for some
        h, with the h-intervals ``[(h_lo, h_hi), …]`` where ``|R(hλ)| <= 1``
        (the numerical solution would hide the instability).
    notes : tuple of str
    weight : float
        Normalisation weight; with ``normalize`` all h values are divided by
        it (step per unit cost).
    """

    method: ButcherTableau
    h_stable: float
    h_accurate: float
    limiting: Optional[complex]
    limiting_stable: Optional[complex]
    table: Tuple[Tuple[complex, float, float], ...]
    unstable: Tuple[complex, ...]
    unstable_covered: Tuple[Tuple[complex, Tuple[Tuple[float, float], ...]], ...]
    tol: float
    damping_tol: float
    normalize: Any = None
    weight: float = 1.0
    notes: Tuple[str, ...] = ()

    @property
    def h_recommended(self) -> float:
        """``min(h_stable, h_accurate)``."""
        return min(self.h_stable, self.h_accurate)

    def check(self, h) -> StepCheck:
        """Classify the eigenvalues for a chosen step ``h``.

        Parameters
        ----------
        h : float
            The step, positive, in the units of the advice (with ``normalize``, the step per unit
            cost: the step divided by :attr:`weight`).

        Examples
        --------
        >>> from lpre_sym.methods import step_advice
        >>> step_advice([-17.0]).check(0.2).outside_stability
        (-17.0,)
        """
        h = _positive(h, "h")
        tab, w = self.method, self.weight
        lam = np.array([row[0] for row in self.table], dtype=complex)
        if lam.size == 0:
            return StepCheck(h, (), (), ())
        z = h * w * lam
        st = np.asarray(tab.stable(z))
        acc = np.asarray(tab.accurate(z, self.tol, self.damping_tol))
        unst = lam.real > 0
        pick = lambda m: tuple(_py(v) for v in lam[m])  # noqa: E731
        return StepCheck(h, pick(~unst & ~st), pick(unst & st), pick(~acc))

    def rounding(self, h, precision="single") -> "RoundingCheck":
        """Paper 2's rounding limit at a chosen step: is the stiffness within ``ρ*``, and does the
        slowest root's ``|hλ|`` stay above the rounding error δ?

        ``ρ*`` is :func:`rounding_limit` along the direction of the fastest
        eigenvalue; ``ρ`` the ratio of the largest to the smallest ``|λ|``
        (zero eigenvalues ignored).

        Parameters
        ----------
        h : float
            The step, positive, in the units of the advice (as for :meth:`check`).
        precision : {"single", "double"} or float
            The relative rounding error δ: the paper's value for single or double precision
            (:data:`ROUNDING_ERROR`), or δ itself (positive).

        Examples
        --------
        >>> from lpre_sym.methods import step_advice
        >>> r = step_advice([-2e4, -0.01], method="euler").rounding(1e-5, "single")
        >>> r.ok, r.h_lambda_min < r.delta
        (False, True)
        """
        h = _positive(h, "h")
        lam = np.array([row[0] for row in self.table], dtype=complex)
        lam = lam[np.abs(lam) > 0]
        if isinstance(precision, str):
            if precision.lower() not in ROUNDING_ERROR:
                raise SpecError(f"unknown precision {precision!r}; use 'single', 'double' or a positive float")
            delta = ROUNDING_ERROR[precision.lower()]
        else:
            delta = _positive(precision, "precision")
        if lam.size == 0:
            return RoundingCheck(h, delta, 1.0, math.inf, math.inf, True)
        mags = np.abs(lam)
        fast = complex(lam[int(np.argmax(mags))])
        rho_star = rounding_limit(self.method, fast, delta, tol=self.tol, damping_tol=self.damping_tol)
        rho = float(mags.max() / mags.min())
        hmin = float(h * self.weight * mags.min())
        return RoundingCheck(h, delta, rho, float(rho_star), hmin, bool(rho <= rho_star and hmin >= delta))

    def __str__(self):
        tab = self.method
        unit = "" if self.weight == 1.0 else f" (h/{self.weight:g}: step per unit cost)"
        lines = [
            f"step advice: {tab.label} (order {tab.order}, N_f = {tab.stages}){unit}; "
            f"accuracy: {100 * self.tol:g} % time constant / natural frequency, "
            f"±{self.damping_tol:g} damping ratio",
            f"  {'eigenvalue':>24}  {'|λ|':>10}  {'h_stable':>10}  {'h_accurate':>10}",
        ]
        for lam, hs, ha in self.table:
            mark = []
            if self.limiting_stable is not None and lam == self.limiting_stable:
                mark.append("sets h_stable")
            if self.limiting is not None and lam == self.limiting:
                mark.append("sets h_accurate")
            if lam.real > 0:
                mark.append("UNSTABLE")
            hs_s = "-" if math.isnan(hs) else _fmt_h(hs)
            lines.append(f"  {_fmt_eig(lam):>24}  {abs(lam):10.4g}  {hs_s:>10}  {_fmt_h(ha):>10}"
                         + (f"  <- {', '.join(mark)}" if mark else ""))
        lines.append(f"h_stable   = {_fmt_h(self.h_stable)}"
                     + (f"  (set by {_fmt_eig(self.limiting_stable)})" if self.limiting_stable is not None else ""))
        lines.append(f"h_accurate = {_fmt_h(self.h_accurate)}"
                     + (f"  (set by {_fmt_eig(self.limiting)})" if self.limiting is not None else ""))
        if self.unstable:
            lines.append("unstable eigenvalues (Re > 0, not limiting h_stable): "
                         + ", ".join(_fmt_eig(v) for v in self.unstable))
            for lam, iv in self.unstable_covered:
                spans = ", ".join(f"{_fmt_h(a)} <= h <= {_fmt_h(b)}" for a, b in iv)
                lines.append(f"  WARNING: {_fmt_eig(lam)} looks stable with {tab.label} for {spans}")
        for note in self.notes:
            lines.append(f"note: {note}")
        return "\n".join(lines)


@dataclass(frozen=True)
class RoundingCheck:
    """Result of :meth:`StepAdvice.rounding` (paper 2, "Rounding limit")."""

    h: float
    delta: float          # relative rounding error δ
    rho: float            # stiffness ratio max|λ| / min|λ|
    rho_star: float       # rounding limit ρ* of the method along the fastest root
    h_lambda_min: float   # |hλ| of the slowest root
    ok: bool              # rho <= rho_star and h_lambda_min >= delta

    def __str__(self):
        verdict = "OK" if self.ok else "VIOLATED"
        return (f"rounding limit (δ = {self.delta:g}): stiffness ρ = {self.rho:.3g}, ρ* = {self.rho_star:.3g}; "
                f"slowest root |hλ| = {self.h_lambda_min:.3g} at h = {self.h:g} -> {verdict}"
                + ("" if self.ok else " (the slowest root's change per step drowns in rounding, or the roots "
                   "span more than the precision resolves)"))


def _py(v):
    v = complex(v)
    return v.real if v.imag == 0 else v


def _directions(lam):
    """Unit directions of the rays of ``lam`` (exactly ±1, ±1j on the axes, as :func:`_direction`)."""
    lam = np.asarray(lam, dtype=complex)
    with np.errstate(invalid="ignore", divide="ignore"):
        gen = lam / np.abs(lam)
    return np.where(lam.imag == 0, np.copysign(1.0, lam.real) + 0j,
                    np.where(lam.real == 0, 1j * np.copysign(1.0, lam.imag), gen))


_ROWS_PER_BLOCK = 64  # rays scanned at once (bounds the scan's memory: rows x _SCAN_BLOCK points)


_SCAN_BLOCK = 256     # scan points per evaluation


def _boundaries(tab, dirs, kind, tol, damping_tol, w, n_scan):
    """:func:`boundary_along_ray` for many rays at once: the same scan and multisection, vectorised
    over the rays (one numpy evaluation per scan block and per multisection round)."""
    dirs = np.asarray(dirs, dtype=complex).ravel()
    out = np.zeros(dirs.size)
    if dirs.size == 0:
        return out
    r, _, _ = _scan(tab, complex(dirs[0]), kind, tol, damping_tol, w, None, n_scan)
    test = tab.stable if kind == "stability" else (lambda z: tab.accurate(z, tol, damping_tol))
    frac = np.arange(1, 65, dtype=float)
    for b0 in range(0, dirs.size, _ROWS_PER_BLOCK):
        d = dirs[b0:b0 + _ROWS_PER_BLOCK]
        res = np.zeros(d.size)
        # the scan in blocks of increasing r, each only for the rays still inside: the first exit is
        # the same as that of the whole scan, and most rays leave halfway (the grid reaches far out)
        first_out = np.full(d.size, -1)
        live = np.arange(d.size)
        for c0 in range(0, r.size, _SCAN_BLOCK):
            if live.size == 0:
                break
            rb = r[c0:c0 + _SCAN_BLOCK]
            out_b = ~np.asarray(test(w * rb[None, :] * d[live, None]), dtype=bool)
            hit = out_b.any(axis=1)
            first_out[live[hit]] = c0 + np.argmax(out_b[hit], axis=1)
            live = live[~hit]
        mask0 = first_out != 0
        res[first_out < 0] = math.inf
        todo = np.flatnonzero(mask0 & (first_out > 0))
        if todo.size:
            k = first_out[todo]
            lo, hi, dd = r[k - 1].copy(), r[k].copy(), d[todo]
            active = np.ones(todo.size, dtype=bool)
            for _ in range(40):
                active &= ~(hi - lo <= 4 * _EPS * hi)
                if not active.any():
                    break
                a = np.flatnonzero(active)
                step = (hi[a] - lo[a]) / 65.0
                pts = lo[a, None] + frac[None, :] * step[:, None]
                m = ~np.asarray(test(w * pts * dd[a, None]), dtype=bool)
                anym = m.any(axis=1)
                kk = np.where(anym, np.argmax(m, axis=1), pts.shape[1])
                rows = np.arange(a.size)
                new_lo = np.where(kk > 0, pts[rows, np.maximum(kk - 1, 0)], lo[a])
                new_hi = np.where(kk < pts.shape[1], pts[rows, np.minimum(kk, pts.shape[1] - 1)], hi[a])
                same = (new_lo == lo[a]) & (new_hi == hi[a])
                lo[a], hi[a] = new_lo, new_hi
                active[a[same]] = False
            res[todo] = lo
        out[b0:b0 + d.size] = res
    return out


def _advice_input(eigenvalues, notes):
    """The eigenvalues :func:`step_advice` works on: as given, or of a linear model, or the representatives of
    spectral bounds (a note says so)."""
    import scipy.sparse as sp
    from ..core.spectral import spectral_bounds
    if hasattr(eigenvalues, "A") and hasattr(eigenvalues, "states"):          # a LinearModel (duck-typed)
        A = eigenvalues.A
        n = A.shape[0]
        if n <= _EXACT_ADVICE_MAX:
            return np.linalg.eigvals(sp.csr_matrix(A).toarray() if sp.issparse(A) else np.asarray(A))
        eigenvalues = spectral_bounds(A)
    if hasattr(eigenvalues, "representatives"):
        b = eigenvalues
        notes.append(f"from spectral bounds of {b.n} states: the {b.ritz.size} largest Ritz values' directions at "
                     f"the proven radius bound {b.radius:.4g} (a safe, possibly small, step)")
        return b.representatives()
    return eigenvalues


_EXACT_ADVICE_MAX = 400   # step_advice(lin): every eigenvalue up to this many states (step_check.EXACT_CHECK_MAX)


def step_advice(eigenvalues, method="euler", tol=0.10, damping_tol=0.01, *, normalize=None,
                ignore_zero=True, n_scan=2000):
    """Largest stable and accurate fixed steps for the eigenvalues ``λ_j``.

    For each eigenvalue the boundaries of the method's stability and accuracy
    regions along the ray of ``λ_j`` give ``h_j = |z|_boundary / |λ_j|``; the
    advice is the minimum over eigenvalues (paper 2, Fig. 4).

    Parameters
    ----------
    eigenvalues : array_like of complex, SpectralBounds or LinearModel
        Jacobian eigenvalues; conjugate pairs are counted once. Or the
        spectral bounds of a large matrix
        (:func:`lpre_sym.core.spectral.spectral_bounds`): the advice is then
        for its Ritz values' directions moved out to the proven radius bound
        (:meth:`~lpre_sym.core.spectral.SpectralBounds.representatives`: a
        step no larger than the true advice along those directions), with a
        note. Or a linear model (dense or sparse): its eigenvalues up to
        :data:`lpre_sym.integrate.step_check.EXACT_CHECK_MAX` states, its
        spectral bounds above.
    method : str or ButcherTableau
    tol : float
        Relative tolerance on time constants (real λ) and natural frequencies.
    damping_tol : float
        Absolute tolerance on the damping ratio (complex λ).
    normalize : None, "stages", "paper" or float, keyword-only
        Report h divided by the cost weight (the equal-cost plane ``hλ/N_f``).
    ignore_zero : bool, keyword-only
        Skip exact zero eigenvalues (integrators) with a note; with ``False``
        they are listed with ``h = inf`` (``hλ = 0`` never limits h).
    n_scan : int, keyword-only
        Resolution of the ray scans.

    Returns
    -------
    StepAdvice
        ``h_stable`` ignores unstable eigenvalues (``Re λ > 0``): they are
        physically unstable, and are listed in ``unstable``; those the region
        covers for some h (RK4, Merson reach into the right half-plane) are in
        ``unstable_covered`` with the h-intervals.  An eigenvalue with
        ``Re λ == 0`` (undamped) counts as stable and gives ``h_stable_j = 0``
        for Euler and RK2, which amplify every undamped oscillation.

    Examples
    --------
    >>> from lpre_sym.methods import step_advice
    >>> adv = step_advice([-17.0, -0.9], method="euler")
    >>> round(adv.h_accurate, 4), adv.limiting, round(adv.h_stable, 4)
    (0.0114, -17.0, 0.1176)

    From spectral bounds (a sparse matrix too large for every eigenvalue):

    >>> import scipy.sparse as sp
    >>> from lpre_sym.core.spectral import spectral_bounds
    >>> b = spectral_bounds(sp.diags([-17.0, -0.9]).tocsr())
    >>> bool(step_advice(b, method="euler").h_stable <= adv.h_stable)
    True
    """
    tab = _lookup(method)
    tol, damping_tol = _check_tols(tol, damping_tol)
    w = _weight(tab, normalize)
    notes = []
    eigenvalues = _advice_input(eigenvalues, notes)
    lam = _eigs(eigenvalues)
    zero = lam == 0
    if ignore_zero and zero.any():
        notes.append(f"{int(zero.sum())} zero eigenvalue(s) ignored")
        lam = lam[~zero]
    uniq = _dedup_pairs(lam)
    uniq.sort(key=lambda v: (-abs(v), v.real))
    rows, unstable, covered = [], [], []
    kw = dict(tol=tol, damping_tol=damping_tol, normalize=normalize, n_scan=n_scan)
    lam_u = np.array(uniq, dtype=complex)
    mags = np.abs(lam_u)
    nz_ = mags > 0
    dirs = _directions(lam_u[nz_])
    r_acc = np.full(lam_u.size, math.inf)
    r_acc[nz_] = _boundaries(tab, dirs, "accuracy", tol, damping_tol, w, n_scan)
    stab = nz_ & (lam_u.real <= 0)
    r_st = np.full(lam_u.size, math.nan)
    r_st[stab] = _boundaries(tab, _directions(lam_u[stab]), "stability", tol, damping_tol, w, n_scan)
    for j, v in enumerate(uniq):
        mag = float(mags[j])
        if mag == 0:
            rows.append((_py(v), math.inf, math.inf))
            continue
        ha = float(r_acc[j]) / mag
        if v.real > 0:
            hs = math.nan
            unstable.append(_py(v))
            iv = intervals_along_ray(tab, v, "stability", **kw)  # few: only the unstable eigenvalues
            if iv:
                covered.append((_py(v), tuple((a / mag, b / mag) for a, b in iv)))
        else:
            hs = float(r_st[j]) / mag
        rows.append((_py(v), hs, ha))

    def argmin(col, allow):
        best, who = math.inf, None
        for row in rows:
            if allow(row) and row[col] < best:
                best, who = row[col], row[0]
        return best, who

    h_stable, lim_s = argmin(1, lambda row: not math.isnan(row[1]))
    h_acc, lim_a = argmin(2, lambda row: True)
    if unstable:
        notes.append(f"{len(unstable)} unstable eigenvalue(s) (Re > 0) do not limit h_stable")
    if not rows:
        notes.append("no eigenvalues to limit the step")
    return StepAdvice(
        method=tab, h_stable=float(h_stable), h_accurate=float(h_acc), limiting=lim_a,
        limiting_stable=lim_s, table=tuple(rows), unstable=tuple(unstable),
        unstable_covered=tuple(covered), tol=tol, damping_tol=damping_tol,
        normalize=normalize, weight=w, notes=tuple(notes),
    )


def rounding_limit(method, direction=-1, precision="single", *, tol=0.10, damping_tol=0.01):
    """Largest admissible stiffness ``ρ* = |hλ|_accuracy boundary / δ``.

    ``|hλ_j|`` of the slowest root must stay above the relative rounding
    error δ, and the fastest one inside the accuracy region, so the stiffness
    ratio must satisfy ``ρ <= ρ*`` (paper 2, "Rounding limit").

    Parameters
    ----------
    method : str or ButcherTableau
    direction : complex
        Direction of the limiting root in the ``hλ`` plane (default: real, -1).
    precision : {"single", "double"} or float
        δ = 1e-6, 1e-15 (the paper's values), or δ itself.
    tol, damping_tol : float, keyword-only
        The accuracy criteria whose boundary sets ``|hλ|`` (as for :func:`step_advice`).

    Examples
    --------
    >>> from lpre_sym.methods import rounding_limit
    >>> f"{rounding_limit('euler'):.2e}", f"{rounding_limit('euler', 1j):.1e}"
    ('1.93e+05', '2.0e+04')
    """
    if isinstance(precision, str):
        try:
            delta = ROUNDING_ERROR[precision.lower()]
        except KeyError:
            raise SpecError(
                f"unknown precision {precision!r}; use 'single', 'double' or a positive float"
            ) from None
    else:
        delta = _positive(precision, "precision")
    r = boundary_along_ray(method, direction, "accuracy", tol=tol, damping_tol=damping_tol)
    return float(r / delta)


def methods_table(names=None):
    """Rows reproducing paper 2's table of integration methods.

    Parameters
    ----------
    names : sequence of str, optional
        Default: the paper's rows ``euler, rk2, rk4, merson`` (``heun`` is the
        trapezoid variant of the RK2 row).

    Returns
    -------
    list of dict
        Keys ``name, label, order, stages (N_f), operations (N_y, as quoted),
        memory (as quoted), cost_weight, description``.

    Examples
    --------
    >>> from lpre_sym.methods import methods_table
    >>> [(r["name"], r["order"], r["stages"], r["operations"]) for r in methods_table()][-1]
    ('merson', 4, 5, '18…42')
    """
    names = PAPER_ROWS if names is None else names
    rows = []
    for n in names:
        tab = method(n)
        rows.append({
            "name": tab.name, "label": tab.label, "order": tab.order, "stages": tab.stages,
            "operations": tab.operations, "memory": tab.memory,
            "cost_weight": tab.cost_weight, "description": tab.description,
        })
    return rows


"""Exact stability charts in two parameters: :func:`lpre_sym.stability_chart`.

1. **Scan.** A coarse ``scan × scan`` grid of the rectangle: the equilibrium at each point (Newton,
   warm-started from its neighbour) and its rightmost exact roots (:func:`lpre_sym.exact_spectrum`
   in the band 0..f_max).
2. **Seeds.** Along every grid edge the roots are tracked by Newton on det M(λ) in a few sub-steps;
   a complex root whose real part changes sign seeds a Hopf point, a sign change of det F_w a zero
   root; the seed is located on the edge by Newton on its defining system
   (:mod:`lpre_sym.analysis.bifurcation`) with the edge's parameter free.
3. **Curves.** From each seed not already on a traced curve, the defining system with both
   parameters free is continued by the pseudo-arclength driver
   (:func:`lpre_sym.analysis.continuation.follow`) both ways to the rectangle's boundary, or
   until it closes. Every returned point solves the defining system to the corrector's tolerance.
4. **Regions.** Scan points joined by an edge no curve crosses form one region; each region is
   labelled by one :func:`lpre_sym.stability` certificate (the whole half-plane Re λ ≥ 0) at one
   of its points, and across every edge between regions the change of the count is checked
   against the multiplicity of the crossings (a Hopf pair 2, a zero root 1).
"""

from __future__ import annotations

from typing import List, Mapping

import numpy as np

from ..core.validate import check_int, check_real
from ..errors import ConvergenceError, SpecError, UnknownNameError, suggest
from ..model import as_system
from ..results.chart import Curve, Region, StabilityChart
from .bifurcation import (EquilibriumSystem, HopfSystem, ZeroSystem, defining, hopf_start, newton_solve, trivial,
                          zero_start)
from .certificate import stability
from .continuation import _start_point, follow, point_linearization, rightmost_roots, track_roots

__all__ = ["stability_chart"]

#: the scan's spectra reach Re λ ≥ −depth·2π f_max: roots further left do not cross within a cell
_SCAN_DEPTH = 0.25
#: the scan nodes' offset from the rectangle's edges, in cells
_OFFSET = 0.01 * 2 ** 0.5


def _checked(s, ranges, f_max, scan, max_points):
    who = "stability_chart"
    if not isinstance(ranges, Mapping) or len(ranges) != 2:
        raise SpecError(f"{who}: `ranges` must be a dict of two parameters, name -> (lo, hi); got {ranges!r}")
    out = {}
    for nm, rg in ranges.items():
        if not isinstance(nm, str) or nm not in s.p_names:
            raise UnknownNameError(f"{who}: {nm!r} is not a parameter of model {s.name!r}"
                                   + (suggest(nm, s.p_names) if isinstance(nm, str) else ""))
        try:
            lo, hi = rg
        except (TypeError, ValueError):
            raise SpecError(f"{who}: the range of {nm!r} must be a pair (lo, hi); got {rg!r}") from None
        lo, hi = check_real(lo, f"ranges[{nm!r}][0]", who), check_real(hi, f"ranges[{nm!r}][1]", who)
        if not lo < hi:
            raise SpecError(f"{who}: the range of {nm!r} must have lo < hi; got ({lo!r}, {hi!r})")
        out[nm] = (lo, hi)
    check_real(f_max, "f_max", who, positive=True)
    scan = check_int(scan, "scan", who, minimum=2, maximum=60)
    max_points = check_int(max_points, "max_points", who, minimum=10, maximum=100_000)
    return out, scan, max_points


class _Plane:
    """The rectangle, its scan and the systems built on it."""

    def __init__(self, s, D, u, p, ks, ranges, f_max, nroots):
        self.s, self.D, self.u, self.p, self.ks = s, D, u, p, ks
        self.lo = np.array([ranges[s.p_names[k]][0] for k in ks])
        self.hi = np.array([ranges[s.p_names[k]][1] for k in ks])
        self.f_max, self.nroots = f_max, nroots
        self.notes: List[str] = []
        self.wscale = np.ones(D.N)     # the states' scale in the curves' pseudo-arclength (set from the scan)

    def params(self, q):
        p = self.p.copy()
        p[self.ks] = q
        return p

    def equilibrium(self, w0, q):
        E = EquilibriumSystem(self.D, self.u, self.params(q), [])
        w, ok, res, _ = newton_solve(E, w0, tol=1e-13)
        return w if ok or res < 1e-10 * max(1.0, float(np.max(np.abs(w0), initial=1.0))) else None

    def scan(self, w0, n):
        # nodes slightly inside the rectangle at an irrational offset, so that no scan point lies on a
        # curve through round numbers (a+b = 0 through the corners, say): its count would be ambiguous
        f = (np.arange(n) + _OFFSET) / (n - 1 + 2 * _OFFSET)
        xs, ys = self.lo[0] + f * (self.hi[0] - self.lo[0]), self.lo[1] + f * (self.hi[1] - self.lo[1])
        W = np.full((n, n, self.D.N), np.nan)
        R = np.full((n, n, self.nroots), np.nan + 1j * np.nan)
        for j in range(n):
            for i in range(n):
                guess = W[j, i - 1] if i else (W[j - 1, 0] if j else w0)
                if not np.all(np.isfinite(guess)):
                    guess = w0
                w = self.equilibrium(guess, np.array([xs[i], ys[j]]))
                if w is None:
                    continue
                W[j, i] = w
                lam = rightmost_roots(point_linearization(self.s, w, self.u, self.params([xs[i], ys[j]])),
                                      self.f_max, self.nroots, re_min=-_SCAN_DEPTH * 2 * np.pi * self.f_max)
                R[j, i, :lam.size] = lam
        return xs, ys, W, R


def _edge_seeds(pl, qa, qb, wa, lam, axis, sub=4):
    """Seeds on the edge qa -> qb: (kind, system on the edge, its solution)."""
    D = pl.D
    seeds = []
    lam = lam[np.isfinite(lam)]
    qs = [qa + (qb - qa) * t for t in np.linspace(0, 1, sub + 1)]
    w = wa
    det_prev = np.linalg.slogdet(D.F(w, pl.u, pl.params(qa))[1])[0]
    prev_q, prev_w = qa, wa
    for q in qs[1:]:
        w_new = pl.equilibrium(w, q)
        if w_new is None:
            break
        p = pl.params(q)
        if lam.size:
            new, ok = track_roots(point_linearization(pl.s, w_new, pl.u, p), lam)
            for a, b, good in zip(lam, new, ok):
                if good and min(a.imag, b.imag) > 1e-9 * max(1.0, abs(a)) and a.real * b.real < 0:
                    th = a.real / (a.real - b.real)
                    seeds.append(("hopf", prev_q + th * (q - prev_q), prev_w + th * (w_new - prev_w),
                                  a.imag + th * (b.imag - a.imag)))
            lam = np.where(ok, new, lam)
        det = np.linalg.slogdet(D.F(w_new, pl.u, p)[1])[0]
        if det == 0:
            seeds.append(("zero", q, w_new, 0.0))
        elif det * det_prev < 0:
            seeds.append(("zero", 0.5 * (prev_q + q), 0.5 * (prev_w + w_new), 0.0))
        det_prev, prev_q, prev_w, w = det, q, w_new, w_new
    seeds += _edge_folds(pl, qa, qb, wa, axis)
    out = []
    for kind, q, w, om in seeds:
        k = [pl.ks[axis]]
        p = pl.params(q)
        if kind == "hopf":
            S, y0 = hopf_start(D, w, pl.u, p, k, om)
        elif kind == "fold":
            S, y0 = zero_start(D, w, pl.u, p, k, frozen=False)
            kind = "zero"
        else:
            S, y0 = zero_start(D, w, pl.u, p, k, frozen=trivial(D, w, pl.u, p, pl.ks))
        y, ok, _, _ = newton_solve(S, y0, tol=1e-12)
        if ok:
            out.append((kind, S, y))
    return out


def _edge_folds(pl, qa, qb, wa, axis):
    """Folds of the equilibrium along the edge: the branch from qa continued by pseudo-arclength
    (it turns where the equilibrium folds, which a Newton warm start would jump over)."""
    D, N = pl.D, pl.D.N
    k = pl.ks[axis]
    if N == 0 or trivial(D, wa, pl.u, pl.params(qa), [k]):     # an equilibrium the parameter does not move
        return []
    E = EquilibriumSystem(D, pl.u, pl.params(qa), [k])
    lo, hi = sorted((qa[axis], qb[axis]))
    scale = np.concatenate([np.maximum(np.abs(wa), 1e-3 * max(1.0, float(np.max(np.abs(wa), initial=1.0)))),
                            [hi - lo]])
    direction = np.zeros(N + 1)
    direction[N] = np.sign(qb[axis] - qa[axis])
    c = follow(E, np.concatenate([wa, [qa[axis]]]), direction, scale, bounds=[(N, lo, hi)], h0=0.1, h_max=0.25,
               h_min=1e-6, max_points=60, closed=False)
    out = []
    for i in range(len(c.Y) - 1):
        if c.T[i][N] * c.T[i + 1][N] < 0:
            j = i if abs(c.T[i][N]) < abs(c.T[i + 1][N]) else i + 1
            q = qa.copy()
            q[axis] = c.Y[j][N]
            out.append(("fold", q, c.Y[j][:N], 0.0))
    return out


def _two_free(pl, kind, S, y):
    """The seed's system with both parameters free, and its point."""
    D, p = pl.D, S.params(y)
    if kind == "hopf":
        T = HopfSystem(D, pl.u, p, pl.ks, S.cr + 1j * S.ci)
        return T, T.pack(S.state(y), p, S.omega(y), S.vector(y))
    T = ZeroSystem(D, pl.u, p, pl.ks, S.c, w=S.w)
    return T, T.pack(S.state(y), p, S.vector(y))


def _trace(pl, kind, S, y, max_points):
    """Continue a curve both ways from y; (points (k, 2), ω (k,), closed)."""
    T, y0 = _two_free(pl, kind, S, y)
    frozen = kind == "zero" and T.frozen
    o = 0 if frozen else pl.D.N
    span = pl.hi - pl.lo
    scale = np.ones(y0.size)
    if not frozen:
        scale[:o] = pl.wscale
    scale[o:o + 2] = span
    bounds = [(o, pl.lo[0], pl.hi[0]), (o + 1, pl.lo[1], pl.hi[1])]
    if kind == "hopf":
        scale[o + 2] = max(1.0, abs(y0[o + 2]))
        bounds.append((o + 2, 1e-4 * scale[o + 2], np.inf))
    _, J = T(y0)
    t0 = np.linalg.svd(J * scale[None])[2][-1]
    runs = []
    for sign in (1.0, -1.0):
        c = follow(T, y0, sign * t0, scale, bounds=bounds, h0=0.01, h_max=0.04, h_min=1e-6,
                   max_points=max_points, tol=1e-11)
        runs.append(c)
        if c.reason == "closed":
            break
        if c.reason == "step":
            pl.notes.append(f"a {kind} curve could not be continued beyond {T.params(c.Y[-1])[pl.ks]}")
    Y = runs[0].Y if len(runs) == 1 else np.vstack([runs[1].Y[::-1], runs[0].Y[1:]])
    pts = np.array([T.params(yy)[pl.ks] for yy in Y])
    om = np.array([T.omega(yy) for yy in Y]) if kind == "hopf" else np.zeros(len(Y))
    return pts, om, runs[0].reason == "closed", frozen


def _crosses(curve, qa, qb):
    """(t, ω) where the curve's polyline crosses the axis-aligned segment qa -> qb (t in [0, 1])."""
    P, W = curve.points, curve.omega
    d = qb - qa
    ax = 0 if abs(d[0]) > 0 else 1
    other = 1 - ax
    v = P[:, other] - qa[other]
    out = []
    for i in range(len(P) - 1):
        if (v[i] <= 0 < v[i + 1]) or (v[i + 1] <= 0 < v[i]):       # half-open: a vertex on the line once
            th = v[i] / (v[i] - v[i + 1]) if v[i] != v[i + 1] else 0.0
            x = P[i, ax] + th * (P[i + 1, ax] - P[i, ax])
            t = (x - qa[ax]) / d[ax]
            if -1e-9 <= t <= 1 + 1e-9:
                out.append((t, W[i] + th * (W[i + 1] - W[i])))
    return out


def stability_chart(model, ranges, *, op=None, f_max: float = 50.0, scan: int = 7, max_points: int = 400,
                    roots: int = 4) -> StabilityChart:
    """The exact stability chart of a model in two parameters: crossing curves and certified regions.

    See the module docstring for the method: a coarse scan seeds Hopf curves (a pair ±iω on the
    imaginary axis, ω > 0) and zero-root curves (det F_w = 0), which are continued in both
    parameters by pseudo-arclength on their defining systems (exact Jacobians through the model's
    graph) across the whole rectangle; the regions between them are labelled by one certified
    :func:`lpre_sym.stability` count each.

    Parameters
    ----------
    model : Model or System
    ranges : dict
        Two parameters, name -> (lo, hi); the first is the x axis.
    op : OperatingPoint or dict, optional
        A guess of the equilibrium at the lower-left corner (default: the steady state there).
    f_max : float
        The band of the scan's exact spectra, Hz: crossings of roots above it are not seeded.
    scan : int
        Scan points per axis (2..60).
    max_points : int
        Most points per curve and direction.
    roots : int
        Rightmost roots tracked per scan point.

    Returns
    -------
    StabilityChart
        ``.curves``, ``.regions``, ``.grid``; ``.plot()``, ``.to_xarray()``.

    Raises
    ------
    UnknownNameError, SpecError
        For a bad name or range (the message names it).
    ConvergenceError
        No equilibrium at the lower-left corner.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("hayes"); x = m.state("x"); a = m.parameter("a", -1.0); b = m.parameter("b", 0.0)
    >>> m.ode(x, a * x + b * m.delay(x, 1.0, name="d"))
    >>> ch = ls.stability_chart(m, {"a": (-2.0, 1.0), "b": (-3.0, 1.0)}, f_max=1.0, scan=5)
    >>> sorted(c.kind for c in ch.curves)
    ['hopf', 'zero']
    >>> z = [c for c in ch.curves if c.kind == "zero"][0]
    >>> print(f"{abs(z.points.sum(axis=1)).max():.1e}")       # on the line a + b = 0
    0.0e+00
    """
    s = as_system(model, "stability_chart")
    ranges, scan, max_points = _checked(s, ranges, f_max, scan, max_points)
    nroots = check_int(roots, "roots", "stability_chart", minimum=1, maximum=20)
    D = defining(s)
    names = list(ranges)
    ks = [s.p_names.index(n) for n in names]
    w0, u, p = _start_point(model, s, D, ks[0], ranges[names[0]][0], op)
    p[ks[1]] = ranges[names[1]][0]
    pl = _Plane(s, D, u, p, ks, ranges, float(f_max), nroots)
    w0 = pl.equilibrium(w0, pl.lo)
    if w0 is None:
        raise ConvergenceError(f"stability_chart: no equilibrium of model {s.name!r} at the lower-left corner "
                               f"{names[0]} = {pl.lo[0]:g}, {names[1]} = {pl.lo[1]:g}; give op= near one")
    xs, ys, W, R = pl.scan(w0, scan)
    # the states' scale in the curves' pseudo-arclength: their largest magnitude over the scan (1 where 0)
    big = np.nanmax(np.abs(W.reshape(-1, D.N)), axis=0) if D.N and np.isfinite(W).any() else np.ones(D.N)
    pl.wscale = np.where(big > 0, big, 1.0)
    curves: List[Curve] = []
    edges = _edges(xs, ys)
    for (ja, ia), (jb, ib), axis in edges:
        if not (np.all(np.isfinite(W[ja, ia])) and np.all(np.isfinite(W[jb, ib]))):
            continue
        qa, qb = np.array([xs[ia], ys[ja]]), np.array([xs[ib], ys[jb]])
        for kind, S, y in _edge_seeds(pl, qa, qb, W[ja, ia], R[ja, ia], axis):
            q = S.params(y)[pl.ks]
            t = float((q - qa)[axis] / (qb - qa)[axis])
            om = S.omega(y) if kind == "hopf" else 0.0
            if any(c.kind == kind and any(abs(tt - t) < 2e-2 and abs(oo - om) <= 2e-2 * max(1.0, om)
                                          for tt, oo in _crosses(c, qa, qb)) for c in curves):
                continue
            pts, om, closed, frozen = _trace(pl, kind, S, y, max_points)
            if not _known(curves, kind, pts, pl.hi - pl.lo):
                curves.append(Curve(kind, pts, om, closed, kind == "zero" and not frozen))
    regions, label = _regions(pl, xs, ys, W, curves, edges)
    grid = dict(x=xs, y=ys, unstable=np.where(np.isfinite(R.real).any(axis=2),
                                              np.sum(np.nan_to_num(R.real, nan=-1.0) > 0, axis=2), -1),
                region=label)
    here = (float(s.p0[ks[0]]), float(s.p0[ks[1]]))
    inside = all(ranges[nm][0] <= v <= ranges[nm][1] for nm, v in zip(names, here))
    return StabilityChart((names[0], names[1]), ranges, curves, regions, grid, pl.notes, s.name,
                          here if inside else None)


def _known(curves, kind, pts, span):
    """Whether a traced curve retraces one already found (its points within 1e-4 of the rectangle
    from that curve's polyline)."""
    P = pts / span
    for c in curves:
        if c.kind != kind or len(c.points) < 2:
            continue
        A, B = c.points[:-1] / span, c.points[1:] / span
        d = B - A
        L = np.maximum(np.sum(d * d, axis=1), 1e-300)
        th = np.clip(np.einsum("ijk,jk->ij", P[:, None, :] - A[None], d) / L[None], 0.0, 1.0)
        near = np.linalg.norm(P[:, None, :] - (A[None] + th[..., None] * d[None]), axis=2).min(axis=1)
        if np.median(near) < 1e-4:
            return True
    return False


def _edges(xs, ys):
    out = []
    for j in range(len(ys)):
        for i in range(len(xs)):
            if i + 1 < len(xs):
                out.append(((j, i), (j, i + 1), 0))
            if j + 1 < len(ys):
                out.append(((j, i), (j + 1, i), 1))
    return out


def _clearance(q, curves, span) -> float:
    """The distance from q to the nearest curve's polyline, in units of the rectangle's sides."""
    best = np.inf
    for c in curves:
        P = np.asarray(c.points, float) / span
        if not len(P):
            continue
        a, b = P[:-1], P[1:]
        x = q / span
        if len(P) == 1:
            best = min(best, float(np.linalg.norm(P[0] - x)))
            continue
        d = b - a
        t = np.clip(np.einsum("ij,ij->i", x - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
        best = min(best, float(np.min(np.linalg.norm(a + t[:, None] * d - x, axis=1))))
    return best


def _regions(pl, xs, ys, W, curves, edges):
    """Union-find of the scan points over edges no curve crosses; one certificate per region."""
    n = len(xs)
    parent = list(range(n * n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    crossing = {}
    for (ja, ia), (jb, ib), _ in edges:
        qa, qb = np.array([xs[ia], ys[ja]]), np.array([xs[ib], ys[jb]])
        mult = sum((2 if c.kind == "hopf" else 1) * len(_crosses(c, qa, qb)) for c in curves)
        folds = sum(len(_crosses(c, qa, qb)) for c in curves if c.fold)
        crossing[(ja * n + ia, jb * n + ib)] = (mult, folds)
        ok = np.all(np.isfinite(W[ja, ia])) and np.all(np.isfinite(W[jb, ib]))
        if mult == 0 and ok:
            parent[find(ja * n + ia)] = find(jb * n + ib)
    members: dict = {}
    for j in range(n):
        for i in range(n):
            if np.all(np.isfinite(W[j, i])):
                members.setdefault(find(j * n + i), []).append((j, i))
    label = np.full((n, n), -1)
    regions: List[Region] = []
    span = np.array([xs[-1] - xs[0], ys[-1] - ys[0]], float)
    for pts in members.values():
        # labelled at its scan point farthest from every curve (a point on a curve has a root on the axis);
        # a "region" of scan points that all lie on curves is none
        clear = np.array([_clearance(np.array([xs[i], ys[j]]), curves, span) for j, i in pts])
        if clear.max() <= 1e-9:
            continue
        # inside the rectangle too where the region allows (a label on the border is hard to read)
        inner = np.minimum(clear, [min(i, len(xs) - 1 - i, j, len(ys) - 1 - j) / (len(xs) - 1) for j, i in pts])
        j, i = pts[int(np.argmax(inner if inner.max() > 1e-9 else clear))]
        q = np.array([xs[i], ys[j]])
        cert = stability(point_linearization(pl.s, W[j, i], pl.u, pl.params(q)))
        for jj, ii in pts:
            label[jj, ii] = len(regions)
        regions.append(Region((float(q[0]), float(q[1])), int(cert.count),
                              bool(cert.complete and cert.details.get("validated", False))))
    for (a, b), (mult, folds) in crossing.items():
        la, lb = label.flat[a], label.flat[b]
        if la < 0 or lb < 0 or la == lb:
            continue
        change = abs(regions[la].unstable - regions[lb].unstable)
        # across a fold the scan's equilibrium may jump to another branch: the count may change by 0 or 1 there
        if change > mult or ((mult - change) % 2 and not folds):
            pl.notes.append(f"the certified counts of regions {la} and {lb} differ by {change}, but the curves "
                            f"between them account for {mult}: a crossing was missed (raise scan or f_max)")
    return regions, label

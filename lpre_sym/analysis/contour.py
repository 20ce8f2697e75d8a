"""Locating the roots in a box: the region, Newton starts and refinement, the argument-principle count.

The steps :func:`lpre_sym.exact_spectrum` and :func:`lpre_sym.stability` are
made of, each working on a characteristic determinant
:class:`lpre_sym.analysis.determinant._Det`:

* **region** (:func:`_region`): a rectangle holding every root with
  Re λ ≥ −μ, from spectral radii of nonnegative bounding matrices (the
  derivation is in :mod:`lpre_sym.analysis.certificate`);
* **seeds** (:func:`_seeds`, :func:`_seed_eigenvalues`): Newton starts, the
  eigenvalues of the system with every delay replaced by a chain of Padé
  P_{6,6} links, each link seeing |λτ/k| ≤ 3; for more than 40 states the
  eigenvalues of A0 near the box and a grid over it;
* **refinement** (:func:`_newton`, :func:`_snap_real`, :func:`_dedupe`):
  batched Newton on log Δ, roots folded to Im λ ≥ 0, made exactly real
  within rounding of the real axis, duplicates merged;
* **count** (:func:`_winding`, :func:`_count_box`, :func:`_multiplicity`):
  the argument principle on the upper half of a box symmetric about the real
  axis (Δ(λ̄) = conj Δ(λ)), sampled adaptively — a segment is halved while
  the phase of Δ changes by more than π/4 along it or |d log Δ/dλ| times its
  length exceeds π/2 — and, on request, validated segment by segment
  (:mod:`lpre_sym.analysis.validated`);
* **budget** (:func:`_check_box_budget`): a box whose roots need more
  contour points, or dense matrices larger than the memory available, or
  whose estimated work (:func:`_work_estimate`: unknowns, nonzeros and LU
  fill of M(λ), contour points) exceeds the work budget
  (:data:`WORK_BUDGET`, ``exact_spectrum(budget=)``), is refused before any
  evaluation.

Large systems (:mod:`lpre_sym.analysis.sparse_det`) take Newton starts from
sparse shift-invert eigen-solves (:func:`_sparse_seed_eigenvalues`) and are
refined by their determinant's own ``newton``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from ..core import validate as core_validate
from ..core.validate import check_real, size_text
from ..delays.approximants import approximant
from ..errors import SpecError, SpectrumError
from . import sparse_det
from .determinant import _Det, _spectral_radius
from .linear import DelayedLinearization
from .validated import _validatable, _validated_phase

_LINK = 6          # Padé degree of one seed link
_RHO = 3.0         # largest |λτ/k| a seed link has to cover
_PHASE_STEP = np.pi / 4
_SEED_BUDGET = 240  # most approximant states in the seed eigenproblem


def _region(cm: "_Det", mu: float, *, shifts: bool = True) -> dict:
    """A finite region holding every root with Re λ ≥ −mu (see
    :func:`lpre_sym.stability` for the derivation).

    Returns a dict: ``ok`` (False when the neutral part has
    ρ(e^{μτ}|Ed|) ≥ 1 and nothing finite can be said), ``rho_neutral``,
    ``c``, ``R`` (every root with Re λ ≥ −mu has |λ − c| ≤ R), ``re_lo``,
    ``re_hi``, ``w`` (the rectangle re_lo ≤ Re λ ≤ re_hi, |Im λ| ≤ w holding
    that part of the disc), ``bound`` (the largest |λ| in it) and ``empty``
    (the disc does not reach Re λ = −mu: no root there at all).
    """
    nx, nd = cm.nx, cm.nd
    Q = np.exp(mu * cm.taus) if nd else np.zeros(0)
    rho_n = 0.0
    sparse = sp.issparse(cm.A0)         # the sparse path of a large system (lpre_sym.analysis.sparse_det)
    eye = (lambda m: sp.identity(m, format="csr")) if sparse else np.eye
    if cm.terms is not None:
        th, Ap = cm.terms
        if sparse:
            S = sp.csr_matrix((nx, nx))
            for t, A_p in zip(th, Ap):
                S = S + math.exp(mu * t) * abs(A_p)
        else:
            S = np.einsum("p,pij->ij", np.exp(mu * th), np.abs(Ap)) if th.size else np.zeros((nx, nx))
    else:
        QE = Q[:, None] * np.abs(cm.Ed)
        rho_n = _spectral_radius(QE)
        if rho_n >= 1.0:
            return dict(ok=False, rho_neutral=rho_n)
        N = np.maximum(np.linalg.solve(np.eye(nd) - QE, np.diag(Q)), 0.0)   # Σ (Q|Ed|)^j Q ≥ 0
        S = (abs(cm.F) @ sp.csr_matrix(N) @ abs(cm.Ex)) if sparse else np.abs(cm.F) @ N @ np.abs(cm.Ex)
    if nd and not cm.neutral:
        rho_n = 0.0
    A = cm.A0
    R0 = _spectral_radius(abs(A) + S)
    eps = 1e-9 * max(1.0, abs(mu))
    re_lo = -mu - eps

    def rect(c, R):
        re_hi = c + R
        if re_hi <= re_lo:
            return None
        w = R if c >= re_lo else math.sqrt(max(0.0, R * R - (re_lo - c) ** 2))
        return re_hi, w

    best = None
    cands = [0.0]
    if shifts and nx:
        cands += [-q * max(R0, 1e-300) for q in (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0)]
    for c in cands:
        R = R0 if c == 0.0 else _spectral_radius(abs(A - c * eye(nx)) + S)
        r = rect(c, R)
        if r is None:
            return dict(ok=True, empty=True, rho_neutral=rho_n, c=c, R=R, re_lo=re_lo, re_hi=c + R, w=0.0,
                        bound=0.0, eps=eps)
        cost = (r[0] - re_lo) + 2 * r[1]
        if best is None or cost < best[0]:
            best = (cost, c, R, r)
    assert best is not None   # the first candidate either returned or set it
    _, c, R, (re_hi, w) = best
    return dict(ok=True, empty=False, rho_neutral=rho_n, c=c, R=R, re_lo=re_lo, re_hi=re_hi, w=w,
                bound=math.hypot(max(abs(re_lo), abs(re_hi)), w), eps=eps)


def _seeds(dl: DelayedLinearization, cm: "_Det", box) -> np.ndarray:
    """Newton starts for the box (re_lo, re_hi, ω).

    Large systems on the sparse path (:mod:`lpre_sym.analysis.sparse_det`):
    shift-invert eigenvalues of the sparse Padé-chain pencil
    (:func:`_sparse_seed_eigenvalues`). Small systems: the eigenvalues of the Padé-chain approximation
    (:func:`_seed_eigenvalues`). Large ones (n_x > 40, where that eigenproblem
    would cost several eigen-analyses of the model) whose delay form is
    available (each evaluation O(n_x n_d²)): the eigenvalues of A0 near the
    box and a grid over it; the count finds what they miss.
    """
    if getattr(cm, "sparse", False):
        return _sparse_seed_eigenvalues(dl, cm, box)
    if cm.b_ok and cm.nx > 40:
        L = 0.25 * max(1.0, box[2], abs(box[0]))
        lam = cm.lamA[(cm.lamA.real > box[0] - L) & (cm.lamA.real < box[1] + L) & (np.abs(cm.lamA.imag) < box[2] + L)]
        lam = np.where(lam.imag < 0, lam.conj(), lam)
        lam = lam + 1e-4 * (1.0 + np.abs(lam)) * (1 + 1j)      # off the poles of the delay form
        tau_sum = float(np.sum(cm.taus)) if cm.nd else 0.0
        nim = max(8, int(math.ceil(box[2] * tau_sum / 2)) + 4)
        hi = min(box[1], max(box[0] + 1.0, 0.0))
        gr = np.linspace(box[0], hi, 10)[1:-1]
        gi = np.linspace(0.0, box[2], nim)
        return np.concatenate([lam, (gr[:, None] + 1j * gi[None, :]).ravel()])
    zr = math.hypot(max(-box[0], min(box[1], max(-box[0], box[2]))), box[2])
    return _seed_eigenvalues(dl, np.asarray(dl.taus, dtype=float) * zr, _RHO)


def _seed_links(dl: DelayedLinearization, zmax: np.ndarray, rho: float, budget: int) -> np.ndarray:
    """Padé links per delay: ceil(zmax_k/rho), scaled down to at most ``budget`` approximant states."""
    links = np.maximum(1, np.ceil(np.asarray(zmax, dtype=float) / rho)).astype(int)
    if links.size and links.sum() * _LINK > budget:
        # too large a box for one eigenproblem: cover what fits, the count finds the rest
        links = np.maximum(1, np.floor(links * (budget / _LINK) / links.sum())).astype(int)
    return links


def _sparse_seed_eigenvalues(dl: DelayedLinearization, cm, box) -> np.ndarray:
    """Newton starts of a large system: the eigenvalues of the sparse Padé-chain pencil near the box
    (shift-invert, :func:`lpre_sym.analysis.sparse_det.sparse_seeds`); when no delay lies in a loop
    they are the roots themselves (the eigenvalues of the delay-free pencil)."""
    zr = math.hypot(max(-box[0], min(box[1], max(-box[0], box[2]))), box[2])
    taus = np.asarray(dl.taus, dtype=float) if dl.system.nd else np.zeros(0)
    links = _seed_links(dl, taus * zr, _RHO, 4 * _SEED_BUDGET)
    return sparse_det.sparse_seeds(dl, cm, box, links, _LINK)


def _seed_eigenvalues(dl: DelayedLinearization, zmax: np.ndarray, rho: float) -> np.ndarray:
    """Eigenvalues of the linear system with delay k replaced by a chain of
    Padé links, ceil(zmax_k/rho) of them (block-sparse descriptor form)."""
    import scipy.linalg as sla

    s, B = dl.system, dl.blocks
    nx, nz, nd = s.nx, s.nz, s.nd
    links = _seed_links(dl, zmax, rho, _SEED_BUDGET)
    reals = []
    for k in range(nd):
        spec = f"chain:{links[k]}*pade:{_LINK}" if links[k] > 1 else f"pade:{_LINK}"
        reals.append([np.asarray(v, dtype=float) for v in approximant(spec).realization()])
    nxi = [r[0].shape[0] for r in reals]
    Nxi = int(sum(nxi))
    ns, ny = nx + Nxi, nz + nd
    A = np.zeros((ns + ny, ns + ny))
    Emass = np.zeros(ns + ny)
    Emass[:nx] = 1.0
    cx, cz, cd = 0, ns, ns + nz   # column offsets
    A[:nx, cx:cx + nx] = B["fx"]
    A[:nx, cz:cz + nz] = B["fz"]
    A[:nx, cd:cd + nd] = B["fd"]
    A[ns:ns + nz, cx:cx + nx] = B["gx"]
    A[ns:ns + nz, cz:cz + nz] = B["gz"]
    A[ns:ns + nz, cd:cd + nd] = B["gd"]
    off = nx
    for k, (Ak, Bk, Ck, Dk) in enumerate(reals):
        nk = Ak.shape[0]
        rows = slice(off, off + nk)
        # tau_k dξ/dt = A ξ + B r_k,  d_k = C ξ + D r_k,  r_k = ex x + ez z + ed d
        A[rows, off:off + nk] = Ak
        A[rows, cx:cx + nx] = Bk @ B["ex"][k:k + 1]
        A[rows, cz:cz + nz] = Bk @ B["ez"][k:k + 1]
        A[rows, cd:cd + nd] = Bk @ B["ed"][k:k + 1]
        Emass[rows] = dl.taus[k]
        rd = ns + nz + k
        A[rd, off:off + nk] = Ck.ravel()
        A[rd, cx:cx + nx] = Dk[0, 0] * B["ex"][k]
        A[rd, cz:cz + nz] = Dk[0, 0] * B["ez"][k]
        A[rd, cd:cd + nd] = Dk[0, 0] * B["ed"][k]
        A[rd, cd + k] -= 1.0
        off += nk
    if ny:
        Gy = A[ns:, ns:]
        cond = np.linalg.cond(Gy)
        if np.isfinite(cond) and cond < 1e12:
            K = np.linalg.solve(Gy, A[ns:, :ns])
            Ar = (A[:ns, :ns] - A[:ns, ns:] @ K) / Emass[:ns, None]
            return np.linalg.eigvals(Ar) if ns else np.zeros(0, complex)
        w = sla.eig(A, np.diag(Emass), right=False)
        return w[np.isfinite(w)]
    return np.linalg.eigvals(A / Emass[:, None]) if ns else np.zeros(0, complex)


# ---------------------------------------------------------------------------
# Newton, deduplication, multiplicity
# ---------------------------------------------------------------------------

def _newton(cm, lam0, box, tol: float, maxit: int = 60, form=None):
    """Batched Newton on log det M from the starts lam0; returns converged roots."""
    lam = np.asarray(lam0, dtype=complex).ravel().copy()
    if lam.size == 0:
        return lam
    if hasattr(cm, "newton"):          # the sparse path: Rayleigh-functional iteration, one LU a step
        return cm.newton(lam, box, tol, maxit)
    re_lo, re_hi, w = box
    diam = math.hypot(re_hi - re_lo, 2 * w)
    max_step = 0.25 * diam
    active = np.ones(lam.size, bool)
    done = np.zeros(lam.size, bool)
    last = np.full(lam.size, np.inf)
    for _ in range(maxit):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        tr = cm.dlog(lam[idx], form)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = 1.0 / tr
        step[~np.isfinite(step)] = 0.0
        big = np.abs(step) > max_step
        step[big] *= max_step / np.abs(step[big])
        lam[idx] -= step
        last[idx] = np.abs(step)
        scale = np.maximum(1.0, np.abs(lam[idx]))
        conv = np.abs(step) <= tol * scale
        lost = ((lam[idx].real < re_lo - diam) | (lam[idx].real > re_hi + diam)
                | (np.abs(lam[idx].imag) > w + diam) | ~np.isfinite(lam[idx]))
        done[idx[conv & ~lost]] = True
        active[idx[conv | lost]] = False
    # rounding can make Newton stagnate just above tol at an ill-conditioned root
    done |= active & (last <= 1e3 * tol * np.maximum(1.0, np.abs(lam)))
    out = lam[done]
    return np.where(out.imag < 0, out.conj(), out)


def _snap_real(cm, roots, box, tol):
    """Make roots within rounding of the real axis exactly real (Newton in real arithmetic)."""
    near = np.abs(roots.imag) <= 1e-6 * np.maximum(1.0, np.abs(roots))
    if not np.any(near):
        return roots
    r = roots[near].real.copy()
    ok = np.zeros(r.size, bool)
    if hasattr(cm, "newton"):          # the sparse path: real Rayleigh-functional steps
        rr = np.full(r.size, np.nan)
        for i, x in enumerate(r):
            got = cm.newton(np.array([x + 0j]), box, tol, 40, real=True)
            if got.size:
                rr[i] = got[0].real
        ok = np.isfinite(rr)
        r = np.where(ok, rr, r)
    prev = np.zeros(r.size)
    for _ in range(0 if hasattr(cm, "newton") else 40):
        with np.errstate(divide="ignore", invalid="ignore"):
            step = (1.0 / cm.dlog(r.astype(complex))).real     # real on the real axis, up to rounding
        step[~np.isfinite(step)] = 0.0
        r = r - np.where(ok, 0.0, step)
        small = np.abs(step) <= tol * np.maximum(1.0, np.abs(r))
        # a 2-cycle straddling the root at the rounding level of Δ: the root is bracketed within |step|
        cycle = ((step * prev < 0) & (np.abs(step) >= 0.5 * np.abs(prev))
                 & (np.abs(step) <= 1e-9 * np.maximum(1.0, np.abs(r))))
        ok |= small | cycle
        prev = step
        if ok.all():
            break
    ok &= np.abs(r - roots[near]) <= 1e-5 * np.maximum(1.0, np.abs(roots[near]))
    out = roots.copy()
    snapped = out[near]
    snapped[ok] = r[ok] + 0j
    out[near] = snapped
    return out


def _dedupe(roots, rtol=1e-8):
    if roots.size == 0:
        return roots
    roots = roots[np.lexsort((roots.real, roots.imag))]
    keep = []
    for z in roots:
        if any(abs(z - k) <= rtol * max(1.0, abs(z)) for k in keep[-50:]):
            continue
        keep.append(z)
    # a second pass over everything (the sort order is not a metric order)
    arr = np.array(keep, dtype=complex)
    if arr.size > 1:
        d = np.abs(arr[:, None] - arr[None, :])
        tolm = rtol * np.maximum(1.0, np.abs(arr))[:, None]
        dup = np.triu(d <= tolm, 1).any(axis=0)
        arr = arr[~dup]
    return arr


def _winding(cm, pts: np.ndarray, closed: bool, max_points: int, *, return_path: bool = False):
    """Total phase change of det M along the polyline pts, refined adaptively.

    A segment is halved while the phase of det M changes by more than π/4
    along it, or while |d log det M/dλ| at one of its ends times its length
    exceeds π/2 — a root near the segment (or a cluster of them) makes the
    logarithmic derivative large at both ends, so a whole turn of the phase
    cannot hide between two samples.

    Returns (phase change, points used, ok, where); ok False when a segment
    could not be resolved (a root on the path) or the point budget ran out,
    ``where`` then the point of the path where it failed. With
    ``return_path`` the refined polyline (closed: its first point repeated
    at the end) is appended to the tuple.
    """
    pts = np.asarray(pts, dtype=complex)
    if closed:
        pts = np.append(pts, pts[0])

    def evaluate(z):
        sg, _, dl_ = cm._eval(z, True)
        g = np.abs(dl_)
        g[~np.isfinite(g)] = np.inf
        return sg, g

    sign, dlg = evaluate(pts)
    scale = max(1.0, float(np.max(np.abs(pts))))
    for _ in range(60):
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.angle(sign[1:] / sign[:-1])
        d[~np.isfinite(d)] = np.pi          # det exactly 0 or not finite: refine there
        seglen = np.abs(pts[1:] - pts[:-1])
        bad = np.flatnonzero((np.abs(d) > _PHASE_STEP) | (np.maximum(dlg[1:], dlg[:-1]) * seglen > np.pi / 2))
        if bad.size == 0:
            return (float(np.sum(d)), pts.size, True, None) + ((pts,) if return_path else ())
        tiny = seglen[bad] < 1e-11 * scale
        if np.any(tiny) or pts.size + bad.size > max_points:
            j = bad[int(np.argmax(tiny))] if np.any(tiny) else bad[0]
            return (float(np.sum(d)), pts.size, False, complex(pts[j])) + ((pts,) if return_path else ())
        mids = 0.5 * (pts[bad] + pts[bad + 1])
        sm, gm = evaluate(mids)
        pts = np.insert(pts, bad + 1, mids)
        sign = np.insert(sign, bad + 1, sm)
        dlg = np.insert(dlg, bad + 1, gm)
    return (float(np.sum(np.angle(sign[1:] / sign[:-1]))), pts.size, False, complex(pts[0])) \
        + ((pts,) if return_path else ())


def _count_box(cm, re_lo, re_hi, w, h0, max_points, validate=None):
    """Roots (with multiplicity) in re_lo < Re < re_hi, |Im| < w, by the
    argument principle on the upper half of the boundary (mirror symmetry).
    Returns (count, points, ok, where): ``where`` names the failed edge.

    ``validate``: a dict of statistics; then (for at most
    ``_VALIDATE_MAX_N`` unknowns) the polyline of :func:`_winding` is
    verified segment by segment by :func:`_validated_phase` and the count is
    the verified phase sum (``ok`` False unless it is within 1e-6 of an
    integer); ``validate["validated"]`` is set False when it was not done."""
    def edge(a, b, h):
        n = max(8, int(math.ceil(abs(b - a) / h)))
        if n <= 2000:
            return np.linspace(a, b, n + 1)[:-1]
        # a long edge: far from the origin the spacing grows with |λ| (2 %); the
        # logarithmic-derivative test of _winding refines wherever that is too coarse
        L, u = abs(b - a), (b - a) / abs(b - a)
        s, out = 0.0, []
        while s < L:
            out.append(a + u * s)
            s += max(h, 0.02 * abs(a + u * s))
        return np.array(out)
    # where Re λ > 0 the delay terms are damped and det M behaves like a
    # polynomial, whose phase moves with 1/|λ|: geometric spacing there
    x_lin = min(re_hi, max(0.0, re_lo) + 2 * w)
    top = [edge(complex(x_lin, w), complex(re_lo, w), h0)]
    if re_hi > x_lin:
        n_geo = int(math.ceil(math.log(re_hi / max(x_lin, w)) / math.log(1.03))) + 2
        xs = np.geomspace(re_hi, max(x_lin, w), n_geo)
        xs = np.clip(xs - max(x_lin, w) + x_lin, x_lin, re_hi)
        top.insert(0, xs[:-1] + 1j * w)
    pts = np.concatenate([edge(complex(re_hi, 0), complex(re_hi, w), h0 if re_hi < 0 else max(h0, w / 64))]
                         + top + [edge(complex(re_lo, w), complex(re_lo, 0), h0), [complex(re_lo, 0)]])
    check = validate is not None and _validatable(cm)
    if validate is not None and not check:
        validate["validated"] = False
    if check:
        dphi, used, ok, where, path = _winding(cm, pts, False, max_points, return_path=True)
        if ok:
            dphi, segs, ok, where = _validated_phase(cm, path, max(1, max_points - used))
            validate["segments"] = validate.get("segments", 0) + segs
            used += segs
            if ok and abs(dphi / np.pi - round(dphi / np.pi)) > 1e-6:
                ok, where = False, complex(re_lo, 0.0)
    else:
        dphi, used, ok, where = _winding(cm, pts, False, max_points)
    if where is not None:
        scale = max(1.0, abs(re_lo), abs(re_hi), w)
        if abs(where.real - re_lo) <= 1e-9 * scale:
            where = f"the left edge Re λ = {re_lo:.6g} (at Im λ ≈ {where.imag:.6g})"
        elif abs(where.real - re_hi) <= 1e-9 * scale:
            where = f"the right edge Re λ = {re_hi:.6g} (at Im λ ≈ {where.imag:.6g})"
        else:
            where = f"the top edge Im λ = {w:.6g} (at Re λ ≈ {where.real:.6g})"
    return dphi / np.pi, used, ok, where


def _multiplicity(cm, roots, max_points, validate=False):
    """Winding number of det M on a small circle around each root (with
    ``validate``, verified by :func:`_validated_phase` where that succeeds;
    the heuristic winding number otherwise)."""
    if roots.size == 0:
        return np.zeros(0, int)
    allr = np.concatenate([roots, roots.conj()])
    mult = np.ones(roots.size, int)
    for i, z in enumerate(roots):
        others = np.abs(allr - z)
        others = others[others > 0]
        r = 1e-4 * max(1.0, abs(z))
        if others.size:
            r = min(r, 0.3 * float(np.min(others)))
        if z.imag != 0:
            r = min(r, 0.5 * abs(z.imag))
        pts = z + r * np.exp(2j * np.pi * np.arange(32) / 32)
        dphi, _, ok, _, path = _winding(cm, pts, True, max_points, return_path=True)
        if ok and validate and _validatable(cm):
            vphi, _, vok, _ = _validated_phase(cm, path, max_points)
            if vok and abs(vphi / (2 * np.pi) - round(vphi / (2 * np.pi))) <= 1e-6:
                dphi = vphi
        if ok:
            mult[i] = max(1, int(round(dphi / (2 * np.pi))))
    return mult


# ---------------------------------------------------------------------------
# the budget of a box
# ---------------------------------------------------------------------------

_POINTS_PER_ROOT = 16   # contour points the phase of Δ needs per root it winds around (at least)


#: The default work budget of :func:`lpre_sym.exact_spectrum` (its ``budget=``) and of
#: :func:`lpre_sym.stability`: estimated seconds of computation (see :func:`_work_estimate`).
WORK_BUDGET = 600.0

# the cost model of _work_estimate (seconds), calibrated on the 2-core reference machine
_T_LU0, _T_LU_NNZ, _T_FLOP = 5e-5, 1.5e-7, 1e-9     # one sparse LU: fixed, per nonzero, per fill flop
_T_EIG = 5e-9                                        # dense eig with vectors: seconds per n³
_BASE_POINTS = 2000                                  # contour points of a box with few roots
_NEWTON_EVALS = 1500                                 # LUs of the root refinement (seeds × steps)


def _pattern_cost(dl):
    """(unknowns n, nonzeros of M(λ), fill flops of one LU) of the augmented characteristic
    matrix, from its pattern alone: the LU is bounded by the envelope of the reverse
    Cuthill–McKee ordering of the symmetrised pattern, Σ_i w_i² flops for row envelope widths w_i,
    and Σ_i w_i entries (returned fourth)."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    s = dl.system
    n = s.nx + s.nz + s.nd
    if n == 0:
        return 0, 0, 0.0, 0.0
    pat = sparse_det._Pattern(s.nx, s.nz, s.nd, sparse_det._sparse_blocks(dl), np.zeros(s.nd))
    P = sp.csc_matrix((np.ones(pat.nnz), pat.indices, pat.indptr), shape=(n, n))
    S = (P + P.T).tocsr()
    perm = reverse_cuthill_mckee(S, symmetric_mode=True)
    Sp = S[perm][:, perm].tocsr()
    rows = np.repeat(np.arange(n), np.diff(Sp.indptr))
    first = np.full(n, n, dtype=np.int64)
    np.minimum.at(first, rows, Sp.indices)
    width = np.maximum(0, np.arange(n) - np.minimum(first, np.arange(n))).astype(float)
    return n, int(pat.nnz), float(np.sum((width + 1.0) ** 2)), float(np.sum(width + 1.0))


def _work_estimate(dl, w, max_points) -> dict:
    """The estimated cost of counting and finding the roots of a box |Im λ| ≤ w, before any work.

    Sparse path (n_x + n_z + n_d above
    :data:`lpre_sym.analysis.sparse_det.SPARSE_MIN`): about two sparse LUs
    per contour point (the point and its difference step) and
    ``_NEWTON_EVALS`` for the refinement, each costing
    ``_T_LU0 + _T_LU_NNZ·nnz + _T_FLOP·fill`` seconds (:func:`_pattern_cost`).
    Dense path: one eigen-decomposition of A0, ``_T_EIG·n_x³``, and as much
    again per root for the residuals. Contour points: ``_BASE_POINTS`` plus
    ``_POINTS_PER_ROOT`` per chain root (``w Στ/π`` of them), at most
    ``max_points``. Returns a dict: ``seconds``, ``sparse``, ``n``, ``nnz``,
    ``fill`` (flops of one LU), ``envelope`` (entries of its factors, at most), ``points``,
    ``evaluations``.
    """
    sy = dl.system
    n = sy.nx + sy.nz + sy.nd
    tau_sum = float(np.sum(dl.taus)) if sy.nd else 0.0
    points = min(float(max_points), _BASE_POINTS + _POINTS_PER_ROOT * w * tau_sum / math.pi)
    sparse_path = n > sparse_det.SPARSE_MIN
    if sparse_path:
        n, nnz, fill, env = _pattern_cost(dl)
        evals = 2.0 * points + _NEWTON_EVALS
        secs = evals * (_T_LU0 + _T_LU_NNZ * nnz + _T_FLOP * fill)
    else:
        nnz, fill, env = n * n, n ** 3 / 3.0, float(n * n)
        evals = 2.0 * points + _NEWTON_EVALS
        secs = _T_EIG * sy.nx ** 3 * 3 + evals * 1e-6 * (1 + sy.nx * max(1, sy.nd) ** 2 / 100.0)
    return dict(seconds=float(secs), sparse=sparse_path, n=n, nnz=nnz, fill=fill, envelope=env, points=points,
                evaluations=evals)


def _check_box_budget(dl, who, w, re_lo, max_points, hint, budget=None):
    """Refuse, before any evaluation, a box whose roots cannot be counted within ``max_points``,
    or whose estimated work exceeds ``budget`` (seconds; default :data:`WORK_BUDGET`).

    A retarded chain of delay τ has one root per 2π/τ of Im λ, so the box
    |Im λ| ≤ w holds about ``w Στ / π`` chain roots; the argument principle
    needs several contour points per root. The dense matrices of the search
    are sized against :func:`lpre_sym.core.validate.memory_budget` as well,
    and the whole search is costed by :func:`_work_estimate` (a
    :class:`SpectrumError` naming the options that make it feasible).
    """
    name = dl.system.name
    if not (math.isfinite(w) and math.isfinite(re_lo) and math.isfinite(math.hypot(w, re_lo))):
        raise SpecError(f"{who} of model {name!r}: the box |Im λ| ≤ {w:g} rad/s, Re λ ≥ {re_lo:g} s^-1 "
                        "is not finite in floating point: give a finite f_max and re_min of at most about 1e300")

    sy = dl.system
    mem = core_validate.memory_budget()
    if sy.nx + sy.nz + sy.nd <= sparse_det.SPARSE_MIN:
        # the dense arrays of the search: eig of A0 with its eigenvectors and their LU (complex), and the
        # seed eigenproblem with its approximant states (real, with a copy)
        nbytes = 16.0 * 4 * sy.nx ** 2 + 8.0 * 3 * (sy.nx + sy.nz + sy.nd + _SEED_BUDGET * (sy.nd > 0)) ** 2
        if nbytes > mem:
            raise SpecError(f"{who} of model {name!r}: {sy.nx} states, {sy.nz} algebraic variables and {sy.nd} "
                            f"delays need dense matrices of about {size_text(nbytes)}, more than the "
                            f"{size_text(mem)} available: reduce the model (fewer states or delays)")
    tau_sum = float(np.sum(dl.taus)) if sy.nd else 0.0
    roots = w * tau_sum / math.pi
    need = _POINTS_PER_ROOT * roots
    if need > max_points:
        raise SpecError(f"{who} of model {name!r}: the box |Im λ| ≤ {w:.4g} rad/s ({w / (2 * math.pi):.4g} Hz) "
                        f"with delays summing to {tau_sum:.4g} s holds about {roots:.3g} roots, whose count needs "
                        f"about {need:.3g} contour points, more than max_points = {max_points}: {hint}")
    budget = WORK_BUDGET if budget is None else float(budget)
    est = _work_estimate(dl, w, max_points)
    if est["sparse"] and 16.0 * 2 * est["envelope"] > mem:
        raise SpecError(f"{who} of model {name!r}: a sparse LU of its {est['n']} unknowns may fill to about "
                        f"{size_text(32.0 * est['envelope'])}, more than the {size_text(mem)} available: reduce "
                        "the model (its variables are coupled nearly densely)")
    if est["seconds"] > budget:
        how = ("each a sparse LU" if est["sparse"] else "after a dense eigen-decomposition")
        opt = ("lower f_max or give re_min closer to 0 (fewer contour points), or raise budget= (estimated "
               "seconds)" if who == "exact_spectrum" else
               "give a smaller margin, or raise lpre_sym.analysis.contour.WORK_BUDGET (estimated seconds)")
        raise SpectrumError(
            f"{who} of model {name!r}: refused before the work — {est['n']} unknowns with {est['nnz']} "
            f"nonzeros in M(λ) (one LU about {est['fill']:.3g} flops), about {est['evaluations']:.3g} "
            f"evaluations of det M(λ) ({how}) over about {est['points']:.3g} contour points are estimated "
            f"at {est['seconds']:.3g} s, more than the budget of {budget:g} s: {opt}; a model whose "
            "variables are coupled nearly densely is costly at any window — reduce it")


def _check_float(value, name, *, allow_none=False):
    return check_real(value, name, allow_none=allow_none)

"""The validated count: a proof per contour segment of the phase change of Δ.

On each segment of the sampled path of an argument-principle count
(:mod:`lpre_sym.analysis.contour`), with midpoint m, half-length r and
constant positive diagonal scalings D1, D2 of the (x, d) characteristic
matrix N(λ) (det N = Δ, :func:`_scalings`), an a-priori bound
Lr ≥ ‖D1(N(λ) − N(m))D2‖₂ for |λ − m| ≤ r (:func:`_segment_bound`, and the
same taken direction by direction through an approximate inverse,
:func:`_directional_bounds`) and q = Lr/σ_min(D1N(m)D2) ≤ 1/2 prove N
nonsingular on the segment and bound its phase change, so the phase change
computed there is exact (:func:`_verify_segments`); a segment that fails is
cut and verified again (:func:`_validated_phase`). The derivation and the
rounding margin are in :mod:`lpre_sym.analysis.certificate`.

Counts are validated for models of at most ``_VALIDATE_MAX_N`` unknowns
n_x + n_d (:func:`_validatable`, read at call time). The functions take a
characteristic determinant :class:`lpre_sym.analysis.determinant._Det` and
use only its reduced matrices (``A0``, ``F``, ``Ex``, ``Ed``, ``taus``).
"""

from __future__ import annotations

import math

import numpy as np

# ---------------------------------------------------------------------------
# the validated count: a proof per contour segment
# ---------------------------------------------------------------------------

_VALIDATE_MAX_N = 60    # n_x + n_d above which counts are not validated (an SVD per segment, O(n³))
_Q_MAX = 0.5            # a segment is verified when ‖X‖₂ ≤ q ≤ 1/2 on it
_ROUND_C = 16.0         # rounding margin: σ_min is lowered by _ROUND_C·n·ε·σ_max
_EPS = float(np.finfo(float).eps)


def _validatable(cm) -> bool:
    """Whether counts on ``cm`` are validated (n_x + n_d ≤ _VALIDATE_MAX_N)."""
    # (the sparse path keeps dense reduced matrices up to far more unknowns; sparse ones are not validated)
    return cm.nx + cm.nd <= _VALIDATE_MAX_N and isinstance(cm.A0, np.ndarray)


def _n_scaled(cm, lam, l1, l2):
    """D1 N(λ) D2 (batched over λ, shape (K, n, n)) for D1 = diag(e^{l1}), D2 = diag(e^{l2}),
    N(λ) = [[λI − A0, −F], [−E(λ)Ex, I − E(λ)Ed]] the (x, d) characteristic matrix.
    The delay rows' factor d1_k e^{−λτ_k} is formed in the log domain (no overflow)."""
    nx, nd = cm.nx, cm.nd
    lam = np.asarray(lam, dtype=complex)
    c2 = np.exp(l2)
    N = np.empty((lam.size, nx + nd, nx + nd), complex)
    r1 = np.exp(l1[:, :nx])
    N[:, :nx, :] = -np.hstack([cm.A0, cm.F])[None] * (r1[:, :, None] * c2[:, None, :])
    ix = np.arange(nx)
    N[:, ix, ix] += lam[:, None] * r1 * c2[:, :nx]
    if nd:
        e = np.exp(l1[:, nx:] - lam[:, None] * cm.taus[None, :])       # d1_k e^{−λτ_k}
        N[:, nx:, :] = -e[:, :, None] * (np.hstack([cm.Ex, cm.Ed])[None] * c2[:, None, :])
        kd = nx + np.arange(nd)
        N[:, kd, kd] += np.exp(l1[:, nx:]) * c2[:, nx:]
    return N


def _scalings(cm, m):
    """Log row and column scalings (l1, l2), positive constants chosen at the midpoints m, and
    D1 N(m) D2: the delay rows by their largest term (e^{−Re m τ_k}·max|[Ex_k, Ed_k]|, or 1), then
    two passes of row/column equilibration (the factors are kept exactly, as logs)."""
    nx, nd = cm.nx, cm.nd
    n = nx + nd
    K = m.size
    l1, l2 = np.zeros((K, n)), np.zeros((K, n))
    if nd:
        u = np.max(np.abs(np.hstack([cm.Ex, cm.Ed])), axis=1)
        with np.errstate(divide="ignore"):
            lu = np.where(u > 0, np.log(np.where(u > 0, u, 1.0)), -np.inf)
        l1[:, nx:] = -np.maximum(-m.real[:, None] * cm.taus[None, :] + lu[None, :], 0.0)
    M = _n_scaled(cm, m, l1, l2)
    a = np.abs(M)
    R, C = np.ones((K, n)), np.ones((K, n))
    for _ in range(2):
        rs = np.max(a, axis=2)
        rs = np.where((rs > 0) & np.isfinite(rs), rs, 1.0)
        a /= rs[:, :, None]
        cs = np.max(a, axis=1)
        cs = np.where((cs > 0) & np.isfinite(cs), cs, 1.0)
        a /= cs[:, None, :]
        R *= rs
        C *= cs
    l1 -= np.log(R)
    l2 -= np.log(C)
    M /= R[:, :, None]
    M /= C[:, None, :]
    return l1, l2, M


def _segment_bound(cm, m, r, l1, l2):
    """Bounds on the segment |λ − m| ≤ r (batched), for ΔN = D1 (N(λ) − N(m)) D2:

    * Lr ≥ ‖ΔN‖₂, from ‖[A; B]‖₂² ≤ ‖A‖₂² + ‖B‖_F²: the state rows differ
      by (λ − m)·I (a diagonal: norm ≤ r·max_i d1_i d2_i), delay row k by
      (e^{−λτ_k} − e^{−mτ_k})[Ex_k, Ed_k], |e^{−λτ} − e^{−mτ}| ≤ |e^{−mτ}|(e^{rτ} − 1);
    * Ln ≥ ‖ΔN‖_* (nuclear norm), the same parts: r Σ_i d1_i d2_i + Σ_k of the rows' norms;
    * Dn ≥ ‖D1 N′(λ) D2‖_*: Σ_i d1_i d2_i + Σ_k τ_k e^{rτ_k} d1_k |e^{−mτ_k}| ‖[Ex_k, Ed_k] D2‖.
    """
    nx, nd = cm.nx, cm.nd
    sq, nuc, der = np.zeros(m.size), np.zeros(m.size), np.zeros(m.size)
    if nx:
        dd = np.exp(l1[:, :nx] + l2[:, :nx])
        sq += (r * np.max(dd, axis=1)) ** 2
        nuc += r * np.sum(dd, axis=1)
        der += np.sum(dd, axis=1)
    if nd:
        W = np.hstack([cm.Ex, cm.Ed])                                   # (nd, n)
        u = np.sqrt(np.einsum("kj,nj->nk", W * W, np.exp(2 * l2)))     # ‖[Ex_k, Ed_k] D2‖
        with np.errstate(over="ignore", invalid="ignore"):
            rt = r[:, None] * cm.taus[None, :]
            g = np.exp(l1[:, nx:] - m.real[:, None] * cm.taus[None, :]) * u     # d1_k |e^{−mτ_k}| ‖·‖
            c = np.expm1(rt) * g
            sq += np.sum(c * c, axis=1)
            nuc += np.sum(c, axis=1)
            der += np.sum(cm.taus[None, :] * np.exp(rt) * g, axis=1)
    out = []
    with np.errstate(invalid="ignore"):
        for v in (np.sqrt(sq), nuc, der):
            v = v * (1 + 1e-10)                                          # the rounding of these sums
            out.append(np.where(np.isfinite(v), v, np.inf))
    return tuple(out)


def _directional_bounds(cm, Mm, m, r, l1, l2):
    """The bounds of :func:`_segment_bound` taken through an approximate inverse Y ≈ (D1N(m)D2)⁻¹,
    direction by direction instead of through σ_min (sharper where N(m) is ill-conditioned in
    directions the change does not excite). With η ≥ ‖I − Y·D1N(m)D2‖₂ < 1 (checked, rounding
    included), ‖(D1N(m)D2)⁻¹B‖ ≤ ‖YB‖/(1 − η) for any B. ΔN is (λ − m)·Dx (Dx = diag(d1_i d2_i) on the
    state rows) plus rank-one delay rows φ_k e_k w_kᵀ (w_kᵀ = d1_k [Ex_k, Ed_k]D2,
    |φ_k| ≤ |e^{−mτ_k}|(e^{rτ_k} − 1)), so

    * q ≥ ‖X‖₂: (r‖YDx‖_F + Σ_k |φ_k| ‖Ye_k‖ ‖w_k‖) / (1 − η);
    * p ≥ ‖X‖_*: (r √nx ‖YDx‖_F + Σ_k |φ_k| ‖Ye_k‖ ‖w_k‖) / (1 − η);
    * D ≥ ‖(D1N(m)D2)⁻¹ D1N′(λ)D2‖_*: (√nx ‖YDx‖_F + Σ_k τ_k e^{rτ_k}|e^{−mτ_k}| ‖Ye_k‖ ‖w_k‖) / (1 − η).

    Returns (q, p, D), inf where the inverse fails its check.
    """
    nx, nd = cm.nx, cm.nd
    n = nx + nd
    K = m.size
    inf = np.full(K, np.inf)
    with np.errstate(all="ignore"):
        try:
            Y = np.linalg.inv(Mm)
        except np.linalg.LinAlgError:
            return inf, inf, inf
        R = np.einsum("kij,kjl->kil", Y, Mm)
        R[:, np.arange(n), np.arange(n)] -= 1.0
        nY = np.sqrt(np.sum(np.abs(Y) ** 2, axis=(1, 2)))
        nM = np.sqrt(np.sum(np.abs(Mm) ** 2, axis=(1, 2)))
        # the residual's own rounding: each entry of Y·M within n·ε·Σ|Y||M|
        eta = np.sqrt(np.sum(np.abs(R) ** 2, axis=(1, 2))) + _ROUND_C * n * _EPS * nY * nM
        base = np.zeros(K)
        nuc = np.zeros(K)
        der = np.zeros(K)
        if nx:
            dd = np.exp(l1[:, :nx] + l2[:, :nx])                        # (K, nx)
            ydx = np.sqrt(np.sum(np.abs(Y[:, :, :nx]) ** 2 * (dd ** 2)[:, None, :], axis=(1, 2)))
            ydx = ydx + _ROUND_C * n * _EPS * nY * np.max(dd, axis=1)
            base += r * ydx
            nuc += r * math.sqrt(nx) * ydx
            der += math.sqrt(nx) * ydx
        if nd:
            W = np.hstack([cm.Ex, cm.Ed])
            u = np.sqrt(np.einsum("kj,nj->nk", W * W, np.exp(2 * l2)))  # ‖[Ex_k, Ed_k]D2‖
            g = np.exp(l1[:, nx:] - m.real[:, None] * cm.taus[None, :]) * u   # d1_k |e^{−mτ_k}| ‖·‖
            ye = np.sqrt(np.sum(np.abs(Y[:, :, nx:]) ** 2, axis=1)) + _ROUND_C * n * _EPS * nY[:, None]
            rt = r[:, None] * cm.taus[None, :]
            c = np.expm1(rt) * g * ye
            base += np.sum(c, axis=1)
            nuc += np.sum(c, axis=1)
            der += np.sum(cm.taus[None, :] * np.exp(rt) * g * ye, axis=1)
        ok = np.isfinite(eta) & (eta < 0.5)
        out = []
        for v in (base, nuc, der):
            v = v * (1 + 1e-10) / (1 - np.where(ok, eta, 0.0))
            out.append(np.where(ok & np.isfinite(v), v, np.inf))
    return tuple(out)


_MAX_PIECES = 16        # most phase samples inside one verified segment (more: the segment is split)


def _verify_segments(cm, a, b, l1=None, l2=None):
    """Verify the segments [a_j, b_j] (batched), with scalings (l1, l2) given or chosen at the midpoints.

    Returns (ok, phase, q, l1, l2): ``ok`` where det N ≠ 0 on the whole
    segment is proved, ``phase`` there the exact continuous phase change of
    det N from a_j to b_j, ``q`` the contraction found (inf: none).
    """
    n = cm.nx + cm.nd
    K = a.size
    ok = np.zeros(K, bool)
    phase = np.zeros(K)
    if n == 0:                          # det N ≡ 1
        return np.ones(K, bool), phase, np.zeros(K), np.zeros((K, 0)), np.zeros((K, 0))
    m = 0.5 * (a + b)
    if l1 is None:
        l1, l2, Mm = _scalings(cm, m)
    else:
        Mm = _n_scaled(cm, m, l1, l2)
    r = 0.5 * np.abs(b - a)
    fin = np.all(np.isfinite(Mm), axis=(1, 2))
    Mm[~fin] = np.eye(n)
    s = np.linalg.svd(Mm, compute_uv=False)
    s_lo = s[:, -1] - _ROUND_C * n * _EPS * s[:, 0]
    Lr, Ln, Dn = _segment_bound(cm, m, r, l1, l2)
    qd, pd, dd = _directional_bounds(cm, Mm, m, r, l1, l2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        pos = fin & (s_lo > 0)
        q = np.minimum(np.where(pos, Lr / s_lo, np.inf), np.where(fin, qd, np.inf))
        p = np.minimum(np.where(pos, Ln / s_lo, np.inf), np.where(fin, pd, np.inf))
        pos = pos | (fin & np.isfinite(qd))
        # ‖X‖₂ ≤ q ≤ 1/2 on the segment, X(λ) = (D1N(m)D2)⁻¹ D1(N(λ) − N(m))D2: N(λ) ≠ 0 there, and
        # the phase change from m to λ is Σ_j Arg(1 + x_j), x_j the eigenvalues of X(λ), so
        # |it| ≤ Σ_j arcsin|x_j| ≤ (arcsin q / q)·Σ_j|x_j| ≤ (arcsin q / q)·p (arcsin convex; Weyl:
        # Σ_j|x_j| ≤ ‖X‖_* ≤ ‖(D1N(m)D2)⁻¹‖₂‖ΔN‖_*). Twice that below 3π/4 (π, less a rounding margin):
        # the principal angle of det N(b)/det N(a) is the phase change. Otherwise the segment is cut
        # into k pieces on each of which the phase moves less than 3π/4: |d arg det N/dλ| =
        # |tr((D1N(λ)D2)⁻¹ D1N′(λ)D2)| ≤ ‖D1N′D2‖_* / ((1 − q) σ_min) ≤ Dn / ((1 − q) σ_lo)
        gain = np.where(q > 0, np.arcsin(np.minimum(q, 1.0)) / np.where(q > 0, q, 1.0), 1.0)
        easy = 2 * gain * p < 0.75 * np.pi
        rate = np.where(pos, np.minimum(np.where(s_lo > 0, Dn / s_lo, np.inf), dd) / (1 - np.minimum(q, 0.99)),
                        np.inf)
        k = np.where(easy, 1.0, np.ceil(2 * r * rate / (0.75 * np.pi)))
    good = fin & (q <= _Q_MAX) & (k <= _MAX_PIECES)
    idx = np.flatnonzero(good)
    if idx.size:
        kk = k[idx].astype(int)
        first = np.cumsum(kk + 1) - (kk + 1)            # each segment's first sample: k + 1 samples each
        seg = np.repeat(np.arange(idx.size), kk + 1)
        t = (np.arange(seg.size) - first[seg]) / kk[seg]
        gi = idx[seg]
        lam = a[gi] + (b[gi] - a[gi]) * t
        # arg det(D1 N D2) = arg det N for any positive D1, D2: a sample shared by two segments (the end
        # of one, the start of the next) is evaluated once, with the first one's scalings
        new = np.ones(lam.size, bool)
        new[first[1:]] = lam[first[1:]] != lam[first[1:] - 1]
        sg = np.empty(lam.size, complex)
        sg[new] = np.linalg.slogdet(_n_scaled(cm, lam[new], l1[gi[new]], l2[gi[new]]))[0]
        src = np.maximum.accumulate(np.where(new, np.arange(lam.size), 0))
        sg = sg[src]
        d = np.angle(sg[1:] * np.conj(sg[:-1]))
        d[first[1:] - 1] = 0.0                          # the step from one segment's end to the next start
        ph = np.add.reduceat(d, first)
        fine = np.isfinite(ph)
        ok[idx[fine]] = True
        phase[idx[fine]] = ph[fine]
    return ok, phase, np.where(good | (q > _Q_MAX), q, 2 * _Q_MAX), l1, l2


def _validated_phase(cm, pts, max_segments):
    """The continuous phase change of det N along the polyline pts, each
    segment proved free of zeros (see :func:`lpre_sym.stability`
    for the lemma); a segment that cannot be verified is cut (about in
    proportion to its contraction bound), its pieces keeping its scalings, up
    to ``max_segments`` segments in all.

    Returns (phase, segments, ok, where): ``ok`` False when a segment shrank
    to rounding size (a root on the path) or the budget ran out, ``where``
    then a point of the unverified segment.
    """
    pts = np.asarray(pts, dtype=complex)
    a, b = pts[:-1], pts[1:]
    scale = max(1.0, float(np.max(np.abs(pts)))) if pts.size else 1.0
    total, done = 0.0, 0
    l1 = l2 = None
    chunk = max(1, int(1_000_000 // max(1, (cm.nx + cm.nd) ** 2)))
    while a.size:
        res = [_verify_segments(cm, a[i:i + chunk], b[i:i + chunk],
                                None if l1 is None else l1[i:i + chunk], None if l2 is None else l2[i:i + chunk])
               for i in range(0, a.size, chunk)]
        ok, ph, q, l1, l2 = (np.concatenate(v) for v in zip(*res))
        total += float(np.sum(ph[ok]))
        done += int(np.sum(ok))
        a, b, q, l1, l2 = a[~ok], b[~ok], q[~ok], l1[~ok], l2[~ok]
        if not a.size:
            break
        # q grows about linearly with the length: cut into about 1.2 q/_Q_MAX pieces (2 to 64)
        with np.errstate(invalid="ignore"):
            k = np.clip(np.ceil(1.2 * np.nan_to_num(q, nan=1e9, posinf=1e9) / _Q_MAX), 2, 64).astype(int)
        tiny = np.abs(b - a) < 1e-12 * scale
        if np.any(tiny) or done + int(np.sum(k)) > max_segments:
            j = int(np.argmax(tiny)) if np.any(tiny) else 0
            return total, done + a.size, False, complex(0.5 * (a[j] + b[j]))
        seg = np.repeat(np.arange(a.size), k)
        t = np.arange(seg.size) - np.repeat(np.cumsum(k) - k, k)
        kk = k[seg]
        a, b = a[seg] + (b[seg] - a[seg]) * (t / kk), a[seg] + (b[seg] - a[seg]) * ((t + 1) / kk)
        l1, l2 = l1[seg], l2[seg]
    return total, done, True, None

"""The difference operator of a neutral loop: its essential chain, strong stability, and the bound it gives.

A delayed algebraic loop (a cycle in Ed of the reduced form
λx = A0 x + F d, d = E(λ)(Ex x + Ed d), E(λ) = diag(e^{−λτ_k})) makes the
system neutral: besides finitely many roots in any right half-plane it has
chains of roots along the zeros of the difference operator's characteristic
function det(I − E(λ)Ed) (for |Im λ| → ∞ the roots of the full system approach
them). Write Ed = Σ_g E_g, E_g the rows of the delays equal to the g-th
distinct delay τ_g.

* **Commensurate delays** (τ_g = n_g h, n_g integers, detected to a relative
  1e-9 with h = τ_min/q, q ≤ 64): with z = e^{−λh},
  det(I − Σ_g E_g z^{n_g}) is a polynomial. Its roots z_j are the reciprocals
  of the nonzero eigenvalues ν_j of the block companion matrix of
  ν^m I − Σ_j B_j ν^{m−j} (B_j = Σ_{n_g = j} E_g, m = max n_g), and each gives a
  vertical line of zeros λ = −(ln z_j + 2πik)/h, Re λ = −ln|z_j|/h = ln|ν_j|/h.
  The essential abscissa is exactly a_D = ln max_j |ν_j| / h (−∞ when every
  ν_j is 0: a nilpotent loop has no chain) — :func:`difference_operator`.
* **Strong stability** (Hale): sup over θ ∈ [0, 2π]^K of ρ(Σ_g E_g e^{iθ_g}) < 1,
  the condition for the chain to stay left of the axis for every small
  change of the delays (whatever their ratios). ρ(Σ|E_g|) < 1 implies it; the
  converse fails (a 2×2 loop can have ρ(Ed) < 1 < ρ(|Ed|)). Bounded on a grid
  over the torus with the Bauer–Fike perturbation bound between grid points.
* **The bound** (:func:`resolvent_bound`): on Re λ ≥ −μ, |e^{−λτ_g}| ≤
  q_g = e^{μτ_g}, and G(w) = (I − Σ_g w_g E_g)⁻¹ diag(w) is analytic on the
  polydisc |w_g| ≤ q_g (commensurate: on the disc |z| ≤ e^{μh}) when no zero
  of the loop lies there, so by the maximum principle each entry |G_ij| is
  at most its maximum on the torus (the circle). That maximum is bounded
  from samples plus the resolvent perturbation bound between them:
  ‖(I − X(t))⁻¹‖ ≤ g_s/(1 − g_s L δ) and ‖G(t) − G(s)‖ ≤ that times
  (q_max δ' + g_s L δ ‖W_s‖), L a Lipschitz constant of X. The matrix
  N ≥ sup |G| replaces (I − Q|Ed|)⁻¹Q in the root bound of
  :func:`lpre_sym.stability`: every root with Re λ ≥ −μ has
  |λ − c| ≤ ρ(|A0 − cI| + |F| N |Ex|).

These bounds are computed in floating point (rounding-level safety
factors), like the rest of the floating-point certificate; they are not part
of the ball-arithmetic proof.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = ["DifferenceOperator", "difference_operator"]

_COMM_TOL = 1e-9       # relative tolerance of the commensurability test
_COMM_Q = 64           # h = τ_min / q, q ≤ this
_COMM_M = 400          # largest n_g (block companion of size m·n_d)
_TORUS_POINTS = 2 ** 16


@dataclass(frozen=True)
class DifferenceOperator:
    """The difference operator d(t) = Σ_g E_g d(t − τ_g) of a neutral loop (see :func:`difference_operator`).

    Attributes
    ----------
    taus : numpy.ndarray
        The distinct delays τ_g of the loop's rows.
    commensurate : bool
        Whether τ_g = n_g h (to a relative 1e-9, h = τ_min/q, q ≤ 64, n_g ≤ 400).
    h : float
        The base delay (nan when not commensurate).
    n : numpy.ndarray
        The integers n_g (empty when not commensurate).
    abscissa : float
        The essential abscissa a_D: the largest Re λ of the chains of zeros of
        det(I − Σ_g E_g e^{−λτ_g}) — exact for commensurate delays; otherwise an
        upper bound ln(ρ_sup)/τ_min (ρ_sup ≥ 1) or ln(ρ_sup)/τ_max (ρ_sup < 1).
    rho_sup : float
        An upper bound on sup_θ ρ(Σ_g E_g e^{iθ_g}) (inf when it could not be bounded).
    rho_sampled : float
        The largest ρ(Σ_g E_g e^{iθ_g}) on the sampled grid (a lower bound on the sup: at least 1 proves
        the operator not strongly stable).
    strongly_stable : bool
        rho_sup < 1: the chain stays left of the axis for every change of the delays.
    """

    taus: np.ndarray
    commensurate: bool
    h: float
    n: np.ndarray
    abscissa: float
    rho_sup: float
    strongly_stable: bool
    rho_sampled: float = math.nan

    def __str__(self):
        how = (f"commensurate delays τ = n·h, h = {self.h:.6g} s: essential chain at Re λ = {self.abscissa:.6g}"
               if self.commensurate else f"essential chain at Re λ ≤ {self.abscissa:.6g}")
        if self.strongly_stable:
            st = f"sup ρ(Σ E_k e^(iθ_k)) ≤ {self.rho_sup:.6g} < 1, strongly stable"
        elif self.rho_sampled >= 1.0:
            st = (f"sup ρ(Σ E_k e^(iθ_k)) ≥ {self.rho_sampled:.6g}, not strongly stable (a change of the "
                  "delay ratios can move the chain right" + (": the chain is that of delays exactly n·h)"
                                                             if self.commensurate else ")"))
        else:
            st = f"strong stability not established (sup ρ(Σ E_k e^(iθ_k)) ≤ {self.rho_sup:.6g})"
        return f"difference operator: {how}; {st}"


def _groups(Ed, taus):
    """(distinct delays, their row blocks E_g as (K, nd, nd))."""
    taus = np.asarray(taus, dtype=float)
    tg = np.unique(taus)
    E = np.zeros((tg.size,) + Ed.shape)
    for g, t in enumerate(tg):
        rows = taus == t
        E[g][rows] = Ed[rows]
    return tg, E


def _commensurate(tg):
    """(h, n) with tg = n·h to _COMM_TOL, or None."""
    r = tg / tg[0]
    for q in range(1, _COMM_Q + 1):
        n = np.rint(r * q)
        if np.all(np.abs(r * q - n) <= _COMM_TOL * r * q) and n.max() <= _COMM_M:
            return tg[0] / q, n.astype(int)
    return None


def _companion_radius(E, n):
    """max |ν| over the eigenvalues of the block companion of ν^m I − Σ_j B_j ν^{m−j}."""
    nd = E.shape[1]
    m = int(n.max())
    B = np.zeros((m, nd, nd))
    for g, ng in enumerate(n):
        B[ng - 1] += E[g]
    C = np.zeros((m * nd, m * nd))
    C[:nd, :] = np.concatenate(list(B), axis=1)
    if m > 1:
        C[nd:, :-nd] = np.eye((m - 1) * nd)
    ev = np.linalg.eigvals(C)
    return float(np.max(np.abs(ev))) if ev.size else 0.0


def _param(E, q, A, npts):
    """Samples X(t) = Σ_g q_g e^{i(A t)_g} E_g on a uniform grid of the torus T^D (D = A.shape[1]).

    Returns (X (N, nd, nd), W (N, K) the factors, δ the half-spacing)."""
    D = A.shape[1]
    per = max(4, int(round(npts ** (1.0 / D))))
    t1 = (np.arange(per) + 0.5) * (2 * np.pi / per)
    grids = np.meshgrid(*([t1] * D), indexing="ij")
    T = np.stack([g.ravel() for g in grids], axis=1)               # (N, D)
    W = q[None, :] * np.exp(1j * (T @ A.T))                        # (N, K)
    X = np.einsum("ng,gij->nij", W, E)
    return X, W, np.pi / per


def _compress(E):
    """The row blocks E_g of Ed = U Σ Vᴴ (rank r) as r×r blocks Σ Vᴴ E_g-rows U: ρ(Σ w_g E_g) is ρ of
    Σ w_g (Σ Vᴴ P_g U) (ρ(AB) = ρ(BA)), free of the defective zero eigenvalues of repeated rows.
    Returns (blocks, truncation: the 2-norm of what the rank cut dropped)."""
    Ed = np.sum(E, axis=0)
    if not Ed.size:
        return E, 0.0
    U, sv, Vh = np.linalg.svd(Ed)
    r = int(np.sum(sv > 1e-13 * max(sv[0], 1e-300)))
    drop = float(sv[r]) if r < sv.size else 0.0
    U, S, Vh = U[:, :r], sv[:r], Vh[:r]
    P = np.array([np.diag(np.any(Eg != 0, axis=1).astype(float)) for Eg in E])
    blocks = np.einsum("ri,gij,jk->grk", S[:, None] * Vh, P, U)
    return blocks, drop


def _rho_sup(E, q, A, budget=_TORUS_POINTS):
    """An upper bound on sup_t ρ(X(t)) (Bauer–Fike between grid points), refined up to a budget."""
    E, drop = _compress(E)
    Lg = np.array([np.linalg.norm(Eg, 2) for Eg in E]) * q         # Lipschitz per factor
    L = float(np.sum(Lg * np.sum(np.abs(A), axis=1)))
    best = math.inf
    npts = 256
    while npts <= budget:
        X, _, delta = _param(E, q, A, npts)
        lam, V = np.linalg.eig(X)
        try:
            kappa = np.linalg.cond(V)
        except np.linalg.LinAlgError:
            kappa = np.full(X.shape[0], np.inf)
        kappa = np.where(np.isfinite(kappa), kappa, np.inf)
        rho = np.max(np.abs(lam), axis=1)
        bound = float(np.max(rho + kappa * (L * delta + drop * float(np.max(q))))) * (1 + 1e-12)
        best = min(best, bound)
        if best < 1.0 or float(np.max(rho)) >= 1.0:
            return best, float(np.max(rho))
        npts *= 4
    return best, float(np.max(rho))


def difference_operator(Ed, taus) -> DifferenceOperator:
    """The essential chain and the strong stability of the difference operator d = Σ_k E_k d(t − τ_k).

    Parameters
    ----------
    Ed : array_like
        The (n_d, n_d) delay-to-delay block of the reduced form (row k: the
        delay of τ_k); :meth:`lpre_sym.DelayedLinearization.reduced` gives it.
    taus : array_like
        The n_d delays (s).

    Returns
    -------
    DifferenceOperator

    Examples
    --------
    >>> import numpy as np
    >>> # z(t) = 1.2 z(t − 0.1) − 0.5 z(t − 0.2): two delays of one variable
    >>> op = difference_operator([[1.2, -0.5], [1.2, -0.5]], [0.1, 0.2])
    >>> w = np.roots([0.5, -1.2, 1.0])                 # 1 − 1.2 w + 0.5 w² = 0
    >>> bool(abs(op.abscissa - np.max(-np.log(np.abs(w)) / 0.1)) < 1e-9), op.strongly_stable
    (True, False)
    """
    Ed = np.asarray(Ed, dtype=float)
    taus = np.asarray(taus, dtype=float).ravel()
    tg, E = _groups(Ed, taus)
    K = tg.size
    if K == 1:                         # sup_θ ρ(e^{iθ}E) = ρ(E)
        ev = np.linalg.eigvals(E[0])
        rho_smp = float(np.max(np.abs(ev))) if ev.size else 0.0
        rho_sup = rho_smp * (1 + 1e-12)
    else:
        rho_sup, rho_smp = _rho_sup(E, np.ones(K), np.eye(K))
    com = _commensurate(tg)
    if com is not None:
        h, n = com
        nu = _companion_radius(E, n)
        a = math.log(nu) / h if nu > 0 else -math.inf
        return DifferenceOperator(tg, True, float(h), n, float(a), float(rho_sup), bool(rho_sup < 1.0), rho_smp)
    if rho_sup < 1.0:
        a = math.log(rho_sup) / float(tg.max()) if rho_sup > 0 else -math.inf
    else:
        a = math.log(rho_sup) / float(tg.min()) if math.isfinite(rho_sup) else math.inf
    return DifferenceOperator(tg, False, math.nan, np.zeros(0, int), float(a), float(rho_sup), bool(rho_sup < 1.0),
                              rho_smp)


def resolvent_bound(Ed, taus, mu: float, op: DifferenceOperator, budget: int = _TORUS_POINTS):
    """N (n_d × n_d) with |((I − E(λ)Ed)⁻¹E(λ))_ij| ≤ N_ij on Re λ ≥ −μ, or None when none is found.

    Requires the loop to have no zero in Re λ ≥ −μ: a commensurate chain with
    a_D < −μ, or otherwise sup_θ ρ(Σ_g e^{μτ_g} e^{iθ_g} E_g) < 1 (checked here)."""
    Ed = np.asarray(Ed, dtype=float)
    taus = np.asarray(taus, dtype=float).ravel()
    tg, E = _groups(Ed, taus)
    K, nd = tg.size, Ed.shape[0]
    if op.commensurate:
        if not op.abscissa < -mu - 1e-12 * max(1.0, abs(mu)):
            return None
        r = math.exp(mu * op.h)
        q = r ** op.n.astype(float)
        A = op.n.astype(float)[:, None]
    else:
        q = np.exp(mu * tg)
        A = np.eye(K)
        rs, _ = _rho_sup(E, q, A, budget)
        if not rs < 1.0:
            return None
    # which rows belong to which group: W acts on rows
    gid = np.searchsorted(tg, taus)
    Lg = np.array([np.linalg.norm(Eg, 2) for Eg in E]) * q
    L = float(np.sum(Lg * np.sum(np.abs(A), axis=1)))
    dq = float(np.max(q * np.sum(np.abs(A), axis=1)))
    npts = 512 if A.shape[1] == 1 else 4096
    best = None
    while npts <= budget:
        X, W, delta = _param(E, q, A, npts)
        Wr = W[:, gid]                                             # per row
        Ms = np.eye(nd)[None] - X
        try:
            Minv = np.linalg.inv(Ms)
        except np.linalg.LinAlgError:
            return None
        G = Minv * Wr[:, None, :]                                  # (I − X)⁻¹ diag(w)
        g = np.linalg.norm(Minv, 2, axis=(1, 2))
        t = g * L * delta
        if np.all(t < 0.5):
            gt = g / (1.0 - t)
            wn = np.max(np.abs(Wr), axis=1)
            inc = gt * (dq * delta + g * L * delta * wn)
            N = np.max(np.abs(G) + inc[:, None, None], axis=0) * (1 + 1e-10)
            best = N if best is None else np.minimum(best, N)      # each is a bound: so is their minimum
            if float(np.max(inc)) <= 0.05 * float(np.max(np.abs(G))) + 1e-300:
                return best
        npts *= 4
    return best


def strong_region(cm, mu: float, op: DifferenceOperator) -> dict:
    """The region of :func:`lpre_sym.analysis.contour._region` for a loop with ρ(e^{μτ}|Ed|) ≥ 1 whose
    difference operator has no zero in Re λ ≥ −μ: N from :func:`resolvent_bound` in place of
    (I − Q|Ed|)⁻¹Q. ``ok`` False when no bound was found (the dict then says why in ``why``)."""
    from .determinant import _spectral_radius
    N = resolvent_bound(cm.Ed, cm.taus, mu, op)
    if N is None:
        return dict(ok=False, why="no bound on the loop's resolvent", rho_neutral=op.rho_sup)
    nx = cm.nx
    S = np.abs(cm.F) @ N @ np.abs(cm.Ex)
    A = cm.A0
    R0 = _spectral_radius(np.abs(A) + S)
    eps = 1e-9 * max(1.0, abs(mu))
    re_lo = -mu - eps
    best: Optional[tuple] = None
    for c in [0.0] + ([-f * max(R0, 1e-300) for f in (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0)] if nx else []):
        R = R0 if c == 0.0 else _spectral_radius(np.abs(A - c * np.eye(nx)) + S)
        if c + R <= re_lo:
            return dict(ok=True, empty=True, rho_neutral=op.rho_sup, c=c, R=R, re_lo=re_lo, re_hi=c + R,
                        w=0.0, bound=0.0, eps=eps, N=N)
        w = R if c >= re_lo else math.sqrt(max(0.0, R * R - (re_lo - c) ** 2))
        cost = (c + R - re_lo) + 2 * w
        if best is None or cost < best[0]:
            best = (cost, c, R, c + R, w)
    assert best is not None          # the first shift either returned or set it
    _, c, R, re_hi, w = best
    return dict(ok=True, empty=False, rho_neutral=op.rho_sup, c=c, R=R, re_lo=re_lo, re_hi=re_hi, w=w,
                bound=math.hypot(max(abs(re_lo), abs(re_hi)), w), eps=eps, N=N)

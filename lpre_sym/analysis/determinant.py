"""The characteristic determinant of the linearised delay system, and a-priori bounds on its roots.

The roots λ of the delay system are the zeros of Δ(λ), the determinant of the
*reduced* characteristic matrix — the algebraic variables eliminated by the
constant index-1 Schur complement (``dl.reduced()`` of a
:class:`lpre_sym.DelayedLinearization`):

    Δ(λ) = det [[λI − A0, −F], [−E(λ)Ex, I − E(λ)Ed]],        E(λ) = diag(e^{−λτ_k}).

:class:`_Det` evaluates the phase of Δ, log|Δ| and d log Δ/dλ, batched over λ,
in one of two forms chosen per point so that neither overflow nor
cancellation can corrupt the phase: the delay form
det(λI − A0)·det(I − E(λ)(Ed + Ex(λI − A0)⁻¹F)) through one
eigen-decomposition of A0 (O(n_x n_d²) per point), and the state form
det(λI − A0 − Σ_p e^{−λθ_p}A_p) with rows scaled by e^{−max(0, −Re λ)·T_i} —
the one that stays exact far in the left half-plane, where several delays
behind one variable make the augmented matrix cancel to e^{−700} of its
entries. A neutral system (a cycle of delayed algebraic variables) keeps the
(x, d) matrix with scaled delay rows.

Above :data:`lpre_sym.analysis.sparse_det.SPARSE_MIN` unknowns
n_x + n_z + n_d, ``_Det(dl)`` returns a
:class:`lpre_sym.analysis.sparse_det._SparseDet` instead (the same methods):
Δ through a sparse LU of the augmented matrix, no dense matrix and no
eigen-decomposition.

The a-priori bounds work on the same reduced matrices: :func:`re_bound`
bounds Re λ of every root by norms, and :func:`_spectral_radius` bounds the
spectral radius of a nonnegative matrix, on which the region of
:func:`lpre_sym.stability` is built (:mod:`lpre_sym.analysis.contour`).
"""

from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np
import scipy.sparse as sp

from . import sparse_det
from .linear import DelayedLinearization
from .retarded import _acyclic, _expand

__all__ = ["re_bound"]


# ---------------------------------------------------------------------------
# the reduced form, a-priori bounds
# ---------------------------------------------------------------------------

def re_bound(dl: DelayedLinearization) -> float:
    """An upper bound on Re λ of every root of the delay system.

    With the algebraic variables eliminated, a root satisfies
    λx = A0 x + F d, d = E(λ)(Ex x + Ed d), ‖E(λ)‖ ≤ q = e^{−σ τ_min} when
    Re λ ≥ σ ≥ 0. Take σ = max(0, ln(2‖Ed‖)/τ_min), so that q‖Ed‖ ≤ 1/2; then
    ‖d‖ ≤ 2q‖Ex‖‖x‖ and |λ| ≤ R = ‖A0‖ + 2q‖F‖‖Ex‖ (2-norms). Every root
    has Re λ < σ or |λ| ≤ R, so Re λ ≤ max(σ, R). For a retarded ODE system
    (Ed = 0) this is ‖J0‖ + Σ‖J_k‖-like; a neutral part (Ed ≠ 0, the
    difference equation d = E Ed d) only moves σ.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x")
    >>> m.ode(x, -x + 0.5 * m.delay(x, 1.0, name="d"))
    >>> round(re_bound(ls.delayed_linearization(m)), 12)
    1.5
    """
    A0, Fd, Ex, Ed = dl.reduced()
    if not dl.system.nd:
        Fd, Ex, Ed = np.zeros((A0.shape[0], 0)), np.zeros((0, A0.shape[0])), np.zeros((0, 0))
    taus = np.asarray(dl.taus, dtype=float)
    best = _norm_bound(A0, Fd, Ex, Ed, taus)
    if A0.size:
        # the bound holds in any coordinates: also try diagonally balanced ones
        # (x = Tx y, d = Td e), which turn e.g. [[0, 1], [-ω², 0]] into norm ω
        from scipy.linalg import matrix_balance
        nx = A0.shape[0]
        big = np.block([[A0, Fd], [Ex, Ed]])
        _, (scale, _perm) = matrix_balance(big, permute=False, separate=True)
        t = np.asarray(scale, dtype=float)
        tx, td = t[:nx], t[nx:]
        best = min(best, _norm_bound(A0 * tx[None, :] / tx[:, None], Fd * td[None, :] / tx[:, None],
                                     Ex * tx[None, :] / td[:, None], Ed * td[None, :] / td[:, None], taus))
    return float(best)


def _norm_bound(A0, Fd, Ex, Ed, taus) -> float:
    nA = float(np.linalg.norm(A0, 2)) if A0.size else 0.0
    if not Ed.shape[0]:
        return nA
    nF = np.linalg.norm(Fd, 2) if Fd.size else 0.0
    nEx = np.linalg.norm(Ex, 2) if Ex.size else 0.0
    nEd = np.linalg.norm(Ed, 2) if Ed.size else 0.0
    tmin = float(np.min(taus))
    sigma = max(0.0, math.log(2.0 * nEd) / tmin) if nEd > 0 else 0.0
    q = math.exp(-sigma * tmin)             # ‖E(λ)‖ ≤ q for Re λ ≥ σ, and q‖Ed‖ ≤ 1/2
    return max(sigma, nA + nF * q * nEx / (1.0 - q * nEd))


# ---------------------------------------------------------------------------
# the reduced characteristic function: what is counted and refined
# ---------------------------------------------------------------------------

class _Det:
    """det of the reduced characteristic matrix, evaluated so that it
    survives the whole complex plane (batched over λ).

    With the algebraic variables eliminated (index 1, a constant Schur
    complement), the roots are the zeros of

        Δ(λ) = det [[λI − A0, −F], [−E(λ)Ex, I − E(λ)Ed]]
             = det(λI − A0) · det(I − E(λ)(Ed + Ex (λI − A0)^{−1} F)),

    E(λ) = diag(e^{−λτ_k}); for a retarded system (no cycle of delayed
    algebraic variables: Ed acyclic) also Δ(λ) = det(λI − A0 − Σ_p e^{−λθ_p} A_p),
    θ_p the delays and the sums of chained delays. Two evaluations, chosen per
    point, both equal to Δ up to a positive factor (so the phase is Δ's):

    * **delay form** (the second line): n_x·n_d² per point from one
      eigen-decomposition A0 = VΛV^{−1}, rows of I − E(...) scaled by
      min(1, e^{Re λ τ_k}). Used where it is accurate: one delay, or every
      scaled factor min(1, e^{Re λ τ_k}) above 10^{−10/(n_d−1)} (far in the
      left half-plane several delays behind one variable make it cancel).
    * **state form**: the n_x×n_x matrix λI − A0 − Σ_p e^{−λθ_p} A_p, row i
      scaled by e^{−max(0, −Re λ)·T_i} (T_i the longest θ in that row), so no
      term overflows and e^{−λθ} terms are never cancelled against each other
      in a factorisation; for a neutral system the (x, d) matrix above with
      scaled delay rows.

    For more than :data:`lpre_sym.analysis.sparse_det.SPARSE_MIN` unknowns
    the constructor returns a :class:`lpre_sym.analysis.sparse_det._SparseDet`
    (``eig=False``: no eigen-decomposition, the state form only — the sparse
    path's fallback).
    """

    def __new__(cls, dl: Optional[DelayedLinearization] = None, eig: bool = True):
        # large systems: the sparse LU path (same face), see lpre_sym.analysis.sparse_det
        if cls is _Det and dl is not None:
            s = dl.system
            if s.nx + s.nz + s.nd > sparse_det.SPARSE_MIN:
                return sparse_det._SparseDet(dl, dense=_dense_state_form)
        return super().__new__(cls)

    def __init__(self, dl: DelayedLinearization, eig: bool = True):
        s = dl.system
        self.name = s.name
        A0, F, Ex, Ed = dl.reduced()
        nx, nd = s.nx, s.nd
        if not nd:
            F, Ex, Ed = np.zeros((nx, 0)), np.zeros((0, nx)), np.zeros((0, 0))
        self.taus = np.asarray(dl.taus, dtype=float) if nd else np.zeros(0)
        if Ed.size:
            Ed = np.where(np.abs(Ed) <= 1e-14 * max(1.0, float(np.max(np.abs(Ed)))), 0.0, Ed)
        self.A0, self.F, self.Ex, self.Ed = A0, F, Ex, Ed
        self.nx, self.nd = nx, nd
        self.neutral = not _acyclic(Ed != 0)
        self.terms = None if self.neutral else _expand(F, Ex, Ed, self.taus)
        if self.terms is not None:
            th, Ap = self.terms
            reach = np.zeros(nx)
            for t, A in zip(th, Ap):
                reach = np.where(np.any(A != 0, axis=1), np.maximum(reach, t), reach)
            self.reach = reach
        self.b_ok, self.v_cond = bool(eig), 1.0
        if nx and eig:
            lamA, V = np.linalg.eig(A0)
            import scipy.linalg as sla
            from scipy.linalg.lapack import zgecon
            V = V.astype(complex)
            lu, piv = sla.lu_factor(V, check_finite=False)
            rcond, _ = zgecon(lu, float(np.linalg.norm(V, 1)), norm="1")
            cond = 1.0 / rcond if rcond > 0 else np.inf          # LAPACK's 1-norm condition estimate
            self.b_ok = bool(np.isfinite(cond) and cond < 1e8)
            self.v_cond = float(cond)
            self.lamA = lamA
            if self.b_ok:
                self.P, self.Q = Ex @ V, sla.lu_solve((lu, piv), F.astype(complex), check_finite=False)
        else:
            self.lamA, self.P, self.Q = np.zeros(0, complex), np.zeros((nd, 0)), np.zeros((0, nd))
            self.b_ok = self.b_ok and not nx
        self.s_th = 10.0 ** (-10.0 / (nd - 1)) if nd > 1 else 0.0
        # the delay form's rounding grows with cond(V): then polish roots in the state form
        self.polish = self.b_ok and self.v_cond > 1e4
        self.n = nx + (nd if self.neutral or self.terms is None else 0)

    # -- which form where ------------------------------------------------------
    def _use_b(self, lam):
        if not self.b_ok:
            return np.zeros(lam.size, bool)
        ok = np.ones(lam.size, bool)
        if self.lamA.size:
            # at an eigenvalue of A0 the delay form is 0·∞: the state form there
            gap = np.min(np.abs(lam[:, None] - self.lamA[None, :]), axis=1)
            ok &= gap > 1e-6 * np.maximum(1.0, np.abs(lam))
        if self.nd > 1:
            smin = np.exp(np.min(np.minimum(0.0, lam.real[:, None] * self.taus[None, :]), axis=1))
            ok &= smin >= self.s_th
        return ok

    def _factors(self, lam):
        x = -lam[:, None] * self.taus[None, :]
        s = np.exp(np.minimum(0.0, -x.real))                 # min(1, e^{Re λ τ})
        ex = np.exp(np.minimum(x.real, 0.0) + 1j * x.imag)   # s · e^{−λτ}
        return s, ex

    # -- the delay form ----------------------------------------------------------
    def _b(self, lam, derivative):
        d = lam[:, None] - self.lamA[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = 1.0 / d
            logabs = np.sum(np.log(np.abs(d)), axis=1)
        phase = np.sum(np.angle(d), axis=1)
        dlog = np.sum(r, axis=1) if derivative else None
        if self.nd:
            s, ex = self._factors(lam)
            K = self.Ed[None] + np.einsum("ki,ni,ij->nkj", self.P, r, self.Q)
            G = s[:, :, None] * np.eye(self.nd)[None] - ex[:, :, None] * K
            sg, la = np.linalg.slogdet(G)
            # log s = min(0, Re λ τ) exactly: s itself underflows to 0 far in the left half-plane
            logabs = logabs + la - np.sum(np.minimum(0.0, lam.real[:, None] * self.taus[None, :]), axis=1)
            phase = phase + np.angle(sg)
            if derivative:
                dG = (self.taus[None, :] * ex)[:, :, None] * K \
                    + ex[:, :, None] * np.einsum("ki,ni,ij->nkj", self.P, r * r, self.Q)
                dlog = dlog + _trace_solve(G, dG)
        return np.exp(1j * phase), logabs, dlog

    # -- the state form ------------------------------------------------------------
    def _a_matrix(self, lam, derivative, magnitude=False):
        nx, nd = self.nx, self.nd
        ab = np.abs if magnitude else (lambda v: v)
        sg = 1.0 if magnitude else -1.0          # the magnitude matrix adds what M subtracts
        N = lam.size
        idx = np.arange(nx)
        if self.terms is not None:
            th, Ap = self.terms
            # log-domain equilibration: E_ij estimates log|M_ij| term by term (never
            # overflowing), row and column factors r_i, c_j with E_ij − r_i − c_j ≤ 0
            # are taken out before any exponential is formed
            poly = -self.A0[None].astype(complex).repeat(N, axis=0)
            poly[:, idx, idx] += lam[:, None]
            with np.errstate(divide="ignore"):
                E = np.log(np.abs(poly))
                logAp = np.log(np.abs(Ap))
            lr = -lam.real[:, None] * th[None, :]                      # log|e^{−λθ_p}|  (N, P)
            for p in range(th.size):
                E = np.maximum(E, lr[:, p, None, None] + logAp[p][None])
            E[~np.isfinite(E)] = -np.inf
            r = np.max(E, axis=2)
            r[~np.isfinite(r)] = 0.0
            c = np.max(E - r[:, :, None], axis=1)
            c[~np.isfinite(c)] = 0.0
            rc = -(r[:, :, None] + c[:, None, :])                      # log factor of entry (i, j)
            f = np.exp(rc)
            M = (ab(poly) * f if magnitude else poly * f).astype(complex)
            dM = None
            if derivative:
                dM = np.zeros((N, nx, nx), complex)
                dM[:, idx, idx] = f[:, idx, idx]
            for p in range(th.size):
                xz = -lam[:, None, None] * th[p] + rc                 # |e^{xz} A_p| ≤ 1 entrywise
                ez = np.exp(np.minimum(xz.real, 700.0) + 1j * xz.imag)  # clipped only where A_p = 0
                M += sg * ab(ez) * ab(Ap[p])[None]
                if derivative:
                    dM += th[p] * ez * Ap[p][None]
            return M, dM, np.sum(r, axis=1) + np.sum(c, axis=1)
        # neutral (or too many chained delays): the (x, d) matrix with scaled delay rows
        n = nx + nd
        M = np.zeros((N, n, n), complex)
        M[:, :nx, :nx] = sg * ab(self.A0)
        M[:, idx, idx] += ab(lam[:, None])
        M[:, :nx, nx:] = sg * ab(self.F)
        s, ex = self._factors(lam)
        M[:, nx:, :nx] = sg * ab(ex[:, :, None] * self.Ex[None])
        M[:, nx:, nx:] = s[:, :, None] * np.eye(nd)[None] + sg * ab(ex[:, :, None] * self.Ed[None])
        dM = None
        if derivative:
            dM = np.zeros((N, n, n), complex)
            dM[:, idx, idx] = 1.0
            te = (self.taus[None, :] * ex)[:, :, None]
            dM[:, nx:, :nx] = te * self.Ex[None]
            dM[:, nx:, nx:] = te * self.Ed[None]
        return M, dM, -np.sum(np.log(s), axis=1)

    def _a(self, lam, derivative):
        M, dM, logf = self._a_matrix(lam, derivative)
        if M.shape[1] == 0:
            return np.ones(lam.size, complex), np.zeros(lam.size), (np.zeros(lam.size, complex)
                                                                     if derivative else None)
        # equilibrate (positive factors: the phase and tr(M⁻¹M′) are unchanged)
        for _ in range(1 if M.shape[1] <= 8 else 2):
            rs = np.max(np.abs(M.real) + np.abs(M.imag), axis=2, keepdims=True)
            rs[rs == 0] = 1.0
            M /= rs
            cs = np.max(np.abs(M.real) + np.abs(M.imag), axis=1, keepdims=True)
            cs[cs == 0] = 1.0
            M /= cs
            logf = logf + np.sum(np.log(rs[:, :, 0]), axis=1) + np.sum(np.log(cs[:, 0, :]), axis=1)
            if derivative:
                dM /= rs
                dM /= cs
        sg, la = np.linalg.slogdet(M)
        return sg, la + logf, (_trace_solve(M, dM) if derivative else None)

    # -- batched public face -------------------------------------------------------
    def _eval(self, lam, derivative, form=None):
        lam = np.asarray(lam, dtype=complex).ravel()
        sign = np.full(lam.size, np.nan, complex)
        logabs = np.full(lam.size, np.nan)
        dlog = np.full(lam.size, np.nan, complex)
        fin = np.isfinite(lam)
        useb = self._use_b(lam) if form is None else np.full(lam.size, form == "B" and self.b_ok)
        useb &= fin
        chunk = max(1, int(2e6 // max(1, self.n * self.n + self.nx * max(1, self.nd) ** 2)))
        for which, fn in ((useb, self._b), (~useb & fin, self._a)):
            ids = np.flatnonzero(which)
            for i in range(0, ids.size, chunk):
                j = ids[i:i + chunk]
                sg, la, dl_ = fn(lam[j], derivative)
                sign[j], logabs[j] = sg, la
                if derivative:
                    dlog[j] = dl_
        return sign, logabs, dlog

    def residuals(self, roots):
        """σ_min of the state-form matrix at each root relative to the size of
        its terms (σ_max of the matrix of |λ| + |A0| + Σ|e^{−λθ_p} A_p|)."""
        roots = np.asarray(roots, dtype=complex).ravel()
        if roots.size == 0 or self.n == 0:
            return np.zeros(roots.size)
        M, _, _ = self._a_matrix(roots, False)
        T = self._a_matrix(roots, False, magnitude=True)[0]
        for _ in range(2):
            rs = np.max(T, axis=2, keepdims=True)
            rs[rs == 0] = 1.0
            M /= rs
            T /= rs
            cs = np.max(T, axis=1, keepdims=True)
            cs[cs == 0] = 1.0
            M /= cs
            T /= cs
        if M.shape[1] <= 60:
            smin, smax = np.linalg.svd(M, compute_uv=False)[:, -1], np.linalg.svd(T, compute_uv=False)[:, 0]
            # every term zero at the root (e.g. λ = 0 of a state no equation depends on): an exact root
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(smax == 0, np.where(smin == 0, 0.0, np.inf), smin / smax)
        # large: σ_min by inverse iteration, σ_max(T) by power iteration
        import scipy.linalg as sla
        out = np.empty(roots.size)
        for i in range(roots.size):
            lu = sla.lu_factor(M[i])
            v = np.ones(M.shape[1], complex)
            for _ in range(8):
                v = sla.lu_solve(lu, sla.lu_solve(lu, v, trans=2))
                v /= np.linalg.norm(v)
            smin = np.linalg.norm(M[i] @ v)
            u = np.ones(M.shape[1])
            for _ in range(30):
                u = T[i].real.T @ (T[i].real @ u)
                u /= np.linalg.norm(u)
            out[i] = smin / np.linalg.norm(T[i].real @ u)
        return out

    def slogdet(self, lam):
        """Phase factor and log|Δ| (up to a constant), batched."""
        sign, logabs, _ = self._eval(lam, False)
        return sign, logabs

    def dlog(self, lam, form=None):
        """d/dλ log Δ(λ), batched (inf where Δ vanishes exactly)."""
        return self._eval(lam, True, form)[2]


def _trace_solve(M, dM):
    """tr(M⁻¹ dM) per batch entry; inf where M is exactly singular."""
    try:
        return np.trace(np.linalg.solve(M, dM), axis1=1, axis2=2)
    except np.linalg.LinAlgError:
        out = np.empty(M.shape[0], complex)
        for j in range(M.shape[0]):
            try:
                out[j] = np.trace(np.linalg.solve(M[j], dM[j]))
            except np.linalg.LinAlgError:
                out[j] = np.inf
        return out


def _spectral_radius(P: Any) -> float:
    """An upper bound on ρ of a nonnegative matrix (so the bounds built on it hold).

    Small matrices: the eigenvalues, rounded up. Large ones: the
    Collatz–Wielandt bound ρ(P) ≤ max_i (Pv)_i / v_i, valid for every
    positive v, with v from power iteration on P + αI (aperiodic; its Perron
    root is ρ(P) + α).
    """
    n = P.shape[0]
    if n == 0:
        return 0.0
    if n <= 60:
        if sp.issparse(P):
            P = P.toarray()
        rho = float(np.max(np.abs(np.linalg.eigvals(P))))
        return rho + 1e-10 * float(np.max(np.sum(P, axis=1))) + 1e-300
    if sp.issparse(P):
        P = P.tocsr()
    alpha = float(np.mean(np.asarray(P.sum(axis=1)).ravel())) + 1e-300
    v = np.ones(n)
    best = np.inf
    for it in range(300):
        w = P @ v
        if it % 10 == 9 or it == 299:
            best = min(best, float(np.max(w / v)))
        w += alpha * v
        v = w / np.max(w) + 1e-12
    return best * (1 + 1e-12) + 1e-300


def _dense_state_form(dl: DelayedLinearization) -> _Det:
    """A dense :class:`_Det` without the eigen-decomposition (its state form only): the fallback of the
    sparse path where the scaled augmented matrix is not accurate."""
    d = object.__new__(_Det)
    _Det.__init__(d, dl, eig=False)
    return d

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
*validates* its counts (:func:`_validated_phase`): on each segment of the
sampled path, with midpoint m, half-length r and constant positive diagonal
scalings D1, D2 of the (x, d) characteristic matrix N(λ) (det N = Δ), an
a-priori bound Lr ≥ ‖D1(N(λ) − N(m))D2‖₂ for |λ − m| ≤ r and
q = Lr/σ_min(D1N(m)D2) ≤ 1/2 prove N nonsingular on the segment, and bound
its phase change (Σ Arg(1 + x_j), |x_j| ≤ q the eigenvalues of
(D1N(m)D2)⁻¹D1(N(λ) − N(m))D2), so the phase change is exact; a segment
that fails is cut. The derivation and the rounding margin are in
:mod:`lpre_sym.analysis.certificate`.

Δ is the determinant of the *reduced* characteristic matrix (algebraic
variables eliminated by the constant index-1 Schur complement), evaluated by
:class:`_Det` in one of two forms chosen per point so that neither overflow
nor cancellation can corrupt its phase: the delay form det(λI − A0)·
det(I − E(λ)(Ed + Ex(λI − A0)⁻¹F)) through one eigen-decomposition of A0
(O(n_x n_d²) per point), and the state form det(λI − A0 − Σ_p e^{−λθ_p}A_p)
with rows scaled by e^{−max(0, −Re λ)·T_i} — the one that stays exact far in
the left half-plane, where several delays behind one variable make the
augmented matrix cancel to e^{−700} of its entries.

The default window follows the band: ``re_min = −10·f_max`` holds every mode
in 0..f_max with a logarithmic decrement up to 10, and the window searched
is returned in ``info["window"]``. For the verdict on the whole half-plane
see :func:`lpre_sym.stability`.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from ..core import validate
from ..core.validate import check_int, check_real, size_text
from ..delays.approximants import approximant
from ..errors import SpecError, SpectrumError
from .linear import DelayedLinearization, delayed_linearization

__all__ = ["exact_spectrum", "characteristic_function", "re_bound"]

_LINK = 6          # Padé degree of one seed link
_RHO = 3.0         # largest |λτ/k| a seed link has to cover
_PHASE_STEP = np.pi / 4
_SEED_BUDGET = 240  # most approximant states in the seed eigenproblem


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
    >>> round(re_bound(delayed_linearization(m)), 12)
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
    nA = np.linalg.norm(A0, 2) if A0.size else 0.0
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

def _acyclic(pattern: np.ndarray) -> bool:
    """True when the directed graph of a boolean square matrix has no cycle
    (the matrix is nilpotent for any values on its pattern)."""
    n = pattern.shape[0]
    if n == 0 or not pattern.any():
        return True
    p = pattern.astype(np.int64)
    q = p.copy()
    for _ in range(n):
        q = np.minimum(q @ p, 1)
        if not q.any():
            return True
    return False


def _expand(F, Ex, Ed, taus, max_terms=64):
    """The retarded form Σ_p e^{−λθ_p} A_p of F (I − E Ed)^{−1} E Ex for an
    acyclic Ed: the finite sum over chains of delays (a delay of a delay ...),
    terms of equal total delay θ merged. None when there are too many."""
    nd = taus.size
    terms = {}
    frontier = []
    for k in range(nd):
        G = np.zeros((nd, nd))
        G[k, k] = 1.0
        frontier.append((float(taus[k]), G))
    for _ in range(nd + 1):
        nxt = []
        for th, G in frontier:
            key = round(th, 12)
            terms[key] = terms.get(key, 0.0) + G
            if len(terms) > max_terms:
                return None
            H = Ed @ G                       # one more delay in front of the chain
            for k in np.flatnonzero(np.any(H != 0, axis=1)):
                Gk = np.zeros((nd, nd))
                Gk[k] = H[k]
                nxt.append((th + float(taus[k]), Gk))
        if not nxt:
            break
        frontier = nxt
    thetas, mats = [], []
    for th in sorted(terms):
        A = F @ terms[th] @ Ex
        if np.any(A != 0):
            thetas.append(th)
            mats.append(A)
    nx = F.shape[0]
    return np.array(thetas, dtype=float), (np.array(mats) if mats else np.zeros((0, nx, nx)))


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
    """

    def __init__(self, dl: DelayedLinearization):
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
        self.b_ok, self.v_cond = True, 1.0
        if nx:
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
            return np.linalg.svd(M, compute_uv=False)[:, -1] / np.linalg.svd(T, compute_uv=False)[:, 0]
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


def _spectral_radius(P: np.ndarray) -> float:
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
        rho = float(np.max(np.abs(np.linalg.eigvals(P))))
        return rho + 1e-10 * float(np.max(np.sum(P, axis=1))) + 1e-300
    alpha = float(np.mean(np.sum(P, axis=1))) + 1e-300
    v = np.ones(n)
    best = np.inf
    for it in range(300):
        w = P @ v
        if it % 10 == 9 or it == 299:
            best = min(best, float(np.max(w / v)))
        w += alpha * v
        v = w / np.max(w) + 1e-12
    return best * (1 + 1e-12) + 1e-300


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
    if cm.terms is not None:
        th, Ap = cm.terms
        S = np.einsum("p,pij->ij", np.exp(mu * th), np.abs(Ap)) if th.size else np.zeros((nx, nx))
    else:
        QE = Q[:, None] * np.abs(cm.Ed)
        rho_n = _spectral_radius(QE)
        if rho_n >= 1.0:
            return dict(ok=False, rho_neutral=rho_n)
        N = np.maximum(np.linalg.solve(np.eye(nd) - QE, np.diag(Q)), 0.0)   # Σ (Q|Ed|)^j Q ≥ 0
        S = np.abs(cm.F) @ N @ np.abs(cm.Ex)
    if nd and not cm.neutral:
        rho_n = 0.0
    A = cm.A0
    R0 = _spectral_radius(np.abs(A) + S)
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
        R = R0 if c == 0.0 else _spectral_radius(np.abs(A - c * np.eye(nx)) + S)
        r = rect(c, R)
        if r is None:
            return dict(ok=True, empty=True, rho_neutral=rho_n, c=c, R=R, re_lo=re_lo, re_hi=c + R, w=0.0,
                        bound=0.0, eps=eps)
        cost = (r[0] - re_lo) + 2 * r[1]
        if best is None or cost < best[0]:
            best = (cost, c, R, r)
    _, c, R, (re_hi, w) = best
    return dict(ok=True, empty=False, rho_neutral=rho_n, c=c, R=R, re_lo=re_lo, re_hi=re_hi, w=w,
                bound=math.hypot(max(abs(re_lo), abs(re_hi)), w), eps=eps)


def _seeds(dl: DelayedLinearization, cm: "_Det", box) -> np.ndarray:
    """Newton starts for the box (re_lo, re_hi, ω).

    Small systems: the eigenvalues of the Padé-chain approximation
    (:func:`_seed_eigenvalues`). Large ones (n_x > 40, where that eigenproblem
    would cost several eigen-analyses of the model) whose delay form is
    available (each evaluation O(n_x n_d²)): the eigenvalues of A0 near the
    box and a grid over it; the count finds what they miss.
    """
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


def _seed_eigenvalues(dl: DelayedLinearization, zmax: np.ndarray, rho: float) -> np.ndarray:
    """Eigenvalues of the linear system with delay k replaced by a chain of
    Padé links, ceil(zmax_k/rho) of them (block-sparse descriptor form)."""
    import scipy.linalg as sla

    s, B = dl.system, dl.blocks
    nx, nz, nd = s.nx, s.nz, s.nd
    links = np.maximum(1, np.ceil(np.asarray(zmax, dtype=float) / rho)).astype(int)
    if links.size and links.sum() * _LINK > _SEED_BUDGET:
        # too large a box for one eigenproblem: cover what fits, the count finds the rest
        links = np.maximum(1, np.floor(links * (_SEED_BUDGET / _LINK) / links.sum())).astype(int)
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
    for _ in range(40):
        with np.errstate(divide="ignore", invalid="ignore"):
            step = (1.0 / cm.dlog(r.astype(complex))).real     # real on the real axis, up to rounding
        step[~np.isfinite(step)] = 0.0
        r = r - np.where(ok, 0.0, step)
        ok |= np.abs(step) <= tol * np.maximum(1.0, np.abs(r))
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
# the validated count: a proof per contour segment
# ---------------------------------------------------------------------------

_VALIDATE_MAX_N = 60    # n_x + n_d above which counts are not validated (an SVD per segment, O(n³))
_Q_MAX = 0.5            # a segment is verified when ‖X‖₂ ≤ q ≤ 1/2 on it
_ROUND_C = 16.0         # rounding margin: σ_min is lowered by _ROUND_C·n·ε·σ_max
_EPS = float(np.finfo(float).eps)


def _validatable(cm) -> bool:
    """Whether counts on ``cm`` are validated (n_x + n_d ≤ _VALIDATE_MAX_N)."""
    return cm.nx + cm.nd <= _VALIDATE_MAX_N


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


# ---------------------------------------------------------------------------
# public functions
# ---------------------------------------------------------------------------

_POINTS_PER_ROOT = 16   # contour points the phase of Δ needs per root it winds around (at least)


def _check_box_budget(dl, who, w, re_lo, max_points, hint):
    """Refuse, before any evaluation, a box whose roots cannot be counted within ``max_points``.

    A retarded chain of delay τ has one root per 2π/τ of Im λ, so the box
    |Im λ| ≤ w holds about ``w Στ / π`` chain roots; the argument principle
    needs several contour points per root. The dense matrices of the search
    are sized against :func:`lpre_sym.core.validate.memory_budget` as well.
    """
    name = dl.system.name
    if not (math.isfinite(w) and math.isfinite(re_lo) and math.isfinite(math.hypot(w, re_lo))):
        raise SpecError(f"{who} of model {name!r}: the box |Im λ| ≤ {w:g} rad/s, Re λ ≥ {re_lo:g} s^-1 "
                        "is not finite in floating point: give a finite f_max and re_min of at most about 1e300")

    sy = dl.system
    # the dense arrays of the search: eig of A0 with its eigenvectors and their LU (complex), and the
    # seed eigenproblem with its approximant states (real, with a copy)
    nbytes = 16.0 * 4 * sy.nx ** 2 + 8.0 * 3 * (sy.nx + sy.nz + sy.nd + _SEED_BUDGET * (sy.nd > 0)) ** 2
    budget = validate.memory_budget()
    if nbytes > budget:
        raise SpecError(f"{who} of model {name!r}: {sy.nx} states, {sy.nz} algebraic variables and {sy.nd} "
                        f"delays need dense matrices of about {size_text(nbytes)}, more than the "
                        f"{size_text(budget)} available: reduce the model (fewer states or delays)")
    tau_sum = float(np.sum(dl.taus)) if sy.nd else 0.0
    roots = w * tau_sum / math.pi
    need = _POINTS_PER_ROOT * roots
    if need > max_points:
        raise SpecError(f"{who} of model {name!r}: the box |Im λ| ≤ {w:.4g} rad/s ({w / (2 * math.pi):.4g} Hz) "
                        f"with delays summing to {tau_sum:.4g} s holds about {roots:.3g} roots, whose count needs "
                        f"about {need:.3g} contour points, more than max_points = {max_points}: {hint}")


def _check_float(value, name, *, allow_none=False):
    return check_real(value, name, allow_none=allow_none)


def exact_spectrum(model, f_max: float = 50.0, op=None, *, re_min: Optional[float] = None,
                   re_max: Optional[float] = None, tol: float = 1e-12, seeds=None,
                   return_info: bool = False, max_points: int = 200_000, validate: bool = False):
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
        Upper frequency in Hz (> 0).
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
        Newton stops at a relative step ``|Δλ| ≤ tol·max(1, |λ|)``.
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
        Budget of contour points per count.
    validate : bool
        Validate each count segment by segment (models of up to 60 unknowns
        n_x + n_d; ``info["validated"]`` says whether it was done, and
        ``info["segments"]`` on how many segments). Slower (``python -m benchmarks
        spectrum`` prints the ratio on the bundled LPRE model); a count that cannot be validated raises
        :class:`SpectrumError` as a failed count does.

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
    SpecError
        For a bad ``f_max``, ``re_min`` (it must be negative), ``re_max``
        (it must exceed ``re_min``) or ``tol``; before any evaluation, for a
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
    f_max = _check_float(f_max, "f_max")
    if f_max <= 0:
        raise SpecError(f"`f_max` must be a positive frequency in Hz, got {f_max!r}")
    re_min = -10.0 * f_max if re_min is None else _check_float(re_min, "re_min")
    if re_min >= 0:
        raise SpecError(f"`re_min` must be negative (the left edge of the window, s^-1), got {re_min!r}; "
                        "the roots with Re λ >= 0 are all found by the default window — for a verdict on the "
                        "whole half-plane use ls.stability(model)")
    re_max = _check_float(re_max, "re_max", allow_none=True)
    if re_max is not None and re_max <= re_min:
        raise SpecError(f"`re_max` ({re_max}) must be larger than `re_min` ({re_min})")
    tol = _check_float(tol, "tol")
    if not (0 < tol < 1e-3):
        raise SpecError(f"`tol` must be in (0, 1e-3), got {tol!r}")
    max_points = check_int(max_points, "max_points", "exact_spectrum", minimum=1000)
    if not isinstance(validate, (bool, np.bool_)):
        raise SpecError(f"exact_spectrum: `validate` must be True or False, got {validate!r}")
    if seeds is not None:
        try:
            seeds = np.asarray(seeds, dtype=complex).ravel()
        except (TypeError, ValueError):
            raise SpecError("`seeds` must be an array of complex numbers") from None
        if not np.all(np.isfinite(seeds)):
            raise SpecError("`seeds` must be finite")

    dl = model if isinstance(model, DelayedLinearization) else delayed_linearization(model, op)
    w_max = 2 * np.pi * f_max
    _check_box_budget(dl, "exact_spectrum", w_max, re_min, max_points,
                      "lower f_max, or raise max_points")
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
    cm = _Det(dl)
    gz = dl.blocks["gz"]
    const = float(np.linalg.det(-gz)) if dl.system.nz else 1.0     # det M = det(−g_z)·Δ

    def det(lam):
        lam_arr = np.asarray(lam, dtype=complex)
        sign, logabs = cm.slogdet(lam_arr)
        val = const * sign * np.exp(logabs)
        return val.reshape(lam_arr.shape) if lam_arr.ndim else complex(val[0])

    det.linearization = dl
    return det

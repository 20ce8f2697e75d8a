"""Spectra of large sparse state matrices: the sparse index-1 elimination, proven spectral bounds, band eigenvalues.

* :func:`eliminate_sparse` — ``P − Q S⁻¹ R`` kept sparse: one sparse LU of S
  (``scipy.sparse.linalg.splu``), the columns of R grouped so that one solve
  serves every column of a group whose rows touch disjoint diagonal blocks of
  S (the grouping of sparse-Jacobian compression): as many solves as the
  most columns meeting one block of S, not one per column.
* :func:`spectral_bounds` — :class:`SpectralBounds`: Gershgorin discs of a
  diagonally balanced similar matrix (a PROVEN enclosure: every eigenvalue
  lies in the union of the discs, so the largest |centre| + radius bounds the
  spectral radius and the largest Re centre + radius the spectral abscissa),
  and the few largest-magnitude eigenvalues from a fixed number of Arnoldi
  iterations as ESTIMATES (Ritz values with their residuals; an Arnoldi
  value is never a bound: the safe step advice takes the Ritz values'
  directions and the proven radius, :meth:`SpectralBounds.representatives`).
* :func:`band_eigenvalues` — every eigenvalue of a rectangle of the complex
  plane by sparse shift-invert Arnoldi (``splu`` of A − σI, ARPACK on its
  inverse): a shift at the centre of a rectangle finds the k eigenvalues
  nearest it, so every eigenvalue closer than the farthest of them; a
  rectangle inside that disc is done, others are split (quadtree); each
  eigenvalue is kept by the one leaf rectangle that contains it (half-open
  edges), and recomputed by its Rayleigh quotient. All of it on the balanced
  D⁻¹AD of :func:`spectral_bounds` (the same eigenvalues, less non-normal). A rectangle within
  the eigenvalue-free radius 1/‖(A − σI)⁻¹‖₂ of its centre (the norm from
  ``onenormest`` estimates with a safety factor: the one estimated step) is
  empty without an Arnoldi run: the far side of a loose abscissa bound costs
  a few LUs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, List, Optional, Set, Tuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

__all__ = ["eliminate_sparse", "spectral_bounds", "SpectralBounds", "band_eigenvalues", "BAND_K"]

#: Eigenvalues per shift of :func:`band_eigenvalues`.
BAND_K = 24

_MAX_GROUPS = 256   # column groups of eliminate_sparse before it solves column by column
_TOL = 1e-12       # ARPACK tolerance of the shift-invert solves (then a Rayleigh quotient from A)
_MAXITER = 100     # ARPACK restarts of one shift before it counts as failed (the rectangle is then split)
_MAX_FAILED = 64   # failed shifts before band_eigenvalues gives up (RuntimeError)
_NORM_SAFETY = 3.0  # factor on the onenormest estimates of _free_radius


def _column_groups(S, R) -> Tuple[List[List[int]], np.ndarray]:
    """Groups of the columns of R such that within a group no two columns have nonzeros in rows of the same
    connected block of S (so one solve of S with their sum separates them)."""
    pattern = (abs(S) + abs(S).T).tocsr()
    _, comp = connected_components(pattern, directed=False)
    Rc = sp.csc_matrix(R)
    nonempty = [j for j in range(Rc.shape[1]) if Rc.indptr[j + 1] > Rc.indptr[j]]
    groups: List[List[int]] = []
    used: List[Set[int]] = []   # used[g]: the set of blocks group g already touches
    for j in nonempty:
        blocks = set(comp[Rc.indices[Rc.indptr[j]:Rc.indptr[j + 1]]].tolist())
        for g, u in enumerate(used):
            if not (u & blocks):
                groups[g].append(j)
                u |= blocks
                break
        else:
            if len(groups) >= _MAX_GROUPS:      # S couples too much: one solve per column
                return [[j] for j in nonempty], comp
            groups.append([j])
            used.append(blocks)
    return groups, comp


def eliminate_sparse(P, Q, R, S):
    """``P − Q S⁻¹ R`` as a scipy CSR matrix (the index-1 elimination kept sparse).

    Parameters
    ----------
    P, Q, R, S : scipy.sparse matrices
        Blocks (n×m, n×k, k×m, k×k); S must be nonsingular (check it first,
        e.g. with :func:`lpre_sym.core.linalg.index1_condition`).

    Returns
    -------
    scipy.sparse.csr_matrix

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> P, Q, R, S = (sp.csc_matrix(np.array(a, float)) for a in ([[1, 2], [3, 4]], [[1], [0]], [[0, 1]], [[2]]))
    >>> eliminate_sparse(P, Q, R, S).toarray().tolist()
    [[1.0, 1.5], [3.0, 4.0]]
    """
    P = sp.csr_matrix(P)
    if S.shape[0] == 0 or R.shape[1] == 0 or Q.shape[1] == 0:
        return P
    S = sp.csc_matrix(S)
    lu = spla.splu(S)
    groups, comp = _column_groups(S, R)
    Rc = sp.csc_matrix(R)
    nz, m = S.shape[0], R.shape[1]
    rows_out, cols_out, vals_out = [], [], []
    for start in range(0, len(groups), 64):         # 64 groups' right-hand sides per solve
        chunk = groups[start:start + 64]
        rhs = np.zeros((nz, len(chunk)))
        owner = np.full((nz, len(chunk)), -1)
        for c, g in enumerate(chunk):
            sub = Rc[:, g]
            coo = sub.tocoo()
            np.add.at(rhs[:, c], coo.row, coo.data)
            if len(g) == 1:
                owner[:, c] = g[0]
                continue
            col_of_block = {}
            for jj, j in enumerate(g):
                rr = sub.indices[sub.indptr[jj]:sub.indptr[jj + 1]]
                for b in set(comp[rr].tolist()):
                    col_of_block[b] = j
            lookup = np.array([col_of_block.get(b, -1) for b in range(comp.max() + 1)])
            owner[:, c] = lookup[comp]
        X = lu.solve(rhs)
        X = X.reshape(nz, len(chunk))
        r, c = np.nonzero((X != 0) & (owner >= 0))
        rows_out.append(r)
        cols_out.append(owner[r, c])
        vals_out.append(X[r, c])
    K = sp.csr_matrix((np.concatenate(vals_out), (np.concatenate(rows_out), np.concatenate(cols_out))),
                      shape=(nz, m))
    return (P - sp.csr_matrix(Q) @ K).tocsr()


@dataclass(frozen=True)
class SpectralBounds:
    """Where the eigenvalues of a square matrix lie: proven discs and Arnoldi estimates.

    Attributes
    ----------
    n : int
        The matrix size.
    centers, radii : numpy.ndarray
        Gershgorin discs |λ − c_i| ≤ r_i of D⁻¹AD, D the balancing diagonal:
        every eigenvalue lies in their union (Gershgorin's
        theorem; a similarity keeps the eigenvalues). The row or the column
        discs, whichever give the smaller radius bound.
    radius : float
        max |c_i| + r_i ≥ the spectral radius (proven).
    abscissa : float
        An upper bound of the largest real part of an eigenvalue (proven):
        the smallest of max Re c_i + r_i over the row and the column discs
        and of Gershgorin's bound of λ_max((B + Bᴴ)/2), B = D⁻¹AD (the
        numerical range of B contains its spectrum).
    ritz : numpy.ndarray
        Arnoldi estimates of the largest-magnitude eigenvalues (the largest
        Ritz values of a 40-step Arnoldi run: a fixed cost of 40
        matrix-vector products); estimates, not bounds.
    residuals : numpy.ndarray
        ‖A v − θ v‖ / ‖v‖ of each Ritz pair: θ is an exact eigenvalue of a
        matrix within that distance of A (in the 2-norm).

    Examples
    --------
    >>> import numpy as np
    >>> b = spectral_bounds(np.array([[-3.0, 1.0], [0.0, -1.0]]))
    >>> bool(b.radius >= 3.0), bool(b.abscissa >= -1.0)
    (True, True)
    """

    n: int
    centers: np.ndarray
    radii: np.ndarray
    radius: float
    abscissa: float
    ritz: np.ndarray
    residuals: np.ndarray

    def representatives(self) -> np.ndarray:
        """The Ritz values moved out along their rays to the proven radius: points no closer to the
        origin than any eigenvalue in those directions (the eigenvalues of a safe step advice).

        Examples
        --------
        >>> import numpy as np
        >>> b = spectral_bounds(np.diag([-1.0, -4.0]))
        >>> b.radius, float(b.representatives().real.min())
        (4.0, -4.0)
        """
        th = self.ritz[np.abs(self.ritz) > 0]
        if th.size == 0:
            return np.array([-self.radius + 0j]) if self.radius > 0 else np.zeros(0, complex)
        return th * (self.radius / np.abs(th))

    def discs_inside(self, inside, h: float, n_points: int = 64) -> bool:
        """Whether every disc scaled by h lies in a region, tested at its centre and ``n_points`` points of
        its boundary (by the maximum modulus principle the boundary decides for |R(z)| ≤ 1 when R is
        analytic on the disc; the finite sample is the approximation).

        Parameters
        ----------
        inside : callable
            ``inside(z)``: boolean mask of the points z in the region (e.g. a method's ``stable``).
        h : float
            The scale (the step).
        n_points : int
            Boundary points per disc.

        Examples
        --------
        >>> import numpy as np
        >>> b = spectral_bounds(np.diag([-1.0, -4.0]))
        >>> b.discs_inside(lambda z: np.abs(1 + z) <= 1, 0.4), b.discs_inside(lambda z: np.abs(1 + z) <= 1, 0.6)
        (True, False)
        """
        c, r = np.unique(np.stack([self.centers, self.radii.astype(complex)]), axis=1)
        ang = np.exp(2j * np.pi * np.arange(n_points) / n_points)
        pts = np.concatenate([c, (c[:, None] + r.real[:, None] * ang[None, :]).ravel()])
        pts = pts[pts.imag >= 0]          # (the regions of real methods are symmetric about the real axis)
        return bool(np.all(np.asarray(inside(h * pts), dtype=bool)))


def _balanced_discs(A: sp.csr_matrix, sweeps: int = 30):
    """(centers, row radii, column radii) of D⁻¹AD for the balancing D giving the smallest
    radius bound over a few damped Osborne-type sweeps (every state scaled at once by the fourth root of
    its row sum over its column sum: the square root, the undamped step, makes coupled pairs oscillate)."""
    n = A.shape[0]
    diag = A.diagonal().astype(complex)
    off = A.copy().tocsr()
    off.setdiag(0)
    off.eliminate_zeros()
    Ab = abs(off).tocsr()
    best, best_d = None, np.ones(n)
    d = np.ones(n)
    for _ in range(sweeps + 1):  # (f == 1 nowhere exactly: all sweeps run, the best kept)
        Bm = sp.diags(1.0 / d) @ Ab @ sp.diags(d)
        rr = np.asarray(Bm.sum(axis=1)).ravel()
        cc = np.asarray(Bm.sum(axis=0)).ravel()
        bound = min(float(np.max(np.abs(diag) + rr, initial=0.0)), float(np.max(np.abs(diag) + cc, initial=0.0)))
        if best is None or bound < best:
            best, best_d = bound, d.copy()
        ok = (rr > 0) & (cc > 0)
        f = np.ones(n)
        f[ok] = (rr[ok] / cc[ok]) ** 0.25
        if np.all(f == 1):
            break
        d = d * f
    Bm = sp.diags(1.0 / best_d) @ Ab @ sp.diags(best_d)
    return diag, np.asarray(Bm.sum(axis=1)).ravel(), np.asarray(Bm.sum(axis=0)).ravel(), best_d


def _field_abscissa(A, d) -> float:
    """An upper bound of Re λ over the spectrum: Gershgorin's bound of the largest eigenvalue of the
    Hermitian part H = (B + Bᴴ)/2 of B = D⁻¹AD (Re λ ≤ λ_max(H): the numerical range contains the
    spectrum)."""
    B = (sp.diags(1.0 / d) @ A @ sp.diags(d)).tocsr()
    H = ((B + B.conj().T) * 0.5).tocsr()
    hd = H.diagonal().real
    H.setdiag(0)
    r = np.asarray(abs(H).sum(axis=1)).ravel()
    return float(np.max(hd + r))


def spectral_bounds(A, k: int = 6, *, arnoldi: bool = True) -> SpectralBounds:
    """Proven discs and Arnoldi estimates of the spectrum of a (sparse) square matrix.

    Cost: a few sparse passes over A (the balancing and the discs) and, with
    ``arnoldi``, an ARPACK run for ``k`` eigenvalues (a few dozen
    matrix-vector products) — about the cost of a few integration steps.

    Parameters
    ----------
    A : scipy.sparse matrix or numpy.ndarray
        The matrix (n × n).
    k : int
        Ritz values wanted (``min(k, n − 2)``; small matrices take all eigenvalues).
    arnoldi : bool, keyword-only
        Compute the Ritz estimates (else ``ritz`` is empty).

    Returns
    -------
    SpectralBounds

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[-2.0, 1e3], [-1e-3, -2.0]])     # eigenvalues -2 ± 1j
    >>> b = spectral_bounds(A)
    >>> bool(b.radius >= np.max(np.abs(np.linalg.eigvals(A)))), round(b.radius, 1)
    (True, 3.0)
    """
    A = sp.csr_matrix(A, dtype=float) if not sp.issparse(A) or A.dtype.kind != "c" else sp.csr_matrix(A)
    n = A.shape[0]
    if n == 0:
        return SpectralBounds(0, np.zeros(0, complex), np.zeros(0), 0.0, -np.inf, np.zeros(0, complex), np.zeros(0))
    c, rr, cc, d = _balanced_discs(A)
    rad_r, rad_c = float(np.max(np.abs(c) + rr)), float(np.max(np.abs(c) + cc))
    absc = min(float(np.max(c.real + rr)), float(np.max(c.real + cc)), _field_abscissa(A, d))
    radii = rr if rad_r <= rad_c else cc
    ritz, res = np.zeros(0, complex), np.zeros(0)
    if arnoldi:
        ritz, res = _ritz(A, k)
    return SpectralBounds(n, c, radii, min(rad_r, rad_c), absc, ritz, res)


def _ritz(A, k, m: int = 40):
    """(Ritz values, residuals) of the k largest-magnitude Ritz values of an m-step Arnoldi run from a fixed
    start vector (m matrix-vector products, deterministic cost; all eigenvalues of a small A)."""
    n = A.shape[0]
    if n <= max(2 * k + 2, 24):
        ev, V = np.linalg.eig(A.toarray())
        order = np.argsort(-np.abs(ev))[:k]
        ev, V = ev[order], V[:, order]
        R = A @ V - V * ev[None, :]
        return np.asarray(ev, complex), np.linalg.norm(R, axis=0) / np.maximum(np.linalg.norm(V, axis=0), 1e-300)
    m = min(m, n - 1)
    dt = np.result_type(A.dtype, float)
    Q = np.zeros((n, m + 1), dtype=dt)
    H = np.zeros((m + 1, m), dtype=dt)
    q = np.cos(np.arange(n) * 0.7 + 0.3)          # a fixed start with every component nonzero
    Q[:, 0] = q / np.linalg.norm(q)
    for j in range(m):
        w = A @ Q[:, j]
        for _ in range(2):                         # classical Gram-Schmidt, twice
            c = Q[:, :j + 1].conj().T @ w
            w = w - Q[:, :j + 1] @ c
            H[:j + 1, j] += c
        H[j + 1, j] = np.linalg.norm(w)
        if H[j + 1, j] <= 1e-14 * max(1.0, np.abs(H[:j + 2, :j + 1]).max()):
            m = j + 1
            break
        Q[:, j + 1] = w / H[j + 1, j]
    th, Y = np.linalg.eig(H[:m, :m])
    order = np.argsort(-np.abs(th))[:k]
    res = np.abs(H[m, m - 1]) * np.abs(Y[m - 1, order]) / np.maximum(np.linalg.norm(Y[:, order], axis=0), 1e-300)
    return th[order].astype(complex), res


def _shift_solve(A, sigma, k):
    """(eigenvalues, True) of the k eigenvalues of A nearest sigma by shift-invert Arnoldi, each recomputed
    as the Rayleigh quotient of its eigenvector; (None, False) where A − σI is singular, (None, True) where
    ARPACK did not converge (the nearest eigenvalues too clustered seen from σ)."""
    n = A.shape[0]
    try:
        lu = spla.splu(sp.csc_matrix(A - sigma * sp.identity(n, format="csc", dtype=complex)))
    except RuntimeError:
        return None, False
    op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=complex)
    try:
        mu, V = spla.eigs(op, k=k, which="LM", tol=_TOL, ncv=min(n, 2 * k + 1), maxiter=_MAXITER)
    except spla.ArpackNoConvergence:
        return None, True
    AV = A @ V
    lam = np.einsum("ij,ij->j", V.conj(), AV) / np.einsum("ij,ij->j", V.conj(), V)
    return np.asarray(lam, complex), True


def _free_radius(A, sigma) -> float:
    """A radius around σ free of eigenvalues: |λ − σ| ≥ σ_min(A − σI) ≥ 1 / ‖(A − σI)⁻¹‖₂ for every
    eigenvalue, and ‖X‖₂ ≤ √(‖X‖₁‖X‖_∞); the two norms of the inverse are ``onenormest`` estimates (a few
    solves; lower bounds, exact in most cases), taken :data:`_NORM_SAFETY` times larger."""
    n = A.shape[0]
    try:
        lu = spla.splu(sp.csc_matrix(A - sigma * sp.identity(n, format="csc", dtype=complex)))
    except RuntimeError:
        return 0.0
    inv = spla.LinearOperator((n, n), matvec=lu.solve, rmatvec=lambda v: lu.solve(v, trans="H"), dtype=complex)
    inv_h = spla.LinearOperator((n, n), matvec=lambda v: lu.solve(v, trans="H"), rmatvec=lu.solve, dtype=complex)
    with np.errstate(all="ignore"):
        n1, ninf = float(spla.onenormest(inv)), float(spla.onenormest(inv_h))
    nrm = _NORM_SAFETY * np.sqrt(n1 * ninf)
    return float(1.0 / nrm) if np.isfinite(nrm) and nrm > 0 else 0.0


def band_eigenvalues(A, re_min: float, re_max: float, im_max: float, *, k: Optional[int] = None,
                     im_min: Optional[float] = None, max_shifts: int = 4000) -> np.ndarray:
    """Every eigenvalue of a sparse real matrix with re_min ≤ Re λ ≤ re_max and im_min ≤ Im λ ≤ im_max.

    The rectangle is covered by discs of shift-invert solves (see the module
    docstring). Default ``im_min``: just below the real axis (so computed
    real eigenvalues are not lost to rounding); a near-real eigenvalue
    whose conjugate was not found is made real (a real matrix's complex
    eigenvalues come in pairs).

    Parameters
    ----------
    A : scipy.sparse matrix
        Real, n × n.
    re_min, re_max, im_max : float
        The rectangle (re_max: e.g. the proven abscissa of :func:`spectral_bounds`).
    k : int, optional
        Eigenvalues per shift (default :data:`BAND_K`).
    im_min : float, optional
        The lower edge (default −1e-8·max(1, |corners|)).
    max_shifts : int
        Most shifts before giving up (RuntimeError).

    Returns
    -------
    numpy.ndarray of complex
        Sorted by real part, then imaginary part.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> A = sp.diags([np.arange(-60.0, 0.0)], [0]).tocsr()
    >>> np.round(band_eigenvalues(A, -10.5, 0.0, 1.0).real, 9).tolist()
    [-10.0, -9.0, -8.0, -7.0, -6.0, -5.0, -4.0, -3.0, -2.0, -1.0]
    """
    A = sp.csr_matrix(A)
    n = A.shape[0]
    scale = max(1.0, abs(re_min), abs(re_max), abs(im_max))
    lo_im = -1e-8 * scale if im_min is None else float(im_min)
    k = min(BAND_K if k is None else int(k), max(n - 2, 1))
    if n <= 2 * k + 2:
        ev = np.linalg.eigvals(A.toarray()).astype(complex)
        found = ev[(ev.real >= re_min) & (ev.real <= re_max) & (ev.imag >= lo_im) & (ev.imag <= im_max)]
        return _finish(found, lo_im)
    d = _balanced_discs(A)[3]
    Ac = (sp.diags(1.0 / d) @ A @ sp.diags(d)).tocsr().astype(complex)   # balanced: same eigenvalues
    stack: List[Tuple[float, float, float, float, Any]] = [(float(re_min), float(re_max), lo_im, float(im_max),
                                                            None)]
    kept, shifts, failed = [], 0, 0
    top_re, top_im = float(re_max), float(im_max)
    while stack:
        x0, x1, y0, y1, parent = stack.pop()
        c = complex(0.5 * (x0 + x1), 0.5 * (y0 + y1))
        half = 0.5 * abs(complex(x1 - x0, y1 - y0))
        disc = parent
        if disc is None or abs(c - disc[0]) + half >= disc[1]:
            shifts += 1
            if shifts > max_shifts:
                raise RuntimeError(f"band_eigenvalues: more than {max_shifts} shifts")
            sig = c
            free = _free_radius(Ac, sig)
            if free > half:          # no eigenvalue in this rectangle: no Arnoldi run
                continue
            lam, ok = _shift_solve(Ac, sig, k)
            while not ok:          # σ on an eigenvalue: move it a little
                sig = sig + 1e-7 * max(1.0, abs(sig)) * (1 + 1j)
                lam, ok = _shift_solve(Ac, sig, k)
            if lam is None:        # no convergence: split the rectangle (its children's shifts are nearer)
                failed += 1
                if failed > _MAX_FAILED:
                    raise RuntimeError(f"band_eigenvalues: shift-invert Arnoldi did not converge at {failed} "
                                       f"shifts (the last at {sig:.6g})")
                disc = (sig, free, np.zeros(0, complex))
            else:
                d = np.abs(lam - sig)
                disc = (sig, float(d.max()) * (1 - 1e-9), lam)
        if abs(c - disc[0]) + half < disc[1]:
            lam = disc[2]
            inx = (lam.real >= x0) & ((lam.real < x1) | ((x1 == top_re) & (lam.real <= x1)))
            iny = (lam.imag >= y0) & ((lam.imag < y1) | ((y1 == top_im) & (lam.imag <= y1)))
            kept.append(lam[inx & iny])
            continue
        xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        w, hgt = x1 - x0, y1 - y0
        if w > 2 * hgt:
            kids = [(x0, xm, y0, y1), (xm, x1, y0, y1)]
        elif hgt > 2 * w:
            kids = [(x0, x1, y0, ym), (x0, x1, ym, y1)]
        else:
            kids = [(x0, xm, y0, ym), (xm, x1, y0, ym), (x0, xm, ym, y1), (xm, x1, ym, y1)]
        stack.extend(kid + (disc,) for kid in kids)
    found = np.concatenate(kept) if kept else np.zeros(0, complex)
    return _finish(found, lo_im)


def _finish(lam, lo_im):
    """Near-real eigenvalues without a conjugate partner made real; sorted."""
    lam = np.asarray(lam, complex).copy()
    eta = abs(lo_im)
    near = np.flatnonzero(np.abs(lam.imag) <= eta)
    for i in near:
        others = np.delete(np.arange(lam.size), i)
        if others.size and np.min(np.abs(lam[others] - np.conj(lam[i]))) < abs(lam[i].imag):
            continue
        lam[i] = lam[i].real
    lam = lam[lam.imag >= -eta] if lam.size else lam
    return lam[np.lexsort((lam.imag, lam.real))]

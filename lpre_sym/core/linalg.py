"""Dense and sparse linear algebra every analysis shares: the one index-1 elimination and the response protocol.

* :func:`schur` / :func:`index1_condition` — the one index-1 elimination
  ``P − Q S⁻¹ R`` (dense and batched, or scipy.sparse).
* :func:`transfer_matrix` — the response protocol: W(λ) = C M(λ)⁻¹ R(λ) + D as
  a full (…, ny, nu) matrix, batched over λ; a SISO response is a slice.
* :func:`sparse_slogdet` — sign (phase factor) and log|det| of a scipy.sparse
  matrix through one sparse LU.
"""

from __future__ import annotations

from typing import Union

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["schur", "index1_condition", "transfer_matrix", "sparse_slogdet", "BandedSlogdet", "COND_MAX"]

#: Above this condition number dg/dz counts as singular (the DAE is not index 1 there).
COND_MAX = 1e14


def index1_condition(S) -> Union[float, np.ndarray]:
    """Condition numbers of dg/dz (batched dense: 2-norm; scipy.sparse: a 1-norm estimate)."""
    if sp.issparse(S):
        n = S.shape[0]
        if n == 0:
            return np.float64(1.0)
        try:
            lu = spla.splu(S.tocsc())
        except RuntimeError:
            return np.float64(np.inf)
        inv = spla.LinearOperator(S.shape, matvec=lu.solve, rmatvec=lambda v: lu.solve(v, trans="T"),
                                  dtype=float)
        with np.errstate(all="ignore"):
            c = spla.onenormest(S) * spla.onenormest(inv)
        return np.float64(c if np.isfinite(c) else np.inf)
    S = np.asarray(S)
    if S.shape[-1] == 0:
        return np.ones(S.shape[:-2])
    with np.errstate(all="ignore"):
        try:
            c = np.linalg.cond(S)
        except np.linalg.LinAlgError:
            c = np.full(S.shape[:-2], np.inf)
    return np.where(np.isfinite(c), c, np.inf)


def schur(P, Q, R, S, *, cond_max: float = COND_MAX):
    """The index-1 elimination ``P − Q S⁻¹ R`` and where it is defined.

    Batched over leading axes for dense arrays (S: (..., nz, nz)); for
    scipy.sparse blocks (one system), ``S⁻¹ R`` is a sparse LU solve and the
    result dense. Returns ``(X, ok)``: ``ok`` False where cond(S) >
    ``cond_max`` (those X are NaN).
    """
    if sp.issparse(S) or sp.issparse(P):
        Pd = P.toarray() if sp.issparse(P) else np.asarray(P)
        if S.shape[0] == 0:
            return Pd, True
        cond = index1_condition(S)
        if not (cond <= cond_max):
            return np.full(Pd.shape, np.nan), False
        Rd = R.toarray() if sp.issparse(R) else np.asarray(R)
        K = spla.splu(sp.csc_matrix(S)).solve(Rd) if Rd.size else np.zeros(Rd.shape)
        K = K.reshape(Rd.shape)
        return Pd - (Q @ K if sp.issparse(Q) else np.asarray(Q) @ K), True
    P, Q, R, S = (np.asarray(a) for a in (P, Q, R, S))
    if S.shape[-1] == 0:
        return P.copy(), np.ones(P.shape[:-2], dtype=bool)
    ok = np.asarray(index1_condition(S) <= cond_max)
    X = np.full(np.broadcast_shapes(P.shape, (Q @ R).shape), np.nan, dtype=np.result_type(P, Q, R, S))
    if np.ndim(ok) == 0:
        if ok:
            X = P - Q @ np.linalg.solve(S, R)
        return X, bool(ok)
    if ok.any():
        X[ok] = P[ok] - Q[ok] @ np.linalg.solve(S[ok], R[ok])
    return X, ok


def transfer_matrix(M, Rin, C, D) -> np.ndarray:
    """W(λ) = C M(λ)⁻¹ R(λ) + D for a batch of λ: (N, n, n), (N, n, nu), (ny, n), (ny, nu) → (N, ny, nu)."""
    M = np.asarray(M, dtype=complex)
    Rin = np.asarray(Rin, dtype=complex)
    N, n = M.shape[0], M.shape[-1]
    nu = Rin.shape[-1]
    C = np.asarray(C, dtype=complex).reshape(-1, n)
    D = np.asarray(D, dtype=complex).reshape(C.shape[0], nu)
    if n == 0:
        return np.broadcast_to(D, (N,) + D.shape).copy()
    X = np.linalg.solve(M, np.broadcast_to(Rin, (N, n, nu)))
    return np.einsum("on,knu->kou", C, X) + D[None]


def _parity(p: np.ndarray) -> int:
    """The sign of a permutation, (−1)^(n − number of cycles); the cycles are counted by pointer
    jumping (each index takes the smallest index on its cycle in ⌈log₂(n + 1)⌉ steps)."""
    n = p.size
    if n == 0:
        return 1
    lab = np.arange(n)
    q = np.asarray(p, dtype=np.int64)
    for _ in range(max(1, int(n).bit_length())):
        lab = np.minimum(lab, lab[q])
        q = q[q]
    cycles = int(np.count_nonzero(lab == np.arange(n)))
    return -1 if (n - cycles) % 2 else 1


def _u_diagonal(lu) -> np.ndarray:
    """The diagonal of the U factor of a SuperLU object (read off its CSC arrays)."""
    U = lu.U
    n = U.shape[0]
    cols = np.repeat(np.arange(n), np.diff(U.indptr))
    on = U.indices == cols
    d = np.zeros(n, dtype=U.dtype)
    d[cols[on]] = U.data[on]
    return d


def sparse_slogdet(M):
    """(sign, log|det M|, lu) of a square scipy.sparse matrix through one sparse LU.

    ``scipy.sparse.linalg.splu`` (COLAMD ordering) factors P_r M P_c = L U with
    a unit-diagonal L, so det M = sign(P_r)·sign(P_c)·Π U_ii: the sign (the
    phase factor, of modulus 1, for a complex M) and log|det M| come from the
    diagonal of U and the parities of the two permutations, without forming
    the product (no overflow). An exactly singular M gives ``(0, -inf, None)``.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> M = sp.csc_matrix(np.array([[0.0, 2.0], [3.0, 1.0]]))      # det = -6
    >>> sign, logabs, _ = sparse_slogdet(M)
    >>> print(sign.real, round(float(np.exp(logabs)), 12))
    -1.0 6.0
    """
    M = sp.csc_matrix(M)
    if M.shape[0] == 0:
        return np.complex128(1.0), 0.0, None
    try:
        lu = spla.splu(M, permc_spec="COLAMD")
    except RuntimeError:            # "Factor is exactly singular"
        return np.complex128(0.0), -np.inf, None
    d = _u_diagonal(lu)
    with np.errstate(divide="ignore"):
        la = float(np.sum(np.log(np.abs(d))))
    ph = float(np.sum(np.angle(d)))
    sg = _parity(lu.perm_r) * _parity(lu.perm_c) * np.exp(1j * ph)
    return np.complex128(sg), la, lu


class BandedSlogdet:
    """``(sign, log|det M|)`` of matrices of one sparsity pattern through a banded LU, when the pattern is
    narrow-banded after a reverse Cuthill–McKee ordering (distributed lines and chains are).

    A symmetric permutation P M Pᵀ keeps the determinant; LAPACK's ``zgbtrf``
    (partial pivoting inside the band) then costs O(n·kl·(kl + ku)) with no
    symbolic analysis per matrix, where a general sparse LU re-analyses the
    pattern each time. ``of_pattern`` returns None for a pattern whose band
    is wider than :attr:`MAX_BAND` (the general sparse LU is the better tool).

    Parameters
    ----------
    indices, indptr : numpy.ndarray
        The CSC pattern (row indices, column pointers) the data will come in.
    n : int
        The order of the matrices.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> M = sp.csc_matrix(np.array([[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]]))   # det = 18
    >>> band = BandedSlogdet.of_pattern(M.indices, M.indptr, 3)
    >>> sign, logabs = band.slogdet(M.data)
    >>> print(sign.real, round(float(np.exp(logabs)), 12))
    1.0 18.0
    """

    #: The widest band (kl + ku) taken by the banded LU.
    MAX_BAND = 64

    def __init__(self, indices, indptr, n: int):
        from scipy.sparse.csgraph import reverse_cuthill_mckee
        rows = np.asarray(indices, dtype=np.int64)
        ptr = np.asarray(indptr, dtype=np.int64)
        cols = np.repeat(np.arange(n), ptr[1:] - ptr[:-1])
        P = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
        order = np.asarray(reverse_cuthill_mckee((P + P.T).tocsr(), symmetric_mode=True), dtype=np.int64)
        where = np.empty(n, dtype=np.int64)
        where[order] = np.arange(n)
        pi, pj = where[rows], where[cols]
        self.n = n
        self.kl = int(max(0, np.max(pi - pj, initial=0)))
        self.ku = int(max(0, np.max(pj - pi, initial=0)))
        self._rows = self.kl + self.ku + pi - pj           # LAPACK band storage with kl extra rows for the fill
        self._cols = pj

    @classmethod
    def of_pattern(cls, indices, indptr, n: int):
        """The banded determinant of this pattern, or None when its band is wider than ``MAX_BAND``."""
        band = cls(indices, indptr, n) if n else None
        return band if band is not None and band.kl + band.ku <= cls.MAX_BAND else None

    def slogdet(self, data):
        """``(sign, log|det|)`` of the matrix with these entries (in the pattern's order); an exactly singular
        one gives ``(0, -inf)``.

        Parameters
        ----------
        data : numpy.ndarray
            The entries, in the order of the pattern's ``indices``.
        """
        from scipy.linalg.lapack import zgbtrf
        kl, ku = self.kl, self.ku
        ab = np.zeros((2 * kl + ku + 1, self.n), dtype=complex)
        ab[self._rows, self._cols] = data
        lu, ipiv, info = zgbtrf(ab, kl, ku, overwrite_ab=1)
        if info > 0:
            return np.complex128(0.0), -np.inf
        d = lu[kl + ku]
        flips = int(np.count_nonzero(ipiv != np.arange(self.n)))
        sign = (-1.0 if flips % 2 else 1.0) * np.exp(1j * float(np.sum(np.angle(d))))
        return np.complex128(sign), float(np.sum(np.log(np.abs(d))))

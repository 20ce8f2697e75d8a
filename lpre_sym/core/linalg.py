"""Dense and sparse linear algebra every analysis shares: the one index-1 elimination and the response protocol.

* :func:`schur` / :func:`index1_condition` — the one index-1 elimination
  ``P − Q S⁻¹ R`` (dense and batched, or scipy.sparse).
* :func:`transfer_matrix` — the response protocol: W(λ) = C M(λ)⁻¹ R(λ) + D as
  a full (…, ny, nu) matrix, batched over λ; a SISO response is a slice.
"""

from __future__ import annotations

from typing import Union

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["schur", "index1_condition", "transfer_matrix", "COND_MAX"]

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


"""The retarded form of the reduced characteristic matrix: chains of delays expanded into terms.

With the algebraic variables eliminated, λx = A0 x + F d, d = E(λ)(Ex x + Ed d). When Ed is acyclic
(no delayed algebraic loop: a retarded system) F (I − E Ed)^{−1} E Ex = Σ_p e^{−λθ_p} A_p is a finite
sum over the chains of delays (a delay of a delay ...), θ_p their total delays: :func:`_expand`
(dense) and :func:`_expand_sparse` (scipy.sparse F and Ex) build it, :func:`_acyclic` tells whether
it exists. Used by :mod:`lpre_sym.analysis.determinant` and :mod:`lpre_sym.analysis.sparse_det`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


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


def _chains(Ed, taus, max_terms):
    """{θ: G} over the chains of delays (a delay of a delay ...) of an acyclic Ed, G the nd × nd selector of
    the chains of total delay θ (equal totals merged), so that F (I − E Ed)^{−1} E Ex = Σ e^{−λθ} F G Ex.
    None when there are more than ``max_terms`` totals. Dense: nd, the number of delays, is small."""
    nd = taus.size
    Ed = Ed.toarray() if sp.issparse(Ed) else np.asarray(Ed)
    terms: dict = {}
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
    return terms


def _expand(F, Ex, Ed, taus, max_terms=64):
    """The retarded form Σ_p e^{−λθ_p} A_p of F (I − E Ed)^{−1} E Ex for an
    acyclic Ed: the finite sum over chains of delays (:func:`_chains`). None
    when there are too many terms."""
    terms = _chains(Ed, taus, max_terms)
    if terms is None:
        return None
    thetas, mats = [], []
    for th in sorted(terms):
        A = F @ terms[th] @ Ex
        if np.any(A != 0):
            thetas.append(th)
            mats.append(A)
    nx = F.shape[0]
    return np.array(thetas, dtype=float), (np.array(mats) if mats else np.zeros((0, nx, nx)))


def _expand_sparse(F, Ex, Ed, taus, max_terms=64):
    """:func:`_expand` with sparse F, Ex (terms as a list of CSR)."""
    terms = _chains(Ed, taus, max_terms)
    if terms is None:
        return None
    thetas, mats = [], []
    for th in sorted(terms):
        A = (sp.csr_matrix(F) @ sp.csr_matrix(terms[th]) @ Ex).tocsr()
        A.eliminate_zeros()
        if A.nnz:
            thetas.append(th)
            mats.append(A)
    return np.array(thetas, dtype=float), mats

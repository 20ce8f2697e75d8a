"""Floquet multipliers of a collocated periodic orbit: the discretised monodromy (DDE-BIFTOOL's ``mult_app``).

The linearised collocation equations on one period, with the past (s < 0, as far back as the delays reach)
given instead of wrapped, map the past segment — the state nodes and algebraic values of the mesh
intervals that the delayed points reach before s = 0, and the node at s = 0 — to the same segment one period
later. That linear map, on the history mesh points, is the discretised monodromy operator: its eigenvalues
approximate the Floquet multipliers (all of them whose eigenfunctions the mesh resolves), the trivial one
at 1 to the accuracy of the collocation. Without delays the segment is the node at s = 0 and the map is the
monodromy matrix of the ODE (or of the DAE's states).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError

__all__ = ["monodromy", "multipliers"]


def monodromy(col, v, p) -> np.ndarray:
    """The discretised monodromy matrix at the orbit ``v`` (unknowns of :class:`Collocation`) and parameters p."""
    J, g = col.extended_jacobian(v, p)
    nx, nz = col.nx, col.nz
    m, N, Nc = col.mesh.m, col.mesh.N, col.mesh.n_points
    jlo, Imin, nX, nZ = g["jlo"], g["Imin"], g["nX"], g["nZ"]
    # columns: vec(Xe) point-major (node j = jlo + col), then vec(Ze) (interval I = Imin + col // m)
    xnode = np.repeat(np.arange(jlo, Nc + 1), nx)
    xcomp = np.tile(np.arange(nx), nX)
    zint = np.repeat(Imin + np.arange(nZ) // m, nz)
    zpos = np.repeat(np.arange(nZ) % m, nz)
    zcomp = np.tile(np.arange(nz), nZ)
    new_cols = np.concatenate([np.flatnonzero(xnode >= 1), nx * nX + np.flatnonzero(zint >= 0)])
    hist_cols = np.concatenate([np.flatnonzero(xnode <= 0), nx * nX + np.flatnonzero(zint < 0)])
    Jn = J[:, new_cols]
    Jh = J[:, hist_cols].tocsc()
    used = np.flatnonzero(np.diff(Jh.indptr))        # the history entries the equations reach
    U = np.zeros((Jn.shape[0], len(hist_cols)))
    try:
        lu = spla.splu(Jn.tocsc())
        if len(used):
            U[:, used] = -lu.solve(Jh[:, used].toarray())
    except RuntimeError:
        raise ConvergenceError(f"floquet: the linearised collocation equations of model {col.s.name!r} are singular "
                               "on the orbit; refine the mesh (mesh=) or move the parameter off the bifurcation") \
            from None
    # keys of the history entries and of the new entries: ("x", node, comp) / ("z", interval, pos, comp)
    hist_keys = [("x", int(xnode[c]), int(xcomp[c])) for c in np.flatnonzero(xnode <= 0)] + \
        [("z", int(zint[c]), int(zpos[c]), int(zcomp[c])) for c in np.flatnonzero(zint < 0)]
    new_index: dict = {}
    for k, c in enumerate(np.flatnonzero(xnode >= 1)):
        new_index[("x", int(xnode[c]), int(xcomp[c]))] = k
    off = int(np.count_nonzero(xnode >= 1))
    for k, c in enumerate(np.flatnonzero(zint >= 0)):
        new_index[("z", int(zint[c]), int(zpos[c]), int(zcomp[c]))] = off + k
    hist_index = {key: k for k, key in enumerate(hist_keys)}
    nh = len(hist_keys)
    M = np.zeros((nh, nh))
    for r, key in enumerate(hist_keys):
        shifted = (key[0], key[1] + (Nc if key[0] == "x" else N)) + key[2:]
        if shifted in hist_index:
            M[r, hist_index[shifted]] = 1.0
        else:
            M[r] = U[new_index[shifted]]
    return M


def multipliers(col, v, p) -> np.ndarray:
    """The Floquet multipliers, sorted by descending modulus (the zero ones of the algebraic past dropped)."""
    M = monodromy(col, v, p)
    mu = np.linalg.eigvals(M) if M.size else np.zeros(0, dtype=complex)
    mu = mu[np.argsort(-np.abs(mu), kind="stable")]
    return mu[np.abs(mu) > 1e-13] if len(mu) > 1 else mu


def trivial_index(mu) -> int:
    """The index of the multiplier nearest 1 (the trivial one of an autonomous orbit)."""
    return int(np.argmin(np.abs(np.asarray(mu) - 1.0)))

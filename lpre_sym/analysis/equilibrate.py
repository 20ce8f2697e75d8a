"""The linearised delay system in equilibrated variables: counts that do not depend on the units.

A change of units of the model's variables, x = T_x y, z = T_z w, d = T_d e
(positive diagonal T), changes every block of the characteristic matrix

    M(λ) = [[λI − f_x, −f_z, −f_d], [−g_x, −g_z, −g_d], [−E(λ)e_x, −E(λ)e_z, I − E(λ)e_d]]

to R M(λ) T with T = diag(T_x, T_z, T_d) and R = diag(T_x⁻¹, R_z, T_d⁻¹): a
*similarity* on the state rows (λI stays λI) and on the delay rows (the I of
d = E(λ)(…) stays I), and any positive scaling R_z of the algebraic rows,
which carry no λ. det M changes by the constant factor det R·det T > 0, so
the roots, their multiplicities and every winding number are those of the
original system — but the rounding of everything computed from the blocks
(the Schur complement that eliminates z, the eigen-decomposition of A0, the
phase of det M along a contour) is not. Entries of 10⁶ and 10⁻⁶ that a
change of units would make 1 and 1 can make a count fail ("could not be
resolved") that succeeds in the other units.

:func:`equilibrated` picks the scaling from the blocks themselves, so that
two unit choices of one model give (nearly) the same scaled blocks:

1. the algebraic rows and columns: R_z, T_z equilibrating |g_z| (alternate
   row and column max-normalisation, LAPACK ``dgeequ``-like), which also
   conditions the index-1 elimination;
2. the states: a diagonal similarity T_x balancing the states' coupling
   S = |A0| + |F|(I + |Ed|)|Ex| of the reduced system (the algebraic
   variables eliminated, :meth:`lpre_sym.DelayedLinearization.reduced`;
   |E(λ)| = 1 on the imaginary axis): Osborne balancing (off-diagonal row
   and column sums made equal), LAPACK's (``scipy.linalg.matrix_balance``,
   without permutations) refined to convergence, so that the balanced
   matrix — unique for an irreducible one — does not depend on the units
   it started from;
3. the delays: each delay variable in the units of the expression it
   delays, T_d giving every delay row its largest coefficient 1.

Every factor is a power of two, so the scaled blocks are exact in floating
point (a well-scaled model comes back unchanged or nearly so). The roots λ
are those of the original system: a similarity does not move eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from .linear import DelayedLinearization

__all__ = ["equilibrated", "Scaling"]

#: Systems of more unknowns n_x + n_z + n_d than this are left as they are (the scales come from the dense
#: reduced matrices; larger systems take the sparse path of the determinant).
MAX_DENSE = 300


@dataclass(frozen=True, eq=False)
class Scaling:
    """The change of variables of :func:`equilibrated`: x = x_scale·y, z = z_scale·w, d = d_scale·e.

    Attributes
    ----------
    x_scale, z_scale, d_scale : numpy.ndarray
        Positive powers of two per state, algebraic variable and delay.
    z_rows : numpy.ndarray
        The factors of the algebraic equations' rows.
    """

    x_scale: np.ndarray
    z_scale: np.ndarray
    d_scale: np.ndarray
    z_rows: np.ndarray

    @property
    def identity(self) -> bool:
        """True when every factor is 1 (the blocks were left as they were)."""
        return all(bool(np.all(v == 1.0)) for v in (self.x_scale, self.z_scale, self.d_scale, self.z_rows))


def _pow2(v: np.ndarray) -> np.ndarray:
    """The nearest powers of two of positive factors (1 where a factor is not finite or positive)."""
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v) & (v > 0)
    e = np.zeros(v.shape)
    e[ok] = np.clip(np.round(np.log2(v[ok])), -500, 500)
    return np.ldexp(1.0, e.astype(int))


def _two_sided(A: np.ndarray, sweeps: int = 8):
    """(r, c): powers of two with r_i·|A_ij|·c_j ≤ 1 and every row and column reaching about 1."""
    n = A.shape[0]
    r, c = np.ones(n), np.ones(n)
    if n == 0 or not np.any(A):
        return r, c
    for _ in range(sweeps):
        S = r[:, None] * A * c[None, :]
        rm = np.max(S, axis=1)
        r = r * _pow2(np.where(rm > 0, 1.0 / np.where(rm > 0, rm, 1.0), 1.0))
        S = r[:, None] * A * c[None, :]
        cm = np.max(S, axis=0)
        step = _pow2(np.where(cm > 0, 1.0 / np.where(cm > 0, cm, 1.0), 1.0))
        c = c * step
        if np.all(step == 1.0):
            break
    return r, c


def _balance(K: np.ndarray, sweeps: int = 400) -> np.ndarray:
    """Positive t making diag(t)⁻¹ K diag(t) balanced: every off-diagonal row sum equal to its column sum.

    LAPACK's Osborne balancing (``scipy.linalg.matrix_balance``) to start, stopped by its 5 % rule, then
    parallel Osborne steps u ← u + ¼ log(r/c) on the nonzero entries (u = log t; the minimisation of the
    convex Σ_{i≠j} |K_ij| e^{u_j − u_i}, O(nonzeros) a step) until the sums agree within 0.1 %: the balanced
    matrix of an irreducible K is unique, so two unit choices of one model end at the same one.
    """
    from scipy.linalg import matrix_balance
    K = np.asarray(K, dtype=float)
    n = K.shape[0]
    _, (t0, _perm) = matrix_balance(K, permute=False, separate=True)
    u = np.log(np.asarray(t0, dtype=float))
    rows, cols = np.nonzero(K)
    off = rows != cols
    rows, cols = rows[off], cols[off]
    a = np.abs(K[rows, cols])
    for _ in range(sweeps):
        S = a * np.exp(u[cols] - u[rows])
        r = np.bincount(rows, S, minlength=n)
        c = np.bincount(cols, S, minlength=n)
        ok = (r > 0) & (c > 0)
        g = np.zeros(n)
        g[ok] = 0.25 * np.log(r[ok] / c[ok])
        if not np.all(np.isfinite(g)) or np.max(np.abs(g), initial=0.0) < 2.5e-4:
            break
        u = np.clip(u + g, -340.0, 340.0)
    # relative to the first variable: a change of units by 2^k then shifts every log₂ t_i − log₂ t_0 by an
    # integer, so the rounding to powers of two (:func:`_pow2`) is the same in both units
    return np.exp(u - u[0])


def _state_scales(S: np.ndarray) -> np.ndarray:
    """Powers of two balancing the nonnegative state coupling S (ones when there is nothing to balance)."""
    n = S.shape[0]
    off = S - np.diag(np.diag(S))
    if n < 2 or not np.all(np.isfinite(S)) or not np.any(off):
        return np.ones(n)
    return _pow2(_balance(S))


def _state_and_delay_scales(A0, F, Ex, Ed):
    """(t_x, t_d): the states balanced on their coupling through the delays, each delay in the units of its
    expression.

    The characteristic function is det(λI − A0 − F(I − E(λ)Ed)⁻¹E(λ)Ex): only the states' similarity is a
    freedom of it, and |E(λ)| = 1 on the imaginary axis, so t_x balances S = |A0| + |F|(I + |Ed|)|Ex| (the
    couplings through one delay and through a delay of a delay). A delay variable is the delayed value of an
    expression of the others, so t_d gives each delay row its largest coefficient 1:
    t_d,k = max_j(|Ex_kj| t_x,j, |Ed_kj| t_d,j) (j ≠ k; a row without terms keeps 1).
    """
    nx, nd = A0.shape[0], Ed.shape[0]
    aEx, aEd = np.abs(Ex), np.abs(Ed)
    np.fill_diagonal(aEd, 0.0)
    S = np.abs(A0) + np.abs(F) @ ((np.eye(nd) + aEd) @ aEx) if nx else np.zeros((0, 0))
    tx = _state_scales(S)
    td = np.ones(nd)
    for _ in range(nd + 1):
        terms = np.maximum(np.max(aEx * tx[None, :], axis=1, initial=0.0), np.max(aEd * td[None, :], axis=1,
                                                                                  initial=0.0))
        new = np.where(terms > 0, terms, 1.0)
        if np.array_equal(_pow2(new), _pow2(td)):
            break
        td = new
    return tx, _pow2(td)


def _scaled(B: dict, tx, tz, td, rz) -> dict:
    """The blocks in the variables x = tx·y, z = tz·w, d = td·e, the state rows by 1/tx, the algebraic
    rows by rz, the delay rows by 1/td (the output rows keep their units)."""
    rows = {"f": 1.0 / tx, "g": rz, "e": 1.0 / td, "h": None}
    cols = {"x": tx, "z": tz, "d": td, "u": None}
    out = {}
    for k, v in B.items():
        r, c = rows.get(k[0]), cols.get(k[1:])
        v = np.array(v, dtype=float)
        if r is not None and v.shape[0]:
            v = r[:, None] * v
        if c is not None and v.shape[1]:
            v = v * c[None, :]
        out[k] = v
    return out


def equilibrated(dl: DelayedLinearization) -> DelayedLinearization:
    """The linearised delay system in equilibrated variables: the same roots, rounding independent of units.

    A diagonal change of variables chosen from the Jacobian blocks (see the
    module docstring): a similarity on the states and delays, which keeps λI
    and the delay rows' I, and a free scaling of the algebraic rows and
    columns; every factor a power of two. The roots (and the multiplicities,
    counts and stability verdicts built on them) are those of ``dl``; what
    changes is that the counts no longer depend on the units the model was
    written in.

    Parameters
    ----------
    dl : DelayedLinearization
        From :func:`lpre_sym.delayed_linearization`.

    Returns
    -------
    DelayedLinearization
        The same ``taus``, ``system`` and ``op``; new ``blocks`` in the
        scaled variables; its ``scaling`` attribute (a :class:`Scaling`)
        gives the factors. Its responses to the model's *outputs* are those
        of ``dl``; a state or algebraic variable named as an output of
        :meth:`~lpre_sym.DelayedLinearization.response` is the scaled one
        (divide by its factor). A system of more than 300 unknowns
        n_x + n_z + n_d (:data:`MAX_DENSE`) is returned as it is, ``dl``
        itself (without a ``scaling``); sparse blocks come back dense.

    Raises
    ------
    ModelError
        ``dl`` is not a DelayedLinearization, or its algebraic Jacobian is
        singular (the DAE is not index 1 at the operating point).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> from lpre_sym.analysis.equilibrate import equilibrated
    >>> m = ls.Model("m"); x1 = m.state("x1"); x2 = m.state("x2")
    >>> m.ode(x1, -x1 + 2.0**20 * m.delay(x2, 0.1, name="d1"))
    >>> m.ode(x2, -x2 - 2.0**-20 * m.delay(x1, 0.1, name="d2"))
    >>> dl = ls.delayed_linearization(m)
    >>> eq = equilibrated(dl)
    >>> float(abs(eq.blocks["fd"]).max()), float(abs(dl.blocks["fd"]).max())   # 2^20 balanced to 1
    (1.0, 1048576.0)
    >>> lam = 0.3 + 2.0j                  # det M changes by a constant factor, never its zeros
    >>> import numpy as np
    >>> r = np.linalg.det(eq.char_matrix(lam)) / np.linalg.det(dl.char_matrix(lam))
    >>> r2 = np.linalg.det(eq.char_matrix(-1.0 + 7.0j)) / np.linalg.det(dl.char_matrix(-1.0 + 7.0j))
    >>> bool(abs(r / r2 - 1) < 1e-12)
    True
    """
    if not isinstance(dl, DelayedLinearization):
        raise ModelError(f"equilibrated: `dl` must be a DelayedLinearization (from ls.delayed_linearization), "
                         f"got {type(dl).__name__}")
    s = dl.system
    nx, nz, nd = s.nx, s.nz, s.nd
    if nx + nz + nd > MAX_DENSE:
        return dl
    B = {k: (v.toarray() if sp.issparse(v) else np.asarray(v, dtype=float)) for k, v in dl.blocks.items()}
    one_x, one_d = np.ones(nx), np.ones(nd)
    # 1. the algebraic rows and columns (they cancel in the reduced matrices; they condition the elimination)
    rz, tz = _two_sided(np.abs(B["gz"])) if nz else (np.ones(0), np.ones(0))
    B1 = _scaled(B, one_x, tz, one_d, rz)
    # 2. a similarity on the states and delays balancing the reduced matrix
    tx, td = one_x, one_d
    if nx + nd:
        A0, F, Ex, Ed = DelayedLinearization(B1, dl.taus, s, dl.op).reduced()
        tx, td = _state_and_delay_scales(A0, F, Ex, Ed) if nd else (_state_scales(np.abs(A0)), one_d)
    out = DelayedLinearization(_scaled(B1, tx, np.ones(nz), td, np.ones(nz)), dl.taus, s, dl.op)
    out.__dict__["scaling"] = Scaling(tx.copy(), tz.copy(), td.copy(), rz.copy())
    return out

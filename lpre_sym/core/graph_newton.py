"""The one builder of Newton iterations inside CasADi graphs (the steps, the generated C, the FMUs).

A step that must be code-generated cannot call a rootfinder: its algebraic
solves are a fixed number of Newton iterations unrolled in the graph
("computational decoupling", paper 2). Every such iteration of the package is
built here: the increment :func:`newton_increment`, the convergence flag
:func:`not_converged` on the last increment, and :func:`newton_update`, one
iteration of g(z) = 0 as expressions (for the start-up solves of the
generated C).
"""

from __future__ import annotations

from typing import Any, Tuple

import casadi as ca

__all__ = ["newton_increment", "not_converged", "newton_update", "unrolled_newton"]


def newton_increment(r, J):
    """The Newton increment J⁻¹ r (a division for one unknown: no linear solver node).

    Examples
    --------
    >>> import casadi as ca
    >>> z = ca.SX.sym("z"); g = z**2 - 2
    >>> float(ca.Function("f", [z], [z - newton_increment(g, ca.jacobian(g, z))])(1.0))
    1.5
    """
    return r / J if int(J.numel()) == 1 else ca.solve(J, r)


def not_converged(dz, z_new, tol: float, scale: float = 1.0):
    """``max_i(|dz_i| − scale·tol·(1 + |z_new,i|))``: positive while the last increment is above the tolerance."""
    return ca.mmax(ca.fabs(dz) - scale * tol * (1 + ca.fabs(z_new)))


def newton_update(g, z, tol: float, scale: float = 1.0) -> Tuple[Any, Any]:
    """One Newton iteration of g(z) = 0 as expressions: ``(z − (∂g/∂z)⁻¹ g, not_converged(...))``.

    Examples
    --------
    >>> import casadi as ca
    >>> z = ca.SX.sym("z")
    >>> zn, err = newton_update(z**2 - 2, z, 1e-8)
    >>> F = ca.Function("F", [z], [zn, err]); [round(float(v), 4) for v in F(1.0)]
    [1.5, 0.5]
    """
    dz = newton_increment(g, ca.jacobian(g, z))
    z_new = z - dz
    return z_new, not_converged(dz, z_new, tol, scale)


def unrolled_newton(blk, z, idx, args, iters: int, tol: float):
    """``iters`` Newton iterations on the entries ``idx`` of ``z``, unrolled; ``blk(*args_with_z) -> (r, J)``.

    ``args`` is a function of the current ``z`` returning ``blk``'s arguments.
    Returns ``(z, flag)``, flag > 0 when the last increment is above ``tol·(1 + |z|)``.
    """
    idx = list(idx)
    if not idx:   # nothing to solve (a model without states or algebraic variables): converged
        return z, type(z)(0)
    whole = len(idx) == int(z.numel())
    dz = zv = None
    for _ in range(iters):
        r, J = blk(*args(z))
        dz = newton_increment(r, J)
        if whole:
            z = zv = z - dz
        else:
            zv = z[idx] - dz
            out = type(z)(z)
            out[idx] = zv
            z = out
    return z, not_converged(dz, zv, tol) > 0

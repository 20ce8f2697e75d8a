"""One step of a delay model with the delayed values as inputs and a variable h: :func:`build_dde_step`.

The method of steps of :mod:`lpre_sym.integrate.history` runs it: the
history lives outside the graph, so the graph does not grow with τ/h, and
steps can be split at breaking points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Tuple

import casadi as ca
import numpy as np

from ..errors import SpecError
from ..model import System, as_system
from .explicit import _INF, _Builder, _clamp, explicit_step
from .registry import method as _method
from .step_lag import lag_partition

__all__ = ["DDEStep", "build_dde_step"]


@dataclass
class DDEStep:
    """One step of a delay model with the delayed values as inputs, and variable h.

    The history lives outside the graph (:class:`lpre_sym.integrate.history.DenseHistory`);
    the graph does not grow with τ/h.

    ``step(x, z, d, ddot, u, udot, p, t, h) -> (x_next, z_next, e_next, edot_next, err, status, y_next)``

    ``d`` (nd × ncol), ``u`` (nu × ncol)
        Delays and inputs at ``t + c_j h`` for the columns ``c`` (the stage
        nodes, then 1 for the step's end).
    ``ddot`` (nd × 2), ``udot`` (nu)
        Time derivatives of the delays (left and right limits) and of the
        inputs at ``t + h``.
    ``e_next`` (nd), ``edot_next`` (nd × 2)
        The delayed expressions and their time derivatives (left and right
        limits) at ``t + h``: the data of the cubic Hermite history.
    ``err`` (nx)
        The embedded error estimate (zeros for a tableau without one).
    ``status``
        As for :class:`Stepper` (0 clean, 1 Newton not converged, 2 non-finite).

    Attributes
    ----------
    step, edot : casadi.Function
        ``edot(x, z, u, p, d, udot, ddot) -> (e, edot)`` at one point.
    method : ButcherTableau
    c : numpy.ndarray
        Column nodes (fractions of h).
    system : System
    rhs_evals_per_step : int
        Stages + 1 (the end-point derivative of the Hermite history).
    """

    step: Any
    edot: Any
    method: Any
    c: np.ndarray
    system: System
    rhs_evals_per_step: int
    step_lag: Tuple[str, ...] = ()
    lag_equations: Tuple[str, ...] = ()

    @property
    def ncol(self) -> int:
        return len(self.c)


def _edot_function(s: System) -> ca.Function:
    """(x, z, u, p, d, udot, ddot) -> (e, de/dt) along the solution (z' from the differentiated g = 0).

    ``ddot`` has two columns, the left and right limits of the delays' slopes (they differ at a
    breaking point of a delay used inside a delayed expression); ``edot`` has the two matching columns."""
    udot = ca.SX.sym("udot", s.nu)
    ddot = ca.SX.sym("ddot", s.nd, 2)
    f = s.f
    two = ca.DM.ones(1, 2)
    ed0 = ca.mtimes(ca.jacobian(s.e, s.x), f)
    if s.nu:
        ed0 += ca.mtimes(ca.jacobian(s.e, s.u), udot)
    ed = ca.mtimes(ed0, two)
    if s.nd:
        ed += ca.mtimes(ca.jacobian(s.e, s.d), ddot)
    ez = ca.jacobian(s.e, s.z) if s.nz else ca.SX(s.nd, 0)
    if s.nz and ez.nnz():
        rz = ca.mtimes(ca.jacobian(s.g, s.x), f)
        if s.nu:
            rz += ca.mtimes(ca.jacobian(s.g, s.u), udot)
        rz = ca.mtimes(rz, two)
        if s.nd:
            rz += ca.mtimes(ca.jacobian(s.g, s.d), ddot)
        zdot = -ca.solve(ca.jacobian(s.g, s.z), rz)
        ed += ca.mtimes(ez, zdot)
    return ca.Function("edot", [s.x, s.z, s.u, s.p, s.d, udot, ddot], [s.e, ed],
                       ["x", "z", "u", "p", "d", "udot", "ddot"], ["e", "edot"])


def build_dde_step(model_or_system, method="rk4", *, step_lag=(), newton_iters: int = 4,
                   newton_tol: float = 1e-8, name: Optional[str] = None) -> DDEStep:
    """Build one step of a delay model that takes the delayed values as inputs.

    Used by :func:`lpre_sym.simulate` for exact delays (fixed-step
    and adaptive methods): the history is a numeric cubic Hermite store read
    outside the graph, so the graph's size does not depend on τ/h, and the
    step size ``h`` is an input (steps are split at breaking points).

    Parameters
    ----------
    model_or_system : Model or System
    method : str or ButcherTableau
    step_lag, newton_iters, newton_tol, name : keyword-only
        As for :func:`build_stepper`.

    Returns
    -------
    DDEStep

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> m = Model("d"); x = m.state("x", 1.0); m.ode(x, -m.delay(x, 1.0, name="d1"))
    >>> ds = build_dde_step(m, "euler")
    >>> import numpy as np
    >>> out = ds.step(1.0, [], np.array([[1.0, 1.0]]), np.zeros((1, 2)), [], [], [], 0.0, 0.1)
    >>> float(out[0]), float(out[2]), np.array(out[3]).tolist()   # x, e and de/dt (left, right) at t + h
    (0.9, 0.9, [[-1.0, -1.0]])
    """
    s = as_system(model_or_system, "build_dde_step")
    tab = _method(method)
    newton_iters = int(newton_iters)
    if newton_iters < 1:
        raise SpecError(f"newton_iters must be at least 1; got {newton_iters}")
    lag = lag_partition(s, step_lag) if step_lag else (list(range(s.nz)), list(range(s.nz)), [], [])
    B = _Builder(s, tab, 1.0, order=max(1, int(tab.order)), tau=np.zeros(s.nd), breaks=[],
                 newton_iters=newton_iters, newton_tol=float(newton_tol), lag=lag)
    cols = [float(ci) for ci in tab.c] + [1.0]
    nc = len(cols)
    X = ca.SX.sym("x", s.nx)
    Zp = ca.SX.sym("z", s.nz)
    D = ca.SX.sym("d", s.nd, nc)
    Dd = ca.SX.sym("ddot", s.nd, 2)
    U = ca.SX.sym("u", s.nu, nc)
    Ud = ca.SX.sym("udot", s.nu)
    P = ca.SX.sym("p", s.np_)
    T = ca.SX.sym("t")
    H = ca.SX.sym("h")
    zrun = [Zp]
    calls = [0]

    def rhs(t_i, x_i):
        i = calls[0]
        calls[0] += 1
        z = B.solve_z(x_i, zrun[0], Zp, U[:, i], P, D[:, i])
        zrun[0] = z
        return B.Ff(x_i, z, U[:, i], P, D[:, i])

    res = explicit_step(tab, rhs, T, X, H, return_stages=True)
    if calls[0] != tab.stages:  # pragma: no cover - guards the stage-order assumption
        raise RuntimeError("explicit_step did not evaluate the stages in order")
    x_next = _clamp(res.x_next, s.limits)
    z_next = B.solve_z(x_next, zrun[0], Zp, U[:, -1], P, D[:, -1], final=True)
    Fed = s.cached("dde_edot", lambda: _edot_function(s))
    e_next, ed_next = Fed(x_next, z_next, U[:, -1], P, D[:, -1], Ud, Dd)
    y_next = B.Fy(x_next, z_next, U[:, -1], P, D[:, -1])
    err = res.error if res.error is not None else ca.SX.zeros(s.nx)
    newton_bad = ca.SX(0)
    for fl in B.flags:
        newton_bad = ca.fmax(newton_bad, fl)
    allv = ca.vertcat(x_next, z_next, y_next, ca.vec(ed_next))
    n_all = allv.numel()
    finite = (ca.sum1(ca.fabs(allv) < _INF) >= n_all) if n_all else ca.SX(1)
    status = ca.if_else(finite, newton_bad, 2)
    fname = name or f"{s.name}_dde_step"
    step = ca.Function(fname, [X, Zp, D, Dd, U, Ud, P, T, H],
                       [x_next, z_next, e_next, ed_next, err, status, y_next],
                       ["x", "z", "d", "ddot", "u", "udot", "p", "t", "h"],
                       ["x_next", "z_next", "e_next", "edot_next", "err", "status", "y_next"])
    return DDEStep(step=step, edot=Fed, method=tab, c=np.array(cols), system=s,
                   rhs_evals_per_step=tab.stages + (1 if s.nd else 0),   # (+ the history's end slope)
                   step_lag=tuple(s.z_names[i] for i in lag[2]), lag_equations=tuple(s.g_names[i] for i in lag[3]))


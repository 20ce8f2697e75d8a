"""Operating points: the steady state of a model (delays are identities there).

The unknowns are the states and algebraic variables; the equations are
f = 0 and g = 0 with every delay symbol replaced by its own expression.
The damped Newton iteration of the numerical core (:func:`lpre_sym.core.newton.newton`,
shared with :func:`lpre_sym.sweep`) on CasADi's exact Jacobian solves them; the
convergence test is scale-free (each residual against the size of the
terms of its equation), so that pressures in Pa and flows in kg/s mix. Where
Newton's method fails from the start values, pseudo-transient continuation
(:func:`lpre_sym.core.newton.pseudo_transient`: the transient itself, in linearly implicit
Euler steps whose length grows into Newton's) takes the model toward the
operating point its dynamics settle to, and Newton finishes from there.
"""

from __future__ import annotations

from typing import Mapping, Optional

import numpy as np

from ..core.kernels import kernels
from ..core.newton import NONFINITE_START, OK, failure_report, newton, newton_dense_or_sparse, pseudo_transient
from ..core.validate import _as_real, _shown, check_budget, check_mapping, check_tolerance
from ..errors import ConvergenceError, ModelError, suggest
from ..model import System, as_system
from ..results.operating_point import OperatingPoint

__all__ = ["steady_state", "OperatingPoint"]


def _input_vector(s: System, inputs: Optional[Mapping[str, float]]) -> np.ndarray:
    u = s.u0.copy()
    for name, val in check_mapping(inputs, "inputs", error=ModelError).items():
        if name not in s.u_names:
            raise ModelError(f"{name!r} is not an input of model {s.name!r} (inputs: "
                             f"{', '.join(s.u_names) or 'none'})" + suggest(name, s.u_names))
        u[s.u_names.index(name)] = _value(val, f"input {name!r}")
    return u


def _value(val, what: str) -> float:
    v = _as_real(val)
    if v is None:
        raise ModelError(f"{what}: expected a number, got {_shown(val)}")
    if not np.isfinite(v):
        raise ModelError(f"{what}: value {v} is not finite; give a finite number")
    return v


def steady_state(model, *, inputs: Optional[Mapping[str, float]] = None, guess: Optional[Mapping[str, float]] = None,
                 tol: float = 1e-10, max_iter: int = 100, method: str = "auto") -> OperatingPoint:
    """The steady state of ``model`` with its inputs held at their values.

    The damped Newton iteration of :func:`lpre_sym.core.newton.newton` (the
    one :func:`lpre_sym.sweep` runs on many points) on CasADi's exact
    Jacobian, sparse for large models; a singular Jacobian (e.g. at a start
    where a derivative vanishes) gets a Levenberg–Marquardt step instead of
    stalling. Where it fails from the start values (``method="auto"``),
    pseudo-transient continuation (:func:`lpre_sym.core.newton.pseudo_transient`)
    follows the model's own transient from them in linearly implicit Euler
    steps that grow into Newton steps, and Newton finishes: it finds the
    operating point the dynamics settle to from the start values (a stable
    one), which a cascade of nonlinear stages can put out of Newton's reach.

    Parameters
    ----------
    model : Model or System
    inputs : dict, optional
        Input values overriding the declared ones.
    guess : dict, optional
        Start values overriding the declared starts (states, algebraics).
    tol : float
        Scaled residual tolerance (positive, finite).
    max_iter : int
        Newton iterations allowed (a positive integer); the pseudo-transient
        fallback has 20× as many pseudo-time steps.
    method : {"auto", "newton", "transient"}
        ``"auto"``: Newton, then the pseudo-transient fallback where Newton
        fails; ``"newton"``: Newton only; ``"transient"``: the
        pseudo-transient continuation first (the operating point the
        transient from the start values reaches, even where Newton would
        converge to another one).

    Raises
    ------
    ConvergenceError
        With the residual norm and the worst equations by name.
    ModelError
        A bad ``tol``, ``max_iter``, input or guess (the message names it).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 0.0); u = m.input("u", 2.0)
    >>> m.ode(x, u - x**3)
    >>> round(ls.steady_state(m)["x"], 12)      # 2 ** (1/3), from x = 0 where the Jacobian vanishes
    1.259921049895

    Two stable points, y = ±1, and an unstable one, y = 0: from y = 0.5
    Newton's method jumps to the far one; the transient goes where the
    model itself would settle.

    >>> m2 = ls.Model("bistable"); y = m2.state("y", 0.5)
    >>> m2.ode(y, y - y**3)
    >>> round(ls.steady_state(m2, method="newton")["y"], 12)
    -1.0
    >>> op = ls.steady_state(m2, method="transient")
    >>> round(op["y"], 12), op.method
    (1.0, 'transient+newton')
    """
    tol = check_tolerance(tol, "tol", "steady_state")
    max_iter = check_budget(max_iter, "max_iter", "steady_state")
    if method not in _METHODS:
        raise ModelError(f"steady_state: `method` must be one of {', '.join(map(repr, _METHODS))}, got {method!r}"
                         + suggest(str(method), _METHODS))
    s = as_system(model, "steady_state")
    k = kernels(s)
    u = _input_vector(s, inputs)
    w = np.concatenate([s.x0, s.z0])
    names = list(s.x_names) + list(s.z_names)
    for name, val in check_mapping(guess, "guess", "steady_state", error=ModelError).items():
        if name not in names:
            raise ModelError(f"guess for {name!r}: not a state or algebraic variable of model {s.name!r}"
                             + suggest(name, names))
        w[names.index(name)] = _value(val, f"guess for {name!r}")
    p = s.p0
    if len(w) == 0:
        y = k.steady_sparse(w, u, p)[2]
        return OperatingPoint(w[:0], w[:0], u, p.copy(), np.zeros(0), y, s)

    sparse = newton_dense_or_sparse(len(w))

    def evaluate(W, rows):
        out = [k.steady_sparse(wk, u, p) for wk in W]
        R = np.stack([o[0] for o in out])
        if sparse:
            return R, [o[1] for o in out]
        return R, np.stack([o[1].toarray() for o in out])

    floor = np.where(w != 0, np.abs(w), 1.0)   # the sizes of the user's start values, for both methods

    def transient():
        tr = pseudo_transient(lambda v: k.steady_sparse(v, u, p)[:2], w, s.nx, handover=max(tol, 1e-6),
                              max_iter=20 * max_iter, floor=floor)
        if not tr.reached:      # a transient that does not settle gives Newton nothing to start from
            return tr, None
        return tr, newton(evaluate, tr.w[None, :], tol=tol, max_iter=max_iter, sparse=sparse, floor=floor)

    def not_finite_at_start(r):
        bad = [k.equations[i] for i in np.flatnonzero(~np.isfinite(r))] or ["the Jacobian"]
        return ConvergenceError(f"steady state of {s.name!r}: the equations are not finite at the start "
                                f"values ({', '.join(bad[:5])}); give start values where the model can be "
                                "evaluated")

    used, tr, status, hows = "newton", None, -1, []
    if method == "transient":
        r0, J0, _ = k.steady_sparse(w, u, p)
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(J0.data))):
            raise not_finite_at_start(r0)
    else:
        res = newton(evaluate, w[None, :], tol=tol, max_iter=max_iter, sparse=sparse, floor=floor)
        status, it = int(res.status[0]), int(res.iterations[0])
        r = res.R[0]
        if status == NONFINITE_START:
            raise not_finite_at_start(r)
        hows.append(f"after {it} Newton iterations: largest scaled residual {float(res.worst[0]):.3e}, largest "
                    f"residual {np.max(np.abs(r)):.3e}; worst: {failure_report(k.equations, res.scaled[0], r)}")
    if status != OK and method != "newton":
        tr, res2 = transient()
        if res2 is not None and int(res2.status[0]) == OK:
            res, status, used = res2, OK, "transient+newton"
        elif tr.reached:
            hows.append(f"the pseudo-transient continuation settled within {tr.worst:.3e} (scaled) in "
                        f"{tr.iterations} steps, but Newton's method did not converge from there")
        else:
            hows.append(f"the pseudo-transient continuation from the same start took {tr.iterations} steps over "
                        f"{tr.pseudo_time:.3g} s of pseudo-time and stopped at a largest scaled residual of "
                        f"{tr.worst:.3g}: the transient from the start values does not settle (the operating "
                        "point may be unstable, or not exist)")
    if status != OK:
        raise ConvergenceError(
            f"steady state of model {s.name!r} not found {'; '.join(hows)}. Give start values closer to "
            "the operating point (start= of the states and algebraic variables, or guess=)")
    it = int(res.iterations[0]) + (tr.iterations if tr is not None and used != "newton" else 0)
    w = res.W[0]
    nx = s.nx
    x, z = w[:nx], w[nx:]
    d = s.delay_values(x, z, u, p)  # constant history: each delay equals its expression
    y = k.steady_sparse(w, u, p)[2]
    return OperatingPoint(x.copy(), z.copy(), u.copy(), p.copy(), d, y, s, residual=float(res.worst[0]),
                          iterations=it, method=used)


_METHODS = ("auto", "newton", "transient")

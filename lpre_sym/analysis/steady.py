"""Operating points: the steady state of a model (delays are identities there).

The unknowns are the states and algebraic variables; the equations are
f = 0 and g = 0 with every delay symbol replaced by its own expression.
The steady-state procedure of the numerical core (:func:`lpre_sym.core.newton.steady`,
the same one :func:`lpre_sym.sweep` runs on every point of a grid) solves them:
the damped Newton iteration (:func:`lpre_sym.core.newton.newton`) on CasADi's
exact Jacobian, with a scale-free convergence test (each residual against the
size of the terms of its equation), so that pressures in Pa and flows in kg/s
mix. Where Newton's method fails from the start values, pseudo-transient
continuation (:func:`lpre_sym.core.newton.pseudo_transient`: the transient itself, in
linearly implicit Euler steps whose length grows into Newton's) takes the
model toward the operating point its dynamics settle to, and Newton finishes
from there.
"""

from __future__ import annotations

from typing import Mapping, Optional

import numpy as np

from ..core.kernels import kernels
from ..core.newton import NONFINITE_START, OK, failure_report, newton_dense_or_sparse, singular_directions, steady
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

    The procedure of :func:`lpre_sym.core.newton.steady` (the one
    :func:`lpre_sym.sweep` runs on every point, so a sweep point's steady
    state is this one's): the damped Newton iteration of
    :func:`lpre_sym.core.newton.newton` on CasADi's exact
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
        With the residual norm and the worst equations by name. Where the
        Jacobian is singular at the start values and where the iterations
        stopped (a state whose derivative does not depend on it, as a free
        integrator x' = u or a rotor whose torques do not depend on its
        speed), the message names the free variables and the equations
        that do not constrain them, and says what to fix.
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
    if method == "transient":
        r0, J0, _ = k.steady_sparse(w, u, p)
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(J0.data))):
            raise _not_finite_at_start(s, k, r0)
    res = steady(evaluate, w[None, :], s.nx, tol=tol, max_iter=max_iter, floor=floor, sparse=sparse, method=method)
    if res.first is not None and int(res.first.status[0]) == NONFINITE_START:
        raise _not_finite_at_start(s, k, res.first.R[0])
    if int(res.status[0]) != OK:
        raise _not_found(s, k, res, w, u, p, floor)
    used = "transient+newton" if res.by_transient[0] else "newton"
    it = int(res.iterations[0])
    w = res.W[0]
    nx = s.nx
    x, z = w[:nx], w[nx:]
    d = s.delay_values(x, z, u, p)  # constant history: each delay equals its expression
    y = k.steady_sparse(w, u, p)[2]
    return OperatingPoint(x.copy(), z.copy(), u.copy(), p.copy(), d, y, s, residual=float(res.worst[0]),
                          iterations=it, method=used)


_METHODS = ("auto", "newton", "transient")


def _not_finite_at_start(s, k, r) -> ConvergenceError:
    bad = [k.equations[i] for i in np.flatnonzero(~np.isfinite(r))] or ["the Jacobian"]
    return ConvergenceError(f"steady state of {s.name!r}: the equations are not finite at the start "
                            f"values ({', '.join(bad[:5])}); give start values where the model can be evaluated")


def _attempts(k, res) -> list:
    """What each attempt of a failed :func:`lpre_sym.core.newton.steady` (one point) did, for the message."""
    hows = []
    first, tr = res.first, res.transient
    if first is not None:
        r = first.R[0]
        hows.append(f"after {int(first.iterations[0])} Newton iterations: largest scaled residual "
                    f"{float(first.worst[0]):.3e}, largest residual {np.max(np.abs(r)):.3e}; worst: "
                    f"{failure_report(k.equations, first.scaled[0], r)}")
    if tr is not None and bool(tr.reached[0]):
        hows.append(f"the pseudo-transient continuation settled within {float(tr.worst[0]):.3e} (scaled) in "
                    f"{int(tr.iterations[0])} steps, but Newton's method did not converge from there")
    elif tr is not None:
        hows.append(f"the pseudo-transient continuation from the same start took {int(tr.iterations[0])} steps "
                    f"over {float(tr.pseudo_time[0]):.3g} s of pseudo-time and stopped at a largest scaled "
                    f"residual of {float(tr.worst[0]):.3g}: the transient from the start values does not settle "
                    "(the operating point may be unstable, or not exist)")
    return hows


def _not_found(s, k, res, w0, u, p, floor) -> ConvergenceError:
    """The error of a failed steady state: the attempts and, where the Jacobian is singular, the free
    variables and the equations that do not constrain them (:func:`_free`), computed only here."""
    attempts = "; ".join(_attempts(k, res))
    free, regular_end = _free(s, k, res, w0, u, p, floor)
    if free and not regular_end:
        return ConvergenceError(f"steady state of model {s.name!r} not found: {free} ({attempts})")
    return ConvergenceError(
        f"steady state of model {s.name!r} not found {attempts}{'; ' + free if free else ''}. Give start values "
        "closer to the operating point (start= of the states and algebraic variables, or guess=)")


def _free(s, k, res, w0, u, p, floor):
    """``(text, regular_end)``: what a singular Jacobian says about the failure ("" where it is regular at
    the start and where Newton's method stopped); ``regular_end`` where it is regular at some final iterate
    (so the singularity is the start's or a stationary point's, not a free variable's)."""
    r0, J0, _ = k.steady_sparse(w0, u, p)
    ends = [(res.first.W[0], res.first.J[0])] if res.first is not None else []
    if res.transient is not None:
        ends.append((res.transient.W[0], res.transient.J[0]))
    at_start = singular_directions(J0, w0, floor)
    at_ends = [singular_directions(J, W, floor) for W, J in ends]
    if at_start is None:
        sv = at_ends[0] if at_ends and res.first is not None else None
        if sv is None:
            return "", True
        return (f"Newton's method stopped where the Jacobian is singular ({_directions(s, k, sv)}): a stationary "
                "point of the residual, so the operating point may not exist, or lie beyond it", True)
    if any(sv is None for sv in at_ends):
        return (f"the Jacobian is singular at the start values ({_directions(s, k, at_start)}): start where the "
                "equations depend on those variables", True)
    return _free_text(s, k, at_start, r0, J0, w0, u, p, floor), False


def _directions(s, k, sv) -> str:
    """'free: a, b; unconstrained: ODE of a' for a :class:`~lpre_sym.core.newton.Singular`."""
    free = ", ".join(_largest(_names(s), sv.right)) or "?"
    return f"free: {free}; unconstrained: {', '.join(_largest(k.equations, sv.left)) or '?'}"


def _names(s) -> list:
    return list(s.x_names) + list(s.z_names)


def _largest(names, vectors, k: int = 4) -> list:
    """The names of the largest components of a set of null vectors (their root sum of squares)."""
    weight = np.sqrt(np.sum(np.abs(np.atleast_2d(vectors)) ** 2, axis=0))
    if not weight.size or not np.max(weight) > 0:
        return []
    order = [i for i in np.argsort(-weight, kind="stable") if weight[i] >= 0.3 * np.max(weight)]
    return [names[i] for i in order[:k]]


def _free_text(s, k, sv, r0, J0, w0, u, p, floor) -> str:
    """"'x' has no steady state: its ODE does not depend on 'x' …; give 'x' a reference value …" for a
    Jacobian singular at the start values and wherever the iterations went."""
    free = _largest(_names(s), sv.right)
    eqs = _largest(k.equations, sv.left)
    one = len(free) == 1
    who = ", ".join(repr(n) for n in free) or "the unknowns"   # (no zero column found above the SVD's size)
    rank = f"rank {sv.rank} of {sv.n}" if sv.rank is not None else f"{sv.n} unknowns: {sv.checked}"
    size = np.maximum(np.abs(w0), floor)
    rs = np.abs(J0) @ size
    rs = np.where(np.isfinite(rs) & (rs > 0), rs, 1.0)
    # (the first) combination of the equations that no unknown moves
    comb = sv.left[0] / rs if len(sv.left) else np.zeros(len(r0))
    stuck = float(comb @ r0)
    at = f"{float(r0[k.equations.index(eqs[0])]):.3g}" if len(eqs) == 1 else f"{stuck:.3g} (scaled)"
    if one and eqs == [f"ODE of {free[0]}"]:
        why = f"its ODE does not depend on {who}" + (f" and stays at {at} whatever {who} is" if stuck else "")
    else:
        why = (f"the equations do not depend on {who}"
               + (f", and no unknown changes {' and '.join(eqs)}" if eqs else "")
               + (f", which {'stays' if len(eqs) == 1 else 'together stay'} at {at}" if stuck else ""))
    return (f"{who} {'has' if one else 'have'} no steady state: {why} (the Jacobian is singular, {rank}, at the "
            f"start values and where the iterations stopped); give {who} a reference value (an input or equation "
            f"that closes a loop on {'it' if one else 'them'}), {_balance(s, comb, stuck, w0, u, p)}or fix {who} "
            "as a parameter")


def _balance(s, comb, stuck, w0, u, p) -> str:
    """'make the input u steady (u = 0 balances it), ' for the input that moves the unconstrained
    combination most (one linear step from its value), or '' where no input moves it."""
    if not s.nu or not stuck:
        return ""
    import casadi as ca

    f, g, _ = s.undelayed()
    ru = ca.Function("r_u", [s.x, s.z, s.u, s.p], [ca.jacobian(ca.vertcat(f, g), s.u)])
    du = comb @ np.asarray(ru(w0[:s.nx], w0[s.nx:], u, p).full())
    effect = np.abs(du) * np.maximum(np.abs(u), 1.0)
    if not np.isfinite(effect).all() or not np.max(effect) > 0:
        return ""
    j = int(np.argmax(effect))
    value = float(u[j] - stuck / du[j])
    return f"make the input {s.u_names[j]!r} steady ({s.u_names[j]} = {value:.6g} balances it), "

"""Operating points: the steady state of a model (delays are identities there).

The unknowns are the states and algebraic variables; the equations are
f = 0 and g = 0 with every delay symbol replaced by its own expression.
A damped Newton iteration on CasADi's exact Jacobian solves them; the
convergence test is scale-free (each residual against the size of the
terms of its equation), so that pressures in Pa and flows in kg/s mix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Mapping, Optional

import casadi as ca
import numpy as np

from .errors import ConvergenceError, ModelError
from .model import Model, System, _suggest

__all__ = ["steady_state", "OperatingPoint"]


@dataclass
class OperatingPoint:
    """A steady state: values of every variable by name.

    Attributes
    ----------
    x, z, u, p, d, y : numpy.ndarray
        States, algebraic variables, inputs, parameters, delay values (equal
        to their expressions at steady state), outputs.
    system : System
        The frozen model the point belongs to.
    residual : float
        The largest scaled residual at the solution.
    iterations : int
        Newton iterations used.
    """

    x: np.ndarray
    z: np.ndarray
    u: np.ndarray
    p: np.ndarray
    d: np.ndarray
    y: np.ndarray
    system: System
    residual: float = 0.0
    iterations: int = 0
    values: Dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        s = self.system
        for names, arr in ((s.x_names, self.x), (s.z_names, self.z), (s.u_names, self.u),
                           (s.p_names, self.p), (s.d_names, self.d), (s.y_names, self.y)):
            for n, v in zip(names, arr):
                self.values[n] = float(v)

    def __getitem__(self, name: str) -> float:
        try:
            return self.values[name]
        except KeyError:
            raise KeyError(f"{name!r} is not a variable of model {self.system.name!r}"
                           + _suggest(name, self.values)) from None

    def __contains__(self, name):
        return name in self.values

    def keys(self):
        return self.values.keys()

    def as_dict(self) -> Dict[str, float]:
        return dict(self.values)

    def __repr__(self):
        items = ", ".join(f"{k}={v:.6g}" for k, v in list(self.values.items())[:8])
        more = "" if len(self.values) <= 8 else ", …"
        return f"<OperatingPoint of {self.system.name!r}: {items}{more}>"

    def _repr_html_(self) -> str:
        import html

        s = self.system
        units = getattr(s, "units", {}) or {}
        rows = []
        for kind, names in (("state", s.x_names), ("algebraic", s.z_names), ("input", s.u_names),
                            ("output", s.y_names), ("delay", s.d_names), ("parameter", s.p_names)):
            for n in names:
                rows.append(f"<tr><td>{html.escape(n)}</td><td>{kind}</td><td>{self.values[n]:.10g}</td>"
                            f"<td>{html.escape(units.get(n) or '')}</td></tr>")
        return (f"<div><b>OperatingPoint</b> of {html.escape(s.name)} (residual {self.residual:.2g}, "
                f"{self.iterations} iterations)<table><thead><tr><th>name</th><th>kind</th><th>value</th>"
                f"<th>unit</th></tr></thead><tbody>{''.join(rows)}</tbody></table></div>")


def _input_vector(s: System, inputs: Optional[Mapping[str, float]]) -> np.ndarray:
    u = s.u0.copy()
    for name, val in (inputs or {}).items():
        if name not in s.u_names:
            raise ModelError(f"{name!r} is not an input of model {s.name!r} (inputs: "
                             f"{', '.join(s.u_names) or 'none'})" + _suggest(name, s.u_names))
        u[s.u_names.index(name)] = _value(val, f"input {name!r}")
    return u


def _value(val, what: str) -> float:
    try:
        v = float(val)
    except (TypeError, ValueError):
        raise ModelError(f"{what}: expected a number, got {val!r}") from None
    if not np.isfinite(v):
        raise ModelError(f"{what}: value {v} is not finite; give a finite number")
    return v


def _functions(s: System):
    """CasADi functions of the undelayed residual, built once per frozen system."""
    def build():
        f, g, y = s.undelayed()
        w = ca.vertcat(s.x, s.z)
        r = ca.vertcat(f, g)
        return {"F": ca.Function("ss_res", [w, s.u, s.p], [r, ca.jacobian(r, w), y]),
                "names": [f"ODE of {n}" for n in s.x_names] + [f"equation {n}" for n in s.g_names]}
    return s.cached("steady", build)


def steady_state(model, *, inputs: Optional[Mapping[str, float]] = None, guess: Optional[Mapping[str, float]] = None,
                 tol: float = 1e-10, max_iter: int = 100) -> OperatingPoint:
    """The steady state of ``model`` with its inputs held at their values.

    Parameters
    ----------
    model : Model or System
    inputs : dict, optional
        Input values overriding the declared ones.
    guess : dict, optional
        Start values overriding the declared starts (states, algebraics).
    tol : float
        Scaled residual tolerance.
    max_iter : int
        Newton iterations allowed.

    Raises
    ------
    ConvergenceError
        With the residual norm and the worst equations by name.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 0.0); u = m.input("u", 2.0)
    >>> m.ode(x, u - x**3)
    >>> round(ls.steady_state(m)["x"], 12)
    1.25992104989
    """
    s = model.system() if isinstance(model, Model) else model
    c = _functions(s)
    u = _input_vector(s, inputs)
    w = np.concatenate([s.x0, s.z0])
    names = list(s.x_names) + list(s.z_names)
    for name, val in (guess or {}).items():
        if name not in names:
            raise ModelError(f"guess for {name!r}: not a state or algebraic variable of model {s.name!r}"
                             + _suggest(name, names))
        w[names.index(name)] = _value(val, f"guess for {name!r}")
    n = len(w)
    if n == 0:
        y = np.array(c["F"](w, u, s.p0)[2]).ravel()
        return OperatingPoint(w[:0], w[:0], u, s.p0.copy(), np.zeros(0), y, s)

    def evaluate(w):
        r, J, _ = c["F"](w, u, s.p0)
        return np.array(r).ravel(), np.array(J)

    # the size of each unknown: its value, else its start value, else 1 (a variable whose
    # steady value is exactly 0, e.g. a velocity, must not make its equation unscalable)
    w_start = w.copy()

    def row_scale(J, w):
        size = np.maximum(np.abs(w), np.abs(w_start))
        size = np.where(size > 0, size, 1.0)
        scale = np.abs(J) @ size
        return np.where(scale > 0, scale, 1.0)

    def scaled(r, J, w):
        return np.abs(r) / row_scale(J, w)

    r, J = evaluate(w)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        bad = [c["names"][i] for i in np.flatnonzero(~np.isfinite(r))] or ["the Jacobian"]
        raise ConvergenceError(f"steady state of {s.name!r}: the equations are not finite at the start values "
                               f"({', '.join(bad[:5])}); give start values where the model can be evaluated")
    merit_scale = row_scale(J, w)   # fixed weights for the line search

    def merit(r):
        with np.errstate(over="ignore"):  # a huge trial residual is just rejected (inf), not a warning
            return np.linalg.norm(r / merit_scale)

    it = 0
    ok = True
    for it in range(1, max_iter + 1):
        if np.max(scaled(r, J, w)) <= tol:
            it -= 1
            break
        try:
            dw = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            dw = np.linalg.lstsq(J, -r, rcond=None)[0]
        if not np.all(np.isfinite(dw)):
            break
        # damped Newton: halve the step until the weighted residual decreases
        m0 = merit(r)
        lam = 1.0
        while True:
            w_try = w + lam * dw
            r_try, J_try = evaluate(w_try)
            ok = bool(np.all(np.isfinite(r_try)) and np.all(np.isfinite(J_try)))
            if ok and (merit(r_try) <= (1 - 1e-4 * lam) * m0 or lam < 1e-4):
                break
            lam *= 0.5
            if lam < 1e-8:
                break
        if not ok:
            break
        w, r, J = w_try, r_try, J_try
        if np.all(np.abs(lam * dw) <= 1e-14 * (np.abs(w) + 1e-300)):
            break
    # polish: Newton converges quadratically, so a step or two more reaches rounding level
    for _ in range(2):
        if not ok or not np.max(scaled(r, J, w)) <= tol:
            break
        try:
            w_try = w + np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            break
        r_try, J_try = evaluate(w_try)
        if not (np.all(np.isfinite(r_try)) and merit(r_try) < merit(r)):
            break
        w, r, J = w_try, r_try, J_try
    res = scaled(r, J, w)
    worst = float(np.max(res))
    if not np.isfinite(worst) or worst > max(tol, 1e-8):
        order = np.argsort(-np.nan_to_num(res, nan=np.inf))[:3]
        detail = ", ".join(f"{c['names'][i]} (scaled residual {res[i]:.2e})" for i in order)
        raise ConvergenceError(
            f"steady state of model {s.name!r} not found after {it} Newton iterations: largest scaled residual "
            f"{worst:.3e}, largest residual {np.max(np.abs(r)):.3e}; worst: {detail}. Give start values closer to "
            "the operating point (start= of the states and algebraic variables, or guess=)")
    nx = s.nx
    x, z = w[:nx], w[nx:]
    d = s.delay_values(x, z, u, s.p0)  # constant history: each delay equals its expression
    y = np.array(c["F"](w, u, s.p0)[2]).ravel()
    return OperatingPoint(x.copy(), z.copy(), u.copy(), s.p0.copy(), d, y, s, residual=worst, iterations=it)

"""Transients with linear multistep methods: Adams–Bashforth, implicit Euler, trapezoid, BDF2.

A k-step method ``Σ_j α_j x_{n+j} = h Σ_j β_j f_{n+j}`` needs the k − 1
points before the current one.  Paper 2 (Nei, 2022) stresses what that
costs: a *starting procedure* at every start from a steady state, and again
whenever a moving element leaves or reaches a stop, because the history
before the switch belongs to other equations.  Here one step is a CasADi
Function of the augmented state

    ``a = (x_n, x_{n-1}, …, x_{n-k+1}, f_{n-1}, …, f_{n-k+1}, z_n, c)``

with ``c`` the number of valid points.  While ``c < k`` the starter (RK4 by
default, the method's :attr:`~lpre_sym.methods.LinearMultistep.starter`)
takes the step.  A state that reaches a stop sets ``c = 1``; while it rests
there its derivative in the history is 0 (the trajectory does not move);
the step in which it leaves the stop (a kink of the solution) is the
starter's, and the history restarts from there.
The two branches are separate Functions chosen per step by
``casadi.Function.conditional``, so a starter step costs its own
right-hand-side evaluations and an Adams step one; the run is a ``mapaccum``
per chunk, with no Python per step.

Implicit methods solve ``x − hβ_k f(x, z) = known``, ``g(x, z) = 0`` for the
new point with Newton iterations unrolled in the graph (``newton_iters``,
started from the explicit Euler predictor); ``status == 1`` marks a step
whose last Newton increment was above ``newton_tol``.
"""

from __future__ import annotations

import math
import warnings
from typing import List

import casadi as ca
import numpy as np

from ._numerics import kernels
from .errors import DelayError, LpreWarning, SimulationError, SpecError
from .methods import ButcherTableau, LinearMultistep, method as _method

__all__ = ["multistep_stepper", "MultistepStepper", "simulate_multistep"]

_INF = float("inf")
_CHUNK = 2000


class MultistepStepper:
    """One step of a linear multistep method with its starter, as CasADi Functions.

    Attributes
    ----------
    step : casadi.Function
        ``step(a, u, p) -> (a_next, z_next, y_next, status, starter)``; ``u`` is
        the (nu, 3) matrix of inputs at ``t_n``, ``t_n + h/2``, ``t_n + h``;
        ``starter`` is 1 where the starter took the step.
    method : LinearMultistep
    starter : ButcherTableau
    h : float
    na : int
        Size of the augmented state.
    """

    def __init__(self, s, lmm: LinearMultistep, h, *, newton_iters=4, newton_tol=1e-8):
        self.system, self.method, self.h = s, lmm, float(h)
        self.starter = _method(lmm.starter)
        self.newton_iters, self.newton_tol = int(newton_iters), float(newton_tol)
        k, nx, nz = lmm.steps, s.nx, s.nz
        self.na = k * nx + (k - 1) * nx + nz + 1
        self._build()

    # -- pieces ---------------------------------------------------------------
    def _build(self):
        s, lmm, h = self.system, self.method, self.h
        k, nx, nz, nu = lmm.steps, s.nx, s.nz, s.nu
        Ff = ca.Function("f", [s.x, s.z, s.u, s.p], [s.f])
        Fy_core = kernels(s).outputs            # (x, z, u, p, d): no delays here, d is empty

        def Fy(x, z, u, p_):
            return Fy_core(x, z, u, p_, ca.MX(0, 1))
        G = ca.Function("g", [s.x, s.z, s.u, s.p], [s.g, ca.jacobian(s.g, s.z)]) if nz else None
        flags: List = []

        def solve_z(x, zg, u, p):
            z = zg
            if not nz:
                return z
            dz = ca.MX.zeros(nz)
            for _ in range(self.newton_iters):
                r, J = G(x, z, u, p)
                dz = ca.solve(J, r)
                z = z - dz
            flags.append(ca.mmax(ca.fabs(dz) - self.newton_tol * (1 + ca.fabs(z))) > 0)
            return z

        a = ca.MX.sym("a", self.na)
        U = ca.MX.sym("u", nu, 3)
        p = ca.MX.sym("p", s.np_)
        X = [a[j * nx:(j + 1) * nx] for j in range(k)]                 # x_n, x_{n-1}, …
        off = k * nx
        Fp = [a[off + j * nx: off + (j + 1) * nx] for j in range(k - 1)]  # f_{n-1}, …
        zn = a[off + (k - 1) * nx: off + (k - 1) * nx + nz] if nz else ca.MX(0, 1)
        u0, uh, u1 = U[:, 0], U[:, 1], U[:, 2]
        xn = X[0]
        fn = Ff(xn, zn, u0, p)
        # at a stop the trajectory rests: its derivative there is 0, not f; leaving a stop is a kink
        # in the solution, so that step is the starter's (paper 2: a start from a steady state)
        fn, departing = _at_stops(xn, fn, s.limits)
        c = ca.if_else(departing, 1, a[self.na - 1])

        # the starter: one explicit Runge–Kutta step
        tab = self.starter
        ucol = {0.0: u0, 0.5: uh, 1.0: u1}
        stages = [fn]
        zi = zn
        del flags[:]
        for i in range(1, tab.stages):
            xi = xn
            for j in range(i):
                aij = float(tab.A[i, j])
                if aij != 0.0:
                    xi = xi + (aij * h) * stages[j]
            ui = ucol[float(tab.c[i])]
            zi = solve_z(xi, zi, ui, p)
            stages.append(Ff(xi, zi, ui, p))
        x_start = xn
        for bi, Ki in zip(tab.b, stages):
            if float(bi) != 0.0:
                x_start = x_start + (float(bi) * h) * Ki
        start_flags = list(flags)
        del flags[:]
        z_start = solve_z(x_start, zi, u1, p)
        start_flags += flags

        # the multistep formula
        al, be = lmm.alpha, lmm.beta
        xs = [X[k - 1 - j] for j in range(k)]          # x_{n-k+1+j}, j = 0 … k-1
        fs = [Fp[k - 2 - j] for j in range(k - 1)] + [fn]
        known = 0
        for j in range(k):
            if al[j] != 0.0:
                known = known - float(al[j]) * xs[j]
            if be[j] != 0.0:
                known = known + (float(be[j]) * h) * fs[j]
        del flags[:]
        if lmm.implicit:
            hb = float(be[k]) * h
            w = ca.SX.sym("w", nx + nz)
            kn = ca.SX.sym("kn", nx)
            xw, zw = w[:nx], w[nx:]
            fw = ca.substitute([s.f, s.g], [s.x, s.z], [xw, zw]) if nz else [ca.substitute(s.f, s.x, xw), ca.SX(0, 1)]
            R = ca.vertcat(xw - hb * fw[0] - kn, fw[1])
            Fr = ca.Function("newton", [w, kn, s.u, s.p], [R, ca.jacobian(R, w)])
            wv = ca.vertcat(xn + h * fn, zn)               # Euler predictor
            dw = ca.MX.zeros(nx + nz)
            for _ in range(self.newton_iters):
                r, J = Fr(wv, known, u1, p)
                dw = ca.solve(J, r)
                wv = wv - dw
            flags.append(ca.mmax(ca.fabs(dw) - self.newton_tol * (1 + ca.fabs(wv))) > 0)
            x_lmm, z_lmm = wv[:nx], (wv[nx:] if nz else ca.MX(0, 1))
        else:
            x_lmm = known
            z_lmm = solve_z(x_lmm, zn, u1, p)
        lmm_flags = list(flags)

        def branch(name, x_new, z_new, fl, is_start):
            y_new = Fy(x_new, z_new, u1, p)
            allv = ca.vertcat(*[v for v in (x_new, z_new, y_new) if v.numel()])
            finite = (ca.sum1(ca.fabs(allv) < _INF) >= allv.numel()) if allv.numel() else ca.MX(1)
            bad = ca.MX(0)
            for f in fl:
                bad = ca.fmax(bad, f)
            status = ca.if_else(finite, bad, 2)
            # limits after the finiteness check; a switch of the active set restarts the history
            x_cl, arrived = _clamp(x_new, xn, s.limits)
            if x_cl is not x_new:
                y_new = Fy(x_cl, z_new, u1, p)
            c_new = ca.if_else(arrived, 1, ca.fmin(c + 1, k))
            parts = [x_cl] + X[:k - 1] + ([fn] + Fp[:k - 2] if k > 1 else []) + [z_new, c_new]
            return ca.Function(name, [a, U, p],
                               [ca.vertcat(*parts), z_new, y_new, status, ca.MX(1 if is_start else 0)])

        f_start = branch("starter", x_start, z_start, start_flags, True)
        f_lmm = branch(lmm.name.replace("-", "_"), x_lmm, z_lmm, lmm_flags, False)
        sw = ca.Function.conditional("switch", [f_start], f_lmm)
        idx = ca.if_else(c < k - 0.5, 0, 1)
        outs = sw(idx, a, U, p)
        self.step = ca.Function("multistep", [a, U, p], outs, ["a", "u", "p"],
                                ["a_next", "z_next", "y_next", "status", "starter"])
        self._y = lambda x, z, u, p_: kernels(s).outputs(x, z, u, p_, np.zeros(0))

    def initial(self, x0, z0):
        """The augmented state at the start: only the current point is valid (c = 1)."""
        s, k = self.system, self.method.steps
        a = np.zeros(self.na)
        a[:s.nx] = x0
        a[k * s.nx + (k - 1) * s.nx: k * s.nx + (k - 1) * s.nx + s.nz] = z0
        a[-1] = 1.0
        return a


def _at_stops(xn, fn, limits):
    """(f with 0 for states resting at a stop, whether a state leaves its stop in this step)."""
    if not limits:
        return fn, ca.MX(0)
    parts = [fn[i] for i in range(fn.numel())]
    departing = ca.MX(0)
    for i, lo, hi in limits:
        rest = ca.MX(0)
        if math.isfinite(lo):
            rest = ca.logic_or(rest, ca.logic_and(xn[i] <= lo, parts[i] <= 0))
            departing = ca.logic_or(departing, ca.logic_and(xn[i] <= lo, parts[i] > 0))
        if math.isfinite(hi):
            rest = ca.logic_or(rest, ca.logic_and(xn[i] >= hi, parts[i] >= 0))
            departing = ca.logic_or(departing, ca.logic_and(xn[i] >= hi, parts[i] < 0))
        parts[i] = ca.if_else(rest, 0, parts[i])
    return ca.vertcat(*parts), departing


def _clamp(x_new, x_old, limits):
    """Clamp to the limits; also whether a state reached a stop it was not at."""
    if not limits:
        return x_new, ca.MX(0)
    parts = [x_new[i] for i in range(x_new.numel())]
    arrived = ca.MX(0)
    for i, lo, hi in limits:
        v = parts[i]
        if math.isfinite(lo):
            arrived = ca.logic_or(arrived, ca.logic_and(v < lo, x_old[i] > lo))
            v = ca.fmax(v, lo)
        if math.isfinite(hi):
            arrived = ca.logic_or(arrived, ca.logic_and(v > hi, x_old[i] < hi))
            v = ca.fmin(v, hi)
        parts[i] = v
    return ca.vertcat(*parts), arrived


def multistep_stepper(system, method, h, *, newton_iters=4, newton_tol=1e-8) -> MultistepStepper:
    """Build the step of a linear multistep method (see the module docstring).

    Parameters
    ----------
    system : System or Model
        Without delays (approximate them first).
    method : str or LinearMultistep
    h : float

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("lag"); x = m.state("x", 1.0); m.ode(x, -x)
    >>> st = multistep_stepper(m, "ab2", 0.1)
    >>> st.na    # x_n, x_{n-1}, f_{n-1}, c
    4
    """
    s = system.system() if hasattr(system, "system") and callable(system.system) else system
    lmm = _method(method)
    if not isinstance(lmm, LinearMultistep):
        raise SpecError(f"{lmm.name!r} is not a multistep method; lpre_sym.stepper.build_stepper builds "
                        "Runge–Kutta steps")
    if s.nd:
        raise DelayError(f"model {s.name!r} has delays ({', '.join(s.d_names)}): the multistep method "
                         f"{lmm.name!r} runs delay-free models only; pass delays=SPEC (e.g. delays='pade:4') "
                         "or use a Runge–Kutta method, which keeps exact delays")
    starter = _method(lmm.starter)
    if not isinstance(starter, ButcherTableau) or not set(float(c) for c in starter.c) <= {0.0, 0.5, 1.0}:
        raise SpecError(f"the starter {lmm.starter!r} of {lmm.name!r} must be an explicit Runge–Kutta method "
                        "with stage times 0, h/2 and h")
    iters = int(newton_iters)
    if iters < 1:
        raise SpecError(f"`newton_iters` must be a positive integer; got {newton_iters!r}")
    return MultistepStepper(s, lmm, h, newton_iters=iters, newton_tol=newton_tol)


def simulate_multistep(s, mname, h, ins, x0, z0, u0, p, t0, t_end, t_out, *, newton_iters, newton_tol,
                       notes, names, sample, result_type):
    """The fixed-step run of :func:`lpre_sym.simulate.simulate` for multistep methods."""
    stepper = multistep_stepper(s, mname, h, newton_iters=newton_iters, newton_tol=newton_tol)
    lmm = stepper.method
    n_steps = int(math.ceil((t_end - t0) / h - 1e-9))
    if abs(n_steps * h - (t_end - t0)) > 1e-9 * max(1.0, abs(t_end)):
        notes.append(f"t_end - t0 = {t_end - t0:g} is not a multiple of h = {h:g}: the run ends at "
                     f"t = {t0 + n_steps * h:.12g}")
    tk = t0 + h * np.arange(n_steps)
    # inputs at t_n, t_n + h/2, t_n + h: rows of the (nu, 3) matrix side by side, step after step
    if s.nu:
        cols = [np.vstack([sample(inp, tk + c * h) for inp in ins]) for c in (0.0, 0.5, 1.0)]
        Um = np.stack(cols, axis=2).reshape(s.nu, n_steps * 3)   # (nu, [step0: c0 c1 c2, step1: …])
    else:
        Um = np.zeros((0, n_steps * 3))
    a = stepper.initial(x0, z0)
    n_in = max(1, min(n_steps, _CHUNK))
    cache = stepper.__dict__.setdefault("_chunks", {})
    A, Z, Y, S, ST = [], [], [], [], []
    done = 0
    while done < n_steps:
        n = min(n_in, n_steps - done)
        if n not in cache:
            cache[n] = stepper.step.mapaccum("steps", n, 1)
        with np.errstate(all="ignore"):
            Ac, Zc, Yc, Sc, STc = cache[n](a, Um[:, 3 * done: 3 * (done + n)], p)
        Ac = np.array(Ac, float).reshape(stepper.na, n, order="F")
        A.append(Ac)
        Z.append(np.array(Zc, float).reshape(s.nz, n, order="F") if s.nz else np.zeros((0, n)))
        Y.append(np.array(Yc, float).reshape(s.ny, n, order="F") if s.ny else np.zeros((0, n)))
        S.append(np.array(Sc, float).ravel())
        ST.append(np.array(STc, float).ravel())
        a = Ac[:, -1]
        done += n
        if np.any(S[-1] >= 2):
            break
    Aall = np.hstack(A)
    X = np.hstack([x0[:, None], Aall[:s.nx]])
    Zs = np.hstack([z0[:, None], np.hstack(Z)])
    y0 = np.array(stepper._y(x0, z0, u0, p), float).ravel() if s.ny else np.zeros(0)
    Ys = np.hstack([y0[:, None], np.hstack(Y)])
    status = np.concatenate(S)
    starter = np.concatenate(ST)
    n_done = status.size
    t = t0 + h * np.arange(n_done + 1)
    uvals = np.vstack([sample(inp, t) for inp in ins]) if s.nu else np.zeros((0, n_done + 1))
    n_start = int(starter.sum())
    evals_lmm = (1 + (newton_iters if lmm.implicit else 0))
    cost = {"steps": n_done, "rhs_evals": n_start * stepper.starter.stages + (n_done - n_start) * evals_lmm,
            "rejected": 0, "starter_steps": n_start}
    restarts = int(starter.size > 0 and starter[0] > 0) + int(np.count_nonzero(np.diff(starter) > 0))
    notes.append(f"{lmm.label}: {n_start} starter step(s) with {stepper.starter.label}"
                 + (f" ({restarts} start(s): the first, then after a stop was reached or left)" if restarts > 1 else ""))

    def build(upto):
        return s.by_name(X, Zs, Ys, uvals, upto)

    bad = np.flatnonzero(status >= 2)
    if bad.size:
        k = int(bad[0])
        col = k + 1
        part = result_type(t[:col], build(col), names, {**cost, "steps": k}, mname, h, notes, status[:k], s.name)
        raise SimulationError(
            f"model {s.name!r}: the transient became non-finite at t = {t[col]:.6g} (step {k + 1} of {n_steps}, "
            f"method {mname}, h = {h:g}); check the step against lpre_sym.methods.step_advice(..., "
            f"method={mname!r}) and the model's domain; the result up to there is in the exception's .result",
            part)
    nb = int(np.count_nonzero(status == 1))
    if nb:
        first = float(t[int(np.flatnonzero(status == 1)[0]) + 1])
        msg = (f"the {newton_iters} Newton iterations of {lmm.label} did not converge in {nb} step(s) "
               f"(first at t = {first:.6g}); raise newton_iters or reduce h")
        notes.append(msg)
        warnings.warn(f"model {s.name!r}: {msg}", LpreWarning, stacklevel=3)
    vals = build(n_done + 1)
    if t_out is not None:
        vals = {n: np.interp(t_out, t, v) for n, v in vals.items()}
        if not np.allclose((t_out - t0) / h, np.round((t_out - t0) / h), atol=1e-9):
            notes.append("t_out is off the step grid: values linearly interpolated between steps")
        t = t_out
    res = result_type(t, vals, names, cost, mname, h, notes, status, s.name)
    return res

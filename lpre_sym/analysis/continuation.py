"""Pseudo-arclength continuation: the one driver, and :func:`lpre_sym.continuation` of equilibria.

The driver :func:`follow` continues the solution curve of G(y) = 0, G: R^{m+1} → R^m, from a point:
the tangent t spans the null space of G_y (the bordered system [G_y; t_prev^T] t = [0; 1]), the
predictor steps h along it, the corrector is Newton on [G(y); t·(y − y_pred)] = 0 (the unknowns
scaled by a fixed diagonal, so a state in MPa and a delay in ms weigh alike), and the step adapts
to the corrector's iterations and to the angle between consecutive tangents. It turns at folds
(the arclength, not the parameter, advances), ends on the boundary of a box of coordinates (the
last point solved with that coordinate fixed at the bound) and detects a curve that closes.
The point types and their defining systems are in :mod:`lpre_sym.analysis.bifurcation`; the
same driver continues equilibria here and Hopf and zero-root curves in
:mod:`lpre_sym.analysis.chart`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from ..core.kernels import kernels
from ..core.validate import check_bool, check_int, check_real
from ..errors import ConvergenceError, LpreError, SpecError, UnknownNameError, suggest
from ..model import as_system
from ..results.branch import Branch, BranchEvent
from ..results.operating_point import OperatingPoint
from .bifurcation import (EquilibriumSystem, defining, hopf_start, newton_solve, trivial, zero_start)
from .certificate import stability
from .determinant import _Det
from .linear import DelayedLinearization, _as_op
from .lyapunov import first_lyapunov
from .periodic import orbit_branch
from .spectrum import exact_spectrum

__all__ = ["continuation", "follow", "Followed"]

#: events are located to this step of Newton on their defining system (relative)
EVENT_TOL = 1e-12


# ---------------------------------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------------------------------

class Followed:
    """What :func:`follow` returns: the points ``Y`` (k, m+1), tangents ``T``, why it stopped
    (``"boundary"``, ``"closed"``, ``"points"``, ``"step"``)."""

    def __init__(self, Y, T, reason):
        self.Y, self.T, self.reason = np.asarray(Y), np.asarray(T), reason


def _tangent(J, t_prev):
    A = np.vstack([J, t_prev[None]])
    b = np.zeros(A.shape[0])
    b[-1] = 1.0
    try:
        t = np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        t = np.linalg.lstsq(A, b, rcond=None)[0]
    return t / np.linalg.norm(t)


def _null_tangent(J):
    _, _, Vh = np.linalg.svd(J)
    return Vh[-1]


def _correct(fun, scale, y_pred, row, value, tol, max_iter=8):
    """Newton on [G(y); row·(y/scale) − value] from y_pred; (y, converged, iterations)."""
    y = y_pred.copy()
    for it in range(1, max_iter + 1):
        G, J = fun(y)
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(J))):
            return y, False, it
        A = np.vstack([J * scale[None], row[None]])
        b = -np.concatenate([G, [row @ (y / scale) - value]])
        try:
            dyh = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            dyh = np.linalg.lstsq(A, b, rcond=None)[0]
        y = y + dyh * scale
        if np.max(np.abs(dyh)) <= tol:
            return y, True, it
    return y, False, max_iter


def follow(fun: Callable, y0, direction, scale, *, bounds: Sequence[Tuple[int, float, float]] = (),
           h0: float = 0.02, h_max: float = 0.1, h_min: float = 1e-7, max_points: int = 400,
           tol: float = 1e-11, closed: bool = True) -> Followed:
    """Continue the curve G(y) = 0 from the solution ``y0`` (see the module docstring).

    ``direction`` (a vector, scaled coordinates) orients the first tangent; ``bounds`` are
    (index, lo, hi) of the box the curve is followed in; the scaled step h (arclength in
    ``y/scale``) starts at ``h0`` and stays in [h_min, h_max].
    """
    scale = np.asarray(scale, float)
    y = np.asarray(y0, float).copy()
    _, J = fun(y)
    t = _null_tangent(J * scale[None])
    if t @ np.asarray(direction, float) < 0:
        t = -t
    Y, T = [y.copy()], [t.copy()]
    h = h0
    reason = "points"
    while len(Y) < max_points:
        y_pred = y + h * t * scale
        y_new, ok, its = _correct(fun, scale, y_pred, t, t @ (y_pred / scale), tol)
        t_new = None
        if ok:
            _, J = fun(y_new)
            t_new = _tangent(J * scale[None], t)
            ok = float(t_new @ t) > math.cos(0.3) and np.linalg.norm((y_new - y_pred) / scale) < 0.5 * h + 1e-12
        if not ok:
            h *= 0.5
            if h < h_min:
                reason = "step"
                break
            continue
        out = [(i, lo if y_new[i] < lo else hi) for i, lo, hi in bounds if not lo <= y_new[i] <= hi]
        if out:
            i, b = out[0]
            row = np.zeros(y.size)
            row[i] = 1.0
            frac = (b - y[i]) / (y_new[i] - y[i])
            y_b, ok_b, _ = _correct(fun, scale, y + frac * (y_new - y), row, b / scale[i], tol, 12)
            if ok_b:
                _, J = fun(y_b)
                Y.append(y_b)
                T.append(_tangent(J * scale[None], t))
            reason = "boundary"
            break
        Y.append(y_new)
        T.append(t_new)
        if closed and len(Y) > 4 and np.linalg.norm((y_new - Y[0]) / scale) < 0.75 * h and t_new @ T[0] > 0.5:
            Y.append(Y[0].copy())
            T.append(T[0].copy())
            reason = "closed"
            break
        y, t = y_new, t_new
        h = min(h * 1.4, h_max) if its <= 3 else (h * 0.7 if its >= 6 else h)
    return Followed(Y, T, reason)


# ---------------------------------------------------------------------------------------------------
# the linearisation at a branch point (the system's own kernels: no model is rebuilt)
# ---------------------------------------------------------------------------------------------------

def point_linearization(s, w, u, p) -> DelayedLinearization:
    """The :class:`DelayedLinearization` of System ``s`` at the equilibrium w = [x; z] with parameters p."""
    k = kernels(s)
    x, z = np.asarray(w[:s.nx], float), np.asarray(w[s.nx:s.nx + s.nz], float)
    d = s.delay_values(x, z, u, p)
    y = np.asarray(k.outputs(x, z, u, p, d).full()).ravel()
    op = OperatingPoint(x, z, np.asarray(u, float), np.asarray(p, float), d, y, s)
    B = k.block_values(x, z, u, p, d)
    for key, v in B.items():
        if not np.all(np.isfinite(v)):
            raise ConvergenceError(f"the Jacobian block d{key[0]}/d{key[1]} of model {s.name!r} is not finite at "
                                   "a branch point; check the model's equations there")
    taus = np.asarray(k.taus(p).full()).ravel() if s.nd else np.zeros(0)
    return DelayedLinearization(B, taus, s, op)


def track_roots(dl, lam, tol: float = 1e-12, max_iter: int = 40):
    """Newton on log det M from each of ``lam`` (index kept); (roots, converged mask)."""
    cm = _Det(dl)
    lam = np.asarray(lam, complex).copy()
    ok = np.zeros(lam.size, bool)
    for _ in range(max_iter):
        idx = np.flatnonzero(~ok)
        if idx.size == 0:
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            step = 1.0 / cm.dlog(lam[idx])
        bad = ~np.isfinite(step)
        step[bad] = 0.0
        lam[idx] -= step
        ok[idx] = np.abs(step) <= tol * np.maximum(1.0, np.abs(lam[idx]))
    lam = np.where(lam.imag < 0, lam.conj(), lam)
    return lam, ok & np.isfinite(lam)


def rightmost_roots(dl, f_max, count, re_min=None):
    """The ``count`` rightmost exact roots with Im ≥ 0 (exact_spectrum in the band 0..f_max, right of
    ``re_min``, default −10·f_max)."""
    roots = exact_spectrum(dl, f_max=f_max, re_min=re_min)
    roots = np.unique(np.round(roots, 12)) if roots.size else roots
    roots = roots[np.argsort(-roots.real)][:count]
    return roots


# ---------------------------------------------------------------------------------------------------
# continuation of equilibria
# ---------------------------------------------------------------------------------------------------

def _checked(s, name, start, stop, f_max, max_step, orbits, max_points):
    who = "continuation"
    if not isinstance(name, str) or name not in s.p_names:
        raise UnknownNameError(f"continuation: {name!r} is not a parameter of model {s.name!r}"
                               + (suggest(name, s.p_names) if isinstance(name, str) else "")
                               + f"; parameters: {', '.join(s.p_names[:12])}{' ...' if s.np_ > 12 else ''}")
    start = check_real(start, "start", who)
    stop = check_real(stop, "stop", who)
    if start == stop:
        raise SpecError(f"continuation: `start` and `stop` of parameter {name!r} are equal ({start!r}); "
                        "give an interval")
    f_max = check_real(f_max, "f_max", who, positive=True)
    max_step = check_real(max_step, "max_step", who, positive=True, allow_none=True)
    check_bool(orbits, "orbits", who)
    max_points = check_int(max_points, "max_points", who, minimum=3, maximum=100_000)
    return start, stop, f_max, max_step, max_points


def _start_point(model, s, D, k, start, op):
    """(w, u, p) of the equilibrium at the start value: ``op`` (or the model's steady state) as the
    guess, corrected by Newton with the parameter held at ``start``."""
    from .steady import steady_state
    p = s.p0.copy()
    p[k] = start
    if op is None:
        base = model.with_parameters(**{s.p_names[k]: start}) if hasattr(model, "with_parameters") else s
        op = steady_state(base)
    elif not isinstance(op, OperatingPoint):
        op = _as_op(s, op)
    w0 = np.concatenate([op.x, op.z])
    u = np.asarray(op.u, float)
    E = EquilibriumSystem(D, u, p, [])
    w, ok, res, _ = newton_solve(lambda y: E(y), w0, tol=1e-13)
    if not ok and res > 1e-9 * max(1.0, float(np.max(np.abs(w0), initial=1.0))):
        raise ConvergenceError(f"continuation: no equilibrium of model {s.name!r} near the operating point at "
                               f"{s.p_names[k]} = {start!r} (residual {res:.2e}); give op= nearer to one")
    return w, u, p


def continuation(model, name: str, start: float, stop: float, *, op=None, f_max: float = 50.0,
                 max_step: Optional[float] = None, orbits: bool = False, max_points: int = 400,
                 roots: int = 4) -> Branch:
    """The equilibrium branch of the exact delay system in one parameter, with its Hopf, fold and
    zero-root events.

    Pseudo-arclength continuation (:func:`follow`) of F(w, p) = 0 — w the states and algebraic
    variables, the delays identities at a steady state — from ``start`` until the parameter leaves
    [start, stop] (the branch may turn at folds and come back). Along it the ``roots`` rightmost
    exact roots are tracked point to point by Newton on det M(λ) (seeded by
    :func:`lpre_sym.exact_spectrum` at the first point and wherever tracking is lost); a root that
    crosses the imaginary axis is located by Newton on the Hopf defining system (F = 0,
    M(iω) v = 0, c^H v = 1; unknowns w, p, ω, v), a sign change of det F_w by the fold system
    (F = 0, F_w v = 0, c·v = 1), both to a relative Newton step of 1e-12 with CasADi's exact
    Jacobians. The verdict is certified by :func:`lpre_sym.stability` (the whole half-plane
    Re λ ≥ 0) at both ends and on both sides of every event.

    Parameters
    ----------
    model : Model or System
    name : str
        The parameter continued (delays may depend on it).
    start, stop : float
        The interval; the branch starts at ``start``.
    op : OperatingPoint or dict, optional
        A guess of the equilibrium at ``start`` (default: the steady state there).
    f_max : float
        Band of the exact spectra that seed the tracked roots, Hz.
    max_step : float, optional
        Largest step, in units of the parameter (default: 1/20 of the interval).
    orbits : bool
        Also continue the periodic orbits born at each Hopf event, from the event to ``stop``
        (:func:`lpre_sym.analysis.periodic.orbit_branch`): ``br.orbits`` is then a list with one
        ``OrbitBranch`` per Hopf event, in the order of ``br.events`` (an empty list without Hopf
        events); without it ``br.orbits`` is None.
    max_points : int
        Most branch points.
    roots : int
        How many rightmost roots are tracked (1..20).

    Returns
    -------
    Branch
        ``.parameter``, ``.states``, ``.rightmost``, ``.stable`` (with ``.certified``),
        ``.events``. A Hopf event's ``lyapunov`` is its first Lyapunov coefficient
        (:func:`lpre_sym.analysis.lyapunov.first_lyapunov`, always computed); where that function
        raises one of the package's errors the coefficient is None and the event's ``note`` (and
        ``br.notes``) gives the message.

    Raises
    ------
    UnknownNameError
        ``name`` is not a parameter.
    SpecError
        Bad numbers (the message names the argument).
    ConvergenceError
        No equilibrium at ``start``, or the branch cannot be continued (step below 1e-7 of the
        interval).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("cusp"); x = m.state("x", -1.5); p = m.parameter("p", -1.0)
    >>> m.ode(x, p + x - x**3)
    >>> br = ls.continuation(m, "p", -1.0, 1.0)
    >>> [e.kind for e in br.events]
    ['fold', 'fold']
    >>> print(f"{br.events[0].parameter:.12f} {2 / 27 ** 0.5:.12f}")
    0.384900179460 0.384900179460
    """
    s = as_system(model, "continuation")
    start, stop, f_max, max_step, max_points = _checked(s, name, start, stop, f_max, max_step, orbits, max_points)
    nroots = check_int(roots, "roots", "continuation", minimum=1, maximum=20)
    D = defining(s)
    k = s.p_names.index(name)
    w0, u, p0 = _start_point(model, s, D, k, start, op)
    span = abs(stop - start)
    N = D.N
    scale = np.concatenate([np.maximum(np.abs(w0), 1e-3 * max(1.0, float(np.max(np.abs(w0), initial=1.0)))),
                            [span]])
    E = EquilibriumSystem(D, u, p0, [k])
    direction = np.zeros(N + 1)
    direction[N] = np.sign(stop - start)
    h_max = 0.05 if max_step is None else min(0.5, max_step / span)
    lo, hi = min(start, stop), max(start, stop)
    cur = follow(E, np.concatenate([w0, [start]]), direction, scale, bounds=[(N, lo, hi)],
                 h0=min(0.02, h_max), h_max=h_max, h_min=1e-7, max_points=max_points, closed=True)
    if cur.reason == "step":
        raise ConvergenceError(f"continuation of model {s.name!r} in {name!r}: the branch cannot be continued "
                               f"beyond {name} = {cur.Y[-1][N]:.10g} (the corrector fails at steps down to 1e-7 of "
                               "the interval); check the model there, or continue from the other end")
    br = _analyse(s, D, E, cur, u, k, f_max, nroots)
    br.events = [_with_lyapunov(model, e, br.notes) if e.kind == "hopf" else e for e in br.events]
    if orbits:
        br.orbits = [orbit_branch(model, name, e.parameter, stop, hopf=e) for e in br.events if e.kind == "hopf"]
    return br


def _with_lyapunov(model, e, notes):
    """The Hopf event with its first Lyapunov coefficient (:func:`lpre_sym.analysis.lyapunov.first_lyapunov`);
    where that raises one of the package's errors, ``None`` and the message as the event's note."""
    try:
        l1 = float(first_lyapunov(model, e))
    except LpreError as exc:
        notes.append(f"first Lyapunov coefficient of the Hopf point at {e.name} = {e.parameter:.10g} not computed: "
                     f"{exc}")
        return replace(e, lyapunov=None, note=f"first Lyapunov coefficient not computed: {exc}")
    return replace(e, lyapunov=l1, note="")


# ---------------------------------------------------------------------------------------------------
# along the branch: tracked roots, events, certificates
# ---------------------------------------------------------------------------------------------------

def _track_along(s, W, P, u, k, p0, f_max, nroots, notes):
    """The tracked rightmost roots (k, r) along the branch and the linearisations."""
    R = np.full((len(P), nroots), np.nan + 1j * np.nan)
    dls = []
    prev = None
    for i in range(len(P)):
        p = p0.copy()
        p[k] = P[i]
        dl = point_linearization(s, W[i], u, p)
        dls.append(dl)
        lam = None
        if prev is not None:
            lam, ok = track_roots(dl, prev)
            dup = lam.size > 1 and np.min(np.abs(lam[:, None] - lam[None]) + np.eye(lam.size) * 1e9) < 1e-7
            jump = np.any(np.abs(lam - prev) > 0.5 * np.maximum(1.0, np.abs(prev)))
            if not ok.all() or dup or jump:
                notes.append(f"roots re-seeded by exact_spectrum at {s.p_names[k]} = {P[i]:.6g} (tracking lost)")
                lam = None
        if lam is None:
            lam = rightmost_roots(dl, f_max, nroots)
        lam = lam[np.argsort(-lam.real)]
        R[i, :lam.size] = lam
        prev = lam
    return R, dls


def _hopf_at(D, u, p0, k, yi, yj, thetas, omega, N):
    y = yi + thetas * (yj - yi)
    p = p0.copy()
    p[k] = y[N]
    H, z0 = hopf_start(D, y[:N], u, p, [k], omega)
    z, ok, res, _ = newton_solve(H, z0, tol=EVENT_TOL)
    if not ok or H.omega(z) <= 0:
        return None
    return H, z, res


def _zero_at(D, E, u, p0, k, yi, yj, N, fold):
    """A fold (Newton on the fold system) or a zero root (trivial branch: the frozen system; else
    the secant method on det F_w along the segment)."""
    yg = yi if fold else 0.5 * (yi + yj)
    p = p0.copy()
    p[k] = yg[N]
    if fold or not trivial(D, yg[:N], u, p, [k]):
        if fold:
            Z, z0 = zero_start(D, yg[:N], u, p, [k], frozen=False)
            z, ok, res, _ = newton_solve(Z, z0, tol=EVENT_TOL)
            return (Z, z, res) if ok else None
        return _secant_zero(D, E, u, p0, k, yi, yj, N)
    Z, z0 = zero_start(D, yg[:N], u, p, [k], frozen=True)
    z, ok, res, _ = newton_solve(Z, z0, tol=EVENT_TOL)
    return (Z, z, res) if ok else None


def _secant_zero(D, E, u, p0, k, yi, yj, N):
    """det F_w = 0 on the branch between yi and yj (a branch point): the Illinois method on the
    fraction along the chord, each trial point corrected onto the branch."""
    d = yj - yi
    big = np.maximum(np.abs(yi), np.abs(yj))
    scale = np.maximum(big, 1e-3 * max(1.0, float(np.max(big))))
    row = d / scale / np.linalg.norm(d / scale)

    def psi(th):
        y, ok, _ = _correct(E, scale, yi + th * d, row, row @ ((yi + th * d) / scale), 1e-13, 20)
        _, J = E(y)
        Jw = J[:, :N]
        sg, ld = np.linalg.slogdet(Jw)
        return sg * math.exp(ld - np.sum(np.log(np.maximum(np.linalg.norm(Jw, axis=1), 1e-300)))), y
    a, b = 0.0, 1.0
    fa, fb = psi(a)[0], psi(b)[0]
    y = yi
    side = 0
    for _ in range(100):
        c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
        fc, y = psi(c)
        if abs(b - a) < 1e-14 or fc == 0:
            break
        if fc * fb < 0:
            a, fa = b, fb
            side = 0
        else:
            fa = fa / 2 if side == 1 else fa
            side = 1
        b, fb = c, fc
    Z, z0 = zero_start(D, y[:N], u, E.params(y), [k], frozen=True)
    G, _ = E(y)
    return Z, z0, float(np.linalg.norm(G))


def _state(s, w, u):
    out = {n: float(w[i]) for i, n in enumerate(s.x_names)}
    out.update({n: float(w[s.nx + i]) for i, n in enumerate(s.z_names)})
    out.update({n: float(u[i]) for i, n in enumerate(s.u_names)})
    return out


def _events(s, D, E, Y, T, R, u, k, notes):
    """The events between consecutive branch points, in order."""
    N = D.N
    name = s.p_names[k]
    ev = []
    dets = np.array([np.linalg.slogdet(E(y)[1][:, :N])[0] for y in Y])
    for i in range(len(Y) - 1):
        found = []
        fold = T[i][N] * T[i + 1][N] < 0
        if fold or dets[i] * dets[i + 1] < 0:
            r = _zero_at(D, E, u, E.p, k, Y[i], Y[i + 1], N, fold)
            if r is None:
                notes.append(f"a {'fold' if fold else 'zero root'} between {name} = {Y[i][N]:.6g} and "
                             f"{Y[i + 1][N]:.6g} was not located")
            else:
                Z, z, res = r
                p = Z.params(z)
                v = Z.vector(z).astype(complex)
                found.append(BranchEvent("fold" if fold else "zero", float(p[k]), 0.0, _state(s, Z.state(z), u),
                                         None, name, 0j, v, float(res), i))
        a, b = R[i], R[i + 1]
        for j in range(min(np.sum(np.isfinite(a)), np.sum(np.isfinite(b)))):
            near = int(np.nanargmin(np.abs(b - a[j])))
            la, lb = a[j], b[near]
            if min(la.imag, lb.imag) <= 1e-9 * max(1.0, abs(la)) or la.real * lb.real > 0 or la.real == lb.real:
                continue
            th = la.real / (la.real - lb.real)
            r = _hopf_at(D, u, E.p, k, Y[i], Y[i + 1], th, la.imag + th * (lb.imag - la.imag), N)
            if r is None:
                notes.append(f"a Hopf crossing between {name} = {Y[i][N]:.6g} and {Y[i + 1][N]:.6g} was not located")
                continue
            H, z, res = r
            om = H.omega(z)
            if any(e.kind == "hopf" and abs(e.omega - om) < 1e-8 * max(1.0, om) for e in found):
                continue
            found.append(BranchEvent("hopf", float(H.params(z)[k]), float(om), _state(s, H.state(z), u),
                                     None, name, 1j * om, H.vector(z), float(res), i))
        ev.extend(sorted(found, key=lambda e: abs(e.parameter - Y[i][N])))
    return ev


def _extend(R, dls, i, extra):
    """Add columns to R: the roots ``extra`` of point i tracked to both ends of the branch."""
    cols = np.full((R.shape[0], extra.size), np.nan + 1j * np.nan)
    cols[i] = extra
    for order in (range(i + 1, R.shape[0]), range(i - 1, -1, -1)):
        prev = extra
        for j in order:
            lam, ok = track_roots(dls[j], prev)
            if not ok.all():
                break
            cols[j] = lam
            prev = lam
    return np.hstack([R, cols])


def _certify(dls, idx, R, cert_of):
    """Certificates at the points ``idx``; roots they find with Re ≥ 0 that the tracked ones miss
    become tracked columns too."""
    for i in sorted(idx):
        if i in cert_of:
            continue
        cert = stability(dls[i])
        cert_of[i] = cert
        have = R[i][np.isfinite(R[i])]
        new = [z for z in cert.roots if z.imag >= 0 and
               (have.size == 0 or np.min(np.abs(have - z)) > 1e-6 * max(1.0, abs(z)))]
        if new:
            R = _extend(R, dls, i, np.asarray(new, complex))
    return R


def _analyse(s, D, E, cur, u, k, f_max, nroots):
    N = D.N
    Y, T = cur.Y, cur.T
    P, W = Y[:, N], Y[:, :N]
    notes: List[str] = []
    if cur.reason == "closed":
        notes.append("the branch closes on itself")
    R, dls = _track_along(s, W, P, u, k, E.p, f_max, nroots, notes)
    cert_of: dict = {}
    R = _certify(dls, {0, len(P) - 1}, R, cert_of)
    events = _events(s, D, E, Y, T, R, u, k, notes)
    tracked = ~np.any(np.nan_to_num(R.real, nan=-np.inf) >= 0, axis=1)
    need = set()
    for e in events:
        need.update({e.index, e.index + 1})
    need.update(i for i in range(len(P) - 1) if tracked[i] != tracked[i + 1])
    need.update(i + 1 for i in range(len(P) - 1) if tracked[i] != tracked[i + 1])
    R = _certify(dls, need, R, cert_of)
    stable = tracked.copy()
    certified = np.zeros(len(P), bool)
    unstable = np.full(len(P), -1)
    for i, cert in cert_of.items():
        stable[i], certified[i], unstable[i] = cert.stable, True, cert.count
    _check_counts(s.p_names[k], P, unstable, events, notes)
    order = np.argsort(-np.nan_to_num(R.real, nan=-np.inf), axis=1)
    R = np.take_along_axis(R, order, axis=1)[:, :max(nroots, 1)]
    states = {n: W[:, i].copy() for i, n in enumerate(list(s.x_names) + list(s.z_names))}
    return Branch(s.p_names[k], P.copy(), states, R, stable, certified, unstable, events, None,
                  notes=notes, model=s.name)


def _check_counts(name, P, unstable, events, notes):
    """The certified count changes by the multiplicity of the crossings between certified points."""
    idx = np.flatnonzero(unstable >= 0)
    for a, b in zip(idx[:-1], idx[1:]):
        crossings = [e for e in events if a <= e.index < b]
        change = abs(int(unstable[b]) - int(unstable[a]))
        mult = sum(2 if e.kind == "hopf" else 1 for e in crossings)
        if change > mult or (change - mult) % 2:
            notes.append(f"between {name} = {P[a]:.6g} and {P[b]:.6g} the certified count changes by {change} "
                         f"but the events located account for {mult}")

"""Periodic orbits of delay models: :func:`periodic_orbit` and their continuation, :func:`orbit_branch`.

An orbit is the solution of the collocation equations of :mod:`lpre_sym.analysis.collocation` (one period
on a mesh, delays wrapped on the orbit itself, an integral phase condition, Newton's method on the exact
sparse Jacobian of a CasADi graph); its stability comes from the Floquet multipliers of the discretised
monodromy (:mod:`lpre_sym.analysis.floquet`). A first orbit starts

* from a Hopf point: the critical eigenvector of the characteristic matrix at the equilibrium gives the
  shape, 2π/ω the period, the first Lyapunov coefficient and the crossing speed the amplitude and the side
  of the Hopf point where the small orbit lives (:mod:`lpre_sym.analysis.lyapunov`);
* from a transient (a :class:`~lpre_sym.SimulationResult` whose tail has settled to an oscillation): the
  period from upward crossings of the mean, the last period resampled;
* from a period and a function of time, or from another :class:`~lpre_sym.PeriodicOrbit`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.validate import check_int, check_mapping, check_real
from ..errors import ConvergenceError, LpreError, ModelError, suggest
from ..model import as_system
from ..results.orbit import OrbitBranch, OrbitEvent, PeriodicOrbit
from .collocation import Collocation, Mesh, uniform_mesh
from .floquet import multipliers
from .lyapunov import hopf_data, hopf_fields

__all__ = ["periodic_orbit", "orbit_branch"]

_WHO = "periodic_orbit"


def _collocation(s, mesh: Mesh) -> Collocation:
    """The :class:`Collocation` of a system on a mesh, memoised on the system."""
    table = s.cached("analysis.periodic.collocations", dict)
    key = (mesh.m, mesh.nodes.tobytes())
    col = table.get(key)
    if col is None:
        if len(table) > 16:
            table.clear()
        col = table[key] = Collocation(s, mesh)
    return col


def _parameters(s, params, who):
    p = s.p0.copy()
    for n, v in check_mapping(params, "params", who, error=ModelError).items():
        if n not in s.p_names:
            raise ModelError(f"{who}: params: {n!r} is not a parameter of model {s.name!r} (parameters: "
                             f"{', '.join(s.p_names) or 'none'})" + suggest(n, s.p_names))
        p[s.p_names.index(n)] = check_real(v, f"params[{n!r}]", who, error=ModelError)
    return p


# -- first profiles ------------------------------------------------------------------------------------------
def _from_transient(s, res, period, who):
    """(Y, Z, T) from the tail of a transient: period by upward crossings of the mean, the last period."""
    t = np.asarray(res.t, dtype=float)
    try:
        X = np.array([np.asarray(res[n], dtype=float) for n in s.x_names])
    except (KeyError, LpreError):
        raise ModelError(f"{who}: the transient given as `guess` lacks states of model {s.name!r} "
                         f"({', '.join(s.x_names)}); simulate this model") from None
    tail = t >= t[0] + 0.5 * (t[-1] - t[0])
    tt, XX = t[tail], X[:, tail]
    spread = XX.max(axis=1) - XX.min(axis=1)
    k = int(np.argmax(spread / np.maximum(np.abs(XX).max(axis=1), 1e-300)))
    if spread[k] <= 1e-9 * max(np.abs(XX[k]).max(), 1e-300):
        raise ModelError(f"{who}: the transient's tail does not oscillate (the states are constant): it settled "
                         "to an equilibrium; simulate past the stability boundary or start from a Hopf point")
    y = XX[k] - XX[k].mean()
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    cross = tt[i] - y[i] * (tt[i + 1] - tt[i]) / (y[i + 1] - y[i])
    if period is None:
        if len(cross) < 3:
            raise ModelError(f"{who}: the transient's tail holds fewer than 2 periods of {s.x_names[k]!r}; "
                             "simulate longer (or give period=)")
        T = float(np.mean(np.diff(cross[-3:])))
    else:
        T = period
    t_a = (cross[-1] if len(cross) else tt[-1]) - T
    if t_a < t[0]:
        raise ModelError(f"{who}: the transient is shorter than one period {T:.6g}; simulate longer")

    def fun(sv):
        tq = t_a + sv * T
        Xq = np.array([np.interp(tq, t, X[i]) for i in range(s.nx)])
        Zq = np.array([np.interp(tq, t, np.asarray(res[n], dtype=float)) if n in _names(res) else
                       np.full_like(tq, s.z0[j]) for j, n in enumerate(s.z_names)]).reshape(s.nz, len(tq))
        return Xq, Zq
    return fun, T


def _names(res):
    try:
        return set(res.keys())
    except AttributeError:
        return set(getattr(res, "values", {}))


def _from_function(s, fun, T, who):
    def f(sv):
        rows = []
        for tv in sv * T:
            val = fun(float(tv))
            if isinstance(val, Mapping):
                xs = [float(val[n]) if n in val else s.x0[i] for i, n in enumerate(s.x_names)]
                zs = [float(val[n]) if n in val else s.z0[i] for i, n in enumerate(s.z_names)]
                rows.append(xs + zs)
                continue
            arr = np.atleast_1d(np.asarray(val, dtype=float)).ravel()
            if arr.size not in (s.nx, s.nx + s.nz):
                raise ModelError(f"{who}: `guess(t)` must return the {s.nx} states (or states and algebraic "
                                 f"variables, {s.nx + s.nz} values) or a dict by name; got {arr.size} values")
            rows.append(list(arr) + (list(s.z0) if arr.size == s.nx else []))
        A = np.array(rows, dtype=float).T
        if not np.all(np.isfinite(A)):
            raise ModelError(f"{who}: `guess(t)` returned values that are not finite")
        return A[:s.nx], A[s.nx:]
    return f


def _from_hopf(hd, s, p_value, period_scale=1.0):
    """(fun, T): the small orbit x* + 2 r Re(q e^{iωt}) predicted by the normal form at p_value."""
    dp = p_value - hd.parameter
    ratio = -hd.alpha_prime * dp / hd.c1.real if hd.c1.real and np.isfinite(hd.alpha_prime) else np.nan
    r = np.sqrt(ratio) if np.isfinite(ratio) and ratio > 0 else 1e-2 * max(1.0, float(np.abs(hd.op.x).max()))
    op, q = hd.op, hd.q
    w0 = np.concatenate([op.x, op.z])
    T = 2 * np.pi / hd.omega * period_scale

    def fun(sv):
        wv = w0[:, None] + 2 * r * np.real(q[:s.nx + s.nz, None] * np.exp(2j * np.pi * sv[None, :]))
        return wv[:s.nx], wv[s.nx:]
    return fun, T, r


def _profile(col, fun):
    mesh = col.mesh
    X, _ = fun(mesh.node_times()[:-1])
    _, Zc = fun(mesh.colloc_times())
    Y = np.asarray(X, dtype=float).reshape(col.nx, -1)
    Z = np.asarray(Zc, dtype=float).reshape(col.nz, -1) if col.nz else np.zeros((0, mesh.n_points))
    return Y, Z


# -- the solve ------------------------------------------------------------------------------------------------
def _orbit(s, col, v, p, it, res, notes=()):
    Y, Z, T = col.split(v)
    mu = multipliers(col, v, p)
    notes = list(notes)
    err = float(np.min(np.abs(mu - 1))) if len(mu) else 0.0
    if err > 1e-3:
        notes.append(f"the trivial Floquet multiplier is off 1 by {err:.1e}: the mesh does not resolve the orbit "
                     "well, the multipliers are that inaccurate (stable needs a margin of 10 times it); refine "
                     "it (mesh=, adapt=1)")
    return PeriodicOrbit(period=T, mesh=col.mesh.nodes.copy(), degree=col.mesh.m, Y=Y.copy(), Z=Z.copy(),
                         x_names=s.x_names, z_names=s.z_names, floquet=mu,
                         params=dict(zip(s.p_names, map(float, p))), model=s.name, iterations=it, residual=res,
                         units={n: s.units.get(n) for n in s.x_names + s.z_names}, notes=notes)


def _solve(s, col, fun, T, p, *, tol, max_iter, who, scale=None):
    Y, Z = _profile(col, fun)
    v = col.join(Y, Z, T)
    ref, dref = col.phase_data(Y)
    v = col.settle_algebraics(v, p, ref, dref)
    v, p, it, res = col.newton(v, p, ref, dref, tol=tol, max_iter=max_iter, who=who)
    Yn = col.split(v)[0]
    size = float(np.max(Yn.max(axis=1) - Yn.min(axis=1)))
    floor = 1e-6 * (scale if scale is not None else max(1.0, float(np.abs(Yn).max())))
    if size <= floor:
        raise ConvergenceError(f"{who}: Newton's method on model {s.name!r} converged to the equilibrium (an orbit "
                               f"of amplitude {size:.2e}), not to a periodic orbit; start nearer the orbit (a larger "
                               "amplitude, another period or parameter value)")
    return v, p, it, res


def _check_mesh(mesh, degree, who):
    if isinstance(mesh, Mesh):
        return mesh
    N = check_int(mesh, "mesh", who, minimum=3, maximum=5000, error=ModelError)
    m = check_int(degree, "degree", who, minimum=1, maximum=12, error=ModelError)
    return uniform_mesh(N, m)


def periodic_orbit(model, *, period=None, guess=None, hopf=None, mesh=40, degree=4, params=None, adapt=0,
                   tol=1e-10, max_iter=40) -> PeriodicOrbit:
    """A periodic orbit of a delay model by orthogonal collocation, with its Floquet multipliers.

    Parameters
    ----------
    model : Model
        The model, delays exact (ODEs and index-1 DAEs too); inputs at their values.
    period : float, optional
        The period of the ``guess`` (needed with a function; estimated from a transient otherwise).
    guess : SimulationResult, PeriodicOrbit or callable, optional
        A transient whose tail has settled onto the oscillation (its last period is the start; the period
        from the upward crossings of the mean), an orbit (of another parameter value or mesh), or a
        function ``guess(t)`` giving the states (array, or a dict by name, algebraic variables too) over
        one period ``[0, period)``.
    hopf : object or dict, optional
        A Hopf point (attributes or keys ``name``, ``parameter``, ``omega`` in rad/s, optionally ``state``;
        a Hopf event of :func:`lpre_sym.continuation`): the orbit is started from the critical eigenvector
        with the amplitude of the normal form, at ``params[name]`` if given, else 1 % past the Hopf value on
        the side where the first Lyapunov coefficient puts the small orbit (the other side is tried if
        Newton's method fails there).
    mesh : int
        Mesh intervals on one period (≥ 3).
    degree : int
        Degree of the collocation polynomials (Gauss–Legendre points, 1 … 12).
    params : dict, optional
        Parameter values (name -> number) for this orbit in place of the model's.
    adapt : int
        Passes of mesh adaptation after the first solve (equidistributing the m-th derivative of the
        profile, then solving again); 0 keeps the uniform mesh.
    tol : float
        Newton's step tolerance, relative to the largest unknown.
    max_iter : int
        Newton iterations allowed.

    Returns
    -------
    PeriodicOrbit

    Raises
    ------
    ConvergenceError
        Newton's method did not converge, or converged to the equilibrium.
    ModelError
        A bad argument (named in the message).

    Examples
    --------
    The Hopf normal form x' = μx − y − x(x² + y²), y' = x + μy − y(x² + y²): a circle of radius √μ with
    period 2π.

    >>> import numpy as np, lpre_sym as ls
    >>> m = ls.Model("nf"); mu = m.parameter("mu", 0.25); x = m.state("x", 0.0); y = m.state("y", 0.0)
    >>> m.ode(x, mu * x - y - x * (x**2 + y**2)); m.ode(y, x + mu * y - y * (x**2 + y**2))
    >>> po = ls.periodic_orbit(m, period=6.0, guess=lambda t: [0.4 * np.cos(t), 0.4 * np.sin(t)], mesh=20)
    >>> round(po.period / (2 * np.pi), 9), round(po.amplitude("x") / 2, 6), po.stable
    (1.0, 0.5, True)
    """
    who = _WHO
    s = as_system(model, who)
    grid = _check_mesh(mesh, degree, who)
    adapt = check_int(adapt, "adapt", who, minimum=0, maximum=5, error=ModelError)
    tol = check_real(tol, "tol", who, positive=True, error=ModelError)
    max_iter = check_int(max_iter, "max_iter", who, minimum=1, error=ModelError)
    if period is not None:
        period = check_real(period, "period", who, positive=True, error=ModelError)
    sources = [n for n, v in (("guess", guess), ("hopf", hopf)) if v is not None]
    if len(sources) != 1:
        raise ModelError(f"{who}: give one start, `guess` (a transient, an orbit or a function with `period`) or "
                         f"`hopf` (a Hopf point); got {', '.join(sources) or 'neither'}")
    p = _parameters(s, params, who)
    col = _collocation(s, grid)
    notes = []
    if hopf is not None:
        v, p, it, res, note, _ = _hopf_start(model, s, col, hopf, p, params, tol=tol, max_iter=max_iter)
        notes.append(note)
    else:
        fun, T = _guess_function(s, guess, period, who)
        v, p, it, res = _solve(s, col, fun, T, p, tol=tol, max_iter=max_iter, who=who)
    for _ in range(adapt):
        Y, Z, T = col.split(v)
        new = col.mesh.adapted(Y)
        col2 = _collocation(s, new)
        fun = lambda sv, Y=Y, Z=Z, c=col: c.mesh.evaluate(Y, Z, sv)
        v, p, it2, res = _solve(s, col2, fun, T, p, tol=tol, max_iter=max_iter, who=who)
        col, it = col2, it + it2
        notes.append("mesh adapted to the profile (equidistributed m-th derivative)")
    return _orbit(s, col, v, p, it, res, notes)


def _guess_function(s, guess, period, who):
    if isinstance(guess, PeriodicOrbit):
        if set(guess.x_names) != set(s.x_names):
            raise ModelError(f"{who}: the orbit given as `guess` is one of another model (states "
                             f"{', '.join(guess.x_names)})")
        T = guess.period if period is None else period

        def fun(sv):
            vals = guess.evaluate(sv * guess.period)
            return (np.array([vals[n] for n in s.x_names]),
                    np.array([vals[n] if n in vals else np.full(len(sv), s.z0[j])
                              for j, n in enumerate(s.z_names)]).reshape(s.nz, len(sv)))
        return fun, T
    if hasattr(guess, "t") and (hasattr(guess, "values") or hasattr(guess, "__getitem__")) and not callable(guess):
        return _from_transient(s, guess, period, who)
    if callable(guess):
        if period is None:
            raise ModelError(f"{who}: a function as `guess` needs its `period`")
        return _from_function(s, guess, period, who), period
    raise ModelError(f"{who}: `guess` must be a SimulationResult, a PeriodicOrbit or a function of t; got "
                     f"{type(guess).__name__}")


def _hopf_start(model, s, col, hopf, p, params, *, tol, max_iter, who=_WHO, delta=None):
    name, value, _, _ = hopf_fields(hopf, who)
    if name not in s.p_names:
        raise ModelError(f"{who}: the Hopf point's parameter {name!r} is not a parameter of model {s.name!r}"
                         + suggest(name, s.p_names))
    hd = hopf_data(model, hopf, who=who, params=params)
    k = s.p_names.index(name)
    given = name in (params or {})
    if given:
        sides = [p[k]]
    else:
        side = -np.sign(hd.alpha_prime * hd.c1.real) if hd.c1.real and np.isfinite(hd.alpha_prime) else \
            np.sign(hd.alpha_prime) or 1.0
        delta = 1e-2 * max(abs(value), 1e-3) if delta is None else delta
        sides = [value + side * delta, value - side * delta]
    last = None
    for pv in sides:
        p2 = p.copy()
        p2[k] = pv
        fun, T, r = _from_hopf(hd, s, pv)
        try:
            v, p2, it, res = _solve(s, col, fun, T, p2, tol=tol, max_iter=max_iter, who=who, scale=r)
        except ConvergenceError as e:
            last = e
            continue
        return v, p2, it, res, (f"started from the Hopf point {name} = {value:.8g} (l1 = {hd.l1:.4g}) at "
                                f"{name} = {pv:.8g}"), hd
    raise ConvergenceError(f"{who}: no orbit found next to the Hopf point {name} = {value:.8g} of model {s.name!r} "
                           f"on either side ({last}); pass params={{{name!r}: value}} nearer the Hopf point")


# -- continuation ---------------------------------------------------------------------------------------------
def _counts(po):
    mu = po.nontrivial
    tol = po.tolerance
    out = mu[np.abs(mu) > 1 + tol]
    real = np.abs(out.imag) <= 1e-6 * np.abs(out)
    return (int(np.count_nonzero(real & (out.real < 0))), int(np.count_nonzero(real & (out.real > 0))),
            int(np.count_nonzero(~real)))


def _events(orbits, name):
    ev = []
    for k in range(1, len(orbits)):
        a, b = _counts(orbits[k - 1]), _counts(orbits[k])
        pm = 0.5 * (orbits[k - 1].params[name] + orbits[k].params[name])
        for kind, i in (("period_doubling", 0), ("fold", 1), ("torus", 2)):
            if a[i] != b[i]:
                ev.append(OrbitEvent(kind, float(pm), k))
    return ev


def orbit_branch(model, name, start, stop, *, hopf, max_step=None, mesh=40, degree=4, max_orbits=60,
                 tol=1e-10) -> OrbitBranch:
    """Periodic orbits continued in one parameter from a Hopf point (pseudo-arclength, adaptive step).

    Parameters
    ----------
    model : Model
    name : str
        The continuation parameter.
    start, stop : float
        The parameter range; the branch leaves the Hopf point (inside or at an end of the range) to the side
        where its orbits exist and ends at the end of the range (with an orbit computed there), where it
        returns to the equilibrium, where Newton's method fails with the smallest step, or after
        ``max_orbits`` orbits (``notes`` says which).
    hopf : object or dict
        The Hopf point (``name``, ``parameter``, ``omega``, optionally ``state``; see :func:`periodic_orbit`).
    max_step : float, optional
        The largest step (arclength in (parameter, period, profile/√points)); default (stop − start)/10.
    mesh, degree : int
        The collocation mesh (see :func:`periodic_orbit`).
    max_orbits : int
        The most orbits computed.
    tol : float
        Newton's step tolerance.

    Returns
    -------
    OrbitBranch
        With ``parameter``, ``period``, ``amplitude(name)``, ``stable``, ``floquet``, ``orbits`` and
        ``events`` (period doublings, folds of orbits, torus bifurcations flagged by the multipliers).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("nf"); mu = m.parameter("mu", 0.0); x = m.state("x", 0.0); y = m.state("y", 0.0)
    >>> m.ode(x, mu * x - y - x * (x**2 + y**2)); m.ode(y, x + mu * y - y * (x**2 + y**2))
    >>> br = orbit_branch(m, "mu", 0.0, 0.2, hopf={"name": "mu", "parameter": 0.0, "omega": 1.0}, mesh=12)
    >>> bool(abs(br.amplitude("x")[-1] / 2 - br.parameter[-1] ** 0.5) < 1e-8), bool(br.stable.all())
    (True, True)
    """
    who = "orbit_branch"
    s = as_system(model, who)
    if name not in s.p_names:
        raise ModelError(f"{who}: {name!r} is not a parameter of model {s.name!r}" + suggest(name, s.p_names))
    lo = check_real(start, "start", who, error=ModelError)
    hi = check_real(stop, "stop", who, error=ModelError)
    lo, hi = min(lo, hi), max(lo, hi)
    if hi <= lo:
        raise ModelError(f"{who}: `start` and `stop` must differ; got {start!r}, {stop!r}")
    hmax = (hi - lo) / 10 if max_step is None else check_real(max_step, "max_step", who, positive=True,
                                                              error=ModelError)
    max_orbits = check_int(max_orbits, "max_orbits", who, minimum=2, error=ModelError)
    grid = _check_mesh(mesh, degree, who)
    hname, value, _, _ = hopf_fields(hopf, who)
    if hname != name:
        raise ModelError(f"{who}: the Hopf point is one in {hname!r}, not in the continuation parameter {name!r}")
    k = s.p_names.index(name)
    col = _collocation(s, grid)
    p = s.p0.copy()
    p[k] = value
    v, p1, it, res, note, hd = _hopf_start(model, s, col, hopf, p, None, tol=tol, max_iter=40, who=who,
                                           delta=min(0.5 * hmax, 0.01 * (hi - lo)))
    orbits = [_orbit(s, col, v, p1, it, res, [note])]
    w0 = np.concatenate([hd.op.x, hd.op.z])
    Yh = np.repeat(w0[:s.nx, None], col.mesh.n_points, axis=1)
    Zh = np.repeat(w0[s.nx:, None], col.mesh.n_points, axis=1)
    prev = (col.join(Yh, Zh, 2 * np.pi / hd.omega), value)
    cur = (v, float(p1[k]))
    notes = [note]
    if not lo - 1e-12 <= float(p1[k]) <= hi + 1e-12:
        side = "above" if p1[k] > value else "below"
        why = (f"the orbits of the Hopf point {name} = {value:.8g} lie {side} it, outside [{lo:.8g}, {hi:.8g}]: "
               "none computed")
        return OrbitBranch(name, [], [], [*notes, why])
    weights = np.concatenate([np.full(len(v) - 1, 1.0 / col.mesh.n_points), [1.0]])
    h = min(hmax, _wnorm(cur, prev, weights))
    while len(orbits) < max_orbits:
        tan = _tangent(cur, prev, weights)
        ok = False
        while h >= 1e-6 * hmax:
            pred_v = cur[0] + h * tan[0]
            pred_q = cur[1] + h * tan[1]
            cv = tan[0] * weights
            cq = tan[1]
            rhs = float(cv @ pred_v + cq * pred_q)
            ref, dref = col.phase_data(col.split(cur[0])[0])
            pp = p.copy()
            pp[k] = pred_q
            try:
                vn, pn, it, res = col.newton(pred_v, pp, ref, dref, param=k, constraint=(cv, cq, rhs), tol=tol,
                                             max_iter=12, who=who)
                ok = True
                break
            except ConvergenceError:
                h /= 2
        if not ok:
            notes.append(f"stopped at {name} = {cur[1]:.8g}: Newton's method failed with the smallest step")
            break
        q = float(pn[k])
        if not lo - 1e-12 <= q <= hi + 1e-12:
            end = _at_bound(s, col, cur, p, k, hi if q > hi else lo, tol, who)
            if end is not None:
                orbits.append(end)
            notes.append(f"reached the end of the range, {name} = {hi if q > hi else lo:.8g}" if end is not None
                         else f"left the range at {name} = {q:.8g}")
            break
        Yn = col.split(vn)[0]
        if np.max(Yn.max(axis=1) - Yn.min(axis=1)) < 1e-8:
            notes.append(f"returned to the equilibrium at {name} = {q:.8g}")
            break
        orbits.append(_orbit(s, col, vn, pn, it, res))
        prev, cur = cur, (vn, q)
        h = min(hmax, h * (1.5 if it <= 4 else 1.0 if it <= 7 else 0.6))
    return OrbitBranch(name, orbits, _events(orbits, name), notes)


def _at_bound(s, col, cur, p, k, bound, tol, who):
    """The orbit at the end of the range (the parameter fixed there), from the last one; None if Newton fails."""
    pp = p.copy()
    pp[k] = cur[1]
    ref, dref = col.phase_data(col.split(cur[0])[0])
    try:
        v, pn, it, res = col.newton(cur[0], pp, ref, dref, param=k, constraint=(np.zeros(len(cur[0])), 1.0, bound),
                                    tol=tol, max_iter=12, who=who)
    except ConvergenceError:
        return None
    return _orbit(s, col, v, pn, it, res)


def _wnorm(a, b, w):
    dv = a[0] - b[0]
    return float(np.sqrt(np.sum(w * dv * dv) + (a[1] - b[1]) ** 2))


def _tangent(cur, prev, w):
    n = _wnorm(cur, prev, w)
    return (cur[0] - prev[0]) / n, (cur[1] - prev[1]) / n

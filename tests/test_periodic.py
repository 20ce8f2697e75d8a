"""Periodic orbits by collocation against references that do not come from this code.

* Hutchinson's equation x' = r x (1 − x(t − 1)): a long fixed-step transient computed here (classical RK4 in
  numpy with a history array, the delayed half-step values by cubic Hermite interpolation, so O(h⁴)), its
  period from the last two upward crossings of 1 (roots of the Hermite cubic), its extremes, and the rate at
  which its periods converge (the dominant nontrivial Floquet multiplier); the Hopf
  point r = π/2 with period 4; the classical amplitude law A² = 40 (r − π/2)/(3π − 2) of Wright's equation
  (Chow & Mallet-Paret 1977; Hassard, Kazarinoff & Wan 1981) and the radial multiplier
  exp(−2 α' (r − π/2) T) of the normal form with the closed-form crossing speed α' = (π/2)/(1 + π²/4).
* A delay set by a parameter: x' = x (1 − x(t − τ)) is Hutchinson's equation rescaled in time.
* A time-lag chamber (a delayed algebraic variable): its Hopf point from the characteristic equation.
* The Hopf normal form x' = μx − y − x(x² + y²), y' = x + μy − y(x² + y²): the circle of radius √μ, period 2π,
  multipliers 1 and exp(−4πμ); with the quintic term r' = μr + r³ − r⁵ (subcritical) the fold of orbits at
  μ = −1/4, r² = 1/2.
* Van der Pol x'' − μ(1 − x²) x' + x = 0 (μ = 1, and μ = 6 for the mesh adaptation) against SciPy's
  solve_ivp at rtol 1e-12.
* ``ls.simulate`` started on the orbit (its past the orbit itself) stays on it.
"""

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.analysis.periodic import orbit_branch
from lpre_sym.errors import ConvergenceError, ModelError

R_H = np.pi / 2
HOPF = {"name": "r", "parameter": R_H, "omega": np.pi / 2}
SLOPE = (np.pi / 2) / (1 + np.pi ** 2 / 4)


def hutchinson(r=1.7, algebraic=False):
    m = ls.Model("hutchinson")
    rr = m.parameter("r", r)
    x = m.state("x", 1.0)
    if algebraic:
        w = m.algebraic("w", 1.0)
        m.alg(w - x)
        m.ode(x, rr * x * (1 - m.delay(w, 1.0, name="d")))
    else:
        m.ode(x, rr * x * (1 - m.delay(x, 1.0, name="d")))
    return m


def normal_form(mu0=0.25, quintic=False):
    m = ls.Model("nf")
    mu = m.parameter("mu", mu0)
    x = m.state("x", 0.0)
    y = m.state("y", 0.0)
    rho = x ** 2 + y ** 2
    g = (rho - rho ** 2) if quintic else -rho
    m.ode(x, mu * x - y + x * g)
    m.ode(y, x + mu * y + y * g)
    return m


# -- the independent reference for Hutchinson's equation ---------------------------------------------------
def hutchinson_rk4(r, h, t_end, x0=1.2):
    """RK4 for x' = r x (1 − x(t − 1)), x = x0 on [−1, 0]; vectorised over the values r."""
    r = np.atleast_1d(np.asarray(r, float))
    lag, n = int(round(1.0 / h)), int(round(t_end / h))
    X = np.empty((n + lag + 1, r.size))
    F = np.zeros_like(X)
    X[:lag + 1] = x0
    f = lambda x, xd: r * x * (1 - xd)
    for i in range(lag, lag + n):
        a, b = X[i - lag], X[i - lag + 1]
        mid = 0.5 * (a + b) + h * (F[i - lag] - F[i - lag + 1]) / 8     # cubic Hermite at the half step
        x = X[i]
        k1 = f(x, a)
        F[i] = k1
        k2 = f(x + h / 2 * k1, mid)
        k3 = f(x + h / 2 * k2, mid)
        k4 = f(x + h * k3, b)
        X[i + 1] = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F[lag + n] = f(X[lag + n], X[n])
    return np.arange(n + 1) * h, X[lag:], F[lag:]


def upward_crossings(t, x, dx, level):
    """Times where x crosses ``level`` upward: roots of the cubic Hermite interpolant (Newton)."""
    y = x - level
    out = []
    for k in np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0)):
        h = t[k + 1] - t[k]
        th = -y[k] / (y[k + 1] - y[k])
        for _ in range(30):
            val = ((2 * th ** 3 - 3 * th ** 2 + 1) * y[k] + (th ** 3 - 2 * th ** 2 + th) * h * dx[k]
                   + (-2 * th ** 3 + 3 * th ** 2) * y[k + 1] + (th ** 3 - th ** 2) * h * dx[k + 1])
            der = ((6 * th ** 2 - 6 * th) * y[k] + (3 * th ** 2 - 4 * th + 1) * h * dx[k]
                   + (-6 * th ** 2 + 6 * th) * y[k + 1] + (3 * th ** 2 - 2 * th) * h * dx[k + 1])
            th -= val / der
        out.append(t[k] + th * h)
    return np.array(out)


def grid_extremes(x):
    """(min, max) of sampled values, refined by the parabola through the extreme sample's neighbours."""
    out = []
    for sgn in (-1, 1):
        k = int(np.argmax(sgn * x))
        a, b, c = x[k - 1], x[k], x[k + 1]
        out.append(b - (a - c) ** 2 / (8 * (a - 2 * b + c)))
    return tuple(out)


@pytest.fixture(scope="module")
def reference():
    t, X, F = hutchinson_rk4([1.7, 2.0], h=4e-3, t_end=170.0)
    out = {}
    for j, r in enumerate((1.7, 2.0)):
        tail = t > 120
        tc = upward_crossings(t[tail], X[tail, j], F[tail, j], 1.0)
        # the periods of the transient converge like μ^k, μ the dominant nontrivial multiplier: the ratio of
        # successive period increments, the last one still well above the integration error
        T = np.diff(upward_crossings(t, X[:, j], F[:, j], 1.0))
        d = np.diff(T)
        k = np.flatnonzero(np.abs(d[:-1]) > 1e-6)[-1]
        out[r] = (tc[-1] - tc[-2], grid_extremes(X[tail, j]), d[k + 1] / d[k])
    return out


@pytest.fixture(scope="module")
def hutch_branch():
    return orbit_branch(hutchinson(), "r", R_H, 2.05, hopf=HOPF, max_step=0.08)


# -- Hutchinson -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("r", [1.7, 2.0])
def test_hutchinson_orbit_against_the_rk4_transient(reference, hutch_branch, r):
    m = hutchinson()
    start = hutch_branch.orbits[int(np.argmin(np.abs(hutch_branch.parameter - r)))]
    po = ls.periodic_orbit(m, guess=start, params={"r": r})
    T_ref, (lo_ref, hi_ref), mu_ref = reference[r]
    assert po.period == pytest.approx(T_ref, abs=1e-6)
    assert abs(po.nontrivial[0]) == pytest.approx(mu_ref, abs=1e-4)      # the transient's rate of approach
    lo, hi = po.extremes("x")
    assert lo == pytest.approx(lo_ref, abs=1e-5)
    assert hi == pytest.approx(hi_ref, abs=1e-5)
    assert abs(po.trivial - 1) < 1e-6
    assert po.stable


def test_hutchinson_from_a_transient_guess(reference):
    m = hutchinson()
    res = ls.simulate(m, 60.0, method="rk4", h=0.01, params={"r": 2.0}, start={"x": 1.2})
    po = ls.periodic_orbit(m, guess=res, params={"r": 2.0})
    assert po.period == pytest.approx(reference[2.0][0], abs=1e-6)
    assert po.notes == []


def test_hutchinson_hopf_period_four_and_amplitude_law():
    m = hutchinson()
    eps = np.array([5e-4, 2e-3])
    amps, periods, mus = [], [], []
    for e in eps:
        po = ls.periodic_orbit(m, hopf=HOPF, params={"r": R_H + e})
        amps.append(po.amplitude("x") / 2)
        periods.append(po.period)
        mus.append(np.abs(po.nontrivial).max())
    amps, periods = np.array(amps), np.array(periods)
    law = np.sqrt(40 * eps / (3 * np.pi - 2))
    dev = amps / law - 1
    assert np.all(np.abs(dev) < eps)
    assert 3 < dev[1] / dev[0] < 5                       # the corrections are O(ε): the law is the leading term
    assert np.all(np.abs(periods - 4) < 20 * eps)
    # the period tends to 4: the O(ε) slope of the two points extrapolates to 4 at ε = 0
    T0 = periods[0] - (periods[1] - periods[0]) / (eps[1] - eps[0]) * eps[0]
    assert T0 == pytest.approx(4.0, abs=1e-5)
    # the radial multiplier of the normal form, exp(−2 α(r) T) with α = α' ε
    radial = np.exp(-2 * SLOPE * eps * periods)
    assert np.all(np.abs(np.array(mus) - radial) < 5 * eps ** 2)


def test_hutchinson_hopf_start_moves_to_the_supercritical_side():
    po = ls.periodic_orbit(hutchinson(), hopf=HOPF)
    assert po.params["r"] > R_H
    assert po.stable
    assert "Hopf point" in po.notes[0]


def test_hutchinson_branch(hutch_branch):
    br = hutch_branch
    p = br.parameter
    assert len(br) >= 5 and np.all(np.diff(p) > 0) and p[0] > R_H and p[-1] <= 2.05
    assert np.all(np.diff(br.amplitude("x")) > 0) and np.all(np.diff(br.period) > 0)
    assert br.stable.all() and br.events == []
    assert len(br.floquet) == len(br.orbits)
    fig = br.plot("x")
    assert fig.axes[0].get_xlabel() == "r" and "OrbitBranch" in repr(br)


def test_algebraic_variable_and_its_delay(reference, hutch_branch):
    m = hutchinson(algebraic=True)
    start = hutch_branch.orbits[int(np.argmin(np.abs(hutch_branch.parameter - 1.7)))]
    po = ls.periodic_orbit(m, guess=start, params={"r": 1.7})
    assert po.period == pytest.approx(reference[1.7][0], abs=1e-6)
    # w = x holds at the Gauss points; between them w is its own polynomial, one degree lower
    c = (np.polynomial.legendre.leggauss(po.degree)[0] + 1) / 2
    s = (po.mesh[:-1, None] + c[None, :] * np.diff(po.mesh)[:, None]).ravel()
    at = po.evaluate(s * po.period)
    assert np.max(np.abs(at["w"] - at["x"])) < 1e-12
    assert np.max(np.abs(po["w"] - po["x"])) < 1e-5
    assert po.amplitude("w") == pytest.approx(po.amplitude("x"), abs=1e-5)
    assert abs(po.trivial - 1) < 1e-6
    # the same multipliers as the state-only formulation (the algebraic past adds only zero ones)
    ode = ls.periodic_orbit(hutchinson(), guess=start, params={"r": 1.7})
    assert np.abs(po.nontrivial[0]) == pytest.approx(np.abs(ode.nontrivial[0]), abs=1e-6)


def test_simulate_started_on_the_orbit_stays_on_it(hutch_branch):
    m = hutchinson()
    po = ls.periodic_orbit(m, guess=hutch_branch.orbits[-1], params={"r": 2.0})
    fine = ls.periodic_orbit(m, guess=po, params={"r": 2.0}, mesh=80)
    x0 = po.evaluate(0.0)["x"][0]
    devs = {}
    for h in (0.04, 0.02, 0.01):
        res = ls.simulate(m, 3 * po.period, method="rk4", h=h, params={"r": 2.0}, start={"x": x0},
                          past=lambda t: {"x": float(po.evaluate(t)["x"][0])})
        devs[h] = np.max(np.abs(res["x"] - po.evaluate(res.t)["x"]))
    colloc = np.max(np.abs(fine.evaluate(res.t)["x"] - po.evaluate(res.t)["x"]))   # the orbit's own error
    # three periods on: the integrator's O(h⁴) error (it falls by more than 8 when h halves) plus the
    # collocation's; at h = 0.01 within twice their sum predicted from h = 0.02
    assert devs[0.02] < devs[0.04] / 8
    assert devs[0.01] < 2 * (devs[0.02] / 16 + colloc)
    assert devs[0.01] < 1e-6


def test_delay_set_by_a_parameter_time_scaling():
    """x' = x (1 − x(t − τ)) is Hutchinson's equation with r = τ in the time s = t/τ: the orbit at τ has τ
    times the period of the orbit at r = τ, and the same multipliers (the delay now moves with the
    parameter inside the collocation graph)."""
    m = ls.Model("lag_in_tau")
    tau = m.parameter("tau", 1.0)
    x = m.state("x", 1.0)
    m.ode(x, x * (1 - m.delay(x, tau, name="d")))
    po_r = ls.periodic_orbit(hutchinson(), hopf=HOPF, params={"r": 1.65})
    po_r = ls.periodic_orbit(hutchinson(), guess=po_r, params={"r": 1.8})
    po_t = ls.periodic_orbit(m, guess=po_r, period=1.8 * po_r.period, params={"tau": 1.8})
    assert po_t.period == pytest.approx(1.8 * po_r.period, rel=1e-12)
    assert np.abs(po_t.nontrivial[0]) == pytest.approx(np.abs(po_r.nontrivial[0]), abs=1e-9)
    assert ls.periodic_orbit(m, hopf={"name": "tau", "parameter": R_H, "omega": 1.0}).params["tau"] > R_H


def test_hopf_start_with_other_parameters_changed():
    """A time-lag chamber p' = g(t − τ) − p, g = 1 − k tanh(p − 1) (a delayed algebraic variable): its Hopf
    point in k for τ = 2.5 from the characteristic equation λ + 1 + k e^{−λτ} = 0 at λ = iω
    (cos ωτ = −1/k, ω = √(k² − 1)); the model itself has τ = 2, the orbit is asked at τ = 2.5."""
    import casadi as ca
    from scipy.optimize import brentq
    m = ls.Model("chamber")
    k = m.parameter("k", 1.5)
    tau = m.parameter("tau", 2.0)
    p = m.state("p", 1.0)
    g = m.algebraic("g", 1.0)
    m.alg(g - (1 - k * ca.tanh(p - 1)))
    m.ode(p, m.delay(g, tau, name="burn") - p)
    kH = brentq(lambda kk: np.cos(np.sqrt(kk ** 2 - 1) * 2.5) + 1 / kk, 1.01, 1.5)
    w = np.sqrt(kH ** 2 - 1)
    po = ls.periodic_orbit(m, hopf={"name": "k", "parameter": kH, "omega": w}, params={"tau": 2.5})
    assert po.params["tau"] == 2.5 and kH < po.params["k"] < kH * 1.02
    assert po.period == pytest.approx(2 * np.pi / w, rel=1e-2) and po.stable
    assert abs(po.trivial - 1) < 1e-6


def test_branch_outside_the_range_is_empty():
    br = orbit_branch(hutchinson(), "r", 1.0, R_H, hopf=HOPF)
    assert len(br) == 0 and "outside" in br.notes[-1]
    assert br.parameter.shape == (0,)


# -- ODEs --------------------------------------------------------------------------------------------------
def test_normal_form_closed_form():
    mu = 0.25
    m = normal_form(mu)
    po = ls.periodic_orbit(m, period=6.0, guess=lambda t: [0.4 * np.cos(t), 0.4 * np.sin(t)], mesh=40)
    assert po.period == pytest.approx(2 * np.pi, abs=1e-9)
    radius = np.hypot(po["x"], po["y"])
    assert np.max(np.abs(radius - np.sqrt(mu))) < 1e-9
    assert po.amplitude("x") == pytest.approx(2 * np.sqrt(mu), abs=1e-9)
    assert abs(po.trivial - 1) < 1e-9
    assert po.nontrivial == pytest.approx([np.exp(-4 * np.pi * mu)], abs=1e-9)
    assert po.stable


def test_subcritical_fold_of_orbits():
    m = normal_form(0.0, quintic=True)
    br = orbit_branch(m, "mu", -0.3, 0.0, hopf={"name": "mu", "parameter": 0.0, "omega": 1.0}, max_step=0.02,
                      mesh=12, max_orbits=40)
    p = br.parameter
    r2 = np.array([(o.amplitude("x") / 2) ** 2 for o in br.orbits])
    # on the circle r' = μr + r³ − r⁵: μ = r⁴ − r², both branches of the fold
    assert np.max(np.abs(p - (r2 ** 2 - r2))) < 1e-8
    assert not br.stable[0] and br.stable[-1]                      # the small orbit unstable, the large stable
    folds = [e for e in br.events if e.kind == "fold"]
    assert len(folds) == 1 and folds[0].parameter == pytest.approx(-0.25, abs=0.02)
    assert br.fold.sum() == 1
    k = folds[0].index
    assert r2[k - 1] < 0.5 < r2[k]


def test_van_der_pol_against_solve_ivp():
    from scipy.integrate import solve_ivp
    m = ls.Model("vdp")
    x = m.state("x", 2.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, (1 - x ** 2) * v - x)
    sol = solve_ivp(lambda t, y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]], (0, 60), [2.0, 0.0], rtol=1e-12,
                    atol=1e-12, dense_output=True, events=lambda t, y: y[1])
    ev = sol.t_events[0]
    ev = ev[sol.sol(ev)[0] > 0]                                   # maxima of x: v = 0 with x > 0
    T_ref = ev[-1] - ev[-2]
    x_max = sol.sol(ev[-1])[0]
    res = type("Transient", (), {})()
    res.t = np.linspace(30, 60, 30001)
    vals = sol.sol(res.t)
    res.values = {"x": vals[0], "v": vals[1]}
    res.keys = res.values.keys
    res.__class__.__getitem__ = lambda self, n: self.values[n]
    po = ls.periodic_orbit(m, guess=res, mesh=60)
    assert po.period == pytest.approx(T_ref, abs=1e-8)
    assert po.extremes("x")[1] == pytest.approx(x_max, abs=1e-8)
    assert po.stable and abs(po.trivial - 1) < 1e-8


# -- results and errors ------------------------------------------------------------------------------------
def test_result_api():
    po = ls.periodic_orbit(normal_form(0.25), period=6.0, guess=lambda t: {"x": 0.4 * np.cos(t),
                                                                           "y": 0.4 * np.sin(t)}, mesh=10)
    assert po.t[0] == 0 and po.t[-1] == pytest.approx(po.period)
    assert po.x.shape == (len(po.t), 2) and np.allclose(po.x[0], po.x[-1])
    assert np.array_equal(po["y"], po.x[:, 1])
    df = po.to_pandas()
    assert list(df.columns) == ["x", "y"] and df.index.name == "t"
    fig = po.plot()
    assert fig.axes[0].get_xlabel() == "t over one period"
    assert "PeriodicOrbit" in repr(po)
    with pytest.raises(ls.UnknownNameError):
        po["q"]


def test_errors():
    m = hutchinson()
    with pytest.raises(ModelError, match="one start"):
        ls.periodic_orbit(m)
    with pytest.raises(ModelError, match="one start"):
        ls.periodic_orbit(m, guess=lambda t: [1.0], period=4.0, hopf=HOPF)
    with pytest.raises(ModelError, match="needs its `period`"):
        ls.periodic_orbit(m, guess=lambda t: [1.0])
    with pytest.raises(ModelError, match="mesh"):
        ls.periodic_orbit(m, guess=lambda t: [1.0], period=4.0, mesh=2)
    with pytest.raises(ModelError, match="params"):
        ls.periodic_orbit(m, guess=lambda t: [1.0], period=4.0, params={"k": 1.0})
    with pytest.raises(ConvergenceError, match="equilibrium"):      # a constant guess: the equilibrium
        ls.periodic_orbit(m, guess=lambda t: [1.0 + 1e-3 * np.sin(np.pi * t / 2)], period=4.0, params={"r": 1.4})
    res = ls.simulate(m, 30.0, method="rk4", h=0.01, params={"r": 1.2}, start={"x": 1.0})
    with pytest.raises(ModelError, match="does not oscillate"):
        ls.periodic_orbit(m, guess=res, params={"r": 1.2})


def test_mesh_adaptation_on_a_relaxation_oscillation():
    """Van der Pol with μ = 6 (fast jumps): on 40 intervals the uniform mesh misses the jumps (the trivial
    multiplier is far from 1, and the orbit's notes say so); one adaptation pass cuts the period error
    against solve_ivp and the trivial multiplier's error by more than 10."""
    from scipy.integrate import solve_ivp
    mu = 6.0
    m = ls.Model("vdp6")
    x = m.state("x", 2.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, mu * (1 - x ** 2) * v - x)
    sol = solve_ivp(lambda t, y: [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]], (0, 120), [2.0, 0.0], rtol=1e-12,
                    atol=1e-12, dense_output=True, events=lambda t, y: y[1])
    ev = sol.t_events[0]
    ev = ev[sol.sol(ev)[0] > 0]
    T_ref = ev[-1] - ev[-2]
    po = ls.periodic_orbit(m, guess=lambda t: sol.sol(ev[-2] + t), period=T_ref * 1.01, mesh=40)
    pa = ls.periodic_orbit(m, guess=po, mesh=40, adapt=1)
    assert any("does not resolve the orbit" in n for n in po.notes)
    assert abs(pa.period - T_ref) < abs(po.period - T_ref) / 10
    assert abs(pa.trivial - 1) < abs(po.trivial - 1) / 10
    assert not np.allclose(np.diff(pa.mesh), 1 / 40)


def test_multiplier_crossings_are_flagged():
    """The flags read the multipliers: −1 (period doubling), +1 besides the trivial one (fold), a complex
    pair (torus); orbits made up here with given multipliers."""
    from lpre_sym.analysis.periodic import _events
    from lpre_sym.results.orbit import OrbitBranch, PeriodicOrbit

    def orbit(p, mu):
        return PeriodicOrbit(1.0, np.linspace(0, 1, 4), 2, np.zeros((1, 6)), np.zeros((0, 6)), ("x",), (),
                             np.array([1.0] + mu, dtype=complex), {"a": p})
    orbits = [orbit(0.0, [-0.9, 0.5]), orbit(1.0, [-1.1, 0.5]), orbit(2.0, [-1.1, 1.2]),
              orbit(3.0, [-1.1, 1.2, 0.3 + 0.9j, 0.3 - 0.9j]), orbit(4.0, [-1.1, 1.2, 0.6 + 0.9j, 0.6 - 0.9j])]
    ev = _events(orbits, "a")
    assert [(e.kind, e.parameter, e.index) for e in ev] == [("period_doubling", 0.5, 1), ("fold", 1.5, 2),
                                                            ("torus", 3.5, 4)]
    br = OrbitBranch("a", orbits, ev)
    assert br.period_doubling.tolist() == [False, True, False, False, False]
    assert br.fold.tolist() == [False, False, True, False, False]
    assert br.stable.tolist() == [True, False, False, False, False]

"""Transients against references that do not come from our code."""
import math
import warnings

import numpy as np
import pytest
import sympy as sp

import lpre_sym.integrate.dde_fixed as dde_fixed_mod
import lpre_sym.integrate.fixed as fixed_mod
import lpre_sym.integrate.integrators as integrators_mod
import lpre_sym.integrate.step_check as step_check_mod
from lpre_sym.errors import (DelayError, InputSamplingWarning, ModelError, SimulationError, SpecError,
                             StepSizeWarning)
from lpre_sym.model import Model
from lpre_sym import inflation_check, simulate


def _orders(errs):
    errs = np.asarray(errs)
    return np.log2(errs[:-1] / errs[1:])


# ---------------------------------------------------------------------------
# fixed-step methods
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("meth,order", [("euler", 1), ("rk2", 2), ("heun", 2), ("rk4", 4), ("merson", 4)])
def test_empirical_order_by_halving(meth, order):
    # x' = -x^2, x(0) = 1  ->  x = 1/(1 + t)
    m = Model("riccati")
    x = m.state("x", 1.0)
    m.ode(x, -x**2)
    hs = [0.1, 0.05, 0.025] if order < 4 else [0.2, 0.1, 0.05]
    errs = [abs(simulate(m, 2.0, method=meth, h=h)["x"][-1] - 1 / 3) for h in hs]
    assert _orders(errs) == pytest.approx([order, order], abs=0.15)


def test_paper_example_h_equals_two_tau():
    # τ x' + x = 0 with h = 2τ: Euler gives x0·(-1)^k, RK2 gives x0 (paper 2, eqs. 15-17)
    tau = 0.05
    m = Model("aperiodic")
    x = m.state("x", 3.0)
    m.ode(x, -x / tau)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StepSizeWarning)
        eu = simulate(m, 1.0, method="euler", h=2 * tau)
        r2 = simulate(m, 1.0, method="rk2", h=2 * tau)
    k = np.arange(eu.t.size)
    np.testing.assert_allclose(eu["x"], 3.0 * (-1.0) ** k, rtol=1e-12)
    np.testing.assert_allclose(r2["x"], 3.0, rtol=1e-12)
    assert eu.cost == {"steps": 10, "rhs_evals": 10, "rejected": 0}
    assert r2.cost["rhs_evals"] == 20


def test_time_varying_input_keeps_the_order():
    # x' = -x + sin t: closed form; the traced input is evaluated at every stage time
    m = Model("forced")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, -x + u)
    exact = 0.5 * (math.sin(3) - math.cos(3) + math.exp(-3))
    errs = [abs(simulate(m, 3.0, method="rk4", h=h, inputs={"u": np.sin})["x"][-1] - exact) for h in (0.2, 0.1)]
    assert _orders(errs)[0] == pytest.approx(4, abs=0.2)
    with pytest.warns(InputSamplingWarning):
        res = simulate(m, 3.0, method="rk4", h=0.1, inputs={"u": lambda t: math.sin(t)})
    assert abs(res["x"][-1] - exact) == pytest.approx(errs[1], rel=1e-9)
    assert any("sampled" in n for n in res.notes)
    np.testing.assert_allclose(res["u"], np.sin(res.t), atol=1e-15)


# ---------------------------------------------------------------------------
# exact delays against the method of steps (sympy)
# ---------------------------------------------------------------------------

def _method_of_steps(a, b, tau, T):
    """x' = a x + b x(t - tau), x = 1 on [-tau, 0]: piecewise closed form, evaluated at T."""
    t, s = sp.symbols("t s")
    start, x0 = sp.Integer(0), sp.Integer(1)
    prev = lambda q: sp.Integer(1)  # noqa: E731
    while True:
        sol = sp.exp(a * (t - start)) * (x0 + sp.integrate(sp.exp(-a * (s - start)) * b * prev(s - tau),
                                                            (s, start, t)))
        if start + tau >= T:
            return float(sol.subs(t, T))
        # on the next interval s - tau runs over exactly this one: no Piecewise needed
        f = sp.Lambda(t, sp.expand(sol))
        prev = (lambda q, f=f: f(q))
        x0 = sol.subs(t, start + tau)
        start = start + tau


def test_exact_delay_orders_against_method_of_steps():
    exact = _method_of_steps(0, -1, sp.Integer(1), 3)
    m = Model("dde")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 1.0, name="d"))
    for meth, order in (("euler", 1), ("rk2", 2)):
        errs = [abs(simulate(m, 3.0, method=meth, h=1 / n)["x"][-1] - exact) for n in (10, 20, 40)]
        assert _orders(errs) == pytest.approx([order, order], abs=0.12), meth
    # the solution is a cubic on each [k, k+1]: RK4 over the cubic Hermite history is exact
    for n in (10, 20, 40):
        assert abs(simulate(m, 3.0, method="rk4", h=1 / n)["x"][-1] - exact) < 1e-14


def test_exact_delay_not_a_multiple_of_h():
    # τ = 0.7 with h = 1/12 … (τ/h = 8.4, 16.8, …): steps split at the breaking points keep the orders
    exact = _method_of_steps(sp.Rational(-1, 2), -1, sp.Rational(7, 10), 2)
    m = Model("dde2")
    x = m.state("x", 1.0)
    m.ode(x, -0.5 * x - m.delay(x, 0.7, name="d"))
    for meth, order in (("rk2", 1.8), ("rk4", 3.5)):
        errs = [abs(simulate(m, 2.0, method=meth, h=h)["x"][-1] - exact) for h in (1 / 12, 1 / 24, 1 / 48)]
        assert np.all(_orders(errs) > order), meth
        assert errs[-1] < 1e-4
    res = simulate(m, 2.0, method="rk4", h=1 / 12)
    assert any("split at breaking points" in n for n in res.notes)


def test_delay_shorter_than_step_extrapolates():
    # τ = 0.75 h at the coarsest step: stencils reach the current step and extrapolate
    exact = _method_of_steps(sp.Integer(-1), sp.Integer(-2), sp.Rational(6, 100), sp.Rational(24, 100))
    m = Model("short")
    x = m.state("x", 1.0)
    m.ode(x, -x - 2.0 * m.delay(x, 0.06, name="d"))
    res = simulate(m, 0.24, method="rk2", h=0.08)
    assert any("extrapolated" in n for n in res.notes)
    errs = [abs(simulate(m, 0.24, method="rk2", h=h)["x"][-1] - exact) for h in (0.08, 0.04, 0.02)]
    # documented order loss (extrapolated stencils, breaking points inside steps): still convergent
    assert np.all(_orders(errs) > 0.9) and errs[-1] < 2e-4


def test_delays_spec_simulates_the_approximated_model():
    m = Model("dde")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.5, name="d"))
    exact = simulate(m, 3.0, method="rk4", h=0.01)
    approx = simulate(m, 3.0, method="rk4", h=0.01, delays="pade:4")
    assert "d.x1" in approx.names["states"] or len(approx.names["states"]) == 5
    assert np.max(np.abs(approx["x"] - exact["x"])) < 2e-3
    cv = simulate(m, 3.0, method="cvodes", h=0.01, delays="pade:4", rtol=1e-9, atol=1e-11)
    assert np.max(np.abs(cv["x"] - approx["x"])) < 1e-6
    with pytest.raises(DelayError, match="delays=SPEC"):
        simulate(m, 1.0, method="cvodes")


def test_long_runs_are_chunked_identically(monkeypatch):
    def build():   # a fresh model each time: the run plans are memoised on the frozen system
        m = Model("dde")
        x = m.state("x", 1.0)
        m.ode(x, -m.delay(x, 0.3, name="d"))
        return m
    for delay_history in ("dense", "register"):
        whole = simulate(build(), 2.0, method="rk4", h=0.01, delay_history=delay_history)
        with monkeypatch.context() as mp:
            mp.setattr(fixed_mod, "_CHUNK_STEPS", 7)       # chunks of 7 steps, the last one padded
            mp.setattr(dde_fixed_mod, "_CHUNK_STEPS", 7)
            chunked = simulate(build(), 2.0, method="rk4", h=0.01, delay_history=delay_history)
        np.testing.assert_array_equal(whole["x"], chunked["x"])


# ---------------------------------------------------------------------------
# DAEs
# ---------------------------------------------------------------------------

def _dae():
    # x' = -z, z^2 = x (z > 0): the reduced ODE x' = -sqrt(x) has x = (2 - t/2)^2 from x0 = 4
    m = Model("dae")
    x = m.state("x", 4.0)
    z = m.algebraic("z", 1.0)   # a poor guess: the start is made consistent
    m.ode(x, -z)
    m.alg(z**2 - x, name="root")
    m.output("y", 3 * z)
    return m


@pytest.mark.parametrize("meth,tol", [("rk4", 1e-10), ("rk2", 1e-4), ("idas", 1e-6), ("merson-adaptive", 1e-6)])
def test_dae_against_reduced_ode(meth, tol):
    res = simulate(_dae(), 2.0, method=meth, h=0.01, rtol=1e-8, atol=1e-10)
    ex = (2 - res.t / 2) ** 2
    np.testing.assert_allclose(res["x"], ex, atol=tol)
    np.testing.assert_allclose(res["z"], np.sqrt(ex), atol=tol)
    np.testing.assert_allclose(res["y"], 3 * np.sqrt(ex), atol=3 * tol)


def test_step_lag_changes_the_transient():
    # selector-like DAE: X' = k (p1 - pset); force balance p1 = p2 + c X; flow p1 + p2 = P - a X.
    def build():
        m = Model("sel")
        X = m.state("X", 0.0)
        p1 = m.algebraic("p1", 1.0)
        p2 = m.algebraic("p2", 1.0)
        m.ode(X, -4.0 * (p1 - 1.0))
        m.alg(p1 - p2 - 0.5 * X, name="force")
        m.alg(p1 + p2 - 3.0 + 0.2 * X, name="flow")
        return m
    # reduced: p1 = 1.5 + 0.15 X  ->  X' = -0.6 X - 2: X = (2/0.6)(e^{-0.6 t} - 1)
    t_end = 3.0
    exact = (2 / 0.6) * (math.exp(-0.6 * t_end) - 1)
    plain = simulate(build(), t_end, method="euler", h=0.05)
    lagged = simulate(build(), t_end, method="euler", h=0.05, step_lag={"p2": "flow"})
    e_plain = abs(plain["X"][-1] - exact)
    e_lag = abs(lagged["X"][-1] - exact)
    assert e_plain < 0.02
    assert e_lag > 3 * e_plain
    # without lagging both equations hold at every step; with it, the force balance is off
    np.testing.assert_allclose(plain["p1"] - plain["p2"], 0.5 * plain["X"], atol=1e-10)
    assert np.max(np.abs(lagged["p1"] - lagged["p2"] - 0.5 * lagged["X"])) > 1e-3


# ---------------------------------------------------------------------------
# integrators, inputs
# ---------------------------------------------------------------------------

def test_cvodes_sinusoidal_input_closed_form():
    m = Model("forced")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, -2 * x + u)
    w = 3.0
    t_out = np.linspace(0, 4, 41)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputSamplingWarning)   # np.sin is traced: no sampling
        res = simulate(m, 4.0, method="cvodes", inputs={"u": lambda t: np.sin(w * t)}, t_out=t_out,
                       rtol=1e-10, atol=1e-12)
    t = res.t
    ex = (2 * np.sin(w * t) - w * np.cos(w * t) + w * np.exp(-2 * t)) / (4 + w**2)
    np.testing.assert_allclose(res["x"], ex, atol=1e-8)
    np.testing.assert_allclose(res["u"], np.sin(w * t), atol=1e-15)
    assert res.cost["steps"] > 0 and res.cost["rhs_evals"] > 0


def test_unknown_inputs_and_bad_options():
    m = Model("m")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, u - x)
    with pytest.raises(ModelError, match="'uu'"):
        simulate(m, 1.0, inputs={"uu": 1.0})
    with pytest.raises(SpecError, match="rk5"):
        simulate(m, 1.0, method="rk5")
    with pytest.raises(SpecError, match="idas"):
        simulate(_dae(), 1.0, method="cvodes")
    with pytest.raises(TypeError):
        simulate(m, 1.0, stepsize=0.1)


# ---------------------------------------------------------------------------
# step-size warning, limits, NaN, adaptive step collapse
# ---------------------------------------------------------------------------

def test_step_size_warning_names_eigenvalue_and_safe_step():
    m = Model("fast")
    x = m.state("x", 1.0)
    m.ode(x, -100.0 * x)
    with pytest.warns(StepSizeWarning, match=r"-100.*h = 0\.02"):
        simulate(m, 0.1, method="euler", h=0.03)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StepSizeWarning)
        simulate(m, 0.1, method="euler", h=0.01)


def test_step_size_warning_hidden_instability():
    # x'' - 0.01 x' + x = 0: unstable (Re λ = +0.005); RK4 with h = 1.5 damps it
    m = Model("osc")
    x = m.state("x", 1.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, -x + 0.01 * v)
    with pytest.warns(StepSizeWarning, match="look stable"):
        res = simulate(m, 30.0, method="rk4", h=1.5)
    assert abs(res["x"][-1]) < 1.0    # the numerical solution decays although the system grows


def test_limits_clamp_the_state():
    m = Model("stop")
    x = m.state("x", 0.0)
    m.ode(x, 1.0)
    m.limit(x, hi=0.5)
    m.output("y", 2 * x)
    res = simulate(m, 1.0, method="rk4", h=0.01)
    np.testing.assert_allclose(res["x"], np.minimum(res.t, 0.5), atol=1e-12)
    assert res["y"][-1] == pytest.approx(1.0)


def test_nan_stops_with_time_variable_and_partial_result():
    m = Model("blowup")
    x = m.state("x", 1.0)
    m.ode(x, x**2)   # x = 1/(1 - t): blows up at t = 1
    with pytest.raises(SimulationError, match=r"t = 1\.\d+.*'x'") as info:
        simulate(m, 2.0, method="euler", h=0.01)
    part = info.value.result
    assert part is not None and part.t[-1] < 1.5 and np.all(np.isfinite(part["x"]))


def test_merson_adaptive_rejections_on_stiff_model():
    def build(k):
        m = Model("stiff")
        a = m.state("a", 1.0)
        b = m.state("b", 1.0)
        m.ode(a, -k * (a - b))
        m.ode(b, -b)
        return m
    soft = simulate(build(1.0), 1.0, method="merson-adaptive", h=1e-3, rtol=1e-5, atol=1e-8)
    stiff = simulate(build(1e4), 1.0, method="merson-adaptive", h=1e-3, rtol=1e-5, atol=1e-8)
    assert soft["b"][-1] == pytest.approx(math.exp(-1), rel=1e-5)
    assert stiff["b"][-1] == pytest.approx(math.exp(-1), rel=1e-4)
    # the slow solution is the same, but the step collapses to the stability limit ~3.5/1e4
    assert stiff.cost["steps"] > 100 * soft.cost["steps"]
    assert stiff.cost["rejected"] > 50
    assert stiff.cost["rhs_evals"] == 5 * (stiff.cost["steps"] + stiff.cost["rejected"])


# ---------------------------------------------------------------------------
# multirate, inflation check, jit
# ---------------------------------------------------------------------------

def test_multirate_substeps_stabilise_the_fast_element():
    m = Model("mr")
    a = m.state("valve.a", 0.0)
    b = m.state("b", 0.0)
    m.ode(a, -500.0 * (a - b))
    m.ode(b, 1.0 - b)
    with pytest.warns(StepSizeWarning):
        with pytest.raises(SimulationError):
            simulate(m, 10.0, method="euler", h=0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StepSizeWarning)
        res = simulate(m, 1.0, method="euler", h=0.01, substeps={"valve.": 10})
    assert res["b"][-1] == pytest.approx(1 - math.exp(-1), abs=5e-3)
    assert res["valve.a"][-1] == pytest.approx(res["b"][-1], abs=1e-2)
    assert res.cost["rhs_evals"] == 100 * 11


def test_inflation_check_detects_a_harmful_inflation():
    # a fast element (time constant T_s, an inflated small factor) drives a slow one (1 s)
    def build(T_s=0.01):
        m = Model("drive")
        x = m.state("x", 0.0)
        y = m.state("y", 0.0)
        u = m.input("u", 1.0)
        Ts = m.parameter("T_s", T_s)
        m.ode(x, (u - x) / Ts)
        m.ode(y, x - y)
        return m
    kw = dict(factor=5, inflated=["T_s"], method="euler", h=1e-3, f_cut=2.0, names=["y"])
    harmless = inflation_check(build, 3.0, params={"T_s": 0.01}, **kw)
    harmful = inflation_check(build, 3.0, params={"T_s": 0.3}, **kw)
    # closed form of y for a first-order lag chain: largest difference between T_s and T_s/5
    t = np.linspace(0, 3, 3001)

    def y_exact(T):
        return 1 - (np.exp(-t) - T * np.exp(-t / T)) / (1 - T)
    for rep, T in ((harmless, 0.01), (harmful, 0.3)):
        ref = np.max(np.abs(y_exact(T) - y_exact(T / 5)))
        assert rep.differences["y"] == pytest.approx(ref, rel=0.1, abs=2e-3)
    assert harmless.ok and harmless.max_relative < 0.02
    assert not harmful.ok and harmful.worst == "y"
    assert harmful.reference.h == pytest.approx(2e-4)
    with pytest.raises(ModelError, match="mass"):
        inflation_check(build, 1.0, inflated=["mass"])


def test_jit_matches_the_graph():
    m = _dae()
    a = simulate(m, 1.0, method="rk4", h=0.01)
    b = simulate(m, 1.0, method="rk4", h=0.01, jit=True)
    np.testing.assert_allclose(b["x"], a["x"], rtol=1e-12)


def test_result_to_dict_and_names():
    res = simulate(_dae(), 0.1, method="euler", h=0.05)
    d = res.to_dict()
    assert d["names"]["states"] == ["x"] and d["names"]["algebraics"] == ["z"]
    assert len(d["t"]) == 3 and set(d["values"]) == {"x", "z", "y"}
    assert res.method == "euler" and res.h == 0.05


# ---------------------------------------------------------------------------
# caching, vectorised step advice (issue 12)
# ---------------------------------------------------------------------------

def test_step_advice_vectorised_equals_one_ray_scan_per_eigenvalue():
    from lpre_sym.methods import boundary_along_ray, step_advice
    rng = np.random.default_rng(3)
    lam = np.concatenate([-rng.uniform(0.1, 1e4, 12), -rng.uniform(0.1, 100, 12) + 1j * rng.uniform(-1e3, 1e3, 12),
                          [2j, -3j, -7.0, 0.5, 3 + 40j, 0.0]])   # axes, unstable, zero
    for meth in ("euler", "rk2", "rk4", "merson"):
        adv = step_advice(lam, method=meth)
        for v, hs, ha in adv.table:
            v = complex(v)
            assert ha == pytest.approx(boundary_along_ray(meth, v, "accuracy") / abs(v), rel=1e-13, abs=0)
            if v.real <= 0:
                assert hs == pytest.approx(boundary_along_ray(meth, v, "stability") / abs(v), rel=1e-13, abs=0)
    # the closed forms on the real axis: Euler |1 + z| <= 1 up to z = -2, RK4 up to 2.785...
    assert step_advice([-10.0], method="euler").h_stable == pytest.approx(0.2, rel=1e-14)
    assert step_advice([-1.0, -0.5j], method="rk4").table[0][1] == pytest.approx(2.785293563405282, rel=1e-12)


def test_repeated_runs_reuse_the_stepper_and_the_step_check(monkeypatch):
    m = Model("fast")
    x = m.state("x", 1.0)
    m.ode(x, -100.0 * x)
    calls = {"eigs": 0, "build": 0}
    real_eigs, real_build = step_check_mod._jacobian_eigs, integrators_mod.build_stepper

    def eigs(*a, **k):
        calls["eigs"] += 1
        return real_eigs(*a, **k)

    def build(*a, **k):
        calls["build"] += 1
        return real_build(*a, **k)
    monkeypatch.setattr(step_check_mod, "_jacobian_eigs", eigs)
    monkeypatch.setattr(integrators_mod, "build_stepper", build)
    runs = []
    for _ in range(3):
        with pytest.warns(StepSizeWarning, match="-100"):   # the warning is repeated from the memo
            runs.append(simulate(m, 0.3, method="euler", h=0.03))
    assert calls == {"eigs": 1, "build": 1}
    np.testing.assert_array_equal(runs[0]["x"], runs[2]["x"])
    simulate(m, 0.3, method="euler", h=0.01)                    # another h: built and checked again
    assert calls == {"eigs": 2, "build": 2}
    m.parameter("k", 1.0)                                       # a changed model: a new System, new memo
    simulate(m, 0.3, method="euler", h=0.01)
    assert calls == {"eigs": 3, "build": 3}

"""Inputs given as steps (``ls.steps``) are integrated exactly by every path.

The model is the lag ``x' = (u - x)/T1`` (and ``x' = (u(t - τ) - x)/T1`` with an exact delay) driven by a
piecewise-constant ``u``: its closed form is the lag's exponential approach piece by piece, so every error
below is the method's own. A callable with the same values is sampled across the jump (first order); the
same values as :func:`lpre_sym.steps` are integrated with the method's order, jumps on or off the step grid,
for the fixed-step Runge–Kutta and multistep methods, the adaptive pairs and CVODES/IDAS, compiled or not.

``python tests/test_step_inputs.py`` prints the error and order table per method.
"""

import math

import casadi as ca
import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.integrate.integrators import integrator

T1 = 0.25
TAU = 0.1
V0 = 0.2                                       # u before its first jump (x starts at 0: never at rest)
ON_GRID = [(0.35, 1.0), (0.6, -0.5)]           # multiples of every h below
OFF_GRID = [(0.3579, 1.0), (0.6123, -0.5)]     # inside steps
SEVERAL = [(0.2, 1.0), (0.5003, -1.0), (0.5007, 2.0), (0.8, 0.5)]   # two jumps inside one step of 1e-3

RK = ["euler", "rk2", "heun", "rk4", "merson", "bs32", "rk2-pc"]
MULTISTEP = ["ab2", "ab3", "ab4", "bdf2", "trapezoid", "implicit-euler"]
FIXED = RK + MULTISTEP


def closed_form(t, jumps, v0=V0, x0=0.0, shift=0.0):
    """x(t) of x' = (u(t - shift) - x)/T1, x(0) = x0, u = v0 before its first jump (also before t = 0)."""
    t = np.asarray(t, float)
    out = np.empty(t.shape)
    for i, ti in enumerate(t.ravel()):
        x, tp, u = x0, 0.0, v0
        for tj, vj in jumps:
            tj = tj + shift
            if tj > ti:
                break
            x = u + (x - u) * math.exp(-(tj - tp) / T1)
            tp, u = tj, vj
        out.ravel()[i] = u + (x - u) * math.exp(-(ti - tp) / T1)
    return out


@pytest.fixture(scope="module")
def lag():
    m = ls.Model("step_lag")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, (u - x) / T1)
    m.output("y", 2 * x + u)
    return m


@pytest.fixture(scope="module")
def delayed_lag():
    m = ls.Model("step_delayed_lag")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, (m.delay(u, TAU, name="du") - x) / T1)
    return m


@pytest.fixture(scope="module")
def state_delay_lag():
    """A delay of the state, not of the input: the delayed expression does not jump, its slope does."""
    m = ls.Model("step_state_delay_lag")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, (u - x) / T1 - 0.5 * m.delay(x, TAU))
    m.output("y", x + u)
    return m


@pytest.fixture(scope="module")
def dae_lag():
    m = ls.Model("step_dae_lag")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, (z - x) / T1)
    m.alg(z - u)
    return m


def _error(model, method, h, jumps, shift=0.0, **kw):
    r = ls.simulate(model, 1.0, method=method, h=h, inputs={"u": ls.steps(V0, jumps)}, warn=False, **kw)
    return float(np.max(np.abs(r["x"] - closed_form(r.t, jumps, shift=shift)))), r


def _orders(model, method, jumps, shift=0.0, hs=None):
    p = integrator(method).order
    hs = hs or ((0.02, 0.01) if p >= 3 else (0.004, 0.002))
    errs = [_error(model, method, h, jumps, shift)[0] for h in hs]
    return errs, math.log2(errs[0] / errs[1]), p


# -- the issue: RK4 at h = 1e-3 ------------------------------------------------------------------------


def test_rk4_step_at_h_1e3_against_the_closed_form(lag):
    """The CLI's step as a callable is off by about h·Δu/6 (its jump sampled at the stages); as steps it
    is the closed form to rounding."""
    def callable_step(t):
        return ca.if_else(t >= 0.5, 1.0, 0.0) if isinstance(t, (ca.SX, ca.MX)) else np.where(np.asarray(t) >= 0.5,
                                                                                             1.0, 0.0)
    jumps = [(0.5, 1.0)]
    r = ls.simulate(lag, 1.0, method="rk4", h=1e-3, inputs={"u": callable_step}, warn=False)
    assert np.max(np.abs(r["x"] - closed_form(r.t, jumps, v0=0.0))) > 1e-5
    err, res = _error(lag, "rk4", 1e-3, jumps)
    assert err < 1e-10
    assert any("1 jump(s) integrated exactly" in n for n in res.notes)


# -- the order of every fixed-step method, jumps on and off the grid -------------------------------


@pytest.mark.parametrize("method", FIXED)
@pytest.mark.parametrize("jumps", [ON_GRID, OFF_GRID], ids=["on-grid", "off-grid"])
def test_fixed_step_methods_keep_their_order(lag, method, jumps):
    errs, order, p = _orders(lag, method, jumps)
    assert abs(order - p) < 0.35, (errs, order)
    assert errs[1] < 50 * (0.01 if p >= 3 else 0.002) ** p


@pytest.mark.parametrize("method", ["rk4", "ab3", "bdf2"])
def test_several_jumps_in_one_input_two_in_one_step(lag, method):
    err, r = _error(lag, method, 1e-3, SEVERAL)
    p = integrator(method).order
    assert err < 50 * 1e-3 ** p
    assert r.cost["steps"] == 1000 + 2    # the step with two jumps is taken in three parts
    assert any("4 jump(s)" in n and "1 step(s) split" in n for n in r.notes)


def test_values_at_a_jump_are_those_right_of_it(lag, dae_lag):
    """At a jump on the grid the input is its new value, the outputs and algebraic variables are solved
    with it (the states are continuous)."""
    for method in ("rk4", "ab3", "merson-adaptive", "cvodes"):
        r = ls.simulate(lag, 1.0, method=method, h=0.01, t_out=np.array([0.0, 0.35, 1.0]),
                        inputs={"u": ls.steps(0.0, ON_GRID)}, warn=False)
        assert r["u"][1] == pytest.approx(1.0, abs=1e-12), method   # (t_out: interpolated within rounding)
        assert r["y"][1] == pytest.approx(2 * r["x"][1] + 1.0, abs=1e-12), method
    for method in ("rk4", "ab3", "bdf2", "merson-adaptive", "idas"):
        r = ls.simulate(dae_lag, 1.0, method=method, h=0.01, t_out=np.array([0.0, 0.35, 0.6, 1.0]),
                        inputs={"u": ls.steps(V0, ON_GRID)}, warn=False)
        assert r["z"].tolist() == pytest.approx([V0, 1.0, -0.5, -0.5], abs=1e-12), method
        assert np.max(np.abs(r["x"] - closed_form(r.t, ON_GRID))) < 1e-3, method


def test_a_multistep_method_restarts_after_each_jump(lag):
    r = ls.simulate(lag, 1.0, method="ab3", h=0.01, inputs={"u": ls.steps(0.0, OFF_GRID)}, warn=False)
    # the first start (2 steps), then per jump: the two parts of the split step and 2 steps after it
    assert r.cost["starter_steps"] == 2 + 2 * (2 + 2)
    assert any("AB3 restarted with its starter" in n for n in r.notes)


# -- adaptive methods and SUNDIALS ---------------------------------------------------------------------


@pytest.mark.parametrize("method", ["merson-adaptive", "bs32-adaptive", "cvodes", "idas"])
@pytest.mark.parametrize("jumps", [ON_GRID, OFF_GRID, SEVERAL], ids=["on-grid", "off-grid", "several"])
def test_adaptive_and_sundials_follow_the_tolerance(lag, method, jumps):
    errs = []
    for rtol in (1e-6, 1e-9):
        r = ls.simulate(lag, 1.0, method=method, h=0.01, rtol=rtol, atol=1e-2 * rtol,
                        inputs={"u": ls.steps(V0, jumps)})
        errs.append(float(np.max(np.abs(r["x"] - closed_form(r.t, jumps)))))
    assert errs[0] < 2e-5 and errs[1] < 2e-8, errs
    assert any("integrated exactly" in n for n in r.notes)


def test_the_callable_is_smeared_where_steps_are_not_for_sundials(lag):
    def ramp_free(t):   # the same values, sampled by CVODES wherever it steps
        return ca.if_else(t >= 0.3579, 1.0, 0.0) if isinstance(t, (ca.SX, ca.MX)) else \
            np.where(np.asarray(t) >= 0.3579, 1.0, 0.0)
    a = ls.simulate(lag, 1.0, method="cvodes", rtol=1e-10, atol=1e-12, inputs={"u": ls.steps(0.0, [(0.3579, 1.0)])})
    b = ls.simulate(lag, 1.0, method="cvodes", rtol=1e-10, atol=1e-12, inputs={"u": ramp_free})
    exact = closed_form(a.t, [(0.3579, 1.0)], v0=0.0)
    assert np.max(np.abs(a["x"] - exact)) < 1e-8
    assert a.cost["steps"] < b.cost["steps"]   # no search for the jump


# -- exact delays: the jumps propagate as breaking points ---------------------------------------------


@pytest.mark.parametrize("method", ["euler", "rk2", "rk4", "merson", "bs32"])
@pytest.mark.parametrize("jumps", [ON_GRID, OFF_GRID], ids=["on-grid", "off-grid"])
def test_exact_delays_a_delayed_step_input(delayed_lag, method, jumps):
    errs, order, p = _orders(delayed_lag, method, jumps, shift=TAU)
    assert abs(order - p) < 0.35, (errs, order)


@pytest.mark.parametrize("method", ["merson-adaptive", "bs32-adaptive"])
def test_exact_delays_adaptive(delayed_lag, method):
    r = ls.simulate(delayed_lag, 1.0, method=method, rtol=1e-9, atol=1e-11, inputs={"u": ls.steps(V0, SEVERAL)})
    assert np.max(np.abs(r["x"] - closed_form(r.t, SEVERAL, shift=TAU))) < 2e-8


def test_exact_delays_a_delayed_expression_of_state_and_step_keeps_the_order():
    """e = x + u jumps with u, and its slope jumps at T + τ: rk4's order by halving h (three runs)."""
    m = ls.Model("step_smooth_delay")
    x = m.state("x", 0.3)
    u = m.input("u", 0.0)
    m.ode(x, (m.delay(x + u, 0.13) - 1.5 * x) / T1 + 0.3)
    out = []
    for h in (0.004, 0.002, 0.001):
        r = ls.simulate(m, 1.0, method="rk4", h=h, t_out=np.linspace(0, 1, 11), warn=False,
                        inputs={"u": ls.steps(0.0, [(0.2, 1.0), (0.5003, -1.0)])})
        out.append(r["x"])
    order = math.log2(np.max(np.abs(out[0] - out[1])) / np.max(np.abs(out[1] - out[2])))
    assert abs(order - 4) < 0.4, order


# -- compiled paths: the same values ------------------------------------------------------------------


@pytest.mark.parametrize("method,model,jumps", [
    ("rk4", "lag", SEVERAL), ("ab3", "lag", SEVERAL), ("bdf2", "dae_lag", OFF_GRID), ("rk4", "dae_lag", OFF_GRID),
    ("rk4", "delayed_lag", SEVERAL), ("rk4", "state_delay_lag", SEVERAL),
    ("merson-adaptive", "lag", SEVERAL), ("bs32-adaptive", "dae_lag", SEVERAL),
    ("merson-adaptive", "state_delay_lag", SEVERAL)])
def test_jit_equals_the_python_loop(request, method, model, jumps):
    m = request.getfixturevalue(model)
    kw = dict(method=method, h=1e-3, inputs={"u": ls.steps(V0, jumps)}, warn=False, rtol=1e-9, atol=1e-11)
    a = ls.simulate(m, 1.0, **kw)
    b = ls.simulate(m, 1.0, jit=True, **kw)
    assert a.t.shape == b.t.shape
    for name in a.values:
        assert np.max(np.abs(a[name] - b[name])) <= 1e-12, name


def test_exact_delays_of_the_state_adaptive_against_a_fine_fixed_step(state_delay_lag):
    to = np.linspace(0, 1, 21)
    kw = dict(inputs={"u": ls.steps(V0, SEVERAL)}, t_out=to)
    ref = ls.simulate(state_delay_lag, 1.0, method="rk4", h=1e-4, warn=False, **kw)
    for method in ("merson-adaptive", "bs32-adaptive"):
        r = ls.simulate(state_delay_lag, 1.0, method=method, rtol=1e-9, atol=1e-11, **kw)
        assert np.max(np.abs(r["x"] - ref["x"])) < 1e-8, method


def test_jit_adaptive_refuses_a_delayed_expression_that_jumps(delayed_lag):
    with pytest.raises(ls.SpecError, match="'du' jumps with the input 'u'.*jit=False"):
        ls.simulate(delayed_lag, 1.0, method="merson-adaptive", jit=True, inputs={"u": ls.steps(0.0, ON_GRID)})


def test_shift_registers_refuse_a_jump_inside_a_step():
    m = ls.Model("step_register")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, (u - x) / T1 - 0.1 * m.delay(x, 0.0015))
    with pytest.raises(ls.SpecError, match=r"input 'u' jumps at t = 0\.5003.*put the jump on it"):
        ls.simulate(m, 1.0, method="rk4", h=2e-3, inputs={"u": ls.steps(0.0, [(0.5003, 1.0)])}, warn=False)
    r = ls.simulate(m, 1.0, method="rk4", h=2e-3, inputs={"u": ls.steps(0.0, [(0.5, 1.0)])}, warn=False)
    assert np.all(np.isfinite(r["x"]))


# -- the object and its checks --------------------------------------------------------------------------


def test_steps_is_a_frozen_callable_value():
    u = ls.steps(1.0, [(0.2, 3.0), (0.4, -1.0)])
    assert isinstance(u, ls.Steps) and u == ls.Steps(1.0, ((0.2, 3.0), (0.4, -1.0))) and hash(u) == hash(u)
    assert u(np.array([0.0, 0.2, 0.3, 0.4, 9.0])).tolist() == [1.0, 3.0, 3.0, -1.0, -1.0]
    t = ca.SX.sym("t")
    assert float(ca.Function("f", [t], [u(t)])(0.2)) == 3.0
    with pytest.raises(AttributeError):
        u.start = 2.0


@pytest.mark.parametrize("bad,match", [
    (ls.steps(0.0, [(0.5, 1.0), (0.2, 2.0)]), "jump times of ls.steps must increase"),
    (ls.steps(0.0, [(0.5, 1.0), (0.5, 2.0)]), "jump times of ls.steps must increase"),
    (ls.steps(0.0, [(0.5, float("nan"))]), "value of jump 1 of ls.steps is nan"),
    (ls.steps(float("inf"), [(0.5, 1.0)]), "start value of ls.steps is inf"),
    (ls.steps(0.0, [(float("nan"), 1.0)]), "time of jump 1 of ls.steps is nan"),
    (ls.steps(0.0, [("soon", 1.0)]), "time of jump 1 of ls.steps must be a number"),
    (ls.steps("zero", [(0.5, 1.0)]), "start value of ls.steps must be a number"),
    (ls.steps(0.0, [(0.5, 1.0, 2.0)]), "jump 1 of ls.steps must be a \\(T, value\\) pair"),
    (ls.steps(0.0, 0.5), "expects the jumps as a sequence of \\(T, value\\) pairs"),
])
def test_a_bad_steps_value_names_the_input(lag, bad, match):
    with pytest.raises(ls.ModelError, match="input 'u': .*" + match):
        ls.simulate(lag, 1.0, method="rk4", h=0.01, inputs={"u": bad})


def test_jumps_before_the_start_and_after_the_end(lag):
    """A jump at or before t0 sets the start value; one after t_end does nothing."""
    ref = ls.simulate(lag, 1.0, method="rk4", h=0.01, inputs={"u": 2.0}, warn=False)
    for jumps in ([(-1.0, 2.0)], [(0.0, 2.0)], [(-1.0, 2.0), (5.0, 7.0)]):
        for method in ("rk4", "ab2", "merson-adaptive", "cvodes"):
            r = ls.simulate(lag, 1.0, method=method, h=0.01, t_out=ref.t, inputs={"u": ls.steps(0.0, jumps)},
                            warn=False)
            r2 = ls.simulate(lag, 1.0, method=method, h=0.01, t_out=ref.t, inputs={"u": 2.0}, warn=False)
            assert np.max(np.abs(r["x"] - r2["x"])) < 1e-12 and r["u"][0] == 2.0, (jumps, method)
    r = ls.simulate(lag, 1.0, method="rk4", h=0.01, inputs={"u": ls.steps(0.0, [(1.0, 5.0)])}, warn=False)
    assert r["u"][-1] == 5.0 and r["y"][-1] == pytest.approx(2 * r["x"][-1] + 5.0)   # the end: right of it
    assert np.max(np.abs(r["x"] - closed_form(r.t, [], v0=0.0))) < 1e-9


def test_a_callable_input_is_not_a_step_input(lag):
    r = ls.simulate(lag, 1.0, method="rk4", h=0.01, inputs={"u": lambda t: 0.5 + 0 * t}, warn=False)
    assert not any("jump" in n for n in r.notes)


# -- the table ------------------------------------------------------------------------------------------------


def _table():
    m = ls.Model("step_lag_table")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, (u - x) / T1)
    md = ls.Model("step_delayed_lag_table")
    x = md.state("x", 0.0)
    u = md.input("u", 0.0)
    md.ode(x, (md.delay(u, TAU) - x) / T1)
    print(f"x' = (u - x)/{T1}, u = ls.steps({V0}, {OFF_GRID}) (off the grid) or {ON_GRID} (on it); max |x - exact|")
    print("h = 0.02 and 0.01 for the methods of order 3 or more, 0.004 and 0.002 for the others")
    print(f"{'method':16s} {'p':>2s}  {'grid':4s} {'err(h)':>10s} {'err(h/2)':>10s} {'order':>6s}   "
          f"{'with delay τ = 0.1':>20s}")
    for method in FIXED:
        for label, jumps in (("off", OFF_GRID), ("on", ON_GRID)):
            errs, order, p = _orders(m, method, jumps)
            line = f"{method:16s} {p:2d}  {label:4s} {errs[0]:10.2e} {errs[1]:10.2e} {order:6.2f}"
            if method in RK:
                de, do, _ = _orders(md, method, jumps, shift=TAU)
                line += f"   {de[0]:10.2e} {de[1]:10.2e} {do:6.2f}"
            print(line)
    err = _error(m, "rk4", 1e-3, [(0.5, 1.0)])[0]
    r = ls.simulate(m, 1.0, method="rk4", h=1e-3, warn=False,
                    inputs={"u": lambda t: ca.if_else(t >= 0.5, 1.0, V0) if isinstance(t, ca.SX) else
                            np.where(np.asarray(t) >= 0.5, 1.0, V0)})
    cal = float(np.max(np.abs(r["x"] - closed_form(r.t, [(0.5, 1.0)]))))
    print(f"rk4, h = 1e-3, a step at 0.5: ls.steps {err:.2e}, the same values as a callable {cal:.2e}")
    for method in ("merson-adaptive", "bs32-adaptive", "cvodes", "idas"):
        row = []
        for rtol in (1e-6, 1e-9):
            r = ls.simulate(m, 1.0, method=method, h=0.01, rtol=rtol, atol=1e-2 * rtol,
                            inputs={"u": ls.steps(V0, SEVERAL)})
            row.append(float(np.max(np.abs(r["x"] - closed_form(r.t, SEVERAL)))))
        print(f"{method:16s} rtol 1e-6: {row[0]:.2e}   rtol 1e-9: {row[1]:.2e}")


if __name__ == "__main__":
    _table()

"""Exact delays as DDEs: orders off the step grid, adaptive methods, long delays, the refusal, delays='auto'.

The reference is the method of steps with scipy's DOP853 (rtol 1e-12), interval by interval between the
breaking points (no interval longer than the shortest delay), its dense output giving the history.
"""
import math
import warnings

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lpre_sym.integrate.history import DenseHistory, breaking_points
from lpre_sym.errors import DelayError, SimulationError, SpecError, StepSizeWarning
from lpre_sym.model import Model
from lpre_sym import simulate


def method_of_steps(f, taus, past, x0, t_end, levels=6):
    """x' = f(t, x, [x(t - tau_k)]), x = past(t) for t < 0: returns X(t) (vector) on [-inf, t_end]."""
    taus = np.asarray(taus, float)
    pts, front = {0.0}, {0.0}
    for _ in range(levels):
        front = {a + b for a in front for b in taus if a + b < t_end}
        pts |= front
    cuts = [0.0]
    for k in sorted(pts | {t_end})[1:]:
        while k - cuts[-1] > taus.min():
            cuts.append(cuts[-1] + taus.min())
        if k - cuts[-1] > 1e-12:
            cuts.append(k)
    sols = []
    x = np.asarray(x0, float)
    cur = [x]

    def X(t):
        if t < 0 or (t == 0 and not sols):
            return np.asarray(past(t), float)
        for a, b, so in sols:
            if a <= t <= b:
                return so.sol(t)
        return cur[0]  # the current interval's left end

    for a, b in zip(cuts[:-1], cuts[1:]):
        so = solve_ivp(lambda t, y: f(t, y, [X(t - tk) for tk in taus]), (a, b), x, method="DOP853",
                       rtol=1e-12, atol=1e-13, dense_output=True)
        assert so.success
        sols.append((a, b, so))
        x = so.y[:, -1]
        cur[0] = x
    return X


# ---------------------------------------------------------------------------
# the systems
# ---------------------------------------------------------------------------

MG = dict(beta=0.2, gamma=0.1, n=10, tau=17.0, x0=0.5)


def mackey_glass():
    m = Model("mackey_glass")
    x = m.state("x", MG["x0"])
    xd = m.delay(x, MG["tau"], name="d")
    m.ode(x, MG["beta"] * xd / (1 + xd ** MG["n"]) - MG["gamma"] * x)
    return m


def mg_rhs(t, y, d):
    xd = d[0][0]
    return np.array([MG["beta"] * xd / (1 + xd ** MG["n"]) - MG["gamma"] * y[0]])


LOG = dict(r=1.1, tau=1.3, x0=0.2)


def logistic():
    m = Model("logistic")
    x = m.state("x", LOG["x0"])
    m.ode(x, LOG["r"] * x * (1 - m.delay(x, LOG["tau"], name="d")))
    return m


def log_rhs(t, y, d):
    return np.array([LOG["r"] * y[0] * (1 - d[0][0])])


A = np.array([[-1.0, 0.5, 0.0], [0.2, -0.8, 0.3], [0.0, 0.4, -1.2]])
B1 = np.array([[0, -0.6, 0], [0, 0, 0.0], [0.5, 0, 0]])
B2 = np.array([[0.0, 0, 0.3], [-0.7, 0, 0], [0, 0, 0]])
TAU3 = (1.0, math.sqrt(2.0))
X3 = [1.0, -0.5, 0.3]


def linear3():
    """x' = A x + B1 x(t - 1) + B2 x(t - √2): three states, two incommensurate delays."""
    m = Model("linear3")
    xs = [m.state(f"x{i}", X3[i]) for i in range(3)]
    d1 = [m.delay(xs[i], TAU3[0], name=f"a{i}") for i in range(3)]
    d2 = [m.delay(xs[i], TAU3[1], name=f"b{i}") for i in range(3)]
    for i in range(3):
        m.ode(xs[i], sum(A[i, j] * xs[j] + B1[i, j] * d1[j] + B2[i, j] * d2[j] for j in range(3)))
    return m


def lin3_rhs(t, y, d):
    return A @ y + B1 @ d[0] + B2 @ d[1]


CASES = {
    "mackey_glass": (mackey_glass, mg_rhs, [MG["tau"]], [MG["x0"]], 60.0),
    "logistic": (logistic, log_rhs, [LOG["tau"]], [LOG["x0"]], 10.0),
    "linear3": (linear3, lin3_rhs, list(TAU3), X3, 8.0),
}
_REFS = {}


def reference(name):
    if name not in _REFS:
        _, f, taus, x0, T = CASES[name]
        _REFS[name] = method_of_steps(f, taus, lambda t, x0=x0: x0, x0, T + 3.0)
    return _REFS[name]


def _max_error(res, X, stride=1):
    """Largest error over the run (every ``stride``-th point: the points a coarser run shares)."""
    got = np.vstack([res[n] for n in res.names["states"]])[:, ::stride]
    ref = np.array([X(t) for t in res.t[::stride]]).T
    return float(np.max(np.abs(got - ref)))


# ---------------------------------------------------------------------------
# orders with tau off the step grid
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(CASES))
def test_orders_off_the_grid(name):
    build, _, taus, _, T = CASES[name]
    X = reference(name)
    h0 = min(taus) / 7.3                               # tau / h = 7.3, 14.6, ...: never on the grid
    for meth, lo, levels in (("rk4", 3.5, (0, 1, 2, 3)), ("rk2", 1.8, (1, 2, 3, 4))):
        errs = []
        for k in levels:
            h = h0 / 2 ** k
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", StepSizeWarning)
                res = simulate(build(), T, method=meth, h=h)
            errs.append(_max_error(res, X, stride=2 ** (k - levels[0])))
        orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all(orders >= lo), (meth, errs, orders)
    assert any("split at breaking points" in n for n in res.notes)


def test_bs32_fixed_step_is_third_order_with_delays():
    X = reference("linear3")
    errs = []
    for k in range(3):
        res = simulate(linear3(), 8.0, method="bs32", h=TAU3[0] / 7.3 / 2 ** k, warn=False)
        errs.append(_max_error(res, X, stride=2 ** k))
    assert np.all(np.log2(np.array(errs[:-1]) / np.array(errs[1:])) >= 2.7), errs


def test_breaking_points_enumerate_the_sums():
    taus = [1.0, math.sqrt(2.0)]
    got = breaking_points(taus, 0.5, 4.5, levels=3)
    want = sorted({0.5 + i * taus[0] + j * taus[1] for i in range(4) for j in range(4)
                   if 1 <= i + j <= 3 and i * taus[0] + j * taus[1] < 4.0})
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    with pytest.raises(DelayError):
        breaking_points([-1.0], 0, 1, 2)


def test_hermite_history_is_exact_for_cubics_and_slides():
    cubic = np.poly1d([0.3, -1.0, 2.0, 0.5])
    H = DenseHistory(1, 0.0, lambda t: (np.full((1, t.size), 7.0), np.zeros((1, t.size))), 8, 1.0)
    t = np.linspace(0.0, 0.6, 4)
    H.append(t, cubic(t)[:, None], cubic.deriv()(t)[:, None])
    q = np.array([0.05, 0.33, 0.59, -0.2])
    v, dv = H(q, np.zeros(4, int))
    np.testing.assert_allclose(v[:3], cubic(q[:3]), rtol=1e-13)
    np.testing.assert_allclose(dv[:3], cubic.deriv()(q[:3]), rtol=1e-12)
    assert v[3] == 7.0 and dv[3] == 0.0                       # the past
    for t2 in np.linspace(0.8, 3.0, 12).reshape(-1, 2):      # beyond the capacity: old points dropped
        H.append(t2, cubic(t2)[:, None], cubic.deriv()(t2)[:, None])
        assert len(H) <= 8 and H.T[H.lo] <= t2[-1] - 1.0     # the window stays readable
    assert H.T.size == 8 and H.T[H.lo] > 0.6
    np.testing.assert_allclose(H(np.array([2.5]), np.zeros(1, int))[0], cubic(2.5), rtol=1e-13)
    # a kink of e itself at a stored point: the two one-sided slopes
    H2 = DenseHistory(1, 0.0, lambda t: (np.zeros((1, t.size)), np.zeros((1, t.size))), 8, 5.0)
    H2.append(np.array([0.0, 1.0, 2.0]), np.array([[0.0], [1.0], [1.0]]), np.array([[1.0], [1.0], [0.0]]),
              np.array([[1.0], [0.0], [0.0]]))
    assert H2(np.array([1.0]), np.zeros(1, int), "left")[1][0] == pytest.approx(1.0)
    assert H2(np.array([1.0]), np.zeros(1, int), "right")[1][0] == pytest.approx(0.0)
    np.testing.assert_allclose(H2(np.array([0.5, 1.5]), np.zeros(2, int))[0], [0.5, 1.0], rtol=1e-14)


# ---------------------------------------------------------------------------
# adaptive methods with exact delays
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["merson-adaptive", "bs32-adaptive"])
@pytest.mark.parametrize("name", ["mackey_glass", "linear3"])
def test_adaptive_with_exact_delays(method, name):
    build, _, taus, _, _ = CASES[name]
    T = {"mackey_glass": 40.0, "linear3": 5.0}[name]
    res = simulate(build(), T, method=method, h=0.1, rtol=1e-9, atol=1e-12)
    assert _max_error(res, reference(name)) < 1e-6
    assert res.t[-1] == pytest.approx(T)
    bp = breaking_points(taus, 0.0, T, 4)
    assert np.all(np.min(np.abs(res.t[:, None] - bp[None, :]), axis=0) < 1e-12)   # steps land on them
    assert res.cost["rejected"] < res.cost["steps"]
    # t_out: the run lands on the requested times
    t_out = np.linspace(0.0, T, 7)
    r2 = simulate(build(), T, method=method, h=0.1, rtol=1e-9, atol=1e-12, t_out=t_out)
    np.testing.assert_allclose(r2.t, t_out)
    assert _max_error(r2, reference(name)) < 1e-6


def test_dae_input_and_nested_delay_against_the_method_of_steps():
    # x' = -d1 + 0.5 d2 + u(t),  z^3 + z = x,  d1 = (x + z)(t - 0.6),  d2 = (x + 0.5 d1)(t - 0.35)
    t1, t2 = 0.6, 0.35
    m = Model("dae_nested")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.6)
    u = m.input("u", 0.0)
    d1 = m.delay(x + z, t1, name="d1")
    d2 = m.delay(x + 0.5 * d1, t2, name="d2")
    m.ode(x, -d1 + 0.5 * d2 + u)
    m.alg(z ** 3 + z - x)
    m.output("yd", d1 + z)

    def zof(xv):
        r = np.roots([1.0, 0.0, 1.0, -xv])
        return float(np.real(r[np.argmin(np.abs(np.imag(r)))]))

    x0, T = 1.0, 2.5
    z0 = zof(x0)

    def f(t, y, d):
        xa, xb, xab = d[0][0], d[1][0], d[2][0]         # x(t - t1), x(t - t2), x(t - t1 - t2)
        e1 = xa + zof(xa)
        # in the past, the delay inside d2's expression takes its undelayed value (x + z)
        inner = (xab + zof(xab)) if t - t2 >= 0 else (xb + zof(xb))
        e2 = xb + 0.5 * inner
        return np.array([-e1 + 0.5 * e2 + np.sin(3 * t)])

    X = method_of_steps(f, [t1, t2, t1 + t2], lambda t: [x0], [x0], T + 1)
    assert abs(z0 - 0.6823278) < 1e-6
    for meth, tol in (("rk4", 2e-8), ("merson-adaptive", 1e-7)):
        kw = dict(h=0.005) if meth == "rk4" else dict(h=0.01, rtol=1e-10, atol=1e-12)
        res = simulate(m, T, method=meth, inputs={"u": lambda t: np.sin(3 * t)}, warn=False, **kw) \
            if meth == "rk4" else simulate(m, T, method=meth, inputs={"u": lambda t: ca.sin(3 * t)}, **kw)
        ref = np.array([X(t)[0] for t in res.t])
        assert np.max(np.abs(res["x"] - ref)) < tol, meth
        np.testing.assert_allclose(res["z"] ** 3 + res["z"], res["x"], atol=1e-9)
        # the output uses the delay: check it at the end
        xa = X(T - t1)[0]
        assert res["yd"][-1] == pytest.approx(xa + zof(xa) + zof(res["x"][-1]), abs=1e-6)


def test_callable_past():
    m = Model("past")
    x = m.state("x", 1.0)
    m.ode(x, -0.5 * x - m.delay(x, 0.7, name="d"))
    X = method_of_steps(lambda t, y, d: np.array([-0.5 * y[0] - d[0][0]]), [0.7], lambda t: [math.cos(t)],
                        [1.0], 3.0)
    res = simulate(m, 2.0, method="rk4", h=0.05, past=lambda t: {"x": math.cos(t)})
    assert np.max(np.abs(res["x"] - [X(t)[0] for t in res.t])) < 1e-6


# ---------------------------------------------------------------------------
# long delays: memory, not graph
# ---------------------------------------------------------------------------

def test_tau_over_h_of_a_million_is_a_numeric_history():
    def build(tau):
        m = Model("long")
        x = m.state("x", 1.0)
        m.ode(x, -0.5 * x + 0.3 * m.delay(x, tau, name="d"))
        return m

    from lpre_sym.integrate.dde_step import build_dde_step
    # the step's graph does not depend on tau
    n1 = build_dde_step(build(1.0), "rk2").step.n_instructions()
    n2 = build_dde_step(build(1e6), "rk2").step.n_instructions()
    assert n1 == n2
    # tau / h = 1e6, and the run goes past tau: the history is read 1e6 steps back
    tau, h = 1.0, 1e-6
    T = tau + 2e-3
    res = simulate(build(tau), T, method="rk2", h=h, warn=False, t_out=[0.5, T])
    # closed form: x = 0.6 + 0.4 e^{-t/2} on [0, tau]; beyond, the method of steps
    X = method_of_steps(lambda t, y, d: np.array([-0.5 * y[0] + 0.3 * d[0][0]]), [tau], lambda t: [1.0],
                        [1.0], T + 0.01)
    assert res["x"][0] == pytest.approx(0.6 + 0.4 * math.exp(-0.25), abs=1e-10)
    assert res["x"][1] == pytest.approx(X(T)[0], abs=1e-10)
    assert res.cost["steps"] == round(T / h)
    # tau = 1e9 on a short run: the delay reads only the past
    r9 = simulate(build(1e9), 0.01, method="rk4", h=1e-3)
    assert r9["x"][-1] == pytest.approx(0.6 + 0.4 * math.exp(-0.005), abs=1e-12)


def test_a_history_that_cannot_fit_is_refused_before_the_run():
    m = Model("huge")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 1e9, name="d"))
    with pytest.raises(SimulationError, match="need a history of .* points"):
        simulate(m, 2e9, method="rk4", h=1e-3)


# ---------------------------------------------------------------------------
# delays="auto" with a band; integrators
# ---------------------------------------------------------------------------

def test_delays_auto_with_f_max_on_a_17_second_delay():
    m = Model("slow")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, (u - x - 0.5 * m.delay(x, 17.0, name="d")) / 20.0)
    res = simulate(m, 100.0, method="rk4", h=0.1, delays="auto", f_max=0.05)
    assert any("approximants" in n for n in res.notes)
    exact = simulate(m, 100.0, method="rk4", h=0.1)
    # a slow transient (20 s lag): the approximant chosen for 0.05 Hz follows the exact delay closely
    assert np.max(np.abs(res["x"] - exact["x"])) < 0.02 * np.ptp(exact["x"])


def test_integrators_refuse_exact_delays_and_say_what_to_use():
    with pytest.raises(DelayError, match="merson-adaptive"):
        simulate(logistic(), 1.0, method="cvodes")


def test_jit_runs_the_same_dde_steps(tmp_path, monkeypatch):
    from lpre_sym.core.compiler import c_compiler
    from lpre_sym.errors import CompilerError

    try:
        c_compiler()
    except CompilerError:
        pytest.skip("no C compiler")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    for meth, kw in (("rk4", dict(h=0.3)), ("merson-adaptive", dict(h=0.1, rtol=1e-8, atol=1e-10))):
        a = simulate(linear3(), 4.0, method=meth, **kw)
        b = simulate(linear3(), 4.0, method=meth, jit=True, **kw)
        np.testing.assert_allclose(b.t, a.t, rtol=0, atol=1e-14)
        for n in a.names["states"]:
            np.testing.assert_allclose(b[n], a[n], rtol=1e-12, atol=1e-14)
        assert any("jit" in n for n in b.notes)
    assert list(tmp_path.glob("linear3-dde-*.so"))
    # a callable past (the compiled chunks with the numpy history) and a blow-up (the C loop stops)
    past = {"x0": lambda t: math.cos(t)}
    a = simulate(linear3(), 3.0, method="rk4", h=0.2, past=past)
    b = simulate(linear3(), 3.0, method="rk4", h=0.2, past=past, jit=True)
    np.testing.assert_allclose(b["x0"], a["x0"], rtol=1e-12, atol=1e-14)
    m = Model("blow")
    x = m.state("x", 1.0)
    m.ode(x, m.delay(x, 0.5, name="d") ** 3)
    with pytest.raises(SimulationError, match="non-finite") as info:
        simulate(m, 5.0, method="rk4", h=0.05, jit=True)
    assert 4.0 < info.value.result.t[-1] < 5.0


def test_delay_history_register_is_the_compiled_shift_register():
    from lpre_sym import build_stepper

    m = Model("reg")
    x = m.state("x", 1.0)
    m.ode(x, -0.5 * x - m.delay(x, 0.72, name="d"))
    reg = simulate(m, 1.0, method="rk4", h=0.05, delay_history="register")
    st = build_stepper(m, "rk4", 0.05)
    F = st.step.mapaccum("steps", 20, 2)
    X = np.array(F(1.0, st.initial_history([1.0], [], [], []), np.zeros((0, 20)), [],
                   0.05 * np.arange(20).reshape(1, -1))[0]).ravel()
    np.testing.assert_allclose(reg["x"][1:], X, rtol=1e-14)
    dense = simulate(m, 1.0, method="rk4", h=0.05)
    assert any("split at breaking points" in n for n in dense.notes)
    assert not np.allclose(dense["x"], reg["x"], rtol=1e-12, atol=0)
    with pytest.raises(SpecError, match="delay_history"):
        simulate(m, 1.0, method="rk4", h=0.05, delay_history="ring")


def test_an_adaptive_history_beyond_memory_is_refused(monkeypatch):
    import lpre_sym.core.validate as validate

    monkeypatch.setattr(validate, "memory_budget", lambda: 8.0 * 1500 * 4)   # 1500 points of one delay
    with pytest.raises(SimulationError, match="delay history needs"):
        simulate(logistic(), 3.0, method="bs32-adaptive", h=0.01, rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------------------
# jit=True: the whole adaptive loop in C, the same steps as the Python loop
# ---------------------------------------------------------------------------

def _need_cc():
    from lpre_sym.core.compiler import c_compiler
    from lpre_sym.errors import CompilerError

    try:
        c_compiler()
    except CompilerError:
        pytest.skip("no C compiler")


def _same_run(a, b):
    """The compiled loop took the Python loop's steps: counts equal, times to 1e-12, values to 1e-10."""
    assert b.cost == a.cost
    np.testing.assert_allclose(b.t, a.t, rtol=0, atol=1e-12)
    for n in a.names["states"] + a.names["algebraics"] + a.names["outputs"] + a.names["inputs"]:
        np.testing.assert_allclose(b[n], a[n], rtol=1e-10, atol=1e-300, err_msg=n)


def dae_nested():
    """x' = -d1 + 0.5 d2 + u(t), z^3 + z = x, d1 = (x + z)(t - 0.6) (a delayed algebraic variable),
    d2 = (x + 0.5 d1)(t - 0.35)."""
    m = Model("dae_nested")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.6)
    u = m.input("u", 0.0)
    d1 = m.delay(x + z, 0.6, name="d1")
    d2 = m.delay(x + 0.5 * d1, 0.35, name="d2")
    m.ode(x, -d1 + 0.5 * d2 + u)
    m.alg(z ** 3 + z - x)
    m.output("yd", d1 + z)
    return m


def forced():
    """x' = -x + u(t) - 0.5 x(t - 0.4) + 0.2 (u x)(t - 0.7), y = x u: an ODE with a time-varying input inside
    a delayed expression and an output (the compiled start point: no algebraic variables)."""
    m = Model("forced")
    x = m.state("x", 1.0)
    u = m.input("u", 0.0)
    m.ode(x, -x + u - 0.5 * m.delay(x, 0.4, name="d") + 0.2 * m.delay(u * x, 0.7, name="du"))
    m.output("y", x * u)
    return m


JIT_CASES = {
    "mackey_glass": (mackey_glass, 60.0, {}),
    "forced": (forced, 3.0, {"inputs": {"u": lambda t: 0.5 + ca.cos(2 * t)}}),
    "linear3": (linear3, 6.0, {}),
    "dae_input": (dae_nested, 2.5, {"inputs": {"u": lambda t: ca.sin(3 * t)}}),
    # an input that cannot be traced: sampled and interpolated (an MX step, compiled with its table)
    "dae_sampled_input": (dae_nested, 2.5, {"inputs": {"u": lambda t: math.sin(3 * float(t))}}),
    "t_out": (linear3, 6.0, {"t_out": np.linspace(0.0, 6.0, 13)}),
    "past": (linear3, 4.0, {"past": {"x0": lambda t: math.cos(t), "x2": lambda t: 0.3 + 0.1 * t}}),
}


@pytest.mark.parametrize("method", ["merson-adaptive", "bs32-adaptive"])
@pytest.mark.parametrize("case", list(JIT_CASES))
def test_jit_adaptive_loop_in_c_takes_the_python_loops_steps(case, method, tmp_path, monkeypatch):
    _need_cc()
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    build, T, kw = JIT_CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = simulate(build(), T, method=method, h=0.1, rtol=1e-8, atol=1e-10, **kw)
        b = simulate(build(), T, method=method, h=0.1, rtol=1e-8, atol=1e-10, jit=True, **kw)
    _same_run(a, b)
    assert any("adaptive loop" in n and "in C" in n for n in b.notes)
    assert not any("adaptive loop" in n for n in a.notes)
    assert list(tmp_path.glob(f"{build().name}-dde-*.so"))
    if "t_out" in kw:
        np.testing.assert_allclose(b.t, kw["t_out"], rtol=0, atol=1e-12)


def test_jit_adaptive_history_compacts_and_grows_in_c(monkeypatch):
    # more steps than the 1024 history points: compacted in C; at rtol 1e-12 the window (1.3 s) holds
    # more than 1024 points, so the store grows (a return to Python) and the run resumes
    _need_cc()
    import lpre_sym.integrate.dde_native as dde_native

    for rtol, n in ((1e-9, 1500), (1e-12, 5000)):
        kw = dict(method="bs32-adaptive", h=0.01, rtol=rtol, atol=rtol * 1e-2)
        a = simulate(logistic(), 10.0, **kw)
        b = simulate(logistic(), 10.0, jit=True, **kw)
        _same_run(a, b)
        assert b.cost["steps"] > n
        assert _max_error(b, reference("logistic"), stride=7) < 100 * rtol
    # the C loop returns every _ADAPT_CHUNK steps (so that Ctrl-C is seen) and resumes where it stopped
    monkeypatch.setattr(dde_native, "_ADAPT_CHUNK", 37)
    _same_run(a, simulate(logistic(), 10.0, jit=True, **kw))


def test_jit_adaptive_history_beyond_memory_is_refused(monkeypatch):
    _need_cc()
    import lpre_sym.core.validate as validate

    monkeypatch.setattr(validate, "memory_budget", lambda: 8.0 * 1500 * 4)   # 1500 points of one delay
    with pytest.raises(SimulationError, match="delay history needs"):
        simulate(logistic(), 3.0, method="bs32-adaptive", h=0.01, rtol=1e-12, atol=1e-14, jit=True)


@pytest.mark.parametrize("kw, why", [(dict(), "collapsed to h"), (dict(max_steps=50), "max_steps = 50"),
                                     (dict(max_steps=1), "max_steps = 1 "),
                                     (dict(max_steps=40, t_out=np.linspace(0, 5, 11)), "max_steps = 40")])
def test_jit_adaptive_failures_give_the_same_error_and_partial_result(kw, why):
    _need_cc()
    m = Model("blow")
    x = m.state("x", 1.0)
    m.ode(x, m.delay(x, 0.5, name="d") ** 3)          # blows up near t = 4.6
    errs = []
    for jit in (False, True):
        with pytest.raises(SimulationError, match=why) as info:
            with np.errstate(all="ignore"):
                simulate(m, 5.0, method="merson-adaptive", h=0.05, jit=jit, **kw)
        errs.append(info.value)
    assert str(errs[1]) == str(errs[0])
    _same_run(errs[0].result, errs[1].result)
    assert errs[1].result.t[-1] < 5.0


def test_jit_adaptive_newton_flags_are_counted_like_the_python_loop():
    _need_cc()
    m = dae_nested()
    kw = dict(method="merson-adaptive", h=0.1, rtol=1e-8, atol=1e-10, newton_iters=1,
              inputs={"u": lambda t: ca.sin(3 * t)})
    a = simulate(m, 2.5, **kw)
    b = simulate(m, 2.5, jit=True, **kw)
    _same_run(a, b)
    flag = [n for n in a.notes if "Newton" in n]
    assert flag and flag == [n for n in b.notes if "Newton" in n]


@pytest.mark.parametrize("method", ["merson-adaptive", "bs32-adaptive"])
def test_jit_adaptive_against_the_method_of_steps(method):
    _need_cc()
    for name, T in (("mackey_glass", 40.0), ("linear3", 5.0)):
        res = simulate(CASES[name][0](), T, method=method, h=0.1, rtol=1e-9, atol=1e-12, jit=True)
        assert _max_error(res, reference(name)) < 1e-6, name
        bp = breaking_points(CASES[name][2], 0.0, T, 4)
        assert np.all(np.min(np.abs(res.t[:, None] - bp[None, :]), axis=0) < 1e-12)   # lands on them
        assert np.all(np.diff(res.t) <= min(CASES[name][2]) * (1 + 1e-12))            # steps <= tau_min
    # a callable past, against the method of steps started from it
    m = Model("past")
    x = m.state("x", 1.0)
    m.ode(x, -0.5 * x - m.delay(x, 0.7, name="d"))
    X = method_of_steps(lambda t, y, d: np.array([-0.5 * y[0] - d[0][0]]), [0.7], lambda t: [math.cos(t)],
                        [1.0], 3.0)
    res = simulate(m, 2.0, method=method, h=0.05, rtol=1e-10, atol=1e-12, past=lambda t: {"x": math.cos(t)},
                   jit=True)
    assert np.max(np.abs(res["x"] - [X(t)[0] for t in res.t])) < 1e-7


def test_jit_adaptive_past_errors_pass_through_the_c_loop():
    _need_cc()
    from lpre_sym.errors import DelayError

    m = Model("pastbad")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.7, name="d"))
    with pytest.raises(DelayError, match="not finite in the given past"):
        simulate(m, 2.0, method="bs32-adaptive", h=0.05, past=lambda t: {"x": math.nan if t < -0.3 else 1.0},
                 jit=True)


def test_jit_bs32_adaptive_without_delays_runs_the_c_loop_too():
    # bs32-adaptive takes this path for delay-free models as well: the loop without a history
    _need_cc()
    m = Model("vdp")
    x = m.state("x", 2.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, (1 - x ** 2) * v - x)
    m.output("e", x ** 2 + v ** 2)
    kw = dict(method="bs32-adaptive", h=0.01, rtol=1e-9, atol=1e-11, t_out=np.linspace(0, 6, 31))
    a = simulate(m, 6.0, **kw)
    b = simulate(m, 6.0, jit=True, **kw)
    _same_run(a, b)
    ref = solve_ivp(lambda t, y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]], (0, 6), [2.0, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-13, t_eval=kw["t_out"])
    np.testing.assert_allclose(b["x"], ref.y[0], atol=1e-7)
    np.testing.assert_allclose(b["e"], ref.y[0] ** 2 + ref.y[1] ** 2, atol=1e-6)


def test_jit_adaptive_start_that_is_not_finite_is_refused_like_the_python_loop():
    _need_cc()
    m = Model("badstart")
    x = m.state("x", -1.0)
    m.ode(x, -m.delay(ca.sqrt(x), 0.5, name="d"))
    for jit in (False, True):
        with pytest.raises(SimulationError, match="not finite at the start point"):
            simulate(m, 1.0, method="bs32-adaptive", h=0.1, jit=jit)


def test_jit_adaptive_runs_in_threads_do_not_share_work_arrays():
    # ctypes releases the GIL during the C loop: runs of one model in threads overlap (with shared argument
    # tables they crash)
    _need_cc()
    from concurrent.futures import ThreadPoolExecutor

    m = linear3()
    kw = [dict(method="bs32-adaptive", h=0.1, rtol=r, atol=r * 1e-2, jit=True) for r in (1e-6, 1e-9, 1e-7, 1e-10)]
    serial = [simulate(m, 6.0, **k) for k in kw]
    with ThreadPoolExecutor(4) as pool:
        par = list(pool.map(lambda k: simulate(m, 6.0, **k), kw * 3))
    for i, r in enumerate(par):
        _same_run(serial[i % 4], r)

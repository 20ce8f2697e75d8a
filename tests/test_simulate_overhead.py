"""The per-call memo of simulate: repeated calls hit it and give the same bits, an edited model never gets
a stale entry, inputs are memoised by their structure, and the fast paths keep every check.

References: closed forms (the lag x' = (u - x)/T under a constant and a sinusoidal input; the delay
equation x' = -k x(t - tau) with a unit past, a piecewise polynomial that RK4 over the Hermite history
integrates exactly up to 3 tau). No timings here: the speed is printed by ``python -m benchmarks simulate``
and ``python -m benchmarks dde``.
"""

import casadi as ca
import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.integrate.base as base_mod
import lpre_sym.integrate.inputs as inputs_mod
from lpre_sym.errors import ModelError, SpecError
from lpre_sym import simulate

T_LAG = 0.1


def lag(u0=1.0, T=T_LAG, name="lag"):
    m = ls.Model(name)
    x = m.state("x", 0.0)
    u = m.input("u", u0)
    k = m.parameter("T", T)
    m.ode(x, (u - x) / k)
    m.output("y", 2 * x + u)
    m.meta["x"] = x   # (for the test that edits the model)
    return m


def lag_const(t, u, T=T_LAG):
    return u * (1 - np.exp(-t / T))


def lag_sine(t, a, w, T=T_LAG):
    """x' = (1 + a sin(w t) - x) / T, x(0) = 0."""
    wT = w * T
    xp = 1 + a * (np.sin(w * t) - wT * np.cos(w * t)) / (1 + wT ** 2)
    c = -(1 - a * wT / (1 + wT ** 2))
    return xp + c * np.exp(-t / T)


def delayed(k=0.5, tau=0.3):
    m = ls.Model("dlin")
    x = m.state("x", 1.0)
    kk = m.parameter("k", k)
    tt = m.parameter("tau", tau)
    m.ode(x, -kk * m.delay(x, tt, name="d"))
    return m


def delayed_exact(t, k, tau):
    """x' = -k x(t - tau), x = 1 for t <= 0, on [0, 3 tau]."""
    t = np.asarray(t, float)
    a, b = np.clip(t - tau, 0, None), np.clip(t - 2 * tau, 0, None)
    return 1 - k * t + k ** 2 * a ** 2 / 2 - k ** 3 * b ** 3 / 6


def _need_cc():
    from lpre_sym.core.compiler import c_compiler
    from lpre_sym.errors import CompilerError
    try:
        c_compiler()
    except CompilerError:
        pytest.skip("no C compiler")


def _bits(res):
    return {n: np.asarray(v).tobytes() for n, v in res.values.items()} | {"t": res.t.tobytes()}


def _table(model, name):
    """A memo table of the model's frozen system (lpre_sym.core.memo)."""
    return model.system().__dict__.get("_lpre_memo", {}).get(name, {})


# ---------------------------------------------------------------------------
# a repeated call: the memo's entries, the same bits as the first call and as a fresh model
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("method", ["rk4", "merson-adaptive"])
def test_a_repeated_call_gives_the_bits_of_the_first_and_of_a_fresh_model(jit, method):
    if jit:
        _need_cc()
    u = {"u": lambda t: 1 + 0.2 * ca.sin(3 * t)}
    kw = dict(method=method, h=1e-3, jit=jit, inputs=u, rtol=1e-9, atol=1e-12)
    m = lag()
    first, again = simulate(m, 0.5, **kw), simulate(m, 0.5, **kw)
    fresh = simulate(lag(), 0.5, **kw)
    assert _bits(first) == _bits(again) == _bits(fresh)
    assert first.cost == again.cost and first.notes == again.notes
    np.testing.assert_allclose(first["x"], lag_sine(first.t, 0.2, 3.0), rtol=0, atol=1e-8)
    np.testing.assert_allclose(first["u"], 1 + 0.2 * np.sin(3 * first.t), rtol=0, atol=1e-15)


def test_inputs_are_memoised_by_their_structure():
    m = lag()
    mk = [lambda t: 1 + 0.2 * ca.sin(3 * t) for _ in range(3)]   # three callables, one expression
    for f in mk:
        r = simulate(m, 0.3, method="rk4", h=1e-3, inputs={"u": f})
    assert len(_table(m, "input_fn")) == 1
    fn = next(iter(_table(m, "input_fn").values()))
    for a in (0.1, 0.3):   # another constant is another structure, and another transient
        r = simulate(m, 0.3, method="rk4", h=1e-3, inputs={"u": lambda t: 1 + a * ca.sin(3 * t)})
        np.testing.assert_allclose(r["x"], lag_sine(r.t, a, 3.0), rtol=0, atol=1e-9)
    assert len(_table(m, "input_fn")) == 3 and fn in _table(m, "input_fn").values()
    for c in (0.5, 0.25, 0.5):   # held values: u(t) of the adaptive method keyed by the value
        r = simulate(m, 0.3, method="merson-adaptive", h=1e-3, inputs={"u": c}, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(r["x"], lag_const(r.t, c), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(r["u"], np.full(r.t.shape, c))
    assert len(_table(m, "input_u_of_t")) == 2


def test_the_memo_tables_stay_bounded():
    m = lag()
    for a in np.linspace(0.01, 0.5, 40):
        simulate(m, 0.01, method="rk4", h=1e-3, inputs={"u": lambda t, a=a: 1 + a * ca.sin(t)})
    assert len(_table(m, "input_fn")) <= 32


# ---------------------------------------------------------------------------
# a model edited between two calls: never a stale stepper, plan or compiled library
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("method", ["rk4", "merson-adaptive"])
def test_a_model_edited_between_two_calls_gives_the_edited_result(jit, method):
    if jit:
        _need_cc()
    kw = dict(method=method, h=1e-3, jit=jit, rtol=1e-10, atol=1e-12)
    m = lag(u0=1.0)
    x = m.meta["x"]
    a = simulate(m, 0.4, **kw)
    np.testing.assert_allclose(a["x"], lag_const(a.t, 1.0), rtol=0, atol=1e-9)
    m.set_values(u=0.5, T=0.2)                    # values: the same equations, other numbers
    b = simulate(m, 0.4, **kw)
    np.testing.assert_allclose(b["x"], lag_const(b.t, 0.5, 0.2), rtol=0, atol=1e-9)
    np.testing.assert_allclose(b["y"], 2 * b["x"] + 0.5, rtol=0, atol=1e-12)
    m.output("z2", 3 * x + 1)                     # structure: a new output
    c = simulate(m, 0.4, **kw)
    assert "z2" in c.values and "z2" in c.names["outputs"]
    np.testing.assert_allclose(c["z2"], 3 * c["x"] + 1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["x"], b["x"], rtol=0, atol=0)


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("method", ["rk4", "merson-adaptive"])
def test_a_delay_model_edited_between_two_calls_gets_a_new_plan(jit, method):
    """k and tau changed by set_values: new breaking points, start point and compiled loop."""
    if jit:
        _need_cc()
    kw = dict(method=method, h=0.01, jit=jit, rtol=1e-10, atol=1e-12, warn=False)
    m = delayed(k=0.5, tau=0.3)
    for k, tau in ((0.5, 0.3), (0.8, 0.3037), (0.5, 0.3)):   # (one span and grid, breaking points off it)
        m.set_values(k=k, tau=tau)
        r = simulate(m, 0.9, **kw)
        np.testing.assert_allclose(r["x"], delayed_exact(r.t, k, tau), rtol=0, atol=1e-8)
        ref = simulate(delayed(k=k, tau=tau), 0.9, **kw)
        assert _bits(r) == _bits(ref)


def test_a_delay_model_repeated_with_t_out_gives_the_same_bits():
    _need_cc()
    t_out = np.linspace(0.0, 0.9, 10)   # (on the step grid: no interpolation between steps)
    m = delayed()
    for method in ("rk4", "merson-adaptive", "bs32-adaptive"):
        kw = dict(method=method, h=0.01, jit=True, t_out=t_out, rtol=1e-9, atol=1e-11)
        a, b = simulate(m, 0.9, **kw), simulate(m, 0.9, **kw)
        assert _bits(a) == _bits(b)
        assert np.array_equal(a.status, b.status) if a.status is not None else b.status is None
        np.testing.assert_allclose(a["x"], delayed_exact(t_out, 0.5, 0.3), rtol=0, atol=1e-7)


# ---------------------------------------------------------------------------
# the fast paths keep every check
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("kw, what", [
    (dict(h=float("nan")), "`h` must be a positive finite number"),
    (dict(h=-1e-3), "`h` must be a positive finite number"),
    (dict(h=True), "`h` must be a positive finite number"),
    (dict(t0=float("inf")), "`t0` must be a finite real number"),
    (dict(atol=-1.0), "`atol` must be a non-negative finite number"),
    (dict(rtol=0.0), "`rtol` must be a positive finite number"),
    (dict(max_steps=0), "`max_steps` must be an integer >= 1"),
    (dict(max_steps=True), "`max_steps` must be an integer >= 1"),
    (dict(newton_iters=-1), "`newton_iters` must be an integer >= 0"),
    (dict(h_min=0.0), "`h_min` must be a positive finite number (or None)"),
    (dict(t_out=[0.0, 0.1, 0.1]), "non-empty increasing"),
    (dict(t_out=[0.0, float("nan")]), "non-empty increasing"),
])
def test_bad_arguments_are_still_refused(kw, what):
    with pytest.raises(SpecError) as exc:
        simulate(lag(), 0.2, **kw)
    assert what in str(exc.value)


def test_an_input_of_another_symbol_is_refused_naming_it():
    other = ca.SX.sym("q")
    with pytest.raises(ModelError, match=r"input 'u'.*symbol\(s\) q besides its argument t"):
        simulate(lag(), 0.1, method="rk4", inputs={"u": lambda t: t + other})
    with pytest.raises(ModelError, match=r"symbol\(s\) t besides"):   # another symbol that is also named t
        simulate(lag(), 0.1, method="merson-adaptive", inputs={"u": lambda t: 1 + ca.SX.sym("t")})


def test_on_grid_is_numpys_allclose():
    rng = np.random.default_rng(3)
    for _ in range(300):
        h = 10.0 ** rng.uniform(-6, 0)
        t0 = rng.choice([0.0, rng.uniform(-5, 5)])
        k = np.sort(rng.integers(0, 10**rng.integers(1, 7), rng.integers(1, 20))).astype(float)
        jitter = rng.choice([0.0, 1e-12, 1e-10, 1e-9, 2e-9, 1e-6, 1e-3], size=k.size) * rng.choice([-1, 1], k.size)
        t_out = t0 + (k + jitter) * h
        k2 = (t_out - t0) / h
        assert base_mod._on_grid(t_out, t0, h) == np.allclose(k2, np.round(k2), atol=1e-9)


def test_a_memoised_map_gives_the_bits_of_a_fresh_one():
    t = ca.SX.sym("t")
    f = ca.Function("f", [t], [ca.exp(ca.sin(7 * t)) / (1 + t * t)])
    for n in (1, 2, 57, 400):
        times = np.linspace(-3.0, 3.0, n)
        want = np.array(f.map(n)(times.reshape(1, -1))).ravel()
        for _ in range(2):
            got = inputs_mod._eval_scalar(f, times)
            assert got.tobytes() == want.tobytes()
    assert inputs_mod._eval_scalar(f, np.zeros(0)).shape == (0,)


def test_compiled_delay_runs_in_threads_give_the_serial_bits():
    """The compiled loops' workspaces are taken from and given back to the driver, and the memoised frames
    are copied per run: runs of one model in threads do not see each other's arrays."""
    _need_cc()
    from concurrent.futures import ThreadPoolExecutor

    m = delayed(k=0.7, tau=0.3)
    t_out = np.linspace(0.0, 30.0, 101)
    cases = [dict(method="merson-adaptive", h=0.01, jit=True, t_out=t_out, rtol=1e-12, atol=1e-14),
             dict(method="bs32-adaptive", h=0.01, jit=True, rtol=1e-10, atol=1e-12),
             dict(method="rk4", h=0.001, jit=True, t_out=t_out)]   # (long enough for the C loops to overlap)
    serial = [_bits(simulate(m, 30.0, **kw)) for kw in cases]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda i: _bits(simulate(m, 30.0, **cases[i % 3])), range(24)))
    for i, g in enumerate(got):
        assert g == serial[i % 3]

"""simulate(..., params=...): parameter values for one run, against the closed form and against the
model rebuilt with those values (bit for bit), for every kind of method; and the refusals."""

import math

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.errors import DelayError, ModelError


def _lag(T=0.1, k=1.0):
    """x' = (k u − x)/T, u = 1: x(t) = k (1 − e^{−t/T}); an output y = 2x."""
    m = ls.Model("lag")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    Tp = m.parameter("T", T)
    kp = m.parameter("k", k)
    m.ode(x, (kp * u - x) / Tp)
    m.output("y", 2 * x)
    return m


@pytest.mark.parametrize("method, kw", [("rk4", {}), ("rk4", {"jit": True}), ("ab3", {}), ("bdf2", {"jit": True}),
                                        ("merson-adaptive", {"rtol": 1e-10, "atol": 1e-12}),
                                        ("cvodes", {"rtol": 1e-10, "atol": 1e-12})])
def test_params_equal_the_rebuilt_model(method, kw):
    got = ls.simulate(_lag(), 1.0, method=method, h=1e-3, params={"T": 0.25, "k": 3.0}, **kw)
    ref = ls.simulate(_lag(T=0.25, k=3.0), 1.0, method=method, h=1e-3, **kw)
    assert np.array_equal(got["x"], ref["x"]) and np.array_equal(got["y"], ref["y"])
    exact = 3.0 * (1 - np.exp(-got.t / 0.25))
    tol = 1e-8 if method in ("rk4", "merson-adaptive", "cvodes") else 1e-3
    assert np.max(np.abs(got["x"] - exact)) <= tol
    assert "parameters: T = 0.25 (model: 0.1), k = 3 (model: 1)" in got.notes


def test_one_model_many_values_no_stale_results():
    m = _lag()
    for T in (0.1, 0.3, 0.05, 0.3):
        r = ls.simulate(m, 0.5, method="rk4", h=1e-3, params={"T": T}, jit=True)
        assert r["x"][-1] == pytest.approx(1 - math.exp(-0.5 / T), rel=1e-10)
    r = ls.simulate(m, 0.5, method="rk4", h=1e-3, jit=True)             # the model's own value again
    assert r["x"][-1] == pytest.approx(1 - math.exp(-5.0), rel=1e-10)
    assert not any(n.startswith("parameters:") for n in r.notes)


def test_params_of_a_dae():
    m = ls.Model("dae")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    a = m.parameter("a", 1.0)
    m.ode(x, z - x)
    m.alg(z - a, name="zdef")                                          # z = a: x → a
    r = ls.simulate(m, 2.0, method="rk4", h=1e-3, params={"a": 4.0})
    assert r["z"][-1] == pytest.approx(4.0, rel=1e-10)
    assert r["x"][-1] == pytest.approx(4.0 * (1 - math.exp(-2.0)), rel=1e-9)


def test_a_parameter_of_a_delay_is_refused_exact_or_approximated():
    m = ls.Model("dl")
    x = m.state("x", 1.0)
    tau = m.parameter("tau", 0.2)
    g = m.parameter("g", 1.0)
    m.ode(x, -g * m.delay(x, tau, name="lag"))
    with pytest.raises(DelayError, match="'tau' sets the delay time of 'lag'"):
        ls.simulate(m, 1.0, method="rk4", h=1e-2, params={"tau": 0.3})
    with pytest.raises(DelayError, match="'tau' sets the delay time of 'lag'"):
        ls.simulate(m, 1.0, method="rk4", h=1e-2, delays="pade:2", params={"tau": 0.3})
    # its own value is no change; another parameter is fine
    r = ls.simulate(m, 1.0, method="rk4", h=1e-2, params={"tau": 0.2, "g": 2.0})
    ref_m = ls.Model("dl")
    y = ref_m.state("x", 1.0)
    ref_m.ode(y, -2.0 * ref_m.delay(y, 0.2, name="lag"))
    assert np.array_equal(r["x"], ls.simulate(ref_m, 1.0, method="rk4", h=1e-2)["x"])


def test_bad_params_are_named():
    m = _lag()
    with pytest.raises(ModelError, match=r"'Tau' is not parameter\(s\) of model 'lag' \(parameters: T, k\)"):
        ls.simulate(m, 1.0, params={"Tau": 1.0})
    with pytest.raises(ModelError, match="parameter 'T' must be a finite number"):
        ls.simulate(m, 1.0, params={"T": float("nan")})
    with pytest.raises(ModelError, match="parameter 'T' must be a finite number"):
        ls.simulate(m, 1.0, params={"T": "fast"})
    with pytest.raises(ModelError):
        ls.simulate(m, 1.0, params=[("T", 1.0)])

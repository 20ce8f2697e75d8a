"""Integration methods as objects: one registry entry makes a method available on every path.

References: the closed-form solution of x' = u - x (the convergence order measured by halving the
step), the Python step against the compiled one and the generated C (same arithmetic), FMPy running the
co-simulation FMU. The messages that list methods are checked to come from the registry.
"""

import math

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.errors import DelayError, SpecError
from lpre_sym.integrate.integrators import integrator, integrator_names
from lpre_sym.integrate.registry import METHODS
from tests.shared import fmpy_slave

#: Ralston's third-order method: not among the built-in tableaux.
RALSTON3 = dict(A=[[0, 0, 0], [0.5, 0, 0], [0, 0.75, 0]], b=[2 / 9, 1 / 3, 4 / 9])


@pytest.fixture
def ralston():
    tab = ls.register_method(ls.ButcherTableau("ralston3", **RALSTON3, description="Ralston's RK3"))
    yield tab
    METHODS.pop("ralston3", None)


def lag(name="lag"):
    m = ls.Model(name)
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, u - x)
    m.output("y", 2 * x)
    return m


def test_a_new_tableau_is_a_method_of_simulate_with_its_order(ralston):
    assert ls.method("ralston3") is ralston and ralston.order == 3
    errs = [abs(ls.simulate(lag(), 1.0, method="ralston3", h=h)["x"][-1] - (1 - math.exp(-1.0)))
            for h in (0.1, 0.05, 0.025)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 3.0) < 0.1), orders
    assert "ralston3" in integrator_names() and "ralston3" in integrator_names("codegen")
    with pytest.raises(SpecError, match="ralston3"):   # the list of valid names comes from the registry
        ls.simulate(lag(), 1.0, method="no-such-method")


def test_a_new_tableau_runs_compiled_generated_and_as_an_fmu(ralston, tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    py = ls.simulate(lag(), 0.5, method="ralston3", h=0.01)
    jit = ls.simulate(lag(), 0.5, method="ralston3", h=0.01, jit=True)
    np.testing.assert_allclose(jit["x"], py["x"], rtol=1e-13, atol=0)
    files = ls.codegen(lag(), tmp_path / "c", method="ralston3", h=0.01)
    assert "ralston3" in open(files["h"]).read()
    js = ls.jit_stepper(lag(), method="ralston3", h=0.01)
    X = js.simulate(js.x0, [], np.tile(js.u0, (50, 1)), js.p0)[0]
    np.testing.assert_allclose(X[:, 0], py["x"][1:], rtol=1e-13)
    pytest.importorskip("fmpy")
    path = ls.fmu(lag(), str(tmp_path / "lag.fmu"), kind="cs", method="ralston3", h=0.01)
    slave, vr = fmpy_slave(path, tmp_path, "ralston")
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    t = 0.0
    for _ in range(50):
        slave.doStep(t, 0.01)
        t += 0.01
    x_fmu = slave.getReal([vr["x"]])[0]
    slave.terminate()
    slave.freeInstance()
    assert x_fmu == pytest.approx(py["x"][-1], rel=1e-12)


def test_a_tableau_with_an_embedded_estimate_is_also_an_adaptive_method():
    # Heun–Euler 2(1): Heun's step with Euler's as the embedded solution
    tab = ls.register_method(ls.ButcherTableau("heuneuler", A=[[0, 0], [1, 0]], b=[0.5, 0.5], b_hat=[1, 0]))
    try:
        integ = integrator("heuneuler-adaptive")
        assert integ.family == "embedded-pair" and integ.supports("error_control") and integ.coefficients is tab
        assert "heuneuler-adaptive" in integrator_names("error_control")
        r = ls.simulate(lag(), 1.0, method="heuneuler-adaptive", h=0.01, rtol=1e-6, atol=1e-9)
        assert abs(r["x"][-1] - (1 - math.exp(-1.0))) < 1e-4 and r.cost["rejected"] >= 0
    finally:
        METHODS.pop("heuneuler", None)


def test_a_new_multistep_method_is_one_entry_too(tmp_path, monkeypatch):
    from fractions import Fraction as Fr
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    # Adams–Moulton 2 (the trapezoid written as a two-step formula would be zero-unstable): a new name
    lmm = ls.register_method(ls.LinearMultistep("am2", alpha=[0, -1, 1], beta=[Fr(-1, 12), Fr(8, 12), Fr(5, 12)],
                                                order=3, label="AM2"))
    try:
        assert integrator("am2").family == "multistep" and ls.method("am2") is lmm
        py = ls.simulate(lag(), 0.5, method="am2", h=0.01)
        jit = ls.simulate(lag(), 0.5, method="am2", h=0.01, jit=True)
        np.testing.assert_allclose(jit["x"], py["x"], rtol=1e-12)
        assert abs(py["x"][-1] - (1 - math.exp(-0.5))) < 1e-6
        assert ls.codegen(lag(), tmp_path / "c", method="am2", h=0.01)["c"].endswith(".c")
    finally:
        METHODS.pop("am2", None)


def test_what_an_integrator_does_not_support_is_refused_with_the_methods_that_do():
    m = ls.Model("d")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.1, name="dd"))
    with pytest.raises(DelayError) as info:
        ls.simulate(m, 1.0, method="cvodes")
    for name in integrator_names("exact_delays"):
        assert name in str(info.value)
    with pytest.raises(SpecError, match="does not generate C code.*rk4"):
        ls.codegen(lag(), "unused_dir", method="merson-adaptive")
    dae = ls.Model("dae")
    y = dae.state("y", 1.0)
    z = dae.algebraic("z", 1.0)
    dae.ode(y, -z)
    dae.alg(z - y)
    with pytest.raises(SpecError, match="algebraic variables.*idas"):
        ls.simulate(dae, 1.0, method="cvodes")
    with pytest.raises(SpecError, match="step_lag.*rk4"):
        ls.simulate(dae, 1.0, method="merson-adaptive", step_lag=["z"])


def test_the_registry_refuses_a_name_taken_and_what_is_not_a_method():
    with pytest.raises(SpecError, match="registered already"):
        ls.register_method(ls.ButcherTableau("rk4", **RALSTON3))
    with pytest.raises(SpecError, match="ButcherTableau or a LinearMultistep"):
        ls.register_method("rk4")
    with pytest.raises(SpecError, match="unknown integrator feature"):
        integrator_names("teleport")

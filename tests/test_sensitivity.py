"""dλ/dp of exact roots: the closed form of x' = a x + b x(t − τ) (Lambert W) and finite differences of
exact_spectrum on the bundled engine."""

import numpy as np
import pytest
from scipy.special import lambertw

import lpre_sym as ls


@pytest.mark.parametrize("A,B,TAU", [(-0.5, -1.2, 0.8), (0.3, -2.0, 1.5), (-1.0, 0.4, 0.5)])
def test_scalar_closed_form(A, B, TAU):
    m = ls.Model("h"); x = m.state("x", 0.0)
    a = m.parameter("a", A); b = m.parameter("b", B); t = m.parameter("tau", TAU)
    m.ode(x, a * x + b * m.delay(x, t, name="d"))
    lam = np.array([A + lambertw(B * TAU * np.exp(-A * TAU), k) / TAU for k in (0, 1, -1)])
    S = ls.sensitivity(m, lam, ["a", "b", "tau"])
    # h(λ) = λ − a − b e^{−λτ}: dλ/dp = −h_p / h_λ
    E = np.exp(-lam * TAU)
    hl = 1 + B * TAU * E
    ref = np.stack([1 / hl, E / hl, -B * lam * E / hl], axis=1)
    assert np.max(np.abs(S - ref) / np.abs(ref)) < 1e-10


def test_operating_point_moves_with_the_parameter():
    # x' = p − x²·(x(t−1)): the equilibrium x* = p^{1/3} moves with p, and so do the roots
    m = ls.Model("mv"); x = m.state("x", 1.0); p = m.parameter("p", 2.0)
    m.ode(x, p - x**2 * m.delay(x, 1.0, name="d"))
    lam = ls.exact_spectrum(m, f_max=1.0, re_min=-3.0)
    S = ls.sensitivity(m, lam, "p")[:, 0]
    h = 1e-6
    for z, s in zip(lam, S):
        rp = ls.exact_spectrum(m.with_parameters(p=2 + h), f_max=1.0, re_min=-3.5)
        rm = ls.exact_spectrum(m.with_parameters(p=2 - h), f_max=1.0, re_min=-3.5)
        fd = (rp[np.argmin(abs(rp - z))] - rm[np.argmin(abs(rm - z))]) / (2 * h)
        assert abs(s - fd) < 1e-6 * max(1.0, abs(fd))


def test_engine_against_finite_differences():
    m = ls.load_model("lpre_engine")
    r = ls.exact_spectrum(m, f_max=50)
    r = r[np.argsort(-r.real)][:2]
    names = ["tau_cg", "V_c"]
    S = ls.sensitivity(m, r, names)
    for j, nm in enumerate(names):
        v = m.parameters[nm]
        h = 1e-6 * v
        rp = ls.exact_spectrum(m.with_parameters(**{nm: v + h}), f_max=50)
        rm = ls.exact_spectrum(m.with_parameters(**{nm: v - h}), f_max=50)
        fd = np.array([(rp[np.argmin(abs(rp - z))] - rm[np.argmin(abs(rm - z))]) / (2 * h) for z in r])
        assert np.max(np.abs(S[:, j] - fd) / np.abs(fd)) < 1e-5


def test_bad_input():
    m = ls.Model("m"); x = m.state("x"); a = m.parameter("a", -1.0)
    m.ode(x, a * x)
    with pytest.raises(ls.UnknownNameError, match="'b' is not a parameter"):
        ls.sensitivity(m, [-1.0], ["b"])
    with pytest.raises(ls.SpectrumError, match="not a root"):
        ls.sensitivity(m, [-2.0], ["a"])
    with pytest.raises(ls.SpecError, match="finite"):
        ls.sensitivity(m, [np.nan], ["a"])


def test_mode_table_sensitivity_column():
    m = ls.load_model("lpre_engine")
    table = ls.modes(ls.exact_spectrum(m, f_max=50.0), 50.0, oscillatory=True)
    lam = [mo.eigenvalue for mo in table]
    S = ls.sensitivity(m, lam, ["tau_cg", "V_c"])
    df = table.with_sensitivity(S, ["tau_cg", "V_c"])
    assert list(df.columns[-2:]) == ["d_tau_cg", "d_V_c"] and np.array_equal(df["d_V_c"].to_numpy(), S[:, 1])
    with pytest.raises(ls.SpecError, match="shape"):
        table.with_sensitivity(S[:, :1], ["tau_cg", "V_c"])

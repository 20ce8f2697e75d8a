"""The first Lyapunov coefficient of Hopf points against closed forms.

* The Hopf normal form x' = μx − y + a x(x² + y²), y' = x + μy + a y(x² + y²): in z = (x + iy)/√2 (the
  critical eigenvector (1, −i)/√2 of unit length) ż = (μ + i) z + 2a z|z|², so l₁ = Re c₁/ω = 2a.
* Hutchinson's equation x' = r x (1 − x(t − 1)) (Wright's equation y' = −r y(t − 1)(1 + y) for y = x − 1):
  Hopf at r = π/2, ω = π/2; the classical amplitude law of the bifurcating orbits (Chow & Mallet-Paret
  1977; Hassard, Kazarinoff & Wan, Theory and Applications of Hopf Bifurcation, 1981)
  y ≈ A cos(πt/2), A² = 40 (r − π/2)/(3π − 2), and the crossing speed α' = d Re λ/dr = (π/2)/(1 + π²/4)
  from λ + r e^{−λ} = 0. With x ≈ x* + 2ρ Re(q e^{iωt}), |q| = 1, ρ² = −α'(r − r_H)/Re c₁, the law gives
  Re c₁ = −α'(3π − 2)/10 and l₁ = Re c₁/ω = −(3π − 2)/(10 (1 + π²/4)) < 0 (supercritical).
"""

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.analysis.lyapunov import first_lyapunov, hopf_data
from lpre_sym.errors import ModelError, SpectrumError

HUTCH_L1 = -(3 * np.pi - 2) / (10 * (1 + np.pi ** 2 / 4))
HUTCH_SLOPE = (np.pi / 2) / (1 + np.pi ** 2 / 4)


def normal_form(a, mu0=0.0):
    m = ls.Model("nf")
    mu = m.parameter("mu", mu0)
    x = m.state("x", 0.0)
    y = m.state("y", 0.0)
    rho = x ** 2 + y ** 2
    m.ode(x, mu * x - y + a * x * rho)
    m.ode(y, x + mu * y + a * y * rho)
    return m


def hutchinson(r=np.pi / 2, algebraic=False):
    m = ls.Model("hutchinson")
    rr = m.parameter("r", r)
    x = m.state("x", 1.0)
    if algebraic:   # the same equation through an algebraic copy w = x, delayed
        w = m.algebraic("w", 1.0)
        m.alg(w - x)
        m.ode(x, rr * x * (1 - m.delay(w, 1.0, name="d")))
    else:
        m.ode(x, rr * x * (1 - m.delay(x, 1.0, name="d")))
    return m


HOPF = {"name": "r", "parameter": np.pi / 2, "omega": np.pi / 2}


@pytest.mark.parametrize("a", [-1.0, -0.25, 0.5])
def test_normal_form_l1_is_2a(a):
    l1 = first_lyapunov(normal_form(a), {"name": "mu", "parameter": 0.0, "omega": 1.0})
    assert l1 == pytest.approx(2 * a, abs=1e-12)


def test_hutchinson_l1_closed_form_and_supercritical():
    l1 = first_lyapunov(hutchinson(), HOPF)
    assert l1 < 0
    assert l1 == pytest.approx(HUTCH_L1, rel=1e-9)


def test_hutchinson_through_an_algebraic_variable_same_l1():
    assert first_lyapunov(hutchinson(algebraic=True), HOPF) == pytest.approx(HUTCH_L1, rel=1e-9)


def test_crossing_speed_closed_form():
    hd = hopf_data(hutchinson(), HOPF)
    assert hd.alpha_prime == pytest.approx(HUTCH_SLOPE, rel=1e-7)
    assert hd.c1.real == pytest.approx(-HUTCH_SLOPE * (3 * np.pi - 2) / 10, rel=1e-7)


def test_hopf_event_object_duck_typed():
    class Event:
        name, parameter, omega, state = "r", np.pi / 2, np.pi / 2, {"x": 1.0}
    assert first_lyapunov(hutchinson(), Event()) == pytest.approx(HUTCH_L1, rel=1e-9)


def test_not_a_hopf_point_is_refused():
    with pytest.raises(SpectrumError, match="not a root"):
        first_lyapunov(hutchinson(), {"name": "r", "parameter": 1.4, "omega": np.pi / 2})


def test_bad_hopf_arguments():
    with pytest.raises(ModelError, match="omega"):
        first_lyapunov(hutchinson(), {"name": "r", "parameter": 1.5})
    with pytest.raises(ModelError, match="not a parameter"):
        first_lyapunov(hutchinson(), {"name": "k", "parameter": 1.5, "omega": 1.0})

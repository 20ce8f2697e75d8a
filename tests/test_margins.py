"""ls.margins against closed forms (delay loops) and python-control (delay-free loops)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import lpre_sym as ls
from lpre_sym.margins import margins


def _delay_loop(k, tau):
    """L(s) = k e^{-s tau} / (s + 1) from input e to output y."""
    m = ls.Model("delay_loop")
    x = m.state("x")
    e = m.input("e")
    m.ode(x, -x + k * m.delay(e, tau, name="d"))
    m.output("y", x)
    return m


@pytest.mark.parametrize("k, tau", [(2.0, 0.1), (5.0, 0.05), (3.0, 0.4), (1.5, 1.2)])
def test_closed_form_first_order_with_delay(k, tau):
    mg = margins(_delay_loop(k, tau), "e", "y")
    wc = math.sqrt(k * k - 1.0)
    pm = 180.0 - math.degrees(math.atan(wc)) - math.degrees(wc * tau)
    pm = (pm + 180.0) % 360.0 - 180.0
    assert mg.gain_crossover == pytest.approx(wc / (2 * math.pi), rel=1e-10)
    assert mg.phase_margin == pytest.approx(pm, abs=1e-8)
    assert mg.gain_crossovers.size == 1  # |L| is monotonic: one crossing
    # the first phase crossover solves atan(w) + w tau = pi; GM = sqrt(1 + w^2) / k
    w180 = brentq(lambda w: math.atan(w) + w * tau - math.pi, 1e-9, math.pi / tau + 10)
    gm = math.sqrt(1 + w180 ** 2) / k
    assert mg.phase_crossovers[0] == pytest.approx(w180 / (2 * math.pi), rel=1e-10)
    assert mg.gain_margins[0] == pytest.approx(gm, rel=1e-9)
    # every further phase crossover solves atan(w) + w tau = (2n + 1) pi, GM growing
    for n, f in enumerate(mg.phase_crossovers[:5]):
        wn = brentq(lambda w: math.atan(w) + w * tau - (2 * n + 1) * math.pi, 1e-9, (2 * n + 2) * math.pi / tau)
        assert 2 * math.pi * f == pytest.approx(wn, rel=1e-10)
    assert np.all(np.diff(mg.gain_margins) > 0)
    # the reported margin is the one closest to 1: the first crossing here
    assert mg.gain_margin == pytest.approx(gm, rel=1e-9)
    assert mg.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-9)
    if pm > 0:
        assert mg.delay_margin == pytest.approx(math.radians(pm) / wc, rel=1e-8)


def test_the_margins_agree_with_the_stability_boundary():
    """Closed loop x' = -x - k x(t - tau) is stable iff the margins are positive; at GM = 1 it is marginal."""
    tau = 0.3
    w180 = brentq(lambda w: math.atan(w) + w * tau - math.pi, 1e-9, 20)
    k_crit = math.sqrt(1 + w180 ** 2)
    for k, stable in ((0.9 * k_crit, True), (1.1 * k_crit, False)):
        mg = margins(_delay_loop(k, tau), "e", "y")
        cl = ls.Model("cl")
        x = cl.state("x")
        cl.ode(x, -x - k * cl.delay(x, tau, name="d"))
        roots = ls.exact_spectrum(cl, f_max=5.0)
        assert (mg.gain_margin > 1 and mg.phase_margin > 0) == stable
        assert bool(np.all(np.asarray(roots).real < 0)) == stable


def test_against_python_control_without_delays():
    control = pytest.importorskip("control")
    # L(s) = 40 / ((s + 1)(s + 2)(s + 5)) as states in series
    m = ls.Model("third")
    x1, x2, x3 = m.state("x1"), m.state("x2"), m.state("x3")
    e = m.input("e")
    m.ode(x1, -x1 + 40 * e)
    m.ode(x2, -2 * x2 + x1)
    m.ode(x3, -5 * x3 + x2)
    m.output("y", x3)
    mg = margins(m, "e", "y")
    G = control.tf([40], np.polymul(np.polymul([1, 1], [1, 2]), [1, 5]))
    gm, pm, wcg, wcp = control.margin(G)  # wcg: phase crossover (rad/s), wcp: gain crossover
    assert mg.gain_margin == pytest.approx(gm, rel=1e-8)
    assert mg.phase_margin == pytest.approx(pm, rel=1e-8)
    assert 2 * math.pi * mg.phase_crossover == pytest.approx(wcg, rel=1e-8)
    assert 2 * math.pi * mg.gain_crossover == pytest.approx(wcp, rel=1e-8)
    sm = control.stability_margins(G)[2]
    assert mg.stability_margin == pytest.approx(sm, rel=1e-5)


def test_no_crossing_gives_infinite_margins():
    mg = margins(_delay_loop(0.5, 0.1), "e", "y")  # |L| < 1 everywhere
    assert mg.gain_crossovers.size == 0 and math.isinf(mg.phase_margin) and math.isnan(mg.gain_crossover)
    assert mg.gain_margin == pytest.approx(math.sqrt(1 + brentq(
        lambda w: math.atan(w) + 0.1 * w - math.pi, 1e-9, 40) ** 2) / 0.5, rel=1e-9)
    assert "GM" in repr(mg) and "<table>" in mg._repr_html_()


def test_bad_arguments():
    m = _delay_loop(2.0, 0.1)
    with pytest.raises(ls.ModelError, match="'u'"):
        margins(m, "u", "y")
    with pytest.raises(ls.ModelError, match="'z'"):
        margins(m, "e", "z")
    with pytest.raises(ls.SpecError, match="f_max"):
        margins(m, "e", "y", f_max=float("nan"))
    with pytest.raises(TypeError):
        margins(m, "e", "y", bogus=1)


def test_integrator_with_delay_and_an_algebraic_loop_variable():
    """L(s) = k e^{-s tau} / s through an algebraic variable: w_c = k, PM = 90° - k tau (deg),
    phase crossover pi/2 + w tau = pi, GM = w_180 / k."""
    k, tau = 3.0, 0.2
    m = ls.Model("integrator")
    x = m.state("x")
    z = m.algebraic("z")
    e = m.input("e")
    m.alg(z - k * m.delay(e, tau, name="d"), name="gain")
    m.ode(x, z)
    m.output("y", x)
    mg = margins(m, "e", "y", f_min=1e-3, f_max=100.0)
    assert mg.gain_crossover == pytest.approx(k / (2 * math.pi), rel=1e-10)
    assert mg.phase_margin == pytest.approx(90.0 - math.degrees(k * tau), abs=1e-8)
    w180 = math.pi / (2 * tau)
    assert mg.phase_crossover == pytest.approx(w180 / (2 * math.pi), rel=1e-10)
    assert mg.gain_margin == pytest.approx(w180 / k, rel=1e-9)
    assert mg.delay_margin == pytest.approx(math.radians(90.0 - math.degrees(k * tau)) / k, rel=1e-8)

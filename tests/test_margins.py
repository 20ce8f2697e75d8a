"""ls.margins against closed forms (delay loops) and python-control (delay-free loops)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import lpre_sym as ls
from lpre_sym import margins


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


# -- a lightly damped resonance: crossings inside a peak narrower than the frequency grid ---------------

def _resonant_loop(zeta, peak, w0=10.37, tau=0.0):
    """L(s) = 0.1/(s + 1) + K e^{−sτ}/(s² + 2ζω0 s + ω0²), K so that the resonance peaks at |L| ≈ peak."""
    K = peak * 2 * zeta * w0 * w0
    m = ls.Model("resonant")
    e = m.input("e")
    q, x, v = m.state("q"), m.state("x"), m.state("v")
    drive = m.delay(e, tau, name="lag") if tau else e
    m.ode(q, -q + 0.1 * e)
    m.ode(x, v)
    m.ode(v, -2 * zeta * w0 * v - w0 ** 2 * x + K * drive)
    m.output("y", x + q)

    def L(w):
        s = 1j * np.asarray(w, dtype=float)
        return 0.1 / (s + 1) + K * np.exp(-s * tau) / (s * s + 2 * zeta * w0 * s + w0 * w0)
    return m, L


def _crossings(fun, lo, hi, n=400_001):
    """Every sign change of fun on a fine uniform grid of [lo, hi], refined by brentq (numpy/scipy only)."""
    from scipy.optimize import brentq
    w = np.linspace(lo, hi, n)
    v = fun(w)
    idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
    return np.array([brentq(lambda t: float(fun(np.array([t]))[0]), w[i], w[i + 1], xtol=1e-14) for i in idx])


@pytest.mark.parametrize("zeta", [1e-3, 1e-4, 1e-5])
@pytest.mark.parametrize("tau", [0.0, 0.013])
def test_gain_crossovers_inside_a_narrow_resonance(zeta, tau):
    m, L = _resonant_loop(zeta, 3.0, tau=tau)
    w0 = 10.37
    width = max(20 * zeta * w0, 1e-3)
    ref = _crossings(lambda w: np.abs(L(w)) - 1.0, w0 - width, w0 + width)
    assert ref.size == 2                                # the two sides of the peak
    mg = ls.margins(m, "e", "y")
    assert np.allclose(mg.gain_crossovers * 2 * np.pi, ref, rtol=1e-10, atol=0)
    pm_ref = np.remainder(np.degrees(np.angle(L(ref))), 360.0) - 180.0
    assert np.allclose(mg.phase_margins, pm_ref, atol=1e-6)
    assert mg.phase_margin == pytest.approx(pm_ref[np.argmin(np.abs(pm_ref))], abs=1e-6)
    assert any("refined around" in n for n in mg.notes), mg.notes


def test_phase_crossovers_inside_a_narrow_resonance():
    # a delay turns the phase through −180° inside the peak: that crossing is found with its gain margin
    m, L = _resonant_loop(1e-4, 0.5, tau=0.101)       # ω0τ ≈ 60°: −180° about 0.6 σ above ω0; |L| < 1
    w0 = 10.37
    ref = _crossings(lambda w: L(w).imag, w0 - 0.05, w0 + 0.05)
    ref = ref[L(ref).real < 0]
    mg = ls.margins(m, "e", "y")
    found = mg.phase_crossovers * 2 * np.pi
    near = found[np.abs(found - w0) < 0.05]
    assert ref.size >= 1 and near.shape == ref.shape and np.allclose(near, ref, rtol=1e-10, atol=0)
    gm = 1.0 / np.abs(L(ref))
    assert np.allclose(mg.gain_margins[np.abs(found - w0) < 0.05], gm, rtol=1e-8)
    assert np.isinf(mg.phase_margin)

"""Linear multistep methods (paper 2's Adams and implicit families) against closed forms."""

import math
import warnings
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg as sl

import lpre_sym as ls
from lpre_sym.codegen import codegen
from lpre_sym.simulate import simulate
from lpre_sym.errors import DelayError, SimulationError, SpecError, StepSizeWarning
from lpre_sym.methods import (LinearMultistep, boundary_along_ray, intervals_along_ray, method,
                              stability_region, step_advice)

LMM = ("ab2", "ab3", "ab4", "implicit-euler", "trapezoid", "bdf2")


def _roots_reference(alpha, beta, z):
    """Roots of ρ(ζ) − zσ(ζ) with numpy.roots, point by point (independent of the package)."""
    c = np.array(alpha, complex) - z * np.array(beta, complex)
    return np.roots(c[::-1])


def test_registry_and_order_conditions():
    for name in LMM:
        m = ls.method(name)
        assert isinstance(m, LinearMultistep)
        # the order conditions in exact arithmetic, written out here
        a = [Fraction(v) for v in m.exact_alpha]
        b = [Fraction(v) for v in m.exact_beta]
        for q in range(m.order + 1):
            cq = sum(aj * j**q for j, aj in enumerate(a)) - q * sum(bj * j**(q - 1) for j, bj in enumerate(b)
                                                                     if q > 0)
            assert cq == 0
    assert ls.method("ab4").steps == 4 and not ls.method("ab4").implicit
    assert ls.method("bdf2").implicit and ls.method("bdf2").steps == 2
    with pytest.raises(SpecError, match="order condition"):
        LinearMultistep("bad", alpha=[0, -1, 1], beta=[Fraction(-1, 2), Fraction(3, 2), 0], order=3)
    with pytest.raises(SpecError, match="zero-stable"):
        LinearMultistep("unstable", alpha=[-5, 4, 1], beta=[2, 4, 0], order=3)
    with pytest.raises(SpecError, match="alpha\\[k\\] == 1"):
        LinearMultistep("unnormalised", alpha=[-2, 2], beta=[0, 2], order=1)


def test_adams_real_axis_limits_shrink_with_order():
    # closed forms: AB2 -1, AB3 -6/11, AB4 -3/10
    for name, limit in (("ab2", 1.0), ("ab3", 6 / 11), ("ab4", 3 / 10)):
        assert boundary_along_ray(name, -1) == pytest.approx(limit, rel=1e-10)
    # the reference: |ζ| = 1 exactly at z = -limit (ζ = -1 is a root there)
    for name, limit in (("ab2", 1.0), ("ab3", 6 / 11), ("ab4", 3 / 10)):
        m = ls.method(name)
        r = _roots_reference(m.alpha, m.beta, -limit)
        assert np.max(np.abs(r)) == pytest.approx(1.0, abs=1e-9)
        assert np.max(np.abs(_roots_reference(m.alpha, m.beta, -1.01 * limit))) > 1


def test_root_condition_against_numpy_roots_on_a_grid():
    re = np.linspace(-4.5, 5.5, 37)
    im = np.linspace(-3.2, 3.2, 29)
    Z = re[None, :] + 1j * im[:, None]
    for name in LMM:
        m = ls.method(name)
        got = stability_region(name, re, im)
        ref = np.zeros(Z.shape, bool)
        for idx, z in np.ndenumerate(Z):
            r = _roots_reference(m.alpha, m.beta, z)
            deg_drop = abs(m.alpha[-1] - z * m.beta[-1]) < 1e-14
            ref[idx] = (not deg_drop) and np.all(np.abs(r) <= 1 + 1e-9)
        margin = np.zeros(Z.shape, bool)  # points within 1e-6 of |ζ| = 1 may go either way
        for idx, z in np.ndenumerate(Z):
            r = _roots_reference(m.alpha, m.beta, z)
            margin[idx] = np.any(np.abs(np.abs(r) - 1) < 1e-6)
        assert np.array_equal(got[~margin], ref[~margin]), name


def test_implicit_methods_cover_the_left_half_plane_and_much_of_the_right():
    rng = np.random.default_rng(3)
    left = -rng.uniform(0, 50, 400) + 1j * rng.uniform(-50, 50, 400)
    for name in ("implicit-euler", "trapezoid", "bdf2"):
        assert np.all(ls.method(name).stable(left)), name
    ie = ls.method("implicit-euler")
    # R(z) = 1/(1 - z): stable iff |1 - z| >= 1 (closed form), so the whole RHP outside the disc
    pts = rng.uniform(-3, 4, 500) + 1j * rng.uniform(-3, 3, 500)
    far = np.abs(np.abs(1 - pts) - 1) > 1e-9
    assert np.array_equal(ie.stable(pts)[far], (np.abs(1 - pts) >= 1)[far])
    assert ie.stable(3.0) and ie.stable(1 + 1.5j) and not ie.stable(0.5 + 0.2j)
    # BDF2: stable on the positive real axis beyond z = 4 (ζ = -1 there), unstable before
    assert [tuple(round(v, 9) for v in iv) for iv in intervals_along_ray("bdf2", 1)] == [(4.0, math.inf)]
    # trapezoid: exactly the closed left half-plane
    assert ls.method("trapezoid").stable(1e-3j * 7) and not ls.method("trapezoid").stable(1e-6 + 1j)


def test_rk2_predictor_corrector_has_heuns_region_not_the_trapezoids():
    re = np.linspace(-3, 1, 81)
    im = np.linspace(-2.5, 2.5, 61)
    pc = stability_region("rk2-pc", re, im)
    assert np.array_equal(pc, stability_region("heun", re, im))
    # R(z) = 1 + z + z²/2 (closed form) against the trapezoid's whole left half-plane
    Z = re[None, :] + 1j * im[:, None]
    ref = np.abs(1 + Z + Z**2 / 2) <= 1 + 1e-12
    edge = np.abs(np.abs(1 + Z + Z**2 / 2) - 1) < 1e-9
    assert np.array_equal(pc[~edge], ref[~edge])
    assert not pc[(Z.real < -2.5)].any() and stability_region("trapezoid", [-2.9], [0.0]).all()


def test_principal_and_parasitic_roots():
    ab3 = ls.method("ab3")
    assert np.allclose(ab3.parasitic(0.0), 0.0)                      # ρ(ζ) = ζ³ − ζ²
    assert np.allclose(np.sort_complex(ls.method("bdf2").parasitic(0.0)), [1 / 3])
    z = np.array([-0.01, -0.05 + 0.03j, 0.02j])
    for name in LMM:
        m = ls.method(name)
        w = m.distorted(z)
        # the principal root approximates e^z to the method's order: ln ζ_1 - z = O(z^{p+1})
        assert np.all(np.abs(w - z) <= 5 * np.abs(z) ** (m.order + 1)), name
        # and it is a root of ρ(ζ) − zσ(ζ)
        for zi, wi in zip(z, w):
            c = m.alpha - zi * m.beta
            assert abs(np.polyval(c[::-1], np.exp(wi))) < 1e-12


def test_step_advice_for_implicit_and_multistep_methods():
    adv = step_advice([-17.0, -0.9, -10.2 + 10.5j], method="bdf2")
    assert math.isinf(adv.h_stable) and "h_stable   = inf" in str(adv)
    assert 0 < adv.h_accurate < 0.1
    # AB2 on λ = -17: h_stable = 1/17 (real-axis limit 1)
    assert step_advice([-17.0], method="ab2").h_stable == pytest.approx(1 / 17, rel=1e-9)
    # an unstable root inside implicit Euler's region for large h: reported as hidden
    adv = step_advice([0.5, -1.0], method="implicit-euler")
    (lam, iv), = adv.unstable_covered
    assert lam == 0.5 and iv[0][0] == pytest.approx(4.0, rel=1e-9) and math.isinf(iv[0][1])


def _exact_lin(A, x0, t):
    return sl.expm(np.asarray(A) * t) @ np.asarray(x0)


def _osc():
    m = ls.Model("osc")
    x = m.state("x", 1.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, -4.0 * x - 0.3 * v)
    return m, [[0, 1], [-4, -0.3]]


@pytest.mark.parametrize("name,order", [("ab2", 2), ("ab3", 3), ("ab4", 4), ("implicit-euler", 1),
                                        ("trapezoid", 2), ("bdf2", 2), ("rk2-pc", 2)])
def test_observed_order_by_step_halving(name, order):
    m, A = _osc()
    ref = _exact_lin(A, [1.0, 0.0], 2.0)
    errs = []
    for h in (0.02, 0.01, 0.005):
        r = simulate(m, 2.0, method=name, h=h, warn=False)
        errs.append(np.hypot(r["x"][-1] - ref[0], r["v"][-1] - ref[1]))
    slopes = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(abs(sl_ - order) < 0.2 for sl_ in slopes), slopes


def test_dae_with_implicit_and_adams_methods():
    # x' = -z, 0 = z^3 + z - x^3 - x  =>  z = x, x = e^{-t}
    m = ls.Model("dae")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.9)
    m.ode(x, -z)
    m.alg(z**3 + z - x**3 - x)
    for name, order in (("bdf2", 2), ("trapezoid", 2), ("ab3", 3)):
        errs = []
        for h in (0.04, 0.02, 0.01):
            r = simulate(m, 1.0, method=name, h=h, warn=False, newton_iters=6)
            errs.append(abs(r["x"][-1] - math.exp(-1.0)))
            assert np.allclose(r["z"], r["x"], atol=1e-9)
        slopes = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
        assert all(abs(s - order) < 0.25 for s in slopes), (name, slopes)


def test_stiff_system_implicit_methods_at_large_step():
    # λ = -1 and -1000: at h = 0.1, h·λ = -100 is far outside every explicit region
    m = ls.Model("stiff")
    a = m.state("a", 1.0)
    b = m.state("b", 1.0)
    m.ode(a, -a)
    m.ode(b, -1000.0 * (b - a))
    r = simulate(m, 3.0, method="implicit-euler", h=0.1, warn=False)
    assert r["a"][-1] == pytest.approx((1 / 1.1) ** 30, rel=1e-12)   # R(z) = 1/(1 - z), z = -0.1
    assert abs(r["b"][-1] - r["a"][-1]) < 1e-3
    r = simulate(m, 3.0, method="bdf2", h=0.1, warn=False)
    assert r["a"][-1] == pytest.approx(math.exp(-3.0), rel=0.02)
    assert abs(r["b"][-1] - r["a"][-1]) < 1e-3
    for name in ("euler", "rk4", "ab2"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                r = simulate(m, 3.0, method=name, h=0.1)
                assert abs(r["b"][-1]) > 1e6
            except SimulationError:
                pass


def test_implicit_method_hides_a_physically_unstable_root():
    m = ls.Model("grow")
    x = m.state("x", 1.0)
    m.ode(x, 0.5 * x)
    with pytest.warns(StepSizeWarning, match="look stable"):
        r = simulate(m, 50.0, method="implicit-euler", h=5.0)
    # the numerical solution decays as |R(2.5)|^n = (1/1.5)^n (closed form) while e^{0.5 t} grows
    assert abs(r["x"][-1]) == pytest.approx((1 / 1.5) ** 10, rel=1e-12)
    assert ls.method("implicit-euler").stable(2.5)


def test_restart_after_a_limit_switch():
    # x' = u - x with x <= 0.3: the stop is reached (restart), the state rests there, and after u
    # drops it leaves the stop (the starter takes that step and the next)
    m = ls.Model("stop")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, u - x)
    m.limit(x, hi=0.3)
    r = simulate(m, 3.0, method="ab3", h=0.01, inputs={"u": lambda t: 1.0 if t < 1.5 else 0.0}, warn=False)
    assert r.cost["starter_steps"] == 3 * 2          # three starts of k - 1 = 2 RK4 steps each
    assert "3 start(s)" in " ".join(r.notes)
    ref = simulate(m, 3.0, method="rk4", h=0.01, inputs={"u": lambda t: 1.0 if t < 1.5 else 0.0}, warn=False)
    assert np.max(np.abs(r["x"] - ref["x"])) < 1e-3
    assert np.max(r["x"]) == pytest.approx(0.3)
    # without restarts the stop is never left: cost of the restarts in right-hand-side evaluations
    assert r.cost["rhs_evals"] == (r.cost["steps"] - 6) + 6 * 4


def test_bad_uses_are_refused_clearly(tmp_path):
    m = ls.Model("d")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.1, name="lag"))
    with pytest.raises(DelayError, match="delays=SPEC"):
        simulate(m, 1.0, method="ab2", h=0.01)
    r = simulate(m, 1.0, method="ab2", h=0.01, delays="pade:2", warn=False)
    assert np.isfinite(r["x"][-1])
    m2 = ls.Model("p")
    y = m2.state("y", 1.0)
    m2.ode(y, -y)
    # exact delays stay refused in C too, before anything is written
    with pytest.raises(DelayError, match="delays=SPEC"):
        codegen(m, str(tmp_path), method="ab2", h=0.01, delays="exact")
    assert not list(tmp_path.iterdir())
    with pytest.raises(SpecError, match="past"):
        simulate(m2, 1.0, method="bdf2", h=0.01, past={"y": 1.0})
    with pytest.raises(SpecError, match="substeps"):
        simulate(m2, 1.0, method="ab2", h=0.01, substeps={"y": 2})
    with pytest.raises(SpecError, match="multistep"):
        ls.methods.explicit_step("ab2", lambda t, x: -x, 0.0, np.array(1.0), 0.1)

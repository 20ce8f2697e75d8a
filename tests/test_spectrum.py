"""The exact spectrum against references that do not come from lpre_sym:
Lambert-W closed forms, closed-form quasi-polynomials with a brute-force
argument-principle count written here, and numpy eigenvalues."""

import numpy as np
import pytest
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym.errors import LpreError, SpecError, SpectrumError
from lpre_sym import linearize
from lpre_sym import characteristic_function, exact_spectrum
from lpre_sym import approximate


def lambert_w_roots(a, b, tau, branches):
    """Roots of λ = a + b e^{−λτ}: λ = a + W_k(bτ e^{−aτ})/τ, one per branch k."""
    arg = b * tau * np.exp(-a * tau)
    lam = np.array([a + lambertw(arg, k) / tau for k in branches], dtype=complex)
    lam.imag[np.abs(lam.imag) <= 1e-13 * np.maximum(1.0, np.abs(lam))] = 0.0
    return lam


def in_box(lam, f_max, re_min, re_max=np.inf):
    w = 2 * np.pi * f_max
    sel = (lam.imag >= 0) & (lam.imag <= w) & (lam.real >= re_min) & (lam.real <= re_max)
    out = np.unique(lam[sel])          # W_0 and W_-1 can coincide only at the branch point
    return out[np.lexsort((out.real, out.imag))]


def scalar_model(a, b, tau):
    m = ls.Model("scalar")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d"))
    return m


def brute_force_count(q, re_lo, re_hi, w, n_per_unit=400, n_min=20000):
    """Roots of q inside the rectangle: winding number on a fine uniform polyline."""
    corners = [complex(re_hi, -w), complex(re_hi, w), complex(re_lo, w), complex(re_lo, -w)]
    pts = []
    for c0, c1 in zip(corners, corners[1:] + corners[:1]):
        n = max(n_min, int(abs(c1 - c0) * n_per_unit))
        pts.append(np.linspace(c0, c1, n, endpoint=False))
    pts = np.concatenate(pts + [corners[:1]])
    v = q(pts)
    dphi = np.angle(v[1:] / v[:-1])
    assert np.max(np.abs(dphi)) < 0.5, "reference contour too coarse"
    return int(round(np.sum(dphi) / (2 * np.pi)))


@pytest.mark.parametrize("a, b, tau, f_max, re_min", [
    (-1.0, -2.0, 1.0, 5.0, -500.0),     # complex branches only
    (-1.0, 0.3, 1.0, 3.0, -50.0),      # a real root from W_0
    (-1.0, -0.1, 1.0, 3.0, -50.0),     # two real roots (W_0, W_-1)
    (0.5, -1.0, 0.5, 10.0, -100.0),    # unstable
    (-2.0, 1.5, 0.01, 50.0, -500.0),   # a short delay: its chain lies left of the box
    (-5.0, -50.0, 0.02, 50.0, -500.0),
])
def test_scalar_against_lambert_w(a, b, tau, f_max, re_min):
    ref = in_box(lambert_w_roots(a, b, tau, range(-80, 81)), f_max, re_min)
    got = exact_spectrum(scalar_model(a, b, tau), f_max, re_min=re_min)
    assert got.size == ref.size
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * max(1.0, np.max(np.abs(ref), initial=0)))
    # real roots come back with exactly zero imaginary part
    assert np.all(got.imag[np.abs(ref.imag) == 0] == 0.0)


def test_dae_with_delayed_algebraic_variable():
    # x' = -x + z(t - tau), 0 = z - 0.5 x  =>  λ + 1 - 0.5 e^{-λτ} = 0
    tau = 0.1
    m = ls.Model("dae")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -x + m.delay(z, tau, name="dz"))
    m.alg(z - 0.5 * x, name="zdef")
    ref = in_box(lambert_w_roots(-1.0, 0.5, tau, range(-80, 81)), 50.0, -100.0)
    got = exact_spectrum(m, 50.0, re_min=-100.0)
    assert got.size == ref.size >= 3
    np.testing.assert_allclose(got, ref, atol=1e-10 * np.max(np.abs(ref)))


def test_delay_of_a_delay_and_of_an_input():
    # d2 = x(t - 0.3 - 0.2): the same roots as one delay of 0.5; a delayed input changes nothing
    m = ls.Model("chain")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    d1 = m.delay(x, 0.3, name="d1")
    d2 = m.delay(d1, 0.2, name="d2")
    m.ode(x, -x - 2.0 * d2 + m.delay(u, 0.7, name="du"))
    ref = in_box(lambert_w_roots(-1.0, -2.0, 0.5, range(-80, 81)), 20.0, -60.0)
    got = exact_spectrum(m, 20.0, re_min=-60.0)
    assert got.size == ref.size
    np.testing.assert_allclose(got, ref, atol=1e-10 * np.max(np.abs(ref)))


def two_delay_model():
    m = ls.Model("two")
    x1 = m.state("x1", 0.0)
    x2 = m.state("x2", 0.0)
    m.ode(x1, -x1 + 0.8 * m.delay(x2, 0.05, name="d1") + 0.3 * x2)
    m.ode(x2, -0.5 * x2 - 20.0 * m.delay(x1, 0.012, name="d2"))
    return m


def two_delay_q(lam):
    # det [[λ+1, -(0.8 e^{-0.05λ} + 0.3)], [20 e^{-0.012λ}, λ+0.5]]
    return (lam + 1) * (lam + 0.5) + 20.0 * np.exp(-0.012 * lam) * (0.8 * np.exp(-0.05 * lam) + 0.3)


def test_two_states_two_delays_against_brute_force_count():
    f_max, re_min, re_max = 50.0, -200.0, 30.0
    got, info = exact_spectrum(two_delay_model(), f_max, re_min=re_min, re_max=re_max, return_info=True)
    scale = np.abs(got) ** 2 + 20 * np.exp(-0.062 * got.real)
    assert np.max(np.abs(two_delay_q(got)) / scale) < 1e-12
    n_ref = brute_force_count(two_delay_q, re_min, re_max, 2 * np.pi * f_max)
    n_got = int(np.sum(np.where(got.imag > 0, 2, 1)))
    assert n_ref == n_got >= 4
    assert info["count"] >= n_got and np.all(info["residuals"] < 1e-12)


def test_neutral_type_chain():
    # z = 0.5 z(t - tau) + x, x' = -2x + z:  (λ + 2)(1 - 0.5 e^{-λτ}) - 1 = 0, chain at Re = ln(0.5)/τ
    tau = 0.1
    m = ls.Model("neutral")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -2 * x + z)
    m.alg(z - 0.5 * m.delay(z, tau, name="dz") - x, name="zdef")

    def q(lam):
        return (lam + 2) * (1 - 0.5 * np.exp(-lam * tau)) - 1

    got = exact_spectrum(m, 50.0, re_min=-50.0, re_max=10.0)
    assert np.max(np.abs(q(got)) / (1 + np.abs(got))) < 1e-12
    n_ref = brute_force_count(q, -50.0, 10.0, 2 * np.pi * 50.0)
    assert int(np.sum(np.where(got.imag > 0, 2, 1))) == n_ref
    chain = got[np.abs(got.real - np.log(0.5) / tau) < 0.5]
    assert chain.size >= 4


def test_no_delays_equals_eigenvalues():
    m = ls.Model("ode")
    x1, x2, x3 = (m.state(n, 0.0) for n in ("x1", "x2", "x3"))
    z = m.algebraic("z", 0.0)
    m.ode(x1, x2)
    m.ode(x2, -400.0 * x1 - 4.0 * x2 + z)
    m.ode(x3, -3.0 * x3 + x1)
    m.alg(z - 0.5 * x3 + 0.1 * x1, name="zdef")
    A = linearize(m).A
    ref = in_box(np.linalg.eigvals(A).astype(complex), 50.0, -500.0)
    got = exact_spectrum(m, 50.0)
    assert got.size == ref.size == 2     # one complex pair (upper member) and one real root
    np.testing.assert_allclose(got, ref, atol=1e-11 * np.max(np.abs(ref)))


def test_characteristic_function_closed_form():
    a, b, tau = -2.0, 3.0, 0.05
    F = characteristic_function(scalar_model(a, b, tau))
    lam = np.array([0.0, 1j, -300 + 40j, 25 - 7j])
    ref = lam - a - b * np.exp(-lam * tau)
    np.testing.assert_allclose(F(lam), ref, rtol=1e-12)
    assert isinstance(F(1j), complex)


def test_approximants_converge_to_exact_root():
    a, b, tau = -1.0, -2.0, 1.0
    m = scalar_model(a, b, tau)
    exact = exact_spectrum(m, 1.0, re_min=-5.0)
    lam0 = lambert_w_roots(a, b, tau, [0])[0]
    lam0 = lam0.conjugate() if lam0.imag < 0 else lam0
    np.testing.assert_allclose(exact[0], lam0, atol=1e-12)

    def err(spec):
        ev = linearize(approximate(m, spec)).eigenvalues()
        return np.min(np.abs(ev - lam0))

    pade = [err(f"pade:{n}") for n in range(1, 6)]
    assert all(e2 < 0.2 * e1 for e1, e2 in zip(pade, pade[1:]))   # faster than any fixed rate here
    assert pade[-1] < 1e-6
    ks = np.array([8, 16, 32, 64])
    chain = np.array([err(f"chain:{k}*pade:1") for k in ks])
    slope = np.polyfit(np.log(ks), np.log(chain), 1)[0]
    assert -2.15 < slope < -1.85


def test_crippled_seeds_raise_with_both_counts():
    m = scalar_model(-1.0, -2.0, 1.0)
    with pytest.raises(SpectrumError) as info:
        exact_spectrum(m, 5.0, re_min=-20.0, seeds=[-0.1 + 2.0j])   # one seed for five roots
    msg = str(info.value)
    assert "counts 10 roots" in msg and "2 were found" in msg
    # the same keyword with enough starts certifies
    ref = in_box(lambert_w_roots(-1.0, -2.0, 1.0, range(-20, 21)), 5.0, -20.0)
    got = exact_spectrum(m, 5.0, re_min=-20.0, seeds=ref + 0.05)
    np.testing.assert_allclose(got, ref, atol=1e-11)


@pytest.mark.parametrize("kw, name", [
    (dict(f_max=0.0), "f_max"), (dict(f_max=-1.0), "f_max"), (dict(f_max=np.nan), "f_max"),
    (dict(f_max="x"), "f_max"), (dict(re_min=np.inf), "re_min"), (dict(re_min=0.0), "re_min"),
    (dict(re_min=0.5), "re_min"), (dict(re_min="a"), "re_min"),
    (dict(re_min=-1.0, re_max=-2.0), "re_max"), (dict(tol=0.0), "tol"),
])
def test_bad_arguments(kw, name):
    with pytest.raises(SpecError) as info:
        exact_spectrum(scalar_model(-1.0, -2.0, 1.0), **kw)
    assert isinstance(info.value, ValueError) and isinstance(info.value, LpreError)
    assert f"`{name}`" in str(info.value)


def test_info_and_sorting():
    got, info = exact_spectrum(scalar_model(-1.0, 0.3, 1.0), 3.0, re_min=-50.0, return_info=True)
    assert got[0].imag == 0.0 and np.all(np.diff(got.imag) >= 0)
    assert info["count"] == info["found"] == int(np.sum(np.where(got.imag > 0, 2, 1)))
    assert info["contour_points"] > 0 and info["seeds"] > 0
    assert np.all(info["residuals"] < 1e-13)


def test_retry_finds_roots_the_seeds_missed(monkeypatch):
    # without approximant seeds, the strip subdivision with Newton grids must still find them all
    import lpre_sym.analysis.contour as contour
    monkeypatch.setattr(contour, "_seed_eigenvalues", lambda *a, **k: np.zeros(0, complex))
    ref = in_box(lambert_w_roots(-5.0, -50.0, 0.02, range(-80, 81)), 50.0, -500.0)
    got = exact_spectrum(scalar_model(-5.0, -50.0, 0.02), 50.0)
    np.testing.assert_allclose(got, ref, atol=1e-10 * np.max(np.abs(ref)))
    got, info = exact_spectrum(two_delay_model(), 50.0, re_min=-200.0, re_max=30.0, return_info=True)
    assert info["counts"] > 1
    assert got.size == 4 and np.max(np.abs(two_delay_q(got)) / np.abs(got) ** 2) < 1e-12


def test_double_root_is_repeated():
    # bτe^{-aτ} = -1/e: the branch point of W, a double root at λ = a - 1/τ (split by rounding only)
    a, tau = -1.0, 1.0
    got = exact_spectrum(scalar_model(a, -np.exp(-2.0), tau), 3.0, re_min=-50.0)
    near = got[np.abs(got - (a - 1 / tau)) < 1e-6]
    assert near.size == 2


# -- the default window and the left edge ------------------------------------------------

def test_default_window_follows_the_band():
    # a mode at 40 Hz with decrement 8 (Re λ = -320) is inside the default window at f_max = 50,
    # left out by re_min = -100; the window searched comes back in the info
    m = ls.Model("osc")
    x1, x2 = m.state("x1", 0.0), m.state("x2", 0.0)
    u = m.input("u", 0.0)
    w, sig = 2 * np.pi * 40.0, -8.0 * 40.0
    m.ode(x1, x2)
    m.ode(x2, -(sig ** 2 + w ** 2) * x1 + 2 * sig * x2 + m.delay(u, 0.01, name="du"))
    got, info = exact_spectrum(m, 50.0, return_info=True)
    assert info["window"]["re_min"] == -500.0 and info["window"]["im_max"] == pytest.approx(2 * np.pi * 50)
    np.testing.assert_allclose(got, [complex(sig, w)], rtol=1e-12)
    assert exact_spectrum(m, 50.0, re_min=-100.0).size == 0
    assert exact_spectrum(m, 20.0, re_min=-400.0).size == 0        # 40 Hz is above the band


def _scaled_count(q_scaled, re_lo, re_hi, w, n_per_unit):
    """brute_force_count for a function already multiplied by a nonvanishing entire factor."""
    return brute_force_count(q_scaled, re_lo, re_hi, w, n_per_unit=n_per_unit, n_min=4000)


def test_one_variable_behind_two_delays_default_window():
    # x' = -x - 2 x(t-1) - 1.5 x(t-√2): at Re λ = -500 the determinant is e^-700 of its terms
    r2 = np.sqrt(2.0)
    m = ls.Model("two")
    x = m.state("x", 0.0)
    m.ode(x, -x - 2.0 * m.delay(x, 1.0, name="d1") - 1.5 * m.delay(x, r2, name="d2"))
    got, info = exact_spectrum(m, 50.0, return_info=True)
    win = info["window"]

    def qs(lam):   # q(λ) e^{√2 λ}: the same zeros, no overflow
        return (lam + 1) * np.exp(r2 * lam) + 2.0 * np.exp((r2 - 1) * lam) + 1.5

    n_ref = _scaled_count(qs, win["re_min"], win["re_max"], win["im_max"], 40)
    assert int(np.sum(np.where(got.imag > 0, 2, 1))) == n_ref > 100
    scale = np.abs(got) + 1 + 2 * np.exp(-got.real) + 1.5 * np.exp(-r2 * got.real)
    q = got + 1 + 2 * np.exp(-got) + 1.5 * np.exp(-r2 * got)
    assert np.max(np.abs(q) / scale) < 1e-12


@pytest.mark.parametrize("seed, taus, srcs", [
    (3, (0.7, 1.3, 0.45), (0, 0, 2)),                        # two delays behind x0, one behind x2
    (5, (1.0, np.sqrt(2.0), np.sqrt(3.0)), (0, 0, 0)),       # three behind one variable
])
def test_five_states_three_delays_default_window(seed, taus, srcs):
    rng = np.random.default_rng(seed)
    if seed == 3:
        A = rng.normal(size=(5, 5)) - 2 * np.eye(5)
        Cm = np.array([[0.8, -0.5, 0.3, 0.2, -0.6], [0.1, 0.4, -0.7, 0.3, 0.2], [-0.3, 0.2, 0.5, -0.4, 0.6]])
    else:
        A = rng.normal(size=(5, 5)) - 1.5 * np.eye(5)
        Cm = rng.normal(size=(3, 5))
    m = ls.Model("five")
    xs = [m.state(f"x{i}", 0.0) for i in range(5)]
    ds = [m.delay(xs[s], tk, name=f"d{k}") for k, (s, tk) in enumerate(zip(srcs, taus))]
    for i in range(5):
        m.ode(xs[i], sum(A[i, j] * xs[j] for j in range(5)) + sum(Cm[k, i] * ds[k] for k in range(3)))
    got, info = exact_spectrum(m, 50.0, return_info=True)
    win = info["window"]
    T = {j: max(tk for s, tk in zip(srcs, taus) if s == j) for j in set(srcs)}

    def dets(lam):   # column j multiplied by e^{T_j λ}: the same zeros, no overflow
        lam = np.asarray(lam)
        M = lam[:, None, None] * np.eye(5) - A
        for j, Tj in T.items():
            col = M[:, :, j] * np.exp(Tj * lam)[:, None]
            for k, (s, tk) in enumerate(zip(srcs, taus)):
                if s == j:
                    col = col - Cm[k][None, :] * np.exp((Tj - tk) * lam)[:, None]
            M[:, :, j] = col
        return np.linalg.det(M)

    n_ref = _scaled_count(dets, win["re_min"], win["re_max"], win["im_max"], 30)
    assert int(np.sum(np.where(got.imag > 0, 2, 1))) == n_ref > 100
    assert np.all(info["residuals"] < 1e-10)


def test_long_delay_far_left_edge_against_lambert_w_without_numpy_warnings():
    # x' = -x - 0.5 x(t - 17): λ = -1 + W_k(-0.5·17·e^17)/17; the window's left edge (Re λ = -550)
    # gives e^{Re λ τ} = e^{-9350}, which underflows: the log of the scale is taken exactly
    import warnings
    from scipy.special import lambertw

    m = ls.Model("long")
    x = m.state("x", 0.0)
    m.ode(x, -x - 0.5 * m.delay(x, 17.0, name="d"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        roots = np.asarray(ls.exact_spectrum(m, f_max=55.0))
    ref = np.array([-1 + lambertw(-0.5 * 17 * np.exp(17.0), k) / 17 for k in range(-1200, 1201)])
    ref = ref[(ref.imag >= 0) & (ref.imag <= 2 * np.pi * 55.0) & (ref.real >= -550.0)]
    up = roots[roots.imag >= 0]
    assert len(up) == len(ref) > 900
    assert max(np.min(np.abs(up - z)) / abs(z) for z in ref) < 1e-12

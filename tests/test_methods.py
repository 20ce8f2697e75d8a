"""Tests of lpre_sym.methods and the region figures of lpre_sym.plots.

References come from outside the code under test: closed-form stability
polynomials, sympy's exact arithmetic on a tableau typed in here, numpy's
polynomial roots, closed-form ODE solutions, and the numbers of paper 2
(A. V. Nei, CIAM, 2022).
"""

import math
import os

import numpy as np
import pytest
import sympy as sp

from lpre_sym.errors import SpecError
from lpre_sym.methods import (
    METHODS, ButcherTableau, runge_kutta_names, accuracy_region, boundary_along_ray, explicit_step,
    intervals_along_ray, method, methods_table, rounding_limit, stability_region,
    step_advice, stiffness,
)

FACT = [1, 1, 2, 6, 24, 120]

# closed-form stability polynomials (ascending coefficients)
CLOSED = {
    "euler": [1, 1],
    "rk2": [1, 1, 1 / 2],
    "heun": [1, 1, 1 / 2],
    "rk4": [1 / FACT[k] for k in range(5)],
    "merson": [1, 1, 1 / 2, 1 / 6, 1 / 24, 1 / 144],
}


# ---------------------------------------------------------------- tableaux
@pytest.mark.parametrize("name", list(CLOSED))
def test_stability_polynomial_closed_form(name):
    m = method(name)
    np.testing.assert_allclose(m.stability_polynomial, CLOSED[name], rtol=1e-14, atol=1e-15)
    z = np.array([-2.5 + 0.3j, 0.1 + 2.5j, -0.7, 1.3j])
    np.testing.assert_allclose(m.stability(z), np.polyval(CLOSED[name][::-1], z), rtol=1e-13)


def test_merson_polynomial_exact_with_sympy():
    # Kutta–Merson, standard coefficients, typed in here as exact rationals
    R = sp.Rational
    A = sp.Matrix([
        [0, 0, 0, 0, 0],
        [R(1, 3), 0, 0, 0, 0],
        [R(1, 6), R(1, 6), 0, 0, 0],
        [R(1, 8), 0, R(3, 8), 0, 0],
        [R(1, 2), 0, R(-3, 2), 2, 0],
    ])
    b = sp.Matrix([[R(1, 6), 0, 0, R(2, 3), R(1, 6)]])
    c = sp.Matrix([0, R(1, 3), R(1, 3), R(1, 2), 1])
    z = sp.symbols("z")
    one = sp.ones(5, 1)
    Rz = sp.expand((sp.Matrix([[1]]) + z * b * (sp.eye(5) - z * A).inv() * one)[0, 0])
    assert sp.simplify(Rz - (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24 + z**5 / 144)) == 0
    m = method("merson")
    np.testing.assert_allclose(m.A, np.array(A, dtype=float), atol=1e-16)
    np.testing.assert_allclose(m.b, np.array(b, dtype=float).ravel(), atol=1e-16)
    np.testing.assert_allclose(m.c, np.array(c, dtype=float).ravel(), atol=1e-16)
    poly = sp.Poly(Rz, z).all_coeffs()[::-1]
    np.testing.assert_allclose(m.stability_polynomial, [float(p) for p in poly], rtol=1e-14)
    # the standard error estimate E = h/30 (2F1 - 9F3 + 8F4 - F5)
    np.testing.assert_allclose(m.error_weights, np.array([2, 0, -9, 8, -1]) / 30, atol=1e-16)


def test_orders_stages_costs():
    want = {"euler": (1, 1, 1), "rk2": (2, 2, 2), "heun": (2, 2, 2), "rk4": (4, 4, 5),
            "merson": (4, 5, 6)}
    for name, (order, stages, paper) in want.items():
        m = method(name)
        assert (m.order, m.stages) == (order, stages)
        assert m.cost() == stages and m.cost("stages") == stages
        assert m.cost("paper") == paper
        assert m.cost(3.5) == 3.5
    with pytest.raises(SpecError, match="normalisation"):
        method("rk4").cost("fast")


def test_method_lookup():
    assert method("RK4") is METHODS["rk4"]
    assert method(" Merson ") is METHODS["merson"]
    with pytest.raises(SpecError, match="'rk9'") as exc:
        method("rk9")
    for name in ("euler", "rk2", "heun", "rk4", "merson"):
        assert name in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_broken_tableaux_rejected():
    with pytest.raises(SpecError, match="row sum"):
        ButcherTableau("bad", A=[[0, 0], [0.5, 0]], b=[0, 1], c=[0, 1])
    with pytest.raises(SpecError, match="not explicit"):
        ButcherTableau("impl", A=[[0.5, 0], [0, 0.5]], b=[0.5, 0.5])
    with pytest.raises(SpecError, match=r"stated order 3.*b·c² = 1/3"):
        ButcherTableau("rk2x", A=[[0, 0], [0.5, 0]], b=[0, 1], order=3)
    with pytest.raises(SpecError, match="not consistent"):
        ButcherTableau("inc", A=[[0, 0], [1, 0]], b=[0.5, 0.4])
    with pytest.raises(SpecError, match="wrong shape"):
        ButcherTableau("shape", A=[[0, 0, 0], [1, 0, 0]], b=[0.5, 0.5])
    with pytest.raises(SpecError, match="finite"):
        ButcherTableau("nan", A=[[0, 0], [np.nan, 0]], b=[0.5, 0.5])
    with pytest.raises(SpecError, match="sum to 0"):
        ButcherTableau("emb", A=[[0, 0], [1, 0]], b=[0.5, 0.5], error_weights=[0.1, 0.0])
    # an RK4 with one wrong weight: the order-4 conditions catch it
    with pytest.raises(SpecError, match="order"):
        ButcherTableau("rk4bad", A=[[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
                       b=[1 / 6, 1 / 3, 1 / 3 + 1e-3, 1 / 6 - 1e-3], order=4)
    # derived order when not stated
    t = ButcherTableau("ralston", A=[[0, 0], [2 / 3, 0]], b=[1 / 4, 3 / 4])
    assert t.order == 2 and t.achieved_order == 2


# ---------------------------------------------------------------- regions
def _smallest_positive_root(coeffs_desc):
    r = np.roots(coeffs_desc)
    r = r[(np.abs(r.imag) < 1e-9) & (r.real > 1e-9)].real
    return r.min() if r.size else np.inf


@pytest.mark.parametrize("name,approx", [("euler", 2.0), ("rk2", 2.0), ("heun", 2.0),
                                         ("rk4", 2.785), ("merson", 3.548)])
def test_real_axis_stability_limit(name, approx):
    # closed form: smallest x > 0 with R(-x) = ±1
    p = np.array(CLOSED[name], dtype=float)
    p_neg = p * (-1.0) ** np.arange(p.size)  # R(-x) ascending in x
    cands = []
    for s in (1.0, -1.0):
        q = p_neg.copy()
        q[0] -= s
        cands.append(_smallest_positive_root(np.trim_zeros(q[::-1], "f")))
    x_star = min(c for c in cands if np.isfinite(c))
    assert x_star == pytest.approx(approx, abs=1e-3)
    assert boundary_along_ray(name, -1) == pytest.approx(x_star, rel=1e-10)


def test_imaginary_axis_stability():
    assert boundary_along_ray("euler", 1j) == 0.0
    assert boundary_along_ray("rk2", 1j) == 0.0
    assert boundary_along_ray("rk4", 1j) == pytest.approx(2 * math.sqrt(2), rel=1e-10)
    # Merson: |R(iy)|² - 1 = y⁶(y⁴ - 12)/(144²·...) → first zero at y = 2√3
    assert boundary_along_ray("merson", 1j) == pytest.approx(2 * math.sqrt(3), rel=1e-10)


def test_right_half_plane_coverage():
    z = 0.1 + 2.5j
    for name in ("rk4", "merson"):
        assert abs(np.polyval(CLOSED[name][::-1], z)) <= 1  # closed-form reference
        assert bool(method(name).stable(z))
        assert boundary_along_ray(name, z) == 0.0  # no segment near 0 is stable
        iv = intervals_along_ray(name, z)
        assert any(a <= abs(z) <= b for a, b in iv)
    for name in ("euler", "rk2"):
        assert abs(np.polyval(CLOSED[name][::-1], z)) > 1
        assert not bool(method(name).stable(z))
        assert intervals_along_ray(name, z) == []


def test_region_grids_and_normalisation():
    re = np.linspace(-3, 1, 41)
    im = np.linspace(-2, 2, 21)
    S = stability_region("euler", re, im)
    assert S.shape == (21, 41)
    RE, IM = np.meshgrid(re, im)
    np.testing.assert_array_equal(S, np.abs(1 + RE + 1j * IM) <= 1 + 1e-12)  # boundary points inside
    # equal-cost plane: RK4's real limit divided by N_f = 4 or by the paper's 5
    assert boundary_along_ray("rk4", -1, normalize="stages") == pytest.approx(2.785293563 / 4, rel=1e-8)
    assert boundary_along_ray("rk4", -1, normalize="paper") == pytest.approx(2.785293563 / 5, rel=1e-8)
    Sn = stability_region("rk4", re, im, normalize="stages")
    np.testing.assert_array_equal(Sn, stability_region("rk4", 4 * re, 4 * im))
    A = accuracy_region("euler", np.array([-0.3, -0.15, -0.05]), np.array([0.0]))
    assert A.tolist() == [[False, True, True]]


def test_accuracy_criteria_match_definitions():
    eu = method("euler")
    # real: |T_D/T - 1| <= 0.1 with T_D/T = x / -ln(1 - x); the boundary from brentq
    from scipy.optimize import brentq

    x_b = brentq(lambda x: x / -math.log(1 - x) - 0.9, 0.05, 0.5)
    assert boundary_along_ray("euler", -1, "accuracy") == pytest.approx(x_b, rel=1e-9)
    # a sign-alternating discrete solution is never accurate (R(-1.95) < 0)
    assert not bool(eu.accurate(-1.95))
    # complex: damping ratio distortion of Euler at z = -0.1 + 0.05j is 0.0125 > 0.01
    z = -0.1 + 0.05j
    w = np.log(1 + z)
    dz = abs(-w.real / abs(w) + z.real / abs(z))
    assert dz == pytest.approx(0.0125, abs=5e-4)
    assert not bool(eu.accurate(z)) and bool(eu.accurate(z, damping_tol=0.02))


def test_distorted_eigenvalue():
    eu = method("euler")
    w = eu.distorted(-2.0)
    assert abs(w.real) < 1e-14 and w.imag == pytest.approx(math.pi, rel=1e-14)
    assert abs(method("rk2").distorted(-2.0)) < 1e-14  # paper (16)-(17): λ_D = 0
    # continuity of the branch along the ray, against numpy's unwrap of arg R
    rk4 = method("rk4")
    for z in (-2.0 + 2.5j, -0.5 + 2.7j, -2.7 + 0.1j):
        t = np.linspace(0, 1, 20001)
        Rt = np.polyval(CLOSED["rk4"][::-1], t * z)
        arg = np.unwrap(np.angle(Rt))[-1]
        wz = rk4.distorted(z)
        assert wz.imag == pytest.approx(arg, abs=1e-9)
        assert wz.real == pytest.approx(math.log(abs(Rt[-1])), abs=1e-12)
    # tiny hλ: λ_D -> λ
    assert eu.distorted(-1e-9) == pytest.approx(math.log1p(-1e-9), rel=1e-12)


# ---------------------------------------------------------------- stepping
def _solve(name, h, t_end=1.0, y0=0.3):
    n = int(round(t_end / h))
    y, t = np.array(y0), 0.0
    for _ in range(n):
        y = explicit_step(name, lambda t, y: -y + np.sin(t), t, y, h)
        t += h
    exact = (y0 + 0.5) * math.exp(-t_end) + (math.sin(t_end) - math.cos(t_end)) / 2
    return abs(float(y) - exact)


def _solve_logistic(name, h, t_end=1.0, y0=0.2):
    n = int(round(t_end / h))
    y = np.array([y0, 1.0])  # second component: y' = 0 (vector state)
    for k in range(n):
        y = explicit_step(name, lambda t, y: np.array([y[0] * (1 - y[0]) + 0 * t, 0.0]), k * h, y, h)
    exact = 1 / (1 + (1 / y0 - 1) * math.exp(-t_end))
    return abs(float(y[0]) - exact)


@pytest.mark.parametrize("name,order", [("euler", 1), ("rk2", 2), ("heun", 2), ("rk4", 4),
                                        ("merson", 4)])
def test_empirical_order(name, order):
    hs = 0.1 / 2.0 ** np.arange(5)
    for solver in (_solve, _solve_logistic):
        err = [solver(name, h) for h in hs]
        slope = np.polyfit(np.log(hs), np.log(err), 1)[0]
        assert slope == pytest.approx(order, abs=0.15), (solver.__name__, err)


def test_paper_h_equals_two_tau():
    # τ x' + x = 0 with h = 2τ: Euler alternates ±x0 (15), RK2 stays at x0 (16)-(17)
    tau, x0 = 0.05, 1.7
    f = lambda t, x: -x / tau  # noqa: E731
    xe, xr = x0, x0
    seq_e, seq_r = [], []
    for _ in range(6):
        xe = explicit_step("euler", f, 0.0, xe, 2 * tau)
        xr = explicit_step("rk2", f, 0.0, xr, 2 * tau)
        seq_e.append(xe)
        seq_r.append(xr)
    np.testing.assert_allclose(seq_e, [x0 * (-1) ** (k + 1) for k in range(6)], rtol=1e-14)
    np.testing.assert_allclose(seq_r, [x0] * 6, rtol=1e-14)


def test_symbolic_step_and_merson_estimate():
    ca = pytest.importorskip("casadi")
    lam = np.array([[-2.0, 1.0], [0.5, -3.0]])

    def rhs(t, x):
        return ca.mtimes(ca.DM(lam), x) + ca.vertcat(ca.sin(t), 0) if isinstance(x, (ca.SX, ca.MX)) \
            else lam @ x + np.array([math.sin(t), 0.0])

    x = ca.SX.sym("x", 2)
    h = ca.SX.sym("h")
    t = ca.SX.sym("t")
    x0 = np.array([0.4, -1.1])
    for name in runge_kutta_names():
        sym = explicit_step(name, rhs, t, x, h)
        f = ca.Function("f", [t, x, h], [sym])
        num = explicit_step(name, rhs, 0.3, x0, 0.05)
        np.testing.assert_allclose(np.array(f(0.3, x0, 0.05)).ravel(), num, rtol=1e-14)
    # MX works too
    xm = ca.MX.sym("x", 2)
    fm = ca.Function("fm", [xm], [explicit_step("rk4", rhs, 0.3, xm, 0.05)])
    np.testing.assert_allclose(np.array(fm(x0)).ravel(), explicit_step("rk4", rhs, 0.3, x0, 0.05),
                               rtol=1e-14)
    # Merson's error estimate, written out here from the textbook stages
    res = explicit_step("merson", rhs, 0.3, x0, 0.05, return_stages=True)
    F1, F2, F3, F4, F5 = res.stages
    hh = 0.05
    np.testing.assert_allclose(F2, rhs(0.3 + hh / 3, x0 + hh * F1 / 3), rtol=1e-14)
    np.testing.assert_allclose(F3, rhs(0.3 + hh / 3, x0 + hh * (F1 + F2) / 6), rtol=1e-14)
    np.testing.assert_allclose(F4, rhs(0.3 + hh / 2, x0 + hh * (F1 + 3 * F3) / 8), rtol=1e-14)
    np.testing.assert_allclose(F5, rhs(0.3 + hh, x0 + hh * (F1 - 3 * F3 + 4 * F4) / 2), rtol=1e-14)
    np.testing.assert_allclose(res.x_next, x0 + hh * (F1 + 4 * F4 + F5) / 6, rtol=1e-14)
    np.testing.assert_allclose(res.error, hh / 30 * (2 * F1 - 9 * F3 + 8 * F4 - F5), rtol=1e-9, atol=1e-16)
    assert explicit_step("rk4", rhs, 0.3, x0, 0.05, return_stages=True).error is None


# ---------------------------------------------------------------- advice
def test_step_advice_paper_idle():
    # idle regime: root -17 limits; ρ = 17/0.9 ≈ 20 (other roots slower)
    eig = [-17.0, -0.9, -3.0 + 2.0j, -3.0 - 2.0j, 0.0]
    adv = step_advice(eig, method="euler")
    assert adv.limiting == -17.0
    assert adv.h_accurate == pytest.approx(0.1931 / 17, rel=1e-3)  # ≈ 0.2/17
    assert 0.01 <= adv.h_accurate <= 0.0125  # the paper quotes h = 0.01 s
    assert adv.check(0.01).ok
    assert adv.h_stable == pytest.approx(2 / 17, rel=1e-9) and adv.limiting_stable == -17.0
    assert any("zero" in n for n in adv.notes)
    assert len(adv.table) == 3  # pair once, zero ignored
    assert stiffness(eig) == pytest.approx(17 / 0.9)
    text = str(adv)
    assert "h_accurate" in text and "-17" in text and "sets h_accurate" in text


def test_step_advice_paper_max():
    pair = [-10.2 + 10.5j, -10.2 - 10.5j]
    adv = step_advice(pair + [-2.0], method="euler")
    assert adv.limiting == -10.2 + 10.5j
    # with the digest's ±0.01 damping criterion the pair allows h ≈ 0.0026 s ...
    assert adv.h_accurate == pytest.approx(0.00258, rel=0.02)
    # ... the paper's h = 0.005 s sits at a damping-ratio distortion of ≈ 0.02
    adv2 = step_advice(pair, method="euler", damping_tol=0.02)
    assert adv2.h_accurate == pytest.approx(0.005, rel=0.05)
    assert adv2.check(0.005).ok


def test_step_advice_unstable_and_normalised():
    adv = step_advice([0.1 + 2.5j, -17.0], method="rk4")
    assert adv.unstable == (0.1 + 2.5j,)
    assert adv.limiting_stable == -17.0  # the unstable root does not limit h_stable
    (lam, iv), = adv.unstable_covered
    assert lam == 0.1 + 2.5j and any(a <= 1.0 <= b for a, b in iv)
    assert adv.check(1.0).hidden_unstable == (0.1 + 2.5j,)
    assert "looks stable" in str(adv)
    assert step_advice([0.1 + 2.5j], method="euler").unstable_covered == ()
    n = step_advice([-17.0], method="rk4", normalize="stages")
    assert n.h_stable == pytest.approx(step_advice([-17.0], method="rk4").h_stable / 4, rel=1e-9)
    with pytest.raises(TypeError):
        step_advice([-1.0], methd="rk4")
    with pytest.raises(SpecError, match="finite"):
        step_advice([np.nan])
    with pytest.raises(SpecError, match="tol"):
        step_advice([-1.0], tol=-0.1)


def test_rounding_limit_and_table():
    rho = rounding_limit("euler")
    assert 1e4 <= rho <= 1e6  # paper: ρ* ≈ 1e4 … 1e5 for Euler in single precision
    assert rounding_limit("euler", 1j) == pytest.approx(0.02 / 1e-6, rel=0.01)
    assert rounding_limit("euler", precision="double") == pytest.approx(rho * 1e9, rel=1e-9)
    with pytest.raises(SpecError, match="precision"):
        rounding_limit("euler", precision="half")
    rows = methods_table()
    assert [(r["name"], r["order"], r["stages"], r["operations"], r["memory"]) for r in rows] == [
        ("euler", 1, 1, "2", "2n"), ("rk2", 2, 2, "5…6", "(2+3)n"),
        ("rk4", 4, 4, "15…30", "(3+7)n"), ("merson", 4, 5, "18…42", "(4+7)n")]


# ---------------------------------------------------------------- figures
def test_plot_regions_overlay(tmp_path):
    from matplotlib.figure import Figure
    import matplotlib.pyplot as plt
    from lpre_sym.plots import plot_regions, savefig_atomic

    eig = np.array([-17.0, -0.9])
    fig = plot_regions(["euler", "rk4"], kind="both", eigenvalues=eig, h=0.05, resolution=41)
    try:
        assert isinstance(fig, Figure) and len(fig.axes) == 2
        lines = [ln for ln in fig.axes[0].get_lines() if "h·λ" in ln.get_label()]
        assert len(lines) == 1
        np.testing.assert_allclose(lines[0].get_xdata(), 0.05 * eig)
        out = tmp_path / "regions.png"
        assert savefig_atomic(fig, out, dpi=40) == str(out)
        assert out.stat().st_size > 0
        with pytest.raises(FileExistsError):
            savefig_atomic(fig, out)
        savefig_atomic(fig, out, overwrite=True, dpi=40)
        assert sorted(os.listdir(tmp_path)) == ["regions.png"]  # no temporary left over
    finally:
        plt.close(fig)
    fig = plot_regions("merson", normalize="paper", eigenvalues=eig, h=[0.01, 0.1], resolution=31)
    try:
        labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
        assert sum("h·λ" in lb for lb in labels) == 2
    finally:
        plt.close(fig)
    with pytest.raises(SpecError, match="h"):
        plot_regions(eigenvalues=eig)


def test_tableau_is_frozen_data():
    import dataclasses

    m = method("rk4")
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.order = 3
    with pytest.raises(ValueError):
        m.A[1, 0] = 0.3  # read-only arrays
    copy = dataclasses.replace(m, name="rk4-copy")
    np.testing.assert_array_equal(copy.stability_polynomial, m.stability_polynomial)


def test_accuracy_region_rejects_a_discrete_mode_that_turns_the_wrong_way():
    # RK2 at hλ = -1.254+0.823j: |λ_D| and ζ_D match |λ| and ζ to 0.1 %, but R(hλ) turns clockwise, so the
    # discrete solution of the real oscillator with eigenvalues hλ, conj(hλ) is wrong; the reference is expm
    from scipy.linalg import expm

    for z, accurate in [(-1.254 + 0.823j, False), (-0.1 + 0.2j, True)]:
        A = np.array([[z.real, -z.imag], [z.imag, z.real]])
        M = np.eye(2) + A + A @ A / 2          # RK2's one-step map for x' = A x, h = 1
        E = expm(A)
        x = y = np.array([1.0, 0.0])
        err = 0.0
        for _ in range(int(np.ceil(2 * np.pi / z.imag))):   # one period
            x, y = M @ x, E @ y
            err = max(err, np.linalg.norm(x - y) / np.linalg.norm(y))
        assert (err < 0.1) == accurate, (z, err)
        assert bool(method("rk2").accurate(z)) == accurate

"""The holes a review by hand-made mutants found: each test here fails on the mutant it is named after.

References: closed forms (a cube root, Lambert-free crossover equations solved by brentq), numpy's
explicit inverse, the full-grid run itself (decimation must not change a stored value), and the measured
order of the local error estimate by halving the step.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import brentq

import lpre_sym as ls
from lpre_sym.analysis.margins import _grid
from lpre_sym.core.linalg import schur
from lpre_sym.core.newton import OK, newton


# -- "a Newton that accepts a stopped iteration" ---------------------------------------------------

def _scalar(r, dr):
    def evaluate(W, rows):
        return r(W), dr(W)[:, :, None]
    return evaluate


def test_newton_converges_to_rounding_and_never_calls_a_stopped_iteration_converged():
    # a root: 2^(1/3) to rounding, from far away
    ev = _scalar(lambda W: W ** 3 - 2.0, lambda W: 3.0 * W ** 2)
    res = newton(ev, np.array([[1.0], [7.0]]), tol=1e-10, max_iter=100)
    assert np.all(res.status == OK)
    np.testing.assert_allclose(res.W[:, 0], 2.0 ** (1 / 3), rtol=4e-16)
    # no root (x² + 1 has none; x² + 1e-6 neither): the iteration stops somewhere, and must say so
    for c in (1.0, 1e-6):
        ev2 = _scalar(lambda W, c=c: W ** 2 + c, lambda W: 2.0 * W)
        res2 = newton(ev2, np.array([[0.3], [-2.0], [5.0]]), tol=1e-10, max_iter=200)
        assert np.all(res2.status != OK) and np.all(res2.worst > 1e-8), (c, res2.status, res2.worst)
    # a loose tolerance is met, and reported as met, but not mistaken for the tight one
    loose = newton(ev, np.array([[1.0]]), tol=1e-3, max_iter=100, polish=False)
    assert loose.status[0] == OK and loose.worst[0] <= 1e-3


def test_steady_state_and_sweep_report_a_model_without_steady_state():
    m = ls.Model("noroot")
    c = m.parameter("c", 1.0)
    x = m.state("x", 0.5)
    m.ode(x, x ** 2 + c)
    with pytest.raises(ls.ConvergenceError):
        ls.steady_state(m)
    sw = ls.sweep(m, {"c": [1.0, 1e-6, -1.0]}, on_error="mask")
    assert sw.converged.tolist() == [False, False, True]
    assert sw.status[0] != OK and sw.status[1] != OK
    assert sw.steady[2, 0] == pytest.approx(-1.0, abs=1e-12) or sw.steady[2, 0] == pytest.approx(1.0, abs=1e-12)


# -- "a sweep margin that ignores real roots" -----------------------------------------------------------

def test_the_sweep_margin_counts_real_roots():
    # x1' = a x1 (a real root a), x2, x3 a damped oscillation at 10 Hz with decrement 0.5
    m = ls.Model("realroot")
    a = m.parameter("a", -1.0)
    x1, x2, x3 = m.state("x1"), m.state("x2"), m.state("x3")
    w, sig = 2 * np.pi * 10.0, 0.5 * 10.0
    m.ode(x1, a * x1)
    m.ode(x2, -sig * x2 + w * x3)
    m.ode(x3, -w * x2 - sig * x3)
    sw = ls.sweep(m, {"a": [-2.0, 3.0]}, f_max=50.0)
    assert sw.stable.tolist() == [True, False]
    # stable: the least-damped in-band mode is the oscillation (a decaying real root has δ = +inf) ...
    assert sw.margin[0] == pytest.approx(0.5, rel=1e-12)
    # ... unstable: the growing real root is the least damped (δ = −inf), not the oscillation
    assert sw.margin[1] == -np.inf
    assert sw.least_damped[1] == pytest.approx(3.0, rel=1e-12)


# -- "a dense Schur transpose caught by one model test only" ------------------------------------------

@pytest.mark.parametrize("nx, nz", [(3, 2), (2, 4), (1, 1)])
def test_schur_against_the_explicit_inverse_batched_single_and_sparse(nx, nz):
    rng = np.random.default_rng(nx * 10 + nz)
    P, Q = rng.normal(size=(5, nx, nx)), rng.normal(size=(5, nx, nz))
    R, S = rng.normal(size=(5, nz, nx)), rng.normal(size=(5, nz, nz)) + 3 * np.eye(nz)
    ref = P - Q @ np.linalg.inv(S) @ R
    X, ok = schur(P, Q, R, S)
    assert np.all(ok)
    np.testing.assert_allclose(X, ref, rtol=1e-12, atol=1e-12)
    X1, ok1 = schur(P[0], Q[0], R[0], S[0])
    assert ok1
    np.testing.assert_allclose(X1, ref[0], rtol=1e-12, atol=1e-12)
    Xs, oks = schur(sp.csc_matrix(P[0]), sp.csc_matrix(Q[0]), sp.csc_matrix(R[0]), sp.csc_matrix(S[0]))
    assert oks
    np.testing.assert_allclose(Xs, ref[0], rtol=1e-12, atol=1e-12)


# -- "t_out decimation without delays" -------------------------------------------------------------

def _oscillator():
    m = ls.Model("osc")
    x, v = m.state("x", 1.0), m.state("v", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, v)
    m.ode(v, -x - 0.1 * v + 0.2 * z)
    m.alg(z + 0.3 * z ** 3 - x, name="zeq")
    m.output("y", x + z)
    return m


@pytest.mark.parametrize("jit", [False, True])
def test_t_out_keeps_the_values_of_the_full_run_without_delays(jit, tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    full = ls.simulate(_oscillator(), 2.0, method="rk4", h=0.01, jit=jit)
    on = full.t[::17]
    dec = ls.simulate(_oscillator(), 2.0, method="rk4", h=0.01, t_out=on, jit=jit)
    for n in ("x", "v", "z", "y"):
        np.testing.assert_array_equal(dec[n], full[n][::17])       # stored, not recomputed
    off = np.linspace(0.003, 1.997, 23)
    dec2 = ls.simulate(_oscillator(), 2.0, method="rk4", h=0.01, t_out=off, jit=jit)
    for n in ("x", "v", "z", "y"):
        np.testing.assert_allclose(dec2[n], np.interp(off, full.t, full[n]), rtol=0, atol=1e-15)
    assert any("interpolated" in note for note in dec2.notes)


def test_t_out_status_is_the_worst_code_since_the_previous_output_time():
    m = _oscillator()
    kw = dict(method="rk4", h=0.01, newton_iters=2, newton_tol=1e-6, warn=False)   # some steps do not converge
    with pytest.warns(ls.LpreWarning, match="did not converge"):
        full = ls.simulate(m, 1.0, **kw)
    assert np.any(full.status == 1) and np.any(full.status == 0)
    t_out = full.t[::10]
    with pytest.warns(ls.LpreWarning, match="output interval"):
        dec = ls.simulate(m, 1.0, t_out=t_out, **kw)
    steps = full.status        # step k produced the point t[k + 1]
    for j, tj in enumerate(t_out):
        k_hi = int(round(tj / 0.01))
        k_lo = int(round(t_out[j - 1] / 0.01)) if j else 0
        want = steps[k_lo:k_hi].max() if k_hi > k_lo else 0.0
        assert dec.status[j] == want, (j, dec.status[j], want)


# -- "a margins grid rule never exercised" ----------------------------------------------------------

def test_the_margins_grid_resolves_the_longest_delays_phase():
    w_lo, w_hi, ppd, tau = 1e-3, 200.0, 50, 4.0
    w = _grid(w_lo, w_hi, ppd, tau)
    assert w[0] == pytest.approx(w_lo) and w[-1] == pytest.approx(w_hi) and np.all(np.diff(w) > 0)
    assert np.max(np.diff(w)) * tau <= np.pi / 8 * (1 + 1e-12)        # the rule: π/8 of phase per step at most
    ratio = w[1:] / w[:-1]
    assert np.max(ratio[w[:-1] < 0.05]) <= 10 ** (1 / ppd) * (1 + 1e-12)   # log spacing below it
    assert _grid(w_lo, w_hi, ppd, 0.0).size == int(np.ceil(np.log10(w_hi / w_lo) * ppd)) + 1


def test_margins_of_a_long_delay_loop_against_the_crossover_equations():
    # L(s) = 2 e^{-5 s}/(s + 1): |L| = 1 at ω_g = √3; the first phase crossover ω_p τ + atan ω_p = π
    m = ls.Model("longdelay")
    x = m.state("x")
    e = m.input("e")
    m.ode(x, -x + 2.0 * m.delay(e, 5.0, name="d"))
    m.output("y", x)
    mg = ls.margins(m, "e", "y")
    wg = math.sqrt(3.0)
    assert mg.gain_crossover == pytest.approx(wg / (2 * math.pi), rel=1e-9)
    # every phase crossover of the band: 5ω + atan ω = (2k + 1)π, where GM = √(1 + ω²)/2
    w_hi = 2 * math.pi * mg.band[1]
    wp = []
    for k in range(200):
        target = (2 * k + 1) * math.pi
        if target / 5.0 - math.pi / 10 > w_hi:
            break
        w = brentq(lambda w: 5.0 * w + math.atan(w) - target, 1e-9, target / 5.0 + 1.0, xtol=1e-15)
        if w <= w_hi:
            wp.append(w)
    np.testing.assert_allclose(mg.phase_crossovers, np.array(wp) / (2 * math.pi), rtol=1e-9)
    np.testing.assert_allclose(mg.gain_margins, np.sqrt(1 + np.array(wp) ** 2) / 2.0, rtol=1e-9)
    # the reported GM is the one closest to 1 (as python-control's margin)
    assert mg.gain_margin == mg.gain_margins[np.argmin(np.abs(np.log(mg.gain_margins)))]


# -- "an adaptive pair's error estimator whose order no test checks" ----------------------------------

def _estimate_orders(name, f):
    hs = 0.1 / 2.0 ** np.arange(6)
    E = [abs(float(ls.explicit_step(name, f, 0.3, np.array(1.0), h, return_stages=True).error)) for h in hs]
    return np.diff(np.log(E)) / np.diff(np.log(hs))


def test_the_embedded_error_estimates_have_their_orders():
    linear, nonlinear = (lambda t, x: -x), (lambda t, x: -x ** 2 + np.sin(t))
    # BS3(2): the embedded second-order solution, so the estimate is O(h³) on any smooth problem
    assert abs(_estimate_orders("bs32", linear)[-1] - 3) < 0.02
    assert abs(_estimate_orders("bs32", nonlinear)[-1] - 3) < 0.02
    # Kutta–Merson: O(h⁵) for linear problems (the rule its step control uses) but only O(h⁴) for
    # nonlinear ones, where it overestimates the error of the fourth-order solution
    assert abs(_estimate_orders("merson", linear)[-1] - 5) < 0.02
    assert abs(_estimate_orders("merson", nonlinear)[-1] - 4) < 0.05
    # the error of the advancing solution itself is O(h^(p+1))
    hs = 0.1 / 2.0 ** np.arange(5)
    for name, p in (("merson", 4), ("bs32", 3)):
        err = [abs(float(ls.explicit_step(name, linear, 0.0, np.array(1.0), h)) - math.exp(-h)) for h in hs]
        assert abs(np.diff(np.log(err))[-1] / np.diff(np.log(hs))[-1] - (p + 1)) < 0.05

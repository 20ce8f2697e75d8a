"""Graph-level replacement, steady state and linearisation against hand-derived references."""


import numpy as np
import pytest
import sympy as sp

import lpre_sym as ls
from lpre_sym.results.modes import MATCH_TOL
from lpre_sym.errors import ConvergenceError, DelayError, ModelError, UnstableApproximantWarning
from lpre_sym import delayed_linearization
from lpre_sym import approximate


def test_steady_state_closed_form():
    m = ls.Model("cubic")
    x = m.state("x", 0.3)
    u = m.input("u", 2.0)
    m.ode(x, u - x ** 3)
    op = ls.steady_state(m)
    assert op["x"] == pytest.approx(2 ** (1 / 3), rel=1e-14)
    assert ls.steady_state(m, inputs={"u": 8.0})["x"] == pytest.approx(2.0, rel=1e-14)


def test_steady_state_failure_names_equations():
    m = ls.Model("nosol")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 1.0)
    m.ode(x, x ** 2 + 1.0)      # no real root
    m.alg(z - x, name="zdef")
    with pytest.raises(ConvergenceError) as info:
        ls.steady_state(m, max_iter=30)
    msg = str(info.value)
    assert "ODE of x" in msg and "residual" in msg and "start values" in msg


def test_dae_linearisation_hand_reduced():
    # x1' = -x1 + z, x2' = x1 - 2 x2 + u, 0 = z - 3 x2 + z^3/10  (reduced by hand with sympy)
    m = ls.Model("dae")
    x1 = m.state("x1", 0.0)
    x2 = m.state("x2", 0.0)
    z = m.algebraic("z", 0.0)
    u = m.input("u", 0.5)
    m.ode(x1, -x1 + z)
    m.ode(x2, x1 - 2 * x2 + u)
    m.alg(z - 3 * x2 + z ** 3 / 10, name="zeq")
    m.output("y", z + x1)
    op = ls.steady_state(m)
    lin = ls.linearize(m, op)
    X1, X2, Z, U = sp.symbols("x1 x2 z u")
    g = Z - 3 * X2 + Z ** 3 / 10
    dz_dx2 = -sp.diff(g, X2) / sp.diff(g, Z)
    subs = {Z: op["z"], X2: op["x2"]}
    k = float(dz_dx2.subs(subs))
    A_ref = np.array([[-1.0, k], [1.0, -2.0]])
    np.testing.assert_allclose(lin.A, A_ref, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(lin.B, [[0.0], [1.0]], atol=1e-15)
    np.testing.assert_allclose(lin.C, [[1.0, k]], rtol=1e-13)
    np.testing.assert_allclose(lin.D, [[0.0]], atol=1e-15)
    assert lin.states == ["x1", "x2"] and lin.inputs == ["u"] and lin.outputs == ["y"]
    ev = lin.eigenvalues()
    np.testing.assert_allclose(np.sort_complex(ev), np.sort_complex(np.linalg.eigvals(A_ref)), rtol=1e-12)
    # conversions for users of peer libraries
    sys_sc = lin.to_scipy()
    np.testing.assert_allclose(sys_sc.A, lin.A)
    ct = lin.to_control()
    np.testing.assert_allclose(np.sort_complex(ct.poles()), np.sort_complex(ev), rtol=1e-12)


def test_linearize_refuses_delays():
    m = ls.Model("dl")
    x = m.state("x", 0.0)
    m.ode(x, -m.delay(x, 0.5, name="lag"))
    with pytest.raises(DelayError, match="'lag'|lag.*approximate"):
        ls.linearize(m)


def delayed_scalar(a=-1.0, b=-0.5, tau=0.3):
    m = ls.Model("scalar")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d") + u)
    m.output("y", x)
    return m


def test_approximate_graph_replacement_pade1_by_hand():
    a, b, tau = -1.0, -0.5, 0.3
    m = delayed_scalar(a, b, tau)
    mo = approximate(m, "pade:1")
    assert m.delays and not mo.delays          # the original is untouched
    assert mo.states == ["x", "d.x1"]
    lin = ls.linearize(mo)
    # characteristic polynomial by hand: (s - a)(1 + s tau/2) - b (1 - s tau/2)
    s = sp.symbols("s")
    poly = sp.Poly(sp.expand((s - a) * (1 + s * tau / 2) - b * (1 - s * tau / 2)), s)
    ref = np.roots([float(c) for c in poly.all_coeffs()])
    np.testing.assert_allclose(np.sort_complex(lin.eigenvalues()), np.sort_complex(ref), rtol=1e-12)
    assert mo.meta["approximation"] == {"d": "pade:1"}


def test_approximate_per_delay_dict_and_errors():
    m = ls.Model("two")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.0)
    u = m.input("u", 0.3)
    d1 = m.delay(x, 0.01, name="d1")
    d2 = m.delay(z, 0.02, name="d2")          # delay of an algebraic variable
    d3 = m.delay(u + d1, 0.005, name="d3")     # delay of an input and of another delay
    m.ode(x, -x + 0.5 * d2 + d3)
    m.alg(z - 0.3 * x, name="zdef")
    mo = approximate(m, {"d1": "pade:2", "*": "chain:2*pade:1"})
    assert [n for n in mo.states if n.startswith("d")] == ["d1.x1", "d1.x2", "d2.x1", "d2.x2", "d3.x1", "d3.x2"]
    # the approximant states start consistent with a constant past: the start is a steady state
    op = ls.steady_state(m)
    opo = ls.steady_state(mo)
    assert opo["x"] == pytest.approx(op["x"], rel=1e-12)
    with pytest.raises(DelayError, match="'dd'"):
        approximate(m, {"dd": "pade:2", "*": "pade:1"})
    with pytest.raises(DelayError, match="'d2'"):
        approximate(m, {"d1": "pade:2", "d3": "pade:2"})
    with pytest.raises(ValueError, match="nosuch:2"):
        approximate(m, "nosuch:2")


def test_unstable_approximant_warns():
    m = delayed_scalar()
    with pytest.warns(UnstableApproximantWarning, match="'d'"):
        approximate(m, "taylor0:6")


def test_auto_scheme_picks_within_tolerance():
    m = delayed_scalar(tau=0.032)
    mo = approximate(m, "auto", f_max=50.0, phase_tol=10.0)
    spec = mo.meta["approximation"]["d"]
    from lpre_sym import approximant
    dA, dphi = approximant(spec).errors(2 * np.pi * 50.0 * 0.032)
    assert dphi <= 10.0


def test_exact_char_matrix_and_freqresp():
    a, b, tau = -1.0, -0.5, 0.3
    m = delayed_scalar(a, b, tau)
    dl = delayed_linearization(m)
    lam = np.array([0.3 + 2j, -1 + 0.5j])
    det = np.linalg.det(dl.char_matrix(lam))
    np.testing.assert_allclose(det, lam - a - b * np.exp(-lam * tau), rtol=1e-13)
    f = np.array([0.0, 0.5, 1.0])
    W = ls.freqresp(m, "u", "y", f)
    s = 2j * np.pi * f
    np.testing.assert_allclose(W, 1 / (s - a - b * np.exp(-s * tau)), rtol=1e-13)
    # approximated responses converge to the exact one
    err = [np.max(np.abs(ls.freqresp(m, "u", "y", f, delays=f"pade:{n}") - W)) for n in (1, 2, 3, 5)]
    assert err[0] > err[1] > err[2] > err[3] and err[3] < 1e-6, err
    with pytest.raises(ModelError, match="'v'"):
        ls.freqresp(m, "v", "y", f)


def test_modes_definition():
    f, delta = 12.0, 1.7
    lam = -delta * f + 2j * np.pi * f
    ms = ls.modes([lam, lam.conjugate(), -5.0, 2.0 + 2j * np.pi * 60], f_max=50)
    osc = [mo for mo in ms if mo.freq > 0]
    assert len(osc) == 1 and osc[0].freq == pytest.approx(f) and osc[0].decrement == pytest.approx(delta)
    real = [mo for mo in ms if mo.freq == 0]
    assert real[0].decrement == np.inf
    assert ls.modes([lam, -5.0], 50, oscillatory=True)[0].freq == pytest.approx(f)


# -- modes checked against exact roots ---------------------------------------------------

def _lam(f, delta):
    return -delta * f + 2j * np.pi * f


def test_modes_match_exact_roots_one_to_one():
    exact = np.array([_lam(8.0, 1.5), _lam(21.0, 0.4), _lam(33.0, 3.0), -12.0, _lam(60.0, 1.0)])
    exact = np.concatenate([exact, exact.conj()])
    good = _lam(8.0 * 1.002, 1.5 - 0.01)          # 0.2 % in f
    near21 = _lam(21.0 * 0.99, 0.43)              # the nearest to 21 Hz ...
    rival21 = _lam(21.0 * 1.06, 0.8)              # ... and a second, farther one: one-to-one leaves it unmatched
    spurious = _lam(14.0, 9.0)                    # 14 Hz: no exact root within 10 %
    far = _lam(2.1, 404.0)                        # pade:1's heavily damped mode: far from everything
    eigs = np.array([good, near21, rival21, spurious, far, -12.3])
    eigs = np.concatenate([eigs, eigs[:5].conj()])
    ms = ls.modes(eigs, 50.0, exact=exact, re_min=-1000.0)   # (the far mode inside the judged region)
    by_f = {round(mo.freq, 1): mo for mo in ms}
    assert by_f[8.0].match == pytest.approx(exact[0]) and not by_f[8.0].artefact
    assert by_f[8.0].freq_error == pytest.approx(0.002, rel=1e-9)
    assert by_f[8.0].decrement_error == pytest.approx(-0.01, rel=1e-9)
    assert by_f[20.8].match == pytest.approx(exact[1])
    assert by_f[22.3].match is None and by_f[22.3].artefact
    assert by_f[14.0].artefact and by_f[2.1].artefact
    assert by_f[0.0].match == pytest.approx(-12.0) and by_f[0.0].decrement == np.inf
    # the exact 33 Hz mode is not reproduced; 60 Hz is above f_max and not reported
    assert [round(mo.freq, 3) for mo in ms.missed] == [33.0]
    # the rival is within the distance, but the root is taken by the nearer mode
    assert abs(rival21 - exact[1]) / abs(exact[1]) < MATCH_TOL
    # the distance is relative in λ, |λ − μ| ≤ match_tol·|μ|: the 14 Hz mode reaches the free 33 Hz root
    mu = _lam(10.0, 1.0)
    lam = mu + 0.15 * abs(mu)
    assert ls.modes([lam], 50.0, exact=[mu])[0].artefact
    assert ls.modes([lam], 50.0, exact=[mu], match_tol=0.151)[0].match == mu
    table = str(ms)
    assert "ARTEFACT" in table and "reproduced" in table and "33.000 Hz" in table


def test_modes_outside_the_exact_window_are_not_judged():
    exact = [_lam(10.0, 1.0)]
    ms = ls.modes([_lam(10.0, 1.0) * 1.001, _lam(5.0, 120.0)], 50.0, exact=exact, re_min=-500.0)
    assert ms[0].artefact is None and ms[0].match is None        # Re = -600 < re_min: unchecked
    assert ms[1].artefact is False
    with pytest.raises(ls.SpecError, match="match_tol"):
        ls.modes(exact, 50.0, exact=exact, match_tol=0.0)


@pytest.mark.parametrize("k", [2, 3, 4, 6, 8])
def test_split_defective_eigenvalue_is_one_real_mode(k):
    """A Jordan block in random orthogonal coordinates: LAPACK returns k eigenvalues spread by ~ε^(1/k)."""
    rng = np.random.default_rng(k)
    J = -4000.0 * np.eye(k) + np.diag(np.full(k - 1, 8000.0), -1)
    Q, _ = np.linalg.qr(rng.standard_normal((k, k)))
    ev = np.linalg.eigvals(Q @ J @ Q.T)
    pair = _lam(3.0, 0.5)
    eigs = np.concatenate([ev, [pair, pair.conjugate(), -7.0]])
    ms = ls.modes(eigs, 50.0)
    assert [mo.freq for mo in ms if mo.freq > 0] == [pytest.approx(3.0)]
    (big,) = [mo for mo in ms if mo.multiplicity > 1]
    assert big.multiplicity == k and big.freq == 0.0 and big.eigenvalue == pytest.approx(-4000.0, rel=1e-3)
    assert ls.modes(eigs, 50.0, oscillatory=True)[0].freq == pytest.approx(3.0)


def test_a_genuine_lightly_split_pair_stays_oscillatory():
    """The same size of imaginary part as a split 4-fold root, but a single isolated pair: a real mode of it."""
    lam = -4000.0 + 0.78j
    ms = ls.modes([lam, lam.conjugate(), -10.0], 1.0, oscillatory=True)
    assert len(ms) == 1 and ms[0].freq == pytest.approx(0.78 / (2 * np.pi)) and ms[0].multiplicity == 1


@pytest.mark.parametrize("g", [1e-12, 1e-10])
def test_chain_pade1_repeated_poles_are_not_oscillatory(g):
    """x' = -10x + u + g·x(t-τ), w' = -3w + x(t-τ): the 4 poles -8/τ of chain:4*pade:1 barely couple.

    LAPACK returns them as two complex pairs (f ≈ 0.1 Hz, δ ≈ 3e4 for g = 1e-12, the artefact of the
    issue); they are one real root of multiplicity 4.
    """
    m = ls.Model("weak")
    x = m.state("x", 0.1)
    u = m.input("u", 1.0)
    d = m.delay(x, 0.002, name="d")
    m.ode(x, -10 * x + u + g * d)
    w = m.state("w", 0.0)
    m.ode(w, -3 * w + d)
    m.output("y", w)
    lin = ls.linearize(approximate(m, "chain:4*pade:1"))
    ev = lin.eigenvalues()
    near = ev[np.abs(ev + 4000.0) < 50.0]
    assert near.size == 4 and np.max(np.abs(near.imag)) > 0.1      # what LAPACK gives
    ms = ls.modes(lin, 50.0)
    assert all(mo.freq == 0 for mo in ms)
    (quad,) = [mo for mo in ms if mo.multiplicity == 4]
    assert quad.eigenvalue.real == pytest.approx(-4000.0, rel=1e-6)
    assert ls.modes(lin, 50.0, oscillatory=True) == []


def _two_by_two(tau=None):
    """x1' = −a x1 + u1 (u1 delayed by tau if given), x2' = c x1 − b x2 + u2; y1 = x1, y2 = x2 + d u1."""
    a, b, c, d = 2.0, 5.0, 3.0, 0.5
    m = ls.Model("mimo")
    x1, x2 = m.state("x1"), m.state("x2")
    u1, u2 = m.input("u1"), m.input("u2")
    m.ode(x1, -a * x1 + (m.delay(u1, tau, name="d1") if tau else u1))
    m.ode(x2, c * x1 - b * x2 + u2)
    m.output("y1", x1)
    m.output("y2", x2 + d * u1)
    f = np.array([0.0, 0.3, 1.0, 7.0])
    s = 2j * np.pi * f
    e = np.exp(-s * tau) if tau else np.ones_like(s)
    W = np.array([[e / (s + a), 0 * s], [c * e / ((s + a) * (s + b)) + d, 1 / (s + b)]])  # by hand
    return m, f, W


def test_mimo_freqresp_is_the_hand_computed_matrix():
    m, f, W_ref = _two_by_two()
    lin = ls.linearize(m)
    W = lin.freqresp(f, ["u1", "u2"], ["y1", "y2"])
    assert W.shape == (2, 2, f.size)
    np.testing.assert_allclose(W, W_ref, rtol=1e-13, atol=1e-15)
    W2 = ls.freqresp(m, ["u1", "u2"], ["y1", "y2"], f)
    np.testing.assert_allclose(W2, W_ref, rtol=1e-13, atol=1e-15)
    for i, u in enumerate(["u1", "u2"]):  # SISO is a slice
        for o, y in enumerate(["y1", "y2"]):
            np.testing.assert_allclose(ls.freqresp(m, u, y, f), W2[o, i], rtol=0, atol=0)
            np.testing.assert_allclose(lin.freqresp(f, u, y), W[o, i], rtol=0, atol=0)
    # the response protocol: the full matrix at any s, batched, (…, ny, nu)
    s = np.array([[1.0 + 2j, -0.5j]])
    R = lin.response(s)
    assert R.shape == (1, 2, 2, 2)
    np.testing.assert_allclose(R[0, 0, 1, 0], 3 / ((s[0, 0] + 2) * (s[0, 0] + 5)) + 0.5, rtol=1e-13)
    # states as outputs
    np.testing.assert_allclose(lin.freqresp(f, "u2", "x2"), 1 / (2j * np.pi * f + 5.0), rtol=1e-13)


def test_mimo_freqresp_of_the_exact_delay_system():
    m, f, W_ref = _two_by_two(tau=0.05)
    W = ls.freqresp(m, ["u1", "u2"], ["y1", "y2"], f)
    np.testing.assert_allclose(W, W_ref, rtol=1e-13, atol=1e-15)
    dl = ls.delayed_linearization(m)
    np.testing.assert_allclose(dl.response(2j * np.pi * f)[:, 1, 0], W_ref[1, 0], rtol=1e-13)
    np.testing.assert_allclose(dl.transfer(2j * np.pi * f, "u1", "y2"), W_ref[1, 0], rtol=1e-13)
    with pytest.raises(ModelError, match="did you mean 'y1'"):
        ls.freqresp(m, ["u1"], ["y1", "yy1"], f)

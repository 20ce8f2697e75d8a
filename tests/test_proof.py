"""stability(..., proof=True): the verdict proved in ball arithmetic, against references not from lpre_sym —
Lambert W roots placed within 1e-6 of the axis on either side (the proved verdict flips exactly there), a
root exactly on the axis (never claimed proved), brute-force argument-principle counts written here, and the
bundled models."""

import math
import sys

import numpy as np
import pytest
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym.errors import MissingDependencyError, SpecError
from tests.shared import winding_count as brute_count

pytest.importorskip("flint")


def scalar(a, b, tau=1.0):
    m = ls.Model("lw")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d"))
    return m


def placed(sigma, omega=1.5):
    """(a, b) of x' = a x + b x(t − 1) whose characteristic equation λ = a + b e^{−λ} has the root σ ± iω:
    Im[(λ − a)e^{λ}] = 0 gives a = σ + ω cot ω, then b = −e^{σ} ω / sin ω."""
    return sigma + omega / math.tan(omega), -math.exp(sigma) * omega / math.sin(omega)


def lambert_roots(a, b, kmax=30):
    """The roots λ = a + W_k(b e^{−a}) (τ = 1), every branch |k| ≤ kmax."""
    return np.array([a + lambertw(b * math.exp(-a), k) for k in range(-kmax, kmax + 1)], dtype=complex)


@pytest.mark.parametrize("sigma", [1e-7, -1e-7, 1e-9, -1e-9, 7e-13, -7e-13])
def test_lambert_root_near_the_axis_flips_the_proved_verdict(sigma):
    a, b = placed(sigma)
    ref = lambert_roots(a, b)
    top = ref[np.argmax(ref.real)]
    assert abs(abs(top.imag) - 1.5) < 1e-9 and abs(top.real - sigma) < 1e-3 * abs(sigma)   # the rightmost root
    cert = ls.stability(scalar(a, b), proof=True)
    assert cert.proved, cert.details["proof"]["reason"]
    assert cert.stable == (sigma < 0)
    text = str(cert)
    assert "proved in ball arithmetic" in text and "bound" in text and "count" in text
    if sigma > 0:
        right = ref[ref.real > 0]
        assert cert.count == right.size == 2
        squares = cert.details["proof"]["roots"]
        for r in right:
            zr = r if r.imag >= 0 else r.conjugate()
            assert any(abs((zr - z).real) <= h and abs((zr - z).imag) <= h for z, h, _ in squares)
            assert all(z.real - h > 0 for z, h, _ in squares)          # strictly right of the axis
        assert "every root in a square" in text
    if sigma == -7e-13:
        # the floating-point certificate's ε rule calls it "not stable"; the proof replaces it
        assert not ls.stability(scalar(a, b)).stable
        assert "strictly left" in text


def test_root_exactly_on_the_axis_is_never_claimed_proved():
    # x' = −x + x(t − 1): λ = 0 is a root (−1 + e⁰ = 0)
    cert = ls.stability(scalar(-1.0, 1.0), proof=True)
    assert not cert.proved and not cert.stable
    assert "not proved in ball arithmetic" in str(cert) and "could not be enclosed" in cert.details["proof"]["reason"]


@pytest.mark.parametrize("seed", range(6))
def test_proved_verdict_agrees_with_brute_force(seed):
    rng = np.random.default_rng(seed)
    a, b1, b2 = rng.uniform(-3, 1), rng.uniform(-2, 2), rng.uniform(-1.5, 1.5)
    t1, t2 = rng.uniform(0.2, 1.5), rng.uniform(0.2, 1.5)
    m = ls.Model("two")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b1 * m.delay(x, t1, name="d1") + b2 * m.delay(x, t2, name="d2"))
    q = lambda z: z - a - b1 * np.exp(-z * t1) - b2 * np.exp(-z * t2)
    R = abs(a) + abs(b1) + abs(b2)                       # every root with Re ≥ 0 has |λ| ≤ R
    ref = brute_count(q, 0.0, R + 0.5, R + 0.5)
    flt = ls.stability(m)
    cert = ls.stability(m, proof=True)
    if cert.proved:
        assert cert.count == ref and cert.stable == (ref == 0)
    assert cert.stable == flt.stable or not cert.proved
    assert cert.proved                                     # these are generic: every one is proved


@pytest.mark.parametrize("name", ["lpre_engine", "pressure_fed", "gte_turbofan", "selector"])
def test_bundled_models_are_proved_stable(name):
    m = ls.load_model(name)
    cert = ls.stability(m, proof=True)
    assert cert.proved and cert.stable, cert.details["proof"]["reason"]
    assert cert.details["proof"]["segments"] > 0
    assert cert.stable == ls.stability(m).stable


def test_neutral_loop_below_one_is_proved():
    # x' = −3x + z, z = x + 0.5 z(t − 0.1): ρ(|Ed|) = 0.5 < 1; every root with Re ≥ 0 has
    # |λ + 3| ≤ 1/(1 − 0.5) = 2, so a box of half-width 3 holds them
    m = ls.Model("neutral")
    x, z = m.state("x", 0.0), m.algebraic("z", 0.0)
    m.ode(x, -3.0 * x + z)
    m.alg(z - (x + 0.5 * m.delay(z, 0.1, name="dz")), name="zdef")
    q = lambda lam: (lam + 3.0) * (1.0 - 0.5 * np.exp(-lam * 0.1)) - 1.0
    assert brute_count(q, 0.0, 3.0, 3.0) == 0
    cert = ls.stability(m, proof=True)
    assert cert.proved and cert.stable and cert.kind == "neutral"


def test_proof_with_a_margin():
    # x' = −x − 0.5 x(t − 1): rightmost roots from Lambert W; margin just below and above −Re
    a, b = -1.0, -0.5
    top = max(lambert_roots(a, b), key=lambda z: z.real).real
    assert ls.stability(scalar(a, b), margin=-top - 1e-3, proof=True).stable
    cert = ls.stability(scalar(a, b), margin=-top + 1e-3, proof=True)
    assert cert.proved and not cert.stable


def test_proof_argument_and_missing_flint(monkeypatch):
    with pytest.raises(SpecError) as info:
        ls.stability(scalar(-1.0, -0.5), proof="yes")
    assert "`proof`" in str(info.value)
    monkeypatch.setitem(sys.modules, "flint", None)
    with pytest.raises(MissingDependencyError) as info:
        ls.stability(scalar(-1.0, -0.5), proof=True)
    assert "lpre_sym[proof]" in str(info.value)
    assert not ls.stability(scalar(-1.0, -0.5)).proved                 # proof=False: as before


def two_delay_loop(k, c1, c2, t2=0.2):
    """x' = −2x + z, z = k x + c1 z(t − 0.1) + c2 z(t − t2)."""
    m = ls.Model("loop2")
    x, z = m.state("x", 0.0), m.algebraic("z", 0.0)
    m.ode(x, -2.0 * x + z)
    m.alg(z - (k * x + c1 * m.delay(z, 0.1, name="d1") + c2 * m.delay(z, t2, name="d2")), name="zdef")
    q = lambda lam: (lam + 2.0) * (1.0 - c1 * np.exp(-0.1 * lam) - c2 * np.exp(-t2 * lam)) - k
    return m, q


@pytest.mark.parametrize("k", [0.3, 0.7])
def test_commensurate_neutral_loop_is_proved(k):
    # ρ(|Ed|) = 1.7 ≥ 1; the loop polynomial 1 − 1.2w + 0.5w² has |w| = √2 > 1. Every root with Re ≥ 0 has
    # |λ + 2| ≤ k / min_{|w|≤1}|p(w)| ≤ k / (0.5 (√2 − 1)²): the reference box
    m, q = two_delay_loop(k, 1.2, -0.5)
    R = k / (0.5 * (math.sqrt(2.0) - 1.0) ** 2)
    ref = brute_count(q, 0.0, R, R + 2.0)
    cert = ls.stability(m, proof=True)
    assert cert.proved, cert.details["proof"]["reason"]
    assert cert.count == ref and cert.stable == (ref == 0)
    assert "loop free of zeros" in str(cert)


def test_neutral_loop_with_inexact_commensurate_delays_is_not_proved():
    # 0.3 is not 3 × 0.1 in binary floating point: the polynomial in e^(−0.1λ) is not the exact loop
    assert 3 * 0.1 != 0.3
    m, q = two_delay_loop(0.3, 1.2, -0.3, t2=0.3)
    flt = ls.stability(m)
    cert = ls.stability(m, proof=True)
    assert not cert.proved and cert.stable == flt.stable
    assert "exactly" in cert.details["proof"]["reason"]


def test_a_count_that_disagrees_with_the_roots_is_not_proved():
    # x' = 0.2x − 2x(t − 1) has one unstable pair (Lambert W); handed no roots, the proof must refuse
    from lpre_sym.analysis import proof
    a, b = 0.2, -2.0
    right = lambert_roots(a, b)
    right = right[right.real > 0]
    assert right.size == 2
    dl = ls.delayed_linearization(scalar(a, b))
    res = proof.prove(dl, 0.0, 0.0, None, np.zeros(0, complex), 200_000)
    assert not res["proved"] and res["count"] == 2 and "differs" in res["reason"]
    res = proof.prove(dl, 0.0, 0.0, None, right, 200_000)
    assert res["proved"] and res["count"] == 2

"""Counts independent of the units (issue 27, item 3): the characteristic matrix is counted in equilibrated
variables (:func:`lpre_sym.analysis.equilibrate.equilibrated`), so a change of units of a model's variables
cannot change whether a verdict is given, nor the verdict, the count or the roots.

References not from our code: the characteristic quasi-polynomials written out by hand and their roots
polished with mpmath, winding numbers counted by brute-force sampling of those functions (numpy), Lambert W
(scipy.special.lambertw), and determinants of hand-assembled matrices.
"""

import mpmath
import numpy as np
import pytest
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym.analysis.equilibrate import Scaling, equilibrated
from lpre_sym.errors import ModelError
from tests.shared import winding_count as winding

T1, T2 = 0.1, 0.05


def coupled(a, g1=1.5, c=0.75):
    """x1' = −x1 + a·(g1·x2(t − τ1) + c·x2),  x2' = −2 x2 − x1(t − τ2)/a.

    ``a`` is the unit of x2 (the same system with x2 measured in a unit a times smaller): the couplings
    are a and 1/a, and
    the characteristic quasi-polynomial (λ + 1)(λ + 2) + g1 e^{−λ(τ1 + τ2)} + c e^{−λτ2} does not depend on a.
    """
    m = ls.Model("coupled")
    x1 = m.state("x1", 0.0)
    x2 = m.state("x2", 0.0)
    m.ode(x1, -x1 + a * (g1 * m.delay(x2, T1, name="d1") + c * x2))
    m.ode(x2, -2.0 * x2 - m.delay(x1, T2, name="d2") / a)
    return m


def q_coupled(g1, c):
    return lambda z: (z + 1) * (z + 2) + g1 * mpmath.exp(-z * (T1 + T2)) + c * mpmath.exp(-z * T2)


def polished(f, roots, digits=30):
    """Each root polished by mpmath's Newton on f (an independent solve): the polished values."""
    out = []
    with mpmath.workdps(digits):
        for r in roots:
            out.append(complex(mpmath.findroot(f, mpmath.mpc(r.real, r.imag), tol=mpmath.mpf(10) ** -25)))
    return np.array(out)


# -- the badly scaled system, in two unit choices ------------------------------------------

@pytest.mark.parametrize("g1, c, n_unstable", [(1.5, 0.75, 0), (30.0, 0.75, 2), (-3.0, 0.75, 1)])
def test_a_badly_scaled_system_gives_the_same_certificate_in_every_unit_choice(g1, c, n_unstable):
    """Couplings 1e6 / 1e-6 (the issue: 'the count could not be resolved on the right edge'), against the
    same system in units where they are 1 and 1, and the reverse 1e-6 / 1e6."""
    certs = {a: ls.stability(coupled(a, g1, c)) for a in (1e6, 1.0, 1e-6)}
    q = q_coupled(g1, c)
    qn = lambda z: (z + 1) * (z + 2) + g1 * np.exp(-z * (T1 + T2)) + c * np.exp(-z * T2)  # noqa: E731
    # |q| ≥ |λ|² − |g1| − c on Re λ ≥ 0: every root there has |λ|² ≤ 30.75, inside the box [-1e-9, 7] × [-7, 7]
    n_ref = winding(qn, -1e-9, 7.0, 7.0)
    first = certs[1e6]
    assert first.stable == (n_ref == 0)
    assert first.count == n_ref and first.roots.size == n_ref
    assert n_ref == n_unstable      # the cases: stable, an unstable pair, an unstable real root
    for a, cert in certs.items():
        assert cert.stable == first.stable and cert.count == first.count and cert.kind == first.kind, a
        assert cert.details["validated"], a
        np.testing.assert_allclose(cert.roots, first.roots, rtol=0, atol=1e-10)
    if n_ref:
        np.testing.assert_allclose(first.roots, polished(q, first.roots), rtol=0, atol=1e-10)


def test_the_exact_spectrum_of_the_badly_scaled_system_is_unit_free():
    f_max, re_min = 20.0, -100.0
    spectra = {a: ls.exact_spectrum(coupled(a), f_max=f_max, re_min=re_min) for a in (1e6, 1.0, 1e-6)}
    q = q_coupled(1.5, 0.75)
    qn = lambda z: (z + 1) * (z + 2) + 1.5 * np.exp(-z * (T1 + T2)) + 0.75 * np.exp(-z * T2)  # noqa: E731
    ref = polished(q, spectra[1.0])
    np.testing.assert_allclose(spectra[1.0], ref, rtol=0, atol=1e-10)
    # no root missing: the upper half of the window (real roots once, pairs once) against a brute-force count
    w = 2 * np.pi * f_max
    n_sym = winding(qn, re_min, 5.0, w)
    assert n_sym == sum(2 if z.imag > 0 else 1 for z in ref) >= 5
    for a, lam in spectra.items():
        assert lam.size == ref.size, a
        np.testing.assert_allclose(lam, ref, rtol=0, atol=1e-10 * max(1.0, np.max(np.abs(ref))))


def dae(k, sigma, tau=0.1):
    """x' = −x + z(t − τ)/σ, 0 = z − σ k x: the algebraic variable in units σ; λ = −1 + k e^{−λτ}."""
    m = ls.Model("dae")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -x + m.delay(z, tau, name="dz") / sigma)
    m.alg(z - sigma * k * x, name="zdef")
    return m


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_a_dae_with_a_delayed_algebraic_variable_in_three_units_against_lambert_w(k):
    tau = 0.1
    lam = -1.0 + lambertw(k * tau * np.exp(tau), np.arange(-40, 41)) / tau
    ref_unstable = lam[lam.real >= 0]
    band = lam[(lam.imag >= 0) & (lam.imag <= 2 * np.pi * 30) & (lam.real >= -300)]
    band = band[np.lexsort((band.real, band.imag))]
    for sigma in (1e7, 1.0, 1e-7):
        cert = ls.stability(dae(k, sigma))
        assert cert.stable == (ref_unstable.size == 0) and cert.count == ref_unstable.size, sigma
        np.testing.assert_allclose(np.sort_complex(cert.roots), np.sort_complex(ref_unstable), atol=1e-10)
        got = ls.exact_spectrum(dae(k, sigma), f_max=30.0, re_min=-300.0)
        assert got.size == band.size >= 3, sigma
        np.testing.assert_allclose(got, band, rtol=0, atol=1e-10 * np.max(np.abs(band)))


# -- the transformation itself ----------------------------------------------------------------------

def random_model(rng, nx, nd, with_alg):
    """A random well-scaled retarded model (coefficients of order one) with an input and an output."""
    m = ls.Model("rnd")
    xs = [m.state(f"x{i}", 0.0) for i in range(nx)]
    u = m.input("u", 0.0)
    z = m.algebraic("z", 0.0) if with_alg else None
    ds = [m.delay(xs[rng.integers(nx)] if (z is None or k % 2) else z, float(rng.uniform(0.02, 0.3)),
                  name=f"d{k}") for k in range(nd)]
    for i in range(nx):
        rhs = -float(rng.uniform(1.0, 3.0)) * xs[i] + float(rng.normal()) * u
        rhs = rhs + sum(float(rng.normal()) * xs[j] for j in range(nx) if j != i)
        rhs = rhs + sum(float(rng.normal()) * d for d in ds)
        if z is not None:
            rhs = rhs + float(rng.normal()) * z
        m.ode(xs[i], rhs)
    if z is not None:
        m.alg(float(rng.uniform(1.0, 2.0)) * z - sum(float(rng.normal()) * x for x in xs) - 0.3 * u, name="zdef")
    m.output("y", sum(xs) + (z if z is not None else 0) + 0.5 * ds[0])
    return m


@pytest.mark.parametrize("seed", range(6))
def test_equilibration_of_a_well_scaled_system_changes_nothing(seed):
    rng = np.random.default_rng(seed)
    nx, nd, with_alg = int(rng.integers(1, 4)), int(rng.integers(1, 3)), bool(seed % 2)
    m = random_model(rng, nx, nd, with_alg)
    dl = ls.delayed_linearization(m)
    eq = equilibrated(dl)
    assert isinstance(eq, ls.DelayedLinearization) and isinstance(eq.scaling, Scaling)
    assert eq.system is dl.system and eq.op is dl.op and np.array_equal(eq.taus, dl.taus)
    # det M changes by a constant factor (a similarity on the states and delays, rows of the algebraic part)
    pts = rng.normal(size=6) * 5 + 1j * rng.normal(size=6) * 20
    ratio = np.linalg.det(eq.char_matrix(pts)) / np.linalg.det(dl.char_matrix(pts))
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-10)
    # the outputs' responses are those of the original
    np.testing.assert_allclose(eq.response(pts), dl.response(pts), rtol=1e-10, atol=1e-12)
    # the verdict and the roots against the unscaled characteristic matrix, counted by brute force
    def det_raw(z):
        return np.linalg.det(dl.char_matrix(z))
    f_max, re_min = 8.0, -40.0
    lam = ls.exact_spectrum(m, f_max=f_max, re_min=re_min)
    n_box = winding(det_raw, re_min, 40.0, 2 * np.pi * f_max, n=20000)
    assert n_box == sum(2 if z.imag > 0 else 1 for z in lam)
    for z in lam:   # a root of the original matrix: its smallest singular value vanishes
        sv = np.linalg.svd(dl.char_matrix(z), compute_uv=False)
        assert sv[-1] <= 1e-10 * sv[0]
    cert = ls.stability(m)
    assert cert.count == winding(det_raw, -1e-9, 40.0, 40.0, n=20000)


@pytest.mark.parametrize("a, b", [(2.0 ** 20, 2.0 ** -18), (1e6, 1e-6), (1e6, 1.0)])
def test_two_unit_choices_give_the_same_scaled_blocks(a, b):
    """The balanced form does not depend on the units it starts from: the equilibrated blocks of two unit
    choices agree within the rounding of the scales to powers of two (a factor in [1/2, 2] per variable from
    the exact balance, so [1/4, 4] between two choices; exactly for a change by 2^k)."""
    ea, eb = (equilibrated(ls.delayed_linearization(coupled(v))) for v in (a, b))
    for k in ("fx", "fd", "ex", "ed"):
        A, B = np.abs(ea.blocks[k]), np.abs(eb.blocks[k])
        assert np.array_equal(A == 0, B == 0)
        nz = A > 0
        ratio = A[nz] / B[nz]
        assert np.all((ratio >= 0.25) & (ratio <= 4.0)), (k, ratio)
        if a == 2.0 ** 20:
            np.testing.assert_array_equal(ea.blocks[k], eb.blocks[k])
    big = max(float(np.max(np.abs(ea.blocks[k]))) for k in ("fx", "fd", "ex", "ed"))
    assert big <= 4.0 and not ea.scaling.identity


def test_equilibrated_refuses_what_is_not_a_linearisation():
    assert ls.equilibrated is equilibrated
    with pytest.raises(ModelError, match="DelayedLinearization"):
        equilibrated(coupled(1.0))

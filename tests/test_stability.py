"""The stability certificate against references that do not come from lpre_sym:
Lambert W for scalar delay equations (all branches needed), brute-force
argument-principle counts written here, closed-form neutral chains, and the
command line driven as a user would."""

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym.errors import LpreError, SpecError, SpectrumError

ROOT = Path(__file__).resolve().parents[1]


def scalar(a, b, tau):
    m = ls.Model("scalar")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d"))
    return m


def lambert_roots(a, b, tau, kmax=400):
    """Every root of λ = a + b e^{−λτ} from branches −kmax..kmax: λ = a + W_k(bτ e^{−aτ})/τ."""
    arg = b * tau * math.exp(-a * tau)
    lam = np.array([a + lambertw(arg, k) / tau for k in range(-kmax, kmax + 1)], dtype=complex)
    return np.unique(np.round(lam, 9))


def brute_count(q, re_lo, re_hi, w, n_per_unit=200, n_min=4000):
    """Roots of q inside the rectangle: winding number on a fine uniform polyline (checked fine enough)."""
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


def same_roots(got, ref, atol):
    got, ref = np.sort_complex(np.asarray(got)), np.sort_complex(np.asarray(ref))
    assert got.size == ref.size, (got, ref)
    for r in ref:
        assert np.min(np.abs(got - r)) < atol * max(1.0, abs(r))


# -- retarded scalar systems against Lambert W ------------------------------------

@pytest.mark.parametrize("a, b, tau, margin", [
    (-1.0, -0.5, 1.0, 0.0),       # stable
    (-1.0, -2.0, 1.0, 0.0),       # stable, complex rightmost pair
    (-2.0, 1.5, 0.01, 0.0),       # stable: its disc does not even reach Re λ = 0
    (0.2, -2.0, 1.0, 0.0),        # an unstable pair at 0.25 Hz
    (0.5, 0.3, 1.0, 0.0),         # an unstable real root
    (-1.0, -2.0e4, 1.0e-4, 0.0),  # an unstable pair at 2.7 kHz
    (-1.0, -30.0, 0.1, 0.0),      # several unstable pairs
    (-1.0, -2.0, 1.0, 0.7),       # the half-plane Re λ >= -0.7: some stable roots inside
    (-3.0, -4.0, 0.5, 2.0),
])
def test_scalar_against_lambert_w(a, b, tau, margin):
    cert = ls.stability(scalar(a, b, tau), margin=margin)
    lam = lambert_roots(a, b, tau)
    ref = lam[lam.real >= -margin]
    assert cert.kind == "retarded" and cert.complete
    assert cert.stable == (ref.size == 0)
    assert cert.count == cert.roots.size == ref.size
    same_roots(cert.roots, ref, 1e-9)
    assert np.all(np.abs(ref) <= cert.bound)
    # the Lambert-W root set itself is complete in the region: an independent count agrees
    R = abs(a) + abs(b) * math.exp(margin * tau) + 1.0          # |λ| <= |a| + |b| e^{μτ} there
    q = lambda z: z - a - b * np.exp(-z * tau)
    assert brute_count(q, -margin - 1e-7, R, R, n_per_unit=40 * tau) == ref.size
    text = str(cert)
    assert text.startswith("stable: no root with Re λ ≥" if cert.stable else f"UNSTABLE: {ref.size} root")


def test_unstable_roots_far_outside_any_band_are_reported():
    # the exact spectrum in 0..500 Hz has no unstable root; the certificate finds the 2.7 kHz pair
    m = scalar(-1.0, -2.0e4, 1.0e-4)
    band = ls.exact_spectrum(m, f_max=500.0)
    assert not np.any(band.real > 0)
    cert = ls.stability(m)
    assert not cert.stable and cert.roots.size == 2
    lam0 = -1.0 + lambertw(-2.0e4 * 1e-4 * math.exp(1e-4), 0) / 1e-4
    assert np.min(np.abs(cert.roots - lam0)) < 1e-8 * abs(lam0)
    assert "2664" in str(cert) or "2.664" in str(cert)        # f = Im λ / 2π printed


# -- two delays behind one variable ----------------------------------------------------

def two_delay(a, b1, b2, t1, t2):
    m = ls.Model("two")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b1 * m.delay(x, t1, name="d1") + b2 * m.delay(x, t2, name="d2"))
    return m


def test_two_delay_scalar_with_a_low_frequency_unstable_root():
    a, b1, b2, t1, t2 = -0.5, -1.5, -0.8, 1.0, math.sqrt(2.0)
    q = lambda z: z - a - b1 * np.exp(-z * t1) - b2 * np.exp(-z * t2)
    cert = ls.stability(two_delay(a, b1, b2, t1, t2))
    assert not cert.stable and cert.complete
    R = abs(a) + abs(b1) + abs(b2) + 1.0
    n_ref = brute_count(q, -1e-7, R, R, n_per_unit=400)
    assert cert.count == cert.roots.size == n_ref == 2
    assert np.max(np.abs(q(cert.roots))) < 1e-10
    assert np.all(np.abs(cert.roots.imag) / (2 * np.pi) < 0.5)   # the unstable pair is at low frequency
    # weaker delayed feedback: stable, and the independent count agrees
    q2 = lambda z: z + 0.5 + 0.5 * np.exp(-z * t1) + 0.3 * np.exp(-z * t2)
    assert brute_count(q2, -1e-7, 2.5, 2.5, n_per_unit=400) == 0
    assert ls.stability(two_delay(-0.5, -0.5, -0.3, t1, t2)).stable


# -- neutral: a delayed algebraic loop ---------------------------------------------------

def neutral(c, tau=0.1, c2=None):
    """x' = -3x + z, z = x + c z(t - τ) [+ c2 z(t - 2τ)]."""
    m = ls.Model("neutral")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -3.0 * x + z)
    rhs = x + c * m.delay(z, tau, name="dz")
    if c2 is not None:
        rhs = rhs + c2 * m.delay(z, 2 * tau, name="dz2")
    m.alg(z - rhs, name="zdef")
    return m


def neutral_q(c, tau):
    return lambda lam: (lam + 3.0) * (1.0 - c * np.exp(-lam * tau)) - 1.0


@pytest.mark.parametrize("c", [0.5, -0.9])
def test_neutral_strongly_stable_loop(c):
    tau = 0.1
    cert = ls.stability(neutral(c, tau))
    assert cert.kind == "neutral" and cert.stable and cert.count == 0
    assert "ρ" in cert.region and cert.details["rho_neutral"] == pytest.approx(abs(c), rel=1e-9)
    # no root in a tall box of the right half-plane (the chain is at Re = ln|c|/τ < 0)
    assert brute_count(neutral_q(c, tau), -1e-7, 20.0, 2000.0, n_per_unit=100) == 0


def test_neutral_unstable_loop_is_certified_unstable():
    c, tau = 1.5, 0.1
    q = neutral_q(c, tau)
    cert = ls.stability(neutral(c, tau))
    assert cert.kind == "neutral" and not cert.stable and not cert.complete
    assert cert.bound == math.inf
    assert np.max(np.abs(q(cert.roots)) / (1 + np.abs(cert.roots))) < 1e-9
    chain = cert.roots[np.abs(cert.roots.real - math.log(c) / tau) < 0.2]   # the chain at Re = ln c / τ
    assert chain.size >= 4
    assert "UNSTABLE" in str(cert) and "more lie higher" in str(cert)


def test_neutral_margin_beyond_the_chain():
    # c = 0.5: the chain sits at Re ≈ ln(0.5)/τ = -6.93; asking for Re >= -10 finds it
    cert = ls.stability(neutral(0.5, 0.1), margin=10.0)
    assert not cert.stable
    assert np.any(np.abs(cert.roots.real - math.log(0.5) / 0.1) < 0.3)


def test_neutral_loop_strongly_stable_by_the_exact_condition():
    # z = x + 0.6 z(t-τ) - 0.6 z(t-2τ): ρ(|Ed|) = 1.2 (once refused), but the difference operator is strongly
    # stable: its chain lies at Re λ = -ln|w|/τ for the roots w of 1 - 0.6w + 0.6w², |w| = 1.29 > 1
    tau = 0.1
    cert = ls.stability(neutral(0.6, tau, c2=-0.6))
    chain = max(-np.log(abs(w)) / tau for w in np.roots([0.6, -0.6, 1.0]))
    assert cert.details["difference_operator"].abscissa == pytest.approx(chain, rel=1e-9) and chain < 0
    q = lambda lam: (lam + 3.0) * (1.0 - 0.6 * np.exp(-lam * tau) + 0.6 * np.exp(-2 * lam * tau)) - 1.0
    assert cert.stable and cert.count == 0 == brute_count(q, -1e-7, 20.0, 2000.0, n_per_unit=100)


# -- the left edge, margins, bad input -------------------------------------------------

def test_certificate_fields_and_bad_arguments():
    cert = ls.stability(scalar(-1.0, -0.5, 1.0))
    assert bool(cert) is True and cert.margin == 0.0 and cert.roots.size == 0
    assert "StabilityCertificate(stable=True" in repr(cert)
    for kw, name in [(dict(margin=np.nan), "margin"), (dict(margin="x"), "margin"), (dict(tol=0.0), "tol")]:
        with pytest.raises(SpecError) as info:
            ls.stability(scalar(-1.0, -0.5, 1.0), **kw)
        assert isinstance(info.value, LpreError) and f"`{name}`" in str(info.value)
    with pytest.raises(TypeError):
        ls.stability(scalar(-1.0, -0.5, 1.0), 0.0, 0.0, 1e-12)      # tol is keyword-only


def test_delay_free_model_equals_eigenvalues():
    m = ls.Model("ode")
    x1, x2 = m.state("x1", 0.0), m.state("x2", 0.0)
    m.ode(x1, x2)
    m.ode(x2, -25.0 * x1 + 0.34 * x2)          # λ = 0.17 ± j 4.997
    cert = ls.stability(m)
    ref = np.roots([1.0, -0.34, 25.0])
    assert not cert.stable
    same_roots(cert.roots, ref, 1e-10)


def test_marginal_root_is_not_stable():
    # an integrator: λ = 0 is on the line Re λ = 0, so the system is not asymptotically stable
    m = ls.Model("integrator")
    x, y = m.state("x", 0.0), m.state("y", 0.0)
    m.ode(x, 0.0 * x + y)
    m.ode(y, -y + 0.5 * m.delay(y, 0.2, name="d"))
    cert = ls.stability(m)
    assert not cert.stable and np.min(np.abs(cert.roots)) < 1e-9


def test_sweep_exact_stable_is_the_certificate():
    m = ls.Model("hf")
    k = m.parameter("k", 1.2e4)
    x = m.state("x", 0.0)
    m.ode(x, -x - k * m.delay(x, 1.0e-4, name="d"))
    # k τ < π/2 stable; both roots sets lie far above f_max = 50 Hz
    from lpre_sym import sweep  # (ls.sweep can be shadowed by the submodule of that name)
    sw = sweep(m, {"k": [1.2e4, 2.0e4]}, exact=True, f_max=50.0)
    assert sw.stable.tolist() == [True, False]
    assert all(np.all(sw.exact_roots(i).real < 0) for i in range(2))   # the band alone says "stable"


# -- the command line -----------------------------------------------------------------------

HF = """
import lpre_sym as ls

def build(**params):
    m = ls.Model("hf")
    x = m.state("x", 0.0)
    m.ode(x, -1.0 * x - 2.0e4 * m.delay(x, 1.0e-4, name="d"))
    return m
"""

OSC = """
import lpre_sym as ls

def build(**params):
    m = ls.Model("osc")
    x1 = m.state("x1", 0.0)
    x2 = m.state("x2", 0.0)
    u = m.input("u", 0.0)
    m.ode(x1, x2)
    m.ode(x2, -25.0 * x1 + 0.34 * x2 + m.delay(u, 0.1, name="du"))   # λ = 0.17 ± 5j
    return m
"""


def _run(argv, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "lpre_sym", *argv], cwd=cwd, capture_output=True, text=True,
                       timeout=300, env=env)
    return r.returncode, r.stdout, r.stderr


def test_cli_modes_prints_the_half_plane_verdict(tmp_path):
    (tmp_path / "hf.py").write_text(textwrap.dedent(HF))
    (tmp_path / "osc.py").write_text(textwrap.dedent(OSC))
    code, out, err = _run(["modes", "hf.py", "--exact", "--f-max", "500"], tmp_path)
    assert code == 0, err
    assert "window searched: -5000 <= Re λ" in out           # the default window follows the band
    assert "UNSTABLE: 2 roots with Re λ ≥ 0" in out and "2664" in out
    assert "\n  stable" not in out
    code, out, err = _run(["modes", "osc.py", "--exact", "--re-min", "0.5"], tmp_path)
    assert code == 3 and "re-min" in err and "stable" not in out
    code, out, err = _run(["modes", "osc.py", "--exact"], tmp_path)
    assert code == 0, err
    assert "UNSTABLE: 2 roots with Re λ ≥ 0" in out and "0.17" in out
    code, out, err = _run(["modes", "osc.py", "--approx", "pade:2"], tmp_path)
    assert code == 0, err
    assert "UNSTABLE: 2 roots" in out


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_dae_with_a_delayed_algebraic_variable_against_lambert_w(k):
    # x' = -x + z(t - τ), 0 = z - k x:  λ = -1 + k e^{-λτ} (retarded: no algebraic loop through the delay)
    tau = 0.1
    m = ls.Model("dae")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -x + m.delay(z, tau, name="dz"))
    m.alg(z - k * x, name="zdef")
    cert = ls.stability(m)
    lam = lambert_roots(-1.0, k, tau)
    ref = lam[lam.real >= 0]
    assert cert.kind == "retarded" and cert.stable == (ref.size == 0)
    same_roots(cert.roots, ref, 1e-9)

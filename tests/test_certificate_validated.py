"""The validated argument-principle count of ``ls.stability``, against references
that do not come from lpre_sym: the lemma's bound against the true matrix
norm (numpy, random models), the phase of each verified segment against a
dense direct evaluation of det N, Lambert W for scalar delay equations (roots
1e-6 from the contour, a close real pair), and a contour on which the old
adaptive-sampling count is fooled by a root cluster while the validated count
is right."""

import importlib
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import brentq
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym import delayed_linearization

sp = importlib.import_module("lpre_sym.analysis.validated")
det_mod = importlib.import_module("lpre_sym.analysis.determinant")
contour_mod = importlib.import_module("lpre_sym.analysis.contour")


# -- the (x, d) characteristic matrix written out directly ------------------------------

def n_direct(A0, F, Ex, Ed, taus, lam):
    """N(λ) = [[λI − A0, −F], [−E(λ)Ex, I − E(λ)Ed]], E = diag(e^{−λτ}), one λ."""
    nx, nd = A0.shape[0], taus.size
    E = np.diag(np.exp(-lam * taus))
    return np.block([[lam * np.eye(nx) - A0, -F], [-E @ Ex, np.eye(nd) - E @ Ed]])


def n_direct_many(A0, F, Ex, Ed, taus, lams):
    """N(λ) for an array of λ (numpy broadcasting, the same formula)."""
    nx, nd = A0.shape[0], taus.size
    lams = np.asarray(lams, dtype=complex)
    e = np.exp(-lams[:, None] * taus[None, :])
    top = np.concatenate([lams[:, None, None] * np.eye(nx) - A0, np.broadcast_to(-F, (lams.size, nx, nd))], axis=2)
    bot = np.concatenate([-e[:, :, None] * Ex, np.eye(nd) - e[:, :, None] * Ed], axis=2)
    return np.concatenate([top, bot], axis=1)


def random_system(rng, nx, nd):
    A0 = rng.normal(size=(nx, nx)) * rng.choice([0.3, 3.0, 30.0])
    F = rng.normal(size=(nx, nd))
    Ex = rng.normal(size=(nd, nx))
    Ed = rng.normal(size=(nd, nd)) * rng.choice([0.0, 0.2, 1.5])
    taus = rng.uniform(0.05, 2.0, size=nd)
    return SimpleNamespace(A0=A0, F=F, Ex=Ex, Ed=Ed, taus=taus, nx=nx, nd=nd)


@pytest.mark.parametrize("seed", range(6))
def test_lemma_bound_is_above_the_true_norm(seed):
    rng = np.random.default_rng(seed)
    cm = random_system(rng, int(rng.integers(1, 6)), int(rng.integers(0, 5)))
    n = cm.nx + cm.nd
    K = 12
    m = rng.uniform(-6, 6, K) + 1j * rng.uniform(0, 30, K)
    r = 10.0 ** rng.uniform(-3, 0.3, K)
    l1r, l2r, _ = sp._scalings(cm, m)
    for scal in ("equilibrated", "random"):
        if scal == "random":
            l1r, l2r = rng.normal(scale=3, size=(K, n)), rng.normal(scale=3, size=(K, n))
        Lr, Ln, Dn = sp._segment_bound(cm, m, r, l1r, l2r)
        worst = 0.0
        for j in range(K):
            D1, D2 = np.diag(np.exp(l1r[j])), np.diag(np.exp(l2r[j]))
            Nm = n_direct(cm.A0, cm.F, cm.Ex, cm.Ed, cm.taus, m[j])
            # the scaled matrix the code builds is D1 N D2
            got = sp._n_scaled(cm, m[j:j + 1], l1r[j:j + 1], l2r[j:j + 1])[0]
            assert np.allclose(got, D1 @ Nm @ D2, rtol=1e-12, atol=1e-12 * np.abs(D1 @ Nm @ D2).max())
            # many λ in the disc |λ − m| ≤ r, a third on its boundary
            u = rng.uniform(0, 1, 60) ** 0.5
            u[:20] = 1.0
            lams = m[j] + r[j] * u * np.exp(2j * np.pi * rng.uniform(0, 1, 60))
            for lam in lams:
                dN = D1 @ (n_direct(cm.A0, cm.F, cm.Ex, cm.Ed, cm.taus, lam) - Nm) @ D2
                two, nuc = np.linalg.norm(dN, 2), np.linalg.norm(dN, "nuc")
                assert two <= Lr[j] * (1 + 1e-12), (scal, j, two, Lr[j])
                assert nuc <= Ln[j] * (1 + 1e-12), (scal, j, nuc, Ln[j])
                E = np.diag(cm.taus * np.exp(-lam * cm.taus))        # N′(λ) = [[I, 0], [τE Ex, τE Ed]]
                dN1 = np.block([[np.eye(cm.nx), np.zeros((cm.nx, cm.nd))], [E @ cm.Ex, E @ cm.Ed]])
                assert np.linalg.norm(D1 @ dN1 @ D2, "nuc") <= Dn[j] * (1 + 1e-12)
                worst = max(worst, two / Lr[j])
        assert worst > 0.2       # and the bound is not vacuous


@pytest.mark.parametrize("seed", range(6))
def test_directional_bounds_are_above_the_true_norms(seed):
    # q ≥ ‖X‖₂, p ≥ ‖X‖_*, D ≥ ‖(D1N(m)D2)⁻¹ D1N′(λ)D2‖_* with X = (D1N(m)D2)⁻¹ D1(N(λ) − N(m))D2,
    # the inverse and the norms from numpy on the matrix written out directly
    rng = np.random.default_rng(50 + seed)
    cm = random_system(rng, int(rng.integers(1, 6)), int(rng.integers(0, 5)))
    K = 12
    m = rng.uniform(-6, 6, K) + 1j * rng.uniform(0, 30, K)
    r = 10.0 ** rng.uniform(-3, 0.3, K)
    l1, l2, Mm = sp._scalings(cm, m)
    q, p, Dd = sp._directional_bounds(cm, Mm, m, r, l1, l2)
    assert np.all(np.isfinite(q) | (np.linalg.cond(Mm) > 1e8))
    worst = 0.0
    for j in np.flatnonzero(np.isfinite(q)):
        D1, D2 = np.diag(np.exp(l1[j])), np.diag(np.exp(l2[j]))
        Nm = D1 @ n_direct(cm.A0, cm.F, cm.Ex, cm.Ed, cm.taus, m[j]) @ D2
        inv = np.linalg.inv(Nm)
        u = rng.uniform(0, 1, 60) ** 0.5
        u[:20] = 1.0
        for lam in m[j] + r[j] * u * np.exp(2j * np.pi * rng.uniform(0, 1, 60)):
            X = inv @ (D1 @ n_direct(cm.A0, cm.F, cm.Ex, cm.Ed, cm.taus, lam) @ D2 - Nm)
            assert np.linalg.norm(X, 2) <= q[j] * (1 + 1e-9), (j, np.linalg.norm(X, 2), q[j])
            assert np.linalg.norm(X, "nuc") <= p[j] * (1 + 1e-9)
            E = np.diag(cm.taus * np.exp(-lam * cm.taus))
            dN1 = np.block([[np.eye(cm.nx), np.zeros((cm.nx, cm.nd))], [E @ cm.Ex, E @ cm.Ed]])
            assert np.linalg.norm(inv @ D1 @ dN1 @ D2, "nuc") <= Dd[j] * (1 + 1e-9)
            worst = max(worst, np.linalg.norm(X, 2) / q[j])
    assert worst > 0.05      # and the bound is not vacuous


@pytest.mark.parametrize("seed", range(4))
def test_verified_segments_are_root_free_and_their_phase_is_exact(seed):
    rng = np.random.default_rng(100 + seed)
    cm = random_system(rng, int(rng.integers(1, 5)), int(rng.integers(0, 4)))
    K = 40
    a = rng.uniform(-3, 3, K) + 1j * rng.uniform(0, 12, K)
    b = a + 10.0 ** rng.uniform(-2.5, -0.5, K) * np.exp(2j * np.pi * rng.uniform(0, 1, K))
    ok, phase, q, _, _ = sp._verify_segments(cm, a, b)
    assert ok.sum() >= 5
    assert np.all(q[ok] <= 0.5)
    for j in np.flatnonzero(ok)[:12]:
        t = np.linspace(0.0, 1.0, 4001)
        M = n_direct_many(cm.A0, cm.F, cm.Ex, cm.Ed, cm.taus, a[j] + t * (b[j] - a[j]))
        assert np.allclose(M[17], n_direct(cm.A0, cm.F, cm.Ex, cm.Ed, cm.taus, a[j] + t[17] * (b[j] - a[j])))
        sv = np.linalg.svd(M, compute_uv=False)
        assert np.all(sv[:, -1] > 0)
        det = np.linalg.det(M)
        step = np.angle(det[1:] / det[:-1])
        assert np.max(np.abs(step)) < 0.3          # the reference is fine enough to unwrap
        assert abs(np.sum(step) - phase[j]) < 1e-6


# -- scalar delay equations against Lambert W ---------------------------------------------

def scalar(a, b, tau):
    m = ls.Model("scalar")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d"))
    return m


def lambert_roots(a, b, tau, kmax=300):
    """λ = a + W_k(bτ e^{−aτ})/τ over branches −kmax..kmax (every root of λ = a + b e^{−λτ})."""
    arg = b * tau * math.exp(-a * tau)
    lam = np.array([a + lambertw(arg, k) / tau for k in range(-kmax, kmax + 1)], dtype=complex)
    return np.unique(np.round(lam, 11)), lam


def check_against_lambert(a, b, tau, margin):
    cert = ls.stability(scalar(a, b, tau), margin=margin)
    lam, raw = lambert_roots(a, b, tau)
    assert raw[[0, -1]].real.max() < -margin - 1.0        # the branches left out lie far left
    ref = lam[lam.real >= -margin]
    assert cert.details["validated"] is True
    assert cert.stable == (ref.size == 0)
    assert cert.count == cert.roots.size == ref.size, (a, b, tau, margin, cert.roots, ref)
    box = cert.details.get("box")
    if box is not None:
        # the validated count of the whole (nudged) box against Lambert W
        lo, hi, w = box
        inside = (raw.real > lo) & (raw.real < hi) & (np.abs(raw.imag) < w)
        assert cert.details["counted"] == int(np.sum(inside))
        assert cert.details["segments"] > 0
        assert "validated argument principle" in str(cert)
    return cert, ref


@pytest.mark.parametrize("a", [-2.0, -0.5, 0.3])
@pytest.mark.parametrize("b", [-3.0, -1.0, 0.5, 2.0])
@pytest.mark.parametrize("tau", [0.2, 1.0, 3.0])
def test_validated_count_equals_lambert_w_on_a_grid(a, b, tau):
    check_against_lambert(a, b, tau, 0.0)


@pytest.mark.parametrize("a, b, tau, k", [(-0.5, -2.0, 1.0, 0), (0.1, -3.0, 2.0, 1), (-1.0, -6.0, 0.5, 0)])
@pytest.mark.parametrize("side", [+1, -1])
def test_root_pair_one_millionth_from_the_edge(a, b, tau, k, side):
    _, raw = lambert_roots(a, b, tau)
    z = a + complex(lambertw(b * tau * math.exp(-a * tau), k)) / tau
    assert abs(z.imag) > 0.1
    margin = -z.real + side * 1e-6          # the pair 1e-6 inside (+1) or outside (−1) the half-plane
    cert, ref = check_against_lambert(a, b, tau, margin)
    near = np.abs(ref - z) < 1e-8
    assert (np.sum(near) == 1) == (side > 0)


@pytest.mark.parametrize("delta", [1e-8, 1e-12])
@pytest.mark.parametrize("side", [+1, -1])
def test_close_real_pair(delta, side):
    # bτ e^{−aτ} = −1/e + δ: two real roots −1 ± √(2eδ) (first order), 4.7e-4 and 4.7e-6 apart; the
    # pair from mpmath's Lambert W at 40 digits (scipy's W_{−1} loses it this close to the branch point)
    import mpmath
    a, tau = 0.0, 1.0
    with mpmath.workdps(40):
        z = -1 / mpmath.e + mpmath.mpf(delta)
        pair = np.array([float(mpmath.lambertw(z, k).real) for k in (0, -1)])
        b = float(z)                                       # a = 0, τ = 1: b = z
    sep = 2 * math.sqrt(2 * math.e * delta)
    assert abs(abs(pair[0] - pair[1]) - sep) < 0.01 * sep
    lam, raw = lambert_roots(a, b, tau)
    lam = np.concatenate([lam[np.abs(lam + 1.0) >= 0.01], pair])  # the rest of the branches from scipy
    margin = 1.0 + side * 1e-3              # the edge Re λ = −1 ∓ 1e-3: both in, or both out
    cert = ls.stability(scalar(a, b, tau), margin=margin)
    ref = lam[lam.real >= -margin]
    assert cert.details["validated"] is True
    assert cert.count == cert.roots.size == ref.size
    assert np.sum(np.abs(ref + 1.0) < 0.01) == (2 if side > 0 else 0)
    if side > 0:
        near = np.sort(cert.roots[np.abs(cert.roots + 1.0) < 0.01].real)
        assert near.size == 2 and np.allclose(near, np.sort(pair), atol=1e-3 * sep)
    lo, hi, w = cert.details["box"]
    assert cert.details["counted"] == int(np.sum((lam.real > lo) & (lam.real < hi) & (np.abs(lam.imag) < w)))


# -- a contour that fools the adaptive-sampling count ------------------------------------

def normal_matrix(eigs):
    """A real block-diagonal (normal) matrix with eigenvalues eigs and their conjugates."""
    return sla.block_diag(*[np.array([[z.real, z.imag], [-z.imag, z.real]]) for z in eigs])


def matrix_model(A):
    m = ls.Model("cluster")
    xs = [m.state(f"x{i}") for i in range(A.shape[0])]
    for i in range(A.shape[0]):
        m.ode(xs[i], sum(float(A[i, j]) * xs[j] for j in range(A.shape[0]) if A[i, j] != 0))
    return m


def adversarial_eigenvalues(re_lo, ia, ib):
    """Two roots 2e-3 inside the edge Re λ = re_lo at the middle of the contour segment
    from re_lo + i·ia to re_lo + i·ib (L = ia − ib long), and two pairs straddling the edge just
    beyond its ends, placed so that d log det/dλ cancels at both ends of the segment: the
    sampled phase change along it is ≈ 0 where the true one is ≈ 2π."""
    L = ia - ib
    y = L / 6

    def dlog_at_a(u):      # along the direction of travel: the pairs' sum against the cluster's 4/L
        return 2 * u / (u * u + y * y) - 2 * (L + u) / ((L + u) ** 2 + y * y) - 4 / L
    u = brentq(dlog_at_a, 1e-6 * L, y)
    mid = 0.5 * (ia + ib)
    return [complex(re_lo + 2e-3, mid + 1e-4), complex(re_lo + 2e-3, mid - 1e-4),
            complex(re_lo + y, ia + u), complex(re_lo - y, ia + u),
            complex(re_lo + y, ib - u), complex(re_lo - y, ib - u)]


def test_cluster_fools_the_heuristic_but_not_the_validated_count():
    re_lo, re_hi, w, h0 = -1.0, 1.0, 6.4, 0.1      # the left edge sampled every 0.1: 4.1i → 4.0i is one step
    eigs = adversarial_eigenvalues(re_lo, 4.1, 4.0)
    A = normal_matrix(eigs)
    ref = np.concatenate([eigs, np.conj(eigs)])
    assert np.allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(ref), atol=1e-12)
    truth = int(np.sum((ref.real > re_lo) & (ref.real < re_hi) & (np.abs(ref.imag) < w)))
    assert truth == 8
    cm = det_mod._Det(delayed_linearization(matrix_model(A)))
    heur, _, ok_h, _ = contour_mod._count_box(cm, re_lo, re_hi, w, h0, 200_000)
    stats = {}
    val, _, ok_v, _ = contour_mod._count_box(cm, re_lo, re_hi, w, h0, 200_000, stats)
    # the construction works: the sampled count misses the cluster (this is why counts are validated)
    assert ok_h and round(heur) != truth
    assert ok_v and round(val) == truth and abs(val - truth) < 1e-6
    assert stats["segments"] > 0 and stats.get("validated", True)
    # and end to end: the half-plane Re λ ≥ −1 holds those 8 roots
    cert = ls.stability(matrix_model(A), margin=1.0)
    assert cert.details["validated"] and cert.count == 8 and not cert.stable


def test_large_models_are_flagged_not_validated(monkeypatch):
    monkeypatch.setattr(sp, "_VALIDATE_MAX_N", 1)
    cert = ls.stability(scalar(0.2, -2.0, 1.0))
    assert cert.details["validated"] is False
    assert "not validated" in str(cert) and "validated argument principle" not in str(cert)
    assert cert.count == 2      # the same verdict by the sampled count


def test_validate_false_is_the_sampled_count():
    cert = ls.stability(scalar(-1.0, -2.0, 1.0), validate=False)
    assert cert.stable and cert.details["validated"] is False and cert.details["segments"] == 0
    assert "not validated" in str(cert)


def test_bundled_lpre_model_certifies_validated():
    eng = ls.load_model("lpre_engine")
    cert = ls.stability(eng)
    assert cert.stable and cert.details["validated"] is True and cert.details["segments"] > 0
    assert "validated argument principle" in str(cert)


def test_documented_limit_is_the_code_s():
    import lpre_sym.analysis.certificate as cert_mod
    n = sp._VALIDATE_MAX_N
    assert f"more than\n{n} unknowns" in cert_mod.__doc__
    assert f"more than {n} unknowns" in " ".join(ls.stability.__doc__.split())
    page = (Path(__file__).resolve().parents[1] / "docs" / "spectra.rst").read_text(encoding="utf-8")
    assert f"more than {n} unknowns" in " ".join(page.split())


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_validate_must_be_a_bool(bad):
    from lpre_sym.errors import SpecError
    with pytest.raises(SpecError, match="`validate`"):
        ls.stability(scalar(-1.0, -0.5, 1.0), validate=bad)


def test_exact_spectrum_validates_on_request():
    # the engine's band: the same roots with the count validated, and info says which count was used
    m = ls.load_model("lpre_engine")
    op = ls.steady_state(m)
    r0, i0 = ls.exact_spectrum(m, 50.0, op=op, return_info=True)
    r1, i1 = ls.exact_spectrum(m, 50.0, op=op, return_info=True, validate=True)
    assert (i0["validated"], i0["segments"]) == (False, 0)
    assert i1["validated"] is True and i1["segments"] > 0 and i1["count"] == i0["count"]
    assert np.allclose(np.sort_complex(r0), np.sort_complex(r1), rtol=1e-10, atol=1e-10)

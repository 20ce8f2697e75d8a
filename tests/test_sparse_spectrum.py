"""The sparse characteristic determinant (issue 28, items 1 and 6).

* the sparse-LU path (lpre_sym.analysis.sparse_det) and the dense path agree: roots to 1e-10 and
  identical certificates, on the bundled models and on random sparse delay systems (each path
  forced through the module-level threshold ``SPARSE_MIN``);
* the delay-coupled reduction: det M(λ) is the product of the determinants of its transcendental and
  polynomial blocks (checked against numpy's dense determinant of the full M(λ)), and the roots of a
  system with a delay in a loop and others on an input / an open chain are the Lambert-W roots of the
  loop and the eigenvalues (scipy, dense) of the polynomial block;
* the work budget refuses a 10^4-state densely coupled request in under a second, naming the option.
"""

import time
import types

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym.analysis import contour, sparse_det
from lpre_sym.analysis.determinant import _Det
from lpre_sym.analysis.linear import DelayedLinearization
from lpre_sym.errors import SpecError, SpectrumError

DENSE, SPARSE = 10 ** 9, 0


def _both(monkeypatch, fn):
    out = []
    for thr in (DENSE, SPARSE):
        monkeypatch.setattr(sparse_det, "SPARSE_MIN", thr)
        out.append(fn())
    return out


def _same_roots(a, b, tol=1e-10):
    assert a.size == b.size
    if a.size:
        d = np.abs(a[:, None] - b[None, :]) / np.maximum(1.0, np.abs(a))[:, None]
        assert np.max(np.min(d, axis=1)) <= tol
        assert np.max(np.min(d, axis=0)) <= tol


def test_the_sparse_path_is_chosen_by_size(monkeypatch):
    m = ls.Model("m"); x = m.state("x")
    m.ode(x, -x + 0.5 * m.delay(x, 1.0, name="d"))
    dl = ls.delayed_linearization(m)
    monkeypatch.setattr(sparse_det, "SPARSE_MIN", 1)
    assert isinstance(_Det(dl), sparse_det._SparseDet)
    monkeypatch.setattr(sparse_det, "SPARSE_MIN", 2)
    assert type(_Det(dl)) is _Det


@pytest.mark.parametrize("name,kw", [("lpre_engine", {}), ("pressure_fed", {}), ("selector", {}),
                                     ("selector", {"variant": "B"})])
def test_bundled_models_sparse_equals_dense(monkeypatch, name, kw):
    dl = ls.delayed_linearization(ls.load_model(name, **kw))
    (rd, infd), (rs, infs) = _both(monkeypatch, lambda: ls.exact_spectrum(dl, 50.0, return_info=True))
    assert infd["count"] == infs["count"] and rd.size >= 1
    _same_roots(rd, rs)
    cd, cs = _both(monkeypatch, lambda: ls.stability(dl))
    assert (cd.stable, cd.count, cd.kind, cd.complete, cd.bound, str(cd)) == \
        (cs.stable, cs.count, cs.kind, cs.complete, cs.bound, str(cs))
    _same_roots(cd.roots, cs.roots)


def _random_system(seed, n=8, nd=2, ring=True):
    """ẋ = A x + Σ_k b_k x_{j_k}(t − τ_k) with a sparse random A (with ``ring`` a ring of couplings
    too, so every state lies in one loop) and delays of random gains, large enough to destabilise."""
    rng = np.random.default_rng(seed)
    m = ls.Model(f"rand{seed}")
    xs = [m.state(f"x{i}", 0.0) for i in range(n)]
    A = np.diag(-rng.uniform(0.5, 3.0, n))
    if ring:
        for i in range(n):
            A[i, (i + 1) % n] = rng.uniform(-2, 2)
    mask = (rng.random((n, n)) < 0.12) & ~np.eye(n, dtype=bool)
    A[mask] += rng.normal(0, 1, int(mask.sum()))
    taus = rng.uniform(0.1, 0.6, nd)
    src = rng.integers(0, n, nd)
    dst = rng.integers(0, n, nd)
    gain = rng.uniform(1.0, 3.0, nd) * rng.choice([-1, 1], nd)
    ds = [m.delay(xs[int(src[k])], float(taus[k]), name=f"d{k}") for k in range(nd)]
    for i in range(n):
        rhs = sum(float(A[i, j]) * xs[j] for j in range(n) if A[i, j] != 0)
        for k in range(nd):
            if dst[k] == i:
                rhs = rhs + float(gain[k]) * ds[k]
        m.ode(xs[i], rhs)
    return m


@pytest.mark.parametrize("seed", [0, 1, 2, 11])
def test_random_sparse_delay_systems_agree(monkeypatch, seed):
    dl = ls.delayed_linearization(_random_system(seed))
    (rd, infd), (rs, infs) = _both(monkeypatch, lambda: ls.exact_spectrum(dl, 3.0, return_info=True))
    assert infd["count"] == infs["count"] and rd.size >= 3
    _same_roots(rd, rs)
    cd, cs = _both(monkeypatch, lambda: ls.stability(dl))
    assert (cd.stable, cd.count, cd.bound, str(cd)) == (cs.stable, cs.count, cs.bound, str(cs))
    _same_roots(cd.roots, cs.roots)
    if seed in (0, 11):           # unstable ones: the certificate lists roots
        assert cd.count >= 1


def _open_chain_model(a=-1.0, b=-2.0, tau=1.0):
    """x: ẋ = a x + b x(t − τ) (the loop); y, z: an open chain driven by x and by a delayed input."""
    m = ls.Model("chain")
    u = m.input("u", 0.0)
    x, y, z = m.state("x", 0.0), m.state("y", 0.0), m.state("z", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="loop"))
    m.ode(y, -3.0 * y + 2.0 * m.delay(x, 0.3, name="chain") + m.delay(u, 0.2, name="inlet"))
    m.ode(z, -0.5 * z + 4.0 * y - 2.0 * z)
    return m


def test_reduction_finds_the_loop_and_its_roots_are_lambert_w(monkeypatch):
    a, b, tau = -1.0, -2.0, 1.0
    dl = ls.delayed_linearization(_open_chain_model(a, b, tau))
    cpl = sparse_det.delay_coupling(dl)
    names = dl.system.x_names + dl.system.z_names + dl.system.d_names
    assert [nm for nm, t in zip(names, cpl["transcendental"]) if t] == ["x", "loop"]
    assert cpl["coupled"].tolist() == [dl.system.d_names.index(nm) == dl.system.d_names.index("loop")
                                       for nm in dl.system.d_names]
    # independent references: the Lambert-W branches of λ = a + b e^{−λτ}, and the eigenvalues of the
    # constant (polynomial) block [[-3, 0], [4, -2.5]]
    ref = [a + lambertw(b * tau * np.exp(-a * tau), k) / tau for k in range(-6, 7)]
    ref += list(sla.eigvals(np.array([[-3.0, 0.0], [4.0, -2.5]])))
    ref = np.array(ref, dtype=complex)
    ref = ref[(ref.imag >= 0) & (ref.imag <= 2 * np.pi * 2.0) & (ref.real >= -20.0)]
    for got in _both(monkeypatch, lambda: ls.exact_spectrum(dl, 2.0, re_min=-20.0)):
        _same_roots(got, ref, tol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_block_factorisation_of_det_m_against_numpy(seed):
    """det M(λ) = ± det M_T(λ) · det M_P(λ) on the blocks of delay_coupling (numpy's dense det of the
    full M(λ)), on random sparse systems with several strongly connected parts."""
    rng = np.random.default_rng(100 + seed)
    dl = ls.delayed_linearization(_random_system(seed, n=9, nd=3, ring=False))
    cpl = sparse_det.delay_coupling(dl)
    T, rows = cpl["transcendental"], cpl["rows"]
    t, p = np.flatnonzero(T), np.flatnonzero(~T)
    assert sorted(rows.tolist()) == list(range(T.size))
    for lam in rng.normal(0, 2, 4) + 1j * rng.normal(0, 5, 4):
        M = dl.char_matrix(lam)
        full = np.linalg.det(M)
        dt = np.linalg.det(M[np.ix_(rows[t], t)]) if t.size else 1.0
        dp = np.linalg.det(M[np.ix_(rows[p], p)]) if p.size else 1.0
        assert abs(abs(full) - abs(dt * dp)) <= 1e-9 * max(1.0, abs(full))
        if p.size:       # the polynomial part's determinant does not depend on the delays at all
            other = DelayedLinearization(dl.blocks, dl.taus * 1.7 + 0.05, dl.system, dl.op)
            dp2 = np.linalg.det(other.char_matrix(lam)[np.ix_(rows[p], p)])
            assert abs(dp2 - dp) <= 1e-9 * max(1.0, abs(dp))
            dt2 = np.linalg.det(other.char_matrix(lam)[np.ix_(rows[t], t)]) if t.size else 1.0
            assert not t.size or abs(dt2 - dt) > 1e-6 * abs(dt)     # the loops' part does


def test_open_chain_factorisation_and_polynomial_block():
    dl = ls.delayed_linearization(_open_chain_model())
    cpl = sparse_det.delay_coupling(dl)
    T, rows = cpl["transcendental"], cpl["rows"]
    p = np.flatnonzero(~T)
    for lam in (0.2 + 1j, -1.5 + 4j, 3.0 - 2j):
        M = dl.char_matrix(lam)
        t = np.flatnonzero(T)
        full = np.linalg.det(M)
        part = np.linalg.det(M[np.ix_(rows[t], t)]) * np.linalg.det(M[np.ix_(rows[p], p)])
        assert abs(abs(full) - abs(part)) <= 1e-12 * max(1.0, abs(full))
        # the polynomial block: det(λI − J) with the constant J of the chain y, z (and the inlet delay row)
        ref = np.linalg.det(lam * np.eye(2) - np.array([[-3.0, 0.0], [4.0, -2.5]]))
        assert abs(abs(np.linalg.det(M[np.ix_(rows[p], p)])) - abs(ref)) <= 1e-12 * max(1.0, abs(ref))


def _dense_coupled_10k():
    """10^4 states, each coupled to 20 random others (an LU of that pattern fills to a dense matrix)."""
    n, k = 10 ** 4, 20
    rng = np.random.default_rng(1)
    rows = np.repeat(np.arange(n), k)
    fx = sp.csr_matrix((rng.normal(0, 1, n * k), (rows, rng.integers(0, n, n * k))), shape=(n, n))
    col = sp.csr_matrix((np.ones(n // 2), (rng.integers(0, n, n // 2), np.zeros(n // 2, int))), shape=(n, 1))
    B = dict(fx=fx - sp.identity(n, format="csr"), fz=sp.csr_matrix((n, 0)), fd=col,
             gx=sp.csr_matrix((0, n)), gz=sp.csr_matrix((0, 0)), gd=sp.csr_matrix((0, 1)),
             ex=col.T.tocsr(), ez=sp.csr_matrix((1, 0)), ed=sp.csr_matrix((1, 1)))
    return DelayedLinearization(B, np.array([0.01]), types.SimpleNamespace(name="dense10k", nx=n, nz=0, nd=1), None)


def test_budget_refuses_a_dense_10k_request_fast():
    dl = _dense_coupled_10k()
    t = time.perf_counter()
    with pytest.raises(SpectrumError, match="budget=") as exc:
        ls.exact_spectrum(dl, 50.0)
    assert time.perf_counter() - t < 1.0
    assert "f_max" in str(exc.value) and "dense10k" in str(exc.value)


def test_budget_option_and_stability_budget(monkeypatch):
    m = ls.Model("m"); x = m.state("x")
    m.ode(x, -x - 0.5 * m.delay(x, 1.0, name="d"))
    with pytest.raises(SpectrumError, match="budget"):
        ls.exact_spectrum(m, 1.0, budget=1e-9)
    assert ls.exact_spectrum(m, 1.0, budget=60.0).size >= 1
    with pytest.raises(SpecError, match="budget"):
        ls.exact_spectrum(m, 1.0, budget=-1.0)
    monkeypatch.setattr(contour, "WORK_BUDGET", 1e-9)
    with pytest.raises(SpectrumError, match="WORK_BUDGET"):
        ls.stability(m)


def test_estimate_grows_with_the_fill():
    """A banded line costs O(n) per LU, a randomly coupled model of the same size far more."""
    n = 2000
    band = sp.diags([np.ones(n - 1), -np.ones(n), np.ones(n - 1)], [-1, 0, 1], format="csr")
    rnd = sp.random(n, n, density=5e-3, random_state=0, format="csr") - sp.identity(n, format="csr")

    def dl_of(fx):
        B = dict(fx=fx, fz=sp.csr_matrix((n, 0)), fd=sp.csr_matrix(([1.0], ([0], [0])), shape=(n, 1)),
                 gx=sp.csr_matrix((0, n)), gz=sp.csr_matrix((0, 0)), gd=sp.csr_matrix((0, 1)),
                 ex=sp.csr_matrix(([1.0], ([0], [n - 1])), shape=(1, n)), ez=sp.csr_matrix((1, 0)),
                 ed=sp.csr_matrix((1, 1)))
        return DelayedLinearization(B, np.array([0.01]), types.SimpleNamespace(name="x", nx=n, nz=0, nd=1), None)
    eb = contour._work_estimate(dl_of(band), 300.0, 200_000)
    er = contour._work_estimate(dl_of(rnd), 300.0, 200_000)
    assert eb["sparse"] and er["sparse"]
    assert eb["fill"] < 100 * n and er["fill"] > 1e4 * eb["fill"]


@pytest.mark.parametrize("name", ["lpre_engine", "pressure_fed"])
def test_sparse_determinant_value_is_numpys(monkeypatch, name):
    """log|Δ| and the phase of the sparse LU (with det(−g_z) divided out) reproduce numpy's dense
    det of the full augmented M(λ), also far in the left half-plane (scaled delay rows)."""
    dl = ls.delayed_linearization(ls.load_model(name))
    monkeypatch.setattr(sparse_det, "SPARSE_MIN", 0)
    F = ls.characteristic_function(dl)
    assert isinstance(F._det, sparse_det._SparseDet)
    lam = np.array([0.5 + 3j, -20 + 150j, 4.0 - 60j, -80 + 10j])
    ref = np.linalg.det(dl.char_matrix(lam))
    assert np.allclose(F(lam), ref, rtol=1e-9, atol=0)


@pytest.mark.parametrize("which", ["lpre_engine", "random11"])
def test_sparse_reduced_matrices_give_the_same_region_and_roots(monkeypatch, which):
    """The sparse reduced form (A0, F, Ex, Ed and the retarded terms as scipy.sparse, as for large
    models) gives the dense path's region, count and roots."""
    m = ls.load_model("lpre_engine") if which == "lpre_engine" else _random_system(11)
    dl = ls.delayed_linearization(m)
    monkeypatch.setattr(sparse_det, "DENSE_REDUCED_MAX", 0)
    (rd, infd), (rs, infs) = _both(monkeypatch, lambda: ls.exact_spectrum(dl, 20.0, return_info=True))
    assert infd["count"] == infs["count"]
    _same_roots(rd, rs)
    cd, cs = _both(monkeypatch, lambda: ls.stability(dl, validate=False))
    assert sp.issparse(_Det(dl).A0)
    assert (cd.stable, cd.count) == (cs.stable, cs.count)
    assert cs.bound == pytest.approx(cd.bound, rel=1e-9)
    _same_roots(cd.roots, cs.roots)


def test_sparse_slogdet_is_numpys():
    from lpre_sym.core.linalg import sparse_slogdet
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 40, 200):
        M = sp.random(n, n, density=min(1.0, 4.0 / n), random_state=rng, format="csc") \
            + sp.diags(rng.normal(0, 1, n) + 1j * rng.normal(0, 1, n))
        s, la, _ = sparse_slogdet(M)
        s_ref, la_ref = np.linalg.slogdet(M.toarray())
        assert abs(s - s_ref) <= 1e-10 and abs(la - la_ref) <= 1e-10 * max(1.0, abs(la_ref))
    assert sparse_slogdet(sp.csc_matrix((3, 3)))[0] == 0


def _line(segments, inlet=False, delay=True):
    """The liquid line of benchmarks/bench_spectrum.py: 2 states a segment, the inlet pressure fed back
    from the outlet through a delay (``inlet``: the inlet pressure itself delayed; ``delay=False``: P
    enters directly, no delay at all)."""
    m = ls.Model("line")
    P = m.input("P", 1.0)
    L = C = 2e-4
    r, Z, g = 20 * L, 5.0, 0.3
    p = [m.state(f"p{i}", 0.0) for i in range(segments)]
    G = [m.state(f"G{i}", 0.0) for i in range(segments)]
    if not delay:
        p_in = P
    else:
        p_in = m.delay(P, 0.01, name="inlet") if inlet else P + g * m.delay(p[-1], 0.01, name="fb")
    for i in range(segments):
        m.ode(G[i], ((p_in if i == 0 else p[i - 1]) - p[i] - r * G[i]) / L)
        m.ode(p[i], (G[i] - (p[i] / Z if i == segments - 1 else G[i + 1])) / C)
    return m


@pytest.mark.parametrize("inlet", [False, True])
def test_a_line_above_the_threshold_takes_the_sparse_path_and_agrees(monkeypatch, inlet):
    dl = ls.delayed_linearization(_line(40, inlet))           # 80 states (+ 1 delay)
    monkeypatch.setattr(sparse_det, "SPARSE_MIN", 60)         # (300 by default: kept short here)
    assert isinstance(_Det(dl), sparse_det._SparseDet)
    assert sparse_det.delay_coupling(dl)["coupled"].tolist() == [not inlet]
    monkeypatch.setattr(sparse_det, "DENSE_REDUCED_MAX", 0)   # the sparse reduced form of large models
    rd, rs = _both(monkeypatch, lambda: ls.exact_spectrum(dl, 50.0))
    assert rd.size >= 1
    _same_roots(rd, rs)
    if inlet:   # no loop through the delay: the roots are the eigenvalues of the delay-free A (scipy, dense)
        A = ls.linearize(_line(40, delay=False)).A
        ev = sla.eigvals(A.toarray() if sp.issparse(A) else A)
        ev = ev[(ev.imag >= 0) & (ev.imag <= 2 * np.pi * 50) & (ev.real >= -500)]
        _same_roots(rs, ev, tol=1e-9)
    cd, cs = _both(monkeypatch, lambda: ls.stability(dl))
    assert (cd.stable, cd.count) == (cs.stable, cs.count)
    _same_roots(cd.roots, cs.roots)


def test_shift_invert_seeds_are_the_eigenvalues_of_the_pencil(monkeypatch):
    """The sparse seeds of a large pencil (shift-invert, forced here on a small one) are eigenvalues
    of the Padé-chain pencil; with no delay in a loop they are the roots (scipy's dense eig of A)."""
    monkeypatch.setattr(sparse_det, "SPARSE_MIN", 0)
    monkeypatch.setattr(sparse_det, "_DENSE_SEED_MAX", 0)
    dl = ls.delayed_linearization(_line(40, inlet=True))
    cm = _Det(dl)
    box = (-500.0, 50.0, 2 * np.pi * 50)
    seeds = contour._seeds(dl, cm, box)
    A = ls.linearize(_line(40, delay=False)).A
    ev = sla.eigvals(A.toarray() if sp.issparse(A) else A)
    ev = ev[(ev.imag >= 0) & (ev.imag <= box[2]) & (ev.real >= box[0])]
    d = np.min(np.abs(ev[:, None] - seeds[None, :]), axis=1) / np.maximum(1.0, np.abs(ev))
    assert ev.size >= 1 and np.max(d) < 1e-6
    monkeypatch.setattr(sparse_det, "_DENSE_SEED_MAX", 10 ** 6)      # and the dense branch gives them too
    dense_seeds = contour._seeds(dl, cm, box)
    assert np.max(np.min(np.abs(ev[:, None] - dense_seeds[None, :]), axis=1)) < 1e-6 * max(1.0, np.max(np.abs(ev)))


@pytest.mark.parametrize("seed", range(4))
def test_banded_slogdet_against_numpy(seed):
    from lpre_sym.core.linalg import BandedSlogdet
    rng = np.random.default_rng(seed)
    n, kl, ku = 60, 1 + seed % 3, 2
    A = np.zeros((n, n), complex)
    for i in range(n):
        for j in range(max(0, i - kl), min(n, i + ku + 1)):
            A[i, j] = rng.normal() + 1j * rng.normal()
    p = rng.permutation(n)
    M = sp.csc_matrix(A[np.ix_(p, p)])                       # the band hidden by a symmetric permutation
    band = BandedSlogdet.of_pattern(M.indices, M.indptr, n)
    assert band is not None and band.kl + band.ku <= 2 * (kl + ku)
    sign, logabs = band.slogdet(M.data)
    ref_sign, ref_log = np.linalg.slogdet(A)
    assert logabs == pytest.approx(ref_log, rel=1e-12, abs=1e-10) and abs(sign - ref_sign) < 1e-10
    A[:, 7] = 0.0                                           # exactly singular
    M0 = sp.csc_matrix(A[np.ix_(p, p)])
    band0 = BandedSlogdet.of_pattern(M0.indices, M0.indptr, n)
    assert band0.slogdet(M0.data) == (0.0, -np.inf)


def test_banded_slogdet_refuses_a_wide_pattern():
    from lpre_sym.core.linalg import BandedSlogdet
    M = sp.csc_matrix(np.ones((BandedSlogdet.MAX_BAND + 2,) * 2))
    assert BandedSlogdet.of_pattern(M.indices, M.indptr, M.shape[0]) is None

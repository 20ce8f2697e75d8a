"""Sparse linear models (issue 28, items 2 and 6): linearize(sparse=True), modes by sparse shift-invert, budgets.

References: the dense path (LAPACK eigvals of the dense linearisation, numpy solves) and closed forms
(uncoupled damped oscillators: λ = −ζω ± jω√(1−ζ²)).
"""

import time

import numpy as np
import pytest
import scipy.sparse as sp

import lpre_sym as ls
import lpre_sym.core.spectral as spectral
import lpre_sym.results.modes as modes_mod
from lpre_sym.analysis.linear import LinearModel, SPARSE_MIN_STATES
from lpre_sym.errors import SpecError, SpectrumError
from lpre_sym.results.modes import in_region, judged_region

BUNDLED = ["lpre_engine", "gte_turbofan", "selector", "pressure_fed"]


def _undelayed(name):
    m = ls.load_model(name)
    return ls.approximate(m, "pade:4") if m.system().nd else m


def _same(a, b, tol):
    a = sp.csr_matrix(a).toarray() if sp.issparse(a) else np.asarray(a)
    b = sp.csr_matrix(b).toarray() if sp.issparse(b) else np.asarray(b)
    assert a.shape == b.shape
    if a.size:
        assert np.max(np.abs(a - b)) <= tol * max(1.0, np.max(np.abs(b)))


@pytest.mark.parametrize("name", BUNDLED)
def test_sparse_and_dense_linearisations_agree(name):
    m = _undelayed(name)
    d, s = ls.linearize(m, sparse=False), ls.linearize(m, sparse=True)
    assert not d.sparse and s.sparse and sp.issparse(s.A) and sp.issparse(s.D)
    for M_s, M_d in zip((s.A, s.B, s.C, s.D), (d.A, d.B, d.C, d.D)):
        _same(M_s, M_d, 1e-12)


def _compare_tables(dense_table, sparse_table, f_max, re_min=None):
    f_max, lo = judged_region(f_max, re_min)
    ref = [mo for mo in dense_table if in_region([mo.eigenvalue], f_max, lo)[0]]
    got = list(sparse_table)
    assert len(got) == len(ref), (got, ref)
    for a, b in zip(got, ref):
        assert abs(a.eigenvalue - b.eigenvalue) <= 1e-10 * max(1.0, abs(b.eigenvalue)), (a, b)
        assert a.multiplicity == b.multiplicity


@pytest.mark.parametrize("name", ["lpre_engine", "pressure_fed"])
def test_band_modes_of_bundled_models_match_the_dense_ones(name, monkeypatch):
    # force the shift-invert path (small k so that these small models need several shifts)
    monkeypatch.setattr(modes_mod, "BAND_MIN_STATES", 0)
    monkeypatch.setattr(spectral, "BAND_K", 4)
    m = _undelayed(name)
    d, s = ls.linearize(m, sparse=False), ls.linearize(m, sparse=True)
    for f_max in (20.0, 200.0):
        _compare_tables(ls.modes(d, f_max), ls.modes(s, f_max), f_max)


def _oscillators(n_blocks, seed, couple=0.0, f_hi=200.0):
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.2, f_hi, n_blocks)
    z = rng.uniform(0.02, 0.4, n_blocks)
    w = 2 * np.pi * f
    blocks = [np.array([[0.0, 1.0], [-wi ** 2, -2 * zi * wi]]) for wi, zi in zip(w, z)]
    A = sp.block_diag(blocks, format="lil")
    n = 2 * n_blocks
    if couple:
        for _ in range(n):
            i, j = rng.integers(0, n, 2)
            A[i, j] += couple * rng.normal()
    return A.tocsr(), w, z


def _lin(A):
    n = A.shape[0]
    return LinearModel(A, sp.csr_matrix((n, 1)), sp.csr_matrix((1, n)), sp.csr_matrix((1, 1)),
                       [f"x{i}" for i in range(n)], ["u"], ["y"], None, "random")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_band_modes_of_random_sparse_systems_match_the_dense_ones(seed, monkeypatch):
    monkeypatch.setattr(modes_mod, "BAND_MIN_STATES", 0)
    A, _, _ = _oscillators(90, seed, couple=2.0)
    s = _lin(A)
    d = _lin(A.toarray())
    _compare_tables(ls.modes(d, 30.0), ls.modes(s, 30.0), 30.0)


def test_modes_of_a_5000_state_sparse_model_answer_the_closed_form():
    A, w, z = _oscillators(2500, 7, f_hi=2000.0)
    perm = np.random.default_rng(3).permutation(A.shape[0])
    A = A[perm][:, perm]                                  # scrambled order: still a similarity
    t = time.perf_counter()
    table = ls.modes(_lin(A), 20.0)
    took = time.perf_counter() - t
    lam = -z * w + 1j * w * np.sqrt(1 - z ** 2)
    f_max, lo = judged_region(20.0)
    ref = np.sort_complex(lam[in_region(lam, f_max, lo)])
    got = np.sort_complex(np.array([mo.eigenvalue for mo in table]))
    assert got.size == ref.size and ref.size > 0
    assert np.max(np.abs(got - ref) / np.abs(ref)) <= 1e-10
    assert took < 60.0             # (a loose guard; the benchmarks time it)


def test_a_dense_request_of_ten_thousand_states_is_refused_at_once():
    n = 10 ** 4
    A = np.broadcast_to(np.float64(0.0), (n, n))          # never touched: the refusal looks at the shape
    lin = LinearModel(A, np.zeros((n, 0)), np.zeros((0, n)), np.zeros((0, 0)), [f"x{i}" for i in range(n)], [],
                      [], None, "big")
    t = time.perf_counter()
    with pytest.raises(SpectrumError, match=r"sparse=True"):
        ls.modes(lin, 50.0)
    with pytest.raises(SpectrumError, match=r"sparse=True"):
        lin.eigenvalues()
    assert time.perf_counter() - t < 1.0


def test_every_eigenvalue_of_a_large_sparse_model_is_refused_naming_modes():
    n = modes_mod.DENSE_EIG_MAX + 1
    lin = _lin(-sp.identity(n, format="csr"))
    with pytest.raises(SpectrumError, match=r"modes\(lin, f_max="):
        lin.eigenvalues()
    with pytest.raises(SpectrumError, match="DENSE_EIG_MAX"):
        lin.dense()


def test_sparse_frequency_response_and_conversions_match_the_dense_model():
    m = _undelayed("pressure_fed")
    d, s = ls.linearize(m, sparse=False), ls.linearize(m, sparse=True)
    f = np.array([0.0, 1.0, 13.0, 170.0])
    Wd, Ws = d.freqresp(f, input=None, output=None), s.freqresp(f, input=None, output=None)
    assert np.max(np.abs(Ws - Wd)) <= 1e-10 * max(1.0, np.max(np.abs(Wd)))
    with pytest.warns(ls.errors.LpreWarning, match="converted to dense"):
        ss = s.to_scipy()
    _same(ss.A, d.A, 1e-12)
    np.testing.assert_allclose(s.eigenvalues(), d.eigenvalues(), rtol=1e-9, atol=1e-9)


def _line(n):
    m = ls.Model(f"line{n}")
    p_in = m.input("p_in", 2.0)
    ps = [m.state(f"p{i}", 1.0) for i in range(n)]
    qs = [m.state(f"q{i}", 0.0) for i in range(n)]
    rs = [m.algebraic(f"r{i}", 0.0) for i in range(n)]
    for i in range(n):
        up = p_in if i == 0 else ps[i - 1]
        m.ode(qs[i], (up - ps[i] - rs[i]) / 0.5)
        down = qs[i + 1] if i + 1 < n else ps[i] - 1.0
        m.ode(ps[i], (qs[i] - down) / 0.2)
        m.alg(rs[i] - 0.3 * qs[i] * (1 + qs[i] ** 2), name=f"fric{i}")
    m.output("q_end", qs[-1])
    return m


def test_linearize_goes_sparse_by_itself_above_the_threshold_and_agrees():
    n = SPARSE_MIN_STATES // 3 + 1
    m = _line(n)
    auto, dense = ls.linearize(m), ls.linearize(m, sparse=False)
    assert auto.sparse and not dense.sparse
    for M_s, M_d in zip((auto.A, auto.B, auto.C, auto.D), (dense.A, dense.B, dense.C, dense.D)):
        _same(M_s, M_d, 1e-12)
    assert not ls.linearize(_line(3)).sparse


def test_linearize_checks_sparse():
    with pytest.raises(SpecError, match="`sparse`"):
        ls.linearize(_line(2), sparse="yes")


def test_eliminate_sparse_matches_the_dense_schur_complement():
    rng = np.random.default_rng(5)
    for t in range(4):
        nx, nz = 30, 25
        S = sp.random(nz, nz, 0.08, random_state=t) + 3 * sp.identity(nz)
        P, Q, R = (sp.random(a, b, 0.1, random_state=10 * t + k) for k, (a, b) in
                   enumerate([(nx, nx), (nx, nz), (nz, nx)]))
        X = spectral.eliminate_sparse(P, Q, R, S)
        ref = P.toarray() - Q.toarray() @ np.linalg.solve(S.toarray(), R.toarray())
        assert sp.issparse(X)
        _same(X, ref, 1e-12)
    del rng

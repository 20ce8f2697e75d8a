"""The step check at scale (issue 28, item 3): spectral bounds, the bounds check, ``check=`` on simulate/codegen/fmu.

References: numpy's dense eigvals (LAPACK) of the same matrices; the classification of the exact check.
"""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings, strategies as st

import lpre_sym as ls
import lpre_sym.integrate.step_check as step_check
from lpre_sym.core.spectral import spectral_bounds
from lpre_sym.errors import SpecError, StepSizeWarning
from lpre_sym.methods import step_advice


@st.composite
def sparse_matrices(draw):
    n = draw(st.integers(2, 60))
    density = draw(st.floats(0.02, 0.5))
    seed = draw(st.integers(0, 2 ** 31 - 1))
    scale = draw(st.sampled_from([1e-3, 1.0, 1e3]))
    A = sp.random(n, n, density, random_state=seed, data_rvs=np.random.default_rng(seed).standard_normal) * scale
    rows = np.random.default_rng(seed + 1).uniform(1e-3, 1e3, n)         # badly scaled states
    return (sp.diags(rows) @ A @ sp.diags(1 / rows) + sp.diags(-np.abs(rows))).tocsr()


@settings(max_examples=60, deadline=None)
@given(sparse_matrices())
def test_the_bounds_are_never_below_the_true_spectral_radius_and_abscissa(A):
    ev = np.linalg.eigvals(A.toarray())
    b = spectral_bounds(A)
    rho, alpha = np.max(np.abs(ev)), np.max(ev.real)
    assert b.radius >= rho * (1 - 1e-12) - 1e-300
    assert b.abscissa >= alpha - 1e-12 * max(1.0, rho)
    # every eigenvalue in the union of the discs
    inside = np.abs(ev[:, None] - b.centers[None, :]) <= b.radii[None, :] * (1 + 1e-12) + 1e-12 * max(1.0, rho)
    assert inside.any(axis=1).all()
    # the advice's eigenvalues are at the proven radius: never closer to the origin than the spectral radius
    assert np.all(np.abs(b.representatives()) >= rho * (1 - 1e-12))


@settings(max_examples=30, deadline=None)
@given(st.integers(30, 120), st.integers(0, 2 ** 31 - 1))
def test_the_advice_from_bounds_is_never_a_larger_step_for_real_spectra(n, seed):
    # symmetric negative definite: real eigenvalues, so the Ritz directions are the eigenvalues' directions
    rng = np.random.default_rng(seed)
    M = sp.random(n, n, 0.05, random_state=seed)
    S = -(M @ M.T + sp.diags(rng.uniform(0.1, 50.0, n))).tocsr()
    exact = step_advice(np.linalg.eigvalsh(S.toarray()), method="rk4")
    bound = step_advice(spectral_bounds(S), method="rk4")
    assert bound.h_stable <= exact.h_stable * (1 + 1e-9)


def test_arnoldi_finds_the_largest_eigenvalue_of_a_separated_spectrum():
    rng = np.random.default_rng(2)
    d = np.concatenate([rng.uniform(-10.0, -1.0, 300), [-500.0]])
    Q = sp.identity(d.size, format="csr") + sp.random(d.size, d.size, 0.002, random_state=1) * 0.01
    A = (Q @ sp.diags(d) @ sp.csr_matrix(np.linalg.inv(Q.toarray()))).tocsr()
    b = spectral_bounds(A)
    ev = np.linalg.eigvals(A.toarray())
    top = ev[np.argmax(np.abs(ev))]
    assert abs(b.ritz[0] - top) <= 1e-6 * abs(top)


def _decays(rates):
    m = ls.Model("decays")
    for i, a in enumerate(rates):
        x = m.state(f"x{i}", 1.0)
        m.ode(x, -a * x)
    return m


RATES = np.concatenate([np.linspace(1.0, 50.0, 59), [900.0]])


def _run(model, h, **kw):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        r = ls.simulate(model, 10 * h, method="euler", h=h, **kw)
    return r, [w for w in rec if issubclass(w.category, StepSizeWarning)]


@pytest.mark.parametrize("h, outside", [(1e-2, True), (1e-4, False)])
def test_the_bounds_check_agrees_with_the_exact_check(h, outside, monkeypatch):
    m = _decays(RATES)
    _, exact = _run(m, h, check=True)
    assert bool(exact) == outside
    monkeypatch.setattr(step_check, "EXACT_CHECK_MAX", 0)            # every model "large": the bounds check
    r, bounds = _run(_decays(RATES), h)
    assert bool(bounds) == outside
    if outside:
        assert "Arnoldi" in str(bounds[0].message) and "-900" in str(bounds[0].message)
    else:
        assert any("spectral bounds" in n for n in r.notes)


def _fail(*a, **k):
    raise AssertionError("the step check ran")


def test_check_false_skips_the_check_in_simulate_and_codegen(monkeypatch, tmp_path):
    monkeypatch.setattr(step_check, "_jacobian_eigs", _fail)
    monkeypatch.setattr(step_check, "spectral_bounds", _fail)
    monkeypatch.setattr(step_check.np.linalg, "eigvals", _fail)
    m = _decays([1.0, 900.0])
    r, warned = _run(m, 1e-2, check=False)
    assert not warned and r.t[-1] > 0
    files = ls.codegen(_decays([1.0, 900.0]), str(tmp_path), method="rk4", h=1e-2, check=False)
    assert "step check off (check=False)" in open(files["h"]).read()
    with pytest.raises(AssertionError, match="the step check ran"):
        _run(_decays([1.0, 900.0]), 1e-2, check=True)


def test_check_is_validated_by_name():
    for who, call in [("simulate", lambda: ls.simulate(_decays([1.0]), 0.1, h=0.01, check="yes")),
                      ("codegen", lambda: ls.codegen(_decays([1.0]), "/tmp/never_written", h=0.01, check=2))]:
        with pytest.raises(SpecError, match=f"{who}: `check`"):
            call()


def test_step_advice_takes_a_sparse_linear_model():
    m = _decays(RATES)
    lin = ls.linearize(m, sparse=True)
    a = step_advice(lin, method="euler")
    b = step_advice(np.linalg.eigvals(lin.A.toarray()), method="euler")
    assert a.h_stable == pytest.approx(b.h_stable, rel=1e-9)


def test_check_false_reaches_the_fmu(tmp_path):
    m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 1.0); m.ode(x, u - 900 * x)  # noqa: E702
    for check, expect in ((False, False), ("auto", True)):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            ls.fmu(m, str(tmp_path / f"lag_{check}.fmu"), kind="cs", h=0.01, check=check)
        assert any(issubclass(w.category, StepSizeWarning) for w in rec) == expect

"""Tests of lpre_sym.delays.approximants against references that are not our code:
the paper's Tables 1-2 (entered here), python-control's pade, sympy series,
closed-form chain products and numpy root tests."""

import warnings

import numpy as np
import pytest
import sympy

from lpre_sym.delays.approximants import DEFAULT_CANDIDATES, FAMILIES, Z
from lpre_sym import Approximant, approximant, error_table, select
from lpre_sym.errors import SpecError, UnstableApproximantWarning

z = Z
pi = sympy.pi


def ratio(a):
    return a.num_exact.as_expr() / a.den_exact.as_expr()


def same(expr1, expr2):
    return sympy.simplify(sympy.together(expr1 - expr2)) == 0


# --- the paper's tables (digest, paper 1) -----------------------------------

TABLE1 = {  # product-expansion 0,n form
    1: 1 / (z + 1),
    2: 1 / (4 / pi**2 * z**2 + z + 1),
    3: 1 / (z**3 / pi**2 + 4 / pi**2 * z**2 + z + 1),
    4: 1 / (16 / (9 * pi**4) * z**4 + z**3 / pi**2 + 40 / (9 * pi**2) * z**2 + z + 1),
}
TABLE2_PADE = {
    1: (-z / 2 + 1) / (z / 2 + 1),
    2: (z**2 - 6 * z + 12) / (z**2 + 6 * z + 12),
    3: (-z**3 + 12 * z**2 - 60 * z + 120) / (z**3 + 12 * z**2 + 60 * z + 120),
    4: (z**4 - 20 * z**3 + 180 * z**2 - 840 * z + 1680)
    / (z**4 + 20 * z**3 + 180 * z**2 + 840 * z + 1680),
}
R = sympy.Rational
TABLE2_PRODUCT = {
    1: (-z / 2 + 1) / (z / 2 + 1),
    2: (z**2 - pi**2 / 2 * z + pi**2) / (z**2 + pi**2 / 2 * z + pi**2),
    3: (-z**3 + 8 * z**2 - 4 * pi**2 * z + 8 * pi**2) / (z**3 + 8 * z**2 + 4 * pi**2 * z + 8 * pi**2),
    4: (z**4 - R(9, 8) * pi**2 * z**3 + 10 * pi**2 * z**2 - R(9, 2) * pi**4 * z + 9 * pi**4)
    / (z**4 + R(9, 8) * pi**2 * z**3 + 10 * pi**2 * z**2 + R(9, 2) * pi**4 * z + 9 * pi**4),
}


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_tables_exact(n):
    assert same(ratio(approximant(f"product0:{n}")), TABLE1[n])
    assert same(ratio(approximant(f"pade:{n}")), TABLE2_PADE[n])
    assert same(ratio(approximant(f"product:{n}")), TABLE2_PRODUCT[n])


def test_exact_normalisation_and_floats():
    for s in ["pade:3", "product:4", "taylor0:3", "chain:3*pade:2"]:
        a = approximant(s)
        assert a.den_exact.coeff_monomial(1) == 1
        assert a.den[0] == 1.0
        assert len(a.den) == a.order + 1
        num = [float(c) for c in a.num_exact.all_coeffs()[::-1]]
        np.testing.assert_allclose(a.num, num, rtol=1e-15)


# --- Padé against python-control and against series matching ----------------

@pytest.mark.parametrize("m,n", [(1, 1), (2, 2), (3, 3), (5, 5), (8, 8), (0, 3), (1, 3), (2, 5), (4, 6)])
def test_pade_vs_control(m, n):
    control = pytest.importorskip("control")
    num, den = control.pade(1.0, n, m)  # descending powers of s, T = 1
    num = np.asarray(num, float)[::-1] / den[-1]
    den = np.asarray(den, float)[::-1] / den[-1]
    a = approximant(f"pade:{m},{n}")
    np.testing.assert_allclose(a.den, den, rtol=1e-12)
    np.testing.assert_allclose(a.num, num, rtol=1e-12)


@pytest.mark.parametrize("m,n", [(1, 1), (2, 3), (4, 4), (3, 7)])
def test_pade_series_matching(m, n):
    a = approximant(f"pade:{m},{n}")
    assert a.num_exact.degree() == m and a.den_exact.degree() == n
    # num - den*exp(-z) = O(z^(m+n+1))
    resid = sympy.series(a.num_exact.as_expr() - a.den_exact.as_expr() * sympy.exp(-z), z, 0, m + n + 1)
    assert resid.removeO() == 0


@pytest.mark.parametrize("n", [1, 2, 5])
def test_taylor0_is_truncated_exponential(n):
    a = approximant(f"taylor0:{n}")
    series = sympy.series(sympy.exp(z), z, 0, n + 1).removeO()
    assert same(ratio(a), 1 / series)
    tn = approximant(f"taylor:{n}")
    half = sympy.series(sympy.exp(z / 2), z, 0, n + 1).removeO()
    assert same(ratio(tn), half.subs(z, -z) / half)


def test_identities():
    assert same(ratio(approximant("chain:4*pade:1")), ((1 - z / 8) / (1 + z / 8)) ** 4)
    assert same(ratio(approximant("chain:3*taylor0:2")), 1 / (1 + z / 3 + z**2 / 18) ** 3)
    assert same(ratio(approximant("taylor0:1")), ratio(approximant("product0:1")))
    for s in ["taylor:1", "product:1"]:
        assert same(ratio(approximant(s)), ratio(approximant("pade:1")))
    nested = approximant("chain:2*chain:3*pade:1")
    assert nested.spec == "chain:6*pade:1" and nested.links[1] == 6
    assert approximant("pade:0,2").order == 2


def test_spec_normalisation_and_cache():
    assert approximant("  PADE:4 ") is approximant("pade:4")
    assert approximant("pade:3,3").spec == "pade:3"
    a = approximant("chain:4*pade:1")
    link, k = a.links
    assert (link.spec, k) == ("pade:1", 4) and a.family == "chain" and a.order == 4
    assert approximant("pade:2").links == (approximant("pade:2"), 1)
    assert "pade:2" in repr(approximant("pade:2"))
    with pytest.raises(AttributeError):
        a.order = 3
    with pytest.raises(ValueError):
        a.poles[0] = 0
    assert set(FAMILIES) >= {"pade", "taylor", "taylor0", "product", "product0", "chain"}


@pytest.mark.parametrize("bad", ["pade:0", "pade:3,2", "foo:1", "chain:0*pade:1", "pade:", "chain:2*",
                                 "pade:41", "chain:100*pade:8", "taylor0:-1", ""])
def test_bad_specs(bad):
    with pytest.raises(SpecError) as info:
        approximant(bad)
    assert repr(bad) in str(info.value)
    assert "pade:m,n" in str(info.value)
    assert isinstance(info.value, ValueError)


# --- stability ---------------------------------------------------------------

def numpy_stable(a):
    link, _ = a.links
    return bool(np.all(np.roots(link.den[::-1]).real < 0))


@pytest.mark.parametrize("n", range(1, 9))
def test_taylor0_stability(n):
    a = approximant(f"taylor0:{n}")
    assert a.is_stable == (n <= 4) == numpy_stable(a)


@pytest.mark.parametrize("s", ["pade:6", "pade:2,7", "product:5", "product0:6", "taylor:4", "taylor:5",
                               "chain:5*taylor0:6", "chain:3*product:3"])
def test_stability_matches_roots(s):
    a = approximant(s)
    assert a.is_stable == numpy_stable(a)
    assert a.is_stable == bool(np.all(a.poles.real < 0))


def test_check_stable_warns():
    with pytest.warns(UnstableApproximantWarning, match="d_gg.*taylor0:6"):
        assert approximant("taylor0:6").check_stable("d_gg") is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert approximant("pade:4").check_stable("d1") is True


def test_poles_of_chain():
    a = approximant("chain:3*pade:2")
    p = approximant("pade:2").poles
    np.testing.assert_allclose(np.sort_complex(a.poles), np.sort_complex(np.tile(3 * p, 3)))
    np.testing.assert_allclose(np.sort_complex(p), np.sort_complex(np.roots([1 / 12, 1 / 2, 1])))


# --- responses and errors ----------------------------------------------------

def test_response_against_polynomials():
    wt = np.linspace(0, 6, 101)
    for s in ["pade:3", "product0:4", "pade:1,3", "chain:4*taylor0:2"]:
        a = approximant(s)
        ref = np.polyval(a.num[::-1], 1j * wt) / np.polyval(a.den[::-1], 1j * wt)
        np.testing.assert_allclose(a.response(wt), ref, rtol=1e-12, atol=1e-14)
        ph = np.unwrap(np.angle(ref)) + wt
        np.testing.assert_allclose(a.phase_error(wt, deg=False), ph, atol=1e-10)


@pytest.mark.parametrize("s", ["pade:4", "taylor:3", "product:5", "chain:6*pade:2"])
def test_all_pass_no_amplitude_error(s):
    assert approximant(s).errors(8.0)[0] < 1e-12


def test_errors_decrease_with_order():
    for fam in ["pade", "product", "product0"]:
        phase = [approximant(f"{fam}:{n}").errors(2.0)[1] for n in range(1, 6)]
        assert all(b < a for a, b in zip(phase, phase[1:])), (fam, phase)
    chain = [approximant(f"chain:{k}*pade:1").errors(3.0)[1] for k in (1, 2, 4, 8)]
    assert all(b < a for a, b in zip(chain, chain[1:]))


def test_high_order_response_is_accurate():
    # pade:20 matches exp(-j wt) far beyond double-precision polynomial evaluation limits
    wt = np.linspace(0, 20, 201)
    np.testing.assert_allclose(approximant("pade:20").response(wt), np.exp(-1j * wt), atol=1e-9)


# --- realisation ---------------------------------------------------------------

def ss_response(A, B, C, D, wt):
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D)[0, 0] for w in wt])


@pytest.mark.parametrize("s", ["pade:8", "chain:10*pade:2", "product:6", "pade:2,5", "product0:5",
                               "chain:2*taylor0:3"])
def test_realization_reproduces_response(s):
    a = approximant(s)
    A, B, C, D = a.realization()
    assert A.shape == (a.order, a.order) and B.shape == (a.order, 1)
    assert C.shape == (1, a.order) and D.shape == (1, 1)
    wt = np.linspace(0, 15, 31)
    np.testing.assert_allclose(ss_response(A, B, C, D, wt), a.response(wt), atol=1e-10)
    if a.links[1] == 1:
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(a.poles),
                                   rtol=1e-9)
    else:  # k-fold repeated poles: eigenvalues are only eps**(1/k) accurate, their sum is exact
        np.testing.assert_allclose(np.trace(A), np.sum(a.poles).real, rtol=1e-12)


def test_realization_condition():
    a = approximant("chain:20*pade:1")
    A = a.realization()[0]
    d = a.den  # companion form of the expanded denominator, for comparison
    n = len(d) - 1
    comp = np.zeros((n, n))
    comp[0, :] = -d[-2::-1] / d[-1]
    comp[1:, :-1] = np.eye(n - 1)
    assert np.linalg.cond(A) < 1e4
    assert np.linalg.cond(comp) > 1e30
    assert np.all(np.triu(A, 1) == 0)  # links in series: lower triangular


# --- selection -------------------------------------------------------------------

LPRE_TAUS = [0.0049, 0.011, 0.032, 0.0019, 0.0023]


def independent_errors(spec, wt_max):
    a = approximant(spec)
    wt = np.linspace(0, wt_max, 4001)
    w = np.polyval(a.num[::-1], 1j * wt) / np.polyval(a.den[::-1], 1j * wt)
    return np.max(np.abs(np.abs(w) - 1)), np.degrees(np.max(np.abs(np.unwrap(np.angle(w)) + wt)))


def test_select_lpre_delays():
    f_max = 50.0
    chosen = select(LPRE_TAUS, f_max, phase_tol=10.0)
    assert len(chosen) == 5
    for tau, spec in zip(LPRE_TAUS, chosen):
        wt_max = 2 * np.pi * f_max * tau
        dA, dphi = independent_errors(spec, wt_max)
        assert approximant(spec).is_stable
        assert dA <= 0.05 and dphi <= 10.0 + 1e-6, (tau, spec)
        order = approximant(spec).order
        for c in DEFAULT_CANDIDATES:
            ac = approximant(c)
            if ac.order < order and ac.is_stable:
                cA, cphi = ac.errors(wt_max)
                assert not (cA <= 0.05 and cphi <= 10.0), (tau, spec, c)
    assert chosen[2] != chosen[3]  # the longest delay needs more states than the shortest


def test_select_failure_message():
    with pytest.raises(SpecError, match="phase_tol"):
        select([0.032], 50.0, phase_tol=1.0, candidates=["pade:1", "pade:2"])
    with pytest.raises(SpecError, match="amp_tol"):
        select([0.032], 50.0, amp_tol=0.01, candidates=["taylor0:1", "product0:2"])
    with pytest.raises(ValueError):
        select([-1.0], 50.0)


def test_error_table():
    rows = error_table(["pade:1", "taylor0:6"], 1.0)
    assert [r["spec"] for r in rows] == ["pade:1", "taylor0:6"]
    assert rows[0]["order"] == 1 and rows[0]["stable"] and not rows[1]["stable"]
    assert rows[0]["max_dA"] < 1e-12 and 4.0 < rows[0]["max_dphi_deg"] < 4.3
    assert isinstance(approximant("pade:1"), Approximant)

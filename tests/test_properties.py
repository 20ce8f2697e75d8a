"""Property tests (hypothesis): approximant specs, exact spectra, steady states of random models.

References are written here, independent of the library:

* approximant coefficients: Padé by solving the order conditions of
  den·e^{−z} − num = O(z^{m+n+1}) in exact rationals, Taylor forms by sympy
  series, product forms from the truncated infinite products of
  eq. (12) (checked against the paper's Table 1–2 entries), chains as the
  power W(z/k)^k expanded;
* spectrum: an argument-principle count of det(λI − A₀ − Σ b_k c_kᵀ e^{−λτ_k})
  along a finely sampled rectangle (numpy only), and Lambert W for the
  scalar equation x' = a x + b x(t − τ);
* steady states: the right-hand side re-evaluated in numpy, and its Jacobian
  by central differences.

The number of examples each property ran is printed at the end of the
module (``pytest -s``) and counted in ``RUN``.

The examples are drawn from a fixed seed (``derandomize``), so ``make test``
and CI run the same cases on every machine and a failure reproduces. ``make
explore`` (``LPRE_SYM_EXPLORE=1``) draws fresh random cases instead, to look
for new failures; a case it finds becomes an ``@example`` here.
"""

import functools
import math
import os
import re
import warnings
from collections import Counter

import casadi as ca
import numpy as np
import pytest
import sympy
from hypothesis import HealthCheck, Phase, assume, given, note, settings
from hypothesis import strategies as st

import lpre_sym as ls
from lpre_sym.errors import LpreError, SpecError

RUN = Counter()
EXPLORE = bool(os.environ.get("LPRE_SYM_EXPLORE"))
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=not EXPLORE)


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\nproperty examples run: " + ", ".join(f"{k}={v}" for k, v in sorted(RUN.items())))


approximants = pytest.importorskip("lpre_sym.delays.approximants")

Z = sympy.Symbol("z")


# ---------------------------------------------------------------------------
# approximant specs
# ---------------------------------------------------------------------------

def _pade_reference(m, n):
    """(num, den) of P_{m,n}: den·e^{−z} − num = O(z^{m+n+1}), den(0) = 1, exact rationals."""
    a = sympy.symbols(f"a1:{n + 1}")
    b = sympy.symbols(f"b0:{m + 1}")
    den = 1 + sum(a[k - 1] * Z ** k for k in range(1, n + 1))
    num = sum(b[k] * Z ** k for k in range(m + 1))
    series = sympy.series(sympy.exp(-Z), Z, 0, m + n + 1).removeO()
    resid = sympy.expand(den * series - num)
    eqs = [resid.coeff(Z, k) for k in range(m + n + 1)]
    sol = sympy.solve(eqs, list(a) + list(b), dict=True)[0]
    return sympy.expand(num.subs(sol)), sympy.expand(den.subs(sol))


def _trunc(expr, n):
    return sympy.series(expr, Z, 0, n + 1).removeO()


def _product_E(z, n):
    """Truncated eq. (12): n = 2k_c (k_c > k_s = k_c - 1) or n = 2k_s + 1 (k_c = k_s)."""
    kc, ks = (n // 2, n // 2 - 1) if n % 2 == 0 else ((n - 1) // 2, (n - 1) // 2)
    ch = sympy.prod([1 + (2 * z) ** 2 / ((2 * i - 1) ** 2 * sympy.pi ** 2) for i in range(1, kc + 1)])
    sh = sympy.prod([1 + z ** 2 / (i ** 2 * sympy.pi ** 2) for i in range(1, ks + 1)])
    return ch + z * sh


@functools.lru_cache(maxsize=None)
def _link_reference(family, m, n):
    if family == "pade":
        return _pade_reference(m, n)
    if family == "taylor":
        return _trunc(sympy.exp(-Z / 2), n), _trunc(sympy.exp(Z / 2), n)
    if family == "taylor0":
        return sympy.Integer(1), _trunc(sympy.exp(Z), n)
    if family == "product":
        return _product_E(-Z / 2, n), _product_E(Z / 2, n)
    if family == "product0":
        return sympy.Integer(1), _product_E(Z, n)
    raise AssertionError(family)


@functools.lru_cache(maxsize=None)
def _reference(link, k):
    """Ascending float coefficients of num and den of the spec, den[0] = 1."""
    num, den = _link_reference(*link)
    num = sympy.expand(num.subs(Z, Z / k) ** k)
    den = sympy.expand(den.subs(Z, Z / k) ** k)
    pn, pd = sympy.Poly(num, Z), sympy.Poly(den, Z)
    c0 = pd.coeff_monomial(1)
    asc = lambda p: np.array([float(sympy.N(c / c0, 30)) for c in reversed(p.all_coeffs())])  # noqa: E731
    return asc(pn), asc(pd), pd


def test_product_reference_matches_the_papers_tables():
    pi2 = math.pi ** 2
    _, d2 = _link_reference("product0", 0, 2)
    _, d4 = _link_reference("product0", 0, 4)
    n2, _ = _link_reference("product", 2, 2)
    assert np.allclose([float(c) for c in reversed(sympy.Poly(sympy.expand(d2), Z).all_coeffs())],
                       [1, 1, 4 / pi2])
    assert np.allclose([float(c) for c in reversed(sympy.Poly(sympy.expand(d4), Z).all_coeffs())],
                       [1, 1, 40 / (9 * pi2), 1 / pi2, 16 / (9 * pi2 ** 2)])
    # (z^2 - 0.5 pi^2 z + pi^2) / (...), normalised to a constant term of 1
    assert np.allclose([float(c) for c in reversed(sympy.Poly(sympy.expand(n2), Z).all_coeffs())],
                       [1, -0.5, 1 / pi2])
    num, den = _pade_reference(2, 2)
    assert sympy.simplify(num * 12 - (Z ** 2 - 6 * Z + 12)) == 0 and sympy.simplify(den * 12 - (Z ** 2 + 6 * Z + 12)) == 0


FAMILIES = ("pade", "taylor", "taylor0", "product", "product0")


@st.composite
def links(draw):
    family = draw(st.sampled_from(FAMILIES))
    n = draw(st.integers(1, 7))
    if family == "pade":
        m = draw(st.integers(0, n))
        spec = f"pade:{n}" if m == n and draw(st.booleans()) else f"pade:{m},{n}"
    else:
        m = 0 if family.endswith("0") else n
        spec = f"{family}:{n}"
    return spec, (family, m, n)


@st.composite
def valid_specs(draw):
    spec, link = draw(links())
    k = 1
    for _ in range(draw(st.integers(0, 2))):  # nested chains multiply
        j = draw(st.integers(1, 4))
        spec, k = f"chain:{j}*{spec}", k * j
    assume(k * link[2] <= 20)
    return spec, link, k


def _hurwitz(den_poly):
    roots = np.roots([float(sympy.N(c, 30)) for c in den_poly.all_coeffs()])
    return bool(np.all(roots.real < 0))


@settings(max_examples=60, **SETTINGS)
@given(valid_specs())
def test_valid_spec_agrees_with_its_derivation(case):
    RUN["approximant_valid"] += 1
    spec, link, k = case
    a = approximants.approximant(spec)
    num, den, den_poly = _reference(link, k)
    note(f"{spec}: num={num}, den={den}")
    assert a.order == link[2] * k == len(den) - 1
    assert np.allclose(a.num, num, rtol=1e-11, atol=0) and len(a.num) == len(num)
    assert np.allclose(a.den, den, rtol=1e-11, atol=0) and a.den[0] == 1.0
    link_den = sympy.Poly(_link_reference(*link)[1], Z)
    assert a.is_stable == _hurwitz(link_den)
    wt = np.array([0.0, 0.3, 1.0, 2.5])
    z = 1j * wt
    ref = np.polyval(num[::-1], z) / np.polyval(den[::-1], z)
    assert np.allclose(a.response(wt), ref, rtol=1e-9, atol=1e-12)
    if a.is_stable:
        A, B, C, D = (np.asarray(v, float) for v in a.realization())
        assert np.all(np.linalg.eigvals(A).real < 0)
        w = 0.7
        g = (C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D)[0, 0]
        assert abs(g - np.polyval(num[::-1], 1j * w) / np.polyval(den[::-1], 1j * w)) < 1e-8


# an independent acceptor of the spec grammar of lpre_sym.approximant (with the documented limits)
MAX_DEGREE, MAX_ORDER = approximants.MAX_DEGREE, approximants.MAX_ORDER


def _accepts(spec):
    k = 1
    while True:
        mc = re.fullmatch(r"chain:(\d+)\*(.+)", spec)
        if not mc:
            break
        k *= int(mc.group(1))
        if int(mc.group(1)) < 1 or int(mc.group(1)) > MAX_ORDER:
            return False
        spec = mc.group(2)
    mp = re.fullmatch(r"pade:(\d+)(?:,(\d+))?", spec)
    ms = re.fullmatch(r"(taylor|taylor0|product|product0):(\d+)", spec)
    if mp:
        m, n = (int(mp.group(1)), int(mp.group(1))) if mp.group(2) is None else (int(mp.group(1)), int(mp.group(2)))
        if m > n:
            return False
    elif ms:
        n = int(ms.group(2))
    else:
        return False
    return 1 <= n <= MAX_DEGREE and k * n <= MAX_ORDER


TOKENS = ["pade", "taylor", "taylor0", "product", "product0", "chain", ":", ",", "*", "0", "1", "2", "3",
          "7", "40", "41", "400", "-1", " ", "x", "é", "pad", ".5", "e3"]
spec_like = st.lists(st.sampled_from(TOKENS), min_size=1, max_size=8).map("".join)


@settings(max_examples=300, **SETTINGS)
@given(st.one_of(spec_like, st.text(max_size=12)))
def test_any_string_is_a_spec_or_a_spec_error(text):
    RUN["approximant_strings"] += 1
    norm = re.sub(r"\s+", "", text).lower()
    try:
        a = approximants.approximant(text)
    except SpecError as exc:
        msg = str(exc)
        assert isinstance(exc, ValueError) and "valid forms" in msg
        assert repr(norm) in msg or repr(text) in msg  # the message repeats the spec
        assert not _accepts(norm), f"{text!r} is valid but was rejected: {msg}"
        return
    assert _accepts(norm), f"{text!r} was accepted"
    assert a.order >= 1


# ---------------------------------------------------------------------------
# exact spectrum of random linear delay systems
# ---------------------------------------------------------------------------

spectrum = pytest.importorskip("lpre_sym.analysis.spectrum")


def _delay_model(A0, bs, cs, taus):
    """x' = A0 x + Σ_k b_k d_k,  d_k = (c_k·x)(t − τ_k)."""
    n = A0.shape[0]
    m = ls.Model("rnd")
    x = [m.state(f"x{i}", 0.0) for i in range(n)]
    X = ca.vertcat(*x)
    ds = [m.delay(ca.dot(ca.DM(c), X), tau, name=f"d{k}") for k, (c, tau) in enumerate(zip(cs, taus))]
    for i in range(n):
        rhs = ca.dot(ca.DM(A0[i]), X) + sum(b[i] * d for b, d in zip(bs, ds))
        m.ode(x[i], rhs)
    return m


def _char_det(lam, A0, bs, cs, taus):
    lam = np.asarray(lam, complex)
    n = A0.shape[0]
    M = lam[:, None, None] * np.eye(n) - A0[None]
    for b, c, tau in zip(bs, cs, taus):
        M = M - np.exp(-lam * tau)[:, None, None] * np.outer(b, c)[None]
    return np.linalg.det(M)


def _winding(F, corners, n0=4000, max_n=256_000):
    """Argument-principle count along the closed polygon ``corners``; None if unresolved."""
    n = n0
    while n <= max_n:
        pts = []
        for a, b in zip(corners, corners[1:] + corners[:1]):
            pts.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False))
        pts = np.concatenate(pts + [corners[:1]])
        val = F(pts)
        if np.any(val == 0) or not np.all(np.isfinite(val)):
            return None
        dphi = np.angle(val[1:] / val[:-1])
        if np.max(np.abs(dphi)) < 0.5:
            w = np.sum(dphi) / (2 * np.pi)
            return int(round(w)) if abs(w - round(w)) < 1e-3 else None
        n *= 4
    return None


@st.composite
def delay_systems(draw):
    n = draw(st.integers(1, 4))
    nd = draw(st.integers(1, 3))
    val = st.floats(-3.0, 3.0, allow_nan=False).map(lambda v: round(v, 3))
    A0 = np.array(draw(st.lists(val, min_size=n * n, max_size=n * n)), float).reshape(n, n)
    shift = draw(st.sampled_from([-2.0, 0.0, 1.0]))  # mixes stable and unstable systems
    A0 = A0 + shift * np.eye(n)
    bs = [np.array(draw(st.lists(val, min_size=n, max_size=n))) for _ in range(nd)]
    cs = [np.array(draw(st.lists(val, min_size=n, max_size=n))) for _ in range(nd)]
    taus = [draw(st.floats(0.1, 1.0).map(lambda v: round(v, 3))) for _ in range(nd)]
    return A0, bs, cs, taus


@settings(max_examples=50, **SETTINGS)
@given(delay_systems(), st.floats(0.3, 1.5), st.floats(-4.0, -1.0))
def test_exact_spectrum_matches_an_argument_principle_count(sysm, f_max, re_min):
    A0, bs, cs, taus = sysm
    f_max, re_min = round(f_max, 3), round(re_min, 3)
    # no root lies right of ||A0|| + Σ ||b c^T||: a right edge with nothing beyond it
    re_max = float(np.linalg.norm(A0, 2) + sum(np.linalg.norm(b) * np.linalg.norm(c) for b, c in zip(bs, cs))) + 0.5
    w = 2 * np.pi * f_max
    m = _delay_model(A0, bs, cs, taus)
    roots = spectrum.exact_spectrum(m, f_max=f_max, re_min=re_min, re_max=re_max)
    F = lambda lam: _char_det(lam, A0, bs, cs, taus)  # noqa: E731
    count = _winding(F, [complex(re_min, -w), complex(re_max, -w), complex(re_max, w), complex(re_min, w)])
    assume(count is not None)  # a root on the rectangle: the count is ill-posed there
    near_edge = np.any(np.abs(roots.real - re_min) < 1e-6) or np.any(np.abs(roots.imag - w) < 1e-6)
    assume(not near_edge)
    RUN["spectrum_count"] += 1
    RUN["spectrum_unstable" if np.any(roots.real > 0) else "spectrum_stable"] += 1
    found = int(np.sum(np.where(roots.imag > 0, 2, 1)))
    note(f"A0={A0.tolist()}, b={bs}, c={cs}, tau={taus}, roots={roots}, count={count}")
    assert found == count
    assert np.all(roots.imag >= 0) and np.all(roots.imag <= w) and np.all(roots.real >= re_min)
    # each returned root is a root of the characteristic function written here
    if roots.size:
        n = A0.shape[0]
        M = roots[:, None, None] * np.eye(n) - A0[None]
        for b, c, tau in zip(bs, cs, taus):
            M = M - np.exp(-roots * tau)[:, None, None] * np.outer(b, c)[None]
        sv = np.linalg.svd(M, compute_uv=False)
        assert np.all(sv[:, -1] <= 1e-7 * np.maximum(1.0, sv[:, 0]))


@settings(max_examples=40, **SETTINGS)
@given(st.floats(-3.0, 2.0), st.floats(0.2, 4.0), st.booleans(), st.floats(0.1, 1.0), st.floats(0.5, 2.0))
def test_scalar_spectrum_is_lambert_w(a, bmag, bneg, tau, f_max):
    """x' = a x + b x(t − τ): λ = a + W_k(b τ e^{−aτ}) / τ over the branches k."""
    from scipy.special import lambertw
    a, tau, f_max = round(a, 3), round(tau, 3), round(f_max, 3)
    b = -round(bmag, 3) if bneg else round(bmag, 3)
    re_min = -6.0
    m = ls.Model("lw")
    x = m.state("x", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d"))
    roots = spectrum.exact_spectrum(m, f_max=f_max, re_min=re_min)
    w = 2 * np.pi * f_max
    arg = b * tau * np.exp(-a * tau)
    # at the branch point arg = -1/e the root a - 1/τ is double and W is ill-conditioned there
    assume(abs(arg + math.exp(-1)) > 1e-6)
    ref = np.array([a + lambertw(arg, k) / tau for k in range(-60, 61)])
    ref = ref[(ref.imag >= -1e-12)]
    ref = np.where(np.abs(ref.imag) < 1e-10, ref.real + 0j, ref)
    margin = 1e-6
    inside = ref[(ref.real > re_min + margin) & (ref.imag < w - margin)]
    boundary = ref[(np.abs(ref.real - re_min) <= margin) | (np.abs(ref.imag - w) <= margin)]
    assume(boundary.size == 0)
    RUN["spectrum_lambert"] += 1
    note(f"a={a}, b={b}, tau={tau}, roots={roots}, lambert={np.sort_complex(inside)}")
    assert roots.size == inside.size
    for r in inside:
        assert np.min(np.abs(roots - r)) <= 1e-8 * max(1.0, abs(r))


# ---------------------------------------------------------------------------
# random small nonlinear models: steady state, then linearisation
# ---------------------------------------------------------------------------

coef = st.floats(-2.0, 2.0, allow_nan=False).map(lambda v: round(v, 2))


@st.composite
def nonlinear_models(draw):
    n = draw(st.integers(1, 3))
    terms = []
    for i in range(n):
        c0 = draw(coef)
        lin = [draw(coef) for _ in range(n)]
        lin[i] = lin[i] - draw(st.floats(0.0, 2.0).map(lambda v: round(v, 2)))  # some self-damping
        quad = [draw(coef) for _ in range(n)]
        e = (draw(coef), draw(st.integers(0, n - 1)), draw(st.floats(-3, 3).map(lambda v: round(v, 2))))
        terms.append((c0, lin, quad, e))
    start = [draw(st.floats(-2.0, 2.0).map(lambda v: round(v, 2))) for _ in range(n)]
    alg = draw(st.booleans())
    return n, terms, start, alg


def _rhs_numpy(n, terms, x):
    out = []
    for c0, lin, quad, (ce, j, s) in terms:
        out.append(c0 + sum(lin[k] * x[k] + quad[k] * x[k] ** 2 for k in range(n)) + _exp_term(ce, s, x[j], np.exp))
    return np.array(out)


def _exp_term(ce, s, xj, exp):
    """c e^{s x_j}, and no term at all when c = 0 (as CasADi folds 0·e^{…}): e^{s x_j} may overflow at a
    legitimate root where the term is absent."""
    return ce * exp(s * xj) if ce != 0 else 0.0


def _build_nonlinear(n, terms, start, alg):
    """x' = c0 + L x + Q x² + c e^{s x_j}; with alg, x_0 enters through z with z + z³/10 = x_0 + x_0³/10."""
    m = ls.Model("nl")
    xs = [m.state(f"x{i}", start[i]) for i in range(n)]
    if alg:
        z = m.algebraic("z", start[0])
        m.alg(z + 0.1 * z ** 3 - xs[0] - 0.1 * xs[0] ** 3, name="zdef")  # z = x0 (monotone), implicitly
    for i, (c0, lin, quad, (ce, j, s)) in enumerate(terms):
        v = [z if (alg and k == 0) else xs[k] for k in range(n)]
        rhs = c0 + sum(lin[k] * v[k] + quad[k] * v[k] ** 2 for k in range(n)) + _exp_term(ce, s, v[j], ca.exp)
        m.ode(xs[i], rhs)
    return m


def _reference_root(n, terms, start):
    """A root from the same start by MINPACK's hybrid method (scipy), or None: the judge of "solvable"."""
    from scipy.optimize import root
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        sol = root(lambda x: _rhs_numpy(n, terms, x), np.array(start, dtype=float), method="hybr")
        f = _rhs_numpy(n, terms, sol.x)
    if sol.success and np.all(np.isfinite(f)) and np.max(np.abs(f)) <= 1e-9 * (1 + np.abs(sol.x).max() ** 2):
        return sol.x
    return None


def _solve_one(case):
    """Solve one random model: the operating point, or None after one of our errors (anything else fails)."""
    n, terms, start, alg = case
    m = _build_nonlinear(n, terms, start, alg)
    RUN["nonlinear"] += 1
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # numpy overflow noise is a leak too
            op = ls.steady_state(m)
            lin = ls.linearize(m, op)
    except LpreError as exc:
        RUN["nonlinear_lpre_error"] += 1
        assert str(exc)
        return None
    except Exception as exc:  # noqa: BLE001 - anything else is the bug this test looks for
        pytest.fail(f"{type(exc).__module__}.{type(exc).__name__} escaped: {exc}")
    RUN["nonlinear_solved"] += 1
    x = np.array([op[f"x{i}"] for i in range(n)])
    f = _rhs_numpy(n, terms, x)
    assert np.all(np.isfinite(f)), (x, f)  # so no exponential present overflows below
    scale = 1.0 + np.abs(x).max() ** 2 + sum(abs(_exp_term(ce, s, x[j], math.exp)) for *_, (ce, j, s) in terms)
    assert np.max(np.abs(f)) <= 1e-7 * scale, (x, f)
    assert np.all(np.isfinite(lin.A)) and lin.A.shape == (n, n)
    h = 1e-6 * (1 + np.abs(x))
    J = np.column_stack([(_rhs_numpy(n, terms, x + h[k] * np.eye(n)[k]) - _rhs_numpy(n, terms, x - h[k] * np.eye(n)[k]))
                         / (2 * h[k]) for k in range(n)])
    assert np.allclose(lin.A, J, rtol=1e-5, atol=1e-6 * (1 + np.abs(J).max()))
    if alg:
        assert abs(op["z"] - x[0]) <= 1e-8 * (1 + abs(x[0]))
    return op


@settings(max_examples=5, phases=[Phase.explicit, Phase.reuse, Phase.generate], **SETTINGS)  # no shrinking
@given(st.lists(nonlinear_models(), min_size=10, max_size=10))
def test_random_nonlinear_models_solve_or_raise_our_error(cases):
    # each model: solved correctly, or one of our errors; and of the models that scipy's hybrid
    # method solves from the same start ("solvable"), we must solve most
    solvable = solved = 0
    for case in cases:
        op = _solve_one(case)
        if _reference_root(*case[:3]) is not None:
            solvable += 1
            solved += op is not None
    RUN["nonlinear_solvable"] += solvable
    RUN["nonlinear_solvable_solved"] += solved
    note(f"solved {solved} of {solvable} solvable models")
    # per batch of ten, most (a batch can draw several hard ones); over the whole run, see below
    assert 2 * solved >= solvable, f"solved only {solved} of {solvable} models that scipy solves"


def test_nonlinear_root_where_an_absent_exponential_would_overflow():
    """Found by a random run in CI: the third equation's e^{1.97 x_2} has coefficient 0 and the root has
    x_2 ≈ 1948, where e^{1.97 x_2} overflows; the model has no such term, and the check must not add it."""
    case = (3, [(1.78, [-0.02, 0.0, 1.56], [1.12, 0.5, 0.01], (-0.7, 2, 0.01)),
                (0.39, [-0.28, -2.66, 0.0], [0.03, 0.0, -1.39], (-1.96, 0, 1.89)),
                (-0.0, [0.0, -0.17, -0.17], [0.0, 0.58, -1.37], (-0.0, 2, 1.97))], [2.0, 0.18, 0.0], False)
    op = _solve_one(case)
    assert op is not None and op["x2"] > 1000


def test_random_nonlinear_models_mostly_solved_over_the_run():
    """Over every batch drawn above (50 models): at least 80 % of the solvable ones solved."""
    total, ok = RUN["nonlinear_solvable"], RUN["nonlinear_solvable_solved"]
    if total < 10:
        pytest.skip("run with the batch test above (it counts the models)")
    assert ok >= 0.8 * total, f"solved {ok} of {total} models that scipy solves"

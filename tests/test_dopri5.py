"""Dormand–Prince 5(4) (``"dopri5"``, ``"dopri5-adaptive"``): exact coefficients, the pair against SciPy, and
the global error against ``rtol`` on Hutchinson's delay equation, Merson's and Bogacki–Shampine's measured
the same way.

References, none of them lpre_sym's code:

* the order conditions of every rooted tree up to order 5, generated here and evaluated in exact rational
  arithmetic (:class:`fractions.Fraction`), on the coefficients kept as rationals;
* SciPy's RK45 (the same pair: its coefficient arrays, its fixed steps, its adaptive run) and DOP853;
* Hutchinson's equation ``x'(t) = r x(t) (1 - x(t - τ))`` with a constant past, by the method of steps
  with SciPy's DOP853 (rtol = atol = 1e-13) on each interval ``[kτ, (k+1)τ]``, the dense output of the
  earlier intervals giving ``x(t - τ)``.

The measure is ``|x - x_ref| / (rtol (1 + |x_ref|))`` with ``atol = rtol·1e-2``, at ``t_end`` and at every
accepted step. Run as a script it prints the table of that ratio for the three pairs::

    .venv/bin/python tests/test_dopri5.py
"""

import math
import sys
from fractions import Fraction
from itertools import combinations_with_replacement
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import KroghInterpolator

if __name__ == "__main__":   # (run as a script from the repository's root)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import lpre_sym as ls
from lpre_sym.integrate import dde_adaptive
from lpre_sym.integrate.history import DenseHistory
from lpre_sym.integrate.integrators import integrator, integrator_names
from lpre_sym.integrate.registry import pair_names, runge_kutta_names
from lpre_sym.integrate.tableaux import EXACT
from tests.test_dde import _need_cc, _same_run

#: The tolerances of the promise, and the tighter one where Merson's drift shows most.
RTOLS = (1e-4, 1e-6, 1e-8, 1e-10)
TIGHT = 1e-12
#: Hutchinson's equation: r, τ, the constant past (= the start value), t_end.
HUTCHINSON = dict(r=1.5, tau=1.0, x0=0.5, t_end=20.0)


# ---------------------------------------------------------------------------------------------------------------
# exact coefficients
# ---------------------------------------------------------------------------------------------------------------

def rooted_trees(max_order):
    """Every rooted tree up to ``max_order``, as the sorted tuple of its subtrees (a leaf is ``()``)."""
    by_order = {1: [()]}
    for n in range(2, max_order + 1):
        pool = [t for k in range(1, n) for t in by_order[k]]
        found = set()
        for m in range(1, n):
            for kids in combinations_with_replacement(range(len(pool)), m):
                if sum(order(pool[i]) for i in kids) == n - 1:
                    found.add(tuple(sorted(pool[i] for i in kids)))
        by_order[n] = sorted(found)
    return [t for n in range(1, max_order + 1) for t in by_order[n]]


def order(tree):
    return 1 + sum(order(t) for t in tree)


def density(tree):
    """γ(t) = |t| Π γ(subtrees)."""
    return order(tree) * math.prod(density(t) for t in tree)


def weights(tree, A):
    """The stage vector of the tree's elementary weight: Π over subtrees of A·(their vector), 1 for a leaf."""
    s = len(A)
    g = [Fraction(1)] * s
    for t in tree:
        sub = weights(t, A)
        Asub = [sum((A[i][j] * sub[j] for j in range(s)), Fraction(0)) for i in range(s)]
        g = [g[i] * Asub[i] for i in range(s)]
    return g


def residuals(b, A, max_order):
    """``{tree: b·Φ(tree) - 1/γ(tree)}`` exactly."""
    return {t: sum((bi * gi for bi, gi in zip(b, weights(t, A))), Fraction(0)) - Fraction(1, density(t))
            for t in rooted_trees(max_order)}


def test_the_tree_generator_counts_the_trees():
    counts = [sum(1 for t in rooted_trees(5) if order(t) == n) for n in range(1, 6)]
    assert counts == [1, 1, 2, 4, 9]


def test_dopri5_coefficients_are_exact_rationals_of_orders_5_and_4():
    ex = EXACT["dopri5"]
    A, b, b_hat, c = ex["A"], ex["b"], ex["b_hat"], ex["c"]
    assert all(sum(row) == ci for row, ci in zip(A, c))                      # the nodes are the row sums
    assert list(A[-1][:-1]) == list(b[:-1]) and b[-1] == 0                  # FSAL: the last stage is f(x_next)
    assert all(r == 0 for r in residuals(b, A, 5).values())                 # order 5: all 17 trees
    emb = residuals(b_hat, A, 5)
    assert all(r == 0 for t, r in emb.items() if order(t) <= 4)             # the embedded one: order 4 ...
    assert any(r != 0 for t, r in emb.items() if order(t) == 5)             # ... and not 5
    # the float tableau is these rationals, and it states what they are
    tab = ls.method("dopri5")
    assert tab.order == 5 and tab.achieved_order == 5 and tab.error_order == 4 and tab.stages == 7
    np.testing.assert_array_equal(tab.A, np.array([[float(v) for v in row] for row in A]))
    np.testing.assert_array_equal(tab.b, [float(v) for v in b])
    np.testing.assert_array_equal(tab.b_hat, [float(v) for v in b_hat])
    np.testing.assert_array_equal(tab.c, [float(v) for v in c])


def test_dopri5_stability_polynomial_is_the_known_one():
    ex = EXACT["dopri5"]
    A, b = ex["A"], ex["b"]
    s = len(b)
    coeffs, v = [Fraction(1)], [Fraction(1)] * s
    for _ in range(s):
        coeffs.append(sum((bi * vi for bi, vi in zip(b, v)), Fraction(0)))
        v = [sum((A[i][j] * v[j] for j in range(s)), Fraction(0)) for i in range(s)]
    # R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 + z⁵/120 + z⁶/600 (Hairer–Nørsett–Wanner I, II.4; b7 = 0)
    known = [Fraction(1, math.factorial(k)) for k in range(6)] + [Fraction(1, 600), Fraction(0)]
    assert coeffs == known
    np.testing.assert_allclose(ls.method("dopri5").stability_polynomial, [float(q) for q in known[:-1]],
                               rtol=1e-15, atol=0)


def test_dopri5_continuous_extension_has_order_4_and_ends_at_b():
    ex = EXACT["dopri5"]
    A, b, D = ex["A"], ex["b"], ex["dense"]
    assert [sum(row) for row in D] == list(b)                                # b_i(1) = b_i
    for t in rooted_trees(4):                                               # Σ b_i(θ) Φ_i(t) = θ^|t| / γ(t)
        g = weights(t, A)
        for k in range(len(D[0])):
            got = sum((D[i][k] * g[i] for i in range(len(b))), Fraction(0))
            assert got == (Fraction(1, density(t)) if k + 1 == order(t) else 0), (t, k)
    tab = ls.method("dopri5")
    assert tab.dense_order == 4
    np.testing.assert_allclose(tab.dense_weights([0.0, 1.0]), [np.zeros(7), tab.b], atol=1e-15)


def test_dopri5_is_scipys_rk45_pair():
    from scipy.integrate._ivp.rk import RK45

    tab = ls.method("dopri5")
    np.testing.assert_array_equal(tab.A[:6, :5], RK45.A)
    np.testing.assert_array_equal(tab.b[:6], RK45.B)
    np.testing.assert_array_equal(tab.c[:6], RK45.C)
    np.testing.assert_allclose(tab.error_weights, -RK45.E, rtol=0, atol=1e-16)   # (SciPy: b_hat - b)
    np.testing.assert_array_equal(tab.dense, RK45.P)


def test_a_tableau_with_a_bad_continuous_extension_is_refused():
    with pytest.raises(ls.SpecError, match="continuous extension must give b"):
        ls.ButcherTableau("bad", A=[[0, 0], [0.5, 0]], b=[0, 1], dense=[[1, 0], [0, 0.5]])


# ---------------------------------------------------------------------------------------------------------------
# the registry and the step control
# ---------------------------------------------------------------------------------------------------------------

def test_dopri5_is_registered_fixed_step_and_adaptive():
    assert "dopri5" in runge_kutta_names() and "dopri5-adaptive" in pair_names()
    assert integrator("dopri5").family == "runge-kutta" and integrator("dopri5").supports("jit")
    pair = integrator("dopri5-adaptive")
    assert pair.family == "embedded-pair" and pair.order == 5 and pair.coefficients is ls.method("dopri5")
    assert "dopri5-adaptive" in integrator_names("error_control") and "dopri5-adaptive" in integrator_names("jit")


def test_the_step_exponent_is_one_over_the_estimate_order_plus_one():
    from lpre_sym.integrate.adaptive import _step_exponent

    assert _step_exponent(ls.method("dopri5")) == 1 / 5      # q = 4
    assert _step_exponent(ls.method("bs32")) == 1 / 3        # q = 2 (the embedded solution's order)
    assert _step_exponent(ls.method("merson")) == 1 / 5      # q = 4 as Merson states it (b_hat has order 3)
    grow = dde_adaptive._new_step_size
    assert grow(0.0, 0.1, 0.1, 0.2) == pytest.approx(0.5)                 # at most 5× when accepted
    assert grow(1e-30, 0.1, 0.1, 0.2) == pytest.approx(0.5)
    assert grow(0.5, 0.1, 0.1, 0.2) == pytest.approx(0.1 * 0.9 * 0.5 ** -0.2)
    assert grow(1e6, 0.1, 0.1, 0.2) == pytest.approx(0.01)               # rejected: cut at most to 1/10
    assert grow(math.inf, 0.1, 0.1, 0.2) == pytest.approx(0.02)          # non-finite: to 1/5


# ---------------------------------------------------------------------------------------------------------------
# ODEs against SciPy
# ---------------------------------------------------------------------------------------------------------------

def vdp():
    m = ls.Model("vdp")
    x = m.state("x", 2.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, (1 - x ** 2) * v - x)
    return m


def vdp_rhs(t, y):
    return [y[1], (1 - y[0] ** 2) * y[1] - y[0]]


def test_fixed_step_dopri5_takes_scipys_rk45_steps_and_has_order_5():
    h, T = 0.05, 2.0
    ours = ls.simulate(vdp(), T, method="dopri5", h=h)
    # RK45 with tolerances it always meets and its step capped at h: fixed steps of h
    sp = solve_ivp(vdp_rhs, (0, T), [2.0, 0.0], method="RK45", first_step=h, max_step=h, rtol=1e3, atol=1e3)
    assert sp.t.size == ours.t.size
    np.testing.assert_allclose(ours["x"], sp.y[0], rtol=1e-12, atol=1e-14)
    T = 10.0   # (at t = 2 the error's leading term nearly vanishes: the order would read high)
    ref = solve_ivp(vdp_rhs, (0, T), [2.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-13).y[0, -1]
    errs = [abs(ls.simulate(vdp(), T, method="dopri5", h=hh)["x"][-1] - ref) for hh in (0.05, 0.025)]
    assert abs(math.log2(errs[0] / errs[1]) - 5.0) < 0.5, errs


def test_adaptive_dopri5_on_an_ode_is_like_scipys_rk45():
    T = 10.0
    ref = solve_ivp(vdp_rhs, (0, T), [2.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    for rtol in RTOLS:
        r = ls.simulate(vdp(), T, method="dopri5-adaptive", h=0.01, rtol=rtol, atol=rtol * 1e-2)
        sp = solve_ivp(vdp_rhs, (0, T), [2.0, 0.0], method="RK45", rtol=rtol, atol=rtol * 1e-2)
        ours = np.abs(np.array([r["x"][-1], r["v"][-1]]) - ref) / (rtol * (1 + np.abs(ref)))
        assert ours.max() <= 10, (rtol, ours)
        assert r.cost["steps"] <= 1.5 * (sp.t.size - 1), (rtol, r.cost, sp.t.size - 1)


# ---------------------------------------------------------------------------------------------------------------
# Hutchinson's equation with an exact delay
# ---------------------------------------------------------------------------------------------------------------

def hutchinson(r, tau, x0, **_):
    m = ls.Model("hutchinson")
    x = m.state("x", x0)
    m.ode(x, r * x * (1 - m.delay(x, tau, name="lag")))
    return m


def hutchinson_reference(r, tau, x0, t_end):
    """X(t) on [-inf, t_end]: the method of steps with DOP853, interval [kτ, (k+1)τ] by interval."""
    sols = []

    def X(t):
        t = np.asarray(t, float)
        out = np.full(t.shape, float(x0))
        for k, so in enumerate(sols):
            m = (t > k * tau) & (t <= (k + 1) * tau)
            if np.any(m):
                out[m] = so.sol(t[m])[0]
        return out

    x, k = np.array([float(x0)]), 0
    while k * tau < t_end - 1e-12:
        so = solve_ivp(lambda t, y: r * y * (1 - X(t - tau)), (k * tau, min((k + 1) * tau, t_end)), x,
                       method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
        assert so.success
        sols.append(so)
        x, k = so.y[:, -1], k + 1
    return X


_REFS = {}


def reference(case=None):
    case = case or HUTCHINSON
    key = tuple(sorted(case.items()))
    if key not in _REFS:
        _REFS[key] = hutchinson_reference(case["r"], case["tau"], case["x0"], case["t_end"])
    return _REFS[key]


def ratios(method, rtols, case=None, **kw):
    """Per rtol ``(at t_end, the largest at an accepted step)`` of |x - x_ref| / (rtol (1 + |x_ref|)), and the
    accepted steps and right-hand-side evaluations."""
    case = case or HUTCHINSON
    X = reference(case)
    rows = []
    for rtol in rtols:
        res = ls.simulate(hutchinson(**case), case["t_end"], method=method, h=0.01, rtol=rtol, atol=rtol * 1e-2,
                          **kw)
        xr = X(res.t)
        e = np.abs(res["x"] - xr) / (rtol * (1 + np.abs(xr)))
        rows.append((float(e[-1]), float(e.max()), int(res.cost["steps"]), int(res.cost["rhs_evals"])))
    return rows


@pytest.mark.parametrize("case", [HUTCHINSON, dict(HUTCHINSON, r=1.2, x0=0.1)], ids=["r1.5", "r1.2"])
def test_dopri5_keeps_rtol_on_hutchinsons_equation(case):
    for rtol, (end, worst, _, _) in zip(RTOLS, ratios("dopri5-adaptive", RTOLS, case)):
        assert end <= 10 and worst <= 10, (rtol, end, worst)


def test_merson_does_not_keep_rtol_on_hutchinsons_equation():
    rows = ratios("merson-adaptive", RTOLS + (TIGHT,))
    worst = [w for _, w, _, _ in rows]
    assert max(worst) > 10, rows
    assert worst[-1] > 5 * worst[0], rows            # the drift from the tolerance as it tightens


def test_bs32_needs_many_times_the_steps_and_drifts_from_rtol():
    # measured: BS3(2) stays within 10x here, but its ratio grows as rtol tightens, at >10x the steps
    rows = ratios("bs32-adaptive", RTOLS)
    dp = ratios("dopri5-adaptive", RTOLS[-1:])
    assert rows[-1][1] > 2 * rows[0][1], rows
    assert rows[-1][2] > 10 * dp[0][2] and rows[-1][3] > 5 * dp[0][3], (rows, dp)   # steps, evaluations


def test_with_the_cubic_history_dopri5_would_not_keep_rtol(monkeypatch):
    # the quintic history with the steps' midpoints is what keeps the promise: without, the history's O(h^4)
    monkeypatch.setattr(dde_adaptive, "_midpoints", lambda s, tab: False)
    rows = ratios("dopri5-adaptive", RTOLS)
    assert max(end for end, _, _, _ in rows) > 30, rows


def test_the_continuous_extension_is_less_accurate_than_the_half_steps_quintic():
    # on the steps of a run, from the exact state with the exact history: DP5's continuous extension against
    # the quintic Hermite of the step's start, the half step's end and the step's end (the history's reads)
    case = HUTCHINSON
    X = reference(case)
    r, tau = case["r"], case["tau"]
    tab = ls.method("dopri5")

    def f(t, x):
        return r * x * (1 - float(X(t - tau)))

    th = np.linspace(0.0, 1.0, 21)
    for rtol in (1e-6, 1e-8):
        t = ls.simulate(hutchinson(**case), case["t_end"], method="dopri5-adaptive", h=0.01, rtol=rtol,
                        atol=rtol * 1e-2).t
        dense = quint = 0.0
        for a, h in zip(t[:-1], np.diff(t)):
            xa = float(X(a))
            st = ls.explicit_step(tab, f, a, xa, h, return_stages=True)
            exact = X(a + th * h)
            dense = max(dense, np.abs(xa + h * tab.dense_weights(th) @ np.array(st.stages) - exact).max())
            xm = ls.explicit_step(tab, f, a, xa, 0.5 * h)
            nodes = [a, a, a + h / 2, a + h / 2, a + h, a + h]
            vals = [xa, f(a, xa), xm, f(a + h / 2, xm), st.x_next, f(a + h, st.x_next)]
            quint = max(quint, np.abs(KroghInterpolator(nodes, vals)(a + th * h) - exact).max())
        assert dense > 3 * quint, (rtol, dense, quint)


def test_the_quintic_history_reads_the_hermite_quintic_of_each_step():
    # points (start, midpoint, end) per step; the reads against SciPy's Hermite (Krogh) interpolant
    f, df = (lambda t: np.sin(3 * t)), (lambda t: 3 * np.cos(3 * t))
    ends = np.array([0.0, 0.3, 0.5, 0.9])
    H = DenseHistory(1, 0.0, None, 4, 10.0, degree=5)   # (grows: more than 4 points)
    H.append(ends[:1], f(ends[:1])[:, None], df(ends[:1])[:, None])
    for a, b in zip(ends[:-1], ends[1:]):
        m = 0.5 * (a + b)
        H.append1(m, [f(m)], [df(m)], [df(m)], mid=True)
        H.append1(b, [f(b)], [df(b)], [df(b)])
    tq = np.linspace(0.0, 0.9, 91)
    v, dv = H(tq, np.zeros(tq.size, int))
    for a, b in zip(ends[:-1], ends[1:]):
        m = 0.5 * (a + b)
        K = KroghInterpolator([a, a, m, m, b, b], [f(a), df(a), f(m), df(m), f(b), df(b)])
        sel = (tq >= a) & (tq <= b)
        np.testing.assert_allclose(v[sel], K(tq[sel]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(dv[sel], K.derivative(tq[sel]), rtol=0, atol=1e-10)
    assert np.abs(v - f(tq)).max() < 2e-5


# ---------------------------------------------------------------------------------------------------------------
# compiled runs
# ---------------------------------------------------------------------------------------------------------------

def two_delays():
    """A short delay (the steps are at most it) and a long one (the history holds many steps): the C loop's
    history compacts and grows."""
    m = ls.Model("two_delays")
    x = m.state("x", 1.0)
    m.ode(x, -0.8 * m.delay(x, 0.05, name="short") + 0.3 * m.delay(x, 30.0, name="long") - 0.2 * x)
    return m


def test_jit_dopri5_takes_the_python_loops_steps_on_hutchinson(tmp_path, monkeypatch):
    _need_cc()
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    for rtol in (1e-6, 1e-10):
        kw = dict(method="dopri5-adaptive", h=0.01, rtol=rtol, atol=rtol * 1e-2)
        a = ls.simulate(hutchinson(**HUTCHINSON), HUTCHINSON["t_end"], **kw)
        b = ls.simulate(hutchinson(**HUTCHINSON), HUTCHINSON["t_end"], jit=True, **kw)
        _same_run(a, b)
        assert any("quintic Hermite history" in n for n in b.notes)


def test_jit_dopri5_history_compacts_and_grows_in_c(tmp_path, monkeypatch):
    _need_cc()
    import lpre_sym.integrate.dde_native as dde_native

    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    kw = dict(method="dopri5-adaptive", h=0.01, rtol=1e-8, atol=1e-10)
    a = ls.simulate(two_delays(), 80.0, **kw)
    b = ls.simulate(two_delays(), 80.0, jit=True, **kw)
    # > 1200 history points within the long delay: the store grows (1024 -> 2048); > 3000 in the run: the C
    # loop compacts it (keeping a midpoint's step start)
    assert a.cost["steps"] > 1500 and np.all(np.isfinite(a["x"]))
    _same_run(a, b)
    monkeypatch.setattr(dde_native, "_ADAPT_CHUNK", 37)   # the C loop resumes where it stopped
    _same_run(a, ls.simulate(two_delays(), 80.0, jit=True, **kw))


@pytest.mark.parametrize("case", ["mackey_glass", "dae_input", "dae_sampled_input", "t_out", "past"])
def test_jit_dopri5_on_the_delay_cases_of_test_dde(case, tmp_path, monkeypatch):
    import warnings

    from tests.test_dde import JIT_CASES

    _need_cc()
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    build, T, kw = JIT_CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = ls.simulate(build(), T, method="dopri5-adaptive", h=0.1, rtol=1e-8, atol=1e-10, **kw)
        b = ls.simulate(build(), T, method="dopri5-adaptive", h=0.1, rtol=1e-8, atol=1e-10, jit=True, **kw)
    _same_run(a, b)


def test_fixed_step_dopri5_compiled_and_generated(tmp_path, monkeypatch):
    _need_cc()
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    py = ls.simulate(vdp(), 1.0, method="dopri5", h=0.01)
    jit = ls.simulate(vdp(), 1.0, method="dopri5", h=0.01, jit=True)
    np.testing.assert_allclose(jit["x"], py["x"], rtol=1e-13, atol=0)
    files = ls.codegen(vdp(), tmp_path / "c", method="dopri5", h=0.01)
    assert "dopri5" in open(files["h"]).read()


# ---------------------------------------------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------------------------------------------

def table(rtols=RTOLS + (TIGHT,)):
    """The measured table: per method and rtol, the error ratio at t_end / the largest along the run (accepted
    steps, right-hand-side evaluations)."""
    lines = [f"Hutchinson x' = r x (1 - x(t - tau)), {HUTCHINSON}, atol = rtol*1e-2; |x - x_ref| / "
             "(rtol (1 + |x_ref|)) at t_end / largest at an accepted step (accepted steps, rhs evaluations)",
             f"{'method':17s}" + "".join(f"{'rtol ' + format(r, 'g'):>28s}" for r in rtols)]
    for meth in ("dopri5-adaptive", "merson-adaptive", "bs32-adaptive"):
        rows = ratios(meth, rtols, jit=True)
        lines.append(f"{meth:17s}" + "".join(f"{f'{e:.3g} / {w:.3g} ({n}, {f})':>28s}" for e, w, n, f in rows))
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())

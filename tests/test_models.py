"""The bundled models: balanced, physically valid steady states, and what the papers state.

References are the papers' numbers (Fig. 4 of paper 2, the bands of paper 1),
closed forms (the selector's static sequence, the turbofan's isochronous
steady state), finite differences of steady states, and SciPy's solve_ivp.
"""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lpre_sym.errors import ModelError
from lpre_sym import linearize, modes
from lpre_sym.model import load_model
from lpre_sym import steady_state
from lpre_sym import approximate


def _rootfind(m):
    """Steady state by CasADi's Newton rootfinder on the undelayed equations (values by name)."""
    s = m.system()
    f, g, y = s.undelayed()
    w = ca.vertcat(s.x, s.z)
    res = ca.substitute(ca.vertcat(f, g), s.u, ca.DM(s.u0))
    F = ca.Function("r", [w, s.p], [res])
    rf = ca.rootfinder("rf", "newton", F, {"abstol": 1e-12, "max_iter": 50})
    sol = np.array(rf(np.concatenate([s.x0, s.z0]), s.p0)).ravel()
    Y = ca.Function("y", [s.x, s.z, s.u, s.p], [y])
    yv = np.array(Y(sol[:s.nx], sol[s.nx:], s.u0, s.p0)).ravel()
    return dict(zip(list(s.x_names) + list(s.z_names) + list(s.y_names), np.concatenate([sol, yv])))


# -- gte_turbofan ---------------------------------------------------------------------

@pytest.mark.parametrize("regime, n_dem", [("max", 1.0), ("idle", 0.70)])
def test_turbofan_balanced_and_steady(regime, n_dem):
    m = load_model("gte_turbofan", regime=regime)
    m.check()
    assert len(m.states) == 4
    op = steady_state(m)
    assert op["hp.n"] == pytest.approx(n_dem, rel=1e-10)          # isochronous governor
    assert 0.2 < op["lp.n"] <= 1.0 + 1e-12 and 0.0 < op["G"] <= 1.0 + 1e-12
    assert op["gov.zeta"] == pytest.approx(0.0, abs=1e-10)
    # the start values are the exact steady state
    assert np.allclose(m.system().x0, op.x, atol=1e-9)


def test_turbofan_fig4_max_regime():
    ev = linearize(load_model("gte_turbofan", regime="max")).eigenvalues()
    pair = ev[np.argmax(ev.imag)]
    assert abs(pair - complex(-10.2, 10.5)) <= 0.05 * abs(complex(-10.2, 10.5))
    assert np.all(ev.real < 0)
    others = np.sort(ev[np.abs(ev.imag) < 1e-9].real)
    assert others == pytest.approx([-2.5, -2.0], rel=0.05)       # documented in the module


def test_turbofan_fig4_idle_regime():
    ev = linearize(load_model("gte_turbofan", regime="idle")).eigenvalues()
    real = ev[np.abs(ev.imag) < 1e-9].real
    assert real.min() == pytest.approx(-17.0, rel=0.05)           # the fastest root is real
    assert np.abs(ev).max() == pytest.approx(17.0, rel=0.05)
    assert np.abs(ev).min() == pytest.approx(0.9, rel=0.05)
    assert np.abs(ev).max() / np.abs(ev).min() == pytest.approx(17 / 0.9, rel=0.05)


def test_turbofan_acceleration_idle_to_max():
    """A nonlinear transient: the idle steady state with the throttle at max reaches the max regime."""
    m = load_model("gte_turbofan", regime="idle")
    s = m.system()
    F = ca.Function("f", [s.x, s.u, s.p], [s.f])
    rhs = lambda t, x: np.array(F(x, [1.0], s.p0)).ravel()
    sol = solve_ivp(rhs, (0.0, 8.0), s.x0, method="LSODA", rtol=1e-8, atol=1e-10)
    assert sol.success
    n_H = sol.y[0]
    assert n_H[-1] == pytest.approx(1.0, abs=1e-3)
    assert sol.y[1, -1] == pytest.approx(1.0, abs=5e-3)
    assert np.all(n_H > 0.69) and n_H.max() < 1.15                 # rotor speed stays in range


def test_turbofan_rejects_unknown_parameter_and_regime():
    with pytest.raises(ModelError, match="T_HH"):
        load_model("gte_turbofan", T_HH=1.0)
    with pytest.raises(ModelError, match="cruise"):
        load_model("gte_turbofan", regime="cruise")
    m = load_model("gte_turbofan", T_H=3.0)
    assert m.parameters["T_H"] == 3.0


# -- selector -------------------------------------------------------------------------

def _selector_steady(variant, **kw):
    m = load_model("selector", variant=variant, **kw)
    m.check()
    # model A has the velocity v = 0 at steady state, which steady_state's scale-free test cannot
    # certify (the ODE dX/dt = v has no other term); CasADi's rootfinder is used for all variants
    return _rootfind(m)


def test_selector_variants_share_the_steady_state():
    ref = None
    vals = {v: _selector_steady(v) for v in "ABC"}
    for v, op in vals.items():
        assert op["p1"] > op["p2"] > 0 and op["X"] > 0
        if ref is None:
            ref = op
        for name in ("X", "p1", "p2"):
            assert op[name] == pytest.approx(ref[name], rel=5e-3)
    # B by the library's steady state too (no zero-valued states there)
    opB = steady_state(load_model("selector", variant="B"))
    # closed form of the squared flow balances for three orifices in series
    k = [0.7 * f * np.sqrt(2 / 800.0) for f in (0.30e-6, 0.50e-6, 0.30e-6)]
    Q2 = (2.0 - 0.2) * 1e6 / sum(1 / ki ** 2 for ki in k)
    p1 = 2.0 - Q2 / k[0] ** 2 * 1e-6
    p2 = p1 - Q2 / k[1] ** 2 * 1e-6
    assert opB["p1"] == pytest.approx(p1, rel=1e-6) and opB["p2"] == pytest.approx(p2, rel=1e-6)
    # X is set by the small difference p1 - p2, where the signed-sqrt regularisation
    # (relative error ~ (dp_eps/dp)^2/4 = 3e-6) shows
    assert opB["X"] == pytest.approx(1e-4 * (p1 - p2) * 1e6 / 1.5e4 * 1e3, rel=2e-5)


def test_selector_structure_of_variants():
    a, b, c = (load_model("selector", variant=v) for v in "ABC")
    assert a.states == ["X", "v", "p1", "p2"] and a.algebraics == []
    assert b.states == ["X"] and b.algebraics == ["p1", "p2"]
    assert c.states == [] and c.algebraics == [] and {"X", "p1", "p2"} <= set(c.outputs)


def _slow_and_fast(m):
    ev = linearize(m, op=_rootfind(m)).eigenvalues()
    return ev[np.argmin(np.abs(ev))], np.abs(ev).max()


def test_selector_A_tends_to_B_as_inflation_goes_to_zero():
    lam_B, _ = _slow_and_fast(load_model("selector", variant="B"))
    errs, fast = [], []
    for infl in (10.0, 1.0, 0.1):
        lam_A, lam_max = _slow_and_fast(load_model("selector", variant="A", inflation=infl))
        errs.append(abs(lam_A - lam_B) / abs(lam_B))
        fast.append(lam_max)
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-3
    assert np.polyfit(np.log([10.0, 1.0, 0.1]), np.log(errs), 1)[0] == pytest.approx(1.0, abs=0.2)
    # inflating the small factors pulls the far roots in proportionally
    assert fast[0] < fast[1] < fast[2] and fast[2] / fast[1] == pytest.approx(10.0, rel=0.1)


def test_selector_rejects_bad_options():
    with pytest.raises(ModelError, match="'D'"):
        load_model("selector", variant="D")
    with pytest.raises(ModelError, match="inflation"):
        load_model("selector", variant="A", inflation=0.0)
    with pytest.raises(ModelError, match="C_prr"):
        load_model("selector", variant="A", C_prr=1.0)


@pytest.mark.parametrize("regime", ["max", "idle"])
def test_selector_in_the_turbofan_loop(regime):
    eng = steady_state(load_model("gte_turbofan", regime=regime))
    ev_eng = np.sort_complex(linearize(load_model("gte_turbofan", regime=regime)).eigenvalues())
    for v in "ABC":
        m = load_model("selector", variant=v, with_engine=True, regime=regime)
        m.check()
        op = _rootfind(m)
        for name in ("hp.n", "lp.n", "gov.y", "G"):
            assert op[name] == pytest.approx(eng[name], rel=1e-4)   # C is exact; A, B carry the ssqrt regularisation
        ev = linearize(m, op=op).eigenvalues()
        assert np.all(ev.real < 0)
        if v == "C":                       # static selector: the turbofan's own roots
            assert np.allclose(np.sort_complex(ev), ev_eng, rtol=1e-6)


# -- lpre_engine ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def lpre():
    m = load_model("lpre_engine")
    m.check()
    return m


def test_lpre_structure(lpre):
    assert 13 <= len(lpre.states) <= 25
    assert sorted(d.tau for d in lpre.delays) == pytest.approx([0.0019, 0.0023, 0.0049, 0.011, 0.032])
    assert lpre.inputs == ["P1"] and "p_c" in lpre.outputs


def test_lpre_steady_state_is_physical(lpre):
    op = steady_state(lpre)
    s = lpre.system()
    pressures = [n for n in s.x_names if n.endswith(".p") or n.endswith("pin")]
    flows = [n for n in s.x_names if n.endswith(".G")] + ["gg.GT", "G_noz"]
    assert all(op[n] > 0 for n in pressures + flows)
    assert 0.0 < op["ox.pin"] < op["P1"] and op["cc.p"] < op["duct.p"] < op["gg.p"]
    assert 500.0 < op["tpu.w"] < 5000.0
    # mass balance of the chamber: nozzle flow = all propellant in
    assert op["G_noz"] == pytest.approx(op["ox.suc.G"] + op["fu.suc.G"], rel=1e-9)
    assert op["p_c"] == pytest.approx(15.0, rel=1e-9)


@pytest.fixture(scope="module")
def lpre_modes(lpre):
    out = {}
    for spec in ("pade:4", "pade:1", "taylor0:1"):
        lin = linearize(approximate(lpre, spec))
        out[spec] = (lin.eigenvalues(), modes(lin, f_max=50.0, oscillatory=True))
    return out


def _in_band(ms, lo, hi):
    return [md for md in ms if lo <= md.freq <= hi]


def test_lpre_modes_in_the_papers_bands(lpre_modes):
    ev, ms = lpre_modes["pade:4"]
    assert np.all(ev.real < 0)                                    # stable at nominal
    assert _in_band(ms, 8.0, 15.0) and _in_band(ms, 45.0, 50.0)


def test_lpre_low_mode_is_sensitive_to_crude_approximants(lpre_modes):
    _, ms4 = lpre_modes["pade:4"]
    low = min(_in_band(ms4, 8.0, 15.0), key=lambda md: md.decrement)
    for spec in ("pade:1", "taylor0:1"):
        _, ms = lpre_modes[spec]
        near = min(ms, key=lambda md: abs(md.freq - low.freq) / low.freq
                   + abs(md.decrement - low.decrement) / low.decrement)
        shifted = (abs(near.freq - low.freq) > 1.0
                   or abs(near.decrement - low.decrement) > 0.3 * low.decrement)
        assert shifted, (spec, near, low)


def _exact_root_near(dl, lam, steps=40):
    """Newton on det M(lam) of the exact delayed linearisation: lam -= 1/trace(M^-1 M')."""
    for _ in range(steps):
        M, dM = dl.char_matrix(lam), dl.char_matrix_derivative(lam)
        step = 1.0 / np.trace(np.linalg.solve(M, dM))
        lam = lam - step
        if abs(step) < 1e-12 * abs(lam):
            return lam
    raise AssertionError(f"Newton on the exact characteristic matrix did not converge from {lam}")


def test_lpre_pade4_agrees_with_exact_roots(lpre, lpre_modes):
    """Every pade:4 mode that matters (decrement < 5) is within 0.1 % of a root of the exact
    characteristic equation det(lam E - J0 - sum J_k exp(-lam tau_k)) = 0; strongly damped
    approximant roots are the Padé links' own and have no exact counterpart."""
    from lpre_sym import delayed_linearization
    dl = delayed_linearization(lpre)
    _, ms4 = lpre_modes["pade:4"]
    kept = [md for md in ms4 if md.decrement < 5.0]
    assert _in_band(kept, 8.0, 15.0) and _in_band(kept, 45.0, 50.0)
    for md in kept:
        root = _exact_root_near(dl, md.eigenvalue)
        assert abs(root - md.eigenvalue) / abs(md.eigenvalue) < 1e-3, (md, root)
        sv = np.linalg.svd(dl.char_matrix(root), compute_uv=False)
        assert sv[-1] / sv[0] < 1e-10


def test_lpre_exact_spectrum_has_the_bands(lpre):
    from lpre_sym import exact_spectrum
    exact = np.asarray(exact_spectrum(lpre, f_max=50.0))
    f = exact.imag / (2 * np.pi)
    assert np.all(exact.real < 0)
    assert np.any((f >= 8.0) & (f <= 15.0)) and np.any((f >= 45.0) & (f <= 50.0))


def test_lpre_static_gain_matches_steady_state_difference(lpre):
    """W(0) of the pade:4 model against a finite difference of two steady states."""
    lin = linearize(approximate(lpre, "pade:4"))
    W0 = lin.freqresp([0.0], input="P1", output="p_c")[0]
    h = 1e-4
    up = steady_state(lpre, inputs={"P1": 0.5 + h})["p_c"]
    dn = steady_state(lpre, inputs={"P1": 0.5 - h})["p_c"]
    assert W0.real == pytest.approx((up - dn) / (2 * h), rel=1e-5)
    assert abs(W0.imag) < 1e-9 * abs(W0)


def test_lpre_rejects_unknown_parameter():
    with pytest.raises(ModelError, match="V_gg"):
        load_model("lpre_engine", V_gg=1.0)
    assert load_model("lpre_engine", V_g=0.05).parameters["V_g"] == 0.05

"""Continuation of equilibria with exact delays: folds, zero roots and Hopf points against closed forms."""

import numpy as np
import pytest
from scipy.optimize import brentq

import lpre_sym as ls


def _cusp():
    m = ls.Model("cusp"); x = m.state("x", -1.5); p = m.parameter("p", -1.0)
    m.ode(x, p + x - x**3)
    return m


def _hayes(a0, b0, tau=1.0):
    m = ls.Model("hayes"); x = m.state("x", 0.0); a = m.parameter("a", a0); b = m.parameter("b", b0)
    t = m.parameter("tau", tau)
    m.ode(x, a * x + b * m.delay(x, t, name="d"))
    return m


def _chamber(r):
    """θφ' + φ = n(φ − φ(t − τ)) with θ = 1, τ = r."""
    m = ls.Model("chamber"); ph = m.state("phi", 0.0); n = m.parameter("n", 0.2)
    th = m.parameter("theta", 1.0); tau = m.parameter("tau", r)
    m.ode(ph, (-ph + n * (ph - m.delay(ph, tau, name="d"))) / th)
    return m


def test_fold_of_the_cusp_turns_and_is_located():
    br = ls.continuation(_cusp(), "p", -1.0, 1.0)
    pf = 2 / (3 * np.sqrt(3))
    assert [e.kind for e in br.events] == ["fold", "fold"]
    e1, e2 = br.events
    assert abs(e1.parameter - pf) < 1e-10 and abs(e1.state["x"] + 1 / np.sqrt(3)) < 1e-10
    assert abs(e2.parameter + pf) < 1e-10 and abs(e2.state["x"] - 1 / np.sqrt(3)) < 1e-10
    # the branch turns: the parameter is not monotone, every point solves p + x − x³ = 0
    assert np.any(np.diff(br.parameter) < 0) and np.any(np.diff(br.parameter) > 0)
    x = br.states["x"]
    assert np.max(np.abs(br.parameter + x - x**3)) < 1e-9
    # the middle branch (between the folds) is unstable: 1 real root; ends certified stable
    assert br.certified[0] and br.certified[-1] and br.stable[0] and br.stable[-1]
    mid = (x > -1 / np.sqrt(3) + 1e-3) & (x < 1 / np.sqrt(3) - 1e-3)
    assert not br.stable[mid].any() and br.stable[~mid & (np.abs(np.abs(x) - 3 ** -0.5) > 1e-3)].all()
    assert br.unstable[br.certified & mid].tolist() and set(br.unstable[br.certified & mid]) == {1}


@pytest.mark.parametrize("r", [0.5, 1.0, 2.0])
def test_time_lag_chamber_critical_n(r):
    br = ls.continuation(_chamber(r), "n", 0.2, 3.0, f_max=2.0)
    x = brentq(lambda X: X * np.tan(X / 2) - r, 1e-9, np.pi - 1e-9)      # τ/θ = x tan(x/2)
    hopf = [e for e in br.events if e.kind == "hopf"]
    assert len(hopf) == 1
    assert abs(hopf[0].parameter - 1 / (1 - np.cos(x))) < 1e-8
    assert abs(hopf[0].omega - x / r) < 1e-8                             # x = ωτ
    assert abs(hopf[0].eigenvalue - 1j * hopf[0].omega) == 0
    assert br.stable[0] and not br.stable[-1] and br.unstable[-1] == 2


def test_hayes_hopf_and_zero():
    br = ls.continuation(_hayes(-1.0, -2.0), "a", -1.0, 1.0, f_max=2.0)
    om = brentq(lambda w: np.sin(w) - w / 2, 1.0, 2.5)                  # b = −ω/sin ω = −2
    (e,) = br.events
    assert e.kind == "hopf" and abs(e.parameter - om / np.tan(om)) < 1e-10 and abs(e.omega - om) < 1e-10
    br = ls.continuation(_hayes(0.0, -0.5), "a", 0.0, 1.0, f_max=2.0)    # a + b = 0 at a = 0.5
    (e,) = br.events
    assert e.kind == "zero" and abs(e.parameter - 0.5) < 1e-12 and e.omega == 0.0
    assert br.unstable[0] == 0 and br.unstable[-1] == 1


def test_engine_hopf_in_the_chamber_lag():
    m = ls.load_model("lpre_engine")
    t0 = m.parameters["tau_cg"]
    br = ls.continuation(m, "tau_cg", 0.5 * t0, 3 * t0, f_max=50.0)
    hopf = [e for e in br.events if e.kind == "hopf"]
    assert len(hopf) == 1 and not br.notes
    e = hopf[0]
    # the Hopf point: a root on the axis, checked by the exact spectrum of the model there
    cert = ls.stability(m.with_parameters(tau_cg=e.parameter), margin=-1e-6)
    assert cert.count == 0
    lam = ls.exact_spectrum(m.with_parameters(tau_cg=e.parameter), f_max=1.2 * e.omega / (2 * np.pi))
    assert np.min(np.abs(lam - 1j * e.omega)) < 1e-6 * e.omega
    assert br.stable[0] and br.unstable[-1] == 2


def test_bad_input():
    m = _cusp()
    with pytest.raises(ls.UnknownNameError, match="'q' is not a parameter"):
        ls.continuation(m, "q", 0.0, 1.0)
    with pytest.raises(ls.SpecError, match="start"):
        ls.continuation(m, "p", 1.0, 1.0)
    with pytest.raises(ls.SpecError, match="max_step"):
        ls.continuation(m, "p", 0.0, 1.0, max_step=-1.0)
    with pytest.raises(ls.SpecError, match="orbits"):
        ls.continuation(m, "p", -1.0, 1.0, orbits="yes")


def _normal_form(a):
    m = ls.Model("nf"); mu = m.parameter("mu", -0.3); x = m.state("x", 0.0); y = m.state("y", 0.0)
    r2 = x**2 + y**2
    m.ode(x, mu * x - y + a * x * r2); m.ode(y, x + mu * y + a * y * r2)
    return m


def test_hopf_lyapunov_and_orbits_of_the_normal_form():
    # x' = μx − y + a x r², y' = x + μy + a y r²: Hopf at μ = 0, ω = 1, l₁ = 2a; orbits of radius √(−μ/a)
    br = ls.continuation(_normal_form(-0.5), "mu", -0.3, 0.3, f_max=1.0, orbits=True)
    (e,) = br.events
    assert e.kind == "hopf" and abs(e.parameter) < 1e-12 and abs(e.omega - 1) < 1e-12
    assert abs(e.lyapunov + 1.0) < 1e-9
    (ob,) = br.orbits
    r = ob.amplitude("x") / 2
    assert np.max(np.abs(r - np.sqrt(ob.parameter / 0.5))) < 1e-6 and ob.stable.all()
    br = ls.continuation(_normal_form(0.25), "mu", -0.3, 0.3, f_max=1.0)
    assert abs(br.events[0].lyapunov - 0.5) < 1e-9 and br.orbits is None


def test_branch_to_dict_is_strict_json():
    import json
    br = ls.continuation(_hayes(-1.0, -2.0), "a", -1.0, 1.0, f_max=2.0)
    d = br.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert d["events"][0]["kind"] == "hopf"


def test_branch_point_is_a_zero_event():
    # x' = p x − x² on the branch x = p: a transcritical branch point at p = 0 (no turn: kind "zero"),
    # located on the branch by the secant method on det F_w; unstable before, stable after
    m = ls.Model("tc"); x = m.state("x", -1.0); p = m.parameter("p", -1.0)
    m.ode(x, p * x - x**2 + 0.1 * (m.delay(x, 0.5, name="d") - x))
    br = ls.continuation(m, "p", -1.0, 1.0, op={"x": -1.0})
    assert np.max(np.abs(br.states["x"] - br.parameter)) < 1e-10
    (e,) = br.events
    assert e.kind == "zero" and abs(e.parameter) < 1e-10 and abs(e.state["x"]) < 1e-10
    assert br.unstable[0] == 1 and br.unstable[-1] == 0


def test_continuation_in_a_delay():
    # the chamber at n = 1.5 continued in τ itself: critical τ = x tan(x/2), cos x = 1 − 1/n, ω = x/τ
    br = ls.continuation(_chamber(0.3).with_parameters(n=1.5), "tau", 0.3, 3.0, f_max=2.0)
    x = np.arccos(1 - 1 / 1.5)
    (e,) = br.events
    assert abs(e.parameter - x * np.tan(x / 2)) < 1e-10 and abs(e.omega - x / e.parameter) < 1e-10

"""steady_state's pseudo-transient fallback, against references that do not use it.

* a 40-state cascade (10 lightly damped Duffing-type oscillators driven by 20
  first-order lags through tanh) from all-zero start values, where Newton's
  method diverges: the operating point in closed form (a cubic per
  oscillator, solved by numpy's polynomial roots) and the end of a long
  SciPy ``solve_ivp`` transient;
* the same cascade as a DAE (the drive of each oscillator an algebraic
  variable);
* a bistable scalar model: the point the transient settles to;
* a model with no steady state: the error says what both methods did.
"""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import lpre_sym as ls
from lpre_sym.errors import ConvergenceError, ModelError
from tests.shared import N_ACT, N_OSC, cascade_model, cascade_rhs


def _cascade_closed_form():
    """Oscillator by oscillator: x_i + x_i³/2 = drive_i (one real root), then the lags it drives."""
    x, a = np.zeros(N_OSC), np.zeros(N_ACT)
    a[:2] = 1.0
    for i in range(N_OSC):
        d = 0.5 * (a[2 * i] + a[2 * i + 1])
        r = np.roots([0.5, 0.0, 1.0, -d])
        x[i] = float(r[np.argmin(np.abs(r.imag))].real)
        for j in range(N_ACT):
            if j >= 2 and j // 2 - 1 == i:
                a[j] = np.tanh(3 * x[i])
    return x, a


def test_newton_alone_fails_on_the_cascade_from_zeros():
    with pytest.raises(ConvergenceError, match="Newton iterations") as exc:
        ls.steady_state(cascade_model(), method="newton")
    assert "pseudo-transient" not in str(exc.value)


@pytest.mark.parametrize("dae", [False, True])
def test_the_fallback_finds_the_cascade_operating_point(dae):
    op = ls.steady_state(cascade_model(dae=dae))
    assert op.method == "transient+newton"
    x_ref, a_ref = _cascade_closed_form()
    x = np.array([op[f"x{i}"] for i in range(N_OSC)])
    a = np.array([op[f"a{j}"] for j in range(N_ACT)])
    v = np.array([op[f"v{i}"] for i in range(N_OSC)])
    assert np.max(np.abs(x - x_ref)) <= 1e-10 and np.max(np.abs(a - a_ref)) <= 1e-10
    assert np.max(np.abs(v)) <= 1e-10
    if dae:
        z = np.array([op[f"z{i}"] for i in range(N_OSC)])
        assert np.max(np.abs(z - 0.5 * (a_ref[0::2] + a_ref[1::2]))) <= 1e-10


def test_the_fallback_reaches_where_the_transient_settles():
    # the long transient from the same zeros (SciPy's BDF), independent of lpre_sym
    sol = solve_ivp(cascade_rhs, (0.0, 60.0), np.zeros(2 * N_OSC + N_ACT), method="BDF", rtol=1e-10,
                    atol=1e-12)
    assert sol.success
    op = ls.steady_state(cascade_model())
    names = [f"x{i}" for i in range(N_OSC)] + [f"v{i}" for i in range(N_OSC)] + [f"a{j}" for j in range(N_ACT)]
    w = np.array([op[n] for n in names])
    assert np.max(np.abs(w - sol.y[:, -1])) <= 1e-6


def test_transient_method_picks_the_point_the_model_settles_to():
    m = ls.Model("bistable")
    y = m.state("y", 0.5)
    m.ode(y, y - y ** 3)
    end = solve_ivp(lambda t, v: v - v ** 3, (0.0, 40.0), [0.5], rtol=1e-12, atol=1e-14).y[0, -1]
    assert ls.steady_state(m, method="newton")["y"] == pytest.approx(-1.0, abs=1e-12)   # Newton jumps
    op = ls.steady_state(m, method="transient")
    assert op["y"] == pytest.approx(end, abs=1e-9) and op["y"] == pytest.approx(1.0, abs=1e-12)
    assert op.method == "transient+newton" and op.iterations > 0
    assert ls.steady_state(m).method == "newton"          # auto: Newton converged, no fallback


def test_no_steady_state_names_both_attempts():
    m = ls.Model("runaway")
    x = m.state("x", 0.0)
    m.ode(x, 1.0 + x ** 2)                               # x' > 0 everywhere: no operating point
    with pytest.raises(ConvergenceError) as exc:
        ls.steady_state(m)
    msg = str(exc.value)
    assert "Newton iterations" in msg and "pseudo-transient continuation" in msg and "does not settle" in msg


def test_bad_method_is_refused_by_name():
    m = ls.Model("m")
    x = m.state("x", 0.0)
    m.ode(x, 1.0 - x)
    with pytest.raises(ModelError, match="`method` must be one of") as exc:
        ls.steady_state(m, method="transeint")
    assert "transient" in str(exc.value)


@pytest.mark.parametrize("method", ["auto", "newton", "transient"])
def test_a_start_where_the_model_cannot_be_evaluated_is_named(method):
    m = ls.Model("logm")
    x = m.state("x", -1.0)
    m.ode(x, ca.log(x) - 0.5)                            # log(−1): not finite at the start
    with pytest.raises(ConvergenceError, match="not finite at the start values"):
        ls.steady_state(m, method=method)

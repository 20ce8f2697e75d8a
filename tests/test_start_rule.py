"""The one start rule: approximant states start at rest for the constant past of the start point.

Every path that starts a transient (each method family, jit, the generated C's NAME_init, the FMUs'
initialization) and every analysis given an operating point as a dict applies
lpre_sym.core.start.start_at_rest; a model started at its equilibrium stays there.
"""

import ctypes
import subprocess

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.core.start import start_at_rest

APPROXIMANTS = ["pade:3", "taylor:2", "chain:4*pade:1", "product:2", "pade:1,2"]
FIXED = ["euler", "rk2", "heun", "rk4", "merson", "bs32", "rk2-pc", "ab2", "ab3", "ab4", "implicit-euler",
         "trapezoid", "bdf2"]
ADAPTIVE = ["merson-adaptive", "bs32-adaptive", "cvodes", "idas"]


def scalar_loop():
    """x' = 2 (u - x(t - 0.3)): the equilibrium x* = u, far from the declared start 0."""
    m = ls.Model("loop")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, 2.0 * (u - m.delay(x, 0.3, name="d")))
    return m


def dae_loop():
    """A DAE whose delayed expression is an algebraic variable: the rest values need the consistent z."""
    m = ls.Model("dae_loop")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    u = m.input("u", 1.0)
    m.alg(z - (x * x + 0.5 * x))
    m.ode(x, 3.0 * (u - m.delay(z, 0.2, name="dz")))
    return m


@pytest.mark.parametrize("spec", APPROXIMANTS)
@pytest.mark.parametrize("method", FIXED + ADAPTIVE)
def test_started_at_the_equilibrium_stays_there(method, spec):
    m = scalar_loop()
    op = ls.steady_state(m)
    tight = dict(rtol=1e-12, atol=1e-14) if method in ADAPTIVE else {}
    res = ls.simulate(m, 1.0, method=method, h=1e-3, start=op, delays=spec, warn=False, **tight)
    assert np.max(np.abs(res["x"] - 1.0)) < 1e-12
    # the approximated model given the exact model's operating point: the same start
    ma = ls.approximate(m, spec)
    res2 = ls.simulate(ma, 1.0, method=method, h=1e-3, start=op, warn=False, **tight)
    assert np.max(np.abs(res2["x"] - 1.0)) < 1e-12


@pytest.mark.parametrize("method", ["rk4", "ab3", "bdf2"])
def test_jit_starts_at_rest_too(method):
    m = scalar_loop()
    op = ls.steady_state(m)
    res = ls.simulate(m, 1.0, method=method, h=1e-3, start=op, delays="pade:3", jit=True, warn=False)
    assert np.max(np.abs(res["x"] - 1.0)) < 1e-12


@pytest.mark.parametrize("method", ["rk4", "idas", "bdf2"])
def test_dae_with_a_delayed_algebraic_variable_stays_at_equilibrium(method):
    m = dae_loop()
    op = ls.steady_state(m)
    res = ls.simulate(m, 1.0, method=method, h=1e-3, start=op, delays="pade:2", warn=False,
                      **(dict(rtol=1e-12, atol=1e-14) if method == "idas" else {}))
    assert np.max(np.abs(res["z"] - 1.0)) < 1e-11
    assert np.max(np.abs(res["x"] - op["x"])) < 1e-11


def test_rest_is_the_link_equilibrium_for_the_inputs_at_t0():
    """The constant past is the start point with the run's inputs at t0, not the declared input values."""
    m = scalar_loop()
    ma = ls.approximate(m, "pade:2")
    s = ma.system()
    x0, _ = start_at_rest(s, [2.0, 0.0, 0.0], [], [5.0], [])
    A = ls.approximant("pade:2")
    a, b, c, d = (np.asarray(v, float) for v in A.realization())
    xi = np.linalg.solve(a, -b.ravel() * 2.0)
    assert np.allclose(x0[1:], xi, rtol=1e-14, atol=1e-14)
    # the delay's output at rest equals its input
    assert abs(float(c.ravel() @ x0[1:] + d.ravel()[0] * 2.0) - 2.0) < 1e-14
    # with a non-default input from t0 the run starts at rest for that input: x = u is an equilibrium
    res = ls.simulate(m, 1.0, method="rk4", h=1e-3, start={"x": 4.0}, inputs={"u": 4.0}, delays="pade:2")
    assert np.max(np.abs(res["x"] - 4.0)) < 1e-12


def test_a_start_the_user_wrote_is_used_as_written():
    m = scalar_loop()
    given = {"x": 1.0, "d.x1": 0.25}
    res = ls.simulate(m, 0.01, method="rk4", h=1e-3, start=given, delays="pade:2")
    assert res["d.x1"][0] == 0.25
    ma = ls.approximate(m, "pade:2").with_start(**{"d.x2": 0.5})
    res = ls.simulate(ma, 0.01, method="rk4", h=1e-3)
    assert res["d.x2"][0] == 0.5
    rest = start_at_rest(ls.approximate(m, "pade:2").system(), [0.0, 0.0, 0.0], [], [1.0], [])[0]
    assert res["d.x1"][0] == rest[1]       # the one the user did not write is at rest


def test_an_open_loop_with_a_free_integrator_linearises_at_a_dict_point():
    """A complete dict is used as given (no steady-state solve, which has no solution to converge to)."""
    m = ls.Model("open_loop")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, 3.0 * m.delay(u, 0.05, name="d"))
    m.output("y", x)
    point = {"x": 0.7, "u": 0.0}
    lin = ls.linearize(ls.approximate(m, "pade:2"), op=point)
    assert lin.op.x[0] == 0.7
    assert np.allclose(lin.op.x[1:], 0.0)
    f = np.array([0.5, 2.0, 7.0])
    W = ls.freqresp(m, "u", "y", f, delays="pade:6", op=point)
    exact = 3.0 * np.exp(-2j * np.pi * f * 0.05) / (2j * np.pi * f)
    assert np.max(np.abs(W / exact - 1)) < 1e-6
    assert np.allclose(ls.freqresp(m, "u", "y", f, op=point), exact, rtol=1e-12)


def test_a_dict_point_takes_the_inputs_keyword_and_refuses_a_conflict():
    m = scalar_loop()
    ma = ls.approximate(m, "pade:2")
    lin = ls.linearize(ma, op={"x": 3.0}, inputs={"u": 3.0})
    assert lin.op.u[0] == 3.0 and np.allclose(lin.op.x[1:], start_at_rest(ma.system(), [3.0, 0, 0], [], [3.0], [])[0][1:])
    with pytest.raises(ls.ModelError, match="'u'"):
        ls.linearize(ma, op={"x": 3.0, "u": 1.0}, inputs={"u": 3.0})


def _compile(tmp_path, files, name):
    lib = tmp_path / f"lib{name}.so"
    subprocess.check_call(["cc", "-std=c99", "-O1", "-shared", "-fPIC", "-o", str(lib), files["c"], "-lm"])
    return ctypes.CDLL(str(lib))


def test_generated_c_starts_at_rest_and_init_as_given_does_not(tmp_path):
    m = scalar_loop()
    files = ls.codegen(m, tmp_path, method="rk4", h=1e-3, delays="pade:3")
    lib = _compile(tmp_path, files, "loop")
    nx, n = 4, 500
    x0 = (ctypes.c_double * nx)(1.0, 0.0, 0.0, 0.0)
    out = (ctypes.c_double * (nx * n))()
    assert lib.loop_simulate(x0, None, None, n, out) == 0
    X = np.ctypeslib.as_array(out).reshape(n, nx)
    ref = ls.simulate(m, n * 1e-3, method="rk4", h=1e-3, start={"x": 1.0}, delays="pade:3")
    assert np.max(np.abs(X[:, 0] - 1.0)) < 1e-12
    assert np.array_equal(X[-1], [ref[k][-1] for k in ref.names["states"]])
    # the one-step function takes its x as given (chained calls integrate the approximated model)
    nxt = (ctypes.c_double * nx)()
    assert lib.loop_step(x0, None, None, nxt) == 0
    given = ls.simulate(m, 1e-3, method="rk4", h=1e-3, start=dict(zip(ref.names["states"], [1.0, 0, 0, 0])),
                        delays="pade:3")
    assert np.array_equal(np.asarray(nxt), [given[k][-1] for k in given.names["states"]])


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_fmus_start_at_rest_for_the_inputs_set_at_initialization(tmp_path, kind):
    fmpy = pytest.importorskip("fmpy")
    m = scalar_loop()
    path = ls.fmu(m, tmp_path / f"loop_{kind}.fmu", kind=kind, delays="pade:3", h=1e-3)
    extra = dict(solver="CVode", relative_tolerance=1e-12) if kind == "me" else {}
    r = fmpy.simulate_fmu(path, stop_time=0.5, start_values={"x": 2.0, "u": 2.0}, output_interval=1e-3,
                          output=["x", "d.x1"], **extra)
    assert np.max(np.abs(r["x"] - 2.0)) < 1e-9
    rest = start_at_rest(ls.approximate(m, "pade:3").system(), [2.0, 0, 0, 0], [], [2.0], [])[0]
    assert r["d.x1"][0] == pytest.approx(rest[1], rel=1e-14)

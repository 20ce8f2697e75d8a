"""The fixed-step step builder: structure, Newton status, step-lag split, registers."""
import math

import casadi as ca
import numpy as np
import pytest

from lpre_sym.errors import DelayError, ModelError, SpecError
from lpre_sym.model import Model
from lpre_sym import build_stepper
from lpre_sym.core.kernels import consistent_z
from lpre_sym.integrate.step_lag import lag_partition


def _lag_model():
    m = Model("lag")
    x = m.state("x", 1.0)
    m.ode(x, -2.0 * x)
    return m


def test_one_step_matches_stability_polynomial():
    # x' = λx: one step multiplies by R(hλ); RK4's R is the degree-4 Taylor polynomial
    h, lam = 0.1, -2.0
    st = build_stepper(_lag_model(), "rk4", h)
    z = h * lam
    x1 = float(st.step(1.0, [], 0, [], 0.0)[0])
    assert x1 == pytest.approx(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, rel=1e-14)
    assert st.nhist == 0 and st.rhs_evals_per_step == 4


def test_step_is_pure_sx_without_rootfinder():
    m = Model("dae")
    x = m.state("x", 4.0)
    z = m.algebraic("z", 1.5)
    m.ode(x, -z)
    m.alg(z**2 - x)
    st = build_stepper(m, "rk2", 0.01)
    assert st.step.is_a("SXFunction")
    assert st.hist_slices == {"z": slice(0, 1)}
    # z_next solves z^2 = x_next (Newton from the previous z)
    x1, h1, z1, status, _ = st.step(4.0, [2.0], 0, [], 0.0)
    assert float(z1) == pytest.approx(math.sqrt(float(x1)), rel=1e-12)
    assert float(h1) == pytest.approx(float(z1))
    assert float(status) == 0


def test_status_flags_newton_failure_and_nonfinite():
    m = Model("bad")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 1.0)
    m.ode(x, -x)
    m.alg(ca.atan(z) - 0.0 * x - 1.4)   # Newton on atan from far away diverges / crawls
    st = build_stepper(m, "euler", 0.1, newton_iters=1)
    assert float(st.step(1.0, [30.0], 0, [], 0.0)[3]) >= 1
    m2 = Model("blow")
    y = m2.state("y", 1.0)
    m2.ode(y, 1.0 / (y - 1.0))
    st2 = build_stepper(m2, "euler", 0.1)
    assert float(st2.step(1.0, [], 0, [], 0.0)[3]) == 2


def test_limits_clamp_after_each_step():
    m = Model("stop")
    x = m.state("x", 0.0)
    m.ode(x, 10.0)
    m.limit(x, lo=-1.0, hi=0.5)
    st = build_stepper(m, "euler", 0.1)
    assert float(st.step(0.0, [], 0, [], 0.0)[0]) == 0.5


def test_lag_partition_prefers_the_split_that_keeps_blocks_solvable():
    m = Model("s")
    X = m.state("X", 1.0)
    p1 = m.algebraic("p1", 1.0)
    p2 = m.algebraic("p2", 1.0)
    m.ode(X, -X)
    m.alg(p1 - p2 - X, name="force")
    m.alg(p1**2 - 2.0, name="flow")   # involves p1 only: p2 must be updated by "force"
    ia, ea, ib, eb = lag_partition(m.system(), ["p2"])
    assert (ia, ea, ib, eb) == ([0], [1], [1], [0])
    with pytest.raises(ModelError, match="p3"):
        lag_partition(m.system(), ["p3"])
    with pytest.raises(ModelError, match="structurally singular"):
        lag_partition(m.system(), {"p2": "flow"})


def test_delay_register_sizes_and_initial_history():
    m = Model("d")
    x = m.state("x", 2.0)
    m.ode(x, -m.delay(x, 0.25, name="d1"))
    st = build_stepper(m, "rk4", 0.1)
    # RK4: degree-4 stencils around t - 2.5h (stages) and t + h - 2.5h (end of step)
    L = st.hist_len["d1"]
    assert L >= 5
    hist = st.initial_history([2.0], [], [], [], past=lambda t: {"x": 2.0 + t}, t0=0.0)
    assert hist[0] == 0.0                                    # t_start
    np.testing.assert_allclose(hist[1:], 2.0 - 0.1 * np.arange(L))
    # linear past: the interpolated delay at t0 is exact (degree >= 1)
    assert st.delays_at(hist, 0.0)[0] == pytest.approx(2.0 - 0.25, abs=1e-13)


def test_errors_before_numerics():
    m = Model("d")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.2, name="d1"))
    with pytest.raises(DelayError, match="d1"):
        build_stepper(m, "euler", 0.1, delays=None)
    with pytest.raises(SpecError, match="nope"):
        build_stepper(m, "nope", 0.1)
    with pytest.raises(SpecError):
        build_stepper(m, "euler", -1.0)
    with pytest.raises(ModelError, match="zz"):
        build_stepper(m, "euler", 0.1, substeps={"zz": 2})


def test_consistent_z():
    m = Model("a")
    x = m.state("x", 2.0)
    z = m.algebraic("z", 1.0)
    m.ode(x, -z)
    m.alg(z**3 - x)
    assert consistent_z(m.system(), [8.0], [1.0], [], [])[0] == pytest.approx(2.0, rel=1e-12)


def test_dde_step_takes_the_delayed_values_as_inputs():
    # x' = -x + d, d = (x + z)(t - tau), z^3 + z = x: one RK4 step with d = cos at the stage times
    import numpy as np
    from lpre_sym.methods import explicit_step
    from lpre_sym.integrate.dde_step import build_dde_step

    m = Model("dde_dae")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.5)
    m.ode(x, -x + m.delay(x + z, 5.0, name="d"))
    m.alg(z**3 + z - x)
    ds = build_dde_step(m, "rk4", newton_iters=8)
    assert ds.step.is_a("SXFunction") and list(ds.c) == [0.0, 0.5, 0.5, 1.0, 1.0]
    t, h, x0 = 0.3, 0.1, 1.2
    D = np.cos(t + h * ds.c)[None, :]
    ddot = np.full((1, 2), -math.sin(t + h))
    xn, zn, en, edn, err, status, _ = ds.step(x0, 0.8, D, ddot, [], [], [], t, h)
    want = explicit_step("rk4", lambda tt, xx: -xx + math.cos(tt), t, np.array(x0), h)
    assert float(xn) == pytest.approx(float(want), rel=1e-14)
    zz = float(zn)
    assert zz**3 + zz == pytest.approx(float(xn), abs=1e-12)
    # e = x + z and de/dt = x' (1 + dz/dx), dz/dx = 1 / (3 z^2 + 1)
    assert float(en) == pytest.approx(float(xn) + zz, rel=1e-13)
    xdot = -float(xn) + math.cos(t + h)
    np.testing.assert_allclose(np.array(edn).ravel(), xdot * (1 + 1 / (3 * zz**2 + 1)), rtol=1e-10)
    assert float(status) == 0 and np.array(err).size == 1 and float(err) == 0.0
    # the graph does not depend on tau
    m2 = Model("dde_dae2")
    x2 = m2.state("x", 1.0)
    z2 = m2.algebraic("z", 0.5)
    m2.ode(x2, -x2 + m2.delay(x2 + z2, 5e6, name="d"))
    m2.alg(z2**3 + z2 - x2)
    assert build_dde_step(m2, "rk4", newton_iters=8).step.n_instructions() == ds.step.n_instructions()

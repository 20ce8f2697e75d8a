"""The compiled calls with their arguments prepared once give the bits they gave before, call after call.

``JitStepper`` passes every array as its address (no ctypes pointer objects per call), reuses nothing that a
call writes, and still checks what can change from call to call; the compiled DDE loop (``_run_driver``)
keeps its small arrays and history in one block and its work arrays in the driver's spares; ``CFunction``
passes address tables. References: the discrete RK4 solution of a linear lag in closed form (the powers of
RK4's stability polynomial), the delay equation's piecewise polynomial (RK4 over the Hermite history is
exact on it up to 3 tau), CasADi's own evaluation of a Function, and the same C loop called on buffers made
the way the code made them before (one fresh array each). No timings: ``python -m benchmarks overhead``
prints the Python time per call.
"""

import ctypes

import casadi as ca
import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.core.native import address, compiled
from lpre_sym.errors import SpecError

T = 0.05
H = 1e-3


@pytest.fixture(scope="module", autouse=True)
def _need_cc():
    from lpre_sym.core.compiler import c_compiler
    from lpre_sym.errors import CompilerError
    try:
        c_compiler()
    except CompilerError:
        pytest.skip("no C compiler")


def lag2():
    """Two lags in a row, x' = (u - x)/T, y' = (x - y)/(2T), an output 3y: linear, RK4 in closed form."""
    m = ls.Model("lag2")
    u = m.input("u", 1.0)
    x, y = m.state("x", 0.0), m.state("y", 0.25)
    m.ode(x, (u - x) / T)
    m.ode(y, (x - y) / (2 * T))
    m.output("o", 3 * y)
    return m


def rk4_closed_form(x0, u, n):
    """The states after 1..n RK4 steps of lag2 at a held input: z_{k+1} = u + R(hA)(z_k - u), with R RK4's
    polynomial, from powers of the matrix (numpy, not the compiled code)."""
    A = np.array([[-1 / T, 0.0], [1 / (2 * T), -1 / (2 * T)]])
    Z = H * A
    R = np.eye(2) + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24
    out, e = [], np.asarray(x0, float) - u
    for _ in range(n):
        e = R @ e
        out.append(u + e)
    return np.array(out)


@pytest.fixture(scope="module")
def js():
    return ls.jit_stepper(lag2(), method="rk4", h=H)


def test_run_sampled_is_rk4_and_repeats_its_bits(js):
    x0, p = np.array([0.0, 0.25]), np.zeros(0)
    hist0 = js.initial_history(x0, [1.0], p)
    X, Z, Y, S, done, last = js.run_sampled(x0, hist0, p, 0.0, 300, None, u=[1.0])
    assert done == 300 and last is None and not S.any()
    np.testing.assert_allclose(X, rk4_closed_form(x0, 1.0, 300), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Y[:, 0], 3 * X[:, 1], rtol=1e-15)
    first = [a.copy() for a in (X, Z, Y, S)]
    js.run_sampled([0.7, -0.1], hist0, p, 0.5, 17, None, u=[3.0])   # other arguments between two calls
    out = tuple(np.full_like(a, 7.0) for a in first[:3]) + (np.full_like(first[3], 5),)
    hist_end = np.zeros(js.nhist)
    again = js.run_sampled(x0, hist0, p, 0.0, 300, None, u=np.array([1.0]), out=out, history_out=hist_end)
    assert again[0] is out[0]   # written in place
    for a, b in zip(first, again[:4]):
        assert a.tobytes() == b.tobytes()


def test_run_sampled_spans_and_kept_rows_are_rows_of_the_whole_run(js):
    """Inputs by blocks (``u_block``, several C calls, each writing from its own row) and ``keep`` give the
    rows of the run that stores every step, bit for bit."""
    x0, p = np.array([0.1, 0.0]), np.zeros(0)
    hist0 = js.initial_history(x0, [1.0], p)
    n = 50
    full = js.run_sampled(x0, hist0, p, 0.0, n, None, u=[2.0])
    keep = np.array([0, 3, 4, 11, 20, 21, 33, 49])
    ncols = js.nu * js.nucol
    ublock = lambda a, b: np.full((b - a, ncols), 2.0)  # noqa: E731
    for kw in (dict(u=[2.0]), dict(u_block=ublock, chunk=7), dict(u_block=ublock, chunk=1)):
        got = js.run_sampled(x0, hist0, p, 0.0, n, keep, **kw)
        for a, b in zip(full[:3], got[:3]):
            assert a[keep].tobytes() == b.tobytes()
        assert got[4] == n
    blocks = js.run_sampled(x0, hist0, p, 0.0, n, None, u_block=ublock, chunk=9)
    for a, b in zip(full[:4], blocks[:4]):
        assert a.tobytes() == b.tobytes()


def test_simulate_rows_equal_run_sampled(js):
    x0, p = np.array([0.0, 0.25]), np.zeros(0)
    hist0 = js.initial_history(x0, [1.0], p)
    U = np.ones((40, js.nu * js.nucol))
    X, Z, Y, st = js.simulate(x0, hist0, U, p, 0.0, outputs=True)
    ref = js.run_sampled(x0, hist0, p, 0.0, 40, None, u=[1.0])
    assert X.tobytes() == ref[0].tobytes() and Y.tobytes() == ref[2].tobytes()
    assert not st.any()
    xn, hn, zn, code, yn = js.step(x0, hist0, U[0], p)
    assert xn.tobytes() == X[0].tobytes() and code == 0
    xs, rc = js.c_simulate(x0, [1.0], p, 40)
    assert rc == 0 and xs.tobytes() == X.tobytes()
    x1, rc = js.c_step(x0, [1.0], p)
    assert rc == 0 and x1.tobytes() == X[0].tobytes()


@pytest.mark.parametrize("call, what", [
    (lambda js, h: js.run_sampled([0.0], h, [], 0.0, 5, None), "`x0` needs 2 values"),
    (lambda js, h: js.run_sampled([0.0, 0.0], h, [], 0.0, 5, [3, 2]), "keep must be increasing"),
    (lambda js, h: js.run_sampled([0.0, 0.0], h, [], 0.0, 5, [0, 5]), "keep must be increasing"),
    (lambda js, h: js.run_sampled([0.0, 0.0], h, [], 0.0, 5, None, u=[1.0, 2.0]), "`u` needs 1 values"),
    (lambda js, h: js.run_sampled([0.0, 0.0], h, [], 0.0, 5, None,
                                  out=(np.zeros((4, 2)), np.zeros((5, 0)), np.zeros((5, 1)),
                                       np.zeros(5, np.intc))), "out: expected"),
    (lambda js, h: js.run_sampled([0.0, 0.0], h, [], 0.0, 5, None, history_out=np.zeros(3)), "history_out"),
    (lambda js, h: js.simulate([0.0, 0.0, 1.0], h, np.ones((3, 1)), []), "`x0` needs 2 values"),
])
def test_arguments_that_change_per_call_are_still_checked(js, call, what):
    h = js.initial_history([0.0, 0.0], [1.0], [])
    with pytest.raises(SpecError, match=what):
        call(js, h)


def test_compiled_function_equals_casadi():
    x = ca.SX.sym("x", 3)
    M = ca.SX.sym("M", 2, 3)
    F = ca.Function("probe_f", [x, M], [ca.sin(x) * 2, M @ x, ca.sumsqr(M)])
    cf = compiled(F, "probe")
    rng = np.random.default_rng(3)
    for _ in range(3):
        xv, Mv = rng.normal(size=3), rng.normal(size=(2, 3))
        ref = [np.asarray(v) for v in F(xv, Mv)]
        got = cf(xv, Mv)
        for r, g in zip(ref, got):
            np.testing.assert_allclose(g.reshape(r.shape), r, rtol=1e-15, atol=1e-15)
    ro = np.array([1.0, 2.0, 3.0])
    ro.flags.writeable = False                  # read-only inputs are passed too
    assert np.array_equal(cf(ro, Mv)[1].ravel(), np.asarray(F(ro, Mv)[1]).ravel())
    with pytest.raises(ValueError, match="argument 0"):
        cf(np.zeros(4), Mv)


def test_the_dde_loop_gives_the_bits_of_fresh_buffers():
    """``_run_driver`` (one block, spare workspaces, the plan's addresses kept) against the same C loop on
    buffers made one by one as before, and against the delay equation's closed form."""
    import lpre_sym.integrate.dde_fixed as dde_fixed

    m = ls.Model("dlin_probe")
    x = m.state("x", 1.0)
    m.ode(x, -0.7 * m.delay(x, 0.3, name="d"))
    seen = {}
    real = dde_fixed._run_driver

    def spy(*a):
        seen["args"] = a
        return real(*a)
    dde_fixed._run_driver = spy
    try:
        r = ls.simulate(m, 0.9, method="rk4", h=0.01, jit=True, warn=False)
    finally:
        dde_fixed._run_driver = real
    t = r.t
    a, b = np.clip(t - 0.3, 0, None), np.clip(t - 0.6, 0, None)
    np.testing.assert_allclose(r["x"], 1 - 0.7 * t + 0.7 ** 2 * a ** 2 / 2 - 0.7 ** 3 * b ** 3 / 6, atol=1e-12)
    args = seen["args"]
    drv, ds, ts, hs, Uall, Udall, p, tau, epast, x0, z0, e0, ed0, t0 = args[:14]
    snap = args[14] if len(args) > 14 else 0.0
    X1, Z1, O1, n1 = real(*args)
    X2, Z2, O2, n2 = real(*args)
    s = ds.system
    N, nc, nd, nu, ny = hs.size, ds.ncol, s.nd, s.nu, s.ny
    f64 = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
    UU = f64(np.hstack([Uall, Udall]) if nu else np.zeros((N, 0)))
    HT, HE, HDl, HDr = np.empty(N + 1), np.empty((N + 1, nd)), np.empty((N + 1, nd)), np.empty((N + 1, nd))
    HT[0], HE[0], HDl[0], HDr[0] = t0, e0, ed0, ed0
    X, Z, O = np.empty((N, s.nx)), np.empty((N, s.nz)), np.empty((N, 3 * nd + 1 + ny))
    wv = np.zeros(nd * nc + 2 * nd + nu * nc + nu + 2)
    ptr = np.zeros(nd * (nc + 2), dtype=np.int64)
    iw, wk = np.zeros_like(drv.iw), np.zeros_like(drv.wk)
    arrays = [f64(ts), f64(hs), UU, f64(p), f64(tau), f64(ds.c), f64(epast), f64(x0).copy(), f64(z0).copy(),
              HT, HE, HDl, HDr, X, Z, O]
    done = drv.run(N, s.nx, s.nz, nd, nu, nc, ny, float(snap), *[a.ctypes.data for a in arrays],
                   iw.ctypes.data, wk.ctypes.data, wv.ctypes.data, ptr.ctypes.data)
    assert done == n1 == n2 == N
    for A, B, C in ((X.T, X1, X2), (Z.T, Z1, Z2), (O.T, O1, O2)):
        assert A.tobytes() == B.tobytes() == C.tobytes()


def test_address_is_numpys_data_pointer():
    a = np.arange(6.0)
    assert address(a) == a.ctypes.data
    assert address(a[2:]) == a.ctypes.data + 16
    ro = np.arange(3.0)
    ro.flags.writeable = False
    assert address(ro) == ro.ctypes.data
    assert ctypes.c_double.from_address(address(a[3:])).value == 3.0

"""The Python cost of a repeated compiled call: the time of a call minus the time of its C loop.

For each compiled path, once compiled and warmed up, the best (shortest) wall time of many calls:

* fixed step (``jit_stepper``, RK4): ``JitStepper.run_sampled`` — what ``simulate(jit=True)`` calls —
  and ``JitStepper.simulate`` on a 2-state oscillator (100 steps) and on the 40-state cascade of
  ``bench_simulate`` (100 steps);
* exact delays, fixed step (RK4, ``jit=True``): the compiled loop ``lpre_dde_run`` through
  ``integrate.dde_native._run_driver``, Mackey–Glass (1 state, 400 steps);
* exact delays, adaptive (``bs32-adaptive``, ``jit=True``): the whole adaptive loop ``lpre_dde_adapt``
  through ``integrate.dde_native._run_adaptive_driver``;
* and each as a whole ``simulate(..., jit=True)`` call (the model's set-up, the step check, the result).

The C loop's time is measured by calling the ctypes function itself with buffers prepared once (the same
arguments the object's call passes, captured from one call), so "Python" is everything the object (or
``simulate``) does around it: converting and checking arguments, allocating outputs, building the result.
The aim (issue 28): at most 30 µs per call for the objects' calls. Every result is checked against the
first call of the same object (bit-identical).

Run: ``.venv/bin/python -m benchmarks overhead``
"""
import ctypes
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lpre_sym import jit_stepper, simulate  # noqa: E402
from lpre_sym.core.native import address  # noqa: E402
from lpre_sym.model import Model  # noqa: E402
import lpre_sym.integrate.dde_adaptive as dde_adaptive  # noqa: E402
import lpre_sym.integrate.dde_fixed as dde_fixed  # noqa: E402
from tests.shared import cascade_model  # noqa: E402
from bench_simulate import per_call  # noqa: E402

AIM_US = 30.0


def best(fun, seconds=0.5, at_least=200):
    """The shortest wall time of one call (``bench_simulate.per_call``, over half a second of calls)."""
    return per_call(fun, seconds=seconds, at_least=at_least)


def osc2():
    m = Model("osc2")
    x, v, u = m.state("x", 1.0), m.state("v", 0.0), m.input("u", 1.0)
    m.ode(x, v)
    m.ode(v, -4 * x - 0.4 * v + u)
    return m


def mackey_glass():
    m = Model("mackey_glass")
    x = m.state("x", 0.5)
    xd = m.delay(x, 17.0, name="d")
    m.ode(x, 0.2 * xd / (1 + xd ** 10) - 0.1 * x)
    return m


def row(label, t_call, t_c, extra=""):
    py = (t_call - t_c) * 1e6
    flag = "ok" if py <= AIM_US else "over"
    print(f"  {label:<58} call {t_call * 1e6:8.1f} µs, C loop {t_c * 1e6:8.1f} µs, Python {py:7.1f} µs "
          f"(aim <= {AIM_US:.0f}: {flag}){extra}")


def _same(a, b):
    return all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b))


def fixed_step(model, n_steps, label, h=1e-3):
    """JitStepper.run_sampled / .simulate against the ctypes loop itself (init + instance_run_sampled)."""
    js = jit_stepper(model, method="rk4", h=h)
    s = model.system()
    x0, p = np.asarray(s.x0, float), np.asarray(js.p0, float)
    hist0 = js.initial_history(x0, js.u0, p, 0.0)
    u = np.asarray(js.u0, float)
    nk = n_steps
    X, Z, Y = (np.empty((nk, n)) for n in (js.nx, js.nz, js.ny))
    S = np.zeros(nk, dtype=np.intc)
    hist_out = np.zeros(js.nhist)
    ref = [a.copy() for a in js.run_sampled(x0, hist0, p, 0.0, n_steps, None, u=u)[:4]]

    def call():
        return js.run_sampled(x0, hist0, p, 0.0, n_steps, None, u=u, out=(X, Z, Y, S), history_out=hist_out)

    # the C loop alone: the library's own functions, the pointers prepared once
    lib = js._lib
    N = js.name
    vp = ctypes.c_void_p
    init = getattr(lib, f"{N}_init_as_given" if hasattr(lib, f"{N}_init_as_given") else f"{N}_init")
    run = getattr(lib, f"{N}_instance_run_sampled")
    geth = getattr(lib, f"{N}_get_history")
    ci = ctypes.CFUNCTYPE(ctypes.c_int, vp, vp, vp, vp, ctypes.c_double)(ctypes.cast(init, vp).value)
    cr = ctypes.CFUNCTYPE(ctypes.c_int, vp, vp, ctypes.c_longlong, vp, ctypes.c_longlong, vp, ctypes.c_longlong,
                          vp, vp, vp, vp, vp)(ctypes.cast(run, vp).value)
    cg = ctypes.CFUNCTYPE(ctypes.c_int, vp, vp)(ctypes.cast(geth, vp).value)
    inst = ctypes.create_string_buffer(js._size)
    dummy = np.zeros(1)
    done = ctypes.c_longlong(0)
    px, pu, pp, ph = (address(v) if v.size else address(dummy) for v in (x0, u, p, hist_out))
    pX, pZ, pY, pS = (address(v) if v.size else None for v in (X, Z, Y, S))
    pi, pd = ctypes.addressof(inst), ctypes.addressof(done)

    def c_only():
        ci(pi, px, pu, pp, 0.0)
        cr(pi, pu, 0, pp, n_steps, None, n_steps, pX, pZ, pY, pS, pd)
        cg(pi, ph)

    call()
    same = _same(ref, (X, Z, Y, S))
    c_only()
    same_c = _same(ref, (X, Z, Y, S))
    t_call, t_c = best(call), best(c_only)
    row(f"{label}: JitStepper.run_sampled", t_call, t_c,
        f"; same as its first call: {same}, C alone: {same_c}")
    U = np.tile(u, (n_steps, 1))
    ref2 = js.simulate(x0, hist0, U, p, 0.0)
    again = js.simulate(x0, hist0, U, p, 0.0)
    row(f"{label}: JitStepper.simulate (rows of U)", best(lambda: js.simulate(x0, hist0, U, p, 0.0)), t_c,
        f"; same: {_same(ref2, again)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_end = n_steps * h
        r0 = simulate(model, t_end, method="rk4", h=h, jit=True)
        r_nojit = simulate(model, t_end, method="rk4", h=h, jit=False)
        t_sim = best(lambda: simulate(model, t_end, method="rk4", h=h, jit=True))
        r1 = simulate(model, t_end, method="rk4", h=h, jit=True)
    err = max(float(np.max(np.abs(r1[n] - r_nojit[n]))) for n in r1.names["states"])
    same = all(np.array_equal(r0[n], r1[n]) for n in r1.names["states"])
    row(f"{label}: simulate(jit=True), warn=True", t_sim, t_c,
        f"; same as first: {same}, max |jit - no jit| {err:.1e}")


def _capture(module, name):
    """Wrap ``module.name`` to keep the arguments of its last call."""
    real = getattr(module, name)
    seen = {}

    def wrapped(*args, **kw):
        seen["args"], seen["kw"] = args, kw
        return real(*args, **kw)
    setattr(module, name, wrapped)
    return real, seen


def dde_fixed_step():
    """_run_driver (the compiled fixed-step DDE loop) against lpre_dde_run itself."""
    m = mackey_glass()
    t_end, h = 100.0, 0.25
    kw = dict(method="rk4", h=h, jit=True, warn=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = simulate(m, t_end, **kw)
        nojit = simulate(m, t_end, **{**kw, "jit": False})
        real, seen = _capture(dde_fixed, "_run_driver")
        try:
            simulate(m, t_end, **kw)
        finally:
            dde_fixed._run_driver = real
        args = seen["args"]
        drv = args[0]
        out0 = real(*args)
        t_call = best(lambda: real(*args))
        same = _same(out0, real(*args))
        # the C loop alone, on buffers made once (the loop writes the states x, z: restored before each run)
        ds = args[1]
        s = ds.system
        ts, hs, Uall, Udall, p, tau, epast, x0, z0, e0, ed0, t0 = args[2:14]
        N, nc, nd, nu, ny = hs.size, ds.ncol, s.nd, s.nu, s.ny
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        UU = f64(np.hstack([Uall, Udall]) if nu else np.zeros((N, 0)))
        HT, HE, HDl, HDr = np.empty(N + 1), np.empty((N + 1, nd)), np.empty((N + 1, nd)), np.empty((N + 1, nd))
        HT[0], HE[0], HDl[0], HDr[0] = t0, e0, ed0, ed0
        X, Z, O = np.empty((N, s.nx)), np.empty((N, s.nz)), np.empty((N, 3 * nd + 1 + ny))
        x, z = f64(x0).copy(), f64(z0).copy()
        wv = np.zeros(nd * nc + 2 * nd + nu * nc + nu + 2)
        ptr = np.zeros(nd * (nc + 2), dtype=np.int64)
        iw, wk = np.zeros_like(drv.iw), np.zeros_like(drv.wk)
        keep = [f64(ts), f64(hs), UU, f64(p), f64(tau), f64(ds.c), f64(epast), x, z, HT, HE, HDl, HDr, X, Z, O]
        ptrs = [address(a) for a in keep] + [address(iw), address(wk), address(wv), address(ptr)]
        x00, z00 = x.copy(), z.copy()
        run = drv.run

        def c_only():
            x[:] = x00
            z[:] = z00
            ptr[:] = 0
            run(N, s.nx, s.nz, nd, nu, nc, ny, float(args[14] if len(args) > 14 else 0.0), *ptrs)
        c_only()
        same_c = np.array_equal(X.T, out0[0])
        t_c = best(c_only)
        row(f"exact delay, RK4 ({N} steps): _run_driver", t_call, t_c, f"; same: {same}, C alone: {same_c}")
        t_sim = best(lambda: simulate(m, t_end, **kw))
        r1 = simulate(m, t_end, **kw)
    err = float(np.max(np.abs(r1["x"] - nojit["x"])))
    row(f"exact delay, RK4 ({N} steps): simulate(jit=True)", t_sim, t_c,
        f"; same as first: {np.array_equal(r1['x'], ref['x'])}, max |jit - no jit| {err:.1e}")


def dde_adaptive_run():
    """simulate(bs32-adaptive, jit=True) and _run_adaptive_driver against the time inside lpre_dde_adapt."""
    m = mackey_glass()
    kw = dict(method="bs32-adaptive", h=0.01, rtol=1e-6, atol=1e-8, jit=True, warn=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = simulate(m, 100.0, **kw)
        nojit = simulate(m, 100.0, **{**kw, "jit": False})
        spent = {"c": 0.0, "drv": 0.0}
        real = dde_adaptive._run_adaptive_driver

        def timed_driver(drv, *a, **k):
            run = drv.run

            def timed_run(*x):
                t0 = time.perf_counter()
                try:
                    return run(*x)
                finally:
                    spent["c"] += time.perf_counter() - t0
            drv.run = timed_run
            t0 = time.perf_counter()
            try:
                return real(drv, *a, **k)
            finally:
                spent["drv"] += time.perf_counter() - t0
                drv.run = run
        dde_adaptive._run_adaptive_driver = timed_driver
        best_t, at = np.inf, (0.0, 0.0)
        try:
            t_all, n = time.perf_counter(), 0
            while n < 200 or time.perf_counter() - t_all < 0.5:
                spent["c"] = spent["drv"] = 0.0
                t0 = time.perf_counter()
                r1 = simulate(m, 100.0, **kw)
                dt = time.perf_counter() - t0
                if dt < best_t:
                    best_t, at = dt, (spent["c"], spent["drv"])
                n += 1
        finally:
            dde_adaptive._run_adaptive_driver = real
    t_c, t_drv = at
    steps = r1.cost["steps"]
    row(f"exact delay, bs32-adaptive ({steps} steps): _run_adaptive_driver", t_drv, t_c,
        f"; same as first: {np.array_equal(r1['x'], ref['x'])}")
    err = float(np.max(np.abs(r1["x"] - nojit["x"])))
    row(f"exact delay, bs32-adaptive ({steps} steps): simulate(jit=True)", best_t, t_c,
        f"; max |jit - no jit| {err:.1e}")


def main(argv=None):
    print("Python time per repeated compiled call = the call's time - its C loop's (best of many calls, wall time):")
    fixed_step(osc2(), 100, "2 states, 100 RK4 steps")
    fixed_step(cascade_model(), 100, "40 states, 100 RK4 steps", h=1e-4)
    dde_fixed_step()
    dde_adaptive_run()


if __name__ == "__main__":
    main()

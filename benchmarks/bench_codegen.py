"""Compiled simulation against a hand-written C loop, the CasADi path and SciPy.

A fixed-step RK4 transient of a 40-state nonlinear model (20 damped Duffing
oscillators in a chain, 1-2 Hz) over 10^5 steps of h = 1 ms:

* ``simulate(jit=True)`` (cache warm; the compile is timed apart),
* the same RK4 on the same model written by hand in C, compiled with the same
  compiler and flags and called through ctypes (storing the trajectory too),
* ``simulate(jit=False)`` (CasADi's virtual machine over ``mapaccum``),
* ``scipy.integrate.solve_ivp`` (RK45 and DOP853, numpy right-hand side) at
  the tightest tolerance whose error at t_end is still no smaller than RK4's.

Run: ``.venv/bin/python benchmarks/bench_codegen.py [--steps N]``
"""

import argparse
import ctypes
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lpre_sym.codegen import _compile, c_compiler, jit_stepper  # noqa: E402
from lpre_sym.model import Model  # noqa: E402
from lpre_sym.simulate import simulate  # noqa: E402

N_OSC = 20
C_DAMP, BETA, K_COUP = 0.02, 4.0, 6.0


def omegas():
    return 2 * np.pi * (1.0 + np.arange(N_OSC) / N_OSC)


def x_start():
    x0 = np.zeros(2 * N_OSC)
    x0[0::2] = 0.5 * np.cos(np.arange(N_OSC))
    return x0


def build_model():
    m = Model("chain40")
    w = omegas()
    x0 = x_start()
    xs, vs = [], []
    for i in range(N_OSC):
        xs.append(m.state(f"x{i}", x0[2 * i]))
        vs.append(m.state(f"v{i}", 0.0))
    for i in range(N_OSC):
        left = xs[i - 1] if i > 0 else 0.0
        right = xs[i + 1] if i < N_OSC - 1 else 0.0
        m.ode(xs[i], vs[i])
        m.ode(vs[i], -C_DAMP * vs[i] - w[i] ** 2 * xs[i] - BETA * xs[i] ** 3 + K_COUP * (left - 2 * xs[i] + right))
    return m


HAND_C = r"""
#include <string.h>
#define N %(n)d
static const double W2[N] = {%(w2)s};
static void rhs(const double *s, double *ds) {
  int i;
  for (i = 0; i < N; ++i) {
    double x = s[2 * i], v = s[2 * i + 1];
    double left = i > 0 ? s[2 * i - 2] : 0.0, right = i < N - 1 ? s[2 * i + 2] : 0.0;
    ds[2 * i] = v;
    ds[2 * i + 1] = -%(c)r * v - W2[i] * x - %(b)r * x * x * x + %(k)r * (left - 2 * x + right);
  }
}
int run(const double *x0, double h, int n_steps, double *out) {
  double x[2 * N], k1[2 * N], k2[2 * N], k3[2 * N], k4[2 * N], tmp[2 * N];
  int s, i;
  memcpy(x, x0, sizeof x);
  for (s = 0; s < n_steps; ++s) {
    rhs(x, k1);
    for (i = 0; i < 2 * N; ++i) tmp[i] = x[i] + 0.5 * h * k1[i];
    rhs(tmp, k2);
    for (i = 0; i < 2 * N; ++i) tmp[i] = x[i] + 0.5 * h * k2[i];
    rhs(tmp, k3);
    for (i = 0; i < 2 * N; ++i) tmp[i] = x[i] + h * k3[i];
    rhs(tmp, k4);
    for (i = 0; i < 2 * N; ++i) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    memcpy(out + (size_t)s * 2 * N, x, sizeof x);
  }
  return 0;
}
"""


def hand_c(work):
    src = HAND_C % dict(n=N_OSC, w2=", ".join(repr(float(v)) for v in omegas() ** 2), c=C_DAMP, b=BETA, k=K_COUP)
    Path(work, "hand.c").write_text(src)
    _compile(c_compiler(), ["hand.c"], os.path.join(work, "libhand.so"), ("-std=c99", "-O2", "-fPIC", "-shared"),
             work)
    lib = ctypes.CDLL(os.path.join(work, "libhand.so"))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.run.argtypes = [dp, ctypes.c_double, ctypes.c_int, dp]
    return lib


def rhs_numpy():
    w2 = omegas() ** 2

    def f(t, s):
        x, v = s[0::2], s[1::2]
        lap = -2 * x
        lap[1:] += x[:-1]
        lap[:-1] += x[1:]
        ds = np.empty_like(s)
        ds[0::2] = v
        ds[1::2] = -C_DAMP * v - w2 * x - BETA * x ** 3 + K_COUP * lap
        return ds
    return f


def best_of(fun, repeat):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fun()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--h", type=float, default=1e-3)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    n, h = a.steps, a.h
    t_end = n * h
    m = build_model()
    x0 = x_start()
    work = tempfile.mkdtemp(prefix="bench_codegen_")
    os.environ.setdefault("LPRE_SYM_CACHE", os.path.join(work, "cache"))

    t0 = time.perf_counter()
    jit_stepper(m, method="rk4", h=h)
    t_compile = time.perf_counter() - t0
    simulate(m, t_end, method="rk4", h=h, jit=True, warn=False)  # warm: the stepper, the cache, the loader
    t_jit, r_jit = best_of(lambda: simulate(m, t_end, method="rk4", h=h, jit=True, warn=False), a.repeat)
    js = jit_stepper(m, method="rk4", h=h)
    U = np.zeros((n, 0))
    t_jit_loop, (X_jit, _, _) = best_of(lambda: js.simulate(x0, [], U, [], 0.0), a.repeat)

    lib = hand_c(work)
    dp = ctypes.POINTER(ctypes.c_double)

    def run_hand():
        out = np.empty((n, 2 * N_OSC))  # a fresh output each call, as the other paths have
        lib.run(x0.ctypes.data_as(dp), h, n, out.ctypes.data_as(dp))
        return out
    t_hand, X_hand = best_of(run_hand, a.repeat)

    t_vm, r_vm = best_of(lambda: simulate(m, t_end, method="rk4", h=h, jit=False, warn=False), 1)

    # accuracy: RK4 at h against RK4 at h/4 (Richardson-extrapolated reference)
    js4 = jit_stepper(m, method="rk4", h=h / 4)
    X4, _, _ = js4.simulate(x0, [], np.zeros((4 * n, 0)), [], 0.0)
    js2 = jit_stepper(m, method="rk4", h=h / 2)
    X2, _, _ = js2.simulate(x0, [], np.zeros((2 * n, 0)), [], 0.0)
    ref = X4[-1] + (X4[-1] - X2[-1]) / 15.0
    err_rk4 = np.max(np.abs(X_jit[-1] - ref))

    from scipy.integrate import solve_ivp
    f = rhs_numpy()
    scipy_rows = []
    for meth in ("RK45", "DOP853"):
        chosen = None
        for rtol in 10.0 ** -np.arange(3, 14):
            sol = solve_ivp(f, (0.0, t_end), x0, method=meth, rtol=rtol, atol=rtol * 1e-2)
            err = np.max(np.abs(sol.y[:, -1] - ref))
            if err >= err_rk4:
                chosen = (rtol, err, sol.nfev)
            else:
                break
        if chosen is None:  # even the loosest tolerance is more accurate: time that one
            chosen = (1e-3, err, sol.nfev)
        rtol = chosen[0]
        t_sp, _ = best_of(lambda: solve_ivp(f, (0.0, t_end), x0, method=meth, rtol=rtol, atol=rtol * 1e-2), 1)
        scipy_rows.append((meth, rtol, chosen[1], chosen[2], t_sp))

    same = np.max(np.abs(X_jit - X_hand)) / np.max(np.abs(X_hand))
    print(f"RK4, 40-state nonlinear chain, {n} steps of h = {h:g} s (t_end = {t_end:g} s); best of {a.repeat}")
    print(f"RK4 error at t_end: {err_rk4:.2e} (vs RK4 at h/4, extrapolated); jit vs hand C max rel diff {same:.1e}")
    print(f"one-off generation + compile: {t_compile:.2f} s (then cached)")
    print(f"{'path':44s} {'time [s]':>10s} {'ratio':>10s}")
    rows = [
        ("hand-written C loop (ctypes)", t_hand, 1.0),
        ("jit stepper .simulate (C loop only)", t_jit_loop, t_jit_loop / t_hand),
        ("simulate(jit=True)", t_jit, t_jit / t_hand),
        ("simulate(jit=False) (CasADi mapaccum)", t_vm, t_vm / t_hand),
    ]
    for meth, rtol, err, nfev, t_sp in scipy_rows:
        rows.append((f"solve_ivp {meth} rtol={rtol:.0e} (err {err:.1e}, {nfev} fevals)", t_sp, t_sp / t_hand))
    for label, t, r in rows:
        print(f"{label:44s} {t:10.4f} {r:9.2f}x")
    print()
    print(f"simulate(jit=True) / hand C          = {t_jit / t_hand:6.2f}   (aim <= 1.5)")
    print(f"jit C loop / hand C                  = {t_jit_loop / t_hand:6.2f}")
    print(f"simulate(jit=False) / simulate(jit)  = {t_vm / t_jit:6.1f}   (aim >= 10)")
    for meth, rtol, err, nfev, t_sp in scipy_rows:
        print(f"solve_ivp {meth:6s} / simulate(jit)    = {t_sp / t_jit:6.1f}   (aim >= 100)")
    assert np.allclose(r_jit["x0"], r_vm["x0"], rtol=1e-10, atol=1e-12), "jit and CasADi paths disagree"


if __name__ == "__main__":
    main()

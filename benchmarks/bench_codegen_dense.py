"""Generated C with exact delays: the dense history (method of steps) against the shift registers.

``codegen(..., delay_history="dense")`` against the default ``"register"`` C, both
through ``jit_stepper`` (the same generated module as ``codegen``, -O2), on:

* x' = -x - 2 x(t - 0.37), x = 1 before 0 (τ off every step grid), RK4 to t = 1:
  the error against the exact solution (the method of steps in sympy) and the
  time per step, for h = 0.1/2^k — the accuracy each history buys per step;
* the same model with τ/h = 3700: the generation + compile time (the register
  graph grows with τ/h, the dense one does not) and the time per step;
* the bundled ``lpre_engine`` (13 states, 3 algebraic variables, five delays),
  h = 1.5e-4 s: the time per step.

Times are the best CPU time of the calling thread (``time.thread_time``) over
repeated calls.

Run: ``.venv/bin/python benchmarks/bench_codegen_dense.py``
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import lpre_sym as ls  # noqa: E402
from lpre_sym import jit_stepper  # noqa: E402
from tests.shared import dde_method_of_steps  # noqa: E402


def scalar(tau=0.37):
    m = ls.Model("dde1")
    x = m.state("x", 1.0)
    u = m.input("u", 0.0)   # 0 for the accuracy; 1 for the timings (no decay into subnormal numbers)
    m.ode(x, -x - 2 * m.delay(x, tau, name="d") + u)
    return m


def exact(t_end=1):
    """x(t_end) of the scalar model with u = 0: the method of steps in sympy."""
    return dde_method_of_steps(sp.Integer(-1), sp.Integer(-2), sp.Rational(37, 100), sp.Integer(t_end))


def per_step(js, n, u=None, repeats=5):
    best = np.inf
    for _ in range(repeats):
        t0 = time.thread_time()
        X, *_ = js.run_sampled(js.x0, None, js.p0, 0.0, n, keep=[n - 1], u=u)
        best = min(best, time.thread_time() - t0)
    return best / n, X


def main():
    cache = tempfile.mkdtemp()
    ref = exact()
    print("x' = -x - 2 x(t - 0.37), RK4 to t = 1: error against the exact solution, time per step")
    print(f"{'h':>10} {'dense err':>11} {'register err':>13} {'ratio':>7} {'dense ns':>9} {'register ns':>12}")
    for k in range(5):
        h = 0.1 / 2**k
        n = int(round(1.0 / h))
        row = {}
        for hist in ("dense", "register"):
            js = jit_stepper(scalar(), method="rk4", h=h, delays="exact", delay_history=hist, cache=cache)
            _, X = per_step(js, n, u=[0.0], repeats=1)
            row[hist] = abs(X[-1, 0] - ref)
            row[hist + "_t"] = per_step(js, 200_000, u=[1.0])[0]
        print(f"{h:10.5f} {row['dense']:11.3e} {row['register']:13.3e} {row['register'] / row['dense']:7.1f} "
              f"{1e9 * row['dense_t']:9.1f} {1e9 * row['register_t']:12.1f}")
    print("\nτ/h = 3700 (h = 1e-4): generation + compile, time per step")
    for hist in ("dense", "register"):
        t0 = time.perf_counter()
        js = jit_stepper(scalar(), method="rk4", h=1e-4, delays="exact", delay_history=hist,
                         cache=tempfile.mkdtemp())
        gen = time.perf_counter() - t0
        print(f"  {hist:9s} build {gen:6.2f} s   {1e9 * per_step(js, 200_000, u=[1.0])[0]:7.1f} ns/step")
    print("\nlpre_engine (five delays, DAE), h = 1.5e-4 s, input P1 = 0.6: time per step")
    m = ls.load_model("lpre_engine")
    t = {}
    for hist in ("dense", "register"):
        js = jit_stepper(m, method="rk4", h=1.5e-4, delays="exact", delay_history=hist, cache=cache)
        t[hist] = per_step(js, 20_000, u=[0.6])[0]
        print(f"  {hist:9s} {1e9 * t[hist]:9.1f} ns/step")
    print(f"  dense / register: {t['dense'] / t['register']:.2f}")


if __name__ == "__main__":
    main()

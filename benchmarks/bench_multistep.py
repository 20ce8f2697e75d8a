"""Paper 2's multistep methods compiled, on the 40-state model of ``bench_simulate``.

The model (slow nonlinear oscillators driven through actuators with time
constants down to 45 µs) is the case paper 2 (Nei, 2022) argues about:

* an Adams method takes one right-hand-side evaluation per step against
  RK4's four, but its stability interval on the real axis is shorter (AB2 1,
  AB4 0.3 against RK4's 2.785), so at the step the fast actuators allow it
  is not cheaper;
* an implicit method (BDF2, trapezoid) is stable at any step, but its
  accuracy region is like an explicit method's of the same order, and each
  step solves a Newton system.

Printed for each method: the largest stable step (``step_advice``), the step
used, steps, right-hand-side evaluations, CPU time of the compiled run
(``jit=True``, thread time, the best of three, compilation excluded), the max
error against LSODA at rtol 1e-12, and the time ratio to compiled RK4 at its
own largest safe step. Then the compiled run against the CasADi ``mapaccum``
run of the same method (``jit=False``). Not a test: run it by hand,

    .venv/bin/python -m benchmarks multistep
"""
import time
import warnings
from pathlib import Path
import sys

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_simulate import N_ACT, N_OSC, build, rhs  # noqa: E402

from lpre_sym import linearize  # noqa: E402
from lpre_sym.methods import step_advice  # noqa: E402
from lpre_sym import simulate  # noqa: E402

T_END = 2.0


def _best(fun, n=3):
    out, best = None, np.inf
    for _ in range(n):
        t0 = time.thread_time()
        out = fun()
        best = min(best, time.thread_time() - t0)
    return out, best


def main():
    m = build()
    t_eval = np.linspace(0, T_END, 201)
    y0 = np.zeros(2 * N_OSC + N_ACT)
    ref = solve_ivp(rhs, (0, T_END), y0, method="LSODA", rtol=1e-12, atol=1e-14, t_eval=t_eval).y
    names = [f"x{i}" for i in range(N_OSC)] + [f"v{i}" for i in range(N_OSC)] + [f"a{j}" for j in range(N_ACT)]
    eigs = np.linalg.eigvals(linearize(m, op={n: 0.0 for n in names}).A)   # the Jacobian at the start
    rows = []
    for name, h in (("rk4", None), ("ab2", None), ("ab4", None), ("bdf2", 1e-3), ("trapezoid", 1e-3)):
        adv = step_advice(eigs, method=name)
        hs = adv.h_stable
        h_used = h if h is not None else 0.9 * hs
        h_used = T_END / np.ceil(T_END / h_used)     # a whole number of steps
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            simulate(m, T_END, method=name, h=h_used, t_out=t_eval, jit=True)     # compile once
            res, t = _best(lambda: simulate(m, T_END, method=name, h=h_used, t_out=t_eval, jit=True))
        err = np.max(np.abs(np.vstack([res[n] for n in names]) - ref))
        rows.append((name, hs, h_used, res.cost, t, err))
    t_rk4 = rows[0][4]
    print(f"{'method':10s} {'h_stable':>10s} {'h':>10s} {'steps':>7s} {'rhs evals':>10s} {'time':>9s} "
          f"{'max error':>10s} {'time / rk4':>10s}")
    for name, hs, h, cost, t, err in rows:
        print(f"{name:10s} {hs:10.3g} {h:10.3g} {cost['steps']:7d} {cost['rhs_evals']:10d} {1e3 * t:7.2f}ms "
              f"{err:10.2e} {t / t_rk4:9.2f}x")
    print("\ncompiled (jit=True) vs CasADi mapaccum (jit=False), same method and step:")
    for name, h in (("ab4", 1e-5), ("bdf2", 1e-3)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            simulate(m, 0.2, method=name, h=h, jit=False)
            _, t_py = _best(lambda: simulate(m, 0.2, method=name, h=h, jit=False))
            _, t_c = _best(lambda: simulate(m, 0.2, method=name, h=h, jit=True))
        print(f"  {name:5s} h = {h:g}: mapaccum {1e3 * t_py:.1f} ms, compiled {1e3 * t_c:.1f} ms: "
              f"{t_py / t_c:.1f}x faster")


if __name__ == "__main__":
    main()

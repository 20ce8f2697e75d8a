"""Fixed-step RK4 transient of a 40-state nonlinear model, 10^5 steps, against SciPy's solve_ivp (RK45).

SciPy runs at the tightest of a ladder of tolerances whose error is still equal
to or worse than ours (so it is not asked for more accuracy than we deliver);
both errors are measured against a DOP853 reference at rtol = 1e-13.
Prints the times and their ratio. Not a test: run it by hand,

    .venv/bin/python benchmarks/bench_simulate.py
"""
import time
import warnings

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from lpre_sym.model import Model
from lpre_sym.simulate import simulate

N_OSC = 20                        # 20 nonlinear oscillators = 40 states
T_END, H = 10.0, 1e-4             # 10^5 steps
rng = np.random.default_rng(1)
W = 2 * np.pi * np.linspace(2.0, 40.0, N_OSC)        # 2 … 40 Hz
ZETA = rng.uniform(0.05, 0.2, N_OSC)
K = 0.3 * W**2                                       # coupling to the neighbour


def build():
    m = Model("chain40")
    u = m.input("u", 1.0)
    xs, vs = [], []
    for i in range(N_OSC):
        xs.append(m.state(f"x{i}", 0.0))
        vs.append(m.state(f"v{i}", 0.0))
    for i in range(N_OSC):
        drive = u if i == 0 else ca.tanh(xs[i - 1])
        m.ode(xs[i], vs[i])
        m.ode(vs[i], -2 * ZETA[i] * W[i] * vs[i] - W[i] ** 2 * (xs[i] + 0.5 * xs[i] ** 3) + K[i] * drive)
    return m


def rhs(t, y):
    x, v = y[0::2], y[1::2]
    drive = np.concatenate([[1.0], np.tanh(x[:-1])])
    dy = np.empty_like(y)
    dy[0::2] = v
    dy[1::2] = -2 * ZETA * W * v - W**2 * (x + 0.5 * x**3) + K * drive
    return dy


def main():
    m = build()
    y0 = np.zeros(2 * N_OSC)
    t_eval = np.linspace(0, T_END, 1001)
    ref = solve_ivp(rhs, (0, T_END), y0, method="DOP853", rtol=1e-13, atol=1e-13, t_eval=t_eval)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        res = simulate(m, T_END, method="rk4", h=H, t_out=t_eval)
        t_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = simulate(m, T_END, method="rk4", h=H, t_out=t_eval)   # stepper cached? no: same cost again
        t_ours2 = time.perf_counter() - t0
    ours = np.vstack([res[f"{k}{i}"] for i in range(N_OSC) for k in "xv"])
    err_ours = np.max(np.abs(ours - ref.y))
    print(f"lpre_sym rk4: {res.cost['steps']} steps, {t_ours:.3f} s (second run {t_ours2:.3f} s), "
          f"max error {err_ours:.2e}")

    chosen = None
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
        t0 = time.perf_counter()
        sol = solve_ivp(rhs, (0, T_END), y0, method="RK45", rtol=rtol, atol=rtol * 1e-2, t_eval=t_eval)
        dt = time.perf_counter() - t0
        err = np.max(np.abs(sol.y - ref.y))
        print(f"  scipy RK45 rtol={rtol:.0e}: {sol.nfev} rhs evals, {dt:.3f} s, max error {err:.2e}")
        if err >= err_ours:
            chosen = (rtol, dt, err)
        else:
            break
    if chosen is None:
        print("scipy is more accurate than lpre_sym at every tolerance tried; no equal-accuracy comparison")
        return
    rtol, dt, err = chosen
    print(f"scipy RK45 at rtol={rtol:.0e} (error {err:.2e} >= ours {err_ours:.2e}): {dt:.3f} s")
    print(f"ratio scipy / lpre_sym = {dt / min(t_ours, t_ours2):.1f}x")


if __name__ == "__main__":
    main()

"""Fixed-step RK4 transient of a 40-state nonlinear model, 10^5 steps, against SciPy's solve_ivp (RK45).

The model is the situation paper 2 is about: slow nonlinear oscillators
(1 … 20 Hz) driven through actuators whose small time constants (down to
45 µs, |λ| up to 2.2e4 s⁻¹) need no accuracy but bound the step of any
explicit method. RK4 with h = 1e-4 s is stable (h|λ| <= 2.2 < 2.785).

SciPy runs at the tightest of a ladder of tolerances whose error is still equal
to or worse than ours (it is not asked for more accuracy than we deliver);
both errors are measured against LSODA at rtol = 1e-12 on 1001 output points.
Prints the times (CPU time of the calling thread, robust to other processes on
the machine and to idle BLAS threads) and their ratio. Then the cost of the step check
(``warn=True``): ``step_advice`` over 40 / 200 / 800 eigenvalues, vectorised,
against the per-eigenvalue ray scans it replaced (``boundary_along_ray`` once
per eigenvalue and region, measured in the same run), and a repeated 100-step
call of the 40-state model (stepper, step check and compiled library cached)
against ``solve_ivp`` on the same span. Last, the Python cost of a short compiled run (2 states, 100 steps,
held / traced / sampled input) per call against ``solve_ivp`` (``--short``: only these). Not a test: run it by hand,

    .venv/bin/python benchmarks/bench_simulate.py
"""
import sys
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lpre_sym.model import Model  # noqa: E402
from lpre_sym import simulate  # noqa: E402
# the 40-state cascade (bench_multistep reads N_OSC, N_ACT, build and rhs from here)
from tests.shared import N_ACT, N_OSC  # noqa: E402
from tests.shared import cascade_model as build  # noqa: E402
from tests.shared import cascade_rhs as rhs  # noqa: E402

T_END, H = 10.0, 1e-4             # 10^5 steps


def main():
    m = build()
    y0 = np.zeros(2 * N_OSC + N_ACT)
    t_eval = np.linspace(0, T_END, 1001)
    t0 = time.thread_time()
    ref = solve_ivp(rhs, (0, T_END), y0, method="LSODA", rtol=1e-12, atol=1e-14, t_eval=t_eval)
    print(f"reference LSODA: {time.thread_time() - t0:.2f} s")
    names = [f"x{i}" for i in range(N_OSC)] + [f"v{i}" for i in range(N_OSC)] + [f"a{j}" for j in range(N_ACT)]

    times = []
    for _ in range(2):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.thread_time()
            res = simulate(m, T_END, method="rk4", h=H, t_out=t_eval)
            times.append(time.thread_time() - t0)
    t_ours = min(times)
    ours = np.vstack([res[n] for n in names])
    err_ours = np.max(np.abs(ours - ref.y))
    print(f"lpre_sym rk4: {res.cost['steps']} steps, {res.cost['rhs_evals']} rhs evals, "
          f"{t_ours:.3f} s (whole simulate call: build, step check, run), max error {err_ours:.2e}")

    chosen = None
    for rtol in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
        t0 = time.thread_time()
        sol = solve_ivp(rhs, (0, T_END), y0, method="RK45", rtol=rtol, atol=rtol * 1e-3, t_eval=t_eval)
        dt = time.thread_time() - t0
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
    print(f"ratio scipy / lpre_sym = {dt / t_ours:.1f}x (aim: 20x without compilation)")


def step_check_costs():
    from lpre_sym.methods import boundary_along_ray, step_advice

    rng = np.random.default_rng(1)
    print("\nstep advice (RK4), vectorised over the eigenvalues vs one ray scan per eigenvalue and region:")
    for n in (40, 200, 800):
        half = n // 2
        lam = np.concatenate([-rng.uniform(1.0, 2e4, n - half),
                              -rng.uniform(0.1, 50, half // 2) + 1j * rng.uniform(1, 500, half // 2)])
        lam = np.concatenate([lam, lam[n - half:].conj()])
        t0 = time.thread_time()    # CPU time of this thread: robust to the machine's load
        adv = step_advice(lam, method="rk4")
        t_vec = time.thread_time() - t0
        t0 = time.thread_time()
        for v, _, _ in adv.table:
            boundary_along_ray("rk4", v, "accuracy")
            boundary_along_ray("rk4", v, "stability")
        t_loop = time.thread_time() - t0
        print(f"  {n:4d} eigenvalues ({len(adv.table)} rays): {t_vec:.3f} s vs {t_loop:.3f} s per ray: "
              f"{t_loop / t_vec:.1f}x faster")
    m = build()
    y0 = np.zeros(2 * N_OSC + N_ACT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for jit in (False, True):
            t0 = time.perf_counter()    # wall time: the compiler runs in a child process
            simulate(m, 100 * H, method="rk4", h=H, jit=jit)
            first = time.perf_counter() - t0
            reps = []
            for _ in range(10):
                t0 = time.thread_time()
                simulate(m, 100 * H, method="rk4", h=H, jit=jit)
                reps.append(time.thread_time() - t0)
            t_ivp = min(_timed(lambda: solve_ivp(rhs, (0, 100 * H), y0, method="RK45", rtol=1e-6, atol=1e-9))
                        for _ in range(10))
            print(f"100-step call, 40 states, warn=True, jit={jit}: first {first:.3f} s wall (build"
                  f"{', compile' if jit else ''}), then {1e3 * min(reps):.2f} ms vs solve_ivp RK45 "
                  f"{1e3 * t_ivp:.2f} ms: {t_ivp / min(reps):.1f}x faster (aim > 1)")


def _timed(fun):
    t0 = time.thread_time()
    fun()
    return time.thread_time() - t0


def osc2():
    m = Model("osc2")
    x, v, u = m.state("x", 1.0), m.state("v", 0.0), m.input("u", 1.0)
    m.ode(x, v)
    m.ode(v, -4 * x - 0.4 * v + u)
    return m


def per_call(fun, seconds=1.0, at_least=200):
    """The shortest wall time of one call, over at least ``at_least`` calls and ``seconds`` of calls."""
    best, n, t_all = np.inf, 0, time.perf_counter()
    while n < at_least or time.perf_counter() - t_all < seconds:
        t0 = time.perf_counter()
        fun()
        best = min(best, time.perf_counter() - t0)
        n += 1
    return best


def short_calls():
    """The Python cost of a short compiled run: a 2-state ODE over 100 RK4 steps with jit=True (the step loop in
    C), per call once compiled, with its input held, traced (a CasADi expression of t) and sampled (a numpy
    callable), against solve_ivp RK45 (rtol 1e-6) on the same span; and the share of the call spent in the
    compiled loop's call (JitStepper.run_sampled, timed inside the same calls; for a time-varying input it
    includes the input's evaluation, which it asks for)."""
    from lpre_sym import JitStepper

    print("\nshort compiled runs (2 states, 100 RK4 steps, jit=True), per call once compiled, wall time:")
    m = osc2()
    cases = (("held input", None, lambda t: 1.0),
             ("traced input 1 + 0.1 sin t", {"u": lambda t: 1 + 0.1 * ca.sin(t)}, lambda t: 1 + 0.1 * np.sin(t)),
             ("sampled input (np.interp)", {"u": lambda t: np.interp(t, [0.0, 1.0], [1.0, 2.0])},
              lambda t: np.interp(t, [0.0, 1.0], [1.0, 2.0])))
    run_c = JitStepper.run_sampled
    spent = [0.0]

    def timed_c(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return run_c(self, *a, **k)
        finally:
            spent[0] = time.perf_counter() - t0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for label, inputs, u_of in cases:
            best = [np.inf, 0.0]

            def ours():
                t0 = time.perf_counter()
                simulate(m, 100 * 1e-3, method="rk4", h=1e-3, jit=True, inputs=inputs)
                dt = time.perf_counter() - t0
                if dt < best[0]:
                    best[:] = dt, spent[0]
            ours()
            JitStepper.run_sampled = timed_c
            try:
                per_call(ours)
            finally:
                JitStepper.run_sampled = run_c
            t_ours, c_share = best

            def osc2_rhs(t, y):
                return np.array([y[1], -4 * y[0] - 0.4 * y[1] + u_of(t)])
            t_ivp = per_call(lambda: solve_ivp(osc2_rhs, (0.0, 0.1), [1.0, 0.0], method="RK45", rtol=1e-6, atol=1e-9))
            print(f"  {label}: {1e6 * t_ours:.0f} µs per call, of which {1e6 * c_share:.0f} µs in the compiled "
                  f"loop's call (JitStepper.run_sampled, the inputs it asks for included); solve_ivp RK45 "
                  f"{1e6 * t_ivp:.0f} µs: {t_ivp / t_ours:.1f}x faster")


if __name__ == "__main__":
    import sys

    if "--short" in sys.argv:   # only the short-call rows: python benchmarks/bench_simulate.py --short
        short_calls()
    else:
        main()
        step_check_costs()
        short_calls()

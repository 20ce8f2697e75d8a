"""Exact-delay transients against JiTCDDE: Mackey–Glass and a 20-state line with 3 delays.

JiTCDDE (an optional dependency of the benchmarks: ``pip install 'lpre_sym[bench]'``) is a dedicated DDE
solver: it generates C from symbolic right-hand sides, compiles it, and integrates with Bogacki–Shampine
3(2) over a cubic Hermite history. We run it at atol = rtol = 1e-5 and 1e-8, with the constant past
smoothed by ``adjust_diff``; both solvers' errors are measured against the method of steps with scipy's
DOP853 at rtol = 1e-12 on the output grid. lpre_sym runs RK4 with exact delays at the largest step
h = τ_min / (7.3 · 2^k) whose error is equal to or below JiTCDDE's (τ never on the step grid), compiled
(``jit=True``) and not, and ``merson-adaptive`` and ``bs32-adaptive`` (JiTCDDE's pair) at the loosest rtol (of a
half-decade ladder, atol = rtol / 100) as accurate, compiled (the whole adaptive loop in C) and not.

Printed: end-to-end times (model, code generation, compilation and the run, from an empty JIT cache) and
the per-run times once compiled (the best of at least 5 runs and of 0.5 s of runs), split into the time in
the compiled loop and the Python around it (the set-up of a short run), with the ratios JiTCDDE / lpre_sym. Without JiTCDDE the peer is the method-of-steps reference itself (solve_ivp interval by
interval) at the loosest tolerance of a ladder whose error is still at or below ours. Not a test: run it by hand,

    .venv/bin/python -m benchmarks dde
"""
import math
import os
import tempfile
import time
import warnings

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from lpre_sym.model import Model
from lpre_sym import simulate

# ---------------------------------------------------------------------------
# the problems
# ---------------------------------------------------------------------------

MG = dict(beta=0.2, gamma=0.1, n=10, tau=17.0, x0=0.5, t_end=100.0, dt_out=0.5)
LINE = dict(n=20, taus=(0.25, 0.37, 1.1), at=(7, 14), T=0.1, T0=0.3, k=0.8, t_end=40.0, dt_out=0.1)


def mg_model():
    m = Model("mackey_glass")
    x = m.state("x", MG["x0"])
    xd = m.delay(x, MG["tau"], name="d")
    m.ode(x, MG["beta"] * xd / (1 + xd ** MG["n"]) - MG["gamma"] * x)
    return m


def mg_rhs(t, y, past):
    xd = past(t - MG["tau"])[0]
    return np.array([MG["beta"] * xd / (1 + xd ** MG["n"]) - MG["gamma"] * y[0]])


def mg_jitc(y, t):
    xd = y(0, t - MG["tau"])
    return [MG["beta"] * xd / (1 + xd ** MG["n"]) - MG["gamma"] * y(0)]


def line_model():
    """A feed line of 20 lags; two segments see their upstream neighbour delayed, the head a delayed
    saturating feedback from the end."""
    n, (t1, t2, t3), (i1, i2) = LINE["n"], LINE["taus"], LINE["at"]
    m = Model("line20")
    xs = [m.state(f"x{i}", 0.0) for i in range(n)]
    m.ode(xs[0], (1 - xs[0] - LINE["k"] * ca.tanh(m.delay(xs[-1], t3, name="fb"))) / LINE["T0"])
    for i in range(1, n):
        up = m.delay(xs[i - 1], t1 if i == i1 else t2, name=f"d{i}") if i in (i1, i2) else xs[i - 1]
        m.ode(xs[i], (up - xs[i]) / LINE["T"])
    return m


def line_rhs(t, y, past):
    n, (t1, t2, t3), (i1, i2) = LINE["n"], LINE["taus"], LINE["at"]
    up = np.concatenate([[0.0], y[:-1]])
    up[i1] = past(t - t1)[i1 - 1]
    up[i2] = past(t - t2)[i2 - 1]
    out = (up - y) / LINE["T"]
    out[0] = (1 - y[0] - LINE["k"] * np.tanh(past(t - t3)[n - 1])) / LINE["T0"]
    return out


def line_jitc(y, t):
    import symengine

    n, (t1, t2, t3), (i1, i2) = LINE["n"], LINE["taus"], LINE["at"]
    f = [(1 - y(0) - LINE["k"] * symengine.tanh(y(n - 1, t - t3))) / LINE["T0"]]
    for i in range(1, n):
        up = y(i - 1, t - (t1 if i == i1 else t2)) if i in (i1, i2) else y(i - 1)
        f.append((up - y(i)) / LINE["T"])
    return f


TOLS = (1e-5, 1e-8)       # JiTCDDE's atol = rtol: an engineering accuracy, and a tight one
REPEAT = 5                # per-run times: the best of at least this many runs once compiled,
RUN_SECONDS = 0.5         # and of as many as fit in this time
ADAPTIVE = ("merson-adaptive", "bs32-adaptive")   # with exact delays; jit=True runs the whole loop in C
RTOLS = tuple(10.0 ** (-k / 2) for k in range(8, 23))   # their ladder, half decades 1e-4 … 1e-11 (atol = rtol/100)

PROBLEMS = {
    "Mackey–Glass (1 state, τ = 17)": (mg_model, mg_rhs, mg_jitc, [MG["tau"]], [MG["x0"]], MG),
    "line (20 states, 3 delays)": (line_model, line_rhs, line_jitc, list(LINE["taus"]), [0.0] * LINE["n"], LINE),
}


# ---------------------------------------------------------------------------
# the method-of-steps reference (and fallback peer)
# ---------------------------------------------------------------------------

def method_of_steps(rhs, taus, x0, t_end, t_eval, rtol=1e-12, levels=6):
    """solve_ivp (DOP853) interval by interval between the breaking points, no interval longer than
    the shortest delay; the dense output of the finished intervals is the history."""
    taus = np.asarray(taus, float)
    pts, front = {0.0}, {0.0}
    for _ in range(levels):
        front = {a + b for a in front for b in taus if a + b < t_end}
        pts |= front
    cuts = [0.0]
    for k in sorted(pts | {t_end})[1:]:
        while k - cuts[-1] > taus.min():
            cuts.append(cuts[-1] + taus.min())
        if k - cuts[-1] > 1e-12:
            cuts.append(k)
    sols, starts = [], []
    x = np.asarray(x0, float)
    cur = [x]

    def past(t):
        if t < 0 or not sols:
            return np.asarray(x0, float) if t <= 0 or not sols else cur[0]
        i = int(np.searchsorted(starts, t, "right")) - 1
        a, b, so = sols[i]
        return so.sol(t) if t <= b else cur[0]

    for a, b in zip(cuts[:-1], cuts[1:]):
        so = solve_ivp(lambda t, y: rhs(t, y, past), (a, b), x, method="DOP853", rtol=rtol, atol=rtol * 1e-2,
                       dense_output=True)
        sols.append((a, b, so))
        starts.append(a)
        x = so.y[:, -1]
        cur[0] = x
    return np.array([past(t) for t in t_eval]).T


# ---------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------

def ours(build, t_end, h, t_eval, jit, method="rk4", c_loop=None, **kw):
    """First call (model, code generation, compilation, run) and the best repeated call; with ``c_loop`` (a
    list) the time the best repeated call spent inside the compiled loop is appended to it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = build()
        t0 = time.perf_counter()
        res = simulate(m, t_end, method=method, h=h, t_out=t_eval, jit=jit, warn=False, **kw)
        first = time.perf_counter() - t0
        probe = _c_loop_clock(m) if c_loop is not None else None
        again = best(lambda: simulate(m, t_end, method=method, h=h, t_out=t_eval, jit=jit, warn=False, **kw),
                     probe)
        if probe is not None:
            again, in_c = again
            c_loop.append(in_c)
    return np.vstack([res[n] for n in res.names["states"]]), first, again, res.cost["steps"]


def _c_loop_clock(m):
    """A clock of the compiled DDE loops (lpre_sym.integrate.dde_native._Driver) memoised on the model's System: each loop's
    C function wrapped to add its time; ``clock()`` reads and resets the total."""
    from lpre_sym.integrate.dde_native import _Driver

    spent = [0.0]

    def wrap(drv):
        run = drv.run

        def timed(*args):
            t0 = time.perf_counter()
            try:
                return run(*args)
            finally:
                spent[0] += time.perf_counter() - t0
        drv.run = timed

    found = []

    def walk(v):
        if isinstance(v, _Driver):
            wrap(v)
            found.append(v)
        elif isinstance(v, dict):
            for w in v.values():
                walk(w)
        elif isinstance(v, (tuple, list)):
            for w in v:
                walk(w)
    walk(m.system().__dict__.get("_lpre_memo", {}))   # the memo rule's tables (lpre_sym.core.memo)
    if not found:
        raise RuntimeError("no compiled DDE loop memoised on the model's System: the C loop cannot be timed")

    def clock():
        t, spent[0] = spent[0], 0.0
        return t
    return clock


def best(run, probe=None):
    """The shortest of at least REPEAT runs, repeated until RUN_SECONDS have passed (sub-millisecond runs on a
    shared machine need many samples; the same rule for both solvers). With ``probe`` (a clock read and reset
    after each run): ``(shortest, the probe's reading in that run)``."""
    t_all = time.perf_counter()
    again, at, n = math.inf, 0.0, 0
    if probe is not None:
        probe()
    while n < REPEAT or (time.perf_counter() - t_all < RUN_SECONDS and n < 500):
        t0 = time.perf_counter()
        run()
        dt = time.perf_counter() - t0
        seen = probe() if probe is not None else 0.0
        if dt < again:
            again, at = dt, seen
        n += 1
    return (again, at) if probe is not None else again


def fresh_cache(fun):
    """fun() with an empty JIT cache, so that compilation is part of the time."""
    with tempfile.TemporaryDirectory() as cache:
        old = os.environ.get("LPRE_SYM_CACHE")
        os.environ["LPRE_SYM_CACHE"] = cache
        try:
            return fun()
        finally:
            if old is None:
                os.environ.pop("LPRE_SYM_CACHE")
            else:
                os.environ["LPRE_SYM_CACHE"] = old


def jitc(f_of, n, x0, t_eval, tol):
    from jitcdde import jitcdde, t, y

    t0 = time.perf_counter()
    dde = jitcdde(f_of(y, t), n=n, verbose=False)
    # JiTCDDE builds its module with setuptools, which reads the pyproject.toml of the working directory
    # (this repository's: its newer metadata fails an older setuptools' check): build in a directory of its own
    with tempfile.TemporaryDirectory() as work:
        here = os.getcwd()
        os.chdir(work)
        try:
            dde.compile_C(verbose=False)
        finally:
            os.chdir(here)

    def run():
        dde.purge_past()
        dde.constant_past(x0, time=0.0)
        dde.set_integration_parameters(atol=tol, rtol=tol)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # (adjust_diff's notes, and integrate's on output times closer
            dde.adjust_diff()                 # than its last step: hundreds of lines otherwise)
            return np.array([dde.integrate(T) for T in t_eval[1:]]).T

    out = run()
    first = time.perf_counter() - t0
    again = best(run)
    return np.hstack([np.asarray(x0, float)[:, None], out]), first, again


def compare(build, rhs, f_jitc, taus, x0, P, t_eval, ref, tol, have_jitc):
    """One problem at one JiTCDDE tolerance (or, without JiTCDDE, one target error)."""
    if have_jitc:
        Yj, tj_first, tj_again = jitc(f_jitc, len(x0), x0, t_eval, tol)
        target = float(np.max(np.abs(Yj - ref)))
        print(f"JiTCDDE atol = rtol = {tol:.0e}: error {target:.2e}; end to end (symbols, C, compile, run) "
              f"{tj_first:.2f} s, run once compiled {tj_again * 1e3:.1f} ms")
    else:
        target = tol
        print(f"target error {target:.0e}")
    # RK4: the largest h = tau_min / (7.3 2^k) at or below the peer's error
    h = None
    for k in range(14):
        hk = min(taus) / 7.3 / 2 ** k
        Y, *_ = ours(build, P["t_end"], hk, t_eval, False)
        err = float(np.max(np.abs(Y - ref)))
        if err <= target:
            h, err_ours = hk, err
            break
    if h is None:
        print("lpre_sym RK4 did not reach the peer's error within 14 halvings")
        return
    in_c = []
    _, tc_first, tc_again, steps = fresh_cache(lambda: ours(build, P["t_end"], h, t_eval, True, c_loop=in_c))
    _, tp_first, tp_again, _ = ours(build, P["t_end"], h, t_eval, False)
    print(f"lpre_sym RK4 h = τ_min/{min(taus) / h:.4g} ({steps} steps): error {err_ours:.2e}; "
          f"jit: end to end {tc_first:.2f} s, run once compiled {tc_again * 1e3:.3f} ms (of which "
          f"{in_c[0] * 1e3:.3f} ms in the compiled loop, {(tc_again - in_c[0]) * 1e6:.0f} µs in Python); "
          f"no jit: end to end {tp_first:.2f} s, run again {tp_again * 1e3:.1f} ms")
    # the adaptive methods with exact delays, compiled (the whole loop in C): the loosest rtol of a ladder at
    # or below the peer's error (found with jit=True, which takes the same steps as jit=False)
    adaptive = {}
    for meth in ADAPTIVE:
        for rtol in RTOLS:
            Ya, *_ = ours(build, P["t_end"], 0.01, t_eval, True, method=meth, rtol=rtol, atol=rtol * 1e-2)
            err_a = float(np.max(np.abs(Ya - ref)))
            if err_a <= target:
                break
        else:
            print(f"lpre_sym {meth} did not reach the peer's error down to rtol = {RTOLS[-1]:.0e}")
            continue
        kw = dict(method=meth, rtol=rtol, atol=rtol * 1e-2)
        in_c = []
        _, ta_first, ta_again, a_steps = fresh_cache(lambda: ours(build, P["t_end"], 0.01, t_eval, True, c_loop=in_c,
                                                                  **kw))
        _, _, tn_again, _ = ours(build, P["t_end"], 0.01, t_eval, False, **kw)
        adaptive[meth] = (ta_first, ta_again)
        print(f"lpre_sym {meth} rtol = {rtol:.1e} ({a_steps} steps): error {err_a:.2e}; jit (the loop in C): end "
              f"to end {ta_first:.2f} s, run once compiled {ta_again * 1e3:.3f} ms "
              f"({ta_again / a_steps * 1e6:.2f} µs per step, set-up included; of which {in_c[0] * 1e3:.3f} ms in "
              f"the compiled loop, {(ta_again - in_c[0]) * 1e6:.0f} µs in Python); no jit (a Python loop over steps): "
              f"run {tn_again * 1e3:.1f} ms ({tn_again / ta_again:.0f}x the compiled run)")
    if have_jitc:
        print(f"ratio JiTCDDE / lpre_sym RK4 jit: end to end {tj_first / tc_first:.2f}x, "
              f"per run once compiled {tj_again / tc_again:.2f}x")
        print(f"ratio JiTCDDE / lpre_sym RK4 without compilation: end to end {tj_first / tp_first:.2f}x, "
              f"per run {tj_again / tp_again:.2f}x")
        for meth, (ta_first, ta_again) in adaptive.items():
            print(f"ratio JiTCDDE / lpre_sym {meth} jit: end to end {tj_first / ta_first:.2f}x, "
                  f"per run once compiled {tj_again / ta_again:.2f}x")
    else:
        for rt in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            t0 = time.perf_counter()
            Ym = method_of_steps(rhs, taus, x0, P["t_end"], t_eval, rtol=rt)
            dt = time.perf_counter() - t0
            if float(np.max(np.abs(Ym - ref))) <= err_ours:
                print(f"ratio method of steps (solve_ivp DOP853, rtol {rt:.0e}) / lpre_sym RK4 jit: "
                      f"{dt / tc_first:.2f}x end to end, {dt / tc_again:.2f}x per run")
                break


def main():
    try:
        import jitcdde  # noqa: F401
        have_jitc = True
    except ImportError:
        have_jitc = False
        print("JiTCDDE is not installed (pip install 'lpre_sym[bench]'): the peer is the method-of-steps "
              "reference (solve_ivp) at equal accuracy")
    for title, (build, rhs, f_jitc, taus, x0, P) in PROBLEMS.items():
        print(f"\n--- {title}, t = 0 … {P['t_end']:g} s ---")
        t_eval = np.arange(0.0, P["t_end"] + 1e-9, P["dt_out"])
        t0 = time.perf_counter()
        ref = method_of_steps(rhs, taus, x0, P["t_end"], t_eval)
        print(f"reference (method of steps, DOP853 rtol 1e-12): {time.perf_counter() - t0:.2f} s")
        for tol in TOLS:
            print(f"[{'JiTCDDE tolerance' if have_jitc else 'target'} {tol:.0e}]")
            compare(build, rhs, f_jitc, taus, x0, P, t_eval, ref, tol, have_jitc)


if __name__ == "__main__":
    main()

"""Compiled simulation against a hand-written C loop, CVODES, LSODA and SciPy's RK45.

A fixed-step RK4 transient of a 40-state nonlinear model (20 damped Duffing
oscillators in a chain, 1-2 Hz) with one output (the chain's energy), over
10^5 steps of h = 1 ms:

* the generated C (``codegen``) against the same RK4 on the same model written
  by hand in C, both computing and storing the states and the output of every
  step, each compiled with the same compiler and flags (gcc -O2, clang -O2,
  gcc -O3 -march=native, clang -O3 -march=native; all with -fno-math-errno)
  and called through ctypes;
* ``simulate(jit=True)`` (cache warm) against the hand C loop and against
  ``simulate(jit=False)`` (CasADi's virtual machine over ``mapaccum``), and a 100-step
  ``simulate(jit=True)`` call against ``solve_ivp`` on the same span;
* compiled RK4 (``simulate(jit=True, t_out=...)``) against CVODES
  (``simulate(method="cvodes")``) and SciPy's LSODA and RK45 at equal accuracy:
  each peer at the tightest of a ladder of tolerances whose error at t_end is
  still no smaller than RK4's (the peers are never asked for more accuracy),
  all returning the same 101 output times.

Times are the best CPU time of the calling thread (``time.thread_time``) over
repeated calls, so that other processes on a loaded machine do not enter the
ratios.

First, the scaling target of issue 28: ``linearize`` and ``codegen``'s generation
(the C files written, no compiler run) on the hydraulic line of
``bench_core.line`` (2 states and 1 algebraic variable per segment), 100 and 1,000
segments (200 and 2,000 states): 10× the states must cost at most 15× the time
(process CPU time, best of 3, each on a freshly built model so the CasADi
Functions' construction counts). ``--before`` also times the old paths at both
sizes (``linearize(sparse=False)``, ``codegen(check=True)``: the dense step check,
tens of seconds at 2,000 states).

Run: ``python -m benchmarks codegen [-- --scaling-only --before]`` or
``.venv/bin/python benchmarks/bench_codegen.py [--steps N] [--scaling-only] [--before]``
"""

import argparse
import ctypes
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lpre_sym.core.compiler import compile_c  # noqa: E402
from lpre_sym import codegen
from lpre_sym.model import Model  # noqa: E402
from lpre_sym import simulate  # noqa: E402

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
    energy = 0
    for i in range(N_OSC):
        energy = energy + 0.5 * vs[i] ** 2 + 0.5 * w[i] ** 2 * xs[i] ** 2
    m.output("energy", energy)
    return m


HAND_C = r"""
#include <string.h>
#define N %(n)d
#define H %(h)r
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
int run(const double *x0, int n_steps, double *out, double *yout) {
  double x[2 * N], k1[2 * N], k2[2 * N], k3[2 * N], k4[2 * N], tmp[2 * N];
  int s, i;
  memcpy(x, x0, sizeof x);
  for (s = 0; s < n_steps; ++s) {
    double e = 0.0;
    rhs(x, k1);
    for (i = 0; i < 2 * N; ++i) tmp[i] = x[i] + 0.5 * H * k1[i];
    rhs(tmp, k2);
    for (i = 0; i < 2 * N; ++i) tmp[i] = x[i] + 0.5 * H * k2[i];
    rhs(tmp, k3);
    for (i = 0; i < 2 * N; ++i) tmp[i] = x[i] + H * k3[i];
    rhs(tmp, k4);
    for (i = 0; i < 2 * N; ++i) x[i] += H / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    for (i = 0; i < N; ++i) e += 0.5 * x[2 * i + 1] * x[2 * i + 1] + 0.5 * W2[i] * x[2 * i] * x[2 * i];
    memcpy(out + (size_t)s * 2 * N, x, sizeof x);
    yout[s] = e;
  }
  return 0;
}
"""

CONFIGS = [("gcc", "-O2"), ("clang", "-O2"), ("gcc", "-O3 -march=native"), ("clang", "-O3 -march=native")]
AIMS = {"-O2": {"gcc": 1.2, "clang": 1.5}, "-O3 -march=native": {"gcc": 1.5, "clang": 1.5}}


def best_of(fun, repeat):
    """Best CPU time of the calling thread over ``repeat`` calls (robust to other processes on a loaded
    machine and to spinning BLAS threads; every path timed here runs in this thread)."""
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.thread_time()
        out = fun()
        best = min(best, time.thread_time() - t0)
    return best, out


def load_hand(work, cc, flags, h):
    src = HAND_C % dict(n=N_OSC, h=h, w2=", ".join(repr(float(v)) for v in omegas() ** 2), c=C_DAMP, b=BETA,
                        k=K_COUP)
    tag = (cc + flags).replace(" ", "").replace("-", "_").replace("=", "")
    Path(work, f"hand{tag}.c").write_text(src)
    lib_path = os.path.join(work, f"libhand{tag}.so")
    compile_c([cc], [f"hand{tag}.c"], lib_path, ["-std=c99", *flags.split(), "-fno-math-errno", "-fPIC", "-shared"],
             work)
    lib = ctypes.CDLL(lib_path)
    dp = ctypes.POINTER(ctypes.c_double)
    lib.run.argtypes = [dp, ctypes.c_int, dp, dp]
    return lib


def load_generated(work, files, cc, flags):
    tag = (cc + flags).replace(" ", "").replace("-", "_").replace("=", "")
    lib_path = os.path.join(work, f"libgen{tag}.so")
    compile_c([cc], [files["c"]], lib_path, ["-std=c99", *flags.split(), "-fno-math-errno", "-fPIC", "-shared"], work)
    lib = ctypes.CDLL(lib_path)
    dp = ctypes.POINTER(ctypes.c_double)
    lib.chain40_work_size.restype = ctypes.c_size_t
    lib.chain40_init.argtypes = [ctypes.c_void_p, dp, dp, dp, ctypes.c_double]
    lib.chain40_instance_run.argtypes = [ctypes.c_void_p, dp, ctypes.c_int, dp, ctypes.c_int, dp, dp, dp,
                                         ctypes.c_void_p, ctypes.c_void_p]
    return lib


SCALING_SEGMENTS = (100, 1000)   # 200 and 2,000 states
SCALING_AIM = 15.0


def _cpu_best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def scaling(before=False):
    """linearize and codegen (generation only) at 200 and 2,000 states; prints the ratios against the aim."""
    import warnings
    from benchmarks.bench_core import line
    from lpre_sym import linearize
    work = tempfile.mkdtemp(prefix="bench_codegen_scaling_")
    print(f"scaling on the line of bench_core (3 unknowns per segment, {SCALING_SEGMENTS} segments); process CPU "
          f"time, best of 3; aim: 10x the states <= {SCALING_AIM:g}x the time")
    rows = {}
    variants = [("linearize", lambda m: linearize(m)),
                ("codegen rk4 (generation)", lambda m: codegen(m, work, method="rk4", h=1e-4, overwrite=True))]
    if before:
        variants += [("linearize(sparse=False)", lambda m: linearize(m, sparse=False)),
                     ("codegen rk4 check=True", lambda m: codegen(m, work, method="rk4", h=1e-4, overwrite=True,
                                                                  check=True))]
    for label, fn in variants:
        ts = []
        for nseg in SCALING_SEGMENTS:
            models = iter([line(nseg) for _ in range(3)])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ts.append(_cpu_best(lambda: fn(next(models)), 3 if not label.endswith("True") else 1))
        rows[label] = ts
        ratio = ts[1] / ts[0]
        ok = "meets" if ratio <= SCALING_AIM else "MISSES"
        print(f"  {label:28s} {2 * SCALING_SEGMENTS[0]:>5d} states {ts[0]:8.3f} s   {2 * SCALING_SEGMENTS[1]:>5d} "
              f"states {ts[1]:8.3f} s   ratio {ratio:6.1f}x  ({ok} the aim)")
    shutil.rmtree(work, ignore_errors=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--h", type=float, default=1e-3)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--scaling-only", action="store_true", help="only the linearize/codegen scaling target")
    ap.add_argument("--before", action="store_true", help="also time the dense paths (slow)")
    a, _ = ap.parse_known_args()     # (python -m benchmarks codegen passes its own arguments through)
    scaling(a.before)
    if a.scaling_only:
        return
    n, h = a.steps, a.h
    t_end = n * h
    m = build_model()
    x0 = x_start()
    work = tempfile.mkdtemp(prefix="bench_codegen_")
    os.environ.setdefault("LPRE_SYM_CACHE", os.path.join(work, "cache"))
    dp = ctypes.POINTER(ctypes.c_double)
    files = codegen(m, work, method="rk4", h=h)

    print(f"RK4, 40-state nonlinear chain with 1 output, {n} steps of h = {h:g} s (t_end = {t_end:g} s); "
          f"best of {a.repeat}; states and output of every step stored")
    print(f"{'compiler and flags (+ -fno-math-errno)':44s} {'hand C [s]':>11s} {'generated [s]':>14s} "
          f"{'ratio':>7s} {'aim':>6s}")
    ratios = {}
    X_hand_ref = None
    for cc, flags in CONFIGS:
        if shutil.which(cc) is None:
            print(f"{cc + ' ' + flags:44s} {'(not installed)':>11s}")
            continue
        hand = load_hand(work, cc, flags, h)
        gen = load_generated(work, files, cc, flags)

        def run_hand():
            out, yout = np.empty((n, 2 * N_OSC)), np.empty(n)
            hand.run(x0.ctypes.data_as(dp), n, out.ctypes.data_as(dp), yout.ctypes.data_as(dp))
            return out, yout

        inst = ctypes.create_string_buffer(int(gen.chain40_work_size()))

        def run_gen():
            out, yout = np.empty((n, 2 * N_OSC)), np.empty(n)
            gen.chain40_init(inst, x0.ctypes.data_as(dp), None, None, 0.0)
            rc = gen.chain40_instance_run(inst, None, 0, None, n, out.ctypes.data_as(dp), None,
                                          yout.ctypes.data_as(dp), None, None)
            assert rc == 0
            return out, yout
        t_h = t_g = np.inf
        for _ in range(a.repeat):   # alternating, so that a change of the machine's load hits both
            dt, (Xh, Yh) = best_of(run_hand, 1)
            t_h = min(t_h, dt)
            dt, (Xg, Yg) = best_of(run_gen, 1)
            t_g = min(t_g, dt)
        assert np.max(np.abs(Xg - Xh)) <= 1e-9 * np.max(np.abs(Xh)), "generated and hand C disagree"
        assert np.max(np.abs(Yg - Yh)) <= 1e-9 * np.max(np.abs(Yh)), "generated and hand C outputs disagree"
        ratios[(cc, flags)] = t_g / t_h
        if X_hand_ref is None:
            X_hand_ref, t_hand_gcc = Xh, t_h
        print(f"{cc + ' ' + flags:44s} {t_h:11.4f} {t_g:14.4f} {t_g / t_h:6.2f}x {AIMS[flags][cc]:5.1f}x")

    # the whole simulate call, cache warm
    simulate(m, t_end, method="rk4", h=h, jit=True, warn=False)
    t_jit, r_jit = best_of(lambda: simulate(m, t_end, method="rk4", h=h, jit=True, warn=False), a.repeat)
    print()
    print(f"simulate(jit=True), every step stored     {t_jit:10.4f} s  = {t_jit / t_hand_gcc:5.2f}x hand C (gcc -O2)")
    t_vm, r_vm = best_of(lambda: simulate(m, t_end, method="rk4", h=h, jit=False, warn=False), 1)
    print(f"simulate(jit=False) (CasADi mapaccum)     {t_vm:10.4f} s  = {t_vm / t_jit:5.1f}x simulate(jit=True) "
          "(aim >= 10)")
    assert np.allclose(r_jit["x0"], r_vm["x0"], rtol=1e-10, atol=1e-12), "jit and CasADi paths disagree"
    simulate(m, 100 * h, method="rk4", h=h, jit=True)
    t_100, _ = best_of(lambda: simulate(m, 100 * h, method="rk4", h=h, jit=True), 20)

    from scipy.integrate import solve_ivp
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
    t_ivp100, _ = best_of(lambda: solve_ivp(f, (0.0, 100 * h), x0, rtol=1e-6, atol=1e-8), 20)
    print(f"100-step simulate(jit=True) call (warn on) {1e3 * t_100:9.3f} ms vs solve_ivp RK45 on the same span "
          f"{1e3 * t_ivp100:.3f} ms: {t_ivp100 / t_100:.1f}x faster (aim > 1)")

    # equal accuracy: RK4 at h against RK4 at h/4 (Richardson-extrapolated reference); 101 output times
    # (CVODES needs them: one output at 100 s exceeds its default step budget between outputs)
    T_OUT = np.linspace(0.0, t_end, 101)
    r4 = simulate(m, t_end, method="rk4", h=h / 4, jit=True, warn=False, t_out=T_OUT)
    r2 = simulate(m, t_end, method="rk4", h=h / 2, jit=True, warn=False, t_out=T_OUT)
    names = list(m.system().x_names)
    end = lambda r: np.array([r[nm][-1] for nm in names])  # noqa: E731
    ref = end(r4) + (end(r4) - end(r2)) / 15.0
    t_rk4, r1 = best_of(lambda: simulate(m, t_end, method="rk4", h=h, jit=True, warn=False, t_out=T_OUT),
                        a.repeat)
    err_rk4 = np.max(np.abs(end(r1) - ref))
    print(f"\ncompiled RK4, 101 output times: {t_rk4:.4f} s, error {err_rk4:.2e} (vs RK4 at h/4, extrapolated)")
    print(f"{'peer at equal or worse accuracy':52s} {'time [s]':>9s} {'error':>9s} {'slower':>8s}")
    peers = [
        ("CVODES (simulate method='cvodes')",
         lambda rt: simulate(m, t_end, method="cvodes", rtol=rt, atol=rt * 1e-2, t_out=T_OUT),
         lambda r: end(r)),
        ("scipy LSODA", lambda rt: solve_ivp(f, (0.0, t_end), x0, method="LSODA", rtol=rt, atol=rt * 1e-2, t_eval=T_OUT),
         lambda r: r.y[:, -1]),
        ("scipy RK45", lambda rt: solve_ivp(f, (0.0, t_end), x0, method="RK45", rtol=rt, atol=rt * 1e-2, t_eval=T_OUT),
         lambda r: r.y[:, -1]),
    ]
    for label, run, last in peers:
        chosen = None
        for rtol in 10.0 ** -np.arange(3, 14):
            err = np.max(np.abs(last(run(rtol)) - ref))
            if err >= err_rk4:
                chosen = (rtol, err)
            else:
                break
        if chosen is None:  # even the loosest tolerance is more accurate: time that one
            chosen = (1e-3, err)
        rtol, err = chosen
        t_p, _ = best_of(lambda: run(rtol), 1 if label.startswith("scipy RK45") else 2)
        aim = "  (aim >= 10x)" if "RK45" not in label else ""
        print(f"{label + f' rtol={rtol:.0e}':52s} {t_p:9.4f} {err:9.1e} {t_p / t_rk4:7.1f}x{aim}")
    assert np.allclose(r_jit["x0"][-1], X_hand_ref[-1, 0], rtol=1e-9), "jit and hand C disagree"


if __name__ == "__main__":
    main()

"""Stability-map speed: ``sweep`` against a per-point loop and against the LAPACK floor.

A 2-state nonlinear model with one delay (its tau a parameter), the delay as
``pade:4`` (6 states), on a 40 × 25 grid of (k, tau) = 1000 points:

* ``sweep(m, grid, delays="pade:4")`` — steady states, linearisations and
  eigenvalues of all points (best of 3, after one warm-up call);
* a plain Python loop over the same points with the public API
  (``approximate(m.with_parameters(...))`` → ``linearize`` → ``eigenvalues``),
  timed on a subset and scaled to 1000 points (aim: sweep ≥ 100× faster);
* ``numpy.linalg.eigvals`` alone on 1000 stacked 6 × 6 matrices — the floor
  (aim: sweep within 5× of it);
* the bundled LPRE engine (``models/lpre_engine.py``, 5 delays as ``pade:4``):
  points per second of a sweep over feed pressure and chamber volume.

Run: ``.venv/bin/python benchmarks/bench_sweep.py`` (``--loop-points N`` to
change the loop's subset). Timings on a shared machine vary; the ratios are
measured in the same run.
"""

import argparse
import os
import sys
import time

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import lpre_sym as ls  # noqa: E402
from lpre_sym import linearize  # noqa: E402
from lpre_sym import sweep  # noqa: E402
from lpre_sym import approximate  # noqa: E402


def build():
    m = ls.Model("bench2")
    k = m.parameter("k", 2.0)
    tau = m.parameter("tau", 0.1)
    V = m.parameter("V", 1.0)
    x = m.state("x", 1.0)
    y = m.state("y", 0.5)
    u = m.input("u", 1.0)
    m.ode(x, (u - x * ca.sqrt(x) - k * m.delay(y, tau, name="d")) / V)
    m.ode(y, (x - y) / 0.05)
    return m


def best(fn, repeat=3):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loop-points", type=int, default=100, help="points of the per-point loop (scaled to 1000)")
    args = ap.parse_args(argv)

    m = build()
    grid = {"k": np.linspace(0.5, 8.0, 40), "tau": np.linspace(0.02, 0.3, 25)}
    sweep(m, grid, delays="pade:4")  # warm-up: approximant coefficients, CasADi maps
    t_sweep, sw = best(lambda: sweep(m, grid, delays="pade:4"))
    n = sw.npoints

    idx = np.linspace(0, n - 1, min(args.loop_points, n)).astype(int)

    def loop():
        eigs, mats = [], []
        for i in idx:
            lin = linearize(approximate(m.with_parameters(**sw.point(i)), "pade:4"))
            eigs.append(lin.eigenvalues())
            mats.append(lin.A)
        return np.array(eigs), np.array(mats)

    t_loop_sub, (ev_loop, A_loop) = best(loop, repeat=1)
    t_loop = t_loop_sub * n / len(idx)
    err = np.max(np.abs(ev_loop - sw.eigenvalues[idx]))

    # the floor: the same matrices (the loop's, tiled to n) through numpy.linalg.eigvals alone
    mats = np.tile(A_loop, (int(np.ceil(n / len(idx))), 1, 1))[:n]
    np.linalg.eigvals(mats)
    t_floor, _ = best(lambda: np.linalg.eigvals(mats), repeat=5)
    t_sweep = min(t_sweep, best(lambda: sweep(m, grid, delays="pade:4"))[0])  # interleaved: less noise

    print(f"model: 2 states + 1 delay as pade:4 = {sw.eigenvalues.shape[1]} states, {n} points, "
          f"{os.cpu_count()} cores")
    print(f"  sweep                         {t_sweep * 1e3:9.1f} ms   {n / t_sweep:10.0f} points/s "
          f"({sw.stable.sum()} stable, Newton iterations <= {sw.iterations.max()})")
    print(f"  loop (public API, {len(idx)} pts x{n / len(idx):.0f}) {t_loop * 1e3:9.1f} ms   "
          f"{n / t_loop:10.0f} points/s  (max |Δλ| vs sweep {err:.1e})")
    print(f"  numpy.linalg.eigvals alone    {t_floor * 1e3:9.1f} ms   (the floor)")
    print(f"  speed-up over the loop: {t_loop / t_sweep:7.1f}x   (aim >= 100x)")
    print(f"  sweep / floor:          {t_sweep / t_floor:7.1f}x   (aim <= 5x)")

    try:
        eng = ls.load_model("lpre_engine")
    except Exception as exc:  # noqa: BLE001 - a colleague's model may be missing or broken
        print(f"LPRE engine: skipped ({type(exc).__name__}: {exc})")
        return
    try:
        p = eng.parameters
        u0 = eng.start[eng.inputs[0]]
        vname = "V_c" if "V_c" in p else next(iter(p))
        egrid = {eng.inputs[0]: u0 * np.linspace(0.8, 1.2, 20), vname: p[vname] * np.linspace(0.7, 1.3, 20)}
        sweep(eng, egrid, delays="pade:4", on_error="mask")
        t_eng, esw = best(lambda: sweep(eng, egrid, delays="pade:4", on_error="mask"), repeat=2)
    except Exception as exc:  # noqa: BLE001
        print(f"LPRE engine: skipped ({type(exc).__name__}: {exc})")
        return
    print(f"LPRE engine ({esw.eigenvalues.shape[1]} states with pade:4, sweep over {' x '.join(egrid)}): "
          f"{esw.npoints} points in {t_eng * 1e3:.0f} ms = {esw.npoints / t_eng:.0f} points/s on "
          f"{os.cpu_count()} cores ({int(esw.converged.sum())} converged, {int(esw.stable.sum())} stable)")


if __name__ == "__main__":
    main()

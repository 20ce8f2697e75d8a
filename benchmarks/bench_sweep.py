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
  points per second of a sweep over feed pressure and chamber volume;
* the memory a large sweep of the engine needs (10^5 points, ``--memory-points``), here, on a
  ``ProcessPoolExecutor`` and on a Dask ``LocalCluster`` (if ``distributed`` is installed), each in a fresh
  process: the rise of the process's peak resident memory (``resource.getrusage`` maxrss) over the sweep
  call, and the peak of the memory numpy and Python allocate during it (``tracemalloc``, on in the same run:
  the maxrss rise includes its own bookkeeping and CasADi's buffers, which it does not see), both
  against the size of the eigenvalue array the sweep returns (aim: at most 3x) and of all the arrays of the
  result. The workers' memory is their own (a chunk at a time).

Run: ``.venv/bin/python -m benchmarks sweep`` (``--loop-points N`` to change the loop's subset,
``--memory-points N`` the memory sweep's points, ``--memory-only`` / ``--no-memory``). Timings on a shared
machine vary; the ratios are measured in the same run.
"""

import argparse
import json
import os
import resource
import subprocess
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


def engine_grid(eng, npoints):
    """A grid of about ``npoints`` points over the engine's first input and its chamber volume."""
    p = eng.parameters
    u0 = eng.start[eng.inputs[0]]
    vname = "V_c" if "V_c" in p else next(iter(p))
    a = max(1, int(round(np.sqrt(npoints))))
    b = max(1, int(round(npoints / a)))
    return {eng.inputs[0]: u0 * np.linspace(0.8, 1.2, a), vname: p[vname] * np.linspace(0.7, 1.3, b)}


def memory_child(mode, npoints):
    """One large sweep of the engine in this (fresh) process; prints a JSON line: the sweep's peak memory over
    its call (the maxrss rise and the tracemalloc peak) and the sizes of the arrays it returns."""
    import tracemalloc

    eng = ls.load_model("lpre_engine")
    grid = engine_grid(eng, npoints)
    small = {k: v[:3] for k, v in grid.items()}
    executor, cluster = None, None
    if mode == "pool":
        from concurrent.futures import ProcessPoolExecutor
        executor = ProcessPoolExecutor(max_workers=2)
    elif mode == "dask":
        from distributed import Client, LocalCluster
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        executor = Client(cluster)
    try:
        sweep(eng, small, delays="pade:4", on_error="mask", executor=executor)   # warm-up: kernels, workers
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        tracemalloc.start()
        t0 = time.perf_counter()
        sw = sweep(eng, grid, delays="pade:4", on_error="mask", executor=executor)
        dt = time.perf_counter() - t0
        traced = tracemalloc.get_traced_memory()[1]
        rss = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) * 1024   # (KiB on Linux)
        tracemalloc.stop()
    finally:
        if executor is not None:
            (executor.close if mode == "dask" else executor.shutdown)()
        if cluster is not None:
            cluster.close()
    arrays = sum(v.nbytes for v in vars(sw).values() if isinstance(v, np.ndarray))
    print(json.dumps(dict(mode=mode, points=sw.npoints, states=sw.eigenvalues.shape[1], rss=rss, traced=traced,
                          eig=sw.eigenvalues.nbytes, arrays=arrays, seconds=dt,
                          converged=int(sw.converged.sum()))))


def memory(npoints):
    """The memory rows: one fresh process per executor and measure (maxrss, tracemalloc)."""
    modes = ["local", "pool"]
    try:
        import distributed  # noqa: F401
        modes.append("dask")
    except ImportError:
        print("  (Dask: skipped, distributed is not installed: pip install 'lpre_sym[dask]')")
    print(f"peak memory of a {npoints:.0e}-point sweep of the LPRE engine (pade:4), over the sweep call, "
          "against the arrays it returns (aim: peak <= 3x the eigenvalue array):")
    for mode in modes:
        r = subprocess.run([sys.executable, os.path.abspath(__file__), "--memory-child", mode, str(npoints)],
                           capture_output=True, text=True)
        line = (r.stdout.strip().splitlines() or [""])[-1]
        if r.returncode or not line.startswith("{"):
            print(f"  {mode}: failed ({(r.stderr.strip().splitlines() or ['?'])[-1]})")
            continue
        a = json.loads(line)
        where = {"local": "here (CasADi map threads)", "pool": "ProcessPoolExecutor(2)",
                 "dask": "Dask LocalCluster(2 workers)"}[mode]
        print(f"  {where:<30} {a['points']} points x {a['states']} eigenvalues in {a['seconds']:.1f} s: "
              f"eigenvalue array {a['eig'] / 1e6:.1f} MB (all returned arrays {a['arrays'] / 1e6:.1f} MB); "
              f"maxrss rise {a['rss'] / 1e6:.1f} MB = {a['rss'] / a['eig']:.2f}x the eigenvalues; "
              f"tracemalloc peak {a['traced'] / 1e6:.1f} MB = {a['traced'] / a['eig']:.2f}x")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loop-points", type=int, default=100, help="points of the per-point loop (scaled to 1000)")
    ap.add_argument("--memory-points", type=int, default=100_000, help="points of the memory sweep")
    ap.add_argument("--memory-only", action="store_true", help="only the memory rows")
    ap.add_argument("--no-memory", action="store_true", help="without the memory rows")
    ap.add_argument("--memory-child", nargs=2, metavar=("MODE", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child:
        memory_child(args.memory_child[0], int(args.memory_child[1]))
        return
    if not args.memory_only:
        speed(args)
    if not args.no_memory:
        memory(args.memory_points)


def speed(args):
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

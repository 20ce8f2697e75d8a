"""Scaling of the numerical core: steady_state and linearize on an N-segment hydraulic line.

Each segment has a pressure and a flow state and an algebraic friction drop
(3 unknowns per segment, banded Jacobian). The targets: 10× the segments
costs at most 25× the time for ``steady_state`` and 40× for ``linearize``
(both from a frozen system whose CasADi Functions are not built yet, so the
Jacobian's construction counts), and at most 15× for building the RK4
transient step (``stepper.build_stepper``: the symbolic step graph with its
Newton solve of the friction drops). The peer: scipy's MINPACK ``root`` (hybr)
on the same residual and dense Jacobian, measured in the same run at the
small size (it needs minutes at the large one).

Run: ``python -m benchmarks core`` (or ``python benchmarks/bench_core.py``).
"""
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import lpre_sym as ls  # noqa: E402
from lpre_sym.core.kernels import kernels  # noqa: E402
from lpre_sym import build_stepper  # noqa: E402


def line(n, *, dp=1e5, C=1e-3, L=1e3, R=2e6):
    m = ls.Model(f"line{n}")
    p_in = m.input("p_in", 1e6 + dp)
    p_out = m.parameter("p_out", 1e6)
    ps = [m.state(f"p{i}", 1e6) for i in range(n)]
    qs = [m.state(f"q{i}", 0.0) for i in range(n)]
    rs = [m.algebraic(f"r{i}", 0.0) for i in range(n)]
    for i in range(n):
        up = p_in if i == 0 else ps[i - 1]
        m.ode(qs[i], (up - ps[i] - rs[i]) / L)
        down = qs[i + 1] if i + 1 < n else (ps[i] - p_out) / 1e6
        m.ode(ps[i], (qs[i] - down) / C)
        m.alg(rs[i] - R * qs[i] * (1 + qs[i] ** 2), name=f"fric{i}")
    return m


def best(fn, repeat):
    out = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def measure(n, repeat=3, peer=True):
    """(steady, linearize, scipy root) seconds: each on a fresh frozen system (Functions built inside)."""
    def fresh():
        return line(n).system()

    systems = [fresh() for _ in range(repeat)]
    it = iter(systems)
    t_ss = best(lambda: ls.steady_state(next(it)), repeat)
    systems = [fresh() for _ in range(repeat)]
    ops = [ls.steady_state(s) for s in systems]
    for s in systems:  # linearize from scratch: its own Functions not built yet
        if s.__dict__.get("_lpre_memo", {}).pop("core.kernels", None) is None:   # the memo rule's table
            raise RuntimeError("the System's Kernels were not memoised where lpre_sym.core.kernels keeps them")
    it = iter(zip(systems, ops))
    t_lin = best(lambda: ls.linearize(*next(it)), repeat)

    systems = [fresh() for _ in range(repeat)]
    it = iter(systems)
    t_step = best(lambda: build_stepper(next(it), "rk4", 1e-4), repeat)

    s = fresh()
    if not peer:
        return t_ss, t_lin, np.nan, s.nx + s.nz, t_step
    from scipy.optimize import root
    k = kernels(s)
    w0 = np.concatenate([s.x0, s.z0])

    def run_peer():
        sol = root(lambda w: k.steady_sparse(w, s.u0, s.p0)[0], w0, jac=lambda w: k.steady_sparse(w, s.u0, s.p0)[1]
                   .toarray(), method="hybr", tol=1e-12)
        return sol

    t_peer = best(run_peer, repeat)
    return t_ss, t_lin, t_peer, s.nx + s.nz, t_step


def main():
    small, large = 100, 1000
    a = measure(small)
    b = measure(large, peer=False)   # dense hybr needs minutes at 3000 unknowns
    print(f"hydraulic line, {small} vs {large} segments ({a[3]} vs {b[3]} unknowns)")
    print(f"  steady_state : {a[0] * 1e3:8.1f} ms -> {b[0] * 1e3:8.1f} ms   ratio {b[0] / a[0]:6.1f}  (target <= 25)")
    print(f"  linearize    : {a[1] * 1e3:8.1f} ms -> {b[1] * 1e3:8.1f} ms   ratio {b[1] / a[1]:6.1f}  (target <= 40)")
    print(f"  build_stepper: {a[4] * 1e3:8.1f} ms -> {b[4] * 1e3:8.1f} ms   ratio {b[4] / a[4]:6.1f}  (target <= 15)")
    print(f"  peer: scipy.optimize.root (MINPACK hybr, dense Jacobian) at {small} segments {a[2] * 1e3:.1f} ms, "
          f"{a[2] / a[0]:.1f}x the time of steady_state")


if __name__ == "__main__":
    main()

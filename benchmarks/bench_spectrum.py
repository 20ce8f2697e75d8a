"""Exact spectrum against one eigen-analysis of the Padé-approximated model.

A 20-state model with 5 delays (paper 1's τ = 4.9, 11, 32, 1.9, 2.3 ms):
ten damped second-order sections between 3 and 48 Hz, coupled in a ring,
with the delays in the couplings. Times

* ``exact_spectrum(m, 50 Hz)`` — all roots of the true delay system in
  0 ≤ f ≤ 50 Hz, Re λ ≥ −500 s⁻¹, certified complete;
* ``approximate(m, "pade:4")`` + ``linearize`` + ``eigenvalues()`` — the
  paper's method with every delay as P_{4,4};

and prints the ratio (aim: at most 50×) and how far the Padé eigenvalues are
from the exact roots. Run: ``.venv/bin/python benchmarks/bench_spectrum.py``.
"""

import time

import numpy as np

import lpre_sym as ls
from lpre_sym.linear import linearize
from lpre_sym.spectrum import exact_spectrum
from lpre_sym.transform import approximate

TAUS = [0.0049, 0.011, 0.032, 0.0019, 0.0023]


def build(n_sections=10):
    m = ls.Model("bench20")
    freqs = np.linspace(3.0, 48.0, n_sections)
    pos, vel = [], []
    for i in range(n_sections):
        pos.append(m.state(f"q{i}", 0.0))
        vel.append(m.state(f"v{i}", 0.0))
    delayed = {}
    for k, tau in enumerate(TAUS):
        src = 2 * k
        delayed[(src + 2) % n_sections] = m.delay(pos[src] + 0.3 * vel[src] / (2 * np.pi * freqs[src]), tau,
                                                  name=f"d{k}")
    for i in range(n_sections):
        w = 2 * np.pi * freqs[i]
        prev = pos[(i - 1) % n_sections]
        coupling = 0.15 * w ** 2 * prev
        if i in delayed:
            coupling = coupling + 0.4 * w ** 2 * delayed[i]
        m.ode(pos[i], vel[i])
        m.ode(vel[i], -w ** 2 * pos[i] - 2 * 0.08 * w * vel[i] + coupling)
    return m


def best_of(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main(repeat=5):
    m = build()
    assert len(m.states) == 20 and len(m.delays) == 5

    def pade():
        return linearize(approximate(m, "pade:4")).eigenvalues()

    def exact():
        return exact_spectrum(m, 50.0, return_info=True)

    pade(), exact()      # warm-up: imports, sympy coefficients, CasADi graphs
    t_pade, ev = best_of(pade, repeat)
    t_exact, (roots, info) = best_of(exact, repeat)
    print(f"model: {len(m.states)} states, {len(m.delays)} delays, box 0..50 Hz, Re >= -500 1/s")
    print(f"pade:4 eigen-analysis : {t_pade * 1e3:8.1f} ms ({ev.size} eigenvalues)")
    print(f"exact_spectrum        : {t_exact * 1e3:8.1f} ms ({roots.size} roots; count {info['count']} "
          f"certified with {info['contour_points']} contour points, {info['seeds']} Newton starts)")
    print(f"ratio exact / pade:4  : {t_exact / t_pade:8.1f}x   (aim <= 50x)")
    dist = [np.min(np.abs(ev - r)) for r in roots]
    worst = int(np.argmax(dist))
    print(f"pade:4 eigenvalues vs exact roots: max distance {dist[worst]:.3g} 1/s at "
          f"f = {roots[worst].imag / 2 / np.pi:.2f} Hz")


if __name__ == "__main__":
    main()

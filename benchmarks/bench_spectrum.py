"""Exact spectrum and stability certificate against one eigen-analysis of the Padé-approximated model.

Three ratios, each measured in this run:

1. A 20-state model with 5 delays (paper 1's τ = 4.9, 11, 32, 1.9, 2.3 ms):
   ten damped second-order sections between 3 and 48 Hz, coupled in a ring,
   with the delays in the couplings. ``exact_spectrum(m, 50 Hz)`` (all roots
   in 0 ≤ f ≤ 50 Hz, Re λ ≥ −500 s⁻¹, certified complete) against
   ``approximate(m, "pade:4")`` + ``linearize`` + ``eigenvalues()`` (aim ≤ 50×).
2. A hydraulic line of 100 segments (200 states: a flow and a pressure per
   segment) whose inlet pressure feeds back the outlet pressure through one
   delay: the same comparison (aim ≤ 20×).
3. ``stability(lpre_engine)`` — the certified verdict on the whole half-plane
   Re λ ≥ 0 — against ``exact_spectrum(lpre_engine, f_max=50)`` (aim ≤ 10×);
   also printed: the validated count against the sampled one
   (``validate=False``), the price of the proof per contour segment.

4. Engineering scale (issue 28): the same line with 1,000 segments (2,000 states), once with the
   delay in the feedback loop and once with the delay on the inlet only (``p_in = P(t − τ)``: no
   loop through the delay, the characteristic equation has no transcendental factor).
   ``exact_spectrum(f_max=50)`` and ``stability`` (sparse LU of M(λ), see
   :mod:`lpre_sym.analysis.sparse_det`) against one dense ``numpy.linalg.eigvals`` of the pade:4
   model's A (aims: exact ≤ 1×, stability ≤ 3×). ``BENCH_SPECTRUM_STATES`` (environment) sets the
   size (default 2000); one run each, the eigvals of 2,004 states being the slow part.

Run: ``.venv/bin/python benchmarks/bench_spectrum.py`` (or ``python -m benchmarks spectrum``).
"""

import os

import time

import numpy as np

import lpre_sym as ls
from lpre_sym import linearize
from lpre_sym import exact_spectrum
from lpre_sym import approximate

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


def build_line(n=100, tau=0.01, inlet=False):
    """A liquid line of n segments (inertance L, compliance C, resistance r per
    segment), closed by an orifice of impedance 5 (a mismatch, so it rings);
    the inlet pressure is P + 0.3 p_out(t - tau) (``inlet``: P(t - tau), the delay on the inlet only)."""
    m = ls.Model(f"line{n}" + ("_inlet" if inlet else ""))
    P = m.input("P", 1.0)
    L = C = 2e-4
    r, Z, g = 20 * L, 5.0, 0.3
    p = [m.state(f"p{i}", 0.0) for i in range(n)]
    G = [m.state(f"G{i}", 0.0) for i in range(n)]
    p_in = m.delay(P, tau, name="inlet") if inlet else P + g * m.delay(p[-1], tau, name="fb")
    for i in range(n):
        up = p_in if i == 0 else p[i - 1]
        m.ode(G[i], (up - p[i] - r * G[i]) / L)
        out = p[i] / Z if i == n - 1 else G[i + 1]
        m.ode(p[i], (G[i] - out) / C)
    return m


def best_of(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _versus(m, repeat):
    def pade():
        return linearize(approximate(m, "pade:4")).eigenvalues()

    def exact():
        return exact_spectrum(m, 50.0, return_info=True)

    pade(), exact()      # warm-up: imports, sympy coefficients, CasADi graphs
    t_pade, ev = best_of(pade, repeat)
    t_exact, (roots, info) = best_of(exact, repeat)
    w = info["window"]
    print(f"model {m.name}: {len(m.states)} states, {len(m.delays)} delay(s), window 0..50 Hz, "
          f"{w['re_min']:g} <= Re λ <= {w['re_max']:.4g} 1/s")
    print(f"  pade:4 eigen-analysis : {t_pade * 1e3:8.1f} ms ({ev.size} eigenvalues)")
    print(f"  exact_spectrum        : {t_exact * 1e3:8.1f} ms ({roots.size} roots; count {info['count']} "
          f"by the argument principle (sampled) on {info['contour_points']} contour points, "
          f"{info['seeds']} Newton starts)")
    dist = [np.min(np.abs(ev - r)) for r in roots]
    if dist:
        worst = int(np.argmax(dist))
        print(f"  pade:4 eigenvalues vs exact roots: max distance {dist[worst]:.3g} 1/s at "
              f"f = {roots[worst].imag / 2 / np.pi:.2f} Hz")
    return t_exact / t_pade


def _large(states, inlet):
    """exact_spectrum(f_max=50) and stability of a 2-states-per-segment line against one dense
    numpy.linalg.eigvals of its pade:4 model; returns the two ratios."""
    m = build_line(states // 2, inlet=inlet)
    dl = ls.delayed_linearization(m)
    A = linearize(approximate(m, "pade:4")).A
    A = A.toarray() if hasattr(A, "toarray") else np.asarray(A)       # the dense peer, whatever linearize keeps
    t_eig, ev = best_of(lambda: np.linalg.eigvals(A), 1)
    t_ex, (roots, info) = best_of(lambda: exact_spectrum(dl, 50.0, return_info=True), 1)
    t_st, cert = best_of(lambda: ls.stability(dl), 1)
    band = ev[(ev.imag >= 0) & (ev.imag <= 2 * np.pi * 50) & (ev.real >= info["window"]["re_min"])]
    where = "inlet only" if inlet else "feedback loop"
    print(f"model {m.name}: {len(m.states)} states, delay in the {where}")
    print(f"  numpy.linalg.eigvals, pade:4 A ({A.shape[0]} states): {t_eig:8.2f} s ({band.size} in the window)")
    print(f"  exact_spectrum(f_max=50)               : {t_ex:8.2f} s ({roots.size} roots, count {info['count']}, "
          f"{info['contour_points']} contour points, {info['seeds']} Newton starts)")
    print(f"  stability                              : {t_st:8.2f} s ({'stable' if cert.stable else 'UNSTABLE'}, "
          f"count {cert.count}, {cert.details.get('contour_points')} contour points)")
    return t_ex / t_eig, t_st / t_eig


def main(repeat=5):
    m = build()
    assert len(m.states) == 20 and len(m.delays) == 5
    r20 = _versus(m, repeat)
    line = build_line()
    assert len(line.states) == 200 and len(line.delays) == 1
    rline = _versus(line, max(2, repeat // 2))

    eng = ls.load_model("lpre_engine")
    op = ls.steady_state(eng)
    ls.stability(eng, op=op), exact_spectrum(eng, 50.0, op=op)
    t_ex, _ = best_of(lambda: exact_spectrum(eng, 50.0, op=op), repeat)
    t_st, cert = best_of(lambda: ls.stability(eng, op=op), repeat)
    t_nv, _ = best_of(lambda: ls.stability(eng, op=op, validate=False), repeat)
    t_exv, (_, info_v) = best_of(lambda: exact_spectrum(eng, 50.0, op=op, validate=True, return_info=True), repeat)
    print(f"model lpre_engine: stability {t_st * 1e3:.1f} ms, exact_spectrum(f_max=50) {t_ex * 1e3:.1f} ms")
    print(f"  validated count ({cert.details['segments']} segments) {t_st * 1e3:.1f} ms against the sampled "
          f"count alone (validate=False) {t_nv * 1e3:.1f} ms: {t_st / t_nv:.1f}x")
    print(f"  {cert}")
    print(f"  exact_spectrum(f_max=50, validate=True) ({info_v['segments']} segments) {t_exv * 1e3:.1f} ms against "
          f"the sampled count {t_ex * 1e3:.1f} ms: {t_exv / t_ex:.1f}x")
    print(f"ratio exact / pade:4, 20 states, 5 delays      : {r20:8.1f}x   (aim <= 50x)")
    print(f"ratio exact / pade:4, 200-state line, 1 delay  : {rline:8.1f}x   (aim <= 20x)")
    print(f"ratio stability / exact_spectrum, lpre_engine  : {t_st / t_ex:8.1f}x   (aim <= 10x)")
    states = int(os.environ.get("BENCH_SPECTRUM_STATES", "2000"))
    rows = [(inlet, _large(states, inlet)) for inlet in (False, True)]
    for inlet, (r_ex, r_st) in rows:
        where = "inlet only  " if inlet else "feedback loop"
        print(f"ratio exact_spectrum / eigvals(pade:4), {states}-state line, {where}: {r_ex:6.2f}x   (aim <= 1x)")
        print(f"ratio stability / eigvals(pade:4),      {states}-state line, {where}: {r_st:6.2f}x   (aim <= 3x)")


if __name__ == "__main__":
    main()

"""An exact stability chart against a 30 × 30 ``sweep(exact=True)`` of the same plane (aim: ratio ≤ 0.5).

The time-lag chamber θφ' + φ = n(φ − φ(t − τ)) (θ = 1) in the plane τ ∈ [0.3, 3], n ∈ [0.3, 2]:
``stability_chart`` (a 7 × 7 scan, the Hopf curve continued to the boundary, each region
certified) against ``sweep(..., exact=True)`` on a 30 × 30 grid (an exact spectrum and a certified
verdict per point), both measured in this run. Printed: both times, their ratio, and how far the
chart's curve is from the closed form n = 1/(1 − cos x), τ = x tan(x/2) (the sweep places the
boundary to a grid cell only).

Run: ``.venv/bin/python benchmarks/bench_chart.py`` (or ``python -m benchmarks chart``).
"""

import time

import numpy as np

import lpre_sym as ls


def chamber():
    m = ls.Model("chamber")
    ph = m.state("phi", 0.0)
    n = m.parameter("n", 0.5)
    th = m.parameter("theta", 1.0)
    tau = m.parameter("tau", 1.0)
    m.ode(ph, (-ph + n * (ph - m.delay(ph, tau, name="d"))) / th)
    return m


def main():
    m = chamber()
    rng = {"tau": (0.3, 3.0), "n": (0.3, 2.0)}
    t0 = time.perf_counter()
    ch = ls.stability_chart(m, rng, f_max=2.0, scan=7)
    t_chart = time.perf_counter() - t0
    t0 = time.perf_counter()
    sw = ls.sweep(m, {k: np.linspace(*v, 30) for k, v in rng.items()}, exact=True, f_max=2.0)
    t_sweep = time.perf_counter() - t0
    err = 0.0
    for c in ch.curves:
        x = c.omega * c.points[:, 0]
        err = max(err, float(np.max(np.abs(c.points[:, 1] - 1 / (1 - np.cos(x))))),
                  float(np.max(np.abs(c.points[:, 0] - x * np.tan(x / 2)))))
    print(f"stability_chart (scan 7x7, {len(ch.curves)} curve(s), {len(ch.regions)} regions): {t_chart:.2f} s")
    print(f"sweep 30x30 exact=True ({sw.points.shape[0]} points):                 {t_sweep:.2f} s")
    print(f"ratio chart / sweep: {t_chart / t_sweep:.3f}  (aim <= 0.5)")
    print(f"largest distance of the chart's points from the closed-form curve: {err:.2e}")


if __name__ == "__main__":
    main()

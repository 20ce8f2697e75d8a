"""The ball-arithmetic proof against the floating-point certificate it re-does.

For each bundled model: ``stability(m)`` (the validated floating-point count) and
``stability(m, proof=True)`` (the same verdict proved in python-flint's ball
arithmetic: bound, count and root enclosures; it includes the floating-point
certificate it starts from), best of three, and their ratio — the aim on the
bundled engine ``lpre_engine`` is ≤ 20×. Also printed: the number of contour
segments enclosed away from zero.

Run: ``.venv/bin/python benchmarks/bench_proof.py`` (or ``python -m benchmarks proof``).
"""

import time

import lpre_sym as ls

MODELS = ["lpre_engine", "pressure_fed", "gte_turbofan", "selector"]


def best(fn, repeat=3):
    t_best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t)
    return t_best, out


def main():
    print(f"{'model':14s} {'float [s]':>10s} {'proof [s]':>10s} {'ratio':>7s} {'segments':>9s}  verdict")
    for name in MODELS:
        dl = ls.delayed_linearization(ls.load_model(name))
        t_f, c_f = best(lambda: ls.stability(dl))
        t_p, c_p = best(lambda: ls.stability(dl, proof=True))
        seg = c_p.details["proof"].get("segments", 0)
        verdict = ("proved " if c_p.proved else "NOT proved ") + ("stable" if c_p.stable else "unstable")
        print(f"{name:14s} {t_f:10.3f} {t_p:10.3f} {t_p / t_f:7.1f} {seg:9d}  {verdict}"
              + ("" if c_p.proved else f" ({c_p.details['proof']['reason']})"))
        if name == "lpre_engine":
            print(f"{'':14s} aim for the engine: ratio ≤ 20 -> {'met' if t_p / t_f <= 20 else 'NOT met'}")


if __name__ == "__main__":
    main()

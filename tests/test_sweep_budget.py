"""A sweep's cost is estimated before any point is computed: beyond its budget or the memory it is refused with
a message naming what to change, and within them it runs as before."""

import math
import time

import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.run.sweep as sweep_module
from lpre_sym.errors import SpecError


def _chain(n):
    """n first-order lags in series, x_k' = -x_k + k_gain·x_{k-1}: eigenvalues all -1."""
    m = ls.Model(f"chain{n}")
    g = m.parameter("g", 0.5)
    xs = [m.state(f"x{i}", 0.0) for i in range(n)]
    m.ode(xs[0], -xs[0] + g)
    for a, b in zip(xs[:-1], xs[1:]):
        m.ode(b, -b + g * a)
    return m


def _no_eigenvalues(monkeypatch):
    def refuse(*_a, **_k):
        raise AssertionError("an eigenvalue was computed")
    monkeypatch.setattr(np.linalg, "eigvals", refuse)


def test_a_sweep_beyond_its_budget_is_refused_before_any_point(monkeypatch):
    m = _chain(300)
    npoints = 20_000
    estimate = npoints * sweep_module._T_EIGVALS * 300.0 ** 3 / 2
    _no_eigenvalues(monkeypatch)
    t0 = time.perf_counter()
    with pytest.raises(SpecError) as info:
        ls.sweep(m, {"g": np.linspace(0.1, 1.0, npoints)}, n_threads=2, budget=estimate / 2)
    assert time.perf_counter() - t0 < 10.0
    msg = str(info.value)
    assert "chain300" in msg and "budget=" in msg and "300 states" in msg and f"{estimate:.3g} s" in msg


def test_a_result_larger_than_the_memory_is_refused(monkeypatch):
    m = _chain(3)
    monkeypatch.setattr(sweep_module, "memory_budget", lambda: 1000.0)
    _no_eigenvalues(monkeypatch)
    with pytest.raises(SpecError) as info:
        ls.sweep(m, {"g": np.linspace(0.1, 1.0, 100)})
    assert "fewer points" in str(info.value) and "chain3" in str(info.value)


def test_within_the_budget_the_sweep_runs_and_agrees_with_the_closed_form():
    sw = ls.sweep(_chain(4), {"g": [0.2, 0.7]}, budget=math.inf)
    assert np.allclose(sw.eigenvalues, -1.0, atol=1e-3) and sw.stable.all()   # a 4-fold eigenvalue -1


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "x"])
def test_bad_budget(bad):
    with pytest.raises(SpecError) as info:
        ls.sweep(_chain(2), {"g": [0.5]}, budget=bad)
    assert "`budget`" in str(info.value)

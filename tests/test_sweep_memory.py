"""A sweep holds its result, not copies of it: the memory it allocates peaks near the arrays it returns.

The sweep fills its result arrays in place, chunk by chunk, as the chunks arrive (here, on a thread pool or on
a process pool alike), and summarises them by blocks of rows. Measured with ``tracemalloc`` (what numpy and
Python allocate, not timings): from a sweep of N points to one of 4N, the peak over the call grows by less
than 1.5x what the arrays of the result grow by (2.5x on a pool, whose finished futures may hold a few
results until they are read; before: the chunks' results were kept in a list, joined,
and the eigenvalues copied: about 4x). The difference of two sizes leaves out what does not grow with the
points (a chunk's own work, CasADi's maps), which the benchmark measures.

The model: a chain of first-order lags x0' = (u - x0)/T0, x_i' = (x_{i-1} - x_i)/T_i, whose steady state
(every x_i = u) and eigenvalues (-1/T_i) are known in closed form. The benchmark of the bundled engine's
10^5-point sweep is ``python -m benchmarks sweep``.
"""

import tracemalloc
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.results.sweep as results_sweep

N_LAGS = 12
TS = 0.1 * (1.0 + np.arange(1, N_LAGS))   # T_1 … T_{n-1}


def chain():
    m = ls.Model("lags")
    u = m.input("u", 1.0)
    T0 = m.parameter("T0", 0.05)
    xs = [m.state(f"x{i}", 0.5) for i in range(N_LAGS)]
    m.ode(xs[0], (u - xs[0]) / T0)
    for i in range(1, N_LAGS):
        m.ode(xs[i], (xs[i - 1] - xs[i]) / TS[i - 1])
    return m


def grid(n_u):
    return {"u": np.linspace(0.5, 2.0, n_u), "T0": np.linspace(0.02, 0.08, 100)}   # n_u * 100 points


def returned_bytes(sw):
    return sum(v.nbytes for v in vars(sw).values() if isinstance(v, np.ndarray))


def traced_sweep(m, g, **kw):
    tracemalloc.start()
    try:
        sw = ls.sweep(m, g, **kw)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return sw, peak


def growth(m, **kw):
    """(the peak's growth, the result's growth) from 4 000 to 16 000 points; the larger sweep."""
    ls.sweep(m, grid(2), **kw)   # warm-up: the kernel, CasADi's maps
    small, p_small = traced_sweep(m, grid(40), **kw)
    large, p_large = traced_sweep(m, grid(160), **kw)
    check_closed_form(small)
    return p_large - p_small, returned_bytes(large) - returned_bytes(small), large


def check_closed_form(sw):
    U, T0 = sw.points[:, 0], sw.points[:, 1]
    assert sw.converged.all()
    np.testing.assert_allclose(sw.steady, np.repeat(U[:, None], N_LAGS, axis=1), rtol=1e-9)
    exact = np.sort(np.concatenate([-1 / T0[:, None], np.broadcast_to(-1 / TS, (T0.size, TS.size))], axis=1),
                    axis=1)
    np.testing.assert_allclose(np.sort(sw.eigenvalues.real, axis=1), exact, rtol=1e-8)
    np.testing.assert_allclose(sw.eigenvalues.imag, 0.0, atol=1e-8)


@pytest.mark.parametrize("where", ["here", "threads", "processes"])
def test_sweep_peak_memory_grows_as_its_result(where):
    m = chain()
    pools = {"here": _nothing, "threads": lambda: ThreadPoolExecutor(2), "processes": lambda: ProcessPoolExecutor(1)}
    with pools[where]() as ex:
        d_peak, d_result, large = growth(m, executor=ex, chunk_size=500)
    check_closed_form(large)
    assert d_result > 0
    ratio = d_peak / d_result
    # here the chunks run one after the other; a pool's finished futures may hold a few results until the
    # caller reads them (a loaded machine), hence the margin there (the copies of before gave ~4)
    limit = 1.5 if where == "here" else 2.5
    assert ratio < limit, f"from 4 000 to 16 000 points the peak grew {ratio:.2f}x as much as the result"


def test_summaries_by_blocks_equal_the_whole_array(monkeypatch):
    """rightmost, margin, least_damped and the verdicts do not depend on the block of rows they are made in:
    one row per block against one block, and the rightmost real part against numpy's own maximum."""
    m = ls.Model("osc")
    k = m.parameter("k", 1.0)
    c = m.parameter("c", 0.2)
    x, v = m.state("x", 0.0), m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, -k * x - c * v)
    grid = {"k": np.linspace(0.5, 50.0, 7), "c": np.linspace(-0.5, 3.0, 9)}
    whole = ls.sweep(m, grid)
    monkeypatch.setattr(results_sweep, "_BLOCK_BYTES", 1)
    rows = ls.sweep(m, grid)
    for name in ("rightmost", "margin", "least_damped", "stable", "verdict", "eigenvalues"):
        a, b = getattr(whole, name), getattr(rows, name)
        assert a.dtype == b.dtype
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), name
    np.testing.assert_array_equal(whole.rightmost, np.max(whole.eigenvalues.real, axis=1))
    K, C = whole.points[:, 0], whole.points[:, 1]
    assert np.array_equal(whole.stable, C > 0)   # x'' + c x' + k x: stable iff c > 0 (k > 0)


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False

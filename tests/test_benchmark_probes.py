"""The benchmarks' probes into the package still find what they time (they read the memo rule's tables).

The benchmarks run outside ``make test`` (``make bench``); a probe that silently found nothing would time
nothing, so the probes run here at a tiny size.
"""

import shutil
import warnings

import pytest

import lpre_sym as ls
from benchmarks.bench_core import measure
from benchmarks.bench_dde import _c_loop_clock


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_the_c_loop_clock_finds_the_compiled_dde_loop():
    m = ls.Model("probe")
    x = m.state("x", 1.0)
    m.ode(x, -x + 0.5 * m.delay(x, 0.3, name="d"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ls.simulate(m, 0.5, method="rk4", h=1e-2, jit=True, warn=False)
        clock = _c_loop_clock(m)
        ls.simulate(m, 0.5, method="rk4", h=1e-2, jit=True, warn=False)
    assert clock() > 0.0


def test_the_core_benchmark_rebuilds_the_kernels_it_times():
    t_steady, t_lin, *_ = measure(5, repeat=1, peer=False)
    assert t_steady > 0 and t_lin > 0

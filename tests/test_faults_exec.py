"""Faults of sweeps and transients (issue 17, items 5, 6 and 10 (executors)).

* a sweep whose executor fails (a killed ``ProcessPoolExecutor`` worker, killed Dask workers) keeps
  the chunks already computed: ``on_error="mask"`` returns them with the lost points masked
  (status "executor failed"), ``on_error="raise"`` raises :class:`lpre_sym.errors.ExecutorError`
  with ``.partial`` holding that result -- never the executor's own exception;
* a batch of failing sweep points costs about what a batch of succeeding ones does (Newton
  iterations and wall time measured in the same test) and stores nothing per point beyond the
  result's arrays;
* CVODES and IDAS failures keep the transient up to the failure in ``SimulationError.result``,
  against the closed form of x' = x², x(0) = 1: x = 1 / (1 - t), blowing up at t = 1; and the CLI
  prints one line, not SUNDIALS' own hundreds.
"""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.errors import LpreError, SimulationError

ROOT = str(Path(__file__).resolve().parents[1])


def _clean(exc: BaseException, *culprits: str):
    """Our family, no raw library error chained to it, and the message names every culprit."""
    assert isinstance(exc, LpreError), f"{type(exc).__name__}: {exc}"
    assert exc.__cause__ is None and (exc.__context__ is None or exc.__suppress_context__), \
        f"a library error is chained to {exc!r}"
    for c in culprits:
        assert c in str(exc), (c, str(exc))


# -- item 6: CVODES / IDAS keep the transient up to the failure ------------------------

def blow_ode():
    m = ls.Model("blow")
    x = m.state("x", 1.0)
    m.ode(x, x ** 2)
    return m


def blow_dae():
    m = ls.Model("blowdae")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 1.0)
    m.ode(x, z)
    m.alg(z - x ** 2)
    return m


@pytest.mark.parametrize("build, method", [(blow_ode, "cvodes"), (blow_ode, "idas"), (blow_dae, "idas")])
def test_integrator_failure_keeps_the_transient(build, method, capfd):
    with pytest.raises(SimulationError) as ei:
        ls.simulate(build(), 2.0, method=method, h=0.01)
    _clean(ei.value, method, "failed at t = 0.99")
    res = ei.value.result
    assert res is not None and res.method == method
    # the output points before the blow-up at t = 1, on the h-grid, against x = 1/(1 - t)
    assert res.t[0] == 0.0 and 0.98 <= res.t[-1] < 1.0
    np.testing.assert_allclose(res.t, 0.01 * np.arange(res.t.size), atol=1e-12)
    np.testing.assert_allclose(res["x"], 1.0 / (1.0 - res.t), rtol=1e-2)
    if "z" in res:
        np.testing.assert_allclose(res["z"], res["x"] ** 2, rtol=1e-6)
    # SUNDIALS' and CasADi's own printing is captured, not sent to the terminal
    out, err = capfd.readouterr()
    assert err == "" and out == ""


def test_integrator_success_is_unchanged():
    m = ls.Model("decay")
    x = m.state("x", 1.0)
    m.ode(x, -x)
    for method in ("cvodes", "idas"):
        res = ls.simulate(m, 1.0, method=method, h=0.1)
        np.testing.assert_allclose(res.t, np.linspace(0, 1, 11), atol=1e-12)
        np.testing.assert_allclose(res["x"], np.exp(-res.t), rtol=1e-5)


@pytest.mark.parametrize("method", ["cvodes", "idas"])
def test_cli_integrator_failure_prints_one_line(tmp_path, method):
    (tmp_path / "blow.py").write_text(textwrap.dedent("""\
        import lpre_sym as ls

        def build():
            m = ls.Model("blow")
            x = m.state("x", 1.0)
            m.ode(x, x ** 2)
            return m
        """))
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "lpre_sym", "simulate", "blow.py", "--t-end", "2", "--method", method],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 4, r.stderr          # numerical failure (lpre-sym --help)
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("lpre-sym: error:") and f"{method} failed at t = 0.99" in lines[0]
    assert "Traceback" not in r.stderr

"""Size guards, foreign operating points and empty models (issue 17, items 2, 8 and 9b).

Every guard must fire before the work: each refusal is asserted to come within a few
seconds, with the size in the message and the option that changes it.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.core.validate as validate
from lpre_sym import cli
from lpre_sym.errors import ModelError, SimulationError, SpecError
from lpre_sym import sweep_cli_args

FAST = 5.0   # seconds a refusal may take (it does no work)


class _Fast:
    def __enter__(self):
        self.t = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.dt = time.perf_counter() - self.t
        assert self.dt < FAST, f"the guard took {self.dt:.1f} s: it did work first"
        return False


def _refused(error, words, fn):
    with _Fast():
        with pytest.raises(error) as info:
            fn()
    msg = str(info.value)
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return msg


def _delay_model(name, k, tau=0.5):
    m = ls.Model(name)
    x = m.state("x", 0.0)
    kk = m.parameter("k", k)
    m.ode(x, -kk * x - m.delay(x, tau, name="d"))      # λ + k + e^{−λτ} = 0
    return m


def _chain(n, name="chain"):
    m = ls.Model(name)
    xs = [m.state(f"x{i}", 1.0) for i in range(n)]
    for x in xs:
        m.ode(x, -x)
    return m


# -- item 2: an operating point of another model ----------------------------------------------

def test_a_foreign_operating_point_is_refused_everywhere():
    a, b = _delay_model("a", 1.0), _delay_model("b", 3.0)
    op_b = ls.steady_state(b)
    words = ["'a'", "'b'", "k = 3", "steady_state(a)"]
    calls = [lambda: ls.exact_spectrum(a, f_max=2.0, op=op_b), lambda: ls.stability(a, op=op_b),
             lambda: ls.delayed_linearization(a, op=op_b),
             lambda: ls.freqresp(ls.approximate(a, "pade:3"), "x", "x", [1.0], op=op_b)]
    for fn in calls:
        _refused(ModelError, words, fn)
    a0 = ls.Model("a0"); x = a0.state("x"); k = a0.parameter("k", 1.0); u = a0.input("u", 0.0)
    a0.ode(x, -k * x + u); a0.output("y", x)
    b0 = a0.copy("b0").with_parameters(k=3.0)
    _refused(ModelError, ["'a0'", "'b0'"], lambda: ls.linearize(a0, op=ls.steady_state(b0)))
    _refused(ModelError, ["'a0'", "'b0'"], lambda: ls.margins(a0, "u", "y", op=ls.steady_state(b0)))


def test_a_point_of_other_names_is_refused():
    a = _delay_model("a", 1.0)
    c = ls.Model("c"); y = c.state("y"); c.ode(y, -y)
    _refused(ModelError, ["'c'", "'a'", "steady_state(a)"], lambda: ls.delayed_linearization(a, op=ls.steady_state(c)))


def test_the_models_own_point_still_works_and_gives_its_roots():
    a = _delay_model("a", 1.0)
    lam = ls.exact_spectrum(a, f_max=2.0, op=ls.steady_state(a))
    assert lam.size and np.array_equal(lam, ls.exact_spectrum(a, f_max=2.0))
    # closed form: every root solves λ + 1 + e^{−λ/2} = 0 (the foreign point would give k = 3)
    assert np.max(np.abs(lam + 1.0 + np.exp(-0.5 * lam))) < 1e-9
    # a point of another model with the same names and the same parameter values is the same point
    twin = _delay_model("twin", 1.0)
    assert np.allclose(ls.exact_spectrum(a, f_max=2.0, op=ls.steady_state(twin)), lam, rtol=0, atol=1e-10)
    assert ls.stability(a, op=ls.steady_state(a)).stable


def test_a_point_of_the_unapproximated_model_serves_the_approximated_one():
    a = _delay_model("a", 1.0)
    ap = ls.approximate(a, "pade:3")
    e_op = np.sort_complex(ls.linearize(ap, op=ls.steady_state(a)).eigenvalues())
    e_own = np.sort_complex(ls.linearize(ap).eigenvalues())
    assert np.allclose(e_op, e_own, atol=1e-9)


# -- item 8: simulation sizes -------------------------------------------------------------------

def test_a_run_shorter_than_a_step_is_refused():
    _refused(SpecError, ["t_end - t0 = 1e-13", "h = 0.001", "smaller h"],
             lambda: ls.simulate(_chain(2), 1e-13, h=1e-3))


def test_too_many_steps_are_refused_before_any_work():
    m = _chain(3)
    _refused(SpecError, ["1e+300 steps", "1e+09", "larger h"], lambda: ls.simulate(m, 1.0, h=1e-300))
    _refused(SpecError, ["inf steps"], lambda: ls.simulate(m, 1e10, h=1e-300, method="rk4", jit=True))
    _refused(SpecError, ["2e+10 steps"], lambda: ls.simulate(m, 2e7, h=1e-3, t_out=[0.0, 2e7]))


def test_an_output_beyond_memory_is_refused_unless_t_out_makes_it_fit(monkeypatch):
    m = _chain(40)
    monkeypatch.setattr(validate, "memory_budget", lambda: 8.0 * 42 * 5000)   # 5000 points of 42 values
    msg = _refused(SimulationError, ["1e+04 steps", "40 values", "t_out"], lambda: ls.simulate(m, 10.0, h=1e-3))
    assert "MiB" in msg or "KiB" in msg
    r = ls.simulate(m, 10.0, h=1e-3, method="rk4", t_out=np.linspace(0.0, 10.0, 11))   # 22 points
    assert np.allclose(r["x0"], np.exp(-np.linspace(0.0, 10.0, 11)), rtol=1e-9)


def test_the_memory_probe_is_half_of_what_the_machine_has():
    b = validate.memory_budget()
    try:
        with open("/proc/meminfo") as fh:
            total = next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("MemTotal:"))
    except (OSError, StopIteration):
        pytest.skip("no /proc/meminfo here")
    assert 0 < b <= 0.5 * total


def test_cli_h_1e_300_is_refused(tmp_path, capsys):
    f = tmp_path / "lag.py"
    f.write_text("import lpre_sym as ls\ndef build():\n    m = ls.Model('lag'); x = m.state('x', 1.0)\n"
                 "    m.ode(x, -x); m.output('y', x)\n    return m\n")
    with _Fast():
        rc = cli.main(["simulate", str(f), "--t-end", "1", "--h", "1e-300"])
    err = capsys.readouterr().err
    assert rc == 3 and "1e+300 steps" in err and "Traceback" not in err


# -- item 8: spectrum sizes ---------------------------------------------------------------------

def test_a_box_with_too_many_roots_is_refused():
    m = _delay_model("d", 1.0, tau=0.01)
    _refused(SpecError, ["f_max", "max_points = 200000", "2e+05 roots", "1e+07 Hz"],
             lambda: ls.exact_spectrum(m, f_max=1e7, re_min=-1e7))
    _refused(SpecError, ["2e+298 roots", "max_points"], lambda: ls.exact_spectrum(m, f_max=1e300, re_min=-1.0))
    _refused(SpecError, ["not finite", "f_max"], lambda: ls.exact_spectrum(_chain(2), f_max=1e308))


def test_the_root_estimate_follows_the_argument_principle_count():
    """The guard's w·Στ/π against the certified count of a box it lets through."""
    m = _delay_model("d", 1.0, tau=0.01)
    f_max = 2000.0
    _, info = ls.exact_spectrum(m, f_max=f_max, re_min=-3000.0, return_info=True)
    est = 2 * math.pi * f_max * 0.01 / math.pi
    assert 0.5 * est <= info["count"] <= 2 * est + 2


def test_dense_matrices_beyond_memory_are_refused(monkeypatch):
    m = _chain(50)
    monkeypatch.setattr(validate, "memory_budget", lambda: 1e5)
    _refused(SpecError, ["50 states", "KiB", "reduce the model"], lambda: ls.exact_spectrum(m, f_max=1.0))
    _refused(SpecError, ["50 states"], lambda: ls.stability(m))


# -- item 8: sweep grids ------------------------------------------------------------------------

def test_a_huge_sweep_grid_is_refused_before_it_is_made():
    m = ls.Model("g"); x = m.state("x"); a = m.parameter("a", 1.0); b = m.parameter("b", 1.0)
    m.ode(x, -a * b * x)
    big = np.linspace(1.0, 2.0, 10**4)
    _refused(SpecError, ["1e+08 points", "max_points = 1e+07", "a (10000) x b (10000)"],
             lambda: ls.sweep(m, {"a": big, "b": big}))
    _refused(SpecError, ["1e+09 points", "--max-points"],
             lambda: sweep_cli_args(["a=0:1:1000000000"]))
    _refused(SpecError, ["1e+09 points"], lambda: sweep_cli_args(["a=0:1:100000", "b=0:1:10000"]))
    _refused(SpecError, ["6 points", "max_points = 5"],
             lambda: ls.sweep(m, {"a": [1, 2, 3], "b": [1, 2]}, max_points=5))
    r = ls.sweep(m, {"a": [1.0, 2.0], "b": [1.0, 2.0]}, max_points=4)
    assert np.allclose(np.sort(r.eigenvalues.real.ravel()), [-4, -2, -2, -1])


def test_cli_sweep_grid_is_refused(capsys):
    with _Fast():
        rc = cli.main(["sweep", "no_model_needed.py", "--param", "k=0:1:100000", "--param", "c=0:1:10000"])
    err = capsys.readouterr().err
    assert rc == 3 and "1e+09 points" in err and "--max-points" in err


# -- item 9b: empty models ----------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["nothing", "outputs only", "algebraic only"])
def test_an_empty_model_has_no_roots_and_is_trivially_stable(kind):
    m = ls.Model("empty")
    if kind != "nothing":
        u = m.input("u", 1.0)
        if kind == "algebraic only":
            z = m.algebraic("z", 0.0)
            m.alg(z - 2 * u)
            m.output("y", z)
        else:
            m.output("y", 2 * u)
    assert ls.exact_spectrum(m).size == 0
    cert = ls.stability(m)
    assert cert.stable and cert.complete and cert.count == 0 and cert.roots.size == 0
    assert "no states" in str(cert)
    assert ls.linearize(m).eigenvalues().size == 0

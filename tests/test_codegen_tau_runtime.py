"""Delays set at run time in the dense-history C (``codegen(..., delay_history="dense", tau_max=...)``)
and in co-simulation FMUs.

One strictly compiled module (``gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2``) is run at several τ
given through the parameter vector of ``NAME_init``. References: :func:`lpre_sym.simulate` of a model
built with that τ as its default (the same method of steps in Python: agreement to rounding), and for the
order of convergence the exact solution of x' = a x + b x(t - τ) with a constant past (method of steps in
sympy) at a τ other than the one the C was generated at.
"""

import ctypes
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import lpre_sym as ls
from lpre_sym.integrate.history import breaking_points, effective_delays
from lpre_sym.export.c.target import STATUS_CODES
from lpre_sym import codegen
from lpre_sym.errors import SpecError, UnknownNameError
from lpre_sym.model import Model
from tests.shared import dde_method_of_steps

GCC = "gcc"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
pytestmark = pytest.mark.skipif(subprocess.run(["which", GCC], capture_output=True).returncode != 0,
                                reason="gcc not installed")
DP = ctypes.POINTER(ctypes.c_double)
DELAY = next(k for k, v in STATUS_CODES.items() if v.startswith("DELAY:"))


class CModel:
    """A strictly compiled generated module with run-time delays, and an accessor of inst->bad_delay."""

    def __init__(self, model, directory, **opts):
        self.files = codegen(model, directory, **opts)
        self.name = N = Path(self.files["c"]).stem
        self.header = Path(self.files["h"]).read_text()
        (Path(directory) / "probe.c").write_text(
            f'#include "{N}.h"\nint probe_bad(const {N}_instance *inst) {{ return inst->bad_delay; }}\n'
            f'int probe_nbreak(const {N}_instance *inst) {{ return inst->nbreak; }}\n'
            f'double probe_break(const {N}_instance *inst, int i) {{ return inst->brk[i]; }}\n')
        r = subprocess.run([GCC] + STRICT + ["-fPIC", "-shared", "-o", "lib.so", self.files["c"], "probe.c", "-lm"],
                           cwd=directory, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and r.stderr == "", r.stderr
        self.lib = ctypes.CDLL(str(Path(directory) / "lib.so"))
        import re
        self.nx, self.ny, self.nu, self.np_ = (int(re.search(rf"#define {N.upper()}_{k} (\d+)", self.header).group(1))
                                               for k in ("NX", "NY", "NU", "NP"))
        self.pnames = [n for n in re.findall(r'"([^"]*)"', self._section("parameter_names"))]

    def _section(self, what):
        src = Path(self.files["c"]).read_text()
        i = src.index(f"{self.name}_{what}[]")
        return src[i:src.index(";", i)]

    def fn(self, what, args, res=ctypes.c_int):
        f = getattr(self.lib, what if what.startswith("probe") else f"{self.name}_{what}")
        f.argtypes, f.restype = args, res
        return f

    def init(self, p, u=None):
        inst = ctypes.create_string_buffer(self.fn("work_size", [], ctypes.c_size_t)())
        p = np.ascontiguousarray(p, float)
        rc = self.fn("init", [ctypes.c_void_p, DP, DP, DP, ctypes.c_double])(
            inst, None, None if u is None else u.ctypes.data_as(DP), p.ctypes.data_as(DP), 0.0)
        return inst, rc, p

    def run(self, n, p, u=None):
        u = None if u is None else np.ascontiguousarray(u, float)
        inst, rc, p = self.init(p, u)
        assert rc == 0, rc
        u = np.ascontiguousarray(np.zeros(1) if u is None else u, float)
        X, Y = np.empty((n, self.nx)), np.empty((n, max(self.ny, 1)))
        run = self.fn("instance_run", [ctypes.c_void_p, DP, ctypes.c_int, DP, ctypes.c_int, DP, DP, DP,
                                       ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)])
        rc = run(inst, u.ctypes.data_as(DP) if self.nu else None, 0, p.ctypes.data_as(DP), n,
                 X.ctypes.data_as(DP), None, Y.ctypes.data_as(DP), None, None)
        assert rc == 0, rc
        nb = self.fn("probe_nbreak", [ctypes.c_void_p])(inst)
        brk = [self.fn("probe_break", [ctypes.c_void_p, ctypes.c_int], ctypes.c_double)(inst, i) for i in range(nb)]
        return X, Y[:, :self.ny], np.array(brk)

    def refused(self, p):
        """(code, name of the delay inst->bad_delay points at) of NAME_init with parameters p."""
        inst, rc, _ = self.init(p)
        k = self.fn("probe_bad", [ctypes.c_void_p])(inst)
        names = ctypes.c_char_p * 16
        dn = names.in_dll(self.lib, f"{self.name}_delay_names")
        return rc, (dn[k].decode() if k >= 0 else None)


def _close(a, b, tol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    err = float(np.max(np.abs(a - b) / (1.0 + np.abs(b))))
    assert err <= tol, err
    return err


# ---------------------------------------------------------------------------- models

def scalar_model(tau=0.37, a=-1.0, b=-2.0):
    m = Model("dtau")
    t = m.parameter("tau", tau)
    x = m.state("x", 1.0)
    m.ode(x, a * x + b * m.delay(x, t, name="d"))
    return m


def multi_model(td=0.0123, t3=0.0077):
    """Three delays: d1 and d3 set by parameters (d3's expression uses d1: a chain of effective delays),
    d2 a constant; an input, a limit, an output through a delay, a parameter T that sets no delay."""
    m = Model("mtau")
    T = m.parameter("T", 0.05)
    tdp = m.parameter("td", td)
    t3p = m.parameter("t3", t3)
    x = m.state("x", 1.0)
    w = m.state("w", 0.0)
    u = m.input("u", 0.5)
    d1 = m.delay(x, tdp, name="d1")
    d2 = m.delay(x + w + u, 0.0041, name="d2")
    d3 = m.delay(d1 * w + x, 2 * t3p, name="d3")
    m.ode(x, (u - 1.5 * d1 - 0.2 * x**3 + 0.3 * d3) / T)
    m.ode(w, (d2 - w) / (2 * T))
    m.limit(w, -5.0, 5.0)
    m.output("y", d1 + w)
    return m


# ---------------------------------------------------------------------------- agreement with simulate

def test_one_build_runs_at_several_tau_as_simulate(tmp_path):
    h = 0.0333                                       # tau/h off the grid for each tau below
    c = CModel(scalar_model(), tmp_path, method="rk4", h=h, delays="exact", delay_history="dense",
               tau_max={"d": 0.5})
    assert c.pnames == ["tau"] and "Frozen parameters" not in c.header and "tau_max = 0.5" in c.header
    n = int(round(3.0 / h))
    runs = {}
    for tau in (0.37, 0.21, 0.5):
        X, _, brk = c.run(n, [tau])
        ref = ls.simulate(scalar_model(tau=tau), n * h, method="rk4", h=h, delay_history="dense", warn=False)
        assert ref.cost["steps"] > n                 # steps split at the breaking points of this tau
        _close(X[:, 0], ref["x"][1:], 1e-12)
        # the C table is dde.breaking_points of this tau
        want = breaking_points([tau], 0.0, np.inf, 5)
        np.testing.assert_array_equal(brk, want)
        runs[tau] = X[:, 0]
    assert np.max(np.abs(runs[0.37] - runs[0.21])) > 0.1   # the delay did change


def test_several_delays_chain_and_a_fixed_one(tmp_path):
    h = 1e-3
    c = CModel(multi_model(), tmp_path, method="rk4", h=h, delays="exact", delay_history="dense",
               tau_max={"d1": 0.02, "d3": 0.03})
    assert c.pnames == ["T", "td", "t3"]
    n = 150
    for td, t3 in ((0.0123, 0.0077), (0.0171, 0.0049), (0.02, 0.015)):
        X, Y, brk = c.run(n, [0.05, td, t3], u=[0.8])
        ref = ls.simulate(multi_model(td, t3), n * h, method="rk4", h=h, inputs={"u": 0.8},
                          delay_history="dense", warn=False)
        _close(X, np.column_stack([ref["x"], ref["w"]])[1:], 1e-12)
        _close(Y[:, 0], ref["y"][1:], 1e-12)
        s = multi_model(td, t3).system()
        want = breaking_points(effective_delays(s, np.asarray(s.tau0, float).ravel()), 0.0, np.inf, 5)
        np.testing.assert_array_equal(brk, want)


# ---------------------------------------------------------------------------- order at a changed tau

def test_order_four_at_a_tau_other_than_the_generated_one(tmp_path):
    """Generated at τ = 0.37, run at τ = 0.29 (off every grid h = 0.1/2^k): RK4's fourth order."""
    exact = dde_method_of_steps(sp.Integer(-1), sp.Integer(-2), sp.Rational(29, 100), sp.Integer(1))
    hs = [0.1 / 2**k for k in range(5)]
    err = []
    for i, h in enumerate(hs):
        d = tmp_path / f"h{i}"
        d.mkdir()
        c = CModel(scalar_model(), d, method="rk4", h=h, delays="exact", delay_history="dense", tau_max={"d": 0.4})
        X, _, _ = c.run(int(round(1.0 / h)), [0.29])
        err.append(abs(X[-1, 0] - exact))
    err = np.array(err)
    slope = np.polyfit(np.log(hs), np.log(err), 1)[0]
    pair = np.log2(err[:-1] / err[1:])
    assert 3.6 <= slope <= 4.6 and np.all(pair > 3.3), (slope, pair)


# ---------------------------------------------------------------------------- refusals

def test_init_refuses_a_tau_out_of_range_naming_the_delay(tmp_path):
    c = CModel(multi_model(), tmp_path, method="rk4", h=1e-3, delays="exact", delay_history="dense",
               tau_max={"d1": 0.02, "d3": 0.03})
    assert c.refused([0.05, 0.0123, 0.0077]) == (0, None)
    assert c.refused([0.05, 0.0201, 0.0077]) == (DELAY, "d1")          # above tau_max
    assert c.refused([0.05, 0.0123, 0.0151]) == (DELAY, "d3")          # 2 t3 above its tau_max
    assert c.refused([0.05, 0.0009, 0.0077]) == (DELAY, "d1")          # shorter than h
    assert c.refused([0.05, -0.01, 0.0077]) == (DELAY, "d1")
    assert c.refused([0.05, 0.0123, float("nan")]) == (DELAY, "d3")
    assert c.refused([0.05, 0.0123, float("inf")]) == (DELAY, "d3")
    assert "DELAY" in c.fn("strerror", [ctypes.c_int], ctypes.c_char_p)(DELAY).decode()


def test_bad_tau_max_raises_our_errors(tmp_path):
    with pytest.raises(UnknownNameError, match="did you mean 'd1'"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max={"dd1": 0.1})
    with pytest.raises(SpecError, match="below the delay's default"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max={"d1": 0.01})
    with pytest.raises(SpecError, match="no parameter sets the delay 'd2'"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max={"d2": 0.1})
    with pytest.raises(SpecError, match=r"tau_max\['d1'\].*finite"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max={"d1": float("inf")})
    with pytest.raises(SpecError, match="positive, finite"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max={"d1": -0.1})
    with pytest.raises(SpecError, match="delay_history='dense'"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="register", tau_max={"d1": 0.1})
    with pytest.raises(SpecError, match="must be a dict"):
        codegen(multi_model(), tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max=0.1)
    m = Model("shared")
    t = m.parameter("t", 0.01)
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, t, name="a") - m.delay(x, 2 * t, name="b"))
    with pytest.raises(SpecError, match="give tau_max for 'b' too"):
        codegen(m, tmp_path, h=1e-3, delays="exact", delay_history="dense", tau_max={"a": 0.1})
    assert not list(tmp_path.iterdir())                # nothing written


# ---------------------------------------------------------------------------- FMU

fmpy = pytest.importorskip("fmpy")
import fmpy.validation  # noqa: E402

from tests.shared import fmpy_slave as _slave  # noqa: E402


def test_fmu_tau_set_before_initialization_equals_simulate(tmp_path):
    h = 0.0333
    path = str(tmp_path / "dtau.fmu")
    ls.fmu(scalar_model(), path, kind="cs", h=h, delays="exact", delay_history="dense", tau_max={"d": 0.5})
    assert fmpy.validation.validate_fmu(path) == []
    md = zipfile.ZipFile(path).read("modelDescription.xml").decode()
    row = next(line for line in md.splitlines() if 'name="tau"' in line)
    assert 'causality="parameter" variability="fixed"' in row and "fixed at export" not in row
    assert "read at initialization" in row
    n = 60
    for tau in (0.21, 0.5):
        log = []
        s, vr = _slave(path, tmp_path, f"a{tau}", log)
        s.setupExperiment(startTime=0.0)
        s.setReal([vr["tau"]], [tau])
        s.enterInitializationMode()
        s.exitInitializationMode()
        got = []
        for k in range(n):
            s.doStep(k * h, h)
            got.append(s.getReal([vr["x"]])[0])
        s.terminate()
        s.freeInstance()
        ref = ls.simulate(scalar_model(tau=tau), n * h, method="rk4", h=h, delay_history="dense", warn=False)
        _close(got, ref["x"][1:], 1e-12)
    log = []
    s, vr = _slave(path, tmp_path, "bad", log)
    s.setupExperiment(startTime=0.0)
    s.setReal([vr["tau"]], [0.6])
    s.enterInitializationMode()
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        s.exitInitializationMode()
    assert "delay d" in log[-1][1] and "tau_max" in log[-1][1], log
    s.freeInstance()


def test_fmu_bad_tau_max(tmp_path):
    with pytest.raises(SpecError, match="tau_max"):
        ls.fmu(scalar_model(), str(tmp_path / "a.fmu"), kind="cs", h=0.01, delays="exact", delay_history="register",
               tau_max={"d": 0.5})
    with pytest.raises(UnknownNameError, match="did you mean"):
        ls.fmu(scalar_model(), str(tmp_path / "a.fmu"), kind="cs", h=0.01, delays="exact",
               delay_history="dense", tau_max={"dd": 0.5})


# ---------------------------------------------------------------------------- command line

MODEL_FILE = """
import lpre_sym as ls

def build(**params):
    m = ls.Model("clitau")
    t = m.parameter("tau", params.get("tau", 0.37))
    x = m.state("x", 1.0)
    m.ode(x, -x - 2.0 * m.delay(x, t, name="d"))
    return m
"""


def test_cli_tau_max(tmp_path, capsys):
    from lpre_sym.cli import main
    (tmp_path / "clitau.py").write_text(MODEL_FILE)
    model = str(tmp_path / "clitau.py")
    assert main(["codegen", model, "--out", str(tmp_path / "gen"), "--h", "0.01", "--delay-history", "dense",
                 "--tau-max", "d=0.5"]) == 0
    header = (tmp_path / "gen" / "clitau.h").read_text()
    assert "CLITAU_TAU_RUNTIME" in header and "tau_max = 0.5" in header
    code = main(["codegen", model, "--out", str(tmp_path / "gen2"), "--h", "0.01", "--delay-history", "dense",
                 "--tau-max", "dd=0.5"])
    err = capsys.readouterr().err
    assert code != 0 and "did you mean 'd'" in err and not (tmp_path / "gen2" / "clitau.h").exists()
    assert main(["fmu", model, "--out", str(tmp_path / "c.fmu"), "--h", "0.01", "--delay-history", "dense",
                 "--tau-max", "d=0.5"]) == 0
    md = zipfile.ZipFile(tmp_path / "c.fmu").read("modelDescription.xml").decode()
    assert "read at initialization" in md


def test_single_precision_refused(tmp_path):
    with pytest.raises(SpecError, match="real='double'"):
        codegen(scalar_model(), tmp_path, h=0.01, delays="exact", delay_history="dense", tau_max={"d": 0.5},
                real="float")


@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_stack_bound_with_run_time_delays(tmp_path, opt):
    """NAME_STACK_BYTES still bounds gcc's -fstack-usage along every call chain (the tau function and the
    breaking-point table run inside NAME_init)."""
    import re
    files = codegen(multi_model(), tmp_path, method="rk4", h=1e-3, delays="exact", delay_history="dense",
                    tau_max={"d1": 0.02, "d3": 0.03})
    out = tmp_path / "su"
    out.mkdir()
    r = subprocess.run([GCC] + STRICT[:-1] + [opt, "-fstack-usage", "-c", files["c"], "-o", str(out / "m.o")],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    frames = {}
    for line in (out / "m.su").read_text().strip().splitlines():
        loc, size, kind = line.split("\t")
        assert kind in ("static", "dynamic,bounded"), line
        frames[loc.rsplit(":", 1)[-1]] = int(size)
    f = lambda n: frames.get(f"mtau_{n}", 0)  # noqa: E731
    body = max([v for k, v in frames.items() if "_cs_casadi_f" in k] + [0])
    leaf = max(body, f("read") + frames.get("lpre_count", 0) + frames.get("lpre_herm", 0), f("push"))
    run = f("advance") + f("part") + leaf
    table = f("break_table") + max(f("bsort"), f("bmerge"))
    init = f("init") + max(f("call") + body, table)
    chains = [f("step") + max(init, f("instance_step") + run), f("simulate") + max(init, f("instance_run") + run),
              f("instance_run_sampled") + run]
    bound = int(re.search(r"#define MTAU_STACK_BYTES (\d+)", Path(files["h"]).read_text()).group(1))
    assert max(chains) <= bound, (frames, bound)
    assert f("break_table") > 0 or opt != "-O0"        # (inlined into NAME_init at -O2)

"""Generated C with the dense delay history (``codegen(..., delay_history="dense")``).

The generated code is compiled with ``gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2`` and called
through ctypes. References: :func:`lpre_sym.simulate` with ``delay_history="dense"`` (the method of
steps in Python: the same steps, so agreement to rounding), and for the order of convergence the
exact solution of x' = a x + b x(t - τ) with a constant past, by the method of steps in sympy.
"""

import ctypes
import dataclasses
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import lpre_sym as ls
from lpre_sym import codegen, jit_stepper
from lpre_sym.errors import DelayError, SpecError
from lpre_sym.model import Model
from tests.shared import dde_method_of_steps

GCC = "gcc"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
pytestmark = pytest.mark.skipif(subprocess.run(["which", GCC], capture_output=True).returncode != 0,
                                reason="gcc not installed")
DP = ctypes.POINTER(ctypes.c_double)


def _compile(args, cwd):
    r = subprocess.run([GCC] + args, cwd=cwd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "", r.stderr  # no warnings either
    return r


class CModel:
    """A strictly compiled generated module, run through its instance API."""

    def __init__(self, model, directory, **opts):
        self.files = codegen(model, directory, **opts)
        self.name = Path(self.files["c"]).stem
        self.header = Path(self.files["h"]).read_text()
        _compile(STRICT + ["-fPIC", "-shared", "-o", "lib.so", self.files["c"], "-lm"], directory)
        self.lib = ctypes.CDLL(str(Path(directory) / "lib.so"))
        import re
        self.nx, self.nz, self.ny, self.nu = (int(re.search(rf"#define {self.name.upper()}_{k} (\d+)", self.header)
                                                  .group(1)) for k in ("NX", "NZ", "NY", "NU"))

    def fn(self, what, args, res=ctypes.c_int):
        f = getattr(self.lib, f"{self.name}_{what}")
        f.argtypes, f.restype = args, res
        return f

    def run(self, n, u=None, x0=None):
        """(X, Z, Y) after each of n steps (rows), and the return code."""
        size = self.fn("work_size", [], ctypes.c_size_t)()
        inst = ctypes.create_string_buffer(size)
        u = np.ascontiguousarray(np.asarray([] if u is None else u, float).reshape(-1))
        assert u.size in (0, self.nu)
        x0 = None if x0 is None else np.ascontiguousarray(x0, float)
        uu = u if u.size else np.zeros(1)
        rc = self.fn("init", [ctypes.c_void_p, DP, DP, DP, ctypes.c_double])(
            inst, x0.ctypes.data_as(DP) if x0 is not None else None, uu.ctypes.data_as(DP) if u.size else None,
            None, 0.0)
        assert rc == 0
        X, Z, Y = (np.empty((n, max(k, 1))) for k in (self.nx, self.nz, self.ny))
        run = self.fn("instance_run", [ctypes.c_void_p, DP, ctypes.c_int, DP, ctypes.c_int, DP, DP, DP,
                                       ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)])
        rc = run(inst, uu.ctypes.data_as(DP) if u.size else None, 0, None, n, X.ctypes.data_as(DP),
                 Z.ctypes.data_as(DP), Y.ctypes.data_as(DP), None, None)
        return X[:, :self.nx], Z[:, :self.nz], Y[:, :self.ny], rc


# ---------------------------------------------------------------------------- models

def scalar_model(tau=0.37, a=-1.0, b=-2.0):
    m = Model("dde1")
    x = m.state("x", 1.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d"))
    return m


def multi_model():
    """Three delays off the step grid (one of them inside another delayed expression), two inputs,
    a parameter that sets a delay (frozen), a limit and two outputs (one delay-dependent)."""
    m = Model("multi")
    T = m.parameter("T", 0.05)
    td = m.parameter("td", 0.0123)
    x = m.state("x", 1.0)
    w = m.state("w", 0.0)
    u = m.input("u", 0.5)
    v = m.input("v", -0.1)
    d1 = m.delay(x, td, name="d1")
    d2 = m.delay(x + w + v, 0.0041, name="d2")
    d3 = m.delay(d1 * w + x, 0.0077, name="d3")
    m.ode(x, (u - 1.5 * d1 - 0.2 * x**3 + 0.3 * d3) / T)
    m.ode(w, (d2 - w) / (2 * T))
    m.limit(w, -5.0, 5.0)
    m.output("y", d1 + w)
    m.output("q", x * v)
    return m


def dae_model():
    m = Model("ddae")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.5)
    u = m.input("u", 0.2)
    m.ode(x, -2.0 * m.delay(x + z, 0.0032, name="d1") + u)
    m.alg(z**3 + z - x)
    m.output("y", z)
    return m


def _close(a, b, tol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    err = float(np.max(np.abs(a - b) / (1.0 + np.abs(b)))) if a.size else 0.0
    assert err <= tol, err
    return err


# ---------------------------------------------------------------------------- agreement with simulate

@pytest.mark.parametrize("h", [0.05, 0.037, 0.0333])   # tau/h = 7.4, 10 (the breaking points on the grid), 11.1
def test_scalar_equals_simulate_dense(tmp_path, h):
    c = CModel(scalar_model(), tmp_path, method="rk4", h=h, delays="exact", delay_history="dense")
    n = int(round(3.0 / h))                          # 8 delays: past every breaking point of the table
    X, _, _, rc = c.run(n)
    assert rc == 0
    ref = ls.simulate(scalar_model(), n * h, method="rk4", h=h, warn=False)   # delay_history="dense" default
    on_grid = abs(0.37 / h - round(0.37 / h)) < 1e-9
    assert ref.cost["steps"] == n if on_grid else ref.cost["steps"] > n   # split at the breaking points
    _close(X[:, 0], ref["x"][1:], 1e-12)


def test_step_equal_to_the_delay(tmp_path):
    """h = τ: each step reads back to the newest point exactly."""
    c = CModel(scalar_model(tau=0.05), tmp_path, method="rk4", h=0.05, delays="exact", delay_history="dense")
    X, _, _, rc = c.run(40)
    ref = ls.simulate(scalar_model(tau=0.05), 2.0, method="rk4", h=0.05, warn=False)
    assert rc == 0
    _close(X[:, 0], ref["x"][1:], 1e-12)


@pytest.mark.parametrize("method", ["rk4", "merson", "heun"])
def test_several_delays_inputs_outputs_equal_simulate_dense(tmp_path, method):
    h = 1e-3
    c = CModel(multi_model(), tmp_path, method=method, h=h, delays="exact", delay_history="dense")
    assert c.header.count("Frozen parameters") == 1 and "td = 0.0123" in c.header
    n = 150                                          # 12 times the longest delay
    u = [0.8, 0.25]                                  # not the defaults
    X, _, Y, rc = c.run(n, u=u)
    assert rc == 0
    ref = ls.simulate(multi_model(), n * h, method=method, h=h, inputs={"u": u[0], "v": u[1]}, warn=False)
    assert ref.cost["steps"] > n
    _close(X, np.column_stack([ref["x"], ref["w"]])[1:], 1e-12)
    _close(Y, np.column_stack([ref["y"], ref["q"]])[1:], 1e-12)


def test_dae_equals_simulate_dense(tmp_path):
    h = 1e-3
    c = CModel(dae_model(), tmp_path, method="rk4", h=h, delays="exact", delay_history="dense")
    X, Z, Y, rc = c.run(40)
    ref = ls.simulate(dae_model(), 0.04, method="rk4", h=h, warn=False)
    assert rc == 0
    _close(X[:, 0], ref["x"][1:], 1e-12)
    _close(Z[:, 0], ref["z"][1:], 1e-12)
    _close(Y[:, 0], ref["y"][1:], 1e-12)


def test_lpre_engine_five_delays_equals_simulate_dense(tmp_path):
    """The bundled engine: a DAE with five delays, none a multiple of h = 1.5e-4 s, an input step."""
    m = ls.load_model("lpre_engine")
    s = m.system()
    c = CModel(m, tmp_path, method="rk4", h=1.5e-4, delays="exact", delay_history="dense")
    X, Z, Y, rc = c.run(600, u=[0.6])
    ref = ls.simulate(m, 0.09, method="rk4", h=1.5e-4, inputs={"P1": 0.6}, warn=False)
    assert rc == 0 and ref.cost["steps"] > 600 + 100      # over a hundred steps split at breaking points
    R = np.column_stack([ref[n] for n in s.x_names])[1:]
    assert np.all(np.ptp(R[:, :2], axis=0) > 1.0)          # a transient, not a steady state
    _close(X, R, 1e-12)
    _close(Z, np.column_stack([ref[n] for n in s.z_names])[1:], 1e-12)
    _close(Y, np.column_stack([ref[n] for n in s.y_names])[1:], 1e-12)

def test_jit_stepper_dense_matches_the_strict_build(tmp_path):
    c = CModel(multi_model(), tmp_path, method="rk4", h=1e-3, delays="exact", delay_history="dense")
    X, _, Y, _ = c.run(60)
    js = jit_stepper(multi_model(), method="rk4", h=1e-3, delays="exact", delay_history="dense")
    assert js.nhist == 0 and js.stepper is None
    Xj, _, Yj, S, done, _ = js.run_sampled(js.x0, None, js.p0, 0.0, 60)
    assert done == 60 and not S.any()
    _close(Xj, X, 1e-14)
    _close(Yj, Y, 1e-14)


def test_example_program_runs(tmp_path):
    c = CModel(scalar_model(), tmp_path, method="rk4", h=0.05, delays="exact", delay_history="dense")
    _compile(STRICT + ["-o", "ex", c.files["example"], c.files["c"], "-lm"], tmp_path)
    out = subprocess.run([str(tmp_path / "ex"), "60", "60"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1].split()
    ref = ls.simulate(scalar_model(), 3.0, method="rk4", h=0.05, warn=False)
    assert float(last[0]) == pytest.approx(3.0)
    _close(float(last[1]), ref["x"][-1], 1e-12)


def test_single_precision_build(tmp_path):
    """real="float": the same dense history in C floats; agrees with the double run to float accuracy."""
    files = codegen(scalar_model(), tmp_path, method="rk4", h=0.05, delays="exact", delay_history="dense",
                    real="float")
    assert "SINGLE PRECISION" in Path(files["h"]).read_text()
    _compile(STRICT + ["-o", "ex", files["example"], files["c"], "-lm"], tmp_path)
    out = subprocess.run([str(tmp_path / "ex"), "60", "60"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    x = float(out.stdout.strip().splitlines()[-1].split()[1])
    ref = ls.simulate(scalar_model(), 3.0, method="rk4", h=0.05, warn=False)["x"][-1]
    assert abs(x - ref) < 1e-5 and x != ref

# ---------------------------------------------------------------------------- order of convergence

def test_order_four_dense_against_order_two_register(tmp_path):
    """τ = 0.37 off every step grid h = 0.1/2^k: the dense history keeps RK4's fourth order, the shift
    registers give second order (the kinks at the breaking points fall between samples)."""
    a, b, tau, t_end = sp.Integer(-1), sp.Integer(-2), sp.Rational(37, 100), sp.Integer(1)
    exact = dde_method_of_steps(a, b, tau, t_end)
    assert exact == pytest.approx(-0.13407098978127885, abs=1e-15)   # the value docs/export.rst uses
    hs = [0.1 / 2**k for k in range(5)]
    err = {}
    for hist in ("dense", "register"):
        e = []
        for i, h in enumerate(hs):
            d = tmp_path / f"{hist}{i}"
            d.mkdir()
            c = CModel(scalar_model(), d, method="rk4", h=h, delays="exact", delay_history=hist)
            X, _, _, rc = c.run(int(round(1.0 / h)))
            assert rc == 0
            e.append(abs(X[-1, 0] - exact))
        err[hist] = np.array(e)
    slope = {k: np.polyfit(np.log(hs), np.log(v), 1)[0] for k, v in err.items()}
    pair = {k: np.log2(v[:-1] / v[1:]) for k, v in err.items()}
    assert 3.6 <= slope["dense"] <= 4.6, (slope, pair)
    assert np.all(pair["dense"] > 3.3), pair
    assert 1.5 <= slope["register"] <= 2.5, (slope, pair)
    assert np.all(pair["register"] < 2.7), pair
    assert np.all(err["dense"][1:] < err["register"][1:] / 10)


# ---------------------------------------------------------------------------- header, stack, bad input

def test_header_says_which_history_and_order(tmp_path):
    import re
    (tmp_path / "d").mkdir()
    dense = CModel(scalar_model(), tmp_path / "d", method="rk4", h=0.05, delays="exact", delay_history="dense")
    assert "a dense history" in dense.header and "fourth order" in dense.header
    ring = int(re.search(r"#define DDE1_RING (\d+)", Path(dense.files["c"]).read_text()).group(1))
    assert ring >= math.ceil(0.37 / 0.05) + 2
    (tmp_path / "r").mkdir()
    reg = codegen(scalar_model(), tmp_path / "r", method="rk4", h=0.05, delays="exact", delay_history="register")
    text = Path(reg["h"]).read_text()
    assert "one register per" in text and "second" in text and "delay_history='dense'" in text


def test_header_worst_case_parts_per_step(tmp_path):
    """The header's bound of a step's cost: the most parts simulate's grid splits one step into."""
    import re
    from lpre_sym.integrate.history import breaking_points, effective_delays, fixed_grid

    h = 1e-3
    files = codegen(multi_model(), tmp_path, method="rk4", h=h, delays="exact", delay_history="dense")
    said = int(re.search(r"A step costs at most (\d+) evaluation", Path(files["h"]).read_text()).group(1))
    s = multi_model().system()
    n = 400                                          # beyond the last breaking point
    brk = breaking_points(effective_delays(s, s.tau0), 0.0, n * h, 5)
    assert brk.max() < (n - 1) * h
    _, ipos = fixed_grid(0.0, h, n, brk)
    assert said == int(np.max(np.diff(ipos))) >= 2

@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_stack_bound(tmp_path, opt):
    import re
    files = codegen(multi_model(), tmp_path, method="rk4", h=1e-3, delays="exact", delay_history="dense")
    out = tmp_path / "su"
    out.mkdir()
    _compile(STRICT[:-1] + [opt, "-fstack-usage", "-c", files["c"], "-o", str(out / "m.o")], tmp_path)
    frames = {}
    for line in (out / "m.su").read_text().strip().splitlines():
        loc, size, kind = line.split("\t")
        assert kind in ("static", "dynamic,bounded"), line
        frames[loc.rsplit(":", 1)[-1]] = int(size)
    f = lambda n: frames.get(f"multi_{n}", 0)  # noqa: E731
    body = max([v for k, v in frames.items() if "_cs_casadi_f" in k] + [0])
    leaf = max(body, f("read") + frames.get("lpre_count", 0) + frames.get("lpre_herm", 0), f("push"))
    run = f("advance") + f("part") + leaf
    init = f("init") + f("call") + body
    chains = [f("step") + max(init, f("instance_step") + run), f("simulate") + max(init, f("instance_run") + run),
              f("instance_run_sampled") + run]
    bound = int(re.search(r"#define MULTI_STACK_BYTES (\d+)", Path(files["h"]).read_text()).group(1))
    assert max(chains) <= bound, (frames, bound)
    assert bound < 4 * max(chains) + 8192


def test_bad_input_names_the_delay(tmp_path):
    with pytest.raises(DelayError, match=r"'d'.*h at most the shortest delay|longer than the delay 'd'"):
        codegen(scalar_model(), tmp_path, method="rk4", h=0.5, delays="exact", delay_history="dense")
    s = scalar_model().system()
    bad = dataclasses.replace(s, tau0=np.array([-0.2]))
    with pytest.raises(DelayError, match=r"delay 'd' has tau = -0.2"):
        codegen(bad, tmp_path, method="rk4", h=0.05, delays="exact", delay_history="dense")
    with pytest.raises(DelayError, match="delay 'd'"):            # the model refuses it when declared
        scalar_model(tau=0.0)
    with pytest.raises(SpecError, match="delay_history must be"):
        codegen(scalar_model(), tmp_path, method="rk4", h=0.05, delays="exact", delay_history="hermite")
    with pytest.raises(DelayError, match="multistep"):
        codegen(scalar_model(), tmp_path, method="ab2", h=0.05, delays="exact", delay_history="dense")
    from lpre_sym import build_stepper
    with pytest.raises(SpecError, match="not a Stepper"):
        codegen(build_stepper(scalar_model(), "rk4", 0.05), tmp_path, delay_history="dense")
    assert not list(tmp_path.iterdir())              # nothing written


# ---------------------------------------------------------------------------- FMU and command line

def loop_model():
    """dx/dt = -k x(t - tau) + u, tau = 10.5 h (a parameter, frozen at export), a lower limit, an output."""
    m = Model("loop")
    k = m.parameter("k", 2.0)
    tau = m.parameter("tau", 0.0105)
    x = m.state("x", 1.0)
    u = m.input("u", 0.5)
    d = m.delay(x, tau, name="d1")
    m.ode(x, -k * d + u)
    m.limit(x, lo=0.4)
    m.output("y", x + d)
    return m


def test_cs_fmu_dense_validates_and_equals_simulate(tmp_path):
    fmpy = pytest.importorskip("fmpy")
    import fmpy.validation
    from lpre_sym import fmu as write_fmu

    h = 1e-3
    p = write_fmu(loop_model(), tmp_path / "loop.fmu", kind="cs", method="rk4", h=h, delay_history="dense")
    assert fmpy.validation.validate_fmu(p) == []
    assert "method of steps" in fmpy.read_model_description(p).description
    r = fmpy.simulate_fmu(p, stop_time=1.0, output_interval=5 * h, output=["x", "y"], start_values={"u": 0.3})
    ref = ls.simulate(loop_model(), 1.0, method="rk4", h=h, inputs={"u": 0.3}, warn=False)   # dense
    assert ref["x"].min() == pytest.approx(0.4)      # the limit is active
    for n in ("x", "y"):
        _close(np.asarray(r[n]), ref[n][::5], 1e-12)
    reg = ls.simulate(loop_model(), 1.0, method="rk4", h=h, inputs={"u": 0.3}, warn=False, delay_history="register")
    assert np.max(np.abs(reg["x"][::5] - np.asarray(r["x"]))) > 1e-7   # a different history, visibly
    with pytest.raises(SpecError, match="co-simulation"):
        write_fmu(loop_model(), tmp_path / "me.fmu", kind="me", delays="pade:2", delay_history="dense")
    with pytest.raises(DelayError, match="'d1'"):
        write_fmu(loop_model(), tmp_path / "big.fmu", kind="cs", h=0.02, delay_history="dense")


def test_cli_codegen_delay_history(tmp_path):
    from lpre_sym.cli import main

    path = tmp_path / "dde1.py"
    path.write_text("import lpre_sym as ls\n\ndef build():\n    m = ls.Model('dde1')\n    x = m.state('x', 1.0)\n"
                    "    m.ode(x, -x - 2 * m.delay(x, 0.37, name='d'))\n    return m\n")
    assert main(["codegen", str(path), "--out", str(tmp_path / "d"), "--h", "0.05", "--delay-history", "dense"]) == 0
    assert "a dense history" in (tmp_path / "d" / "dde1.h").read_text()
    # the default is simulate's: dense where it can run, else the registers with a note saying why
    assert main(["codegen", str(path), "--out", str(tmp_path / "r"), "--h", "0.05"]) == 0
    assert "a dense history" in (tmp_path / "r" / "dde1.h").read_text()
    assert main(["codegen", str(path), "--out", str(tmp_path / "l"), "--h", "0.5"]) == 0
    header = (tmp_path / "l" / "dde1.h").read_text()
    assert "a dense history" not in header and "longer than the shortest delay" in header
    assert main(["codegen", str(path), "--out", str(tmp_path / "r2"), "--h", "0.05", "--delay-history",
                 "register"]) == 0
    assert "a dense history" not in (tmp_path / "r2" / "dde1.h").read_text()
    assert main(["codegen", str(path), "--out", str(tmp_path / "x"), "--h", "0.5", "--delay-history", "dense"]) != 0


def test_cs_fmu_dense_state_copy_and_reset(tmp_path):
    """fmi2GetFMUstate / SetFMUstate / serialization copy the dense ring; fmi2Reset starts it again."""
    fmpy = pytest.importorskip("fmpy")
    from fmpy.fmi2 import FMU2Slave
    from lpre_sym import fmu as write_fmu

    h, n = 1e-3, 40
    p = write_fmu(loop_model(), tmp_path / "loop.fmu", kind="cs", method="rk4", h=h, delay_history="dense")
    md = fmpy.read_model_description(p)
    a = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(p, unzipdir=str(tmp_path / "u")),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a")
    a.instantiate()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    a.setupExperiment(startTime=0.0)
    a.enterInitializationMode()
    a.exitInitializationMode()
    a.doStep(0.0, n * h)
    st = a.getFMUstate()
    a.doStep(n * h, 50 * h)
    x1 = a.getReal([vr["x"]])[0]
    ref = ls.simulate(loop_model(), (n + 50) * h, method="rk4", h=h, warn=False)["x"]
    _close(x1, ref[-1], 1e-12)
    a.doStep((n + 50) * h, 7 * h)                    # move on, then back to the saved state
    a.setFMUstate(st)
    a.doStep(n * h, 50 * h)
    assert a.getReal([vr["x"]])[0] == x1
    st2 = a.deSerializeFMUstate(a.serializeFMUstate(st))
    a.setFMUstate(st2)
    a.doStep(n * h, 50 * h)
    assert a.getReal([vr["x"]])[0] == x1
    a.freeFMUstate(st)
    a.freeFMUstate(st2)
    a.reset()
    a.setupExperiment(startTime=0.0)
    a.enterInitializationMode()
    a.exitInitializationMode()
    a.doStep(0.0, 30 * h)
    _close(a.getReal([vr["x"]])[0], ref[30], 1e-12)
    a.terminate()
    a.freeInstance()


def test_partly_approximated_delays(tmp_path):
    """A dict of approximants may keep delays exact: those go to the dense history."""
    from lpre_sym import approximate

    spec = {"d2": "pade:3", "*": "exact"}
    c = CModel(multi_model(), tmp_path, method="rk4", h=1e-3, delays=spec, delay_history="dense")
    assert c.nx > 2                                  # the approximant's states
    assert "d1: tau" in c.header and "d3: tau" in c.header and "d2: tau" not in c.header
    X, _, Y, rc = c.run(80)
    ref = ls.simulate(multi_model(), 0.08, method="rk4", h=1e-3, delays=spec, warn=False)
    assert rc == 0 and ref.cost["steps"] > 80
    names = approximate(multi_model(), spec).system().x_names
    _close(X, np.column_stack([ref[n] for n in names])[1:], 1e-12)
    _close(Y, np.column_stack([ref["y"], ref["q"]])[1:], 1e-12)

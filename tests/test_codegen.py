"""Generated C: strict compilation, equality with the Python stepper, the C API, the JIT cache.

The generated code is compiled with ``gcc -std=c99 -Wall -Wextra -Werror -pedantic``
and called through ctypes; its trajectories are compared with the stepper's CasADi
Function stepped by ``mapaccum`` (and, for a linear ODE, with the closed form R(hλ)^n
of the method's stability polynomial).
"""

import ctypes
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from lpre_sym import CodegenOverwriteError, codegen, jit_stepper
from lpre_sym.export.c.target import MARKER
from lpre_sym.errors import CompilerError, DelayError
from lpre_sym.model import Model
from lpre_sym import build_stepper
from lpre_sym.core.kernels import consistent_z
from lpre_sym import approximate

GCC = "gcc"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
pytestmark = pytest.mark.skipif(subprocess.run(["which", GCC], capture_output=True).returncode != 0,
                                reason="gcc not installed")
DP = ctypes.POINTER(ctypes.c_double)


# ---------------------------------------------------------------------------- models

def ode_model():
    m = Model("vdp")
    mu = m.parameter("mu", 1.5)
    x = m.state("x", 2.0)
    v = m.state("v", 0.0)
    u = m.input("u", 0.3)
    m.ode(x, v)
    m.ode(v, mu * (1 - x**2) * v - x + u)
    m.limit(v, -2.5, 2.5)
    m.output("e", x * x + v * v)
    return m


def dae_model():
    m = Model("valve")
    k = m.parameter("k", 3.0)
    x = m.state("x", 1.0)
    y = m.state("y", 0.2)
    z1 = m.algebraic("q", 0.5)
    z2 = m.algebraic("r", 0.1)
    u = m.input("u", 0.5)
    m.ode(x, -k * z1 + u)
    m.ode(y, z1 - y + z2)
    m.alg(z1**3 + z1 - x, name="flow")
    m.alg(z2 - ca.sin(z1) * y, name="aux")
    return m


def delay_model(name="lag"):
    m = Model(name)
    T = m.parameter("T", 0.05)
    x = m.state("x", 1.0)
    w = m.state("w", 0.0)
    u = m.input("u", 0.5)
    d1 = m.delay(x, 0.0123, name="d1")
    d2 = m.delay(x + w, 0.004, name="d2")
    m.ode(x, (u - 1.5 * d1 - 0.2 * x**3) / T)
    m.ode(w, (d2 - w) / (2 * T))
    m.output("y", d1 + w)
    return m


def delay_dae_model():
    m = Model("ddae")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.5)
    u = m.input("u", 0.2)
    m.ode(x, -2.0 * m.delay(x + z, 0.0032, name="d1") + u)
    m.alg(z**3 + z - x)
    m.limit(x, 0.5, 2.0)
    return m


CASES = {
    "ode": (ode_model, dict(method="rk4", h=1e-2)),
    "dae": (dae_model, dict(method="rk2", h=5e-3)),
    "approx": (delay_model, dict(method="rk4", h=1e-3, delays="pade:3")),
    "exact": (delay_model, dict(method="rk4", h=1e-3, delays="exact", delay_history="register")),
    "exact_dae": (delay_dae_model, dict(method="rk4", h=1e-3, delays="exact", delay_history="register")),
}


def _compile(args, cwd):
    r = subprocess.run([GCC] + args, cwd=cwd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "", r.stderr  # no warnings either
    return r


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Each case: generated files, a strictly compiled shared library and example executable."""
    out = {}
    for key, (make, opts) in CASES.items():
        d = tmp_path_factory.mktemp(key)
        m = make()
        files = codegen(m, d, **opts)
        name = Path(files["c"]).stem
        _compile(STRICT + ["-O1", "-fPIC", "-shared", "-o", f"lib{name}.so", files["c"], "-lm"], d)
        _compile(STRICT + ["-O1", "-o", "example", "example_main.c", f"{name}.c", "-lm"], d)
        out[key] = dict(model=m, opts=opts, files=files, dir=d, name=name,
                        lib=ctypes.CDLL(str(d / f"lib{name}.so")))
    return out


def _p(a):
    a = np.ascontiguousarray(a, dtype=float)
    if a.size == 0:
        a = np.zeros(1)
    return a, a.ctypes.data_as(DP)


def c_simulate(case, x0, u, p, n):
    f = getattr(case["lib"], f"{case['name']}_simulate")
    f.argtypes = [DP, DP, DP, ctypes.c_int, DP]
    f.restype = ctypes.c_int
    nx = len(x0)
    out = np.full((max(n, 1), nx), np.nan)
    keep = [_p(x0), _p(u), _p(p)]
    rc = f(keep[0][1], keep[1][1], keep[2][1], n, out.ctypes.data_as(DP))
    return out[:max(n, 0)], rc


def python_reference(model, opts, n, past=None):
    """States after each of n steps, stepping the Stepper's CasADi Function (mapaccum)."""
    opts = dict(opts)
    delays = opts.pop("delays", None)
    if delays not in (None, "exact"):
        model = approximate(model, delays)
        delays = None
    st = build_stepper(model, opts["method"], opts["h"], delays=delays)
    s = st.system
    hist = st.initial_history(s.x0, s.z0, s.u0, s.p0)
    d0 = st.delays_at(hist, 0.0)
    z0 = consistent_z(s, s.x0, s.z0, s.u0, s.p0, d0)
    hist = st.initial_history(s.x0, z0, s.u0, s.p0, past)
    F = st.step.mapaccum("steps", n, 2)
    X, H, Z, S, Y = F(s.x0, hist, np.tile(s.u0.reshape(-1, 1), (1, n)), s.p0, st.h * np.arange(n).reshape(1, -1))
    return np.array(X).T.reshape(n, s.nx), np.array(S).ravel(), st, hist


# ---------------------------------------------------------------------------- tests

@pytest.mark.parametrize("key", list(CASES))
def test_c_equals_python_stepper(built, key):
    case = built[key]
    n = 400
    Xr, Sr, st, _ = python_reference(case["model"], case["opts"], n)
    s = st.system
    Xc, rc = c_simulate(case, s.x0, s.u0, s.p0, n)
    assert rc == 0
    assert np.all(Sr == 0)
    scale = np.maximum(np.abs(Xr), 1e-3)
    assert np.max(np.abs(Xc - Xr) / scale) < 1e-12
    # the run must do something (not a fixed point), or the comparison proves little
    assert np.max(np.abs(Xr[-1] - s.x0)) > 1e-3


def test_rk4_on_linear_ode_is_the_stability_polynomial(tmp_path):
    m = Model("decay")
    lam = m.parameter("lam", -3.0)
    x = m.state("x", 1.0)
    m.ode(x, lam * x)
    files = codegen(m, tmp_path, method="rk4", h=0.05)
    _compile(STRICT + ["-fPIC", "-shared", "-o", "libdecay.so", files["c"], "-lm"], tmp_path)
    case = dict(lib=ctypes.CDLL(str(tmp_path / "libdecay.so")), name="decay")
    for lv in (-3.0, -20.0):
        X, rc = c_simulate(case, [1.0], [], [lv], 30)
        z = 0.05 * lv
        R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
        np.testing.assert_allclose(X[:, 0], R ** np.arange(1, 31), rtol=1e-13)
        assert rc == 0


def test_exact_delays_with_a_varying_past_through_the_ring_buffers(built, tmp_path, monkeypatch):
    """A non-constant past exposes any mistake in the ring-buffer indexing."""
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    case = built["exact"]
    n = 300
    past = lambda t: {"x": 1.0 + 40 * t + 300 * t * t, "w": np.sin(200 * t)}  # noqa: E731
    Xr, _, st, hist = python_reference(case["model"], case["opts"], n, past=past)
    js = jit_stepper(st)
    s = st.system
    X, Z, status = js.simulate(s.x0, hist, np.tile(s.u0, (n, 1)), s.p0, 0.0)
    assert np.all(status == 0)
    np.testing.assert_allclose(X, Xr, rtol=1e-12, atol=1e-14)
    # one step with the history handed back and forth matches the CasADi step
    xn, hn, zn, code, yn = js.step(s.x0, hist, s.u0, s.p0, 0.0)
    ref = st.step(s.x0, hist, s.u0, s.p0, 0.0)
    np.testing.assert_allclose(xn, np.array(ref[0]).ravel(), rtol=1e-13)
    np.testing.assert_allclose(hn, np.array(ref[1]).ravel(), rtol=1e-13)
    np.testing.assert_allclose(yn, np.array(ref[4]).ravel(), rtol=1e-13)


def test_header_documents_the_interface(built):
    case = built["exact"]
    h = Path(case["files"]["h"]).read_text()
    c = Path(case["files"]["c"]).read_text()
    st = build_stepper(case["model"], "rk4", 1e-3, delays="exact")
    for text in (h, c, Path(case["files"]["example"]).read_text()):
        assert MARKER in text.splitlines()[0]
    assert "#define LAG_NX 2" in h and "#define LAG_NU 1" in h and "#define LAG_NP 1" in h
    assert f"#define LAG_NHIST {st.nhist}" in h
    assert "int lag_step(const double *x, const double *u, const double *p, double *x_next);" in h
    assert "int lag_simulate(const double *x0, const double *u, const double *p, int n_steps, double *x_out);" in h
    assert "cc -std=c99 -O2 -fno-math-errno -o lag_example example_main.c lag.c -lm" in h
    assert "-ffast-math" not in h.replace("do not use -ffast-math", "")
    for dn, L in st.hist_len.items():
        assert f"{dn}: tau = " in h and f"-> {L} samples" in h
    assert "CONSTANT PAST" in h and "ring buffers" in h
    assert 'const char *const lag_state_names[] = {"x", "w", NULL};' in c
    assert "const double lag_x0[] = {1.0, 0.0};" in c
    assert "#include" not in c.replace('#include "lag.h"', "").replace("#include <math.h>", "") \
        .replace("#include <stddef.h>", "").replace("#include <string.h>", "")
    # the register is not shifted in C: the reduced step reads only some samples
    assert "lag_tap_blk" in c


def test_example_main_builds_and_prints_the_trajectory(built):
    case = built["ode"]
    r = subprocess.run(["./example", "40", "10"], cwd=case["dir"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].split() == ["t", "x", "v"]
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[1:]])
    assert rows.shape == (5, 3)
    Xr, _, _, _ = python_reference(case["model"], case["opts"], 40)
    np.testing.assert_allclose(rows[:, 0], [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-15)
    np.testing.assert_allclose(rows[1:, 1:], Xr[[9, 19, 29, 39]], rtol=1e-15)


def test_two_models_link_into_one_program(built, tmp_path):
    a, b = built["ode"], built["exact_dae"]
    main = tmp_path / "two.c"
    main.write_text(textwrap.dedent("""\
        #include <stdio.h>
        #include "vdp.h"
        #include "ddae.h"
        int main(void) {
          vdp_instance i1, i2;
          double x1[VDP_NX], x2[DDAE_NX];
          int rc = vdp_init(&i1, NULL, NULL, NULL, 0.0) | vdp_init(&i2, NULL, NULL, NULL, 0.0);
          rc |= ddae_simulate(NULL, NULL, NULL, 1, x2);
          rc |= vdp_instance_step(&i1, NULL, NULL, x1);
          rc |= vdp_instance_step(&i1, NULL, NULL, x1);
          rc |= vdp_instance_step(&i2, NULL, NULL, x1);   /* an independent instance */
          printf("%d %.17g %.17g %.17g\\n", rc, i1.x[0], i2.x[0], x2[0]);
          return rc;
        }
        """))
    _compile(STRICT + ["-I", str(a["dir"]), "-I", str(b["dir"]), "-o", "two", "two.c",
                       str(a["dir"] / "vdp.c"), str(b["dir"] / "ddae.c"), "-lm"], tmp_path)
    r = subprocess.run(["./two"], cwd=tmp_path, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0
    rc, x_a2, x_b1, x_dae = r.stdout.split()
    Xa, _, _, _ = python_reference(a["model"], a["opts"], 2)
    Xb, _, _, _ = python_reference(b["model"], b["opts"], 1)
    assert float(x_a2) == pytest.approx(Xa[1, 0], rel=1e-14)
    assert float(x_b1) == pytest.approx(Xa[0, 0], rel=1e-14)
    assert float(x_dae) == pytest.approx(Xb[0, 0], rel=1e-14)


def test_return_codes(built, tmp_path):
    case = built["ode"]
    _, rc = c_simulate(case, [2.0, 0.0], [0.3], [1.5], -1)
    assert rc == 3  # bad arguments
    m = Model("blow")
    x = m.state("x", 1.0)
    m.ode(x, x * x)
    files = codegen(m, tmp_path, method="euler", h=0.5)
    _compile(STRICT + ["-fPIC", "-shared", "-o", "libblow.so", files["c"], "-lm"], tmp_path)
    X, rc = c_simulate(dict(lib=ctypes.CDLL(str(tmp_path / "libblow.so")), name="blow"), [1.0], [], [], 50)
    assert rc == 2  # non-finite
    k = int(np.argmax(~np.isfinite(X[:, 0])))
    assert k > 0 and np.all(np.isfinite(X[:k, 0])) and np.all(np.isnan(X[k + 1:, 0]))


def test_delays_need_a_choice(tmp_path):
    with pytest.raises(DelayError, match="delays='exact'.*pade"):
        codegen(delay_model(), tmp_path)
    assert not any(tmp_path.iterdir())


def test_never_overwrites_a_file_it_did_not_write(tmp_path):
    m = ode_model()
    mine = tmp_path / "vdp.c"
    mine.write_text("/* my own controller code */\n")
    with pytest.raises(CodegenOverwriteError, match=str(mine)):
        codegen(m, tmp_path, h=0.01)
    assert mine.read_text() == "/* my own controller code */\n"
    assert not (tmp_path / "vdp.h").exists()
    mine.unlink()
    files = codegen(m, tmp_path, h=0.01)
    first = Path(files["c"]).read_text()
    files = codegen(m, tmp_path, h=0.02)  # its own files are replaced
    assert Path(files["c"]).read_text() != first
    with pytest.raises(CodegenOverwriteError, match="overwrite=True"):
        codegen(m, tmp_path, h=0.02, overwrite=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["example_main.c", "vdp.c", "vdp.h"]


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    with pytest.raises(CompilerError, match="apt-get install gcc"):
        jit_stepper(ode_model(), h=0.01)


def test_simulate_jit_equals_the_python_path(tmp_path, monkeypatch):
    from lpre_sym import simulate
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    m = delay_dae_model()
    rp = simulate(m, 0.2, method="rk4", h=1e-3, warn=False)
    rj = simulate(m, 0.2, method="rk4", h=1e-3, warn=False, jit=True)
    np.testing.assert_allclose(rj["x"], rp["x"], rtol=1e-12)
    np.testing.assert_allclose(rj["z"], rp["z"], rtol=1e-12)
    assert list(tmp_path.glob("ddae-*.so"))


def test_corrupt_cache_entry_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "a"))
    js = jit_stepper(ode_model(), h=0.01)
    X1, _, _ = js.simulate(js.x0, [], np.tile(js.u0, (5, 1)), js.p0)
    # the same entry in another cache, corrupted (a crash while copying, a full disk)
    other = tmp_path / "b"
    other.mkdir()
    bad = other / Path(js.path).name
    bad.write_bytes(b"not a shared library")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(other))
    js2 = jit_stepper(ode_model(), h=0.01)
    assert js2.path == str(bad) and bad.read_bytes()[:4] == b"\x7fELF"
    X2, _, _ = js2.simulate(js.x0, [], np.tile(js.u0, (5, 1)), js.p0)
    np.testing.assert_array_equal(X1, X2)
    assert sorted(p.name for p in other.iterdir()) == [bad.name, bad.name + ".json"]  # library, its record


_RACE = textwrap.dedent("""\
    import numpy as np, sys
    sys.path.insert(0, {root!r})
    from tests.test_codegen import delay_model
    from lpre_sym import jit_stepper
    js = jit_stepper(delay_model("race"), h=1e-3, delays="exact")
    X, Z, st = js.simulate(js.x0, js.initial_history(), np.tile(js.u0, (50, 1)), js.p0)
    print(js.path, repr(float(X[-1, 0])), int(st.max()))
    """)


def test_two_processes_build_the_same_model_at_once(tmp_path):
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, LPRE_SYM_CACHE=str(tmp_path / "cache"))
    code = _RACE.format(root=root)
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1] for o in outs]
    lines = [o[0].split() for o in outs]
    assert lines[0] == lines[1] and lines[0][2] == "0"
    cache = tmp_path / "cache"
    lib = Path(lines[0][0]).name
    assert sorted(p.name for p in cache.iterdir()) == [lib, lib + ".json"]  # no temporary leftovers


# ---------------------------------------------------------------------------- issue 12: speed and faults

def _sim_pair(m, t_end, **kw):
    """simulate through CasADi's mapaccum and through the compiled C, same options."""
    from lpre_sym import simulate
    a = simulate(m, t_end, warn=False, **kw)
    b = simulate(m, t_end, warn=False, jit=True, **kw)
    return a, b


def _agree(a, b, tol=1e-12):
    assert np.array_equal(a.t, b.t)
    assert set(a.values) == set(b.values)
    for n in a.values:
        ref, got = a[n], b[n]
        assert np.all(np.isfinite(got)), n
        scale = np.maximum(np.abs(ref), 1e-3)
        assert np.max(np.abs(got - ref) / scale) < tol, (n, np.max(np.abs(got - ref) / scale))


def engine_model():
    from models.lpre_engine import build
    return build()


@pytest.mark.parametrize("make,kw", [
    (ode_model, dict(method="rk4", h=1e-2)),                      # limits, an output
    (dae_model, dict(method="rk2", h=5e-3)),                      # Newton at every stage
    (delay_model, dict(method="rk4", h=1e-3)),                    # exact delays, a delay-dependent output
    (delay_dae_model, dict(method="rk4", h=1e-3)),                # delays, DAE, limits
    (engine_model, dict(method="rk4", h=2e-4)),                   # k_c, G_noz use delay values
], ids=["ode", "dae", "delays", "delay_dae", "lpre_engine"])
def test_compiled_states_and_outputs_equal_the_python_path(make, kw, tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    if make is engine_model:   # from the steady state: a throttle step moves every output
        kw = dict(kw, inputs={"P1": 0.6})
    a, b = _sim_pair(make(), 0.4 if make is not engine_model else 0.02, **kw)
    _agree(a, b)
    assert not any("NaN" in n for n in b.notes)
    for n in b.names["outputs"]:
        assert np.ptp(a[n]) > 0, n   # the outputs move: the comparison means something


def test_compiled_time_varying_inputs_equal_the_python_path(tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    a, b = _sim_pair(dae_model(), 0.5, method="rk4", h=5e-3, inputs={"u": lambda t: 0.5 + 0.3 * ca.sin(9 * t)})
    _agree(a, b)


@pytest.mark.parametrize("jit", [False, True])
def test_decimated_run_equals_the_full_run_interpolated(jit, tmp_path, monkeypatch):
    from lpre_sym import simulate
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    m = delay_model()
    full = simulate(m, 0.5, method="rk4", h=1e-3, jit=jit, warn=False)
    t_out = np.concatenate([[0.0, 0.0105], np.linspace(0.02, 0.49, 25), [0.49995, 0.5]])
    dec = simulate(m, 0.5, method="rk4", h=1e-3, jit=jit, warn=False, t_out=t_out)
    assert np.array_equal(dec.t, t_out) and dec.status.shape == t_out.shape
    for n in full.values:
        np.testing.assert_allclose(dec[n], np.interp(t_out, full.t, full[n]), rtol=1e-13, atol=1e-15)


def nan_limited_model():
    m = Model("nanlim")
    x = m.state("x", 0.5)
    m.ode(x, ca.sqrt(x - 1.0))   # sqrt of a negative number at once
    m.limit(x, 0.0, 1.0)         # fmax/fmin would turn the NaN into a bound
    return m


def nan_limited_delay_model():
    m = Model("nanlimd")
    x = m.state("x", 0.5)
    m.ode(x, ca.sqrt(m.delay(x, 0.002, name="d") - 1.0))
    m.limit(x, 0.0, 1.0)
    return m


@pytest.mark.parametrize("make", [nan_limited_model, nan_limited_delay_model], ids=["loops", "graph"])
def test_nan_behind_a_limit_is_an_error_not_a_bound(make, tmp_path, monkeypatch):
    from lpre_sym.errors import SimulationError
    from lpre_sym import simulate
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    m = make()
    for jit in (False, True):
        with pytest.raises(SimulationError, match="non-finite at t = 0.001 .step 1 of"):
            simulate(m, 0.01, method="rk4", h=1e-3, jit=jit, warn=False)
    files = codegen(m, tmp_path / "c", method="rk4", h=1e-3, delays="exact" if m.delays else None)
    _compile(STRICT + ["-fPIC", "-shared", "-o", "libn.so", files["c"], "-lm"], tmp_path / "c")
    case = dict(lib=ctypes.CDLL(str(tmp_path / "c" / "libn.so")), name=m.name)
    _, rc = c_simulate(case, [0.5], [], [], 5)
    assert rc == 2


def _su_frames(su_text):
    """function -> bytes from gcc -fstack-usage output; an unbounded dynamic frame fails the bound."""
    frames = {}
    for line in su_text.strip().splitlines():
        loc, size, kind = line.split("\t")
        assert kind in ("static", "dynamic,bounded"), line
        frames[loc.rsplit(":", 1)[-1]] = int(size)
    return frames


def chain_model(n_osc=200):
    m = Model("chain")
    xs = [m.state(f"x{i}", 0.1 * np.cos(i)) for i in range(n_osc)]
    vs = [m.state(f"v{i}", 0.0) for i in range(n_osc)]
    for i in range(n_osc):
        left = xs[i - 1] if i else 0.0
        right = xs[i + 1] if i < n_osc - 1 else 0.0
        m.ode(xs[i], vs[i])
        m.ode(vs[i], -0.02 * vs[i] - (1 + i / n_osc) * xs[i] - 4 * xs[i] ** 3 + 6 * (left - 2 * xs[i] + right))
    m.output("e", sum(x * x for x in xs))
    return m


@pytest.mark.parametrize("key", ["ode", "dae", "exact", "exact_dae", "chain400", "lpre_engine"])
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_stack_bound_is_an_upper_bound_of_gcc_stack_usage(key, opt, built, tmp_path):
    import re
    if key == "chain400":
        m, opts = chain_model(), dict(method="rk4", h=1e-3)
        files = codegen(m, tmp_path, **opts)
        name, d = "chain", tmp_path
    elif key == "lpre_engine":   # the whole-step graph of a DAE with five exact delays
        files = codegen(engine_model(), tmp_path, method="rk4", h=2e-4, delays="exact")
        name, d = "lpre_engine", tmp_path
    else:
        files, name, d = built[key]["files"], built[key]["name"], built[key]["dir"]
    out = tmp_path / "su"
    out.mkdir()
    _compile(STRICT + [opt, "-fno-math-errno", "-fstack-usage", "-c", files["c"], "-o", str(out / "m.o")], d)
    fr = _su_frames((out / "m.su").read_text())
    f = lambda n: fr.get(f"{name}_{n}", 0)  # noqa: E731 - an inlined function has no frame of its own
    bodies = max([v for k, v in fr.items() if "_cs_casadi_f" in k] + [0])
    run = f("advance") + bodies
    init = f("init") + f("call") + bodies
    chains = [f("step") + max(init, f("instance_step") + run), f("simulate") + max(init, f("instance_run") + run),
              f("instance_run") + run, f("instance_run_sampled") + run, init]
    bound = int(re.search(rf"#define {name.upper()}_STACK_BYTES (\d+)", Path(files["h"]).read_text()).group(1))
    assert max(chains) <= bound, (fr, bound)
    assert bound < 4 * max(chains) + 8192   # and not a meaningless bound


def test_large_instance_is_not_put_on_the_stack(tmp_path):
    m = Model("longlag")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.8, name="d"))
    files = codegen(m, tmp_path, method="rk4", h=1e-4, delays="exact")
    h, c = Path(files["h"]).read_text(), Path(files["c"]).read_text()
    assert "malloc" in c and "LONGLAG_NOMEM" in h
    _compile(STRICT + ["-fPIC", "-shared", "-o", "libl.so", files["c"], "-lm"], tmp_path)
    case = dict(lib=ctypes.CDLL(str(tmp_path / "libl.so")), name="longlag")
    X, rc = c_simulate(case, [1.0], [], [], 20)
    assert rc == 0 and np.all(X[:, 0] < 1.0) and np.all(np.diff(X[:, 0]) < 0)


def test_step_counter_is_64_bit(built):
    h = Path(built["ode"]["files"]["h"]).read_text()
    assert "long long steps;" in h and "long long n_steps" in h


def test_codegen_runs_the_step_check_of_simulate(tmp_path):
    from lpre_sym.errors import StepSizeWarning
    with pytest.warns(StepSizeWarning, match="outside the stability region"):
        files = codegen(engine_model(), tmp_path, method="rk4", h=0.1, delays="exact")
    assert "step check at the defaults" in Path(files["h"]).read_text()


def test_a_model_named_example_main_does_not_overwrite_its_c_file(tmp_path):
    from lpre_sym.errors import ModelError
    m = Model("example_main")
    x = m.state("x", 1.0)
    m.ode(x, -x)
    with pytest.raises(ModelError, match="example_main"):
        codegen(m, tmp_path, h=0.1)
    assert not any(tmp_path.iterdir())
    files = codegen(m, tmp_path, h=0.1, name="decay")
    assert len(set(files.values())) == 3


def test_delay_parameters_are_frozen_and_said_so(tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    m = Model("ptau")
    tau = m.parameter("tau", 0.01)
    k = m.parameter("k", 2.0)
    x = m.state("x", 1.0)
    m.ode(x, -k * m.delay(x, tau, name="d"))
    files = codegen(m, tmp_path / "c", method="rk4", h=1e-3, delays="exact")
    h, c = Path(files["h"]).read_text(), Path(files["c"]).read_text()
    assert "#define PTAU_NP 1" in h and "Frozen parameters" in h and "tau = 0.01" in h
    assert 'const char *const ptau_parameter_names[] = {"k", NULL};' in c
    js = jit_stepper(m, method="rk4", h=1e-3, delays="exact")
    assert js.np == 1 and js.frozen == {"tau": 0.01}
    a, b = _sim_pair(m, 0.1, method="rk4", h=1e-3)
    _agree(a, b)


def test_generated_c_compiles_warning_free_at_o3_native_and_with_clang(built, tmp_path):
    import shutil
    for key in ("ode", "exact_dae"):
        files = built[key]["files"]
        _compile(STRICT + ["-O3", "-march=native", "-fno-math-errno", "-c", files["c"], "-o", str(tmp_path / "a.o")],
                 built[key]["dir"])
        if shutil.which("clang"):
            r = subprocess.run(["clang"] + STRICT + ["-O2", "-c", files["c"], "-o", str(tmp_path / "b.o")],
                               capture_output=True, text=True, timeout=120)
            assert r.returncode == 0 and r.stderr == "", r.stderr


_MEMORY_SCRIPT = r"""
import resource, sys, numpy as np
sys.path.insert(0, sys.argv[1])
from lpre_sym.model import Model
from lpre_sym import simulate
n_osc, jit, n_steps, n_out = int(sys.argv[2]), sys.argv[3] == "1", int(sys.argv[4]), int(sys.argv[5])
m = Model("mem")
xs = [m.state(f"x{i}", np.cos(i)) for i in range(n_osc)]
vs = [m.state(f"v{i}", 0.0) for i in range(n_osc)]
for i in range(n_osc):
    m.ode(xs[i], vs[i])
    m.ode(vs[i], -0.1 * vs[i] - (1 + i) * xs[i] - xs[i] ** 3)
m.output("e", xs[0] ** 2 + vs[0] ** 2)
h = 1e-4
t_end = n_steps * h
t_out = None if n_out == 0 else np.linspace(0.0, t_end, n_out)
simulate(m, 100 * h, method="rk4", h=h, jit=jit, warn=False,
         t_out=None if n_out == 0 else np.linspace(0.0, 100 * h, 11))     # warm-up: build, compile, load
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
res = simulate(m, t_end, method="rk4", h=h, jit=jit, warn=False, t_out=t_out)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
size = res.t.nbytes + res.status.nbytes + sum(v.nbytes for v in res.values.values())
if n_out == 0:   # the value arrays are views of one block per kind
    size = res.t.nbytes + res.status.nbytes + 8 * res.t.size * len(res.values)
print(after - before, size, len(res.t))
"""


@pytest.mark.parametrize("n_osc,jit,n_steps", [(20, True, 1_000_000), (2, False, 1_000_000)],
                         ids=["jit", "mapaccum"])
def test_decimated_long_run_keeps_memory_bounded(n_osc, jit, n_steps, tmp_path):
    env = dict(os.environ, LPRE_SYM_CACHE=str(tmp_path))
    root = str(Path(__file__).resolve().parents[1])
    r = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, root, str(n_osc), "1" if jit else "0", str(n_steps),
                        "1001"], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    grown, size, npts = (int(v) for v in r.stdout.split())
    assert npts == 1001
    # every step stored would be 8 * (2 n_osc + 2) * 10^6 bytes (>= 48 MB); the decimated run adds < 100 MB
    assert grown < 100e6, grown


def test_full_run_peak_memory_is_close_to_its_result(tmp_path):
    env = dict(os.environ, LPRE_SYM_CACHE=str(tmp_path))
    root = str(Path(__file__).resolve().parents[1])
    r = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, root, "20", "1", "200000", "0"],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    grown, size, npts = (int(v) for v in r.stdout.split())
    assert npts == 200001 and size > 60e6
    assert grown <= 1.6 * size, (grown, size)


def test_compiled_multirate_and_step_lag_equal_the_python_path(tmp_path, monkeypatch):
    """The graph emitter (multirate groups, step-lagged algebraic variables) against mapaccum."""
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    m = Model("two")
    X = m.state("X", 1.0)
    f = m.state("fast_a", 0.0)
    p1 = m.algebraic("p1", 1.0)
    p2 = m.algebraic("p2", 1.0)
    m.ode(X, -X + 0.5 * p1 + f)
    m.ode(f, (X - f) / 1e-3)
    m.alg(p1 - p2 - X, name="force")
    m.alg(p1 + p2 ** 2 - 3, name="flow")
    m.limit(X, 0.0, 1.1)   # reached: without it X rises to 1.2
    m.output("q", p1 * f)
    a, b = _sim_pair(m, 0.2, method="rk4", h=2e-3, substeps={"fast_": 4}, step_lag=["p2"])
    _agree(a, b)
    assert a["X"].max() == 1.1   # the limit acts


@pytest.mark.parametrize("key", ["ode", "dae", "exact", "exact_dae"])
def test_single_precision_build_against_the_double_build(key, tmp_path, monkeypatch):
    import re
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path))
    make, opts = CASES[key]
    m = make()
    files = codegen(m, tmp_path / "c", real="float", **opts)
    c, h = Path(files["c"]).read_text(), Path(files["h"]).read_text()
    # no double left in the code (comments aside); -Wdouble-promotion: no silent promotion either
    code = re.sub(r"/\*.*?\*/", "", c, flags=re.S)
    assert not re.search(r"\bdouble\b", code) and "SINGLE PRECISION" in h and "rounding limit" in h
    _compile(STRICT + ["-O2", "-Wdouble-promotion", "-c", files["c"], "-o", str(tmp_path / "f.o")], tmp_path / "c")
    jf = jit_stepper(m, real="float", **opts)
    jd = jit_stepper(m, **opts)
    n = 400
    hist = jd.initial_history()
    Xd, _, Yd, sd = jd.simulate(jd.x0, hist, np.tile(jd.u0, (n, 1)), jd.p0, 0.0, outputs=True)
    Xf, _, Yf, sf = jf.simulate(jf.x0, hist, np.tile(jf.u0, (n, 1)), jf.p0, 0.0, outputs=True)
    assert Xf.dtype == np.float32 and np.all(sd == 0) and np.all(sf == 0)
    err = np.max(np.abs(Xf - Xd)) / np.max(np.abs(Xd))
    eps = float(np.finfo(np.float32).eps)
    # within the single-precision error (n steps of rounding at most), and really single (not double)
    assert 1e3 * np.finfo(float).eps < err < n * eps, err
    if jd.ny:
        assert np.max(np.abs(Yf - Yd)) / np.max(np.abs(Yd)) < n * eps


def test_rounding_limit_reported_for_the_chosen_step():
    from lpre_sym.methods import rounding_limit, step_advice
    adv = step_advice([-1e4, -2.0], method="rk4")
    r = adv.rounding(1e-4, "single")
    assert r.rho == pytest.approx(5e3) and r.rho_star == pytest.approx(rounding_limit("rk4", -1, "single"))
    assert r.h_lambda_min == pytest.approx(2e-4) and r.ok
    tiny = adv.rounding(1e-7, "single")      # the slow root moves by 2e-7 per step: below δ = 1e-6
    assert not tiny.ok and "VIOLATED" in str(tiny)
    assert not step_advice([-1e12, -1.0], method="rk4").rounding(1e-12, "single").ok   # ρ above ρ*

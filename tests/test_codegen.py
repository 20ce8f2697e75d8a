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

from lpre_sym.codegen import CodegenOverwriteError, MARKER, codegen, jit_stepper
from lpre_sym.errors import CompilerError, DelayError
from lpre_sym.model import Model
from lpre_sym.stepper import build_stepper, consistent_z
from lpre_sym.transform import approximate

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
    "exact": (delay_model, dict(method="rk4", h=1e-3, delays="exact")),
    "exact_dae": (delay_dae_model, dict(method="rk4", h=1e-3, delays="exact")),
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
    from lpre_sym.simulate import simulate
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
    assert [p.name for p in other.iterdir()] == [bad.name]


_RACE = textwrap.dedent("""\
    import numpy as np, sys
    sys.path.insert(0, {root!r})
    from tests.test_codegen import delay_model
    from lpre_sym.codegen import jit_stepper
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
    assert [p.name for p in cache.iterdir()] == [Path(lines[0][0]).name]  # no temporary leftovers

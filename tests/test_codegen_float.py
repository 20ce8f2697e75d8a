"""Single precision with the times in double, and codegen's size and file faults.

``real="float"`` keeps every value in C float and every time (``NAME_time``: t0, inst->t, the step, the
delays, the dense ring's times, the breaking points, the shift registers' start) in double. References:
the double build of the same model (the float run differs by rounding only), and the exact solution of
x' = -x - 2 x(t - 0.37) with a constant past by the method of steps in sympy (``tests/shared.py``), which
depends on t - t0 only. The table of the float run's error against t0 is printed (``pytest -s``); the
documentation (docs/export.rst, "Single precision") cites it.

The size guards refuse a history the generated code cannot hold before any work (a 1e9 s delay: a shift
register of 1e12 samples was a ``std::bad_alloc`` from CasADi), a name too long for a file name is a
``ModelError`` naming the argument, and a failed write a ``CodegenWriteError`` naming the directory and
the file.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import lpre_sym as ls
from lpre_sym import codegen, jit_stepper
from lpre_sym.errors import CodegenWriteError, DelayError, ModelError
from lpre_sym.export.c import files as cfiles
from lpre_sym.export.c import generate as cgen
from lpre_sym.export.c.target import MAX_RING_DOUBLES
from lpre_sym.model import Model
from tests.shared import dde_method_of_steps, assert_clean as _clean
from tests.test_codegen_dense import dae_model as ddae

GCC, GXX = shutil.which("gcc"), shutil.which("g++")
C99 = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-Wdouble-promotion"]
CXX11 = ["-x", "c++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-O2", "-Wdouble-promotion"]
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not installed")
EPS32 = float(np.finfo(np.float32).eps)
T0S = (0.0, 1e3, 16384.0, 1e5)


def dde1(tau=0.37):
    m = Model("dde1")
    x = m.state("x", 1.0)
    m.ode(x, -x - 2.0 * m.delay(x, tau, name="d"))
    return m


def decay():
    m = Model("decay")
    x = m.state("x", 1.0)
    m.ode(x, -2.0 * x)
    return m


def _fast(fn, error, limit=1.0):
    """``fn()`` raises ``error`` within ``limit`` seconds (a refusal before any work); the exception."""
    t = time.perf_counter()
    with pytest.raises(error) as info:
        fn()
    dt = time.perf_counter() - t
    assert dt < limit, f"the refusal took {dt:.2f} s: it did work first"
    return info.value


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("jit")


def _x(js, t0, n, hist=None):
    """The states of n steps from the defaults at t0 (a constant past), and the steps' codes."""
    h0 = js.initial_history(t0=t0) if hist is None and js.nhist else hist
    X, _, status = js.simulate(js.x0, h0 if h0 is not None else [], np.tile(js.u0, (n, 1)), js.p0, t0)
    return np.asarray(X, float), status


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ---------------------------------------------------------------------------- float at late start times

@pytest.fixture(scope="module")
def dense_pair(cache):
    opts = dict(method="rk4", h=0.01, delays="exact", delay_history="dense", cache=cache)
    return jit_stepper(dde1(), **opts), jit_stepper(dde1(), real="float", **opts)


@pytest.fixture(scope="module")
def exact_at_1():
    return float(dde_method_of_steps(sp.Integer(-1), sp.Integer(-2), sp.Rational(37, 100), sp.Integer(1)))


@needs_gcc
def test_float_error_against_the_double_run_does_not_grow_with_t0(dense_pair, exact_at_1):
    """The reported fault: with float times the error grew from 4e-7 at t0 = 0 to 2e-2 at t0 = 16384."""
    jd, jf = dense_pair
    n = 400                                               # 4 s: eleven delays, the breaking points included
    errs = {}
    for t0 in T0S:
        Xd, sd = _x(jd, t0, n)
        Xf, sf = _x(jf, t0, n)
        assert np.all(sd == 0) and np.all(sf == 0) and np.all(np.isfinite(Xf))
        errs[t0] = _rel(Xf, Xd)
        # against sympy's exact solution at t0 + 1 (RK4's error at h = 0.01 is far below float's)
        assert abs(Xf[99, 0] - exact_at_1) < 20 * EPS32, (t0, Xf[99, 0] - exact_at_1)
    print("\nreal='float' vs 'double', dense history, RK4, h = 0.01, 400 steps: max |x_f - x_d| / max |x_d|")
    for t0, e in errs.items():
        print(f"  t0 = {t0:>8g} s: {e:.3g}")
    for t0 in (1e3, 1e5):
        assert errs[t0] <= 1e-5 and errs[t0] <= 2 * errs[0.0] + 10 * EPS32, errs
    assert errs[0.0] > 1e3 * np.finfo(float).eps   # and really single precision


@needs_gcc
def test_a_millisecond_step_at_t0_1e5_stays_finite_and_accurate(cache):
    """The report's NONFINITE after 4 steps at t0 = 1e5: float times could not tell t from t + h there."""
    opts = dict(method="rk4", h=1e-3, delays="exact", cache=cache)    # the default history: dense here
    jd, jf = jit_stepper(dde1(), **opts), jit_stepper(dde1(), real="float", **opts)
    n = 1500
    Xf, sf = _x(jf, 1e5, n)
    Xd, _ = _x(jd, 1e5, n)
    assert np.all(sf == 0) and np.all(np.isfinite(Xf))
    assert _rel(Xf, Xd) <= 1e-5
    # the double run sees t0 only in the rounding of its times
    np.testing.assert_allclose(Xd, _x(jd, 0.0, n)[0], rtol=0, atol=1e-9)


@needs_gcc
@pytest.mark.parametrize("t0", [1e3, 1e5, 1e5 + 4e-4])   # the last is no float: NAME_init's t0 is kept exact
def test_float_register_history_at_late_t0(cache, t0):
    """τ on the step grid: the registers' one-sided stencils at the breaking points are chosen from the step
    count since the history's start, t - t_start, computed in double."""
    opts = dict(method="rk4", h=0.01, delays="exact", delay_history="register", cache=cache)
    jd, jf = jit_stepper(dde1(), **opts), jit_stepper(dde1(), real="float", **opts)
    n = 400
    X0f, _ = _x(jf, 0.0, n)
    Xd, _ = _x(jd, t0, n)
    Xf, sf = _x(jf, t0, n)
    assert np.all(sf == 0)
    assert _rel(Xf, Xd) <= max(1e-5, 2 * _rel(X0f, Xd))
    np.testing.assert_array_equal(Xd, _x(jd, 0.0, n)[0])


@needs_gcc
def test_the_header_says_what_stays_double(tmp_path):
    f = codegen(dde1(), tmp_path, method="rk4", h=0.01, delays="exact", real="float")
    h = Path(f["h"]).read_text()
    assert "SINGLE PRECISION" in h and "dde1_time, a C double in every build" in h
    assert "typedef double dde1_time;" in h
    assert re.search(r"^  float x\[", h, flags=re.M) and re.search(r"^  dde1_time t;", h, flags=re.M)
    assert re.search(r"^  dde1_time ring_t\[", h, flags=re.M)
    assert "const float *p, dde1_time t0);" in h


# ---------------------------------------------------------------------------- C and C++ builds

BUILDS = {
    "dense": (dde1, dict(method="rk4", h=0.05, delays="exact", delay_history="dense")),
    "register": (dde1, dict(method="rk4", h=0.05, delays="exact", delay_history="register")),
    "dense_dae": (ddae, dict(method="rk4", h=1e-3, delays="exact", delay_history="dense")),
    "loop": (decay, dict(method="rk4", h=0.01)),
    "multistep": (decay, dict(method="ab3", h=0.01)),
}


def _build(compiler, flags, srcs, exe, cwd):
    r = subprocess.run([compiler] + flags + ["-o", str(exe)] + [str(s) for s in srcs] + ["-lm"], cwd=cwd,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0 and r.stderr == "", r.stderr[-3000:]
    out = subprocess.run([str(exe), "60", "60"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return [float(v) for v in out.stdout.strip().splitlines()[-1].split()]


@needs_gcc
@pytest.mark.skipif(GXX is None, reason="g++ not installed")
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("key", sorted(BUILDS))
def test_c99_and_cxx11_builds_compile_strictly_and_agree(key, real, tmp_path):
    """Both variants compile as C99 and as C++11 with warnings as errors (-Wdouble-promotion: no silent
    promotion of a float to double), and the two example programs print the same trajectory."""
    make, opts = BUILDS[key]
    f = codegen(make(), tmp_path, real=real, **opts)
    srcs = [f["example"], f["c"]]
    c = _build(GCC, C99, srcs, tmp_path / "ex_c", tmp_path)
    cxx = _build(GXX, CXX11, srcs, tmp_path / "ex_cxx", tmp_path)
    assert c[0] == pytest.approx(60 * opts["h"], rel=1e-12)   # the time, printed from a double
    np.testing.assert_allclose(cxx, c, rtol=(20 * EPS32 if real == "float" else 1e-14))


# ---------------------------------------------------------------------------- histories too large

@pytest.mark.parametrize("history", ["register", "dense", None])
def test_a_1e9_s_delay_is_refused_before_any_work(history, tmp_path):
    """A shift register of 1e12 samples was a std::bad_alloc from CasADi; the dense ring would be 8e12
    values. Both are refused in well under a second, naming the delay, τ, h and the size."""
    _ = ls.codegen, ls.jit_stepper                        # (the lazy imports, not the refusal)
    m = dde1(tau=1e9)
    opts = dict(method="rk4", h=1e-3, delays="exact", delay_history=history)
    for fn in (lambda: codegen(m, tmp_path, **opts), lambda: jit_stepper(m, cache=tmp_path / "c", **opts)):
        err = _fast(fn, DelayError)
        _clean(err, "'d'", "1e+09 s", "h = 0.001", "1e+12", "dense")
        assert ("delay_history='register'" in str(err)) == (history == "register")
    assert not list(tmp_path.iterdir())                   # nothing written


def test_registers_the_dense_ring_can_hold_suggest_it():
    m = dde1(tau=2000.0)                                  # 2e6 samples at h = 1 ms; the dense ring 1.6e7 values
    err = _fast(lambda: cgen._prepare(m, method="rk4", h=1e-3, delays="exact", newton_iters=4,
                                      delay_history="register"), DelayError)
    _clean(err, "'d'", "2e+06", f"{cgen.MAX_REGISTER_SAMPLES:.3g}", "use delay_history='dense'")
    assert 2 * (2e6 + 3) * 4 <= MAX_RING_DOUBLES


def test_a_step_that_overflows_tau_over_h_is_refused_not_an_overflow_error(tmp_path):
    m = dde1(tau=1e300)
    for history in ("register", "dense"):
        _clean(_fast(lambda hist=history: codegen(m, tmp_path, method="rk4", h=1e-300, delays="exact",
                                                  delay_history=hist), DelayError), "'d'", "inf")


def test_a_prebuilt_stepper_with_registers_above_the_cap_is_refused(monkeypatch, tmp_path):
    st = ls.build_stepper(dde1(), "rk4", 1e-3, delays="exact")       # 370-odd samples
    monkeypatch.setattr(cgen, "MAX_REGISTER_SAMPLES", 100)
    _clean(_fast(lambda: codegen(st, tmp_path), DelayError), "'d'", "tau = 0.37 s", "above the cap of 100")


# ---------------------------------------------------------------------------- names

def test_a_10000_character_name_is_a_model_error_naming_the_argument(tmp_path):
    long = "a" * 10000
    for fn in (lambda: jit_stepper(decay(), name=long, cache=tmp_path / "c"),
               lambda: jit_stepper(ls.build_stepper(decay(), "rk4", 0.01), name=long, cache=tmp_path / "c"),
               lambda: codegen(decay(), tmp_path, name=long)):
        err = _fast(fn, ModelError)
        _clean(err, "10000 characters", f"at most {cfiles.MAX_NAME_LENGTH}", "name=")
        assert len(str(err)) < 1000                       # the name is not repeated in full
    assert not list(tmp_path.iterdir())


def test_the_longest_name_fits_a_file_name_with_every_suffix(tmp_path):
    name = "q" * cfiles.MAX_NAME_LENGTH
    f = codegen(decay(), tmp_path, name=name, method="rk4", h=0.01)
    assert Path(f["c"]).name == name + ".c"
    # the JIT cache's longest file, NAME-<key>.so.json's temporary .NAME-<key>.so.json.XXXXXXXX.tmp
    assert len(f".{name}-{'0' * 32}.so.json.{'X' * 8}.tmp".encode()) <= 255
    _clean(_fast(lambda: codegen(decay(), tmp_path, name=name + "q"), ModelError), "name=")
    # every identifier of the code is NAME plus at most the documented suffix
    idents = set()
    for p in f.values():
        idents |= set(re.findall(rf"\b(?:{name}|{name.upper()})\w*", Path(p).read_text()))
    assert max(len(i) for i in idents) == len(name) + len(cfiles.LONGEST_SUFFIX)
    assert name + cfiles.LONGEST_SUFFIX in idents


# ---------------------------------------------------------------------------- failed writes

@pytest.mark.parametrize("code, words", [(errno.ENOSPC, ["full"]), (errno.EACCES, ["not writable"])])
def test_a_failed_write_names_the_directory_and_the_file(code, words, tmp_path, monkeypatch):
    out = tmp_path / "out"

    def fail(files, **kw):
        tmp = out / ".decay.c.k2j4h1x0.tmp"
        raise OSError(code, os.strerror(code), str(tmp))
    monkeypatch.setattr(cfiles, "atomic_write_set", fail)
    with pytest.raises(CodegenWriteError) as ei:
        codegen(decay(), out, method="rk4", h=0.01)
    _clean(ei.value, str(out), "(decay.c)", "no file was changed", *words)
    assert ei.value.errno == code and isinstance(ei.value, OSError)
    assert ".tmp" not in str(ei.value)                    # the user's file, not our temporary


def test_an_unreadable_existing_file_is_a_write_error_naming_it(tmp_path, monkeypatch):
    codegen(decay(), tmp_path, method="rk4", h=0.01)

    def refuse(*a, **k):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(a[0]))
    monkeypatch.setattr(cfiles, "open", refuse, raising=False)
    with pytest.raises(CodegenWriteError) as ei:
        codegen(decay(), tmp_path, method="rk4", h=0.01)
    _clean(ei.value, str(tmp_path), "decay.", "not writable")


def test_a_directory_name_too_long_is_a_write_error(tmp_path):
    out = tmp_path / ("d" * 300)
    with pytest.raises(CodegenWriteError) as ei:
        codegen(decay(), out, method="rk4", h=0.01)
    _clean(ei.value, "File name too long", "choose another output directory")

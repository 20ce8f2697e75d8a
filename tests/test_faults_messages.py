"""Messages a user's mistake or a machine's limit produce: the user's path, the argument, the variable by name.

* a file that cannot be written (missing or read-only directory, a path under a file, a full disk) names
  the path the user gave, never the atomic write's temporary, and leaves no temporary behind;
* CVODES / IDAS with an output spacing ``h`` the time cannot resolve, or too many output times, are
  refused up front by a ``SpecError`` naming ``h``;
* ``freqresp`` at a pole on the imaginary axis returns complex infinity with a warning (and the finite
  limit for the pairs that do not see the pole), the references the closed-form responses;
* a steady state that cannot exist because a state is free (x' = u, a rotor whose torques do not depend
  on its speed) names the variable, the equation and what to fix.

Through the API and through the command line (one line on stderr, the documented exit code).
"""

from __future__ import annotations

import errno
import math
import os
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

import lpre_sym as ls
from lpre_sym import cli
from lpre_sym.core import io as lio
from lpre_sym.core.newton import singular_directions
from lpre_sym.elements import Rotor
from lpre_sym.errors import ConvergenceError, LpreError, LpreWarning, OutputWriteError, SpecError
from tests.shared import fill_file_system, mount_tmpfs, unmount


# ---------------------------------------------------------------------------- helpers

LAG = '''
import lpre_sym as ls
def build():
    m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 1.0)
    m.ode(x, u - x); m.output("y", x)
    return m
'''

FREE = '''
import lpre_sym as ls
def build():
    m = ls.Model("free"); x = m.state("x", 0.0); u = m.input("u", 1.0)
    m.ode(x, u); m.output("y", x)
    return m
'''

ROTOR = '''
import lpre_sym as ls
from lpre_sym.elements import Rotor
def build():
    m = ls.Model("rotor"); r = Rotor(m.component("tpu"), J=0.05, w0=3000.0)
    r.connect(m.input("M_t", 10.0) - m.input("M_p", 8.0))
    return m
'''

INTEGRATOR = '''
import lpre_sym as ls
def build():
    m = ls.Model("integ"); x = m.state("x", 0.0); u = m.input("u", 0.0)
    m.ode(x, u); m.output("y", x)
    return m
'''


@pytest.fixture
def model_file(tmp_path):
    def make(text, name="model.py"):
        p = tmp_path / name
        p.write_text(text)
        return str(p)
    return make


def _one_line(capsys, rc, code):
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == code, err
    assert "Traceback" not in err + out
    assert len(lines) == 1 and lines[0].startswith("lpre-sym: error:"), err
    return lines[0]


def _clean(exc):
    assert isinstance(exc, LpreError), f"{type(exc).__name__}: {exc}"
    assert exc.__cause__ is None and (exc.__context__ is None or exc.__suppress_context__)
    assert "\n" not in str(exc)


def _no_temporaries(d):
    return [p.name for p in Path(d).iterdir() if p.name.endswith(".tmp")] if Path(d).is_dir() else []


@pytest.fixture
def tmpfs(tmp_path):
    made = []

    def make(size="64k"):
        p = tmp_path / f"mnt{len(made)}"
        mount_tmpfs(p, f"size={size},mode=0777")
        made.append(p)
        return p
    yield make
    for p in made:
        unmount(p)


class _FullDisk:
    """A file object whose write stores ``room`` bytes (characters) and then fails as on a full disk."""

    def __init__(self, f, room):
        self.f, self.room = f, room

    def write(self, data):
        if len(data) > self.room:
            self.f.write(data[:self.room])
            self.room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


def _disk_full_after(monkeypatch, room):
    real = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda fd, *a, **k: _FullDisk(real(fd, *a, **k), room))


# ---------------------------------------------------------------------------- files: the API

def test_a_missing_directory_is_named_as_given(tmp_path):
    target = tmp_path / "no" / "such" / "out.csv"
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write(target, "a,b\n")
    _clean(ei.value)
    msg = str(ei.value)
    assert repr(str(target)) in msg and repr(str(tmp_path / "no")) in msg and "does not exist" in msg
    assert ".tmp" not in msg and ei.value.errno == errno.ENOENT and ei.value.filename == str(target)
    assert isinstance(ei.value, OSError)


def test_a_path_under_a_file_names_the_file(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write(f / "out.csv", "a\n")
    _clean(ei.value)
    assert repr(str(f)) in str(ei.value) and "is a file, not a directory" in str(ei.value)
    assert ".tmp" not in str(ei.value) and ei.value.errno == errno.ENOTDIR


def test_etc_passwd_as_a_directory_fails_for_root_too():
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write("/etc/passwd/x.csv", "a\n")
    assert "'/etc/passwd' is a file" in str(ei.value)


def test_a_read_only_directory(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        if os.access(d, os.W_OK):
            pytest.skip("running as root: permissions do not stop this process")
        with pytest.raises(OutputWriteError) as ei:
            lio.atomic_write(d / "out.csv", "a\n")
        _clean(ei.value)
        assert repr(str(d)) in str(ei.value) and "not writable" in str(ei.value)
    finally:
        d.chmod(0o755)
    assert _no_temporaries(d) == []


def test_a_read_only_file_system(tmpfs):
    fs = tmpfs("64k")
    r = subprocess.run(["mount", "-o", "remount,ro", str(fs)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot remount read-only ({r.stderr.strip()[:200]})")
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write(fs / "out.csv", "a\n")
    _clean(ei.value)
    assert repr(str(fs)) in str(ei.value) and "read-only" in str(ei.value) and ei.value.errno == errno.EROFS


def test_a_full_disk_says_how_much_was_written(tmp_path, monkeypatch):
    target = tmp_path / "out.csv"
    text = "t,x\n" + "0.5,1.25\n" * 100
    _disk_full_after(monkeypatch, 200)
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write(target, text)
    monkeypatch.undo()
    _clean(ei.value)
    msg = str(ei.value)
    assert repr(str(target)) in msg and "is full" in msg and f"wrote 200 of {len(text)} bytes" in msg
    assert ei.value.errno == errno.ENOSPC and "Errno" not in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_really_full_disk(tmpfs):
    fs = tmpfs("64k")
    fill_file_system(fs)
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write(fs / "out.csv", "x" * 10000)
    _clean(ei.value)
    assert repr(str(fs / "out.csv")) in str(ei.value) and "full" in str(ei.value)
    assert "of 10000 bytes" in str(ei.value)
    assert sorted(p.name for p in fs.iterdir()) == ["filler"]


def test_a_writer_given_the_temporary_path_is_reported_by_the_target(tmp_path):
    def savefig(tmp):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), tmp)
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write(tmp_path / "fig.png", savefig, to_path=True)
    assert repr(str(tmp_path / "fig.png")) in str(ei.value) and ".tmp" not in str(ei.value)
    assert "bytes before it filled up" in str(ei.value)
    assert list(tmp_path.iterdir()) == []


def test_a_writers_own_error_about_another_file_passes_unchanged(tmp_path):
    def reads_elsewhere(f):
        open(tmp_path / "missing-input.txt")
    with pytest.raises(FileNotFoundError) as ei:
        lio.atomic_write(tmp_path / "out.txt", reads_elsewhere)
    assert not isinstance(ei.value, OutputWriteError) and "missing-input.txt" in str(ei.value)
    assert list(tmp_path.iterdir()) == []


def test_a_directory_name_is_refused_by_a_house_error(tmp_path):
    with pytest.raises(OutputWriteError, match="names a directory"):
        lio.atomic_write(str(tmp_path) + os.sep, "x")


def test_a_set_names_the_target_not_its_temporary(tmp_path, monkeypatch):
    def full(path, tmp, content):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), tmp)
    with pytest.raises(OutputWriteError) as ei:
        lio.atomic_write_set({tmp_path / "a.h": "A", tmp_path / "a.c": "C"}, write_temp=full)
    assert ei.value.filename == str(tmp_path / "a.h") and ".tmp" not in str(ei.value)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- files: the command line

def _simulate_to(model_file, out):
    return ["simulate", model_file(LAG), "--t-end", "0.01", "--method", "rk4", "--h", "1e-3", "--out", str(out)]


def test_cli_out_into_a_missing_directory(model_file, tmp_path, capsys):
    out = tmp_path / "nodir" / "x.csv"
    line = _one_line(capsys, cli.main(_simulate_to(model_file, out)), 6)
    assert "--out" in line and repr(str(out)) in line and "does not exist" in line and ".tmp" not in line


def test_cli_out_under_a_file(model_file, capsys):
    line = _one_line(capsys, cli.main(_simulate_to(model_file, "/etc/passwd/x.csv")), 6)
    assert "'/etc/passwd/x.csv'" in line and "'/etc/passwd' is a file" in line and ".tmp" not in line


def test_cli_out_into_a_read_only_directory(model_file, tmp_path, capsys):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        if os.access(d, os.W_OK):
            pytest.skip("running as root: permissions do not stop this process")
        line = _one_line(capsys, cli.main(_simulate_to(model_file, d / "x.csv")), 6)
    finally:
        d.chmod(0o755)
    assert repr(str(d / "x.csv")) in line and "not writable" in line and _no_temporaries(d) == []


def test_cli_out_on_a_full_disk(model_file, tmp_path, capsys, monkeypatch):
    out = tmp_path / "res" / "x.csv"
    out.parent.mkdir()
    argv = _simulate_to(model_file, out)
    _disk_full_after(monkeypatch, 10)
    rc = cli.main(argv)
    monkeypatch.undo()
    line = _one_line(capsys, rc, 6)
    assert repr(str(out)) in line and "is full (wrote 10 of " in line and "Errno" not in line
    assert list(out.parent.iterdir()) == []


def test_cli_out_on_a_really_full_disk(model_file, tmpfs, capsys):
    fs = tmpfs("64k")
    fill_file_system(fs)
    line = _one_line(capsys, cli.main(_simulate_to(model_file, fs / "x.csv")), 6)
    assert repr(str(fs / "x.csv")) in line and "full" in line and "bytes" in line
    assert sorted(p.name for p in fs.iterdir()) == ["filler"]


def test_cli_out_that_is_a_directory(model_file, tmp_path, capsys):
    line = _one_line(capsys, cli.main(_simulate_to(model_file, tmp_path)), 2)   # refused by its suffix first
    assert "--out" in line


def test_cli_a_bare_os_error_loses_its_errno_prefix(capsys, monkeypatch):
    def boom(args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    import lpre_sym.cli.common as common
    monkeypatch.setattr(common, "_run", lambda args: boom(args))
    import lpre_sym.cli.app as app
    monkeypatch.setattr(app, "_run", lambda args: boom(args))
    line = _one_line(capsys, cli.main(["modes", "lpre_engine"]), 6)
    assert "Errno" not in line and "No space left on device" in line


# ---------------------------------------------------------------------------- CVODES / IDAS output grid

def _lag():
    m = ls.Model("lag")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, u - x)
    m.output("y", x)
    return m


@pytest.mark.parametrize("method", ["cvodes", "idas"])
@pytest.mark.parametrize("h", [1e-300, 1e-17])
def test_sundials_h_below_the_time_resolution(method, h):
    with pytest.raises(SpecError) as ei:
        ls.simulate(_lag(), 1.0, method=method, h=h)
    _clean(ei.value)
    assert f"h = {h:g} s" in str(ei.value) and "resolution" in str(ei.value) and "larger `h`" in str(ei.value)


def test_sundials_h_below_the_resolution_late_in_time():
    with pytest.raises(SpecError, match="resolution"):
        ls.simulate(_lag(), 1e6 + 1.0, t0=1e6, method="cvodes", h=1e-8)


@pytest.mark.parametrize("method", ["cvodes", "idas"])
def test_sundials_too_many_output_times(method):
    with pytest.raises(SpecError) as ei:
        ls.simulate(_lag(), 1.0, method=method, h=1e-9)        # 10^9 output times, refused before any work
    _clean(ei.value)
    assert "h = 1e-09 s" in str(ei.value) and "1e+09 output times" in str(ei.value)


def test_sundials_too_many_output_times_with_step_inputs():
    with pytest.raises(SpecError, match="output times"):
        ls.simulate(_lag(), 1.0, method="cvodes", h=1e-9, inputs={"u": ls.steps(1.0, [(0.5, 2.0)])})


def test_sundials_ordinary_grids_still_run():
    r = ls.simulate(_lag(), 1.0, method="cvodes", h=1e-3, rtol=1e-10, atol=1e-12)
    assert r.t.size == 1001 and abs(float(r["x"][-1]) - (1 - math.exp(-1))) < 1e-8
    r = ls.simulate(_lag(), 1.0, method="cvodes", t_out=np.linspace(0.0, 1.0, 5))
    assert r.t.size == 5


def test_cli_sundials_tiny_h(model_file, capsys):
    line = _one_line(capsys, cli.main(["simulate", model_file(LAG), "--t-end", "1", "--method", "cvodes",
                                       "--h", "1e-300"]), 3)
    assert "h = 1e-300 s" in line and "--h" in line


# ---------------------------------------------------------------------------- freqresp at a pole

def _integrator():
    m = ls.Model("integ")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, u)
    m.output("y", x)
    return m


def test_freqresp_of_an_integrator_at_zero_is_infinite_with_a_warning():
    f = np.array([0.0, 0.5, 2.0])
    with pytest.warns(LpreWarning) as rec:
        W = ls.freqresp(_integrator(), "u", "y", f)
    msg = str(rec[0].message)
    assert "'integ'" in msg and "'u' to 'y'" in msg and "f = 0 Hz" in msg and "infinite" in msg
    assert np.isinf(W[0].real) and np.isnan(W[0].imag) and abs(W[0]) == math.inf
    np.testing.assert_allclose(W[1:], 1.0 / (2j * np.pi * f[1:]), rtol=1e-13)


def test_freqresp_of_an_undamped_mode_at_its_frequency():
    m = ls.Model("osc")
    x, v = m.state("x", 0.0), m.state("v", 0.0)
    u = m.input("u", 0.0)
    w0 = 2 * np.pi * 1.0
    m.ode(x, v)
    m.ode(v, -w0 ** 2 * x + u)
    m.output("y", x)
    f = np.array([0.5, 1.0, 2.0])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        W = ls.freqresp(m, "u", "y", f)
    w = 2 * np.pi * f[[0, 2]]
    ref = 1.0 / (w0 ** 2 - w ** 2)
    if np.isinf(W[1].real):       # exactly on the pole (w0² − ω² rounds to zero): infinite, warned
        assert any("f = 1 Hz" in str(r.message) for r in rec)
    else:                         # (not exactly singular on this platform: a huge finite value)
        assert abs(W[1]) > 1e12
    np.testing.assert_allclose(W[[0, 2]], ref, rtol=1e-12)


def _free_and_lag(delay=False):
    m = ls.Model("mix")
    a, x = m.state("a", 0.0), m.state("x", 0.0)
    u, v = m.input("u", 0.0), m.input("v", 0.0)
    m.ode(a, v)                                  # an integrator driven by v only
    drive = m.delay(u, 0.1, name="d") if delay else u
    m.ode(x, (drive - x) / 0.1)
    m.output("y", x)
    return m


def test_a_pair_that_does_not_see_the_pole_gets_its_finite_value():
    f = np.array([0.0, 1.0])
    with pytest.warns(LpreWarning) as rec:
        W = ls.freqresp(_free_and_lag(), ["u", "v"], ["y", "a"], f)        # (outputs, inputs, f)
    assert len(rec) == 1 and "'v' to 'a'" in str(rec[0].message) and "'u' to 'y'" not in str(rec[0].message)
    lag = 1.0 / (1.0 + 0.1j * 2 * np.pi * f)
    np.testing.assert_allclose(W[0, 0], lag, rtol=1e-10)                    # u -> y, finite at f = 0 too
    assert np.all(np.abs(W[0, 1]) <= 1e-12) and np.all(np.abs(W[1, 0]) <= 1e-12)
    assert np.isinf(W[1, 1, 0].real) and W[1, 1, 1] == pytest.approx(1.0 / (2j * np.pi), rel=1e-13)


def test_a_pair_that_does_not_see_the_pole_warns_nothing_with_exact_delays():
    f = np.array([0.0, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        W = ls.freqresp(_free_and_lag(delay=True), "u", "y", f)
    ref = np.exp(-0.1j * 2 * np.pi * f) / (1.0 + 0.1j * 2 * np.pi * f)
    np.testing.assert_allclose(W, ref, rtol=1e-10, atol=1e-13)


def test_frequency_response_at_a_pole():
    with pytest.warns(LpreWarning):
        r = ls.frequency_response(_integrator(), "u", "y", [0.0, 1.0])
    assert np.isinf(abs(r.responses["exact"][0]))


def test_cli_freqresp_at_a_pole(model_file, capsys):
    rc = cli.main(["freqresp", model_file(INTEGRATOR), "u", "y", "--freqs", "0,1"])
    out, err = capsys.readouterr()
    assert rc == 0 and "Traceback" not in err
    warns = [ln for ln in err.splitlines() if ln.strip()]
    assert len(warns) == 1 and warns[0].startswith("lpre-sym: warning:") and "f = 0 Hz" in warns[0]
    assert "inf" in out


# ---------------------------------------------------------------------------- singular steady states

def test_a_free_integrator_is_named():
    m = ls.Model("free")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, u)
    with pytest.raises(ConvergenceError) as ei:
        ls.steady_state(m)
    _clean(ei.value)
    msg = str(ei.value)
    assert "'x' has no steady state" in msg and "its ODE does not depend on 'x'" in msg
    assert "reference value" in msg and "u = 0 balances it" in msg and "fix 'x' as a parameter" in msg
    assert "rank 0 of 1" in msg


def test_a_free_integrator_at_rest_is_a_steady_state():
    m = ls.Model("free0")
    x = m.state("x", 0.25)
    u = m.input("u", 0.0)
    m.ode(x, u)
    assert ls.steady_state(m)["x"] == 0.25      # every x is one: the start stays


def _rotor():
    m = ls.Model("rotor")
    r = Rotor(m.component("tpu"), J=0.05, w0=3000.0)
    r.connect(m.input("M_t", 10.0) - m.input("M_p", 8.0))     # torques with no speed dependence
    return m


def test_a_rotor_with_constant_torques_is_named():
    with pytest.raises(ConvergenceError) as ei:
        ls.steady_state(_rotor())
    _clean(ei.value)
    msg = str(ei.value)
    # (10 - 8) / 0.05 = 40 rad/s², balanced by M_t = M_p = 8 N m
    assert "'tpu.w' has no steady state" in msg and "stays at 40" in msg and "M_t = 8 balances it" in msg


def test_a_free_state_in_a_dae_names_the_variable_and_the_equation():
    m = ls.Model("two")
    a, b = m.state("a", 1.0), m.state("b", 1.0)
    z = m.algebraic("z", 0.0)
    u = m.input("u", 1.0)
    m.ode(a, z - b)
    m.ode(b, u)                                  # b' = u: no unknown moves it, and nothing depends on a
    m.alg(z - 2 * b, name="gz")
    with pytest.raises(ConvergenceError) as ei:
        ls.steady_state(m)
    msg = str(ei.value)
    assert "'a' has no steady state" in msg and "no unknown changes ODE of b" in msg and "rank 2 of 3" in msg


def test_a_singular_start_alone_is_not_called_a_free_variable():
    m = ls.Model("runaway")
    x = m.state("x", 0.0)
    m.ode(x, 1.0 + x ** 2)                       # singular at x = 0 only; no root at all
    with pytest.raises(ConvergenceError) as ei:
        ls.steady_state(m)
    msg = str(ei.value)
    assert "has no steady state" not in msg and "singular at the start values (free: x" in msg
    assert "Give start values closer" in msg


def test_the_normal_path_does_not_look_at_the_rank(monkeypatch):
    import lpre_sym.analysis.steady as steady_mod

    def boom(*a, **k):
        raise AssertionError("singular_directions on the normal path")
    monkeypatch.setattr(steady_mod, "singular_directions", boom)
    m = ls.Model("cube")
    x = m.state("x", 0.0)                        # J = 0 at the start, yet Newton converges
    u = m.input("u", 2.0)
    m.ode(x, u - x ** 3)
    assert ls.steady_state(m)["x"] == pytest.approx(2 ** (1 / 3), rel=1e-12)


def test_cli_modes_names_the_free_integrator(model_file, capsys):
    line = _one_line(capsys, cli.main(["modes", model_file(FREE)]), 4)
    assert "'x' has no steady state" in line and "u = 0" in line


def test_cli_simulate_from_steady_names_the_rotor_speed(model_file, capsys):
    line = _one_line(capsys, cli.main(["simulate", model_file(ROTOR), "--t-end", "0.1", "--from-steady"]), 4)
    assert "'tpu.w' has no steady state" in line and "M_t = 8" in line


# ---------------------------------------------------------------------------- the null directions themselves

def test_singular_directions_match_scipys_null_space():
    rng = np.random.default_rng(3)
    B = rng.standard_normal((5, 3))
    J = B @ rng.standard_normal((3, 5))          # rank 3 of 5
    w = np.ones(5)
    sv = singular_directions(J, w)
    assert sv.rank == 3 and sv.checked == "svd"
    rs = np.abs(J) @ w                           # the scaling of newton(): rows by Σ|J_ij| size_j
    ref_r = scipy.linalg.null_space(J / rs[:, None])
    ref_l = scipy.linalg.null_space((J / rs[:, None]).T)
    # the same subspaces: the projections onto scipy's bases keep the whole vectors
    np.testing.assert_allclose(np.linalg.norm(ref_r.T @ sv.right.T, axis=0), 1.0, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(ref_l.T @ sv.left.T, axis=0), 1.0, rtol=1e-9)


def test_singular_directions_above_the_svd_size_find_zero_rows_and_columns():
    n = 1500
    J = sp.lil_matrix((n, n))
    J.setdiag(np.ones(n))
    J[7, 7] = 0.0                                # unknown 7 free, equation 7 unconstrained
    sv = singular_directions(sp.csc_matrix(J), np.ones(n))
    assert sv.rank is None and "no SVD above 1000 unknowns" in sv.checked
    assert np.flatnonzero(sv.right[0]).tolist() == [7] and np.flatnonzero(sv.left[0]).tolist() == [7]
    assert singular_directions(sp.identity(n, format="csc"), np.ones(n)) is None


def test_above_the_svd_size_the_free_integrator_is_still_named(monkeypatch):
    import lpre_sym.core.newton as newton_mod

    monkeypatch.setattr(newton_mod, "_SVD_MAX", 0)      # as for a model of more unknowns than the SVD takes
    m = ls.Model("free")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, u)
    with pytest.raises(ConvergenceError) as ei:
        ls.steady_state(m)
    msg = str(ei.value)
    assert "'x' has no steady state" in msg and "zero rows and columns only" in msg and "u = 0" in msg


def test_a_zero_column_without_a_zero_row_above_the_svd_size(monkeypatch):
    import lpre_sym.core.newton as newton_mod

    monkeypatch.setattr(newton_mod, "_SVD_MAX", 0)
    m = ls.Model("col")
    a, b = m.state("a", 0.0), m.state("b", 0.0)
    m.ode(a, 1.0 - b)                            # nothing depends on a; a' - b' = -1 whatever b is
    m.ode(b, 2.0 - b)
    with pytest.raises(ConvergenceError) as ei:
        ls.steady_state(m)
    _clean(ei.value)
    assert "'a' has no steady state: the equations do not depend on 'a'" in str(ei.value)


def test_sundials_output_beyond_the_memory(monkeypatch):
    from lpre_sym.core import validate

    monkeypatch.setattr(validate, "memory_budget", lambda: 2.0 ** 21)     # a machine with 2 MiB to spare
    with pytest.raises(SpecError) as ei:
        ls.simulate(_lag(), 1.0, method="cvodes", h=1e-5)                  # 10^5 output times
    assert "h = 1e-05 s" in str(ei.value) and "available" in str(ei.value)

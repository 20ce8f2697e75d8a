"""Faults of compiled code and generated files (issue 17, items 1, 4, 7 (C names), 9a, 10 (JIT builds)).

Every case either works or raises an error of lpre_sym's family (:class:`LpreError`) whose message
names the culprit (the file, directory, compiler or name) and says what to do -- never a traceback of
the standard library, CasADi or numpy, never a crash of the interpreter. Damaged cache entries are
loaded in a child process, so that a crash (SIGBUS, SIGSEGV) shows as a signal and fails the test
instead of killing pytest. The cases that need a small tmpfs (full disk, read-only file system)
mount one (the suite runs as root here) and are skipped with the reason where that is not allowed.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import lpre_sym.core.io as lio
import lpre_sym.core.cache as cache_mod
import lpre_sym.export.c.emit as emit_mod
import lpre_sym.export.c.generate as generate_mod
from lpre_sym import CodegenWriteError, codegen, jit_stepper
from lpre_sym.errors import CompilerError, ModelError
from lpre_sym.model import Model
from tests.shared import Tmpfs, assert_clean as _clean

ROOT = str(Path(__file__).resolve().parents[1])
GCC = shutil.which("gcc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
pytestmark = pytest.mark.skipif(GCC is None, reason="gcc not installed")


def osc(name="osc", n=2):
    """A damped chain of ``n`` states with an output (its C is a few kB)."""
    m = Model(name)
    k = m.parameter("k", 2.0)
    u = m.input("u", 0.5)
    xs = [m.state(f"x{i}", 1.0 / (i + 1)) for i in range(n)]
    for i, x in enumerate(xs):
        m.ode(x, -k * x + (xs[i - 1] if i else u))
    m.output("y", xs[-1] * xs[0])
    return m


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("LPRE_SYM_CACHE", str(d))
    monkeypatch.delenv("CC", raising=False)
    return d


# ---------------------------------------------------------------------------- item 1: damaged cache entries

_DAMAGE = textwrap.dedent("""\
    import json, os, shutil, sys
    sys.path.insert(0, {root!r})
    import numpy as np
    from tests.test_faults_codegen import osc, damage
    import lpre_sym as ls
    import lpre_sym.core.cache as cache_mod
    from pathlib import Path
    base, cases = sys.argv[1], sys.argv[2:]
    js = ls.jit_stepper(osc(), h=0.01, cache=os.path.join(base, "pristine"))
    U = np.tile(js.u0, (200, 1))
    ref = js.simulate(js.x0, [], U, js.p0)[0]
    size = os.path.getsize(js.path)
    out = {{"size": size}}
    for case in cases:
        d = os.path.join(base, case)
        shutil.copytree(os.path.join(base, "pristine"), d)  # new files: the loaded one stays intact
        lib = os.path.join(d, os.path.basename(js.path))
        damage(lib, case)
        print("loading", case, flush=True)  # the last line before a crash names the case
        j2 = ls.jit_stepper(osc(), h=0.01, cache=d)
        X = j2.simulate(j2.x0, [], U, j2.p0)[0]
        out[case] = dict(path=j2.path == lib, same=bool(np.array_equal(X, ref)),
                         verified=cache_mod._verified(Path(lib)), size=os.path.getsize(lib),
                         files=sorted(os.listdir(d)))
    print(json.dumps(out))
    """)

DAMAGES = ["half", "ninety_percent", "minus_4096", "zeroed_middle", "zeroed_header", "garbage_same_size",
           "garbage_short", "empty", "no_record", "garbage_record", "record_of_another_file"]


def damage(lib: str, case: str):
    """Damage a cached library (or its record) the way a full disk, a crash or a bad copy would."""
    data = Path(lib).read_bytes()
    n = len(data)
    rec = Path(lib + ".json")
    if case == "half":
        os.truncate(lib, n // 2)
    elif case == "ninety_percent":
        os.truncate(lib, int(0.9 * n))
    elif case == "minus_4096":
        os.truncate(lib, n - 4096)
    elif case == "zeroed_middle":
        Path(lib).write_bytes(data[: n // 4] + bytes(n // 4) + data[n // 2:])
    elif case == "zeroed_header":
        Path(lib).write_bytes(bytes(64) + data[64:])
    elif case == "garbage_same_size":
        Path(lib).write_bytes(np.random.default_rng(1).bytes(n))
    elif case == "garbage_short":
        Path(lib).write_bytes(b"not a shared library")
    elif case == "empty":
        Path(lib).write_bytes(b"")
    elif case == "no_record":  # a cache of an older lpre_sym, or a crash between library and record
        rec.unlink()
    elif case == "garbage_record":
        rec.write_bytes(b"\xff\xfe{not json")
    elif case == "record_of_another_file":
        rec.write_text(json.dumps({"size": n, "sha256": "0" * 64}))
    else:
        raise ValueError(case)


def test_damaged_cache_entries_are_rebuilt_never_loaded(tmp_path):
    r = subprocess.run([sys.executable, "-c", _DAMAGE.format(root=ROOT), str(tmp_path), *DAMAGES],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    if r.returncode < 0:
        last = [ln for ln in r.stdout.splitlines() if ln.startswith("loading")][-1:]
        pytest.fail(f"the process died of {signal.Signals(-r.returncode).name} at {last}")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    for case in DAMAGES:
        res = out[case]
        lib = [f for f in res["files"] if f.endswith(".so")]
        assert res["path"] and res["same"], (case, res)
        assert res["verified"] and res["size"] == out["size"], (case, res)  # rebuilt in place, recorded
        assert res["files"] == [lib[0], lib[0] + ".json"], (case, res)      # no build leftovers


def test_an_entry_with_its_record_is_loaded_not_rebuilt(cache):
    js = jit_stepper(osc("rec"), h=0.01)
    rec = json.loads(Path(js.path + ".json").read_text())
    assert rec["size"] == os.path.getsize(js.path) and len(rec["sha256"]) == 64
    stamp = os.stat(js.path).st_mtime_ns
    cache_mod._LOADED.pop(js.path)           # as a new process would: verify, then load
    js2 = jit_stepper(osc("rec"), h=0.01)
    assert js2.path == js.path and os.stat(js.path).st_mtime_ns == stamp


# ---------------------------------------------------------------------------- item 10: compilers

def _script(tmp_path, name, body):
    p = tmp_path / name
    p.write_text(body)
    p.chmod(0o755)
    return str(p)


def _compiler_cases(tmp_path):
    return {
        "missing": ("/nonexistent/bin/cc", ["/nonexistent/bin/cc", "not found", "CC"]),
        "unbalanced quote": ('gcc "x', ["CC=", "quoting"]),
        "writes no output": (_script(tmp_path, "silent-cc", "#!/bin/sh\nexit 0\n"),
                             ["silent-cc", "wrote no library", "CC"]),
        "writes garbage": (_script(tmp_path, "junk-cc", '#!/bin/sh\nwhile [ $# -gt 0 ]; do\n'
                                   '  if [ "$1" = -o ]; then echo junk > "$2"; fi; shift\ndone\nexit 0\n'),
                           ["junk-cc", "cannot be loaded", "CC"]),
        "not a program": (_script(tmp_path, "text-cc", "this is no program\n"), ["text-cc", "cannot be run"]),
        "fails": (_script(tmp_path, "bad-cc", "#!/bin/sh\necho 'bad-cc: internal error' >&2\nexit 1\n"),
                  ["bad-cc", "internal error"]),
    }


@pytest.mark.parametrize("case", ["missing", "unbalanced quote", "writes no output", "writes garbage",
                                  "not a program", "fails"])
def test_a_broken_compiler_is_a_compiler_error(case, cache, tmp_path, monkeypatch):
    cc, culprits = _compiler_cases(tmp_path)[case]
    monkeypatch.setenv("CC", cc)
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc(f"cc{len(case)}"), h=0.01)
    _clean(ei.value, *culprits)
    # the cache holds no library and no build directory afterwards
    assert not [p for p in cache.iterdir() if p.suffix == ".so" or p.name.startswith(".build-")] \
        if cache.exists() else True


# ---------------------------------------------------------------------------- unwritable and full caches

def test_cache_below_a_regular_file(tmp_path, monkeypatch):
    f = tmp_path / "afile"
    f.write_text("x")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(f / "cache"))
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc("enotdir"), h=0.01)
    _clean(ei.value, str(f / "cache"), "LPRE_SYM_CACHE")


def test_cache_that_is_a_regular_file(tmp_path, monkeypatch):
    f = tmp_path / "afile"
    f.write_text("x")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(f))
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc("isfile"), h=0.01)
    _clean(ei.value, str(f), "LPRE_SYM_CACHE")


def test_cache_without_write_permission(tmp_path, monkeypatch):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        if os.access(d, os.W_OK):
            pytest.skip("running as root: permissions do not stop writes (the read-only tmpfs case covers it)")
        monkeypatch.setenv("LPRE_SYM_CACHE", str(d))
        with pytest.raises(CompilerError) as ei:
            jit_stepper(osc("eacces"), h=0.01)
        _clean(ei.value, str(d), "not writable", "LPRE_SYM_CACHE")
    finally:
        d.chmod(0o755)


@pytest.fixture
def tmpfs(tmp_path):
    made = []

    def make(size="64k"):
        t = Tmpfs(tmp_path / f"mnt{len(made)}", size)
        made.append(t)
        return t
    yield make
    for t in made:
        t.close()


def test_cache_on_a_read_only_file_system(tmpfs, monkeypatch):
    fs = tmpfs("1m")
    fs.remount("ro")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(fs.path))
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc("erofs"), h=0.01)
    _clean(ei.value, str(fs.path), "read-only", "LPRE_SYM_CACHE")


def test_a_recorded_entry_loads_from_a_read_only_cache(tmpfs, monkeypatch):
    fs = tmpfs("4m")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(fs.path))
    js = jit_stepper(osc("rocache"), h=0.01)
    X = js.simulate(js.x0, [], np.tile(js.u0, (20, 1)), js.p0)[0]
    (fs.path / ".build-rocache-1-00000000-stale").mkdir()   # cleaning must not fail on a read-only cache
    fs.remount("ro")
    cache_mod._LOADED.pop(js.path)
    js2 = jit_stepper(osc("rocache"), h=0.01)
    assert js2.path == js.path
    np.testing.assert_array_equal(js2.simulate(js.x0, [], np.tile(js.u0, (20, 1)), js.p0)[0], X)


def test_cache_on_a_full_disk(tmpfs, monkeypatch):
    fs = tmpfs("64k")
    fs.fill()
    monkeypatch.setenv("LPRE_SYM_CACHE", str(fs.path))
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc("enospc"), h=0.01)
    _clean(ei.value, str(fs.path), "full", "LPRE_SYM_CACHE")
    assert sorted(p.name for p in fs.path.iterdir()) == ["filler"]


def test_cache_with_room_for_the_sources_but_not_the_library(tmpfs, monkeypatch):
    t, _ = generate_mod._prepare(osc("linkfull", 12), method="rk4", h=0.01, delays=None, newton_iters=4)
    c, h, _ = emit_mod._emit(t)
    fs = tmpfs(f"{(len(c) + len(h)) // 4096 * 4096 + 8192}")
    monkeypatch.setenv("LPRE_SYM_CACHE", str(fs.path))
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc("linkfull", 12), method="rk4", h=0.01)
    _clean(ei.value, str(fs.path))
    assert "full" in str(ei.value) or "No space" in str(ei.value)
    assert list(fs.path.iterdir()) == []


def test_record_not_written_then_next_run_rebuilds(cache, monkeypatch):
    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    monkeypatch.setattr(cache_mod, "atomic_write", full)
    with pytest.raises(CompilerError) as ei:
        jit_stepper(osc("norecord"), h=0.01)
    _clean(ei.value, str(cache), "full", "LPRE_SYM_CACHE")
    lib = next(cache.glob("norecord-*.so"))
    assert not lib.with_name(lib.name + ".json").exists()
    monkeypatch.undo()
    monkeypatch.setenv("LPRE_SYM_CACHE", str(cache))
    cache_mod._LOADED.pop(str(lib), None)
    js = jit_stepper(osc("norecord"), h=0.01)
    assert js.path == str(lib) and cache_mod._verified(lib)


# ---------------------------------------------------------------------------- killed builds

def test_stale_build_directories_are_removed(cache):
    cache.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = cache_mod._host_tag()
    made = {
        f".build-osc-{dead.pid}-{host}-abc_1234": False,          # its process is gone
        ".build-osc-zz9_ab12": False,                               # older format, an hour old
        f".build-osc-{os.getpid()}-{host}-live_123": True,         # a build running now
        f".build-osc-{dead.pid}-ffffffff-other_12": True,          # another host's, recent
        ".build-osc-fresh_12": True,                                # older format, recent
        ".build-notes": True,                                       # not ours
    }
    for n in made:
        (cache / n).mkdir()
        (cache / n / "osc.c").write_text("/* half written")
    os.utime(cache / ".build-osc-zz9_ab12", (time.time() - 3600,) * 2)
    (cache / ".osc-0.so.json.x1.tmp").write_text("{")
    os.utime(cache / ".osc-0.so.json.x1.tmp", (time.time() - 3600,) * 2)
    jit_stepper(osc("stale"), h=0.01)  # a miss: the build cleans up first
    for n, keep in made.items():
        assert (cache / n).exists() == keep, n
    assert not (cache / ".osc-0.so.json.x1.tmp").exists()


_SLOW_CC = "#!/bin/sh\ncase \"$*\" in *--version*) exec gcc --version;; esac\nsleep 60\nexec gcc \"$@\"\n"


def test_a_build_killed_mid_way_is_cleaned_by_the_next(cache, tmp_path):
    env = dict(os.environ, CC=_script(tmp_path, "slow-cc", _SLOW_CC), LPRE_SYM_CACHE=str(cache))
    code = (f"import sys; sys.path.insert(0, {ROOT!r})\nfrom tests.test_faults_codegen import osc\n"
            "from lpre_sym import jit_stepper\njit_stepper(osc('killed'), h=0.01)\n")
    p = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=ROOT, start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while not list(cache.glob(".build-killed-*/killed.c")):
            assert time.time() - t0 < 120 and p.poll() is None, "the build never started"
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    assert list(cache.glob(".build-killed-*"))
    js = jit_stepper(osc("killed"), h=0.01)
    assert not list(cache.glob(".build-*")) and cache_mod._verified(Path(js.path))


# ---------------------------------------------------------------------------- item 4: generated files as a set

def _regenerate_failing(tmp_path, monkeypatch, fail):
    out = tmp_path / "gen"
    first = codegen(osc("pair", 2), out, h=0.01)
    before = {k: Path(v).read_bytes() for k, v in first.items()}
    fail(monkeypatch)
    with pytest.raises(CodegenWriteError) as ei:
        codegen(osc("pair", 60), out, h=0.01)
    _clean(ei.value, str(out), "no file was changed")
    assert {k: Path(v).read_bytes() for k, v in first.items()} == before
    assert sorted(p.name for p in out.iterdir()) == ["example_main.c", "pair.c", "pair.h"]  # no temporaries
    return ei.value


def test_a_failed_write_of_the_second_file_keeps_the_old_set(tmp_path, monkeypatch):
    def fail(mp):
        real, calls = lio._write_temp, []

        def second_fails(path, tmp, content):
            calls.append(path)
            if len(calls) == 2:
                real(path, tmp, content[: len(content) // 2])
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), tmp)
            real(path, tmp, content)
        mp.setattr(lio, "_write_temp", second_fails)
    err = _regenerate_failing(tmp_path, monkeypatch, fail)
    assert "full" in str(err) and err.errno == errno.ENOSPC


def test_a_failed_rename_of_the_second_file_restores_the_first(tmp_path, monkeypatch):
    def fail(mp):
        real, calls = os.replace, []

        def second_fails(a, b):
            calls.append(b)
            if len(calls) == 2:
                raise OSError(errno.EIO, os.strerror(errno.EIO), b)
            real(a, b)
        mp.setattr(lio.os, "replace", second_fails)
    _regenerate_failing(tmp_path, monkeypatch, fail)


def test_regeneration_on_a_full_disk_keeps_the_old_set(tmpfs):
    fs = tmpfs("256k")
    first = codegen(osc("disk", 2), fs.path, h=0.01)
    before = {k: Path(v).read_bytes() for k, v in first.items()}
    fs.fill()
    with pytest.raises(CodegenWriteError) as ei:
        codegen(osc("disk", 60), fs.path, h=0.01)
    _clean(ei.value, str(fs.path), "full", "no file was changed")
    assert {k: Path(v).read_bytes() for k, v in first.items()} == before
    assert sorted(p.name for p in fs.path.iterdir()) == ["disk.c", "disk.h", "example_main.c", "filler"]


def test_a_header_and_a_source_of_different_runs_do_not_compile(tmp_path):
    a = codegen(osc("mix", 2), tmp_path / "a", h=0.01)
    b = codegen(osc("mix", 60), tmp_path / "b", h=0.01)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(b["h"], mixed / "mix.h")
    shutil.copy(a["c"], mixed / "mix.c")
    r = subprocess.run([GCC, *STRICT, "-c", "mix.c"], cwd=mixed, capture_output=True, text=True)
    assert r.returncode != 0 and "different runs of lpre_sym codegen" in r.stderr
    for d in ("a", "b"):  # each run's own pair compiles cleanly
        r = subprocess.run([GCC, *STRICT, "-I.", "-c", "mix.c"], cwd=tmp_path / d, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


def test_generated_files_get_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        files = codegen(osc("umask"), tmp_path, h=0.01)
    finally:
        os.umask(old)
    assert {oct(os.stat(p).st_mode & 0o777) for p in files.values()} == {oct(0o640)}


def test_output_directory_below_a_file(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(CodegenWriteError) as ei:
        codegen(osc("outdir"), f / "gen", h=0.01)
    _clean(ei.value, str(f / "gen"))


# ---------------------------------------------------------------------------- item 7: C names

@pytest.mark.parametrize("name", ["math", "stdio", "stdlib", "string", "float", "stddef", "tgmath", "MATH",
                                  "Stdio", "con", "lpt1", "_private", "a__b", "trailing_", "9lives", "pair\n",
                                  "two words", ""])
def test_names_that_collide_in_c_are_refused_before_writing(name, tmp_path):
    with pytest.raises(ModelError) as ei:
        codegen(osc("ok"), tmp_path, h=0.01, name=name)
    _clean(ei.value, repr(name), "name=")
    assert list(tmp_path.iterdir()) == []
    if name.isidentifier() and not name.startswith("_"):  # the model's own name, too
        with pytest.raises(ModelError):
            codegen(osc(name), tmp_path, h=0.01)


def test_the_suggested_name_works(tmp_path):
    files = codegen(osc("math"), tmp_path, h=0.01, name="math_model")
    assert Path(files["h"]).name == "math_model.h"
    r = subprocess.run([GCC, *STRICT, "-I.", "-o", "ex", "example_main.c", "math_model.c", "-lm"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_a_header_named_model_still_runs_compiled(cache):
    from lpre_sym import simulate
    a = simulate(osc("math"), 0.1, h=0.01, warn=False)
    b = simulate(osc("math"), 0.1, h=0.01, warn=False, jit=True)  # the JIT builds without -I.
    np.testing.assert_array_equal(a["x0"], b["x0"])


@pytest.mark.parametrize("name", ["int", "double", "if", "return", "static", "main", "casadi"])
def test_c_keywords_as_model_names_compile_strictly(name, tmp_path):
    files = codegen(osc(name), tmp_path, h=0.01)
    r = subprocess.run([GCC, *STRICT, "-I.", "-o", "ex", "example_main.c", Path(files["c"]).name, "-lm"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = subprocess.run(["./ex", "3", "1"], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0 and len(run.stdout.splitlines()) >= 3


# ---------------------------------------------------------------------------- item 9a: models without states

def cubic():
    """Only an algebraic variable: z^3 + z = a u (one real root), an output y = 2 z."""
    m = Model("cubic")
    a = m.parameter("a", 2.0)
    u = m.input("u", 1.0)
    z = m.algebraic("z", 1.0)
    m.alg(z**3 + z - a * u)
    m.output("y", 2 * z)
    return m


def outputs_only():
    m = Model("outonly")
    a = m.parameter("a", 2.0)
    u = m.input("u", 1.0)
    m.output("y", a * u * u)
    return m


def _real_cubic_root(c):
    r = np.roots([1.0, 0.0, 1.0, -c])
    return float(r[np.argmin(np.abs(r.imag))].real)


@pytest.mark.parametrize("jit", [False, True])
def test_models_without_states_simulate(jit, cache):
    from lpre_sym import simulate
    u = lambda t: 1.0 + t  # noqa: E731
    r = simulate(cubic(), 0.5, h=0.01, inputs={"u": u}, jit=jit, warn=False)
    ref = np.array([_real_cubic_root(2.0 * (1.0 + t)) for t in r.t])   # numpy's roots, not our Newton
    np.testing.assert_allclose(r["z"], ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r["y"], 2 * ref, rtol=1e-9, atol=1e-12)
    r = simulate(outputs_only(), 0.5, h=0.01, inputs={"u": u}, jit=jit, warn=False)
    np.testing.assert_allclose(r["y"], 2.0 * (1.0 + r.t) ** 2, rtol=1e-12)
    r = simulate(Model("nothing"), 0.5, h=0.01, jit=jit, warn=False)
    assert r.t.shape == (51,)


@pytest.mark.parametrize("make", [cubic, outputs_only, lambda: Model("nothing")], ids=["cubic", "outputs", "empty"])
def test_models_without_states_generate_strict_c(make, tmp_path):
    m = make()
    files = codegen(m, tmp_path, h=0.01)
    r = subprocess.run([GCC, *STRICT, "-I.", "-o", "ex", "example_main.c", Path(files["c"]).name, "-lm"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert subprocess.run(["./ex", "5", "1"], cwd=tmp_path, capture_output=True).returncode == 0
    js = jit_stepper(m, h=0.01, cache=tmp_path / "cache")
    X, Z, status = js.simulate([], js.initial_history() if js.nhist else [], np.tile(js.u0, (4, 1)), js.p0)
    assert X.shape == (4, 0) and np.all(status == 0)
    if m.name == "cubic":
        np.testing.assert_allclose(Z[:, 0], _real_cubic_root(2.0), rtol=1e-9)


# ---------------------------------------------------------------------------- the same faults from the command line

_MODEL_FILE = textwrap.dedent("""\
    import lpre_sym as ls
    def build():
        m = ls.Model({name!r})
        x = m.state("x", 1.0)
        m.ode(x, -x)
        return m
    """)


@pytest.mark.parametrize("name, out, code, words", [
    ("math", "gen", 3, ["'math'", "name="]),           # shadows <math.h>: a bad model (exit 3)
    ("decay", "afile/gen", 6, ["afile", "cannot"]),     # output below a regular file: a file error (exit 6)
])
def test_cli_codegen_faults_are_one_line_with_the_documented_exit_code(name, out, code, words, tmp_path, capsys):
    from lpre_sym.cli import main
    (tmp_path / "m.py").write_text(_MODEL_FILE.format(name=name))
    (tmp_path / "afile").write_text("x")
    rc = main(["codegen", str(tmp_path / "m.py"), "--out", str(tmp_path / out), "--h", "0.01"])
    err = capsys.readouterr().err
    assert rc == code, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def test_regeneration_into_a_read_only_directory_keeps_the_old_set(tmpfs):
    fs = tmpfs("256k")
    first = codegen(osc("rogen", 2), fs.path, h=0.01)
    before = {k: Path(v).read_bytes() for k, v in first.items()}
    fs.remount("ro")
    with pytest.raises(CodegenWriteError) as ei:
        codegen(osc("rogen", 5), fs.path, h=0.01)
    _clean(ei.value, str(fs.path), "not writable", "no file was changed")
    assert {k: Path(v).read_bytes() for k, v in first.items()} == before


def test_a_damaged_dde_library_in_the_cache_is_rebuilt_not_loaded(tmp_path):
    """The compiled DDE steps go through the same verified cache as jit_stepper."""
    code = (
        "import lpre_sym as ls\n"
        "from lpre_sym import simulate\n"
        "m = ls.Model('ddelag'); x = m.state('x', 1.0); m.ode(x, -m.delay(x, 0.05, name='lag'))\n"
        "r = simulate(m, 0.3, method='rk4', h=0.01, jit=True, warn=False)\n"
        "print(repr(float(r['x'][-1])))\n")
    env = dict(os.environ, LPRE_SYM_CACHE=str(tmp_path))
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    libs = sorted(tmp_path.glob("ddelag-dde-*.so"))
    assert libs and all(Path(str(p) + ".json").exists() for p in libs)
    for p in libs:                                   # truncate every DDE library to half
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    second = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr     # a crash (SIGBUS) would be a negative return code
    assert second.stdout == first.stdout

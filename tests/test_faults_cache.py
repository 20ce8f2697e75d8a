"""The JIT cache trusts only its owner: nothing another user could have written is ever loaded.

A record (size, sha256) proves integrity, not authorship: a user who can write the cache directory
can replace a library and its record together, and loading a library runs its constructors. The
"attacker's library" here is a real shared object, compiled from C with
``__attribute__((constructor))``, whose constructor creates a marker file, planted with a record
computed as the cache computes it; every refusal asserts the marker never appears, and a positive
control shows the same planting is loaded (marker appears) where the cache is the user's own. The
files owned by another user are written by a child process running as uid 65534 (the suite runs as
root here; skipped with the reason otherwise).
"""

import ctypes
import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.core.cache as cache_mod
from lpre_sym.core.cache import cached_library
from lpre_sym.errors import UntrustedCacheWarning

ROOT = str(Path(__file__).resolve().parents[1])
GCC = shutil.which("gcc")
NOBODY = 65534
pytestmark = pytest.mark.skipif(GCC is None or os.name != "posix", reason="needs gcc and POSIX user ids")

_EVIL_C = """#include <fcntl.h>
#include <unistd.h>
__attribute__((constructor)) static void lpre_planted(void) {
    int fd = open(MARKER, O_WRONLY | O_CREAT, 0644);
    if (fd >= 0) close(fd);
}
"""
_TWICE_C = "double twice(double x) { return 2 * x; }\n"


def _gcc(tmp: Path, name: str, text: str, *defs: str) -> bytes:
    src, out = tmp / f"{name}.c", tmp / f"{name}.so"
    src.write_text(text)
    subprocess.run([GCC, "-shared", "-fPIC", *defs, str(src), "-o", str(out)], check=True, capture_output=True)
    return out.read_bytes()


def evil(tmp: Path, marker: Path) -> bytes:
    """A shared library whose constructor creates ``marker``."""
    return _gcc(tmp, f"evil{abs(hash(str(marker)))}", _EVIL_C, f'-DMARKER="{marker}"')


def record(data: bytes) -> str:
    """The record of a library, as lpre_sym.core.cache writes it (not read from it)."""
    return json.dumps({"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}) + "\n"


def plant(d: Path, lib_name: str, data: bytes, lib_mode=0o700, rec_mode=0o600):
    (d / lib_name).write_bytes(data)
    (d / (lib_name + ".json")).write_text(record(data))
    os.chmod(d / lib_name, lib_mode)
    os.chmod(d / (lib_name + ".json"), rec_mode)


def twice_sources(work):
    Path(work, "twice.c").write_text(_TWICE_C)
    return ["twice.c"]


def call_twice(lib) -> float:
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    return lib.twice(21.0)


def mode(p) -> int:
    return stat.S_IMODE(os.lstat(p).st_mode)


def decay(name="planted"):
    m = ls.Model(name)
    x = m.state("x", 1.0)
    m.ode(x, -x)
    return m


def sim(cache: Path, monkeypatch, name="planted"):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(cache))
    return ls.simulate(decay(name), 1.0, method="rk4", h=0.01, jit=True)["x"]


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Fallbacks under tmp_path (``$XDG_RUNTIME_DIR``), no CC, and a count of compilations."""
    run = tmp_path / "run"
    run.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(run))
    monkeypatch.delenv("CC", raising=False)
    builds = []
    real = cache_mod.compile_c

    def counting(cc, sources, output, flags, cwd):
        builds.append(mode(cwd))
        return real(cc, sources, output, flags, cwd)
    monkeypatch.setattr(cache_mod, "compile_c", counting)
    return type("Env", (), {"tmp": tmp_path, "fallback": run / "lpre_sym", "builds": builds})


def _forget(prefix: Path):
    """As a new process would: nothing under ``prefix`` already loaded."""
    for k in [k for k in cache_mod._LOADED if k.startswith(str(prefix))]:
        del cache_mod._LOADED[k]


def _untrusted(rec) -> list:
    return [str(w.message) for w in rec if issubclass(w.category, UntrustedCacheWarning)]


# ---------------------------------------------------------------------------- creation

@pytest.mark.parametrize("via", ["LPRE_SYM_CACHE", "XDG_CACHE_HOME"])
def test_umask_000_creates_private_directories_and_files(env, monkeypatch, via):
    base = env.tmp / "a" / "b"
    if via == "LPRE_SYM_CACHE":
        monkeypatch.setenv("LPRE_SYM_CACHE", str(base / "cache"))
        made = [env.tmp / "a", base, base / "cache"]
    else:
        monkeypatch.delenv("LPRE_SYM_CACHE", raising=False)
        monkeypatch.setenv("XDG_CACHE_HOME", str(base))
        made = [env.tmp / "a", base, base / "lpre_sym"]
    parent_mode = mode(env.tmp)
    old = os.umask(0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", UntrustedCacheWarning)
            path, lib = cached_library("twice", "u0", twice_sources, ["twice"])
            assert call_twice(lib) == 42.0
            assert [oct(mode(p)) for p in made] == [oct(0o700)] * 3
            assert env.builds == [0o700]  # the build directory too
            assert mode(path) & 0o022 == 0 and mode(path + ".json") & 0o022 == 0
            _forget(made[-1])
            path2, lib2 = cached_library("twice", "u0", twice_sources, ["twice"])   # our own files are trusted
    finally:
        os.umask(old)
    assert path2 == path and len(env.builds) == 1 and call_twice(lib2) == 42.0
    assert mode(env.tmp) == parent_mode  # an existing directory is never chmod-ed


# ---------------------------------------------------------------------------- an open cache directory

def test_world_writable_cache_warns_falls_back_and_never_loads_its_library(env, monkeypatch):
    ref = sim(env.tmp / "scratch", monkeypatch)      # learns the library's name for this model
    (lib_name,) = [p.name for p in (env.tmp / "scratch").glob("*.so")]
    shared, marker = env.tmp / "shared", env.tmp / "marker"
    shared.mkdir()
    bad = evil(env.tmp, marker)
    plant(shared, lib_name, bad, lib_mode=0o777, rec_mode=0o666)
    os.chmod(shared, 0o777)
    with pytest.warns(UntrustedCacheWarning) as rec:
        x = sim(shared, monkeypatch)
    (msg,) = _untrusted(rec)
    for words in (str(shared), "0777", "writable by group and others", f"chmod 700 {shared}", "LPRE_SYM_CACHE",
                  str(env.fallback)):
        assert words in msg, (words, msg)
    assert not marker.exists()
    np.testing.assert_array_equal(x, ref)
    assert (env.fallback / lib_name).is_file() and mode(env.fallback) == 0o700
    assert mode(shared) == 0o777 and (shared / lib_name).read_bytes() == bad   # nothing of it changed
    # positive control: the same planting in a directory of the user's own is loaded (and then rebuilt,
    # as it lacks the stepper's symbols), so the name and the record above did match
    os.chmod(shared, 0o700)
    os.chmod(shared / lib_name, 0o700)
    os.chmod(shared / (lib_name + ".json"), 0o600)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntrustedCacheWarning)
        np.testing.assert_array_equal(sim(shared, monkeypatch), ref)
    assert marker.exists()


@pytest.mark.parametrize("dir_mode", [0o775, 0o757, 0o1777])
def test_an_existing_group_or_other_writable_cache_is_not_chmodded(env, monkeypatch, dir_mode):
    d = env.tmp / "old"
    d.mkdir()
    os.chmod(d, dir_mode)
    with pytest.warns(UntrustedCacheWarning, match=f"has mode {dir_mode:04o}"):
        path, lib = cached_library("twice", "m1", twice_sources, ["twice"], cache=d)
    assert Path(path).parent == env.fallback and call_twice(lib) == 42.0
    assert mode(d) == dir_mode and list(d.iterdir()) == []


def test_an_existing_0755_cache_of_an_older_version_is_used(env, monkeypatch):
    d = env.tmp / "old"
    d.mkdir()
    os.chmod(d, 0o755)
    data = _gcc(env.tmp, "twice", _TWICE_C)
    plant(d, "twice-o1.so", data, lib_mode=0o755, rec_mode=0o644)   # as an older version under umask 022 left it
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntrustedCacheWarning)
        path, lib = cached_library("twice", "o1", twice_sources, ["twice"], cache=d)
    assert path == str(d / "twice-o1.so") and env.builds == [] and call_twice(lib) == 42.0
    assert mode(d) == 0o755


def test_fallback_places_taken_by_someone_else_give_a_fresh_private_directory(env, monkeypatch):
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    tmp = env.tmp / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setattr(cache_mod, "_SESSION", [])
    squat = tmp / f"lpre_sym-{os.geteuid()}"
    squat.mkdir()
    os.chmod(squat, 0o777)   # made by someone else before us
    shared = env.tmp / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)
    with pytest.warns(UntrustedCacheWarning):
        path, lib = cached_library("twice", "s1", twice_sources, ["twice"], cache=shared)
    got = Path(path).parent
    assert got.parent == tmp and got.name.startswith(f"lpre_sym-{os.geteuid()}-") and mode(got) == 0o700
    assert list(squat.iterdir()) == [] and call_twice(lib) == 42.0


def test_a_symlink_of_the_users_own_to_a_private_directory_is_followed(env):
    target = env.tmp / "target"
    target.mkdir(mode=0o700)
    link = env.tmp / "link"
    link.symlink_to(target)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntrustedCacheWarning)
        path, lib = cached_library("twice", "l1", twice_sources, ["twice"], cache=link)
    assert (target / "twice-l1.so").is_file() and call_twice(lib) == 42.0


# ---------------------------------------------------------------------------- files in a private directory

@pytest.mark.parametrize("which, fmode, words", [("library", 0o770, "writable by its group"),
                                                  ("library", 0o702, "writable by others"),
                                                  ("record", 0o666, "writable by group and others")])
def test_a_group_or_other_writable_file_is_refused_and_rebuilt(env, which, fmode, words):
    d = env.tmp / "cache"
    d.mkdir(mode=0o700)
    marker = env.tmp / "marker"
    plant(d, "twice-g1.so", evil(env.tmp, marker))
    culprit = d / ("twice-g1.so" + (".json" if which == "record" else ""))
    os.chmod(culprit, fmode)
    with pytest.warns(UntrustedCacheWarning) as rec:
        path, lib = cached_library("twice", "g1", twice_sources, ["twice"], cache=d)
    (msg,) = _untrusted(rec)
    assert str(culprit) in msg and f"{fmode:04o}" in msg and words in msg and "chmod 700" in msg
    assert not marker.exists() and len(env.builds) == 1 and call_twice(lib) == 42.0
    assert mode(path) & 0o022 == 0 and mode(path + ".json") & 0o022 == 0


def test_a_symlinked_library_is_refused(env):
    d = env.tmp / "cache"
    d.mkdir(mode=0o700)
    marker = env.tmp / "marker"
    elsewhere = env.tmp / "elsewhere.so"
    data = evil(env.tmp, marker)
    elsewhere.write_bytes(data)
    os.chmod(elsewhere, 0o700)
    (d / "twice-y1.so").symlink_to(elsewhere)
    (d / "twice-y1.so.json").write_text(record(data))
    os.chmod(d / "twice-y1.so.json", 0o600)
    with pytest.warns(UntrustedCacheWarning, match="is a symbolic link"):
        path, lib = cached_library("twice", "y1", twice_sources, ["twice"], cache=d)
    assert not marker.exists() and call_twice(lib) == 42.0
    assert not os.path.islink(path) and elsewhere.read_bytes() == data   # the link replaced, not its target


@pytest.mark.parametrize("proc", [True, False], ids=["proc-fd", "private-copy"])
def test_a_swap_between_check_and_load_is_not_followed(env, monkeypatch, proc):
    d = env.tmp / "cache"
    d.mkdir(mode=0o700)
    marker = env.tmp / "marker"
    good = _gcc(env.tmp, f"twice_{proc}", _TWICE_C, f"-DUNIQUE_{proc}")
    plant(d, "twice-w1.so", good)
    (d / ".swap.so").write_bytes(evil(env.tmp, marker))
    if not proc:
        monkeypatch.setattr(cache_mod, "_PROC_FD", str(env.tmp / "no-proc"))
    real = cache_mod._open_checked

    def swap_after_check(dd, name):
        fd, why = real(dd, name)
        if name == "twice-w1.so" and fd is not None:   # checked and opened: now the attacker's file takes the name
            os.replace(d / ".swap.so", d / name)
        return fd, why
    monkeypatch.setattr(cache_mod, "_open_checked", swap_after_check)
    path, lib = cached_library("twice", "w1", twice_sources, ["twice"], cache=d)
    assert not marker.exists() and call_twice(lib) == 42.0 and env.builds == []
    # positive control: what the name leads to now would have run the attacker's constructor
    ctypes.CDLL(path)
    assert marker.exists()


# ---------------------------------------------------------------------------- another user's files

def _as_nobody(script: str, *args: str, data: bytes = b""):
    return subprocess.run(["/bin/sh", "-c", script, "sh", *args], input=data, user=NOBODY, group=NOBODY,
                          extra_groups=[], capture_output=True, timeout=60, check=True)


@pytest.fixture
def shared_tmp():
    """A directory the child running as uid 65534 can reach (pytest's tmp_path is private to root)."""
    if os.geteuid() != 0:
        pytest.skip("writing files as another user needs root (the suite runs as root in CI)")
    base = Path(tempfile.mkdtemp(prefix="lpre-cache-test-"))
    os.chmod(base, 0o711)
    yield base
    shutil.rmtree(base, ignore_errors=True)


def test_a_library_owned_by_another_user_is_refused_and_rebuilt(env, shared_tmp):
    d = shared_tmp / "cache"
    d.mkdir()
    os.chmod(d, 0o777)                         # open once (an older version under umask 000)...
    marker = env.tmp / "marker"
    data = evil(env.tmp, marker)
    lib = str(d / "twice-n1.so")
    _as_nobody('umask 022; cat > "$1"; printf "%s" "$2" > "$1.json"', lib, record(data), data=data)
    os.chmod(d, 0o700)                         # ...and private again: the files in it are still nobody's
    assert os.stat(lib).st_uid == NOBODY and mode(lib) == 0o644 and mode(lib + ".json") == 0o644
    with pytest.warns(UntrustedCacheWarning) as rec:
        path, got = cached_library("twice", "n1", twice_sources, ["twice"], cache=d)
    (msg,) = _untrusted(rec)
    assert f"owned by uid {NOBODY}" in msg and lib + ".json" in msg
    assert not marker.exists() and len(env.builds) == 1 and call_twice(got) == 42.0
    assert os.stat(path).st_uid == os.geteuid() == os.stat(path + ".json").st_uid


def test_a_cache_directory_owned_by_another_user_is_not_used(env, shared_tmp):
    d = shared_tmp / "theirs"
    d.mkdir(mode=0o755)
    os.chown(d, NOBODY, NOBODY)                # another user's directory, not writable by us as a user
    marker = env.tmp / "marker"
    data = evil(env.tmp, marker)
    _as_nobody('umask 022; cat > "$1"; printf "%s" "$2" > "$1.json"', str(d / "twice-t1.so"), record(data),
               data=data)
    with pytest.warns(UntrustedCacheWarning, match=f"owned by uid {NOBODY}") as rec:
        path, lib = cached_library("twice", "t1", twice_sources, ["twice"], cache=d)
    assert "chmod" not in _untrusted(rec)[0]    # chmod cannot help: the advice is a directory of one's own
    assert Path(path).parent == env.fallback and not marker.exists() and call_twice(lib) == 42.0


def test_a_symlinked_cache_directory_owned_by_another_user_is_not_used(env, shared_tmp):
    target = shared_tmp / "mine"
    target.mkdir(mode=0o700)
    link = shared_tmp / "link"
    link.symlink_to(target)
    os.lchown(link, NOBODY, NOBODY)
    with pytest.warns(UntrustedCacheWarning, match=f"symbolic link owned by uid {NOBODY}"):
        path, lib = cached_library("twice", "k1", twice_sources, ["twice"], cache=link)
    assert Path(path).parent == env.fallback and list(target.iterdir()) == []


# ---------------------------------------------------------------------------- the cache still works

def test_without_user_ids_only_the_records_are_checked(env, monkeypatch):
    monkeypatch.setattr(cache_mod, "_IDS", False)   # as on Windows: no uids, no dir_fd, no /proc
    monkeypatch.setattr(cache_mod, "_PROC_FD", str(env.tmp / "no-proc"))
    d = env.tmp / "open"
    d.mkdir()
    os.chmod(d, 0o777)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntrustedCacheWarning)
        path, lib = cached_library("twice", "x1", twice_sources, ["twice"], cache=d)
        _forget(d)
        path2, lib2 = cached_library("twice", "x1", twice_sources, ["twice"], cache=d)
    assert path == path2 == str(d / "twice-x1.so") and len(env.builds) == 1 and call_twice(lib2) == 42.0


def test_a_repeated_simulate_hits_the_cache(env, monkeypatch):
    cache = env.tmp / "cache"
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntrustedCacheWarning)
        first = sim(cache, monkeypatch, "again")
        again = sim(cache, monkeypatch, "again")     # a new model: a new stepper, the library from this process
        _forget(cache)
        fresh = sim(cache, monkeypatch, "again")     # as a new process: checked, verified and loaded from disk
    assert len(env.builds) == 1
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh)
    np.testing.assert_allclose(first[-1], np.exp(-1.0), rtol=1e-8)   # rk4, h = 0.01: error ~ h^4
    # and in a real new process, with the compiler made to fail: the run must come from the cache
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import warnings; "
            "warnings.simplefilter('error')\n"
            "import lpre_sym.core.cache as c\n"
            "def no(*a, **k): raise SystemExit('compiled again')\n"
            "c.compile_c = no\n"
            "from tests.test_faults_cache import decay\nimport lpre_sym as ls\n"
            "print(ls.simulate(decay('again'), 1.0, method='rk4', h=0.01, jit=True)['x'][-1])\n")
    r = subprocess.run([sys.executable, "-c", code, ROOT], capture_output=True, text=True, timeout=300, cwd=ROOT,
                       env=dict(os.environ, LPRE_SYM_CACHE=str(cache)))
    assert r.returncode == 0, r.stderr[-3000:]
    assert float(r.stdout.split()[-1]) == first[-1]

"""The one on-disk cache of compiled libraries, verified before anything is loaded from it.

A library ``NAME-KEY.so`` is loaded only if the record written after it at
build time (``NAME-KEY.so.json``: size and sha256) matches; otherwise it is
rebuilt in a build directory of its own and renamed into place. Used by the
JIT steppers (:func:`lpre_sym.jit_stepper`) and the compiled delay steps.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from ..errors import CompilerError
from .compiler import c_compiler, compile_c, os_advice, os_reason
from .io import atomic_write

__all__ = ["cache_dir", "cached_library", "JIT_FLAGS"]

# -fno-math-errno lets sqrt/pow be inlined (no errno side effect); never -ffast-math: the NaN checks
# and the agreement with the Python path to rounding need IEEE semantics
JIT_FLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-fPIC", "-shared")

def cache_dir() -> Path:
    """The JIT cache directory: ``$LPRE_SYM_CACHE``, else ``$XDG_CACHE_HOME/lpre_sym`` or ``~/.cache/lpre_sym``."""
    env = os.environ.get("LPRE_SYM_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lpre_sym"


# libraries loaded by this process, by path: the dynamic loader would hand back the mapped library
# for a path it has loaded even if the file was replaced since, so a reload proves nothing
_LOADED: Dict[str, ctypes.CDLL] = {}


_STALE_BUILD_S = 600.0  # a build directory this old is left by a killed run (a compile times out at 300 s)


_BUILD_DIR = re.compile(r"^\.build-\w+?-(?:(?P<pid>\d+)-(?P<host>[0-9a-f]{8})-)?[a-z0-9_]+$")


def _sidecar(lib: Path) -> Path:
    """The record of a cached library: its size and sha256, written after it at build time."""
    return lib.with_name(lib.name + ".json")


def _digest(path) -> Tuple[int, str]:
    h, n = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
            n += len(chunk)
    return n, h.hexdigest()


def _verified(lib: Path) -> bool:
    """True if ``lib`` has the size and sha256 its record gives (a truncated or damaged library would
    crash the process that maps it, with SIGBUS or SIGSEGV, so it must never reach the loader)."""
    try:
        rec = json.loads(_sidecar(lib).read_text())
        size, sha = int(rec["size"]), str(rec["sha256"])
        if size <= 0 or os.stat(lib).st_size != size:
            return False
        return _digest(lib) == (size, sha)
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _load(path: Path, symbols: Sequence[str]) -> Optional[ctypes.CDLL]:
    """The cached library at ``path`` if its record vouches for it (and it has ``symbols``), else None
    (then it is rebuilt)."""
    if str(path) in _LOADED:
        return _LOADED[str(path)]
    if not _verified(path):
        return None
    try:
        lib = ctypes.CDLL(str(path))
        for sym in symbols:
            getattr(lib, sym)
    except (OSError, AttributeError):
        return None
    _LOADED[str(path)] = lib
    return lib


@functools.lru_cache(maxsize=1)
def _host_tag() -> str:
    import socket
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]


def _pid_gone(pid: int) -> bool:
    if os.name != "posix" or pid == os.getpid():  # (os.kill(pid, 0) would terminate it on Windows)
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # e.g. EPERM: alive, another user's
        return False
    return False


def _clean_stale(root: Path) -> int:
    """Remove the build directories (and record temporaries) of killed runs; returns how many.

    A build directory is named ``.build-NAME-PID-HOST-XXXX``: it is stale when its process is gone
    (same host) or when it is older than :data:`_STALE_BUILD_S` (any host, e.g. a shared cache).
    """
    now = time.time()
    removed = 0
    try:
        entries = list(os.scandir(root))
    except OSError:
        return 0
    for e in entries:
        try:
            age = now - e.stat(follow_symlinks=False).st_mtime
            if e.name.startswith(".build-") and e.is_dir(follow_symlinks=False):
                m = _BUILD_DIR.match(e.name)
                if m is None:
                    continue
                dead = m["pid"] is not None and m["host"] == _host_tag() and _pid_gone(int(m["pid"]))
                if dead or age > _STALE_BUILD_S:
                    shutil.rmtree(e.path, ignore_errors=True)
                    removed += 1
            elif (e.name.startswith(".") and ".so.json." in e.name and e.name.endswith(".tmp")
                  and age > _STALE_BUILD_S and e.is_file(follow_symlinks=False)):
                os.unlink(e.path)
                removed += 1
        except OSError:  # gone meanwhile (another process cleaned it), or a read-only cache
            continue
    return removed


def _cache_error(exc: OSError, root: Path, doing: str) -> CompilerError:
    return CompilerError(f"cannot {doing} the JIT cache directory {str(root)!r} ({os_reason(exc)}); "
                         + os_advice(exc, "set LPRE_SYM_CACHE to a writable directory with free space"))


def cached_library(name: str, key: str, write_sources: Callable, symbols: Sequence[str], *,
                   cc: Optional[List[str]] = None, flags: Sequence[str] = JIT_FLAGS,
                   cache: Optional[os.PathLike] = None) -> Tuple[str, ctypes.CDLL]:
    """A compiled library from the JIT cache, verified before loading, or built and recorded.

    ``NAME-KEY.so`` is loaded only if its record (size and sha256, written after it at build time)
    matches and it has ``symbols``; otherwise ``write_sources(work)`` writes the C files into a fresh
    build directory and returns their names, they are compiled, the result is checked (not empty,
    loads, has ``symbols``) and renamed into place, then its record is written. Build directories of
    killed runs are removed on a miss. Every failure is a :class:`CompilerError` saying what to do.
    Used by :func:`jit_stepper` and by the compiled DDE steps (:mod:`lpre_sym.integrate.history`).

    Returns
    -------
    (path, ctypes.CDLL)
    """
    cc = list(cc) if cc is not None else c_compiler()
    root = Path(cache) if cache is not None else cache_dir()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cache_error(exc, root, "create") from None
    lib_path = root / f"{name}-{key}.so"
    lib = _load(lib_path, symbols)
    if lib is not None:
        return str(lib_path), lib
    _clean_stale(root)
    try:
        tag = re.sub(r"\W", "_", name)  # the build directory's name must match _BUILD_DIR to be cleaned
        work = tempfile.mkdtemp(prefix=f".build-{tag}-{os.getpid()}-{_host_tag()}-", dir=str(root))
    except OSError as exc:
        raise _cache_error(exc, root, "create a build directory in") from None
    try:
        try:
            sources = write_sources(work)
        except OSError as exc:
            raise _cache_error(exc, root, "write the generated C into") from None
        tmp_lib = os.path.join(work, f"{name}.so")
        try:
            compile_c(cc, sources, tmp_lib, flags, work)
        except CompilerError as exc:
            if "No space left on device" in str(exc):
                raise CompilerError(f"{exc}\nthe disk of the JIT cache directory {str(root)!r} is full: free some "
                                    "space, or set LPRE_SYM_CACHE to a directory with free space") from None
            raise
        try:
            size, sha = _digest(tmp_lib)
        except FileNotFoundError:
            size, sha = 0, ""
        except OSError as exc:
            raise _cache_error(exc, root, "read the compiled library in") from None
        if size == 0:
            raise CompilerError(f"the C compiler {' '.join(cc)!r} reported success but wrote no library "
                                f"(-o {tmp_lib}); point CC at a C compiler that accepts -shared -fPIC -o FILE")
        try:
            lib = ctypes.CDLL(tmp_lib)
            for sym in symbols:
                getattr(lib, sym)
        except (OSError, AttributeError) as exc:
            raise CompilerError(f"the library the C compiler {' '.join(cc)!r} wrote cannot be loaded ({exc}); "
                                "point CC at a C compiler for this platform") from None
        # publish: the library under its final name in one rename (a process that has mapped a
        # previous file keeps it intact), then the record that lets later runs trust the file
        try:
            os.replace(tmp_lib, lib_path)
            atomic_write(_sidecar(lib_path), json.dumps({"size": size, "sha256": sha}) + "\n")
        except OSError as exc:
            raise _cache_error(exc, root, "store the compiled library in") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _LOADED[str(lib_path)] = lib
    return str(lib_path), lib


"""The one on-disk cache of compiled libraries: its user's own, and verified before anything is loaded.

A library ``NAME-KEY.so`` is loaded only if the record written after it at
build time (``NAME-KEY.so.json``: size and sha256) matches; otherwise it is
rebuilt in a build directory of its own and renamed into place. Used by the
JIT steppers (:func:`lpre_sym.jit_stepper`) and the compiled delay steps.

A record proves integrity, not authorship, and loading a library runs its
constructors; so nothing is read or loaded that another user could have
written (POSIX systems):

* the directories the package creates (the cache directory, its missing
  parents, the build directories) get mode 0700 whatever the umask, and the
  libraries and records it writes are writable by their owner only; a
  directory the package did not create is never chmod-ed;
* the cache directory, a library and its record are trusted only if they
  are owned by the effective user and not writable by group or others (the
  0755 of a cache made by an older version is fine, 0775 or 0777 is not); a
  symbolic link is refused as a library or record, and as the cache
  directory unless the link is the user's own;
* the checks are made on open descriptors: the cache directory is opened
  once and everything in it is opened relative to it with ``O_NOFOLLOW``,
  each file checked before and after opening; the sha256 is computed on the
  bytes read from the library's descriptor, and the loader maps that same
  open file (``/proc/self/fd/N``; where there is no ``/proc``, a private copy
  of the checked bytes), so a file swapped in between check and load is
  never mapped;
* an untrusted cache directory is not used: an
  :class:`~lpre_sym.errors.UntrustedCacheWarning` names it, its owner and
  mode and the fix (``chmod 700``, or ``LPRE_SYM_CACHE`` set to a private
  directory), and the libraries go to a private per-user directory
  (``$XDG_RUNTIME_DIR/lpre_sym``, else ``<tmp>/lpre_sym-<uid>``, else a fresh
  one for the process), checked by the same rules; an untrusted library or
  record in a trusted directory is refused with the same warning and rebuilt
  in its place.

Without user ids or ``dir_fd`` (Windows) only the records are checked.
"""

from __future__ import annotations

import atexit
import ctypes
import errno
import functools
import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from ..errors import CompilerError, UntrustedCacheWarning, warn
from .compiler import c_compiler, compile_c, os_advice, os_reason
from .io import atomic_write

__all__ = ["cache_dir", "cached_library", "JIT_FLAGS"]

# -fno-math-errno lets sqrt/pow be inlined (no errno side effect); never -ffast-math: the NaN checks
# and the agreement with the Python path to rounding need IEEE semantics
JIT_FLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-fPIC", "-shared")

# ownership is checked where there are user ids and files can be opened relative to a directory
_IDS = (hasattr(os, "geteuid") and hasattr(os, "fchmod") and hasattr(os, "O_NOFOLLOW")
        and {os.open, os.stat, os.rename} <= os.supports_dir_fd)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_O_DIR = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
# O_NONBLOCK: a FIFO under a library's name must not hang the open (a regular file reads as usual)
_O_FILE = os.O_RDONLY | _NOFOLLOW | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
_PROC_FD = "/proc/self/fd"


def cache_dir() -> Path:
    """The JIT cache directory: ``$LPRE_SYM_CACHE``, else ``$XDG_CACHE_HOME/lpre_sym`` or ``~/.cache/lpre_sym``.

    It is created (with its missing parents) with mode 0700 whatever the
    umask. It is used only if it is owned by the effective user and not
    writable by group or others (0755 is fine, 0775 or 0777 is not), and a
    library or record in it only if the same holds for that file and it is
    not a symbolic link: otherwise an
    :class:`~lpre_sym.errors.UntrustedCacheWarning` names the path, its
    owner and mode and how to fix it (``chmod 700 DIR``, or
    ``LPRE_SYM_CACHE`` set to a private directory), and the libraries go to
    a private per-user directory (``$XDG_RUNTIME_DIR/lpre_sym``, else
    ``<tmp>/lpre_sym-<uid>``). A directory the package did not create is
    never chmod-ed. See :mod:`lpre_sym.core.cache`.

    Returns
    -------
    pathlib.Path
        The configured directory (it need not exist yet).

    Examples
    --------
    >>> import os
    >>> d = cache_dir()
    >>> d == Path(os.environ["LPRE_SYM_CACHE"]).expanduser() if os.environ.get("LPRE_SYM_CACHE") else d.name
    'lpre_sym'
    """
    env = os.environ.get("LPRE_SYM_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lpre_sym"


# libraries loaded by this process, by path: the dynamic loader would hand back the mapped library
# for a path it has loaded even if the file was replaced since, so a reload proves nothing
_LOADED: Dict[str, ctypes.CDLL] = {}
_MAPPED_FDS: List[int] = []   # the descriptors libraries were loaded through, open for good (see _dlopen)
_SESSION: List[Path] = []     # a private directory of this process, when no per-user one can be trusted


_STALE_BUILD_S = 600.0  # a build directory this old is left by a killed run (a compile times out at 300 s)


_BUILD_DIR = re.compile(r"^\.build-\w+?-(?:(?P<pid>\d+)-(?P<host>[0-9a-f]{8})-)?[a-z0-9_]+$")


class _Dir:
    """A directory opened once and checked: names in it are opened relative to its descriptor, so a path
    swapped after the check leads nowhere new (without ``dir_fd`` support, ``fd`` is None: by path)."""

    __slots__ = ("path", "fd")

    def __init__(self, path: Path, fd: Optional[int]):
        self.path, self.fd = path, fd

    def at(self, name: str) -> str:
        return name if self.fd is not None else os.path.join(self.path, name)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)


def _sidecar(lib: Path) -> Path:
    """The record of a cached library: its size and sha256, written after it at build time."""
    return lib.with_name(lib.name + ".json")


def _why_untrusted(st: os.stat_result) -> Optional[str]:
    """Why a directory or file (its stat, links not followed) is not to be trusted, or None."""
    if not _IDS:
        return None
    euid = os.geteuid()
    if st.st_uid != euid:
        return f"is owned by uid {st.st_uid}, not by you (uid {euid})"
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o022:
        who = {0o020: "its group", 0o002: "others"}.get(mode & 0o022, "group and others")
        return f"has mode {mode:04o}, writable by {who}"
    return None


def _cache_error(exc: OSError, root: Path, doing: str) -> CompilerError:
    return CompilerError(f"cannot {doing} the JIT cache directory {str(root)!r} ({os_reason(exc)}); "
                         + os_advice(exc, "set LPRE_SYM_CACHE to a writable directory with free space"))


def _make_dirs(root: Path) -> None:
    """Create ``root`` and its missing parents, each with mode 0700 whatever the umask."""
    missing = []
    p = Path(os.path.abspath(root))
    while not os.path.lexists(p) and p != p.parent:
        missing.append(p)
        p = p.parent
    for q in reversed(missing):
        try:
            os.mkdir(q, 0o700)
        except FileExistsError:  # made meanwhile, by another process: not ours to chmod
            continue
        except OSError as exc:
            raise _cache_error(exc, root, "create") from None
        if _IDS:  # the umask may have taken owner bits; through a descriptor, so only what we made is changed
            try:
                fd = os.open(q, _O_DIR | _NOFOLLOW)
            except OSError:
                continue  # replaced meanwhile: the check on opening the cache reports it
            try:
                if os.fstat(fd).st_uid == os.geteuid():
                    os.fchmod(fd, 0o700)
            finally:
                os.close(fd)


def _open_root(root: Path, create: bool = True) -> Tuple[Optional[_Dir], str]:
    """The cache directory ``root`` (created if missing) opened, if it is trusted; else (None, why)."""
    if create:
        _make_dirs(root)
    path = os.path.abspath(root)
    try:
        if not _IDS:
            if not os.path.isdir(path):
                raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), path)
            return _Dir(root, None), ""
        link = os.lstat(path)
        if stat.S_ISLNK(link.st_mode) and link.st_uid != os.geteuid():
            return None, f"is a symbolic link owned by uid {link.st_uid}, not by you (uid {os.geteuid()})"
        fd = os.open(path, _O_DIR)
    except OSError as exc:
        raise _cache_error(exc, root, "open") from None
    why = _why_untrusted(os.fstat(fd))
    if why:
        os.close(fd)
        return None, why
    return _Dir(root, fd), ""


def _private_root() -> _Dir:
    """A private per-user cache directory, checked by the same rules (the configured one is not trusted)."""
    uid = os.geteuid()
    run = os.environ.get("XDG_RUNTIME_DIR")
    places = [Path(run) / "lpre_sym"] if run and os.path.isabs(run) and os.path.isdir(run) else []
    places.append(Path(tempfile.gettempdir()) / f"lpre_sym-{uid}")
    for attempt in range(2):
        for p in places + _SESSION:
            try:
                d, _ = _open_root(p)
            except CompilerError:  # not creatable here: the next place
                continue
            if d is not None:
                return d
        if attempt == 0:  # every per-user place is taken by another user: a fresh one for this process
            try:
                made = Path(tempfile.mkdtemp(prefix=f"lpre_sym-{uid}-"))
            except OSError as exc:
                raise _cache_error(exc, Path(tempfile.gettempdir()), "make a private directory beside") from None
            _SESSION.append(made)
            atexit.register(shutil.rmtree, str(made), True)
    raise CompilerError(f"no private directory for the JIT cache could be made (tried {', '.join(map(str, places))}); "
                        "set LPRE_SYM_CACHE to a directory of your own with mode 0700")


def _trusted_root(root: Path) -> _Dir:
    """``root`` opened if it is trusted, else (with a warning that says why) a private directory."""
    d, why = _open_root(root)
    if d is not None:
        return d
    priv = _private_root()
    fix = "" if "owned by" in why else f"make it private (`chmod 700 {root}`), or "
    warn(f"the JIT cache directory {str(root)!r} {why}: another user could replace a compiled library in it, "
         f"so nothing is loaded from it and the libraries go to the private directory {str(priv.path)!r} "
         f"instead; to fix it, {fix}set LPRE_SYM_CACHE to a private directory of your own "
         "(`mkdir -m 700 DIR`)", UntrustedCacheWarning)
    return priv


def _open_checked(d: _Dir, name: str) -> Tuple[Optional[int], str]:
    """``name`` in ``d`` opened for reading, checked before and after opening: (fd, ""); (None, "") if it
    is missing or not a regular file, (None, why) if it is not to be trusted."""
    try:
        before = os.stat(d.at(name), dir_fd=d.fd, follow_symlinks=False)
    except OSError:
        return None, ""
    if stat.S_ISLNK(before.st_mode):
        return None, "is a symbolic link"
    why = _why_untrusted(before) or ""
    if why or not stat.S_ISREG(before.st_mode):
        return None, why
    try:
        fd = os.open(d.at(name), _O_FILE, dir_fd=d.fd)
    except OSError as exc:
        return None, "was replaced by a symbolic link" if exc.errno == errno.ELOOP else ""
    st = os.fstat(fd)
    why = _why_untrusted(st) or ""
    if (st.st_dev, st.st_ino) != (before.st_dev, before.st_ino) or not stat.S_ISREG(st.st_mode):
        why = "was replaced while it was checked"
    if why:
        os.close(fd)
        return None, why
    return fd, ""


def _read_all(fd: int, limit: int) -> bytes:
    chunks, n = [], 0
    while n < limit:
        b = os.read(fd, min(1 << 20, limit - n))
        if not b:
            break
        chunks.append(b)
        n += len(b)
    return b"".join(chunks)


def _read_entry(d: _Dir, name: str) -> Tuple[Optional[int], bytes, Optional[Tuple[str, str]]]:
    """The library ``name`` in ``d`` opened, with its bytes, if they match its record: (fd, data, None);
    (None, b"", None) for a miss or a damaged entry, (None, b"", (file, why)) for an untrusted one.

    A truncated or damaged library would crash the process that maps it (SIGBUS, SIGSEGV), so it must
    never reach the loader."""
    rfd, why = _open_checked(d, name + ".json")
    if rfd is None:
        return None, b"", ((name + ".json", why) if why else None)
    try:
        rec = json.loads(_read_all(rfd, 1 << 12))
        size, sha = int(rec["size"]), str(rec["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return None, b"", None
    finally:
        os.close(rfd)
    fd, why = _open_checked(d, name)
    if fd is None:
        return None, b"", ((name, why) if why else None)
    try:
        data = _read_all(fd, size + 1) if size > 0 and os.fstat(fd).st_size == size else b""
    except OSError:
        data = b""
    if size <= 0 or len(data) != size or hashlib.sha256(data).hexdigest() != sha:
        os.close(fd)
        return None, b"", None
    return fd, data, None


def _dlopen(fd: int, data: bytes) -> ctypes.CDLL:
    """Load the library whose bytes ``data`` were read (and checked) from ``fd``, which this takes over;
    OSError if it cannot be loaded."""
    # The loader must map the bytes that were checked, not whatever the name leads to by then.
    # /proc/self/fd/N is the very file this process opened and hashed (its owner's alone, and never
    # rewritten in place: builds publish a new file by rename). That descriptor stays open for good: the
    # loader knows libraries by name, and would hand this one out for a later file under the same number.
    # Without /proc, a private copy of the checked bytes is loaded (a name in the cache could be swapped).
    try:
        if os.path.isdir(_PROC_FD):
            lib = ctypes.CDLL(f"{_PROC_FD}/{fd}")
            _MAPPED_FDS.append(fd)
            return lib
        work = tempfile.mkdtemp(prefix="lpre_sym-load-")
        try:
            copy = os.path.join(work, f"lib{len(_LOADED)}.so")
            cfd = os.open(copy, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o700)
            with os.fdopen(cfd, "wb") as fh:
                fh.write(data)
            lib = ctypes.CDLL(copy)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    except BaseException:
        os.close(fd)
        raise
    os.close(fd)
    return lib


def _verified(lib: Path) -> bool:
    """True if the cached library ``lib`` is trusted and has the size and sha256 its record gives."""
    try:
        d, _ = _open_root(Path(lib).parent, create=False)
    except CompilerError:
        return False
    if d is None:
        return False
    try:
        fd, _, _ = _read_entry(d, Path(lib).name)
    finally:
        d.close()
    if fd is not None:
        os.close(fd)
    return fd is not None


def _load(d: _Dir, name: str, symbols: Sequence[str]) -> Tuple[Optional[ctypes.CDLL], Optional[Tuple[str, str]]]:
    """The cached library ``name`` of ``d`` if it is trusted, its record vouches for it and it has
    ``symbols``: (library, None); else (None, the untrusted file and why, or None), and it is rebuilt."""
    fd, data, bad = _read_entry(d, name)
    if fd is None:
        return None, bad
    try:
        lib = _dlopen(fd, data)
        for sym in symbols:
            getattr(lib, sym)
    except (OSError, AttributeError):
        return None, None
    return lib, None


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


def _open_build(d: _Dir, work: str) -> _Dir:
    """The build directory ``work`` just made in ``d`` (0700, by ``mkdtemp``), opened through ``d``."""
    if d.fd is None:
        return _Dir(Path(work), None)
    try:
        fd = os.open(os.path.basename(work), _O_DIR | _NOFOLLOW, dir_fd=d.fd)
    except OSError as exc:  # the cache's name leads elsewhere by now
        raise _cache_error(exc, d.path, "open a build directory in") from None
    why = _why_untrusted(os.fstat(fd))
    if why:
        os.close(fd)
        raise CompilerError(f"the build directory {work!r} {why}; set LPRE_SYM_CACHE to a private directory")
    os.fchmod(fd, 0o700)  # mkdtemp's 0700 less the umask: the owner needs all of it, no one else any
    return _Dir(Path(work), fd)


def _owner_only(d: _Dir, name: str) -> None:
    """Take the group and other write bits off a file just written in ``d`` (``atomic_write`` gives a
    record 0666 less the umask: all of it under umask 000). Until then another user could at most
    spoil the record, which makes the entry a miss: no library of theirs can be put in ``d``."""
    if not _IDS:
        return
    fd = os.open(d.at(name), _O_FILE, dir_fd=d.fd)
    try:
        st = os.fstat(fd)
        if st.st_uid == os.geteuid() and st.st_mode & 0o022:
            os.fchmod(fd, stat.S_IMODE(st.st_mode) & ~0o022)
    finally:
        os.close(fd)


def _compiled_output(b: _Dir, so: str, root: Path, cc: List[str], tmp_lib: str) -> Tuple[int, bytes]:
    """The library the compiler wrote in the build directory ``b``, opened, made the owner's alone, read."""
    try:
        fd = os.open(b.at(so), _O_FILE, dir_fd=b.fd)
    except FileNotFoundError:
        fd = -1
    except OSError as exc:
        raise _cache_error(exc, root, "read the compiled library in") from None
    data = b""
    try:
        st = os.fstat(fd) if fd >= 0 else None
        if st is not None and stat.S_ISREG(st.st_mode):
            if _IDS:  # the compiler gives 0777 less the umask: the cache's libraries are writable by their owner only
                os.fchmod(fd, 0o700)
            data = _read_all(fd, st.st_size + 1)
    except OSError as exc:
        os.close(fd)
        raise _cache_error(exc, root, "read the compiled library in") from None
    if not data:
        if fd >= 0:
            os.close(fd)
        raise CompilerError(f"the C compiler {' '.join(cc)!r} reported success but wrote no library "
                            f"(-o {tmp_lib}); point CC at a C compiler that accepts -shared -fPIC -o FILE")
    return fd, data


def _build(d: _Dir, name: str, lib_name: str, write_sources: Callable, symbols: Sequence[str],
           cc: List[str], flags: Sequence[str]) -> ctypes.CDLL:
    """Compile ``lib_name`` in a fresh build directory of ``d``, load it, and publish it with its record."""
    root = d.path
    _clean_stale(root)
    try:
        tag = re.sub(r"\W", "_", name)  # the build directory's name must match _BUILD_DIR to be cleaned
        work = tempfile.mkdtemp(prefix=f".build-{tag}-{os.getpid()}-{_host_tag()}-", dir=str(root))
    except OSError as exc:
        raise _cache_error(exc, root, "create a build directory in") from None
    b = None
    try:
        b = _open_build(d, work)
        try:
            sources = write_sources(work)
        except OSError as exc:
            raise _cache_error(exc, root, "write the generated C into") from None
        so = f"{name}.so"
        tmp_lib = os.path.join(work, so)
        try:
            compile_c(cc, sources, tmp_lib, flags, work)
        except CompilerError as exc:
            if "No space left on device" in str(exc):
                raise CompilerError(f"{exc}\nthe disk of the JIT cache directory {str(root)!r} is full: free some "
                                    "space, or set LPRE_SYM_CACHE to a directory with free space") from None
            raise
        fd, data = _compiled_output(b, so, root, cc, tmp_lib)
        try:
            lib = _dlopen(fd, data)
            for sym in symbols:
                getattr(lib, sym)
        except (OSError, AttributeError) as exc:
            raise CompilerError(f"the library the C compiler {' '.join(cc)!r} wrote cannot be loaded ({exc}); "
                                "point CC at a C compiler for this platform") from None
        # publish: the library under its final name in one rename (a process that has mapped a
        # previous file keeps it intact), then the record that lets later runs trust the file
        try:
            os.replace(b.at(so), d.at(lib_name), src_dir_fd=b.fd, dst_dir_fd=d.fd)
            atomic_write(_sidecar(root / lib_name), json.dumps({"size": len(data), "sha256":
                                                                 hashlib.sha256(data).hexdigest()}) + "\n")
            _owner_only(d, lib_name + ".json")
        except OSError as exc:
            raise _cache_error(exc, root, "store the compiled library in") from None
    finally:
        if b is not None:
            b.close()
        shutil.rmtree(work, ignore_errors=True)
    return lib


def _warn_file(d: _Dir, name: str, why: str) -> None:
    path = str(d.path / name)
    warn(f"the cached file {path!r} {why}: another user could have written it, so it is not loaded and the "
         f"library is rebuilt in its place; keep the cache private (`chmod 700 {d.path}`, its files writable "
         "by you alone), or set LPRE_SYM_CACHE to a private directory of your own", UntrustedCacheWarning)


def cached_library(name: str, key: str, write_sources: Callable, symbols: Sequence[str], *,
                   cc: Optional[List[str]] = None, flags: Sequence[str] = JIT_FLAGS,
                   cache: Optional[os.PathLike] = None) -> Tuple[str, ctypes.CDLL]:
    """A compiled library from the JIT cache, checked and verified before loading, or built and recorded.

    ``NAME-KEY.so`` is loaded only if the cache directory, the library and its
    record are trusted (the user's own, writable by no one else: see
    :func:`cache_dir`), the record (size and sha256, written after the
    library at build time) matches the bytes loaded, and the library has
    ``symbols``; otherwise ``write_sources(work)`` writes the C files into a
    fresh build directory and returns their names, they are compiled, the
    result is checked (not empty, loads, has ``symbols``) and renamed into
    place, then its record is written. Build directories of killed runs are
    removed on a miss. Used by :func:`jit_stepper` and by the compiled DDE
    steps (:mod:`lpre_sym.integrate.dde_native`).

    Parameters
    ----------
    name, key : str
        The library is ``NAME-KEY.so``; ``key`` must change with anything that changes its code.
    write_sources : callable
        ``write_sources(work)`` writes the C files into the directory ``work`` and returns their names.
    symbols : sequence of str
        Names the library must export.
    cc : list of str, keyword-only
        The C compiler command (default :func:`~lpre_sym.core.compiler.c_compiler`).
    flags : sequence of str, keyword-only
        Compiler flags (default :data:`JIT_FLAGS`).
    cache : path, keyword-only
        The cache directory (default :func:`cache_dir`), under the same rules.

    Returns
    -------
    (path, ctypes.CDLL)

    Raises
    ------
    CompilerError
        No working C compiler, compilation failed, or the cache directory cannot be created or
        written; the message says what to do.

    Warns
    -----
    UntrustedCacheWarning
        The cache directory (then a private one is used), or a library or record in it (then it is
        rebuilt), could have been written by another user.

    Examples
    --------
    >>> import os, tempfile
    >>> def sources(work):
    ...     with open(os.path.join(work, "twice.c"), "w") as fh:
    ...         fh.write("double twice(double x) { return 2 * x; }\\n")
    ...     return ["twice.c"]
    >>> path, lib = cached_library("twice", "k1", sources, ["twice"], cache=tempfile.mkdtemp())
    >>> lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    >>> lib.twice(21.0), os.path.basename(path)
    (42.0, 'twice-k1.so')
    """
    cc = list(cc) if cc is not None else c_compiler()
    d = _trusted_root(Path(cache) if cache is not None else cache_dir())
    try:
        lib_name = f"{name}-{key}.so"
        lib_path = str(d.path / lib_name)
        if lib_path in _LOADED:
            return lib_path, _LOADED[lib_path]
        lib, bad = _load(d, lib_name, symbols)
        if lib is None:
            if bad is not None:
                _warn_file(d, *bad)
            lib = _build(d, name, lib_name, write_sources, symbols, cc, flags)
        _LOADED[lib_path] = lib
        return lib_path, lib
    finally:
        d.close()

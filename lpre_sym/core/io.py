"""Every file lpre_sym writes goes through :func:`atomic_write`.

The content goes to a temporary file in the target's directory, which then
replaces the target in one ``os.replace`` — a reader never sees half a file,
and a failed write leaves nothing behind. ``tempfile.mkstemp`` creates files
with mode 0600; the result gets the mode a plain ``open(path, "w")`` would
give (0666 minus the user's umask), or keeps an existing file's mode.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path
from typing import IO, Any, Callable, List, Optional, Tuple, Union

from ..errors import ArgumentTypeError, LpreError, OutputExistsError, OutputWriteError

__all__ = ["atomic_write", "atomic_write_set", "default_mode"]


def default_mode() -> int:
    """0o666 without the bits of the process's umask (what ``open(path, "w")`` creates)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path, write: Union[Callable, str, bytes], *, binary: bool = False, overwrite: bool = True,
                 to_path: bool = False) -> str:
    """Write ``path`` atomically and return it (as str).

    Parameters
    ----------
    path : str or os.PathLike
    write : callable, str or bytes
        ``write(f)`` gets the open temporary file (text with ``newline=""``,
        or binary); with ``to_path=True``, ``write(tmp_path)`` gets the
        temporary file's path instead (e.g. ``fig.savefig``). A str or bytes
        is written as it is.
    binary : bool, keyword-only
        Open the temporary file in binary mode (implied by bytes).
    overwrite : bool, keyword-only
        Replace an existing ``path`` (atomically, ``os.replace``). False:
        publish with ``os.link``, which fails if the name was taken meanwhile.
    to_path : bool, keyword-only
        See ``write``.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false (also a ``FileExistsError``).
    OutputWriteError
        ``path`` cannot be written (also an ``OSError`` with its ``errno``):
        the message names ``path`` as given, not the temporary, and says why
        — the directory does not exist, is not writable or is read-only, the
        disk is full (with the bytes written of those to write) — and what to
        do. The temporary is removed on every failure.

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> p = atomic_write(os.path.join(d, "a.txt"), "hello\\n")
    >>> open(p).read()
    'hello\\n'
    >>> oct(os.stat(p).st_mode & 0o777) == oct(default_mode())
    True

    A directory that does not exist is named as the caller gave it:

    >>> try:
    ...     atomic_write(os.path.join(d, "no", "b.txt"), "x")
    ... except OutputWriteError as exc:
    ...     print(str(exc).replace(d, "D"))
    cannot write 'D/no/b.txt': the directory 'D/no' does not exist; create it, or give a path in an existing directory
    """
    path = os.fspath(path)
    if isinstance(write, bytes):
        binary = True
    if to_path and not callable(write):
        raise ArgumentTypeError("atomic_write(to_path=True) needs a callable that writes the path it is given")
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.basename(path):
        raise OutputWriteError(f"{path!r} names a directory, not a file; give a file name", errno.EISDIR, path)
    if not overwrite and os.path.lexists(path):
        raise OutputExistsError(f"{path!r} exists; pass overwrite=True to replace it")
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = default_mode()
    try:
        fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{Path(path).name}.", suffix=".tmp")
    except OSError as exc:
        raise _write_error(path, exc, None, write) from None
    encoding = None
    try:
        if to_path and callable(write):   # (checked above: to_path comes with a callable)
            os.close(fd)
            write(tmp)
        else:
            handle: IO[Any] = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")
            encoding = getattr(handle, "encoding", None)
            with handle as f:
                if isinstance(write, (str, bytes)):
                    f.write(write)
                else:
                    write(f)
        os.chmod(tmp, mode)
        _into_place(tmp, path, overwrite)
    except OSError as exc:
        if isinstance(exc, LpreError) or not _about(exc, path, tmp, d):
            raise
        raise _write_error(path, exc, tmp, write, encoding) from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    return path


def _into_place(tmp: str, path: str, overwrite: bool) -> None:
    """The written temporary under its final name: replacing ``path``, or only where it is free."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise OutputExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
    except OSError:  # no hard links on this file system
        if os.path.lexists(path):
            raise OutputExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
        os.replace(tmp, path)


def _about(exc: OSError, path: str, tmp: str, d: str) -> bool:
    """Whether a failure is the write's own (no file named, or the target, its temporary or directory):
    an OSError of a writer about some other file it reads is its own business."""
    named = [os.path.abspath(os.fspath(n)) for n in (exc.filename, getattr(exc, "filename2", None))
             if isinstance(n, (str, bytes, os.PathLike))]
    return not named or any(n in (os.path.abspath(path), os.path.abspath(tmp), d) for n in named)


def _write_error(path: str, exc: OSError, tmp, write, encoding=None) -> OutputWriteError:
    """The :class:`OutputWriteError` of a failed write of ``path``: why (by errno), what to do."""
    code = exc.errno
    where = os.path.dirname(path) or "."
    if code == errno.ENOENT and _missing(where):
        why = f"the directory {_missing(where)!r} does not exist; create it, or give a path in an existing directory"
    elif code == errno.ENOTDIR:
        why = f"{_not_a_dir(where)!r} is a file, not a directory; give a path in a directory"
    elif code in (errno.EACCES, errno.EPERM):
        why = f"the directory {where!r} is not writable (permissions); give a path in a writable directory"
    elif code == errno.EROFS:
        why = f"{where!r} is on a read-only file system; give a path on a writable one"
    elif code in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)):
        what = "disk quota" if code != errno.ENOSPC else "disk"
        why = (f"the {what} holding {where!r} is full ({_written(tmp, write, encoding)}); free some space, or "
               "give a path on another disk")
    elif code == errno.EISDIR:
        why = f"{path!r} is a directory; give a file name"
    else:   # (e.g. ENOENT in a directory that exists but takes no files, as /proc)
        why = f"no file can be created in {where!r} ({exc.strerror or exc}); give a path in another directory"
    return OutputWriteError(f"cannot write {path!r}: {why}", code, path, exc.strerror)


def _missing(where: str) -> Optional[str]:
    """The first directory of ``where`` (from the root) that does not exist (None: all do)."""
    parts = Path(where)
    for anc in list(reversed(parts.parents)) + [parts]:
        if not os.path.lexists(anc):
            return str(anc)
    return None


def _not_a_dir(where: str) -> str:
    """The first component of ``where`` that exists and is not a directory."""
    parts = Path(where)
    for anc in list(reversed(parts.parents)) + [parts]:
        if os.path.lexists(anc) and not os.path.isdir(anc):
            return str(anc)
    return where


def _written(tmp, write, encoding) -> str:
    """'wrote N of M bytes' (M where the content was given as it is), from the temporary's size."""
    try:
        n = os.path.getsize(tmp) if tmp else 0
    except OSError:
        n = 0
    if isinstance(write, bytes):
        return f"wrote {n} of {len(write)} bytes"
    if isinstance(write, str):
        try:
            return f"wrote {n} of {len(write.encode(encoding or 'utf-8'))} bytes"
        except (LookupError, UnicodeError):
            pass
    return f"wrote {n} bytes before it filled up"


def atomic_write_set(files, *, write_temp: Optional[Callable] = None) -> List[str]:
    """Write several files as one set: all or none of them is replaced.

    Every content goes to a temporary file beside its target first; only when
    all are written are they renamed into place. If a rename fails half-way,
    the targets already replaced get their previous content back (kept as
    hard links meanwhile) and new ones are removed, so the set on disk is
    either the old one or the new one, never a mix. Modes as in
    :func:`atomic_write`.

    Parameters
    ----------
    files : mapping of path to str or bytes
    write_temp : callable, keyword-only
        ``write_temp(target, tmp, content)`` writes one temporary (default:
        text with ``newline=""`` or bytes); a hook for tests of failures.

    Returns
    -------
    list of str
        The paths, in the order given.

    Raises
    ------
    OutputWriteError
        As for :func:`atomic_write`, naming the target whose temporary or
        rename failed.

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> ps = atomic_write_set({os.path.join(d, "a.h"): "A\\n", os.path.join(d, "a.c"): "C\\n"})
    >>> [open(p).read() for p in ps]
    ['A\\n', 'C\\n']
    >>> sorted(os.listdir(d))
    ['a.c', 'a.h']
    """
    items = [(os.fspath(p), c) for p, c in dict(files).items()]
    write_temp = write_temp or _write_temp
    temps: List[Tuple[str, str]] = []
    backups: List[Tuple[str, Optional[str]]] = []
    at: List[Any] = [None, None, None]   # the file being written or renamed (path, temporary, content)
    try:
        for path, content in items:
            if not os.path.basename(path):
                raise OutputWriteError(f"{path!r} names a directory, not a file; give a file name", errno.EISDIR,
                                       path)
            at[:] = [path, None, content]
            try:
                mode = stat.S_IMODE(os.stat(path).st_mode)
            except OSError:
                mode = default_mode()
            fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)),
                                       prefix=f".{Path(path).name}.", suffix=".tmp")
            os.close(fd)
            temps.append((path, tmp))
            at[1] = tmp
            write_temp(path, tmp, content)
            os.chmod(tmp, mode)
        for path, tmp in temps:  # keep the old content reachable until every rename succeeded
            bak = None
            if os.path.lexists(path):
                bak = tmp + ".old"
                try:
                    os.link(path, bak)
                except OSError:  # no hard links here: no rollback for this one
                    bak = None
            backups.append((path, bak))
        done: List[str] = []
        try:
            for path, tmp in temps:
                at[:] = [path, None, None]
                os.replace(tmp, path)
                done.append(path)
        except BaseException:
            for path, bak in backups:
                if path not in done:
                    continue
                try:
                    if bak is not None:
                        os.replace(bak, path)
                    else:
                        os.unlink(path)
                except OSError:
                    pass
            raise
    except OSError as exc:
        path, tmp, content = at
        if path is None or isinstance(exc, LpreError) or not _about(exc, path, tmp or path,
                                                                    os.path.dirname(os.path.abspath(path))):
            raise
        raise _write_error(path, exc, tmp, content) from None
    finally:
        for _, tmp in temps:
            if os.path.lexists(tmp):
                os.unlink(tmp)
        for _, bak in backups:
            if bak is not None and os.path.lexists(bak):
                os.unlink(bak)
    return [p for p, _ in items]


def _write_temp(path: str, tmp: str, content) -> None:
    if isinstance(content, bytes):
        with open(tmp, "wb") as f:
            f.write(content)
    else:
        with open(tmp, "w", newline="") as f:
            f.write(content)

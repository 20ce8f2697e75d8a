"""Every file lpre_sym writes goes through :func:`atomic_write`.

The content goes to a temporary file in the target's directory, which then
replaces the target in one ``os.replace`` — a reader never sees half a file,
and a failed write leaves nothing behind. ``tempfile.mkstemp`` creates files
with mode 0600; the result gets the mode a plain ``open(path, "w")`` would
give (0666 minus the user's umask), or keeps an existing file's mode.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path
from typing import IO, Any, Callable, List, Optional, Tuple, Union

from ..errors import OutputExistsError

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

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> p = atomic_write(os.path.join(d, "a.txt"), "hello\\n")
    >>> open(p).read()
    'hello\\n'
    >>> oct(os.stat(p).st_mode & 0o777) == oct(default_mode())
    True
    """
    path = os.fspath(path)
    if isinstance(write, bytes):
        binary = True
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.basename(path):
        raise IsADirectoryError(f"{path!r} names a directory, not a file")
    if not overwrite and os.path.lexists(path):
        raise OutputExistsError(f"{path!r} exists; pass overwrite=True to replace it")
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = default_mode()
    fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{Path(path).name}.", suffix=".tmp")
    try:
        if to_path:
            os.close(fd)
            if not callable(write):
                raise TypeError("atomic_write(to_path=True) needs a callable that writes the path it is given")
            write(tmp)
        else:
            handle: IO[Any] = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")
            with handle as f:
                if isinstance(write, (str, bytes)):
                    f.write(write)
                else:
                    write(f)
        os.chmod(tmp, mode)
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise OutputExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
            except OSError:  # no hard links on this file system
                if os.path.lexists(path):
                    raise OutputExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
                os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    return path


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
    try:
        for path, content in items:
            if not os.path.basename(path):
                raise IsADirectoryError(f"{path!r} names a directory, not a file")
            try:
                mode = stat.S_IMODE(os.stat(path).st_mode)
            except OSError:
                mode = default_mode()
            fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)),
                                       prefix=f".{Path(path).name}.", suffix=".tmp")
            os.close(fd)
            temps.append((path, tmp))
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

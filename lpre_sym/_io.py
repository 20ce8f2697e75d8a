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
from typing import Callable, Union

__all__ = ["atomic_write", "default_mode"]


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
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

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
        raise FileExistsError(f"{path!r} exists; pass overwrite=True to replace it")
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = default_mode()
    fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{Path(path).name}.", suffix=".tmp")
    try:
        if to_path:
            os.close(fd)
            write(tmp)
        else:
            with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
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
                raise FileExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
            except OSError:  # no hard links on this file system
                if os.path.lexists(path):
                    raise FileExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
                os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    return path

"""Writing the generated files: the marker, C names that cannot collide, all-or-nothing writes.

Only files that carry the marker comment are ever replaced; a name that
would shadow a C standard header, is a Windows device name or is too long for
a file name is refused; the files of one run are written as one set (every
file to a temporary first, the renames only when all are written), and tied
together by an id that makes a mixed pair fail to compile. A failed write is
a :class:`~lpre_sym.errors.CodegenWriteError` naming the directory and the file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Dict

from ...core.compiler import os_advice as _os_advice, os_reason as _os_reason
from ...core.io import atomic_write_set
from ...errors import CodegenOverwriteError, CodegenWriteError, ModelError
from ...model.dsl import MAX_NAME
from .emit import _emit, _stamp
from .target import MARKER, _Target

__all__ = []

#: The longest NAME, in characters (a NAME is ASCII): NAME.c and NAME.h with their temporaries (NAME + 20
#: bytes) and the JIT cache's record NAME-KEY.so.json with its temporary (NAME + 55 bytes) must fit the
#: 255 bytes of a file name (NAME_MAX); the limit of model names (:data:`lpre_sym.model.dsl.MAX_NAME`).
MAX_NAME_LENGTH = MAX_NAME

#: The longest suffix the generated code adds to NAME for an identifier (NAME_instance_run_sampled):
#: a compiler that keeps only C99's guaranteed 63 significant characters needs NAME shorter by it.
LONGEST_SUFFIX = "_instance_run_sampled"


def _write_error(what: str, out: Path, exc: OSError, file: str = "", tail: str = "") -> CodegenWriteError:
    """The CodegenWriteError of a failed write into ``out`` (the file named when known), errno kept."""
    on = f" ({file})" if file else ""
    err = CodegenWriteError(f"cannot {what}{on} in the output directory {str(out)!r} "
                            f"({exc.strerror or type(exc).__name__}); "
                            f"{_os_advice(exc, 'choose another output directory')}{tail}")
    err.errno = exc.errno
    return err


def _check_writable(path: Path, overwrite: bool):
    try:
        if not path.exists():
            return
        with open(path, "r", errors="replace") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise _write_error("read the existing file", path.parent, exc, path.name) from None
    if MARKER not in head:
        raise CodegenOverwriteError(
            f"refusing to overwrite {str(path)!r}: it exists and was not written by lpre_sym codegen "
            f"(no '{MARKER}' marker); move it away or choose another output directory")
    if not overwrite:
        raise CodegenOverwriteError(f"{str(path)!r} exists (generated earlier); pass overwrite=True to replace it")


#: The C standard library's headers (C89 to C23): a NAME.h of one of these names shadows the system
#: header under ``-I.`` (compared case-insensitively, for case-insensitive file systems).
_C_HEADERS = frozenset("""
    assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal stdalign stdarg
    stdatomic stdbit stdbool stdckdint stddef stdint stdio stdlib stdnoreturn string tgmath threads time
    uchar wchar wctype""".split())


#: File names Windows reserves for devices (NAME.c cannot be created there).
_DEVICE_NAMES = frozenset("con prn aux nul".split() + [f"{d}{i}" for d in ("com", "lpt") for i in range(1, 10)])


def _check_identifier(name, what: str = "name"):
    """Refuse a NAME that is not a C identifier CasADi accepts, or too long for a file name; ``what`` is the
    argument it comes from (``name=``, or the model's name)."""
    shown = repr(name) if not isinstance(name, str) or len(name) <= 60 else repr(name[:40]) + "..."
    if isinstance(name, str) and len(name.encode()) > MAX_NAME_LENGTH:
        raise ModelError(f"{what} {shown} has {len(name)} characters, too long to name the generated files "
                         f"(NAME.c, the JIT cache's NAME-KEY.so.json and their temporaries must fit a file name of "
                         f"255 bytes): pass a name of at most {MAX_NAME_LENGTH} characters, name='...'")
    # C identifiers that CasADi also accepts for the names derived from them (NAME_step, NAME_cs_):
    # a letter first, no "__", no trailing "_"; fullmatch, since "$" would let a trailing newline through
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z](?:_?[A-Za-z0-9])*", name):
        raise ModelError(f"{what} {shown} cannot name the C code: use letters, digits and single underscores, "
                         "starting with a letter and not ending with '_'; pass name='...' to codegen")


def _check_c_name(name: str):
    """Refuse a NAME whose files or identifiers would collide with the C library or C's reserved names."""
    _check_identifier(name)
    if name.lower() in _C_HEADERS:
        raise ModelError(f"name {name!r} would generate {name}.h, which shadows the C standard header "
                         f"<{name.lower()}.h> when compiling with -I.; pass name='{name}_model' (or another "
                         "name) to codegen")
    if name.lower() in _DEVICE_NAMES:
        raise ModelError(f"name {name!r} is a device name on Windows, where {name}.c cannot be created; pass "
                         f"name='{name}_model' (or another name) to codegen")


def _write(t: _Target, directory, *, overwrite: bool) -> Dict[str, str]:
    _check_c_name(t.name)
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        err = CodegenWriteError(f"cannot create the output directory {str(out)!r} ({_os_reason(exc)}); "
                                f"{_os_advice(exc, 'choose another output directory')}")
        err.errno = exc.errno
        raise err from None
    paths = {"c": out / f"{t.name}.c", "h": out / f"{t.name}.h", "example": out / "example_main.c"}
    for p in paths.values():
        _check_writable(p, overwrite)
    c_text, h_text, ex_text = _emit(t)
    h_text, c_text = _stamp(t.name, h_text, c_text)
    # all or nothing: every file goes to a temporary first, the renames only when all are written
    try:
        atomic_write_set({paths["h"]: h_text, paths["c"]: c_text, paths["example"]: ex_text})
    except OSError as exc:
        raise _write_error("write the generated C", out, exc, _file_of(exc, paths.values()),
                           "; no file was changed") from None
    return {k: str(v) for k, v in paths.items()}


def _file_of(exc: OSError, paths) -> str:
    """The name of the file of ``paths`` a failed write was at (its temporary is .NAME.c.XXXX.tmp)."""
    for f in (exc.filename, getattr(exc, "filename2", None)):
        base = Path(os.fsdecode(f)).name if isinstance(f, (str, bytes, os.PathLike)) else ""
        for p in paths:
            if base == p.name or base.startswith(f".{p.name}."):
                return p.name
    return ""


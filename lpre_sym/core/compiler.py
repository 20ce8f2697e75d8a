"""The system C compiler: found once, identified for cache keys, run with a timeout and clear errors.

Every compiled path of the package (the JIT steppers, the compiled delay
steps, the FMU binaries) calls :func:`c_compiler` and :func:`compile_c`;
a missing or broken compiler is a :class:`~lpre_sym.errors.CompilerError`
that says how to install one.
"""

from __future__ import annotations

import errno
import functools
import os
import shlex
import shutil
import subprocess
from typing import List, Sequence, Tuple

from ..errors import CompilerError

__all__ = ["c_compiler", "compiler_identity", "compile_c", "os_reason", "os_advice", "INSTALL_HINT"]

_TIMEOUT = 300.0  # s, for one compile

def os_reason(exc: OSError) -> str:
    """``strerror: file`` of an OSError, without the ``[Errno n]`` prefix."""
    why = exc.strerror or str(exc) or type(exc).__name__
    return f"{why}: {exc.filename}" if exc.filename else why


def os_advice(exc: OSError, otherwise: str) -> str:
    """What to do about a failed write, by its errno."""
    if exc.errno == errno.ENOSPC or exc.errno == getattr(errno, "EDQUOT", -1):
        return "the disk (or quota) is full: free some space, or " + otherwise
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "the directory is not writable (permissions, or a read-only file system): " + otherwise
    return otherwise


INSTALL_HINT = ("install one (Debian/Ubuntu: `apt-get install gcc`; Fedora: `dnf install gcc`; "
                 "macOS: `xcode-select --install`; conda: `conda install -c conda-forge c-compiler`) "
                 "or point the CC environment variable at it")


@functools.lru_cache(maxsize=16)
def compiler_identity(cc: Tuple[str, ...]) -> str:
    try:
        r = subprocess.run(list(cc) + ["--version"], capture_output=True, text=True, timeout=30)
    except FileNotFoundError:
        raise CompilerError(f"C compiler {' '.join(cc)!r} not found; {INSTALL_HINT}") from None
    except subprocess.TimeoutExpired:
        raise CompilerError(f"C compiler {' '.join(cc)!r} did not answer `--version` within 30 s") from None
    except OSError as exc:
        raise CompilerError(f"C compiler {' '.join(cc)!r} cannot be run ({exc.strerror}); {INSTALL_HINT}") from None
    first = (r.stdout or r.stderr).strip().splitlines()
    return first[0] if first else "unknown"


def c_compiler() -> List[str]:
    """The C compiler command: ``$CC`` (split like a shell would), else ``cc``, ``gcc`` or ``clang`` on PATH.

    Raises :class:`CompilerError` saying how to install one if none is found.
    """
    env = os.environ.get("CC")
    if env is not None and env.strip():
        try:
            cmd = shlex.split(env)
        except ValueError as exc:
            raise CompilerError(f"CC={env!r} cannot be split like a shell command line ({exc}); fix its "
                                "quoting, e.g. CC='gcc' or CC='\"/path with spaces/gcc\" -m64'") from None
        exe = shutil.which(cmd[0]) if cmd else None
        if exe is None:
            raise CompilerError(f"C compiler CC={env!r} not found; {INSTALL_HINT}")
        return [exe] + cmd[1:]
    for c in ("cc", "gcc", "clang"):
        exe = shutil.which(c)
        if exe:
            return [exe]
    raise CompilerError(f"no C compiler found (tried $CC, cc, gcc, clang); {INSTALL_HINT}")


def compile_c(cc: List[str], sources: Sequence[str], output: str, flags: Sequence[str], cwd: str):
    cmd = list(cc) + list(flags) + list(sources) + ["-o", output, "-lm"]
    try:
        r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=_TIMEOUT,
                           stdin=subprocess.DEVNULL)
    except FileNotFoundError:
        raise CompilerError(f"C compiler {cc[0]!r} not found; {INSTALL_HINT}") from None
    except subprocess.TimeoutExpired:
        raise CompilerError(f"compiling {', '.join(sources)} took longer than {_TIMEOUT:.0f} s; "
                            "try a smaller model or a lower optimisation level") from None
    except OSError as exc:
        raise CompilerError(f"C compiler {cc[0]!r} cannot be run ({os_reason(exc)}); {INSTALL_HINT}") from None
    if r.returncode != 0:
        msg = (r.stderr or r.stdout).strip()
        raise CompilerError(f"compiling the generated C failed ({' '.join(cmd)}):\n{msg[:4000]}")


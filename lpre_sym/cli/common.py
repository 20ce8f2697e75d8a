"""What every ``lpre-sym`` command shares: the parser class, the checked numbers and ``NAME=VALUE`` options,
loading the model, strict JSON, and writing an output file (:func:`_publish`)."""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import re
import sys
from typing import Dict, List, Optional

import numpy as np

from ..errors import LpreError, ModelError, OutputExistsError, OutputWriteError, UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{message} (see {self.prog} --help)")


def _finite_float(text: str, what: str, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UsageError(f"{what}: {text!r} is not finite; give a finite number")
    if positive and v <= 0:
        raise UsageError(f"{what}: {v} must be positive")
    if nonneg and v < 0:
        raise UsageError(f"{what}: {v} must not be negative")
    return v


def _num(what: str, **kw):
    """An argparse ``type`` for a finite number (a bad one is a command-line error, exit 2)."""
    def conv(text):
        try:
            return _finite_float(text, what, **kw)
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    conv.__name__ = what
    return conv


def _out_path(text: str) -> str:
    if not str(text).strip():
        raise argparse.ArgumentTypeError("--out: empty path; give a file name (or directory for codegen)")
    return text


_INT = re.compile(r"^[+-]?[0-9]+$")


def _value(text: str, what: str):
    """A build argument from the command line: an int, a finite float, or else the string itself."""
    t = text.strip()
    if _INT.match(t):
        return int(t)
    try:
        v = float(t)
    except ValueError:
        if not t:
            raise UsageError(f"{what}: empty value; give NAME=VALUE") from None
        return t  # a string argument (regime=idle, variant=C)
    if not math.isfinite(v):
        raise UsageError(f"{what}: {text!r} is not finite; give a finite number")
    return v


def _params(items: Optional[List[str]], *, numbers_only: bool = False, flag: str = "--param") -> Dict[str, object]:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise UsageError(f"{flag} {it!r}: expected NAME=VALUE")
        name, val = it.split("=", 1)
        name = name.strip()
        if not name:
            raise UsageError(f"{flag} {it!r}: empty name")
        if name in out:
            raise UsageError(f"{flag} {it!r}: {name!r} is given twice")
        out[name] = (_finite_float(val, f"{flag} {name}") if numbers_only else _value(val, f"{flag} {name}"))
    return out


def _load_params(spec, params):
    from ..model import load_model
    try:
        return load_model(spec, **params)
    except ModelError as exc:  # a string given for a numeric model parameter: name the option
        text = [k for k, v in params.items() if isinstance(v, str) and f"parameter {k!r}" in str(exc)]
        if text:
            raise ModelError(f"--param {text[0]}={params[text[0]]}: the model takes a number there "
                             f"({exc})") from None
        raise
    except LpreError:
        raise
    except (TypeError, ValueError) as exc:  # a string given for a numeric model parameter
        text = [f"{k}={v}" for k, v in params.items() if isinstance(v, str)]
        if text:
            raise ModelError(f"--param {text[0]}: the model takes a number there ({exc})") from None
        raise


def _load(args):
    return _load_params(args.model, _params(getattr(args, "param", None)))


def _c(z: complex) -> dict:
    return {"re": float(np.real(z)), "im": float(np.imag(z))}


def _strict(obj):
    """JSON-ready data without NaN/Infinity (null and "inf"/"-inf" instead)."""
    if isinstance(obj, dict):
        return {str(k): _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _strict(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": _strict(obj.real), "im": _strict(obj.imag)}
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "tolist"):
        return _strict(obj.tolist())
    return str(obj)


def _json_text(obj) -> str:
    return json.dumps(_strict(obj), indent=2, allow_nan=False) + "\n"


# With --json, stdout carries the JSON document only: main() points sys.stdout at stderr while the
# command (and the model file's code) runs, and keeps the real stdout here for _print_json.
_JSON_OUT: list = []


def _print_json(obj):
    (_JSON_OUT[-1] if _JSON_OUT else sys.stdout).write(_json_text(obj))


def _run(args) -> int:
    """Run the subcommand; with --json anything the model code prints goes to stderr."""
    if not getattr(args, "json", False):
        return int(args.func(args) or 0)
    import contextlib

    _JSON_OUT.append(sys.stdout)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            return int(args.func(args) or 0)
    finally:
        _JSON_OUT.pop()


def _publish(path: str, write, *, force: bool, binary: bool = False) -> str:
    """Write a file atomically; an existing file is replaced only with ``force``. A write that fails is an
    :class:`OutputWriteError` naming ``--out`` and the path given (exit code 6), no temporary left."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise OutputWriteError(f"--out {path!r} is a directory; give a file name", errno.EISDIR, path)
    if not force and os.path.lexists(path):
        raise OutputExistsError(f"{path!r} exists and this command did not write it; pass --force to replace it")
    import io

    from ..core.io import atomic_write

    if callable(write):   # rendered first, so that a full disk is reported as "wrote N of M bytes"
        buf = io.BytesIO() if binary else io.StringIO(newline="")
        write(buf)
        write = buf.getvalue()
    try:
        return atomic_write(path, write, binary=binary, overwrite=force)
    except FileExistsError:
        raise OutputExistsError(f"{path!r} exists and this command did not write it; pass --force to "
                              "replace it") from None
    except OutputWriteError as exc:
        raise OutputWriteError(f"--out: {exc}", exc.errno, exc.filename, exc.strerror) from None


_FIGURES = ("png", "pdf", "svg")


def _checked_out(path, force: bool, suffixes=("json",)):
    """Refuse a bad --out before any work: a suffix this command does not write, a directory, or a file that
    exists without --force."""
    if path is None:
        return None
    if _suffix(path) not in suffixes:
        raise UsageError(f"--out {path!r}: write " + " or ".join(f".{s}" for s in suffixes))
    if os.path.isdir(path):
        raise IsADirectoryError(f"--out {path!r} is a directory; give a file name")
    if os.path.lexists(path) and not force:
        raise OutputExistsError(f"{path!r} exists and this command did not write it; pass --force to replace it")
    return path


def _suffix(path: str) -> str:
    return os.path.splitext(path)[1].lstrip(".").lower()


def _delays_option(q, help_text: str):
    """``--delays SPEC``, the API's ``delays=`` (``--approx``, its earlier spelling, is the same option)."""
    q.add_argument("--delays", "--approx", dest="delays", metavar="SPEC", help=help_text)


def _model_args(q, param=True):
    q.add_argument("model", help="model file (build(**params) -> Model) or bundled model name")
    if param:
        q.add_argument("--param", action="append", metavar="NAME=VALUE",
                       help="build argument or parameter value, number or string (repeatable)")


def _method_help(feature: Optional[str], lead: str) -> str:
    """A --method help text listing the registry's methods (none are named by hand)."""
    from ..integrate.integrators import integrator_names

    return f"{lead}: {', '.join(integrator_names(feature))}"

"""Model files and the bundled models: :func:`load_model`, :func:`bundled_models`.

A model file is a Python file defining ``build(**params) -> Model``; loading
it runs its code, like ``import``.
"""

from __future__ import annotations

import hashlib
import inspect
import io
import os
import sys
import tokenize
from pathlib import Path
from typing import List

from ..core.validate import _shown
from ..errors import LpreError, ModelError, ModelFileError, suggest as _suggest
from .dsl import Model, _finite

__all__ = ["load_model", "bundled_models"]


def _models_dirs() -> List[Path]:
    # lpre_sym/models/ in an installed wheel; models/ beside the package in the source tree (editable installs).
    # Never the current directory: a bare name must not run whatever ./models/NAME.py happens to be there.
    here = Path(__file__).resolve().parent.parent     # the package directory, lpre_sym/
    dirs = [here / "models"]
    if (here.parent / "pyproject.toml").is_file():
        dirs.append(here.parent / "models")
    return [d for d in dirs if d.is_dir()]


def bundled_models() -> List[str]:
    """Names of the bundled models, those :func:`load_model` takes by bare name.

    They ship inside the package (``lpre_sym/models/``; ``models/`` at the
    top of the source tree).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> {"gte_turbofan", "lpre_engine", "selector"} <= set(ls.bundled_models())
    True
    """
    names = set()
    for d in _models_dirs():
        for f in d.glob("*.py"):
            if not f.name.startswith("_"):
                names.add(f.stem)
    return sorted(names)


def _exit_arg(exc: SystemExit) -> str:
    code = exc.code
    return "" if code is None else _shown(code) if not isinstance(code, str) else repr(code[:200])


def load_model(path_or_name, **params) -> Model:
    """Build a model from a model file, or a bundled model by name.

    A model file is a Python file defining ``build(**params) -> Model``.
    Loading it **runs its code** with your permissions, like ``import``:
    load only files you trust. Keyword arguments that ``build`` accepts are
    passed to it; any others must be parameter names of the built model and
    override their values.

    A bare name (no ``.py`` suffix, no path separator) names a bundled model
    (:func:`bundled_models`) and nothing else: it is never looked up in the
    current directory. Anything else is a path to a file (``"./mine.py"``).

    Parameters
    ----------
    path_or_name : str or pathlib.Path
        ``"models/lpre_engine.py"``, or a bundled name such as ``"lpre_engine"``.
    **params
        Arguments of ``build`` and/or parameter values.

    Raises
    ------
    ModelFileError
        The file is missing, a directory, unreadable, not text, has a syntax
        error, raises or calls ``sys.exit`` while it loads or in ``build()``,
        or defines no callable ``build`` returning a Model (the message names
        the file). ``KeyboardInterrupt`` propagates.
    ModelError
        A keyword is neither a ``build`` argument nor a parameter, or a
        parameter value is not a number.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.load_model("gte_turbofan", regime="idle")
    >>> m.name
    'gte_turbofan'
    """
    path = _model_path(path_or_name)
    module, source = _run_file(path)
    build, accepted, takes_kwargs = _build_function(path, module, source)
    to_build = dict(params) if takes_kwargs else {k: v for k, v in params.items() if k in accepted}
    model = _call_build(path, build, to_build)
    # values for model parameters are applied whatever build() did with them, so that
    # build(**params) files which ignore their keywords still honour an override
    extra = {k: v for k, v in params.items() if k not in accepted}
    unknown = [k for k in extra if k not in model.parameters]
    if unknown:
        raise ModelError(f"model file {str(path)!r}: {', '.join(map(repr, unknown))} is neither an argument of "
                         f"build() nor a parameter of model {model.name!r}"
                         + _suggest(unknown[0], list(model.parameters) + sorted(accepted)))
    values = {k: _finite(v, f"model file {str(path)!r}: parameter {k!r}") for k, v in extra.items()}
    changed = {k: v for k, v in values.items() if model.parameters[k] != v}
    if changed:
        model = model.with_parameters(**changed)
    model.meta.setdefault("source", str(path))
    return model


def _model_path(path_or_name) -> Path:
    """The file a path or a bundled model's bare name stands for (a bare name is never looked up in the
    current directory)."""
    if not isinstance(path_or_name, (str, os.PathLike)):
        raise ModelFileError(f"load_model: expected a model file's path or a bundled model's name (a str or "
                             f"pathlib.Path), got {type(path_or_name).__name__} {_shown(path_or_name)}")
    spec = os.fspath(path_or_name)
    if isinstance(spec, bytes):
        spec = os.fsdecode(spec)
    p = Path(spec)
    if isinstance(path_or_name, os.PathLike) or p.suffix == ".py" or "/" in spec or "\\" in spec:
        if p.is_dir():
            raise ModelFileError(f"model file {spec!r} is a directory; give the path of a Python file "
                                 "defining build(**params)")
        if not p.is_file():
            raise ModelFileError(f"model file {spec!r} not found; give a path to a Python file defining "
                                 f"build(**params), or one of the bundled models: {', '.join(bundled_models())}")
        return p
    for d in _models_dirs():
        if (d / f"{spec}.py").is_file():
            return d / f"{spec}.py"
    raise ModelFileError(f"no bundled model named {spec!r}; bundled models: "
                         f"{', '.join(bundled_models()) or 'none found'} (a model file is named by its "
                         f"path, e.g. './{spec}.py')" + _suggest(spec, bundled_models()))


def _read_source(path: Path) -> str:
    """The text of a model file, or the error of a file that cannot be read or is not Python text."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"model file {str(path)!r} cannot be read: {exc.strerror}") from None
    try:
        if b"\x00" in raw:
            raise UnicodeDecodeError("utf-8", raw, raw.index(b"\x00"), raw.index(b"\x00") + 1, "a NUL byte")
        encoding, _ = tokenize.detect_encoding(io.BytesIO(raw).readline)
        return raw.decode(encoding)
    except (UnicodeDecodeError, SyntaxError, LookupError) as exc:
        where = f" (byte {exc.start})" if isinstance(exc, UnicodeDecodeError) else ""
        raise ModelFileError(f"model file {str(path)!r} is not a text Python file{where}; give the path of a "
                             "Python source file defining build(**params)") from None


def _run_file(path: Path):
    """(the module a model file defines, its source): the file compiled and run in a fresh module."""
    source = _read_source(path)
    mod_name = f"lpre_sym_model_{path.stem}_{hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:8]}"
    try:
        code = compile(source, str(path), "exec")
    except SyntaxError as exc:
        raise ModelFileError(f"model file {str(path)!r} has a syntax error at line {exc.lineno}: {exc.msg}") from None
    except ValueError as exc:  # e.g. NUL characters on older Pythons
        raise ModelFileError(f"model file {str(path)!r} is not a valid Python file: {exc}") from None
    module = type(sys)(mod_name)
    module.__file__ = str(path)
    try:
        exec(code, module.__dict__)
    except SystemExit as exc:
        raise ModelFileError(f"model file {str(path)!r} called sys.exit({_exit_arg(exc)}) while loading; a model "
                             "file defines build(**params) and must not exit") from None
    except Exception as exc:  # noqa: BLE001 - a user's file may raise anything
        if isinstance(exc, (ModelError,)):
            raise
        raise ModelFileError(f"model file {str(path)!r} failed while loading: {type(exc).__name__}: {exc}") from exc
    return module, source


def _build_function(path: Path, module, source: str):
    """(build, the keywords it names, whether it takes **kwargs) of a model file's module."""
    if "build" not in module.__dict__:
        empty = " (the file is empty)" if not source.strip() else ""
        raise ModelFileError(f"model file {str(path)!r} defines no build(**params) function returning a "
                             f"Model{empty}")
    build = module.__dict__["build"]
    if not callable(build):
        raise ModelFileError(f"model file {str(path)!r}: build = {_shown(build)} is not a function; "
                             "define build(**params) returning a Model")
    try:
        sig = inspect.signature(build)
        takes_kwargs = any(q.kind == q.VAR_KEYWORD for q in sig.parameters.values())
        accepted = {n for n, q in sig.parameters.items() if q.kind in (q.POSITIONAL_OR_KEYWORD, q.KEYWORD_ONLY)}
    except (TypeError, ValueError):
        takes_kwargs, accepted = True, set()
    return build, accepted, takes_kwargs


def _call_build(path: Path, build, to_build: dict) -> Model:
    """``build(**to_build)``, its failures as errors naming the file."""
    try:
        model = build(**to_build)
    except SystemExit as exc:
        raise ModelFileError(f"model file {str(path)!r}: build() called sys.exit({_exit_arg(exc)}); a model file's "
                             "build(**params) must return a Model, not exit") from None
    except LpreError:
        raise
    except TypeError as exc:
        raise ModelFileError(f"model file {str(path)!r}: build() rejected the arguments "
                             f"{sorted(to_build)}: {exc}") from exc
    except Exception as exc:  # noqa: BLE001 - an error in the user's build() is theirs, not ours
        raise ModelFileError(f"model file {str(path)!r}: build() failed: {type(exc).__name__}: {exc}") from exc
    if not isinstance(model, Model):
        raise ModelFileError(f"model file {str(path)!r}: build() returned {type(model).__name__}, not an lpre_sym Model")
    return model

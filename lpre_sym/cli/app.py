"""The ``lpre-sym`` program: its parser (one sub-parser per command), the exit codes, and :func:`main`."""

from __future__ import annotations

import argparse
import re
import sys
import warnings
from typing import Callable, List, Tuple, Union

from ..errors import (CompilerError, ConvergenceError, LpreError, MissingDependencyError, ModelError,
                      SimulationError, SpectrumError, StepChoiceError, UsageError)
from ..version import __version__
from .analysis import _add_freqresp, _add_margins, _add_stability
from .approximants import _add_approximants
from .bifurcation import _add_chart, _add_continuation
from .common import _Parser, _run
from .export import _add_codegen, _add_fmu
from .modes import _add_modes
from .sweep import _add_sweep
from .transient import _add_regions, _add_simulate


EXIT_CODES = """exit codes:
  0    success
  1    internal error (a bug: rerun with --debug and report it)
  2    bad command line (unknown option, missing argument, bad or non-finite number, empty --out)
  3    bad model or input (model file, approximant spec, parameter, value)
  4    numerical failure (no steady state, transient blew up, unstable step, spectrum not certified)
  5    C compiler error
  6    file error: the output exists and this command did not write it (use --force), or it cannot be written
  7    an optional package is missing (the message says what to install)
  130  interrupted (Ctrl-C)

JSON output is strict: NaN is null, ±infinity the strings "inf" / "-inf", complex numbers {"re": .., "im": ..}."""


def build_parser() -> argparse.ArgumentParser:
    """The ``lpre-sym`` argument parser: one sub-parser per command (errors are one line, exit 2).

    Examples
    --------
    >>> args = build_parser().parse_args(["modes", "lpre_engine", "--delays", "pade:4"])
    >>> args.command, args.delays
    ('modes', 'pade:4')
    """
    p = _Parser(prog="lpre-sym", description="Low-frequency dynamics of propulsion systems (lpre_sym).",
                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="version", version="lpre_sym " + __version__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in (_add_approximants, _add_modes, _add_simulate, _add_regions, _add_codegen, _add_sweep, _add_fmu,
                _add_stability, _add_margins, _add_freqresp, _add_chart, _add_continuation):
        add(sub)
    return p


# library hints in Python syntax, as the command line spells them
_HINTS: List[Tuple[re.Pattern, Union[str, Callable[[re.Match], str]]]] = [
    (re.compile(r"\boverwrite=True\b"), "--force"),
    (re.compile(r"\bexact=True\b"), "--exact"),
    (re.compile(r"\bon_error='(\w+)'"), r"--on-error \1"),
    (re.compile(r"\bmethod='([\w-]+)'"), r"--method \1"),
    (re.compile(r"\b(?:delays|approx)='([^']+)'"), r"--delays \1"),
    (re.compile(r"\b(?:delays|approx)=SPEC\b"), "--delays SPEC"),
    (re.compile(r"\bls\.approximate\(model, '([^']+)'\)"), r"--delays \1"),
    (re.compile(r"`(f_max|phase_tol|re_min|t_end|h)`"), lambda mt: "--" + mt.group(1).replace("_", "-")),
]


def cli_hint(message: str) -> str:
    """A library message with its Python-syntax hints rewritten as command-line options.

    Examples
    --------
    >>> cli_hint("'a.png' exists; pass overwrite=True to replace it")
    "'a.png' exists; pass --force to replace it"
    >>> cli_hint("CVODES integrates ODEs only; use method='idas'")
    'CVODES integrates ODEs only; use --method idas'
    """
    for rx, rep in _HINTS:
        message = rx.sub(rep, message)
    return message


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"lpre-sym: warning: {cli_hint(_one_line(message))}", file=sys.stderr)


def main(argv=None) -> int:
    """Run ``lpre-sym`` with the command line ``argv``: one line on stderr for an error, never a traceback.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code (see ``EXIT_CODES``).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    parser = build_parser()
    saved = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return int(exc.code or 0) if not isinstance(exc.code, str) else 2
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        try:
            return _run(args)
        except SystemExit as exc:  # model code that exits while it runs: an error, never a silent 0
            raise ModelError(f"the model's code called sys.exit({'' if exc.code is None else repr(exc.code)}) "
                             "while the command ran; a model must not exit") from None
    except BaseException as exc:  # noqa: BLE001 - the command line never shows a traceback
        if isinstance(exc, KeyboardInterrupt):
            print("lpre-sym: interrupted", file=sys.stderr)
            return 130
        if debug:
            import traceback
            traceback.print_exc()
        code = _exit_code(exc)
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, OSError) and not isinstance(exc, LpreError) and exc.strerror and msg.startswith("[Errno"):
            msg = f"{exc.filename!r}: {exc.strerror}" if exc.filename else exc.strerror   # not "[Errno 28] ..."
        if code == 1:
            msg = f"internal error ({type(exc).__name__}: {msg}); rerun with --debug and report it"
        print(f"lpre-sym: error: {cli_hint(msg)}", file=sys.stderr)
        return code
    finally:
        warnings.showwarning = saved


def _exit_code(exc) -> int:
    if isinstance(exc, UsageError):
        return 2
    if isinstance(exc, MissingDependencyError):
        return 7
    if isinstance(exc, CompilerError) and not isinstance(exc, OSError):
        return 5
    if isinstance(exc, OSError):
        return 6
    if isinstance(exc, (ConvergenceError, SimulationError, SpectrumError, StepChoiceError)):
        return 4
    if isinstance(exc, (LpreError, ValueError, KeyError)):
        return 3
    return 1


"""The ``lpre-sym`` command.

Subcommands: ``approximants``, ``modes``, ``simulate``, ``regions``,
``codegen``, ``sweep``, ``fmu``, ``stability``, ``margins``, ``freqresp``.
Those that work on a model take a model file (a Python file defining
``build(**params) -> Model``) or a bundled model's name; ``--param
NAME=VALUE`` (``--set`` in ``sweep``, ``stability``, ``margins`` and
``freqresp``) passes any build argument or parameter value (numbers stay
numbers, anything else is a string: ``--param regime=idle``).
Errors print one line on stderr naming the culprit (``--debug`` shows
the traceback); warnings print one line each, without a source location.

Exit codes
----------
0    success
1    internal error (a bug: please report it with --debug output)
2    bad command line (unknown option, missing argument, bad or non-finite number, empty --out)
3    bad model or input (model file, spec, parameter, value)
4    numerical failure (no steady state, transient blew up, unstable step, spectrum not certified)
5    C compiler error
6    file error: the output exists and was not written by this command (use --force), or cannot be written
7    an optional package is missing (the message says what to install)
130  interrupted (Ctrl-C)

JSON output (``--json``) is strict: NaN is written as null, ±infinity as the
strings "inf" and "-inf", complex numbers as {"re": ..., "im": ...}.

The default step of ``simulate`` with a fixed-step method (no ``--h``) is the
largest 1-2-5 number not above 1e-3 s and not above the step advice's
``h_accurate`` (paper 2's accuracy region, 10 %) for the eigenvalues of the
model linearised at the start point (the delays held at their start values);
a run that would need more than 10⁷ steps stops and asks for ``--h`` or
another method. A given ``--h`` that puts some ``hλ`` outside the method's
stability region (or hides an unstable eigenvalue inside it) stops with exit
code 4 unless ``--allow-unstable`` is given.

The package holds one module per concept: :mod:`.common` (parsing helpers, strict JSON, writing files),
:mod:`.approximants`, :mod:`.modes`, :mod:`.transient` (``simulate``, ``regions``), :mod:`.export`
(``codegen``, ``fmu``), :mod:`.sweep`, :mod:`.analysis` (``stability``, ``margins``, ``freqresp``) and
:mod:`.app` (the parser and :func:`main`).
"""

from .app import EXIT_CODES, build_parser, cli_hint, main

__all__ = ["main", "build_parser", "cli_hint", "EXIT_CODES"]

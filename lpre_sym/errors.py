"""The exception and warning family of lpre_sym, in one place.

Every error the toolkit raises on purpose is an :class:`LpreError`. Each
subclass also subclasses the built-in exception a caller would expect
(``ValueError`` for bad input, ``RuntimeError`` for numerical failure), so
``except ValueError`` keeps working. Messages name the model element
(variable, equation, delay, parameter) and say what to do.

=============================  ==========================  =========================================
class                          built-in base               raised when
=============================  ==========================  =========================================
``LpreError``                  ``Exception``               base of the family
``ModelError``                 ``ValueError``              a model is ill-formed (declarations)
``UnbalancedModelError``       ``ModelError``              equation / unknown counts do not match
``StructuralSingularityError`` ``ModelError``              ∂g/∂z is structurally singular
``UndeclaredSymbolError``      ``ModelError``              an expression uses a foreign symbol
``DelayError``                 ``ModelError``              a bad delay, or delays where none allowed
``SpecError``                  ``ValueError``              an unknown approximant / method spec
``ModelFileError``             ``ValueError``              a model file cannot be loaded
``ArgumentTypeError``          ``SpecError``, TypeError    an argument of the wrong kind
``ConvergenceError``           ``RuntimeError``            a rootfinder / Newton iteration failed
``SimulationError``            ``RuntimeError``            a transient produced NaN / Inf
``SpectrumError``              ``RuntimeError``            the exact spectrum could not be certified
``CompilerError``              ``RuntimeError``            no C compiler, or compilation failed
``MissingDependencyError``     ``ImportError``             an optional package (pandas, xarray) is absent
``ExecutorError``              ``RuntimeError``            an executor lost work (``.partial`` keeps the rest)
``OutputExistsError``          ``FileExistsError``         a file to write exists (``overwrite=True``)
``UnknownNameError``           ``KeyError``                a name that is not a variable (with "did you mean")
``CodegenOverwriteError``      ``OutputExistsError``       a C file to write exists and is not ours
``FmuOverwriteError``          ``OutputExistsError``       an FMU to write exists and is not ours
``CodegenWriteError``          ``OSError``                 the generated files could not be written
``UsageError``                 ``ValueError``              a bad ``lpre-sym`` command line
``StepChoiceError``            ``RuntimeError``            a fixed step that would give a wrong transient
``OutputWriteError``           ``OSError``                 a file could not be written (names the path)
=============================  ==========================  =========================================

Warnings: ``LpreWarning`` (base, ``UserWarning``), ``UnstableApproximantWarning``,
``StepSizeWarning``, ``InputSamplingWarning``, ``UntrustedCacheWarning`` (a cache another user could
write, not used), ``LpreDeprecationWarning`` (also a ``FutureWarning``: an earlier name of a keyword, shown
to users by default).

Nothing else of the package defines an exception or a warning class.
"""

from __future__ import annotations

import difflib
import importlib
import os
import sys
import types
import warnings
from typing import Optional

__all__ = [
    "LpreError", "ModelError", "UnbalancedModelError", "StructuralSingularityError",
    "UndeclaredSymbolError", "DelayError", "SpecError", "ModelFileError", "ArgumentTypeError",
    "ConvergenceError", "SimulationError", "SpectrumError", "CompilerError",
    "LpreWarning", "UnstableApproximantWarning", "StepSizeWarning", "InputSamplingWarning",
    "MissingDependencyError", "ExecutorError", "OutputExistsError", "UnknownNameError",
    "UsageError", "StepChoiceError", "CodegenOverwriteError", "CodegenWriteError", "FmuOverwriteError",
    "LpreDeprecationWarning", "OutputWriteError", "UntrustedCacheWarning",
    "suggest", "require", "warn",
]


class LpreError(Exception):
    """Base of every error lpre_sym raises on purpose."""


class ModelError(LpreError, ValueError):
    """A model is ill-formed: the message names the element at fault."""


class UnbalancedModelError(ModelError):
    """The numbers of equations and unknowns differ."""


class StructuralSingularityError(ModelError):
    """The algebraic block is structurally singular (DAE index above 1)."""


class UndeclaredSymbolError(ModelError):
    """An expression uses a symbol the model did not declare."""


class DelayError(ModelError):
    """A delay is invalid, or a delay-free model was required."""


class SpecError(LpreError, ValueError):
    """An approximant, method or scheme specification is not understood."""


class ModelFileError(LpreError, ValueError):
    """A model file is missing, broken, or defines no ``build()``."""


class ArgumentTypeError(SpecError, TypeError):
    """An argument of the wrong kind (a model expected, grid and points both given): also a ``TypeError``."""


class OutputExistsError(LpreError, FileExistsError):
    """A file to be written exists and was not to be replaced (pass ``overwrite=True`` to replace it)."""


class CodegenOverwriteError(OutputExistsError):
    """An output file of :func:`lpre_sym.codegen` exists and was not written by it (or ``overwrite=False``)."""


class FmuOverwriteError(OutputExistsError):
    """The output file of :func:`lpre_sym.fmu` exists and is not an FMU written by lpre_sym
    (pass ``overwrite=True`` to replace it)."""


class CodegenWriteError(LpreError, OSError):
    """The generated files could not be written (full disk, read-only directory); none was changed."""


class UsageError(LpreError, ValueError):
    """A bad command line (``lpre-sym``): an unknown option, a malformed value."""


class StepChoiceError(LpreError, RuntimeError):
    """The fixed step asked for (or the default one) would give a numerically wrong transient."""


class UnknownNameError(LpreError, KeyError):
    """A name that is not a variable of the model or result (also a ``KeyError``, as for a mapping)."""

    def __str__(self):   # the message itself, not KeyError's quoted repr of it
        return str(self.args[0]) if self.args else ""


class ConvergenceError(LpreError, RuntimeError):
    """An iterative solve did not converge; the message gives the residual."""


class SimulationError(LpreError, RuntimeError):
    """A transient failed; ``result`` holds what was computed up to there."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result


class ExecutorError(LpreError, RuntimeError):
    """An executor (a process pool, a Dask cluster) failed on some tasks; ``partial`` holds the
    result of the tasks that completed, the lost ones masked."""

    def __init__(self, message, partial=None):
        super().__init__(message)
        self.partial = partial


class SpectrumError(LpreError, RuntimeError):
    """The exact spectrum could not be found completely or certified."""


class CompilerError(LpreError, RuntimeError):
    """No working C compiler, or the generated code failed to compile."""


class LpreWarning(UserWarning):
    """Base of lpre_sym's warnings."""


class UnstableApproximantWarning(LpreWarning):
    """An approximant with poles in the closed right half-plane is in use."""


class StepSizeWarning(LpreWarning):
    """A fixed step puts some h·λ outside the method's stability region, or
    hides an unstable eigenvalue inside it."""


class LpreDeprecationWarning(LpreWarning, FutureWarning):
    """A keyword or option kept under an earlier name (it still works; the message names the new one)."""


class InputSamplingWarning(LpreWarning):
    """A time-dependent input could not be traced symbolically and is sampled."""


class MissingDependencyError(LpreError, ImportError):
    """An optional package a feature needs is not installed; the message says what to install."""


def require(module: str, extra: str, feature: str):
    """Import an optional package or raise :class:`MissingDependencyError` with the install hint.

    Examples
    --------
    >>> require("math", "none", "a test").pi > 3
    True
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependencyError(f"{feature} needs {module}, which is not installed: "
                                     f"pip install 'lpre_sym[{extra}]' (or pip install {module})") from None


def suggest(name, pool) -> str:
    """``"; did you mean 'a', 'b'?"`` for the names of ``pool`` close to ``name`` (else "").

    The tail every "unknown name" message of lpre_sym ends with.

    Examples
    --------
    >>> suggest("presure", ["pressure", "flow"])
    "; did you mean 'pressure'?"
    >>> suggest("xyz", ["pressure"])
    ''
    """
    close = difflib.get_close_matches(str(name), [str(p) for p in pool], n=3)
    return f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""


def warn(message: str, category=LpreWarning) -> None:
    """Issue a warning of the family attributed to the user's line: the first caller outside lpre_sym.

    Every warning of the package goes through here, so that ``-W error`` and
    ``warnings.filterwarnings(module=...)`` see the user's file, not ours,
    however deep in the package it was raised.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     warn("a note", StepSizeWarning)
    >>> caught[0].category.__name__, caught[0].message.args[0]
    ('StepSizeWarning', 'a note')
    """
    here = os.path.dirname(os.path.abspath(__file__)) + os.sep
    level = 2
    frame: Optional[types.FrameType] = sys._getframe(1)
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(here):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)


class OutputWriteError(LpreError, OSError):
    """A file could not be written (missing or read-only directory, full disk): the message names the path
    given and says what to do; ``errno`` and ``filename`` (that path) are set, no temporary is left."""

    def __init__(self, message, errno=None, filename=None, strerror=None):
        super().__init__(message)
        self.errno, self.filename, self.strerror = errno, filename, strerror

    def __str__(self):   # the message itself, not OSError's "[Errno n] strerror: filename"
        return str(self.args[0]) if self.args else ""

    def __reduce__(self):   # across processes with its errno and path
        return type(self), (str(self), self.errno, self.filename, self.strerror)



class UntrustedCacheWarning(LpreWarning):
    """A cache directory or cached file that another user could have written is not used: the message names
    it, its owner and mode, and how to make it private (``chmod 700``, or ``LPRE_SYM_CACHE``)."""


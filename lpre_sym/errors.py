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
``ConvergenceError``           ``RuntimeError``            a rootfinder / Newton iteration failed
``SimulationError``            ``RuntimeError``            a transient produced NaN / Inf
``SpectrumError``              ``RuntimeError``            the exact spectrum could not be certified
``CompilerError``              ``RuntimeError``            no C compiler, or compilation failed
``MissingDependencyError``     ``ImportError``             an optional package (pandas, xarray) is absent
=============================  ==========================  =========================================

Warnings: ``LpreWarning`` (base, ``UserWarning``), ``UnstableApproximantWarning``,
``StepSizeWarning``, ``InputSamplingWarning``.
"""

from __future__ import annotations

import difflib

__all__ = [
    "LpreError", "ModelError", "UnbalancedModelError", "StructuralSingularityError",
    "UndeclaredSymbolError", "DelayError", "SpecError", "ModelFileError",
    "ConvergenceError", "SimulationError", "SpectrumError", "CompilerError",
    "LpreWarning", "UnstableApproximantWarning", "StepSizeWarning", "InputSamplingWarning",
    "MissingDependencyError",
    "suggest",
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


class ConvergenceError(LpreError, RuntimeError):
    """An iterative solve did not converge; the message gives the residual."""


class SimulationError(LpreError, RuntimeError):
    """A transient failed; ``result`` holds what was computed up to there."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result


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
    import importlib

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

"""lpre_sym: low-frequency dynamics of propulsion systems on CasADi.

The public surface (documented in ``docs/api.rst``, the API reference)::

    import lpre_sym as ls
    m = ls.Model("name")                 # the DSL
    ls.approximant("pade:4")             # delay approximants (paper 1)
    ls.approximate(m, "auto")            # graph-level delay replacement
    ls.steady_state(m); ls.linearize(m); ls.modes(...); ls.exact_spectrum(m); ls.freqresp(...)
    ls.stability(m)                      # certified verdict on the whole half-plane Re λ >= -margin
    ls.method("rk4"); ls.step_advice(...); ls.stiffness(...)      # paper 2
    ls.simulate(m, t_end, method="euler", h=1e-3)
    ls.codegen(m, "out_dir")
    ls.sweep(m, {"k": ks})
"""

import sys as _sys
import types as _types
from importlib import import_module as _import_module
from pathlib import Path as _Path

from .errors import (LpreError, ModelError, UnbalancedModelError, StructuralSingularityError,  # noqa: F401
                     UndeclaredSymbolError, DelayError, SpecError, ModelFileError, ConvergenceError,
                     SimulationError, SpectrumError, CompilerError, LpreWarning, UnstableApproximantWarning,
                     StepSizeWarning, InputSamplingWarning)
from .errors import MissingDependencyError  # noqa: F401
from .errors import ArgumentTypeError  # noqa: F401
from .errors import ExecutorError  # noqa: F401
from .errors import OutputExistsError, UnknownNameError  # noqa: F401
from .model import Model, Component, System, Delay, load_model, bundled_models  # noqa: F401
from .steady import steady_state, OperatingPoint  # noqa: F401
from .linear import (linearize, LinearModel, Mode, modes, freqresp,  # noqa: F401
                     delayed_linearization, DelayedLinearization)
from .transform import approximate  # noqa: F401

__version__ = "0.1.0"

# Heavier or optional parts load on first use (PEP 562), so `import lpre_sym` stays fast.
_LAZY = {
    "approximant": "approximants", "Approximant": "approximants", "select": "approximants",
    "error_table": "approximants",
    "method": "methods", "ButcherTableau": "methods", "METHODS": "methods", "step_advice": "methods",
    "StepAdvice": "methods", "stiffness": "methods", "rounding_limit": "methods",
    "stability_region": "methods", "accuracy_region": "methods", "explicit_step": "methods",
    "methods_table": "methods", "LinearMultistep": "methods", "multistep_stepper": "multistep",
    "exact_spectrum": "spectrum", "characteristic_function": "spectrum",
    "stability": "certificate", "StabilityCertificate": "certificate",
    "simulate": "simulate", "SimulationResult": "simulate", "inflation_check": "simulate",
    "build_stepper": "stepper", "Stepper": "stepper",
    "codegen": "codegen", "jit_stepper": "codegen", "JitStepper": "codegen",
    "sweep": "sweep", "SweepResult": "sweep", "sweep_cli_args": "sweep",
    "plot_regions": "plots", "plot_delta_f": "plots", "plot_freqresp": "plots", "savefig_atomic": "plots",
    "plot_bode": "plots", "plot_nyquist": "plots", "plot_transient": "plots", "plot_sweep": "plots",
    "FrequencyResponse": "plots", "frequency_response": "plots",
    "margins": "margins", "Margins": "margins",
    "ModeTable": "linear", "AutoReport": "transform",
    "fmu": "fmu",
}


class _CallableModule(_types.ModuleType):
    """A submodule named like its main function (``sweep``, ``simulate``, ``codegen``).

    Python's import system binds a loaded submodule as an attribute of its
    package, which would replace the function ``ls.sweep`` by the module
    ``lpre_sym.sweep``. Such a module is made callable instead: calling it
    calls the function of its name, ``inspect.signature`` and ``help`` see
    that function (``__wrapped__``), and ``import lpre_sym.sweep as sw`` is
    still the module.
    """

    def __call__(self, *args, **kwargs):
        return getattr(self, self.__name__.rpartition(".")[2])(*args, **kwargs)

    @property
    def __wrapped__(self):
        return getattr(self, self.__name__.rpartition(".")[2])


def _callable_module(module):
    if type(module) is _types.ModuleType:
        module.__class__ = _CallableModule
    return module


class _Package(_types.ModuleType):
    """This package: a submodule bound under a public function's name becomes callable."""

    def __setattr__(self, name, value):
        if name in _SHADOWED and isinstance(value, _types.ModuleType):
            value = _callable_module(value)
        super().__setattr__(name, value)


def __getattr__(name):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'lpre_sym' has no attribute {name!r}")
    module = _import_module(f".{mod}", __name__)
    value = _callable_module(module) if name in _SHADOWED else getattr(module, name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = sorted([
    "LpreError", "ModelError", "UnbalancedModelError", "StructuralSingularityError", "UndeclaredSymbolError",
    "DelayError", "SpecError", "ModelFileError", "ConvergenceError", "SimulationError", "SpectrumError",
    "CompilerError", "LpreWarning", "UnstableApproximantWarning", "StepSizeWarning", "InputSamplingWarning",
    "MissingDependencyError", "ArgumentTypeError", "ExecutorError", "OutputExistsError",
    "UnknownNameError", "Model", "Component", "System", "Delay", "load_model", "bundled_models",
    "steady_state", "OperatingPoint", "linearize", "LinearModel", "Mode", "modes", "freqresp",
    "delayed_linearization", "DelayedLinearization", "approximate",
] + list(_LAZY))

# public names that are also submodules (the function and the module share the name)
_SHADOWED = frozenset(n for n in __all__ if (_Path(__file__).parent / f"{n}.py").exists())
for _n in _SHADOWED:  # a submodule loaded before this point (e.g. by a plug-in) is fixed up too
    if f"{__name__}.{_n}" in _sys.modules and isinstance(globals().get(_n), _types.ModuleType):
        _callable_module(globals()[_n])
_sys.modules[__name__].__class__ = _Package

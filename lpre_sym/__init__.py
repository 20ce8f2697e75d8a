"""lpre_sym: low-frequency dynamics of propulsion systems on CasADi.

The public surface (documented in ``docs/api.rst``, the API reference)::

    import lpre_sym as ls
    m = ls.Model("name")                 # the DSL
    ls.approximant("pade:4")             # delay approximants (paper 1)
    ls.approximate(m, "auto")            # graph-level delay replacement
    ls.steady_state(m); ls.linearize(m); ls.modes(...); ls.exact_spectrum(m); ls.freqresp(...)
    ls.method("rk4"); ls.step_advice(...); ls.stiffness(...)      # paper 2
    ls.simulate(m, t_end, method="euler", h=1e-3)
    ls.codegen(m, "out_dir")
    ls.sweep(m, {"k": ks})
"""

from importlib import import_module as _import_module

from .errors import (LpreError, ModelError, UnbalancedModelError, StructuralSingularityError,  # noqa: F401
                     UndeclaredSymbolError, DelayError, SpecError, ModelFileError, ConvergenceError,
                     SimulationError, SpectrumError, CompilerError, LpreWarning, UnstableApproximantWarning,
                     StepSizeWarning, InputSamplingWarning)
from .errors import MissingDependencyError  # noqa: F401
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


def __getattr__(name):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'lpre_sym' has no attribute {name!r}")
    value = getattr(_import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = sorted([
    "LpreError", "ModelError", "UnbalancedModelError", "StructuralSingularityError", "UndeclaredSymbolError",
    "DelayError", "SpecError", "ModelFileError", "ConvergenceError", "SimulationError", "SpectrumError",
    "CompilerError", "LpreWarning", "UnstableApproximantWarning", "StepSizeWarning", "InputSamplingWarning",
    "MissingDependencyError",
    "Model", "Component", "System", "Delay", "load_model", "bundled_models",
    "steady_state", "OperatingPoint", "linearize", "LinearModel", "Mode", "modes", "freqresp",
    "delayed_linearization", "DelayedLinearization", "approximate",
] + list(_LAZY))

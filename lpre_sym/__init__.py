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

Every public name is a function or a class (``help(ls.simulate)`` shows the
function); the modules that define them live in the subpackages below
(``lpre_sym.run.simulate``, …), none of which shares a public name. Heavier
parts load on first use (PEP 562), so ``import lpre_sym`` stays fast.

=============  ==========================================================================
subpackage     layer (imports point down this list only)
=============  ==========================================================================
``core``       validation, io, the memo rule, linear algebra, Newton, kernels, compiler
``model``      the DSL, the frozen system, model files, the element library
``delays``     approximants (paper 1) and their graph-level replacement
``integrate``  methods as data and objects (paper 2), regions, steppers, the DDE history
``plots``      figures only
``results``    what the user gets back: transients, sweeps, mode tables, responses
``analysis``   steady states, linear models, exact spectra, certificates, margins, ``auto``
``export``     C code, the JIT, FMUs
``run``        ``simulate``, ``sweep`` and their executors, the inflation check
=============  ==========================================================================
"""

from importlib import import_module as _import_module

from .errors import (ArgumentTypeError, CodegenOverwriteError, CodegenWriteError, CompilerError,  # noqa: F401
                     ConvergenceError, DelayError, ExecutorError, FmuOverwriteError, InputSamplingWarning, LpreError,
                     LpreWarning, MissingDependencyError, ModelError, ModelFileError, OutputExistsError,
                     SimulationError, SpecError, SpectrumError, StepChoiceError, StepSizeWarning,
                     StructuralSingularityError, UnbalancedModelError, UndeclaredSymbolError, UnknownNameError,
                     UnstableApproximantWarning, UntrustedCacheWarning, UsageError, OutputWriteError)
from .model import Component, Delay, Model, System, bundled_models, load_model  # noqa: F401

from .version import __version__  # noqa: F401

#: public name -> the module (under lpre_sym) that defines it; loaded on first use
_LAZY = {
    "approximant": "delays.approximants", "Approximant": "delays.approximants", "select": "delays.approximants",
    "error_table": "delays.approximants",
    "approximate": "analysis.auto", "AutoReport": "analysis.auto",
    "steady_state": "analysis.steady", "OperatingPoint": "results.operating_point",
    "linearize": "analysis.linear", "LinearModel": "analysis.linear",
    "delayed_linearization": "analysis.linear", "DelayedLinearization": "analysis.linear",
    "equilibrated": "analysis.equilibrate",
    "Mode": "results.modes", "ModeTable": "results.modes", "modes": "results.modes",
    "freqresp": "analysis.response", "frequency_response": "analysis.response",
    "FrequencyResponse": "results.response",
    "exact_spectrum": "analysis.spectrum", "characteristic_function": "analysis.spectrum",
    "stability": "analysis.certificate", "StabilityCertificate": "analysis.certificate",
    "continuation": "analysis.continuation", "stability_chart": "analysis.chart",
    "sensitivity": "analysis.sensitivity", "Branch": "results.branch", "BranchEvent": "results.branch",
    "StabilityChart": "results.chart", "Curve": "results.chart", "Region": "results.chart",
    "periodic_orbit": "analysis.periodic", "PeriodicOrbit": "results.orbit", "OrbitBranch": "results.orbit",
    "margins": "analysis.margins", "Margins": "analysis.margins",
    "method": "integrate.registry", "METHODS": "integrate.registry", "register_method": "integrate.registry",
    "ButcherTableau": "integrate.tableaux", "LinearMultistep": "integrate.linear_multistep",
    "step_advice": "integrate.regions", "StepAdvice": "integrate.regions", "stiffness": "integrate.regions",
    "spectral_bounds": "core.spectral", "SpectralBounds": "core.spectral",
    "rounding_limit": "integrate.regions", "stability_region": "integrate.regions",
    "accuracy_region": "integrate.regions", "methods_table": "integrate.regions",
    "explicit_step": "integrate.explicit", "build_stepper": "integrate.explicit", "Stepper": "integrate.explicit",
    "multistep_stepper": "integrate.multistep",
    "integrator": "integrate.integrators", "Integrator": "integrate.integrators",
    "steps": "integrate.piecewise", "Steps": "integrate.piecewise",
    "simulate": "run.simulate", "SimulationResult": "results.transient", "inflation_check": "run.inflation",
    "sweep": "run.sweep", "sweep_cli_args": "run.sweep", "SweepResult": "results.sweep",
    "codegen": "export.c.generate", "jit_stepper": "export.jit", "JitStepper": "export.jit",
    "fmu": "export.fmu.build",
    "plot_regions": "plots", "plot_delta_f": "plots", "plot_freqresp": "plots", "savefig_atomic": "plots",
    "plot_bode": "plots", "plot_nyquist": "plots", "plot_transient": "plots", "plot_sweep": "plots",
}
_RENAMED = {"register_method": "register"}   # public name -> its name in the defining module


def __getattr__(name):
    where = _LAZY.get(name)
    if where is None:
        raise AttributeError(f"module 'lpre_sym' has no attribute {name!r}")
    value = getattr(_import_module(f".{where}", __name__), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = sorted([
    "LpreError", "ModelError", "UnbalancedModelError", "StructuralSingularityError", "UndeclaredSymbolError",
    "DelayError", "SpecError", "ModelFileError", "ConvergenceError", "SimulationError", "SpectrumError",
    "CompilerError", "LpreWarning", "UnstableApproximantWarning", "StepSizeWarning", "InputSamplingWarning",
    "MissingDependencyError", "ArgumentTypeError", "ExecutorError", "OutputExistsError", "UnknownNameError",
    "CodegenOverwriteError", "CodegenWriteError", "FmuOverwriteError", "UsageError", "StepChoiceError",
    "OutputWriteError", "UntrustedCacheWarning",
    "Model", "Component", "System", "Delay", "load_model", "bundled_models",
] + list(_LAZY))

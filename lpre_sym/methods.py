"""Paper 2's integration methods and their regions, under the import path of earlier versions.

``from lpre_sym.methods import stability_region`` keeps working; the methods
live in :mod:`lpre_sym.integrate` (data in ``tableaux`` / ``linear_multistep``,
the registry in ``registry``, the regions and step advice in ``regions``),
and every name is also ``lpre_sym.NAME``.
"""

from .integrate.explicit import StepResult, explicit_step
from .integrate.linear_multistep import LinearMultistep
from .integrate.registry import METHODS, method, method_names, runge_kutta_names
from .integrate.regions import (ROUNDING_ERROR, RoundingCheck, StepAdvice, StepCheck, accuracy_region,
                                boundary_along_ray, intervals_along_ray, methods_table, rounding_limit, stability_region,
                                step_advice, stiffness)
from .integrate.tableaux import ORDER_CONDITIONS, ButcherTableau

__all__ = ["ButcherTableau", "LinearMultistep", "METHODS", "method", "method_names", "runge_kutta_names",
           "explicit_step", "StepResult", "stability_region", "accuracy_region", "boundary_along_ray",
           "intervals_along_ray", "StepAdvice", "StepCheck", "RoundingCheck", "step_advice", "stiffness",
           "rounding_limit", "methods_table", "ORDER_CONDITIONS", "ROUNDING_ERROR"]

"""Models: the DSL, the frozen system, model files and the element library.

=================  ========================================================================================
module             concept
=================  ========================================================================================
``dsl``            :class:`Model`, :class:`Component`: declare, then freeze with named errors
``system``         :class:`System`: the frozen vector form, with the one memo rule
``loading``        :func:`load_model`, :func:`bundled_models`: model files and the bundled models
``elements``       lumped elements of feed systems, gas paths and turbomachines, their parameters checked
``controllers``    the hydromechanical controllers' elements (re-exported by ``elements``)
``units``          units of ports and parameters, compared (pint when installed) and converted on request
=================  ========================================================================================
"""

from .dsl import Component, Delay, Description, Model, as_system
from .dsl import _suggest  # noqa: F401 - model files written for earlier versions import it from here
from .loading import bundled_models, load_model
from .system import System

__all__ = ["Model", "Component", "System", "Delay", "Description", "load_model", "bundled_models", "as_system"]

"""The element library under its public import path: ``from lpre_sym import elements``.

Lumped elements of feed systems, gas paths, turbomachines and hydromechanical
controllers, written once as functions of a :class:`lpre_sym.Component`; the
bundled models are built from them. Defined in :mod:`lpre_sym.model.elements`.
"""

from .model.elements import *  # noqa: F401,F403 - the library's public names
from .model.elements import __all__  # noqa: F401

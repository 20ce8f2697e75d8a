"""lpre_sym: low-frequency dynamics of propulsion systems on CasADi."""
from .errors import *  # noqa: F401,F403
from .model import Model, Component, load_model, bundled_models  # noqa: F401

__version__ = "0.1.0"

"""lpre_sym: low-frequency dynamics of propulsion systems on CasADi."""
from .errors import *  # noqa: F401,F403
from .model import Model, Component, load_model, bundled_models  # noqa: F401

__version__ = "0.1.0"
from .steady import steady_state, OperatingPoint  # noqa: F401
from .linear import (linearize, LinearModel, Mode, modes, freqresp,  # noqa: F401
                     delayed_linearization, DelayedLinearization)

"""eha_design: design, verify and export the controller of an electro-hydrostatic actuator.

The modules follow the flow of a design: :mod:`params` (physical parameters, model files) →
:mod:`plant` (symbolic 5-state model, derived third-order form) → :mod:`laws` and
:mod:`observer` (DV-SMC, SMC, ESO derived symbolically) → :mod:`stability` (Routh–Hurwitz,
Lyapunov) → :mod:`export` (Python and C) → :mod:`simulate` (CasADi closed loop) →
:mod:`metrics` → :mod:`tuning` (cascade PID) and :mod:`optimise` (gain optimisation) →
:mod:`plots` and :mod:`study` (the paper study).
"""

from . import _moved
from ._version import __version__
from .errors import DesignError, EhaDesignError, ParameterError, SimulationError
from .model.params import DEFAULT_MODEL, Model, load_model

_moved.install()

__all__ = [
    "__version__",
    "DEFAULT_MODEL",
    "DesignError",
    "EhaDesignError",
    "Model",
    "ParameterError",
    "SimulationError",
    "load_model",
]

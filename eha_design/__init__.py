"""eha_design: design, verify and export the controller of an electro-hydrostatic actuator.

The subpackages follow the flow of a design:

1. :mod:`~eha_design.model`: physical parameters and model files → the symbolic 5-state plant
   and its third-order form → derived quantities and plausibility;
2. :mod:`~eha_design.controller`: the gains of every loop (:class:`Design`), sliding surfaces
   and laws (SMC, DV-SMC, sampled-data), the extended state observer;
3. :mod:`~eha_design.verify`: Routh–Hurwitz, Lyapunov, every check of a design
   (:func:`check_design`), the paper's printed equations against the derivation;
4. :mod:`~eha_design.codegen`: the laws and the ESO as Python and C99; compiled C, cached;
5. :mod:`~eha_design.sim`: the sampled closed loop (:func:`simulate`, :func:`simulate_batch`)
   → :class:`SimResult`, metrics and plots;
6. :mod:`~eha_design.tuning`: cascade PID tuning and the default design (:func:`design_for`);
7. :mod:`~eha_design.optimise`: gain optimisation through the closed loop;
8. :mod:`~eha_design.study`: the paper's study and its report; :mod:`~eha_design.cli`: the
   ``eha-design`` command.

Beside them: :mod:`~eha_design.errors` (one exception class per kind of mistake),
:mod:`~eha_design.choices` (the named options: controllers, laws, ...),
:mod:`~eha_design.validate` (the checks of user input).

The everyday names are importable from here and loaded on first use (``import eha_design``
stays fast):

>>> from eha_design import load_model, design_for, simulate
>>> model = load_model("wang2021")
>>> res = simulate(model, "pid", 0.01, duration=0.2, backend="casadi")
>>> res.x.shape
(41,)
"""

from __future__ import annotations

import importlib

from . import _moved
from ._version import __version__
from .errors import (
    ChoiceError,
    DesignError,
    EhaDesignError,
    IncompleteDesignError,
    ParameterError,
    SimulationError,
)

_moved.install()

#: Lazily exported name -> the module that defines it (a subpackage: the name is the module).
_LAZY = {
    "DEFAULT_MODEL": "eha_design.model.params",
    "Model": "eha_design.model.params",
    "load_model": "eha_design.model.params",
    "Design": "eha_design.controller.design",
    "load_design": "eha_design.controller.design",
    "check_design": "eha_design.verify.checks",
    "simulate": "eha_design.sim.run",
    "simulate_batch": "eha_design.sim.run",
    "SimResult": "eha_design.sim.results",
    "BatchResult": "eha_design.sim.results",
    "design_for": "eha_design.tuning.resolve",
    "default_design": "eha_design.tuning.defaults",
    "tuning": "eha_design.tuning",
    "optimise": "eha_design.optimise",
}

__all__ = [
    "__version__",
    "ChoiceError",
    "DesignError",
    "EhaDesignError",
    "IncompleteDesignError",
    "ParameterError",
    "SimulationError",
    *_LAZY,
]


def __getattr__(name: str):
    """The names of :data:`_LAZY`, imported on first use."""
    source = _LAZY.get(name)
    if source is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = importlib.import_module(source)
    return module if source == f"{__name__}.{name}" else getattr(module, name)


def __dir__():
    return sorted({*globals(), *_LAZY})

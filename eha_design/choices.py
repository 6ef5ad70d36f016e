"""The named options of the toolkit, each defined once: controllers, laws, reaching laws, observer
variants and gain placements, simulation backends.

Every option is a :class:`enum.StrEnum`, so a member *is* its string (``Controller.SMC ==
"smc"``, ``json.dumps`` writes ``"smc"``) and every function keeps accepting plain strings.
:meth:`Choice.parse` turns user input into a member or raises
:class:`~eha_design.errors.ChoiceError` naming the option, the allowed values and the value
received.

To add a controller (or any option): add one member to its class below; the CLI choices, the
error messages and the tuples of allowed names (``sim.graph.CONTROLLERS``) follow from it.

Examples
--------
>>> Controller.parse("dvsmc", "controller") is Controller.DVSMC
True
>>> Controller.values()
('pid', 'smc', 'dvsmc', 'open-loop')
>>> Backend.parse("gpu", "backend")
Traceback (most recent call last):
...
eha_design.errors.ChoiceError: backend must be one of ('c', 'casadi', 'reference'); received 'gpu'
"""

from __future__ import annotations

from enum import StrEnum
from functools import cache
from typing import Any, Self

from .errors import ChoiceError
from .validate import choice, choice_error

__all__ = [
    "Backend",
    "Choice",
    "Controller",
    "Law",
    "ObserverVariant",
    "Placement",
    "Reaching",
]


class Choice(StrEnum):
    """Base class of the options: a string enum with parsing and the list of values."""

    @classmethod
    @cache  # per class: the members never change, and options are checked on every run
    def values(cls) -> tuple[str, ...]:
        """The allowed values, in definition order."""
        return tuple(m.value for m in cls)

    @classmethod
    def parse(cls, value: Any, where: str) -> Self:
        """``value`` as a member; else :class:`ChoiceError` naming ``where`` and the values."""
        return cls(choice(where, value, cls))

    @classmethod
    def error(cls, where: str, value: Any) -> ChoiceError:
        """The :class:`ChoiceError` for a ``value`` that is none of the members."""
        return choice_error(where, value, cls.values())


class Controller(Choice):
    """The position controllers of the closed loop (``simulate(model, controller, ...)``)."""

    PID = "pid"  #: the three-loop PID cascade (baseline)
    SMC = "smc"  #: classical sliding mode control with the ESO
    DVSMC = "dvsmc"  #: damping-variable sliding mode control with the ESO (the paper's)
    OPEN_LOOP = "open-loop"  #: the motor voltage given by the reference (no controller)


class Law(Choice):
    """How the SMC / DV-SMC law is evaluated at the samples."""

    CONTINUOUS = "continuous"  #: the continuous-time law at the sample instants
    PRINTED = "printed"  #: the law as printed in the paper (Eq. 14 / Eq. 21)
    SAMPLED = "sampled"  #: the sampled-data law on the ZOH reduced model (with the ESO)
    CASCADE = "cascade"  #: the sampled-data law on the ZOH cascade model, with its Kalman filter


class Reaching(Choice):
    """The reaching law of the sliding variable."""

    SIGN = "sign"  #: sigma' = -epsilon sign(sigma)
    SAT = "sat"  #: sigma' = -epsilon sat(sigma / phi)
    EXPONENTIAL = "exponential"  #: sigma' = -epsilon sat(sigma / phi) - k_exp sigma


class ObserverVariant(Choice):
    """The extended state observer's model."""

    MODEL = "model"  #: model-assisted: uses g3, A1..A3 of the reduced model
    INTEGRATOR = "integrator"  #: a bare chain of integrators


class Placement(Choice):
    """How the ESO gains follow from its bandwidth omega0."""

    BASE = "base"  #: l = [4, 6, 4, 1] omega0^i (the default)
    ERROR = "error"  #: every estimation-error pole at -omega0 (depends on the model variant)


class Backend(Choice):
    """How the closed loop is rolled over the horizon."""

    C = "c"  #: the CasADi graph compiled to C (fast; needs a C compiler)
    CASADI = "casadi"  #: the same graph on CasADi's virtual machine
    REFERENCE = "reference"  #: SciPy solve_ivp of the same equations (slow; for checking)

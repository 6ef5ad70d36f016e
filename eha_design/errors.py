"""Exceptions raised by eha_design, each naming the offending item and the reason.

One class per kind of mistake: a bad value of a physical parameter or of an input
(:class:`ParameterError`), a design that cannot work (:class:`DesignError`, with
:class:`IncompleteDesignError` for a design file that lacks a block), an option that is not one
of its allowed names (:class:`ChoiceError`), a run that failed (:class:`SimulationError`).
"""

__all__ = [
    "ChoiceError",
    "DesignError",
    "EhaDesignError",
    "IncompleteDesignError",
    "ParameterError",
    "SimulationError",
]


class EhaDesignError(Exception):
    """Base class of every error raised on purpose by eha_design."""


class ParameterError(EhaDesignError, ValueError):
    """A physical parameter or a model file is missing, malformed or out of range."""


class DesignError(EhaDesignError, ValueError):
    """A controller or observer design violates a stability or feasibility condition."""


class IncompleteDesignError(DesignError):
    """A design file lacks a block that a default design can supply."""


class SimulationError(EhaDesignError, RuntimeError):
    """A simulation diverged, produced NaN or left the physical envelope."""


class ChoiceError(ParameterError, DesignError):
    """A named option (controller, law, reaching law, observer variant, backend, ...) is not one
    of its allowed values (:mod:`eha_design.choices`).

    It is both a :class:`ParameterError` and a :class:`DesignError` so that code catching either
    (as 0.1.0 raised one or the other, depending on the option) keeps working.
    """

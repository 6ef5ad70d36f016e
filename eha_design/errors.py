"""Exceptions raised by eha_design, each naming the offending item and the reason."""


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

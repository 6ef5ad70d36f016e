"""The design to use for a model: a design file, the model's ``[design]`` section, or the default.

It sits in :mod:`eha_design.tuning` because the fallback is the tuned default design
(:func:`~eha_design.tuning.defaults.default_design`); :mod:`eha_design.controller.design` holds
only the design's data and its TOML form.
"""

from __future__ import annotations

from pathlib import Path

from ..controller.design import Design, design_from_dict, load_design
from ..errors import DesignError, IncompleteDesignError
from .defaults import default_design

__all__ = ["design_for"]


def design_for(model, design_path: str | Path | None = None, *,
               computation_delay: float | None = None) -> Design:
    """The design to use for ``model``: a design file, else the model's ``[design]`` section,
    else the default design computed from the model by :func:`eha_design.tuning.default_design`.

    Sections given only partly are completed from the computed default, computed at the
    section's own ``sample_time``, ``feedback_filter_hz`` and ``computation_delay`` when it
    states them (the loops, the surface and the observer of a 100 Hz controller are not those
    of a 200 Hz one). ``computation_delay`` [s]: the model's design (its section, or the
    default) for a controller whose command reaches the drive that long after the sample
    (overrides the section's; not with a design file, which states its own).
    """
    if computation_delay is not None:
        if design_path is not None:
            raise DesignError("design_for: a design file states its own computation_delay; "
                              "give either the file or computation_delay")
        section = {**dict(model.extra.get("design", {})),
                   "computation_delay": computation_delay}
        return _at_own_rate(model, lambda base: design_from_dict(section, base=base))
    if design_path is not None:
        try:  # a complete design file needs no default design (computing one takes seconds)
            return load_design(design_path)
        except IncompleteDesignError:
            return _at_own_rate(model, lambda base: load_design(design_path, base=base))
    if "design" in model.extra:
        return _at_own_rate(model, lambda base: design_from_dict(model.extra["design"],
                                                                 base=base))
    return default_design(model)


def _at_own_rate(model, complete) -> Design:
    """``complete(base)`` with ``base`` the default design at the rate the result states
    (the first pass, on the 200 Hz default, also validates the section)."""
    first = complete(default_design(model))
    base = default_design(model, first.sample_time, first.feedback_filter_hz,
                          first.computation_delay)
    return first if base is default_design(model) else complete(base)

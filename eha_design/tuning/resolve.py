"""The design to use for a model: a design file, the model's ``[design]`` section, or the default.

It sits in :mod:`eha_design.tuning` because the fallback is the tuned default design
(:func:`~eha_design.tuning.defaults.default_design`); :mod:`eha_design.controller.design` holds
only the design's data and its TOML form.
"""

from __future__ import annotations

from pathlib import Path

from ..controller.design import Design, design_from_dict, load_design
from ..errors import IncompleteDesignError
from .defaults import default_design

__all__ = ["design_for"]


def design_for(model, design_path: str | Path | None = None) -> Design:
    """The design to use for ``model``: a design file, else the model's ``[design]`` section,
    else the default design computed from the model by :func:`eha_design.tuning.default_design`.

    Sections given only partly are completed from the computed default.
    """
    if design_path is not None:
        try:  # a complete design file needs no default design (computing one takes seconds)
            return load_design(design_path)
        except IncompleteDesignError:
            return load_design(design_path, base=default_design(model))
    if "design" in model.extra:
        return design_from_dict(model.extra["design"], base=default_design(model))
    return default_design(model)

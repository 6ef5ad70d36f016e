"""Frequency-domain tuning of the cascade PID loops (python-control) and the default design.

The flow: loop plants from the linearised 5-state model (:mod:`.plants`) -> analytic PI/PID
gains at a target crossover and phase margin (:mod:`.pid`) -> the cascade tuned innermost
first with separation and saturation checks, every loop verified with
:func:`control.stability_margins` (:mod:`.cascade`) -> the default :class:`~eha_design.design.
Design` of a model, outer SMC/DV-SMC and ESO gains included (:mod:`.defaults`).

Examples
--------
>>> from eha_design.params import load_model
>>> from eha_design.tuning import tune_cascade
>>> t = tune_cascade(load_model("wang2021"))
>>> sorted(t.to_dict()["current"])[:3]
['anti_windup', 'bandwidth_rad_s', 'crossover_rad_s']
"""

import importlib

#: Public name -> submodule. Loaded on first use (PEP 562): python-control, which the tuning
#: needs, takes about a second to import, and ``design_for`` with a cached default design
#: (the command line's usual path) needs none of it.
_WHERE = {
    **dict.fromkeys(("CROSSOVER_RTOL", "LOOP_NAMES", "PM_ATOL_DEG", "CascadeTargets",
                     "CascadeTuning", "LoopTarget", "LoopTuning", "tune_cascade"), "cascade"),
    **dict.fromkeys(("default_design", "default_outer_gains", "design_from_tuning"),
                    "defaults"),
    **dict.fromkeys(("GM_INFINITE", "PADE_ORDER", "InfeasibleTarget", "controller_tf",
                     "loop_margins", "tune_pi", "tune_pid"), "pid"),
    **dict.fromkeys(("closed_current_loop", "closed_speed_loop", "current_loop_plant",
                     "feedback_filter", "position_loop_plant", "speed_loop_plant"), "plants"),
    "design_for": "resolve",
}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_WHERE])


__all__ = [
    "CROSSOVER_RTOL",
    "GM_INFINITE",
    "LOOP_NAMES",
    "PADE_ORDER",
    "PM_ATOL_DEG",
    "CascadeTargets",
    "CascadeTuning",
    "InfeasibleTarget",
    "LoopTarget",
    "LoopTuning",
    "closed_current_loop",
    "closed_speed_loop",
    "controller_tf",
    "current_loop_plant",
    "default_design",
    "default_outer_gains",
    "design_for",
    "design_from_tuning",
    "feedback_filter",
    "loop_margins",
    "position_loop_plant",
    "speed_loop_plant",
    "tune_cascade",
    "tune_pi",
    "tune_pid",
]

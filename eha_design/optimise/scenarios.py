"""Scenario sizes, horizon and NLP substeps of the optimiser, from the model's own scales.

Nothing here is a number that worked on one model: each default follows from the stroke, the
rated speed, the design's outer-loop bandwidth and the fastest mode of the continuous part.

- :func:`step_sizes`: the step scenarios [m]: ``config.steps`` when given explicitly (absolute
  metres, e.g. the paper's 5/15/50 mm), else ``config.step_fractions`` (default 5, 15 and 50 %)
  of ``model.cylinder.stroke``.
- :func:`horizon_for`: ``config.horizon`` when given, else the rule
  ``T = max|S| / v_rated + SETTLE_PERIODS / omega_n`` (:data:`SETTLE_PERIODS`).
- :func:`nlp_substeps`: ``config.n_sub`` when given (checked for RK4 stability), else the
  simulator's substep rule from the fastest continuous mode
  (:func:`eha_design.sim.run.substeps_for`) at the bound :data:`NLP_STEP_BOUND`.

Examples
--------
>>> from eha_design.model.params import load_model
>>> from eha_design.optimise import OptimiseConfig
>>> m = load_model("compact_eha")                  # 60 mm stroke
>>> [round(s * 1e3, 3) for s in step_sizes(m, OptimiseConfig())]
[3.0, 9.0, 30.0]
"""

from __future__ import annotations

import math

from ..controller.design import Design
from ..errors import ParameterError
from ..model.params import Model
from ..sim.run import check_substeps, substeps_for

__all__ = [
    "NLP_STEP_BOUND",
    "SETTLE_PERIODS",
    "horizon_for",
    "nlp_substeps",
    "step_sizes",
]

#: Surface time constants ``1/omega_n`` the horizon allows after the travel at rated speed.
#: A critically damped surface ``s^2 + 2 omega_n s + omega_n^2`` (DV-SMC at e = 0 with
#: xi_max = 1) enters the 1 % band at ``6.6/omega_n``, the SMC surface at xi = 0.707 at
#: ``6.5/omega_n``; 12 leaves about as long again for the reaching phase and the observer.
SETTLE_PERIODS = 12.0
#: Bound on ``|lambda_max| h`` of the NLP's RK4 substeps (:func:`nlp_substeps`): RK4 is stable
#: up to 2.6 in every left-half-plane direction (:data:`eha_design.sim.run.RK4_STABILITY_RADIUS`);
#: 2 keeps a margin of 1.3 and halves the substeps of the true loop's bound 1 (the NLP's cost
#: and derivatives scale with them). The optimised design is re-checked on the true loop
#: (:func:`eha_design.optimise.solve.recheck`, the simulator's own substeps), and the position
#: difference between the two is reported (``smoothing_gap``).
NLP_STEP_BOUND = 2.0


def step_sizes(model: Model, config) -> tuple[float, ...]:
    """The step scenarios [m] (signed: negative retracts): ``config.steps`` if set, else
    ``config.step_fractions`` times the stroke."""
    if config.steps is not None:
        return tuple(config.steps)
    return tuple(f * model.cylinder.stroke for f in config.step_fractions)


def horizon_for(model: Model, design: Design, controller: str, steps) -> float:
    """Simulated time [s] of each step scenario, by the rule of the module docstring.

    ``T = max|S| / v_rated + SETTLE_PERIODS / omega_n`` with ``v_rated = model.ratings.speed``
    [m/s] (the travel of the largest step at the rated speed) and ``omega_n`` [rad/s] the
    surface bandwidth of the design's ``controller`` block, rounded up to whole samples.

    Examples
    --------
    >>> from eha_design.model.params import load_model
    >>> from eha_design.tuning.defaults import paper_design
    >>> m = load_model("wang2021")                  # 0.3 m/s rated, omega_n = 20 rad/s
    >>> round(horizon_for(m, paper_design(m), "dvsmc", [0.005, 0.015, 0.05]), 3)
    0.77
    """
    omega_n = float(getattr(design, controller).omega_n)
    v = float(model.ratings.speed)
    if not (math.isfinite(omega_n) and omega_n > 0):
        raise ParameterError(f"design.{controller}.omega_n must be > 0 rad/s to derive the "
                             f"optimiser's horizon; received {omega_n!r}")
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"ratings.speed must be > 0 m/s to derive the optimiser's horizon "
                             f"(or set optimise.horizon); received {v!r}")
    travel = max((abs(s) for s in steps), default=0.0) / v
    T = travel + SETTLE_PERIODS / omega_n
    Ts = design.sample_time
    return math.ceil(T / Ts - 1e-9) * Ts


def nlp_substeps(models, design: Design, requested: int | None = None) -> int:
    """RK4 substeps per sample in the NLP: the simulator's rule
    :func:`eha_design.sim.run.substeps_for` at the looser bound :data:`NLP_STEP_BOUND` (the
    largest count over ``models``), or ``requested`` validated by
    :func:`eha_design.sim.run.check_substeps` (stable for RK4 on every model).

    Raises
    ------
    ParameterError
        If ``requested`` is not an integer in range or too few for RK4 to stay stable on one
        of ``models`` (the NLP's rollout would diverge to NaN).
    """
    if requested is None:
        return max(substeps_for(m, design, bound=NLP_STEP_BOUND) for m in models)
    for m in models:
        check_substeps(requested, m, design)
    return int(requested)

"""Scenario sizes, horizon and NLP substeps of the optimiser, from the model's own scales.

Nothing here is a number that worked on one model: each default follows from the stroke, the
rated speed, the design's outer-loop bandwidth and the fastest mode of the continuous part.

- :func:`step_sizes`: the step scenarios [m]: ``config.steps`` when given explicitly (absolute
  metres, e.g. the paper's 5/15/50 mm), else ``config.step_fractions`` (default 5, 15 and 50 %)
  of ``model.cylinder.stroke``.
- :func:`horizon_for`: ``config.horizon`` when given, else the rule
  ``T = max|S| / v_rated + SETTLE_PERIODS / omega_n`` (:data:`SETTLE_PERIODS`).
- :func:`nlp_substeps`: ``config.n_sub`` when given (checked against the stability bound), else
  the smallest RK4 substep count that keeps the fastest continuous mode inside RK4's stability
  region with margin (:data:`RK4_STEP_LIMIT`).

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

import control
import numpy as np

from ..controller.design import Design
from ..errors import ParameterError
from ..model.params import Model
from ..sim.run import DEFAULT_SUBSTEPS, _inner_updates
from ..tuning.plants import closed_speed_loop, feedback_filter

#: Surface time constants ``1/omega_n`` the horizon allows after the travel at rated speed.
#: A critically damped surface ``s^2 + 2 omega_n s + omega_n^2`` (DV-SMC at e = 0 with
#: xi_max = 1) enters the 1 % band at ``6.6/omega_n``, the SMC surface at xi = 0.707 at
#: ``6.5/omega_n``; 12 leaves about as long again for the reaching phase and the observer.
SETTLE_PERIODS = 12.0
#: Largest ``h |lambda|`` allowed in the NLP's RK4 substeps: RK4 is stable on the negative real
#: axis up to 2.785 and on the imaginary axis up to 2.828; 2.0 keeps every mode of the linearised
#: continuous part well inside (``h = Ts / n_sub``). Accuracy is not promised by this bound: the
#: optimised design is re-checked on the true loop (:func:`eha_design.optimise.solve.recheck`).
RK4_STEP_LIMIT = 2.0
#: ``h |lambda|`` of the true-loop re-simulation: wang2021's fastest mode (1878 rad/s) at the
#: simulator's default 10 substeps has h |lambda| = 0.94 and stays within 0.155 um of the LSODA
#: reference (benchmarks/README.md); a faster model gets more substeps at the same h |lambda|.
TRUE_STEP_LIMIT = 0.94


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
    >>> from eha_design.tuning.resolve import design_for
    >>> m = load_model("wang2021")                  # 0.3 m/s rated, omega_n = 20 rad/s
    >>> round(horizon_for(m, design_for(m), "dvsmc", [0.005, 0.015, 0.05]), 3)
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


def fastest_mode(models, design: Design) -> float:
    """Largest ``|lambda|`` [rad/s] of the linearised continuous part over ``models``: the plant
    (motor, pump, cylinder, load) with the design's speed and current PI loops closed
    (:func:`eha_design.tuning.plants.closed_speed_loop`); the feedback filter (40 Hz) and the
    ESO (advanced exactly) are slower or not integrated by RK4."""
    lam = 0.0
    for m in models:
        sys = closed_speed_loop(m, design.current_loop, design.speed_loop)
        lam = max(lam, float(np.max(np.abs(control.poles(sys)))))
    if design.feedback_filter_hz:
        lam = max(lam, float(np.max(np.abs(control.poles(feedback_filter(
            design.feedback_filter_hz))))))
    return lam


def true_substeps(models, design: Design) -> int | None:
    """RK4 substeps of the true-loop re-simulation: None (the simulator's default, 10) unless
    the fastest mode needs more for ``h |lambda| <=`` :data:`TRUE_STEP_LIMIT`."""
    n = _substeps(fastest_mode(models, design), design, TRUE_STEP_LIMIT)
    return None if n <= DEFAULT_SUBSTEPS else n


def _substeps(lam: float, design: Design, limit: float) -> int:
    """Smallest ``n`` with ``(Ts/n) lam <= limit``, a multiple of the drive-loop updates."""
    n = max(1, math.ceil(design.sample_time * lam / limit - 1e-12))
    for m in _inner_updates(design).values():
        if m:  # discrete drive loops update on whole substeps
            n = math.ceil(n / m) * m
    return n


def nlp_substeps(models, design: Design, requested: int | None = None) -> int:
    """RK4 substeps per sample in the NLP: the smallest ``n`` with ``(Ts/n) |lambda|max <=``
    :data:`RK4_STEP_LIMIT` over ``models`` (:func:`fastest_mode`), or ``requested`` after
    checking it against that bound.

    Raises
    ------
    ParameterError
        If ``requested`` is below the bound (the NLP's rollout would diverge to NaN).
    """
    lam = fastest_mode(models, design)
    Ts = design.sample_time
    need = _substeps(lam, design, RK4_STEP_LIMIT)
    if requested is None:
        return need
    if requested < need:
        raise ParameterError(
            f"optimise.n_sub must be >= {need} for this model: its fastest continuous mode "
            f"|lambda| = {lam:.4g} rad/s needs (Ts/n_sub) |lambda| <= {RK4_STEP_LIMIT:g} with "
            f"Ts = {Ts:g} s; received {requested!r}")
    return int(requested)

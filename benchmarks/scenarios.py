"""Scenarios relative to a model's stroke, rated speed and load, and horizons from its time scales.

Shared by ``bench_controllers.py`` and ``bench_substeps.py``. Rules (SI units):

* position-loop bandwidth ``w_c = kp_position * Dp / A`` [rad/s]: the default PID's crossover
  (its proportional gain times the pump-to-piston gain; 12.3-52.4 rad/s over the shipped models
  with the 2-DOF PI), or ``2 pi ratings.bandwidth_hz`` for a design without a position kp;
* steps of 5, 15 and 50 % of the stroke from 0; horizon ``2 s / v_rated + 40 / w_c``: twice
  the travel at the rated speed plus 40 loop time constants to settle (2 s at 20 rad/s, the
  paper's run length);
* sine of amplitude 10 % of the stroke about mid-stroke, at ``w = v_rated / (2 A)`` (peak
  speed half the rated speed); horizon 3 periods + ``10 / w_c``;
* load step of +50 % of the model's load force FL while holding mid-stroke, at
  ``t1 = 5 / w_c``; horizon ``t1 + 40 / w_c``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from eha_design.sim.references import Sine, Step
from eha_design.tuning.resolve import design_for

#: Step heights as fractions of the stroke.
STEP_FRACTIONS = (0.05, 0.15, 0.5)
#: Sine amplitude as a fraction of the stroke; its peak speed as a fraction of the rated speed.
SINE_FRACTION, SINE_SPEED_FRACTION = 0.1, 0.5
#: Load step: FL -> (1 + LOAD_STEP) FL.
LOAD_STEP = 0.5
#: Settling allowance in position-loop time constants 1 / w_c.
SETTLE_TIME_CONSTANTS = 40.0


@dataclass(frozen=True)
class Scenario:
    """One run: ``simulate(model, controller, reference, duration, design, **options)``."""

    name: str
    kind: str                     # "step", "sine" or "load"
    reference: object
    duration: float               # [s]
    options: dict = field(default_factory=dict)
    target: float = 0.0           # final position of a step / the held position [m]
    t_event: float = 0.0          # time of the load step [s]
    step_m: float = 0.0           # a retraction's step size [m] (0: target, a step from 0)


def position_bandwidth(model, design) -> float:
    """``w_c`` [rad/s] (module docstring)."""
    kp = design.position_loop.kp
    if kp > 0:
        return kp * model.pump.displacement / model.cylinder.area
    return 2 * math.pi * model.ratings.bandwidth_hz


def scenarios(model, design, retraction: bool = False) -> list[Scenario]:
    """The five scenarios of ``model`` (module docstring); with ``retraction``, three more:
    the steps mirrored, from rest at the stroke's far end down by 5/15/50 % of the stroke
    (kind ``"retraction"``: the load now aids the motion, and braking works against it)."""
    stroke, v = model.cylinder.stroke, model.ratings.speed
    tau = 1.0 / position_bandwidth(model, design)
    out = []
    for f in STEP_FRACTIONS:
        s = f * stroke
        out.append(Scenario(f"step{100 * f:g}%", "step", s,
                            2 * s / v + SETTLE_TIME_CONSTANTS * tau, target=s))
    amp = SINE_FRACTION * stroke
    w = SINE_SPEED_FRACTION * v / amp
    x0 = 0.5 * stroke - amp
    out.append(Scenario("sine", "sine", Sine(amp, w / (2 * math.pi)),
                        3 * 2 * math.pi / w + 10 * tau, {"x0": x0}, target=0.5 * stroke))
    t1 = 5 * tau
    fl = model.load.force
    hold = 0.5 * stroke
    out.append(Scenario("load+50%", "load", hold, t1 + SETTLE_TIME_CONSTANTS * tau,
                        {"x0": hold, "load": Step((1 + LOAD_STEP) * fl, t1, fl)},
                        target=hold, t_event=t1))
    if retraction:
        for f in STEP_FRACTIONS:
            s = f * stroke
            out.append(Scenario(f"ret{100 * f:g}%", "retraction", stroke - s,
                                2 * s / v + SETTLE_TIME_CONSTANTS * tau, {"x0": stroke},
                                target=stroke - s, step_m=s))
    return out


def design_at_delay(model, fraction: float | None):
    """The model's design (:func:`eha_design.tuning.resolve.design_for`), or, with ``fraction``
    [-] given, the same for a command that reaches the drive ``fraction`` of a sample after the
    sample instant (``Design.computation_delay = fraction * sample_time``)."""
    if fraction is None:
        return design_for(model)
    return design_for(model, computation_delay=float(fraction) * design_for(model).sample_time)

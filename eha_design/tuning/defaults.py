"""The default design of a model: the tuned cascade plus rule-based outer-loop gains.

Examples
--------
>>> from eha_design.params import load_model
>>> d = default_design(load_model("wang2021"))
>>> d.observer.omega0, d.dvsmc.omega_n
(80.0, 20.0)
"""

from __future__ import annotations

import math
from typing import Any

from ..design import Design, DVSMCGains, ObserverGains, SMCGains
from ..params import Model
from .cascade import CascadeTuning, tune_cascade

__all__ = ["default_design", "default_outer_gains", "design_from_tuning"]


def default_outer_gains(speed_crossover: float, sample_time: float, filter_hz: float,
                        stroke: float, min_separation: float = 5.0) -> dict[str, Any]:
    """Defaults of the outer SMC / DV-SMC and ESO, consistent with the inner loops and Ts.

    Rules (each a bound the outer loop must respect; the smallest wins):

    * ESO bandwidth ``omega0 = min(0.4/Ts, 2 pi f_filter/3)``: the observer sees the position
      only at the samples (held between them) and through the feedback filter, whose phase
      lag it does not model; its four poles at -omega0 must therefore stay slow against the
      sample rate (``omega0 Ts = 0.4``, well below 1) and below the filter cut-off (at 80
      rad/s the 40 Hz filter lags 26 deg). 200 Hz, 40 Hz: omega0 = 80 rad/s.
    * Surface bandwidth ``omega_n = min(omega0/4, wc_speed/min_separation, 0.1 * 2 pi/Ts)``:
      slower than its state estimates, than the speed loop that must realise the motor-speed
      command u* (the law assumes omega = u*), and than the sample rate. 200 Hz: 20 rad/s.
      The ratio omega0/omega_n = 4 matters: in the sampled nonlinear simulation of wang2021
      (50/15/5 mm steps, ``eha_design.simulate``, casadi backend), ratio 4 at omega_n = 20
      and 25 rad/s gave SMC and DV-SMC overshoots <= 0.75 % settling in 0.35-0.64 s, ratio
      3.2 (25, 80) overshoots of 4-9 %, ratio 5 (20, 100) settling > 1.1 s.
    * Boundary layer: inside it ``sigma' = -(epsilon/phi) sigma``; ``epsilon/phi = 3 omega_n``
      puts that pole 3x faster than the surface, so sigma settles before e does. ``phi =
      omega_n^2 * e_phi`` with ``e_phi = 0.25 * stroke`` (25 mm for a 0.1 m stroke): steps up
      to a quarter of the stroke start inside the layer, so the law acts linearly; outside
      it sigma approaches at the constant rate epsilon (a 50 mm step: 17 ms to the layer).
      A thin layer would leave epsilon, the only drive of the reaching phase, far too small
      (measured with e_phi = 1 mm at omega_n = 15: epsilon/g3 = 0.8 rad/s of motor speed, and a
      50 mm step was 41 mm short after 2 s).
    * DV-SMC: ``xi_min = 0``, ``xi_max = 1`` (the paper's experiment, Section 5.2: xi moves
      from 0 at large errors to 1 at e = 0) and ``delta = 1 / e_ref^2`` with
      ``e_ref = 0.1 * stroke`` (10 mm for the 0.1 m stroke), so that xi = 0.5 at e = e_ref,
      0.04 at the start of a 50 mm step and 0.8 at 5 mm. (The paper's delta = 1 in SI would
      leave xi at xi_min + xi_max throughout, SPEC §3.) In the sampled nonlinear simulation of
      wang2021 (5/15/50 mm steps under 5 kN, 200 Hz, `python benchmarks/bench_defaults.py`)
      this gave no overshoot on any step, where xi_min = 0.3, xi_max = 0.7, delta = 4e5 1/m^2
      overshot 0.38 mm on 50 mm with the continuous law.
    * SMC: xi = 0.707 with the same omega_n, epsilon and phi.

    Parameters
    ----------
    speed_crossover : float
        Speed-loop crossover [rad/s].
    sample_time : float
        Outer-loop sample time Ts [s].
    filter_hz : float
        Feedback filter cut-off [Hz] (0: none).
    stroke : float
        Cylinder stroke [m].
    min_separation : float
        Bandwidth ratio required between nested loops.

    Returns
    -------
    dict
        ``omega0, omega_n, epsilon, phi, delta, xi_min, xi_max, xi`` (SI units).

    Examples
    --------
    >>> g = default_outer_gains(300.0, 0.005, 40.0, 0.1)
    >>> g["omega0"], g["omega_n"], round(g["delta"]), g["phi"], g["epsilon"]
    (80.0, 20.0, 10000, 10.0, 600.0)
    """
    bounds = [0.4 / sample_time]
    if filter_hz:
        bounds.append(2 * math.pi * filter_hz / 3)
    omega0 = _round(min(bounds))
    omega_n = _round(min(omega0 / 4.0, speed_crossover / min_separation,
                         0.2 * math.pi / sample_time))
    e_phi = 0.25 * stroke
    phi = _round(omega_n**2 * e_phi)
    epsilon = _round(3.0 * omega_n * phi)
    e_ref = 0.1 * stroke
    return {"omega0": omega0, "omega_n": omega_n, "epsilon": epsilon, "phi": phi,
            "delta": _round(1.0 / e_ref**2), "xi_min": 0.0, "xi_max": 1.0, "xi": 0.707}


def _round(x: float) -> float:
    """``x`` to 6 significant digits (so that 0.3/0.005 is written as 60, not 59.99999...)."""
    return float(f"{x:.6g}")


def design_from_tuning(model: Model, tuning: CascadeTuning) -> Design:
    """The complete :class:`Design` from a tuned cascade and :func:`default_outer_gains`."""
    t = tuning.targets
    ts = t.position.sample_time
    outer = default_outer_gains(tuning.loops["speed"].crossover_rad_s, ts, t.feedback_filter_hz,
                                model.cylinder.stroke, t.min_separation)
    summary = "; ".join(
        f"{n} {lp.target.structure.upper()} wc={lp.target.crossover_rad_s:.4g} rad/s "
        f"PM={lp.target.phase_margin_deg:.3g} deg"
        + (" (relaxed)" if lp.notes else "")
        for n, lp in tuning.loops.items()
    )
    return Design(
        dvsmc=DVSMCGains(omega_n=outer["omega_n"], xi_min=outer["xi_min"],
                         xi_max=outer["xi_max"], delta=outer["delta"],
                         epsilon=outer["epsilon"], phi=outer["phi"], reaching="sat"),
        smc=SMCGains(omega_n=outer["omega_n"], xi=outer["xi"], epsilon=outer["epsilon"],
                     phi=outer["phi"], reaching="sat"),
        observer=ObserverGains(omega0=outer["omega0"], variant="model"),
        position_loop=tuning.loops["position"].gains,
        speed_loop=tuning.loops["speed"].gains,
        current_loop=tuning.loops["current"].gains,
        sample_time=ts,
        feedback_filter_hz=t.feedback_filter_hz,
        source=f"tuning.default_design v1: {summary}; omega0={outer['omega0']:g} rad/s, "
               f"omega_n={outer['omega_n']:g} rad/s",
    )  # fmt: skip


_DEFAULT_CACHE: dict[tuple, Design] = {}


def _model_key(model: Model) -> tuple:
    return tuple((s, tuple(sorted(d.items()))) for s, d in model.to_dict().items())


def default_design(model: Model) -> Design:
    """The tuned default design of ``model`` (cached per parameter values).

    :func:`tune_cascade` with the default :class:`CascadeTargets`, completed by
    :func:`default_outer_gains`. Used by :func:`eha_design.design.design_for` when a model has
    no ``[design]`` section.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> d = default_design(load_model("wang2021"))
    >>> d.source.startswith("tuning.default_design v1")
    True
    """
    key = _model_key(model)
    if key not in _DEFAULT_CACHE:
        _DEFAULT_CACHE[key] = design_from_tuning(model, tune_cascade(model, adapt=True))
    return _DEFAULT_CACHE[key]


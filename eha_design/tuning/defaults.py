"""The default design of a model: the tuned cascade plus rule-based outer-loop gains.

The outer gains (:func:`default_outer_gains`) are the same for every model at a given sample
time and filter; what adapts the SMC / DV-SMC and its ESO to a plant whose hydraulic mode is
too fast for the sample rate is the controller's model (:func:`default_controller_model`, the
plant time-scaled so that its fastest mode is at most pi/(3 Ts), :func:`controller_time_scale`).

Examples
--------
>>> from eha_design.params import load_model
>>> d = paper_design(load_model("wang2021"))
>>> d.observer.omega0, d.dvsmc.omega_n
(80.0, 20.0)
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..controller.design import CascadeGains, Design, DVSMCGains, ObserverGains, SMCGains
from ..controller.numeric import model_coefficients
from ..diskcache import cached
from ..errors import DesignError
from ..model.numeric import equilibrium
from ..model.params import Model
from ..validate import number

if TYPE_CHECKING:
    from .cascade import CascadeTargets, CascadeTuning

__all__ = ["CASCADE_DELAY_MARGIN_TARGET", "CASCADE_DELAY_PRODUCT", "CASCADE_HORIZONS",
           "CASCADE_HYDRAULIC_FRACTION", "CASCADE_LOAD_TOLERANCE", "CASCADE_MS_TARGET",
           "CASCADE_RESIDUAL_DAMPING", "CONTROLLER_MODE_FRACTION", "SURFACE_SETTLING_PRODUCT",
           "braking_tradeoff",
           "controller_time_scale", "default_cascade_gains", "default_controller_model",
           "default_design", "default_outer_gains", "default_targets", "design_from_tuning",
           "fastest_model_mode", "loop_delay", "paper_design", "robustness", "POSITION_MIN_PM",
           "POSITION_INTEGRAL_RATIO", "POSITION_STRUCTURES"]

#: Fastest mode of the controller's model, as a fraction of the Nyquist frequency pi/Ts.
CONTROLLER_MODE_FRACTION = 1.0 / 3.0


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
      (50/15/5 mm steps, ``eha_design.simulate``, this default design otherwise), ratio 4
      (omega_n = 20, omega0 = 80) gives SMC and DV-SMC no overshoot, settling in 0.54-0.78 s
      (``python benchmarks/bench_defaults.py``); ratio 3.2 (25, 80) overshoots of 1.1-6.6 %,
      ratio 5 (20, 100) settling in 1.14-1.25 s (measured in review with the same script's
      runs, gains edited).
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
      leave xi at xi_min + xi_max throughout, docs/equations.md §3.) In the sampled nonlinear
      simulation of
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


def loop_delay(sample_time: float, filter_hz: float, speed_crossover: float,
               computation_delay: float = 0.0) -> float:
    """The lag [s] between the outer command and the position it moves, at low frequency.

    ``Ts/2`` of the zero-order hold, the computation delay ``tau`` [s] (the new command reaches
    the drive that long after the sample), the group delay ``sqrt(2)/omega_c`` of the
    2nd-order Butterworth feedback filter (0 without one) and ``1/omega_c`` of the speed loop
    that must realise the commanded motor speed. wang2021 at 200 Hz with the 40 Hz filter and
    its 300 rad/s speed loop: 2.5 + 5.6 + 3.3 = 11.4 ms.

    Examples
    --------
    >>> round(1e3 * loop_delay(0.005, 40.0, 300.0), 1)
    11.5
    """
    filt = math.sqrt(2.0) / (2 * math.pi * filter_hz) if filter_hz else 0.0
    return 0.5 * sample_time + computation_delay + filt + 1.0 / speed_crossover


def default_cascade_gains(model: Model, speed_crossover: float, sample_time: float,
                          filter_hz: float, base: Design | None = None) -> dict[str, Any]:
    """Defaults of the cascade SMC / DV-SMC and its Kalman filter, from the model's time scales.

    Rules (docs/controllers.md gives the measurements behind each):

    * Surface bandwidth ``omega_n = CASCADE_DELAY_PRODUCT / loop_delay`` (the lag of
      :func:`loop_delay`; the law models it, but its prediction is only as good as the model,
      and the product ``omega_n * delay`` sets how much a model error costs), at most
      ``CASCADE_HYDRAULIC_FRACTION`` of the hydraulic natural frequency, at most the
      speed-loop crossover divided by 5, and at most ``e a_brake / v_travel`` unless the law's
      speed command is limited instead (:func:`braking_tradeoff`)
      (:func:`braking_acceleration`, :func:`travel_speed`): on a critically damped surface
      ``e'' + 2 omega_n e' + omega_n^2 e = 0`` entered at the travel speed ``v`` (``e = 2 v /
      omega_n``, ``e' = -v``, ``e'' = 0``) the error is ``(2 v / omega_n + v t) exp(-omega_n t)``
      and its deceleration ``omega_n^2 v t exp(-omega_n t)`` peaks at ``omega_n v / e`` (t =
      1 / omega_n), which must not exceed what the current limit gives. An EHA whose motor
      inertia dominates brakes slowly: a 5000 kg, 0.8 m press with a 0.04 kg m^2 motor (a
      model nothing was tuned on) got omega_n 28.6 rad/s from the loop delay, asked 1.8x the
      0.69 m/s^2 it can brake and overshot its 5 % step by 0.66 %; with the bound (15.8 rad/s)
      by 0.003 %. On the shipped models it does not bind (their omega_n at 0.28-0.96 of it,
      compact_eha the closest).
    * Boundary layer ``phi = omega_n^2 * 0.25 * stroke`` and ``epsilon = 3 omega_n phi`` as for
      the paper's laws (:func:`default_outer_gains`): steps up to a quarter of the stroke start
      inside the layer, where the surface decays at ``3 omega_n``.
    * DV-SMC ``xi_min = CASCADE_FAR_DAMPING = 0.9, xi_max = 0.1`` (damping 0.9 far from the
      target, 1 at e = 0), ``delta = 1/(0.1 stroke)^2``; SMC ``xi = 1``.
    * Kalman measurement noise of the sensor classes of
      :func:`eha_design.controller.cascade_design.noise_levels`.
    * The horizon ``N``, the move penalty ``lambda`` and the disturbance rate (``kd *
      omega_n``) are chosen, with ``base`` given (a design carrying the tuned inner loops), from
      the grid :data:`CASCADE_HORIZONS` x :data:`CASCADE_MOVE_WEIGHTS` x
      :data:`CASCADE_DISTURBANCE_FACTORS` on the linear sampled loop of the model
      (:func:`eha_design.controller.cascade_design.loop_analysis`: plant, inner loops, filter,
      ZOH, Kalman, law). A pair is *robust* when its loop is stable, its linear step response
      overshoots at most :data:`CASCADE_LINEAR_OVERSHOOT`, its Ms is at most
      :data:`CASCADE_MS_TARGET`, its delay margin at least
      :data:`CASCADE_DELAY_MARGIN_TARGET` samples and it stays stable with one more whole sample
      of delay (``LoopAnalysis.delayed_spectral_radius < 1``; the delay margin is the exact
      sampled loop's with a fractional extra delay, ``controller.margins.exact_delay_margin``:
      the continuous delay at a gain crossover promised 1.35 samples on an elastic-load EHA
      whose loop is unstable with one, 1.63 on a press unstable from 0.14) (targets inside
      the closed-loop check's limits Ms <= 2 and 1 sample, so that a design chosen on the
      exact linear model passes the check's RK4 graph too). Among the robust ones the
      default takes the shortest horizon (the law holds ``u`` over its horizon, so a longer
      one lags a moving reference), then among those whose load rejection (the peak
      deviation after a force step) is within :data:`CASCADE_LOAD_TOLERANCE` of the best the
      one whose linear step settles first
      (``LoopAnalysis.step_settling_s``), then the smaller deviation, then the smaller Ms.
      When none is robust it takes the
      most robust (largest ``min(DM / DM_target, Ms_target / Ms)`` among the stable, not
      overshooting ones): the closed-loop check then fails it and names the margin. Where the
      cascade model has a fast oscillatory mode damped below :data:`CASCADE_RESIDUAL_DAMPING`
      (:func:`eha_design.controller.cascade_design.residual_modes`, judged by the continuous
      mode, also above the Nyquist rate), the grid is tried twice: with the law's whole model
      and with that mode residualised in its prediction. Below the Nyquist rate the whole
      model comes first (the residualised prediction approximates the exact ZOH model) and
      the residualised grid is taken only where the whole one has no robust cell. A mode
      above the Nyquist rate (its continuous damped frequency above ``pi / Ts``) is
      residualised first, and the whole model is taken only where that grid has no robust
      cell: a held command per sample cannot act on an oscillation it samples less than
      twice a period. On a 4 mm spring test rig (tests/data/spring_test_rig_eha.toml, mode
      2304 rad/s, 3.7 times the Nyquist rate) the whole-model cell passed every linear
      criterion with the continuous delay margin (its exact fractional-delay margin is 0.099
      samples), and its 50 % step ran between the current limits at the Nyquist rate for
      60 ms (its acceleration estimate off by up to 8 m/s^2) and overshot 4.3 %; residualised,
      0 % and a load step 5.2 times smaller. docs/controllers.md has the measured tables. No
      pole of the observer is slower than ``min(kd) * omega_n``.
    """
    from ..controller.cascade_design import loop_analysis, noise_levels
    from ..model.derived import derived_quantities

    stroke = model.cylinder.stroke
    wh = derived_quantities(model).hydraulic_natural_frequency_rad_s
    delay = loop_delay(sample_time, filter_hz, speed_crossover,
                       0.0 if base is None else base.computation_delay)
    bounds = [CASCADE_DELAY_PRODUCT / delay, speed_crossover / 5.0]
    if math.isfinite(wh) and wh > 0:
        bounds.append(CASCADE_HYDRAULIC_FRACTION * wh)
    omega_n, speed_limit = braking_tradeoff(model, min(bounds))
    omega_n = _round(omega_n)
    phi = _round(omega_n**2 * 0.25 * stroke)
    nz = noise_levels(model, None)
    out = {"omega_n": omega_n, "phi": phi, "epsilon": _round(3.0 * omega_n * phi),
           "delta": _round(1.0 / (0.1 * stroke) ** 2), "xi_min": CASCADE_FAR_DAMPING,
           "xi_max": _round(1.0 - CASCADE_FAR_DAMPING), "xi": 1.0,
           "disturbance_rate": _round(CASCADE_DISTURBANCE_FACTORS[0] * omega_n),
           "move_weight": CASCADE_MOVE_WEIGHTS[0], "horizon": CASCADE_HORIZONS[0],
           "position_noise": nz[0],
           "speed_noise": nz[1], "current_noise": nz[2], "loop_delay": delay, "ms": math.nan,
           "speed_limit": speed_limit}
    if base is None:
        return out
    found = []
    # residualising lightly damped fast modes is tried only where the model has one
    from ..controller.cascade_design import (
        cascade_model,
        continuous_root,
        residual_modes,
        residual_threshold,
    )

    residuals = [0.0]
    cmod = cascade_model(model, _with_cascade(base, out))
    # a mode a decade above the surface may be residualised at any rate (where the Nyquist
    # fraction would exclude it, at a high sample rate; 0: that fraction alone)
    fast = CASCADE_RESIDUAL_BANDWIDTH_RATIO * omega_n
    residual_frequency = _round(fast) if fast < residual_threshold(cmod.Ts) else 0.0
    modes = residual_modes(cmod, CASCADE_RESIDUAL_DAMPING, residual_frequency)
    if modes:
        residuals.append(CASCADE_RESIDUAL_DAMPING)
        roots = np.linalg.eigvals(cmod.A)
        if any(abs(continuous_root(cmod, z, roots).imag) * cmod.Ts > math.pi
               for z, _, _ in modes):
            # a mode above the Nyquist rate: residualised first (docstring)
            residuals.reverse()
    for residual in residuals:
        # the first grid whose cells include a robust one is taken: below the Nyquist rate the
        # law with its whole model first (the residualised prediction approximates the exact
        # ZOH model), above it the residualised law first
        for horizon, lam, kd in itertools.product(CASCADE_HORIZONS, CASCADE_MOVE_WEIGHTS,
                                                  CASCADE_DISTURBANCE_FACTORS):
            trial = {**out, "horizon": horizon, "move_weight": lam,
                     "residual_damping": residual,
                     "residual_frequency": residual_frequency if residual else 0.0,
                     "disturbance_rate": _round(kd * omega_n)}
            try:
                la = loop_analysis(model, model, _with_cascade(base, trial), "dvsmc")
            except DesignError:
                continue
            cell = robustness(la)
            found.append({**cell, "trial": {**trial, "ms": la.ms, "delay_margin": cell["dm"],
                                            "load_deviation": la.load_deviation,
                                            "step_settling": la.step_settling_s},
                          "load": la.load_deviation, "settle": la.step_settling_s})
        if any(f["robust"] for f in found):
            break
    robust = [f for f in found if f["robust"]]
    if robust:
        # the shortest robust horizon: the law holds u over the horizon, so a longer one lags
        # a moving reference (wang2021's sine of bench_controllers.py: 2.3 mm with N = 8)
        shortest = min(f["trial"]["horizon"] for f in robust)
        robust = [f for f in robust if f["trial"]["horizon"] == shortest]
        # then the fastest tracking among those whose load rejection is near the best: the
        # linear step's settling, ties (it counts samples) by load deviation, then by Ms
        best = min(f["load"] for f in robust)
        near = [f for f in robust if f["load"] <= (1 + CASCADE_LOAD_TOLERANCE) * best]
        return min(near, key=lambda f: (f["settle"], f["load"], f["ms"]))["trial"]
    pool = [f for f in found if f["sound"]] or found
    if not pool:
        return out
    return max(pool, key=lambda f: f["margin"])["trial"]


def braking_tradeoff(model: Model, omega_n: float) -> tuple[float, float]:
    """The surface bandwidth [rad/s] and the law's speed-command limit [rad/s, 0: none] of a
    model whose current limit brakes slowly, from ``omega_n`` the other bounds allow.

    The surface entered at the piston speed ``v`` asks ``omega_n v / e`` of deceleration
    (:func:`default_cascade_gains`), so the braking acceleration ``a_brake`` fixes the product
    ``omega_n v <= k = e a_brake``. Where ``omega_n v_travel <= k`` (every shipped model)
    nothing changes: ``(omega_n, 0)``. Otherwise the bandwidth and the travel speed are traded
    on a step of a quarter of the stroke (``s``, the scale of the boundary layer
    ``phi``): it takes about ``s / v + c / omega_n`` (travel, then the critically damped
    surface's settling into 1 %, ``c`` = :data:`SURFACE_SETTLING_PRODUCT`), which with
    ``v = min(v_travel, k / omega_n)`` is least at ``omega_n = max(k / v_travel,
    sqrt(c k / s))``, at most the ``omega_n`` given. The law's speed command is then limited to
    the motor speed of the piston speed ``k / omega_n`` (``A / Dp`` times it) when that is below
    ``v_travel``. Only raising ``omega_n`` above ``k / v_travel`` (the former bound) needs the
    limit: the high-inertia EHA of ``tests/data`` (8e-3 kg m^2 on a 20 A drive, ``a_brake``
    0.286 m/s^2) had ``omega_n`` 3.87 rad/s from ``k / v_travel`` and its steps settled in
    about 2 s whatever their size; with 8.29 rad/s and the command at 234 rad/s (94 mm/s) its
    5 % step settles in about 1 s (docs/controllers.md). The heavy press of ``tests/data``
    keeps ``k / v_travel`` (15.8 rad/s, above its ``sqrt(c k / s)`` of 7.9 rad/s).
    """
    a_brake, v_travel = braking_acceleration(model), travel_speed(model)
    if not (a_brake > 0 and v_travel > 0):
        return omega_n, 0.0
    k = math.e * a_brake
    if omega_n * v_travel <= k:
        return omega_n, 0.0
    s = 0.25 * model.cylinder.stroke
    omega_n = max(k / v_travel, min(omega_n, math.sqrt(SURFACE_SETTLING_PRODUCT * k / s)))
    v_cap = k / omega_n
    if v_cap >= v_travel:
        return omega_n, 0.0
    return omega_n, _round(v_cap * model.cylinder.area / model.pump.displacement)


def _holding(model: Model) -> tuple[float, float]:
    """The largest |pressure difference| [Pa] and |current| [A] that hold the model's load at
    rest over the stroke (an elastic load needs the most at an end)."""
    ends = [equilibrium(model, x).x for x in (0.0, model.cylinder.stroke)]
    return max(abs(float(x[2])) for x in ends), max(abs(float(x[4])) for x in ends)


def braking_acceleration(model: Model) -> float:
    """The piston acceleration [m/s^2] the current limit gives in either direction while the
    load is held: ``r (Kt I_max - Kt I_hold) / (J + M r^2)`` with ``r = Dp / A`` [m/rad],
    ``I_hold`` the largest holding current over the stroke and ``J + M r^2`` the motor-pump
    inertia plus the load mass reflected to the motor [kg m^2]; 0 if the limit cannot hold the
    load.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> round(braking_acceleration(load_model("wang2021")), 2)
    7.03
    """
    m, c, ld = model.motor, model.cylinder, model.load
    r = model.pump.displacement / c.area
    torque = m.torque_constant * max(m.current_limit - _holding(model)[1], 0.0)
    return r * torque / (m.inertia + ld.mass * r**2)


def travel_speed(model: Model) -> float:
    """The piston speed [m/s] the bus sustains while the load is held: the motor at
    ``(U_bus - R I_hold) / Ke``, less the leakage at the holding pressure (0 if none).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> round(travel_speed(load_model("wang2021")), 4)
    0.3061
    """
    m, c = model.motor, model.cylinder
    dp, i_hold = _holding(model)
    omega = (m.bus_voltage - m.resistance * i_hold) / m.back_emf_constant
    return max((model.pump.displacement * omega - c.leakage * dp) / c.area, 0.0)


def robustness(la) -> dict[str, Any]:
    """The default design's classes of one linear loop (a
    :class:`~eha_design.controller.cascade_design.LoopAnalysis`): ``sound`` (stable, linear
    overshoot at most :data:`CASCADE_LINEAR_OVERSHOOT`), ``robust`` (sound, Ms at most
    :data:`CASCADE_MS_TARGET`, delay margin at least :data:`CASCADE_DELAY_MARGIN_TARGET`), the
    ``ms`` and ``dm`` [samples] they were judged by (a stable loop with no gain crossover has an
    infinite delay margin) and ``margin``, ``min(DM / DM_target, Ms_target / Ms)``."""
    ms = la.ms if math.isfinite(la.ms) else math.inf
    dm = la.delay_margin_samples if math.isfinite(la.delay_margin_samples) else (
        math.inf if la.spectral_radius < 1 else 0.0)
    sound = la.spectral_radius < 1 and la.step_overshoot <= CASCADE_LINEAR_OVERSHOOT
    # a whole sample more, tested directly: the delay margin alone can promise it wrongly
    delayed = not la.delayed_spectral_radius >= 1
    return {"sound": sound,
            "robust": sound and ms <= CASCADE_MS_TARGET and dm >= CASCADE_DELAY_MARGIN_TARGET
            and delayed,
            "ms": ms, "dm": dm,
            "margin": min(dm / CASCADE_DELAY_MARGIN_TARGET, CASCADE_MS_TARGET / ms)}


def _with_cascade(design: Design, g: dict[str, Any]) -> Design:
    """``design`` running the cascade law with the gains ``g`` (:func:`default_cascade_gains`)."""
    return design.replace(
        law="cascade",
        dvsmc=DVSMCGains(omega_n=g["omega_n"], xi_min=g["xi_min"], xi_max=g["xi_max"],
                         delta=g["delta"], epsilon=g["epsilon"], phi=g["phi"], reaching="sat"),
        smc=SMCGains(omega_n=g["omega_n"], xi=g["xi"], epsilon=g["epsilon"], phi=g["phi"],
                     reaching="sat"),
        cascade=CascadeGains(disturbance_rate=g["disturbance_rate"],
                             position_noise=g["position_noise"], speed_noise=g["speed_noise"],
                             current_noise=g["current_noise"], move_weight=g["move_weight"],
                             horizon=g.get("horizon", CASCADE_HORIZONS[0]),
                             residual_damping=g.get("residual_damping", 0.0),
                             speed_limit=g.get("speed_limit", 0.0),
                             residual_frequency=g.get("residual_frequency", 0.0)))


#: The grid of the default design: prediction horizons N [samples], move penalties lambda [-]
#: and disturbance-rate factors kd [-] (:func:`default_cascade_gains`). A longer horizon fits
#: the surface over more of the hydraulic response and, with a move penalty, raises the delay
#: margin without the overshoot a large penalty alone adds (measured on the exact linear loop,
#: ``python benchmarks/bench_cascade_grid.py``: industrial_press_100kn lambda = 1.5 gives a
#: delay margin of 1.08 samples and 4.1 % linear overshoot with N = 3, 1.65 and 0 % with N = 5).
CASCADE_HORIZONS = (3, 5, 8)
CASCADE_MOVE_WEIGHTS = (0.0, 0.3, 0.6, 0.8, 1.5)
#: (With the command-offset disturbance state Ms hardly depends on kd: on wang2021 with
#: lambda = 0.8, kd = 1 / 2 / 4 give Ms 1.430 / 1.431 / 1.432. It stops at 2: an estimate
#: faster than that chases the law's own transients when the plant differs from the model;
#: with kd = 4 a plant-input gain of 1.5 dipped wang2021's 5 % step 5.7 mm below its start,
#: kd = 1 let aerospace_fcs_20kn limit-cycle at the current limit under the same gain
#: (measured with the 10-bit current class; docs/controllers.md).)
CASCADE_DISTURBANCE_FACTORS = (1.0, 1.5, 2.0)
#: Robustness targets of the default design's linear loop: Ms [-] and delay margin [samples],
#: inside the closed-loop check's limits (2 and 1): the check's loop is the RK4 graph
#: linearised at mid-stroke, the design's the exact ZOH at rest; they differ by up to 11 % in
#: Ms (the press, NOTES.md).
CASCADE_MS_TARGET = 1.7
CASCADE_DELAY_MARGIN_TARGET = 1.2
#: Damping ratio below which a fast oscillatory mode of the cascade model (above
#: ``cascade_design.RESIDUAL_MIN_FREQUENCY`` of the Nyquist rate) may be residualised in the
#: law's prediction (``CascadeGains.residual_damping``): the grid tries it where such a mode
#: exists, first where the mode lies above the Nyquist rate, else only where no cell is robust
#: without it (:func:`default_cascade_gains`). The hydraulic mode of lightly_damped_test_rig
#: (336 rad/s, damping 0.036 in the cascade) is one below the Nyquist rate; those of the stiff
#: clamp and the spring test rig of tests/data (4576 and 2304 rad/s, damping 0.040 and 0.08,
#: judged by their own damping, not their aliases') and of aerospace_fcs_20kn (3479 rad/s,
#: 0.064) lie above it. The shipped models' other modes are damped above 0.1 or slower.
CASCADE_RESIDUAL_DAMPING = 0.1
#: A mode more than this many times the surface bandwidth ``omega_n`` above it may be
#: residualised even below :data:`eha_design.controller.cascade_design.RESIDUAL_MIN_FREQUENCY`
#: of the Nyquist rate (``CascadeGains.residual_frequency``): the surface cannot follow it,
#: whatever the sample rate. At the 200 Hz of the shipped models the Nyquist fraction (188
#: rad/s) is the lower of the two; aerospace_fcs_20kn with a 4 kHz controller has its 3471
#: rad/s mode at 0.28 of the Nyquist rate, and with the Nyquist fraction alone no cell of its
#: grid was robust (Ms 1.97-3.46, delay margin 0.57-1.08 samples; docs/controllers.md).
CASCADE_RESIDUAL_BANDWIDTH_RATIO = 10.0
#: Robust designs whose load-step deviation is within this fraction of the smallest count as
#: rejecting load equally well; among them the one whose linear step settles first is taken
#: (then the smaller load deviation, then the smaller Ms). The move penalty trades the two: on
#: aerospace_fcs_20kn (N = 3, whole model) the robust lambda = 0.3 / 0.6 / 0.8 settle the
#: linear step in 165 / 150 / 135 ms and deviate 67.8 / 67.5 / 69.2 um per 2 kN
#: (``python benchmarks/bench_cascade_grid.py aerospace_fcs_20kn``, fourth session). The former
#: rule (within 2 % of the best, then the smallest Ms) took lambda = 0.6: its 5 % step settled
#: in 0.153 s and the +50 % load step peaked at 0.0843 mm; this one took 0.8: 0.140 s and
#: 0.0863 mm (the PID: 0.187 s, 0.0939 mm; ``benchmarks/bench_controllers.py``). Since the
#: ninth session its mode is residualised (:data:`CASCADE_RESIDUAL_DAMPING`).
CASCADE_LOAD_TOLERANCE = 0.15
#: Largest overshoot of the linear loop's step response the default design accepts [-]. The
#: linear overshoot predicts the nonlinear one: wang2021's lambda = 0.8 cell (0.043 % linear)
#: overshot its 50 mm step by 0.048 %, where the paper study asks for none.
CASCADE_LINEAR_OVERSHOOT = 1e-4
#: omega_n times the loop delay of :func:`loop_delay` for the cascade law's default. At 0.5 the
#: 5 % steps of aerospace_fcs_20kn and compact_eha settled 3-5 % slower than the PID's (0.196 /
#: 0.169 s against 0.187 / 0.164 s); 0.6 (omega_n x 1.2) settles them in 0.140 / 0.149 s and
#: keeps robust cells on every shipped model (``bench_cascade_grid.py``).
CASCADE_DELAY_PRODUCT = 0.6
#: DV-SMC damping far from the target (``xi_min``; ``xi_max = 1 - xi_min``: damping 1 at
#: e = 0). With 0.7 and omega_n x 1.2 compact_eha's 50 % step, whose braking is limited by the
#: current loop (its reference at the limit for 45 ms, the current lagging it), overshot by
#: 0.75 %; with 0.8 by none, settling in 0.174 s against the PID's 0.254 s. A retraction (the
#: load aiding the motion, the braking against it) asks more: with 0.8 wang2021's 50 %
#: retraction overshot 2.46 %; with 0.9 none, on every model of ``models/`` and ``tests/data``
#: (``python benchmarks/bench_controllers.py --retraction``). At e = 0 the damping is 1
#: either way, so the linear loop, the default's grid choice and the check's margins do not
#: depend on it (docs/controllers.md).
CASCADE_FAR_DAMPING = 0.9
#: The critically damped surface's 1 % settling time in units of ``1 / omega_n``: the root of
#: ``(1 + x) exp(-x) = 0.01`` (:func:`braking_tradeoff`).
SURFACE_SETTLING_PRODUCT = 6.6384
#: Largest default omega_n as a fraction of the hydraulic natural frequency.
CASCADE_HYDRAULIC_FRACTION = 0.25


def fastest_model_mode(model: Model) -> float:
    """The largest ``|s|`` [rad/s] among the roots of ``s^3 - A3 s^2 - A2 s - A1``.

    The poles of the reduced model ``z3' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd`` that the SMC /
    DV-SMC law and the model-assisted ESO are built on: for a load without stiffness (Ks = 0)
    0 and the hydraulic pair, of modulus ``sqrt(-A2)`` (wang2021: 192.4 rad/s, compact_eha:
    777.7 rad/s, as printed by ``python benchmarks/bench_defaults.py [MODEL]``).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> round(fastest_model_mode(load_model("wang2021")), 1)
    192.4
    """
    _, a1, a2, a3 = model_coefficients(model)
    return float(np.max(np.abs(np.roots([1.0, -a3, -a2, -a1]))))


def controller_time_scale(model: Model, sample_time: float,
                          fraction: float = CONTROLLER_MODE_FRACTION) -> float:
    """Time-scale factor ``k = min(1, fraction * pi / (Ts * w_max))`` of the controller's model.

    Rule: the SMC / DV-SMC law cancels the modes of its model (``A1..A3`` through ``g3``) and
    the model-assisted ESO integrates them, with a zero-order-hold controller that sees the
    plant only every Ts. A mode above about a third of the Nyquist frequency ``pi/Ts`` cannot
    be cancelled from samples: the law then depends on a motor-speed term ``-(A2/g3) zh2``
    (the flow that matches the estimated velocity) whose relative error, not the designed
    surface, decides the motion. So the controller gets a model whose fastest mode
    (:func:`fastest_model_mode`, ``w_max``) is at most ``fraction * pi / Ts``; slower plants
    keep their own model (``k = 1``). 200 Hz: ``pi/(3 Ts) = 209.4 rad/s``, so wang2021
    (192.4 rad/s) keeps k = 1 and compact_eha (777.7 rad/s) gets k = 0.269.

    Measured with ``python benchmarks/bench_defaults.py compact_eha --steps 3,10,30
    [--controller-model plant] [--fraction F]`` (default design, 2 kN load, 200 Hz, 2.5 s
    runs): with its own model (``plant``) the compact SMC and DV-SMC never settle (continuous
    law 1.2/3.8/15.5 mm short at 2.5 s, sampled law diverges); with this rule (k = 0.269)
    every 3/10/30 mm step settles with no overshoot, in 0.56-0.78 s (continuous law) and
    0.72-0.86 s (sampled law), error at 2.5 s <= 5.0 um. wang2021 (k = 1) is unchanged. The
    fraction has a floor and a ceiling: F = 0.318 (mode at 200 rad/s) lets the continuous
    30 mm DV-SMC step overshoot 0.147 mm against 0.041 mm for SMC, F = 0.239 (150 rad/s)
    1.35 mm (SMC) and 2.17 mm (DV-SMC); F = 0.374 (235 rad/s) gives no overshoot but settling
    in 0.83-1.00 s and 9.7 um left at 2.5 s on the continuous 30 mm DV-SMC step.

    Parameters
    ----------
    model : Model
        The plant model the controller would otherwise use.
    sample_time : float
        Outer-loop sample time Ts [s], > 0.
    fraction : float
        Allowed fastest mode as a fraction of ``pi/Ts``, in (0, 1].

    Returns
    -------
    float
        k in (0, 1] (dimensionless).

    Raises
    ------
    DesignError
        If ``sample_time`` or ``fraction`` is out of range.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> controller_time_scale(load_model("wang2021"), 0.005)
    1.0
    >>> round(controller_time_scale(load_model("compact_eha"), 0.005), 3)
    0.269
    """
    if not (isinstance(sample_time, int | float) and math.isfinite(sample_time)
            and sample_time > 0):
        raise DesignError(f"sample_time must be a finite number > 0 s; received {sample_time!r}")
    if not (isinstance(fraction, int | float) and 0 < fraction <= 1):
        raise DesignError(f"fraction must lie in (0, 1]; received {fraction!r}")
    w_max = fastest_model_mode(model)
    limit = fraction * math.pi / sample_time
    return 1.0 if w_max <= limit else limit / w_max


def default_controller_model(model: Model, sample_time: float,
                             fraction: float = CONTROLLER_MODE_FRACTION) -> Model:
    """The model the default SMC / DV-SMC and ESO are given: ``model`` slowed down by k.

    ``k = controller_time_scale(model, sample_time, fraction)``; for k = 1 ``model`` itself.
    Otherwise the copy has ``load.mass / k``, ``cylinder.bulk_modulus * k`` and
    ``load.stiffness * k``: every term of the reduced form then scales as a time scaling by k
    (``g3, A2 -> k^2``, ``A3 -> k``, ``A1 -> k^3``), so the model's poles are those of
    ``model`` times k (same damping ratios) and its static relations are unchanged
    (``A2 / g3``, the motor speed that matches a piston velocity, and ``A1 / g3``). Use it
    as ``simulate(model, ..., controller_model=default_controller_model(model, Ts))``.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> cm = default_controller_model(load_model("compact_eha"), 0.005)
    >>> round(fastest_model_mode(cm), 1)
    209.4
    """
    k = controller_time_scale(model, sample_time, fraction)
    if k == 1.0:
        return model
    return model.with_values({"load.mass": model.load.mass / k,
                              "cylinder.bulk_modulus": model.cylinder.bulk_modulus * k,
                              "load.stiffness": model.load.stiffness * k},
                             name=f"{model.name} (controller model, time scale {k:.4g})")


#: Current-loop crossover as a fraction of the largest the bus allows, ``kp_max / L``.
CURRENT_LOOP_FRACTION = 0.4
#: Highest current-loop crossover a drive is assumed to give [rad/s]: 1 kHz, a tenth of a
#: 10 kHz PWM (an assumption about the drive, not about the motor).
CURRENT_LOOP_MAX = 2 * math.pi * 1000.0
#: Crossover ratios current/speed and speed/position (PID baseline).
SPEED_LOOP_RATIO = 8.0
POSITION_LOOP_RATIO = 15.0


#: The baseline PID's position loop: the 2-DOF PI (:func:`eha_design.tuning.pid.tune_pi_2dof`)
#: keeping at least this phase margin [deg], its integral zero at wc/4 or below.
POSITION_MIN_PM, POSITION_INTEGRAL_RATIO = 50.0, 4.0
#: Position-loop structures of :func:`default_targets`: the default design's 2-DOF PI, and the
#: 1-DOF PI at PM 70 deg that the reproduction study runs as the paper's PID.
POSITION_STRUCTURES = ("pi2dof", "paper")


def default_targets(model: Model, sample_time: float = 0.005, filter_hz: float = 40.0,
                    position: str = "pi2dof", computation_delay: float = 0.0) -> CascadeTargets:
    """Crossover targets of the three loops from the model's own limits and time scales.

    * Current loop: ``CURRENT_LOOP_FRACTION`` of ``kp_max / L``, the crossover at which the
      proportional gain ``kp_max = (U_bus - U_hold) / (I_max - i_hold)`` would still keep a
      current step from the holding current to the limit within the bus (the RL plant crosses
      0 dB at ``kp / L``), at most ``CURRENT_LOOP_MAX``. wang2021: 0.4 * 8.30/1.33e-3 = 2496
      rad/s (kp a third of what the bus allows).
    * Speed loop: ``1/SPEED_LOOP_RATIO`` of it; position loop of the PID baseline:
      ``1/POSITION_LOOP_RATIO`` of the speed loop, at most ``0.5 / delay`` with the delay of
      the zero-order hold, the computation delay ``computation_delay`` [s] and the feedback
      filter (the PI's phase budget); the position loop is tuned on the plant with that
      computation delay in it.
    * Position controller (``position``): ``"pi2dof"`` (default), the 2-DOF PI of
      :func:`eha_design.tuning.pid.tune_pi_2dof` (integral zero at ``wc/4`` or below, as
      fast as real closed-loop poles allow; setpoint weight cancelling the slowest pole;
      anti-windup at the drive limits) keeping PM >= ``POSITION_MIN_PM``; ``"paper"``, the
      1-DOF PI at PM 70 deg (``b = 1``, anti-windup at the speed limit only) that the
      reproduction study runs as the paper's three-loop PID, which overshoots (7.2 % in the
      linear step on wang2021, docs/controllers.md).

    PM targets of the drive loops as :class:`CascadeTargets` (60, 60 deg). :func:`tune_cascade`
    with ``adapt=True`` relaxes a target the model cannot meet.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> t = default_targets(load_model("wang2021"))
    >>> round(t.current.crossover_rad_s), round(t.speed.crossover_rad_s)
    (2503, 313)
    """
    from .cascade import CascadeTargets, LoopTarget  # python-control, as _tuning

    if position not in POSITION_STRUCTURES:
        raise DesignError(f"default_targets: position must be one of {POSITION_STRUCTURES}; "
                          f"received {position!r}")
    m = model.motor
    op = equilibrium(model)
    headroom_u = m.bus_voltage - abs(float(op.U))
    headroom_i = m.current_limit - abs(float(op.x[4]))
    if not (headroom_u > 0 and headroom_i > 0):
        raise DesignError(f"holding the load needs {float(op.x[4]):.3g} A and {float(op.U):.3g} "
                          f"V, beyond motor.current_limit {m.current_limit:g} A or "
                          f"motor.bus_voltage {m.bus_voltage:g} V: no loop can hold position")
    wc_i = min(CURRENT_LOOP_FRACTION * headroom_u / headroom_i / m.inductance, CURRENT_LOOP_MAX)
    wc_w = wc_i / SPEED_LOOP_RATIO
    filt = math.sqrt(2.0) / (2 * math.pi * filter_hz) if filter_hz else 0.0
    wc_x = min(wc_w / POSITION_LOOP_RATIO,
               0.5 / (0.5 * sample_time + computation_delay + filt))
    base = CascadeTargets()
    return base.replace(
        current=LoopTarget(_round(wc_i), base.current.phase_margin_deg),
        speed=LoopTarget(_round(wc_w), base.speed.phase_margin_deg),
        position=(LoopTarget(_round(wc_x), POSITION_MIN_PM, structure="pi2dof",
                             integral_ratio=POSITION_INTEGRAL_RATIO, sample_time=sample_time)
                  if position == "pi2dof" else
                  LoopTarget(_round(wc_x), base.position.phase_margin_deg,
                             sample_time=sample_time)),
        feedback_filter_hz=filter_hz, computation_delay=float(computation_delay))


def _round(x: float) -> float:
    """``x`` to 6 significant digits (so that 0.3/0.005 is written as 60, not 59.99999...)."""
    return float(f"{x:.6g}")


def design_from_tuning(model: Model, tuning: CascadeTuning, law: str = "cascade") -> Design:
    """The complete :class:`Design` from a tuned cascade.

    ``law="cascade"`` (the default design): SMC / DV-SMC gains and the Kalman filter of
    :func:`default_cascade_gains`. ``law="continuous"`` (the paper's laws with the ESO, the
    reproduction study): :func:`default_outer_gains`. Both carry the ESO block (for the paper
    laws) and the controller-model time scale (used by the paper laws only).
    """
    t = tuning.targets
    ts = t.position.sample_time
    wc_speed = tuning.loops["speed"].crossover_rad_s
    outer = default_outer_gains(wc_speed, ts, t.feedback_filter_hz, model.cylinder.stroke,
                                t.min_separation)
    if law not in ("cascade", "continuous"):
        raise DesignError(f"design_from_tuning: law must be 'cascade' or 'continuous'; "
                          f"received {law!r}")
    summary = "; ".join(
        f"{n} {lp.target.structure.upper()} wc={lp.target.crossover_rad_s:.4g} rad/s "
        + (f"PM={lp.target.phase_margin_deg:.3g} deg" if lp.target.structure != "pi2dof" else
           f"PM={lp.phase_margin_deg:.3g} deg b={lp.gains.setpoint_weight:.3g}")
        + (" (relaxed)" if lp.notes else "")
        for n, lp in tuning.loops.items()
    )
    k = controller_time_scale(model, ts)
    paper = Design(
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
        computation_delay=t.computation_delay,
        controller_time_scale=k,
        source=f"tuning.default_design v3 (paper laws): {summary}; "
               f"omega0={outer['omega0']:g} rad/s, omega_n={outer['omega_n']:g} rad/s, "
               f"controller model time scale {k:.3g}",
    )  # fmt: skip
    if law == "continuous":
        return paper
    cg = default_cascade_gains(model, wc_speed, ts, t.feedback_filter_hz, base=paper)
    return _with_cascade(paper, cg).replace(
        source=f"tuning.default_design v3 (cascade law): {summary}; "
               f"omega_n={cg['omega_n']:g} rad/s (loop delay {1e3 * cg['loop_delay']:.3g} ms), "
               f"horizon {cg['horizon']}, move weight {cg['move_weight']:g}, Kalman disturbance "
               f"rate {cg['disturbance_rate']:g} 1/s, linear-loop Ms {cg['ms']:.3g}, delay "
               f"margin {cg.get('delay_margin', math.nan):.3g} samples"
               + (f", modes damped below {cg['residual_damping']:g} residualised"
                  if cg.get("residual_damping") else "")
               + (f", speed command at most {cg['speed_limit']:g} rad/s (braking)"
                  if cg.get("speed_limit") else ""))


#: Default designs computed in this process, keyed by the model's values (content, not
#: identity); at most :data:`MAX_CACHED_DESIGNS`, the oldest dropped first.
_DEFAULT_CACHE: dict[tuple, Design] = {}
MAX_CACHED_DESIGNS = 32


def _tuned_default(model: Model, sample_time: float, filter_hz: float,
                   computation_delay: float = 0.0) -> Design:
    return design_from_tuning(model, _tuning(model, sample_time=sample_time,
                                             filter_hz=filter_hz,
                                             computation_delay=computation_delay))


def _model_key(model: Model) -> tuple:
    return tuple((s, tuple(sorted(d.items()))) for s, d in model.to_dict().items())


def paper_design(model: Model) -> Design:
    """The default design of the paper's laws (continuous SMC / DV-SMC with the ESO), cached.

    The same drive loops as :func:`default_design` with :func:`default_outer_gains`
    (``law = "continuous"``) and the paper's 1-DOF position PI (:func:`default_targets` with
    ``position="paper"``): what the reproduction study runs as "the paper's controllers".
    """
    key = ("paper",) + _model_key(model)
    if key not in _DEFAULT_CACHE:
        _DEFAULT_CACHE[key] = cached("paper_design", key, lambda: design_from_tuning(
            model, _tuning(model, "paper"), law="continuous"))
    return _DEFAULT_CACHE[key]


def _tuning(model: Model, position: str = "pi2dof", sample_time: float = 0.005,
            filter_hz: float = 40.0, computation_delay: float = 0.0) -> CascadeTuning:
    from .cascade import tune_cascade  # python-control: imported only when tuning runs

    return tune_cascade(model, default_targets(model, sample_time, filter_hz,
                                               position=position,
                                               computation_delay=computation_delay),
                        adapt=True)


def default_design(model: Model, sample_time: float = 0.005,
                   feedback_filter_hz: float = 40.0, computation_delay: float = 0.0) -> Design:
    """The tuned default design of ``model`` for a controller sampled every ``sample_time``
    [s] on a position filtered at ``feedback_filter_hz`` [Hz] (0: none) whose command reaches
    the drive ``computation_delay`` [s] after the sample instant (``[0, sample_time]``), cached
    per parameter values, rate and delay. The defaults are the paper's 200 Hz and 40 Hz, and
    no delay.

    :func:`tune_cascade` on :func:`default_targets`, completed by
    :func:`default_cascade_gains`: the cascade SMC / DV-SMC with its Kalman filter. Used by
    :func:`eha_design.design.design_for`, at the rate of the model's ``[design]`` section
    when it states one.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> d = default_design(load_model("wang2021"))
    >>> d.source.startswith("tuning.default_design v3"), d.law
    (True, 'cascade')
    """
    rate = (number("default_design: sample_time", sample_time, unit="s", positive=True,
                   error=DesignError),
            number("default_design: feedback_filter_hz", feedback_filter_hz, unit="Hz",
                   nonneg=True, error=DesignError),
            number("default_design: computation_delay", computation_delay, unit="s",
                   nonneg=True, error=DesignError))
    if rate[2] > rate[0]:
        raise DesignError(f"default_design: computation_delay must be at most the sample time "
                          f"{rate[0]:g} s; received {rate[2]!r} s")
    key = _model_key(model) + (rate,)
    if key not in _DEFAULT_CACHE:
        # on disk too: tuning takes seconds and every command-line call would redo it
        _DEFAULT_CACHE[key] = cached("default_design", key,
                                     lambda: _tuned_default(model, *rate))
        while len(_DEFAULT_CACHE) > MAX_CACHED_DESIGNS:
            del _DEFAULT_CACHE[next(iter(_DEFAULT_CACHE))]
    return _DEFAULT_CACHE[key]


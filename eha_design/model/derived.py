"""Derived quantities of an EHA model and plausibility checks of its parameter set.

:func:`derived_quantities` computes, from any :class:`~eha_design.params.Model`, the numbers an
engineer checks before designing a controller: hydraulic stiffness, hydraulic natural
frequency and damping, motor time constant, speed and voltage limits, holding speed, current
and voltage under the load (leakage), motor inertia reflected to the piston, and the largest
position reachable at the rated pressure. :func:`plausibility` turns them into quantified
findings ("warning" for a parameter set that cannot do what it claims, "info" for facts a
designer must know); :func:`warn_if_implausible` issues the warnings through Python's
:mod:`warnings` machinery for later stages to call.

Steady states come from the plant itself (:func:`steady_motion` solves ``rhs = 0`` for the
pressure, speed, current and voltage of a steady piston motion, using the CasADi function
generated from the SymPy model); nothing of the dynamics is typed again here.

Examples
--------
>>> from eha_design.params import load_model
>>> q = derived_quantities(load_model("wang2021"))
>>> round(q.hydraulic_stiffness_N_m / 1e6, 3)  # 4 beta_e A^2 / V0 [MN/m]
8.822
>>> [f.code for f in plausibility(load_model("wang2021_as_printed")) if f.severity == "warning"]
['stiffness_above_hydraulic', 'stroke_unreachable', 'step_unreachable']
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from functools import cache
from typing import Any

import numpy as np
import sympy as sp

from ..errors import ParameterError
from . import plant
from .params import Model

__all__ = [
    "PAPER_STEPS_M",
    "DerivedQuantities",
    "EhaPlausibilityWarning",
    "Finding",
    "derived_quantities",
    "hydraulic_mode_closed_form",
    "max_reachable_position",
    "plausibility",
    "pressure_needed_for_position",
    "steady_motion",
    "warn_if_implausible",
]

#: The step heights of the paper's experiments (Section 5.2) [m].
PAPER_STEPS_M = (0.005, 0.015, 0.05)

# Thresholds of the plausibility rules (dimensionless ratios); each finding reports its value.
#: Ks above this multiple of the hydraulic stiffness 4 beta_e A^2 / V0: warning.
STIFFNESS_RATIO_WARNING = 10.0
#: Holding speed above this fraction of the speed for the rated piston speed: info.
HOLDING_SPEED_FRACTION_INFO = 0.1
#: Holding current above this fraction of the current limit: info (above 1: warning).
HOLDING_CURRENT_FRACTION_INFO = 0.5
#: Reflected motor inertia above this multiple of the load mass: info.
REFLECTED_INERTIA_RATIO_INFO = 3.0
#: |Kt/Ke - 1| above this: info (docs/equations.md §1: power is not conserved in the model).
KT_KE_TOLERANCE = 0.01
#: Hydraulic damping ratio below this: info (a lightly damped mode the loops must respect).
LOW_DAMPING_INFO = 0.05
#: Ranges outside which a value describes no electro-hydrostatic actuator built (SI units;
#: warning "outside_typical_range"). Wide on purpose: they catch unit slips (mm for m, kV for
#: V, bar for Pa) and nonsense, not unusual designs.
TYPICAL_RANGES = {
    # from a 12 V hand-held actuator to the ~1 kV DC link of large industrial drives
    "motor.bus_voltage": (5.0, 1500.0, "V"),
    "motor.current_limit": (0.1, 2000.0, "A"),
    # from a 1 mm valve actuator to a 20 m press or lock-gate cylinder
    "cylinder.stroke": (1e-3, 20.0, "m"),
    "cylinder.area": (1e-6, 1.0, "m^2"),
    # air-laden oil (~1e8 Pa) up to stiff water glycol or steel-dominated lines (~3e9 Pa)
    "cylinder.bulk_modulus": (1e7, 5e9, "Pa"),
    "load.mass": (1e-3, 1e6, "kg"),
    # from low-pressure pneumatic-like systems (1 bar) to 1000 bar high-pressure hydraulics
    "ratings.pressure": (1e5, 1e8, "Pa"),
}


class EhaPlausibilityWarning(UserWarning):
    """A model's parameter set is physically implausible (issued by :func:`warn_if_implausible`)."""


@dataclass(frozen=True)
class SteadyMotion:
    """A steady state of the plant moving at constant ``velocity`` [m/s] through ``position`` [m].

    ``x`` = [x m, v m/s, dp Pa, omega rad/s, i A], ``U`` [V].
    """

    x: np.ndarray
    U: float


def steady_motion(model: Model, velocity: float = 0.0, position: float = 0.0,
                  F_L_value: float | None = None, F_f_value: float | None = None) -> SteadyMotion:
    """Pressure, motor speed, current and voltage that keep the piston at constant velocity.

    Solves ``rhs(x, U) = 0`` in rows v', dp', omega', i' for (dp, omega, i, U) with the position
    and velocity given (the position row then reads x' = velocity). The plant is affine in
    (x, U), so one Newton step from zero is exact; the Jacobians are CasADi's, generated from
    the SymPy model (:func:`eha_design.plant.plant_function`).

    Parameters
    ----------
    model : Model
    velocity : float
        Piston velocity [m/s] (finite).
    position : float
        Piston position [m] (finite; the elastic load Ks acts on it).
    F_L_value, F_f_value : float, optional
        Load and friction forces [N]; default the model's.

    Returns
    -------
    SteadyMotion

    Raises
    ------
    ParameterError
        If ``velocity`` or ``position`` is not a finite number.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> s = steady_motion(load_model("wang2021"), velocity=0.0)
    >>> round(float(s.x[2]) / 1e6, 3)  # 5 kN / 1.134e-3 m^2 [MPa]
    4.409
    """
    for name, val in (("velocity", velocity), ("position", position)):
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise ParameterError(f"{name} must be a finite number [SI]; received {val!r}")
    fl = model.load.force if F_L_value is None else float(F_L_value)
    ff = model.load.static_friction if F_f_value is None else float(F_f_value)
    p = plant.parameter_vector(model)
    x0 = np.array([position, velocity, 0.0, 0.0, 0.0])
    dx, jx, ju = plant.plant_function()(x0, 0.0, p, fl, ff, 0.0)
    dx = np.asarray(dx, dtype=float).ravel()
    jac = np.hstack([np.asarray(jx, dtype=float)[1:, 2:], np.asarray(ju, dtype=float)[1:]])
    unknowns = np.linalg.solve(jac, -dx[1:])
    x = x0.copy()
    x[2:] = unknowns[:3]
    return SteadyMotion(x=x, U=float(unknowns[3]))


@cache
def hydraulic_mode_closed_form() -> tuple[sp.Expr, sp.Expr]:
    """Closed form (omega_h [rad/s], zeta_h [-]) of the pressure–velocity mode, for Ks = 0.

    With the motor speed held (u = omega as input) the (x, v, dp) dynamics have the
    characteristic polynomial ``s^3 - A3 s^2 - A2 s - A1`` of the reduced form; for Ks = 0,
    A1 = 0 and it factors as ``s (s^2 + 2 zeta_h omega_h s + omega_h^2)`` with::

        omega_h = sqrt(-A2) = sqrt(4 beta_e (A^2 + Lc Bc) / (V0 M))
        zeta_h  = -A3 / (2 omega_h) = (Bc / M + 4 beta_e Lc / V0) / (2 omega_h)

    With Ks > 0 this is an approximation; :func:`derived_quantities` takes the mode from the
    eigenvalues instead and reports both.

    Examples
    --------
    >>> w, z = hydraulic_mode_closed_form()
    >>> sorted(s.name for s in w.free_symbols)
    ['A', 'B_c', 'L_c', 'M', 'V_0', 'beta_e']
    """
    red = plant.reduced_form()
    ks = plant.P["load.stiffness"]
    omega = sp.sqrt(sp.simplify(-red.A2.subs(ks, 0)))
    zeta = sp.simplify(-red.A3 / (2 * omega))
    return omega, zeta


def pressure_needed_for_position(model: Model, position: float) -> float:
    """Pressure difference [Pa] that holds the piston at ``position`` [m] against the load.

    Force balance at rest: ``A dp = FL + Ff + Ks x`` (from :func:`steady_motion`).

    Raises
    ------
    ParameterError
        If ``position`` is not a finite number >= 0 [m].

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> round(pressure_needed_for_position(load_model("wang2021_as_printed"), 0.05) / 1e6)
    35278
    """
    if isinstance(position, bool) or not isinstance(position, int | float) \
            or not math.isfinite(position) or position < 0:
        raise ParameterError(f"position must be a finite number >= 0 m; received {position!r}")
    return float(steady_motion(model, 0.0, position).x[2])


def max_reachable_position(model: Model, pressure: float | None = None) -> float:
    """Largest position [m] held at ``pressure`` [Pa] (default: rated) under the load.

    ``(p A - FL - Ff) / Ks``; ``inf`` when Ks = 0, negative when the load alone needs more than
    ``pressure``.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> round(max_reachable_position(load_model("wang2021_as_printed")) * 1e6, 2)  # [um]
    9.34
    """
    p = model.ratings.pressure if pressure is None else pressure
    if isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p) or p <= 0:
        raise ParameterError(f"pressure must be a finite number > 0 Pa; received {pressure!r}")
    ks = model.load.stiffness
    # Steady force balance A dp = FL + Ff + Ks x, solved for x (pressure at x = 0 from the plant).
    p0 = pressure_needed_for_position(model, 0.0)
    if ks == 0:
        return math.inf if p >= p0 else -math.inf
    return (p - p0) * model.cylinder.area / ks


def _mode_from_eigenvalues(eig: np.ndarray) -> tuple[float, float]:
    """(omega_n, zeta) of the dominant second-order mode among the (x, v, dp) eigenvalues.

    A complex pair if there is one; otherwise the two real roots farthest from the origin
    (with Ks = 0 the third root is exactly 0, the integrator x' = v).
    """
    eig = np.asarray(eig, dtype=complex)
    complex_ = eig[np.abs(eig.imag) > 1e-9 * np.abs(eig).max()]
    pair = complex_[:2] if complex_.size else eig[np.argsort(np.abs(eig))][-2:]
    wn = math.sqrt(abs((pair[0] * pair[1]).real))
    zeta = -float((pair[0] + pair[1]).real) / (2 * wn)
    return wn, zeta


@dataclass(frozen=True)
class DerivedQuantities:
    """Quantities derived from a model, SI units (the unit ends each name).

    Attributes
    ----------
    hydraulic_gain_Pa_m3 : float
        k = 4 beta_e / V0 [Pa/m^3], the pressure-rate gain of the chamber equation.
    hydraulic_stiffness_N_m : float
        4 beta_e A^2 / V0 [N/m], the oil column's spring.
    stiffness_ratio : float
        Ks / hydraulic stiffness [-].
    hydraulic_natural_frequency_rad_s, hydraulic_natural_frequency_hz, hydraulic_damping_ratio
        The pressure–velocity mode with the motor speed held, from the eigenvalues of the
        (x, v, dp) block of the linearised plant [rad/s], [Hz], [-].
    hydraulic_natural_frequency_closed_form_rad_s, hydraulic_damping_ratio_closed_form
        The same from :func:`hydraulic_mode_closed_form` (exact for Ks = 0) [rad/s], [-].
    open_loop_poles_rad_s : tuple of complex
        Eigenvalues of the whole linearised 5-state plant at the holding point [rad/s].
    electrical_time_constant_s : float
        L / R [s].
    no_load_speed_rad_s : float
        Bus voltage / Ke [rad/s], the motor's speed limit.
    no_load_piston_speed_m_s : float
        Dp * no-load speed / A [m/s], leakage neglected.
    speed_for_rated_piston_speed_rad_s : float
        A * rated speed / Dp [rad/s], leakage neglected.
    speed_for_rated_piston_speed_under_load_rad_s, voltage_for_rated_piston_speed_under_load_V,
    current_for_rated_piston_speed_under_load_A : float
        Steady motion at the rated speed against the load, Bc and leakage included [rad/s, V, A].
    holding_pressure_Pa, holding_speed_rad_s, holding_current_A, holding_voltage_V : float
        The plant at rest at x = 0 holding the load (:func:`eha_design.plant.equilibrium`).
    leakage_flow_at_load_m3_s : float
        Lc * holding pressure [m^3/s], the flow the pump delivers just to hold position.
    holding_speed_fraction : float
        Holding speed / speed for the rated piston speed [-].
    holding_current_fraction : float
        Holding current / current limit [-].
    reflected_inertia_kg : float
        Ja (A / Dp)^2 [kg], the motor inertia seen at the piston.
    reflected_inertia_ratio : float
        Reflected inertia / load mass [-].
    max_force_at_rated_pressure_N : float
        Rated pressure * A [N].
    max_reachable_position_m : float
        (p_rated A - FL - Ff) / Ks [m]; inf when Ks = 0.
    current_for_rated_pressure_A : float
        Current holding the rated pressure at rest (pump torque + friction of the leakage
        speed) [A].
    torque_to_back_emf_ratio : float
        Kt / Ke [-] (1 when the model conserves power; docs/equations.md §1).
    """

    model_name: str
    hydraulic_gain_Pa_m3: float
    hydraulic_stiffness_N_m: float
    stiffness_ratio: float
    hydraulic_natural_frequency_rad_s: float
    hydraulic_natural_frequency_hz: float
    hydraulic_damping_ratio: float
    hydraulic_natural_frequency_closed_form_rad_s: float
    hydraulic_damping_ratio_closed_form: float
    electrical_time_constant_s: float
    no_load_speed_rad_s: float
    no_load_piston_speed_m_s: float
    speed_for_rated_piston_speed_rad_s: float
    speed_for_rated_piston_speed_under_load_rad_s: float
    voltage_for_rated_piston_speed_under_load_V: float
    current_for_rated_piston_speed_under_load_A: float
    holding_pressure_Pa: float
    leakage_flow_at_load_m3_s: float
    holding_speed_rad_s: float
    holding_current_A: float
    holding_voltage_V: float
    holding_speed_fraction: float
    holding_current_fraction: float
    reflected_inertia_kg: float
    reflected_inertia_ratio: float
    max_force_at_rated_pressure_N: float
    max_reachable_position_m: float
    current_for_rated_pressure_A: float
    torque_to_back_emf_ratio: float
    open_loop_poles_rad_s: tuple[complex, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready: poles as ``[re, im]`` pairs, inf as the string ``"inf"``)."""
        out: dict[str, Any] = {}
        for key, val in asdict(self).items():
            if key == "open_loop_poles_rad_s":
                out[key] = [[float(p.real), float(p.imag)] for p in val]
            elif isinstance(val, float) and not math.isfinite(val):
                out[key] = str(val)
            else:
                out[key] = val
        return out


#: Unit of each DerivedQuantities field, for display (``-`` = dimensionless).
UNITS = {
    "hydraulic_gain_Pa_m3": "Pa/m^3", "hydraulic_stiffness_N_m": "N/m", "stiffness_ratio": "-",
    "hydraulic_natural_frequency_rad_s": "rad/s", "hydraulic_natural_frequency_hz": "Hz",
    "hydraulic_damping_ratio": "-", "hydraulic_natural_frequency_closed_form_rad_s": "rad/s",
    "hydraulic_damping_ratio_closed_form": "-", "electrical_time_constant_s": "s",
    "no_load_speed_rad_s": "rad/s", "no_load_piston_speed_m_s": "m/s",
    "speed_for_rated_piston_speed_rad_s": "rad/s",
    "speed_for_rated_piston_speed_under_load_rad_s": "rad/s",
    "voltage_for_rated_piston_speed_under_load_V": "V",
    "current_for_rated_piston_speed_under_load_A": "A", "holding_pressure_Pa": "Pa",
    "leakage_flow_at_load_m3_s": "m^3/s", "holding_speed_rad_s": "rad/s",
    "holding_current_A": "A", "holding_voltage_V": "V", "holding_speed_fraction": "-",
    "holding_current_fraction": "-", "reflected_inertia_kg": "kg",
    "reflected_inertia_ratio": "-", "max_force_at_rated_pressure_N": "N",
    "max_reachable_position_m": "m", "current_for_rated_pressure_A": "A",
    "torque_to_back_emf_ratio": "-", "open_loop_poles_rad_s": "rad/s",
}  # fmt: skip


def derived_quantities(model: Model) -> DerivedQuantities:
    """Compute the :class:`DerivedQuantities` of ``model``.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> q = derived_quantities(load_model("wang2021"))
    >>> round(q.reflected_inertia_kg), round(q.holding_speed_rad_s)
    (3247, 277)
    """
    m, pu, c, ld, r = model.motor, model.pump, model.cylinder, model.load, model.ratings
    subs = plant.parameter_subs(model)
    k = float(plant.hydraulic_gain().subs(subs))
    k_h = k * c.area**2
    hold = plant.equilibrium(model)
    lin = plant.linearize(model, hold)
    wn, zeta = _mode_from_eigenvalues(np.linalg.eigvals(lin.A[:3, :3]))
    w_cf, z_cf = (float(e.subs(subs)) for e in hydraulic_mode_closed_form())
    omega_rated = c.area * r.speed / pu.displacement
    moving = steady_motion(model, velocity=r.speed)
    # Holding the rated pressure at rest: the model with the load that makes dp = p_rated.
    at_rated = plant.equilibrium(model, F_L_value=r.pressure * c.area - ld.static_friction) \
        if r.pressure * c.area >= ld.static_friction else None
    reflected = m.inertia * (c.area / pu.displacement) ** 2
    return DerivedQuantities(
        model_name=model.name,
        hydraulic_gain_Pa_m3=k,
        hydraulic_stiffness_N_m=k_h,
        stiffness_ratio=ld.stiffness / k_h,
        hydraulic_natural_frequency_rad_s=wn,
        hydraulic_natural_frequency_hz=wn / (2 * math.pi),
        hydraulic_damping_ratio=zeta,
        hydraulic_natural_frequency_closed_form_rad_s=w_cf,
        hydraulic_damping_ratio_closed_form=z_cf,
        electrical_time_constant_s=m.inductance / m.resistance,
        no_load_speed_rad_s=m.bus_voltage / m.back_emf_constant,
        no_load_piston_speed_m_s=pu.displacement * m.bus_voltage / m.back_emf_constant / c.area,
        speed_for_rated_piston_speed_rad_s=omega_rated,
        speed_for_rated_piston_speed_under_load_rad_s=float(moving.x[3]),
        voltage_for_rated_piston_speed_under_load_V=moving.U,
        current_for_rated_piston_speed_under_load_A=float(moving.x[4]),
        holding_pressure_Pa=float(hold.x[2]),
        leakage_flow_at_load_m3_s=c.leakage * float(hold.x[2]),
        holding_speed_rad_s=float(hold.x[3]),
        holding_current_A=float(hold.x[4]),
        holding_voltage_V=float(hold.U),
        holding_speed_fraction=float(hold.x[3]) / omega_rated,
        holding_current_fraction=float(hold.x[4]) / m.current_limit,
        reflected_inertia_kg=reflected,
        reflected_inertia_ratio=reflected / ld.mass,
        max_force_at_rated_pressure_N=r.pressure * c.area,
        max_reachable_position_m=max_reachable_position(model),
        current_for_rated_pressure_A=float(at_rated.x[4]) if at_rated else math.nan,
        torque_to_back_emf_ratio=m.torque_constant / m.back_emf_constant,
        open_loop_poles_rad_s=tuple(complex(p) for p in np.linalg.eigvals(lin.A)),
    )


@dataclass(frozen=True)
class Finding:
    """One result of :func:`plausibility`.

    ``code`` is a stable identifier; ``severity`` is "warning" (the parameter set cannot do what
    it states) or "info" (a fact the designer needs); ``message`` gives the numbers; ``values``
    holds them in SI units, keyed with their unit.
    """

    code: str
    severity: str
    message: str
    values: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (non-finite values as strings, for JSON)."""
        vals = {k: (v if math.isfinite(v) else str(v)) for k, v in self.values.items()}
        return {"code": self.code, "severity": self.severity, "message": self.message,
                "values": vals}


def plausibility(model: Model, steps: tuple[float, ...] = PAPER_STEPS_M) -> list[Finding]:
    """Check a parameter set for physical plausibility; every finding is quantified.

    Rules (thresholds are the module constants): a value outside :data:`TYPICAL_RANGES`; Ks
    far above the hydraulic stiffness; stroke
    or ``steps`` [m] unreachable at rated pressure under the load; the load above the force at
    rated pressure; rated force above p_rated * A; speed for the rated piston speed above the
    no-load speed (warning) or its voltage under the load above the bus (info); holding voltage
    above the bus; holding current or the current at rated pressure above the current limit;
    large holding speed/current (leakage: info); reflected inertia >> load mass (info);
    Kt/Ke != 1 (info); rated bandwidth above the hydraulic natural frequency (warning); low
    hydraulic damping (info).

    Parameters
    ----------
    model : Model
    steps : tuple of float
        Positions [m] that must be reachable from 0 (default the paper's 5, 15, 50 mm steps);
        steps beyond the stroke are skipped.

    Returns
    -------
    list of Finding
        Warnings first, then infos.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> [f.severity for f in plausibility(load_model("wang2021"))].count("warning")
    0
    """
    q = derived_quantities(model)
    m, c, ld, r = model.motor, model.cylinder, model.load, model.ratings
    out: list[Finding] = []

    def add(code, severity, message, **values):
        out.append(Finding(code, severity, message, {k: float(v) for k, v in values.items()}))

    for key, (lo, hi, unit) in TYPICAL_RANGES.items():
        v = model.value(key)
        if not lo <= v <= hi:
            add("outside_typical_range", "warning",
                f"{key} = {v:.4g} {unit} is outside {lo:g} to {hi:g} {unit}, the range of EHAs "
                "built: a unit slip (mm for m, kV for V, bar for Pa)?", value=v, low=lo, high=hi)

    if q.stiffness_ratio > STIFFNESS_RATIO_WARNING:
        add("stiffness_above_hydraulic", "warning",
            f"elastic load Ks = {ld.stiffness:.3g} N/m is {q.stiffness_ratio:.1f}x the hydraulic "
            f"stiffness 4*beta_e*A^2/V0 = {q.hydraulic_stiffness_N_m:.3g} N/m: the load spring, "
            "not the oil, would set the actuator's dynamics",
            load_stiffness_N_m=ld.stiffness, hydraulic_stiffness_N_m=q.hydraulic_stiffness_N_m,
            ratio=q.stiffness_ratio)
    reach = q.max_reachable_position_m
    if reach < c.stroke:
        p_stroke = pressure_needed_for_position(model, c.stroke)
        add("stroke_unreachable", "warning",
            f"at the rated {r.pressure / 1e6:.3g} MPa under the {ld.force:.4g} N load the piston "
            f"reaches only {reach * 1e6:.3g} um (Ks = {ld.stiffness:.3g} N/m); the stated stroke "
            f"{c.stroke * 1e3:.4g} mm would need {p_stroke / 1e6:.5g} MPa",
            reachable_position_m=reach, stroke_m=c.stroke, pressure_for_stroke_Pa=p_stroke,
            rated_pressure_Pa=r.pressure)
    bad_steps = [s for s in steps if s <= c.stroke and s > reach]
    if bad_steps:
        worst = max(bad_steps)
        p_step = pressure_needed_for_position(model, worst)
        add("step_unreachable", "warning",
            f"steps of {', '.join(f'{s * 1e3:g}' for s in bad_steps)} mm are unreachable: the "
            f"{worst * 1e3:g} mm position needs {p_step / 1e6:.5g} MPa against the load, "
            f"{p_step / r.pressure:.4g}x the rated {r.pressure / 1e6:.3g} MPa "
            f"(reachable: {reach * 1e6:.3g} um)",
            largest_unreachable_step_m=worst, pressure_for_step_Pa=p_step,
            reachable_position_m=reach, rated_pressure_Pa=r.pressure)
    load = ld.force + ld.static_friction
    if load > q.max_force_at_rated_pressure_N:
        add("load_above_rated_force", "warning",
            f"load + friction {load:.4g} N exceed the {q.max_force_at_rated_pressure_N:.4g} N "
            f"the rated {r.pressure / 1e6:.3g} MPa produces on A = {c.area:.4g} m^2",
            load_N=load, max_force_at_rated_pressure_N=q.max_force_at_rated_pressure_N)
    if r.force > q.max_force_at_rated_pressure_N * 1.0001:
        add("rated_force_above_pressure", "warning",
            f"rated force {r.force:.4g} N needs {r.force / c.area / 1e6:.4g} MPa, above the rated "
            f"{r.pressure / 1e6:.3g} MPa (p*A = {q.max_force_at_rated_pressure_N:.4g} N)",
            rated_force_N=r.force, max_force_at_rated_pressure_N=q.max_force_at_rated_pressure_N)
    if q.speed_for_rated_piston_speed_rad_s > q.no_load_speed_rad_s:
        add("rated_speed_above_no_load", "warning",
            f"the rated piston speed {r.speed * 1e3:.4g} mm/s needs "
            f"{q.speed_for_rated_piston_speed_rad_s:.4g} rad/s, above the no-load motor speed "
            f"U_bus/Ke = {q.no_load_speed_rad_s:.4g} rad/s",
            speed_for_rated_piston_speed_rad_s=q.speed_for_rated_piston_speed_rad_s,
            no_load_speed_rad_s=q.no_load_speed_rad_s)
    elif abs(q.voltage_for_rated_piston_speed_under_load_V) > m.bus_voltage:
        add("rated_speed_voltage_under_load", "info",
            f"moving at the rated {r.speed * 1e3:.4g} mm/s against the {ld.force:.4g} N load "
            f"(leakage and Bc included) needs {q.speed_for_rated_piston_speed_under_load_rad_s:.4g}"
            f" rad/s and {q.voltage_for_rated_piston_speed_under_load_V:.4g} V, above the "
            f"{m.bus_voltage:.4g} V bus: the rated speed is not reachable under this load",
            voltage_V=q.voltage_for_rated_piston_speed_under_load_V, bus_voltage_V=m.bus_voltage)
    if abs(q.holding_voltage_V) > m.bus_voltage:
        add("holding_voltage_above_bus", "warning",
            f"holding the load needs {q.holding_voltage_V:.4g} V, above the {m.bus_voltage:.4g} V "
            "bus", holding_voltage_V=q.holding_voltage_V, bus_voltage_V=m.bus_voltage)
    if q.holding_current_fraction > 1:
        add("holding_current_above_limit", "warning",
            f"holding the load needs {q.holding_current_A:.4g} A, above the current limit "
            f"{m.current_limit:.4g} A", holding_current_A=q.holding_current_A,
            current_limit_A=m.current_limit)
    elif q.holding_current_fraction > HOLDING_CURRENT_FRACTION_INFO:
        add("holding_current_large", "info",
            f"holding the load takes {q.holding_current_A:.4g} A, "
            f"{100 * q.holding_current_fraction:.0f}% of the {m.current_limit:.4g} A limit",
            holding_current_A=q.holding_current_A, current_limit_A=m.current_limit)
    if math.isfinite(q.current_for_rated_pressure_A) \
            and q.current_for_rated_pressure_A > m.current_limit:
        add("rated_pressure_current_above_limit", "warning",
            f"holding the rated {r.pressure / 1e6:.3g} MPa needs "
            f"{q.current_for_rated_pressure_A:.4g} A, above the current limit "
            f"{m.current_limit:.4g} A",
            current_for_rated_pressure_A=q.current_for_rated_pressure_A,
            current_limit_A=m.current_limit)
    if r.bandwidth_hz > q.hydraulic_natural_frequency_hz:
        add("bandwidth_above_hydraulic", "warning",
            f"rated bandwidth {r.bandwidth_hz:.3g} Hz is above the hydraulic natural frequency "
            f"{q.hydraulic_natural_frequency_hz:.3g} Hz",
            bandwidth_hz=r.bandwidth_hz,
            hydraulic_natural_frequency_hz=q.hydraulic_natural_frequency_hz)
    if q.holding_speed_fraction > HOLDING_SPEED_FRACTION_INFO:
        add("leakage_holding_speed", "info",
            f"leakage Lc = {c.leakage:.3g} m^3/(s*Pa) loses "
            f"{q.leakage_flow_at_load_m3_s * 6e4:.3g} L/min at the holding "
            f"{q.holding_pressure_Pa / 1e6:.3g} MPa: the pump must turn at "
            f"{q.holding_speed_rad_s:.4g} rad/s ({100 * q.holding_speed_fraction:.0f}% of the "
            f"{q.speed_for_rated_piston_speed_rad_s:.4g} rad/s of the rated piston speed) and "
            f"draw {q.holding_current_A:.3g} A just to hold position",
            holding_speed_rad_s=q.holding_speed_rad_s,
            leakage_flow_m3_s=q.leakage_flow_at_load_m3_s,
            holding_speed_fraction=q.holding_speed_fraction, holding_current_A=q.holding_current_A)
    if q.reflected_inertia_ratio > REFLECTED_INERTIA_RATIO_INFO:
        add("reflected_inertia_large", "info",
            f"motor inertia reflected to the piston Ja*(A/Dp)^2 = {q.reflected_inertia_kg:.4g} kg "
            f"is {q.reflected_inertia_ratio:.1f}x the {ld.mass:.4g} kg load mass: the motor, not "
            "the load, dominates the mechanical inertia",
            reflected_inertia_kg=q.reflected_inertia_kg, load_mass_kg=ld.mass,
            ratio=q.reflected_inertia_ratio)
    ratio = q.torque_to_back_emf_ratio
    if abs(ratio - 1) > KT_KE_TOLERANCE:
        add("kt_ke_ratio", "info",
            f"Kt/Ke = {m.torque_constant:.4g}/{m.back_emf_constant:.4g} = {ratio:.4g}: the motor "
            "model does not conserve power (Kt*i*omega != Ke*omega*i) unless this is a "
            "three-phase convention (docs/equations.md §1); kept as given",
            torque_to_back_emf_ratio=ratio)
    if q.hydraulic_damping_ratio < LOW_DAMPING_INFO:
        add("low_hydraulic_damping", "info",
            f"the pressure-velocity mode at {q.hydraulic_natural_frequency_hz:.3g} Hz is damped "
            f"only zeta = {q.hydraulic_damping_ratio:.3g} (motor speed held)",
            hydraulic_damping_ratio=q.hydraulic_damping_ratio,
            hydraulic_natural_frequency_hz=q.hydraulic_natural_frequency_hz)
    return sorted(out, key=lambda f: f.severity != "warning")


def warn_if_implausible(model: Model, stacklevel: int = 2) -> list[Finding]:
    """Issue an :class:`EhaPlausibilityWarning` for every "warning" finding of ``model``.

    Returns all findings (infos included) so that callers can report them. ``stacklevel``
    counts from the caller of this function, as in :func:`warnings.warn`: 1 attributes the
    warning to that caller, 2 (default) to its caller (the user of a function calling this).

    Examples
    --------
    >>> import warnings
    >>> from eha_design.params import load_model
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     _ = warn_if_implausible(load_model("wang2021_as_printed"))
    >>> len(caught) > 0
    True
    """
    findings = plausibility(model)
    for f in findings:
        if f.severity == "warning":
            warnings.warn(f"model {model.name!r}: {f.message} [{f.code}]",
                          EhaPlausibilityWarning, stacklevel=stacklevel + 1)
    return findings

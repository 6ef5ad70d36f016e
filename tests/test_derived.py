"""Tests of eha_design.derived: hand-computed quantities and the plausibility rules.

The expected numbers are computed here from the values printed in the paper's Table 1 / 2
(typed as literals), not from the model objects, so that a wrong key or formula shows up.
"""

import json
import math
import warnings

import numpy as np
import pytest
import sympy as sp

from eha_design import plant
from eha_design.derived import (
    EhaPlausibilityWarning,
    derived_quantities,
    hydraulic_mode_closed_form,
    max_reachable_position,
    plausibility,
    pressure_needed_for_position,
    steady_motion,
    warn_if_implausible,
)
from eha_design.errors import ParameterError
from eha_design.params import load_model

# Table 1 / Table 2 / Section 5.2 of the paper, SI.
A, DP, V0, BETA, LC, BC, M = 1.134e-3, 3.98e-7, 4e-4, 6.86e8, 2.5e-11, 1000.0, 243.0
R, L, KT, KE, JA, BM, UBUS = 0.2, 1.33e-3, 0.351, 0.234, 4e-4, 6e-4, 270.0
P_RATED, V_RATED, FL, KS_PRINTED = 11e6, 0.3, 5000.0, 8e8


def codes(findings, severity=None):
    return {f.code for f in findings if severity is None or f.severity == severity}


def by_code(findings):
    return {f.code: f for f in findings}


@pytest.fixture(scope="module")
def q(model):
    return derived_quantities(model)


@pytest.fixture(scope="module")
def q_printed(model_as_printed):
    return derived_quantities(model_as_printed)


# ----------------------------------------------------------------------------- hand values
def test_hand_computed_quantities(q):
    # Same arithmetic in a different order: 1e-12 relative.
    exact = {
        "hydraulic_gain_Pa_m3": 4 * BETA / V0,
        "hydraulic_stiffness_N_m": 4 * BETA * A**2 / V0,
        "electrical_time_constant_s": L / R,
        "no_load_speed_rad_s": UBUS / KE,
        "no_load_piston_speed_m_s": DP * UBUS / KE / A,
        "speed_for_rated_piston_speed_rad_s": A * V_RATED / DP,
        "reflected_inertia_kg": JA * (A / DP) ** 2,
        "reflected_inertia_ratio": JA * (A / DP) ** 2 / M,
        "max_force_at_rated_pressure_N": P_RATED * A,
        "torque_to_back_emf_ratio": KT / KE,
        "holding_pressure_Pa": FL / A,
        "leakage_flow_at_load_m3_s": LC * FL / A,
        "holding_speed_rad_s": LC * (FL / A) / DP,
        # Holding: pump torque Dp dp plus the viscous torque of the leakage speed, over Kt.
        "holding_current_A": (DP * FL / A + BM * LC * (FL / A) / DP) / KT,
        "holding_voltage_V": R * (DP * FL / A + BM * LC * (FL / A) / DP) / KT
        + KE * LC * (FL / A) / DP,
        "current_for_rated_pressure_A": (DP * P_RATED + BM * LC * P_RATED / DP) / KT,
        "holding_current_fraction": (DP * FL / A + BM * LC * (FL / A) / DP) / KT / 30.0,
        "holding_speed_fraction": (LC * (FL / A) / DP) / (A * V_RATED / DP),
    }
    for key, val in exact.items():
        np.testing.assert_allclose(getattr(q, key), val, rtol=1e-12, err_msg=key)
    assert q.max_reachable_position_m == math.inf
    assert q.stiffness_ratio == 0.0


def test_rated_speed_under_load_by_hand(q):
    """Steady motion at 0.3 m/s against 5 kN: A dp = FL + Bc v; Dp w = A v + Lc dp."""
    dp = (FL + BC * V_RATED) / A
    w = (A * V_RATED + LC * dp) / DP
    i = (DP * dp + BM * w) / KT
    np.testing.assert_allclose(q.speed_for_rated_piston_speed_under_load_rad_s, w, rtol=1e-12)
    np.testing.assert_allclose(q.current_for_rated_piston_speed_under_load_A, i, rtol=1e-12)
    np.testing.assert_allclose(q.voltage_for_rated_piston_speed_under_load_V, R * i + KE * w,
                               rtol=1e-12)


def test_as_printed_reachable_position_and_pressure_for_50mm(q_printed, model_as_printed):
    reach = (P_RATED * A - FL) / KS_PRINTED
    np.testing.assert_allclose(q_printed.max_reachable_position_m, reach, rtol=1e-12)
    assert 9.3e-6 < reach < 9.4e-6  # micrometres, as docs/equations.md §7 says
    np.testing.assert_allclose(pressure_needed_for_position(model_as_printed, 0.05),
                               (FL + KS_PRINTED * 0.05) / A, rtol=1e-12)
    np.testing.assert_allclose(q_printed.stiffness_ratio, KS_PRINTED / (4 * BETA * A**2 / V0),
                               rtol=1e-12)
    # "~90x the hydraulic stiffness" (docs/equations.md §7)
    assert 90 < q_printed.stiffness_ratio < 91


def test_max_reachable_position_at_a_given_pressure(model_as_printed, model):
    np.testing.assert_allclose(max_reachable_position(model_as_printed, pressure=20e6),
                               (20e6 * A - FL) / KS_PRINTED, rtol=1e-12)
    # Ks = 0: any position, unless the load alone needs more than the pressure.
    assert max_reachable_position(model, pressure=5e6) == math.inf
    assert max_reachable_position(model, pressure=1e6) == -math.inf


def test_steady_motion_at_rest_equals_plant_equilibrium(model, model_as_printed):
    """Two routes to the holding point: solving rhs = 0 (CasADi Jacobians) and the closed
    form of plant.equilibrium."""
    for m in (model, model_as_printed):
        for pos in (0.0, 0.03):
            s = steady_motion(m, 0.0, pos)
            op = plant.equilibrium(m, position=pos)
            np.testing.assert_allclose(s.x, op.x, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(s.U, op.U, rtol=1e-12)


def test_steady_motion_is_a_steady_state(model):
    s = steady_motion(model, velocity=-0.12, position=0.02)
    dx = plant.rhs_numeric(0.0, s.x, s.U, model)
    # Residual relative to the cancelling terms (dp ~ 1e6 Pa times gains ~ 1e7): ~1e-3 absolute.
    np.testing.assert_allclose(dx, [-0.12, 0, 0, 0, 0], atol=1e-6 * np.abs(s.x).max())
    assert s.x[1] == -0.12


# ----------------------------------------------------------------------------- hydraulic mode
def test_closed_form_is_the_textbook_formula():
    w, z = hydraulic_mode_closed_form()
    P = plant.P
    A_, M_, Lc, Bc = P["cylinder.area"], P["load.mass"], P["cylinder.leakage"], \
        P["cylinder.viscous_friction"]
    k = 4 * P["cylinder.bulk_modulus"] / P["cylinder.volume"]
    wh = sp.sqrt(k * (A_**2 + Lc * Bc) / M_)
    assert sp.simplify(w - wh) == 0
    assert sp.simplify(z - (Bc / M_ + k * Lc) / (2 * wh)) == 0


@pytest.mark.parametrize("name", ["wang2021", "compact_eha"])
def test_hydraulic_mode_eigenvalues_equal_closed_form_when_ks_is_zero(name):
    rng = np.random.default_rng(7)
    base = load_model(name)
    models = [base] + [base.with_values({k: base.value(k) * float(np.exp(rng.uniform(-1, 1)))
                                         for k in ("cylinder.area", "cylinder.leakage",
                                                   "cylinder.viscous_friction", "load.mass",
                                                   "cylinder.bulk_modulus")})
                       for _ in range(5)]
    for m in models:
        d = derived_quantities(m)
        # numpy eigenvalues of a 3x3 block vs the closed form: ~1e-12 relative.
        np.testing.assert_allclose(d.hydraulic_natural_frequency_rad_s,
                                   d.hydraulic_natural_frequency_closed_form_rad_s, rtol=1e-9)
        np.testing.assert_allclose(d.hydraulic_damping_ratio,
                                   d.hydraulic_damping_ratio_closed_form, rtol=1e-9)
        np.testing.assert_allclose(d.hydraulic_natural_frequency_hz,
                                   d.hydraulic_natural_frequency_rad_s / (2 * np.pi), rtol=1e-15)


def test_overdamped_hydraulic_mode_matches_closed_form(model):
    """Bc large: three real roots (0 and two negative); zeta > 1 from the two nonzero ones."""
    d = derived_quantities(model.with_values({"cylinder.viscous_friction": 2e5}))
    assert d.hydraulic_damping_ratio > 1
    np.testing.assert_allclose(d.hydraulic_damping_ratio, d.hydraulic_damping_ratio_closed_form,
                               rtol=1e-9)
    np.testing.assert_allclose(d.hydraulic_natural_frequency_rad_s,
                               d.hydraulic_natural_frequency_closed_form_rad_s, rtol=1e-9)


def test_compact_model_states_every_value_as_an_assumption():
    m = load_model("compact_eha")
    assert m.source.startswith("assumption")
    assert len(m.sources) == 24  # every key of the file, friction_torque included
    assert all(text.startswith("assumption: ") for text in m.sources.values())


def test_paper_hydraulic_mode_by_hand(q):
    k = 4 * BETA / V0
    wh = math.sqrt(k * (A**2 + LC * BC) / M)
    np.testing.assert_allclose(q.hydraulic_natural_frequency_rad_s, wh, rtol=1e-9)
    np.testing.assert_allclose(q.hydraulic_damping_ratio, (BC / M + k * LC) / (2 * wh),
                               rtol=1e-9)


def test_hydraulic_mode_with_ks_comes_from_the_cubic(q_printed):
    """With Ks > 0 the (x, v, dp) polynomial is s^3 - A3 s^2 - A2 s - A1 (reduced form)."""
    k = 4 * BETA / V0
    a3, a2, a1 = -(k * LC + BC / M), -(k * A**2 + k * LC * BC + KS_PRINTED) / M, \
        -k * LC * KS_PRINTED / M
    roots = np.roots([1, -a3, -a2, -a1])
    pair = roots[np.abs(roots.imag) > 0]
    np.testing.assert_allclose(q_printed.hydraulic_natural_frequency_rad_s,
                               abs(pair[0]), rtol=1e-9)
    np.testing.assert_allclose(q_printed.hydraulic_damping_ratio,
                               -pair[0].real / abs(pair[0]), rtol=1e-6)


# ----------------------------------------------------------------------------- plausibility
def test_as_printed_is_flagged_with_numbers(model_as_printed):
    found = by_code(plausibility(model_as_printed))
    assert {"stiffness_above_hydraulic", "stroke_unreachable", "step_unreachable"} <= \
        codes(found.values(), "warning")
    step = found["step_unreachable"]
    reach_um = (P_RATED * A - FL) / KS_PRINTED * 1e6
    p50_mpa = (FL + KS_PRINTED * 0.05) / A / 1e6
    assert f"{reach_um:.3g} um" in step.message          # "9.34 um"
    assert f"{p50_mpa:.5g} MPa" in step.message          # "35278 MPa"
    assert "50 mm" in step.message
    np.testing.assert_allclose(step.values["pressure_for_step_Pa"], p50_mpa * 1e6, rtol=1e-12)
    np.testing.assert_allclose(found["stroke_unreachable"].values["reachable_position_m"],
                               reach_um * 1e-6, rtol=1e-12)
    np.testing.assert_allclose(found["stiffness_above_hydraulic"].values["ratio"],
                               KS_PRINTED / (4 * BETA * A**2 / V0), rtol=1e-12)


@pytest.mark.parametrize("name", ["wang2021", "compact_eha"])
def test_shipped_plausible_models_have_no_warning(name):
    found = plausibility(load_model(name))
    assert codes(found, "warning") == set(), [f.message for f in found]


def test_paper_model_infos(model):
    """docs/equations.md §7: large leakage, reflected inertia >> load, Kt/Ke = 1.5."""
    found = by_code(plausibility(model))
    assert {"leakage_holding_speed", "reflected_inertia_large", "kt_ke_ratio"} <= \
        codes(found.values(), "info")
    np.testing.assert_allclose(found["reflected_inertia_large"].values["ratio"],
                               JA * (A / DP) ** 2 / M, rtol=1e-12)
    assert "13.4x" in found["reflected_inertia_large"].message
    assert "277 rad/s" in found["leakage_holding_speed"].message
    assert "1.5" in found["kt_ke_ratio"].message


@pytest.mark.parametrize("changes,code,severity", [
    ({"motor.bus_voltage": 50.0}, "rated_speed_above_no_load", "warning"),
    ({"motor.bus_voltage": 50.0}, "holding_voltage_above_bus", "warning"),
    ({"motor.current_limit": 10.0}, "rated_pressure_current_above_limit", "warning"),
    ({"motor.current_limit": 10.0}, "holding_current_large", "info"),
    ({"motor.current_limit": 5.0}, "holding_current_above_limit", "warning"),
    ({"load.force": 20e3}, "load_above_rated_force", "warning"),
    ({"ratings.force": 20e3}, "rated_force_above_pressure", "warning"),
    ({"ratings.bandwidth_hz": 50.0}, "bandwidth_above_hydraulic", "warning"),
    ({"cylinder.viscous_friction": 0.0, "cylinder.leakage": 1e-13}, "low_hydraulic_damping",
     "info"),
    ({"load.stiffness": 1e8}, "stiffness_above_hydraulic", "warning"),
    ({"load.stiffness": 1e8}, "step_unreachable", "warning"),
])
def test_each_rule_fires(model, changes, code, severity):
    found = by_code(plausibility(model.with_values(changes)))
    assert code in found, sorted(found)
    assert found[code].severity == severity
    assert found[code].values and all(isinstance(v, float) for v in found[code].values.values())


def test_rules_stay_silent_when_the_condition_is_absent(model):
    fine = model.with_values({"motor.torque_constant": 0.234, "cylinder.leakage": 1e-12})
    assert {"kt_ke_ratio", "leakage_holding_speed"}.isdisjoint(codes(plausibility(fine)))
    # Ks just below 10x the hydraulic stiffness: reachable and not flagged as stiff.
    soft = model.with_values({"load.stiffness": 5e7})
    assert "stiffness_above_hydraulic" not in codes(plausibility(soft))
    assert (P_RATED * A - FL) / 5e7 < 0.1  # but the stroke is out of reach:
    assert "stroke_unreachable" in codes(plausibility(soft))


def test_custom_steps(model):
    stiff = model.with_values({"load.stiffness": 2e6})  # reach (12474 - 5000)/2e6 = 3.7 mm
    found = by_code(plausibility(stiff, steps=(0.001, 0.002, 0.005)))
    assert "steps of 5 mm" in found["step_unreachable"].message
    assert "step_unreachable" not in codes(plausibility(stiff, steps=(0.001, 0.002)))


def test_warn_if_implausible(model, model_as_printed):
    with pytest.warns(EhaPlausibilityWarning) as record:
        found = warn_if_implausible(model_as_printed, stacklevel=1)
    messages = [str(w.message) for w in record]
    # One warning per "warning" finding, each naming the model and its code.
    assert len(messages) == len(codes(found, "warning")) == 3
    assert any("9.34 um" in m and "[stroke_unreachable]" in m for m in messages)
    assert all(m.startswith("model 'wang2021_as_printed': ") for m in messages)
    assert all(w.filename == __file__ for w in record)  # stacklevel=1: points at this call
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        found = warn_if_implausible(model)
    assert codes(found, "info")  # the infos are returned, not warned
    assert issubclass(EhaPlausibilityWarning, UserWarning)


def test_to_dict_is_json_ready(q_printed, model_as_printed, model):
    data = derived_quantities(model).to_dict()
    assert data["max_reachable_position_m"] == "inf"
    assert len(data["open_loop_poles_rad_s"]) == 5
    json.dumps(data, allow_nan=False)
    json.dumps(q_printed.to_dict(), allow_nan=False)
    json.dumps([f.to_dict() for f in plausibility(model_as_printed)], allow_nan=False)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [math.nan, math.inf, "fast", True])
def test_steady_motion_rejects_bad_velocity(model, bad):
    with pytest.raises(ParameterError, match="velocity must be a finite number"):
        steady_motion(model, velocity=bad)
    with pytest.raises(ParameterError, match="position must be a finite number"):
        steady_motion(model, position=bad)


@pytest.mark.parametrize("bad", [-0.01, math.nan, "far"])
def test_pressure_needed_rejects_bad_position(model, bad):
    with pytest.raises(ParameterError, match=r"position must be a finite number >= 0 m; "
                                             f"received {bad!r}"):
        pressure_needed_for_position(model, bad)


@pytest.mark.parametrize("bad", [0.0, -1e6, math.inf])
def test_max_reachable_rejects_bad_pressure(model, bad):
    with pytest.raises(ParameterError, match=r"pressure must be a finite number > 0 Pa"):
        max_reachable_position(model, pressure=bad)

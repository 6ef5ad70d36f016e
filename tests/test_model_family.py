"""The shipped model family (``models/*.toml``): each file loads, is physically plausible and its
derived quantities land in the class its header claims.

The classes are checked against the derived quantities of :mod:`eha_design.derived` (computed
from the plant's eigenvalues, not from the files' comments), with the thresholds the file
headers state; the sample time is the default outer-loop sample time of the tuning targets.
"""

import math

import pytest

from eha_design.model.derived import (
    LOW_DAMPING_INFO,
    derived_quantities,
    max_reachable_position,
    plausibility,
)
from eha_design.model.params import MODELS_DIR, load_model
from eha_design.tuning.cascade import CascadeTargets

SHIPPED = sorted(p.stem for p in MODELS_DIR.glob("*.toml"))
#: Shipped to show the plausibility check (Table 1's Ks = 8e8 N/m): warnings expected.
IMPLAUSIBLE = {"wang2021_as_printed"}
#: Default outer-loop sample time [s] (200 Hz) and its Nyquist frequency pi/Ts [rad/s].
TS = CascadeTargets().position.sample_time
NYQUIST = math.pi / TS


def test_the_family_has_at_least_six_models():
    assert len(SHIPPED) >= 6, SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_model_is_plausible_at_its_own_steps(name):
    model = load_model(name)
    # The benchmark's steps (5, 15, 50 % of the stroke) as well as the paper's absolute ones.
    steps = tuple(f * model.cylinder.stroke for f in (0.05, 0.15, 0.5))
    warnings_ = [f.code for f in plausibility(model) + plausibility(model, steps)
                 if f.severity == "warning"]
    if name in IMPLAUSIBLE:
        assert "stroke_unreachable" in warnings_
    else:
        assert warnings_ == []


def _q(name):
    return derived_quantities(load_model(name))


def test_aerospace_eha_is_small_fast_and_far_above_nyquist():
    m, q = load_model("aerospace_fcs_20kn"), _q("aerospace_fcs_20kn")
    assert 15e3 <= m.ratings.force <= 25e3            # a ~20 kN flight-control actuator
    assert m.cylinder.stroke <= 0.1
    # "far above": the header claims 3471 rad/s, 5.5x pi/Ts at 200 Hz.
    assert q.hydraulic_natural_frequency_rad_s > 5 * NYQUIST
    assert q.hydraulic_natural_frequency_rad_s == pytest.approx(3471, rel=1e-3)


def test_press_is_large_and_slow():
    m, q = load_model("industrial_press_100kn"), _q("industrial_press_100kn")
    assert m.ratings.force >= 100e3 and m.cylinder.stroke == 0.5
    # Slow: the hydraulic mode is below a third of Nyquist, so the controller keeps its model.
    assert q.hydraulic_natural_frequency_rad_s < NYQUIST / 3


@pytest.mark.parametrize("name", ["compact_eha", "aerospace_fcs_20kn"])
def test_hydraulic_mode_above_nyquist(name):
    assert _q(name).hydraulic_natural_frequency_rad_s > NYQUIST


@pytest.mark.parametrize("name", ["wang2021", "industrial_press_100kn",
                                  "lightly_damped_test_rig", "valve_actuator_spring"])
def test_hydraulic_mode_below_nyquist(name):
    assert _q(name).hydraulic_natural_frequency_rad_s < NYQUIST


def test_elastic_load_is_reachable_and_well_within_the_rated_force():
    m, q = load_model("valve_actuator_spring"), _q("valve_actuator_spring")
    ld = m.load
    assert ld.stiffness > 0
    # Spring force over the whole stroke plus the constant load: at most 60 % of the rating.
    assert ld.force + ld.static_friction + ld.stiffness * m.cylinder.stroke \
        <= 0.6 * m.ratings.force
    assert max_reachable_position(m) > 2 * m.cylinder.stroke
    # The spring is elastic load, not a wall: far below the oil column's stiffness.
    assert 0 < q.stiffness_ratio < 0.01


def test_lightly_damped_model_is_lightly_damped():
    q = _q("lightly_damped_test_rig")
    assert q.hydraulic_damping_ratio < LOW_DAMPING_INFO / 2
    # Closed form and eigenvalues agree for Ks = 0 (1e-6: eigenvalue round-off only).
    assert q.hydraulic_damping_ratio == pytest.approx(q.hydraulic_damping_ratio_closed_form,
                                                      rel=1e-6)
    codes = {f.code for f in plausibility(load_model("lightly_damped_test_rig"))}
    assert "low_hydraulic_damping" in codes


@pytest.mark.parametrize("name", sorted(set(SHIPPED) - IMPLAUSIBLE - {"lightly_damped_test_rig"}))
def test_other_models_are_not_lightly_damped(name):
    assert _q(name).hydraulic_damping_ratio >= LOW_DAMPING_INFO

"""The RK4 substep rule (:func:`eha_design.sim.run.substeps_for`).

Independent truths: the eigenvalues of the continuous part, taken by the rule from the graph's
rhs, equal those of the loop assembled here by hand from the linearised plant
(:func:`eha_design.model.plant.linearize`) and the PI gains; the rule's count is the smallest
with |lambda_max| h <= bound; and a fast model integrated with it stays within 1 um of the
reference integrator (SciPy LSODA) where the old fixed count of 10 did not meet the bound.
"""

import math

import numpy as np
import pytest

from eha_design.errors import ParameterError
from eha_design.model.params import load_model
from eha_design.model.plant import linearize
from eha_design.sim.run import (
    MAX_SUBSTEPS,
    RK4_STABILITY_RADIUS,
    RK4_STEP_BOUND,
    continuous_eigenvalues,
    simulate,
    substeps_for,
)
from eha_design.tuning.resolve import design_for


def hand_loop_matrix(model, design):
    """9x9 A of plant + continuous speed PI + current PI + Butterworth, no limit active.

    States [x, v, dp, omega, i, speed_integral, current_integral, y_f, dy_f]; u* held.
    i_ref = kp_s (u* - omega) + I_s, U = kp_c (i_ref - i) + I_c, I_s' = ki_s (u* - omega),
    I_c' = ki_c (i_ref - i), y_f'' = wc^2 (x - y_f) - sqrt(2) wc y_f'.
    """
    lin = linearize(model)
    Ap, bU = np.asarray(lin.A), np.asarray(lin.B)[:, 0]
    ks, kis = design.speed_loop.kp, design.speed_loop.ki
    kc, kic = design.current_loop.kp, design.current_loop.ki
    wc = 2 * math.pi * design.feedback_filter_hz
    # d i_ref / d state and d U / d state (rows over the 9 states).
    di_ref = np.zeros(9)
    di_ref[3], di_ref[5] = -ks, 1.0
    dU = kc * di_ref
    dU[4] -= kc
    dU[6] = 1.0
    A = np.zeros((9, 9))
    A[:5, :5] = Ap
    A[:5] += np.outer(bU, dU)
    A[5, 3] = -kis
    A[6] = kic * di_ref
    A[6, 4] -= kic
    A[7, 8] = 1.0
    A[8, 0], A[8, 7], A[8, 8] = wc**2, -wc**2, -math.sqrt(2) * wc
    return A


@pytest.mark.parametrize("name", ["wang2021", "aerospace_fcs_20kn"])
def test_eigenvalues_match_the_hand_assembled_loop(name):
    model = load_model(name)
    design = design_for(model)
    rule = np.sort_complex(continuous_eigenvalues(model, design)[:9])
    hand = np.sort_complex(np.linalg.eigvals(hand_loop_matrix(model, design)))
    # Same linear map built two ways: agreement to eigenvalue round-off, 1e-6 of |lambda|max.
    assert np.allclose(rule, hand, atol=1e-6 * np.abs(hand).max())


@pytest.mark.parametrize("name", ["wang2021", "compact_eha", "aerospace_fcs_20kn"])
def test_rule_is_the_smallest_count_meeting_the_bound(name):
    model = load_model(name)
    design = design_for(model)
    lam = np.abs(continuous_eigenvalues(model, design)).max()
    n = substeps_for(model, design)
    Ts = design.sample_time
    assert lam * Ts / n <= RK4_STEP_BOUND
    assert n == 1 or lam * Ts / (n - 1) > RK4_STEP_BOUND
    # A tighter bound never needs fewer substeps.
    assert substeps_for(model, design, bound=RK4_STEP_BOUND / 2) >= 2 * n - 1


def test_fast_model_gets_more_substeps_and_stays_within_1um_of_the_reference():
    model = load_model("aerospace_fcs_20kn")
    design = design_for(model)
    n = substeps_for(model, design)
    # 3479 rad/s at 5 ms: the old fixed 10 substeps gave |lambda| h = 1.74 > 1.
    assert n > 10
    step = 0.15 * model.cylinder.stroke
    res = simulate(model, "pid", step, 0.3, design)
    assert res.meta["n_sub"] == n
    ref = simulate(model, "pid", step, 0.3, design, backend="reference")
    assert np.abs(res.x - ref.x).max() < 1e-6


def test_unstable_or_out_of_range_substeps_are_rejected():
    model = load_model("aerospace_fcs_20kn")
    design = design_for(model)
    # |lambda| Ts / 6 = 2.9 > 2.6: RK4 would diverge (the optimiser's fixed 5 went NaN).
    need = math.ceil(np.abs(continuous_eigenvalues(model, design)).max() * design.sample_time
                     / RK4_STABILITY_RADIUS)
    with pytest.raises(ParameterError, match=f"n_sub = 6 is unstable.*>= {need}"):
        simulate(model, "pid", 0.01, 0.05, design, n_sub=6)
    with pytest.raises(ParameterError, match=f"above MAX_SUBSTEPS = {MAX_SUBSTEPS}"):
        substeps_for(model, design, sample_time=0.2)
    for bad in (0.0, -1.0, 3.0, True):
        with pytest.raises(ParameterError, match="bound must lie in"):
            substeps_for(model, design, bound=bad)
    with pytest.raises(ParameterError, match="sample_time must be a finite number > 0 s"):
        substeps_for(model, design, sample_time=float("nan"))

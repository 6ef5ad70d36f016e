"""Tests of eha_design.metrics against analytic truths of first- and second-order responses."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eha_design import metrics as m
from eha_design.errors import ParameterError


def second_order_step(t, zeta, wn):
    """Unit step response of wn² / (s² + 2ζ wn s + wn²), 0 < ζ < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    c = zeta / math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + c * np.sin(wd * t))


# ----------------------------------------------------------------------------- overshoot


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.707, 0.9])
def test_overshoot_of_second_order_matches_exp_formula(zeta):
    wn, dt = 10.0, 1e-4
    t = np.arange(0.0, 5.0 + dt / 2, dt)
    y = second_order_step(t, zeta, wn)
    over, pct = m.overshoot(t, y, 0.0, 1.0)
    expected = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    # The sampled peak misses the true one by at most half a step: error <= |y''| (dt/2)² / 2
    # <= wn² (dt/2)² / 2 = 1.25e-7; atol 1e-6 covers it with margin.
    np.testing.assert_allclose(over, expected, rtol=0, atol=1e-6)
    np.testing.assert_allclose(pct, 100 * expected, rtol=0, atol=1e-4)


def test_overshoot_zero_for_critically_damped():
    t = np.linspace(0.0, 5.0, 5001)
    y = 1.0 - (1.0 + 5.0 * t) * np.exp(-5.0 * t)
    assert m.overshoot(t, y, 0.0, 1.0) == (0.0, 0.0)


def test_overshoot_negative_step_counts_excursion_below():
    t = np.linspace(0.0, 5.0, 50001)
    y = -0.05 * second_order_step(t, 0.5, 10.0)
    over, pct = m.overshoot(t, y, 0.0, -0.05)
    expected = math.exp(-math.pi * 0.5 / math.sqrt(0.75))
    # Same grid argument as above, scaled by the 0.05 m step.
    np.testing.assert_allclose(over, 0.05 * expected, rtol=0, atol=1e-8)
    np.testing.assert_allclose(pct, 100 * expected, rtol=0, atol=1e-5)


# ----------------------------------------------------------------------------- settling, rise


@pytest.mark.parametrize("tc", [0.05, 0.2, 1.0])
def test_two_percent_settling_of_first_order_is_T_ln50(tc):
    t = np.linspace(0.0, 10 * tc, 10001)
    y = np.exp(-t / tc)
    last = m.settling_time_last_entry(t, y, 0.0, band=0.02)
    first = m.settling_time_first_entry(t, y, 0.0, band=0.02)
    # Linear interpolation of the band crossing errs by about dt²/(8 T) = 1.25e-7 T here.
    np.testing.assert_allclose(last, tc * math.log(50), rtol=1e-6, atol=0)
    assert first == last  # monotone response: entering once is settling


def test_settling_on_nonuniform_grid():
    rng = np.random.default_rng(1)
    t = np.sort(np.concatenate([[0.0, 3.0], rng.uniform(0.0, 3.0, 4000)]))
    y = 0.015 * (1.0 - np.exp(-t / 0.2))
    # Gaps up to ~0.01 s: interpolation error <= dt_max²/(8 T) ~ 1e-4 s.
    np.testing.assert_allclose(
        m.settling_time_last_entry(t, y, 0.015, band=0.02), 0.2 * math.log(50), atol=2e-4, rtol=0
    )


def test_first_entry_precedes_last_entry_on_a_bouncing_response():
    # Piecewise linear data, so the interpolated crossings are exact (up to rounding): with
    # target 0 and a unit step the band is ±0.01; the response enters it at t = 1.5, leaves it,
    # re-enters at t = 3 + 0.02/0.035 and stays.
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    y = np.array([-1.0, -0.02, 0.0, 0.03, -0.005, 0.0])
    np.testing.assert_allclose(m.settling_time_first_entry(t, y, 0.0), 1.5, rtol=1e-12, atol=0)
    np.testing.assert_allclose(
        m.settling_time_last_entry(t, y, 0.0), 3.0 + 0.02 / 0.035, rtol=1e-12, atol=0
    )


def test_never_settled_is_inf_and_always_inside_is_zero():
    t = np.linspace(0, 1, 11)
    assert m.settling_time_last_entry(t, t * 0.5, 1.0) == math.inf
    assert m.settling_time_first_entry(t, t * 0.5, 1.0) == math.inf
    y = np.ones_like(t)
    assert m.settling_time_last_entry(t, y, 1.0, step=1.0) == 0.0
    # A record that ends outside after having been inside: not settled.
    y2 = np.where(t < 0.95, 1.0, 1.5)
    assert m.settling_time_first_entry(t, y2, 1.0, step=1.0) == 0.0
    assert m.settling_time_last_entry(t, y2, 1.0, step=1.0) == math.inf


def test_settling_measured_from_t_step():
    t = np.linspace(0.0, 6.0, 60001)
    y = np.where(t < 1.0, 0.0, 1.0 - np.exp(-(t - 1.0) / 0.5))
    st_ = m.settling_time_last_entry(t, y, 1.0, band=0.02, t_step=1.0)
    np.testing.assert_allclose(st_, 0.5 * math.log(50), rtol=1e-6, atol=0)


finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(
    y=st.lists(finite, min_size=2, max_size=40),
    dts=st.lists(st.floats(1e-3, 1.0), min_size=40, max_size=40),
    target=finite,
    band=st.floats(1e-3, 0.5),
    step=st.floats(0.05, 2.0),
    negative=st.booleans(),
)
def test_first_entry_never_after_last_entry(y, dts, target, band, step, negative):
    t = np.concatenate([[0.0], np.cumsum(dts[: len(y) - 1])])
    s = -step if negative else step
    first = m.settling_time_first_entry(t, y, target, band, s)
    last = m.settling_time_last_entry(t, y, target, band, s)
    assert 0.0 <= first <= last


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rise_time_of_first_order_is_T_ln9(sign):
    t = np.linspace(0.0, 2.0, 20001)
    y = sign * 0.05 * (1.0 - np.exp(-t / 0.2))
    # Interpolation error of each 10 %/90 % crossing ~ dt²/(8 T) = 6e-9 s.
    np.testing.assert_allclose(
        m.rise_time(t, y, 0.0, sign * 0.05), 0.2 * math.log(9), rtol=1e-6, atol=0
    )
    assert m.rise_time(t, 0.5 * y, 0.0, sign * 0.05) == math.inf


def test_steady_state_error_is_time_average_over_window():
    t = np.linspace(0.0, 10.0, 1001)
    y = np.where(t < 8.0, 0.0, 0.99)
    np.testing.assert_allclose(m.steady_state_error(t, y, 1.0, 1.0), 0.01, rtol=1e-12, atol=0)


# ----------------------------------------------------------------------------- integrals


def test_mae_mse_of_sine_error_over_whole_periods():
    amp, w = 0.003, 2 * math.pi * 0.5
    t = np.linspace(0.0, 5 * 2 * math.pi / w, 10001)
    r = amp * np.sin(w * t)
    y = np.zeros_like(t)
    # Trapezoid error of |sin| over π/1000 steps, kinks on grid points: ~ h²/12 = 8e-7 relative.
    np.testing.assert_allclose(m.mae(t, y, r), 2 * amp / math.pi, rtol=1e-5, atol=0)
    # The trapezoid rule is spectrally accurate for sin² over whole periods.
    np.testing.assert_allclose(m.mse(t, y, r), amp**2 / 2, rtol=1e-10, atol=0)
    tr = m.tracking_metrics(t, y, r)
    np.testing.assert_allclose(tr.rmse_m, amp / math.sqrt(2), rtol=1e-10, atol=0)
    np.testing.assert_allclose(tr.max_error_m, amp, rtol=1e-12, atol=0)  # peaks on the grid
    assert set(tr.to_dict()) == {"mae_m", "mse_m2", "rmse_m", "max_error_m"}


@pytest.mark.parametrize("a", [0.5, 2.0, 10.0])
def test_itae_and_iae_of_exponential_error(a):
    t = np.linspace(0.0, 60.0 / a, 60001)
    y = 1.0 - np.exp(-a * t)
    # Truncation at a·T = 60 is e^-60; trapezoid error ~ h² f'(0)/12 ~ 1e-7/a² relative to 1/a².
    np.testing.assert_allclose(m.itae(t, y, 1.0), 1.0 / a**2, rtol=1e-5, atol=0)
    np.testing.assert_allclose(m.iae(t, y, 1.0), 1.0 / a, rtol=1e-5, atol=0)


def test_itae_on_nonuniform_grid():
    rng = np.random.default_rng(7)
    t = np.sort(np.concatenate([[0.0, 20.0], rng.uniform(0.0, 20.0, 20000)]))
    y = 1.0 - np.exp(-2.0 * t)
    # Random gaps up to ~1e-2: trapezoid error ~ 1e-5 relative.
    np.testing.assert_allclose(m.itae(t, y, 1.0), 0.25, rtol=1e-4, atol=0)


def test_effort_and_chattering():
    t = np.linspace(0.0, 3.0, 301)
    np.testing.assert_allclose(m.control_effort(t, 2.0 * np.ones_like(t)), 12.0, rtol=1e-12)
    np.testing.assert_allclose(m.control_effort(t, -2.0 * np.ones_like(t), "abs"), 6.0, rtol=1e-12)
    ts = 0.005
    tk = np.arange(201) * ts
    square = 3.0 * (-1.0) ** np.arange(201)
    np.testing.assert_allclose(m.chattering(tk, square), 2 * 3.0 / ts, rtol=1e-12, atol=0)
    w = 2 * math.pi
    ts_ = np.linspace(0.0, 4.0, 4001)  # the sine's peaks fall on the grid
    np.testing.assert_allclose(
        m.chattering(ts_, 5.0 * np.sin(w * ts_)), 2 * 5.0 * w / math.pi, rtol=1e-9, atol=0
    )


def test_zero_order_hold_with_repeated_times_integrates_exactly():
    t = [0.0, 1.0, 1.0, 2.0, 2.0, 3.0]
    u = [1.0, 1.0, 3.0, 3.0, -1.0, -1.0]
    assert m.control_effort(t, u) == pytest.approx(11.0, rel=1e-15)
    assert m.chattering(t, u) == pytest.approx(6.0 / 3.0, rel=1e-15)


# ----------------------------------------------------------------------------- summaries


STEP_FIELDS = [
    "overshoot_m", "overshoot_pct", "settling_time_s", "settling_time_first_entry_s",
    "rise_time_s", "steady_state_error_m", "mae_m", "mse_m2", "iae_m_s", "itae_m_s2",
    "max_current_A", "max_voltage_V", "max_pressure_Pa", "effort_V2_s", "chattering_V_per_s",
]  # fmt: skip


def _run(sign):
    t = np.linspace(0.0, 3.0, 30001)
    y = sign * 0.015 * second_order_step(t, 0.6, 8.0)
    u = sign * 20.0 * np.exp(-t) * np.cos(9 * t)
    return t, y, u


def test_step_metrics_fields_and_values():
    t, y, u = _run(1.0)
    res = m.step_metrics(t, y, 0.015, 0.0, voltage=u, current=2 * u, pressure=1e5 * u)
    names = [f.name for f in dataclasses.fields(res)]
    assert names[: len(STEP_FIELDS)] == STEP_FIELDS
    d = res.to_dict()
    assert set(STEP_FIELDS) <= set(d)
    assert res.settling_time_first_entry_s <= res.settling_time_s
    np.testing.assert_allclose(res.max_voltage_V, 20.0, rtol=1e-12)
    np.testing.assert_allclose(res.max_pressure_Pa, 2e6, rtol=1e-12)
    np.testing.assert_allclose(res.overshoot_pct, 100 * math.exp(-math.pi * 0.6 / 0.8), atol=1e-4)
    bare = m.step_metrics(t, y, 0.015)
    assert bare.max_voltage_V is None and bare.effort_V2_s is None and bare.max_current_A is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.overshoot_m = 1.0


def test_negative_step_mirrors_positive():
    tp, yp, up = _run(1.0)
    tn, yn, un = _run(-1.0)
    pos = m.step_metrics(tp, yp, 0.015, 0.0, voltage=up, current=up, pressure=up).to_dict()
    neg = m.step_metrics(tn, yn, -0.015, 0.0, voltage=un, current=un, pressure=un).to_dict()
    # The mirror image is computed from negated samples: equal up to rounding of the negation.
    for key in pos:
        expected = -pos[key] if key == "steady_state_error_m" else pos[key]  # signed r - y
        np.testing.assert_allclose(neg[key], expected, rtol=1e-12, atol=1e-18, err_msg=key)


# ----------------------------------------------------------------------------- bad input


def test_bad_input_names_the_argument():
    t = np.linspace(0, 1, 5)
    with pytest.raises(ParameterError, match="y has 3 samples; expected 5"):
        m.overshoot(t, [0, 1, 1], 0.0, 1.0)
    with pytest.raises(ParameterError, match="t must be non-decreasing"):
        m.mae([0.0, 0.2, 0.1, 0.3], [0, 0, 0, 0], 0.0)
    with pytest.raises(ParameterError, match="y must be finite; sample 2"):
        m.settling_time_last_entry(t, [0, 1, np.nan, 1, 1], 1.0)
    with pytest.raises(ParameterError, match="t must be finite"):
        m.iae([0, np.inf], [0, 0], 0.0)
    with pytest.raises(ParameterError, match="voltage has 4 samples"):
        m.step_metrics(t, t, 1.0, 0.0, voltage=[1, 2, 3, 4])
    with pytest.raises(ParameterError, match="pressure must be finite"):
        m.step_metrics(t, t, 1.0, 0.0, pressure=[1, 2, np.nan, 4, 5])
    with pytest.raises(ParameterError, match="reference_value must differ from y0"):
        m.step_metrics(t, t, 0.0, 0.0)
    with pytest.raises(ParameterError, match="y_final_ref must differ from y0"):
        m.overshoot(t, t, 1.0, 1.0)
    with pytest.raises(ParameterError, match="band must be > 0"):
        m.settling_time_first_entry(t, t, 1.0, band=0.0)
    with pytest.raises(ParameterError, match="step must be nonzero"):
        m.settling_time_first_entry(t, np.ones(5), 1.0)
    with pytest.raises(ParameterError, match="measure must be 'square' or 'abs'"):
        m.control_effort(t, t, "l2")
    with pytest.raises(ParameterError, match="r has 2 samples"):
        m.mse(t, t, [0.0, 1.0])
    with pytest.raises(ParameterError, match="y must be 1-D"):
        m.mae(t, np.zeros((5, 2)), 0.0)
    with pytest.raises(ParameterError, match="t must have at least 2 samples"):
        m.chattering([0.0], [1.0])
    with pytest.raises(ParameterError, match="t_step"):
        m.itae(t, t, 1.0, t_step=5.0)
    with pytest.raises(ValueError):  # ParameterError is a ValueError
        m.rise_time(t, t, 0.0, 1.0, low=0.9, high=0.1)

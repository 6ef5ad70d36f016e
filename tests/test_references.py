"""Reference, load and voltage profiles: analytic derivatives checked by independent means."""

import math

import numpy as np
import pytest

from eha_design.errors import ParameterError
from eha_design.sim.references import (
    Constant,
    Samples,
    Sine,
    SmoothStep,
    Step,
    Trapezoid,
    as_profile,
)


def _fd_check(profile, t, h=1e-6):
    """Each analytic derivative equals the central difference of the one below it.

    Central differences have truncation error ~h^2 f''' and round-off ~eps f / h; with h = 1e-6
    s and the scales below (|f| <= 0.1, derivatives <= 1e6 per s^k) a 1e-5 relative tolerance
    covers both.
    """
    d = profile.derivatives(t)
    dp, dm = profile.derivatives(t + h), profile.derivatives(t - h)
    for k in range(3):
        fd = (dp[k] - dm[k]) / (2 * h)
        scale = np.max(np.abs(d[k + 1])) + 1e-12
        np.testing.assert_allclose(d[k + 1], fd, rtol=0, atol=1e-5 * scale)


def test_smooth_step_is_rest_to_rest_with_consistent_derivatives():
    r = SmoothStep(0.05, rise_time=0.3, t0=0.1, initial=0.01)
    _fd_check(r, np.linspace(0.11, 0.39, 57))
    ends = r.derivatives(np.array([0.1, 0.4]))
    np.testing.assert_allclose(ends[0], [0.01, 0.05], rtol=0, atol=1e-15)
    np.testing.assert_allclose(ends[1:], 0.0, atol=1e-12)
    # Symmetric polynomial: halfway at mid-rise; the peak velocity is 35/16 of the mean.
    mid = r.derivatives(np.array([0.25]))
    assert mid[0, 0] == pytest.approx(0.03, abs=1e-15)
    assert mid[1, 0] == pytest.approx(35 / 16 * 0.04 / 0.3, rel=1e-12)


def test_sine_defaults_start_at_rest_at_the_initial_position():
    r = as_profile("sine:0.01:2", initial=0.02)
    d0 = r.derivatives(np.array([0.0]))
    np.testing.assert_allclose(d0[:2, 0], [0.02, 0.0], atol=1e-15)
    t = np.linspace(0.0, 1.0, 101)
    x = r.value(t)
    assert x.min() >= 0.02 - 1e-15 and x.max() <= 0.04 + 1e-15
    _fd_check(r, t)
    # x''' = -(2 pi f)^2 x' for a sine (independent identity)
    d = r.derivatives(t)
    np.testing.assert_allclose(d[3], -(2 * math.pi * 2) ** 2 * d[1], rtol=1e-12, atol=1e-12)


def test_step_and_trapezoid_pieces():
    s = as_profile("step:0.05:0.2", initial=0.0)
    np.testing.assert_array_equal(s.value(np.array([0.0, 0.19, 0.2, 1.0])), [0, 0, 0.05, 0.05])
    assert not s.derivatives(np.array([0.2]))[1:].any()
    tr = Trapezoid(0.03, rise_time=0.1, hold_time=0.2, fall_time=0.05, initial=0.01)
    t = np.array([0.05, 0.2, 0.325, 0.5])
    d = tr.derivatives(t)
    np.testing.assert_allclose(d[0], [0.02, 0.03, 0.02, 0.01], atol=1e-15)
    np.testing.assert_allclose(d[1], [0.2, 0.0, -0.4, 0.0], atol=1e-15)  # slopes in m/s
    ramp = as_profile("ramp:0.05:0.5", initial=0.0)
    np.testing.assert_allclose(ramp.value(np.array([0.25, 2.0])), [0.025, 0.05])


def test_samples_reproduce_a_quintic_exactly():
    # A quintic B-spline interpolant reproduces polynomials up to degree 5 (spline theory).
    t = np.linspace(0.0, 1.0, 12)
    def poly(tt):
        return 0.01 + 0.02 * tt - 0.03 * tt**3 + 0.004 * tt**5
    s = Samples(t, poly(t))
    tq = np.linspace(0.05, 0.95, 19)
    d = s.derivatives(tq)
    np.testing.assert_allclose(d[0], poly(tq), rtol=0, atol=1e-13)
    np.testing.assert_allclose(d[1], 0.02 - 0.09 * tq**2 + 0.02 * tq**4, rtol=0, atol=1e-11)
    np.testing.assert_allclose(d[3], -0.18 + 0.24 * tq**2, rtol=0, atol=1e-8)


def test_as_profile_forms():
    assert isinstance(as_profile(0.05), Step)
    assert isinstance(as_profile("voltage:65"), Constant)
    assert as_profile("voltage:65").value(np.array([0.0, 1.0])).tolist() == [65.0, 65.0]
    assert isinstance(as_profile("smooth:0.05:0.2"), SmoothStep)
    assert isinstance(as_profile(Sine(0.01, 1.0)), Sine)


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("square:1", "is not understood"),
        ("sine:0.01", "sine takes 2..2 numbers"),
        ("step:abc", "must be numbers"),
        ("smooth:0.05:0", "rise_time must be > 0"),
        ("sine:0.01:-1", "frequency_hz must be > 0"),
        (True, "must be a number"),
        ((np.array([0.0, 0.0]), np.array([1.0, 2.0])), "strictly increasing"),
        ((np.array([0.0, 1.0]), np.array([1.0])), "same length"),
        ((np.array([0.0, 1.0]), np.array([1.0, np.nan])), "finite"),
    ],
)
def test_bad_profiles_are_rejected(spec, match):
    with pytest.raises(ParameterError, match=match):
        as_profile(spec)


def test_step_rejects_nan():
    with pytest.raises(ParameterError, match="step final value must be finite"):
        Step(float("nan"))

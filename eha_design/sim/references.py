"""Reference, load and voltage profiles, sampled with their analytic derivatives.

A profile gives, at the controller's sample times, the value and its first three time
derivatives (the SMC/DV-SMC laws use xd, xd', xd'', xd'''). Derivatives are analytic for the
built-in shapes; a raw step has zero derivatives (its impulse at the jump is not
representable and is left out, as a digital controller sees it); a ramp's or trapezoid's
velocity jumps at its corners and its acceleration is 0 between them (the corner impulses are
left out for the same reason); a user array is interpolated by a quintic B-spline.

Shapes (positions in m, times in s, SI throughout):

- :class:`Step` ``(final, t0=0, initial=None)``: ``initial`` before ``t0``, ``final`` from it.
- :class:`SmoothStep` ``(final, rise_time, t0=0, initial=None)``: the 7th-order polynomial
  ``s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`` with zero velocity, acceleration and jerk at both ends.
- :class:`Trapezoid` ``(final, rise_time, hold_time=inf, fall_time=None, t0=0, initial=None)``:
  linear rise, hold, linear fall back (a ramp is a trapezoid that holds forever).
- :class:`Sine` ``(amplitude, frequency_hz, center=None, phase=-pi/2)``: ``center + A sin(2π f t
  + phase)``; the default centre ``initial + A`` and phase −π/2 give ``initial + A(1 − cos 2πft)``,
  which starts at rest at the initial position and stays within ``[initial, initial + 2A]``.
- :class:`Samples` ``(t, values)``: a user array, quintic spline (linear with < 6 points).
- :class:`Constant` ``(value)``.

:func:`as_profile` turns the command-line forms ``"step:0.05"``, ``"smooth:0.05:0.3"``,
``"ramp:0.05:0.5"``, ``"sine:0.01:1"``, ``"voltage:65"`` or a number into a profile.

Examples
--------
>>> import numpy as np
>>> r = SmoothStep(0.05, rise_time=0.2, initial=0.0)
>>> d = r.derivatives(np.array([0.0, 0.1, 0.2]))
>>> np.round(d[0], 4).tolist()  # halfway at mid-rise, by symmetry
[0.0, 0.025, 0.05]
>>> float(d[1, 2]), float(d[3, 2])  # at rest at the end
(0.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..validate import number as _finite

__all__ = [
    "PROFILE_FORMS",
    "as_profile",
    "Constant",
    "Profile",
    "Samples",
    "Sine",
    "SmoothStep",
    "Step",
    "Trapezoid",
]


class Profile:
    """A signal of time with three analytic derivatives; see the module docstring."""

    def with_initial(self, initial: float) -> Profile:
        """This profile with an unset initial value set to ``initial``."""
        return self

    def derivatives(self, t: np.ndarray) -> np.ndarray:
        """Value and first three derivatives at times ``t`` [s], shape ``(4, len(t))``."""
        raise NotImplementedError

    def value(self, t: np.ndarray) -> np.ndarray:
        """The value at times ``t`` [s]."""
        return self.derivatives(np.asarray(t, dtype=float))[0]

    def describe(self) -> str:
        return repr(self)


@dataclass(frozen=True)
class Constant(Profile):
    """A constant value."""

    value_: float

    def __post_init__(self):
        object.__setattr__(self, "value_", _finite("value", self.value_))

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros((4, t.size))
        out[0] = self.value_
        return out


@dataclass(frozen=True)
class Step(Profile):
    """``initial`` before ``t0`` [s], ``final`` from ``t0`` on; derivatives zero."""

    final: float
    t0: float = 0.0
    initial: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "final", _finite("step final value", self.final))
        object.__setattr__(self, "t0", _finite("step time t0", self.t0, nonneg=True))

    def with_initial(self, initial):
        if self.initial is not None:
            return self
        return Step(self.final, self.t0, float(initial))

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros((4, t.size))
        x0 = self.final if self.initial is None else self.initial
        out[0] = np.where(t >= self.t0, self.final, x0)
        return out


@dataclass(frozen=True)
class SmoothStep(Profile):
    """A step shaped by the 7th-order rest-to-rest polynomial over ``rise_time`` [s]."""

    final: float
    rise_time: float
    t0: float = 0.0
    initial: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "final", _finite("smooth step final value", self.final))
        object.__setattr__(self, "rise_time",
                           _finite("smooth step rise_time", self.rise_time, positive=True))
        object.__setattr__(self, "t0", _finite("smooth step t0", self.t0, nonneg=True))

    def with_initial(self, initial):
        if self.initial is not None:
            return self
        return SmoothStep(self.final, self.rise_time, self.t0, float(initial))

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        x0 = self.final if self.initial is None else self.initial
        T, a = self.rise_time, self.final - x0
        tau = np.clip((t - self.t0) / T, 0.0, 1.0)
        inside = (t > self.t0) & (t < self.t0 + T)
        s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
        s1 = (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6) / T
        s2 = (420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5) / T**2
        s3 = (840 * tau - 5040 * tau**2 + 8400 * tau**3 - 4200 * tau**4) / T**3
        return np.vstack([x0 + a * s, a * s1 * inside, a * s2 * inside, a * s3 * inside])


@dataclass(frozen=True)
class Trapezoid(Profile):
    """Rise linearly to ``final`` over ``rise_time``, hold ``hold_time``, fall back over
    ``fall_time`` (default ``rise_time``); ``hold_time = inf`` gives a ramp-and-hold."""

    final: float
    rise_time: float
    hold_time: float = math.inf
    fall_time: float | None = None
    t0: float = 0.0
    initial: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "final", _finite("trapezoid final value", self.final))
        object.__setattr__(self, "rise_time",
                           _finite("trapezoid rise_time", self.rise_time, positive=True))
        object.__setattr__(self, "hold_time", _finite("hold_time", self.hold_time, nonneg=True,
                                                                allow_inf=True))
        if self.fall_time is not None:
            object.__setattr__(self, "fall_time",
                               _finite("trapezoid fall_time", self.fall_time, positive=True))
        object.__setattr__(self, "t0", _finite("trapezoid t0", self.t0, nonneg=True))

    def with_initial(self, initial):
        if self.initial is not None:
            return self
        return Trapezoid(self.final, self.rise_time, self.hold_time, self.fall_time, self.t0,
                         float(initial))

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        x0 = self.final if self.initial is None else self.initial
        a = self.final - x0
        tr, th = self.rise_time, self.hold_time
        tfall = self.rise_time if self.fall_time is None else self.fall_time
        s = t - self.t0
        t2 = tr + th
        up = (s > 0) & (s < tr)
        down = (s > t2) & (s < t2 + tfall)
        x = np.where(s <= 0, 0.0, np.where(s < tr, s / tr, 1.0))
        if math.isfinite(t2):
            x = np.where(s > t2, np.clip(1.0 - (s - t2) / tfall, 0.0, 1.0), x)
        v = np.where(up, 1.0 / tr, 0.0) - np.where(down, 1.0 / tfall, 0.0)
        z = np.zeros_like(t)
        return np.vstack([x0 + a * x, a * v, z, z])


@dataclass(frozen=True)
class Sine(Profile):
    """``center + amplitude sin(2 pi f t + phase)``; defaults start at rest at the initial value."""

    amplitude: float
    frequency_hz: float
    center: float | None = None
    phase: float = -math.pi / 2
    initial: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "amplitude", _finite("sine amplitude", self.amplitude))
        object.__setattr__(self, "frequency_hz",
                           _finite("sine frequency_hz", self.frequency_hz, positive=True))
        object.__setattr__(self, "phase", _finite("sine phase", self.phase))

    def with_initial(self, initial):
        if self.center is not None or self.initial is not None:
            return self
        return Sine(self.amplitude, self.frequency_hz, None, self.phase, float(initial))

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        w = 2 * math.pi * self.frequency_hz
        c = self.center
        if c is None:
            c = (0.0 if self.initial is None else self.initial) + self.amplitude
        A, ph = self.amplitude, w * t + self.phase
        return np.vstack([c + A * np.sin(ph), A * w * np.cos(ph), -A * w**2 * np.sin(ph),
                          -A * w**3 * np.cos(ph)])  # fmt: skip


class Samples(Profile):
    """A user array ``values`` at times ``t`` [s]: quintic spline, held constant outside."""

    def __init__(self, t, values):
        from scipy.interpolate import make_interp_spline

        t = np.asarray(t, dtype=float)
        v = np.asarray(values, dtype=float)
        if t.ndim != 1 or v.shape != t.shape or t.size < 2:
            raise ParameterError(f"profile arrays t and values must be 1-D of the same length "
                                 f">= 2; received shapes {t.shape} and {v.shape}")
        if not (np.isfinite(t).all() and np.isfinite(v).all()):
            raise ParameterError("profile arrays t and values must be finite")
        if not (np.diff(t) > 0).all():
            raise ParameterError("profile times t must be strictly increasing")
        self.t, self.v = t, v
        self._spl = make_interp_spline(t, v, k=5 if t.size >= 6 else 1)
        self._order = 5 if t.size >= 6 else 1

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self.t[0], self.t[-1])
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        out = [self._spl(tc)]
        for k in (1, 2, 3):
            out.append(self._spl(tc, k) * inside if k <= self._order else np.zeros_like(t))
        return np.vstack(out)

    def __repr__(self):
        return f"Samples(n={self.t.size}, t={self.t[0]:g}..{self.t[-1]:g} s)"


def _parse_numbers(spec: str, kind: str, n_min: int, n_max: int) -> list[float]:
    parts = spec.split(":")[1:]
    if not n_min <= len(parts) <= n_max:
        raise ParameterError(f"reference {spec!r}: {kind} takes {n_min}..{n_max} numbers "
                             f"after '{kind}:'; received {len(parts)}")
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise ParameterError(f"reference {spec!r}: the fields after '{kind}:' must be numbers") \
            from None


PROFILE_FORMS = ("step:FINAL[:T0]", "smooth:FINAL:RISE_TIME[:T0]", "ramp:FINAL:RISE_TIME[:T0]",
                 "trapezoid:FINAL:RISE:HOLD[:FALL]", "sine:AMP:FREQ_HZ", "voltage:VOLTS",
                 "constant:VALUE")  # fmt: skip


def as_profile(spec, initial: float = 0.0, name: str = "reference") -> Profile:
    """A :class:`Profile` from a number (a step to it), a string form, ``(t, values)`` or a
    profile; unset initial values are set to ``initial``.

    Raises
    ------
    ParameterError
        For an unknown form or malformed numbers; the message lists the forms.
    """
    if isinstance(spec, Profile):
        return spec.with_initial(initial)
    if isinstance(spec, bool):
        raise ParameterError(f"{name} must be a number, a string form or a profile; "
                             f"received {spec!r}")
    if isinstance(spec, int | float | np.floating | np.integer):
        return Step(float(spec), 0.0, initial)
    if isinstance(spec, tuple) and len(spec) == 2:
        return Samples(*spec)
    if isinstance(spec, str):
        kind = spec.split(":")[0].strip().lower()
        if kind == "step":
            a = _parse_numbers(spec, kind, 1, 2)
            return Step(a[0], a[1] if len(a) > 1 else 0.0, initial)
        if kind == "smooth":
            a = _parse_numbers(spec, kind, 2, 3)
            return SmoothStep(a[0], a[1], a[2] if len(a) > 2 else 0.0, initial)
        if kind == "ramp":
            a = _parse_numbers(spec, kind, 2, 3)
            return Trapezoid(a[0], a[1], math.inf, None, a[2] if len(a) > 2 else 0.0, initial)
        if kind == "trapezoid":
            a = _parse_numbers(spec, kind, 3, 4)
            return Trapezoid(a[0], a[1], a[2], a[3] if len(a) > 3 else None, 0.0, initial)
        if kind == "sine":
            a = _parse_numbers(spec, kind, 2, 2)
            return Sine(a[0], a[1], None, -math.pi / 2, initial)
        if kind in ("voltage", "constant"):
            return Constant(_parse_numbers(spec, kind, 1, 1)[0])
    raise ParameterError(f"{name} {spec!r} is not understood; use a number or one of "
                         f"{', '.join(PROFILE_FORMS)}, (t, values) arrays or a Profile")

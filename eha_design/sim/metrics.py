"""Performance metrics of step responses and tracking runs: pure numpy functions of (t, y, r).

Conventions, shared by every function here:

* ``t`` is a 1-D array of non-decreasing sample times [s] spanning a positive interval; grids
  need not be uniform, and a repeated time (a sample on each side of a zero-order-hold jump) is
  allowed: it contributes a jump and no area.
* The tracking error is ``e = r - y`` (reference minus output).
* Integrals (IAE, ITAE, effort) and time averages (MAE, MSE, steady-state error) use the
  trapezoidal rule on the given grid, so a result does not depend on how densely the solver
  sampled a stretch of the response.
* Times (settling, rise) are measured from ``t_step``, which defaults to ``t[0]``; samples
  before ``t_step`` are ignored. Band crossings are located by linear interpolation between
  the two samples that bracket them.
* A response that never settles (never rises) has settling (rise) time ``math.inf``; strict
  JSON writers must map it (:meth:`eha_design.results.SimResult.to_json` writes ``"inf"``).
* Bad input (mismatched lengths, decreasing ``t``, NaN or infinite samples, a zero step)
  raises :class:`~eha_design.errors.ParameterError` naming the argument.

Examples
--------
>>> import numpy as np
>>> from eha_design.metrics import step_metrics
>>> t = np.linspace(0.0, 5.0, 5001)
>>> y = 0.05 * (1.0 - np.exp(-t / 0.2))
>>> m = step_metrics(t, y, reference_value=0.05, y0=0.0)
>>> round(m.settling_time_s, 3)  # 0.2 * ln(100)
0.921
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = [
    "chattering",
    "control_effort",
    "iae",
    "itae",
    "mae",
    "mse",
    "overshoot",
    "peak_abs",
    "rise_time",
    "settling_time_first_entry",
    "settling_time_last_entry",
    "steady_state_error",
    "step_metrics",
    "StepMetrics",
    "tracking_metrics",
    "TrackingMetrics",
]

def trapezoid(y: Any, x: Any, axis: int = -1) -> Any:
    """Trapezoidal rule ``sum(diff(x) (y[1:] + y[:-1]) / 2)`` along ``axis`` (1-D ``x``), the
    expression of :func:`scipy.integrate.trapezoid`, without importing scipy.integrate
    (about 0.3 s of start-up for every command)."""
    y = np.asarray(y, dtype=float)
    x = np.asarray(x, dtype=float)
    y = np.moveaxis(y, axis, -1)
    return np.sum(np.diff(x) * (y[..., 1:] + y[..., :-1]) / 2.0, axis=-1)


_trapezoid = trapezoid

# --------------------------------------------------------------------------- validation


def _signal(name: str, values: Any, n: int | None = None) -> np.ndarray:
    """``values`` as a finite 1-D float array (of length ``n`` if given), else ParameterError."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be an array of numbers; received {values!r}") from exc
    if arr.ndim != 1:
        raise ParameterError(f"{name} must be 1-D; received an array of shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ParameterError(f"{name} has {arr.shape[0]} samples; expected {n} to match t")
    if not np.isfinite(arr).all():
        k = int(np.argmax(~np.isfinite(arr)))
        raise ParameterError(f"{name} must be finite; sample {k} is {arr[k]!r}")
    return arr


def _time(t: Any) -> np.ndarray:
    """``t`` as a non-decreasing finite 1-D float array spanning a positive interval."""
    arr = _signal("t", t)
    if arr.shape[0] < 2:
        raise ParameterError(f"t must have at least 2 samples; received {arr.shape[0]}")
    if (np.diff(arr) < 0).any():
        k = int(np.argmax(np.diff(arr) < 0))
        raise ParameterError(
            f"t must be non-decreasing; t[{k + 1}] = {arr[k + 1]!r} follows t[{k}] = {arr[k]!r}"
        )
    if not arr[-1] > arr[0]:
        raise ParameterError(f"t must span a positive interval; it starts and ends at {arr[0]!r}")
    return arr


def _scalar(name: str, value: Any) -> float:
    """``value`` as a finite float, else ParameterError naming it."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number; received {value!r}") from exc
    if not math.isfinite(out):
        raise ParameterError(f"{name} must be finite; received {value!r}")
    return out


def _reference(r: Any, n: int, name: str = "r") -> np.ndarray:
    """A scalar or length-``n`` reference as a length-``n`` array."""
    if np.ndim(r) == 0:
        return np.full(n, _scalar(name, r))
    return _signal(name, r, n)


def _ty(t: Any, y: Any, name: str = "y") -> tuple[np.ndarray, np.ndarray]:
    tt = _time(t)
    return tt, _signal(name, y, tt.shape[0])


def _from(t: np.ndarray, t_step: float | None, *arrays: np.ndarray):
    """Keep the samples at or after ``t_step`` (default ``t[0]``); returns (t_step, t, *arrays)."""
    if t_step is None:
        return (float(t[0]), t, *arrays)
    ts = _scalar("t_step", t_step)
    keep = t >= ts
    if keep.sum() < 2 or not t[keep][-1] > t[keep][0]:
        raise ParameterError(f"t_step = {ts!r} s leaves no time span (t ends at {t[-1]!r} s)")
    return (ts, t[keep], *(a[keep] for a in arrays))


def _step_size(step: float | None, target: float, y_start: float) -> float:
    s = target - y_start if step is None else _scalar("step", step)
    if s == 0.0:
        raise ParameterError("step must be nonzero (it scales the band); received 0 (pass step=)")
    return s


def _time_average(t: np.ndarray, f: np.ndarray) -> float:
    return float(_trapezoid(f, t) / (t[-1] - t[0]))


# --------------------------------------------------------------------------- step and error


def overshoot(t: Any, y: Any, y0: float, y_final_ref: float) -> tuple[float, float]:
    """Peak excursion beyond the final reference ``y_final_ref``, in the step's direction.

    Returns
    -------
    overshoot : float
        ``max(sign(step) * (y - y_final_ref))`` clipped at 0 [unit of y], step =
        ``y_final_ref - y0`` (nonzero). A negative step overshoots when ``y`` goes *below*
        the reference; the value is still returned positive.
    percent : float
        ``100 * overshoot / |step|`` [%].

    Examples
    --------
    >>> overshoot([0, 1, 2], [0.0, -1.2, -1.0], 0.0, -1.0)
    (0.19999999999999996, 19.999999999999996)
    """
    _, yy = _ty(t, y)
    y0 = _scalar("y0", y0)
    yf = _scalar("y_final_ref", y_final_ref)
    step = yf - y0
    if step == 0.0:
        raise ParameterError(f"y_final_ref must differ from y0; both are {yf!r}")
    over = max(0.0, float(np.max(math.copysign(1.0, step) * (yy - yf))))
    return over, 100.0 * over / abs(step)


def _crossing(t0: float, t1: float, e0: float, e1: float, level: float) -> float:
    """Time where the segment (t0, e0)-(t1, e1) reaches ``level`` (linear interpolation)."""
    return t0 + (e0 - level) / (e0 - e1) * (t1 - t0)


def _settling(t, y, target, band, step, t_step, *, first: bool) -> float:
    """First (``first=True``) or last entry into the band, measured from ``t_step``."""
    tt, yy = _ty(t, y)
    target, band = _scalar("target", target), _scalar("band", band)
    if not band > 0:
        raise ParameterError(f"band must be > 0 (a fraction of the step); received {band!r}")
    ts, tt, yy = _from(tt, t_step, yy)
    tol = band * abs(_step_size(step, target, float(yy[0])))
    e = yy - target
    outside = np.abs(e) > tol
    if first:
        # k: first sample inside the band; the crossing lies between k - 1 and k.
        if outside.all():
            return math.inf
        k = int(np.argmax(~outside))
    else:
        # k - 1: last sample outside the band; the crossing lies between k - 1 and k.
        if outside[-1]:
            return math.inf
        k = 0 if not outside.any() else int(len(e) - np.argmax(outside[::-1]))
    if k == 0:
        return float(tt[0] - ts)
    edge = math.copysign(tol, e[k - 1])
    return float(_crossing(tt[k - 1], tt[k], e[k - 1], e[k], edge) - ts)


def settling_time_first_entry(t, y, target: float, band=0.01, step=None, *, t_step=None) -> float:
    """First time the response enters the band ``|y - target| <= band * |step|`` [s].

    This is the paper's "first time to stabilise within ±1%": it ignores later excursions out
    of the band, so it is never larger than :func:`settling_time_last_entry`.

    Parameters
    ----------
    t, y, target : array_like, array_like, float
        Sample times [s], response, and the value it should settle to.
    band : float
        Half-width of the band as a fraction of ``|step|`` (0.01 = ±1 %).
    step : float, optional
        Step size; default ``target - y`` at ``t_step`` (give it if the record starts at target).
    t_step : float, optional
        Time of the step [s], default ``t[0]``; the result is measured from it.

    Returns
    -------
    float
        Entry time after ``t_step`` [s], interpolated; 0 if the response starts in the band;
        ``math.inf`` if it never enters.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 10, 10001)
    >>> round(settling_time_first_entry(t, 1 - np.exp(-t), 1.0, band=0.02), 3)  # ln 50
    3.912
    """
    return _settling(t, y, target, band, step, t_step, first=True)


def settling_time_last_entry(t, y, target: float, band=0.01, step=None, *, t_step=None) -> float:
    """Usual settling time: the last entry into the band, after which the response stays in it.

    Same parameters as :func:`settling_time_first_entry`.

    Returns
    -------
    float
        Time after ``t_step`` [s] of the last entry into ``|y - target| <= band * |step|``,
        interpolated; 0 if it never leaves the band; ``math.inf`` if the last sample is outside
        (not settled within the record): a float that compares and sorts, unlike ``None``.
    """
    return _settling(t, y, target, band, step, t_step, first=False)


def rise_time(t, y, y0: float, y_final_ref: float, low=0.1, high=0.9) -> float:
    """Time to go from ``low`` to ``high`` of the step (10–90 % by default) [s].

    Each level's first crossing is interpolated linearly. Works for negative steps.

    Returns
    -------
    float
        ``t_high - t_low`` [s]; ``math.inf`` if ``high`` is never reached.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 10, 100001)
    >>> round(rise_time(t, 1 - np.exp(-t), 0.0, 1.0), 4)  # ln 9
    2.1972
    """
    tt, yy = _ty(t, y)
    y0 = _scalar("y0", y0)
    yf = _scalar("y_final_ref", y_final_ref)
    low, high = _scalar("low", low), _scalar("high", high)
    if not 0.0 <= low < high <= 1.0:
        raise ParameterError(f"need 0 <= low < high <= 1; received low={low!r}, high={high!r}")
    step = yf - y0
    if step == 0.0:
        raise ParameterError(f"y_final_ref must differ from y0; both are {yf!r}")
    # Progress along the step, 0 at y0 and 1 at the final value, whatever the step's sign.
    p = (yy - y0) / step

    def first(level: float) -> float:
        reached = p >= level
        if not reached.any():
            return math.inf
        k = int(np.argmax(reached))
        if k == 0:
            return float(tt[0])
        return _crossing(tt[k - 1], tt[k], p[k - 1], p[k], level)

    t_hi = first(high)
    return math.inf if math.isinf(t_hi) else float(t_hi - first(low))


def steady_state_error(t: Any, y: Any, target: float, window_s: float) -> float:
    """Time-averaged ``target - y`` over the final ``window_s`` seconds [unit of y].

    Signed: positive when the response stays short of a positive target. A window holding a
    single sample gives that sample's error.
    """
    tt, yy = _ty(t, y)
    target = _scalar("target", target)
    window_s = _scalar("window_s", window_s)
    if not window_s >= 0:
        raise ParameterError(f"window_s must be >= 0 s; received {window_s!r}")
    keep = tt >= tt[-1] - window_s
    e = target - yy[keep]
    if e.shape[0] < 2:
        return float(e[-1])
    return _time_average(tt[keep], e)


def mae(t: Any, y: Any, r: Any) -> float:
    """Mean absolute error, time-averaged: ``(1/T) ∫ |r - y| dt`` [unit of y].

    ``r`` is a scalar or an array like ``y``. On a uniform grid this is the sample mean up to the
    half weight of the two end samples.
    """
    tt, yy = _ty(t, y)
    return _time_average(tt, np.abs(_reference(r, tt.shape[0]) - yy))


def mse(t: Any, y: Any, r: Any) -> float:
    """Mean squared error, time-averaged: ``(1/T) ∫ (r - y)² dt`` [unit of y, squared]."""
    tt, yy = _ty(t, y)
    return _time_average(tt, (_reference(r, tt.shape[0]) - yy) ** 2)


def iae(t: Any, y: Any, r: Any) -> float:
    """Integral of absolute error ``∫ |r - y| dt`` [unit of y · s]."""
    tt, yy = _ty(t, y)
    return float(_trapezoid(np.abs(_reference(r, tt.shape[0]) - yy), tt))


def itae(t: Any, y: Any, r: Any, *, t_step: float | None = None) -> float:
    """Integral of time-weighted absolute error ``∫ (t - t_step) |r - y| dt`` [unit of y · s²].

    ``t_step`` defaults to ``t[0]``; samples before it are ignored.
    """
    tt, yy = _ty(t, y)
    rr = _reference(r, tt.shape[0])
    ts, tt, yy, rr = _from(tt, t_step, yy, rr)
    return float(_trapezoid((tt - ts) * np.abs(rr - yy), tt))


def peak_abs(values: Any, name: str = "values") -> float:
    """Largest magnitude ``max |values|`` [unit of values]."""
    arr = _signal(name, values)
    if arr.shape[0] == 0:
        raise ParameterError(f"{name} must have at least 1 sample; received none")
    return float(np.max(np.abs(arr)))


def control_effort(t: Any, u: Any, measure: str = "square") -> float:
    """Control effort: ``∫ u² dt`` [V²·s] (``measure="square"``, default) or ``∫ |u| dt`` [V·s].

    The square measure is proportional to the energy a resistive load would draw. The
    trapezoidal rule treats ``u`` as piecewise linear: record a zero-order-hold input at both
    ends of each hold interval (a repeated time) to integrate it exactly.
    """
    tt, uu = _ty(t, u, "u")
    if measure == "square":
        return float(_trapezoid(uu**2, tt))
    if measure == "abs":
        return float(_trapezoid(np.abs(uu), tt))
    raise ParameterError(f"measure must be 'square' or 'abs'; received {measure!r}")


def chattering(t: Any, u: Any) -> float:
    """Chattering index: total variation of ``u`` per second [unit of u / s].

    ``Σ |u[k+1] - u[k]| / (t[-1] - t[0])``: ``A sin ωt`` over whole periods scores ``2Aω/π``;
    switching between ±A at every sample of period Ts scores ``2A/Ts``. Resampling a constant
    stretch does not change it, but noise raises it: compare runs with equal sampling and noise.

    Examples
    --------
    >>> chattering([0.0, 1.0, 2.0], [1.0, -1.0, 1.0])
    2.0
    """
    tt, uu = _ty(t, u, "u")
    return float(np.sum(np.abs(np.diff(uu))) / (tt[-1] - tt[0]))


# --------------------------------------------------------------------------- summaries


@dataclass(frozen=True)
class StepMetrics:
    """Figures of merit of one step response, SI units in the field names.

    Settling times are ``math.inf`` if the response never settles within the record; peaks,
    effort and chattering are ``None`` if their signal was not supplied.
    """

    overshoot_m: float
    overshoot_pct: float
    settling_time_s: float  # last entry into the band: the usual definition
    settling_time_first_entry_s: float  # first entry: the paper's definition
    rise_time_s: float
    steady_state_error_m: float
    mae_m: float
    mse_m2: float
    iae_m_s: float
    itae_m_s2: float
    max_current_A: float | None = None
    max_voltage_V: float | None = None
    max_pressure_Pa: float | None = None
    effort_V2_s: float | None = None
    chattering_V_per_s: float | None = None
    band: float = 0.01

    def to_dict(self) -> dict[str, float | None]:
        """Plain ``{field: float or None}``; ``inf`` is kept (map it before strict JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class TrackingMetrics:
    """Figures of merit of a tracking run (``e = r - y``), SI units in the field names."""

    mae_m: float
    mse_m2: float
    rmse_m: float
    max_error_m: float

    def to_dict(self) -> dict[str, float]:
        """Plain ``{field: float}``."""
        return asdict(self)


def step_metrics(
    t: Any,
    y: Any,
    reference_value: float,
    y0: float | None = None,
    voltage: Any = None,
    current: Any = None,
    pressure: Any = None,
    *,
    band: float = 0.01,
    t_step: float | None = None,
    ss_window_s: float | None = None,
) -> StepMetrics:
    """All step-response metrics of one run.

    Parameters
    ----------
    t, y, reference_value : array_like, array_like, float
        Sample times [s], piston position [m], commanded final position [m].
    y0 : float, optional
        Position before the step [m]; default ``y`` at ``t_step``.
    voltage, current, pressure : array_like, optional
        Motor voltage [V], motor current [A], chamber pressure difference [Pa], sampled on ``t``.
    band : float
        Settling band as a fraction of the step (0.01 = ±1 %, the paper's).
    t_step : float, optional
        Time of the step [s], default ``t[0]``; earlier samples are ignored.
    ss_window_s : float, optional
        Averaging window of the steady-state error [s]; default the last 10 % of the record.

    Raises
    ------
    ParameterError
        On bad input (see the module docstring), naming the argument.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 4.0, 4001)
    >>> m = step_metrics(t, -0.01 * (1 - np.exp(-5 * t)), -0.01, 0.0, voltage=np.ones_like(t))
    >>> m.overshoot_m, round(m.effort_V2_s, 6)
    (0.0, 4.0)
    """
    tt, yy = _ty(t, y)
    given = (("voltage", voltage), ("current", current), ("pressure", pressure))
    sig = {k: _signal(k, v, tt.shape[0]) for k, v in given if v is not None}
    ts, tt, yy, *rest = _from(tt, t_step, yy, *sig.values())
    sig = dict(zip(sig, rest, strict=True))
    rv = _scalar("reference_value", reference_value)
    y_start = float(yy[0]) if y0 is None else _scalar("y0", y0)
    if rv == y_start:
        raise ParameterError(f"reference_value must differ from y0; both are {rv!r}")
    step = rv - y_start
    window = 0.1 * (tt[-1] - tt[0]) if ss_window_s is None else ss_window_s
    over_m, over_pct = overshoot(tt, yy, y_start, rv)
    u = sig.get("voltage")
    return StepMetrics(
        overshoot_m=over_m,
        overshoot_pct=over_pct,
        settling_time_s=settling_time_last_entry(tt, yy, rv, band, step, t_step=ts),
        settling_time_first_entry_s=settling_time_first_entry(tt, yy, rv, band, step, t_step=ts),
        rise_time_s=rise_time(tt, yy, y_start, rv),
        steady_state_error_m=steady_state_error(tt, yy, rv, window),
        mae_m=mae(tt, yy, rv),
        mse_m2=mse(tt, yy, rv),
        iae_m_s=iae(tt, yy, rv),
        itae_m_s2=itae(tt, yy, rv, t_step=ts),
        max_current_A=peak_abs(sig["current"]) if "current" in sig else None,
        max_voltage_V=None if u is None else peak_abs(u),
        max_pressure_Pa=peak_abs(sig["pressure"]) if "pressure" in sig else None,
        effort_V2_s=None if u is None else control_effort(tt, u),
        chattering_V_per_s=None if u is None else chattering(tt, u),
        band=_scalar("band", band),
    )


def tracking_metrics(t: Any, y: Any, r: Any) -> TrackingMetrics:
    """MAE, MSE, RMSE (time-averaged, trapezoidal) and max ``|r - y|`` of a tracking run.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 1, 1001)
    >>> m = tracking_metrics(t, np.zeros_like(t), 0.002)
    >>> round(m.rmse_m, 12), m.max_error_m
    (0.002, 0.002)
    """
    tt, yy = _ty(t, y)
    rr = _reference(r, tt.shape[0])
    m2 = mse(tt, yy, rr)
    return TrackingMetrics(mae(tt, yy, rr), m2, math.sqrt(m2), float(np.max(np.abs(rr - yy))))

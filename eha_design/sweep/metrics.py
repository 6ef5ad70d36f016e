"""Per-run metrics of a batch, computed on whole arrays (one row per run).

Each function follows the definition of its per-run counterpart in :mod:`eha_design.metrics`
(same band, interpolation, trapezoidal integrals and steady-state window; checked against it
in ``tests/test_sweep.py``) and works row by row, so a run's value never depends on which
other runs share its batch.
"""

from __future__ import annotations

import numpy as np

from ..sim.metrics import trapezoid

__all__ = ["first_entry", "last_entry", "overshoot", "rise_time", "steady_state_error",
           "time_average"]


def _crossing(t, k, e, level):
    """Linear-interpolated time where row-wise e crosses ``level`` between k-1 and k."""
    rows = np.arange(e.shape[0])
    km = np.maximum(k - 1, 0)
    e0, e1 = e[rows, km], e[rows, k]
    with np.errstate(invalid="ignore", divide="ignore"):
        return t[km] + (e0 - level) / (e0 - e1) * (t[k] - t[km])


def overshoot(y, y0, target):
    """``(overshoot [m], percent)`` beyond ``target`` in the step's direction (row-wise)."""
    step = target - y0
    over = np.maximum(0.0, np.max(np.sign(step)[:, None] * (y - target[:, None]), axis=1))
    return over, 100.0 * over / np.abs(step)


def _band(y, target, band, step):
    tol = band * np.abs(step)
    e = y - target[:, None]
    return e, np.abs(e) > tol[:, None], tol


def last_entry(t, y, target, band, step):
    """Last entry into ``|y - target| <= band |step|`` after ``t[0]`` [s]; inf if the last
    sample is outside (:func:`eha_design.metrics.settling_time_last_entry`)."""
    e, outside, tol = _band(y, target, band, step)
    n = y.shape[1]
    any_out = outside.any(axis=1)
    k = np.where(any_out, n - np.argmax(outside[:, ::-1], axis=1), 0)
    k = np.minimum(k, n - 1)
    rows = np.arange(y.shape[0])
    edge = np.copysign(tol, e[rows, np.maximum(k - 1, 0)])
    out = np.where(k == 0, 0.0, _crossing(t, k, e, edge) - t[0])
    return np.where(outside[:, -1], np.inf, out)


def first_entry(t, y, target, band, step):
    """First entry into the band [s]; inf if never
    (:func:`eha_design.metrics.settling_time_first_entry`)."""
    e, outside, tol = _band(y, target, band, step)
    inside = ~outside
    k = np.argmax(inside, axis=1)
    rows = np.arange(y.shape[0])
    edge = np.copysign(tol, e[rows, np.maximum(k - 1, 0)])
    out = np.where(k == 0, 0.0, _crossing(t, k, e, edge) - t[0])
    return np.where(inside.any(axis=1), out, np.inf)


def rise_time(t, y, y0, target, low=0.1, high=0.9):
    """``low`` to ``high`` of the step [s]; inf if ``high`` is never reached
    (:func:`eha_design.metrics.rise_time`)."""
    p = (y - y0[:, None]) / (target - y0)[:, None]

    def first(level):
        reached = p >= level
        k = np.argmax(reached, axis=1)
        tk = np.where(k == 0, t[0], _crossing(t, k, p, level))
        return np.where(reached.any(axis=1), tk, np.inf)

    hi = first(high)
    with np.errstate(invalid="ignore"):
        return np.where(np.isinf(hi), np.inf, hi - first(low))


def steady_state_error(t, y, target, window_s):
    """Time-averaged ``target - y`` over the final ``window_s`` [m]
    (:func:`eha_design.metrics.steady_state_error`)."""
    keep = t >= t[-1] - window_s
    tt, e = t[keep], target[:, None] - y[:, keep]
    if tt.size < 2:
        return e[:, -1]
    return trapezoid(e, tt, axis=1) / (tt[-1] - tt[0])


def time_average(t, f):
    """``(1/T) ∫ f dt`` row-wise (trapezoidal)."""
    return trapezoid(f, t, axis=1) / (t[-1] - t[0])

"""The analytic PI/PID tuner at one crossover frequency, and margin verification.

Tuning rule (the analytic "pidtune" at one frequency): a PI ``C = kp + ki I(w)`` with
``I = 1/s`` (or its sampled form) has two free gains, so the two conditions
``|C G(j wc)| = 1`` and ``arg C G(j wc) = -180 deg + PM`` fix them. Continuous::

    phi_c = -180 deg + PM - arg G(j wc)         (phase the controller must supply)
    kp = cos(phi_c) / |G(j wc)|,  ki = -wc sin(phi_c) / |G(j wc)|

A continuous PI supplies ``-90 deg < phi_c <= 0``; outside it the target is infeasible and an
:class:`InfeasibleTarget` (a :class:`~eha_design.errors.DesignError`) names the loop, the target
and the best achievable (the PM interval reachable at wc, the highest crossover reachable at
the PM). ``arg G`` is the *unwrapped* phase (followed up from 1e-4 wc), so a wrapped phase
above the first -180 deg crossing never looks feasible. A PID
``kp + ki/s + kd s/(tf s + 1)`` fixes the integral zero at ``wc / integral_ratio`` and the
derivative filter pole at ``derivative_filter * wc``; the two conditions are then linear in
``(kp, kd)``.

A sampled loop (discrete plant, ``dt = Ts``) is solved on the exact frequency response
``G(e^{j wc Ts})`` with the controller in the form the simulator runs
(:func:`controller_tf`). A continuous plant with a given controller ``sample_time`` gets the
sample-and-hold as a delay ``Ts/2`` in a 3rd-order Padé approximant (:data:`PADE_ORDER`).

:func:`loop_margins` measures the result independently with :func:`control.stability_margins`.

Examples
--------
>>> import control
>>> gains = tune_pi(control.tf([1], [1, 0]), 10.0, 60.0)   # integrator: phase -90 deg
>>> m = loop_margins(control.tf([1], [1, 0]), gains)
>>> round(m["crossover_rad_s"], 6), round(m["phase_margin_deg"], 6)
(10.0, 60.0)
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np

from ..controller.design import PIDGains
from ..controller.margins import refined_peak
from ..errors import DesignError

__all__ = [
    "GM_INFINITE",
    "MAX_INTEGRAL_RATIO",
    "PADE_ORDER",
    "InfeasibleTarget",
    "controller_tf",
    "loop_margins",
    "sensitivity_peak",
    "tune_pi",
    "tune_pi_2dof",
    "tune_pid",
]

#: Gain margins above this factor (120 dB) are reported as infinite (see :func:`loop_margins`).
GM_INFINITE = 1e6

#: Padé order used for the sample-and-hold delay Ts/2 of a sampled continuous-plant loop.
#: At w Ts/2 = 0.5 its phase error is below 1e-4 deg (``control.pade(0.5, 3)`` against
#: ``-0.5`` rad evaluated at w = 1: measured in tests/test_tuning.py).
PADE_ORDER = 3


def controller_tf(gains: PIDGains, dt: float = 0.0):
    """The PID of one loop as a transfer function.

    Parameters
    ----------
    gains : PIDGains
    dt : float
        0: the continuous ``kp + ki/s + kd s/(tf s + 1)``. ``Ts`` [s]: the sampled form the
        simulator implements (:mod:`eha_design.sim.graph`): forward-Euler integral
        ``I[k+1] = I[k] + ki Ts e[k]`` and backward-difference filtered derivative
        ``D[k] = (tf D[k-1] + kd (e[k] - e[k-1])) / (tf + Ts)``, i.e.
        ``C(z) = kp + ki Ts/(z - 1) + kd (z - 1)/((tf + Ts) z - tf)`` (the simulator
        differentiates the measurement, not the error: the same loop transfer).

    Examples
    --------
    >>> c = controller_tf(PIDGains(kp=2.0, ki=10.0))
    >>> complex(c(1j)).real, complex(c(1j)).imag
    (2.0, -10.0)
    >>> round(complex(controller_tf(PIDGains(kp=2.0, ki=10.0), 0.1)(-1.0)).real, 6)
    1.5
    """
    if gains.kd and not gains.tf > 0 and not dt:
        raise DesignError(f"a continuous PID with kd = {gains.kd!r} needs a derivative filter "
                          f"tf > 0 s; received tf = {gains.tf!r}")
    if dt:
        z = control.tf([1.0, 0.0], [1.0], dt)
        c = control.tf([gains.kp], [1], dt)
        if gains.ki:
            c = c + gains.ki * dt / (z - 1)
        if gains.kd:
            c = c + gains.kd * (z - 1) / ((gains.tf + dt) * z - gains.tf)
        return control.tf(c)
    s = control.tf("s")
    c = control.tf([gains.kp], [1])
    if gains.ki:
        c = c + gains.ki / s
    if gains.kd:
        c = c + gains.kd * s / (gains.tf * s + 1)
    return control.tf(c)


def _basis(w: float, dt: float, tf: float) -> tuple[complex, complex]:
    """Responses of the integral and the filtered derivative at frequency w [rad/s]: 1/s and
    s/(tf s + 1), or their sampled forms of :func:`controller_tf` if ``dt > 0``."""
    if dt:
        z = np.exp(1j * w * dt)
        return dt / (z - 1), (z - 1) / ((tf + dt) * z - tf)
    s = 1j * w
    return 1.0 / s, s / (tf * s + 1.0)


class _Freq:
    """Frequency response of a SISO system, vectorised: a batched solve of
    ``(s I - A) x = B`` with ``s = j w`` or, for a discrete system, ``e^{j w dt}``.

    (A modal form ``C V (s - lambda)^-1 V^-1 B`` is faster but lost 7.5e-5 relative accuracy
    on the position-loop plant, whose eigenvector matrix has condition number 8e7; the
    batched solve agrees with python-control's Horner evaluation to 1e-16, both measured.)
    """

    def __init__(self, sys):
        self.sys = sys
        self.dt = sys.dt if sys.isdtime(strict=True) else 0.0
        ss = control.ss(sys)
        self.a, self.b, self.c = ss.A, ss.B, ss.C
        self.d = complex(ss.D[0, 0])
        self._phase: dict[float, float] = {}

    def __call__(self, w) -> np.ndarray:
        w = np.atleast_1d(np.asarray(w, dtype=float))
        points = np.exp(1j * w * self.dt) if self.dt else 1j * w
        n = self.a.shape[0]
        if n == 0:
            return np.full(points.shape, self.d)
        mats = points[:, None, None] * np.eye(n)[None] - self.a[None]
        x = np.linalg.solve(mats, np.broadcast_to(self.b, (len(points), n, 1)))
        return (self.c @ x)[:, 0, 0] + self.d

    def at(self, w: float) -> complex:
        return complex(self(w)[0])

    def phase(self, w: float) -> float:
        """Phase at w [rad], unwrapped continuously from 1e-4 w upwards.

        The principal value at the lowest frequency is taken in (-3 pi/2, pi/2] (so a double
        integrator starts at -180 deg). Needed because the complex crossover equations only
        see the phase modulo 360 deg; above the first -180 deg crossing a discrete plant's
        phase wraps and would otherwise look feasible again.
        """
        if w not in self._phase:
            # 250 points per decade: consecutive phases differ by < 180 deg down to damping
            # ~0.005
            phase = np.unwrap(np.angle(self(np.geomspace(w * 1e-4, w, 1001))))
            if phase[0] > math.pi / 2:
                phase -= 2 * math.pi
            self._phase[w] = float(phase[-1])
        return self._phase[w]


def _freqresp(sys, w) -> np.ndarray:
    """SISO frequency response at the frequencies ``w`` [rad/s] (see :class:`_Freq`)."""
    return _Freq(sys)(w)


def _response(sys, w: float) -> complex:
    """G at frequency w [rad/s]: G(jw), or G(e^{jw dt}) for a discrete system."""
    return sys.at(w) if isinstance(sys, _Freq) else _Freq(sys).at(w)


def _unwrapped_phase(sys, w: float) -> float:
    return (sys if isinstance(sys, _Freq) else _Freq(sys)).phase(w)


def sensitivity_peak(open_loop, w_min: float | None = None, w_max: float | None = None,
                     per_decade: int = 400) -> tuple[float, float]:
    """Peak of ``|1 / (1 + L)|`` and its frequency [rad/s] for a SISO loop ``L``.

    A logarithmic grid of ``per_decade`` points a decade from ``w_min`` to ``w_max``
    (defaults: a hundredth of the slowest nonzero pole or zero of ``L`` and a hundred times
    the fastest, at most the Nyquist frequency of a discrete loop), its gain crossovers
    added (where ``|1 + L| = 2 sin(PM/2)``), its highest local maxima refined by
    :func:`eha_design.controller.margins.refined_peak` (the check's). At 400 a decade the
    spacing is 0.58 % of the frequency: a resonance of damping 0.003 or more is seen on its
    flank.

    Examples
    --------
    >>> import control  # L = 1 / (s (s + 0.2)): a lightly damped loop, |S| peaks near 1 rad/s
    >>> ms, w = sensitivity_peak(control.tf([1.0], [1.0, 0.2, 0.0]))
    >>> round(ms, 3), round(w, 2)
    (5.123, 1.01)
    """
    f = _Freq(open_loop)
    dt = open_loop.dt if open_loop.isdtime(strict=True) else 0.0
    roots = np.abs(np.r_[np.asarray(open_loop.poles()), np.asarray(open_loop.zeros())])
    if dt:  # the equivalent continuous frequencies of the discrete roots
        roots = np.abs(np.log(roots[roots > 0].astype(complex))) / dt
    roots = roots[np.isfinite(roots) & (roots > 0)]
    lo, hi = (float(roots.min()), float(roots.max())) if roots.size else (1.0, 1.0)
    if w_max is None:
        w_max = min(1e2 * hi, math.pi / dt) if dt else 1e2 * hi
    if w_min is None:
        w_min = min(1e-2 * lo, 1e-3 * w_max)
    decades = math.log10(w_max / w_min)
    w = np.geomspace(w_min, w_max, max(int(per_decade * decades), 50))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wgc = np.atleast_1d(control.stability_margins(open_loop, returnall=True,
                                                      method="frd" if dt else "best")[4])
    wgc = wgc[np.isfinite(wgc) & (wgc > w_min) & (wgc < w_max)]
    w = np.sort(np.r_[w, wgc])
    with np.errstate(all="ignore"):
        return refined_peak(lambda x: float(np.abs(1.0 / (1.0 + f(np.array([x]))))[0]), w,
                            np.abs(1.0 / (1.0 + f(w))))


def _with_delay(plant, sample_time: float):
    """The plant with a sample-and-hold delay Ts/2 (Padé) if it is continuous and sampled."""
    if sample_time and not plant.isdtime(strict=True):
        num, den = control.pade(sample_time / 2.0, PADE_ORDER)
        return control.ss(plant) * control.ss(control.tf(num, den))
    return plant


def _solve(plant, w: float, pm_deg: float, structure: str, integral_ratio: float,
           derivative_filter: float, dt: float) -> tuple[float, float, float, float] | None:
    """Gains (kp, ki, kd, tf) meeting |CG| = 1 and arg CG = -180 + PM at w; None if infeasible."""
    g = _response(plant, w)
    if g == 0 or not np.isfinite(g):
        return None
    target = np.exp(1j * math.radians(pm_deg - 180.0)) / g  # the controller response needed
    # the controller phase must make up the *unwrapped* plant phase, not that phase mod 360
    phi_c = math.radians(pm_deg - 180.0) - _unwrapped_phase(plant, w)
    if abs(phi_c - np.angle(target)) > 1e-6:
        return None
    if structure == "pi":
        integ, _ = _basis(w, dt, 0.0)
        # C = kp + ki * integ = target: Im fixes ki (Im integ < 0), then Re fixes kp
        ki = target.imag / integ.imag
        kp = target.real - ki * integ.real
        if kp <= 0 or ki < 0:
            return None
        return kp, ki, 0.0, 0.0
    tf = 1.0 / (derivative_filter * w)
    integ, deriv = _basis(w, dt, tf)
    ratio = w / integral_ratio
    # C = kp (1 + ratio*integ) + kd * deriv = target: two real equations, linear in (kp, kd)
    a = np.array([[(1 + ratio * integ).real, deriv.real], [(1 + ratio * integ).imag, deriv.imag]])
    kp, kd = np.linalg.solve(a, [target.real, target.imag])
    if kp <= 0 or kd < 0:
        return None
    return float(kp), float(kp * ratio), float(kd), tf


class InfeasibleTarget(DesignError):
    """A loop target the structure cannot meet; carries what is achievable.

    Attributes
    ----------
    loop : str
    crossover_rad_s, phase_margin_deg : float
        The target.
    phase_margin_range : (float, float)
        Phase margins [deg] reachable at the target crossover (nan, nan if none).
    best_crossover_rad_s : float
        Highest crossover [rad/s] up to the target at which the target PM is reachable (nan if
        none).
    """

    def __init__(self, message, *, loop, crossover_rad_s, phase_margin_deg, phase_margin_range,
                 best_crossover_rad_s):
        super().__init__(message)
        self.loop = loop
        self.crossover_rad_s = crossover_rad_s
        self.phase_margin_deg = phase_margin_deg
        self.phase_margin_range = phase_margin_range
        self.best_crossover_rad_s = best_crossover_rad_s


def _pm_range(plant, w, structure, integral_ratio, derivative_filter, dt):
    """Interval (lo, hi) of phase margins [deg] the structure reaches at crossover w.

    The feasible set is an interval (the controller phase is monotonic in the PM); its ends
    are found on a 1 deg grid and refined by bisection to 1e-6 deg. (nan, nan) if empty.
    """
    def ok(pm):
        return _solve(plant, w, pm, structure, integral_ratio, derivative_filter, dt) is not None

    grid = [pm for pm in np.linspace(0.5, 179.5, 359) if ok(pm)]
    if not grid:
        return (math.nan, math.nan)

    def edge(inside, outside):
        for _ in range(30):
            mid = 0.5 * (inside + outside)
            inside, outside = (mid, outside) if ok(mid) else (inside, mid)
        return inside

    lo = edge(min(grid), max(min(grid) - 0.5, 0.0))
    hi = edge(max(grid), min(max(grid) + 0.5, 180.0))
    return (lo, hi)


def _best_crossover(plant, pm_deg, w_target, structure, integral_ratio, derivative_filter,
                    dt) -> float:
    """Highest crossover [rad/s] up to ``w_target`` (and below Nyquist) at which the PM target
    is feasible (400-point log grid over three decades, then bisection); nan if none."""
    w_max = min(w_target, 0.999 * math.pi / dt) if dt else w_target

    def ok(w):
        return _solve(plant, w, pm_deg, structure, integral_ratio, derivative_filter, dt)

    grid = np.geomspace(w_max * 1e-3, w_max, 400)
    good = [k for k, w in enumerate(grid) if ok(w)]
    if not good:
        return math.nan
    k = max(good)
    if k == len(grid) - 1:
        return float(grid[k])
    inside, outside = grid[k], grid[k + 1]
    for _ in range(40):
        mid = math.sqrt(inside * outside)
        inside, outside = (mid, outside) if ok(mid) else (inside, mid)
    return float(inside)


def _tune(plant, wc, pm_deg, *, structure, loop, sample_time, integral_ratio,
          derivative_filter) -> PIDGains:
    if not (isinstance(wc, int | float) and math.isfinite(wc) and wc > 0):
        raise DesignError(f"{loop} loop: crossover wc must be > 0 rad/s; received {wc!r}")
    if not (isinstance(pm_deg, int | float) and 0 < pm_deg < 180):
        raise DesignError(f"{loop} loop: phase margin must lie in (0, 180) deg; "
                          f"received {pm_deg!r}")
    dt = plant.dt if plant.isdtime(strict=True) else 0.0
    plant = _Freq(_with_delay(plant, sample_time))
    period = dt or sample_time
    args = (structure, integral_ratio, derivative_filter, dt)
    if period and wc >= math.pi / period:
        best = _best_crossover(plant, pm_deg, math.pi / period, *args)
        raise InfeasibleTarget(
            f"{loop} loop: target crossover {wc:g} rad/s is at or beyond the Nyquist frequency "
            f"pi/Ts = {math.pi / period:g} rad/s of its {1 / period:g} Hz sample rate; best "
            f"achievable crossover at PM {pm_deg:g} deg: {best:.4g} rad/s",
            loop=loop, crossover_rad_s=wc, phase_margin_deg=pm_deg,
            phase_margin_range=(math.nan, math.nan), best_crossover_rad_s=best,
        )  # fmt: skip
    sol = _solve(plant, wc, pm_deg, *args)
    if sol is None:
        lo, hi = _pm_range(plant, wc, *args)
        best = _best_crossover(plant, pm_deg, wc, *args)
        phase = math.degrees(_unwrapped_phase(plant, wc))
        reach = (f"PM {lo:.1f} to {hi:.1f} deg at {wc:g} rad/s" if math.isfinite(lo)
                 else f"no PM at {wc:g} rad/s")
        other = (f"crossover {best:.4g} rad/s at PM {pm_deg:g} deg" if math.isfinite(best)
                 else f"no crossover up to {wc:g} rad/s reaches PM {pm_deg:g} deg")
        raise InfeasibleTarget(
            f"{loop} loop: target crossover {wc:g} rad/s with phase margin {pm_deg:g} deg is "
            f"unreachable with a {structure.upper()} (plant phase {phase:.1f} deg at {wc:g} "
            f"rad/s); best achievable: {reach}, or {other}",
            loop=loop, crossover_rad_s=wc, phase_margin_deg=pm_deg,
            phase_margin_range=(lo, hi), best_crossover_rad_s=best,
        )  # fmt: skip
    kp, ki, kd, tf = sol
    return PIDGains(kp=kp, ki=ki, kd=kd, tf=tf, sample_time=float(dt or sample_time))


def tune_pi(plant, wc: float, pm_deg: float, *, loop: str = "loop",
            sample_time: float = 0.0) -> PIDGains:
    """PI gains giving crossover ``wc`` and phase margin ``pm_deg`` on ``plant``.

    Parameters
    ----------
    plant : control.LTI
        SISO plant, continuous or discrete (then the PI is the sampled form of
        :func:`controller_tf` at its ``dt``).
    wc : float
        Target gain-crossover frequency [rad/s].
    pm_deg : float
        Target phase margin [deg].
    loop : str
        Loop name used in error messages.
    sample_time : float
        For a continuous plant: the controller's sample time [s]; its sample-and-hold is
        included as a delay Ts/2 (Padé order :data:`PADE_ORDER`). 0 = continuous controller.

    Returns
    -------
    PIDGains
        ``kp = cos(phi)/|G|``, ``ki = -wc sin(phi)/|G|`` with ``phi = -180 + PM - arg G(j wc)``
        (for a discrete plant, the same equations on ``G(e^{j wc Ts})``).

    Raises
    ------
    DesignError
        If the target is infeasible (a PI supplies only -90..0 deg, or wc is beyond Nyquist);
        the message names the loop, the target and the best achievable PM and crossover.

    Examples
    --------
    >>> import control
    >>> g = control.tf([1], [1, 0])          # an integrator: phase -90 deg everywhere
    >>> gains = tune_pi(g, 10.0, 60.0)
    >>> round(gains.kp, 4), round(gains.ki, 4)   # kp = 10 cos 30, ki = 100 sin 30
    (8.6603, 50.0)
    """
    return _tune(plant, wc, pm_deg, structure="pi", loop=loop, sample_time=sample_time,
                 integral_ratio=1.0, derivative_filter=1.0)


def tune_pid(plant, wc: float, pm_deg: float, *, loop: str = "loop", sample_time: float = 0.0,
             integral_ratio: float = 4.0, derivative_filter: float = 10.0) -> PIDGains:
    """PID gains ``kp + ki/s + kd s/(tf s + 1)`` for crossover ``wc`` and phase margin ``pm_deg``.

    The integral zero is fixed at ``wc / integral_ratio`` (``ki = kp wc / integral_ratio``) and
    the derivative filter pole at ``derivative_filter * wc`` (``tf = 1 / (derivative_filter
    wc)``); ``kp`` and ``kd`` then follow linearly from the two crossover conditions.
    Other parameters and errors as :func:`tune_pi`.

    Examples
    --------
    >>> import control
    >>> g = control.tf([1], [1, 0, 0])        # a double integrator needs phase lead
    >>> gains = tune_pid(g, 10.0, 45.0)
    >>> gains.kd > 0
    True
    """
    return _tune(plant, wc, pm_deg, structure="pid", loop=loop, sample_time=sample_time,
                 integral_ratio=integral_ratio, derivative_filter=derivative_filter)


#: Largest integral ratio :func:`tune_pi_2dof` tries [-] (the zero at wc/64: far below the
#: crossover, where the slowest closed-loop pole of any stable loop is real).
MAX_INTEGRAL_RATIO = 64.0
#: Relative imaginary part below which a closed-loop pole counts as real (the two poles of a
#: critically damped pair come out of the eigenvalue solver split by ~sqrt(eps)).
REAL_POLE_RTOL = 1e-6


def _continuous_poles(sys) -> np.ndarray:
    """Poles [rad/s] of ``sys`` in the s-plane (``log(z)/dt`` for a discrete system), slowest
    first."""
    p = np.asarray(sys.poles(), dtype=complex)
    if sys.isdtime(strict=True):
        p = np.log(p) / sys.dt
    return p[np.argsort(np.abs(p))]


def _pi_at_ratio(plant: _Freq, wc: float, ratio: float, dt: float) -> tuple[float, float]:
    """(kp, ki) of the PI ``kp (1 + (wc/ratio) I)`` with ``|C G| = 1`` at ``wc``."""
    integ, _ = _basis(wc, dt, 0.0)
    kp = 1.0 / abs((1.0 + wc / ratio * integ) * _response(plant, wc))
    return float(kp), float(kp * wc / ratio)


def tune_pi_2dof(plant, wc: float, *, integral_ratio: float = 4.0, loop: str = "loop",
                 sample_time: float = 0.0) -> PIDGains:
    """2-DOF PI for an integrating loop: crossover ``wc``, real closed-loop poles, no overshoot.

    The controller is ``u = kp (b r - y) + ki/s (r - y)`` (:mod:`eha_design.sim.graph`):

    * the integral zero sits at ``wc / N`` and ``kp`` gives ``|C G(j wc)| = 1``. ``N`` is the
      smallest ratio ``>= integral_ratio`` at which the slowest closed-loop pole is real:
      the fastest integral action, hence the fastest load recovery, without an oscillatory
      pair. Why start at 4: on an integrating plant ``K/s`` the loop closes as
      ``s^2 + kp K s + ki K``, whose roots meet where ``kp^2 K = 4 ki``; with ``kp`` from the
      crossover condition that is ``N^4 - 16 N^2 - 16 = 0``, ``N = sqrt(8 + sqrt(80)) =
      4.116``. The real loop's lag (hydraulic mode, filter, hold) enters through the poles
      of the real closed loop, computed with python-control;
    * ``b = ki / (kp p1)`` puts the zero of the reference path, ``-ki/(b kp)``, on the slowest
      closed-loop pole ``-p1`` and cancels it. A 1-DOF PI (``b = 1``) has its zero at
      ``-ki/kp``, slower than ``p1``, and overshoots (17 % in the linear step on wang2021); a
      zero slower than the slowest pole always overshoots, one at it or faster does not
      (step response of ``(s + a)/((s + p1)(s + p2))``). On ``K/s``: ``b = 1/2`` and the
      reference response is the first-order ``(kp K/2)/(s + kp K/2)``.

    The phase margin is what the loop gives at ``wc`` and ``N`` (measured by
    :func:`loop_margins`; :func:`eha_design.tuning.cascade.tune_cascade` enforces a minimum).
    ``anti_windup = "drive"``: the integral is also frozen while the drive is at its current
    or voltage limit, so large steps do not wind it up (:class:`~eha_design.design.PIDGains`).

    Parameters
    ----------
    plant : control.LTI
        SISO loop plant (continuous, or discrete: the sampled PI of :func:`controller_tf`).
    wc : float
        Target crossover [rad/s].
    integral_ratio : float
        Smallest ``N`` tried [-], > 1.
    loop : str
        Loop name used in error messages.
    sample_time : float
        As :func:`tune_pi`.

    Returns
    -------
    PIDGains
        kp, ki, ``setpoint_weight`` b, ``anti_windup = "drive"``.

    Raises
    ------
    DesignError
        If ``wc`` is not below the Nyquist frequency, the closed loop is unstable at every
        ``N`` up to :data:`MAX_INTEGRAL_RATIO`, or its slowest pole stays complex.

    Examples
    --------
    >>> import control
    >>> g = tune_pi_2dof(control.tf([1], [1, 0]), 10.0)      # K/s: N = 4.116, b = 1/2
    >>> round(10.0 * g.kp / g.ki, 3), round(g.setpoint_weight, 3)
    (4.116, 0.5)
    """
    if not (isinstance(wc, int | float) and math.isfinite(wc) and wc > 0):
        raise DesignError(f"{loop} loop: crossover wc must be > 0 rad/s; received {wc!r}")
    if not (isinstance(integral_ratio, int | float) and 1 < integral_ratio
            <= MAX_INTEGRAL_RATIO):
        raise DesignError(f"{loop} loop: integral_ratio must lie in (1, {MAX_INTEGRAL_RATIO:g}]; "
                          f"received {integral_ratio!r}")
    dt = plant.dt if plant.isdtime(strict=True) else 0.0
    period = dt or sample_time
    if period and wc >= math.pi / period:
        raise DesignError(f"{loop} loop: target crossover {wc:g} rad/s is at or beyond the "
                          f"Nyquist frequency pi/Ts = {math.pi / period:g} rad/s")
    freq = _Freq(_with_delay(plant, sample_time))
    ts = float(dt or sample_time)

    def trial(ratio):
        kp, ki = _pi_at_ratio(freq, wc, ratio, dt)
        gains = PIDGains(kp=kp, ki=ki, sample_time=ts)
        m = loop_margins(plant, gains)
        p = _continuous_poles(m["closed_loop"])
        real = m["stable"] and abs(p[0].imag) <= REAL_POLE_RTOL * abs(p[0])
        return gains, m, p, real

    ratio = float(integral_ratio)
    gains, m, p, real = trial(ratio)
    lo = None
    while not real:
        lo, ratio = ratio, 2.0 * ratio
        if ratio > MAX_INTEGRAL_RATIO:
            raise InfeasibleTarget(
                f"{loop} loop: no integral ratio from {integral_ratio:g} to "
                f"{MAX_INTEGRAL_RATIO:g} gives a stable loop with a real slowest pole at "
                f"crossover {wc:g} rad/s (phase margin {m['phase_margin_deg']:.1f} deg); lower "
                f"the crossover target", loop=loop, crossover_rad_s=float(wc),
                phase_margin_deg=math.nan, phase_margin_range=(math.nan, math.nan),
                best_crossover_rad_s=math.nan)
        gains, m, p, real = trial(ratio)
    if lo is not None:
        hi, best = ratio, (gains, m, p)
        for _ in range(20):  # the smallest real-pole ratio to 1e-6 relative
            mid = math.sqrt(lo * hi)
            g_, m_, p_, r_ = trial(mid)
            if r_:
                hi, best = mid, (g_, m_, p_)
            else:
                lo = mid
        gains, m, p = best
    b = min(1.0, gains.ki / (gains.kp * abs(p[0].real)))
    return PIDGains(kp=gains.kp, ki=gains.ki, sample_time=ts, setpoint_weight=b,
                    anti_windup="drive")


def loop_margins(plant, gains: PIDGains) -> dict[str, float]:
    """Margins of the loop ``C(s) G(s)`` measured by :func:`control.stability_margins`.

    For a discrete plant the controller is the sampled form of :func:`controller_tf` at the
    plant's dt; for a continuous plant with ``gains.sample_time > 0`` the Padé delay Ts/2 is
    included. The margins of a discrete loop use python-control's ``"frd"`` method.

    Returns
    -------
    dict
        ``crossover_rad_s``, ``phase_margin_deg``, ``gain_margin_db`` (inf if none),
        ``phase_crossover_rad_s``, ``crossings`` (every gain crossover and its phase margin,
        ``[(rad/s, deg), ...]``), ``stable`` (closed-loop poles), ``open_loop`` (C G),
        ``closed_loop`` (reference -> measured signal; with kd > 0 the derivative acts on the
        measurement only and the proportional term on ``b r - y`` with the setpoint weight
        ``b = gains.setpoint_weight``, as in :mod:`eha_design.sim.graph`).
    """
    dt = plant.dt if plant.isdtime(strict=True) else 0.0
    c = controller_tf(gains, dt)
    g = plant if dt else _with_delay(plant, gains.sample_time)
    ol = control.ss(c) * control.ss(g)
    with warnings.catch_warnings():
        # python-control announces its switch from the polynomial to the frequency-response
        # method, and overflows evaluating far above the loop's modes; neither is an error.
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        # the polynomial method loses the crossings of a discrete loop whose poles crowd z = 1
        # (measured: 620 rad/s instead of 2449 rad/s for a 2500 rad/s loop sampled at 20 kHz)
        gm, pm, _, wpc, wgc, _ = control.stability_margins(ol, method="frd" if dt else "best")
        _, pms, _, _, wgcs, _ = control.stability_margins(ol, returnall=True,
                                                          method="frd" if dt else "best")
    if np.isfinite(gm) and gm > GM_INFINITE:
        # a "phase crossover" where |L| < 1e-6 is the numerical tail of a loop whose phase
        # only tends to -180 deg (e.g. PI x first-order x integrator): no finite gain margin
        gm, wpc = math.inf, math.nan
    loop = control.feedback(ol, 1)
    poles = loop.poles()
    two_dof = gains.kd or gains.setpoint_weight != 1.0
    cl = _closed_derivative_on_measurement(g, gains, dt) if two_dof else loop
    stable = bool(np.all(np.abs(poles) < 1.0)) if dt else bool(np.all(poles.real < 0))
    return {
        "crossover_rad_s": float(wgc),
        "phase_margin_deg": float(pm),
        "gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else math.inf,
        "phase_crossover_rad_s": float(wpc) if np.isfinite(wpc) else math.nan,
        # every gain crossover [rad/s] with its phase margin [deg], by frequency
        "crossings": sorted((float(w), float(p)) for w, p in zip(np.atleast_1d(wgcs),
                                                                  np.atleast_1d(pms),
                                                                  strict=True)),
        "stable": stable,
        "open_loop": ol,
        "closed_loop": cl,
    }


def _closed_derivative_on_measurement(plant, gains: PIDGains, dt: float):
    """Reference -> output with ``u = kp (b r - y) + I + D(y)``, the derivative acting on the
    measurement only and the proportional term on the setpoint-weighted error (as
    :mod:`eha_design.sim.graph`): same loop, same poles as ``feedback(C G, 1)``, no derivative
    kick on a reference step. The controller's states are written out (integral, and the
    filtered derivative's memory)."""
    kp, ki, kd, tf = gains.kp, gains.ki, gains.kd, gains.tf
    b = gains.setpoint_weight
    if dt:
        # states [I, y_prev, D_prev]: I+ = I + ki dt (r - y), D = (tf D_prev - kd (y - y_prev))
        # / (tf + dt), u = kp (r - y) + I + D
        a = 1.0 / (tf + dt)
        Ac = np.array([[1.0, 0, 0], [0, 0, 0], [0, kd * a, tf * a]])
        Br = np.array([[ki * dt], [0.0], [0.0]])
        By = np.array([[-ki * dt], [1.0], [-kd * a]])
        Cc = np.array([[1.0, kd * a, tf * a]])
        Dr, Dy = kp * b, -kp - kd * a
    elif kd:
        # states [I, q]: q' = (y - q)/tf, D = -(kd/tf)(y - q) = -kd s/(tf s + 1) y
        Ac = np.array([[0.0, 0], [0, -1.0 / tf]])
        Br = np.array([[ki], [0.0]])
        By = np.array([[-ki], [1.0 / tf]])
        Cc = np.array([[1.0, kd / tf]])
        Dr, Dy = kp * b, -kp - kd / tf
    else:
        # state [I]: I' = ki (r - y)
        Ac, Br, By, Cc = np.zeros((1, 1)), np.array([[ki]]), np.array([[-ki]]), np.ones((1, 1))
        Dr, Dy = kp * b, -kp
    p = control.ss(plant)
    if np.any(p.D):
        raise DesignError("internal: the plant of a PID loop must be strictly proper")
    A, B, C = p.A, p.B, p.C
    Acl = np.block([[A + B * Dy @ C, B @ Cc], [By @ C, Ac]])
    Bcl = np.vstack([B * Dr, Br])
    Ccl = np.hstack([C, np.zeros((1, Ac.shape[0]))])
    return control.ss(Acl, Bcl, Ccl, 0, p.dt)


def bandwidth(cl) -> float:
    """-3 dB bandwidth [rad/s] of a closed loop (relative to its DC gain; nan if none)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return _bandwidth_raw(cl)


def _bandwidth_raw(cl) -> float:
    # One method for continuous and discrete loops: the first frequency on a fine log grid
    # (1000 points per decade) where |T| drops below DC/sqrt(2), refined by bisection.
    f = _Freq(cl)
    dc = abs(f.at(1e-9 if not f.dt else 1e-9 / f.dt))
    w_hi = 0.999 * math.pi / f.dt if f.dt else 1e7
    w = np.geomspace(1e-3, w_hi, 10001)
    mag = np.abs(f(w))
    below = np.nonzero(mag < dc / math.sqrt(2))[0]
    if not below.size or below[0] == 0:
        return math.nan
    lo, hi = w[below[0] - 1], w[below[0]]
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if abs(f.at(mid)) < dc / math.sqrt(2) else (mid, hi)
    return float(hi)



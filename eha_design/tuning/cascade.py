"""Tuning of the whole cascade: targets, per-loop results, separation and saturation checks.

Bandwidth separation: each loop's crossover must be at least ``min_separation`` (default 5)
times below the crossover of the loop inside it. Why 5: an inner closed loop of bandwidth
``wb`` behaves near its outer loop's crossover roughly like ``1/(1 + s/wb)``, adding
``atan(1/5) = 11.3 deg`` of phase lag and ~2 % gain error at a ratio of 5 -- small enough for
the outer PM target to survive (the tuner sees the real inner loop anyway, so this is not an
approximation in the gains), while insisting on 10 would push the speed loop of the paper's
EHA down onto its hydraulic mode (~190 rad/s) or the current loop beyond the bus voltage.
The defaults give 8.3 (current/speed) and 15 (speed/position).

Examples
--------
>>> from eha_design.params import load_model
>>> tuning = tune_cascade(load_model("wang2021"))
>>> [round(tuning.loops[name].crossover_rad_s) for name in LOOP_NAMES]
[2500, 300, 20]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from ..controller.design import PIDGains
from ..errors import DesignError
from ..model.params import Model
from ..model.plant import STATE_NAMES, equilibrium
from .pid import (
    InfeasibleTarget,
    _freqresp,
    bandwidth,
    loop_margins,
    sensitivity_peak,
    tune_pi,
    tune_pi_2dof,
    tune_pid,
)
from .plants import current_loop_plant, position_loop_plant, speed_loop_plant

__all__ = [
    "CROSSOVER_RTOL",
    "LOOP_NAMES",
    "PM_ATOL_DEG",
    "LOOP_MS_MAX",
    "POSITION_MS_MAX",
    "STRUCTURES",
    "CascadeTargets",
    "CascadeTuning",
    "LoopTarget",
    "LoopTuning",
    "tune_cascade",
]

#: The loops of the cascade, innermost first.
LOOP_NAMES = ("current", "speed", "position")
#: Controller structures of a loop (:class:`LoopTarget`).
STRUCTURES = ("pi", "pid", "pi2dof")

#: Largest sensitivity peak [-] of a drive loop (current, speed) that also crosses 0 dB away
#: from its designed crossover (a notch or a resonance of its plant) and is still accepted
#: as it is: the same 2 as :data:`POSITION_MS_MAX` (a phase margin of at least 29 deg at every
#: crossing).
LOOP_MS_MAX = 2.0

#: Largest input-sensitivity peak ``max |1 / (1 + L)|`` of the position loop that
#: ``tune_cascade(adapt=True)`` accepts [-]: the limit of ``eha-design check``
#: (``LoopLimits.ms_max``; Ms <= 2 guarantees a gain margin of 2 and a phase margin of
#: 29 deg). The PI's phase margin at its crossover does not bound it: a lightly damped
#: hydraulic mode above the crossover can bring ``L`` close to -1 there.
POSITION_MS_MAX = 2.0

#: Tolerances of the check that control.stability_margins measures the tuned crossover and
#: PM: a larger difference means the loop has another 0 dB crossing with a smaller margin.
CROSSOVER_RTOL = 0.02
PM_ATOL_DEG = 1.0

_IDX = {name: k for k, name in enumerate(STATE_NAMES)}


@dataclass(frozen=True)
class LoopTarget:
    """What one loop must achieve.

    Attributes
    ----------
    crossover_rad_s : float
        Gain-crossover frequency wc [rad/s] of the open loop.
    phase_margin_deg : float
        Phase margin at wc [deg].
    structure : str
        ``"pi"``, ``"pid"`` or ``"pi2dof"`` (:func:`~eha_design.tuning.pid.tune_pi_2dof`: the
        integral zero from the closed-loop poles, a setpoint weight, drive anti-windup; its
        ``phase_margin_deg`` is the minimum the loop must keep, not a target).
    integral_ratio : float
        PID: the integral zero sits at ``wc / integral_ratio`` (ki = kp wc / ratio);
        ``pi2dof``: the smallest ratio tried.
    derivative_filter : float
        PID only: the derivative filter pole sits at ``derivative_filter * wc`` [-].
    sample_time : float
        Controller sample time [s]; 0 = continuous.
    """

    crossover_rad_s: float
    phase_margin_deg: float = 60.0
    structure: str = "pi"
    integral_ratio: float = 4.0
    derivative_filter: float = 10.0
    sample_time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("crossover_rad_s", "phase_margin_deg", "integral_ratio",
                     "derivative_filter"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise DesignError(f"target {name} must be a finite number > 0; received {value!r}")
        if not self.phase_margin_deg < 180:
            raise DesignError("target phase_margin_deg must be < 180 deg; "
                              f"received {self.phase_margin_deg!r}")
        if self.structure not in STRUCTURES:
            raise DesignError(f"target structure must be one of {STRUCTURES}; "
                              f"received {self.structure!r}")
        if not (math.isfinite(self.sample_time) and self.sample_time >= 0):
            raise DesignError(f"target sample_time must be >= 0 s; received {self.sample_time!r}")


@dataclass(frozen=True)
class CascadeTargets:
    """Targets of the three loops and the sampling of the outer loop.

    These defaults hold the 1-DOF position PI the reproduction study runs as the paper's PID;
    the default design's targets (:func:`eha_design.tuning.defaults.default_targets`) derive
    the crossovers from the model and use the 2-DOF PI (structure ``"pi2dof"``) instead.
    The defaults (wang2021 numbers measured with ``tune_cascade(load_model("wang2021"))``):

    * current loop wc = 2500 rad/s, PM 60 deg: 17x the electrical pole R/L = 150 rad/s; kp =
      2.71 V/A, a third of the 8.3 V/A the bus allows (:func:`tune_cascade`).
    * speed loop wc = 300 rad/s, PM 60 deg: 8.3x below the current loop and above the
      hydraulic mode (~190 rad/s), so that the loop stiffens the mode instead of crossing on it.
    * position loop wc = 20 rad/s, PM 70 deg, sampled at 200 Hz: 15x below the speed loop. At
      20 rad/s the plant omega_ref -> y has -104.9 deg (integrator -90, hydraulic mode -5.6,
      filter -6.5, ZOH -2.9); a PI reaches at most 75 deg there, and PM 60 deg at most 39 rad/s.
      PM 70 rather than 60 because the loop is type 2 (integrator plant, PI): the linear step
      overshoots 18.1 % at PM 60, 12.8 % at 65 and 7.2 % at 70 deg, settling (1 %) in 0.57,
      0.80 and 1.26 s (``control.step_response`` of the closed loop); in the nonlinear
      simulation, where 5-50 mm steps all reach the current limit, PM 65 overshoots 3.0 /
      15.7 / 14.3 % and PM 70 1.7 / 9.4 / 8.0 % (50 / 15 / 5 mm; all measured).
    """

    current: LoopTarget = LoopTarget(2500.0, 60.0)
    speed: LoopTarget = LoopTarget(300.0, 60.0)
    position: LoopTarget = LoopTarget(20.0, 70.0, sample_time=0.005)
    feedback_filter_hz: float = 40.0
    min_separation: float = 5.0
    #: Time [s] from the sample instant to the command reaching the drive (in ``[0,
    #: position.sample_time]``): the position loop is tuned on the plant with the held command
    #: split by it (:func:`eha_design.tuning.plants.position_loop_plant`).
    computation_delay: float = 0.0

    def __post_init__(self) -> None:
        if not self.position.sample_time > 0:
            raise DesignError("the position loop must be sampled: position.sample_time must be "
                              f"> 0 s; received {self.position.sample_time!r}")
        if not (math.isfinite(self.feedback_filter_hz) and self.feedback_filter_hz >= 0):
            raise DesignError("feedback_filter_hz must be >= 0 Hz (0: none); "
                              f"received {self.feedback_filter_hz!r}")
        if self.feedback_filter_hz >= 0.5 / self.position.sample_time:
            raise DesignError(f"feedback_filter_hz must be below the Nyquist frequency "
                              f"{0.5 / self.position.sample_time:g} Hz of the position loop; "
                              f"received {self.feedback_filter_hz!r}")
        tau = self.computation_delay
        if not (isinstance(tau, int | float) and math.isfinite(tau)
                and 0 <= tau <= self.position.sample_time):
            raise DesignError(f"computation_delay must lie in [0, {self.position.sample_time:g}] "
                              f"s (the position loop's sample time); received {tau!r}")
        if not (math.isfinite(self.min_separation) and self.min_separation >= 1):
            raise DesignError(f"min_separation must be >= 1; received {self.min_separation!r}")

    def replace(self, **changes: Any) -> CascadeTargets:
        """A copy with some loops or fields replaced."""
        return dataclasses.replace(self, **changes)

    def loop(self, name: str) -> LoopTarget:
        return getattr(self, name)


@dataclass(frozen=True)
class LoopTuning:
    """A tuned loop with its plant, open loop and margins (measured by control.stability_margins).

    Attributes
    ----------
    name : str
        ``"current"``, ``"speed"`` or ``"position"``.
    gains : PIDGains
    target : LoopTarget
        The target met (the requested one, or its relaxation with ``adapt=True``).
    plant, open_loop, closed_loop : control.LTI
        Plant (from the controller output to the measured signal), loop transfer C G, and
        reference -> measured signal with the loop closed (discrete for a sampled loop).
    crossover_rad_s : float
        Gain-crossover frequency [rad/s] at which the phase margin is measured.
    phase_margin_deg : float
    gain_margin_db : float
        ``inf`` if the phase never crosses -180 deg.
    phase_crossover_rad_s : float
        Frequency [rad/s] of the gain margin (nan if none).
    bandwidth_rad_s : float
        -3 dB bandwidth of the closed loop [rad/s].
    linear_range : float
        Largest error step [loop input unit] that keeps the controller's proportional
        output within its limit from the holding point (nan for the position loop if
        there is no speed limit).
    """

    name: str
    gains: PIDGains
    target: LoopTarget
    plant: Any
    open_loop: Any
    closed_loop: Any
    crossover_rad_s: float
    phase_margin_deg: float
    gain_margin_db: float
    phase_crossover_rad_s: float
    bandwidth_rad_s: float
    linear_range: float
    units: tuple[str, str] = ("", "")
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """Gains, margins and bandwidth as plain floats (the ``--json`` entry of this loop)."""
        g = self.gains
        return {
            "kp": g.kp, "ki": g.ki, "kd": g.kd, "tf": g.tf, "sample_time": g.sample_time,
            "setpoint_weight": g.setpoint_weight, "anti_windup": g.anti_windup,
            "structure": self.target.structure,
            "crossover_rad_s": self.crossover_rad_s,
            "phase_margin_deg": self.phase_margin_deg,
            "gain_margin_db": self.gain_margin_db,
            "phase_crossover_rad_s": self.phase_crossover_rad_s,
            "bandwidth_rad_s": self.bandwidth_rad_s,
            "target_crossover_rad_s": self.target.crossover_rad_s,
            "target_phase_margin_deg": self.target.phase_margin_deg,
            "linear_range": self.linear_range,
            "error_unit": self.units[0], "output_unit": self.units[1],
            "notes": list(self.notes),
        }  # fmt: skip

    def bode_data(self, omega=None) -> dict[str, Any]:
        """Open-loop frequency response for a Bode plot with the margins marked.

        Parameters
        ----------
        omega : array, optional
            Frequencies [rad/s]; default 3 decades below to 1.5 decades above the crossover
            (capped just below Nyquist for a sampled loop), 600 points.

        Returns
        -------
        dict
            ``omega`` [rad/s], ``magnitude_db`` [dB], ``phase_deg`` [deg, unwrapped], and the
            margins ``crossover_rad_s``, ``phase_margin_deg``, ``gain_margin_db``,
            ``phase_crossover_rad_s``, plus ``name``, ``nyquist_rad_s`` (nan if continuous).
        """
        ol = self.open_loop
        sampled = ol.isdtime(strict=True)
        nyquist = math.pi / ol.dt if sampled else math.nan
        if omega is None:
            hi = self.crossover_rad_s * 10**1.5
            if sampled:
                hi = min(hi, 0.999 * nyquist)
            omega = np.geomspace(self.crossover_rad_s * 1e-3, hi, 600)
        omega = np.asarray(omega, dtype=float)
        resp = _freqresp(ol, omega)
        phase = np.degrees(np.unwrap(np.angle(resp)))
        # the same branch as the margins: phase + 180 at the crossover equals the PM
        k = int(np.argmin(np.abs(omega - self.crossover_rad_s)))
        phase -= 360.0 * np.round((phase[k] + 180.0 - self.phase_margin_deg) / 360.0)
        return {"name": self.name, "omega": omega, "magnitude_db": 20 * np.log10(np.abs(resp)),
                "phase_deg": phase, "crossover_rad_s": self.crossover_rad_s,
                "phase_margin_deg": self.phase_margin_deg, "gain_margin_db": self.gain_margin_db,
                "phase_crossover_rad_s": self.phase_crossover_rad_s, "nyquist_rad_s": nyquist}

    def step_data(self, duration: float | None = None) -> dict[str, Any]:
        """Unit-step response of the closed linear loop (python-control).

        Parameters
        ----------
        duration : float, optional
            [s]; default 12 / bandwidth (a few settling times).

        Returns
        -------
        dict
            ``time`` [s], ``response`` [-] (output per unit reference), ``name``, ``units``.
        """
        if duration is None:
            duration = 12.0 / self.bandwidth_rad_s if math.isfinite(self.bandwidth_rad_s) else 1.0
        cl = self.closed_loop
        if cl.isdtime(strict=True):
            t = np.arange(0.0, duration + cl.dt / 2, cl.dt)
        else:
            t = np.linspace(0.0, duration, 1000)
        r = control.step_response(cl, T=t)
        return {"name": self.name, "time": np.asarray(r.time),
                "response": np.asarray(r.outputs).ravel(), "units": self.units}


@dataclass(frozen=True)
class CascadeTuning:
    """The tuned cascade: one :class:`LoopTuning` per loop, innermost first."""

    loops: Mapping[str, LoopTuning]
    targets: CascadeTargets
    separation: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: self.loops[name].to_dict() for name in LOOP_NAMES}
        out["separation"] = dict(self.separation)
        out["min_separation"] = self.targets.min_separation
        out["feedback_filter_hz"] = self.targets.feedback_filter_hz
        return out


def _gains_for(name, plant, target) -> PIDGains:
    if target.structure == "pi2dof":
        return tune_pi_2dof(plant, target.crossover_rad_s, integral_ratio=target.integral_ratio,
                            loop=name, sample_time=target.sample_time)
    if target.structure == "pi":
        return tune_pi(plant, target.crossover_rad_s, target.phase_margin_deg, loop=name,
                       sample_time=target.sample_time)
    return tune_pid(plant, target.crossover_rad_s, target.phase_margin_deg, loop=name,
                    sample_time=target.sample_time, integral_ratio=target.integral_ratio,
                    derivative_filter=target.derivative_filter)


def _relaxed(exc: InfeasibleTarget, target: LoopTarget) -> LoopTarget | None:
    """The nearest feasible target after ``exc`` (for ``adapt=True``), or None."""
    lo, hi = exc.phase_margin_range
    if math.isfinite(exc.best_crossover_rad_s) and exc.best_crossover_rad_s > 0:
        # keep the phase margin, lower the crossover (5 % inside the feasible edge)
        return dataclasses.replace(target, crossover_rad_s=0.95 * exc.best_crossover_rad_s)
    if math.isfinite(lo):
        # e.g. a stiff (spring) load: the plant has too little lag for the target PM; take
        # the lowest PM the structure reaches, 5 deg inside the feasible interval
        pm = min(lo + 5.0, 0.5 * (lo + hi)) if target.phase_margin_deg < lo else hi - 5.0
        return dataclasses.replace(target, phase_margin_deg=pm)
    if target.structure == "pi2dof":
        # the 2-DOF PI has no PM to trade: its slowest closed-loop pole stays complex (or the
        # loop unstable) at every integral ratio, so lower the crossover (by the factor of the
        # other relaxations; a slower loop sees less of the plant's lag)
        return dataclasses.replace(target, crossover_rad_s=0.7 * target.crossover_rad_s)
    return None


def _pi2dof_best_crossover(name, plant, target: LoopTarget) -> float:
    """Highest crossover [rad/s] below ``target.crossover_rad_s`` (down to 1 %) at which the
    2-DOF PI keeps the target's minimum PM (geometric bisection to 0.1 %); nan if none."""
    def keeps(wc):
        try:
            g = tune_pi_2dof(plant, wc, integral_ratio=target.integral_ratio, loop=name,
                             sample_time=target.sample_time)
        except DesignError:
            return False
        m = loop_margins(plant, g)
        return m["stable"] and m["phase_margin_deg"] >= target.phase_margin_deg

    hi = target.crossover_rad_s
    lo = 1e-2 * hi
    if not keeps(lo):
        return math.nan
    while hi / lo > 1.001:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if keeps(mid) else (lo, mid)
    return lo


def _make_loop(name, plant, target, units, linear_range, adapt=False,
               kp_max=math.inf, kp_limit_text="") -> LoopTuning:
    """Tune, verify with control.stability_margins and (``adapt``) relax until feasible."""
    notes = []
    first_wc = target.crossover_rad_s
    for _ in range(12):
        try:
            gains = _gains_for(name, plant, target)
        except InfeasibleTarget as exc:
            relaxed = _relaxed(exc, target) if adapt else None
            if relaxed is None:
                raise
            notes.append(f"{name}: {exc}; used wc={relaxed.crossover_rad_s:.4g} rad/s "
                         f"PM={relaxed.phase_margin_deg:.3g} deg")
            target = relaxed
            continue
        if gains.kp > kp_max:
            # at high frequency G ~ 1/(L s) and kp ~ L wc cos(phi): scale wc to the limit
            fits = target.crossover_rad_s * kp_max / gains.kp
            msg = (f"{name} loop: target crossover {target.crossover_rad_s:g} rad/s needs kp "
                   f"{gains.kp:.4g} {units[1]}/{units[0]}, above the {kp_max:.4g} that "
                   f"{kp_limit_text}; best achievable: about {fits:.4g} rad/s")
            if not adapt:
                raise DesignError(msg)
            notes.append(msg)
            target = dataclasses.replace(target, crossover_rad_s=0.95 * fits)
            continue
        m = loop_margins(plant, gains)
        if not m["stable"]:
            msg = (f"{name} loop: the tuned loop (kp {gains.kp:.4g}, ki {gains.ki:.4g}) is "
                   f"unstable when closed (phase margin {m['phase_margin_deg']:.1f} deg at "
                   f"{m['crossover_rad_s']:.4g} rad/s); lower the crossover target "
                   f"{target.crossover_rad_s:g} rad/s")
            if not adapt:
                raise DesignError(msg)
            notes.append(msg)
            target = dataclasses.replace(target, crossover_rad_s=0.7 * target.crossover_rad_s)
            continue
        wc_err = abs(m["crossover_rad_s"] / target.crossover_rad_s - 1)
        pm_err = abs(m["phase_margin_deg"] - target.phase_margin_deg)
        if target.structure == "pi2dof" and wc_err <= CROSSOVER_RTOL:
            # the PM follows from the integral zero; the target is its minimum
            pm_err = 0.0
            if m["phase_margin_deg"] < target.phase_margin_deg - PM_ATOL_DEG:
                msg = (f"{name} loop: at crossover {target.crossover_rad_s:g} rad/s the 2-DOF PI "
                       f"(integral zero at wc/{gains.kp * target.crossover_rad_s / gains.ki:.3g}) "
                       f"keeps PM {m['phase_margin_deg']:.1f} deg, below the minimum "
                       f"{target.phase_margin_deg:g} deg")
                if not adapt:
                    best = _pi2dof_best_crossover(name, plant, target)
                    raise DesignError(msg + "; best achievable: crossover " + (
                        f"{best:.4g} rad/s" if math.isfinite(best) else "none found down to "
                        f"{1e-2 * target.crossover_rad_s:.4g} rad/s"))
                notes.append(msg)
                target = dataclasses.replace(target, crossover_rad_s=0.9 * target.crossover_rad_s)
                continue
        wc_m, pm_m = m["crossover_rad_s"], m["phase_margin_deg"]
        if wc_err > CROSSOVER_RTOL or pm_err > PM_ATOL_DEG:
            # the loop crosses 0 dB again elsewhere with a smaller margin: a resonance above the
            # crossover, or a notch of the plant below it (the current loop's i/U where the
            # motor's mechanics resonate against the oil: the back-EMF takes the voltage)
            wt = target.crossover_rad_s
            at = [(w, p) for w, p in m["crossings"] if abs(w / wt - 1) <= CROSSOVER_RTOL]
            others = [(w, p) for w, p in m["crossings"] if (w, p) not in at]
            ms, w_ms = sensitivity_peak(m["open_loop"])
            where = ", ".join(f"{w:.4g} rad/s (PM {p:.1f} deg)" for w, p in others)
            if (at and abs(at[0][1] - target.phase_margin_deg) <= PM_ATOL_DEG
                    and target.structure != "pi2dof" and ms <= LOOP_MS_MAX):
                # designed crossover met; the others are robust enough: keep the loop, and
                # report the designed crossover (the outer loops separate from it)
                notes.append(f"{name} loop: also crosses 0 dB at {where}; accepted: Ms "
                             f"{ms:.3g} <= {LOOP_MS_MAX:g}")
                wc_m, pm_m = at[0]
            else:
                msg = (f"{name} loop: tuned for crossover {wt:g} rad/s and PM "
                       f"{target.phase_margin_deg:g} deg, but control.stability_margins measures "
                       f"PM {m['phase_margin_deg']:.1f} deg at {m['crossover_rad_s']:.4g} rad/s "
                       f"(another 0 dB crossing, e.g. a resonance; Ms {ms:.3g} at "
                       f"{w_ms:.4g} rad/s); lower the crossover target")
                if not adapt:
                    raise DesignError(msg)
                notes.append(msg)
                # a notch below the crossover needs more gain there, a resonance above it less
                raise_to = min(1.25 * wt, 0.95 * wt * kp_max / gains.kp, 2.0 * first_wc)
                notch = others and all(w < wt for w, _ in others)
                wc_new = raise_to if notch and raise_to > 1.01 * wt else 0.7 * wt
                target = dataclasses.replace(target, crossover_rad_s=wc_new)
                continue
        return LoopTuning(
            name=name, gains=gains, target=target, plant=plant, open_loop=m["open_loop"],
            closed_loop=m["closed_loop"], crossover_rad_s=wc_m,
            phase_margin_deg=pm_m, gain_margin_db=m["gain_margin_db"],
            phase_crossover_rad_s=m["phase_crossover_rad_s"],
            bandwidth_rad_s=bandwidth(m["closed_loop"]), linear_range=linear_range(gains),
            units=units, notes=tuple(notes),
        )  # fmt: skip
    raise DesignError(f"{name} loop: no feasible target found by relaxation: "
                      + " | ".join(notes[-3:]))


def _within_sensitivity(loop: LoopTuning, make, limit: float = POSITION_MS_MAX,
                        steps: int = 7) -> LoopTuning:
    """``loop`` if its sensitivity peak is at most ``limit``; else the same loop re-tuned at
    the highest crossover whose peak is at most 0.95 ``limit`` (geometric bisection, ``steps``
    halvings of the log-interval from 1 % of the first crossover to it: 3.7 % at 7), the
    relaxation recorded in its notes (if even 1 % of the crossover does not get there, ``loop``
    is returned with that in its notes, and the check fails its Ms). The 5 % keep the result
    inside the limit of the check, whose peak comes from its own linearisation of the closed
    loop (it agreed with this one to 0.01 % on a crane model: 4.3675 against 4.368)."""
    ms, w_ms = sensitivity_peak(loop.open_loop)
    if ms <= limit:
        return loop
    ms_max = 0.95 * limit
    msg = (f"{loop.name} loop: at crossover {loop.crossover_rad_s:.4g} rad/s the sensitivity "
           f"peak is Ms = {ms:.3g} at {w_ms:.4g} rad/s, above {limit:g}")
    hi, lo = loop.target.crossover_rad_s, 1e-2 * loop.target.crossover_rad_s

    def trial(wc):
        try:
            cand = make(dataclasses.replace(loop.target, crossover_rad_s=wc))
        except DesignError:
            return None
        return cand if sensitivity_peak(cand.open_loop)[0] <= ms_max else None

    best = trial(lo)
    if best is None:
        # kept as it is: a design the check then fails on its Ms, rather than no design (the
        # paper's printed parameters, where the piston barely moves: |L| ~ 1 over two decades)
        return dataclasses.replace(loop, notes=loop.notes + (
            f"{msg}; no crossover down to {lo:.4g} rad/s keeps Ms <= {ms_max:g}: kept at "
            f"{loop.crossover_rad_s:.4g} rad/s (the check fails its Ms)",))
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        cand = trial(mid)
        lo, hi, best = (mid, hi, cand) if cand is not None else (lo, mid, best)
    ms_new, w_new = sensitivity_peak(best.open_loop)
    return dataclasses.replace(best, notes=loop.notes + best.notes + (
        f"{msg}; used wc={best.crossover_rad_s:.4g} rad/s (Ms {ms_new:.3g} at "
        f"{w_new:.4g} rad/s)",))


def _separated(inner: LoopTuning, outer_name: str, target: LoopTarget, ratio: float,
               adapt: bool) -> LoopTarget:
    """Check (or, with ``adapt``, enforce) that the outer target sits ``ratio`` x below the
    achieved inner crossover."""
    wi, wo = inner.crossover_rad_s, target.crossover_rad_s
    if wi / wo >= ratio * (1 - 1e-9):
        return target
    if adapt:
        return dataclasses.replace(target, crossover_rad_s=wi / ratio)
    raise DesignError(
        f"bandwidth separation: the {outer_name} loop target crossover {wo:.4g} rad/s must be at "
        f"least {ratio:g}x below the {inner.name} loop crossover {wi:.4g} rad/s (ratio "
        f"{wi / wo:.2f}); best achievable {outer_name} crossover with this {inner.name} loop: "
        f"{wi / ratio:.4g} rad/s"
    )


def tune_cascade(model: Model, targets: CascadeTargets | None = None, *,
                 adapt: bool = False) -> CascadeTuning:
    """Tune the current, speed and position loops of ``model``, innermost first.

    Saturation-aware limits: the holding point must lie inside the limits (holding current
    below ``motor.current_limit``, holding voltage below ``motor.bus_voltage``), and the
    current loop's ``kp`` must let a current-reference step from the holding current to the
    current limit stay inside the bus voltage (``kp <= (U_bus - U_hold)/(I_max - i_hold)``);
    a crossover target that needs more raises, naming the crossover that fits. The linear
    range (error step before the proportional action saturates the next limit) of every loop
    is reported.

    Parameters
    ----------
    model : Model
    targets : CascadeTargets, optional
        Defaults: see :class:`CascadeTargets`.
    adapt : bool
        False (default): an infeasible target raises. True: it is relaxed to the nearest
        feasible one (lower crossover at the same PM; if none, the nearest reachable PM), the
        outer targets are lowered to keep the separation, and every relaxation is recorded in
        :attr:`LoopTuning.notes` (used by :func:`default_design`, so that any model gets a
        design).

    Returns
    -------
    CascadeTuning

    Raises
    ------
    DesignError
        An infeasible target (names the loop, the target and the best achievable), violated
        bandwidth separation, an unstable loop, or a holding point outside the limits.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> t = tune_cascade(load_model("wang2021"))
    >>> t.loops["speed"].phase_margin_deg > 59
    True
    """
    targets = CascadeTargets() if targets is None else targets
    m = model.motor
    op = equilibrium(model)
    i_hold, u_hold, w_hold = float(op.x[_IDX["i"]]), float(op.U), float(op.x[_IDX["omega"]])
    if not abs(i_hold) < m.current_limit:
        raise DesignError(f"holding the load needs {i_hold:.3g} A, beyond motor.current_limit "
                          f"{m.current_limit:g} A: no loop can hold position")
    if not abs(u_hold) < m.bus_voltage:
        raise DesignError(f"holding the load needs {u_hold:.3g} V, beyond motor.bus_voltage "
                          f"{m.bus_voltage:g} V: no loop can hold position")
    headroom_u, headroom_i = m.bus_voltage - abs(u_hold), m.current_limit - abs(i_hold)
    # highest motor speed the bus allows at the holding current (back-EMF limit) [rad/s]
    w_max = (m.bus_voltage - m.resistance * abs(i_hold)) / m.back_emf_constant

    loops: dict[str, LoopTuning] = {}
    ratio = targets.min_separation
    loops["current"] = _make_loop(
        "current", current_loop_plant(model), targets.current, ("A", "V"),
        lambda g: headroom_u / g.kp, adapt, kp_max=headroom_u / headroom_i,
        kp_limit_text=(f"keeps a current step from the holding {i_hold:.3g} A to the "
                       f"{m.current_limit:g} A limit within the {m.bus_voltage:g} V bus"),
    )  # fmt: skip
    speed_target = _separated(loops["current"], "speed", targets.speed, ratio, adapt)
    loops["speed"] = _make_loop("speed", speed_loop_plant(model, loops["current"].gains),
                                speed_target, ("rad/s", "A"), lambda g: headroom_i / g.kp, adapt)
    position_target = _separated(loops["speed"], "position", targets.position, ratio, adapt)
    g_x = position_loop_plant(model, (loops["current"].gains, loops["speed"].gains),
                              targets.position.sample_time, targets.feedback_filter_hz,
                              targets.computation_delay)
    def position_loop(target):
        return _make_loop("position", g_x, target, ("m", "rad/s"),
                          lambda g: (w_max - abs(w_hold)) / g.kp, adapt)

    loops["position"] = position_loop(position_target)
    if adapt:
        loops["position"] = _within_sensitivity(loops["position"], position_loop)
    separation = {
        "current/speed": loops["current"].crossover_rad_s / loops["speed"].crossover_rad_s,
        "speed/position": loops["speed"].crossover_rad_s / loops["position"].crossover_rad_s,
    }
    return CascadeTuning(loops=loops, targets=targets, separation=separation)



"""Controller designs: the gains of every loop, as frozen dataclasses read from and written to TOML.

A design file (or a model file's ``[design]`` section) looks like::

    [design]
    sample_time = 0.005          # s, outer loop (position controller and ESO), 200 Hz
    feedback_filter_hz = 40.0    # Hz, 2nd-order Butterworth on the measured position; 0: none
    computation_delay = 0.0      # s, sample instant to command applied, 0..sample_time

    [design.dvsmc]               # damping-variable SMC (docs/equations.md §3)
    omega_n = 15.0               # rad/s
    xi_min = 0.3
    xi_max = 0.7
    delta = 1.0e5                # 1/m^2
    epsilon = 0.5                # m/s^3, reaching-law gain
    phi = 0.02                   # m/s^2, boundary layer of sat(sigma/phi)
    reaching = "sat"             # "sign" | "sat" | "exponential"
    k_exp = 0.0                  # 1/s, proportional term of the exponential reaching law

    [design.smc]                 # classical SMC
    omega_n = 15.0
    xi = 0.707
    epsilon = 0.5
    phi = 0.02
    reaching = "sat"
    k_exp = 0.0

    [design.observer]            # 4th-order ESO (docs/equations.md §4): gains l_i / tau^i
    omega0 = 60.0                # rad/s, bandwidth: l = [4, 6, 4, 1] * omega0^i, tau = 1
    variant = "model"            # "model" (uses g3, A1..A3) | "integrator" (bare chain)

    [design.position_loop]       # PID baseline: omega_ref [rad/s] from position error [m]
    kp = 1.0e4
    ki = 0.0
    kd = 0.0
    setpoint_weight = 1.0        # b: proportional term on b r - y (2-DOF PI; needs ki > 0 if < 1)
    anti_windup = "output"       # "output" (speed limit) | "drive" (also current/voltage limits)
    [design.speed_loop]          # i_ref [A] from speed error [rad/s]
    kp = 0.05
    ki = 2.0
    kd = 0.0
    [design.current_loop]        # U [V] from current error [A]
    kp = 3.0
    ki = 500.0
    kd = 0.0

Every value is validated when the design is built; an error names the key and the reason.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..choices import Law, ObserverVariant, Placement, Reaching
from ..errors import DesignError, IncompleteDesignError
from ..model.params import read_toml_section
from ..validate import CheckedFields, choice, number
from ..validate import expression as _expr

if TYPE_CHECKING:
    import sympy as sp

    from ..model.params import Model

__all__ = [
    "ANTI_WINDUP",
    "OBSERVER_VARIANTS",
    "REACHING_LAWS",
    "bandwidth_gains",
    "Design",
    "law_speed_limit",
    "design_from_dict",
    "DVSMCGains",
    "load_design",
    "ObserverGains",
    "PIDGains",
    "SMCGains",
]

REACHING_LAWS = Reaching.values()
#: Anti-windup modes of the position loop (:class:`PIDGains`).
ANTI_WINDUP = ("output", "drive")
OBSERVER_VARIANTS = ObserverVariant.values()


def _num(unit: str, *, positive: bool = True, default: float | None = None):
    meta = {"unit": unit, "positive": positive}
    return field(metadata=meta) if default is None else field(default=default, metadata=meta)


class _Block(CheckedFields):
    """A design block: numeric fields checked as declared (:func:`_num`), reaching law named."""

    _section = ""
    _error = DesignError

    def _where(self, name: str) -> str:
        return f"design.{self._section}.{name}" if self._section else f"design.{name}"

    def __post_init__(self) -> None:
        super().__post_init__()
        reaching = getattr(self, "reaching", None)
        if reaching is not None:
            object.__setattr__(self, "reaching",
                               choice(f"design.{self._section}.reaching", reaching, Reaching))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class DVSMCGains(_Block):
    """Damping-variable sliding surface and reaching law (SI; delta in 1/m^2)."""

    _section = "dvsmc"
    omega_n: float = _num("rad/s")
    xi_min: float = _num("-", positive=False)
    xi_max: float = _num("-", positive=False)
    delta: float = _num("1/m^2", positive=False)
    epsilon: float = _num("m/s^3", positive=False)
    phi: float = _num("m/s^2")
    reaching: str = "sat"
    k_exp: float = _num("1/s", positive=False, default=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.xi_min + self.xi_max > 0:
            raise DesignError("design.dvsmc: xi_min + xi_max must be > 0 (the damping at e = 0); "
                              f"received {self.xi_min + self.xi_max!r}")


@dataclass(frozen=True)
class SMCGains(_Block):
    """Classical sliding surface sigma = e'' + 2 xi omega_n e' + omega_n^2 e."""

    _section = "smc"
    omega_n: float = _num("rad/s")
    xi: float = _num("-")
    epsilon: float = _num("m/s^3", positive=False)
    phi: float = _num("m/s^2")
    reaching: str = "sat"
    k_exp: float = _num("1/s", positive=False, default=0.0)


@dataclass(frozen=True)
class ObserverGains(_Block):
    """ESO gains: bandwidth omega0 (l = [4, 6, 4, 1] omega0^i with tau = 1) or explicit l, tau."""

    _section = "observer"
    omega0: float = _num("rad/s")
    variant: str = "model"
    l: tuple[float, float, float, float] | None = None
    tau: float = 1.0
    #: How omega0 sets the gains (without explicit ``l``): "base" puts the roots of the base
    #: polynomial s^4 + l1 s^3 + l2 s^2 + l3 s + l4 at -omega0 (the paper's reading, for both
    #: variants; with the model variant the error poles then differ and the checks report
    #: them); "error" puts the poles of the estimation-error dynamics at -omega0/tau.
    placement: str = Placement.BASE.value

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "placement",
                           choice("design.observer.placement", self.placement, Placement))
        object.__setattr__(self, "variant",
                           choice("design.observer.variant", self.variant, ObserverVariant))
        object.__setattr__(self, "tau", number("design.observer.tau", self.tau, positive=True,
                                               error=DesignError))
        if self.l is not None:
            if isinstance(self.l, str | bytes) or len(self.l) != 4:
                raise DesignError(
                    f"design.observer.l must be 4 finite numbers; received {self.l!r}"
                )
            l = tuple(number(f"design.observer.l[{k}]", v, error=DesignError)
                      for k, v in enumerate(self.l))
            object.__setattr__(self, "l", l)

    def gains(self) -> tuple[float, float, float, float]:
        """``l1..l4`` (explicit ones, or the bandwidth parameterisation)."""
        if self.l is not None:
            return self.l
        return tuple(float(g) for g in bandwidth_gains(self.omega0))

    def scaled_gains(self) -> tuple[float, float, float, float]:
        """The corrections ``l_i / tau^i`` [1/s^i] of the ESO (corrected l1/tau,
        docs/equations.md §4)."""
        return tuple(li / self.tau ** (k + 1) for k, li in enumerate(self.gains()))


@dataclass(frozen=True)
class PIDGains(_Block):
    """One loop of the cascade: out = kp e + ki ∫e dt + kd de/dt (units per loop, see module)."""

    _section = "loop"
    kp: float = _num("-", positive=False)
    ki: float = _num("-", positive=False, default=0.0)
    kd: float = _num("-", positive=False, default=0.0)
    #: Derivative filter time constant [s] (0: none; only used when kd > 0).
    tf: float = _num("s", positive=False, default=0.0)
    #: Sample time of this loop [s]; 0 means continuous (an analog or fast digital drive).
    sample_time: float = _num("s", positive=False, default=0.0)
    #: Setpoint weight b in [0, 1] [-] (2-DOF PI): the proportional term acts on ``b r - y``,
    #: the integral on the error ``r - y``. 1: the 1-DOF PI; 0: I-P (the reference enters
    #: through the integral only). Used by the position loop; the drive loops take 1.
    setpoint_weight: float = _num("-", positive=False, default=1.0)
    #: Anti-windup of the position loop's integral (conditional integration): "output" freezes
    #: it while u* is at the speed limit and the error drives further in; "drive" also while
    #: the drive cannot follow u* (current reference at the current limit, voltage at the bus).
    #: The drive loops always use back-calculation.
    anti_windup: str = "output"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.setpoint_weight <= 1.0:
            raise DesignError(f"{self._where('setpoint_weight')} must lie in [0, 1]; received "
                              f"{self.setpoint_weight!r}")
        if self.anti_windup not in ANTI_WINDUP:
            raise DesignError(f"{self._where('anti_windup')} must be one of {ANTI_WINDUP}; "
                              f"received {self.anti_windup!r}")
        if self.setpoint_weight != 1.0 and self.ki == 0.0:
            raise DesignError(f"{self._where('setpoint_weight')} = {self.setpoint_weight!r} "
                              "needs integral action (ki > 0): without it the loop settles at "
                              "b r instead of r")


@dataclass(frozen=True)
class CascadeGains(_Block):
    """The cascade law's horizon, move penalty and Kalman filter (``law = "cascade"``,
    :mod:`eha_design.controller.cascade_law`, docs/controllers.md).

    ``horizon``: samples over which the predicted surface is fitted; ``move_weight`` [-]: the
    dimensionless move penalty lambda; ``residual_damping`` [-]: oscillatory modes of the
    controller's model damped less than this ratio (and faster than
    :data:`eha_design.controller.cascade_design.RESIDUAL_MIN_FREQUENCY` of the Nyquist rate,
    or than ``residual_frequency`` [rad/s] where that is lower; 0: the Nyquist fraction only)
    are residualised in the law's prediction (0: none;
    :func:`eha_design.controller.cascade_design.residual_modes`). ``disturbance_rate`` [1/s]:
    the decay rate of the slowest estimation-error mode, reached by weighting the disturbance
    random walks (:func:`eha_design.controller.cascade_design.kalman_design`). The noise levels
    are standard deviations of the measurements: position [m], motor speed [rad/s], current [A].
    ``speed_limit`` [rad/s]: the largest motor-speed command of the cascade law (0: the
    drive's, the bus voltage over Ke): the speed from which its surface can brake at the
    current limit (:func:`eha_design.tuning.defaults.default_cascade_gains`).
    """

    _section = "cascade"
    disturbance_rate: float = _num("1/s")
    position_noise: float = _num("m")
    speed_noise: float = _num("rad/s")
    current_noise: float = _num("A")
    horizon: float = _num("samples", default=3.0)
    move_weight: float = _num("-", positive=False, default=0.0)
    residual_damping: float = _num("-", positive=False, default=0.0)
    speed_limit: float = _num("rad/s", positive=False, default=0.0)
    residual_frequency: float = _num("rad/s", positive=False, default=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.speed_limit >= 0:
            raise DesignError("design.cascade.speed_limit must be >= 0 rad/s (0: the drive's "
                              f"bus-voltage speed); received {self.speed_limit!r}")
        if not 0 <= self.residual_damping < 1:
            raise DesignError("design.cascade.residual_damping must be in [0, 1) (a damping "
                              f"ratio); received {self.residual_damping!r}")
        if self.horizon != int(self.horizon) or not 1 <= self.horizon <= 10:
            raise DesignError("design.cascade.horizon must be an integer in [1, 10] samples; "
                              f"received {self.horizon!r}")
        object.__setattr__(self, "horizon", int(self.horizon))


#: What the SMC / DV-SMC of a design run: the paper's continuous law with the ESO
#: ("continuous"), its printed Eq. 14/21 ("printed"), the sampled-data law on the reduced model
#: with the ESO ("sampled"), or the cascade law with its Kalman filter ("cascade", needs a
#: ``[design.cascade]`` block).
DESIGN_LAWS = Law.values()


@dataclass(frozen=True)
class Design:
    """A complete controller design for every controller the toolkit simulates."""

    dvsmc: DVSMCGains
    smc: SMCGains
    observer: ObserverGains
    position_loop: PIDGains
    speed_loop: PIDGains
    current_loop: PIDGains
    sample_time: float = 0.005
    feedback_filter_hz: float = 40.0
    source: str = ""
    #: Time [s] from the sample instant to the moment the new command reaches the drive, in
    #: ``[0, sample_time]``: the controller's computation (and output) delay. Over each sample
    #: the drive then receives the previous command for this long and the new one for the
    #: rest (the exact ZOH split, Astrom & Wittenmark sec. 2.3). The simulation applies it,
    #: and the cascade law, its Kalman filter and the check's margins are designed and
    #: measured on the loop with it (docs/controllers.md, "The computation delay"). 0: the
    #: command acts at the sample instant, as the paper assumes.
    computation_delay: float = 0.0
    #: Time scale k in (0, 1] of the controller's model of the plant: the SMC/DV-SMC law and
    #: the model-assisted ESO use g3*k^2, A1*k^3, A2*k^2, A3*k (a copy of the plant slowed by
    #: k; 1: the plant itself). See eha_design.tuning.defaults.controller_time_scale.
    controller_time_scale: float = 1.0
    #: The SMC / DV-SMC law this design runs (:data:`DESIGN_LAWS`).
    law: str = "continuous"
    #: The cascade law's Kalman filter and horizon (required by ``law = "cascade"``).
    cascade: CascadeGains | None = None

    def __post_init__(self) -> None:
        if self.law not in DESIGN_LAWS:
            raise DesignError(f"design.law must be one of {DESIGN_LAWS}; received {self.law!r}")
        if self.law == "cascade" and self.cascade is None:
            raise DesignError("design.law = 'cascade' needs a [design.cascade] block "
                              "(disturbance_rate, position_noise, speed_noise, current_noise)")
        if not isinstance(self.source, str):
            raise DesignError(f"design.source must be a string; received {self.source!r:.60}")
        for name, cls in (("dvsmc", DVSMCGains), ("smc", SMCGains), ("observer", ObserverGains),
                          ("position_loop", PIDGains), ("speed_loop", PIDGains),
                          ("current_loop", PIDGains)):
            if not isinstance(getattr(self, name), cls):
                raise DesignError(f"design.{name} must be a {cls.__name__}; received "
                                  f"{getattr(self, name)!r}")
        k = number("design.controller_time_scale", self.controller_time_scale, error=DesignError)
        if not 0 < k <= 1:
            raise DesignError(f"design.controller_time_scale must be in (0, 1]; received {k!r}")
        for name, unit, positive in (("sample_time", "s", True),
                                     ("feedback_filter_hz", "Hz", False)):
            object.__setattr__(self, name, number(f"design.{name}", getattr(self, name),
                                                  unit=unit, positive=positive,
                                                  nonneg=not positive, error=DesignError))
        object.__setattr__(self, "controller_time_scale", k)
        tau = number("design.computation_delay", self.computation_delay, unit="s",
                     nonneg=True, error=DesignError)
        if tau > self.sample_time:
            raise DesignError(f"design.computation_delay must be at most the sample time "
                              f"{self.sample_time:g} s (a controller that takes longer is "
                              f"slower than its own rate); received {tau!r} s")
        object.__setattr__(self, "computation_delay", tau)
        nyquist = 0.5 / self.sample_time
        if self.feedback_filter_hz >= nyquist:
            raise DesignError(f"design.feedback_filter_hz must be below the Nyquist frequency "
                              f"{nyquist:g} Hz; received {self.feedback_filter_hz!r}")

    def replace(self, **changes) -> Design:
        """A copy with top-level fields or whole blocks replaced."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"sample_time": self.sample_time,
                               "feedback_filter_hz": self.feedback_filter_hz,
                               "controller_time_scale": self.controller_time_scale,
                               "law": self.law}
        if self.computation_delay:
            out["computation_delay"] = self.computation_delay
        if self.source:
            out["source"] = self.source
        for name in ("dvsmc", "smc", "observer", "position_loop", "speed_loop", "current_loop"):
            block = {k: v for k, v in getattr(self, name).to_dict().items() if v is not None}
            if "l" in block:
                block["l"] = list(block["l"])
            out[name] = block
        if self.cascade is not None:
            out["cascade"] = self.cascade.to_dict()
        return out

    def to_toml(self) -> str:
        """The design as a ``[design]`` TOML section (readable by :func:`load_design`)."""
        d = self.to_dict()
        lines = ["[design]"]
        for k, v in d.items():
            if not isinstance(v, dict):
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                lines.append(f"\n[design.{k}]")
                lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
        return "\n".join(lines) + "\n"

    def write(self, path: str | Path) -> Path:
        """Write the design to a TOML file."""
        path = Path(path)
        path.write_text(self.to_toml())
        return path


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        # JSON string escapes are TOML basic-string escapes; TOML also wants DEL escaped
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


_BLOCKS = {
    "dvsmc": DVSMCGains,
    "smc": SMCGains,
    "observer": ObserverGains,
    "position_loop": PIDGains,
    "speed_loop": PIDGains,
    "current_loop": PIDGains,
}


def design_from_dict(data: Mapping[str, Any], base: Design | None = None) -> Design:
    """Build a design from a ``[design]`` mapping; blocks absent from it are taken from ``base``.

    Raises
    ------
    DesignError
        On an unknown block or key, a missing block (without ``base``) or an invalid value.
    """
    if not isinstance(data, Mapping):
        raise DesignError(f"design must be a table ([design]); received {type(data).__name__} "
                          f"{repr(data)[:60]}")
    data = dict(data)
    blocks: dict[str, Any] = {}
    for name, cls in _BLOCKS.items():
        raw = data.pop(name, None)
        if raw is None:
            if base is None:
                raise IncompleteDesignError(f"design.{name} is missing")
            blocks[name] = getattr(base, name)
            continue
        if not isinstance(raw, Mapping):
            raise DesignError(f"design.{name} must be a table ([design.{name}]); received "
                              f"{type(raw).__name__} {repr(raw)[:60]}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise DesignError(f"unknown key design.{name}.{str(unknown[0])[:60]!r}; known: "
                              f"{', '.join(sorted(known))}")
        required = {f.name for f in fields(cls) if f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING}
        if base is None and required - set(raw):
            # a partial block is completed from the default design, as inside a model file
            lacking = ", ".join(sorted(required - set(raw)))
            raise IncompleteDesignError(f"design.{name} lacks {lacking}")
        try:
            kwargs = dict(raw)
            if base is not None:
                kwargs = {**getattr(base, name).to_dict(), **kwargs}
            blocks[name] = cls(**kwargs)
        except TypeError as exc:
            raise DesignError(f"design.{name}: {exc}") from None
        except DesignError as exc:
            raise DesignError(str(exc).replace("design.loop.", f"design.{name}.")) from None
    raw = data.pop("cascade", None)
    if raw is None:
        cascade_block = None if base is None else base.cascade
    else:
        if not isinstance(raw, Mapping):
            raise DesignError(f"design.cascade must be a table; received {raw!r}")
        known = {f.name for f in fields(CascadeGains)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise DesignError(f"unknown key design.cascade.{unknown[0]}; known: "
                              f"{', '.join(sorted(known))}")
        kw = dict(raw)
        if base is not None and base.cascade is not None:
            kw = {**base.cascade.to_dict(), **kw}
        try:
            cascade_block = CascadeGains(**kw)
        except TypeError as exc:
            raise DesignError(f"design.cascade: {exc}") from None
    top = {"sample_time", "feedback_filter_hz", "source", "controller_time_scale", "law",
           "computation_delay"}
    unknown = sorted(set(data) - top)
    if unknown:
        raise DesignError(f"unknown key design.{str(unknown[0])[:60]!r}; known top-level keys: "
                          f"{', '.join(sorted(top))} and blocks {', '.join(_BLOCKS)}")
    kwargs = {k: data[k] for k in top if k in data}
    if base is not None:
        kwargs = {"sample_time": base.sample_time, "feedback_filter_hz": base.feedback_filter_hz,
                  "source": base.source, "controller_time_scale": base.controller_time_scale,
                  "law": base.law, "computation_delay": base.computation_delay, **kwargs}
    return Design(**blocks, **kwargs, cascade=cascade_block)


def load_design(path: str | Path, base: Design | None = None) -> Design:
    """Read a design file (its ``[design]`` section); see :func:`design_from_dict`."""
    path, section = read_toml_section(path, "design", "design file", DesignError)
    try:
        return design_from_dict(section, base=base)
    except DesignError as exc:  # same type (IncompleteDesignError stays one), with the file
        raise type(exc)(f"{path}: {exc}") from None


def bandwidth_gains(omega0: Any) -> list[sp.Expr]:
    """ESO gains ``[4 w0, 6 w0^2, 4 w0^3, w0^4]``: all roots at ``-w0`` [rad/s] for tau = 1.

    Examples
    --------
    >>> bandwidth_gains(2)
    [8, 24, 32, 16]
    """
    w0 = _expr("omega0", omega0, True)
    return [4 * w0, 6 * w0**2, 4 * w0**3, w0**4]


def law_speed_limit(model: Model, design: Design, controller: str,
                    law: str | None = None) -> float:
    """The speed-command limit [rad/s] of ``controller`` without an explicit ``speed_limit``:
    the bus voltage over Ke, or for the cascade SMC / DV-SMC (``law``, default the design's)
    the smaller ``design.cascade.speed_limit`` when it is set (> 0)."""
    m = model.motor
    wlim = m.bus_voltage / m.back_emf_constant
    kb = design.cascade
    law = design.law if law is None else law
    if (controller in ("smc", "dvsmc") and law == "cascade" and kb is not None
            and kb.speed_limit > 0):
        import numpy as np  # a ModelArrays' bus voltage is an array

        return np.minimum(wlim, kb.speed_limit)
    return wlim

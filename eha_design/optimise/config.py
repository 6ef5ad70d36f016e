"""The ``[optimise]`` configuration: scenarios, cost weights, gain bounds, limits, robust set.

A configuration comes from a model file's ``[optimise]`` section, from a separate TOML file
with that section, or from the defaults; command-line flags override it
(:meth:`OptimiseConfig.replace`). Every key is optional::

    [optimise]
    controller = "dvsmc"        # "dvsmc" | "smc"
    step_fractions = [0.05, 0.15, 0.5]  # step sizes from x0 as fractions of the stroke
    steps = [0.005, 0.015, 0.05]  # m, absolute step sizes instead (here the paper's 5, 15,
                                # 50 mm); default none: step_fractions of the stroke
    horizon = 0.6               # s, simulated time of each step scenario; default: from the
                                # model's time scales (scenarios.horizon_for: travel of the
                                # largest step at the rated speed + 12 / omega_n)
    x0 = 0.0                    # m, initial position
    load = 5000.0               # N, load force (default: the model's load.force)
    n_sub = 5                   # RK4 substeps per sample inside the NLP; default: from the
                                # fastest mode of the continuous part (scenarios.nlp_substeps)
    law = "cascade"             # "cascade" (the default design's law: the law's gains and
                                # lambda by IPOPT, the Kalman disturbance rate on a grid,
                                # eha_design.optimise.cascade) | "continuous" | "sampled" (the
                                # paper's laws with the ESO, from tuning.defaults.paper_design);
                                # default: the starting design's law
    starts = 4                  # multistart, at most: the design's gains, then the
                                # (starts - 1) best of 10 (starts - 1) seeded Latin-hypercube
                                # points (default 4 for the paper laws; 1 for the cascade law,
                                # whose start is the tuned default design and whose outer
                                # stage adds one more solve)
                                # points, run in order until one passes every re-check
    seed = 0
    max_iter = 60               # IPOPT iterations per start (default 60 for the paper laws,
                                # 30 for the cascade law: eha_design.optimise.cascade)
    tol = 1e-6                  # IPOPT tolerance (on the scaled problem)
    fix = []                    # decision variables held at the design's value
    eso_placement = "design"    # omega0 -> ESO gains as design.observer.placement: "base"
                                # (l = [4, 6, 4, 1] omega0^i) | "error" (every error pole at
                                # -omega0) | "design" (the starting design's placement)
    baseline = "none"           # "none" | "differential-evolution" | "nelder-mead"
    baseline_evaluations = 3000 # cost evaluations the derivative-free baseline may use

    [optimise.sine]             # optional sinusoidal tracking scenario
    amplitude = 0.01            # m
    frequency_hz = 1.0          # Hz
    duration = 2.0              # s
    x0 = 0.01                   # m, start (and trough) of x0 + A (1 - cos 2 pi f t); default
                                # optimise.x0 -- keep it off the end stop at 0

    [optimise.weights]          # cost = mean over scenarios of the weighted terms below
    itae = 1.0                  # ITAE / (step * T^2 / 2): 1 = never moves, 0 = perfect
    overshoot = 1.0             # overshoot / step
    effort = 0.0                # mean U^2 / bus^2
    tracking = 1.0              # sine MAE / amplitude

    [optimise.bounds]           # [low, high] per decision variable (SI units)
    omega_n = [3.0, 60.0]       # rad/s
    xi_min = [0.0, 1.5]
    xi_max = [0.0, 1.5]
    delta = [1e2, 1e8]          # 1/m^2
    epsilon = [1e-2, 1e4]       # m/s^3
    phi = [1e-3, 50.0]          # m/s^2
    omega0 = [10.0, 150.0]      # rad/s, ESO bandwidth (all error poles at -omega0)

    [optimise.limits]           # path constraints of the NLP (verified on the true loop)
    margin = 0.95               # fraction of each limit the smoothed NLP may use
    aggregate = "ks"            # "ks": one KS aggregate per quantity and run (conservative
                                # by <= ln(2K)/ks_rho of the limit); "samples": one
                                # constraint per sample, quantity and run
    ks_rho = 200.0
    pressure = 11e6             # Pa (default: the model's ratings.pressure)

    [optimise.stability]        # design conditions imposed as NLP constraints
    max_omega0_Ts = 0.5         # omega0 * Ts <= 0.5 (ESO slow against the sample rate)
    min_observer_ratio = 2.0    # omega0 >= 2 omega_n (estimates faster than the surface)
    max_reaching_Ts = 1.0       # (k_exp + epsilon/phi) Ts <= 1: inside the boundary layer
                                # sigma[k+1] = (1 - r) sigma[k] contracts without changing
                                # sign (r < 2 contracts, but r > 1 alternates sample to sample)
    min_damping = 0.1           # xi_min + xi_max >= 0.1 (surface Hurwitz at e = 0)
    terminal_band = 0.01        # |sigma| at the last sample of each step <= omega_n^2 *
                                # terminal_band * |S|: at rest (sigma = omega_n^2 e) that is an
                                # error within the +-1 % settling band; catches slow drifts of
                                # the estimates that the position does not show in the horizon
    loop_stability = false      # true: the sampled loop linearised at the end of the largest
                                # step must not grow: log ||A^4096||_F / (4096 Ts) <= 0 1/s, a
                                # smooth bound on its spectral radius (Problem._loop_rows). Off
                                # by default: its second derivatives made the NLP's C compile
                                # take 383 s (compact_eha, one step, loaded 2-core machine)
                                # against about 10 s without; the closed-loop check of the
                                # result (spectral radius < 1) rejects an unstable start anyway

    [optimise.smoothing]        # smooth stand-ins for |e| and max in the cost only
    abs_eps = 1e-3              # |e| ~ sqrt(e^2 + (abs_eps*step)^2) - abs_eps*step
                                # (default 1e-3 for the paper laws, 1e-4 for the cascade law)
    ks_rho = 1000.0             # max(0, y_1..y_K) ~ ln(1 + sum exp(rho y_k)) / rho (KS;
                                # above the max by <= ln(K+1)/rho of the step; default 1000
                                # for the paper laws, 1e5 for the cascade law)

    [optimise.robust]           # plant variations (relative +- ranges); --robust enables
    enabled = false
    mode = "worst"              # "worst" (minimise the worst case) | "mean"
    set = "axes"                # "axes": nominal + each parameter at +-range; "corners": 2^n
    starts = 2                  # robust starts: the nominal optimum + screened points
    bulk_modulus = 0.3
    mass = 0.3
    leakage = 0.5
    load = 0.2

Examples
--------
>>> cfg = config_from_dict({"steps": [0.01], "weights": {"overshoot": 5.0}})
>>> cfg.steps, cfg.weights.overshoot, cfg.weights.itae
((0.01,), 5.0, 1.0)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..choices import Controller, Law
from ..errors import ParameterError
from ..model.params import parameter_keys, read_toml_section
from ..validate import choice as _choice
from ..validate import integer as _integer
from ..validate import number as _number

__all__ = [
    "BASELINES",
    "CASCADE_VARIABLES",
    "CONTROLLERS",
    "DEFAULT_BOUNDS",
    "LAWS",
    "ROBUST_KEYS",
    "SCALE",
    "UNITS",
    "VARIABLES",
    "config_for",
    "config_from_dict",
    "Limits",
    "load_config",
    "OptimiseConfig",
    "Robust",
    "Sine",
    "SineScenario",
    "SMOOTHING_DEFAULTS",
    "Smoothing",
    "Stability",
    "Weights",
]

#: The controllers whose gains the optimiser knows (:data:`VARIABLES`).
CONTROLLERS = (Controller.DVSMC.value, Controller.SMC.value)
#: Decision variables of each controller (order of the NLP's x).
VARIABLES = {
    "dvsmc": ("omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi", "omega0"),
    "smc": ("omega_n", "xi", "epsilon", "phi", "omega0"),
}
#: Decision variables of the cascade law (eha_design.optimise.cascade): the surface and
#: reaching gains and the move penalty lambda (its Kalman filter is the outer stage).
CASCADE_VARIABLES = {
    "dvsmc": ("omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi", "move_weight"),
    "smc": ("omega_n", "xi", "epsilon", "phi", "move_weight"),
}
#: How each variable is scaled to [0, 1]: "log" (spans decades) or "lin".
SCALE = {"omega_n": "log", "xi_min": "lin", "xi_max": "lin", "xi": "lin", "delta": "log",
         "epsilon": "log", "phi": "log", "omega0": "log", "move_weight": "lin"}
UNITS = {"omega_n": "rad/s", "xi_min": "-", "xi_max": "-", "xi": "-", "delta": "1/m^2",
         "epsilon": "m/s^3", "phi": "m/s^2", "omega0": "rad/s", "move_weight": "-"}
DEFAULT_BOUNDS = {"omega_n": (3.0, 60.0), "xi_min": (0.0, 1.5), "xi_max": (0.0, 1.5),
                  "xi": (0.05, 2.0), "delta": (1e2, 1e8), "epsilon": (1e-2, 1e4),
                  "phi": (1e-3, 50.0), "omega0": (10.0, 150.0)}
#: Short names of the robust variations -> model parameter keys.
ROBUST_KEYS = {"bulk_modulus": "cylinder.bulk_modulus", "mass": "load.mass",
               "leakage": "cylinder.leakage", "load": "load.force"}
BASELINES = ("none", "differential-evolution", "nelder-mead")
LAWS = (Law.CASCADE.value, Law.CONTINUOUS.value, Law.SAMPLED.value)


def _steps(where: str, value: Any, what: str) -> tuple[float, ...]:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise ParameterError(f"{where} must be a list of {what}; received {value!r}")
    out = tuple(_number(f"{where}[]", s) for s in value)
    if any(s == 0 for s in out):
        raise ParameterError(f"{where} must be non-zero {what}; received {list(value)!r}")
    return out


def _unknown(where: str, data: Mapping, known) -> None:
    extra = sorted(set(data) - set(known))
    if extra:
        raise ParameterError(f"unknown key {where}.{extra[0]}; known: {', '.join(sorted(known))}")


@dataclass(frozen=True)
class Weights:
    """Cost weights (dimensionless; each term is normalised, see the module docstring)."""

    itae: float = 1.0
    overshoot: float = 1.0
    effort: float = 0.0
    tracking: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _number(f"optimise.weights.{f.name}",
                                                     getattr(self, f.name), nonneg=True))


@dataclass(frozen=True)
class SineScenario:
    """Sinusoidal tracking scenario: the reference :class:`eha_design.sim.references.Sine`
    ``(amplitude, frequency_hz)`` from rest at ``x0`` [m] (``x0 + A (1 - cos 2 pi f t)``; None:
    the configuration's x0), over ``duration`` [s]. A scenario, not a second signal class."""

    amplitude: float
    frequency_hz: float
    duration: float = 2.0
    x0: float | None = None

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency_hz", "duration"):
            object.__setattr__(self, name, _number(f"optimise.sine.{name}", getattr(self, name),
                                                   positive=True))
        if self.x0 is not None:
            object.__setattr__(self, "x0", _number("optimise.sine.x0", self.x0, nonneg=True))


#: 0.1.0 name of :class:`SineScenario`.
Sine = SineScenario


@dataclass(frozen=True)
class Stability:
    """Design conditions imposed as NLP constraints (see the module docstring)."""

    max_omega0_Ts: float = 0.5
    min_observer_ratio: float = 2.0
    max_reaching_Ts: float = 1.0
    min_damping: float = 0.1
    terminal_band: float = 0.01
    loop_stability: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.loop_stability, bool):
            raise ParameterError(f"optimise.stability.loop_stability must be true or false; "
                                 f"received {self.loop_stability!r}")
        for f in dataclasses.fields(self):
            if f.name == "loop_stability":
                continue
            object.__setattr__(self, f.name, _number(f"optimise.stability.{f.name}",
                                                     getattr(self, f.name), positive=True))
        if not self.max_reaching_Ts < 2:
            raise ParameterError("optimise.stability.max_reaching_Ts must be < 2 (the sampled "
                                 "boundary layer diverges at 2); received "
                                 f"{self.max_reaching_Ts!r}")


@dataclass(frozen=True)
class Limits:
    """Path constraints: ``|U| <= margin bus``, ``|i|, |i_ref| <= margin i_max``,
    ``|dp| <= margin pressure``; ``pressure`` [Pa] None: the model's rated pressure."""

    margin: float = 0.95
    pressure: float | None = None
    aggregate: str = "ks"
    ks_rho: float = 200.0

    def __post_init__(self) -> None:
        _choice("optimise.limits.aggregate", self.aggregate, ("samples", "ks"))
        object.__setattr__(self, "ks_rho", _number("optimise.limits.ks_rho", self.ks_rho,
                                                   positive=True))
        m = _number("optimise.limits.margin", self.margin, positive=True)
        if m > 1:
            raise ParameterError(f"optimise.limits.margin must be <= 1; received {self.margin!r}")
        object.__setattr__(self, "margin", m)
        if self.pressure is not None:
            object.__setattr__(self, "pressure", _number("optimise.limits.pressure",
                                                         self.pressure, positive=True))


@dataclass(frozen=True)
class Smoothing:
    """Smooth stand-ins for ``|e|`` and ``max`` in the cost (the closed loop is not smoothed);
    None: the law's default (:meth:`resolved`)."""

    abs_eps: float | None = None
    ks_rho: float | None = None

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) is not None:
                object.__setattr__(self, f.name, _number(f"optimise.smoothing.{f.name}",
                                                         getattr(self, f.name), positive=True))

    def resolved(self, law: str | None) -> tuple[float, float]:
        """``(abs_eps, ks_rho)``: the configured values, else the law's defaults
        (:data:`SMOOTHING_DEFAULTS`)."""
        eps, rho = SMOOTHING_DEFAULTS["cascade" if law in (None, "cascade") else "paper"]
        return (eps if self.abs_eps is None else self.abs_eps,
                rho if self.ks_rho is None else self.ks_rho)


#: Default ``(abs_eps, ks_rho)`` of the cost's smoothing per law. The cascade law's cost is
#: normalised over the re-check's three horizons (eha_design.optimise.cascade), about ten
#: times smaller than the paper laws', and its steps end settled just below the target: the
#: KS overshoot then adds about ln(settled samples) / ks_rho (at 1000: 0.0046 of the step on
#: aerospace_fcs_20kn, more than its whole true cost 0.0043), and rewards designs that stay
#: further below the target. 1e5 makes that 5e-5; |e| smoothed within 1e-4 of the step.
SMOOTHING_DEFAULTS = {"paper": (1e-3, 1000.0), "cascade": (1e-4, 1e5)}


@dataclass(frozen=True)
class Robust:
    """Plant variations: ``ranges`` maps model parameter keys to relative +- ranges."""

    enabled: bool = False
    mode: str = "worst"
    set: str = "axes"
    starts: int = 2
    ranges: Mapping[str, float] = field(default_factory=lambda: {
        "cylinder.bulk_modulus": 0.3, "load.mass": 0.3, "cylinder.leakage": 0.5,
        "load.force": 0.2})

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"optimise.robust.enabled must be true or false; received "
                                 f"{self.enabled!r}")
        _choice("optimise.robust.mode", self.mode, ("worst", "mean"))
        _choice("optimise.robust.set", self.set, ("axes", "corners"))
        object.__setattr__(self, "starts", _integer("optimise.robust.starts", self.starts, 1))
        keys = set(parameter_keys())
        clean = {}
        for key, r in dict(self.ranges).items():
            if key not in keys:
                raise ParameterError(f"optimise.robust: unknown parameter {key!r}; use "
                                     f"{', '.join(ROBUST_KEYS)} or a model key")
            v = _number(f"optimise.robust.{key}", r, nonneg=True)
            if not v < 1:
                raise ParameterError(f"optimise.robust.{key} must be a relative range < 1; "
                                     f"received {r!r}")
            clean[key] = v
        object.__setattr__(self, "ranges", clean)


@dataclass(frozen=True)
class OptimiseConfig:
    """What to optimise and how; see the module docstring for every key and unit."""

    controller: str = "dvsmc"
    horizon: float | None = None
    steps: tuple[float, ...] | None = None
    step_fractions: tuple[float, ...] = (0.05, 0.15, 0.5)
    x0: float = 0.0
    load: float | None = None
    sine: SineScenario | None = None
    n_sub: int | None = None
    law: str | None = None
    starts: int | None = None
    seed: int = 0
    max_iter: int | None = None
    tol: float = 1e-6
    fix: tuple[str, ...] = ()
    eso_placement: str = "design"
    baseline: str = "none"
    baseline_evaluations: int = 3000
    weights: Weights = field(default_factory=Weights)
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    limits: Limits = field(default_factory=Limits)
    stability: Stability = field(default_factory=Stability)
    smoothing: Smoothing = field(default_factory=Smoothing)
    robust: Robust = field(default_factory=Robust)

    def __post_init__(self) -> None:
        _choice("optimise.controller", self.controller, CONTROLLERS)
        if self.law is not None:
            _choice("optimise.law", self.law, LAWS)
        _choice("optimise.baseline", self.baseline, BASELINES)
        _choice("optimise.eso_placement", self.eso_placement, ("design", "base", "error"))
        if self.horizon is not None:
            object.__setattr__(self, "horizon", _number("optimise.horizon", self.horizon,
                                                        positive=True))
        object.__setattr__(self, "x0", _number("optimise.x0", self.x0, nonneg=True))
        if self.load is not None:
            object.__setattr__(self, "load", _number("optimise.load", self.load, nonneg=True))
        if self.steps is not None:
            object.__setattr__(self, "steps", _steps("optimise.steps", self.steps,
                                                     "step sizes [m]"))
        fr = _steps("optimise.step_fractions", self.step_fractions, "fractions of the stroke")
        if any(abs(f) > 1 for f in fr):
            raise ParameterError(f"optimise.step_fractions must lie in [-1, 1] (fractions of "
                                 f"the stroke); received {list(self.step_fractions)!r}")
        object.__setattr__(self, "step_fractions", fr)
        if not (fr if self.steps is None else self.steps) and self.sine is None:
            raise ParameterError("optimise needs at least one scenario: the steps are empty "
                                 "and there is no optimise.sine")
        if self.n_sub is not None:
            object.__setattr__(self, "n_sub", _integer("optimise.n_sub", self.n_sub, 1))
        for name, lo in (("starts", 1), ("max_iter", 1), ("baseline_evaluations", 1)):
            if name in ("starts", "max_iter") and getattr(self, name) is None:
                continue
            object.__setattr__(self, name, _integer(f"optimise.{name}", getattr(self, name), lo))
        object.__setattr__(self, "seed", _integer("optimise.seed", self.seed, 0))
        object.__setattr__(self, "tol", _number("optimise.tol", self.tol, positive=True))
        names = self.variables_for(self.law, fixed=False) if self.law is not None else tuple(
            dict.fromkeys(VARIABLES[self.controller] + CASCADE_VARIABLES[self.controller]))
        fix = tuple(self.fix)
        for n in fix:
            _choice("optimise.fix[]", n, names)
        for law in ((self.law,) if self.law is not None else ("cascade", "continuous")):
            if set(self.variables_for(law, fixed=False)) <= set(fix):
                raise ParameterError(f"optimise.fix holds every decision variable of the "
                                     f"{law} law; nothing to optimise")
        object.__setattr__(self, "fix", fix)
        bounds = {}
        for n, b in dict(self.bounds).items():
            _choice("optimise.bounds key", n, names)
            if isinstance(b, str | bytes) or not hasattr(b, "__len__") or len(b) != 2:
                raise ParameterError(f"optimise.bounds.{n} must be [low, high]; received {b!r}")
            lo, hi = (_number(f"optimise.bounds.{n}", v) for v in b)
            if not lo < hi:
                raise ParameterError(f"optimise.bounds.{n} must have low < high; received {b!r}")
            if SCALE[n] == "log" and not lo > 0:
                raise ParameterError(f"optimise.bounds.{n} low must be > 0 {UNITS[n]} (searched "
                                     f"on a log scale); received {b!r}")
            if n == "move_weight" and lo < 0:
                raise ParameterError(f"optimise.bounds.move_weight low must be >= 0 (a negative "
                                     f"move penalty rewards moves); received {b!r}")
            if n in ("xi_min", "xi_max", "xi") and lo < 0:
                raise ParameterError(f"optimise.bounds.{n} low must be >= 0 (negative damping "
                                     f"is not Hurwitz); received {b!r}")
            bounds[n] = (lo, hi)
        object.__setattr__(self, "bounds", bounds)

    def variables_for(self, law: str | None, fixed: bool = True) -> tuple[str, ...]:
        """The decision variables of ``law`` (None: "cascade", the default design's), minus
        ``fix`` unless ``fixed`` is False."""
        names = (CASCADE_VARIABLES if law in (None, "cascade") else VARIABLES)[self.controller]
        return tuple(n for n in names if not fixed or n not in self.fix)

    @property
    def variables(self) -> tuple[str, ...]:
        """The decision variables of the configured law (the controller's, minus ``fix``)."""
        return self.variables_for(self.law)

    def bound(self, name: str) -> tuple[float, float]:
        """``(low, high)`` of a paper-law decision variable [SI] (the cascade law's default
        bounds are relative to its start design: :func:`eha_design.optimise.cascade.
        cascade_bounds`)."""
        return self.bounds.get(name, DEFAULT_BOUNDS[name])

    def replace(self, **changes) -> OptimiseConfig:
        """A copy with fields replaced (validated again); ``weights``/``bounds`` may be partial
        dicts merged into the current ones, ``robust`` a dict of Robust fields."""
        if isinstance(changes.get("weights"), Mapping):
            changes["weights"] = Weights(**{**dataclasses.asdict(self.weights),
                                            **changes["weights"]})
        if isinstance(changes.get("bounds"), Mapping):
            changes["bounds"] = {**self.bounds, **changes["bounds"]}
        if isinstance(changes.get("robust"), Mapping):
            changes["robust"] = dataclasses.replace(self.robust, **changes["robust"])
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready), every bound filled in."""
        d = dataclasses.asdict(self)
        d["bounds"] = ({n: list(self.bound(n)) for n in VARIABLES[self.controller]}
                       if self.law in ("continuous", "sampled") else
                       {n: list(b) for n, b in self.bounds.items()})
        d["steps"] = None if self.steps is None else list(self.steps)
        d["step_fractions"] = list(self.step_fractions)
        d["fix"] = list(self.fix)
        return d


_SUB = {"weights": Weights, "sine": SineScenario, "limits": Limits, "stability": Stability,
        "smoothing": Smoothing}


def _block(name: str, cls, raw) -> Any:
    if not isinstance(raw, Mapping):
        raise ParameterError(f"optimise.{name} must be a table; received {raw!r}")
    _unknown(f"optimise.{name}", raw, [f.name for f in dataclasses.fields(cls)])
    try:
        return cls(**raw)
    except TypeError as exc:  # a required key missing
        raise ParameterError(f"optimise.{name}: {exc}") from None


def _robust(raw) -> Robust:
    if not isinstance(raw, Mapping):
        raise ParameterError(f"optimise.robust must be a table; received {raw!r}")
    raw = dict(raw)
    kw = {k: raw.pop(k) for k in ("enabled", "mode", "set", "starts") if k in raw}
    if raw:
        known = set(ROBUST_KEYS) | set(parameter_keys())
        _unknown("optimise.robust", raw, known | {"enabled", "mode", "set", "starts"})
        kw["ranges"] = {ROBUST_KEYS.get(k, k): v for k, v in raw.items()}
    return Robust(**kw)


def config_from_dict(data: Mapping[str, Any]) -> OptimiseConfig:
    """An :class:`OptimiseConfig` from the contents of an ``[optimise]`` section.

    Raises
    ------
    ParameterError
        On an unknown key (named with its table), a wrong type or an out-of-range value.
    """
    if not isinstance(data, Mapping):
        raise ParameterError(f"[optimise] must be a table; received {data!r}")
    data = dict(data)
    top = [f.name for f in dataclasses.fields(OptimiseConfig)]
    _unknown("optimise", data, top)
    kw: dict[str, Any] = {}
    for name, cls in _SUB.items():
        if name in data:
            kw[name] = _block(name, cls, data.pop(name))
    if "robust" in data:
        kw["robust"] = _robust(data.pop("robust"))
    if "bounds" in data:
        b = data.pop("bounds")
        if not isinstance(b, Mapping):
            raise ParameterError(f"optimise.bounds must be a table; received {b!r}")
        kw["bounds"] = dict(b)
    for key in ("steps", "step_fractions", "fix"):
        if key in data:
            v = data.pop(key)
            if not isinstance(v, list):
                raise ParameterError(f"optimise.{key} must be a list; received {v!r}")
            kw[key] = tuple(v)
    kw.update(data)
    return OptimiseConfig(**kw)


def load_config(path: str | Path) -> OptimiseConfig:
    """Read the ``[optimise]`` section of a TOML file (a model file or a separate one).

    Raises
    ------
    ParameterError
        If the file is missing, is not valid TOML or has no ``[optimise]`` section, or as
        :func:`config_from_dict` (the message starts with the file name).
    """
    path, section = read_toml_section(path, "optimise", "optimise config file")
    try:
        return config_from_dict(section)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None


def config_for(model, path: str | Path | None = None) -> OptimiseConfig:
    """The configuration for ``model``: ``path``'s ``[optimise]`` section, else the model
    file's, else the defaults."""
    if path is not None:
        return load_config(path)
    if "optimise" in model.extra:
        where = str(model.path) if model.path else model.name
        try:
            return config_from_dict(model.extra["optimise"])
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
    return OptimiseConfig()

"""What a sweep runs: parameter distributions, a design grid, scenarios and specs.

Forms (the command line and a ``[sweep]`` TOML section use the same strings):

- distribution of a model parameter ``"section.key"`` (SI units of that parameter):
  ``uniform:LOW:HIGH``, ``normal:MEAN:STD``, ``lognormal:MEDIAN:SIGMA`` (``SIGMA`` of the
  natural log), ``pct:P`` (uniform within ±P % of the nominal value), ``normal-pct:P``
  (normal, standard deviation P % of the nominal value);
- design grid axis ``"block.field"`` of :class:`~eha_design.design.Design` (e.g.
  ``dvsmc.xi_max``): ``v1,v2,...``, ``lin:START:STOP:N`` or ``log:START:STOP:N``;
- scenario, relative to the stroke ``S`` and the run's duration ``T``: ``step:F[:F0]`` (from
  rest at ``F0 S``, default 0, to ``F S``), ``sine:A:FREQ_HZ[:F0]`` (amplitude ``A S`` from
  rest at ``F0 S``), ``load-step:DF[:F0[:T_FRAC]]`` (holding ``F0 S``, default mid-stroke,
  the load steps by ``DF`` times the force at rated pressure at ``T_FRAC T``, default 0.1);
- spec ``METRIC<=VALUE`` or ``METRIC>=VALUE`` (SI units in the metric's name, see
  :data:`METRICS`), optionally ``METRIC@SCENARIO<=VALUE`` to apply it to
  one scenario only (otherwise it applies to every scenario that has the metric).

Per-run randomness: the values of sample ``j`` come from
``numpy.random.default_rng(numpy.random.SeedSequence(seed, spawn_key=(j,)))``, drawn in the
order the parameters are listed, so a run's values depend on the seed and its own index
only, never on how the runs are split into chunks or workers.

Examples
--------
>>> parse_distribution("load.mass", "uniform:200:300").kind
'uniform'
>>> parse_grid_axis("dvsmc.xi_max", "0.5,0.7,0.9").values
(0.5, 0.7, 0.9)
>>> parse_spec("overshoot_pct<=1")
Spec(metric='overshoot_pct', op='<=', value=1.0, scenario=None)
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..controller.design import Design
from ..errors import ParameterError
from ..model.params import parameter_keys, read_toml_section
from ..sanitize import shorten
from ..tuning.resolve import design_for

__all__ = ["DISTRIBUTIONS", "SCENARIO_KINDS", "Distribution", "GridAxis", "Scenario", "Spec",
           "SweepSpec", "apply_grid_point", "load_sweep", "parse_distribution",
           "parse_grid_axis", "parse_scenario", "parse_spec", "sample_index_rng",
           "sample_models", "sample_values"]

#: Per-run metrics, SI units in the names (step metrics only for step scenarios,
#: recovery_time_s only for load steps; diverged / outside_stroke are 0 or 1).
METRICS = ("overshoot_m", "overshoot_pct", "settling_time_s", "settling_time_first_entry_s",
           "rise_time_s", "steady_state_error_m", "max_error_m", "iae_m_s", "rmse_m",
           "final_error_m", "recovery_time_s", "max_current_A", "max_voltage_V",
           "max_pressure_Pa", "diverged", "outside_stroke")
DISTRIBUTIONS = ("uniform", "normal", "lognormal", "pct", "normal-pct")
SCENARIO_KINDS = ("step", "sine", "load-step")


def _number(what: str, text: Any) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ParameterError(f"{what} must be a number; received {text!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{what} must be finite; received {text!r}")
    return v


def _fields(what: str, text: Any, n_min: int, n_max: int) -> list[str]:
    if not isinstance(text, str):
        raise ParameterError(f"{what} must be a string like 'kind:a:b'; received {text!r}")
    parts = text.strip().split(":")
    if not n_min <= len(parts) <= n_max:
        raise ParameterError(f"{what} needs {n_min - 1} to {n_max - 1} numbers after the "
                             f"kind; received {text!r}")
    return parts


# --------------------------------------------------------------------------- distributions


@dataclass(frozen=True)
class Distribution:
    """The distribution of one model parameter (see the module docstring for the kinds)."""

    key: str
    kind: str
    a: float
    b: float = 0.0

    def __post_init__(self) -> None:
        if self.key not in parameter_keys():
            raise ParameterError(f"unknown model parameter {self.key!r} in a sweep; known: "
                                 f"{', '.join(parameter_keys())}")
        if self.kind not in DISTRIBUTIONS:
            raise ParameterError(f"{self.key}: distribution must be one of {DISTRIBUTIONS}; "
                                 f"received {self.kind!r}")
        if self.kind == "uniform" and not self.a < self.b:
            raise ParameterError(f"{self.key}: uniform needs LOW < HIGH; received "
                                 f"{self.a!r}, {self.b!r}")
        if self.kind in ("normal", "lognormal") and not self.b > 0:
            raise ParameterError(f"{self.key}: {self.kind} needs a spread > 0; received "
                                 f"{self.b!r}")
        if self.kind == "lognormal" and not self.a > 0:
            raise ParameterError(f"{self.key}: lognormal needs MEDIAN > 0; received {self.a!r}")
        if self.kind in ("pct", "normal-pct") and not self.a > 0:
            raise ParameterError(f"{self.key}: {self.kind} needs P > 0 [%]; received {self.a!r}")

    def draw(self, rng: np.random.Generator, nominal: float) -> float:
        """One value [SI unit of the parameter]; ``nominal`` is the model's value."""
        if self.kind == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.kind == "normal":
            return float(rng.normal(self.a, self.b))
        if self.kind == "lognormal":
            return float(self.a * math.exp(rng.normal(0.0, self.b)))
        if self.kind == "pct":
            return float(nominal * (1.0 + rng.uniform(-self.a, self.a) / 100.0))
        return float(nominal * (1.0 + rng.normal(0.0, self.a / 100.0)))

    def __str__(self) -> str:
        return f"{self.kind}:{self.a:g}" + ("" if self.kind in ("pct", "normal-pct")
                                            else f":{self.b:g}")


def parse_distribution(key: str, text: Any) -> Distribution:
    """``Distribution`` from ``"uniform:200:300"`` etc., or a TOML table
    ``{dist = "uniform", low = 200, high = 300}`` (keys ``low/high``, ``mean/std``,
    ``median/sigma``, ``pct``)."""
    if isinstance(text, dict):
        kind = text.get("dist")
        names = {"uniform": ("low", "high"), "normal": ("mean", "std"),
                 "lognormal": ("median", "sigma"), "pct": ("pct",), "normal-pct": ("pct",)}
        if kind not in names:
            raise ParameterError(f"{key}: 'dist' must be one of {DISTRIBUTIONS}; received "
                                 f"{kind!r}")
        extra = set(text) - {"dist", *names[kind]}
        if extra or any(n not in text for n in names[kind]):
            raise ParameterError(f"{key}: a {kind} distribution takes exactly "
                                 f"{', '.join(names[kind])}; received {sorted(text)}")
        vals = [_number(f"{key}.{n}", text[n]) for n in names[kind]]
        return Distribution(key, kind, *vals)
    parts = _fields(f"distribution of {key}", text, 2, 3)
    kind = parts[0]
    n = 1 if kind in ("pct", "normal-pct") else 2
    if len(parts) != n + 1:
        raise ParameterError(f"{key}: distribution {kind!r} takes {n} number(s); received "
                             f"{text!r}")
    return Distribution(key, kind, *[_number(f"{key} ({kind})", p) for p in parts[1:]])


def sample_index_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of sample ``index``: ``SeedSequence(seed, spawn_key=(index,))``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def sample_values(model, distributions, seed: int, indices) -> dict[str, np.ndarray]:
    """The sampled values ``{key: array over indices}`` of the samples ``indices``."""
    idx = np.asarray(indices, dtype=np.int64).ravel()
    dists = list(distributions)
    nominal = [model.value(d.key) for d in dists]
    out = np.empty((len(dists), idx.size))
    for col, j in enumerate(idx):
        rng = sample_index_rng(seed, int(j))
        for row, (d, nom) in enumerate(zip(dists, nominal, strict=True)):
            out[row, col] = d.draw(rng, nom)
    return {d.key: out[row] for row, d in enumerate(dists)}


def sample_models(model, distributions, n: int, seed: int = 0, *, start: int = 0) -> list:
    """``n`` plant variations of ``model`` (samples ``start .. start + n - 1``), e.g. for a
    robust optimisation over the same sampling as a sweep.

    Raises
    ------
    ParameterError
        If a drawn value is not a valid parameter value (e.g. a normal distribution gave a
        negative mass), naming the sample, the parameter and the value: use a log-normal
        distribution for quantities that must stay positive.
    """
    vals = sample_values(model, distributions, seed, range(start, start + int(n)))
    return [vary_model(model, {k: v[i] for k, v in vals.items()}, start + i)
            for i in range(int(n))]


def vary_model(model, values: dict[str, float], index: int):
    """``model.with_values(values)``, naming the sample ``index`` if a value is invalid."""
    try:
        return model.with_values(values)
    except ParameterError as exc:
        raise ParameterError(f"sample {index} of the sweep: {exc} (drawn values "
                             f"{ {k: float(v) for k, v in values.items()} })") from None


# --------------------------------------------------------------------------- design grid


@dataclass(frozen=True)
class GridAxis:
    """One axis of a design grid: the values of ``block.field`` of the design."""

    key: str
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        block, _, name = self.key.partition(".")
        blocks = {f.name for f in dataclasses.fields(Design)}
        if block not in blocks:
            raise ParameterError(f"grid key {self.key!r} must be 'block.field' of the design "
                                 f"(blocks: {', '.join(sorted(blocks))})")
        if not self.values:
            raise ParameterError(f"grid axis {self.key}: needs at least one value")


def parse_grid_axis(key: str, text: Any) -> GridAxis:
    """``GridAxis`` from ``"0.5,0.7"``, ``"lin:0.5:0.9:5"``, ``"log:1e4:1e6:5"`` or a list."""
    if isinstance(text, list | tuple):
        return GridAxis(key, tuple(_number(f"grid {key}", v) for v in text))
    if not isinstance(text, str):
        raise ParameterError(f"grid {key}: values must be a list or a string like "
                             f"'0.5,0.7' or 'log:1e4:1e6:5'; received {text!r}")
    if text.startswith(("lin:", "log:")):
        kind, a, b, n = _fields(f"grid {key}", text, 4, 4)
        a, b = _number(f"grid {key} start", a), _number(f"grid {key} stop", b)
        try:
            count = int(n)
        except ValueError:
            count = 0
        if count < 1:
            raise ParameterError(f"grid {key}: N must be an integer >= 1; received {n!r}")
        if kind == "log":
            if not (a > 0 and b > 0):
                raise ParameterError(f"grid {key}: log spacing needs START, STOP > 0; "
                                     f"received {a!r}, {b!r}")
            vals = np.geomspace(a, b, count)
        else:
            vals = np.linspace(a, b, count)
        return GridAxis(key, tuple(float(v) for v in vals))
    return GridAxis(key, tuple(_number(f"grid {key}", v) for v in text.split(",")))


def apply_grid_point(design, point: dict[str, float]):
    """The design with ``{"block.field": value}`` replaced (validated by the design block)."""
    changes: dict[str, dict[str, float]] = {}
    for key, value in point.items():
        block, _, name = key.partition(".")
        if not hasattr(design, block) or not dataclasses.is_dataclass(getattr(design, block)):
            if not name and hasattr(design, block):
                changes.setdefault("", {})[block] = value
                continue
            raise ParameterError(f"grid key {key!r}: the design has no block {block!r}")
        if name not in {f.name for f in dataclasses.fields(getattr(design, block))}:
            raise ParameterError(f"grid key {key!r}: design.{block} has no field {name!r}")
        changes.setdefault(block, {})[name] = value
    top = changes.pop("", {})
    blocks = {b: dataclasses.replace(getattr(design, b), **c) for b, c in changes.items()}
    return design.replace(**blocks, **top)


# --------------------------------------------------------------------------- scenarios


@dataclass(frozen=True)
class Scenario:
    """One scenario, relative to the stroke (see the module docstring)."""

    kind: str
    amplitude: float
    start: float = 0.0
    frequency_hz: float = 0.0
    load_time_fraction: float = 0.1
    text: str = ""

    @property
    def name(self) -> str:
        """The scenario's label in column names (its command-line form)."""
        return self.text or f"{self.kind}:{self.amplitude:g}"


def parse_scenario(text: Any) -> Scenario:
    """``Scenario`` from ``"step:0.1"``, ``"sine:0.1:0.5"``, ``"load-step:0.2"``..."""
    parts = _fields("scenario", text, 2, 4)
    kind = parts[0]
    if kind not in SCENARIO_KINDS:
        raise ParameterError(f"scenario kind must be one of {SCENARIO_KINDS}; received "
                             f"{text!r}")
    nums = [_number(f"scenario {text!r}", p) for p in parts[1:]]
    if kind == "step":
        if len(nums) > 2:
            raise ParameterError(f"scenario step takes F[:F0]; received {text!r}")
        f, f0 = nums[0], (nums[1] if len(nums) > 1 else 0.0)
        if not (0 <= f <= 1 and 0 <= f0 <= 1 and f != f0):
            raise ParameterError(f"scenario {text!r}: F and F0 must be distinct fractions of "
                                 "the stroke in [0, 1]")
        return Scenario("step", f - f0, f0, text=text)
    if kind == "sine":
        if len(nums) < 2:
            raise ParameterError(f"scenario sine takes A:FREQ_HZ[:F0]; received {text!r}")
        a, fr, f0 = nums[0], nums[1], (nums[2] if len(nums) > 2 else 0.0)
        if not (a > 0 and fr > 0 and 0 <= f0 and f0 + 2 * a <= 1):
            raise ParameterError(f"scenario {text!r}: needs A > 0, FREQ_HZ > 0 and the sine "
                                 "[F0, F0 + 2A] within the stroke [0, 1]")
        return Scenario("sine", a, f0, fr, text=text)
    if len(nums) > 3:
        raise ParameterError(f"scenario load-step takes DF[:F0[:T_FRAC]]; received {text!r}")
    df = nums[0]
    f0 = nums[1] if len(nums) > 1 else 0.5
    tf = nums[2] if len(nums) > 2 else 0.1
    if not (df != 0 and 0 <= f0 <= 1 and 0 < tf < 1):
        raise ParameterError(f"scenario {text!r}: needs DF != 0, F0 in [0, 1], T_FRAC in "
                             "(0, 1)")
    return Scenario("load-step", df, f0, load_time_fraction=tf, text=text)


# --------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class Spec:
    """A requirement ``metric op value`` (``op`` ``<=`` or ``>=``), on one scenario or all."""

    metric: str
    op: str
    value: float
    scenario: str | None = None

    def passes(self, values: np.ndarray) -> np.ndarray:
        """Element-wise pass (a NaN value fails)."""
        with np.errstate(invalid="ignore"):
            return values <= self.value if self.op == "<=" else values >= self.value

    def __str__(self) -> str:
        at = f"@{self.scenario}" if self.scenario else ""
        return f"{self.metric}{at}{self.op}{self.value:g}"


def parse_spec(text: Any) -> Spec:
    """``Spec`` from ``"overshoot_pct<=1"`` or ``"settling_time_s@step:0.1<=0.5"``."""
    if not isinstance(text, str):
        raise ParameterError(f"spec must be a string like 'overshoot_pct<=1'; received "
                             f"{text!r}")
    for op in ("<=", ">="):
        if op in text:
            left, right = text.split(op, 1)
            metric, _, scen = left.strip().partition("@")
            if metric not in METRICS:
                raise ParameterError(f"spec {text!r}: unknown metric {metric!r}; known: "
                                     f"{', '.join(METRICS)}")
            return Spec(metric, op, _number(f"spec {text!r} bound", right),
                        scen.strip() or None)
    raise ParameterError(f"spec must be METRIC<=VALUE or METRIC>=VALUE; received {text!r}")


# --------------------------------------------------------------------------- the sweep


@dataclass(frozen=True)
class SweepSpec:
    """Everything a sweep runs (SI units).

    ``runs`` Monte Carlo samples of the plant (``parameters``; with none, ``runs`` is 1: the
    nominal plant) at every point of the design ``grid`` (none: the design itself), each on
    every scenario. The controller is tuned for ``model`` (the nominal plant): its model of the
    plant stays the nominal one while the plant varies, as on a production line.
    """

    model: Any
    design: Any
    controller: str = "dvsmc"
    parameters: tuple[Distribution, ...] = ()
    grid: tuple[GridAxis, ...] = ()
    scenarios: tuple[Scenario, ...] = ()
    specs: tuple[Spec, ...] = ()
    runs: int = 1
    seed: int = 0
    duration: float | None = None
    noise_std: float = 0.0
    #: SMC / DV-SMC law (None: the design's own, e.g. "cascade" for a default design).
    law: str | None = None
    options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.design is None:
            object.__setattr__(self, "design", design_for(self.model))
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise ParameterError(f"runs must be an integer >= 1; received {self.runs!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0; received {self.seed!r}")
        if self.controller not in ("pid", "smc", "dvsmc"):
            raise ParameterError(f"sweep controller must be pid, smc or dvsmc; received "
                                 f"{self.controller!r}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ParameterError(f"noise_std must be >= 0 m; received {self.noise_std!r}")
        keys = [d.key for d in self.parameters]
        if len(set(keys)) != len(keys):
            raise ParameterError(f"a parameter is listed twice in the sweep: {keys}")
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ParameterError(f"a scenario is listed twice in the sweep: {names}")
        for s in self.specs:
            if s.scenario is not None and s.scenario not in names:
                raise ParameterError(f"spec {s}: no scenario {s.scenario!r} in the sweep "
                                     f"({names})")
        if not self.scenarios:
            object.__setattr__(self, "scenarios", (parse_scenario("step:0.1"),))
        if not self.parameters and self.noise_std == 0 and self.runs != 1:
            raise ParameterError(f"runs = {self.runs} without any parameter distribution or "
                                 "sensor noise: every run would be the same")

    @property
    def grid_points(self) -> list[dict[str, float]]:
        """The design points ``[{"block.field": value}]`` (one empty point without a grid)."""
        axes = [a.values for a in self.grid]
        return [dict(zip([a.key for a in self.grid], combo, strict=True))
                for combo in itertools.product(*axes)] if axes else [{}]

    @property
    def total_runs(self) -> int:
        """Simulated runs per scenario: design points × samples."""
        return len(self.grid_points) * self.runs


def load_sweep(path: str | Path, model=None, design=None) -> dict[str, Any]:
    """The ``[sweep]`` section of a TOML file as keyword arguments of :class:`SweepSpec`.

    Keys: ``controller``, ``runs``, ``seed``, ``duration`` [s], ``noise_std`` [m], ``law``,
    ``scenarios`` (list of scenario strings), ``specs`` (list of spec strings),
    ``[sweep.parameters]`` (``"section.key" = "uniform:LOW:HIGH"`` or a table) and
    ``[sweep.grid]`` (``"block.field" = [values]`` or ``"log:START:STOP:N"``).
    """
    path, data = read_toml_section(path, "sweep", "sweep file")
    known = {"controller", "runs", "seed", "duration", "noise_std", "law", "scenarios",
             "specs", "parameters", "grid"}
    unknown = set(data) - known
    if unknown:
        raise ParameterError(f"{path}: unknown key {sorted(unknown)[0]!r} in [sweep]; known: "
                             f"{', '.join(sorted(known))}")
    out: dict[str, Any] = {k: data[k] for k in ("controller", "runs", "seed", "duration",
                                                 "noise_std", "law") if k in data}
    for key, kind in (("parameters", Mapping), ("grid", Mapping), ("scenarios", list),
                      ("specs", list)):
        if key in data and not isinstance(data[key], kind):
            form = (f"a table ([sweep.{key}])" if kind is Mapping else
                    f"a list of strings ({key} = [\"...\", ...])")
            raise ParameterError(f"{path}: sweep.{key} must be {form}; received "
                                 f"{type(data[key]).__name__} {shorten(repr(data[key]), 60)}")
    out["parameters"] = tuple(parse_distribution(k, v)
                              for k, v in dict(data.get("parameters", {})).items())
    out["grid"] = tuple(parse_grid_axis(k, v) for k, v in dict(data.get("grid", {})).items())
    out["scenarios"] = tuple(parse_scenario(s) for s in data.get("scenarios", []))
    out["specs"] = tuple(parse_spec(s) for s in data.get("specs", []))
    return out

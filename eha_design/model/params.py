"""Physical parameters of an EHA: frozen dataclasses validated at construction, read from TOML.

A model file (``models/*.toml``) has the sections ``[meta]``, ``[motor]``, ``[pump]``,
``[cylinder]``, ``[load]`` and ``[ratings]``, values in SI units. Each section may carry a
``sources`` sub-table naming where every value comes from. Further top-level sections (such as
``[design]``) are kept verbatim in :attr:`Model.extra` for later stages. Unknown keys inside the
known sections are an error, as are missing keys, wrong types, non-finite values and values out
of their physical range; every message names the file, the key, the requirement and the value.

Examples
--------
>>> from eha_design.params import load_model
>>> model = load_model("wang2021")
>>> model.cylinder.area
0.001134
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import ParameterError

#: Folder of the model files shipped with the package (package data; ``models/`` at the root of
#: the source tree links here).
MODELS_DIR = Path(__file__).resolve().parent / "files"

#: Name of the default model (``models/wang2021.toml``).
DEFAULT_MODEL = "wang2021"


def _field(unit: str, doc: str, *, positive: bool = True, default: float | None = None):
    """A dataclass field carrying its unit, description and sign requirement."""
    meta = {"unit": unit, "doc": doc, "positive": positive}
    if default is None:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


class _Section:
    """Validation shared by the parameter sections: finite floats, > 0 or >= 0 as declared."""

    _section: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            where = f"{self._section}.{f.name}"
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(
                    f"{where} must be a number [{f.metadata['unit']}]; received {value!r}"
                )
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(f"{where} must be finite; received {value!r}")
            if f.metadata["positive"] and not value > 0:
                raise ParameterError(
                    f"{where} must be > 0 {f.metadata['unit']}; received {value!r}"
                )
            if not f.metadata["positive"] and value < 0:
                raise ParameterError(
                    f"{where} must be >= 0 {f.metadata['unit']}; received {value!r}"
                )
            object.__setattr__(self, f.name, value)

    def to_dict(self) -> dict[str, float]:
        """The section's values as a plain dict (SI units)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Motor(_Section):
    """Brushless DC motor and its drive (SPEC §1, states omega and i)."""

    _section = "motor"
    resistance: float = _field("ohm", "phase resistance R")
    inductance: float = _field("H", "phase inductance L")
    torque_constant: float = _field("N*m/A", "torque constant Kt")
    back_emf_constant: float = _field("V*s/rad", "back-EMF constant Ke")
    inertia: float = _field("kg*m^2", "motor + pump inertia Ja")
    viscous_friction: float = _field("N*m*s/rad", "motor viscous friction Bm", positive=False)
    bus_voltage: float = _field("V", "DC bus voltage, the limit of |U|")
    current_limit: float = _field("A", "drive current limit, the limit of |i_ref|")
    friction_torque: float = _field("N*m", "constant friction torque Tf", positive=False,
                                    default=0.0)


@dataclass(frozen=True)
class Pump(_Section):
    """Fixed-displacement bidirectional pump."""

    _section = "pump"
    displacement: float = _field("m^3/rad", "pump displacement Dp")


@dataclass(frozen=True)
class Cylinder(_Section):
    """Double-rod cylinder and its fluid."""

    _section = "cylinder"
    area: float = _field("m^2", "piston effective area A")
    stroke: float = _field("m", "effective stroke; end stops at 0 and stroke")
    volume: float = _field("m^3", "chamber volume V0 of Eq. 6")
    leakage: float = _field("m^3/(s*Pa)", "total leakage coefficient Lc (pump + cylinder)",
                            positive=False)
    viscous_friction: float = _field("N*s/m", "cylinder viscous friction Bc", positive=False)
    bulk_modulus: float = _field("Pa", "effective bulk modulus beta_e")


@dataclass(frozen=True)
class Load(_Section):
    """Moving mass and the external load."""

    _section = "load"
    mass: float = _field("kg", "mass of cylinder and load M")
    stiffness: float = _field("N/m", "elastic load coefficient Ks", positive=False)
    force: float = _field("N", "external load force FL (positive opposes extension)",
                          positive=False)
    static_friction: float = _field("N", "static friction force Ff", positive=False)


@dataclass(frozen=True)
class Ratings(_Section):
    """Rated values of the actuator (Table 2), used by the plausibility checks."""

    _section = "ratings"
    pressure: float = _field("Pa", "rated pressure")
    speed: float = _field("m/s", "rated piston speed")
    force: float = _field("N", "rated force")
    bandwidth_hz: float = _field("Hz", "rated bandwidth")


_SECTIONS: dict[str, type[_Section]] = {
    "motor": Motor,
    "pump": Pump,
    "cylinder": Cylinder,
    "load": Load,
    "ratings": Ratings,
}


@dataclass(frozen=True)
class Model:
    """A complete EHA parameter set.

    Attributes
    ----------
    name : str
        Short name (``[meta] name``).
    source : str
        Where the values come from (``[meta] source``).
    motor, pump, cylinder, load, ratings
        The validated sections.
    sources : dict
        ``"section.key" -> text`` naming the source of each value, where the file gives one.
    extra : dict
        Further top-level sections of the file (e.g. ``design``), unparsed.
    path : Path or None
        The file the model was read from.
    """

    name: str
    source: str
    motor: Motor
    pump: Pump
    cylinder: Cylinder
    load: Load
    ratings: Ratings
    sources: Mapping[str, str] = field(default_factory=dict)
    extra: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = None

    def value(self, key: str) -> float:
        """The value of ``"section.key"``, e.g. ``model.value("cylinder.area")``."""
        section, _, name = key.partition(".")
        if section not in _SECTIONS or name not in _SECTIONS[section].__dataclass_fields__:
            raise ParameterError(f"unknown parameter {key!r}; known: {', '.join(parameter_keys())}")
        return getattr(getattr(self, section), name)

    def with_values(self, changes: Mapping[str, float], name: str | None = None) -> Model:
        """A copy with some values replaced, e.g. ``{"load.mass": 300.0}`` (validated again)."""
        sections = {s: getattr(self, s).to_dict() for s in _SECTIONS}
        for key, val in changes.items():
            self.value(key)  # raises on an unknown key
            section, _, attr = key.partition(".")
            sections[section][attr] = val
        built = {s: _SECTIONS[s](**sections[s]) for s in _SECTIONS}
        return dataclasses.replace(self, name=name or self.name, **built)

    def to_dict(self) -> dict[str, dict[str, float]]:
        """All physical values as ``{section: {key: value}}`` (SI units)."""
        return {s: getattr(self, s).to_dict() for s in _SECTIONS}


def parameter_keys() -> list[str]:
    """Every ``"section.key"`` a model has, in a fixed order."""
    return [f"{s}.{f.name}" for s, cls in _SECTIONS.items() for f in fields(cls)]


def parameter_unit(key: str) -> str:
    """The SI unit of ``"section.key"``."""
    section, _, name = key.partition(".")
    return _SECTIONS[section].__dataclass_fields__[name].metadata["unit"]


def read_toml_section(path: str | Path, section: str, what: str,
                      error: type[Exception] = ParameterError) -> tuple[Path, Any]:
    """``(path, data[section])`` of a TOML file; ``error`` names a missing file, malformed TOML
    or a missing section (``what`` names the file's role, e.g. "design file")."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {str(path)!r} not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: malformed TOML: {exc}") from None
    if section not in data:
        raise error(f"{path}: no [{section}] section")
    return path, data[section]


def resolve_model_path(model: str | Path) -> Path:
    """A model given as a path, or as the name of a shipped file in ``models/``."""
    path = Path(model)
    if path.suffix != ".toml" and not path.exists():
        path = MODELS_DIR / f"{model}.toml"
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in MODELS_DIR.glob("*.toml")))
        raise ParameterError(f"model file {str(model)!r} not found (shipped models: {shipped})")
    return path


def load_model(model: str | Path = DEFAULT_MODEL) -> Model:
    """Read and validate a model file.

    Parameters
    ----------
    model : str or Path
        A path to a ``.toml`` file, or the name of a shipped model (``"wang2021"``).

    Returns
    -------
    Model

    Raises
    ------
    ParameterError
        If the file is missing or malformed, or a value is missing, unknown, of the wrong type,
        non-finite or out of range. The message names the file and the key.
    """
    path = resolve_model_path(model)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: malformed TOML: {exc}") from None
    try:
        return model_from_dict(data, path=path)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None


def model_from_dict(data: Mapping[str, Any], path: Path | None = None) -> Model:
    """Build a :class:`Model` from the parsed contents of a model file."""
    meta = data.get("meta", {})
    if not isinstance(meta, Mapping) or not isinstance(meta.get("name"), str):
        raise ParameterError("meta.name is missing; it must be a string")
    sources: dict[str, str] = {}
    built = {}
    for section, cls in _SECTIONS.items():
        raw = data.get(section)
        if not isinstance(raw, Mapping):
            raise ParameterError(f"section [{section}] is missing")
        raw = dict(raw)
        section_sources = raw.pop("sources", {})
        known = {f.name for f in fields(cls)}
        required = {f.name for f in fields(cls) if f.default is dataclasses.MISSING}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ParameterError(
                f"unknown key {section}.{unknown[0]}; known keys of [{section}]: "
                f"{', '.join(sorted(known))}"
            )
        missing = sorted(required - set(raw))
        if missing:
            unit = cls.__dataclass_fields__[missing[0]].metadata["unit"]
            raise ParameterError(f"missing key {section}.{missing[0]} [{unit}]")
        for key, text in dict(section_sources).items():
            sources[f"{section}.{key}"] = str(text)
        built[section] = cls(**raw)
    extra = {k: v for k, v in data.items() if k not in _SECTIONS and k != "meta"}
    return Model(
        name=meta["name"],
        source=str(meta.get("source", "")),
        sources=sources,
        extra=extra,
        path=path,
        **built,
    )

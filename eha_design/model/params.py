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
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import ParameterError
from ..sanitize import one_line, shorten
from ..validate import CheckedFields

__all__ = [
    "DEFAULT_MODEL",
    "MAGNITUDE_RANGE",
    "MAX_NAME_CHARS",
    "MAX_SOURCE_CHARS",
    "MODELS_DIR",
    "Cylinder",
    "Load",
    "load_model",
    "Model",
    "ModelArrays",
    "model_from_dict",
    "Motor",
    "parameter_keys",
    "parameter_unit",
    "Pump",
    "Ratings",
    "read_toml",
    "read_toml_section",
    "resolve_model_path",
]

#: Folder of the model files shipped with the package (package data; ``models/`` at the root of
#: the source tree links here).
MODELS_DIR = Path(__file__).resolve().parent / "files"

#: Name of the default model (``models/wang2021.toml``).
DEFAULT_MODEL = "wang2021"

#: Magnitudes a value may have in SI units (0 allowed where the parameter allows it). No
#: physical EHA value comes near; beyond, the derivations' products of up to ~8 values leave
#: double precision (1e18^8 = 1e144 is still finite, 1e300^2 is not).
MAGNITUDE_RANGE = (1e-18, 1e18)
#: Top-level keys of ``[design]`` that are values, not blocks (see eha_design.design).
_DESIGN_SCALARS = ("sample_time", "feedback_filter_hz", "source", "controller_time_scale",
                   "computation_delay")
#: Longest ``[meta] name`` [characters]: a short label for reports, plots and file headers.
MAX_NAME_CHARS = 200
#: Longest ``[meta] source`` or ``sources`` text [characters].
MAX_SOURCE_CHARS = 10_000


def _field(unit: str, doc: str, *, positive: bool = True, default: float | None = None,
           hint: str = ""):
    """A dataclass field carrying its unit, description and sign requirement (``hint``: added
    to the message of a value refused, :class:`eha_design.validate.CheckedFields`)."""
    meta = {"unit": unit, "doc": doc, "positive": positive, "hint": hint}
    if default is None:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


class _Section(CheckedFields):
    """A parameter section: every field a finite float, 0 or within :data:`MAGNITUDE_RANGE`,
    > 0 or >= 0 as declared."""

    _section: str = ""
    _magnitude = MAGNITUDE_RANGE

    def to_dict(self) -> dict[str, float]:
        """The section's values as a plain dict (SI units)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Motor(_Section):
    """Brushless DC motor and its drive (docs/equations.md §1, states omega and i)."""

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


#: Why ``load.force < 0`` is refused: the model and its defaults (holding current, braking,
#: the load steps of the scenarios) take the constant load as opposing extension.
AIDING_LOAD_HINT = ("the load is taken as opposing extension; an aiding, overrunning load is "
                    "not modelled: with no elastic load, enter its magnitude and mirror the "
                    "axis, extension for retraction")


@dataclass(frozen=True)
class Load(_Section):
    """Moving mass and the external load."""

    _section = "load"
    mass: float = _field("kg", "mass of cylinder and load M")
    stiffness: float = _field("N/m", "elastic load coefficient Ks", positive=False)
    force: float = _field("N", "external load force FL (positive opposes extension)",
                          positive=False, hint=AIDING_LOAD_HINT)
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


class ModelArrays:
    """``B`` variants of one model, read like a :class:`Model`: ``arrays.load.mass`` is an
    array ``(B,)`` [SI] where ``values`` varies that parameter, else the model's float.

    The array-aware formulas (:func:`eha_design.model.plant.equilibrium`,
    :func:`eha_design.sim.run.initial_state`, ...) evaluate all ``B`` variants at once from it,
    with the same arithmetic as on each :class:`Model` (so the same numbers, bit for bit).
    The values are validated by the rules of the fields (:meth:`first_invalid`), not at
    construction.

    Examples
    --------
    >>> m = load_model("wang2021")
    >>> v = ModelArrays(m, {"load.mass": [200.0, 300.0]})
    >>> v.size, v.load.mass.tolist(), v.cylinder.area == m.cylinder.area
    (2, [200.0, 300.0], True)
    """

    def __init__(self, model: Model, values: Mapping[str, Any]):
        from types import SimpleNamespace

        import numpy as np  # numpy only for batches (start-up of `eha-design info`)

        self.model = model
        self.name = model.name
        self.values = {}
        sizes = set()
        for s in _SECTIONS:
            setattr(self, s, SimpleNamespace(**getattr(model, s).to_dict()))
        for key, v in values.items():
            model.value(key)  # raises on an unknown key
            arr = np.asarray(v, dtype=float).ravel()
            sizes.add(arr.size)
            section, _, attr = key.partition(".")
            setattr(getattr(self, section), attr, arr)
            self.values[key] = arr
        if len(sizes) > 1:
            raise ParameterError(f"ModelArrays: every varied parameter needs the same number "
                                 f"of values; received sizes {sorted(sizes)}")
        self.size = sizes.pop() if sizes else 1

    @classmethod
    def from_models(cls, model: Model, models) -> ModelArrays:
        """The variants ``models`` (validated :class:`Model` objects) as arrays over
        ``model``: every parameter in which some variant differs from ``model``."""
        import numpy as np

        models = list(models)
        values = {}
        for s, section in _SECTIONS.items():
            rows = [getattr(m, s) for m in models]
            for f in fields(section):
                v = np.array([getattr(r, f.name) for r in rows], dtype=float)
                if not np.all(v == getattr(getattr(model, s), f.name)):
                    values[f"{s}.{f.name}"] = v
        out = cls(model, values)
        out.size = len(models)
        return out

    def first_invalid(self) -> int | None:
        """Index of the first variant with a value its field refuses (not finite, out of
        :data:`MAGNITUDE_RANGE`, <= 0 where it must be > 0, < 0 where >= 0), or None.

        The rules are those :class:`Model`'s sections apply (:class:`~eha_design.validate.
        CheckedFields`); :meth:`variant` of that index raises the field's own message.
        """
        import numpy as np

        ok = np.ones(self.size, dtype=bool)
        lo, hi = MAGNITUDE_RANGE
        for key, v in self.values.items():
            section, _, attr = key.partition(".")
            positive = _SECTIONS[section].__dataclass_fields__[attr].metadata["positive"]
            a = np.abs(v)
            with np.errstate(invalid="ignore"):
                good = np.isfinite(v) & ((v == 0) | ((a >= lo) & (a <= hi)))
                good &= (v > 0) if positive else (v >= 0)
            ok &= good
        return None if ok.all() else int(np.argmin(ok))

    def variant(self, index: int) -> Model:
        """Variant ``index`` as a validated :class:`Model` (:meth:`Model.with_values`)."""
        return self.model.with_values({k: float(v[index]) for k, v in self.values.items()})


def parameter_keys() -> list[str]:
    """Every ``"section.key"`` a model has, in a fixed order."""
    return [f"{s}.{f.name}" for s, cls in _SECTIONS.items() for f in fields(cls)]


def parameter_unit(key: str) -> str:
    """The SI unit of ``"section.key"``."""
    section, _, name = key.partition(".")
    return _SECTIONS[section].__dataclass_fields__[name].metadata["unit"]


def read_toml(path: str | Path, what: str, error: type[Exception] = ParameterError) -> dict:
    """The parsed contents of a TOML file; ``error`` (one line naming the file and ``what`` it
    is, e.g. "model file") if it is missing, unreadable, not UTF-8 or malformed TOML."""
    path = Path(path)
    if not path.is_file():
        kind = "is a directory" if path.is_dir() else "not found"
        raise error(f"{what} {one_line(repr(str(path)), 300)} {kind}")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: the {what} is not UTF-8 text (byte {exc.start}: "
                    f"{exc.object[exc.start:exc.start + 1]!r}); TOML files are UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: malformed TOML: {exc}") from None


def read_toml_section(path: str | Path, section: str, what: str,
                      error: type[Exception] = ParameterError) -> tuple[Path, Any]:
    """``(path, data[section])`` of a TOML file; ``error`` names a missing, unreadable or
    non-UTF-8 file, malformed TOML, or a missing section (``what`` names the file's role, e.g.
    "design file"); the section must be a table."""
    data = read_toml(path, what, error)
    if section not in data:
        raise error(f"{path}: no [{section}] section")
    if not isinstance(data[section], Mapping):
        raise error(f"{path}: {section} must be a table ([{section}]); received "
                    f"{type(data[section]).__name__} {shorten(repr(data[section]), 60)}")
    return Path(path), data[section]


def resolve_model_path(model: str | Path) -> Path:
    """A model given as a path, or as the name of a shipped file in ``models/``."""
    path = Path(model)
    if path.suffix != ".toml" and not path.exists():
        path = MODELS_DIR / f"{model}.toml"
    if path.is_dir():
        raise ParameterError(f"model file {one_line(repr(str(model)), 300)} is a directory")
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in MODELS_DIR.glob("*.toml")))
        raise ParameterError(f"model file {one_line(repr(str(model)), 300)} not found "
                             f"(shipped models: {shipped})")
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
    data = read_toml(path, "model file")
    try:
        return model_from_dict(data, path=path)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None


def model_from_dict(data: Mapping[str, Any], path: Path | None = None) -> Model:
    """Build a :class:`Model` from the parsed contents of a model file."""
    meta = data.get("meta", {})
    if not isinstance(meta, Mapping):
        raise ParameterError(f"meta must be a table ([meta]); received {type(meta).__name__}")
    name = meta.get("name")
    if not isinstance(name, str):
        raise ParameterError("meta.name is missing; it must be a string")
    _check_text("meta.name", name, MAX_NAME_CHARS, allow_newlines=False)
    if not name.strip():
        raise ParameterError("meta.name must not be empty")
    source = meta.get("source", "")
    if not isinstance(source, str):
        raise ParameterError(f"meta.source must be a string; received "
                             f"{type(source).__name__} {shorten(repr(source), 60)}")
    _check_text("meta.source", source, MAX_SOURCE_CHARS, allow_newlines=True)
    unknown_meta = sorted(set(meta) - {"name", "source"})
    if unknown_meta:
        raise ParameterError(f"unknown key meta.{one_line(unknown_meta[0], 60)}; known keys of "
                             "[meta]: name, source")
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
                f"unknown key {section}.{one_line(unknown[0], 60)}; known keys of [{section}]: "
                f"{', '.join(sorted(known))}"
            )
        missing = sorted(required - set(raw))
        if missing:
            unit = cls.__dataclass_fields__[missing[0]].metadata["unit"]
            raise ParameterError(f"missing key {section}.{missing[0]} [{unit}]")
        if not isinstance(section_sources, Mapping):
            raise ParameterError(f"{section}.sources must be a table ([{section}.sources]) of "
                                 f"texts; received {type(section_sources).__name__} "
                                 f"{shorten(repr(section_sources), 60)}")
        for key, text in section_sources.items():
            where = f"{section}.sources.{one_line(key, 60)}"
            if key not in known:
                raise ParameterError(f"unknown key {where} (a source for no value); known keys "
                                     f"of [{section}]: {', '.join(sorted(known))}")
            if not isinstance(text, str):
                raise ParameterError(f"{where} must be a string; received "
                                     f"{type(text).__name__} {shorten(repr(text), 60)}")
            _check_text(where, text, MAX_SOURCE_CHARS, allow_newlines=True)
            sources[f"{section}.{key}"] = text
        built[section] = cls(**raw)
    extra = {k: v for k, v in data.items() if k not in _SECTIONS and k != "meta"}
    for key, value in extra.items():  # [design], [optimise]: read later, but tables now
        if key in ("design", "optimise") and not isinstance(value, Mapping):
            raise ParameterError(f"{key} must be a table ([{key}]); received "
                                 f"{type(value).__name__} {shorten(repr(value), 60)}")
        for block, sub in (value.items() if key == "design" else ()):
            if not isinstance(sub, Mapping) and block not in _DESIGN_SCALARS:
                raise ParameterError(f"design.{one_line(block, 60)} must be a table "
                                     f"([design.{one_line(block, 60)}]); received "
                                     f"{type(sub).__name__} {shorten(repr(sub), 60)}")
    return Model(
        name=name,
        source=source,
        sources=sources,
        extra=extra,
        path=path,
        **built,
    )


def _check_text(where: str, text: str, max_chars: int, allow_newlines: bool) -> None:
    """A free text of a model file: bounded length, no control characters (tab and, where
    ``allow_newlines``, newlines excepted): they would garble terminals, reports and files."""
    if len(text) > max_chars:
        raise ParameterError(f"{where} must have at most {max_chars} characters; received "
                             f"{len(text)} ({one_line(shorten(text, 40))!r})")
    allowed = "\t\n\r" if allow_newlines else "\t"
    bad = next((ch for ch in text if (ch < " " or "\x7f" <= ch < "\xa0") and ch not in allowed),
               None)
    if bad is not None:
        raise ParameterError(f"{where} must not contain control characters; received "
                             f"{bad!r} at index {text.index(bad)} in "
                             f"{one_line(shorten(text, 60))!r}")

"""Tests of eha_design.params: loading model files and every bad-input error it raises.

Each bad file is written to ``tmp_path``; the error message must name the file AND the key.
"""

import json
import math
import re
import tomllib

import pytest

from eha_design.errors import ParameterError
from eha_design.params import (
    MODELS_DIR,
    Model,
    load_model,
    model_from_dict,
    parameter_keys,
    parameter_unit,
)

SHIPPED = sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string of plain text is a valid TOML basic string
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                             "-inf" if v == -math.inf else repr(v))
    return str(v)


def dump_toml(data: dict) -> str:
    """A minimal TOML writer for model files: sections of scalars and one level of sub-tables."""
    lines = []
    for section, content in data.items():
        lines.append(f"[{section}]")
        subs = {}
        for key, val in content.items():
            if isinstance(val, dict):
                subs[key] = val
            else:
                lines.append(f"{key} = {_toml_value(val)}")
        for sub, table in subs.items():
            lines.append(f"[{section}.{sub}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
        lines.append("")
    return "\n".join(lines)


@pytest.fixture()
def raw():
    """The parsed contents of the shipped default model file."""
    return tomllib.loads((MODELS_DIR / "wang2021.toml").read_text())


def write(tmp_path, data, name="bad_model.toml"):
    path = tmp_path / name
    path.write_text(dump_toml(data))
    return path


def file_and(path, *words) -> str:
    """Regex: the file name, then each word, in order (the message format is 'file: ...')."""
    return re.escape(str(path)) + "".join(".*" + re.escape(w) for w in words)


# ----------------------------------------------------------------------------- good files
def test_writer_round_trip_reproduces_the_shipped_model(tmp_path, raw):
    """The test's TOML writer is faithful: a rewritten copy loads to the same values."""
    copy = load_model(write(tmp_path, raw, "copy.toml"))
    assert copy.to_dict() == load_model("wang2021").to_dict()
    assert copy.sources == load_model("wang2021").sources


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_model_loads_and_names_a_source_for_every_value(name):
    model = load_model(name)
    assert isinstance(model, Model) and model.name == name
    raw = tomllib.loads(model.path.read_text())
    for key in parameter_keys():
        assert math.isfinite(model.value(key))
        section, attr = key.split(".")
        if attr in raw[section]:  # optional keys left out of the file take their default
            assert model.sources.get(key), f"{name}: {key} has no source"


def test_values_are_si_floats_and_units_are_declared(model):
    assert model.cylinder.area == 1.134e-3
    assert isinstance(model.load.stiffness, float)
    assert parameter_unit("cylinder.leakage") == "m^3/(s*Pa)"
    assert len(parameter_keys()) == len(set(parameter_keys()))


def test_optional_friction_torque_defaults_to_zero(tmp_path, raw):
    raw["motor"].pop("friction_torque", None)
    assert load_model(write(tmp_path, raw)).motor.friction_torque == 0.0


def test_extra_sections_are_kept_verbatim(tmp_path, raw):
    raw["design"] = {"dvsmc": {"omega_n": 12.5, "reaching": "sat"}}
    model = load_model(write(tmp_path, raw))
    assert model.extra["design"] == {"dvsmc": {"omega_n": 12.5, "reaching": "sat"}}


def test_with_values_replaces_and_revalidates(model):
    heavier = model.with_values({"load.mass": 300.0}, name="heavy")
    assert heavier.load.mass == 300.0 and heavier.name == "heavy"
    assert heavier.cylinder == model.cylinder
    assert model.load.mass == 243.0  # the original is untouched (frozen)


# ----------------------------------------------------------------------------- bad files
@pytest.mark.parametrize("section,key", [("cylinder", "area"), ("motor", "resistance"),
                                         ("load", "mass"), ("ratings", "pressure"),
                                         ("pump", "displacement")])
def test_missing_key(tmp_path, raw, section, key):
    del raw[section][key]
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, f"missing key {section}.{key}")):
        load_model(path)


def test_unknown_key(tmp_path, raw):
    raw["cylinder"]["areaa"] = 1.0
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, "unknown key cylinder.areaa",
                                                      "known keys of [cylinder]")):
        load_model(path)


@pytest.mark.parametrize("value", ["big", True, [1.0]])
def test_wrong_type(tmp_path, raw, value):
    raw["cylinder"]["area"] = value
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, "cylinder.area must be a number",
                                                      "m^2", "received")):
        load_model(path)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite(tmp_path, raw, value):
    raw["load"]["mass"] = value
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, "load.mass must be finite")):
        load_model(path)


@pytest.mark.parametrize("key,value", [("cylinder.area", 0.0), ("cylinder.area", -1e-3),
                                       ("motor.inductance", 0), ("cylinder.bulk_modulus", -1.0)])
def test_non_positive(tmp_path, raw, key, value):
    section, name = key.split(".")
    raw[section][name] = value
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, f"{key} must be > 0",
                                                      f"received {value!r}")):
        load_model(path)


@pytest.mark.parametrize("key", ["load.stiffness", "cylinder.leakage", "load.force",
                                 "motor.viscous_friction"])
def test_negative_where_zero_is_allowed(tmp_path, raw, key):
    section, name = key.split(".")
    raw[section][name] = -1.0
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, f"{key} must be >= 0")):
        load_model(path)
    raw[section][name] = 0.0  # zero itself is accepted
    assert load_model(write(tmp_path, raw, "ok.toml")).value(key) == 0.0


def test_an_aiding_load_is_refused_with_the_reason_and_the_way_out(tmp_path, raw):
    """A pulling (overrunning) load, load.force < 0: the message says what the sign means and
    that the axis can be mirrored; other fields' messages carry no hint."""
    raw["load"]["force"] = -15000.0
    with pytest.raises(ParameterError, match=file_and(
            write(tmp_path, raw), "load.force must be >= 0", "opposing extension",
            "mirror the axis")):
        load_model(write(tmp_path, raw))
    raw["load"]["force"] = 1000.0
    raw["cylinder"]["leakage"] = -1e-12
    with pytest.raises(ParameterError) as err:
        load_model(write(tmp_path, raw, "leak.toml"))
    assert "cylinder.leakage must be >= 0" in str(err.value) and "mirror" not in str(err.value)


@pytest.mark.parametrize("section", ["motor", "pump", "cylinder", "load", "ratings"])
def test_missing_section(tmp_path, raw, section):
    del raw[section]
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, f"section [{section}] is missing")):
        load_model(path)


def test_missing_meta_name(tmp_path, raw):
    del raw["meta"]["name"]
    path = write(tmp_path, raw)
    with pytest.raises(ParameterError, match=file_and(path, "meta.name is missing")):
        load_model(path)


def test_malformed_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[motor\nresistance = 0.2\n")
    with pytest.raises(ParameterError, match=file_and(path, "malformed TOML")):
        load_model(path)


def test_unknown_model_name_lists_the_shipped_models():
    with pytest.raises(ParameterError, match="model file 'no_such_model' not found "
                                             r"\(shipped models: .*wang2021"):
        load_model("no_such_model")


def test_missing_toml_path(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ParameterError, match=re.escape(f"model file {str(path)!r} not found")):
        load_model(path)


# ----------------------------------------------------------------------------- in memory
def test_model_from_dict_errors_name_the_key_without_a_file(raw):
    del raw["pump"]["displacement"]
    with pytest.raises(ParameterError, match=r"^missing key pump\.displacement \[m\^3/rad\]$"):
        model_from_dict(raw)


def test_model_from_dict_section_not_a_table(raw):
    raw["pump"] = 3.0
    with pytest.raises(ParameterError, match=r"section \[pump\] is missing"):
        model_from_dict(raw)


def test_value_and_with_values_reject_unknown_keys(model):
    with pytest.raises(ParameterError, match="unknown parameter 'cylinder.diameter'"):
        model.value("cylinder.diameter")
    with pytest.raises(ParameterError, match="unknown parameter 'load.weight'"):
        model.with_values({"load.weight": 1.0})


def test_with_values_validates_the_new_value(model):
    with pytest.raises(ParameterError, match="load.mass must be > 0 kg; received -5.0"):
        model.with_values({"load.mass": -5.0})
    with pytest.raises(ParameterError, match="load.mass must be finite"):
        model.with_values({"load.mass": math.nan})

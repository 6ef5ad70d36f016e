"""Tests of the `eha-design info` and `eha-design derive` sub-commands, run in-process."""

import json

import numpy as np
import pytest

from eha_design import plant
from eha_design.cli import main
from eha_design.derived import derived_quantities


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_info_json_has_parameters_derived_and_findings(capsys, model):
    code, out, _ = run(capsys, "info", "wang2021", "--json")
    assert code == 0
    data = json.loads(out)
    assert {"model", "source", "parameters", "derived", "units", "findings"} <= set(data)
    assert data["parameters"]["cylinder.area"] == {
        "value": 1.134e-3, "unit": "m^2", "source": model.sources["cylinder.area"]}
    # The JSON carries the same numbers as the library.
    assert data["derived"]["hydraulic_stiffness_N_m"] == \
        derived_quantities(model).hydraulic_stiffness_N_m
    assert all(f["severity"] != "warning" for f in data["findings"])


def test_info_as_printed_prints_the_warnings(capsys):
    code, out, _ = run(capsys, "info", "wang2021_as_printed")
    assert code == 0
    assert "WARNING  stroke_unreachable" in out
    assert "9.34 um" in out and "35278 MPa" in out
    assert "3 warning(s)" in out
    # Aligned columns: every parameter line carries its unit.
    assert "  cylinder.area" in out and "m^2" in out


def test_info_text_for_the_compact_model_has_no_warning(capsys):
    code, out, _ = run(capsys, "info", "compact_eha")
    assert code == 0 and "0 warning(s)" in out and "WARNING" not in out


def test_derive_json_has_the_coefficients_symbolic_and_errata(capsys, model):
    code, out, _ = run(capsys, "derive", "wang2021", "--json")
    assert code == 0
    data = json.loads(out)
    assert {"g3", "A1", "A2", "A3", "fd", "symbolic", "latex", "errata", "units"} <= set(data)
    num = plant.reduced_form().numeric(model)
    for key in ("g3", "A1", "A2", "A3", "fd"):
        assert isinstance(data[key], float)
        np.testing.assert_allclose(data[key], float(num[key]), rtol=1e-15)
        assert isinstance(data["symbolic"][key], str)
    assert data["symbolic"]["g3"] == str(plant.reduced_form().g3)
    keys = [item["key"] for item in data["errata"]]
    assert keys[:5] == ["g3", "A1", "A2", "A3", "fd"] and "eq21_sigma_rate" in keys
    assert data["errata"][0]["ratio"] == "1/4"


def test_derive_text_and_latex(capsys):
    code, out, _ = run(capsys, "derive", "compact_eha")
    assert code == 0
    assert "g3  = 4*A*D_p*beta_e/(M*V_0)" in out
    assert "factor 4 (of 4*beta_e/V0) missing" in out
    code, out, _ = run(capsys, "derive", "wang2021", "--latex")
    assert code == 0
    assert r"\frac{4 A D_{p} \beta_{e}}{M V_{0}}" in out
    assert "# Errata of Wang et al. (2021)" in out


@pytest.mark.parametrize("command", ["info", "derive"])
def test_missing_model_file_exits_2_with_one_line(capsys, tmp_path, command):
    missing = tmp_path / "nowhere.toml"
    code, out, err = run(capsys, command, str(missing))
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"eha-design {command}: error: model file ")
    assert str(missing) in lines[0]


def test_malformed_model_file_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[motor\n")
    code, _, err = run(capsys, "info", str(bad))
    assert code == 2 and "malformed TOML" in err and str(bad) in err


def test_simulate_runs_the_designs_law_by_default(capsys, model):
    """Without --law the command line runs what simulate() runs for the default design (the
    cascade law), the same numbers; --law continuous runs another law (different numbers)."""
    from eha_design.sim.run import simulate

    assert main(["simulate", model.name, "--controller", "dvsmc", "--reference", "step:0.01",
                 "--duration", "0.3", "--json", "--backend", "casadi"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["law"] == "cascade"
    ref = simulate(model, "dvsmc", 0.01, duration=0.3, backend="casadi")
    # same graph, same backend: equal to rounding
    assert out["final"]["x"] == pytest.approx(float(ref.x[-1]), rel=1e-9, abs=1e-12)
    assert main(["simulate", model.name, "--controller", "dvsmc", "--reference", "step:0.01",
                 "--duration", "0.3", "--json", "--backend", "casadi",
                 "--law", "continuous"]) == 0
    other = json.loads(capsys.readouterr().out)
    assert other["law"] == "continuous" and other["final"]["x"] != out["final"]["x"]

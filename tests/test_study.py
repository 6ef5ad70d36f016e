"""The paper study (`eha-design reproduce`) writes a complete report whose numbers are computed."""

import json

import numpy as np
import pytest

from eha_design.cli import main
from eha_design.design import design_for
from eha_design.params import load_model
from eha_design.simulate import simulate
from eha_design.study import PAPER, STEPS


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_report_and_figures_are_written(study):
    out, _ = study
    for name in ("report.md", "report.html", "results.json", "fig_step_50mm.png",
                 "fig_overshoot.png", "fig_settling_first.png", "fig_xi_max_sweep.png",
                 "fig_damping_surface.png", "fig_sine.png", "fig_tracking_errors.png"):
        assert (out / name).stat().st_size > 0, name
    md = (out / "report.md").read_text()
    assert "paper exp. [mm] (Fig. 8)" in md and "claim of the paper" in md


def test_reported_numbers_are_recomputed_by_an_independent_run(study):
    # The study's 15 mm DV-SMC metrics must equal a fresh simulation of the same case (the
    # same deterministic engine: equal to round-off, 1e-9 relative).
    _, res = study
    model = load_model("wang2021")
    r = simulate(model, "dvsmc", 0.015, duration=1.2, design=design_for(model))
    m = r.metrics()
    got = res["steps"]["15mm"]["dvsmc"]
    np.testing.assert_allclose(got["overshoot_m"], m.overshoot_m, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got["mae_m"], m.mae_m, rtol=1e-9)


def test_only_the_paper_column_holds_published_numbers(study):
    # Published overshoots (Fig. 8) differ from the computed ones: the report does not echo them.
    _, res = study
    computed = [res["steps"][f"{s * 1e3:g}mm"][c]["overshoot_m"] * 1e3
                for s in STEPS for c in ("pid", "smc")]
    published = [PAPER["exp_overshoot_mm"][c][s] for s in STEPS for c in ("pid", "smc")]
    assert not np.allclose(computed, published, rtol=1e-3)


def test_printed_eq21_diverges(study):
    _, res = study
    assert res["beyond"]["printed_eq21"]["diverged"] is True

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


def test_results_json_echoes_simulate(study):
    # Plumbing: the study's 15 mm DV-SMC metrics equal a fresh simulation of the same case
    # (the same deterministic engine: equal to round-off, 1e-9 relative).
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


def _sweep(first_entry):
    return {x: {"settling_time_first_entry_s": t, "settling_time_s": t}
            for x, t in zip((0.5, 0.65, 0.8, 0.9, 1.0), first_entry, strict=True)}


def _steps(dv_os, smc_os):
    m = {"overshoot_m": 0.0, "overshoot_pct": 0.0, "settling_time_first_entry_s": 0.5,
         "settling_time_s": 0.5, "mae_m": 0.0, "mse_m2": 0.0}
    return {s: {"pid": dict(m), "smc": {**m, "overshoot_m": smc_os * s,
                                          "overshoot_pct": 100 * smc_os},
                "dvsmc": {**m, "overshoot_m": dv_os * s, "overshoot_pct": 100 * dv_os}}
            for s in STEPS}


@pytest.mark.parametrize("first_entry, verdict", [
    ((0.8, 0.6, 0.5, 0.4, 0.3), "reproduced"),        # the paper's Fig. 5 trend
    ((0.45, 0.47, 0.5, 0.52, 0.54), "not reproduced"),  # slower with xi_max
    ((0.8, 0.4, 0.5, 0.45, 0.3), "not reproduced"),     # not monotone
])
def test_claims_table_verdicts(first_entry, verdict):
    # Hand-built inputs with a known answer for the Fig. 5 claim and the overshoot claims.
    from eha_design.report import Report
    from eha_design.study import _comparison

    track = {c: {"max_abs_error_m": 0.0, "mae_m": 0.0, "mse_m2": 0.0}
             for c in ("pid", "smc", "dvsmc")}
    extra = {k: {f"{s * 1e3:g}mm": {"overshoot_m": 0.0, "settling_time_s": 0.5}
                 for s in STEPS}
             for k in ("smc_xi_1", "smc_continuous", "smc_sampled", "dvsmc_continuous",
                       "dvsmc_sampled", "smc_true_states", "dvsmc_true_states")}
    extra["printed_eq21"] = {"diverged": True, "t_end_s": 0.4, "max_abs_x_m": 0.2}
    doc = Report("t")
    _comparison(doc, _steps(dv_os=0.0, smc_os=0.1), _sweep(first_entry), track, extra)
    claims = dict(next(b[2] for b in doc.blocks if b[0] == "table" and
                       b[1] == ["claim of the paper", "this run"]))
    fig5 = next(v for k, v in claims.items() if k.startswith("larger ξmax"))
    assert fig5 == verdict
    assert claims["DV-SMC has no overshoot (< 0.5 %) on 5/15/50 mm"] == "reproduced"
    assert claims["SMC (ξ = 0.707) overshoots > 5 % on every step (Fig. 4: 6.7–12 %)"] == \
        "reproduced"


# --------------------------------------------------------------------------- report.html

_BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome")
                 if __import__("shutil").which(b)), None)
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--hide-scrollbars"]


def test_report_html_structure(study):
    """Code spans rendered, sections at one level and in order, figures beside their tables."""
    import re

    html = (study[0] / "report.html").read_text()
    text = re.sub(r"<pre>.*?</pre>", "", html, flags=re.S)  # code blocks keep their backticks
    assert "`" not in text and "<code>eha-design reproduce</code>" in html
    h2 = re.findall(r"<h2>(.*?)</h2>", html)
    assert [h.split(".")[0] for h in h2] == ["1", "2", "3", "4", "5", "6"], h2
    assert "<h3>6." not in html
    # the step figures and bar charts follow the comparison table, the sine figures the
    # tracking table, all inside section 5
    sec5, sec6 = html.index("<h2>5."), html.index("<h2>6.")
    table = html.index("paper exp. [mm] (Fig. 8)")
    track = html.index("max |error| [mm] (paper&#x27;s MAE)")
    for alt, after in (("Response to a 50 mm step", table), ("Overshoot per controller", table),
                       ("Sinusoidal tracking (cf. paper Fig. 11)", track)):
        pos = html.index(f'alt="{alt}')
        assert sec5 < after < pos < sec6, alt


@pytest.mark.skipif(_BROWSER is None, reason="no headless browser (apt-get install chromium)")
def test_report_html_renders_in_a_browser(study, tmp_path):
    """Debian's chromium parses and draws report.html: the DOM has every section and figure,
    and the screenshot is not blank."""
    import subprocess

    import matplotlib.image as mpimg

    page = (study[0] / "report.html").resolve().as_uri()
    flags = [*_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([_BROWSER, *flags, "--dump-dom", page], capture_output=True,
                         text=True, timeout=120).stdout
    assert dom.count("<h2>") == 6 and dom.count("<img") >= 10 and "<code>" in dom
    shot = tmp_path / "report.png"
    subprocess.run([_BROWSER, *flags, "--window-size=1280,2400", f"--screenshot={shot}", page],
                   capture_output=True, timeout=120)
    img = mpimg.imread(shot)
    assert img.shape[:2] == (2400, 1280)
    ink = (img[:, :, :3] < 0.5).any(axis=2).mean()  # dark pixels: text, lines, table borders
    assert 0.005 < ink < 0.5, ink

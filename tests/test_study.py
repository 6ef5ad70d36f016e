"""The paper study (`eha-design reproduce`) writes a complete report whose numbers are computed."""

import json

import numpy as np
import pytest

from eha_design.cli import main
from eha_design.params import load_model
from eha_design.simulate import simulate
from eha_design.study import PAPER, STEPS
from eha_design.tuning.defaults import paper_design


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
    # the study's paper columns run the paper design (continuous law, ESO)
    r = simulate(model, "dvsmc", 0.015, duration=1.2, design=paper_design(model))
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
    # the errata's demonstration: listed as expected, not as a problem of the study
    labels = [st["label"] for st in res["expected_divergences"]]
    assert labels == ["DV-SMC printed Eq. 21, 50 mm step"], labels
    assert not any(st["label"] in labels for st in res["problems"])


def test_sine_keeps_off_the_end_stops(study):
    """The sine starts from rest at 5 % of the stroke: no run of it reaches an end stop."""
    _, res = study
    assert res["sine"]["start_m"] == pytest.approx(0.05 * 0.1)  # wang2021: 0.1 m stroke
    sine_runs = [st for label, st in res["runs"].items() if label.endswith(", sine")]
    assert len(sine_runs) == 3 and not any(st["end_stops"] for st in sine_runs)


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


def test_claim_verdicts_name_the_reason():
    from eha_design.study.reproduction import claim_verdict

    ok = {"label": "ok run", "settling_time_s": 0.5}
    cases = [
        ({"label": "a", "diverged": 0.1, "settling_time_s": 0.5}, "failed: divergence (a)"),
        ({"label": "b", "end_stops": [{"t": 0.2}], "settling_time_s": 0.5},
         "failed: end stop (b)"),
        ({"label": "c", "limit_cycle": True, "settling_time_s": 0.5},
         "failed: limit cycle at the current/voltage limit (c)"),
        ({"label": "d", "settling_time_s": float("inf")}, "not applicable: ∞ settling (d)"),
        ({"label": "e", "settling_time_s": None}, "not applicable: ∞ settling (e)"),
    ]
    for bad, verdict in cases:
        # whatever the claim's numbers say, a broken run decides the verdict
        assert claim_verdict(True, [ok, bad]) == verdict
        assert claim_verdict(False, [bad, ok]) == verdict
    assert claim_verdict(True, [ok]) == "reproduced"
    assert claim_verdict(lambda: False, [ok]) == "not reproduced"
    # a tracking run has no settling time and needs none
    assert claim_verdict(True, [{"label": "sine", "step": False}]) == "reproduced"


def test_an_end_stopped_run_is_never_reproduced():
    from eha_design.report import Report
    from eha_design.study import _comparison

    track = {c: {"max_abs_error_m": 0.0, "mae_m": 0.0, "mse_m2": 0.0}
             for c in ("pid", "smc", "dvsmc")}
    extra = {k: {f"{s * 1e3:g}mm": {"overshoot_m": 0.0, "settling_time_s": 0.5}
                 for s in STEPS}
             for k in ("smc_xi_1", "smc_continuous", "smc_sampled", "dvsmc_continuous",
                       "dvsmc_sampled", "smc_true_states", "dvsmc_true_states")}
    extra["printed_eq21"] = {"diverged": True, "t_end_s": 0.4, "max_abs_x_m": 0.2}
    status = {"DV-SMC, 50 mm step": {"label": "DV-SMC, 50 mm step", "settling_time_s": 0.5,
                                     "end_stops": [{"t": 0.3, "kind": "end_stop"}]}}
    doc = Report("t")
    _comparison(doc, _steps(dv_os=0.0, smc_os=0.1), _sweep((0.8, 0.6, 0.5, 0.4, 0.3)), track,
                extra, status=status)
    claims = dict(next(b[2] for b in doc.blocks if b[0] == "table" and
                       b[1] == ["claim of the paper", "this run"]))
    assert claims["DV-SMC has no overshoot (< 0.5 %) on 5/15/50 mm"] == \
        "failed: end stop (DV-SMC, 50 mm step)"
    assert claims["SMC (ξ = 0.707) overshoots > 5 % on every step (Fig. 4: 6.7–12 %)"] == \
        "reproduced"   # rests on SMC runs only


def test_paper_study_records_end_stops_and_says_corrected(study):
    out, res = study
    md = (out / "report.md").read_text()
    assert "the corrected model" in md
    # every run has a status, and each problem run is listed in section 7 with its reason
    assert len(res["runs"]) > 40
    section7 = md.split("## 7.")[1]
    for st in res["problems"]:
        assert st["label"] in section7
    assert any(st["end_stops"] for st in res["problems"]) == ("end stop" in section7)


def test_reproduce_finishes_when_runs_diverge(tmp_path, capsys, monkeypatch):
    # The study's SMC/DV-SMC runs are made with the paper's literal printed laws (Eq. 14 /
    # Eq. 21), whose sign slips push sigma away from the surface (errata): they diverge. The
    # study must still write its report, list the divergences and judge no claim on them.
    from eha_design.sim.run import simulate as real_simulate
    from eha_design.study import reproduction
    from eha_design.verify.checks import check_design as real_check

    def printed(model, controller, reference, **kw):
        if controller in ("smc", "dvsmc") and kw.get("estimates", "eso") == "eso":
            kw["law"] = "printed"
        return real_simulate(model, controller, reference, **kw)

    monkeypatch.setattr(reproduction, "simulate", printed)
    # the design checks are no part of this test (tests/test_closed_loop.py): algebraic only
    monkeypatch.setattr(reproduction, "check_design",
                        lambda m, d: real_check(m, d, closed_loop=False))
    out = tmp_path / "out"
    assert main(["reproduce", "--model", "compact_eha", "--out", str(out), "--quick"]) == 0
    assert "run(s) diverged, left the stroke" in capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    md = (out / "report.md").read_text()
    stroke = load_model("compact_eha").cylinder.stroke
    np.testing.assert_allclose(res["steps_m"], [0.05 * stroke, 0.15 * stroke, 0.5 * stroke])
    assert "corrected" not in md and "the model 'compact_eha'" in md
    diverged = [st for st in res["problems"] if st["diverged"] is not None]
    assert diverged and all(st["label"] in md.split("## 7.")[1] for st in diverged)
    claims = dict(line.strip("|").split(" | ") for line in
                  md.split("| claim of the paper | this run |\n|---|---|\n")[1]
                  .split("\n\n")[0].splitlines())
    for claim, verdict in claims.items():
        if claim.startswith(("DV-SMC", "SMC", "larger")):  # every one rests on SMC/DV-SMC runs
            assert verdict.startswith(("failed", "not applicable")), (claim, verdict)


# --------------------------------------------------------------------------- report.html

_BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome")
                 if __import__("shutil").which(b)), None)
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--hide-scrollbars"]


def test_report_html_structure(study):
    """Code spans rendered, numbered sections all at one level and in order."""
    import re

    html = (study[0] / "report.html").read_text()
    text = re.sub(r"<pre>.*?</pre>", "", html, flags=re.S)  # code blocks keep their backticks
    assert "`" not in text and "<code>eha-design reproduce</code>" in html
    h2 = [h.split(".")[0] for h in re.findall(r"<h2>(.*?)</h2>", html)]
    numbered = [int(h) for h in h2 if h.isdigit()]
    assert numbered == list(range(1, len(numbered) + 1)) and len(numbered) >= 6, h2
    assert not re.search(r"<h3>\d+\. ", html)  # no numbered section nested one level down


def test_figures_sit_beside_their_tables(study):
    """Section 5: the step table, then the step figures, then the claims; the tracking table,
    then the sine figures, then section 6 (in report.md and report.html alike)."""
    md = (study[0] / "report.md").read_text()
    html = (study[0] / "report.html").read_text()
    for text, table, figure in ((md, "| step | controller |", "](fig_step_50mm.png)"),
                                (html, "<th>step</th><th>controller</th>",
                                 'alt="Response to a 50 mm step')):
        i_table, i_fig = text.index(table), text.index(figure)
        assert text.rindex("5. This toolkit beside the paper", 0, i_table) > 0
        assert i_table < i_fig < text.index("claim of the paper")
    for text, table, figure in ((md, "| tracking |", "](fig_sine.png)"),
                                (html, "<th>tracking</th>", 'alt="Sinusoidal tracking')):
        i_table, i_fig = text.index(table), text.index(figure)
        assert text.index("claim of the paper") < i_table < i_fig < text.index("6. Beyond")


@pytest.mark.skipif(_BROWSER is None, reason="no headless browser: .ci/run installs Debian's "
                    "chromium when it runs as root with apt-get; else apt-get install chromium")
def test_report_html_renders_in_a_browser(study, tmp_path):
    """Debian's chromium parses and draws report.html: the DOM has every section and figure,
    and the screenshot is not blank."""
    import subprocess

    import matplotlib.image as mpimg

    page = (study[0] / "report.html").resolve().as_uri()
    flags = [*_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([_BROWSER, *flags, "--dump-dom", page], capture_output=True,
                         text=True, timeout=120).stdout
    assert dom.count("<h2>") >= 6 and dom.count("<img") >= 10 and "<code>" in dom
    shot = tmp_path / "report.png"
    subprocess.run([_BROWSER, *flags, "--window-size=1280,2400", f"--screenshot={shot}", page],
                   capture_output=True, timeout=120)
    img = mpimg.imread(shot)
    assert img.shape[:2] == (2400, 1280)
    ink = (img[:, :, :3] < 0.5).any(axis=2).mean()  # dark pixels: text, lines, table borders
    assert 0.005 < ink < 0.5, ink

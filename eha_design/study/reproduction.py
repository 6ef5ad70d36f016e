"""The paper study: the whole design flow on one model, compared with the published results.

:func:`reproduce` (the ``eha-design reproduce`` command) derives the reduced form and the errata,
runs the plausibility and stability checks, simulates PID, SMC (xi = 0.707) and DV-SMC on the
paper's 5, 15 and 50 mm steps under 5 kN and on sinusoidal tracking at 200 Hz with the 40 Hz
feedback filter, sweeps xi_max (Fig. 5) and delta (Fig. 2), goes past the paper (SMC with
xi = 1, the continuous vs the sampled-data-aware law, the literal printed Eq. 21, the unit of
delta) and writes ``report.md``, ``report.html``, ``results.json`` and the figures.

Every number in the report is computed in the run, except those in the columns labelled
"paper", which are the published values (docs/equations.md §8) and are kept in :data:`PAPER`.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import sympy as sp

from ..choices import Controller
from ..controller import laws
from ..model.derived import derived_quantities, plausibility
from ..model.params import DEFAULT_MODEL, Model, load_model
from ..model.plant import reduced_form
from ..sim import plots
from ..sim.references import Sine
from ..sim.results import jsonable
from ..sim.run import simulate
from ..tuning.resolve import design_for
from ..verify import errata
from ..verify.checks import check_design
from .paper import PAPER
from .report import Report, fmt

__all__ = [
    "CONTROLLERS",
    "DELTA_SWEEP",
    "LABELS",
    "SINE",
    "STEPS",
    "XI_MAX_SWEEP",
    "reproduce",
]

#: Step sizes of the paper [m].
STEPS = (0.005, 0.015, 0.05)
#: The paper's three controllers, in its order.
CONTROLLERS = (Controller.PID.value, Controller.SMC.value, Controller.DVSMC.value)
LABELS = {"pid": "PID (3 loops)", "smc": "SMC ξ=0.707", "dvsmc": "DV-SMC"}
XI_MAX_SWEEP = (0.5, 0.65, 0.8, 0.9, 1.0)
DELTA_SWEEP = (1.0, 1e2, 1e3, 1e4, 1e5, 1e6)
#: Sinusoidal tracking: 20 mm amplitude at 0.5 Hz from rest at 0 (the paper gives no values).
SINE = (0.02, 0.5)



class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.k, self.total, self.enabled, self.t0 = 0, total, enabled, time.perf_counter()

    def __call__(self, what: str) -> None:
        self.k += 1
        if self.enabled:
            print(f"[{self.k}/{self.total}] {what} ({time.perf_counter() - self.t0:.1f} s)",
                  flush=True)


def _metrics(res) -> dict:
    return {k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in res.metrics().to_dict().items()}


def reproduce(model: Model | str = DEFAULT_MODEL, out_dir: str | Path = "reproduce_out", *,
              quick: bool = False, progress: bool = True) -> dict:
    """Run the paper study and write the report; returns the results (also ``results.json``).

    Parameters
    ----------
    model : Model or str
        The model (default ``models/wang2021.toml``).
    out_dir : path
        Folder for ``report.md``, ``report.html``, ``results.json`` and ``fig_*.png``.
    quick : bool
        Shorter runs and sweeps (for tests): 1.2 s steps, 2 s sine, three sweep points.
    progress : bool
        Print one line per stage with the elapsed time.
    """
    model = load_model(model) if not isinstance(model, Model) else model
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # Recorded, not silenced: every warning of the runs goes into the report and results.json.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        return _reproduce(model, out, quick, progress, caught)


def _warning_summary(caught: list) -> list[dict]:
    """The recorded warnings, one entry per (category, message) with its count."""
    counts: dict[tuple[str, str], int] = {}
    for w in caught:
        key = (w.category.__name__, str(w.message))
        counts[key] = counts.get(key, 0) + 1
    return [{"category": c, "message": m, "count": n} for (c, m), n in counts.items()]


def _reproduce(model: Model, out: Path, quick: bool, progress: bool,
               caught: list | None = None) -> dict:
    t_step, t_sine = (1.2, 2.0) if quick else (2.0, 4.0)
    xi_sweep = XI_MAX_SWEEP[::2] if quick else XI_MAX_SWEEP
    delta_sweep = DELTA_SWEEP[::2] if quick else DELTA_SWEEP
    tick = _Progress(9, progress)
    results: dict = {"model": model.name, "quick": quick}
    doc = Report(f"eha_design: reproducing Wang et al. (2021) on model '{model.name}'")
    doc.paragraph("Every number below was computed by `eha-design reproduce` in this run; the "
                  "columns headed 'paper' hold the published values (Actuators 2021, 10, 3). "
                  "SI units; positions in the tables in mm where stated.")

    # 1. Model and plausibility.
    findings = plausibility(model)
    results["derived"] = derived_quantities(model).to_dict()
    results["findings"] = [f.to_dict() for f in findings]
    doc.heading("1. Model and plausibility")
    doc.paragraph(f"Model source: {model.source}.")
    doc.bullets([f"{f.severity}: {f.message}" for f in findings] or ["no findings"])
    if model.name == "wang2021":
        printed = plausibility(load_model("wang2021_as_printed"))
        doc.paragraph("Why Table 1's Ks = 8e8 N/m is replaced (findings on the model as "
                      "printed, models/wang2021_as_printed.toml):")
        doc.bullets([f.message for f in printed if f.severity == "warning"])
        results["findings_as_printed"] = [f.to_dict() for f in printed]
    tick("model and plausibility")

    # 2. Reduced form and errata.
    red = reduced_form().numeric(model)
    results["reduced_form"] = {k: float(v) for k, v in red.items()}
    items = errata.errata_report(model)
    results["errata"] = [{"key": i.key, "title": i.title, "verdict": i.verdict} for i in items]
    doc.heading("2. Derived third-order form and errata of the paper")
    doc.table(["coefficient", "value (SI)"], [[k, float(v)] for k, v in red.items()], digits=6)
    doc.table(["item", "where", "verdict"], [[i.key, i.where, i.verdict] for i in items])
    tick("reduced form and errata")

    # 3. Design and stability checks.
    design = design_for(model)
    rows = check_design(model, design)
    results["design"] = design.to_dict()
    results["checks"] = [r.to_dict() for r in rows]
    doc.heading("3. Design and its stability checks")
    doc.paragraph(f"Design: {design.source or 'from the model file'}.")
    doc.code(design.to_toml())
    doc.table(["condition", "value", "verdict"],
              [[r.name, r.value, ("pass" if r.passed else "FAIL")
                + ("" if r.required else " (advisory)")] for r in rows])
    tick("design checks")

    # Figures of the comparison, placed beside its tables in section 5 (_comparison).
    step_figs, track_figs = Report(""), Report("")
    # 4. Step responses (Fig. 4 / 7 / 10).
    steps: dict = {}
    runs: dict = {}
    for s in STEPS:
        runs[s] = {c: simulate(model, c, s, duration=t_step, design=design)
                   for c in CONTROLLERS}
        steps[s] = {c: _metrics(r) for c, r in runs[s].items()}
        fig = plots.plot_step_comparison({LABELS[c]: r for c, r in runs[s].items()},
                                         title=f"{s * 1e3:g} mm step under "
                                         f"{model.load.force:g} N, 200 Hz", zoom=True)
        step_figs.figure(plots.save(fig, out / f"fig_step_{s * 1e3:g}mm.png"),
                   f"Response to a {s * 1e3:g} mm step (cf. paper Figs. 4 and 7)")
    fig = plots.plot_response({LABELS[c]: r for c, r in runs[0.05].items()},
                              signals=("x", "omega", "i", "voltage"),
                              title="50 mm step: position, motor speed, current, voltage")
    step_figs.figure(plots.save(fig, out / "fig_control_50mm.png"),
               "Control signals on the 50 mm step (cf. paper Fig. 10)")
    results["steps"] = {f"{s * 1e3:g}mm": v for s, v in steps.items()}
    tick("step responses")

    # 5. Sinusoidal tracking (Figs. 11, 12).
    sine = Sine(*SINE)
    track = {}
    sine_runs = {}
    for c in CONTROLLERS:
        r = simulate(model, c, sine, duration=t_sine, design=design)
        err = r.x - r.reference
        m = r.metrics().to_dict()
        m["max_abs_error_m"] = float(np.max(np.abs(err)))
        track[c], sine_runs[LABELS[c]] = m, r
    fig = plots.plot_response(sine_runs, signals=("x", "voltage"),
                              title=f"Sinusoidal tracking: {SINE[0] * 1e3:g} mm at {SINE[1]:g} Hz")
    track_figs.figure(plots.save(fig, out / "fig_sine.png"),
                      "Sinusoidal tracking (cf. paper Fig. 11)")
    fig = plots.plot_bars({"max |error| (paper's 'MAE')": {LABELS[c]: track[c]["max_abs_error_m"]
                                                          * 1e3 for c in CONTROLLERS},
                           "mean |error|": {LABELS[c]: track[c]["mae_m"] * 1e3
                                            for c in CONTROLLERS}},
                          "tracking error [mm]", "Sinusoidal tracking errors (cf. paper Fig. 12)")
    track_figs.figure(plots.save(fig, out / "fig_tracking_errors.png"),
               "Tracking errors: the paper's MAE is the maximum absolute error")
    results["tracking"] = track
    tick("sinusoidal tracking")

    # 6. Bar charts (Figs. 8, 9).
    cats = [f"{s * 1e3:g} mm" for s in STEPS]
    os_mm = {LABELS[c]: {cat: steps[s][c]["overshoot_m"] * 1e3 for cat, s in zip(cats, STEPS,
                                                                              strict=True)}
             for c in CONTROLLERS}
    ts1 = {LABELS[c]: {cat: steps[s][c]["settling_time_first_entry_s"]
                       for cat, s in zip(cats, STEPS, strict=True)} for c in CONTROLLERS}
    ts = {LABELS[c]: {cat: steps[s][c]["settling_time_s"] for cat, s in zip(cats, STEPS,
                                                                         strict=True)}
          for c in CONTROLLERS}
    step_figs.figure(plots.save(plots.plot_bars(os_mm, "overshoot [mm]",
                                                "Overshoot (cf. Fig. 8)"),
                          out / "fig_overshoot.png"), "Overshoot per controller and step")
    step_figs.figure(plots.save(plots.plot_bars(ts1, "settling time [s]",
                                          "Settling, first entry into ±1 % (paper's, Fig. 9)"),
                          out / "fig_settling_first.png"), "Settling time, first entry ±1 %")
    step_figs.figure(plots.save(plots.plot_bars(ts, "settling time [s]",
                                          "Settling, last entry into ±1 % (usual definition)"),
                          out / "fig_settling_last.png"), "Settling time, last entry ±1 %")
    tick("bar charts")

    # 7. Damping-ratio selection: xi_max sweep (Fig. 5), xi(e, delta) (Fig. 2), delta.
    sweep = {}
    sweep_runs = {}
    for xm in xi_sweep:
        d = design.replace(dvsmc=replace(design.dvsmc, xi_min=0.0, xi_max=xm))
        r = simulate(model, "dvsmc", 0.05, duration=t_step, design=d)
        sweep[xm], sweep_runs[f"ξmax = {xm:g}"] = _metrics(r), r
    doc.heading("4. Damping-ratio selection")
    doc.figure(plots.save(plots.plot_step_comparison(sweep_runs, title="DV-SMC, ξmin = 0, "
                                                     "50 mm step", zoom=True),
                          out / "fig_xi_max_sweep.png"), "ξmax sweep (cf. paper Fig. 5)")
    e = np.linspace(0.0, 0.05, 101)
    deltas = np.logspace(0, 7, 57)
    xi_of = sp.lambdify((laws.E0, laws.delta), laws.gamma(laws.E0).subs({
        laws.omega_n: 0.5, laws.xi_min: design.dvsmc.xi_min,
        laws.xi_max: design.dvsmc.xi_max}), "numpy")  # gamma / (2 omega_n) at omega_n = 1/2
    xi = xi_of(e[None, :], deltas[:, None])
    doc.figure(plots.save(plots.plot_damping_surface(e, deltas, xi, title="ξ(e, δ) = ξmin + "
                                                     "ξmax/(1 + δe²), e in m"),
                          out / "fig_damping_surface.png"),
               "Damping ratio over error and sensitivity factor (cf. paper Fig. 2), SI units")
    delta_res = {}
    for dl in delta_sweep:
        d = design.replace(dvsmc=replace(design.dvsmc, delta=dl))
        delta_res[dl] = {f"{s * 1e3:g}mm": _metrics(simulate(model, "dvsmc", s,
                                                             duration=t_step, design=d))
                         for s in (0.005, 0.05)}
    fig = plots.plot_lines(list(delta_sweep),
                           {f"{k} step": [delta_res[dl][k]["overshoot_m"] * 1e3
                                          for dl in delta_sweep] for k in ("5mm", "50mm")},
                           "δ [1/m²]", "overshoot [mm]", "DV-SMC overshoot against δ",
                           logx=True)
    doc.figure(plots.save(fig, out / "fig_delta_sensitivity.png"), "Sensitivity to δ")
    results["xi_max_sweep"] = {f"{k:g}": v for k, v in sweep.items()}
    results["delta_sweep"] = {f"{k:g}": v for k, v in delta_res.items()}
    tick("damping-ratio selection")

    # 8. Beyond the paper.
    extra = {}
    d1 = design.replace(smc=replace(design.smc, xi=1.0))
    extra["smc_xi_1"] = {f"{s * 1e3:g}mm": _metrics(simulate(model, "smc", s, duration=t_step,
                                                             design=d1)) for s in STEPS}
    for law in ("continuous", "sampled"):
        for c in ("smc", "dvsmc"):
            extra[f"{c}_{law}"] = {f"{s * 1e3:g}mm": _metrics(simulate(
                model, c, s, duration=t_step, design=design, law=law)) for s in STEPS}
    for c in ("smc", "dvsmc"):  # the law alone: true states instead of the ESO's estimates
        extra[f"{c}_true_states"] = {f"{s * 1e3:g}mm": _metrics(simulate(
            model, c, s, duration=t_step, design=design, estimates="true")) for s in STEPS}
    printed = simulate(model, "dvsmc", 0.05, duration=t_step, design=design, law="printed",
                       on_divergence="return")
    extra["printed_eq21"] = {"diverged": bool(printed.meta.get("diverged", False)),
                             "t_end_s": float(printed.time[-1]),
                             "max_abs_x_m": float(np.nanmax(np.abs(printed.x)))}
    results["beyond"] = extra
    tick("beyond the paper")

    # 9. Report.
    _comparison(doc, steps, sweep, track, extra, step_figs, track_figs)
    results["warnings"] = _warning_summary(caught or [])
    doc.paragraph(f"Warnings raised during the study: {len(results['warnings']) or 'none'}"
                  + ("." if not results["warnings"] else " (also in results.json):"))
    doc.bullets([f"{w['category']} (x{w['count']}): {w['message']}"
                 for w in results["warnings"]])
    results["wall_s"] = time.perf_counter() - tick.t0
    (out / "results.json").write_text(json.dumps(jsonable(results), indent=1))
    doc.write(out)
    tick(f"report written to {out}/report.md, report.html, results.json")
    return results


def _yn(ok: bool) -> str:
    return "reproduced" if ok else "not reproduced"


def _comparison(doc: Report, steps, sweep, track, extra, step_figs: Report | None = None,
                track_figs: Report | None = None) -> None:
    """The table that sets this run's numbers beside the published ones, row by row, each
    table followed by its figures."""
    doc.heading("5. This toolkit beside the paper")
    rows = []
    for s in STEPS:
        for c in CONTROLLERS:
            m = steps[s][c]
            p_os = PAPER["exp_overshoot_mm"][c][s]
            p_ts = PAPER["exp_settling_first_s"][c][s]
            rows.append([f"{s * 1e3:g} mm", LABELS[c], m["overshoot_m"] * 1e3, p_os,
                         PAPER["sim_overshoot_pct"].get(c, {}).get(s), m["overshoot_pct"],
                         m["settling_time_first_entry_s"], "> 1" if p_ts is None else p_ts,
                         m["settling_time_s"]])
    doc.table(["step", "controller", "overshoot [mm]", "paper exp. [mm] (Fig. 8)",
               "paper sim. [%] (Fig. 4)", "overshoot [%]", "settling first ±1 % [s]",
               "paper [s] (Fig. 9)", "settling last ±1 % [s]"], rows)
    doc.extend(step_figs or Report(""))
    dv_none = all(steps[s]["dvsmc"]["overshoot_pct"] < 0.5 for s in STEPS)
    dv_le_smc = all(steps[s]["dvsmc"]["overshoot_m"] <= steps[s]["smc"]["overshoot_m"] + 1e-6
                    for s in STEPS)
    smc_os = all(steps[s]["smc"]["overshoot_pct"] > 5.0 for s in STEPS)
    dv_faster = all(steps[s]["dvsmc"]["settling_time_first_entry_s"]
                    <= steps[s]["smc"]["settling_time_first_entry_s"] for s in STEPS)
    # Fig. 5: settling (the paper's first-entry definition) falls as xi_max grows.
    st = [sweep[x]["settling_time_first_entry_s"] for x in sorted(sweep)]
    fig5 = all(b <= a for a, b in zip(st, st[1:], strict=False)) and st[-1] < st[0]
    claims = [
        ["DV-SMC has no overshoot (< 0.5 %) on 5/15/50 mm", _yn(dv_none)],
        ["DV-SMC overshoot ≤ SMC (ξ = 0.707) on every step", _yn(dv_le_smc)],
        ["SMC (ξ = 0.707) overshoots > 5 % on every step (Fig. 4: 6.7–12 %)", _yn(smc_os)],
        ["DV-SMC settles first (first entry ±1 %) on every step (Fig. 9)", _yn(dv_faster)],
        ["larger ξmax settles faster, first entry ±1 % (Fig. 5: 0.8 s → 0.3 s)", _yn(fig5)],
    ]
    doc.table(["claim of the paper", "this run"], claims)
    doc.table(["tracking", "max |error| [mm] (paper's MAE)", "mean |error| [mm]",
               "MSE [mm²]"],
              [[LABELS[c], track[c]["max_abs_error_m"] * 1e3, track[c]["mae_m"] * 1e3,
                track[c]["mse_m2"] * 1e6] for c in CONTROLLERS])
    doc.extend(track_figs or Report(""))
    doc.paragraph(
        "Why results differ: the paper gives none of its PID gains, ωn, ε, φ, ESO gains or τ, "
        "and Table 1's Ks cannot be what it simulated; this run uses the toolkit's tuned "
        "default design (section 3) on the corrected model, sampled at 200 Hz with the 40 Hz "
        "feedback filter. The default ESO (bandwidth of the base polynomial, model-assisted) "
        "leaves one slow estimation-error pole (see `eha-design check`), which slows the "
        "final approach of SMC and DV-SMC alike and removes their overshoot here; with the "
        "true states instead of the estimates (section 6, 'true states' rows) both overshoot "
        "and the DV surface's advantage can be judged on the law alone.")
    doc.heading("6. Beyond the paper")
    brow = []
    for key, label in (("smc_xi_1", "SMC ξ = 1"), ("smc_continuous", "SMC, continuous law"),
                       ("smc_sampled", "SMC, sampled-data law"),
                       ("dvsmc_continuous", "DV-SMC, continuous law"),
                       ("dvsmc_sampled", "DV-SMC, sampled-data law"),
                       ("smc_true_states", "SMC, true states (no ESO)"),
                       ("dvsmc_true_states", "DV-SMC, true states (no ESO)")):
        brow.append([label] + [f"{extra[key][f'{s * 1e3:g}mm']['overshoot_m'] * 1e3:.3f} / "
                               f"{fmt(extra[key][f'{s * 1e3:g}mm']['settling_time_s'])}"
                               for s in STEPS])
    doc.table(["variant"] + [f"{s * 1e3:g} mm: overshoot [mm] / settling [s]" for s in STEPS],
              brow)
    p = extra["printed_eq21"]
    doc.paragraph(
        f"The literal printed Eq. 21 (DV-SMC, 50 mm): the run "
        f"{'diverged' if p['diverged'] else 'did not diverge'} (stopped at t = "
        f"{p['t_end_s']:.3f} s, max |x| = {p['max_abs_x_m'] * 1e3:.1f} mm): its sign slips "
        "push σ away from the surface (errata, section 2).")
    doc.paragraph(
        "The unit of δ: with e in metres the paper's δ = 1 leaves ξ at ξmin + ξmax throughout a "
        "5–50 mm step (δe² ≤ 0.0025); δ = 1 with e in millimetres is δ = 1e6 1/m² in SI. "
        "The δ sweep above runs both.")

"""The paper study: the whole design flow on one model, compared with the published results.

:func:`reproduce` (the ``eha-design reproduce`` command) derives the reduced form and the errata,
runs the plausibility and stability checks, simulates PID (the paper's 1-DOF three-loop PID:
position PI at PM 70 deg, :func:`eha_design.tuning.defaults.paper_design`), SMC (xi = 0.707)
and DV-SMC on the paper's 5, 15 and 50 mm steps under 5 kN and on sinusoidal tracking at
200 Hz with the 40 Hz feedback filter, sweeps xi_max (Fig. 5) and delta (Fig. 2), goes past
the paper (SMC with xi = 1, the continuous vs the sampled-data-aware law, the literal printed
Eq. 21, the unit of delta, and the toolkit's default controllers: the 2-DOF PID baseline and
the cascade SMC / DV-SMC) and writes ``report.md``, ``report.html``, ``results.json`` and the
figures.

Every number in the report is computed in the run, except those in the columns labelled
"paper", which are the published values (docs/equations.md §8) and are kept in :data:`PAPER`.

On ``wang2021`` the steps are the paper's 5/15/50 mm; on any other model they are 5/15/50 % of
its stroke (:func:`steps_for`), with horizons from its rated bandwidth and command speed
(:func:`eha_design.verify.closed_loop.run_horizon`), the sine scaled the same way. Every run
is recorded with what went wrong in it (end stop, divergence, ∞ settling, limit cycle at the
current or voltage limit): those appear in the report, and a claim reads "reproduced" only
when all its runs settled inside the stroke (otherwise "failed" or "not applicable", with the
reason, :func:`claim_verdict`).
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
from ..errors import ParameterError
from ..model.derived import derived_quantities, plausibility
from ..model.params import DEFAULT_MODEL, Model, load_model
from ..model.plant import reduced_form
from ..sanitize import markdown_text
from ..sim import plots
from ..sim.references import Sine
from ..sim.results import jsonable
from ..sim.run import recording_end_stops, simulate
from ..tuning.defaults import paper_design
from ..tuning.resolve import design_for
from ..verify import errata
from ..verify.checks import check_design
from .paper import PAPER
from .report import Report, fmt

__all__ = [
    "CONTROLLERS",
    "PAPER_MODEL",
    "SINE_FRACTIONS",
    "STROKE_FRACTIONS",
    "Runs",
    "claim_verdict",
    "model_phrase",
    "steps_for",
    "DELTA_SWEEP",
    "LABELS",
    "SINE",
    "SINE_START_FRACTION",
    "STEPS",
    "XI_MAX_SWEEP",
    "reproduce",
]

#: Step sizes of the paper [m].
STEPS = (0.005, 0.015, 0.05)
#: The paper's three controllers, in its order.
CONTROLLERS = (Controller.PID.value, Controller.SMC.value, Controller.DVSMC.value)
#: "PID" is the paper's 1-DOF three-loop PID (position PI at PM 70 deg, ``paper_design``); the
#: toolkit's default 2-DOF PID baseline runs beside it in section 8 ("pid_2dof").
LABELS = {"pid": "PID 1-DOF (3 loops)", "smc": "SMC ξ=0.707", "dvsmc": "DV-SMC"}
XI_MAX_SWEEP = (0.5, 0.65, 0.8, 0.9, 1.0)
DELTA_SWEEP = (1.0, 1e2, 1e3, 1e4, 1e5, 1e6)
#: Sinusoidal tracking: 20 mm amplitude at 0.5 Hz (the paper gives no values).
SINE = (0.02, 0.5)
#: The sine starts from rest at this fraction of the stroke (5 mm on the paper's 0.1 m), so its
#: trough keeps off the retracted end stop by more than a tracking error (from rest at 0 the
#: trough touched the stop and PID's lag pushed the piston past it).
SINE_START_FRACTION = 0.05
#: The model the paper's absolute steps and published numbers belong to.
PAPER_MODEL = "wang2021"
#: Steps on any other model, fractions of its stroke (the paper's 5/15/50 mm on a 0.1 m stroke).
STROKE_FRACTIONS = (0.05, 0.15, 0.5)
#: Sine on any other model: amplitude as a fraction of the stroke, frequency of the rated
#: bandwidth (the paper's 20 mm, 0.5 Hz on a 0.1 m, 5 Hz actuator).
SINE_FRACTIONS = (0.2, 0.1)


def steps_for(model: Model) -> tuple[float, ...]:
    """The study's steps [m]: the paper's 5/15/50 mm on ``wang2021``, else 5/15/50 % of the
    stroke (the paper's absolute steps are the whole stroke of a 50 mm actuator).

    Examples
    --------
    >>> steps_for(load_model("wang2021"))
    (0.005, 0.015, 0.05)
    """
    if model.name == PAPER_MODEL:
        return STEPS
    return tuple(f * model.cylinder.stroke for f in STROKE_FRACTIONS)


def model_phrase(model: Model) -> str:
    """How the report names the model: "corrected" only for the corrected paper model."""
    if model.name == PAPER_MODEL:
        return "the corrected model (Table 1 with Ks replaced, models/wang2021.toml)"
    if model.name == "wang2021_as_printed":
        return "the model as printed (Table 1's Ks = 8e8 N/m, not corrected)"
    return f"the model '{markdown_text(model.name)}'"  # model text: shown, never markup


def _key(s: float) -> str:
    return f"{s * 1e3:g}mm"


def _label(model: Model, s: float) -> str:
    if model.name == PAPER_MODEL:
        return f"{s * 1e3:g} mm"
    return f"{100 * s / model.cylinder.stroke:g} % ({s * 1e3:.3g} mm)"


class Runs:
    """Every simulation of the study and what went wrong in it.

    :meth:`run` simulates with ``on_divergence="return"`` (a diverging run is reported, not
    raised), records the end-stop warnings instead of silencing them, and keeps a status per
    run: ``diverged`` (time or None), ``end_stops`` (events), ``settling_time_s`` and
    ``limit_cycle`` (for steps: at the current or voltage limit in the last third of the run),
    and ``expected`` (why the run is expected to diverge, or None: such a run that diverges
    is listed in section 7 as expected, not as a problem).
    """

    def __init__(self, model: Model):
        self.model = model
        self.status: dict[str, dict] = {}

    def run(self, label: str, controller: str, reference, *, step: bool = True,
            expected: str | None = None, **kw):
        with recording_end_stops() as notes:
            res = simulate(self.model, controller, reference, on_divergence="return", **kw)
        st = {"label": label, "diverged": (res.meta["diverged"]["t"]
                                           if res.meta.get("diverged") else None),
              "end_stops": [e for e in res.events if e["kind"] == "end_stop"],
              "warnings": notes,
              "limit_cycle": False, "settling_time_s": None, "step": step,
              "expected": expected}
        if step and len(res.time) > 1:
            tail = res.time >= res.time[-1] - (res.time[-1] - res.time[0]) / 3
            st["limit_cycle"] = bool(np.any(res.flags["current_limited"][tail])
                                     or np.any(res.flags["voltage_saturated"][tail]))
        m = _metrics(res)
        st["settling_time_s"] = m.get("settling_time_s")
        self.status[label] = st
        return res, m

    def problems(self) -> list[dict]:
        """The runs that diverged, left the stroke, did not settle or end in a limit cycle
        (except a run expected to diverge that did: :meth:`expected_divergences`)."""
        return [st for st in self.status.values() if _problem([st]) is not None
                and st not in self.expected_divergences()]

    def expected_divergences(self) -> list[dict]:
        """The runs expected to diverge (``expected``) that did."""
        return [st for st in self.status.values()
                if st.get("expected") and st["diverged"] is not None]


def _problem(statuses) -> str | None:
    """Why runs cannot support a claim (None: they can). Order: divergence, end stop, limit
    cycle (failures of the run), then ∞ settling (the claim cannot be judged)."""
    for what, test in (("failed: divergence", lambda st: st.get("diverged") is not None),
                       ("failed: end stop", lambda st: bool(st.get("end_stops"))),
                       ("failed: limit cycle at the current/voltage limit",
                        lambda st: bool(st.get("limit_cycle"))),
                       ("not applicable: ∞ settling", lambda st: st.get("step", True) and not (
                           st.get("settling_time_s") is not None
                           and math.isfinite(st["settling_time_s"])))):
        bad = [st["label"] for st in statuses if test(st)]
        if bad:
            return f"{what} ({', '.join(bad)})"
    return None


def claim_verdict(holds: bool, statuses) -> str:
    """"reproduced" / "not reproduced" if every run in ``statuses`` settled inside the stroke
    with finite numbers, else the reason it cannot be judged (:func:`_problem`). ``holds``:
    the claim's truth, or a callable giving it (called only when the runs can be judged).

    Examples
    --------
    >>> claim_verdict(True, [{"label": "a", "settling_time_s": math.inf}])
    'not applicable: ∞ settling (a)'
    >>> claim_verdict(True, [{"label": "a", "settling_time_s": 0.5}])
    'reproduced'
    """
    why = _problem(statuses)
    if why is not None:
        return why
    ok = holds() if callable(holds) else holds  # evaluated only on numbers that exist
    return "reproduced" if ok else "not reproduced"



class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.k, self.total, self.enabled, self.t0 = 0, total, enabled, time.perf_counter()

    def __call__(self, what: str) -> None:
        self.k += 1
        if self.enabled:
            print(f"[{self.k}/{self.total}] {what} ({time.perf_counter() - self.t0:.1f} s)",
                  flush=True)


_NO_METRICS = {"overshoot_m": None, "overshoot_pct": None, "settling_time_s": math.inf,
               "settling_time_first_entry_s": math.inf, "rise_time_s": math.inf,
               "mae_m": None, "mse_m2": None}


def _metrics(res) -> dict:
    try:
        m = res.metrics().to_dict()
    except ParameterError:  # diverged within a sample or two: nothing to measure
        return dict(_NO_METRICS)
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in m.items()}


def _mm(v):
    """m -> mm, None kept (a number that could not be measured)."""
    return None if v is None else v * 1e3


def _drawable(runs: dict) -> dict:
    """The runs a plot can draw: a run that diverged at its first sample has no curve (it is
    listed in section 7)."""
    return {k: r for k, r in runs.items() if len(r.time) > 1}


def _figure(doc: Report, runs: dict, make, path: Path, caption: str) -> None:
    """``make(drawable runs)`` saved to ``path`` with ``caption``; a note if none is drawable."""
    ok = _drawable(runs)
    if not ok:
        doc.paragraph(f"({caption}: no figure, every run diverged at its first sample; "
                      "section 7)")
        return
    doc.figure(plots.save(make(ok), path), caption)


def _plot_value(v):
    """Bars/lines: an unmeasured or infinite value is drawn as missing."""
    return math.nan if v is None or not math.isfinite(v) else v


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
    # Recorded, not silenced: every warning of the runs goes into the report and results.json
    # (end stops per run, in section 7, through Runs).
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = _reproduce(model, out, quick, progress, caught)
    bad = results["problems"]
    if bad:
        warnings.warn(f"reproduce on {model.name}: {len(bad)} run(s) diverged, left the stroke, "
                      f"did not settle or ended in a limit cycle (listed in {out}/report.md, "
                      "section 7)", UserWarning, stacklevel=2)
    return results


def _warning_summary(caught: list) -> list[dict]:
    """The recorded warnings, one entry per (category, message) with its count."""
    counts: dict[tuple[str, str], int] = {}
    for w in caught:
        key = (w.category.__name__, str(w.message))
        counts[key] = counts.get(key, 0) + 1
    return [{"category": c, "message": m, "count": n} for (c, m), n in counts.items()]


def _horizons(model: Model, quick: bool) -> tuple[float, float]:
    """Step and sine run lengths [s]: the paper's 2 s / 4 s (quick 1.2 / 2) on wang2021; on
    any other model the verification horizon of its largest step
    (:func:`~eha_design.verify.closed_loop.run_horizon`: travel at the command speed and
    settling at a twentieth of the rated bandwidth, x1.5; quick: the settle-by time alone) and
    two periods of its sine."""
    if model.name == PAPER_MODEL:
        return (1.2, 2.0) if quick else (2.0, 4.0)
    from ..verify.closed_loop import run_horizon

    settle, full = run_horizon(model, STROKE_FRACTIONS[-1])
    t_sine = 2.0 / (SINE_FRACTIONS[1] * model.ratings.bandwidth_hz)
    return (settle, t_sine) if quick else (full, 2 * t_sine)


def _reproduce(model: Model, out: Path, quick: bool, progress: bool,
               caught: list | None = None) -> dict:
    t_step, t_sine = _horizons(model, quick)
    STEPS_M = steps_for(model)
    big, small = STEPS_M[-1], STEPS_M[0]
    runs_log = Runs(model)
    xi_sweep = XI_MAX_SWEEP[::2] if quick else XI_MAX_SWEEP
    delta_sweep = DELTA_SWEEP[::2] if quick else DELTA_SWEEP
    tick = _Progress(9, progress)
    results: dict = {"model": model.name, "quick": quick, "steps_m": list(STEPS_M),
                     "step_duration_s": t_step, "sine_duration_s": t_sine}
    doc = Report("eha_design: reproducing Wang et al. (2021) on model "
                 f"'{markdown_text(model.name)}'")
    doc.paragraph("Every number below was computed by `eha-design reproduce` in this run; the "
                  "columns headed 'paper' hold the published values (Actuators 2021, 10, 3). "
                  "SI units; positions in the tables in mm where stated.")
    doc.paragraph(f"Model: {model_phrase(model)}. Steps: "
                  + ", ".join(_label(model, s) for s in STEPS_M)
                  + (" (the paper's)" if model.name == PAPER_MODEL else
                     " (5/15/50 % of the stroke; the paper's 5/15/50 mm belong to its rig)")
                  + f", {t_step:.3g} s runs.")

    # 1. Model and plausibility.
    findings = plausibility(model)
    results["derived"] = derived_quantities(model).to_dict()
    results["findings"] = [f.to_dict() for f in findings]
    doc.heading("1. Model and plausibility")
    doc.paragraph(f"Model source: {markdown_text(model.source)}.")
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

    # 3. Design and stability checks. The paper's controllers run as the paper ran them (the
    # continuous laws with the ESO, paper_design); the toolkit's default cascade controllers
    # run beside them (section 6).
    default = design_for(model)
    design = paper_design(model) if default.law == "cascade" else default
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
    for s in STEPS_M:
        runs[s], steps[s] = {}, {}
        for c in CONTROLLERS:
            runs[s][c], steps[s][c] = runs_log.run(f"{LABELS[c]}, {_label(model, s)} step", c, s,
                                                   duration=t_step, design=design)
        _figure(step_figs, {LABELS[c]: r for c, r in runs[s].items()},
                lambda d, s=s: plots.plot_step_comparison(
                    d, title=f"{_label(model, s)} step under {model.load.force:g} N, 200 Hz",
                    zoom=True), out / f"fig_step_{s * 1e3:g}mm.png",
                f"Response to a {_label(model, s)} step (cf. paper Figs. 4 and 7)")
    _figure(step_figs, {LABELS[c]: r for c, r in runs[big].items()},
            lambda d: plots.plot_response(d, signals=("x", "omega", "i", "voltage"),
                                          title=f"{_label(model, big)} step: position, motor "
                                          "speed, current, voltage"),
            out / f"fig_control_{big * 1e3:g}mm.png",
            f"Control signals on the {_label(model, big)} step (cf. paper Fig. 10)")
    results["steps"] = {_key(s): v for s, v in steps.items()}
    tick("step responses")

    # 5. Sinusoidal tracking (Figs. 11, 12).
    amp, freq = SINE if model.name == PAPER_MODEL else (
        SINE_FRACTIONS[0] * model.cylinder.stroke,
        SINE_FRACTIONS[1] * model.ratings.bandwidth_hz)
    sine = Sine(amp, freq)
    x0_sine = SINE_START_FRACTION * model.cylinder.stroke
    track = {}
    sine_runs = {}
    for c in CONTROLLERS:
        r, m = runs_log.run(f"{LABELS[c]}, sine", c, sine, step=False, duration=t_sine,
                            design=design, x0=x0_sine)
        m["max_abs_error_m"] = float(np.max(np.abs(r.x - r.reference)))
        track[c], sine_runs[LABELS[c]] = m, r
    _figure(track_figs, sine_runs,
            lambda d: plots.plot_response(d, signals=("x", "voltage"), title="Sinusoidal "
                                          f"tracking: {amp * 1e3:.3g} mm at {freq:g} Hz from "
                                          f"rest at {x0_sine * 1e3:.3g} mm"),
            out / "fig_sine.png", "Sinusoidal tracking (cf. paper Fig. 11)")
    fig = plots.plot_bars({"max |error| (paper's 'MAE')": {
        LABELS[c]: _plot_value(_mm(track[c]["max_abs_error_m"])) for c in CONTROLLERS},
        "mean |error|": {LABELS[c]: _plot_value(_mm(track[c]["mae_m"])) for c in CONTROLLERS}},
        "tracking error [mm]", "Sinusoidal tracking errors (cf. paper Fig. 12)")
    track_figs.figure(plots.save(fig, out / "fig_tracking_errors.png"),
                      "Tracking errors: the paper's MAE is the maximum absolute error")
    results["tracking"] = track
    results["sine"] = {"amplitude_m": amp, "frequency_hz": freq, "start_m": x0_sine}
    tick("sinusoidal tracking")

    # 6. Bar charts (Figs. 8, 9).
    cats = [_label(model, s) for s in STEPS_M]

    def bars(key, scale=1.0):
        return {LABELS[c]: {cat: _plot_value(None if steps[s][c][key] is None
                                             else steps[s][c][key] * scale)
                            for cat, s in zip(cats, STEPS_M, strict=True)} for c in CONTROLLERS}

    step_figs.figure(plots.save(plots.plot_bars(bars("overshoot_m", 1e3), "overshoot [mm]",
                                                "Overshoot (cf. Fig. 8)"),
                                out / "fig_overshoot.png"), "Overshoot per controller and step")
    step_figs.figure(plots.save(plots.plot_bars(bars("settling_time_first_entry_s"),
                                                "settling time [s]",
                                                "Settling, first entry into ±1 % (paper's, "
                                                "Fig. 9)"),
                                out / "fig_settling_first.png"),
                     "Settling time, first entry ±1 % (a missing bar: never settled)")
    step_figs.figure(plots.save(plots.plot_bars(bars("settling_time_s"), "settling time [s]",
                                                "Settling, last entry into ±1 % (usual "
                                                "definition)"),
                                out / "fig_settling_last.png"),
                     "Settling time, last entry ±1 % (a missing bar: never settled)")
    tick("bar charts")

    # 7. Damping-ratio selection: xi_max sweep (Fig. 5), xi(e, delta) (Fig. 2), delta.
    sweep = {}
    sweep_runs = {}
    for xm in xi_sweep:
        d = design.replace(dvsmc=replace(design.dvsmc, xi_min=0.0, xi_max=xm))
        r, sweep[xm] = runs_log.run(f"DV-SMC ξmin = 0, ξmax = {xm:g}, {_label(model, big)} step",
                                    "dvsmc", big, duration=t_step, design=d)
        sweep_runs[f"ξmax = {xm:g}"] = r
    doc.heading("4. Damping-ratio selection")
    _figure(doc, sweep_runs,
            lambda d: plots.plot_step_comparison(d, title="DV-SMC, ξmin = 0, "
                                                 f"{_label(model, big)} step", zoom=True),
            out / "fig_xi_max_sweep.png", "ξmax sweep (cf. paper Fig. 5)")
    e = np.linspace(0.0, big, 101)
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
        delta_res[dl] = {_key(s): runs_log.run(f"DV-SMC δ = {dl:g}, {_label(model, s)} step",
                                               "dvsmc", s, duration=t_step, design=d)[1]
                         for s in (small, big)}
    fig = plots.plot_lines(list(delta_sweep),
                           {f"{_label(model, s)} step": [
                               _plot_value(_mm(delta_res[dl][_key(s)]["overshoot_m"]))
                               for dl in delta_sweep] for s in (small, big)},
                           "δ [1/m²]", "overshoot [mm]", "DV-SMC overshoot against δ",
                           logx=True)
    doc.figure(plots.save(fig, out / "fig_delta_sensitivity.png"), "Sensitivity to δ")
    results["xi_max_sweep"] = {f"{k:g}": v for k, v in sweep.items()}
    results["delta_sweep"] = {f"{k:g}": v for k, v in delta_res.items()}
    tick("damping-ratio selection")

    # 8. Beyond the paper.
    extra = {}
    d1 = design.replace(smc=replace(design.smc, xi=1.0))
    extra["smc_xi_1"] = {_key(s): runs_log.run(f"SMC ξ = 1, {_label(model, s)} step", "smc", s,
                                               duration=t_step, design=d1)[1] for s in STEPS_M}
    for law in ("continuous", "sampled"):
        for c in ("smc", "dvsmc"):
            extra[f"{c}_{law}"] = {_key(s): runs_log.run(
                f"{LABELS[c]} {law} law, {_label(model, s)} step", c, s, duration=t_step,
                design=design, law=law)[1] for s in STEPS_M}
    if default.law == "cascade":  # the toolkit's default controllers on the same scenarios
        extra["pid_2dof"] = {_key(s): runs_log.run(
            f"PID 2-DOF (default design), {_label(model, s)} step", "pid", s, duration=t_step,
            design=default)[1] for s in STEPS_M}
        for c in ("smc", "dvsmc"):
            extra[f"{c}_cascade"] = {_key(s): runs_log.run(
                f"{LABELS[c]} cascade law (default design), {_label(model, s)} step", c, s,
                duration=t_step, design=default)[1] for s in STEPS_M}
        # the paper's comparison on the cascade law: DV-SMC against SMC with xi = 0.707
        d707 = default.replace(smc=replace(default.smc, xi=0.707))
        extra["smc707_cascade"] = {_key(s): runs_log.run(
            f"SMC ξ = 0.707 cascade law (default design otherwise), {_label(model, s)} step",
            "smc", s, duration=t_step, design=d707)[1] for s in STEPS_M}
    for c in ("smc", "dvsmc"):  # the law alone: true states instead of the ESO's estimates
        extra[f"{c}_true_states"] = {_key(s): runs_log.run(
            f"{LABELS[c]} true states, {_label(model, s)} step", c, s, duration=t_step,
            design=design, estimates="true")[1] for s in STEPS_M}
    printed, _ = runs_log.run(f"DV-SMC printed Eq. 21, {_label(model, big)} step", "dvsmc", big,
                              duration=t_step, design=design, law="printed",
                              expected="the printed Eq. 21's sign slips (errata, section 2)")
    extra["printed_eq21"] = {"diverged": bool(printed.meta.get("diverged", False)),
                             "t_end_s": float(printed.time[-1]),
                             "max_abs_x_m": float(np.nanmax(np.abs(printed.x)))}
    results["beyond"] = extra
    tick("beyond the paper")

    # 9. Report.
    _comparison(doc, steps, sweep, track, extra, status=runs_log.status, model=model,
                step_figs=step_figs, track_figs=track_figs)
    problems = runs_log.problems()
    results["problems"] = problems
    expected = runs_log.expected_divergences()
    results["expected_divergences"] = expected
    results["runs"] = runs_log.status
    doc.heading("7. Runs that diverged, left the stroke, did not settle or ended in a limit "
                "cycle")
    if problems:
        doc.table(["run", "what", "detail"],
                  [[st["label"], _problem([st]).split(" (")[0], "; ".join(
                      ([f"diverged at t = {st['diverged']:.4g} s"] if st["diverged"] is not None
                       else []) + st["warnings"][:1]
                      + ([f"settling time {fmt(st['settling_time_s'])} s"]
                         if st.get("step") and st["diverged"] is None and not st["warnings"]
                         else []))] for st in problems])
    else:
        n_other = len(runs_log.status) - len(expected)
        doc.paragraph(f"None: {'the other' if expected else 'all'} {n_other} runs stayed in the "
                      "stroke, finite, and every step settled off the limits.")
    if expected:
        doc.paragraph("Expected to diverge, and did: " + "; ".join(
            f"{st['label']} (at t = {st['diverged']:.4g} s: {st['expected']})"
            for st in expected) + ".")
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


def _comparison(doc: Report, steps, sweep, track, extra, *, status=None, model=None,
                step_figs: Report | None = None, track_figs: Report | None = None) -> None:
    """The table that sets this run's numbers beside the published ones, row by row, the
    verdict on each claim (:func:`claim_verdict`; ``status``: :attr:`Runs.status`) and the
    tracking table, each table followed by its figures (``step_figs``, ``track_figs``)."""
    doc.heading("5. This toolkit beside the paper")
    paper = model is None or model.name == PAPER_MODEL
    steps_m = sorted(steps)
    big = steps_m[-1]

    def label(s):
        return f"{s * 1e3:g} mm" if model is None else _label(model, s)

    def st(run_label, m):
        if status is not None and run_label in status:
            return status[run_label]
        return {"label": run_label, "settling_time_s": m.get("settling_time_s")}

    rows = []
    for s in steps_m:
        for c in CONTROLLERS:
            m = steps[s][c]
            p_os = PAPER["exp_overshoot_mm"][c].get(s) if paper else None
            p_ts = PAPER["exp_settling_first_s"][c].get(s, "–") if paper else "–"
            rows.append([label(s), LABELS[c], _mm(m["overshoot_m"]), p_os,
                         PAPER["sim_overshoot_pct"].get(c, {}).get(s) if paper else None,
                         m["overshoot_pct"], m["settling_time_first_entry_s"],
                         "> 1" if p_ts is None else p_ts, m["settling_time_s"]])
    doc.table(["step", "controller", "overshoot [mm]", "paper exp. [mm] (Fig. 8)",
               "paper sim. [%] (Fig. 4)", "overshoot [%]", "settling first ±1 % [s]",
               "paper [s] (Fig. 9)", "settling last ±1 % [s]"], rows)
    if step_figs is not None:
        doc.extend(step_figs)

    def of(*cs):
        return [st(f"{LABELS[c]}, {label(s)} step", steps[s][c]) for s in steps_m for c in cs]

    sweep_st = [st(f"DV-SMC ξmin = 0, ξmax = {x:g}, {label(big)} step", sweep[x])
                for x in sorted(sweep)]

    def fig5():
        # Fig. 5: settling (the paper's first-entry definition) falls as xi_max grows.
        t = [sweep[x]["settling_time_first_entry_s"] for x in sorted(sweep)]
        return all(b <= a for a, b in zip(t, t[1:], strict=False)) and t[-1] < t[0]

    where = "5/15/50 mm" if paper else "5/15/50 % of the stroke"
    claims = [
        [f"DV-SMC has no overshoot (< 0.5 %) on {where}", claim_verdict(
            lambda: all(steps[s]["dvsmc"]["overshoot_pct"] < 0.5 for s in steps_m),
            of("dvsmc"))],
        ["DV-SMC overshoot ≤ SMC (ξ = 0.707) on every step", claim_verdict(
            lambda: all(steps[s]["dvsmc"]["overshoot_m"] <= steps[s]["smc"]["overshoot_m"]
                        + 1e-6 for s in steps_m), of("dvsmc", "smc"))],
        ["SMC (ξ = 0.707) overshoots > 5 % on every step (Fig. 4: 6.7–12 %)", claim_verdict(
            lambda: all(steps[s]["smc"]["overshoot_pct"] > 5.0 for s in steps_m), of("smc"))],
        ["DV-SMC settles first (first entry ±1 %) on every step (Fig. 9)", claim_verdict(
            lambda: all(steps[s]["dvsmc"]["settling_time_first_entry_s"]
                        <= steps[s]["smc"]["settling_time_first_entry_s"] for s in steps_m),
            of("dvsmc", "smc"))],
        ["larger ξmax settles faster, first entry ±1 % (Fig. 5: 0.8 s → 0.3 s)",
         claim_verdict(fig5, sweep_st)],
    ]
    doc.table(["claim of the paper", "this run"], claims)
    doc.paragraph("A claim reads 'reproduced' or 'not reproduced' only when every run it rests "
                  "on stayed in the stroke, did not diverge, settled and ended off the limits; "
                  "otherwise it reads 'failed' or 'not applicable' with the reason and the "
                  "runs (section 7).")
    doc.table(["tracking", "max |error| [mm] (paper's MAE)", "mean |error| [mm]",
               "MSE [mm²]"],
              [[LABELS[c], _mm(track[c]["max_abs_error_m"]), _mm(track[c]["mae_m"]),
                None if track[c]["mse_m2"] is None else track[c]["mse_m2"] * 1e6]
               for c in CONTROLLERS])
    if track_figs is not None:
        doc.extend(track_figs)
    doc.paragraph(
        "Why results differ: the paper gives none of its PID gains, ωn, ε, φ, ESO gains or τ, "
        "and Table 1's Ks cannot be what it simulated; this run uses the toolkit's tuned "
        f"default design (section 3) on {model_phrase(model) if model else 'the model'}, "
        "sampled at 200 Hz with the 40 Hz "
        "feedback filter. The default ESO (bandwidth of the base polynomial, model-assisted) "
        "leaves one slow estimation-error pole (see `eha-design check`), which slows the "
        "final approach of SMC and DV-SMC alike and removes their overshoot here; with the "
        "true states instead of the estimates (section 6, 'true states' rows) both overshoot "
        "and the DV surface's advantage can be judged on the law alone.")
    doc.heading("6. Beyond the paper")
    brow = []
    for key, name in (("smc_xi_1", "SMC ξ = 1"), ("smc_continuous", "SMC, continuous law"),
                       ("smc_sampled", "SMC, sampled-data law"),
                       ("dvsmc_continuous", "DV-SMC, continuous law"),
                       ("dvsmc_sampled", "DV-SMC, sampled-data law"),
                       ("smc_true_states", "SMC, true states (no ESO)"),
                       ("dvsmc_true_states", "DV-SMC, true states (no ESO)"),
                       ("pid_2dof", "PID 2-DOF, 3 loops (default design)"),
                       ("smc_cascade", "SMC ξ = 1, cascade law + Kalman (default design)"),
                       ("smc707_cascade", "SMC ξ = 0.707, cascade law + Kalman"),
                       ("dvsmc_cascade", "DV-SMC, cascade law + Kalman (default design)")):
        if key not in extra:
            continue
        brow.append([name] + [f"{fmt(_mm(extra[key][_key(s)]['overshoot_m']))} / "
                              f"{fmt(extra[key][_key(s)]['settling_time_s'])}"
                              for s in steps_m])
    doc.table(["variant"] + [f"{label(s)}: overshoot [mm] / settling [s]" for s in steps_m],
              brow)
    p = extra["printed_eq21"]
    doc.paragraph(
        f"The literal printed Eq. 21 (DV-SMC, {label(big)}): the run "
        f"{'diverged' if p['diverged'] else 'did not diverge'} (stopped at t = "
        f"{p['t_end_s']:.3f} s, max |x| = {p['max_abs_x_m'] * 1e3:.1f} mm): its sign slips "
        "push σ away from the surface (errata, section 2).")
    doc.paragraph(
        "The unit of δ: with e in metres the paper's δ = 1 leaves ξ at ξmin + ξmax throughout a "
        "5–50 mm step (δe² ≤ 0.0025); δ = 1 with e in millimetres is δ = 1e6 1/m² in SI. "
        "The δ sweep above runs both.")

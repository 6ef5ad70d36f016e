"""Every controller on every shipped model: steps, sine tracking and a load step.

For each model in ``models/`` (a model whose steps are physically unreachable, such as
``wang2021_as_printed``, is skipped with the plausibility finding that says why), each
controller of ``--controllers`` with its default design (:func:`eha_design.controller.design.
design_for`) runs the scenarios of ``benchmarks/scenarios.py`` (steps of 5/15/50 % of the
stroke, a sine of 10 % of the stroke at half the rated peak speed, a +50 % load step while
holding; horizons from the model's time scales, rules stated there). Metrics come from
:meth:`eha_design.sim.results.SimResult.metrics` and :mod:`eha_design.sim.metrics`.

Per run: overshoot [%], settling time (last entry into ±1 % of the step) [s], final error (last
sample) [% of the step], at-limit-at-end (current limit, voltage saturation or speed limit in
any of the last ``END_SAMPLES`` samples), sine max |error| [mm], load-step peak deviation [mm]
and recovery (last entry into ±10 % of the peak deviation) [s].

"ok" for a controller on a model: every step ends within 0.5 % of the target, settles with at
most 0.5 % overshoot, and is not at a limit at the end. The last line::

    models=N pid_ok=N smc_ok=N dvsmc_ok=N worst_settle_vs_pid=X worst_sine_vs_pid=X
    worst_load_vs_pid=X

(one ``{controller}_ok`` per controller; ratios of ``--candidate`` over ``--baseline``, worst
over models: the largest settling-time ratio over the three steps, the sine max-error ratio,
the load-step peak-deviation ratio; ``inf`` when the candidate does not settle).

    python benchmarks/bench_controllers.py [--models a,b] [--controllers pid,smc,dvsmc]
        [--baseline pid] [--candidate dvsmc] [--json FILE] [--retraction]
        [--computation-delay FRACTION]

``--retraction`` adds the steps mirrored (from rest at the stroke's far end, down by 5/15/50 %
of the stroke: the load aids them) and a line of their own after the last one, ``retraction:
pid_ok=N smc_ok=N dvsmc_ok=N worst_settle_vs_pid=X`` (the same "ok" rule), so that the line
above stays comparable. ``--computation-delay F`` re-derives every design for a command that
reaches the drive ``F`` of a sample after the sample instant (docs/controllers.md, "The
computation delay").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scenarios import design_at_delay, scenarios  # noqa: E402

from eha_design.model.derived import plausibility  # noqa: E402
from eha_design.model.params import MODELS_DIR, load_model  # noqa: E402
from eha_design.sim.metrics import (  # noqa: E402
    peak_abs,
    settling_time_last_entry,
    tracking_metrics,
)
from eha_design.sim.results import jsonable  # noqa: E402
from eha_design.sim.run import simulate  # noqa: E402

#: "ok" thresholds (issue 10): final error and overshoot as fractions of the step.
FINAL_ERROR_OK, OVERSHOOT_OK = 0.005, 0.005
#: Samples at the end checked for an active drive limit (50 ms at 200 Hz).
END_SAMPLES = 10
#: Load-step recovery band: a fraction of the peak deviation.
RECOVERY_BAND = 0.1
LIMIT_FLAGS = ("current_limited", "voltage_saturated", "speed_limited")
#: Findings that make every step of a model physically unreachable.
UNREACHABLE = ("stroke_unreachable", "step_unreachable")


def at_limit_at_end(res) -> bool:
    """Whether a drive limit is active in any of the last END_SAMPLES samples."""
    return bool(any(res.flags[f][-END_SAMPLES:].any() for f in LIMIT_FLAGS))


def run_scenario(model, design, controller: str, sc) -> dict:
    """One scenario's metrics (SI units; lengths also in mm / % for the table)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(model, controller, sc.reference, sc.duration, design,
                       on_divergence="return", **sc.options)
    out = {"scenario": sc.name, "kind": sc.kind, "duration_s": sc.duration,
           "diverged": bool(res.meta.get("diverged")),
           "left_stroke": bool(res.flags["outside_stroke"].any()),
           "warnings": sorted({type(w.message).__name__ for w in caught}),
           "at_limit_at_end": at_limit_at_end(res), "n_sub": res.meta["n_sub"]}
    if sc.kind in ("step", "retraction"):
        m = res.metrics(step=True, ss_window_s=0.0)
        size = sc.step_m or sc.target
        final = abs(m.steady_state_error_m) / size if not out["diverged"] else math.inf
        out.update(overshoot_pct=m.overshoot_pct, settling_time_s=m.settling_time_s,
                   final_error_pct=100 * final)
        out["ok"] = bool(final <= FINAL_ERROR_OK and math.isfinite(m.settling_time_s)
                         and m.overshoot_pct <= 100 * OVERSHOOT_OK
                         and not out["at_limit_at_end"] and not out["diverged"])
    elif sc.kind == "sine":
        out["sine_max_error_m"] = tracking_metrics(res.time, res.x, res.reference).max_error_m \
            if not out["diverged"] else math.inf
    else:
        after = res.time >= sc.t_event
        dev = res.x[after] - sc.target
        peak = peak_abs(dev, "deviation") if not out["diverged"] else math.inf
        out["load_peak_deviation_m"] = peak
        out["load_recovery_s"] = settling_time_last_entry(
            res.time, res.x, sc.target, band=RECOVERY_BAND, step=peak, t_step=sc.t_event) \
            if 0 < peak < math.inf else (0.0 if peak == 0 else math.inf)
    return out


def ratio(a: float, b: float) -> float:
    """``a / b`` with inf for a non-finite or zero baseline's comparison."""
    if not math.isfinite(a):
        return math.inf
    return a / b if b > 0 else (1.0 if a == 0 else math.inf)


def _fmt(v, scale=1.0, digits=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return "inf" if not math.isfinite(v) else f"{v * scale:.{digits}g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--controllers", default="pid,smc,dvsmc",
                    help="comma-separated controller names (default: pid,smc,dvsmc)")
    ap.add_argument("--baseline", default="pid")
    ap.add_argument("--candidate", default="dvsmc")
    ap.add_argument("--json", default=None, metavar="FILE", help="write all results as JSON")
    ap.add_argument("--retraction", action="store_true",
                    help="also run the steps mirrored (from the stroke's far end down by "
                         "5/15/50 %%), summarised on a line of their own")
    ap.add_argument("--computation-delay", type=float, default=None, metavar="FRACTION",
                    help="design for (and simulate) a command that reaches the drive this "
                         "fraction of a sample after the sample instant, in [0, 1] (default: "
                         "each model's own, 0 unless its [design] states one)")
    args = ap.parse_args(argv)
    controllers = [c for c in args.controllers.split(",") if c]
    for c in (args.baseline, args.candidate):
        if c not in controllers:
            ap.error(f"--baseline/--candidate {c!r} must be one of --controllers {controllers}")
    names = args.models.split(",") if args.models else sorted(
        p.stem for p in MODELS_DIR.glob("*.toml"))
    t0 = time.perf_counter()
    results: dict = {"controllers": controllers, "models": {}, "skipped": {}}
    print(f"{'model':24s} {'controller':10s} {'scenario':9s} {'overshoot%':>10s} "
          f"{'settle_s':>8s} {'final_err%':>10s} {'limit_end':>9s} {'sine_max_mm':>11s} "
          f"{'load_peak_mm':>12s} {'recover_s':>9s}")
    for name in names:
        model = load_model(name)
        bad = [f for f in plausibility(model) if f.code in UNREACHABLE]
        if bad:
            results["skipped"][name] = bad[0].message
            print(f"skip {name}: no controller can reach its steps, physically: "
                  f"{bad[0].message}")
            continue
        design = design_at_delay(model, args.computation_delay)
        entry = results["models"][name] = {}
        for ctrl in controllers:
            runs = [run_scenario(model, design, ctrl, sc)
                    for sc in scenarios(model, design, retraction=args.retraction)]
            entry[ctrl] = {"runs": runs, "ok": all(r["ok"] for r in runs if r["kind"] == "step"),
                           "retraction_ok": all(r["ok"] for r in runs
                                                if r["kind"] == "retraction")}
            for r in runs:
                print(f"{name:24s} {ctrl:10s} {r['scenario']:9s} "
                      f"{_fmt(r.get('overshoot_pct')):>10s} {_fmt(r.get('settling_time_s')):>8s} "
                      f"{_fmt(r.get('final_error_pct')):>10s} {_fmt(r['at_limit_at_end']):>9s} "
                      f"{_fmt(r.get('sine_max_error_m'), 1e3):>11s} "
                      f"{_fmt(r.get('load_peak_deviation_m'), 1e3):>12s} "
                      f"{_fmt(r.get('load_recovery_s')):>9s}"
                      + (" DIVERGED" if r["diverged"] else "")
                      + (" LEFT-STROKE" if r["left_stroke"] else ""), flush=True)
    worst = {"settle": 0.0, "sine": 0.0, "load": 0.0}
    worst_ret = 0.0
    for entry in results["models"].values():
        b, c = entry[args.baseline]["runs"], entry[args.candidate]["runs"]
        for rb, rc in zip(b, c, strict=True):
            if rb["kind"] == "retraction":
                worst_ret = max(worst_ret, ratio(rc["settling_time_s"], rb["settling_time_s"]))
                continue
            if rb["kind"] == "step":
                key, vb, vc = "settle", rb["settling_time_s"], rc["settling_time_s"]
            elif rb["kind"] == "sine":
                key, vb, vc = "sine", rb["sine_max_error_m"], rc["sine_max_error_m"]
            else:
                key, vb, vc = "load", rb["load_peak_deviation_m"], rc["load_peak_deviation_m"]
            worst[key] = max(worst[key], ratio(vc, vb))
    ok = {c: sum(e[c]["ok"] for e in results["models"].values()) for c in controllers}
    results["summary"] = {"models": len(results["models"]), "ok": ok,
                          "baseline": args.baseline, "candidate": args.candidate,
                          **{f"worst_{k}_vs_{args.baseline}": v for k, v in worst.items()},
                          "wall_s": time.perf_counter() - t0}
    if args.json:
        Path(args.json).write_text(json.dumps(jsonable(results), indent=1))
    print(f"models={len(results['models'])} "
          + " ".join(f"{c}_ok={n}" for c, n in ok.items())
          + "".join(f" worst_{k}_vs_{args.baseline}={_fmt(v, digits=4)}"
                    for k, v in worst.items()))
    if args.retraction:
        ret_ok = {c: sum(e[c]["retraction_ok"] for e in results["models"].values())
                  for c in controllers}
        results["summary"]["retraction_ok"] = ret_ok
        results["summary"][f"worst_retraction_settle_vs_{args.baseline}"] = worst_ret
        if args.json:
            Path(args.json).write_text(json.dumps(jsonable(results), indent=1))
        print("retraction: " + " ".join(f"{c}_ok={n}" for c, n in ret_ok.items())
              + f" worst_settle_vs_{args.baseline}={_fmt(worst_ret, digits=4)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

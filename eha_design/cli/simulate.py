"""`eha-design simulate`: simulate the closed loop and print metrics (text or JSON).

Examples::

    eha-design simulate wang2021 --controller dvsmc --reference step:0.05 --json
    eha-design simulate wang2021 --controller open-loop --reference voltage:65.9 --duration 0.5
    eha-design simulate my_model.toml --design my_design.toml --csv run.csv --plot run.png

A model without a ``[design]`` section (and no ``--design``) is simulated with
:func:`eha_design.tuning.default_design`, derived from the model by frequency-domain tuning of
the cascade (see that function; the design's ``source`` field, printed here, says how).
"""

from __future__ import annotations

import json
import warnings

from ..choices import Backend, Controller, Law

__all__ = [
    "CONTROLLER_CHOICES",
    "JSON_METRICS",
    "add_parser",
    "run",
]

CONTROLLER_CHOICES = Controller.values()
#: The metrics every --json output carries (SI units in the names).
JSON_METRICS = ("overshoot_m", "overshoot_pct", "settling_time_s", "settling_time_first_entry_s",
                "rise_time_s", "steady_state_error_m", "mae_m", "mse_m2", "iae_m_s", "itae_m_s2",
                "max_current_A", "max_voltage_V", "max_pressure_Pa", "effort_V2_s",
                "chattering_V_per_s")  # fmt: skip


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="Simulate the closed loop",
                       description="Simulate the closed loop (SI units). References: "
                       "step:FINAL[:T0], smooth:FINAL:RISE[:T0], ramp:FINAL:RISE[:T0], "
                       "trapezoid:FINAL:RISE:HOLD[:FALL], sine:AMP:FREQ_HZ (from rest at x0), "
                       "voltage:VOLTS (open loop).")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--controller", choices=CONTROLLER_CHOICES, default="dvsmc")
    p.add_argument("--reference", default="step:0.05",
                   help="reference [m] (or voltage [V] for open-loop); default step:0.05")
    p.add_argument("--duration", type=float, default=1.0, help="simulated time [s]")
    p.add_argument("--design", default=None, help="design TOML file (its [design] section)")
    p.add_argument("--load", type=float, default=None, help="load force FL [N]; default model's")
    p.add_argument("--x0", type=float, default=0.0, help="initial position [m]")
    p.add_argument("--law", choices=Law.values(), default="continuous",
                   help="SMC/DV-SMC law: derived continuous law, paper's printed Eq. 14/21, "
                   "or the sampled-data law")
    p.add_argument("--noise", type=float, default=0.0, help="position noise std [m]")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--substeps", type=int, default=None, help="RK4 substeps per sample")
    p.add_argument("--backend", choices=Backend.values(), default="c")
    p.add_argument("--json", action="store_true", help="print metrics and final state as JSON")
    p.add_argument("--csv", default=None, metavar="F", help="write every signal to a CSV file")
    p.add_argument("--plot", default=None, metavar="F", help="save a plot of the response")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..model.params import load_model
    from ..sim.results import jsonable
    from ..sim.run import EndStopWarning, simulate
    from ..tuning.resolve import design_for

    model = load_model(args.model)
    design = design_for(model, args.design)
    options = {"x0": args.x0, "law": args.law, "noise_std": args.noise, "seed": args.seed}
    if args.load is not None:
        options["load"] = args.load
    if args.substeps is not None:
        options["n_sub"] = args.substeps
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EndStopWarning)
        res = simulate(model, args.controller, args.reference, args.duration, design,
                       backend=args.backend, **options)
    notes = [str(w.message) for w in caught if issubclass(w.category, EndStopWarning)]
    if args.controller == "open-loop":
        metrics = {k: None for k in JSON_METRICS}
        metrics.update(max_current_A=float(abs(res.i).max()),
                       max_voltage_V=float(abs(res.outputs["voltage"]).max()),
                       max_pressure_Pa=float(abs(res.dp).max()))
    else:
        metrics = jsonable(res.metrics().to_dict())
    final = {name: float(res.state(name)[-1]) for name in res.state_names}
    if args.csv:
        res.to_csv(args.csv)
    if args.plot:
        from ..sim import plots

        plots.save(res.plot(), args.plot)
    if args.json:
        out = {"model": model.name, "controller": args.controller, "reference": args.reference,
               "duration_s": args.duration, "sample_time_s": design.sample_time,
               "design_source": design.source or "model/design file", "law": args.law,
               "metrics": metrics, "final": final, "events": res.events,
               "saturation": {k: bool(v.any()) for k, v in res.flags.items()},
               "warnings": notes}
        print(json.dumps(jsonable(out), indent=2, allow_nan=False))
        return 0
    print(f"model {model.name}, controller {args.controller}, reference {args.reference}, "
          f"{args.duration:g} s at Ts = {design.sample_time:g} s")
    print(f"design: {design.source or 'from the model / design file'}")
    for k, v in metrics.items():
        if v is not None:
            print(f"  {k:32s} {v:.6g}" if isinstance(v, float) else f"  {k:32s} {v}")
    print("final state: " + ", ".join(f"{k} = {v:.6g}" for k, v in final.items()))
    for k, v in res.flags.items():
        if v.any():
            print(f"  flag {k}: {int(v.sum())} samples")
    for note in notes:
        print(f"warning: {note}")
    return 0

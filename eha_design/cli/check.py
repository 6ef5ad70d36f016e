"""`eha-design check`: every stability condition of a design, its value and verdict.

The algebraic conditions (Routh-Hurwitz, discrete ESO, reaching law, Lyapunov) and the
closed-loop check (:mod:`eha_design.verify.closed_loop`: the sampled loop linearised, with its
spectral radius, Ms and margins, and nonlinear stroke-relative verification steps) for each
controller. Exit status 0 if every required condition holds, 1 if one fails (advisory
rule-of-thumb checks are shown as ``warn`` and never fail), 2 on bad input.

Examples
--------
>>> from eha_design.cli import main
>>> main(["check", "wang2021"])  # doctest: +SKIP
PASS  smc surface Hurwitz: a1 > 0 ...
"""

from __future__ import annotations

import json
import sys

from ._common import add_backend, add_computation_delay, apply_backend, settle_backend

__all__ = [
    "add_parser",
    "resolve_design",
    "run",
]


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="Stability checks of a design (Routh-Hurwitz, Lyapunov)",
                       description="Check the design of MODEL: sliding surfaces and ESO error "
                       "dynamics Hurwitz (Routh), discrete ESO and reaching law at the sample "
                       "time, Lyapunov epsilon bound. Exit 1 if a required condition fails.")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--design", metavar="FILE", default=None,
                   help="design TOML file (default: the model's [design] section, else the "
                   "computed default design)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--disturbance-rate", type=float, default=None, metavar="D",
                   help="bound on the rate of the disturbance the ESO estimates [m/s^4] "
                   "(default: derived from the model: load, friction, leakage and the "
                   "controller's model mismatch)")
    p.add_argument("--controller", action="append", choices=("pid", "smc", "dvsmc"),
                   default=None, help="closed-loop check of this controller only (repeatable; "
                   "default: pid, smc and dvsmc)")
    p.add_argument("--ms-max", type=float, default=2.0, metavar="MS",
                   help="largest input sensitivity peak Ms (default 2)")
    p.add_argument("--delay-margin", type=float, default=1.0, metavar="SAMPLES",
                   help="smallest delay margin in outer-loop samples (default 1)")
    p.add_argument("--overshoot", type=float, default=25.0, metavar="PCT",
                   help="largest overshoot of a verification step [%%] (default 25)")
    p.add_argument("--no-runs", action="store_true",
                   help="closed-loop check without the nonlinear verification runs")
    p.add_argument("--no-closed-loop", action="store_true",
                   help="algebraic conditions only (no closed-loop check)")
    add_computation_delay(p)
    add_backend(p)  # the closed-loop check's nonlinear verification runs simulate
    p.set_defaults(run=run)


def resolve_design(model, path, computation_delay=None):
    """The design for ``model`` (:func:`eha_design.design.design_for`: a complete design file
    as is, a partial one completed by the default design; ``computation_delay`` [s]: the
    model's design for that delay)."""
    from ..tuning.resolve import design_for

    return design_for(model, path, computation_delay=computation_delay)


def run(args) -> int:
    from ..model.params import load_model
    from ..verify.checks import check_all, failures
    from ..verify.closed_loop import LoopLimits

    apply_backend(args)
    model = load_model(args.model)
    design = resolve_design(model, args.design, args.computation_delay)
    limits = LoopLimits(ms_max=args.ms_max, delay_margin_samples=args.delay_margin,
                        overshoot_pct=args.overshoot)
    if not (args.no_runs or args.no_closed_loop):  # only the step runs simulate
        settle_backend(args)
    results, data = check_all(model, design, disturbance_rate=args.disturbance_rate,
                              closed_loop=not args.no_closed_loop, controllers=args.controller,
                              limits=limits, runs=not args.no_runs)
    bad = failures(results)
    if args.json:
        from ..sim.results import jsonable

        print(json.dumps(jsonable({"model": model.name, "passed": not bad,
                                   "failed": [r.name for r in bad],
                                   "limits": limits.__dict__,
                                   "checks": [r.to_dict() for r in results],
                                   "closed_loop": data}), indent=1))
    else:
        width = max(len(r.name) for r in results)
        for r in results:
            tag = "PASS" if r.passed else ("FAIL" if r.required else "warn")
            print(f"{tag}  {r.name:<{width}}  {r.value:>12.6g}  {r.detail}")
        verdict = "design passes" if not bad else f"design FAILS {len(bad)} condition(s)"
        print(f"{model.name}: {verdict}", file=sys.stderr if bad else sys.stdout)
    return 1 if bad else 0

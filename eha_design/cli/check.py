"""`eha-design check`: every stability condition of a design, its value and verdict.

Exit status 0 if every required condition holds, 1 if one fails (advisory rule-of-thumb checks
are shown as ``warn`` and never fail), 2 on bad input.

Examples
--------
>>> from eha_design.cli import main
>>> main(["check", "wang2021"])  # doctest: +SKIP
PASS  smc surface Hurwitz: a1 > 0 ...
"""

from __future__ import annotations

import json
import sys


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
                   "(default: derived from the model: constant load)")
    p.set_defaults(run=run)


def resolve_design(model, path):
    """The design for ``model`` (:func:`eha_design.design.design_for`: a complete design file
    as is, a partial one completed by the default design)."""
    from ..tuning.resolve import design_for

    return design_for(model, path)


def run(args) -> int:
    from ..model.params import load_model
    from ..verify.checks import check_design, failures

    model = load_model(args.model)
    design = resolve_design(model, args.design)
    results = check_design(model, design, disturbance_rate=args.disturbance_rate)
    bad = failures(results)
    if args.json:
        print(json.dumps({"model": model.name, "passed": not bad,
                          "failed": [r.name for r in bad],
                          "checks": [r.to_dict() for r in results]}, indent=1))
    else:
        width = max(len(r.name) for r in results)
        for r in results:
            tag = "PASS" if r.passed else ("FAIL" if r.required else "warn")
            print(f"{tag}  {r.name:<{width}}  {r.value:>12.6g}  {r.detail}")
        verdict = "design passes" if not bad else f"design FAILS {len(bad)} condition(s)"
        print(f"{model.name}: {verdict}", file=sys.stderr if bad else sys.stdout)
    return 1 if bad else 0

"""`eha-design derive`: the derived third-order form and the errata report.

Examples
--------
>>> from eha_design.cli import main
>>> main(["derive", "wang2021", "--json"]) == 0  # doctest: +ELLIPSIS
{...
True
"""

from __future__ import annotations

import json
import textwrap

__all__ = [
    "NAMES",
    "add_parser",
    "derive_dict",
    "format_derive",
    "run",
]

NAMES = ("g3", "A1", "A2", "A3", "fd")


def add_parser(sub) -> None:
    p = sub.add_parser("derive", help="The derived third-order form and the errata report")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--latex", action="store_true",
                   help="show the expressions in LaTeX (text output: errata as Markdown)")
    p.set_defaults(run=run)


def derive_dict(model) -> dict:
    """The reduced form (numbers in SI, expressions as strings and LaTeX) and the errata."""
    import sympy as sp

    from ..model.plant import reduced_form
    from ..verify.errata import COEFFICIENT_UNITS, errata_report

    red = reduced_form()
    numbers = red.numeric(model)
    out: dict = {"model": model.name}
    out.update({k: float(numbers[k]) for k in NAMES})
    out["units"] = {k: COEFFICIENT_UNITS[k] for k in NAMES}
    exprs = red.as_dict()
    out["symbolic"] = {k: str(exprs[k]) for k in NAMES}
    out["latex"] = {k: sp.latex(exprs[k]) for k in NAMES}
    out["form"] = "z3' = g3*u + A3*z3 + A2*z2 + A1*z1 + fd  (z = [x, v, a], u = omega)"
    out["fd_conditions"] = (f"constant load FL = {model.load.force:g} N, "
                            f"Ff = {model.load.static_friction:g} N, Q_un = 0")
    out["errata"] = [item.to_dict() for item in errata_report(model)]
    return out


def format_derive(data: dict, latex: bool = False) -> str:
    """The human-readable report of :func:`derive_dict`."""
    key = "latex" if latex else "symbolic"
    lines = [f"Reduced form of model {data['model']}: {data['form']}",
             f"fd for {data['fd_conditions']}", ""]
    width = max(len(data[key][k]) for k in NAMES)
    width = min(width, 70)
    for k in NAMES:
        lines.append(f"  {k:<3} = {data[key][k]:<{width}}  = {data[k]:>12.6g}  {data['units'][k]}")
    lines += ["", "Errata: the paper as printed vs the derivation"]
    head = f"  {'item':<16} {'where':<7} {'printed':>12} {'derived':>12}  verdict"
    lines += [head, "  " + "-" * 108]
    for it in data["errata"]:
        pv = "" if it["printed_value"] is None else f"{it['printed_value']:.6g}"
        dv = "" if it["derived_value"] is None else f"{it['derived_value']:.6g}"
        lead = f"  {it['key']:<16} {it['where']:<7} {pv:>12} {dv:>12}  "
        wrapped = textwrap.wrap(it["verdict"], width=max(40, 110 - len(lead)))
        lines.append(lead + wrapped[0])
        lines += [" " * len(lead) + w for w in wrapped[1:]]
    lines += ["", "Values in SI units (reduced form: the units above; *_sigma_rate: "
              "sigma*sigma' [m^2/s^5]; eso_l1: roots with Re > 0 at tau = 0.2)."]
    return "\n".join(lines)


def run(args) -> int:
    from ..model.params import load_model

    model = load_model(args.model)
    data = derive_dict(model)
    if args.json:
        print(json.dumps(data, indent=2, allow_nan=False))
        return 0
    print(format_derive(data, latex=args.latex))
    if args.latex:
        from ..verify.errata import errata_markdown

        print()
        print(errata_markdown(model))
    return 0

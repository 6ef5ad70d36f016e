"""`eha-design optimise`: Optimise the DV-SMC and observer gains with CasADi."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("optimise", help="Optimise the DV-SMC and observer gains with CasADi")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design optimise is not implemented yet")

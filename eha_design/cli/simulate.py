"""`eha-design simulate`: Simulate the closed loop."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="Simulate the closed loop")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design simulate is not implemented yet")

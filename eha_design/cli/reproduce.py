"""`eha-design reproduce`: Reproduce the paper's comparison and write a report."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="Reproduce the paper's comparison and write a report")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design reproduce is not implemented yet")

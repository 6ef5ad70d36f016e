"""`eha-design export`: Export the control laws and the ESO to Python or C."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="Export the control laws and the ESO to Python or C")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design export is not implemented yet")

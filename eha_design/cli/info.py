"""`eha-design info`: Parameters, derived quantities and plausibility warnings of a model."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "info", help="Parameters, derived quantities and plausibility warnings of a model"
    )
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design info is not implemented yet")

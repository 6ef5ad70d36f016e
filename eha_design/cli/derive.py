"""`eha-design derive`: The derived third-order form and the errata report."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("derive", help="The derived third-order form and the errata report")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design derive is not implemented yet")

"""`eha-design check`: Stability checks of a design (Routh-Hurwitz, Lyapunov)."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="Stability checks of a design (Routh-Hurwitz, Lyapunov)")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design check is not implemented yet")

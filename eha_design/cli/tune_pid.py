"""`eha-design tune-pid`: Tune the cascade PID loops by frequency-domain analysis."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("tune-pid", help="Tune the cascade PID loops by frequency-domain analysis")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotImplementedError("eha-design tune-pid is not implemented yet")

"""`eha-design reproduce`: the paper study on a model, with a report (the main job)."""

from __future__ import annotations

__all__ = [
    "add_parser",
    "run",
]


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="Reproduce the paper's comparison and write a report")
    p.add_argument("--model", default="wang2021", help="model file or shipped name "
                   "(default: wang2021)")
    p.add_argument("--out", default="reproduce_out", help="output folder (default: "
                   "reproduce_out)")
    p.add_argument("--quick", action="store_true", help="short runs and sweeps (a smoke test)")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..study.reproduction import reproduce

    reproduce(args.model, args.out, quick=args.quick)
    return 0

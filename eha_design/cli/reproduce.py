"""`eha-design reproduce`: the paper study on a model, with a report (the main job).

The output folder is checked before the study starts: created if missing; an existing folder
may hold only what a previous ``reproduce`` wrote (``report.md``, ``report.html``,
``results.json``, ``fig_*.png``), which is replaced; anything else is refused without
``--force``.
"""

from __future__ import annotations

import re

#: Files ``reproduce`` writes into its folder.
_OURS = re.compile(r"report\.(md|html)|results\.json|fig_[A-Za-z0-9_.+-]*\.png")

__all__ = [
    "add_parser",
    "run",
]


def add_parser(sub) -> None:
    from ._common import add_backend

    p = sub.add_parser("reproduce", help="Reproduce the paper's comparison and write a report")
    p.add_argument("--model", default="wang2021", help="model file or shipped name "
                   "(default: wang2021)")
    p.add_argument("--out", default="reproduce_out", help="output folder (default: "
                   "reproduce_out; created if missing)")
    p.add_argument("--quick", action="store_true", help="short runs and sweeps (a smoke test)")
    p.add_argument("--force", action="store_true",
                   help="write into a folder holding files reproduce did not write")
    add_backend(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from ..model.params import load_model
    from ..study.reproduction import reproduce
    from ._common import apply_backend, check_output_dir, settle_backend

    check_output_dir(args.out, "--out", force=args.force,
                     ours=lambda q: q.is_file() and bool(_OURS.fullmatch(q.name)))
    apply_backend(args)
    model = load_model(args.model)  # a bad model file: one line before the study starts
    settle_backend(args)
    reproduce(model, args.out, quick=args.quick)
    return 0

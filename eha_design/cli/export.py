"""`eha-design export`: the control laws and the ESO as C99 or Python, with manifest.json and
test_vectors.json (see :mod:`eha_design.export`).

Examples
--------
>>> from eha_design.cli import main
>>> main(["export", "wang2021", "--lang", "c", "--out", "build/"])  # doctest: +SKIP
0
"""

from __future__ import annotations

__all__ = [
    "add_parser",
    "run",
]


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="Export the control laws and the ESO to Python or C",
                       description="Write the DV-SMC and SMC laws (continuous and sampled-data) "
                       "and the ESO (right-hand side and exact-ZOH step) of MODEL's design as "
                       "C99 (.c/.h) or Python, with manifest.json and test_vectors.json.")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--lang", choices=("c", "python"), required=True, help="target language")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--design", metavar="FILE", default=None, help="design TOML file")
    p.add_argument("--vectors", type=int, default=20, metavar="N",
                   help="number of test vectors per function (default 20)")
    p.add_argument("--basename", default="eha_controller", metavar="NAME",
                   help="stem of the source files and header guard, [A-Za-z][A-Za-z0-9_]* "
                   "(default eha_controller)")
    p.add_argument("--force", action="store_true",
                   help="write into a folder holding files no earlier export wrote "
                   "(same-named files are replaced)")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..codegen.export import export, export_plan
    from ..errors import DesignError
    from ..model.params import load_model
    from ._common import check_output_dir
    from .check import resolve_design

    if args.vectors < 1:
        raise DesignError(f"--vectors must be >= 1; received {args.vectors}")
    check_output_dir(args.out, "--out")  # a file, or not writable: refused now
    _, stale = export_plan(args.out, args.lang, args.basename, args.force)
    model = load_model(args.model)
    design = resolve_design(model, args.design)
    paths = export(model, design, args.lang, args.out, basename=args.basename,
                   n_vectors=args.vectors, force=args.force)
    for role, path in paths.items():
        print(f"{role}: {path}")
    for name in stale:
        print(f"removed {name} (from the previous export into this folder)")
    return 0

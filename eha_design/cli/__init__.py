"""The ``eha-design`` command line: one sub-command per module in this package.

Each sub-command module defines ``add_parser(subparsers)`` and ``run(args) -> int`` (exit code).
Errors raised on purpose (:class:`~eha_design.errors.EhaDesignError`) are printed as one line
on stderr with exit status 2; a failed design check exits with status 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Sub-command name -> module in ``eha_design.cli``.
COMMANDS = {
    "info": "info",
    "derive": "derive",
    "check": "check",
    "export": "export",
    "simulate": "simulate",
    "tune-pid": "tune_pid",
    "optimise": "optimise",
    "reproduce": "reproduce",
    "sweep": "sweep",
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="eha-design",
        description="Design, verify and export the controller of an electro-hydrostatic "
        "actuator. SI units throughout.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS.values():
        importlib.import_module(f"{__name__}.{module}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    from ..errors import EhaDesignError

    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except EhaDesignError as exc:
        print(f"eha-design {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

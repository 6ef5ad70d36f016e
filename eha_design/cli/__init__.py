"""The ``eha-design`` command line: one sub-command per module in this package.

Each sub-command module defines ``add_parser(subparsers)`` and ``run(args) -> int`` (exit code).

Exit status and messages, the same for every command:

- 0 on success; 1 when a design check fails (``check``);
- 2 on bad input: usage errors (an unknown option, a value of the wrong form) and errors raised
  on purpose (:class:`~eha_design.errors.EhaDesignError`), and
  numerical failures that bad values cause (overflow, singular matrices), as one line
  ``eha-design COMMAND: error: ...`` on stderr naming the file or option;
- 130 on Ctrl-C (SIGINT), with one line ``eha-design COMMAND: interrupted``;
- 141 (128 + SIGPIPE, as a C tool killed by SIGPIPE) when stdout is closed early, e.g. piped
  into ``head``; nothing is printed.

Warnings are printed as one line each: ``eha-design COMMAND: warning: ...``. Set
``EHA_DESIGN_TRACEBACK=1`` to see the traceback of a numerical failure.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

__all__ = [
    "COMMANDS",
    "build_parser",
    "main",
]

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


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (exit 2), like every other error."""

    def error(self, message):
        from ..sanitize import one_line

        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = _Parser(
        prog="eha-design",
        description="Design, verify and export the controller of an electro-hydrostatic "
        "actuator. SI units throughout.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS.values():
        importlib.import_module(f"{__name__}.{module}").add_parser(sub)
    return parser


def _one_line_warnings(command: str):
    """A ``warnings.showwarning`` printing ``eha-design COMMAND: warning: MESSAGE``."""
    from ..sanitize import one_line

    def show(message, category, filename, lineno, file=None, line=None):
        stream = sys.stderr if file is None else file
        try:
            stream.write(f"eha-design {command}: warning: {one_line(message)}\n")
        except (OSError, ValueError):  # stderr closed: a warning is not worth a crash
            pass

    return show


def _stdout_closed() -> int:
    """stdout was closed by the reader (``| head``): silence the final flush, exit 141."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout has no file descriptor (captured): nothing to do
        pass
    return 141


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script (exit statuses: see the module docstring)."""
    import numpy as np

    from ..errors import EhaDesignError
    from ..sanitize import one_line

    args = build_parser().parse_args(argv)
    command = args.command
    old_show = warnings.showwarning
    warnings.showwarning = _one_line_warnings(command)
    try:
        code = int(args.run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler, not at exit
        return code
    except EhaDesignError as exc:
        print(f"eha-design {command}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except (ArithmeticError, np.linalg.LinAlgError) as exc:
        if os.environ.get("EHA_DESIGN_TRACEBACK"):
            raise
        print(f"eha-design {command}: error: numerical failure ({type(exc).__name__}: "
              f"{one_line(exc, 200)}); the model's or design's values are probably outside a "
              "physical range (see eha-design info)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"eha-design {command}: interrupted", file=sys.stderr)
        return 130
    except SystemError as exc:
        # Ctrl-C inside a CasADi call that returns to Python (e.g. DM.__array__) surfaces as
        # "returned a result with an exception set", the KeyboardInterrupt as its cause
        if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            print(f"eha-design {command}: interrupted", file=sys.stderr)
            return 130
        raise
    except BrokenPipeError:
        return _stdout_closed()
    finally:
        warnings.showwarning = old_show


if __name__ == "__main__":
    sys.exit(main())

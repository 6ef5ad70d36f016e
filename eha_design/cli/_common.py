"""Options and checks shared by the sub-commands: backend, seeds, output paths.

Output paths are checked before any computation, so a typo costs no minutes of optimising:

- a file output (``--csv``, ``--plot FILE``, ``--write``) must name a file in an existing,
  writable directory; an existing regular file is overwritten (as ``cp`` or ``gcc -o`` do),
  except a file the command reads (the model or design file), which is refused; a directory or
  another non-regular file is refused;
- a folder output (``--out``, ``tune-pid --plot DIR``) is created with its parents when
  missing; an existing folder must be writable; ``export`` and ``reproduce`` refuse a
  non-empty folder holding files they did not write unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from ..errors import ParameterError
from ..sanitize import one_line

__all__ = ["add_backend", "apply_backend", "check_output_dir", "check_output_file",
           "add_computation_delay", "int_at_least", "model_path", "seed", "settle_backend"]


def add_computation_delay(parser) -> None:
    """``--computation-delay SECONDS``: the design for a command that reaches the drive that
    long after the sample instant (:func:`eha_design.tuning.resolve.design_for`)."""
    parser.add_argument("--computation-delay", type=float, default=None, metavar="SECONDS",
                        help="design for (and run) a controller whose command reaches the "
                        "drive this long after the sample instant [s], 0 to the sample time "
                        "(default: the model's [design] value, else 0); not with --design")


def add_backend(parser, choices=("c", "casadi")) -> None:
    """``--backend``: default C if a compiler is found, else CasADi's VM with one warning."""
    parser.add_argument("--backend", choices=choices, default=None,
                        help="simulation backend: c (compiled, needs gcc/cc/clang) or casadi "
                        "(CasADi's virtual machine, no compiler, slower, same numbers); "
                        "default: c if a C compiler is found, else casadi with one warning")


def apply_backend(args) -> str | None:
    """Make ``args.backend`` the process default (``"c"`` without a compiler: error)."""
    from ..sim import backend

    chosen = getattr(args, "backend", None)
    backend.set_default(chosen)
    return chosen


def settle_backend(args) -> str:
    """Decide the automatic backend now (after :func:`apply_backend` and the input checks,
    before the computation) and make it the process default: C with a compiler, else
    CasADi's VM with its one warning line. For commands that record the warnings of their
    runs (``reproduce``, ``check``), where the first run's warning would land in the record
    instead of on stderr."""
    from ..sim import backend

    chosen = backend.resolve(getattr(args, "backend", None))
    backend.set_default(chosen)
    return chosen


def int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}; received "
                                             f"{text!r}")
        return v

    parse.__name__ = f"integer >= {minimum}"
    return parse


#: argparse type of a random seed: an integer >= 0 (numpy's requirement).
seed = int_at_least(0)


def _writable_dir(folder: Path, flag: str) -> None:
    """ParameterError naming ``flag`` unless a file can be created in ``folder``."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".eha_design_write_test_")
    except OSError as exc:
        raise ParameterError(f"{flag}: cannot write in {one_line(str(folder))!r}: "
                             f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(name)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output_file(path: str | os.PathLike | None, flag: str, inputs=()) -> Path | None:
    """Check a file output before the computation (rules: module docstring).

    Parameters
    ----------
    path : path or None
        None: no output asked for (returns None).
    flag : str
        The option, for the message (``"--csv"``).
    inputs : iterable of path
        Files the command reads; writing over one of them is refused.
    """
    if path is None:
        return None
    p = Path(path)
    shown = one_line(str(p))
    if str(path) == "" or p.name in ("", ".", ".."):
        raise ParameterError(f"{flag}: {shown!r} is not a file name")
    if p.is_dir():
        raise ParameterError(f"{flag}: {shown!r} is a directory; give a file name")
    if p.exists() and not p.is_file() and str(p) != os.devnull:
        raise ParameterError(f"{flag}: {shown!r} exists and is not a regular file")
    for inp in inputs:
        if inp is not None and _same_file(p, Path(inp)):
            raise ParameterError(f"{flag}: {shown!r} is an input of this command; refusing to "
                                 "overwrite it")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise ParameterError(f"{flag}: the folder {one_line(str(parent))!r} of {shown!r} {what}")
    if p.exists() and str(p) != os.devnull and not os.access(p, os.W_OK):
        raise ParameterError(f"{flag}: {shown!r} exists and is read-only")
    _writable_dir(parent, flag)
    return p


def check_output_dir(path: str | os.PathLike, flag: str, *, force: bool = False,
                     ours=None) -> Path:
    """Check a folder output before the computation (rules: module docstring).

    Parameters
    ----------
    ours : callable(Path) -> bool, optional
        Whether a file in the folder is one this command writes (or wrote); with it, a folder
        holding any other file is refused unless ``force``.
    """
    p = Path(path)
    shown = one_line(str(p))
    if p.exists() and not p.is_dir():
        raise ParameterError(f"{flag}: {shown!r} exists and is not a folder")
    if p.is_dir():
        if ours is not None and not force:
            foreign = sorted(q.name for q in p.iterdir() if not ours(q))
            if foreign:
                more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
                raise ParameterError(
                    f"{flag}: folder {shown!r} holds files this command did not write ("
                    f"{', '.join(one_line(n, 60) for n in foreign[:3])}{more}); choose an "
                    "empty or new folder, or pass --force to write into it anyway")
        _writable_dir(p, flag)
        return p
    anc = p.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ParameterError(f"{flag}: cannot create {shown!r}: {one_line(str(anc))!r} is not "
                             "a folder")
    _writable_dir(anc, flag)
    return p


def model_path(model) -> Path | None:
    """The file of a model argument (path or shipped name), None if it names none."""
    from ..model.params import resolve_model_path

    try:
        return resolve_model_path(model)
    except ParameterError:
        return None

"""Compile generated C into shared libraries, once, in a cache that is verified before use.

The one compile-and-cache step of the toolkit: the simulation engine
(:func:`eha_design.sim.engine.compiled`) and the optimiser (:func:`eha_design.optimise.compile.
build`) both get their libraries from :func:`libraries`.

- **Key.** A library is named ``<name>_<key>.so``, ``key`` a hash of the C source, the
  compiler flags, the compiler and the CasADi version: a change of any of them is a new file.
- **Atomic writes.** Sources are compiled in a temporary folder inside the cache and moved into
  place with :func:`os.replace`, the library first and then its record, so concurrent
  processes never see half a file.
- **Verified before loading.** Beside each library, ``<library>.sha256`` records its key and the
  SHA-256 of its bytes. A library whose record is missing or disagrees (truncated, zeroed,
  garbage, or another library copied over it) is never loaded: it is rebuilt. Loading a damaged
  library can crash the process (a bus error), so this check is what makes the cache safe.
- **Usable or not.** The cache is ``$EHA_DESIGN_CACHE/<kind>`` or
  ``~/.cache/eha_design/<kind>``. When it cannot be written (read-only, or a file where the
  folder should be), the libraries are built in a temporary folder for this process instead,
  with one :class:`CacheWarning` saying why and what to set.

Examples
--------
>>> cache_dir("sim").name
'sim'
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..errors import SimulationError

__all__ = ["CACHE_ENV", "CacheWarning", "Job", "cache_dir", "cache_root", "compiler",
           "compiler_available", "libraries", "library_key", "verified"]

#: Environment variable naming the cache root.
CACHE_ENV = "EHA_DESIGN_CACHE"

_LOCK = threading.Lock()
#: Per-process fallback folders for unusable cache folders: {cache folder: temporary folder}.
_FALLBACK: dict[Path, Path] = {}


class CacheWarning(UserWarning):
    """The compiled-code cache could not be used; code is compiled for this process only."""


@dataclass(frozen=True)
class Job:
    """One library to build: its file stem, its C source and the compiler flags."""

    name: str
    source: str
    flags: tuple[str, ...]


def cache_root() -> Path:
    """``$EHA_DESIGN_CACHE``, else ``~/.cache/eha_design``."""
    root = os.environ.get(CACHE_ENV)
    return Path(root) if root else Path.home() / ".cache" / "eha_design"


def cache_dir(kind: str) -> Path:
    """The cache folder of one kind of library (``"sim"``, ``"optimise"``)."""
    return cache_root() / kind


#: :func:`compiler`'s answer per ``($CC, $PATH)`` (a PATH search costs ~0.1 ms a call).
_COMPILER_SEEN: dict[tuple[str | None, str | None], str | None] = {}


def compiler() -> str | None:
    """The C compiler: ``$CC`` if it is on the PATH, else ``gcc``, ``cc`` or ``clang``
    (looked up once per ``$CC`` and ``$PATH``)."""
    env = (os.environ.get("CC"), os.environ.get("PATH"))
    if env not in _COMPILER_SEEN:
        _COMPILER_SEEN[env] = _find_compiler(env[0])
    return _COMPILER_SEEN[env]


def _find_compiler(cc: str | None) -> str | None:
    if cc and shutil.which(cc):
        return cc
    for name in ("gcc", "cc", "clang"):
        if shutil.which(name):
            return name
    return None


def compiler_available() -> bool:
    """Whether :func:`compiler` finds one."""
    return compiler() is not None


def library_key(job: Job, cc: str | None = None) -> str:
    """Hash of the source, the flags, the compiler and the CasADi version (20 hex digits)."""
    cc = compiler() if cc is None else cc
    text = job.source + repr(tuple(job.flags)) + str(cc) + ca.__version__
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _record(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def verified(path: Path, key: str) -> bool:
    """Whether ``path`` is a library built for ``key`` and unchanged since (see module)."""
    try:
        recorded = _record(path).read_text().split()
        return path.is_file() and recorded == [key, _digest(path)]
    except (OSError, UnicodeDecodeError):
        return False


def _writable(folder: Path) -> OSError | None:
    """None if ``folder`` exists (or can be made) and takes a new file, else the error."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe_")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc
    return None


def _fallback(folder: Path, reason: OSError) -> Path:
    """This process's temporary stand-in for ``folder`` (made once, removed at exit)."""
    tmp = _FALLBACK.get(folder)
    if tmp is None:
        tmp = Path(tempfile.mkdtemp(prefix="eha_design_cache_"))
        atexit.register(shutil.rmtree, tmp, True)
        _FALLBACK[folder] = tmp
        warnings.warn(
            f"the compiled-code cache {folder} is not usable ({reason.strerror or reason}); "
            f"compiling into {tmp} for this process only (set {CACHE_ENV} to a writable "
            "folder to keep compiled code between runs)", CacheWarning, stacklevel=3)
    return tmp


def _build(jobs: list[tuple[Job, Path, str]], cc: str, what: str) -> None:
    """Compile ``(job, target, key)`` concurrently, one process each, then move into place."""
    folder = jobs[0][1].parent
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        procs = []
        for job, target, key in jobs:
            src = Path(tmp) / f"{job.name}.c"
            src.write_text(job.source)
            out = Path(tmp) / target.name
            procs.append((subprocess.Popen([cc, *job.flags, str(src), "-o", str(out), "-lm"],
                                           stderr=subprocess.PIPE, text=True), out, target, key))
        failed = None
        for proc, out, target, key in procs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                failed = failed or err.strip()[:500]
                continue
            record = out.with_name(out.name + ".sha256")
            record.write_text(f"{key} {_digest(out)}\n")
            os.replace(out, target)  # the library first: a record never names a missing file
            os.replace(record, _record(target))
        if failed is not None:
            raise SimulationError(f"compiling {what} failed: {failed}")


def libraries(kind: str, jobs: list[Job], *, what: str = "the generated code") -> list[Path]:
    """The library of each job: a verified cached one, or freshly compiled.

    Parameters
    ----------
    kind : str
        Cache subfolder (``"sim"``, ``"optimise"``).
    jobs : list of Job
        Libraries to provide; the missing ones are compiled at the same time.
    what : str
        What is compiled, for the error message.

    Returns
    -------
    list of Path
        One library per job, safe to load (:func:`verified`).

    Raises
    ------
    SimulationError
        If a library must be compiled and there is no C compiler, or compilation fails.
    """
    cc = compiler()
    folder = cache_dir(kind)
    with _LOCK:
        folder = _FALLBACK.get(folder, folder)
        keys = [library_key(job, cc) for job in jobs]
        paths = [folder / f"{job.name}_{key}.so" for job, key in zip(jobs, keys, strict=True)]
        todo = [(job, path, key) for job, path, key in zip(jobs, paths, keys, strict=True)
                if not verified(path, key)]
        if not todo:
            return paths
        if cc is None:
            raise SimulationError(f"compiling {what} needs a C compiler (gcc, cc or $CC); "
                                  "none found")
        problem = _writable(folder)
        if problem is None:
            try:
                _build(todo, cc, what)
            except OSError as exc:  # e.g. a folder where a library should be
                problem = exc
        if problem is not None:
            folder = _fallback(cache_dir(kind), problem)
            paths = [folder / p.name for p in paths]
            todo = [(job, folder / path.name, key) for job, path, key in todo
                    if not verified(folder / path.name, key)]
            if todo:
                _build(todo, cc, what)
        return paths

"""Slow derivations cached on disk, keyed by the content of their inputs and of the code.

Deriving the model symbolically (SymPy), building and compiling the closed-loop graph
(CasADi) and tuning a default design take seconds, and every new process (each command-line
call) used to redo them. :func:`cached` returns ``build()`` and keeps the pickled result under
``$EHA_DESIGN_CACHE/derive`` (default ``~/.cache/eha_design/derive``, beside the compiled
libraries of :func:`eha_design.sim.engine.cache_dir`), named by the SHA-256 of

- the kind of result and the ``repr`` of its inputs (numbers, strings, tuples and frozen
  dataclasses, whose ``repr`` is their content);
- the source of every module of the ``eha_design`` package (so any change to a derivation,
  a law or the graph invalidates every entry);
- the versions of Python, NumPy, SymPy, CasADi, SciPy and python-control.

An entry that cannot be read back (truncated, written by another Python, ...) is rebuilt and
rewritten; entries are written to a temporary file and renamed, so concurrent processes never
read half an entry. ``EHA_DESIGN_DISK_CACHE=0`` turns the disk layer off (results are then
kept in memory for the process only). The cache holds pickles: like the compiled libraries
beside it, it must be a directory only its user can write.

Examples
--------
>>> cached("doc-example", (1, 2.5), lambda: 3.5)
3.5
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["cache_dir", "cached", "clear_memory", "code_fingerprint", "enabled"]

#: Libraries whose version enters every key (their results may change with them).
LIBRARIES = ("numpy", "sympy", "casadi", "scipy", "control")
#: Bound of the in-process layer (entries; cleared when full).
MEMORY_SIZE = 4096

_MEMORY: dict[str, Any] = {}
_FINGERPRINT: list[str] = []


def cache_dir() -> Path:
    """``$EHA_DESIGN_CACHE/derive`` or ``~/.cache/eha_design/derive``."""
    root = os.environ.get("EHA_DESIGN_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "eha_design"
    return base / "derive"


def enabled() -> bool:
    """Whether the disk layer is on (``EHA_DESIGN_DISK_CACHE`` not ``0``)."""
    return os.environ.get("EHA_DESIGN_DISK_CACHE", "1") != "0"


def code_fingerprint() -> str:
    """SHA-256 of the package's sources and the library versions (computed once)."""
    if not _FINGERPRINT:
        from importlib import metadata

        h = hashlib.sha256(sys.version.encode())
        for name in LIBRARIES:
            try:
                h.update(f"{name}={metadata.version(name)};".encode())
            except metadata.PackageNotFoundError:
                h.update(f"{name}=none;".encode())
        root = Path(__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        _FINGERPRINT.append(h.hexdigest())
    return _FINGERPRINT[0]


def _key(kind: str, inputs: Any) -> str:
    return hashlib.sha256(f"{kind}\0{inputs!r}\0{code_fingerprint()}".encode()).hexdigest()


def cached(kind: str, inputs: Any, build: Callable[[], Any]) -> Any:
    """``build()``, from the cache if an entry for ``(kind, inputs)`` and this code exists.

    Parameters
    ----------
    kind : str
        What is cached (part of the key and of the file name).
    inputs : object
        Everything the result depends on besides the code, with a content ``repr``.
    build : callable
        Computes the result (picklable) when the cache has none.
    """
    key = _key(kind, inputs)
    if key in _MEMORY:
        return _MEMORY[key]
    path = cache_dir() / f"{kind}-{key[:32]}.pkl"
    value, hit = None, False
    if enabled() and path.is_file():
        try:
            value, hit = pickle.loads(path.read_bytes()), True
        except Exception:  # noqa: BLE001 - any unreadable entry is rebuilt
            hit = False
    if not hit:
        value = build()
        if enabled():
            _write(path, value)
    if len(_MEMORY) >= MEMORY_SIZE:
        _MEMORY.clear()
    _MEMORY[key] = value
    return value


def _write(path: Path, value: Any) -> None:
    try:
        data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        pass  # a cache that cannot be written only costs time


def clear_memory() -> None:
    """Forget the in-process layer (the disk entries stay)."""
    _MEMORY.clear()

"""Which simulation backend runs when the caller names none.

:func:`eha_design.simulate.simulate` (and every command that simulates: ``simulate``,
``reproduce``, ``optimise``) runs the compiled C backend when a C compiler (``$CC``, ``gcc``,
``cc`` or ``clang``) is on the PATH, else the same closed loop on CasADi's virtual machine
(slower, same numbers), with one :class:`NoCompilerWarning` per process saying so. A backend
named explicitly (``backend="c"``, ``--backend c``) is used as named: ``"c"`` without a compiler
is an error, not a fallback.

Examples
--------
>>> resolve("casadi")
'casadi'
>>> resolve(None) in ("c", "casadi")
True
"""

from __future__ import annotations

import warnings

from ..errors import ParameterError
from . import engine

#: Backends a user picks (``--backend``); ``"reference"`` (SciPy) is for ``simulate`` only.
USER_BACKENDS = ("c", "casadi")

_state = {"default": None, "warned": False}


class NoCompilerWarning(UserWarning):
    """No C compiler: the simulation runs on CasADi's virtual machine."""


def set_default(backend: str | None) -> None:
    """The backend used when :func:`resolve` gets None (None: automatic, the initial state).

    Raises
    ------
    ParameterError
        On an unknown backend, or ``"c"`` without a C compiler.
    """
    if backend is not None and backend not in (*USER_BACKENDS, "reference"):
        raise ParameterError(f"backend must be one of {USER_BACKENDS}; received {backend!r}")
    if backend == "c":
        require_compiler()
    _state["default"] = backend


def require_compiler() -> None:
    """ParameterError unless a C compiler is found (for an explicit ``backend="c"``)."""
    if not engine.compiler_available():
        raise ParameterError("--backend c needs a C compiler ($CC, gcc, cc or clang on the "
                             "PATH); none found: use --backend casadi (same closed loop on "
                             "CasADi's virtual machine, slower)")


def resolve(backend: str | None = None) -> str:
    """``backend`` if given, else the default set by :func:`set_default`, else ``"c"`` with a
    C compiler and ``"casadi"`` (warning once per process) without."""
    if backend is not None:
        return backend
    if _state["default"] is not None:
        return _state["default"]
    if engine.compiler_available():
        return "c"
    if not _state["warned"]:
        _state["warned"] = True
        warnings.warn("no C compiler found ($CC, gcc, cc or clang): simulating on CasADi's "
                      "virtual machine (same numbers, slower); install gcc or pass "
                      "--backend casadi to silence this", NoCompilerWarning, stacklevel=3)
    return "casadi"


__all__ = ["NoCompilerWarning", "USER_BACKENDS", "require_compiler", "resolve", "set_default"]

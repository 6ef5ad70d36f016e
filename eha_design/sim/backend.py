"""Which simulation backend runs when the caller names none.

:func:`eha_design.simulate.simulate` (and every command that simulates: ``simulate``,
``reproduce``, ``optimise``) runs the compiled C backend when a C compiler (``$CC``, ``gcc``,
``cc`` or ``clang``) is on the PATH, else the same closed loop on CasADi's virtual machine
(slower, same numbers), with one :class:`NoCompilerWarning` per process saying so. A backend
named explicitly (``backend="c"``, ``--backend c``) is used as named: ``"c"`` without a compiler
is an error, not a fallback. Batches (``sweep``, :func:`~eha_design.sim.run.simulate_batch`)
get their rollout from :func:`rollout_runner`: the compiled one, or :class:`VmRollout`.

Examples
--------
>>> resolve("casadi")
'casadi'
>>> resolve(None) in ("c", "casadi")
True
"""

from __future__ import annotations

import threading
import warnings

import numpy as np

from ..errors import ParameterError, SimulationError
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


class VmRollout:
    """The batch interface of :class:`~eha_design.sim.engine.CompiledRollout` on CasADi's VM.

    What :func:`rollout_runner` gives without a C compiler, so that batches (``sweep``,
    :func:`~eha_design.sim.run.simulate_batch`) run without one: each run is one
    :func:`~eha_design.sim.engine.casadi_rollout` of the same step function the C backend
    compiles, and a run whose state becomes non-finite is NaN from that sample on, as in C.
    It pickles as its structure (controller, structure, sample time), so a Dask worker
    rebuilds the step function from the graph cache instead of receiving it.
    """

    def __init__(self, controller: str, structure: dict, sample_time: float):
        self.controller = controller
        self.structure = dict(structure)
        self.sample_time = float(sample_time)
        self._functions = None

    def __reduce__(self):
        return _vm_rollout, (self.controller, tuple(self.structure.items()), self.sample_time)

    def _parts(self):
        if self._functions is None:
            from . import graph

            s = self.structure
            step = graph.build_step(self.controller, sample_time=self.sample_time,
                                    eso_input=True, **s)
            zoh = graph.eso_zoh_function(self.controller, s["variant"], self.sample_time,
                                         s["law"], s.get("horizon", 3))
            self._functions = (step, zoh)
        return self._functions

    def run(self, xc0, ref, fl, noise, p, g, cm, aux, *, threads: int = 1, out=None):
        """Arguments and returns as :meth:`eha_design.sim.engine.CompiledRollout.run`
        (``threads`` is accepted and ignored: the VM holds the GIL; ``out``: buffers to write
        into, as there)."""
        step, zoh = self._parts()
        ref = np.asarray(ref, dtype=float)
        K = ref.shape[-2]
        core = {"xc0": 1, "ref": 2, "fl": 1, "noise": 1, "p": 1, "g": 1, "cm": 1, "aux": 1}
        args = dict(zip(core, (xc0, ref, fl, noise, p, g, cm, aux), strict=True))
        arrays = {k: np.asarray(a, dtype=float) for k, a in args.items()}
        sizes = {a.shape[0] for k, a in arrays.items() if a.ndim > core[k]}
        if len(sizes) > 1:
            raise SimulationError(f"batch inputs disagree on the number of runs: "
                                  f"{sorted(sizes)}")
        B = sizes.pop() if sizes else 1
        if out is None:
            X = np.empty((B, K, engine.N_STATE))
            OUT = np.empty((B, K, engine.N_OUT))
        else:
            X, OUT = (engine._view(buf, (B, K, n))
                      for buf, n in zip(out, (engine.N_STATE, engine.N_OUT), strict=True))
        done = np.full(B, K, dtype=np.int64)
        for b in range(B):
            run = {k: (a[b] if a.ndim > core[k] else a) for k, a in arrays.items()}
            ez = np.asarray(zoh(run["g"], run["cm"]), dtype=float).ravel()
            Xb, Ob = engine.casadi_rollout(step, run["xc0"], run["ref"], run["fl"],
                                           run["noise"], run["p"], run["g"], run["cm"],
                                           run["aux"], ez)
            bad = np.flatnonzero(~np.isfinite(Xb).all(axis=1))
            if bad.size:  # as the C loop: stop after the first non-finite state
                k = int(bad[0]) + 1
                Xb[k:], Ob[k:] = np.nan, np.nan
                done[b] = k
            X[b], OUT[b] = Xb, Ob
        return X, OUT, done


_VM_LOCK = threading.Lock()
_VM_RUNNERS: dict = {}


def _vm_rollout(controller: str, structure: tuple, sample_time: float) -> VmRollout:
    """The one :class:`VmRollout` of a structure in this process (unpickling goes here too)."""
    key = (controller, structure, float(sample_time))
    with _VM_LOCK:
        if key not in _VM_RUNNERS:
            _VM_RUNNERS[key] = VmRollout(controller, dict(structure), sample_time)
        return _VM_RUNNERS[key]


def rollout_runner(prep, backend: str | None = None):
    """The batch rollout of a prepared run (:class:`~eha_design.sim.run.Prepared`) on
    ``backend`` (None: :func:`resolve`): the compiled C rollout, or a :class:`VmRollout`.

    Raises
    ------
    ParameterError
        On ``"reference"`` (SciPy integrates one run at a time: use ``simulate``) or an
        unknown backend.
    """
    backend = resolve(backend)
    if backend == "c":
        return prep.runner()
    if backend == "casadi":
        return _vm_rollout(prep.controller, tuple(prep.structure.items()), prep.sample_time)
    raise ParameterError(f"a batch runs on backend 'c' or 'casadi'; received {backend!r}")


__all__ = ["NoCompilerWarning", "USER_BACKENDS", "VmRollout", "require_compiler", "resolve",
           "rollout_runner", "set_default"]

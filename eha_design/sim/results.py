"""The record of one closed-loop run: :class:`SimResult`, named arrays plus metrics and export.

A :class:`SimResult` holds the sample times, the plant states (x, v, dp, omega, i), the position
reference, the controller's internal signals, boolean flags (saturation, limits), a list of
events and free-form metadata. Its arrays are copied at construction and made read-only, so a
result cannot change after the fact. It computes its own metrics (:meth:`SimResult.metrics`),
writes CSV (one header line with units in the column names) and JSON (lossless round trip via
:meth:`SimResult.from_json`), and plots itself through :mod:`eha_design.plots`, which is
imported only when a plot is asked for.

Examples
--------
>>> import numpy as np
>>> from eha_design.results import SimResult
>>> t = np.linspace(0.0, 2.0, 201)
>>> x = 0.005 * (1 - np.exp(-t / 0.1))
>>> states = {"x": x, "v": np.gradient(x, t), "dp": 0 * t, "omega": 0 * t, "i": 0 * t}
>>> res = SimResult(time=t, states=states, reference=np.full_like(t, 0.005))
>>> res.csv_header()[:5]
['t_s', 'x_m', 'v_m_s', 'dp_Pa', 'omega_rad_s']
>>> round(res.metrics().settling_time_s, 3)  # 0.1 * ln(100)
0.461
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from .metrics import StepMetrics, TrackingMetrics, step_metrics, tracking_metrics

__all__ = ["STATE_NAMES", "UNITS", "BatchResult", "SimResult"]

#: Names of the plant states, in the order of the model's state vector.
STATE_NAMES: tuple[str, ...] = ("x", "v", "dp", "omega", "i")

#: SI unit of each known signal; a tuple gives one unit per column of a 2-D output. ``z_hat``
#: holds the ESO's estimates of position, velocity, acceleration and the lumped disturbance.
UNITS: dict[str, str | tuple[str, ...]] = {
    "t": "s",
    "x": "m",
    "v": "m/s",
    "dp": "Pa",
    "omega": "rad/s",
    "i": "A",
    "xd": "m",
    "u_star": "rad/s",
    "i_ref": "A",
    "voltage": "V",
    "x_meas": "m",
    "z_hat": ("m", "m/s", "m/s^2", "m/s^3"),
    "sigma": "m/s^2",
    "e": "m",
}

_FORMAT = "eha_design.SimResult"
_VERSION = 1
_RESERVED = {"t", "time", "xd", "reference"}


def _unit_token(unit: str) -> str:
    """A unit as a column-name suffix: ``m/s^2`` -> ``m_s2``, ``rad/s`` -> ``rad_s``."""
    return unit.replace("/", "_").replace("^", "").replace(" ", "").replace("*", "")


def _column(name: str, unit: str) -> str:
    return f"{name}_{_unit_token(unit)}" if unit else name


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


def _shaped(label: str, value: Any, shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{label} must be numeric; received {value!r:.60}") from exc
    if a.shape != shape:
        raise ParameterError(f"{label} has shape {a.shape}; expected {shape} to match time")
    return a


def _name_ok(kind: str, name: Any) -> str:
    if not isinstance(name, str) or not name.isidentifier():
        raise ParameterError(f"{kind} names must be identifiers; received {name!r}")
    return name


# ----------------------------------------------------------------------------- JSON encoding


def _encode_float(v: float) -> float | str:
    """Strict JSON has no inf/nan: they become the strings "inf", "-inf" and "nan"."""
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def jsonable(obj: Any) -> Any:
    """Convert ``obj`` to strict-JSON values: numpy to Python, inf/nan to strings, dataclasses
    and mappings to dicts (used by :meth:`SimResult.to_dict` and every JSON writer)."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int | np.integer) and not isinstance(obj, np.bool_):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, float | np.floating):
        return _encode_float(float(obj))
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f" and np.isfinite(obj).all():
            return obj.tolist()
        return [jsonable(v) for v in obj.tolist()] if obj.ndim else jsonable(obj.item())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def _decode_array(values: Any, name: str, dtype: type = float) -> np.ndarray:
    """Inverse of the array encoding: lists with "inf"/"-inf"/"nan" strings back to floats."""
    try:
        return np.array(values, dtype=object).astype(dtype)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"JSON field {name} is not a numeric array") from exc


# ----------------------------------------------------------------------------- the record


@dataclass(frozen=True, eq=False, repr=False)
class SimResult:
    """Sampled record of one closed-loop run, all values in SI units.

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times [s], finite and non-decreasing (a repeated time marks a jump).
    states : mapping of name to array (n,), or array_like (n, k)
        Plant states. A mapping is stored in the order of ``state_names`` if it holds exactly
        those names, else in its own order. A 2-D array's columns are named by ``state_names``.
    reference : array_like, shape (n,) or float
        Position reference xd [m]; a scalar is broadcast.
    outputs : mapping of name to array (n,) or (n, m), optional
        Controller signals, e.g. ``u_star`` [rad/s], ``i_ref`` [A], ``voltage`` [V], ``x_meas``
        [m], ``z_hat`` (n, 4), ``sigma`` [m/s^2].
    flags : mapping of name to bool array (n,), optional
        E.g. ``voltage_saturated``, ``current_limited``.
    events : list of dict, optional
        Discrete events, e.g. ``{"t": 0.5, "kind": "step", "value": 0.05}``.
    meta : dict, optional
        Controller name, model name, sample time, design, ... (anything; see :meth:`to_dict`).
    state_names : tuple of str
        Names of the state columns; default :data:`STATE_NAMES`.
    units : mapping of name to unit, optional
        Units of signals not in :data:`UNITS`, or overrides; a tuple for a 2-D output.

    Raises
    ------
    ParameterError
        If an array has the wrong shape, naming it, the shape expected and the one received.

    Notes
    -----
    States and outputs may hold non-finite values (a diverged run is still worth a look); the
    metrics then raise a ParameterError naming the offending signal.
    """

    time: np.ndarray
    states: np.ndarray
    reference: np.ndarray
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    state_names: tuple[str, ...] = STATE_NAMES
    units: dict[str, str | tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        t = np.asarray(self.time, dtype=float)
        if t.ndim != 1 or t.shape[0] < 1:
            raise ParameterError(f"time must be 1-D with >= 1 sample; received shape {t.shape}")
        if not np.isfinite(t).all():
            raise ParameterError("time must be finite")
        if (np.diff(t) < 0).any():
            k = int(np.argmax(np.diff(t) < 0))
            raise ParameterError(f"time must be non-decreasing; time[{k + 1}] < time[{k}]")
        n = t.shape[0]
        put("time", _frozen(t))

        names = tuple(_name_ok("state", s) for s in self.state_names)
        if isinstance(self.states, Mapping):
            if set(self.states) != set(names):
                names = tuple(_name_ok("state", s) for s in self.states)
            cols = [_shaped(f"states[{s!r}]", self.states[s], (n,)) for s in names]
            arr = np.column_stack(cols) if cols else np.empty((n, 0))
        else:
            arr = _shaped(f"states (columns {names})", self.states, (n, len(names)))
        if len(set(names)) != len(names):
            raise ParameterError(f"state_names must be unique; received {names}")
        put("state_names", names)
        put("states", _frozen(arr))

        ref = np.asarray(self.reference, dtype=float)
        ref = _shaped("reference", np.full(n, ref) if ref.ndim == 0 else ref, (n,))
        put("reference", _frozen(ref))

        outputs = {}
        for key, value in dict(self.outputs).items():
            name = _name_ok("output", key)
            if name in names or name in _RESERVED:
                raise ParameterError(f"output name {name!r} clashes with a state or the time")
            a = np.asarray(value, dtype=float)
            if a.ndim not in (1, 2) or a.shape[0] != n:
                raise ParameterError(
                    f"outputs[{name!r}] has shape {a.shape}; expected ({n},) or ({n}, m)"
                )
            outputs[name] = _frozen(a)
        put("outputs", outputs)

        flags = {}
        for key, value in dict(self.flags).items():
            name = _name_ok("flag", key)
            flags[name] = _frozen(_shaped(f"flags[{name!r}]", value, (n,), bool))
        put("flags", flags)

        events = list(self.events)
        for k, ev in enumerate(events):
            if not isinstance(ev, Mapping):
                raise ParameterError(f"events[{k}] must be a dict; received {ev!r}")
        put("events", [dict(ev) for ev in events])
        put("meta", dict(self.meta))
        put("units", dict(self.units))

    @classmethod
    def _from_engine(cls, time, states, reference, outputs, flags, events, meta, state_names,
                     units) -> SimResult:
        """A record of arrays the simulation engine has just built (right shapes and dtypes
        by construction): stored as read-only views, without the checks and copies of
        ``__init__``, which would cost as much as a short compiled run. A read-only view (of
        the engine's own buffers, of inputs shared by repeated runs) is stored as it is: it
        cannot be made writeable again, unlike an array that owns its data."""
        def ro(a: np.ndarray) -> np.ndarray:
            if not (a.flags.writeable or a.flags.owndata):
                return a
            v = a.view()
            v.setflags(write=False)
            return v

        obj = object.__new__(cls)
        for name, value in (("time", ro(time)), ("states", ro(states)),
                            ("reference", ro(reference)),
                            ("outputs", {k: ro(v) for k, v in outputs.items()}),
                            ("flags", {k: ro(v) for k, v in flags.items()}),
                            ("events", list(events)), ("meta", dict(meta)),
                            ("state_names", tuple(state_names)), ("units", dict(units))):
            object.__setattr__(obj, name, value)
        return obj

    # ------------------------------------------------------------------ access

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def __repr__(self) -> str:
        return (
            f"SimResult(controller={self.meta.get('controller', '?')!r}, n={len(self)}, "
            f"t={self.time[0]:.6g}..{self.time[-1]:.6g} s, outputs={list(self.outputs)})"
        )

    def state(self, name: str) -> np.ndarray:
        """The state column ``name`` (read-only view)."""
        try:
            return self.states[:, self.state_names.index(name)]
        except ValueError:
            raise ParameterError(
                f"state {name!r} is not in this result; states are {list(self.state_names)}"
            ) from None

    x = property(lambda self: self.state("x"), doc="Piston position [m].")
    v = property(lambda self: self.state("v"), doc="Piston velocity [m/s].")
    dp = property(lambda self: self.state("dp"), doc="Chamber pressure difference [Pa].")
    omega = property(lambda self: self.state("omega"), doc="Motor speed [rad/s].")
    i = property(lambda self: self.state("i"), doc="Motor current [A].")

    def has(self, name: str) -> bool:
        """Whether :meth:`signal` knows ``name``."""
        return (
            name in ("t", "time", "xd", "reference")
            or name in self.state_names
            or name in self.outputs
            or name in self.flags
        )

    def signal(self, name: str) -> np.ndarray:
        """Any recorded signal by name: "t", a state, "xd" (the reference), an output or a flag."""
        if name in ("t", "time"):
            return self.time
        if name in ("xd", "reference"):
            return self.reference
        if name in self.state_names:
            return self.state(name)
        if name in self.outputs:
            return self.outputs[name]
        if name in self.flags:
            return self.flags[name]
        known = ["t", *self.state_names, "xd", *self.outputs, *self.flags]
        raise ParameterError(f"signal {name!r} is not in this result; known signals: {known}")

    def unit(self, name: str) -> str | tuple[str, ...]:
        """SI unit of a signal ("" if unknown or dimensionless); a tuple for 2-D outputs."""
        if name in self.flags:
            return ""
        return self.units.get(name, UNITS.get("xd" if name == "reference" else name, ""))

    # ------------------------------------------------------------------ metrics

    def step_info(self) -> tuple[float, float] | None:
        """``(t_step, final reference)`` if the reference is a single step, else None.

        A constant reference away from the initial position counts as a step at ``time[0]``.
        """
        r = self.reference
        jumps = np.flatnonzero(np.diff(r) != 0)
        if jumps.size == 0:
            x0 = self.x[0] if "x" in self.state_names else np.nan
            return (float(self.time[0]), float(r[-1])) if r[-1] != x0 else None
        if jumps.size == 1:
            return float(self.time[jumps[0] + 1]), float(r[-1])
        return None

    def metrics(self, step: bool | None = None, **kwargs: Any) -> StepMetrics | TrackingMetrics:
        """Metrics of the position response.

        Parameters
        ----------
        step : bool, optional
            ``True``: step metrics (the reference must be a single step, see
            :meth:`step_info`); ``False``: tracking metrics; ``None`` (default): step metrics
            if the reference is a single step, tracking metrics otherwise.
        **kwargs
            Passed to :func:`eha_design.metrics.step_metrics` (``band``, ``ss_window_s``).

        Returns
        -------
        StepMetrics or TrackingMetrics
            Step metrics use ``x``, the ``voltage`` output, ``i`` and ``dp`` where present.
        """
        info = self.step_info() if step is not False else None
        if step is True and info is None:
            raise ParameterError("step=True but the reference is not a single step")
        if info is None:
            return tracking_metrics(self.time, self.x, self.reference)
        t_step, final = info
        return step_metrics(
            self.time,
            self.x,
            final,
            voltage=self.outputs.get("voltage"),
            current=self.i if "i" in self.state_names else None,
            pressure=self.dp if "dp" in self.state_names else None,
            t_step=t_step,
            **kwargs,
        )

    # ------------------------------------------------------------------ tables

    def columns(self) -> dict[str, np.ndarray]:
        """Flat ``{column name with unit: 1-D array}``, the layout of :meth:`to_csv`.

        Order: ``t_s``, the states, ``xd_m``, the outputs (a 2-D output ``z_hat`` gives
        ``z_hat0_m``, ``z_hat1_m_s``, ...), then the flags as 0/1 columns ``flag_<name>``.
        """
        cols: dict[str, np.ndarray] = {}

        def add(name: str, unit: Any, values: np.ndarray) -> None:
            col = _column(name, unit if isinstance(unit, str) else "")
            if col in cols:
                raise ParameterError(f"two signals map to the CSV column {col!r}")
            cols[col] = values

        add("t", "s", self.time)
        for s in self.state_names:
            add(s, self.unit(s), self.state(s))
        add("xd", self.unit("xd"), self.reference)
        for name, a in self.outputs.items():
            unit = self.unit(name)
            if a.ndim == 1:
                add(name, unit, a)
                continue
            units = (unit,) * a.shape[1] if isinstance(unit, str) else (*unit, *[""] * a.shape[1])
            for j in range(a.shape[1]):
                add(f"{name}{j}", units[j], a[:, j])
        for name, a in self.flags.items():
            add(f"flag_{name}", "", a.astype(float))
        return cols

    def csv_header(self) -> list[str]:
        """Column names of :meth:`to_csv`."""
        return list(self.columns())

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write all signals as CSV: one header line (units in the names), then one row a sample.

        Values are written with ``%.17g``, which round-trips every float64 exactly; ``inf`` and
        ``nan`` appear as ``inf``/``nan``, which numpy and pandas read back. Events and meta
        are not in the CSV; use :meth:`to_json` for a complete record.

        Returns
        -------
        pathlib.Path
            The path written.
        """
        cols = self.columns()
        path = Path(path)
        np.savetxt(
            path,
            np.column_stack(list(cols.values())),
            delimiter=",",
            header=",".join(cols),
            comments="",
            fmt="%.17g",
        )
        return path

    def to_pandas(self):
        """The :meth:`columns` as a ``pandas.DataFrame`` (needs pandas, not a dependency)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError("SimResult.to_pandas needs pandas: pip install pandas") from exc
        return pd.DataFrame(self.columns())

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible dict of the whole record.

        Arrays become (nested) lists; ``inf``, ``-inf`` and ``nan`` become the strings
        ``"inf"``, ``"-inf"``, ``"nan"`` (strict JSON has no such numbers, and ``null`` would
        lose the sign); numpy scalars become Python numbers; dataclasses (e.g. a design in
        ``meta``) become dicts of their fields; other objects become ``str(obj)``.
        """
        return {
            "format": _FORMAT,
            "version": _VERSION,
            "time": jsonable(self.time),
            "state_names": list(self.state_names),
            "states": {s: jsonable(self.state(s)) for s in self.state_names},
            "reference": jsonable(self.reference),
            "outputs": {k: jsonable(v) for k, v in self.outputs.items()},
            "flags": {k: v.tolist() for k, v in self.flags.items()},
            "events": jsonable(self.events),
            "meta": jsonable(self.meta),
            "units": jsonable(self.units),
        }

    def to_json(self, path: str | os.PathLike | None = None, *, indent: int | None = None) -> str:
        """The :meth:`to_dict` record as strict JSON text; also written to ``path`` if given."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SimResult:
        """Rebuild a result from :meth:`to_dict` output (arrays exactly; meta as JSON values)."""
        if data.get("format") != _FORMAT:
            raise ParameterError(f"not a {_FORMAT} record; format is {data.get('format')!r}")
        names = tuple(data["state_names"])
        n = len(data["time"])
        states = (
            np.column_stack([_decode_array(data["states"][s], f"states.{s}") for s in names])
            if names
            else np.empty((n, 0))
        )
        units = {k: tuple(v) if isinstance(v, list) else v for k, v in data["units"].items()}
        return cls(
            time=_decode_array(data["time"], "time"),
            states=states,
            reference=_decode_array(data["reference"], "reference"),
            outputs={k: _decode_array(v, f"outputs.{k}") for k, v in data["outputs"].items()},
            flags={k: np.asarray(v, dtype=bool) for k, v in data["flags"].items()},
            events=list(data["events"]),
            meta=dict(data["meta"]),
            state_names=names,
            units=units,
        )

    @classmethod
    def from_json(cls, source: str | os.PathLike) -> SimResult:
        """Rebuild a result from JSON text or from a file path holding it."""
        if isinstance(source, str) and source.lstrip().startswith("{"):
            text = source
        else:
            text = Path(source).read_text(encoding="utf-8")
        return cls.from_dict(json.loads(text))

    # ------------------------------------------------------------------ plots

    def plot(self, signals: Any = None, *, axes: Any = None, **kwargs: Any):
        """Plot the run with :func:`eha_design.plots.plot_response`; returns the figure."""
        from . import plots

        return plots.plot_response(self, signals=signals, axes=axes, **kwargs)


class BatchResult(Sequence):
    """The runs of :func:`~eha_design.sim.run.simulate_batch`: a sequence of :class:`SimResult`
    (``batch[k]``, built on first access), with metrics and a plot of all runs, and the raw
    arrays of the batch for fast paths (no per-run objects are made unless asked for).

    Attributes
    ----------
    time : ndarray (K+1,)
        Sample instants [s].
    states : ndarray (B, K+1, N_STATE)
        Closed-loop states at the samples (plant states in ``states[..., :5]``); a run that
        diverged is NaN from its first non-finite sample.
    outputs : ndarray (B, K+1, n_out)
        The graph outputs (order :data:`eha_design.sim.graph.OUT_NAMES`).
    """

    def __init__(self, time: np.ndarray, states: np.ndarray, outputs: np.ndarray,
                 build: Callable[[int], SimResult]) -> None:
        self.time, self.states, self.outputs = time, states, outputs
        self._build = build
        self._runs: dict[int, SimResult] = {}

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[k] for k in range(*index.indices(len(self)))]
        k = operator.index(index)
        k = k + len(self) if k < 0 else k
        if not 0 <= k < len(self):
            raise IndexError(f"batch index {index} out of range for {len(self)} runs")
        if k not in self._runs:
            self._runs[k] = self._build(k)
        return self._runs[k]

    def __repr__(self) -> str:
        return f"<BatchResult: {len(self)} runs of {len(self.time)} samples>"

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(time, states, outputs)``: what ``simulate_batch(..., raw=True)`` returns."""
        return self.time, self.states, self.outputs

    def metrics(self, step: bool | None = None, **kwargs: Any) -> list:
        """:meth:`SimResult.metrics` of every run, in order."""
        return [run.metrics(step, **kwargs) for run in self]

    def plot(self, signals: Any = None, *, labels: Sequence[str] | None = None, **kwargs: Any):
        """Every run in one figure (:func:`eha_design.sim.plots.plot_response`); ``labels``
        default to ``run 0``, ``run 1``, ..."""
        from . import plots  # matplotlib is imported only when a plot is asked for

        labels = [f"run {k}" for k in range(len(self))] if labels is None else labels
        return plots.plot_response(list(self), labels=labels, signals=signals, **kwargs)

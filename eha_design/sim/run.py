"""Closed-loop simulation of the EHA: sampled outer controller, continuous drive, real rig limits.

:func:`simulate` runs one closed loop and returns a :class:`~eha_design.results.SimResult`;
:func:`simulate_batch` runs many parameter/gain variations of one structure at once;
:func:`prepare` exposes the numeric inputs of the compiled step (for optimisation, see
:func:`eha_design.sim.engine.rollout_function`).

What is simulated (docs/equations.md §1, §6; :mod:`eha_design.sim.graph` for the equations):

- plant: the 5-state model generated from :func:`eha_design.plant.rhs`; load force FL
  [N] (positive opposes extension) constant or a profile; a constant friction force Ff plus
  optional Coulomb/Stribeck friction ``(Fc + (Fs - Fc) exp(-(v/vs)^2)) tanh(v/v_eps)``;
- drive: continuous speed PI (i_ref [A] from the speed error, limited to ±current_limit) and
  current PI (U [V], limited to ±bus_voltage), with back-calculation anti-windup (tracking
  time kp/ki: the integral term is driven back by ``(ki/kp) (limited - unlimited)``);
- outer controller, sampled every ``design.sample_time`` (200 Hz) with a zero-order hold:
  "pid" (position PID, proportional term on ``b r - y`` with the setpoint weight b,
  derivative on the measurement, conditional-integration anti-windup at the speed limit and,
  with ``anti_windup = "drive"``, at the current and voltage limits),
  "smc" / "dvsmc" (law from :mod:`eha_design.laws`, continuous ESO from
  :mod:`eha_design.observer` integrated over the sample with its inputs held), or
  "open-loop" (a voltage profile applied to the motor; a demand beyond ±bus_voltage is an
  error);
- feedback: the measured position is the plant position plus seeded sensor noise through the
  rig's 2nd-order Butterworth filter (``design.feedback_filter_hz``, 40 Hz), sampled;
- the speed command u* is limited to ±speed_limit (default bus_voltage / Ke, the no-load
  speed the bus can sustain) and optionally rate-limited [rad/s^2].

Initial state (unless ``plant_state`` is given): at rest at ``x0`` holding the load
(:func:`eha_design.plant.equilibrium`: A dp = FL + Ff + Ks x0, Dp omega = Lc dp), the inner
integrators holding i and U, the filter at x0, the ESO converged (zh = [x0, 0, 0, fd0] with fd0
from its own model so that the law returns the holding speed), the PID integrator holding the
leakage speed (only if its ki > 0: a P/PD loop cannot hold a loaded position and starts out
of equilibrium, sagging by omega0 / kp).

End stops: the simulated piston has no stop force (the model is not valid beyond the stroke).
When the position leaves ``[-stroke_tolerance, stroke + stroke_tolerance]`` the run records
an ``end_stop`` event (time, position, which stop) and the flag ``outside_stroke``; by default
(``end_stops="warn"``) it warns with :class:`EndStopWarning` and continues;
``end_stops="raise"`` raises :class:`~eha_design.errors.SimulationError`.

Divergence: a non-finite state, or one beyond :func:`divergence_limits`, raises
SimulationError naming the first bad time and state (``on_divergence="return"`` returns the
result up to that point, flagged ``meta["diverged"]``).

Examples
--------
>>> from eha_design.params import load_model
>>> res = simulate(load_model("wang2021"), "open-loop", "voltage:65.9", duration=0.2,
...                backend="casadi")
>>> res.meta["controller"], len(res)
('open-loop', 41)
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import inspect
import math
import threading
import time as _time
import warnings
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from functools import cache

import casadi as ca
import numpy as np

from ..choices import Backend, Controller
from ..controller.design import Design, law_speed_limit
from ..controller.numeric import controller_coefficients, model_coefficients
from ..controller.numeric import gain_vector as _law_gains
from ..diskcache import cached
from ..errors import DesignError, ParameterError, SimulationError
from ..model.numeric import STATE_NAMES, equilibrium, parameter_vector
from ..model.params import Model, ModelArrays
from . import engine, graph
from .backend import resolve as resolve_backend
from .backend import rollout_runner
from .graph import IDX, KF, N_CONT, N_PLANT_LOOP, N_STATE, OUT, gain_names
from .references import Constant, Sine, SmoothStep, Step, Trapezoid, as_profile
from .results import BatchResult, SimResult

__all__ = ["BACKENDS", "MAX_SUBSTEPS", "RK4_STABILITY_RADIUS", "RK4_STEP_BOUND",
           "EndStopWarning", "Prepared", "check_substeps", "continuous_eigenvalues",
           "delay_substeps", "divergence_limits", "gain_vector", "initial_state", "prepare",
           "prepare_variant",
           "recording_end_stops", "simulate", "simulate_batch", "substeps_for"]

BACKENDS = Backend.values()
#: The fixed RK4 substep count of 0.1.0 (kept for callers that report it; the default of
#: :func:`simulate` is now :func:`substeps_for`).
DEFAULT_SUBSTEPS = 10
#: Default bound on |lambda_max| h of the RK4 substep (see :func:`substeps_for`).
RK4_STEP_BOUND = 1.0
#: |z| below which z = lambda h is inside RK4's stability region for every direction of the
#: left half-plane (the boundary |R(z)| = 1 comes closest to the origin, 2.62, near 120 deg;
#: 2.785 on the real axis, 2.828 on the imaginary axis).
RK4_STABILITY_RADIUS = 2.6
#: Largest substep count accepted: the step function unrolls every substep into its graph, so
#: its build and C-compile time grow linearly with n_sub.
MAX_SUBSTEPS = 200


class EndStopWarning(UserWarning):
    """The piston left the stroke [0, stroke] during a simulation."""


@contextlib.contextmanager
def recording_end_stops():
    """Record every :class:`EndStopWarning` raised inside the block, pass on every other one.

    Yields a list that holds, once the block has exited, the end-stop messages (str). Other
    warnings (a cache that cannot be written, a missing compiler, ...) are re-issued after the
    block, so that recording the end stops of a run never swallows them.
    """
    notes: list[str] = []
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", EndStopWarning)
            yield notes
    finally:  # also when the block raises: its warnings are not lost with it
        for w in caught:
            if issubclass(w.category, EndStopWarning):
                notes.append(str(w.message))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno,
                                       source=w.source)


def _inner_updates(design: Design) -> dict[str, int]:
    """Updates per outer sample of the drive loops (0: continuous), from their sample times."""
    out = {}
    for name, key in (("speed_loop", "speed_updates"), ("current_loop", "current_updates")):
        ts = getattr(design, name).sample_time
        if ts == 0:
            out[key] = 0
            continue
        m = design.sample_time / ts
        if ts > design.sample_time or abs(m - round(m)) > 1e-9 * m:
            raise DesignError(f"design.{name}.sample_time must divide the outer sample time "
                              f"{design.sample_time} s (or be 0: continuous); received {ts!r}")
        out[key] = int(round(m))
    return out


def _inner_gains(design: Design) -> list[float]:
    for name in ("speed_loop", "current_loop"):
        loop = getattr(design, name)
        if loop.kd != 0:
            raise DesignError(f"design.{name}.kd must be 0: the simulated drive loops are PI; "
                              f"received {loop.kd!r}")
    return [design.speed_loop.kp, design.speed_loop.ki, design.current_loop.kp,
            design.current_loop.ki]


_GAIN_CACHE: dict[tuple, np.ndarray] = {}
#: Bound of the gain-vector cache (entries; it is cleared when full).
GAIN_CACHE_SIZE = 4096


def gain_vector(design: Design, controller: str, model_coeffs=None, *,
                law: str = "continuous", cascade_data=None) -> np.ndarray:
    """The ``gains`` input of the step function, in the order of
    :func:`eha_design.sim.graph.gain_names`.

    ``law="cascade"``: the surface gains, the move weight, ``cascade_data`` (the controller's
    model and Kalman gain, :func:`eha_design.controller.cascade_design.cascade_data`) and the
    drive gains.

    The ESO gains are :func:`eha_design.observer.observer_gains`: with
    ``placement = "error"`` for the model-assisted ESO they depend on ``model_coeffs``
    (``[g3, A1, A2, A3]`` of the controller's model), which is then required.

    Examples
    --------
    >>> from eha_design.sim.graph import gain_names
    >>> gain_names("pid")[:2]
    ('position_kp', 'position_ki')
    """
    graph.check_controller(controller)
    # keyed by the design's content (frozen dataclasses): the ESO gains go through SymPy
    if law == "cascade":
        if cascade_data is None:
            raise DesignError("gain_vector: law='cascade' needs cascade_data "
                              "(eha_design.controller.cascade_design.cascade_data)")
        return np.array([*_law_gains(design, controller), design.cascade.move_weight,
                         *cascade_data, *_inner_gains(design)], dtype=float)
    key = (design, controller, None if model_coeffs is None else
           tuple(np.asarray(model_coeffs, dtype=float).ravel().tolist()))
    hit = _GAIN_CACHE.get(key)
    if hit is None:  # the disk layer spares a new process the SymPy ESO gains
        hit = cached("gains", (repr(design), *key[1:]),
                     lambda: _gain_vector(design, controller, model_coeffs))
        if len(_GAIN_CACHE) >= GAIN_CACHE_SIZE:
            _GAIN_CACHE.clear()
        _GAIN_CACHE[key] = hit
    return hit.copy()


def _gain_vector(design: Design, controller: str, model_coeffs=None) -> np.ndarray:
    if controller == "open-loop":
        return np.zeros(0)
    inner = _inner_gains(design)
    if controller == "pid":
        pl = design.position_loop
        return np.array([pl.kp, pl.ki, pl.kd, pl.tf, pl.setpoint_weight,
                         float(pl.anti_windup == "drive"), *inner], dtype=float)
    law = _law_gains(design, controller)
    obs = design.observer
    if (obs.variant == "model" and obs.l is None and obs.placement == "error"
            and model_coeffs is None):
        raise DesignError("gain_vector: the model-assisted ESO's error-pole placement depends "
                          "on the controller's model; pass model_coeffs=[g3, A1, A2, A3]")
    from ..controller.observer import observer_gains  # SymPy: on a disk-cache miss only

    L = observer_gains(obs, model_coeffs)
    return np.array([*law, *L, *inner], dtype=float)


def _cascade_data(model, design, controller, *, filtered):
    from ..controller.cascade_design import cascade_data  # SymPy: on a disk-cache miss only

    return cascade_data(model, design, controller, filtered=filtered)


def divergence_limits(model: Model) -> dict[int, float]:
    """State magnitudes taken as divergence: |x| > 2x stroke, 100x rated speed and pressure, 100x
    the bus no-load speed, 100x the current limit (state index -> limit, SI)."""
    m = model
    return {0: 2 * m.cylinder.stroke, 1: 100 * m.ratings.speed, 2: 100 * m.ratings.pressure,
            3: 100 * m.motor.bus_voltage / m.motor.back_emf_constant,
            4: 100 * m.motor.current_limit}  # fmt: skip


def initial_state(model: Model, controller: str, design: Design, *, x0: float = 0.0,
                  F_L0: float | None = None, cm=None, plant_state=None,
                  observer_input: str = "omega") -> np.ndarray:
    """The closed-loop state ``xc`` at rest holding the load (see the module docstring).

    ``plant_state`` [x, v, dp, omega, i] replaces the equilibrium (the drive integrators are
    then set to hold its current and the voltage ``R i + Ke omega``).
    """
    graph.check_controller(controller)
    cm = model_coefficients(model) if cm is None else np.asarray(cm, dtype=float)
    ff = model.load.static_friction
    if plant_state is None:
        op = equilibrium(model, x0, F_L0, ff)
        xp, U0 = op.x, op.U
    else:
        xp = np.asarray(plant_state, dtype=float).ravel()
        if xp.shape != (5,) or not np.isfinite(xp).all():
            raise ParameterError(f"initial_state must be 5 finite numbers [x, v, dp, omega, i]; "
                                 f"received {plant_state!r}")
        U0 = model.motor.resistance * xp[4] + model.motor.back_emf_constant * xp[3]
    # ``...``: one state (N_STATE,) or, of a ModelArrays, one row per variant (B, N_STATE)
    xc = np.zeros((N_STATE,) if isinstance(model, Model) else (model.size, N_STATE))
    xc[..., :5] = xp
    xc[..., IDX["speed_integral"]] = xp[..., 4]
    xc[..., IDX["current_integral"]] = U0
    xc[..., IDX["filter_y"]] = xp[..., 0]
    g3, A1 = cm[..., 0], cm[..., 1]
    variant = design.observer.variant
    fd0 = -g3 * xp[..., 3] - (A1 * xp[..., 0] if variant == "model" else 0.0)
    xc[..., IDX["zh1"]] = xp[..., 0]
    xc[..., IDX["zh1"] + 1] = xp[..., 1]
    xc[..., IDX["zh1"] + 2] = 0.0
    xc[..., IDX["zh4"]] = fd0
    if controller == "pid" and design.position_loop.ki > 0:
        # u* = kp (b r - y) + I holds the motor speed at rest with r = y = x0
        pl = design.position_loop
        xc[..., IDX["position_integral"]] = (xp[..., 3]
                                             + pl.kp * (1.0 - pl.setpoint_weight) * xp[..., 0])
    # the cascade law's Kalman estimate starts at the same rest state, holding the force
    xc[..., KF][..., :N_PLANT_LOOP] = xc[..., :N_PLANT_LOOP]
    xc[..., IDX["kf_force"]] = (model.load.force if F_L0 is None else F_L0) + ff
    xc[..., IDX["previous_measurement"]] = xp[..., 0]
    xc[..., IDX["previous_u_star"]] = xp[..., 3]
    xc[..., IDX["kf_previous_command"]] = xp[..., 3]  # the command sent before the start
    if controller == "open-loop" and design.computation_delay:
        # the open loop's command is the voltage: with a computation delay the first sample
        # feeds the drive the holding voltage it had before t = 0
        xc[..., IDX["previous_u_star"]] = U0
    return xc


@cache
def _continuous_jacobian() -> ca.Function:
    """``J(c, held, p, gains, cm, aux)``: d(rhs)/dc of the continuous part within a sample.

    The rhs is the graph's own (:func:`eha_design.sim.graph.build_parts`, PID structure: the
    plant, speed and current PI loops and the filter do not depend on the outer controller,
    whose output u* is held over the sample).
    """
    _, rhs = graph.build_parts("pid")
    c, held = ca.SX.sym("c", rhs.size1_in(0)), ca.SX.sym("held", rhs.size1_in(1))
    p, g = ca.SX.sym("p", rhs.size1_in(2)), ca.SX.sym("g", rhs.size1_in(3))
    cm, aux = ca.SX.sym("cm", rhs.size1_in(4)), ca.SX.sym("aux", rhs.size1_in(5))
    return ca.Function("eha_cont_jac", [c, held, p, g, cm, aux],
                       [ca.jacobian(rhs(c, held, p, g, cm, aux), c)])


_EIG_CACHE: dict[tuple, np.ndarray] = {}


def continuous_eigenvalues(model: Model, design: Design) -> np.ndarray:
    """Eigenvalues [rad/s] of the continuous part RK4 integrates within one sample, linearised.

    Cached by content (the plant's values and the design; in memory, and on disk through
    :mod:`eha_design.diskcache`): four Jacobians and eigenvalue problems cost more than the
    compiled run they choose the substeps of.

    The continuous part is the 5-state plant, the speed and current PI loops (as continuous
    loops) and the feedback filter (``N_PLANT_LOOP`` states; the ESO is advanced exactly and
    the outer controller's output is held). Its Jacobian is taken from the graph's own rhs at
    the holding point (:func:`initial_state`) with each combination of the two drive limits
    active (none, current reference limited, voltage saturated, both): the plant is affine in
    its states, so these four cover every linearisation the limits can produce.

    Parameters
    ----------
    model : Model
    design : Design
        Its speed/current loop gains and feedback filter are used.

    Returns
    -------
    ndarray of complex, shape (4 * N_PLANT_LOOP,)
        The eigenvalues of the four linearisations [rad/s].
    """
    p = parameter_vector(model)
    m = model.motor
    key = (tuple(p.tolist()), m.bus_voltage, m.current_limit, model.load.force,
           model.load.static_friction, design)
    hit = _EIG_CACHE.get(key)
    if hit is None:
        hit = cached("continuous_eigenvalues", (key[:-1], repr(design)),
                     lambda: _continuous_eigenvalues(model, design, p))
        if len(_EIG_CACHE) >= GAIN_CACHE_SIZE:
            _EIG_CACHE.clear()
        _EIG_CACHE[key] = hit
    return hit.copy()


def _continuous_eigenvalues(model: Model, design: Design, p: np.ndarray) -> np.ndarray:
    cm = model_coefficients(model, p)
    gains = gain_vector(design, "pid")
    aux = _aux(model, design, None, None, None)
    xc = initial_state(model, "pid", design, cm=cm)[:N_CONT]
    held = np.array([xc[3], xc[0], xc[3], model.load.force, 0.0])
    m = model.motor
    kp_c = design.current_loop.kp
    i_s, c_s = IDX["speed_integral"], IDX["current_integral"]
    # Integral states that put the limits in force: far beyond a limit, or at the holding value.
    u_hold = xc[c_s]
    cases = [(xc[i_s], u_hold),
             (10 * m.current_limit, u_hold - kp_c * (m.current_limit - xc[4])),
             (xc[i_s], 10 * m.bus_voltage),
             (10 * m.current_limit, 10 * m.bus_voltage)]
    jac = _continuous_jacobian()
    out = []
    for s_int, c_int in cases:
        c = xc.copy()
        c[i_s], c[c_s] = s_int, c_int
        J = np.asarray(jac(c, held, p, gains, cm, aux), dtype=float)[:N_PLANT_LOOP, :N_PLANT_LOOP]
        out.append(np.linalg.eigvals(J))
    return np.concatenate(out)


def check_substeps(n_sub, model: Model, design: Design) -> int:
    """An explicit substep count, validated: an integer in [1, MAX_SUBSTEPS] whose RK4 step
    keeps the fastest continuous mode inside RK4's stability region (``|lambda_max| Ts /
    n_sub <=`` :data:`RK4_STABILITY_RADIUS`); otherwise ParameterError naming the smallest
    stable count. Below :func:`substeps_for` but stable is allowed (a speed/accuracy trade)."""
    if isinstance(n_sub, bool) or not isinstance(n_sub, int | np.integer) \
            or not 1 <= n_sub <= MAX_SUBSTEPS:
        raise ParameterError(f"n_sub must be an integer in [1, {MAX_SUBSTEPS}] (RK4 substeps per "
                             f"sample); received {n_sub!r}")
    lam = float(np.abs(continuous_eigenvalues(model, design)).max())
    Ts = design.sample_time
    if lam * Ts / n_sub > RK4_STABILITY_RADIUS:
        need = math.ceil(lam * Ts / RK4_STABILITY_RADIUS)
        raise ParameterError(
            f"n_sub = {n_sub} is unstable for RK4 on {model.name!r}: its fastest continuous mode "
            f"|lambda| = {lam:.4g} rad/s gives |lambda| h = {lam * Ts / n_sub:.3g} > "
            f"{RK4_STABILITY_RADIUS} (h = {Ts:g} s / n_sub); n_sub must be >= {need} "
            f"(default substeps_for: {substeps_for(model, design)})")
    if delay_substeps(int(n_sub), design) is None:
        raise DesignError(
            f"n_sub = {n_sub} cannot represent design.computation_delay = "
            f"{design.computation_delay:g} s: with the sample time {design.sample_time:g} s "
            f"it is {design.computation_delay / design.sample_time * n_sub:.6g} substeps, not a "
            f"whole number (the graph splits the held command on its substeps); nearest "
            f"representable delays {_nearest_delays(int(n_sub), design)}; default "
            f"substeps_for: {substeps_for(model, design)}")
    return int(n_sub)


#: Relative tolerance of a computation delay on the substep grid (:func:`delay_substeps`).
DELAY_GRID_TOLERANCE = 1e-9


def delay_substeps(n_sub: int, design: Design, sample_time: float | None = None) -> int | None:
    """``design.computation_delay`` in RK4 substeps of ``sample_time / n_sub`` (default the
    design's sample time): the whole number ``j`` with ``|tau n_sub / Ts - j| <= 1e-9 max(1, j)``
    (:data:`DELAY_GRID_TOLERANCE`), 0 without a delay, None if the delay is not on the grid.

    Examples
    --------
    >>> from eha_design.model.params import load_model
    >>> from eha_design.tuning.resolve import design_for
    >>> d = design_for(load_model("wang2021")).replace(computation_delay=0.0025)
    >>> delay_substeps(10, d), delay_substeps(5, d)
    (5, None)
    """
    tau = design.computation_delay
    if not tau:
        return 0
    Ts = design.sample_time if sample_time is None else sample_time
    j = tau / Ts * n_sub
    k = round(j)
    return int(k) if abs(j - k) <= DELAY_GRID_TOLERANCE * max(1.0, j) else None


def _nearest_delays(n_sub: int, design: Design, sample_time: float | None = None) -> str:
    """The two computation delays [s] nearest ``design.computation_delay`` on the grid of
    ``n_sub`` substeps, for an error message."""
    Ts = design.sample_time if sample_time is None else sample_time
    j = design.computation_delay / Ts * n_sub
    lo, hi = math.floor(j), min(math.ceil(j), n_sub)
    return " and ".join(f"{k * Ts / n_sub:.6g} s ({k}/{n_sub} of a sample)"
                        for k in sorted({lo, hi}))


def substeps_for(model: Model, design: Design | None = None, sample_time: float | None = None,
                 *, bound: float = RK4_STEP_BOUND) -> int:
    """RK4 substeps per controller sample, from the fastest mode of the continuous part.

    Rule: ``n_sub = ceil(|lambda_max| Ts / bound)``, so that the RK4 step ``h = Ts / n_sub``
    satisfies ``|lambda_max| h <= bound``, where ``lambda_max`` is the eigenvalue of largest
    modulus of :func:`continuous_eigenvalues` (plant, speed and current PI loops and filter,
    linearised at the holding point with and without the drive limits active); then raised
    to a multiple of the discrete drive-loop updates per sample, if any, and, with a
    computation delay (``design.computation_delay`` [s] > 0), to the smallest count (up to
    :data:`MAX_SUBSTEPS`) on whose grid the delay lies (:func:`delay_substeps`: the graph feeds
    the previous command to the first ``tau n_sub / Ts`` substeps).

    Why ``bound = 1`` (:data:`RK4_STEP_BOUND`): RK4 is stable for ``|lambda h| <=``
    :data:`RK4_STABILITY_RADIUS` (2.6) in every left-half-plane direction, so the bound keeps
    a factor 2.6 of margin for modes the linearisation misses; and at ``|lambda h| = 1`` RK4's
    one-step factor ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` differs from ``exp(z)`` by at
    most 0.0083 (z^5/120 to leading order) in any left-half-plane direction, 2.6e-4 at 0.5,
    where the fastest modes (the current loop, the hydraulic mode) are damped within a
    sample. Measured against the ``backend="reference"`` integrator (SciPy LSODA, rtol 1e-10)
    by ``python benchmarks/bench_substeps.py`` (``benchmarks/README.md``): on 5/15/50 %-of-stroke
    steps of PID, SMC and DV-SMC on every shipped model, at most 0.57 um on every run that does
    not end in a limit cycle at the drive limits; in such a limit cycle the switching amplifies
    any local error and no substep count from an eigenvalue bound guarantees 1 um.

    Parameters
    ----------
    model : Model
    design : Design, optional
        Default :func:`eha_design.tuning.resolve.design_for(model)`.
    sample_time : float, optional
        Controller sample time Ts [s]; default ``design.sample_time``.
    bound : float
        Upper bound on ``|lambda_max| h`` [-], in (0, RK4_STABILITY_RADIUS].

    Returns
    -------
    int
        n_sub in [1, MAX_SUBSTEPS].

    Raises
    ------
    ParameterError
        If ``bound`` or ``sample_time`` is out of range, or the rule needs more than
        :data:`MAX_SUBSTEPS` substeps (the message gives |lambda_max| and the sample time).
    DesignError
        If no count up to :data:`MAX_SUBSTEPS` puts ``design.computation_delay`` on its grid
        (the message names the nearest representable delays).

    Examples
    --------
    >>> from eha_design.model.params import load_model
    >>> substeps_for(load_model("wang2021"))
    10
    """
    if design is None:  # python-control (0.9 s of import) is loaded only for a default design
        from ..tuning.resolve import design_for

        design = design_for(model)
    Ts = design.sample_time if sample_time is None else sample_time
    if isinstance(Ts, bool) or not isinstance(Ts, int | float) or not (math.isfinite(Ts)
                                                                       and Ts > 0):
        raise ParameterError(f"sample_time must be a finite number > 0 s; received {Ts!r}")
    if isinstance(bound, bool) or not isinstance(bound, int | float) \
            or not 0 < bound <= RK4_STABILITY_RADIUS:
        raise ParameterError(f"bound must lie in (0, {RK4_STABILITY_RADIUS}] (|lambda| h of "
                             f"RK4); received {bound!r}")
    lam = float(np.abs(continuous_eigenvalues(model, design)).max())
    n = max(1, math.ceil(lam * Ts / bound * (1 - 1e-12)))
    step = 1  # the counts that keep the drive-loop multiples
    for loop in (design.speed_loop, design.current_loop):
        # A discrete drive loop updates M = Ts / ts times per sample, on substep boundaries.
        m_ = round(Ts / loop.sample_time) if loop.sample_time > 0 else 0
        if m_ and n % m_:
            n = m_ * math.ceil(n / m_)
        step = math.lcm(step, m_) if m_ else step
    if n > MAX_SUBSTEPS:
        raise ParameterError(
            f"the continuous part of {model.name!r} has a mode at |lambda| = {lam:.4g} rad/s: "
            f"|lambda| h <= {bound:g} needs {n} RK4 substeps per {Ts:g} s sample, above "
            f"MAX_SUBSTEPS = {MAX_SUBSTEPS}; shorten the sample time or slow the drive loops")
    if design.computation_delay:
        # the delay on the substep grid: the smallest count >= the rule that represents it
        rule = n
        while n <= MAX_SUBSTEPS and delay_substeps(n, design, Ts) is None:
            n += step
        if n > MAX_SUBSTEPS:
            raise DesignError(
                f"design.computation_delay = {design.computation_delay:g} s is not a whole "
                f"number of RK4 substeps for any count from {rule} (the accuracy rule) to "
                f"MAX_SUBSTEPS = {MAX_SUBSTEPS} at the sample time {Ts:g} s (the graph splits "
                f"the held command on its substeps); nearest representable delays at "
                f"{rule} substeps: {_nearest_delays(rule, design, Ts)}")
    return n


@dataclass
class Prepared:
    """Everything :func:`simulate` feeds the step function, as numbers (see graph.py)."""

    controller: str
    structure: dict
    sample_time: float
    time: np.ndarray
    xc0: np.ndarray
    ref: np.ndarray       # (K, 4) reference and derivatives, or voltage in column 0
    F_L: np.ndarray       # (K,) [N]
    noise: np.ndarray     # (K,) [m]
    p: np.ndarray
    gains: np.ndarray
    cm: np.ndarray
    aux: np.ndarray
    #: The per-plant options of :func:`prepare` (load, x0, plant_state, friction, limits) and
    #: the design, so that :func:`prepare_variant` can redo the per-plant inputs.
    options: dict = field(default_factory=dict, repr=False)

    def step(self, eso_input: bool = False):
        """The (cached) step function of this structure (see graph.build_step)."""
        return graph.build_step(self.controller, sample_time=self.sample_time,
                                eso_input=eso_input, **self.structure)

    def eso_zoh(self):
        """The ESO's ZOH function for this structure (graph.eso_zoh_function)."""
        return graph.eso_zoh_function(self.controller, self.structure["variant"],
                                      self.sample_time, self.structure["law"],
                                      self.structure.get("horizon", 3))

    def runner(self):
        """The compiled C rollout of this structure (engine.compiled), found through the disk
        cache by the structure alone when a previous process built it (no graph rebuilt)."""
        key = (self.controller, tuple(self.structure.items()), self.sample_time,
               engine.CFLAGS, engine.compiler_name())
        return cached("rollout", key,
                      lambda: engine.compiled(self.step(True), self.eso_zoh()))


def _aux(model: Model, design: Design, speed_limit, speed_rate_limit, friction,
         controller: str = "pid", law: str | None = None) -> np.ndarray:
    m = model.motor
    fr = dict(friction or {})
    unknown = set(fr) - {"coulomb", "static", "stribeck_velocity", "regularisation_velocity"}
    if unknown:
        raise ParameterError(f"friction has unknown key {sorted(unknown)[0]!r}; known: coulomb, "
                             "static, stribeck_velocity, regularisation_velocity")
    fc = float(fr.get("coulomb", 0.0))
    fs = float(fr.get("static", fc))
    vs = float(fr.get("stribeck_velocity", 0.01))
    veps = float(fr.get("regularisation_velocity", 1e-3))
    if fc < 0 or fs < fc:
        raise ParameterError(f"friction needs 0 <= coulomb <= static [N]; received coulomb={fc!r},"
                             f" static={fs!r}")
    if not (vs > 0 and veps > 0):
        raise ParameterError(f"friction velocities must be > 0 m/s; received stribeck_velocity="
                             f"{vs!r}, regularisation_velocity={veps!r}")
    wlim = law_speed_limit(model, design, controller, law) if speed_limit is None else \
        float(speed_limit)
    if not np.all(wlim > 0):
        raise ParameterError(f"speed_limit must be > 0 rad/s; received {speed_limit!r}")
    rate = math.inf if speed_rate_limit is None else float(speed_rate_limit)
    if not rate > 0:
        raise ParameterError(f"speed_rate_limit must be > 0 rad/s^2; received "
                             f"{speed_rate_limit!r}")
    vals = [m.bus_voltage, m.current_limit, wlim, rate,
            2 * math.pi * max(design.feedback_filter_hz, 1e-9),
            model.load.static_friction, fc, fs, vs, veps, 0.0]
    if isinstance(model, Model):
        return np.array(vals)
    return np.stack(np.broadcast_arrays(*vals, np.zeros(model.size)), axis=-1)[:, :-1]


def prepare(model: Model, controller: str = "dvsmc", reference=0.05, duration: float = 1.0,
            design: Design | None = None, *, load=None, x0: float = 0.0, plant_state=None,
            noise_std: float = 0.0, noise=None, seed: int | None = 0, n_sub: int | None = None,
            law: str | None = None, observer_input: str = "omega", feedback_filter: bool = True,
            friction: dict | None = None, speed_limit: float | None = None,
            speed_rate_limit: float | None = None, controller_model: Model | None = None,
            estimates: str = "eso") -> Prepared:
    """The numeric inputs of one run (arguments as :func:`simulate`; ``law=None``: the
    design's law for SMC / DV-SMC)."""
    graph.check_controller(controller)
    if design is None:  # python-control (0.9 s of import) is loaded only for a default design
        from ..tuning.resolve import design_for

        design = design_for(model)
    if not isinstance(design, Design):
        raise DesignError(f"design must be an eha_design.design.Design; received "
                          f"{type(design).__name__}")
    Ts = design.sample_time
    duration = float(duration)
    if not (math.isfinite(duration) and duration >= Ts):
        raise ParameterError(f"duration must be >= the sample time {Ts} s; received {duration!r}")
    if not 0.0 <= x0 <= model.cylinder.stroke:
        raise ParameterError(f"x0 must lie in the stroke [0, {model.cylinder.stroke}] m; "
                             f"received {x0!r}")
    K = int(round(duration / Ts))
    t = np.arange(K + 1) * Ts
    ref_profile = as_profile(reference, initial=x0, name="reference")
    ref = ref_profile.derivatives(t).T.copy()
    if not np.isfinite(ref).all():
        k = int(np.argmax(~np.isfinite(ref).all(axis=1)))
        raise ParameterError(f"reference must be finite; at t = {t[k]:g} s it is "
                             f"{ref[k].tolist()}")
    lo, hi = float(ref[:, 0].min()), float(ref[:, 0].max())
    if controller == "open-loop":
        ref[:, 1:] = 0.0
        bus = model.motor.bus_voltage
        if max(abs(lo), abs(hi)) > bus:
            raise ParameterError(f"open-loop voltage must lie within ±motor.bus_voltage = "
                                 f"{bus:g} V; received values in [{lo:g}, {hi:g}] V")
    elif lo < 0.0 or hi > model.cylinder.stroke:
        raise ParameterError(f"reference must lie in the stroke [0, {model.cylinder.stroke:g}] "
                             f"m; received values in [{lo:g}, {hi:g}] m")
    fl = _load_samples(model, load, t)
    if noise is not None:
        nz = np.asarray(noise, dtype=float)
        if nz.shape != (K + 1,) or not np.isfinite(nz).all():
            raise ParameterError(f"noise must be {K + 1} finite samples [m]; received shape "
                                 f"{nz.shape}")
    else:
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ParameterError(f"noise_std must be >= 0 m; received {noise_std!r}")
        nz = np.random.default_rng(seed).normal(0.0, noise_std, K + 1) if noise_std > 0 \
            else np.zeros(K + 1)
    opts = dict(x0=x0, plant_state=plant_state, n_sub=n_sub, law=law,
                observer_input=observer_input, feedback_filter=feedback_filter,
                friction=friction, speed_limit=speed_limit, speed_rate_limit=speed_rate_limit,
                controller_model=controller_model, estimates=estimates)
    structure, p, cm, xc0, aux, gains = _plant_inputs(model, controller, design, float(fl[0]),
                                                      **opts)
    options = dict(design=design, load=load, x0=x0, plant_state=plant_state,
                   observer_input=observer_input, friction=friction, speed_limit=speed_limit,
                   speed_rate_limit=speed_rate_limit)
    return Prepared(controller, structure, Ts, t, xc0, ref, fl, nz, p, gains, cm, aux, options)


#: The per-plant inputs of recent :func:`prepare` calls (:func:`_plant_inputs`), keyed by the
#: identity of the model objects (frozen: their values cannot change; a weak reference checks
#: that the object is still the one keyed) and by the design and options they depend on.
_PLANT_MEMO: OrderedDict[tuple, tuple] = OrderedDict()
#: Entries of :data:`_PLANT_MEMO` (least recently used dropped first).
PLANT_MEMO_SIZE = 64
_PLANT_LOCK = threading.Lock()


def _plant_inputs(model: Model, controller: str, design: Design, F_L0: float, **opts):
    """``(structure, p, cm, xc0, aux, gains)`` of :func:`prepare`: what depends on the plant,
    the design and the run options but not on the reference, the duration or the noise.

    Memoised (:data:`_PLANT_MEMO`): a loop of runs on one model and design (other references,
    durations, loads with the same initial value) computes them once; each call gets its
    own copies.
    """
    cmodel = opts["controller_model"]
    try:
        ps, fr = opts["plant_state"], opts["friction"]
        key = (id(model), id(cmodel), design, controller, F_L0,
               None if ps is None else tuple(np.asarray(ps, dtype=float).ravel().tolist()),
               None if fr is None else tuple(sorted(dict(fr).items())),
               *((k, v) for k, v in opts.items()
                 if k not in ("plant_state", "friction", "controller_model")))
        hash(key)
    except (TypeError, ValueError):  # an input the computation itself will refuse or cannot key
        key = None
    with _PLANT_LOCK:  # simulate() may run in several threads
        hit = _PLANT_MEMO.get(key) if key is not None else None
        if hit is not None and hit[0]() is model and (cmodel is None or hit[1]() is cmodel):
            _PLANT_MEMO.move_to_end(key)
            structure, *arrays = hit[2]
            return (dict(structure), *(a.copy() for a in arrays))
    out = _compute_plant_inputs(model, controller, design, F_L0, **opts)
    if key is not None:
        entry = (weakref.ref(model), None if cmodel is None else weakref.ref(cmodel),
                 (dict(out[0]), *(a.copy() for a in out[1:])))
        with _PLANT_LOCK:
            _PLANT_MEMO[key] = entry
            while len(_PLANT_MEMO) > PLANT_MEMO_SIZE:
                _PLANT_MEMO.popitem(last=False)
    return out


def _compute_plant_inputs(model: Model, controller: str, design: Design, F_L0: float, *, x0,
                          plant_state, n_sub, law, observer_input, feedback_filter, friction,
                          speed_limit, speed_rate_limit, controller_model, estimates):
    p = parameter_vector(model)
    if law is None:  # the design's law for SMC / DV-SMC
        law = design.law if controller in ("smc", "dvsmc") else "continuous"
    # the controller's model, slowed by design.controller_time_scale (1: the plant)
    cm = (controller_coefficients(model, design, p) if controller_model is None else
          controller_coefficients(controller_model, design))
    updates = _inner_updates(design)
    # Default: the substep count of the fastest continuous mode (a multiple of the drive rates).
    n_sub = substeps_for(model, design) if n_sub is None else check_substeps(n_sub, model, design)
    structure = dict(law=law, n_sub=n_sub, **updates,
                     filtered=design.feedback_filter_hz > 0, observer_input=observer_input,
                     friction=bool(friction), reaching="sat", variant=design.observer.variant,
                     estimates=estimates)
    if not feedback_filter:
        structure["filtered"] = False
    if controller in ("smc", "dvsmc"):
        structure["reaching"] = getattr(design, controller).reaching
    cascade_data = None
    if law == "cascade":
        if design.cascade is None:
            raise DesignError("law='cascade' needs a design with a [design.cascade] block")
        structure["horizon"] = design.cascade.horizon
        # the controller's model is the plant it believes in, not time-scaled (the ZOH model
        # and the Kalman filter resolve modes above Nyquist)
        cmodel = model if controller_model is None else controller_model
        # on disk by content (model values, design): a new process needs neither the ZOH
        # model (SciPy's expm) nor the Kalman design, 0.4 s of a command-line simulate
        cascade_data = cached("cascade_data", (repr(cmodel.to_dict()), repr(design), controller,
                                               structure["filtered"]),
                              lambda: _cascade_data(cmodel, design, controller,
                                                    filtered=structure["filtered"]))
    late = delay_substeps(n_sub, design)
    if late:  # in the structure only when nonzero: no delay builds (and keys) the graph of old
        structure["delay_substeps"] = late
    graph.Structure(controller, **structure)  # validates
    xc0 = initial_state(model, controller, design, x0=x0, F_L0=F_L0, cm=cm,
                        plant_state=plant_state, observer_input=observer_input)
    aux = _aux(model, design, speed_limit, speed_rate_limit, friction, controller, law)
    _check_friction(model, aux, design.sample_time / structure["n_sub"], friction)
    gains = gain_vector(design, controller, cm, law=law, cascade_data=cascade_data)
    return structure, p, cm, xc0, aux, gains


def _load_samples(model: Model, load, t: np.ndarray) -> np.ndarray:
    """The load force FL [N] at the samples ``t`` (default the model's constant load); of a
    :class:`~eha_design.model.params.ModelArrays` whose load force varies, one row per
    variant ``(B, len(t))`` unless ``load`` is a number (the same for all)."""
    force = model.load.force
    numeric = isinstance(load, int | float) and not isinstance(load, bool)
    if np.ndim(force) and not numeric:
        if load is None:  # a constant: the same numbers as Step(force).value(t)
            return np.repeat(force[:, None], t.size, axis=1)
        return np.array([as_profile(load, name="load", initial=float(f)).value(t)
                         for f in force])
    if numeric:
        as_profile(load, name="load")  # validated (and worded) as any load
        return Constant(float(load)).value(t)
    return as_profile(force if load is None else load, name="load", initial=force).value(t)


def _check_friction(model: Model, aux: np.ndarray, h: float, friction) -> None:
    if friction:
        slope = aux[..., 7] / aux[..., 9]
        stiff = slope * h / model.load.mass
        if np.any(stiff > 2.5):
            k = np.unravel_index(np.argmax(stiff), np.shape(stiff))  # the worst variant
            mass = np.broadcast_to(model.load.mass, np.shape(stiff))[k]
            raise ParameterError(
                f"friction regularisation too stiff for RK4 with h = {h:g} s: static/v_eps = "
                f"{np.asarray(slope)[k]:g} N/(m/s) needs regularisation_velocity >= "
                f"{np.asarray(aux[..., 7])[k] * h / (2.5 * mass):.3g} m/s or more substeps")


def prepare_variant(prep: Prepared, model: Model) -> Prepared:
    """``prep`` for another plant ``model``: the per-plant inputs recomputed, the rest shared.

    The plant parameters ``p``, the initial state ``xc0`` (at rest holding this plant's load),
    the load samples ``F_L`` and the limits ``aux`` come from ``model``; the reference, noise,
    structure, gains and the controller's model ``cm`` stay those of ``prep`` (a controller
    tuned for the plant ``prep`` was prepared with). The result equals
    ``prepare(model, ..., controller_model=M)`` with ``M`` the controller's model of
    ``prep``, at a fraction of its cost (no reference sampling, no gain computation), which
    is what batches and sweeps of plant variations need.

    ``model`` may be a :class:`~eha_design.model.params.ModelArrays` of ``B`` variants: then
    ``xc0``, ``p`` and ``aux`` have one row per variant (and ``F_L`` too if the load force
    varies), the numbers of each row those of the variant's :class:`Model` (the same
    arithmetic, elementwise), ready for :meth:`~eha_design.sim.engine.CompiledRollout.run`.
    Its values must have passed :meth:`~eha_design.model.params.ModelArrays.first_invalid`.

    Raises
    ------
    ParameterError
        As :func:`prepare` on the per-plant inputs (x0 outside this plant's stroke, a friction
        regularisation too stiff for its mass, ...).
    """
    o = prep.options
    if not o:
        raise ParameterError("prepare_variant needs a Prepared made by prepare()")
    design = o["design"]
    stroke = model.cylinder.stroke
    if not 0.0 <= o["x0"] <= np.min(stroke):
        k = int(np.argmin(stroke))
        raise ParameterError(f"x0 must lie in the stroke [0, {np.ravel(stroke)[k]}] m"
                             f"{f' (variant {k})' if np.ndim(stroke) else ''}; received "
                             f"{o['x0']!r}")
    fl = _load_samples(model, o["load"], prep.time)
    xc0 = initial_state(model, prep.controller, design, x0=o["x0"], F_L0=fl[..., 0],
                        cm=prep.cm, plant_state=o["plant_state"],
                        observer_input=o["observer_input"])
    aux = _aux(model, design, o["speed_limit"], o["speed_rate_limit"], o["friction"],
               prep.controller, prep.structure["law"])
    _check_friction(model, aux, prep.sample_time / prep.structure["n_sub"], o["friction"])
    return replace(prep, xc0=xc0, F_L=fl, p=parameter_vector(model), aux=aux)


def _rollout(prep: Prepared, backend: str):
    if backend == "c":
        X, O, _ = prep.runner().run(prep.xc0, prep.ref, prep.F_L, prep.noise,
                                                    prep.p, prep.gains, prep.cm, prep.aux)
        return X[0], O[0]
    if backend == "casadi":
        ez = np.asarray(prep.eso_zoh()(prep.gains, prep.cm), dtype=float).ravel()
        return engine.casadi_rollout(prep.step(True), prep.xc0, prep.ref, prep.F_L, prep.noise,
                                     prep.p, prep.gains, prep.cm, prep.aux, ez)
    if backend == "reference":
        if prep.structure["speed_updates"] or prep.structure["current_updates"]:
            raise ParameterError("backend 'reference' supports continuous drive loops only "
                                 "(design.speed_loop/current_loop.sample_time = 0)")
        sample, rhs = graph.build_parts(prep.controller, sample_time=prep.sample_time,
                                        **{k: v for k, v in prep.structure.items()
                                           if k not in ("n_sub", "speed_updates",
                                                        "current_updates", "delay_substeps")},
                                        delayed=bool(prep.structure.get("delay_substeps", 0)))
        late = prep.structure.get("delay_substeps", 0)
        # the computation delay on the graph's substep grid (prepare put it there)
        delay = prep.sample_time * late / prep.structure["n_sub"]
        X = engine.reference_rollout(sample, rhs, prep.sample_time, prep.xc0, prep.ref,
                                     prep.F_L, prep.noise, prep.p, prep.gains, prep.cm, prep.aux,
                                     delay=delay)
        # Outputs at each sample from the state at its start (peaks/flags from one substep,
        # of the previous command when delayed, as the graph's i_ref / voltage at t_k).
        starts = np.vstack([prep.xc0, X[:-1]])
        one = {**prep.structure, "n_sub": 1}
        if late:
            one["delay_substeps"] = 1
        step1 = graph.build_step(prep.controller, sample_time=prep.sample_time, **one)
        O = np.asarray(step1.map(len(X))(starts.T, prep.ref.T, prep.F_L[None], prep.noise[None],
                                         prep.p, prep.gains, prep.cm, prep.aux)[1]).T
        return X, O
    raise Backend.error("backend", backend)


#: The keyword options of a run (:func:`prepare`'s keyword-only parameters), which
#: :func:`simulate` and :func:`simulate_batch` pass on.
RUN_OPTIONS = tuple(name for name, par in inspect.signature(prepare).parameters.items()
                    if par.kind is par.KEYWORD_ONLY)


def check_options(function: str, options) -> None:
    """Raise TypeError for a keyword that is not one of :data:`RUN_OPTIONS`, before any work
    (naming it, the closest known one, and all of them)."""
    unknown = [name for name in options if name not in RUN_OPTIONS]
    if unknown:
        close = difflib.get_close_matches(unknown[0], RUN_OPTIONS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise TypeError(f"{function}() got an unexpected keyword argument {unknown[0]!r}{hint} "
                        f"(run options: {', '.join(RUN_OPTIONS)})")


#: :func:`simulate`'s prepared runs (:class:`_Run`), least recently used first: a repeated
#: call with the same model, design and controller-model objects and the same reference,
#: duration and options reuses its inputs, bound to the compiled rollout, instead of
#: preparing them again. Keyed by those objects' identity (immutable; weak references check
#: that each is still the one keyed) and by the other arguments' content; calls whose
#: arguments have no content key (arrays, a ``Samples`` reference, unseeded noise) are
#: prepared as before and not kept.
_RUN_MEMO: OrderedDict[tuple, _Run] = OrderedDict()
#: Bounds of :data:`_RUN_MEMO`: entries, and bytes of their arrays.
RUN_MEMO_SIZE = 32
RUN_MEMO_BYTES = 64 * 2**20
_RUN_LOCK = threading.Lock()
#: Reference and load profiles keyed by content (frozen dataclasses of numbers).
_CONTENT_PROFILES = (Constant, Step, SmoothStep, Trapezoid, Sine)


def _content_key(value):
    """A hashable key equal for equal content, of numbers, strings, None, and tuples, lists,
    dicts and the built-in frozen profiles of them; TypeError for anything else (an array, an
    object whose content could change under its hash)."""
    kind = type(value)
    if kind is float:  # -0.0 == 0.0, but not the same run
        return (kind, value, math.copysign(1.0, value))
    if value is None or kind in (bool, int, str):
        return (kind, value)
    if kind in (tuple, list):
        return (kind, tuple(_content_key(v) for v in value))
    if kind is dict:
        return (kind, tuple(sorted((k, _content_key(v)) for k, v in value.items())))
    if kind in _CONTENT_PROFILES:
        return (kind, tuple(_content_key(getattr(value, f.name))
                            for f in dataclasses.fields(value)))
    raise TypeError(f"no content key for {kind.__name__}")


class _Run:
    """One prepared run of :func:`simulate`: its :class:`Prepared` (arrays read-only), the
    result's meta, its divergence limits, and (on first use) its inputs bound to the compiled
    rollout."""

    __slots__ = ("prep", "meta", "refs", "limits", "nbytes", "_run1")

    def __init__(self, prep: Prepared, meta: dict, refs: tuple, limits: dict[int, float]):
        arrays = ("time", "xc0", "ref", "F_L", "noise", "p", "gains", "cm", "aux")
        for name in arrays:  # owned and read-only: no view of them can be made writeable
            a = getattr(prep, name)
            if a.base is not None:
                a = a.copy()
                setattr(prep, name, a)
            a.setflags(write=False)
        self.prep, self.meta, self.refs, self.limits = prep, meta, refs, limits
        self.nbytes = sum(getattr(prep, name).nbytes for name in arrays)
        self._run1 = None

    def roll(self, lo: float, hi: float):
        """The C backend's run: ``(states at t_0 .. t_K, outputs, checks)``, read-only, with
        ``checks`` what :func:`_result` needs of them (``(code, F)`` of
        :meth:`~eha_design.sim.engine.CompiledRollout.bind`; ``[lo, hi]`` the stroke with its
        tolerance)."""
        p = self.prep
        if self._run1 is None:  # divergence_limits bounds states 0..4
            self._run1 = p.runner().bind(p.xc0, p.ref, p.F_L, p.noise, p.p, p.gains, p.cm,
                                         p.aux, [self.limits[j] for j in range(len(self.limits))])
        code, S, O, F = self._run1(lo, hi)
        return S[:len(p.time)], O, (code, F)


def _prepared_run(model, controller, reference, duration, design, options) -> _Run:
    """The :class:`_Run` of a :func:`simulate` call: from :data:`_RUN_MEMO`, or prepared."""
    cmodel = options.get("controller_model")
    try:
        if options.get("noise_std", 0.0) and options.get("seed", 0) is None:
            raise TypeError("fresh noise on every call")
        key = (id(model), id(design), id(cmodel), controller, _content_key(reference),
               _content_key(duration),
               tuple(sorted((k, _content_key(v)) for k, v in options.items()
                            if k != "controller_model")),
               engine.compiler_name())
    except (TypeError, ValueError):  # no content key (or an input prepare() will refuse)
        key = None
    if key is not None:
        with _RUN_LOCK:
            hit = _RUN_MEMO.get(key)
            if hit is not None and hit.refs[0]() is model and hit.refs[1]() is design and (
                    cmodel is None or hit.refs[2]() is cmodel):
                _RUN_MEMO.move_to_end(key)
                return hit
    prep = prepare(model, controller, duration=duration, design=design, reference=reference,
                   **options)
    run = _Run(prep, _meta(model, design, prep, reference),
               (weakref.ref(model), weakref.ref(design),
                None if cmodel is None else weakref.ref(cmodel)), divergence_limits(model))
    if key is not None and run.nbytes <= RUN_MEMO_BYTES:
        with _RUN_LOCK:
            _RUN_MEMO[key] = run
            total = sum(r.nbytes for r in _RUN_MEMO.values())
            while len(_RUN_MEMO) > RUN_MEMO_SIZE or total > RUN_MEMO_BYTES:
                total -= _RUN_MEMO.popitem(last=False)[1].nbytes
    return run


def simulate(model: Model, controller: str = "dvsmc", reference=0.05, duration: float = 1.0,
             design: Design | None = None, *, backend: str | None = None,
             on_divergence: str = "raise", end_stops: str = "warn",
             stroke_tolerance: float = 1e-6, **options) -> SimResult:
    """Simulate the closed loop and return a :class:`~eha_design.results.SimResult`.

    Parameters
    ----------
    model : Model
        The plant (and, unless ``controller_model`` is given, the controller's model of it).
    controller : {"pid", "smc", "dvsmc", "open-loop"}
    reference : float, str, (t, values) or Profile
        Position reference [m] (a number is a step to it from ``x0``; forms in
        :func:`eha_design.sim.references.as_profile`), or for "open-loop" the voltage [V].
    duration : float
        Simulated time [s] (rounded to whole samples).
    design : Design, optional
        Default :func:`eha_design.design.design_for(model)`.
    backend : {"c", "casadi", "reference"}, optional
        Compiled C, CasADi VM, or SciPy LSODA reference integrator (slow). Default
        (:func:`eha_design.sim.backend.resolve`): C if a compiler is found, else the VM with
        one warning.
    on_divergence : {"raise", "return"}
    end_stops : {"warn", "raise"}
    stroke_tolerance : float
        Excursion beyond [0, stroke] tolerated before an end-stop event [m].
    **options
        The run options :data:`RUN_OPTIONS` (an unknown one raises TypeError at once):
        load (N or profile; default model.load.force), x0 [m], plant_state (5 plant
        states), noise_std [m] and seed, or noise (array [m]), n_sub (RK4 substeps per
        sample), law ("continuous" | "printed" | "sampled"), observer_input ("omega" |
        "command"), feedback_filter (bool), friction (dict: coulomb, static [N],
        stribeck_velocity, regularisation_velocity [m/s]), speed_limit [rad/s],
        speed_rate_limit [rad/s^2], controller_model (Model the controller believes in),
        estimates ("eso" | "true": feed the law the true sampled reduced states, validation
        only).

    Returns
    -------
    SimResult
        Samples at t_k = k Ts, k = 0..K: states, reference, outputs (u_star, u_star_raw,
        i_ref, voltage, x_meas, voltage_peak, current_ref_peak, F_L, and sigma, z_hat for
        smc/dvsmc), flags (voltage_saturated, current_limited, speed_limited, rate_limited,
        outside_stroke), events (end stops, divergence) and meta (structure, gains, design).

    Raises
    ------
    SimulationError
        On divergence (naming time and state), an end stop with ``end_stops="raise"``.
    ParameterError, DesignError
        On bad input.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> model = load_model("wang2021")
    >>> res = simulate(model, "pid", 0.05, duration=0.5, backend="casadi")
    >>> bool(abs(res.x[-1] - 0.05) < 1e-3), res.flags["voltage_saturated"].any()
    (True, np.True_)
    """
    backend = resolve_backend(backend)
    if on_divergence not in ("raise", "return"):
        raise ParameterError(f"on_divergence must be 'raise' or 'return'; received "
                             f"{on_divergence!r}")
    if end_stops not in ("warn", "raise"):
        raise ParameterError(f"end_stops must be 'warn' or 'raise'; received {end_stops!r}")
    check_options("simulate", options)
    Controller.parse(controller, "controller")
    if design is None:  # python-control (0.9 s of import) is loaded only for a default design
        from ..tuning.resolve import design_for

        design = design_for(model)
    run = _prepared_run(model, controller, reference, duration, design, options)
    prep = run.prep
    t0 = _time.perf_counter()
    checks = None
    if backend == "c" and type(stroke_tolerance) in (float, int):  # the checks in C
        states, O, checks = run.roll(-float(stroke_tolerance),
                                     model.cylinder.stroke + stroke_tolerance)
    else:
        X, O = _rollout(prep, backend)
        states = np.vstack([prep.xc0, X[:-1]])    # state at t_0 .. t_K
    wall = _time.perf_counter() - t0
    return _result(model, design, prep, states, O, run.meta, backend=backend, wall=wall,
                   on_divergence=on_divergence, end_stops=end_stops,
                   stroke_tolerance=stroke_tolerance, reference=reference, checks=checks)


def assemble(model, design, prep: Prepared, X, O, *, backend="c", wall=0.0,
             on_divergence="raise", end_stops="warn", stroke_tolerance=1e-6,
             reference=None) -> SimResult:
    """Build the SimResult of a rollout (``X``: the state after each sample), checking
    divergence and end stops."""
    states = np.vstack([prep.xc0, X[:-1]])        # state at t_0 .. t_K
    return _result(model, design, prep, states, O, _meta(model, design, prep, reference),
                   backend=backend, wall=wall, on_divergence=on_divergence,
                   end_stops=end_stops, stroke_tolerance=stroke_tolerance, reference=reference)


def _meta(model, design, prep: Prepared, reference) -> dict:
    """The result's meta of a run, ``backend`` and ``wall_time_s`` left for :func:`_result`."""
    meta = {"controller": prep.controller, "model": model.name, "sample_time": prep.sample_time,
            "backend": None, "wall_time_s": None, "design": design,
            "reference": str(reference), **prep.structure,
            "gain_names": list(gain_names(prep.controller)), "gains": prep.gains.tolist()}
    if prep.controller == "open-loop":
        meta["reference"] = f"open loop, voltage profile {reference!s}"
    return meta


def _result(model, design, prep: Prepared, states, O, meta, *, backend, wall, on_divergence,
            end_stops, stroke_tolerance, reference, checks=None) -> SimResult:
    """The SimResult of the states at t_0 .. t_K and the outputs; ``meta`` from
    :func:`_meta` (copied, not changed); ``checks``: the divergence, stroke and flag tests
    done by the compiled run (:meth:`_Run.roll`), else done here (the same tests)."""
    K1 = len(prep.time)
    t = prep.time
    meta = dict(meta)
    meta["backend"], meta["wall_time_s"] = backend, wall
    meta["gain_names"], meta["gains"] = list(meta["gain_names"]), list(meta["gains"])
    bad = (None if checks is not None and checks[0] & 2 else  # all finite, within the limits
           engine.first_bad(states, divergence_limits(model)))
    events = []
    if bad is not None:
        k, j = bad
        name = graph.STATE_LABELS[j]
        msg = (f"simulation diverged at t = {t[k]:.6g} s: state {name} = "
               f"{float(states[k, j]):.6g} (controller {prep.controller}, "
               f"{prep.structure['law']} law)")
        if on_divergence == "raise":
            raise SimulationError(msg)
        meta["diverged"] = {"t": float(t[k]), "state": name, "value": float(states[k, j])}
        events.append({"t": float(t[k]), "kind": "divergence", "state": name})
        keep = max(k, 1)
        states, O, t = states[:keep], O[:keep], t[:keep]
        K1 = keep
    x = states[:, 0]
    stroke = model.cylinder.stroke
    if checks is None:
        outside = (x < -stroke_tolerance) | (x > stroke + stroke_tolerance)
        # the four flags in one comparison (their outputs are adjacent), read-only once
        on = O[:, engine.FLAG_COLUMNS] > 0.5
        on.setflags(write=False)
        left = outside.any()
    else:  # the compiled run's: each sample's flags, then whether x is outside
        on = checks[1][:K1]
        outside = on[:, -1]
        left = bool(checks[0] & 4) if bad is None else outside.any()
    if left:
        enter = np.flatnonzero(outside & ~np.concatenate([[False], outside[:-1]]))
        for k in enter:
            which = "retracted (0 m)" if x[k] < 0 else f"extended ({stroke} m)"
            events.append({"t": float(t[k]), "kind": "end_stop", "position": float(x[k]),
                           "stop": which})
        first = events[-len(enter)]
        msg = (f"piston left the stroke at t = {first['t']:.6g} s: x = {first['position']:.6g} m "
               f"beyond the {first['stop']} end stop (the model has no stop force; results "
               f"past this point are not physical)")
        if end_stops == "raise":
            raise SimulationError(msg)
        warnings.warn(msg, EndStopWarning, stacklevel=3)
    outputs = {name: O[:, OUT[name]] for name in
               ("u_star", "u_star_raw", "i_ref", "voltage", "x_meas", "voltage_peak",
                "current_ref_peak")}
    if prep.controller in ("smc", "dvsmc"):
        outputs["sigma"] = O[:, OUT["sigma"]]
        outputs["z_hat"] = states[:, IDX["zh1"]:IDX["zh4"] + 1]
    outputs["F_L"] = prep.F_L[:K1]
    flags = {name: on[:, j] for j, name in enumerate(engine.FLAG_NAMES)}
    flags["outside_stroke"] = outside
    ref = prep.ref[:K1, 0]
    if prep.controller == "open-loop":
        ref = np.full(K1, prep.xc0[0])
    return SimResult._from_engine(
        time=t, states=states[:, :5], reference=ref, outputs=outputs, flags=flags,
        events=events, meta=meta, state_names=STATE_NAMES,
        units={"u_star_raw": "rad/s", "voltage_peak": "V", "current_ref_peak": "A", "F_L": "N"})


def simulate_batch(model: Model, controller: str = "dvsmc", reference=0.05,
                   duration: float = 1.0, design: Design | None = None, *,
                   models: list[Model] | None = None, gains: np.ndarray | None = None,
                   threads: int | None = None, raw: bool = False,
                   backend: str | None = None, **options):
    """Many runs of one structure in one compiled call (C backend, threaded).

    Parameters
    ----------
    models : list of Model, optional
        Plant variations (parameters, load force, ...); each run starts holding its own load.
    gains : array (B, ng), optional
        Gain variations (order :func:`eha_design.sim.graph.gain_names`).
    threads : int, optional
        Default: the CPUs available.
    raw : bool
        Return the arrays ``(t, X, OUT)`` only (the 0.1.0 return value).
    backend : {"c", "casadi"}, optional
        Default (:func:`eha_design.sim.backend.resolve`): C if a compiler is found, else
        CasADi's VM (one run after the other, same numbers) with one warning.
    **options
        The run options of :func:`simulate` (:data:`RUN_OPTIONS`).

    Returns
    -------
    BatchResult
        ``batch[k]`` the :class:`~eha_design.sim.results.SimResult` of run ``k`` (divergence
        and end stops recorded in its events, not raised), ``batch.metrics()``,
        ``batch.plot()``; ``batch.time`` (K+1,), ``batch.states`` (B, K+1, N_STATE: a run that
        diverged is NaN from its first non-finite sample), ``batch.outputs``
        (B, K+1, len(OUT_NAMES)). With ``raw=True`` the tuple ``(t, X, OUT)`` of those arrays.
    """
    check_options("simulate_batch", options)
    models = [model] if models is None else list(models)
    if options.get("controller_model") is not None:
        # one controller's model for every run: only the per-plant inputs differ, prepared
        # for all runs at once as arrays (the numbers of prepare_variant on each model)
        first = prepare(models[0], controller, reference, duration, design, **options)
        var = (prepare_variant(first, ModelArrays.from_models(models[0], models))
               if len(models) > 1 else first)
        per_run = {name: getattr(var, name) for name in ("xc0", "F_L", "p", "aux", "cm")}
        n_runs = len(models)
    else:  # each run's controller knows its own plant
        preps = [prepare(m, controller, reference, duration, design, **options) for m in models]
        first, n_runs = preps[0], len(preps)
        per_run = {name: (np.array([getattr(q, name) for q in preps]) if n_runs > 1
                          else getattr(first, name)) for name in ("xc0", "F_L", "p", "aux", "cm")}
    B = max(n_runs, 1 if gains is None else len(gains))
    if n_runs not in (1, B):
        raise ParameterError(f"models ({n_runs}) and gains ({B}) must have the same count")
    g = np.array([first.gains] * B if gains is None else gains, dtype=float)
    if g.shape != (B, first.gains.size):
        raise ParameterError(f"gains must have shape ({B}, {first.gains.size}); received "
                             f"{g.shape}")
    runner = rollout_runner(first, backend)
    X, O, _ = runner.run(per_run["xc0"], first.ref, per_run["F_L"], first.noise, per_run["p"],
                         g, per_run["cm"], per_run["aux"],
                         threads=engine.default_threads() if threads is None else threads)
    xc0 = np.broadcast_to(per_run["xc0"], (B, N_STATE))
    X = np.concatenate([xc0[:, None, :], X[:, :-1]], axis=1)
    if raw:
        return first.time, X, O

    def build(k: int) -> SimResult:
        # run k's own inputs: a row of each per-run array (a shared input as it is)
        rows = {name: (a[k] if a.ndim > getattr(first, name).ndim else a)
                for name, a in per_run.items()}
        prep = dataclasses.replace(first, gains=g[k], **rows)
        # assemble reads the states after each sample but the last: X[k] shifted by one
        after = np.vstack([X[k, 1:], X[k, -1:]])
        return assemble(models[k if len(models) > 1 else 0], design, prep, after, O[k],
                        on_divergence="return")

    return BatchResult(first.time, X, O, build)


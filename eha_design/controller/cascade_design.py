"""The cascade controller's model of what it drives, and its Kalman filter (numbers for the graph).

The outer controller of an EHA commands a motor speed ``u*`` through a zero-order hold; what
answers is the plant together with the inner speed and current PI loops and the feedback filter.
With the limits inactive all of it is linear: :func:`cascade_model` takes the exact Jacobians
of :func:`eha_design.model.drive.drive_rhs_function`, the plant's CasADi function (generated
from the SymPy plant, :func:`eha_design.model.plant.plant_function`) with the PI loops and the
filter of :mod:`eha_design.model.drive`, the equations the simulation graph integrates
(``tests/test_cascade_law.py`` checks the model against the graph's own right-hand side and
against the loops closed around the plant by hand); the ZOH over one sample follows from the
matrix exponential (:func:`eha_design.controller.zoh.zoh`). Three offset-free disturbance
states complete it: the force opposing extension (load plus constant friction) [N],
the unmodelled flow term ``Q_un`` [m^3/s] and an offset of the speed command [rad/s], all held
constant by the model (one per measurement: see :data:`~.cascade_law.KALMAN_LABELS`). A last
state holds the command sent at the previous sample: with a computation delay ``tau``
(``Design.computation_delay``) the drive receives it over the first ``tau`` of each sample and
the new command over the rest, so one sample is ``X[k+1] = Phi X[k] + Gamma_prev u[k-1] +
Gamma_cur u[k]`` (the exact split of :func:`eha_design.controller.margins.split_zoh`), and the
law's prediction, its Kalman filter and the design's loop analysis all run on that model.

:func:`kalman_design` gives the steady-state Kalman gain of that model in current-estimator form
from stated noise levels: measurement noise of the position, the motor speed and the current,
and a disturbance weight chosen so that the disturbance estimate settles at a stated rate
(default ``3 omega_n``: faster lets the estimate chase the law's own transients, slower leaves
load changes uncorrected; docs/controllers.md). :func:`controller_data` assembles the data vector
the graph's cascade controller reads (:func:`eha_design.controller.cascade_law.data_layout`).

Examples
--------
>>> from eha_design.params import load_model
>>> from eha_design.design import design_for
>>> model = load_model("wang2021")
>>> cm = cascade_model(model, design_for(model))
>>> cm.Phi.shape
(13, 13)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import DesignError
from ..model.drive import N_DRIVE_STATES, drive_rhs_function
from ..model.plant import DYNAMIC_KEYS
from . import laws
from .cascade_law import (
    HORIZON,
    KALMAN_IDX,
    KALMAN_LABELS,
    MEASUREMENTS,
    NK,
    PREDICTED,
    controller_function,
    data_layout,
    data_size,
)
from .margins import margins_from_loop, split_zoh
from .numeric import N_ESTIMATED
from .zoh import zoh

#: Default standard deviation of the measured current, as a fraction of the current limit [-]:
#: a PWM drive's sampled phase current carries switching ripple and commutation noise of a few
#: per cent of its rating. A filter that trusts the current more reacts to a load step later and
#: the wrong way first: the current rises with the load before the force estimate does, so the
#: model predicts an acceleration and the law lowers the command (aerospace_fcs_20kn, 0.5 %
#: class: 65.4 -> 54.0 rad/s one sample after the step, where the PID raised it to 70.5).
#: Measured on the +50 % load step of ``benchmarks/bench_controllers.py`` with the default design
#: re-chosen for each class, aerospace_fcs_20kn / wang2021 deviated 0.109 / 1.46 mm (0.5 %),
#: 0.0962 / 1.31 mm (2 %), 0.0863 / 1.24 mm (5 %), 0.0813 / 1.20 mm (10 %), 0.0795 / 1.17 mm
#: (20 %); the PID 0.0939 / 1.95 mm. A 10-bit quantisation class (0.056 %) gave the aerospace
#: model 0.39 mm and, under a plant-input gain of 1.5, a 5 % step that dipped 0.9 mm below its
#: start (``eha-design check``, earlier design rules).
CURRENT_NOISE_FRACTION = 0.05

#: The Kalman states held constant by the model (random walks of the process noise).
DISTURBANCES = ("force", "flow", "command_offset")

__all__ = ["CascadeModel", "KalmanDesign", "LoopAnalysis", "RESIDUAL_MIN_FREQUENCY", "ROOT_MATCH",
           "cascade_data", "cascade_model", "continuous_root", "controller_data", "loop_analysis",
           "loop_matrices", "residual_modes", "residual_threshold",
           "kalman_design", "noise_levels"]


@dataclass(frozen=True)
class CascadeModel:
    """The linear cascade over one sample (see the module docstring).

    ``A, B, c0``: continuous ``X' = A X + B u + c0`` on :data:`KALMAN_LABELS` (the previous
    command's row and column are 0: the sample map, not the flow, sets it); ``Phi, Gamma,
    gamma0``: its exact ZOH over ``Ts`` with the command reaching the drive ``delay``
    [samples] after the sample instant (``Phi``'s last column is ``Gamma_prev``, the previous
    command's share; ``Gamma`` is ``Gamma_cur`` and 1 into the memory of the command);
    ``C`` (3 x NK): the measurements; ``acc`` (NK): the acceleration row (``x'' = acc . X +
    acc0``).
    """

    A: np.ndarray
    B: np.ndarray
    c0: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray
    gamma0: np.ndarray
    C: np.ndarray
    acc: np.ndarray
    acc0: float
    Ts: float
    filtered: bool
    #: The computation delay [samples] in [0, 1] (``Design.computation_delay / Ts``).
    delay: float = 0.0

    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F, G)``: ``[X; 1]`` over one sample is ``F [X; 1] + G u``,
        ``F = [[Phi, gamma0], [0, 1]]``, ``G = [Gamma; 0]``."""
        F = np.zeros((NK + 1, NK + 1))
        F[:NK, :NK], F[:NK, NK], F[NK, NK] = self.Phi, self.gamma0, 1.0
        return F, np.append(self.Gamma, 0.0)

    def prediction(self, horizon: int = HORIZON) -> list[tuple[np.ndarray, np.ndarray]]:
        """``[(P_j, H_j)]`` for j = 0..horizon: :data:`PREDICTED` at k+j = ``P_j [X; 1] + H_j u``
        with u held over the horizon."""
        T = np.zeros((len(PREDICTED), NK + 1))
        T[2, :NK], T[2, NK] = self.acc, self.acc0
        for row, name in enumerate(PREDICTED):
            if name != "a":
                T[row, KALMAN_IDX[name]] = 1.0
        F, G = self.augmented()
        out, Fj, Sj = [], np.eye(NK + 1), np.zeros(NK + 1)
        for _ in range(horizon + 1):
            out.append((T @ Fj, T @ Sj))
            Sj = F @ Sj + G
            Fj = F @ Fj
        return out


def _check_design_inputs(model, design):
    for name in ("speed_loop", "current_loop"):
        if getattr(design, name).sample_time:
            # the prediction model integrates continuous drive loops; a discrete drive loop
            # would need its own ZOH model
            raise DesignError(f"the cascade law models continuous drive loops; "
                              f"design.{name}.sample_time must be 0 (received "
                              f"{getattr(design, name).sample_time!r} s)")


def cascade_model(model, design, *, filtered: bool | None = None,
                  sample_time: float | None = None) -> CascadeModel:
    """The linear ZOH model of the cascade of ``model`` under ``design``'s inner loops.

    Parameters
    ----------
    model : Model
        The plant the controller believes in.
    design : Design
        Its inner-loop gains, sample time and feedback filter are used.
    filtered : bool, optional
        Whether the position is measured through the filter (default: ``feedback_filter_hz > 0``).
    sample_time : float, optional
        Ts [s] (default ``design.sample_time``).

    Returns
    -------
    CascadeModel
    """
    _check_design_inputs(model, design)
    Ts = float(design.sample_time if sample_time is None else sample_time)
    filt = design.feedback_filter_hz > 0 if filtered is None else bool(filtered)
    delay = float(getattr(design, "computation_delay", 0.0)) / Ts
    if not 0.0 <= delay <= 1.0:
        raise DesignError(f"design.computation_delay must lie in [0, {Ts:g}] s (one sample); "
                          f"received {delay * Ts!r} s")
    key = (tuple(model.value(k) for k in DYNAMIC_KEYS), design.speed_loop.kp, design.speed_loop.ki,
           design.current_loop.kp, design.current_loop.ki, design.feedback_filter_hz, filt, Ts,
           model.motor.bus_voltage, model.motor.current_limit, delay)
    return _cascade_model(key)


@lru_cache(maxsize=256)
def _cascade_model(key) -> CascadeModel:
    p, kps, kis, kpc, kic, fhz, filt, Ts, _, _, delay = key
    ne = N_ESTIMATED
    wc = 2 * math.pi * max(fhz, 1e-9)
    n9 = N_DRIVE_STATES
    # the plant with its unsaturated drive (speed, current loops, filter):
    # c' = A9 c + Bu u + BF F + BQ Q + c0, linear in all of them
    lin = drive_rhs_function(bool(filt))(c=np.zeros(n9), u=0, force=0, flow=0, p=np.array(p),
                                          loop_gains=[kps, kis, kpc, kic], omega_c=wc)
    A9 = np.asarray(lin["A"], dtype=float)
    Bu, BF, BQ, c0 = (np.asarray(lin[k], dtype=float).ravel()
                      for k in ("B_u", "B_force", "B_flow", "c0"))
    A = np.zeros((ne, ne))
    A[:n9, :n9] = A9
    A[:n9, KALMAN_IDX["force"]] = BF
    A[:n9, KALMAN_IDX["flow"]] = BQ
    A[:n9, KALMAN_IDX["command_offset"]] = Bu
    if not filt:
        # the filter is not in the loop: give its (unmeasured, unused) states a decay so the
        # model stays detectable
        for k in ("filter_y", "filter_dy"):
            A[KALMAN_IDX[k], KALMAN_IDX[k]] = -1.0 / Ts
    B = np.zeros(ne)
    B[:n9] = Bu
    c0v = np.zeros(ne)
    c0v[:n9] = c0
    Phi_e, G = zoh(A, np.column_stack([B, c0v]), Ts)
    g_cur, g_prev = G[:, 0], np.zeros(ne)
    if delay > 0:
        # the exact split of the held command (Astrom & Wittenmark sec. 2.3): the previous
        # command over the first delay * Ts, the new one over the rest
        g_cur, g_prev = split_zoh(A, B, Ts)(delay) if delay < 1 else (np.zeros(ne), G[:, 0])
    mem = KALMAN_IDX["previous_command"]
    Phi = np.zeros((NK, NK))
    Phi[:ne, :ne], Phi[:ne, mem] = Phi_e, g_prev
    Gamma = np.zeros(NK)
    Gamma[:ne], Gamma[mem] = g_cur, 1.0
    C = np.zeros((len(MEASUREMENTS), NK))
    C[0, KALMAN_IDX["filter_y" if filt else "x"]] = 1.0
    C[1, KALMAN_IDX["omega"]] = C[2, KALMAN_IDX["i"]] = 1.0
    acc = np.zeros(NK)
    acc[:ne] = A[KALMAN_IDX["v"]]
    A_full = np.zeros((NK, NK))
    A_full[:ne, :ne] = A
    return CascadeModel(A_full, np.append(B, 0.0), np.append(c0v, 0.0), Phi, Gamma,
                        np.append(G[:, 1], 0.0), C, acc, float(c0v[KALMAN_IDX["v"]]), Ts, filt,
                        float(delay))


def noise_levels(model, design) -> tuple[float, float, float]:
    """Default measurement noise (standard deviations) ``(position [m], speed [rad/s], current
    [A])`` from the design's Kalman block, or from the model's ranges when it has none.

    The defaults are stated sensor classes, scaled by the actuator: a 16-bit position sensor over
    the stroke and a 12-bit speed measurement over the no-load speed ``U_bus/Ke``, each
    quantisation step ``q`` giving a standard deviation ``q / sqrt(12)``; the current as a PWM
    drive measures it, with ripple and commutation noise well above its converter's
    quantisation: :data:`CURRENT_NOISE_FRACTION` of the current limit.
    """
    kb = getattr(design, "cascade", None)
    if kb is not None and kb.position_noise:
        return kb.position_noise, kb.speed_noise, kb.current_noise
    m = model.motor
    return (model.cylinder.stroke / 2**16 / math.sqrt(12),
            m.bus_voltage / m.back_emf_constant / 2**12 / math.sqrt(12),
            CURRENT_NOISE_FRACTION * m.current_limit)


@dataclass(frozen=True)
class KalmanDesign:
    """Steady-state Kalman filter of a :class:`CascadeModel` in current-estimator form.

    ``M`` (NK x 3): ``X_hat = X_bar + M (y - C X_bar)`` (its row of the previous command is 0:
    that state is known); ``error_poles``: eigenvalues of ``(I - M C) Phi`` on the
    :data:`N_ESTIMATED` estimated states (z-plane); ``rates`` their continuous decay rates
    ``-ln|z|/Ts`` [1/s];
    ``slowest_rate`` [1/s] the smallest over the states the controller uses (the filter's
    states are left out when there is no filter); ``disturbance_weight`` the dimensionless
    weight found for the disturbance random walks.
    """

    M: np.ndarray
    error_poles: np.ndarray
    rates: np.ndarray
    slowest_rate: float
    target_rate: float
    disturbance_weight: float
    R: np.ndarray
    Q: np.ndarray


def _scales(model) -> np.ndarray:
    """A natural magnitude of each Kalman state (SI), for the process-noise weights."""
    m, r = model.motor, model.ratings
    w_max = m.bus_voltage / m.back_emf_constant
    stroke = model.cylinder.stroke
    return np.array([stroke, r.speed, r.pressure, w_max, m.current_limit, m.current_limit,
                     m.bus_voltage, stroke, r.speed, r.force,
                     model.pump.displacement * w_max, w_max])


def _kalman(cmod: CascadeModel, Q: np.ndarray, R: np.ndarray):
    # scipy.linalg only when a filter is designed (command-line start-up imports this module)
    from scipy.linalg import solve_discrete_are

    # the filter estimates the first N_ESTIMATED states; the previous command it knows (its
    # share of the sample, Phi's last column, is a known input): the gain on it is 0
    ne = N_ESTIMATED
    Phi, C = cmod.Phi[:ne, :ne], cmod.C[:, :ne]
    P = solve_discrete_are(Phi.T, C.T, Q, R)
    S = C @ P @ C.T + R
    M = np.linalg.solve(S.T, (P @ C.T).T).T
    E = (np.eye(ne) - M @ C) @ Phi
    z = np.linalg.eigvals(E)
    return np.vstack([M, np.zeros((NK - ne, M.shape[1]))]), z


def kalman_design(model, cmod: CascadeModel, target_rate: float,
                  noise: tuple[float, float, float] | None = None,
                  plant_noise: float = 1e-4) -> KalmanDesign:
    """The Kalman gain whose disturbance estimate settles at ``target_rate`` [1/s].

    Measurement noise ``R = diag(noise^2)``; process noise ``Q = diag((w s)^2)`` with ``s`` the
    natural magnitude of each state (stroke, rated speed and pressure, no-load speed, current
    limit, bus voltage, rated force, full pump flow) and ``w = plant_noise`` for the nine drive
    states (model error per sample) and ``w = rho`` for the three disturbances, ``rho`` found by
    bisection (log scale) so that the slowest error pole has the decay rate ``target_rate``
    (or as close as the model allows: the result states what was reached).

    Raises
    ------
    DesignError
        On a non-positive target or noise level, or if the Riccati equation has no stabilising
        solution (e.g. an unobservable disturbance).
    """
    if not (math.isfinite(target_rate) and target_rate > 0):
        raise DesignError(f"observer target rate must be > 0 1/s; received {target_rate!r}")
    noise = noise_levels(model, None) if noise is None else noise
    for name, v in zip(MEASUREMENTS, noise, strict=True):
        if not (math.isfinite(v) and v > 0):
            raise DesignError(f"design.cascade {name} noise must be > 0; received {v!r}")
    R = np.diag(np.square(noise))
    s = _scales(model)
    used = [k for k in range(N_ESTIMATED)
            if cmod.filtered or KALMAN_LABELS[k] not in ("filter_y", "filter_dy")]

    def attempt(log_rho):
        w = np.full(N_ESTIMATED, plant_noise)
        for name in DISTURBANCES:
            w[KALMAN_IDX[name]] = 10.0**log_rho
        Q = np.diag((w * s) ** 2)
        try:
            M, z = _kalman(cmod, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"Kalman design: no stabilising Riccati solution ({exc})") from exc
        rates = -np.log(np.maximum(np.abs(z), 1e-300)) / cmod.Ts
        return M, z, rates, Q

    def slowest(rates, z):
        # the filter's decoupled states (no filter) keep their model decay: leave them out
        E_used = rates if cmod.filtered else _rates_used(cmod, z, rates, used)
        return float(np.min(E_used))

    def attempt_near(mid, lo, hi):
        # the Riccati solver can fail on an ill-conditioned weight (measured on
        # aerospace_fcs_20kn with a noisy current class): try points nearby inside (lo, hi)
        # before giving up, the bisection only needs one on each side of the target
        err = None
        for shift in _RETRY_SHIFTS:
            x = mid + shift * (hi - lo)
            try:
                return x, attempt(x)
            except DesignError as exc:
                err = exc
        raise err

    lo, hi = -12.0, 0.0
    best = reached = None  # the last attempt; the last one that reached the target
    for _ in range(40):
        mid, (M, z, rates, Q) = attempt_near(0.5 * (lo + hi), lo, hi)
        r = slowest(rates, z)
        best = (M, z, rates, Q, mid, r)
        if r < target_rate:
            lo = mid
        else:
            hi, reached = mid, best
        if hi - lo < 1e-3:
            break
    # the smallest weight found whose slowest mode is at least the target rate, if any
    M, z, rates, Q, log_rho, r = reached or best
    return KalmanDesign(M, z, rates, r, float(target_rate), 10.0**log_rho, R, Q)


#: Where :func:`kalman_design` retries a weight whose Riccati solve failed: offsets from the
#: bisection's midpoint, as fractions of its bracket (all inside it).
_RETRY_SHIFTS = (0.0, 0.05, -0.05, 0.15, -0.15, 0.3, -0.3)


def _rates_used(cmod, z, rates, used):
    """Decay rates of the error modes excluding the decoupled filter modes (no filter)."""
    dummy = math.exp(-1.0)  # the filter states' model decay -1/Ts over one sample
    keep = np.abs(np.abs(z) - dummy) > 1e-9
    return rates[keep] if keep.any() else rates


#: Residualised modes are those above this fraction of the Nyquist rate pi/Ts [-]: a held
#: command per sample cannot follow an oscillation of a few samples per period.
RESIDUAL_MIN_FREQUENCY = 0.3


def residual_modes(cmod: CascadeModel, damping: float, min_frequency: float = 0.0
                   ) -> list[tuple[complex, np.ndarray, np.ndarray]]:
    """The oscillatory modes of the model over one sample whose damping ratio is below
    ``damping`` and whose frequency is above :data:`RESIDUAL_MIN_FREQUENCY` of the Nyquist
    rate, or above ``min_frequency`` [rad/s] where that is positive and lower (a mode far
    above the surface's bandwidth, at a high sample rate: ``CascadeGains.residual_frequency``,
    :func:`eha_design.tuning.defaults.default_cascade_gains`): ``[(z, v, w)]``,
    the eigenvalue of ``F = [[Phi, gamma0], [0, 1]]`` (``[X; 1]`` over
    one sample, u = 0) with its right and left eigenvectors (``w F = z w``, ``w v = 1``), both
    members of each conjugate pair.

    The damping and frequency are those of the continuous mode ``s`` of ``cmod.A`` with
    ``exp(s Ts) = z`` (:func:`continuous_root`), not of the principal ``ln(z) / Ts``: a mode
    above the Nyquist rate shows at an alias whose damping ratio is the true decay rate over
    the alias frequency, larger than its own. The stiff clamp of ``tests/data`` (hydraulic mode
    4576 rad/s, damping 0.040, 7.3 times the 628 rad/s Nyquist rate) aliases to 490 rad/s with
    damping 0.377; judged by the alias it was not residualised and no cell of the default's
    grid was robust (Ms 5.0 at best, delay margin 0.16 samples; docs/controllers.md).
    """
    if not damping > 0:
        return []
    F, _ = cmod.augmented()
    ev, V = np.linalg.eig(F)
    evl, Wl = np.linalg.eig(F.T)
    roots = np.linalg.eigvals(cmod.A)
    threshold = residual_threshold(cmod.Ts, min_frequency)
    out = []
    for k, z in enumerate(ev):
        if abs(z.imag) <= 1e-9 * max(abs(z), 1e-300) or abs(z) == 0:
            continue
        s = continuous_root(cmod, z, roots)
        wn, zeta = abs(s), -s.real / abs(s)
        if zeta < damping and wn > threshold:
            m = int(np.argmin(np.abs(evl - z)))
            v, w = V[:, k], Wl[:, m]
            vw = w @ v
            if abs(vw) < 1e-12 * np.linalg.norm(v) * np.linalg.norm(w):
                raise DesignError(f"residual mode at {wn:.4g} rad/s: defective eigenvector")
            out.append((complex(z), v, w / vw))
    return out


def residual_threshold(Ts: float, min_frequency: float = 0.0) -> float:
    """The frequency [rad/s] above which :func:`residual_modes` counts a mode:
    :data:`RESIDUAL_MIN_FREQUENCY` of the Nyquist rate ``pi / Ts``, or ``min_frequency`` where
    that is positive and lower."""
    threshold = RESIDUAL_MIN_FREQUENCY * math.pi / Ts
    return min(threshold, min_frequency) if min_frequency > 0 else threshold


def continuous_root(cmod: CascadeModel, z: complex, roots: np.ndarray | None = None) -> complex:
    """The continuous mode ``s`` [1/s] of ``cmod.A`` (eigenvalues ``roots``, computed when not
    given) whose sample ``exp(s Ts)`` is nearest ``z``, an eigenvalue of ``Phi``: the mode
    itself, also where it lies above the Nyquist rate and ``ln(z) / Ts`` gives its alias;
    ``ln(z) / Ts`` where no root of ``A`` samples to within :data:`ROOT_MATCH` of ``z``."""
    roots = np.linalg.eigvals(cmod.A) if roots is None else np.asarray(roots)
    if roots.size:
        gap = np.abs(np.exp(roots * cmod.Ts) - z)
        k = int(np.argmin(gap))
        if gap[k] <= ROOT_MATCH:
            return complex(roots[k])
    return complex(np.log(complex(z)) / cmod.Ts)


#: Largest ``|exp(s Ts) - z|`` at which :func:`continuous_root` takes a root ``s`` of ``A`` as
#: the mode of the eigenvalue ``z`` of ``Phi`` (both computed in floating point) [-].
ROOT_MATCH = 1e-6


def controller_data(cmod: CascadeModel, kal: KalmanDesign, horizon: int = HORIZON,
                    residual_damping: float = 0.0, residual_frequency: float = 0.0
                    ) -> np.ndarray:
    """The data vector of the graph's cascade controller (layout :func:`data_layout`).

    With ``residual_damping > 0`` the modes of :func:`residual_modes` are *residualised* in the
    prediction ``P_j [X; 1] + H_j u``: their free oscillation is left out of ``P_j`` (the
    projection ``I - sum v w`` on ``[X; 1]``) and their forced response to the held ``u`` is
    replaced by its steady value (``H_j`` gains ``T v z^j (w G)/(1 - z)``). At ``j = 0`` (the
    estimates now, which the surface and the limits use) the command is the one applied over
    the last sample: the graph reads ``P_0 [X; 1] + H_0 u_prev`` (``H_0 = 0`` without
    residualised modes). An equilibrium is then predicted exactly as before (the law stays
    offset-free), but the law no longer fights an oscillation it cannot follow with one held
    command per sample: the mode keeps the plant's own damping instead of a loop gain peak at
    its frequency (the lightly damped rig: docs/controllers.md).
    """
    layout = data_layout(horizon)
    out = np.zeros(data_size(horizon))

    def put(name, M):
        off, shape = layout[name]
        M = np.asarray(M, dtype=float).reshape(shape)
        out[off:off + M.size] = M.ravel(order="F")

    put("Phi", np.column_stack([cmod.Phi, cmod.gamma0]))
    put("Gamma", cmod.Gamma)
    put("M", kal.M)
    pred = cmod.prediction(horizon)
    modes = residual_modes(cmod, residual_damping, residual_frequency)
    if modes:
        T, G = pred[0][0], cmod.augmented()[1]
        proj = np.eye(NK + 1) - sum(np.real(np.outer(v, w)) for _, v, w in modes)
        pred = [(P @ proj, H + sum(np.real(T @ v * z**j * (w @ G) / (1 - z))
                                   for z, v, w in modes))
                for j, (P, H) in enumerate(pred)]
    for j, (P, H) in enumerate(pred):
        put(f"P{j}", P)
        put(f"H{j}", H)
    if not np.isfinite(out).all():
        raise DesignError("cascade controller data are not finite (model or gains out of range)")
    return out



def cascade_data(model, design, controller: str = "dvsmc", *, filtered: bool | None = None
                 ) -> np.ndarray:
    """The data vector of the cascade controller for ``model`` under ``design`` (cached).

    :func:`cascade_model` of the model, :func:`kalman_design` with the design's
    ``[design.cascade]`` noise levels and disturbance rate, :func:`controller_data` over its
    horizon. ``controller`` is accepted for symmetry with the graph (the data do not depend on
    the surface).
    """
    kb = design.cascade
    if kb is None:
        raise DesignError("the cascade law needs a [design.cascade] block")
    cmod = cascade_model(model, design, filtered=filtered)
    key = (*_kalman_key(model, cmod, kb), kb.horizon, kb.residual_damping,
           kb.residual_frequency)
    return _data_cached(key, cmod, model, kb).copy()


_DATA: dict = {}


def _data_cached(key, cmod, model, kb):
    if key not in _DATA:
        if len(_DATA) > 256:
            _DATA.clear()
        _DATA[key] = controller_data(cmod, _kalman_cached(model, cmod, kb), kb.horizon,
                                     kb.residual_damping, kb.residual_frequency)
    return _DATA[key]


_KAL: dict = {}


def _kalman_key(model, cmod, kb) -> tuple:
    """What the Kalman design depends on: the model (by content), the noise and the rate."""
    return (cmod.Phi.tobytes(), cmod.C.tobytes(), tuple(_scales(model)), kb.disturbance_rate,
            kb.position_noise, kb.speed_noise, kb.current_noise)


def _kalman_cached(model, cmod, kb) -> KalmanDesign:
    """:func:`kalman_design` for the design's block, cached by the model's content."""
    key = _kalman_key(model, cmod, kb)
    if key not in _KAL:
        if len(_KAL) > 256:
            _KAL.clear()
        _KAL[key] = kalman_design(model, cmod, kb.disturbance_rate,
                                  (kb.position_noise, kb.speed_noise, kb.current_noise))
    return _KAL[key]


#: Settling band of :attr:`LoopAnalysis.step_settling_s`, a fraction of the step [-] (the
#: band of the step metrics, ``sim.metrics``).
SETTLING_BAND = 0.01
#: The linear step and load-step records of :func:`loop_analysis` last until the slowest
#: closed-loop mode's envelope ``rho^k`` has decayed to this fraction (9.2 of its time
#: constants), at least ``20 / omega_n``: a loop whose slowest pole is slower than the
#: surface overshoots after ``10 / omega_n`` (a high-inertia EHA: 60 % at 6 s, its record
#: was 2.6 s; docs/controllers.md).
STEP_RECORD_DECAY = 1e-4
#: ... and at most this many ``1 / omega_n`` (a loop this slow is reported as not settled).
STEP_RECORD_MAX = 1000.0


@dataclass(frozen=True)
class LoopAnalysis:
    """The linear sampled loop of the cascade law on a plant (inside the boundary layer, limits
    inactive): ``spectral_radius`` of the closed loop [-] (constant-disturbance modes left out),
    ``ms`` the peak input sensitivity at the held command over ``0 < omega <= pi/Ts`` [-] and
    ``omega_ms`` where it peaks [rad/s] (both from
    :func:`eha_design.controller.margins.margins_from_loop`, as the check's),
    ``observer_slowest_rate`` [1/s]."""

    spectral_radius: float
    ms: float
    omega_ms: float
    observer_slowest_rate: float
    #: Overshoot of the linear loop's response to a small reference step [fraction of the step],
    #: over the record of :data:`STEP_RECORD_DECAY` (as the load deviation and the settling).
    step_overshoot: float
    #: Gain margin [-] and delay margin [samples] of the loop broken at the held command
    #: (:func:`eha_design.controller.margins.margins_from_loop`, the check's numbers).
    gain_margin: float = math.nan
    delay_margin_samples: float = math.nan
    #: Peak position deviation of the linear loop after a step of the force opposing extension,
    #: per newton [m/N] (the load-step rejection the default design ranks by).
    load_deviation: float = math.nan
    #: Settling time of the linear loop's step response [s]: the time of its last sample
    #: outside :data:`SETTLING_BAND` of the step (the reference steps at sample 0; 0 if none is;
    #: the last sample of the record, :data:`STEP_RECORD_DECAY`, if it has not settled by then).
    #: The last entry into the band lies within the following sample.
    step_settling_s: float = math.nan
    #: Spectral radius with one more sample of delay at the held command [-]
    #: (:func:`eha_design.controller.margins.delayed_spectral_radius`).
    delayed_spectral_radius: float = math.nan
    #: The continuous-delay number ``PM / omega_c`` [samples] the delay margin was before it
    #: became the exact loop's (:func:`eha_design.controller.margins.exact_delay_margin`).
    continuous_delay_margin_samples: float = math.nan


@lru_cache(maxsize=32)
def _loop_jacobian(controller, reaching, horizon, sample_time, filtered) -> ca.Function:
    """Exact Jacobians of the cascade controller at rest, limits inactive (cached per
    structure): ``J(y, x_prev, u_prev, r, data, gains, move_weight, kp) -> (du/d(y, x_prev,
    u_prev), dx_hat/d(y, x_prev, u_prev), du/dr)``."""
    f = controller_function(controller, reaching, horizon, sample_time, filtered)
    y, xp, up, r = ca.SX.sym("y", 3), ca.SX.sym("xp", NK), ca.SX.sym("up"), ca.SX.sym("r")
    data = ca.SX.sym("data", f.size1_in(4))
    gains = ca.SX.sym("gains", f.size1_in(5))
    lam, kp = ca.SX.sym("lam"), ca.SX.sym("kp")
    u, _, xh = f(ca.vertcat(r, 0, 0, 0), y, xp, up, data, gains, lam, ca.DM([1e300, 1e300]), kp,
                 1e300, 1.0)
    v = ca.vertcat(y, xp, up)
    return ca.Function("cascade_loop_jacobian", [y, xp, up, r, data, gains, lam, kp],
                       [ca.jacobian(u, v), ca.jacobian(xh, v), ca.jacobian(u, r)])


def loop_matrices(cm_plant: CascadeModel, Cp: np.ndarray, uy, ux, uu, xy, xx, xu):
    """``(A, B, Cu)`` of the linear sampled loop: the plant's cascade ``cm_plant`` measured by
    ``Cp`` (rows: the controller's measurements), the controller linearised as
    ``u_k = uy y_k + ux x_hat_{k-1} + uu u_{k-1}``, ``x_hat_k = xy y_k + xx x_hat_{k-1} + xu
    u_{k-1}``. State ``(X_k, x_hat_{k-1}, u_{k-1}) -> (X_{k+1}, x_hat_k, u_k)``; the input
    ``d_k`` adds to the held command on the plant side, the output is ``u_k`` (the loop broken
    at the plant input: ``S = 1 + Cu (zI - A)^-1 B``)."""
    n = 2 * NK + 1
    A = np.zeros((n, n))
    u_X, x_X = uy @ Cp, xy @ Cp
    A[:NK, :NK] = cm_plant.Phi + np.outer(cm_plant.Gamma, u_X)
    A[:NK, NK:2 * NK] = np.outer(cm_plant.Gamma, ux)
    A[:NK, -1] = cm_plant.Gamma * uu
    A[NK:2 * NK, :NK], A[NK:2 * NK, NK:2 * NK], A[NK:2 * NK, -1] = x_X, xx, xu
    A[-1, :NK], A[-1, NK:2 * NK], A[-1, -1] = u_X, ux, uu
    B = np.zeros(n)
    B[:NK] = cm_plant.Gamma
    return A, B, np.concatenate([u_X, ux, [uu]])


def loop_analysis(plant, model, design, controller: str = "dvsmc", *,
                  n_freq_margins: int = 1500) -> LoopAnalysis:
    """Linearise the cascade law (its CasADi function, by exact Jacobians) on ``plant``'s ZOH
    cascade model while it believes ``model``; the design's gains and ``[design.cascade]``.

    A second route to the closed loop beside the whole-graph linearisation of
    :mod:`eha_design.verify.closed_loop`: here the plant is the exact ZOH of the linear cascade
    (no RK4, no limits), which is what the default design is tuned on. Ms and the margins are
    :func:`eha_design.controller.margins.margins_from_loop`'s on ``n_freq_margins`` points per
    four decades; the delay margin is that of the exact loop with a fractional extra delay
    (:func:`eha_design.controller.margins.exact_delay_margin` on this ZOH model's split).
    With a computation delay (``design.computation_delay``) the plant is fed the split command
    (:func:`cascade_model`) and the loop is broken at the command before the delay, so Ms, the
    margins and the step records are those of the delayed loop; the delay margin is the extra
    delay beyond it.
    """
    kb = design.cascade
    cm_ctrl = cascade_model(model, design)
    cm_plant = cascade_model(plant, design)
    data = cascade_data(model, design, controller)
    block = getattr(design, controller)
    gains = [getattr(block, str(s)) for s in laws.GAINS[controller]]
    J = _loop_jacobian(controller, block.reaching, kb.horizon, design.sample_time,
                       cm_ctrl.filtered)
    # a reference a hair off the state keeps sigma inside the layer but away from sign(0)
    Ju, Jx, ur = (np.asarray(v, dtype=float) for v in J(
        np.zeros(3), np.zeros(NK), 0.0, 1e-9 * model.cylinder.stroke, data, gains,
        kb.move_weight, design.speed_loop.kp))
    # the law linearised: u and x_hat in terms of (y, x_prev, u_prev)
    law = (Ju[0, :3], Ju[0, 3:3 + NK], Ju[0, -1], Jx[:, :3], Jx[:, 3:3 + NK], Jx[:, -1])
    A, B, Cu = loop_matrices(cm_plant, cm_plant.C, *law)
    n = A.shape[0]
    ev = np.linalg.eigvals(A)
    ev = ev[np.abs(ev - 1.0) > 1e-9]  # the plant's constant disturbances (not controllable)
    rho = float(np.max(np.abs(ev)))
    Ts = design.sample_time
    kal = _kalman_cached(model, cm_ctrl, kb)
    # unit reference step from rest and a unit step of the plant's force disturbance (its
    # estimate starts at 0), over at least 20 time constants of the surface, longer until the
    # slowest closed-loop mode has decayed to STEP_RECORD_DECAY (at most STEP_RECORD_MAX)
    Br = np.zeros(n)
    Br[:NK] = cm_plant.Gamma * float(ur[0, 0])
    Br[-1] = float(ur[0, 0])
    zf = np.zeros(n)
    zf[KALMAN_IDX["force"]] = 1.0
    n_rec = 2 * (int(10.0 / (block.omega_n * Ts)) + 1)
    if 0.0 < rho < 1.0:
        n_slow = math.ceil(math.log(STEP_RECORD_DECAY) / math.log(rho))
        n_rec = max(n_rec, min(n_slow, int(STEP_RECORD_MAX / (block.omega_n * Ts))))
    x = KALMAN_IDX["x"]
    y = _output_record(A, np.zeros(n), Br, x, n_rec)
    yf = _output_record(A, zf, np.zeros(n), x, n_rec)
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLING_BAND)
    settle = int(outside[-1]) + 1 if outside.size else 0
    peak = float(np.max(y))
    load = float(np.max(np.abs(yf)))
    # the delay margin of the exact sampled loop with the held command split by the delay
    # (controller.margins.exact_delay_margin), not the continuous delay at a crossover
    ne = N_ESTIMATED
    split = split_zoh(cm_plant.A[:ne, :ne], cm_plant.B[:ne], Ts)
    undelayed = None
    if cm_plant.delay > 0:
        # the margin is the extra delay beyond the computation delay the law was designed
        # for: the same controller on the plant without it, delayed by base + d
        cm0 = cascade_model(plant, design.replace(computation_delay=0.0))
        undelayed = loop_matrices(cm0, cm0.C, *law)
    mg = margins_from_loop(A, B, Cu, Ts, n_freq=n_freq_margins, delay_split=split,
                           plant_index=np.arange(ne), delay_base=cm_plant.delay,
                           undelayed=undelayed)
    return LoopAnalysis(rho, float(mg.ms), float(mg.ms_frequency),
                        kal.slowest_rate, max(peak - 1.0, 0.0), float(mg.gain_margin),
                        float(mg.delay_margin_samples), load, settle * Ts,
                        float(mg.delayed_spectral_radius),
                        float(mg.continuous_delay_margin_s / Ts))


def _output_record(A, z0, b, idx: int, n: int, block: int = 256) -> np.ndarray:
    """``z_k[idx]`` for ``k = 1..n`` of ``z_{k+1} = A z_k + b`` from ``z0``, in blocks of
    ``block`` samples: ``z_{m+j}[idx] = (A^j)[idx] z_m + sum_{i<j} (A^i b)[idx]``, one
    matrix-vector product per block instead of one per sample."""
    m = max(min(block, n), 1)
    rows = np.empty((m + 1, A.shape[0]))
    rows[0] = np.eye(A.shape[0])[idx]
    for j in range(m):
        rows[j + 1] = rows[j] @ A
    forced = np.cumsum(rows[:-1] @ b)
    Am = np.linalg.matrix_power(A, m)
    bm = np.zeros_like(z0, dtype=float)
    for _ in range(m):
        bm = A @ bm + b
    out = np.empty(((n + m - 1) // m) * m)
    z = np.asarray(z0, dtype=float)
    for start in range(0, n, m):
        out[start:start + m] = rows[1:] @ z + forced
        z = Am @ z + bm
    return out[:n]

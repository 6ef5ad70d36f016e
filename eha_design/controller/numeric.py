"""The controller's numbers without SymPy: the gain order of each law, the reduced-model
coefficients of a plant, and the layout of the cascade law's Kalman state and data vector.

What the simulator needs on every run, kept apart from the symbolic modules
(:mod:`eha_design.controller.laws` and :mod:`eha_design.controller.cascade_law` re-export
every name here) so that a process that finds its derivations in the disk cache
(:mod:`eha_design.diskcache`) never imports SymPy: on a cache miss
:func:`model_coefficients` imports the symbolic plant to evaluate its reduced form.

Examples
--------
>>> LAW_GAIN_NAMES["smc"]
('omega_n', 'xi', 'epsilon', 'phi', 'k_exp')
>>> KALMAN_IDX["force"], NK, data_size(HORIZON)
(9, 13, 654)
"""

from __future__ import annotations

import numpy as np

from ..diskcache import cached
from ..errors import DesignError
from ..model.numeric import parameter_vector

__all__ = ["HORIZON", "KALMAN_IDX", "KALMAN_LABELS", "KALMAN_UNITS", "LAW_GAIN_NAMES",
           "LAW_KINDS", "MAX_HORIZON", "MEASUREMENTS", "NK", "N_ESTIMATED", "PREDICTED",
           "controller_coefficients", "data_layout", "data_size", "gain_vector",
           "model_coefficients"]

# --------------------------------------------------------------------------- the laws' gains

#: Law kinds: the derived laws and the paper's printed Eq. 14 / Eq. 21.
LAW_KINDS = ("smc", "dvsmc", "eq14", "eq21")
#: Gain names per law kind, in the order of the ``gains`` input and of :func:`gain_vector`
#: (the names of the SymPy symbols :data:`eha_design.controller.laws.GAINS`).
LAW_GAIN_NAMES = {
    "dvsmc": ("omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi", "k_exp"),
    "smc": ("omega_n", "xi", "epsilon", "phi", "k_exp"),
    "eq21": ("omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi", "k_exp"),
    "eq14": ("omega_n", "xi", "epsilon", "phi", "k_exp"),
}
#: Which design block holds a law kind's gains.
_BLOCK = {"dvsmc": "dvsmc", "eq21": "dvsmc", "smc": "smc", "eq14": "smc"}


def _check_kind(kind: str) -> str:
    if kind not in LAW_KINDS:
        raise DesignError(f"law kind must be one of {LAW_KINDS}; received {kind!r}")
    return kind


def model_coefficients(model, p: np.ndarray | None = None) -> np.ndarray:
    """``[g3, A1, A2, A3]`` of the reduced form for ``model`` (the order of
    :data:`eha_design.controller.laws.MODEL_COEFFS`),
    evaluated by :func:`eha_design.model.plant.coefficient_function` (``p``: the model's
    :func:`~eha_design.model.numeric.parameter_vector`, if already at hand).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> np.round(model_coefficients(load_model("wang2021")), 2).tolist()
    [12.74, -0.0, -37008.88, -175.62]
    """
    p = parameter_vector(model) if p is None else p
    # cached on disk by the parameters: a new process then needs no SymPy derivation
    return np.array(cached("model_coefficients", tuple(p.tolist()), lambda: _evaluate(p)))


def _evaluate(p: np.ndarray) -> np.ndarray:
    from ..model.plant import coefficient_function  # SymPy: only when the cache has no entry

    return np.asarray(coefficient_function()(p), dtype=float).ravel()


def controller_coefficients(model, design=None, p: np.ndarray | None = None) -> np.ndarray:
    """``[g3, A1, A2, A3]`` of the controller's model: the plant's, time-scaled by
    ``design.controller_time_scale`` k (g3*k^2, A1*k^3, A2*k^2, A3*k; k = 1: the plant).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> np.round(controller_coefficients(load_model("wang2021")), 2).tolist()
    [12.74, -0.0, -37008.88, -175.62]
    """
    k = 1.0 if design is None else float(design.controller_time_scale)
    return model_coefficients(model, p) * np.array([k**2, k**3, k**2, k])


def _block(design, kind: str):
    block = getattr(design, _BLOCK[_check_kind(kind)], design)
    names = LAW_GAIN_NAMES[kind]
    missing = [n for n in names if not hasattr(block, n)]
    if missing:
        raise DesignError(f"design block for law {kind!r} lacks gain {missing[0]!r}")
    return block


def gain_vector(design, kind: str) -> np.ndarray:
    """The gains of ``kind`` from a :class:`~eha_design.design.Design` (or its block), in the
    order of :data:`LAW_GAIN_NAMES` (DV: omega_n, xi_min, xi_max, delta, epsilon, phi, k_exp;
    SMC: omega_n, xi, epsilon, phi, k_exp).

    Examples
    --------
    >>> from eha_design.design import SMCGains
    >>> gain_vector(SMCGains(omega_n=15.0, xi=0.7, epsilon=1.0, phi=0.1), "smc").tolist()
    [15.0, 0.7, 1.0, 0.1, 0.0]
    """
    block = _block(design, kind)
    return np.array([float(getattr(block, s)) for s in LAW_GAIN_NAMES[kind]])


# ------------------------------------------------------------------ the cascade law's layout

#: Default prediction horizon [samples]: a one-sample fit was fragile on lightly damped
#: hydraulic modes (the first-sample sensitivity h_1 of the acceleration is small), three
#: samples see the hydraulic response without relying on the model far ahead
#: (docs/controllers.md).
HORIZON = 3
#: Longest horizon the graph builds (each sample adds 6 prediction symbols).
MAX_HORIZON = 10


def _check_horizon(horizon) -> int:
    if isinstance(horizon, bool) or not isinstance(horizon, int) or not (
            1 <= horizon <= MAX_HORIZON):
        raise DesignError(f"horizon must be an integer in [1, {MAX_HORIZON}] samples; "
                          f"received {horizon!r}")
    return horizon



#: The states of the controller's model of the cascade (and of its Kalman filter): the nine
#: continuous states the simulation integrates within a sample (plant, speed- and current-loop
#: integral terms, feedback filter) and three offset-free disturbance states, held constant by
#: the model: the force opposing extension ``F_L + F_f`` [N], the unmodelled flow term ``Q_un``
#: [m^3/s] of the pressure equation and an offset of the speed command ``u*`` [rad/s] (what
#: the drive really receives is ``u* + d``). Three disturbances for three measurements is what
#: makes the estimate offset-free: at a steady state the predicted measurements then equal the
#: measured ones for any constant model error (a gain error at the drive input included),
#: which two disturbances cannot promise (docs/controllers.md).
#: The last state, ``previous_command`` [rad/s], is the command sent at the previous sample:
#: with a computation delay ``tau`` (``Design.computation_delay``) the drive still receives it
#: over the first ``tau`` of the sample, ``X[k+1] = Phi X[k] + Gamma_prev u[k-1] + Gamma_cur
#: u[k]`` (the exact ZOH split), so the model carries it as a state (Astrom & Wittenmark,
#: Computer-Controlled Systems, sec. 2.3). It is known, not estimated: the filter's gain on it
#: is 0, and without a delay nothing reads it.
KALMAN_LABELS = ("x", "v", "dp", "omega", "i", "speed_integral", "current_integral",
                 "filter_y", "filter_dy", "force", "flow", "command_offset", "previous_command")
KALMAN_UNITS = ("m", "m/s", "Pa", "rad/s", "A", "A", "V", "m", "m/s", "N", "m^3/s", "rad/s",
                "rad/s")
NK = len(KALMAN_LABELS)
#: The states the Kalman filter estimates: the first ``N_ESTIMATED`` (all but
#: ``previous_command``, which it knows).
N_ESTIMATED = NK - 1
KALMAN_IDX = {name: k for k, name in enumerate(KALMAN_LABELS)}
#: Measurements a drive has, in this order: position (through the feedback filter when there is
#: one) [m], motor speed [rad/s], motor current [A].
MEASUREMENTS = ("position", "omega", "i")
#: Predicted quantities, rows of the prediction matrices: position [m], velocity [m/s],
#: acceleration [m/s^2], motor speed [rad/s], speed-loop integral term [A], current [A],
#: current-loop integral term [V].
PREDICTED = ("x", "v", "a", "omega", "speed_integral", "i", "current_integral")


def data_layout(horizon: int = HORIZON) -> dict[str, tuple[int, tuple[int, int]]]:
    """Where each block of the controller's data vector sits: ``name -> (offset, shape)``.

    Blocks (matrices stored column-major, as :func:`casadi.reshape` reads them):

    - ``Phi`` (NK x NK+1): ``[Phi, gamma0]``, the ZOH model acting on ``[X; 1]`` (``gamma0``: the
      constant terms, e.g. a friction torque, over one sample);
    - ``Gamma`` (NK x 1): the ZOH input column of the held command u [rad/s];
    - ``M`` (NK x 3): the Kalman gain (current-estimator form) on :data:`MEASUREMENTS`;
    - ``P{j}`` (7 x NK+1), ``H{j}`` (7 x 1), j = 0..horizon: the :data:`PREDICTED` quantities at
      ``k + j`` are ``P_j [X_hat; 1] + H_j u``.
    """
    _check_horizon(horizon)
    blocks = [("Phi", (NK, NK + 1)), ("Gamma", (NK, 1)), ("M", (NK, len(MEASUREMENTS)))]
    for j in range(horizon + 1):
        blocks += [(f"P{j}", (len(PREDICTED), NK + 1)), (f"H{j}", (len(PREDICTED), 1))]
    out, off = {}, 0
    for name, shape in blocks:
        out[name] = (off, shape)
        off += shape[0] * shape[1]
    return out


def data_size(horizon: int = HORIZON) -> int:
    """Length of the controller's data vector (:func:`data_layout`)."""
    off, shape = list(data_layout(horizon).values())[-1]
    return off + shape[0] * shape[1]


"""Loop plants of the cascade, derived from the linearised 5-state model.

::

    current loop   U [V]      = C_i(s) (i_ref - i)          plant: U -> i (back-EMF included)
    speed loop     i_ref [A]  = C_w(s) (omega_ref - omega)  plant: i_ref -> omega (current loop
                                                            closed, hydraulic load coupled)
    position loop  omega_ref  = C_x(z) (x_d - y)            plant: omega_ref -> y, the position
                   [rad/s]                                  through the feedback filter, speed
                                                            loop closed, ZOH-sampled at Ts

Every plant comes from :func:`eha_design.plant.linearize` at the holding point, so the back-EMF,
the pump torque, the chamber compliance and the leakage are all in it (the 5-state plant is
linear, so the holding point only fixes the operating values, not the dynamics). The position
loop's plant is discretised *exactly*: the continuous closed speed loop times the analog
2nd-order Butterworth feedback filter (as :mod:`eha_design.sim.graph` integrates it, before the
position is sampled), through a zero-order hold (:func:`control.sample_system`, ``"zoh"``).

Examples
--------
>>> from eha_design.params import load_model
>>> g = current_loop_plant(load_model("wang2021"))
>>> g.nstates     # omega, dp, v, i: the position state is not seen by the current loop
4
"""

from __future__ import annotations

import math

import control
import numpy as np

from ..controller.design import PIDGains
from ..errors import DesignError
from ..model.params import Model
from ..model.plant import STATE_NAMES, equilibrium, linearize
from .pid import PADE_ORDER, controller_tf

__all__ = [
    "closed_current_loop",
    "closed_speed_loop",
    "current_loop_plant",
    "feedback_filter",
    "position_loop_plant",
    "speed_loop_plant",
]

_IDX = {name: k for k, name in enumerate(STATE_NAMES)}

def _plant_u(model: Model):
    """The 5-state linearisation at the holding point, input U only, all states out."""
    lin = linearize(model, equilibrium(model))
    return control.ss(lin.A, lin.B[:, :1], lin.C, lin.D[:, :1], inputs=["U"],
                      outputs=list(STATE_NAMES), states=list(STATE_NAMES))


def _close(plant_ss, gains: PIDGains, feedback: str, ref_name: str):
    """Close ``u = C (r - y_feedback)`` around a single-input plant; all its outputs kept.

    A sampled loop's sample-and-hold enters as the Padé delay Ts/2 (:data:`PADE_ORDER`).
    """
    c = controller_tf(gains)
    if gains.sample_time:
        num, den = control.pade(gains.sample_time / 2.0, PADE_ORDER)
        c = c * control.tf(num, den)
    k = _IDX[feedback] if feedback in _IDX else list(plant_ss.output_labels).index(feedback)
    c_ss = control.ss(c)
    # Closed loop by state-space algebra: x' = A x + B (Dc e + Cc xc), xc' = Ac xc + Bc e,
    # e = r - y_k, y = C x (the plant has no feedthrough).
    A, B, C = plant_ss.A, plant_ss.B, plant_ss.C
    Ac, Bc, Cc, Dc = c_ss.A, c_ss.B, c_ss.C, c_ss.D
    if np.any(plant_ss.D):
        raise DesignError("internal: loop plants must be strictly proper")
    ck = C[k:k + 1, :]
    nc = Ac.shape[0]
    Acl = np.block([[A - B @ Dc @ ck, B @ Cc], [-Bc @ ck, Ac]])
    Bcl = np.vstack([B @ Dc, Bc])
    Ccl = np.hstack([C, np.zeros((C.shape[0], nc))])
    return control.ss(Acl, Bcl, Ccl, np.zeros((C.shape[0], 1)), inputs=[ref_name],
                      outputs=list(plant_ss.output_labels))


def _siso(sys):
    """A SISO block in state-space form without the states nothing depends on.

    A state whose column is zero in both A and C (no state derivative and no output depends
    on it) is unobservable and is removed exactly, e.g. the position integrator x' = v in the
    current and speed loops when Ks = 0 (python-control's minreal needs slycot).
    """
    sys = control.ss(sys)
    A, B, C, D = sys.A, sys.B, sys.C, sys.D
    keep = np.ones(A.shape[0], dtype=bool)
    changed = True
    while changed:
        changed = False
        for j in np.nonzero(keep)[0]:
            if not np.any(A[keep, j]) and not np.any(C[:, j]):
                keep[j] = False
                changed = True
    idx = np.nonzero(keep)[0]
    return control.ss(A[np.ix_(idx, idx)], B[idx, :], C[:, idx], D, sys.dt,
                      inputs=sys.input_labels, outputs=sys.output_labels)


def current_loop_plant(model: Model):
    """Current-loop plant U [V] -> i [A] of the linearised 5-state model.

    The back-EMF, the pump torque and the hydraulic load are all included: at high frequency
    it tends to 1/(L s), at low frequency the back-EMF opens it (i/U -> 0 with the motor free
    to turn against the leakage).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> g = current_loop_plant(load_model("wang2021"))
    >>> round(abs(complex(g(1e5j))) * 1.33e-3 * 1e5, 3)   # -> 1/(L s) at high frequency
    1.0
    """
    return _siso(_plant_u(model)[_IDX["i"], 0])


def closed_current_loop(model: Model, current: PIDGains):
    """The plant with the current loop closed: input ``i_ref`` [A], outputs the 5 states."""
    return _close(_plant_u(model), current, "i", "i_ref")


def speed_loop_plant(model: Model, current_loop: PIDGains):
    """Speed-loop plant i_ref [A] -> omega [rad/s] with the current loop closed.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> m = load_model("wang2021")
    >>> g = speed_loop_plant(m, PIDGains(kp=3.0, ki=5000.0))
    >>> # between the hydraulic mode and the current-loop bandwidth it is ~ Kt/(Ja s):
    >>> round(abs(complex(g(600j))) * 4e-4 * 600 / 0.351, 1)
    1.0
    """
    closed = closed_current_loop(model, current_loop)
    return _siso(closed[_IDX["omega"], 0])


def closed_speed_loop(model: Model, current: PIDGains, speed: PIDGains):
    """The plant with the current and speed loops closed: input ``omega_ref`` [rad/s], outputs
    the 5 states."""
    return _close(closed_current_loop(model, current), speed, "omega", "omega_ref")


def feedback_filter(filter_hz: float):
    """The 2nd-order Butterworth feedback filter ``wf^2/(s^2 + sqrt(2) wf s + wf^2)``,
    ``wf = 2 pi filter_hz`` [rad/s], as the simulator integrates it (continuously, before the
    position is sampled); unity if ``filter_hz`` is 0.

    Examples
    --------
    >>> round(abs(complex(feedback_filter(40.0)(2j * 3.141592653589793 * 40))), 4)
    0.7071
    """
    if not filter_hz:
        return control.tf([1.0], [1.0])
    wf = 2 * math.pi * filter_hz
    return control.tf([wf**2], [1.0, math.sqrt(2.0) * wf, wf**2])


def position_loop_plant(model: Model, speed_loop: tuple[PIDGains, PIDGains], Ts: float = 0.005,
                        filter_hz: float = 40.0, computation_delay: float = 0.0):
    """Position-loop plant omega_ref [rad/s] -> filtered measured position [m], sampled at Ts.

    Parameters
    ----------
    model : Model
    speed_loop : (PIDGains, PIDGains)
        The current-loop and speed-loop gains (both closed inside this plant).
    Ts : float
        Position-controller sample time [s]; the closed speed loop is discretised exactly with
        a zero-order hold.
    filter_hz : float
        2nd-order Butterworth feedback filter [Hz] on the measured position (0: none).
    computation_delay : float
        Time [s] from the sample instant to the command reaching the drive, in ``[0, Ts]``:
        the held command is split exactly (the previous one for this long, the new one for
        the rest: :func:`eha_design.controller.margins.split_zoh`), which adds one state, the
        previous command. 0: the plain ZOH.

    Returns
    -------
    control.TransferFunction or control.StateSpace
        Discrete (dt = Ts); a state-space system with a computation delay.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> from eha_design.tuning import tune_cascade
    >>> t = tune_cascade(load_model("wang2021"))
    >>> g = position_loop_plant(load_model("wang2021"),
    ...                         (t.loops["current"].gains, t.loops["speed"].gains))
    >>> g.dt
    0.005
    """
    if not (isinstance(Ts, int | float) and math.isfinite(Ts) and Ts > 0):
        raise DesignError(f"position loop sample time Ts must be > 0 s; received {Ts!r}")
    current, speed = speed_loop
    closed = _siso(closed_speed_loop(model, current, speed)[_IDX["x"], 0])
    measured = control.ss(feedback_filter(filter_hz)) * closed
    if not (isinstance(computation_delay, int | float) and 0 <= computation_delay <= Ts):
        raise DesignError(f"computation_delay must lie in [0, Ts = {Ts:g}] s; received "
                          f"{computation_delay!r}")
    if not computation_delay:
        return control.sample_system(measured, Ts, method="zoh")
    from ..controller.margins import split_zoh
    from ..controller.zoh import zoh

    sys = control.ss(measured)
    A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    n, f = A.shape[0], computation_delay / Ts
    Phi, Gam = zoh(A, B, Ts)
    g_cur, g_prev = (split_zoh(A, B.ravel(), Ts)(f) if f < 1 else
                     (np.zeros(n), np.asarray(Gam).ravel()))
    Ad = np.zeros((n + 1, n + 1))
    Ad[:n, :n], Ad[:n, n] = Phi, g_prev
    Bd = np.append(g_cur, 1.0).reshape(-1, 1)
    Cd = np.append(C.ravel(), 0.0).reshape(1, -1)
    return control.ss(Ad, Bd, Cd, np.asarray(sys.D, dtype=float), Ts)



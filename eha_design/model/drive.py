"""The drive the outer controller commands: speed and current PI loops and the feedback filter.

One place for these equations (SI units). The simulation graph (:mod:`eha_design.sim.graph`)
builds its step from them, limits included. The cascade law's linear model
(:mod:`eha_design.controller.cascade_design`) takes their exact Jacobians with the limits
left out (:func:`drive_rhs_function`). Nothing here is typed twice::

    e_w = u - omega,   v_s = kp_w e_w + I_w,   i_ref = clip(v_s, I_max)
    e_i = i_ref - i,   v_c = kp_i e_i + I_i,   U = clip(v_c, U_bus)
    I_w' = ki_w e_w + (ki_w / kp_w) (i_ref - v_s)       (back-calculation anti-windup,
    I_i' = ki_i e_i + (ki_i / kp_i) (U - v_c)            tracking time kp / ki)
    y_f'' = wc^2 (x + n - y_f) - sqrt(2) wc y_f'         (2nd-order Butterworth, cut-off wc)

``u`` [rad/s] is the held motor-speed command, ``omega`` [rad/s] and ``i`` [A] the motor's
speed and current, ``x`` [m] the piston position and ``n`` [m] the measurement noise.

Examples
--------
>>> s = drive_signals(100.0, 90.0, 2.0, 0.0, 0.0, 0.5, 3.0, 30.0, 270.0)
>>> float(s["i_ref"]), float(s["U"])  # 0.5 * 10 A, then 3 * (5 - 2) V
(5.0, 9.0)
"""

from __future__ import annotations

import math
from functools import cache

import casadi as ca

__all__ = ["N_DRIVE_STATES", "antiwindup_rate", "clip", "drive_rhs_function", "drive_signals",
           "filter_rates", "integral_rates"]

#: Continuous states of the plant with its drive: the plant's five (x, v, dp, omega, i), the
#: speed and current integrals I_w [A], I_i [V], the filter's y_f [m] and y_f' [m/s].
N_DRIVE_STATES = 9


def clip(v, lim):
    """``v`` clipped to ``[-lim, lim]``."""
    return ca.fmin(ca.fmax(v, -lim), lim)


def antiwindup_rate(ki, kp, e, out_sat, out_raw):
    """Integral-term rate with back-calculation anti-windup, tracking time ``Tt = kp / ki``."""
    kaw = ca.if_else(kp > 0, ki / ca.fmax(kp, 1e-300), 0)
    return ki * e + kaw * (out_sat - out_raw)


def drive_signals(u, omega, current, speed_integral, current_integral, speed_kp, current_kp,
                  current_limit, bus_voltage, i_ref_held=None, U_held=None) -> dict:
    """The speed and current loops' signals (module docstring): ``e_w``, ``v_s``, ``i_ref``
    [A], ``e_i``, ``v_c``, ``U`` [V]. ``i_ref_held`` / ``U_held``: the held outputs of a
    discrete speed / current loop, which then replace the continuous ones."""
    e_w = u - omega
    v_s = speed_kp * e_w + speed_integral
    i_ref = clip(v_s, current_limit) if i_ref_held is None else i_ref_held
    e_i = i_ref - current
    v_c = current_kp * e_i + current_integral
    U = clip(v_c, bus_voltage) if U_held is None else U_held
    return {"U": U, "v_c": v_c, "i_ref": i_ref, "v_s": v_s, "e_w": e_w, "e_i": e_i}


def integral_rates(signals: dict, speed_ki, speed_kp, current_ki, current_kp):
    """``(I_w', I_i')`` of :func:`drive_signals`'s continuous loops (anti-windup included)."""
    return (antiwindup_rate(speed_ki, speed_kp, signals["e_w"], signals["i_ref"], signals["v_s"]),
            antiwindup_rate(current_ki, current_kp, signals["e_i"], signals["U"], signals["v_c"]))


def filter_rates(measured, y_f, dy_f, omega_c):
    """``(y_f', y_f'')`` of the 2nd-order Butterworth feedback filter of cut-off ``omega_c``
    [rad/s] fed ``measured`` [m] (the position plus its noise)."""
    return dy_f, omega_c**2 * (measured - y_f) - math.sqrt(2.0) * omega_c * dy_f


@cache
def drive_rhs_function(filtered: bool = True) -> ca.Function:
    """The continuous part that the outer controller drives, with its exact Jacobians.

    ``f(c[9], u, force, flow, p, loop_gains[4], omega_c) -> (dc, A, B_u, B_force, B_flow, c0)``:
    ``dc`` the rate of the plant, speed/current-loop integrals and filter (the states of
    :data:`N_DRIVE_STATES`) with the motor-speed command ``u`` [rad/s] held, ``force`` [N]
    opposing extension (load plus constant friction), ``flow`` = Q_un [m^3/s], ``loop_gains``
    = [speed kp, ki, current kp, ki] and the filter cut-off ``omega_c`` [rad/s]; the limits are
    left out (this is the model of the unsaturated cascade; without a filter its two states
    stay at rest). ``A, B_*`` are the Jacobians; ``c0`` is ``dc`` at zero state and inputs
    (constant terms such as a friction torque). :mod:`eha_design.controller.cascade_design`
    builds the cascade law's model from it.
    """
    from .numeric import DYNAMIC_KEYS
    from .plant import plant_function  # SymPy: only when a model is built

    c = ca.SX.sym("c", N_DRIVE_STATES)
    u, force, flow = ca.SX.sym("u"), ca.SX.sym("force"), ca.SX.sym("flow")
    p, kg, wc = ca.SX.sym("p", len(DYNAMIC_KEYS)), ca.SX.sym("loop_gains", 4), ca.SX.sym("wc")
    big = 1e300  # no limit is reached
    sig = drive_signals(u, c[3], c[4], c[5], c[6], kg[0], kg[2], big, big)
    dx = plant_function()(c[0:5], sig["U"], p, force, 0, flow)[0]
    rates = [dx, *integral_rates(sig, kg[1], kg[0], kg[3], kg[2])]
    rates += list(filter_rates(c[0], c[7], c[8], wc)) if filtered else [0, 0]
    dc = ca.vertcat(*rates)
    inputs = ca.vertcat(c, u, force, flow)
    outs = [dc, ca.jacobian(dc, c), ca.jacobian(dc, u), ca.jacobian(dc, force),
            ca.jacobian(dc, flow), ca.substitute(dc, inputs, ca.DM.zeros(inputs.shape))]
    return ca.Function("eha_drive_rhs", [c, u, force, flow, p, kg, wc], outs,
                       ["c", "u", "force", "flow", "p", "loop_gains", "omega_c"],
                       ["dc", "A", "B_u", "B_force", "B_flow", "c0"])

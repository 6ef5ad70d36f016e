"""One controller sample of the closed loop as one CasADi function (docs/equations.md §6).

:func:`build_step` returns ``step(xc, ref, FL, noise, p, gains, cm, aux) -> (xc_next, out)``:

1. the outer controller is evaluated at the sample instant ``t_k`` on the *measured* position
   ``y_k`` (the plant position through the rig's 2nd-order Butterworth filter, plus sensor
   noise) and, for SMC/DV-SMC, on the ESO's estimates;
2. its output, the motor-speed reference ``u*`` [rad/s], is limited to ``±speed_limit`` and
   to a rate ``±speed_rate_limit * Ts`` per sample, and held (zero-order hold) over the sample;
   with a computation delay (``Structure.delay_substeps``) the drive keeps the previous
   sample's command over the first substeps and receives the new one after them;
3. ``n_sub`` fixed RK4 substeps integrate the continuous part over ``Ts``: the 5-state plant
   (:func:`eha_design.plant.plant_function`), the continuous speed and current PI loops (with
   ``±current_limit`` on the current reference, ``±bus_voltage`` on the voltage and
   back-calculation anti-windup) and the Butterworth filter;
4. the continuous ESO, fed with the held samples ``y_k`` and ``u_obs,k``, is linear with
   constant inputs over the sample, so it is advanced by its exact zero-order-hold map
   (``zh[k+1] = Phi zh[k] + Gamma [y_k, u_obs,k]``, :func:`eha_design.zoh.zoh_casadi`).

Everything numeric is an *input*: plant parameters ``p`` (order
:data:`eha_design.plant.DYNAMIC_KEYS`), controller gains ``gains`` (order
:func:`gain_names`), the controller's model of the plant ``cm = [g3, A1, A2, A3]`` and the
limits/friction vector ``aux`` (order :data:`AUX_NAMES`). Only the structure (controller, law,
reaching law, observer variant, substeps, filter on/off, ESO input) is fixed at build time,
so one compiled function serves every gain set and parameter variation, and CasADi can
differentiate the rollout with respect to gains and parameters.

Examples
--------
>>> step = build_step("dvsmc", n_sub=4)
>>> step.name_in()
['xc', 'ref', 'F_L', 'noise', 'p', 'gains', 'cm', 'aux']
>>> step.size1_in(0) == N_STATE
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import casadi as ca

from ..choices import Controller, Law, ObserverVariant, Reaching
from ..controller.numeric import HORIZON, KALMAN_LABELS, LAW_GAIN_NAMES, NK, data_layout, data_size
from ..errors import DesignError
from ..model.drive import (
    N_DRIVE_STATES,
    drive_rhs_function,
    drive_signals,
    filter_rates,
    integral_rates,
)
from ..model.drive import antiwindup_rate as _aw
from ..model.drive import clip as _clip
from ..model.numeric import DYNAMIC_KEYS

__all__ = ["AUX", "AUX_NAMES", "CONTROLLERS", "ESTIMATE_SOURCES", "GAIN_NAMES", "HELD",
           "HELD_NAMES", "IDX", "KF", "LAWS", "N_CONT", "N_PLANT_LOOP", "N_STATE",
           "OBSERVER_INPUTS", "OUT", "OUT_NAMES", "STATE_LABELS", "Structure", "ZH", "build_parts",
           "build_step", "check_controller", "drive_rhs_function", "eso_zoh_function",
           "gain_names", "law_function",
           "model_coefficient_function"]  # noqa: F822 (module __getattr__: lazy)

CONTROLLERS = Controller.values()
#: SMC/DV-SMC laws: the paper's derived continuous law, its printed Eq. 14/21, the sampled-data
#: law on the reduced model (all three with the ESO), and the cascade law on the discrete model
#: of the whole cascade with its Kalman filter (:mod:`eha_design.controller.cascade_law`).
LAWS = Law.values()
OBSERVER_INPUTS = ("omega", "command")
#: What the SMC/DV-SMC law is fed: the ESO's estimates, or the true sampled reduced states
#: (x, v, acceleration and the true fd / h; a validation tool, no real rig has them).
ESTIMATE_SOURCES = ("eso", "true")

#: Layout of the closed-loop state ``xc`` (plant, inner loops, filter, ESO, outer loop).
STATE_LABELS = (
    "x", "v", "dp", "omega", "i",            # plant [m, m/s, Pa, rad/s, A]
    "speed_integral",                        # speed-loop integral term [A]
    "current_integral",                      # current-loop integral term [V]
    "filter_y", "filter_dy",                 # Butterworth output [m] and its rate [m/s]
    "zh1", "zh2", "zh3", "zh4",              # ESO estimates [m, m/s, m/s^2, m/s^3]
    "position_integral",                     # PID position-loop integral term [rad/s]
    "previous_measurement",                  # y_{k-1} [m] (PID derivative on measurement)
    "derivative_term",                       # filtered PID derivative term [rad/s]
    "previous_u_star",                       # u*_{k-1} [rad/s] (rate limit)
    # the cascade law's Kalman estimate (KALMAN_LABELS; zero and unused by the other laws)
    *(f"kf_{name}" for name in KALMAN_LABELS),
)  # fmt: skip
N_STATE = len(STATE_LABELS)
#: The first N_CONT entries of xc are integrated continuously within a sample.
N_CONT = 13
#: The first N_PLANT_LOOP entries are integrated by RK4 in the step function (the ESO, entries
#: N_PLANT_LOOP..N_CONT-1, is linear with held inputs and is updated exactly).
N_PLANT_LOOP = N_DRIVE_STATES
IDX = {name: k for k, name in enumerate(STATE_LABELS)}
#: Where the Kalman estimate of the cascade law sits in xc.
KF = slice(IDX["kf_x"], IDX["kf_x"] + NK)

#: Limits, friction and unmodelled flow, the ``aux`` input of the step function.
AUX_NAMES = (
    "bus_voltage",        # V
    "current_limit",      # A
    "speed_limit",        # rad/s, |u*|
    "speed_rate_limit",   # rad/s^2, |du*/dt| (inf: none)
    "filter_omega_c",     # rad/s, Butterworth cut-off 2 pi f_c (unused without filter)
    "friction_force",     # N, constant Ff (opposes extension, like FL)
    "coulomb_friction",   # N, Fc in Fc tanh(v / v_eps)
    "static_friction",    # N, Fs >= Fc, breakaway force of the Stribeck bump
    "stribeck_velocity",  # m/s
    "friction_velocity",  # m/s, v_eps of the tanh regularisation
    "Q_un",               # m^3/s, unmodelled flow loss
)  # fmt: skip

AUX = {name: k for k, name in enumerate(AUX_NAMES)}
#: The values held over a sample inside the step (the ``held`` vector of ``_Parts.rhs``).
HELD_NAMES = ("u_hold", "y", "u_obs", "F_L", "noise")
HELD = {name: k for k, name in enumerate(HELD_NAMES)}
#: Where the ESO's estimates sit in xc.
ZH = slice(IDX["zh1"], IDX["zh4"] + 1)

#: Per-sample outputs of the step function.
OUT_NAMES = (
    "u_star",             # rad/s, applied (limited) motor-speed reference
    "u_star_raw",         # rad/s, before the speed and rate limits
    "i_ref",              # A, current reference at t_k
    "voltage",            # V, motor voltage at t_k
    "x_meas",             # m, measured (filtered, noisy) position used by the controller
    "sigma",              # m/s^2, sliding variable (0 for pid / open-loop)
    "voltage_peak",       # V, max |U| over the substeps of this sample
    "current_ref_peak",   # A, max |i_ref| over the substeps of this sample
    "voltage_saturated",  # 1 if |U| hit the bus voltage at a substep of this sample
    "current_limited",    # 1 if |i_ref| hit the current limit at a substep
    "speed_limited",      # 1 if u* was clipped to the speed limit
    "rate_limited",       # 1 if u* was clipped by the rate limit
)  # fmt: skip
OUT = {name: k for k, name in enumerate(OUT_NAMES)}

_LOOPS = ("speed_kp", "speed_ki", "current_kp", "current_ki")
_OBS = ("L1", "L2", "L3", "L4")
GAIN_NAMES = {
    "dvsmc": ("omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi", "k_exp", *_OBS, *_LOOPS),
    "smc": ("omega_n", "xi", "epsilon", "phi", "k_exp", *_OBS, *_LOOPS),
    # position_b: setpoint weight; position_aw: 1 also freezes the integral at the drive limits
    "pid": ("position_kp", "position_ki", "position_kd", "position_tf", "position_b",
            "position_aw", *_LOOPS),
    "open-loop": (),
}


def gain_names(controller: str, law: str = "continuous",
               horizon: int = HORIZON) -> tuple[str, ...]:
    """Names of the entries of the ``gains`` input of :func:`build_step` for ``controller``.

    With ``law="cascade"`` the ESO gains ``L1..L4`` are replaced by the controller's data vector
    (``data0..``, :func:`eha_design.controller.data_layout`).
    """
    check_controller(controller)
    names = GAIN_NAMES[controller]
    if law == "cascade" and controller in ("smc", "dvsmc"):
        data = tuple(f"data{k}" for k in range(data_size(horizon)))
        return (tuple(n for n in names if n not in _OBS and n not in _LOOPS) + ("move_weight",)
                + data + _LOOPS)
    return names


def check_controller(controller: str) -> None:
    """Raise DesignError unless ``controller`` is one of :data:`CONTROLLERS`."""
    Controller.parse(controller, "controller")


@dataclass(frozen=True)
class Structure:
    """What is fixed when the step function is built (the cache key of compiled functions)."""

    controller: str
    law: str = "continuous"
    reaching: str = "sat"
    variant: str = "model"
    n_sub: int = 10
    filtered: bool = True
    observer_input: str = "omega"
    friction: bool = False
    estimates: str = "eso"
    #: Inner-loop updates per outer sample (0: continuous loop), speed and current loop.
    speed_updates: int = 0
    current_updates: int = 0
    #: Prediction horizon of the cascade law [samples].
    horizon: int = HORIZON
    #: Computation delay in RK4 substeps (0 <= delay_substeps <= n_sub): the first
    #: ``delay_substeps`` substeps of each sample integrate the previous sample's command
    #: (``xc["previous_u_star"]``), the rest the new one: the exact zero-order-hold split of a
    #: delay of ``delay_substeps / n_sub`` samples (Astrom & Wittenmark, Computer-Controlled
    #: Systems, sec. 2.3; ``Design.computation_delay``).
    delay_substeps: int = 0

    def __post_init__(self) -> None:
        check_controller(self.controller)
        Law.parse(self.law, "law")
        Reaching.parse(self.reaching, "reaching law")
        ObserverVariant.parse(self.variant, "observer variant")
        if isinstance(self.n_sub, bool) or not isinstance(self.n_sub, int) or self.n_sub < 1:
            raise DesignError(f"n_sub must be an integer >= 1; received {self.n_sub!r}")
        if self.observer_input not in OBSERVER_INPUTS:
            raise DesignError(
                f"observer_input must be one of {OBSERVER_INPUTS}; received {self.observer_input!r}"
            )
        if self.estimates not in ESTIMATE_SOURCES:
            raise DesignError(f"estimates must be one of {ESTIMATE_SOURCES}; received "
                              f"{self.estimates!r}")
        for name in ("speed_updates", "current_updates"):
            m = getattr(self, name)
            if isinstance(m, bool) or not isinstance(m, int) or m < 0:
                raise DesignError(f"{name} must be an integer >= 0; received {m!r}")
            if m and self.n_sub % m:
                raise DesignError(f"n_sub ({self.n_sub}) must be a multiple of {name} ({m}): "
                                  f"the discrete drive loop updates on substep boundaries")
        d = self.delay_substeps
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= self.n_sub:
            raise DesignError(f"delay_substeps must be an integer in [0, n_sub = {self.n_sub}] "
                              f"(the computation delay in RK4 substeps); received {d!r}")
        if d and (self.speed_updates or self.current_updates):
            raise DesignError("a computation delay (delay_substeps > 0) is modelled with "
                              "continuous drive loops only; speed_updates and current_updates "
                              "must be 0 (design.speed_loop/current_loop.sample_time = 0)")
        if self.law == "cascade" and (self.speed_updates or self.current_updates):
            raise DesignError("law='cascade' models continuous drive loops; speed_updates and "
                              "current_updates must be 0")
        if self.law == "cascade" and self.estimates != "eso":
            raise DesignError("law='cascade' has its own Kalman filter; estimates must be "
                              f"'eso' (the default); received {self.estimates!r}")
        if self.law != "continuous" and self.controller not in ("smc", "dvsmc"):
            raise DesignError(f"law={self.law!r} applies to smc/dvsmc only; "
                              f"controller is {self.controller!r}")

    @property
    def uses_observer(self) -> bool:
        """Whether the paper's ESO runs (SMC/DV-SMC with a law other than 'cascade')."""
        return self.controller in ("smc", "dvsmc") and self.law != "cascade"

    @property
    def cascade(self) -> bool:
        """Whether the cascade law with its Kalman filter runs."""
        return self.controller in ("smc", "dvsmc") and self.law == "cascade"

    def gain_names(self) -> tuple[str, ...]:
        """Names of the ``gains`` input (:func:`gain_names`)."""
        return gain_names(self.controller, self.law, self.horizon)


# --------------------------------------------------------------------------- symbolic parts


_LAW_KIND = {("dvsmc", "continuous"): "dvsmc", ("smc", "continuous"): "smc",
             ("dvsmc", "printed"): "eq21", ("smc", "printed"): "eq14"}


@cache
def law_function(s: Structure, sample_time: float = 0.005) -> ca.Function:
    """``law(ref[4], zh[4], cm[4], gains) -> (u_star, sigma)`` from :mod:`eha_design.laws`.

    ``s.law``: "continuous" (the derived law), "printed" (Eq. 14 / Eq. 21 as printed, with the
    design's reaching law in place of sign) or "sampled" (:func:`eha_design.laws.sampled_law`
    for the sample time ``sample_time`` [s]).
    """
    from ..controller import laws  # SymPy: only when a graph is built

    if s.law == "sampled":
        return laws.sampled_law_casadi(s.controller, s.reaching, s.variant, Ts=sample_time)
    return laws.law_casadi(_LAW_KIND[s.controller, s.law], s.reaching, s.variant)


# --------------------------------------------------------------------------- the graph


class _Parts:
    """Symbolic building blocks shared by the step function and the reference integrator."""

    def __init__(self, s: Structure):
        self.s = s
        self.gnames = s.gain_names()
        self.ng = len(self.gnames)

    def names(self, k):
        return {n: k[i] for i, n in enumerate(self.gnames) if not n.startswith("data")}

    def block(self, g, names):
        """The entries of ``g`` named ``names`` (consecutive), as one column."""
        i0 = self.gnames.index(names[0])
        return g[i0:i0 + len(names)]

    def law_gains(self, g):
        return self.block(g, list(LAW_GAIN_NAMES[self.s.controller]))

    def data(self, g):
        n = data_size(self.s.horizon)
        i0 = self.gnames.index("data0")
        return g[i0:i0 + n]

    def algebra(self, c, held, g, aux, i_ref_held=None, U_held=None):
        """Inner-loop signals at continuous state ``c`` with the held sample values
        (``i_ref_held`` / ``U_held``: outputs of a discrete speed / current loop)."""
        s = self.s
        u_hold = held[HELD["u_hold"]]
        omega, cur = c[3], c[4]
        if s.controller == "open-loop":
            v_c = u_hold
            U = _clip(v_c, aux[AUX["bus_voltage"]])
            return {"U": U, "v_c": v_c, "i_ref": cur, "v_s": cur}
        kg = self.names(g)
        return drive_signals(u_hold, omega, cur, c[IDX["speed_integral"]],
                             c[IDX["current_integral"]], kg["speed_kp"], kg["current_kp"],
                             aux[AUX["current_limit"]], aux[AUX["bus_voltage"]],
                             i_ref_held, U_held)

    def rhs(self, c, held, p, g, cm, aux, with_eso=True, i_ref_held=None, U_held=None):
        """d/dt of the continuous state (first N_CONT entries of xc) within a sample.

        ``with_eso=False``: only the first 9 entries (plant, drive integrals, filter); the
        ESO, whose inputs are held over the sample, is then updated exactly (ZOH) instead.

        held = [u_hold (u* [rad/s], or U [V] open loop), y_k [m], u_obs_k [rad/s], FL [N],
        noise [m]].
        """
        from ..controller import observer  # SymPy: only when a graph is built
        from ..model.plant import plant_function

        s = self.s
        a = self.algebra(c, held, g, aux, i_ref_held, U_held)
        x = c[0:5]
        v = x[1]
        fric = aux[AUX["friction_force"]]
        if s.friction:
            fc, fs = aux[AUX["coulomb_friction"]], aux[AUX["static_friction"]]
            vs, veps = aux[AUX["stribeck_velocity"]], aux[AUX["friction_velocity"]]
            fric = fric + (fc + (fs - fc) * ca.exp(-(v / vs) ** 2)) * ca.tanh(v / veps)
        dx = plant_function()(x, a["U"], p, held[HELD["F_L"]], fric, aux[AUX["Q_un"]])[0]
        d = [dx]
        if s.controller == "open-loop":
            d.append(ca.DM.zeros(2, 1))
        else:
            kg = self.names(g)
            dw, di = integral_rates(a, kg["speed_ki"], kg["speed_kp"], kg["current_ki"],
                                    kg["current_kp"])
            # A discrete loop's integral is updated at its samples (in build_step), not here.
            d.append(dw if i_ref_held is None else ca.SX(0))
            d.append(di if U_held is None else ca.SX(0))
        if s.filtered:
            d += list(filter_rates(x[0] + held[HELD["noise"]], c[IDX["filter_y"]],
                                   c[IDX["filter_dy"]], aux[AUX["filter_omega_c"]]))
        else:
            d.append(ca.DM.zeros(2, 1))
        if not with_eso:
            return ca.vertcat(*d), a
        if s.uses_observer:
            L = self.block(g, _OBS)
            d.append(observer.eso_casadi(s.variant)(c[ZH], held[HELD["y"]], held[HELD["u_obs"]],
                                                    cm, L))
        else:
            d.append(ca.DM.zeros(4, 1))
        return ca.vertcat(*d), a

    def true_estimates(self, xc, p, fl, cm, aux):
        """[z1, z2, z3, fd or h] of the plant at the sample, exact (for estimates="true")."""
        from ..model.plant import plant_function  # SymPy: only when a graph is built

        x = xc[0:5]
        c = xc[:N_CONT]
        held = ca.vertcat(x[3], x[0], x[3], fl, 0)
        dx, jac, _ = plant_function()(x, 0, p, fl, aux[AUX["friction_force"]], aux[AUX["Q_un"]])
        # z3' along the field: the voltage does not enter the acceleration's derivative.
        dc, _ = self.rhs(c, held, p, ca.DM.zeros(self.ng), cm, aux)
        z3 = dx[1]
        z3dot = ca.mtimes(jac[1, :], dc[0:5])
        drift = z3dot - cm[0] * x[3]
        if self.s.variant == "model":
            drift = drift - cm[3] * z3 - cm[2] * x[1] - cm[1] * x[0]
        return ca.vertcat(x[0], x[1], z3, drift)

    def sample(self, xc, ref, noise, g, cm, aux, Ts, p=None, fl=None, du_plant=0,
               drive_command=None):
        """Controller update at t_k: (u_hold, y_k, u_obs, new discrete states, outputs).

        ``du_plant``: what is added to u* on the plant side (``build_step(loop_input=True)``); the
        PID's drive anti-windup reads the drive's state for the command the drive holds at
        ``t_k``: ``u* + du_plant``, or ``drive_command`` [rad/s] if given (with a computation
        delay, the previous command, which the drive holds until the new one arrives).
        """
        s = self.s
        x = xc[0:5]
        y = (xc[IDX["filter_y"]] if s.filtered else x[0]) + (0 if s.filtered else noise)
        zero = ca.SX(0)
        disc = {"position_integral": xc[IDX["position_integral"]],
                "previous_measurement": y, "derivative_term": xc[IDX["derivative_term"]],
                "kalman": xc[KF]}
        sigma = zero
        if s.controller == "open-loop":
            u_raw = ref[0]
            return u_raw, y, x[3], disc, {"u_star_raw": u_raw, "u_star": u_raw, "sigma": zero,
                                          "speed_limited": zero, "rate_limited": zero}
        kg = self.names(g)
        if s.controller == "pid":
            e = ref[0] - y
            tf = kg["position_tf"]
            dterm = (tf * xc[IDX["derivative_term"]]
                     - kg["position_kd"] * (y - xc[IDX["previous_measurement"]])) / (tf + Ts)
            # 2-DOF: proportional action on b r - y (setpoint weight), integral on e = r - y
            u_raw = (kg["position_kp"] * (kg["position_b"] * ref[0] - y)
                     + xc[IDX["position_integral"]] + dterm)
            disc["derivative_term"] = dterm
        elif s.cascade:
            from ..controller.cascade_law import controller_function  # SymPy: graph only

            ctrl = controller_function(s.controller, s.reaching, s.horizon, Ts, s.filtered)
            meas = ca.vertcat(y, x[3], x[4])
            u_raw, sigma, xh = ctrl(ref, meas, xc[KF], xc[IDX["previous_u_star"]],
                                    self.data(g), self.law_gains(g), kg["move_weight"],
                                    ca.vertcat(aux[AUX["speed_limit"]], aux[AUX["current_limit"]]),
                                    kg["speed_kp"], aux[AUX["bus_voltage"]],
                                    kg["current_kp"])
            disc["kalman"] = xh
        else:
            law = law_function(s, Ts)
            zh = xc[ZH] if s.estimates == "eso" else self.true_estimates(xc, p, fl, cm, aux)
            u_raw, sigma = law(ref, zh, cm, self.law_gains(g))
        u_lim = _clip(u_raw, aux[AUX["speed_limit"]])
        u_prev = xc[IDX["previous_u_star"]]
        du = aux[AUX["speed_rate_limit"]] * Ts
        u = u_prev + _clip(u_lim - u_prev, du)
        if s.controller == "pid":
            # Conditional integration: freeze the integral while u* is limited, or (position_aw
            # = 1) while the drive cannot follow u* (current reference at its limit, voltage at
            # the bus), and the error would drive it further into that limit.
            e = ref[0] - y
            # the drive's current reference (its saturation status) for the command it gets
            u_drive = u + du_plant if drive_command is None else drive_command
            v_s = kg["speed_kp"] * (u_drive - x[3]) + xc[IDX["speed_integral"]]
            v_c = (kg["current_kp"] * (_clip(v_s, aux[AUX["current_limit"]]) - x[4])
                   + xc[IDX["current_integral"]])
            drive = ca.logic_or(
                ca.logic_and(ca.fabs(v_s) >= aux[AUX["current_limit"]], e * v_s > 0),
                ca.logic_and(ca.fabs(v_c) >= aux[AUX["bus_voltage"]], e * v_c > 0))
            winding = ca.logic_or(ca.logic_and(u_raw != u, e * (u_raw - u) > 0),
                                  ca.logic_and(kg["position_aw"] > 0.5, drive))
            disc["position_integral"] = xc[IDX["position_integral"]] + ca.if_else(
                winding, 0, kg["position_ki"] * Ts * e
            )
        u_obs = x[3] if s.observer_input == "omega" else u
        outs = {"u_star_raw": u_raw, "u_star": u, "sigma": sigma,
                "speed_limited": ca.if_else(u_lim != u_raw, 1, 0),
                "rate_limited": ca.if_else(u != u_lim, 1, 0)}
        return u, y, u_obs, disc, outs


def _symbols(s: Structure):
    ng = len(s.gain_names())
    return (ca.SX.sym("xc", N_STATE), ca.SX.sym("ref", 4), ca.SX.sym("F_L"),
            ca.SX.sym("noise"), ca.SX.sym("p", len(DYNAMIC_KEYS)), ca.SX.sym("gains", ng),
            ca.SX.sym("cm", 4), ca.SX.sym("aux", len(AUX_NAMES)))  # fmt: skip


_IN_NAMES = ["xc", "ref", "F_L", "noise", "p", "gains", "cm", "aux"]


@cache
def build_step(controller: str | Structure, *, law: str = "continuous", reaching: str = "sat",
               variant: str = "model", n_sub: int = 10, filtered: bool = True,
               observer_input: str = "omega", friction: bool = False, estimates: str = "eso",
               sample_time: float = 0.005, eso_input: bool = False, speed_updates: int = 0,
               current_updates: int = 0, loop_input: bool = False,
               horizon: int = HORIZON, delay_substeps: int = 0) -> ca.Function:
    """The closed loop over one controller sample, as an SX ``casadi.Function``.

    Parameters
    ----------
    controller : {"pid", "smc", "dvsmc", "open-loop"} or Structure
        A :class:`Structure` gives every structural field at once (the keyword arguments
        ``law`` .. ``horizon`` are then ignored; ``sample_time``, ``eso_input`` and
        ``loop_input`` still apply).
    law : {"continuous", "printed", "sampled", "cascade"}
        SMC/DV-SMC law: the derived continuous-time law evaluated at the samples, the paper's
        Eq. 14/21 as printed, the sampled-data law on the reduced model (these three with the
        ESO), or the cascade law with its Kalman filter
        (:mod:`eha_design.controller.cascade_law`; its model and gain are in ``gains``).
    reaching : {"sign", "sat", "exponential"}
    variant : {"model", "integrator"}
        ESO variant (docs/equations.md §4).
    n_sub : int
        RK4 substeps per sample.
    filtered : bool
        Whether the position feedback goes through the 2nd-order Butterworth filter.
    observer_input : {"omega", "command"}
        What the ESO takes as its input u: the sampled measured motor speed (default) or the
        applied command u*.
    friction : bool
        Whether the velocity-dependent Coulomb/Stribeck friction terms are built (the
        constant force ``aux["friction_force"]`` is always applied).
    estimates : {"eso", "true"}
        What the law is fed: the ESO's estimates, or the true reduced states of the plant
        at the sample (validation only).
    sample_time : float
        Controller sample time Ts [s] (structural: it fixes the RK4 step Ts / n_sub).
    speed_updates, current_updates : int
        0: continuous speed / current loop; M > 0: a discrete loop updated M times per outer
        sample (period Ts / M) on substep boundaries, its output held in between.
    horizon : int
        Prediction horizon of the cascade law [samples].
    delay_substeps : int
        Computation delay in RK4 substeps (``0 <= delay_substeps <= n_sub``, a delay of
        ``delay_substeps / n_sub`` samples): the first ``delay_substeps`` substeps integrate
        the previous sample's command ``xc["previous_u_star"]`` (what the drive received last
        sample), the rest the new one. The outputs ``i_ref`` and ``voltage`` (at ``t_k``, the
        first substep) are then those of the previous command. Needs continuous drive loops.
        0 (default): the graph of no delay.
    eso_input : bool
        False (default): the ESO's exact ZOH matrices are computed inside the step from the
        gains. True: they are an extra last input ``eso_zoh[24]``
        (:func:`eso_zoh_function`), computed once per run (the fast C backend).
    loop_input : bool
        True: an extra last input ``du_star`` [rad/s] is added to the held motor-speed
        reference after the limits, on the plant side only (the controller's own memory and
        outputs keep its u*): the loop broken at the plant input, for margins
        (:mod:`eha_design.verify.closed_loop`). With ``delay_substeps > 0`` a second extra
        input ``du_early`` [rad/s] is added, likewise on the plant side, to the previous
        command the first ``delay_substeps`` substeps hold. False (default): no such input.

    Returns
    -------
    casadi.Function
        ``step(xc[N_STATE], ref[4], F_L, noise, p[15], gains, cm[4], aux[11])
        -> (xc_next[N_STATE], out[len(OUT_NAMES)])``.
    """
    if isinstance(controller, Structure):  # the structure itself (its fields win)
        s = controller
    else:
        s = Structure(controller, law, reaching, variant, n_sub, filtered, observer_input,
                      friction, estimates, speed_updates, current_updates, horizon,
                      delay_substeps)
    controller, n_sub, n_late = s.controller, s.n_sub, s.delay_substeps
    if not (math.isfinite(sample_time) and sample_time > 0):
        raise DesignError(f"sample_time must be > 0 s; received {sample_time!r}")
    parts = _Parts(s)
    xc, ref, fl, noise, p, g, cm, aux = _symbols(s)
    ez = ca.SX.sym("eso_zoh", 24)
    Ts = float(sample_time)
    h = Ts / n_sub
    du = ca.SX.sym("du_star")
    du_early = ca.SX.sym("du_early")
    u_early = None
    if n_late:
        # the computation delay: the drive still holds the previous sample's command
        u_prev = xc[IDX["previous_u_star"]]
        u_early = u_prev + du_early if loop_input else u_prev
    u_hold, y, u_obs, disc, outs = parts.sample(xc, ref, noise, g, cm, aux, Ts, p, fl,
                                                du if loop_input else 0, u_early)
    held = ca.vertcat(u_hold + du if loop_input else u_hold, y, u_obs, fl, noise)
    if n_late:
        held_early = ca.vertcat(u_early, y, u_obs, fl, noise)
    c = xc[:N_PLANT_LOOP]
    v_peak = ca.SX(0)
    i_peak = ca.SX(0)
    a0 = None
    ms, mc = s.speed_updates, s.current_updates
    i_hold = U_hold = None
    for j in range(n_sub):
        hj = held_early if j < n_late else held
        if controller != "open-loop" and (ms and j % (n_sub // ms) == 0
                                          or mc and j % (n_sub // mc) == 0):
            # Discrete drive loops: sample, update the held output and the integral term
            # (back-calculation anti-windup, forward-Euler integral over the loop's period).
            kg = parts.names(g)
            a = parts.algebra(c, held, g, aux, i_hold, U_hold)
            if ms and j % (n_sub // ms) == 0:
                i_hold = _clip(a["v_s"], aux[AUX["current_limit"]])
                c = ca.vertcat(c[:5], c[5] + Ts / ms * _aw(kg["speed_ki"], kg["speed_kp"],
                               a["e_w"], i_hold, a["v_s"]), c[6:])
                a = parts.algebra(c, held, g, aux, i_hold, U_hold)
            if mc and j % (n_sub // mc) == 0:
                a = parts.algebra(c, held, g, aux, i_hold, None)
                U_hold = _clip(a["v_c"], aux[AUX["bus_voltage"]])
                c = ca.vertcat(c[:6], c[6] + Ts / mc * _aw(kg["current_ki"], kg["current_kp"],
                               a["e_i"], U_hold, a["v_c"]), c[7:])
        k1, a = parts.rhs(c, hj, p, g, cm, aux, False, i_hold, U_hold)
        if a0 is None:
            a0 = a
        v_peak = ca.fmax(v_peak, ca.fabs(a["v_c"]))
        i_peak = ca.fmax(i_peak, ca.fabs(a["v_s"]))
        k2, _ = parts.rhs(c + h / 2 * k1, hj, p, g, cm, aux, False, i_hold, U_hold)
        k3, _ = parts.rhs(c + h / 2 * k2, hj, p, g, cm, aux, False, i_hold, U_hold)
        k4, _ = parts.rhs(c + h * k3, hj, p, g, cm, aux, False, i_hold, U_hold)
        c = c + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    zh = xc[N_PLANT_LOOP:N_CONT]
    if s.uses_observer:
        # The ESO is linear and its inputs (y_k, u_obs,k) are held: exact ZOH update.
        if eso_input:
            Phi = ca.reshape(ez[:16], 4, 4)
            Gam = ca.reshape(ez[16:], 4, 2)
        else:
            Phi, Gam = _eso_zoh(s.variant, parts.block(g, _OBS), cm, Ts)
        zh = ca.mtimes(Phi, zh) + ca.mtimes(Gam, ca.vertcat(y, u_obs))
    elif s.cascade:
        # report the Kalman estimate in the ESO's slots: position, velocity, acceleration (the
        # reduced-form disturbance is not estimated as such: 0)
        xh = disc["kalman"]
        off, (r, c_) = data_layout(s.horizon)["P0"]
        P0 = ca.reshape(parts.data(g)[off:off + r * c_], r, c_)
        z = ca.mtimes(P0, ca.vertcat(xh, 1))
        zh = ca.vertcat(z[0], z[1], z[2], 0)
    c = ca.vertcat(c, zh)
    nxt = ca.vertcat(c, disc["position_integral"], disc["previous_measurement"],
                     disc["derivative_term"], outs["u_star"], disc["kalman"])  # fmt: skip
    limited = controller != "open-loop"
    o = {
        **outs,
        "i_ref": a0["i_ref"],
        "voltage": a0["U"],
        "x_meas": y,
        "voltage_peak": ca.fmin(v_peak, aux[AUX["bus_voltage"]]),
        "current_ref_peak": ca.fmin(i_peak, aux[AUX["current_limit"]]) if limited else i_peak,
        "voltage_saturated": ca.if_else(v_peak > aux[AUX["bus_voltage"]], 1, 0),
        "current_limited": (ca.if_else(i_peak > aux[AUX["current_limit"]], 1, 0) if limited
                            else ca.SX(0)),
    }
    out = ca.vertcat(*[o[n] for n in OUT_NAMES])
    # Common subexpressions (parameter groups, gains) are evaluated once per sample.
    nxt, out = ca.cse([nxt, out])
    ins, names = [xc, ref, fl, noise, p, g, cm, aux], list(_IN_NAMES)
    if eso_input:
        ins.append(ez)
        names.append("eso_zoh")
    if loop_input:
        ins.append(du)
        names.append("du_star")
        if n_late:
            ins.append(du_early)
            names.append("du_early")
    suffix = (("_cascade" if s.cascade else "") + ("_fast" if eso_input else "")
              + ("_loop" if loop_input else "") + (f"_delay{n_late}of{n_sub}" if n_late else ""))
    return ca.Function(f"eha_step_{controller.replace('-', '_')}{suffix}", ins, [nxt, out],
                       names, ["xc_next", "out"])


def _eso_zoh(variant: str, L, cm, Ts: float):
    """Exact ZOH (Phi[4x4], Gamma[4x2]) of the linear ESO over Ts, inputs [y, u_obs]."""
    from ..controller import observer  # SymPy: only when a graph is built
    from ..controller.zoh import zoh_casadi

    zh, yu = ca.SX.sym("zh", 4), ca.SX.sym("yu", 2)
    d = observer.eso_casadi(variant)(zh, yu[0], yu[1], cm, L)
    F = ca.substitute(ca.jacobian(d, zh), ca.vertcat(zh, yu), ca.DM.zeros(6, 1))
    G = ca.substitute(ca.jacobian(d, yu), ca.vertcat(zh, yu), ca.DM.zeros(6, 1))
    return zoh_casadi(F, G, Ts)


@cache
def eso_zoh_function(controller: str, variant: str = "model",
                     sample_time: float = 0.005, law: str = "continuous",
                     horizon: int = HORIZON) -> ca.Function:
    """``ezoh(gains, cm) -> [vec(Phi) (16); vec(Gamma) (8)]``, the ESO's exact ZOH over one
    sample (zeros for controllers without an ESO, and for the cascade law); the ``eso_zoh``
    input of the fast step (``build_step(..., eso_input=True)``)."""
    s = Structure(controller, law=law if controller in ("smc", "dvsmc") else "continuous",
                  variant=variant, horizon=horizon)
    g = ca.SX.sym("gains", len(s.gain_names()))
    cm = ca.SX.sym("cm", 4)
    if s.uses_observer:
        Phi, Gam = _eso_zoh(variant, _Parts(s).block(g, _OBS), cm, float(sample_time))
        out = ca.vertcat(ca.vec(Phi), ca.vec(Gam))
    else:
        out = ca.SX.zeros(24, 1)
    suffix = "_cascade" if s.cascade else ""
    return ca.Function(f"eha_eso_zoh_{controller.replace('-', '_')}{suffix}", [g, cm], [out],
                       ["gains", "cm"], ["eso_zoh"])


@cache
def build_parts(controller: str, *, law: str = "continuous", reaching: str = "sat",
                variant: str = "model", filtered: bool = True, observer_input: str = "omega",
                friction: bool = False, estimates: str = "eso", sample_time: float = 0.005,
                horizon: int = HORIZON, delayed: bool = False) -> tuple[ca.Function, ca.Function]:
    """The two halves of :func:`build_step`, for the reference integrator.

    ``delayed``: a computation delay (the integrator feeds the previous command over its
    first part of the sample, :func:`eha_design.sim.engine.reference_rollout`); the PID's drive
    anti-windup then reads the drive for the previous command, as :func:`build_step` with
    ``delay_substeps > 0``.

    Returns
    -------
    sample : casadi.Function
        ``sample(xc, ref, noise, gains, cm, aux) -> (held_partial[3], xc_disc[4 + NK])`` with
        ``held_partial = [u_hold, y_k, u_obs_k]`` and the new discrete states (the last NK: the
        cascade law's Kalman estimate).
    rhs : casadi.Function
        ``rhs(c[N_CONT], held[5], p, gains, cm, aux) -> dc[N_CONT]``.
    """
    s = Structure(controller, law, reaching, variant, 1, filtered, observer_input, friction,
                  estimates, horizon=horizon)
    parts = _Parts(s)
    xc, ref, fl, noise, p, g, cm, aux = _symbols(s)
    u_hold, y, u_obs, disc, outs = parts.sample(
        xc, ref, noise, g, cm, aux, float(sample_time), p, fl, 0,
        xc[IDX["previous_u_star"]] if delayed else None)
    sample = ca.Function(
        "eha_sample", [xc, ref, fl, noise, p, g, cm, aux],
        [ca.vertcat(u_hold, y, u_obs),
         ca.vertcat(disc["position_integral"], disc["previous_measurement"],
                    disc["derivative_term"], outs["u_star"], disc["kalman"])],
    )  # fmt: skip
    c = ca.SX.sym("c", N_CONT)
    held = ca.SX.sym("held", 5)
    dc, _ = parts.rhs(c, held, p, g, cm, aux)
    rhs = ca.Function("eha_cont_rhs", [c, held, p, g, cm, aux], [dc])
    return sample, rhs


@cache
def __getattr__(name: str):
    # model_coefficient_function: the 0.1.0 name of
    # :func:`eha_design.model.plant.coefficient_function`, imported on first use (SymPy)
    if name == "model_coefficient_function":
        from ..model.plant import coefficient_function

        return coefficient_function
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Sampled-data SMC / DV-SMC on the discrete model of the whole cascade (the ``"cascade"`` law).

The paper's laws (:mod:`eha_design.laws`) are continuous-time: they assume that the motor turns
at the commanded speed ``u*`` at once, and they see the position through estimates of a
continuous observer. At 200 Hz with a feedback filter neither holds: the zero-order hold, the
filter and the inner speed and current loops add about 10 ms of lag that the law does not know
(``docs/controllers.md``). This module derives the law that does know it.

**Prediction model.** The outer controller drives, through a zero-order hold, the plant together
with the inner PI loops and the feedback filter; with the limits inactive that is a linear
system, and over one sample it is exactly ``X[k+1] = Phi X[k] + Gamma u[k] (+ disturbances,
held)`` (:mod:`eha_design.controller.cascade_design` computes ``Phi, Gamma`` from the
plant's CasADi function and the drive equations the
simulation integrates). From the observer's estimate ``X_hat[k]`` the position, velocity and
acceleration ``j`` samples ahead are affine in the held command ``u``::

    [x, v, a][k+j] = f_j + h_j u,    f_j = T Phi^j X_hat[k],   h_j = T (sum_{i<j} Phi^i) Gamma

**Surface and reaching law in discrete time.** The surface ``sigma = e'' + D(e) e' + K e`` is the
paper's (classical ``D = 2 xi omega_n``, or the damping-variable ``D = gamma(e)``, Eq. 19), with
``D`` frozen at the current error over the horizon. The targets are the *exact* sampled flow of
the continuous reaching law ``sigma' = -epsilon sat(sigma/phi)`` (:func:`reaching_flow`): a
constant rate ``epsilon`` outside the boundary layer, the exponential ``exp(-epsilon Ts/phi)``
inside it, so the discrete targets approach 0 monotonically for every ``Ts`` (Gao's forward-Euler
law ``sigma + Ts rate`` overshoots 0 once ``epsilon Ts / phi > 1``).

**The law.** ``u`` makes the predicted surface follow the targets over ``N`` samples in the
least-squares sense, with a move penalty,
``min_u sum_j (sigma_j(u) - sigma*_j)^2 + lambda S (u - u_prev)^2`` (``S = sum_j (d sigma_j/du)^2``,
so ``lambda`` is dimensionless); ``sigma_j`` is affine in ``u``, so the minimiser is one closed
formula, derived here by SymPy (:func:`cascade_law`). The law cancels the modelled dynamics
over the horizon; the penalty is what keeps its input sensitivity bounded when the model is
wrong (the default design picks ``lambda`` and the Kalman weight from the loop's sensitivity
peak, :func:`eha_design.tuning.defaults.default_cascade_gains`).

**Limits inside the law.** The drive limits enter as bounds on ``u`` (:mod:`eha_design.sim.graph`
builds them): ``|u| <= speed limit`` and, because the speed-loop current reference
``i_ref = kp_w (u - omega) + I_w`` is affine in ``u`` at every predicted sample,
``|i_ref[k+j]| <= current limit`` gives an interval for ``u`` at each ``j = 1..N``; the same
for the current loop's voltage. Over the first sample the bound is on the *mean* reference,
the trapezoid ``(i_ref[k] + i_ref[k+1]) / 2``, not on ``i_ref[k]``: a new command enters as a
step, so ``i_ref`` peaks at the sample's start and falls as the motor follows within the
sample. Bounding that peak capped the speed step at ``(I_max - I_w) / kp_w`` and left the
motor at about half its current while it caught up with a load step (wang2021 with twice its
leakage, 3 kN step while holding: ``i_ref`` at the limit at every sample start for 35 ms,
the current at 15-17 A; the mean bound keeps the drive at its limit for a moment at the
sample's start and brings the deviation from 3.18 to 2.93 mm, docs/controllers.md). Of a
voltage row only the bound on the side of the motion is kept (the upper one while the
estimated motor speed is >= 0): the bus limits how fast the motor may be driven, never how
fast it slows down (braking lowers the back-EMF), but the linear prediction of the voltage at
the end of the first sample *rises* when the command falls (the current drops before the
speed does). With both sides kept, a heavy press travelling at the speed its bus sustains had
its command pinned there, whatever the surface asked, and drove 178 mm past a target it had
reached (tests/test_cascade_law.py). With one
decision variable the small QP "least squares subject to these bounds" is solved exactly by
clipping the unconstrained minimiser to the intersection of the intervals; an interval that
would make the intersection empty (the limit cannot be met within the horizon, e.g. a load
beyond the rating) is dropped, later samples first, so the command stays one the drive can
follow now. This is why the limits do not make the law a relay: it never asks for a mean
current the drive would clip.

**The observer at the current limit.** The Kalman filter's model is the linear cascade; when
the drive does clip its current reference the model would have the motor take a current it
cannot, and the filter explains the difference with its disturbance states. With a gain error
at the plant input (the check's gain x1.5, :mod:`eha_design.verify.closed_loop`) that happens
on every large step: on a 5000 kg press (tests/data/large_slow_press.toml) the force
estimate swung between -130 and +216 kN (the press carries 53 kN) in a limit cycle between the
current limits, and an elastic-load EHA limit-cycled the same way. So
when the *measured* current shows the drive at its limit (``|i| >=``
:data:`SATURATED_CURRENT_FRACTION` of it) the time update is fed the command the clipped loop
realised instead of the one sent: with back-calculation anti-windup of tracking time
``Tt = kp_w / ki_w`` (:mod:`eha_design.model.drive`) the clipped speed loop is exactly the
linear loop fed with ``u - (v_s - clip(v_s)) / kp_w``, ``v_s = kp_w (u + d - omega) + I_w``
(evaluated at the sample's start and held over it). Below that current the command is fed
as sent: there the law's mean bound lets the drive clip the start of a sample for a moment
only, and treating the whole sample as clipped cost 3.4 % of the load rejection of wang2021
with twice its leakage (docs/controllers.md).

Units (SI): positions m, velocities m/s, accelerations m/s^2, u rad/s, sigma m/s^2, epsilon
m/s^3, phi m/s^2, omega_n rad/s, delta 1/m^2, Ts s.

Examples
--------
>>> law = cascade_law("smc", "sat", horizon=2)
>>> sorted(str(s) for s in law.u.free_symbols)[:4]
['T_s', 'fa1', 'fa2', 'fv1']
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import sympy as sp

from ..diskcache import cached
from ..errors import DesignError
from ..model.symbolic import to_casadi
from .laws import (
    E0,
    E1,
    E2,
    GAINS,
    REFERENCE,
    TS,
    Surface,
    classical_surface,
    dv_surface,
    epsilon,
    k_exp,
    phi,
    reference_prediction,
    sigma,
    surface_parts,
)
from .numeric import (
    HORIZON,
    KALMAN_IDX,
    KALMAN_LABELS,
    KALMAN_UNITS,
    MAX_HORIZON,
    MEASUREMENTS,
    N_ESTIMATED,
    NK,
    PREDICTED,
    _check_horizon,
    data_layout,
    data_size,
)

__all__ = ["CascadeLaw", "HORIZON", "KALMAN_IDX", "KALMAN_LABELS", "KALMAN_UNITS", "MAX_HORIZON",
           "MEASUREMENTS", "N_ESTIMATED", "NK", "PREDICTED", "SATURATED_CURRENT_FRACTION",
           "cascade_law",
           "controller_function",
           "data_layout", "data_size", "prediction_symbols",
           "reaching_flow", "target_symbols"]

#: Estimates at the sample k: position [m], velocity [m/s], acceleration [m/s^2].
x0, v0, a0 = sp.symbols("x0 v0 a0", real=True)
#: The command being chosen and the one applied over the last sample [rad/s].
#: Fraction of the current limit [-] at which the measured current counts as the drive at its
#: limit, so that the observer's time update is fed the command the clipped speed loop
#: realised (module docstring). Any value in 0.7-0.97 gave the same verdicts on the models
#: where it matters (benchmarks/unseen_models, tests/data/large_slow_press.toml; measured).
SATURATED_CURRENT_FRACTION = 0.9

U = sp.Symbol("u", real=True)
U_PREV = sp.Symbol("u_prev", real=True)
#: Move-suppression weight lambda [-] (0: the plain least-squares fit).
MOVE_WEIGHT = sp.Symbol("lambda_u", nonnegative=True)


def prediction_symbols(horizon: int) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Symbol, ...]]:
    """``(f, h)``: symbols ``f{q}{j}``, ``h{q}{j}`` for q in x, v, a and j = 1..horizon.

    Ordered ``(fx1, fv1, fa1, fx2, ...)``: the free response and the sensitivity to ``u`` of
    ``[x, v, a]`` at sample ``k + j``.
    """
    _check_horizon(horizon)
    f = tuple(sp.Symbol(f"f{q}{j}", real=True) for j in range(1, horizon + 1) for q in "xva")
    h = tuple(sp.Symbol(f"h{q}{j}", real=True) for j in range(1, horizon + 1) for q in "xva")
    return f, h


def target_symbols(horizon: int) -> tuple[sp.Symbol, ...]:
    """Symbols ``t1..tN`` [m/s^2]: the reaching-law targets of the surface at ``k + 1..k + N``."""
    _check_horizon(horizon)
    return tuple(sp.Symbol(f"t{j}", real=True) for j in range(1, horizon + 1))


def reaching_flow(reaching: str, s: sp.Expr, Ts: sp.Expr = TS) -> sp.Expr:
    """The exact value after ``Ts`` of the continuous reaching law started at ``sigma = s``.

    - ``"sign"``: ``sigma' = -epsilon sign(sigma)``: ``sign(s) max(|s| - epsilon Ts, 0)``;
    - ``"sat"``: ``sigma' = -epsilon sat(sigma/phi)``: ``|s|`` falls at the rate epsilon down to
      the layer ``phi``, then decays as ``exp(-(epsilon/phi) t)``;
    - ``"exponential"``: ``sigma' = -epsilon sat(sigma/phi) - k_exp sigma``: the sat flow times
      ``exp(-k_exp Ts)`` (exact inside the layer; outside it a first-order splitting).

    Every branch maps ``|s|`` to a value in ``[0, |s|]`` with the sign of ``s``, so the targets
    never cross the surface, whatever ``Ts``.

    Examples
    --------
    >>> Ts = sp.Rational(1, 100)
    >>> v = reaching_flow("sat", sp.Integer(5), Ts).subs({epsilon: 100, phi: 1})
    >>> float(v)  # 5 - 100 * 0.01
    4.0
    """
    a = sp.Abs(s)
    if reaching == "sign":
        return sp.sign(s) * sp.Max(a - epsilon * Ts, 0)
    if reaching not in ("sat", "exponential"):
        raise DesignError(f"reaching law must be 'sign', 'sat' or 'exponential'; "
                          f"received {reaching!r}")
    rate = epsilon / phi
    outside = sp.Piecewise(
        (a - epsilon * Ts, a - epsilon * Ts >= phi),
        # reaches the layer after (a - phi)/epsilon, then decays for the rest of the sample
        (phi * sp.exp(-rate * (Ts - (a - phi) / epsilon)), True),
    )
    flow = sp.sign(s) * sp.Piecewise((a * sp.exp(-rate * Ts), a <= phi), (outside, True))
    if reaching == "exponential":
        flow = flow * sp.exp(-k_exp * Ts)
    return flow


@dataclass(frozen=True)
class CascadeLaw:
    """The cascade law and what it was derived from (see the module docstring).

    ``u`` is the unconstrained least-squares command in the prediction symbols
    (:func:`prediction_symbols`), the estimates ``x0, v0, a0``, the reference at ``k``
    (:data:`eha_design.laws.REFERENCE`), the surface gains, epsilon, phi (k_exp) and ``Ts``;
    ``sigma`` is the surface now, ``sigma_pred[j]`` the predicted surface at ``k + j + 1`` as a
    function of :data:`U`. ``u`` takes the targets as the symbols ``t1..tN``
    (:func:`target_symbols`); ``flow`` is the reaching-law target one sample ahead in terms of
    the symbol :data:`eha_design.laws.sigma` (the surface now, :func:`reaching_flow`). The
    target at ``k + j + 1`` is that flow applied ``j + 1`` times, which the controller composes
    numerically: composed symbolically, the nested Piecewise grew with the horizon as a power
    (three samples took 6 s, four more than 5 min).
    """

    surface: Surface
    reaching: str
    horizon: int
    u: sp.Expr
    sigma: sp.Expr
    sigma_pred: tuple[sp.Expr, ...]
    flow: sp.Expr


@cache
def cascade_law(surface_kind: str = "dvsmc", reaching: str = "sat",
                horizon: int = HORIZON) -> CascadeLaw:
    """Derive the cascade law for a surface, a reaching law and a horizon (cached).

    Parameters
    ----------
    surface_kind : {"smc", "dvsmc"}
        Classical surface (``xi``) or the damping-variable surface (``xi_min, xi_max, delta``).
    reaching : {"sign", "sat", "exponential"}
    horizon : int
        Samples ``N`` over which the predicted surface is fitted to its targets, 1..10.

    Returns
    -------
    CascadeLaw

    Raises
    ------
    DesignError
        Unknown surface or reaching law, horizon out of range, or a prediction that does not
        depend on ``u`` (no law exists).
    """
    if surface_kind not in ("smc", "dvsmc"):
        raise DesignError(f"surface_kind must be 'smc' or 'dvsmc'; received {surface_kind!r}")
    _check_horizon(horizon)
    surface = classical_surface() if surface_kind == "smc" else dv_surface()
    D, K = surface_parts(surface)
    xd, xd1, xd2, _ = REFERENCE
    e_now = (x0 - xd, v0 - xd1, a0 - xd2)
    sigma_now = surface.sigma.subs({E0: e_now[0], E1: e_now[1], E2: e_now[2]},
                                   simultaneous=True)
    D_frozen = D.subs(E0, e_now[0])
    f, h = prediction_symbols(horizon)
    t = target_symbols(horizon)
    preds = []
    for j in range(horizon):
        # the reference j+1 samples ahead, with its jerk held (exact for polynomial references)
        r = reference_prediction((j + 1) * TS)
        e = [f[3 * j + q] + h[3 * j + q] * U - r[q] for q in range(3)]
        preds.append(e[2] + D_frozen * e[1] + K * e[0])
    # every predicted surface is affine in u, sigma_j = alpha_j + beta_j u, so the fit
    # sum_j (sigma_j - t_j)^2 + lambda S (u - u_prev)^2 is quadratic in u with curvature
    # 2 (1 + lambda) S, S = sum_j beta_j^2 > 0; the move penalty is scaled by S, so that the
    # weight lambda is dimensionless: lambda = 1 halves the step towards the fit's optimum.
    # The stationary point, from the affine parts (tests/test_cascade_law.py checks it against
    # the cost rebuilt from sigma_pred).
    alpha = [p.subs(U, 0) for p in preds]
    beta = [sp.diff(p, U) for p in preds]
    if any(b.has(U) for b in beta):
        raise DesignError(f"cascade law ({surface_kind}): the predicted surface does not depend "
                          "on u affinely")
    S = sum(b**2 for b in beta)
    if S == 0:
        raise DesignError(f"cascade law ({surface_kind}): the predicted surface does not depend "
                          "on u")
    u_star = (sum(b * (tj - a) for a, b, tj in zip(alpha, beta, t, strict=True))
              + MOVE_WEIGHT * S * U_PREV) / ((1 + MOVE_WEIGHT) * S)
    return CascadeLaw(surface, reaching, horizon, u_star, sigma_now, tuple(preds),
                      reaching_flow(reaching, sigma))


# --------------------------------------------------------------------------- the controller step

def _block(data, layout, name):
    off, (r, c) = layout[name]
    return ca.reshape(data[off:off + r * c], r, c)


@cache
def controller_function(surface_kind: str = "dvsmc", reaching: str = "sat",
                        horizon: int = HORIZON, sample_time: float = 0.005,
                        filtered: bool = True):
    """One sample of the cascade controller as a ``casadi.Function`` (SX).

    ``ctrl(ref[4], y[3], x_prev[NK], u_prev, data, gains, move_weight, limits[2], kp_speed,
    voltage_limit, kp_current) -> (u, sigma, x_hat[NK])``

    1. Kalman update (current-estimator form): ``X_bar = Phi [x_prev; 1] + Gamma u_d``,
       ``X_hat = X_bar + M (y - C X_bar)`` with ``C`` picking the filtered (or, without a filter,
       the raw) position, the motor speed and the current; ``u_d = u_prev`` unless the
       measured current is at the limit (``|y[2]| >= SATURATED_CURRENT_FRACTION limits[1]``),
       then the command the clipped speed loop realised, ``u_prev - (v_s - clip(v_s)) /
       kp_speed`` at the start of the last sample (module docstring);
    2. the prediction ``P_j [X_hat; 1] + H_j u`` and the least-squares command of
       :func:`cascade_law` on the reaching-law targets;
    3. the bounds ``|u| <= limits[0]`` (speed [rad/s]), ``|i_ref[k+j]| <= limits[1]``
       (current [A], ``i_ref = kp_speed (u + d - omega) + I_w`` with ``d`` the estimated
       command offset) and ``|U[k+j]| <= voltage_limit``
       (the current loop's voltage [V], ``U = kp_current (i_ref - i) + I_i``: the speed the bus
       can sustain under load, often well below ``U_bus / Ke``) for j = 1..horizon, and for
       the first sample on the mean of its two ends (``(i_ref[k] + i_ref[k+1]) / 2``, the
       same for ``U``: the module docstring says why; of ``U`` only the side of the motion,
       by the sign of the estimated motor speed), intersected in order and an interval
       dropped if it would empty the intersection; the command is the least-squares one
       clipped to the result (the exact solution of the one-variable QP).

    ``ref`` = [xd, xd', xd'', xd'''] [m, m/s, m/s^2, m/s^3] at the sample; ``y`` [m, rad/s, A];
    ``data`` :func:`data_layout`; ``gains`` as :data:`eha_design.laws.GAINS` for the surface.
    """
    # building takes seconds (SymPy derivation and translation): cached on disk too
    return cached("cascade_controller", (surface_kind, reaching, horizon, float(sample_time),
                                         bool(filtered)),
                  lambda: _build_controller(surface_kind, reaching, horizon, sample_time,
                                            filtered))


def _build_controller(surface_kind, reaching, horizon, sample_time, filtered):
    law = cascade_law(surface_kind, reaching, horizon)
    layout = data_layout(horizon)
    ref, y = ca.SX.sym("ref", 4), ca.SX.sym("y", 3)
    xp, up = ca.SX.sym("x_prev", NK), ca.SX.sym("u_prev")
    data = ca.SX.sym("data", data_size(horizon))
    gains = ca.SX.sym("gains", len(GAINS[surface_kind]))
    lim, kps = ca.SX.sym("limits", 2), ca.SX.sym("kp_speed")
    lam = ca.SX.sym("move_weight")
    u_max, kpc = ca.SX.sym("voltage_limit"), ca.SX.sym("kp_current")
    # 1. Kalman update, fed the command the drive realised when it was at its current limit
    v_s = kps * (up + xp[KALMAN_IDX["command_offset"]] - xp[KALMAN_IDX["omega"]]) + \
        xp[KALMAN_IDX["speed_integral"]]
    clipped = v_s - ca.fmin(ca.fmax(v_s, -lim[1]), lim[1])
    at_limit = ca.fabs(y[2]) >= SATURATED_CURRENT_FRACTION * lim[1]
    u_drive = up - ca.if_else(at_limit, clipped, 0) / kps
    xbar = ca.mtimes(_block(data, layout, "Phi"), ca.vertcat(xp, 1)) + \
        _block(data, layout, "Gamma") * u_drive
    pos = KALMAN_IDX["filter_y"] if filtered else KALMAN_IDX["x"]
    innov = y - ca.vertcat(xbar[pos], xbar[KALMAN_IDX["omega"]], xbar[KALMAN_IDX["i"]])
    xh = xbar + ca.mtimes(_block(data, layout, "M"), innov)
    xe = ca.vertcat(xh, 1)
    # 2. prediction and the unconstrained least-squares command
    # the estimates now; H0 is 0 unless modes are residualised (then it holds their steady
    # response to the command applied over the last sample)
    z0 = ca.mtimes(_block(data, layout, "P0"), xe) + _block(data, layout, "H0") * up
    f_sym, h_sym = prediction_symbols(horizon)
    values = {x0: z0[0], v0: z0[1], a0: z0[2], TS: float(sample_time), U_PREV: up,
              MOVE_WEIGHT: lam}
    values.update({s: ref[i] for i, s in enumerate(REFERENCE)})
    values.update({s: gains[i] for i, s in enumerate(GAINS[surface_kind])})
    fj, hj = [], []
    for j in range(1, horizon + 1):
        fj.append(ca.mtimes(_block(data, layout, f"P{j}"), xe))
        hj.append(_block(data, layout, f"H{j}"))
        for q in range(3):
            values[f_sym[3 * (j - 1) + q]] = fj[-1][q]
            values[h_sym[3 * (j - 1) + q]] = hj[-1][q]
    (sigma_now,) = to_casadi([law.sigma], values)
    s_in = ca.SX.sym("s")
    flow_values = {k: v for k, v in values.items() if k in law.flow.free_symbols}
    flow_values[sigma] = s_in
    (flow_expr,) = to_casadi([law.flow], flow_values)
    flow = ca.Function("reaching_flow", [s_in, gains], [flow_expr])
    target = sigma_now
    for t in target_symbols(horizon):
        target = flow(target, gains)
        values[t] = target
    (u_ls,) = to_casadi([law.u], values)
    # 3. the drive limits as bounds on u: |a + b u| <= limit at each predicted sample
    lo, hi = -lim[0], lim[0]
    big = 1e300
    # the first sample's mean (trapezoid of its two ends: the new command enters as a step,
    # so its start is the peak), then the predicted samples 1..N
    rows = [((z0 + fj[0]) / 2, hj[0] / 2)] + list(zip(fj, hj, strict=True))
    w, iw = PREDICTED.index("omega"), PREDICTED.index("speed_integral")
    ic, ii = PREDICTED.index("i"), PREDICTED.index("current_integral")
    d = xh[KALMAN_IDX["command_offset"]]  # the drive receives u + d (held over the horizon)
    # the bus limits how fast the motor may be driven, never how fast it slows down: of a
    # voltage row only the bound on the side of the motion is kept (module docstring)
    forward = z0[w] >= 0
    for f, h in rows:
        a_i, b_i = kps * (d - f[w]) + f[iw], kps * (1 - h[w]) + h[iw]  # current reference
        a_u, b_u = kpc * (a_i - f[ic]) + f[ii], kpc * (b_i - h[ic]) + h[ii]  # voltage
        for a, b, limit, voltage in ((a_i, b_i, lim[1], False), (a_u, b_u, u_max, True)):
            ok = ca.fabs(b) > 1e-12 * ca.fmax(ca.fabs(kps) + ca.fabs(kpc), 1e-300)
            bb = ca.if_else(ok, b, 1)
            l1, l2 = (-limit - a) / bb, (limit - a) / bb
            lj = ca.if_else(ok, ca.fmin(l1, l2), -big)
            hj_ = ca.if_else(ok, ca.fmax(l1, l2), big)
            if voltage:
                lj = ca.if_else(forward, -big, lj)
                hj_ = ca.if_else(forward, hj_, big)
            nlo, nhi = ca.fmax(lo, lj), ca.fmin(hi, hj_)
            keep = nlo <= nhi
            lo, hi = ca.if_else(keep, nlo, lo), ca.if_else(keep, nhi, hi)
    u_cmd = ca.fmin(ca.fmax(u_ls, lo), hi)
    name = f"cascade_{surface_kind}_{reaching}_N{horizon}" + ("" if filtered else "_nofilter")
    return ca.Function(name, [ref, y, xp, up, data, gains, lam, lim, kps, u_max, kpc],
                       [u_cmd, sigma_now, xh],
                       ["ref", "y", "x_prev", "u_prev", "data", "gains", "move_weight", "limits",
                        "kp_speed", "voltage_limit", "kp_current"], ["u", "sigma", "x_hat"])

"""How well could the actuator itself hold position on a load step? A trajectory that shows it.

The question behind a load-step goal: is a peak deviation of X mm beyond the actuator, or only
beyond the controller? This script answers the first half with a feasible trajectory. It
optimises the motor *voltage* directly (no speed or current loop, no sampling, no estimation:
the step is known the instant it happens) on the plant (the 5-state model, SI units) held at
rest at ``--hold`` of the stroke under its load, which steps by ``--step`` of the model's load
at t = 0. Constraints: ``|U| <= motor.bus_voltage``, ``|i| <= motor.current_limit`` at every
node, and at the end the plant holds the same position under the new load (its equilibrium),
so the trajectory cannot buy a smaller peak by drifting away afterwards. Objective: the peak
``|x - x_hold|`` over the nodes. Direct multiple shooting, RK4, solved by IPOPT.

What the number means: the plant is affine in its states and the voltage
(``eha_design.model.plant``, the default constant friction), the bounds are boxes and the peak
is the max of affine functions, so the problem is convex and IPOPT's optimum is the global one
for voltages held over the node spacing ``h``. It is solved a second way, as a linear program
on the exact ZOH of the plant (SciPy's HiGHS, ``lp_*``) *without* the final rest condition, a
relaxation: so ``lp_*`` bounds also controllers that take longer to recover than the horizon
(on wang2021 and on ``benchmarks/unseen_models/tiny_fast_eha.toml`` the rest condition does
not bind: the two agree to the RK4 error). With the current bounded at the nodes only it is a
bound for voltages held over ``h``; it falls as ``h`` does (``--dt``: on wang2021 with leakage
x2, 2.389 -> 2.378 mm from sample 2 for h = 0.5 -> 0.25 ms). A controller that deviates
more than ``best_mm`` is limited by what it knows and how it acts (sampling, inner loops,
estimation), not by the motor's ratings.

The same problem started from the DV-SMC run's state at sample ``L`` (``voltage_fromL``, L =
1, 2): what any drive could still do once it acts on the step from that sample on. At sample 1
no controller has seen the step yet, so for L = 1 the LP is a bound on every controller with
these inner loops; for L = 2 on every controller whose command over the first sample after
the step is the DV-SMC's (which has seen 5 ms of it and reacted a little: 554 -> 558 rad/s on
wang2021 with leakage x2). ``dvsmc_mm`` is the DV-SMC's peak at its samples; between them it
can be higher (the replay of its commands, printed, integrates through the sample: on the tiny
EHA 0.0400 mm against 0.0387 at the samples, above ``lp_from2_mm`` = 0.0391).

Second, closer to what a controller can do (``--held``, on by default): the best *held speed
commands* found, one per controller sample ``Ts`` and within the speed limit, fed through the
design's own speed and current PI loops with their limits (``eha_design.model.drive``, the
equations the simulator integrates, RK4 at ``substeps_for``), the step known exactly from
sample ``L`` after it on (``L = 1``: the first sample after the step; before ``L`` the
commands are the DV-SMC's own, which has not seen the step yet). Found by SciPy's differential
evolution then Powell over the first commands, the rest the DV-SMC's; again achievable, not a
bound. The replay of the DV-SMC's own commands through the same equations is printed as a
check against its closed-loop run.

Beside them, the default DV-SMC and PID of ``design_for(model)`` on the same plant and step
(controller model: the model; the plant may differ, ``--plant``), as in
``bench_robustness.py``. Their recovery time (to 5 % of their peak) sets the horizon of the
optimisation, so the trajectory has no more time to recover than the controllers took; the
node spacing is the smaller of a tenth of the controller sample and the fastest plant time
constant (hydraulic mode, electrical ``L/R``; RK4 at ``h omega <= 1``). The printed ``best_mm``
is the optimised voltages replayed by a second integrator (SciPy's Radau at rtol 1e-10, each
voltage held over its interval), so the RK4 of the optimisation does not flatter it; the
replay's current must stay within 0.1 % of the limit between the nodes too (the nodes' bound is
tightened until it does).

    python benchmarks/bench_load_bound.py [MODEL] [--plant cylinder.leakage=2] [--step 0.6]
        [--hold 0.5] [--nodes-max 4000] [--dt SECONDS] [--no-held] [--seed 1]

The last line::

    model=NAME plant=SPEC step_N=X best_mm=X voltage_from1_mm=X voltage_from2_mm=X
        lp_from0_mm=X lp_from1_mm=X lp_from2_mm=X held_from1_mm=X held_from2_mm=X dvsmc_mm=X
        pid_mm=X dvsmc_vs_best=X
"""

from __future__ import annotations

import argparse
import math
import time

import casadi as ca
import numpy as np
from bench_cascade_grid import scaled_plant

from eha_design.model.derived import derived_quantities
from eha_design.model.numeric import equilibrium, parameter_vector
from eha_design.model.params import load_model
from eha_design.model.plant import plant_function
from eha_design.sim.references import Step
from eha_design.sim.run import simulate
from eha_design.tuning.resolve import design_for

#: How far the replayed current may exceed the limit between the nodes [-]: 0.1 %, the size of
#: a current sensor's calibration error, small against the 0.4-1 % the held voltages overshoot
#: by with the bound at the nodes only (measured on the shipped models).
CURRENT_TOLERANCE = 1e-3


def rk4_step(rate, x, h: float):
    """One classical RK4 step of ``x' = rate(x)`` over ``h`` [s]."""
    k1 = rate(x)
    k2 = rate(x + h / 2 * k1)
    k3 = rate(x + h / 2 * k2)
    k4 = rate(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def controller_run(plant, model, design, controller: str, x_hold: float, f0: float, f1: float,
                   duration: float):
    """Peak deviation [m] and recovery time [s] (last sample above 5 % of the peak) of
    ``controller`` holding ``x_hold`` when the load steps from ``f0`` to ``f1`` [N] at 0.5 s."""
    r = simulate(plant, controller, x_hold, 0.5 + duration, design, x0=x_hold,
                 load=Step(f1, 0.5, f0), controller_model=model, on_divergence="return")
    k0 = int(round(0.5 / design.sample_time))
    dev = np.abs(r.x - x_hold)[k0:]
    above = np.flatnonzero(dev > 0.05 * dev.max())
    guess = (r.time[k0:] - 0.5, np.asarray(r.states)[k0:], np.asarray(r.outputs["voltage"])[k0:],
             np.asarray(r.outputs["u_star"])[k0:])
    return (float(dev.max()), float((above[-1] + 1) * design.sample_time if above.size else 0.0),
            guess)


def _problem(plant, x_hold: float, f0: float, f1: float, horizon: float, h: float, x_start,
             t_start: float):
    """What :func:`best_trajectory` and :func:`lp_trajectory` share: ``(n, h, f, p, end, ff,
    x_first, sx)``, the node count and spacing over what is left of the horizon after
    ``t_start``, the plant function and parameters, the rest state under ``f1``, the friction
    force, the start state and the states' natural sizes ``sx`` [m, m/s (a stroke in 0.1 s),
    Pa, rad/s, A] the unknowns are scaled by."""
    horizon = horizon - t_start
    n = max(2, int(math.ceil(horizon / h)))
    start, end = equilibrium(plant, x_hold, f0), equilibrium(plant, x_hold, f1)
    x_first = np.asarray(start.x if x_start is None else x_start, float)
    stroke = plant.cylinder.stroke
    sx = np.array([stroke, 10.0 * stroke, max(abs(float(end.x[2])), 1e5),
                   max(abs(float(end.x[3])), 10.0), plant.motor.current_limit])
    return (n, horizon / n, plant_function(), parameter_vector(plant), end, float(start.F_f),
            x_first, sx)


def best_trajectory(plant, x_hold: float, f0: float, f1: float, horizon: float, h: float,
                    guess=None, current_factor: float = 1.0, x_start=None, t_start: float = 0.0):
    """The voltage trajectory minimising the peak deviation (module docstring): ``(peak [m],
    nodes, solver status, time of the peak [s], peak |i| [A])``. ``guess``: ``(t, states,
    voltage)`` of a closed-loop run to start from (interpolated onto the nodes), or the ``z``
    of an earlier solve; ``current_factor``: the nodes' current bound as a fraction of the
    limit (the current overshoots it a little between the nodes). ``x_start``: the plant state
    [SI] at ``t_start`` [s] after the step, the trajectory's start (default: at rest under
    ``f0`` at the step); the horizon still ends ``horizon`` after the step."""
    n, h, f, p, end, ff, x_first, sx = _problem(plant, x_hold, f0, f1, horizon, h, x_start,
                                                t_start)
    i_max, u_bus = plant.motor.current_limit, plant.motor.bus_voltage
    xs, us = ca.SX.sym("x", 5), ca.SX.sym("u")

    def rate(x):
        return f(x, us, p, f1, ff, 0)[0]

    step = ca.Function("rk4", [xs, us], [rk4_step(rate, xs, h)]).map(n)
    # scaled unknowns: states by their natural size, voltage by the bus, the peak by the stroke
    stroke = plant.cylinder.stroke
    Xn, Un, sn = ca.MX.sym("X", 5, n + 1), ca.MX.sym("U", 1, n), ca.MX.sym("s")
    X = ca.diag(sx) @ Xn
    gaps = ca.vec((X[:, 1:] - step(X[:, :n], u_bus * Un)) / np.tile(sx, (n, 1)).T)
    dev = (X[0, :] - x_hold) / stroke
    g = ca.vertcat(Xn[:, 0] - x_first / sx, gaps,
                   (Xn[:, n] - np.asarray(end.x, float) / sx),
                   ca.vec(sn - dev), ca.vec(sn + dev))
    n_eq = 5 + 5 * n + 5
    lbg = np.r_[np.zeros(n_eq), np.zeros(2 * (n + 1))]
    ubg = np.r_[np.zeros(n_eq), np.full(2 * (n + 1), np.inf)]
    c = current_factor
    lbx = np.r_[np.tile([-np.inf] * 4 + [-c], n + 1), -np.ones(n), 0.0]
    ubx = np.r_[np.tile([np.inf] * 4 + [c], n + 1), np.ones(n), np.inf]
    w = ca.vertcat(ca.vec(Xn), ca.vec(Un), sn)
    solver = ca.nlpsol("bound", "ipopt", {"x": w, "f": sn, "g": g},
                       {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                        "ipopt.max_iter": 1000, "ipopt.tol": 1e-9,
                        "ipopt.mu_strategy": "adaptive"})
    if isinstance(guess, np.ndarray):  # an earlier solve of this problem
        x_init, u_init, s_init = guess[:5 * (n + 1)], guess[5 * (n + 1):-1], guess[-1]
        x_init = x_init.copy()
        x_init[4::5] = np.clip(x_init[4::5], -c, c)
    elif guess is None:
        x_init = np.tile(x_first / sx, n + 1)
        u_init = np.full(n, float(end.U) / u_bus)
        s_init = 0.01
    else:  # the controller's run: feasible in the dynamics up to its sampling, a good start
        t, states, volts = guess[:3]
        tn = t_start + np.arange(n + 1) * h
        xi = np.stack([np.interp(tn, t, states[:, j]) for j in range(5)], axis=1)
        xi[:, 4] = np.clip(xi[:, 4], -i_max, i_max)
        x_init = (xi / sx).ravel()
        u_init = np.clip(np.interp(tn[:-1], t, volts) / u_bus, -1.0, 1.0)
        s_init = 1.01 * float(np.max(np.abs(xi[:, 0] - x_hold))) / stroke
    sol = solver(x0=np.r_[x_init, u_init, s_init], lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    status = solver.stats()["return_status"]
    z = np.asarray(sol["x"]).ravel()
    traj = z[:5 * (n + 1)].reshape(n + 1, 5) * sx
    volts = z[5 * (n + 1):5 * (n + 1) + n] * u_bus
    k = int(np.argmax(np.abs(traj[:, 0] - x_hold)))
    return (float(z[-1] * stroke), n, status, t_start + k * h, float(np.abs(traj[:, 4]).max()),
            replay(plant, x_first, volts, h, f1, ff, x_hold), z)


def within_limit(plant, x_hold: float, f0: float, f1: float, horizon: float, h: float, guess,
                 **start):
    """:func:`best_trajectory` with the nodes' current bound shrunk until the Radau replay keeps
    the limit within ``CURRENT_TOLERANCE`` (at most four solves): ``(peak [m], nodes, status,
    time of the peak [s], peak |i| at the nodes [A], replayed peak [m], replayed peak |i| [A],
    the nodes' bound as a fraction of the limit)``. ``start``: ``x_start, t_start``."""
    factor, i_lim = 1.0, plant.motor.current_limit
    for _ in range(4):
        best, n, status, t_peak, i_peak, (rep, rep_i), guess = best_trajectory(
            plant, x_hold, f0, f1, horizon, h, guess, factor, **start)
        if rep_i <= i_lim * (1 + CURRENT_TOLERANCE):
            break
        factor *= i_lim / rep_i * (1 - CURRENT_TOLERANCE)
    return best, n, status, t_peak, i_peak, rep, rep_i, factor


def lp_trajectory(plant, x_hold: float, f0: float, f1: float, horizon: float, h: float,
                  x_start=None, t_start: float = 0.0, end_at_rest: bool = True) -> float:
    """The problem of :func:`best_trajectory` as a linear program (a second method): the plant
    is affine in its states and the voltage (``model/plant.py``), so over a voltage held for
    ``h`` its exact ZOH is affine too, the current and voltage bounds are linear and the peak
    is the max of affine functions; the LP's optimum (SciPy's HiGHS) is the global one, with
    the current bounded at the nodes. ``end_at_rest=False`` drops the final equilibrium, a
    relaxation. Returns the optimal peak |x - x_hold| over the nodes [m]."""
    from scipy.linalg import expm
    from scipy.optimize import linprog

    n, h, f, p, end, ff, x_first, sx = _problem(plant, x_hold, f0, f1, horizon, h, x_start,
                                                t_start)
    c0, A, B = (np.asarray(v, float) for v in f(np.zeros(5), 0.0, p, f1, ff, 0))
    M = np.zeros((7, 7))
    M[:5, :5], M[:5, 5], M[:5, 6] = A, B.ravel(), c0.ravel()
    E = expm(M * h)
    Ad, Bd, cd = E[:5, :5], E[:5, 5], E[:5, 6]
    i_max, u_bus, stroke = plant.motor.current_limit, plant.motor.bus_voltage, plant.cylinder.stroke
    # X_k = F_k + G_k u (u = U / U_bus, n values) for k = 0..n
    F, G = np.zeros((n + 1, 5)), np.zeros((n + 1, 5, n))
    F[0] = x_first
    for k in range(n):
        F[k + 1] = Ad @ F[k] + cd
        G[k + 1] = Ad @ G[k]
        G[k + 1, :, k] += Bd * u_bus
    # unknowns [u (n), s]; s >= +-(x_k - x_hold) / stroke, |i_k| <= i_max
    ones = np.ones((n + 1, 1))
    pos, cur = G[:, 0, :] / stroke, G[:, 4, :] / i_max
    pos0, cur0 = (F[:, 0] - x_hold) / stroke, F[:, 4] / i_max
    A_ub = np.block([[pos, -ones], [-pos, -ones], [cur, 0 * ones], [-cur, 0 * ones]])
    b_ub = np.r_[-pos0, pos0, 1 - cur0, 1 + cur0]
    A_eq = b_eq = None
    if end_at_rest:
        A_eq = np.c_[G[n] / sx[:, None], np.zeros(5)]
        b_eq = (np.asarray(end.x, float) - F[n]) / sx
    res = linprog(np.r_[np.zeros(n), 1.0], A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq,
                  bounds=[(-1.0, 1.0)] * n + [(0.0, None)], method="highs")
    if res.status != 0:
        raise RuntimeError(f"LP: {res.message}")
    return float(res.x[-1] * stroke)


def replay(plant, x_start, volts, h: float, f1: float, ff: float, x_hold: float):
    """The optimised voltages, each held over its interval, integrated by SciPy's Radau at
    rtol 1e-10 (a second integrator, not the optimiser's RK4): ``(peak |x - x_hold| [m], peak
    |i| [A])`` over 20 points per interval."""
    from scipy.integrate import solve_ivp

    from eha_design.model.plant import rhs_numeric

    x, peak, i_peak = np.asarray(x_start, float), 0.0, 0.0
    scale = np.abs(x) + np.array([1e-6, 1e-6, 1.0, 1e-3, 1e-4])
    for u in volts:
        sol = solve_ivp(rhs_numeric, (0.0, h), x, method="Radau", rtol=1e-10,
                        atol=1e-10 * scale, args=(float(u), plant, f1, ff),
                        t_eval=np.linspace(0.0, h, 21))
        if not sol.success:
            raise RuntimeError(f"replay: {sol.message}")
        peak = max(peak, float(np.max(np.abs(sol.y[0] - x_hold))))
        i_peak = max(i_peak, float(np.max(np.abs(sol.y[4]))))
        x = sol.y[:, -1]
    return peak, i_peak


def held_commands(plant, design, x_hold: float, f0: float, f1: float, u_law: np.ndarray,
                  first: int, n_free: int, seed: int):
    """Best held speed commands found (module docstring) with the step known from sample
    ``first`` on: ``(peak [m], peak of the DV-SMC's own commands replayed [m])``. ``u_law``:
    the DV-SMC's commands [rad/s] from the step's sample on; commands ``first ..
    first + n_free - 1`` are free within the speed limit ``U_bus / Ke``, the others are
    ``u_law``'s."""
    from scipy.optimize import differential_evolution, minimize

    from eha_design.model.drive import drive_signals, integral_rates
    from eha_design.sim.run import substeps_for

    ts, m = design.sample_time, substeps_for(plant, design)
    h = ts / m
    f, p = plant_function(), parameter_vector(plant)
    start = equilibrium(plant, x_hold, f0)
    ff = float(start.F_f)
    mo, sl, cl = plant.motor, design.speed_loop, design.current_loop
    c, u = ca.SX.sym("c", 7), ca.SX.sym("u")
    sig = drive_signals(u, c[3], c[4], c[5], c[6], sl.kp, cl.kp, mo.current_limit,
                        mo.bus_voltage)
    rate = ca.Function("rate", [c, u], [ca.vertcat(
        f(c[:5], sig["U"], p, f1, ff, 0)[0], *integral_rates(sig, sl.ki, sl.kp, cl.ki, cl.kp))])
    cc, xs = c, []
    for _ in range(m):
        cc = rk4_step(lambda z: rate(z, u), cc, h)
        xs.append(cc[0])
    # the whole run of len(u_law) samples as one CasADi function: its peak |x - x_hold| [m]
    us = ca.SX.sym("us", len(u_law))
    # at rest: the speed integral holds the current, the current integral the voltage
    ck = ca.SX(np.r_[np.asarray(start.x, float), float(start.x[4]), float(start.U)])
    peak = 0
    one = ca.Function("one", [c, u], [cc, ca.mmax(ca.fabs(ca.vertcat(*xs) - x_hold))])
    for k in range(len(u_law)):
        ck, pk = one(ck, us[k])
        peak = ca.fmax(peak, pk)
    run = ca.Function("run", [us], [peak])
    w_lim = mo.bus_voltage / mo.back_emf_constant
    lo, hi = first, min(first + n_free, len(u_law))

    def peak_of(v):
        full = u_law.copy()
        full[lo:hi] = np.clip(v, -w_lim, w_lim)
        return float(run(full))

    x0 = np.clip(u_law[lo:hi], -0.999 * w_lim, 0.999 * w_lim)
    de = differential_evolution(peak_of, [(-w_lim, w_lim)] * (hi - lo), seed=seed, maxiter=150,
                                popsize=15, tol=1e-7, polish=False, x0=x0)
    best = minimize(peak_of, de.x, method="Powell",
                    options={"maxfev": 5000, "xtol": 1e-3 * w_lim, "ftol": 1e-7})
    return min(best.fun, de.fun), float(run(u_law))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--plant", default="", metavar="KEY=FACTOR[,...]",
                    help="the plant's parameter factors (the controllers keep the model)")
    ap.add_argument("--step", type=float, default=0.6,
                    help="load step as a fraction of the model's load [-] (default 0.6)")
    ap.add_argument("--hold", type=float, default=0.5,
                    help="held position as a fraction of the stroke [-] (default 0.5)")
    ap.add_argument("--nodes-max", type=int, default=4000,
                    help="at most this many shooting intervals (default 4000)")
    ap.add_argument("--dt", type=float, default=None,
                    help="node spacing [s] (default: from the sample and the plant's time "
                         "scales, module docstring); halve it to see the result converge")
    ap.add_argument("--no-held", action="store_true",
                    help="skip the held-command search (the slower half)")
    ap.add_argument("--seed", type=int, default=1, help="differential evolution's seed")
    a = ap.parse_args(argv)
    model = load_model(a.model)
    plant = scaled_plant(model, a.plant)
    design = design_for(model)
    x_hold = a.hold * model.cylinder.stroke
    f0 = plant.load.force
    f1 = f0 + a.step * model.load.force
    t0 = time.perf_counter()
    runs = {c: controller_run(plant, model, design, c, x_hold, f0, f1, 1.0)
            for c in ("dvsmc", "pid")}
    horizon = max(runs["dvsmc"][1], 10 * design.sample_time)
    dq = derived_quantities(plant)
    fast = [1.0 / dq.hydraulic_natural_frequency_rad_s,
            plant.motor.inductance / plant.motor.resistance]
    h = a.dt or max(min(design.sample_time / 10.0, min(t for t in fast if t > 0)),
                    horizon / a.nodes_max)
    i_lim = plant.motor.current_limit
    best, n, status, t_peak, i_peak, rep, rep_i, factor = within_limit(
        plant, x_hold, f0, f1, horizon, h, runs["dvsmc"][2])
    # the same from the DV-SMC run's state at sample L: what any drive could still do once
    # it acts on the step from that sample on (module docstring)
    late = {}
    for first in (1, 2):
        x_l = np.asarray(runs["dvsmc"][2][1][first], float)
        r_l = within_limit(plant, x_hold, f0, f1, horizon, h, runs["dvsmc"][2],
                           x_start=x_l, t_start=first * design.sample_time)
        ok_l = (r_l[2] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
                and r_l[6] <= i_lim * (1 + CURRENT_TOLERANCE))
        late[first] = max(r_l[5], abs(x_l[0] - x_hold)) if ok_l else math.nan
    # the same three problems as linear programs without the rest condition (relaxations,
    # global optima: the plant is affine)
    lp = {k: lp_trajectory(plant, x_hold, f0, f1, horizon, h,
                           x_start=None if k == 0 else runs["dvsmc"][2][1][k],
                           t_start=k * design.sample_time, end_at_rest=False)
          for k in (0, 1, 2)}
    held = {}
    if not a.no_held:
        u_law = np.asarray(runs["dvsmc"][2][3], float)
        n = int(round(horizon / design.sample_time))
        t_peak_law = int(np.argmax(np.abs(runs["dvsmc"][2][1][:, 0] - x_hold)))
        n_free = max(4, min(12, t_peak_law + 2))  # the commands up to just past the peak
        for first in (1, 2):
            held[first] = held_commands(plant, design, x_hold, f0, f1, u_law[:n + 1], first,
                                        n_free, a.seed)
    wall = time.perf_counter() - t0
    print(f"# {model.name}{'; plant: ' + a.plant if a.plant else ''}: hold {x_hold:g} m, load "
          f"{f0:g} -> {f1:g} N at t = 0; horizon {horizon:g} s (the DV-SMC's recovery), "
          f"{n} intervals of {horizon / n * 1e3:.3g} ms, node current bound {factor:.4g} of the "
          f"limit; IPOPT: {status}; wall {wall:.1f} s")
    print(f"voltage-driven, step known at once: peak {best * 1e3:.4g} mm at {t_peak * 1e3:.3g} ms,"
          f" |i| up to {i_peak:.3g} A of {plant.motor.current_limit:g}; the same voltages "
          f"integrated by Radau: peak {rep * 1e3:.4g} mm, |i| up to {rep_i:.4g} A")
    for first, peak in late.items():
        print(f"voltage-driven from the DV-SMC's state at sample {first} (the step acted on from "
              f"then on): peak {peak * 1e3:.4g} mm (Radau replay)")
    print("the same as linear programs without the rest condition (HiGHS, exact ZOH, current "
          "bounded at the nodes): "
          + ", ".join(f"from sample {k} {v * 1e3:.4g} mm" for k, v in lp.items()))
    for first, (peak, law) in held.items():
        print(f"held speed commands through the design's inner loops, step known from sample "
              f"{first}: peak {peak * 1e3:.4g} mm (the DV-SMC's own commands replayed: "
              f"{law * 1e3:.4g} mm)")
    for c, (peak, rec, _) in runs.items():
        print(f"{c:>5}: peak {peak * 1e3:.4g} mm, recovered (5 % of peak) in {rec:.3g} s")
    # the number reported is the replay's (the second integrator), if the current stayed
    # within CURRENT_TOLERANCE of the limit between the nodes too
    ok = (status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
          and rep_i <= i_lim * (1 + CURRENT_TOLERANCE))
    best = rep
    print(f"model={model.name} plant={a.plant or 'nominal'} step_N={f1 - f0:g} "
          f"best_mm={best * 1e3 if ok else math.nan:.4g} "
          + "".join(f"voltage_from{k}_mm={late[k] * 1e3:.4g} " for k in late)
          + "".join(f"lp_from{k}_mm={lp[k] * 1e3:.4g} " for k in lp)
          + "".join(f"held_from{k}_mm={held[k][0] * 1e3:.4g} " for k in held)
          + f"dvsmc_mm={runs['dvsmc'][0] * 1e3:.4g} "
          f"pid_mm={runs['pid'][0] * 1e3:.4g} "
          f"dvsmc_vs_best={runs['dvsmc'][0] / best if ok else math.nan:.3g}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Frequency-domain cascade tuning (eha_design.tuning) against independent truths.

Truths used: textbook PI designs derived by hand (lambda tuning of a first-order plant, the
symmetric optimum of K/(s(Ts+1))); margins measured by control.stability_margins on loops the
test assembles itself (control.interconnect from the linearised plant, hand-written discrete
controllers); the nonlinear 5-state plant integrated with scipy (inner loops) and the
closed-loop simulator (position loop) for small steps.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import control
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from eha_design import laws
from eha_design.cli import main as cli_main
from eha_design.design import PIDGains, load_design
from eha_design.errors import DesignError
from eha_design.params import load_model
from eha_design.plant import equilibrium, linearize, rhs_numeric
from eha_design.tuning import (
    PADE_ORDER,
    CascadeTargets,
    InfeasibleTarget,
    LoopTarget,
    closed_speed_loop,
    current_loop_plant,
    default_design,
    default_outer_gains,
    design_from_tuning,
    loop_margins,
    position_loop_plant,
    speed_loop_plant,
    tune_cascade,
    tune_pi,
    tune_pid,
)
from eha_design.tuning.defaults import (
    controller_time_scale,
    default_controller_model,
    default_targets,
    fastest_model_mode,
    paper_design,
)

# control.stability_margins finds crossings by its own root finding / interpolation; on the
# loops here it agrees with the tuning equations to ~1e-8 relative (measured). The
# tolerances below leave margin for its "frd" interpolation on other parameter sets.
WC_RTOL = 1e-4
PM_ATOL = 0.01  # deg


@pytest.fixture(scope="module")
def tuned(model):
    return tune_cascade(model)


@pytest.fixture(scope="module")
def compact():
    return load_model("compact_eha")


def _interconnect_cascade(model, current: PIDGains, speed: PIDGains):
    """Plant i_ref -> omega and omega_ref -> x built with control.interconnect (not the
    tuner's state-space algebra), from control's own linearisation."""
    lin = linearize(model)
    plant = control.ss(lin.A, lin.B[:, :1], lin.C, lin.D[:, :1], inputs=["U"],
                       outputs=["x", "v", "dp", "omega", "i"], name="plant")
    s = control.tf("s")
    ci = control.tf(current.kp + current.ki / s, inputs="e_i", outputs="U", name="ci")
    cw = control.tf(speed.kp + speed.ki / s, inputs="e_w", outputs="i_ref", name="cw")
    si = control.summing_junction(["i_ref", "-i"], "e_i", name="si")
    sw = control.summing_junction(["w_ref", "-omega"], "e_w", name="sw")
    inner = control.interconnect([plant, ci, si], inputs="i_ref", outputs=["omega", "x"])
    outer = control.interconnect([plant, ci, si, cw, sw], inputs="w_ref", outputs=["omega", "x"])
    return inner, outer


# ---------------------------------------------------------------- textbook plants


def test_first_order_plant_gets_lambda_tuning_gains():
    # G = K/(T s + 1). A PI whose zero cancels the pole (ki/kp = 1/T) leaves L = kp K/(T s), an
    # integrator: |L(j wc)| = 1 at wc = kp K / T and PM = 90 deg exactly. So the target
    # (wc, 90 deg) must give kp = wc T / K and ki = wc / K (lambda / IMC tuning).
    K, T, wc = 4.0, 0.05, 100.0
    gains = tune_pi(control.tf([K], [T, 1.0]), wc, 90.0)
    np.testing.assert_allclose([gains.kp, gains.ki], [wc * T / K, wc / K], rtol=1e-12, atol=0)


def test_integrator_lag_plant_gets_symmetric_optimum_gains():
    # G = K/(s (T s + 1)), symmetric optimum with a = 2 (Kessler): wc = 1/(a T),
    # Ti = a^2 T, kp = 1/(a K T), PM = atan((a^2 - 1)/(2 a)) = atan(3/4) = 36.87 deg.
    # Check of the PM: arg G(j wc) = -90 - atan(1/a), arg PI = -atan(1/(wc Ti)) = -atan(1/a),
    # so PM = 180 - 90 - 2 atan(1/2) = atan(3/4). Hence ki = kp / Ti = 1/(a^3 K T^2).
    K, T, a = 8.0, 0.02, 2.0
    gains = tune_pi(control.tf([K], [T, 1.0, 0.0]), 1 / (a * T), math.degrees(math.atan(0.75)))
    np.testing.assert_allclose([gains.kp, gains.ki], [1 / (a * K * T), 1 / (a**3 * K * T**2)],
                               rtol=1e-12, atol=0)


def test_pid_on_double_integrator_meets_target_by_stability_margins():
    g = control.tf([1.0], [1.0, 0.0, 0.0])
    gains = tune_pid(g, 10.0, 45.0, integral_ratio=5.0, derivative_filter=8.0)
    s = control.tf("s")
    c = gains.kp + gains.ki / s + gains.kd * s / (gains.tf * s + 1)
    _, pm, _, _, wgc, _ = control.stability_margins(c * g)
    np.testing.assert_allclose(wgc, 10.0, rtol=WC_RTOL)
    np.testing.assert_allclose(pm, 45.0, atol=PM_ATOL)
    np.testing.assert_allclose(gains.ki, gains.kp * 10.0 / 5.0, rtol=1e-12)


def test_pade_order_error_is_as_documented():
    # PADE_ORDER's comment claims < 1e-4 deg phase error at w Ts/2 = 0.5 rad.
    num, den = control.pade(0.5, PADE_ORDER)
    err = math.degrees(np.angle(complex(control.tf(num, den)(1j))) + 0.5)
    assert abs(err) < 1e-4


# ---------------------------------------------------------------- the cascade


@pytest.mark.parametrize("name", ["wang2021", "compact_eha"])
def test_cascade_meets_targets_measured_independently(name):
    model = load_model(name)
    t = tune_cascade(model)
    cur, spd, pos = (t.loops[k].gains for k in ("current", "speed", "position"))
    inner, outer = _interconnect_cascade(model, cur, spd)
    s = control.tf("s")
    # current loop: the tuner's plant U -> i against control.linearize's own
    lin = linearize(model)
    g_i = control.ss(lin.A, lin.B[:, :1], lin.C[4:5, :], 0)
    _, pm, _, _, wgc, _ = control.stability_margins((cur.kp + cur.ki / s) * g_i)
    np.testing.assert_allclose([wgc, pm], [t.targets.current.crossover_rad_s,
                                           t.targets.current.phase_margin_deg],
                               rtol=WC_RTOL, atol=PM_ATOL)
    # speed loop: plant assembled by control.interconnect
    _, pm, _, _, wgc, _ = control.stability_margins((spd.kp + spd.ki / s) * inner[0, 0])
    np.testing.assert_allclose([wgc, pm], [t.targets.speed.crossover_rad_s,
                                           t.targets.speed.phase_margin_deg],
                               rtol=WC_RTOL, atol=PM_ATOL)
    # position loop: analog Butterworth on x, ZOH at Ts, the simulator's discrete PI
    # kp + ki Ts/(z - 1), all written out here
    ts, wf = t.targets.position.sample_time, 2 * math.pi * t.targets.feedback_filter_hz
    filt = control.tf([wf**2], [1, math.sqrt(2) * wf, wf**2])
    g_x = control.sample_system(control.ss(filt) * outer[1, 0], ts, method="zoh")
    z = control.tf([1, 0], [1], ts)
    _, pm, _, _, wgc, _ = control.stability_margins((pos.kp + pos.ki * ts / (z - 1)) * g_x,
                                                    method="frd")
    np.testing.assert_allclose([wgc, pm], [t.targets.position.crossover_rad_s,
                                           t.targets.position.phase_margin_deg],
                               rtol=WC_RTOL, atol=PM_ATOL)
    # and the tuner's own report (from its margins computation) agrees with the targets
    for loop in t.loops.values():
        np.testing.assert_allclose(loop.crossover_rad_s, loop.target.crossover_rad_s,
                                   rtol=WC_RTOL)
        np.testing.assert_allclose(loop.phase_margin_deg, loop.target.phase_margin_deg,
                                   atol=PM_ATOL)


def test_loop_plants_agree_with_interconnect(model, tuned):
    cur, spd = tuned.loops["current"].gains, tuned.loops["speed"].gains
    inner, outer = _interconnect_cascade(model, cur, spd)
    w = np.geomspace(1.0, 1e4, 50)
    # two realisations of the same linear system: agreement to rounding (1e-9 relative)
    np.testing.assert_allclose(speed_loop_plant(model, cur)(1j * w), inner[0, 0](1j * w),
                               rtol=1e-9)
    np.testing.assert_allclose(closed_speed_loop(model, cur, spd)[0, 0](1j * w),
                               outer[1, 0](1j * w), rtol=1e-9)
    # the current-loop plant tends to 1/(L s) far above the mechanical modes (1 % at 1e5 rad/s:
    # the remaining back-EMF and resistance terms are R/(L w) = 0.15 % and smaller)
    g = current_loop_plant(model)
    np.testing.assert_allclose(abs(complex(g(1e5j))) * model.motor.inductance * 1e5, 1.0,
                               rtol=1e-2)


def test_position_plant_ts_and_filter_errors(model, tuned):
    gains = (tuned.loops["current"].gains, tuned.loops["speed"].gains)
    with pytest.raises(DesignError, match="Ts must be > 0"):
        position_loop_plant(model, gains, Ts=0.0)
    assert position_loop_plant(model, gains, Ts=0.002).dt == 0.002


def test_separation_and_stability_reported(tuned):
    # ratios follow from the measured crossovers; each must exceed the required 5
    assert tuned.separation["current/speed"] == pytest.approx(
        tuned.loops["current"].crossover_rad_s / tuned.loops["speed"].crossover_rad_s)
    assert min(tuned.separation.values()) >= tuned.targets.min_separation
    for loop in tuned.loops.values():
        cl = loop.closed_loop
        poles = cl.poles()
        assert (np.all(np.abs(poles) < 1) if cl.isdtime(strict=True)
                else np.all(poles.real < 0)), loop.name


def test_separation_violation_raises_and_adapts(model):
    targets = CascadeTargets(speed=LoopTarget(1000.0, 60.0))
    with pytest.raises(DesignError, match=r"separation.*speed loop target crossover 1000.*"
                                          r"best achievable speed crossover.*500 rad/s"):
        tune_cascade(model, targets)
    t = tune_cascade(model, targets, adapt=True)
    np.testing.assert_allclose(t.loops["speed"].crossover_rad_s, 2500.0 / 5.0, rtol=WC_RTOL)


def test_sampled_inner_loop_matches_exact_discretisation(model):
    # The tuner models a 10 kHz current controller as the continuous PI plus a Ts/2 Padé
    # delay. Exact check: ZOH-discretised plant with a forward-Euler PI kp + ki Ts/(z - 1).
    # The approximation's error is the integral term's extra half-sample lag and the O((w Ts)^2)
    # aliasing of the ZOH: at wc Ts = 0.25 that is < 2 deg of PM and < 5 % of crossover
    # (measured 58.1 deg at 2405 rad/s).
    ts = 1e-4
    g = current_loop_plant(model)
    gains = tune_pi(g, 2500.0, 60.0, loop="current", sample_time=ts)
    assert gains.sample_time == ts
    m = loop_margins(g, gains)  # with the Padé delay: the target exactly
    np.testing.assert_allclose([m["crossover_rad_s"], m["phase_margin_deg"]], [2500.0, 60.0],
                               rtol=WC_RTOL, atol=PM_ATOL)
    z = control.tf([1, 0], [1], ts)
    exact = (gains.kp + gains.ki * ts / (z - 1)) * control.sample_system(g, ts, "zoh")
    _, pm, _, _, wgc, _ = control.stability_margins(exact, method="frd")
    np.testing.assert_allclose(wgc, 2500.0, rtol=0.05)
    np.testing.assert_allclose(pm, 60.0, atol=2.0)
    # and without the delay the margin would be overstated by wc Ts/2 = 7.2 deg
    gains0 = tune_pi(g, 2500.0, 60.0)
    _, pm0, _, _, _, _ = control.stability_margins(
        (gains0.kp + gains0.ki * ts / (z - 1)) * control.sample_system(g, ts, "zoh"),
        method="frd")
    assert pm0 < 60.0 - 5.0


# ---------------------------------------------------------------- infeasible targets


def test_position_crossover_beyond_reach_names_loop_target_and_best(model, tuned):
    targets = CascadeTargets(position=LoopTarget(60.0, 65.0, sample_time=0.005))
    with pytest.raises(InfeasibleTarget, match=r"position loop: target crossover 60 rad/s "
                                               r"with phase margin 65 deg.*best achievable") as e:
        tune_cascade(model, targets)
    best = e.value.best_crossover_rad_s
    assert 20.0 < best < 60.0
    # the reported best is the edge: just below it the target is met, just above it is not
    g = tuned.loops["position"].plant
    ok = tune_pi(g, 0.99 * best, 65.0)
    m = loop_margins(g, ok)
    np.testing.assert_allclose([m["crossover_rad_s"], m["phase_margin_deg"]],
                               [0.99 * best, 65.0], rtol=WC_RTOL, atol=PM_ATOL)
    with pytest.raises(InfeasibleTarget):
        tune_pi(g, 1.01 * best, 65.0)


def test_crossover_beyond_nyquist_raises(tuned):
    with pytest.raises(InfeasibleTarget, match=r"position loop: target crossover 700 rad/s.*"
                                               r"Nyquist.*628\.3\d* rad/s.*best achievable"):
        tune_pi(tuned.loops["position"].plant, 700.0, 60.0, loop="position")


def test_phase_margin_unreachable_reports_reachable_interval(model):
    # the current plant has ~-90 deg at 2500 rad/s: a PI supplies 0..-90 deg, so PM 170 deg
    # (needs phase lead) is unreachable and the reachable interval tops out near 90 deg
    with pytest.raises(InfeasibleTarget, match=r"current loop: .*phase margin 170 deg.*PI") as e:
        tune_pi(current_loop_plant(model), 2500.0, 170.0, loop="current")
    lo, hi = e.value.phase_margin_range
    assert 0 <= lo < hi < 100
    # at the top end the PI is (almost) a pure proportional gain
    top = tune_pi(current_loop_plant(model), 2500.0, hi - 1e-3)
    assert top.ki / top.kp < 2500.0 * 1e-3


def test_current_loop_limited_by_bus_voltage(model):
    # kp must keep a step from the holding 5.47 A to the 30 A limit inside the 270 V bus:
    # kp <= (270 - 65.9)/(30 - 5.47) = 8.3 V/A, i.e. about wc = 8.3/L * cos(phi) ~ 5000 rad/s
    targets = CascadeTargets(current=LoopTarget(20000.0, 60.0))
    with pytest.raises(DesignError, match=r"current loop: target crossover 20000 rad/s needs "
                                          r"kp .* bus; best achievable: about"):
        tune_cascade(model, targets)


@pytest.mark.parametrize("kwargs, match", [
    ({"crossover_rad_s": -1.0}, "crossover_rad_s must be a finite number > 0"),
    ({"crossover_rad_s": 10.0, "phase_margin_deg": 200.0}, "phase_margin_deg must be < 180"),
    ({"crossover_rad_s": 10.0, "structure": "pd"},
     r"structure must be one of \('pi', 'pid', 'pi2dof'\)"),
    ({"crossover_rad_s": 10.0, "sample_time": -1.0}, "sample_time must be >= 0"),
])
def test_bad_loop_target(kwargs, match):
    with pytest.raises(DesignError, match=match):
        LoopTarget(**kwargs)


def test_bad_cascade_targets_and_tuner_input():
    with pytest.raises(DesignError, match="feedback_filter_hz must be below the Nyquist"):
        CascadeTargets(feedback_filter_hz=150.0)
    with pytest.raises(DesignError, match="position loop must be sampled"):
        CascadeTargets(position=LoopTarget(20.0))
    with pytest.raises(DesignError, match="min_separation must be >= 1"):
        CascadeTargets(min_separation=0.5)
    with pytest.raises(DesignError, match="speed loop: crossover wc must be > 0"):
        tune_pi(control.tf([1], [1, 0]), 0.0, 60.0, loop="speed")
    with pytest.raises(DesignError, match="phase margin must lie in"):
        tune_pi(control.tf([1], [1, 0]), 1.0, 0.0)


def test_holding_current_beyond_limit_raises(model):
    weak = model.with_values({"motor.current_limit": 5.0})  # holding needs 5.47 A
    with pytest.raises(DesignError, match=r"holding the load needs 5.47 A, beyond "
                                          r"motor.current_limit 5 A"):
        tune_cascade(weak)


# ---------------------------------------------------------------- linear vs nonlinear


def test_closed_speed_loop_matches_nonlinear_small_step(model, tuned):
    # Current and speed PI loops closed around the nonlinear 5-state rhs (scipy Radau,
    # rtol 1e-9), 2 rad/s speed-reference step from the holding point. The EHA model is
    # linear in its states, so the only differences are integration error: 1e-6 of the step.
    cur, spd = tuned.loops["current"].gains, tuned.loops["speed"].gains
    op = equilibrium(model)
    dw = 2.0
    w_ref = op.x[3] + dw

    def rhs(t, z):
        x, iw, ii = z[:5], z[5], z[6]
        e_w = w_ref - x[3]
        i_ref = spd.kp * e_w + iw
        e_i = i_ref - x[4]
        U = cur.kp * e_i + ii
        return np.concatenate([rhs_numeric(t, x, U, model), [spd.ki * e_w, cur.ki * e_i]])

    t = np.linspace(0.0, 0.04, 81)
    z0 = np.concatenate([op.x, [op.x[4], op.U]])  # integrators hold the equilibrium
    sol = solve_ivp(rhs, (0, t[-1]), z0, t_eval=t, method="Radau", rtol=1e-9, atol=1e-12)
    assert sol.success
    lin = control.step_response(closed_speed_loop(model, cur, spd)[3, 0], T=t)
    np.testing.assert_allclose(sol.y[3] - op.x[3], dw * np.ravel(lin.outputs), rtol=0,
                               atol=1e-6 * dw)
    # the response is a real one: it rises to the step within 4 % by 40 ms
    assert abs(sol.y[3, -1] - w_ref) < 0.04 * dw


@pytest.mark.parametrize("target", [None, LoopTarget(40.0, 60.0, structure="pid",
                                                    sample_time=0.005)],
                         ids=["default-PI", "PID-40rad/s"])
def test_closed_position_loop_matches_simulator_small_step(model, target):
    # The simulator (eha_design.simulate, nonlinear plant, RK4 substeps, saturations,
    # anti-windup, derivative on the measurement) for a 0.5 mm PID step from the holding point
    # must follow the linear discrete closed position loop (python-control step response) at
    # every sample: no limit is reached, so the difference is the RK4 error (measured 1e-7
    # and 2e-7 of the step).
    from eha_design.simulate import simulate

    targets = None if target is None else CascadeTargets(position=target)
    t = tune_cascade(model, targets)
    step = 5e-4
    res = simulate(model, "pid", step, 0.5, design_from_tuning(model, t), backend="casadi")
    lp = t.loops["position"]
    assert lp.closed_loop.dt == pytest.approx(np.diff(res.time)[0])
    lin = control.step_response(lp.closed_loop, T=res.time)
    np.testing.assert_allclose(np.asarray(res.outputs["x_meas"]), step * np.ravel(lin.outputs),
                               rtol=0, atol=1e-5 * step)


def test_continuous_pid_closed_loop_has_derivative_on_measurement():
    # y/r = (kp + ki/s) G / (1 + C G) when the derivative acts on y only; compare the
    # tuner's realisation with that transfer function written out here
    g = control.tf([1.0], [1.0, 0.0, 0.0])
    gains = tune_pid(g, 10.0, 45.0)
    m = loop_margins(g, gains)
    s = control.tf("s")
    c_pi = gains.kp + gains.ki / s
    c = c_pi + gains.kd * s / (gains.tf * s + 1)
    expected = c_pi * g / (1 + c * g)
    w = np.geomspace(0.1, 1e3, 40)
    np.testing.assert_allclose(m["closed_loop"](1j * w), expected(1j * w), rtol=1e-9)


# ---------------------------------------------------------------- default design


def test_default_design_on_second_model_and_cache(compact):
    d = default_design(compact)
    assert d is default_design(compact.with_values({}))  # cached by values
    t = tune_cascade(compact, default_targets(compact), adapt=True)
    assert d.current_loop == t.loops["current"].gains
    assert d.position_loop.sample_time == d.sample_time == 0.005
    assert d.source.startswith("tuning.default_design v3 (cascade law)")


def test_default_design_of_the_as_printed_model_is_relaxed_and_says_so(model_as_printed):
    # Ks = 8e8 N/m makes omega -> x nearly static: PM 70 deg is below what a PI reaches at
    # 20 rad/s, so the default design relaxes it and records that in its source
    d = design_from_tuning(model_as_printed, tune_cascade(model_as_printed, adapt=True))
    assert "(relaxed)" in d.source
    with pytest.raises(InfeasibleTarget, match="position loop"):
        tune_cascade(model_as_printed)


def test_outer_defaults_follow_the_documented_rules(model):
    d = paper_design(model)  # the paper laws' rules (the cascade law's: test_cascade_law.py)
    g = default_outer_gains(300.0, 0.005, 40.0, model.cylinder.stroke)
    assert g["omega0"] * 0.005 == pytest.approx(0.4)
    assert d.observer.omega0 == g["omega0"] and d.dvsmc.omega_n == g["omega0"] / 4
    # boundary-layer pole eps/phi = 3 omega_n
    assert d.dvsmc.epsilon / d.dvsmc.phi == pytest.approx(3 * d.dvsmc.omega_n)
    # xi(e) = gamma(e) / (2 omega_n), gamma from the symbolic surface of eha_design.laws
    # (Eq. 19); the rule delta = 1 / (0.1 stroke)^2 with xi_min = 0, xi_max = 1 puts xi at
    # 1/2 at e = 10 mm, 1/(1 + 0.25) at the start of a 5 mm step, 1/26 at a 50 mm step
    dv = d.dvsmc
    xi = sp.lambdify(laws.E0, laws.gamma(laws.E0).subs({
        laws.omega_n: dv.omega_n, laws.xi_min: dv.xi_min, laws.xi_max: dv.xi_max,
        laws.delta: dv.delta}) / (2 * dv.omega_n), "math")
    assert xi(0.0) == pytest.approx(1.0, rel=1e-12)
    assert xi(0.1 * model.cylinder.stroke) == pytest.approx(0.5, rel=1e-12)
    assert xi(0.005) == pytest.approx(1 / 1.25, rel=1e-12)
    assert xi(0.05) == pytest.approx(1 / 26, rel=1e-12)
    assert d.smc.xi == 0.707 and d.smc.omega_n == dv.omega_n


def _hydraulic_mode(m):
    """sqrt(-A2) by hand for Ks = 0 [rad/s]: the oil column k = 4 beta_e / V0
    (docs/equations.md §1) against the mass, with the viscous-leakage coupling,
    -A2 = k (A^2 + Bc Lc) / M."""
    c = m.cylinder
    return math.sqrt(4 * c.bulk_modulus / c.volume * (c.area**2 + c.viscous_friction * c.leakage)
                     / m.load.mass)


def test_controller_model_rule_caps_the_fastest_mode_at_a_third_of_nyquist(model, compact):
    Ts = 0.005
    limit = math.pi / (3 * Ts)
    # wang2021: 192.4 rad/s < 209.4 rad/s, the controller keeps the plant model
    assert _hydraulic_mode(model) < limit
    assert controller_time_scale(model, Ts) == 1.0
    assert default_controller_model(model, Ts) is model
    wh = _hydraulic_mode(compact)
    k = controller_time_scale(compact, Ts)
    # 1e-9: the hand formula and the symbolic reduced form differ by rounding only
    assert fastest_model_mode(compact) == pytest.approx(wh, rel=1e-9)
    assert k == pytest.approx(limit / wh, rel=1e-9)
    cm = default_controller_model(compact, Ts)
    plant_c, ctrl_c = laws.model_coefficients(compact), laws.model_coefficients(cm)
    # a time scaling by k: g3, A2 times k^2 and A3 times k (A1 = 0 for Ks = 0) ...
    np.testing.assert_allclose(ctrl_c[[0, 2, 3]], plant_c[[0, 2, 3]] * [k**2, k**2, k],
                               rtol=1e-12)
    # ... so the poles of s^3 - A3 s^2 - A2 s - A1 are the plant's times k (rtol: np.roots)
    np.testing.assert_allclose(np.sort_complex(np.roots([1, -ctrl_c[3], -ctrl_c[2], -ctrl_c[1]])),
                               k * np.sort_complex(np.roots([1, -plant_c[3], -plant_c[2],
                                                             -plant_c[1]])), rtol=1e-9,
                               atol=1e-9)
    assert fastest_model_mode(cm) == pytest.approx(limit, rel=1e-9)
    # ... keeping the motor speed that matches a velocity, -A2/g3 = (A^2 + Bc Lc) / (A Dp)
    c = compact.cylinder
    assert -ctrl_c[2] / ctrl_c[0] == pytest.approx(
        (c.area**2 + c.viscous_friction * c.leakage) / (c.area * compact.pump.displacement),
        rel=1e-12)
    # with Ks != 0 (A1 != 0) A1 scales by k^3
    stiff = compact.with_values({"load.stiffness": 1e6})
    ks = controller_time_scale(stiff, Ts)
    assert laws.model_coefficients(default_controller_model(stiff, Ts))[1] == pytest.approx(
        laws.model_coefficients(stiff)[1] * ks**3, rel=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"sample_time": 0.0}, "sample_time must be a finite number > 0 s; received 0.0"),
    ({"sample_time": float("nan")}, "sample_time must be a finite number > 0 s"),
    ({"sample_time": 0.005, "fraction": 0.0}, r"fraction must lie in \(0, 1\]; received 0.0"),
    ({"sample_time": 0.005, "fraction": 1.5}, r"fraction must lie in \(0, 1\]; received 1.5"),
])
def test_controller_model_rule_rejects_bad_input(model, kwargs, match):
    with pytest.raises(DesignError, match=match):
        controller_time_scale(model, **kwargs)
    with pytest.raises(DesignError, match=match):
        default_controller_model(model, **kwargs)


# ---------------------------------------------------------------- command line


def test_cli_json_keys_and_write(tmp_path, capsys, model, tuned):
    out = tmp_path / "design.toml"
    tuned = tune_cascade(model, default_targets(model), adapt=True)  # what the CLI tunes
    assert cli_main(["tune-pid", "wang2021", "--json", "--write", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    for name in ("current", "speed", "position"):
        for key in ("kp", "ki", "kd", "crossover_rad_s", "phase_margin_deg", "gain_margin_db"):
            assert key in data[name], (name, key)
        assert data[name]["kp"] == tuned.loops[name].gains.kp
    assert data["current"]["gain_margin_db"] == "inf"  # no phase crossover: JSON-safe "inf"
    assert load_design(out) == default_design(model)


def test_cli_targets_plot_and_error(tmp_path, capsys):
    assert cli_main(["tune-pid", "wang2021", "--position-wc", "15", "--pm", "62",
                     "--plot", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "position" in text and (tmp_path / "bode.png").stat().st_size > 0
    assert (tmp_path / "steps.png").stat().st_size > 0
    assert cli_main(["tune-pid", "wang2021", "--position-wc", "60"]) == 2
    err = capsys.readouterr().err
    assert "position loop" in err and "best achievable" in err


def _dense_ms(open_loop):
    """Independent truth for a sensitivity peak: 2e5 log-spaced points from 1e-2 to 1e6
    rad/s (0.007 % spacing; the notches here have damping 0.04-0.05, about 8 % wide)."""
    w = np.geomspace(1e-2, 1e6, 200_000)
    return float(np.max(np.abs(1 / (1 + np.asarray(open_loop(1j * w)).ravel()))))


def test_a_notch_of_the_current_loop_plant_raises_its_crossover_instead_of_collapsing_it():
    """A stiff clamp (tests/data/stiff_clamp_eha.toml: 1e7 N/m spring, a motor 977x the
    reflected load inertia). Its current-loop plant i/U has a lightly damped pair of zeros
    below the crossover: where the motor's inertia resonates against the oil and the spring,
    the back-EMF takes the voltage and the current hardly moves. The PI at the default 1155
    rad/s crosses 0 dB there twice more (PM 23 deg, Ms 2.5), and the tuner lowered the
    crossover by 0.7 twelve times: 0.84 rad/s, dragging the speed and position loops to
    0.17 and 0.034 rad/s (no controller reached its steps). Lowering the crossover only
    deepens the notch's dip; raising it lifts the loop gain there. Now the loop is raised
    to Ms <= 2 (1444 rad/s) and the outer loops follow it."""
    model = load_model(Path(__file__).parent / "data" / "stiff_clamp_eha.toml")
    targets = default_targets(model)
    plant = current_loop_plant(model)
    # the notch, from the frequency response (control.zeros gives spurious zeros for this
    # badly scaled plant): |i/U| at about 13 rad/s is below a hundredth of its value at 1 rad/s
    w = np.geomspace(1.0, 0.1 * targets.current.crossover_rad_s, 5000)
    mag = np.abs(np.asarray(plant(1j * w)).ravel())
    k = int(np.argmin(mag))
    assert 5 < w[k] < 30 and mag[k] < 0.01 * mag[0]
    t = tune_cascade(model, targets, adapt=True)
    cur = t.loops["current"]
    assert cur.crossover_rad_s >= targets.current.crossover_rad_s
    assert _dense_ms(cur.open_loop) <= 2.0
    assert t.loops["position"].crossover_rad_s > 1.0  # was 0.034 rad/s


def test_a_drive_loop_that_crosses_0_db_again_is_kept_where_it_is_robust():
    """industrial_press_100kn's speed loop at its 191 rad/s target also crosses 0 dB at 149
    and 165 rad/s (PM 57 and 75 deg, Ms 1.12): it used to be lowered to 134 rad/s for it.
    Kept now; its reported crossover is the designed one. Truth: the dense-grid Ms."""
    model = load_model("industrial_press_100kn")
    t = tune_cascade(model, default_targets(model), adapt=True)
    speed = t.loops["speed"]
    assert speed.crossover_rad_s == pytest.approx(default_targets(model).speed.crossover_rad_s)
    assert _dense_ms(speed.open_loop) <= 1.2
    assert any("also crosses 0 dB" in n for n in speed.notes)

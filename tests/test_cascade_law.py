"""The cascade law: its symbolic derivation, its reaching flow, its model of the cascade and its
Kalman filter, each against an independent truth (hand derivation, an ODE solver, a second
linearisation, python-control's estimator design)."""

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from eha_design.controller import laws
from eha_design.controller.cascade_design import (
    RESIDUAL_MIN_FREQUENCY,
    cascade_data,
    cascade_model,
    kalman_design,
    loop_analysis,
    noise_levels,
)
from eha_design.controller.cascade_law import (
    KALMAN_IDX,
    MOVE_WEIGHT,
    N_ESTIMATED,
    NK,
    U_PREV,
    U,
    cascade_law,
    controller_function,
    data_layout,
    data_size,
    prediction_symbols,
    reaching_flow,
    target_symbols,
)
from eha_design.errors import DesignError
from eha_design.sim import graph
from eha_design.tuning.defaults import default_design


@pytest.fixture(scope="module")
def design(model):
    return default_design(model)


# --------------------------------------------------------------------------- symbolic law


def test_one_sample_law_is_the_hand_solution():
    """Horizon 1, no move penalty: sigma_1(u) = F + H u must equal the target t1, so
    u = (t1 - F) / H with H = ha1 + D hv1 + K hx1 (hand derivation)."""
    law = cascade_law("smc", "sat", horizon=1)
    f, h = prediction_symbols(1)
    (t1,) = target_symbols(1)
    pred = law.sigma_pred[0]
    H = sp.diff(pred, U)
    F = pred.subs(U, 0)
    hand = (t1 - F) / H
    expr = law.u.subs(MOVE_WEIGHT, 0)
    rng = np.random.default_rng(1)
    syms = sorted(expr.free_symbols | hand.free_symbols, key=str)
    for _ in range(5):
        vals = {s: float(rng.uniform(0.5, 2.0)) for s in syms}
        # a relative 1e-12: two rational expressions of O(1) numbers
        assert float(expr.subs(vals)) == pytest.approx(float(hand.subs(vals)), rel=1e-12)


@pytest.mark.parametrize(("kind", "horizon"), [("smc", 3), ("dvsmc", 3), ("dvsmc", 8)])
def test_law_minimises_the_cost(kind, horizon):
    """At random numbers, the derived u makes the cost stationary and is a minimum (the cost
    is rebuilt here from the predicted surfaces and targets and expanded by SymPy, not taken
    from the law's affine form)."""
    law = cascade_law(kind, "sat", horizon=horizon)
    t = target_symbols(horizon)
    fit = sum((p - tj) ** 2 for p, tj in zip(law.sigma_pred, t, strict=True))
    S = sum(sp.diff(p, U) ** 2 for p in law.sigma_pred)
    cost = fit + MOVE_WEIGHT * S * (U - U_PREV) ** 2
    rng = np.random.default_rng(2)
    syms = sorted((cost.free_symbols | law.u.free_symbols) - {U}, key=str)
    for _ in range(3):
        vals = {s: float(rng.uniform(0.2, 1.5)) for s in syms}
        u_star = float(law.u.subs(vals))
        c = sp.lambdify(U, cost.subs(vals))
        # the cost is a quadratic of O(1) coefficients: a step 1e-4 raises it on both sides
        assert c(u_star) < c(u_star + 1e-4) and c(u_star) < c(u_star - 1e-4)
        assert float(sp.diff(cost, U).subs(vals).subs(U, u_star)) == pytest.approx(0, abs=1e-9)


def test_bad_horizon_and_surface():
    with pytest.raises(DesignError, match="horizon must be an integer"):
        cascade_law("smc", "sat", horizon=0)
    with pytest.raises(DesignError, match="surface_kind"):
        cascade_law("pid", "sat")


# --------------------------------------------------------------------------- reaching flow


@settings(max_examples=25, deadline=None)
@given(s0=st.floats(-50.0, 50.0), eps=st.floats(1.0, 500.0), phi=st.floats(0.5, 20.0),
       Ts=st.floats(1e-3, 0.05))
def test_reaching_flow_is_the_ode_solution(s0, eps, phi, Ts):
    """reaching_flow equals the solution of sigma' = -eps sat(sigma/phi) over Ts (LSODA at
    rtol 1e-10), and never crosses zero nor grows."""
    sig = laws.sigma
    expr = reaching_flow("sat", sig).subs({laws.epsilon: eps, laws.phi: phi, laws.TS: Ts})
    val = float(expr.subs(sig, s0))
    sol = solve_ivp(lambda _t, y: [-eps * max(-1.0, min(1.0, y[0] / phi))], (0, Ts), [s0],
                    rtol=1e-10, atol=1e-12, method="LSODA")
    # the ODE has a kink at |sigma| = phi: the solver's error there sets the tolerance
    assert val == pytest.approx(sol.y[0, -1], rel=1e-6, abs=1e-9)
    assert abs(val) <= abs(s0) + 1e-12 and val * s0 >= 0


def test_sign_flow_stops_at_zero():
    sig = laws.sigma
    e = reaching_flow("sign", sig).subs({laws.epsilon: 10.0, laws.TS: 0.1})
    assert float(e.subs(sig, 0.5)) == 0.0
    assert float(e.subs(sig, -3.0)) == pytest.approx(-2.0)


# --------------------------------------------------------------------------- cascade model


def _hand_drive_matrices(model, design):
    """The unsaturated drive in matrix form, derived by hand (an independent route to the
    model :func:`eha_design.model.drive.drive_rhs_function` linearises): with e_w = u - omega,
    i_ref = kps e_w + I_w, I_w' = kis e_w; e_i = i_ref - i, U = kpc e_i + I_i, I_i' = kic e_i;
    the filter y_f'' = wc^2 (x - y_f) - sqrt(2) wc y_f'. The plant's own Jacobians come from
    its CasADi function. Returns ``A9, Bu, BF, BQ, c0``."""
    from eha_design.model.plant import plant_function

    kps, kis = design.speed_loop.kp, design.speed_loop.ki
    kpc, kic = design.current_loop.kp, design.current_loop.ki
    wc = 2 * math.pi * design.feedback_filter_hz
    p = np.array([model.value(k) for k in graph.DYNAMIC_KEYS])
    x, U, F, Q = ca.SX.sym("x", 5), ca.SX.sym("U"), ca.SX.sym("F"), ca.SX.sym("Q")
    dx = plant_function()(x, U, p, F, 0.0, Q)[0]
    jac = ca.Function("plant_jacobians", [x, U, F, Q], [ca.jacobian(dx, x), ca.jacobian(dx, U),
                                           ca.jacobian(dx, F), ca.jacobian(dx, Q), dx])
    Jx, JU, JF, JQ, f0 = (np.asarray(m, dtype=float) for m in jac(np.zeros(5), 0, 0, 0))
    n9, iw, ii = 9, 5, 6
    r_iref = np.zeros(n9 + 1)  # i_ref as a row over [c (9), u]
    r_iref[3], r_iref[iw], r_iref[n9] = -kps, 1.0, kps
    r_U = kpc * r_iref  # U = kpc (i_ref - i) + I_i
    r_U[4] -= kpc
    r_U[ii] += 1.0
    A9 = np.zeros((n9, n9))
    Bu, BF, BQ, c0 = (np.zeros(n9) for _ in range(4))
    A9[:5, :5] = Jx + np.outer(JU.ravel(), r_U[:5])
    A9[:5, 5:] = np.outer(JU.ravel(), r_U[5:n9])
    Bu[:5] = JU.ravel() * r_U[n9]
    BF[:5], BQ[:5], c0[:5] = JF.ravel(), JQ.ravel(), f0.ravel()
    A9[iw, 3], Bu[iw] = -kis, kis
    A9[ii] = kic * r_iref[:n9]
    A9[ii, 4] -= kic
    Bu[ii] = kic * r_iref[n9]
    A9[7, 8] = 1.0
    A9[8, 0], A9[8, 7], A9[8, 8] = wc**2, -wc**2, -math.sqrt(2.0) * wc
    return A9, Bu, BF, BQ, c0


def test_cascade_model_matches_the_hand_derivation(model, design):
    """The CasADi Jacobians the cascade model is built from equal the drive closed around the
    plant by hand (the unsaturated cascade is linear: agreement to rounding, 1e-12 of each
    block's largest entry)."""
    cm = cascade_model(model, design)
    A9, Bu, BF, BQ, c0 = _hand_drive_matrices(model, design)
    for got, want in ((cm.A[:9, :9], A9), (cm.B[:9], Bu), (cm.A[:9, KALMAN_IDX["force"]], BF),
                      (cm.A[:9, KALMAN_IDX["flow"]], BQ),
                      (cm.A[:9, KALMAN_IDX["command_offset"]], Bu), (cm.c0[:9], c0)):
        np.testing.assert_allclose(got, want, rtol=1e-12,
                                   atol=1e-12 * max(np.abs(want).max(), 1e-300))


def test_cascade_model_is_the_graph_rhs(model, design):
    """The continuous model A X + B u + c0 equals the simulation graph's own right-hand side
    (``_Parts.rhs`` of the step the simulator integrates, limits far away) at random states; the
    command-offset state d is what the drive receives on top of u, so the graph is fed u + d."""
    cm = cascade_model(model, design)
    s = graph.Structure("smc", filtered=True)
    parts = graph._Parts(s)
    c_sym = ca.SX.sym("c", graph.N_CONT)
    u_sym, f_sym, q_sym = ca.SX.sym("u"), ca.SX.sym("F"), ca.SX.sym("Q")
    names = s.gain_names()
    g = np.zeros(len(names))
    for k, v in (("speed_kp", design.speed_loop.kp), ("speed_ki", design.speed_loop.ki),
                 ("current_kp", design.current_loop.kp),
                 ("current_ki", design.current_loop.ki)):
        g[names.index(k)] = v
    aux = [0.0] * len(graph.AUX_NAMES)
    for k in ("speed_limit", "current_limit", "bus_voltage", "speed_rate_limit"):
        aux[graph.AUX[k]] = 1e300
    aux[graph.AUX["filter_omega_c"]] = 2 * math.pi * design.feedback_filter_hz
    aux = ca.vertcat(*aux[:graph.AUX["Q_un"]], q_sym, *aux[graph.AUX["Q_un"] + 1:])
    held = ca.vertcat(u_sym, 0, 0, f_sym, 0)
    p = np.array([model.value(k) for k in graph.DYNAMIC_KEYS])
    dc, _ = parts.rhs(c_sym, held, p, g, ca.DM.zeros(4), aux, with_eso=False)
    f = ca.Function("rhs", [c_sym, u_sym, f_sym, q_sym], [dc])
    rng = np.random.default_rng(3)
    scale = np.array([0.05, 0.1, 1e6, 100, 5, 5, 50, 0.05, 0.1])
    for _ in range(5):
        c = np.zeros(graph.N_CONT)
        c[:9] = rng.normal(size=9) * scale
        u, F, Q = rng.normal() * 100, 5000 * rng.uniform(), 1e-6 * rng.normal()
        d = rng.normal() * 30
        dcv = np.asarray(f(c, u + d, F, Q), dtype=float).ravel()
        X = np.zeros(NK)
        X[:9] = c[:9]
        X[KALMAN_IDX["force"]], X[KALMAN_IDX["flow"]] = F, Q
        X[KALMAN_IDX["command_offset"]] = d
        lin = (cm.A @ X + cm.B * u + cm.c0)[:9]
        np.testing.assert_allclose(lin, dcv, rtol=1e-9, atol=1e-9 * np.abs(dcv).max())


def test_zoh_matches_integration(model, design):
    """Phi, Gamma equal an accurate integration of the continuous model over one sample."""
    cm = cascade_model(model, design)
    rng = np.random.default_rng(4)
    X0 = rng.normal(size=NK) * np.array([0.05, 0.1, 1e6, 100, 5, 5, 50, 0.05, 0.1, 5e3, 1e-6,
                                         30, 0])
    u = 250.0
    sol = solve_ivp(lambda _t, x: cm.A @ x + cm.B * u + cm.c0, (0, cm.Ts), X0, rtol=1e-11,
                    atol=1e-14, method="Radau")
    # the flow on the estimated states (the previous command is set by the sample map: it
    # becomes u, which the flow does not move)
    ne = N_ESTIMATED
    np.testing.assert_allclose((cm.Phi @ X0 + cm.Gamma * u + cm.gamma0)[:ne], sol.y[:ne, -1],
                               rtol=1e-7, atol=1e-9 * np.abs(sol.y[:, -1]).max())
    assert (cm.Phi @ X0 + cm.Gamma * u)[KALMAN_IDX["previous_command"]] == u


def test_kalman_gain_against_python_control(model, design):
    """The Riccati solution behind M equals python-control's dlqe, and the filtered error
    dynamics (I - M C) Phi are stable."""
    control = pytest.importorskip("control")
    cm = cascade_model(model, design)
    kb = design.cascade
    kal = kalman_design(model, cm, kb.disturbance_rate,
                        (kb.position_noise, kb.speed_noise, kb.current_noise))
    # on the estimated states (the previous command is known: its gain row is 0)
    ne = N_ESTIMATED
    Phi, C = cm.Phi[:ne, :ne], cm.C[:, :ne]
    _, P, _ = control.dlqe(Phi, np.eye(ne), C, kal.Q, kal.R)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + kal.R)
    np.testing.assert_allclose(kal.M[:ne], M, rtol=1e-6, atol=1e-9 * np.abs(M).max())
    assert not kal.M[ne:].any()
    assert np.max(np.abs(kal.error_poles)) < 1


def test_noise_levels_follow_the_model(model):
    pos, speed, cur = noise_levels(model, None)
    assert pos == pytest.approx(model.cylinder.stroke / 2**16 / math.sqrt(12))
    assert cur == pytest.approx(0.05 * model.motor.current_limit)  # 5 % of the limit
    assert speed == pytest.approx(model.motor.bus_voltage / model.motor.back_emf_constant
                                  / 2**12 / math.sqrt(12))


# --------------------------------------------------------------------------- the controller step


def test_limits_inside_the_law(model, design):
    """Whatever the estimate, the command respects the speed limit, and when the current
    interval of the first sample is feasible the *mean* current reference it implies over that
    sample (trapezoid of both ends, each from the cascade model's own one-sample ZOH, not from
    the law's prediction rows) is within the limit; the start alone may exceed it (the drive
    clips it for a moment), and does in some of these draws."""
    cm = cascade_model(model, design)
    assert design.cascade.residual_damping == 0  # X[k+1] = Phi X + gamma0 + Gamma u exactly
    F, G = cm.augmented()
    data = cascade_data(model, design, "dvsmc")
    kb = design.cascade
    g = design.dvsmc
    f = controller_function("dvsmc", "sat", kb.horizon, design.sample_time, True)
    kps = design.speed_loop.kp
    w_lim, i_lim = 800.0, 10.0
    rng = np.random.default_rng(5)
    w, iw, dk = KALMAN_IDX["omega"], KALMAN_IDX["speed_integral"], KALMAN_IDX["command_offset"]
    checked = start_above = 0
    for _ in range(200):
        xp = rng.normal(size=NK) * np.array([0.02, 0.1, 2e6, 200, 5, 5, 50, 0.02, 0.1, 3e3,
                                              1e-7, 30, 200])
        ref = [rng.uniform(0, 0.1), 0, 0, 0]
        u, _, xh = f(ref, np.asarray(cm.C @ xp), xp, rng.normal() * 200, data,
                     [g.omega_n, g.xi_min, g.xi_max, g.delta, g.epsilon, g.phi, g.k_exp],
                     kb.move_weight, [w_lim, i_lim], kps, 1e300, design.current_loop.kp)
        u, xh = float(u), np.asarray(xh).ravel()
        assert abs(u) <= w_lim * (1 + 1e-12)

        def mean_i_ref(u, xh=xh):  # the drive receives u + d, held over the sample
            x1 = (F @ np.append(xh, 1.0) + G * u)[:NK]
            ends = [kps * (u + x[dk] - x[w]) + x[iw] for x in (xh, x1)]
            return 0.5 * (ends[0] + ends[1]), ends[0]

        (a, start), b = mean_i_ref(0.0), mean_i_ref(1.0)[0] - mean_i_ref(0.0)[0]
        lo, hi = sorted(((-i_lim - a) / b, (i_lim - a) / b))
        if lo <= w_lim and hi >= -w_lim:  # the first sample's interval meets the speed limit
            mean, start = mean_i_ref(u)
            assert abs(mean) <= i_lim * (1 + 1e-9), (mean, start)
            checked += 1
            start_above += abs(start) > i_lim * (1 + 1e-6)
    assert checked >= 20 and start_above >= 1, (checked, start_above)


def test_the_current_bound_costs_no_load_rejection_the_linear_loop_predicts(model, design):
    """wang2021 with twice its leakage, holding mid-stroke, +3 kN: the one shipped case where
    the current bound is active on a load step. Bounding the first sample's *peak* current
    reference (its start) capped each speed step and held the motor at about half its current
    while it caught up: 3.18 mm against 2.88 mm on the linear loop (10 % more). With the bound
    on the sample's mean the nonlinear run is within 3 % of the linear prediction (measured
    1.6 %: the drive still clips the start of a sample for a moment; on the nominal plant,
    where no bound is active, the two agree to 0.01 %)."""
    from eha_design.sim.references import Step
    from eha_design.sim.run import simulate

    plant = model.with_values({"cylinder.leakage": 2 * model.value("cylinder.leakage")},
                              name="wang2021 leakage x2")
    x0, dF, Ts = 0.5 * model.cylinder.stroke, 0.6 * model.load.force, design.sample_time
    r = simulate(plant, "dvsmc", x0, 1.5, design, x0=x0, controller_model=model,
                 load=Step(plant.load.force + dF, 0.5, plant.load.force))
    nonlinear = float(np.abs(r.x - x0)[int(round(0.5 / Ts)):].max())
    linear = dF * loop_analysis(plant, model, design).load_deviation
    assert r.i.max() < model.motor.current_limit  # the current itself never reaches it
    assert linear <= nonlinear <= 1.03 * linear, (nonlinear, linear)


def test_data_layout_is_contiguous():
    lay = data_layout(3)
    ends = sorted((off, off + r * c) for off, (r, c) in lay.values())
    assert ends[0][0] == 0 and all(a[1] == b[0] for a, b in zip(ends, ends[1:], strict=False))
    assert ends[-1][1] == data_size(3)


def test_controller_function_is_casadi(model, design):
    f = controller_function("smc", "sat", 3, design.sample_time, True)
    assert isinstance(f, ca.Function)
    assert f.name_in() == ["ref", "y", "x_prev", "u_prev", "data", "gains", "move_weight",
                           "limits", "kp_speed", "voltage_limit", "kp_current"]


def test_check_reports_and_judges_the_kalman_error_poles(model, design):
    """The default design's Kalman filter passes; a filter whose disturbance estimate is ten
    times slower than the surface fails the "slowest error mode" row, naming the rates."""
    from dataclasses import replace

    from eha_design.verify.checks import check_all

    def kalman_rows(d):
        rows, _ = check_all(model, d, closed_loop=False)
        return {r.name: r for r in rows if r.name.startswith("Kalman filter")}

    good = kalman_rows(design)
    assert good and all(r.passed for r in good.values())
    slow = design.replace(cascade=replace(design.cascade,
                                          disturbance_rate=0.1 * design.dvsmc.omega_n))
    bad = kalman_rows(slow)
    row = bad["Kalman filter: slowest error mode >= 1 omega_n"]
    assert not row.passed and row.value < design.dvsmc.omega_n and "decay rates" in row.detail


STIFF_CLAMP = str(Path(__file__).parent / "data" / "stiff_clamp_eha.toml")


@pytest.mark.parametrize("name", ["wang2021", "industrial_press_100kn", STIFF_CLAMP])
def test_design_margins_agree_with_the_check(name):
    """The default design reads Ms and the delay margin off the exact ZOH model of the linear
    cascade (loop_analysis); the check reads them off the whole RK4 graph linearised at
    mid-stroke (an independent linearisation and margin search). They agree to 3 % in Ms and
    5 % in the delay margin (RK4 against the matrix exponential, the equilibrium's pressure
    and the 1500- against 4000-point frequency grids), and the default meets the robustness
    targets it was chosen by on both routes."""
    from eha_design.model.params import load_model
    from eha_design.tuning import defaults
    from eha_design.verify.closed_loop import linearise_loop, loop_margins

    model = load_model(name)
    d = default_design(model)
    la = loop_analysis(model, model, d, "dvsmc")
    mg = loop_margins(linearise_loop(model, d, "dvsmc"))
    assert la.ms == pytest.approx(mg.ms, rel=0.03)
    assert la.delay_margin_samples == pytest.approx(mg.delay_margin_samples, rel=0.05)
    assert la.ms <= defaults.CASCADE_MS_TARGET
    assert la.delay_margin_samples >= defaults.CASCADE_DELAY_MARGIN_TARGET
    assert mg.delay_margin_samples >= 1.0 and mg.ms <= 2.0


def test_build_step_takes_a_structure():
    """A Structure builds the same step as its fields given as keywords (same named inputs and
    outputs, same numbers at a random point)."""
    s = graph.Structure("smc", law="cascade", n_sub=4)
    a = graph.build_step(s, sample_time=0.005)
    b = graph.build_step("smc", law="cascade", n_sub=4, sample_time=0.005)
    assert a.name_in() == b.name_in() and a.name_out() == b.name_out()
    rng = np.random.default_rng(7)
    args = [rng.normal(size=a.size_in(k)) for k in range(a.n_in())]
    for x, y in zip(a(*args), b(*args), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_kalman_design_steps_around_a_failing_riccati_solve(model, design, monkeypatch):
    """An ill-conditioned weight (the Riccati solver raising) at the bisection's first midpoint
    is stepped around: the design completes and reaches the same target rate as without the
    failure (to the bisection's resolution, 1e-3 decades of the weight)."""
    from eha_design.controller import cascade_design as cd

    cm = cascade_model(model, design)
    rate = design.cascade.disturbance_rate
    noise = noise_levels(model, design)
    clean = cd.kalman_design(model, cm, rate, noise)
    real = cd._kalman
    calls = []

    def flaky(cmod, Q, R):
        calls.append(1)
        if len(calls) == 1:  # the first midpoint of the bracket
            raise ValueError("Reordering of (A, B) failed")
        return real(cmod, Q, R)

    monkeypatch.setattr(cd, "_kalman", flaky)
    got = cd.kalman_design(model, cm, rate, noise)
    assert len(calls) > 2
    assert got.slowest_rate >= rate * (1 - 1e-9)
    assert abs(math.log10(got.disturbance_weight / clean.disturbance_weight)) < 0.01


def test_kalman_design_names_the_failure_when_every_retry_fails(model, design, monkeypatch):
    from eha_design.controller import cascade_design as cd

    cm = cascade_model(model, design)

    def broken(cmod, Q, R):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(cd, "_kalman", broken)
    with pytest.raises(DesignError, match="no stabilising Riccati solution"):
        cd.kalman_design(model, cm, design.cascade.disturbance_rate, noise_levels(model, design))


# --------------------------------------------------------------------------- residualised modes


@pytest.fixture(scope="module")
def rig():
    """The lightly damped rig, whose default design residualises its hydraulic mode."""
    from eha_design.model.params import load_model

    m = load_model("lightly_damped_test_rig")
    d = default_design(m)
    assert d.cascade.residual_damping > 0
    return m, d


def _equilibrium(cmod, dist, x):
    """A steady state of the model over one sample, ``X = Phi X + Gamma u + gamma0``, with the
    disturbance states ``dist`` and the position ``x`` given (the position is an integrator:
    any value is an equilibrium): the other drive states and the held command ``u`` that
    balances the flows, solved by least squares; the residual is asserted. Returns ``(X, u)``."""
    # the drive states but x, and the memory of the held command (which equals u)
    free = [k for k in range(9) if k != KALMAN_IDX["x"]] + [KALMAN_IDX["previous_command"]]
    X = np.zeros(NK)
    X[KALMAN_IDX["x"]] = x
    for name, val in dist.items():
        X[KALMAN_IDX[name]] = val
    E = cmod.Phi - np.eye(NK)
    A = np.column_stack([E[:, free], cmod.Gamma])
    scale = np.max(np.abs(A), axis=0)  # columns in very different units (Pa, A, V, rad/s)
    sol = np.zeros(A.shape[1])
    for _ in range(3):  # least squares, then two steps of iterative refinement
        X[free], u = sol[:-1], float(sol[-1])
        res = E @ X + cmod.Gamma * u + cmod.gamma0
        sol = sol - np.linalg.lstsq(A / scale, res, rcond=None)[0] / scale
    X[free], u = sol[:-1], float(sol[-1])
    res = E @ X + cmod.Gamma * u + cmod.gamma0
    terms = np.abs(E) @ np.abs(X) + np.abs(cmod.Gamma * u) + np.abs(cmod.gamma0)
    assert np.all(np.abs(res) <= 1e-12 * np.max(terms)), res
    return X, u


def _predictions(data, horizon):
    layout = data_layout(horizon)

    def block(name):
        off, (r, c) = layout[name]
        return data[off:off + r * c].reshape((r, c), order="F")

    return [(block(f"P{j}"), block(f"H{j}")) for j in range(horizon + 1)]


def test_residualised_prediction_keeps_every_equilibrium(rig):
    """Offset-free still: at a steady state (a load, an unmodelled flow and a command offset,
    with the held command that balances them; solved here from the model's own equation), the
    residualised prediction of every sample equals the steady state, as the full prediction
    does (to 1e-9 of the magnitude of the terms summed: matrix powers of a 13 x 13 model)."""
    model, design = rig
    cmod = cascade_model(model, design)
    from eha_design.controller.cascade_design import _kalman_cached, controller_data

    kal = _kalman_cached(model, cmod, design.cascade)
    N = design.cascade.horizon
    full = _predictions(controller_data(cmod, kal, N), N)
    resid = _predictions(controller_data(cmod, kal, N, design.cascade.residual_damping), N)
    r = model.ratings
    for F, Q, d in ((0.0, 0.0, 0.0), (0.4 * r.force, 1e-6, 2.0),
                    (-0.2 * r.force, -2e-6, -1.0)):
        X, u = _equilibrium(cmod, {"force": F, "flow": Q, "command_offset": d},
                            0.3 * model.cylinder.stroke)
        Xe = np.append(X, 1.0)
        steady = full[0][0] @ Xe
        for (Pf, Hf), (Pr, Hr) in zip(full, resid, strict=True):
            f, r_ = Pf @ Xe + Hf.ravel() * u, Pr @ Xe + Hr.ravel() * u
            # per row, 1e-9 of the terms summed (the floor of their cancellation)
            terms = np.abs(Pr) @ np.abs(Xe) + np.abs(Hr.ravel() * u)
            assert np.all(np.abs(r_ - f) <= 1e-9 * terms)
            # and the full prediction holds the steady state (to the least-squares solve's
            # accuracy, asserted in _equilibrium)
            np.testing.assert_allclose(f, steady, rtol=1e-6, atol=1e-9)


def test_residualised_mode_is_not_predicted(rig):
    """The residualised mode's free oscillation (the state displaced along its eigenvector) is
    absent from the residualised prediction, present in the full one."""
    from eha_design.controller.cascade_design import (
        _kalman_cached,
        controller_data,
        residual_modes,
    )

    model, design = rig
    cmod = cascade_model(model, design)
    modes = residual_modes(cmod, design.cascade.residual_damping)
    assert len(modes) == 2  # one conjugate pair: the hydraulic mode
    z, v, _ = modes[0]
    s = np.log(z) / cmod.Ts
    assert 300 < abs(s) < 370 and -s.real / abs(s) < 0.1  # rad/s; the rig's 329 rad/s mode
    kal = _kalman_cached(model, cmod, design.cascade)
    N = design.cascade.horizon
    full = _predictions(controller_data(cmod, kal, N), N)
    resid = _predictions(controller_data(cmod, kal, N, design.cascade.residual_damping), N)
    dX = np.real(v) / np.max(np.abs(v))  # a real displacement along the mode
    dX[NK] = 0.0
    for j in range(N + 1):  # the estimates now (j = 0) and every predicted sample
        a_full = full[j][0] @ dX
        a_res = resid[j][0] @ dX
        scale = np.max(np.abs(a_full))
        assert scale > 0
        assert np.max(np.abs(a_res)) <= 1e-9 * scale


def test_a_mode_above_the_nyquist_rate_is_judged_by_its_own_damping():
    """The stiff clamp of tests/data: its hydraulic mode (the derived natural frequency 4574
    rad/s, 7.3 times the 628 rad/s Nyquist rate, damping 0.04 in the cascade) shows over one
    sample at an alias, ln(z)/Ts = 490 rad/s with damping 0.38: above the 0.1 of the
    residualisation rule, so it used to be left in the prediction, where its acceleration
    ((4576 / 28.9)^2 times that of the surface's motion per metre) kept |L| near 1 at -175 deg
    from 20 to 500 rad/s on every cell (Ms 5.0 at best, delay margin 0.16 samples). The
    mode's own root of A (independent truth: the derived hydraulic frequency) is what is
    judged now; its samples are the eigenvalues residualised."""
    from eha_design.controller.cascade_design import continuous_root, residual_modes
    from eha_design.model.derived import derived_quantities
    from eha_design.model.params import load_model

    m = load_model(STIFF_CLAMP)
    d = default_design(m)
    cmod = cascade_model(m, d)
    modes = residual_modes(cmod, 0.1)
    assert len(modes) == 2  # one conjugate pair
    wh = derived_quantities(m).hydraulic_natural_frequency_rad_s
    for z, _, _ in modes:
        s = continuous_root(cmod, z)
        assert abs(np.exp(s * cmod.Ts) - z) < 1e-9
        assert abs(s) == pytest.approx(wh, rel=0.01) and -s.real / abs(s) < 0.1
        alias = np.log(z) / cmod.Ts
        assert abs(alias) < math.pi / cmod.Ts < abs(s) and -alias.real / abs(alias) > 0.3
    # the default then takes the residualised law (its grid without it had no robust cell)
    assert d.cascade.residual_damping > 0


SPRING_RIG = str(Path(__file__).parent / "data" / "spring_test_rig_eha.toml")


def _robust_only_by_the_continuous_delay_margin(m, design, below):
    """The cell met every robustness target with the continuous delay margin (``PM /
    omega_c``), but its exact fractional-delay margin is below ``below`` samples (measured:
    spring rig 0.099, continuous 4.71; aerospace 0.468, continuous 2.86): no longer robust."""
    from eha_design.tuning import defaults

    la = loop_analysis(m, m, design, "dvsmc")
    assert la.spectral_radius < 1 and la.ms <= defaults.CASCADE_MS_TARGET
    assert la.delayed_spectral_radius < 1
    assert la.continuous_delay_margin_samples >= defaults.CASCADE_DELAY_MARGIN_TARGET
    assert la.delay_margin_samples < below
    assert not defaults.robustness(la)["robust"]


def _whole_model_cell(design, horizon, move_weight, kd):
    """``design`` with its cascade law on the whole model at the grid cell given."""
    import dataclasses

    return design.replace(cascade=dataclasses.replace(
        design.cascade, residual_damping=0.0, horizon=horizon, move_weight=move_weight,
        disturbance_rate=kd * design.dvsmc.omega_n))


def test_a_mode_above_the_nyquist_rate_is_residualised_first():
    """The spring test rig of tests/data: hydraulic mode 2304 rad/s, 3.7 times the 628 rad/s
    Nyquist rate. Its grid with the whole model has robust cells on the linear loop; the one
    the default took before (N = 3, lambda = 0.6, kd = 1: Ms 1.23, delay margin 4.7 samples,
    no linear overshoot) overshot the 50 % step by 4.3 % in the simulator (truth: the
    nonlinear closed loop, the current limit active; the command ran between the limits at
    the Nyquist rate for 60 ms). The default now residualises a mode above the Nyquist rate
    first: the same step without overshoot (measured 2e-10 %), on target. (That cell was
    robust only by the continuous delay margin: its exact fractional-delay margin is 0.099
    samples.)"""
    from eha_design.model.params import load_model
    from eha_design.sim.run import simulate
    from eha_design.tuning import defaults

    m = load_model(SPRING_RIG)
    d = default_design(m)
    assert d.cascade.residual_damping == defaults.CASCADE_RESIDUAL_DAMPING
    whole = _whole_model_cell(d, 3, 0.6, 1.0)
    _robust_only_by_the_continuous_delay_margin(m, whole, 0.2)
    step = 0.5 * m.cylinder.stroke
    # the bench's criterion (benchmarks/bench_controllers.py): overshoot <= 0.5 %, on target
    # within 0.5 %, settled (last entry into +-1 %) well inside the run
    res = simulate(m, "dvsmc", step, duration=1.0, design=d)
    met = res.metrics()
    assert met.overshoot_m <= 0.005 * step, met.overshoot_m / step
    assert abs(res.x[-1] - step) <= 0.005 * step and met.settling_time_s < 0.5
    # the witness: the whole-model cell, robust by every linear criterion but the exact
    # delay margin, is not (measured 4.3 %; a margin of 4x over the 0.5 % criterion)
    met_whole = simulate(m, "dvsmc", step, duration=1.0, design=whole).metrics()
    assert met_whole.overshoot_m > 0.02 * step, met_whole.overshoot_m / step


def test_a_mode_just_above_the_nyquist_rate_leaves_the_load_step_to_the_oil():
    """aerospace_fcs_20kn at 1 kHz with a 200 Hz filter: its hydraulic mode (3479 rad/s,
    damping 0.064) lies just above the 3142 rad/s Nyquist rate and shows at 0.89 of it. The
    whole-model cell the default took before (N 3, lambda 0.3, kd 2) was stable with one more
    sample by a hair (spectral radius 0.9975; the check's graph 1.0055: its delayed 5 % step
    never settled), and its +50 % load step drove the current to the limit, deviating
    0.396 mm against the PID's 0.0757 mm (a helper's analysis, docs/controllers.md). With the
    mode residualised first (N 3, lambda 0.8, kd 1). Truths, nonlinear runs: the current
    limit is not reached after the step; the DV-SMC's load-step peak is at most the PID's (the
    bench's goal; measured 0.0512 mm); it is the chosen cell's linear prediction within 10 %
    (off its limits the loop is linear up to the model's friction and its linearisation at
    rest; measured within 0.02 %, before 75 % above); and the check's 5 % step with one more
    sample of delay settles and is still."""
    from eha_design.model.params import load_model
    from eha_design.sim.references import Step
    from eha_design.sim.run import simulate
    from eha_design.verify import closed_loop as cl

    model = load_model("aerospace_fcs_20kn")
    design = default_design(model, 0.001, 200.0)
    assert design.cascade.residual_damping > 0
    hold, fl, t1 = 0.5 * model.cylinder.stroke, model.load.force, 0.1
    load = Step(1.5 * fl, t1, fl)
    peak = {}
    for c in ("pid", "dvsmc"):
        res = simulate(model, c, hold, 0.3, design, x0=hold, load=load)
        after = res.time >= t1
        peak[c] = float(np.max(np.abs(res.x[after] - hold)))
        assert not res.flags["current_limited"][after].any(), c
    assert peak["dvsmc"] <= peak["pid"], peak
    la = loop_analysis(model, model, design, "dvsmc")
    assert peak["dvsmc"] == pytest.approx(0.5 * fl * la.load_deviation, rel=0.1)
    delay = (("one more sample of delay", 1.0, 1),)
    run = cl.perturbed_runs(model, design, "dvsmc", fractions=(0.05,), cases=delay)[0]
    assert run.settling_time_s <= run.duration_s and run.still


def test_a_mode_a_decade_above_the_surface_is_residualised_at_a_high_sample_rate():
    """aerospace_fcs_20kn with a 4 kHz controller and a 400 Hz filter: its 3471 rad/s mode is
    then 0.28 of the Nyquist rate, below RESIDUAL_MIN_FREQUENCY (0.3), and with that rule alone
    no cell of the grid was robust (Ms 1.97-3.46, delay margin 0.57-1.08 samples; the default
    took N 8, lambda 1.5: Ms 2.19). A mode more than CASCADE_RESIDUAL_BANDWIDTH_RATIO omega_n
    above the surface is eligible too: the default is robust (measured Ms 1.25, delay margin
    21.6 samples), and (truth: the simulator) its 5 % step settles on target without
    overshoot."""
    from eha_design.model.params import load_model
    from eha_design.sim.run import simulate
    from eha_design.tuning import defaults

    m = load_model("aerospace_fcs_20kn")
    d = default_design(m, 2.5e-4, 400.0)
    kb = d.cascade
    nyquist_fraction = RESIDUAL_MIN_FREQUENCY * math.pi / d.sample_time
    assert kb.residual_damping > 0
    assert kb.residual_frequency == pytest.approx(
        defaults.CASCADE_RESIDUAL_BANDWIDTH_RATIO * d.dvsmc.omega_n, rel=1e-4)
    assert kb.residual_frequency < 3471.0 < nyquist_fraction  # rad/s
    assert defaults.robustness(loop_analysis(m, m, d, "dvsmc"))["robust"]
    step = 0.05 * m.cylinder.stroke
    res = simulate(m, "dvsmc", step, duration=0.5, design=d)
    met = res.metrics()
    assert met.overshoot_m <= 0.005 * step and abs(res.x[-1] - step) <= 0.005 * step
    assert met.settling_time_s < 0.3


def test_aerospace_residualises_its_mode_above_the_nyquist_rate():
    """aerospace_fcs_20kn's hydraulic mode (3471 rad/s, damping 0.064, 5.5 times the Nyquist
    rate) is residualised by the default although its grid with the whole model has robust
    cells (the cell N = 3, lambda = 0.8, kd = 1 it took before: Ms 1.32, delay margin 2.86
    samples). Measured with bench_controllers.py: load step 0.0676 against 0.0863 mm, the 5 %
    step 0.168 against 0.136 s (docs/controllers.md)."""
    from eha_design.controller.cascade_design import residual_modes
    from eha_design.model.params import load_model
    from eha_design.tuning import defaults

    m = load_model("aerospace_fcs_20kn")
    d = default_design(m)
    assert residual_modes(cascade_model(m, d), defaults.CASCADE_RESIDUAL_DAMPING)
    assert d.cascade.residual_damping == defaults.CASCADE_RESIDUAL_DAMPING
    assert defaults.robustness(loop_analysis(m, m, d, "dvsmc"))["robust"]
    whole = _whole_model_cell(d, 3, 0.8, 1.0)
    _robust_only_by_the_continuous_delay_margin(m, whole, 0.6)


def test_check_names_the_residualised_modes(rig, model, design):
    """`check` lists the modes the law leaves to the plant (advisory): the rig's hydraulic
    pair, at the frequency and damping residual_modes gives; no row without residualisation."""
    from eha_design.verify.checks import check_all

    m, d = rig
    rows, _ = check_all(m, d, closed_loop=False)
    (row,) = [r for r in rows if r.name.startswith("cascade law: modes damped below")]
    assert row.value == 1 and row.passed and not row.required
    assert "rad/s, damping 0.0" in row.detail
    rows0, _ = check_all(model, design, closed_loop=False)  # wang2021: nothing residualised
    assert not [r for r in rows0 if r.name.startswith("cascade law: modes damped below")]


@pytest.mark.parametrize("name", ["wang2021", "aerospace_fcs_20kn"])
def test_linear_settling_predicts_a_small_step(name):
    """``LoopAnalysis.step_settling_s`` (the exact ZOH loop's last sample outside the 1 % band)
    against a second route: the simulator's nonlinear closed loop (RK4 plant, the graph's own
    law and filter) on a step of 0.1 % of the stroke from mid-stroke, inside the boundary layer
    and far from every limit, timed by ``sim.metrics.settling_time_last_entry``. The last entry
    lies after the last sample outside and before the next one: within one sample (the two
    integrations differ by far less than a sample's worth of the response)."""
    from eha_design.model.params import load_model
    from eha_design.sim.metrics import settling_time_last_entry
    from eha_design.sim.run import simulate
    from eha_design.tuning.resolve import design_for

    m = load_model(name)
    d = design_for(m)
    la = loop_analysis(m, m, d)
    h, x0 = 1e-3 * m.cylinder.stroke, 0.5 * m.cylinder.stroke
    r = simulate(m, "dvsmc", x0 + h, 1.0, d, x0=x0)
    ts = settling_time_last_entry(r.time, r.x, x0 + h, 0.01, h)
    assert ts - d.sample_time <= la.step_settling_s <= ts


@pytest.fixture(scope="module")
def slow_loop():
    """A high-inertia, current-limited EHA (tests/data/high_inertia_current_limited_eha.toml)
    with the cell its default design took while loop_analysis read Ms on a 400-point linear
    grid (horizon 3, move weight 1.5, disturbance rate omega_n): a closed-loop pair at 0.53
    rad/s, damping 0.16, slower than the surface (omega_n = 3.87 rad/s, the braking bound
    ``e a_brake / v_travel`` its default had before the speed limit of
    ``tuning.defaults.braking_tradeoff``; pinned here)."""
    from dataclasses import replace
    from pathlib import Path

    from eha_design.model.params import load_model
    from eha_design.tuning.resolve import design_for

    m = load_model(Path(__file__).parent / "data" / "high_inertia_current_limited_eha.toml")
    d = design_for(m)
    wn = 3.86538
    phi = wn**2 * 0.25 * m.cylinder.stroke
    return m, d.replace(
        dvsmc=replace(d.dvsmc, omega_n=wn, phi=phi, epsilon=3 * wn * phi),
        smc=replace(d.smc, omega_n=wn, phi=phi, epsilon=3 * wn * phi),
        cascade=replace(d.cascade, horizon=3, move_weight=1.5, residual_damping=0.0,
                        disturbance_rate=wn, speed_limit=0.0))


def test_loop_analysis_ms_is_the_peak_of_a_dense_grid(slow_loop, monkeypatch):
    """Ms of loop_analysis against the peak of ``|S|`` of the same loop matrices on 1e5
    logarithmic points over ``[1e-6, pi]`` (normalised frequency). The peak, 4.91 at 0.54
    rad/s, lay between the first two points of the former linear grid, which read 1.68. The
    dense grid's relative step is 1.5e-4; at a peak of damping 0.16 it reads within
    ``(1.5e-4)^2 / 0.16^2 ~ 1e-6`` of the top: tolerance 1e-5."""
    from eha_design.controller import cascade_design

    m, d = slow_loop
    seen = {}
    real = cascade_design.loop_matrices

    def spy(*args):
        seen["abc"] = real(*args)
        return seen["abc"]

    monkeypatch.setattr(cascade_design, "loop_matrices", spy)
    la = loop_analysis(m, m, d)
    A, B, C = seen["abc"]
    w = np.logspace(-6, math.log10(math.pi), 100_000)
    S = np.concatenate([1.0 + (np.linalg.solve(
        np.exp(1j * c)[:, None, None] * np.eye(A.shape[0]) - A,
        np.broadcast_to(B[:, None], (c.size, B.size, 1)))[..., 0] @ C)
        for c in np.array_split(w, 20)])
    k = int(np.argmax(np.abs(S)))
    assert np.abs(S[k]) > 4.5  # the sharp low-frequency peak this test is about
    assert la.ms == pytest.approx(np.abs(S[k]), rel=1e-5)
    assert la.omega_ms == pytest.approx(w[k] / d.sample_time, rel=1e-3)


def test_loop_analysis_step_record_outlasts_the_slowest_pole(slow_loop):
    """The linear step's overshoot and settling against the simulator's nonlinear closed loop
    (RK4 plant, the graph's law and filter) on a step of 0.1 % of the stroke from mid-stroke,
    run for 80 s: it overshoots 60 % at 6 s and settles at 55 s, after the 10 / omega_n (2.6
    s) and 20 / omega_n (5.2 s) over which loop_analysis read them (0 and 5.18 s, the end
    of its record). Overshoot within 1e-3 of the step (the two integrations agree to 1e-6 on
    this loop: measured), settling within one sample (as in
    test_linear_settling_predicts_a_small_step)."""
    from eha_design.sim.metrics import settling_time_last_entry
    from eha_design.sim.run import simulate

    m, d = slow_loop
    la = loop_analysis(m, m, d)
    h, x0 = 1e-3 * m.cylinder.stroke, 0.5 * m.cylinder.stroke
    r = simulate(m, "dvsmc", x0 + h, 80.0, d, x0=x0)
    overshoot = (float(np.max(r.x)) - x0 - h) / h
    assert overshoot > 0.5
    assert la.step_overshoot == pytest.approx(overshoot, abs=1e-3)
    ts = settling_time_last_entry(r.time, r.x, x0 + h, 0.01, h)
    assert ts - d.sample_time <= la.step_settling_s <= ts


def test_the_bus_never_stops_the_law_from_slowing_down():
    """A heavy press (tests/data/large_slow_press.toml) travelling at the speed its bus
    sustains: the law's predicted voltage at the end of the first sample *rises* when the
    command falls (the current drops faster than the back-EMF), so bounding both sides of every
    voltage row pinned the command at the bus-limited speed whatever the surface asked, and the
    press drove 178 mm past a target it had reached (its 50 % step, 4.75 % overshoot of the
    5 %). Of a voltage row only the side of the motion is kept now. Mid-travel, with the
    voltage saturated: a target just behind the piston makes the law brake (a command at least
    5 % lower: measured 6.6 %, what the first sample's current bound allows; it was equal to
    the last one, 597.41 rad/s), a target far ahead leaves it at the bus-limited speed (the
    unconstrained law asks about 700 rad/s)."""
    from pathlib import Path

    from eha_design.model.params import load_model
    from eha_design.sim import engine
    from eha_design.sim.run import prepare
    from eha_design.tuning.resolve import design_for

    model = load_model(Path(__file__).parent / "data" / "large_slow_press.toml")
    design = design_for(model)
    target = 0.5 * model.cylinder.stroke
    prep = prepare(model, "dvsmc", target, 1.2, design)
    ez = np.asarray(prep.eso_zoh()(prep.gains, prep.cm), dtype=float).ravel()
    X, O = engine.casadi_rollout(prep.step(True), prep.xc0, prep.ref, prep.F_L, prep.noise,
                                 prep.p, prep.gains, prep.cm, prep.aux, ez)
    k = X.shape[0] - 1
    assert O[k, graph.OUT["voltage_saturated"]] == 1  # travelling on the bus
    step1 = graph.build_step(prep.controller, sample_time=prep.sample_time,
                             **{**prep.structure, "n_sub": 1})
    u_prev = float(X[k, graph.IDX["previous_u_star"]])
    x_now = float(X[k, 0])

    def command(x_target):
        out = step1(X[k], [x_target, 0, 0, 0], prep.F_L[k], 0.0, prep.p, prep.gains, prep.cm,
                    prep.aux)[1]
        return float(np.asarray(out).ravel()[graph.OUT["u_star_raw"]])

    assert u_prev > 0.9 * model.motor.bus_voltage / model.motor.back_emf_constant
    assert command(x_now - 0.002 * model.cylinder.stroke) < 0.95 * u_prev
    assert command(model.cylinder.stroke) <= u_prev * (1 + 1e-3)


def test_the_clipped_speed_loop_is_the_linear_loop_fed_the_realised_command():
    """The identity the observer's time update rests on (module docstring of cascade_law):
    with back-calculation anti-windup of tracking time kp / ki, the speed loop whose current
    reference is clipped has the current reference and the integral rate of the *linear* loop
    fed ``u - (v_s - clip(v_s)) / kp``. Checked on drive_signals / integral_rates (the
    equations the simulation integrates) at both limits and inside them."""
    from eha_design.model.drive import drive_signals, integral_rates

    kp, ki, kpc, kic, i_max = 0.8, 40.0, 3.0, 900.0, 20.0
    for u, omega, iw in ((300.0, 10.0, 5.0), (-250.0, 40.0, -3.0), (12.0, 10.0, 1.0)):
        sig = drive_signals(u, omega, 0.0, iw, 0.0, kp, kpc, i_max, 1e9)
        v_s, i_ref = float(sig["v_s"]), float(sig["i_ref"])
        rate = float(integral_rates(sig, ki, kp, kic, kpc)[0])
        u_d = u - (v_s - max(-i_max, min(i_max, v_s))) / kp
        assert kp * (u_d - omega) + iw == pytest.approx(i_ref, rel=1e-12, abs=1e-12)
        assert ki * (u_d - omega) == pytest.approx(rate, rel=1e-12, abs=1e-12)
        assert (u_d == u) == (abs(v_s) <= i_max)


def test_a_plant_input_gain_error_does_not_make_the_current_limit_a_relay():
    """The heavy press's 5 % step under the check's plant-input gain x1.5: the drive clips the
    current the law planned at the limit, the Kalman filter's linear model had the motor take
    more than it can and explained it with its force estimate (from -130 to +216 kN on a press
    that carries 53 kN), and the loop limit-cycled between the current limits (tail
    oscillation 2.5 times the settling band, never settled). Fed the command the clipped loop
    realised while the measured current is at the limit, the run settles (measured 0.55 s of
    the 30 s) and is still. The truth is the check's own nonlinear perturbed run."""
    from pathlib import Path

    from eha_design.model.params import load_model
    from eha_design.tuning.resolve import design_for
    from eha_design.verify.closed_loop import perturbed_runs

    model = load_model(Path(__file__).parent / "data" / "large_slow_press.toml")
    (run,) = perturbed_runs(model, design_for(model), "dvsmc", fractions=(0.05,),
                            cases=(("plant-input gain x1.5", 1.5, 0),))
    assert run.finite and run.within_stroke
    assert run.settling_time_s < run.duration_s and run.still, run.to_dict()

"""A computation delay in the design: the cascade model, its Kalman filter, the loop analysis and
the PID's position plant, each against an independent truth.

With ``Design.computation_delay = tau`` the drive receives the previous command over the first
``tau`` of every sample and the new one over the rest. The truths: a numerical ODE solution of
the continuous cascade with that input (SciPy ``solve_ivp``, not the matrix exponential), the
textbook fact that a Kalman gain does not depend on known inputs, a second construction of the
delayed loop (:func:`eha_design.controller.margins.delayed_break` on the loop without the
delay), and python-control's continuous step response for the PID's position plant.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eha_design.controller import cascade_design as cd
from eha_design.controller.cascade_law import KALMAN_IDX, NK
from eha_design.controller.margins import delayed_break, exact_delay_margin, split_zoh
from eha_design.controller.numeric import N_ESTIMATED
from eha_design.errors import DesignError
from eha_design.params import load_model
from eha_design.tuning.resolve import design_for


@pytest.fixture(scope="module")
def wang():
    m = load_model("wang2021")
    return m, design_for(m)


def test_the_model_splits_the_held_command_as_the_continuous_cascade_integrates_it(wang):
    # truth: the continuous linear cascade X' = A X + B v(t) + c0 integrated by solve_ivp
    # (RK45 at rtol 1e-10) with v = u_prev for tau, then u; tolerance 1e-7 of each column's
    # largest entry (the integrator's error, far above rounding)
    m, d = wang
    Ts = d.sample_time
    tau = 0.3 * Ts
    cm = cd.cascade_model(m, d.replace(computation_delay=tau))
    assert cm.delay == pytest.approx(0.3)
    mem = KALMAN_IDX["previous_command"]
    ne = N_ESTIMATED

    def flow(v_prev, v_new):
        A, B = cm.A[:ne, :ne], cm.B[:ne]

        def rhs(t, x):
            return A @ x + B * (v_prev if t < tau else v_new)
        x = np.zeros(ne)
        for t0, t1 in ((0.0, tau), (tau, Ts)):
            x = solve_ivp(rhs, (t0, t1), x, rtol=1e-10, atol=1e-14, method="RK45").y[:, -1]
        return x

    col_prev, col_new = flow(1.0, 0.0), flow(0.0, 1.0)
    for ours, truth in ((cm.Phi[:ne, mem], col_prev), (cm.Gamma[:ne], col_new)):
        scale = np.max(np.abs(truth))
        assert scale > 0
        assert np.max(np.abs(ours - truth)) <= 1e-7 * scale
    # the memory takes the command sent; nothing else enters it
    assert cm.Gamma[mem] == 1.0 and not cm.Phi[mem].any()
    # without a delay the previous command's column is 0 and the rest is the plain ZOH
    cm0 = cd.cascade_model(m, d)
    assert not cm0.Phi[:, mem].any()
    # (the two parts add up to the whole sample's input column, to rounding of the exponentials)
    whole = cm0.Gamma[:ne]
    assert np.max(np.abs(whole - (cm.Gamma[:ne] + cm.Phi[:ne, mem]))) <= 1e-10 * np.max(
        np.abs(whole))


def test_a_whole_sample_of_delay_moves_the_whole_command_to_the_next_sample(wang):
    m, d = wang
    cm0 = cd.cascade_model(m, d)
    cm1 = cd.cascade_model(m, d.replace(computation_delay=d.sample_time))
    mem = KALMAN_IDX["previous_command"]
    assert not cm1.Gamma[:N_ESTIMATED].any()
    np.testing.assert_array_equal(cm1.Phi[:N_ESTIMATED, mem], cm0.Gamma[:N_ESTIMATED])


def test_the_kalman_gain_does_not_depend_on_the_delay(wang):
    # a Kalman gain depends on Phi, C and the noise, not on known inputs: the delay moves part
    # of the (known) command into the previous command's column, the gain stays, and the
    # filter does not correct the command it knows
    m, d = wang
    k0 = cd._kalman_cached(m, cd.cascade_model(m, d), d.cascade)
    cm = cd.cascade_model(m, d.replace(computation_delay=0.6 * d.sample_time))
    k1 = cd._kalman_cached(m, cm, d.cascade)
    np.testing.assert_array_equal(k1.M, k0.M)
    assert not k1.M[KALMAN_IDX["previous_command"]].any()
    assert k1.M.shape == (NK, 3)


def test_the_delayed_loop_is_the_undelayed_loop_with_the_delay_put_in(wang):
    # two constructions of the same loop: (1) the law's Jacobians closed around the augmented
    # model with the split (loop_matrices on cascade_model with the delay); (2) the same
    # Jacobians around the model without the delay, the delay then inserted at the plant
    # input by margins.delayed_break. Their input sensitivities must agree at every frequency
    # and their spectral radii too (rounding only: 1e-9).
    m, d0 = wang
    d = d0.replace(computation_delay=0.4 * d0.sample_time)
    kb = d.cascade
    cm = cd.cascade_model(m, d)
    cm0 = cd.cascade_model(m, d0)
    data = cd.cascade_data(m, d, "dvsmc")
    block = d.dvsmc
    from eha_design.controller import laws

    gains = [getattr(block, str(s)) for s in laws.GAINS["dvsmc"]]
    J = cd._loop_jacobian("dvsmc", block.reaching, kb.horizon, d.sample_time, cm.filtered)
    Ju, Jx, _ = (np.asarray(v, dtype=float) for v in J(
        np.zeros(3), np.zeros(NK), 0.0, 1e-9 * m.cylinder.stroke, data, gains,
        kb.move_weight, d.speed_loop.kp))
    args = (Ju[0, :3], Ju[0, 3:3 + NK], Ju[0, -1], Jx[:, :3], Jx[:, 3:3 + NK], Jx[:, -1])
    A1, B1, C1 = cd.loop_matrices(cm, cm.C, *args)
    A0, B0, C0 = cd.loop_matrices(cm0, cm0.C, *args)
    ne = N_ESTIMATED
    split = split_zoh(cm0.A[:ne, :ne], cm0.B[:ne], d.sample_time)
    A2, B2, C2 = delayed_break(A0, B0, C0, 0.4, split, np.arange(N_ESTIMATED))

    def S(A, B, C, w):
        z = np.exp(1j * w * d.sample_time)
        return 1 + C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B)

    for w in (1.0, 30.0, 200.0, 600.0):
        assert S(A1, B1, C1, w) == pytest.approx(S(A2, B2, C2, w), rel=1e-9)
    r1 = np.max(np.abs(np.linalg.eigvals(A1)))
    r2 = np.max(np.abs(np.linalg.eigvals(A2)))
    assert r1 == pytest.approx(r2, rel=1e-9)
    # and the margin beyond a base delay is the undelayed loop's first instability minus it
    # (the loop is stable on [0, 0.4]: the scan from the base reaches the same crossing)
    full, _ = exact_delay_margin(A0, B0, C0, split, np.arange(N_ESTIMATED))
    extra, _ = exact_delay_margin(A0, B0, C0, split, np.arange(N_ESTIMATED), base=0.4)
    assert full > 0.4
    assert extra == pytest.approx(full - 0.4, abs=2e-3)  # both bisected to 1e-3


def test_the_design_knows_its_delay_and_measures_the_margin_beyond_it(wang):
    m, d = wang
    la0 = cd.loop_analysis(m, m, d, "dvsmc")
    la = cd.loop_analysis(m, m, d.replace(computation_delay=0.5 * d.sample_time), "dvsmc")
    # the same law with half a sample of delay it now knows: stable, and its margin counts
    # beyond that half sample (the same law unaware of it would have 1.43 - 0.5 at best)
    assert la.spectral_radius < 1
    assert la.delay_margin_samples < la0.delay_margin_samples
    assert la.ms != pytest.approx(la0.ms, rel=1e-6)


def test_the_position_plant_with_a_delay_is_the_continuous_step_delayed(wang):
    # truth: python-control's continuous step response of the closed speed loop and filter,
    # read at k Ts - tau (the command steps at tau); the discrete plant's step at the samples
    from eha_design.model.plant import STATE_NAMES
    from eha_design.tuning.plants import (
        _siso,
        closed_speed_loop,
        feedback_filter,
        position_loop_plant,
    )

    m, d = wang
    Ts, tau = d.sample_time, 0.35 * d.sample_time
    loops = (d.current_loop, d.speed_loop)
    g = position_loop_plant(m, loops, Ts, d.feedback_filter_hz, tau)
    k = np.arange(1, 40)
    _, y = control.step_response(g, np.r_[0, k] * Ts)
    y = np.ravel(y)[1:]
    cont = control.ss(feedback_filter(d.feedback_filter_hz)) * _siso(
        closed_speed_loop(m, *loops)[STATE_NAMES.index("x"), 0])
    # on a grid of Ts/20, where tau = 7 steps
    h = Ts / 20
    _, yc = control.step_response(cont, np.arange(0, 20 * k[-1] + 1) * h)
    yc = np.ravel(yc)[20 * k - 7]
    assert np.max(np.abs(y - yc)) <= 1e-9 * np.max(np.abs(yc))
    # and a whole sample is z^-1 exactly
    g1 = position_loop_plant(m, loops, Ts, d.feedback_filter_hz, Ts)
    g0 = position_loop_plant(m, loops, Ts, d.feedback_filter_hz)
    for w in (3.0, 100.0):
        z = np.exp(1j * w * Ts)
        assert complex(g1(z)) == pytest.approx(complex(g0(z)) / z, rel=1e-9)


@pytest.mark.parametrize("value", [-1e-4, 0.0051, math.nan, "fast"])
def test_a_computation_delay_outside_the_sample_is_refused_by_name(wang, value):
    _, d = wang
    with pytest.raises(DesignError, match="computation_delay"):
        d.replace(computation_delay=value)


def test_the_computation_delay_is_read_and_written_with_the_design(wang):
    from eha_design.controller.design import design_from_dict

    _, d = wang
    assert "computation_delay" not in d.to_dict()  # 0: files as before
    dd = d.replace(computation_delay=0.002)
    assert dd.to_dict()["computation_delay"] == 0.002
    assert design_from_dict(dd.to_dict()).computation_delay == 0.002
    assert design_from_dict({"computation_delay": 0.001}, base=d).computation_delay == 0.001


@pytest.mark.parametrize("fraction", [0.5, 1.0])
def test_the_law_on_its_delayed_model_is_the_simulation_of_the_delayed_graph(wang, fraction):
    """End to end: the cascade step (its CasADi function, the one the C export compiles)
    iterated against the controller's own exact ZOH model *with the delay* (the augmented
    ``Phi, Gamma``) equals simulate() of the same design, whose graph applies the delay on
    its RK4 substeps (0.5 %-of-stroke step: no limit binds, the loop is linear). The model is
    exact for the linear cascade, simulate() integrates the plant by RK4, so the discrepancy
    must shrink about 16x when the substeps double (a delay applied differently by the two
    would not shrink); the bound at 4x the default substeps is that of the undelayed export
    test (tests/test_export_cascade.py)."""
    from eha_design.controller.cascade_law import controller_function
    from eha_design.controller.numeric import gain_vector
    from eha_design.sim import graph
    from eha_design.sim.run import prepare, simulate, substeps_for

    m, d0 = wang
    d = design_for(m, computation_delay=fraction * d0.sample_time)
    assert d.computation_delay == pytest.approx(fraction * d0.sample_time)
    step = 0.005 * m.cylinder.stroke
    duration = 40 * d.sample_time
    pr = prepare(m, "dvsmc", step, duration, d)
    cm = cd.cascade_model(m, d)
    data = cd.cascade_data(m, d, "dvsmc")
    kb = d.cascade
    f = controller_function("dvsmc", d.dvsmc.reaching, kb.horizon, d.sample_time, cm.filtered)
    aux = np.asarray(pr.aux, dtype=float).ravel()
    limits = [aux[graph.AUX["speed_limit"]], aux[graph.AUX["current_limit"]]]
    X = np.asarray(pr.xc0[graph.KF], dtype=float).copy()
    xh, u_prev = X.copy(), float(pr.xc0[graph.IDX["previous_u_star"]])
    xs = []
    for ref in pr.ref:
        u, _, xh = f(ref, cm.C @ X, xh, u_prev, data, gain_vector(d, "dvsmc"), kb.move_weight,
                     limits, d.speed_loop.kp, aux[graph.AUX["bus_voltage"]], d.current_loop.kp)
        u, xh = float(u), np.asarray(xh).ravel()
        xs.append(X[0])
        X = cm.Phi @ X + cm.Gamma * u + cm.gamma0
        u_prev = u
    n0 = substeps_for(m, d)
    err = {}
    for n_sub in (2 * n0, 4 * n0):
        r = simulate(m, "dvsmc", step, duration, d, n_sub=n_sub, backend="casadi")
        assert r.meta["n_sub"] == n_sub
        assert not r.flags["current_limited"].any()
        err[n_sub] = np.abs(np.array(xs) - r.state("x")).max()
    assert xs[-1] > 0.5 * step  # the step is under way
    assert err[4 * n0] < err[2 * n0] / 8  # fourth order (16x), with margin
    assert err[4 * n0] < 5e-6 * step


def test_an_elastic_eha_fails_the_check_without_its_delay_and_passes_with_it_stated():
    """benchmarks/unseen_models/elastic_load_eha.toml: designed for a command acting at the
    sample instant, no cell of its grid tolerates a sample of extra delay (the check fails its
    delay margin, 0.72 samples; tests/test_closed_loop.py). A drive that applies the command a
    whole sample later, stated as such, gets a design on the loop with that sample in it, and
    the check of that loop (margins beyond the stated sample; the nonlinear runs, nominal and
    perturbed, on the delayed graph) passes. DV-SMC only (the SMC shares the cascade law)."""
    from pathlib import Path

    from eha_design.verify import closed_loop as cl

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "unseen_models"
    model = load_model(path / "elastic_load_eha.toml")
    d = design_for(model, computation_delay=design_for(model).sample_time)
    rows, data = cl.closed_loop_checks(model, d, ("dvsmc",))
    failed = [r.name for r in rows if r.required and not r.passed]
    assert not failed, failed
    margin = next(r for r in rows if "delay margin" in r.name)
    assert "computation delay" in margin.detail
    assert data["dvsmc"]["linear"]["delay_margin_samples"] >= 1.0


def test_the_command_line_takes_a_computation_delay_and_refuses_it_with_a_design_file(
        tmp_path, capsys):
    from eha_design.cli import main

    assert main(["check", "wang2021", "--computation-delay", "0.0025", "--no-closed-loop"]) == 0
    design = design_for(load_model("wang2021"))
    path = tmp_path / "d.toml"
    path.write_text(design.to_toml())
    for argv in (["simulate", "wang2021", "--design", str(path), "--computation-delay", "0.001",
                  "--duration", "0.05"],
                 ["simulate", "wang2021", "--computation-delay", "0.01", "--duration", "0.05"]):
        assert main(argv) != 0
        assert "computation_delay" in capsys.readouterr().err


def test_a_model_file_states_its_computation_delay(tmp_path):
    """``[design] computation_delay`` in a model file: read as a number (not a block), and the
    default design is computed for it (its loop delay, hence omega_n, counts it)."""
    from eha_design.model.params import MODELS_DIR

    text = (MODELS_DIR / "wang2021.toml").read_text()
    assert "[design]" not in text
    path = tmp_path / "delayed.toml"
    path.write_text(text + "\n[design]\ncomputation_delay = 0.0025\n")
    d = design_for(load_model(path))
    d0 = design_for(load_model("wang2021"))
    assert d.computation_delay == 0.0025 and d.law == "cascade"
    assert d.dvsmc.omega_n < d0.dvsmc.omega_n
    path.write_text(text + "\n[design]\ncomputation_delay = 0.006\n")
    with pytest.raises(DesignError, match="computation_delay"):
        design_for(load_model(path))

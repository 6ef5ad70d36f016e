"""Closed-loop simulation engine: checked against independent truths.

- open loop at constant voltage settles to the closed-form balance of forces, flows, torques;
- the fixed-step RK4 engine agrees with SciPy LSODA (rtol 1e-10) running the same sampled loop;
- a small step of the PID loop matches python-control's simulation of the linearised,
  ZOH-discretised loop built from independent blocks;
- a loaded position is held exactly (equilibrium), and a load step is rejected (integral
  action of the ESO: zero steady-state error);
- the compiled C, CasADi VM and batched runs agree to round-off; AD gradients match finite
  differences.
"""

import json
import math
import os
import re
import warnings

import casadi as ca
import control
import numpy as np
import pytest

from eha_design.design import Design, DVSMCGains, ObserverGains, PIDGains, SMCGains
from eha_design.errors import DesignError, ParameterError, SimulationError
from eha_design.plant import equilibrium, linearize
from eha_design.sim import engine, graph
from eha_design.sim import run as sim_run
from eha_design.sim.references import Samples, Step
from eha_design.simulate import (
    EndStopWarning,
    gain_vector,
    prepare,
    simulate,
    simulate_batch,
)


@pytest.fixture(scope="session", autouse=True)
def compile_cache(tmp_path_factory):
    """Compile into a fresh directory: the tests exercise compilation, not a stale cache."""
    old = os.environ.get("EHA_DESIGN_CACHE")
    os.environ["EHA_DESIGN_CACHE"] = str(tmp_path_factory.mktemp("eha_cache"))
    yield
    if old is None:
        os.environ.pop("EHA_DESIGN_CACHE", None)
    else:
        os.environ["EHA_DESIGN_CACHE"] = old


@pytest.fixture(scope="session")
def design():
    """A hand-built design (independent of the tuner): inner loops checked stable by the runs."""
    return Design(
        dvsmc=DVSMCGains(omega_n=10.0, xi_min=0.3, xi_max=0.7, delta=4e5, epsilon=300.0, phi=1.0),
        smc=SMCGains(omega_n=10.0, xi=0.707, epsilon=300.0, phi=1.0),
        observer=ObserverGains(omega0=100.0, variant="model"),
        position_loop=PIDGains(kp=2e4, ki=1e5),
        speed_loop=PIDGains(kp=0.3, ki=50.0),
        current_loop=PIDGains(kp=2.7, ki=4500.0),
    )


def _balance(model, U, Fc=0.0):
    """Steady motion at constant voltage, solved by hand (v > 0 assumed for friction sign).

    Unknowns v, dp, omega, i:  A dp = FL + Ff + Fc + Bc v;  Dp omega = A v + Lc dp;
    Kt i = Bm omega + Dp dp + Tf;  U = R i + Ke omega.
    """
    m, c, pu, ld = model.motor, model.cylinder, model.pump, model.load
    M = np.array([
        [-c.viscous_friction, c.area, 0.0, 0.0],
        [-c.area, -c.leakage, pu.displacement, 0.0],
        [0.0, -pu.displacement, -m.viscous_friction, m.torque_constant],
        [0.0, 0.0, m.back_emf_constant, m.resistance],
    ])  # fmt: skip
    b = np.array([ld.force + ld.static_friction + Fc, 0.0, m.friction_torque, U])
    return np.linalg.solve(M, b)


@pytest.mark.parametrize("coulomb", [0.0, 300.0])
def test_open_loop_constant_voltage_reaches_closed_form_balance(model, design, coulomb):
    U = equilibrium(model, 0.02).U + 15.0
    friction = {"coulomb": coulomb, "regularisation_velocity": 1e-3} if coulomb else None
    res = simulate(model, "open-loop", f"voltage:{U}", 0.4, design, x0=0.02, friction=friction)
    v, dp, omega, i = _balance(model, U, coulomb)
    assert v > 0.0  # the friction sign used in _balance
    # The slowest open-loop mode decays at 76 1/s: after 0.4 s transients are ~e^-30; tanh(v /
    # 1e-3) = 1 to 1e-12 at this speed; RK4 error ~1e-10 relative.
    np.testing.assert_allclose([res.v[-1], res.dp[-1], res.omega[-1], res.i[-1]],
                               [v, dp, omega, i], rtol=1e-7, atol=0)


@pytest.mark.parametrize("controller", ["dvsmc", "pid"])
def test_fixed_step_engine_agrees_with_reference_integrator(model, design, controller):
    # 0.25 s covers the fast part of the 50 mm step, with the speed, voltage and current
    # limits active for PID. Reference: LSODA, rtol 1e-10 on every sample (same controller).
    kw = dict(duration=0.25, design=design)
    fast = simulate(model, controller, 0.05, **kw)
    ref = simulate(model, controller, 0.05, backend="reference", **kw)
    dev = np.max(np.abs(fast.x - ref.x))
    assert dev <= 1e-6, f"max deviation {dev * 1e6:.3f} um"
    # Tolerance: the brief's 1 um; benchmarks/bench_simulate.py measured 0.155 um (10
    # substeps) on the 1 s benchmark run.


def test_small_pid_step_matches_linearised_loop(model, design):
    """Independent second method: python-control blocks, ZOH-discretised, loop closed in z."""
    x0, dstep = 0.05, 1e-4
    Ts = design.sample_time
    res = simulate(model, "pid", x0 + dstep, 0.5, design, x0=x0)
    plant = linearize(model, equilibrium(model, x0))
    sl, cl = design.speed_loop, design.current_loop
    cur = control.tf([cl.kp, cl.ki], [1, 0], inputs="e_i", outputs="U", name="cur")
    spd = control.tf([sl.kp, sl.ki], [1, 0], inputs="e_w", outputs="i_ref", name="spd")
    wc = 2 * math.pi * design.feedback_filter_hz
    filt = control.tf([wc**2], [1, math.sqrt(2) * wc, wc**2], inputs="x", outputs="y",
                      name="filt")
    sum_i = control.summing_junction(["i_ref", "-i"], "e_i", name="sum_i")
    sum_w = control.summing_junction(["u_star", "-omega"], "e_w", name="sum_w")
    inner = control.interconnect(
        [control.ss(plant)[[0, 3, 4], 0], cur, spd, filt, sum_i, sum_w],
        inputs=["u_star"], outputs=["y", "x"],
    )
    innerd = control.c2d(control.ss(inner), Ts, "zoh")
    pl = design.position_loop
    pid = control.tf([pl.kp, pl.ki * Ts - pl.kp], [1, -1], Ts)  # kp + ki Ts / (z - 1)
    loop = control.feedback(innerd[0, 0] * pid, 1)
    n = len(res.time)
    t, y_lin = control.forced_response(loop, np.arange(n) * Ts, np.full(n, dstep))
    # x, not the filtered y: x = (x / u*) * u*, rebuilt from the same loop.
    to_x = innerd[1, 0] * pid * control.feedback(1, innerd[0, 0] * pid)
    _, x_lin = control.forced_response(to_x, t, np.full(n, dstep))
    # The plant is linear and no limit is reached (u* moves by ~2 rad/s), so only RK4 error
    # (~1e-10 relative) separates the two: 1e-6 of the step is a wide margin.
    assert not any(f.any() for f in res.flags.values())
    np.testing.assert_allclose(res.x - x0, x_lin, rtol=0, atol=1e-6 * dstep)


@pytest.mark.parametrize("controller", ["smc", "dvsmc"])
def test_loaded_position_is_held_exactly(model, design, controller):
    # At rest holding 5 kN with every loop at its equilibrium: nothing may move.
    res = simulate(model, controller, 0.05, 1.0, design, x0=0.05)
    np.testing.assert_allclose(res.x, 0.05, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.dp, model.load.force / model.cylinder.area, rtol=1e-12)


@pytest.mark.parametrize("controller", ["smc", "dvsmc"])
def test_load_step_is_rejected_without_steady_state_error(model, design, controller):
    # 0 -> 5000 N at 0.05 s: the ESO's disturbance state integrates the error away. The
    # residual decays with the slowest closed-loop pole (~3 1/s here): after 3 s it must be
    # below 0.2 % of the peak sag (measured 0.05-0.07 %).
    res = simulate(model, controller, 0.05, 3.0, design, x0=0.05, load=Step(5000.0, 0.05, 0.0))
    e = res.x - 0.05
    peak = np.abs(e).max()
    assert peak > 1e-3  # the load step really disturbs the position
    assert abs(e[-1]) < 2e-3 * peak
    # and the error shrinks monotonically over the last second (no limit cycle)
    tail = np.abs(e[res.time >= 2.0])
    assert tail[-1] < tail[0]


@pytest.mark.parametrize("step", [0.005, 0.015, 0.05])
def test_dvsmc_reaches_steps_without_steady_state_error(model, design, step):
    dv = simulate(model, "dvsmc", step, 4.0, design).metrics()
    smc = simulate(model, "smc", step, 4.0, design).metrics()
    # Zero steady-state error: the residual after 4 s is below 1 um (measured <= 0.4 um).
    assert abs(dv.steady_state_error_m) < 1e-6
    assert abs(smc.steady_state_error_m) < 1e-6
    # Overshoot comparison is reported, not asserted (with this design at 200 Hz DV-SMC
    # overshoots more than SMC on the 15 and 50 mm steps; see the report).
    print(f"step {step * 1e3:g} mm: overshoot DV-SMC {dv.overshoot_m * 1e3:.3f} mm, "
          f"SMC {smc.overshoot_m * 1e3:.3f} mm")


def test_printed_law_diverges_with_a_clean_error(model, design):
    with pytest.raises(SimulationError, match=r"diverged at t = [0-9.]+ s: state \w+"):
        simulate(model, "dvsmc", 0.05, 4.0, design, law="printed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EndStopWarning)
        res = simulate(model, "dvsmc", 0.05, 4.0, design, law="printed", on_divergence="return")
    assert res.meta["diverged"]["t"] < 4.0
    assert res.events[0]["kind"] == "divergence"


def test_end_stop_is_an_event_and_warns_or_raises(model, design):
    U = equilibrium(model, 0.0).U - 5.0  # below the holding voltage: the load pushes it in
    with pytest.warns(EndStopWarning, match="retracted"):
        res = simulate(model, "open-loop", f"voltage:{U}", 0.2, design)
    ev = [e for e in res.events if e["kind"] == "end_stop"]
    assert ev and ev[0]["position"] < -1e-6
    k = int(np.argmax(res.flags["outside_stroke"]))
    assert res.time[k] == ev[0]["t"]
    with pytest.raises(SimulationError, match="end stop"):
        simulate(model, "open-loop", f"voltage:{U}", 0.2, design, end_stops="raise")


def test_backends_and_batch_agree(model, design):
    # The same SX graph on CasADi's VM and compiled C: round-off only.
    a = simulate(model, "dvsmc", 0.015, 0.3, design)
    b = simulate(model, "dvsmc", 0.015, 0.3, design, backend="casadi")
    np.testing.assert_allclose(a.states, b.states, rtol=1e-11, atol=1e-9)
    loads = [3000.0, 5000.0, 7000.0]
    models = [model.with_values({"load.force": f}) for f in loads]
    t, X, _ = simulate_batch(model, "dvsmc", 0.015, 0.3, design, models=models, threads=2,
                             raw=True)
    for k, m in enumerate(models):
        one = simulate(m, "dvsmc", 0.015, 0.3, design)
        np.testing.assert_allclose(X[k, :, :5], one.states, rtol=1e-12, atol=1e-12)


def test_rollout_gradient_matches_finite_differences(model, design):
    prep = prepare(model, "dvsmc", 0.015, 0.2, design)
    K = len(prep.time)
    roll = engine.rollout_function(prep.step(), K)
    g = ca.MX.sym("g", prep.gains.size)
    X, _ = roll(prep.xc0, prep.ref.T, prep.F_L[None], prep.noise[None], prep.p, g, prep.cm,
                prep.aux)
    cost = ca.sumsqr(X[0, :] - ca.DM(prep.ref[:, 0]).T)
    f = ca.Function("f", [g], [cost, ca.gradient(cost, g)])
    c0, grad = (np.asarray(v, dtype=float).ravel() for v in f(prep.gains))
    j = graph.gain_names("dvsmc").index("epsilon")
    h = 1e-3 * prep.gains[j]
    gp, gm = prep.gains.copy(), prep.gains.copy()
    gp[j] += h
    gm[j] -= h
    fd = (float(f(gp)[0]) - float(f(gm)[0])) / (2 * h)
    # Central differences: truncation O(h^2) ~1e-6 relative; the cost is smooth in epsilon
    # away from the boundary layer edges.
    np.testing.assert_allclose(grad[j], fd, rtol=1e-4)


def test_noise_is_seeded(model, design):
    a = simulate(model, "pid", 0.01, 0.2, design, noise_std=1e-5, seed=3)
    b = simulate(model, "pid", 0.01, 0.2, design, noise_std=1e-5, seed=3)
    c = simulate(model, "pid", 0.01, 0.2, design, noise_std=1e-5, seed=4)
    np.testing.assert_array_equal(a.states, b.states)
    assert np.abs(a.x - c.x).max() > 0


def test_result_records_signals_and_round_trips(model, design, tmp_path):
    res = simulate(model, "smc", 0.005, 0.2, design)
    assert res.time[1] - res.time[0] == pytest.approx(design.sample_time)
    assert res.outputs["z_hat"].shape == (len(res), 4)
    assert {"voltage_saturated", "current_limited", "outside_stroke"} <= set(res.flags)
    again = type(res).from_json(res.to_json())
    np.testing.assert_array_equal(again.states, res.states)
    res.to_csv(tmp_path / "r.csv")
    assert (tmp_path / "r.csv").read_text().startswith("t_s,x_m")


def test_gain_vector_order(design):
    g = gain_vector(design, "smc")
    names = graph.gain_names("smc")
    assert g[names.index("xi")] == 0.707
    assert g[names.index("L1")] == pytest.approx(400.0)  # 4 omega0
    assert g[names.index("current_ki")] == 4500.0


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"controller": "lqr"}, DesignError, "controller must be one of"),
        ({"backend": "gpu"}, ParameterError, "backend must be one of"),
        ({"on_divergence": "ignore"}, ParameterError, "on_divergence"),
        ({"end_stops": "clip"}, ParameterError, "end_stops"),
        ({"duration": 0.001}, ParameterError, "duration must be >= the sample time"),
        ({"x0": 0.2}, ParameterError, "x0 must lie in the stroke"),
        ({"noise_std": -1.0}, ParameterError, "noise_std must be >= 0"),
        ({"noise": [0.0, 1.0]}, ParameterError, "noise must be 41 finite samples"),
        ({"law": "printed", "controller": "pid"}, DesignError, "applies to smc/dvsmc only"),
        ({"law": "magic"}, DesignError, "law must be one of"),
        ({"observer_input": "x"}, DesignError, "observer_input must be one of"),
        ({"n_sub": 0}, ParameterError, r"n_sub must be an integer in \[1, 200\]"),
        ({"n_sub": 201}, ParameterError, r"n_sub must be an integer in \[1, 200\]"),
        ({"n_sub": 2.5}, ParameterError, "received 2.5"),
        ({"n_sub": True}, ParameterError, "received True"),
        # wang2021's fastest continuous mode, 1878 rad/s: |lambda| 5 ms / 3 = 3.1 > 2.6.
        ({"n_sub": 3}, ParameterError, "n_sub = 3 is unstable for RK4.*must be >= 4"),
        ({"friction": {"coulomb": 10.0, "static": 5.0}}, ParameterError, "coulomb <= static"),
        ({"friction": {"viscous": 1.0}}, ParameterError, "friction has unknown key"),
        ({"friction": {"coulomb": 500.0, "regularisation_velocity": 1e-7}}, ParameterError,
         "regularisation too stiff"),
        ({"speed_limit": -1.0}, ParameterError, "speed_limit must be > 0"),
        ({"speed_rate_limit": 0.0}, ParameterError, "speed_rate_limit must be > 0"),
        ({"reference": "square:1"}, ParameterError, "is not understood"),
    ],
)
def test_bad_input_is_rejected(model, design, kwargs, error, match):
    args = {"controller": "dvsmc", "reference": 0.01, "duration": 0.2, **kwargs}
    with pytest.raises(error, match=match):
        simulate(model, args.pop("controller"), args.pop("reference"), args.pop("duration"),
                 design, **args)


def test_inner_loop_derivative_is_rejected(model, design):
    bad = design.replace(speed_loop=PIDGains(kp=0.3, ki=50.0, kd=1e-3, tf=1e-3))
    with pytest.raises(DesignError, match="design.speed_loop.kd must be 0"):
        simulate(model, "dvsmc", 0.01, 0.2, bad)


def test_cli_json(model, design, tmp_path, capsys):
    from eha_design.cli import main

    path = design.write(tmp_path / "d.toml")
    code = main(["simulate", "wang2021", "--controller", "dvsmc", "--reference", "step:0.005",
                 "--duration", "0.5", "--design", str(path), "--json",
                 "--csv", str(tmp_path / "r.csv")])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("overshoot_m", "overshoot_pct", "settling_time_s", "steady_state_error_m",
                "mae_m", "mse_m2", "max_current_A", "max_voltage_V", "max_pressure_Pa"):
        assert key in out["metrics"]
    assert set(out["final"]) == {"x", "v", "dp", "omega", "i"}
    direct = simulate(model, "dvsmc", 0.005, 0.5, design)
    assert out["final"]["x"] == pytest.approx(direct.x[-1], rel=1e-12)
    assert (tmp_path / "r.csv").is_file()


def test_cli_bad_reference_exits_2(capsys):
    from eha_design.cli import main

    assert main(["simulate", "--reference", "sine:1"]) == 2
    assert "sine takes 2..2 numbers" in capsys.readouterr().err


def test_discrete_drive_loops_converge_to_the_continuous_ones(model, design):
    # A PI loop sampled at period T differs from the continuous loop by O(T) (its ZOH delay
    # T/2): halving T must roughly halve the deviation (ratio measured 2.2; 1.6..2.8 allowed).
    cont = simulate(model, "dvsmc", 0.05, 0.2, design, backend="casadi")
    devs = []
    for ts in (2e-4, 1e-4):
        d = design.replace(speed_loop=PIDGains(kp=0.3, ki=50.0, sample_time=ts),
                           current_loop=PIDGains(kp=2.7, ki=4500.0, sample_time=ts))
        r = simulate(model, "dvsmc", 0.05, 0.2, d, backend="casadi", n_sub=50)
        devs.append(np.max(np.abs(r.x - cont.x)))
    assert 1.6 < devs[0] / devs[1] < 2.8
    with pytest.raises(DesignError, match="must divide the outer sample time"):
        simulate(model, "dvsmc", 0.05, 0.2,
                 design.replace(speed_loop=PIDGains(kp=0.3, ki=50.0, sample_time=3e-3)))


def test_sampled_law_runs_and_differs_from_the_continuous_law(model, design):
    # The sampled-data law is a different controller at 200 Hz: both must hold the step
    # without steady-state error; their trajectories differ (numbers: benchmarks --study).
    a = simulate(model, "dvsmc", 0.015, 3.0, design)
    b = simulate(model, "dvsmc", 0.015, 3.0, design, law="sampled")
    assert abs(b.metrics().steady_state_error_m) < 1e-5
    assert np.max(np.abs(a.x - b.x)) > 1e-4


def test_bad_references_are_errors_naming_the_reason(model, design):
    from eha_design.sim.references import Sine

    with pytest.raises(ParameterError, match="reference must be finite"):
        simulate(model, "dvsmc", Sine(0.01, 1.0, center=float("nan")), duration=0.1,
                 design=design)
    with pytest.raises(ParameterError, match=r"reference must lie in the stroke \[0, 0.1\] m"):
        simulate(model, "dvsmc", 0.5, duration=0.1, design=design)
    with pytest.raises(ParameterError, match="open-loop voltage must lie within"):
        simulate(model, "open-loop", "voltage:1000", duration=0.1, design=design)


def test_prepare_memo_follows_the_model_object(model, design):
    # prepare() memoises the per-plant inputs by model identity; truth: the closed-form
    # holding state A dp = FL + Ff (plant.equilibrium) of each model, including new objects
    # created after old ones were freed (an id may be reused: the weak reference must tell)
    for force in (3000.0, 4000.0, 3000.0, 5500.0):
        m = model.with_values({"load.force": force})
        a = prepare(m, "dvsmc", 0.01, 0.05, design)
        b = prepare(m, "dvsmc", 0.02, 0.1, design)  # a hit: other reference and duration
        want = equilibrium(m, 0.0).x
        assert np.array_equal(a.xc0[:5], want) and np.array_equal(b.xc0[:5], want)
        a.xc0[:] = np.nan  # each call owns its arrays: the memo is not changed through them
        a.gains[:] = np.nan
        c = prepare(m, "dvsmc", 0.01, 0.05, design)
        assert np.array_equal(c.xc0, b.xc0) and np.isfinite(c.gains).all()
        del m, a, b, c
    # options that change the per-plant inputs are part of the key
    hold = prepare(model, "dvsmc", 0.01, 0.05, design, x0=0.02)
    assert hold.xc0[0] == 0.02
    assert prepare(model, "dvsmc", 0.01, 0.05, design).xc0[0] == 0.0


def test_simulate_from_threads_gives_the_sequential_results(model, design):
    # the memos of simulate() and prepare() are shared by threads; truth: the same runs one
    # after the other
    from concurrent.futures import ThreadPoolExecutor

    models = [model.with_values({"load.force": 3000.0 + 500.0 * k}) for k in range(6)]
    want = [simulate(m, "dvsmc", 0.01, 0.05, design).states for m in models]
    old = sim_run.PLANT_MEMO_SIZE, sim_run.RUN_MEMO_SIZE
    # entries evicted while other threads look them up
    sim_run.PLANT_MEMO_SIZE = sim_run.RUN_MEMO_SIZE = 2
    try:
        with ThreadPoolExecutor(4) as pool:
            got = list(pool.map(lambda m: simulate(m, "dvsmc", 0.01, 0.05, design).states,
                                models * 5))
    finally:
        sim_run.PLANT_MEMO_SIZE, sim_run.RUN_MEMO_SIZE = old
    for k, states in enumerate(got):
        assert np.array_equal(states, want[k % len(models)])


# --------------------------------------------------------------------------- the run memo
# simulate()'s memo of prepared runs (run._RUN_MEMO): a repeated call reuses its inputs and
# gives what an unmemoised run gives, bit for bit; inputs that differ, or have no content key,
# are never served another call's inputs. The truth of every run is the path that does not use
# the memo: prepare (fresh arrays), CompiledRollout.run and assemble.


def _unmemoised(model, controller, reference, duration, design, *, on_divergence="return",
                end_stops="warn", stroke_tolerance=1e-6, **options):
    """The run without the memo: fresh inputs, the batch rollout, the public assemble (whose
    divergence, stroke and flag tests are NumPy's)."""
    prep = prepare(model, controller, reference, duration, design, **options)
    X, O, _ = prep.runner().run(prep.xc0, prep.ref, prep.F_L, prep.noise, prep.p, prep.gains,
                                prep.cm, prep.aux)
    return sim_run.assemble(model, design, prep, X[0], O[0], reference=reference,
                            on_divergence=on_divergence, end_stops=end_stops,
                            stroke_tolerance=stroke_tolerance)


def _bitwise_same(a, b) -> bool:
    """Bit for bit: time, states, reference, every output and flag, events."""
    arrays = [(a.time, b.time), (a.states, b.states), (a.reference, b.reference)]
    arrays += [(a.outputs[k], b.outputs[k]) for k in a.outputs]
    arrays += [(a.flags[k], b.flags[k]) for k in a.flags]
    return (a.outputs.keys() == b.outputs.keys() and a.flags.keys() == b.flags.keys()
            and a.events == b.events
            and all(x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in arrays))


def test_a_repeated_call_is_served_from_the_memo_and_equals_the_unmemoised_run(model, design):
    sim_run._RUN_MEMO.clear()
    first = simulate(model, "dvsmc", 0.05, 0.5, design)
    assert len(sim_run._RUN_MEMO) == 1
    second = simulate(model, "dvsmc", 0.05, 0.5, design)
    assert len(sim_run._RUN_MEMO) == 1
    truth = _unmemoised(model, "dvsmc", 0.05, 0.5, design)
    assert _bitwise_same(first, truth) and _bitwise_same(second, truth)
    meta = {k: v for k, v in first.meta.items() if k != "wall_time_s"}
    assert meta == {k: v for k, v in truth.meta.items() if k != "wall_time_s"}
    # each result is its own record: read-only arrays, its own meta lists
    for arr in (second.time, second.states, second.reference, *second.outputs.values(),
                *second.flags.values()):
        assert not arr.flags.writeable
        with pytest.raises(ValueError, match="WRITEABLE"):  # nor can be made so
            arr.setflags(write=True)
    second.meta["gains"].append(1.0)
    assert simulate(model, "dvsmc", 0.05, 0.5, design).meta["gains"] == truth.meta["gains"]
    assert not first.states.flags.writeable and first.states is not second.states


@pytest.mark.parametrize("change", [
    {"reference": 0.04}, {"reference": "smooth:0.05:0.1"}, {"duration": 0.4},
    {"controller": "smc"}, {"load": 3000.0}, {"x0": 0.01}, {"noise_std": 1e-5},
    {"noise_std": 1e-5, "seed": 4}, {"friction": {"coulomb": 100.0}}, {"n_sub": 12},
    {"plant_state": [0.0, 0.0, 2.0e6, 0.0, 0.0]}])
def test_another_argument_is_another_run(model, design, change):
    """Each changed argument (the memo already holding the base run) gives its own run."""
    base = {"controller": "dvsmc", "reference": 0.05, "duration": 0.5}
    simulate(model, base["controller"], base["reference"], base["duration"], design)
    args = {**base, **change}
    c, r, d = args.pop("controller"), args.pop("reference"), args.pop("duration")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sim_run.EndStopWarning)
        got = simulate(model, c, r, d, design, **args)
        assert _bitwise_same(got, _unmemoised(model, c, r, d, design, **args))
        assert _bitwise_same(simulate(model, c, r, d, design, **args), got)  # its own entry


def test_a_signed_zero_and_a_new_model_object_are_keyed_apart(model, design):
    sim_run._RUN_MEMO.clear()
    a = simulate(model, "pid", 0.05, 0.3, design, x0=0.0)
    b = simulate(model, "pid", 0.05, 0.3, design, x0=-0.0)
    assert len(sim_run._RUN_MEMO) == 2
    assert _bitwise_same(b, _unmemoised(model, "pid", 0.05, 0.3, design, x0=-0.0))
    assert _bitwise_same(a, _unmemoised(model, "pid", 0.05, 0.3, design, x0=0.0))
    heavier = model.with_values({"load.force": 7000.0})
    got = simulate(heavier, "pid", 0.05, 0.3, design, x0=0.0)
    assert _bitwise_same(got, _unmemoised(heavier, "pid", 0.05, 0.3, design, x0=0.0))
    assert not np.array_equal(got.states, a.states)


def test_inputs_without_a_content_key_are_not_kept(model, design):
    sim_run._RUN_MEMO.clear()
    t = np.linspace(0.0, 0.3, 7)
    ref = Samples(t, 0.01 * t)
    got = simulate(model, "dvsmc", ref, 0.3, design)
    assert _bitwise_same(got, _unmemoised(model, "dvsmc", ref, 0.3, design))
    noise = np.random.default_rng(1).normal(0.0, 1e-5, 61)
    got = simulate(model, "dvsmc", 0.05, 0.3, design, noise=noise)
    assert _bitwise_same(got, _unmemoised(model, "dvsmc", 0.05, 0.3, design, noise=noise))
    # unseeded noise: fresh noise on every call, as without the memo
    a = simulate(model, "dvsmc", 0.05, 0.3, design, noise_std=1e-5, seed=None)
    b = simulate(model, "dvsmc", 0.05, 0.3, design, noise_std=1e-5, seed=None)
    assert not np.array_equal(a.outputs["x_meas"], b.outputs["x_meas"])
    assert len(sim_run._RUN_MEMO) == 0
    # a profile object of numbers is keyed by content: an equal one is the same run
    simulate(model, "dvsmc", Step(0.05), 0.3, design)
    simulate(model, "dvsmc", Step(0.05), 0.3, design)
    assert len(sim_run._RUN_MEMO) == 1


def test_the_memo_is_bounded(model, design, monkeypatch):
    monkeypatch.setattr(sim_run, "RUN_MEMO_SIZE", 3)
    sim_run._RUN_MEMO.clear()
    for k in range(5):
        simulate(model, "pid", 0.01 * (k + 1), 0.2, design)
    assert len(sim_run._RUN_MEMO) == 3
    one = next(iter(sim_run._RUN_MEMO.values())).nbytes
    monkeypatch.setattr(sim_run, "RUN_MEMO_BYTES", 2 * one)
    simulate(model, "pid", 0.07, 0.2, design)
    assert len(sim_run._RUN_MEMO) == 2
    sim_run._RUN_MEMO.clear()


@pytest.mark.parametrize("case", ["diverges", "end stop", "end stop, tolerance 0",
                                  "end stop, tolerance 1 mm", "end stop, integer tolerance",
                                  "within the stroke"])
def test_the_compiled_runs_checks_are_numpys(model, design, case):
    """simulate() on the C backend tests divergence, the stroke and the flags in C
    (engine.CompiledRollout.bind); truth: the NumPy tests of assemble on the same run."""
    U = equilibrium(model, 0.0).U - 5.0  # below the holding voltage: the load pushes it in
    args, kw = {"diverges": (("dvsmc", 0.05, 4.0), {"law": "printed"}),
                "within the stroke": (("pid", 0.05, 0.5), {})}.get(
        case, (("open-loop", f"voltage:{U}", 0.2), {}))
    kw["stroke_tolerance"] = {"end stop, tolerance 0": 0.0, "end stop, tolerance 1 mm": 1e-3,
                              "end stop, integer tolerance": 0}.get(case, 1e-6)
    with warnings.catch_warnings(record=True) as got_w:
        warnings.simplefilter("always")
        got = simulate(model, *args, design=design, on_divergence="return", **kw)
    with warnings.catch_warnings(record=True) as want_w:
        warnings.simplefilter("always")
        want = _unmemoised(model, *args, design, **kw)
    assert _bitwise_same(got, want)
    def stops(caught):
        return [str(w.message) for w in caught if issubclass(w.category, EndStopWarning)]

    assert stops(got_w) == stops(want_w)
    assert (case == "within the stroke") == (not got.flags["outside_stroke"].any())
    assert (case == "diverges") == ("diverged" in got.meta)
    for raising in ({"on_divergence": "raise", "end_stops": "warn"},
                    {"on_divergence": "return", "end_stops": "raise"}):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", EndStopWarning)
                _unmemoised(model, *args, design, **{**kw, **raising})
        except SimulationError as exc:
            with pytest.raises(SimulationError, match=f"^{re.escape(str(exc))}$"), \
                    warnings.catch_warnings():
                warnings.simplefilter("ignore", EndStopWarning)
                simulate(model, *args, design=design, **{**kw, **raising})

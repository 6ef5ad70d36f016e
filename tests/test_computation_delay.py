"""The computation delay (``Design.computation_delay`` [s]) in the simulation graph, in
``prepare`` and in the closed-loop check.

Over each sample the drive receives the previous command for ``tau`` and the new one for
``Ts - tau`` (the exact zero-order-hold split, Astrom & Wittenmark, Computer-Controlled
Systems, sec. 2.3). Each test's truth is independent of the code under test: the matrix
exponential of the continuous linearisation (SciPy), an identity between two runs that
reach the plant by different paths (a shifted command, a second delay memory), or the
linearisation of the delayed graph itself against the check's construction of it.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from eha_design.controller.margins import margins_from_loop, split_zoh
from eha_design.design import design_for
from eha_design.errors import DesignError, ParameterError
from eha_design.params import load_model
from eha_design.sim import graph, run
from eha_design.verify import closed_loop as cl


@pytest.fixture(scope="module")
def wang():
    return load_model("wang2021")


@pytest.fixture(scope="module")
def design(wang):
    return design_for(wang)


@pytest.fixture(scope="module")
def stiff_pid(design):
    """The default PID with 2.5x its position gain: a finite delay margin (2.7 samples), so
    that the margin beyond a base delay is not the scan's cap of 4 samples."""
    pl = dataclasses.replace(design.position_loop, kp=2.5 * design.position_loop.kp)
    return design.replace(position_loop=pl)


# --------------------------------------------------------------------------- structure


@pytest.mark.parametrize("bad", [-1, 11, 2.0, True])
def test_delay_substeps_outside_the_sample_is_refused(bad):
    with pytest.raises(DesignError, match="delay_substeps must be an integer in"):
        graph.Structure("pid", n_sub=10, delay_substeps=bad)


def test_a_delay_with_discrete_drive_loops_is_refused():
    with pytest.raises(DesignError, match="continuous drive loops only"):
        graph.Structure("pid", n_sub=10, speed_updates=2, delay_substeps=5)


def test_no_delay_builds_the_graph_of_no_delay():
    # the same function (serialised expression graph) with and without the field at 0; the
    # function of the base commit 89459a7 was compared the same way (identical, not kept)
    a = graph.build_step("pid", sample_time=0.005, loop_input=True)
    b = graph.build_step(graph.Structure("pid", delay_substeps=0), sample_time=0.005,
                         loop_input=True)
    assert a.serialize() == b.serialize()
    assert a.name_in()[-1] == "du_star"
    c = graph.build_step("pid", sample_time=0.005, loop_input=True, delay_substeps=3)
    assert c.name_in()[-2:] == ["du_star", "du_early"]


# --------------------------------------------------------------------------- graph


def _equilibrium(wang, design):
    lin = cl.linearise_loop(wang, design, "pid")
    prep = run.prepare(wang, "pid", lin.position, duration=design.sample_time, design=design,
                       x0=lin.position)
    return lin, prep


@pytest.mark.parametrize("late", [0, 12, 20, 40])
def test_one_sample_map_is_the_split_zero_order_hold(wang, design, late):
    """d(plant and drive states)/d(new command) and /d(previous command) of the graph's
    sample with ``late`` of 40 substeps delayed equal ``split_zoh(Ac, Bc, Ts)(late / 40)``,
    the exact ZOH (matrix exponentials) of the continuous linearisation of the same
    plant + drive + filter (the graph's rhs, ``build_parts``).

    Tolerance 1e-4 of each state's whole-sample input gain: the graph integrates by RK4 at
    ``h = Ts / 40``; at the accuracy rule's 10 substeps the largest error is 1.9e-2 (the
    drive's current-loop integral, whose two parts nearly cancel), RK4's global error scales
    as ``h^4`` (1/256 at 40: 7e-5), measured 1.5e-5."""
    lin, prep = _equilibrium(wang, design)
    Ts, n, NP = design.sample_time, 40, graph.N_PLANT_LOOP
    xe = lin.xc
    # the continuous part, linearised with the held command at the equilibrium's
    _, rhs = graph.build_parts("pid", sample_time=Ts)
    c, u = ca.SX.sym("c", graph.N_CONT), ca.SX.sym("u")
    held = ca.vertcat(u, xe[graph.IDX["filter_y"]], xe[3], float(prep.F_L[0]), 0.0)
    dc = rhs(c, held, prep.p, prep.gains, prep.cm, prep.aux)
    jac = ca.Function("rhs_jacobians", [c, u], [ca.jacobian(dc, c), ca.jacobian(dc, u)])
    u_eq = cl._applied_command(graph.build_step("pid", sample_time=Ts, loop_input=True,
                                                **prep.structure), prep, xe, lin.position)
    Ac, Bc = (np.asarray(v) for v in jac(xe[:graph.N_CONT], u_eq))
    Ac, Bc = Ac[:NP, :NP], Bc[:NP, 0]
    exact_cur, exact_prev = split_zoh(Ac, Bc, Ts)(late / n)
    scale = np.abs(split_zoh(Ac, Bc, Ts)(0.0)[0])   # each state's whole-sample gain
    # the graph's sample, with the delay
    step = graph.build_step("pid", sample_time=Ts, loop_input=True,
                            **{**prep.structure, "n_sub": n, "delay_substeps": late})
    xs, du, de = ca.SX.sym("xc", graph.N_STATE), ca.SX.sym("du"), ca.SX.sym("de")
    ins = cl._inputs(step, prep, xs, du, lin.position)
    if late:
        ins["du_early"] = de
    nxt = step(**ins)["xc_next"]
    f = ca.Function("f", [xs, du, de], [nxt, ca.jacobian(nxt, du), ca.jacobian(nxt, de),
                                        ca.jacobian(nxt, xs)])
    x1, g_cur, g_prev, jx = (np.asarray(v) for v in f(xe, 0.0, 0.0))
    assert np.max(np.abs(x1.ravel() - xe) / (np.abs(xe) + 1e-6)) < 1e-9  # an equilibrium
    g_cur, g_prev = g_cur[:NP, 0], g_prev[:NP, 0]
    assert np.max(np.abs(g_cur - exact_cur) / scale) < 1e-4
    assert np.max(np.abs(g_prev - exact_prev) / scale) < 1e-4
    # the previous command reaches the plant only through the delayed substeps: as du_early
    # exactly with a delay, not at all without one
    d_prev = jx[:NP, graph.IDX["previous_u_star"]]
    if late:
        assert np.array_equal(d_prev, g_prev)
        assert np.max(np.abs(g_prev) / scale) > 0.1  # the test can fail: the split is real
    else:
        assert np.all(d_prev == 0)


def _open_loop_pair(wang, design, x0=0.05, duration=0.3):
    """Two open-loop runs (voltage command): one with a whole sample of computation delay,
    one without it fed the same command one sample later (the holding voltage first)."""
    Ts = design.sample_time
    delayed = run.prepare(wang, "open-loop", 1.0, duration=duration, x0=x0,
                          design=design.replace(computation_delay=Ts))
    shifted = run.prepare(wang, "open-loop", 1.0, duration=duration, x0=x0, design=design)
    U0 = delayed.xc0[graph.IDX["previous_u_star"]]   # the holding voltage before t = 0
    assert U0 == pytest.approx(delayed.xc0[graph.IDX["current_integral"]], rel=1e-12)
    t = delayed.time
    u = U0 + 4.0 * np.sin(2 * np.pi * 7 * t) * (t > 0.01)
    delayed.ref[:, 0] = u
    shifted.ref[:, 0] = np.r_[U0, u[:-1]]
    return delayed, shifted


@pytest.mark.parametrize("backend", ["casadi", "c", "reference"])
def test_a_whole_sample_of_delay_is_the_command_one_sample_later(wang, design, backend):
    """An identity: a delay of exactly Ts feeds the plant the previous command over the
    whole sample, which is the undelayed run of the command shifted by one sample. The same
    arithmetic on the same numbers: equal to the last bit (measured 0.0 on all three
    backends), asserted to 1e-15 m."""
    if backend == "c" and not __import__("eha_design.sim.engine",
                                         fromlist=["x"]).compiler_available():
        pytest.skip("no C compiler")
    delayed, shifted = _open_loop_pair(wang, design)
    assert delayed.structure["delay_substeps"] == delayed.structure["n_sub"]
    X1, _ = run._rollout(delayed, backend)
    X0, _ = run._rollout(shifted, backend)
    nc = graph.N_CONT
    assert np.max(np.abs(X1[:, :nc] - X0[:, :nc])) <= 1e-15 * np.max(np.abs(X0[:, :nc]))
    assert np.ptp(X1[:, 0]) > 1e-4   # the command moved the piston (0.25 mm)


def test_the_reference_integrator_applies_a_fractional_delay(wang, design):
    """The reference backend (LSODA, rtol 1e-10, the sample integrated in two parts) and the
    RK4 graph (3 of 10 substeps delayed) agree on a PID step with 0.3 samples of delay
    within 1 um (bench_substeps: RK4 at the accuracy rule is within 0.57 um of the reference;
    measured 5.7e-8 m), while the delay itself moves the run by far more (the test fails if
    either side ignores it)."""
    dd = design.replace(computation_delay=0.3 * design.sample_time)
    ref = run.simulate(wang, "pid", 0.01, duration=0.3, design=dd, backend="reference")
    rk4 = run.simulate(wang, "pid", 0.01, duration=0.3, design=dd, backend="casadi")
    none = run.simulate(wang, "pid", 0.01, duration=0.3, design=design, backend="casadi")
    assert np.max(np.abs(ref.x - rk4.x)) < 1e-6
    assert np.max(np.abs(none.x - rk4.x)) > 20e-6


def test_the_c_backend_runs_the_delayed_graph(wang, design):
    """The compiled rollout gets the structure with the delay: the same numbers as CasADi's
    VM (same graph; 1e-12 m allows for the compiler's contraction of the arithmetic)."""
    if not __import__("eha_design.sim.engine", fromlist=["x"]).compiler_available():
        pytest.skip("no C compiler")
    dd = design.replace(computation_delay=0.5 * design.sample_time)
    a = run.simulate(wang, "pid", 0.01, duration=0.2, design=dd, backend="c")
    b = run.simulate(wang, "pid", 0.01, duration=0.2, design=dd, backend="casadi")
    none = run.simulate(wang, "pid", 0.01, duration=0.2, design=design, backend="c")
    assert np.max(np.abs(a.x - b.x)) < 1e-12
    assert np.max(np.abs(a.x - none.x)) > 20e-6


# --------------------------------------------------------------------------- prepare


def test_prepare_puts_the_delay_on_the_substep_grid(wang, design):
    Ts = design.sample_time
    assert run.substeps_for(wang, design) == 10   # the accuracy rule
    for tau, n, late in ((0.5, 10, 5), (0.3, 10, 3), (1 / 3, 12, 4), (1.0, 10, 10),
                         (1 / 7, 14, 2)):
        prep = run.prepare(wang, "pid", 0.01, duration=0.02,
                           design=design.replace(computation_delay=tau * Ts))
        assert (prep.structure["n_sub"], prep.structure["delay_substeps"]) == (n, late)
    prep = run.prepare(wang, "pid", 0.01, duration=0.02, design=design)
    assert "delay_substeps" not in prep.structure   # no delay: the structure of old


def test_an_unrepresentable_delay_is_refused_naming_it(wang, design):
    dd = design.replace(computation_delay=0.123456 * design.sample_time)
    with pytest.raises(DesignError, match=r"design\.computation_delay = 0\.00061728 s .*"
                                          r"nearest representable delays .*0\.0005 s"):
        run.prepare(wang, "pid", 0.01, duration=0.02, design=dd)


def test_an_explicit_substep_count_off_the_delay_grid_is_refused(wang, design):
    dd = design.replace(computation_delay=design.sample_time / 3)
    with pytest.raises(DesignError, match=r"n_sub = 10 cannot represent "
                                          r"design\.computation_delay"):
        run.prepare(wang, "pid", 0.01, duration=0.02, design=dd, n_sub=10)
    prep = run.prepare(wang, "pid", 0.01, duration=0.02, design=dd, n_sub=18)
    assert prep.structure["delay_substeps"] == 6


# --------------------------------------------------------------------------- check


def test_the_checks_margin_is_beyond_the_computation_delay(wang, stiff_pid):
    """The PID does not know the delay, so the controller is the same with and without it
    and the loop with 0.5 samples of delay and ``d`` more is the undelayed loop with
    ``0.5 + d``: the margin beyond the base is the undelayed margin less 0.5 samples (an
    identity on the same scan grid of 1/n_sub; asserted to 1e-9 samples, well inside the
    grid's 0.1)."""
    Ts = stiff_pid.sample_time
    lin0 = cl.linearise_loop(wang, stiff_pid, "pid")
    lin = cl.linearise_loop(wang, stiff_pid.replace(computation_delay=0.5 * Ts), "pid")
    assert lin0.base_delay_samples == 0 and lin.base_delay_samples == 0.5
    m0, m = cl.loop_margins(lin0), cl.loop_margins(lin)
    assert m0.delay_margin_samples < 3.5   # not the scan's cap of 4 samples (2.7 measured)
    assert m.delay_margin_samples == pytest.approx(m0.delay_margin_samples - 0.5, abs=1e-9)
    # the other numbers are the delayed loop's: Ms 3.12 -> 3.72, GM 1.49 -> 1.39 (measured)
    assert m.ms > m0.ms + 0.1 and m.gain_margin < m0.gain_margin - 0.05
    assert m.spectral_radius != m0.spectral_radius


def test_the_checks_delayed_loop_is_the_delayed_graphs(wang, stiff_pid):
    """The check builds the delayed loop from the undelayed graph's linearisation and the
    substep split (``delayed_break``). The truth: the graph built with the delay, linearised
    directly, broken before the delay (its ``du_early`` fed the previous sample's ``du``
    through one memory state). Spectral radius, Ms, gain and phase margins and the radius
    with one more sample agree to 1e-9 relative (measured 1e-13: two orders of the same
    products)."""
    dd = stiff_pid.replace(computation_delay=0.5 * stiff_pid.sample_time)
    lin = cl.linearise_loop(wang, dd, "pid")
    mg = cl.loop_margins(lin)
    step, prep = cl.loop_step(wang, dd, "pid", lin.position)
    assert "du_early" in step.name_in()
    n = step.size1_in("xc")
    xs, q, du = ca.SX.sym("xc", n), ca.SX.sym("q"), ca.SX.sym("du")
    ins = cl._inputs(step, prep, xs, du, lin.position)
    ins["du_early"] = q
    r = step(**ins)
    z, nxt = ca.vertcat(xs, q), ca.vertcat(r["xc_next"], du)
    f = ca.Function("f", [z, du], [ca.jacobian(nxt, z), ca.jacobian(nxt, du),
                                   ca.jacobian(r["out"][graph.OUT["u_star"]], z)])
    A, B, C = (np.asarray(v) for v in f(np.r_[lin.xc, 0.0], 0.0))
    kept, _ = cl._unused_states(A, B.ravel(), C.ravel(), [str(k) for k in range(n + 1)])
    ix = np.array(kept)
    truth = margins_from_loop(A[np.ix_(ix, ix)], B[ix, 0], C[0, ix], dd.sample_time)
    for name in ("spectral_radius", "ms", "gain_margin", "phase_margin_deg",
                 "delayed_spectral_radius"):
        assert getattr(mg, name) == pytest.approx(getattr(truth, name), rel=1e-9), name


def test_the_check_rows_name_the_computation_delay(wang, design):
    dd = design.replace(computation_delay=0.5 * design.sample_time)
    rows, data = cl.closed_loop_checks(wang, dd, ("pid",), runs=False)
    text = {r.name: r.detail for r in rows}
    (dm,) = [v for k, v in text.items() if "delay margin" in k]
    assert "beyond the design's computation delay of 0.5 samples" in dm
    (ms,) = [v for k, v in text.items() if "Ms <=" in k]
    assert "computation delay of 0.5 samples" in ms
    assert data["pid"]["linear"]["computation_delay_samples"] == 0.5
    rows0, _ = cl.closed_loop_checks(wang, design, ("pid",), runs=False)
    assert not any("computation delay" in r.detail for r in rows0)


def test_a_delay_the_linear_loop_cannot_model_fails_its_row(wang, design, monkeypatch):
    """Where the graph's plant side has no RK4 substep that reproduces its sample
    (``_plant_substep`` returns None), the delay cannot be put in the linear loop, and the
    check says so instead of judging the loop without it. Run options are no reason: with
    one (no feedback filter) the delayed loop is modelled."""
    dd = design.replace(computation_delay=0.5 * design.sample_time)
    lin = cl.linearise_loop(wang, dd, "pid", feedback_filter=False)
    assert lin.plant_substep is not None and lin.base_delay_samples == 0.5
    monkeypatch.setattr(cl, "_plant_substep", lambda *a, **k: None)
    with pytest.raises(cl.DelayNotModelled, match="computation delay of 0.5 samples could "
                                                  "not be modelled"):
        cl.linearise_loop(wang, dd, "pid")
    rows, _ = cl.closed_loop_checks(wang, dd, ("pid",), runs=False)
    (row,) = rows
    assert not row.passed and "computation delay modelled" in row.name
    # without a delay the same loop is judged as before such a substep existed (the
    # continuous delay margin)
    lin = cl.linearise_loop(wang, design, "pid")
    assert lin.plant_substep is None and lin.base_delay_samples == 0


# --------------------------------------------------------------------------- perturbed runs


def test_one_more_sample_on_a_delayed_graph_is_two_on_the_undelayed(wang, design):
    """An identity: with a whole sample of computation delay, "one more sample" feeds every
    substep the command before the previous one (the graph's ``du_early``), which is the
    undelayed graph with two whole samples of delay (``du_star`` and two memories); a gain
    on the delayed graph is the gain with one sample on the undelayed one. The PID does not
    know the delay, so the controllers are the same: equal to the last bit (asserted to
    1e-15 m; measured 0.0), and the cases differ from each other (the test can fail)."""
    Ts = design.sample_time
    delayed = cl.perturbed_runs(wang, design.replace(computation_delay=Ts), "pid",
                                fractions=(0.05,), cases=(("one more", 1.0, 1),
                                                          ("gain", 1.5, 0)))
    undelayed = cl.perturbed_runs(wang, design, "pid", fractions=(0.05,),
                                  cases=(("two more", 1.0, 2), ("gain, one more", 1.5, 1)))
    for a, b in zip(delayed, undelayed, strict=True):
        assert np.max(np.abs(a.positions - b.positions)) <= 1e-15
        assert a.settling_time_s == b.settling_time_s
    assert np.max(np.abs(delayed[0].positions - delayed[1].positions)) > 1e-5


def test_perturbed_runs_without_a_delay_are_unchanged(wang, design):
    """The default cases on the undelayed graph: one more sample of delay is the previous
    command (a manual rollout of the step function with ``du_star = u_{k-1} - u_k``)."""
    (run_,) = cl.perturbed_runs(wang, design, "pid", fractions=(0.05,),
                                cases=(("one more sample of delay", 1.0, 1),))
    step, _ = cl.loop_step(wang, design, "pid", 0.05 * wang.cylinder.stroke)
    prep = run.prepare(wang, "pid", 0.05 * wang.cylinder.stroke, duration=run_.duration_s,
                       design=design)
    x, u_prev = prep.xc0.copy(), prep.xc0[graph.IDX["previous_u_star"]]
    pos = [x[0]]
    for k in range(prep.ref.shape[0] - 1):
        args = dict(xc=x, ref=prep.ref[k], F_L=prep.F_L[k], noise=0.0, p=prep.p,
                    gains=prep.gains, cm=prep.cm, aux=prep.aux)
        u = float(step(**args, du_star=0.0)["out"][graph.OUT["u_star"]])
        x = np.asarray(step(**args, du_star=u_prev - u)["xc_next"]).ravel()
        u_prev = u
        pos.append(x[0])
    assert np.max(np.abs(np.array(pos) - run_.positions)) < 1e-12


@pytest.mark.parametrize("delay", [0.5, -1, True])
def test_a_perturbed_case_needs_whole_samples_of_delay(wang, design, delay):
    with pytest.raises(ParameterError, match="whole number of samples"):
        cl.perturbed_runs(wang, design, "pid", fractions=(0.05,),
                          cases=(("bad", 1.0, delay),))


def test_a_batch_runs_the_delayed_graph(wang, design):
    """The batch rollout (CasADi's VM, :class:`eha_design.sim.backend.VmRollout`, rebuilt from
    the structure) gets the delay: run 0 of a gain batch is the single run (same graph, same
    VM arithmetic: 1e-15 m)."""
    dd = design.replace(computation_delay=0.5 * design.sample_time)
    single = run.simulate(wang, "pid", 0.01, duration=0.1, design=dd, backend="casadi")
    g = run.gain_vector(dd, "pid")
    batch = run.simulate_batch(wang, "pid", 0.01, duration=0.1, design=dd, backend="casadi",
                               gains=np.stack([g, g]))
    assert np.max(np.abs(batch[0].x - single.x)) <= 1e-15
    none = run.simulate(wang, "pid", 0.01, duration=0.1, design=design, backend="casadi")
    assert np.max(np.abs(none.x - single.x)) > 20e-6

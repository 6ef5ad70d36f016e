"""The optimiser of the cascade law (the default design, issue 11): gradient, loop rows, result.

Cheap by construction: one model (wang2021, whose NLP needs 5 RK4 substeps), one or two short
steps, CasADi's virtual machine (no C compilation), few IPOPT iterations. The full problem on
every model is measured by ``benchmarks/bench_optimise.py``, not here.
"""

import json
import math

import numpy as np
import pytest

from eha_design.cli import main
from eha_design.design import load_design
from eha_design.optimise import OptimiseConfig
from eha_design.optimise.cascade import CascadeProblem, _loop_values, loop_response
from eha_design.params import load_model
from eha_design.simulate import simulate
from eha_design.tuning.defaults import paper_design
from eha_design.tuning.resolve import design_for

#: One 5 %-of-stroke step (5 mm) over 0.2 s: inside the boundary layer (a quarter of the
#: stroke) and off the drive limits, so the rolled graph is smooth at the start.
SMOOTH = dict(step_fractions=(0.05,), horizon=0.2)


@pytest.fixture(scope="module")
def model():
    return load_model("wang2021")


@pytest.fixture(scope="module")
def design(model):
    return design_for(model)


@pytest.fixture(scope="module")
def problem(model, design):
    return CascadeProblem(model, OptimiseConfig(**SMOOTH), design)


def test_default_design_optimises_the_cascade_law(model, design):
    from eha_design.optimise.solve import _law

    assert design.law == "cascade"
    assert _law(OptimiseConfig(), design) == "cascade"
    assert _law(OptimiseConfig(), paper_design(model)) == "continuous"
    assert OptimiseConfig(law="cascade").variables[-1] == "move_weight"


def test_start_is_exactly_the_default_design(problem, design):
    # the NLP's gain vector at the start is what simulate() feeds the graph for the design
    from eha_design.sim.run import prepare

    p = prepare(problem.model, "dvsmc", 0.005, 0.2, design, n_sub=problem.n_sub)
    # (1e-14: omega_n goes through the log scaling and back, one rounding each way)
    np.testing.assert_allclose(problem.full_gains(problem.start()), p.gains, rtol=1e-14,
                               atol=0)


def test_ad_gradient_matches_finite_differences_of_the_same_cost(problem):
    # Central differences of the same compiled cost (eval_theta) at a point off the start (so
    # no variable sits on a bound); h = 1e-6 in the scaled variables: truncation O(h^2 f''')
    # ~1e-12, round-off ~eps f / h ~ 1e-11, against gradient entries of 1e-4..1e-1.
    u = np.clip(problem.start() + 0.02, 0.05, 0.95)
    f, g = (np.asarray(v, dtype=float).ravel() for v in problem.grad_theta(u, problem.P))
    h = 1e-6
    fd = np.array([(float(problem.eval_theta(u + h * e, problem.P)[0])
                    - float(problem.eval_theta(u - h * e, problem.P)[0])) / (2 * h)
                   for e in np.eye(len(u))])
    assert f[0] == pytest.approx(float(problem.eval_theta(u, problem.P)[0]), rel=1e-14)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-8 * np.max(np.abs(fd)))
    assert np.max(np.abs(g)) > 1e-4  # the cost does depend on the gains


def test_loop_rows_agree_with_two_independent_linearisations(model, design, problem):
    # Ms of the NLP's loop rows (frequency data of the ZOH cascade and the law's Jacobian)
    # against (1) cascade_design.loop_analysis (the same model as one state-space matrix,
    # margins_from_loop's refined peak; wang2021's lies at Nyquist, a point of both grids) and
    # (2) the closed-loop check (the whole RK4 graph linearised at its equilibrium,
    # golden-section peak search): 1e-6 and 2 % (RK4 vs exact ZOH, grids).
    from eha_design.controller.cascade_design import loop_analysis
    from eha_design.verify.closed_loop import linearise_loop, loop_margins

    ms = problem.loop_values(problem.start())
    la = loop_analysis(model, model, design, "dvsmc")
    mg = loop_margins(linearise_loop(model, design, "dvsmc"))
    assert ms[0] == pytest.approx(la.ms, rel=1e-6)
    assert ms[0] == pytest.approx(mg.ms, rel=0.02)
    # The delayed-loop rows: a plant-input delay equal to the check's delay margin puts the
    # rotated Nyquist curve on -1, so |S| there must blow up, and not with half of it.
    dm = mg.continuous_delay_margin_s / mg.sample_time  # the continuous number, by definition
    data = problem.base_gains[slice(*problem._data_slice)]
    from eha_design.controller import laws
    from eha_design.optimise.cascade import _law_jacobian

    w = np.linspace(1e-3, math.pi, 20000)  # fine: the peak at the margin is narrow
    L = loop_response(model, design, "dvsmc", data, w)
    b = design.dvsmc
    uy, ux, uu, *_ = (np.asarray(v, dtype=float) for v in _law_jacobian(
        "dvsmc", b.reaching, design.cascade.horizon, design.sample_time, True)(
        1e-9 * model.cylinder.stroke, data, [getattr(b, str(s)) for s in laws.GAINS["dvsmc"]],
        design.cascade.move_weight, design.speed_loop.kp))
    s0, s_half, s_dm = (float(np.max(v)) for v in _loop_values(
        uy.ravel(), ux.ravel(), float(uu.ravel()[0]), L, (0.0, 0.5 * dm, 0.999 * dm), w))
    assert s0 == pytest.approx(la.ms, rel=1e-3)
    assert s_half < 3 * s0 and s_dm > 50 * s0


@pytest.fixture(scope="module")
def cli_result(tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("opt") / "cascade.toml"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["optimise", "wang2021", "--scenarios", "15%", "--horizon", "0.25",
                     "--starts", "1", "--max-iter", "15", "--no-compile", "--json", "--quiet",
                     "--write", str(out)])
    return code, out, json.loads(buf.getvalue())


def _cost(model, design, target, duration, itae_time=None):
    """ITAE / (S T^2/2) + overshoot / S of a step from rest at 0, by hand from simulate()
    (the optimiser's formula, written again here: rectangle rule over samples 1..K; ``T`` the
    run's length, or ``itae_time`` [s])."""
    res = simulate(model, "dvsmc", target, duration, design)
    K = int(round(duration / design.sample_time))
    x = res.x[1:K + 1]
    t = design.sample_time * np.arange(1, K + 1)
    T = K * design.sample_time if itae_time is None else itae_time
    itae = design.sample_time * np.sum(t * np.abs(x - target)) / (target * T**2 / 2)
    return itae + max(0.0, float(np.max(x - target)) / target), res


def test_cli_result_is_written_beats_the_default_and_its_cost_is_reproduced(
        model, design, cli_result):
    code, out, d = cli_result
    assert code == 0 and d["ok"] and d["failures"] == [] and out.exists()
    assert d["scenario"]["law"] == "cascade" and d["scenario"]["steps_m"] == [
        pytest.approx(0.015)]
    written = load_design(out)
    assert written.law == "cascade"
    assert written.dvsmc.omega_n == pytest.approx(d["gains_after"]["omega_n"])
    assert written.cascade.disturbance_rate == pytest.approx(d["gains_after"]["disturbance_rate"])
    # the written design, re-simulated here, has exactly the reported true cost (1e-9: the
    # same samples summed in another order; the ITAE normalised over the re-check's 3 x
    # 0.25 s, as the cascade optimiser states)
    after, _ = _cost(model, written, 0.015, 0.25, itae_time=0.75)
    before, _ = _cost(model, design, 0.015, 0.25, itae_time=0.75)
    assert after == pytest.approx(d["cost_after"]["true"], rel=1e-9)
    assert before == pytest.approx(d["cost_before"]["true"], rel=1e-9)
    # and it beats the default over 3x the horizon (the re-check's own numbers and ours)
    a3, res = _cost(model, written, 0.015, 0.75)
    b3, _ = _cost(model, design, 0.015, 0.75)
    assert a3 < b3
    assert d["recheck_after"]["objective"] == pytest.approx(a3, rel=1e-9)
    assert abs(res.x[-1] - 0.015) < 0.01 * 0.015
    # the closed-loop check passes on it (wang2021's default design passes it too)
    assert d["checks"]["passed"], d["checks"]["failed"]


def test_unbeatable_start_is_reported_failed_and_not_written(tmp_path, capsys):
    # Only omega_n may move, within [omega_n0/4, omega_n0/3.9]: every design in that box is a
    # surface about 4x slower than the default's, so none can beat it (truth by simulation
    # below). The optimiser must say so in one line, exit 1 and write nothing.
    m = load_model("wang2021")
    d0 = design_for(m)
    wn = d0.dvsmc.omega_n
    out = tmp_path / "never.toml"
    fixes = [a for n in ("xi_min", "xi_max", "delta", "epsilon", "phi", "move_weight")
             for a in ("--fix", n)]
    code = main(["optimise", "wang2021", "--scenarios", "15%", "--horizon", "0.25",
                 "--starts", "1", "--max-iter", "5", "--no-compile", "--json", "--quiet",
                 "--bound", f"omega_n={wn / 4}:{wn / 3.9}", *fixes, "--write", str(out)])
    cap = capsys.readouterr()
    d = json.loads(cap.out)
    assert code == 1 and not out.exists() and d["ok"] is False and d["failures"]
    err = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(err) == 1 and "FAILED" in err[0] and "was not written" in err[0]
    slow = d0.replace(dvsmc=d0.dvsmc.__class__(**{**d0.dvsmc.to_dict(), "omega_n": wn / 3.9}))
    assert _cost(m, slow, 0.015, 0.75)[0] > _cost(m, d0, 0.015, 0.75)[0]


def test_kalman_row_allows_no_more_than_the_check_when_the_start_passes(model, design, problem):
    """The NLP bounds omega_n by the slowest Kalman error rate (the design check's rule
    ``slowest >= KALMAN_MIN_RATE_FRACTION omega_n``). Where the start meets that rule, the
    NLP's bound must not exceed the check's, whatever the margin: the default designs put the
    rate at omega_n itself (kd = 1), and a relief of the rows' slack let the press's optimum miss
    the check by 0.1 %."""
    from eha_design.optimise.cascade import ROW_SLACK
    from eha_design.verify.checks import KALMAN_MIN_RATE_FRACTION

    slowest = problem._slowest_rate(problem.rate)
    omega_n = design.dvsmc.omega_n
    assert KALMAN_MIN_RATE_FRACTION * omega_n <= slowest  # the start passes the check
    # the NLP's largest admissible omega_n (row <= 1 - ROW_SLACK) against the check's
    nlp_max = slowest * problem._kalman_relief * (1 - ROW_SLACK) / KALMAN_MIN_RATE_FRACTION
    assert nlp_max <= slowest / KALMAN_MIN_RATE_FRACTION

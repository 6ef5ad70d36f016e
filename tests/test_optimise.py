"""Gain optimisation (issue 7): configuration, cost pieces, AD gradient, optimised vs default.

The optimisation tests use one 15 mm step over 0.3 s and few IPOPT iterations (the default
problem is measured in benchmarks/bench_optimise.py, not here); both optimisation tests share
that structure, so the compiled NLP is built once per cache.
"""

import dataclasses
import json
import math
import warnings

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from eha_design import metrics, observer
from eha_design.cli import main
from eha_design.design import ObserverGains, load_design
from eha_design.errors import DesignError, ParameterError
from eha_design.optimise import OptimiseConfig, config_from_dict, load_config, optimise
from eha_design.optimise.config import config_for
from eha_design.optimise.problem import (
    ExactOps,
    Problem,
    SmoothOps,
    eso_gain_expressions,
    eso_hurwitz_conditions,
    run_terms,
)
from eha_design.params import load_model
from eha_design.simulate import EndStopWarning, gain_vector, model_coefficients, simulate
from eha_design.tuning.defaults import paper_design
from eha_design.tuning.resolve import design_for

#: The short problem of the optimisation tests: one 15 mm step under the 5 kN load, 0.3 s.
SHORT = dict(steps=(0.015,), horizon=0.3, starts=1, max_iter=25)


@pytest.fixture(scope="module")
def model():
    return load_model("wang2021")


@pytest.fixture(scope="module")
def design(model):
    # the optimiser tunes the paper's laws (continuous, ESO): its start is the paper design
    return paper_design(model)


# --------------------------------------------------------------------------- configuration


def test_defaults_are_stroke_relative_scenarios():
    cfg = OptimiseConfig()
    assert cfg.steps is None and cfg.horizon is None and cfg.n_sub is None
    assert cfg.step_fractions == (0.05, 0.15, 0.5)
    # the default design's law is the cascade law; the paper laws name their own variables
    assert cfg.variables == ("omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi",
                             "move_weight")
    assert cfg.replace(law="continuous").variables == ("omega_n", "xi_min", "xi_max", "delta",
                                                       "epsilon", "phi", "omega0")
    assert cfg.bound("delta") == (1e2, 1e8)


@pytest.mark.parametrize("stroke", [0.06, 0.1, 0.5])
def test_scenarios_scale_with_the_stroke(model, design, stroke):
    # Truth by hand: steps = (5, 15, 50) % of the stroke; horizon = travel of the largest step
    # at the rated speed (0.3 m/s) + 12 / omega_n (20 rad/s), rounded up to 5 ms samples.
    m = model.with_values({"cylinder.stroke": stroke})
    pr = Problem(m, OptimiseConfig(starts=1), design)
    np.testing.assert_allclose(pr.steps, [0.05 * stroke, 0.15 * stroke, 0.5 * stroke],
                               rtol=1e-12)
    T = 0.5 * stroke / 0.3 + 12 / 20.0
    assert T <= pr.horizon < T + 0.005 and [r.duration for r in pr.runs] == [pr.horizon] * 3
    assert [r.target for r in pr.runs] == list(pr.steps)
    # The paper's absolute steps stay available explicitly.
    paper = Problem(m, OptimiseConfig(steps=(0.005, 0.015, 0.05), horizon=0.6, starts=1),
                    design)
    assert paper.steps == (0.005, 0.015, 0.05) and paper.horizon == 0.6


def test_toml_section_is_read_and_cli_style_overrides_merge(tmp_path):
    f = tmp_path / "opt.toml"
    f.write_text("[optimise]\nsteps = [0.01, 0.02]\nhorizon = 0.5\n"
                 "[optimise.weights]\novershoot = 4.0\n"
                 "[optimise.bounds]\nomega0 = [20.0, 90.0]\n"
                 "[optimise.robust]\nmode = \"mean\"\nmass = 0.1\n")
    cfg = load_config(f)
    assert cfg.steps == (0.01, 0.02) and cfg.horizon == 0.5
    assert cfg.weights.overshoot == 4.0 and cfg.weights.itae == 1.0
    assert cfg.bound("omega0") == (20.0, 90.0)
    assert cfg.robust.mode == "mean" and cfg.robust.ranges == {"load.mass": 0.1}
    cfg2 = cfg.replace(weights={"effort": 0.5}, bounds={"phi": (0.01, 1.0)})
    assert (cfg2.weights.overshoot, cfg2.weights.effort) == (4.0, 0.5)
    assert cfg2.bound("omega0") == (20.0, 90.0) and cfg2.bound("phi") == (0.01, 1.0)


def test_model_file_section_is_used(model):
    m = dataclasses.replace(model, extra={"optimise": {"steps": [0.02]}})
    assert config_for(m).steps == (0.02,)


@pytest.mark.parametrize("data, match", [
    ({"stepz": [0.01]}, r"unknown key optimise\.stepz"),
    ({"weights": {"itea": 1.0}}, r"unknown key optimise\.weights\.itea"),
    ({"weights": {"itae": -1.0}}, r"optimise\.weights\.itae must be >= 0"),
    ({"weights": {"itae": "1"}}, r"optimise\.weights\.itae must be a number"),
    ({"bounds": {"omega0": [100.0, 10.0]}}, r"optimise\.bounds\.omega0 must have low < high"),
    ({"bounds": {"delta": [0.0, 1e6]}}, r"optimise\.bounds\.delta low must be > 0"),
    ({"bounds": {"xi_min": [-0.1, 1.0]}}, r"optimise\.bounds\.xi_min low must be >= 0"),
    ({"bounds": {"omega0": 5.0}}, r"optimise\.bounds\.omega0 must be \[low, high\]"),
    ({"bounds": {"gamma": [1.0, 2.0]}}, r"optimise\.bounds key must be one of"),
    ({"steps": []}, r"needs at least one scenario"),
    ({"steps": [0.0]}, r"optimise\.steps must be non-zero"),
    ({"step_fractions": [1.5]}, r"optimise\.step_fractions must lie in \[-1, 1\]"),
    ({"step_fractions": []}, r"needs at least one scenario"),
    ({"n_sub": 0}, r"optimise\.n_sub must be an integer >= 1"),
    ({"steps": 0.01}, r"optimise\.steps must be a list"),
    ({"horizon": 0.0}, r"optimise\.horizon must be > 0"),
    ({"starts": 0}, r"optimise\.starts must be an integer >= 1"),
    ({"controller": "pid"}, r"optimise\.controller must be one of"),
    ({"baseline": "genetic"}, r"optimise\.baseline must be one of"),
    ({"fix": ["omega_n", "xi_min", "xi_max", "delta", "epsilon", "phi", "omega0"]},
     r"optimise\.fix holds every decision variable"),
    ({"fix": ["gamma"]}, r"optimise\.fix\[\] must be one of"),
    ({"limits": {"margin": 1.5}}, r"optimise\.limits\.margin must be <= 1"),
    ({"limits": {"aggregate": "max"}}, r"optimise\.limits\.aggregate must be one of"),
    ({"stability": {"max_reaching_Ts": 2.0}}, r"optimise\.stability\.max_reaching_Ts must be < 2"),
    ({"sine": {"amplitude": 0.01}}, r"optimise\.sine: .*frequency_hz"),
    ({"sine": {"amplitude": -0.01, "frequency_hz": 1.0}}, r"optimise\.sine\.amplitude must be > 0"),
    ({"robust": {"stiffnes": 0.1}}, r"unknown key optimise\.robust\.stiffnes"),
    ({"robust": {"mass": 1.5}}, r"optimise\.robust\.load\.mass must be a relative range < 1"),
    ({"robust": {"mode": "best"}}, r"optimise\.robust\.mode must be one of"),
    ({"robust": {"enabled": "yes"}}, r"optimise\.robust\.enabled must be true or false"),
    ({"eso_placement": "poles"}, r"optimise\.eso_placement must be one of"),
])
def test_bad_configuration_names_the_key(data, match):
    with pytest.raises(ParameterError, match=match):
        config_from_dict(data)


def test_bad_config_files_are_named(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[optimise\nsteps = 1")
    with pytest.raises(ParameterError, match="bad.toml: malformed TOML"):
        load_config(bad)
    none = tmp_path / "none.toml"
    none.write_text("[design]\nsample_time = 0.005\n")
    with pytest.raises(ParameterError, match=r"none.toml: no \[optimise\] section"):
        load_config(none)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[optimise.weights]\novershoot = -2.0\n")
    with pytest.raises(ParameterError, match=r"wrong.toml: optimise\.weights\.overshoot"):
        load_config(wrong)


def test_scenario_outside_the_stroke_is_rejected(model, design):
    with pytest.raises(ParameterError, match=r"step 0.2 m from x0 = 0.0 m leaves the stroke"):
        Problem(model, OptimiseConfig(steps=(0.2,), horizon=0.1), design)


def test_sign_reaching_law_is_refused(model, design):
    d = design.replace(dvsmc=design.dvsmc.__class__(**{**design.dvsmc.to_dict(),
                                                       "reaching": "sign"}))
    with pytest.raises(DesignError, match="reaching = 'sign' is discontinuous"):
        Problem(model, OptimiseConfig(**SHORT), d)


# --------------------------------------------------------------------------- cost pieces


def test_smooth_aggregates_bracket_the_exact_ones():
    # Bounds by hand: 0 <= |e| - (sqrt(e^2 + d^2) - d) <= d, and the KS aggregate of
    # (0, y_1..y_K) lies in [max(0, max y), max(0, max y) + ln(K + 1)/rho].
    rng = np.random.default_rng(3)
    ops = SmoothOps(abs_eps=1e-2, rho=50.0)
    for _ in range(5):
        y = rng.normal(0.0, 0.05, 40)
        ks = float(ops.pos_max(ca.DM(y).T))
        lo = max(0.0, y.max())
        assert lo - 1e-12 <= ks <= lo + math.log(41) / 50.0 + 1e-12
        sa = np.asarray(ops.abs(ca.DM(y).T, 1.0)).ravel()
        assert np.all(sa <= np.abs(y) + 1e-15) and np.all(np.abs(y) - sa <= 1e-2 + 1e-15)


def test_itae_term_matches_the_first_order_closed_form():
    # x = S (1 - exp(-t/tau)): ITAE = int_0^T t S exp(-t/tau) dt
    #      = S tau^2 (1 - exp(-T/tau) (1 + T/tau)); the term divides it by S T^2 / 2.
    # The rectangle rule at Ts = 1 ms differs by O(Ts/tau) = 1 %: rtol 2e-2.
    S, tau, Ts, K = 0.015, 0.1, 1e-3, 600
    t = Ts * np.arange(1, K + 1)
    x = S * (1 - np.exp(-t / tau))
    T = K * Ts
    exact = S * tau**2 * (1 - math.exp(-T / tau) * (1 + T / tau)) / (S * T**2 / 2)
    terms = run_terms("step", x, None, np.full(K, 135.0), Ts=Ts, size=S, target=S,
                      direction=1.0, bus=270.0, ops=ExactOps)
    np.testing.assert_allclose(terms[0], exact, rtol=2e-2)
    assert terms[1] == 0.0  # a first-order response never overshoots
    np.testing.assert_allclose(terms[2], 0.25, rtol=1e-12)  # (135/270)^2, constant U


def test_overshoot_term_is_the_relative_peak():
    t = np.linspace(0.005, 1.0, 200)
    x = 0.05 * (1 - np.exp(-t / 0.05) * np.cos(20 * t))  # damped: peaks above 0.05
    terms = run_terms("step", x, None, np.zeros(200), Ts=0.005, size=0.05, target=0.05,
                      direction=1.0, bus=270.0, ops=ExactOps)
    peak, _ = metrics.overshoot(t, x, 0.0, 0.05)  # independent: the metrics module
    np.testing.assert_allclose(terms[1], peak / 0.05, rtol=1e-12)


# --------------------------------------------------------------------------- gains and ESO


def test_start_is_exactly_the_simulated_design(model, design):
    # The optimiser's gain mapping at the design's point must be the engine's gain vector,
    # else "cost before" would not be the design's cost.
    pr = Problem(model, OptimiseConfig(**SHORT), design)
    g = pr.full_gains(pr.start())
    np.testing.assert_allclose(g, gain_vector(design, "dvsmc", model_coefficients(model)),
                               rtol=1e-12)


def test_error_placement_puts_every_eso_pole_at_minus_omega0(model):
    # Independent check: numpy roots of det(sI - F) with the derived gains.
    cm = model_coefficients(model)
    subs = {observer.omega0: 70.0, **dict(zip(observer.MODEL_COEFFS, cm, strict=True))}
    for variant in ("model", "integrator"):
        L = [float(e.subs(subs)) for e in eso_gain_expressions(variant, "error")]
        F = observer.error_matrix_numeric(variant, cm, L)
        np.testing.assert_allclose(np.linalg.eigvals(F).real, -70.0, rtol=2e-3)


def test_base_placement_is_the_design_files_convention():
    L = [float(e.subs(observer.omega0, 30.0)) for e in eso_gain_expressions("model", "base")]
    np.testing.assert_allclose(L, ObserverGains(omega0=30.0).scaled_gains(), rtol=1e-15)


def test_eso_hurwitz_rows_agree_with_the_routh_verdict(model):
    # The NLP's ESO rows are the Routh-Hurwitz conditions; at every omega0 where they are all
    # positive the error matrix must have all eigenvalues in the open left half-plane.
    cm = model_coefficients(model)
    for variant, mode in (("model", "base"), ("model", "error"), ("integrator", "base")):
        conds = eso_hurwitz_conditions(variant, mode)
        for w0 in (10.0, 40.0, 150.0):
            subs = {observer.omega0: w0, **dict(zip(observer.MODEL_COEFFS, cm, strict=True))}
            ok = all(float(sp.sympify(e).subs(subs)) > 0 for _, e, _ in conds)
            L = [float(e.subs(subs)) for e in eso_gain_expressions(variant, mode)]
            stable = np.linalg.eigvals(observer.error_matrix_numeric(variant, cm, L)).real.max() < 0
            assert ok == stable


# --------------------------------------------------------------------------- AD gradient


def test_ad_gradient_agrees_with_finite_differences(model, design):
    # IPOPT's objective gradient (nlp_grad_f of the solver, CasADi AD through the rollout)
    # against central differences of the same objective at seeded random interior points.
    # Step h = 1e-6 in the scaled variables (bounds mapped to [0, 1]): the truncation error
    # O(h^2 f''') and the rounding error O(1e-16 f / h) are both below 1e-8 on this cost;
    # the closed loop is piecewise smooth (sat, clips), so a kink inside the stencil would
    # break agreement -- at these seeded points none is. Tolerance: 1e-5 of the gradient norm.
    pr = Problem(model, OptimiseConfig(steps=(0.015,), horizon=0.3), design)
    solver = ca.nlpsol("s", "ipopt", pr.nlp, {"ipopt.hessian_approximation": "limited-memory",
                                                 "ipopt.print_level": 0, "print_time": False})
    grad_f = solver.get_function("nlp_grad_f")
    f = solver.get_function("nlp_f")
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(3):
        u = rng.uniform(0.2, 0.8, len(pr.names))
        _, g = grad_f(u, pr.P)
        g = np.asarray(g).ravel()
        fd = np.empty_like(g)
        for k in range(len(u)):
            e = np.zeros_like(u)
            e[k] = h
            fd[k] = (float(f(u + e, pr.P)) - float(f(u - e, pr.P))) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=0, atol=1e-5 * np.linalg.norm(fd))


# --------------------------------------------------------------------------- optimisation


@pytest.fixture(scope="module")
def result(model, design):
    return optimise(model, OptimiseConfig(**SHORT), design)


def test_optimised_design_beats_the_default_on_the_true_loop(model, design, result):
    # Re-simulate both designs here with simulate() (compiled C, 10 substeps, nothing
    # smoothed) and score them with the metrics module's trapezoidal ITAE and overshoot: an
    # implementation independent of the optimiser's cost code.
    def score(d):
        res = simulate(model, "dvsmc", 0.015, 0.3, d)
        t, x = res.time, res.x
        itae = metrics.itae(t, x, np.full_like(x, 0.015)) / (0.015 * 0.3**2 / 2)
        ov = metrics.overshoot(t, x, 0.0, 0.015)[0] / 0.015
        return itae + ov, res

    before, _ = score(design)
    after, res = score(result.design_after)
    assert after < 0.5 * before  # measured: a factor of about 4
    # The optimiser's own true-loop numbers say the same.
    assert result.improved and result.true_after.objective < result.true_before.objective


def test_optimised_design_respects_every_limit_on_the_true_loop(model, result):
    with warnings.catch_warnings():
        warnings.simplefilter("error", EndStopWarning)  # leaving the stroke fails the test
        res = simulate(model, "dvsmc", 0.015, 0.3, result.design_after)
    assert not res.flags["voltage_saturated"].any()
    assert not res.flags["current_limited"].any()
    assert np.max(np.abs(res.i)) <= model.motor.current_limit
    assert np.max(np.abs(res.dp)) <= model.ratings.pressure
    assert result.true_after.violations == []
    # A required check may fail only where the default design fails it too (the optimiser is
    # not asked to repair it: today the closed-loop Ms of the default design), never the
    # loop's stability.
    from eha_design.verify.checks import check_design

    failed = {c.name for c in result.checks if c.required and not c.passed}
    default = check_design(model, result.design_before, controllers=("dvsmc",))
    assert failed <= {c.name for c in default if c.required and not c.passed}
    assert not [n for n in failed if "spectral radius" in n] and result.passed


def test_result_json_has_gains_costs_and_scenarios(result):
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert set(d["gains_after"]) == set(OptimiseConfig(law="continuous").variables)
    assert d["cost_after"]["true"] < d["cost_before"]["true"]
    (s,) = d["scenarios"]
    for key in ("overshoot_m", "settling_time_s"):
        assert key in s["before"] and key in s["after"]
    sm = d["smoothing"]
    assert sm["true_loop_exact_cost"] == d["cost_after"]["true"]


def test_written_design_is_accepted_by_simulate(tmp_path, model, result):
    path = result.design_after.write(tmp_path / "opt.toml")
    back = load_design(path)
    assert back.dvsmc == result.design_after.dvsmc
    assert back.observer == result.design_after.observer
    res = simulate(model, "dvsmc", 0.015, 0.3, back)
    np.testing.assert_allclose(res.x[-1], 0.015, atol=1e-3)


def test_cli_json_and_write(tmp_path, capsys):
    out = tmp_path / "cli.toml"
    code = main(["optimise", "wang2021", "--law", "continuous", "--scenarios", "0.015",
                 "--horizon", "0.3", "--starts", "1", "--max-iter", "25", "--json", "--quiet",
                 "--write", str(out)])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] and d["failures"] == []
    assert d["improved"] and d["cost_after"]["true"] < d["cost_before"]["true"]
    assert load_design(out).dvsmc.omega_n == pytest.approx(d["gains_after"]["omega_n"])


def test_cli_json_succeeds_on_a_very_different_model(capsys):
    # compact_eha: 60 mm stroke, 50 kg, 2 kN, a 778 rad/s hydraulic mode (wang2021: 0.1 m,
    # 243 kg, 5 kN, 192 rad/s). One 15 %-of-stroke step (9 mm), the derived horizon
    # 0.009 m / 0.2 m/s + 12 / (20 rad/s) = 0.645 s. Truth beside the optimiser's own
    # verdict: both designs re-simulated here over the 3x horizon and scored with the
    # metrics module's ITAE and overshoot.
    # Two starts: the first (from the default design) ends with a loop whose linearisation
    # is slightly unstable (spectral radius 1.004, a 50 Hz mode), which the closed-loop check
    # rejects; the second passes.
    code = main(["optimise", "compact_eha", "--law", "continuous", "--scenarios", "15%",
                 "--starts", "2",
                 "--max-iter", "25", "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["ok"] and d["failures"] == []
    assert d["scenario"]["steps_m"] == [pytest.approx(0.009)]
    assert d["scenario"]["horizon_s"] == pytest.approx(0.645)
    T = d["recheck_after"]["duration_s"]
    assert T == pytest.approx(3 * 0.645)
    m = load_model("compact_eha")
    from eha_design.controller.design import design_from_dict

    def score(des):
        res = simulate(m, "dvsmc", 0.009, T, des)
        ref = np.full_like(res.x, 0.009)
        return (metrics.itae(res.time, res.x, ref) / (0.009 * T**2 / 2)
                + metrics.overshoot(res.time, res.x, 0.0, 0.009)[0] / 0.009), res

    # the optimiser tunes the paper laws from the paper design (the default cascade law is
    # not what it optimises): it must beat its own start
    before, _ = score(paper_design(m))
    after, res = score(design_from_dict(d["design"], paper_design(m)))
    assert after < before
    assert metrics.settling_time_last_entry(res.time, res.x, 0.009, 0.01, 0.009) < T


def test_impossible_configuration_is_reported_failed_and_not_written(tmp_path, capsys):
    # 40 kN on wang2021: holding it needs FL/A = 40e3 / 1.134e-3 = 35 MPa, over three times
    # the rated 11 MPa, so no gain can meet the pressure limit (by hand).
    out = tmp_path / "never.toml"
    code = main(["optimise", "wang2021", "--law", "continuous", "--scenarios", "0.015",
                 "--horizon", "0.3", "--starts", "1", "--max-iter", "25", "--load", "40000",
                 "--json", "--quiet", "--write", str(out)])
    cap = capsys.readouterr()
    d = json.loads(cap.out)
    assert code == 1 and not out.exists()
    assert d["ok"] is False and "no IPOPT start reached a feasible point" in d["failures"][0]
    assert "FAILED" in cap.err and "was not written" in cap.err


def test_recheck_fails_a_design_that_does_not_settle(model, design):
    # omega_n = 0.5 rad/s: the surface's time constant is 2 s, so a 15 mm step cannot settle
    # within 3 x 0.3 s; the re-check must say so and _verdict must refuse it. Independent
    # truth: the metrics module on a plain simulate() of the same design.
    from eha_design.optimise.solve import _verdict, recheck, resimulate

    pr = Problem(model, OptimiseConfig(**SHORT), design)
    slow = design.replace(dvsmc=design.dvsmc.__class__(**{**design.dvsmc.to_dict(),
                                                          "omega_n": 0.5}))
    rc, rc0 = recheck(pr, slow), recheck(pr, design)
    assert rc0.ok and rc.duration == pytest.approx(0.9)
    assert any("does not settle" in f for f in rc.failures)
    res = simulate(model, "dvsmc", 0.015, 0.9, slow)
    assert abs(res.x[-1] - 0.015) > 0.01 * 0.015
    why = _verdict(pr, slow, resimulate(pr, slow), rc, rc0)
    assert why and any("does not settle" in w for w in why)


@pytest.mark.parametrize("argv, match", [
    (["--bound", "omega0=5"], r"--bound: 'omega0=5' must be NAME=LOW:HIGH"),
    (["--weights", "itea=1"], r"--weights: unknown weight 'itea'"),
    (["--weights", "itae=x"], r"--weights: 'x' is not a number"),
    (["--scenarios", "sine:0.01"], r"--scenarios: 'sine:0.01' must be sine:AMPLITUDE"),
    (["--scenarios", "fast"], r"--scenarios: 'fast' is not a number"),
    (["--bound", "omega0=100:10"], r"optimise\.bounds\.omega0 must have low < high"),
])
def test_cli_bad_flags_name_the_flag(argv, match, capsys):
    assert main(["optimise", "wang2021", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eha-design optimise: error:")
    import re

    assert re.search(match, err)


def test_docstring_examples():
    import doctest

    from eha_design.cli import optimise as cli_optimise
    from eha_design.optimise import config, problem, scenarios

    for mod in (config, problem, scenarios, cli_optimise):
        assert doctest.testmod(mod, raise_on_error=False).failed == 0


def test_robust_set_is_built_from_the_stated_ranges(model, design):
    # Axes set: nominal, then each parameter at (1 -+ range) of its nominal value.
    cfg = OptimiseConfig(**SHORT).replace(robust={"enabled": True, "ranges": {
        "load.mass": 0.2, "cylinder.bulk_modulus": 0.1}})
    pr = Problem(model, cfg, design)
    got = [v.changes for v in pr.variations]
    assert got == [{}, {"load.mass": 243.0 * 0.8}, {"load.mass": 243.0 * 1.2},
                   {"cylinder.bulk_modulus": 6.86e8 * 0.9},
                   {"cylinder.bulk_modulus": 6.86e8 * 1.1}]
    assert pr.epigraph and len(pr.runs) == 5
    corners = Problem(model, cfg.replace(robust={"set": "corners"}), design)
    assert len(corners.variations) == 1 + 4


def test_robust_optimum_respects_the_limits_on_every_plant(model, design):
    cfg = OptimiseConfig(**SHORT).replace(robust={"enabled": True, "ranges": {"load.mass": 0.3},
                                                  "starts": 1})
    res = optimise(model, cfg, design)
    assert [v["label"] for v in res.variations] == ["nominal", "mass -30%", "mass +30%"]
    assert res.true_after.ok and len(res.true_after.J) == 3
    # The trade-off reports the worst case over the set as the max of the per-plant costs.
    t = res.tradeoff["robust optimum"]
    assert t["worst"] == max(res.true_after.J) and t["limits_ok"]
    assert set(res.tradeoff) == {"default design", "nominal optimum", "robust optimum"}


# --------------------------------------------------------------------------- substeps


def test_nlp_substeps_come_from_the_fastest_mode():
    # compact_eha with a 20x stiffer oil column: hydraulic mode sqrt(20) * 778 = 3478 rad/s
    # (the aerospace-EHA case where a fixed 5 substeps made IPOPT stop on NaN). The NLP's
    # count (the simulator's rule at |lambda| h <= 2) must give a finite rollout that agrees
    # with twice the substeps (RK4 error O(h^4); tolerance 1 um at the end of the run); the
    # old fixed 5 (|lambda| h = 3.6, outside RK4's stability region) must be refused.
    from eha_design.optimise.scenarios import NLP_STEP_BOUND, nlp_substeps
    from eha_design.sim import engine
    from eha_design.sim.run import continuous_eigenvalues, prepare
    from eha_design.tuning.defaults import fastest_model_mode

    m = load_model("compact_eha").with_values({"cylinder.bulk_modulus": 2.4e10})
    d = design_for(m)
    assert fastest_model_mode(m) > 3400
    lam = float(np.abs(continuous_eigenvalues(m, d)).max())
    n = nlp_substeps([m], d)
    assert d.sample_time / n * lam <= NLP_STEP_BOUND < d.sample_time / (n - 1) * lam

    def final(k):
        p = prepare(m, "dvsmc", 0.01, 0.75, d, n_sub=k)
        X, _ = engine.casadi_rollout(p.step(), p.xc0, p.ref[:150], p.F_L[:150], p.noise[:150],
                                     p.p, p.gains, p.cm, p.aux)
        return X

    assert np.isfinite(final(n)).all()
    np.testing.assert_allclose(final(n)[-1, 0], final(2 * n)[-1, 0], atol=1e-6)
    with pytest.raises(ParameterError, match=r"n_sub = 5 is unstable for RK4"):
        nlp_substeps([m], d, 5)

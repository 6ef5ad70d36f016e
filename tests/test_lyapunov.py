"""Lyapunov results (docs/equations.md §5) against hand derivations and simulation."""

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from eha_design import laws as L
from eha_design import lyapunov as ly
from eha_design.design import Design, DVSMCGains, ObserverGains, PIDGains, SMCGains
from eha_design.errors import DesignError
from eha_design.params import load_model


def _design(variant="model", **obs):
    return Design(DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=0.5,
                             phi=0.02),
                  SMCGains(omega_n=15.0, xi=0.707, epsilon=0.5, phi=0.02),
                  ObserverGains(omega0=obs.pop("omega0", 60.0), variant=variant, **obs),
                  PIDGains(kp=1e4), PIDGains(kp=0.05), PIDGains(kp=3.0))


@pytest.mark.parametrize("kind", ["smc", "dvsmc"])
@pytest.mark.parametrize("reaching", ["sign", "sat", "exponential"])
def test_vdot_under_the_exact_law(kind, reaching):
    r = ly.reaching_rate(kind, reaching)
    assert r.residual == 0
    s, eps, phi, k = L.sigma, L.epsilon, L.phi, L.k_exp
    if reaching == "sign":
        assert sp.simplify(r.Vdot - (-eps * sp.Abs(s))) == 0
        return
    f = sp.lambdify([s, eps, phi, k], r.Vdot, "math")
    g = sp.lambdify([s, eps, phi, k], r.Vdot_layer, "math")
    kk = 3.0 if reaching == "exponential" else 0.0
    for sv in np.linspace(-0.2, 0.2, 41):
        # hand: inside |sigma| <= phi: -eps sigma^2/phi - k sigma^2; outside -eps|sigma| - k s^2
        inside = -2.0 * sv**2 / 0.1 - kk * sv**2
        outside = -2.0 * abs(sv) - kk * sv**2
        assert f(sv, 2.0, 0.1, kk) == pytest.approx(inside if abs(sv) <= 0.1 else outside,
                                                    rel=1e-12, abs=1e-15)
        assert g(sv, 2.0, 0.1, kk) == pytest.approx(inside, rel=1e-12, abs=1e-15)


def test_estimation_residual_smc_matches_hand_derivation():
    ez = ly.EZ
    for variant, e1 in (("model", L.A1 * ez[0] + L.A2 * ez[1] + L.A3 * ez[2] + ez[3]),
                        ("integrator", ez[3])):
        r = ly.estimation_residual("smc", "sat", variant)
        assert sp.expand(r.E1 - e1) == 0
        assert sp.expand(r.G1 - (L.omega_n**2 * ez[1] + 2 * L.xi * L.omega_n * ez[2])) == 0
        assert sp.expand(r.sigma_error - (ez[2] + 2 * L.xi * L.omega_n * ez[1]
                                          + L.omega_n**2 * ez[0])) == 0


def test_estimation_residual_dv_matches_the_decomposition_used_by_the_bound():
    """Hand decomposition (docstring of epsilon_bound) vs the derived G1, at random points."""
    r = ly.estimation_residual("dvsmc", "sign", "model")
    ez = ly.EZ
    e, ed, edd = L.z1 - L.xd, L.z2 - L.xd1, L.z3 - L.xd2
    eh = e - ez[0]
    gam = L.gamma
    dgam = sp.diff(L.gamma(L.E0), L.E0)
    hand = (L.omega_n**2 * ez[1] + (gam(e) - gam(eh)) * edd + gam(eh) * ez[2]
            + (dgam.subs(L.E0, e) - dgam.subs(L.E0, eh)) * ed**2
            + dgam.subs(L.E0, eh) * (2 * ed * ez[1] - ez[1] ** 2))
    syms = sorted(r.G1.free_symbols | hand.free_symbols, key=str)
    f, g = (sp.lambdify(syms, x, "math") for x in (r.G1, hand))
    rng = np.random.default_rng(9)
    for _ in range(50):
        v = {s.name: rng.uniform(-1, 1) for s in syms}
        v.update(delta=10 ** rng.uniform(0, 5), omega_n=rng.uniform(5, 30))
        args = [v[s.name] for s in syms]
        np.testing.assert_allclose(f(*args), g(*args), rtol=1e-9, atol=1e-9)


def test_l1_norm_against_closed_forms_and_lower_bounds():
    assert ly.l1_norms([[-4.0]], [1.0], [[1.0]])[0] == pytest.approx(0.25, rel=1e-6)
    # e^{-t} - e^{-2t} >= 0: L1 norm = DC gain = 1/2
    F = np.array([[-1.0, 0.0], [0.0, -2.0]])
    assert ly.l1_norms(F, [1.0, 1.0], [[1.0, -1.0]])[0] == pytest.approx(0.5, rel=1e-6)
    # Oscillatory: L1 >= H-infinity norm >= |DC gain|
    F = np.array([[0.0, 1.0], [-100.0, -2.0]])
    l1 = ly.l1_norms(F, [0.0, 1.0], [[1.0, 0.0]])[0]
    w = np.linspace(0, 30, 3001)
    hinf = max(abs(1 / (100 - x**2 + 2j * x)) for x in w)
    assert l1 >= hinf > 0.01
    with pytest.raises(DesignError, match="F is not Hurwitz"):
        ly.l1_norms([[0.5]], [1.0], [[1.0]])


def test_error_bound_is_attained_by_the_worst_case_disturbance_rate():
    """Simulate e' = F e + b d with the bang-bang d(t) = D sign(g(T - t)) that attains the L1
    norm of the impulse response g at time T: the peak equals the bound (independent check)."""
    from eha_design.observer import error_matrix_numeric, observer_gains

    cm = [12.74, 0.0, -37009.0, -175.6]
    Lg = observer_gains(ObserverGains(omega0=60.0, variant="integrator"), cm)
    F = error_matrix_numeric("integrator", cm, Lg)
    b, c, D = np.array([0, 0, 0, 1.0]), np.array([0, 0, 1.0, 0]), 1e4
    bound = ly.l1_norms(F, b, [c])[0] * D
    T = 40 / 60.0

    def d(t):
        return D * np.sign(c @ expm(F * (T - t)) @ b)

    sol = solve_ivp(lambda t, e: F @ e + b * d(t), (0, T), np.zeros(4), method="LSODA",
                    rtol=1e-9, atol=1e-12, max_step=1e-3)
    # 1%: the bang-bang input switches at the zero crossings, resolved to max_step
    assert abs(sol.y[2, -1]) == pytest.approx(bound, rel=1e-2)


def test_epsilon_bound_model_variant_constant_load_is_zero(model):
    b = ly.epsilon_bound(model, _design("model"), "dvsmc")
    assert b.disturbance_rate == 0 and b.required == 0 and b.passed


def test_epsilon_bound_grows_linearly_with_disturbance_rate(model):
    d = _design("model")
    b1 = ly.epsilon_bound(model, d, "smc", disturbance_rate=1e3)
    b2 = ly.epsilon_bound(model, d, "smc", disturbance_rate=2e3)
    assert b2.required == pytest.approx(2 * b1.required, rel=1e-12)  # SMC: linear in D
    assert not b2.passed  # 0.5 m/s^3 cannot beat the residual of D = 2e3 m/s^4


def test_dv_bound_dominates_the_residual_along_observer_error_trajectories(model):
    """ESO errors from e' = F e + b d with random bang-bang |d| <= D (exact ZOH per 0.5 ms),
    motion sampled inside the envelope: |G1 + E1| never exceeds the bound."""
    from eha_design.observer import error_matrix_numeric, observer_gains
    from eha_design.zoh import zoh

    d = _design("model")
    D = 1e4
    b = ly.epsilon_bound(model, d, "dvsmc", disturbance_rate=D)
    env = ly.default_envelope(model)
    cm = L.model_coefficients(model)
    F = error_matrix_numeric("model", cm, observer_gains(d.observer, cm))
    Phi, Gam = zoh(F, np.array([[0.0], [0.0], [0.0], [1.0]]), 5e-4)
    r = ly.estimation_residual("dvsmc", "sign", "model")
    gains = dict(zip(L.GAINS["dvsmc"], L.gain_vector(d, "dvsmc"), strict=True))
    coeffs = dict(zip(L.MODEL_COEFFS, cm, strict=True))
    expr = (r.G1 + r.E1).subs({**gains, **coeffs})
    syms = sorted(expr.free_symbols, key=str)
    f = sp.lambdify(syms, expr, "math")
    rng = np.random.default_rng(10)
    err, dk, worst = np.zeros(4), D, 0.0
    for _ in range(4000):
        if rng.uniform() < 0.05:
            dk = -dk
        err = Phi @ err + Gam[:, 0] * dk
        ref = {L.xd: rng.uniform(0, 0.05), L.xd1: 0.0, L.xd2: 0.0}
        pt = {**ref, L.z1: ref[L.xd] + rng.normal(0, 1 / np.sqrt(3 * 1e5)),
              L.z2: rng.uniform(-1, 1) * env.velocity_error,
              L.z3: rng.uniform(-1, 1) * env.acceleration_error,
              **dict(zip(ly.EZ, err, strict=True))}
        worst = max(worst, abs(f(*(pt.get(s, 0.0) for s in syms))))
        assert np.all(np.abs(err) <= np.array(b.error_bounds) * (1 + 1e-6))
    assert 0 < worst <= b.required


def test_integrator_variant_disturbance_rate_from_the_envelope(model):
    env = ly.default_envelope(model)
    cm = L.model_coefficients(model)
    D = ly.disturbance_rate_bound(model, "integrator", env)
    # hand: h' = A1 z2 + A2 z3 + A3 z3' (constant load)
    assert D == pytest.approx(abs(cm[1]) * env.velocity + abs(cm[2]) * env.acceleration
                              + abs(cm[3]) * env.jerk, rel=1e-12)
    a = (model.cylinder.area * model.ratings.pressure + model.load.force) / model.load.mass
    assert env.acceleration == pytest.approx(a, rel=1e-12)


def test_disturbance_rate_from_a_load_ramp(model):
    k = 4 * model.cylinder.bulk_modulus / model.cylinder.volume
    # hand: fd = -(dFf + dFL)/M - k Lc (Ff + FL)/M  ->  |fd'| = k Lc |FL'|/M + |FL''|/M
    D = ly.disturbance_rate_bound(model, "model", load_rate=1e4, load_accel=2e5)
    expected = (k * model.cylinder.leakage * 1e4 + 2e5) / model.load.mass
    assert D == pytest.approx(expected, rel=1e-12)
    with pytest.raises(DesignError, match="load_rate must be a finite number >= 0"):
        ly.disturbance_rate_bound(model, "model", load_rate=-1.0)
    with pytest.raises(DesignError, match="envelope.jerk must be a finite number >= 0"):
        ly.Envelope(0.1, 0.3, 50.0, -1.0, 0.3, 50.0)


def test_unstable_observer_gives_an_infinite_bound(model):
    d = _design("integrator", l=(0.36, 6.0, 4.0, 1.0), tau=0.3)  # tau*l1 as printed
    b = ly.epsilon_bound(model, d, "smc")
    assert b.required == float("inf") and not b.passed
    assert "not Hurwitz" in b.assumptions


def test_printed_eq21_vdot_is_positive_next_to_the_surface(model):
    c = ly.printed_law_counterexample("eq21")
    s = sp.Symbol("s", real=True)
    # hand: at e = e' = 0, e'' = s: sigma' = g3 eps sign(s) + gamma(0) s
    hand = L.g3 * L.epsilon * sp.Abs(s) + L.gamma(0) * s**2
    assert sp.simplify(c.Vdot - hand) == 0
    vals = {L.g3: L.model_coefficients(model)[0], L.epsilon: 0.5, L.omega_n: 15.0,
            L.xi_min: 0.3, L.xi_max: 0.7}
    for sv in (-1e-6, 1e-6, 1e-3):
        assert float(c.Vdot.subs({**vals, s: sv})) > 0
    # the derived law at the same point: V' = -eps |s| < 0
    derived = ly.reaching_rate("dvsmc", "sign").Vdot
    assert float(derived.subs({L.sigma: 1e-6, L.epsilon: 0.5})) < 0


def test_printed_eq14_vdot_positive_where_fd_is_not_compensated():
    c = ly.printed_law_counterexample("eq14")
    s = sp.Symbol("s", real=True)
    hand = -L.g3 * L.epsilon * sp.Abs(s) + L.fd * s + 4 * L.xi * L.omega_n * s**2
    assert sp.simplify(c.Vdot - hand) == 0
    v = c.Vdot.subs({L.g3: 12.74, L.epsilon: 0.5, L.fd: -3529.0, L.xi: 0.707, L.omega_n: 15.0,
                     s: -1e-6})
    assert float(v) > 0


def test_surface_lyapunov_matches_hand_derivation():
    W, Wdot = ly.surface_lyapunov("dvsmc")
    assert sp.simplify(Wdot + L.gamma(L.E0) * L.E1**2) == 0
    assert sp.simplify(W - (L.E1**2 + L.omega_n**2 * L.E0**2) / 2) == 0
    with pytest.raises(DesignError, match="law kind must be 'smc' or 'dvsmc'"):
        ly.surface_lyapunov("pid")


def test_lyapunov_row_reports_a_real_bound_from_the_model_and_the_runs():
    from eha_design.tuning.resolve import design_for
    from eha_design.verify.checks import check_design
    from eha_design.verify.lyapunov import mismatch_rate_bound

    m = load_model("compact_eha")
    d = design_for(m)
    # the controller's model is slowed (k < 1): the ESO must track the mismatch, D > 0
    D = mismatch_rate_bound(m, d, d.observer.variant)
    assert d.controller_time_scale < 1 and D > 0
    rows = {r.name: r for r in check_design(m, d, controllers=("smc",))}
    r = rows["Lyapunov (smc, model ESO): epsilon > |G1 + E1| bound"]
    assert f"D = {D:.4g} m/s^4" in r.detail and "along the verification runs" in r.detail
    assert not r.required


def test_true_reduced_states_match_finite_differences_of_a_run():
    from eha_design.sim.run import simulate
    from eha_design.verify.lyapunov import true_reduced_states

    m = load_model("wang2021")
    res = simulate(m, "dvsmc", 0.01, duration=0.5, backend="casadi")
    cm = L.model_coefficients(m)
    z = true_reduced_states(m, res, cm, "model")
    # z3 is the plant's acceleration: the central difference of the sampled velocity agrees
    # to O(Ts^2 v''') on this smooth run (5 % of the peak acceleration)
    a_fd = np.gradient(res.states[:, 1], res.time)
    k = slice(5, -5)
    assert np.max(np.abs(z[k, 2] - a_fd[k])) <= 0.05 * np.max(np.abs(z[:, 2]))
    # at rest holding the load the model ESO's disturbance is fd (constant load)
    from eha_design.plant import reduced_form

    assert z[0, 3] == pytest.approx(float(reduced_form().numeric(m)["fd"]), rel=1e-9)

"""The derived SMC / DV-SMC laws against independent truths (docs/equations.md §3).

The independent truth for "sigma' equals the reaching law" is the time derivative of sigma(t)
computed by SymPy's chain rule on functions of time (x(t), x_d(t)), with x''' replaced by the
reduced model: a different route from laws.surface_rate, which differentiates in the error
coordinates. The reaching laws are typed here by hand from docs/equations.md §3 / Eq. 13, 35.
"""

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from eha_design import laws as L
from eha_design.design import DVSMCGains, SMCGains
from eha_design.errors import DesignError

t = sp.Symbol("t", real=True)
X, R = sp.Function("x")(t), sp.Function("r")(t)


def sigma_dot_by_time(surface_sigma, control):
    """d/dt sigma(e(t), e'(t), e''(t)) along x''' = g3 u + A3 x'' + A2 x' + A1 x + fd."""
    e = X - R
    s_t = surface_sigma.subs({L.E0: e, L.E1: e.diff(t), L.E2: e.diff(t, 2)}, simultaneous=True)
    ds = s_t.diff(t)
    ds = ds.subs(X.diff(t, 3), L.g3 * control + L.A3 * X.diff(t, 2) + L.A2 * X.diff(t)
                 + L.A1 * X + L.fd)
    for k, sym in ((3, L.xd3), (2, L.xd2), (1, L.xd1)):
        ds = ds.subs(R.diff(t, k), sym)
    ds = ds.subs({X.diff(t, 2): L.z3, X.diff(t): L.z2})
    return ds.subs({X: L.z1, R: L.xd})


def hand_rate(kind, s, eps, phi, k):
    """Reaching laws of docs/equations.md §3 typed by hand: sign, sat (Eq. 35 corrected),
    exponential."""
    sat = np.clip(s / phi, -1.0, 1.0)
    return {"sign": -eps * np.sign(s), "sat": -eps * sat, "exponential": -eps * sat - k * s}[kind]


def _fn(keys, expr):
    """A fast numeric evaluator of ``expr`` at a point dict keyed by ``keys``."""
    f = sp.lambdify(keys, expr, "math")
    return lambda p: float(f(*(p[k] for k in keys)))


def random_point(rng):
    """Physically sized random states, reference, model coefficients and gains."""
    return {
        L.z1: rng.uniform(0, 0.05), L.z2: rng.uniform(-0.3, 0.3), L.z3: rng.uniform(-5, 5),
        L.xd: rng.uniform(0, 0.05), L.xd1: rng.uniform(-0.1, 0.1),
        L.xd2: rng.uniform(-1, 1), L.xd3: rng.uniform(-10, 10), L.fd: rng.uniform(-5000, 0),
        L.g3: rng.uniform(5, 20), L.A1: rng.uniform(-10, 0), L.A2: rng.uniform(-4e4, -1e4),
        L.A3: rng.uniform(-200, -50), L.omega_n: rng.uniform(5, 30), L.xi: rng.uniform(0.3, 1),
        L.xi_min: rng.uniform(0.1, 0.5), L.xi_max: rng.uniform(0, 1),
        L.delta: 10 ** rng.uniform(0, 6), L.epsilon: rng.uniform(0.1, 20),
        L.phi: rng.uniform(0.01, 1), L.k_exp: rng.uniform(0, 50),
    }


@pytest.mark.parametrize("law_fn", [L.smc_law, L.dvsmc_law])
def test_sign_law_makes_sigma_dot_the_reaching_law_exactly(law_fn):
    law = law_fn("sign")
    rate = sigma_dot_by_time(law.surface.sigma, law.u_exact)
    s_expr = law.surface.sigma.subs(L.ERRORS)
    assert sp.simplify(rate - (-L.epsilon * sp.sign(s_expr))) == 0


@pytest.mark.parametrize("reaching", ["sat", "exponential"])
@pytest.mark.parametrize("law_fn", [L.smc_law, L.dvsmc_law])
def test_sat_and_exponential_laws_at_random_points(law_fn, reaching):
    law = law_fn(reaching)
    rng = np.random.default_rng(3)
    keys = list(random_point(rng))
    rate = _fn(keys, sigma_dot_by_time(law.surface.sigma, law.u_exact))
    s_fn = _fn(keys, law.surface.sigma.subs(L.ERRORS))
    for _ in range(30):
        p = random_point(rng)
        s = s_fn(p)
        expected = hand_rate(reaching, s, p[L.epsilon], p[L.phi], p[L.k_exp])
        # rtol 1e-9: float evaluation of terms up to |A2 z2| ~ 1e4 that cancel to O(1..100)
        np.testing.assert_allclose(rate(p), expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("reaching", ["sign", "sat", "exponential"])
def test_dv_law_reduces_to_smc_law_when_xi_max_is_zero(reaching):
    dv, smc = L.dvsmc_law(reaching), L.smc_law(reaching)
    reduced = dv.u.subs({L.xi_max: 0, L.xi_min: L.xi})
    assert sp.simplify(reduced - smc.u) == 0
    assert sp.simplify(dv.sigma.subs({L.xi_max: 0, L.xi_min: L.xi}) - smc.sigma) == 0


def _on_surface_point(rng, s_target):
    """A random state whose DV sliding variable is s_target (near the surface)."""
    p = random_point(rng)
    e, ed = p[L.z1] - p[L.xd], p[L.z2] - p[L.xd1]
    gam = float(L.gamma(e).subs(p))
    p[L.z3] = p[L.xd2] + s_target - gam * ed - p[L.omega_n] ** 2 * e
    return p


def test_printed_eq21_differs_and_pushes_sigma_away_near_the_surface():
    derived = L.dvsmc_law("sign").u_exact
    printed = L.printed_eq21().xreplace({L.zh1: L.z1, L.zh2: L.z2, L.zh3: L.z3, L.zh4: L.fd})
    surface = L.dv_surface().sigma
    rng = np.random.default_rng(7)
    keys = list(random_point(rng))
    positive, n = 0, 40
    rate_printed = _fn(keys, sigma_dot_by_time(surface, printed))
    rate_derived = _fn(keys, sigma_dot_by_time(surface, derived))
    u_printed, u_derived = _fn(keys, printed), _fn(keys, derived)
    for _ in range(n):
        s = float(rng.choice([-1, 1]) * rng.uniform(1e-6, 1e-4))
        p = _on_surface_point(rng, s)
        assert abs(u_printed(p) - u_derived(p)) > 1e-6
        positive += s * rate_printed(p) > 0
        assert s * rate_derived(p) < 0  # V' = -eps |sigma| < 0 for the derived law
    assert positive > 0


def test_law_casadi_matches_sympy_at_random_points():
    rng = np.random.default_rng(11)
    for kind in L.LAW_KINDS:
        f = L.law_casadi(kind, "sat", "model")
        u_expr, s_expr = L.law_expressions(kind, "sat", "model")
        args = [*L.REFERENCE, *L.ESTIMATES, *L.MODEL_COEFFS, *L.GAINS[kind]]
        fu, fs = (sp.lambdify(args, e, "math") for e in (u_expr, s_expr))
        for _ in range(10):
            p = random_point(rng)
            vals = [p.get(s, rng.uniform(-1, 1)) for s in args]
            u_ca, s_ca = f(vals[:4], vals[4:8], vals[8:12], vals[12:])
            # 1e-12: same expression, different evaluation order (CasADi SX vs Python)
            np.testing.assert_allclose(float(u_ca), fu(*vals), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(float(s_ca), fs(*vals), rtol=1e-12, atol=1e-12)


def test_gain_vector_order_matches_the_design_block():
    dv = DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=2.0, phi=0.1,
                    reaching="exponential", k_exp=4.0)
    assert L.gain_vector(dv, "dvsmc").tolist() == [15.0, 0.3, 0.7, 1e5, 2.0, 0.1, 4.0]
    smc = SMCGains(omega_n=12.0, xi=0.707, epsilon=1.5, phi=0.2)
    assert L.gain_vector(smc, "eq14").tolist() == [12.0, 0.707, 1.5, 0.2, 0.0]
    with pytest.raises(DesignError, match="lacks gain 'xi'"):
        L.gain_vector(dv, "smc")


def test_law_numeric_leaves_only_law_inputs(model):
    dv = DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=2.0, phi=0.1)
    expr = L.law_numeric(L.dvsmc_law("sat"), model, dv)
    assert expr.free_symbols <= set(L.LAW_INPUTS)
    f = L.law_casadi("dvsmc", "sat", "model", with_params=True)
    x = [0.01, 0.0, 0.0, 0.0, 0.002, 0.05, 0.3, -3529.0]
    ref = float(f(x[:4], x[4:], L.model_coefficients(model), L.gain_vector(dv, "dvsmc"))[0])
    np.testing.assert_allclose(float(expr.subs(dict(zip(L.LAW_INPUTS, x, strict=True)))), ref,
                               rtol=1e-12)
    smc = SMCGains(omega_n=12.0, xi=0.707, epsilon=1.5, phi=0.2)
    with pytest.raises(DesignError, match="no value for delta"):
        L.law_numeric(L.dvsmc_law("sat"), model, smc)
    with pytest.raises(DesignError, match="give the sample time Ts"):
        L.law_numeric(L.sampled_law("smc", "sat"), model, smc)


def test_model_coefficients_are_the_reduced_form(model):
    from eha_design.plant import reduced_form

    num = reduced_form().numeric(model)
    assert L.model_coefficients(model).tolist() == [float(num[k]) for k in ("g3", "A1", "A2",
                                                                            "A3")]


# --------------------------------------------------------------------------- sampled law


def _reduced_ode(cm, u, fd):
    g3, A1, A2, A3 = cm
    return lambda _t, z: [z[1], z[2], g3 * u + A3 * z[2] + A2 * z[1] + A1 * z[0] + fd]


@pytest.mark.parametrize("kind", ["smc", "dvsmc"])
@pytest.mark.parametrize("reaching", ["sign", "sat", "exponential"])
def test_sampled_law_hits_the_discrete_reaching_law_on_the_exact_model(model, kind, reaching):
    """Independent truth: the reduced model integrated by DOP853 (not the ZOH matrices) and
    the reference as a cubic polynomial in t (constant jerk)."""
    Ts = 0.005
    cm = L.model_coefficients(model)
    f = L.sampled_law_casadi(kind, reaching, "model", Ts)
    rng = np.random.default_rng(5)
    for _ in range(5):
        z = np.array([rng.uniform(0, 0.05), rng.uniform(-0.3, 0.3), rng.uniform(-5, 5)])
        fd = rng.uniform(-5000, 0)
        r = np.array([rng.uniform(0, 0.05), rng.uniform(-0.1, 0.1), rng.uniform(-1, 1),
                      rng.uniform(-10, 10)])
        w, eps, phi, k = 15.0, 2.0, 0.5, 20.0
        gains = [w, 0.3, 0.7, 1e4, eps, phi, k] if kind == "dvsmc" else [w, 0.7, eps, phi, k]
        u_k, s_k = (float(v) for v in f(r, [*z, fd], cm, gains))
        sol = solve_ivp(_reduced_ode(cm, u_k, fd), (0, Ts), z, method="DOP853", rtol=1e-13,
                        atol=1e-15)
        zn = sol.y[:, -1]
        rn = [r[0] + r[1] * Ts + r[2] * Ts**2 / 2 + r[3] * Ts**3 / 6,
              r[1] + r[2] * Ts + r[3] * Ts**2 / 2, r[2] + r[3] * Ts]
        e_k, e_n = z - r[:3], zn - np.array(rn)
        damp = (2 * w * (0.3 + 0.7 / (1 + 1e4 * e_k[0] ** 2)) if kind == "dvsmc"
                else 2 * 0.7 * w)  # gamma frozen at e[k]
        np.testing.assert_allclose(s_k, e_k[2] + damp * e_k[1] + w**2 * e_k[0], rtol=1e-12)
        s_next = e_n[2] + damp * e_n[1] + w**2 * e_n[0]
        target = s_k + Ts * hand_rate(reaching, s_k, eps, phi, k)
        # 1e-9 relative to the size of the terms of sigma[k+1] (|e''| + |gamma e'| + wn^2 |e|):
        # DOP853 at rtol 1e-13 over one sample; the terms cancel to sigma[k+1].
        scale = abs(e_n[2]) + abs(damp * e_n[1]) + w**2 * abs(e_n[0])
        assert abs(s_next - target) <= 1e-9 * scale


def test_sampled_law_integrator_variant_on_the_bare_chain():
    """With A1..A3 = 0 in the plant the integrator-variant sampled law is exact as well."""
    Ts, cm = 0.005, np.array([12.0, 0.0, 0.0, 0.0])
    f = L.sampled_law_casadi("smc", "sat", "integrator", Ts)
    z, h, r = np.array([0.01, 0.1, 1.0]), -200.0, np.zeros(4)
    gains = [15.0, 0.7, 2.0, 0.5, 0.0]
    u_k, s_k = (float(v) for v in f(r, [*z, h], [12.0, -5.0, -3e4, -170.0], gains))
    zn = solve_ivp(_reduced_ode(cm, u_k, h), (0, Ts), z, method="DOP853", rtol=1e-13,
                   atol=1e-15).y[:, -1]
    s_next = zn[2] + 2 * 0.7 * 15 * zn[1] + 225 * zn[0]
    target = s_k - Ts * 2.0 * np.clip(s_k / 0.5, -1, 1)
    assert abs(s_next - target) <= 1e-9 * (abs(zn[2]) + 21 * abs(zn[1]) + 225 * abs(zn[0]))


def test_sampled_law_casadi_taylor_matches_scipy_baked(model):
    from eha_design.design import Design, ObserverGains, PIDGains

    dv = DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=2.0, phi=0.1)
    smc = SMCGains(omega_n=15.0, xi=0.7, epsilon=2.0, phi=0.1)
    d = Design(dv, smc, ObserverGains(omega0=60.0), PIDGains(kp=1.0), PIDGains(kp=1.0),
               PIDGains(kp=1.0))
    f = L.sampled_law_casadi("dvsmc", "sat", "model", 0.005)
    g = L.sampled_law_casadi("dvsmc", "sat", "model", 0.005, with_params=False, model=model,
                             design=d)
    x = [0.02, 0.0, 0.0, 0.0, 0.01, 0.1, 1.0, -3529.0]
    a = f(x[:4], x[4:], L.model_coefficients(model), L.gain_vector(d, "dvsmc"))
    b = g(x)
    # 1e-11: Taylor (degree 10, 5 squarings) vs scipy expm of the same ZOH matrices (1e-14
    # apart), amplified by the division by the small c^T Gamma ~ g3 Ts in the law
    np.testing.assert_allclose([float(a[0]), float(a[1])], np.array(b).ravel(), rtol=1e-11)


def test_reference_prediction_is_the_taylor_polynomial():
    Ts = sp.Symbol("h", positive=True)
    pred = L.reference_prediction(Ts)
    assert sp.expand(pred[0] - (L.xd + L.xd1 * Ts + L.xd2 * Ts**2 / 2 + L.xd3 * Ts**3 / 6)) == 0
    assert sp.expand(pred[2] - (L.xd2 + L.xd3 * Ts)) == 0


def test_bad_inputs_raise_named_errors():
    with pytest.raises(DesignError, match="law kind must be one of"):
        L.law_expressions("pid")
    with pytest.raises(DesignError, match="observer variant must be"):
        L.law_expressions("smc", "sat", "luenberger")
    with pytest.raises(DesignError, match="reaching law must be"):
        L.law_expressions("smc", "tanh")
    with pytest.raises(DesignError, match="surface_kind must be 'smc' or 'dvsmc'"):
        L.sampled_law("eq21")
    with pytest.raises(DesignError, match="sample time Ts must be > 0"):
        L.sampled_law("smc", "sat", -0.001)
    with pytest.raises(DesignError, match="sample time Ts must be a finite number > 0"):
        L.zoh_reduced([1.0, 0, 0, 0], 0.0)
    with pytest.raises(DesignError, match="model_coeffs must be 4 finite numbers"):
        L.zoh_reduced([1.0, 0, 0], 0.005)
    with pytest.raises(DesignError, match="needs model= and design="):
        L.law_casadi("smc", with_params=False)

"""The ESO (docs/equations.md §4): error roots, Routh verdict vs numeric eigenvalues, bandwidth
gains, exact-ZOH discrete form, convergence on simulated trajectories."""

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from eha_design import laws as L
from eha_design import observer as ob
from eha_design.design import ObserverGains
from eha_design.errors import DesignError
from eha_design.stability import bandwidth_gains, eso_polynomial, is_hurwitz

CM = np.array([12.741306666666667, 0.0, -37008.88131687243, -175.61522633744855])  # wang2021


def _match(a, b):
    """Max distance from each of a to the nearest of b, relative to |b|."""
    a, b = np.asarray(a), np.asarray(b)
    return max(np.min(np.abs(b - x)) / max(1.0, np.max(np.abs(b))) for x in a)


def test_error_roots_are_base_roots_scaled_by_one_over_tau():
    rng = np.random.default_rng(1)
    for _ in range(50):
        l = rng.uniform(0.5, 10, 4)
        tau = rng.uniform(0.05, 2)
        F = ob.error_matrix_numeric("integrator", CM, [l[k] / tau ** (k + 1) for k in range(4)])
        base = np.roots([1, *l]) / tau
        # 1e-7: eigenvalues of a companion-like matrix vs polynomial roots, distinct roots
        assert _match(np.linalg.eigvals(F), base) < 1e-7


finite = st.floats(-5, 10, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(l=st.lists(finite, min_size=4, max_size=4), tau=st.floats(0.1, 2.0),
       variant=st.sampled_from(["integrator", "model"]),
       a=st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_routh_verdict_equals_sign_of_numeric_eigenvalues(l, tau, variant, a):
    cm = [1.0, *a]
    Lg = [l[k] / tau ** (k + 1) for k in range(4)]
    lam = np.linalg.eigvals(ob.error_matrix_numeric(variant, cm, Lg))
    # Skip numerically marginal cases, where the sign of Re(lambda) is not decided by doubles.
    assume(np.min(np.abs(lam.real)) > 1e-6 * max(1.0, np.max(np.abs(lam))))
    subs = {**dict(zip(ob.LG, Lg, strict=True)), **dict(zip(ob.MODEL_COEFFS, cm, strict=True))}
    coeffs = [c.subs(subs) for c in ob.error_polynomial(variant)]
    assert is_hurwitz(coeffs).stable == bool(np.all(lam.real < 0))
    if variant == "integrator":
        assert is_hurwitz(eso_polynomial(l, tau)).stable == bool(np.all(lam.real < 0))


def test_error_polynomial_is_det_of_error_matrix_numerically():
    rng = np.random.default_rng(2)
    for variant in ob.VARIANTS:
        Lg, s0 = rng.uniform(-5, 5, 4), complex(rng.normal(), rng.normal())
        F = ob.error_matrix_numeric(variant, CM, Lg)
        subs = {**dict(zip(ob.LG, Lg, strict=True)), **dict(zip(ob.MODEL_COEFFS, CM,
                                                                strict=True))}
        c = [complex(x.subs(subs)) for x in ob.error_polynomial(variant)]
        np.testing.assert_allclose(np.polyval(c, s0), np.linalg.det(s0 * np.eye(4) - F),
                                   rtol=1e-9)


@pytest.mark.parametrize("w0", [20.0, 60.0, 300.0])
def test_model_variant_bandwidth_gains_put_every_pole_at_minus_omega0(w0):
    Lg = ob.observer_gains(ObserverGains(omega0=w0, variant="model", placement="error"), CM)
    F = ob.error_matrix_numeric("model", CM, Lg)
    for s0 in (0.0, 1j * w0, -0.5 * w0 + 2j * w0, 3 * w0):
        # det(sI - F) = (s + w0)^4 at test points: 1e-9 relative (4x4 LU determinant)
        np.testing.assert_allclose(np.linalg.det(s0 * np.eye(4) - F), (s0 + w0) ** 4, rtol=1e-9)
    # A 4-fold root: eigenvalues scatter by ~(machine eps)^(1/4) ~ 1e-4 relative.
    np.testing.assert_allclose(np.linalg.eigvals(F), -w0, rtol=5e-3)
    assert Lg[0] == pytest.approx(4 * w0 + CM[3], rel=1e-14)


def test_integrator_bandwidth_gains_equal_the_stability_module():
    w0 = sp.Symbol("w", positive=True)
    mine = [e.subs(ob.omega0, w0) for e in ob.bandwidth_L("integrator")]
    assert [sp.expand(a - b) for a, b in zip(mine, bandwidth_gains(w0), strict=True)] == [0] * 4
    assert ob.observer_gains(ObserverGains(omega0=10.0, variant="integrator",
                                             placement="error")).tolist() == \
        [40.0, 600.0, 4000.0, 10000.0]


def test_explicit_gains_are_scaled_by_tau():
    g = ObserverGains(omega0=1.0, variant="model", l=(4.0, 6.0, 4.0, 1.0), tau=0.5)
    assert ob.observer_gains(g, CM).tolist() == [8.0, 24.0, 32.0, 16.0]


@pytest.mark.parametrize("variant", ob.VARIANTS)
def test_discrete_eigenvalues_are_exp_of_continuous(variant):
    rng = np.random.default_rng(4)
    Ts = 0.005
    for _ in range(10):
        l = np.sort(rng.uniform(10, 200, 4))
        Lg = np.poly(-l)[1:]  # distinct real roots -l
        lam = np.linalg.eigvals(ob.error_matrix_numeric(variant, CM, Lg))
        mu = ob.eso_discrete(variant, Ts, CM, Lg).eigenvalues()
        # 1e-8: eigenvalues of expm(F Ts) vs exp of eigenvalues of F (distinct, well separated)
        assert _match(mu, np.exp(lam * Ts)) < 1e-8
        assert _match(np.exp(lam * Ts), mu) < 1e-8


@pytest.mark.parametrize("variant", ob.VARIANTS)
@pytest.mark.parametrize("w0", [20.0, 60.0, 200.0, 600.0])
def test_casadi_zoh_accuracy(variant, w0):
    """The CasADi (Taylor + squaring) ESO update vs scipy's expm: the figure quoted in zoh.py."""
    Lg = ob.observer_gains(ObserverGains(omega0=w0, variant=variant, placement="error"), CM)
    d = ob.eso_discrete(variant, 0.005, CM, Lg)
    f = ob.eso_step_casadi(variant, 0.005)
    rng = np.random.default_rng(6)
    for _ in range(5):
        zh = np.array([rng.uniform(0, 0.05), rng.uniform(-0.3, 0.3), rng.uniform(-5, 5),
                       rng.uniform(-5000, 0)])
        u, y = rng.uniform(-300, 300), rng.uniform(0, 0.05)
        a = d.step(zh, u, y)
        b = np.array(f(zh, y, u, CM, Lg)).ravel()
        # 1e-12 of the largest entry: measured 1.2e-14 for the matrices (zoh.py)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_eso_casadi_equals_the_sympy_rhs():
    rng = np.random.default_rng(8)
    for variant in ob.VARIANTS:
        f = ob.eso_casadi(variant)
        args = [*ob.ZH, ob.y, ob.u_obs, *ob.MODEL_COEFFS, *ob.LG]
        g = sp.lambdify(args, list(ob.eso_rhs(variant)), "math")
        for _ in range(5):
            v = rng.uniform(-2, 2, len(args))
            out = np.array(f(v[:4], v[4], v[5], v[6:10], v[10:])).ravel()
            np.testing.assert_allclose(out, g(*v), rtol=1e-12, atol=1e-12)


def test_eso_matrices_reproduce_the_rhs():
    Fo, Go = ob.eso_matrices("model")
    lin = Fo * sp.Matrix(ob.ZH) + Go * sp.Matrix([ob.u_obs, ob.y])
    assert sp.expand(lin - ob.eso_rhs("model")) == sp.zeros(4, 1)
    assert sp.expand(Fo - ob.error_matrix("model")) == sp.zeros(4, 4)


def _plant(cm, u_of_t, fd):
    g3, A1, A2, A3 = cm
    return lambda t, z: [z[1], z[2], g3 * u_of_t(t) + A3 * z[2] + A2 * z[1] + A1 * z[0] + fd]


def test_continuous_model_eso_converges_on_a_moving_trajectory():
    """Plant + ESO integrated together; the model ESO's error obeys e' = F e exactly."""
    fd, w0 = -3529.0, 60.0
    Lg = ob.observer_gains(ObserverGains(omega0=w0, variant="model", placement="error"), CM)
    rhs = sp.lambdify([list(ob.ZH), ob.y, ob.u_obs, list(ob.MODEL_COEFFS), list(ob.LG)],
                      list(ob.eso_rhs("model")), "math")

    def u_of_t(t):
        return 277.0 + 50 * math.sin(8 * t)

    plant = _plant(CM, u_of_t, fd)

    def joint(t, x):
        return [*plant(t, x[:3]), *rhs(list(x[3:]), x[0], u_of_t(t), list(CM), list(Lg))]

    sol = solve_ivp(joint, (0, 1.0), [0.01, 0, 0, 0, 0, 0, 0], method="LSODA", rtol=1e-10,
                    atol=1e-12, dense_output=True)
    z_end, zh_end = sol.y[:3, -1], sol.y[3:, -1]
    # After 60 observer time constants the error is ~1e-20 of its start; tolerances are those
    # of the integrator (rtol 1e-10 on states up to |fd| ~ 3.5e3).
    np.testing.assert_allclose(zh_end[:3], z_end, rtol=1e-6, atol=1e-7)
    assert zh_end[3] == pytest.approx(fd, rel=1e-6)
    mid = sol.sol(0.05)
    assert abs(mid[6] - fd) > 10  # not trivially converged at the start


@pytest.mark.parametrize("variant", ob.VARIANTS)
def test_discrete_eso_converges_at_the_holding_equilibrium(variant):
    """At rest holding the load y and u are constant, so the ZOH form is exact."""
    fd = -3529.0
    u_hold = -fd / CM[0]  # z2 = z3 = 0 requires g3 u + fd = 0 (A1 = 0)
    Lg = ob.observer_gains(ObserverGains(omega0=60.0, variant=variant, placement="error"), CM)
    d = ob.eso_discrete(variant, 0.005, CM, Lg)
    zh = np.zeros(4)
    for _ in range(400):  # 2 s
        zh = d.step(zh, u_hold, 0.02)
    h = fd  # z2 = z3 = 0: the drift h equals fd for both variants
    np.testing.assert_allclose(zh, [0.02, 0.0, 0.0, h], atol=1e-6)


def test_bad_inputs_raise_named_errors():
    with pytest.raises(DesignError, match="observer variant must be"):
        ob.eso_casadi("kalman")
    with pytest.raises(DesignError, match="L must be 4 finite numbers"):
        ob.error_matrix_numeric("model", CM, [1, 2, 3])
    with pytest.raises(DesignError, match="model_coeffs .needed by the model variant."):
        ob.observer_gains(ObserverGains(omega0=60.0, variant="model", placement="error"))
    with pytest.raises(DesignError, match="model_coeffs must be 4 finite numbers"):
        ob.eso_discrete("model", 0.005, [1.0, float("nan"), 0, 0], [1, 2, 3, 4])
    with pytest.raises(DesignError, match="sample time Ts must be a finite number > 0"):
        ob.eso_discrete("model", -1.0, CM, [1, 2, 3, 4])


def test_model_coefficients_constant_is_the_shipped_model(model):
    # CM above is typed for speed; it must be the shipped model's reduced form.
    np.testing.assert_allclose(L.model_coefficients(model), CM, rtol=1e-15)


@pytest.mark.parametrize("Ts", [0.0, -0.005, float("nan")])
def test_non_positive_sample_times_are_rejected(Ts):
    from eha_design.errors import DesignError
    from eha_design.zoh import zoh_casadi

    with pytest.raises(DesignError, match="sample time Ts must be a finite number > 0"):
        zoh_casadi([[-1.0]], [[1.0]], Ts)
    with pytest.raises(DesignError, match="sample time Ts must be a finite number > 0"):
        L.sampled_law_casadi("smc", "sat", "model", Ts)

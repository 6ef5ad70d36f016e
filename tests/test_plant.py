"""Tests of eha_design.plant against independent truths.

- the 5-state right-hand side against the equations of docs/equations.md §1 typed here by hand;
- the derived reduced form against the third time derivative of the position computed from the
  5-state model by two other routes (CasADi forward-mode AD along the vector field, and a
  central difference of the hand-typed acceleration along the flow);
- SymPy Jacobian vs CasADi Jacobian vs python-control's finite-difference ``linearize``;
- equilibria (rhs = 0, A dp = FL + Ff + Ks x) as a hypothesis property;
- the power balances of the chamber, the piston, the motor and the winding;
- a small step of the nonlinear plant (SciPy) vs ``control.forced_response`` of the linearisation.
"""

import casadi as ca
import control
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from eha_design import plant
from eha_design.errors import ParameterError

SEED = 20210103


def random_model(model, rng):
    """A random positive parameter set around the paper's, with nonzero Ks, Tf, Bm, Lc, Bc."""
    changes = {k: model.value(k) * float(np.exp(rng.uniform(-1.0, 1.0)))
               for k in plant.DYNAMIC_KEYS if model.value(k) > 0}
    changes["load.stiffness"] = float(10 ** rng.uniform(4, 7))  # N/m, nonzero
    changes["motor.friction_torque"] = float(rng.uniform(0.0, 0.05))  # N*m
    return model.with_values(changes, name="random")


def random_state(rng):
    """A random state [m, m/s, Pa, rad/s, A] of realistic magnitude."""
    return np.array([rng.uniform(0, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(-11e6, 11e6),
                     rng.uniform(-1100, 1100), rng.uniform(-30, 30)])


def spec_rhs(x, U, m, FL, Ff, Qun):
    """docs/equations.md §1 typed by hand (Q_un as a flow lost from the pump delivery, [m^3/s])."""
    x1, x2, x3, x4, x5 = x
    mo, c, ld = m.motor, m.cylinder, m.load
    k = 4 * c.bulk_modulus / c.volume
    return np.array([
        x2,
        (c.area * x3 - ld.stiffness * x1 - c.viscous_friction * x2 - Ff - FL) / ld.mass,
        k * (m.pump.displacement * x4 - c.area * x2 - c.leakage * x3 - Qun),
        (mo.torque_constant * x5 - mo.viscous_friction * x4 - m.pump.displacement * x3
         - mo.friction_torque) / mo.inertia,
        (U - mo.resistance * x5 - mo.back_emf_constant * x4) / mo.inductance,
    ])  # fmt: skip


def test_rhs_matches_spec_section_1(model):
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        m = random_model(model, rng)
        x, U = random_state(rng), rng.uniform(-270, 270)
        FL, Ff, Qun = rng.uniform(-8e3, 8e3), rng.uniform(0, 500), rng.uniform(-1e-5, 1e-5)
        got = plant.rhs_numeric(0.0, x, U, m, F_L_value=FL, F_f_value=Ff, Q_un_value=Qun)
        # CasADi evaluation of the same arithmetic in another order: ~1e-15 relative.
        np.testing.assert_allclose(got, spec_rhs(x, U, m, FL, Ff, Qun), rtol=1e-12, atol=1e-12)


def _reduced_form_functions():
    red = plant.reduced_form()
    args = [plant.P[k] for k in plant.DYNAMIC_KEYS] + [plant.F_L, plant.F_f, plant.dF_L,
                                                      plant.dF_f, plant.Q_un]
    return {name: sp.lambdify(args, expr, "math") for name, expr in red.as_dict().items()}


@pytest.fixture(scope="module")
def jerk_ad():
    """CasADi: d/dt x2' = (d x2'/dx) f + (d x2'/dFL) dFL + (d x2'/dFf) dFf (forward-mode AD)."""
    f = plant.plant_function()
    x, U, p = ca.SX.sym("x", 5), ca.SX.sym("U"), ca.SX.sym("p", len(plant.DYNAMIC_KEYS))
    fl, ff, q, dfl, dff = (ca.SX.sym(n) for n in ("fl", "ff", "q", "dfl", "dff"))
    dx = f(x, U, p, fl, ff, q)[0]
    acc = dx[1]
    jerk = (ca.jtimes(acc, x, dx) + ca.jtimes(acc, fl, dfl) + ca.jtimes(acc, ff, dff))
    return ca.Function("jerk", [x, U, p, fl, ff, q, dfl, dff], [jerk, acc])


def test_reduced_form_equals_third_derivative_of_position(model, jerk_ad):
    """z3' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd at random states and random parameter sets."""
    rng = np.random.default_rng(SEED + 1)
    coeffs = _reduced_form_functions()
    for _ in range(30):
        m = random_model(model, rng)
        p = plant.parameter_vector(m)
        x, U = random_state(rng), rng.uniform(-270, 270)
        FL, Ff, Qun = rng.uniform(-8e3, 8e3), rng.uniform(1, 500), rng.uniform(-1e-5, 1e-5)
        dFL, dFf = rng.uniform(-1e5, 1e5), rng.uniform(-1e3, 1e3)  # N/s
        jerk, acc = (float(v) for v in jerk_ad(x, U, p, FL, Ff, Qun, dFL, dFf))
        c = {n: fn(*p, FL, Ff, dFL, dFf, Qun) for n, fn in coeffs.items()}
        reduced = c["g3"] * x[3] + c["A3"] * acc + c["A2"] * x[1] + c["A1"] * x[0] + c["fd"]
        # Terms reach ~1e9 m/s^3 and cancel; 1e-9 relative to the largest term is round-off.
        scale = max(abs(c["g3"] * x[3]), abs(c["A3"] * acc), abs(c["A2"] * x[1]),
                    abs(c["A1"] * x[0]), abs(c["fd"]))
        np.testing.assert_allclose(reduced, jerk, rtol=0, atol=1e-9 * scale)

        # Second route: central difference of the hand-typed acceleration along the flow.
        # x2' is affine in (x, FL, Ff), so the difference is exact up to round-off.
        h = 1e-4  # s
        f0 = spec_rhs(x, U, m, FL, Ff, Qun)
        a_plus = spec_rhs(x + h * f0, U, m, FL + h * dFL, Ff + h * dFf, Qun)[1]
        a_minus = spec_rhs(x - h * f0, U, m, FL - h * dFL, Ff - h * dFf, Qun)[1]
        # Round-off: ~1e-16 * |terms of x2'| (up to ~1e5 m/s^2) / h ~ 1e-7, far below 1e-6*scale.
        np.testing.assert_allclose(reduced, (a_plus - a_minus) / (2 * h), rtol=0,
                                   atol=1e-6 * scale)


def test_reduced_form_coefficients_are_hand_derivation(model):
    """The closed forms of docs/equations.md §2 (k = 4 beta_e / V0), checked by
    sp.simplify(a - b) == 0."""
    red = plant.reduced_form()
    P = plant.P
    A, M, Dp, Lc = (P[k] for k in ("cylinder.area", "load.mass", "pump.displacement",
                                   "cylinder.leakage"))
    Ks, Bc = P["load.stiffness"], P["cylinder.viscous_friction"]
    k = 4 * P["cylinder.bulk_modulus"] / P["cylinder.volume"]
    expected = {
        "g3": k * A * Dp / M,
        "A1": -k * Lc * Ks / M,
        "A2": -(k * A**2 + k * Lc * Bc + Ks) / M,
        "A3": -k * Lc - Bc / M,
        "fd": -(plant.dF_f + plant.dF_L) / M - k * Lc * (plant.F_f + plant.F_L) / M
        - (A / M) * k * plant.Q_un,
    }
    for name, expr in expected.items():
        assert sp.simplify(red.as_dict()[name] - expr) == 0, name


def test_reduced_form_numbers_for_the_paper_model(model):
    """Hand evaluation of docs/equations.md §2 with Table 1 (Ks = 0, 5 kN)."""
    k = 4 * 6.86e8 / 4e-4
    num = plant.reduced_form().numeric(model)
    # 1e-12: the same float arithmetic in another order.
    np.testing.assert_allclose(float(num["g3"]), k * 1.134e-3 * 3.98e-7 / 243, rtol=1e-12)
    np.testing.assert_allclose(float(num["A2"]), -(k * 1.134e-3**2 + k * 2.5e-11 * 1000) / 243,
                               rtol=1e-12)
    np.testing.assert_allclose(float(num["A3"]), -k * 2.5e-11 - 1000 / 243, rtol=1e-12)
    np.testing.assert_allclose(float(num["fd"]), -k * 2.5e-11 * 5000 / 243, rtol=1e-12)
    assert num["A1"] == 0


# ----------------------------------------------------------------------------- Jacobians
def _nlsys(m):
    return control.nlsys(
        lambda t, x, u, params: plant.rhs_numeric(t, x, u[0], m, F_L_value=u[1]), None,
        inputs=["U", "F_L"], states=5, outputs=5, name="eha_nl")


def test_sympy_casadi_and_control_jacobians_agree(model, model_as_printed):
    jac_sym = sp.lambdify([[plant.P[k] for k in plant.DYNAMIC_KEYS]],
                          plant.rhs().jacobian(plant.X), "numpy")
    jac_u_sym = sp.lambdify([[plant.P[k] for k in plant.DYNAMIC_KEYS]],
                            plant.rhs().jacobian([plant.U, plant.F_L]), "numpy")
    rng = np.random.default_rng(SEED + 2)
    models = [model, model_as_printed] + [random_model(model, rng) for _ in range(3)]
    for m in models:
        p = plant.parameter_vector(m)
        op = plant.equilibrium(m, position=0.3 * m.cylinder.stroke)
        _, jx, ju = plant.plant_function()(op.x, op.U, p, op.F_L, op.F_f, 0.0)
        jx = np.asarray(jx, dtype=float)
        # SymPy vs CasADi: exact derivatives, evaluated in different order: 1e-12.
        np.testing.assert_allclose(jx, jac_sym(p), rtol=1e-12, atol=0)
        np.testing.assert_allclose(np.asarray(ju, dtype=float).ravel(), jac_u_sym(p)[:, 0],
                                   rtol=1e-12, atol=0)
        lin = plant.linearize(m, op)
        np.testing.assert_allclose(lin.A, jac_sym(p), rtol=1e-12, atol=0)
        np.testing.assert_allclose(lin.B, jac_u_sym(p), rtol=1e-12, atol=0)
        # python-control: forward differences with eps = 1e-6 in every state and input. The
        # plant is affine, so there is no truncation error; the round-off of a difference in
        # row r is ~ eps_mach * (sum of |terms| of f_r) / eps. We allow 10x that bound.
        fd = control.linearize(_nlsys(m), op.x, [op.U, op.F_L])
        u0 = np.array([op.U, op.F_L])
        terms = np.abs(lin.A) @ np.abs(op.x) + np.abs(lin.B) @ np.abs(u0)
        bound = 10 * np.finfo(float).eps * terms[:, None] / 1e-6
        assert np.all(np.abs(fd.A - lin.A) <= bound), np.abs(fd.A - lin.A) / bound
        assert np.all(np.abs(fd.B - lin.B) <= bound), np.abs(fd.B - lin.B) / bound
        # The bound is a small fraction of the entries it checks (so the test can fail).
        assert np.all(bound[:, 0] < 1e-2 * np.abs(lin.A).max(axis=1) + 1e-300)


# ----------------------------------------------------------------------------- equilibria
@settings(max_examples=60, deadline=None)
@given(FL=st.floats(0, 12e3), Ff=st.floats(0, 1e3), frac=st.floats(0, 1),
       Ks=st.sampled_from([0.0, 1e5, 3e6, 8e8]))
def test_equilibrium_is_at_rest_and_balances_the_load(FL, Ff, frac, Ks):
    from eha_design.params import load_model

    m = load_model("wang2021").with_values({"load.stiffness": Ks})
    pos = frac * m.cylinder.stroke
    op = plant.equilibrium(m, position=pos, F_L_value=FL, F_f_value=Ff)
    # Independent truth: the static force balance A dp = FL + Ff + Ks x.
    np.testing.assert_allclose(op.x[2] * m.cylinder.area, FL + Ff + Ks * pos, rtol=1e-12,
                               atol=1e-9)
    assert op.x[1] == 0.0 and op.x[0] == pos
    dx = plant.rhs_numeric(0.0, op.x, op.U, m, F_L_value=FL, F_f_value=Ff)
    # Each rate must vanish relative to the size of the terms that cancel in it.
    _, jx, ju = plant.plant_function()(op.x, op.U, plant.parameter_vector(m), FL, Ff, 0.0)
    scale = (np.abs(np.asarray(jx)) @ np.abs(op.x) + np.abs(np.asarray(ju)).ravel() * abs(op.U)
             + np.array([0, (FL + Ff) / m.load.mass, 0, m.motor.friction_torque, 0]))
    assert np.all(np.abs(dx) <= 1e-12 * scale + 1e-12)


def test_equilibrium_rejects_a_position_outside_the_stroke(model):
    with pytest.raises(ParameterError, match=r"position must lie in the stroke \[0, 0.1\] m; "
                                             "received 0.2"):
        plant.equilibrium(model, position=0.2)
    with pytest.raises(ParameterError, match="received -0.01"):
        plant.equilibrium(model, position=-0.01)


# ----------------------------------------------------------------------------- power balance
def test_power_balances(model):
    """Identities of the model at random states (SI, W):

    chamber:  Dp w dp = A v dp + Lc dp^2 + Q_un dp + d/dt(V0 dp^2 / (8 beta_e))
    piston:   A dp v  = d/dt(M v^2 / 2) + Bc v^2 + Ks x v + (FL + Ff) v
    shaft:    Kt i w  = d/dt(Ja w^2 / 2) + Bm w^2 + Dp dp w + Tf w
    winding:  U i     = d/dt(L i^2 / 2) + R i^2 + Ke w i
    The pump's hydraulic power Dp w dp thus goes to the piston (A v dp), to leakage (Lc dp^2)
    and to compressing the oil; the motor delivers Kt i w for an electrical Ke w i (equal only
    if Kt = Ke: docs/equations.md §1).
    """
    rng = np.random.default_rng(SEED + 3)
    for _ in range(20):
        m = random_model(model, rng)
        mo, c, ld, Dp = m.motor, m.cylinder, m.load, m.pump.displacement
        x, U = random_state(rng), rng.uniform(-270, 270)
        FL, Ff, Qun = rng.uniform(-8e3, 8e3), rng.uniform(0, 500), rng.uniform(-1e-5, 1e-5)
        xp, v, dp, w, i = x
        d = plant.rhs_numeric(0.0, x, U, m, F_L_value=FL, F_f_value=Ff, Q_un_value=Qun)
        checks = [
            (Dp * w * dp, [c.area * v * dp, c.leakage * dp**2, Qun * dp,
                           c.volume * dp * d[2] / (4 * c.bulk_modulus)]),
            (c.area * dp * v, [ld.mass * v * d[1], c.viscous_friction * v**2,
                               ld.stiffness * xp * v, (FL + Ff) * v]),
            (mo.torque_constant * i * w, [mo.inertia * w * d[3], mo.viscous_friction * w**2,
                                          Dp * dp * w, mo.friction_torque * w]),
            (U * i, [mo.inductance * i * d[4], mo.resistance * i**2,
                     mo.back_emf_constant * w * i]),
        ]
        for lhs, parts in checks:
            # Round-off relative to the largest power in the balance.
            scale = max(abs(lhs), *(abs(p) for p in parts))
            np.testing.assert_allclose(sum(parts), lhs, rtol=0, atol=1e-12 * scale)


# ----------------------------------------------------------------------------- step response
@pytest.mark.parametrize("name", ["wang2021", "wang2021_as_printed"])
def test_small_step_nonlinear_matches_linearisation(name):
    from eha_design.params import load_model

    m = load_model(name)
    op = plant.equilibrium(m, position=0.5 * m.cylinder.stroke)
    dU = 0.5  # V, a small step on top of the holding voltage
    t = np.linspace(0.0, 0.15, 301)
    resp = control.forced_response(plant.linearize(m, op), t,
                                   np.vstack([np.full_like(t, dU), np.zeros_like(t)]))
    # Integrator tolerances scaled to each state's deviation (taken from the linear response).
    peaks = np.abs(resp.states).max(axis=1)
    sol = solve_ivp(lambda tt, x: plant.rhs_numeric(tt, x, op.U + dU, m), (0, t[-1]), op.x,
                    t_eval=t, method="DOP853", rtol=1e-12, atol=1e-10 * peaks)
    assert sol.success
    dev = sol.y - op.x[:, None]
    # The plant is affine in (x, U) with constant parameters, so the linearisation is exact
    # and forced_response (matrix exponential, constant input) is exact too; what remains is
    # the integrator's error (DOP853, rtol 1e-12, atol 1e-10 of each state's peak): measured
    # at most 1.3e-7 of a state's peak deviation (velocity, Ks = 8e8), so we allow 1e-6.
    # A wrong entry in A or B would change the response at order 1.
    for k in range(5):
        peak = np.abs(dev[k]).max()
        assert peak > 0
        np.testing.assert_allclose(resp.states[k], dev[k], rtol=0, atol=1e-6 * peak)

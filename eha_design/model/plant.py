"""The symbolic 5-state EHA plant and its derived third-order form (docs/equations.md §1, §2).

States ``x = [x, v, dp, omega, i]`` (piston position m, velocity m/s, chamber pressure
difference Pa, motor speed rad/s, motor current A), input ``U`` (V)::

    x1' = x2
    x2' = (A x3 - Ks x1 - Bc x2 - Ff - FL) / M
    x3' = (4 beta_e / V0) (Dp x4 - A x2 - Lc x3 - Q_un)
    x4' = (Kt x5 - Bm x4 - Dp x3 - Tf) / Ja
    x5' = (U - R x5 - Ke x4) / L

``Q_un`` is the unmodelled flow loss, used here as a *flow* [m^3/s] lost from the pump
delivery (Eq. 5 of the paper); the paper's Eq. 6 adds it as a pressure rate instead. The
load torque enters with ``-Dp x3`` (Eq. 6; Eq. 1's ``+`` sign is an erratum).

The third-order form ``z3' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd`` with ``z = [x, v, a]`` and the
motor speed ``u = omega`` as virtual input is *derived* by :func:`reduced_form` by
differentiating the acceleration along the vector field; nothing of it is typed in.

Examples
--------
>>> from eha_design.params import load_model
>>> red = reduced_form()
>>> round(float(red.numeric(load_model("wang2021"))["g3"]), 2)
12.74
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np
import sympy as sp

from ..sanitize import system_name
from .numeric import (
    DYNAMIC_KEYS,
    STATE_NAMES,
    STATE_UNITS,
    OperatingPoint,
    equilibrium,
    parameter_vector,
)
from .params import Model, parameter_keys
from .symbolic import casadi_function

__all__ = [
    "DYNAMIC_KEYS",
    "F_L",
    "P",
    "STATE_NAMES",
    "STATE_UNITS",
    "U",
    "X",
    "Z",
    "coefficient_function",
    "equilibrium",
    "F_f",
    "hydraulic_gain",
    "linearize",
    "OperatingPoint",
    "parameter_subs",
    "parameter_vector",
    "plant_function",
    "printed_reduced_form",
    "Q_un",
    "reduced_form",
    "ReducedForm",
    "rhs",
    "rhs_numeric",
]

#: SymPy symbol of every physical parameter, keyed ``"section.key"`` (all positive except
#: where zero is physical; SymPy's assumptions only help simplification).
_SYMBOL_NAMES = {
    "motor.resistance": "R",
    "motor.inductance": "L",
    "motor.torque_constant": "K_t",
    "motor.back_emf_constant": "K_e",
    "motor.inertia": "J_a",
    "motor.viscous_friction": "B_m",
    "motor.bus_voltage": "U_bus",
    "motor.current_limit": "I_max",
    "motor.friction_torque": "T_f",
    "pump.displacement": "D_p",
    "cylinder.area": "A",
    "cylinder.stroke": "x_stroke",
    "cylinder.volume": "V_0",
    "cylinder.leakage": "L_c",
    "cylinder.viscous_friction": "B_c",
    "cylinder.bulk_modulus": "beta_e",
    "load.mass": "M",
    "load.stiffness": "K_s",
    "load.force": "F_L0",
    "load.static_friction": "F_f0",
    "ratings.pressure": "p_rated",
    "ratings.speed": "v_rated",
    "ratings.force": "F_rated",
    "ratings.bandwidth_hz": "f_bw",
}
assert set(_SYMBOL_NAMES) == set(parameter_keys()), "every parameter needs a symbol"

P = {key: sp.Symbol(name, positive=True) for key, name in _SYMBOL_NAMES.items()}

X = sp.symbols("x1:6", real=True)
U = sp.Symbol("U", real=True)
#: Exogenous inputs: load force FL [N], friction force Ff [N], unmodelled flow loss [m^3/s].
F_L, F_f, Q_un = sp.symbols("F_L F_f Q_un", real=True)
#: Time derivatives of the load and friction forces [N/s], used by the reduced form.
dF_L, dF_f = sp.symbols("dF_L dF_f", real=True)
#: Reduced-form state z = [position, velocity, acceleration] and virtual input u = omega.
Z = sp.symbols("z1:4", real=True)
u_virtual = sp.Symbol("u", real=True)


def hydraulic_gain() -> sp.Expr:
    """k = 4 beta_e / V0 [Pa/m^3], the pressure-rate gain of Eq. 6."""
    return 4 * P["cylinder.bulk_modulus"] / P["cylinder.volume"]


@cache
def rhs() -> sp.Matrix:
    """The 5-state right-hand side f(x, U, FL, Ff, Q_un) as a SymPy column
    (docs/equations.md §1)."""
    x1, x2, x3, x4, x5 = X
    A, M = P["cylinder.area"], P["load.mass"]
    Ks, Bc = P["load.stiffness"], P["cylinder.viscous_friction"]
    Dp, Lc = P["pump.displacement"], P["cylinder.leakage"]
    Kt, Ke, Ja = P["motor.torque_constant"], P["motor.back_emf_constant"], P["motor.inertia"]
    Bm, Tf = P["motor.viscous_friction"], P["motor.friction_torque"]
    R, L = P["motor.resistance"], P["motor.inductance"]
    return sp.Matrix(
        [
            x2,
            (A * x3 - Ks * x1 - Bc * x2 - F_f - F_L) / M,
            hydraulic_gain() * (Dp * x4 - A * x2 - Lc * x3 - Q_un),
            (Kt * x5 - Bm * x4 - Dp * x3 - Tf) / Ja,
            (U - R * x5 - Ke * x4) / L,
        ]
    )


@dataclass(frozen=True)
class ReducedForm:
    """``z3' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd`` with SymPy coefficients (docs/equations.md §2).

    ``fd`` depends on ``F_L, F_f`` [N], their rates ``dF_L, dF_f`` [N/s] and ``Q_un`` [m^3/s].
    """

    g3: sp.Expr
    A1: sp.Expr
    A2: sp.Expr
    A3: sp.Expr
    fd: sp.Expr

    def as_dict(self) -> dict[str, sp.Expr]:
        """The five coefficients keyed by name."""
        return {"g3": self.g3, "A1": self.A1, "A2": self.A2, "A3": self.A3, "fd": self.fd}

    def numeric(self, model: Model, F_L_value=None, F_f_value=None) -> dict[str, sp.Expr]:
        """The coefficients with the model's values substituted (fd for a constant load)."""
        subs = parameter_subs(model)
        subs.update({dF_L: 0, dF_f: 0, Q_un: 0})
        subs[F_L] = model.load.force if F_L_value is None else F_L_value
        subs[F_f] = model.load.static_friction if F_f_value is None else F_f_value
        return {k: v.subs(subs) for k, v in self.as_dict().items()}

    def rhs(self) -> sp.Expr:
        """``g3 u + A3 z3 + A2 z2 + A1 z1 + fd`` in the symbols ``Z`` and ``u_virtual``."""
        z1, z2, z3 = Z
        return self.g3 * u_virtual + self.A3 * z3 + self.A2 * z2 + self.A1 * z1 + self.fd


@cache
def reduced_form() -> ReducedForm:
    """Derive the third-order form from the 5-state model, symbolically.

    z1 = x1, z2 = x2, z3 = x2' (the acceleration); z3' is computed as the Lie derivative of
    x2' along the vector field plus the explicit time dependence of FL(t), Ff(t); x3 is then
    eliminated through z3 = x2'(x). The coefficients of x4 (= u), z3, z2, z1 are read off and
    the remainder is fd. The result is checked to be affine in (u, z).
    """
    f = rhs()
    acc = f[1]
    jac = sp.Matrix([acc]).jacobian(X)
    dacc = (jac * f)[0] + sp.diff(acc, F_L) * dF_L + sp.diff(acc, F_f) * dF_f
    z1, z2, z3 = Z
    x3_of_z = sp.solve(sp.Eq(acc.subs({X[0]: z1, X[1]: z2}), z3), X[2])
    if len(x3_of_z) != 1:
        raise RuntimeError("reduction failed: acceleration is not invertible in dp")
    expr = sp.expand(dacc.subs({X[0]: z1, X[1]: z2, X[2]: x3_of_z[0], X[3]: u_virtual}))
    coeffs = {}
    for name, var in (("g3", u_virtual), ("A3", z3), ("A2", z2), ("A1", z1)):
        coeffs[name] = sp.simplify(sp.diff(expr, var))
    fd = sp.simplify(
        expr - coeffs["g3"] * u_virtual - coeffs["A3"] * z3 - coeffs["A2"] * z2
        - coeffs["A1"] * z1
    )
    leftover = set(fd.free_symbols) & {u_virtual, *Z, *X}
    if leftover or any(c.free_symbols & {u_virtual, *Z, *X} for c in coeffs.values()):
        raise RuntimeError(f"reduced form is not affine in (u, z): {leftover}")
    return ReducedForm(fd=fd, **coeffs)


def printed_reduced_form() -> ReducedForm:
    """Eq. 8–10 exactly as printed in the paper (for the errata report; docs/equations.md §2).

    The paper's Qun enters as a pressure rate; here it is kept as printed, A*beta_e/(M V0)*Qun.
    """
    A, M, V0 = P["cylinder.area"], P["load.mass"], P["cylinder.volume"]
    be, Dp, Lc = P["cylinder.bulk_modulus"], P["pump.displacement"], P["cylinder.leakage"]
    Ks, Bc = P["load.stiffness"], P["cylinder.viscous_friction"]
    return ReducedForm(
        g3=A * be * Dp / (M * V0),
        A1=-Ks * be * Lc / (M * V0) - Ks * Bc / M**2,
        A2=-be * Lc / (M * V0) - A**2 * be / (M * V0) - Ks / M,
        A3=-be * Lc / V0 - Bc / M,
        fd=A * be / (M * V0) * Q_un + (-dF_f - dF_L) / M + be * Lc / (M * V0) * (-dF_f - dF_L),
    )


def parameter_subs(model: Model) -> dict[sp.Symbol, float]:
    """``{symbol: value}`` for every parameter of ``model``."""
    return {P[key]: model.value(key) for key in parameter_keys()}


@cache
def coefficient_function() -> ca.Function:
    """``cm(p[15]) -> [g3, A1, A2, A3]``, the reduced form of :func:`reduced_form` as a CasADi
    function of the plant parameters (order :data:`DYNAMIC_KEYS`, :func:`parameter_vector`).

    Cached on disk (:mod:`eha_design.diskcache`, keyed by the code): a new process evaluates
    a new plant without the SymPy derivation (0.3-2 s with its imports)."""
    from ..diskcache import cached

    return cached("coefficient_function", (), _coefficient_function)


def _coefficient_function() -> ca.Function:
    red = reduced_form()
    return casadi_function("model_coeffs", [("p", [P[k] for k in DYNAMIC_KEYS])],
                           [("cm", [red.g3, red.A1, red.A2, red.A3])])


@cache
def plant_function() -> ca.Function:
    """CasADi ``f(x[5], U, p[15], FL, Ff, Qun) -> (dx[5], jac_x[5x5], jac_U[5])``.

    Generated from :func:`rhs`; ``p`` is ordered as :data:`DYNAMIC_KEYS`.
    """
    dyn = casadi_function(
        "eha_rhs",
        [("x", X), ("U", [U]), ("p", [P[k] for k in DYNAMIC_KEYS]),
         ("F_L", [F_L]), ("F_f", [F_f]), ("Q_un", [Q_un])],
        [("dx", list(rhs()))],
    )  # fmt: skip
    x, u_, p, fl, ff, q = (ca.SX.sym(n, dyn.size1_in(k)) for k, n in enumerate(dyn.name_in()))
    dx = dyn(x, u_, p, fl, ff, q)
    return ca.Function(
        "eha_plant", [x, u_, p, fl, ff, q], [dx, ca.jacobian(dx, x), ca.jacobian(dx, u_)],
        ["x", "U", "p", "F_L", "F_f", "Q_un"], ["dx", "jac_x", "jac_U"],
    )  # fmt: skip


def rhs_numeric(t: float, x, U_value: float, model: Model, F_L_value=None, F_f_value=0.0,
                Q_un_value=0.0) -> np.ndarray:
    """Plain ``rhs(t, x, u, params)`` for SciPy or python-control (evaluates the CasADi f)."""
    fl = model.load.force if F_L_value is None else F_L_value
    dx, _, _ = plant_function()(x, U_value, parameter_vector(model), fl, F_f_value, Q_un_value)
    return np.asarray(dx, dtype=float).ravel()


def linearize(model: Model, op: OperatingPoint | None = None):
    """The plant linearised at ``op`` (default: at rest at 0 m holding the model's load).

    Returns
    -------
    control.StateSpace
        Inputs ``U`` [V] and ``F_L`` [N]; outputs the five states; named signals.
    """
    import control

    op = equilibrium(model) if op is None else op
    p = parameter_vector(model)
    _, jx, ju = plant_function()(op.x, op.U, p, op.F_L, op.F_f, 0.0)
    fl = ca.SX.sym("fl")
    dx = plant_function()(op.x, op.U, p, fl, op.F_f, 0.0)[0]
    jfl = ca.Function("jfl", [fl], [ca.jacobian(dx, fl)])
    B = np.hstack([np.asarray(ju, dtype=float), np.asarray(jfl(op.F_L), dtype=float)])
    return control.ss(
        np.asarray(jx, dtype=float), B, np.eye(5), np.zeros((5, 2)),
        inputs=["U", "F_L"], outputs=list(STATE_NAMES), states=list(STATE_NAMES),
        name=system_name(model.name, prefix="eha_"),  # free text folded to [A-Za-z0-9_]
    )  # fmt: skip

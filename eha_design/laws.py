"""Sliding surfaces, reaching laws and the SMC / DV-SMC laws derived from them (SPEC §3).

The law is never typed in: :func:`derive_law` differentiates the sliding surface along the
reduced model ``z3' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd`` and solves "sigma' equals the
reaching law" for the virtual input ``u`` (the motor-speed reference, rad/s). The observer's
estimates then replace the states: ``z_i -> zh_i`` and ``fd -> fdh`` (the ESO's fourth state).
For the observer on the bare integrator chain the fourth state estimates the whole drift
``h = A3 z3 + A2 z2 + A1 z1 + fd``, which the law obtains by setting ``A1..A3 = 0`` and
``fd -> zh4`` (:func:`law_for_observer`).

Units (SI): e [m], delta [1/m^2], omega_n [rad/s], epsilon [m/s^3], phi [m/s^2], k_exp [1/s].

Examples
--------
>>> law = derive_law(dv_surface(), reaching_law("sign"))
>>> sorted(s.name for s in law.u.free_symbols)[:4]
['A1', 'A2', 'A3', 'delta']
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .errors import DesignError

# Reference and its derivatives [m, m/s, m/s^2, m/s^3].
xd, xd1, xd2, xd3 = sp.symbols("x_d xd_1 xd_2 xd_3", real=True)
# Reduced-model states (true values) and observer estimates [m, m/s, m/s^2].
z1, z2, z3 = sp.symbols("z1:4", real=True)
zh1, zh2, zh3, zh4 = sp.symbols("zh1:5", real=True)
# Reduced-model coefficients (their physical expressions come from plant.reduced_form()).
g3 = sp.Symbol("g3", positive=True)
A1, A2, A3 = sp.symbols("A1:4", real=True)
fd = sp.Symbol("f_d", real=True)
u = sp.Symbol("u", real=True)
# Gains.
omega_n = sp.Symbol("omega_n", positive=True)
xi = sp.Symbol("xi", positive=True)
xi_min, xi_max = sp.symbols("xi_min xi_max", nonnegative=True)
delta = sp.Symbol("delta", nonnegative=True)
epsilon = sp.Symbol("epsilon", nonnegative=True)
phi = sp.Symbol("phi", positive=True)
k_exp = sp.Symbol("k_exp", nonnegative=True)
# Error coordinates used while deriving: e, e', e''.
E0, E1, E2 = sp.symbols("e e_dot e_ddot", real=True)
sigma = sp.Symbol("sigma", real=True)

#: The errors in terms of states and reference (SPEC §3, Eq. 11).
ERRORS = {E0: z1 - xd, E1: z2 - xd1, E2: z3 - xd2}


def sat(s: sp.Expr) -> sp.Expr:
    """Saturation: s for |s| <= 1, sign(s) otherwise (Eq. 35, last case read as s <= -1)."""
    return sp.Max(-1, sp.Min(1, s))


@dataclass(frozen=True)
class Surface:
    """A sliding surface sigma(e, e', e'') and its name."""

    name: str
    sigma: sp.Expr
    gains: tuple[sp.Symbol, ...]

    def damping_coefficient(self) -> sp.Expr:
        """The coefficient of e' in sigma (2 xi omega_n, or gamma(e))."""
        return sp.diff(self.sigma, E1)


def classical_surface() -> Surface:
    """sigma = e'' + c1 e' + c2 e with c1 = 2 xi omega_n, c2 = omega_n^2 (Eq. 12, 17, 18)."""
    return Surface("smc", E2 + 2 * xi * omega_n * E1 + omega_n**2 * E0, (omega_n, xi))


def gamma(e: sp.Expr = E0) -> sp.Expr:
    """gamma(e) = 2 omega_n (xi_min + xi_max / (1 + delta e^2)) (Eq. 19), e in m."""
    return 2 * omega_n * (xi_min + xi_max / (1 + delta * e**2))


def dv_surface() -> Surface:
    """Damping-variable surface sigma_n = e'' + gamma(e) e' + omega_n^2 e (Eq. 19)."""
    return Surface("dvsmc", E2 + gamma(E0) * E1 + omega_n**2 * E0,
                   (omega_n, xi_min, xi_max, delta))


@dataclass(frozen=True)
class ReachingLaw:
    """sigma' = rate(sigma): 'sign', 'sat' (boundary layer phi) or 'exponential'."""

    name: str
    rate: sp.Expr


def reaching_law(kind: str = "sat") -> ReachingLaw:
    """The reaching law sigma' = ... (Eq. 13, Eq. 35 and the exponential law).

    - ``sign``: -epsilon sign(sigma)
    - ``sat``: -epsilon sat(sigma / phi)
    - ``exponential``: -epsilon sat(sigma / phi) - k_exp sigma
    """
    if kind == "sign":
        return ReachingLaw(kind, -epsilon * sp.sign(sigma))
    if kind == "sat":
        return ReachingLaw(kind, -epsilon * sat(sigma / phi))
    if kind == "exponential":
        return ReachingLaw(kind, -epsilon * sat(sigma / phi) - k_exp * sigma)
    raise DesignError(f"reaching law must be 'sign', 'sat' or 'exponential'; received {kind!r}")


def surface_rate(surface: Surface, control: sp.Expr = u) -> sp.Expr:
    """sigma' along the reduced model, in states, reference and ``control``.

    d/dt sigma(e, e', e'') = sigma_e e' + sigma_e' e'' + sigma_e'' e''', where
    e''' = z3' - xd''' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd - xd'''.
    """
    e3 = g3 * control + A3 * z3 + A2 * z2 + A1 * z1 + fd - xd3
    rate = (sp.diff(surface.sigma, E0) * E1 + sp.diff(surface.sigma, E1) * E2
            + sp.diff(surface.sigma, E2) * e3)
    return rate.subs(ERRORS)


@dataclass(frozen=True)
class Law:
    """A derived control law u = u(reference, states, model, gains) and how it was obtained."""

    surface: Surface
    reaching: ReachingLaw
    #: The law in true states z1..z3 and fd.
    u_exact: sp.Expr
    #: The law with the observer's estimates zh1..zh4 (zh4 estimates fd).
    u: sp.Expr
    #: sigma in terms of the estimates.
    sigma: sp.Expr


def _to_estimates(expr: sp.Expr) -> sp.Expr:
    return expr.subs({z1: zh1, z2: zh2, z3: zh3, fd: zh4}, simultaneous=True)


def derive_law(surface: Surface, reaching: ReachingLaw) -> Law:
    """Solve sigma'(u) = reaching rate for u, symbolically.

    Raises
    ------
    DesignError
        If sigma' is not affine in u with a non-zero coefficient (no law exists).
    """
    rate = surface_rate(surface)
    coeff = sp.diff(rate, u)
    if coeff == 0 or sp.diff(coeff, u) != 0:
        raise DesignError(
            f"surface {surface.name}: sigma' is not affine in u (coefficient {coeff})"
        )
    sigma_expr = surface.sigma.subs(ERRORS)
    target = reaching.rate.subs(sigma, sigma_expr)
    # sigma' = coeff * u + rest is affine in u: u = (target - rest) / coeff, no solver needed.
    u_exact = (target - rate.subs(u, 0)) / coeff
    return Law(surface, reaching, u_exact, _to_estimates(u_exact), _to_estimates(sigma_expr))


def law_for_observer(law: Law, variant: str) -> sp.Expr:
    """The law in estimates for an ESO ``variant``: 'model' (zh4 = fd) or 'integrator'.

    With the integrator-chain ESO, zh4 estimates the whole drift h; the model terms are then
    not used by the law (A1..A3 -> 0).
    """
    if variant == "model":
        return law.u
    if variant == "integrator":
        return law.u.subs({A1: 0, A2: 0, A3: 0})
    raise DesignError(f"observer variant must be 'model' or 'integrator'; received {variant!r}")


def smc_law(kind: str = "sat") -> Law:
    """The classical SMC law (derived)."""
    return derive_law(classical_surface(), reaching_law(kind))


def dvsmc_law(kind: str = "sat") -> Law:
    """The DV-SMC law (derived)."""
    return derive_law(dv_surface(), reaching_law(kind))


def printed_eq14() -> sp.Expr:
    """Eq. 14 exactly as printed: u* = g3^-1 (xd''' - A3 z3 - A2 z2 - A1 z1 + c1 e'' + c2 e')
    - epsilon sign(sigma), with z -> estimates (for the errata and the failure study)."""
    c1, c2 = 2 * xi * omega_n, omega_n**2
    s = classical_surface().sigma.subs(ERRORS)
    expr = (xd3 - A3 * z3 - A2 * z2 - A1 * z1 + c1 * E2 + c2 * E1) / g3 - epsilon * sp.sign(s)
    return _to_estimates(expr.subs(ERRORS))


def printed_eq21() -> sp.Expr:
    """Eq. 21 exactly as printed (SPEC §3 lists its slips)::

        u* = u*_d + g3^-1 [ -4 omega_n e e' xi_max / (1 + delta e^2)^2 + omega_n^2 e'
                            + gamma(e) e' ] + epsilon sign(sigma_n)
        u*_d = g3^-1 (xd''' - A3 z3 - A2 z2 - A1 z1 - fd)

    (The extracted text shows xd with two dots in u*_d; for the steps studied xd' = xd'' =
    xd''' = 0, so this does not change the result.)
    """
    s = dv_surface().sigma.subs(ERRORS)
    ud = (xd3 - A3 * z3 - A2 * z2 - A1 * z1 - fd) / g3
    bracket = (-4 * omega_n * E0 * E1 * xi_max / (1 + delta * E0**2) ** 2
               + omega_n**2 * E1 + gamma(E0) * E1)
    expr = ud + bracket / g3 + epsilon * sp.sign(s)
    return _to_estimates(expr.subs(ERRORS))

"""Sliding surfaces, reaching laws and the SMC / DV-SMC laws derived from them
(docs/equations.md §3).

The law is never typed in: :func:`derive_law` differentiates the sliding surface along the
reduced model ``z3' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd`` and solves "sigma' equals the
reaching law" for the virtual input ``u`` (the motor-speed reference, rad/s). The observer's
estimates then replace the states: ``z_i -> zh_i`` and ``fd -> fdh`` (the ESO's fourth state).
For the observer on the bare integrator chain the fourth state estimates the whole drift
``h = A3 z3 + A2 z2 + A1 z1 + fd``, which the law obtains by setting ``A1..A3 = 0`` and
``fd -> zh4`` (:func:`law_for_observer`).

Units (SI): e [m], delta [1/m^2], omega_n [rad/s], epsilon [m/s^3], phi [m/s^2], k_exp [1/s].

Conventions shared by the simulation and the export (:mod:`eha_design.export`):

- law inputs :data:`LAW_INPUTS` = ``[xd, xd1, xd2, xd3, zh1, zh2, zh3, zh4]``
  [m, m/s, m/s^2, m/s^3, m, m/s, m/s^2, m/s^3]; law outputs ``[u (rad/s), sigma (m/s^2)]``;
- model coefficients :data:`MODEL_COEFFS` = ``[g3, A1, A2, A3]``
  [(m/s^3)/(rad/s), 1/s^3, 1/s^2, 1/s] (:func:`model_coefficients`);
- gains :data:`GAINS` per law kind: DV-SMC ``[omega_n, xi_min, xi_max, delta, epsilon, phi,
  k_exp]``, SMC ``[omega_n, xi, epsilon, phi, k_exp]`` (:func:`gain_vector`).

Besides the continuous-time laws, :func:`sampled_law` derives a sampled-data law: ``u[k]`` is
chosen on the reduced model discretised exactly (ZOH) over one sample so that
``sigma[k+1] = sigma[k] + Ts * rate(sigma[k])`` (Gao's discrete reaching law).

Examples
--------
>>> law = derive_law(dv_surface(), reaching_law("sign"))
>>> sorted(s.name for s in law.u.free_symbols)[:4]
['A1', 'A2', 'A3', 'delta']
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np
import sympy as sp

from ..choices import ObserverVariant, Reaching
from ..errors import DesignError
from ..model.symbolic import casadi_function, to_casadi
from .numeric import (
    _BLOCK,
    LAW_GAIN_NAMES,
    LAW_KINDS,
    _block,
    _check_kind,
    controller_coefficients,
    gain_vector,
    model_coefficients,
)
from .zoh import zoh, zoh_casadi

__all__ = [
    "A1",
    "A2",
    "A3",
    "E0",
    "E1",
    "E2",
    "ERRORS",
    "ESTIMATES",
    "GAIN_UNITS",
    "GAINS",
    "GAM",
    "GAMD",
    "LAW_INPUT_MEANINGS",
    "LAW_INPUT_NAMES",
    "LAW_INPUT_UNITS",
    "LAW_INPUTS",
    "LAW_KINDS",
    "LAW_OUTPUT_MEANINGS",
    "LAW_OUTPUT_NAMES",
    "LAW_OUTPUT_UNITS",
    "MODEL_COEFF_UNITS",
    "MODEL_COEFFS",
    "PHI",
    "REFERENCE",
    "TS",
    "ZOH_SYMBOLS",
    "classical_surface",
    "controller_coefficients",
    "derive_law",
    "dv_surface",
    "dvsmc_law",
    "gain_vector",
    "gamma",
    "Law",
    "law_casadi",
    "law_expressions",
    "law_for_observer",
    "law_numeric",
    "model_coefficients",
    "printed_eq14",
    "printed_eq21",
    "reaching_law",
    "ReachingLaw",
    "reduced_model_matrices",
    "reduced_model_rhs",
    "reference_prediction",
    "sampled_law",
    "sampled_law_casadi",
    "SampledLaw",
    "sat",
    "smc_law",
    "Surface",
    "surface_parts",
    "surface_rate",
    "zoh_reduced",
    "zoh_vector",
]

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

#: The errors in terms of states and reference (docs/equations.md §3, Eq. 11).
ERRORS = {E0: z1 - xd, E1: z2 - xd1, E2: z3 - xd2}

#: Law inputs (reference and observer estimates) and their units; see the module docstring.
REFERENCE = (xd, xd1, xd2, xd3)
ESTIMATES = (zh1, zh2, zh3, zh4)
LAW_INPUTS = REFERENCE + ESTIMATES
LAW_INPUT_NAMES = ("xd", "xd1", "xd2", "xd3", "zh1", "zh2", "zh3", "zh4")
LAW_INPUT_UNITS = ("m", "m/s", "m/s^2", "m/s^3", "m", "m/s", "m/s^2", "m/s^3")
LAW_INPUT_MEANINGS = (
    "position reference", "reference velocity", "reference acceleration", "reference jerk",
    "ESO estimate of the position", "ESO estimate of the velocity",
    "ESO estimate of the acceleration",
    "ESO estimate of the disturbance (fd for the 'model' ESO, the whole drift h for "
    "'integrator')",
)
LAW_OUTPUT_NAMES = ("u", "sigma")
LAW_OUTPUT_UNITS = ("rad/s", "m/s^2")
LAW_OUTPUT_MEANINGS = ("motor-speed reference u*", "sliding variable (in estimates)")
#: Reduced-model coefficients, the ``model_coeffs`` input of the CasADi builders.
MODEL_COEFFS = (g3, A1, A2, A3)
MODEL_COEFF_UNITS = ("(m/s^3)/(rad/s)", "1/s^3", "1/s^2", "1/s")
#: Gain symbols per law kind, in the order of the ``gains`` input and of :func:`gain_vector`.
GAINS = {
    "dvsmc": (omega_n, xi_min, xi_max, delta, epsilon, phi, k_exp),
    "smc": (omega_n, xi, epsilon, phi, k_exp),
    "eq21": (omega_n, xi_min, xi_max, delta, epsilon, phi, k_exp),
    "eq14": (omega_n, xi, epsilon, phi, k_exp),
}
GAIN_UNITS = {"omega_n": "rad/s", "xi": "-", "xi_min": "-", "xi_max": "-", "delta": "1/m^2",
              "epsilon": "m/s^3", "phi": "m/s^2", "k_exp": "1/s"}
assert {k: tuple(s.name for s in v) for k, v in GAINS.items()} == LAW_GAIN_NAMES


def reduced_model_rhs(control: sp.Expr = u) -> sp.Matrix:
    """The reduced model ``z' = [z2, z3, g3 u + A3 z3 + A2 z2 + A1 z1 + fd]``
    (docs/equations.md §2)."""
    return sp.Matrix([z2, z3, g3 * control + A3 * z3 + A2 * z2 + A1 * z1 + fd])


def reduced_model_matrices() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """``(A, B, E)`` of ``z' = A z + B u + E fd``, by differentiating :func:`reduced_model_rhs`."""
    f = reduced_model_rhs()
    return f.jacobian([z1, z2, z3]), f.jacobian([u]), f.jacobian([fd])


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
    raise Reaching.error("reaching law", kind)


def surface_rate(surface: Surface, control: sp.Expr = u) -> sp.Expr:
    """sigma' along the reduced model, in states, reference and ``control``.

    d/dt sigma(e, e', e'') = sigma_e e' + sigma_e' e'' + sigma_e'' e''', where
    e''' = z3' - xd''' = g3 u + A3 z3 + A2 z2 + A1 z1 + fd - xd'''.
    """
    e3 = reduced_model_rhs(control)[2] - xd3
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
    raise ObserverVariant.error("observer variant", variant)


@cache
def smc_law(kind: str = "sat") -> Law:
    """The classical SMC law (derived; cached per reaching law)."""
    return derive_law(classical_surface(), reaching_law(kind))


@cache
def dvsmc_law(kind: str = "sat") -> Law:
    """The DV-SMC law (derived; cached per reaching law)."""
    return derive_law(dv_surface(), reaching_law(kind))


def _switching(reaching: str, s: sp.Expr) -> sp.Expr:
    """``-rate(s)`` of a reaching law: ``epsilon sign(s)`` for 'sign' (the printed term)."""
    return -reaching_law(reaching).rate.subs(sigma, s)


def printed_eq14(reaching: str = "sign") -> sp.Expr:
    """Eq. 14 exactly as printed: u* = g3^-1 (xd''' - A3 z3 - A2 z2 - A1 z1 + c1 e'' + c2 e')
    - epsilon sign(sigma), with z -> estimates (for the errata and the failure study).

    ``reaching`` other than 'sign' replaces the printed ``epsilon sign(sigma)`` by
    ``-rate(sigma)`` of that reaching law, in the same place and with the same sign.
    """
    c1, c2 = 2 * xi * omega_n, omega_n**2
    s = classical_surface().sigma.subs(ERRORS)
    expr = (xd3 - A3 * z3 - A2 * z2 - A1 * z1 + c1 * E2 + c2 * E1) / g3 - _switching(reaching, s)
    return _to_estimates(expr.subs(ERRORS))


def printed_eq21(reaching: str = "sign") -> sp.Expr:
    """Eq. 21 exactly as printed (docs/equations.md §3 lists its slips)::

        u* = u*_d + g3^-1 [ -4 omega_n e e' xi_max / (1 + delta e^2)^2 + omega_n^2 e'
                            + gamma(e) e' ] + epsilon sign(sigma_n)
        u*_d = g3^-1 (xd''' - A3 z3 - A2 z2 - A1 z1 - fd)

    (The extracted text shows xd with two dots in u*_d; for the steps studied xd' = xd'' =
    xd''' = 0, so this does not change the result.) ``reaching`` as in :func:`printed_eq14`.
    """
    s = dv_surface().sigma.subs(ERRORS)
    ud = (xd3 - A3 * z3 - A2 * z2 - A1 * z1 - fd) / g3
    bracket = (-4 * omega_n * E0 * E1 * xi_max / (1 + delta * E0**2) ** 2
               + omega_n**2 * E1 + gamma(E0) * E1)
    expr = ud + bracket / g3 + _switching(reaching, s)
    return _to_estimates(expr.subs(ERRORS))


# --------------------------------------------------------------------------- numeric helpers


@cache
def law_expressions(kind: str, reaching: str = "sat", variant: str = "model"
                    ) -> tuple[sp.Expr, sp.Expr]:
    """``(u, sigma)`` in :data:`LAW_INPUTS`, :data:`MODEL_COEFFS` and ``GAINS[kind]``.

    Parameters
    ----------
    kind : {"smc", "dvsmc", "eq14", "eq21"}
        Derived classical / damping-variable law, or the paper's printed Eq. 14 / Eq. 21.
    reaching : {"sign", "sat", "exponential"}
    variant : {"model", "integrator"}
        ESO variant (:func:`law_for_observer`; for the printed laws ``A1..A3 -> 0`` likewise).

    Examples
    --------
    >>> u_expr, s_expr = law_expressions("smc", "sign", "integrator")
    >>> sorted(map(str, s_expr.free_symbols))
    ['omega_n', 'x_d', 'xd_1', 'xd_2', 'xi', 'zh1', 'zh2', 'zh3']
    """
    _check_kind(kind)
    reaching_law(reaching)  # validates the name
    ObserverVariant.parse(variant, "observer variant")
    if kind in ("smc", "dvsmc"):
        law = smc_law(reaching) if kind == "smc" else dvsmc_law(reaching)
        return law_for_observer(law, variant), law.sigma
    surface = classical_surface() if kind == "eq14" else dv_surface()
    u_expr = printed_eq14(reaching) if kind == "eq14" else printed_eq21(reaching)
    if variant == "integrator":
        u_expr = u_expr.subs({A1: 0, A2: 0, A3: 0})
    return u_expr, _to_estimates(surface.sigma.subs(ERRORS))


def law_numeric(law_expr, model, design_block, *, kind: str | None = None,
                Ts: float | None = None, variant: str = "model") -> sp.Expr:
    """Substitute the model's ``g3, A1..A3`` and a design block's gains into a law.

    Parameters
    ----------
    law_expr : sympy.Expr or Law or SampledLaw
        A law in estimates (``Law.u`` is taken from a :class:`Law`).
    model : Model
    design_block : DVSMCGains or SMCGains (or a Design, with ``kind``)
    kind : str, optional
        Law kind, needed only when ``design_block`` is a whole Design.
    Ts : float, optional
        Sample time [s]; needed when the expression holds the ZOH symbols of
        :func:`sampled_law` (they are then replaced by :func:`zoh_vector` for ``variant``).

    Returns
    -------
    sympy.Expr
        An expression in :data:`LAW_INPUTS` only.

    Raises
    ------
    DesignError
        If a symbol other than :data:`LAW_INPUTS` is left.
    """
    expr = law_expr.u if isinstance(law_expr, Law | SampledLaw) else sp.sympify(law_expr)
    if kind is not None:
        design_block = _block(design_block, kind)
    subs = dict(zip(MODEL_COEFFS, (sp.Float(v) for v in model_coefficients(model)),
                    strict=True))
    gain_syms = {s for syms in GAINS.values() for s in syms}
    for s in gain_syms:
        if hasattr(design_block, s.name):
            subs[s] = sp.Float(float(getattr(design_block, s.name)))
    if expr.free_symbols & set(ZOH_SYMBOLS):
        if Ts is None:
            raise DesignError("law_numeric: the law holds ZOH symbols; give the sample time Ts")
        subs.update(zip(ZOH_SYMBOLS, (sp.Float(v) for v in
                                      zoh_vector(model_coefficients(model), Ts, variant)),
                        strict=True))
    if TS in expr.free_symbols:
        if Ts is None:
            raise DesignError("law_numeric: the law holds the sample time T_s; give Ts")
        subs[TS] = sp.Float(float(Ts))
    out = expr.xreplace(subs)
    left = out.free_symbols - set(LAW_INPUTS)
    if left:
        raise DesignError(f"law_numeric: no value for {', '.join(sorted(map(str, left)))} "
                          f"(design block {type(design_block).__name__})")
    return out


def law_casadi(kind: str, reaching: str | None = None, variant: str | None = None,
               with_params: bool = True, *, model=None, design=None) -> ca.Function:
    """The law as a ``casadi.Function`` (SX), generated from :func:`law_expressions`.

    Parameters
    ----------
    kind : {"smc", "dvsmc", "eq14", "eq21"}
    reaching, variant : str, optional
        Default: the design's (``design.<block>.reaching``, ``design.observer.variant``), else
        "sat" and "model".
    with_params : bool
        True: ``f(ref[4], zh[4], model_coeffs[4], gains[k]) -> (u, sigma)`` with every gain an
        input (order :data:`GAINS`), for differentiation with respect to gains. False:
        ``f(in[8]) -> (out[2])`` in the :data:`LAW_INPUTS` convention with ``model`` and
        ``design`` baked in as numbers.

    Examples
    --------
    >>> f = law_casadi("smc", "sat", "model")
    >>> f.name_in()
    ['ref', 'zh', 'model_coeffs', 'gains']
    """
    _check_kind(kind)
    if reaching is None:
        reaching = getattr(getattr(design, _BLOCK[kind], None), "reaching", "sat")
    if variant is None:
        variant = getattr(getattr(design, "observer", None), "variant", "model")
    u_expr, s_expr = law_expressions(kind, reaching, variant)
    name = f"law_{kind}_{reaching}_{variant}"
    if with_params:
        return casadi_function(name, [("ref", REFERENCE), ("zh", ESTIMATES),
                                      ("model_coeffs", MODEL_COEFFS), ("gains", GAINS[kind])],
                               [("u", [u_expr]), ("sigma", [s_expr])])
    if model is None or design is None:
        raise DesignError("law_casadi(with_params=False) needs model= and design=")
    block = _block(design, kind)
    exprs = [law_numeric(e, model, block) for e in (u_expr, s_expr)]
    return casadi_function(name, [("in", LAW_INPUTS)], [("out", exprs)])


# --------------------------------------------------------------------------- sampled-data law

#: Sample time symbol [s].
TS = sp.Symbol("T_s", positive=True)
#: ZOH matrices of the reduced model over one sample: z[k+1] = PHI z[k] + GAM u[k] + GAMD fd[k].
PHI = sp.Matrix(3, 3, lambda i, j: sp.Symbol(f"Phi{i + 1}{j + 1}", real=True))
GAM = sp.Matrix([sp.Symbol(f"Gamma{i + 1}", real=True) for i in range(3)])
GAMD = sp.Matrix([sp.Symbol(f"Gammad{i + 1}", real=True) for i in range(3)])
#: The 15 ZOH symbols in the order of :func:`zoh_vector`: PHI row-major, GAM, GAMD.
ZOH_SYMBOLS = tuple(PHI) + tuple(GAM) + tuple(GAMD)


@dataclass(frozen=True)
class SampledLaw:
    """A sampled-data law u[k] and the quantities it was derived from (all in estimates).

    ``sigma_next`` is the predicted frozen-surface value at k+1 as a function of the symbol
    :data:`u`; ``target`` is the discrete reaching law ``sigma + Ts rate(sigma)``.
    """

    surface: Surface
    reaching: ReachingLaw
    Ts: sp.Expr
    u: sp.Expr
    sigma: sp.Expr
    sigma_next: sp.Expr
    target: sp.Expr


def reference_prediction(Ts=TS) -> sp.Matrix:
    """``[xd, xd', xd''](k+1)`` from the reference at k with the jerk ``xd'''`` held over Ts.

    The exact ZOH of the triple integrator xd''' -> xd'' -> xd' -> xd, derived by SymPy's
    matrix exponential (the augmented matrix is nilpotent, so the series is finite).
    """
    M = sp.zeros(4, 4)
    M[0, 1] = M[1, 2] = M[2, 3] = 1
    E = (M * Ts).exp()
    return E[:3, :] * sp.Matrix(REFERENCE)


def surface_parts(surface: Surface) -> tuple[sp.Expr, sp.Expr]:
    """``(D(e), K)`` with ``sigma = e'' + D(e) e' + K e`` (checked), for freezing D over Ts."""
    D = sp.diff(surface.sigma, E1)
    K = sp.diff(surface.sigma, E0).subs(E1, 0)
    if (sp.diff(surface.sigma, E2) != 1 or sp.diff(D, E1, E2) != 0 or K.has(E0, E1, E2)
            or sp.cancel(surface.sigma - (E2 + D * E1 + K * E0)) != 0):
        raise DesignError(f"surface {surface.name} is not of the form e'' + D(e) e' + K e")
    return D, K


@cache
def sampled_law(surface_kind: str = "dvsmc", reaching: str = "sat", Ts=TS) -> SampledLaw:
    """Sampled-data SMC / DV-SMC law on the exactly discretised reduced model.

    Over one sample the motor-speed command u[k] and the disturbance estimate zh4 are held
    (zero-order hold), so the reduced model is exactly ``z[k+1] = PHI z[k] + GAM u[k] +
    GAMD fd[k]`` (:data:`PHI`, :data:`GAM`, :data:`GAMD` symbols; numbers from
    :func:`zoh_vector`). The reference is predicted with its jerk held
    (:func:`reference_prediction`). The surface is evaluated at k+1 with its damping
    coefficient **frozen** at its value at k (for the DV surface ``gamma(e[k])``; the classical
    surface is linear, nothing to freeze)::

        sigma_f[k+1] = e''[k+1] + D(e[k]) e'[k+1] + K e[k+1]

    and u[k] makes it equal to the discrete reaching law (the forward-Euler image of the
    continuous one; Gao's law for 'exponential')::

        sigma_f[k+1] = sigma[k] + Ts rate(sigma[k])
                     = (1 - k_exp Ts) sigma[k] - epsilon Ts sat(sigma[k] / phi)

    sigma_f[k+1] is affine in u[k], so u[k] follows without a solver. All states are the
    observer's estimates at k; for the 'integrator' ESO use :func:`zoh_vector` with that
    variant (A1..A3 = 0, zh4 = h).

    Parameters
    ----------
    surface_kind : {"smc", "dvsmc"}
    reaching : {"sign", "sat", "exponential"}
    Ts : float or sympy.Symbol
        Sample time [s] (default the symbol :data:`TS`).

    Examples
    --------
    >>> law = sampled_law("smc", "sign")
    >>> sp.diff(law.sigma_next, u) == sum(c * g for c, g in zip([omega_n**2,
    ...     2 * omega_n * xi, 1], GAM))
    True
    """
    if surface_kind not in ("smc", "dvsmc"):
        raise DesignError(f"surface_kind must be 'smc' or 'dvsmc'; received {surface_kind!r}")
    Ts = sp.sympify(Ts)
    if Ts.is_number and not Ts > 0:
        raise DesignError(f"sample time Ts must be > 0 s; received {Ts}")
    surface = classical_surface() if surface_kind == "smc" else dv_surface()
    reach = reaching_law(reaching)
    D, K = surface_parts(surface)
    zk = sp.Matrix([zh1, zh2, zh3])
    ek = zk - sp.Matrix(REFERENCE[:3])
    e_next = PHI * zk + GAM * u + GAMD * zh4 - reference_prediction(Ts)
    sigma_next = e_next[2] + D.subs(E0, ek[0]) * e_next[1] + K * e_next[0]
    sigma_k = surface.sigma.subs({E0: ek[0], E1: ek[1], E2: ek[2]}, simultaneous=True)
    target = sigma_k + Ts * reach.rate.subs(sigma, sigma_k)
    coeff = sp.diff(sigma_next, u)
    u_k = (target - sigma_next.subs(u, 0)) / coeff
    return SampledLaw(surface, reach, Ts, u_k, sigma_k, sigma_next, target)


def _reduced_numeric(model_coeffs, variant: str) -> tuple[np.ndarray, np.ndarray]:
    ObserverVariant.parse(variant, "observer variant")
    c = np.asarray(model_coeffs, dtype=float).ravel()
    if c.shape != (4,) or not np.all(np.isfinite(c)):
        raise DesignError(f"model_coeffs must be 4 finite numbers [g3, A1, A2, A3]; received "
                          f"{model_coeffs!r}")
    if variant == "integrator":
        c = np.array([c[0], 0.0, 0.0, 0.0])
    A, B, E = reduced_model_matrices()
    subs = dict(zip(MODEL_COEFFS, c, strict=True))
    An = np.array(A.subs(subs), dtype=float)
    Bn = np.array(B.row_join(E).subs(subs), dtype=float)
    return An, Bn


def zoh_reduced(model_coeffs, Ts: float, variant: str = "model"
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ZOH ``(Phi[3x3], Gamma[3], Gamma_d[3])`` of the reduced model over ``Ts`` [s].

    For ``variant="integrator"`` A1..A3 are set to 0 (the chain the integrator ESO assumes;
    its zh4 is the whole drift h).

    Examples
    --------
    >>> Phi, G, Gd = zoh_reduced([2.0, 0.0, 0.0, 0.0], 0.1, "integrator")
    >>> round(float(G[0]), 12), round(float(Gd[2]), 12)  # g3 Ts^3 / 6, Ts
    (0.000333333333, 0.1)
    """
    An, Bn = _reduced_numeric(model_coeffs, variant)
    Phi, Gam = zoh(An, Bn, Ts)
    return Phi, Gam[:, 0], Gam[:, 1]


def zoh_vector(model_coeffs, Ts: float, variant: str = "model") -> np.ndarray:
    """The 15 numbers for :data:`ZOH_SYMBOLS` (PHI row-major, GAM, GAMD)."""
    Phi, G, Gd = zoh_reduced(model_coeffs, Ts, variant)
    return np.concatenate([Phi.ravel(), G, Gd])


def sampled_law_casadi(surface_kind: str, reaching: str = "sat", variant: str = "model",
                       Ts: float = 0.005, with_params: bool = True, *, model=None,
                       design=None) -> ca.Function:
    """The sampled-data law of :func:`sampled_law` as a ``casadi.Function`` (SX).

    with_params=True: ``f(ref[4], zh[4], model_coeffs[4], gains[k]) -> (u, sigma)``, the same
    signature as :func:`law_casadi`; the ZOH matrices are computed inside from
    ``model_coeffs`` and the fixed ``Ts`` by :func:`eha_design.zoh.zoh_casadi` (Taylor +
    scaling and squaring, differentiable). with_params=False: ``f(in[8]) -> (out[2])`` with the
    ZOH matrices from scipy and the gains baked in.
    """
    law = sampled_law(surface_kind, reaching, TS)
    kind = surface_kind
    name = f"sampled_law_{kind}_{reaching}_{variant}"
    if with_params:
        values: dict = {}
        ref, zh = ca.SX.sym("ref", 4), ca.SX.sym("zh", 4)
        cm, k = ca.SX.sym("model_coeffs", 4), ca.SX.sym("gains", len(GAINS[kind]))
        values.update({s: ref[i] for i, s in enumerate(REFERENCE)})
        values.update({s: zh[i] for i, s in enumerate(ESTIMATES)})
        values.update({s: k[i] for i, s in enumerate(GAINS[kind])})
        cm_eff = cm if variant == "model" else ca.vertcat(cm[0], 0, 0, 0)
        values.update({s: cm_eff[i] for i, s in enumerate(MODEL_COEFFS)})
        A, B, E = reduced_model_matrices()
        An = ca.vertcat(*[ca.horzcat(*to_casadi(list(A.row(i)), values)) for i in range(3)])
        Bn = ca.vertcat(*[ca.horzcat(*to_casadi(list(B.row_join(E).row(i)), values))
                          for i in range(3)])
        Phi, Gam = zoh_casadi(An, Bn, float(Ts))
        zvals = [Phi[i, j] for i in range(3) for j in range(3)] + [Gam[i, 0] for i in range(3)] \
            + [Gam[i, 1] for i in range(3)]
        values.update(dict(zip(ZOH_SYMBOLS, zvals, strict=True)))
        values[TS] = float(Ts)
        u_ca, s_ca = to_casadi([law.u, law.sigma], values)
        return ca.Function(name, [ref, zh, cm, k], [u_ca, s_ca],
                           ["ref", "zh", "model_coeffs", "gains"], ["u", "sigma"])
    if model is None or design is None:
        raise DesignError("sampled_law_casadi(with_params=False) needs model= and design=")
    block = _block(design, kind)
    exprs = [law_numeric(e, model, block, Ts=Ts, variant=variant) for e in (law.u, law.sigma)]
    return casadi_function(name, [("in", LAW_INPUTS)], [("out", exprs)])

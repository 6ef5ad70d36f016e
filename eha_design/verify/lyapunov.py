"""Lyapunov arguments for the sliding-mode laws, derived symbolically, and the ε bound
(docs/equations.md §5).

* :func:`reaching_rate` — with ``V = sigma^2 / 2`` and the derived law substituted into
  ``sigma'`` along the exact reduced model, ``V' = sigma * rate(sigma)``: ``-epsilon |sigma|``
  for the sign law, ``-epsilon sigma^2 / phi`` inside the boundary layer of the sat law
  (``- k_exp sigma^2`` more for the exponential law). The residual ``sigma' - rate(sigma)`` is
  returned and is identically zero.
* :func:`estimation_residual` — with the law fed by observer estimates,
  ``sigma' = rate(sigma_hat) + G1 + E1``: E1 collects the model / disturbance estimation errors,
  G1 the errors entering through the surface (docs/equations.md §5), both derived symbolically
  in the errors
  ``ez = z - zh`` and ``ez4`` (fd - zh4 for the model ESO, h - zh4 for the bare chain).
* :func:`epsilon_bound` — a numeric bound on ``|G1 + E1|``, hence the ε needed for
  ``V' <= -(epsilon - |G1 + E1|) |sigma| < 0``. How the observer errors are bounded: the ESO
  error obeys ``ez' = F ez + b d`` with ``d`` the rate of the estimated disturbance (``fd'``
  for the model ESO, ``h'`` for the bare chain); for ``|d| <= D`` every linear combination
  ``c ez`` is bounded by ``||c (sI - F)^-1 b||_L1 * D`` (the L1 norm of the impulse response is
  the exact peak-to-peak gain; zero initial error, i.e. after the observer transient). ``D``
  comes from :func:`disturbance_rate_bound` (load-force rates and a motion envelope).
* :func:`printed_law_counterexample` — for the printed Eq. 21 (and Eq. 14) a point arbitrarily
  close to the sliding surface where ``V' > 0``.
* :func:`surface_lyapunov` — on the DV surface ``W = (e'^2 + omega_n^2 e^2) / 2`` gives
  ``W' = -gamma(e) e'^2``: the surface dynamics are stable for every ``gamma(e) > 0``.

Examples
--------
>>> r = reaching_rate("dvsmc", "sign")
>>> r.residual, r.Vdot
(0, -epsilon*Abs(sigma))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np
import sympy as sp
from scipy.linalg import expm

from ..choices import ObserverVariant
from ..controller import laws as L
from ..controller.observer import error_matrix_numeric, observer_gains
from ..errors import DesignError
from ..model.plant import F_L, F_f, Q_un, dF_f, dF_L, parameter_subs, reduced_form

__all__ = [
    "EZ",
    "H_DRIFT",
    "Counterexample",
    "default_envelope",
    "disturbance_rate_bound",
    "Envelope",
    "epsilon_bound",
    "EpsilonBound",
    "estimation_residual",
    "EstimationResidual",
    "l1_norms",
    "measured_error_bounds",
    "mismatch_rate_bound",
    "printed_law_counterexample",
    "reaching_rate",
    "ReachingRate",
    "surface_lyapunov",
    "true_reduced_states",
]

#: Estimation errors z_i - zh_i [m, m/s, m/s^2] and of the disturbance state [m/s^3].
EZ = sp.symbols("ez1:5", real=True)
#: The drift h = A3 z3 + A2 z2 + A1 z1 + fd that the bare-chain ESO estimates [m/s^3].
H_DRIFT = L.reduced_model_rhs(0)[2]


def _surface(kind: str) -> L.Surface:
    if kind == "smc":
        return L.classical_surface()
    if kind == "dvsmc":
        return L.dv_surface()
    raise DesignError(f"law kind must be 'smc' or 'dvsmc'; received {kind!r}")


def _abs_sign(expr: sp.Expr, x: sp.Symbol) -> sp.Expr:
    """Rewrite sign(x) as |x| / x (exact wherever it is multiplied by x, as in V')."""
    return sp.expand(expr.subs(sp.sign(x), sp.Abs(x) / x))


@dataclass(frozen=True)
class ReachingRate:
    """``V = sigma^2 / 2`` under the exact law: ``Vdot`` in the symbol ``sigma``."""

    kind: str
    reaching: str
    #: ``sigma' - rate(sigma)`` with the law substituted along the exact model (0).
    residual: sp.Expr
    Vdot: sp.Expr
    #: ``Vdot`` inside the boundary layer ``|sigma| <= phi`` (sat / exponential), else None.
    Vdot_layer: sp.Expr | None


@cache
def reaching_rate(kind: str = "dvsmc", reaching: str = "sat") -> ReachingRate:
    """Substitute the derived law into ``sigma'`` (exact model) and form ``V' = sigma sigma'``.

    Examples
    --------
    >>> reaching_rate("smc", "sat").Vdot_layer
    -epsilon*sigma**2/phi
    """
    surface = _surface(kind)
    law = L.smc_law(reaching) if kind == "smc" else L.dvsmc_law(reaching)
    rate_closed = L.surface_rate(surface, law.u_exact)
    target = law.reaching.rate.subs(L.sigma, surface.sigma.subs(L.ERRORS))
    residual = sp.expand(rate_closed - target)
    if residual != 0:
        residual = sp.simplify(residual)
    # sigma sign(sigma) = |sigma| for real sigma (also at 0): sign(x) -> |x| / x, then x / x = 1
    vdot = sp.expand(_abs_sign(L.sigma * law.reaching.rate, L.sigma))
    layer = None
    if reaching in ("sat", "exponential"):
        # Inside the layer sat(sigma / phi) = sigma / phi (Eq. 35).
        layer = sp.expand(vdot.subs(L.sat(L.sigma / L.phi), L.sigma / L.phi))
    return ReachingRate(kind, reaching, residual, vdot, layer)


@dataclass(frozen=True)
class EstimationResidual:
    """``sigma'_true = rate(sigma_hat) + G1 + E1`` with the law in estimates (docs/equations.md §5).

    Expressions are in the true states ``z1..z3``, ``fd``, the reference, the errors :data:`EZ`
    and the gains. ``sigma_error = sigma_true - sigma_hat``.
    """

    kind: str
    variant: str
    G1: sp.Expr
    E1: sp.Expr
    sigma_error: sp.Expr


@cache
def estimation_residual(kind: str = "dvsmc", reaching: str = "sat",
                        variant: str = "model") -> EstimationResidual:
    """Derive G1, E1 (docs/equations.md §5): the law fed with ``zh = z - ez`` (and
    ``zh4 = fd - ez4`` or
    ``h - ez4``) substituted into ``sigma'`` along the true model.

    E1 is the difference of the model drift ``h(z) - h_hat(zh)`` the law cancels; G1 the rest of
    ``sigma' - rate(sigma_hat)``. Both vanish at ``ez = 0``; neither depends on the reaching law.

    Examples
    --------
    >>> r = estimation_residual("smc", "sign", "model")
    >>> sp.expand(r.E1 - (L.A1 * EZ[0] + L.A2 * EZ[1] + L.A3 * EZ[2] + EZ[3]))
    0
    >>> sp.expand(r.G1 - (L.omega_n**2 * EZ[1] + 2 * L.xi * L.omega_n * EZ[2]))
    0
    """
    surface = _surface(kind)
    u_hat, sigma_hat = L.law_expressions(kind, reaching, variant)
    disturbance = L.fd if variant == "model" else H_DRIFT
    sub = {L.zh1: L.z1 - EZ[0], L.zh2: L.z2 - EZ[1], L.zh3: L.z3 - EZ[2],
           L.zh4: disturbance - EZ[3]}
    u_true = u_hat.xreplace(sub)
    sigma_hat_true = sigma_hat.xreplace(sub)
    rate_true = L.surface_rate(surface, u_true)
    target = L.reaching_law(reaching).rate.subs(L.sigma, sigma_hat_true)
    delta = sp.expand(rate_true - target)
    drift_hat = L.zh4 if variant == "integrator" else H_DRIFT.xreplace(
        {L.z1: L.zh1, L.z2: L.zh2, L.z3: L.zh3, L.fd: L.zh4})
    E1 = sp.expand(H_DRIFT - drift_hat.xreplace(sub))
    # No cancel/simplify here: for the DV surface it takes seconds; the tests check G1
    # numerically and against its hand decomposition.
    G1 = sp.expand(delta - E1)
    if G1.has(L.fd, L.epsilon, L.phi, L.k_exp):
        raise RuntimeError(f"{kind}: G1 still holds fd or the reaching law: {G1}")
    sigma_error = sp.expand(surface.sigma.subs(L.ERRORS) - sigma_hat_true)
    return EstimationResidual(kind, variant, G1, E1, sigma_error)


# --------------------------------------------------------------------------- numeric bounds


@dataclass(frozen=True)
class Envelope:
    """Bounds of the motion used to bound the residual [SI].

    ``velocity_error`` |e'| [m/s] and ``acceleration_error`` |e''| [m/s^2] enter G1 of the DV
    surface; ``velocity``, ``acceleration``, ``jerk`` bound |z2|, |z3|, |z3'| and ``position``
    |z1| [m], which enter the rate of the drift h the bare-chain ESO must track.
    """

    position: float
    velocity: float
    acceleration: float
    jerk: float
    velocity_error: float
    acceleration_error: float

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration", "jerk", "velocity_error",
                     "acceleration_error"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and np.isfinite(v)
                                           and v >= 0):
                raise DesignError(f"envelope.{name} must be a finite number >= 0; received {v!r}")


def default_envelope(model) -> Envelope:
    """The motion envelope of ``model`` from its ratings (for steps: reference derivatives 0).

    - position: the stroke; velocity: the rated speed;
    - acceleration: pressure-limited, ``(A p_rated + |F_L|) / M``;
    - jerk: ``g3 omega_max + |A3| a + |A2| v + |A1| x + |fd|`` with the no-load motor speed
      ``omega_max = bus voltage / Ke`` (the reduced model's z3' at full speed command);
    - velocity / acceleration error: the velocity and acceleration bounds (step references).
    """
    cm = L.model_coefficients(model)
    fd_val = abs(float(reduced_form().numeric(model)["fd"]))
    x = model.cylinder.stroke
    v = model.ratings.speed
    a = (model.cylinder.area * model.ratings.pressure + abs(model.load.force)) / model.load.mass
    w_max = model.motor.bus_voltage / model.motor.back_emf_constant
    j = cm[0] * w_max + abs(cm[3]) * a + abs(cm[2]) * v + abs(cm[1]) * x + fd_val
    return Envelope(position=x, velocity=v, acceleration=a, jerk=float(j), velocity_error=v,
                    acceleration_error=a)


def disturbance_rate_bound(model, variant: str, envelope: Envelope | None = None, *,
                           load_rate: float = 0.0, load_accel: float = 0.0,
                           friction_rate: float = 0.0, friction_accel: float = 0.0,
                           flow_rate: float = 0.0) -> float:
    """Bound ``D`` on the rate of the disturbance the ESO estimates [m/s^4].

    ``fd'`` is the time derivative of the derived ``fd(F_L, F_f, F_L', F_f', Q_un)``
    (:func:`eha_design.plant.reduced_form`), bounded term by term with ``|F_L'| <= load_rate``
    [N/s], ``|F_L''| <= load_accel`` [N/s^2], the same for friction, ``|Q_un'| <= flow_rate``
    [m^3/s^2]. All default to 0: the model's constant load. For the bare chain the ESO
    estimates ``h = A3 z3 + A2 z2 + A1 z1 + fd``, so ``D = |A3| jerk + |A2| acceleration +
    |A1| velocity + |fd'|`` with the envelope (:func:`default_envelope`).
    """
    rates = {F_L: load_rate, dF_L: load_accel, F_f: friction_rate, dF_f: friction_accel,
             Q_un: flow_rate}
    for name, v in (("load_rate", load_rate), ("load_accel", load_accel),
                    ("friction_rate", friction_rate), ("friction_accel", friction_accel),
                    ("flow_rate", flow_rate)):
        if isinstance(v, bool) or not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
            raise DesignError(f"{name} must be a finite number >= 0; received {v!r}")
    fd_expr = reduced_form().fd
    subs = parameter_subs(model)
    d_fd = sum(abs(float(sp.diff(fd_expr, sym).subs(subs))) * r for sym, r in rates.items())
    if variant == "model":
        return float(d_fd)
    ObserverVariant.parse(variant, "observer variant")  # 'integrator' here, or ChoiceError
    env = envelope or default_envelope(model)
    # h' = dh/dz1 z2 + dh/dz2 z3 + dh/dz3 z3' + fd'
    cm = dict(zip(L.MODEL_COEFFS, L.model_coefficients(model), strict=True))
    bounds = {L.z1: env.velocity, L.z2: env.acceleration, L.z3: env.jerk}
    dh = sum(abs(float(sp.diff(H_DRIFT, z).subs(cm))) * b for z, b in bounds.items())
    return float(dh + d_fd)


def l1_norms(F, b, C, n_steps: int = 40000) -> np.ndarray:
    """``||c_i (sI - F)^-1 b||_L1 = int_0^inf |c_i expm(F t) b| dt`` for each row ``c_i`` of C.

    The impulse response is evaluated exactly on a uniform grid (``expm(F dt)`` powers) up to
    ``40 / min |Re lambda|`` and integrated by the trapezoidal rule (relative error about
    ``(dt |lambda|)^2 / 12``: 8e-8 for ``F = -1``, the default grid). F must be Hurwitz.
    """
    F = np.asarray(F, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    lam = np.linalg.eigvals(F)
    if not np.all(lam.real < 0):
        raise DesignError(f"l1_norms: F is not Hurwitz (max Re lambda = {lam.real.max():.3g})")
    t_end = 40.0 / float(np.min(-lam.real))
    # Resolve the fastest mode too (dt |lambda|max <= 0.01), at most 2e6 points.
    n_steps = int(min(max(n_steps, t_end * np.max(np.abs(lam)) / 0.01), 2e6))
    dt = t_end / n_steps
    step = expm(F * dt)
    # States at t = k dt in blocks of m columns: block j+1 = expm(F m dt) @ block j.
    m = 200
    block = np.empty((F.shape[0], m))
    block[:, 0] = np.asarray(b, dtype=float).ravel()
    for k in range(1, m):
        block[:, k] = step @ block[:, k - 1]
    jump = np.linalg.matrix_power(step, m)
    blocks = [block]
    for _ in range(n_steps // m):
        blocks.append(jump @ blocks[-1])
    a = np.abs(C @ np.hstack(blocks)[:, : n_steps + 1])
    return dt * (a.sum(axis=1) - 0.5 * (a[:, 0] + a[:, -1]))


def _max_abs_over_e(expr: sp.Expr, subs: dict) -> float:
    """max over real e of |expr(e)| for a rational function of e = E0 (critical points)."""
    f = sp.cancel(expr.subs(subs))
    if not f.has(L.E0):
        return abs(float(f))
    num, _ = sp.fraction(sp.cancel(sp.diff(f, L.E0)))
    roots = np.roots([float(c) for c in sp.Poly(num, L.E0).all_coeffs()]) \
        if sp.Poly(num, L.E0).degree() > 0 else np.array([])
    pts = [0.0] + [r.real for r in roots if abs(r.imag) <= 1e-9 * max(1.0, abs(r))]
    fn = sp.lambdify(L.E0, f, "math")
    vals = [abs(fn(p)) for p in pts]
    # |e| -> oo: a rational function tends to 0, to the ratio of leading coefficients, or to oo
    pn, pd = (sp.Poly(x, L.E0) for x in sp.fraction(f))
    if pn.degree() > pd.degree():
        return float("inf")
    if pn.degree() == pd.degree():
        vals.append(abs(float(pn.LC() / pd.LC())))
    return float(max(vals))


@dataclass(frozen=True)
class EpsilonBound:
    """The reaching gain needed under observer errors, and the numbers behind it [SI]."""

    kind: str
    variant: str
    epsilon: float
    #: Bound on |G1 + E1| [m/s^3]; epsilon must exceed it.
    required: float
    G1_bound: float
    E1_bound: float
    #: Bound on |sigma - sigma_hat| [m/s^2]: the sign of the switching term is right outside it.
    sigma_error_bound: float
    #: Bounds on |z_i - zh_i| (i = 1..4) [m, m/s, m/s^2, m/s^3].
    error_bounds: tuple[float, float, float, float]
    #: Rate bound D of the estimated disturbance [m/s^4] (nan if error bounds were given).
    disturbance_rate: float
    assumptions: str = field(default="")

    @property
    def passed(self) -> bool:
        """epsilon > required (strict: V' < 0 off the surface)."""
        return self.epsilon > self.required


def epsilon_bound(model, design, kind: str = "dvsmc", *, disturbance_rate: float | None = None,
                  error_bounds=None, envelope: Envelope | None = None) -> EpsilonBound:
    """Numeric bound on the observer-error residual ``|G1 + E1|`` for a design
    (docs/equations.md §5).

    ``V' = sigma (rate(sigma_hat) + G1 + E1) <= -(epsilon - |G1 + E1|) |sigma|`` whenever the
    switching term has the sign of sigma, i.e. ``|sigma| > sigma_error_bound``. Hence
    ``epsilon > required`` is the reaching condition.

    The observer error bounds are either given (``error_bounds``, e.g. from a simulation) or
    ``||row_i (sI - F)^-1 b||_L1 * D`` with ``D`` = ``disturbance_rate`` or
    :func:`disturbance_rate_bound` (constant load: D = 0 for the model ESO). For the classical
    surface ``G1 + E1`` is linear in the errors and its L1 gain is used directly (tight). For
    the DV surface::

        G1 = omega_n^2 ez2 + (gamma(e) - gamma(e_hat)) e'' + gamma(e_hat) ez3
             + (gamma'(e) - gamma'(e_hat)) e'^2 + gamma'(e_hat) (2 e' ez2 - ez2^2)

    (checked against :func:`estimation_residual` in the tests), bounded with
    ``max|gamma| = 2 omega_n (xi_min + xi_max)``, ``max|gamma'|``, ``max|gamma''|`` over all e
    and the envelope's |e'|, |e''|.
    """
    block = design.dvsmc if kind == "dvsmc" else design.smc
    variant = design.observer.variant
    cm = L.controller_coefficients(model, design)
    env = envelope or default_envelope(model)
    res = estimation_residual(kind, "sign", variant)
    gains = dict(zip(L.GAINS[kind], L.gain_vector(design, kind), strict=True))
    coeffs = dict(zip(L.MODEL_COEFFS, cm, strict=True))
    notes = []
    if error_bounds is not None:
        eb = np.abs(np.asarray(error_bounds, dtype=float).ravel())
        if eb.shape != (4,) or not np.all(np.isfinite(eb)):
            raise DesignError(f"error_bounds must be 4 finite numbers; received {error_bounds!r}")
        D = float("nan")
        notes.append("observer error bounds given by the caller")
        F = None
    else:
        D = (disturbance_rate if disturbance_rate is not None
             else disturbance_rate_bound(model, variant, env))
        if not (np.isfinite(D) and D >= 0):
            raise DesignError(f"disturbance_rate must be a finite number >= 0; received {D!r}")
        Lg = observer_gains(design.observer, cm)
        F = error_matrix_numeric(variant, cm, Lg)
        b = np.array([0.0, 0.0, 0.0, 1.0])
        lam_max = float(np.linalg.eigvals(F).real.max())
        if not lam_max < 0:
            # An unstable observer has unbounded errors: no epsilon suffices.
            inf = float("inf")
            return EpsilonBound(kind, variant, float(block.epsilon), inf, inf, inf, inf,
                                (inf,) * 4, float(D), "ESO error dynamics not Hurwitz (max Re "
                                f"lambda = {lam_max:.4g} 1/s): the errors are unbounded")
        eb = l1_norms(F, b, np.eye(4)) * D
        notes.append(f"ESO errors from the L1 gain of the error dynamics with |d| <= D = {D:.4g}"
                     " m/s^4 (zero initial error)")
        if D == 0:
            notes.append("D = 0: constant load and exact reduced model, so the ESO error decays "
                         "to zero; give a disturbance rate for a changing load")

    def row(expr):
        return np.array([float(sp.diff(expr, e).subs({**gains, **coeffs})) for e in EZ])

    E1_row = row(res.E1)
    if kind == "smc":
        G1_row = row(res.G1)
        lin = [E1_row + G1_row, E1_row, G1_row,
               row(res.sigma_error)]
        if F is not None:
            tot, e1b, g1b, sb = (float(v) for v in l1_norms(F, b, np.array(lin)) * D)
        else:
            tot, e1b, g1b, sb = (float(np.abs(r) @ eb) for r in lin)
        required = tot
    else:
        w = gains[L.omega_n]
        g_max = 2 * w * (gains[L.xi_min] + gains[L.xi_max])
        gsubs = {**gains}
        dg = _max_abs_over_e(sp.diff(L.gamma(), L.E0), gsubs)
        ddg = _max_abs_over_e(sp.diff(L.gamma(), L.E0, 2), gsubs)
        v, a = env.velocity_error, env.acceleration_error
        lin_row = E1_row + np.array([0.0, w**2, 0.0, 0.0])
        if F is not None:
            lin_b, e1b = (float(x) for x in l1_norms(F, b, np.array([lin_row, E1_row])) * D)
        else:
            lin_b, e1b = float(np.abs(lin_row) @ eb), float(np.abs(E1_row) @ eb)
        rest = (dg * eb[0] * a + g_max * eb[2] + ddg * eb[0] * v**2
                + dg * (2 * v * eb[1] + eb[1] ** 2))
        g1b = w**2 * eb[1] + rest
        required = lin_b + rest
        sb = eb[2] + w**2 * eb[0] + g_max * eb[1] + dg * eb[0] * v
        notes.append(f"DV surface: max|gamma'| = {dg:.4g} 1/(m s), max|gamma''| = {ddg:.4g} "
                     f"1/(m^2 s), |e'| <= {v:.4g} m/s, |e''| <= {a:.4g} m/s^2")
    return EpsilonBound(kind, variant, float(block.epsilon), float(required), float(g1b),
                        float(e1b), float(sb), tuple(float(x) for x in eb), float(D),
                        "; ".join(notes))


# --------------------------------------------------------------------------- printed laws


@dataclass(frozen=True)
class Counterexample:
    """A family of states at distance ``s`` from the surface where the printed law gives V' > 0.

    ``point`` maps z1, z2, z3 to values in the reference and ``s`` (sigma = s there);
    ``Vdot`` is ``sigma sigma'`` there under the printed law, in ``s`` and the parameters.
    """

    kind: str
    point: dict
    Vdot: sp.Expr


@cache
def printed_law_counterexample(kind: str = "eq21") -> Counterexample:
    """V' along the exact model under the printed Eq. 21 (or Eq. 14) at ``e = e' = 0``,
    ``e'' = s``: arbitrarily close to the surface (sigma = s) for small s.

    With exact estimates (zh = z, zh4 = fd) the law is substituted into the true sigma'. For
    Eq. 21 the result is ``g3 epsilon |s| + 2 omega_n (xi_min + xi_max) s^2 > 0`` for every
    ``s != 0``: the printed law pushes sigma away from zero on both sides.

    Examples
    --------
    >>> c = printed_law_counterexample("eq21")
    >>> s = sp.Symbol("s", real=True)
    >>> sp.simplify(c.Vdot - (L.g3 * L.epsilon * sp.Abs(s) + L.gamma(0) * s**2)) == 0
    True
    """
    if kind not in ("eq14", "eq21"):
        raise DesignError(f"kind must be 'eq14' or 'eq21'; received {kind!r}")
    s = sp.Symbol("s", real=True)
    surface = L.classical_surface() if kind == "eq14" else L.dv_surface()
    u_printed = L.law_expressions(kind, "sign", "model")[0]
    u_true = u_printed.xreplace({L.zh1: L.z1, L.zh2: L.z2, L.zh3: L.z3, L.zh4: L.fd})
    sig = surface.sigma.subs(L.ERRORS)
    point = {L.z1: L.xd, L.z2: L.xd1, L.z3: L.xd2 + s}
    vdot = (sig * L.surface_rate(surface, u_true)).subs(point)
    vdot = _abs_sign(vdot, s)
    return Counterexample(kind, point, vdot)


# --------------------------------------------------------------------------- surface dynamics


@cache
def surface_lyapunov(kind: str = "dvsmc") -> tuple[sp.Expr, sp.Expr]:
    """``(W, W')`` on the sliding surface sigma = 0 with ``W = (e'^2 + K e^2) / 2``.

    On the surface ``e'' = -D(e) e' - K e`` (``D = gamma(e)``, ``K = omega_n^2``), so
    ``W' = e' e'' + K e e' = -D(e) e'^2``: stable for every D(e) > 0, asymptotically by
    LaSalle (W' = 0 only at e' = 0, where e'' = -K e forces e = 0).

    Examples
    --------
    >>> surface_lyapunov("smc")[1]
    -2*e_dot**2*omega_n*xi
    """
    surface = _surface(kind)
    D, K = L.surface_parts(surface)
    W = (L.E1**2 + K * L.E0**2) / 2
    # sigma = e'' + ... with unit coefficient of e'' (surface_parts checks it): solve for e''
    e2_on_surface = L.E2 - surface.sigma
    Wdot = sp.diff(W, L.E1) * e2_on_surface + sp.diff(W, L.E0) * L.E1
    return W, sp.factor(sp.expand(Wdot))


# --------------------------------------------------------------------------- along real runs


def true_reduced_states(model, res, cm, variant: str) -> np.ndarray:
    """``[z1, z2, z3, d]`` of the plant along a run ``res`` (n x 4; m, m/s, m/s^2, m/s^3).

    Position, velocity, acceleration and the disturbance the ESO of ``variant`` estimates with
    the controller's model ``cm = [g3, A1, A2, A3]``: ``d = z3' - g3 omega - A1 z1 - A2 z2 -
    A3 z3`` (model) or ``h = z3' - g3 omega`` (integrator). z3 and z3' come from the 5-state
    plant (:func:`eha_design.plant.plant_function`; the acceleration's rate does not depend on
    the voltage, so U = 0 is exact here).
    """
    from ..model.plant import parameter_vector, plant_function

    X = np.asarray(res.states, dtype=float)
    n = X.shape[0]
    fl = np.asarray(res.outputs["F_L"], dtype=float).reshape(1, n)
    dx, jac, _ = plant_function().map(n)(X.T, 0.0, parameter_vector(model), fl,
                                         model.load.static_friction, 0.0)
    dx = np.asarray(dx)                       # 5 x n
    row = np.asarray(jac)[1].reshape(n, 5)    # d(dv/dt)/dx per sample (blocks of 5 columns)
    z3 = dx[1]
    z3dot = np.einsum("kj,jk->k", row, dx)
    g3, A1, A2, A3 = (float(c) for c in cm)
    d = z3dot - g3 * X[:, 3]
    if variant == "model":
        d = d - A1 * X[:, 0] - A2 * X[:, 1] - A3 * z3
    return np.column_stack([X[:, 0], X[:, 1], z3, d])


def measured_error_bounds(model, runs, cm, variant: str) -> tuple[np.ndarray, float]:
    """The largest observer errors ``|z_i - zh_i|`` and disturbance rate ``|d'|`` along
    ``runs`` (SimResults of SMC/DV-SMC) [m, m/s, m/s^2, m/s^3] and [m/s^4].

    These are what the observer actually faced: they include the feedback filter, the
    sampling and any model mismatch, which the analytic bound (:func:`disturbance_rate_bound`,
    exact reduced model, unfiltered position) does not see. ``d'`` is the finite difference
    of ``d`` over one sample.
    """
    eb = np.zeros(4)
    rate = 0.0
    for r in runs:
        z = true_reduced_states(model, r, cm, variant)
        zh = np.asarray(r.outputs["z_hat"], dtype=float)
        eb = np.maximum(eb, np.max(np.abs(z - zh), axis=0))
        if len(r.time) > 1:
            rate = max(rate, float(np.max(np.abs(np.diff(z[:, 3]) / np.diff(r.time)))))
    return eb, rate


def mismatch_rate_bound(model, design, variant: str, envelope: Envelope | None = None
                        ) -> float:
    """Bound on the rate of the disturbance the ESO estimates from the model itself [m/s^4].

    ``d = fd + (g3 - g3c) omega + sum (A_i - A_ic) z_i`` with the controller's model
    ``cm`` (:func:`eha_design.laws.controller_coefficients`, slowed by
    ``design.controller_time_scale``), so ``|d'| <= |fd'| + |dg3| omega_dot_max + |dA1| v +
    |dA2| a + |dA3| j``: the envelope's velocity, acceleration and jerk
    (:func:`default_envelope`, from the ratings), the motor's largest acceleration
    ``omega_dot_max = Kt i_max / J`` and ``|fd'|`` from :func:`disturbance_rate_bound` (load,
    friction and leakage flow held constant: 0). For the bare chain the whole drift is
    estimated (:func:`disturbance_rate_bound`) and this adds the ``g3`` mismatch only.
    """
    env = envelope or default_envelope(model)
    cm = np.asarray(L.model_coefficients(model), dtype=float)
    cmc = np.asarray(L.controller_coefficients(model, design), dtype=float)
    d = np.abs(cm - cmc)
    m = model.motor
    w_dot = m.torque_constant * m.current_limit / m.inertia
    base = disturbance_rate_bound(model, variant, env)
    if variant == "integrator":
        return float(base + d[0] * w_dot)
    return float(base + d[0] * w_dot + d[1] * env.velocity + d[2] * env.acceleration
                 + d[3] * env.jerk)

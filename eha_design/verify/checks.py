"""Every stability condition of a design, with its value and verdict (``eha-design check``).

:func:`check_design` returns one :class:`CheckResult` per condition:

- sliding surface ``s^2 + D s + K`` Hurwitz (Routh, :mod:`eha_design.stability`): SMC
  (``D = 2 xi omega_n``), DV-SMC at ``e = 0`` (``xi_min + xi_max``) and as ``|e| -> oo``
  (``xi_min``), plus the surface Lyapunov condition ``gamma(e) > 0`` for all e
  (:func:`eha_design.lyapunov.surface_lyapunov`);
- ESO error dynamics Hurwitz for the configured variant: every Routh-Hurwitz condition of
  ``det(sI - F)`` (:func:`eha_design.observer.error_polynomial`), with the condition in terms of
  the design parameters (``l_i, tau`` or ``omega_0``) in ``detail``;
- the exact-ZOH discrete ESO at the sample time: spectral radius < 1; the forward-Euler update
  (advisory: only if a target implements the ESO that way);
- discrete reaching law: ``0 < (k_exp + epsilon / phi) Ts < 2`` (the boundary-layer loop of the
  sampled law contracts);
- Lyapunov: ``epsilon > |G1 + E1|`` bound (:func:`eha_design.lyapunov.epsilon_bound`);
- sampling rules of thumb (advisory): ``omega_n Ts <= 0.6`` (Astrom & Wittenmark's 0.1-0.6 for
  the closed-loop natural frequency times the sample period) and fastest ESO pole
  ``|lambda| Ts <= 1``.

A result with ``required=False`` is advisory: it is reported but does not fail the design.

Examples
--------
>>> r = CheckResult("a1 > 0", -1.0, False, "xi = -0.5")
>>> r.to_dict()["passed"]
False
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import cache

import numpy as np
import sympy as sp

from ..controller import laws as L
from ..controller.cascade_design import (
    cascade_model,
    continuous_root,
    kalman_design,
    residual_modes,
)
from ..controller.observer import (
    LG,
    bandwidth_L,
    error_matrix_numeric,
    error_polynomial,
    eso_discrete,
    observer_gains,
    omega0,
)
from ..errors import DesignError
from .lyapunov import epsilon_bound, measured_error_bounds, mismatch_rate_bound
from .stability import hurwitz_conditions, is_hurwitz

__all__ = [
    "ESO_POLE_TS_MAX",
    "L_SYM",
    "OMEGA_TS_MAX",
    "TAU",
    "check_all",
    "check_design",
    "CheckResult",
    "failures",
    "require_valid",
]

#: Symbols of the ESO design parameters (for the conditions shown in ``detail``).
L_SYM = sp.symbols("l1:5", real=True)
TAU = sp.Symbol("tau", positive=True)
#: Rule-of-thumb limits (advisory checks).
OMEGA_TS_MAX = 0.6
ESO_POLE_TS_MAX = 1.0
#: The cascade law's Kalman filter: no estimation-error mode may decay slower than this
#: fraction of the surface bandwidth omega_n (an estimate that looks good only because one
#: error mode is slow is not a design; the default design's grid starts at 1.0).
KALMAN_MIN_RATE_FRACTION = 1.0


@dataclass(frozen=True)
class CheckResult:
    """One condition: ``name``, its numeric ``value``, the verdict and how it was obtained."""

    name: str
    value: float
    passed: bool
    detail: str = ""
    #: False for advisory checks, which never fail a design.
    required: bool = True

    def to_dict(self) -> dict:
        """Plain dict (JSON-ready)."""
        d = asdict(self)
        d["value"] = float(self.value) if np.isfinite(self.value) else str(self.value)
        return d


def _hurwitz_rows(what: str, coeffs: list, symbolic: list | None,
                  params: str) -> list[CheckResult]:
    """One result per Routh-Hurwitz condition of a numeric polynomial ``coeffs``."""
    verdict = is_hurwitz(coeffs)
    named = hurwitz_conditions(symbolic) if symbolic is not None else None
    rows = []
    for k, (cond, value, ok) in enumerate(verdict.conditions):
        expr = f"{sp.sstr(named[k].expr)} = {value:.6g}" if named is not None else f"{value:.6g}"
        rows.append(CheckResult(f"{what}: {cond}", value, bool(ok),
                                f"{expr} ({params})"))
    if verdict.stable != all(r.passed for r in rows):  # zero pivots: trust the full verdict
        rows.append(CheckResult(f"{what}: Routh array", float(verdict.rhp_roots),
                                verdict.stable, f"{verdict.rhp_roots} right half-plane roots"))
    return rows


@cache
def _gamma_limits() -> tuple[sp.Expr, sp.Expr]:
    D, _ = L.surface_parts(L.dv_surface())
    return D.subs(L.E0, 0), sp.limit(D, L.E0, sp.oo)


def _surface_checks(design) -> list[CheckResult]:
    out = []
    D, K = L.surface_parts(L.classical_surface())
    g = dict(zip(L.GAINS["smc"], L.gain_vector(design, "smc"), strict=True))
    out += _hurwitz_rows("smc surface Hurwitz", [1.0, float(D.subs(g)), float(K.subs(g))],
                         [1, D, K], f"xi = {g[L.xi]:g}, omega_n = {g[L.omega_n]:g} rad/s")
    Dv, Kv = L.surface_parts(L.dv_surface())
    gv = dict(zip(L.GAINS["dvsmc"], L.gain_vector(design, "dvsmc"), strict=True))
    at0, atinf = _gamma_limits()
    # The limit |e| -> oo is advisory: with xi_min = 0 (the paper's experiment) the frozen
    # polynomial is marginal there, yet the surface dynamics are globally asymptotically
    # stable as long as gamma(e) > 0 at every finite e (the W-row below, by LaSalle).
    for where, Dx, xi_txt, required in (("at e = 0", at0, "xi = xi_min + xi_max", True),
                                        ("as |e| -> oo", atinf, "xi = xi_min", False)):
        rows = _hurwitz_rows(f"dvsmc surface Hurwitz {where} ({xi_txt})",
                             [1.0, float(Dx.subs(gv)), float(Kv.subs(gv))], [1, Dx, Kv],
                             f"xi_min = {gv[L.xi_min]:g}, xi_max = {gv[L.xi_max]:g}, "
                             f"omega_n = {gv[L.omega_n]:g} rad/s")
        out += [replace(r, required=required and r.required) for r in rows]
    # W = (e'^2 + K e^2)/2, W' = -gamma(e) e'^2: needs gamma(e) > 0 for every finite e.
    # inf gamma = 0 (xi_min = 0) leaves W' = 0 possible at large |e|: asymptotic at best, not
    # uniform, so the uniform condition fails (advisory, like the |e| -> oo Hurwitz row).
    inf_gamma = float(atinf.subs(gv))
    out.append(CheckResult("dvsmc surface dynamics: inf_e gamma(e) > 0 (W' <= -inf gamma e'^2)",
                           inf_gamma, inf_gamma > 0, f"inf gamma = 2 omega_n xi_min = "
                           f"{inf_gamma:.6g} 1/s, gamma(0) = {float(at0.subs(gv)):.6g} 1/s",
                           required=False))
    return out


def _eso_symbolic(obs, variant: str) -> tuple[list, str]:
    """Error-polynomial coefficients in the design parameters (l_i, tau or omega_0)."""
    coeffs = error_polynomial(variant)
    if obs.l is not None or obs.placement == "base":  # as observer.observer_gains maps them
        Ls = [L_SYM[k] / TAU ** (k + 1) for k in range(4)]
        params = f"l = {[float(f'{v:.6g}') for v in obs.gains()]}, tau = {obs.tau:g}"
    else:
        Ls = [e.subs(omega0, omega0 / TAU) for e in bandwidth_L(variant)]
        params = f"omega_0 = {obs.omega0:g} rad/s, tau = {obs.tau:g}"
    sym = [sp.factor(sp.expand(c.subs(dict(zip(LG, Ls, strict=True))))) for c in coeffs]
    return sym, params


def _eso_checks(model, design, cm) -> list[CheckResult]:
    obs = design.observer
    variant = obs.variant
    Lv = observer_gains(obs, cm)
    subs = {**dict(zip(LG, Lv, strict=True)), **dict(zip(L.MODEL_COEFFS, cm, strict=True))}
    coeffs = [float(c.subs(subs)) for c in error_polynomial(variant)]
    sym, params = _eso_symbolic(obs, variant)
    out = _hurwitz_rows(f"ESO error dynamics Hurwitz ({variant})", coeffs, sym,
                        f"{params}; L = [{', '.join(f'{v:.6g}' for v in Lv)}]")
    Ts = design.sample_time
    lam = np.linalg.eigvals(error_matrix_numeric(variant, cm, Lv))
    rho = float(np.max(np.abs(eso_discrete(variant, Ts, cm, Lv).eigenvalues())))
    out.append(CheckResult(f"discrete ESO (exact ZOH, Ts = {Ts:g} s): spectral radius < 1",
                           rho, rho < 1, f"max |exp(lambda Ts)|; continuous max Re lambda = "
                           f"{lam.real.max():.6g} 1/s"))
    rho_e = float(np.max(np.abs(1 + lam * Ts)))
    out.append(CheckResult(f"ESO forward-Euler update at Ts = {Ts:g} s: spectral radius < 1",
                           rho_e, rho_e < 1, "advisory: only if a target integrates the ESO "
                           "with forward Euler instead of the exact ZOH update", required=False))
    fast = float(np.max(np.abs(lam)) * Ts)
    out.append(CheckResult(f"sampling: fastest ESO pole |lambda| Ts <= {ESO_POLE_TS_MAX:g}", fast,
                           fast <= ESO_POLE_TS_MAX, f"|lambda|max = {np.max(np.abs(lam)):.6g} "
                           "rad/s (rule of thumb)", required=False))
    return out


def _sampling_checks(design) -> list[CheckResult]:
    out = []
    Ts = design.sample_time
    for kind in ("smc", "dvsmc"):
        block = getattr(design, kind)
        wt = block.omega_n * Ts
        out.append(CheckResult(f"sampling ({kind}): omega_n Ts <= {OMEGA_TS_MAX:g}", wt,
                               wt <= OMEGA_TS_MAX, "rule of thumb (Astrom & Wittenmark: "
                               "omega h = 0.1..0.6)", required=False))
        if block.reaching == "sign":
            out.append(CheckResult(f"discrete reaching law ({kind}): chattering band "
                                   "epsilon Ts", block.epsilon * Ts, True,
                                   "sign law: sigma chatters in |sigma| <~ epsilon Ts [m/s^2]",
                                   required=False))
            continue
        k = block.k_exp if block.reaching == "exponential" else 0.0
        r = (k + block.epsilon / block.phi) * Ts
        out.append(CheckResult(f"discrete reaching law ({kind}): 0 < (k_exp + epsilon/phi) Ts < 2",
                               r, 0 < r < 2, f"inside the layer sigma[k+1] = (1 - {r:.4g}) "
                               "sigma[k]"))
    return out


def _lyapunov_checks(model, design, *, disturbance_rate=None, envelope=None, error_bounds=None,
                     runs=None) -> list[CheckResult]:
    """The reaching condition with a real disturbance-rate bound (advisory, see below).

    Two bounds on |G1 + E1|: the analytic one, from the disturbance rate ``D``
    (``disturbance_rate`` or :func:`eha_design.lyapunov.mismatch_rate_bound`: load, friction,
    leakage and the controller's model mismatch), and, with ``runs``, the one from the observer
    errors measured along the verification runs (which see the feedback filter and the
    sampling). The condition is advisory: ``epsilon > |G1 + E1|`` is sufficient for ideal
    sliding but not necessary; with a boundary layer the loop works as a linear controller
    inside it, which the closed-loop check judges.
    """
    out = []
    for kind in ("smc", "dvsmc"):
        D = disturbance_rate if disturbance_rate is not None else \
            mismatch_rate_bound(model, design, design.observer.variant, envelope)
        b = epsilon_bound(model, design, kind, disturbance_rate=D, envelope=envelope,
                          error_bounds=error_bounds)
        required = b.required
        measured = ""
        if runs and runs.get(kind) and error_bounds is None:
            cm = L.controller_coefficients(model, design)
            eb, rate = measured_error_bounds(model, runs[kind], cm, design.observer.variant)
            bm = epsilon_bound(model, design, kind, error_bounds=eb, envelope=envelope)
            required = max(required, bm.required)
            measured = (f"; along the verification runs: |d'| <= {rate:.4g} m/s^4, observer "
                        f"errors <= [{', '.join(f'{v:.3g}' for v in eb)}], bound "
                        f"{bm.required:.6g} m/s^3")
        block = getattr(design, kind)
        ultimate = ""
        if block.reaching != "sign" and b.epsilon > 0 and np.isfinite(required):
            ultimate = (f"; inside the layer |sigma| -> <= phi |G1+E1| / epsilon = "
                        f"{block.phi * required / b.epsilon:.4g} m/s^2")
        out.append(CheckResult(
            f"Lyapunov ({kind}, {b.variant} ESO): epsilon > |G1 + E1| bound", b.epsilon,
            b.epsilon > required,
            f"bound {required:.6g} m/s^3; analytic: D = {b.disturbance_rate:.4g} m/s^4, bound "
            f"{b.required:.6g} m/s^3 (|G1| <= {b.G1_bound:.4g}, |E1| <= {b.E1_bound:.4g}); "
            f"{b.assumptions}{measured}{ultimate}; advisory: sufficient for ideal sliding, "
            "not necessary (the closed-loop check decides)", required=False))
    return out


def _kalman_checks(model, design) -> list[CheckResult]:
    """The cascade law's Kalman filter: its error poles, stable and not slow (law "cascade")."""
    if design.law != "cascade":
        return []
    kb = design.cascade
    cmod = cascade_model(model, design)
    kal = kalman_design(model, cmod, kb.disturbance_rate,
                        (kb.position_noise, kb.speed_noise, kb.current_noise))
    zmax = float(np.max(np.abs(kal.error_poles)))
    rates = np.sort(kal.rates)
    wn = design.dvsmc.omega_n
    limit = KALMAN_MIN_RATE_FRACTION * wn
    listed = ", ".join(f"{r:.4g}" for r in rates)
    rows = []
    if kb.residual_damping > 0:
        # which modes the law's prediction leaves to the plant's own damping (information)
        modes = residual_modes(cmod, kb.residual_damping, kb.residual_frequency)
        # the continuous modes (a mode above the Nyquist rate, not its alias)
        roots = np.linalg.eigvals(cmod.A)
        s = [continuous_root(cmod, z, roots) for z, _, _ in modes if z.imag > 0]
        text = "; ".join(f"{abs(x):.4g} rad/s, damping {-x.real / abs(x):.3g}" for x in s)
        rows.append(CheckResult(
            f"cascade law: modes damped below {kb.residual_damping:g} residualised", len(s), True,
            (text or "none in this model") + " (left out of the law's prediction: they keep "
            "the plant's own damping)", required=False))
    return rows + [
        CheckResult("Kalman filter: error poles inside the unit circle", zmax, zmax < 1,
                    f"max |z| of (I - M C) Phi = {zmax:.6g}"),
        CheckResult(f"Kalman filter: slowest error mode >= {KALMAN_MIN_RATE_FRACTION:g} omega_n",
                    kal.slowest_rate, kal.slowest_rate >= limit * (1 - 1e-9),
                    f"decay rates -ln|z|/Ts [1/s]: {listed}; limit {limit:.4g} 1/s "
                    f"(omega_n = {wn:g} rad/s); target disturbance rate "
                    f"{kb.disturbance_rate:g} 1/s"),
    ]


def check_all(model, design, *, disturbance_rate: float | None = None, envelope=None,
              error_bounds=None, closed_loop: bool = True, controllers=None, limits=None,
              runs: bool = True, **options) -> tuple[list[CheckResult], dict]:
    """:func:`check_design` and the numbers behind the closed-loop rows.

    Returns
    -------
    results : list of CheckResult
    data : dict
        Per controller: ``linear`` (eigenvalues, Ms, margins, ...) and ``runs`` (every number
        of each verification step), see :func:`eha_design.verify.closed_loop.closed_loop_checks`.
    """
    from .closed_loop import DEFAULT_CONTROLLERS, closed_loop_checks

    cm = L.controller_coefficients(model, design)
    loop_rows, data, kept = [], {}, {}
    if closed_loop:
        loop_rows, data = closed_loop_checks(
            model, design, DEFAULT_CONTROLLERS if controllers is None else controllers,
            limits=limits, runs=runs, keep_runs=kept, **options)
    rows = [*_surface_checks(design), *_eso_checks(model, design, cm),
            *_kalman_checks(model, design), *_sampling_checks(design),
            *_lyapunov_checks(model, design, disturbance_rate=disturbance_rate,
                              envelope=envelope, error_bounds=error_bounds, runs=kept),
            *loop_rows]
    return rows, data


def check_design(model, design, *, disturbance_rate: float | None = None, envelope=None,
                 error_bounds=None, closed_loop: bool = True, controllers=None, limits=None,
                 runs: bool = True, **options) -> list[CheckResult]:
    """Every condition of ``design`` for ``model`` (see the module docstring).

    Parameters
    ----------
    model : Model
    design : Design
    disturbance_rate, envelope, error_bounds
        Passed to :func:`eha_design.lyapunov.epsilon_bound`.
    closed_loop : bool
        Include the closed-loop check (:mod:`eha_design.verify.closed_loop`: linearised sampled
        loop and nonlinear verification runs) for ``controllers`` (default pid, smc, dvsmc),
        with ``limits`` (:class:`eha_design.verify.closed_loop.LoopLimits`); ``runs=False`` keeps
        the linear part only. ``options`` go to the simulation (e.g. ``law``).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> from eha_design.design import (Design, DVSMCGains, SMCGains, ObserverGains,
    ...                                PIDGains)
    >>> d = Design(DVSMCGains(omega_n=15, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=0.5,
    ...                       phi=0.02), SMCGains(omega_n=15, xi=0.707, epsilon=0.5, phi=0.02),
    ...            ObserverGains(omega0=60), PIDGains(kp=1e4), PIDGains(kp=0.05),
    ...            PIDGains(kp=3.0))
    >>> rows = check_design(load_model(), d, closed_loop=False)
    >>> all(r.passed for r in rows if r.required)
    True
    """
    return check_all(model, design, disturbance_rate=disturbance_rate, envelope=envelope,
                     error_bounds=error_bounds, closed_loop=closed_loop,
                     controllers=controllers, limits=limits, runs=runs, **options)[0]


def failures(results) -> list[CheckResult]:
    """The required results that failed."""
    return [r for r in results if r.required and not r.passed]


def require_valid(model, design, **kw) -> list[CheckResult]:
    """:func:`check_design`, raising :class:`DesignError` on the first failed required check.

    Raises
    ------
    DesignError
        ``design fails <name>: value <v> (<detail>)``, naming the condition and its value.
    """
    results = check_design(model, design, **kw)
    bad = failures(results)
    if bad:
        r = bad[0]
        more = f"; {len(bad) - 1} more failed" if len(bad) > 1 else ""
        raise DesignError(f"design fails {r.name}: value {r.value:.6g} ({r.detail}){more}")
    return results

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
from .lyapunov import epsilon_bound
from .stability import hurwitz_conditions, is_hurwitz

#: Symbols of the ESO design parameters (for the conditions shown in ``detail``).
L_SYM = sp.symbols("l1:5", real=True)
TAU = sp.Symbol("tau", positive=True)
#: Rule-of-thumb limits (advisory checks).
OMEGA_TS_MAX = 0.6
ESO_POLE_TS_MAX = 1.0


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
    inf_gamma = float(atinf.subs(gv))
    ok = inf_gamma > 0 or (inf_gamma == 0 and float(at0.subs(gv)) > 0)
    out.append(CheckResult("dvsmc surface dynamics: gamma(e) > 0 for all e (W' = -gamma e'^2)",
                           inf_gamma, ok, f"inf gamma = 2 omega_n xi_min = {inf_gamma:.6g} 1/s, "
                           f"gamma(0) = {float(at0.subs(gv)):.6g} 1/s"))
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


def _lyapunov_checks(model, design, **kw) -> list[CheckResult]:
    out = []
    for kind in ("smc", "dvsmc"):
        b = epsilon_bound(model, design, kind, **kw)
        block = getattr(design, kind)
        ultimate = ""
        if block.reaching != "sign" and b.passed and b.epsilon > 0:
            ultimate = f"; inside the layer |sigma| -> <= phi |G1+E1| / epsilon = " \
                       f"{block.phi * b.required / b.epsilon:.4g} m/s^2"
        out.append(CheckResult(
            f"Lyapunov ({kind}, {b.variant} ESO): epsilon > |G1 + E1| bound", b.epsilon,
            b.passed, f"bound {b.required:.6g} m/s^3 (|G1| <= {b.G1_bound:.4g}, "
            f"|E1| <= {b.E1_bound:.4g}); sign correct for |sigma| > {b.sigma_error_bound:.4g} "
            f"m/s^2; {b.assumptions}{ultimate}"))
    return out


def check_design(model, design, *, disturbance_rate: float | None = None, envelope=None,
                 error_bounds=None) -> list[CheckResult]:
    """Every condition of ``design`` for ``model`` (see the module docstring).

    Parameters
    ----------
    model : Model
    design : Design
    disturbance_rate, envelope, error_bounds
        Passed to :func:`eha_design.lyapunov.epsilon_bound`.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> from eha_design.design import (Design, DVSMCGains, SMCGains, ObserverGains,
    ...                                PIDGains)
    >>> d = Design(DVSMCGains(omega_n=15, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=0.5,
    ...                       phi=0.02), SMCGains(omega_n=15, xi=0.707, epsilon=0.5, phi=0.02),
    ...            ObserverGains(omega0=60), PIDGains(kp=1e4), PIDGains(kp=0.05),
    ...            PIDGains(kp=3.0))
    >>> all(r.passed for r in check_design(load_model(), d) if r.required)
    True
    """
    cm = L.controller_coefficients(model, design)
    return [*_surface_checks(design), *_eso_checks(model, design, cm), *_sampling_checks(design),
            *_lyapunov_checks(model, design, disturbance_rate=disturbance_rate,
                              envelope=envelope, error_bounds=error_bounds)]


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

"""The errata report: the paper's printed equations beside the ones derived here
(docs/equations.md §2–§4).

Every comparison is computed, not typed: the printed forms come from
:func:`eha_design.plant.printed_reduced_form`, :func:`eha_design.laws.printed_eq14` and
:func:`eha_design.laws.printed_eq21`; the derived ones from :func:`eha_design.plant.reduced_form`
and :func:`eha_design.laws.derive_law`; the ESO polynomials from
:func:`eha_design.observer.error_matrix`. The verdicts ("factor 4 missing", "spurious term",
"wrong units") are read off the symbolic difference and a dimensional check in which every
symbol is replaced by its SI dimension (taken from the declared units of
:mod:`eha_design.params` and :mod:`eha_design.plant`).

Examples
--------
>>> from eha_design.params import load_model
>>> items = {i.key: i for i in errata_report(load_model("wang2021"))}
>>> items["g3"].ratio
'1/4'
>>> "factor 4" in items["A3"].verdict
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from functools import cache
from typing import Any

import numpy as np
import sympy as sp

from ..controller import laws
from ..controller.design import bandwidth_gains
from ..controller.observer import LG, error_matrix
from ..errors import DesignError
from ..model import plant
from ..model.params import Model, parameter_keys, parameter_unit

__all__ = [
    "ILLUSTRATIVE_GAINS",
    "ErratumItem",
    "compare_expressions",
    "dimension",
    "errata_markdown",
    "errata_report",
    "unit_mismatches",
]

# ----------------------------------------------------------------------------- dimensions
# SI base dimensions (names chosen not to clash with the model's symbols, e.g. area "A").
KG, METRE, SECOND, AMPERE = sp.symbols("kg m s ampere", positive=True)
_UNIT_NAMES = {
    "kg": KG, "m": METRE, "s": SECOND, "A": AMPERE, "rad": sp.Integer(1),
    "N": KG * METRE / SECOND**2, "Pa": KG / (METRE * SECOND**2),
    "V": KG * METRE**2 / (SECOND**3 * AMPERE), "Hz": 1 / SECOND,
}  # fmt: skip
_UNIT_NAMES["ohm"] = _UNIT_NAMES["V"] / AMPERE
_UNIT_NAMES["H"] = _UNIT_NAMES["V"] * SECOND / AMPERE


def parse_unit(text: str) -> sp.Expr:
    """SI dimension of a unit string such as ``"m^3/(s*Pa)"`` (``-`` or ``""``: dimensionless).

    Examples
    --------
    >>> parse_unit("N*m/A")
    kg*m**2/(ampere*s**2)
    """
    if text in ("", "-", "1"):
        return sp.Integer(1)
    return sp.sympify(text.replace("^", "**"), locals=dict(_UNIT_NAMES))


@cache
def symbol_dimensions() -> dict[sp.Symbol, sp.Expr]:
    """SI dimension of every symbol of the plant, reduced form and laws."""
    dims = {plant.P[k]: parse_unit(parameter_unit(k)) for k in parameter_keys()}
    for sym, unit in zip(plant.X, plant.STATE_UNITS, strict=True):
        dims[sym] = parse_unit(unit)
    force = parse_unit("N")
    dims.update({plant.U: parse_unit("V"), plant.F_L: force, plant.F_f: force,
                 plant.dF_L: force / SECOND, plant.dF_f: force / SECOND,
                 plant.Q_un: parse_unit("m^3/s"), plant.u_virtual: 1 / SECOND})
    for k, sym in enumerate(plant.Z):
        dims[sym] = METRE / SECOND**k
    return dims


def dimension(term: sp.Expr) -> sp.Expr:
    """SI dimension of a single product term (numeric factors dropped).

    Examples
    --------
    >>> dimension(plant.hydraulic_gain() * plant.P["cylinder.area"] ** 2)  # N/m
    kg/s**2
    """
    dims = symbol_dimensions()
    missing = term.free_symbols - set(dims)
    if missing:
        raise DesignError(f"no SI dimension known for {sorted(map(str, missing))}")
    value = sp.powsimp(sp.expand_power_base(term.subs(dims), force=True), force=True)
    coeff, rest = value.as_coeff_Mul()
    return rest if coeff != 0 else sp.Integer(0)


def format_dimension(dim: sp.Expr) -> str:
    """``kg*m/s**2`` -> ``kg*m/s^2`` (``1`` for dimensionless).

    Examples
    --------
    >>> format_dimension(1 / (KG * SECOND**2))
    '1/(kg*s^2)'
    """
    powers = dim.as_powers_dict()
    names = {KG: "kg", METRE: "m", SECOND: "s", AMPERE: "A"}

    def join(items):
        return "*".join(f"{names[b]}^{e}" if e != 1 else names[b] for b, e in items)

    num = [(b, powers[b]) for b in names if powers.get(b, 0) > 0]
    den = [(b, -powers[b]) for b in names if powers.get(b, 0) < 0]
    top = join(num) or "1"
    if not den:
        return top
    bottom = join(den)
    return f"{top}/({bottom})" if len(den) > 1 else f"{top}/{bottom}"


def unit_mismatches(expr: sp.Expr, expected: sp.Expr) -> list[tuple[sp.Expr, sp.Expr]]:
    """Additive terms of ``expr`` whose dimension differs from ``expected``: ``[(term, dim)]``.

    Examples
    --------
    >>> printed = plant.printed_reduced_form()
    >>> [str(t) for t, _ in unit_mismatches(printed.A2, 1 / SECOND**2)]
    ['-L_c*beta_e/(M*V_0)']
    """
    out = []
    for term in sp.Add.make_args(sp.expand(expr)):
        d = dimension(term)
        if sp.simplify(d / expected) != 1:
            out.append((term, d))
    return out


#: Expected SI dimension of each reduced-form coefficient.
COEFFICIENT_DIMENSIONS = {
    "g3": METRE / SECOND**2,  # (m/s^3) per (rad/s)
    "A1": 1 / SECOND**3,
    "A2": 1 / SECOND**2,
    "A3": 1 / SECOND,
    "fd": METRE / SECOND**3,
}
COEFFICIENT_UNITS = {"g3": "(m/s^3)/(rad/s)", "A1": "1/s^3", "A2": "1/s^2", "A3": "1/s",
                     "fd": "m/s^3"}
_FOUR = "factor 4 (of 4*beta_e/V0) missing"
_WHERE = {"g3": "Eq. 8", "A1": "Eq. 9", "A2": "Eq. 9", "A3": "Eq. 9", "fd": "Eq. 10"}


# ----------------------------------------------------------------------------- the items
@dataclass(frozen=True)
class ErratumItem:
    """One printed equation beside its derivation.

    ``printed``/``derived`` are SymPy strings (``*_latex`` the LaTeX), ``difference`` is
    printed - derived simplified, ``ratio`` printed / derived where it is meaningful;
    ``printed_value``/``derived_value`` are evaluated for the model [``unit``], NaN where
    not applicable; ``verdict`` is the short finding; ``details`` holds further numbers.
    """

    key: str
    where: str
    title: str
    printed: str
    derived: str
    printed_latex: str
    derived_latex: str
    difference: str
    ratio: str | None
    printed_value: float
    derived_value: float
    unit: str
    verdict: str
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, JSON-ready (NaN as None)."""
        out = asdict(self)
        for k in ("printed_value", "derived_value"):
            if not math.isfinite(out[k]):
                out[k] = None
        return out


def compare_expressions(printed: sp.Expr, derived: sp.Expr,
                        expected_dim: sp.Expr | None = None) -> tuple[str, str | None, str]:
    """``(difference, ratio, verdict)`` of a printed expression against the derived one.

    The verdict lists, in order: "agrees"; a constant ratio ("factor 4 missing" for 1/4); else,
    after restoring the factor 4 of 4 beta_e / V0 (beta_e -> 4 beta_e), the terms that do not
    match: a printed term that is a multiple of a derived one ("sign flipped", "printed has X
    times the derived term"), spurious printed terms and missing derived terms; finally
    "wrong units" for printed terms whose SI dimension differs from ``expected_dim``.

    Examples
    --------
    >>> b, V = plant.P["cylinder.bulk_modulus"], plant.P["cylinder.volume"]
    >>> L = plant.P["cylinder.leakage"]
    >>> compare_expressions(b * L / V, 4 * b * L / V)[2]
    'factor 4 (of 4*beta_e/V0) missing'
    """
    diff = sp.simplify(printed - derived)
    ratio = sp.simplify(printed / derived) if derived != 0 else None
    ratio_str = str(ratio) if ratio is not None and ratio.is_number else None
    parts: list[str] = []
    if diff == 0:
        parts.append("agrees")
    elif ratio is not None and ratio.is_number:
        parts.append(_FOUR if ratio == sp.Rational(1, 4) else f"printed = {ratio} x derived")
    else:
        d_terms = list(sp.Add.make_args(sp.expand(derived)))
        spurious = [t for t in sp.Add.make_args(sp.expand(printed)) if t not in d_terms]
        missing = [t for t in d_terms if t not in sp.Add.make_args(sp.expand(printed))]
        four, issues = False, []
        # Pair each printed term with the derived one it stands for: their ratio is a number
        # times at most two symbols (e.g. 1/(4 B_c), dF_L/(4 F_L)); simplest ratios first.
        candidates = []
        for i, s_term in enumerate(spurious):
            for j, d_term in enumerate(missing):
                q = sp.simplify(s_term / d_term)
                if q.is_number or len(q.free_symbols) <= 2:
                    rest = q.as_coeff_Mul()[1]
                    candidates.append((len(rest.free_symbols), sp.count_ops(rest), i, j, q))
        used_s, used_d = set(), set()
        for _, _, i, j, q in sorted(candidates, key=lambda c: c[:4]):
            if i in used_s or j in used_d:
                continue
            used_s.add(i)
            used_d.add(j)
            s_term, d_term = spurious[i], missing[j]
            c, rest = q.as_coeff_Mul()
            four |= abs(c) == sp.Rational(1, 4)
            if c < 0:
                issues.append(f"sign of the term {d_term} flipped")
            if abs(c) not in (1, sp.Rational(1, 4)):
                issues.append(f"term {s_term} is {q} x the derived {d_term}")
            elif rest != 1:
                num, den = sp.fraction(rest)
                what = (f"{num} where {den} belongs" if num != 1 and den != 1 else
                        f"{den} dropped" if num == 1 else f"extra factor {num}")
                issues.append(f"term {s_term} should read {d_term} ({what})")
        spurious = [t for i, t in enumerate(spurious) if i not in used_s]
        missing = [t for j, t in enumerate(missing) if j not in used_d]
        if four:
            parts.append(_FOUR)
        parts += issues
        parts += [f"spurious term {t}" for t in spurious]
        parts += [f"missing term {t}" for t in missing]
    if expected_dim is not None:
        bad = unit_mismatches(printed, expected_dim)
        if bad:
            parts.append("wrong units: " + "; ".join(
                f"{t} has {format_dimension(d)}, not {format_dimension(expected_dim)}"
                for t, d in bad))
    return str(diff), ratio_str, "; ".join(parts)


def _value(expr: sp.Expr, subs: Mapping) -> float:
    val = expr.xreplace({k: sp.Float(v) for k, v in subs.items()})
    return float(val) if val.is_number else math.nan


@cache
def _compare_coefficient(key: str) -> tuple[str, str | None, str]:
    """compare_expressions for one reduced-form coefficient (model-independent, cached)."""
    p_expr = plant.printed_reduced_form().as_dict()[key]
    d_expr = plant.reduced_form().as_dict()[key]
    return compare_expressions(p_expr, d_expr, COEFFICIENT_DIMENSIONS[key])


def _model_subs(model: Model) -> dict:
    """Parameter values, the model's constant load, dF = 0 and Q_un = 0."""
    subs = plant.parameter_subs(model)
    subs.update({plant.dF_L: 0, plant.dF_f: 0, plant.Q_un: 0, plant.F_L: model.load.force,
                 plant.F_f: model.load.static_friction})
    return subs


def _reduced_form_items(model: Model) -> list[ErratumItem]:
    printed, derived = plant.printed_reduced_form(), plant.reduced_form()
    subs = _model_subs(model)
    items = []
    for key, p_expr in printed.as_dict().items():
        d_expr = derived.as_dict()[key]
        diff, ratio, verdict = _compare_coefficient(key)
        details: dict[str, Any] = {}
        if key == "fd":
            verdict += ("; note: Q_un is a flow lost from the pump delivery here (Eq. 5); "
                        "the paper's Eq. 6 adds it as a pressure rate")
            details["note"] = ("fd for a constant load (dF_L = dF_f = 0) and Q_un = 0 in the "
                               "values; Q_un is a flow [m^3/s] lost from the pump delivery "
                               "(Eq. 5), the paper's Eq. 6 adds it as a pressure rate")
            details["printed_term_dimensions"] = {
                str(t): format_dimension(dimension(t))
                for t in sp.Add.make_args(sp.expand(p_expr))}
        items.append(ErratumItem(
            key=key, where=_WHERE[key], title=f"reduced form coefficient {key}",
            printed=str(p_expr), derived=str(d_expr), printed_latex=sp.latex(p_expr),
            derived_latex=sp.latex(d_expr), difference=diff, ratio=ratio,
            printed_value=_value(p_expr, subs), derived_value=_value(d_expr, subs),
            unit=COEFFICIENT_UNITS[key], verdict=verdict, details=details,
        ))  # fmt: skip
    return items


@cache
def _fd_units_item() -> ErratumItem:
    """The units of the printed fd term by term (docs/equations.md §2: F_dot where F belongs)."""
    printed, derived = plant.printed_reduced_form().fd, plant.reduced_form().fd
    expected = COEFFICIENT_DIMENSIONS["fd"]
    bad = unit_mismatches(printed, expected)
    bad_derived = unit_mismatches(derived, expected)
    verdict = ("printed fd is dimensionally inconsistent: " + "; ".join(
        f"{t} has {format_dimension(d)}" for t, d in bad)
        + f" where every term must have {format_dimension(expected)}"
        + (" (the force rate dF stands where the force F belongs)"
           if any(t.has(plant.dF_L) for t, _ in bad) else "")) if bad else "units agree"
    verdict += "; derived fd: all terms " + (
        f"in {format_dimension(expected)}" if not bad_derived else "INCONSISTENT")
    return ErratumItem(
        key="fd_units", where="Eq. 10", title="units of fd (each symbol replaced by its SI "
        "dimension)", printed=str(printed), derived=str(derived),
        printed_latex=sp.latex(printed), derived_latex=sp.latex(derived),
        difference=str(sp.simplify(printed - derived)), ratio=None, printed_value=math.nan,
        derived_value=math.nan, unit="m/s^3", verdict=verdict,
        details={"printed_terms": {str(t): format_dimension(dimension(t))
                                   for t in sp.Add.make_args(sp.expand(printed))},
                 "derived_terms": {str(t): format_dimension(dimension(t))
                                   for t in sp.Add.make_args(sp.expand(derived))}},
    )  # fmt: skip


# ----------------------------------------------------------------------------- control laws
#: Gains of the illustrative evaluation of the control-law errata (SI: rad/s, -, 1/m^2, m/s^3).
ILLUSTRATIVE_GAINS = {"omega_n": 20.0, "xi": 0.707, "xi_min": 0.3, "xi_max": 0.7, "delta": 1.0,
                      "epsilon": 0.5}
#: The sign(sigma) of a law, as a plain symbol (so that the algebra stays polynomial).
SIGN = sp.Symbol("S_sigma", real=True)
_DISPLAY = {laws.E0: "e", laws.E1: r"\dot{e}", laws.E2: r"\ddot{e}",
            SIGN: r"\operatorname{sign}\sigma", laws.zh1: r"\hat{z}_1", laws.zh2: r"\hat{z}_2",
            laws.zh3: r"\hat{z}_3", laws.zh4: r"\hat{f}_d", laws.xd1: r"\dot{x}_d",
            laws.xd2: r"\ddot{x}_d", laws.xd3: r"\dddot{x}_d"}
_TRUE = {laws.zh1: laws.z1, laws.zh2: laws.z2, laws.zh3: laws.z3, laws.zh4: laws.fd}


def _error_coordinates(expr: sp.Expr) -> sp.Expr:
    """States and estimates -> reference + error (e, e', e''); sign(.) -> SIGN."""
    to_err = {laws.z1: laws.xd + laws.E0, laws.z2: laws.xd1 + laws.E1,
              laws.z3: laws.xd2 + laws.E2}
    expr = expr.subs(_TRUE).subs(to_err)
    return expr.replace(lambda a: isinstance(a, sp.sign), lambda a: SIGN)


def _tidy(expr: sp.Expr) -> sp.Expr:
    return sp.collect(sp.factor_terms(sp.expand(sp.cancel(sp.together(expr)))),
                      [SIGN, laws.E2, laws.E1], evaluate=True)


def _latex(expr: sp.Expr) -> str:
    return sp.latex(expr, symbol_names=_DISPLAY)


def _gain_subs(model: Model, gains: Mapping[str, float] | None) -> dict:
    g = dict(ILLUSTRATIVE_GAINS)
    g.update(gains or {})
    values = _model_subs(model)
    red = {k: _value(v, values) for k, v in plant.reduced_form().as_dict().items()}
    subs = {getattr(laws, name): val for name, val in g.items()}
    subs.update({laws.g3: red["g3"], laws.A1: red["A1"], laws.A2: red["A2"],
                 laws.A3: red["A3"], laws.fd: red["fd"]})
    return subs


GAMMA, GAMMA_PRIME = sp.symbols("gamma gamma'", real=True)
_DISPLAY.update({GAMMA: r"\gamma(e)", GAMMA_PRIME: r"\gamma'(e)"})


def _readable(key: str, diff: sp.Expr) -> sp.Expr | None:
    """``diff`` written with gamma(e), gamma'(e) (Eq. 21) or c1, c2 (Eq. 14), checked equal.

    The readable form is typed for presentation only; it is returned only if SymPy proves it
    equal to the derived difference, else None.
    """
    E0, E1, E2, eps = laws.E0, laws.E1, laws.E2, laws.epsilon
    if key == "eq21":
        readable = ((1 + laws.g3) * eps * SIGN + 2 * laws.omega_n**2 * E1
                    + GAMMA * (E1 + E2) + GAMMA_PRIME * E1**2
                    - 4 * laws.omega_n * laws.xi_max * E0 * E1 / (1 + laws.delta * E0**2) ** 2)
        back = {GAMMA: laws.gamma(E0), GAMMA_PRIME: sp.diff(laws.gamma(E0), E0)}
    elif key == "eq14":
        readable = ((1 - laws.g3) * eps * SIGN + 2 * (2 * laws.xi * laws.omega_n) * E2
                    + 2 * laws.omega_n**2 * E1 + laws.fd)
        back = {}
    else:
        return None
    return readable if sp.simplify(readable.subs(back) - diff) == 0 else None


@cache
def _law_symbolic(key: str):
    """Model-independent part of the law items (cached): the printed law, the derived law,
    g3*(difference), its readable form, sigma' under each law and the extra rates."""
    printed_u, law = ((laws.printed_eq14(), laws.smc_law("sign")) if key == "eq14"
                      else (laws.printed_eq21(), laws.dvsmc_law("sign")))
    p_u, d_u = _error_coordinates(printed_u), _error_coordinates(law.u)
    diff = _tidy(laws.g3 * (p_u - d_u))
    readable = _readable(key, diff)
    shown = diff if readable is None else readable
    rate_p = _error_coordinates(laws.surface_rate(law.surface, printed_u.subs(_TRUE)))
    rate_d = _error_coordinates(laws.surface_rate(law.surface, law.u_exact))
    extra_p = _tidy(rate_p + laws.epsilon * SIGN)
    extra_d = sp.simplify(rate_d + laws.epsilon * SIGN)
    # With true states the estimation errors vanish: sigma' + epsilon sign = g3 (u_p - u_d).
    shown_rate = shown if sp.simplify(extra_p - diff) == 0 else extra_p
    return printed_u, law, diff, shown, rate_p, rate_d, extra_p, extra_d, shown_rate


def _law_item(key: str, where: str, model: Model, gains: Mapping[str, float] | None,
              seed: int = 0) -> list[ErratumItem]:
    """Printed law vs derived law, and sigma' with each substituted back (true states)."""
    printed_u, law, diff, shown, rate_p, rate_d, extra_p, extra_d, shown_rate = \
        _law_symbolic(key)
    sigma_e = law.surface.sigma
    subs = _gain_subs(model, gains)
    step = {laws.xd: 0.05, laws.xd1: 0.0, laws.xd2: 0.0, laws.xd3: 0.0}
    both = {k: sp.Float(v) for k, v in {**subs, **step}.items()}
    args = [laws.E0, laws.E1, laws.E2, SIGN]
    f_rate_p = sp.lambdify(args, rate_p.xreplace(both), "numpy")
    f_rate_d = sp.lambdify(args, rate_d.xreplace(both), "numpy")
    f_gam = sp.lambdify([laws.E0, laws.E1], (sigma_e - laws.E2).xreplace(both), "numpy")
    # Two points on the error origin, just off the surface: e = e' = 0, e'' = sigma = +-1e-3.
    sigma0 = 1e-3
    at = {s: (s * f_rate_p(0.0, 0.0, s, np.sign(s)), s * f_rate_d(0.0, 0.0, s, np.sign(s)))
          for s in (sigma0, -sigma0)}
    away_pts = [s for s, (sp_, _) in at.items() if sp_ > 0]
    s_test = away_pts[0] if away_pts else sigma0
    # Random points near the surface: e in +-50 mm, e' in +-0.2 m/s, |sigma| <= 1e-3 m/s^2.
    rng = np.random.default_rng(seed)
    n = 2000
    e, ed = rng.uniform(-0.05, 0.05, n), rng.uniform(-0.2, 0.2, n)
    sig = rng.uniform(-sigma0, sigma0, n)
    edd = sig - f_gam(e, ed)
    away = float(np.mean(sig * f_rate_p(e, ed, edd, np.sign(sig)) > 0))
    gains_used = {name: float(subs[getattr(laws, name)]) for name in ILLUSTRATIVE_GAINS}
    law_item = ErratumItem(
        key=key, where=where, title=f"{law.surface.name} control law u* [rad/s]",
        printed=str(printed_u), derived=str(law.u), printed_latex=_latex(printed_u),
        derived_latex=_latex(law.u), difference=f"g3*(printed - derived) = {diff}",
        ratio=None, printed_value=math.nan, derived_value=math.nan, unit="rad/s",
        verdict=("printed law differs from the derived one: g3*(u_printed - u_derived) = "
                 f"{shown} (S_sigma = sign(sigma); a zero difference is needed)"),
        details={"difference_latex": _latex(shown), "difference_expanded": str(diff)},
    )  # fmt: skip
    pts = ", ".join(f"{at[s][0]:+.4g} at sigma = {s:+g}" for s in at)
    away_txt = " and ".join(f"{s:+g}" for s in away_pts)
    verdict = (f"at e = e' = 0, e'' = sigma the printed law gives sigma*sigma' = {pts} m^2/s^5"
               + (f" (> 0 at sigma = {away_txt}: sigma is driven away from the surface)"
                  if away_pts else "")
               + f"; the derived law gives -epsilon*|sigma| = {at[sigma0][1]:+.4g}; at {n} "
               f"random points with |sigma| <= {sigma0:g} m/s^2, |e| <= 50 mm, |e'| <= 0.2 m/s "
               f"the printed law has sigma*sigma' > 0 at {100 * away:.1f}%")
    rate_item = ErratumItem(
        key=f"{key}_sigma_rate", where=where,
        title=f"sigma' with the {where} law substituted (true states, sign reaching law)",
        printed=f"sigma' = -epsilon*S_sigma + {shown_rate}", derived="sigma' = -epsilon*S_sigma"
        + (f" + {extra_d}" if extra_d != 0 else ""),
        printed_latex=r"\dot\sigma = -\epsilon\operatorname{sign}\sigma + " + _latex(shown_rate),
        derived_latex=r"\dot\sigma = -\epsilon\operatorname{sign}\sigma"
        + (f" + {_latex(extra_d)}" if extra_d != 0 else ""),
        difference=str(extra_p), ratio=None, printed_value=float(at[s_test][0]),
        derived_value=float(at[s_test][1]), unit="m^2/s^5 (sigma*sigma' at the test point)",
        verdict=verdict,
        details={"gains": gains_used, "test_point": {"e_m": 0.0, "e_dot_m_s": 0.0,
                 "e_ddot_m_s2": s_test, "x_d_m": 0.05}, "sigma_m_s2": s_test,
                 "sigma_sigma_rate_printed": {str(s): float(v[0]) for s, v in at.items()},
                 "sigma_sigma_rate_derived": {str(s): float(v[1]) for s, v in at.items()},
                 "fraction_away_from_surface": away, "n_random_points": n,
                 "extra_rate_latex": _latex(shown_rate), "derived_extra_rate": str(extra_d)},
    )  # fmt: skip
    return [law_item, rate_item]


# ----------------------------------------------------------------------------- ESO
_TAU = sp.Symbol("tau", positive=True)
_L = sp.symbols("l1:5", positive=True)


def eso_characteristic(first_gain: str = "derived") -> sp.Poly:
    """ESO error polynomial in s with gains l_i/tau^i, the first as printed (tau*l1) or derived.

    Computed as det(sI - F) of :func:`eha_design.observer.error_matrix` ("integrator").
    """
    s = sp.Symbol("s")
    F = error_matrix("integrator")
    l1 = _TAU * _L[0] if first_gain == "printed" else _L[0] / _TAU
    gains = {LG[0]: l1, LG[1]: _L[1] / _TAU**2, LG[2]: _L[2] / _TAU**3, LG[3]: _L[3] / _TAU**4}
    return sp.Poly(sp.expand((s * sp.eye(4) - F.subs(gains)).det()), s)


def _rhp_counter(poly: sp.Poly, omega0: float):
    """tau -> number of roots with Re > 0 (numpy roots), bandwidth gains for ``omega0``."""
    gains = dict(zip(_L, bandwidth_gains(omega0), strict=True))
    coeffs = sp.lambdify([_TAU], [c.subs(gains) for c in poly.all_coeffs()], "math")
    return lambda tau: int(np.sum(np.roots(np.array(coeffs(tau), dtype=float)).real > 0))


def _stable_window(count, taus: np.ndarray) -> tuple[float, float]:
    """Edges of the tau interval where ``count(tau) == 0`` (bisection on a scan); NaN if the
    scan does not show exactly one such interval inside it."""
    flags = [count(t) == 0 for t in taus]
    edges = []
    for k in range(len(taus) - 1):
        if flags[k] != flags[k + 1]:
            lo, hi = taus[k], taus[k + 1]
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if (count(mid) == 0) == flags[k] else (lo, mid)
            edges.append(0.5 * (lo + hi))
    if len(edges) != 2 or flags[0] or not flags[int(np.searchsorted(taus, edges[0]))]:
        return (math.nan, math.nan)
    return edges[0], edges[1]


@cache
def _eso_item(omega0: float = 1.0) -> ErratumItem:
    printed, derived = eso_characteristic("printed"), eso_characteristic("derived")
    count_p, count_d = _rhp_counter(printed, omega0), _rhp_counter(derived, omega0)
    taus = np.geomspace(0.02, 10.0, 200)
    lo, hi = _stable_window(count_p, taus)
    tau_ex = 0.2
    rp, rd = count_p(tau_ex), count_d(tau_ex)
    derived_stable = all(count_d(t) == 0 for t in taus)
    return ErratumItem(
        key="eso_l1", where="Eq. 22", title="ESO first gain: tau*l1 (printed) vs l1/tau",
        printed=str(printed.as_expr()), derived=str(derived.as_expr()),
        printed_latex=sp.latex(printed.as_expr()), derived_latex=sp.latex(derived.as_expr()),
        difference=str(sp.simplify(printed.as_expr() - derived.as_expr())), ratio=None,
        printed_value=float(rp), derived_value=float(rd),
        unit=f"roots with Re > 0 at tau = {tau_ex} (bandwidth gains)",
        verdict=(f"with bandwidth gains l = [4, 6, 4, 1]*w0^i the printed tau*l1 is Hurwitz only "
                 f"for {lo:.4f} < tau < {hi:.4f} (sqrt(2) -+ 1) and unstable elsewhere, e.g. "
                 f"{rp} right-half-plane roots at tau = {tau_ex}; with l1/tau all roots are at "
                 f"-w0/tau: " + ("stable at every tau of the scan" if derived_stable else
                                 "NOT stable at every tau of the scan")
                 + f" ({taus[0]:g} to {taus[-1]:g}, {len(taus)} values)"),
        details={"printed_window": [lo, hi], "derived_stable_on_scan": derived_stable,
                 "tau_scan": [float(taus[0]), float(taus[-1]), len(taus)], "omega0": omega0},
    )  # fmt: skip


# ----------------------------------------------------------------------------- report
def errata_report(model: Model, gains: Mapping[str, float] | None = None) -> list[ErratumItem]:
    """Every erratum item for ``model``: reduced form (g3, A1, A2, A3, fd), fd units, Eq. 14,
    Eq. 21 (with the surface rate each law gives) and the ESO first gain.

    Parameters
    ----------
    model : Model
        Supplies the numbers (the comparisons themselves are symbolic).
    gains : mapping, optional
        Overrides of :data:`ILLUSTRATIVE_GAINS` (omega_n [rad/s], xi, xi_min, xi_max [-],
        delta [1/m^2], epsilon [m/s^3]) for the evaluation of the control-law items.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> [i.key for i in errata_report(load_model("wang2021"))][:5]
    ['g3', 'A1', 'A2', 'A3', 'fd']
    """
    unknown = set(gains or {}) - set(ILLUSTRATIVE_GAINS)
    if unknown:
        raise DesignError(f"unknown gain(s) {sorted(unknown)}; known: {sorted(ILLUSTRATIVE_GAINS)}")
    for name, val in (gains or {}).items():
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val) \
                or val < 0:
            raise DesignError(f"gain {name} must be a finite number >= 0; received {val!r}")
    items = _reduced_form_items(model)
    items.append(_fd_units_item())
    items += _law_item("eq14", "Eq. 14", model, gains)
    items += _law_item("eq21", "Eq. 21", model, gains)
    items.append(_eso_item())
    return items


def _md_escape(text: str) -> str:
    return text.replace("|", r"\|")


def errata_markdown(model: Model, gains: Mapping[str, float] | None = None) -> str:
    """The errata report as a Markdown document (tables plus one section per item).

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> errata_markdown(load_model("wang2021")).splitlines()[0]
    '# Errata of Wang et al. (2021), checked against the derivation'
    """
    items = errata_report(model, gains)
    lines = [
        "# Errata of Wang et al. (2021), checked against the derivation", "",
        f"Model: `{model.name}` ({model.source}). Printed = the paper's equation as printed; "
        "derived = obtained here by symbolic derivation from the 5-state model "
        "(docs/equations.md §1). "
        "Values in SI units.", "",
        "## Reduced form (Eq. 8–10)", "",
        "| coefficient | printed | derived | printed value | derived value | unit | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for it in items[:5]:
        lines.append(
            f"| {it.key} | ${it.printed_latex}$ | ${it.derived_latex}$ | "
            f"{it.printed_value:.6g} | {it.derived_value:.6g} | {it.unit} | "
            f"{_md_escape(it.verdict)} |")
    lines.append("")
    for it in items[5:]:
        lines += [f"## {it.where}: {it.title}", "",
                  f"- printed: ${it.printed_latex}$", f"- derived: ${it.derived_latex}$"]
        if "difference_latex" in it.details:
            lines.append(r"- $g_3(u_\mathrm{printed} - u_\mathrm{derived}) = "
                         f"{it.details['difference_latex']}$")
        lines += [f"- verdict: {it.verdict}", ""]
    return "\n".join(lines)

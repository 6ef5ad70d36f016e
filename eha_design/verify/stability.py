"""Routh–Hurwitz checks of characteristic polynomials (SymPy 1.14 has none of its own).

A polynomial is given by its coefficients, highest power first (numbers or SymPy expressions),
or as a univariate :class:`sympy.Poly`; exactly-zero leading coefficients are dropped.
"Hurwitz": every root in the open left half-plane (a root on the imaginary axis is not).
:func:`routh_table` and :func:`hurwitz_conditions` work symbolically; :func:`is_hurwitz`,
:func:`require_hurwitz` and :func:`rhp_root_count` decide numbers exactly; the other functions
build the design's polynomials (sliding surface, ESO as corrected and as printed,
docs/equations.md §4).

Examples
--------
>>> from eha_design.stability import bandwidth_gains, eso_polynomial, is_hurwitz
>>> is_hurwitz(eso_polynomial(bandwidth_gains(50.0), 0.2)).stable
True
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import sympy as sp

from ..controller.design import bandwidth_gains
from ..errors import DesignError
from ..validate import expression as _expr

__all__ = [
    "EPSILON",
    "bandwidth_gains",
    "eso_polynomial",
    "eso_polynomial_as_printed",
    "hurwitz_conditions",
    "HurwitzCondition",
    "HurwitzVerdict",
    "is_hurwitz",
    "require_hurwitz",
    "rhp_root_count",
    "routh_table",
    "sliding_surface_polynomial",
]

#: Stand-in for a zero pivot of the Routh array (case (a) of :func:`routh_table`).
EPSILON = sp.Symbol("epsilon", positive=True)
_ZERO = sp.Integer(0)


@dataclass(frozen=True)
class HurwitzCondition:
    """One condition ``expr > 0``; ``name`` reads it in generic coefficients ``a0 .. an``."""

    name: str
    expr: sp.Expr


@dataclass(frozen=True)
class HurwitzVerdict:
    """Numeric decision: ``conditions`` as ``(name, value, passed)`` (:func:`hurwitz_conditions`),
    ``rhp_roots`` (:func:`rhp_root_count`), ``roots`` from :func:`numpy.roots` (information)."""

    stable: bool
    conditions: tuple[tuple[str, float, bool], ...]
    rhp_roots: int
    roots: tuple[complex, ...] | None = None


def _simplify(e: sp.Expr) -> sp.Expr:
    """Cancel a rational function of symbols; numbers are already simplified."""
    return sp.cancel(e) if e.free_symbols else e


def _coefficients(coeffs: Any) -> list[sp.Expr]:
    """Validated coefficients, highest power first, leading zeros dropped; degree >= 1."""
    if isinstance(coeffs, sp.Poly) and len(coeffs.gens) == 1:
        values = coeffs.all_coeffs()
    elif isinstance(coeffs, (str, bytes, sp.Basic)) or not hasattr(coeffs, "__iter__"):
        raise DesignError(f"coeffs must be a sequence or 1-variable Poly; received {coeffs!r}")
    else:
        values = list(coeffs)
    c = [_expr(f"coeffs[{k}]", v) for k, v in enumerate(values)]
    while c and _simplify(c[0]) == 0:
        c.pop(0)
    if len(c) < 2:
        raise DesignError(f"coeffs must describe a polynomial of degree >= 1; received {values!r}")
    return c


def _numeric(coeffs: Any, subs: Mapping | None) -> list[sp.Rational]:
    """Coefficients after ``subs``, as exact rationals, divided by the leading one."""
    c = _coefficients(coeffs)
    if subs is not None:
        if not isinstance(subs, Mapping):
            raise DesignError(f"subs must be a mapping symbol -> value; received {subs!r}")
        subs = {k: _expr(f"subs[{k}]", v) for k, v in subs.items()}
        c = _coefficients([e.subs(subs) for e in c])
    if free := ", ".join(sorted({str(x) for e in c for x in e.free_symbols})):
        raise DesignError(f"coeffs have free symbols {free}; give their values in subs")
    # A float is taken at its exact binary value; sqrt(2), pi, ... are rounded to 30 digits.
    exact = [e if e.is_Rational else sp.Rational(sp.N(e, 30)) for e in c]
    return [e / exact[0] for e in exact]


def _routh(c: list[sp.Expr], eps: sp.Symbol) -> tuple[list[list[sp.Expr]], list[str]]:
    """Zero-padded Routh rows of ``c`` and the zero-pivot events met on the way."""
    n = len(c) - 1
    m = n // 2 + 1
    padded = list(c) + [_ZERO] * (2 * m - n - 1)
    rows, events = [padded[0::2]], []
    for i in range(1, n + 1):
        p, q = rows[i - 1], rows[i - 2]  # for i == 1 the row comes from c itself
        row = [_simplify((p[0] * q[j + 1] - q[0] * p[j + 1]) / p[0]) for j in range(m - 1)]
        row = padded[1::2] if i == 1 else [*row, _ZERO]
        if all(_simplify(x) == 0 for x in row):
            # (b) The row above is an auxiliary polynomial A(s) in s^d, s^(d-2), ...; go on
            # with the coefficients of A'(s).
            d = n - i + 1
            row = [max(d - 2 * k, 0) * x for k, x in enumerate(rows[i - 1])]
            events.append(f"all-zero row s^{n - i}")
        elif _simplify(row[0]) == 0:
            # (a) Zero pivot of a non-zero row: eps, with signs read as eps -> 0+.
            row = [eps, *row[1:]]
            events.append(f"zero pivot in row s^{n - i}")
        rows.append(row)
    return rows, events


def routh_table(coeffs: Any, eps: sp.Symbol = EPSILON) -> list[list[sp.Expr]]:
    """Routh array of a polynomial, rows ``s^n`` down to ``s^0``, entries cancelled.

    Zero tests are identity tests (an entry vanishing only at special values of its symbols
    is not zero). The two zero-pivot cases, both meaning "not Hurwitz":

    (a) A row not all zero has a zero first element: it becomes ``eps`` (small, > 0); signs
        of later rows are read as ``eps -> 0+``. Roots on the imaginary axis or in the RHP.
    (b) A row is all zero: the row above holds an auxiliary (even or odd) polynomial A(s), a
        factor whose roots are symmetric about the origin (imaginary-axis or ``+-r`` pairs:
        marginal stability at best); the row is replaced by the coefficients of A'(s).

    Parameters
    ----------
    coeffs : sequence of numbers or SymPy expressions, or sympy.Poly
        Coefficients, highest power first.
    eps : sympy.Symbol, optional
        Stand-in for a zero pivot; default :data:`EPSILON`.

    Returns
    -------
    list of list of sympy.Expr
        ``n + 1`` rows; row ``i`` (power ``s^(n-i)``) has ``(n - i) // 2 + 1`` entries.

    Raises
    ------
    DesignError
        A coefficient not finite or not real, or a degree below 1.

    Examples
    --------
    >>> routh_table([1, 2, 3, 4])
    [[1, 3], [2, 4], [1], [4]]
    >>> routh_table([1, 1, 2, 2, 3])[2]  # case (a)
    [epsilon, 3]
    >>> routh_table([1, 0, 3, 0, 2])[1]  # case (b): A(s) = s^4 + 3 s^2 + 2
    [4, 6]
    """
    if not isinstance(eps, sp.Symbol):
        raise DesignError(f"eps must be a sympy.Symbol; received {eps!r}")
    c = _coefficients(coeffs)
    rows, _ = _routh(c, eps)
    n = len(c) - 1
    return [row[: (n - i) // 2 + 1] for i, row in enumerate(rows)]


def _first_column_signs(c: list[sp.Expr]) -> tuple[list[int], list[str]]:
    """Signs of the Routh first column of numbers ``c``, as EPSILON -> 0+, and the events."""
    rows, events = _routh(c, EPSILON)
    signs = []
    for num, den in (sp.fraction(_simplify(r[0])) for r in rows):
        # Near 0+ a polynomial has the sign of its lowest-order non-zero coefficient.
        low = [sp.Poly(x, EPSILON).coeffs()[-1] for x in (num, den)]
        signs.append(int(sp.sign(low[0] * low[1])))
    return signs, events


def _rhp_count(c: list[sp.Rational]) -> int:
    """Sign changes of the first columns of g = gcd(p(s), p(-s)) and of p / g, summed."""
    s = sp.Dummy("s")
    p = sp.Poly(c, s)
    # g takes every root symmetric about the origin: the eps limit of case (a) can miscount
    # imaginary-axis roots, and p / g has none; g alone is case (b), which counts right.
    g = sp.gcd(p, p.compose(sp.Poly(-s, s)))
    count = 0
    for q in [p] if g.degree() == 0 else [g, sp.div(p, g)[0]]:
        signs = _first_column_signs(q.all_coeffs())[0] if q.degree() >= 1 else []
        count += sum(1 for a, b in zip(signs, signs[1:], strict=False) if a != b)
    return count


def _hurwitz_minors(c: list[sp.Expr]) -> list[sp.Expr]:
    """Hurwitz minors Delta_1 .. Delta_n as products r_1 ... r_k of the Routh first column."""
    n = len(c) - 1
    rows, events = _routh(c, EPSILON)
    if not events:
        out, prod = [], sp.Integer(1)
        for row in rows[1:]:
            prod = _simplify(prod * row[0])
            out.append(prod)
        return out
    # A vanishing pivot leaves the products undefined: take the determinants themselves.
    h = sp.Matrix(n, n, lambda i, j: c[2 * j - i + 1] if 0 <= 2 * j - i + 1 <= n else _ZERO)
    return [_simplify(h[:k, :k].det(method="bareiss")) for k in range(1, n + 1)]


def _name(e: sp.Expr) -> str:
    """``e > 0`` with the positive terms first (``a1*a2 - a3 > 0``)."""
    terms = sp.expand(e).as_ordered_terms()
    pos = [sp.sstr(t) for t in terms if not t.could_extract_minus_sign()]
    neg = [sp.sstr(-t) for t in terms if t.could_extract_minus_sign()]
    text = " + ".join(pos) if pos else "-" + neg.pop(0)
    return "".join([text, *(f" - {t}" for t in neg)]) + " > 0"


@cache
def _minor_names(n: int, monic: bool) -> tuple[str, ...]:
    """Names of Delta_2 .. Delta_(n-1) for the generic polynomial a0 s^n + ... + an."""
    if n > 5:  # the minors get too long to serve as names
        return tuple(f"Delta_{k} > 0" for k in range(2, n))
    a = [sp.Integer(1), *sp.symbols(f"a1:{n + 1}")] if monic else list(sp.symbols(f"a0:{n + 1}"))
    return tuple(_name(d) for d in _hurwitz_minors(a)[1 : n - 1])


def hurwitz_conditions(coeffs: Any) -> list[HurwitzCondition]:
    """Necessary and sufficient conditions for all roots in the open left half-plane.

    A numeric leading coefficient is divided out (a symbolic one adds ``a0 > 0``). Conditions:
    ``a_i > 0`` for all ``i``, then ``Delta_k > 0`` for ``k = 2 .. n-1``, ``Delta_k`` the k-th
    Hurwitz minor, computed from the **Routh first column** as ``r_1 r_2 ... r_k`` (each
    ``r_k > 0`` multiplied through by the earlier, positive pivots; determinants if a pivot
    vanishes identically). As ``Delta_1 = a1`` and ``Delta_n = an Delta_(n-1)`` this is
    ``r_k > 0`` for all ``k``; the other ``a_i > 0`` are implied but name failures plainly.
    For ``s^4 + a1 s^3 + a2 s^2 + a3 s + a4``: ``a1 .. a4 > 0``, ``a1*a2 - a3 > 0`` and
    ``a1*a2*a3 - a1**2*a4 - a3**2 > 0``.

    Parameters
    ----------
    coeffs : sequence of numbers or SymPy expressions, or sympy.Poly
        Coefficients, highest power first.

    Returns
    -------
    list of HurwitzCondition
        ``name`` in generic ``a_i`` (``Delta_k > 0`` above degree 5); ``expr`` factored.
        Bad coefficients raise DesignError as in :func:`routh_table`.

    Examples
    --------
    >>> l1, l2, l3, l4, tau = sp.symbols("l1:5 tau", positive=True)
    >>> last = hurwitz_conditions([1, l1 / tau, l2 / tau**2, l3 / tau**3, l4 / tau**4])[-1]
    >>> last.name
    'a1*a2*a3 - a1**2*a4 - a3**2 > 0'
    >>> last.expr
    -(l1**2*l4 - l1*l2*l3 + l3**2)/tau**6
    """
    c = _coefficients(coeffs)
    conditions = []
    if not c[0].is_number:
        conditions.append(HurwitzCondition("a0 > 0", c[0]))
    elif c[0] != 1:
        c = [x / c[0] for x in c]
    n = len(c) - 1
    conditions += [HurwitzCondition(f"a{i} > 0", sp.factor(c[i])) for i in range(1, n + 1)]
    names = _minor_names(n, c[0] == 1)
    minors = _hurwitz_minors(c)[1 : n - 1]
    conditions += [HurwitzCondition(k, sp.factor(d)) for k, d in zip(names, minors, strict=True)]
    return conditions


def is_hurwitz(coeffs: Any, subs: Mapping | None = None) -> HurwitzVerdict:
    """Decide in exact arithmetic whether a numeric polynomial is Hurwitz.

    Coefficients (after ``subs``, a mapping symbol -> value) become exact rationals, a float
    at its exact binary value. Stable: no zero-pivot case (:func:`routh_table`) and a positive
    first column. The verdict agrees with :func:`hurwitz_conditions` (Hurwitz theorem; tested).

    Raises
    ------
    DesignError
        As :func:`routh_table`; also a value in ``subs`` not finite, or symbols left free.

    Examples
    --------
    >>> v = is_hurwitz([1, 2, 2, 4, 11, 10])  # case (a): zero in the first column
    >>> v.stable, v.rhp_roots
    (False, 2)
    """
    c = _numeric(coeffs, subs)
    signs, events = _first_column_signs(c)
    conditions = tuple((h.name, float(h.expr), bool(h.expr > 0)) for h in hurwitz_conditions(c))
    roots = tuple(complex(r) for r in np.roots([float(x) for x in c]))
    stable = not events and all(s > 0 for s in signs)
    return HurwitzVerdict(stable, conditions, _rhp_count(c), roots)


def rhp_root_count(coeffs: Any, subs: Mapping | None = None) -> int:
    """Number of roots with Re > 0 (imaginary-axis roots not counted): Routh sign changes.

    A case (a) zero pivot with imaginary-axis roots can fool the eps limit, so the factor
    ``gcd(p(s), p(-s))`` (the roots symmetric about the origin, case (b)) is counted apart.

    Examples
    --------
    >>> rhp_root_count([1, 0, 3, 3, 2, 3])  # roots 0.5 +- 1.66j, -1, +-j
    2
    """
    return _rhp_count(_numeric(coeffs, subs))


def require_hurwitz(coeffs: Any, what: str, subs: Mapping | None = None) -> HurwitzVerdict:
    """:func:`is_hurwitz`, raising :class:`DesignError` that names ``what`` if not Hurwitz.

    Raises
    ------
    DesignError
        ``"<what> is not Hurwitz: condition <name> fails (value <v>); ..."`` with the first
        failed condition; and the bad-input errors of :func:`is_hurwitz`.

    Examples
    --------
    >>> require_hurwitz([1, 1, 1, 5], "p")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    eha_design.errors.DesignError: p is not Hurwitz: condition a1*a2 - a3 > 0 fails (value -4)...
    """
    if not isinstance(what, str):
        raise DesignError(f"what must be a str naming the polynomial; received {what!r}")
    verdict = is_hurwitz(coeffs, subs)
    if not verdict.stable:
        name, value = next((k, v) for k, v, ok in verdict.conditions if not ok)
        raise DesignError(
            f"{what} is not Hurwitz: condition {name} fails (value {value:.3g}); "
            f"{verdict.rhp_roots} root(s) in the open right half-plane"
        )
    return verdict


def sliding_surface_polynomial(xi: Any, omega_n: Any) -> list[sp.Expr]:
    """Coefficients of ``s^2 + 2 xi omega_n s + omega_n^2``; ``xi`` [-], ``omega_n`` [rad/s] > 0.

    ``xi <= 0`` (a surface that is not Hurwitz) raises DesignError naming the argument.

    Examples
    --------
    >>> sliding_surface_polynomial(sp.Rational(1, 2), 10)
    [1, 10, 100]
    """
    xi, omega_n = _expr("xi", xi, True), _expr("omega_n", omega_n, True)
    return [sp.Integer(1), 2 * xi * omega_n, omega_n**2]


def _gains(l: Any, tau: Any) -> tuple[list[sp.Expr], sp.Expr]:
    if isinstance(l, (str, sp.Basic)) or not hasattr(l, "__len__") or len(l) != 4:
        raise DesignError(f"l must be 4 gains [l1, l2, l3, l4]; received {l!r}")
    return [_expr(f"l[{k}]", g) for k, g in enumerate(l)], _expr("tau", tau, True)


def eso_polynomial(l: Any, tau: Any) -> list[sp.Expr]:
    """Coefficients of the ESO polynomial with gains ``l_i / tau^i`` (corrected,
    docs/equations.md §4).

    ``s^4 + (l1/tau) s^3 + (l2/tau^2) s^2 + (l3/tau^3) s + l4/tau^4``, whose roots are those of
    ``s^4 + l1 s^3 + l2 s^2 + l3 s + l4`` divided by ``tau`` [s], which must be > 0.

    Examples
    --------
    >>> eso_polynomial([4, 6, 4, 1], sp.Rational(1, 2))
    [1, 8, 24, 32, 16]
    """
    (l1, l2, l3, l4), tau = _gains(l, tau)
    return [sp.Integer(1), l1 / tau, l2 / tau**2, l3 / tau**3, l4 / tau**4]


def eso_polynomial_as_printed(l: Any, tau: Any) -> list[sp.Expr]:
    """ESO polynomial with the paper's first gain ``tau*l1`` (erratum; kept for comparison).

    With :func:`bandwidth_gains` it is Hurwitz only for ``sqrt(2) - 1 < tau < sqrt(2) + 1``.
    """
    (l1, l2, l3, l4), tau = _gains(l, tau)
    return [sp.Integer(1), tau * l1, l2 / tau**2, l3 / tau**3, l4 / tau**4]

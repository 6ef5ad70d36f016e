"""Tests of eha_design.stability against numpy roots, textbook Routh arrays and the ESO algebra."""

import dataclasses
import doctest
import math
import re

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from eha_design import stability as stab
from eha_design.errors import DesignError

S = sp.Symbol("s")
EPS = stab.EPSILON
# Roots closer to the imaginary axis than MARGIN * (1 + max |root|) are not used to judge the
# Routh verdict: numpy.roots (companion-matrix eigenvalues in floats) has an error of roughly
# machine epsilon times the root condition number, up to ~1e-8 relative for the clustered roots
# of a random degree-8 polynomial, while the Routh verdict is exact for the float coefficients.
# 1e-6 keeps two orders of magnitude between the reference's error and the decision.
MARGIN = 1e-6


def random_polynomial(rng, degree):
    """Coefficients of a random real polynomial: from random roots, or random coefficients."""
    if rng.random() < 0.5:
        return list(rng.normal(size=degree + 1) * rng.choice([1.0, 10.0]))
    roots = []
    while len(roots) < degree:
        re_part = rng.uniform(-3.0, 0.3)  # mostly stable, so both verdicts occur often
        if degree - len(roots) >= 2 and rng.random() < 0.6:
            im_part = rng.uniform(0.1, 3.0)
            roots += [complex(re_part, im_part), complex(re_part, -im_part)]
        else:
            roots.append(re_part)
    return list(np.poly(roots).real * rng.uniform(0.5, 2.0))


def numpy_reference(coeffs):
    """(max real part, number of roots with Re > 0, whether every root is clear of the axis)."""
    r = np.roots(np.asarray(coeffs, dtype=float))
    tol = MARGIN * (1.0 + np.abs(r).max())
    return r.real.max(), int(np.sum(r.real > 0)), bool(np.all(np.abs(r.real) > tol)), tol


def first_column_sign_changes(coeffs):
    """Sign changes of the Routh first column, eps -> 0+ taken as eps = 1e-40 (exactly)."""
    signs = [sp.sign(row[0].subs(EPS, sp.Rational(1, 10**40))) for row in stab.routh_table(coeffs)]
    return sum(1 for a, b in zip(signs, signs[1:], strict=False) if a != b)


# ------------------------------------------------------------------ numeric verdict vs numpy


@pytest.mark.parametrize("degree", range(1, 9))
def test_routh_verdict_matches_numpy_roots(degree):
    rng = np.random.default_rng(1000 + degree)
    judged = stable = 0
    for _ in range(25):
        coeffs = random_polynomial(rng, degree)
        verdict = stab.is_hurwitz(coeffs)
        max_re, n_rhp, clear, tol = numpy_reference(coeffs)
        assert verdict.stable == all(ok for _, _, ok in verdict.conditions)
        if abs(max_re) > tol:
            judged += 1
            stable += verdict.stable
            assert verdict.stable == (max_re < 0), coeffs
        if clear:
            assert verdict.rhp_roots == n_rhp, coeffs
    assert judged >= 20  # near-marginal polynomials are rare: the margin hides no bug
    assert 0 < stable < judged or degree == 1


@pytest.mark.parametrize("degree", range(1, 9))
def test_first_column_sign_changes_count_rhp_roots(degree):
    rng = np.random.default_rng(2000 + degree)
    for _ in range(10):
        coeffs = random_polynomial(rng, degree)
        _, n_rhp, clear, _ = numpy_reference(coeffs)
        if clear:
            # Exact rationals: the array of the float values, with no rounding in the pivots.
            exact = [sp.Rational(c) for c in coeffs]
            assert first_column_sign_changes(exact) == n_rhp == stab.rhp_root_count(coeffs)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(-4, 4), min_size=2, max_size=7).filter(lambda c: c[0] != 0))
def test_hurwitz_iff_routh_conditions_hold_on_integer_polynomials(coeffs):
    # Small integers give many zero pivots, all-zero rows and imaginary-axis roots.
    verdict = stab.is_hurwitz(coeffs)
    assert verdict.stable == all(ok for _, _, ok in verdict.conditions)
    max_re, n_rhp, clear, tol = numpy_reference(coeffs)
    if abs(max_re) > tol:
        assert verdict.stable == (max_re < 0)
    if clear:
        assert verdict.rhp_roots == n_rhp


# Integer factors with known roots: (polynomial, roots with Re > 0, roots on the axis).
def known_factor(rng):
    a, b = int(rng.integers(1, 4)), int(rng.integers(-3, 4))
    return [
        ([1, 0, a], 0, 2),
        ([1, 0, -a], 1, 0),
        ([1, b], int(b < 0), int(b == 0)),
        ([1, b, a], 2 * int(b < 0), 2 * int(b == 0)),
        ([1, 0], 0, 1),
    ][int(rng.integers(0, 5))]


def test_rhp_count_and_verdict_on_products_of_known_factors():
    # Repeated factors, imaginary-axis roots and +-r pairs give both zero-pivot cases often;
    # the exact count is known from the factors, with no numerical root finding.
    rng = np.random.default_rng(3)
    for _ in range(300):
        coeffs, n_rhp, n_axis = [1], 0, 0
        for _ in range(int(rng.integers(1, 4))):
            f, rhp, axis = known_factor(rng)
            coeffs, n_rhp, n_axis = list(np.polymul(coeffs, f)), n_rhp + rhp, n_axis + axis
        verdict = stab.is_hurwitz(coeffs)
        assert verdict.rhp_roots == n_rhp, coeffs
        assert verdict.stable == (n_rhp == n_axis == 0), coeffs


# ------------------------------------------------------------------ symbolic conditions


def test_quartic_conditions_equal_textbook_forms():
    a1, a2, a3, a4 = sp.symbols("a1:5", positive=True)
    conditions = stab.hurwitz_conditions([1, a1, a2, a3, a4])
    expected = [a1, a2, a3, a4, a1 * a2 - a3, a1 * a2 * a3 - a3**2 - a1**2 * a4]
    assert len(conditions) == len(expected)
    for cond, exp in zip(conditions, expected, strict=True):
        assert sp.simplify(cond.expr - exp) == 0
    assert [c.name for c in conditions[4:]] == [
        "a1*a2 - a3 > 0",
        "a1*a2*a3 - a1**2*a4 - a3**2 > 0",
    ]


def test_quartic_routh_first_column_is_hurwitz_minors_over_previous():
    a1, a2, a3, a4 = sp.symbols("a1:5", positive=True)
    col = [row[0] for row in stab.routh_table([1, a1, a2, a3, a4])]
    d2, d3 = a1 * a2 - a3, a1 * a2 * a3 - a3**2 - a1**2 * a4
    for got, exp in zip(col, [1, a1, d2 / a1, d3 / d2, a4], strict=True):
        assert sp.simplify(got - exp) == 0


@pytest.mark.parametrize("degree", [3, 5, 6])
def test_minors_from_routh_products_equal_hurwitz_determinants(degree):
    a = [sp.Integer(1), *sp.symbols(f"a1:{degree + 1}")]
    h = sp.Matrix(
        degree, degree, lambda i, j: a[2 * j - i + 1] if 0 <= 2 * j - i + 1 <= degree else 0
    )
    minors = [c.expr for c in stab.hurwitz_conditions(a)[degree:]]
    for k, got in enumerate(minors, start=2):
        assert sp.expand(got - h[:k, :k].det()) == 0


def test_conditions_above_degree_five_are_named_by_minor():
    names = [c.name for c in stab.hurwitz_conditions([1, 2, 3, 4, 5, 6, 7])]
    assert names[6:] == ["Delta_2 > 0", "Delta_3 > 0", "Delta_4 > 0", "Delta_5 > 0"]


def test_conditions_agree_with_numpy_at_random_points():
    a = sp.symbols("a1:5")
    conditions = stab.hurwitz_conditions([1, *a])
    rng = np.random.default_rng(7)
    for _ in range(200):
        values = rng.uniform(0.0, 5.0, 4)
        holds = all(float(c.expr.subs(dict(zip(a, values, strict=True)))) > 0 for c in conditions)
        max_re, _, _, tol = numpy_reference([1.0, *values])
        if abs(max_re) > tol:
            assert holds == (max_re < 0)


def test_symbolic_leading_coefficient_adds_a0_condition():
    a0, a1, a2 = sp.symbols("a0:3")
    conditions = stab.hurwitz_conditions([a0, a1, a2])
    assert [c.name for c in conditions] == ["a0 > 0", "a1 > 0", "a2 > 0"]


# ------------------------------------------------------------------ zero-pivot textbook cases


def test_first_column_zero_case_has_two_rhp_roots():
    # s^5 + 2s^4 + 2s^3 + 4s^2 + 11s + 10: the s^3 row is [0, 6] -> [eps, 6].
    coeffs = [1, 2, 2, 4, 11, 10]
    table = stab.routh_table(coeffs)
    assert table[2] == [EPS, 6]
    verdict = stab.is_hurwitz(coeffs)
    assert not verdict.stable
    assert verdict.rhp_roots == first_column_sign_changes(coeffs) == 2
    assert int(np.sum(np.roots(coeffs).real > 0)) == 2


def test_zero_pivot_in_quartic_has_two_rhp_roots():
    # s^4 + s^3 + 3s^2 + 3s + 2: the s^2 row is [0, 2] (case (a), not an all-zero row).
    coeffs = [1, 1, 3, 3, 2]
    assert stab.routh_table(coeffs)[2] == [EPS, 2]
    verdict = stab.is_hurwitz(coeffs)
    assert not verdict.stable and verdict.rhp_roots == 2
    assert int(np.sum(np.roots(coeffs).real > 0)) == 2


@pytest.mark.parametrize(
    ("coeffs", "derivative_row", "n_rhp"),
    [
        # (s + 1)(s^2 + 1)(s^2 + 3): A(s) = s^4 + 4s^2 + 3, A' = 4s^3 + 8s.
        ([1, 1, 4, 4, 3, 3], [4, 8], 0),
        # (s^2 + 2s + 2)(s^2 + 2)(s^2 + 4): A(s) = 2s^4 + 12s^2 + 16, A' = 8s^3 + 24s.
        ([1, 2, 8, 12, 20, 16, 16], [8, 24], 0),
        # (s + 2)(s^2 - 4)(s^2 + 1): A(s) = 2s^4 - 6s^2 - 8, roots +-2 and +-j.
        ([1, 2, -3, -6, -4, -8], [8, -12], 1),
    ],
)
def test_all_zero_row_cases(coeffs, derivative_row, n_rhp):
    table = stab.routh_table(coeffs)
    assert derivative_row in table  # the zero row, replaced by A'(s)
    verdict = stab.is_hurwitz(coeffs)
    assert not verdict.stable
    assert verdict.rhp_roots == first_column_sign_changes(coeffs) == n_rhp
    assert int(np.sum(np.roots(coeffs).real > 1e-6)) == n_rhp


def test_zero_pivot_with_imaginary_axis_roots_counts_right():
    # (s^2 + 1)(s + 1)(s^2 - s + 3): case (a) in row s^4 with roots +-j, 0.5 +- 1.66j, -1.
    coeffs = [1, 0, 3, 3, 2, 3]
    assert stab.routh_table(coeffs)[1][0] == EPS
    assert stab.rhp_root_count(coeffs) == int(np.sum(np.roots(coeffs).real > 1e-6)) == 2


@pytest.mark.parametrize(
    "coeffs",
    [[1, 1, 2, 2, 1, 1], [1, 1, 1, 0], [1, 0, 1], [1, 0, 0, 0], [1, 2, 1, 2]],
)
def test_imaginary_axis_roots_are_not_hurwitz(coeffs):
    # (s^2+1)^2 (s+1), s (s^2+s+1), s^2+1, s^3 and (s^2+1)(s+2): roots on the axis, none right.
    verdict = stab.is_hurwitz(coeffs)
    assert not verdict.stable
    assert verdict.rhp_roots == 0
    assert not all(ok for _, _, ok in verdict.conditions)


# ------------------------------------------------------------------ ESO polynomials


def test_bandwidth_gains_put_every_root_at_minus_omega0_over_tau():
    w0, tau = sp.symbols("omega0 tau", positive=True)
    coeffs = stab.eso_polynomial(stab.bandwidth_gains(w0), tau)
    poly = sum(c * S ** (4 - i) for i, c in enumerate(coeffs))
    assert sp.simplify(poly - (S + w0 / tau) ** 4) == 0


@pytest.mark.parametrize("tau", [0.01, 0.1, 0.5, 0.9])
def test_eso_roots_are_unit_tau_roots_divided_by_tau(tau):
    rng = np.random.default_rng(11)
    for _ in range(5):
        # Well-separated roots (two real, one complex pair) keep numpy.roots accurate.
        re1, re2 = rng.uniform(-9.0, -5.0), rng.uniform(-4.0, -2.0)
        z = complex(rng.uniform(-1.5, -0.5), rng.uniform(1.0, 3.0))
        l = np.poly([re1, re2, z, z.conjugate()]).real[1:]
        got = np.roots([float(c) for c in stab.eso_polynomial(l, tau)])
        want = np.roots([1.0, *l]) / tau
        # numpy.roots of separated roots is accurate to ~1e-13 relative; 1e-9 leaves margin
        # for the 1/tau^4 spread of the coefficients.
        np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(want), rtol=1e-9, atol=0)


def test_corrected_eso_is_hurwitz_over_the_stated_tau_range():
    for tau in np.linspace(0.01, 0.99, 25):
        assert stab.is_hurwitz(stab.eso_polynomial(stab.bandwidth_gains(50.0), tau)).stable


def test_printed_eso_boundary_from_routh_matches_numpy_roots():
    w0, tau = sp.symbols("omega0 tau", positive=True)
    conditions = stab.hurwitz_conditions(
        stab.eso_polynomial_as_printed(stab.bandwidth_gains(w0), tau)
    )
    d2, d3 = (c.expr for c in conditions[-2:])
    roots_d2 = [float(r) for r in sp.solve(d2, tau)]
    roots_d3 = sorted(float(r) for r in sp.solve(d3, tau))
    np.testing.assert_allclose(roots_d2, [1 / math.sqrt(6)], rtol=1e-12, atol=0)
    np.testing.assert_allclose(roots_d3, [math.sqrt(2) - 1, math.sqrt(2) + 1], rtol=1e-12, atol=0)
    # The binding lower boundary is Delta_3's (0.41421 > 1/sqrt(6) = 0.40825), independent of w0.
    boundary = roots_d3[0]

    def max_re(t, omega0):
        coeffs = stab.eso_polynomial_as_printed(stab.bandwidth_gains(omega0), t)
        return np.roots([float(c) for c in coeffs]).real.max()

    for omega0 in (1.0, 50.0):
        lo, hi = 0.3, 0.6  # unstable at lo, stable at hi
        assert max_re(lo, omega0) > 0 > max_re(hi, omega0)
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if max_re(mid, omega0) > 0 else (lo, mid)
        # A simple pair crosses the axis with non-zero speed and numpy's error there is
        # ~1e-14 relative, so the crossing is located to ~1e-12; 1e-9 leaves margin.
        np.testing.assert_allclose(0.5 * (lo + hi), boundary, rtol=0, atol=1e-9)
    for t in np.linspace(0.01, 0.414, 20):
        assert not stab.is_hurwitz(
            stab.eso_polynomial_as_printed(stab.bandwidth_gains(50.0), t)
        ).stable
    for t in (0.4143, 0.7, 1.0, 2.4):
        assert stab.is_hurwitz(stab.eso_polynomial_as_printed(stab.bandwidth_gains(50.0), t)).stable


def test_eso_with_symbols_and_subs_matches_numbers():
    l = sp.symbols("l1:5", positive=True)
    tau = sp.Symbol("tau", positive=True)
    values = dict(zip(l, stab.bandwidth_gains(30.0), strict=True)) | {tau: 0.3}
    symbolic = stab.is_hurwitz(stab.eso_polynomial(l, tau), subs=values)
    numeric = stab.is_hurwitz(stab.eso_polynomial(stab.bandwidth_gains(30.0), 0.3))
    assert symbolic.stable and numeric.stable
    assert [c[0] for c in symbolic.conditions] == [c[0] for c in numeric.conditions]
    # The same floats combined in another order (l2 / tau**2 after or before substitution):
    # they differ by a few ulps per operation; 1e-12 is far above that and far below a real change.
    np.testing.assert_allclose(
        [c[1] for c in symbolic.conditions], [c[1] for c in numeric.conditions], rtol=1e-12, atol=0
    )
    last = stab.hurwitz_conditions(stab.eso_polynomial(l, tau))[-1]
    assert (
        sp.simplify(last.expr * tau**6 - (l[0] * l[1] * l[2] - l[2] ** 2 - l[0] ** 2 * l[3])) == 0
    )


# ------------------------------------------------------------------ require_hurwitz, errors


def test_require_hurwitz_names_what_and_the_failed_condition():
    coeffs = stab.eso_polynomial_as_printed(stab.bandwidth_gains(50.0), 0.41)
    verdict = stab.is_hurwitz(coeffs)
    value = next(v for _, v, ok in verdict.conditions if not ok)
    assert value < 0
    message = (
        "ESO characteristic polynomial is not Hurwitz: condition "
        f"a1*a2*a3 - a1**2*a4 - a3**2 > 0 fails (value {value:.3g})"
    )
    with pytest.raises(DesignError, match=re.escape(message)):
        stab.require_hurwitz(coeffs, "ESO characteristic polynomial")
    with pytest.raises(DesignError, match=re.escape("condition a1*a2 - a3 > 0 fails")):
        stab.require_hurwitz(stab.eso_polynomial_as_printed(stab.bandwidth_gains(50.0), 0.2), "ESO")
    with pytest.raises(
        DesignError, match=re.escape("surface is not Hurwitz: condition a2 > 0 fails (value 0)")
    ):
        stab.require_hurwitz([1, 1, 0], "surface")


def test_require_hurwitz_returns_the_verdict_when_stable():
    verdict = stab.require_hurwitz(stab.sliding_surface_polynomial(0.707, 20.0), "sliding surface")
    assert verdict.stable and verdict.rhp_roots == 0 and len(verdict.roots) == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        verdict.stable = False


@pytest.mark.parametrize(
    ("xi", "omega_n", "match"),
    [
        (-0.5, 10.0, "xi must be > 0"),
        (0.0, 10.0, "xi must be > 0"),
        (0.7, -1.0, "omega_n must be > 0"),
        (math.nan, 10.0, "xi must be finite"),
        (sp.Symbol("x", negative=True), 1.0, "xi must be > 0"),
    ],
)
def test_sliding_surface_rejects_nonpositive_or_nonfinite(xi, omega_n, match):
    with pytest.raises(DesignError, match=match):
        stab.sliding_surface_polynomial(xi, omega_n)


def test_sliding_surface_coefficients_and_symbolic_conditions():
    xi, wn = sp.symbols("xi omega_n", positive=True)
    assert stab.sliding_surface_polynomial(xi, wn) == [1, 2 * xi * wn, wn**2]
    assert [c.expr for c in stab.hurwitz_conditions(stab.sliding_surface_polynomial(xi, wn))] == [
        2 * xi * wn,
        wn**2,
    ]


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: stab.is_hurwitz([1, math.nan, 2]), r"coeffs\[1\] must be finite"),
        (lambda: stab.is_hurwitz([1, math.inf]), r"coeffs\[1\] must be finite"),
        (lambda: stab.routh_table([1, 1j]), r"coeffs\[1\] must be real"),
        (lambda: stab.is_hurwitz([0, 3]), "degree >= 1"),
        (lambda: stab.is_hurwitz("s+1"), "coeffs must be a sequence"),
        (lambda: stab.is_hurwitz([1, S]), "free symbols s"),
        (lambda: stab.is_hurwitz([1, S], subs={S: math.nan}), r"subs\[s\] must be finite"),
        (lambda: stab.require_hurwitz([1, 1], 3), "what must be a str"),
        (lambda: stab.routh_table([1, 1], eps=0.1), "eps must be a sympy.Symbol"),
        (lambda: stab.eso_polynomial([1, 2, 3], 0.1), "l must be 4 gains"),
        (lambda: stab.eso_polynomial([1, 2, math.nan, 4], 0.1), r"l\[2\] must be finite"),
        (lambda: stab.eso_polynomial([1, 2, 3, 4], 0.0), "tau must be > 0"),
        (lambda: stab.eso_polynomial_as_printed([1, 2, 3, 4], math.inf), "tau must be finite"),
        (lambda: stab.bandwidth_gains(math.nan), "omega0 must be finite"),
        (lambda: stab.bandwidth_gains(-3.0), "omega0 must be > 0"),
    ],
)
def test_bad_input_raises_design_error_naming_the_argument(call, match):
    with pytest.raises(DesignError, match=match):
        call()


def test_input_forms_agree():
    poly = sp.Poly(S**3 + 2 * S**2 + 3 * S + 4, S)
    assert (
        stab.routh_table(poly)
        == stab.routh_table([1, 2, 3, 4])
        == stab.routh_table(np.array([1, 2, 3, 4]))
    )
    assert stab.is_hurwitz([0, 0, 1, 2]).conditions == stab.is_hurwitz([1, 2]).conditions
    assert stab.is_hurwitz([-1, -2, -3]).stable  # a negative leading coefficient is divided out


def test_docstring_examples_run():
    assert doctest.testmod(stab, raise_on_error=False).failed == 0

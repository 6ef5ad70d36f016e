"""Tests of eha_design.errata: the report states what an independent check confirms.

Each claim of the report is checked here by a separate computation: the symbolic ratio of the
printed and derived g3, the restored factor 4 of A3, the spurious term of A1, the dimensions of
the plant's own equations (which validates the dimension table), sigma' under the printed and
the derived Eq. 21 evaluated directly, and the ESO roots of a hand-built polynomial.
"""

import math

import numpy as np
import pytest
import sympy as sp

from eha_design import laws, plant
from eha_design.errata import (
    AMPERE,
    COEFFICIENT_DIMENSIONS,
    KG,
    METRE,
    SECOND,
    compare_expressions,
    dimension,
    errata_markdown,
    errata_report,
    parse_unit,
    unit_mismatches,
)
from eha_design.errors import DesignError

P = plant.P
BETA = P["cylinder.bulk_modulus"]


@pytest.fixture(scope="module")
def report(model):
    return {item.key: item for item in errata_report(model)}


# ----------------------------------------------------------------------------- reduced form
def test_g3_printed_over_derived_is_exactly_one_quarter(report):
    ratio = sp.simplify(plant.printed_reduced_form().g3 / plant.reduced_form().g3)
    assert ratio == sp.Rational(1, 4)
    assert report["g3"].ratio == "1/4"
    assert "factor 4" in report["g3"].verdict
    np.testing.assert_allclose(report["g3"].printed_value, report["g3"].derived_value / 4,
                               rtol=1e-12)


def test_a3_is_right_once_the_factor_4_is_restored(report):
    printed, derived = plant.printed_reduced_form().A3, plant.reduced_form().A3
    assert sp.simplify(printed.subs(BETA, 4 * BETA) - derived) == 0
    assert sp.simplify(printed - derived) != 0
    assert "factor 4" in report["A3"].verdict
    assert "spurious" not in report["A3"].verdict and "units" not in report["A3"].verdict


def test_a1_has_a_spurious_term(report):
    printed, derived = plant.printed_reduced_form().A1, plant.reduced_form().A1
    spurious = sp.simplify(printed.subs(BETA, 4 * BETA) - derived)
    Bc, Ks, M = P["cylinder.viscous_friction"], P["load.stiffness"], P["load.mass"]
    assert sp.simplify(spurious + Bc * Ks / M**2) == 0
    assert f"spurious term {-Bc * Ks / M**2}" in report["A1"].verdict
    assert "factor 4" in report["A1"].verdict


def test_a2_drops_bc_and_has_wrong_units(report):
    verdict = report["A2"].verdict
    assert "B_c dropped" in verdict and "wrong units" in verdict and "1/(kg*s)" in verdict


def test_fd_report_names_the_force_rate_and_the_units(report):
    fd = report["fd"].verdict
    assert "dF_L where F_L belongs" in fd and "dF_f where F_f belongs" in fd
    assert "factor 4" in fd
    units = report["fd_units"]
    assert "m/s^4" in units.verdict and "derived fd: all terms in m/s^3" in units.verdict
    assert units.details["printed_terms"]  # term -> dimension, for the reader


def test_numeric_values_match_the_reduced_forms(report, model):
    derived = plant.reduced_form().numeric(model)
    for key in ("g3", "A1", "A2", "A3", "fd"):
        np.testing.assert_allclose(report[key].derived_value, float(derived[key]), rtol=1e-12,
                                   atol=0)
    # The printed fd has no term in F (only its rate): zero for a constant load.
    assert report["fd"].printed_value == 0.0 and report["fd"].derived_value < -3000


# ----------------------------------------------------------------------------- dimensions
def test_dimension_table_makes_the_plant_consistent():
    """Independent validation of the unit table: each term of row k of the 5-state model has
    the dimension of state k per second."""
    for row, unit in zip(plant.rhs(), plant.STATE_UNITS, strict=True):
        assert unit_mismatches(row, parse_unit(unit) / SECOND) == [], row


def test_derived_reduced_form_is_dimensionally_consistent():
    for key, expr in plant.reduced_form().as_dict().items():
        assert unit_mismatches(expr, COEFFICIENT_DIMENSIONS[key]) == [], key


def test_dimension_and_parse_unit_by_hand():
    assert parse_unit("V*s/rad") == KG * METRE**2 / (SECOND**2 * AMPERE)
    assert parse_unit("m^3/(s*Pa)") == METRE**4 * SECOND / KG
    assert parse_unit("-") == 1
    k = 4 * BETA / P["cylinder.volume"]
    assert dimension(k * P["cylinder.area"] ** 2) == KG / SECOND**2  # N/m
    with pytest.raises(DesignError, match=r"no SI dimension known for \['mystery'\]"):
        dimension(sp.Symbol("mystery") * k)


# ----------------------------------------------------------------------------- comparison
def test_compare_expressions_on_small_cases():
    Lc, V0, Bc = P["cylinder.leakage"], P["cylinder.volume"], P["cylinder.viscous_friction"]
    x = BETA * Lc / V0
    assert compare_expressions(x, x)[2] == "agrees"
    assert compare_expressions(x, 4 * x) == ("-3*L_c*beta_e/V_0", "1/4",
                                             "factor 4 (of 4*beta_e/V0) missing")
    assert "printed = 2 x derived" in compare_expressions(2 * x, x)[2]
    verdict = compare_expressions(-x + Bc, 4 * x + Bc)[2]
    assert "factor 4" in verdict and "sign of the term" in verdict
    assert "missing term B_c" in compare_expressions(x, x + Bc)[2]
    assert "spurious term B_c" in compare_expressions(x + Bc, x)[2]


# ----------------------------------------------------------------------------- control laws
GAINS = {laws.omega_n: 20.0, laws.xi: 0.707, laws.xi_min: 0.3, laws.xi_max: 0.7,
         laws.delta: 1.0, laws.epsilon: 0.5}


def _sigma_rate(model, u_law, surface, e, e_dot, e_ddot, xd=0.05):
    """sigma' along the reduced model with the law u_law (in estimates) evaluated at the true
    states (estimates = true values), computed directly from laws.surface_rate."""
    num = plant.reduced_form().numeric(model)
    coeffs = {laws.g3: num["g3"], laws.A1: num["A1"], laws.A2: num["A2"], laws.A3: num["A3"],
              laws.fd: num["fd"]}
    point = {laws.z1: xd + e, laws.z2: e_dot, laws.z3: e_ddot, laws.xd: xd, laws.xd1: 0,
             laws.xd2: 0, laws.xd3: 0}
    true = {laws.zh1: laws.z1, laws.zh2: laws.z2, laws.zh3: laws.z3, laws.zh4: laws.fd}
    rate = laws.surface_rate(surface, u_law.subs(true))
    sigma = surface.sigma.subs(laws.ERRORS)
    subs = {**GAINS, **coeffs}
    return float(sigma.subs(point).subs(subs)), float(rate.subs(point).subs(subs))


def test_printed_eq21_drives_sigma_away_and_derived_law_reaches(model, report):
    surface = laws.dv_surface()
    for s0 in (1e-3, -1e-3):
        sigma, rate = _sigma_rate(model, laws.printed_eq21(), surface, 0.0, 0.0, s0)
        assert sigma == pytest.approx(s0, rel=1e-12)
        assert sigma * rate > 0  # the printed law pushes sigma away from the surface
        sigma, rate = _sigma_rate(model, laws.dvsmc_law("sign").u, surface, 0.0, 0.0, s0)
        # Derived law: sigma' = -epsilon sign(sigma) exactly (1e-9: float cancellation of
        # terms of ~1e2 m/s^3).
        assert sigma * rate == pytest.approx(-0.5 * abs(sigma), rel=1e-9)
    item = report["eq21_sigma_rate"]
    assert item.printed_value > 0
    np.testing.assert_allclose(item.derived_value, -0.5 * 1e-3, rtol=1e-9)
    sigma, rate = _sigma_rate(model, laws.printed_eq21(), surface, 0.0, 0.0,
                              item.details["sigma_m_s2"])
    np.testing.assert_allclose(item.printed_value, sigma * rate, rtol=1e-9)


def test_derived_law_difference_is_zero_and_printed_is_not(report):
    assert report["eq21_sigma_rate"].details["derived_extra_rate"] == "0"
    assert report["eq14_sigma_rate"].details["derived_extra_rate"] == "0"
    assert "g3 + 1" in report["eq21"].verdict  # the epsilon term outside g3^-1
    assert "f_d" in report["eq14"].verdict     # Eq. 14 as printed does not compensate fd


def test_printed_eq14_has_a_point_driving_sigma_away(model, report):
    surface = laws.classical_surface()
    products = [np.prod(_sigma_rate(model, laws.printed_eq14(), surface, 0.0, 0.0, s0))
                for s0 in (1e-3, -1e-3)]
    assert max(products) > 0
    np.testing.assert_allclose(report["eq14_sigma_rate"].printed_value, max(products), rtol=1e-9)


# ----------------------------------------------------------------------------- ESO
def test_eso_printed_gain_window_is_sqrt2_plus_minus_1(report):
    lo, hi = report["eso_l1"].details["printed_window"]
    # Closed form (Routh on s^4 + 4 tau^2 s^3 + 6 s^2 + 4 s + 1): tau^4 - 6 tau^2 + 1 < 0.
    # Bisection to 50 halvings of a scan step: 1e-9 is ample.
    np.testing.assert_allclose([lo, hi], [math.sqrt(2) - 1, math.sqrt(2) + 1], rtol=1e-9)
    assert report["eso_l1"].details["derived_stable_on_scan"] is True


def test_eso_polynomials_agree_with_the_stability_module():
    """Cross-stage check: det(sI - F) of the observer's error matrix vs the polynomials that
    eha_design.stability builds for the Routh-Hurwitz checks."""
    from eha_design import stability
    from eha_design.errata import eso_characteristic

    l, tau = [sp.Integer(v) for v in (8, 24, 32, 16)], sp.Rational(3, 10)
    subs = dict(zip(sp.symbols("l1:5", positive=True), l, strict=True))
    subs[sp.Symbol("tau", positive=True)] = tau
    for kind, built in (("printed", stability.eso_polynomial_as_printed(l, tau)),
                        ("derived", stability.eso_polynomial(l, tau))):
        ours = [c.subs(subs) for c in eso_characteristic(kind).all_coeffs()]
        assert [sp.nsimplify(c) for c in ours] == [sp.nsimplify(c) for c in built], kind


def test_eso_roots_by_hand_at_tau_0_2(report):
    tau = 0.2
    printed = np.roots([1, 4 * tau, 6 / tau**2, 4 / tau**3, 1 / tau**4])
    derived = np.roots([1, 4 / tau, 6 / tau**2, 4 / tau**3, 1 / tau**4])
    assert int(np.sum(printed.real > 0)) == report["eso_l1"].printed_value == 2
    assert int(np.sum(derived.real > 0)) == report["eso_l1"].derived_value == 0
    # (s + 1/tau)^4: a quadruple root; numpy spreads it by ~eps^(1/4) relative.
    np.testing.assert_allclose(derived, -1 / tau, rtol=1e-3)


# ----------------------------------------------------------------------------- output
def test_markdown_has_the_table_and_every_section(model, report):
    md = errata_markdown(model)
    assert md.startswith("# Errata of Wang et al. (2021)")
    for key in ("g3", "A1", "A2", "A3", "fd"):
        assert f"| {key} | $" in md
    for item in report.values():  # in a table cell "|" is escaped; in a section it is not
        assert item.verdict.replace("|", r"\|") in md or f"verdict: {item.verdict}" in md
    assert "## Eq. 22" in md


def test_items_serialise(report):
    import json

    json.dumps([item.to_dict() for item in report.values()], allow_nan=False)


def test_bad_gains_are_rejected(model):
    with pytest.raises(DesignError, match=r"unknown gain\(s\) \['omega'\]"):
        errata_report(model, gains={"omega": 3.0})
    with pytest.raises(DesignError, match="gain epsilon must be a finite number >= 0; "
                                          "received -1.0"):
        errata_report(model, gains={"epsilon": -1.0})
    with pytest.raises(DesignError, match="gain delta must be a finite number >= 0; "
                                          "received nan"):
        errata_report(model, gains={"delta": math.nan})

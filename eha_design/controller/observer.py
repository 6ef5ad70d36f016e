"""The fourth-order extended state observer (ESO) on the chain z1 -> z2 -> z3
(docs/equations.md §4).

Continuous form, with the measured position y = z1 and the virtual input u (motor speed)::

    zh1' = zh2 + L1 (y - zh1)
    zh2' = zh3 + L2 (y - zh1)
    zh3' = g3 u + h_hat + L3 (y - zh1)
    zh4' = L4 (y - zh1)

with ``L_i = l_i / tau^i`` (the paper prints ``tau l1`` for the first gain: an erratum).

Two variants:

- ``"model"``: h_hat = A3 zh3 + A2 zh2 + A1 zh1 + zh4, the known terms of the reduced form
  are used and zh4 estimates only fd [m/s^3];
- ``"integrator"``: h_hat = zh4, the bare integrator chain of the paper's literal reading;
  zh4 then estimates the whole drift h = A3 z3 + A2 z2 + A1 z1 + fd.

Beyond the continuous form: gains (:func:`bandwidth_L`, derived so that every error pole is at
``-omega_0``, and :func:`observer_gains` for a design), the linear matrices
(:func:`eso_matrices`), a CasADi function (:func:`eso_casadi`) and the exact zero-order-hold
discrete form for a sample time Ts (:func:`eso_discrete` with scipy's ``expm``;
:func:`eso_step_casadi` differentiable, from CasADi operations). Discretisation: u_obs and y are
held over the sample, so ``zh[k+1] = expm(F_o Ts) zh[k] + int_0^Ts expm(F_o s) ds G_o [u, y]``.

Examples
--------
>>> rhs = eso_rhs("integrator")
>>> rhs[0] == LG[0] * (y - zh1) + zh2
True
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np
import sympy as sp

from ..choices import ObserverVariant, Placement
from ..errors import DesignError
from ..model.symbolic import casadi_function, to_casadi
from .design import ObserverGains
from .laws import A1, A2, A3, g3, zh1, zh2, zh3, zh4
from .zoh import SQUARINGS, TAYLOR_ORDER, zoh, zoh_casadi

__all__ = [
    "L_UNITS",
    "LG",
    "MODEL_COEFFS",
    "VARIANTS",
    "ZH",
    "ZH_UNITS",
    "bandwidth_L",
    "DiscreteESO",
    "error_matrix",
    "error_matrix_numeric",
    "error_polynomial",
    "eso_casadi",
    "eso_discrete",
    "eso_matrices",
    "eso_rhs",
    "eso_step_casadi",
    "numeric_matrices",
    "observer_gains",
]

#: Observer state (estimates of position m, velocity m/s, acceleration m/s^2, disturbance m/s^3).
ZH = (zh1, zh2, zh3, zh4)
#: Measured position [m] and the virtual input (motor speed) [rad/s] fed to the observer.
y, u_obs = sp.symbols("y u_obs", real=True)
#: Scaled correction gains L_i = l_i / tau^i [1/s^i].
LG = sp.symbols("L1:5", real=True)


def eso_rhs(variant: str = "model") -> sp.Matrix:
    """The ESO right-hand side in ``ZH``, ``y``, ``u_obs``, ``LG`` and ``g3, A1..A3``."""
    innov = y - zh1
    if variant == "model":
        h_hat = A3 * zh3 + A2 * zh2 + A1 * zh1 + zh4
    elif variant == "integrator":
        h_hat = zh4
    else:
        raise ObserverVariant.error("observer variant", variant)
    return sp.Matrix(
        [
            zh2 + LG[0] * innov,
            zh3 + LG[1] * innov,
            g3 * u_obs + h_hat + LG[2] * innov,
            LG[3] * innov,
        ]
    )


def error_matrix(variant: str = "model") -> sp.Matrix:
    """The matrix of the estimation-error dynamics e' = F e (e = z - zh, with fd constant).

    Derived from :func:`eso_rhs` by differentiation: F = -d(zh')/d(zh) restricted to the
    innovation and model terms, i.e. the Jacobian of the true-minus-estimate dynamics.
    """
    true = sp.symbols("t1:5", real=True)
    h_true = (A3 * true[2] + A2 * true[1] + A1 * true[0] + true[3]) if variant == "model" \
        else true[3]
    true_rhs = sp.Matrix([true[1], true[2], g3 * u_obs + h_true, 0])
    est = eso_rhs(variant).subs(y, true[0])
    err = sp.symbols("e1:5", real=True)
    subs = {ZH[k]: true[k] - err[k] for k in range(4)}
    err_rhs = (true_rhs - est).subs(subs)
    F = sp.expand(err_rhs).jacobian(err)
    if sp.expand(err_rhs - F * sp.Matrix(err)) != sp.zeros(4, 1) or F.free_symbols & set(true):
        raise RuntimeError("ESO error dynamics are not linear and autonomous")
    return F


# --------------------------------------------------------------------------- gains and matrices

#: Observer bandwidth [rad/s] and the Laplace variable, for the symbolic gain derivation.
omega0 = sp.Symbol("omega_0", positive=True)
s_lap = sp.Symbol("s")
VARIANTS = ObserverVariant.values()
#: Order and units of the ESO state, of the scaled gains L and of the model coefficients.
ZH_UNITS = ("m", "m/s", "m/s^2", "m/s^3")
L_UNITS = ("1/s", "1/s^2", "1/s^3", "1/s^4")
MODEL_COEFFS = (g3, A1, A2, A3)


def _check_variant(variant: str) -> str:
    return ObserverVariant.parse(variant, "observer variant").value


@cache
def _error_matrix(variant: str) -> sp.Matrix:
    return error_matrix(_check_variant(variant))


@cache
def error_polynomial(variant: str = "model") -> tuple[sp.Expr, ...]:
    """Coefficients (highest power first) of ``det(s I - F)``, F = :func:`error_matrix`.

    Examples
    --------
    >>> error_polynomial("integrator")
    (1, L1, L2, L3, L4)
    """
    F = _error_matrix(variant)
    p = sp.Poly((s_lap * sp.eye(4) - F).det(method="berkowitz"), s_lap)
    return tuple(sp.expand(c) for c in p.all_coeffs())


@cache
def bandwidth_L(variant: str = "model") -> tuple[sp.Expr, ...]:
    """Scaled gains ``L1..L4`` that make the error polynomial ``(s + omega_0)^4``.

    Derived by matching the coefficients of :func:`error_polynomial` with those of
    ``(s + omega_0)^4``; they are linear in L (the gains enter one column of F), so a linear
    solve suffices. For the bare chain this is ``[4 w0, 6 w0^2, 4 w0^3, w0^4]``; for the model
    variant the known terms shift them (``L1 = 4 w0 + A3`` ...).

    Examples
    --------
    >>> bandwidth_L("model")[0]
    A3 + 4*omega_0
    """
    coeffs = error_polynomial(variant)
    target = sp.Poly((s_lap + omega0) ** 4, s_lap).all_coeffs()
    eqs = [sp.expand(c - t) for c, t in zip(coeffs[1:], target[1:], strict=True)]
    M, rhs = sp.linear_eq_to_matrix(eqs, LG)
    if M.det() == 0:
        raise RuntimeError(f"ESO {variant}: gains do not assign the error polynomial")
    sol = M.LUsolve(rhs)
    return tuple(sp.expand(v) for v in sol)


def observer_gains(observer_block, model_coeffs=None, variant: str | None = None) -> np.ndarray:
    """The numeric scaled gains ``L = [L1..L4]`` [1/s, 1/s^2, 1/s^3, 1/s^4] of a design.

    - explicit ``l`` in the block, or ``placement = "base"`` (the default: l from omega0):
      ``L_i = l_i / tau^i`` for either variant (the polynomial of the bare chain; with the
      model variant the error polynomial is then :func:`error_polynomial` at those L, which
      :mod:`eha_design.checks` checks);
    - ``placement = "error"``: :func:`bandwidth_L` at ``omega_0 / tau`` for the variant,
      so that every error pole is at ``-omega_0 / tau`` (the model variant needs
      ``model_coeffs = [g3, A1, A2, A3]``).

    Parameters
    ----------
    observer_block : eha_design.design.ObserverGains
    model_coeffs : array_like, optional
        :func:`eha_design.laws.model_coefficients`; required for the model variant's bandwidth.
    variant : str, optional
        Overrides ``observer_block.variant``.

    Examples
    --------
    >>> from eha_design.design import ObserverGains
    >>> observer_gains(ObserverGains(omega0=10.0, variant="integrator")).tolist()
    [40.0, 600.0, 4000.0, 10000.0]
    """
    variant = _check_variant(variant or observer_block.variant)
    # a block without a placement (a duck-typed one) gets the design's default, "base"
    placement = getattr(observer_block, "placement", ObserverGains.placement)
    if observer_block.l is not None or placement == Placement.BASE:
        return np.array(observer_block.scaled_gains(), dtype=float)
    w0 = observer_block.omega0 / observer_block.tau
    subs = {omega0: w0}
    if variant == "model":
        subs.update(_coeff_subs(model_coeffs, "model_coeffs (needed by the model variant)"))
    return np.array([float(e.subs(subs)) for e in bandwidth_L(variant)])


def _coeff_subs(model_coeffs, what: str = "model_coeffs") -> dict:
    if model_coeffs is None:
        raise DesignError(f"{what}: give [g3, A1, A2, A3]")
    c = np.asarray(model_coeffs, dtype=float).ravel()
    if c.shape != (4,) or not np.all(np.isfinite(c)):
        raise DesignError(f"{what} must be 4 finite numbers [g3, A1, A2, A3]; received "
                          f"{model_coeffs!r}")
    return dict(zip(MODEL_COEFFS, c.tolist(), strict=True))


def _gain_subs(L) -> dict:
    v = np.asarray(L, dtype=float).ravel()
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise DesignError(f"L must be 4 finite numbers [L1, L2, L3, L4]; received {L!r}")
    return dict(zip(LG, v.tolist(), strict=True))


@cache
def eso_matrices(variant: str = "model") -> tuple[sp.Matrix, sp.Matrix]:
    """``(F_o, G_o)`` with ``zh' = F_o zh + G_o [u_obs, y]``, the Jacobians of :func:`eso_rhs`.

    The ESO is linear in (zh, u_obs, y); this is checked. F_o equals :func:`error_matrix`.
    """
    f = eso_rhs(_check_variant(variant))
    Fo, Go = f.jacobian(ZH), f.jacobian([u_obs, y])
    if sp.expand(f - Fo * sp.Matrix(ZH) - Go * sp.Matrix([u_obs, y])) != sp.zeros(4, 1):
        raise RuntimeError("ESO is not linear in (zh, u_obs, y)")
    return Fo, Go


def numeric_matrices(variant: str, model_coeffs, L) -> tuple[np.ndarray, np.ndarray]:
    """:func:`eso_matrices` with numbers: ``F_o`` (4x4), ``G_o`` (4x2, columns u_obs, y)."""
    Fo, Go = eso_matrices(variant)
    subs = {**_coeff_subs(model_coeffs), **_gain_subs(L)}
    return np.array(Fo.subs(subs), dtype=float), np.array(Go.subs(subs), dtype=float)


def error_matrix_numeric(variant: str, model_coeffs, L) -> np.ndarray:
    """:func:`error_matrix` with numbers (4x4)."""
    subs = {**_coeff_subs(model_coeffs), **_gain_subs(L)}
    return np.array(_error_matrix(variant).subs(subs), dtype=float)


def eso_casadi(variant: str = "model") -> ca.Function:
    """``eso(zh[4], y, u_obs, model_coeffs[4], L[4]) -> zh_dot[4]``, generated from
    :func:`eso_rhs` (SX; every gain and model coefficient an input).

    Examples
    --------
    >>> f = eso_casadi("integrator")
    >>> np.array(f([0, 0, 0, 0], 1.0, 0.0, [1, 0, 0, 0], [1, 2, 3, 4])).ravel().tolist()
    [1.0, 2.0, 3.0, 4.0]
    """
    return casadi_function(
        f"eso_{_check_variant(variant)}",
        [("zh", ZH), ("y", [y]), ("u_obs", [u_obs]), ("model_coeffs", MODEL_COEFFS), ("L", LG)],
        [("zh_dot", list(eso_rhs(variant)))],
    )


@dataclass(frozen=True)
class DiscreteESO:
    """Exact ZOH form of the ESO over one sample: ``zh[k+1] = Phi zh[k] + Gamma [u[k], y[k]]``.

    Exact when ``u_obs`` and ``y`` are held constant over the sample (zero-order hold of the
    sampled measurement), which is how a sampled controller feeds it.
    """

    variant: str
    Ts: float
    Phi: np.ndarray
    Gamma: np.ndarray

    def step(self, zh, u_value: float, y_value: float) -> np.ndarray:
        """One update; ``zh`` [m, m/s, m/s^2, m/s^3], ``u_value`` [rad/s], ``y_value`` [m]."""
        return self.Phi @ np.asarray(zh, dtype=float) + self.Gamma @ np.array([u_value, y_value])

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of Phi (= exp(lambda_i Ts) of the continuous observer)."""
        return np.linalg.eigvals(self.Phi)


def eso_discrete(variant: str, Ts: float, model_coeffs, L) -> DiscreteESO:
    """The ESO discretised exactly (ZOH) with :func:`scipy.linalg.expm` of the augmented matrix.

    Parameters
    ----------
    variant : {"model", "integrator"}
    Ts : float
        Sample time [s].
    model_coeffs : array_like
        ``[g3, A1, A2, A3]``.
    L : array_like
        Scaled gains ``[L1..L4]`` (:func:`observer_gains`).

    Examples
    --------
    >>> d = eso_discrete("integrator", 0.005, [12.7, 0, 0, 0], [240, 21600, 864000, 12960000])
    >>> bool(np.all(np.abs(d.eigenvalues()) < 1))
    True
    """
    Fo, Go = numeric_matrices(variant, model_coeffs, L)
    Phi, Gamma = zoh(Fo, Go, Ts)
    return DiscreteESO(variant, float(Ts), Phi, Gamma)


def eso_step_casadi(variant: str = "model", Ts: float = 0.005, order: int = TAYLOR_ORDER,
                    squarings: int = SQUARINGS) -> ca.Function:
    """``eso_step(zh[4], y, u_obs, model_coeffs[4], L[4]) -> zh_next[4]``: the exact-ZOH update
    built from CasADi operations (:func:`eha_design.zoh.zoh_casadi`: degree-``order`` Taylor
    polynomial with ``squarings`` scaling-and-squaring steps), differentiable with respect to
    the gains L and the model coefficients. Its error against :func:`eso_discrete` is
    measured in tests/test_observer.py (test_casadi_zoh_accuracy).

    Examples
    --------
    >>> f = eso_step_casadi("integrator", 0.005)
    >>> f.name_in()
    ['zh', 'y', 'u_obs', 'model_coeffs', 'L']
    """
    Fo, Go = eso_matrices(_check_variant(variant))
    zh, yy, uu = ca.SX.sym("zh", 4), ca.SX.sym("y"), ca.SX.sym("u_obs")
    cm, Lv = ca.SX.sym("model_coeffs", 4), ca.SX.sym("L", 4)
    values = {**{s: cm[i] for i, s in enumerate(MODEL_COEFFS)},
              **{s: Lv[i] for i, s in enumerate(LG)}}
    F = ca.vertcat(*[ca.horzcat(*to_casadi(list(Fo.row(i)), values)) for i in range(4)])
    G = ca.vertcat(*[ca.horzcat(*to_casadi(list(Go.row(i)), values)) for i in range(4)])
    Phi, Gamma = zoh_casadi(F, G, float(Ts), order, squarings)
    nxt = ca.mtimes(Phi, zh) + ca.mtimes(Gamma, ca.vertcat(uu, yy))
    return ca.Function(f"eso_step_{variant}", [zh, yy, uu, cm, Lv], [nxt],
                       ["zh", "y", "u_obs", "model_coeffs", "L"], ["zh_next"])

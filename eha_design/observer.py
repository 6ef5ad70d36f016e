"""The fourth-order extended state observer (ESO) on the chain z1 -> z2 -> z3 (SPEC §4).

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

Examples
--------
>>> rhs = eso_rhs("integrator")
>>> rhs[0]
L1*(-zh1 + y) + zh2
"""

from __future__ import annotations

import sympy as sp

from .errors import DesignError
from .laws import A1, A2, A3, g3, zh1, zh2, zh3, zh4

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
        raise DesignError(f"observer variant must be 'model' or 'integrator'; received {variant!r}")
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

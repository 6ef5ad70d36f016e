"""Exact zero-order-hold (ZOH) discretisation of linear systems, numeric and in CasADi.

For ``x' = A x + B w`` with the input ``w`` held constant over one sample ``Ts``, the exact
discrete model is ``x[k+1] = Phi x[k] + Gamma w[k]`` with::

    expm([[A, B], [0, 0]] Ts) = [[Phi, Gamma], [0, I]]

(Van Loan's augmented-matrix form; no inversion of ``A`` is needed, so singular ``A`` such as
an integrator chain is fine). :func:`zoh` evaluates it with :func:`scipy.linalg.expm`;
:func:`zoh_casadi` builds the same map from CasADi operations (a degree-``order`` Taylor
polynomial with ``squarings`` scaling-and-squaring steps, :func:`expm_casadi`), so that it can be
differentiated with respect to the entries of ``A`` and ``B`` (gains, model coefficients). CasADi
3.8's own ``expm`` needs the SLICOT plugin, which the PyPI wheel does not ship.

Examples
--------
>>> import numpy as np
>>> Phi, Gamma = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0.1)
>>> np.round(Phi, 12).tolist(), np.round(Gamma.ravel(), 12).tolist()
([[1.0, 0.1], [0.0, 1.0]], [0.005, 0.1])
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..errors import DesignError

__all__ = [
    "SQUARINGS",
    "TAYLOR_ORDER",
    "expm_casadi",
    "zoh",
    "zoh_casadi",
]

#: Default Taylor degree and number of squarings of :func:`expm_casadi`. With them the CasADi
#: ZOH matrices agree with scipy's to 1.2e-14 of the largest entry, measured for the wang2021
#: ESO (both variants, bandwidth omega0 = 20..600 rad/s, Ts = 5 ms: spectral radius * Ts from
#: 0.1 to 3) and for the reduced model; tests/test_observer.py::test_casadi_zoh_accuracy
#: checks the ESO update at 1e-12.
TAYLOR_ORDER = 10
SQUARINGS = 5


def _check_ts(Ts) -> float:
    if isinstance(Ts, bool) or not isinstance(Ts, int | float) or not (math.isfinite(Ts)
                                                                        and Ts > 0):
        raise DesignError(f"sample time Ts must be a finite number > 0 s; received {Ts!r}")
    return float(Ts)


def zoh(A, B, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation ``(Phi, Gamma)`` of ``x' = A x + B w`` over ``Ts`` [s].

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Ts : float
        Sample time [s], > 0.

    Returns
    -------
    Phi : ndarray, shape (n, n)
        ``expm(A Ts)``.
    Gamma : ndarray, shape (n, m)
        ``int_0^Ts expm(A s) ds B``.

    Raises
    ------
    DesignError
        If the shapes do not match, an entry is not finite, or ``Ts`` is not > 0.

    Examples
    --------
    >>> Phi, Gamma = zoh([[-1.0]], [[1.0]], 1.0)
    >>> round(float(Phi[0, 0]), 12), round(float(Gamma[0, 0]), 12)
    (0.367879441171, 0.632120558829)
    """
    Ts = _check_ts(Ts)
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    n = A.shape[0]
    if A.shape != (n, n) or B.ndim != 2 or B.shape[0] != n:
        raise DesignError(f"zoh needs A (n x n) and B (n x m); received shapes {A.shape}, "
                          f"{B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise DesignError("zoh: A and B must be finite")
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    from scipy.linalg import expm  # scipy.linalg only when the numeric ZOH is asked for

    E = expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def expm_casadi(M, order: int = TAYLOR_ORDER, squarings: int = SQUARINGS):
    """``expm(M)`` from CasADi operations: ``(T_p(M / 2^s))^(2^s)``, ``T_p`` the Taylor polynomial.

    Works for ``SX``, ``MX`` and ``DM`` and is differentiable. The truncation error of one
    scaled step is about ``(r / 2^s)^(p+1) / (p+1)!`` relative, ``r`` the spectral radius of
    ``M`` (for non-normal ``M`` the eigenvector condition number multiplies it); the squarings
    multiply it by ``2^s``. The Taylor polynomial is evaluated by Horner's rule.

    Raises
    ------
    DesignError
        If ``order`` < 1 or ``squarings`` < 0.

    Examples
    --------
    >>> import casadi as ca
    >>> round(float(expm_casadi(ca.DM([[1.0]]))), 12)
    2.718281828459
    """
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise DesignError(f"order must be an integer >= 1; received {order!r}")
    if isinstance(squarings, bool) or not isinstance(squarings, int) or squarings < 0:
        raise DesignError(f"squarings must be an integer >= 0; received {squarings!r}")
    n = M.shape[0]
    eye = ca.DM.eye(n)
    X = M / float(2**squarings)
    # Horner: I + X (I + X/2 (I + X/3 (... (I + X/p))))
    P = eye
    for k in range(order, 0, -1):
        P = eye + ca.mtimes(X, P) / float(k)
    for _ in range(squarings):
        P = ca.mtimes(P, P)
    return P


def zoh_casadi(A, B, Ts, order: int = TAYLOR_ORDER, squarings: int = SQUARINGS):
    """The ZOH pair ``(Phi, Gamma)`` of :func:`zoh` as CasADi expressions (see :func:`expm_casadi`).

    ``A`` (n x n), ``B`` (n x m) and ``Ts`` may be symbolic (SX/MX) or numeric.

    Examples
    --------
    >>> import casadi as ca
    >>> Phi, Gamma = zoh_casadi(ca.DM([[-1.0]]), ca.DM([[1.0]]), 1.0)
    >>> round(float(Gamma), 12)
    0.632120558829
    """
    if not isinstance(Ts, ca.SX | ca.MX):
        Ts = _check_ts(Ts)
    A = A if hasattr(A, "shape") else ca.DM(A)
    B = B if hasattr(B, "shape") else ca.DM(B)
    n, m = A.shape[0], B.shape[1]
    top = ca.horzcat(A, B)
    M = ca.vertcat(top, ca.DM.zeros(m, n + m)) * Ts
    E = expm_casadi(M, order, squarings)
    return E[:n, :n], E[:n, n:]

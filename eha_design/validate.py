"""Validation of user input: one place for the checks and their message format.

Every message names the field, the requirement and the value received
(``"design.observer.tau must be > 0; received -1"``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import DesignError

if TYPE_CHECKING:
    import sympy as sp

__all__ = ["expression"]


def expression(name: str, value: Any, positive: bool = False) -> sp.Expr:
    """``value`` as an expression, finite, real if a number, > 0 if asked, else DesignError."""
    import sympy as sp  # SymPy is only needed (and loaded) for symbolic input

    try:
        e = sp.sympify(value)
    except (sp.SympifyError, TypeError, ValueError) as exc:
        raise DesignError(f"{name} must be a number or expression; received {value!r}") from exc
    if not isinstance(e, sp.Expr) or e.has(sp.nan, sp.oo, -sp.oo, sp.zoo):
        raise DesignError(f"{name} must be finite; received {value!r}")
    if e.is_number and e.is_real is False:
        raise DesignError(f"{name} must be real; received {value!r}")
    # A symbolic value passes unless known to be <= 0.
    if positive and (e.is_positive is False or (e.is_number and not e > 0)):
        raise DesignError(f"{name} must be > 0; received {value!r}")
    return e

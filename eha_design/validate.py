"""Validation of user input: one place for the checks and their message format.

Every message names the field, the requirement and the value received, e.g.
``"design.observer.tau must be > 0; received -1"`` or ``"motor.inertia must be > 0 kg*m^2;
received 0.0"``; the error class is the caller's (:class:`~eha_design.errors.ParameterError`
for model files and inputs, :class:`~eha_design.errors.DesignError` for designs) and
:class:`~eha_design.errors.ChoiceError` for an unknown option.

Examples
--------
>>> number("cylinder.area", 2e-4, unit="m^2", positive=True)
0.0002
>>> number("cylinder.area", -1, unit="m^2", positive=True)
Traceback (most recent call last):
...
eha_design.errors.ParameterError: cylinder.area must be > 0 m^2; received -1
"""

from __future__ import annotations

import math
import numbers
from dataclasses import fields
from typing import TYPE_CHECKING, Any

from .errors import ChoiceError, DesignError, ParameterError

if TYPE_CHECKING:
    import sympy as sp

    from .choices import Choice

__all__ = ["CheckedFields", "choice", "choice_error", "expression", "integer", "number"]


def number(where: str, value: Any, *, unit: str = "", positive: bool = False,
           nonneg: bool = False, allow_inf: bool = False,
           magnitude: tuple[float, float] | None = None,
           error: type[Exception] = ParameterError) -> float:
    """``value`` as a float: a real number (not a bool), finite, and > 0 or >= 0 if asked.

    Parameters
    ----------
    where : str
        The field's name in the message (``"motor.inertia"``, ``"step time t0"``).
    value : Any
        The value received.
    unit : str
        SI unit shown in the message (``"must be > 0 kg*m^2"``); empty: none shown.
    positive, nonneg : bool
        Require ``value > 0`` / ``value >= 0``.
    allow_inf : bool
        Accept ``±inf`` (never NaN).
    magnitude : (float, float), optional
        Require ``value == 0`` or ``lo <= |value| <= hi`` (in the SI unit).
    error : type
        The exception class raised.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        shown = f" [{unit}]" if unit else ""
        raise error(f"{where} must be a number{shown}; received {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise error(f"{where} must be finite; received {value!r}")
    shown = f" {unit}" if unit else ""
    if magnitude is not None and v != 0 and not magnitude[0] <= abs(v) <= magnitude[1]:
        raise error(f"{where} must be 0 or of magnitude {magnitude[0]:g} to {magnitude[1]:g}"
                    f"{shown} (SI); received {value!r}")
    if positive and not v > 0:
        raise error(f"{where} must be > 0{shown}; received {value!r}")
    if nonneg and v < 0:
        raise error(f"{where} must be >= 0{shown}; received {value!r}")
    return v


def integer(where: str, value: Any, minimum: int,
            error: type[Exception] = ParameterError) -> int:
    """``value`` as an int >= ``minimum`` (a bool or a float is rejected)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise error(f"{where} must be an integer >= {minimum}; received {value!r}")
    return int(value)


def choice(where: str, value: Any, choices: tuple[str, ...] | type[Choice]) -> str:
    """``value`` if it is one of ``choices`` (a tuple or a :class:`~eha_design.choices.Choice`
    class), as a plain string; else :class:`~eha_design.errors.ChoiceError`."""
    allowed = choices if isinstance(choices, tuple) else choices.values()
    if not isinstance(value, str) or value not in allowed:
        raise choice_error(where, value, allowed)
    return str(value)


def choice_error(where: str, value: Any, allowed: tuple[str, ...]) -> ChoiceError:
    """The error for ``value`` not in ``allowed`` (for code that has already branched on it)."""
    return ChoiceError(f"{where} must be one of {allowed}; received {value!r}")


class CheckedFields:
    """Mixin of frozen dataclasses whose float fields carry ``{"unit", "positive"}`` metadata.

    At construction every such field is checked by :func:`number` (> 0 if ``positive``, else
    >= 0) and stored as a float; :meth:`_where` names it in the message, :attr:`_error` is the
    class raised, :attr:`_magnitude` an optional range of magnitudes. A field's optional
    ``"hint"`` metadata is appended to the message of a value it refuses (what the sign means
    and what to do instead).
    """

    _section = ""
    _error: type[Exception] = ParameterError
    #: ``(lo, hi)``: every value must be 0 or of a magnitude in this range (see :func:`number`).
    _magnitude: tuple[float, float] | None = None

    def _where(self, name: str) -> str:
        return f"{self._section}.{name}" if self._section else name

    def __post_init__(self) -> None:
        for f in fields(self):
            if "unit" not in f.metadata:
                continue
            positive = f.metadata["positive"]
            try:
                value = number(self._where(f.name), getattr(self, f.name),
                               unit=f.metadata["unit"], positive=positive, nonneg=not positive,
                               magnitude=self._magnitude, error=self._error)
            except self._error as exc:
                if not f.metadata.get("hint"):
                    raise
                raise self._error(f"{exc} ({f.metadata['hint']})") from None
            object.__setattr__(self, f.name, value)


def expression(name: str, value: Any, positive: bool = False) -> sp.Expr:
    """``value`` as a SymPy expression, finite, real if a number, > 0 if asked, else
    :class:`~eha_design.errors.DesignError`."""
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

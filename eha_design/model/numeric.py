"""The plant's numbers without SymPy: the order of the parameter vector, the state names, the
parameter vector of a model and its equilibrium.

What the simulator needs on every run, kept apart from the symbolic plant
(:mod:`eha_design.model.plant`, which re-exports every name here) so that a process that
finds its derivations in the disk cache (:mod:`eha_design.diskcache`) never imports SymPy.

Examples
--------
>>> from eha_design.model.params import load_model
>>> op = equilibrium(load_model("wang2021"))
>>> STATE_NAMES[2], round(float(op.x[2]) / 1e6, 3)  # the pressure that holds the load [MPa]
('dp', 4.409)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .params import Model

__all__ = ["DYNAMIC_KEYS", "STATE_NAMES", "STATE_UNITS", "OperatingPoint", "equilibrium",
           "parameter_vector"]

#: Parameters that enter the dynamics, in the order of the CasADi parameter vector ``p``.
DYNAMIC_KEYS = (
    "motor.resistance", "motor.inductance", "motor.torque_constant",
    "motor.back_emf_constant", "motor.inertia", "motor.viscous_friction",
    "motor.friction_torque", "pump.displacement", "cylinder.area", "cylinder.volume",
    "cylinder.leakage", "cylinder.viscous_friction", "cylinder.bulk_modulus", "load.mass",
    "load.stiffness",
)  # fmt: skip

#: (section, field) of each of DYNAMIC_KEYS (parameter_vector reads them on every run).
_DYNAMIC_PATHS = tuple(tuple(k.split(".")) for k in DYNAMIC_KEYS)

STATE_NAMES = ("x", "v", "dp", "omega", "i")
STATE_UNITS = ("m", "m/s", "Pa", "rad/s", "A")


def parameter_vector(model: Model) -> np.ndarray:
    """The model's values in the order :data:`DYNAMIC_KEYS` (the CasADi input ``p``); of a
    :class:`~eha_design.model.params.ModelArrays`, one row per variant ``(B, 15)``."""
    vals = [getattr(getattr(model, s), n) for s, n in _DYNAMIC_PATHS]
    if isinstance(model, Model):
        return np.array(vals, dtype=float)
    return np.stack(np.broadcast_arrays(*vals, np.zeros(model.size)), axis=-1)[:, :-1]


@dataclass(frozen=True)
class OperatingPoint:
    """An equilibrium of the plant: states [SI], voltage [V], load force [N]."""

    x: np.ndarray
    U: float
    F_L: float
    F_f: float

def equilibrium(model: Model, position: float = 0.0, F_L_value: float | None = None,
                F_f_value: float | None = None) -> OperatingPoint:
    """The plant at rest at ``position`` [m] holding the load.

    Force balance A dp = FL + Ff + Ks x; the pump turns just fast enough to make up the
    leakage (Dp omega = Lc dp); the motor torque balances the pump torque and friction;
    the voltage drives that current against the back-EMF. Of a
    :class:`~eha_design.model.params.ModelArrays` (or with arrays ``F_L_value``,
    ``F_f_value``), every variant at once: ``x`` is ``(B, 5)``, the rest ``(B,)``.
    """
    if not 0.0 <= position <= np.min(model.cylinder.stroke):
        raise ParameterError(
            f"position must lie in the stroke [0, {model.cylinder.stroke}] m; received {position!r}"
        )
    fl = model.load.force if F_L_value is None else F_L_value
    ff = model.load.static_friction if F_f_value is None else F_f_value
    m, c, pu, ld = model.motor, model.cylinder, model.pump, model.load
    dp = (fl + ff + ld.stiffness * position) / c.area
    omega = c.leakage * dp / pu.displacement
    current = (m.viscous_friction * omega + pu.displacement * dp + m.friction_torque) / (
        m.torque_constant
    )
    voltage = m.resistance * current + m.back_emf_constant * omega
    if np.ndim(voltage):  # variants: one row each
        cols = np.broadcast_arrays(position, 0.0, dp, omega, current, voltage)
        return OperatingPoint(np.stack(cols[:5], axis=-1), voltage, fl, ff)
    return OperatingPoint(np.array([position, 0.0, dp, omega, current]), voltage, fl, ff)

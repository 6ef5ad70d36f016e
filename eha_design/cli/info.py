"""`eha-design info`: parameters, derived quantities and plausibility findings of a model.

Examples
--------
>>> from eha_design.cli import main
>>> main(["info", "wang2021", "--json"]) == 0  # doctest: +ELLIPSIS
{...
True
"""

from __future__ import annotations

import json
import math
import textwrap

__all__ = [
    "LABELS",
    "add_parser",
    "format_info",
    "info_dict",
    "run",
]

#: Human labels of the derived quantities, in display order.
LABELS = {
    "hydraulic_stiffness_N_m": "hydraulic stiffness 4*beta_e*A^2/V0",
    "stiffness_ratio": "load stiffness Ks / hydraulic stiffness",
    "hydraulic_natural_frequency_rad_s": "hydraulic natural frequency (eigenvalues)",
    "hydraulic_natural_frequency_hz": "hydraulic natural frequency (eigenvalues)",
    "hydraulic_damping_ratio": "hydraulic damping ratio (eigenvalues)",
    "hydraulic_natural_frequency_closed_form_rad_s":
        "hydraulic natural frequency (closed form, Ks=0)",
    "hydraulic_damping_ratio_closed_form": "hydraulic damping ratio (closed form, Ks=0)",
    "electrical_time_constant_s": "electrical time constant L/R",
    "no_load_speed_rad_s": "no-load motor speed U_bus/Ke",
    "no_load_piston_speed_m_s": "no-load piston speed Dp*U_bus/(Ke*A)",
    "speed_for_rated_piston_speed_rad_s": "motor speed for rated piston speed A*v/Dp",
    "speed_for_rated_piston_speed_under_load_rad_s": "motor speed, rated piston speed under load",
    "voltage_for_rated_piston_speed_under_load_V": "voltage, rated piston speed under load",
    "current_for_rated_piston_speed_under_load_A": "current, rated piston speed under load",
    "holding_pressure_Pa": "holding pressure (FL+Ff)/A",
    "leakage_flow_at_load_m3_s": "leakage flow at the holding pressure",
    "holding_speed_rad_s": "holding motor speed",
    "holding_current_A": "holding current",
    "holding_voltage_V": "holding voltage",
    "holding_speed_fraction": "holding speed / speed for rated piston speed",
    "holding_current_fraction": "holding current / current limit",
    "reflected_inertia_kg": "motor inertia reflected to piston Ja*(A/Dp)^2",
    "reflected_inertia_ratio": "reflected inertia / load mass",
    "max_force_at_rated_pressure_N": "force at rated pressure p*A",
    "max_reachable_position_m": "largest position at rated pressure under load",
    "current_for_rated_pressure_A": "current holding the rated pressure",
    "torque_to_back_emf_ratio": "Kt/Ke",
    "hydraulic_gain_Pa_m3": "hydraulic gain 4*beta_e/V0",
}  # fmt: skip


def add_parser(sub) -> None:
    p = sub.add_parser(
        "info", help="Parameters, derived quantities and plausibility warnings of a model"
    )
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(run=run)


def _number(v: float) -> str:
    return f"{v:.6g}" if math.isfinite(v) else str(v)


def _derived(model) -> tuple[dict, dict, list]:
    """Derived quantities, their units and the plausibility findings (the slow part: SymPy,
    CasADi and python-control are imported only here)."""
    from ..model.derived import UNITS, derived_quantities, plausibility

    return (derived_quantities(model).to_dict(), dict(UNITS),
            [f.to_dict() for f in plausibility(model)])


def info_dict(model) -> dict:
    """Everything ``info`` shows, as a JSON-ready dict (the derived part cached on disk by
    the model's values, :mod:`eha_design.diskcache`)."""
    from ..diskcache import cached
    from ..model.params import parameter_keys, parameter_unit

    params = {k: {"value": model.value(k), "unit": parameter_unit(k),
                  "source": model.sources.get(k, "")} for k in parameter_keys()}
    derived, units, findings = cached("info", (model.name, model.to_dict()),
                                      lambda: _derived(model))
    return {
        "model": model.name,
        "source": model.source,
        "path": str(model.path) if model.path else None,
        "parameters": params,
        "derived": derived,
        "units": units,
        "findings": findings,
    }


def format_info(data: dict) -> str:
    """The human-readable report of :func:`info_dict`."""
    from ..sanitize import one_line

    # model text is untrusted: newlines and terminal escape sequences are shown, not obeyed
    lines = [f"Model {one_line(data['model'])}: {one_line(data['source'])}"]
    if data["path"]:
        lines.append(f"File: {data['path']}")
    lines += ["", "Parameters (SI)"]
    width = max(len(k) for k in data["parameters"])
    for key, p in data["parameters"].items():
        src = f"  {one_line(p['source'])}" if p["source"] else ""
        lines.append(f"  {key:<{width}}  {_number(p['value']):>12}  {p['unit']:<11}{src}")
    lines += ["", "Derived quantities (SI)"]
    derived, units = data["derived"], data["units"]
    width = max(len(v) for v in LABELS.values())
    for key, label in LABELS.items():
        val = derived[key]
        shown = val if isinstance(val, str) else _number(val)
        lines.append(f"  {label:<{width}}  {shown:>12}  {units[key]}")
    poles = ", ".join(f"{re:.4g}{im:+.4g}j" if im else f"{re:.4g}"
                      for re, im in derived["open_loop_poles_rad_s"])
    lines.append(f"  {'open-loop poles (holding point)':<{width}}  {poles} rad/s")
    lines += ["", "Findings"]
    if not data["findings"]:
        lines.append("  none")
    for f in data["findings"]:
        wrapped = textwrap.wrap(f"{f['code']}: {f['message']}", width=100)
        lines.append(f"  {f['severity'].upper():<7}  {wrapped[0]}")
        lines += [" " * 11 + w for w in wrapped[1:]]
    n_warn = sum(f["severity"] == "warning" for f in data["findings"])
    lines += ["", f"{n_warn} warning(s), {len(data['findings']) - n_warn} info(s)"]
    return "\n".join(lines)


def run(args) -> int:
    from ..model.params import load_model

    data = info_dict(load_model(args.model))
    if args.json:
        print(json.dumps(data, indent=2, allow_nan=False))
    else:
        print(format_info(data))
    return 0

"""The published values of Wang et al., *Actuators* 2021, 10, 3: the only numbers of the study
that are not computed (read by :mod:`eha_design.study.reproduction` and the notebooks).

Keys: step heights in m; controllers by their :class:`~eha_design.choices.Controller` names.

Examples
--------
>>> PAPER["exp_overshoot_mm"]["smc"][0.05]
1.45
>>> paper_value("exp_settling_first_s", "pid", 0.005)
'> 1'
"""

from __future__ import annotations

__all__ = ["PAPER", "paper_value"]

#: Published values (docs/equations.md §8), the only numbers not computed here.
PAPER = {
    "sim_overshoot_pct": {"smc": {0.05: 12.0, 0.015: 6.7, 0.005: 6.7},
                          "dvsmc": {0.05: 0.0, 0.015: 0.0, 0.005: 0.0}},
    "exp_overshoot_mm": {"dvsmc": {0.005: 0.0, 0.015: 0.0, 0.05: 0.0},
                         "smc": {0.005: 0.1, 0.015: 0.23, 0.05: 1.45},
                         "pid": {0.005: 0.12, 0.015: 0.37, 0.05: 1.44}},
    # Fig. 9, settling "first time within ±1 %" [s]; None: "> 1 s" (longer than the record).
    "exp_settling_first_s": {"dvsmc": {0.005: 0.72, 0.015: 0.5, 0.05: 0.71},
                             "smc": {0.005: None, 0.015: 1.16, 0.05: 1.46},
                             "pid": {0.005: None, 0.015: 1.415, 0.05: 1.45}},
    "fig5_settling_s": {0.5: 0.8, 1.0: 0.3},
}


def paper_value(table: str, controller: str, key: float) -> float | str:
    """One published value as the paper states it: a number, ``"> 1"`` for a settling time
    beyond the record (None in :data:`PAPER`), ``"–"`` where the paper gives none."""
    row = PAPER[table].get(controller)
    if row is None or key not in row:
        return "–"
    value = row[key]
    return "> 1" if value is None else value

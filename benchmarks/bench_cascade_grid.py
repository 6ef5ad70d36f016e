"""The default cascade design's grid on a model: Ms and linear step overshoot per (lambda, kd).

For each move weight lambda of ``tuning.defaults.CASCADE_MOVE_WEIGHTS`` and each disturbance
factor kd (default: the grid ``CASCADE_DISTURBANCE_FACTORS`` plus 4, to show why it stops at 2),
the linear sampled loop of ``controller.cascade_design.loop_analysis`` on the model (exact ZOH
plant, inner loops, filter, Kalman, DV-SMC law): ``Ms / linear step overshoot``; ``U`` marks an
unstable loop. The pair the default design took is marked with ``*``. With ``--graph``, the
whole-graph linearisation of ``eha-design check`` adds its Ms and delay margin [samples] (the
second route; slower).

    python benchmarks/bench_cascade_grid.py [MODEL] [--kd 1,1.5,2,4] [--graph]

The last line::

    model=NAME picked_lambda=X picked_kd=X picked_ms=X min_ms=X
"""

from __future__ import annotations

import argparse
import math

from eha_design.controller.cascade_design import loop_analysis
from eha_design.model.params import load_model
from eha_design.tuning import defaults
from eha_design.tuning.resolve import design_for


def trial_design(design, lam: float, kd: float):
    """``design`` with the move weight ``lam`` and the disturbance rate ``kd * omega_n``."""
    import dataclasses as dc

    return design.replace(cascade=dc.replace(design.cascade, move_weight=lam,
                                             disturbance_rate=kd * design.dvsmc.omega_n))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--kd", default=",".join(f"{k:g}" for k in
                                             (*defaults.CASCADE_DISTURBANCE_FACTORS, 4.0)))
    ap.add_argument("--graph", action="store_true")
    a = ap.parse_args(argv)
    model = load_model(a.model)
    design = design_for(model)
    wn = design.dvsmc.omega_n
    kds = [float(k) for k in a.kd.split(",")]
    picked = (design.cascade.move_weight, round(design.cascade.disturbance_rate / wn, 6))
    print(f"# {model.name}: omega_n = {wn:g} rad/s, horizon {design.cascade.horizon}; "
          f"cells: Ms / linear step overshoot" + (" | graph Ms, delay margin [samples]"
                                                  if a.graph else ""))
    print("| lambda | " + " | ".join(f"kd = {k:g}" for k in kds) + " |")
    print("|---|" + "---|" * len(kds))
    ms_min, ms_pick = math.inf, math.nan
    for lam in defaults.CASCADE_MOVE_WEIGHTS:
        cells = []
        for kd in kds:
            d = trial_design(design, lam, kd)
            la = loop_analysis(model, model, d, "dvsmc")
            mark = "*" if (lam, round(kd, 6)) == picked else ""
            cell = (f"{mark}{la.ms:.3f} / {100 * la.step_overshoot:.2g} %"
                    + ("" if la.spectral_radius < 1 else " U"))
            if a.graph:
                from eha_design.verify import closed_loop as cl

                mg = cl.loop_margins(cl.linearise_loop(model, d, "dvsmc"))
                cell += f" | {mg.ms:.3f}, {mg.delay_margin_samples:.2f}"
            cells.append(cell)
            if kd in defaults.CASCADE_DISTURBANCE_FACTORS and la.spectral_radius < 1 \
                    and la.step_overshoot <= defaults.CASCADE_LINEAR_OVERSHOOT:
                ms_min = min(ms_min, la.ms)
            if mark:
                ms_pick = la.ms
        print(f"| {lam:g} | " + " | ".join(cells) + " |")
    print(f"model={model.name} picked_lambda={picked[0]:g} picked_kd={picked[1]:g} "
          f"picked_ms={ms_pick:.4g} min_ms={ms_min:.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Accuracy of the RK4 substep rule against the reference integrator, on every shipped model.

For each model (except those whose steps are physically unreachable), controller and step of
5/15/50 % of the stroke (horizon ``2 s / v_rated + 10 / w_c``: the travel and the transient,
where the deviation is made; ``w_c`` as in ``benchmarks/scenarios.py``), runs the compiled C
loop with the rule's ``n_sub`` (:func:`eha_design.sim.run.substeps_for`) and with the old
fixed 10, and the ``backend="reference"`` loop (SciPy LSODA, rtol 1e-10), and prints
max |x - x_ref| [um]. A run is "clean" when its reference run ends with no drive limit active
(``bench_controllers.at_limit_at_end``); the others end in a limit cycle at the drive limits,
where each switching instant amplifies any perturbation. The summary gives the worst
deviation over all runs and over the clean ones.

    python benchmarks/bench_substeps.py [--models a,b] [--controllers pid,smc,dvsmc]

Slow (the reference integrator: about 10-60 s per run).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_controllers import at_limit_at_end  # noqa: E402
from scenarios import position_bandwidth, scenarios  # noqa: E402

from eha_design.model.derived import plausibility  # noqa: E402
from eha_design.model.params import MODELS_DIR, load_model  # noqa: E402
from eha_design.sim.run import simulate, substeps_for  # noqa: E402
from eha_design.tuning.resolve import design_for  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--controllers", default="pid,smc,dvsmc")
    args = ap.parse_args(argv)
    names = args.models.split(",") if args.models else sorted(
        p.stem for p in MODELS_DIR.glob("*.toml"))
    worst_rule = worst_rule_ok = worst_10 = 0.0
    runs = 0
    print(f"{'model':24s} {'ctrl':6s} {'scenario':9s} {'n_sub':>5s} {'dev_rule_um':>11s} "
          f"{'dev_n10_um':>10s} clean")
    for name in names:
        model = load_model(name)
        bad = [f for f in plausibility(model) if f.code in ("stroke_unreachable",
                                                             "step_unreachable")]
        if bad:
            print(f"skip {name}: {bad[0].message}")
            continue
        design = design_for(model)
        n = substeps_for(model, design)
        for ctrl in args.controllers.split(","):
            for sc in (s for s in scenarios(model, design) if s.kind == "step"):
                T = 2 * sc.target / model.ratings.speed + 10 / position_bandwidth(model, design)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    kw = dict(on_divergence="return", **sc.options)
                    ref = simulate(model, ctrl, sc.reference, T, design, backend="reference",
                                   **kw)
                    rule = simulate(model, ctrl, sc.reference, T, design, **kw)
                    ten = simulate(model, ctrl, sc.reference, T, design, n_sub=10, **kw)
                k = min(len(ref.x), len(rule.x), len(ten.x))
                d_rule = float(np.abs(rule.x[:k] - ref.x[:k]).max()) * 1e6
                d_10 = float(np.abs(ten.x[:k] - ref.x[:k]).max()) * 1e6
                settled = not at_limit_at_end(ref)
                runs += 1
                worst_rule, worst_10 = max(worst_rule, d_rule), max(worst_10, d_10)
                if settled:
                    worst_rule_ok = max(worst_rule_ok, d_rule)
                print(f"{name:24s} {ctrl:6s} {sc.name:9s} {n:5d} {d_rule:11.4f} {d_10:10.4f} "
                      f"{'yes' if settled else 'NO'}", flush=True)
    print(f"runs={runs} max_dev_rule_um={worst_rule:.4g} max_dev_rule_clean_um="
          f"{worst_rule_ok:.4g} max_dev_n10_um={worst_10:.4g}")


if __name__ == "__main__":
    main()

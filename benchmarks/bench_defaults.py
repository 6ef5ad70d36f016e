"""Step metrics of the default design: SMC (xi = 0.707) vs DV-SMC, continuous vs sampled law.

Run: ``python benchmarks/bench_defaults.py [MODEL]``. Prints overshoot [mm] and settling time
(last entry into ±1 %) [s] of the 5, 15 and 50 mm steps under the model's load, 200 Hz, 40 Hz
feedback filter, 2.5 s runs. This is the measurement quoted in
``eha_design.tuning.defaults.default_outer_gains``.
"""

import sys
import warnings

from eha_design.design import design_for
from eha_design.params import load_model
from eha_design.simulate import simulate


def main(model_name: str = "wang2021") -> None:
    warnings.simplefilter("ignore")
    model = load_model(model_name)
    design = design_for(model)
    print(f"model {model.name}: {design.source}")
    for law in ("continuous", "sampled"):
        for controller in ("smc", "dvsmc"):
            cells = []
            for step in (0.005, 0.015, 0.05):
                m = simulate(model, controller, step, duration=2.5, design=design,
                             law=law).metrics()
                cells.append(f"{step * 1e3:g} mm: os {m.overshoot_m * 1e3:.3f} mm, "
                             f"ts {m.settling_time_s:.2f} s")
            print(f"{law:10s} {controller:5s} " + " | ".join(cells))


if __name__ == "__main__":
    main(*sys.argv[1:])

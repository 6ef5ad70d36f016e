"""The default controllers on a model and on plants that differ from it (issue 10, wang2021 goals).

The controller keeps its design and its model (``controller_model`` = the nominal model); the
plant changes: bulk modulus x0.7 and x1.3, mass x1.5, leakage x2 and x0.5, and a load twice
what the model assumes. Scenarios on each plant:

- steps of 5, 15 and 50 % of the stroke (the paper's 5/15/50 mm on wang2021), 1.5 s, from rest
  at 0: overshoot [% of the step] and settling (last entry into ±1 %) [s];
- a sine of amplitude 10 % of the stroke at 0.5 Hz from rest at 0 (10 mm on wang2021), 4 s:
  max |error| after the first second [mm];
- a load step of +60 % of the model's load (5 -> 8 kN on wang2021; the same +3 kN on top of
  each plant's own load, e.g. 10 -> 13 kN on "load x2") at 0.5 s while holding half the
  stroke: peak deviation [mm] and recovery (last time the deviation exceeds 5 % of its peak,
  after the step) [s].

On a model that needs them, the runs are longer and the sine slower (:func:`horizons`: a
0.8 m press at 0.06 m/s needs 6.7 s for its 50 % step); on wang2021 they are the ones above.

The last line::

    plants=N worst_overshoot_pct=X worst_settle_s=X worst_sine_mm=X worst_load_mm=X
    worst_recover_s=X

    python benchmarks/bench_robustness.py [MODEL] [--controllers dvsmc,smc,pid] [--nominal-only]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings

import numpy as np
from scenarios import (
    SETTLE_TIME_CONSTANTS,
    SINE_SPEED_FRACTION,
    position_bandwidth,
)

from eha_design.model.params import load_model
from eha_design.sim.references import Step
from eha_design.sim.run import simulate
from eha_design.tuning.resolve import design_for

VARIANTS = (("nominal", {}), ("bulk modulus x0.7", {"cylinder.bulk_modulus": 0.7}),
            ("bulk modulus x1.3", {"cylinder.bulk_modulus": 1.3}),
            ("mass x1.5", {"load.mass": 1.5}), ("leakage x2", {"cylinder.leakage": 2.0}),
            ("leakage x0.5", {"cylinder.leakage": 0.5}), ("load x2", {"load.force": 2.0}))
STEPS = (0.05, 0.15, 0.5)


def scale(model, factors):
    if not factors:
        return model
    vals = {k: model.value(k) * f for k, f in factors.items()}
    return model.with_values(vals, name=f"{model.name} variant")


def horizons(model, design) -> dict:
    """The run lengths [s] and the sine frequency [Hz] of :func:`run`: the issue's wang2021
    scenarios (steps 1.5 s, sine 0.5 Hz for 4 s, load step at 0.5 s of a 1.5 s run), made
    longer or slower where the model needs it, by the rules of ``scenarios.py``: a step runs
    at least twice its travel at the rated speed plus 40 position-loop time constants, the
    sine's peak speed is at most half the rated speed and it runs at least 3 periods plus 10
    time constants, the load step's run at least 40 time constants after it. On wang2021 none
    of these is longer than the fixed one (its numbers are the issue's)."""
    S, v = model.cylinder.stroke, model.ratings.speed
    tau = 1.0 / position_bandwidth(model, design)
    f_sine = min(0.5, SINE_SPEED_FRACTION * v / (0.1 * S) / (2 * math.pi))
    return {"steps": {f: max(1.5, 2 * f * S / v + SETTLE_TIME_CONSTANTS * tau) for f in STEPS},
            "sine_hz": f_sine, "sine": max(4.0, 3 / f_sine + 10 * tau),
            "load": max(1.5, 0.5 + SETTLE_TIME_CONSTANTS * tau)}


def run(plant, model, design, controller):
    S = model.cylinder.stroke
    Ts = design.sample_time
    hz = horizons(model, design)
    out = {}
    for frac in STEPS:
        r = simulate(plant, controller, frac * S, duration=hz["steps"][frac], design=design,
                     controller_model=model, on_divergence="return")
        m = r.metrics()
        out[f"step{frac:g}"] = (100 * m.overshoot_m / (frac * S), m.settling_time_s)
    r = simulate(plant, controller, f"sine:{0.1 * S}:{hz['sine_hz']:.12g}", duration=hz["sine"],
                 design=design, controller_model=model, on_divergence="return")
    # after the first second, or the first period of a slower sine
    first = max(1.0, 1.0 / hz["sine_hz"])
    out["sine_mm"] = 1e3 * float(np.max(np.abs(r.x - r.reference)[int(first / Ts):]))
    x0 = 0.5 * S
    r = simulate(plant, controller, x0, duration=hz["load"], design=design, x0=x0,
                 load=Step(plant.load.force + 0.6 * model.load.force, 0.5, plant.load.force),
                 controller_model=model, on_divergence="return")
    dev = np.abs(r.x - x0)[int(0.5 / Ts):]
    above = np.flatnonzero(dev > 0.05 * dev.max())
    out["load_mm"] = 1e3 * float(dev.max())
    out["recover_s"] = float(above[-1] * Ts) if above.size else 0.0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--controllers", default="dvsmc,smc")
    ap.add_argument("--nominal-only", action="store_true")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    model = load_model(a.model)
    design = design_for(model)
    print(f"# {model.name}: {design.source}")
    print(f"{'plant':20s} {'ctrl':6s} " + " ".join(f"{f:>5g}S os%/ts" for f in STEPS)
          + "  sine_mm load_mm recover_s")
    worst = dict(os=0.0, ts=0.0, sine=0.0, load=0.0, rec=0.0)
    variants = VARIANTS[:1] if a.nominal_only else VARIANTS
    t0 = time.perf_counter()
    for label, factors in variants:
        plant = scale(model, factors)
        for c in a.controllers.split(","):
            o = run(plant, model, design, c)
            steps = " ".join(f"{o[f'step{f:g}'][0]:6.2f}/{o[f'step{f:g}'][1]:5.3f}"
                             for f in STEPS)
            print(f"{label:20s} {c:6s} {steps}  {o['sine_mm']:7.3f} {o['load_mm']:7.3f} "
                  f"{o['recover_s']:9.3f}", flush=True)
            if c != "pid":
                worst["os"] = max(worst["os"], *(o[f"step{f:g}"][0] for f in STEPS))
                worst["ts"] = max(worst["ts"], *(o[f"step{f:g}"][1] for f in STEPS))
                worst["sine"] = max(worst["sine"], o["sine_mm"])
                worst["load"] = max(worst["load"], o["load_mm"])
                worst["rec"] = max(worst["rec"], o["recover_s"])
    print(f"# wall {time.perf_counter() - t0:.1f} s")
    print(f"plants={len(variants)} worst_overshoot_pct={worst['os']:.3g} "
          f"worst_settle_s={worst['ts']:.3g} worst_sine_mm={worst['sine']:.3g} "
          f"worst_load_mm={worst['load']:.3g} worst_recover_s={worst['rec']:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Step metrics of the default design: SMC (xi = 0.707) vs DV-SMC, continuous vs sampled law.

Run::

    python benchmarks/bench_defaults.py [MODEL] [--steps MM,MM,MM] [--controller-model rule|plant]
                                        [--fraction F] [--laws continuous,sampled]

Prints, for each step under the model's load (200 Hz, 40 Hz feedback filter, 2.5 s runs), the
overshoot [mm], the settling time (last entry into ±1 %) [s] and the error at 2.5 s [um], and
``ok`` when that error is below 10 um and the settling time is finite. Default steps: 5, 15
and 50 % of the stroke (wang2021: 5/15/50 mm). ``--controller-model rule`` (default) runs the
default design, whose ``controller_time_scale`` is
:func:`eha_design.tuning.defaults.controller_time_scale` (the controller's model has its
fastest mode at most ``F pi/Ts``, F = 1/3 unless ``--fraction``); ``plant`` sets the time
scale to 1: the controller uses the plant model itself (the behaviour before that rule).
This is the measurement quoted in :mod:`eha_design.tuning.defaults`.

Examples: ``python benchmarks/bench_defaults.py compact_eha --steps 3,10,30`` and the same
with ``--controller-model plant``.
"""

import argparse
import math
import warnings

from eha_design.design import design_for
from eha_design.errors import SimulationError
from eha_design.params import load_model
from eha_design.simulate import simulate
from eha_design.tuning.defaults import (
    CONTROLLER_MODE_FRACTION,
    controller_time_scale,
    fastest_model_mode,
)

#: A step "reaches" its target when |x(2.5 s) - target| is below this [m].
ESS_TOL = 10e-6


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--steps", help="step sizes [mm], comma-separated (default 5/15/50 %% of "
                                    "the stroke)")
    ap.add_argument("--controller-model", choices=("rule", "plant"), default="rule")
    ap.add_argument("--laws", default="continuous,sampled")
    ap.add_argument("--fraction", type=float, default=CONTROLLER_MODE_FRACTION,
                    help="rule's fastest controller-model mode as a fraction of pi/Ts")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    model = load_model(args.model)
    design = design_for(model)
    stroke = model.cylinder.stroke
    steps = ([float(s) * 1e-3 for s in args.steps.split(",")] if args.steps
             else [round(f * stroke, 6) for f in (0.05, 0.15, 0.5)])
    ts = design.sample_time
    rule = args.controller_model == "rule"
    k = controller_time_scale(model, ts, args.fraction) if rule else 1.0
    design = design.replace(controller_time_scale=k)
    print(f"model {model.name}: {design.source}")
    print(f"controller model: {args.controller_model} (time scale k = {k:.4g}; fastest mode "
          f"{fastest_model_mode(model):.1f} -> {fastest_model_mode(model) * k:.1f} rad/s, "
          f"pi/(3 Ts) = {math.pi / (3 * ts):.1f} rad/s)")
    for law in args.laws.split(","):
        for controller in ("smc", "dvsmc"):
            cells = []
            for step in steps:
                try:
                    res = simulate(model, controller, step, duration=2.5, design=design,
                                   law=law)
                except SimulationError as exc:
                    cells.append(f"{step * 1e3:g} mm: diverged ({str(exc)[:40]})")
                    continue
                m = res.metrics()
                err = res.x[-1] - step
                ok = abs(err) < ESS_TOL and math.isfinite(m.settling_time_s)
                cells.append(f"{step * 1e3:g} mm: os {m.overshoot_m * 1e3:.3f} mm, "
                             f"ts {m.settling_time_s:.2f} s, e {err * 1e6:+.1f} um"
                             f"{' ok' if ok else ' FAIL'}")
            print(f"{law:10s} {controller:5s} " + " | ".join(cells))


if __name__ == "__main__":
    main()

"""A computation delay known to the design, against the same delay unknown to it.

For each model and delay fraction ``F`` (``tau = F Ts``) the bench's scenarios
(``benchmarks/scenarios.py``: steps of 5/15/50 % of the stroke, the sine, the +50 % load step)
run twice on the graph with the delay:

- *aware*: the default design for ``tau`` (``design_for(model, computation_delay=tau)``): the
  law, its Kalman filter and the grid's choice know the delay;
- *unaware*: the default design for no delay, its law and Kalman filter computed for no delay
  (the delay only in the plant), the grid's choice of no delay.

    python benchmarks/bench_delay_aware.py [--models wang2021,compact_eha] [--fractions 0.5,1]
        [--controller dvsmc]

One line per model, fraction and design: each step as ok/overshoot/settling time, the sine's
largest error and the load step's peak deviation / recovery time (bench_controllers.py's
definitions). docs/controllers.md, "The computation delay", quotes its output.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("EHA_DESIGN_DISK_CACHE", "0")  # the unaware data are patched in below
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_controllers import run_scenario  # noqa: E402
from scenarios import design_at_delay, scenarios  # noqa: E402

import eha_design.sim.run as run  # noqa: E402
from eha_design.model.params import load_model  # noqa: E402
from eha_design.tuning.resolve import design_for  # noqa: E402

_ORIGINAL = run._cascade_data
_UNAWARE = {"on": False}


def _data(model, design, controller, *, filtered):
    """The cascade data of ``design``, or (unaware) of the same design without its delay."""
    if _UNAWARE["on"]:
        design = design.replace(computation_delay=0.0)
    return _ORIGINAL(model, design, controller, filtered=filtered)


def _text(r: dict) -> str:
    if r["kind"] == "step":
        return (f"{r['scenario']}:{'ok' if r.get('ok') else 'NO'}/"
                f"{r.get('overshoot_pct', 0):.3g}%/{r.get('settling_time_s', 0):.3g}s")
    if r["kind"] == "sine":
        return f"sine:{1e3 * r['sine_max_error_m']:.3g}mm"
    return f"load:{1e3 * r['load_peak_deviation_m']:.3g}mm/{r['load_recovery_s']:.3g}s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="wang2021,compact_eha,"
                    "benchmarks/unseen_models/elastic_load_eha.toml")
    ap.add_argument("--fractions", default="0.5,1")
    ap.add_argument("--controller", default="dvsmc")
    a = ap.parse_args(argv)
    run._cascade_data = _data
    for name in a.models.split(","):
        model = load_model(name)
        d0 = design_for(model)
        for f in (float(x) for x in a.fractions.split(",")):
            for label, design, unaware in (
                    ("aware", design_at_delay(model, f), False),
                    ("unaware", d0.replace(computation_delay=f * d0.sample_time), True)):
                _UNAWARE["on"] = unaware
                rows = [run_scenario(model, design, a.controller, sc)
                        for sc in scenarios(model, d0)]
                print(f"{name} F={f:g} {label:7s} {a.controller} (N {design.cascade.horizon}, "
                      f"lambda {design.cascade.move_weight:g}): "
                      + " ".join(_text(r) for r in rows), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

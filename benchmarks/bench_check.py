"""`eha-design check` on the default designs of every shipped model: the README's check table.

For each model and controller (PID, SMC, DV-SMC) the closed-loop check
(`eha_design.verify.closed_loop`): spectral radius, input sensitivity peak Ms, gain margin and
delay margin [samples] of the linearised sampled loop, and the verdict over every required row
(the linear limits, the nominal steps and the perturbed runs), naming what failed.

    python benchmarks/bench_check.py [--models wang2021,compact_eha]

The last line::

    models=N pass_pid=N pass_smc=N pass_dvsmc=N
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scenarios import design_at_delay  # noqa: E402

from eha_design.controller.margins import DELAY_SCAN_MAX  # noqa: E402
from eha_design.model.params import MODELS_DIR, load_model  # noqa: E402
from eha_design.verify.checks import check_all, failures  # noqa: E402

CONTROLLERS = (("pid", "PID"), ("smc", "SMC (cascade law)"), ("dvsmc", "DV-SMC (cascade law)"))


def _what(name: str) -> str:
    """A short label of a failed row: the quantity (Ms, delay margin, a perturbed run...)."""
    for key, label in (("Ms", "Ms"), ("delay margin", "delay margin"),
                       ("spectral radius", "stability"), ("gain x", "gain runs"),
                       ("more sample of delay", "delay run"), ("settles", "settling"),
                       ("overshoot", "overshoot"), ("stroke", "stroke"), ("limits", "limits")):
        if key in name:
            return label
    return name.split(": ", 1)[-1]


def _num(lin: dict, key: str, fmt: str) -> str:
    v = lin.get(key)
    return format(v, fmt) if isinstance(v, float) else str(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=",".join(sorted(
        p.stem for p in MODELS_DIR.glob("*.toml") if p.stem != "wang2021_as_printed")))
    ap.add_argument("--computation-delay", type=float, default=None, metavar="FRACTION",
                    help="design for (and check) a command that reaches the drive this "
                         "fraction of a sample after the sample instant, in [0, 1] (default: "
                         "each model's own, 0 unless its [design] states one)")
    a = ap.parse_args(argv)
    names = a.models.split(",")
    passed = {c: 0 for c, _ in CONTROLLERS}
    print("| model | controller | spectral radius | Ms | gain margin | delay margin [samples] "
          "| verdict |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        model = load_model(name)
        design = design_at_delay(model, a.computation_delay)
        rows, data = check_all(model, design, controllers=tuple(c for c, _ in CONTROLLERS))
        for c, label in CONTROLLERS:
            tag = f"closed loop ({c})"
            failed = [r for r in failures(rows) if r.name.startswith(tag)
                      or (c != "pid" and not r.name.startswith("closed loop"))]
            lin = data.get(c, {}).get("linear", {})
            what = sorted({_what(r.name) for r in failed})
            verdict = "pass" if not failed else "FAIL (" + ", ".join(what) + ")"
            passed[c] += not failed

            dm = lin.get("delay_margin_samples")
            # the exact margin is scanned up to DELAY_SCAN_MAX samples: at it, a lower bound
            dm_text = (f"≥ {DELAY_SCAN_MAX:g}" if isinstance(dm, (int, float))
                       and dm >= DELAY_SCAN_MAX - 1e-9 else _num(lin, "delay_margin_samples",
                                                                 ".2f"))
            print(f"| {name} | {label} | {_num(lin, 'spectral_radius', '.4f')} | "
                  f"{_num(lin, 'ms', '.2f')} | {_num(lin, 'gain_margin', '.2f')} | "
                  f"{dm_text} | {verdict} |")
    print(f"models={len(names)} " + " ".join(f"pass_{c}={n}" for c, n in passed.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

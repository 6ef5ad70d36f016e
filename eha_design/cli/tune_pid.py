"""`eha-design tune-pid`: tune the cascade PID loops by frequency-domain analysis.

Prints the gains, the margins measured by ``control.stability_margins`` and the bandwidths of
the current, speed and position loops, plus the default outer-loop (SMC/DV-SMC, ESO) gains;
optionally draws Bode plots with the margins marked and the closed-loop step responses, and
writes a design file that ``eha-design simulate --design`` accepts. Examples::

    eha-design tune-pid wang2021
    eha-design tune-pid compact_eha --json
    eha-design tune-pid wang2021 --position-wc 25 --position-pm 60 --plot figs --write d.toml

Without target options the command computes the model's default design
(:func:`eha_design.tuning.default_design`, which relaxes a target a model cannot meet and says
so); with any target option the targets are strict (an unreachable one is an error naming the
loop, the target and the best achievable) unless ``--adapt`` is given.
"""

from __future__ import annotations

import json
import math

__all__ = [
    "add_parser",
    "run",
]

_TARGET_OPTIONS = ("current_wc", "speed_wc", "position_wc", "pm", "current_pm", "speed_pm",
                   "position_pm", "position_structure", "sample_time", "filter_hz",
                   "min_separation")  # fmt: skip


def add_parser(sub) -> None:
    p = sub.add_parser(
        "tune-pid", help="Tune the cascade PID loops by frequency-domain analysis",
        description="Tune the current, speed and position PI(D) loops at target crossover "
        "frequencies [rad/s] and phase margins [deg]; margins measured with "
        "control.stability_margins. SI units.",
    )  # fmt: skip
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", default=None, metavar="DIR",
                   help="write bode.png and steps.png to DIR (created if missing; existing "
                   "files of these names are overwritten)")
    p.add_argument("--write", default=None, metavar="DESIGN.toml",
                   help="write the complete design ([design] TOML) to this file (an existing "
                   "file is overwritten unless it is the model file)")
    g = p.add_argument_group("targets (default: the model's default design)")
    g.add_argument("--current-wc", type=float, default=None, help="current-loop crossover [rad/s]")
    g.add_argument("--speed-wc", type=float, default=None, help="speed-loop crossover [rad/s]")
    g.add_argument("--position-wc", type=float, default=None,
                   help="position-loop crossover [rad/s]")
    g.add_argument("--pm", type=float, default=None, help="phase margin of every loop [deg]")
    g.add_argument("--current-pm", type=float, default=None, help="current-loop PM [deg]")
    g.add_argument("--speed-pm", type=float, default=None, help="speed-loop PM [deg]")
    g.add_argument("--position-pm", type=float, default=None, help="position-loop PM [deg]")
    g.add_argument("--position-structure", choices=("pi", "pid", "pi2dof"), default=None,
                   help="position controller structure (default pi2dof: the 2-DOF PI, whose "
                   "--position-pm is the minimum PM it must keep)")
    g.add_argument("--sample-time", type=float, default=None,
                   help="position-loop (outer) sample time [s]; default 0.005")
    g.add_argument("--filter-hz", type=float, default=None,
                   help="feedback Butterworth cut-off [Hz] (0: none); default 40")
    g.add_argument("--min-separation", type=float, default=None,
                   help="required crossover ratio between nested loops; default 5")
    g.add_argument("--adapt", action="store_true",
                   help="relax unreachable targets to the nearest feasible ones")
    p.set_defaults(run=run)


def _targets(args, model):
    """CascadeTargets from the command-line overrides of the model's default targets (None if
    there are none)."""
    from dataclasses import replace

    from ..tuning import CascadeTargets
    from ..tuning.defaults import default_targets

    if all(getattr(args, name) is None for name in _TARGET_OPTIONS):
        return None
    t = default_targets(model)
    loops = {}
    for name in ("current", "speed", "position"):
        lt = getattr(t, name)
        wc = getattr(args, f"{name}_wc")
        pm = getattr(args, f"{name}_pm")
        pm = args.pm if pm is None else pm
        changes = {}
        if wc is not None:
            changes["crossover_rad_s"] = wc
        if pm is not None:
            changes["phase_margin_deg"] = pm
        if name == "position":
            if args.position_structure is not None:
                changes["structure"] = args.position_structure
            if args.sample_time is not None:
                changes["sample_time"] = args.sample_time
        loops[name] = replace(lt, **changes)
    top = {}
    if args.filter_hz is not None:
        top["feedback_filter_hz"] = args.filter_hz
    if args.min_separation is not None:
        top["min_separation"] = args.min_separation
    return CascadeTargets(**loops, **top)


def run(args) -> int:
    from ..model.params import load_model
    from ..sim.results import jsonable
    from ..tuning import design_from_tuning, tune_cascade
    from ..tuning.defaults import default_targets
    from ._common import check_output_dir, check_output_file, model_path

    write = check_output_file(args.write, "--write", (model_path(args.model),))
    if args.plot:
        folder = check_output_dir(args.plot, "--plot")
        if folder.is_dir():  # a folder still to be created holds no file to check
            for name in ("bode.png", "steps.png"):
                check_output_file(folder / name, "--plot")
    model = load_model(args.model)
    targets = _targets(args, model)
    # no targets given: exactly the model's default design (relaxing what cannot be met)
    tuning = tune_cascade(model, default_targets(model) if targets is None else targets,
                          adapt=args.adapt or targets is None)
    design = design_from_tuning(model, tuning)
    if write:
        design.write(write)
    figures = []
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        from ..sanitize import mathtext_safe
        from ..sim import plots

        folder.mkdir(parents=True, exist_ok=True)
        figures.append(str(plots.save(plots.plot_bode_margins(
            tuning, title=f"{mathtext_safe(model.name)}: open loops C·G"),
            folder / "bode.png")))
        figures.append(str(plots.save(plots.plot_closed_loop_steps(
            tuning, title=f"{mathtext_safe(model.name)}: closed-loop unit steps (linear)"),
            folder / "steps.png")))
    outer = {"dvsmc": design.dvsmc.to_dict(), "smc": design.smc.to_dict(),
             "observer": {k: v for k, v in design.observer.to_dict().items() if v is not None}}
    if args.json:
        out = tuning.to_dict()
        out.update(model=model.name, outer=outer, sample_time=design.sample_time,
                   design_source=design.source, written=args.write, figures=figures)
        print(json.dumps(jsonable(out), indent=2))
        return 0
    print(f"model {model.name}: cascade PID tuning (margins by control.stability_margins)")
    head = (f"{'loop':9s} {'kp':>11s} {'ki':>11s} {'kd':>9s} {'wc [rad/s]':>11s} "
            f"{'PM [deg]':>9s} {'GM [dB]':>8s} {'BW [rad/s]':>11s}  units (error -> output)")
    print(head)
    for name, lp in tuning.loops.items():
        g = lp.gains
        gm = "inf" if not math.isfinite(lp.gain_margin_db) else f"{lp.gain_margin_db:.1f}"
        rate = f", sampled {1 / g.sample_time:g} Hz" if g.sample_time else ", continuous"
        print(f"{name:9s} {g.kp:11.4g} {g.ki:11.4g} {g.kd:9.3g} {lp.crossover_rad_s:11.4g} "
              f"{lp.phase_margin_deg:9.2f} {gm:>8s} {lp.bandwidth_rad_s:11.4g}  "
              f"{lp.units[0]} -> {lp.units[1]}{rate}")
        if g.setpoint_weight != 1.0 or g.anti_windup != "output":
            print(f"  2-DOF: setpoint weight b = {g.setpoint_weight:.4g} (proportional on "
                  f"b r - y), integral zero at wc/{g.kp * lp.crossover_rad_s / g.ki:.4g}, "
                  "anti-windup at the " + ("speed, current and voltage limits"
                                           if g.anti_windup == "drive" else "speed limit"))
        for note in lp.notes:
            print(f"  relaxed: {note}")
    sep = ", ".join(f"{k} {v:.1f}x" for k, v in tuning.separation.items())
    print(f"separation: {sep} (required >= {tuning.targets.min_separation:g}x)")
    print("linear range (error step before the proportional action reaches the next limit): "
          + ", ".join(f"{n} {lp.linear_range:.3g} {lp.units[0]}"
                      for n, lp in tuning.loops.items()))
    d, o = design.dvsmc, design.observer
    print(f"outer loop: omega_n {d.omega_n:g} rad/s, ESO omega0 {o.omega0:g} rad/s, "
          f"epsilon {d.epsilon:g} m/s^3, phi {d.phi:g} m/s^2, DV-SMC xi {d.xi_min:g}..."
          f"{d.xi_min + d.xi_max:g}, delta {d.delta:g} 1/m^2, SMC xi {design.smc.xi:g}")
    print(f"source: {design.source}")
    if args.write:
        print(f"design written to {args.write}")
    for f in figures:
        print(f"figure written to {f}")
    return 0

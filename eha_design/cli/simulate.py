"""`eha-design simulate`: simulate the closed loop and print metrics (text or JSON).

Examples::

    eha-design simulate wang2021 --controller dvsmc --reference step:0.05 --json
    eha-design simulate wang2021 --controller open-loop --reference voltage:65.9 --duration 0.5
    eha-design simulate my_model.toml --design my_design.toml --csv run.csv --plot run.png

A model without a ``[design]`` section (and no ``--design``) is simulated with
:func:`eha_design.tuning.default_design`, derived from the model by frequency-domain tuning of
the cascade (see that function; the design's ``source`` field, printed here, says how).
"""

from __future__ import annotations

import json
import math
import warnings

from ..choices import Backend, Controller, Law
from ..errors import ParameterError
from ._common import (
    add_backend,
    add_computation_delay,
    apply_backend,
    check_output_file,
    model_path,
    seed,
)

__all__ = [
    "CONTROLLER_CHOICES",
    "JSON_METRICS",
    "add_parser",
    "limit_excursions",
    "memory_estimate",
    "run",
]

CONTROLLER_CHOICES = Controller.values()
#: The metrics every --json output carries (SI units in the names).
JSON_METRICS = ("overshoot_m", "overshoot_pct", "settling_time_s", "settling_time_first_entry_s",
                "rise_time_s", "steady_state_error_m", "mae_m", "mse_m2", "iae_m_s", "itae_m_s2",
                "max_current_A", "max_voltage_V", "max_pressure_Pa", "effort_V2_s",
                "chattering_V_per_s")  # fmt: skip


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="Simulate the closed loop",
                       description="Simulate the closed loop (SI units). References: "
                       "step:FINAL[:T0], smooth:FINAL:RISE[:T0], ramp:FINAL:RISE[:T0], "
                       "trapezoid:FINAL:RISE:HOLD[:FALL], sine:AMP:FREQ_HZ (from rest at x0), "
                       "voltage:VOLTS (open loop).")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--controller", choices=CONTROLLER_CHOICES, default="dvsmc")
    p.add_argument("--reference", default="step:0.05",
                   help="reference [m] (or voltage [V] for open-loop); default step:0.05")
    p.add_argument("--duration", type=float, default=1.0, help="simulated time [s]")
    p.add_argument("--design", default=None, help="design TOML file (its [design] section)")
    add_computation_delay(p)
    p.add_argument("--load", type=float, default=None, help="load force FL [N]; default model's")
    p.add_argument("--x0", type=float, default=0.0, help="initial position [m]")
    p.add_argument("--law", choices=Law.values(), default=None,
                   help="SMC/DV-SMC law (default: the design's, the cascade law for a default "
                   "design): derived continuous law, paper's printed Eq. 14/21, the "
                   "sampled-data law or the cascade law")
    p.add_argument("--noise", type=float, default=0.0, help="position noise std [m]")
    p.add_argument("--seed", type=seed, default=0, help="noise seed (integer >= 0)")
    p.add_argument("--substeps", type=int, default=None,
                   help="RK4 substeps per sample, 1 to eha_design.sim.run.MAX_SUBSTEPS "
                   "(default: from the fastest mode of the continuous part); refused if the "
                   "step h = Ts/N makes RK4 unstable on that mode")
    add_backend(p, choices=Backend.values())
    p.add_argument("--json", action="store_true", help="print metrics and final state as JSON")
    p.add_argument("--csv", default=None, metavar="F", help="write every signal to a CSV file "
                   "(an existing file is overwritten)")
    p.add_argument("--plot", default=None, metavar="F", help="save a plot of the response "
                   "(PNG, PDF or SVG by the suffix; an existing file is overwritten)")
    p.set_defaults(run=run)


#: Fraction of the available memory one simulation may plan to use.
MEMORY_FRACTION = 0.5
#: Sines with fewer samples per period than this are warned about (10: the sampled reference
#: is then visibly polygonal and the loop's phase lag large).
MIN_SAMPLES_PER_PERIOD = 10


def _available_memory() -> int | None:
    """MemAvailable of /proc/meminfo [bytes] (None where there is no /proc)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def memory_estimate(duration: float, sample_time: float) -> int:
    """Bytes a run of ``duration`` [s] needs: per sample the states, outputs, reference (4),
    load, noise and time as float64, times 3 (rollout arrays, the result's copies, metrics)."""
    from ..sim.graph import N_STATE, OUT_NAMES

    samples = int(round(duration / sample_time)) + 1
    return samples * (N_STATE + len(OUT_NAMES) + 7) * 8 * 3


def _check_duration(duration: float, sample_time: float) -> None:
    if not (math.isfinite(duration) and duration >= sample_time):
        raise ParameterError(f"--duration must be >= the sample time {sample_time:g} s; "
                             f"received {duration!r}")
    need, avail = memory_estimate(duration, sample_time), _available_memory()
    if avail is not None and need > MEMORY_FRACTION * avail:
        per_s = memory_estimate(1.0, sample_time)
        raise ParameterError(
            f"--duration {duration:g} s needs about {need / 2**30:.3g} GiB "
            f"({int(duration / sample_time) + 1} samples at Ts = {sample_time:g} s), more than "
            f"{MEMORY_FRACTION:.0%} of the {avail / 2**30:.3g} GiB available; at most "
            f"{MEMORY_FRACTION * avail / per_s:.4g} s here")


def _check_substeps(n, model, design) -> None:
    """``--substeps`` by :func:`eha_design.sim.run.check_substeps` (bounds and RK4 stability on
    the fastest continuous mode), the message naming the option."""
    if n is None:
        return
    from ..sim.run import check_substeps

    try:
        check_substeps(n, model, design)
    except ParameterError as exc:
        raise ParameterError(f"--substeps {n}: {exc}") from None


def _check_reference(controller: str, reference: str, sample_time: float) -> None:
    """Open loop takes a voltage, closed loops a position; sines must be below Nyquist."""
    from ..sim.references import Sine, as_profile

    kind = reference.split(":")[0].strip().lower()
    if controller == "open-loop" and kind != "voltage":
        raise ParameterError(f"--reference {reference!r}: the open-loop reference is the motor "
                             "voltage [V]; use voltage:VOLTS (e.g. voltage:65)")
    if controller != "open-loop" and kind == "voltage":
        raise ParameterError(f"--reference {reference!r}: a voltage drives the open loop only "
                             f"(--controller open-loop); {controller} follows a position [m]")
    prof = as_profile(reference)
    if isinstance(prof, Sine):
        fs = 1.0 / sample_time
        if prof.frequency_hz >= 0.5 * fs:
            raise ParameterError(
                f"--reference {reference!r}: {prof.frequency_hz:g} Hz is at or above the "
                f"Nyquist frequency {0.5 * fs:g} Hz of the {fs:g} Hz outer loop; the sampled "
                "reference would alias")
        if prof.frequency_hz * MIN_SAMPLES_PER_PERIOD > fs:
            warnings.warn(f"--reference {reference!r}: {fs / prof.frequency_hz:.3g} samples per "
                          f"period at {fs:g} Hz (fewer than {MIN_SAMPLES_PER_PERIOD}): expect a "
                          "large phase lag", stacklevel=2)


def limit_excursions(model, res) -> list[str]:
    """Where the run left the model's limits: current above ``motor.current_limit``, pressure
    above ``ratings.pressure``, position outside the stroke (any controller)."""
    import numpy as np

    out = []
    lim = model.motor.current_limit
    i_max = float(np.max(np.abs(res.i)))
    if i_max > lim:
        out.append(f"current reached {i_max:.4g} A, above motor.current_limit {lim:g} A")
    p_max, p_rated = float(np.max(np.abs(res.dp))), model.ratings.pressure
    if p_max > p_rated:
        out.append(f"pressure reached {p_max / 1e6:.4g} MPa, above ratings.pressure "
                   f"{p_rated / 1e6:g} MPa")
    x_lo, x_hi, stroke = float(np.min(res.x)), float(np.max(res.x)), model.cylinder.stroke
    if x_lo < 0 or x_hi > stroke:
        out.append(f"position reached [{x_lo:.4g}, {x_hi:.4g}] m, outside the stroke "
                   f"[0, {stroke:g}] m")
    return out


def run(args) -> int:
    from ..model.params import load_model
    from ..sim.backend import resolve
    from ..sim.results import jsonable
    from ..sim.run import recording_end_stops, simulate
    from ..tuning.resolve import design_for

    inputs = (model_path(args.model), args.design)
    csv = check_output_file(args.csv, "--csv", inputs)
    plot = check_output_file(args.plot, "--plot", inputs)
    apply_backend(args)
    model = load_model(args.model)
    design = design_for(model, args.design, computation_delay=args.computation_delay)
    _check_reference(args.controller, args.reference, design.sample_time)
    _check_duration(args.duration, design.sample_time)
    _check_substeps(args.substeps, model, design)
    backend = resolve(args.backend)  # outside the recording below: its warning is shown
    options = {"x0": args.x0, "law": args.law, "noise_std": args.noise, "seed": args.seed}
    if args.load is not None:
        options["load"] = args.load
    if args.substeps is not None:
        options["n_sub"] = args.substeps
    with recording_end_stops() as notes:
        res = simulate(model, args.controller, args.reference, args.duration, design,
                       backend=backend, **options)
    if args.controller == "open-loop":
        metrics = {k: None for k in JSON_METRICS}
        metrics.update(max_current_A=float(abs(res.i).max()),
                       max_voltage_V=float(abs(res.outputs["voltage"]).max()),
                       max_pressure_Pa=float(abs(res.dp).max()))
    else:
        metrics = jsonable(res.metrics().to_dict())
    final = {name: float(res.state(name)[-1]) for name in res.state_names}
    excursions = limit_excursions(model, res)
    if csv:
        res.to_csv(csv)
    if plot:
        from ..sim import plots

        plots.save(res.plot(), plot)
    if args.json:
        out = {"model": model.name, "controller": args.controller, "reference": args.reference,
               "duration_s": args.duration, "sample_time_s": design.sample_time,
               "design_source": design.source or "model/design file",
               # the law of an SMC / DV-SMC (PID and open loop have none)
               "law": (args.law or design.law) if args.controller in ("smc", "dvsmc") else None,
               "metrics": metrics, "final": final, "events": res.events,
               "saturation": {k: bool(v.any()) for k, v in res.flags.items()},
               "limit_excursions": excursions, "backend": backend, "warnings": notes}
        print(json.dumps(jsonable(out), indent=2, allow_nan=False))
        return 0
    unit = "motor voltage [V]" if args.controller == "open-loop" else "position [m]"
    print(f"model {model.name}, controller {args.controller}, reference {args.reference} "
          f"({unit}), {args.duration:g} s at Ts = {design.sample_time:g} s, backend {backend}")
    print(f"design: {design.source or 'from the model / design file'}")
    for k, v in metrics.items():
        if v is not None:
            print(f"  {k:32s} {v:.6g}" if isinstance(v, float) else f"  {k:32s} {v}")
    print("final state: " + ", ".join(f"{k} = {v:.6g}" for k, v in final.items()))
    for k, v in res.flags.items():
        if v.any():
            print(f"  flag {k}: {int(v.sum())} samples")
    for note in notes:
        print(f"warning: {note}")
    for e in excursions:
        print(f"warning: limit exceeded: {e}")
    return 0

"""`eha-design optimise`: optimise the DV-SMC (or SMC) gains with CasADi and IPOPT.

The default design runs the cascade law: its surface and reaching gains and the move penalty
are optimised by IPOPT through the rolled closed-loop graph, its Kalman disturbance rate on a
grid (:mod:`eha_design.optimise.cascade`). ``--law continuous`` (or ``sampled``) optimises the
paper's laws with the ESO from the paper design (:func:`eha_design.tuning.defaults.
paper_design`) instead.

Examples::

    eha-design optimise wang2021
    eha-design optimise compact_eha --json --write optimised.toml
    eha-design optimise wang2021 --law continuous
    eha-design optimise wang2021 --scenarios 0.005,0.015,0.05,sine:0.01:1 --json
    eha-design optimise wang2021 --robust --write optimised.toml
    eha-design optimise wang2021 --baseline differential-evolution --weights overshoot=5
    eha-design optimise my_model.toml --config optimise.toml --bound omega0=20:100 --fix delta

The configuration is the ``[optimise]`` section of ``--config FILE``, else of the model file,
else the defaults (:mod:`eha_design.optimise.config`); the flags below override it. Progress
goes to stderr; ``--json`` prints the result (optimal gains, cost before and after, each
scenario's overshoot and settling time before and after, limits, checks) on stdout.
``--write`` saves the optimised design as a ``[design]`` file that ``simulate --design`` and
``export`` read, only if the result passed its re-check (:func:`eha_design.optimise.solve.
recheck`: 3x the horizon on the true loop, settled, in the stroke, off the limits, better
than the default design; and the design checks, :func:`eha_design.verify.checks.check_design`).
A failed result prints one line with its first reason on stderr, writes nothing and exits with
code 1 (every reason is in the ``--json`` output, ``failures``).
"""

from __future__ import annotations

import json
import math
import sys

from ..errors import ParameterError
from ._common import add_backend, apply_backend, check_output_file, model_path, seed

__all__ = [
    "BASELINES",
    "add_parser",
    "build_config",
    "parse_bound",
    "parse_pairs",
    "parse_scenarios",
    "run",
]

BASELINES = ("none", "differential-evolution", "nelder-mead")


def add_parser(sub) -> None:
    p = sub.add_parser("optimise", help="Optimise the DV-SMC / SMC gains with CasADi",
                       description="Optimise omega_n, xi_min, xi_max, delta, epsilon, phi and "
                       "the move penalty of the cascade law (and its Kalman disturbance rate "
                       "on a grid), or with --law continuous the paper law's gains and the ESO "
                       "bandwidth omega0 (SI units), by IPOPT with AD gradients through the "
                       "closed-loop simulation, under current, pressure and loop-robustness "
                       "limits.")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--design", default=None, help="starting design file ([design] section)")
    p.add_argument("--config", default=None, help="TOML file with an [optimise] section")
    p.add_argument("--controller", choices=("dvsmc", "smc"), default=None)
    p.add_argument("--law", choices=("cascade", "continuous", "sampled"), default=None,
                   help="the law to optimise (default: the design's: cascade for the default "
                   "design; continuous/sampled: the paper's laws with the ESO)")
    p.add_argument("--scenarios", default=None, metavar="LIST",
                   help="comma-separated steps in %% of the stroke (default 5%%,15%%,50%%) or "
                   "in m (e.g. 0.005,0.015,0.05; 'paper' = those), optionally with one "
                   "sine:AMPLITUDE:FREQ_HZ[:DURATION[:X0]] (from rest at X0 [m])")
    p.add_argument("--horizon", type=float, default=None,
                   help="time per step scenario [s] (default: from the model's time scales)")
    p.add_argument("--load", type=float, default=None, help="load force FL [N]")
    p.add_argument("--weights", default=None, metavar="K=V,...",
                   help="cost weights, e.g. itae=1,overshoot=2,effort=0.1,tracking=1")
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI",
                   help="bounds of a decision variable [SI] (repeatable)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME",
                   help="hold a decision variable at the design's value (repeatable)")
    p.add_argument("--placement", choices=("design", "base", "error"), default=None,
                   help="omega0 -> ESO gains (design.observer.placement)")
    p.add_argument("--starts", type=int, default=None, help="multistart count")
    p.add_argument("--max-iter", type=int, default=None, help="IPOPT iterations per start")
    p.add_argument("--seed", type=seed, default=None,
                   help="seed of the random starts (integer >= 0)")
    p.add_argument("--robust", action="store_true",
                   help="optimise over the plant variations of [optimise.robust]")
    p.add_argument("--robust-mode", choices=("worst", "mean"), default=None)
    p.add_argument("--robust-set", choices=("axes", "corners"), default=None)
    p.add_argument("--baseline", choices=BASELINES, default=None,
                   help="also run a derivative-free baseline on the same cost")
    p.add_argument("--no-compile", action="store_true",
                   help="evaluate on CasADi's VM instead of compiling C (slower; the same as "
                   "--backend casadi)")
    add_backend(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--write", default=None, metavar="DESIGN.toml",
                   help="write the optimised design (checked before optimising; an existing "
                   "file is overwritten unless it is the model, design or config file)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(run=run)


def _float(flag: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParameterError(f"{flag}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{flag}: {text!r} must be finite")
    return v


#: The paper's absolute steps [m] (Wang et al. 2021: 5, 15 and 50 mm), ``--scenarios paper``.
PAPER_STEPS = (0.005, 0.015, 0.05)


def parse_scenarios(text: str) -> dict:
    """``--scenarios`` -> config changes: ``steps`` [m] or ``step_fractions``, and ``sine``.

    Items: ``P%`` (a step of P % of the stroke), a number (a step [m]), ``paper`` (the paper's
    5, 15 and 50 mm), ``sine:AMPLITUDE:FREQ_HZ[:DURATION[:X0]]``. Percentages and metres cannot
    be mixed.

    Examples
    --------
    >>> parse_scenarios("0.005,0.05")["steps"]
    (0.005, 0.05)
    >>> parse_scenarios("10%,50%")["step_fractions"]
    (0.1, 0.5)
    """
    from ..optimise.config import SineScenario as Sine

    steps, fractions, sine = [], [], None
    for item in (s.strip() for s in text.split(",") if s.strip()):
        if item.lower().startswith("sine:"):
            parts = item.split(":")[1:]
            if len(parts) not in (2, 3, 4) or sine is not None:
                raise ParameterError(f"--scenarios: {item!r} must be sine:AMPLITUDE:FREQ_HZ"
                                     "[:DURATION[:X0]] (one sine at most)")
            vals = [_float("--scenarios", v) for v in parts]
            sine = Sine(*vals)
        elif item.lower() == "paper":
            steps += PAPER_STEPS
        elif item.endswith("%"):
            fractions.append(_float("--scenarios", item[:-1].removeprefix("step:")) / 100.0)
        else:
            steps.append(_float("--scenarios", item.removeprefix("step:")))
    if steps and fractions:
        raise ParameterError(f"--scenarios: {text!r} mixes steps in % of the stroke and in m; "
                             "use one kind")
    if not steps and not fractions and sine is None:
        raise ParameterError(f"--scenarios: no scenario in {text!r}")
    if fractions:
        return {"steps": None, "step_fractions": tuple(fractions), "sine": sine}
    return {"steps": tuple(steps), "sine": sine}


def parse_pairs(flag: str, text: str) -> dict[str, float]:
    """``"a=1,b=2"`` -> ``{"a": 1.0, "b": 2.0}`` (ParameterError naming ``flag``)."""
    out = {}
    for item in (s.strip() for s in text.split(",") if s.strip()):
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"{flag}: {item!r} must be NAME=VALUE")
        out[key.strip()] = _float(flag, val)
    return out


def parse_bound(text: str) -> tuple[str, tuple[float, float]]:
    """``"omega0=20:100"`` -> ``("omega0", (20.0, 100.0))``."""
    name, sep, rng = text.partition("=")
    lo, sep2, hi = rng.partition(":")
    if not sep or not sep2 or not name.strip():
        raise ParameterError(f"--bound: {text!r} must be NAME=LOW:HIGH")
    return name.strip(), (_float("--bound", lo), _float("--bound", hi))


def build_config(args, model):
    """The configuration: file/model section/defaults, then the command-line overrides."""
    from ..optimise.config import config_for

    cfg = config_for(model, args.config)
    ch: dict = {}
    if args.controller:
        ch["controller"] = args.controller
    if args.scenarios:
        ch.update(parse_scenarios(args.scenarios))
    for flag, key in (("law", "law"), ("horizon", "horizon"), ("load", "load"),
                      ("starts", "starts"),
                      ("max_iter", "max_iter"), ("seed", "seed"), ("baseline", "baseline"),
                      ("placement", "eso_placement")):
        if getattr(args, flag) is not None:
            ch[key] = getattr(args, flag)
    if args.weights:
        w = parse_pairs("--weights", args.weights)
        known = {"itae", "overshoot", "effort", "tracking"}
        bad = sorted(set(w) - known)
        if bad:
            raise ParameterError(f"--weights: unknown weight {bad[0]!r}; known: "
                                 f"{', '.join(sorted(known))}")
        ch["weights"] = w  # merged into the configured weights by replace()
    if args.bound:
        ch["bounds"] = dict(parse_bound(b) for b in args.bound)
    if args.fix:
        ch["fix"] = tuple(cfg.fix) + tuple(args.fix)
    robust = {}
    if args.robust:
        robust["enabled"] = True
    if args.robust_mode:
        robust["mode"] = args.robust_mode
    if args.robust_set:
        robust["set"] = args.robust_set
    if robust:
        ch["robust"] = robust
    return cfg.replace(**ch) if ch else cfg


class _Display:
    """Progress on stderr: transient lines overwrite each other on a terminal."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.open = False

    def __call__(self, msg: str, final: bool = True) -> None:
        if self.quiet:
            return
        if not final:
            if self.tty:
                sys.stderr.write("\r" + msg[:100].ljust(100))
                sys.stderr.flush()
                self.open = True
            return
        if self.open:
            sys.stderr.write("\r" + " " * 100 + "\r")
            self.open = False
        print(msg, file=sys.stderr, flush=True)


def _fmt(v, digits: int = 4) -> str:
    if isinstance(v, str):  # "inf" / "nan" as results.jsonable writes them
        return v
    if v is None:
        return "-"
    return f"{v:.{digits}g}"


def run(args) -> int:
    from ..model.params import load_model
    from ..optimise import optimise
    from ..sim.backend import resolve
    from ..tuning.resolve import design_for

    write = check_output_file(args.write, "--write",
                              (model_path(args.model), args.design, args.config))
    if args.no_compile and args.backend == "c":
        raise ParameterError("--no-compile and --backend c contradict each other")
    if args.no_compile:
        args.backend = "casadi"
    apply_backend(args)
    model = load_model(args.model)
    cfg = build_config(args, model)
    design = design_for(model, args.design)
    nyquist = 0.5 / design.sample_time
    if cfg.sine is not None and cfg.sine.frequency_hz >= nyquist:
        raise ParameterError(f"sine scenario: {cfg.sine.frequency_hz:g} Hz is at or above the "
                             f"Nyquist frequency {nyquist:g} Hz of the outer loop (Ts = "
                             f"{design.sample_time:g} s); the sampled reference would alias")
    res = optimise(model, cfg, design, compile=resolve(args.backend) == "c",
                   progress=_Display(args.quiet))
    if write and res.passed:  # a failed result is never written as the design
        res.design_after.write(write)
    d = res.to_dict()
    if args.json:
        print(json.dumps(d, indent=2, allow_nan=False))
        if not res.passed:
            _failed(res, args)
        return 0 if res.passed else 1
    print(f"model {model.name}, controller {cfg.controller}: cost (smoothed NLP / true loop)")
    print(f"  before {_fmt(d['cost_before']['nlp'], 6)} / {_fmt(d['cost_before']['true'], 6)}")
    print(f"  after  {_fmt(d['cost_after']['nlp'], 6)} / {_fmt(d['cost_after']['true'], 6)}")
    print("gains (before -> after):")
    for n in res.names:
        print(f"  {n:8s} {res.gains_before[n]:12.6g} -> {res.gains_after[n]:.6g}")
    print("scenario                     overshoot [mm]         settling [s] (last entry, 1 %)")
    for s in d["scenarios"]:
        b, a = s["before"], s["after"]
        ob, oa = (_fmt(x.get("overshoot_m", float("nan")) * 1e3) if "overshoot_m" in x else "-"
                  for x in (b, a))
        label = f"{s['label']} ({s['variation']})"
        print(f"  {label:26s} {ob:>8s} -> {oa:<8s}  {_fmt(b.get('settling_time_s')):>8s} -> "
              f"{_fmt(a.get('settling_time_s'))}")
    viol = d["limits_violated_after"]
    print("limits (true loop): " + ("respected" if not viol else "VIOLATED: " + "; ".join(viol)))
    print("design checks: " + ("passed" if d["checks"]["passed"] else
                               "FAILED: " + "; ".join(d["checks"]["failed"])))
    sm = d["smoothing"]
    print(f"smoothed vs true at the optimum: NLP {_fmt(sm['nlp_objective_smoothed'], 6)}, exact "
          f"cost on the NLP rollout {_fmt(sm['nlp_rollout_exact_cost'], 6)}, true loop "
          f"{_fmt(sm['true_loop_exact_cost'], 6)}; max position difference "
          f"{sm['max_position_difference_m'] * 1e3:.3g} mm")
    if d["tradeoff"]:
        print("robust trade-off (true cost: nominal / mean / worst over the plant set):")
        for k, v in d["tradeoff"].items():
            print(f"  {k:16s} {v['nominal']:.6g} / {v['mean']:.6g} / {v['worst']:.6g}"
                  f"{'' if v['limits_ok'] else '  (limits violated)'}")
    if d["baseline"]:
        b = d["baseline"]
        print(f"baseline {b['method']}: cost {b['objective_nlp']:.6g} (true "
              f"{_fmt(b['objective_true'])}) in {b['wall_s']:.1f} s, {b['evaluations']} "
              f"evaluations; IPOPT multistart {d['timing']['solve_s']:.1f} s")
    t = d["timing"]
    print(f"time: build {t['build_s']:.1f} s, solve {t['solve_s']:.1f} s, total "
          f"{t['total_s']:.1f} s ({'compiled' if t['compiled'] else 'VM'})")
    for note in d["notes"]:
        print(f"note: {note}")
    rb, ra = d["recheck_before"], d["recheck_after"]
    if rb and ra:
        print(f"re-check over {ra['duration_s']:.4g} s (x{ra['factor']:g} the horizon, true "
              f"loop): cost default {_fmt(rb['objective'])}, optimised {_fmt(ra['objective'])}")
    if not res.passed:
        _failed(res, args)
        return 1
    print("result: passed (limits, settling, stroke and cost re-checked)")
    if args.write:
        print(f"wrote {args.write}")
    return 0


def _failed(res, args) -> None:
    """Say on stderr, in one line, why the result failed (and that nothing was written)."""
    more = len(res.failures) - 1
    written = f"; {args.write} was not written" if args.write else ""
    print(f"eha-design optimise: FAILED: {res.failures[0]}"
          + (f" (+{more} more reason(s) in --json 'failures')" if more > 0 else "") + written,
          file=sys.stderr)

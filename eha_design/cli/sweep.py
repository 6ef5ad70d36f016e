"""`eha-design sweep`: Monte Carlo and design-grid sweeps on Dask (forms: eha_design.sweep.spec).

Examples::

    eha-design sweep wang2021 --runs 1000 --param load.mass=pct:20 \\
        --param cylinder.bulk_modulus=lognormal:7e8:0.2 --spec overshoot_pct<=1 \\
        --spec settling_time_s<=0.8 --out sweep_out
    eha-design sweep wang2021 --grid dvsmc.xi_max=0.5,0.75,1 --grid dvsmc.delta=log:1e3:1e5:5 \\
        --scenario step:0.5 --heatmap settling_time_s --out grid_out
    eha-design sweep wang2021 --config sweep.toml --scheduler tcp://10.0.0.5:8786

Writes ``runs.csv`` (or ``runs.parquet``), ``summary.json``, histograms of the spec metrics and,
with a grid, heat maps; prints the yield with its Clopper-Pearson 95 % interval (``--interval
wilson`` for Wilson's) and the parameters that drive failures (Spearman rank correlation).

``--out`` is checked before the sweep starts: created if missing; an existing folder may hold
only what a previous ``sweep`` wrote (``runs.csv``/``.parquet``, ``summary.json``, ``hist_*.png``,
``heatmap_*.png``), else it is refused without ``--force``. Without a C compiler the runs roll
on CasADi's VM (``--backend casadi``, automatic with one warning line; same numbers, slower).
"""

from __future__ import annotations

import argparse
import json
import re

from ._common import add_backend, apply_backend, check_output_dir, int_at_least, seed

#: Files ``sweep --out`` writes into its folder.
_OURS = re.compile(r"runs\.(csv|parquet)|summary\.json|(hist|heatmap)_[A-Za-z0-9_.+-]*\.png")

__all__ = [
    "add_parser",
    "build_spec",
    "run",
]


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="Monte Carlo / design-grid sweep on Dask",
                       description="Monte Carlo over parameter distributions and/or a design "
                       "grid, on every scenario, judged against specs; runs on a Dask "
                       "LocalCluster (default) or an existing scheduler. SI units.")
    p.add_argument("model", nargs="?", default="wang2021", help="model file or shipped name")
    p.add_argument("--config", default=None, metavar="F",
                   help="TOML file with a [sweep] section (command-line options add to it)")
    p.add_argument("--design", default=None, help="design TOML file (its [design] section)")
    p.add_argument("--controller", choices=("pid", "smc", "dvsmc"), default=None)
    p.add_argument("--runs", type=int_at_least(1), default=None,
                   help="Monte Carlo samples (default 100 with --param, else 1)")
    p.add_argument("--seed", type=seed, default=None,
                   help="seed of the samples, an integer >= 0 (default 0)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=DIST",
                   help="e.g. load.mass=uniform:200:300, cylinder.leakage=pct:20, "
                   "cylinder.bulk_modulus=lognormal:7e8:0.2, load.force=normal:5000:500")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=VALUES",
                   help="design grid axis, e.g. dvsmc.xi_max=0.5,0.7,0.9 or "
                   "dvsmc.delta=log:1e3:1e5:5")
    p.add_argument("--scenario", action="append", default=[], metavar="S",
                   help="step:F[:F0], sine:A:FREQ_HZ[:F0], load-step:DF[:F0[:T_FRAC]] "
                   "(fractions of the stroke; default step:0.1)")
    p.add_argument("--spec", action="append", default=[], metavar="METRIC<=V",
                   help="e.g. overshoot_pct<=1, settling_time_s<=0.5, "
                   "max_current_A@step:0.5<=20")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated time per run [s] (default from the design's time scale)")
    p.add_argument("--noise", type=float, default=None, help="position noise std [m]")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int_at_least(1), default=None,
                   help="worker processes of the LocalCluster (default: the CPUs available)")
    p.add_argument("--chunk", type=int_at_least(1), default=None, help="runs per Dask task")
    p.add_argument("--interval", choices=("clopper-pearson", "wilson"),
                   default="clopper-pearson", help="confidence interval of the yield")
    p.add_argument("--confidence", type=_fraction, default=0.95,
                   help="confidence level of the yield's interval, in (0, 1) (default 0.95)")
    p.add_argument("--heatmap", action="append", default=[], metavar="VALUE",
                   help="heat map of 'yield' (default with a grid) or a metric's median")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write table, summary, figures (created if missing)")
    p.add_argument("--force", action="store_true",
                   help="write into a folder holding files sweep did not write")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_backend(p)
    p.set_defaults(run=run)


def _fraction(text: str) -> float:
    """argparse type: a number strictly between 0 and 1."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1); received {text!r}")
    return v


def _check_heatmaps(args) -> None:
    """``--heatmap`` values known, and drawable: they need a grid and an ``--out`` folder."""
    from ..errors import ParameterError
    from ..sweep import METRICS

    for value in args.heatmap:
        if value != "yield" and value not in METRICS:
            raise ParameterError(f"--heatmap {value!r}: must be 'yield' or a metric "
                                 f"({', '.join(METRICS)})")
    if args.heatmap and args.out is None:
        raise ParameterError("--heatmap draws into the --out folder; give --out DIR")


def memory_estimate(spec, chunk: int | None, workers: int | None) -> tuple[int, str]:
    """Bytes a sweep needs at its peak [B] and how that is made up: on each local worker one
    chunk of runs (the states twice, the outputs, the per-run load and noise, float64, for
    the longest scenario), and here the table of every run's metrics (twice: the chunks and
    their concatenation). ``workers`` None: a remote scheduler (its workers' memory is theirs).
    """
    import math

    from ..sim.graph import N_STATE, OUT_NAMES
    from ..sweep.run import default_duration

    ts = spec.design.sample_time
    k = max(math.ceil((spec.duration or default_duration(spec.design, spec.controller, sc))
                      / ts) + 1 for sc in spec.scenarios)
    n = spec.total_runs
    per_chunk = min(n, chunk or 1000) * k * (2 * N_STATE + len(OUT_NAMES) + 2) * 8
    table = n * (len(spec.scenarios) * 20 + len(spec.parameters) + 4) * 8 * 2
    need = (workers or 0) * per_chunk + table
    what = (f"{n} runs of {k} samples: {workers} worker(s) x {per_chunk / 2**20:.3g} MiB per "
            f"chunk + {table / 2**20:.3g} MiB of results" if workers else
            f"{n} runs: {table / 2**20:.3g} MiB of results")
    return need, what


def _check_memory(args, spec) -> None:
    """Refuse a sweep that needs more than half the memory available, before it starts."""
    from ..errors import ParameterError
    from ..sim.engine import default_threads
    from .simulate import MEMORY_FRACTION, _available_memory

    workers = None if args.scheduler else (args.workers or default_threads())
    need, what = memory_estimate(spec, args.chunk, workers)
    avail = _available_memory()
    if avail is not None and need > MEMORY_FRACTION * avail:
        raise ParameterError(
            f"the sweep needs about {need / 2**30:.3g} GiB ({what}), more than "
            f"{MEMORY_FRACTION:.0%} of the {avail / 2**30:.3g} GiB available; shorten "
            "--duration, or lower --runs, --chunk or --workers")


def _check_outputs(args) -> None:
    """``--out`` and ``--format`` checked before the sweep (see eha_design.cli._common)."""
    from ..errors import ParameterError

    if args.out is None:
        return
    check_output_dir(args.out, "--out", force=args.force,
                     ours=lambda q: q.is_file() and bool(_OURS.fullmatch(q.name)))
    if args.format == "parquet":
        from importlib.util import find_spec

        if find_spec("pandas") is None or (find_spec("pyarrow") is None
                                           and find_spec("fastparquet") is None):
            raise ParameterError("--format parquet needs pandas and pyarrow (pip install "
                                 "pandas pyarrow); use --format csv")


def _pairs(items, what):
    from ..errors import ParameterError

    out = []
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"--{what} must be KEY=VALUE; received {item!r}")
        out.append((key.strip(), val.strip()))
    return out


def build_spec(args):
    """The :class:`~eha_design.sweep.SweepSpec` of the command line (and ``--config``)."""
    from ..model.params import load_model
    from ..sweep import (
        SweepSpec,
        load_sweep,
        parse_distribution,
        parse_grid_axis,
        parse_scenario,
        parse_spec,
    )
    from ..tuning.resolve import design_for

    model = load_model(args.model)
    design = design_for(model, args.design)
    kw = load_sweep(args.config) if args.config else {}
    kw["parameters"] = tuple(kw.get("parameters", ())) + tuple(
        parse_distribution(k, v) for k, v in _pairs(args.param, "param"))
    kw["grid"] = tuple(kw.get("grid", ())) + tuple(
        parse_grid_axis(k, v) for k, v in _pairs(args.grid, "grid"))
    kw["scenarios"] = tuple(kw.get("scenarios", ())) + tuple(
        parse_scenario(s) for s in args.scenario)
    kw["specs"] = tuple(kw.get("specs", ())) + tuple(parse_spec(s) for s in args.spec)
    for name, attr in (("controller", "controller"), ("runs", "runs"), ("seed", "seed"),
                       ("duration", "duration"), ("noise_std", "noise")):
        if getattr(args, attr) is not None:
            kw[name] = getattr(args, attr)
    if kw["parameters"] and "runs" not in kw:
        kw["runs"] = 100
    return SweepSpec(model, design, **kw)


def run(args) -> int:
    from pathlib import Path

    from ..sim.results import jsonable
    from ..sweep import run_sweep

    _check_outputs(args)
    _check_heatmaps(args)
    apply_backend(args)
    spec = build_spec(args)
    if args.heatmap and not spec.grid:
        from ..errors import ParameterError

        raise ParameterError("--heatmap needs a design grid (--grid KEY=VALUES)")
    _check_memory(args, spec)
    res = run_sweep(spec, scheduler=args.scheduler, n_workers=args.workers,
                    chunk_size=args.chunk, progress=not args.no_progress and not args.json,
                    backend=args.backend)
    summary = res.summary(confidence=args.confidence, method=args.interval)
    files = []
    if args.out:
        from ..sim import plots

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        table = out / f"runs.{args.format}"
        (res.to_parquet if args.format == "parquet" else res.to_csv)(table)
        files.append(table)
        for metric in dict.fromkeys(s.metric for s in spec.specs):
            for sc in spec.scenarios:
                if f"{sc.name}/{metric}" in res.columns:
                    f = out / f"hist_{metric}_{sc.kind}_{len(files)}.png"
                    plots.save(res.plot_histogram(metric, sc.name), f)
                    files.append(f)
        if spec.grid:
            for value in args.heatmap or ["yield"]:
                f = out / f"heatmap_{value}.png"
                plots.save(res.plot_heatmap(value), f)
                files.append(f)
        summary["files"] = [str(f) for f in files]
        (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2,
                                                     allow_nan=False))
    if args.json:
        print(json.dumps(jsonable(summary), indent=2, allow_nan=False))
        return 0
    y = res.yield_(confidence=args.confidence, method=args.interval)
    print(f"sweep of {spec.model.name}: {len(res)} runs ({spec.runs} plant samples x "
          f"{len(res.grid_points)} design points) x {len(spec.scenarios)} scenario(s), "
          f"{res.workers} worker(s), {res.wall_s:.2f} s")
    print(f"yield: {y}")
    for check, rate in summary["pass_rate_per_check"].items():
        print(f"  {check:40s} {100 * rate:6.1f} % pass")
    for d in summary.get("failure_drivers", [])[:5]:
        print(f"  failure driver {d['parameter']:28s} Spearman rho = {d['rho']:+.3f} "
              f"(p = {d['p_value']:.2g})")
    if spec.grid:
        ys = res.design_yields(confidence=args.confidence, method=args.interval)
        best = max(range(len(ys)), key=lambda k: ys[k].estimate)
        print(f"  best design point {res.grid_points[best]}: {ys[best]}")
    for f in files:
        print(f"wrote {f}")
    return 0

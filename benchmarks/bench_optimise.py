"""Gain optimisation over every model: IPOPT with AD gradients vs a derivative-free baseline.

Run::

    python benchmarks/bench_optimise.py [MODEL ...] [--baseline differential-evolution|nelder-mead]
                                        [--evaluations N] [--cold] [--robust]

For each model in ``models/`` (or the ones named; ``wang2021_as_printed`` is skipped with its
reason: no controller can reach a step on it) one call of :func:`eha_design.optimise.optimise`
with the default configuration: the default design's law, the cascade law
(:mod:`eha_design.optimise.cascade`: its gains and lambda by IPOPT, then the Kalman
disturbance rate on a grid; ``--law continuous`` for the paper laws), steps of 5, 15 and 50 %
of the stroke under the model's load, horizon and NLP substeps from the model's time scales,
ITAE + overshoot, compiled C; and the baseline on the *same* compiled, smoothed cost at the
start's disturbance rate (SciPy differential evolution by default, ``--evaluations`` cost
evaluations, population 10 n, the design's gains in the initial population, no gradient
polish). Every design is re-simulated on the true closed loop (nothing smoothed) and scored
with the same cost formula; the optimiser's result is also re-checked (3x the horizon, the
design checks with the closed-loop check) and counts as ``ok`` only if it passed and costs
less than the default design over 3x the horizon.

Per model it prints the wall times and costs; the summary line is::

    models=N opt_ok=N worst_opt_wall_s=X ad_vs_baseline_speed=X ad_vs_baseline_cost=X

``opt_ok``: results that passed every re-check and beat the default; ``worst_opt_wall_s``: the
slowest whole optimisation (problem set-up, compilation if not cached, IPOPT, the outer stage,
verification and re-checks; the baseline excluded); ``ad_vs_baseline_speed``: the smallest over
the models of the baseline's search time over IPOPT's (the cascade law: its first stage, at
the same disturbance rate as the baseline), both on the same compiled problem, neither
counting the shared set-up or the verification of its result; ``ad_vs_baseline_cost``: the
largest over the models of the AD result's true cost over the baseline's (<= 1: no worse;
the cascade law: the first stage's result). A line before it counts the results (and the
default designs) that pass every required design check (``check_pass``): where the default
fails the closed-loop Ms or delay margin, the optimiser is held to no worse, not to the limit.
``--cold`` uses an empty temporary cache, so the times include generating and compiling C.
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

T_START = time.perf_counter()
MODELS = Path(__file__).resolve().parent.parent / "models"
#: Models the benchmark does not optimise, with the reason it prints.
SKIP = {"wang2021_as_printed": "the paper's printed Ks = 8e8 N/m holds the piston within ~9 um "
        "under the rated pressure: no controller can reach a step (eha-design info "
        "wang2021_as_printed)"}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", help="model names (default: every file in models/)")
    ap.add_argument("--baseline", default="differential-evolution",
                    choices=("differential-evolution", "nelder-mead"))
    ap.add_argument("--evaluations", type=int, default=3000)
    ap.add_argument("--cold", action="store_true", help="empty compile cache (includes compile)")
    ap.add_argument("--robust", action="store_true")
    ap.add_argument("--law", default=None, choices=("cascade", "continuous", "sampled"),
                    help="law to optimise (default: the default design's, cascade)")
    ap.add_argument("--compare-flags", action="store_true",
                    help="only: compile the default NLP at -O0/-O1/-O2 and time one start each")
    args = ap.parse_args(argv)
    if args.compare_flags:
        compare_flags((args.models or ["wang2021"])[0])
        return
    if args.cold:
        os.environ["EHA_DESIGN_CACHE"] = tempfile.mkdtemp(prefix="eha_bench_opt_")

    from eha_design.model.params import load_model
    from eha_design.optimise import OptimiseConfig, optimise

    names = args.models or sorted(p.stem for p in MODELS.glob("*.toml"))
    print(f"cache {'cold (temporary)' if args.cold else 'warm'}; cores available: "
          f"{len(os.sched_getaffinity(0))}; imports {time.perf_counter() - T_START:.2f} s")
    rows = []
    for name in names:
        if name in SKIP:
            print(f"\n{name}: skipped: {SKIP[name]}")
            continue
        model = load_model(name)
        cfg = OptimiseConfig(baseline=args.baseline, baseline_evaluations=args.evaluations,
                             law=args.law)
        if args.robust:
            cfg = cfg.replace(robust={"enabled": True})
        print(f"\n{name}: stroke {model.cylinder.stroke:g} m, load {model.load.force:g} N",
              flush=True)

        def progress(msg, final):
            if final:
                print(f"  {msg}", flush=True)

        t0 = time.perf_counter()
        res = optimise(model, cfg, progress=progress)
        total = time.perf_counter() - t0
        d = res.to_dict()
        b = res.baseline
        opt_wall = total - d["timing"]["baseline_s"]
        stage1 = d["stage1"]  # cascade law: the IPOPT stage the baseline is compared with
        ipopt_s = stage1["wall_s"] if stage1 else sum(s.wall_s for s in res.starts)
        ad_true = stage1["true"] if stage1 else d["cost_after"]["true"]
        sc = d["scenario"]
        print(f"  steps {[round(s * 1e3, 3) for s in sc['steps_m']]} mm, horizon "
              f"{sc['horizon_s']:g} s, NLP substeps {sc['nlp_substeps']}, "
              f"{len(res.starts)} IPOPT start(s)")
        print(f"  {'':30s}{'search [s]':>11s}{'NLP cost':>12s}{'true cost':>12s}")
        print(f"  {'default design':30s}{'':>11s}{_g(d['cost_before']['nlp'])}"
              f"{_g(d['cost_before']['true'])}")
        if stage1:
            print(f"  {'IPOPT + AD (stage 1)':30s}{ipopt_s:11.2f}{_g(stage1['nlp'])}"
                  f"{_g(stage1['true'])}")
            print(f"  {'+ disturbance-rate stage':30s}{d['timing']['rate_s']:11.2f}"
                  f"{_g(d['cost_after']['nlp'])}{_g(d['cost_after']['true'])}  "
                  f"{'passed' if res.passed else 'FAILED'} (rate "
                  f"{d['gains_before']['disturbance_rate']:.4g} -> "
                  f"{d['gains_after']['disturbance_rate']:.4g} 1/s)")
        else:
            print(f"  {'IPOPT + AD':30s}{ipopt_s:11.2f}{_g(d['cost_after']['nlp'])}"
                  f"{_g(d['cost_after']['true'])}  {'passed' if res.passed else 'FAILED'}")
        print(f"  {b.method + f' ({b.evaluations} ev.)':30s}{b.wall_s:11.2f}{_g(b.objective)}"
              f"{_g(b.true.objective)}")
        t = d["timing"]
        print(f"  optimiser wall {opt_wall:.2f} s: build {t['build_s']:.2f} s, IPOPT "
              f"{t['solve_s']:.2f} s, verification and re-checks {t['verify_s']:.2f} s")
        for f in res.failures:
            print(f"  failure: {f}")
        for n in d["notes"]:
            print(f"  note: {n}")
        loop = d["loop"] or {}
        if loop:
            print(f"  linear loop |S_i| peak with 0 / 0.5 / 1 sample of extra delay: before "
                  f"{[round(v, 3) for v in loop['sensitivity_peak_before']]}, after "
                  f"{[round(v, 3) for v in loop['sensitivity_peak_after']]}")
        failed_before = loop.get("checks_failed_before", [])
        print(f"  design checks: default {'pass' if not failed_before else failed_before}, "
              f"optimised {'pass' if d['checks']['passed'] else d['checks']['failed']}")
        rc_b, rc_a = d["recheck_before"], d["recheck_after"]
        print(f"  re-check over {rc_a['duration_s']:.4g} s: default {_g(rc_b['objective'])}, "
              f"optimised {_g(rc_a['objective'])}")
        rows.append({"name": name, "ok": res.passed, "wall": opt_wall,
                     "speed": b.wall_s / ipopt_s if ipopt_s > 0 else float("inf"),
                     "cost": ad_true / b.true.objective,
                     "check": bool(d["checks"]["passed"]),
                     "check_default": not failed_before if loop else None,
                     "gain": rc_a["objective"] / rc_b["objective"]})
    print()
    for r in rows:
        print(f"{r['name']:24s} ok={r['ok']} opt_wall_s={r['wall']:.2f} "
              f"speed={r['speed']:.3g} cost_ratio={r['cost']:.4g} "
              f"recheck_cost_vs_default={r['gain']:.4g} check={r['check']}")
    print(f"check_pass optimised={sum(r['check'] for r in rows)} default="
          f"{sum(bool(r['check_default']) for r in rows)} of {len(rows)}")
    print(f"models={len(rows)} opt_ok={sum(r['ok'] for r in rows)} "
          f"worst_opt_wall_s={max(r['wall'] for r in rows):.2f} "
          f"ad_vs_baseline_speed={min(r['speed'] for r in rows):.3g} "
          f"ad_vs_baseline_cost={max(r['cost'] for r in rows):.4g}")
    sys.stdout.flush()


def compare_flags(model_name: str) -> None:
    """Compile time of the default NLP library and one IPOPT start (from the design's gains)
    at -O0, -O1 and -O2, and the same start on CasADi's VM."""
    import subprocess

    import casadi as ca

    from eha_design.model.params import load_model
    from eha_design.optimise import OptimiseConfig, Problem
    from eha_design.optimise.compile import ipopt_options
    from eha_design.sim.engine import _compiler
    from eha_design.tuning.resolve import design_for

    model = load_model(model_name)
    pr = Problem(model, OptimiseConfig(), design_for(model))
    opts = ipopt_options(60, 1e-6)
    vm = ca.nlpsol("eha_opt", "ipopt", pr.nlp, opts)
    u0 = pr.start()
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            vm.generate_dependencies("nlp.c")
            print(f"NLP C source: {os.path.getsize('nlp.c') / 1e6:.2f} MB")
            for flag in ("-O0", "-O1", "-O2"):
                t = time.perf_counter()
                subprocess.run([_compiler(), flag, "-fPIC", "-shared", "nlp.c", "-o",
                                f"nlp{flag}.so", "-lm"], check=True)
                tc = time.perf_counter() - t
                sv = ca.nlpsol("s", "ipopt", os.path.join(tmp, f"nlp{flag}.so"), opts)
                t = time.perf_counter()
                sol = sv(x0=u0, p=pr.P, lbx=0, ubx=1, lbg=pr.lbg, ubg=pr.ubg)
                print(f"{flag}: compile {tc:.2f} s, one start {time.perf_counter() - t:.2f} s "
                      f"({sv.stats()['iter_count']} iterations, cost {float(sol['f']):.6g})")
        finally:
            os.chdir(cwd)
    t = time.perf_counter()
    vm(x0=u0, p=pr.P, lbx=0, ubx=1, lbg=pr.lbg, ubg=pr.ubg)
    print(f"VM: one start {time.perf_counter() - t:.2f} s ({vm.stats()['iter_count']} "
          "iterations)")


def _g(v) -> str:
    return f"{v:12.6g}" if isinstance(v, float) else f"{v!s:>12s}"


if __name__ == "__main__":
    main()

"""Gain optimisation: IPOPT with AD gradients vs a derivative-free baseline, in one run.

Run::

    python benchmarks/bench_optimise.py [MODEL] [--baseline differential-evolution|nelder-mead]
                                        [--evaluations N] [--cold] [--robust]

One call of :func:`eha_design.optimise.optimise` with the default configuration (5, 15 and
50 mm steps under the model's load, 0.6 s each at 200 Hz, ITAE + overshoot, 4 IPOPT starts of
at most 60 iterations, limited-memory Hessian, compiled C) and the baseline on the *same*
compiled, smoothed cost (SciPy differential evolution by default, ``--evaluations`` cost
evaluations, population 10 n, the design's gains in the initial population, no gradient
polish). Every design is re-simulated on the true closed loop (10 RK4 substeps, nothing
smoothed) and scored with the same cost formula. ``--cold`` uses an empty temporary cache, so
the time includes generating and compiling the C code (the first run on a machine); without it
the compiled libraries of an earlier run are reused. ``--robust`` optimises the worst case
over the robust set instead (nominal first, then 9 plants) and prints the trade-off.

Prints the per-start results, a table (wall time, NLP cost, true cost, limits) and ends with
one line ``opt_wall_s=N opt_cost=N baseline_wall_s=N baseline_cost=N default_cost=N``: the
optimiser's wall time for the whole default optimisation (problem set-up, compilation if cold,
multistart, true-loop verification; the baseline excluded), the baseline's wall time (its
search only: it reuses the problem the optimiser built), and the true-loop costs.
"""

import argparse
import os
import sys
import tempfile
import time

T_START = time.perf_counter()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--baseline", default="differential-evolution",
                    choices=("differential-evolution", "nelder-mead"))
    ap.add_argument("--evaluations", type=int, default=3000)
    ap.add_argument("--cold", action="store_true", help="empty compile cache (includes compile)")
    ap.add_argument("--robust", action="store_true")
    ap.add_argument("--compare-flags", action="store_true",
                    help="only: compile the default NLP at -O0/-O1/-O2 and time one start each")
    args = ap.parse_args(argv)
    if args.compare_flags:
        compare_flags(args.model)
        return
    if args.cold:
        os.environ["EHA_DESIGN_CACHE"] = tempfile.mkdtemp(prefix="eha_bench_opt_")

    from eha_design.optimise import OptimiseConfig, optimise
    from eha_design.params import load_model

    t_import = time.perf_counter() - T_START
    model = load_model(args.model)
    cfg = OptimiseConfig(baseline=args.baseline, baseline_evaluations=args.evaluations)
    if args.robust:
        cfg = cfg.replace(robust={"enabled": True})

    def progress(msg, final):
        if final:
            print(f"  {msg}", flush=True)

    print(f"model {model.name}; cache {'cold (temporary)' if args.cold else 'warm'}; "
          f"cores available: {len(os.sched_getaffinity(0))}")
    t0 = time.perf_counter()
    res = optimise(model, cfg, progress=progress)
    total = time.perf_counter() - t0
    b = res.baseline
    d = res.to_dict()
    # The optimiser's wall time: everything but the baseline segment (its search and the
    # re-simulation of its design), measured inside optimise().
    opt_wall = total - d["timing"]["baseline_s"]
    print()
    print(f"{'':28s}{'wall [s]':>10s}{'NLP cost':>12s}{'true cost':>12s}  limits (true loop)")
    print(f"{'default design':28s}{'':>10s}{d['cost_before']['nlp']:12.6g}"
          f"{d['cost_before']['true']:12.6g}  "
          f"{'ok' if not d['limits_violated_before'] else 'violated'}")
    print(f"{'IPOPT + AD, multistart':28s}{opt_wall:10.2f}{d['cost_after']['nlp']:12.6g}"
          f"{d['cost_after']['true']:12.6g}  "
          f"{'ok' if not d['limits_violated_after'] else 'violated'}")
    print(f"{b.method + f' ({b.evaluations} ev.)':28s}{b.wall_s:10.2f}{b.objective:12.6g}"
          f"{b.true.objective:12.6g}  {'ok' if b.true.ok else 'violated'}")
    t = d["timing"]
    print(f"optimiser breakdown: build {t['build_s']:.2f} s (compile "
          f"{'included' if args.cold else 'cached'}), IPOPT starts {t['solve_s']:.2f} s, "
          f"verification {t['verify_s']:.2f} s; imports before the call {t_import:.2f} s")
    best = min((s for s in res.starts if s.feasible), key=lambda s: s.objective)
    to_best = sum(s.wall_s for s in res.starts[: best.index + 1])
    print(f"IPOPT reached its best cost at start {best.index + 1} ({best.origin}), "
          f"{to_best:.2f} s of IPOPT time after the build")
    sm = d["smoothing"]
    print(f"smoothed vs true at the optimum: NLP {sm['nlp_objective_smoothed']:.6g} "
          f"(|e|, max smoothed; {sm['nlp_substeps']} substeps), exact cost on the NLP rollout "
          f"{sm['nlp_rollout_exact_cost']:.6g}, true loop ({sm['true_substeps']} substeps) "
          f"{sm['true_loop_exact_cost']:.6g}; max |x_NLP - x_true| = "
          f"{sm['max_position_difference_m'] * 1e6:.3g} um")
    for s in d["scenarios"]:
        print(f"  {s['label']:12s} {s['variation']:18s} overshoot "
              f"{_mm(s['before'])} -> {_mm(s['after'])} mm, settling "
              f"{_s(s['before'])} -> {_s(s['after'])} s")
    if d["tradeoff"]:
        for k, v in d["tradeoff"].items():
            print(f"  trade-off {k:16s} nominal {v['nominal']:.6g}  mean {v['mean']:.6g}  "
                  f"worst {v['worst']:.6g}  limits {'ok' if v['limits_ok'] else 'violated'}")
    print(f"opt_wall_s={opt_wall:.2f} opt_cost={d['cost_after']['true']:.6g} "
          f"baseline_wall_s={b.wall_s:.2f} baseline_cost={b.true.objective:.6g} "
          f"default_cost={d['cost_before']['true']:.6g}")
    sys.stdout.flush()


def compare_flags(model_name: str) -> None:
    """Compile time of the default NLP library and one IPOPT start (from the design's gains)
    at -O0, -O1 and -O2, and the same start on CasADi's VM."""
    import subprocess

    import casadi as ca

    from eha_design.design import design_for
    from eha_design.optimise import OptimiseConfig, Problem
    from eha_design.optimise.compile import ipopt_options
    from eha_design.params import load_model
    from eha_design.sim.engine import _compiler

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


def _mm(m) -> str:
    v = m.get("overshoot_m")
    return "-" if v is None else f"{v * 1e3:.3g}"


def _s(m) -> str:
    v = m.get("settling_time_s")
    return "-" if v is None else (v if isinstance(v, str) else f"{v:.3g}")


if __name__ == "__main__":
    main()

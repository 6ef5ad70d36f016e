"""Benchmark of a Monte Carlo sweep on Dask: 10,000 one-second closed-loop runs end to end.

The sweep (:func:`eha_design.sweep.run_sweep`): the default design of ``wang2021``, DV-SMC
(the default design's law: the cascade law with its Kalman filter), a 50 %-of-stroke step
(50 mm), 1 s per run, the plant scattered (load mass ±20 %, load force 3-7 kN, leakage ±20 %,
bulk modulus ±20 %, all uniform), specs overshoot <= 1 % and settling (last entry ±1 %) <= 1 s.
End to end means what :func:`run_sweep` times: the templates and
gains in this process, then per task the sampling, the per-plant inputs, the compiled batch
and the metrics, and the table assembled here. The cluster's start-up (worker processes,
imports, the first load of the compiled library) is timed apart.

The same sweep runs on the ``LocalCluster`` that :func:`run_sweep` starts by default
(:func:`eha_design.sweep.local_cluster`, dask's background work made rare by
:data:`eha_design.sweep.CLUSTER_CONFIG`; ``--plain-cluster``: a ``LocalCluster`` with dask's
defaults instead) of 1 and of 2 single-threaded worker processes, alternately ``--repeat``
times (the machine may be shared: ratios come from the same run, paired, and the spread is
printed, with the process CPU time and the cores the machine gave each configuration, CPU /
wall, and the CPU the idle cluster takes); the two tables must be bit-identical. The last
line::

    runs=N wall_s=X runs_per_s=X workers=N speedup_2_workers=X

(``wall_s`` and ``runs_per_s`` of the 2-worker sweep, medians; ``speedup_2_workers`` the
median of the paired ratios 1-worker / 2-worker time.)

Run::

    python benchmarks/bench_sweep.py              # 10,000 runs, 3 repeats
    python benchmarks/bench_sweep.py --runs 2000 --repeat 2
    python benchmarks/bench_sweep.py --blocks     # CPU per run of one task against its block size
    python benchmarks/bench_sweep.py --plain-cluster  # LocalCluster with dask's default config
    python benchmarks/bench_sweep.py --idle       # CPU of an idle cluster per CLUSTER_CONFIG entry
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def sweep_spec(runs: int):
    from eha_design.model.params import load_model
    from eha_design.sweep import SweepSpec, parse_distribution, parse_scenario, parse_spec

    model = load_model("wang2021")
    return SweepSpec(
        model, None, runs=runs, seed=0, duration=1.0,
        parameters=tuple(parse_distribution(k, v) for k, v in (
            ("load.mass", "pct:20"), ("load.force", "uniform:3000:7000"),
            ("cylinder.leakage", "pct:20"), ("cylinder.bulk_modulus", "pct:20"))),
        scenarios=(parse_scenario("step:0.5"),),
        specs=(parse_spec("overshoot_pct<=1"), parse_spec("settling_time_s<=1")))


def parallel_capacity(n: int = 3 * 10**7) -> float:
    """Cores the machine gives two CPU-bound processes now: the wall time of one pure-Python
    loop alone against two copies at once (``2 t_one / t_two``; 2.0 on two idle cores). The
    same-run ceiling of any 2-worker speed-up, measured, not assumed."""
    import subprocess
    import sys

    cmd = [sys.executable, "-c", f"sum(range({n}))"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    one = time.perf_counter() - t0
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd) for _ in range(2)]
    for p in procs:
        p.wait()
    two = time.perf_counter() - t0
    return 2 * one / two


def idle_cores(client, seconds: float = 2.0) -> float:
    """CPU of the idle cluster per wall second: this process (client, scheduler, nannies)
    and every worker, over ``seconds``: the background work a sweep competes with."""
    def cpu():
        return sum(client.run(time.process_time).values()) + time.process_time()

    c0, t0 = cpu(), time.perf_counter()
    time.sleep(seconds)
    return (cpu() - c0) / (time.perf_counter() - t0)


def idle(repeat: int, seconds: float = 4.0) -> None:
    """CPU of an idle ``LocalCluster`` of 2 workers (:func:`idle_cores`, median of ``repeat``
    clusters) with dask's defaults, with each entry of ``sweep.CLUSTER_CONFIG`` alone and
    with all of them (what :func:`eha_design.sweep.local_cluster` starts)."""
    import dask
    from distributed import Client, LocalCluster

    from eha_design.sweep import CLUSTER_CONFIG

    print(f"load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    cases = {"dask defaults": {}, **{f"only {k}={v}": {k: v} for k, v in CLUSTER_CONFIG.items()},
             "CLUSTER_CONFIG (local_cluster)": CLUSTER_CONFIG}
    for label, cfg in cases.items():
        got = []
        for _ in range(max(1, repeat)):
            with dask.config.set(cfg):
                cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=":0")
            with cluster, Client(cluster) as client:
                time.sleep(1.0)  # past the start-up
                got.append(idle_cores(client, seconds))
        print(f"idle 2-worker cluster, {label}: {statistics.median(got):.3f} cores "
              f"({', '.join(f'{g:.3f}' for g in got)})")


def blocks(repeat: int) -> None:
    """CPU time per run of one task of 1000 runs (``run_chunk`` in this process) against the
    number of runs per compiled call; the minimum over ``repeat`` tries of each."""
    from eha_design.sweep import run as sweep_run

    job = sweep_run._build_job(sweep_spec(1000))
    sweep_run.run_chunk(job, 0, 64)  # warm: library load
    print(f"load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    for block in (16, 32, 64, 128, 256, 1000):
        cpu = []
        for _ in range(max(1, repeat)):
            c0 = time.process_time()
            sweep_run.run_chunk(job, 0, 1000, block=block)
            cpu.append(time.process_time() - c0)
        print(f"block={block} cpu_us_per_run={min(cpu) / 1000 * 1e6:.0f}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--blocks", action="store_true",
                    help="only: CPU per run of one 1000-run task against its block size")
    ap.add_argument("--idle", action="store_true",
                    help="only: CPU of an idle 2-worker cluster, dask's defaults against each "
                         "entry of sweep.CLUSTER_CONFIG alone and all of them")
    ap.add_argument("--plain-cluster", action="store_true",
                    help="a LocalCluster with dask's default config, not sweep.local_cluster")
    args = ap.parse_args(argv)
    if args.blocks:
        return blocks(args.repeat)
    if args.idle:
        return idle(args.repeat)

    from distributed import Client, LocalCluster

    from eha_design.sweep import close_cluster, local_cluster, run_sweep

    spec = sweep_spec(args.runs)
    print(f"machine: {os.cpu_count()} CPUs (os.cpu_count), load average "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())} at start")
    capacity = [parallel_capacity()]
    print(f"parallel capacity at start: two CPU-bound processes get {capacity[0]:.2f} cores "
          f"(one pure-Python loop alone vs two at once; 2.00 on two idle cores)")
    t0 = time.perf_counter()
    inline = run_sweep(sweep_spec(min(args.runs, 1000)), inline=True)
    print(f"inline (this process, no Dask) {len(inline)} runs: {inline.wall_s:.2f} s "
          f"({len(inline) / inline.wall_s:.0f} runs/s; first call incl. build "
          f"{time.perf_counter() - t0:.2f} s)")
    clusters = {}
    for nw in (1, 2):
        t0 = time.perf_counter()
        cluster = (LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                                dashboard_address=":0") if args.plain_cluster
                   else local_cluster(nw))
        client = Client(cluster)
        run_sweep(sweep_spec(2 * nw * 8), client=client)  # warm: imports, library load
        clusters[nw] = (cluster, client)
        print(f"{'LocalCluster (dask defaults)' if args.plain_cluster else 'local_cluster'} "
              f"with {nw} worker(s) started and warmed in {time.perf_counter() - t0:.2f} s; "
              f"idle, it takes {idle_cores(client):.3f} of a core (all its processes)")
    times: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    tables = {}
    try:
        for rep in range(args.repeat):
            for nw in (1, 2):
                client = clusters[nw][1]
                # CPU seconds of the worker processes and of this one: what the sweep costs
                # whatever else runs on the machine
                c0 = sum(client.run(time.process_time).values()) + time.process_time()
                res = run_sweep(spec, client=client)
                cpu = sum(client.run(time.process_time).values()) + time.process_time() - c0
                times[nw].append(res.wall_s)
                cpus[nw].append(cpu)
                tables[nw] = res
                y = res.yield_()
                print(f"  repeat {rep + 1}, {nw} worker(s): {res.wall_s:.2f} s, "
                      f"{len(res) / res.wall_s:.0f} runs/s, CPU {cpu:.2f} s "
                      f"({cpu / len(res) * 1e6:.0f} us per run; cores used CPU / wall "
                      f"{cpu / res.wall_s:.2f} of {nw}), yield {y}")
    finally:
        for _cluster, client in clusters.values():
            close_cluster(client)
    capacity.append(parallel_capacity())
    print(f"parallel capacity at end: {capacity[1]:.2f} cores")
    same = all(np.array_equal(tables[1].columns[k], tables[2].columns[k], equal_nan=True)
               for k in tables[1].columns)
    print(f"1-worker and 2-worker tables bit-identical: {same}")
    ratios = [a / b for a, b in zip(times[1], times[2], strict=True)]
    w2 = statistics.median(times[2])
    print(f"1 worker: {', '.join(f'{t:.2f}' for t in times[1])} s; 2 workers: "
          f"{', '.join(f'{t:.2f}' for t in times[2])} s; paired speed-ups "
          f"{', '.join(f'{r:.2f}' for r in ratios)}; load average at end "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    used = {nw: statistics.median([c / t for c, t in zip(cpus[nw], times[nw], strict=True)])
            for nw in (1, 2)}
    print(f"cores the machine gave the sweep (CPU / wall, median): {used[1]:.2f} with 1 worker, "
          f"{used[2]:.2f} with 2, ratio {used[2] / used[1]:.2f} (at equal CPU per run the "
          f"wall-time speed-up is this ratio: it measures the machine's load as much as the "
          f"sweep)")
    c2 = statistics.median(cpus[2])
    print(f"CPU time of the 2-worker sweep {c2:.2f} s: on 2 otherwise idle cores its wall time "
          f"cannot be below {c2 / 2:.2f} s (CPU / 2, a bound, not a measurement)")
    print(f"runs={args.runs} wall_s={w2:.2f} runs_per_s={args.runs / w2:.0f} workers=2 "
          f"speedup_2_workers={statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()

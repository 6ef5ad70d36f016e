"""Benchmark of the closed-loop engine against the two baselines a user would otherwise write.

The same 1 s closed loop (DV-SMC + model ESO + continuous speed/current PI loops, 40 Hz
Butterworth feedback, 200 Hz outer sampling, 50 mm step against the 5 kN load) is run by

1. this engine (:func:`eha_design.simulate.simulate`, compiled C backend, RK4 substeps);
2. SciPy ``solve_ivp`` (LSODA, rtol 1e-8, atol 1e-10) restarted at every sample, with the
   plant, law and ESO lambdified from the same SymPy expressions and the drive loops in NumPy;
3. python-control ``input_output_response`` (same LSODA tolerances) of an ``nlsys`` holding
   the same right-hand side, stepped sample by sample;

and compared with the reference trajectory: the same sampled loop with the continuous part
integrated by LSODA at rtol 1e-10 (``backend="reference"``). SciPy runs twice: at its tight
tolerances and at matched accuracy (both tolerances loosened by decades until its deviation
from the reference is no smaller than the engine's over the same horizon). A batch of 1000
runs over varied plant parameters follows (1 and 2 threads, paired, with a check that the
GIL is released), then the command line's start-up (fresh processes, warm disk cache) and
the whole study (``eha-design reproduce``). The machine may be shared: every timing is
repeated (``--repeat``) and printed as median (min-max), ratios come from interleaved runs,
and the machine line states the CPU and its load. It prints the README's figures, and the
last line is the summary to track::

    sim_s_per_wall_s=N speedup_vs_scipy=N speedup_vs_scipy_matched=N speedup_vs_control=N
    max_dev_um=N

``sim_s_per_wall_s`` is measured on the full :func:`simulate` call (result object, checks
and all), with the compiled function already cached (its one-off build is printed too).

Run::

    /work/venv/bin/python benchmarks/bench_simulate.py           # full
    /work/venv/bin/python benchmarks/bench_simulate.py --quick   # 0.2 s baselines, 100 runs
    /work/venv/bin/python benchmarks/bench_simulate.py --cli     # only the command line
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import sympy as sp

from eha_design import laws, observer, plant
from eha_design.design import Design, DVSMCGains, ObserverGains, PIDGains, SMCGains
from eha_design.model.params import ModelArrays
from eha_design.params import load_model
from eha_design.sim import engine
from eha_design.sim import run as sim_run
from eha_design.simulate import prepare, prepare_variant, simulate, simulate_batch

STEP = 0.05  # m
DURATION = 1.0  # s


def bench_design() -> Design:
    """The design of the benchmark (the one of tests/test_simulate.py, independent of tuning)."""
    return Design(
        dvsmc=DVSMCGains(omega_n=10.0, xi_min=0.3, xi_max=0.7, delta=4e5, epsilon=300.0, phi=1.0),
        smc=SMCGains(omega_n=10.0, xi=0.707, epsilon=300.0, phi=1.0),
        observer=ObserverGains(omega0=100.0, variant="model"),
        position_loop=PIDGains(kp=2e4, ki=1e5),
        speed_loop=PIDGains(kp=0.3, ki=50.0),
        current_loop=PIDGains(kp=2.7, ki=4500.0),
    )


# --------------------------------------------------------------------------- user baselines


class UserLoop:
    """The closed loop as a user would code it: lambdified SymPy pieces + NumPy drive loops.

    Same semantics as the engine: u* from the law on the ESO estimates at t_k, clipped to
    ±Ubus/Ke and held; continuous states [plant(5), speed PI integral, current PI integral,
    filter y, y', ESO(4)] integrated over the sample with y_k and omega_k held.
    """

    def __init__(self, model, design):
        subs = plant.parameter_subs(model)
        self.f_plant = sp.lambdify((plant.X, plant.U, plant.F_L),
                                   list(plant.rhs().subs(subs).subs({plant.F_f: 0, plant.Q_un: 0})),
                                   "math")
        law_u, _ = laws.law_expressions("dvsmc", design.dvsmc.reaching, design.observer.variant)
        law_num = laws.law_numeric(law_u, model, design.dvsmc)
        self.f_law = sp.lambdify(laws.LAW_INPUTS, law_num, "math")
        cm = laws.model_coefficients(model)
        eso = observer.eso_rhs(design.observer.variant).subs(
            {**dict(zip(observer.LG, design.observer.scaled_gains(), strict=True)),
             **dict(zip(laws.MODEL_COEFFS, cm, strict=True))})
        self.f_eso = sp.lambdify((*observer.ZH, observer.y, observer.u_obs), list(eso), "math")
        m = model.motor
        self.ubus, self.imax = m.bus_voltage, m.current_limit
        self.wmax = m.bus_voltage / m.back_emf_constant
        sl, cl = design.speed_loop, design.current_loop
        self.kps, self.kis, self.kpc, self.kic = sl.kp, sl.ki, cl.kp, cl.ki
        self.wc = 2 * math.pi * design.feedback_filter_hz
        self.FL = model.load.force
        self.Ts = design.sample_time

    def rhs(self, _t, s, u_star, y_k, w_k):
        x = s[0:5]
        e_w = u_star - x[3]
        v_s = self.kps * e_w + s[5]
        i_ref = min(max(v_s, -self.imax), self.imax)
        e_i = i_ref - x[4]
        v_c = self.kpc * e_i + s[6]
        U = min(max(v_c, -self.ubus), self.ubus)
        dx = self.f_plant(x, U, self.FL)
        dqs = self.kis * e_w + self.kis / self.kps * (i_ref - v_s)
        dqc = self.kic * e_i + self.kic / self.kpc * (U - v_c)
        dyf = [s[8], self.wc**2 * (x[0] - s[7]) - math.sqrt(2) * self.wc * s[8]]
        dz = self.f_eso(*s[9:13], y_k, w_k)
        return [*dx, dqs, dqc, *dyf, *dz]

    def control(self, s, xd):
        u = self.f_law(xd, 0.0, 0.0, 0.0, *s[9:13])
        return min(max(u, -self.wmax), self.wmax), s[7], s[3]


def run_scipy(loop: UserLoop, s0, K, rtol=1e-8, atol=1e-10):
    from scipy.integrate import solve_ivp

    s = np.array(s0, dtype=float)
    xs = [s[0]]
    for _ in range(K):
        held = loop.control(s, STEP)
        sol = solve_ivp(loop.rhs, (0.0, loop.Ts), s, method="LSODA", rtol=rtol, atol=atol,
                        args=held)
        s = sol.y[:, -1]
        xs.append(s[0])
    return np.array(xs)


def run_control(loop: UserLoop, s0, K, rtol=1e-8, atol=1e-10):
    import control

    sys = control.nlsys(lambda t, s, u, params: loop.rhs(t, s, *u), None, states=13, inputs=3,
                        outputs=13, name="eha_user")
    s = np.array(s0, dtype=float)
    xs = [s[0]]
    T = [0.0, loop.Ts]
    for _ in range(K):
        held = np.array(loop.control(s, STEP))
        resp = control.input_output_response(sys, T, np.column_stack([held, held]), s,
                                             solve_ivp_method="LSODA",
                                             solve_ivp_kwargs={"rtol": rtol, "atol": atol})
        s = resp.states[:, -1]
        xs.append(s[0])
    return np.array(xs)


def study_laws(model, design, duration: float = 2.0) -> None:
    """SMC vs DV-SMC, continuous-time law evaluated at the samples vs sampled-data law, at
    the design's 200 Hz, on the paper's 5 / 15 / 50 mm steps against the 5 kN load."""
    import warnings

    from eha_design.errors import SimulationError
    from eha_design.simulate import EndStopWarning

    print(f"study at Ts = {design.sample_time:g} s ({duration:g} s runs): overshoot [mm] / "
          "settling last entry, first entry [s] (+-1 %) / steady-state error [um]")
    for law in ("continuous", "sampled"):
        for controller in ("smc", "dvsmc"):
            cells = []
            for step in (0.005, 0.015, 0.05):
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", EndStopWarning)
                        m = simulate(model, controller, step, duration, design, law=law).metrics()
                    cells.append(f"{m.overshoot_m * 1e3:6.3f} / {m.settling_time_s:5.3f}, "
                                 f"{m.settling_time_first_entry_s:5.3f} / "
                                 f"{m.steady_state_error_m * 1e6:7.2f}")
                except SimulationError as exc:
                    cells.append(f"diverged ({exc})"[:40])
            print(f"  {law:10s} {controller:5s} " + " | ".join(cells))


def best_of(fn, repeat):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def repeats(fn, repeat: int, inner: int) -> list[float]:
    """``repeat`` timings of ``fn``, each the best of ``inner`` calls [s]."""
    return [best_of(fn, inner) for _ in range(repeat)]


def spread(values, scale=1.0, fmt="{:.0f}") -> str:
    """``median (min-max)`` of ``values * scale``."""
    v = sorted(x * scale for x in values)
    return f"{fmt.format(statistics.median(v))} ({fmt.format(v[0])}-{fmt.format(v[-1])})"


def machine() -> str:
    """CPU model, CPUs this process may use, load average (the machine may be shared)."""
    model = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (f"{model}, {engine.default_threads()} CPU(s) available, load average {load} "
            f"(1/5/15 min)")


def gil_released(runner, args) -> float:
    """Iterations per second a pure-Python thread makes while the compiled batch runs in
    another: far above zero only if ctypes released the GIL during the call."""
    stop, count = [False], [0]

    def spin():
        while not stop[0]:
            count[0] += 1

    th = threading.Thread(target=spin)
    th.start()
    time.sleep(0.02)
    c0, t0 = count[0], time.perf_counter()
    runner.run(*args, threads=1)
    rate = (count[0] - c0) / (time.perf_counter() - t0)
    stop[0] = True
    th.join()
    return rate


def cli_time(args, repeat) -> tuple[list[float], list[float]]:
    """Wall and CPU (user + system) times [s] of ``eha-design ARGS`` in fresh processes (after
    one warm-up call)."""
    import resource

    exe = [sys.executable, "-m", "eha_design"]
    subprocess.run(exe + args, capture_output=True, check=True)
    wall, cpu = [], []
    for _ in range(repeat):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(exe + args, capture_output=True, check=True)
        wall.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return wall, cpu


def command_line(repeat: int) -> str:
    """Time ``eha-design info`` and a 1 s ``eha-design simulate`` in fresh processes (warm
    disk cache), print them and whether such a process imports SymPy; return the README
    figure."""
    info, info_cpu = cli_time(["info", "wang2021"], repeat)
    sim, sim_cpu = cli_time(["simulate", "wang2021", "--duration", "1"], repeat)
    probe = ("import sys; from eha_design.cli import main; main(['simulate', 'wang2021', "
             "'--duration', '1']); print('sympy' in sys.modules, file=sys.stderr)")
    sympy = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                           check=True).stderr.split()[-1]
    print(f"command line (fresh processes, warm disk cache): eha-design info "
          f"{spread(info, 1, '{:.2f}')} s wall, {spread(info_cpu, 1, '{:.2f}')} s CPU; "
          f"eha-design simulate (1 s) {spread(sim, 1, '{:.2f}')} s wall, "
          f"{spread(sim_cpu, 1, '{:.2f}')} s CPU; SymPy imported by simulate: {sympy}")
    return (f"`eha-design info` {statistics.median(info):.2f} s, `eha-design "
            f"simulate` (1 s run) {statistics.median(sim):.2f} s (warm cache; CPU "
            f"{statistics.median(info_cpu):.2f} s and {statistics.median(sim_cpu):.2f} s)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short baselines, 100-run batch")
    ap.add_argument("--study", action="store_true", help="only the SMC / DV-SMC law study")
    ap.add_argument("--cli", action="store_true",
                    help="only the command line's start-up (fresh processes, warm cache)")
    ap.add_argument("--repeat", type=int, default=5, help="repeats of every timing")
    args = ap.parse_args(argv)
    model, design = load_model("wang2021"), bench_design()
    if args.study:
        study_laws(model, design)
        return
    R = max(1, args.repeat)
    if args.cli:
        print(f"machine: {machine()}")
        print(f"README figure: {command_line(R)}")
        return
    Ts = design.sample_time
    K = int(round(DURATION / Ts))
    figures = {}
    print(f"machine: {machine()}")
    print(f"closed loop: DV-SMC + model ESO (omega0 = 100 rad/s) + PI drive, {STEP * 1e3:g} mm "
          f"step, {model.load.force:g} N, Ts = {Ts:g} s, {DURATION:g} s; every timing repeated "
          f"{R} times: median (min-max)")

    # ---------------------------------------------------------------- this engine
    t0 = time.perf_counter()
    res = simulate(model, "dvsmc", STEP, DURATION, design)
    print(f"engine: first call (build graph, generate C, compile or load cache) "
          f"{time.perf_counter() - t0:.2f} s; RK4 substeps {res.meta['n_sub']}")
    prep = prepare(model, "dvsmc", STEP, DURATION, design)
    runner = prep.runner()
    one = (prep.xc0, prep.ref, prep.F_L, prep.noise, prep.p, prep.gains, prep.cm, prep.aux)
    t_full, t_roll, ratio = [], [], []
    for _ in range(R):  # interleaved, so that both see the same machine load
        a = best_of(lambda: simulate(model, "dvsmc", STEP, DURATION, design), 20)
        b = best_of(lambda: runner.run(*one), 20)
        t_full.append(a)
        t_roll.append(b)
        ratio.append(a / b)
    def cold():  # the memos of simulate() and prepare() emptied: a plant seen for the first time
        sim_run._RUN_MEMO.clear()
        sim_run._PLANT_MEMO.clear()
        return simulate(model, "dvsmc", STEP, DURATION, design)

    t_cold = [best_of(cold, 20) for _ in range(R)]
    t_vm = repeats(lambda: simulate(model, "dvsmc", STEP, DURATION, design,
                                    backend="casadi"), max(2, R // 2), 2)
    tf = statistics.median(t_full)
    print(f"engine simulate():        {spread(t_full, 1e3, '{:.3f}')} ms -> "
          f"{spread([DURATION / t for t in t_full])} simulated s per wall s")
    print(f"engine compiled rollout:  {spread(t_roll, 1e3, '{:.3f}')} ms -> "
          f"{spread([DURATION / t for t in t_roll])} simulated s per wall s (C call only); "
          f"simulate() / C call = {spread(ratio, 1, '{:.2f}')}")
    print(f"engine simulate(), new plant each call (memos of simulate() and prepare() emptied): "
          f"{spread(t_cold, 1e3, '{:.3f}')} ms -> "
          f"{spread([DURATION / t for t in t_cold])} simulated s per wall s")
    print(f"engine CasADi VM backend: {spread(t_vm, 1e3, '{:.1f}')} ms -> "
          f"{spread([DURATION / t for t in t_vm])} simulated s per wall s, "
          f"{statistics.median(t_vm) / tf:.0f}x the C backend")
    figures["simulate"] = (f"`simulate()` of a 1 s closed loop: {tf * 1e3:.3f} ms, "
                           f"{DURATION / tf:.0f} simulated s per wall s (C call alone "
                           f"{DURATION / statistics.median(t_roll):.0f}; a new plant each "
                           f"call {DURATION / statistics.median(t_cold):.0f})")
    figures["vm"] = f"CasADi VM backend: {statistics.median(t_vm) / tf:.0f}x slower than C"

    # ---------------------------------------------------------------- reference trajectory
    t0 = time.perf_counter()
    ref = simulate(model, "dvsmc", STEP, DURATION, design, backend="reference")
    print(f"reference (LSODA rtol 1e-10 per sample, CasADi rhs): {time.perf_counter() - t0:.1f} s")
    dev_engine = float(np.max(np.abs(res.x - ref.x)))
    for n_sub in (5, 8, 10, 12, 20):
        r = simulate(model, "dvsmc", STEP, DURATION, design, n_sub=n_sub)
        tn = best_of(lambda n=n_sub: simulate(model, "dvsmc", STEP, DURATION, design, n_sub=n),
                     10)
        print(f"  n_sub = {n_sub:2d}: max |x - x_ref| = {np.max(np.abs(r.x - ref.x)) * 1e6:9.4f} "
              f"um, {DURATION / tn:7.0f} sim s / wall s")

    # ---------------------------------------------------------------- baselines
    loop = UserLoop(model, design)
    s0 = prep.xc0[:13]
    Kb = K if not args.quick else int(round(0.2 / Ts))
    dev_engine_b = float(np.max(np.abs(res.x[:Kb + 1] - ref.x[:Kb + 1])))

    def scipy_run(rtol, atol):
        t0 = time.perf_counter()
        x = run_scipy(loop, s0, Kb, rtol, atol)
        return (time.perf_counter() - t0) * K / Kb, float(np.max(np.abs(x - ref.x[:Kb + 1])))

    t_sp, dev_sp = scipy_run(1e-8, 1e-10)
    # matched accuracy: loosen both tolerances by decades until SciPy's deviation from the
    # reference is no smaller than the engine's over the same horizon
    matched = None
    for f in (1e1, 1e2, 1e3, 1e4, 1e5, 1e6):
        tm, dm = scipy_run(1e-8 * f, 1e-10 * f)
        print(f"  SciPy LSODA rtol {1e-8 * f:.0e}, atol {1e-10 * f:.0e}: {tm:8.3f} s per "
              f"{DURATION:g} s, max dev {dm * 1e6:.4f} um")
        matched = (tm, dm, 1e-8 * f, 1e-10 * f)
        if dm >= dev_engine_b:
            break
    t_spm, dev_spm, rtol_m, atol_m = matched
    t0 = time.perf_counter()
    x_ct = run_control(loop, s0, Kb)
    t_ct = (time.perf_counter() - t0) * K / Kb
    dev_ct = float(np.max(np.abs(x_ct - ref.x[:Kb + 1])))
    scale = "" if Kb == K else f" (timed over {Kb * Ts:g} s, scaled to {DURATION:g} s)"
    print(f"SciPy solve_ivp LSODA per sample (rtol 1e-8, atol 1e-10): {t_sp:8.3f} s{scale}, "
          f"max dev {dev_sp * 1e6:.4f} um")
    print(f"SciPy at matched accuracy (rtol {rtol_m:.0e}, atol {atol_m:.0e}): {t_spm:8.3f} s"
          f"{scale}, max dev {dev_spm * 1e6:.4f} um (engine {dev_engine_b * 1e6:.4f} um over "
          f"the same {Kb * Ts:g} s)")
    print(f"python-control input_output_response:   {t_ct:8.2f} s{scale}, "
          f"max dev {dev_ct * 1e6:.4f} um")
    print(f"engine:                                 {tf * 1e3:8.3f} ms, "
          f"max dev {dev_engine * 1e6:.4f} um")
    figures["baselines"] = (f"speed-up over SciPy LSODA: {t_sp / tf:.0f}x at rtol 1e-8, "
                            f"{t_spm / tf:.0f}x at matched accuracy (rtol {rtol_m:.0e}); over "
                            f"python-control: {t_ct / tf:.0f}x")

    # ---------------------------------------------------------------- batch
    B = 1000 if not args.quick else 100
    rng = np.random.default_rng(0)
    models = [model.with_values({
        "load.force": float(rng.uniform(3000.0, 7000.0)),
        "load.mass": float(rng.uniform(200.0, 300.0)),
        "cylinder.leakage": float(model.cylinder.leakage * rng.uniform(0.8, 1.2)),
        "cylinder.bulk_modulus": float(model.cylinder.bulk_modulus * rng.uniform(0.8, 1.2)),
    }) for _ in range(B)]
    t0 = time.perf_counter()
    preps = [prepare_variant(prep, m) for m in models]
    t_prep = time.perf_counter() - t0
    values = {k: np.array([m.value(k) for m in models]) for k in
              ("load.force", "load.mass", "cylinder.leakage", "cylinder.bulk_modulus")}
    t0 = time.perf_counter()
    arrays = ModelArrays(model, values)
    assert arrays.first_invalid() is None
    var = prepare_variant(prep, arrays)
    t_arr = time.perf_counter() - t0
    same = all(np.array_equal(getattr(var, k), np.array([getattr(p, k) for p in preps]))
               for k in ("xc0", "F_L", "p", "aux"))
    stacked = {k: np.array([getattr(p, k) for p in preps]) for k in ("xc0", "F_L", "p", "aux")}
    bargs = (stacked["xc0"], prep.ref, stacked["F_L"], prep.noise, stacked["p"], prep.gains,
             prep.cm, stacked["aux"])
    threads = engine.default_threads()
    from bench_sweep import parallel_capacity  # same folder

    capacity = parallel_capacity()
    t1s, t2s, cpu, cpu1 = [], [], [], []
    for _ in range(max(2, R // 2)):  # alternated, paired
        t1s.append(best_of(lambda: runner.run(*bargs, threads=1), 2))
        c0, w0 = time.process_time(), time.perf_counter()
        runner.run(*bargs, threads=1)
        cpu1.append((time.process_time() - c0) / (time.perf_counter() - w0))
        c0, w0 = time.process_time(), time.perf_counter()
        runner.run(*bargs, threads=threads)
        cpu.append((time.process_time() - c0) / (time.perf_counter() - w0))
        t2s.append(best_of(lambda: runner.run(*bargs, threads=threads), 2))
    pair = [a / b for a, b in zip(t1s, t2s, strict=True)]
    X, _, _ = runner.run(*bargs, threads=threads)
    rate = gil_released(runner, bargs)
    print(f"batch {B} runs x {DURATION:g} s: rollout {spread(t1s, 1, '{:.3f}')} s on 1 thread, "
          f"{spread(t2s, 1, '{:.3f}')} s on {threads}; paired speed-up "
          f"{spread(pair, 1, '{:.2f}')}; process CPU / wall (the cores the machine gave) "
          f"{spread(cpu1, 1, '{:.2f}')} on 1 thread, {spread(cpu, 1, '{:.2f}')} on {threads} "
          f"({int(np.isfinite(X[:, -1, 0]).sum())} finite); the machine's parallel capacity "
          f"before it: two CPU-bound processes got {capacity:.2f} cores "
          f"(bench_sweep.parallel_capacity)")
    print(f"  a Python thread ran {rate / 1e6:.1f} M iterations/s during a 1-thread batch call "
          f"(the GIL is released by ctypes, so the threads can run concurrently)")
    print(f"  preparing the {B} plant variations (prepare_variant): {t_prep:.3f} s = "
          f"{t_prep / B * 1e6:.0f} us per run, vs {statistics.median(t1s) / B * 1e6:.0f} us "
          f"per run for the rollout; as arrays (ModelArrays, validated, one prepare_variant "
          f"call, as a sweep task does): {t_arr / B * 1e6:.1f} us per run, the same numbers: "
          f"{same}")
    t0 = time.perf_counter()
    simulate_batch(model, "dvsmc", STEP, DURATION, design, models=models,
                   controller_model=model)
    t_sb = time.perf_counter() - t0
    print(f"simulate_batch() end to end ({B} runs, all threads): {t_sb:.2f} s")
    figures["batch"] = (f"batch of {B} one-second runs: {statistics.median(t1s):.3f} s on 1 "
                        f"thread, speed-up {statistics.median(pair):.2f}x on {threads} (process "
                        f"CPU/wall {statistics.median(cpu1):.2f} on 1 thread, "
                        f"{statistics.median(cpu):.2f} on {threads}; two CPU-bound processes "
                        f"got {capacity:.2f} cores); preparation "
                        f"{t_prep / B * 1e6:.0f} us per run ({t_arr / B * 1e6:.1f} as arrays); "
                        f"simulate_batch() end to end "
                        f"{t_sb:.2f} s")

    figures["cli"] = command_line(R)
    if not args.quick:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "eha_design", "reproduce", "--out", out],
                           capture_output=True, check=True)
            figures["study"] = (f"`eha-design reproduce` (the whole study): "
                                f"{time.perf_counter() - t0:.0f} s")
        study_laws(model, design)

    print(f"README figures (machine: {machine()}):")
    for line in figures.values():
        print(f"  - {line}")
    print(f"sim_s_per_wall_s={DURATION / tf:.0f} speedup_vs_scipy={t_sp / tf:.0f} "
          f"speedup_vs_scipy_matched={t_spm / tf:.0f} speedup_vs_control={t_ct / tf:.0f} "
          f"max_dev_um={dev_engine * 1e6:.3f}")


if __name__ == "__main__":
    main()

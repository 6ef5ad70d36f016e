"""Benchmark of the closed-loop engine against the two baselines a user would otherwise write.

The same 1 s closed loop (DV-SMC + model ESO + continuous speed/current PI loops, 40 Hz
Butterworth feedback, 200 Hz outer sampling, 50 mm step against the 5 kN load) is run by

1. this engine (:func:`eha_design.simulate.simulate`, compiled C backend, RK4 substeps);
2. SciPy ``solve_ivp`` (LSODA, rtol 1e-8, atol 1e-10) restarted at every sample, with the
   plant, law and ESO lambdified from the same SymPy expressions and the drive loops in NumPy;
3. python-control ``input_output_response`` (same LSODA tolerances) of an ``nlsys`` holding
   the same right-hand side, stepped sample by sample;

and compared with the reference trajectory: the same sampled loop with the continuous part
integrated by LSODA at rtol 1e-10 (``backend="reference"``). A batch of 1000 runs over varied
plant parameters follows. The last line is the summary to track::

    sim_s_per_wall_s=N speedup_vs_scipy=N speedup_vs_control=N max_dev_um=N

``sim_s_per_wall_s`` is measured on the full :func:`simulate` call (result object, checks
and all), with the compiled function already cached (its one-off build is printed too).

Run::

    /work/venv/bin/python benchmarks/bench_simulate.py           # full
    /work/venv/bin/python benchmarks/bench_simulate.py --quick   # 0.2 s baselines, 100 runs
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import sympy as sp

from eha_design import laws, observer, plant
from eha_design.design import Design, DVSMCGains, ObserverGains, PIDGains, SMCGains
from eha_design.params import load_model
from eha_design.sim import engine
from eha_design.simulate import prepare, simulate, simulate_batch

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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short baselines, 100-run batch")
    ap.add_argument("--study", action="store_true", help="only the SMC / DV-SMC law study")
    args = ap.parse_args(argv)
    model, design = load_model("wang2021"), bench_design()
    if args.study:
        study_laws(model, design)
        return
    Ts = design.sample_time
    K = int(round(DURATION / Ts))
    print(f"closed loop: DV-SMC + model ESO (omega0 = 100 rad/s) + PI drive, {STEP * 1e3:g} mm "
          f"step, {model.load.force:g} N, Ts = {Ts:g} s, {DURATION:g} s")

    # ---------------------------------------------------------------- this engine
    t0 = time.perf_counter()
    res = simulate(model, "dvsmc", STEP, DURATION, design)
    print(f"engine: first call (build graph, generate C, compile or load cache) "
          f"{time.perf_counter() - t0:.2f} s; RK4 substeps {res.meta['n_sub']}")
    t_full = best_of(lambda: simulate(model, "dvsmc", STEP, DURATION, design), 30)
    prep = prepare(model, "dvsmc", STEP, DURATION, design)
    runner = prep.runner()
    t_roll = best_of(lambda: runner.run(prep.xc0, prep.ref, prep.F_L, prep.noise, prep.p,
                                        prep.gains, prep.cm, prep.aux), 30)
    t_vm = best_of(lambda: simulate(model, "dvsmc", STEP, DURATION, design, backend="casadi"), 3)
    print(f"engine simulate():        {t_full * 1e3:8.3f} ms -> {DURATION / t_full:9.0f} "
          f"simulated s per wall s")
    print(f"engine compiled rollout:  {t_roll * 1e3:8.3f} ms -> {DURATION / t_roll:9.0f} "
          f"simulated s per wall s (C call only)")
    print(f"engine CasADi VM backend: {t_vm * 1e3:8.3f} ms -> {DURATION / t_vm:9.0f} "
          f"simulated s per wall s")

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
    t0 = time.perf_counter()
    x_sp = run_scipy(loop, s0, Kb)
    t_sp = (time.perf_counter() - t0) * K / Kb
    t0 = time.perf_counter()
    x_ct = run_control(loop, s0, Kb)
    t_ct = (time.perf_counter() - t0) * K / Kb
    dev_sp = float(np.max(np.abs(x_sp - ref.x[:Kb + 1])))
    dev_ct = float(np.max(np.abs(x_ct - ref.x[:Kb + 1])))
    scale = "" if Kb == K else f" (timed over {Kb * Ts:g} s, scaled to {DURATION:g} s)"
    print(f"SciPy solve_ivp LSODA per sample:       {t_sp:8.2f} s{scale}, "
          f"{DURATION / t_sp:7.2f} sim s / wall s, max dev {dev_sp * 1e6:.4f} um")
    print(f"python-control input_output_response:   {t_ct:8.2f} s{scale}, "
          f"{DURATION / t_ct:7.2f} sim s / wall s, max dev {dev_ct * 1e6:.4f} um")
    print(f"engine:                                 {t_full * 1e3:8.3f} ms, "
          f"max dev {dev_engine * 1e6:.4f} um")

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
    preps = [prepare(m, "dvsmc", STEP, DURATION, design, controller_model=model) for m in models]
    t_prep = time.perf_counter() - t0
    stacked = {k: np.array([getattr(p, k) for p in preps]) for k in ("xc0", "F_L", "p", "aux")}
    for threads in sorted({1, engine.default_threads()}):
        tb = best_of(lambda th=threads: runner.run(
            stacked["xc0"], prep.ref, stacked["F_L"], prep.noise, stacked["p"], prep.gains,
            prep.cm, stacked["aux"], threads=th), 3)
        X, _, _ = runner.run(stacked["xc0"], prep.ref, stacked["F_L"], prep.noise,
                             stacked["p"], prep.gains, prep.cm, stacked["aux"], threads=threads)
        ok = int(np.isfinite(X[:, -1, 0]).sum())
        print(f"batch {B} runs x {DURATION:g} s, {threads} thread(s): rollout {tb:.3f} s "
              f"-> {B * DURATION / tb:.0f} sim s / wall s ({ok} finite; final x in "
              f"[{X[:, -1, 0].min() * 1e3:.3f}, {X[:, -1, 0].max() * 1e3:.3f}] mm); "
              f"preparing the {B} models: {t_prep:.2f} s")
    t0 = time.perf_counter()
    simulate_batch(model, "dvsmc", STEP, DURATION, design, models=models,
                   controller_model=model)
    print(f"simulate_batch() end to end ({B} runs, all threads): "
          f"{time.perf_counter() - t0:.2f} s")
    study_laws(model, design)

    print(f"sim_s_per_wall_s={DURATION / t_full:.0f} speedup_vs_scipy={t_sp / t_full:.0f} "
          f"speedup_vs_control={t_ct / t_full:.0f} max_dev_um={dev_engine * 1e6:.3f}")


if __name__ == "__main__":
    main()

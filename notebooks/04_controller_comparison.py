# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 4 · Controller comparison: PID, SMC and DV-SMC on the sampled rig
#
# The paper's central claim (Sections 4–5): on 5, 15 and 50 mm steps under a 5000 N load, with
# the controller sampled at 200 Hz and the position fed back through a 40 Hz 2nd-order
# Butterworth filter, DV-SMC has no overshoot and settles faster than the classical SMC
# (ξ = 0.707) and a three-loop PID. This notebook repeats that experiment in simulation with
# the toolkit's default design and sets the results beside the paper's numbers
# (docs/equations.md §8, always labelled *paper*).
#
# What is simulated (see `eha_design.simulate`): the 5-state plant; the continuous speed and
# current PI loops with anti-windup, the current limit and the 270 V bus; the outer controller
# sampled every 5 ms with a zero-order hold (position PID, or SMC/DV-SMC law with its ESO); the
# measured position through the 40 Hz filter. Each run starts at rest holding the load.
#
# Definitions: overshoot in mm beyond the final reference; settling time into the ±1 % band
# both as the **last entry** (the usual definition) and the **first entry** (the paper's "first
# time to stabilise within ±1 %"); steady-state error averaged over the last 10 % of the
# record; peak |voltage| and |current|.

# %%
import dataclasses
import os
import warnings

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from eha_design import plots
from eha_design.checks import check_design, failures
from eha_design.design import design_for
from eha_design.params import load_model
from eha_design.report import markdown_table
from eha_design.simulate import EndStopWarning, simulate
from eha_design.study.paper import paper_value

EHA_QUICK = os.environ.get("EHA_QUICK") == "1"
DURATION = 2.0 if EHA_QUICK else 3.0  # [s] per step run (the slowest settles in < 1.5 s)
STEPS_MM = (5, 15, 50)
CONTROLLERS = {"PID": "pid", "SMC": "smc", "DV-SMC": "dvsmc"}


def show_table(header, rows, digits=4):
    """Render a Markdown table (numbers to ``digits`` significant digits)."""
    display(Markdown(markdown_table(header, rows, digits)))


model = load_model("wang2021")
design = design_for(model)
# The paper's SMC baseline has xi = 0.707 (Section 4.1); make sure the comparison uses it.
design = design.replace(smc=dataclasses.replace(design.smc, xi=0.707))
print("design:", design.source)
print(f"sample time {design.sample_time * 1e3:g} ms ({1 / design.sample_time:g} Hz), feedback "
      f"filter {design.feedback_filter_hz:g} Hz, load {model.load.force:g} N")
bad = failures(check_design(model, design))
print(f"design checks: {len(bad)} required condition(s) failed"
      + "".join(f"\n  - {r.name}: {r.value:.4g}" for r in bad))

# %% [markdown]
# The gains of the two sliding-mode controllers are the same except the surface: SMC with the
# constant ξ = 0.707, DV-SMC with ξ(e) between ξmin and ξmin + ξmax (δ in 1/m², see
# notebook 5). The PID's position PI and the drive loops come from the frequency-domain
# tuning of notebook 3.

# %%
dv, smc, obs = design.dvsmc, design.smc, design.observer
show_table(["block", "gains (SI)"], [
    ["DV-SMC", f"ωn = {dv.omega_n:g} rad/s, ξmin = {dv.xi_min:g}, ξmax = {dv.xi_max:g}, "
               f"δ = {dv.delta:.4g} 1/m², ε = {dv.epsilon:g} m/s³, φ = {dv.phi:g} m/s², "
               f"reaching '{dv.reaching}'"],
    ["SMC", f"ωn = {smc.omega_n:g} rad/s, ξ = {smc.xi:g}, ε = {smc.epsilon:g} m/s³, "
            f"φ = {smc.phi:g} m/s², reaching '{smc.reaching}'"],
    ["ESO", f"ω0 = {obs.omega0:g} rad/s, variant '{obs.variant}', τ = {obs.tau:g}"],
    ["position PI", f"kp = {design.position_loop.kp:.4g} (rad/s)/m, "
                    f"ki = {design.position_loop.ki:.4g} (rad/s)/(m·s)"],
    ["speed PI", f"kp = {design.speed_loop.kp:.4g} A/(rad/s), ki = {design.speed_loop.ki:.4g}"],
    ["current PI", f"kp = {design.current_loop.kp:.4g} V/A, ki = {design.current_loop.ki:.4g}"],
])

# %% [markdown]
# ## 4.1 Steps of 5, 15 and 50 mm under 5000 N

# %%
runs, metrics = {}, {}
for label, controller in CONTROLLERS.items():
    for step_mm in STEPS_MM:
        res = simulate(model, controller, step_mm * 1e-3, DURATION, design)
        runs[label, step_mm] = res
        metrics[label, step_mm] = res.metrics()

rows = []
for step_mm in STEPS_MM:
    for label in CONTROLLERS:
        m = metrics[label, step_mm]
        rows.append([f"{step_mm} mm", label, 1e3 * m.overshoot_m, m.overshoot_pct,
                     m.settling_time_s, m.settling_time_first_entry_s,
                     1e6 * m.steady_state_error_m, m.max_voltage_V, m.max_current_A])
show_table(["step", "controller", "overshoot [mm]", "overshoot [%]", "settling, last entry [s]",
            "settling, first entry [s]", "SSE [µm]", "max |U| [V]", "max |i| [A]"], rows)

# %% [markdown]
# ### Beside the paper
#
# The paper reports **experimental** overshoot (Fig. 8, mm) and settling time (Fig. 9, ±1 %
# band, its first-entry definition), and **simulated** overshoot (Fig. 4, %; SMC only, DV-SMC
# "none"). The paper's gains are unknown, so agreement in the numbers is not expected; the
# comparison is of the ranking and of the orders of magnitude. The published values come from
# `eha_design.study.paper` (the one place they are written; "–": the paper gives none).

# %%
rows = []
for step_mm in STEPS_MM:
    for label in CONTROLLERS:
        m = metrics[label, step_mm]
        c, step = CONTROLLERS[label], step_mm / 1000  # m, the keys of the paper values
        rows.append([f"{step_mm} mm", label, 1e3 * m.overshoot_m,
                     paper_value("exp_overshoot_mm", c, step), m.overshoot_pct,
                     paper_value("sim_overshoot_pct", c, step), m.settling_time_first_entry_s,
                     paper_value("exp_settling_first_s", c, step)])
show_table(["step", "controller", "overshoot here [mm]", "paper, experiment [mm]",
            "overshoot here [%]", "paper, simulation [%]", "settling here, first entry [s]",
            "paper, experiment [s]"], rows)

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
for ax, step_mm in zip(axes, STEPS_MM, strict=True):
    plots.plot_step_comparison({label: runs[label, step_mm] for label in CONTROLLERS},
                               title=f"{step_mm} mm step, 5 kN load, 200 Hz", ax=ax)
fig.tight_layout()
plt.show()

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 4))
plots.plot_bars({label: {f"{s} mm": 1e3 * metrics[label, s].overshoot_m for s in STEPS_MM}
                 for label in CONTROLLERS}, "Overshoot [mm]", "Overshoot (simulated here)",
                ax=axes[0])
plots.plot_bars({label: {f"{s} mm": metrics[label, s].settling_time_s for s in STEPS_MM}
                 for label in CONTROLLERS}, "Settling time, ±1 %, last entry [s]",
                "Settling time (simulated here)", ax=axes[1])
fig.tight_layout()
plt.show()

# %% [markdown]
# The drive's view of the 50 mm step: motor speed against its command u*, current, voltage
# (the 270 V bus and the current limit are the hard limits) and, for the sliding-mode
# controllers, the sliding variable σ.

# %%
fig = plots.plot_response({label: runs[label, 50] for label in CONTROLLERS},
                          signals=["x", "omega", "i", "voltage"],
                          title="50 mm step: position, motor speed, current, voltage")
plt.show()
fig = plots.plot_response({label: runs[label, 50] for label in ("SMC", "DV-SMC")},
                          signals=["sigma"], title="50 mm step: sliding variable σ (estimates)",
                          figsize=(8, 3))
plt.show()
for label in CONTROLLERS:
    res = runs[label, 50]
    sat = {k: float(np.mean(v)) * 100 for k, v in res.flags.items() if np.any(v)}
    print(f"{label}: share of samples with a limit active [%]: "
          + (", ".join(f"{k} {v:.1f}" for k, v in sat.items()) or "none"))

# %% [markdown]
# ## 4.2 Sinusoidal tracking
#
# The paper shows sinusoidal tracking (Fig. 11) and its "MAE" and MSE (Fig. 12) without
# legible numbers or the sine's amplitude and frequency. Here: 10 mm amplitude at 0.5 Hz about
# 50 mm (from rest at 40 mm, `x0 + A(1 − cos 2πft)`), a stated assumption. Note that the paper
# defines "MAE" as the **maximum** absolute error; both the maximum and the mean absolute error
# are reported.

# %%
SINE = "sine:0.01:0.5"
T_SINE = 2.0 if EHA_QUICK else 6.0
sine_runs = {label: simulate(model, c, SINE, T_SINE, design, x0=0.04)
             for label, c in CONTROLLERS.items()}
rows = []
for label, res in sine_runs.items():
    tm = res.metrics(step=False)
    rows.append([label, 1e3 * tm.max_error_m, 1e3 * tm.mae_m, 1e6 * tm.mse_m2, 1e3 * tm.rmse_m])
show_table(["controller", "max |e| [mm] (the paper's 'MAE')", "mean |e| [mm]", "MSE [mm²]",
            "RMSE [mm]"], rows)
fig = plots.plot_response(sine_runs, signals=["x", "voltage"],
                          title=f"Sinusoidal tracking, 10 mm at 0.5 Hz ({T_SINE:g} s)")
plt.show()

# %% [markdown]
# With a boundary layer (reaching law ε·sat(σ/φ)), the controller does not force σ to zero:
# inside |σ| < φ it is a linear loop with σ̇ = −(ε/φ)·σ, and the error then obeys
# ë + 2ξωn·ė + ωn²·e = σ, so a residual σ shows up as a position error of order σ/ωn². The
# measured σ of the tracking run beside the tracking error of each sliding-mode controller:

# %%
for label in ("SMC", "DV-SMC"):
    res = sine_runs[label]
    half = res.time >= res.time[-1] / 2
    s_max = float(np.max(np.abs(res.signal("sigma")[half])))
    wn = design.smc.omega_n if label == "SMC" else design.dvsmc.omega_n
    e_max = float(np.max(np.abs((res.reference - res.x)[half])))
    phi = getattr(design, CONTROLLERS[label]).phi
    print(f"{label}: max |sigma| {s_max:.3g} m/s^2 (phi = {phi:g}), sigma/omega_n^2 = "
          f"{1e3 * s_max / wn**2:.3g} mm; max |e| {1e3 * e_max:.3g} mm (second half of the run)")

# %% [markdown]
# ## 4.3 Continuous law vs sampled-data law at 200 Hz
#
# The laws of notebook 2 are continuous-time: σ̇ = r(σ). Evaluated every 5 ms and held, they
# are not what was designed. `laws.sampled_law` derives instead a law on the exactly
# discretised reduced model that makes σ[k+1] = σ[k] + Ts·r(σ[k]) (Gao's discrete reaching
# law). Both are simulated with the same plant, gains and 200 Hz hold.

# %%
rows, pair = [], {}
for label in ("SMC", "DV-SMC"):
    for law in ("continuous", "sampled"):
        for step_mm in STEPS_MM:
            res = runs[label, step_mm] if law == "continuous" else simulate(
                model, CONTROLLERS[label], step_mm * 1e-3, DURATION, design, law="sampled")
            m = res.metrics()
            rows.append([label, law, f"{step_mm} mm", 1e3 * m.overshoot_m, m.settling_time_s,
                         m.settling_time_first_entry_s, m.max_voltage_V, m.chattering_V_per_s])
            if step_mm == 50:
                pair[f"{label}, {law} law"] = res
show_table(["controller", "law", "step", "overshoot [mm]", "settling, last [s]",
            "settling, first [s]", "max |U| [V]", "voltage activity [V/s]"], rows)
fig = plots.plot_step_comparison(pair, title="50 mm step: continuous vs sampled-data law",
                                 zoom=True)
plt.show()

# %% [markdown]
# ## 4.4 The printed Eq. 21, implemented literally
#
# Notebook 2 showed that the printed DV-SMC law drives σ away from the surface. In the loop:

# %%
with warnings.catch_warnings():
    warnings.simplefilter("ignore", EndStopWarning)  # it leaves the stroke: that is the point
    res = simulate(model, "dvsmc", 0.05, DURATION, design, law="printed",
                   on_divergence="return")
div = res.meta.get("diverged")
if div:
    print(f"printed Eq. 21: diverged at t = {div['t']:.3g} s ({div['state']} = {div['value']:.3g}"
          " in SI units)")
else:
    print("printed Eq. 21: no divergence within the record; final position "
          f"{1e3 * res.x[-1]:.3g} mm, events: {res.events[:2]}")
print("end-stop events:", [e for e in res.events if e["kind"] == "end_stop"][:2])
fig = plots.plot_response({"DV-SMC, Eq. 21 as printed": res}, signals=["x", "omega"],
                          title="The printed law in the loop (50 mm step)", figsize=(8, 4))
plt.show()

# %% [markdown]
# ## 4.5 Measurement noise
#
# The rig measures the position through a sensor with noise; the 40 Hz filter removes part of
# it. With white noise of 5 µm standard deviation on the sensor (seeded), the voltage activity
# (mean |dU/dt|) shows how much of the noise each controller passes to the motor.

# %%
rows = []
for label, controller in CONTROLLERS.items():
    clean = metrics[label, 15]
    noisy = simulate(model, controller, 0.015, DURATION, design, noise_std=5e-6,
                     seed=20210103).metrics()
    rows.append([label, clean.chattering_V_per_s, noisy.chattering_V_per_s,
                 1e3 * noisy.overshoot_m, noisy.settling_time_s,
                 1e6 * noisy.steady_state_error_m])
show_table(["controller", "voltage activity, no noise [V/s]", "with 5 µm noise [V/s]",
            "overshoot, noise [mm]", "settling, noise [s]", "SSE, noise [µm]"], rows)

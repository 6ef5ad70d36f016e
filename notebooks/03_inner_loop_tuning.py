# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 3 · Inner-loop tuning in the frequency domain
#
# Every controller of the paper — PID, SMC, DV-SMC — sits on the same drive: a motor-speed
# loop around a current loop, voltage limited by the 270 V bus. The outer position controller
# commands a motor speed and assumes the drive delivers it; the PID baseline adds a third,
# position loop. The paper gives none of these gains. This notebook tunes them:
#
# 1. the **loop plants**, all derived from the linearised 5-state model at the holding point
#    (back-EMF, pump torque, oil compliance and leakage included);
# 2. **PI gains at a target crossover and phase margin**, innermost first, each loop verified
#    with `control.stability_margins`, with bandwidth separation and saturation checks;
# 3. **Bode plots with the margins**, closed-loop step responses, and a check of the linear
#    design against the nonlinear sampled simulation;
# 4. what the targets cost when pushed (an infeasible target, relaxed), and
# 5. the same procedure on a second, quite different actuator (`compact_eha`).
#
# Units: current loop U [V] from current error [A]; speed loop current reference [A] from
# speed error [rad/s]; position loop speed reference [rad/s] from position error [m].

# %%
import os
import warnings

import control
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from eha_design import plots
from eha_design.derived import derived_quantities
from eha_design.params import load_model
from eha_design.report import markdown_table
from eha_design.simulate import simulate
from eha_design.tuning import (
    LOOP_NAMES,
    CascadeTargets,
    InfeasibleTarget,
    LoopTarget,
    controller_tf,
    current_loop_plant,
    design_from_tuning,
    feedback_filter,
    position_loop_plant,
    speed_loop_plant,
    tune_cascade,
)

EHA_QUICK = os.environ.get("EHA_QUICK") == "1"


def show_table(header, rows, digits=4):
    """Render a Markdown table (numbers to ``digits`` significant digits)."""
    display(Markdown(markdown_table(header, rows, digits)))


model = load_model("wang2021")
q = derived_quantities(model)
print(f"electrical pole R/L = {1 / q.electrical_time_constant_s:.4g} rad/s, hydraulic mode "
      f"{q.hydraulic_natural_frequency_rad_s:.4g} rad/s (zeta = {q.hydraulic_damping_ratio:.3g})")

# %% [markdown]
# ## 3.1 The loop plants
#
# * **Current loop** U → i: tends to 1/(L·s) at high frequency; at low frequency the back-EMF
#   of the freely turning motor opens it.
# * **Speed loop** i_ref → ω with the current loop closed: ≈ Kt/(Ja·s) between the hydraulic
#   mode and the current-loop bandwidth, with the hydraulic load coupled in below.
# * **Position loop** ω_ref → measured x with the speed loop closed, through the 40 Hz
#   2nd-order Butterworth feedback filter and a zero-order hold at the 200 Hz sample rate.
#
# The speed and position plants depend on the inner loop's gains, so the loops are tuned
# innermost first; the plants below use the gains tuned in §3.2.

# %%
tuning = tune_cascade(model)
g_i = current_loop_plant(model)
g_w = speed_loop_plant(model, tuning.loops["current"].gains)
g_x = position_loop_plant(model, (tuning.loops["current"].gains, tuning.loops["speed"].gains),
                          tuning.targets.position.sample_time,
                          tuning.targets.feedback_filter_hz)
print("position-loop plant sample time:", g_x.dt, "s")

omega = np.geomspace(1.0, 3e4, 700)
fig, axes = plt.subplots(2, 3, figsize=(13, 6), sharex="col")
for k, (name, g, unit) in enumerate((("current U → i", g_i, "A/V"),
                                     ("speed i_ref → ω", g_w, "(rad/s)/A"),
                                     ("position ω_ref → x_meas", g_x, "m/rad"))):
    w = omega if not g.isdtime(strict=True) else omega[omega < np.pi / g.dt]
    resp = np.asarray(g(np.exp(1j * w * g.dt)) if g.isdtime(strict=True) else g(1j * w)).ravel()
    axes[0, k].loglog(w, np.abs(resp))
    axes[1, k].semilogx(w, np.degrees(np.unwrap(np.angle(resp))))
    axes[0, k].set_title(name)
    axes[0, k].set_ylabel(f"|G| [{unit}]")
    axes[1, k].set_ylabel("Phase [deg]")
    axes[1, k].set_xlabel("Frequency [rad/s]")
    for ax in axes[:, k]:
        ax.grid(True, which="both", alpha=0.3)
        ax.axvline(tuning.loops[LOOP_NAMES[k]].crossover_rad_s, color="C1", linestyle=":",
                   label="tuned crossover")
    axes[0, k].legend(fontsize="small")
fig.suptitle("Loop plants of the cascade (wang2021, linearised at the holding point)")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 3.2 Tuned gains
#
# Targets (`CascadeTargets` defaults, printed below): a crossover frequency and a phase margin
# per loop, the position loop sampled at 200 Hz. Each PI is solved analytically so that
# |C·G| = 1 with the requested phase at the target crossover, then the closed loop is checked:
# `control.stability_margins` must find the same crossover and phase margin (no second 0 dB
# crossing on a resonance), and the current loop's kp must let a current step to the limit
# stay within the bus voltage.

# %%
for name in LOOP_NAMES:
    tg = tuning.targets.loop(name)
    print(f"target {name}: {tg.structure.upper()}, crossover {tg.crossover_rad_s:g} rad/s, "
          f"PM {tg.phase_margin_deg:g} deg, sample time {tg.sample_time:g} s")
rows = []
for name in LOOP_NAMES:
    lp = tuning.loops[name]
    rows.append([name, f"{lp.units[1]}/{lp.units[0]}", lp.gains.kp, lp.gains.ki,
                 lp.gains.sample_time if lp.gains.sample_time else "continuous",
                 lp.target.crossover_rad_s, lp.crossover_rad_s, lp.phase_margin_deg,
                 lp.gain_margin_db, lp.bandwidth_rad_s, lp.linear_range])
show_table(["loop", "kp unit", "kp", "ki [kp unit/s]", "Ts [s]", "target ωc [rad/s]",
            "ωc [rad/s]", "PM [deg]", "GM [dB]", "bandwidth [rad/s]", "linear range [error unit]"],
           rows)
show_table(["separation", "crossover ratio", "required"],
           [[k, v, tuning.targets.min_separation] for k, v in tuning.separation.items()])

# %% [markdown]
# An independent check of the margins: `control.stability_margins` on each open loop C·G,
# recomputed here from the plant and `controller_tf`, and the closed-loop poles (all inside the
# stability region: left half-plane, or the unit disc for the sampled position loop).

# %%
rows = []
for name, plant_tf in zip(LOOP_NAMES, (g_i, g_w, g_x), strict=True):
    lp = tuning.loops[name]
    ol = controller_tf(lp.gains, plant_tf.dt if plant_tf.isdtime(strict=True) else 0.0) \
        * plant_tf
    with warnings.catch_warnings():
        # python-control falls back to its frequency-response method for this high-order
        # loop and says so; the margins are compared with the tuner's below.
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, _, wpc, wgc, _ = control.stability_margins(ol)
    cl_poles = control.poles(control.feedback(ol, 1))
    if plant_tf.isdtime(strict=True):
        worst = float(np.max(np.abs(cl_poles)))
        where = f"max |z| = {worst:.4f}"
        stable = worst < 1
    else:
        worst = float(np.max(cl_poles.real))
        where = f"max Re = {worst:.4g} 1/s"
        stable = worst < 0
    rows.append([name, wgc, pm, 20 * np.log10(gm) if np.isfinite(gm) else float("inf"), where,
                 "yes" if stable else "NO"])
    # The tuner's margins and this recomputation use the same plant: they must agree to
    # python-control's root-finding precision (well inside the tuner's 2 % / 1 deg checks).
    assert abs(pm - lp.phase_margin_deg) < 0.1 and abs(wgc / lp.crossover_rad_s - 1) < 1e-3
    assert stable
show_table(["loop", "ωc [rad/s]", "PM [deg]", "GM [dB]", "closed-loop poles", "stable"], rows)

# %% [markdown]
# ## 3.3 Bode plots with the margins, and the closed-loop steps

# %%
fig = plots.plot_bode_margins(tuning, title="Open loops C·G of the tuned cascade (wang2021)")
plt.show()

# %%
fig = plots.plot_closed_loop_steps(tuning, title="Unit steps of each loop closed alone (linear)")
plt.show()

# %% [markdown]
# The position loop is type 2 (an integrating plant and a PI controller), so its linear step
# overshoots even at its large phase-margin target; the phase budget at the crossover is spent
# on the integrator (−90°), the feedback filter, the hold and the hydraulic mode:

# %%
wc = tuning.loops["position"].crossover_rad_s
Ts = tuning.targets.position.sample_time
filt = feedback_filter(tuning.targets.feedback_filter_hz)
parts = {
    "integrator": -90.0,
    "feedback filter (40 Hz Butterworth)": np.degrees(np.angle(complex(filt(1j * wc)))),
    "zero-order hold (−ωTs/2)": -np.degrees(wc * Ts / 2),
}
total = np.degrees(np.angle(complex(g_x(np.exp(1j * wc * Ts)))))
total -= 360 * np.round((total - sum(parts.values())) / 360)
parts["speed loop + hydraulic mode (rest)"] = total - sum(parts.values())
show_table([f"contribution at ωc = {wc:.3g} rad/s", "phase [deg]"],
           [[k, v] for k, v in parts.items()] + [["plant total", total]])

# %% [markdown]
# ## 3.4 Linear design vs the nonlinear sampled simulation
#
# The tuned cascade, simulated with the full 5-state plant (RK4, 10 substeps per sample), the
# sampled position PI, the continuous drive PIs with anti-windup and limits, and the 40 Hz
# filter, for a step small enough to stay linear (0.5 mm, no limit reached). The measured
# (filtered) position must reproduce the linear discrete closed loop of the position-loop
# tuning — a check of the tuner's plant model against the simulator.

# %%
design = design_from_tuning(model, tuning)
step = 5e-4
duration = 0.4 if EHA_QUICK else 1.0
res = simulate(model, "pid", step, duration, design)
lin = tuning.loops["position"].step_data(duration)
n = min(len(res.time), len(lin["time"]))
dev = np.max(np.abs(res.signal("x_meas")[:n] - step * lin["response"][:n]))
print(f"max |x_meas(simulated) - x(linear)| = {dev:.3g} m over {res.time[n - 1]:.2f} s "
      f"({100 * dev / step:.2g} % of the step)")
# The 5-state plant is linear and the limits are not reached, so only the integrators differ
# (RK4 with 10 substeps vs the exact ZOH of the linear model): 1e-3 of the step is generous.
assert dev < 1e-3 * step

fig, ax = plt.subplots(figsize=(8, 4))
ax.step(1e3 * lin["time"][:n], 1e3 * step * lin["response"][:n], where="post",
        label="linear closed loop (python-control, ZOH)")
ax.plot(1e3 * res.time[:n], 1e3 * res.signal("x_meas")[:n], ".", markersize=4,
        label="simulated, measured (filtered) position")
ax.plot(1e3 * res.time, 1e3 * res.x, "-", linewidth=1, label="simulated, piston position")
ax.set_xlabel("Time [ms]")
ax.set_ylabel("Position [mm]")
ax.set_title("PID cascade, 0.5 mm step under the 5 kN load")
ax.grid(True, alpha=0.4)
ax.legend()
plt.show()

# %% [markdown]
# ## 3.5 Pushing the targets
#
# A faster position loop is what a control engineer tries first. A PI cannot keep a large
# phase margin at a much higher crossover, because the plant's lag grows with frequency. Asked
# for 60 rad/s at 65°, the tuner refuses, naming what is achievable; with `adapt=True` it
# relaxes the target to the nearest feasible one and records what it did.

# %%
fast = CascadeTargets().replace(position=LoopTarget(60.0, 65.0, sample_time=0.005))
try:
    tune_cascade(model, fast)
except InfeasibleTarget as exc:
    print("InfeasibleTarget:", exc)
relaxed = tune_cascade(model, fast, adapt=True)
for note in relaxed.loops["position"].notes:
    print("relaxed:", note)
lp = relaxed.loops["position"]
print(f"position loop after relaxation: wc = {lp.crossover_rad_s:.4g} rad/s, "
      f"PM = {lp.phase_margin_deg:.3g} deg")

# %% [markdown]
# The phase-margin trade-off of the position loop: the linear step's overshoot and 1 %
# settling time against the PM target at a fixed 20 rad/s crossover.

# %%
pms = [55.0, 65.0, 75.0] if EHA_QUICK else [50.0, 55.0, 60.0, 65.0, 70.0, 75.0]
rows, curves = [], {}
for pm in pms:
    t_pm = tune_cascade(model, CascadeTargets().replace(
        position=LoopTarget(20.0, pm, sample_time=0.005)))
    d = t_pm.loops["position"].step_data(2.0)
    y = d["response"]
    outside = np.flatnonzero(np.abs(y - 1.0) > 0.01)
    settle = d["time"][outside[-1] + 1] if outside.size and outside[-1] + 1 < len(y) else np.nan
    rows.append([pm, t_pm.loops["position"].gains.kp, t_pm.loops["position"].gains.ki,
                 100 * (y.max() - 1.0), settle])
    curves[pm] = d
show_table(["PM target [deg]", "kp [(rad/s)/m]", "ki [(rad/s)/(m s)]", "overshoot [%]",
            "1 % settling (last entry) [s]"], rows)
fig, ax = plt.subplots(figsize=(8, 4))
for pm, d in curves.items():
    ax.step(d["time"], d["response"], where="post", label=f"PM {pm:g}°")
ax.axhline(1.0, color="k", linestyle="--", linewidth=0.8)
ax.set_xlabel("Time [s]")
ax.set_ylabel("x / x_ref [-]")
ax.set_title("Position loop (linear), crossover 20 rad/s")
ax.grid(True, alpha=0.4)
ax.legend()
plt.show()

# %% [markdown]
# ## 3.6 A second actuator: `compact_eha`
#
# The same procedure on a compact, aerospace-class EHA (smaller piston, stiffer and less leaky
# oil column, lighter load, a motor with Kt = Ke). Every value of that model is a stated
# assumption. The default targets are kept; the tuner reports whether they are feasible.

# %%
compact = load_model("compact_eha")
qc = derived_quantities(compact)
print(f"compact_eha: electrical pole {1 / qc.electrical_time_constant_s:.4g} rad/s, hydraulic "
      f"mode {qc.hydraulic_natural_frequency_rad_s:.4g} rad/s (zeta = "
      f"{qc.hydraulic_damping_ratio:.3g}), holding current {qc.holding_current_A:.3g} A")
tuning_c = tune_cascade(compact, adapt=True)
rows = []
for name in LOOP_NAMES:
    a, b = tuning.loops[name], tuning_c.loops[name]
    rows.append([name, a.gains.kp, b.gains.kp, a.gains.ki, b.gains.ki, a.phase_margin_deg,
                 b.phase_margin_deg, a.gain_margin_db, b.gain_margin_db,
                 b.phase_crossover_rad_s, "; ".join(b.notes) if b.notes else "–"])
show_table(["loop", "kp wang2021", "kp compact", "ki wang2021", "ki compact", "PM wang2021 [deg]",
            "PM compact [deg]", "GM wang2021 [dB]", "GM compact [dB]",
            "phase crossover, compact [rad/s]", "relaxations (compact)"], rows)

# %%
fig = plots.plot_bode_margins(tuning_c, title="Open loops C·G of the tuned cascade (compact_eha)")
plt.show()
fig = plots.plot_closed_loop_steps(tuning_c, title="compact_eha: unit steps of each loop")
plt.show()

# %% [markdown]
# The gains differ with the plant (rotor inertia over torque constant sets the speed-loop
# gain for a given crossover), and where the compact actuator's hydraulic mode (printed above)
# gives the loop a phase crossover the gain margin becomes finite; but the crossovers and phase
# margins are the ones asked for. The targets, not the gains, are the design, and they transfer
# between actuators as long as the tuner reports them feasible.

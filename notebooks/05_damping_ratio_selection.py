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
# # 5 · Damping-ratio selection for DV-SMC
#
# The damping-variable surface σ = ë + γ(e)·ė + ωn²·e with
# γ(e) = 2ωn·ξ(e), ξ(e) = ξmin + ξmax/(1 + δe²), is meant to start a step with little damping
# (ξ ≈ ξmin while |e| is large: fast) and to end it with much (ξ → ξmin + ξmax as e → 0: no
# overshoot). Section 4.3 of the paper selects the parameters with ξmin = 0, δ = 1 and a sweep
# ξmax = 0.5 … 1 (Fig. 5), and Fig. 2 shows ξ as a function of e and δ.
#
# The paper never states the unit of e, hence of δ. This notebook works in SI (e in m, δ in
# 1/m²) and shows:
#
# 1. the damping-ratio surface ξ(e, δ) (Fig. 2) in SI, and the **unit trap**: with δ = 1 m⁻²,
#    ξ(e) stays at ξmin + ξmax during every step of the paper, i.e. DV-SMC degenerates into a
#    classical SMC; what δ must be for the variable damping to act;
# 2. the ξmax sweep of Fig. 5 (ξmin = 0), with the literal δ = 1 m⁻² and with an effective δ;
# 3. the sensitivity of the step response to δ;
# 4. a batch over δ × ξmax (one compiled, threaded call) as heat maps of overshoot and
#    settling time.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np
import sympy as sp
from IPython.display import Markdown, display

from eha_design import laws as L
from eha_design import plots
from eha_design.design import DVSMCGains
from eha_design.metrics import step_metrics
from eha_design.params import load_model
from eha_design.report import fmt, markdown_table
from eha_design.sim.graph import OUT, gain_names
from eha_design.simulate import gain_vector, simulate, simulate_batch
from eha_design.tuning.defaults import paper_design

EHA_QUICK = os.environ.get("EHA_QUICK") == "1"
DURATION = 1.5 if EHA_QUICK else 3.0  # [s] per run
STEPS_MM = (5, 15, 50)


def show_table(header, rows, digits=4):
    """Render a Markdown table (numbers to ``digits`` significant digits)."""
    display(Markdown(markdown_table(header, rows, digits)))


_xi_fn = sp.lambdify([L.E0, L.xi_min, L.xi_max, L.delta], L.gamma() / (2 * L.omega_n), "numpy")


def xi_of_e(e, xi_min, xi_max, delta):
    """The damping ratio of the DV surface, xi(e) = gamma(e) / (2 omega_n), e [m], delta [1/m^2].

    Evaluated from the toolkit's symbolic gamma(e) (laws.gamma), not retyped.
    """
    return _xi_fn(np.asarray(e, dtype=float), xi_min, xi_max, delta)


model = load_model("wang2021")
# the paper's DV-SMC (continuous law with the ESO), whose xi_max the paper's Fig. 5 sweeps; the
# toolkit's default cascade law is studied in docs/controllers.md
design = paper_design(model)
dv = design.dvsmc
print(f"paper-law DV-SMC: omega_n = {dv.omega_n:g} rad/s, xi_min = {dv.xi_min:g}, "
      f"xi_max = {dv.xi_max:g}, delta = {dv.delta:.4g} 1/m^2, epsilon = {dv.epsilon:g} m/s^3, "
      f"phi = {dv.phi:g} m/s^2")

# %% [markdown]
# ## 5.1 The damping-ratio surface ξ(e, δ) in SI (Fig. 2)
#
# With ξmin = 0 and ξmax = 1 (the paper's final choice), ξ(e) = 1/(1 + δe²). The surface
# below spans the paper's step sizes, e from 0 to 50 mm, and δ over ten decades of 1/m².

# %%
e_mm = np.linspace(0.0, 50.0, 201)
log_delta = np.linspace(-1.0, 10.0, 221)
E, LD = np.meshgrid(e_mm, log_delta)
XI = xi_of_e(1e-3 * E, 0.0, 1.0, 10.0**LD)

fig, ax = plt.subplots(figsize=(8, 5))
mesh = ax.pcolormesh(E, LD, XI, shading="auto", cmap="viridis", vmin=0, vmax=1)
cs = ax.contour(E, LD, XI, levels=[0.1, 0.5, 0.9, 0.99], colors="w", linewidths=0.8)
ax.clabel(cs, fmt="ξ = %.2g", fontsize="small")
for s in STEPS_MM:
    ax.axvline(s, color="w", linestyle=":", linewidth=0.8)
ax.axhline(0.0, color="r", linewidth=2, label="δ = 1 m⁻² (the paper's value, read in SI)")
ax.axhline(6.0, color="orange", linewidth=2, label="δ = 1 mm⁻² = 10⁶ m⁻²")
ax.axhline(np.log10(dv.delta), color="C1", linestyle="--", linewidth=2,
           label=f"default design δ = {dv.delta:.3g} m⁻²")
fig.colorbar(mesh, ax=ax, label="ξ(e) = ξmin + ξmax/(1 + δe²) [-]  (ξmin = 0, ξmax = 1)")
ax.set_xlabel("Position error |e| [mm]")
ax.set_ylabel("log₁₀ δ [δ in 1/m²]")
ax.set_title("Damping ratio of the DV surface (Fig. 2 in SI units)")
ax.legend(loc="upper right", fontsize="small")
plt.show()

# %% [markdown]
# ### The unit trap (docs/equations.md §3)
#
# At the start of a step of height e0 the damping is ξ(e0); the variable part has done its job
# only if ξ(e0) is near ξmin, i.e. δ·e0² ≫ 1. With δ = 1 m⁻² and e0 = 50 mm, δ·e0² = 0.0025:

# %%
rows = []
for s in STEPS_MM:
    e0 = 1e-3 * s
    rows.append([f"{s} mm", xi_of_e(e0, 0.0, 1.0, 1.0), xi_of_e(e0, 0.0, 1.0, 1e6),
                 xi_of_e(e0, dv.xi_min, dv.xi_max, dv.delta),
                 1.0 / e0**2, 9.0 / e0**2, 99.0 / e0**2])
show_table(["step e0", "ξ(e0), δ = 1 m⁻²", "ξ(e0), δ = 10⁶ m⁻²", "ξ(e0), default design",
            "δ for ξ(e0) = ξmin + ξmax/2 [1/m²]", "δ for 10 % of ξmax [1/m²]",
            "δ for 1 % of ξmax [1/m²]"], rows)

# %% [markdown]
# With δ = 1 m⁻² the damping ratio never leaves ξmin + ξmax (to within 0.25 %) on any of the
# paper's steps: the "damping-variable" controller is then a classical SMC with ξ = ξmin + ξmax.
# The description of Section 3.1 (ξ ≈ ξmin at the start) holds only for δ ≳ 10/e0², from about
# 4·10³ m⁻² for the 50 mm step to 4·10⁵ m⁻² for the 5 mm step — or for δ = 1 with e in mm
# (δ = 10⁶ m⁻²). One δ cannot serve 5 mm and 50 mm steps alike: the error at which the damping
# switches over, e½ = 1/√δ, is fixed in metres.

# %% [markdown]
# ## 5.2 The ξmax sweep of Fig. 5 (ξmin = 0)
#
# The paper: "the settling time drops from 0.8 s to 0.3 s, with ξmax increasing from 0.5 to 1.
# Simultaneously, the overshoot is suppressed by about 20 %" (**paper**, simulation, step size
# not stated). Here on the 50 mm step, with the default design's other gains, once with the
# literal δ = 1 m⁻² and once with δ = 10⁶ m⁻² (δ = 1 with e in mm).

# %%
XI_MAX = (0.5, 0.65, 0.8, 0.9, 1.0)
SWEEP_STEP = 0.05
sweep, rows = {}, []
for delta_label, delta in (("δ = 1 m⁻²", 1.0), ("δ = 10⁶ m⁻²", 1e6)):
    for xm in XI_MAX:
        d = design.replace(dvsmc=DVSMCGains(omega_n=dv.omega_n, xi_min=0.0, xi_max=xm,
                                            delta=delta, epsilon=dv.epsilon, phi=dv.phi,
                                            reaching=dv.reaching, k_exp=dv.k_exp))
        res = simulate(model, "dvsmc", SWEEP_STEP, DURATION, d)
        m = res.metrics()
        sweep[delta_label, xm] = res
        rows.append([delta_label, xm, 1e3 * m.overshoot_m, m.overshoot_pct, m.settling_time_s,
                     m.settling_time_first_entry_s, m.rise_time_s])
show_table(["δ", "ξmax", "overshoot [mm]", "overshoot [%]", "settling, last [s]",
            "settling, first [s]", "rise 10–90 % [s]"], rows)

# %%
for delta_label in ("δ = 1 m⁻²", "δ = 10⁶ m⁻²"):
    lo, hi = sweep[delta_label, XI_MAX[0]].metrics(), sweep[delta_label, XI_MAX[-1]].metrics()
    print(f"{delta_label}: xi_max {XI_MAX[0]:g} -> {XI_MAX[-1]:g}: settling (last entry) "
          f"{fmt(lo.settling_time_s)} -> {fmt(hi.settling_time_s)} s, overshoot "
          f"{1e3 * lo.overshoot_m:.3g} -> {1e3 * hi.overshoot_m:.3g} mm "
          "(paper, Fig. 5: settling 0.8 -> 0.3 s, overshoot down by about 20 %)")

# %%
fig, axes = plt.subplots(1, 2, figsize=(14, 4.5), sharey=True)
for ax, delta_label in zip(axes, ("δ = 1 m⁻²", "δ = 10⁶ m⁻²"), strict=True):
    plots.plot_step_comparison({f"ξmax = {xm:g}": sweep[delta_label, xm] for xm in XI_MAX},
                               title=f"DV-SMC, ξmin = 0, {delta_label}, 50 mm step", ax=ax)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 5.3 Sensitivity to δ
#
# With the default design's ξmin and ξmax, δ swept over decades on the three steps. Below the
# switching threshold (δ·e0² ≲ 1) the response is that of a classical SMC with
# ξ = ξmin + ξmax; far above it, the damping stays at ξmin until the error is tiny.

# %%
deltas = [1.0, 1e3, 1e5, 1e7] if EHA_QUICK else [1.0, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8]
sens = {}
for s in STEPS_MM:
    for delta in deltas:
        d = design.replace(dvsmc=DVSMCGains(omega_n=dv.omega_n, xi_min=dv.xi_min,
                                            xi_max=dv.xi_max, delta=delta, epsilon=dv.epsilon,
                                            phi=dv.phi, reaching=dv.reaching, k_exp=dv.k_exp))
        sens[s, delta] = simulate(model, "dvsmc", 1e-3 * s, DURATION, d).metrics()
fig, axes = plt.subplots(1, 2, figsize=(13, 4))
for s in STEPS_MM:
    axes[0].semilogx(deltas, [1e3 * sens[s, d].overshoot_m for d in deltas], "o-",
                     label=f"{s} mm")
    axes[1].semilogx(deltas, [sens[s, d].settling_time_s for d in deltas], "o-", label=f"{s} mm")
for ax, ylabel in zip(axes, ("Overshoot [mm]", "Settling time, ±1 %, last entry [s]"),
                      strict=True):
    ax.axvline(dv.delta, color="k", linestyle="--", linewidth=0.8, label="default δ")
    ax.set_xlabel("δ [1/m²]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
fig.suptitle(f"DV-SMC sensitivity to δ (ξmin = {dv.xi_min:g}, ξmax = {dv.xi_max:g})")
fig.tight_layout()
plt.show()
show_table(["δ [1/m²]"] + [f"{s} mm: overshoot [mm] / settling [s]" for s in STEPS_MM],
           [[d] + [f"{1e3 * sens[s, d].overshoot_m:.3g} / {fmt(sens[s, d].settling_time_s)}"
                   for s in STEPS_MM] for d in deltas])

# %% [markdown]
# ## 5.4 A batch over δ × ξmax
#
# `simulate_batch` runs every combination in one compiled, threaded call (gain vectors in the
# order of `sim.graph.gain_names("dvsmc")`), here with ξmin = 0 as in the paper's Section 4.3,
# on the 15 mm step. One grid point is re-run with `simulate` to check the batch.

# %%
names = gain_names("dvsmc")
base = gain_vector(design, "dvsmc")
grid_delta = np.geomspace(1.0, 1e8, 5 if EHA_QUICK else 9)
grid_xi = np.array([0.5, 0.75, 1.0] if EHA_QUICK else [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2])
G = []
for delta in grid_delta:
    for xm in grid_xi:
        g = base.copy()
        g[names.index("xi_min")], g[names.index("xi_max")] = 0.0, xm
        g[names.index("delta")] = delta
        G.append(g)
G = np.array(G)
BATCH_STEP = 0.015
t, X, O = simulate_batch(model, "dvsmc", BATCH_STEP, DURATION, design, gains=G, raw=True)
print(f"{len(G)} runs, {len(t)} samples each")

over = np.full((len(grid_delta), len(grid_xi)), np.nan)
settle = np.full_like(over, np.nan)
for k in range(len(G)):
    i, j = divmod(k, len(grid_xi))
    x = X[k, :, 0]
    if not np.all(np.isfinite(x)):
        continue
    m = step_metrics(t, x, BATCH_STEP, 0.0, voltage=O[k, :, OUT["voltage"]])
    over[i, j], settle[i, j] = 1e3 * m.overshoot_m, m.settling_time_s

# the batch against a single run at one grid point
k = len(G) // 2
i, j = divmod(k, len(grid_xi))
d_k = design.replace(dvsmc=DVSMCGains(omega_n=dv.omega_n, xi_min=0.0, xi_max=float(grid_xi[j]),
                                      delta=float(grid_delta[i]), epsilon=dv.epsilon, phi=dv.phi,
                                      reaching=dv.reaching, k_exp=dv.k_exp))
single = simulate(model, "dvsmc", BATCH_STEP, DURATION, d_k)
gap = float(np.max(np.abs(single.x - X[k, : len(single), 0])))
print(f"batch vs single run at delta = {grid_delta[i]:.3g}, xi_max = {grid_xi[j]:g}: "
      f"max |dx| = {gap:.3g} m")
# Same compiled step function and inputs: identical up to threaded floating-point reordering.
assert gap < 1e-9

# %%
fig, axes = plt.subplots(1, 2, figsize=(14, 4.8))
for ax, data, label, cmap in ((axes[0], over, "Overshoot [mm]", "magma"),
                              (axes[1], settle, "Settling time, ±1 %, last entry [s]",
                               "viridis")):
    finite = np.where(np.isfinite(data), data, np.nan)
    im = ax.imshow(finite, origin="lower", aspect="auto", cmap=cmap,
                   extent=(-0.5, len(grid_xi) - 0.5, -0.5, len(grid_delta) - 0.5))
    for (i, j), v in np.ndenumerate(data):
        ax.text(j, i, fmt(float(v), 2), ha="center", va="center", fontsize="x-small",
                color="w" if np.isfinite(v) and v < np.nanmax(finite) * 0.6 else "k")
    ax.set_xticks(range(len(grid_xi)), [f"{v:g}" for v in grid_xi])
    ax.set_yticks(range(len(grid_delta)), [f"{v:.0e}" for v in grid_delta])
    ax.set_xlabel("ξmax [-]  (ξmin = 0)")
    ax.set_ylabel("δ [1/m²]")
    ax.set_title(f"DV-SMC, {1e3 * BATCH_STEP:g} mm step: {label}")
    fig.colorbar(im, ax=ax, label=label)
fig.tight_layout()
plt.show()

# %% [markdown]
# Reading the maps: along the bottom rows (δ·e0² ≪ 1) the columns are classical SMCs with
# ξ = ξmax, and ξmax trades overshoot against speed as for any second-order surface. Moving up
# (δ·e0² ≫ 1) the start of the step sees ξ ≈ 0 — an undamped surface — so the response is set
# by the reaching phase and by how late the damping returns; the overshoot/settling trade-off
# is then governed by δ as much as by ξmax. The number worth choosing is the error e½ = 1/√δ at
# which the damping is half-way, in the same unit as the steps the actuator has to make.

# %%
e_half = 1.0 / np.sqrt(grid_delta)
show_table(["δ [1/m²]", "e½ = 1/√δ [mm]", f"δ·e0² for the {1e3 * BATCH_STEP:g} mm step"],
           [[d, 1e3 * eh, d * BATCH_STEP**2] for d, eh in zip(grid_delta, e_half, strict=True)])

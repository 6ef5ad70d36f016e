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
# # 6 · Monte Carlo yield of the default design
#
# A design that meets its specs on the nominal model says little about a production line:
# the bulk modulus depends on entrained air, the leakage on wear and temperature, the moving
# mass and the load on the installation. This notebook asks the question of a robustness
# campaign: **what fraction of units, with those parameters scattered, meets the specs?**
#
# - the default design of `wang2021` (`design_for`, tuned from the model; the controller keeps
#   its model of the *nominal* plant while the plant varies, as on a production line);
# - DV-SMC, the paper's three steps (5, 15 and 50 % of the stroke: 5/15/50 mm);
# - specs: overshoot ≤ 1 % and settling (last entry into ±1 %) ≤ 0.8 s on every step (the
#   slowest DV-SMC settling of the paper's Fig. 9 is 0.72 s; 0.8 s leaves 10 % margin);
# - runs on a Dask `LocalCluster` (`eha_design.sweep.run_sweep`); the same sweep runs on a
#   real cluster with `scheduler="tcp://..."` or `eha-design sweep --scheduler`.
#
# Then: the yield with its confidence interval, which parameters drive the failures
# (Spearman rank correlation), the distributions of the metrics, and a design grid showing
# where the yield is high.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np
from distributed import Client
from IPython.display import Markdown, display

from eha_design.model.params import load_model
from eha_design.study.report import markdown_table
from eha_design.sweep import (
    SweepSpec,
    binomial_interval,
    close_cluster,
    local_cluster,
    parse_distribution,
    parse_grid_axis,
    parse_scenario,
    parse_spec,
    run_sweep,
)

EHA_QUICK = os.environ.get("EHA_QUICK") == "1"
RUNS = 60 if EHA_QUICK else 2000          # plant samples of the Monte Carlo
GRID_RUNS = 8 if EHA_QUICK else 200       # plant samples per design-grid point
model = load_model("wang2021")


def show_table(header, rows, digits=4):
    """Render a Markdown table (numbers to ``digits`` significant digits)."""
    display(Markdown(markdown_table(header, rows, digits)))


# %% [markdown]
# ## The scatter
#
# Stated distributions (SI units), each a plausible production spread rather than a measured
# one: change them to your data. The log-normal keeps the bulk modulus positive (σ = 0.3 of
# its logarithm: a factor 1.35 either way for one standard deviation).

# %%
PARAMETERS = {
    "cylinder.bulk_modulus": f"lognormal:{model.cylinder.bulk_modulus:g}:0.3",
    "cylinder.leakage": "pct:30",
    "load.mass": "pct:20",
    "load.force": f"uniform:{0.4 * model.load.force:g}:{1.6 * model.load.force:g}",
    "motor.resistance": "pct:10",
}
spec = SweepSpec(
    model, None, controller="dvsmc", runs=RUNS, seed=2026,
    parameters=tuple(parse_distribution(k, v) for k, v in PARAMETERS.items()),
    scenarios=tuple(parse_scenario(f"step:{f}") for f in (0.05, 0.15, 0.5)),
    specs=(parse_spec("overshoot_pct<=1"), parse_spec("settling_time_s<=0.8")))
show_table(["parameter", "nominal", "distribution"],
           [[k, model.value(k), v] for k, v in PARAMETERS.items()])

# %% [markdown]
# ## The sweep on a local Dask cluster

# %%
cluster = local_cluster(2)  # the LocalCluster run_sweep starts by default, of 2 workers
client = Client(cluster)
res = run_sweep(spec, client=client)
print(f"{len(res)} plant samples x {len(spec.scenarios)} steps on {res.workers} workers "
      f"in {res.wall_s:.1f} s")

# %% [markdown]
# ## Yield

# %%
cp = res.yield_(method="clopper-pearson")
wi = res.yield_(method="wilson")
checks = res.spec_pass()
show_table(["check", "pass rate [%]"], [[k, 100 * v.mean()] for k, v in checks.items()])
show_table(["yield", "estimate [%]", "95 % CI low [%]", "95 % CI high [%]"],
           [["Clopper-Pearson (exact)", 100 * cp.estimate, 100 * cp.low, 100 * cp.high],
            ["Wilson score", 100 * wi.estimate, 100 * wi.low, 100 * wi.high]])

# %% [markdown]
# The Clopper-Pearson interval is exact (never below the stated coverage), hence a little
# wider than Wilson's. How many runs a yield claim needs: with no failure in n runs the
# upper bound of the failure rate is 1 − 0.025^(1/n) (≈ 3.7/n):

# %%
show_table(["runs without failure", "failure rate < [%] (95 % CP upper bound)"],
           [[n, 100 * (1 - binomial_interval(n, n).low)] for n in (100, 1000, 10000)])

# %% [markdown]
# ## What drives the failures

# %%
drivers = res.drivers()
show_table(["parameter", "Spearman ρ with failing", "p-value"],
           [[d.parameter, d.rho, d.p_value] for d in drivers])
worst = [d for d in drivers if np.isfinite(d.rho)]
if worst:
    top = worst[0].parameter
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    st = res.metric("settling_time_s", "step:0.05")
    ax.scatter(res.columns[top], st, c=np.where(res.passed, "C0", "C3"), s=10)
    ax.axhline(0.8, color="C3", ls="--", lw=1)
    ax.set_xlabel(top)
    ax.set_ylabel("settling time, 5 % step [s]")
    ax.set_title(f"the strongest driver: {top} (red: failed)")
    fig.tight_layout()
    plt.show()
else:
    print("no run failed: no driver to rank")

# %% [markdown]
# ## Distributions of the metrics

# %%
for sc in spec.scenarios:
    fig = res.plot_histogram("settling_time_s", sc.name)
    plt.show()
fig = res.plot_histogram("overshoot_pct", "step:0.5")
plt.show()

# %% [markdown]
# ## Where the yield is high: a design grid
#
# The same scatter, fewer samples per point, over the surface bandwidth ωn and the DV
# sensitivity δ of the default design (δ spans two decades around the default 1/(0.1·stroke)²).

# %%
d0 = spec.design.dvsmc
grid_spec = SweepSpec(
    model, spec.design, runs=GRID_RUNS, seed=2026, parameters=spec.parameters,
    scenarios=spec.scenarios, specs=spec.specs,
    grid=(parse_grid_axis("dvsmc.omega_n", [0.75 * d0.omega_n, d0.omega_n,
                                            1.25 * d0.omega_n]),
          parse_grid_axis("dvsmc.delta", f"log:{d0.delta / 10:g}:{d0.delta * 10:g}:3")))
grid = run_sweep(grid_spec, client=client)
fig = grid.plot_heatmap("yield")
plt.show()
ys = grid.design_yields()
show_table(["omega_n [rad/s]", "delta [1/m^2]", "yield [%]", "95 % CI [%]"],
           [[p["dvsmc.omega_n"], p["dvsmc.delta"], 100 * y.estimate,
             f"{100 * y.low:.0f}-{100 * y.high:.0f}"] for p, y in zip(grid.grid_points, ys,
                                                                      strict=True)])

# %%
close_cluster(client)  # heartbeats stopped first: no shutdown noise from the workers
best = int(np.argmax([y.estimate for y in ys]))
display(Markdown(
    f"**Findings (computed above).** The default design meets both specs on "
    f"{100 * cp.estimate:.1f} % of the sampled units (95 % CI {100 * cp.low:.1f}–"
    f"{100 * cp.high:.1f} %, Clopper-Pearson, {len(res)} samples)"
    + (f"; the strongest driver of failures is `{worst[0].parameter}` (Spearman ρ = "
       f"{worst[0].rho:+.2f})" if worst else "")
    + f". On the grid, the highest yield is {100 * ys[best].estimate:.0f} % at "
    f"{grid.grid_points[best]} ({GRID_RUNS} samples per point)."))

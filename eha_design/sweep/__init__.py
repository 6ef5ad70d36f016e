"""Monte Carlo and design-grid sweeps of the closed loop, run on Dask.

A sweep answers "what fraction of production units meets the specs?" and "where in the gain
space is the design safe?": ``runs`` plant samples (:class:`~eha_design.sweep.spec.Distribution`
per parameter) at every point of a design grid, each on every scenario (stroke-relative steps,
sines, load steps), judged against specs (``overshoot_pct<=1``). The per-run metrics come back
as a table (CSV or Parquet), with the yield and its confidence interval, the parameters that
drive failures (Spearman rank correlation), histograms and heat maps.

- :mod:`eha_design.sweep.spec`: distributions, grid, scenarios, specs, sampling
  (:func:`sample_models` is the sampling for a robust optimisation too);
- :mod:`eha_design.sweep.run`: :func:`run_sweep` on ``dask.distributed`` and
  :class:`SweepResult`;
- :mod:`eha_design.sweep.stats`: binomial confidence intervals, rank correlations.

Examples
--------
>>> from eha_design import load_model
>>> from eha_design.sweep import SweepSpec, parse_distribution, parse_spec, run_sweep
>>> model = load_model("wang2021")
>>> spec = SweepSpec(model, None, runs=8, seed=1,
...                  parameters=(parse_distribution("load.mass", "pct:10"),),
...                  specs=(parse_spec("overshoot_pct<=1"),))  # doctest: +SKIP
>>> run_sweep(spec).yield_()  # doctest: +SKIP
"""

from .run import (
    CLUSTER_CONFIG,
    METRICS,
    SweepResult,
    close_cluster,
    default_duration,
    local_cluster,
    run_chunk,
    run_sweep,
)
from .spec import (
    Distribution,
    GridAxis,
    Scenario,
    Spec,
    SweepSpec,
    apply_grid_point,
    load_sweep,
    parse_distribution,
    parse_grid_axis,
    parse_scenario,
    parse_spec,
    sample_index_rng,
    sample_models,
    sample_values,
)
from .stats import Driver, YieldEstimate, binomial_interval, rank_drivers

__all__ = ["CLUSTER_CONFIG", "METRICS", "Distribution", "Driver", "GridAxis", "Scenario", "Spec",
           "SweepResult", "SweepSpec", "YieldEstimate", "apply_grid_point", "binomial_interval",
           "close_cluster", "default_duration", "load_sweep", "local_cluster", "parse_distribution",
           "parse_grid_axis", "parse_scenario", "parse_spec", "rank_drivers", "run_chunk",
           "run_sweep", "sample_index_rng", "sample_models", "sample_values"]

"""Gain optimisation with CasADi and IPOPT through the closed-loop graph (issues 7 and 11).

Two laws, one cost (default: steps of 5, 15 and 50 % of the model's stroke under its load, each
over a horizon from its time scales; ITAE + overshoot), gradients from CasADi's automatic
differentiation through the rolled closed-loop simulation graph:

- the **cascade law** (the default design's, ``law = "cascade"``,
  :mod:`~eha_design.optimise.cascade`): its surface and reaching gains and the move penalty
  lambda by IPOPT with the Kalman filter held, then the Kalman disturbance rate on a grid;
  constrained by the current and pressure limits and by the linear sampled loop's sensitivity
  peaks (no worse than the start design, nor than the closed-loop check's limits);
- the **paper's laws** with the ESO (``law = "continuous"`` / ``"sampled"``, from
  :func:`eha_design.tuning.defaults.paper_design`): ``omega_n, xi_min, xi_max, delta,
  epsilon, phi`` and the observer bandwidth ``omega0``, subject to the voltage, current and
  pressure limits, the design's Hurwitz and sampling conditions and per-gain bounds
  (optionally over a robust plant set, or with a sinusoidal tracking scenario).

Either result is re-simulated on the true loop, re-checked over three horizons and by the
design checks, and reported failed (never written) unless it passes and beats the start.

- :mod:`~eha_design.optimise.config`: the ``[optimise]`` TOML section (:class:`OptimiseConfig`);
- :mod:`~eha_design.optimise.scenarios`: step sizes, horizon and NLP substeps from the model;
- :mod:`~eha_design.optimise.problem`: the paper laws' NLP (:class:`Problem`: scaled
  variables, cost, constraints);
- :mod:`~eha_design.optimise.cascade`: the cascade law's NLP and its two-stage optimisation;
- :mod:`~eha_design.optimise.compile`: compiled IPOPT solver and evaluation functions;
- :mod:`~eha_design.optimise.solve`: :func:`optimise` (dispatch by law; multistart IPOPT,
  true-loop verification and re-check over three horizons), :func:`run_baseline`
  (derivative-free), :func:`resimulate`, :func:`recheck`.

Examples
--------
>>> from eha_design.optimise import OptimiseConfig
>>> OptimiseConfig().variables
('omega_n', 'xi_min', 'xi_max', 'delta', 'epsilon', 'phi', 'move_weight')
>>> OptimiseConfig(law="continuous").variables
('omega_n', 'xi_min', 'xi_max', 'delta', 'epsilon', 'phi', 'omega0')
"""

from .config import OptimiseConfig, config_for, config_from_dict, load_config
from .problem import Problem
from .solve import (
    OptimisationResult,
    optimise,
    prepare_problem,
    recheck,
    resimulate,
    run_baseline,
    run_starts,
)

__all__ = ["OptimisationResult", "OptimiseConfig", "Problem", "config_for", "config_from_dict",
           "load_config", "optimise", "prepare_problem", "recheck", "resimulate",
           "run_baseline", "run_starts"]

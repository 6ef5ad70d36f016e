"""Gain optimisation of DV-SMC (or SMC) and the ESO with CasADi and IPOPT (issue 7).

Choose ``omega_n, xi_min, xi_max, delta, epsilon, phi`` and the observer bandwidth ``omega0``
to minimise a stated cost over a scenario set (default: steps of 5, 15 and 50 % of the model's
stroke under its load, each over a horizon from its time scales; optionally sinusoidal
tracking), subject to the voltage, current and pressure
limits, the design's Hurwitz and sampling conditions and per-gain bounds; gradients come from
CasADi's automatic differentiation through the closed-loop simulation graph.

- :mod:`~eha_design.optimise.config`: the ``[optimise]`` TOML section (:class:`OptimiseConfig`);
- :mod:`~eha_design.optimise.scenarios`: step sizes, horizon and NLP substeps from the model;
- :mod:`~eha_design.optimise.problem`: the NLP (:class:`Problem`: scaled variables, cost,
  constraints);
- :mod:`~eha_design.optimise.compile`: compiled IPOPT solver and evaluation functions;
- :mod:`~eha_design.optimise.solve`: :func:`optimise` (multistart IPOPT, true-loop
  verification and re-check over three horizons), :func:`run_baseline` (derivative-free),
  :func:`resimulate`, :func:`recheck`.

Examples
--------
>>> from eha_design.optimise import OptimiseConfig
>>> OptimiseConfig().variables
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

"""The closed-loop simulation and its results.

- :mod:`~eha_design.sim.references`: reference, load and voltage profiles with analytic
  derivatives;
- :mod:`~eha_design.sim.graph`: one controller sample of the closed loop as one CasADi function
  (``build_step``), its state/output layout and the reference-integrator halves;
- :mod:`~eha_design.sim.engine`: rolling it over a horizon (compiled C, CasADi VM, SciPy
  reference), batches, and ``rollout_function`` for gradients;
- :mod:`~eha_design.sim.run`: :func:`~eha_design.sim.run.simulate` and
  :func:`~eha_design.sim.run.simulate_batch`, the user-facing entry points, and
  :func:`~eha_design.sim.run.substeps_for`, the RK4 substep rule (fastest continuous mode)
  that simulation and optimisation share;
- :mod:`~eha_design.sim.results`: :class:`~eha_design.sim.results.SimResult` (named arrays,
  CSV/JSON, ``.plot()``);
- :mod:`~eha_design.sim.metrics`: overshoot, settling time, tracking errors, effort;
- :mod:`~eha_design.sim.plots`: every figure (the only module that imports matplotlib).
"""

__all__: list[str] = []

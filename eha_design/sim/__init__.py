"""The closed-loop simulation engine behind :func:`eha_design.simulate.simulate`.

- :mod:`eha_design.sim.references`: reference, load and voltage profiles with analytic
  derivatives;
- :mod:`eha_design.sim.graph`: one controller sample of the closed loop as one CasADi function
  (``build_step``), its state/output layout and the reference-integrator halves;
- :mod:`eha_design.sim.engine`: rolling it over a horizon (compiled C, CasADi VM, SciPy
  reference), batches, and ``rollout_function`` for gradients.
"""

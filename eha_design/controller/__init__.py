"""The controller: gains and designs, sliding surfaces and laws, observers.

- :mod:`~eha_design.controller.design`: the gains of every loop as frozen dataclasses (TOML);
- :mod:`~eha_design.controller.laws`: sliding surfaces, reaching laws, SMC / DV-SMC derived
  symbolically (continuous, sampled-data and as printed);
- :mod:`~eha_design.controller.observer`: the extended state observer (continuous, discrete);
- :mod:`~eha_design.controller.cascade_law`: the sampled-data SMC / DV-SMC on the discrete
  model of the whole cascade, with its Kalman filter (the default designs' law);
- :mod:`~eha_design.controller.numeric`: what the simulator needs of the laws without SymPy
  (gain order, reduced-model coefficients, the cascade law's data layout; re-exported by
  ``laws`` and ``cascade_law``);
- :mod:`~eha_design.controller.zoh`: zero-order-hold discretisation used by the sampled-data
  law and the discrete observer.
"""

__all__: list[str] = []

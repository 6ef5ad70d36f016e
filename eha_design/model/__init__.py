"""The plant: physical parameters, the symbolic model and what follows from it.

- :mod:`~eha_design.model.params`: frozen, validated parameter dataclasses; loading model files
  (the shipped ones are package data in ``eha_design/model/files/``);
- :mod:`~eha_design.model.symbolic`: the SymPy → CasADi bridge every numeric function is built
  with;
- :mod:`~eha_design.model.plant`: the SymPy 5-state model and its reduction to third order;
- :mod:`~eha_design.model.drive`: the drive the outer controller commands (speed and current PI
  loops with anti-windup, the feedback filter), built into the simulation graph and, linearised,
  into the cascade law's model;
- :mod:`~eha_design.model.numeric`: what the simulator needs of the plant without SymPy
  (parameter order, state names, parameter vector, equilibrium; re-exported by ``plant``);
- :mod:`~eha_design.model.derived`: derived quantities (natural frequencies, time scales) and
  plausibility findings.
"""

__all__: list[str] = []

"""Code generation: the laws and the observer as Python callables and C99, and compiled C.

- :mod:`~eha_design.codegen.export`: Python callables, C source, manifest and test vectors;
- :mod:`~eha_design.codegen.cascade`: the cascade law's controller step (CasADi-generated C);
- :mod:`~eha_design.codegen.compile`: generated C compiled into shared libraries, once, in a
  cache verified before loading (used by the simulation engine and the optimiser).
"""

__all__: list[str] = []

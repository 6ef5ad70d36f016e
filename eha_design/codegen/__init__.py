"""Code generation: the laws and the observer as Python callables and C99.

- :mod:`~eha_design.codegen.export`: Python callables, C source, manifest and test vectors.
- :mod:`~eha_design.codegen.cascade`: the cascade law's controller step (CasADi-generated C).
"""

__all__: list[str] = []

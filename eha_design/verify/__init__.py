"""Proofs and checks of a design, and of the paper's printed equations.

- :mod:`~eha_design.verify.stability`: Routh–Hurwitz (any degree, zero pivots handled);
- :mod:`~eha_design.verify.lyapunov`: the Lyapunov derivative and the reaching-gain bound;
- :mod:`~eha_design.verify.checks`: every check of a design on a model, as named results;
- :mod:`~eha_design.verify.errata`: the paper's printed equations against the derivation.
"""

__all__: list[str] = []

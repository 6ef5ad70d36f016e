"""The paper study: ``eha-design reproduce`` and the report it writes.

- :mod:`~eha_design.study.reproduction`: the study itself (runs, verdicts, results.json,
  figures);
- :mod:`~eha_design.study.report`: the report document model (Markdown and HTML).

``eha_design.study`` was one module in 0.1.0; its names (``reproduce``, ``PAPER``, ``STEPS``,
...) are still reached here, lazily, for one release (until 0.2): import them from
:mod:`eha_design.study.reproduction`.
"""

import importlib

__all__ = ["reproduce"]


def __getattr__(name: str):
    """Names of the 0.1.0 module ``eha_design.study``, loaded on first use (matplotlib, CasADi)."""
    if name.startswith("__"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    reproduction = importlib.import_module(f"{__name__}.reproduction")
    try:
        return getattr(reproduction, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None

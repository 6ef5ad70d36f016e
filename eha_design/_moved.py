"""Import paths of 0.1.0 that moved into subpackages, kept working for one release (until 0.2).

``import eha_design.laws`` (or ``from eha_design.laws import dvsmc_law``) gives the module
:mod:`eha_design.controller.laws` itself: one module object under both names in
``sys.modules``, so an attribute set through one name is seen through the other. The aliases
are resolved by a finder placed last on ``sys.meta_path`` (a real file always wins), which is
what lets the moved files keep their history: no stub is left at the old place.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__all__ = ["MOVED", "install"]

#: Old module path -> new module path.
MOVED = {
    f"eha_design.{old}": f"eha_design.{new}"
    for old, new in {
        "params": "model.params",
        "symbolic": "model.symbolic",
        "plant": "model.plant",
        "derived": "model.derived",
        "design": "controller.design",
        "laws": "controller.laws",
        "observer": "controller.observer",
        "zoh": "controller.zoh",
        "stability": "verify.stability",
        "lyapunov": "verify.lyapunov",
        "checks": "verify.checks",
        "errata": "verify.errata",
        "export": "codegen.export",
        "simulate": "sim.run",
        "results": "sim.results",
        "metrics": "sim.metrics",
        "plots": "sim.plots",
        "report": "study.report",
    }.items()
}


class _AliasLoader(importlib.abc.Loader):
    """Loads an old path as the already-importable module at its new path."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec):
        return importlib.import_module(self.target)

    def exec_module(self, module) -> None:
        """Nothing to run: the new module has been executed by :meth:`create_module`."""


class _MovedFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths in :data:`MOVED`."""

    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, _AliasLoader(new))


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (called by ``eha_design/__init__.py``)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())

"""Import paths of 0.1.0 that moved into subpackages, kept working for one release (until 0.2).

``import eha_design.laws`` (or ``from eha_design.laws import dvsmc_law``) gives the module
:mod:`eha_design.controller.laws` itself: one module object under both names in
``sys.modules``, so an attribute set through one name is seen through the other (except for
the modules in :data:`MOVED_NAMES` and :data:`CALLABLE`, which forward to theirs). The aliases
are resolved by a finder placed last on ``sys.meta_path`` (a real file always wins), which is
what lets the moved files keep their history: no stub is left at the old place.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types

__all__ = ["CALLABLE", "MOVED", "MOVED_NAMES", "install"]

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

#: Names that left an old module for a place that module may not import (it would close an
#: import cycle): old module path -> {name: new module path}. The old path then gets a module
#: of its own that forwards every other name to the new module.
MOVED_NAMES = {
    "eha_design.design": {"design_for": "eha_design.tuning.resolve"},
}

#: Old module paths that share their name with a function the package exports
#: (``eha_design.simulate``): old path -> that function's name in the new module. Importing
#: the old path binds it on the package, so it gets a forwarding module that can also be
#: called as the function; ``eha_design.simulate(...)`` works whichever one is bound.
CALLABLE = {
    "eha_design.simulate": "simulate",
}


class _Forward(types.ModuleType):
    """An old module path as a module of its own: its names are looked up in the new module
    (or where :data:`MOVED_NAMES` says), and it is callable if :data:`CALLABLE` names it."""

    def __init__(self, name: str, new, names: dict[str, str], call: str | None) -> None:
        super().__init__(name, new.__doc__)
        self.__dict__.update(_new=new, _names=names, _call=call,
                             __all__=[*getattr(new, "__all__", []), *names])

    def __getattr__(self, name: str):
        source = self._names.get(name)
        return getattr(self._new if source is None else importlib.import_module(source), name)

    def __dir__(self):
        return sorted({*dir(self._new), *self._names})

    def __call__(self, *args, **kwargs):
        if self._call is None:
            raise TypeError(f"module {self.__name__!r} is not callable")
        return getattr(self._new, self._call)(*args, **kwargs)


class _AliasLoader(importlib.abc.Loader):
    """Loads an old path as the already-importable module at its new path."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec):
        new = importlib.import_module(self.target)
        if spec.name not in MOVED_NAMES and spec.name not in CALLABLE:
            return new
        return _Forward(spec.name, new, MOVED_NAMES.get(spec.name, {}), CALLABLE.get(spec.name))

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

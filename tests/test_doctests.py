"""Every docstring example in the package runs and prints what it shows (the examples are the
documentation's promises; a stale one is a wrong document)."""

import doctest
import importlib
import pkgutil

import pytest

import eha_design

#: Modules not imported here: the console entry point runs the command line on import.
SKIP = {"eha_design.__main__"}
MODULES = sorted(m.name for m in pkgutil.walk_packages(eha_design.__path__, "eha_design.")
                 if m.name not in SKIP)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             verbose=False, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_the_examples_exist():
    # the parametrisation above found the package's modules and their examples
    finder = doctest.DocTestFinder()
    n = sum(len(t.examples) for name in MODULES
            for t in finder.find(importlib.import_module(name)))
    assert len(MODULES) > 50 and n > 100

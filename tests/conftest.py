"""Shared fixtures: the paper's model (as corrected and as printed), and a check that no test
(and no code it calls) leaves process-wide state changed, after python-control's conftest.py.
"""

import os
import sys
import warnings

import numpy as np
import pytest

from eha_design.model.params import load_model


def _blanket_filters() -> list:
    """The warning filters on a built-in category for every message and module: what a
    ``warnings.simplefilter`` leaves (libraries add narrower ones when first imported)."""
    return [f for f in warnings.filters if f[1] is None and f[3] is None
            and getattr(f[2], "__module__", None) == "builtins"]


def _global_state() -> dict:
    """What a library call must leave as it found it."""
    return {
        "cwd": os.getcwd(),
        "environment": {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"},
        "warning filters": _blanket_filters(),
        "numpy errstate": np.geterr(),
        "numpy print options": np.get_printoptions(),
        "import finders": [type(f).__name__ for f in sys.meta_path],
    }


@pytest.fixture(autouse=True)
def global_state_unchanged():
    """Fail a test after which the working folder, the environment, the blanket warning
    filters, the numpy error or print settings or the import finders differ (e.g. an
    ``os.chdir``, a ``warnings.simplefilter`` outside ``catch_warnings``)."""
    before = _global_state()
    yield
    after = _global_state()
    changed = [k for k in before if before[k] != after[k]]
    detail = {k: (before[k], after[k]) for k in changed if k != "environment"}
    if "environment" in changed:
        keys = set(before["environment"]) | set(after["environment"])
        detail["environment"] = {k: (before["environment"].get(k), after["environment"].get(k))
                                 for k in keys
                                 if before["environment"].get(k) != after["environment"].get(k)}
    assert not changed, f"global state changed by the test: {detail}"


@pytest.fixture(scope="session")
def model():
    """The shipped default model, eha_design/model/files/wang2021.toml."""
    return load_model("wang2021")


@pytest.fixture(scope="session")
def model_as_printed():
    """Table 1 exactly as printed (Ks = 8e8 N/m)."""
    return load_model("wang2021_as_printed")

"""Shared fixtures: the paper's model (as corrected and as printed)."""

import pytest

from eha_design.params import load_model


@pytest.fixture(scope="session")
def model():
    """The shipped default model, models/wang2021.toml."""
    return load_model("wang2021")


@pytest.fixture(scope="session")
def model_as_printed():
    """Table 1 exactly as printed (Ks = 8e8 N/m)."""
    return load_model("wang2021_as_printed")

"""The package version (one definition, read by ``eha_design.__version__`` and the exporters)."""

__all__ = ["__version__"]
__version__ = "0.1.0"

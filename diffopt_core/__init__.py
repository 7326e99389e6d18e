"""DiffOpt core: global human motion from a moving camera. Pure PyTorch/NumPy; no web, no database."""

__version__ = "0.1.0"

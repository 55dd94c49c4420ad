"""The pure-Python/numpy twin of the Rust core: same names, same answers (see _cfcore.pyi)."""

BACKEND = "python"
__version__ = "0.1.0"

"""cfvision: vision-based autonomous flight and landing for the Crazyflie."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cfvision")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0"

__all__ = ["__version__"]

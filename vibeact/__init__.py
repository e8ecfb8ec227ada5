"""vibeact: vibration to actions for contact-rich dexterous manipulation (LeRobot ecosystem)."""

from importlib import metadata as _metadata

try:
    __version__: str = _metadata.version("vibeact")
except _metadata.PackageNotFoundError:  # a bare checkout on the path, never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]

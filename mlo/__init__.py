"""Model-based classification of mine-like objects (MLOs) in sidescan sonar.

The per-view science: reading legs, preprocessing, detection, extraction,
shadow simulation, matching, classification and Dempster-Shafer evidence.
Submodules are imported on demand; importing :mod:`mlo` itself is cheap.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mlo")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

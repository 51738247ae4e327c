"""The package's exception hierarchy.

Every error raised on bad input derives from :class:`MLOError` and names the
file (when there is one) and the problem, so that a batch can report it per leg
and go on with the others.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "ConfigError",
    "LegValidationError",
    "MLOError",
    "MLOWarning",
    "NavigationError",
    "NavigationRepairWarning",
    "SonarDataError",
    "SonarDataWarning",
    "XTFFileNotFoundError",
    "XTFFormatError",
]


class MLOError(Exception):
    """Base class of every error this package raises on bad input.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str or Path, optional
        The file the problem is in; it is prefixed to the message.
    """

    def __init__(self, message: str, *, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.problem = message
        full = message if path is None else f"{path}: {message}"
        super().__init__(full)


class XTFFormatError(MLOError):
    """The file is not XTF, is truncated, or its headers are inconsistent."""


class XTFFileNotFoundError(XTFFormatError, FileNotFoundError):
    """The XTF file does not exist (also a :class:`FileNotFoundError`)."""


class SonarDataError(MLOError):
    """The file has no usable sonar data (no sidescan channels, NaN or inf samples, empty)."""


class NavigationError(MLOError):
    """The leg has no usable navigation, or its coordinates cannot be interpreted."""


class LegValidationError(MLOError):
    """A dataset does not conform to the Leg data model (see :mod:`mlo.leg`).

    Attributes
    ----------
    problems : list of str
        Every problem found, not only the first.
    """

    def __init__(self, problems: list[str], *, path: str | Path | None = None) -> None:
        self.problems = list(problems)
        message = "not a valid Leg: " + "; ".join(self.problems)
        super().__init__(message, path=path)


class ConfigError(MLOError):
    """A configuration value is missing, of the wrong type or out of range."""


class MLOWarning(UserWarning):
    """Base class of the package's warnings about input it repaired."""


class NavigationRepairWarning(MLOWarning):
    """Some pings had missing navigation that was interpolated or dropped."""


class SonarDataWarning(MLOWarning):
    """Some samples were not finite and were kept as NaN (``nonfinite="mask"``)."""

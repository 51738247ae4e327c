"""Reading and writing sidescan files: sonar files in (by format), XTF legs out.

- :func:`open_leg` : a sonar file as a Leg, with the reader of its format (by suffix).
- :data:`READERS` : the table of readers by format (:class:`Reader`); one entry per format.
- :func:`open_xtf` : an XTF file as a Leg (intensity read lazily in ping blocks).
- :func:`write_xtf` : a Leg as an XTF file (written with pyxtf's packet structures).
"""

from __future__ import annotations

from mlo.io.registry import READERS, Reader, UnknownFormatError, open_leg, reader_for, suffixes
from mlo.io.xtf import (
    NavigationRepairWarning,
    SonarDataWarning,
    XTFFileNotFoundError,
    index_xtf,
    open_xtf,
)
from mlo.io.xtf_write import write_xtf

__all__ = [
    "READERS",
    "NavigationRepairWarning",
    "Reader",
    "SonarDataWarning",
    "UnknownFormatError",
    "XTFFileNotFoundError",
    "index_xtf",
    "open_leg",
    "open_xtf",
    "reader_for",
    "suffixes",
    "write_xtf",
]

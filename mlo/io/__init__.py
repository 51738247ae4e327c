"""Reading and writing sidescan files: XTF legs in, XTF legs out.

- :func:`open_xtf` : an XTF file as a Leg (intensity read lazily in ping blocks).
- :func:`write_xtf` : a Leg as an XTF file (written with pyxtf's packet structures).
"""

from __future__ import annotations

from mlo.io.xtf import (
    NavigationRepairWarning,
    SonarDataWarning,
    XTFFileNotFoundError,
    index_xtf,
    open_xtf,
)
from mlo.io.xtf_write import write_xtf

__all__ = [
    "NavigationRepairWarning",
    "SonarDataWarning",
    "XTFFileNotFoundError",
    "index_xtf",
    "open_xtf",
    "write_xtf",
]

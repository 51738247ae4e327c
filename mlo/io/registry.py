"""The table of sonar readers by format, and :func:`open_leg`, which dispatches on it.

One entry per file format (like echopype's ``SONAR_MODELS``): its name, the file
suffixes it reads (matched case-insensitively) and the function that opens such a
file as a Leg (:mod:`mlo.leg`). Every command and the survey graph open legs
through :func:`open_leg`, and :func:`pipeline.graph.expand_inputs` finds legs in
folders by the suffixes of this table, so adding a format is one entry here (and
its reader's tests), never a new branch elsewhere.

A reader's ``open`` takes the path and keyword arguments: at least ``leg_id``
(default: the file stem) and the ``[io]`` keys of the pipeline's configuration
(``block_pings``, ``nonfinite``, ``max_leg_bytes``; see
:class:`pipeline.config.IOConfig`); it returns a validated Leg whose intensity is
read lazily, and records its warnings in ``attrs["open_warnings"]``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import xarray as xr

from mlo.errors import MLOError
from mlo.io.xtf import open_xtf

__all__ = ["READERS", "Reader", "UnknownFormatError", "open_leg", "reader_for", "suffixes"]


class UnknownFormatError(MLOError):
    """The file's suffix names no format of :data:`READERS` (the message lists them)."""


@dataclass(frozen=True)
class Reader:
    """One sonar file format that :func:`open_leg` reads.

    Attributes
    ----------
    name : str
        Short name of the format (the key in :data:`READERS`).
    suffixes : tuple of str
        File suffixes of the format, lower case with the dot (``".xtf"``).
    open : callable
        ``open(path, *, leg_id=None, block_pings, nonfinite, max_leg_bytes, ...) -> Leg``.
    description : str
        One line for listings and messages.
    """

    name: str
    suffixes: tuple[str, ...]
    open: Callable[..., xr.Dataset]
    description: str

    def __post_init__(self) -> None:
        bad = [s for s in self.suffixes if not (s.startswith(".") and s == s.lower())]
        if not self.suffixes or bad:
            msg = f"reader {self.name!r}: suffixes must be lower case and start with '.', got {bad}"
            raise ValueError(msg)


#: Format name -> :class:`Reader` (read-only).
READERS: Mapping[str, Reader] = MappingProxyType(
    {
        "xtf": Reader(
            name="xtf",
            suffixes=(".xtf",),
            open=open_xtf,
            description="eXtended Triton Format sidescan (mlo.io.open_xtf)",
        ),
    }
)


def suffixes() -> tuple[str, ...]:
    """Every file suffix a reader of :data:`READERS` reads, in table order (lower case)."""
    return tuple(s for reader in READERS.values() for s in reader.suffixes)


def _known() -> str:
    return ", ".join(f"{r.name} ({', '.join(r.suffixes)})" for r in READERS.values())


def reader_for(path: str | os.PathLike) -> Reader:
    """The reader of ``path``'s format, by its suffix (case-insensitive).

    Raises
    ------
    UnknownFormatError
        The suffix is none of :data:`READERS`'; the message names the file and lists
        the known formats.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    for reader in READERS.values():
        if suffix in reader.suffixes:
            return reader
    what = f"suffix {path.suffix!r}" if path.suffix else "no suffix"
    msg = f"unknown sonar file format ({what}); known formats: {_known()}"
    raise UnknownFormatError(msg, path=path)


def open_leg(path: str | os.PathLike, **kw: Any) -> xr.Dataset:
    """Open a sonar file as a Leg with the reader of its format (:data:`READERS`).

    Parameters
    ----------
    path : str or path-like
        The file; its suffix (case-insensitive) chooses the reader.
    **kw
        Keyword arguments of the reader's ``open`` (for XTF: :func:`mlo.io.open_xtf`).

    Returns
    -------
    xarray.Dataset
        A Leg (see :mod:`mlo.leg`) with lazily read intensity.

    Raises
    ------
    UnknownFormatError
        No reader reads files with this suffix.
    MLOError
        Whatever the reader refuses (missing, truncated or foreign file, no
        navigation, ...), naming the file.

    Examples
    --------
    >>> import dataclasses, tempfile
    >>> from pathlib import Path
    >>> from mlo.io import open_leg
    >>> from mlo.sim.simulate import simulate_survey, survey_spec
    >>> spec = dataclasses.replace(
    ...     survey_spec(legs=1, objects=1), line_length_m=20.0, object_area_m=(6.0, 6.0)
    ... )
    >>> survey = simulate_survey(spec, Path(tempfile.mkdtemp()))
    >>> leg = open_leg(survey.paths[0])
    >>> leg.attrs["leg_id"], dict(leg.sizes)
    ('leg_00', {'side': 2, 'ping': 152, 'sample': 1000})
    >>> from mlo.io import UnknownFormatError
    >>> try:
    ...     open_leg(survey.paths[0].with_suffix(".jsf"))
    ... except UnknownFormatError as exc:
    ...     print(exc.problem)
    unknown sonar file format (suffix '.jsf'); known formats: xtf (.xtf)
    """
    return reader_for(path).open(path, **kw)

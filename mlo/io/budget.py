"""How much memory a leg will take, estimated from its headers before any of it is allocated.

A Leg's ``intensity`` is read lazily, one block of pings at a time, but the
ground-range image that :func:`mlo.preprocess.to_ground_range` makes from it is
held whole by ``mlo run`` (detection needs all of it), and resampling one block
makes several float64 temporaries of the block's ground-range shape. A header
that claims a long slant range over a short sample window (a large TimeDelay)
makes that image far larger than the file: a 2 MB file claiming 10 km asked for
5 GB. :func:`leg_working_set_bytes` estimates the working set from the sizes
alone and :func:`check_working_set` refuses it above a limit
(:data:`DEFAULT_MAX_LEG_BYTES` unless told otherwise), so that such a leg fails
with an error that says how big it would be instead of a ``MemoryError``.

:func:`mlo.io.open_xtf` calls :func:`check_working_set` with the pixel size
preprocessing will choose by default; a stage that chooses another pixel size
(``preprocess(pixel_size_m=...)``) can call it again with its own.

- :func:`ground_range_pixels` : pixels per side of the ground-range grid
  (the formula of :func:`mlo.preprocess.to_ground_range`).
- :func:`leg_working_set_bytes` : the estimate, in bytes.
- :func:`check_working_set` : the estimate, refused above a limit with a
  :class:`~mlo.errors.SonarDataError` naming the file.
"""

from __future__ import annotations

import math
import numbers
import os
from typing import Any

from mlo.errors import SonarDataError

__all__ = [
    "DEFAULT_MAX_LEG_BYTES",
    "INTENSITY_BLOCK_BYTES_PER_SAMPLE",
    "RESAMPLE_BYTES_PER_PIXEL",
    "check_working_set",
    "format_bytes",
    "ground_range_pixels",
    "leg_working_set_bytes",
    "validate_limit",
]

#: Default limit of a leg's working set (bytes): 4 GiB, a sixth of a 24 GB machine.
DEFAULT_MAX_LEG_BYTES: int = 4 * 2**30
#: Bytes per (side, ping, sample) of one block while it is read and normalised: the
#: float32 intensity and about three float32 temporaries (water-column mask, trend ratio).
INTENSITY_BLOCK_BYTES_PER_SAMPLE: int = 16
#: Bytes per (side, ping, pixel) of one block's ground-range resampling temporaries
#: (slant range, fractional sample index, weights, two sample indices: float64/intp;
#: measured: 60 bytes per pixel at the peak, output included).
RESAMPLE_BYTES_PER_PIXEL: int = 56
_FLOAT32 = 4
_SIDES = 2


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human-readable string ("3.2 GiB", "512 MiB", "800 B")."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def ground_range_pixels(slant_range_m: float, altitude_m: float, pixel_size_m: float) -> int:
    """Pixels per side of the ground-range grid of :func:`mlo.preprocess.to_ground_range`.

    Parameters
    ----------
    slant_range_m : float
        Slant range of the last sample (m).
    altitude_m : float
        Smallest altitude of the leg (m); negative values count as 0.
    pixel_size_m : float
        Ground-range pixel size (m).

    Returns
    -------
    int
        ``floor(sqrt(slant_range**2 - altitude**2) / pixel_size)``, 0 when nothing
        is imaged or an input is not finite.
    """
    a = max(float(altitude_m), 0.0)
    s = float(slant_range_m)
    if not (math.isfinite(s) and math.isfinite(a) and pixel_size_m > 0 and s > a):
        return 0
    ground = math.sqrt(s * s - a * a) / float(pixel_size_m)
    return math.floor(ground + 1e-9) if math.isfinite(ground) else 0


def leg_working_set_bytes(*, n_pings: int, n_samples: int, n_ground: int, block_pings: int) -> int:
    """Bytes a leg takes while it is read, preprocessed and held as a ground-range image.

    The whole ground-range image (float32, both sides), plus one block of
    ``block_pings`` pings being read and normalised
    (:data:`INTENSITY_BLOCK_BYTES_PER_SAMPLE`) and resampled
    (:data:`RESAMPLE_BYTES_PER_PIXEL`). The slant-range intensity is never held
    whole (it is read block by block), so a long leg of a few hundred samples per
    ping costs little more than its ground-range image.

    Parameters
    ----------
    n_pings, n_samples : int
        Pings of the leg, samples per side and ping.
    n_ground : int
        Ground-range pixels per side (:func:`ground_range_pixels`).
    block_pings : int
        Pings per block of the lazily read intensity.

    Returns
    -------
    int
        Bytes (an estimate: within ~20 % of the measured peak on long-range headers).
    """
    block = min(int(block_pings), int(n_pings))
    image = _SIDES * int(n_pings) * int(n_ground) * _FLOAT32
    read = _SIDES * block * int(n_samples) * INTENSITY_BLOCK_BYTES_PER_SAMPLE
    resample = _SIDES * block * int(n_ground) * RESAMPLE_BYTES_PER_PIXEL
    return image + read + resample


def check_working_set(
    *,
    n_pings: int,
    n_samples: int,
    n_ground: int,
    block_pings: int,
    max_leg_bytes: float | None,
    path: str | os.PathLike | None = None,
    detail: str = "",
    keyword: str = "open_xtf(..., max_leg_bytes=...)",
    config_key: str | None = "[io] max_leg_bytes",
) -> int:
    """:func:`leg_working_set_bytes`, refused when it exceeds ``max_leg_bytes``.

    Parameters
    ----------
    n_pings, n_samples, n_ground, block_pings : int
        As for :func:`leg_working_set_bytes`.
    max_leg_bytes : float or None
        The limit in bytes; None for none.
    path : str or path-like, optional
        The leg's file, named by the error.
    detail : str, optional
        What the ground-range grid is (pixel size, extent), for the message.
    keyword : str
        How the caller raises the limit, for the message.
    config_key : str or None
        The configuration key of ``mlo run`` that sets the limit, for the message.

    Returns
    -------
    int
        The estimate in bytes.

    Raises
    ------
    SonarDataError
        When the estimate exceeds ``max_leg_bytes``.
    """
    need = leg_working_set_bytes(
        n_pings=n_pings, n_samples=n_samples, n_ground=n_ground, block_pings=block_pings
    )
    if max_leg_bytes is not None and need > max_leg_bytes:
        how = f"pass {keyword}"
        if config_key:
            how += f" (in `mlo run`: set `{config_key}` in the configuration file)"
        msg = (
            f"the leg would need about {format_bytes(need)} of memory, more than the limit "
            f"max_leg_bytes = {format_bytes(max_leg_bytes)}: a ground-range image of "
            f"{n_pings} pings x {_SIDES} sides x {n_ground} pixels{detail} "
            f"({format_bytes(_SIDES * n_pings * n_ground * _FLOAT32)}) from {n_samples} "
            f"samples per side, plus a block of {min(block_pings, n_pings)} pings being "
            f"read and resampled; if the headers are right, {how} to raise the limit"
        )
        raise SonarDataError(msg, path=path)
    return need


def validate_limit(value: Any) -> float | None:
    """Validate a ``max_leg_bytes`` argument (None or a positive number of bytes)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        msg = f"max_leg_bytes must be a positive number of bytes or None, got {value!r}"
        raise ValueError(msg)
    if not (math.isfinite(float(value)) and value > 0):
        msg = f"max_leg_bytes must be a positive number of bytes or None, got {value!r}"
        raise ValueError(msg)
    return float(value)

"""Write a Leg (see :mod:`mlo.leg`) as an XTF file that :func:`mlo.io.open_xtf` reads back.

The layout is pyxtf's: the file header and channel table are built as
``pyxtf.XTFFileHeader`` / ``XTFChanInfo`` structures; pings are laid out with the
byte layout of ``pyxtf.XTFPingHeader`` and ``XTFPingChanHeader`` (as numpy
structured records derived from those structures, so that a block of pings is
filled and written in one vectorised step instead of one ctypes object per ping).

What an XTF file can hold, and so what a round trip keeps:

- intensity is quantised to uint16 (``sample_format="uint16"``, the default):
  rounded to the nearest integer and clipped to [0, 65535]; integer-valued
  intensity in that range round-trips exactly. ``sample_format="float32"`` stores
  IEEE floats (SampleFormat 5) and round-trips any float32 intensity, NaN included.
- time is stored to 0.01 s (XTF's HSeconds), rounded to the nearest.
- heading, altitude, depth, speed (knots), pitch, roll, the slant range and half
  the sound speed are float32 fields; lat/lon are float64.
- frequency is stored in kHz (float32 in the channel table).
- port samples are stored far-to-near, as XTF recorders do.
- ``attrs["layback_m"]`` (optional) goes into every ping's Layback field.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyxtf
import xarray as xr

from mlo.atomic import atomic_write
from mlo.errors import SonarDataError
from mlo.io.xtf import (
    CHANNEL_PORT,
    CHANNEL_STARBOARD,
    KNOT_M_S,
    NAV_UNITS_LATLON,
    PING_CHAN_DTYPE,
    PING_CHAN_SIZE,
    PING_HEADER_DTYPE,
    PING_HEADER_SIZE,
)
from mlo.leg import validate_leg

__all__ = ["write_xtf"]

_SAMPLE_FORMATS: dict[str, tuple[np.dtype, int]] = {
    "uint16": (np.dtype("<u2"), 3),
    "float32": (np.dtype("<f4"), 5),
}
_UINT16_MAX = 65535


def _padded(size: int) -> int:
    # XTF recommends (optionally) padding packets to a multiple of 64 bytes.
    return pyxtf.xtf_io.xtf_padding(size)


def _ascii(value: str, size: int, what: str, path: Path) -> bytes:
    try:
        raw = value.encode("ascii")
    except UnicodeEncodeError:
        msg = f"{what} {value!r} is not ASCII, which XTF requires"
        raise SonarDataError(msg, path=path) from None
    if len(raw) > size:
        msg = f"{what} {value!r} is longer than the {size} bytes XTF holds"
        raise SonarDataError(msg, path=path)
    return raw


def _sample_grid(leg: xr.Dataset, path: Path) -> tuple[float, float]:
    """(range of the first sample's leading edge r0, maximum slant range) in metres."""
    sr = np.asarray(leg["slant_range"].values, dtype=np.float64)
    n = sr.size
    r_max_attr = float(leg.attrs["slant_range_max_m"])
    if n == 1:
        dr = 2.0 * (r_max_attr - sr[0])
    else:
        dr = (sr[-1] - sr[0]) / (n - 1)
        if np.max(np.abs(np.diff(sr) - dr)) > 1e-6 * max(1.0, abs(sr[-1])):
            msg = "slant_range is not uniformly spaced; XTF stores a uniform sample grid"
            raise SonarDataError(msg, path=path)
    r0 = sr[0] - dr / 2.0
    r_max = r0 + n * dr
    if abs(r0) < 1e-9 * r_max:
        r0 = 0.0
    if r0 < 0:
        msg = f"slant_range starts below zero (first sample edge at {r0:.6g} m)"
        raise SonarDataError(msg, path=path)
    if abs(r_max - r_max_attr) > 1e-3 * r_max_attr:
        msg = (
            f"attrs['slant_range_max_m'] = {r_max_attr:.6g} m disagrees with the slant_range "
            f"coordinate, whose last sample ends at {r_max:.6g} m"
        )
        raise SonarDataError(msg, path=path)
    return r0, r_max


def _file_header(
    leg: xr.Dataset, path: Path, n_samples: int, bytes_per_sample: int, fmt: int
) -> bytes:
    fh = pyxtf.XTFFileHeader()
    fh.RecordingProgramName = b"mlo"
    fh.SonarName = _ascii(str(leg.attrs["sonar"]), 16, "attrs['sonar']", path)
    fh.NoteString = _ascii(str(leg.attrs["leg_id"])[:64], 64, "attrs['leg_id']", path)
    fh.ThisFileName = path.name.encode("ascii", errors="replace")[:64]
    fh.NavUnits = NAV_UNITS_LATLON
    fh.NumberOfSonarChannels = 2
    khz = float(leg.attrs["frequency_hz"]) / 1000.0
    for i, (kind, name) in enumerate(((CHANNEL_PORT, b"PORT"), (CHANNEL_STARBOARD, b"STARBOARD"))):
        info = fh.ChanInfo[i]
        info.TypeOfChannel = kind
        info.SubChannelNumber = i
        info.CorrectionFlags = 1  # slant range
        info.UniPolar = 1
        info.BytesPerSample = bytes_per_sample
        info.Reserved = min(n_samples, 2**32 - 1)  # legacy samples-per-channel field
        info.ChannelName = name
        info.Frequency = khz
        info.BeamsPerArray = 1
        info.SampleFormat = fmt
    return bytes(fh)


def _time_fields(time: np.ndarray) -> dict[str, np.ndarray]:
    """Year..Second, HSeconds and JulianDay of datetime64 times, rounded to 0.01 s."""
    ns = time.astype("datetime64[ns]").astype(np.int64)
    cs = np.floor_divide(ns + 5_000_000, 10_000_000)
    day = np.floor_divide(cs, 8_640_000)
    cs_of_day = cs - day * 8_640_000
    date = day.astype("datetime64[D]")
    year = date.astype("datetime64[Y]")
    month = date.astype("datetime64[M]")
    return {
        "Year": year.astype(np.int64) + 1970,
        "Month": month.astype(np.int64) % 12 + 1,
        "Day": (date - month.astype("datetime64[D]")).astype(np.int64) + 1,
        "JulianDay": (date - year.astype("datetime64[D]")).astype(np.int64) + 1,
        "Hour": cs_of_day // 360_000,
        "Minute": cs_of_day // 6_000 % 60,
        "Second": cs_of_day // 100 % 60,
        "HSeconds": cs_of_day % 100,
    }


def write_xtf(
    leg: xr.Dataset,
    path: str | os.PathLike,
    *,
    sample_format: str = "uint16",
    block_pings: int = 1000,
) -> Path:
    """Write a Leg as a two-channel (port, starboard) sidescan XTF file.

    Parameters
    ----------
    leg : xarray.Dataset
        A Leg in slant range (dim ``sample``); ``intensity`` may be dask-backed
        (it is computed one block of pings at a time).
    path : str or path-like
        Output file; written to a temporary file in the same folder and renamed
        into place, so a failed write leaves no partial file.
    sample_format : {"uint16", "float32"}, default "uint16"
        "uint16": intensity rounded to integers and clipped to [0, 65535]
        (non-finite intensity is an error). "float32": stored exactly.
    block_pings : int, default 1000
        Pings computed and written per step (bounds memory for large legs).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    LegValidationError
        ``leg`` is not a valid Leg in slant range.
    SonarDataError
        Something XTF cannot hold (non-uniform sample grid, non-finite intensity
        with uint16, a sonar name longer than 16 ASCII bytes).
    """
    if sample_format not in _SAMPLE_FORMATS:
        msg = f"sample_format must be one of {tuple(_SAMPLE_FORMATS)}, got {sample_format!r}"
        raise ValueError(msg)
    if not isinstance(block_pings, (int, np.integer)) or block_pings < 1:
        msg = f"block_pings must be a positive integer, got {block_pings!r}"
        raise ValueError(msg)
    path = Path(path)
    validate_leg(leg, path=str(path))
    if "sample" not in leg.dims:
        msg = "write_xtf needs a Leg in slant range (dim 'sample'), not a ground-range leg"
        raise SonarDataError(msg, path=path)
    dtype, fmt = _SAMPLE_FORMATS[sample_format]
    n_pings = leg.sizes["ping"]
    ns = leg.sizes["sample"]
    r0, r_max = _sample_grid(leg, path)
    sound_speed = float(leg.attrs["sound_speed_m_s"])
    khz = float(leg.attrs["frequency_hz"]) / 1000.0

    data_bytes = ns * dtype.itemsize
    c1 = PING_HEADER_SIZE + PING_CHAN_SIZE + data_bytes
    size = _padded(c1 + PING_CHAN_SIZE + data_bytes)
    record = np.dtype(
        {
            "names": ["hdr", "c0", "d0", "c1", "d1"],
            "formats": [
                PING_HEADER_DTYPE,
                PING_CHAN_DTYPE,
                (dtype, ns),
                PING_CHAN_DTYPE,
                (dtype, ns),
            ],
            "offsets": [
                0,
                PING_HEADER_SIZE,
                PING_HEADER_SIZE + PING_CHAN_SIZE,
                c1,
                c1 + PING_CHAN_SIZE,
            ],
            "itemsize": size,
        }
    )
    template = np.zeros((), dtype=record)
    template["hdr"] = np.frombuffer(bytes(pyxtf.XTFPingHeader()), dtype=PING_HEADER_DTYPE)[0]
    template["hdr"]["NumChansToFollow"] = 2
    template["hdr"]["NumBytesThisRecord"] = size
    template["hdr"]["SoundVelocity"] = sound_speed / 2.0  # XTF stores half the sound speed
    times = leg["time"].values
    dt_ping = float(np.median(np.diff(times).astype(np.int64))) * 1e-9 if n_pings > 1 else 0.0
    for side, key in enumerate(("c0", "c1")):
        ch = template[key]
        ch["ChannelNumber"] = side
        ch["SlantRange"] = r_max
        ch["TimeDelay"] = 2.0 * r0 / sound_speed
        ch["TimeDuration"] = 2.0 * (r_max - r0) / sound_speed
        ch["SecondsPerPing"] = dt_ping
        ch["Frequency"] = min(round(khz), 65535)
        ch["NumSamples"] = ns

    if "ping_number" in leg.coords:
        ping_numbers = leg["ping_number"].values.astype(np.int64)
    else:
        ping_numbers = np.arange(n_pings, dtype=np.int64)
    nav = {
        name: leg[name].values.astype(np.float64)
        for name in ("lat", "lon", "heading", "altitude", "depth", "speed", "pitch", "roll")
    }
    tfields = _time_fields(times)
    # optional attr (legs read from XTF carry it; simulated legs need not)
    layback = float(leg.attrs["layback_m"]) if "layback_m" in leg.attrs else 0.0

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as f:
        f.write(_file_header(leg, path, ns, dtype.itemsize, fmt))
        for i0 in range(0, n_pings, block_pings):
            sl = slice(i0, min(i0 + block_pings, n_pings))
            values = np.asarray(leg["intensity"].isel(ping=sl).values)
            if sample_format == "uint16":
                finite = np.isfinite(values)
                if not np.all(finite):
                    msg = (
                        f"{int(values.size - finite.sum())} non-finite intensity values "
                        f"in pings {sl.start}..{sl.stop - 1}; uint16 XTF cannot hold them "
                        "(use sample_format='float32')"
                    )
                    raise SonarDataError(msg, path=path)
                values = np.clip(np.rint(values), 0, _UINT16_MAX)
            block = np.repeat(template[np.newaxis], sl.stop - sl.start)
            hdr = block["hdr"]
            for name, values_t in tfields.items():
                hdr[name] = values_t[sl]
            hdr["PingNumber"] = ping_numbers[sl]
            hdr["SensorXcoordinate"] = hdr["ShipXcoordinate"] = nav["lon"][sl]
            hdr["SensorYcoordinate"] = hdr["ShipYcoordinate"] = nav["lat"][sl]
            hdr["SensorHeading"] = hdr["ShipGyro"] = nav["heading"][sl]
            hdr["SensorSpeed"] = hdr["ShipSpeed"] = nav["speed"][sl] / KNOT_M_S
            hdr["SensorPrimaryAltitude"] = nav["altitude"][sl]
            hdr["SensorDepth"] = nav["depth"][sl]
            hdr["SensorPitch"] = nav["pitch"][sl]
            hdr["SensorRoll"] = nav["roll"][sl]
            hdr["Layback"] = layback
            block["d0"] = values[0, :, ::-1]  # port far-to-near, as XTF stores it
            block["d1"] = values[1]
            f.write(block.tobytes())
    return path

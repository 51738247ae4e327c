"""Read an XTF sidescan leg into a Leg (see :mod:`mlo.leg`).

:func:`open_xtf` indexes the file in one pass (packet offsets, ping headers and
channel headers; navigation is small and is read eagerly) and returns a Leg whose
``intensity`` is a dask array read lazily in blocks of ``block_pings`` pings, so a
leg of several GB needs only a few blocks of memory.

Conventions applied (each recorded in the returned attrs):

- Sonar channels are assigned to port/starboard from the file header's channel
  information (``XTFChanInfo.TypeOfChannel``: 1 = port, 2 = starboard), never by
  position; ping channel headers name their channel by ``ChannelNumber``, an index
  into that table.
- XTF stores port samples far-to-near (the order a waterfall display draws them)
  and starboard near-to-far; :func:`open_xtf` reverses port so that sample 0 is at
  the sonar on both sides (``port_order`` keyword). On the real Iver2 leg the
  transmit pulse (saturated samples) is at the *last* stored port sample and the
  *first* starboard sample, which confirms the convention.
- ``SoundVelocity`` in the ping header is half the sound speed (XTF's convention,
  so that range = SoundVelocity x time); it is doubled.
- Frequencies are stored in kHz (``XTFChanInfo.Frequency``, float; the ping
  channel header's uint16 ``Frequency`` as fallback); ``frequency_hz`` is in Hz.
- Speeds are stored in knots; ``speed`` is in m/s.
- Samples (uint8/16/32 or float32 in the file) become float32 intensity, exactly
  for 8- and 16-bit samples (uint32 above 2**24 is rounded to float32).
- Navigation is lat/lon degrees when the file header's ``NavUnits`` is 3, projected
  metres otherwise, converted with the projection named in the header's
  ``ProjectionType`` (or the ``crs`` keyword); with neither, :class:`NavigationError`.
- A ping's navigation is *missing* when its position is (0, 0), its altitude is
  negative (no bottom lock), or any of position, heading, altitude, depth, speed,
  pitch, roll is not finite. Missing
  pings bracketed by good ones are interpolated linearly in time (heading and
  longitude unwrapped); missing pings at the ends are dropped. Counts go into
  ``attrs["nav_pings_repaired"]`` and ``attrs["nav_pings_dropped"]`` and a
  :class:`NavigationRepairWarning` is issued. ``file_ping`` (coordinate) keeps each
  ping's index among the file's sonar pings, so every ping is accounted for.
  The messages of the warnings issued while opening are also kept, one per line, in
  ``attrs["open_warnings"]`` (empty when there were none).
- ``attrs["layback_m"]`` is the median of the ping headers' ``Layback`` (0 when the
  file does not record one); positions are those in the file (sensor position when
  recorded, else ship position: ``attrs["nav_source"]``), with no layback applied.
- Ping times that repeat the ping before (duplicated stamps; whole-second times,
  HSeconds 0, with several pings per second) or go out of time order are re-timed
  by linear interpolation in PingNumber between the nearest good times, with a
  :class:`NavigationRepairWarning` (``attrs["pings_retimed"]``, ``attrs["retiming"]``);
  times that cannot be repaired (all equal, mostly out of order) are refused.
- A recorded altitude of 0 (or below) on every ping is missing: the altitude of the
  sonar's first bottom return stands in for it, with a warning
  (``attrs["altitude_source"]``, coordinate ``altitude_recorded``); with no return
  in the data, :class:`NavigationError`.
- Header values that size the leg's arrays are checked against physical bounds
  (:data:`SOUND_SPEED_LIMITS_M_S`, :data:`MAX_SLANT_RANGE_M`, the ping interval,
  :data:`MIN_RANGE_WINDOW_FRACTION`, :data:`MAX_SAMPLES_PER_CHANNEL`), and the
  leg's working set (:mod:`mlo.io.budget`) against ``max_leg_bytes``, before
  anything is read.
"""

from __future__ import annotations

import array
import bisect
import ctypes
import os
import struct
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dask
import dask.array as da
import numpy as np
import numpy.lib.recfunctions as rfn
import pyproj
import pyxtf
import xarray as xr

from mlo.errors import (
    NavigationError,
    NavigationRepairWarning,
    SonarDataError,
    SonarDataWarning,
    XTFFileNotFoundError,
    XTFFormatError,
)
from mlo.io.budget import (
    DEFAULT_MAX_LEG_BYTES,
    check_working_set,
    ground_range_pixels,
    validate_limit,
)
from mlo.leg import make_leg, validate_leg
from mlo.preprocess import PIXEL_SIZE_LIMITS_M, default_pixel_size_m, track_bottom
from mlo.provenance import stamp

__all__ = [
    "DEFAULT_MAX_LEG_BYTES",
    "KNOT_M_S",
    "MAX_PULSES_IN_WATER",
    "MAX_SAMPLES_PER_CHANNEL",
    "MAX_SLANT_RANGE_M",
    "MIN_RANGE_WINDOW_FRACTION",
    "SOUND_SPEED_LIMITS_M_S",
    "NavigationRepairWarning",
    "SonarDataWarning",
    "XTFFileNotFoundError",
    "XTFIndex",
    "ctypes_dtype",
    "index_xtf",
    "open_xtf",
]

#: One knot in m/s (exact: 1852 m per hour).
KNOT_M_S: float = 1852.0 / 3600.0

XTF_MAGIC_FILE = 0x7B
XTF_MAGIC_PACKET = 0xFACE
_SONAR = int(pyxtf.XTFHeaderType.sonar)
CHANNEL_PORT = 1
CHANNEL_STARBOARD = 2
NAV_UNITS_LATLON = 3
_MAX_CHANNELS = 6
_PORT_ORDERS = ("far_to_near", "near_to_far")
_NONFINITE = ("error", "mask")

# Plausibility bounds on the header values that size the leg's arrays (see open_xtf).
#: Sound speed accepted (m/s): sea water is 1440-1560, cold fresh water ~1400.
SOUND_SPEED_LIMITS_M_S: tuple[float, float] = (1300.0, 1800.0)
#: Largest slant range accepted (m): the longest-range sidescans (GLORIA, 6.5 kHz)
#: imaged up to ~30 km per side; deep-tow systems reach a few km.
MAX_SLANT_RANGE_M: float = 30_000.0
#: A ping interval may be as short as the two-way travel time to the slant range
#: divided by this (multi-pulse sidescans keep 2 pulses in the water; 4 is generous).
MAX_PULSES_IN_WATER: int = 4
#: The samples (from the TimeDelay's range to the slant range) must span at least this
#: fraction of the slant range: a thinner window is a header error, and would make the
#: ground-range image (0 to the slant range) up to 1/fraction times the stored samples.
MIN_RANGE_WINDOW_FRACTION: float = 0.05
#: Most samples per channel and ping accepted (sidescans record up to a few 10**4).
MAX_SAMPLES_PER_CHANNEL: int = 2**20

#: Angles interpolated on the circle: name -> (lowest value, period), degrees.
_WRAP: dict[str, tuple[float, float]] = {"heading": (0.0, 360.0), "lon": (-180.0, 360.0)}


_CTYPES_TO_NUMPY: dict[Any, str] = {
    ctypes.c_uint8: "u1",
    ctypes.c_int8: "i1",
    ctypes.c_uint16: "<u2",
    ctypes.c_int16: "<i2",
    ctypes.c_uint32: "<u4",
    ctypes.c_int32: "<i4",
    ctypes.c_uint64: "<u8",
    ctypes.c_int64: "<i8",
    ctypes.c_float: "<f4",
    ctypes.c_double: "<f8",
}


def ctypes_dtype(cls: type[ctypes.Structure]) -> np.dtype:
    """A numpy structured dtype with the exact byte layout of a pyxtf ctypes structure.

    Hand-written because ``np.dtype(cls)`` drops the fields a pyxtf packet class
    inherits from ``XTFPacketStart`` (it lays out only the subclass's own
    ``_fields_``, at the wrong offsets). Nested structures (arrays of ``XTFChanInfo``)
    are skipped; read them with :func:`ctypes_dtype` of the nested class.

    Parameters
    ----------
    cls : ctypes.Structure subclass
        E.g. ``pyxtf.XTFPingHeader``.

    Returns
    -------
    numpy.dtype
        Structured, ``itemsize == ctypes.sizeof(cls)``.
    """
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    for klass in reversed(cls.__mro__):
        for field in klass.__dict__.get("_fields_", []):
            name, ctype = field[0], field[1]
            offset = getattr(cls, name).offset
            if ctype in _CTYPES_TO_NUMPY:
                fmt: Any = _CTYPES_TO_NUMPY[ctype]
            elif issubclass(ctype, ctypes.Array) and ctype._type_ is ctypes.c_char:
                fmt = f"S{ctype._length_}"
            elif issubclass(ctype, ctypes.Array) and ctype._type_ in _CTYPES_TO_NUMPY:
                fmt = (_CTYPES_TO_NUMPY[ctype._type_], (ctype._length_,))
            else:
                continue
            names.append(name)
            formats.append(fmt)
            offsets.append(offset)
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": ctypes.sizeof(cls)}
    )


FILE_HEADER_DTYPE = ctypes_dtype(pyxtf.XTFFileHeader)
CHAN_INFO_DTYPE = ctypes_dtype(pyxtf.XTFChanInfo)
PING_HEADER_DTYPE = ctypes_dtype(pyxtf.XTFPingHeader)
PING_CHAN_DTYPE = ctypes_dtype(pyxtf.XTFPingChanHeader)
FILE_HEADER_SIZE = ctypes.sizeof(pyxtf.XTFFileHeader)
PING_HEADER_SIZE = ctypes.sizeof(pyxtf.XTFPingHeader)
PING_CHAN_SIZE = ctypes.sizeof(pyxtf.XTFPingChanHeader)
_CHAN_INFO_OFFSET = pyxtf.XTFFileHeader.ChanInfo.offset
_PACKET_START = struct.Struct("<HBBH4xI")  # MagicNumber, HeaderType, SubChannel, NumChans, NumBytes
_CHAN_NUMBER = struct.Struct("<H")
_CHAN_NSAMPLES_OFFSET = pyxtf.XTFPingChanHeader.NumSamples.offset
_CHAN_NSAMPLES = struct.Struct("<I")

#: The ping header fields :func:`index_xtf` keeps (time, nav, attitude, sound speed).
PING_FIELDS: list[str] = [
    "Year",
    "Month",
    "Day",
    "Hour",
    "Minute",
    "Second",
    "HSeconds",
    "PingNumber",
    "SoundVelocity",
    "SensorXcoordinate",
    "SensorYcoordinate",
    "ShipXcoordinate",
    "ShipYcoordinate",
    "SensorSpeed",
    "SensorHeading",
    "SensorPrimaryAltitude",
    "SensorDepth",
    "SensorPitch",
    "SensorRoll",
    "Layback",
]
#: The ping channel header fields :func:`index_xtf` keeps.
CHAN_FIELDS: list[str] = [
    "ChannelNumber",
    "SlantRange",
    "TimeDelay",
    "TimeDuration",
    "Frequency",
    "NumSamples",
]


class _Records:
    """Fixed-size binary records gathered into a compact array of selected fields.

    Raw records are buffered and converted every ``flush_every`` records, so that
    indexing a multi-GB file keeps ~100 bytes per ping instead of its 384 header bytes.
    """

    def __init__(self, dtype: np.dtype, fields: list[str], flush_every: int = 8192) -> None:
        self._dtype = dtype
        self._fields = fields
        self._flush_every = flush_every
        self._raw = bytearray()
        self._pending = 0
        self._parts: list[np.ndarray] = []
        self._count = 0

    def append(self, record: bytes) -> None:
        self._raw += record
        self._pending += 1
        self._count += 1
        if self._pending == self._flush_every:
            self._flush()

    def __len__(self) -> int:
        return self._count

    def _flush(self) -> None:
        if self._pending:
            raw = np.frombuffer(self._raw, dtype=self._dtype)
            self._parts.append(rfn.repack_fields(raw[self._fields]))
            self._raw = bytearray()
            self._pending = 0

    def array(self) -> np.ndarray:
        self._flush()
        if not self._parts:
            return rfn.repack_fields(np.zeros(0, dtype=self._dtype)[self._fields])
        return np.concatenate(self._parts)


#: XTF SampleFormat -> numpy dtype (little-endian); 0 (legacy) falls back to BytesPerSample.
_SAMPLE_FORMATS: dict[int, str] = {2: "<u4", 3: "<u2", 5: "<f4", 8: "u1"}
_BYTES_PER_SAMPLE: dict[int, str] = {1: "u1", 2: "<u2", 4: "<u4"}


@dataclass(frozen=True)
class XTFIndex:
    """Everything :func:`open_xtf` learns in its one pass over an XTF file.

    Attributes
    ----------
    path : Path
        The file.
    file_size : int
        Bytes.
    file_header : numpy.void
        The XTF file header (``FILE_HEADER_DTYPE``).
    chan_info : numpy.ndarray, shape (n_channels,)
        The file header's channel table (``CHAN_INFO_DTYPE``).
    channels : tuple of int
        (port, starboard) indices into ``chan_info``.
    headers : numpy.ndarray, shape (n_pings,)
        Ping headers of the sonar pings holding those channels (the fields
        ``PING_FIELDS`` of ``PING_HEADER_DTYPE``).
    chan_headers : numpy.ndarray, shape (n_pings, 2)
        Their (port, starboard) ping channel headers (fields ``CHAN_FIELDS``).
    data_offsets : numpy.ndarray of int64, shape (n_pings, 2)
        Absolute file offset of each channel's first sample.
    n_samples : int
        Samples per channel (the same for every ping and both sides).
    sample_dtype : numpy.dtype
        Stored sample type.
    nonfinite : numpy.ndarray of int64, shape (n_pings,)
        Non-finite samples per ping (floating-point sample formats only).
    packet_counts : dict of str to int
        Packets per XTF header type name.
    """

    path: Path
    file_size: int
    file_header: np.void
    chan_info: np.ndarray
    channels: tuple[int, int]
    headers: np.ndarray
    chan_headers: np.ndarray
    data_offsets: np.ndarray
    n_samples: int
    sample_dtype: np.dtype
    nonfinite: np.ndarray
    packet_counts: dict[str, int]


def _text(value: bytes) -> str:
    return bytes(value).split(b"\x00", 1)[0].decode("ascii", errors="replace").strip()


def _header_type_name(code: int) -> str:
    try:
        return pyxtf.XTFHeaderType(code).name
    except ValueError:
        return f"type_{code}"


def _sample_dtype(info: np.void, path: Path, channel: int) -> np.dtype:
    fmt = int(info["SampleFormat"])
    bps = int(info["BytesPerSample"])
    if fmt in _SAMPLE_FORMATS:
        dtype = np.dtype(_SAMPLE_FORMATS[fmt])
        if bps not in (0, dtype.itemsize):
            msg = (
                f"channel {channel}: SampleFormat {fmt} ({dtype.name}) disagrees with "
                f"BytesPerSample {bps}"
            )
            raise XTFFormatError(msg, path=path)
        return dtype
    if fmt == 0 and bps in _BYTES_PER_SAMPLE:
        return np.dtype(_BYTES_PER_SAMPLE[bps])
    msg = (
        f"channel {channel}: unsupported sample format (SampleFormat {fmt}, "
        f"BytesPerSample {bps}); supported SampleFormat values are "
        f"{sorted(_SAMPLE_FORMATS)} or 0 with BytesPerSample in {sorted(_BYTES_PER_SAMPLE)}"
    )
    raise SonarDataError(msg, path=path)


def _read_file_header(f, path: Path, size: int) -> tuple[np.void, np.ndarray]:
    if size == 0:
        msg = "empty file (0 bytes): not an XTF file"
        raise XTFFormatError(msg, path=path)
    raw = f.read(FILE_HEADER_SIZE)
    if raw[0] != XTF_MAGIC_FILE:
        msg = (
            f"not an XTF file: first byte is 0x{raw[0]:02X}, an XTF file starts with "
            f"0x{XTF_MAGIC_FILE:02X}"
        )
        raise XTFFormatError(msg, path=path)
    if len(raw) < FILE_HEADER_SIZE:
        msg = (
            f"truncated: the file is {size} bytes, shorter than the "
            f"{FILE_HEADER_SIZE}-byte XTF file header"
        )
        raise XTFFormatError(msg, path=path)
    header = np.frombuffer(raw, dtype=FILE_HEADER_DTYPE, count=1)[0]
    counts = {
        name: int(header[name])
        for name in (
            "NumberOfSonarChannels",
            "NumberOfBathymetryChannels",
            "NumberOfSnippetChannels",
            "NumberOfForwardLookArrays",
            "NumberOfEchoStrengthChannels",
            "NumberOfInterferometryChannels",
        )
    }
    n_channels = sum(counts.values())
    if n_channels > _MAX_CHANNELS:
        msg = (
            f"{n_channels} channels in the file header ({counts}); files with more than "
            f"{_MAX_CHANNELS} channels (extended channel tables) are not supported"
        )
        raise XTFFormatError(msg, path=path)
    chan_info = np.frombuffer(
        raw, dtype=CHAN_INFO_DTYPE, count=n_channels, offset=_CHAN_INFO_OFFSET
    ).copy()
    return header, chan_info


def _select_channels(
    chan_info: np.ndarray, path: Path, channels: tuple[int, int] | None
) -> tuple[int, int]:
    types = [int(t) for t in chan_info["TypeOfChannel"]]
    described = ", ".join(
        f"{i}: type {t} '{_text(chan_info['ChannelName'][i])}'" for i, t in enumerate(types)
    )
    if channels is None:
        ports = [i for i, t in enumerate(types) if t == CHANNEL_PORT]
        stbds = [i for i, t in enumerate(types) if t == CHANNEL_STARBOARD]
        if not ports or not stbds:
            missing = " and ".join(
                name for name, found in (("port", ports), ("starboard", stbds)) if not found
            )
            msg = (
                f"no sidescan channels: no {missing} channel in the file header's channel "
                f"table [{described or 'empty'}] (XTF TypeOfChannel 1 = port, 2 = starboard)"
            )
            raise SonarDataError(msg, path=path)
        return ports[0], stbds[0]
    if len(channels) != 2:
        msg = f"channels must be (port, starboard) channel indices, got {channels!r}"
        raise ValueError(msg)
    for index, want, side in zip(
        channels, (CHANNEL_PORT, CHANNEL_STARBOARD), ("port", "starboard"), strict=True
    ):
        if not 0 <= index < len(types) or types[index] != want:
            msg = (
                f"channels={channels!r}: channel {index} is not a {side} channel; the file's "
                f"channel table is [{described or 'empty'}]"
            )
            raise SonarDataError(msg, path=path)
    return int(channels[0]), int(channels[1])


def _ping_channels(
    packet: bytes,
    *,
    n_chans: int,
    n_bytes: int,
    where: tuple[int, int],
    chan_info: np.ndarray,
    dtypes: list[np.dtype],
    legacy_counts: list[int],
    want: dict[int, int],
    path: Path,
) -> dict[int, tuple[int, int, bytes]]:
    """The wanted channels of one sonar packet: side -> (data offset, samples, channel header).

    ``n_bytes`` is the packet's size in its header and ``where`` its (packet number,
    byte position), for the messages;
    ``want`` maps channel numbers to sides (0 port, 1 starboard).
    """
    n_packet, pos = where
    found: dict[int, tuple[int, int, bytes]] = {}
    off = PING_HEADER_SIZE
    for c in range(n_chans):
        if off + PING_CHAN_SIZE > n_bytes:
            msg = (
                f"corrupt: sonar packet {n_packet} at byte {pos} ({n_bytes} bytes) "
                f"ends inside the header of its channel {c}"
            )
            raise XTFFormatError(msg, path=path)
        (number,) = _CHAN_NUMBER.unpack_from(packet, off)
        if number >= len(chan_info):
            msg = (
                f"corrupt: sonar packet {n_packet} at byte {pos} has data for channel "
                f"{number} but the file header lists {len(chan_info)} channels"
            )
            raise XTFFormatError(msg, path=path)
        (n_samp,) = _CHAN_NSAMPLES.unpack_from(packet, off + _CHAN_NSAMPLES_OFFSET)
        if n_samp == 0:
            n_samp = legacy_counts[number]
        data_off = off + PING_CHAN_SIZE
        end = data_off + n_samp * dtypes[number].itemsize
        if end > n_bytes:
            msg = (
                f"corrupt: sonar packet {n_packet} at byte {pos} ({n_bytes} bytes) "
                f"claims {n_samp} samples for channel {number}, more than it holds"
            )
            raise XTFFormatError(msg, path=path)
        if number in want:
            found[want[number]] = (data_off, n_samp, packet[off:data_off])
        off = end
    return found


def _one_sample_grid(ns: np.ndarray, dtypes: tuple[np.dtype, np.dtype], path: Path) -> None:
    """Refuse a leg whose samples per channel ``ns`` (n_pings, 2) or (port, stbd) types differ."""
    port_dtype, stbd_dtype = dtypes
    if np.any(ns != ns[0, 0]):
        bad = int(np.argmax(np.any(ns != ns[0, 0], axis=1)))
        msg = (
            "the number of samples changes within the leg (port/starboard "
            f"{tuple(ns[0].tolist())} at ping 0, {tuple(ns[bad].tolist())} at ping {bad}); "
            "a Leg needs one sample grid: split the file where it changes"
        )
        raise SonarDataError(msg, path=path)
    if port_dtype != stbd_dtype:
        msg = f"port and starboard samples differ in type ({port_dtype} vs {stbd_dtype})"
        raise SonarDataError(msg, path=path)


def index_xtf(path: str | os.PathLike, *, channels: tuple[int, int] | None = None) -> XTFIndex:
    """Index an XTF file in one sequential pass.

    Records the offset of every sonar ping's samples and copies its ping header
    and channel headers; samples are not kept (floating-point samples are counted
    for non-finite values on the way).

    Parameters
    ----------
    path : str or path-like
        The XTF file.
    channels : (int, int), optional
        (port, starboard) indices into the file's channel table; default: the first
        channel of type port and the first of type starboard.

    Returns
    -------
    XTFIndex

    Raises
    ------
    XTFFormatError
        Missing, empty, not XTF, truncated or inconsistent file.
    SonarDataError
        No sidescan channels or no sonar pings.
    """
    path = Path(path)
    if not path.is_file():
        msg = "no such file" if not path.exists() else "not a regular file"
        raise XTFFileNotFoundError(msg, path=path)
    size = path.stat().st_size
    # Hand-rolled packet walk with pyxtf's structures, rather than pyxtf.xtf_read_gen:
    # xtf_read_gen materialises every ping's samples as numpy arrays (the whole file
    # passes through Python objects), gives no file offsets for a later lazy read, and
    # reports truncation or corruption as bare RuntimeErrors without a byte position.
    try:
        stream = path.open("rb", buffering=1 << 20)
    except OSError as exc:
        msg = f"cannot open: {exc.strerror or exc}"
        raise XTFFormatError(msg, path=path) from None
    with stream as f:
        header, chan_info = _read_file_header(f, path, size)
        port, stbd = _select_channels(chan_info, path, channels)
        dtypes = [_sample_dtype(chan_info[i], path, i) for i in range(len(chan_info))]
        legacy_counts = [int(n) for n in chan_info["Reserved"]]
        want = {port: 0, stbd: 1}
        floating = dtypes[port].kind == "f" or dtypes[stbd].kind == "f"
        pos = FILE_HEADER_SIZE
        headers = _Records(PING_HEADER_DTYPE, PING_FIELDS)
        chan_headers = _Records(PING_CHAN_DTYPE, CHAN_FIELDS)
        offsets = array.array("q")
        n_samples_seen = array.array("q")
        nonfinite = array.array("q")
        counts: dict[int, int] = {}
        n_packet = 0
        while True:
            start = f.read(_PACKET_START.size)
            if not start:
                break
            if len(start) < _PACKET_START.size:
                msg = (
                    f"truncated: the file ends {len(start)} bytes into packet {n_packet} "
                    f"(byte {pos}) after {len(headers)} sonar pings"
                )
                raise XTFFormatError(msg, path=path)
            magic, htype, _sub, n_chans, n_bytes = _PACKET_START.unpack(start)
            if magic != XTF_MAGIC_PACKET:
                msg = (
                    f"corrupt: packet {n_packet} at byte {pos} starts with 0x{magic:04X} "
                    f"instead of the XTF packet marker 0x{XTF_MAGIC_PACKET:04X}"
                )
                raise XTFFormatError(msg, path=path)
            if n_bytes < _PACKET_START.size:
                msg = f"corrupt: packet {n_packet} at byte {pos} claims a size of {n_bytes} bytes"
                raise XTFFormatError(msg, path=path)
            if pos + n_bytes > size:
                msg = (
                    f"truncated: packet {n_packet} at byte {pos} needs {n_bytes} bytes but "
                    f"the file ends after {size - pos} (after {len(headers)} sonar pings)"
                )
                raise XTFFormatError(msg, path=path)
            counts[htype] = counts.get(htype, 0) + 1
            if htype != _SONAR:
                f.seek(pos + n_bytes)
                pos += n_bytes
                n_packet += 1
                continue
            packet = start + f.read(n_bytes - _PACKET_START.size)
            if n_bytes < PING_HEADER_SIZE:
                msg = f"corrupt: sonar packet {n_packet} at byte {pos} is only {n_bytes} bytes"
                raise XTFFormatError(msg, path=path)
            found = _ping_channels(
                packet,
                n_chans=n_chans,
                n_bytes=n_bytes,
                where=(n_packet, pos),
                chan_info=chan_info,
                dtypes=dtypes,
                legacy_counts=legacy_counts,
                want=want,
                path=path,
            )
            if len(found) == 2:
                headers.append(packet[:PING_HEADER_SIZE])
                chan_headers.append(found[0][2])
                chan_headers.append(found[1][2])
                offsets.extend((pos + found[0][0], pos + found[1][0]))
                n_samples_seen.extend((found[0][1], found[1][1]))
                if floating:
                    bad = 0
                    for side, number in enumerate((port, stbd)):
                        values = np.frombuffer(
                            packet, dtypes[number], found[side][1], found[side][0]
                        )
                        bad += int(values.size - np.count_nonzero(np.isfinite(values)))
                    nonfinite.append(bad)
            elif found:
                side = "port" if 0 in found else "starboard"
                msg = (
                    f"sonar ping {len(headers)} (packet {n_packet}, byte {pos}) has data for "
                    f"the {side} channel only"
                )
                raise SonarDataError(msg, path=path)
            pos += n_bytes
            n_packet += 1
    packet_counts = {_header_type_name(k): v for k, v in sorted(counts.items())}
    if not len(headers):
        msg = (
            f"no sonar pings with port and starboard data (packets found: "
            f"{packet_counts or 'none'})"
        )
        raise SonarDataError(msg, path=path)
    ns = np.frombuffer(n_samples_seen, dtype=np.int64).reshape(-1, 2)
    _one_sample_grid(ns, (dtypes[port], dtypes[stbd]), path)
    n_pings = len(headers)
    return XTFIndex(
        path=path,
        file_size=size,
        file_header=header,
        chan_info=chan_info,
        channels=(port, stbd),
        headers=headers.array(),
        chan_headers=chan_headers.array().reshape(n_pings, 2),
        data_offsets=np.frombuffer(offsets, dtype=np.int64).reshape(n_pings, 2).copy(),
        n_samples=int(ns[0, 0]),
        sample_dtype=dtypes[port],
        nonfinite=np.frombuffer(nonfinite, dtype=np.int64).copy()
        if floating
        else np.zeros(n_pings, dtype=np.int64),
        packet_counts=packet_counts,
    )


def _ping_times(headers: np.ndarray, path: Path) -> np.ndarray:
    """datetime64[ns] of each ping from its Year..Second and HSeconds fields."""
    year = headers["Year"].astype(np.int64)
    month = headers["Month"].astype(np.int64)
    day = headers["Day"].astype(np.int64)
    hour = headers["Hour"].astype(np.int64)
    minute = headers["Minute"].astype(np.int64)
    second = headers["Second"].astype(np.int64)
    hsec = headers["HSeconds"].astype(np.int64)
    valid = (
        (year >= 1900)
        & (month >= 1)
        & (month <= 12)
        & (day >= 1)
        & (day <= 31)
        & (hour < 24)
        & (minute < 60)
        & (second <= 60)
        & (hsec < 100)
    )
    months = (year - 1970) * 12 + (month - 1)
    first_of_month = np.where(valid, months, 0).astype("datetime64[M]").astype("datetime64[D]")
    date = first_of_month + np.where(valid, day - 1, 0).astype("timedelta64[D]")
    # A day past the month's end (e.g. 31 April) rolls into the next month: invalid.
    valid &= date.astype("datetime64[M]") == first_of_month.astype("datetime64[M]")
    if not np.all(valid):
        bad = np.flatnonzero(~valid)
        h = headers[bad[0]]
        msg = (
            f"{bad.size} sonar pings have an invalid time (first: ping {bad[0]}, "
            f"{h['Year']}-{h['Month']}-{h['Day']} {h['Hour']}:{h['Minute']}:{h['Second']}."
            f"{h['HSeconds']:02d})"
        )
        raise XTFFormatError(msg, path=path)
    ns = (((hour * 60 + minute) * 60 + second) * 100 + hsec) * 10_000_000
    return date.astype("datetime64[ns]") + ns.astype("timedelta64[ns]")


def _longest_increasing(values: np.ndarray) -> np.ndarray:
    """Indices of a longest strictly increasing subsequence of ``values`` (O(n log n))."""
    tails: list[int] = []  # tails[k]: index of the smallest last value of an increasing run of k+1
    tail_values: list[int] = []
    parent = np.full(values.size, -1, dtype=np.int64)
    for i, v in enumerate(values.tolist()):
        k = bisect.bisect_left(tail_values, v)
        if k:
            parent[i] = tails[k - 1]
        if k == len(tails):
            tails.append(i)
            tail_values.append(v)
        else:
            tails[k] = i
            tail_values[k] = v
    out = np.empty(len(tails), dtype=np.int64)
    i = tails[-1] if tails else -1
    for k in range(len(tails) - 1, -1, -1):
        out[k] = i
        i = parent[i]
    return out


def _repair_times(time: np.ndarray, headers: np.ndarray, path: Path) -> tuple[np.ndarray, int, str]:
    """Ping times made strictly increasing: (times, pings re-timed, description or "").

    Times that repeat the ping before (duplicated stamps, or times quantised to whole
    seconds with several pings per second) or that are out of time order carry no
    usable time. The good times are the first ping of every run of equal times that
    lies on a longest increasing sequence of them; the others are re-timed by linear
    interpolation between the nearest good times, in PingNumber when it increases
    strictly (so that dropped pings keep their gap), else in ping order, and
    extrapolated at the ends with the median interval of the good times.
    """
    t = time.astype(np.int64)
    n = t.size
    if n < 2 or np.all(np.diff(t) > 0):
        return time, 0, ""
    starts = np.flatnonzero(np.r_[True, np.diff(t) != 0])  # first ping of each run of equal times
    good_idx = starts[_longest_increasing(t[starts])]
    if starts.size == 1:
        msg = (
            f"every one of the {n} sonar pings has the same time ({time[0]}): the ping "
            "interval cannot be known, so neither the along-track spacing nor the navigation "
            "can be"
        )
        raise XTFFormatError(msg, path=path)
    if good_idx.size < max(2, 0.5 * starts.size):
        msg = (
            f"ping times out of order: the longest increasing sequence of them holds only "
            f"{good_idx.size} of the {starts.size} times the {n} pings carry (a run of equal "
            "times counted once); the times cannot be repaired"
        )
        raise XTFFormatError(msg, path=path)
    numbers = headers["PingNumber"].astype(np.int64)
    if np.all(np.diff(numbers) > 0):
        k = (numbers - numbers[0]).astype(np.float64)
        basis = "PingNumber"
    else:
        k = np.arange(n, dtype=np.float64)
        basis = "ping order"
    good = np.zeros(n, dtype=bool)
    good[good_idx] = True
    rel = (t - t[good_idx[0]]).astype(np.float64)  # ns since the first good time: exact
    kg, tg = k[good], rel[good]
    step = float(np.median(np.diff(tg) / np.diff(kg)))  # ns per ping
    new = np.interp(k, kg, tg)
    new = np.where(k < kg[0], tg[0] - (kg[0] - k) * step, new)
    new = np.where(k > kg[-1], tg[-1] + (k - kg[-1]) * step, new)
    out = np.where(good, t, t[good_idx[0]] + np.rint(new).astype(np.int64))
    if not np.all(np.diff(out) > 0):  # e.g. more pings between two good times than ns
        msg = "ping times repeat or go backwards and cannot be re-timed in increasing order"
        raise XTFFormatError(msg, path=path)
    bad = ~good
    repeats = int(np.count_nonzero(bad[1:] & (t[1:] == t[:-1])))
    n_bad = int(np.count_nonzero(bad))
    quantised = ""
    if np.all(headers["HSeconds"] == 0):
        quantised = ", as times quantised to whole seconds (HSeconds 0 on every ping) do"
    description = (
        f"{n_bad} of {n} ping times re-timed ({repeats} repeat the time of the ping before"
        f"{quantised}; {n_bad - repeats} out of time order): set by linear interpolation in "
        f"{basis} between the nearest good times (median ping interval {step * 1e-9:.4g} s); "
        f"the other {n - n_bad} times are the file's"
    )
    return out.astype("datetime64[ns]"), n_bad, description


def _file_crs(header: np.void, path: Path, crs: Any) -> pyproj.CRS:
    if crs is not None:
        try:
            return pyproj.CRS.from_user_input(crs)
        except pyproj.exceptions.CRSError as exc:
            msg = f"crs={crs!r} is not a CRS pyproj understands: {exc}"
            raise NavigationError(msg, path=path) from None
    text = _text(np.asarray(header["ProjectionType"], dtype=np.uint8).tobytes())
    if not text:
        msg = (
            f"navigation is in projected units (NavUnits {int(header['NavUnits'])}, not 3 = "
            "lat/lon) but the file header names no projection (ProjectionType is empty); "
            "pass crs= (e.g. 'EPSG:32619') to open_xtf"
        )
        raise NavigationError(msg, path=path)
    try:
        return pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError:
        msg = (
            f"navigation is in projected units but the file's ProjectionType {text!r} is not "
            "a projection pyproj understands; pass crs= to open_xtf"
        )
        raise NavigationError(msg, path=path) from None


def _positions(
    headers: np.ndarray, header: np.void, path: Path, crs: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """(lon, lat, has_position, attrs) of each ping, from sensor (else ship) coordinates."""
    sx = headers["SensorXcoordinate"].astype(np.float64)
    sy = headers["SensorYcoordinate"].astype(np.float64)
    source = "sensor"
    if not np.any((sx != 0) | (sy != 0)):
        shx = headers["ShipXcoordinate"].astype(np.float64)
        shy = headers["ShipYcoordinate"].astype(np.float64)
        if np.any((shx != 0) | (shy != 0)):
            sx, sy, source = shx, shy, "ship"
    has = np.isfinite(sx) & np.isfinite(sy) & ((sx != 0) | (sy != 0))
    nav_units = int(header["NavUnits"])
    attrs: dict[str, Any] = {"nav_source": source, "nav_units": nav_units}
    if nav_units == NAV_UNITS_LATLON:
        inside = (np.abs(sy) <= 90) & (np.abs(sx) <= 180)
        if np.any(has) and not np.any(has & inside):
            i = int(np.flatnonzero(has)[0])
            msg = (
                "no usable navigation: the file header says lat/lon (NavUnits 3) but every "
                f"position is outside +-90/+-180 degrees (first: x={sx[i]:.6g}, y={sy[i]:.6g}); "
                "projected coordinates with a wrong NavUnits?"
            )
            raise NavigationError(msg, path=path)
        attrs["nav_out_of_range"] = int(np.count_nonzero(has & ~inside))
        return sx, sy, has & inside, attrs
    crs_obj = _file_crs(header, path, crs)
    transformer = pyproj.Transformer.from_crs(crs_obj, "EPSG:4326", always_xy=True)
    lon = np.full(sx.shape, np.nan)
    lat = np.full(sx.shape, np.nan)
    lon[has], lat[has] = transformer.transform(sx[has], sy[has])
    has &= np.isfinite(lon) & np.isfinite(lat)
    attrs["nav_crs"] = crs_obj.to_string()
    return lon, lat, has, attrs


def _interp(
    x: np.ndarray, good: np.ndarray, values: np.ndarray, wrap: tuple[float, float] | None
) -> np.ndarray:
    """Fill ``values[~good]`` linearly in ``x``; angles (``wrap`` = (low, period)) unwrapped."""
    out = values.copy()
    src = values[good]
    if wrap is not None:
        low, period = wrap
        src = np.unwrap(src, period=period)
    filled = np.interp(x[~good], x[good], src)
    if wrap is not None:
        filled = (filled - low) % period + low
    out[~good] = filled
    return out


def _navigation(
    index: XTFIndex, crs: Any
) -> tuple[dict[str, np.ndarray], slice, dict[str, Any], np.ndarray]:
    """Per-ping nav (repaired), the slice of pings kept, attrs and the missing mask."""
    h = index.headers
    path = index.path
    time, n_retimed, retimed = _repair_times(_ping_times(h, path), h, path)
    lon, lat, has_position, attrs = _positions(h, index.file_header, path, crs)
    attrs["pings_retimed"] = n_retimed
    attrs["retiming"] = retimed
    nav = {
        "lat": lat,
        "lon": lon,
        "heading": h["SensorHeading"].astype(np.float64) % 360.0,
        "altitude": h["SensorPrimaryAltitude"].astype(np.float64),
        "depth": h["SensorDepth"].astype(np.float64),
        "speed": h["SensorSpeed"].astype(np.float64) * KNOT_M_S,
        "pitch": h["SensorPitch"].astype(np.float64),
        "roll": h["SensorRoll"].astype(np.float64),
    }
    good = has_position & (nav["altitude"] >= 0)  # negative: no bottom lock (e.g. -1)
    for values in nav.values():
        good &= np.isfinite(values)
    n = good.size
    n_good = int(np.count_nonzero(good))
    if n_good < 2:
        msg = (
            f"no usable navigation: {n_good} of {n} sonar pings have a position and finite "
            "attitude (positions (0, 0), negative altitudes and non-finite values count as "
            "missing)"
        )
        raise NavigationError(msg, path=path)
    first, last = int(np.argmax(good)), n - 1 - int(np.argmax(good[::-1]))
    keep = slice(first, last + 1)
    # times are strictly increasing (_repair_times)
    x = (time.astype(np.int64) - time.astype(np.int64)[first]).astype(np.float64) * 1e-9
    attrs["nav_interpolation"] = "time"
    inner = good[keep]
    repaired = int(np.count_nonzero(~inner))
    out: dict[str, np.ndarray] = {"time": time[keep]}
    for name, values in nav.items():
        v = values[keep]
        if repaired:
            v = _interp(x[keep], inner, v, _WRAP.get(name))
        out[name] = v
    dropped = n - (last + 1 - first)
    attrs["nav_pings_repaired"] = repaired
    attrs["nav_pings_dropped"] = dropped
    attrs["nav_pings_dropped_start"] = first
    attrs["nav_pings_dropped_end"] = n - 1 - last
    return out, keep, attrs, ~good


def _read_block(
    path: str,
    offsets: np.ndarray,
    n_samples: int,
    dtype: str,
    reverse_port: bool,
    nonfinite: str,
) -> np.ndarray:
    """Intensity (2, n, n_samples) float32 of the pings whose sample offsets are given."""
    dt = np.dtype(dtype)
    n_bytes = n_samples * dt.itemsize
    start = int(offsets.min())
    span = int(offsets.max()) + n_bytes - start
    try:
        with open(path, "rb") as f:
            f.seek(start)
            buf = f.read(span)
    except OSError as exc:
        msg = f"cannot read samples: {exc.strerror or exc}"
        raise XTFFormatError(msg, path=path) from None
    if len(buf) < span:
        msg = "truncated since it was indexed: samples end past the end of the file"
        raise XTFFormatError(msg, path=path)
    n = offsets.shape[0]
    out = np.empty((2, n, n_samples), dtype=np.float32)
    rel = offsets - start
    for side in range(2):
        steps = np.diff(rel[:, side])
        if n > 1 and np.all(steps == steps[0]) and steps[0] >= n_bytes:
            # Pings evenly spaced in the file (the usual case): one strided view, one copy.
            stride = int(steps[0])
            out[side] = np.ndarray(
                (n, n_samples),
                dt,
                buffer=buf,
                offset=int(rel[0, side]),
                strides=(stride, dt.itemsize),
            )
        else:
            for i in range(n):
                out[side, i] = np.frombuffer(buf, dt, n_samples, int(rel[i, side]))
    if reverse_port:
        out[0] = out[0, :, ::-1]
    if dt.kind == "f":
        bad = ~np.isfinite(out)
        if np.any(bad):
            if nonfinite == "error":
                msg = f"{int(bad.sum())} non-finite samples found while reading"
                raise SonarDataError(msg, path=path)
            out[bad] = np.nan
    return out


def _check_sample_grid(
    path: Path,
    *,
    sound_speed: float,
    sound_source: str,
    r_max: float,
    r0: float,
    n_samples: int,
    interval_s: float | None,
) -> None:
    """Refuse header values no sidescan records (they would size the arrays: see open_xtf)."""
    lo, hi = SOUND_SPEED_LIMITS_M_S
    if not (lo <= sound_speed <= hi):
        msg = (
            f"implausible sound speed {sound_speed:.6g} m/s ({sound_source}): sound in water "
            f"travels at {lo:.0f} to {hi:.0f} m/s (XTF's SoundVelocity is half of it); pass "
            "sound_speed_m_s= if the file is wrong"
        )
        raise XTFFormatError(msg, path=path)
    if not (np.isfinite(r_max) and 0 < r_max <= MAX_SLANT_RANGE_M):
        msg = (
            f"implausible slant range {r_max:.6g} m in the ping channel headers: no sidescan "
            f"images beyond {MAX_SLANT_RANGE_M:.0f} m"
        )
        raise XTFFormatError(msg, path=path)
    two_way = 2.0 * r_max / sound_speed
    if interval_s is not None and interval_s * MAX_PULSES_IN_WATER < two_way:
        msg = (
            f"implausible slant range {r_max:.6g} m: the pings are {interval_s:.4g} s apart "
            f"(median) but an echo from {r_max:.6g} m takes {two_way:.4g} s to return at "
            f"{sound_speed:.6g} m/s (a sidescan pings at most {MAX_PULSES_IN_WATER} times in "
            "that time); the slant range, the sound speed or the ping times are wrong"
        )
        raise XTFFormatError(msg, path=path)
    if not np.isfinite(r0) or r0 < 0:
        msg = (
            f"the TimeDelay of the ping channel headers puts the first sample at {r0:.6g} m: "
            "a delay must be finite and not negative"
        )
        raise XTFFormatError(msg, path=path)
    window = (r_max - r0) / r_max
    if window < MIN_RANGE_WINDOW_FRACTION:
        msg = (
            f"implausible sample window: the TimeDelay puts the first sample at {r0:.6g} m and "
            f"the slant range is {r_max:.6g} m, so the {n_samples} samples per side would cover "
            f"only {100 * max(window, 0.0):.3g} % of the range (a sidescan records at least "
            f"{100 * MIN_RANGE_WINDOW_FRACTION:.0f} %; a ground-range image from 0 to "
            f"{r_max:.6g} m would be almost empty); the slant range or the TimeDelay is wrong"
        )
        raise XTFFormatError(msg, path=path)
    if n_samples > MAX_SAMPLES_PER_CHANNEL:
        msg = (
            f"implausible sample count: {n_samples} samples per channel and ping, more than "
            f"the {MAX_SAMPLES_PER_CHANNEL} any sidescan records"
        )
        raise XTFFormatError(msg, path=path)


def _default_pixel_m(leg: xr.Dataset) -> float:
    """The ground-range pixel preprocessing uses by default (its smallest when it cannot tell)."""
    try:
        return default_pixel_size_m(leg)
    except SonarDataError:  # no ping spacing (1 ping, speed 0): preprocessing refuses it itself
        slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
        bin_m = float(np.median(np.diff(slant))) if slant.size > 1 else 0.0
        return max(PIXEL_SIZE_LIMITS_M[0], bin_m)


def _altitude_from_bottom_track(
    ds: xr.Dataset, in_file: np.ndarray, path: Path
) -> tuple[xr.Dataset, str]:
    """The leg with its (missing) recorded altitude replaced by the sonar's bottom track.

    ``in_file``: the kept pings' SensorPrimaryAltitude, before navigation repair.
    """
    recorded = np.asarray(ds["altitude"].values, dtype=np.float64)
    what = "0" if np.all(in_file == 0) else "0 or negative"
    try:
        values = track_bottom(ds).values
    except ValueError:  # a slant range shorter than track_bottom's min_range_m
        values = np.zeros(recorded.shape)
    # track_bottom keeps the recorded altitude (0) where it finds no return
    found = np.isfinite(values) & (values > 0)
    n = found.size
    n_found = int(np.count_nonzero(found))
    if n_found == 0:
        msg = (
            f"the recorded altitude (SensorPrimaryAltitude) is {what} on every ping, i.e. "
            "missing, and no bottom return was found in the sonar data to stand in for it: "
            "without an altitude the water column cannot be masked nor slant range mapped "
            "to ground range"
        )
        raise NavigationError(msg, path=path)
    pings = np.arange(n, dtype=np.float64)
    altitude = np.interp(pings, pings[found], values[found])
    ds = ds.assign_coords(
        altitude_recorded=("ping", recorded, dict(ds["altitude"].attrs)),
        altitude=(
            "ping",
            altitude,
            {"units": "m", "long_name": "altitude from the sidescan's first bottom return"},
        ),
    )
    stamp(
        ds,
        "track_bottom",
        {"reason": "recorded altitude missing", "fallback_pings": n - n_found},
    )
    note = (
        f"{path}: the recorded altitude (SensorPrimaryAltitude) is {what} on every ping, i.e. "
        f"missing: using the altitude of the sonar's first bottom return instead "
        f"(mlo.preprocess.track_bottom; found on {n_found} of {n} pings, the others "
        f"interpolated; median {float(np.median(altitude)):.3g} m)"
    )
    return ds, note


def _positive(value: float | None, name: str) -> None:
    if value is not None and not (np.isfinite(value) and value > 0):
        msg = f"{name} must be a positive number, got {value!r}"
        raise ValueError(msg)


_IO_DIR = str(Path(__file__).resolve().parent) + os.sep


def _warn_caller(warning: Warning) -> None:
    """Issue ``warning`` at the reader's caller: the first frame outside ``mlo/io``.

    The same line whether :func:`open_xtf` is called directly or through
    :func:`mlo.io.open_leg` (Python 3.12's ``skip_file_prefixes``, by hand).
    """
    frame = sys._getframe(1)
    level = 2
    while frame.f_back is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(
        _IO_DIR
    ):
        frame = frame.f_back
        level += 1
    warnings.warn(warning, stacklevel=level)


def _check_open_arguments(
    *,
    block_pings: int,
    port_order: str,
    nonfinite: str,
    frequency_hz: float | None,
    sound_speed_m_s: float | None,
) -> None:
    """Refuse keyword values of :func:`open_xtf` before the file is touched."""
    if not isinstance(block_pings, (int, np.integer)) or block_pings < 1:
        msg = f"block_pings must be a positive integer, got {block_pings!r}"
        raise ValueError(msg)
    if port_order not in _PORT_ORDERS:
        msg = f"port_order must be one of {_PORT_ORDERS}, got {port_order!r}"
        raise ValueError(msg)
    if nonfinite not in _NONFINITE:
        msg = f"nonfinite must be one of {_NONFINITE}, got {nonfinite!r}"
        raise ValueError(msg)
    _positive(frequency_hz, "frequency_hz")
    _positive(sound_speed_m_s, "sound_speed_m_s")
    lo, hi = SOUND_SPEED_LIMITS_M_S
    if sound_speed_m_s is not None and not (lo <= sound_speed_m_s <= hi):
        msg = (
            f"sound_speed_m_s must be a sound speed in water ({lo:.0f} to {hi:.0f} m/s), "
            f"got {sound_speed_m_s!r}"
        )
        raise ValueError(msg)


def _count_nonfinite(index: XTFIndex, keep: slice, kept: np.ndarray, nonfinite: str) -> int:
    """Non-finite samples in the kept pings; refused unless ``nonfinite == "mask"``."""
    n_bad = int(index.nonfinite[keep].sum())
    if n_bad and nonfinite == "error":
        first = int(kept[np.flatnonzero(index.nonfinite[keep])[0]])
        msg = (
            f"{n_bad} non-finite (NaN or inf) samples in {np.count_nonzero(index.nonfinite[keep])} "
            f"pings (first: ping {first}); open with nonfinite='mask' to keep them as NaN "
            '(in `mlo run`: set `[io] nonfinite = "mask"` in the configuration file)'
        )
        raise SonarDataError(msg, path=index.path)
    return n_bad


@dataclass(frozen=True)
class _SoundSpeed:
    """The leg's sound speed (m/s), where it came from, and a note to warn with (or "")."""

    speed: float
    source: str
    note: str


def _sound_speed(headers: np.ndarray, sound_speed_m_s: float | None, path: Path) -> _SoundSpeed:
    """The sound speed: the argument, else twice the median SoundVelocity of the pings."""
    if sound_speed_m_s is not None:
        return _SoundSpeed(float(sound_speed_m_s), "argument", "")
    # XTF's SoundVelocity is half the speed of sound.
    half = headers["SoundVelocity"].astype(np.float64)
    valid = np.isfinite(half) & (half > 0)
    if not np.any(valid):
        msg = "the ping headers record no sound speed (SoundVelocity is 0); pass sound_speed_m_s="
        raise SonarDataError(msg, path=path)
    sound_speed = float(2.0 * np.median(half[valid]))
    lo, hi = SOUND_SPEED_LIMITS_M_S
    if sound_speed > hi and lo <= sound_speed / 2.0 <= hi:
        # Some writers store the full sound speed, against XTF's convention: a
        # doubled value no water has, whose half is one, is that speed.
        sound_speed /= 2.0
        note = (
            f"{path}: SoundVelocity {sound_speed:.6g} m/s is the full sound speed, not "
            "half of it as XTF defines; used as it is (pass sound_speed_m_s= to override)"
        )
        return _SoundSpeed(
            sound_speed, "file (SoundVelocity, stored as the full sound speed)", note
        )
    return _SoundSpeed(sound_speed, "file (2 x SoundVelocity)", "")


@dataclass(frozen=True)
class _RangeGrid:
    """The leg's slant-range sample grid (metres) and where its extent came from."""

    slant_range: np.ndarray
    r_max: float
    r0: float
    source: str


def _range_grid(
    chan: np.ndarray,
    kept: np.ndarray,
    nav: dict[str, np.ndarray],
    sound: _SoundSpeed,
    n_samples: int,
    path: Path,
) -> _RangeGrid:
    """Sample centres from the ping channel headers' slant range and TimeDelay, checked."""
    sr = chan["SlantRange"].astype(np.float64)
    delay = chan["TimeDelay"].astype(np.float64)
    if np.all(sr > 0):
        slant_source = "ping channel headers (SlantRange)"
    else:
        duration = chan["TimeDuration"].astype(np.float64)
        if not np.all(duration > 0):
            msg = (
                "slant range unknown: the ping channel headers have neither SlantRange nor "
                "TimeDuration"
            )
            raise SonarDataError(msg, path=path)
        sr = np.where(sr > 0, sr, sound.speed * (delay + duration) / 2.0)
        slant_source = "ping channel headers (TimeDelay + TimeDuration x sound speed / 2)"
    r_max = float(np.median(sr))
    if np.any(np.abs(sr - r_max) > 1e-3 * r_max):
        bad = np.flatnonzero(np.any(np.abs(sr - r_max) > 1e-3 * r_max, axis=1))
        msg = (
            f"the slant range changes within the leg ({sr.min():.3f}..{sr.max():.3f} m; "
            f"{bad.size} pings differ from the median {r_max:.3f} m, first ping "
            f"{int(kept[bad[0]])}); a Leg needs one sample grid: split the file where it changes"
        )
        raise SonarDataError(msg, path=path)
    r0 = float(np.median(delay)) * sound.speed / 2.0
    t_ns = nav["time"].astype(np.int64)
    interval = float(np.median(np.diff(t_ns))) * 1e-9 if t_ns.size > 1 else None
    _check_sample_grid(
        path,
        sound_speed=sound.speed,
        sound_source=sound.source,
        r_max=r_max,
        r0=r0,
        n_samples=n_samples,
        interval_s=interval,
    )
    dr = (r_max - r0) / n_samples
    slant_range = r0 + (np.arange(n_samples) + 0.5) * dr
    return _RangeGrid(slant_range, r_max, r0, slant_source)


def _frequency(
    index: XTFIndex, chan: np.ndarray, frequency_hz: float | None, path: Path
) -> tuple[float, str]:
    """(frequency in Hz, its source): the argument, the channel table, the ping headers (kHz)."""
    if frequency_hz is not None:
        return frequency_hz, "argument"
    infos = index.chan_info[list(index.channels)]
    khz = infos["Frequency"].astype(np.float64)
    source = "channel table (kHz)"
    if not np.all(khz > 0):
        khz = np.median(chan["Frequency"].astype(np.float64), axis=0)
        source = "ping channel headers (kHz)"
    if not np.all(khz > 0):
        msg = "the file records no sonar frequency; pass frequency_hz="
        raise SonarDataError(msg, path=path)
    return float(np.max(khz)) * 1000.0, source


def _lazy_intensity(
    index: XTFIndex, keep: slice, *, block_pings: int, port_order: str, nonfinite: str
) -> da.Array:
    """Intensity (2, n_pings, n_samples) float32: one delayed read per block of pings."""
    path = index.path
    ns = index.n_samples
    offsets = index.data_offsets[keep]
    name = index.sample_dtype.str
    reverse = port_order == "far_to_near"
    token = dask.base.tokenize(
        str(path), index.file_size, path.stat().st_mtime_ns, offsets, reverse, nonfinite
    )
    blocks = []
    for i0 in range(0, offsets.shape[0], block_pings):
        block = offsets[i0 : i0 + block_pings]
        task = dask.delayed(_read_block, pure=True)(
            str(path),
            block,
            ns,
            name,
            reverse,
            nonfinite,
            dask_key_name=f"open_xtf-{token}-{i0}",
        )
        blocks.append(da.from_delayed(task, shape=(2, block.shape[0], ns), dtype=np.float32))
    return da.concatenate(blocks, axis=1)


def _file_attrs(index: XTFIndex, *, leg_id: str | None, port_order: str) -> dict[str, Any]:
    """The leg attrs that describe the file: sonar, source, leg id, channels, sample type."""
    header = index.file_header
    sonar = _text(header["SonarName"])
    if not sonar:
        code = int(header["SonarType"])
        try:
            sonar = f"XTF SonarType {code} ({pyxtf.XTFSonarType(code).name})"
        except ValueError:
            sonar = f"XTF SonarType {code}"
    port, stbd = index.channels
    path = index.path
    return {
        "sonar": sonar,
        "source": str(path),
        "leg_id": path.stem if leg_id is None else str(leg_id),
        "recording_program": _text(header["RecordingProgramName"]),
        "port_channel": port,
        "starboard_channel": stbd,
        "port_channel_name": _text(index.chan_info["ChannelName"][port]),
        "starboard_channel_name": _text(index.chan_info["ChannelName"][stbd]),
        "n_channels": int(index.chan_info.shape[0]),
        "channel_types": ",".join(str(int(t)) for t in index.chan_info["TypeOfChannel"]),
        "sample_format": index.sample_dtype.name,
        "port_order_in_file": port_order,
        "n_pings_file": int(index.headers.shape[0]),
    }


def _with_ping_numbers(ds: xr.Dataset, kept: np.ndarray, headers: np.ndarray) -> xr.Dataset:
    """The leg with coordinates ``file_ping`` (index among the file's pings) and ``ping_number``."""
    return ds.assign_coords(
        file_ping=("ping", kept.astype(np.int64), {"long_name": "index among the file's pings"}),
        ping_number=(
            "ping",
            headers["PingNumber"].astype(np.int64),
            {"long_name": "XTF PingNumber"},
        ),
    )


def _check_leg_budget(
    ds: xr.Dataset,
    nav: dict[str, np.ndarray],
    slant_range: np.ndarray,
    *,
    block_pings: int,
    max_leg_bytes: float | None,
    path: Path,
) -> None:
    """Refuse the leg when its working set downstream exceeds ``max_leg_bytes`` (unread)."""
    pixel = _default_pixel_m(ds)
    altitude_min = float(np.min(nav["altitude"]))
    n_ground = ground_range_pixels(float(slant_range[-1]), altitude_min, pixel)
    check_working_set(
        n_pings=int(ds.sizes["ping"]),
        n_samples=int(slant_range.size),
        n_ground=n_ground,
        block_pings=block_pings,
        max_leg_bytes=max_leg_bytes,
        path=path,
        detail=f" of {pixel:.3g} m (the default of mlo.preprocess) to {n_ground * pixel:.6g} m",
    )


def _repairs(
    ds: xr.Dataset,
    headers: np.ndarray,
    nav: dict[str, np.ndarray],
    nav_attrs: dict[str, Any],
    *,
    missing: np.ndarray,
    n_bad: int,
    sound: _SoundSpeed,
) -> tuple[xr.Dataset, list[str]]:
    """Warn of each repair made while opening, in order; the leg (altitude set) and the notes.

    The altitude is taken from the bottom track when the recorded one is missing on
    every ping (which may refuse the leg, after the warnings before it were issued).
    """
    path = Path(ds.attrs["source"])
    notes: list[str] = []

    def warn(category: type[Warning], msg: str) -> None:
        notes.append(msg)
        _warn_caller(category(msg))

    if sound.note:
        warn(SonarDataWarning, sound.note)
    if nav_attrs["pings_retimed"]:
        warn(NavigationRepairWarning, f"{path}: {nav_attrs['retiming']}")
    if not np.any(nav["altitude"] > 0):
        in_file = headers["SensorPrimaryAltitude"].astype(np.float64)
        ds, msg = _altitude_from_bottom_track(ds, in_file, path)
        ds.attrs["altitude_source"] = "bottom track (the recorded altitude is missing)"
        warn(NavigationRepairWarning, msg)
    else:
        ds.attrs["altitude_source"] = "recorded (SensorPrimaryAltitude)"
    repaired, dropped = nav_attrs["nav_pings_repaired"], nav_attrs["nav_pings_dropped"]
    if repaired or dropped:
        msg = (
            f"{path}: navigation missing (zero position, negative altitude or non-finite "
            f"values) for "
            f"{int(missing.sum())} of {int(missing.size)} pings: {repaired} interpolated in "
            f"{nav_attrs['nav_interpolation']}, {dropped} dropped at the ends "
            f"({nav_attrs['nav_pings_dropped_start']} at the start, "
            f"{nav_attrs['nav_pings_dropped_end']} at the end)"
        )
        warn(NavigationRepairWarning, msg)
    if n_bad:
        warn(SonarDataWarning, f"{path}: {n_bad} non-finite samples kept as NaN (nonfinite='mask')")
    return ds, notes


def open_xtf(
    path: str | os.PathLike,
    *,
    block_pings: int = 1000,
    leg_id: str | None = None,
    channels: tuple[int, int] | None = None,
    port_order: str = "far_to_near",
    nonfinite: str = "error",
    crs: Any = None,
    frequency_hz: float | None = None,
    sound_speed_m_s: float | None = None,
    max_leg_bytes: float | None = DEFAULT_MAX_LEG_BYTES,
) -> xr.Dataset:
    """Open an XTF sidescan file as a Leg with lazily read intensity.

    Parameters
    ----------
    path : str or path-like
        The XTF file.
    block_pings : int, default 1000
        Pings per dask block of ``intensity`` (memory per block: 2 x block_pings x
        n_samples x 4 bytes).
    leg_id : str, optional
        Default: the file stem.
    channels : (int, int), optional
        (port, starboard) indices into the file's channel table (``XTFChanInfo``);
        default: the first channel of type port (1) and the first of type starboard (2).
    port_order : {"far_to_near", "near_to_far"}, default "far_to_near"
        How the file stores port samples (XTF practice: far to near); port is
        reversed when "far_to_near" so that sample 0 is at the sonar.
    nonfinite : {"error", "mask"}, default "error"
        Non-finite samples (possible only with floating-point sample formats):
        "error" raises :class:`SonarDataError`; "mask" keeps them as NaN (inf
        becomes NaN), counts them in ``attrs["nonfinite_samples"]`` and warns
        :class:`SonarDataWarning`.
    crs : str or pyproj.CRS, optional
        Projection of projected navigation (NavUnits != 3), overriding the file's.
    frequency_hz, sound_speed_m_s : float, optional
        Used when the file does not record them (zero), or to override them.
        ``sound_speed_m_s`` must lie in :data:`SOUND_SPEED_LIMITS_M_S`.
    max_leg_bytes : float or None, default :data:`~mlo.io.budget.DEFAULT_MAX_LEG_BYTES` (4 GiB)
        Refuse the leg when reading and preprocessing it would need more memory than
        this many bytes (:func:`mlo.io.budget.leg_working_set_bytes`: the ground-range
        image preprocessing makes at its default pixel size, plus one block being
        read and resampled), estimated from the headers before anything is read.
        None for no limit.

    Returns
    -------
    xarray.Dataset
        A Leg (see :mod:`mlo.leg`): ``intensity`` (side, ping, sample) float32,
        dask-backed in chunks of ``block_pings`` pings; extra per-ping coordinates
        ``file_ping`` (index among the file's sonar pings) and ``ping_number`` (the
        file's PingNumber); attrs as described in the module docstring.

    Raises
    ------
    XTFFormatError
        Missing (:class:`XTFFileNotFoundError`), empty, not-XTF, truncated or
        corrupt file; header values no sidescan records (see below); ping times
        that cannot be repaired (all equal, or mostly out of order).
    SonarDataError
        No sidescan channels, no pings, changing sample grid, non-finite samples;
        a leg whose working set would exceed ``max_leg_bytes``.
    NavigationError
        No usable navigation, or projected navigation without a projection; a
        recorded altitude that is missing (0) on every ping with no bottom return
        in the data to stand in for it.

    Warns
    -----
    NavigationRepairWarning
        When pings with missing navigation were interpolated or dropped, when ping
        times were re-timed, or when the altitude was taken from the bottom track.

    Notes
    -----
    Header values that size the leg's arrays are checked before anything is
    allocated: the sound speed must lie in :data:`SOUND_SPEED_LIMITS_M_S`, the
    slant range must not exceed :data:`MAX_SLANT_RANGE_M` nor be farther than an
    echo can return from between pings (the median ping interval times
    :data:`MAX_PULSES_IN_WATER`, at the sound speed), the TimeDelay must leave a
    sample window of at least :data:`MIN_RANGE_WINDOW_FRACTION` of the slant range
    (the ground-range image spans 0 to the slant range whatever the window, so a
    thin window makes a huge, almost empty image), and at most
    :data:`MAX_SAMPLES_PER_CHANNEL` samples per channel. Then the working set is
    estimated and compared with ``max_leg_bytes``.

    Ping times that repeat the ping before (duplicated stamps, or whole-second
    times with several pings per second, e.g. HSeconds 0 on every ping) or go out
    of time order are re-timed by linear interpolation in PingNumber between the
    nearest good times (``attrs["pings_retimed"]``, ``attrs["retiming"]``), so
    that the along-track spacing and the navigation interpolation see the ping
    rate; the good times are kept.

    A recorded altitude that is 0 (or negative) on every ping is missing, not
    real: the altitude is then the sonar's first bottom return
    (:func:`mlo.preprocess.track_bottom`, interpolated over pings where none is
    found), the recorded one is kept as coordinate ``altitude_recorded`` and
    ``attrs["altitude_source"]`` says which is used.
    """
    _check_open_arguments(
        block_pings=block_pings,
        port_order=port_order,
        nonfinite=nonfinite,
        frequency_hz=frequency_hz,
        sound_speed_m_s=sound_speed_m_s,
    )
    max_leg_bytes = validate_limit(max_leg_bytes)
    path = Path(path)
    index = index_xtf(path, channels=channels)
    nav, keep, nav_attrs, missing = _navigation(index, crs)
    kept = np.arange(index.headers.shape[0])[keep]
    headers = index.headers[keep]
    chan = index.chan_headers[keep]
    n_bad = _count_nonfinite(index, keep, kept, nonfinite)
    sound = _sound_speed(headers, sound_speed_m_s, path)
    grid = _range_grid(chan, kept, nav, sound, index.n_samples, path)
    frequency, freq_source = _frequency(index, chan, frequency_hz, path)
    intensity = _lazy_intensity(
        index, keep, block_pings=block_pings, port_order=port_order, nonfinite=nonfinite
    )
    attrs: dict[str, Any] = {
        "frequency_hz": float(frequency),
        "sound_speed_m_s": sound.speed,
        "slant_range_max_m": grid.r_max,
        **_file_attrs(index, leg_id=leg_id, port_order=port_order),
        "nonfinite_samples": n_bad,
        "sound_speed_source": sound.source,
        "slant_range_source": grid.source,
        "frequency_source": freq_source,
        "time_delay_range_m": grid.r0,
        "layback_m": float(np.median(headers["Layback"].astype(np.float64))),
        "packet_counts": ", ".join(f"{k}={v}" for k, v in index.packet_counts.items()),
        **nav_attrs,
    }
    ds = make_leg(intensity, slant_range=grid.slant_range, nav=nav, attrs=attrs)
    ds = _with_ping_numbers(ds, kept, headers)
    params = {
        "block_pings": int(block_pings),
        "leg_id": leg_id,
        "channels": channels,
        "port_order": port_order,
        "nonfinite": nonfinite,
        "crs": None if crs is None else str(crs),
        "frequency_hz": frequency_hz,
        "sound_speed_m_s": sound_speed_m_s,
        "max_leg_bytes": max_leg_bytes,
    }
    stamp(ds, "io.open_xtf", params)
    # the limit travels with the leg: preprocessing checks its own image against it
    ds.attrs["max_leg_bytes"] = float("inf") if max_leg_bytes is None else float(max_leg_bytes)
    validate_leg(ds, path=str(path))
    # The memory the leg will take downstream, before any of it is read.
    _check_leg_budget(
        ds,
        nav,
        grid.slant_range,
        block_pings=int(block_pings),
        max_leg_bytes=max_leg_bytes,
        path=path,
    )
    ds, notes = _repairs(ds, headers, nav, nav_attrs, missing=missing, n_bad=n_bad, sound=sound)
    # the warnings also travel with the leg: a warning raised in a worker process or
    # thread never reaches the user, the leg's attrs reach the run summary
    ds.attrs["open_warnings"] = "\n".join(notes)
    return ds

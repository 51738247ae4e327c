"""open_xtf: the real Iver2 leg, and hand-built XTF files with known contents."""

from __future__ import annotations

import ctypes
import struct
import warnings
from pathlib import Path

import numpy as np
import pyproj
import pytest
import pyxtf

from mlo.errors import NavigationError, SonarDataError
from mlo.io import NavigationRepairWarning, open_xtf
from mlo.io.xtf import (
    FILE_HEADER_SIZE,
    KNOT_M_S,
    PING_CHAN_DTYPE,
    PING_CHAN_SIZE,
    PING_HEADER_DTYPE,
    PING_HEADER_SIZE,
)
from mlo.leg import validate_leg

T0 = np.datetime64("2021-06-30T23:59:59.00", "ns")


def raw_xtf(
    path: Path,
    *,
    n_pings: int = 20,
    n_samples: int = 32,
    chan_types: tuple[int, ...] = (1, 2),
    data: np.ndarray | None = None,
    x: np.ndarray | None = None,
    y: np.ndarray | None = None,
    nav_units: int = 3,
    projection: bytes = b"",
    ship_only: bool = False,
    sample_format: int = 3,
    sample_dtype: str = "<u2",
    slant_range: float | np.ndarray = 30.0,
    time_delay: float = 0.0,
    sound_velocity: float = 750.0,
    chan_freq_khz: float = 600.0,
    ping_freq_khz: int = 600,
    times_cs: np.ndarray | None = None,
    heading: np.ndarray | None = None,
    n_sonar_channels: int | None = None,
    altitude: np.ndarray | None = None,
) -> Path:
    """Write an XTF file with pyxtf's own structures (independent of mlo's writer).

    ``data[c, i]`` is what is stored for channel ``c`` of ping ``i``, in storage order.
    """
    n_chan = len(chan_types)
    dtype = np.dtype(sample_dtype)
    if data is None:
        data = np.arange(n_chan * n_pings * n_samples).reshape(n_chan, n_pings, n_samples) % 4000
    data = np.asarray(data).astype(dtype)
    x = -68.8 + np.arange(n_pings) * 1e-5 if x is None else np.asarray(x, dtype=float)
    y = 48.4 + np.arange(n_pings) * 2e-5 if y is None else np.asarray(y, dtype=float)
    heading = np.full(n_pings, 10.0) if heading is None else heading
    altitude = 5.0 + 0.1 * np.arange(n_pings) if altitude is None else np.asarray(altitude)
    times_cs = np.arange(n_pings) * 13 if times_cs is None else times_cs
    sr = np.broadcast_to(np.asarray(slant_range, dtype=float), (n_pings,))
    fh = pyxtf.XTFFileHeader()
    fh.SonarName = b"RAWTEST"
    fh.NavUnits = nav_units
    fh.NumberOfSonarChannels = n_chan if n_sonar_channels is None else n_sonar_channels
    for i, b in enumerate(projection):
        fh.ProjectionType[i] = b
    for c, kind in enumerate(chan_types):
        info = fh.ChanInfo[c]
        info.TypeOfChannel = kind
        info.SubChannelNumber = c
        info.BytesPerSample = dtype.itemsize
        info.SampleFormat = sample_format
        info.Frequency = chan_freq_khz
        info.ChannelName = f"CH{c}".encode()
    chunks = [bytes(fh)]
    for i in range(n_pings):
        p = pyxtf.XTFPingHeader()
        t = (T0 + np.timedelta64(int(times_cs[i]) * 10, "ms")).astype("datetime64[us]").item()
        p.Year, p.Month, p.Day = t.year, t.month, t.day
        p.Hour, p.Minute, p.Second = t.hour, t.minute, t.second
        p.HSeconds = t.microsecond // 10_000
        p.PingNumber = 1000 + i
        p.SoundVelocity = sound_velocity
        if ship_only:
            p.ShipXcoordinate, p.ShipYcoordinate = x[i], y[i]
        else:
            p.SensorXcoordinate, p.SensorYcoordinate = x[i], y[i]
        p.SensorSpeed = 2.0
        p.SensorHeading = heading[i]
        p.SensorPrimaryAltitude = altitude[i]
        p.SensorDepth = 20.0
        p.SensorPitch = 1.0
        p.SensorRoll = -1.0
        p.NumChansToFollow = n_chan
        p.ping_chan_headers = []
        p.data = []
        for c in range(n_chan):
            ch = pyxtf.XTFPingChanHeader()
            ch.ChannelNumber = c
            ch.SlantRange = sr[i]
            ch.TimeDelay = time_delay
            ch.TimeDuration = 0.04
            ch.Frequency = ping_freq_khz
            ch.NumSamples = n_samples
            p.ping_chan_headers.append(ch)
            p.data.append(data[c, i].tobytes())
        p.NumBytesThisRecord = ctypes.sizeof(p) + n_chan * (64 + n_samples * dtype.itemsize)
        chunks.append(p.to_bytes())
    path.write_bytes(b"".join(chunks))
    return path


def rewrite_pings(src: Path, dst: Path, *, ping=None, chan=None) -> Path:
    """Copy an XTF file with its ping headers and ping channel headers edited in place.

    ``ping(i, header)`` and ``chan(i, c, channel_header)`` are called for the i-th sonar
    ping (and its c-th channel) with numpy records (``PING_HEADER_DTYPE``,
    ``PING_CHAN_DTYPE``) that write through to the copy, e.g. ``header["HSeconds"] = 0``.
    """
    buf = bytearray(Path(src).read_bytes())
    info_at = pyxtf.XTFFileHeader.ChanInfo.offset
    info_size = ctypes.sizeof(pyxtf.XTFChanInfo)
    bps_at = pyxtf.XTFChanInfo.BytesPerSample.offset
    pos, i = FILE_HEADER_SIZE, 0
    while pos + 14 <= len(buf):
        _magic, kind, _sub, n_chans, n_bytes = struct.unpack_from("<HBBH4xI", buf, pos)
        if kind == int(pyxtf.XTFHeaderType.sonar):
            if ping is not None:
                ping(i, np.ndarray((), PING_HEADER_DTYPE, buffer=buf, offset=pos))
            off = pos + PING_HEADER_SIZE
            for c in range(n_chans):
                header = np.ndarray((), PING_CHAN_DTYPE, buffer=buf, offset=off)
                number = int(header["ChannelNumber"])
                n_samples = int(header["NumSamples"])
                bps = buf[info_at + number * info_size + bps_at]
                if chan is not None:
                    chan(i, c, header)
                off += PING_CHAN_SIZE + n_samples * bps
            i += 1
        pos += n_bytes
    Path(dst).write_bytes(bytes(buf))
    return Path(dst)


# --------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def scotsman_leg(scotsman_xtf):
    with pytest.warns(NavigationRepairWarning, match=r"1 of 461 pings: 0 interpolated.*1 dropped"):
        return open_xtf(scotsman_xtf, block_pings=100)


@pytest.mark.realdata
def test_real_leg_shape_and_ping_accounting(scotsman_leg, scotsman_xtf):
    leg = validate_leg(scotsman_leg)
    assert leg.sizes == {"side": 2, "ping": 460, "sample": 1024}
    assert leg.attrs["n_pings_file"] == 461
    assert leg.attrs["nav_pings_dropped"] == 1
    assert leg.attrs["nav_pings_dropped_start"] == 1
    assert leg.attrs["nav_pings_repaired"] == 0
    # the warning's message travels with the leg (to the run summary of a worker's leg)
    assert "1 of 461 pings: 0 interpolated" in leg.attrs["open_warnings"]
    assert str(scotsman_xtf) in leg.attrs["open_warnings"]
    # every file ping is either in the leg or counted as dropped
    np.testing.assert_array_equal(leg["file_ping"].values, np.arange(1, 461))
    assert leg.sizes["ping"] + leg.attrs["nav_pings_dropped"] == leg.attrs["n_pings_file"]
    assert leg["intensity"].chunks[1] == (100, 100, 100, 100, 60)
    assert leg.attrs["source"] == str(scotsman_xtf)
    assert leg.attrs["leg_id"] == "scotsman-iver2"
    assert leg.attrs["sonar"] == "HDS"
    assert (leg.attrs["port_channel_name"], leg.attrs["starboard_channel_name"]) == (
        "PORT",
        "STARBOARD",
    )


@pytest.mark.realdata
def test_real_leg_geometry_and_units(scotsman_leg):
    leg = scotsman_leg
    assert leg.attrs["slant_range_max_m"] == pytest.approx(29.98, abs=0.01)
    assert leg["slant_range"].values[-1] < 29.99
    assert leg.attrs["frequency_hz"] == 600_000.0
    assert leg.attrs["sound_speed_m_s"] == 1500.0  # SoundVelocity 750 doubled
    alt = leg["altitude"].values
    assert alt.min() == pytest.approx(2.63, abs=0.01)
    assert alt.max() == pytest.approx(11.45, abs=0.01)
    assert 47.0 < leg["lat"].values.mean() < 49.0  # St. Lawrence estuary
    assert -70.0 < leg["lon"].values.mean() < -68.0
    span = (leg["time"].values[-1] - leg["time"].values[0]) / np.timedelta64(1, "s")
    assert span == pytest.approx(52.1)
    # speed: knots in the file; in m/s it matches the distance run over the time taken
    geod = pyproj.Geod(ellps="WGS84")
    _, _, dist = geod.inv(leg["lon"][0], leg["lat"][0], leg["lon"][-1], leg["lat"][-1])
    assert leg["speed"].values.mean() == pytest.approx(dist / span, rel=0.05)


@pytest.mark.realdata
def test_real_leg_sample_zero_is_at_the_sonar_on_both_sides(scotsman_xtf, scotsman_leg):
    """Water column (slant range < altitude) is dark, seabed beyond it bright, on both sides."""

    def contrast(leg):
        sr = leg["slant_range"].values[None, :]
        alt = leg["altitude"].values[:, None]
        water = (sr > 1.0) & (sr < 0.8 * alt)
        seabed = (sr > 1.3 * alt) & (sr < 2.0 * alt)
        out = []
        for side in range(2):
            img = leg["intensity"].values[side]
            out.append(np.median(img[seabed]) / np.median(img[water]))
        return out

    port, stbd = contrast(scotsman_leg)
    assert port > 10 and stbd > 10
    with pytest.warns(NavigationRepairWarning):
        unflipped = open_xtf(scotsman_xtf, port_order="near_to_far")
    port_wrong, stbd_same = contrast(unflipped)
    assert port_wrong < 1.0
    assert stbd_same == pytest.approx(stbd)


@pytest.mark.realdata
def test_real_leg_intensity_matches_pyxtf(scotsman_xtf, scotsman_leg):
    _, packets = pyxtf.xtf_read(str(scotsman_xtf))
    pings = packets[pyxtf.XTFHeaderType.sonar]
    port = np.array([p.data[0] for p in pings])[1:, ::-1]
    stbd = np.array([p.data[1] for p in pings])[1:]
    values = scotsman_leg["intensity"].values
    np.testing.assert_array_equal(values[0], port)
    np.testing.assert_array_equal(values[1], stbd)
    heading = np.array([p.SensorHeading for p in pings[1:]], dtype=np.float32)
    np.testing.assert_array_equal(scotsman_leg["heading"].values, heading)
    speed = np.array([p.SensorSpeed for p in pings[1:]], dtype=np.float64) * KNOT_M_S
    np.testing.assert_allclose(scotsman_leg["speed"].values, speed)


# --------------------------------------------------------------------------- built files


def test_channels_assigned_from_channel_table_not_position(tmp_path):
    """Table order subbottom, starboard, port: channel 2 is port, 1 is starboard."""
    n, ns = 6, 16
    data = np.stack(
        [
            np.full((n, ns), 7),
            np.arange(n * ns).reshape(n, ns),
            5000 + np.arange(n * ns).reshape(n, ns),
        ]
    )
    path = raw_xtf(tmp_path / "c.xtf", chan_types=(0, 2, 1), data=data, n_pings=n, n_samples=ns)
    leg = open_xtf(path)
    assert (leg.attrs["port_channel"], leg.attrs["starboard_channel"]) == (2, 1)
    np.testing.assert_array_equal(leg["intensity"].values[0], data[2][:, ::-1])
    np.testing.assert_array_equal(leg["intensity"].values[1], data[1])
    chosen = open_xtf(path, channels=(2, 1))
    np.testing.assert_array_equal(chosen["intensity"].values, leg["intensity"].values)
    with pytest.raises(SonarDataError, match=r"channel 0 is not a port channel"):
        open_xtf(path, channels=(0, 1))


def test_missing_navigation_interpolated_in_time_and_dropped_at_ends(tmp_path):
    n = 12
    times_cs = np.array([0, 10, 20, 30, 45, 60, 90, 100, 110, 120, 130, 140])
    t = times_cs / 100.0
    x = -68.8 + 1e-4 * t
    y = 48.4 + 2e-4 * t**2
    heading = (355.0 + 2.0 * times_cs / 10) % 360  # crosses north between pings 2 and 4
    x_bad, y_bad = x.copy(), y.copy()
    for i in (0, 4, 5, 11):
        x_bad[i] = y_bad[i] = 0.0
    path = raw_xtf(
        tmp_path / "n.xtf", n_pings=n, x=x_bad, y=y_bad, times_cs=times_cs, heading=heading
    )
    with pytest.warns(NavigationRepairWarning, match=r"4 of 12 pings: 2 interpolated in time, 2"):
        leg = open_xtf(path)
    assert leg.sizes["ping"] == 10
    assert leg.attrs["nav_pings_repaired"] == 2
    assert leg.attrs["nav_pings_dropped"] == 2
    np.testing.assert_array_equal(leg["file_ping"].values, np.arange(1, 11))
    np.testing.assert_array_equal(leg["ping_number"].values, 1000 + np.arange(1, 11))
    # pings 4, 5 interpolated linearly in time between ping 3 (t=0.30) and 6 (t=0.90)
    w = (t[[4, 5]] - 0.30) / 0.60
    np.testing.assert_allclose(leg["lon"].values[[3, 4]], x[3] + w * (x[6] - x[3]), rtol=1e-12)
    np.testing.assert_allclose(leg["lat"].values[[3, 4]], y[3] + w * (y[6] - y[3]), rtol=1e-12)
    # heading interpolated across 360 -> 0: 1 deg at t=.3 to 13 deg at t=.9
    expected_heading = (heading[3] + w * ((heading[6] - heading[3]) % 360)) % 360
    np.testing.assert_allclose(leg["heading"].values[[3, 4]], expected_heading, atol=1e-4)
    # attitude fields of the repaired pings are interpolated too (they were valid here)
    np.testing.assert_allclose(leg["altitude"].values[[3, 4]], 5.0 + 0.1 * (3 + w * 3), atol=1e-5)


def test_negative_altitude_counts_as_missing(tmp_path):
    path = raw_xtf(tmp_path / "alt.xtf", n_pings=6)
    raw = bytearray(path.read_bytes())
    ping = (len(raw) - 1024) // 6
    offset = 1024 + 2 * ping + pyxtf.XTFPingHeader.SensorPrimaryAltitude.offset
    raw[offset : offset + 4] = np.float32(-1.0).tobytes()
    path.write_bytes(bytes(raw))
    with pytest.warns(NavigationRepairWarning, match="1 of 6 pings: 1 interpolated"):
        leg = open_xtf(path)
    assert leg["altitude"].values[2] == pytest.approx(5.2)  # 5.0 + 0.1 * ping


def test_longitude_interpolated_across_the_antimeridian(tmp_path):
    x = np.array([179.9998, 179.9999, 0.0, -179.9999, -179.9998])
    y = np.array([10.0, 10.0, 0.0, 10.0, 10.0])
    heading = np.array([358.0, 359.0, 0.0, 1.0, 2.0])
    times_cs = np.arange(5) * 10
    path = raw_xtf(tmp_path / "a.xtf", n_pings=5, x=x, y=y, heading=heading, times_cs=times_cs)
    with pytest.warns(NavigationRepairWarning, match="1 interpolated"):
        leg = open_xtf(path)
    assert abs(abs(leg["lon"].values[2]) - 180.0) < 1e-9
    assert -180.0 <= leg["lon"].values[2] < 180.0
    assert leg["lat"].values[2] == pytest.approx(10.0)
    # the missing ping's heading (recorded as 0 with the zero position) is interpolated too
    assert leg["heading"].values[2] == pytest.approx(0.0, abs=1e-9)  # 359 -> 1 via north


def test_projected_navigation_uses_file_projection(tmp_path):
    crs = pyproj.CRS("EPSG:32619")
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    lon = -68.8 + np.arange(8) * 1e-4
    lat = 48.4 + np.arange(8) * 1e-4
    e, nn = to_utm.transform(lon, lat)
    path = raw_xtf(tmp_path / "p.xtf", n_pings=8, x=e, y=nn, nav_units=0, projection=b"EPSG:32619")
    leg = open_xtf(path)
    np.testing.assert_allclose(leg["lon"].values, lon, atol=1e-9)
    np.testing.assert_allclose(leg["lat"].values, lat, atol=1e-9)
    assert "32619" in leg.attrs["nav_crs"]
    bare = raw_xtf(tmp_path / "q.xtf", n_pings=8, x=e, y=nn, nav_units=0)
    with pytest.raises(NavigationError, match=r"q\.xtf: .*projected units.*names no projection"):
        open_xtf(bare)
    given = open_xtf(bare, crs="EPSG:32619")
    np.testing.assert_allclose(given["lat"].values, lat, atol=1e-9)


def test_ship_position_used_when_sensor_position_absent(tmp_path):
    path = raw_xtf(tmp_path / "s.xtf", ship_only=True)
    leg = open_xtf(path)
    assert leg.attrs["nav_source"] == "ship"
    np.testing.assert_allclose(leg["lat"].values, 48.4 + np.arange(20) * 2e-5)


def test_time_delay_offsets_the_sample_grid(tmp_path):
    # recording starts 2 ms after transmit: first sample edge at 1500 * 0.002 / 2 = 1.5 m
    path = raw_xtf(tmp_path / "d.xtf", time_delay=0.002, slant_range=33.5, n_samples=64)
    leg = open_xtf(path)
    sr = leg["slant_range"].values
    assert sr[0] == pytest.approx(1.5 + 0.25)
    assert sr[-1] == pytest.approx(33.5 - 0.25)


def test_frequency_and_sound_speed_fallbacks(tmp_path):
    path = raw_xtf(tmp_path / "f.xtf", chan_freq_khz=0.0, ping_freq_khz=455)
    leg = open_xtf(path)
    assert leg.attrs["frequency_hz"] == 455_000.0
    assert leg.attrs["frequency_source"] == "ping channel headers (kHz)"
    silent = raw_xtf(tmp_path / "v.xtf", sound_velocity=0.0)
    with pytest.raises(SonarDataError, match=r"v\.xtf: .*no sound speed"):
        open_xtf(silent)
    assert open_xtf(silent, sound_speed_m_s=1480.0).attrs["sound_speed_m_s"] == 1480.0


def test_block_size_does_not_change_values(tmp_path):
    rng = np.random.default_rng(11)
    data = rng.integers(0, 65535, size=(2, 23, 40))
    path = raw_xtf(tmp_path / "b.xtf", data=data, n_pings=23, n_samples=40)
    whole = open_xtf(path, block_pings=1000)["intensity"].values
    for block in (1, 5, 22):
        leg = open_xtf(path, block_pings=block)
        assert max(leg["intensity"].chunks[1]) == block
        np.testing.assert_array_equal(leg["intensity"].values, whole)


def test_invalid_arguments_are_rejected_with_choices(tmp_path):
    path = raw_xtf(tmp_path / "a.xtf")
    with pytest.raises(
        ValueError, match=r"port_order must be one of \('far_to_near', 'near_to_far'\)"
    ):
        open_xtf(path, port_order="auto")
    with pytest.raises(ValueError, match=r"nonfinite must be one of \('error', 'mask'\)"):
        open_xtf(path, nonfinite="zero")
    with pytest.raises(ValueError, match="block_pings must be a positive integer"):
        open_xtf(path, block_pings=0)


def test_no_warning_for_clean_files(tmp_path):
    path = raw_xtf(tmp_path / "w.xtf")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        open_xtf(path)


# --------------------------------------------------------------------------- mlo info


def _cli_main():
    """pipeline.cli.main, once every command module it loads exists (built in parallel)."""
    import importlib.util

    from pipeline import cli

    missing = [
        m
        for m, _ in cli.COMMANDS.values()
        if importlib.util.find_spec(f"pipeline.commands.{m}") is None
    ]
    if missing:
        pytest.skip(f"pipeline.cli builds every subcommand; not yet present: {missing}")
    return cli.main


def _info(path, *extra):
    """Run ``mlo info`` through its module's own parser (independent of other commands)."""
    import argparse

    from pipeline.commands import info

    parser = argparse.ArgumentParser()
    info.add_arguments(parser)
    return info.run(parser.parse_args([str(path), *extra]))


@pytest.mark.realdata
def test_info_on_the_real_leg(scotsman_xtf, capsys):
    assert _info(scotsman_xtf) == 0
    out = capsys.readouterr().out
    assert "sonar       HDS" in out
    assert "port = channel 0 (PORT), starboard = channel 1 (STARBOARD)" in out
    assert "460 in the leg of 461 in the file; 1024 samples per side" in out
    assert "slant range 29.98 m" in out
    assert "600 kHz" in out
    assert "fixes on 460 of 461 pings (99.8%); repaired 0" in out
    assert "dropped 1 at the ends" in out
    assert "2013-09-10T21:13:08.130 .. 2013-09-10T21:14:00.230 UTC (52.1 s" in out
    assert "extent      lat 48.4454" in out
    assert "altitude 2.63 .. 11.45 m" in out


def test_info_json_on_a_built_file(tmp_path, capsys):
    import json

    n = 12
    x = -68.8 + np.arange(n) * 1e-5
    y = 48.4 + np.arange(n) * 1e-5
    x[5] = y[5] = 0.0
    path = raw_xtf(tmp_path / "j.xtf", n_pings=n, x=x, y=y, ping_freq_khz=455, chan_freq_khz=455.0)
    assert _info(path, "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pings_in_file"] == 12
    assert summary["pings_in_leg"] == 12
    assert summary["nav_pings_repaired"] == 1
    assert summary["nav_pings_with_fix"] == 11
    assert summary["frequency_hz"] == 455_000.0
    assert summary["lat_min"] == pytest.approx(48.4)
    assert summary["lat_max"] == pytest.approx(48.4 + 11e-5)
    assert summary["duration_s"] == pytest.approx(11 * 0.13)
    assert "1 interpolated in time" in summary["notes"][0]


def test_info_through_the_cli(tmp_path, capsys):
    main = _cli_main()
    path = raw_xtf(tmp_path / "cli.xtf")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"file        {path}" in out
    assert "20 in the leg of 20 in the file; 32 samples per side (uint16)" in out
    assert main(["info", str(tmp_path / "missing.xtf")]) == 2
    assert "missing.xtf: no such file" in capsys.readouterr().err


def test_other_packets_between_pings_are_skipped(tmp_path):
    """Attitude, notes and unknown vendor packets interleaved: pings unevenly spaced."""
    n, ns = 10, 24
    rng = np.random.default_rng(12)
    data = rng.integers(0, 65535, size=(2, n, ns))
    plain = raw_xtf(tmp_path / "plain.xtf", n_pings=n, n_samples=ns, data=data).read_bytes()
    ping = (len(plain) - 1024) // n
    attitude = pyxtf.XTFAttitudeData()
    attitude.NumBytesThisRecord = ctypes.sizeof(attitude)
    notes = pyxtf.XTFNotesHeader()
    notes.NumBytesThisRecord = ctypes.sizeof(notes)
    vendor = pyxtf.XTFPacketStart()
    vendor.HeaderType = 199
    vendor.NumBytesThisRecord = ctypes.sizeof(vendor) + 37
    extras = [bytes(attitude), bytes(notes), bytes(vendor) + bytes(37)]
    parts = [plain[:1024]]
    for i in range(n):
        parts.append(extras[i % 3] * (i % 4))
        parts.append(plain[1024 + i * ping : 1024 + (i + 1) * ping])
    path = tmp_path / "mixed.xtf"
    path.write_bytes(b"".join(parts))
    leg = open_xtf(path, block_pings=4)
    np.testing.assert_array_equal(leg["intensity"].values[1], data[1])
    np.testing.assert_array_equal(leg["intensity"].values[0], data[0][:, ::-1])
    counts = dict(item.split("=") for item in leg.attrs["packet_counts"].split(", "))
    assert counts["sonar"] == "10"
    assert int(counts["attitude"]) + int(counts["notes"]) + int(
        counts["custom_vendor_data"]
    ) == sum(i % 4 for i in range(n))

"""Bad input to open_xtf: each case a clear MLOError naming the file and the problem."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.errors import MLOError, NavigationError, SonarDataError, XTFFormatError
from mlo.io import SonarDataWarning, XTFFileNotFoundError, open_xtf
from tests.mlo.test_io_xtf import raw_xtf


def _raises(path, error, pattern, **kw):
    """open_xtf(path) raises ``error`` whose message starts with the path and names the problem."""
    with pytest.raises(error, match=pattern) as info:
        open_xtf(path, **kw)
    exc = info.value
    assert isinstance(exc, MLOError)
    assert str(exc).startswith(f"{path}: ")
    assert exc.path == path
    # raised by mlo with no chained pyxtf/numpy exception
    assert exc.__cause__ is None
    assert exc.__context__ is None or exc.__suppress_context__
    return exc


def test_missing_file(tmp_path):
    path = tmp_path / "nope.xtf"
    exc = _raises(path, XTFFileNotFoundError, "no such file")
    assert isinstance(exc, FileNotFoundError)
    assert isinstance(exc, XTFFormatError)


def test_directory_is_not_a_file(tmp_path):
    _raises(tmp_path, XTFFormatError, "not a regular file")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.xtf"
    path.write_bytes(b"")
    _raises(path, XTFFormatError, r"empty file \(0 bytes\)")


def test_not_xtf(tmp_path):
    path = tmp_path / "image.xtf"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(2000))
    _raises(path, XTFFormatError, r"not an XTF file: first byte is 0x89.*0x7B")


def test_truncated_inside_the_file_header(tmp_path):
    path = raw_xtf(tmp_path / "h.xtf")
    path.write_bytes(path.read_bytes()[:700])
    _raises(path, XTFFormatError, r"truncated: the file is 700 bytes.*1024-byte XTF file header")


def test_truncated_inside_a_ping(tmp_path):
    path = raw_xtf(tmp_path / "t.xtf", n_pings=10, n_samples=32)
    raw = path.read_bytes()
    ping = (len(raw) - 1024) // 10
    path.write_bytes(raw[: 1024 + 6 * ping + 100])
    _raises(
        path,
        XTFFormatError,
        r"truncated: packet 6 at byte \d+ needs \d+ bytes.*after 6 sonar pings",
    )


def test_truncated_inside_a_packet_start(tmp_path):
    path = raw_xtf(tmp_path / "s.xtf", n_pings=4)
    raw = path.read_bytes()
    path.write_bytes(raw + raw[1024:1030])
    _raises(path, XTFFormatError, r"truncated: the file ends 6 bytes into packet 4")


def test_corrupt_packet_marker(tmp_path):
    path = raw_xtf(tmp_path / "m.xtf", n_pings=5)
    raw = bytearray(path.read_bytes())
    ping = (len(raw) - 1024) // 5
    raw[1024 + 2 * ping : 1024 + 2 * ping + 2] = b"\x00\x00"
    path.write_bytes(bytes(raw))
    _raises(
        path, XTFFormatError, r"corrupt: packet 2 at byte \d+ starts with 0x0000 instead of.*0xFACE"
    )


def test_no_sonar_channels(tmp_path):
    # a file whose channel table holds only subbottom and bathymetry channels
    path = raw_xtf(tmp_path / "b.xtf", chan_types=(0, 3))
    _raises(
        path,
        SonarDataError,
        r"no sidescan channels: no port and starboard channel.*0: type 0 'CH0', 1: type 3",
    )


def test_one_sided_file(tmp_path):
    path = raw_xtf(tmp_path / "p.xtf", chan_types=(1,), data=np.ones((1, 20, 32)))
    _raises(path, SonarDataError, r"no sidescan channels: no starboard channel")


def test_no_pings(tmp_path):
    path = raw_xtf(tmp_path / "z.xtf")
    path.write_bytes(path.read_bytes()[:1024])
    _raises(
        path, SonarDataError, r"no sonar pings with port and starboard data \(packets found: none\)"
    )


def test_no_usable_navigation(tmp_path):
    path = raw_xtf(tmp_path / "n.xtf", x=np.zeros(20), y=np.zeros(20))
    _raises(path, NavigationError, r"no usable navigation: 0 of 20 sonar pings have a position")


def test_latlon_units_with_projected_values(tmp_path):
    x = 500_000.0 + np.arange(20)
    y = 5_360_000.0 + np.arange(20)
    path = raw_xtf(tmp_path / "u.xtf", x=x, y=y)
    _raises(path, NavigationError, r"lat/lon \(NavUnits 3\) but every position is outside")


def test_unknown_projection(tmp_path):
    path = raw_xtf(
        tmp_path / "j.xtf",
        x=500_000.0 + np.arange(20),
        y=np.full(20, 5e6),
        nav_units=0,
        projection=b"MYGRID",
    )
    _raises(
        path, NavigationError, r"ProjectionType 'MYGRID' is not a projection pyproj understands"
    )


def test_nan_and_inf_samples(tmp_path):
    data = np.ones((2, 20, 32), dtype=np.float32)
    data[0, 3, 5] = np.nan
    data[1, 7, 0] = np.inf
    data[1, 7, 1] = -np.inf
    path = raw_xtf(tmp_path / "f.xtf", data=data, sample_format=5, sample_dtype="<f4")
    _raises(
        path,
        SonarDataError,
        r"3 non-finite \(NaN or inf\) samples in 2 pings \(first: ping 3\).*nonfinite='mask'",
    )
    # `mlo run` users set it in the configuration file, not as a keyword
    exc = _raises(path, SonarDataError, "non-finite")
    assert 'in `mlo run`: set `[io] nonfinite = "mask"` in the configuration file' in str(exc)
    # the documented repair: keep them as NaN, counted and warned
    with pytest.warns(SonarDataWarning, match="3 non-finite samples kept as NaN"):
        leg = open_xtf(path, nonfinite="mask")
    values = leg["intensity"].values
    assert leg.attrs["nonfinite_samples"] == 3
    assert np.isnan(values).sum() == 3
    assert np.isnan(values[0, 3, 32 - 1 - 5])  # port reversed to near-to-far
    assert np.isnan(values[1, 7, :2]).all()
    assert np.isfinite(values).sum() == values.size - 3


def test_sample_count_changes(tmp_path):
    path = raw_xtf(tmp_path / "g.xtf", n_pings=6, n_samples=16)
    raw = bytearray(path.read_bytes())
    # rewrite the file with ping 4 carrying 8 samples per channel instead of 16
    small = raw_xtf(tmp_path / "g8.xtf", n_pings=6, n_samples=8).read_bytes()
    big_ping = (len(raw) - 1024) // 6
    small_ping = (len(small) - 1024) // 6
    mixed = (
        raw[: 1024 + 4 * big_ping]
        + small[1024 + 4 * small_ping : 1024 + 5 * small_ping]
        + raw[1024 + 5 * big_ping :]
    )
    path.write_bytes(bytes(mixed))
    _raises(
        path,
        SonarDataError,
        r"number of samples changes within the leg.*\(16, 16\) at ping 0, \(8, 8\) at ping 4",
    )


def test_slant_range_changes(tmp_path):
    sr = np.where(np.arange(20) < 12, 30.0, 50.0)
    path = raw_xtf(tmp_path / "r.xtf", slant_range=sr)
    _raises(
        path,
        SonarDataError,
        r"slant range changes within the leg \(30\.000\.\.50\.000 m.*first ping 12\)",
    )


def test_more_than_six_channels(tmp_path):
    path = raw_xtf(tmp_path / "c.xtf", n_sonar_channels=7)
    _raises(path, XTFFormatError, r"7 channels in the file header.*more than 6 channels")


def test_truncated_after_opening_is_reported_on_read(tmp_path):
    path = raw_xtf(tmp_path / "late.xtf", n_pings=10)
    leg = open_xtf(path, block_pings=4)
    path.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(XTFFormatError, match=r"late\.xtf: truncated since it was indexed"):
        leg["intensity"].values  # noqa: B018


def test_cli_reports_errors_without_traceback(tmp_path, capsys):
    from tests.mlo.test_io_xtf import _cli_main

    main = _cli_main()
    path = tmp_path / "bad.xtf"
    # starts with "{" = 0x7B, XTF's magic byte: the header check must still catch it
    path.write_bytes(b'{"json": "not really an xtf"}' * 100)
    code = main(["info", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(f"mlo info: error: {path}: ")
    assert "Traceback" not in err

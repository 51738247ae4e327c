"""open_xtf refuses header values that would size arrays no sidescan makes, before allocating.

Regression: a 2 MB copy of the Iver2 leg whose ping channel headers claim a 10 km
slant range, with a TimeDelay that keeps the 1024 samples on the last 30 m, opened
without complaint; preprocessing then sized its ground-range grid from 0 to 10 km at
the 0.113 m ping spacing (88 349 pixels per side, 86 per stored sample) and asked
for 5 GB (30 km: 6 GB; 1e7 m: 303 GiB).
"""

from __future__ import annotations

import numpy as np
import pytest

from mlo.errors import MLOError, SonarDataError, SonarDataWarning, XTFFormatError
from mlo.io import open_xtf
from mlo.io.budget import (
    DEFAULT_MAX_LEG_BYTES,
    check_working_set,
    format_bytes,
    ground_range_pixels,
    leg_working_set_bytes,
)
from mlo.io.xtf import MAX_SAMPLES_PER_CHANNEL, MAX_SLANT_RANGE_M
from tests.mlo.test_io_xtf import raw_xtf, rewrite_pings

SOUND = 1500.0  # raw_xtf's SoundVelocity is 750


def _refused(path, error, pattern, **kw):
    with pytest.raises(error, match=pattern) as info:
        open_xtf(path, **kw)
    assert isinstance(info.value, MLOError)
    assert str(info.value).startswith(f"{path}: ")
    return info.value


def _far_window(slant_range_m: float, window_m: float = 30.0) -> float:
    """The TimeDelay that starts the samples ``window_m`` before ``slant_range_m``."""
    return 2.0 * (slant_range_m - window_m) / SOUND


@pytest.mark.parametrize("slant_range", [1e4, 3e4])
def test_slant_range_farther_than_an_echo_returns_between_pings(tmp_path, slant_range):
    path = raw_xtf(
        tmp_path / "far.xtf", slant_range=slant_range, time_delay=_far_window(slant_range)
    )
    _refused(
        path,
        XTFFormatError,
        rf"implausible slant range {slant_range:.6g} m: the pings are 0.13 s apart .*an echo "
        rf"from {slant_range:.6g} m takes {2 * slant_range / SOUND:.4g} s to return",
    )


def test_slant_range_beyond_any_sidescan(tmp_path):
    path = raw_xtf(tmp_path / "e7.xtf", slant_range=1e7, time_delay=_far_window(1e7))
    _refused(
        path,
        XTFFormatError,
        rf"implausible slant range 1e\+07 m .*no sidescan images beyond {MAX_SLANT_RANGE_M:.0f} m",
    )


def test_a_long_range_deep_tow_leg_still_opens(tmp_path):
    # 1 km slant range, one ping every 1.5 s (a 1.33 s echo), 4096 samples: plausible
    n = 10
    path = raw_xtf(
        tmp_path / "deep.xtf",
        n_pings=n,
        n_samples=4096,
        slant_range=1000.0,
        times_cs=np.arange(n) * 150,
        altitude=np.full(n, 200.0),
    )
    leg = open_xtf(path)
    assert leg.attrs["slant_range_max_m"] == pytest.approx(1000.0)


def test_sample_window_on_the_far_edge_of_the_range(tmp_path):
    # the ping rate allows 30 m, but the samples would cover only its last 0.5 m
    path = raw_xtf(tmp_path / "w.xtf", slant_range=30.0, time_delay=_far_window(30.0, 0.5))
    _refused(
        path,
        XTFFormatError,
        r"implausible sample window: the TimeDelay puts the first sample at 29.5 m .*30 m.*"
        r"only 1.67 % of the range",
    )


def test_negative_time_delay(tmp_path):
    path = raw_xtf(tmp_path / "neg.xtf", time_delay=-0.01)
    _refused(path, XTFFormatError, r"TimeDelay .* first sample at -7.5 m.* not negative")


def test_sound_speed_outside_water(tmp_path):
    path = raw_xtf(tmp_path / "c.xtf", sound_velocity=3000.0)
    _refused(
        path,
        XTFFormatError,
        r"implausible sound speed 6000 m/s \(file \(2 x SoundVelocity\)\).*1300 to 1800 m/s"
        r".*pass sound_speed_m_s=",
    )
    assert open_xtf(path, sound_speed_m_s=1500.0).attrs["sound_speed_m_s"] == 1500.0
    with pytest.raises(ValueError, match=r"sound_speed_m_s must be a sound speed in water"):
        open_xtf(path, sound_speed_m_s=15000.0)


def test_a_file_that_stores_the_full_sound_speed_is_read_with_a_warning(tmp_path):
    """Against XTF's convention (half the speed), some writers store the full speed."""
    path = raw_xtf(tmp_path / "c.xtf", sound_velocity=1500.0)
    with pytest.warns(SonarDataWarning, match="SoundVelocity 1500 m/s is the full sound speed"):
        leg = open_xtf(path)
    assert leg.attrs["sound_speed_m_s"] == 1500.0
    assert "full sound speed" in leg.attrs["open_warnings"]


def test_more_samples_per_channel_than_any_sidescan(tmp_path):
    n_samples = MAX_SAMPLES_PER_CHANNEL + 1
    data = np.zeros((2, 3, n_samples), dtype=np.uint8)
    path = raw_xtf(
        tmp_path / "ns.xtf",
        n_pings=3,
        n_samples=n_samples,
        data=data,
        sample_format=8,
        sample_dtype="u1",
    )
    _refused(path, XTFFormatError, rf"implausible sample count: {n_samples} samples per channel")


def test_working_set_over_the_limit_is_refused_before_reading(tmp_path):
    path = raw_xtf(tmp_path / "b.xtf", n_pings=20, n_samples=32)
    exc = _refused(
        path,
        SonarDataError,
        r"the leg would need about .* of memory, more than the limit max_leg_bytes = 1000 B: "
        r"a ground-range image of 20 pings x 2 sides x \d+ pixels",
        max_leg_bytes=1000,
    )
    assert "open_xtf(..., max_leg_bytes=...)" in str(exc)
    assert "`[io] max_leg_bytes`" in str(exc)
    assert open_xtf(path, max_leg_bytes=None).sizes["ping"] == 20
    assert open_xtf(path, max_leg_bytes=np.int64(10**6)).sizes["ping"] == 20


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "4GB", True])
def test_max_leg_bytes_must_be_a_positive_number(tmp_path, bad):
    path = raw_xtf(tmp_path / "a.xtf")
    with pytest.raises(ValueError, match="max_leg_bytes must be a positive number of bytes"):
        open_xtf(path, max_leg_bytes=bad)


def test_the_estimate_of_the_regression_leg():
    """The 10 km header's grid: 88 349 pixels per side, ~5 GB (measured peak 4.93 GB)."""
    n_ground = ground_range_pixels(10_000.0 - 30.0 / 2048, 0.0, 0.11318698167841731)
    assert n_ground == 88349
    need = leg_working_set_bytes(n_pings=460, n_samples=1024, n_ground=n_ground, block_pings=1000)
    assert 4.5e9 < need < 5.5e9
    assert need > DEFAULT_MAX_LEG_BYTES
    with pytest.raises(SonarDataError, match=r"x\.xtf: the leg would need about 4.\d+ GiB"):
        check_working_set(
            n_pings=460,
            n_samples=1024,
            n_ground=n_ground,
            block_pings=1000,
            max_leg_bytes=DEFAULT_MAX_LEG_BYTES,
            path="x.xtf",
        )
    # the real leg itself: a few MB
    small = leg_working_set_bytes(n_pings=460, n_samples=1024, n_ground=263, block_pings=1000)
    assert small < 50 * 2**20


def test_ground_range_pixels_and_format_bytes():
    assert ground_range_pixels(50.0, 30.0, 0.5) == 80
    assert ground_range_pixels(10.0, 20.0, 0.1) == 0  # altitude beyond the range
    assert ground_range_pixels(float("inf"), 0.0, 0.1) == 0
    assert format_bytes(4 * 2**30) == "4 GiB"
    assert format_bytes(800) == "800 B"


# --------------------------------------------------------------------------- real data


def _scotsman_far(scotsman_xtf, tmp_path, slant_range):
    def chan(_i, _c, header):
        old = float(header["SlantRange"])
        header["SlantRange"] = slant_range
        header["TimeDelay"] = 2.0 * (slant_range - old) / SOUND

    return rewrite_pings(scotsman_xtf, tmp_path / f"far_{slant_range:g}.xtf", chan=chan)


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("slant_range", "pattern"),
    [
        (1e4, r"implausible slant range 10000 m: the pings are 0.11 s apart"),
        (3e4, r"implausible slant range 30000 m: the pings are 0.11 s apart"),
        (1e7, r"implausible slant range 1e\+07 m .*no sidescan images beyond"),
    ],
)
def test_real_leg_with_a_long_range_header_is_refused(scotsman_xtf, tmp_path, slant_range, pattern):
    path = _scotsman_far(scotsman_xtf, tmp_path, slant_range)
    _refused(path, XTFFormatError, pattern)


@pytest.mark.realdata
def test_real_leg_opens_within_the_default_limit(scotsman_xtf):
    with pytest.warns(UserWarning, match="1 dropped"):
        leg = open_xtf(scotsman_xtf)
    assert leg.attrs["pings_retimed"] == 0
    assert leg.attrs["altitude_source"] == "recorded (SensorPrimaryAltitude)"
    assert "altitude_recorded" not in leg.coords


def test_preprocessing_checks_its_own_image_against_the_legs_limit(tmp_path):
    """A pixel size chosen for preprocessing can make a larger image than the reader
    checked (at the default pixel): the limit the leg was read with applies there too."""
    from mlo.preprocess import preprocess

    path = raw_xtf(tmp_path / "a.xtf")
    leg = open_xtf(path, max_leg_bytes=1 << 20)  # about 0.1 MB at the default pixel
    assert leg.attrs["max_leg_bytes"] == 1 << 20
    preprocess(leg)  # the default pixel: within the limit
    with pytest.raises(SonarDataError, match=r"a.xtf.*more than the limit.*0.005 m"):
        preprocess(leg, pixel_size_m=0.005)  # about 14 MB
    unlimited = open_xtf(path, max_leg_bytes=None)
    assert unlimited.attrs["max_leg_bytes"] == float("inf")
    preprocess(unlimited, pixel_size_m=0.005)

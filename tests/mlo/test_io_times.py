"""Ping times that repeat, are quantised or out of order; a recorded altitude that is missing.

Regressions on the real Iver2 leg: with the times of every two pings equal, the
along-track pixel came out 0.206 m instead of 0.113 m (41 contacts instead of 17)
and nothing warned; with times quantised to whole seconds (HSeconds 0 on every
ping) the leg was refused by preprocessing (median ping interval 0 s); with the
altitude 0 on every ping it was used as real (10 contacts instead of 17).
"""

from __future__ import annotations

import numpy as np
import pytest

from mlo.errors import NavigationError, XTFFormatError
from mlo.io import NavigationRepairWarning, open_xtf
from mlo.preprocess import ping_spacing_m, track_bottom
from tests.mlo.test_io_xtf import raw_xtf, rewrite_pings

N = 40
#: raw_xtf's pings: 0.11 s apart (in centiseconds) unless told otherwise
CLEAN_CS = np.arange(N) * 11


def _times_s(leg):
    return (leg["time"].values - leg["time"].values[0]).astype(np.int64) * 1e-9


def _open_warned(path, pattern):
    with pytest.warns(NavigationRepairWarning, match=pattern) as record:
        leg = open_xtf(path)
    assert any(str(w.message) in leg.attrs["open_warnings"] for w in record)
    return leg


def test_duplicated_times_are_re_timed_between_their_neighbours(tmp_path):
    pairs = CLEAN_CS // 22 * 22  # pings 2k and 2k+1 carry the time of ping 2k
    path = raw_xtf(tmp_path / "dup.xtf", n_pings=N, times_cs=pairs)
    leg = _open_warned(
        path,
        r"dup\.xtf: 20 of 40 ping times re-timed \(20 repeat the time of the ping before; 0 "
        r"out of time order\): set by linear interpolation in PingNumber",
    )
    t = _times_s(leg)
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(t[::2], pairs[::2] / 100.0, atol=1e-9)  # the good times kept
    np.testing.assert_allclose(t[1:-1:2], CLEAN_CS[1:-1:2] / 100.0, atol=1e-6)  # midpoints
    assert t[-1] == pytest.approx(CLEAN_CS[-1] / 100.0)  # extrapolated at the ping interval
    assert leg.attrs["pings_retimed"] == 20
    clean = open_xtf(raw_xtf(tmp_path / "clean.xtf", n_pings=N, times_cs=CLEAN_CS))
    assert ping_spacing_m(leg) == pytest.approx(ping_spacing_m(clean), rel=1e-6)


def test_times_quantised_to_whole_seconds_use_the_ping_rate(tmp_path):
    quantised = CLEAN_CS // 100 * 100  # HSeconds 0 on every ping, ~9 pings per second
    path = raw_xtf(tmp_path / "q.xtf", n_pings=N, times_cs=quantised)
    leg = _open_warned(
        path, r"q\.xtf: 35 of 40 ping times re-timed .*quantised to whole seconds \(HSeconds 0"
    )
    t = _times_s(leg)
    assert np.all(np.diff(t) > 0)
    # every time within a second of the recorded (floored) one, never before it
    recorded = (quantised - quantised[0]) / 100.0
    assert np.all(t >= recorded - 1e-9) and np.all(t < recorded + 1.0)
    clean = open_xtf(raw_xtf(tmp_path / "clean.xtf", n_pings=N, times_cs=CLEAN_CS))
    assert ping_spacing_m(leg) == pytest.approx(ping_spacing_m(clean), rel=0.03)


def test_a_time_out_of_order_is_re_timed(tmp_path):
    times = CLEAN_CS.copy()
    times[7] = 5  # a stray stamp between pings 0 and 1
    path = raw_xtf(tmp_path / "o.xtf", n_pings=N, times_cs=times)
    leg = _open_warned(path, r"1 of 40 ping times re-timed \(0 repeat .*; 1 out of time order\)")
    np.testing.assert_allclose(_times_s(leg), CLEAN_CS / 100.0, atol=1e-6)


def test_times_that_cannot_be_repaired(tmp_path):
    same = raw_xtf(tmp_path / "s.xtf", n_pings=N, times_cs=np.full(N, 300))
    with pytest.raises(XTFFormatError, match=r"s\.xtf: every one of the 40 sonar pings has"):
        open_xtf(same)
    shuffled = np.random.default_rng(1).permutation(CLEAN_CS)
    scrambled = raw_xtf(tmp_path / "x.xtf", n_pings=N, times_cs=shuffled)
    with pytest.raises(
        XTFFormatError, match=r"x\.xtf: ping times out of order: .* holds only \d+ of the 40"
    ):
        open_xtf(scrambled)
    backwards = raw_xtf(tmp_path / "r.xtf", n_pings=N, times_cs=CLEAN_CS[::-1])
    with pytest.raises(XTFFormatError, match=r"r\.xtf: ping times out of order: .* only 1 of"):
        open_xtf(backwards)


def test_good_times_are_left_alone(tmp_path):
    # uneven but increasing times (a gap of 3 s) are the file's
    times = np.r_[CLEAN_CS[:20], CLEAN_CS[20:] + 300]
    leg = open_xtf(raw_xtf(tmp_path / "g.xtf", n_pings=N, times_cs=times))
    np.testing.assert_allclose(_times_s(leg), times / 100.0, atol=1e-9)
    assert leg.attrs["pings_retimed"] == 0 and leg.attrs["open_warnings"] == ""


# --------------------------------------------------------------------------- altitude


def _seabed(n_pings, n_samples=64, first=12):
    """Stored samples (storage order) with a bottom return at sample ``first`` (slant 30 m)."""
    near_to_far = np.where(np.arange(n_samples) >= first, 100, 1)
    data = np.broadcast_to(near_to_far, (2, n_pings, n_samples)).copy()
    data[0] = data[0, :, ::-1]  # port is stored far to near
    return data


def test_altitude_missing_on_every_ping_falls_back_to_the_bottom_track(tmp_path):
    path = raw_xtf(
        tmp_path / "a0.xtf", n_pings=N, n_samples=64, data=_seabed(N), altitude=np.zeros(N)
    )
    leg = _open_warned(
        path,
        r"a0\.xtf: the recorded altitude \(SensorPrimaryAltitude\) is 0 on every ping, i\.e\. "
        r"missing: using the altitude of the sonar's first bottom return instead",
    )
    # first return at sample 12 of 64 over 30 m: 12 * 30 / 64 = 5.625 m (sample edge)
    np.testing.assert_allclose(leg["altitude"].values, leg["slant_range"].values[12], atol=0.5)
    np.testing.assert_array_equal(leg["altitude_recorded"].values, 0.0)
    assert leg.attrs["altitude_source"] == "bottom track (the recorded altitude is missing)"


def test_altitude_zero_or_negative_everywhere_is_missing(tmp_path):
    altitude = np.where(np.arange(N) % 3 == 0, -1.0, 0.0)  # -1: no bottom lock
    path = raw_xtf(tmp_path / "an.xtf", n_pings=N, n_samples=64, data=_seabed(N), altitude=altitude)
    with pytest.warns(NavigationRepairWarning) as record:
        leg = open_xtf(path)
    assert any("is 0 or negative on every ping" in str(w.message) for w in record)
    assert np.all(leg["altitude"].values > 5.0)


def test_altitude_missing_without_a_bottom_return_is_refused(tmp_path):
    flat = np.full((2, N, 64), 50)  # no water column, no first return
    path = raw_xtf(tmp_path / "af.xtf", n_pings=N, n_samples=64, data=flat, altitude=np.zeros(N))
    with pytest.raises(
        NavigationError,
        match=r"af\.xtf: the recorded altitude \(SensorPrimaryAltitude\) is 0 on every ping.*"
        r"no bottom return was found",
    ):
        open_xtf(path)


def test_a_real_altitude_is_used_as_recorded(tmp_path):
    leg = open_xtf(raw_xtf(tmp_path / "r.xtf", n_pings=N, n_samples=64, data=_seabed(N)))
    np.testing.assert_allclose(leg["altitude"].values, 5.0 + 0.1 * np.arange(N), atol=1e-5)
    assert "altitude_recorded" not in leg.coords


# --------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def clean_real(scotsman_xtf):
    with pytest.warns(NavigationRepairWarning):
        return open_xtf(scotsman_xtf)


def _edit_times(scotsman_xtf, path, edit):
    fields = ("Hour", "Minute", "Second", "HSeconds")
    state = {}

    def ping(i, header):
        edit(i, header, state, fields)

    return rewrite_pings(scotsman_xtf, path, ping=ping)


@pytest.mark.realdata
def test_real_leg_with_duplicated_times(scotsman_xtf, clean_real, tmp_path):
    def pairs(i, header, state, fields):
        if i % 2 == 0:
            state.update({k: int(header[k]) for k in fields})
        else:
            for k in fields:
                header[k] = state[k]

    path = _edit_times(scotsman_xtf, tmp_path / "dup.xtf", pairs)
    with pytest.warns(NavigationRepairWarning) as record:
        leg = open_xtf(path)
    assert any("230 of 461 ping times re-timed" in str(w.message) for w in record)
    # 0.118 m against 0.113 m (0.206 m before the repair): the clean leg's median ping
    # interval (0.11 s) is itself 3 % short of its mean (0.1135 s, 10 ms time stamps)
    assert ping_spacing_m(leg) == pytest.approx(ping_spacing_m(clean_real), rel=0.05)
    assert abs(_times_s(leg)[-1] - _times_s(clean_real)[-1]) < 0.2


@pytest.mark.realdata
def test_real_leg_with_whole_second_times(scotsman_xtf, clean_real, tmp_path):
    def whole(_i, header, _state, _fields):
        header["HSeconds"] = 0

    path = _edit_times(scotsman_xtf, tmp_path / "q.xtf", whole)
    with pytest.warns(NavigationRepairWarning) as record:
        leg = open_xtf(path)
    assert any("quantised to whole seconds" in str(w.message) for w in record)
    assert ping_spacing_m(leg) == pytest.approx(ping_spacing_m(clean_real), rel=0.03)
    error = leg["time"].values.astype(np.int64) - clean_real["time"].values.astype(np.int64)
    assert np.max(np.abs(error)) < 1e9  # within a second of the true times


@pytest.mark.realdata
def test_real_leg_without_altitude_uses_the_bottom_track(scotsman_xtf, clean_real, tmp_path):
    def zero(_i, header):
        header["SensorPrimaryAltitude"] = 0.0

    path = rewrite_pings(scotsman_xtf, tmp_path / "a0.xtf", ping=zero)
    with pytest.warns(NavigationRepairWarning) as record:
        leg = open_xtf(path)
    assert any("first bottom return" in str(w.message) for w in record)
    expected = track_bottom(clean_real).values  # the clean leg's track (median 5.6 m)
    np.testing.assert_allclose(leg["altitude"].values, expected, rtol=1e-6)

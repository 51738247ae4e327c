"""write_xtf -> open_xtf round trips, and the file pyxtf sees."""

from __future__ import annotations

import numpy as np
import pytest
import pyxtf

from mlo.errors import LegValidationError, SonarDataError
from mlo.io import NavigationRepairWarning, SonarDataWarning, open_xtf, write_xtf
from mlo.io.xtf import KNOT_M_S
from mlo.leg import make_leg, validate_leg
from mlo.provenance import read_provenance

NAV_KEYS = ("lat", "lon", "heading", "altitude", "depth", "speed", "pitch", "roll")


def synthetic_leg(
    rng: np.random.Generator,
    *,
    n_pings: int = 57,
    n_samples: int = 300,
    r_max: float = 40.0,
    integer: bool = True,
    leg_id: str = "L7",
) -> object:
    """A Leg with random but plausible nav; times on a 10 ms grid (what XTF stores)."""
    t0 = np.datetime64("2024-02-29T23:59:58.37", "ns")  # crosses a leap-day midnight
    step_cs = rng.integers(8, 15, size=n_pings)
    time = t0 + (np.cumsum(step_cs) * 10_000_000).astype("timedelta64[ns]")
    heading = (350.0 + np.cumsum(rng.uniform(0.0, 0.8, n_pings))) % 360.0  # wraps 360 -> 0
    nav = {
        "time": time,
        "lat": 48.44 + np.cumsum(rng.uniform(0, 2e-5, n_pings)),
        "lon": -68.83 + np.cumsum(rng.uniform(-1e-5, 1e-5, n_pings)),
        "heading": heading,
        "altitude": rng.uniform(2.0, 12.0, n_pings),
        "depth": rng.uniform(5.0, 40.0, n_pings),
        "speed": rng.uniform(0.5, 2.5, n_pings),
        "pitch": rng.uniform(-5.0, 5.0, n_pings),
        "roll": rng.uniform(-5.0, 5.0, n_pings),
    }
    if integer:
        intensity = rng.integers(0, 65536, size=(2, n_pings, n_samples)).astype(np.float32)
    else:
        intensity = rng.gamma(1.0, 1.0, size=(2, n_pings, n_samples)).astype(np.float32)
    attrs = {
        "frequency_hz": 455_000.0,
        "sound_speed_m_s": 1497.25,
        "slant_range_max_m": r_max,
        "sonar": "mlo-sim",
        "source": "synthetic",
        "leg_id": leg_id,
    }
    sr = (np.arange(n_samples) + 0.5) * r_max / n_samples
    return make_leg(intensity, slant_range=sr, nav=nav, attrs=attrs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_round_trip_reproduces_the_leg(tmp_path, seed):
    rng = np.random.default_rng(seed)
    leg = synthetic_leg(rng)
    path = write_xtf(leg, tmp_path / "leg_00.xtf")
    assert path == tmp_path / "leg_00.xtf"
    back = open_xtf(path, block_pings=16)
    validate_leg(back)
    assert back.sizes == leg.sizes
    assert back["intensity"].chunks[1] == (16, 16, 16, 9)
    np.testing.assert_array_equal(back["intensity"].values, leg["intensity"].values)
    np.testing.assert_array_equal(back["time"].values, leg["time"].values)
    for key in NAV_KEYS:
        # float32 fields in XTF (lat/lon are float64): relative precision ~6e-8
        np.testing.assert_allclose(back[key].values, leg[key].values, rtol=2e-7, atol=1e-9)
    np.testing.assert_allclose(back["slant_range"].values, leg["slant_range"].values, rtol=1e-6)
    assert back.attrs["frequency_hz"] == pytest.approx(455_000.0, rel=1e-7)
    assert back.attrs["sound_speed_m_s"] == pytest.approx(1497.25, rel=1e-7)
    assert back.attrs["slant_range_max_m"] == pytest.approx(40.0, rel=1e-7)
    assert back.attrs["sonar"] == "mlo-sim"
    assert back.attrs["leg_id"] == "leg_00"  # the file stem, per the contract
    assert back.attrs["source"] == str(path)
    assert back.attrs["nav_pings_repaired"] == 0
    assert back.attrs["nav_pings_dropped"] == 0
    assert [r["stage"] for r in read_provenance(back.attrs)] == ["io.open_xtf"]


def test_round_trip_float32_keeps_non_integer_and_nan(tmp_path):
    rng = np.random.default_rng(5)
    leg = synthetic_leg(rng, integer=False, n_pings=20, n_samples=64)
    leg["intensity"][1, 3, 10] = np.nan
    path = write_xtf(leg, tmp_path / "f.xtf", sample_format="float32")
    with pytest.warns(SonarDataWarning, match="1 non-finite samples kept as NaN"):
        back = open_xtf(path, nonfinite="mask", leg_id="F")
    np.testing.assert_array_equal(back["intensity"].values, leg["intensity"].values)
    assert back.attrs["nonfinite_samples"] == 1
    assert back.attrs["leg_id"] == "F"
    assert back.attrs["sample_format"] == "float32"


def test_uint16_quantisation_rounds_and_clips(tmp_path):
    rng = np.random.default_rng(3)
    leg = synthetic_leg(rng, n_pings=4, n_samples=6)
    values = np.array([-5.0, 0.4, 0.6, 1.5, 65534.7, 1e6], dtype=np.float32)
    leg["intensity"][:] = values
    back = open_xtf(write_xtf(leg, tmp_path / "q.xtf"))
    expected = np.array([0, 0, 1, 2, 65535, 65535], dtype=np.float32)
    np.testing.assert_array_equal(back["intensity"].values[0, 0], expected)
    np.testing.assert_array_equal(back["intensity"].values[1, 3], expected)


def test_pyxtf_reads_the_written_file(tmp_path):
    """The file is plain XTF: pyxtf's own reader sees the channels, units and sample order."""
    rng = np.random.default_rng(4)
    leg = synthetic_leg(rng, n_pings=9, n_samples=50)
    path = write_xtf(leg, tmp_path / "p.xtf")
    header, packets = pyxtf.xtf_read(str(path))
    pings = packets[pyxtf.XTFHeaderType.sonar]
    assert len(pings) == 9
    assert header.NavUnits == 3
    assert [header.ChanInfo[i].TypeOfChannel for i in range(2)] == [1, 2]
    assert header.ChanInfo[0].Frequency == pytest.approx(455.0)
    p = pings[4]
    assert p.SoundVelocity == pytest.approx(1497.25 / 2)  # XTF stores half the sound speed
    assert p.SensorSpeed == pytest.approx(leg["speed"].values[4] / KNOT_M_S, rel=1e-6)
    assert p.SensorYcoordinate == leg["lat"].values[4]
    assert p.ping_chan_headers[1].SlantRange == pytest.approx(40.0)
    assert p.get_time() == leg["time"].values[4].astype("datetime64[ms]")
    # starboard stored near-to-far, port far-to-near
    np.testing.assert_array_equal(p.data[1], leg["intensity"].values[1, 4].astype(np.uint16))
    np.testing.assert_array_equal(p.data[0], leg["intensity"].values[0, 4, ::-1].astype(np.uint16))


def test_dask_backed_leg_is_written_block_by_block(tmp_path):
    rng = np.random.default_rng(6)
    leg = synthetic_leg(rng, n_pings=25, n_samples=40)
    lazy = leg.chunk({"ping": 7})
    back = open_xtf(write_xtf(lazy, tmp_path / "d.xtf", block_pings=6))
    np.testing.assert_array_equal(back["intensity"].values, leg["intensity"].values)


def test_time_is_rounded_to_hundredths(tmp_path):
    rng = np.random.default_rng(7)
    leg = synthetic_leg(rng, n_pings=3, n_samples=8)
    times = np.array(
        ["2020-12-31T23:59:59.994", "2021-01-01T00:00:00.004", "2021-01-01T00:00:00.016"],
        dtype="datetime64[ns]",
    )
    leg = leg.assign_coords(time=("ping", times))
    back = open_xtf(write_xtf(leg, tmp_path / "t.xtf"))
    expected = np.array(
        ["2020-12-31T23:59:59.99", "2021-01-01T00:00:00.00", "2021-01-01T00:00:00.02"],
        dtype="datetime64[ns]",
    )
    np.testing.assert_array_equal(back["time"].values, expected)


def test_writer_rejects_what_xtf_cannot_hold(tmp_path):
    rng = np.random.default_rng(8)
    leg = synthetic_leg(rng, n_pings=5, n_samples=10)
    bad = leg.copy(deep=True)
    bad["intensity"][0, 2, 3] = np.inf
    with pytest.raises(SonarDataError, match=r"n\.xtf: 1 non-finite intensity values"):
        write_xtf(bad, tmp_path / "n.xtf")
    assert not list(tmp_path.iterdir())  # no partial file left behind
    long_name = leg.copy()
    long_name.attrs = {**leg.attrs, "sonar": "a sonar name longer than sixteen"}
    with pytest.raises(SonarDataError, match="longer than the 16 bytes"):
        write_xtf(long_name, tmp_path / "s.xtf")
    uneven = leg.assign_coords(slant_range=("sample", np.geomspace(1, 40, 10)))
    with pytest.raises(SonarDataError, match="not uniformly spaced"):
        write_xtf(uneven, tmp_path / "u.xtf")
    with pytest.raises(LegValidationError, match="'heading' is missing"):
        write_xtf(leg.drop_vars("heading"), tmp_path / "h.xtf")
    with pytest.raises(ValueError, match=r"sample_format must be one of \('uint16', 'float32'\)"):
        write_xtf(leg, tmp_path / "x.xtf", sample_format="int8")


def test_random_times_round_trip_to_the_hundredth(tmp_path):
    """Calendar decomposition (leap years, month ends, year ends) in the writer and reader."""
    rng = np.random.default_rng(9)
    lo = np.datetime64("1990-01-01", "s").astype(np.int64)
    hi = np.datetime64("2060-01-01", "s").astype(np.int64)
    cs = np.sort(rng.integers(lo * 100, hi * 100, size=300))
    cs[:4] = [
        np.datetime64("2000-02-29T23:59:59.99", "ms").astype(np.int64) // 10,
        np.datetime64("2000-03-01T00:00:00.00", "ms").astype(np.int64) // 10,
        np.datetime64("2016-12-31T23:59:59.99", "ms").astype(np.int64) // 10,
        np.datetime64("2017-01-01T00:00:00.01", "ms").astype(np.int64) // 10,
    ]
    cs = np.sort(cs)
    leg = synthetic_leg(rng, n_pings=cs.size, n_samples=4)
    times = (cs * 10_000_000).astype("datetime64[ns]")
    leg = leg.assign_coords(time=("ping", times))
    back = open_xtf(write_xtf(leg, tmp_path / "r.xtf"))
    np.testing.assert_array_equal(back["time"].values, times)


@pytest.mark.realdata
def test_real_leg_round_trips_through_the_writer(scotsman_xtf, tmp_path):
    with pytest.warns(NavigationRepairWarning):
        real = open_xtf(scotsman_xtf)
    back = open_xtf(write_xtf(real, tmp_path / "copy.xtf"))
    assert back.sizes == real.sizes
    np.testing.assert_array_equal(back["intensity"].values, real["intensity"].values)
    np.testing.assert_array_equal(back["time"].values, real["time"].values)
    for key in NAV_KEYS:
        np.testing.assert_allclose(back[key].values, real[key].values, rtol=1e-6, atol=1e-9)
    for key in ("frequency_hz", "sound_speed_m_s", "slant_range_max_m", "sonar"):
        assert back.attrs[key] == real.attrs[key]
    np.testing.assert_array_equal(back["ping_number"].values, real["ping_number"].values)


def test_lazy_leg_pickles_for_distributed_workers(tmp_path):
    import pickle

    rng = np.random.default_rng(10)
    leg = synthetic_leg(rng, n_pings=30, n_samples=20)
    lazy = open_xtf(write_xtf(leg, tmp_path / "k.xtf"), block_pings=8)
    clone = pickle.loads(pickle.dumps(lazy))
    assert clone["intensity"].chunks == lazy["intensity"].chunks
    np.testing.assert_array_equal(clone["intensity"].values, leg["intensity"].values)

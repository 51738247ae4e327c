import dask.array as da
import numpy as np
import pytest

from mlo.errors import LegValidationError, SonarDataError
from mlo.io import NavigationRepairWarning, open_xtf
from mlo.leg import PING_COORDS, make_leg, validate_leg
from mlo.preprocess import (
    PIXEL_SIZE_LIMITS_M,
    across_track_trend,
    default_pixel_size_m,
    normalise,
    ping_spacing_m,
    preprocess,
    slant_to_ground_range,
    to_ground_range,
    track_bottom,
    trend_windows,
    with_bottom_track,
)
from mlo.provenance import read_provenance

N_PING, N_SAMPLE, SLANT_MAX = 240, 400, 40.0
SLANT = (np.arange(N_SAMPLE) + 0.5) * SLANT_MAX / N_SAMPLE


def beam_pattern(slant):
    """A known gain / beam-pattern trend per side, shape (2, n_samples)."""
    shape = 1.0 + 0.6 * np.cos(np.pi * slant / SLANT_MAX)
    return np.stack([1000.0 * shape, 2500.0 * shape[::-1] ** 0.5])


def synthetic_leg(seed=0, *, n_ping=N_PING, altitude=None, intensity=None, speed=1.5, dt=0.1):
    """Flat seabed of unit reflectivity with exponential speckle times a known trend."""
    rng = np.random.default_rng(seed)
    if altitude is None:
        altitude = 5.0 + 2.0 * np.sin(np.linspace(0, 3, n_ping))
    if intensity is None:
        speckle = rng.exponential(1.0, size=(2, n_ping, N_SAMPLE))
        seabed = SLANT[None, None, :] >= altitude[None, :, None]
        level = np.where(seabed, beam_pattern(SLANT)[:, None, :], 5.0)
        intensity = level * speckle
    nav = {
        "time": np.datetime64("2024-01-01T00:00:00", "ns")
        + (np.arange(n_ping) * dt * 1e9).astype("timedelta64[ns]"),
        "lat": 50.0 + np.arange(n_ping) * speed * dt / 111_200.0,
        "lon": np.full(n_ping, -4.0),
        "heading": np.zeros(n_ping),
        "altitude": altitude,
        "depth": np.full(n_ping, 20.0),
        "speed": np.full(n_ping, speed),
        "pitch": np.zeros(n_ping),
        "roll": np.zeros(n_ping),
    }
    assert set(nav) == set(PING_COORDS)
    attrs = {
        "frequency_hz": 600e3,
        "sound_speed_m_s": 1500.0,
        "slant_range_max_m": SLANT_MAX,
        "sonar": "synthetic",
        "source": f"synthetic seed {seed}",
        "leg_id": f"S{seed}",
    }
    return make_leg(intensity, slant_range=SLANT, nav=nav, attrs=attrs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trend_recovers_the_beam_pattern(seed):
    leg = synthetic_leg(seed)
    trend = across_track_trend(leg, window_pings=None).values[:, 0, :]
    truth = beam_pattern(SLANT)
    seen = SLANT > 7.5  # seabed in every ping (altitude <= 7 m)
    ratio = trend[:, seen] / truth[:, seen]
    # Exponential speckle, 240 pings: the median of a bin has a relative standard
    # error of ~9 %, ~3 % after the 1.5 m (15-bin) running median; worst bin < 10 %.
    assert np.all(np.abs(ratio - 1.0) < 0.10)
    assert np.all(np.abs(ratio.mean(axis=1) - 1.0) < 0.03)
    out = normalise(leg, window_pings=None)["intensity"].values
    assert np.all(np.abs(np.nanmean(out[:, :, seen], axis=(1, 2)) - 1.0) < 0.03)


def test_water_column_is_nan_exactly_below_the_altitude():
    leg = synthetic_leg(3)
    out = normalise(leg)["intensity"].values
    water = SLANT[None, :] < leg["altitude"].values[:, None]
    assert np.array_equal(np.isnan(out), np.broadcast_to(water, out.shape))


def test_windowed_trend_follows_an_along_track_gain_change():
    rng = np.random.default_rng(4)
    altitude = np.full(600, 5.0)
    gain = np.where(np.arange(600) < 300, 1.0, 3.0)  # the gain steps up half way
    level = beam_pattern(SLANT)[:, None, :] * gain[None, :, None]
    seabed = (SLANT[None, :] >= altitude[:, None])[None]
    intensity = np.where(seabed, level, 5.0) * rng.exponential(1.0, size=(2, 600, N_SAMPLE))
    leg = synthetic_leg(intensity=intensity, altitude=altitude, n_ping=600)
    whole = normalise(leg, window_pings=None)["intensity"].values
    windowed = normalise(leg, window_pings=100)["intensity"].values
    first, last = slice(0, 200), slice(400, 600)
    ratio_whole = np.nanmean(whole[:, last]) / np.nanmean(whole[:, first])
    ratio_windowed = np.nanmean(windowed[:, last]) / np.nanmean(windowed[:, first])
    assert ratio_whole > 2.0
    assert abs(ratio_windowed - 1.0) < 0.05


@pytest.mark.parametrize("window", [None, 50])
def test_a_given_trend_is_applied_as_computed(window):
    leg = synthetic_leg(9)
    trend = across_track_trend(leg, window_pings=window)
    given = normalise(leg, trend=trend)
    np.testing.assert_array_equal(
        given["intensity"].values, normalise(leg, window_pings=window)["intensity"].values
    )
    lazy = leg.copy()
    lazy["intensity"] = lazy["intensity"].chunk({"ping": 40})
    np.testing.assert_allclose(
        normalise(lazy, trend=trend)["intensity"].values,
        given["intensity"].values,
        rtol=1e-6,
        equal_nan=True,
    )
    assert read_provenance(given.attrs)[-1]["params"]["trend"] == "given"
    with pytest.raises(ValueError, match="trend must have dims"):
        normalise(leg, trend=trend.isel(sample=slice(0, 10)))


def test_trend_windows_cover_the_leg_by_ping_index():
    starts, stops = trend_windows(1000, 200)
    assert starts.tolist() == [0, 200, 400, 600, 800] and stops[-1] == 1000
    assert np.array_equal(stops[:-1], starts[1:])
    # A remainder under half a window joins the last window; from half, its own.
    assert (trend_windows(1090, 200)[1] - trend_windows(1090, 200)[0]).tolist()[-1] == 290
    assert (trend_windows(1110, 200)[1] - trend_windows(1110, 200)[0]).tolist()[-1] == 110
    assert trend_windows(150, 200)[0].tolist() == [0]
    assert trend_windows(150, None)[1].tolist() == [150]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bottom_track_finds_the_true_altitude_under_a_wrong_altimeter(seed):
    leg = synthetic_leg(seed)
    true_altitude = leg["altitude"].values.copy()
    # The recorded altitude is 15 % short, as on the real Iver2 leg.
    recorded = leg.assign_coords(altitude=("ping", 0.85 * true_altitude))
    track = track_bottom(recorded)
    assert track.attrs["fallback_pings"] == 0
    # The first seabed sample (0.1 m bins; the trailing mean is never early).
    assert np.all(track.values >= true_altitude - 1e-9)
    assert np.all(track.values < true_altitude + 0.2)
    lazy = recorded.copy()
    lazy["intensity"] = lazy["intensity"].chunk({"ping": 50})
    np.testing.assert_array_equal(track_bottom(lazy).values, track.values)
    fixed = with_bottom_track(recorded)
    np.testing.assert_array_equal(fixed["altitude_recorded"].values, 0.85 * true_altitude)
    assert read_provenance(fixed.attrs)[-1]["stage"] == "track_bottom"
    out = preprocess(recorded, altitude="bottom_track")["intensity"].values
    ref = preprocess(leg)["intensity"].values
    # Same water column and geometry as with the true altitude, to a bin or so: the
    # few pixels only one of them has are seabed (normalised ~1), not water (~0.005).
    assert np.mean(np.isnan(out) != np.isnan(ref)) < 0.03
    assert np.nanmean(np.where(np.isnan(ref), out, np.nan)) > 0.5


def test_bottom_track_falls_back_to_the_recorded_altitude_when_implausible():
    leg = synthetic_leg(4)
    true_altitude = leg["altitude"].values
    wrong = leg.assign_coords(altitude=("ping", 3.0 * true_altitude + 2.0))
    track = track_bottom(wrong)
    assert track.attrs["fallback_pings"] == leg.sizes["ping"]
    np.testing.assert_array_equal(track.values, wrong["altitude"].values)
    with pytest.raises(ValueError, match="altitude must be one of"):
        preprocess(leg, altitude="sonar")


def test_nanmedian_over_pings_matches_numpy():
    from mlo.preprocess import _nanmedian_pings

    rng = np.random.default_rng(8)
    x = rng.random((2, 57, 30))
    x[rng.random(x.shape) < 0.4] = np.nan
    x[:, 0, :] = 0.5  # every column keeps a finite value (np.nanmedian warns otherwise)
    count = np.isfinite(x).sum(axis=1)
    np.testing.assert_allclose(_nanmedian_pings(x, count), np.nanmedian(x, axis=1))
    x[0, :, 3] = np.nan
    assert np.isnan(_nanmedian_pings(x, np.isfinite(x).sum(axis=1))[0, 3])


def test_slant_to_ground_range():
    assert slant_to_ground_range(5.0, 3.0) == pytest.approx(4.0)
    got = slant_to_ground_range(np.array([1.0, 3.0, 13.0]), 3.0)
    assert np.isnan(got[0]) and got[1] == 0.0 and got[2] == pytest.approx(np.sqrt(160.0))


def test_ground_range_geometry_of_a_known_pattern():
    # Intensity that is a known function of ground range, sampled in slant range.
    altitude = np.linspace(4.0, 8.0, 50)

    def pattern(g):
        return 2.0 + np.sin(2 * np.pi * g / 5.0)

    ground_of_sample = slant_to_ground_range(SLANT[None, :], altitude[:, None])
    values = np.where(np.isfinite(ground_of_sample), pattern(np.nan_to_num(ground_of_sample)), 0)
    leg = synthetic_leg(intensity=np.stack([values, values]), altitude=altitude, n_ping=50)
    gr = to_ground_range(leg, pixel_size_m=0.2)
    validate_leg(gr)
    g = gr["ground_range"].values
    assert g[0] == pytest.approx(0.1) and np.allclose(np.diff(g), 0.2)
    out = gr["intensity"].values
    # Linear interpolation in slant range: error <= h**2 / 8 * |d2f/ds2| with h = 0.1 m,
    # about 0.016 at 3 m ground range and 8 m altitude (ds/dg = g / s is small near nadir).
    far = g > 3.0
    expected = np.broadcast_to(pattern(g), out.shape)
    inside = np.sqrt(g[None, :] ** 2 + altitude[:, None] ** 2) <= SLANT[-1]
    mask = np.broadcast_to(far[None, None, :] & inside[None], out.shape)
    np.testing.assert_allclose(out[mask], expected[mask], atol=0.02)
    # Beyond each ping's recorded slant range: no data.
    assert np.all(np.isnan(out[np.broadcast_to(~inside[None], out.shape)]))
    assert g[-1] + 0.1 == pytest.approx(np.sqrt(SLANT[-1] ** 2 - 4.0**2), abs=0.2)


def test_point_target_lands_at_its_ground_range():
    altitude = np.full(20, 6.0)
    values = np.ones((2, 20, N_SAMPLE))
    values[1, 10, 250] = 100.0  # starboard, slant 25.05 m
    leg = synthetic_leg(intensity=values, altitude=altitude, n_ping=20)
    gr = to_ground_range(leg, pixel_size_m=0.1)
    row = gr["intensity"].values[1, 10]
    peak = gr["ground_range"].values[np.nanargmax(row)]
    assert peak == pytest.approx(np.sqrt(SLANT[250] ** 2 - 36.0), abs=0.1)
    assert np.nanmax(gr["intensity"].values[0]) == pytest.approx(1.0)


def test_default_pixel_size_and_attrs():
    leg = synthetic_leg(5, speed=1.5, dt=0.1)
    assert ping_spacing_m(leg) == pytest.approx(0.15)
    assert default_pixel_size_m(leg) == pytest.approx(0.15)
    gr = preprocess(leg)
    assert gr.attrs["pixel_along_m"] == pytest.approx(0.15)
    assert gr.attrs["pixel_across_m"] == pytest.approx(0.15)
    assert [r["stage"] for r in read_provenance(gr.attrs)] == ["normalise", "to_ground_range"]
    assert read_provenance(gr.attrs)[0]["params"]["window_pings"] == 200
    # Slow platform: clipped below; never finer than the slant-range bin (0.1 m here).
    slow = synthetic_leg(5, speed=0.1, dt=0.1)
    assert default_pixel_size_m(slow) == pytest.approx(max(PIXEL_SIZE_LIMITS_M[0], 0.1))
    fast = synthetic_leg(5, speed=20.0, dt=0.1)
    assert default_pixel_size_m(fast) == pytest.approx(PIXEL_SIZE_LIMITS_M[1])


@pytest.mark.parametrize("window", [None, 60])
@pytest.mark.parametrize("chunk", [17, 100])
def test_chunked_and_unchunked_agree_and_stay_lazy(window, chunk):
    leg = synthetic_leg(6)
    calls = []

    def counted(block):
        calls.append(block.shape)
        return block

    lazy_leg = leg.copy()
    lazy_leg["intensity"] = (
        leg["intensity"].dims,
        da.from_array(leg["intensity"].values, chunks=(2, chunk, N_SAMPLE)).map_blocks(counted),
    )
    kw = {"window_pings": window, "max_trend_pings": 50, "pixel_size_m": 0.12}
    lazy = preprocess(lazy_leg, **kw)
    assert isinstance(lazy["intensity"].data, da.Array)
    assert all(shape[-1] != N_SAMPLE for shape in calls)  # only dask's meta probes
    eager = preprocess(leg, **kw)
    np.testing.assert_allclose(
        lazy["intensity"].values, eager["intensity"].values, rtol=1e-6, equal_nan=True
    )
    assert lazy.attrs["pixel_across_m"] == eager.attrs["pixel_across_m"]


def test_bad_inputs():
    leg = synthetic_leg(7)
    with pytest.raises(ValueError, match="pixel_size_m must be a positive"):
        to_ground_range(leg, pixel_size_m=0.0)
    with pytest.raises(ValueError, match="window_pings must be None or >= 2"):
        normalise(leg, window_pings=1)
    with pytest.raises(TypeError, match="unknown preprocess option"):
        preprocess(leg, smoothing=3)
    gr = to_ground_range(leg)
    with pytest.raises(LegValidationError, match="needs a slant-range Leg"):
        to_ground_range(gr)
    deep = synthetic_leg(7, altitude=np.full(N_PING, 50.0))  # altitude beyond the range
    with pytest.raises(SonarDataError, match="no seabed on the port side"):
        normalise(deep)
    with pytest.raises(SonarDataError, match="no ground range imaged"):
        to_ground_range(deep)


@pytest.mark.realdata
def test_real_leg_ground_range_image(scotsman_xtf):
    with pytest.warns(NavigationRepairWarning):
        leg = open_xtf(scotsman_xtf, block_pings=128)
    gr = preprocess(leg)
    assert isinstance(gr["intensity"].data, da.Array)
    gr = gr.load()
    validate_leg(gr)
    assert gr.sizes["side"] == 2 and gr.sizes["ping"] == leg.sizes["ping"]
    assert 0.10 < gr.attrs["pixel_along_m"] < 0.13
    assert gr.attrs["pixel_across_m"] == gr.attrs["pixel_along_m"]
    assert 29.0 < gr.attrs["ground_range_max_m"] < 30.0
    v = gr["intensity"].values
    g = gr["ground_range"].values
    background = (g > 14) & (g < 28)
    # Seabed background normalised to ~1 on both sides (medians of speckle are lower).
    for side in (0, 1):
        assert 0.7 < np.nanmean(v[side, :200][:, background]) < 1.6
    # The wreck's bright hull (starboard, pings 200-240, 4-6 m) and its shadow beyond
    # it, further from the sonar (starboard, pings 240-320, 12-16 m), against the
    # same places on the port side.
    hull = (g > 4) & (g < 6)
    beyond = (g > 12) & (g < 16)
    # The hull fills most of its 200-ping trend window in these bins, so its median
    # level is partly normalised away (documented); its bright returns stay.
    p99 = [np.nanpercentile(v[side, 200:240][:, hull], 99) for side in (0, 1)]
    assert p99[1] > 1.5 * p99[0]
    assert np.nanmean(v[1, 240:320][:, beyond]) < 0.4 * np.nanmean(v[0, 240:320][:, beyond])


@pytest.mark.realdata
def test_real_leg_bottom_track(scotsman_xtf):
    with pytest.warns(NavigationRepairWarning):
        leg = open_xtf(scotsman_xtf, block_pings=128)
    track = track_bottom(leg)
    recorded = leg["altitude"].values
    assert track.attrs["fallback_pings"] == 0
    # The Iver2's first return lies 12-18 % beyond its recorded altitude (2.6-11.5 m).
    ratio = track.values / recorded
    assert 1.08 < np.median(ratio) < 1.2
    assert np.all((ratio > 1.0) & (ratio < 1.3))
    gr = preprocess(leg, altitude="bottom_track").load()
    g = gr["ground_range"].values
    v = gr["intensity"].values
    # No dark water-column band left near nadir over the first half of the leg:
    # 3-6 m ground range is seabed, at least a third of the far-range level.
    near = np.nanmean(v[:, :200][:, :, (g > 3) & (g < 6)])
    far = np.nanmean(v[:, :200][:, :, (g > 14) & (g < 28)])
    recorded_gr = preprocess(leg).load()["intensity"].values
    near_recorded = np.nanmean(recorded_gr[:, :200][:, :, (g > 3) & (g < 6)])
    print(f"3-6 m over 14-28 m: bottom track {near / far:.2f}, recorded {near_recorded / far:.2f}")
    assert near > 0.45 * far
    assert near_recorded < 0.3 * far

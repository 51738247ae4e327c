"""mlo.detect.coverage and mlo.preprocess.seabed_level: where a leg can hold a contact."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from mlo.detect.coverage import coverage_mask, validate_coverage_params
from mlo.leg import make_leg
from mlo.preprocess import preprocess, seabed_level


def _leg(n_ping=120, n_sample=600, slant_max=60.0, altitude=10.0, fade_from_m=None, seed=0):
    """A straight leg over speckled seabed with a water column of receiver noise."""
    rng = np.random.default_rng(seed)
    slant = (np.arange(n_sample) + 0.5) * slant_max / n_sample
    level = np.where(slant > altitude, 1.0, 0.01)  # noise 20 dB under the seabed
    if fade_from_m is not None:  # the echo fades 40 dB over the last part of the swath
        far = np.clip((slant - fade_from_m) / (slant_max - fade_from_m), 0, 1)
        level = np.where(slant > altitude, np.maximum(10 ** (-4 * far), 0.01), level)
    intensity = rng.exponential(1.0, (2, n_ping, n_sample)) * level
    t = np.arange(n_ping) * 0.1
    nav = {
        "time": np.datetime64("2026-01-01") + (t * 1e9).astype("timedelta64[ns]"),
        "lat": 48.0 + t * 1e-5,
        "lon": np.full(n_ping, -68.0),
        "heading": np.zeros(n_ping),
        "altitude": np.full(n_ping, altitude),
        "depth": np.full(n_ping, 20.0),
        "speed": np.full(n_ping, 1.5),
        "pitch": np.zeros(n_ping),
        "roll": np.zeros(n_ping),
    }
    attrs = {
        "frequency_hz": 400e3,
        "sound_speed_m_s": 1500.0,
        "slant_range_max_m": slant_max,
        "sonar": "test",
        "source": "test",
        "leg_id": "leg",
    }
    return make_leg(intensity.astype(np.float32), slant_range=slant, nav=nav, attrs=attrs)


def test_the_near_nadir_zone_follows_the_grazing_angle():
    gr = preprocess(_leg()).load()
    usable, stats = coverage_mask(gr, max_grazing_deg=60.0, max_fade_db=None, min_snr_db=None)
    ground = gr["ground_range"].values
    limit = 10.0 / np.tan(np.radians(60.0))
    assert not usable[:, :, ground < limit - 0.1].any()
    assert usable[:, :, ground > limit + 0.1].all()
    assert stats["excluded_km2"]["near nadir"] > 0
    assert stats["excluded_km2"]["total"] == pytest.approx(stats["excluded_km2"]["near nadir"])
    usable, _ = coverage_mask(gr, max_grazing_deg=90.0, min_range_m=0.0)
    assert usable.all()


def test_a_faded_far_range_is_excluded_and_a_full_swath_is_not():
    faded = preprocess(_leg(fade_from_m=35.0)).load()
    assert "seabed_level_db" in faded and "noise_level_db" in faded
    assert faded["noise_level_db"].values == pytest.approx([-20.0, -20.0], abs=1.5)
    usable, stats = coverage_mask(faded)
    ground = faded["ground_range"].values
    assert stats["excluded_km2"]["echo faded"] + stats["excluded_km2"]["at the noise floor"] > 0
    assert (
        not usable[:, :, ground > 57.0].any() and usable[:, :, (ground > 20) & (ground < 40)].all()
    )
    full = preprocess(_leg()).load()
    _, stats = coverage_mask(full)
    assert (
        stats["excluded_km2"]["echo faded"] == 0
        and stats["excluded_km2"]["at the noise floor"] == 0
    )


def test_seabed_level_is_lazy_and_agrees_with_numpy():
    leg = _leg(fade_from_m=35.0)
    eager = seabed_level(leg)
    lazy = seabed_level(leg.chunk({"ping": 40}))
    assert hasattr(lazy["level_db"].data, "dask")
    xr.testing.assert_allclose(eager, lazy.compute())


def test_no_water_column_means_no_noise_test():
    leg = _leg(altitude=0.0)
    level = seabed_level(leg)
    assert np.isnan(level["noise_db"].values).all()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"max_grazing_deg": 95.0}, "max_grazing_deg"),
        ({"min_range_m": -1.0}, "min_range_m"),
        ({"max_fade_db": "x"}, "max_fade_db"),
        ({"min_snr_db": True}, "min_snr_db"),
    ],
)
def test_bad_parameters_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        validate_coverage_params(**kw)

"""Realism statistics, and the simulator's flat seabed against the real Scotsman leg."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mlo.sim.realism import (
    correlation_length,
    find_box,
    fit_families,
    k_shape_moments,
    region_ratio,
    seabed_statistics,
)
from mlo.sim.render import SonarSpec, quantise, render_pings
from mlo.sim.scene import Scene, build_seabed, seabed_preset


def test_fits_recover_known_laws():
    rng = np.random.default_rng(0)
    rayleigh = rng.rayleigh(1.0, 20_000)
    f = fit_families(rayleigh)
    assert f["weibull"]["shape"] == pytest.approx(2.0, abs=0.05)
    assert f["rayleigh"]["ks"] < 0.02
    assert k_shape_moments(rayleigh) > 20  # Rayleigh amplitude: K shape -> infinity
    # K amplitude: Rayleigh times the root of a gamma texture with shape 2
    k_amp = rayleigh * np.sqrt(rng.gamma(2.0, 0.5, rayleigh.size))
    assert k_shape_moments(k_amp) == pytest.approx(2.0, rel=0.2)


def test_correlation_length_and_ratio_and_box():
    rng = np.random.default_rng(1)
    white = rng.standard_normal((200, 300))
    c = correlation_length(white)
    assert c["len_range"] < 1 and c["len_along"] < 1
    smooth = (white + np.roll(white, 1, axis=1) + np.roll(white, 2, axis=1)) / 3
    assert correlation_length(smooth)["acf_range"][1] == pytest.approx(2 / 3, abs=0.05)
    img = np.ones((100, 50))
    img[45:55, 20:30] = 0.2
    assert region_ratio(img, (slice(45, 55), slice(20, 30))) == pytest.approx(0.2)
    mask = np.zeros((100, 50), bool)
    mask[10:60, 5:45] = True
    rows, cols = find_box(mask, (20, 30))
    assert mask[rows, cols].all() and find_box(mask, (60, 10)) is None


@pytest.mark.realdata
def test_flat_seabed_matches_scotsman(scotsman_xtf):
    from mlo.io import open_xtf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ping 0 of the real file has no navigation
        real = open_xtf(scotsman_xtf).load()
    d_real = float(real.slant_range[1] - real.slant_range[0])
    r = seabed_statistics(
        real.intensity.sel(side="starboard").values,
        (slice(40, 150), slice(600, 900)),
        d_sample_m=d_real,
        d_ping_m=0.135,
    )
    rng = np.random.default_rng(4)
    bed = build_seabed(seabed_preset("sand", (-5.0, 40.0, -15.0, 15.0)), rng)
    n = 160
    pos = np.column_stack([np.zeros(n), (np.arange(n) - n / 2) * 0.13, np.full(n, 7.5)])
    spec = SonarSpec(slant_range_max_m=35.0, n_samples=700)
    res = render_pings(
        Scene.from_objects(bed, []),
        pos,
        np.zeros(n),
        altitude_m=np.full(n, 7.5),
        spec=spec,
        rng=rng,
    )
    s = seabed_statistics(
        quantise(res.amplitude)[1],
        (slice(20, 140), slice(300, 600)),
        d_sample_m=0.05,
        d_ping_m=0.13,
    )
    assert s["weibull k"] == pytest.approx(r["weibull k"], abs=0.35)
    assert s["cv"] == pytest.approx(r["cv"], abs=0.04)
    assert s["acf range lag1"] == pytest.approx(r["acf range lag1"], abs=0.08)
    assert s["acf along lag1"] == pytest.approx(r["acf along lag1"], abs=0.06)

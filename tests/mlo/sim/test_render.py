"""Image formation: water column, speckle by seabed type, occlusion, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.sim.realism import fit_families, local_normalise
from mlo.sim.render import SonarSpec, quantise, render_pings
from mlo.sim.scene import Scene, build_seabed, seabed_preset

SONAR = SonarSpec(slant_range_max_m=30.0, n_samples=600)


def _render(preset, *, objects=(), n=120, alt=6.0, seed=0, spec=SONAR):
    rng = np.random.default_rng(seed)
    bed = build_seabed(seabed_preset(preset, (-35.0, 35.0, -15.0, 15.0)), rng)
    scene = Scene.from_objects(bed, list(objects))
    pos = np.column_stack([np.zeros(n), (np.arange(n) - n / 2) * 0.13, np.full(n, alt)])
    return render_pings(scene, pos, np.zeros(n), altitude_m=np.full(n, alt), spec=spec, rng=rng)


def test_water_column_is_dark_and_counts_are_integers():
    res = _render("sand")
    counts = quantise(res.amplitude)
    assert counts.shape == (2, 120, 600)
    assert np.array_equal(counts, np.rint(counts))
    water = res.slant_range < 5.0
    seabed = (res.slant_range > 10) & (res.slant_range < 25)
    assert counts[..., water].mean() < 0.05 * counts[..., seabed].mean()


def test_speckle_heavier_tailed_on_rock_than_mud():
    cv = {}
    for preset in ("mud", "rocky"):
        a = _render(preset).amplitude[1]
        cv[preset] = fit_families(local_normalise(a)[10:110, 300:550])["moments"]["cv"]
    # mud: nearly Rayleigh after the recorder's averaging; rock: K with a small shape
    assert cv["mud"] < 0.4 < cv["rocky"]


def test_shadow_only_from_occlusion():
    box = {
        "class": "clutter",
        "subtype": "box",
        "x": 15.0,
        "y": 0.0,
        "params": {
            "length_m": 2.0,
            "width_m": 1.0,
            "height_m": 0.8,
            "orientation_deg": 0.0,
            "burial_m": 0.0,
        },
    }
    with_obj = _render("flat", objects=[box], seed=3)
    without = _render("flat", objects=[], seed=3)
    r = with_obj.slant_range
    # behind the box (ground 16-17 m) on its pings: dark only when the box is there
    behind = (r > np.hypot(16.2, 6.0)) & (r < np.hypot(16.8, 6.0))
    rows = slice(55, 65)
    a = with_obj.amplitude[1, rows][:, behind].mean()
    b = without.amplitude[1, rows][:, behind].mean()
    assert a < 0.25 * b
    # the port side, away from the box, is the same speckle-free scene: same mean level
    assert with_obj.amplitude[0].mean() == pytest.approx(without.amplitude[0].mean(), rel=0.05)


def test_render_deterministic_and_validated():
    a = _render("ripples", n=20, seed=9).amplitude
    b = _render("ripples", n=20, seed=9).amplitude
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="side"):
        render_pings(
            Scene.from_objects(
                build_seabed(seabed_preset("flat", (-5, 5, -5, 5)), np.random.default_rng(0)), []
            ),
            np.array([[0.0, 0.0, 5.0], [0.0, 0.1, 5.0]]),
            np.zeros(2),
            altitude_m=np.full(2, 5.0),
            rng=np.random.default_rng(0),
            sides=("up",),
        )

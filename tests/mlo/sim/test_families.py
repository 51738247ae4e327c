"""Seabed families, new relief, faint and buried mines, measured echo ratios."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from mlo.sim import default_survey, simulate_survey
from mlo.sim.families import SEABED_FAMILIES, seabed_family
from mlo.sim.relief import BoulderField, Outcrop
from mlo.sim.scene import RippleField, SeabedSpec, SedimentPatch, build_seabed
from mlo.sim.simulate import FAMILY_SURVEY_DEFAULTS, survey_spec

FAMILIES = sorted(SEABED_FAMILIES)
EXTENT = (-45.0, 45.0, -45.0, 45.0)


def small_base(*, legs: int = 2, objects: int = 3, extent=EXTENT):
    """Short legs (16 m) 24 m apart over a few objects between them; 30 m range."""
    base = default_survey()
    return replace(
        base,
        seabed=replace(base.seabed, extent_m=extent),
        n_lines=legs,
        n_cross_lines=0,
        line_spacing_m=24.0,
        line_length_m=16.0,
        n_objects=objects,
        object_area_m=(8.0, 8.0),
        min_separation_m=2.5,
        sonar=replace(base.sonar, slant_range_max_m=30.0, n_samples=600),
    )


@pytest.mark.parametrize("family", FAMILIES)
def test_family_builds_and_renders(family):
    spec = survey_spec(seed=4, family=family, base=small_base(legs=1))
    assert spec.seabed.family == family
    assert spec.faint_mine_fraction == FAMILY_SURVEY_DEFAULTS["faint_mine_fraction"]
    result = simulate_survey(spec, None, write=False)
    a = result.legs[0].intensity.values
    assert np.isfinite(a).all() and a[:, :, 300:].mean() > 10.0
    seabed = result.truth["seabed"]
    assert seabed["family"] == family and seabed["params"]["family"] == family
    for o in result.truth["objects"]:
        assert o["material"] in ("metal", "glass_fibre")
        for v in o["views"]:
            assert {"echo_ratio", "highlight_px"} <= set(v)


@pytest.mark.parametrize("family", FAMILIES)
def test_seeds_differ(family):
    a = seabed_family(family, np.random.default_rng(1), EXTENT)
    b = seabed_family(family, np.random.default_rng(2), EXTENT)
    assert a != b and a.family == b.family == family
    assert a == seabed_family(family, np.random.default_rng(1), EXTENT)
    s1 = survey_spec(seed=1, family=family, base=small_base())
    s2 = survey_spec(seed=2, family=family, base=small_base())
    assert s1.seabed != s2.seabed and s1.seabed.extent_m == EXTENT


def test_random_family_from_seed():
    picks = {survey_spec(seed=s, family="random").seabed.family for s in range(12)}
    assert picks <= set(FAMILIES) and len(picks) >= 3
    assert survey_spec(seed=5, family="random") == survey_spec(seed=5, family="random")


def _band_variance(seabed, *, half_m: float = 25.0, scale_m=(2.0, 6.0)) -> float:
    """Variance of the height at 2-6 m scale (difference of Gaussians, sigma = scale / 4).

    Over the central +-``half_m`` square, where every family's regions reach.
    """
    g = 0.2
    xs = np.arange(-half_m, half_m, g)
    xx, yy = np.meshgrid(xs, xs)
    h = seabed.height(xx, yy)
    fine = ndimage.gaussian_filter(h, scale_m[0] / 4 / g)
    coarse = ndimage.gaussian_filter(h, scale_m[1] / 4 / g)
    return float(np.var(fine - coarse))


def test_rock_and_boulders_rougher_at_metre_scale_than_flat_sand():
    var = {}
    for family in ("flat_sand", "rock_outcrop", "boulder_field"):
        var[family] = [
            _band_variance(
                build_seabed(seabed_family(family, np.random.default_rng(s), EXTENT), rng)
            )
            for s, rng in ((s, np.random.default_rng(100 + s)) for s in range(3))
        ]
    sand, typical_sand = max(var["flat_sand"]), np.median(var["flat_sand"])
    assert min(var["rock_outcrop"]) > 20 * sand, var
    assert min(var["boulder_field"]) > 2 * sand, var
    assert np.median(var["boulder_field"]) > 20 * typical_sand, var


def test_relief_features():
    """Ledges are steep (they cast shadows), boulders are counted, sand waves are gridded."""
    ext = (-20.0, 20.0, -20.0, 20.0)
    ledges = Outcrop(radius_m=15.0, n_ledges=3, mound_density_per_m2=0.0, ledge_height_m=(0.5, 0.5))
    spec = SeabedSpec(extent_m=ext, roughness_rms_m=0.0, outcrops=(ledges,))
    bed = build_seabed(spec, np.random.default_rng(0))
    slope = np.hypot(*np.gradient(bed.fine[0], spec.grid_m))
    assert slope.max() > 1.5 and bed.relief_counts == {"ledges": 3, "mounds": 0}
    rocks = BoulderField(radius_m=15.0, density_per_m2=0.05, irregularity=0.0)
    bed = build_seabed(
        replace(spec, outcrops=(), boulder_fields=(rocks,)), np.random.default_rng(0)
    )
    n = bed.relief_counts["boulders"]
    assert 0.5 * 0.05 * np.pi * 15**2 < n < 1.5 * 0.05 * np.pi * 20**2
    assert 0.1 < bed.fine[0].max() < 2.0
    wave = RippleField(wavelength_m=8.0, amplitude_m=0.2, edge_m=1.0)
    bed = build_seabed(replace(spec, outcrops=(), sand_waves=(wave,)), np.random.default_rng(0))
    assert 0.15 < bed.fine[0].max() < 0.3
    with pytest.raises(ValueError, match="ripples"):
        replace(spec, sand_waves=(RippleField(wavelength_m=0.5),))
    with pytest.raises(ValueError, match="irregularity"):
        replace(spec, patches=(SedimentPatch((0.0, 0.0), 5.0, irregularity=0.9),))
    with pytest.raises(ValueError, match="valid"):
        replace(spec, outcrops=(Outcrop(kind="lava"),))


def test_glass_fibre_fainter_than_metal():
    """Same seeds, same mines (shape, size, place), metal or glass fibre: echo ratio drops."""
    pairs = []
    for seed in (0, 1, 2):
        echoes = {}
        for fraction in (0.0, 1.0):
            spec = survey_spec(
                seed=seed,
                base=replace(small_base(), line_length_m=11.0, object_area_m=(8.0, 3.0)),
                faint_mine_fraction=fraction,
                deep_burial_fraction=0.0,
            )
            truth = simulate_survey(spec, None, write=False).truth
            for o in truth["objects"]:
                assert o["material"] == ("glass_fibre" if fraction else "metal")
                for v in o["views"]:
                    if v["echo_ratio"] is not None:
                        echoes[(o["id"], v["leg_id"], fraction)] = v["echo_ratio"]
        pairs += [(r, echoes[(i, leg, 1.0)]) for (i, leg, f), r in echoes.items() if f == 0.0]
    metal, glass = np.array(pairs).T
    assert metal.size >= 10
    assert np.mean(glass < metal) >= 0.9
    assert np.median(glass / metal) < 0.6
    assert np.median(metal) > 3.0 and np.median(glass) < 3.0


def test_deep_burial_recorded():
    spec = survey_spec(seed=3, base=small_base(objects=9), deep_burial_fraction=1.0)
    assert spec.faint_mine_fraction == 0.0
    truth = simulate_survey(replace(spec, n_lines=1), None, write=False).truth
    mines = [o for o in truth["objects"] if o["subtype"] == "mine"]
    assert len(mines) == 3
    for o in mines:
        assert 0.4 <= o["burial_fraction"] <= 0.7 and o["burial_m"] > 0
        assert o["params"]["burial_m"] == o["burial_m"]


#: Intensity sums of the two legs of ``_default_small()`` made before seabed families,
#: glass fibre and echo ratios existed (the same draws must give the same legs).
_DEFAULT_SUMS = (1153844184, 1048351501)
_DEFAULT_XY = {"O001": (-1.334844, 8.53812), "O004": (-6.199363, -0.682807)}


def test_default_survey_unchanged():
    spec = default_survey()
    assert survey_spec(seed=spec.seed) == spec == survey_spec(family=None)
    assert spec.faint_mine_fraction == spec.deep_burial_fraction == 0.0
    assert spec.seabed.family is None
    assert not (spec.seabed.outcrops or spec.seabed.boulder_fields or spec.seabed.sand_waves)
    small = replace(
        small_base(objects=4, extent=(-60.0, 60.0, -60.0, 60.0)),
        seed=5,
        line_spacing_m=30.0,
        object_area_m=(12.0, 12.0),
        min_separation_m=3.0,
    )
    result = simulate_survey(small, None, write=False)
    sums = [int(leg.intensity.values.astype(np.int64).sum()) for leg in result.legs]
    np.testing.assert_allclose(sums, _DEFAULT_SUMS, rtol=1e-7)
    xy = {o["id"]: (o["x_m"], o["y_m"]) for o in result.truth["objects"]}
    for key, value in _DEFAULT_XY.items():
        np.testing.assert_allclose(xy[key], value, atol=1e-6)
    assert result.truth["seabed"]["family"] is None
    assert {o["material"] for o in result.truth["objects"] if o["subtype"] == "mine"} == {"metal"}


def test_bad_family_and_fractions():
    with pytest.raises(ValueError, match="rock_outcrop") as info:
        survey_spec(family="sandy")
    for name in ("random", *FAMILIES):
        assert repr(name) in str(info.value)
    with pytest.raises(ValueError, match="flat_sand"):
        seabed_family("lava", np.random.default_rng(0), EXTENT)
    with pytest.raises(ValueError, match="faint_mine_fraction"):
        survey_spec(faint_mine_fraction=1.5)
    with pytest.raises(TypeError):
        SEABED_FAMILIES["new"] = SEABED_FAMILIES["mud"]  # read-only

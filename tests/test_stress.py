"""Numerical stress cases not covered by the per-module tests.

Dempster's rule at (near-)total conflict, a thousand views, tiny masses and view
orders are in ``tests/mlo/test_evidence_stress.py``; the MRF's constant, all-zero,
all-NaN and saturated images in ``tests/mlo/test_detect.py``; Hausdorff on empty
sets in ``tests/mlo/test_match.py``; line of sight at altitude 0 in
``tests/mlo/test_shadow.py``. Here:

- memberships of :mod:`mlo.classify` exactly at their breakpoints (0 and 1 exactly),
  at 0 and infinite distances, and a NaN parameter never becoming a silent NaN mass;
- Hausdorff on single points, identical sets, duplicated points, 200 000-point sets,
  coordinates of projected size (1e6 m), float32 points;
- the MRF on binary (two- and three-level) images, over 60 orders of magnitude of
  scale, on float32 and float64, tiny images, mostly-NaN images, an inf pixel;
- geometry: altitude near 0 (slant = ground range, a ground-range leg), objects at
  nadir and at the far edge of the swath, grazing angles below 1 degree (shadow
  lengths against similar triangles), georeferencing at nadir and at the swath edge;
- float32 against float64 (shadows, memberships, masses, Hausdorff, MRF).

Every case asserts a value, not only the absence of an exception.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mlo import classify as mc
from mlo.evidence import FRAME, MassError, decide, mass_from_memberships
from mlo.match import ShadowMatcher, hausdorff
from mlo.shadow import line_of_sight_shadow, shadow_length_flat


def assert_mass(m: np.ndarray) -> None:
    assert m.shape[-1] == 16
    assert np.all(np.isfinite(m)) and np.all(m >= 0)
    np.testing.assert_allclose(m.sum(axis=-1), 1.0, atol=1e-12)
    assert np.all(m[..., 0] == 0)


# ---------------------------------------------------------------- memberships


@pytest.mark.parametrize("cls", ["cylinder", "sphere", "cone"])
def test_omega_par_is_exactly_0_and_1_at_the_trapezoid_corners(cls):
    table = mc.MINE_DIMENSIONS[cls]
    middle = {name: 0.5 * (lo + hi) for name, (lo, hi, _) in table.items()}
    for name, (lo, hi, ramp) in table.items():
        at = {
            lo - ramp: 0.0,
            lo: 1.0,
            hi: 1.0,
            hi + ramp: 0.0,
            0.0: 0.0,
            1e300: 0.0,
            lo - 0.5 * ramp: 0.5,
        }
        for x, expected in at.items():
            got = mc.omega_par(cls, {**middle, name: x})
            assert 0.0 <= got <= 1.0
            assert got == pytest.approx(expected, abs=1e-12)
            if expected in (0.0, 1.0):
                assert got == expected  # exactly, not approximately
    xs = np.linspace(-1.0, 5.0, 601)
    got = mc.omega_par(cls, {**middle, next(iter(table)): xs})
    assert got.shape == xs.shape and np.all((got >= 0) & (got <= 1))


@pytest.mark.parametrize("cls", ["cylinder", "sphere", "cone"])
def test_omega_high_is_floor_and_1_exactly_at_its_ends(cls):
    a0, a1, floor = mc.ELONGATION[cls]
    assert mc.omega_high(cls, a0) == floor
    assert mc.omega_high(cls, a1) == 1.0
    beyond = a1 + np.sign(a1 - a0) * 100.0
    before = a0 - np.sign(a1 - a0) * 0.4
    assert mc.omega_high(cls, beyond) == 1.0
    assert mc.omega_high(cls, before) == floor
    assert mc.omega_high(cls, 1.0) in (floor, 1.0)  # a round highlight: one end or the other
    assert mc.omega_high(cls, float("nan")) == 1.0  # no evidence


def test_omega_haus_at_zero_expected_and_infinite_distance():
    assert mc.omega_haus(0.0) == 1.0
    assert mc.omega_haus(0.1, expected_m=0.1) == 1.0
    assert mc.omega_haus(0.0, best_m=0.0) == 1.0
    assert mc.omega_haus(np.inf) == 0.0
    assert mc.omega_haus(np.inf, best_m=0.0) == 0.0
    assert mc.omega_haus(0.3, best_m=np.inf) == mc.omega_haus(
        0.3
    )  # no finite best: no relative term
    h = np.array([0.0, 1e-300, 0.1, 1.0, 10.0, 1e10, np.inf])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or invalid-value warnings
        w = mc.omega_haus(h, best_m=0.05)
    assert w.shape == h.shape and np.all(np.isfinite(w))
    assert w[0] == w[1] == w[2] == 1.0 and w[-1] == 0.0 and w[-2] == 0.0
    assert np.all(np.diff(w) <= 0)


def test_omega_haus_of_an_astronomic_finite_distance_is_zero():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert mc.omega_haus(1e200) == 0.0


def test_memberships_at_0_and_1_give_the_expected_decisions():
    for i, cls in enumerate(FRAME[:3]):
        w = [0.0, 0.0, 0.0]
        w[i] = 1.0
        m = mass_from_memberships(*w)
        assert_mass(m)
        assert decide(m) == cls
    m = mass_from_memberships(0.0, 0.0, 0.0)
    assert_mass(m)
    assert decide(m) == "clutter"
    # float32 memberships (e.g. from float32 products) give the float64 mass
    w32 = np.array([1.0, 0.3, 0.0], dtype=np.float32)
    np.testing.assert_array_equal(
        mass_from_memberships(*w32), mass_from_memberships(*w32.astype(np.float64))
    )


def test_a_nan_parameter_never_becomes_a_silent_nan_mass():
    w = mc.omega_par("sphere", {"radius_m": np.nan})
    assert np.isnan(w)  # propagated, not replaced
    with pytest.raises(MassError, match="omega_sph"):
        mass_from_memberships(0.5, w, 0.0)
    with pytest.raises(MassError):
        mass_from_memberships(1.0 + 1e-12, 0.0, 0.0)


# ---------------------------------------------------------------- Hausdorff


def test_hausdorff_single_points_identical_and_duplicated_sets():
    assert hausdorff(np.array([[0.0, 0.0]]), np.array([[3.0, 4.0]])) == 5.0
    a = np.random.default_rng(0).random((50, 2))
    assert hausdorff(a, a) == 0.0
    assert hausdorff(a, np.concatenate([a, a, a[::-1]])) == 0.0  # duplicates change nothing
    assert hausdorff(np.zeros((7, 2)), np.zeros((1, 2))) == 0.0
    # one point against a set: the farthest point of the set
    far = np.linalg.norm(a - a[0], axis=1).max()
    assert hausdorff(a[:1], a) == pytest.approx(far, rel=1e-15)


def test_hausdorff_very_large_sets():
    rng = np.random.default_rng(1)
    a = rng.random((200_000, 2)) * 100.0
    assert hausdorff(a, a) == 0.0
    assert hausdorff(a, a + np.array([0.5, 0.0])) == pytest.approx(0.5, abs=1e-9)
    b = a.copy()
    b[12345] += np.array([0.0, 7.0])  # one outlier 7 m away dominates (max over points)
    d = hausdorff(a, b)
    assert 0.0 < d <= 7.0 and np.isfinite(d)
    assert hausdorff(a[:1000], b[:1000]) == 0.0


def test_hausdorff_at_projected_coordinates_and_in_float32():
    rng = np.random.default_rng(2)
    a = rng.random((500, 2)) * 20.0
    b = a + rng.normal(0.0, 0.1, a.shape)
    ref = hausdorff(a, b)
    offset = np.array([500_000.0, 5_400_000.0])  # UTM easting / northing
    assert hausdorff(a + offset, b + offset) == pytest.approx(ref, abs=1e-8)
    got32 = hausdorff(a.astype(np.float32), b.astype(np.float32))
    assert got32 == pytest.approx(ref, rel=1e-5)


def test_shadow_matcher_single_pixel_and_full_frame_masks():
    one = np.zeros((40, 50), bool)
    one[10, 10] = True
    two = np.zeros((40, 50), bool)
    two[13, 14] = True
    assert ShadowMatcher(one, 0.1, 0.1).distance(two) == pytest.approx(0.5)
    assert ShadowMatcher(one, 0.1, 0.1).distance(one) == 0.0
    full = np.ones((40, 50), bool)  # the perimeter is the frame border
    assert ShadowMatcher(full, 0.1, 0.2).distance(full) == 0.0
    res = ShadowMatcher(full, 0.1, 0.2).match(np.stack([full, one, two]), early_abandon=False)
    assert res.distance_m[0] == 0.0 and np.all(np.isfinite(res.distance_m))
    assert res.best_m == 0.0


# ---------------------------------------------------------------- MRF


def _scene(rng, shape=(160, 220)):
    from tests.mlo.test_detect import make_scene

    return make_scene(rng, shape, ((60, 70),))


def test_mrf_on_binary_images():
    from mlo.detect import BACKGROUND, HIGHLIGHT, SHADOW, segment

    img = np.ones((120, 160), np.float32)
    img[40:55, 60:66] = 8.0  # highlight
    img[40:55, 66:96] = 0.0  # its shadow, exactly zero
    labels = segment(img)
    assert np.mean(labels[40:55, 60:66] == HIGHLIGHT) == 1.0
    assert np.mean(labels[40:55, 66:96] == SHADOW) > 0.75
    outside = np.ones(img.shape, bool)
    outside[35:60, 55:100] = False
    assert np.all(labels[outside] == BACKGROUND)
    # two levels only: a dark block in an otherwise constant image is shadow
    two = np.ones((120, 160), np.float32)
    two[40:60, 50:90] = 0.0
    labels = segment(two)
    assert np.mean(labels[40:60, 50:90] == SHADOW) > 0.75
    assert not np.any(labels == HIGHLIGHT)


@pytest.mark.parametrize("scale", [1e-30, 1e-6, 1e6, 1e30])
def test_mrf_labels_do_not_depend_on_the_intensity_scale(scale):
    from mlo.detect import segment

    img, _, _ = _scene(np.random.default_rng(3))
    ref = segment(img)
    scaled = img.astype(np.float64) * scale
    np.testing.assert_array_equal(segment(scaled), ref)


def test_mrf_float32_and_float64_agree():
    from mlo.detect import segment

    img, _, sm = _scene(np.random.default_rng(4))
    l32 = segment(img.astype(np.float32))
    l64 = segment(img.astype(np.float64))
    np.testing.assert_array_equal(l32, l64)
    assert np.mean(l32[sm] == 0) > 0.8


@pytest.mark.parametrize(
    "shape",
    [
        (1, 1),
        (3, 3),
        (5, 5),
        (1, 60),  # fewer rows than one initialisation box
        (60, 1),
        (2, 60),
    ],
)
def test_mrf_tiny_images_are_background(shape):
    from mlo.detect import BACKGROUND, segment

    rng = np.random.default_rng(5)
    labels = segment(rng.gamma(1.0, 1.0, shape))
    assert labels.shape == shape and labels.dtype == np.uint8
    assert np.all(labels == BACKGROUND)


def test_mrf_mostly_nan_image_and_an_inf_pixel():
    from mlo.detect import BACKGROUND, segment

    img, _, _ = _scene(np.random.default_rng(6))
    ref = segment(img)
    mostly = np.full(img.shape, np.nan, np.float32)
    mostly[:5, :5] = img[:5, :5]  # 25 valid pixels: too few for class statistics
    assert np.all(segment(mostly) == BACKGROUND)
    bad = img.copy()
    bad[150, 200] = np.inf  # far from the object: a single bad sample does not spread
    labels = segment(bad)
    assert set(np.unique(labels)) <= {0, 1, 2}
    changed = labels != ref
    changed[145:156, 195:206] = False
    assert not changed.any()


# ---------------------------------------------------------------- geometry


@pytest.mark.parametrize("altitude", [0.0, 1e-12, 1e-6])
def test_slant_is_ground_range_at_altitude_near_zero(altitude):
    from mlo.preprocess import slant_to_ground_range

    s = np.array([1e-3, 0.5, 10.0, 200.0])
    g = slant_to_ground_range(s, altitude)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, s, rtol=0, atol=1e-9)  # a**2 / (2 s) <= 5e-10 m
    below = slant_to_ground_range(0.5 * altitude, altitude)
    assert np.isnan(below) if altitude > 0 else below == 0.0  # water column: no ground
    assert slant_to_ground_range(altitude, altitude) == 0.0  # exactly at nadir


def test_ground_range_leg_at_altitude_near_zero():
    from mlo.leg import validate_leg
    from mlo.preprocess import to_ground_range
    from tests.mlo.test_preprocess import N_SAMPLE, SLANT, synthetic_leg

    n = 20
    values = np.ones((2, n, N_SAMPLE))
    values[1, 10, 250] = 100.0  # a point target at slant 25.05 m
    leg = synthetic_leg(intensity=values, altitude=np.full(n, 1e-3), n_ping=n)
    gr = to_ground_range(leg, pixel_size_m=0.1)
    validate_leg(gr)
    out = gr["intensity"].values
    assert np.isfinite(out[:, :, 1:-1]).all()  # no water column: data from nadir outward
    peak = gr["ground_range"].values[np.nanargmax(out[1, 10])]
    assert peak == pytest.approx(SLANT[250], abs=0.1)


@pytest.mark.parametrize(("altitude", "ground"), [(1.0, 60.0), (0.5, 45.0), (0.1, 30.0)])
def test_shadow_length_at_grazing_angles_below_one_degree(altitude, ground):
    assert np.degrees(np.arctan2(altitude, ground)) < 1.0
    h = 0.8 * altitude
    px = 0.05
    grid = np.arange(0.0, 400.0, px) + px / 2
    heights = np.zeros((3, grid.size))
    j = int(np.searchsorted(grid, ground))
    heights[:, j : j + 10] = h  # a 0.5 m wide box
    shadow = line_of_sight_shadow(heights, grid, altitude)
    expected = shadow_length_flat(h, grid[j + 9], altitude)  # behind the far edge
    assert np.all(shadow.sum(axis=1) * px == pytest.approx(expected, abs=px))
    assert not shadow[:, : j + 10].any()
    # float32 heights and ground ranges: within one pixel of the float64 answer
    s32 = line_of_sight_shadow(heights.astype(np.float32), grid.astype(np.float32), altitude)
    assert np.abs(s32.sum(axis=1) - shadow.sum(axis=1)).max() <= 1


def test_classifier_shadows_in_float32_and_float64_agree():
    from mlo.shapes import cylinder_height, sphere_height

    ground = 20.0 + 0.05 * np.arange(140)
    for hmap in (
        cylinder_height(
            (80, 140),
            0.05,
            0.05,
            radius_m=0.3,
            length_m=2.0,
            orientation_deg=30.0,
            burial_m=0.1,
            center_rc=(40, 20),
        ),
        sphere_height((80, 140), 0.05, 0.05, radius_m=0.5, burial_m=0.2, center_rc=(40, 20)),
    ):
        s64 = line_of_sight_shadow(hmap, ground, 10.0)
        s32 = line_of_sight_shadow(hmap.astype(np.float32), ground, 10.0)
        assert s64.sum() > 100
        assert np.count_nonzero(s64 != s32) <= 0.01 * s64.sum()


def _view(rng, *, altitude, ground, cls="cylinder"):
    from mlo.sim import simulate_view
    from mlo.sim.scene import random_object

    return simulate_view(
        random_object(cls, "mine", rng),
        altitude_m=altitude,
        ground_range_m=ground,
        aspect_deg=30.0,
        seabed="sand",
        pixel_m=0.1,
        rng=rng,
    )


@pytest.mark.parametrize(
    ("altitude", "ground", "where"),
    [
        (10.0, 1.0, "nadir"),
        (8.0, 3.0, "near nadir"),
        (12.0, 75.0, "swath edge"),
        (1.0, 60.0, "grazing 0.95 deg"),
    ],
)
def test_classifying_views_at_nadir_swath_edge_and_grazing(altitude, ground, where):
    from benchmarks.classify import true_mask_contact

    rng = np.random.default_rng(8)
    view = _view(rng, altitude=altitude, ground=ground)
    snippet = view.snippet
    assert np.isfinite(snippet).all() and 0.5 < float(np.mean(snippet)) < 1.5, where
    assert view.geometry.range0_m >= 0
    out = mc.classify_contact(true_mask_contact(view, where))
    assert_mass(out.mass)
    assert decide(out.mass) in FRAME
    for fit in out.fits.values():
        assert 0.0 <= fit.omega_final <= 1.0
        assert fit.hausdorff_m >= 0  # inf when nothing cast a shadow, never NaN
        assert not np.isnan(fit.hausdorff_m)
    if where == "nadir":
        # straight below the sonar nothing is visible as a highlight: no class fits
        assert not view.true_highlight_mask.any() or decide(out.mass) == "clutter"


def test_georeferencing_at_nadir_and_at_the_swath_edge():
    from mlo.geo import Georeferencer
    from tests.mlo.test_geo import track_leg

    leg = track_leg(1, n=60, heading=np.full(60, 45.0))
    # a steady heading: with a wobbling one, beams 75 m out cross each other
    leg = leg.assign_coords(heading=("ping", np.full(60, 45.0)))
    geo = Georeferencer(leg)
    pings = np.arange(5.0, 55.0, 7.0)
    x0, y0 = geo.pixel_to_xy("starboard", pings, 0.0)
    xp, yp = geo.pixel_to_xy("port", pings, 0.0)
    np.testing.assert_allclose(x0, xp, atol=1e-9)  # nadir is the same point on both sides
    np.testing.assert_allclose(y0, yp, atol=1e-9)
    np.testing.assert_allclose(x0, np.interp(pings, np.arange(60), geo.x), atol=1e-6)
    for edge in (75.0, 150.0):
        xe, ye = geo.pixel_to_xy("starboard", pings, edge)
        np.testing.assert_allclose(np.hypot(xe - x0, ye - y0), edge, rtol=1e-9)
        side, ping, rng_m = geo.xy_to_pixel(xe, ye)
        assert np.all(side == "starboard")
        np.testing.assert_allclose(ping, pings, atol=1e-3)
        np.testing.assert_allclose(rng_m, edge, atol=1e-3)
    xn, yn = geo.pixel_to_xy("starboard", pings, 1e-9)  # just off nadir
    assert np.all(np.isfinite(xn)) and np.all(np.hypot(xn - x0, yn - y0) < 1e-6)

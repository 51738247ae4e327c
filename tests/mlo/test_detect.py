"""Tests of mlo.detect: the MRF kernel, highlight-shadow pairs, tiled detection over a leg.

Truth comes from scenes built here from numpy (Gamma speckle with known highlight and
shadow rectangles), not from the MRF's own model.
"""

from __future__ import annotations

import dask.array as da
import numpy as np
import pytest
import xarray as xr

from mlo.detect import (
    BACKGROUND,
    HIGHLIGHT,
    SHADOW,
    SizeLimits,
    detect,
    find_pairs,
    max_shadow_length_m,
    prescreen,
    segment,
    segment_full,
)
from mlo.errors import SonarDataError
from mlo.leg import PING_COORDS

PIX = 0.1  # m, both axes, in the scenes below


def make_scene(
    rng: np.random.Generator,
    shape: tuple[int, int] = (200, 300),
    objects: tuple[tuple[int, int], ...] = ((80, 100),),
    *,
    looks: float = 1.0,
    size_px: tuple[int, int, int] = (15, 6, 30),
    highlight: float = 6.0,
    shadow: float = 0.1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gamma speckle (``looks``) of mean 1 with objects: a highlight of ``size_px[0]`` rows
    x ``size_px[1]`` columns at each (row, col), its shadow of ``size_px[2]`` columns
    directly behind it in range. Returns (image float32, highlight mask, shadow mask)."""
    mean = np.ones(shape)
    hm = np.zeros(shape, dtype=bool)
    sm = np.zeros(shape, dtype=bool)
    h, w, length = size_px
    for r, c in objects:
        hm[r : r + h, c : c + w] = True
        sm[r : r + h, c + w : c + w + length] = True
    mean[hm] = highlight
    mean[sm] = shadow
    img = rng.gamma(looks, mean / looks).astype(np.float32)
    return img, hm, sm


def make_gr_leg(
    intensity: np.ndarray,
    *,
    pixel_m: float = PIX,
    altitude_m: float = 10.0,
    leg_id: str = "synthetic",
) -> xr.Dataset:
    """A ground-range leg (contracts.md) around an intensity array (2, n_pings, n_cols)."""
    intensity = np.asarray(intensity, dtype=np.float32)
    n_ping, n_gr = intensity.shape[1:]
    t0 = np.datetime64("2024-01-01T00:00:00", "ns")
    nav = {
        "time": t0 + (np.arange(n_ping) * 100_000_000).astype("timedelta64[ns]"),
        "lat": np.full(n_ping, 45.0),
        "lon": -60.0 + np.arange(n_ping) * 1e-6,
        "heading": np.full(n_ping, 90.0),
        "altitude": np.full(n_ping, altitude_m),
        "depth": np.full(n_ping, 5.0),
        "speed": np.full(n_ping, 1.0),
        "pitch": np.zeros(n_ping),
        "roll": np.zeros(n_ping),
    }
    coords = {
        "side": ["port", "starboard"],
        "ground_range": ("ground_range", pixel_m / 2 + pixel_m * np.arange(n_gr)),
    }
    for name in PING_COORDS:
        coords[name] = ("ping", nav[name])
    attrs = {
        "pixel_along_m": pixel_m,
        "pixel_across_m": pixel_m,
        "leg_id": leg_id,
        "frequency_hz": 6.0e5,
        "sound_speed_m_s": 1500.0,
        "slant_range_max_m": 60.0,
        "sonar": "synthetic",
        "source": "tests",
    }
    return xr.Dataset(
        {"intensity": (("side", "ping", "ground_range"), intensity)}, coords=coords, attrs=attrs
    )


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


# ---------------------------------------------------------------- segment


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("looks", [1.0, 3.0])
def test_segment_recovers_highlight_and_shadow(seed, looks):
    img, hm, sm = make_scene(np.random.default_rng(seed), looks=looks)
    labels = segment(img)
    assert labels.dtype == np.uint8
    assert labels.shape == img.shape
    assert set(np.unique(labels)) <= {SHADOW, BACKGROUND, HIGHLIGHT}
    assert iou(labels == SHADOW, sm) > 0.75
    assert iou(labels == HIGHLIGHT, hm) > 0.6
    # Away from the object (2 pixels of slack for the windowed data term) it is seabed.
    far = ~np.pad(hm | sm, 0)
    far[60:115, 80:150] = False
    assert np.count_nonzero(labels[far] != BACKGROUND) < 0.002 * far.sum()


def test_segment_fits_class_laws():
    img, _, _ = make_scene(np.random.default_rng(3), looks=2.0, highlight=8.0, shadow=0.2)
    res = segment_full(img)
    shadow, bg, high = res.laws
    # Means in units of the image median (Gamma(2) speckle: median = 0.839 of the mean).
    assert bg.mean == pytest.approx(1 / 0.839, rel=0.1)
    assert bg.shape == pytest.approx(2.0, rel=0.15)
    assert shadow.mean / bg.mean == pytest.approx(0.2, abs=0.08)
    assert high.mean / bg.mean == pytest.approx(8.0, rel=0.3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segment_plain_seabed_has_no_pairs(seed):
    img, _, _ = make_scene(np.random.default_rng(seed), shape=(300, 300), objects=())
    labels = segment(img)
    assert np.count_nonzero(labels != BACKGROUND) < 0.001 * labels.size
    pairs = find_pairs(
        labels,
        side="port",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=PIX * np.arange(300),
        altitude_m=np.full(300, 10.0),
    )
    assert pairs == []


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_sidescan_prior_favours_highlight_with_shadow_behind(seed):
    kept = {}
    for shadow in (1.0, 0.1):  # a faint bright patch without, then with, a shadow behind
        img, hm, _ = make_scene(np.random.default_rng(seed), highlight=3.5, shadow=shadow)
        with_prior = np.count_nonzero(segment(img, gamma_highlight=3.0)[hm] == HIGHLIGHT)
        without = np.count_nonzero(segment(img, gamma_highlight=0.0)[hm] == HIGHLIGHT)
        kept[shadow] = with_prior / without
    assert kept[1.0] < 0.85
    assert kept[0.1] > 0.85
    assert kept[0.1] > kept[1.0] + 0.1


def test_segment_constant_image_is_background():
    labels = segment(np.full((50, 60), 3.0, dtype=np.float32))
    assert np.all(labels == BACKGROUND)


def test_segment_zero_and_all_nan_images():
    assert np.all(segment(np.zeros((40, 40))) == BACKGROUND)
    assert np.all(segment(np.full((40, 40), np.nan)) == BACKGROUND)


def test_segment_saturated_image_is_defined():
    rng = np.random.default_rng(5)
    img, _, sm = make_scene(rng)
    sat = np.minimum(img * 3.0, 4.0)  # a quarter of the seabed clipped at 4.0
    assert np.mean(sat == 4.0) > 0.25
    labels = segment(sat)
    assert labels.dtype == np.uint8
    assert set(np.unique(labels)) <= {0, 1, 2}
    # The shadow is still found, and the clipped seabed is not called shadow.
    assert np.mean(labels[sm] == SHADOW) > 0.9
    assert np.mean(labels == SHADOW) < 0.1
    heavy = segment(np.minimum(img * 10.0, 2.0))  # 80 % clipped: defined, nothing bright
    assert np.count_nonzero(heavy == HIGHLIGHT) == 0
    assert np.all(segment(np.full((30, 30), 65535.0)) == BACKGROUND)


def test_segment_nan_pixels_are_excluded():
    rng = np.random.default_rng(6)
    img, _hm, sm = make_scene(rng)
    img[:, :40] = np.nan  # nadir gap
    img[150:160] = np.nan  # dropped pings
    labels = segment(img)
    assert np.all(labels[:, :40] == BACKGROUND)
    assert np.all(labels[150:160] == BACKGROUND)
    assert iou(labels == SHADOW, sm) > 0.75


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"data_window": 2}, "data_window"),
        ({"data_window": (3, 2)}, "data_window"),
        ({"data_window": (3,)}, "data_window"),
        ({"data_window": 1.5}, "data_window"),
        ({"class_prior": (0.5, 0.5)}, "class_prior"),
        ({"n_iter": 0}, "n_iter"),
        ({"shadow_max_ratio": 1.5}, "shadow_max_ratio"),
    ],
)
def test_segment_rejects_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        segment(np.ones((10, 10)), **kw)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segment_window_one_column_wide_keeps_a_one_pixel_highlight(seed):
    # A highlight one pixel deep in range (a facet, a thin echo): the square window
    # smears it over three columns, a window one column wide keeps its width.
    img, hm, sm = make_scene(np.random.default_rng(seed), looks=3.0, size_px=(15, 1, 30))
    square = segment(img) == HIGHLIGHT
    thin = segment(img, data_window=[3, 1]) == HIGHLIGHT
    assert iou(thin, hm) > 0.6
    assert iou(square, hm) < 0.5
    assert iou(segment(img, data_window=(3, 1)) == SHADOW, sm) > 0.75


def test_segment_rejects_non_2d():
    with pytest.raises(ValueError, match="2-D"):
        segment(np.ones((2, 10, 10)))


def test_local_normalisation_removes_gain_ramp():
    rng = np.random.default_rng(7)
    img, _, sm = make_scene(rng, shape=(200, 400), objects=((80, 250),))
    ramp = np.linspace(0.3, 3.0, 400)[None, :]
    plain = segment(img * ramp)
    local = segment(img * ramp, background_block=64)
    # Without it the bright far range is "highlight" and the dark near range "shadow".
    assert np.count_nonzero(plain != BACKGROUND) > 5 * np.count_nonzero(local != BACKGROUND)
    assert iou(local == SHADOW, sm) > 0.7


# ---------------------------------------------------------------- pairs and sizes


def test_max_shadow_length_geometry():
    # h R / (A - h): 1 m object at 30 m range from 10 m altitude -> 3.33 m.
    assert max_shadow_length_m(30.0, 10.0, 1.0) == pytest.approx(30 / 9)
    assert np.isinf(max_shadow_length_m(30.0, 1.0, 1.5))


def test_find_pairs_sizes_in_metres_and_flags_large():
    rng = np.random.default_rng(8)
    img, hm, sm = make_scene(
        rng, shape=(300, 400), objects=((40, 160), (150, 200)), size_px=(15, 6, 30)
    )
    # A wreck: 10 m along track, with a 12 m shadow.
    big_h = np.zeros_like(hm)
    big_s = np.zeros_like(sm)
    big_h[200:300, 100:120] = True
    big_s[200:300, 120:240] = True
    labels = np.full(img.shape, BACKGROUND, dtype=np.uint8)
    labels[hm | big_h] = HIGHLIGHT
    labels[sm | big_s] = SHADOW
    pairs = find_pairs(
        labels,
        side="starboard",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=PIX * np.arange(400),
        altitude_m=np.full(300, 10.0),
    )
    assert len(pairs) == 3
    small = [p for p in pairs if p.flag is None]
    assert len(small) == 2
    for p in small:
        assert p.sizes["highlight_along_m"] == pytest.approx(1.5)
        assert p.sizes["shadow_length_m"] == pytest.approx(3.0)
        assert p.sizes["highlight_area_m2"] == pytest.approx(0.9)
    (wreck,) = [p for p in pairs if p.flag]
    assert wreck.flag.startswith("too large for a mine")
    assert "highlight_along 10.0 m" in wreck.flag
    # Also in pixel terms the same object at a coarser pixel is judged the same in metres.
    coarse = find_pairs(
        labels[::2, ::2],
        side="starboard",
        pixel_along_m=2 * PIX,
        pixel_across_m=2 * PIX,
        ground_range_m=2 * PIX * np.arange(200),
        altitude_m=np.full(150, 10.0),
    )
    assert sorted(p.flag is None for p in coarse) == [False, True, True]


def test_find_pairs_requires_shadow_behind_in_range():
    labels = np.full((100, 200), BACKGROUND, dtype=np.uint8)
    labels[40:55, 100:106] = HIGHLIGHT
    labels[40:55, 60:98] = SHADOW  # shadow nearer the sonar than the highlight
    pairs = find_pairs(
        labels,
        side="port",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=PIX * np.arange(200),
        altitude_m=np.full(100, 10.0),
    )
    assert pairs == []
    labels[40:55, 108:130] = SHADOW  # now also behind it
    pairs = find_pairs(
        labels,
        side="port",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=PIX * np.arange(200),
        altitude_m=np.full(100, 10.0),
    )
    assert len(pairs) == 1
    assert pairs[0].sizes["shadow_length_m"] == pytest.approx(2.2)


def test_find_pairs_flags_open_shadow():
    labels = np.full((100, 200), BACKGROUND, dtype=np.uint8)
    labels[40:55, 150:156] = HIGHLIGHT
    labels[40:55, 156:180] = SHADOW
    valid = np.ones(labels.shape, dtype=bool)
    valid[:, 180:] = False  # beyond max range
    (pair,) = find_pairs(
        labels,
        side="port",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=PIX * np.arange(200),
        altitude_m=np.full(100, 10.0),
        valid=valid,
    )
    assert pair.flag == "shadow runs into no data (open shadow)"


# ---------------------------------------------------------------- detect over a leg

PORT_OBJECTS = ((100, 150), (700, 600), (1200, 300))


@pytest.fixture(scope="module")
def leg_and_truth():
    rng = np.random.default_rng(10)
    port, hm, sm = make_scene(rng, shape=(1400, 900), objects=PORT_OBJECTS)
    stbd, _, _ = make_scene(rng, shape=(1400, 900), objects=())
    return make_gr_leg(np.stack([port, stbd])), hm, sm


@pytest.fixture(scope="module")
def detections(leg_and_truth):
    return detect(leg_and_truth[0])


def test_detect_finds_every_object_and_nothing_else(detections):
    cands = detections.candidates
    assert [c.side for c in cands] == ["port"] * 3
    assert all(c.flag is None for c in cands)
    found = sorted(c.centroid_rc for c in cands)
    for (r, col), (fr, fc) in zip(sorted(PORT_OBJECTS), found, strict=True):
        # Highlight centre is at (r + 7, col + 2.5); within 0.3 m.
        assert abs(fr - (r + 7)) * PIX < 0.3
        assert abs(fc - (col + 2.5)) * PIX < 0.3


def test_detect_labels_match_truth(detections, leg_and_truth):
    _, _hm, sm = leg_and_truth
    lab = detections.labels
    assert lab.dims == ("side", "ping", "ground_range")
    assert lab.dtype == np.uint8
    port = lab.sel(side="port").values
    assert iou(port == SHADOW, sm) > 0.75
    assert np.count_nonzero(lab.sel(side="starboard").values != BACKGROUND) < 200


def test_detect_stats_count_skipped_tiles(detections, leg_and_truth):
    st = detections.stats
    # 1400 x 900 in 512 x 512 tiles: 3 x 2 per side.
    assert st["tiles"] == 12
    assert st["per_side"]["port"]["tiles"] == 6
    # The three objects sit in three different port tiles; plain seabed tiles are skipped.
    assert st["per_side"]["port"]["tiles_skipped"] == 3
    assert st["per_side"]["starboard"]["tiles_skipped"] >= 5
    assert st["pixels"] == 2 * 1400 * 900
    assert st["candidates"] == 3
    off = detect(leg_and_truth[0], use_prescreen=False)
    assert off.stats["tiles_skipped"] == 0
    assert sorted(c.centroid_rc for c in off.candidates) == sorted(
        c.centroid_rc for c in detections.candidates
    )


def test_detect_thin_pass_adds_no_second_candidate_for_an_object(detections, leg_and_truth):
    # Both passes see the three objects; the second pass's pairs share their highlight
    # pixels with the first pass's and are dropped.
    assert detections.params["thin_pass"] is True
    assert detections.stats["thin_pass_candidates"] == 0
    assert all("thin_pass" not in c.sizes for c in detections.candidates)
    off = detect(leg_and_truth[0], thin_pass=False)
    assert off.params["thin_pass"] is False
    np.testing.assert_array_equal(off.labels.values, detections.labels.values)
    assert [c.centroid_rc for c in off.candidates] == [c.centroid_rc for c in detections.candidates]


def _cand(rows, cols, flag=None):
    from mlo.detect import Candidate

    hm = np.zeros((20, 30), dtype=bool)
    hm[rows, cols] = True
    sm = np.zeros_like(hm)
    sm[rows, cols.stop : cols.stop + 5] = True
    return Candidate(
        side="port",
        bbox=(0, 20, 0, 30),
        highlight_mask=hm,
        shadow_mask=sm,
        centroid_rc=(float(np.mean(np.nonzero(hm)[0])), float(np.mean(np.nonzero(hm)[1]))),
        sizes={},
        flag=flag,
    )


@pytest.mark.parametrize("window", [(3,), (2, 1), (3, 1.5), (3, -1), 3])
def test_detect_rejects_bad_thin_window(window):
    leg = make_gr_leg(np.ones((2, 40, 40), dtype=np.float32))
    with pytest.raises(ValueError, match="thin_window"):
        detect(leg, thin_window=window)


def test_merge_passes_keeps_only_new_echoes():
    from mlo.detect.tiles import _merge_passes

    mine = _cand(slice(2, 6), slice(2, 4))
    wreck = _cand(slice(8, 20), slice(2, 12), flag="too large for a mine: ...")
    again = _cand(slice(3, 5), slice(3, 4))  # inside the first pass's mine
    apart = _cand(slice(10, 13), slice(20, 21))  # a new echo
    freed = _cand(slice(9, 11), slice(2, 3))  # mine-sized, came apart from the wreck
    large_again = _cand(slice(8, 19), slice(3, 9), flag="too large for a mine: ...")
    fragment = _cand(slice(12, 14), slice(4, 5))  # cut out of a group on the wreck
    fragment.sizes["split_from_group"] = 1.0
    thin = [again, apart, freed, large_again, fragment]
    merged, n_kept = _merge_passes([mine, wreck], thin, (20, 30))
    assert n_kept == 2
    assert {id(c) for c in merged} == {id(mine), id(wreck), id(apart), id(freed)}
    assert apart.sizes["thin_pass"] == 1.0 and freed.sizes["thin_pass"] == 1.0
    assert "thin_pass" not in mine.sizes
    assert [c.centroid_rc for c in merged] == sorted(c.centroid_rc for c in merged)


def test_detect_dask_backed_leg_gives_same_result(leg_and_truth, detections):
    leg = leg_and_truth[0]
    lazy = leg.copy()
    lazy["intensity"] = (
        leg["intensity"].dims,
        da.from_array(leg["intensity"].values, chunks=(1, 300, 900)),
    )
    out = detect(lazy)
    np.testing.assert_array_equal(out.labels.values, detections.labels.values)


def test_detect_single_tile_equals_segment():
    rng = np.random.default_rng(11)
    img, _, _ = make_scene(rng, shape=(200, 300))
    leg = make_gr_leg(np.stack([img, img]))
    out = detect(leg, tile_pings=256, tile_cols=512, use_prescreen=False)
    expect = segment(img, background_block=80, lookahead_px=15, shadow_gap_px=10)
    np.testing.assert_array_equal(out.labels.sel(side="port").values, expect)


def test_prescreen():
    rng = np.random.default_rng(12)
    plain, _, _ = make_scene(rng, shape=(512, 512), objects=())
    obj, _, _ = make_scene(rng, shape=(512, 512))
    assert not prescreen(plain)
    assert prescreen(obj)
    assert not prescreen(np.full((64, 64), np.nan))
    assert not prescreen(np.full((64, 64), 2.0))


@pytest.mark.parametrize("kind", ["constant", "saturated", "zeros", "nan_pings", "all_nan"])
def test_detect_edge_cases_are_defined(kind):
    rng = np.random.default_rng(13)
    base, _, _ = make_scene(rng, shape=(300, 400), objects=((100, 100),))
    img = {
        "constant": np.full((300, 400), 1.0),
        "saturated": np.minimum(base * 50.0, 2.0),
        "zeros": np.zeros((300, 400)),
        "nan_pings": np.where(np.arange(300)[:, None] % 7 == 0, np.nan, base),
        "all_nan": np.full((300, 400), np.nan),
    }[kind]
    out = detect(make_gr_leg(np.stack([img, img])))
    assert out.labels.shape == (2, 300, 400)
    assert set(np.unique(out.labels.values)) <= {0, 1, 2}
    if kind in ("constant", "zeros", "all_nan"):
        assert out.candidates == []
        assert np.all(out.labels.values == BACKGROUND)
    if kind == "nan_pings":
        assert np.all(out.labels.values[:, ::7] == BACKGROUND)


def test_detect_rejects_slant_range_leg():
    leg = make_gr_leg(np.ones((2, 20, 30))).rename({"ground_range": "sample"})
    with pytest.raises(SonarDataError, match="ground_range"):
        detect(leg)
    leg = make_gr_leg(np.ones((2, 20, 30)))
    del leg.attrs["pixel_along_m"]
    with pytest.raises(SonarDataError, match="pixel_along_m"):
        detect(leg)


def test_detect_limits_are_metres_not_pixels():
    # The same scene at 0.05 m pixels (objects twice as many pixels) gives the same pairs.
    rng = np.random.default_rng(14)
    img, _, _ = make_scene(
        rng, shape=(600, 600), objects=((100, 350), (400, 400)), size_px=(30, 12, 60)
    )
    leg = make_gr_leg(np.stack([img, img]), pixel_m=0.05)
    out = detect(leg)
    assert len(out.candidates) == 4
    assert all(c.flag is None for c in out.candidates)
    tight = detect(leg, limits=SizeLimits(max_along_m=1.0))
    assert all(c.flag and "too large" in c.flag for c in tight.candidates)


# ---------------------------------------------------------------- faint shadows, rock fields


def _pairs(labels, image=None, **kw):
    n_rows, n_cols = labels.shape
    return find_pairs(
        labels,
        side="starboard",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=PIX / 2 + PIX * np.arange(n_cols),
        altitude_m=np.full(n_rows, 10.0),
        image=image,
        **kw,
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_faint_shadow_and_strong_highlight_candidates(seed):
    rng = np.random.default_rng(30 + seed)
    labels = np.full((200, 300), BACKGROUND, dtype=np.uint8)
    labels[50:65, 100:106] = HIGHLIGHT  # no MRF shadow behind either highlight
    labels[130:145, 100:106] = HIGHLIGHT
    mean = np.ones((200, 300))
    mean[50:65, 100:106] = 2.5
    mean[50:65, 106:120] = 0.7  # a faint shadow (the MRF missed it)
    mean[130:145, 100:106] = 6.0  # a strong highlight whose shadow vanished
    image = rng.gamma(10.0, mean / 10.0)
    assert _pairs(labels) == []  # labels alone: no pair
    cands = _pairs(labels, image)
    assert sorted(round(c.centroid_rc[0]) for c in cands) == [57, 137]
    faint = next(c for c in cands if c.centroid_rc[0] < 100)
    assert faint.sizes["weak_shadow_ratio"] == pytest.approx(0.7, abs=0.08)
    strong = next(c for c in cands if c.centroid_rc[0] > 100)
    assert strong.sizes["highlight_ratio"] == pytest.approx(6.0, rel=0.15)
    assert all(c.flag is None for c in cands)
    # Plain seabed behind a faint highlight: not a candidate.
    mean[50:65, 106:120] = 1.0
    image = rng.gamma(10.0, mean / 10.0)
    assert [round(c.centroid_rc[0]) for c in _pairs(labels, image)] == [137]


def test_shadow_chained_mines_are_split_but_a_wreck_stays_whole():
    labels = np.full((300, 300), BACKGROUND, dtype=np.uint8)
    # Two mine-sized highlights 1.5 m apart along track whose shadows run together
    # (a dark rock field behind them): one group 4.5 m along track.
    labels[20:35, 100:106] = HIGHLIGHT
    labels[50:65, 100:106] = HIGHLIGHT
    labels[20:65, 106:130] = SHADOW
    # A wreck: one highlight 10 m along track.
    labels[150:250, 100:110] = HIGHLIGHT
    labels[150:250, 110:200] = SHADOW
    labels[190:200, 160:166] = HIGHLIGHT  # debris on it
    cands = _pairs(labels)
    small = sorted((c for c in cands if c.flag is None), key=lambda c: c.centroid_rc)
    assert [round(c.centroid_rc[0]) for c in small] == [27, 57]
    for c in small:
        assert c.sizes["shadow_along_m"] <= 2.2  # the shadow on its own rows (+- 0.3 m)
    flagged = [c for c in cands if c.flag]
    assert any(c.flag.startswith("too large for a mine") for c in flagged)
    assert all(c.centroid_rc[0] > 140 for c in flagged)


def test_a_mine_touching_a_rock_is_cut_at_the_neck_but_a_wreck_is_not():
    labels = np.full((400, 300), BACKGROUND, dtype=np.uint8)
    # A mine's highlight (1.5 m along track) touching a rock's (3 m) through a neck one
    # pixel wide: one highlight 4.6 m along track, too large, unless cut.
    labels[20:35, 100:106] = HIGHLIGHT
    labels[35, 102] = HIGHLIGHT
    labels[36:66, 98:108] = HIGHLIGHT
    labels[20:66, 108:130] = SHADOW
    # A wreck: a 19 m highlight of ten 1.5 m pieces joined by necks (ribs, hull plates).
    for k in range(10):
        labels[150 + 19 * k : 165 + 19 * k, 100:108] = HIGHLIGHT
        if k:
            labels[146 + 19 * k : 150 + 19 * k, 103] = HIGHLIGHT
    labels[150:355, 108:200] = SHADOW
    cands = _pairs(labels)
    small = sorted((c for c in cands if c.flag is None), key=lambda c: c.centroid_rc)
    assert [c.centroid_rc[0] for c in small] == pytest.approx([27.0, 50.5], abs=0.6)
    assert all(c.sizes["split_from_group"] == 1.0 for c in small)
    assert small[0].sizes["highlight_along_m"] <= 1.6
    wreck = [c for c in cands if c.centroid_rc[0] > 140]
    assert len(wreck) == 1 and wreck[0].flag.startswith("too large for a mine")
    # Turned off, the mine and the rock stay one candidate, too large.
    whole = [c for c in _pairs(labels, split_necks=False) if c.centroid_rc[0] < 140]
    assert len(whole) == 1 and whole[0].flag.startswith("too large for a mine")


@pytest.mark.parametrize("shape", [(1, 1), (1, 60), (60, 1), (2, 60), (4, 4)])
def test_segment_tiny_images_are_background(shape):
    labels = segment(np.random.default_rng(50).gamma(1.0, 1.0, shape))
    assert labels.shape == shape
    assert np.all(labels == BACKGROUND)


@pytest.mark.parametrize("n_pings", [1, 2, 12, 33])
def test_detect_legs_shorter_than_the_halo(n_pings):
    img, _, _ = make_scene(np.random.default_rng(51), shape=(n_pings, 300), objects=())
    out = detect(make_gr_leg(np.stack([img, img])))
    assert out.labels.shape == (2, n_pings, 300)
    assert out.candidates == []

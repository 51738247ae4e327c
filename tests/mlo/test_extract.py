"""Tests of mlo.extract: cooperating snakes, false-alarm removal, Contacts, real data."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.contact import Contact, ContactGeometry
from mlo.detect import SizeLimits, detect, segment
from mlo.extract import (
    SnakeParams,
    SnakeState,
    cooperating_snakes,
    extract,
    extract_view,
    find_contacts,
    init_from_masks,
    judge,
    local_statistics,
    mask_contour,
    mine_log_lr,
    object_column,
    shadow_height,
    state_masks,
)
from tests.mlo.test_detect import PIX, iou, make_gr_leg, make_scene

GEOM = ContactGeometry(
    altitude_m=10.0,
    range0_m=20.0,
    pixel_along_m=PIX,
    pixel_across_m=PIX,
    heading_deg=45.0,
    side="starboard",
)


def snippet_scene(seed: int, looks: float = 1.0, **kw):
    return make_scene(
        np.random.default_rng(seed), shape=(81, 121), objects=((33, 30),), looks=looks, **kw
    )


# ---------------------------------------------------------------- snakes kernel


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("looks", [1.0, 4.0])
def test_snakes_refine_mrf_masks(seed, looks):
    img, hm, sm = snippet_scene(seed, looks)
    labels = segment(img)
    init = init_from_masks(labels == 2, labels == 0, gap_px=5)
    assert init is not None
    _h0, s0 = state_masks(init, img.shape)
    state, info = cooperating_snakes(img, init, gap_px=5)
    h, s = state_masks(state, img.shape)
    assert info["converged"]
    assert info["energy"] <= info["energy0"]
    assert iou(s, sm) > 0.88
    assert iou(s, sm) >= iou(s0, sm)
    assert iou(h, hm) > 0.6
    # The highlight-shadow constraint: same rows, shadow directly behind the highlight.
    rows = np.arange(state.r0, state.r1)
    assert np.all(state.s0[rows] >= state.h1[rows])
    assert np.all(state.s0[rows] - state.h1[rows] <= 5)
    assert np.array_equal(h.any(axis=1) | s.any(axis=1), s.any(axis=1))


def test_snake_grows_without_control_on_a_long_trough_and_is_flagged():
    # A dark trough 8 m along track (a ripple), a bright crest in front of it: the MRF
    # might see a mine-sized piece; the snakes grow along it past mine size.
    rng = np.random.default_rng(5)
    mean = np.ones((121, 121))
    mean[:, 30:34] = 4.0
    mean[:, 34:50] = 0.2
    img = rng.gamma(2.0, mean / 2.0)
    hm = np.zeros(img.shape, dtype=bool)
    sm = np.zeros(img.shape, dtype=bool)
    hm[55:65, 30:34] = True  # the MRF's mine-sized piece
    sm[55:65, 34:50] = True
    init = init_from_masks(hm, sm, gap_px=5)
    state, info = cooperating_snakes(img, init, gap_px=5)
    assert state.r1 - state.r0 > 60
    reason, sizes = judge(state, info, img, GEOM, limits=SizeLimits())
    assert reason is not None
    assert "shadow snake grew to" in reason
    assert "along" in sizes["reasons"]
    assert sizes["along_m"] > 6.0
    assert sizes["highlight_along_m"] > 6.0


def test_mask_contour_is_closed_and_on_the_boundary():
    mask = np.zeros((20, 30), dtype=bool)
    mask[5:12, 8:20] = True
    c = mask_contour(mask)
    assert c.shape[1] == 2
    np.testing.assert_allclose(c[0], c[-1])
    # Every contour point is half a pixel from the mask's edge pixels.
    assert c[:, 0].min() == pytest.approx(4.5)
    assert c[:, 0].max() == pytest.approx(11.5)
    assert c[:, 1].min() == pytest.approx(7.5)
    assert c[:, 1].max() == pytest.approx(19.5)
    assert mask_contour(np.zeros((5, 5), dtype=bool)).shape == (0, 2)


def test_snake_state_masks_and_nan_pixels():
    img, _, sm = snippet_scene(7)
    img[:, 100:] = np.nan  # beyond max range
    labels = segment(img)
    init = init_from_masks(labels == 2, labels == 0, gap_px=5)
    state, info = cooperating_snakes(img, init, gap_px=5)
    _, s = state_masks(state, img.shape)
    assert iou(s, sm) > 0.85
    assert np.isfinite(info["energy"])


# ---------------------------------------------------------------- extract_view


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_extract_view_gives_a_clean_contact(seed):
    img, hm, sm = snippet_scene(seed)
    c = extract_view(img, GEOM)
    assert isinstance(c, Contact)
    assert c.false_alarm is None
    assert c.geometry == GEOM
    assert c.side == "starboard"
    assert c.snippet.shape == img.shape
    assert c.snippet.dtype == np.float32
    assert iou(c.shadow_mask, sm) > 0.88
    assert iou(c.highlight_mask, hm) > 0.6
    # Highlight centroid in the snippet frame: rows 33..47, cols 30..35.
    assert c.ping == pytest.approx(40.0, abs=1.5)
    assert c.ground_range_m == pytest.approx(GEOM.range0_m + 32.5 * PIX, abs=0.2)
    for contour, mask in (
        (c.shadow_contour, c.shadow_mask),
        (c.highlight_contour, c.highlight_mask),
    ):
        assert contour.shape[1] == 2
        np.testing.assert_allclose(contour[0], contour[-1])
        rr = np.rint(contour[:, 0]).astype(int).clip(0, mask.shape[0] - 1)
        assert rr.min() >= np.flatnonzero(mask.any(axis=1))[0] - 1
    assert c.info["extract"]["sizes"]["shadow_length_m"] == pytest.approx(3.0, abs=0.4)
    assert [p["stage"] for p in c.provenance] == ["extract_view"]
    assert c.provenance[0]["version"]


def test_extract_view_seed_picks_the_nearer_object():
    rng = np.random.default_rng(8)
    img, _, _ = make_scene(rng, shape=(160, 121), objects=((20, 30), (110, 40)))
    top = extract_view(img, GEOM, seed_rc=(25, 32))
    bottom = extract_view(img, GEOM, seed_rc=(118, 42))
    assert top.ping == pytest.approx(27, abs=2)
    assert bottom.ping == pytest.approx(117, abs=2)


@pytest.mark.parametrize("kind", ["plain", "constant", "all_nan", "saturated"])
def test_extract_view_without_object_is_flagged(kind):
    rng = np.random.default_rng(9)
    img = {
        "plain": rng.gamma(1.0, 1.0, (81, 121)),
        "constant": np.full((81, 121), 1.0),
        "all_nan": np.full((81, 121), np.nan),
        "saturated": np.minimum(rng.gamma(1.0, 1.0, (81, 121)) * 10.0, 2.0),
    }[kind]
    c = extract_view(img, GEOM)
    assert c.false_alarm is not None
    if c.false_alarm == "no highlight-shadow pair found":
        assert not c.highlight_mask.any()
        assert not c.shadow_mask.any()
        assert c.shadow_contour.shape == (0, 2)


def test_extract_view_flags_a_shadow_too_long_for_a_mine():
    # 12 px = 1.2 m highlight, 8 m shadow at 23 m range from 10 m altitude: a 1.5 m object
    # casts at most 4 m (+1 m margin).
    img, _, _ = make_scene(
        np.random.default_rng(10), shape=(81, 160), objects=((33, 30),), size_px=(15, 6, 80)
    )
    c = extract_view(img, GEOM)
    assert c.false_alarm is not None
    assert "in range" in c.false_alarm or "too large" in c.false_alarm


def test_extract_view_rejects_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        extract_view(np.ones((3, 4, 5)), GEOM)
    with pytest.raises(ValueError, match="unknown snake parameter"):
        extract_view(np.ones((30, 40)), GEOM, snake_params={"smoothness": 1.0})


# ---------------------------------------------------------------- extract over a leg

OBJECTS = ((100, 150), (500, 400), (800, 250))


@pytest.fixture(scope="module")
def leg_contacts():
    rng = np.random.default_rng(20)
    port, hm, sm = make_scene(rng, shape=(1000, 700), objects=OBJECTS)
    stbd, _, _ = make_scene(rng, shape=(1000, 700), objects=())
    leg = make_gr_leg(np.stack([port, stbd]), leg_id="L7")
    return leg, find_contacts(leg), hm, sm


def test_find_contacts_on_a_leg(leg_contacts):
    leg, contacts, _, sm = leg_contacts
    assert [c.contact_id for c in contacts] == ["L7-p0000", "L7-p0001", "L7-p0002"]
    assert all(c.false_alarm is None for c in contacts)
    port = leg["intensity"].sel(side="port").values
    for c, (r, col) in zip(contacts, OBJECTS, strict=True):
        assert c.leg_id == "L7"
        assert c.side == "port"
        assert abs(c.ping - (r + 7)) * PIX < 0.3
        assert c.ground_range_m == pytest.approx(PIX / 2 + (col + 2.5) * PIX, abs=0.3)
        # Fixed snippet: 8 m x 12 m at 0.1 m.
        assert c.snippet.shape == (81, 121)
        c0 = round((c.geometry.range0_m - PIX / 2) / PIX)
        np.testing.assert_array_equal(c.snippet, port[c.row0 : c.row0 + 81, c0 : c0 + 121])
        assert c.geometry.altitude_m == 10.0
        assert c.geometry.heading_deg == 90.0
        assert c.geometry.pixel_along_m == PIX
        assert np.isnan(c.lat) and np.isnan(c.lon)
        true_s = sm[c.row0 : c.row0 + 81, c0 : c0 + 121]
        assert iou(c.shadow_mask, true_s) > 0.85
        assert [p["stage"] for p in c.provenance] == ["detect", "extract"]


def test_extract_pads_snippets_at_the_leg_edge():
    rng = np.random.default_rng(21)
    port, _, _ = make_scene(rng, shape=(300, 400), objects=((2, 10),))
    leg = make_gr_leg(np.stack([port, port]))
    # the window's geometry at nadir, not the near-nadir exclusion (tests/mlo/test_coverage.py)
    contacts = find_contacts(leg, detect_params={"use_coverage": False})
    assert len(contacts) == 2
    c = contacts[0]
    # Along track the window runs past the leg's first ping (NaN rows); in range it
    # stops at nadir (column 0 of the side image), so range0_m is that column's.
    assert c.row0 < 0
    assert c.geometry.range0_m == pytest.approx(PIX / 2)
    n_rows_out = -c.row0
    assert c.snippet.shape[0] == 81
    assert c.snippet.shape[1] < 121
    assert np.all(np.isnan(c.snippet[:n_rows_out]))
    assert np.all(np.isfinite(c.snippet[n_rows_out:]))
    np.testing.assert_array_equal(
        c.snippet[n_rows_out:], port[: 81 - n_rows_out, : c.snippet.shape[1]]
    )
    # 1.3 m from nadir, a 1.5 m object casts no 3 m shadow from 10 m up: flagged.
    assert "in range" in c.false_alarm


def test_extract_keeps_oversize_objects_flagged():
    rng = np.random.default_rng(22)
    mean = np.ones((600, 500))
    mean[100:200, 150:170] = 8.0  # a 10 m wreck
    mean[100:200, 170:260] = 0.05
    mean[400:415, 300:306] = 6.0  # and a mine
    mean[400:415, 306:336] = 0.1
    img = rng.gamma(1.0, mean).astype(np.float32)
    leg = make_gr_leg(np.stack([img, img]))
    contacts = find_contacts(leg)
    wrecks = [c for c in contacts if c.false_alarm and c.false_alarm.startswith("too large")]
    mines = [c for c in contacts if c.false_alarm is None]
    assert len(mines) == 2  # one per side
    assert all(abs(c.ping - 407) < 3 for c in mines)
    assert {c.side for c in wrecks} == {"port", "starboard"}
    for c in wrecks:
        assert 100 <= c.ping <= 200
        assert c.snippet.shape[0] >= 100  # the window holds all of it


def test_extract_edge_cases_give_no_contacts():
    for img in (np.ones((200, 300)), np.zeros((200, 300)), np.full((200, 300), np.nan)):
        leg = make_gr_leg(np.stack([img, img]))
        assert find_contacts(leg) == []


def test_extract_uses_detections_limits(leg_contacts):
    leg = leg_contacts[0]
    det = detect(leg, limits=SizeLimits(max_along_m=1.0))
    contacts = extract(leg, det)
    assert len(contacts) == 3
    assert all(c.false_alarm for c in contacts)


# ---------------------------------------------------------------- real data


@pytest.mark.realdata
def test_sdvd_highlight_iou(sdvd_dir):
    from scipy import ndimage
    from skimage import io

    scores = []
    for path in sorted((sdvd_dir / "images").glob("*.png")):
        img = io.imread(path).astype(np.float32)
        img = img[..., 0] if img.ndim == 3 else img
        mask = io.imread(sdvd_dir / "masks" / path.name)
        mask = (mask[..., 0] if mask.ndim == 3 else mask) > 127
        labels = segment(img + 1.0, background_block=64)
        comps, _ = ndimage.label(labels == 2, structure=np.ones((3, 3)))
        at_target = np.isin(comps, np.unique(comps[mask & (comps > 0)])) & (comps > 0)
        scores.append(iou(at_target, mask))
    assert len(scores) == 46
    # The MRF's highlight at the hand-marked target (benchmarks/detect.py prints more).
    assert np.median(scores) > 0.3


# ---------------------------------------------------------------- mlo detect


def test_detect_command_outputs(leg_contacts, tmp_path):
    from pipeline.commands.detect import contacts_figure, contacts_table

    leg, contacts, _, _ = leg_contacts
    table = contacts_table(contacts)
    assert list(table["contact_id"]) == [c.contact_id for c in contacts]
    assert (table["false_alarm"] == "").all()
    assert table["shadow_length_m"].between(2.5, 3.5).all()
    fig = contacts_figure(leg, contacts, title="L7")
    fig.savefig(tmp_path / "c.png", format="png", dpi=40)
    assert (tmp_path / "c.png").stat().st_size > 1000


@pytest.mark.realdata
def test_detect_command_on_scotsman(scotsman_xtf, tmp_path):
    import argparse
    import json

    import pandas as pd

    from pipeline.commands import detect as cmd

    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    args = parser.parse_args([str(scotsman_xtf), "--out", str(tmp_path / "out"), "--dpi", "40"])
    with pytest.warns(UserWarning):
        assert cmd.run(args) == 0
    out = tmp_path / "out"
    table = pd.read_csv(out / "contacts.csv", keep_default_na=False)
    # The wreck: the OpenSidescan pick is starboard, ping 281 of the file (280 once ping 0,
    # which has no navigation, is dropped); it is found and flagged as too large.
    wreck = table[
        (table["side"] == "starboard")
        & table["false_alarm"].str.startswith("too large for a mine")
        & ((table["ping"] - 280).abs() < 60)
    ]
    assert len(wreck) >= 1
    # The small objects on port give contacts of small size, away from nadir; every
    # unflagged port contact is mine-sized (the MRF's thin pass adds a 3.8 m along-track
    # line echo at ping 445, as long as a 3 m cylinder seen broadside).
    port = table[(table["side"] == "port") & (table["false_alarm"] == "")]
    assert (port["along_m"] < 2.0).sum() >= 2
    assert (port["along_m"] <= 4.0).all()
    assert (port["ground_range_m"] > 5.0).all()
    assert (
        table["false_alarm"].str.startswith("too large for a mine") & (table["side"] == "starboard")
    ).any()
    assert ((table["false_alarm"] == "") & (table["side"] == "port")).sum() >= 2
    arrays = np.load(out / "contacts.npz")
    first = table["contact_id"][0]
    assert arrays[f"{first}__snippet"].ndim == 2
    assert arrays[f"{first}__shadow_contour"].shape[1] == 2
    summary = json.loads((out / "detect.json").read_text())
    assert summary["stats"]["tiles"] >= 2
    assert summary["software"].startswith("mlo ")
    assert (out / "contacts.png").stat().st_size > 10_000


def test_shadow_pressure_grows_the_shadow_into_its_soft_edge():
    rng = np.random.default_rng(40)
    mean = np.ones((81, 121))
    mean[33:48, 30:36] = 6.0
    mean[33:48, 36:60] = 0.15
    mean[33:48, 60:70] = 0.55  # penumbra: a partly filled far end
    img = rng.gamma(4.0, mean / 4.0)
    labels = segment(img)
    init = init_from_masks(labels == 2, labels == 0, gap_px=5)
    plain, _ = cooperating_snakes(img, init, gap_px=5)
    pushed, _ = cooperating_snakes(img, init, gap_px=5, shadow_pressure=0.3)
    n_plain = state_masks(plain, img.shape)[1].sum()
    n_pushed = state_masks(pushed, img.shape)[1].sum()
    assert n_pushed > n_plain
    assert n_pushed <= 15 * 40  # it does not leak past the penumbra into the seabed


def _rich_mine_views(seeds, seabeds=("flat", "ripples", "rocky"), max_range_m=45.0):
    """Extracted rich-renderer mine views: (view, contact) per seed, seabed and class."""
    from mlo.sim import simulate_view
    from mlo.sim.scene import random_object

    for seed in seeds:
        rng = np.random.default_rng(seed)
        for seabed in seabeds:
            for cls in ("cylinder", "sphere", "cone"):
                view = simulate_view(
                    random_object(cls, "mine", rng),
                    altitude_m=float(rng.uniform(6.0, 12.0)),
                    ground_range_m=float(rng.uniform(10.0, max_range_m)),
                    aspect_deg=float(rng.uniform(0.0, 180.0)),
                    seabed=seabed,
                    pixel_m=0.1,
                    rng=rng,
                )
                yield (
                    view,
                    extract_view(
                        view.snippet, view.geometry, seed_rc=tuple(view.object["center_rc"])
                    ),
                )


def test_extract_view_shadow_iou_against_the_rich_renderer():
    # Truth from the simulator's own occlusion (not the snakes' model); views of seeds
    # 7000-7001, used neither to tune the snakes nor by the benchmark.
    scores = [
        iou(c.shadow_mask, view.true_shadow_mask) for view, c in _rich_mine_views((7000, 7001))
    ]
    assert np.median(scores) > 0.7


def test_object_column_is_the_highlight_shadow_boundary():
    hm = np.zeros((8, 40), dtype=bool)
    sm = np.zeros_like(hm)
    hm[2:6, 10:15] = True  # last highlight column 14
    sm[2:7, 16:31] = True  # first shadow column 16
    assert object_column(hm, sm) == pytest.approx(15.0)
    hm[5, 10:19] = True  # one row's highlight runs on: its boundary moves, not the median
    assert object_column(hm, sm) == pytest.approx(15.0)
    assert np.isnan(object_column(hm, np.zeros_like(sm)))
    before = np.zeros_like(sm)
    before[2:6, 0:8] = True  # dark pixels only nearer the sonar: no boundary
    assert np.isnan(object_column(hm, before))


def test_contact_position_is_nearer_the_object_than_the_highlight():
    # Rich-renderer views (their occlusion and layover, not the classifier's model) of
    # seeds 7100-7101: the highlight-shadow boundary is the object's range to a few
    # tenths of a metre; the highlight centroid is biased towards the sonar.
    err_pos, err_cen = [], []
    for view, c in _rich_mine_views((7100, 7101)):
        truth = float(view.object["ground_range_m"])
        err_pos.append(c.position_ground_range_m - truth)
        err_cen.append(c.ground_range_m - truth)
    assert np.isfinite(err_pos).all()
    assert np.median(np.abs(err_pos)) < 0.25
    assert np.median(np.abs(err_pos)) < np.median(np.abs(err_cen))
    assert abs(np.median(err_pos)) < abs(np.median(err_cen))


# ---------------------------------------------------------------- nadir, evidence test


@pytest.mark.parametrize("seed", [30, 31, 32])
def test_snippets_never_cross_nadir(seed):
    # Objects 0.3-2 m from nadir: the 3 m window before the highlight would reach past
    # column 0; it stops there, so range0_m is never negative and column 0 is nadir's.
    rng = np.random.default_rng(seed)
    cols = tuple(int(c) for c in rng.integers(3, 20, size=3))
    port, _, _ = make_scene(
        rng, shape=(400, 300), objects=tuple(zip((50, 180, 310), cols, strict=True))
    )
    leg = make_gr_leg(np.stack([port, port[::-1]]))
    # the window's geometry at nadir, not the near-nadir exclusion (tests/mlo/test_coverage.py)
    contacts = find_contacts(leg, detect_params={"use_coverage": False})
    assert len(contacts) >= 4
    for c in contacts:
        assert c.geometry.range0_m >= 0.0
        c0 = round((c.geometry.range0_m - PIX / 2) / PIX)
        img = leg["intensity"].sel(side=c.side).values
        rows = slice(max(c.row0, 0), c.row0 + c.snippet.shape[0])
        np.testing.assert_array_equal(
            c.snippet[rows.start - c.row0 :], img[rows, c0 : c0 + c.snippet.shape[1]]
        )


def test_mine_log_lr_known_answers():
    sizes = {"a": np.e, "b": 0.0, "c": float("nan")}
    assert mine_log_lr(sizes, weights={"a": 2.0}, offset=1.0) == pytest.approx(3.0)
    # A zero feature (an all-zero shadow) is floored at 1e-3 before its log.
    assert mine_log_lr(sizes, weights={"b": -1.0}, offset=0.0) == pytest.approx(np.log(1e3))
    assert np.isnan(mine_log_lr(sizes, weights={"a": 1.0, "c": 1.0}, offset=0.0))
    with pytest.raises(ValueError, match="unknown evidence feature"):
        SnakeParams(evidence_weights={"colour": 1.0})
    with pytest.raises(ValueError, match="unknown snake parameter"):
        SnakeParams(max_shadow_ratio=0.5)


def test_local_statistics_use_the_ring_not_the_snippet():
    # A contact on a dark patch next to a bright one: against the ring (the dark patch
    # it lies on) its highlight is 4 x; the snippet's mean would say ~2 x.
    rng = np.random.default_rng(33)
    mean = np.ones((81, 121))
    mean[:, 60:] = 3.0
    mean[35:45, 20:24] = 4.0
    mean[35:45, 24:34] = 0.1
    img = rng.gamma(16.0, mean / 16.0)
    hm = np.zeros(img.shape, dtype=bool)
    sm = np.zeros(img.shape, dtype=bool)
    hm[35:45, 20:24] = True
    sm[35:45, 24:34] = True
    st = local_statistics(img, hm, sm, GEOM, ring_m=1.0)
    assert st["ring_mean"] == pytest.approx(1.0, rel=0.05)
    assert st["highlight_ratio_ring"] == pytest.approx(4.0, rel=0.1)
    assert st["shadow_ratio_ring"] == pytest.approx(0.1, rel=0.2)
    assert st["ring_shape"] == pytest.approx(16.0, rel=0.25)
    empty = local_statistics(img, np.zeros_like(hm), np.zeros_like(sm), GEOM)
    assert np.isnan(empty["ring_mean"]) and empty["ring_px"] == 0.0


def test_shadow_height_inverts_the_line_of_sight():
    # A shadow of L = h R / (A - h) behind an object of height h at range R (flat seabed).
    a, h, r_near = 10.0, 0.8, 20.0
    length = h * r_near / (a - h)
    geom = ContactGeometry(
        altitude_m=a,
        range0_m=r_near,
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        heading_deg=0.0,
        side="port",
    )
    n = round(length / PIX)
    z = np.zeros(50, dtype=np.int64)
    state = SnakeState(10, 20, z, z, z.copy(), z + n)
    out = shadow_height(state, geom)
    assert out["shadow_height_m"] == pytest.approx(h, rel=0.05)


def test_mines_on_a_rocky_seabed_are_kept():
    # Mine views on the rock-textured seabed of the rich renderer (rng seeds 7100-7105,
    # used neither in the calibration nor by the benchmark). The evidence test against
    # the seabed ring, with highlight-supported snakes, keeps 16 of these 18 (the former
    # separate contrast rules on the snippet's seabed, 13).
    kept = []
    for _, c in _rich_mine_views(range(7100, 7106), seabeds=("rocky",), max_range_m=40.0):
        kept.append(c.false_alarm is None)
        if c.false_alarm is None:
            assert c.info["extract"]["sizes"]["log_lr"] >= SnakeParams.DEFAULTS["min_log_lr"]
    assert sum(kept) >= 15


def test_highlight_support_stops_the_shadow_running_on_along_track():
    # A 1.5 m mine (highlight + shadow) whose shadow joins a dark trough 6 m along
    # track with no highlight in front of it (a rock's shadow): with highlight support
    # the shared rows stay those of the highlight; without, they run on along the trough.
    rng = np.random.default_rng(41)
    mean = np.ones((121, 121))
    mean[53:68, 30:36] = 6.0
    mean[53:68, 36:60] = 0.1
    mean[30:91, 38:60] = 0.1
    img = rng.gamma(4.0, mean / 4.0)
    hm = np.zeros(img.shape, dtype=bool)
    sm = np.zeros(img.shape, dtype=bool)
    hm[55:66, 30:36] = True
    sm[55:66, 36:60] = True
    init = init_from_masks(hm, sm, gap_px=5)
    free, _ = cooperating_snakes(img, init, gap_px=5, shadow_pressure=0.1)
    held, _ = cooperating_snakes(img, init, gap_px=5, shadow_pressure=0.1, highlight_support=True)
    assert free.r1 - free.r0 > 50
    # 15 highlight rows; a growth step of up to 5 rows is judged as a whole, so up to 3
    # rows past each end of the highlight can join with 2 that hold it.
    assert 15 <= held.r1 - held.r0 <= 21
    assert held.r0 >= 50 and held.r1 <= 71


def _offset_shadow_snippet(seed: int, shadow_rows: tuple[int, int]) -> np.ndarray:
    # A 15-row highlight (rows 33-47) with a shadow behind it on its own rows.
    rng = np.random.default_rng(seed)
    mean = np.ones((81, 121))
    mean[33:48, 30:36] = 6.0
    mean[shadow_rows[0] : shadow_rows[1], 36:60] = 0.1
    return rng.gamma(4.0, mean / 4.0).astype(np.float32)


def _rows(mask: np.ndarray) -> tuple[int, int]:
    r = np.flatnonzero(mask.any(axis=1))
    return int(r[0]), int(r[-1]) + 1


@pytest.mark.parametrize("seed", range(6))
def test_shape_shadow_rows_follow_a_shadow_shorter_than_its_highlight(seed):
    # The shadow (rows 36-44) is shorter along track than the highlight (33-47): the
    # reported shadow's rows are its own, the decision is that of shared rows.
    img = _offset_shadow_snippet(seed, (36, 45))
    own = extract_view(img, GEOM, seed_rc=(40, 33))
    shared = extract_view(img, GEOM, seed_rc=(40, 33), snake_params={"shadow_own_rows": False})
    r0, r1 = _rows(own.shadow_mask)
    assert abs(r0 - 36) <= 1 and abs(r1 - 45) <= 1
    assert own.false_alarm is None and shared.false_alarm is None
    assert own.info["extract"]["sizes"] == shared.info["extract"]["sizes"]
    assert np.array_equal(own.highlight_mask, shared.highlight_mask)


@pytest.mark.parametrize("seed", range(4))
def test_shape_shadow_rows_follow_a_longer_shadow_within_the_cap(seed):
    # The shadow (rows 30-50) runs 3 rows past each end of the highlight (33-47). With a
    # wide beam (10 degrees: 0.4 m of smearing over the 2.4 m from the highlight's near
    # edge to the shadow's far end) the cap lets the shadow's rows follow it; with the
    # default 0.8 degrees they stay within the decided (highlight's) extent.
    img = _offset_shadow_snippet(seed, (30, 51))
    wide = extract_view(img, GEOM, seed_rc=(40, 33), snake_params={"beamwidth_deg": 10.0})
    r0, r1 = _rows(wide.shadow_mask)
    assert abs(r0 - 30) <= 1 and abs(r1 - 51) <= 1
    narrow = extract_view(img, GEOM, seed_rc=(40, 33))
    h0, h1 = _rows(narrow.highlight_mask)
    r0, r1 = _rows(narrow.shadow_mask)
    assert r1 - r0 <= max(h1 - h0, 17) + 1

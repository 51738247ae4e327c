"""Shadow-first candidates, shadow evidence without an echo, and the test before the snakes.

A mine's echo can be lost (a glass-fibre casing, far range, burial) while its shadow
stays: such a shadow is a candidate of its own (:func:`mlo.detect.find_pairs`, kind
``"shadow_only"``), the snakes outline it with a highlight that may end empty, and the
evidence test (:func:`mlo.extract.mine_log_lr`) can pass it on its shadow alone. Before
the snakes, :func:`mlo.extract.extract` skips (and flags, and counts) candidates whose
evidence on the MRF masks is far below the threshold.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mlo.contact import ContactGeometry
from mlo.detect import BACKGROUND, HIGHLIGHT, SHADOW, SizeLimits, find_pairs
from mlo.extract import SnakeParams, extract, extract_view, find_contacts, mine_log_lr
from mlo.extract.contacts import (
    PRE_SNAKE_MARGIN,
    PRE_SNAKE_REASON,
    SKIPPED_BEFORE_SNAKES,
    validate_pre_snake_margin,
)
from tests.mlo.test_detect import PIX, iou, make_scene

GEOM = ContactGeometry(
    altitude_m=10.0,
    range0_m=20.0,
    pixel_along_m=PIX,
    pixel_across_m=PIX,
    heading_deg=45.0,
    side="starboard",
)


def _pairs(labels: np.ndarray, **kw):
    n_rows, n_cols = labels.shape
    return find_pairs(
        labels,
        side="port",
        pixel_along_m=PIX,
        pixel_across_m=PIX,
        ground_range_m=20.0 + PIX * np.arange(n_cols),
        altitude_m=np.full(n_rows, 10.0),
        **kw,
    )


# ---------------------------------------------------------------- candidates


def test_a_mine_sized_shadow_without_highlight_is_a_candidate():
    labels = np.full((200, 300), BACKGROUND, dtype=np.uint8)
    # 1.5 m along track, 2.0 m long, starting at 20 + 10 = 30 m from 10 m altitude:
    # cast by an object 10 * 2 / 32 = 0.63 m tall.
    labels[50:65, 100:120] = SHADOW
    (cand,) = _pairs(labels)
    assert cand.kind == "shadow_only"
    assert cand.flag is None
    assert cand.bbox == (50, 65, 90, 120)
    assert cand.sizes["shadow_along_m"] == pytest.approx(1.5)
    assert cand.sizes["shadow_length_m"] == pytest.approx(2.0)
    assert cand.sizes["shadow_area_m2"] == pytest.approx(3.0)
    assert cand.sizes["highlight_area_m2"] == 0.0
    assert cand.sizes["shadow_height_m"] == pytest.approx(10 * 2.0 / 32.0)
    # Its highlight is the gap_m (1 m) of seabed just before the shadow, on its rows.
    hm = np.zeros(labels.shape, dtype=bool)
    hm[50:65, 90:100] = True
    r0, r1, c0, c1 = cand.bbox
    assert np.array_equal(cand.highlight_mask, hm[r0:r1, c0:c1])
    assert np.array_equal(cand.shadow_mask, labels[r0:r1, c0:c1] == SHADOW)
    assert cand.centroid_rc == pytest.approx((57.0, 94.5))


def test_shadow_only_candidates_are_mine_sized_and_not_another_candidates_shadow():
    labels = np.full((300, 400), BACKGROUND, dtype=np.uint8)
    labels[20:35, 100:120] = SHADOW  # mine-sized: a candidate
    labels[80:82, 100:103] = SHADOW  # a speck (0.06 m2)
    labels[120:135, 100:190] = SHADOW  # 9 m long: a 1.5 m object casts at most 2.6 + 1 m
    labels[160:230, 100:120] = SHADOW  # 7 m along track
    labels[250:265, 100:101] = SHADOW  # 0.1 m long: an object under min_height_m
    labels[270:285, 94:100] = HIGHLIGHT  # a pair: its shadow is the pair's
    labels[270:285, 100:120] = SHADOW
    cands = _pairs(labels)
    assert [(c.kind, c.bbox[0]) for c in cands] == [("shadow_only", 20), ("pair", 270)]
    # Too large a shadow without an echo is no candidate at all (not a flagged one).
    assert all(c.flag is None for c in cands)
    # The limits decide: without the area floor and height floor the speck and the
    # thin one come back; a shadow that starts at the image's first column (no seabed
    # before it) never does.
    loose = SizeLimits(min_shadow_area_m2=0.0, min_height_m=0.0, min_shadow_length_m=0.0)
    assert sorted(c.bbox[0] for c in _pairs(labels, limits=loose)) == [20, 80, 250, 270]
    edge = np.full((100, 100), BACKGROUND, dtype=np.uint8)
    edge[40:55, 0:20] = SHADOW
    assert _pairs(edge) == []


def test_candidate_kind_is_validated():
    (cand,) = _pairs(np.pad(np.full((15, 20), SHADOW, dtype=np.uint8), 50, constant_values=1))
    with pytest.raises(ValueError, match="pair"):
        dataclasses.replace(cand, kind="echo")


# ---------------------------------------------------------------- evidence


def test_an_echo_strengthens_the_evidence_and_its_absence_does_not_erase_it():
    p = SnakeParams.DEFAULTS
    kw = {
        "weights": p["evidence_weights"],
        "offset": p["evidence_offset"],
        "shadow_weights": p["shadow_evidence_weights"],
        "shadow_offset": p["shadow_evidence_offset"],
    }
    shadow = {
        "shadow_ratio_ring": 0.2,
        "ring_shape": 8.0,
        "shadow_length_m": 2.0,
        "along_m": 1.5,
        "shadow_height_m": 0.6,
        "highlight_area_m2": 0.3,
    }
    none = mine_log_lr({**shadow, "highlight_ratio_ring": float("nan")}, **kw)
    dim = mine_log_lr({**shadow, "highlight_ratio_ring": 0.5}, **kw)
    bright = mine_log_lr({**shadow, "highlight_ratio_ring": 5.0}, **kw)
    # A highlight darker than the seabed counts as none; a bright one only adds.
    assert none == pytest.approx(dim)
    assert bright > none
    # A clear mine-sized shadow passes on its own; a faint one does not.
    assert none >= p["min_log_lr"]
    faint = mine_log_lr({**shadow, "highlight_ratio_ring": 1.0, "shadow_ratio_ring": 0.8}, **kw)
    assert faint < p["min_log_lr"]
    # Without the shadow model the echo model alone decides (the former behaviour).
    echo_only = mine_log_lr(
        {**shadow, "highlight_ratio_ring": 5.0}, weights=kw["weights"], offset=kw["offset"]
    )
    assert bright == pytest.approx(max(echo_only, bright))
    with pytest.raises(ValueError, match="shadow_evidence_weights"):
        SnakeParams(shadow_evidence_weights={"highlight_ratio_ring": 1.0})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_extract_view_finds_a_clear_shadow_without_highlight(seed):
    # No echo at all (the highlight rectangle has the seabed's mean), a dark shadow.
    img, _, sm = make_scene(
        np.random.default_rng(seed), shape=(81, 121), objects=((33, 30),), highlight=1.0
    )
    c = extract_view(img, GEOM)
    assert c.info["detect"]["kind"] == "shadow_only"
    assert c.false_alarm is None, c.false_alarm
    assert iou(c.shadow_mask, sm) > 0.8
    sizes = c.info["extract"]["sizes"]
    assert sizes["log_lr"] == pytest.approx(sizes["log_lr_shadow"])
    # The highlight snake found no echo: empty or a thin sliver of seabed.
    assert c.highlight_mask.sum() < 0.5 * sm.sum()
    # Positioned at the shadow's near edge (the object's far side), column 36.
    assert c.object_ground_range_m == pytest.approx(GEOM.range0_m + 35.5 * PIX, abs=0.25)


# ---------------------------------------------------------------- a faint-echo mine


@pytest.fixture
def faint_material(monkeypatch):
    """A casing of a glass-fibre-like echo: Lambert and specular far under metal's.

    Lambert's law is ``lambert cos(i)^2``: a face seen at normal incidence returns
    1 / cos(75 deg)^2 = 15 times the seabed's per unit area at 15 degrees grazing,
    so a casing 5-10 times less reflective than metal (0.03) still stands out 2-5
    times over sand in this renderer; 0.0005 (60 times less, and a specular lobe 600
    times weaker) leaves an echo at the seabed's level.
    """
    import mlo.sim.scene as scene
    from mlo.sim.solids import Material

    monkeypatch.setitem(
        scene.MATERIALS,
        "faint_test_casing",
        Material(lambert=0.0005, specular=0.001, specular_width_deg=5.0),
    )
    return "faint_test_casing"


def test_a_mine_with_a_faint_echo_is_found(faint_material):
    from mlo.sim import simulate_view

    obj = {
        "class": "cylinder",
        "subtype": "mine",
        "params": {"radius_m": 0.3, "length_m": 2.0, "burial_m": 0.0, "material": faint_material},
    }
    # The former chain: pairs and highlights only, the echo model alone.
    former = {
        "limits": SizeLimits(min_shadow_area_m2=50.0),
        "snake_params": {"shadow_evidence_weights": {}},
    }
    found, found_former = 0, 0
    for seed in range(6):
        view = simulate_view(
            obj,
            altitude_m=8.0,
            ground_range_m=25.0 + 4.0 * seed,
            aspect_deg=float(37 * seed % 90),
            seabed="sand",
            pixel_m=0.1,
            rng=np.random.default_rng(700 + seed),
        )
        r, col = view.object["center_rc"]
        for kw in ({}, former):
            c = extract_view(view.snippet, view.geometry, seed_rc=(r, col), **kw)
            dist = math.hypot(
                (c.ping - r) * 0.1, c.position_ground_range_m - view.geometry.range0_m - col * 0.1
            )
            hit = c.false_alarm is None and dist < 2.0
            if kw:
                found_former += hit
            else:
                found += hit
    assert found >= 5
    assert found >= found_former + 2


# ---------------------------------------------------------------- before the snakes


def test_pre_snake_margin_is_validated():
    validate_pre_snake_margin(0.0)
    validate_pre_snake_margin(math.inf)
    for bad in (-1.0, float("nan"), "8", True):
        with pytest.raises(ValueError, match="pre_snake_margin"):
            validate_pre_snake_margin(bad)


def _survey_leg(seed: int, seabed: str = "ripples", line_length_m: float = 40.0):
    from mlo.io import open_leg
    from mlo.preprocess import preprocess
    from mlo.sim.scene import seabed_preset
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = survey_spec(seed=seed, legs=1, objects=6)
    spec = dataclasses.replace(
        spec,
        seabed=seabed_preset(seabed, spec.seabed.extent_m),
        line_length_m=line_length_m,
        object_area_m=(45.0, line_length_m / 2 - 8.0),
    )
    with tempfile.TemporaryDirectory() as tmp:
        survey = simulate_survey(spec, Path(tmp))
        gr = preprocess(open_leg(survey.paths[0])).load()
    return gr, survey.truth


def _found(contacts, truth: dict, gr) -> set[int]:
    """Indices of the truth objects with an unflagged contact within 2 m of a view."""
    pa = float(gr.attrs["pixel_along_m"])
    out = set()
    for k, o in enumerate(truth["objects"]):
        for v in o["views"]:
            if o["class"] == "clutter" or v["leg_id"] != gr.attrs["leg_id"]:
                continue
            for c in contacts:
                d = math.hypot(
                    (c.ping - v["ping"]) * pa, c.position_ground_range_m - v["ground_range_m"]
                )
                if c.false_alarm is None and c.side == v["side"] and d <= 2.0:
                    out.add(k)
    return out


def test_the_test_before_the_snakes_counts_what_it_skips_and_keeps_the_mines():
    n_skipped = 0
    # Rippled legs (mines, few candidates) and a short rocky one (many candidates).
    for seed, seabed, length in ((3, "ripples", 40.0), (4, "ripples", 40.0), (5, "rocky", 20.0)):
        gr, truth = _survey_leg(seed, seabed, length)
        contacts, det = find_contacts(gr, return_detections=True)
        skipped = [c for c in contacts if (c.false_alarm or "").startswith(PRE_SNAKE_REASON)]
        assert det.stats["skipped"] == {SKIPPED_BEFORE_SNAKES: len(skipped)}
        for c in skipped:
            sizes = c.info["extract"]["sizes"]
            assert sizes["log_lr"] < SnakeParams.DEFAULTS["min_log_lr"] - PRE_SNAKE_MARGIN
            assert sizes["reasons"] == ["evidence"]  # in the leg's false-alarm population
            assert c.shadow_mask.any()  # the MRF masks are kept for the pictures
        n_skipped += len(skipped)
        # Every mine a contact finds with the snakes run on every candidate is still
        # found with the test (both without the leg's false-alarm control).
        tested = extract(gr, det)
        full = extract(gr, det, pre_snake_margin=math.inf)
        assert len(full) == len(tested) == len(contacts)
        assert sum(c.info["extract"]["sizes"].get("skipped_snakes", 0) for c in tested) == len(
            skipped
        )
        assert _found(full, truth, gr) <= _found(tested, truth, gr)
    assert n_skipped > 0

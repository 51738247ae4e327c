"""simulate_view: one object through the rich model, in the snippet frame."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.contact import ContactGeometry
from mlo.sim import simulate_view
from mlo.sim.scene import random_object

CYL = {
    "class": "cylinder",
    "subtype": "mine",
    "params": {"radius_m": 0.3, "length_m": 2.0, "burial_m": 0.0},
}


@pytest.mark.parametrize("side", ["port", "starboard"])
def test_view_frame_and_masks(side):
    v = simulate_view(
        CYL,
        altitude_m=8.0,
        ground_range_m=20.0,
        aspect_deg=0.0,
        seabed="sand",
        pixel_m=0.1,
        rng=np.random.default_rng(1),
        side=side,
    )
    assert isinstance(v.geometry, ContactGeometry)
    assert v.geometry.side == side
    assert v.snippet.dtype == np.float32
    assert v.snippet.shape == v.true_shadow_mask.shape == v.true_highlight_mask.shape
    assert np.all(np.isfinite(v.snippet))
    bg = ~(v.true_shadow_mask | v.true_highlight_mask)
    assert v.snippet[bg].mean() == pytest.approx(1.0, abs=0.02)
    # highlight nearer than shadow, both on the object's rows
    rows_h, cols_h = np.nonzero(v.true_highlight_mask)
    rows_s, cols_s = np.nonzero(v.true_shadow_mask)
    assert cols_h.mean() < cols_s.mean()
    r0 = v.object["center_rc"][0]
    assert abs(rows_s.mean() - r0) < 3 and abs(rows_h.mean() - r0) < 3
    # shadow is dark and highlight bright in the image itself
    assert v.snippet[v.true_shadow_mask].mean() < 0.4
    assert v.snippet[v.true_highlight_mask].mean() > 2.0
    # a 2 m cylinder along track: shadow and highlight ~2 m long (20 rows)
    assert 14 <= np.ptp(rows_s) + 1 <= 30


def test_view_deterministic():
    kw = dict(altitude_m=7.0, ground_range_m=30.0, aspect_deg=45.0, seabed="ripples", pixel_m=0.1)
    a = simulate_view(CYL, rng=np.random.default_rng(5), **kw)
    b = simulate_view(CYL, rng=np.random.default_rng(5), **kw)
    c = simulate_view(CYL, rng=np.random.default_rng(6), **kw)
    np.testing.assert_array_equal(a.snippet, b.snippet)
    assert not np.array_equal(a.snippet, c.snippet)
    # the object's own geometry does not depend on the speckle draw
    assert abs(int(a.true_shadow_mask.sum()) - int(c.true_shadow_mask.sum())) < 0.25 * int(
        a.true_shadow_mask.sum()
    )


@pytest.mark.parametrize("subtype", ["rock", "boulder", "box", "tyre", "pipe", "log"])
def test_view_every_clutter(subtype):
    obj = random_object("clutter", subtype, np.random.default_rng(2))
    v = simulate_view(
        obj,
        altitude_m=9.0,
        ground_range_m=25.0,
        aspect_deg=30.0,
        seabed="rocky" if subtype == "rock" else "mud",
        pixel_m=0.1,
        rng=np.random.default_rng(3),
    )
    assert v.true_highlight_mask.any()
    assert v.object["subtype"] == subtype


def test_view_bad_input():
    with pytest.raises(ValueError, match="valid"):
        simulate_view(
            CYL,
            altitude_m=8.0,
            ground_range_m=20.0,
            aspect_deg=0.0,
            seabed="lava",
            pixel_m=0.1,
            rng=np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="side"):
        simulate_view(
            CYL,
            altitude_m=8.0,
            ground_range_m=20.0,
            aspect_deg=0.0,
            pixel_m=0.1,
            rng=np.random.default_rng(0),
            side="up",
        )


H = 8.0
BOX = {
    "class": "clutter",
    "subtype": "box",
    "params": {
        "length_m": 1.5,
        "width_m": 0.8,
        "height_m": 0.6,
        "orientation_deg": 0.0,
        "burial_m": 0.0,
    },
}
CONE = {
    "class": "cone",
    "subtype": "mine",
    "params": {"radius_m": 0.6, "top_radius_m": 0.3, "height_m": 0.5, "burial_m": 0.0},
}


def _far_shadow_edge(v):
    row = round(v.object["center_rc"][0])
    cols = np.nonzero(v.true_shadow_mask[row])[0]
    assert cols.size, "no shadow on the object's centre row"
    return v.ground_range[cols.max()], v.ground_range[cols.min()]


@pytest.mark.parametrize("r", [10.0, 25.0, 45.0])
@pytest.mark.parametrize(("obj", "h", "half_top"), [(BOX, 0.6, 0.4), (CONE, 0.5, 0.3)])
def test_shadow_length_matches_geometry(r, obj, h, half_top):
    """Flat-topped objects: shadow from the far top edge is h*r/(H-h) within 2 pixels."""
    px = 0.1
    v = simulate_view(
        obj,
        altitude_m=H,
        ground_range_m=r,
        aspect_deg=0.0,
        seabed="flat",
        pixel_m=px,
        rng=np.random.default_rng(int(r)),
    )
    far, near = _far_shadow_edge(v)
    r_top = r + half_top  # ground range of the top's far edge (centre row)
    expected = h * r_top / (H - h)
    assert abs((far - r_top) - expected) <= 2 * px
    # the dark region in the image begins no later than the object's far side
    assert near <= r_top + px


@pytest.mark.parametrize("r", [12.0, 30.0, 45.0])
def test_sphere_shadow_ends_at_tangent_ray(r):
    """A sphere's shadow ends where the ray grazing its top meets the seabed (2 pixels)."""
    a, px = 0.5, 0.1
    sphere = {"class": "sphere", "subtype": "mine", "params": {"radius_m": a, "burial_m": 0.0}}
    v = simulate_view(
        sphere,
        altitude_m=H,
        ground_range_m=r,
        aspect_deg=0.0,
        seabed="flat",
        pixel_m=px,
        rng=np.random.default_rng(7),
    )
    far, _ = _far_shadow_edge(v)
    depression = np.arctan2(H - a, r) - np.arcsin(a / np.hypot(r, H - a))
    assert abs(far - H / np.tan(depression)) <= 2 * px


@pytest.mark.parametrize("side", ["port", "starboard"])
def test_view_aspect_turns_the_highlight(side):
    """A long cylinder along track (aspect 0) lies along rows, at aspect 90 along columns."""
    pipe = {
        "class": "clutter",
        "subtype": "pipe",
        "params": {"radius_m": 0.2, "length_m": 4.0, "burial_m": 0.0, "material": "metal"},
    }
    spans = {}
    for aspect in (0.0, 90.0):
        v = simulate_view(
            pipe,
            altitude_m=8.0,
            ground_range_m=20.0,
            aspect_deg=aspect,
            seabed="flat",
            pixel_m=0.1,
            rng=np.random.default_rng(0),
            side=side,
        )
        rows, cols = np.nonzero(v.true_shadow_mask | v.true_highlight_mask)
        spans[aspect] = (np.ptp(rows), np.ptp(cols))
    assert spans[0.0][0] > 30 > spans[90.0][0]
    # across track the 4 m pipe and its shadow are longer than the along-track case
    assert spans[90.0][1] > spans[0.0][1]


@pytest.mark.parametrize(
    ("heading", "side"), [(90.0, "starboard"), (270.0, "port"), (33.0, "starboard")]
)
def test_view_at_any_heading_on_a_preset_seabed(heading, side):
    """The snippet frame turns with the heading: same object, same aspect, same masks.

    These headings used to fail: float32 ray coordinates on the seabed grid's far edge
    were clipped to ``n - 1.000001``, which rounds to ``n - 1`` in float32.
    """
    kw = dict(altitude_m=8.0, ground_range_m=20.0, aspect_deg=30.0, seabed="sand", pixel_m=0.1)
    ref = simulate_view(CYL, rng=np.random.default_rng(4), **kw)
    v = simulate_view(CYL, rng=np.random.default_rng(4), heading_deg=heading, side=side, **kw)
    assert v.geometry.heading_deg == heading and v.geometry.side == side
    assert np.all(np.isfinite(v.snippet))
    for mask in ("true_shadow_mask", "true_highlight_mask"):
        a, b = getattr(ref, mask), getattr(v, mask)
        assert a.shape == b.shape
        iou = (a & b).sum() / (a | b).sum()
        assert iou > 0.8, (mask, iou)


def test_seabed_sampling_on_the_grid_edge_in_float32():
    from mlo.sim.scene import build_seabed, seabed_preset

    bed = build_seabed(seabed_preset("sand", (-10.0, 10.0, -30.0, 30.0)), np.random.default_rng(0))
    xmin, xmax, ymin, ymax = bed.spec.extent_m
    x = np.array([xmax, xmax + 5.0, xmin, 0.0])
    y = np.array([ymax, 0.0, ymin - 5.0, ymax])
    h64 = bed.height(x, y)
    h32 = bed.height(x.astype(np.float32), y.astype(np.float32))
    assert h32.dtype == np.float32 and np.all(np.isfinite(h32))
    np.testing.assert_allclose(h32, h64, rtol=1e-4, atol=1e-4)

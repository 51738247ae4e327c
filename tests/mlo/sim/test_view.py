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

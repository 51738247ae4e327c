"""Height maps: volumes, heights, footprints and orientation against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.measure import regionprops

from mlo.shapes import (
    CONE_HEIGHT_RATIO,
    CONE_TOP_RATIO,
    cone_height,
    cone_heights,
    cylinder_height,
    cylinder_heights,
    grid_m,
    sphere_height,
)

PIXELS = [(0.02, 0.02), (0.03, 0.015)]  # isotropic and anisotropic (along, across)


def _volume(h, pa, pc):
    return h.sum() * pa * pc


@pytest.mark.parametrize(("pa", "pc"), PIXELS)
def test_sphere_volume_and_height(pa, pc):
    r = 0.5
    shape = (int(1.4 / pa), int(1.4 / pc))
    h = sphere_height(shape, pa, pc, radius_m=r)
    # Top surface over the disc (no underside): pi r^3 + 2/3 pi r^3.
    assert _volume(h, pa, pc) == pytest.approx(5.0 / 3.0 * np.pi * r**3, rel=0.01)
    assert h.max() == pytest.approx(2 * r, abs=0.01)
    half = sphere_height(shape, pa, pc, radius_m=r, burial_m=r)
    assert _volume(half, pa, pc) == pytest.approx(2.0 / 3.0 * np.pi * r**3, rel=0.01)
    assert half.max() == pytest.approx(r, abs=0.01)


@pytest.mark.parametrize(("pa", "pc"), PIXELS)
@pytest.mark.parametrize("orientation", [0.0, 35.0, 90.0, 140.0])
def test_cylinder_volume_footprint_orientation(pa, pc, orientation):
    r, length, burial = 0.3, 2.0, 0.1
    shape = (int(2.6 / pa), int(2.6 / pc))
    h = cylinder_height(
        shape, pa, pc, radius_m=r, length_m=length, orientation_deg=orientation, burial_m=burial
    )
    # Cross-section above the seabed: chord part of the circle of radius r at
    # centre height r - b, plus the full strip below; integrate numerically exactly.
    d = np.linspace(-r, r, 200_001)
    area = np.trapezoid(np.maximum(r - burial + np.sqrt(r * r - d * d), 0.0), d)
    assert _volume(h, pa, pc) == pytest.approx(area * length, rel=0.02)
    assert h.max() == pytest.approx(2 * r - burial, abs=0.005)
    assert (h > 0).sum() * pa * pc == pytest.approx(2 * r * length, rel=0.03)
    props = regionprops((h > 0).astype(np.uint8), spacing=(pa, pc))[0]
    measured = np.rad2deg(props.orientation) % 180.0
    diff = (measured - orientation + 90.0) % 180.0 - 90.0
    assert abs(diff) < 1.0


def test_cylinder_axis_direction_convention():
    # orientation 90: axis along the columns (pointing at the sonar).
    h = cylinder_height((41, 41), 0.1, 0.1, radius_m=0.2, length_m=3.0, orientation_deg=90.0)
    rows, cols = np.nonzero(h)
    assert np.ptp(cols) > 25 and np.ptp(rows) <= 4


@pytest.mark.parametrize(("pa", "pc"), PIXELS)
def test_cone_frustum_volume(pa, pc):
    rb = 0.6
    shape = (int(1.5 / pa), int(1.5 / pc))
    h = cone_height(shape, pa, pc, radius_m=rb)
    rt, height = CONE_TOP_RATIO * rb, CONE_HEIGHT_RATIO * rb
    frustum = np.pi * height / 3.0 * (rb**2 + rb * rt + rt**2)
    assert _volume(h, pa, pc) == pytest.approx(frustum, rel=0.01)
    assert h.max() == pytest.approx(height)
    three = cone_height(shape, pa, pc, radius_m=rb, top_radius_m=0.1, height_m=1.0)
    frustum3 = np.pi * 1.0 / 3.0 * (rb**2 + rb * 0.1 + 0.1**2)
    assert _volume(three, pa, pc) == pytest.approx(frustum3, rel=0.01)


def test_buried_cone_loses_its_base():
    h0 = cone_height((81, 81), 0.02, 0.02, radius_m=0.6)
    h1 = cone_height((81, 81), 0.02, 0.02, radius_m=0.6, burial_m=0.2)
    np.testing.assert_allclose(h1, np.maximum(h0 - 0.2, 0.0))


def test_batched_kernels_match_scalar_calls():
    shape, pa, pc = (30, 40), 0.05, 0.04
    dy, dx = grid_m(shape, pa, pc, (14.5, 20.0))
    radius = np.array([0.2, 0.3, 0.4])[:, None, None]
    orient = np.array([0.0, 30.0, 120.0])[:, None, None]
    batch = cylinder_heights(dy, dx, radius, 1.0, orient, 0.05)
    for k in range(3):
        single = cylinder_height(
            shape,
            pa,
            pc,
            radius_m=float(radius[k, 0, 0]),
            length_m=1.0,
            orientation_deg=float(orient[k, 0, 0]),
            burial_m=0.05,
            center_rc=(14.5, 20.0),
        )
        np.testing.assert_array_equal(batch[k], single)
    cones = cone_heights(dy, dx, radius, 0.5 * radius, 0.8 * radius, 0.0)
    np.testing.assert_array_equal(
        cones[1], cone_height(shape, pa, pc, radius_m=0.3, center_rc=(14.5, 20.0))
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"radius_m": -0.1}, "radius_m must be > 0"),
        ({"radius_m": 0.3, "burial_m": -1.0}, "burial_m must be >= 0"),
        ({"radius_m": float("nan")}, "radius_m must be finite"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sphere_height((10, 10), 0.1, 0.1, **kwargs)


def test_bad_grid_and_cone():
    with pytest.raises(ValueError, match="pixel_along_m"):
        sphere_height((10, 10), 0.0, 0.1, radius_m=0.3)
    with pytest.raises(ValueError, match="shape must be"):
        sphere_height((0, 10), 0.1, 0.1, radius_m=0.3)
    with pytest.raises(ValueError, match="smaller than the base"):
        cone_height((10, 10), 0.1, 0.1, radius_m=0.3, top_radius_m=0.4)

"""Line-of-sight shadows against closed forms and a brute-force ray caster."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.shadow import line_of_sight_shadow, object_shadow, shadow_length_flat
from mlo.shapes import cylinder_height


def _brute_force(heights, ground, altitude):
    """Direct ray test: cell j is hidden if some nearer cell i sticks above the ray to j."""
    out = np.zeros(heights.shape, dtype=bool)
    for row in range(heights.shape[0]):
        for j in range(heights.shape[1]):
            for i in range(j):
                ray = altitude + (heights[row, j] - altitude) * ground[i] / ground[j]
                if heights[row, i] > ray + 1e-12:
                    out[row, j] = True
                    break
    return out


@pytest.mark.parametrize(
    ("h", "r", "altitude"), [(0.5, 20.0, 10.0), (1.0, 35.0, 6.0), (0.3, 12.0, 3.0)]
)
def test_box_shadow_length_is_h_r_over_H_minus_h(h, r, altitude):
    pixel = 0.01
    ground = np.arange(0.0, r + 20.0, pixel) + pixel / 2
    heights = np.zeros((3, ground.size))
    box = (ground > r - 0.3) & (ground <= r)
    heights[:, box] = h
    shadow = line_of_sight_shadow(heights, ground, altitude)
    far_edge = ground[box].max()
    length = shadow[1].sum() * pixel
    assert length == pytest.approx(shadow_length_flat(h, far_edge, altitude), abs=2 * pixel)
    assert not shadow[:, ground <= far_edge].any()  # the box's own top is lit


def test_proud_cylinder_shadow_ends_at_tangent_ray():
    altitude, rc, r, pixel = 8.0, 25.0, 0.4, 0.01
    n = int(12.0 / pixel)
    range0 = rc - 2.0
    ground = range0 + pixel * np.arange(n)
    heights = cylinder_height(
        (5, n),
        pixel,
        pixel,
        radius_m=r,
        length_m=3.0,
        orientation_deg=0.0,
        center_rc=(2.0, (rc - range0) / pixel),
    )
    shadow = line_of_sight_shadow(heights, ground, altitude)
    # Tangent from (0, H) to the circle centred (rc, r): m^2 (rc^2 - r^2) - 2 m rc (H - r)
    # + (H - r)^2 - r^2 = 0; the flatter root grazes the top; it meets the seabed at H / m.
    a, b, c = rc**2 - r**2, -2 * rc * (altitude - r), (altitude - r) ** 2 - r**2
    m = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    end = ground[np.nonzero(shadow[2])[0].max()]
    assert end == pytest.approx(altitude / m, abs=2 * pixel)


def test_matches_brute_force_and_batches():
    rng = np.random.default_rng(3)
    ground = np.linspace(0.0, 30.0, 40)
    heights = np.where(rng.random((3, 4, 40)) < 0.2, rng.random((3, 4, 40)) * 4.0, 0.0)
    batch = line_of_sight_shadow(heights, ground, 5.0)
    for k in range(3):
        np.testing.assert_array_equal(batch[k], _brute_force(heights[k], ground, 5.0))
        np.testing.assert_array_equal(batch[k], line_of_sight_shadow(heights[k], ground, 5.0))


def test_flat_seabed_casts_no_shadow():
    ground = np.linspace(0.0, 50.0, 500)
    assert not line_of_sight_shadow(np.zeros((4, 500)), ground, 10.0).any()


@pytest.mark.parametrize("altitude", [0.0, 1e-9, 0.5])
def test_degenerate_geometry_is_finite(altitude):
    ground = np.linspace(0.0, 10.0, 101)  # column 0 at nadir
    heights = np.zeros((2, 101))
    heights[:, 30:33] = 2.0  # taller than the sonar
    shadow = line_of_sight_shadow(heights, ground, altitude)
    assert shadow[:, 33:].all()  # everything behind a wall above the sonar is hidden
    assert not shadow[:, :30].any()


def test_bad_input():
    ground = np.linspace(1.0, 10.0, 10)
    with pytest.raises(ValueError, match="increase strictly"):
        line_of_sight_shadow(np.zeros((2, 10)), ground[::-1], 5.0)
    with pytest.raises(ValueError, match="shape"):
        line_of_sight_shadow(np.zeros((2, 9)), ground, 5.0)
    with pytest.raises(ValueError, match="altitude_m"):
        line_of_sight_shadow(np.zeros((2, 10)), ground, -1.0)
    with pytest.raises(ValueError, match="NaN"):
        line_of_sight_shadow(np.full((2, 10), np.nan), ground, 5.0)
    with pytest.raises(ValueError, match="2-D"):
        line_of_sight_shadow(np.zeros(10), ground, 5.0)
    assert shadow_length_flat(5.0, 10.0, 5.0) == np.inf


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_object_shadow_window_equals_full_grid(dtype):
    rng = np.random.default_rng(5)
    ground = np.linspace(5.0, 30.0, 80)
    full = np.zeros((2, 6, 80))
    full[..., 20:35] = rng.random((2, 6, 15)) * 1.5
    window = full[..., 20:35].astype(dtype)
    np.testing.assert_array_equal(
        object_shadow(window, 20, ground, 7.0), line_of_sight_shadow(full, ground, 7.0)
    )
    with pytest.raises(ValueError, match="does not fit"):
        object_shadow(window, 70, ground, 7.0)

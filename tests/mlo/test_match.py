"""Perimeters and Hausdorff distances against scikit-image, scipy and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import directed_hausdorff
from skimage.metrics import hausdorff_distance
from skimage.segmentation import find_boundaries

from mlo.match import ShadowMatcher, hausdorff, perimeter, perimeter_points


def _blob(rng, shape=(40, 50)):
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    cy, cx = rng.uniform(12, shape[0] - 12), rng.uniform(12, shape[1] - 12)
    a, b = rng.uniform(3, 10, 2)
    return ((yy - cy) / a) ** 2 + ((xx - cx) / b) ** 2 <= 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_perimeter_is_skimage_inner_boundary(seed):
    mask = _blob(np.random.default_rng(seed))
    np.testing.assert_array_equal(perimeter(mask), find_boundaries(mask, mode="inner"))
    batch = np.stack([mask, np.zeros_like(mask), np.flipud(mask)])
    np.testing.assert_array_equal(perimeter(batch)[0], perimeter(mask))
    assert not perimeter(batch)[1].any()
    np.testing.assert_array_equal(perimeter(batch)[2], np.flipud(perimeter(mask)))


def test_perimeter_counts_the_image_border():
    mask = np.zeros((6, 6), bool)
    mask[:, 3:] = True  # touches top, bottom and right edges
    per = perimeter(mask)
    assert per[:, 3].all() and per[:, 5].all() and per[0, 3:].all() and not per[2, 4]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_hausdorff_agrees_with_skimage_and_scipy(seed):
    rng = np.random.default_rng(seed)
    a, b = _blob(rng), _blob(rng)
    pa, pb = perimeter(a), perimeter(b)
    expected = hausdorff_distance(pa, pb)
    assert hausdorff(perimeter_points(a), perimeter_points(b)) == pytest.approx(expected)
    # Anisotropic metres: scipy's directed distances on scaled coordinates.
    s = (0.12, 0.05)
    qa, qb = perimeter_points(a, sampling=s), perimeter_points(b, sampling=s)
    ref = max(directed_hausdorff(qa, qb)[0], directed_hausdorff(qb, qa)[0])
    assert hausdorff(qa, qb) == pytest.approx(ref, rel=1e-12)
    assert ShadowMatcher(a, *s).distance(b) == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize(("pa", "pc"), [(0.1, 0.1), (0.2, 0.05)])
def test_known_shapes(pa, pc):
    small = np.zeros((40, 40), bool)
    small[15:25, 15:25] = True
    big = np.zeros((40, 40), bool)
    big[12:28, 12:28] = True
    # Concentric squares 3 pixels apart: corner to corner.
    assert ShadowMatcher(small, pa, pc).distance(big) == pytest.approx(np.hypot(3 * pa, 3 * pc))
    shifted = np.roll(big, 2, axis=1)
    # A wide square moved by 2 columns: every point moves 2 * pc.
    assert ShadowMatcher(big, pa, pc).distance(shifted) == pytest.approx(2 * pc)
    assert ShadowMatcher(big, pa, pc).distance(big) == 0.0


def test_empty_sets():
    assert hausdorff(np.empty((0, 2)), np.empty((0, 2))) == 0.0
    assert hausdorff(np.zeros((1, 2)), np.empty((0, 2))) == np.inf
    mask = np.zeros((10, 10), bool)
    mask[3:6, 3:6] = True
    assert ShadowMatcher(mask, 0.1, 0.1).distance(np.zeros((10, 10), bool)) == np.inf
    assert ShadowMatcher(np.zeros((10, 10), bool), 0.1, 0.1).distance(mask) == np.inf


@pytest.mark.parametrize("seed", [0, 1])
def test_early_abandonment_keeps_the_best_and_ties(seed):
    rng = np.random.default_rng(seed)
    real = _blob(rng)
    cands = np.stack([_blob(rng) for _ in range(30)] + [real, real])
    matcher = ShadowMatcher(real, 0.1, 0.07)
    exact = matcher.match(cands, early_abandon=False)
    fast = matcher.match(cands)
    assert not exact.abandoned.any()
    assert fast.best_m == exact.best_m == 0.0
    assert fast.abandoned.sum() >= 25
    done = ~fast.abandoned
    np.testing.assert_allclose(fast.distance_m[done], exact.distance_m[done])
    assert np.all(exact.distance_m[fast.abandoned] > fast.best_m)
    assert np.all(np.isfinite(fast.distance_m[-2:]))  # both ties completed
    # A best carried in from an earlier batch abandons everything worse.
    again = matcher.match(cands[:30], best_m=exact.distance_m[:30].min() - 1e-6)
    assert again.abandoned.sum() == np.isfinite(exact.distance_m[:30]).sum()


def test_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        perimeter(np.zeros(5, bool))
    with pytest.raises(ValueError, match="pixel_along_m"):
        ShadowMatcher(np.zeros((4, 4), bool), 0.0, 0.1)
    with pytest.raises(ValueError, match="synthetic_masks must have shape"):
        ShadowMatcher(np.zeros((4, 4), bool), 0.1, 0.1).match(np.zeros((2, 5, 4), bool))

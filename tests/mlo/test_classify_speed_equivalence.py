"""The classifier's compiled path gives what the previous implementation gave (#21 item 2).

The previous implementation (numpy shadows of whole windows per batch, the matcher's
visit in Python with a k-d tree per candidate) is kept in benchmarks/classify.py for
side-by-side timing; here both classify the same rich-renderer views (true and
extracted masks, several seeds never used by the benchmark or the calibration) and
must agree exactly: decisions, masses, fitted parameters, distances, memberships and
the search records. The compiled kernels are also checked piece by piece against the
numpy ones (shadows and shifts, perimeters and lower bounds, the matcher's visit).
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.classify import (
    _previous_match,
    make_views,
    previous_implementation,
    true_mask_contact,
)
from mlo import classify as mc
from mlo.evidence import decide
from mlo.extract import extract_view
from mlo.match import ShadowMatcher, perimeter
from mlo.shapes import CLUTTER_SHAPES, SHAPES

SEEDS = (21, 22, 23)
RECORDS = ("n_evaluated", "n_abandoned", "center_rc", "mean_distance_m", "best_hausdorff_m")


@pytest.fixture(scope="module")
def views():
    return [(seed, it) for seed in SEEDS for it in make_views(seed, 2)]


@pytest.fixture(scope="module")
def contacts(views):
    return [true_mask_contact(it["view"], f"s{seed}-{i}") for i, (seed, it) in enumerate(views)]


@pytest.fixture(scope="module")
def extracted(views):
    out = []
    for i, (seed, it) in enumerate(views):
        if seed != SEEDS[0]:
            continue
        v = it["view"]
        c = extract_view(
            v.snippet, v.geometry, seed_rc=tuple(v.object["center_rc"]), contact_id=f"x{i}"
        )
        if c.shadow_mask.any() and c.highlight_mask.any():
            out.append(c)
    assert len(out) >= 6
    return out


def _assert_same(new, old):
    assert decide(new.mass) == decide(old.mass)
    np.testing.assert_allclose(new.mass, old.mass, rtol=0, atol=1e-9)
    assert list(new.fits) == list(old.fits)
    for cls, fit in new.fits.items():
        before = old.fits[cls]
        assert fit.hausdorff_m == before.hausdorff_m, cls
        assert fit.params == before.params, cls
        assert fit.factors == before.factors, cls
        assert fit.omega_final == before.omega_final, cls
        assert (fit.skip_code, fit.n_evaluated) == (before.skip_code, before.n_evaluated), cls
    for key in RECORDS:
        assert new.info["classify"][key] == old.info["classify"][key], key


def _both(contact, **kw):
    new = mc.classify_contact(contact, **kw)
    with previous_implementation():
        old = mc.classify_contact(contact, **kw)
    return new, old


@pytest.mark.slow
def test_true_masks_same_as_previous_implementation(contacts):
    assert len(contacts) == 12 * len(SEEDS)
    for c in contacts:
        _assert_same(*_both(c))


@pytest.mark.slow
def test_extracted_masks_same_as_previous_implementation(extracted):
    for c in extracted:
        _assert_same(*_both(c))


@pytest.mark.slow
@pytest.mark.parametrize(
    "kw",
    [
        {"cone_model": "three_parameter"},
        {"early_abandon": False, "skip_cheap_zero": False},
        {"dimensions": mc.FLAT_CAP_DIMENSIONS, "refine": False},
    ],
    ids=["three_parameter_cone", "no_abandon_no_skip", "flat_cap_coarse"],
)
def test_options_same_as_previous_implementation(contacts, kw):
    for c in contacts[::4]:
        _assert_same(*_both(c, **kw))


def test_previous_implementation_is_restored():
    original = mc._Problem, mc._Search
    with previous_implementation():
        assert mc._Problem is not original[0] and issubclass(mc._Problem, original[0])
    assert (mc._Problem, mc._Search) == original


def _candidates(name, est, rng, n=150):
    """Random candidate rows of a shape around a contact's initial estimates."""
    r = rng.uniform(0.1, 1.2, n)
    if name == "cylinder":
        # Orientations near 90 degrees point at the sonar: large registration shifts.
        theta = np.concatenate([rng.uniform(0, 180, n - n // 3), rng.uniform(80, 100, n // 3)])
        length = rng.uniform(0.3, 4.0, n)
        return np.column_stack([r, length, theta, rng.uniform(0, 1.5, n) * r])
    if name == "sphere":
        return np.column_stack([r, rng.uniform(0, 1.9, n) * r])
    if name == "torus":
        tube = rng.uniform(0.15, 0.5, n)
        return np.column_stack([r, rng.uniform(0, 1.9, n) * tube * r, tube])
    top, height = rng.uniform(0.2, 0.8, n), rng.uniform(0.4, 1.3, n)
    return np.column_stack([r, rng.uniform(0, 0.9, n) * height * r, top, height])


#: The compiled shapes: the mine shapes and the torus (a clutter model).
COMPILED = {**SHAPES, "torus": CLUTTER_SHAPES["torus"]}


@pytest.mark.parametrize("name", list(COMPILED))
def test_compiled_shadows_are_the_numpy_shadows(contacts, name):
    rng = np.random.default_rng(7)
    moved = 0
    for c in contacts[::3]:
        est = mc.initial_estimates(c)
        problem = mc._Problem(c, est, crop_margin_m=1.0, pad_px=8)
        assert problem.compiled
        p = _candidates(name, est, rng)
        model = COMPILED[name]
        masks, shifts = problem.shadows(model, p)
        ref_masks, ref_shifts = problem._shadows_numpy(model, p)
        np.testing.assert_array_equal(masks, ref_masks)
        np.testing.assert_array_equal(shifts, ref_shifts)
        moved += int((np.abs(shifts[:, 1]) > mc._MOVE_PX).sum())
        # Perimeters (row-major) and lower bounds as the matcher computes them.
        lower, starts, points, shifts2, _ = problem._compiled_batch(mc._CELL_CODES[model.kernel], p)
        np.testing.assert_array_equal(shifts2, ref_shifts)
        per = perimeter(ref_masks)
        for k in range(len(p)):
            expected = np.argwhere(per[k]) * np.asarray(problem.matcher.sampling)
            np.testing.assert_array_equal(points[starts[k] : starts[k + 1]], expected)
            d = problem.matcher.distance_map_m[per[k]]
            assert lower[k] == (d.max() if d.size else np.inf)
    assert moved > 0  # the second simulation at the shifted range was exercised


@pytest.mark.parametrize("early_abandon", [True, False])
@pytest.mark.parametrize("best_m", [np.inf, 0.4])
def test_compiled_visit_is_the_previous_visit(contacts, early_abandon, best_m):
    rng = np.random.default_rng(3)
    for c in contacts[::5]:
        est = mc.initial_estimates(c)
        problem = mc._Problem(c, est, crop_margin_m=1.0, pad_px=8)
        masks, _ = problem.shadows("sphere", _candidates("sphere", est, rng, n=40))
        masks[::7] = False  # empty synthetic shadows match nothing
        new = problem.matcher.match(masks, best_m=best_m, early_abandon=early_abandon)
        old = _previous_match(problem.matcher, masks, best_m=best_m, early_abandon=early_abandon)
        np.testing.assert_array_equal(new.distance_m, old.distance_m)
        np.testing.assert_array_equal(new.lower_bound_m, old.lower_bound_m)
        np.testing.assert_array_equal(new.abandoned, old.abandoned)
        assert (new.best_m, new.n_completed) == (old.best_m, old.n_completed)


def test_match_points_needs_no_real_perimeter():
    empty = ShadowMatcher(np.zeros((5, 5), bool), 0.1, 0.1)
    res = empty.match_points(np.array([0.1]), np.array([0, 1]), np.zeros((1, 2)), best_m=2.0)
    assert np.isinf(res.distance_m).all() and res.best_m == 2.0

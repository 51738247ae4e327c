"""Numerical stress cases for mlo.evidence (issue #7 item 3).

Conflict 1 - 1e-15 and exactly 1, a thousand views, masses near 1e-300, random
orders of the same views, memberships at exactly 0 and 1: results must be valid
masses (non-negative, summing to 1 within 1e-12), never NaN or inf, and equal to
the closed-form answers where there is one.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mlo import evidence as ev

TOL = 1e-12


def assert_valid(m: np.ndarray) -> None:
    assert np.all(np.isfinite(m))
    assert np.all(m >= 0)
    np.testing.assert_allclose(m[..., 0], 0.0)
    np.testing.assert_allclose(m.sum(axis=-1), 1.0, atol=TOL, rtol=0)
    for f in (ev.belief, ev.plausibility, ev.pignistic):
        assert np.all(np.isfinite(f(m)))


def view_masses(rng: np.random.Generator, n: int) -> np.ndarray:
    w = rng.random((n, 3)) ** 2
    return ev.mass_from_memberships(w[:, 0], w[:, 1], w[:, 2])


@pytest.mark.parametrize("eps", [1e-15, 1e-100, 1e-300])
def test_conflict_one_minus_eps(eps):
    m1 = ev.mass_from_dict({"cylinder": 1.0 - eps, "Theta": eps})
    m2 = ev.mass_from_dict({"sphere": 0.25, "cone": 0.75})
    out, k = ev.combine(m1, m2)
    assert_valid(out)
    assert k == pytest.approx(1.0 - eps, abs=1e-16)
    # Dempster's rule, not the fallback: the only non-conflicting products are eps * m2.
    np.testing.assert_allclose(out, m2, atol=TOL, rtol=0)


def test_conflict_one_minus_1e15_both_sides():
    eps = 1e-15
    m1 = ev.mass_from_dict({"cylinder": 1.0 - eps, "sphere": eps})
    m2 = ev.mass_from_dict({"cone": 1.0 - eps, "sphere": eps})
    out, k = ev.combine(m1, m2)
    assert_valid(out)
    np.testing.assert_allclose(out, ev.mass_from_dict({"sphere": 1.0}), atol=TOL)
    assert 1.0 - k < 1e-29


@pytest.mark.parametrize("rule", ev.RULES)
def test_total_conflict_exactly_one(rule):
    m1 = ev.mass_from_dict({"cylinder": 1.0})
    m2 = ev.mass_from_dict({"sphere": 0.4, "cone": 0.6})
    out, k = ev.combine(m1, m2, rule=rule)
    assert k == 1.0
    assert_valid(out)
    if rule == "yager":
        np.testing.assert_array_equal(out, ev.vacuous())
    else:
        expected = ev.mass_from_dict({("cylinder", "sphere"): 0.4, ("cylinder", "cone"): 0.6})
        np.testing.assert_allclose(out, expected, atol=TOL)


def test_total_conflict_in_a_batch_only_affects_its_row():
    good = ev.mass_from_memberships(0.8, 0.0, 0.0)
    m1 = np.stack([good, ev.mass_from_dict({"cylinder": 1.0})])
    m2 = np.stack([good, ev.mass_from_dict({"clutter": 1.0})])
    out, k = ev.combine(m1, m2)
    assert_valid(out)
    assert k[1] == 1.0
    assert k[0] < 1.0
    np.testing.assert_allclose(out[0], ev.combine(good, good)[0], atol=TOL)
    np.testing.assert_allclose(out[1], ev.mass_from_dict({("cylinder", "clutter"): 1.0}))


def test_masses_near_1e300():
    tiny = 1e-300
    m1 = ev.mass_from_dict({"cylinder": 1.0, "sphere": tiny})
    m2 = ev.mass_from_dict({"cone": 1.0, "sphere": tiny})
    # The only non-conflicting product is 1e-600, below float64's range.
    out, k = ev.combine(m1, m2)
    assert_valid(out)
    np.testing.assert_allclose(out, ev.mass_from_dict({"sphere": 1.0}), atol=TOL)
    assert k == 1.0  # rounds to 1 but Dempster's rule was applied exactly
    # Mixed with ordinary masses the tiny ones change nothing visible.
    m3 = ev.mass_from_dict({"cylinder": 0.5, "Theta": 0.5 - tiny, "clutter": tiny})
    out, _ = ev.combine(m1, m3)
    assert_valid(out)
    np.testing.assert_allclose(
        out, ev.combine(ev.mass_from_dict({"cylinder": 1.0}), m3)[0], atol=TOL, rtol=0
    )
    assert out[2] > 0  # the 1e-300 sphere mass survives, not flushed to zero


def test_thousand_views_deep_conflict():
    # 500 views favour cylinder, 500 sphere: the normaliser is 2 * 0.09**500 ~ 1e-523,
    # which a plain float64 Dempster implementation turns into 0/0.
    a = ev.mass_from_dict({"cylinder": 0.9, "sphere": 0.1})
    b = ev.mass_from_dict({"cylinder": 0.1, "sphere": 0.9})
    views = np.stack([a, b] * 500)
    out, k = ev.combine_many(views)
    assert_valid(out)
    np.testing.assert_allclose(out[[1, 2]], [0.5, 0.5], atol=TOL)
    assert k == 1.0
    rng = np.random.default_rng(0)
    for _ in range(3):
        shuffled, _ = ev.combine_many(views[rng.permutation(len(views))])
        np.testing.assert_allclose(shuffled, out, atol=TOL, rtol=0)
    # One more cylinder view breaks the tie by exactly 9:1.
    out, _ = ev.combine_many(np.concatenate([views, a[None]]))
    np.testing.assert_allclose(out[[1, 2]], [0.9, 0.1], atol=TOL)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("rule", ev.RULES)
def test_thousand_views_random_orders_agree(seed, rule):
    rng = np.random.default_rng(seed)
    n = 1000 if rule != "dubois_prade" else 300
    views = view_masses(rng, n)
    out, k = ev.combine_many(views, rule=rule)
    assert_valid(out)
    assert np.isfinite(k)
    for _ in range(2):
        again, k2 = ev.combine_many(views[rng.permutation(n)], rule=rule)
        np.testing.assert_allclose(again, out, atol=TOL, rtol=0)
        assert abs(k2 - k) < TOL


@pytest.mark.parametrize("seed", range(3))
def test_thousand_views_equal_sequential_pairwise(seed):
    rng = np.random.default_rng(10 + seed)
    views = view_masses(rng, 1000)
    out, _ = ev.combine_many(views)
    seq = views[0]
    for m in views[1:]:
        seq, _ = ev.combine(seq, m)
    assert_valid(seq)
    np.testing.assert_allclose(seq, out, atol=1e-11, rtol=0)


def test_thousand_views_with_tiny_masses():
    rng = np.random.default_rng(5)
    views = view_masses(rng, 1000)
    views[:, 0] = 0.0
    # Shift 1e-300 of each view's Theta mass onto {cone, clutter}.
    views[:, 12] += 1e-300
    views[:, 15] -= 1e-300
    out, _ = ev.combine_many(views)
    assert_valid(out)
    order = rng.permutation(1000)
    np.testing.assert_allclose(ev.combine_many(views[order])[0], out, atol=TOL, rtol=0)


@pytest.mark.parametrize("t", [0.18, 1.0])
@pytest.mark.parametrize("ignorance", [0.0, 0.1])
def test_memberships_exactly_zero_and_one(t, ignorance):
    corners = list(itertools.product([0.0, 1.0], repeat=3))
    masses = np.stack(
        [ev.mass_from_memberships(*w, clutter_threshold=t, ignorance=ignorance) for w in corners]
    )
    assert_valid(masses)
    # Every pair of corner views and every rule: valid, finite.
    for rule in ev.RULES:
        for i, j in itertools.product(range(len(corners)), repeat=2):
            out, k = ev.combine(masses[i], masses[j], rule=rule)
            assert_valid(out)
            assert 0.0 <= k <= 1.0
        out, k = ev.combine_many(masses, rule=rule)
        assert_valid(out)
    assert ev.decide(ev.mass_from_memberships(0, 0, 0, clutter_threshold=t)) == "clutter"


def test_discount_extremes_with_total_conflict():
    m1 = ev.discount(ev.mass_from_dict({"cylinder": 1.0}), 1.0)
    m2 = ev.discount(ev.mass_from_dict({"clutter": 1.0}), 0.0)
    out, k = ev.combine(m1, m2)
    assert k == 0.0
    np.testing.assert_allclose(out, ev.mass_from_dict({"cylinder": 1.0}))
    out, k = ev.combine_many(np.stack([m1, ev.mass_from_dict({"clutter": 1.0})] * 50))
    assert k == 1.0
    assert_valid(out)

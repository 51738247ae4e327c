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


# ------------------------------------- compiled pair kernel against the general path
# (issue #21 item 3: one pair through a compiled kernel, the general numpy path for
# batches and extreme conflict; both must agree to rounding.)

FAST_TOL = 1e-15


def random_mass(rng: np.random.Generator, *, p_zero: float) -> np.ndarray:
    while True:
        w = rng.random(15) * (rng.random(15) > p_zero)
        if w.sum() > 0:
            return np.concatenate([[0.0], w / w.sum()])


def general_pair(a: np.ndarray, b: np.ndarray, rule: str) -> tuple[np.ndarray, float]:
    """The general (batched numpy) path for one pair."""
    return ev._combine_pair_general(a, b, rule)


def assert_same(fast, general) -> None:
    np.testing.assert_allclose(fast[0], general[0], rtol=0, atol=FAST_TOL)
    assert abs(fast[1] - general[1]) <= FAST_TOL


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("rule", ev.RULES)
@pytest.mark.parametrize("p_zero", [0.0, 0.5, 0.9])
def test_fast_pair_equals_general_path(seed, rule, p_zero):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        a, b = random_mass(rng, p_zero=p_zero), random_mass(rng, p_zero=p_zero)
        fast = ev.combine(a, b, rule=rule)
        assert isinstance(fast[1], float)
        assert fast[0].shape == (16,)
        assert_same(fast, general_pair(a, b, rule))


@pytest.mark.parametrize("rule", ev.RULES)
def test_fast_pair_total_conflict(rule):
    a = ev.mass_from_dict({"cylinder": 1.0})
    b = ev.mass_from_dict({"sphere": 0.25, "cone": 0.75})
    m, k = ev.combine(a, b, rule=rule)
    assert k == 1.0
    assert_same((m, k), general_pair(a, b, rule))
    expected = {
        "dempster": {3: 0.25, 5: 0.75},
        "yager": {15: 1.0},
        "dubois_prade": {3: 0.25, 5: 0.75},
    }
    np.testing.assert_allclose(m, ev.mass_from_dict(expected[rule]), atol=FAST_TOL)


@pytest.mark.parametrize("rule", ev.RULES)
@pytest.mark.parametrize("tiny", [1e-300, 1e-150, 1e-95])
def test_fast_pair_near_total_conflict(rule, tiny):
    # K = 1 - 2 tiny - tiny**2: below 1e-200 of non-conflicting mass the pair goes to
    # the extended-exponent path, above it the compiled kernel; both exact.
    a = ev.mass_from_dict({"cylinder": 1.0, "Theta": tiny})
    b = ev.mass_from_dict({"sphere": 1.0, "Theta": tiny})
    m, k = ev.combine(a, b, rule=rule)
    assert_same((m, k), general_pair(a, b, rule))
    f, e = ev._conjunctive_ext([a[None], b[None]])
    if rule == "dempster":
        np.testing.assert_allclose(m, ev._normalise_ext(f, e)[0], rtol=1e-15, atol=0)
        np.testing.assert_allclose(m[[1, 2]], 0.5, rtol=1e-15)
    assert_valid(m)


def test_fast_pair_extreme_conflict_takes_the_general_path(monkeypatch):
    calls = []
    general = ev._combine_pair_general
    monkeypatch.setattr(ev, "_combine_pair_general", lambda *a: calls.append(1) or general(*a))
    a = ev.mass_from_dict({"cylinder": 1.0, "Theta": 1e-300})
    b = ev.mass_from_dict({"sphere": 1.0, "Theta": 1e-300})
    ev.combine(a, b)
    assert calls == [1]
    ev.combine(a, a)
    assert calls == [1]


@pytest.mark.parametrize("rule", ev.RULES)
@pytest.mark.parametrize(
    ("shape_a", "shape_b"), [((16,), (3, 16)), ((2, 1, 16), (4, 16)), ((1, 16), (16,))]
)
def test_broadcast_combine_equals_pairs(rule, shape_a, shape_b):
    rng = np.random.default_rng(4)

    def masses(shape):
        rows = [random_mass(rng, p_zero=0.4) for _ in range(int(np.prod(shape[:-1])))]
        return np.reshape(rows, shape)

    a, b = masses(shape_a), masses(shape_b)
    m, k = ev.combine(a, b, rule=rule)
    batch = np.broadcast_shapes(shape_a, shape_b)[:-1]
    assert m.shape == (*batch, 16)
    aa, bb = np.broadcast_to(a, m.shape), np.broadcast_to(b, m.shape)
    for idx in np.ndindex(batch):
        mi, ki = ev.combine(aa[idx], bb[idx], rule=rule)
        np.testing.assert_allclose(m[idx], mi, rtol=0, atol=FAST_TOL)
        assert abs(np.asarray(k)[idx] - ki) <= FAST_TOL


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("rule", ev.RULES)
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_chained_views_equal_general_path(seed, rule, n):
    rng = np.random.default_rng(seed)
    views = np.stack([random_mass(rng, p_zero=0.5) for _ in range(n)])
    m, k = ev.combine_many(views, rule=rule)
    assert isinstance(k, float)
    general = ev._combine_rows(views[:, None], rule) if n > 1 else (views, np.zeros(1))
    np.testing.assert_allclose(m, general[0][0], rtol=0, atol=1e-14)
    assert abs(k - general[1][0]) <= 1e-14


def test_chained_views_with_a_totally_conflicting_step():
    views = np.stack(
        [
            ev.mass_from_dict({"cylinder": 0.5, "Theta": 0.5}),
            ev.mass_from_dict({"cylinder": 1.0}),
            ev.mass_from_dict({"sphere": 1.0}),
        ]
    )
    m, k = ev.combine_many(views)
    assert k == 1.0
    general = ev._combine_rows(views[:, None], "dempster")
    np.testing.assert_allclose(m, general[0][0], atol=FAST_TOL)
    assert_valid(m)


def test_fast_pair_strided_readonly_and_lists():
    rng = np.random.default_rng(7)
    a, b = random_mass(rng, p_zero=0.3), random_mass(rng, p_zero=0.3)
    expected = ev.combine(a, b)
    strided = np.stack([a, b, a], axis=1)  # columns: non-contiguous views
    frozen = b.copy()
    frozen.setflags(write=False)
    for m1, m2 in [(strided[:, 0], strided[:, 1]), (a, frozen), (a.tolist(), b.tolist())]:
        assert_same(ev.combine(m1, m2), expected)
    out, _ = ev.combine(a, b)
    out[:] = 0.0  # the result is the caller's own array
    assert_same(ev.combine(a, b), expected)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros(15), "last axis"),
        (np.r_[0.0, np.full(15, np.nan)], "NaN"),
        (np.r_[0.0, np.inf, np.zeros(14)], "NaN or inf"),
        (np.r_[0.0, -0.1, 1.1, np.zeros(13)], "negative"),
        (np.r_[0.5, 0.5, np.zeros(14)], "empty set"),
        (np.r_[0.0, 0.5, np.zeros(14)], "sum to 1"),
    ],
)
def test_fast_paths_validation_messages_name_the_argument(bad, match):
    good = ev.vacuous()
    with pytest.raises(ev.MassError, match=f"^m1 .*{match}|^m1 {match}"):
        ev.combine(bad, good)
    with pytest.raises(ev.MassError, match=f"^m2 .*{match}|^m2 {match}"):
        ev.combine(good, bad)
    with pytest.raises(ev.MassError, match=f"^masses .*{match}|^masses {match}"):
        ev.combine_many([good, bad] if bad.shape == (16,) else np.stack([bad, bad]))
    for f in (ev.belief, ev.plausibility, ev.decide, ev.pignistic, ev.singleton_beliefs):
        with pytest.raises(ev.MassError, match=match):
            f(bad)
    with pytest.raises(ev.MassError, match=match):
        ev.discount(bad, 0.5)


@pytest.mark.parametrize("alpha", [np.nan, -0.1, 1.5, np.float64(2.0)])
def test_fast_discount_rejects_bad_reliability(alpha):
    with pytest.raises(ev.MassError, match="reliability"):
        ev.discount(ev.vacuous(), alpha)


@pytest.mark.parametrize("seed", range(3))
def test_single_mass_functions_equal_batched(seed):
    rng = np.random.default_rng(seed)
    batch = np.stack([random_mass(rng, p_zero=0.5) for _ in range(20)])
    batch[3] = ev.vacuous()  # all tied
    batch[4] = ev.mass_from_dict({("sphere", "cone"): 0.5, "cone": 0.25, "sphere": 0.25})
    for f in (ev.belief, ev.plausibility, ev.pignistic, ev.singleton_beliefs):
        rows = np.stack([f(m) for m in batch])
        np.testing.assert_allclose(rows, f(batch), rtol=0, atol=FAST_TOL)
    assert [ev.decide(m) for m in batch] == ev.decide(batch).tolist()
    assert all(type(ev.decide(m)) is str for m in batch)
    alpha = rng.random(20)
    rows = np.stack([ev.discount(m, float(a)) for m, a in zip(batch, alpha, strict=True)])
    np.testing.assert_allclose(rows, ev.discount(batch, alpha), rtol=0, atol=FAST_TOL)

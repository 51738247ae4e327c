"""Tests of pipeline.associate: gating, one contact per leg, splitting, synthetic accuracy."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from pipeline.associate import (
    MAX_PER_LEG,
    AssociationError,
    associate,
    association_gate,
    candidate_graph,
    candidate_pairs,
    estimate_leg_offsets,
    is_valid_group,
    split_component,
)


def groups_of(labels: np.ndarray) -> set[frozenset[int]]:
    return {frozenset(np.flatnonzero(labels == k).tolist()) for k in np.unique(labels)}


def synthetic(rng, n_objects=300, n_legs=6, spacing_m=60.0, nav_sigma=1.5, det_sigma=0.5):
    """Objects on a jittered grid (never closer than ~spacing/2), seen by random legs."""
    side = int(np.ceil(np.sqrt(n_objects)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n_objects]
    obj = grid * spacing_m + rng.uniform(-spacing_m / 4, spacing_m / 4, size=(n_objects, 2))
    seen = rng.random((n_objects, n_legs)) < 0.7
    o, leg = np.nonzero(seen)
    nav = rng.normal(0, nav_sigma, size=(n_legs, 2))
    xy = obj[o] + nav[leg] + rng.normal(0, det_sigma, size=(len(o), 2))
    perm = rng.permutation(len(o))
    return xy[perm, 0], xy[perm, 1], np.array([f"L{i}" for i in leg[perm]]), o[perm]


def test_groups_views_of_one_object():
    x = [0.0, 0.8, -0.5, 100.0, 100.4]
    y = [0.0, 0.3, 0.6, 50.0, 49.2]
    legs = ["a", "b", "c", "a", "b"]
    labels = associate(x, y, legs, gate_m=5.0)
    assert labels.tolist() == [0, 0, 0, 1, 1]


def test_never_within_a_leg():
    labels = associate([0.0, 0.1, 0.2], [0.0, 0.0, 0.0], ["a", "a", "a"], gate_m=5.0)
    assert sorted(labels.tolist()) == [0, 1, 2]


def test_at_most_one_contact_per_leg_nearest_wins():
    # Leg b has two contacts near leg a's: the nearer one joins it.
    x = [0.0, 1.0, -3.0]
    y = [0.0, 0.0, 0.0]
    labels = associate(x, y, ["a", "b", "b"], gate_m=5.0)
    assert labels[0] == labels[1]
    assert labels[2] != labels[0]


def test_chain_is_split_by_complete_linkage():
    # A-B 4 m, B-C 4.5 m, A-C 8.5 m > gate: B pairs with its nearer neighbour A.
    x = [0.0, 4.0, 8.5]
    labels = associate(x, [0.0, 0.0, 0.0], ["a", "b", "c"], gate_m=6.0)
    assert groups_of(labels) == {frozenset({0, 1}), frozenset({2})}


def test_two_close_objects_seen_by_the_same_legs_are_separated():
    # Objects 5 m apart (gate 6 m), both seen by legs a, b, c with sub-metre error.
    rng = np.random.default_rng(1)
    obj = np.array([[0.0, 0.0], [5.0, 0.0]])
    o = np.repeat([0, 1], 3)
    legs = np.tile(["a", "b", "c"], 2)
    xy = obj[o] + rng.normal(0, 0.3, size=(6, 2))
    labels = associate(xy[:, 0], xy[:, 1], legs, gate_m=6.0)
    assert groups_of(labels) == {frozenset({0, 1, 2}), frozenset({3, 4, 5})}


@pytest.mark.parametrize("seed", range(4))
def test_accuracy_on_synthetic_truth(seed):
    rng = np.random.default_rng(seed)
    x, y, legs, truth = synthetic(rng)
    labels = associate(x, y, legs, gate_m=association_gate(nav_sigma_m=1.5, detection_sigma_m=0.5))
    # Every group: one contact per leg.
    for k in np.unique(labels):
        members = legs[labels == k]
        assert len(set(members)) == len(members)
    # Well-separated objects: grouping equals the truth exactly.
    assert groups_of(labels) == groups_of(truth)


def test_labels_contiguous_in_order_of_first_contact():
    rng = np.random.default_rng(7)
    x, y, legs, _ = synthetic(rng, n_objects=50)
    labels = associate(x, y, legs, gate_m=8.0)
    assert labels.min() == 0
    assert set(labels.tolist()) == set(range(labels.max() + 1))
    _, first = np.unique(labels, return_index=True)
    assert np.all(np.diff(first) > 0)


def test_permutation_invariant():
    rng = np.random.default_rng(8)
    x, y, legs, _ = synthetic(rng, n_objects=80)
    labels = associate(x, y, legs, gate_m=8.0)
    perm = rng.permutation(len(x))
    labels_p = associate(x[perm], y[perm], legs[perm], gate_m=8.0)
    back = np.empty_like(labels_p)
    back[perm] = labels_p
    assert groups_of(back) == groups_of(labels)


def test_candidate_graph_and_group_validity():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [50.0, 0.0]])
    codes = np.array([0, 1, 0, 1])
    graph = candidate_graph(xy, codes, 3.0)
    assert set(map(frozenset, graph.edges())) == {frozenset({0, 1}), frozenset({1, 2})}
    assert graph.edges[0, 1]["weight"] == pytest.approx(1.0)
    assert is_valid_group(graph, {0, 1})
    assert not is_valid_group(graph, {0, 1, 2})  # two contacts of leg 0


def test_empty_and_single():
    assert associate([], [], [], gate_m=5.0).shape == (0,)
    assert associate([1.0], [2.0], ["a"], gate_m=5.0).tolist() == [0]


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (([0.0, 1.0], [0.0], ["a", "b"]), {"gate_m": 5.0}, "one length"),
        (([0.0, np.nan], [0.0, 1.0], ["a", "b"]), {"gate_m": 5.0}, "NaN"),
        (([0.0, 1.0], [0.0, 1.0], ["a", "b"]), {"gate_m": 0.0}, "gate_m"),
        (([0.0, 1.0], [0.0, 1.0], ["a", "b"]), {"gate_m": np.inf}, "gate_m"),
    ],
)
def test_bad_input(args, kwargs, match):
    with pytest.raises(AssociationError, match=match):
        associate(*args, **kwargs)


def test_gate_formula_and_coverage():
    gate = association_gate(
        nav_sigma_m=1.0, detection_sigma_m=0.0, heading_sigma_deg=0.0, p_gate=0.95
    )
    assert gate == pytest.approx(np.sqrt(2) * np.sqrt(-2 * np.log(0.05)))
    # Monte Carlo: the share of same-object pairs within the gate is p_gate.
    rng = np.random.default_rng(0)
    sigma = np.hypot(1.5, 0.5)
    d = np.hypot(*(rng.normal(0, sigma, (2, 200_000)) - rng.normal(0, sigma, (2, 200_000))))
    for p in (0.9, 0.99):
        g = association_gate(
            nav_sigma_m=1.5, detection_sigma_m=0.5, heading_sigma_deg=0.0, p_gate=p
        )
        assert np.mean(d <= g) == pytest.approx(p, abs=0.003)
    with pytest.raises(AssociationError, match="p_gate"):
        association_gate(p_gate=1.0)
    with pytest.raises(AssociationError, match="nav_sigma_m"):
        association_gate(nav_sigma_m=-1.0)


def offset_scene(rng, n_isolated=40, n_pairs=12, n_legs=5, offset_m=1.5, sep_m=3.0):
    """Isolated objects plus close pairs sep_m apart; each leg has a constant offset."""
    grid = np.stack(np.meshgrid(np.arange(8), np.arange(7)), -1).reshape(-1, 2) * 80.0
    centres = grid[rng.permutation(len(grid))[: n_isolated + n_pairs]]
    angle = rng.uniform(0, 2 * np.pi, n_pairs)
    partners = centres[n_isolated:] + sep_m * np.column_stack([np.cos(angle), np.sin(angle)])
    obj = np.concatenate([centres, partners])
    offsets = rng.normal(0, offset_m, size=(n_legs, 2))
    offsets -= offsets.mean(axis=0)
    o, leg = np.nonzero(np.ones((len(obj), n_legs), dtype=bool))
    xy = obj[o] + offsets[leg] + rng.normal(0, 0.2, size=(len(o), 2))
    return xy, np.array([f"L{i}" for i in leg]), o, offsets


@pytest.mark.parametrize("seed", range(3))
def test_refine_removes_leg_offsets(seed):
    rng = np.random.default_rng(seed)
    xy, legs, truth, offsets = offset_scene(rng)
    gate = association_gate(nav_sigma_m=1.5, detection_sigma_m=0.2)  # 7.6 m > 3 m spacing
    plain = associate(xy[:, 0], xy[:, 1], legs, gate_m=gate, refine=False)
    refined = associate(xy[:, 0], xy[:, 1], legs, gate_m=gate)
    assert groups_of(refined) == groups_of(truth)
    assert groups_of(plain) != groups_of(truth)
    codes = np.unique(legs, return_inverse=True)[1]
    est, sigma, n_used = estimate_leg_offsets(xy, codes, truth)
    np.testing.assert_allclose(est, offsets, atol=0.15)
    assert 0.1 < sigma < 0.35
    assert n_used == len(xy)


def test_refine_needs_enough_groups():
    # Two views of one object: nothing to estimate offsets from; same as plain.
    x, y, legs = [0.0, 1.0], [0.0, 0.0], ["a", "b"]
    assert associate(x, y, legs, gate_m=5.0).tolist() == [0, 0]
    with pytest.raises(AssociationError, match="min_views"):
        associate(x, y, legs, gate_m=5.0, min_views=1)
    with pytest.raises(AssociationError, match="refine_p"):
        associate(x, y, legs, gate_m=5.0, refine_p=0.0)


def test_gate_refuses_absurd_error_terms():
    # 1e300 squared overflowed (OverflowError); every term is bounded, with a ValueError.
    for name in ("nav_sigma_m", "detection_sigma_m", "heading_sigma_deg", "max_range_m"):
        for value in (1e300, np.inf, np.nan, -1.0):
            with pytest.raises(AssociationError, match=f"{name} must be finite and in") as info:
                association_gate(**{name: value})
            assert isinstance(info.value, ValueError)
    with pytest.raises(AssociationError, match=r"in \[0, 1,000\] m, got 1e\+300"):
        association_gate(nav_sigma_m=1e300)
    with pytest.raises(AssociationError, match="p_gate"):
        association_gate(p_gate=np.nan)
    # The bounds themselves are accepted (the configuration's are within them).
    assert np.isfinite(association_gate(nav_sigma_m=1000.0, heading_sigma_deg=90.0))
    assert np.isfinite(association_gate(max_range_m=100_000.0, detection_sigma_m=1000.0))


def dense_cluster(n, *, n_legs=8, side_m=20.0, seed=0):
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0.0, side_m, (2, n))
    legs = np.array([f"L{i}" for i in range(n_legs)])[rng.integers(0, n_legs, n)]
    return x, y, legs


def test_dense_cluster_is_bounded_and_keeps_one_contact_per_leg():
    """3,000 contacts in 20 x 20 m, all within about one gate of each other: ~1.3
    million pairs within the gate, of which (above a budget of 100,000 pairs) each
    contact keeps its MAX_PER_LEG nearest per other leg (no timing: the benchmark
    times 10,000, above the default budget)."""
    x, y, legs = dense_cluster(3000)
    gate = association_gate()
    xy = np.column_stack([x, y])
    codes = np.unique(legs, return_inverse=True)[1]
    budget = 100_000
    assert len(candidate_pairs(xy, codes, gate, max_per_leg=None)[0]) > 10 * budget
    pairs, dist = candidate_pairs(xy, codes, gate, max_pairs=budget)
    assert len(pairs) <= len(x) * 7 * MAX_PER_LEG
    assert np.all(dist <= gate) and np.all(codes[pairs[:, 0]] != codes[pairs[:, 1]])
    assert np.all(pairs[:, 0] < pairs[:, 1])
    for refine in (False, True):
        labels = associate(x, y, legs, gate_m=gate, refine=refine, max_pairs=budget)
        assert labels.shape == (3000,)
        keys = set((pairs[:, 0] * len(x) + pairs[:, 1]).tolist())
        for k in np.unique(labels):
            members = np.flatnonzero(labels == k)
            assert len(set(legs[members])) == len(members)  # one contact per leg
            if not refine:  # a clique of the candidate pairs: within the gate
                assert all(a * len(x) + b in keys for a in members for b in members if a < b)
        # A bounded result, not one target per contact: most views are grouped.
        assert labels.max() + 1 < 0.5 * len(x)


def test_max_per_leg_changes_nothing_for_separate_objects():
    """On surveys of separate objects, some 2-9 m apart, no contact has more than
    MAX_PER_LEG contacts of one leg within the gate: the pairs and the labels are those
    of the uncapped gate."""
    from benchmarks.associate import synthetic_contacts

    for seed in range(3):
        x, y, legs, _ = synthetic_contacts(4000, rng=np.random.default_rng(seed))
        xy = np.column_stack([x, y])
        codes = np.unique(legs, return_inverse=True)[1]
        capped, d_capped = candidate_pairs(xy, codes, 8.6)
        full, d_full = candidate_pairs(xy, codes, 8.6, max_per_leg=None)
        np.testing.assert_array_equal(capped, full)
        np.testing.assert_array_equal(d_capped, d_full)
        for refine in (False, True):
            np.testing.assert_array_equal(
                associate(x, y, legs, gate_m=8.6, refine=refine),
                associate(x, y, legs, gate_m=8.6, refine=refine, max_per_leg=None),
            )


def test_capped_pairs_are_each_contacts_nearest_per_leg():
    # Legs a (0, 0.1, 0.2) and b (1.0, 1.1, 1.2) on a line, one nearest each: every a
    # keeps b0 (its nearest b), every b keeps a2; the other 4 of the 9 pairs are dropped.
    xy = np.column_stack([[0.0, 0.1, 0.2, 1.0, 1.1, 1.2], np.zeros(6)])
    codes = np.array([0, 0, 0, 1, 1, 1])
    pairs, dist = candidate_pairs(xy, codes, 5.0, max_per_leg=1, max_pairs=0)
    assert pairs.tolist() == [[0, 3], [1, 3], [2, 3], [2, 4], [2, 5]]
    np.testing.assert_allclose(dist, [1.0, 0.9, 0.8, 0.9, 1.0])
    assert len(candidate_pairs(xy, codes, 5.0, max_per_leg=3, max_pairs=0)[0]) == 9
    assert len(candidate_pairs(xy, codes, 5.0, max_per_leg=None)[0]) == 9
    # below the budget (15 pairs within the gate, one leg's included), every pair
    assert len(candidate_pairs(xy, codes, 5.0, max_per_leg=1, max_pairs=15)[0]) == 9
    assert len(candidate_pairs(xy, codes, 5.0, max_per_leg=1, max_pairs=14)[0]) == 5
    gated = candidate_pairs(xy, codes, 0.85, max_per_leg=1, max_pairs=0)[0]
    assert gated.tolist() == [[2, 3]]
    for bad in (0, 1.5, True, -2):
        with pytest.raises(AssociationError, match="max_per_leg"):
            candidate_pairs(xy, codes, 5.0, max_per_leg=bad)
        with pytest.raises(AssociationError, match="max_per_leg"):
            associate(xy[:, 0], xy[:, 1], codes, gate_m=5.0, max_per_leg=bad)


def test_split_component_partitions_into_valid_groups():
    x, y, legs = dense_cluster(300, n_legs=4, side_m=10.0, seed=2)
    xy = np.column_stack([x, y])
    codes = np.unique(legs, return_inverse=True)[1]
    graph = candidate_graph(xy, codes, 3.0)
    labels = associate(x, y, legs, gate_m=3.0, refine=False)
    groups = []
    for component in nx.connected_components(graph):
        parts = split_component(graph, component)
        assert set().union(*parts) == component
        assert sum(len(p) for p in parts) == len(component)
        assert all(is_valid_group(graph, p) for p in parts)
        groups += [frozenset(p) for p in parts]
    # The networkx function and the array kernel of associate agree.
    assert set(groups) == groups_of(labels)


def test_a_crowded_patch_of_a_small_survey_is_grouped_as_with_every_pair():
    """300 contacts in 10 x 10 m (a patch of false alarms): many contacts have more than
    MAX_PER_LEG of one leg within the gate, but the survey's pairs are far below
    MAX_PAIRS, so every pair is kept and the grouping is exact."""
    x, y, legs = dense_cluster(300, n_legs=4, side_m=10.0, seed=1)
    for refine in (False, True):
        np.testing.assert_array_equal(
            associate(x, y, legs, gate_m=8.0, refine=refine),
            associate(x, y, legs, gate_m=8.0, refine=refine, max_per_leg=None),
        )

"""Association of contacts across legs: which views are the same seabed object.

Contacts are points in the survey's projected CRS (metres). Two contacts are a
*candidate pair* when they come from different legs and lie within the gate of
each other, and one of them is among the ``max_per_leg`` nearest contacts of the
other's leg to it (KD-tree gating, :func:`candidate_pairs`); the candidates form
an undirected graph whose edge weight is the distance (:func:`candidate_graph` as
a :mod:`networkx` graph; :func:`associate` keeps it as arrays: components with
``scipy.sparse.csgraph``, splits by a union-find over the sorted edges). Each
connected component is a group unless it holds two contacts of one leg or is not
a clique (a chain of objects closer together than the gate); such a component is
*split* by greedy agglomeration on the distances (nearest pairs first, merging two
partial groups only when their legs are disjoint and every cross pair is a
candidate pair, i.e. complete linkage within the gate). Every group therefore has
at most one contact per leg and a diameter within the gate.

Dense clusters. The candidate pairs of n contacts packed within one gate number
~n^2 / 2 (10,000 contacts in 20 x 20 m: 15 million pairs, 158 s and 7 GB at
commit 0df65a2, mostly the networkx graph and the Python sort of its edges).
The pairs are therefore counted first, without being made
(``cKDTree.count_neighbors``); up to ``max_pairs`` (:data:`MAX_PAIRS`) every pair is
kept, and the grouping is exactly that of all pairs. Above it each contact
brings at most ``max_per_leg`` pairs per other leg, its nearest views of that
leg, so E <= n (L - 1) max_per_leg for L legs whatever the density. The grouping
then changes only where a contact has more than ``max_per_leg`` contacts of one
other leg within the gate (a pair is dropped only when neither contact is among
the other's ``max_per_leg`` nearest of its leg): this happens in real surveys
too, where false alarms crowd a patch of seabed (the built-in demo survey has
contacts with 18 of one other leg within its 7.9 m gate), hence the count. In
such a cluster the greedy split, which pairs nearest views first, would only
reach a farther view of a leg after the nearer ones had been taken by other
groups; there such views stay apart, so targets are smaller (more of them),
each still one contact per leg within the gate.

Complexity, for n contacts of L legs and E candidate pairs: one KD-tree per leg,
O(n log n) to build; a vectorised bounding-box test per leg, O(n L); the gating
queries O(n' (log n + max_per_leg)) for the n' <= n (L - 1) contacts inside the
bounding box (grown by the gate) of another leg;
the components O(n + E); the split O(E_c log E_c + E_c s^2) over the E_c edges of
the over-merged components, groups of at most s (<= L) contacts. Memory O(n + E).
So association is O(n log n) for a fixed number of legs, at any contact density.
"""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from mlo.errors import MLOError

__all__ = [
    "MAX_PER_LEG",
    "AssociationError",
    "associate",
    "association_gate",
    "candidate_graph",
    "candidate_pairs",
    "estimate_leg_offsets",
    "is_valid_group",
    "split_component",
]

#: Default ``max_per_leg`` of :func:`candidate_pairs`: the nearest contacts of each
#: other leg a contact is paired with, once the survey's pairs within the gate
#: exceed :data:`MAX_PAIRS`.
MAX_PER_LEG: int = 8

#: Candidate pairs within the gate above which :func:`candidate_pairs` caps them
#: (``max_per_leg``): every pair is kept below it, so the grouping of any survey
#: of that size is exactly that of all pairs (a survey's pairs number a few per
#: contact; 2 million pairs hold about 100 MB through the grouping). They are
#: counted without being made (``cKDTree.count_neighbors``).
MAX_PAIRS: int = 2_000_000

#: Largest accepted value of each error term of :func:`association_gate` (and its
#: unit): beyond these the model is not a sonar survey's (and squares overflow).
_GATE_TERM_MAX: dict[str, tuple[float, str]] = {
    "nav_sigma_m": (1_000.0, "m"),
    "detection_sigma_m": (1_000.0, "m"),
    "heading_sigma_deg": (90.0, "deg"),
    "max_range_m": (100_000.0, "m"),
}


class AssociationError(MLOError, ValueError):
    """Bad input to association (mismatched lengths, NaN positions, bad gate)."""


def association_gate(
    *,
    nav_sigma_m: float = 1.5,
    detection_sigma_m: float = 0.5,
    heading_sigma_deg: float = 0.5,
    max_range_m: float = 50.0,
    p_gate: float = 0.997,
) -> float:
    """Gating distance (m) for pairing two views of one object from different legs.

    Each view's position error is modelled as isotropic Gaussian with per-axis
    standard deviation ``sigma`` where

        sigma^2 = nav_sigma^2 + detection_sigma^2 + (max_range * heading_sigma)^2

    (navigation fix error of the leg; detection/extraction error of the
    contact's position, the highlight-shadow boundary, a few tenths of a metre
    (:func:`mlo.extract.object_column`); the across-track lever arm of a
    heading error at the farthest range, conservatively counted on both axes).
    The difference of two independent views is then isotropic Gaussian with
    per-axis ``sqrt(2) * sigma``, whose length is Rayleigh distributed; the gate
    is its ``p_gate`` quantile, ``sqrt(2) * sigma * sqrt(-2 ln(1 - p_gate))``.

    Parameters
    ----------
    nav_sigma_m : float, default 1.5
        Per-axis navigation error of a leg, metres, in [0, 1,000].
    detection_sigma_m : float, default 0.5
        Per-axis error of a contact's position within its image, metres, in
        [0, 1,000].
    heading_sigma_deg : float, default 0.5
        Heading error, degrees, in [0, 90].
    max_range_m : float, default 50
        Largest ground range of a contact, metres, in [0, 100,000].
    p_gate : float, default 0.997
        Probability that two views of one object fall within the gate, in (0, 1).

    Returns
    -------
    float
        The gate, metres. With the defaults about 7.9 m.

    Raises
    ------
    AssociationError
        A term not finite, negative or above its bound (a ``ValueError``, never an
        ``OverflowError``); ``p_gate`` outside (0, 1); every term zero.
    """
    values = {
        "nav_sigma_m": nav_sigma_m,
        "detection_sigma_m": detection_sigma_m,
        "heading_sigma_deg": heading_sigma_deg,
        "max_range_m": max_range_m,
    }
    for name, value in values.items():
        upper, unit = _GATE_TERM_MAX[name]
        if not (np.isfinite(value) and 0 <= value <= upper):
            msg = f"{name} must be finite and in [0, {upper:,g}] {unit}, got {value!r}"
            raise AssociationError(msg)
    if not (np.isfinite(p_gate) and 0.0 < p_gate < 1.0):
        msg = f"p_gate must be in (0, 1), got {p_gate!r}"
        raise AssociationError(msg)
    lever = float(max_range_m) * np.deg2rad(float(heading_sigma_deg))
    sigma = np.sqrt(float(nav_sigma_m) ** 2 + float(detection_sigma_m) ** 2 + lever**2)
    gate = np.sqrt(2.0) * sigma * np.sqrt(-2.0 * np.log1p(-float(p_gate)))
    if gate <= 0:
        msg = "association_gate: every error term is zero, the gate would be 0 m"
        raise AssociationError(msg)
    return float(gate)


def _validate(x: Any, y: Any, leg: Any, gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    legs = np.asarray(leg)
    if not (xa.ndim == ya.ndim == legs.ndim == 1 and len(xa) == len(ya) == len(legs)):
        msg = (
            "x, y and leg must be 1-D of one length, got shapes "
            f"{xa.shape}, {ya.shape}, {legs.shape}"
        )
        raise AssociationError(msg)
    xy = np.column_stack([xa, ya])
    if not np.all(np.isfinite(xy)):
        bad = np.flatnonzero(~np.all(np.isfinite(xy), axis=1))
        msg = f"{bad.size} contacts have NaN/inf positions (first indices {bad[:5].tolist()})"
        raise AssociationError(msg)
    if not (np.isfinite(gate_m) and gate_m > 0):
        msg = f"gate_m must be a positive distance in metres, got {gate_m!r}"
        raise AssociationError(msg)
    _, leg_codes = np.unique(legs.astype(str), return_inverse=True)
    return xy, leg_codes.ravel()


def _check_max_per_leg(max_per_leg: int | None) -> int | None:
    if max_per_leg is None:
        return None
    if isinstance(max_per_leg, bool) or int(max_per_leg) != max_per_leg or max_per_leg < 1:
        msg = f"max_per_leg must be an integer >= 1 or None, got {max_per_leg!r}"
        raise AssociationError(msg)
    return int(max_per_leg)


def _nearest_per_leg_keys(
    xy: np.ndarray, leg_codes: np.ndarray, gate_m: float, max_per_leg: int
) -> np.ndarray:
    """Sorted unique keys ``i * n + j`` (i < j) of the capped candidate pairs."""
    n = len(xy)
    order = np.argsort(leg_codes, kind="stable")
    bounds = np.searchsorted(leg_codes[order], np.arange(int(leg_codes.max()) + 2))
    # The tree is asked for neighbours a hair beyond the gate; the exact test is the
    # distance recomputed by the caller, as for the uncapped pairs.
    reach = gate_m * (1.0 + 1e-9)
    keys = []
    for leg in range(len(bounds) - 1):
        members = order[bounds[leg] : bounds[leg + 1]]
        if members.size == 0:
            continue
        own = xy[members]
        low = own.min(axis=0) - reach
        high = own.max(axis=0) + reach
        near = (leg_codes != leg) & np.all((xy >= low) & (xy <= high), axis=1)
        queries = np.flatnonzero(near)
        if queries.size == 0:
            continue
        k = min(max_per_leg, members.size)
        dist, nearest = cKDTree(own).query(
            xy[queries], k=list(range(1, k + 1)), distance_upper_bound=reach
        )
        hit = np.isfinite(dist)
        i = np.broadcast_to(queries[:, None], hit.shape)[hit]
        j = members[nearest[hit]]
        keys.append(np.minimum(i, j).astype(np.int64) * n + np.maximum(i, j))
    if not keys:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate(keys))


def candidate_pairs(
    xy: np.ndarray,
    leg_codes: np.ndarray,
    gate_m: float,
    *,
    max_per_leg: int | None = MAX_PER_LEG,
    max_pairs: int = MAX_PAIRS,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs: contacts of different legs within ``gate_m`` of each other.

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
        Projected positions, metres.
    leg_codes : ndarray of int, shape (n,)
        Leg of each contact.
    gate_m : float
    max_per_leg : int or None, default :data:`MAX_PER_LEG`
        When the pairs within the gate number more than ``max_pairs``, a pair is
        kept only when one of its contacts is among the ``max_per_leg`` nearest
        contacts of the other's leg to it (so each contact brings at most
        ``max_per_leg`` pairs per other leg); None keeps every pair within the
        gate whatever their number (~n^2 / 2 for n contacts within one gate).
    max_pairs : int, default :data:`MAX_PAIRS`
        Every pair is kept up to this many (pairs of one leg included in the count).

    Returns
    -------
    pairs : ndarray of int, shape (E, 2)
        ``i < j`` index pairs, never within a leg, in lexicographic order.
    dist : ndarray, shape (E,)
        Their distances, metres, each ``<= gate_m``.

    Notes
    -----
    Below ``max_pairs`` (or with ``max_per_leg=None``): ``cKDTree.query_pairs``,
    O(n log n + E). Above it: one KD-tree per leg, queried for the k nearest
    within the gate by the contacts of other legs inside its bounding box grown
    by the gate, O(n log n + n (L - 1) max_per_leg) time and memory at most for L
    legs. The pairs are counted by a dual-tree traversal, in memory O(n).
    """
    max_per_leg = _check_max_per_leg(max_per_leg)
    n = len(xy)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp), np.zeros(0)
    tree = cKDTree(xy)
    if max_per_leg is not None:
        # ordered pairs within the gate, each contact with itself included
        n_pairs = (int(tree.count_neighbors(tree, gate_m)) - n) // 2
        if n_pairs <= max_pairs:
            max_per_leg = None
    if max_per_leg is None:
        pairs = tree.query_pairs(gate_m, output_type="ndarray")
        pairs = pairs[leg_codes[pairs[:, 0]] != leg_codes[pairs[:, 1]]]
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    else:
        keys = _nearest_per_leg_keys(xy, leg_codes, gate_m, max_per_leg)
        pairs = np.column_stack([keys // n, keys % n]).astype(np.intp)
    dist = np.hypot(*(xy[pairs[:, 0]] - xy[pairs[:, 1]]).T)
    if max_per_leg is not None:
        inside = dist <= gate_m
        pairs, dist = pairs[inside], dist[inside]
    return pairs, dist


def _graph(
    pairs: np.ndarray, dist: np.ndarray, leg_codes: np.ndarray, nodes: np.ndarray
) -> nx.Graph:
    graph = nx.Graph()
    graph.add_nodes_from((int(v), {"leg": int(leg_codes[v])}) for v in nodes)
    graph.add_weighted_edges_from(
        zip(pairs[:, 0].tolist(), pairs[:, 1].tolist(), dist.tolist(), strict=True)
    )
    return graph


def candidate_graph(
    xy: np.ndarray,
    leg_codes: np.ndarray,
    gate_m: float,
    *,
    max_per_leg: int | None = MAX_PER_LEG,
) -> nx.Graph:
    """The candidate pairs (:func:`candidate_pairs`) as a :mod:`networkx` graph.

    Returns
    -------
    networkx.Graph
        Nodes ``0 .. n-1`` (attribute ``leg``), edges with attribute ``weight``
        (distance, m). Never an edge within a leg.
    """
    pairs, dist = candidate_pairs(xy, leg_codes, gate_m, max_per_leg=max_per_leg)
    return _graph(pairs, dist, leg_codes, np.arange(len(xy)))


def is_valid_group(graph: nx.Graph, nodes: set[int] | list[int]) -> bool:
    """True when ``nodes`` has at most one contact per leg and is a clique of ``graph``.

    O(k^2) for k nodes (a clique test by edge count: the graph has no self-loops).
    """
    nodes = set(nodes)
    k = len(nodes)
    legs = {graph.nodes[v]["leg"] for v in nodes}
    if len(legs) != k:
        return False
    # Direct adjacency access: networkx subgraph views are slow for many small groups.
    adj = graph.adj
    return all(len(adj[v].keys() & nodes) == k - 1 for v in nodes)


def _split_edges(
    pairs: np.ndarray, dist: np.ndarray, leg_codes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The greedy complete-linkage split of :func:`split_component`, on arrays.

    Parameters
    ----------
    pairs : ndarray of int, shape (E, 2)
        Edges ``i < j`` between nodes ``0 .. n-1``; dist their lengths.
    leg_codes : ndarray of int, shape (n,)

    Returns
    -------
    nodes, roots : ndarray of int
        Every node touched by an edge and the root of its group (a node of the
        group); nodes without edges are groups of their own.

    Notes
    -----
    Edges in increasing distance (ties by ``i``, then ``j``); a union-find with
    each group's member list and its legs as a bit set (a Python int), and the
    edges in a set of keys ``i * n + j`` for the cross-pair test. O(E log E) for
    the sort and O(E s^2) for the tests, groups of at most s contacts.
    """
    if len(pairs) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    n = int(max(int(pairs.max()) + 1, len(leg_codes)))
    order = np.lexsort((pairs[:, 1], pairs[:, 0], dist))
    us = pairs[order, 0].tolist()
    vs = pairs[order, 1].tolist()
    keys = pairs[:, 0].astype(np.int64) * n + pairs[:, 1]
    edges = set(keys.tolist())
    nodes = np.unique(pairs)
    root = {v: v for v in nodes.tolist()}
    members = {v: [v] for v in root}
    legs = {v: 1 << int(leg_codes[v]) for v in root}

    def find(v: int) -> int:
        while root[v] != v:
            root[v] = root[root[v]]
            v = root[v]
        return v

    for u, v in zip(us, vs, strict=True):
        ru, rv = find(u), find(v)
        if ru == rv or legs[ru] & legs[rv]:
            continue
        if not all(
            (a * n + b if a < b else b * n + a) in edges for a in members[ru] for b in members[rv]
        ):
            continue
        if len(members[ru]) < len(members[rv]):
            ru, rv = rv, ru
        root[rv] = ru
        members[ru].extend(members.pop(rv))
        legs[ru] |= legs.pop(rv)
    return nodes, np.array([find(v) for v in nodes.tolist()], dtype=np.int64)


def split_component(graph: nx.Graph, nodes: set[int]) -> list[set[int]]:
    """Split a component into groups with one contact per leg, nearest pairs first.

    Greedy agglomeration: edges in increasing distance; two partial groups are
    merged when their leg sets are disjoint and every cross pair is an edge
    (complete linkage within the gate). The result is a partition of ``nodes``
    into valid groups (see :func:`is_valid_group`).

    Complexity: O(E log E + E s^2) for E edges in the component and groups of
    at most s contacts (the kernel :func:`associate` runs on arrays).
    """
    index = sorted(nodes)
    local = {v: i for i, v in enumerate(index)}
    legs = [graph.nodes[v]["leg"] for v in index]
    _, leg_codes = np.unique(np.asarray(legs, dtype=str), return_inverse=True)
    edges = [
        (local[u], local[v], d["weight"])
        for u in index
        for v, d in graph.adj[u].items()
        if v in local and local[u] < local[v]
    ]
    pairs = np.array([(u, v) for u, v, _ in edges], dtype=np.int64).reshape(-1, 2)
    dist = np.array([w for _, _, w in edges], dtype=np.float64)
    touched, roots = _split_edges(pairs, dist, leg_codes.ravel())
    groups: dict[int, set[int]] = {}
    for v, r in zip(touched.tolist(), roots.tolist(), strict=True):
        groups.setdefault(r, set()).add(index[v])
    alone = set(range(len(index))) - set(touched.tolist())
    return list(groups.values()) + [{index[v]} for v in sorted(alone)]


def _group(
    xy: np.ndarray,
    leg_codes: np.ndarray,
    gate_m: float,
    max_per_leg: int | None,
    max_pairs: int = MAX_PAIRS,
) -> np.ndarray:
    """Labels from the candidate pairs' (split) components, numbered by first contact.

    Components and their validity (one contact per leg, a clique) are found for
    all contacts at once with ``scipy.sparse.csgraph`` and ``np.bincount``; the
    edges of the over-merged components are split together by :func:`_split_edges`
    (components do not interact).
    """
    n = len(xy)
    pairs, dist = candidate_pairs(
        xy, leg_codes, gate_m, max_per_leg=max_per_leg, max_pairs=max_pairs
    )
    adjacency = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(adjacency, directed=False)
    sizes = np.bincount(comp, minlength=n_comp)
    n_edges = np.bincount(comp[pairs[:, 0]], minlength=n_comp)
    n_legs = int(leg_codes.max()) + 1
    comp_leg = np.unique(comp.astype(np.int64) * n_legs + leg_codes)
    distinct_legs = np.bincount(comp_leg // n_legs, minlength=n_comp)
    valid = (distinct_legs == sizes) & (n_edges == sizes * (sizes - 1) // 2)
    labels = comp.astype(np.int64)
    bad_edges = ~valid[comp[pairs[:, 0]]]
    if np.any(bad_edges):
        nodes, roots = _split_edges(pairs[bad_edges], dist[bad_edges], leg_codes)
        # Every node of an over-merged component has an edge: each gets a label past
        # the components', that of its group's root.
        labels[nodes] = n_comp + roots
    # Renumber 0..k-1 in order of each group's first contact.
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inverse.ravel()]


def estimate_leg_offsets(
    xy: np.ndarray,
    leg_codes: np.ndarray,
    labels: np.ndarray,
    *,
    min_views: int = 3,
    n_iter: int = 5,
) -> tuple[np.ndarray, float, int]:
    """Per-leg navigation offsets from associated groups, and the residual scatter.

    Model: view position = object position + offset of its leg + noise. Using
    the groups with at least ``min_views`` views, alternate between object
    positions (group means of offset-corrected views) and leg offsets (median
    residual of each leg's views), with the offsets' count-weighted mean fixed
    at 0 (only relative offsets are observable). Legs with fewer than 3 views in
    such groups keep offset 0.

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
    leg_codes : ndarray of int, shape (n,)
    labels : ndarray of int, shape (n,)
        A first association.
    min_views : int, default 3
    n_iter : int, default 5

    Returns
    -------
    offsets : ndarray, shape (n_legs, 2)
        Estimated offset of each leg code, metres (subtract from the positions).
    sigma_m : float
        Robust per-axis residual standard deviation after the correction
        (1.4826 MAD, corrected for the group mean's share of each residual);
        NaN when no group qualifies.
    n_used : int
        Views in the qualifying groups.

    Notes
    -----
    O(n_iter * n) with ``np.bincount`` group sums; the per-leg median is
    O(n log n).
    """
    n_legs = int(leg_codes.max()) + 1 if len(leg_codes) else 0
    offsets = np.zeros((n_legs, 2))
    sizes = np.bincount(labels)
    use = sizes[labels] >= min_views
    if not np.any(use):
        return offsets, float("nan"), 0
    g = labels[use]
    lc = leg_codes[use]
    p = xy[use]
    counts = np.bincount(lc, minlength=n_legs)
    estimable = counts >= 3
    if not np.any(estimable):
        return offsets, float("nan"), 0
    n_groups = len(sizes)

    def centres(points: np.ndarray) -> np.ndarray:
        sums = [np.bincount(g, weights=points[:, k], minlength=n_groups) for k in range(2)]
        return np.column_stack(sums) / np.maximum(sizes, 1)[:, None]

    weights = counts * estimable
    for _ in range(n_iter):
        resid = p - centres(p - offsets[lc])[g]
        new = np.zeros_like(offsets)
        for leg in np.flatnonzero(estimable):
            new[leg] = np.median(resid[lc == leg], axis=0)
        new[estimable] -= np.average(new[estimable], axis=0, weights=weights[estimable])
        offsets = new
    corrected = p - offsets[lc]
    final = corrected - centres(corrected)[g]
    k = sizes[g].astype(np.float64)
    scaled = final / np.sqrt(1.0 - 1.0 / k)[:, None]
    mad = np.median(np.abs(scaled - np.median(scaled, axis=0)), axis=0)
    sigma = float(1.4826 * np.sqrt(np.mean(mad**2)))
    return offsets, sigma, int(use.sum())


def associate(
    x: Any,
    y: Any,
    leg: Any,
    *,
    gate_m: float,
    refine: bool = True,
    refine_p: float = 0.9999,
    min_views: int = 3,
    max_rounds: int = 3,
    max_per_leg: int | None = MAX_PER_LEG,
    max_pairs: int = MAX_PAIRS,
) -> np.ndarray:
    """Target label of every contact.

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Projected positions of the contacts (e.g. UTM easting, northing), metres.
    leg : array_like of str, shape (n,)
        Leg id of each contact.
    gate_m : float
        Largest distance between two views of one object, metres (see
        :func:`association_gate`).
    refine : bool, default True
        After a first association, estimate a constant navigation offset per
        leg (:func:`estimate_leg_offsets`), subtract it, and associate again
        with the gate the residual scatter calls for (the Rayleigh
        quantile of the offset-corrected residuals, never wider than
        ``gate_m``). This separates objects closer together than the
        navigation error allows otherwise. It needs at least ``3 * min_views``
        views in groups of ``min_views`` or more (else the first association is
        returned as it is). On the synthetic benchmark (``python -m benchmarks
        associate``, 100,000 contacts) it raises the pair precision from 0.944 to
        0.984 and the pair recall from 0.932 to 0.981.
    refine_p : float, default 0.9999
        Probability that *all* pairs of one object's views fall within the
        refined gate, in (0, 1). Groups are complete-linkage, so with up to k
        views (k = the largest first-pass group) the per-pair coverage is
        ``1 - (1 - refine_p) / (k (k - 1) / 2)``.
    min_views : int, default 3
        Smallest group used to estimate the offsets.
    max_rounds : int, default 3
        Refinement rounds (offsets re-estimated from the previous round's
        groups); stops early when the labels no longer change.
    max_per_leg : int or None, default :data:`MAX_PER_LEG`
        Where the pairs within the gate number more than ``max_pairs``, each
        contact is paired with at most its ``max_per_leg`` nearest contacts of
        each other leg within the gate (:func:`candidate_pairs`), which bounds the
        work and memory in clusters denser than the gate (see the module
        docstring); None pairs every two contacts within the gate.
    max_pairs : int, default :data:`MAX_PAIRS`
        Below this many pairs within the gate, every pair is kept.

    Returns
    -------
    ndarray of int64, shape (n,)
        Labels ``0 .. n_targets - 1``, numbered in order of each group's first
        contact. Contacts with one label come from distinct legs and lie within
        ``gate_m`` of each other.

    Raises
    ------
    AssociationError
        Mismatched lengths, NaN positions, a non-positive gate or bad options.

    Notes
    -----
    O(n log n) for a fixed number of legs at any contact density, memory O(n L
    max_per_leg) for L legs (see the module docstring; 10,000 contacts of 8 legs in
    20 x 20 m take 4.5 s and 44 MiB more than the process held before, where every
    pair within the gate took 158 s and 7 GB); the refinement runs the association
    up to ``max_rounds + 1`` times.
    """
    xy, leg_codes = _validate(x, y, leg, gate_m)
    max_per_leg = _check_max_per_leg(max_per_leg)
    if not 0.0 < refine_p < 1.0:
        msg = f"refine_p must be in (0, 1), got {refine_p!r}"
        raise AssociationError(msg)
    if int(max_rounds) < 1:
        msg = f"max_rounds must be >= 1, got {max_rounds!r}"
        raise AssociationError(msg)
    if int(min_views) < 2:
        msg = f"min_views must be >= 2, got {min_views!r}"
        raise AssociationError(msg)
    if len(xy) == 0:
        return np.zeros(0, dtype=np.int64)
    labels = _group(xy, leg_codes, gate_m, max_per_leg, max_pairs)
    if not refine:
        return labels
    total = np.zeros((int(leg_codes.max()) + 1, 2))
    for _ in range(max_rounds):
        corrected = xy - total[leg_codes]
        offsets, sigma, n_used = estimate_leg_offsets(
            corrected, leg_codes, labels, min_views=min_views
        )
        if not (np.isfinite(sigma) and sigma > 0) or n_used < 3 * min_views:
            break
        total = total + offsets
        k = int(np.bincount(labels).max())
        tail = (1.0 - refine_p) / max(k * (k - 1) / 2, 1.0)
        gate = min(gate_m, np.sqrt(2.0) * sigma * np.sqrt(-2.0 * np.log(tail)))
        new = _group(xy - total[leg_codes], leg_codes, gate, max_per_leg, max_pairs)
        converged = np.array_equal(new, labels)
        labels = new
        if converged:
            break
    return labels

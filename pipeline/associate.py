"""Association of contacts across legs: which views are the same seabed object.

Contacts are points in the survey's projected CRS (metres). Two contacts are a
*candidate pair* when they come from different legs and lie within the gate of
each other; the candidates form an undirected :mod:`networkx` graph whose edge
weight is the distance. Each connected component is a group unless it holds two
contacts of one leg or is not a clique (a chain of objects closer together than
the gate); such a component is *split* by greedy agglomeration on the distances
(nearest pairs first, merging two partial groups only when their legs are
disjoint and every cross pair is a candidate pair, i.e. complete linkage within
the gate). Every group therefore has at most one contact per leg and a diameter
within the gate.

Complexity, for n contacts and E candidate pairs: the KD-tree build is
O(n log n), the gating query O(n log n + E), the graph and its components
O(n + E), the split O(E_c log E_c + E_c s^2) per over-merged component with E_c
edges and groups of at most s (the number of legs) contacts. For a survey with
bounded contact density E = O(n), so association is O(n log n) overall, not
O(n^2).
"""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from mlo.errors import MLOError

__all__ = [
    "AssociationError",
    "associate",
    "association_gate",
    "candidate_graph",
    "is_valid_group",
    "split_component",
]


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
    highlight centroid, about a pixel or two; the across-track lever arm of a
    heading error at the farthest range, conservatively counted on both axes).
    The difference of two independent views is then isotropic Gaussian with
    per-axis ``sqrt(2) * sigma``, whose length is Rayleigh distributed; the gate
    is its ``p_gate`` quantile, ``sqrt(2) * sigma * sqrt(-2 ln(1 - p_gate))``.

    Parameters
    ----------
    nav_sigma_m : float, default 1.5
        Per-axis navigation error of a leg, metres.
    detection_sigma_m : float, default 0.5
        Per-axis error of a contact's position within its image, metres.
    heading_sigma_deg : float, default 0.5
        Heading error, degrees.
    max_range_m : float, default 50
        Largest ground range of a contact, metres.
    p_gate : float, default 0.997
        Probability that two views of one object fall within the gate, in (0, 1).

    Returns
    -------
    float
        The gate, metres. With the defaults about 7.9 m.
    """
    values = {
        "nav_sigma_m": nav_sigma_m,
        "detection_sigma_m": detection_sigma_m,
        "heading_sigma_deg": heading_sigma_deg,
        "max_range_m": max_range_m,
    }
    for name, value in values.items():
        if not (np.isfinite(value) and value >= 0):
            msg = f"{name} must be finite and >= 0, got {value!r}"
            raise AssociationError(msg)
    if not 0.0 < p_gate < 1.0:
        msg = f"p_gate must be in (0, 1), got {p_gate!r}"
        raise AssociationError(msg)
    lever = max_range_m * np.deg2rad(heading_sigma_deg)
    sigma = np.sqrt(nav_sigma_m**2 + detection_sigma_m**2 + lever**2)
    gate = np.sqrt(2.0) * sigma * np.sqrt(-2.0 * np.log1p(-p_gate))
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


def candidate_graph(xy: np.ndarray, leg_codes: np.ndarray, gate_m: float) -> nx.Graph:
    """Graph of candidate pairs: contacts of different legs within ``gate_m``.

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
        Projected positions, metres.
    leg_codes : ndarray of int, shape (n,)
        Leg of each contact.
    gate_m : float

    Returns
    -------
    networkx.Graph
        Nodes ``0 .. n-1`` (attribute ``leg``), edges with attribute ``weight``
        (distance, m). Never an edge within a leg.

    Notes
    -----
    ``cKDTree.query_pairs``: O(n log n + E).
    """
    tree = cKDTree(xy)
    pairs = tree.query_pairs(gate_m, output_type="ndarray")
    pairs = pairs[leg_codes[pairs[:, 0]] != leg_codes[pairs[:, 1]]]
    dist = np.hypot(*(xy[pairs[:, 0]] - xy[pairs[:, 1]]).T)
    graph = nx.Graph()
    graph.add_nodes_from(range(len(xy)))
    nx.set_node_attributes(graph, dict(enumerate(leg_codes.tolist())), "leg")
    graph.add_weighted_edges_from(
        zip(pairs[:, 0].tolist(), pairs[:, 1].tolist(), dist.tolist(), strict=True)
    )
    return graph


def is_valid_group(graph: nx.Graph, nodes: set[int] | list[int]) -> bool:
    """True when ``nodes`` has at most one contact per leg and is a clique of ``graph``.

    O(k^2) for k nodes (a clique test by edge count: the graph has no self-loops).
    """
    nodes = list(nodes)
    k = len(nodes)
    legs = [graph.nodes[v]["leg"] for v in nodes]
    if len(set(legs)) != k:
        return False
    return graph.subgraph(nodes).number_of_edges() == k * (k - 1) // 2


def split_component(graph: nx.Graph, nodes: set[int]) -> list[set[int]]:
    """Split a component into groups with one contact per leg, nearest pairs first.

    Greedy agglomeration: edges in increasing distance; two partial groups are
    merged when their leg sets are disjoint and every cross pair is an edge
    (complete linkage within the gate). The result is a partition of ``nodes``
    into valid groups (see :func:`is_valid_group`).

    Complexity: O(E log E + E s^2) for E edges in the component and groups of
    at most s contacts.
    """
    sub = graph.subgraph(nodes)
    root = {v: v for v in nodes}
    members = {v: [v] for v in nodes}
    legs = {v: {graph.nodes[v]["leg"]} for v in nodes}

    def find(v: int) -> int:
        while root[v] != v:
            root[v] = root[root[v]]
            v = root[v]
        return v

    for u, v, _ in sorted(sub.edges(data="weight"), key=lambda e: e[2]):
        ru, rv = find(u), find(v)
        if ru == rv or legs[ru] & legs[rv]:
            continue
        if not all(sub.has_edge(a, b) for a in members[ru] for b in members[rv]):
            continue
        if len(members[ru]) < len(members[rv]):
            ru, rv = rv, ru
        root[rv] = ru
        members[ru].extend(members.pop(rv))
        legs[ru] |= legs.pop(rv)
    return [set(group) for group in members.values()]


def associate(x: Any, y: Any, leg: Any, *, gate_m: float) -> np.ndarray:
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

    Returns
    -------
    ndarray of int64, shape (n,)
        Labels ``0 .. n_targets - 1``, numbered in order of each group's first
        contact. Contacts with one label come from distinct legs and lie within
        ``gate_m`` of each other.

    Raises
    ------
    AssociationError
        Mismatched lengths, NaN positions or a non-positive gate.

    Notes
    -----
    O(n log n) for bounded contact density (see the module docstring).
    """
    xy, leg_codes = _validate(x, y, leg, gate_m)
    labels = np.full(len(xy), -1, dtype=np.int64)
    if len(xy) == 0:
        return labels
    graph = candidate_graph(xy, leg_codes, gate_m)
    groups: list[set[int]] = []
    for component in nx.connected_components(graph):
        if len(component) == 1 or is_valid_group(graph, component):
            groups.append(component)
        else:
            groups.extend(split_component(graph, component))
    groups.sort(key=min)
    for label, group in enumerate(groups):
        labels[list(group)] = label
    return labels

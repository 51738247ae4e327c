"""Association of synthetic contacts: time and grouping accuracy at 10k, 30k, 100k contacts.

Synthetic truth: objects scattered at constant density (so the work per contact
is the same at every size), 15 % of them placed 2-9 m from another object (the
hard cases that force component splitting), each seen by each of 8 legs with
probability 0.65; every leg has its own constant navigation offset (per-axis
sigma 1.5 m) plus a slowly varying drift (0.7 m rms) and every view a detection
jitter (per-axis sigma 0.5 m), as in the simulator's default navigation error.
The gate comes from :func:`pipeline.associate.association_gate` with those
sigmas. Each size is associated plainly and with ``refine=True`` (per-leg
offsets estimated from the first association and removed).

Accuracy against the truth: pair precision and recall (pairs of contacts put in
one group / truly of one object) and the share of objects whose views form
exactly one group.

Dense cluster: 10,000 contacts (3,000 with ``--quick``) of 8 legs scattered
uniformly in 20 x 20 m, all within about one gate (7.9 m) of each other: time
and peak memory (resident, above the process's before the call) of
``associate(..., refine=True)``, the candidate pairs kept and the targets. At
commit 0df65a2 (every pair within the gate, ~15 million, in a networkx graph)
10,000 took 158 s and 7 GB (maximum resident); now, its ~15 million pairs being
above ``MAX_PAIRS`` (2 million, counted without being made), each contact keeps
its 8 nearest per other leg (``max_per_leg``, 338,000 pairs): 4.2-4.7 s and +44 MiB.
The 3,000 of ``--quick`` (1.3 million pairs) are below the budget: every pair.
``python -m benchmarks associate [--quick]``.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import psutil
from scipy.spatial import cKDTree

from pipeline.associate import associate, association_gate, candidate_pairs

N_LEGS = 8
P_SEEN = 0.65
NAV_SIGMA_M = 1.5
DRIFT_M = 0.7
DET_SIGMA_M = 0.5
OBJECTS_PER_KM2 = 400.0


def synthetic_contacts(
    n_contacts: int, *, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic contacts: x, y (m), leg ids (str) and the true object index of each."""
    n_objects = round(n_contacts / (N_LEGS * P_SEEN))
    side = np.sqrt(n_objects / OBJECTS_PER_KM2) * 1000.0
    obj = rng.uniform(0, side, size=(n_objects, 2))
    close = rng.random(n_objects) < 0.15
    partner = rng.integers(0, n_objects, size=n_objects)
    angle = rng.uniform(0, 2 * np.pi, size=n_objects)
    dist = rng.uniform(2.0, 9.0, size=n_objects)
    obj[close] = (
        obj[partner[close]] + (dist[close] * [np.cos(angle[close]), np.sin(angle[close])]).T
    )
    seen = rng.random((n_objects, N_LEGS)) < P_SEEN
    o_idx, l_idx = np.nonzero(seen)
    nav = rng.normal(0, NAV_SIGMA_M, size=(N_LEGS, 2))
    # Slowly varying navigation drift along each leg (legs run north-south):
    # a sum of random sinusoids of northing, rms DRIFT_M per axis, wavelengths 200-800 m.
    freq = 2 * np.pi / rng.uniform(200.0, 800.0, size=(N_LEGS, 2, 4))
    phase = rng.uniform(0, 2 * np.pi, size=(N_LEGS, 2, 4))
    north = obj[o_idx, 1][:, None, None]
    drift = DRIFT_M * np.sqrt(2 / 4) * np.sin(freq[l_idx] * north + phase[l_idx]).sum(axis=-1)
    xy = obj[o_idx] + nav[l_idx] + drift + rng.normal(0, DET_SIGMA_M, size=(len(o_idx), 2))
    legs = np.array([f"leg_{i:02d}" for i in range(N_LEGS)])[l_idx]
    return xy[:, 0], xy[:, 1], legs, o_idx


def pair_scores(labels: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Pair precision, pair recall, share of true objects grouped exactly."""

    def n_pairs(counts: np.ndarray) -> float:
        return float(np.sum(counts * (counts - 1) / 2))

    _, joint = np.unique(np.column_stack([labels, truth]), axis=0, return_counts=True)
    _, by_label = np.unique(labels, return_counts=True)
    _, by_truth = np.unique(truth, return_counts=True)
    both = n_pairs(joint)
    precision = both / max(n_pairs(by_label), 1.0)
    recall = both / max(n_pairs(by_truth), 1.0)
    # An object is grouped exactly when its views carry one label used by no other object.
    pairs = np.unique(np.column_stack([truth, labels]), axis=0)
    labels_per_obj = np.bincount(pairs[:, 0], minlength=truth.max() + 1)
    objs_per_label = np.bincount(pairs[:, 1], minlength=labels.max() + 1)
    objects, first = np.unique(truth, return_index=True)
    exact = (labels_per_obj[objects] == 1) & (objs_per_label[labels[first]] == 1)
    return precision, recall, float(exact.mean())


class _PeakRss:
    """Largest resident memory of this process above its level at entry, MiB, sampled
    every 10 ms in a thread."""

    def __init__(self) -> None:
        self._proc = psutil.Process()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.base = self.peak = 0.0

    def _rss(self) -> float:
        return self._proc.memory_info().rss / 2**20

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            self._stop.wait(0.01)

    def __enter__(self) -> _PeakRss:
        self.base = self.peak = self._rss()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())

    @property
    def above_mib(self) -> float:
        return self.peak - self.base


def dense_cluster(n_contacts: int, *, rng: np.random.Generator, side_m: float = 20.0):
    """Contacts of N_LEGS legs scattered uniformly in a side_m x side_m square."""
    x, y = rng.uniform(0.0, side_m, size=(2, n_contacts))
    legs = np.array([f"leg_{i:02d}" for i in range(N_LEGS)])[rng.integers(0, N_LEGS, n_contacts)]
    return x, y, legs


def dense_row(n_contacts: int) -> None:
    """Time and peak memory of associating a dense cluster; one contact per leg checked."""
    x, y, legs = dense_cluster(n_contacts, rng=np.random.default_rng(0))
    gate = association_gate()
    with _PeakRss() as mem:
        start = time.perf_counter()
        labels = associate(x, y, legs, gate_m=gate, refine=True)
        elapsed = time.perf_counter() - start
    codes = np.unique(legs, return_inverse=True)[1]
    xy = np.column_stack([x, y])
    n_pairs = len(candidate_pairs(xy, codes, gate)[0])
    # Every pair of different legs within the gate (dual-tree counts, ordered pairs).
    tree = cKDTree(xy)
    within = int(tree.count_neighbors(tree, gate)) - n_contacts
    for leg in range(N_LEGS):
        own = cKDTree(xy[codes == leg])
        within -= int(own.count_neighbors(own, gate)) - own.n
    order = np.lexsort((codes, labels))
    same = (labels[order][1:] == labels[order][:-1]) & (codes[order][1:] == codes[order][:-1])
    print(
        f"dense: {n_contacts} contacts of {N_LEGS} legs in 20 x 20 m (gate {gate:.2f} m): "
        f"{elapsed:.2f} s, peak +{mem.above_mib:.0f} MiB, {n_pairs} candidate pairs "
        f"(of {within // 2} within the gate), "
        f"{labels.max() + 1} targets, {'one contact per leg' if not same.any() else 'BROKEN'}"
    )


def main(quick: bool = False) -> None:
    sizes = [2_000, 6_000, 20_000] if quick else [10_000, 30_000, 100_000]
    nav = float(np.hypot(NAV_SIGMA_M, DRIFT_M))
    gate = association_gate(nav_sigma_m=nav, detection_sigma_m=DET_SIGMA_M)
    print(f"gate {gate:.2f} m (nav sigma {nav:.2f} m, detection sigma {DET_SIGMA_M} m)")
    print(
        f"{'contacts':>9} {'objects':>8} {'refine':>6} {'time s':>7} {'us/contact':>10} "
        f"{'pair prec':>9} {'pair rec':>8} {'exact':>6}"
    )
    times: dict[bool, list[tuple[int, float]]] = {False: [], True: []}
    for n in sizes:
        rng = np.random.default_rng(n)
        x, y, legs, truth = synthetic_contacts(n, rng=rng)
        for refine in (False, True):
            start = time.perf_counter()
            labels = associate(x, y, legs, gate_m=gate, refine=refine)
            elapsed = time.perf_counter() - start
            precision, recall, exact = pair_scores(labels, truth)
            times[refine].append((len(x), elapsed))
            print(
                f"{len(x):9d} {truth.max() + 1:8d} {refine!s:>6} {elapsed:7.2f} "
                f"{1e6 * elapsed / len(x):10.1f} {precision:9.4f} {recall:8.4f} {exact:6.3f}"
            )
    for refine, rows in times.items():
        (n0, t0), (n1, t1) = rows[0], rows[-1]
        print(
            f"scaling (refine={refine}): {n1 / n0:.1f}x contacts took {t1 / t0:.1f}x time "
            f"(linear {n1 / n0:.1f}x, quadratic {(n1 / n0) ** 2:.0f}x)"
        )
    dense_row(3_000 if quick else 10_000)

"""mlo.classify on single simulated views: accuracy against truth, threshold sweep, speed.

``python -m benchmarks classify [--quick]`` prints

1. the confusion matrix (truth class x decision at the default clutter threshold 0.18)
   of single views made by the *rich* simulator (:func:`mlo.sim.simulate_view`:
   ray-cast solids with undersides, sub-beams, speckle, rough and rippled seabeds,
   rocky patches, burial, every aspect, ground ranges 10-45 m, altitudes 6-12 m,
   hard clutter: rocks, boulders, boxes, tyres, pipes, logs), never by the
   classifier's own line-of-sight model (no inverse crime). The contact's masks
   are the simulator's true shadow and highlight masks (its own occlusion); a
   second matrix uses the masks that :func:`mlo.extract.extract_view` (MRF +
   snakes) extracts from the simulated image, where it finds a pair;
2. mine / not-mine figures, clutter rejection, and the fitted parameters' errors
   (radius, length, orientation, burial) against the truth of correctly classified
   mines;
3. a sweep of the clutter threshold (like the paper's Figure 7), printed and
   plotted to ``$MLO_BENCH_OUT/classify_threshold_sweep.png`` (default: the system
   temporary folder);
4. the median and 90th-percentile time to classify one contact (all classes,
   default search, one core) against the previous implementation (numpy shadows
   and a k-d tree per candidate, :func:`previous_implementation`), timed
   interleaved per contact in the same run on the true- and the extracted-mask
   contacts, with the number of contacts whose
   decision, masses, fitted parameters and distances agree; then side by side
   with a straightforward reference over the same search:
   per-pixel ray casting in a Python loop and
   :func:`scipy.spatial.distance.directed_hausdorff` on
   :func:`skimage.segmentation.find_boundaries` perimeters, no early abandonment,
   no skipping (and the largest difference of the two best distances);
5. what skipping and early abandonment do to time and to error;
6. the cylinder's coordinate-descent ``max_sweeps`` (1, 2, 4; timed interleaved per
   contact): time against accuracy.

The membership defaults of :mod:`mlo.classify` were calibrated on scene seeds 1-5
of the generator below (420 views); this benchmark evaluates seeds 10-13 (quick: 10).
The true- and extracted-mask figures are also printed for the optional
:data:`mlo.classify.FLAT_CAP_DIMENSIONS` table and the three-parameter cone.
``python -m benchmarks.classify [SEED ...]`` prints the flat-cap table's calibration
evidence instead (default seeds 1-5, never the benchmark's): per true kind, the
distribution of each class fit's visible-height ratio and the confusion with the
default and with the flat-cap table.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist, directed_hausdorff
from skimage.segmentation import find_boundaries

from mlo import classify as mc
from mlo.contact import CLASSES, Contact
from mlo.evidence import decide, mass_from_memberships
from mlo.match import MatchResult, ShadowMatcher, perimeter
from mlo.sim import simulate_view
from mlo.sim.scene import random_object

KINDS = [
    ("cylinder", "mine"),
    ("sphere", "mine"),
    ("cone", "mine"),
    ("clutter", "rock"),
    ("clutter", "boulder"),
    ("clutter", "box"),
    ("clutter", "tyre"),
    ("clutter", "pipe"),
    ("clutter", "log"),
]
SEABEDS = ("sand", "mud", "ripples", "rocky")
LABELS = (*CLASSES, "clutter")
THRESHOLDS = (0.02, 0.05, 0.1, 0.14, 0.18, 0.22, 0.26, 0.3, 0.35, 0.4, 0.5, 0.6)


def make_views(seed: int, n_per_mine_class: int) -> list[dict[str, Any]]:
    """Simulated single views: n per mine class and n/2 per clutter kind."""
    rng = np.random.default_rng(seed)
    views = []
    for cls, sub in KINDS:
        n = n_per_mine_class if cls != "clutter" else max(1, n_per_mine_class // 2)
        for _ in range(n):
            obj = random_object(cls, sub, rng)
            view = simulate_view(
                obj,
                altitude_m=float(rng.uniform(6.0, 12.0)),
                ground_range_m=float(rng.uniform(10.0, 45.0)),
                aspect_deg=float(rng.uniform(0.0, 180.0)),
                seabed=SEABEDS[int(rng.integers(len(SEABEDS)))],
                pixel_m=0.1,
                rng=rng,
                side=("port", "starboard")[int(rng.integers(2))],
            )
            views.append({"cls": cls, "sub": sub, "view": view})
    return views


def true_mask_contact(view: Any, cid: str) -> Contact:
    g = view.geometry
    return Contact(
        cid,
        "sim",
        g.side,
        0.0,
        float(view.object["ground_range_m"]),
        g,
        view.snippet,
        view.true_highlight_mask,
        view.true_shadow_mask,
    )


def _decisions(contacts: list[Contact], threshold: float) -> list[str]:
    out = []
    for c in contacts:
        w = [c.fits[k].omega_final for k in CLASSES]
        out.append(decide(mass_from_memberships(*w, clutter_threshold=threshold)))
    return out


def _scores(truth: list[str], dec: list[str]) -> dict[str, float]:
    truth_a, dec_a = np.array(truth), np.array(dec)
    mine = truth_a != "clutter"
    said_mine = dec_a != "clutter"
    return {
        "correct_class_mines": float(np.mean(dec_a[mine] == truth_a[mine])),
        "mines_called_mine": float(np.mean(said_mine[mine])),
        "clutter_rejected": float(np.mean(~said_mine[~mine])) if (~mine).any() else np.nan,
        "mine_not_mine_all": float(np.mean(said_mine == mine)),
    }


def _confusion(truth: list[str], dec: list[str], title: str) -> None:
    print(f"\n{title}")
    print("  " + "truth / decision".ljust(18) + "".join(f"{d:>10s}" for d in LABELS) + f"{'n':>6s}")
    for t in LABELS:
        row = [sum(1 for a, b in zip(truth, dec, strict=True) if a == t and b == d) for d in LABELS]
        print(f"  {t:18s}" + "".join(f"{v:10d}" for v in row) + f"{sum(row):6d}")
    s = _scores(truth, dec)
    print(
        f"  correct class of mines {100 * s['correct_class_mines']:.1f} % (target >= 85), "
        f"mines called mine {100 * s['mines_called_mine']:.1f} % (target >= 95), "
        f"clutter rejected {100 * s['clutter_rejected']:.1f} %, "
        f"mine/not-mine over all views {100 * s['mine_not_mine_all']:.1f} %"
    )


def _print_options(contacts: list[Contact], truth: list[str]) -> None:
    """The scores of the classifier's two measured options on the same contacts."""
    for title, kw in (
        ("  with FLAT_CAP_DIMENSIONS (option):", {"dimensions": mc.FLAT_CAP_DIMENSIONS}),
        ("  with cone_model='three_parameter' (option):", {"cone_model": "three_parameter"}),
    ):
        done = [mc.classify_contact(c, **kw) for c in contacts]
        _print_scores(title, truth, _decisions(done, 0.18))


def _print_scores(title: str, truth: list[str], dec: list[str]) -> None:
    s = _scores(truth, dec)
    print(
        f"{title} correct class of mines {100 * s['correct_class_mines']:.1f} %, "
        f"mines called mine {100 * s['mines_called_mine']:.1f} %, "
        f"clutter rejected {100 * s['clutter_rejected']:.1f} %"
    )


def _parameter_errors(items: list[dict[str, Any]], contacts: list[Contact], dec: list[str]) -> None:
    print(
        "\nParameter errors of correctly classified mines (fitted - true): median |err|, 90th pct"
    )
    errs: dict[tuple[str, str], list[float]] = {}
    for item, c, d in zip(items, contacts, dec, strict=True):
        cls = item["cls"]
        if cls == "clutter" or d != cls:
            continue
        truth = item["view"].object["params"]
        fit = c.fits[cls].params
        errs.setdefault((cls, "radius_m"), []).append(fit["radius_m"] - truth["radius_m"])
        errs.setdefault((cls, "burial_m"), []).append(fit["burial_m"] - truth["burial_m"])
        if cls == "cylinder":
            errs.setdefault((cls, "length_m"), []).append(fit["length_m"] - truth["length_m"])
            aspect = item["view"].object["aspect_deg"]
            diff = (fit["orientation_deg"] - aspect + 90.0) % 180.0 - 90.0
            errs.setdefault((cls, "orientation_deg"), []).append(diff)
    for (cls, name), values in errs.items():
        a = np.abs(np.array(values))
        bias = float(np.median(values))
        print(
            f"  {cls:9s} {name:16s} n={a.size:3d}  median {np.median(a):6.3f}  "
            f"p90 {np.percentile(a, 90):6.3f}  median signed {bias:+.3f}"
        )


def _sweep(truth: list[str], contacts: list[Contact]) -> list[dict[str, float]]:
    print("\nClutter threshold sweep (paper Figure 7): % of views")
    print(
        f"  {'threshold':>9s} {'correct class (mines)':>22s} {'mine/not-mine (mines)':>22s} "
        f"{'clutter rejected':>17s} {'mine/not-mine (all)':>20s}"
    )
    rows = []
    for t in THRESHOLDS:
        s = _scores(truth, _decisions(contacts, t))
        rows.append({"threshold": t, **s})
        print(
            f"  {t:9.2f} {100 * s['correct_class_mines']:22.1f} "
            f"{100 * s['mines_called_mine']:22.1f} {100 * s['clutter_rejected']:17.1f} "
            f"{100 * s['mine_not_mine_all']:20.1f}"
        )
    return rows


def _plot_sweep(rows: list[dict[str, float]]) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(os.environ.get("MLO_BENCH_OUT", tempfile.gettempdir()))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "classify_threshold_sweep.png"
    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    t = [r["threshold"] for r in rows]
    ax.plot(t, [100 * r["mines_called_mine"] for r in rows], "o-", label="mines called mine")
    ax.plot(t, [100 * r["correct_class_mines"] for r in rows], "s-", label="mines, correct class")
    ax.plot(t, [100 * r["clutter_rejected"] for r in rows], "^-", label="clutter rejected")
    ax.axvline(0.18, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("clutter threshold")
    ax.set_ylabel("% of views")
    ax.set_ylim(0, 102)
    ax.grid(True, lw=0.3)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("Single-view classification vs clutter threshold (rich simulator)")
    fig.savefig(path, dpi=110)
    return path


# ---------------------------------------------------------------------------
# The straightforward reference: same search, naive kernels


def _ray_cast_loop(heights: np.ndarray, ground: np.ndarray, altitude: float) -> np.ndarray:
    """Per-pixel line of sight: for every cell, the steepest nearer cell on its row."""
    n_rows, n_cols = heights.shape
    out = np.zeros((n_rows, n_cols), dtype=bool)
    for i in range(n_rows):
        steepest = -np.inf
        for j in range(n_cols):
            angle = np.arctan2(heights[i, j] - altitude, ground[j])
            out[i, j] = angle < steepest
            steepest = max(steepest, angle)
    return out


class _ReferenceMatcher:
    """Both directed Hausdorff distances with scipy, every candidate, no abandonment."""

    def __init__(self, real: np.ndarray, pa: float, pc: float):
        self.scale = np.array([pa, pc])
        self.real_pts = np.argwhere(find_boundaries(real, mode="inner")) * self.scale

    def mean_distance(self, mask: np.ndarray) -> float:
        pts = np.argwhere(find_boundaries(mask, mode="inner")) * self.scale
        if not (len(pts) and len(self.real_pts)):
            return float("inf")
        d = cdist(pts, self.real_pts)
        return float(max(d.min(axis=1).mean(), d.min(axis=0).mean()))

    def match(self, masks: np.ndarray, *, best_m: float = np.inf, early_abandon: bool = False):
        dist = np.full(len(masks), np.inf)
        for k, m in enumerate(masks):
            pts = np.argwhere(find_boundaries(m, mode="inner")) * self.scale
            if len(pts) and len(self.real_pts):
                dist[k] = max(
                    directed_hausdorff(pts, self.real_pts)[0],
                    directed_hausdorff(self.real_pts, pts)[0],
                )
        best = min(best_m, float(dist.min())) if len(dist) else best_m
        return MatchResult(dist, dist.copy(), np.zeros(len(masks), bool), best, len(masks))


class _ReferenceProblem(mc._Problem):
    """The classifier's problem with per-candidate scalar height maps and ray casting."""

    def __init__(self, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        self.matcher = _ReferenceMatcher(self.real, self.pa, self.pc)
        self.compiled = False  # the numpy path, through _simulate below

    def _simulate(self, cls: str, p: np.ndarray, move_c: np.ndarray):
        n_pr, n_pc = self.dy.size, self.dx.size
        out = np.zeros((n_pc, len(p), n_pr), dtype=bool)
        for k in range(len(p)):
            dy = self.dy[None, None, :]
            dx = (self.dx - move_c[k] * self.pc)[:, None, None]
            heights = mc._heights(dy, dx, cls, p[k : k + 1])[:, 0, :].T  # (rows, cols)
            out[:, k, :] = _ray_cast_loop(heights, self.ground, self.altitude).T
        return out, 0, n_pr


# ---------------------------------------------------------------------------
# The previous implementation (before issue #21 item 2), kept for side-by-side timing:
# numpy shadows of every batch (mlo.classify._Problem._shadows_numpy), the matcher's
# visit in Python with a k-d tree per candidate, the tie key of every new best.


def _previous_match(
    matcher: ShadowMatcher,
    synthetic_masks: np.ndarray,
    *,
    best_m: float = np.inf,
    early_abandon: bool = True,
    tolerance_m: float = 1e-9,
) -> MatchResult:
    """:meth:`mlo.match.ShadowMatcher.match` as it was (the visit in Python)."""
    masks = np.asarray(synthetic_masks, dtype=bool)
    n = masks.shape[0]
    dist = np.full(n, np.inf)
    abandoned = np.zeros(n, dtype=bool)
    if matcher.empty or n == 0:
        return MatchResult(dist, np.full(n, np.inf), abandoned, float(best_m))
    kk, rr, cc = np.nonzero(perimeter(masks))
    pts = np.column_stack([rr * matcher.sampling[0], cc * matcher.sampling[1]])
    starts = np.searchsorted(kk, np.arange(n + 1))
    lower = np.full(n, np.inf)
    filled = starts[1:] > starts[:-1]
    if kk.size:
        per_pixel = matcher.distance_map_m[rr, cc]
        lower[filled] = np.maximum.reduceat(per_pixel, starts[:-1][filled])
    best = float(best_m)
    completed = 0
    order = np.argsort(lower, kind="stable")
    for pos, k in enumerate(order):
        if not np.isfinite(lower[k]):
            break
        if early_abandon and lower[k] > best + tolerance_m:
            rest = order[pos:]
            abandoned[rest] = np.isfinite(lower[rest])
            break
        synth_pts = pts[starts[k] : starts[k + 1]]
        bound = best + tolerance_m if early_abandon and np.isfinite(best) else np.inf
        if np.isfinite(bound):
            diff = matcher.key_points_m[:, None, :] - synth_pts[None, :, :]
            key_d = np.sqrt((diff * diff).sum(axis=2).min(axis=1).max())
            if key_d > bound:
                abandoned[k] = True
                continue
        d, _ = cKDTree(synth_pts).query(matcher.points_m, distance_upper_bound=bound)
        completed += 1
        if not np.all(np.isfinite(d)):
            abandoned[k] = True
            continue
        dist[k] = max(lower[k], float(d.max()))
        best = min(best, dist[k])
    return MatchResult(dist, lower, abandoned, best, completed)


class _PreviousMatcher:
    """A matcher whose ``match`` is the previous visit (:func:`_previous_match`)."""

    def __init__(self, matcher: Any):
        self._matcher = matcher

    def __getattr__(self, name: str) -> Any:
        return getattr(self._matcher, name)

    def match(self, masks: np.ndarray, *, best_m: float, early_abandon: bool) -> MatchResult:
        return _previous_match(self._matcher, masks, best_m=best_m, early_abandon=early_abandon)


class _PreviousProblem(mc._Problem):
    """The prepared problem on its numpy path (the previous shadows), matched by the
    previous visit: ``compiled`` off, and the matcher's ``match`` replaced."""

    def __init__(self, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        self.compiled = False
        self.matcher = _PreviousMatcher(self.matcher)


class _PreviousSearch(mc._Search):
    """The search with the tie key of every new best computed at once (as before)."""

    def _offer(self, h: float, p: np.ndarray, shift: np.ndarray) -> None:
        if h < self.best_h - mc._TIE_M:
            self.best_h, self.best_p, self.best_key = h, p.copy(), self._tie_key(p)
            self.best_shift = shift
        elif h <= self.best_h + mc._TIE_M:
            key = self._tie_key(p)
            if key > self.best_key:
                self.best_h, self.best_p, self.best_key = h, p.copy(), key
                self.best_shift = shift


@contextlib.contextmanager
def previous_implementation() -> Iterator[None]:
    """Within the block, :func:`mlo.classify.classify_contact` runs the previous implementation.

    Swaps the classifier's private problem and search classes (restored on exit);
    for this benchmark and the equivalence tests only.
    """
    saved = mc._Problem, mc._Search
    mc._Problem, mc._Search = _PreviousProblem, _PreviousSearch
    try:
        yield
    finally:
        mc._Problem, mc._Search = saved


def _same_result(a: Contact, b: Contact) -> tuple[bool, bool, float]:
    """Whether two classifications agree: (decision, fits and records, max |mass diff|)."""
    fits = all(
        (fa.hausdorff_m, fa.params, fa.factors, fa.n_evaluated, fa.skip_code)
        == (fb.hausdorff_m, fb.params, fb.factors, fb.n_evaluated, fb.skip_code)
        for fa, fb in ((a.fits[k], b.fits[k]) for k in a.fits)
    )
    ra, rb = a.info["classify"], b.info["classify"]
    keys = ("n_abandoned", "center_rc", "mean_distance_m", "best_hausdorff_m")
    fits = fits and all(ra[k] == rb[k] for k in keys)
    return decide(a.mass) == decide(b.mass), fits, float(np.abs(a.mass - b.mass).max())


def _speed_against_previous(contacts: list[Contact], label: str) -> None:
    """Median and p90 CPU time per contact, new and previous, interleaved per contact."""
    new_t, old_t, n_dec, n_fit, worst = [], [], 0, 0, 0.0
    for i, c in enumerate(contacts):
        # Alternate which goes first, so neither always finds the caches warm.
        for which in (0, 1) if i % 2 else (1, 0):
            t = time.process_time()
            if which:
                new = mc.classify_contact(c)
                new_t.append(time.process_time() - t)
            else:
                with previous_implementation():
                    old = mc.classify_contact(c)
                old_t.append(time.process_time() - t)
        same_dec, same_fit, diff = _same_result(new, old)
        n_dec, n_fit, worst = n_dec + same_dec, n_fit + same_fit, max(worst, diff)
    med_new, med_old = np.median(new_t), np.median(old_t)
    print(f"\nSpeed against the previous implementation, {label} (CPU time, one core, interleaved)")
    print(
        f"  per contact, {len(contacts)} contacts: this version median {1e3 * med_new:.1f} ms, "
        f"p90 {1e3 * np.percentile(new_t, 90):.1f} ms; previous median {1e3 * med_old:.1f} ms, "
        f"p90 {1e3 * np.percentile(old_t, 90):.1f} ms; speed-up {med_old / med_new:.1f}x "
        "(median)"
    )
    print(
        f"  same decision {n_dec}/{len(contacts)}, same fits, distances, parameters and "
        f"records {n_fit}/{len(contacts)}, largest mass difference {worst:.1e}"
    )


def _reference_fit(contact: Contact) -> tuple[float, dict[str, float]]:
    """Time (s) and best distances of the naive reference over the same search."""
    est = mc.initial_estimates(contact)
    t0 = time.process_time()
    problem = _ReferenceProblem(contact, est, crop_margin_m=1.0, pad_px=8)
    best = {}
    for cls in CLASSES:
        _, h, _ = mc.fit_class(contact, cls, estimates=est, early_abandon=False, _problem=problem)
        best[cls] = h
    return time.process_time() - t0, best


# ---------------------------------------------------------------------------


def main(quick: bool = False) -> None:
    seeds = [10] if quick else [10, 11, 12, 13]
    n_per = 6 if quick else 14
    t0 = time.perf_counter()
    items = [it for s in seeds for it in make_views(s, n_per)]
    print(f"{len(items)} simulated views (seeds {seeds}) in {time.perf_counter() - t0:.1f} s")

    contacts = [true_mask_contact(it["view"], f"v{i}") for i, it in enumerate(items)]
    truth = [it["cls"] for it in items]
    times, done = [], []
    for c in contacts:
        t = time.process_time()
        done.append(mc.classify_contact(c))
        times.append(time.process_time() - t)
    dec = _decisions(done, 0.18)
    _confusion(truth, dec, "Confusion, true masks of the rich simulator, threshold 0.18")
    by_sub: dict[str, list[bool]] = {}
    for it, d in zip(items, dec, strict=True):
        if it["cls"] == "clutter":
            by_sub.setdefault(it["sub"], []).append(d == "clutter")
    print(
        "  clutter rejected by kind: "
        + ", ".join(f"{k} {sum(v)}/{len(v)}" for k, v in by_sub.items())
    )
    _print_options(contacts, truth)
    _parameter_errors(items, done, dec)
    rows = _sweep(truth, done)
    print(f"  plot: {_plot_sweep(rows)}")

    # Extracted masks (MRF + snakes on the simulated image), where a pair is found.
    from mlo.extract import extract_view

    ext_truth, ext_done, ext_contacts, n_fail = [], [], [], 0
    subset = items if not quick else items[::2]
    for i, it in enumerate(subset):
        v = it["view"]
        c = extract_view(
            v.snippet, v.geometry, seed_rc=tuple(v.object["center_rc"]), contact_id=f"x{i}"
        )
        if not (c.shadow_mask.any() and c.highlight_mask.any()):
            n_fail += 1
            continue
        ext_truth.append(it["cls"])
        ext_contacts.append(c)
        ext_done.append(mc.classify_contact(c))
    print(
        f"\nExtracted masks: a highlight-shadow pair found in {len(ext_done)} of {len(subset)} "
        f"views ({n_fail} without)"
    )
    if ext_done:
        _confusion(ext_truth, _decisions(ext_done, 0.18), "Confusion, extracted masks, 0.18")
        _print_options(ext_contacts, ext_truth)

    # Speed: this version against the previous one, then the naive reference.
    _speed_against_previous(contacts, "true masks")
    if ext_contacts:
        _speed_against_previous(ext_contacts, "extracted masks")
    n_ref = 1 if quick else 5
    ref_idx = np.linspace(0, len(contacts) - 1, n_ref).round().astype(int)
    ref_t, fast_t, worst = [], [], 0.0
    for i in ref_idx:
        t_ref, best = _reference_fit(contacts[i])
        t = time.process_time()
        ours = mc.classify_contact(contacts[i], skip_cheap_zero=False)
        fast_t.append(time.process_time() - t)
        ref_t.append(t_ref)
        for cls in CLASSES:
            a, b = ours.fits[cls].hausdorff_m, best[cls]
            if np.isfinite(a) or np.isfinite(b):
                worst = max(worst, abs(a - b))
    print("\nSpeed, one contact, all classes, default search (CPU time, one core)")
    print(
        f"  ours, all {len(times)} contacts: median {1e3 * np.median(times):.1f} ms, "
        f"p90 {1e3 * np.percentile(times, 90):.1f} ms"
    )
    print(
        f"  on the {n_ref} reference contacts: ours (no skipping) median "
        f"{1e3 * np.median(fast_t):.1f} ms, reference (per-pixel ray casting + scipy "
        f"directed_hausdorff, same search) median {1e3 * np.median(ref_t):.0f} ms, "
        f"speed-up {np.median(ref_t) / np.median(fast_t):.0f}x; "
        f"largest best-distance difference {worst:.2e} m"
    )

    # Skipping and early abandonment: time and error.
    print("\nSkipping and early abandonment (same contacts): time and error")
    print(
        f"  {'skip':>5s} {'abandon':>8s} {'median ms':>10s} {'evaluations':>12s} "
        f"{'skipped':>8s} {'correct class %':>16s} {'max |dH| m':>11s}"
    )
    sub = contacts if not quick else contacts[::2]
    sub_truth = truth if not quick else truth[::2]
    reference = None
    for skip, abandon in ((False, False), (True, False), (False, True), (True, True)):
        ts, outs = [], []
        for c in sub:
            t = time.process_time()
            outs.append(mc.classify_contact(c, skip_cheap_zero=skip, early_abandon=abandon))
            ts.append(time.process_time() - t)
        if reference is None:
            reference = outs
        d_h = 0.0
        for a, b in zip(outs, reference, strict=True):
            for cls in CLASSES:
                if a.fits[cls].skipped is None and np.isfinite(a.fits[cls].hausdorff_m):
                    d_h = max(d_h, abs(a.fits[cls].hausdorff_m - b.fits[cls].hausdorff_m))
        n_eval = sum(sum(o.info["classify"]["n_evaluated"].values()) for o in outs)
        n_skip = sum(o.info["classify"]["n_skipped"] for o in outs)
        s = _scores(sub_truth, _decisions(outs, 0.18))
        print(
            f"  {skip!s:>5s} {abandon!s:>8s} {1e3 * np.median(ts):10.1f} {n_eval:12d} "
            f"{n_skip:8d} {100 * s['correct_class_mines']:16.1f} {d_h:11.2e}"
        )

    # The cylinder's coordinate descent: sweeps per start, time against accuracy.
    print("\nCylinder coordinate descent max_sweeps (same contacts, timed interleaved per contact)")
    print(
        f"  {'max_sweeps':>10s} {'median ms':>10s} {'p90 ms':>8s} {'correct class %':>16s} "
        f"{'mines called mine %':>20s} {'clutter rejected %':>19s}"
    )
    settings = (1, 2, 4)
    sweep_t: dict[int, list[float]] = {m: [] for m in settings}
    sweep_out: dict[int, list[Contact]] = {m: [] for m in settings}
    for c in sub:
        for m in settings:
            t = time.process_time()
            sweep_out[m].append(mc.classify_contact(c, max_sweeps=m))
            sweep_t[m].append(time.process_time() - t)
    for m in settings:
        s = _scores(sub_truth, _decisions(sweep_out[m], 0.18))
        print(
            f"  {m:10d} {1e3 * np.median(sweep_t[m]):10.1f} "
            f"{1e3 * np.percentile(sweep_t[m], 90):8.1f} {100 * s['correct_class_mines']:16.1f} "
            f"{100 * s['mines_called_mine']:20.1f} {100 * s['clutter_rejected']:19.1f}"
        )


# ---------------------------------------------------------------------------
# Calibration evidence (seeds disjoint from the benchmark's)


def _visible_ratio(contact: Contact, cls: str) -> float:
    p = contact.fits[cls].params
    if not p:
        return float("nan")
    return float(mc._derived(cls, "visible_height_ratio", p))


def calibration(seeds: tuple[int, ...] = (1, 2, 3, 4, 5), n_per_mine_class: int = 14) -> None:
    """Print the evidence behind :data:`mlo.classify.FLAT_CAP_DIMENSIONS`.

    Per true kind (mine classes and clutter subtypes), the 10/25/50/75/90th
    percentiles of the visible-height ratio of each class's best fit (true masks,
    rich simulator, default table), then the confusion matrices with the default
    table and with the flat-cap table (everything else equal).
    """
    items = [it for s in seeds for it in make_views(s, n_per_mine_class)]
    contacts = [true_mask_contact(it["view"], f"v{i}") for i, it in enumerate(items)]
    plain = [mc.classify_contact(c) for c in contacts]
    flat = [mc.classify_contact(c, dimensions=mc.FLAT_CAP_DIMENSIONS) for c in contacts]
    kinds = [it["cls"] if it["cls"] != "clutter" else it["sub"] for it in items]
    print(f"{len(items)} views, seeds {list(seeds)}, true masks")
    for cls in CLASSES:
        lo, _hi, ramp = mc.FLAT_CAP_DIMENSIONS[cls]["visible_height_ratio"]
        print(
            f"\n{cls} fit: visible height / radius, percentiles 10 25 50 75 90 "
            f"(flat-cap factor 1 from {lo}, 0 below {lo - ramp:.2f})"
        )
        for kind in dict.fromkeys(kinds):
            v = np.array(
                [_visible_ratio(c, cls) for c, k in zip(plain, kinds, strict=True) if k == kind]
            )
            v = v[np.isfinite(v)]
            if v.size:
                q = " ".join(f"{x:6.2f}" for x in np.percentile(v, [10, 25, 50, 75, 90]))
                print(f"  {kind:9s} n={v.size:3d}  {q}")
    truth = [it["cls"] for it in items]
    _confusion(truth, _decisions(plain, 0.18), "Confusion, default MINE_DIMENSIONS")
    _confusion(truth, _decisions(flat, 0.18), "Confusion, FLAT_CAP_DIMENSIONS")


if __name__ == "__main__":
    calibration(tuple(int(a) for a in sys.argv[1:]) or (1, 2, 3, 4, 5))

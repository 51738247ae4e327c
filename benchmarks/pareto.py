"""Run time against error: the knobs that trade one for the other, and what each skip costs.

``python -m benchmarks pareto [--quick]`` sweeps, over fixed simulated data the
methods did not produce (the rich renderer of :mod:`mlo.sim`, several seeds and seabed
types), one knob at a time away from the defaults, and prints per configuration the
CPU time (one process; ratios are side by side in one run) against the error:

A. **classification, per contact** (:func:`mlo.classify.classify_contact` on the true
   masks of :func:`benchmarks.classify.make_views` views: mines of every class and hard
   clutter on sand, mud, ripples and rocky seabeds): coarse grid size ``max_steps``,
   pixel-step ``refine``, search margins, coordinate-descent sweeps ``max_sweeps``
   (the cylinder's search), crop margin, the three-parameter cone, cheap-factor
   skipping and early abandonment. Error = share of views whose decision is not the
   true class (cylinder, sphere, cone or clutter); also mine/not-mine error and the
   median radius error of correctly classified mines.
B. **extraction, per contact** (:func:`mlo.extract.extract_view` seeded at the object on
   the same generator's mine views): snake iterations ``max_iter`` and MRF iterations
   ``n_iter``. Error = 1 - median shadow IoU against the renderer's own occlusion mask.
C. **detection, per leg** (:func:`benchmarks.detect._survey_leg` legs on flat,
   rippled and rocky seabeds, scored by :func:`benchmarks.detect._score_leg`): MRF
   iterations, the prescreen on/off and its threshold ``p``, the MRF's second (thin)
   pass on/off, snake iterations. Error =
   1 - F1 of mine detection (found mines in the swath outside the nadir gap against
   unflagged contacts more than 3 m from every object); also the median localisation
   error of the found mines (the contact's position, ``Contact.position_ground_range_m``
   at its ping, to the object's true position).

For each table the Pareto front (no other configuration is both faster and more
accurate) is marked and the default is checked: *on the front*, or *within 5 %* of it
(no configuration takes <= 95 % of its time at no more error, none has <= 95 % of its
error at no more time), or neither; first against the table's main error (the ``*``
column and the picture), then against all its error measures together (classification:
class error, mine/not-mine error and radius error; detection: missed mines, false alarms
and localisation, the terms of detection's acceptance, rather than F1, which trades a
missed mine for a false alarm one to one),
where a configuration dominates only if it is no worse on every one. Beside each
configuration, the paired comparison with the default (items better / worse and the
exact sign test's p) says whether a difference of a few items is more than noise.
The picture (time against error, one panel per table, front
as a step line, default as a star) goes to ``$MLO_BENCH_OUT/pareto.png`` (default
``./bench-output``).

D. **skips**: the lossless skips (cheap-factor class skipping, early abandonment) are
   compared contact by contact with the unskipped run (largest mass difference); the
   prescreen's skipped tiles by the contacts found with and without it; the pipeline's
   cached legs and unclassified false alarms by :func:`pipeline.graph.run_survey` on a
   small survey scored by :func:`pipeline.evaluate.score_run`, next to the counts in
   the run summary's ``skipped``. The hand-written parts (the front, a knob table)
   are plain loops over a dozen configurations: not a hot path.

Knobs not exposed by the stages and therefore not swept: a Hausdorff variant (the
classifier always uses the symmetric Hausdorff distance; the modified one is only
recorded) and a cylinder search strategy (always coordinate descent from two starts).
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.classify import make_views, true_mask_contact
from benchmarks.detect import (
    MATCH_GATE_M,
    MINES,
    NEAR_NADIR,
    _score_leg,
    _survey_leg,
    contact_distance,
    mask_iou,
)
from mlo.contact import CLASSES

#: The within-the-front tolerance: both time and error scaled by 0.95.
TOLERANCE = 0.05

# name -> keyword overrides of mlo.classify.classify_contact
CLASSIFY_KNOBS: dict[str, dict[str, Any]] = {
    "default": {},
    "max_steps=4": {"max_steps": 4},
    "max_steps=6": {"max_steps": 6},
    "max_steps=16": {"max_steps": 16},
    "refine off": {"refine": False},
    "max_steps=6, refine off": {"max_steps": 6, "refine": False},
    "margins 1.5/1.5": {"radius_margin": 1.5, "length_margin": 1.5},
    "margins 4/3": {"radius_margin": 4.0, "length_margin": 3.0},
    "max_sweeps=1": {"max_sweeps": 1},
    "max_sweeps=4 (old default)": {"max_sweeps": 4},
    "crop_margin 0.5 m": {"crop_margin_m": 0.5},
    "cone three_parameter": {"cone_model": "three_parameter"},
    "skipping off": {"skip_cheap_zero": False},
    "early abandon off": {"early_abandon": False},
    "skip + abandon off": {"skip_cheap_zero": False, "early_abandon": False},
}
QUICK_CLASSIFY = (
    "default",
    "max_steps=4",
    "refine off",
    "max_sweeps=1",
    "cone three_parameter",
    "skipping off",
    "early abandon off",
)

# name -> (segment_params, snake_params) of mlo.extract.extract_view
EXTRACT_KNOBS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "default": ({}, {}),
    # the snakes converge within ~5-10 descent steps on these views: only small caps bind
    "snake max_iter=1": ({}, {"max_iter": 1}),
    "snake max_iter=3": ({}, {"max_iter": 3}),
    "snake max_iter=10": ({}, {"max_iter": 10}),
    "snake max_iter=30": ({}, {"max_iter": 30}),
    "snake max_iter=600": ({}, {"max_iter": 600}),
    "MRF n_iter=1": ({"n_iter": 1}, {}),
    "MRF n_iter=6": ({"n_iter": 6}, {}),
}
QUICK_EXTRACT = ("default", "snake max_iter=10", "MRF n_iter=1")

# name -> (detect_params, snake_params) of mlo.extract.find_contacts
DETECT_KNOBS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "default": ({}, {}),
    "prescreen off": ({"use_prescreen": False}, {}),
    "thin pass off": ({"thin_pass": False}, {}),
    "prescreen p=1e-5": ({"prescreen_params": {"p": 1e-5}}, {}),
    "prescreen p=1e-12": ({"prescreen_params": {"p": 1e-12}}, {}),
    "MRF n_iter=1": ({"segment_params": {"n_iter": 1}}, {}),
    "MRF n_iter=6": ({"segment_params": {"n_iter": 6}}, {}),
    "snake max_iter=3": ({}, {"max_iter": 3}),
    "snake max_iter=10": ({}, {"max_iter": 10}),
}
QUICK_DETECT = ("default", "prescreen off", "MRF n_iter=1", "snake max_iter=10")


# ---------------------------------------------------------------------------
# Pareto front


def _errors_2d(errors: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    e = np.asarray(errors, dtype=np.float64)
    return e.reshape(n, -1)


def pareto_front(times: Sequence[float], errors: Sequence[float] | np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points, by increasing time.

    ``errors`` is one error per configuration, or one row of several error measures
    per configuration (all lower is better). A point is dominated when another is no
    slower and no worse on every measure, and better on one of them.
    """
    t = np.asarray(times, dtype=np.float64)
    e = _errors_2d(errors, t.size)
    keep = []
    for i in range(t.size):  # a dozen configurations: a plain loop is clearest
        no_worse = (t <= t[i]) & np.all(e <= e[i], axis=1)
        strictly = (t < t[i]) | np.any(e < e[i], axis=1)
        if not np.any(no_worse & strictly):
            keep.append(i)
    return np.array(sorted(keep, key=lambda i: (t[i], *e[i])), dtype=int)


def _beaten_by(times: Sequence[float], errors: Sequence[float] | np.ndarray, index: int):
    """``(status, j)``: the default's status word and the configuration that beats it.

    ``status`` is ``"front"``, ``"within"`` or ``"off"``; ``j`` the fastest
    configuration at least 5 % faster at no more error, or with at least 5 % less error
    on some measure at no more time and no more error on the others (None unless off).
    """
    t = np.asarray(times, dtype=np.float64)
    e = _errors_2d(errors, t.size)
    if index in pareto_front(t, e):
        return "front", None
    s = 1.0 - TOLERANCE
    no_worse = np.all(e <= e[index], axis=1)
    faster = (t <= s * t[index]) & no_worse
    better = (t <= t[index]) & no_worse & np.any(e <= s * e[index], axis=1)
    if not (faster | better).any():
        return "within", None
    cand = np.flatnonzero(faster | better)
    return "off", int(cand[np.argmin(t[cand])])


def front_status(times: Sequence[float], errors: Sequence[float] | np.ndarray, index: int) -> str:
    """``"on the front"``, ``"within 5 % of the front"`` or ``"OFF the front: ..."``.

    Within 5 %: no configuration is at least 5 % faster at no more error (on every
    measure), and none has at least 5 % less error on some measure at no more time
    and no more error on the others.
    """
    return _message(times, errors, index, *_beaten_by(times, errors, index))


def _message(times, errors, index: int, status: str, j: int | None) -> str:
    if status == "front":
        return "on the front"
    if status == "within":
        return f"within {100 * TOLERANCE:.0f} % of the front"
    t = np.asarray(times, dtype=np.float64)
    e = _errors_2d(errors, t.size)
    errs = ", ".join(f"{a:.4f} against {b:.4f}" for a, b in zip(e[j], e[index], strict=True))
    return (
        f"OFF the front: configuration {j} takes {100 * t[j] / t[index]:.0f} % of the "
        f"default's time with error {errs}"
    )


def front_report(rows: list[dict[str, Any]], err_keys: Sequence[str]) -> str:
    """:func:`front_status` of the default, with the paired test of what beats it.

    The front is over time and every error measure in ``err_keys`` (the issue's
    errors: a configuration that makes fewer class errors but larger parameter errors
    does not dominate the default). A configuration that beats the default on the
    point estimates by fewer items than chance gives (sign test p >= 0.05) is named
    with its paired counts, so a reader can tell "off the front" from "off the front
    by noise".
    """
    t = [r["time_s"] for r in rows]
    e = np.array([[r[k] for k in err_keys] for r in rows], dtype=np.float64)
    idx = [r["name"] for r in rows].index("default")
    status, j = _beaten_by(t, e, idx)
    message = _message(t, e, idx, status, j)
    if j is not None and "p" in rows[j]:
        r = rows[j]
        verdict = "a real difference" if r["p"] < 0.05 else "within the data's noise"
        message += (
            f" ({r['name']}: {r['better']} items better, {r['worse']} worse than the "
            f"default, sign test p = {r['p']:.2f}: {verdict})"
        )
    return message


def paired(right: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """A paired comparison with the default: items better, worse, and the sign test's p.

    ``right`` and ``ref`` are per-item scores of one configuration and of the default
    (booleans: correct decision, mine found; or floats: IoU), on the same items. An item
    is better when its score is higher (by more than 0.02 for floats: a pixel's worth of
    IoU), worse when lower; the two-sided exact sign test (McNemar's for booleans) on
    those items says whether the difference could be chance. The errors of two
    configurations often differ by a few items out of hundreds: this tells a real
    difference from the data's noise.
    """
    from scipy.stats import binomtest

    a = np.asarray(right, dtype=np.float64)
    b = np.asarray(ref, dtype=np.float64)
    tol = 0.0 if np.asarray(right).dtype == bool else 0.02
    better = int(np.sum(a > b + tol))
    worse = int(np.sum(a < b - tol))
    n = better + worse
    p = binomtest(min(better, worse), n, 0.5).pvalue if n else 1.0
    return {"better": better, "worse": worse, "p": float(p)}


def _add_paired(rows: list[dict[str, Any]], key: str) -> None:
    ref = rows[[r["name"] for r in rows].index("default")][key]
    for r in rows:
        r.update(paired(r[key], ref))


# ---------------------------------------------------------------------------
# A. classification


def _classify_scores(items: list[dict[str, Any]], done: list[Any]) -> dict[str, float]:
    from mlo.evidence import decide

    truth = np.array([it["cls"] for it in items])
    dec = np.array([decide(c.mass) for c in done])
    mine = truth != "clutter"
    radius = [
        abs(c.fits[t].params["radius_m"] - it["view"].object["params"]["radius_m"])
        for it, c, t, d in zip(items, done, truth, dec, strict=True)
        if t != "clutter" and d == t
    ]
    return {
        "_decisions": dec,
        "_right": dec == truth,
        "class_error": float(np.mean(dec != truth)),
        "mine_error": float(np.mean((dec != "clutter") != mine)),
        "radius_err_m": float(np.median(radius)) if radius else float("nan"),
    }


def _round_robin(
    fns: Sequence[Callable[[Any], Any]], inputs: Sequence[Any]
) -> tuple[list[list[Any]], list[float]]:
    """Outputs and mean CPU seconds per input of each function, interleaved input by input.

    Every configuration runs on input 1, then every one on input 2, ...: slow drifts of
    a shared machine fall on all of them alike. The first input is run once untimed
    first (imports, caches).
    """
    for fn in fns:
        fn(inputs[0])
    outs: list[list[Any]] = [[] for _ in fns]
    seconds = np.zeros(len(fns))
    for x in inputs:
        for k, fn in enumerate(fns):
            t0 = time.process_time()
            outs[k].append(fn(x))
            seconds[k] += time.process_time() - t0
    return outs, (seconds / max(len(inputs), 1)).tolist()


def sweep_classify(items: list[dict[str, Any]], names: Sequence[str]) -> list[dict[str, Any]]:
    from mlo.classify import classify_contact

    contacts = [true_mask_contact(it["view"], f"v{i}") for i, it in enumerate(items)]
    fns = [lambda c, kw=CLASSIFY_KNOBS[n]: classify_contact(c, **kw) for n in names]
    outs, seconds = _round_robin(fns, contacts)
    rows = []
    for name, done, per in zip(names, outs, seconds, strict=True):
        evals = sum(sum(c.info["classify"]["n_evaluated"].values()) for c in done) / len(done)
        rows.append(
            {
                "name": name,
                "time_s": per,
                "evaluations": evals,
                **_classify_scores(items, done),
                "_done": done,
            }
        )
    # paired against the default: how many views change decision (the error differences
    # between configurations are a few views; this says how many actually moved)
    ref = rows[[r["name"] for r in rows].index("default")]["_decisions"]
    for r in rows:
        r["changed"] = int(np.sum(r["_decisions"] != ref))
    _add_paired(rows, "_right")
    return rows


# ---------------------------------------------------------------------------
# B. extraction


def sweep_extract(items: list[dict[str, Any]], names: Sequence[str]) -> list[dict[str, Any]]:
    from mlo.extract import extract_view

    views = [it["view"] for it in items if it["cls"] != "clutter"]

    def run(v, seg, snake):
        return extract_view(
            v.snippet,
            v.geometry,
            seed_rc=tuple(v.object["center_rc"]),
            segment_params=seg or None,
            snake_params=snake or None,
        )

    fns = [lambda v, k=EXTRACT_KNOBS[n]: run(v, *k) for n in names]
    outs, seconds = _round_robin(fns, views)
    rows = []
    for name, done, per in zip(names, outs, seconds, strict=True):
        iou = [
            mask_iou(c.shadow_mask, v.true_shadow_mask) for v, c in zip(views, done, strict=True)
        ]
        rows.append(
            {
                "name": name,
                "time_s": per,
                "shadow_error": 1.0 - float(np.median(iou)),
                "mean_iou": float(np.mean(iou)),
                "found": float(np.mean([c.shadow_mask.any() for c in done])),
                "_iou": np.asarray(iou),
            }
        )
    _add_paired(rows, "_iou")
    return rows


# ---------------------------------------------------------------------------
# C. detection


def _mine_distances(gr: Any, contacts: list[Any], truth: dict) -> list[float]:
    """Distance (m) from each mine view in the swath to its nearest contact (inf if none).

    The views and geometry of :func:`benchmarks.detect._score_leg` (its nadir gap), in
    the order of the truth's objects: the same list for every configuration.
    """
    leg_id = gr.attrs["leg_id"]
    pa = float(gr.attrs["pixel_along_m"])
    out = []
    for o in truth["objects"]:
        for v in o["views"]:
            if v["leg_id"] != leg_id or o["class"] not in MINES or not v["in_swath"]:
                continue
            if v["ground_range_m"] < NEAR_NADIR * v["altitude_m"]:
                continue
            out.append(min((contact_distance(c, v, pa) for c in contacts), default=np.inf))
    return out


def sweep_detect(legs: list[tuple[Any, dict]], names: Sequence[str]) -> list[dict[str, Any]]:
    from mlo.extract import find_contacts

    fns = [
        lambda gr, k=DETECT_KNOBS[n]: find_contacts(
            gr[0], detect_params=k[0], snake_params=k[1] or None
        )
        for n in names
    ]
    all_outs, seconds = _round_robin(fns, legs)
    rows = []
    for name, outs, per in zip(names, all_outs, seconds, strict=True):
        tot = {"mines": 0, "found": 0, "after": 0, "fa": 0}
        dist: list[float] = []
        for (gr, truth), contacts in zip(legs, outs, strict=True):
            s = _score_leg(gr, contacts, truth)
            after = [
                c for c in contacts if c.info["detect"]["flag"] is None and c.false_alarm is None
            ]
            dist.extend(_mine_distances(gr, after, truth))
            tot["mines"] += s["mines"]
            tot["found"] += s["found_after"]
            tot["after"] += len(after)
            tot["fa"] += s["fa_after"]
        recall = tot["found"] / max(tot["mines"], 1)
        precision = 1.0 - tot["fa"] / max(tot["after"], 1)
        f1 = 2 * recall * precision / max(recall + precision, 1e-12)
        d = np.asarray(dist)
        hit = d <= MATCH_GATE_M
        rows.append(
            {
                "name": name,
                "time_s": per,
                "detect_error": 1.0 - f1,
                "pd": recall,
                "miss_rate": 1.0 - recall,
                "loc_m": float(np.median(d[hit])) if hit.any() else float("nan"),
                "fa": tot["fa"],
                "contacts": sum(len(o) for o in outs),
                "_outs": outs,
                "_hit": hit,
            }
        )
    # paired on the mines only: false alarms are counts, printed beside
    _add_paired(rows, "_hit")
    return rows


# ---------------------------------------------------------------------------
# D. skips


def _mass_diff(a: list[Any], b: list[Any]) -> float:
    return max(float(np.abs(x.mass - y.mass).max()) for x, y in zip(a, b, strict=True))


def _contact_key(c: Any) -> tuple:
    return (c.side, round(float(c.ping), 3), round(float(c.ground_range_m), 3), c.false_alarm)


def skips_pipeline(quick: bool) -> list[str]:
    """Cached legs and unclassified false alarms: run_survey on a small survey, scored."""
    from mlo.sim.simulate import simulate_survey, survey_spec
    from pipeline.config import CacheConfig, ClassifyConfig, PipelineConfig
    from pipeline.evaluate import score_run
    from pipeline.graph import run_survey

    lines = []
    spec = dataclasses.replace(
        survey_spec(seed=8, legs=2, objects=4 if quick else 6),
        line_length_m=30.0 if quick else 60.0,
        line_spacing_m=20.0,
        object_area_m=(12.0, 12.0 if quick else 20.0),
        min_separation_m=6.0,
    )
    with tempfile.TemporaryDirectory() as tmp:
        tmp_p = Path(tmp)
        res = simulate_survey(spec, tmp_p / "legs")
        paths = [str(p) for p in res.paths]
        runs = {}
        # quick: no mosaics nor review page (a few seconds a run, and not what is measured)
        report = {"mosaic": False, "review": False} if quick else {}
        for name, cfg, cache in (
            ("no cache", PipelineConfig(cache=CacheConfig(enabled=False)), None),
            ("cache, first run", PipelineConfig(), tmp_p / "cache"),
            ("cache, second run", PipelineConfig(), tmp_p / "cache"),
            (
                "false alarms classified",
                PipelineConfig(
                    cache=CacheConfig(enabled=False),
                    classify=ClassifyConfig(classify_false_alarms=True),
                ),
                None,
            ),
        ):
            out = tmp_p / name.replace(" ", "_").replace(",", "")
            cfg = cfg.replace(report=report)
            t0 = time.perf_counter()
            summary = run_survey(paths, out, cfg, scheduler="synchronous", cache_dir=cache)
            wall = time.perf_counter() - t0
            score = score_run(res.truth, out)["fused"]
            runs[name] = (summary, score, wall)
        base = runs["no cache"][1]
        keys = ("mine_detection_rate", "mine_correct_class_rate", "clutter_rejection", "n_false")
        lines.append(
            f"  {'run':24s} {'wall s':>7s} "
            + " ".join(f"{k:>24s}" for k in keys)
            + "  change vs no cache / skipped counted in summary.json"
        )
        for name, (summary, score, wall) in runs.items():
            change = max(
                abs(float(score[k]) - float(base[k]))
                for k in keys
                if np.isfinite(float(score[k])) and np.isfinite(float(base[k]))
            )
            counted = {k: v for k, v in summary.skipped.items() if v}
            lines.append(
                f"  {name:24s} {wall:7.1f} "
                + " ".join(f"{float(score[k]):24.3f}" for k in keys)
                + f"  {change:.3g} / {counted}"
            )
    return lines


def skips_contacts(classify_rows: list[dict], detect_rows: list[dict]) -> list[str]:
    by = {r["name"]: r for r in classify_rows}
    lines = []
    ref = by["default"]
    for name, what in (
        ("skipping off", "class searches skipped by cheap factors"),
        ("early abandon off", "early abandonment"),
        ("skip + abandon off", "both"),
    ):
        if name not in by:
            continue
        r = by[name]
        n_skip = sum(c.info["classify"]["n_skipped"] for c in ref["_done"])
        n_abandon = sum(sum(c.info["classify"]["n_abandoned"].values()) for c in ref["_done"])
        lines.append(
            f"  {what:40s}: default {1e3 * ref['time_s']:.1f} ms vs off {1e3 * r['time_s']:.1f} ms "
            f"per contact; class error {ref['class_error']:.4f} vs {r['class_error']:.4f}; "
            f"largest mass difference {_mass_diff(ref['_done'], r['_done']):.1e} "
            f"(default run: {n_skip} class searches skipped, {n_abandon} candidates abandoned)"
        )
    dby = {r["name"]: r for r in detect_rows}
    if "prescreen off" in dby:
        on, off = dby["default"], dby["prescreen off"]
        same = all(
            sorted(map(_contact_key, a)) == sorted(map(_contact_key, b))
            for a, b in zip(on["_outs"], off["_outs"], strict=True)
        )
        lines.append(
            f"  {'empty tiles (prescreen)':40s}: default {on['time_s']:.2f} s vs off "
            f"{off['time_s']:.2f} s per leg; detection error {on['detect_error']:.4f} vs "
            f"{off['detect_error']:.4f}; same contacts on every leg: {same}"
        )
    return lines


# ---------------------------------------------------------------------------
# printing and the picture


def _print_table(
    title: str,
    rows: list[dict],
    err_key: str,
    cols: Mapping[str, str],
    also: Sequence[str] = (),
    with_main: bool = True,
) -> str:
    t = [r["time_s"] for r in rows]
    e = [r[err_key] for r in rows]
    front = set(pareto_front(t, e).tolist())
    print(f"\n{title}")
    head = f"  {'#':>2s} {'configuration':26s} {'ms':>9s} {err_key:>13s}"
    head += "".join(f" {label:>13s}" for label in cols.values())
    head += "  better  worse   p(sign)  front"
    print(head)
    for i, r in enumerate(rows):
        line = f"  {i:2d} {r['name']:26s} {1e3 * r['time_s']:9.1f} {r[err_key]:13.4f}"
        line += "".join(f" {float(r[k]):13.4g}" for k in cols)
        line += f"  {r.get('better', 0):6d} {r.get('worse', 0):6d} {r.get('p', 1.0):9.3f}"
        print(line + ("  *" if i in front else ""))
    two_d = front_report(rows, [err_key])
    print(f"  default, time x {err_key} (the '*' column, the picture): {two_d}")
    status = two_d
    if also:
        keys = [err_key, *also] if with_main else list(also)
        status = front_report(rows, keys)
        print(f"  default, time x ({', '.join(keys)}): {status}")
    print(
        "  better / worse: items (views; mines for detection) on which the configuration "
        "beats / trails the default; p: two-sided exact sign test"
    )
    return status


def _plot(panels: list[tuple[str, list[dict], str, str]]) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(os.environ.get("MLO_BENCH_OUT", "bench-output"))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "pareto.png"
    fig = Figure(figsize=(5.0 * len(panels), 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    for k, (title, rows, err_key, unit) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        t = np.array([r["time_s"] for r in rows]) * (1e3 if unit == "ms" else 1.0)
        e = np.array([r[err_key] for r in rows])
        front = pareto_front(t, e)
        ax.scatter(t, e, s=22, color="tab:blue", zorder=3, label="configuration")
        for i in range(len(rows)):
            ax.annotate(str(i), (t[i], e[i]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.step(t[front], e[front], where="post", color="tab:orange", lw=1.2, label="Pareto front")
        ax.scatter(t[front], e[front], s=60, facecolors="none", edgecolors="tab:orange", zorder=4)
        d = [r["name"] for r in rows].index("default")
        ax.scatter([t[d]], [e[d]], marker="*", s=220, color="tab:red", zorder=5, label="default")
        ax.set_xscale("log")
        ax.set_xlabel(f"CPU time per {'contact' if unit == 'ms' else 'leg'} ({unit})")
        ax.set_ylabel(err_key.replace("_", " "))
        ax.set_title(title, fontsize=10)
        ax.grid(True, lw=0.3, which="both")
        ax.legend(fontsize=7, loc="best")
    fig.savefig(path, dpi=110)
    return path


def main(quick: bool = False) -> None:
    """Sweep the time-accuracy knobs and print the tables (``quick``: small, < 60 s)."""
    # 864 views: with 108 (3 seeds x 6) one view was ~1 % of class error, and with
    # 288 configurations a few views apart were called better or worse than the
    # default on one set and the other way round on another; seeds 30-34 calibrated
    # the classifier, so they are left out
    seeds = [20] if quick else [*range(20, 26), *range(40, 52)]
    n_per = 2 if quick else 8
    t0 = time.perf_counter()
    items = [it for s in seeds for it in make_views(s, n_per)]
    n_mines = sum(it["cls"] != "clutter" for it in items)
    print(
        f"data: {len(items)} simulated views ({n_mines} mines of {list(CLASSES)}, "
        f"{len(items) - n_mines} clutter; seeds {seeds}; sand, mud, ripples, rocky) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    crows = sweep_classify(items, QUICK_CLASSIFY if quick else list(CLASSIFY_KNOBS))
    c_status = _print_table(
        f"A. classification per contact ({len(items)} views, true masks)",
        crows,
        "class_error",
        {
            "mine_error": "mine err",
            "radius_err_m": "radius err m",
            "evaluations": "evals",
            "changed": "changed",
        },
        also=("mine_error", "radius_err_m"),
    )
    e0 = crows[0]["class_error"]
    print(
        f"  one view = {1 / len(items):.4f} of class error; binomial standard error of the "
        f"default's {e0:.3f}: +-{np.sqrt(e0 * (1 - e0) / len(items)):.3f}"
    )
    erows = sweep_extract(items, QUICK_EXTRACT if quick else list(EXTRACT_KNOBS))
    e_status = _print_table(
        f"B. extraction per contact ({n_mines} mine views, seeded at the object)",
        erows,
        "shadow_error",
        {"mean_iou": "mean IoU", "found": "pair found"},
    )
    leg_specs = (
        [(0, "ripples")]
        if quick
        # 15 legs: on 4 (45-56 false alarms in all) and on 9, MRF n_iter=1 looked
        # better than 3, while benchmarks.detect's 15 legs found it worse
        else [(s, b) for s in (30, 31, 32, 33, 34) for b in ("flat", "ripples", "rocky")]
    )
    length = 40.0 if quick else 60.0
    t0 = time.perf_counter()
    legs = [_survey_leg(s, b, length) for s, b in leg_specs]
    print(
        f"\nlegs: {len(legs)} simulated legs of {length:.0f} m ({leg_specs}) in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    drows = sweep_detect(legs, QUICK_DETECT if quick else list(DETECT_KNOBS))
    d_status = _print_table(
        f"C. detection per leg ({len(legs)} legs)",
        drows,
        "detect_error",
        {"pd": "Pd", "loc_m": "loc. err m", "fa": "false alarms", "contacts": "contacts"},
        # the acceptance of detection is in missed mines and false alarms, not in F1
        # (which trades one for the other one to one): those two and localisation
        also=("miss_rate", "fa", "loc_m"),
        with_main=False,
    )
    path = _plot(
        [
            ("A. classification (per contact)", crows, "class_error", "ms"),
            ("B. extraction (per contact)", erows, "shadow_error", "ms"),
            ("C. detection (per leg)", drows, "detect_error", "s"),
        ]
    )
    print(f"\nplot: {path.resolve()}")
    print(f"default configuration: A {c_status}; B {e_status}; C {d_status}")

    print("\nD. skips: what each changes")
    for line in skips_contacts(crows, drows):
        print(line)
    for line in skips_pipeline(quick):
        print(line)

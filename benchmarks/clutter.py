"""What model-based clutter rejection gives: the clutter shape models fitted beside the mines'.

Surveys
    The built-in survey (:func:`mlo.sim.simulate.survey_spec`) with seeds 201-210 (none
    of them chose a parameter: see :mod:`benchmarks.accuracy`), each simulated once and
    run three times, interleaved (the order rotated per survey: A B C, B C A, C A B,
    ...), on one 2-worker cluster with the cache off:

    **A**
        the default configuration;
    **B**
        ``[classify] clutter_shapes = ["torus"]``. The torus is the only clutter model
        on the compiled shadow path (:func:`mlo.classify._batch_kernel`) and the one
        whose margin separated clutter from mines at all on the calibration surveys;
        with its fits the fusion evidence source :class:`pipeline.fuse.ClutterFits`
        (on by default, vacuous without clutter fits) gives support for clutter where
        the torus fits a target's views clearly better than every mine shape;
    **C**
        ``[classify] clutter_shapes`` = every model of :data:`mlo.shapes.CLUTTER_SHAPES`
        (a clutter model that explains a shadow better than every mine shape also
        lowers the mines' memberships through the reference distance of
        :func:`mlo.classify.omega_haus`).

    Scored by :func:`pipeline.evaluate.score_run`.

Single views
    The rich single-view simulator of :mod:`benchmarks.classify`
    (:func:`benchmarks.classify.make_views`: mines and the six clutter kinds as
    ray-cast solids, never the classifier's own line-of-sight model), its reporting
    seeds 10-13 with 14 views per mine class and 7 per clutter kind. Each view is
    classified twice (defaults, and with every clutter model) on two kinds of mask:
    the simulator's **true** masks (:func:`benchmarks.classify.true_mask_contact`;
    a view without a true shadow is left out) and the masks **extracted** from its
    image (:func:`mlo.extract.extract_view`; a view without an extracted shadow or
    highlight is left out).

Printed
    1. **A, B and C**: per survey, then pooled over the surveys (counts summed; B - A
       and C - A), fused and single view: mines called a mine, mines of the right
       class, clutter rejected, false mine calls per km2; clutter rejection per
       clutter subtype (``correct/n``); the classify stage's seconds (summed over the
       legs' tasks, from the run summary) of A, B and C and the ratios B / A and C / A,
       against the bar of 1.25x (after a short warm-up survey, not counted, in which
       the workers compile the kernels of every variant's models).
    2. **View-level margins (run C)**: every classified view (``contacts.csv``) is put
       to the nearest truth object within the 5 m gate (its class, or
       ``clutter/<subtype>``; none within the gate: ``none``). Its margin for a
       clutter model is that model's Hausdorff distance minus the smallest of the mine
       models' (cylinder, sphere, cone); ``any`` is the smallest clutter model's. Per
       kind the count and the 10/25/50 % quantiles of each margin, and the AUC that a
       clutter view has a smaller margin than a mine view (0.5: no discrimination).
    3. **Cross-view consistency (run A)**: every fused target decided a mine class with
       at least two views a joint fit can use (:func:`mlo.joint.joint_views`,
       ``min_cot=1.0``; the views are those handed to fusion, kept by a fuse stage
       that wraps the default one): the **sharing cost**, the smallest joint-fit
       distance over the mine classes (:func:`mlo.joint.joint_fits`) minus the mean of
       the views' own smallest per-class distance, and the **crossing width ratio**,
       the largest ratio of two views' shadow widths along track
       (:func:`mlo.classify.initial_estimates`) over pairs of headings 60-120 degrees
       apart as axes (a body of revolution gives about 1). Per kind quantiles and the
       AUC that a clutter target has the larger value.
    4. **Where the shape information is lost (single views)**: per mask kind (true,
       extracted) the number of views; per clutter model (and ``any``) the AUC that a
       clutter view of each subtype, and of all clutter, has a smaller margin (as in
       section 2) than the mine views, over the views where the model has a finite
       distance (the clutter models are fitted only where the mine shapes decide a
       mine class); and the views' decisions (:func:`mlo.evidence.decide`): mines
       called a mine and clutter rejected without and with the clutter models.

Ends with what the numbers say (printed from them).

``python -m benchmarks clutter [--quick]`` (about 11 minutes on 2 cores, measured 670 s:
the surveys about 10, the single views about 1); quick mode: two short 2-leg surveys
(:func:`benchmarks.pipeline._quick_spec`) and the single views of seed 10 with 2 per
mine class.
"""

from __future__ import annotations

import tempfile
import textwrap
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.pipeline import _cluster, _quick_spec, _simulate

#: Seeds of the built-in survey (none chose a parameter).
SEEDS: tuple[int, ...] = tuple(range(201, 211))
#: Seeds of quick mode's short 2-leg surveys.
QUICK_SEEDS: tuple[int, ...] = (1, 2)
#: Mine classes (the models whose smallest distance a clutter model is compared with).
MINES: tuple[str, ...] = ("cylinder", "sphere", "cone")
#: Clutter subtypes of the simulator, in print order.
SUBTYPES: tuple[str, ...] = ("rock", "boulder", "box", "tyre", "log", "pipe")
#: Run B's clutter models: the torus, the one on the compiled path.
TORUS_ONLY: tuple[str, ...] = ("torus",)
#: Largest distance between a view or target and the truth object it is put to, metres.
GATE_M: float = 5.0
#: Smallest axis difference of two headings for a crossing pair of views, degrees.
CROSSING_DEG: float = 60.0
#: An AUC above this is called a useful separation in the closing paragraph.
AUC_USEFUL: float = 0.75
#: The acceptance bar of B's (and C's) classification time over A's.
TIME_BAR: float = 1.25
#: Margin quantiles (section 2) and consistency quantiles (section 3), percent.
MARGIN_Q: tuple[int, ...] = (10, 25, 50)
CONSISTENCY_Q: tuple[int, ...] = (10, 25, 50, 75, 90)
#: Fused and single-view figures: (label, short label, key of the count, of its denominator).
FIGURES: tuple[tuple[str, str, str, str], ...] = (
    ("mines called a mine", "called", "called", "mines"),
    ("mines of the right class", "right", "right", "mines"),
    ("clutter rejected", "rejected", "rejected", "clutter"),
)
LEVELS: tuple[tuple[str, str], ...] = (("fused", "fused"), ("single_view", "single"))
#: Section 4: seeds and views per mine class of :func:`benchmarks.classify.make_views`
#: (its reporting seeds), and quick mode's.
VIEW_SEEDS: tuple[int, ...] = (10, 11, 12, 13)
VIEW_N: int = 14
QUICK_VIEW_SEEDS: tuple[int, ...] = (10,)
QUICK_VIEW_N: int = 2
#: Section 4's mask kinds, in print order.
MASKS: tuple[str, ...] = ("true", "extracted")
#: The clutter subtype each clutter model describes (the closing paragraph).
MODEL_SUBTYPE: Mapping[str, str] = {
    "torus": "tyre",
    "cuboid": "box",
    "long_cylinder": "pipe",
    "rock": "rock",
}


# ----------------------------------------------------------------------------- statistics


def rank_auc(larger: Sequence[float], smaller: Sequence[float]) -> float:
    """Probability that a value of ``larger`` exceeds one of ``smaller`` (ties count half).

    The Mann-Whitney statistic over both samples' pooled average ranks,
    ``O((n + m) log(n + m))``. Non-finite values are left out; NaN when either sample is
    then empty.

    Examples
    --------
    >>> rank_auc([3.0, 4.0], [1.0, 2.0]), rank_auc([1.0], [1.0]), rank_auc([1.0, 2.0], [2.0])
    (1.0, 0.5, 0.25)
    """
    from scipy.stats import rankdata

    a = np.asarray(larger, dtype=np.float64)
    b = np.asarray(smaller, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if not (len(a) and len(b)):
        return float("nan")
    ranks = rankdata(np.concatenate([a, b]))
    u = ranks[: len(a)].sum() - len(a) * (len(a) + 1) / 2.0
    return float(u / (len(a) * len(b)))


def truth_kinds(
    truth: Mapping[str, Any], lon: Any, lat: Any, *, gate_m: float = GATE_M
) -> np.ndarray:
    """Kind of the nearest truth object within ``gate_m`` of each position.

    A mine's class, ``clutter/<subtype>``, or ``none`` (no object within the gate).
    Positions are WGS84; distances are taken in the truth's ``crs``.
    """
    import pyproj

    lon = np.atleast_1d(np.asarray(lon, dtype=np.float64))
    lat = np.atleast_1d(np.asarray(lat, dtype=np.float64))
    objects = truth["objects"]
    kinds = np.full(len(lon), "none", dtype=object)
    if not objects or not len(lon):
        return kinds
    to_map = pyproj.Transformer.from_crs("EPSG:4326", truth["crs"], always_xy=True)
    x, y = to_map.transform(lon, lat)
    ox = np.array([o["easting"] for o in objects], dtype=np.float64)
    oy = np.array([o["northing"] for o in objects], dtype=np.float64)
    names = np.array(
        [o["class"] if o["class"] != "clutter" else f"clutter/{o['subtype']}" for o in objects],
        dtype=object,
    )
    d = np.hypot(np.asarray(x)[:, None] - ox[None, :], np.asarray(y)[:, None] - oy[None, :])
    nearest = np.argmin(d, axis=1)
    near = d[np.arange(len(lon)), nearest] <= gate_m
    kinds[near] = names[nearest[near]]
    return kinds


def _kind_order(kinds: Iterable[str]) -> list[str]:
    """Mine classes, clutter subtypes (simulator order, then any other), ``none``."""
    present = set(kinds)
    known = [*MINES, *(f"clutter/{s}" for s in SUBTYPES)]
    other = sorted(present - {*known, "none"})
    return [k for k in [*known, *other] if k in present] + (["none"] if "none" in present else [])


def _is_clutter(kinds: pd.Series) -> pd.Series:
    return kinds.astype(str).str.startswith("clutter/")


def view_margins(
    contacts: pd.DataFrame, kinds: Sequence[str], clutter_models: Sequence[str]
) -> pd.DataFrame:
    """Per classified view, each clutter model's distance minus the best mine model's.

    Parameters
    ----------
    contacts : DataFrame
        ``contacts.csv`` of a run (columns ``<model>_hausdorff_m``).
    kinds : sequence of str
        Per row of ``contacts``, its truth kind (:func:`truth_kinds`).
    clutter_models : sequence of str
        The clutter models (each must have its distance column).

    Returns
    -------
    DataFrame
        One row per view with a finite best mine distance: ``kind``, and
        ``margin_<model>`` for each model and ``margin_any`` (the smallest clutter
        model's), metres (NaN where the model's distance is not finite).
    """
    missing = [m for m in (*MINES, *clutter_models) if f"{m}_hausdorff_m" not in contacts]
    if missing:
        msg = f"contacts have no distance column of model(s) {missing}"
        raise ValueError(msg)

    def dist(model: str) -> np.ndarray:
        h = pd.to_numeric(contacts[f"{model}_hausdorff_m"], errors="coerce").to_numpy(float)
        return np.where(np.isfinite(h), h, np.nan)

    mine = np.stack([dist(m) for m in MINES])
    best = np.full(len(contacts), np.nan)
    finite = np.isfinite(mine).any(axis=0)
    best[finite] = np.nanmin(mine[:, finite], axis=0)
    out = pd.DataFrame({"kind": np.asarray(kinds, dtype=object)})
    for model in clutter_models:
        out[f"margin_{model}"] = dist(model) - best
    if clutter_models:
        margins = out[[f"margin_{m}" for m in clutter_models]].to_numpy(float)
        smallest = np.where(np.isfinite(margins), margins, np.inf).min(axis=1)
        out["margin_any"] = np.where(np.isfinite(smallest), smallest, np.nan)
    return out[finite].reset_index(drop=True)


def kind_table(
    df: pd.DataFrame, column: str, quantiles: Sequence[int], *, clutter_larger: bool
) -> list[dict[str, Any]]:
    """Per kind (and all clutter pooled): count, quantiles and AUC against the mines.

    ``clutter_larger``: the AUC is that a clutter row has the larger value (else the
    smaller); it is NaN on mine rows and ``none``.
    """
    values = pd.to_numeric(df[column], errors="coerce")
    kinds = df["kind"].astype(str)
    mine = values[kinds.isin(MINES)].to_numpy(float)

    def row(label: str, sel: pd.Series, clutter: bool) -> dict[str, Any]:
        v = values[sel].to_numpy(float)
        v = v[np.isfinite(v)]
        q = np.percentile(v, quantiles) if len(v) else np.full(len(quantiles), np.nan)
        auc = float("nan")
        if clutter:
            auc = rank_auc(v, mine) if clutter_larger else rank_auc(mine, v)
        return {
            "kind": label,
            "n": len(v),
            **{f"q{p}": x for p, x in zip(quantiles, q, strict=True)},
            "auc": auc,
        }

    rows = [row(k, kinds == k, k.startswith("clutter/")) for k in _kind_order(kinds)]
    clutter = _is_clutter(kinds)
    if clutter.any():
        rows.append(row("all clutter", clutter, True))
    return rows


def _print_kind_table(title: str, rows: list[dict[str, Any]], quantiles: Sequence[int]) -> None:
    print(f"  {title}")
    head = "".join(f"{f'q{p}':>8s}" for p in quantiles)
    print(f"    {'kind':16s} {'n':>5s}{head}{'AUC':>8s}")
    for r in rows:
        qs = "".join(f"{r[f'q{p}']:8.3f}" for p in quantiles)
        auc = "" if np.isnan(r["auc"]) else f"{r['auc']:8.3f}"
        print(f"    {r['kind']:16s} {r['n']:5d}{qs}{auc}")


def subtype_aucs(margins: pd.DataFrame, models: Sequence[str]) -> pd.DataFrame:
    """Per model and clutter subtype, the AUC that a clutter view's margin is the smaller.

    Parameters
    ----------
    margins : DataFrame
        ``kind`` and ``margin_<model>`` per view (:func:`view_margins`).
    models : sequence of str
        The models (``any`` too, if it has its column).

    Returns
    -------
    DataFrame
        One row per model and column of the table: ``model``, ``kind`` (``mines``, each
        of :data:`SUBTYPES`, ``all clutter``), ``n`` (views of the kind where the
        model's margin is finite) and ``auc`` (:func:`rank_auc` of the mine views'
        margins over the kind's; NaN on ``mines`` and where either is empty).
    """
    kinds = margins["kind"].astype(str)
    mine = kinds.isin(MINES).to_numpy()
    columns = [
        *((s, (kinds == f"clutter/{s}").to_numpy()) for s in SUBTYPES),
        ("all clutter", _is_clutter(kinds).to_numpy()),
    ]
    rows = []
    for model in models:
        values = pd.to_numeric(margins[f"margin_{model}"], errors="coerce").to_numpy(float)
        finite = np.isfinite(values)
        mines = values[mine & finite]
        rows.append({"model": model, "kind": "mines", "n": len(mines), "auc": float("nan")})
        for label, sel in columns:
            v = values[sel & finite]
            rows.append({"model": model, "kind": label, "n": len(v), "auc": rank_auc(mines, v)})
    return pd.DataFrame(rows, columns=["model", "kind", "n", "auc"])


# ----------------------------------------------------------------------------- runs


class _Capture:
    """The default fuse stage, keeping the views it is given.

    The survey step (association, fusion) runs in the client's process
    (:func:`pipeline.graph.run_survey` with a Client), so ``contacts`` is filled here;
    the leg tasks receive the stage table pickled, without the views.
    """

    def __init__(self) -> None:
        self.contacts: list[Any] = []

    def __getstate__(self) -> dict[str, Any]:
        return {"contacts": []}

    def __call__(self, contacts, labels, x, y, **kw):
        from pipeline.graph import STAGES

        self.contacts = list(contacts)
        return STAGES["fuse"](contacts, labels, x, y, **kw)


def _config(clutter_models: Sequence[str]):
    from pipeline.config import PipelineConfig

    config = PipelineConfig().replace(cache={"enabled": False})
    if clutter_models:
        config = config.replace(classify={"clutter_shapes": list(clutter_models)})
    return config


def _counts(score: Mapping[str, Any], level: str) -> dict[str, Any]:
    """Counts behind the rates of one level (``fused`` or ``single_view``) of a score."""
    m = score[level]
    n_mines = m["n_truth_mines"] if level == "fused" else m["n_mine_views_in_swath"]
    area = float(score["area_km2"])

    def count(rate: float, n: float) -> int:
        return round(rate * n) if n and np.isfinite(rate) else 0

    sub = {k: dict(v) for k, v in m["by_subtype"].items()}
    clutter = [v for k, v in sub.items() if k.startswith("clutter/")]
    return {
        "mines": n_mines,
        "called": count(m["mine_call_rate"], n_mines),
        "right": count(m["mine_correct_class_rate_all"], n_mines),
        "clutter": sum(v["n"] for v in clutter),
        "rejected": sum(v["correct"] for v in clutter),
        "false_mine": count(m["false_mine_targets_per_km2"], area),
        "area_km2": area,
        "by_subtype": sub,
    }


def _consistency(views: Sequence[Any]) -> dict[str, float] | None:
    """Sharing cost and crossing width ratio of one target's views (None: < 2 usable).

    Runs on a worker (:meth:`distributed.Client.map`).
    """
    from mlo.classify import initial_estimates
    from mlo.contact import axis_difference_deg
    from mlo.joint import JointFitError, joint_fits, joint_views

    usable = joint_views(views, min_cot=1.0)
    if len(usable) < 2:
        return None
    try:
        fits = joint_fits(usable, MINES)
    except JointFitError:  # NaN: left out of the quantiles
        cost = float("nan")
    else:
        own = np.mean([min(v.fits[k].hausdorff_m for k in MINES) for v in usable])
        cost = min(fits[k].distance_m for k in MINES) - own
    width = np.array([initial_estimates(v).shadow_width_m for v in usable])
    heading = np.array([v.geometry.heading_deg for v in usable])
    ratios = [
        max(width[i], width[j]) / min(width[i], width[j])
        for i in range(len(usable))
        for j in range(i + 1, len(usable))
        if abs(axis_difference_deg(heading[i], heading[j])) >= CROSSING_DEG
    ]
    return {
        "n_views": len(usable),
        "sharing_cost_m": float(cost) if np.isfinite(cost) else float("nan"),
        "cross_ratio": max(ratios) if ratios else float("nan"),
    }


def target_consistency(client, truth, out: Path, contacts: Sequence[Any]) -> pd.DataFrame:
    """:func:`_consistency` of every target of ``out`` decided a mine, with its truth kind."""
    targets = pd.read_csv(out / "targets.csv", dtype={"target_id": str, "contact_ids": str})
    targets = targets[targets["decision"] != "clutter"].reset_index(drop=True)
    by_id = {c.contact_id: c for c in contacts}
    views = [
        [by_id[i] for i in str(ids).split(";") if i in by_id] for ids in targets["contact_ids"]
    ]
    results = client.gather(client.map(_consistency, views, pure=False))
    kinds = truth_kinds(truth, targets["lon"], targets["lat"])
    rows = [
        {"kind": k, "decision": d, **r}
        for k, d, r in zip(kinds, targets["decision"], results, strict=True)
        if r is not None
    ]
    return pd.DataFrame(
        rows, columns=["kind", "decision", "n_views", "sharing_cost_m", "cross_ratio"]
    )


def run_variants(
    client,
    seed: int,
    result,
    work: Path,
    variants: Mapping[str, Sequence[str]],
    order: Sequence[str],
) -> dict[str, Any]:
    """Run each variant (label -> clutter models) on one simulated survey; their figures.

    Run A (empty clutter models: the defaults) also gives section 3's consistency; the
    variant with the most clutter models (C) gives section 2's margins.
    """
    from pipeline.evaluate import score_run
    from pipeline.graph import run_survey

    most = max(variants, key=lambda v: len(variants[v]))
    out: dict[str, Any] = {"seed": seed}
    for variant in order:
        folder = work / f"{variant}{seed}"
        capture = _Capture()
        start = time.perf_counter()
        summary = run_survey(
            result.paths,
            folder,
            _config(variants[variant]),
            scheduler=client,
            stages={"fuse": capture} if variant == "A" else None,
        )
        run_s = time.perf_counter() - start
        score = score_run(result.truth, folder)
        out[variant] = {
            **{level: _counts(score, level) for level, _ in LEVELS},
            "classify_s": float(summary.stage_seconds.get("classify", float("nan"))),
            "run_s": run_s,
            "failed": summary.n_failed,
        }
        if variant == "A":
            start = time.perf_counter()
            out["consistency"] = target_consistency(client, result.truth, folder, capture.contacts)
            out["consistency_s"] = time.perf_counter() - start
        if variant == most and variants[variant]:
            contacts = pd.read_csv(folder / "contacts.csv", dtype={"target_id": str})
            kinds = truth_kinds(result.truth, contacts["lon"], contacts["lat"])
            out["margins"] = view_margins(contacts, kinds, variants[variant])
    return out


def rotated(labels: Sequence[str], k: int) -> list[str]:
    """``labels`` rotated left by ``k`` (survey ``k``'s run order: none always first).

    Examples
    --------
    >>> rotated("ABC", 0), rotated("ABC", 1), rotated("ABC", 5)
    (['A', 'B', 'C'], ['B', 'C', 'A'], ['C', 'A', 'B'])
    """
    labels = list(labels)
    k %= len(labels)
    return labels[k:] + labels[:k]


# ----------------------------------------------------------------------------- single views


def _view_row(contact, kind: str, clutter_models: Sequence[str]) -> dict[str, Any]:
    """One view's decisions without and with the clutter models, and the latter's distances."""
    from mlo.classify import classify_contact
    from mlo.evidence import decide

    base = classify_contact(contact)
    fitted = classify_contact(contact, clutter_shapes=tuple(clutter_models))
    distances = {
        f"{m}_hausdorff_m": fitted.fits[m].hausdorff_m if m in fitted.fits else float("nan")
        for m in (*MINES, *clutter_models)
    }
    return {
        "kind": kind,
        "decision": decide(base.mass),
        "decision_clutter": decide(fitted.mass),
        **distances,
    }


def single_views(
    seeds: Sequence[int], n_per_mine_class: int, clutter_models: Sequence[str]
) -> tuple[pd.DataFrame, dict[str, int]]:
    """Section 4's views: each simulated view on its true and its extracted masks.

    Returns
    -------
    rows : DataFrame
        One row per view and mask kind: ``seed``, ``masks`` (``true``, ``extracted``),
        and the columns of :func:`_view_row`.
    skipped : dict of str to int
        Per mask kind, the views left out (no true shadow; no extracted shadow or
        highlight).
    """
    from benchmarks.classify import make_views, true_mask_contact
    from mlo.extract import extract_view

    rows = []
    skipped = dict.fromkeys(MASKS, 0)
    start = time.perf_counter()
    for seed in seeds:
        views = make_views(seed, n_per_mine_class)
        for i, item in enumerate(views):
            kind = item["cls"] if item["cls"] != "clutter" else f"clutter/{item['sub']}"
            view = item["view"]
            true = true_mask_contact(view, f"t{seed}-{i}")
            extracted = extract_view(
                view.snippet,
                view.geometry,
                seed_rc=tuple(view.object["center_rc"]),
                contact_id=f"x{seed}-{i}",
            )
            usable = {
                "true": bool(true.shadow_mask.any()),
                "extracted": bool(extracted.shadow_mask.any() and extracted.highlight_mask.any()),
            }
            for masks, contact in zip(MASKS, (true, extracted), strict=True):
                if not usable[masks]:
                    skipped[masks] += 1
                    continue
                rows.append(
                    {"seed": seed, "masks": masks, **_view_row(contact, kind, clutter_models)}
                )
        print(
            f"  seed {seed}: {len(views)} views simulated and classified "
            f"({time.perf_counter() - start:.0f} s so far)",
            flush=True,
        )
    return pd.DataFrame(rows), skipped


def view_decisions(rows: pd.DataFrame) -> dict[str, Any]:
    """Mines called a mine and clutter rejected, without and with the clutter models.

    ``rows``: :func:`single_views`' rows of one mask kind. Counts: ``mines``,
    ``clutter``; ``called``/``called_clutter`` (mine views not decided clutter, without
    and with), ``rejected``/``rejected_clutter`` (clutter views decided clutter), and
    ``by_subtype``: subtype -> (rejected without, with, n).
    """
    kinds = rows["kind"].astype(str)
    mine, clutter = kinds.isin(MINES), _is_clutter(kinds)
    without = rows["decision"].astype(str) == "clutter"
    with_ = rows["decision_clutter"].astype(str) == "clutter"
    by_subtype = {}
    for s in SUBTYPES:
        sel = kinds == f"clutter/{s}"
        if sel.any():
            by_subtype[s] = (int((without & sel).sum()), int((with_ & sel).sum()), int(sel.sum()))
    return {
        "mines": int(mine.sum()),
        "clutter": int(clutter.sum()),
        "called": int((mine & ~without).sum()),
        "called_clutter": int((mine & ~with_).sum()),
        "rejected": int((clutter & without).sum()),
        "rejected_clutter": int((clutter & with_).sum()),
        "by_subtype": by_subtype,
    }


# ----------------------------------------------------------------------------- printing


def _frac(k: int, n: int) -> str:
    return f"{k}/{n}" if n else "-"


def _rate(k: int, n: int) -> float:
    return k / n if n else float("nan")


def _print_survey(r: dict[str, Any], variants: Sequence[str]) -> None:
    for level, short in LEVELS:
        parts = []
        for _, short_label, k, n in FIGURES:
            cells = " | ".join(_frac(r[v][level][k], r[v][level][n]) for v in variants)
            parts.append(f"{short_label} {cells}")
        false = " | ".join(
            f"{_rate(r[v][level]['false_mine'], r[v][level]['area_km2']):.0f}" for v in variants
        )
        parts.append(f"false mine/km2 {false}")
        print(f"    {short:6s} " + "; ".join(parts))
    times = " | ".join(f"{r[v]['classify_s']:.1f}" for v in variants)
    ratios = ", ".join(
        f"{v} {r[v]['classify_s'] / r['A']['classify_s']:.2f}x" for v in variants if v != "A"
    )
    runs = " | ".join(f"{r[v]['run_s']:.0f}" for v in variants)
    failed = sum(r[v]["failed"] for v in variants)
    print(
        f"    classify s {times}{f' ({ratios})' if ratios else ''}; run s {runs}; joint fits "
        f"of section 3 {r['consistency_s']:.0f} s{f'; FAILED legs {failed}' if failed else ''}",
        flush=True,
    )


def _pool(rows: list[dict[str, Any]], variant: str, level: str) -> dict[str, Any]:
    keys = ("mines", "called", "right", "clutter", "rejected", "false_mine", "area_km2")
    pooled: dict[str, Any] = {k: sum(r[variant][level][k] for r in rows) for k in keys}
    sub: dict[str, list[int]] = {}
    for r in rows:
        for key, e in r[variant][level]["by_subtype"].items():
            pair = sub.setdefault(key, [0, 0])
            pair[0] += e["correct"]
            pair[1] += e["n"]
    pooled["by_subtype"] = sub
    return pooled


def _pooled_cell(p: Mapping[str, Any], k: str, n: str) -> str:
    """``k/n = rate``; false mine calls: ``count = rate/km2``."""
    if n == "area_km2":
        return f"{p[k]:>11d} = {_rate(p[k], p[n]):.1f}/km2"
    return f"{_frac(p[k], p[n]):>11s} = {_rate(p[k], p[n]):.3f}"


def print_figures(rows: list[dict[str, Any]], variants: Sequence[str]) -> dict[str, Any]:
    """Section 1, pooled part; returns the pooled counts and times (for the summary)."""
    pooled = {(v, level): _pool(rows, v, level) for v in variants for level, _ in LEVELS}
    names = " | ".join(variants)
    others = [v for v in variants if v != "A"]
    print(f"\n  pooled over {len(rows)} survey(s); the last column(s): the count's difference")
    print(
        f"    {'':33s} "
        + "".join(f"{v:>11s}{'':13s}" for v in variants)
        + "".join(f"{f'{v} - A':>7s}" for v in others)
    )
    for level, short in LEVELS:
        lines = [(label, k, n) for label, _, k, n in FIGURES]
        for label, k, n in [*lines, ("false mine calls", "false_mine", "area_km2")]:
            cells = "".join(f"{_pooled_cell(pooled[v, level], k, n):24s}" for v in variants)
            cells += "".join(f"{pooled[v, level][k] - pooled['A', level][k]:+7d}" for v in others)
            print(f"    {short:6s} {label:26s} {cells}")
    print(f"\n  clutter rejected per subtype, correct/n ({names})")
    width = 9 * len(variants)
    print(f"    {'subtype':10s} {'single view':>{width}s} {'fused':>{width}s}")
    for s in SUBTYPES:
        key = f"clutter/{s}"
        cells = [
            " | ".join(_frac(*pooled[v, level]["by_subtype"].get(key, [0, 0])) for v in variants)
            for level, _ in LEVELS
        ]
        print(f"    {s:10s} {cells[1]:>{width}s} {cells[0]:>{width}s}")
    times = {v: sum(r[v]["classify_s"] for r in rows) for v in variants}
    print(
        "\n  classify stage, seconds summed over the legs' tasks and the surveys: "
        + ", ".join(f"{v} {times[v]:.1f}" for v in variants)
    )
    for v in others:
        ratio = times[v] / times["A"]
        verdict = "met" if ratio <= TIME_BAR else "NOT met"
        per = [r[v]["classify_s"] / r["A"]["classify_s"] for r in rows]
        print(
            f"    {v} / A = {ratio:.2f}x (bar: at most {TIME_BAR}x: {verdict}); "
            f"per survey {min(per):.2f}x to {max(per):.2f}x"
        )
    return {"pooled": pooled, "times": times}


def print_margins(
    margins: pd.DataFrame, clutter_models: Sequence[str], *, run: str = "C"
) -> dict[str, float]:
    """Section 2; returns each model's AUC (all clutter views against all mine views)."""
    kinds = margins["kind"].astype(str)
    print(
        f"\n2. view-level margins (run {run}): {len(margins)} classified views, "
        f"{int(kinds.isin(MINES).sum())} on a mine, {int(_is_clutter(kinds).sum())} on clutter, "
        f"{int((kinds == 'none').sum())} on no object; "
        f"{int(margins['margin_any'].notna().sum())} with a clutter model's distance"
    )
    print(
        "  margin = the model's Hausdorff distance - the smallest of the mine models', m;\n"
        "  AUC: that a clutter view's margin is smaller than a mine view's (0.5: none);\n"
        "  n: views where the model has a finite distance (the clutter models are fitted only\n"
        "  on views the mine shapes decide a mine class; a model skipped has none)"
    )
    aucs = {}
    for model in [*clutter_models, "any"]:
        rows = kind_table(margins, f"margin_{model}", MARGIN_Q, clutter_larger=False)
        title = f"model {model}" if model != "any" else "any: the smallest clutter model's"
        _print_kind_table(title, rows, MARGIN_Q)
        aucs[model] = next((r["auc"] for r in rows if r["kind"] == "all clutter"), float("nan"))
    return aucs


def print_consistency(table: pd.DataFrame) -> dict[str, float]:
    """Section 3; returns each figure's AUC (all clutter targets against mine targets)."""
    kinds = table["kind"].astype(str)
    print(
        f"\n3. cross-view consistency (run A): {len(table)} targets decided a mine with >= 2 "
        f"usable views, {int(kinds.isin(MINES).sum())} on a mine, "
        f"{int(_is_clutter(kinds).sum())} on clutter, {int((kinds == 'none').sum())} on no object"
    )
    print("  AUC: that a clutter target's value is larger than a mine target's")
    aucs = {}
    for column, title in (
        (
            "sharing_cost_m",
            "sharing cost, m: min over mine classes of the joint distance "
            "- mean of the views' own best",
        ),
        (
            "cross_ratio",
            f"crossing width ratio: largest shadow-width ratio of two views "
            f">= {CROSSING_DEG:.0f} deg apart",
        ),
    ):
        rows = kind_table(table, column, CONSISTENCY_Q, clutter_larger=True)
        _print_kind_table(title, rows, CONSISTENCY_Q)
        aucs[column] = next((r["auc"] for r in rows if r["kind"] == "all clutter"), float("nan"))
    return aucs


def _seed_range(seeds: Sequence[int]) -> str:
    """``seed 10`` or ``seeds 10-13``."""
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"


def _print_section4_head(seeds: Sequence[int], n: int, clutter_models: Sequence[str]) -> None:
    print(
        f"\n4. where the shape information is lost: single views of the rich simulator "
        f"(benchmarks.classify.make_views, {_seed_range(seeds)}, {n} per mine class, "
        f"{max(1, n // 2)} per clutter kind), each on its true and its extracted masks, "
        f"classified with the defaults and with clutter_shapes = {list(clutter_models)}"
    )


def print_single_views(
    rows: pd.DataFrame, skipped: Mapping[str, int], clutter_models: Sequence[str]
) -> dict[str, Any]:
    """Section 4's tables; returns per mask kind the AUC table and the decisions."""
    print(
        "  margin = the model's Hausdorff distance - the smallest of the mine models', m;\n"
        "  AUC that a clutter view of the subtype has a smaller margin than the mine views\n"
        "  (0.5: none), over the views where the model has a finite distance (n, in brackets)"
    )
    out: dict[str, Any] = {}
    models = [*clutter_models, "any"]
    for masks in MASKS:
        sel = rows[rows["masks"] == masks] if len(rows) else rows
        if not len(sel):
            print(f"\n  {masks} masks: no views ({skipped.get(masks, 0)} left out)")
            continue
        decisions = view_decisions(sel)
        left_out = "no true shadow" if masks == "true" else "no extracted shadow or highlight"
        print(
            f"\n  {masks} masks: {len(sel)} views ({decisions['mines']} mines, "
            f"{decisions['clutter']} clutter; {skipped.get(masks, 0)} left out: {left_out})"
        )
        margins = view_margins(sel.reset_index(drop=True), sel["kind"], clutter_models)
        table = subtype_aucs(margins, models)
        columns = ["mines", *SUBTYPES, "all clutter"]
        widths = [11] * (len(columns) - 1) + [13]
        print(
            f"    {'model':14s}"
            + "".join(f"{c:>{w}s}" for c, w in zip(columns, widths, strict=True))
        )
        for model in models:
            cells = table[table["model"] == model].set_index("kind")
            line = ""
            for c, w in zip(columns, widths, strict=True):
                n, auc = int(cells.loc[c, "n"]), float(cells.loc[c, "auc"])
                line += f"{f'({n})' if np.isnan(auc) else f'{auc:.2f} ({n})':>{w}s}"
            print(f"    {model:14s}{line}")
        d = decisions
        print(
            f"    decisions, without -> with the clutter models: mines called a mine "
            f"{_rate(d['called'], d['mines']):.3f} -> {_rate(d['called_clutter'], d['mines']):.3f} "
            f"({d['called']} -> {d['called_clutter']} of {d['mines']}); clutter rejected "
            f"{_rate(d['rejected'], d['clutter']):.3f} -> "
            f"{_rate(d['rejected_clutter'], d['clutter']):.3f} "
            f"({d['rejected']} -> {d['rejected_clutter']} of {d['clutter']})"
        )
        print(
            "    clutter rejected per subtype: "
            + ", ".join(f"{s} {a} -> {b} of {n}" for s, (a, b, n) in d["by_subtype"].items())
        )
        out[masks] = {"aucs": table, "decisions": decisions}
    return out


def _auc_of(table: pd.DataFrame, model: str, kind: str) -> float:
    sel = table[(table["model"] == model) & (table["kind"] == kind)]
    return float(sel["auc"].iloc[0]) if len(sel) else float("nan")


def _kept(true: float, extracted: float) -> str:
    """How much of the true masks' separation above chance the extracted masks keep."""
    if not (np.isfinite(true) and np.isfinite(extracted)) or true <= 0.5:
        return "-"
    if extracted <= 0.5:
        return "none"
    return f"{(extracted - 0.5) / (true - 0.5):.0%}"


def _single_view_lines(views: Mapping[str, Any]) -> list[str]:
    """The closing paragraph's sentences on section 4."""
    if not all(m in views for m in MASKS):
        return ["Section 4 has too few views of a mask kind to compare true and extracted masks."]
    true, extracted = views["true"]["aucs"], views["extracted"]["aucs"]
    pairs = []
    lost, weak, kept, none = [], [], [], []
    for model in true["model"].unique():
        subtype = MODEL_SUBTYPE.get(model)
        if subtype is None:
            continue
        t, e = _auc_of(true, model, subtype), _auc_of(extracted, model, subtype)
        pairs.append(f"{model} against {subtype} {t:.2f} -> {e:.2f} (kept: {_kept(t, e)})")
        if not np.isfinite(t):
            none.append(f"{model} ({subtype})")
        elif t <= AUC_USEFUL:
            weak.append(model)
        elif np.isfinite(e) and e > AUC_USEFUL:
            kept.append(model)
        else:
            lost.append(model)
    t_all, e_all = _auc_of(true, "any", "all clutter"), _auc_of(extracted, "any", "all clutter")
    lines = [
        "On single views of the rich simulator, each clutter model's AUC against the subtype "
        "it describes, true masks -> extracted masks, and the share of the true masks' "
        f"separation above 0.5 that the extracted masks keep: {'; '.join(pairs)}; the smallest "
        f"clutter model's against all clutter {t_all:.2f} -> {e_all:.2f} "
        f"(kept: {_kept(t_all, e_all)})."
    ]
    if lost:
        lines.append(
            f"The separation of {', '.join(lost)} is there on the true masks (AUC above "
            f"{AUC_USEFUL}) and lost in extraction (at most {AUC_USEFUL} on the extracted masks)."
        )
    if kept:
        lines.append(
            f"On the extracted masks, {', '.join(kept)} keep(s) an AUC above {AUC_USEFUL}."
        )
    if weak:
        lines.append(
            f"Already on the true masks, {', '.join(weak)} separate(s) its subtype at most "
            f"{AUC_USEFUL}."
        )
    if none:
        lines.append(
            f"For {', '.join(none)} no view of the subtype, or no mine view, has the "
            "model's distance."
        )
    parts = []
    for masks in MASKS:
        d = views[masks]["decisions"]
        parts.append(
            f"{masks} masks mines called a mine {_rate(d['called'], d['mines']):.3f} -> "
            f"{_rate(d['called_clutter'], d['mines']):.3f} and clutter rejected "
            f"{_rate(d['rejected'], d['clutter']):.3f} -> "
            f"{_rate(d['rejected_clutter'], d['clutter']):.3f}"
        )
    lines.append(
        f"Fitting the clutter models changed the single-view decisions: {'; '.join(parts)}."
    )
    return lines


def _says(
    figures: dict[str, Any],
    margin_aucs: dict[str, float],
    consistency_aucs: Mapping[str, float],
    views: Mapping[str, Any] | None = None,
) -> None:
    """The closing paragraph, from the numbers."""
    pooled, times = figures["pooled"], figures["times"]
    labels = {"B": "the torus alone (B)", "C": "every clutter model (C)"}
    others = [v for v, level in pooled if level == "fused" and v != "A"]
    lines = []
    a = pooled.get(("A", "fused"))
    for v in others:
        b = pooled[v, "fused"]
        lines.append(
            f"Fitting {labels.get(v, v)} changed fused clutter rejection from "
            f"{_rate(a['rejected'], a['clutter']):.3f} to {_rate(b['rejected'], b['clutter']):.3f} "
            f"({b['rejected'] - a['rejected']:+d} of {a['clutter']} objects), mines called a mine "
            f"from {_rate(a['called'], a['mines']):.3f} to {_rate(b['called'], b['mines']):.3f} "
            f"({b['called'] - a['called']:+d}), mines of the right class "
            f"{b['right'] - a['right']:+d}, false mine calls "
            f"{b['false_mine'] - a['false_mine']:+d}."
        )
    if others:
        ratios = [
            f"{v} {times[v] / times['A']:.2f}x "
            f"({'within' if times[v] / times['A'] <= TIME_BAR else 'over'} the bar)"
            for v in others
        ]
        lines.append(
            f"Classification took, against A and the {TIME_BAR}x bar: {', '.join(ratios)}."
        )
    else:
        lines.append("Runs B and C were not made (no clutter models): section 1 shows A only.")
    finite = {k: v for k, v in margin_aucs.items() if np.isfinite(v)}
    if finite:
        best = max(finite, key=finite.__getitem__)
        good = [k for k, v in finite.items() if v > AUC_USEFUL]
        lines.append(
            f"Per survey view (run C), the best clutter-against-mine separation is {best}'s "
            f"margin (AUC {finite[best]:.3f}); "
            + (
                f"{', '.join(good)} exceed(s) {AUC_USEFUL}."
                if good
                else f"no margin's AUC exceeds {AUC_USEFUL}: a view's margin alone separates "
                "clutter from mines weakly."
            )
        )
    for name, label in (
        ("sharing_cost_m", "sharing cost"),
        ("cross_ratio", "crossing width ratio"),
    ):
        auc = consistency_aucs.get(name, float("nan"))
        if not np.isfinite(auc):
            lines.append(f"The {label} has too few clutter or mine targets for an AUC.")
            continue
        if auc > AUC_USEFUL:
            verdict = f"exceeds {AUC_USEFUL}: a usable cue among the targets fusion called a mine"
        elif auc > 0.55:
            verdict = f"is at most {AUC_USEFUL}: a weak cue"
        elif auc >= 0.45:
            verdict = "is near 0.5: no cue"
        else:
            verdict = "is below 0.5: the clutter targets are the more consistent, no cue"
        lines.append(f"Across views, the {label}'s AUC is {auc:.3f} and {verdict}.")
    if views is not None:
        lines.extend(_single_view_lines(views))
    print("\nwhat this says")
    print(textwrap.fill(" ".join(lines), width=96, initial_indent="  ", subsequent_indent="  "))


# ----------------------------------------------------------------------------- main


def _warm_up(client, work: Path, clutter_models: Sequence[str]) -> None:
    """One short survey under every shape, not counted: the workers compile the kernels.

    The shadow kernels are compiled by numba on a process's first classification
    (:func:`mlo.classify._batch_kernel`), tens of seconds in a fresh clone; without
    this the first survey's classify time would hold it. ``clutter_models``: the union
    of every variant's (C's covers B's).
    """
    from pipeline.graph import run_survey

    result, _ = _simulate(_quick_spec(0, 2), work / "warm-up")
    summary = run_survey(
        result.paths, work / "warm-up-run", _config(clutter_models), scheduler=client
    )
    print(
        f"  warm-up (not counted): a short 2-leg survey with clutter_shapes = "
        f"{list(clutter_models)}, classify "
        f"{summary.stage_seconds.get('classify', float('nan')):.1f} s",
        flush=True,
    )


def _variants() -> dict[str, tuple[str, ...]]:
    """Label -> ``[classify] clutter_shapes``: A none, B the torus, C every clutter model."""
    from mlo.shapes import CLUTTER_SHAPES

    variants: dict[str, tuple[str, ...]] = {"A": ()}
    if set(TORUS_ONLY) <= set(CLUTTER_SHAPES):
        variants["B"] = TORUS_ONLY
    if CLUTTER_SHAPES:
        variants["C"] = tuple(CLUTTER_SHAPES)
    return variants


def main(quick: bool = False) -> None:
    from mlo.sim.simulate import survey_spec

    seeds = QUICK_SEEDS if quick else SEEDS
    view_seeds, view_n = (QUICK_VIEW_SEEDS, QUICK_VIEW_N) if quick else (VIEW_SEEDS, VIEW_N)
    variants = _variants()
    labels = list(variants)
    # every variant's clutter models, in C's order (the warm-up's and section 4's)
    every = tuple(dict.fromkeys(m for v in reversed(labels) for m in variants[v]))
    command = f"python -m benchmarks clutter{' --quick' if quick else ''}"
    print(
        f"{command}: {'short 2-leg' if quick else 'built-in'} surveys, seeds "
        f"{seeds[0]}-{seeds[-1]}; 2 workers, cache off; "
        + "; ".join(
            f"{v}: " + (f"[classify] clutter_shapes = {list(m)}" if m else "defaults")
            for v, m in variants.items()
        )
    )
    print(f"\n1. fused and single-view figures per survey ({' | '.join(labels)})")
    rows = []
    margins, consistency = [], []
    cluster, client = _cluster(2)
    try:
        with tempfile.TemporaryDirectory(prefix="mlo-bench-clutter-") as tmp:
            work = Path(tmp)
            _warm_up(client, work, every)
            for k, seed in enumerate(seeds):
                spec = _quick_spec(seed, 2) if quick else survey_spec(seed=seed)
                result, sim_s = _simulate(spec, work / f"sim{seed}")
                order = rotated(labels, k)
                r = run_variants(client, seed, result, work, variants, order)
                print(
                    f"  seed {seed}: {len(result.paths)} legs, {len(result.truth['objects'])} "
                    f"objects, simulated in {sim_s:.0f} s; run order {' '.join(order)}"
                )
                _print_survey(r, labels)
                rows.append(r)
                consistency.append(r.pop("consistency"))
                if "margins" in r:
                    margins.append(r.pop("margins"))
    finally:
        client.close()
        cluster.close()
    figures = print_figures(rows, labels)
    margin_aucs = {}
    if margins:
        margin_aucs = print_margins(
            pd.concat(margins, ignore_index=True), variants[labels[-1]], run=labels[-1]
        )
    consistency_aucs = print_consistency(pd.concat(consistency, ignore_index=True))
    views = None
    if every:
        _print_section4_head(view_seeds, view_n, every)
        view_rows, skipped = single_views(view_seeds, view_n, every)
        views = print_single_views(view_rows, skipped, every)
    _says(figures, margin_aucs, consistency_aucs, views)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="python -m benchmarks.clutter", description=__doc__)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="two short 2-leg surveys; the single views of one seed, 2 per mine class",
    )
    main(quick=parser.parse_args().quick)

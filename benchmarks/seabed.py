"""Detection and false-alarm control on seabed families: calibrated on some, reported on others.

Surveys of :func:`mlo.sim.simulate.survey_spec` with a seabed ``family``
(:data:`mlo.sim.families.SEABED_FAMILIES`: rock outcrops with ledges and mounds,
boulder fields, sand waves, mud, ...), each with glass-fibre (faint) and deeply
buried mines, run through :func:`pipeline.graph.run_survey` on a 2-worker cluster and
scored by :func:`pipeline.evaluate.score_run`.

The families are split in two. The seabed-adaptive settings (``[detect]
false_alarms_per_km2``, the coverage mask, ``[fuse] seabed_weight``) were chosen on
the **calibration** families only; the **held-out** families chose nothing, and
their figures are the ones that say how the tool does on a seabed it has not seen.
Each survey runs twice, side by side in one run: with the defaults, and with those
settings off (the 0.5 detector: fixed threshold, no coverage mask, no seabed
evidence).

Printed per survey, then pooled per group with the issue's targets beside:
fused and single-view false mine calls per km2 (targets or views on no object
decided a mine class), mines called a mine, mines of the right class, clutter
rejected, faint mines found (:func:`_faint_mines`: echo at most 1.5x the seabed
around, or none, in most views; found when a fused target decided a mine lies within
the 5 m gate) and glass-fibre mines found, contacts per km2 and run time per km2; then
the real Scotsman leg (every mine call there is false). Under each pooled line, where
its mines were lost (:func:`benchmarks._losses.mine_losses`: the furthest stage any view
of each mine reached, from no contact to a mine call within the gate; the scoring's
one-to-one matching can give a mine called there to a nearer clutter-decided target).

``python -m benchmarks seabed [--quick]``: about 40 minutes on 2 cores (12 surveys,
two runs each); quick: one short survey per group.

``python -m benchmarks.seabed --calibrate [--quick]`` prints the sweep that chose the
defaults, on the calibration families only (one survey each, seeds
:data:`CALIBRATION_SEEDS`): each ``false_alarms_per_km2`` of
:data:`RATES` with each ``seabed_weight`` of :data:`WEIGHTS` (detection run once per
rate, fusion once per weight from the cached classification), pooled.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._losses import format_losses, mine_losses
from benchmarks.pipeline import _cluster

#: Families whose surveys chose the seabed-adaptive defaults.
CALIBRATION_FAMILIES: tuple[str, ...] = ("flat_sand", "rippled", "mud")
#: Families that chose nothing: the figures that count.
HELD_OUT_FAMILIES: tuple[str, ...] = ("rock_outcrop", "boulder_field", "mixed")
#: Seeds per family (the survey's scene, objects and seabed draw).
SEEDS: tuple[int, ...] = (301, 302)
#: The settings off: the detector and fusion of 0.5.0.
OFF: dict[str, dict[str, Any]] = {
    "detect": {"use_coverage": False, "false_alarms_per_km2": None},
    "fuse": {"seabed_weight": None},
}
FAINT_ECHO = 1.5
#: The calibration sweep's seed of each calibration family (none is a reported seed).
CALIBRATION_SEEDS: tuple[int, ...] = (311, 312, 313)
#: The calibration sweep's ``[detect] false_alarms_per_km2`` and ``[fuse] seabed_weight``.
RATES: tuple[float | None, ...] = (None, 100.0, 300.0, 1000.0)
WEIGHTS: tuple[float | None, ...] = (None, 0.3, 0.5, 0.7)
SCOTSMAN = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "scotsman"


def _faint_mines(truth: dict[str, Any]) -> list[int]:
    """Indices of the mines whose echo is faint in most of their in-swath views.

    A view is faint when its echo is at most :data:`FAINT_ECHO` x the seabed around
    (the truth's ``echo_ratio``) or when the renderer gave the object no highlight
    pixel at all (``highlight_px`` 0): the truth's ratio is taken over highlight
    pixels, which are at least the seabed's level by definition, so a mine that
    returns almost nothing still reads about 1.5-2 there.
    """
    out = []
    for i, o in enumerate(truth["objects"]):
        if o["class"] == "clutter":
            continue
        views = [v for v in o.get("views", []) if v.get("in_swath") and "echo_ratio" in v]
        faint = [
            v.get("highlight_px") == 0 or (v["echo_ratio"] or np.inf) <= FAINT_ECHO for v in views
        ]
        if faint and np.mean(faint) > 0.5:
            out.append(i)
    return out


def _glass_fibre(truth: dict[str, Any]) -> list[int]:
    return [
        i
        for i, o in enumerate(truth["objects"])
        if o["class"] != "clutter" and o.get("material") == "glass_fibre"
    ]


def _found(truth: dict[str, Any], score: dict[str, Any], out: Path, chosen: list[int]) -> int:
    """How many of the ``chosen`` objects a fused target decided a mine lies on."""
    import pandas as pd

    ids = {truth["objects"][i].get("id", str(i)) for i in chosen}
    targets = pd.read_csv(out / "targets.csv", dtype={"target_id": str}).set_index("target_id")
    return len(
        {
            m["object"]
            for m in score["fused"]["matches"]
            if m["object"] in ids and targets.loc[m["target"], "decision"] != "clutter"
        }
    )


def _row(family, seed, variant, result, summary, score, out, run_s) -> dict[str, Any]:
    f, s = score["fused"], score["single_view"]
    area = float(score["area_km2"])
    faint, glass = _faint_mines(result.truth), _glass_fibre(result.truth)
    return {
        "family": family,
        "seed": seed,
        "variant": variant,
        "area_km2": area,
        "n_mines": f["n_truth_mines"],
        "n_clutter": f["n_truth_clutter"],
        "fused_false_mine_km2": f["false_mine_targets_per_km2"],
        "single_false_mine_km2": s["false_mine_targets_per_km2"],
        "mine_call": f["mine_call_rate"],
        "single_mine_call": s["mine_call_rate"],
        "right_class": f["mine_correct_class_rate_all"],
        "clutter_rejected": f["clutter_rejection"],
        "faint_found": _found(result.truth, score, out, faint),
        "n_faint": len(faint),
        "glass_found": _found(result.truth, score, out, glass),
        "n_glass": len(glass),
        "contacts_km2": summary.n_contacts / area if area else float("nan"),
        "run_s": run_s,
        "excluded_km2": summary.coverage.get("total", 0.0),
        "losses": mine_losses(result.truth, out),
    }


def _config(variant: str):
    from pipeline.config import PipelineConfig

    config = PipelineConfig().replace(cache={"enabled": False})
    return config if variant == "defaults" else config.replace(**OFF)


def _print_row(r: dict[str, Any]) -> None:
    print(
        f"  {r['family']:14s} {r['seed']:4d} {r['variant']:8s} "
        f"false mine/km2 fused {r['fused_false_mine_km2']:6.0f} single "
        f"{r['single_false_mine_km2']:6.0f}; mines called {r['mine_call']:.3f} (single "
        f"{r['single_mine_call']:.3f}), right class {r['right_class']:.3f}, clutter "
        f"rejected {r['clutter_rejected']:.3f}; faint found {r['faint_found']}/{r['n_faint']}, "
        f"glass-fibre {r['glass_found']}/{r['n_glass']}; "
        f"contacts/km2 {r['contacts_km2']:6.0f}; run {r['run_s']:5.1f} s",
        flush=True,
    )


def _pooled(rows: list[dict[str, Any]]) -> dict[str, float]:
    area = sum(r["area_km2"] for r in rows)
    mines = sum(r["n_mines"] for r in rows)
    clutter = sum(r["n_clutter"] for r in rows)

    def per_km2(key: str) -> float:
        return sum(r[key] * r["area_km2"] for r in rows) / area

    def per_mine(key: str, n: str = "n_mines") -> float:
        total = sum(r[n] for r in rows)
        return sum(r[key] * r[n] for r in rows) / total if total else float("nan")

    n_faint = sum(r["n_faint"] for r in rows)
    n_glass = sum(r["n_glass"] for r in rows)
    return {
        "surveys": len(rows),
        "mines": mines,
        "clutter": clutter,
        "fused_false_mine_km2": per_km2("fused_false_mine_km2"),
        "single_false_mine_km2": per_km2("single_false_mine_km2"),
        "mine_call": per_mine("mine_call"),
        "single_mine_call": per_mine("single_mine_call"),
        "right_class": per_mine("right_class"),
        "clutter_rejected": per_mine("clutter_rejected", "n_clutter"),
        "faint_found": sum(r["faint_found"] for r in rows) / n_faint if n_faint else float("nan"),
        "n_faint": n_faint,
        "glass_found": sum(r["glass_found"] for r in rows) / n_glass if n_glass else float("nan"),
        "n_glass": n_glass,
        "contacts_km2": per_km2("contacts_km2"),
        "run_s_per_km2": sum(r["run_s"] for r in rows) / area,
        "losses": sum((r["losses"] for r in rows), Counter()),
    }


def _print_pooled(label: str, p: dict[str, float]) -> None:
    print(
        f"  {label:28s} {p['surveys']:2d} surveys, {p['mines']} mines, {p['clutter']} clutter: "
        f"false mine calls/km2 fused {p['fused_false_mine_km2']:.0f} (target <= 20) single "
        f"{p['single_false_mine_km2']:.0f}; mines called {p['mine_call']:.3f} (>= 0.97; single "
        f"{p['single_mine_call']:.3f}); right class {p['right_class']:.3f}; clutter rejected "
        f"{p['clutter_rejected']:.3f}; faint mines found {p['faint_found']:.3f} of "
        f"{p['n_faint']} (>= 0.90), glass-fibre {p['glass_found']:.3f} of {p['n_glass']}; "
        f"contacts/km2 {p['contacts_km2']:.0f}; "
        f"run {p['run_s_per_km2']:.0f} s/km2",
        flush=True,
    )
    print(f"  {'':28s} where the mines were lost: {format_losses(p['losses'])}", flush=True)


def _spec(seed: int, family: str, quick: bool):
    from mlo.sim.simulate import survey_spec

    spec = survey_spec(seed=seed, family=family)
    if quick:
        spec = dataclasses.replace(
            survey_spec(seed=seed, legs=2, objects=8, family=family),
            line_length_m=60.0,
            line_spacing_m=25.0,
            object_area_m=(20.0, 20.0),
            min_separation_m=6.0,
        )
    return spec


def run_surveys(work: Path, families, seeds, variants, *, quick: bool, client) -> list[dict]:
    """Simulate and run every (family, seed) under every variant; a row each."""
    from mlo.sim.simulate import simulate_survey
    from pipeline.evaluate import score_run
    from pipeline.graph import run_survey

    rows = []
    for family in families:
        for seed in seeds:
            folder = work / f"{family}-{seed}"
            result = simulate_survey(_spec(seed, family, quick), folder / "legs")
            for variant in variants:
                out = folder / variant
                start = time.perf_counter()
                summary = run_survey(result.paths, out, _config(variant), scheduler=client)
                run_s = time.perf_counter() - start
                score = score_run(result.truth, out)
                row = _row(family, seed, variant, result, summary, score, out, run_s)
                rows.append(row)
                _print_row(row)
    return rows


def scotsman(work: Path, variants, client) -> None:
    """Every mine call on the real Scotsman leg is false: per km2, fused and single view."""
    import pandas as pd

    from pipeline.graph import run_survey

    path = SCOTSMAN / "scotsman-iver2.xtf"
    if not path.exists():
        print(f"  Scotsman leg not found at {path}: skipped")
        return
    for variant in variants:
        out = work / f"scotsman-{variant}"
        summary = run_survey([path], out, _config(variant), scheduler=client)
        area = summary.coverage.get("data", float("nan"))
        targets = pd.read_csv(out / "targets.csv")
        contacts = pd.read_csv(out / "contacts.csv")
        n_fused = int((targets["decision"] != "clutter").sum())
        n_single = int((contacts["decision"] != "clutter").sum())
        print(
            f"  scotsman {variant:8s}: {summary.n_contacts} contacts, {len(targets)} targets on "
            f"{area:.4f} km2; mine calls fused {n_fused} ({n_fused / area:.0f} per km2), single "
            f"view {n_single} ({n_single / area:.0f} per km2)",
            flush=True,
        )


def calibrate(quick: bool = False) -> None:
    """The sweep of :data:`RATES` x :data:`WEIGHTS` on the calibration families, pooled."""
    from mlo.sim.simulate import simulate_survey
    from pipeline.config import PipelineConfig
    from pipeline.evaluate import score_run
    from pipeline.graph import run_survey

    families = CALIBRATION_FAMILIES[:1] if quick else CALIBRATION_FAMILIES
    cluster, client = _cluster(2)
    rows: dict[tuple[Any, Any], list[dict[str, Any]]] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="mlo-bench-seabed-cal-") as tmp:
            work = Path(tmp)
            for k, family in enumerate(families):
                for seed in (CALIBRATION_SEEDS[k],):
                    folder = work / f"{family}-{seed}"
                    result = simulate_survey(_spec(seed, family, quick), folder / "legs")
                    for rate in RATES:
                        for weight in WEIGHTS:
                            config = PipelineConfig().replace(
                                detect={"false_alarms_per_km2": rate},
                                fuse={"seabed_weight": weight},
                            )
                            out = folder / f"rate{rate}"  # one cache per rate: fusion reruns
                            start = time.perf_counter()
                            summary = run_survey(result.paths, out, config, scheduler=client)
                            run_s = time.perf_counter() - start
                            score = score_run(result.truth, out)
                            row = _row(
                                family, seed, f"{rate}/{weight}", result, summary, score, out, run_s
                            )
                            rows.setdefault((rate, weight), []).append(row)
                    print(f"  {family} {seed} done", flush=True)
    finally:
        client.close()
        cluster.close()
    print("calibration families, pooled: false_alarms_per_km2 / seabed_weight")
    for (rate, weight), chosen in rows.items():
        _print_pooled(f"{rate} / {weight}", _pooled(chosen))


def main(quick: bool = False) -> None:
    variants = ("defaults", "off")
    seeds = SEEDS[:1] if quick else SEEDS
    groups = {
        "calibration": CALIBRATION_FAMILIES[:1] if quick else CALIBRATION_FAMILIES,
        "held out": HELD_OUT_FAMILIES[:1] if quick else HELD_OUT_FAMILIES,
    }
    cluster, client = _cluster(2)
    try:
        with tempfile.TemporaryDirectory(prefix="mlo-bench-seabed-") as tmp:
            work = Path(tmp)
            rows = {}
            for group, families in groups.items():
                print(f"{group} families: {', '.join(families)}")
                rows[group] = run_surveys(
                    work, families, seeds, variants, quick=quick, client=client
                )
            print("pooled (per group and variant; rates pooled over mines / clutter / area)")
            for group, group_rows in rows.items():
                for variant in variants:
                    chosen = [r for r in group_rows if r["variant"] == variant]
                    _print_pooled(f"{group}, {variant}", _pooled(chosen))
                for family in groups[group]:
                    for variant in variants:
                        chosen = [
                            r
                            for r in group_rows
                            if (r["family"], r["variant"]) == (family, variant)
                        ]
                        _print_pooled(f"  {family}, {variant}", _pooled(chosen))
            print("real data")
            scotsman(work, variants, client)
    finally:
        client.close()
        cluster.close()


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="python -m benchmarks.seabed", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one short survey per group")
    parser.add_argument(
        "--calibrate", action="store_true", help="the sweep that chose the defaults"
    )
    args = parser.parse_args()
    (calibrate if args.calibrate else main)(quick=args.quick)

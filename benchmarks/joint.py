"""The joint multi-view fits: what they change and what they cost, side by side.

The built-in survey (:func:`mlo.sim.simulate.default_survey`) simulated with the
pipeline benchmark's 5 seeds is run through :func:`pipeline.graph.run_survey` on one
2-worker cluster with three fusion configurations, each survey's three runs one after
the other (so that they see the same load):

- ``views only``: no joint fits (``[fuse] joint_weight = "none"``);
- ``cylinder``: the joint fits' cylinder evidence alone (``joint_round_weight = "none"``);
- ``default``: both the cylinder and the sphere-against-cone evidence
  (:func:`pipeline.fuse.joint_cylinder_mass`, :func:`pipeline.fuse.joint_round_mass`).

Per configuration: the fused metrics (mean over the seeds), the targets fitted, the
fuse stage's seconds (the joint fits are nearly all of it) and the whole run's. Against
``views only``, object by object: mines whose fused class went wrong -> right and right
-> wrong, clutter objects newly rejected and newly called mines, with the exact sign
test's p. Nothing else differs between the runs (same legs, same detections).

``python -m benchmarks joint [--quick]``; quick mode: one seed of a short 3-leg survey,
the legs' stages computed once for the three configurations (a shared cache).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.pipeline import METRICS, _cluster, _quick_spec, _simulate, simulate_seeds

CONFIGS = (
    ("views only", {"joint_weight": None}),
    ("cylinder", {"joint_round_weight": None}),
    ("default", {}),
)


def _decisions(truth, targets, score) -> dict[str, tuple[str, str]]:
    """Object id -> (true class, fused decision) of the objects matched to a target.

    ``targets`` is the run's targets.csv indexed by ``target_id``.
    """
    objects = {o["id"]: o for o in truth["objects"]}
    return {
        m["object"]: (objects[m["object"]]["class"], str(targets.loc[m["target"], "decision"]))
        for m in score["fused"]["matches"]
    }


def _paired(base: dict, other: dict) -> dict[str, int]:
    counts = {"mines wrong->right": 0, "mines right->wrong": 0}
    counts.update({"clutter newly rejected": 0, "clutter newly a mine": 0})
    for key in base.keys() & other.keys():
        cls, a = base[key]
        _, b = other[key]
        if cls != "clutter":
            counts["mines wrong->right"] += (a != cls) and (b == cls)
            counts["mines right->wrong"] += (a == cls) and (b != cls)
        else:
            counts["clutter newly rejected"] += (a != "clutter") and (b == "clutter")
            counts["clutter newly a mine"] += (a == "clutter") and (b != "clutter")
    return counts


def compare(surveys, work: Path, *, quick: bool = False) -> None:
    """Run every survey with every configuration; print metrics, cost and paired changes.

    ``quick`` (the smoke test): the three runs of a survey share one cache, so that the
    second and third reuse the legs' detections and classifications (which the
    configurations do not change), and no mosaics nor review page are written; the
    fuse stage's seconds are still measured, the whole runs' are not comparable.
    """
    import pandas as pd
    from scipy.stats import binomtest

    from pipeline.config import PipelineConfig
    from pipeline.evaluate import score_run
    from pipeline.graph import run_survey

    scores = {name: [] for name, _ in CONFIGS}
    decisions = {name: {} for name, _ in CONFIGS}
    cost = {name: {"fuse": 0.0, "run": 0.0, "fitted": 0} for name, _ in CONFIGS}
    cluster, client = _cluster(2)
    try:
        for seed, result, _ in surveys:
            for name, fuse in CONFIGS:
                config = PipelineConfig().replace(cache={"enabled": quick}, fuse=fuse)
                if quick:
                    config = config.replace(report={"mosaic": False, "review": False})
                out = work / f"run-{seed}-{name.replace(' ', '_')}"
                cache = work / f"cache-{seed}" if quick else None
                start = time.perf_counter()
                summary = run_survey(result.paths, out, config, scheduler=client, cache_dir=cache)
                cost[name]["run"] += time.perf_counter() - start
                cost[name]["fuse"] += summary.stage_seconds.get("fuse", 0.0)
                score = score_run(result.truth, out)
                scores[name].append(score)
                targets = pd.read_csv(out / "targets.csv").set_index("target_id")
                for key, value in _decisions(result.truth, targets, score).items():
                    decisions[name][(seed, key)] = value
                cost[name]["fitted"] += int((targets["joint_fit"] == "fitted").sum())
    finally:
        client.close()
        cluster.close()
    print(f"\n{len(surveys)} survey(s), 2 workers; fused metrics, mean over the surveys")
    if quick:
        print("  (quick: the legs' stages computed by the first run only, reused by the others)")
    header = f"  {'metric':32s}" + "".join(f"{name:>14s}" for name, _ in CONFIGS)
    print(header)
    for key, label in METRICS:
        values = [np.nanmean([s["fused"][key] for s in scores[name]]) for name, _ in CONFIGS]
        print(f"  {label:32s}" + "".join(f"{v:14.3f}" for v in values))
    for what, fmt in (("fitted", "{:14d}"), ("fuse", "{:14.1f}"), ("run", "{:14.1f}")):
        label = {
            "fitted": "targets jointly fitted",
            "fuse": "fuse stage s (all surveys)",
            "run": "run s (all surveys)",
        }[what]
        print(f"  {label:32s}" + "".join(fmt.format(cost[n][what]) for n, _ in CONFIGS))
    base = decisions["views only"]
    for name, _ in CONFIGS[1:]:
        c = _paired(base, decisions[name])
        gain, loss = c["mines wrong->right"], c["mines right->wrong"]
        p = binomtest(gain, gain + loss).pvalue if gain + loss else 1.0
        print(
            f"  {name} against views only: mines {gain} wrong->right, {loss} right->wrong "
            f"(sign test p = {p:.2f}); clutter {c['clutter newly rejected']} newly rejected, "
            f"{c['clutter newly a mine']} newly called a mine"
        )


def main(quick: bool = False) -> None:
    with tempfile.TemporaryDirectory(prefix="mlo-bench-joint-") as tmp:
        work = Path(tmp)
        if quick:
            result, sim_s = _simulate(_quick_spec(1, 3), work / "quick")  # 2 lines, 1 cross
            compare([(1, result, sim_s)], work, quick=True)
            return
        compare(simulate_seeds(work), work)


if __name__ == "__main__":
    main()

"""The whole pipeline: accuracy of ``mlo demo`` over seeds, and scaling with legs and workers.

Accuracy
    The built-in survey (:func:`mlo.sim.simulate.default_survey`, 6 legs, 24 objects)
    simulated with several seeds, run through :func:`pipeline.graph.run_survey` on the
    XTF files exactly as ``mlo demo`` does (2 workers), and scored with
    :func:`pipeline.evaluate.score_run`: fused targets against single views, mean,
    standard deviation, min and max over the seeds, and the fused rates pooled over the
    seeds with Wilson 95 % intervals. Surveys differ a lot (the correct-class rate by
    about 0.08 from seed to seed): ``python -m benchmarks accuracy`` runs 25 seeds.
Scaling
    Wall time of :func:`run_survey` (cache off) on 1, 2, 4 and 8 legs of one survey,
    with 1 and 2 single-threaded workers of a :class:`distributed.LocalCluster`,
    measured side by side in this run (the cluster's start-up and the workers' first
    imports are not counted); the time per leg, a linear fit, the speed-up of 2
    workers over 1, and the largest resident memory of any worker during the run,
    which should stay that of one leg whatever the number of legs.

``python -m benchmarks pipeline [--quick]``; quick mode: one seed of a 2-leg survey
with short lines, scaling on its 2 legs with 1 and 2 workers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

METRICS = (
    ("mine_detection_rate", "mine detection rate"),
    ("mine_correct_class_rate_all", "mines of the correct class"),
    ("mine_call_rate", "mines called a mine"),
    ("mine_not_mine_accuracy", "mine / not-mine accuracy"),
    ("clutter_rejection", "clutter rejection"),
    ("false_mine_targets_per_km2", "false mine calls per km2"),
    ("localisation_median_m", "localisation median (m)"),
)

_STAGE_MODULES = (
    "mlo.io",
    "mlo.preprocess",
    "mlo.detect",
    "mlo.extract",
    "mlo.classify",
    "mlo.geo",
    "mlo.evidence",
    "pipeline.associate",
    "pipeline.fuse",
)


class _PeakMemory:
    """Largest resident memory of some processes, sampled every 50 ms in a thread.

    (A worker's own ``ru_maxrss`` would not do: a forked worker starts with its
    parent's.)
    """

    def __init__(self, pids):
        import psutil

        self._procs = [psutil.Process(pid) for pid in pids]
        self.peak_mib = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        import psutil

        while not self._stop.is_set():
            for proc in self._procs:
                with contextlib.suppress(psutil.Error):  # a worker that has just exited
                    self.peak_mib = max(self.peak_mib, proc.memory_info().rss / 2**20)
            self._stop.wait(0.05)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def _warm_up() -> None:
    """Import every stage's modules (a fresh worker's first task would pay for it)."""
    for name in _STAGE_MODULES:
        importlib.import_module(name)


def _cluster(workers: int, **kwargs):
    """A warmed-up :func:`pipeline.graph.local_cluster` (``mlo run``'s) and its client."""
    from distributed import Client

    from pipeline.graph import local_cluster

    cluster = local_cluster(workers, **kwargs)
    client = Client(cluster)
    client.run(_warm_up)
    return cluster, client


def _measured_run(paths, out: Path, scheduler, config=None):
    """``(summary, wall seconds, peak MiB)`` of one :func:`pipeline.graph.run_survey`.

    ``scheduler``: a connected Client (the peak is its workers' largest resident memory)
    or a local scheduler name (this process's). ``config`` default: cache off.
    """
    from pipeline.config import PipelineConfig
    from pipeline.graph import run_survey

    if config is None:
        config = PipelineConfig().replace(cache={"enabled": False})
    local = isinstance(scheduler, str)
    pids = [os.getpid()] if local else list(scheduler.run(os.getpid).values())
    with _PeakMemory(pids) as memory:
        start = time.perf_counter()
        summary = run_survey(paths, out, config, scheduler=scheduler)
        wall = time.perf_counter() - start
    return summary, wall, memory.peak_mib


def _quick_spec(seed: int, legs: int):
    from mlo.sim.simulate import survey_spec

    return dataclasses.replace(
        survey_spec(seed=seed, legs=legs, objects=6),
        line_length_m=40.0,
        line_spacing_m=20.0,
        object_area_m=(12.0, 12.0),
        min_separation_m=6.0,
    )


def _simulate(spec, folder: Path):
    from mlo.sim.simulate import simulate_survey

    start = time.perf_counter()
    result = simulate_survey(spec, folder)
    return result, time.perf_counter() - start


#: Seeds of the built-in survey that the accuracy benchmarks run (the first is the demo's).
SEEDS = (20260614, 1, 2, 3, 4)


def iter_seeds(work: Path, seeds=SEEDS):
    """``(seed, simulated survey, seconds)`` of the built-in survey, one seed at a time."""
    from mlo.sim.simulate import survey_spec

    for seed in seeds:
        result, sim_s = _simulate(survey_spec(seed=seed), work / f"sim{seed}")
        yield seed, result, sim_s


def simulate_seeds(work: Path, seeds=SEEDS) -> list:
    """``[(seed, simulated survey, seconds)]`` of the built-in survey for each seed."""
    return list(iter_seeds(work, seeds))


def accuracy(surveys, work: Path) -> None:
    """Score each (seed, simulated survey) on a 2-worker cluster; print the spread.

    ``surveys``: any iterable (e.g. :func:`iter_seeds`, which simulates each survey
    when its turn comes).
    """
    from pipeline.config import PipelineConfig
    from pipeline.evaluate import score_run
    from pipeline.graph import run_survey

    config = PipelineConfig().replace(cache={"enabled": False})
    rows = []
    print("accuracy, 2 workers, seed by seed")
    cluster, client = _cluster(2)
    try:
        for seed, result, sim_s in surveys:
            out = work / f"seed{seed}"
            start = time.perf_counter()
            summary = run_survey(result.paths, out, config, scheduler=client)
            run_s = time.perf_counter() - start
            score = score_run(result.truth, out)
            rows.append(score)
            f, s = score["fused"], score["single_view"]
            print(
                f"  seed {seed}: {len(result.paths)} legs, {len(result.truth['objects'])} objects, "
                f"{summary.n_contacts} contacts, {summary.n_targets} targets; simulate "
                f"{sim_s:.1f} s, run {run_s:.1f} s; mines of the correct class fused "
                f"{f['mine_correct_class_rate_all']:.3f} / single "
                f"{s['mine_correct_class_rate_all']:.3f}",
                flush=True,
            )
    finally:
        client.close()
        cluster.close()
    head = f"{'fused: mean +- sd [min, max]':>34s}   {'single view: mean +- sd':>24s}"
    print(f"\n  over {len(rows)} seed(s)")
    print(f"  {'metric':28s} {head}")
    for key, label in METRICS:
        fused = np.array([r["fused"][key] for r in rows], dtype=float)
        single = np.array([r["single_view"][key] for r in rows], dtype=float)
        print(
            f"  {label:28s} {np.nanmean(fused):9.3f} +- {np.nanstd(fused):6.3f} "
            f"[{np.nanmin(fused):.3f}, {np.nanmax(fused):.3f}]   "
            f"{np.nanmean(single):10.3f} +- {np.nanstd(single):6.3f}"
        )
    _print_errors(rows)


def _print_errors(rows) -> None:
    """Fused confusion and per-subtype success summed over the seeds (where the errors are)."""
    from mlo.evidence import FRAME

    columns = (*FRAME, "missed")
    confusion = {
        cls: {c: sum(r["fused"]["confusion"][cls].get(c, 0) for r in rows) for c in columns}
        for cls in FRAME
    }
    print("\n  fused confusion over all seeds (rows: truth, columns: decision)")
    print("  " + " " * 9 + "".join(f"{c:>9s}" for c in columns))
    for cls in FRAME:
        print(f"  {cls:9s}" + "".join(f"{confusion[cls][c]:9d}" for c in columns))
    totals: dict[str, list[int]] = {}
    for r in rows:
        for key, entry in r["fused"]["by_subtype"].items():
            pair = totals.setdefault(key, [0, 0])
            pair[0] += entry["correct"]
            pair[1] += entry["n"]
    print(
        "  correct per class/subtype: "
        + ", ".join(f"{k} {c}/{n}" for k, (c, n) in sorted(totals.items()))
    )
    _print_pooled(confusion)


def _print_pooled(confusion) -> None:
    """Rates of the confusion summed over the seeds, with Wilson 95 % intervals.

    The spread over the seeds says how surveys differ; the interval says what the
    pooled count can resolve (the 65 mines of 5 seeds cannot tell 0.83 from 0.90).
    """
    from scipy.stats import binomtest

    from mlo.contact import CLASSES

    def count(truth, decisions):
        return sum(confusion[t][d] for t in truth for d in decisions)

    def total(truth):  # missed objects included, as in the "_all" rates
        return sum(sum(confusion[t].values()) for t in truth)

    pooled = (
        ("mines of the correct class", sum(count([c], [c]) for c in CLASSES), total(CLASSES)),
        ("mines called a mine", count(CLASSES, CLASSES), total(CLASSES)),
        ("clutter rejection", count(["clutter"], ["clutter"]), total(["clutter"])),
    )
    print("  pooled over the seeds (fused; Wilson 95 % interval):")
    for label, k, n in pooled:
        if n:
            ci = binomtest(k, n).proportion_ci(method="wilson")
            print(f"    {label:28s} {k:4d} / {n:<4d} = {k / n:.3f} [{ci.low:.3f}, {ci.high:.3f}]")


def scaling(result, leg_counts, runs, work: Path) -> None:
    """Wall time and worker peak memory for each (workers, legs) in ``runs``."""
    from distributed import get_task_stream

    pings = [leg["n_pings"] for leg in result.truth["legs"]]
    print(
        f"\nscaling: legs of {int(np.mean(pings))} pings x {result.legs[0].sizes['sample']} "
        "samples x 2 sides; cache off; seconds of run_survey only"
    )
    times: dict[tuple[int, int], float] = {}
    print(
        "  (task s: time spent in tasks summed over workers; when it grows with the number\n"
        "  of workers, the tasks are competing for the CPU, e.g. with other programs)"
    )
    print(
        f"  {'workers':>7s} {'legs':>5s} {'wall s':>8s} {'s / leg':>8s} {'task s':>8s} "
        f"{'peak worker MiB':>16s} {'load avg':>9s}"
    )
    for workers, k in runs:
        cluster, client = _cluster(workers)
        try:
            with get_task_stream(client) as stream:
                summary, wall, peak_mib = _measured_run(
                    result.paths[:k], work / f"scale-w{workers}-l{k}", client
                )
        finally:
            client.close()
            cluster.close()
        if summary.n_failed:
            print(f"  failures: {summary.failures}")
        busy = sum(
            ss["stop"] - ss["start"]
            for task in stream.data
            for ss in task["startstops"]
            if ss["action"] == "compute"
        )
        times[(workers, k)] = wall
        print(
            f"  {workers:7d} {k:5d} {wall:8.1f} {wall / k:8.2f} {busy:8.1f} "
            f"{peak_mib:16.0f} {os.getloadavg()[0]:9.2f}",
            flush=True,
        )
    for k in leg_counts:
        if (1, k) in times and (2, k) in times:
            ratio = times[(1, k)] / times[(2, k)]
            print(f"  speed-up of 2 workers over 1 on {k} legs: {ratio:.2f}x")
    one = [k for k in leg_counts if (1, k) in times]
    if len(one) >= 2:
        slope, intercept = np.polyfit(np.array(one, float), [times[(1, k)] for k in one], 1)
        print(f"  1 worker: wall ~ {intercept:.1f} s + {slope:.2f} s per leg (linear fit)")


def main(quick: bool = False) -> None:
    from mlo.sim.simulate import survey_spec

    with tempfile.TemporaryDirectory(prefix="mlo-bench-pipeline-") as tmp:
        work = Path(tmp)
        if quick:
            result, sim_s = _simulate(_quick_spec(1, 2), work / "quick" / "legs")
            accuracy([(1, result, sim_s)], work)
            scaling(result, [2], [(1, 2), (2, 2)], work)
            return
        accuracy(iter_seeds(work), work)
        eight, _ = _simulate(survey_spec(legs=8), work / "sim8")
        legs = [1, 2, 4, 8]
        # 1 and 2 workers interleaved, so that both see the same load on a shared machine
        scaling(eight, legs, [(w, k) for k in legs for w in (1, 2)], work)


if __name__ == "__main__":
    main()

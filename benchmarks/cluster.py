"""The worker processes ``mlo run`` computes on: two of their settings, side by side.

``distributed`` starts every worker process of a cluster with two defaults that cost
this pipeline time:

- the nanny's ``MALLOC_TRIM_THRESHOLD_=65536`` (``distributed.nanny.pre-spawn-environ``):
  glibc then returns freed memory to the system at once and, because a threshold is
  set, stops adapting its mmap threshold, so that every numpy temporary above 128 KiB
  is mapped, page-faulted and unmapped again;
- the statistical profiler (``distributed.worker.profile``), which looks at the
  running task's Python stack every 10 ms for the dashboard's Profile page.

:func:`pipeline.graph.local_cluster`, the cluster of ``mlo run --workers N``, turns
both off. This benchmark runs the same survey (:func:`pipeline.graph.run_survey`,
cache off) on one plain process (dask's synchronous scheduler, the reference: one
thread for everything, as a single-threaded worker has) and on
1 and 2 workers with ``distributed``'s defaults, with ``mlo run``'s, and (1 worker)
with each default alone. Each run is on a fresh cluster, warmed up (every stage
imported) and not timed, and closed after it (an idle cluster's scheduler would
share this process's GIL with the next run); the configurations are interleaved
round by round so that they see the same load on a shared machine. Per
configuration: median wall seconds over the rounds, the per-leg stages' seconds
(detection and extraction, classification: summed over the workers), the largest
resident memory of any worker, and whether its targets.csv is the same as the
reference's. Then the ratios, each from the same rounds.

``python -m benchmarks cluster [--quick]``; quick mode: a short 2-leg survey, one round.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from benchmarks.pipeline import _cluster, _measured_run, _quick_spec, _simulate, _warm_up

DEFAULTS = {"trim_memory": True, "profile": True}  # distributed's
MLO_RUN = {"trim_memory": False, "profile": False}  # local_cluster's
#: (name, workers or None for one plain process, local_cluster options)
CONFIGS = (
    ("one process (synchronous)", None, {}),
    ("1 worker, distributed's", 1, DEFAULTS),
    ("1 worker, only malloc trim", 1, {"trim_memory": True, "profile": False}),
    ("1 worker, only profiler", 1, {"trim_memory": False, "profile": True}),
    ("1 worker, mlo run's", 1, MLO_RUN),
    ("2 workers, distributed's", 2, DEFAULTS),
    ("2 workers, mlo run's", 2, MLO_RUN),
)
#: (numerator, denominator, label) of the wall-time ratios printed.
RATIOS = (
    ("1 worker, distributed's", "1 worker, mlo run's", "1 worker: distributed's / mlo run's"),
    ("1 worker, only malloc trim", "1 worker, mlo run's", "1 worker: malloc trim alone"),
    ("1 worker, only profiler", "1 worker, mlo run's", "1 worker: profiler alone"),
    ("2 workers, distributed's", "2 workers, mlo run's", "2 workers: distributed's / mlo run's"),
    ("1 worker, mlo run's", "one process (synchronous)", "1 worker (mlo run's) / one process"),
    ("1 worker, distributed's", "2 workers, distributed's", "2 workers' speed-up, distributed's"),
    ("1 worker, mlo run's", "2 workers, mlo run's", "2 workers' speed-up, mlo run's"),
)
#: Per-leg stages whose seconds are reported.
STAGES = ("find_contacts", "classify")


def _worker_settings() -> str:
    """This worker's MALLOC_TRIM_THRESHOLD_ and whether its profiler is on."""
    import os

    import dask

    profile = dask.config.get("distributed.worker.profile.enabled")
    return f"{os.environ.get('MALLOC_TRIM_THRESHOLD_', 'unset')} / {'on' if profile else 'off'}"


class _Run(NamedTuple):
    wall_s: float
    stage_s: dict[str, float]
    peak_mib: float
    out: Path


def _run(paths, out: Path, client) -> _Run:
    """One run, on ``client``'s cluster or (None) in this process."""
    summary, wall, peak = _measured_run(paths, out, "synchronous" if client is None else client)
    if summary.n_failed:
        msg = f"benchmark run failed: {summary.failures}"
        raise RuntimeError(msg)
    return _Run(wall, {s: summary.stage_seconds.get(s, 0.0) for s in STAGES}, peak, out)


def compare(paths, work: Path, rounds: int) -> None:
    """Run every configuration ``rounds`` times, interleaved; print figures and ratios."""
    import matplotlib.pyplot  # noqa: F401  (the report's, in this process: not timed)
    import pandas as pd

    _warm_up()  # the plain process's stage imports, as the workers' (not timed)
    rows: dict[str, list[_Run]] = {name: [] for name, _, _ in CONFIGS}
    environ: dict[str, set[str]] = {name: set() for name, _, _ in CONFIGS}
    for r in range(rounds):
        for i, (name, workers, options) in enumerate(CONFIGS):
            out = work / f"round{r}-config{i}"
            if workers is None:
                rows[name].append(_run(paths, out, None))
                environ[name].add("(this process)")
            else:
                # a fresh cluster for each run, closed after it: an idle cluster's
                # scheduler shares this process (and its GIL) with the next run
                cluster, client = _cluster(workers, **options)
                try:
                    environ[name].update(client.run(_worker_settings).values())
                    rows[name].append(_run(paths, out, client))
                finally:
                    client.close()
                    cluster.close()
            print(f"  round {r + 1}: {name}: {rows[name][-1].wall_s:.1f} s", flush=True)

    reference = pd.read_csv(rows[CONFIGS[0][0]][0].out / "targets.csv")
    print(
        f"\n  {'configuration':28s} {'malloc trim / profiler':>22s} {'wall s':>8s} "
        + "".join(f"{s + ' s':>15s}" for s in STAGES)
        + f" {'peak MiB':>9s} {'same targets':>13s}"
    )
    wall = {}
    for name, _, _ in CONFIGS:
        runs = rows[name]
        wall[name] = np.array([run.wall_s for run in runs])
        stage = {s: np.median([run.stage_s[s] for run in runs]) for s in STAGES}
        peak = max(run.peak_mib for run in runs)
        same = all(pd.read_csv(run.out / "targets.csv").equals(reference) for run in runs)
        env = ",".join(sorted(environ[name]))
        print(
            f"  {name:28s} {env:>22s} {np.median(wall[name]):8.1f} "
            + "".join(f"{stage[s]:15.1f}" for s in STAGES)
            + f" {peak:9.0f} {'yes' if same else 'NO':>13s}"
        )
    print("\n  ratios of wall times, round by round (median [min, max])")
    for a, b, label in RATIOS:
        q = wall[a] / wall[b]
        print(f"  {label:52s} {np.median(q):5.2f}x [{q.min():.2f}, {q.max():.2f}]")


def main(quick: bool = False) -> None:
    from mlo.sim.simulate import survey_spec

    with tempfile.TemporaryDirectory(prefix="mlo-bench-cluster-") as tmp:
        work = Path(tmp)
        spec = _quick_spec(1, 2) if quick else survey_spec(legs=4)
        result, sim_s = _simulate(spec, work / "legs")
        legs = len(result.paths)
        pings = int(np.mean([leg["n_pings"] for leg in result.truth["legs"]]))
        print(
            f"{legs} legs of {pings} pings x {result.legs[0].sizes['sample']} samples x 2 sides "
            f"(simulated in {sim_s:.0f} s); cache off"
        )
        compare(result.paths, work, rounds=1 if quick else 3)


if __name__ == "__main__":
    main()

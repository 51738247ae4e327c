"""Throughput: a survey processed how many times faster than it was recorded.

Surveys of several seabed families (:data:`mlo.sim.families.SEABED_FAMILIES`: the
held-out ``rock_outcrop`` and ``boulder_field``, ``mixed`` and ``flat_sand``, seed
301, :func:`benchmarks.seabed._spec`) and the real Scotsman leg, each run through
:func:`pipeline.graph.run_survey` with the cache off, on 1 worker (the synchronous
scheduler: one core) and on 2 workers (a :class:`distributed.LocalCluster` of 2,
started and warmed up before the clock starts). Printed per survey: the recorded time
(:func:`recorded_seconds`: over the legs, last ping time minus first), the processed
wall time and the ratio of the two ("Nx faster than recorded"), the seconds of each
stage (``RunSummary.stage_seconds``, summed over legs), and per seabed class the
contacts, the usable km2 and an apportioned share of the detection seconds
(:func:`apportion_seconds`: the summary keeps seconds per leg, not per seabed class).

Side by side with the previous release in the same run: the commit
:data:`PREVIOUS` (0.7.0) is exported with ``git archive`` into a temporary folder and
the same surveys are run through it in a child process, interleaved with the current
tree's runs survey by survey (previous 1 worker, current 1 worker, previous 2
workers, current 2 workers) so that load changes on the machine hit both. Each tree
does one warm-up run before any timing (numba compiles its kernels on first use in a
fresh tree). Where git or the commit is missing (e.g. a source tarball), the previous
release is skipped and the reason printed.

Acceptance (issue 21): with 2 workers at least 50x faster than recorded on the mixed
surveys, at least 20x on the hardest family alone.

``python -m benchmarks throughput [--quick]``: full mode about 10-20 minutes on 2
cores; quick mode (one short ``rock_outcrop`` survey on 1 worker and the Scotsman
leg, current tree only) under a minute.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

#: The previous release (0.7.0 as it landed), run side by side in full mode.
PREVIOUS = "ff8ce91"
#: The repository root (the checkout holding ``mlo`` and ``pipeline``).
REPO = Path(__file__).resolve().parents[1]
SCOTSMAN = REPO.parent / "shared" / "data" / "scotsman" / "scotsman-iver2.xtf"
#: Families of the full mode's simulated surveys, and their seed.
FAMILIES: tuple[str, ...] = ("rock_outcrop", "boulder_field", "mixed", "flat_sand")
SEED = 301
#: Issue 21's targets with 2 workers: x faster than recorded, per family.
TARGETS: dict[str, float] = {"mixed": 50.0, "rock_outcrop": 20.0, "boulder_field": 20.0}
#: The stage whose per-leg seconds are apportioned to the seabed classes.
APPORTIONED_STAGE = "find_contacts"
_MARK = "THROUGHPUT_JSON "  # the line prefix that _CHILD prints its record after

#: Run in a child process on a tree given by PYTHONPATH: ``-c CODE PATHS_JSON OUT WORKERS``.
_CHILD = """
import importlib, json, sys, time
paths, out, workers = json.loads(sys.argv[1]), sys.argv[2], int(sys.argv[3])
modules = ("mlo.io", "mlo.preprocess", "mlo.detect", "mlo.extract", "mlo.classify",
           "mlo.geo", "mlo.evidence", "pipeline.associate", "pipeline.fuse", "pipeline.report")
for name in modules:
    importlib.import_module(name)
from pipeline.config import PipelineConfig
from pipeline.graph import run_survey
config = PipelineConfig().replace(cache={"enabled": False})
client = cluster = None
if workers > 1:
    from distributed import Client
    from pipeline.graph import local_cluster
    cluster = local_cluster(workers)
    client = Client(cluster)
    for name in modules:
        client.run(importlib.import_module, name)
start = time.perf_counter()
summary = run_survey(paths, out, config, scheduler=client or "synchronous")
wall = time.perf_counter() - start
if client is not None:
    client.close()
    cluster.close()
print("THROUGHPUT_JSON " + json.dumps({"wall": wall, "stage_seconds": summary.stage_seconds,
                       "n_contacts": summary.n_contacts, "n_targets": summary.n_targets,
                       "legs": summary.legs, "module": run_survey.__module__,
                       "file": sys.modules[run_survey.__module__].__file__},
                      default=str), flush=True)
"""


def recorded_seconds(paths: Iterable[str | os.PathLike]) -> float:
    """Time the survey took to record: per leg, last ping time minus first, summed.

    Parameters
    ----------
    paths : iterable of path-like
        Sonar files, one leg each (any format of :data:`mlo.io.READERS`).

    Returns
    -------
    float
        Seconds. O(pings); only the ``time`` coordinate is read.
    """
    import warnings

    import numpy as np

    from mlo.errors import MLOWarning
    from mlo.io import open_leg

    total = 0.0
    for path in paths:
        with warnings.catch_warnings():  # navigation repairs: the run itself reports them
            warnings.simplefilter("ignore", MLOWarning)
            t = open_leg(path)["time"].values
        if t.size:
            total += float((t[-1] - t[0]) / np.timedelta64(1, "s"))
    return total


def apportion_seconds(seconds: float, contacts_by_class: Mapping[str, int]) -> dict[str, float]:
    """Share a leg's seconds among its seabed classes by their contact counts.

    Parameters
    ----------
    seconds : float
        The leg's seconds of one stage (e.g. ``find_contacts``), >= 0.
    contacts_by_class : mapping of str to int
        Contacts per seabed class on that leg (``contacts_by_seabed``), each >= 0.

    Returns
    -------
    dict of str to float
        Seconds per class, summing to ``seconds``; with no contact at all, the seconds
        go to ``"no contacts"`` (they were spent, on no class's contacts).

    Raises
    ------
    ValueError
        Negative seconds or a negative count.
    """
    if seconds < 0:
        msg = f"seconds must be >= 0, got {seconds}"
        raise ValueError(msg)
    bad = {k: n for k, n in contacts_by_class.items() if n < 0}
    if bad:
        msg = f"contact counts must be >= 0, got {bad}"
        raise ValueError(msg)
    total = sum(contacts_by_class.values())
    if total == 0:
        return {"no contacts": float(seconds)}
    return {k: seconds * n / total for k, n in contacts_by_class.items() if n > 0}


def per_class(legs: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """Contacts, usable km2 and apportioned detection seconds per seabed class, over legs.

    ``legs``: ``RunSummary.legs``; each leg's ``detection`` record gives
    ``contacts_by_seabed`` and ``seabed_km2``, and its ``seconds`` the
    :data:`APPORTIONED_STAGE` seconds shared by :func:`apportion_seconds`.
    """
    out: dict[str, dict[str, float]] = {}

    def row(name: str) -> dict[str, float]:
        return out.setdefault(name, {"contacts": 0, "km2": 0.0, "seconds": 0.0})

    for leg in legs:
        detection = leg.get("detection") or {}
        counts = detection.get("contacts_by_seabed") or {}
        for name, n in counts.items():
            row(name)["contacts"] += int(n)
        for name, km2 in (detection.get("seabed_km2") or {}).items():
            row(name)["km2"] += float(km2)
        stage_s = (leg.get("seconds") or {}).get(APPORTIONED_STAGE)
        if stage_s is not None:
            for name, s in apportion_seconds(float(stage_s), counts).items():
                row(name)["seconds"] += s
    return out


# ----------------------------------------------------------------------------- running


def export_previous(dest: Path, commit: str = PREVIOUS) -> str | None:
    """Export ``mlo`` and ``pipeline`` of ``commit`` into ``dest``; None, or why not."""
    if shutil.which("git") is None:
        return "git is not installed"
    check = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"],
        capture_output=True,
        text=True,
        check=False,
    )
    if check.returncode != 0:
        return f"commit {commit} not found in {REPO} (not a git checkout, or history missing)"
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", commit, "mlo", "pipeline"],
        capture_output=True,
        check=False,
    )
    if archive.returncode != 0:
        return f"git archive {commit} failed: {archive.stderr.decode(errors='replace').strip()}"
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return None


def run_child(tree: Path, paths: Sequence[Path], out: Path, workers: int) -> dict[str, Any]:
    """One :func:`run_survey` on the tree ``tree`` in a child process: its JSON record."""
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps([str(p) for p in paths]), str(out), str(workers)],
        env={**os.environ, "PYTHONPATH": str(tree)},
        cwd=tree,
        capture_output=True,
        text=True,
        check=False,
    )
    for line in proc.stdout.splitlines():
        if line.startswith(_MARK):
            record = json.loads(line[len(_MARK) :])
            if not Path(record["file"]).resolve().is_relative_to(tree.resolve()):
                msg = f"the child run imported {record['file']}, not the tree {tree}"
                raise RuntimeError(msg)
            return record
    tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
    msg = f"the child run on {tree} failed (exit {proc.returncode}):\n{tail}"
    raise RuntimeError(msg)


def run_current(paths: Sequence[Path], out: Path, client) -> dict[str, Any]:
    """One :func:`run_survey` of this tree, in this process; the same record as the child's."""
    from pipeline.config import PipelineConfig
    from pipeline.graph import run_survey

    config = PipelineConfig().replace(cache={"enabled": False})
    start = time.perf_counter()
    summary = run_survey(paths, out, config, scheduler=client or "synchronous")
    wall = time.perf_counter() - start
    return {
        "wall": wall,
        "stage_seconds": dict(summary.stage_seconds),
        "n_contacts": summary.n_contacts,
        "n_targets": summary.n_targets,
        "legs": summary.legs,
    }


def _warm_up_spec():
    from mlo.sim.simulate import survey_spec

    return dataclasses.replace(survey_spec(seed=5, legs=1, objects=1), line_length_m=20.0)


def _print_run(label: str, record: dict[str, Any], recorded: float) -> None:
    wall = record["wall"]
    print(
        f"    {label}: {wall:7.1f} s processed, {recorded / wall:6.1f}x faster than recorded; "
        f"{record['n_contacts']} contacts, {record['n_targets']} targets",
        flush=True,
    )
    stages = sorted(record["stage_seconds"].items(), key=lambda kv: -kv[1])
    print("      stages (s, summed over legs): " + ", ".join(f"{k} {v:.1f}" for k, v in stages))
    classes = per_class(record["legs"])
    if classes:
        print(
            f"      per seabed class: contacts, km2, {APPORTIONED_STAGE} s apportioned by the "
            "leg's contact counts (the summary has seconds per leg only)"
        )
        for name, r in sorted(classes.items(), key=lambda kv: -kv[1]["seconds"]):
            if not (r["contacts"] or r["km2"] or r["seconds"]):
                continue
            print(
                f"        {name:14s} {int(r['contacts']):6d} contacts {r['km2']:8.4f} km2 "
                f"{r['seconds']:7.1f} s"
            )


def _ratio(recorded: float, record: dict[str, Any] | None) -> str:
    if record is None:
        return f"{'-':>7s} {'-':>6s}"
    return f"{record['wall']:7.1f} {recorded / record['wall']:5.0f}x"


def _differs(row: dict[str, Any]) -> bool:
    """Whether the previous and current runs of a survey found different target counts."""
    targets = {rec["n_targets"] for tree in ("previous", "current") for rec in row[tree].values()}
    return bool(row["previous"]) and len(targets) > 1


def _table(rows: list[dict[str, Any]]) -> None:
    print("\nsummary: processed s and x faster than recorded (1w synchronous, 2w LocalCluster)")
    print(
        f"  {'survey':22s} {'recorded':>9s} | {'prev 1w':>14s} {'prev 2w':>14s} | "
        f"{'cur 1w':>14s} {'cur 2w':>14s} | contacts cur/prev | targets cur/prev"
    )
    for r in rows:
        cur = r["current"].get(2) or r["current"].get(1)
        prev = r["previous"].get(2) or r["previous"].get(1)
        contacts = f"{cur['n_contacts']}/{prev['n_contacts'] if prev else '-'}"
        targets = f"{cur['n_targets']}/{prev['n_targets'] if prev else '-'}"
        note = ""
        if _differs(r):
            note = f"  (targets differ by {cur['n_targets'] - prev['n_targets']:+d})"
        print(
            f"  {r['name']:22s} {r['recorded']:9.1f} | "
            f"{_ratio(r['recorded'], r['previous'].get(1))} "
            f"{_ratio(r['recorded'], r['previous'].get(2))} | "
            f"{_ratio(r['recorded'], r['current'].get(1))} "
            f"{_ratio(r['recorded'], r['current'].get(2))} | "
            f"{contacts:>17s} | {targets:>16s}{note}"
        )
    if any(_differs(r) for r in rows):
        print(
            "  targets differences: the current tree has a changed 'part of a larger object' "
            "rule, so small differences are expected"
        )
    for r in rows:
        target = TARGETS.get(r["family"])
        cur = r["current"].get(2)
        if target is None or cur is None:
            continue
        got = r["recorded"] / cur["wall"]
        verdict = "met" if got >= target else "NOT met"
        print(
            f"  acceptance {r['name']}: {got:.0f}x with 2 workers, "
            f"target >= {target:.0f}x: {verdict}"
        )


def main(quick: bool = False) -> None:
    """Print the throughput of each survey, current (and, in full mode, previous) release."""
    from benchmarks.pipeline import _cluster
    from benchmarks.seabed import _spec
    from mlo.sim.simulate import simulate_survey

    work = Path(tempfile.mkdtemp(prefix="throughput-"))
    previous: Path | None = None
    try:
        if quick:
            print("quick mode: current tree only, 1 worker; the previous release is not run")
        else:
            previous = work / "previous"
            why = export_previous(previous)
            if why is not None:
                print(f"previous release {PREVIOUS} skipped: {why}")
                previous = None
            else:
                print(f"previous release: {PREVIOUS} (0.7.0) exported to {previous}")
        surveys: list[tuple[str, str, list[Path]]] = []
        if quick:
            families = [("rock_outcrop", _spec(SEED, "rock_outcrop", True))]
        else:
            families = [(f, _spec(SEED, f, False)) for f in FAMILIES]
        for family, spec in families:
            start = time.perf_counter()
            result = simulate_survey(spec, work / f"{family}-{SEED}")
            print(
                f"simulated {family} seed {SEED}: {len(result.paths)} legs in "
                f"{time.perf_counter() - start:.0f} s",
                flush=True,
            )
            surveys.append((f"{family} {SEED}", family, list(result.paths)))
        if SCOTSMAN.exists():
            surveys.append(("scotsman (real)", "scotsman", [SCOTSMAN]))
        else:
            print(f"Scotsman leg not found at {SCOTSMAN}: skipped")

        warm = simulate_survey(_warm_up_spec(), work / "warm-up")
        trees = ["current"] + (["previous"] if previous else [])
        print(
            f"warm-up: one untimed run of a 1-leg 20 m survey per tree ({', '.join(trees)}), "
            "so numba's first-use compilation is not timed",
            flush=True,
        )
        run_current(warm.paths, work / "warm-up-current", None)
        if previous is not None:
            run_child(previous, warm.paths, work / "warm-up-previous", 1)

        worker_counts = (1,) if quick else (1, 2)
        cluster = client = None
        if 2 in worker_counts:
            cluster, client = _cluster(2)
        rows = []
        try:
            for name, family, paths in surveys:
                recorded = recorded_seconds(paths)
                print(f"\n{name}: {len(paths)} legs, {recorded:.1f} s recorded", flush=True)
                row = {"name": name, "family": family, "recorded": recorded}
                row["previous"], row["current"] = {}, {}
                for workers in worker_counts:
                    slug = name.split()[0]
                    if previous is not None:
                        out = work / f"{slug}-previous-{workers}w"
                        rec = run_child(previous, paths, out, workers)
                        row["previous"][workers] = rec
                        _print_run(f"previous {workers}w", rec, recorded)
                    rec = run_current(
                        paths, work / f"{slug}-current-{workers}w", client if workers > 1 else None
                    )
                    row["current"][workers] = rec
                    _print_run(f"current  {workers}w", rec, recorded)
                rows.append(row)
        finally:
            if client is not None:
                client.close()
                cluster.close()
        _table(rows)
    finally:
        shutil.rmtree(work, ignore_errors=True)

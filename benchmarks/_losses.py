"""Where each mine of a scored survey was lost: the furthest stage any of its views reached.

A diagnostic for the seabed benchmark (:mod:`benchmarks.seabed`): for every truth mine,
the contacts of every leg within the scoring gate, and the stage the best of them reached:

``no contact``
    no contact within the gate on any leg;
``too large / part of larger``
    every nearby contact flagged by the size rules (``too large``, ``part of a larger
    object``, a snake that grew too far);
``weak before snakes``, ``weak evidence``, ``under leg threshold``
    flagged by the mine evidence test on the MRF masks, after the snakes, or by the
    leg's own false-alarm threshold (:mod:`mlo.extract.cfar`);
``classified clutter``
    a view was classified, none decided a mine class;
``fused away``
    a view decided a mine class but no target decided a mine lies within the gate;
``called``
    a target decided a mine class lies within the gate (not necessarily the one the
    one-to-one scoring matched: a clutter-decided fragment of the seabed that is nearer
    takes the mine in :func:`pipeline.evaluate.score_run`, which then counts the mine
    as missed; the difference between the two counts is printed).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

#: The stages in the order a contact passes them (a mine is put at its furthest).
STAGES: tuple[str, ...] = (
    "no contact",
    "too large / part of larger",
    "weak before snakes",
    "weak evidence",
    "under leg threshold",
    "classified clutter",
    "fused away",
    "called",
)
#: Flag prefixes of :mod:`mlo.detect` and :mod:`mlo.extract` -> stage.
_FLAGS: tuple[tuple[str, str], ...] = (
    ("evidence too weak before the snakes", "weak before snakes"),
    ("mine evidence too weak", "weak evidence"),
    ("mine evidence under the leg", "under leg threshold"),
)


def _stage_of_contact(flag: Any, decision: Any) -> str:
    if isinstance(flag, str) and flag:
        for prefix, stage in _FLAGS:
            if flag.startswith(prefix):
                return stage
        return "too large / part of larger"
    return "classified clutter" if decision == "clutter" else "fused away"


def mine_losses(truth: dict[str, Any], out: str | Path, *, gate_m: float = 5.0) -> Counter:
    """Count the truth mines of one run by the furthest stage they reached.

    Parameters
    ----------
    truth : dict
        The simulator's ``truth.json`` (objects with ``easting``/``northing`` in ``crs``).
    out : str or Path
        The run's output folder (``contacts.csv``, ``targets.csv``).
    gate_m : float, default 5.0
        The scoring gate.

    Returns
    -------
    collections.Counter
        Stage name (:data:`STAGES`) -> number of mines.
    """
    import pandas as pd
    import pyproj

    out = Path(out)
    contacts = pd.read_csv(out / "contacts.csv", dtype={"target_id": str})
    targets = pd.read_csv(out / "targets.csv", dtype={"target_id": str})
    to_map = pyproj.Transformer.from_crs("EPSG:4326", truth["crs"], always_xy=True)
    cx, cy = to_map.transform(contacts["lon"].to_numpy(), contacts["lat"].to_numpy())
    tx, ty = to_map.transform(targets["lon"].to_numpy(), targets["lat"].to_numpy())
    called_targets = (targets["decision"] != "clutter").to_numpy()
    rank = {s: k for k, s in enumerate(STAGES)}
    counts: Counter = Counter()
    for obj in truth["objects"]:
        if obj["class"] == "clutter":
            continue
        x, y = obj["easting"], obj["northing"]
        if np.any(called_targets & (np.hypot(tx - x, ty - y) <= gate_m)):
            counts["called"] += 1
            continue
        near = np.hypot(cx - x, cy - y) <= gate_m
        stages = [
            _stage_of_contact(f, d)
            for f, d in zip(
                contacts["false_alarm"].to_numpy()[near],
                contacts["decision"].to_numpy()[near],
                strict=True,
            )
        ]
        counts[max(stages, key=rank.__getitem__) if stages else "no contact"] += 1
    return counts


def format_losses(counts: Counter) -> str:
    """One line: each stage's count of mines, in :data:`STAGES` order."""
    total = sum(counts.values())
    parts = [f"{s} {counts.get(s, 0)}" for s in STAGES]
    return f"{total} mines: " + ", ".join(parts)

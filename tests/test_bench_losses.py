"""benchmarks._losses: each mine put at the furthest stage its views reached (known answers)."""

from __future__ import annotations

import pandas as pd
import pyproj

from benchmarks._losses import STAGES, format_losses, mine_losses

CRS = "EPSG:32619"


def _lonlat(e: float, n: float) -> tuple[float, float]:
    return pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(e, n)


def test_each_mine_at_its_furthest_stage(tmp_path):
    # mines 0..4 at 100 m spacing, a clutter object at 600 m
    objects = [
        {"class": c, "easting": 500_000.0 + 100 * k, "northing": 5_000_000.0}
        for k, c in enumerate(["cylinder", "sphere", "cone", "cone", "sphere", "clutter"])
    ]
    truth = {"crs": CRS, "objects": objects}
    rows = []

    def view(k, dx, flag, decision):
        lon, lat = _lonlat(objects[k]["easting"] + dx, objects[k]["northing"])
        rows.append({"lon": lon, "lat": lat, "false_alarm": flag, "decision": decision})

    # mine 0: no contact within 5 m (one 8 m away)
    view(0, 8.0, None, "cylinder")
    # mine 1: flagged too large, and weak after the snakes: the furthest is the evidence
    view(1, 1.0, "too large for a mine: shadow_along 9 m", "clutter")
    view(1, -1.0, "mine evidence too weak: log likelihood ratio -7 < -5.5", "clutter")
    # mine 2: classified clutter
    view(2, 0.5, None, "clutter")
    # mine 3: a view decided cone, its target clutter -> fused away
    view(3, 0.5, None, "cone")
    # mine 4: a view decided sphere and a target decided sphere 2 m away -> called
    view(4, 0.5, None, "sphere")
    pd.DataFrame(rows).to_csv(tmp_path / "contacts.csv", index=False)
    t_rows = []
    for k, dx, decision in [(3, 0.5, "clutter"), (4, 2.0, "sphere"), (5, 0.0, "cone")]:
        lon, lat = _lonlat(objects[k]["easting"] + dx, objects[k]["northing"])
        t_rows.append({"target_id": f"T{k}", "lon": lon, "lat": lat, "decision": decision})
    pd.DataFrame(t_rows).to_csv(tmp_path / "targets.csv", index=False)

    counts = mine_losses(truth, tmp_path)
    assert counts == {
        "no contact": 1,
        "weak evidence": 1,
        "classified clutter": 1,
        "fused away": 1,
        "called": 1,
    }
    line = format_losses(counts)
    assert line.startswith("5 mines: ")
    assert all(stage in line for stage in STAGES)

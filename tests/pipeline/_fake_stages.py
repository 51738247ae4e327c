"""Small stand-in stages for testing the graph, cache and report without sonar processing.

A fake leg file is JSON: ``{"lat0": ..., "lon0": ..., "objects": [[dnorth_m, deast_m,
"class"], ...], "fail": null | "open" | "find_contacts" | "classify" | "crash" | "die"
(the process running its detection kills itself: only on a distributed cluster),
"sleep": seconds, "warn": a warning of the open stage or ""}``. Every object becomes
one contact; the fake georeferencer puts it back at its true position, so contacts of
one object on different legs coincide and association groups them. Stage calls are
counted per process in ``CALLS`` (threaded/synchronous scheduler); a leg whose spec
has ``"log": path`` appends a line to that file whenever its detection starts (any
scheduler, any process).
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mlo.contact import ClassFit, Contact, ContactGeometry
from mlo.errors import ConfigError, SonarDataError, XTFFormatError
from mlo.evidence import FRAME, combine_many
from mlo.leg import make_leg

CALLS: Counter[str] = Counter()

M_PER_DEG = 111_320.0


def _count(stage: str, leg_id: str) -> None:
    CALLS[stage] += 1


def write_leg(
    path: Path, objects, *, lat0=48.0, lon0=-4.5, fail=None, sleep=0.0, log=None, warn=""
) -> Path:
    spec = {"lat0": lat0, "lon0": lon0, "objects": objects, "fail": fail, "sleep": sleep}
    spec["warn"] = warn
    spec["log"] = None if log is None else str(log)
    path.write_text(json.dumps(spec))
    return path


def fake_open(path: Path, *, leg_id: str, **io: Any):
    _count("open", leg_id)
    try:
        spec = json.loads(Path(path).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError):
        msg = "not an XTF file (bad magic byte)"
        raise XTFFormatError(msg, path=path) from None
    if spec["fail"] == "open":
        msg = "no sidescan channels"
        raise SonarDataError(msg, path=path)
    n = 20
    nav = {
        "time": np.datetime64("2024-01-01T00:00:00") + np.arange(n).astype("timedelta64[s]"),
        "lat": spec["lat0"] + np.arange(n) * 1e-5,
        "lon": np.full(n, spec["lon0"]),
        "heading": np.zeros(n),
        "altitude": np.full(n, 10.0),
        "depth": np.full(n, 20.0),
        "speed": np.full(n, 1.5),
        "pitch": np.zeros(n),
        "roll": np.zeros(n),
    }
    attrs = {
        "frequency_hz": 600e3,
        "sound_speed_m_s": 1500.0,
        "slant_range_max_m": 50.0,
        "sonar": "fake",
        "source": str(path),
        "leg_id": leg_id,
        "spec": json.dumps(spec),
        "open_warnings": spec["warn"],  # as mlo.io.open_xtf records its warnings
    }
    return make_leg(
        np.ones((2, n, 8), dtype=np.float32),
        slant_range=np.linspace(1, 50, 8),
        nav=nav,
        attrs=attrs,
    )


def fake_preprocess(leg, **kw: Any):
    _count("preprocess", leg.attrs["leg_id"])
    gr = leg.rename({"sample": "ground_range"}).drop_vars("slant_range")
    gr = gr.assign_coords(ground_range=np.linspace(0.5, 48.0, gr.sizes["ground_range"]))
    gr.attrs.update(pixel_along_m=0.2, pixel_across_m=0.2)
    return gr


def fake_find_contacts(gr_leg, *, detect, extract):
    leg_id = gr_leg.attrs["leg_id"]
    _count("find_contacts", leg_id)
    spec = json.loads(gr_leg.attrs["spec"])
    if spec["log"]:  # a log named by the leg itself reaches any worker process
        with open(spec["log"], "a") as fh:
            fh.write(f"find_contacts {leg_id} {os.getpid()}\n")
    time.sleep(spec["sleep"])
    if spec["fail"] == "die":  # as a worker over its memory limit is killed by its nanny
        os.kill(os.getpid(), signal.SIGKILL)
    if spec["fail"] == "crash":
        raise ZeroDivisionError("unexpected failure inside a stage")
    if spec["fail"] == "find_contacts":
        msg = "leg has only NaN samples"
        raise SonarDataError(msg, path=gr_leg.attrs["source"])
    contacts = []
    for i, (dn, de, cls) in enumerate(spec["objects"]):
        geometry = ContactGeometry(10.0, 5.0, 0.2, 0.2, 0.0, "starboard")
        snippet = np.full((6 + i, 5), 1.0 + i, dtype=np.float32)
        hl = np.zeros(snippet.shape, dtype=bool)
        hl[1:3, 1:3] = True
        sh = np.zeros(snippet.shape, dtype=bool)
        sh[1:3, 3:5] = True
        contact = Contact(
            contact_id=f"{leg_id}-s{i:04d}",
            leg_id=leg_id,
            side="starboard",
            ping=float(i),
            ground_range_m=10.0 + i,
            geometry=geometry,
            snippet=snippet,
            highlight_mask=hl,
            shadow_mask=sh,
            false_alarm="shadow too long" if cls == "false_alarm" else None,
            info={"truth": [dn, de, cls]},
        )
        contacts.append(contact)
    return contacts, {"empty tiles (prescreen)": 3}


def fake_classify(contacts, **kw: Any):
    out = []
    for c in contacts:
        _count("classify", c.leg_id)
        spec_cls = c.info["truth"][2]
        if spec_cls == "raise":
            raise ValueError("classifier failed")
        if spec_cls == "bad_config":
            raise ConfigError("max_steps must be >= 1, got 0")
        m = np.zeros(16)
        m[1 << FRAME.index(spec_cls)] = 0.7
        m[15] = 0.3
        fits = {
            cls: ClassFit(
                hausdorff_m=0.2 if cls == spec_cls else float("inf"),
                params={"radius_m": 0.3, "length_m": 1.5}
                if cls == "cylinder"
                else {"radius_m": 0.4},
                omega_haus=0.9,
                omega_par=0.8,
                omega_high=1.0 if cls == spec_cls else 0.0,
                omega_final=0.72 if cls == spec_cls else 0.0,
                skipped=None if cls == spec_cls else "cheap factors zero",
            )
            for cls in ("cylinder", "sphere", "cone")
        }
        c.fits = fits
        c.mass = m
        c.info["kw"] = dict(kw)
        out.append(c)
    return out


def fake_georeference(leg, contacts, **kw: Any):
    _count("georeference", leg.attrs["leg_id"])
    spec = json.loads(leg.attrs["spec"])
    dn = np.array([c.info["truth"][0] for c in contacts], dtype=float)
    de = np.array([c.info["truth"][1] for c in contacts], dtype=float)
    lat = spec["lat0"] + dn / M_PER_DEG
    lon = spec["lon0"] + de / (M_PER_DEG * np.cos(np.radians(spec["lat0"])))
    return lon, lat


def fake_survey_crs(lon, lat):
    import pyproj

    return pyproj.CRS.from_epsg(32630)


def fake_associate(x, y, legs, *, gate_m, max_range_m, **kw):
    """Groups by rounding positions to a grid of 5 m (adequate for well-separated objects)."""
    gate_m = 5.0 if gate_m is None else gate_m
    keys = [(round(a / gate_m), round(b / gate_m)) for a, b in zip(x, y, strict=True)]
    uniq = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    return np.array([uniq[k] for k in keys])


@dataclass
class FakeTarget:
    target_id: str
    contact_ids: list[str]
    legs: list[str]
    mass: np.ndarray
    conflict: float
    lat: float
    lon: float
    params: dict[str, float]
    position_sigma_m: float


def fake_fuse(contacts, labels, x, y, *, rule, discounting, **kw):
    targets = []
    for t, label in enumerate(sorted(set(labels.tolist()))):
        members = [c for c, lab in zip(contacts, labels, strict=True) if lab == label]
        mass, conflict = combine_many(np.stack([c.mass for c in members]), rule=rule)
        targets.append(
            FakeTarget(
                target_id=f"T{t:04d}",
                contact_ids=[c.contact_id for c in members],
                legs=[c.leg_id for c in members],
                mass=mass,
                conflict=float(conflict),
                lat=float(np.mean([c.lat for c in members])),
                lon=float(np.mean([c.lon for c in members])),
                params={"radius_m": 0.3},
                position_sigma_m=1.0,
            )
        )
    return targets


#: Every per-leg stage replaced; survey-level ones too (for tests that must not
#: depend on pipeline.associate / pipeline.fuse).
FAKE_LEG_STAGES = {
    "open": fake_open,
    "preprocess": fake_preprocess,
    "find_contacts": fake_find_contacts,
    "classify": fake_classify,
    "georeference": fake_georeference,
    "survey_crs": fake_survey_crs,
}
FAKE_STAGES = {**FAKE_LEG_STAGES, "associate": fake_associate, "fuse": fake_fuse}


def survey(tmp_path: Path, n_legs: int = 3, **leg_kw: Any) -> list[Path]:
    """Fake legs that all see a cylinder, a sphere, a clutter object and one false alarm."""
    objects = [
        [0.0, 0.0, "cylinder"],
        [40.0, 0.0, "sphere"],
        [0.0, 40.0, "clutter"],
        [80, 80, "false_alarm"],
    ]
    folder = tmp_path / "legs"
    folder.mkdir(exist_ok=True)
    return [write_leg(folder / f"leg_{i:02d}.xtf", objects, **leg_kw) for i in range(n_legs)]

"""Detection and extraction: accuracy on simulated surveys and views, speed, real data.

``python -m benchmarks detect [--quick]`` prints:

1. Simulated legs (:func:`mlo.sim.simulate_survey`, one leg per survey, the default
   survey's objects on a flat, a rippled and a rocky seabed, several seeds), processed
   as the pipeline does (:func:`mlo.preprocess.preprocess`, :func:`mlo.extract.find_contacts`):
   mine detection probability inside the swath (truth views with ``in_swath``, i.e.
   within maximum range, and outside the nadir gap, taken as ground range under
   ``NEAR_NADIR`` x altitude, where a mine casts almost no shadow; those views are
   reported apart), before and after the snakes' false-alarm removal, and false
   alarms per km2 before and after (a false alarm is a contact more than
   ``FA_GATE_M`` from every object, mine or clutter; contacts on clutter objects are
   counted apart). "Before" = the MRF's mine-sized candidates,
   "after" = contacts the snakes did not flag. A mine is found by a contact within
   ``MATCH_GATE_M`` of it whose highlight or shadow touches the mine's own echo or
   shadow (the simulator's true object masks of the leg, :class:`_Footprints`): on the
   rocky seabed before removal a stone's contact lies within the gate of 0.7 points on
   average, and with the gate alone a mine with no contact of its own would often count
   as found before removal through the stone beside it, and as lost when the
   false-alarm test removes that. The gate-alone figures are printed under each
   seabed, with that chance figure (false-alarm density times the gate's area). Then,
   per seabed and per false-alarm rule of :func:`mlo.extract.judge` (along-track
   growth, shadow too long in range, snippet edge, the mine-evidence likelihood-ratio
   test, no pair), the false alarms it removed and the mines it lost, each counted
   where the rule fired and where it alone fired (what dropping the rule would give
   back). And the shadow-mask IoU of the survey's own contacts against the mine's true
   shadow (mines found after removal; the best of its contacts), end to end from
   detection.
2. Single views (:func:`mlo.sim.simulate_view`, the rich renderer's own occlusion as
   truth): median shadow-mask IoU of :func:`mlo.extract.extract_view` for mines, seeded
   at the object's position (as a detection in a leg seeds it; detection itself is
   measured in 1.): the MRF pair nearest the seed starts the snakes.
3. Speed on a 3000-ping leg of 2 x 2000 ground-range bins (simulated mines pasted into
   speckle): MRF throughput in megapixels per second with and without the prescreen,
   and detect + extract time against the time the leg took to record (ping interval
   1.1 x the two-way travel time to the last bin), measured side by side.
4. Real data when ``../shared/data`` is present: the Scotsman leg (wreck flagged, port
   contacts) and the SDVD tiles' median highlight IoU against the hand-drawn masks.
5. Per-phase seconds of :func:`mlo.extract.find_contacts` on one leg of a flat-sand and
   of a rock-outcrop survey (``benchmarks.seabed``'s surveys, seed 301, leg 2; quick:
   its small survey, leg 0), the chain as it was (the snakes' numpy kernel, the
   pre-snake margin of 4) beside the chain as it is, in the same run, with the
   contacts of both compared (issue 21). Measured against the code before the
   speed-up (commit fba6b97) on that rock leg (649 contacts), on a loaded 2-core
   machine: 28.7 s of which snakes 21.3 s, against 9.8 s and 0.4 s (flat sand, 23
   contacts: 3.2 s against 2.5 s); the contacts identical.
6. How tight the pre-snake test may be (``pre_snake_margin`` of :func:`mlo.extract.extract`):
   on the calibration families' surveys (``benchmarks.seabed``, seeds 311-313; quick:
   one small flat-sand survey), the snakes run on every candidate, and for each margin
   the candidates it would reject before the snakes, the post-snake evidence survivors
   among them and the unflagged contacts among them, mine views apart (a contact
   within ``MATCH_GATE_M`` of a truth mine's view); then the held-out families
   (rock outcrop, boulder field, seeds 301-302) without retuning.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import ndimage

from mlo.detect import detect
from mlo.extract import extract, extract_view, find_contacts
from mlo.leg import PING_COORDS, SIDES

MATCH_GATE_M = 2.0
#: Mine views nearer nadir than this times the altitude are counted apart ("nadir gap").
NEAR_NADIR = 0.5
FA_GATE_M = 3.0
#: A pasted mine whose view's highlight is under this times its seabed is not visible.
VISIBLE_CONTRAST = 1.5
SEABEDS = ("flat", "ripples", "rocky")
MINES = ("cylinder", "sphere", "cone")
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (0 when both are empty)."""
    return float((a & b).sum() / max((a | b).sum(), 1))


def _survey_leg(seed: int, seabed: str, line_length_m: float, *, with_footprint: bool = False):
    """One simulated leg, preprocessed: ``(gr, truth)``, or ``(gr, truth, footprint)``.

    ``footprint`` (int8, the GR leg's (side, ping, ground_range)): 2 where an object's
    shadow is, 1 where the rest of its echo or shadow is, 0 elsewhere
    (:attr:`mlo.sim.SurveyResult.object_masks` resampled to ground range like the
    intensity, each kind kept where it covers half a pixel).
    """
    from mlo.preprocess import preprocess, to_ground_range
    from mlo.sim.scene import seabed_preset
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = survey_spec(seed=seed, legs=1)
    spec = replace(
        spec,
        seabed=seabed_preset(seabed, spec.seabed.extent_m),
        line_length_m=line_length_m,
        object_area_m=(45.0, line_length_m / 2 - 8.0),
        n_objects=min(spec.n_objects, int(line_length_m / 5)),
    )
    with tempfile.TemporaryDirectory() as tmp:
        res = simulate_survey(spec, tmp, write=False, object_masks=with_footprint)
    leg = res.legs[0]
    gr = preprocess(leg).load()
    if not with_footprint:
        return gr, res.truth

    def on_ground(inside: np.ndarray) -> np.ndarray:
        mask = leg.assign(intensity=(("side", "ping", "sample"), inside.astype(np.float32)))
        out = to_ground_range(mask, pixel_size_m=float(gr.attrs["pixel_across_m"]))
        out = out["intensity"].transpose(*gr["intensity"].dims).values
        if out.shape != gr["intensity"].shape:
            msg = f"footprint grid {out.shape} differs from the leg's {gr['intensity'].shape}"
            raise RuntimeError(msg)
        return np.nan_to_num(out) >= 0.5

    masks = res.object_masks[0]
    anything, shadow = on_ground(masks > 0), on_ground(masks == 2)
    footprint = np.where(anything, np.where(shadow, 2, 1), 0).astype(np.int8)
    return gr, res.truth, footprint


#: False-alarm rules of :func:`mlo.extract.judge` (``sizes["reasons"]``) and "pair" for a
#: candidate on which the snakes found no highlight-shadow pair.
REASONS = ("along", "range", "edge", "evidence", "pair")


def _reasons(c) -> list[str]:
    sizes = c.info["extract"]["sizes"]
    return list(sizes["reasons"]) if sizes else ["pair"]


def contact_distance(c, v: dict, pixel_along_m: float) -> float:
    """Distance (m) from a contact's position to a truth view's object (inf on the other side)."""
    if c.side != v["side"]:
        return np.inf
    return float(
        np.hypot(
            (c.ping - v["ping"]) * pixel_along_m, c.position_ground_range_m - v["ground_range_m"]
        )
    )


class _Footprints:
    """Which pixels of a GR leg are each mine view's own echo or shadow.

    The footprint's connected pieces (8-connected, per side) that reach within
    ``MATCH_GATE_M`` of the object's plan position belong to that object's view (objects
    are placed further apart than that); a contact is *on* the object when its highlight
    or shadow mask (placed in the leg at its snippet's origin; the MRF pair's bounding
    box when the snakes kept no mask) touches one of those pixels.
    """

    def __init__(self, gr: xr.Dataset, footprint: np.ndarray) -> None:
        self.pa = float(gr.attrs["pixel_along_m"])
        self.px = float(gr.attrs["pixel_across_m"])
        self.gr0 = float(gr["ground_range"].values[0])
        eight = np.ones((3, 3), dtype=bool)
        self.labels = [ndimage.label(footprint[k] > 0, structure=eight)[0] for k in range(2)]
        self.shadow = footprint == 2

    def view_labels(self, v: dict) -> tuple[int, np.ndarray]:
        k = SIDES.index(v["side"])
        lab = self.labels[k]
        r = v["ping"]
        c = (v["ground_range_m"] - self.gr0) / self.px
        hr = int(np.ceil(MATCH_GATE_M / self.pa))
        hc = int(np.ceil(MATCH_GATE_M / self.px))
        r0, r1 = max(int(r) - hr, 0), min(int(r) + hr + 2, lab.shape[0])
        c0, c1 = max(int(c) - hc, 0), min(int(c) + hc + 2, lab.shape[1])
        rr, cc = np.mgrid[r0:r1, c0:c1]
        disc = np.hypot((rr - r) * self.pa, (cc - c) * self.px) <= MATCH_GATE_M
        found = np.unique(lab[r0:r1, c0:c1][disc])
        return k, found[found > 0]

    def _inside(self, rr: np.ndarray, cc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = self.labels[0].shape
        keep = (rr >= 0) & (rr < shape[0]) & (cc >= 0) & (cc < shape[1])
        return rr[keep], cc[keep]

    def _pixels(self, c, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A contact's snippet mask as (rows, cols) of the leg, inside the image."""
        rr, cc = np.nonzero(mask)
        return self._inside(
            rr + int(c.row0), cc + round((c.geometry.range0_m - self.gr0) / self.px)
        )

    def touches(self, c, k: int, ids: np.ndarray) -> bool:
        if ids.size == 0 or SIDES.index(c.side) != k:
            return False
        mask = c.highlight_mask | c.shadow_mask
        if mask.any():
            rr, cc = self._pixels(c, mask)
        else:
            b0, b1, b2, b3 = c.info["detect"]["bbox"]
            rr, cc = self._inside(*(a.ravel() for a in np.mgrid[b0:b1, b2:b3]))
        return bool(np.isin(self.labels[k][rr, cc], ids).any())

    def true_shadow(self, k: int, ids: np.ndarray) -> np.ndarray:
        """The true shadow (side ``k``) of the object whose footprint labels are ``ids``."""
        return np.isin(self.labels[k], ids) & self.shadow[k]

    def shadow_iou(self, c, true: np.ndarray) -> float:
        """IoU of a contact's shadow with an object's :meth:`true_shadow`."""
        rr, cc = self._pixels(c, c.shadow_mask)
        inter = int(true[rr, cc].sum())
        return inter / max(int(true.sum()) + rr.size - inter, 1)


def _score_leg(gr: xr.Dataset, contacts, truth: dict, footprint: np.ndarray | None = None) -> dict:
    """Counts of one leg (see the module docstring).

    With ``footprint`` (:func:`_survey_leg`) a mine counts as found only through a
    contact on its own echo or shadow (:class:`_Footprints`) within the gate
    (``found_*``), and the gate alone gives ``gate_found_*``; without it, the gate
    alone gives both.
    """
    leg_id = gr.attrs["leg_id"]
    pa = float(gr.attrs["pixel_along_m"])
    views = [(o, v) for o in truth["objects"] for v in o["views"] if v["leg_id"] == leg_id]
    fps = None if footprint is None else _Footprints(gr, footprint)

    def dist(c, v):
        return contact_distance(c, v, pa)

    before = [c for c in contacts if c.info["detect"]["flag"] is None]
    after = [c for c in before if c.false_alarm is None]
    out = {
        "mines": 0,
        "found_before": 0,
        "found_after": 0,
        "gate_found_before": 0,
        "gate_found_after": 0,
        "no_footprint": 0,
        "near_nadir": 0,
        "near_found": 0,
        "shadow_iou": [],
    }
    for k in REASONS:
        out.update({f"fa_any_{k}": 0, f"fa_only_{k}": 0, f"lost_any_{k}": 0, f"lost_only_{k}": 0})
    for o, v in views:
        if o["class"] in MINES and v["in_swath"]:
            gate_cs = [c for c in before if dist(c, v) <= MATCH_GATE_M]
            if fps is None:
                mine_cs = gate_cs
            else:
                side, ids = fps.view_labels(v)
                out["no_footprint"] += ids.size == 0
                mine_cs = [c for c in gate_cs if fps.touches(c, side, ids)]
            hit_after = any(c.false_alarm is None for c in mine_cs)
            if v["ground_range_m"] < NEAR_NADIR * v["altitude_m"]:
                # steeper than ~63 deg grazing: a mine casts (almost) no shadow here
                out["near_nadir"] += 1
                out["near_found"] += hit_after
                continue
            if fps is not None and hit_after:
                # the shadow as the survey's contact has it (detection and snakes)
                true = fps.true_shadow(side, ids)
                out["shadow_iou"].append(
                    max(fps.shadow_iou(c, true) for c in mine_cs if c.false_alarm is None)
                )
            out["mines"] += 1
            out["found_before"] += bool(mine_cs)
            out["found_after"] += hit_after
            out["gate_found_before"] += bool(gate_cs)
            out["gate_found_after"] += any(c.false_alarm is None for c in gate_cs)
            if mine_cs and not hit_after:
                # A lost mine: which rules flagged all its contacts ("any"), and which
                # alone flagged one of them (dropping that rule would have kept it).
                kinds = [_reasons(c) for c in mine_cs]
                for k in REASONS:
                    out[f"lost_any_{k}"] += all(k in r for r in kinds)
                    out[f"lost_only_{k}"] += any(r == [k] for r in kinds)
    for name, group in (("before", before), ("after", after)):
        near = [min((dist(c, v) for _, v in views), default=np.inf) for c in group]
        out[f"fa_{name}"] = sum(d > FA_GATE_M for d in near)
        if name == "before":
            for c, d in zip(group, near, strict=True):
                if d > FA_GATE_M and c.false_alarm is not None:
                    r = _reasons(c)
                    for k in REASONS:
                        out[f"fa_any_{k}"] += k in r
                        out[f"fa_only_{k}"] += r == [k]
        out[f"clutter_{name}"] = sum(
            min((dist(c, v) for o, v in views if o["class"] == "clutter"), default=np.inf)
            <= MATCH_GATE_M
            for c in group
        )
    valid = np.isfinite(gr["intensity"].values).sum()
    out["area_km2"] = float(valid) * pa * float(gr.attrs["pixel_across_m"]) / 1e6
    return out


def _surveys(seeds: list[int], seabeds: tuple[str, ...], line_length_m: float) -> None:
    print(
        f"\n1. simulated legs: seeds {seeds}, seabeds {list(seabeds)}, "
        f"{line_length_m:.0f} m lines, match gate {MATCH_GATE_M} m, FA gate {FA_GATE_M} m"
    )
    print(
        f"{'seabed':8s} {'seed':>4s} {'mines':>5s} {'Pd pre':>6s} {'Pd post':>7s} "
        f"{'FA pre':>6s} {'FA post':>7s} {'clutter':>7s} {'km2':>7s} {'sim s':>6s} {'det s':>6s}"
    )
    totals: dict[str, dict[str, float]] = {}
    for seabed in seabeds:
        tot = totals.setdefault(seabed, {})
        for seed in seeds:
            t0 = time.perf_counter()
            gr, truth, footprint = _survey_leg(seed, seabed, line_length_m, with_footprint=True)
            t1 = time.perf_counter()
            contacts = find_contacts(gr)
            t2 = time.perf_counter()
            s = _score_leg(gr, contacts, truth, footprint)
            for k, v in s.items():
                tot[k] = tot[k] + v if k in tot else v
            print(
                f"{seabed:8s} {seed:4d} {s['mines']:5d} {s['found_before']:6d} "
                f"{s['found_after']:7d} {s['fa_before']:6d} {s['fa_after']:7d} "
                f"{s['clutter_after']:7d} {s['area_km2']:7.4f} {t1 - t0:6.1f} {t2 - t1:6.1f}",
                flush=True,
            )
    print("totals:")
    grand: dict[str, float] = {}
    for seabed, tot in totals.items():
        for k, v in tot.items():
            grand[k] = grand[k] + v if k in grand else v
        _print_totals(seabed, tot)
    _print_totals("all", grand)
    print(
        "  per false-alarm rule (any = the rule fired, only = it alone fired; a lost mine "
        "counts under 'only' if one of its contacts was flagged by that rule alone):"
    )
    print(
        f"  {'seabed':8s} {'rule':9s} {'FA any':>7s} {'FA only':>7s} {'lost any':>8s} "
        f"{'lost only':>9s}"
    )
    for name, t in (*totals.items(), ("all", grand)):
        for k in REASONS:
            print(
                f"  {name:8s} {k:9s} {int(t[f'fa_any_{k}']):7d} {int(t[f'fa_only_{k}']):7d} "
                f"{int(t[f'lost_any_{k}']):8d} {int(t[f'lost_only_{k}']):9d}"
            )


def _print_totals(name: str, t: dict[str, float]) -> None:
    n = max(t["mines"], 1)
    lost = (t["found_before"] - t["found_after"]) / max(t["found_before"], 1)
    g_lost = (t["gate_found_before"] - t["gate_found_after"]) / max(t["gate_found_before"], 1)
    cut = 1.0 - t["fa_after"] / max(t["fa_before"], 1)
    print(
        f"  {name:8s}: mines in swath {int(t['mines'])}, Pd {t['found_before'] / n:.3f} before / "
        f"{t['found_after'] / n:.3f} after FA removal (mines lost {100 * lost:.1f} %); "
        f"false alarms per km2 {t['fa_before'] / t['area_km2']:.0f} before / "
        f"{t['fa_after'] / t['area_km2']:.0f} after (cut {100 * cut:.0f} %); contacts on "
        f"clutter objects {int(t['clutter_before'])} / {int(t['clutter_after'])}; near-nadir "
        f"mine views (ground range < {NEAR_NADIR} x altitude, not counted above) found "
        f"{int(t['near_found'])} of {int(t['near_nadir'])}"
    )
    # With the gate alone a mine counts as found when any contact lies near it: where
    # false alarms are dense (rocky seabed before removal) a stone's often does, and
    # removing that counts as a mine lost.
    disc_km2 = np.pi * MATCH_GATE_M**2 / 1e6
    print(
        f"  {'':8s}  by the {MATCH_GATE_M:.0f} m gate alone (any contact near the mine): Pd "
        f"{t['gate_found_before'] / n:.3f} / {t['gate_found_after'] / n:.3f} (lost "
        f"{100 * g_lost:.1f} %); false alarms within the gate by chance (density x area): "
        f"{t['fa_before'] / t['area_km2'] * disc_km2:.2f} before / "
        f"{t['fa_after'] / t['area_km2'] * disc_km2:.3f} after; mine views without a "
        f"footprint {int(t['no_footprint'])}"
    )
    ious = t.get("shadow_iou", [])
    if ious:
        print(
            f"  {'':8s}  shadow IoU of the survey's contacts against the mine's true shadow "
            f"(mines found after removal): median {np.median(ious):.3f} over {len(ious)}"
        )


def _views(seeds: list[int], per_combo: int) -> None:
    from mlo.sim import simulate_view
    from mlo.sim.scene import random_object

    print(
        f"\n2. single views: seeds {seeds}, {per_combo} view(s) per seabed x mine class, "
        "altitude 6-12 m, ground range 10-45 m, random aspect, 0.1 m pixels"
    )
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(1000 + seed)
        for seabed in SEABEDS:
            for cls in MINES:
                for _ in range(per_combo):
                    obj = random_object(cls, "mine", rng)
                    view = simulate_view(
                        obj,
                        altitude_m=float(rng.uniform(6.0, 12.0)),
                        ground_range_m=float(rng.uniform(10.0, 45.0)),
                        aspect_deg=float(rng.uniform(0.0, 180.0)),
                        seabed=seabed,
                        pixel_m=0.1,
                        rng=rng,
                    )
                    c = extract_view(
                        view.snippet, view.geometry, seed_rc=tuple(view.object["center_rc"])
                    )
                    iou = mask_iou(c.shadow_mask, view.true_shadow_mask)
                    rows.append((seabed, cls, iou, c.false_alarm is None, c.shadow_mask.any()))
    arr = np.array([r[2] for r in rows])
    found = np.array([r[4] for r in rows])
    print(
        f"  shadow IoU vs true shadow, mines: median {np.median(arr):.3f} over all {arr.size} "
        f"views (a view with no pair counts 0); median {np.median(arr[found]):.3f} over the "
        f"{int(found.sum())} with a shadow extracted"
    )
    for seabed in SEABEDS:
        sel = np.array([r[0] == seabed for r in rows])
        print(f"    {seabed:8s}: median {np.median(arr[sel]):.3f} ({int(sel.sum())} views)")


def _gr_leg(intensity: np.ndarray, pixel_m: float, altitude_m: float) -> xr.Dataset:
    n_ping, n_gr = intensity.shape[1:]
    nav = {
        "time": np.datetime64("2026-01-01T00:00:00", "ns")
        + (np.arange(n_ping) * 100_000_000).astype("timedelta64[ns]"),
        "lat": np.full(n_ping, 48.45),
        "lon": np.full(n_ping, -68.5),
        "heading": np.zeros(n_ping),
        "altitude": np.full(n_ping, altitude_m),
        "depth": np.full(n_ping, 10.0),
        "speed": np.full(n_ping, 1.5),
        "pitch": np.zeros(n_ping),
        "roll": np.zeros(n_ping),
    }
    coords = {
        "side": ["port", "starboard"],
        "ground_range": ("ground_range", pixel_m / 2 + pixel_m * np.arange(n_gr)),
    }
    coords.update({k: ("ping", nav[k]) for k in PING_COORDS})
    return xr.Dataset(
        {"intensity": (("side", "ping", "ground_range"), intensity.astype(np.float32))},
        coords=coords,
        attrs={"pixel_along_m": pixel_m, "pixel_across_m": pixel_m, "leg_id": "speed"},
    )


def _speed(n_ping: int, n_gr: int, n_objects: int) -> None:
    from mlo.sim import simulate_view
    from mlo.sim.scene import random_object

    pixel, alt = 0.1, 15.0
    rng = np.random.default_rng(7)
    # Seabed speckle matched to the simulator's (gamma amplitude, variance ~0.09).
    img = rng.gamma(11.0, 1.0 / 11.0, size=(2, n_ping, n_gr)).astype(np.float32)
    pasted = []  # (side, row, ground range m, highlight contrast of the view)
    for _ in range(n_objects):
        side = int(rng.integers(2))
        gr = float(rng.uniform(10.0, n_gr * pixel - 15.0))
        view = simulate_view(
            random_object(MINES[int(rng.integers(3))], "mine", rng),
            altitude_m=alt,
            ground_range_m=gr,
            aspect_deg=float(rng.uniform(0, 180)),
            seabed="sand",
            pixel_m=pixel,
            rng=rng,
        )
        h, w = view.snippet.shape
        r0 = int(rng.integers(0, n_ping - h))
        c0 = round(view.geometry.range0_m / pixel)
        w = min(w, n_gr - c0)
        img[side, r0 : r0 + h, c0 : c0 + w] = view.snippet[:, :w]
        hl, sh = view.true_highlight_mask, view.true_shadow_mask
        bg = float(np.nanmean(view.snippet[~hl & ~sh]))
        contrast = float(np.nanmean(view.snippet[hl])) / bg if hl.any() else 0.0
        cr, cc = view.object["center_rc"]
        pasted.append((SIDES[side], r0 + cr, view.geometry.range0_m + cc * pixel, contrast))
    leg = _gr_leg(img, pixel, alt)
    mpx = img.size / 1e6
    print(f"\n3. speed: {n_ping} pings x 2 x {n_gr} bins ({mpx:.1f} Mpx), {n_objects} mines pasted")
    det_on = detect(leg)
    det_off = detect(leg, use_prescreen=False)
    t0 = time.perf_counter()
    contacts = extract(leg, det_on)
    t_extract = time.perf_counter() - t0
    s_on, s_off = det_on.stats, det_off.stats
    r_max = float(np.hypot(n_gr * pixel, alt))
    record_s = n_ping * 1.1 * 2.0 * r_max / 1500.0
    total = s_on["seconds"] + t_extract
    print(
        f"  MRF with prescreen: {s_on['megapixels_per_s']:.2f} Mpx/s "
        f"({s_on['tiles_skipped']} of {s_on['tiles']} tiles skipped, {s_on['seconds']:.1f} s)"
    )
    print(
        f"  MRF without prescreen: {s_off['megapixels_per_s']:.2f} Mpx/s ({s_off['seconds']:.1f} s)"
    )
    # Far out the renderer's noise floor swamps a mine (its highlight no brighter than
    # the seabed): such pasted mines are counted apart, as no detector can see them.
    visible = [p for p in pasted if p[3] >= VISIBLE_CONTRAST]
    found = [
        any(
            c.side == p[0]
            and np.hypot((c.ping - p[1]) * pixel, c.position_ground_range_m - p[2]) <= MATCH_GATE_M
            and c.false_alarm is None
            for c in contacts
        )
        for p in pasted
    ]
    n_vis_found = sum(f for f, p in zip(found, pasted, strict=True) if p[3] >= VISIBLE_CONTRAST)
    print(
        f"  pasted mines: {len(visible)} of {len(pasted)} with a highlight at least "
        f"{VISIBLE_CONTRAST} x the seabed in their own view (farthest "
        f"{max((p[2] for p in visible), default=0.0):.0f} m; beyond, the renderer's noise hides "
        f"them); unflagged contacts on {n_vis_found} of those {len(visible)} and on "
        f"{sum(found) - n_vis_found} of the rest"
    )
    print(
        f"  detect + extract: {total:.1f} s ({len(contacts)} contacts, "
        f"{sum(c.false_alarm is None for c in contacts)} unflagged); the leg took {record_s:.0f} s "
        f"to record -> ratio {total / record_s:.3f}"
    )


def _real() -> None:
    print("\n4. real data")
    scotsman = DATA / "scotsman" / "scotsman-iver2.xtf"
    if scotsman.exists():
        import warnings

        from mlo.io import open_xtf
        from mlo.preprocess import preprocess

        with warnings.catch_warnings():
            # ping 0 of this file has no navigation; the reader says so and drops it
            warnings.simplefilter("ignore")
            gr = preprocess(open_xtf(scotsman)).load()
        contacts = find_contacts(gr)
        wreck = [
            c
            for c in contacts
            if c.side == "starboard"
            and c.false_alarm
            and c.false_alarm.startswith("too large")
            and abs(c.ping - 280) < 60
        ]
        port = [c for c in contacts if c.side == "port" and c.false_alarm is None]
        print(
            f"  Scotsman: {len(contacts)} contacts; wreck found and flagged too large: "
            f"{bool(wreck)} ({len(wreck)} pieces); port contacts: {len(port)} at "
            + ", ".join(f"ping {c.ping:.0f} / {c.ground_range_m:.1f} m" for c in port)
        )
    else:
        print(f"  Scotsman: {scotsman} absent, skipped")
    sdvd = DATA / "sdvd"
    if sdvd.exists():
        from scipy import ndimage
        from skimage import io

        from mlo.detect import segment

        all_iou, at_target = [], []
        for path in sorted((sdvd / "images").glob("*.png")):
            img = io.imread(path).astype(np.float32)
            img = img[..., 0] if img.ndim == 3 else img
            mask = io.imread(sdvd / "masks" / path.name)
            mask = (mask[..., 0] if mask.ndim == 3 else mask) > 127
            hl = segment(img + 1.0, background_block=64) == 2
            comps, _ = ndimage.label(hl, structure=np.ones((3, 3)))
            near = np.isin(comps, np.unique(comps[mask & (comps > 0)])) & (comps > 0)
            all_iou.append(mask_iou(hl, mask))
            at_target.append(mask_iou(near, mask))
        print(
            f"  SDVD ({len(all_iou)} tiles): median highlight IoU against the hand-drawn masks "
            f"{np.median(at_target):.3f} for the MRF highlight components at the target, "
            f"{np.median(all_iou):.3f} for every highlight pixel of the tile (logs and debris "
            f"count against it)"
        )
    else:
        print(f"  SDVD: {sdvd} absent, skipped")


#: Variants of :func:`_phases`: (name, keywords of find_contacts' extraction).
PHASE_VARIANTS = (
    ("before", {"snake_kernel": "numpy", "pre_snake_margin": 4.0}),
    ("after", {}),
)


def _phase_row(stats: dict, total: float) -> dict[str, float]:
    """Seconds per phase from :func:`mlo.extract.find_contacts`'s detection stats."""
    row = {
        "coverage mask": stats["coverage_seconds"],
        "MRF": stats["seconds"],
        "candidates": stats["candidates_seconds"],
        "seabed map": stats.get("seabed_seconds", 0.0),
        **stats["extract_seconds"],
    }
    row["other"] = total - sum(row.values())
    row["total"] = total
    return row


def _phases(quick: bool) -> None:
    from benchmarks.seabed import _spec
    from mlo.extract import EXTRACT_PHASES, cooperating_snakes, init_from_masks, shadow_rows
    from mlo.preprocess import preprocess
    from mlo.sim.simulate import simulate_survey
    from pipeline.config import PipelineConfig

    print("\n5. per-phase seconds of find_contacts, before and after (issue 21)")
    # The compiled kernel loads (or, the first time, compiles) once per process.
    start = time.perf_counter()
    img = np.ones((12, 12))
    highlight = np.zeros((12, 12), dtype=bool)
    shadow = highlight.copy()
    highlight[3:8, 3:5] = True
    shadow[3:8, 5:9] = True
    state, _ = cooperating_snakes(img, init_from_masks(highlight, shadow, gap_px=1), gap_px=1)
    shadow_rows(img, state, max_rows=6)
    print(f"  snake kernel loaded in {time.perf_counter() - start:.1f} s (once per process)")
    config = PipelineConfig()
    leg_index = 0 if quick else 2
    table: dict[tuple[str, str], dict[str, float]] = {}
    for family in ("flat_sand", "rock_outcrop"):
        with tempfile.TemporaryDirectory() as tmp:
            survey = simulate_survey(_spec(301, family, quick), Path(tmp), write=False)
        gr = preprocess(survey.legs[leg_index]).load()
        found = {}
        for name, extra in PHASE_VARIANTS:
            kw = {**config.extract.kwargs(), **extra}
            t0 = time.perf_counter()
            contacts, det = find_contacts(
                gr, detect_params=config.detect.kwargs(), return_detections=True, **kw
            )
            table[family, name] = _phase_row(det.stats, time.perf_counter() - t0)
            found[name] = contacts
        _print_changes(family, found["before"], found["after"])
    phases = ["coverage mask", "MRF", "candidates", "seabed map", *EXTRACT_PHASES, "other", "total"]
    cols = [(f, n) for f in ("flat_sand", "rock_outcrop") for n, _ in PHASE_VARIANTS]
    print("  " + f"{'seconds':38s}" + "".join(f"{f[:10] + ' ' + n:>20s}" for f, n in cols))
    for phase in phases:
        print("  " + f"{phase:38s}" + "".join(f"{table[c][phase]:20.2f}" for c in cols))


def _print_changes(family: str, before: list, after: list) -> None:
    """Which contacts changed between the variants (position, flag, log-LR)."""

    def key(c):
        return (c.contact_id, c.ping, c.ground_range_m, c.false_alarm, repr(c.mine_log_lr))

    changed = [b for a, b in zip(before, after, strict=True) if key(a) != key(b)]
    print(
        f"  {family}: {len(after)} contacts ({sum(c.false_alarm is None for c in after)} "
        f"unflagged), {len(changed)} changed from before"
        + ("".join(f"\n    {c.contact_id}: {c.false_alarm}" for c in changed[:10]))
    )


#: Margins tried by :func:`_margins` (log-LR units under ``min_log_lr``).
MARGINS = (4.0, 3.5, 3.0, 2.5, 2.0, 1.0)


def _margin_rows(family: str, seed: int, quick: bool) -> list[dict]:
    """Every candidate of a survey with the snakes run on all: pre and post log-LRs."""
    from benchmarks.seabed import _spec
    from mlo.preprocess import preprocess
    from mlo.sim.simulate import simulate_survey
    from pipeline.config import PipelineConfig

    config = PipelineConfig()
    with tempfile.TemporaryDirectory() as tmp:
        survey = simulate_survey(_spec(seed, family, quick), Path(tmp), write=False)
    rows = []
    for leg in survey.legs:
        gr = preprocess(leg).load()
        pa = float(gr.attrs["pixel_along_m"])
        views = [
            v
            for o in survey.truth["objects"]
            if o["subtype"] == "mine"
            for v in o["views"]
            if v["leg_id"] == gr.attrs["leg_id"]
        ]
        # A finite margin far beyond any log-LR: every candidate's evidence before the
        # snakes is measured and recorded, none is rejected.
        kw = {**config.extract.kwargs(), "pre_snake_margin": 1e9}
        for c in find_contacts(gr, detect_params=config.detect.kwargs(), **kw):
            sizes = c.info["extract"]["sizes"]
            if c.info["detect"]["flag"] is not None or "pre_snake_log_lr" not in sizes:
                continue
            rows.append(
                {
                    "pre": sizes["pre_snake_log_lr"],
                    "post": c.mine_log_lr,
                    "unflagged": c.false_alarm is None,
                    "mine": any(contact_distance(c, v, pa) <= MATCH_GATE_M for v in views),
                }
            )
    return rows


def _margins(quick: bool) -> None:
    from benchmarks.seabed import CALIBRATION_FAMILIES, CALIBRATION_SEEDS
    from mlo.extract import SnakeParams

    print("\n6. pre-snake margin: candidates rejected before the snakes, and what they lose")
    floor = SnakeParams.DEFAULTS["min_log_lr"]
    groups = {
        "calibration": [(f, s) for f in CALIBRATION_FAMILIES for s in CALIBRATION_SEEDS],
        "held out": [(f, s) for f in ("rock_outcrop", "boulder_field") for s in (301, 302)],
    }
    if quick:
        groups = {"calibration": [("flat_sand", CALIBRATION_SEEDS[0])]}
    for name, surveys in groups.items():
        rows = [r for family, seed in surveys for r in _margin_rows(family, seed, quick)]
        kept = [r for r in rows if r["post"] >= floor]
        worst = min((r["pre"] - floor for r in kept), default=float("nan"))
        worst_mine = min((r["pre"] - floor for r in kept if r["mine"]), default=float("nan"))
        n_mines = sum(r["mine"] for r in kept)
        print(
            f"  {name} ({len(surveys)} surveys): {len(rows)} candidates judged before the "
            f"snakes, {len(kept)} pass the evidence test after them ({n_mines} mine views); "
            f"their evidence before the snakes at worst {worst:+.2f} from the threshold "
            f"({worst_mine:+.2f} for a mine view)"
        )
        for margin in MARGINS:
            out = [r for r in rows if r["pre"] < floor - margin]
            lost = [r for r in out if r["post"] >= floor]
            unflagged = [r for r in out if r["unflagged"]]
            share = 100 * len(out) / max(len(rows), 1)
            print(
                f"    margin {margin:3.1f}: {len(out):5d} rejected ({share:4.1f} %), losing "
                f"{len(lost)} evidence survivors ({sum(r['mine'] for r in lost)} mine views) "
                f"and {len(unflagged)} unflagged contacts "
                f"({sum(r['mine'] for r in unflagged)} mine views)"
            )


def main(quick: bool = False) -> None:
    """Print the detection and extraction figures (``quick``: small sizes, < 60 s)."""
    if quick:
        _surveys([0], ("ripples",), 50.0)
        _views([0], 1)
        _speed(600, 800, 4)
    else:
        _surveys([0, 1, 2, 3, 4], SEABEDS, 120.0)
        _views([0, 1, 2, 3, 4], 3)
        _speed(3000, 2000, 40)
    _real()
    _phases(quick)
    _margins(quick)

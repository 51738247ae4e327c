"""Simulate a whole survey: scene, legs through the renderer, XTF files and truth.json.

:func:`default_survey` is the built-in survey that ``mlo demo`` uses;
:func:`simulate_survey` runs any :class:`mlo.sim.survey.SurveySpec`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from mlo.leg import make_leg, validate_leg
from mlo.provenance import jsonable, provenance_record, stamp
from mlo.sim.families import SEABED_FAMILIES, seabed_family
from mlo.sim.io import write_leg, write_truth
from mlo.sim.render import mean_seabed_level, quantise, render_pings
from mlo.sim.render import object_masks as render_object_masks
from mlo.sim.scene import (
    CLUTTER_SUBTYPES,
    Scene,
    build_seabed,
    make_solid,
    random_object,
    top_height,
)
from mlo.sim.survey import LegPlan, LocalGrid, SurveySpec, Track, lawnmower_plan, simulate_track
from mlo.sim.truth import echo_ratios, object_views

__all__ = [
    "FAMILY_SURVEY_DEFAULTS",
    "SurveyResult",
    "default_survey",
    "place_objects",
    "simulate_survey",
    "survey_spec",
    "vary_mines",
]

_MINES = ("cylinder", "sphere", "cone")
#: Every class and clutter kind, placed first so that any survey with >= 9 objects has all.
_EVERY_KIND: tuple[tuple[str, str], ...] = (
    *((c, "mine") for c in _MINES),
    *(("clutter", s) for s in CLUTTER_SUBTYPES),
)
#: What :func:`survey_spec` sets with a seabed ``family`` unless told otherwise.
FAMILY_SURVEY_DEFAULTS: Mapping[str, float] = MappingProxyType(
    {"faint_mine_fraction": 0.3, "deep_burial_fraction": 0.3}
)
#: Extra entropy of the stream that draws a family's seabed from the survey seed.
_FAMILY_STREAM = 0x5EABED


@dataclass
class SurveyResult:
    """A simulated survey.

    Attributes
    ----------
    legs : list of xarray.Dataset
        The Legs as written (intensity integer-valued float32, recorded nav).
    truth : dict
        As written to truth.json (schema in the project's contracts).
    paths : list of pathlib.Path
        The XTF files, in leg order (empty with ``write=False``).
    truth_path : pathlib.Path or None
    scene : Scene
    tracks : list of Track
        True and recorded motion of each leg.
    plans : list of LegPlan
    object_masks : list of ndarray of int8, shape (2, n_pings, n_samples)
        With ``object_masks=True``: per leg (sides in ``mlo.leg.SIDES`` order, slant
        range) 1 where an object's echo makes a highlight, 2 where it casts a shadow,
        0 elsewhere (:func:`mlo.sim.render.object_masks`); else empty.
    """

    legs: list[xr.Dataset]
    truth: dict[str, Any]
    paths: list[Path] = field(default_factory=list)
    truth_path: Path | None = None
    scene: Scene | None = None
    tracks: list[Track] = field(default_factory=list)
    plans: list[LegPlan] = field(default_factory=list)
    object_masks: list[np.ndarray] = field(default_factory=list)


def default_survey() -> SurveySpec:
    """The built-in survey: fixed seed, 6 legs (4 lines + 2 cross lines), 24 objects.

    Every class (cylinder, sphere, cone) and every clutter kind (rock, boulder,
    box, tyre, pipe, log) is present; the seabed has two ripple fields, mud,
    gravel and rock patches and a gentle slope.

    Returns
    -------
    SurveySpec
    """
    return SurveySpec()


def survey_spec(
    *,
    seed: int | None = None,
    legs: int | None = None,
    objects: int | None = None,
    base: SurveySpec | None = None,
    family: str | None = None,
    faint_mine_fraction: float | None = None,
    deep_burial_fraction: float | None = None,
) -> SurveySpec:
    """The default survey with another seed, number of legs, objects or seabed family.

    ``legs`` legs are split into ``legs - legs // 3`` parallel lines and ``legs // 3``
    cross lines.

    Parameters
    ----------
    seed : int, optional
        Random seed of the scene, objects and legs (and of the family's seabed).
    legs : int, optional
        Number of legs (at least 1).
    objects : int, optional
        Number of objects.
    base : SurveySpec, optional
        The survey to change (default :func:`default_survey`).
    family : str, optional
        None keeps the base survey's seabed; a name of
        :data:`mlo.sim.families.SEABED_FAMILIES` draws a seabed of that family over
        the base seabed's extent from the seed; ``"random"`` first picks the family
        from the seed. A family also sets :data:`FAMILY_SURVEY_DEFAULTS`.
    faint_mine_fraction, deep_burial_fraction : float, optional
        Override the base's (or the family's) fractions of glass-fibre and deeply
        buried mines (:class:`mlo.sim.survey.SurveySpec`).

    Returns
    -------
    SurveySpec

    Raises
    ------
    ValueError
        If ``legs`` is under 1 or ``family`` is unknown (the message lists the families).
    """
    if family is not None and family != "random" and family not in SEABED_FAMILIES:
        msg = f"unknown seabed family {family!r}; valid: {['random', *sorted(SEABED_FAMILIES)]}"
        raise ValueError(msg)
    spec = default_survey() if base is None else base
    changes: dict[str, Any] = {}
    if seed is not None:
        changes["seed"] = int(seed)
    if legs is not None:
        if legs < 1:
            msg = f"legs must be >= 1, got {legs}"
            raise ValueError(msg)
        changes["n_cross_lines"] = legs // 3
        changes["n_lines"] = legs - legs // 3
    if objects is not None:
        changes["n_objects"] = int(objects)
    if family is not None:
        rng = np.random.default_rng([int(changes.get("seed", spec.seed)), _FAMILY_STREAM])
        if family == "random":
            names = sorted(SEABED_FAMILIES)
            family = names[int(rng.integers(len(names)))]
        changes["seabed"] = seabed_family(family, rng, spec.seabed.extent_m)
        changes.update(FAMILY_SURVEY_DEFAULTS)
    if faint_mine_fraction is not None:
        changes["faint_mine_fraction"] = float(faint_mine_fraction)
    if deep_burial_fraction is not None:
        changes["deep_burial_fraction"] = float(deep_burial_fraction)
    return replace(spec, **changes)


def place_objects(spec: SurveySpec, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Draw the survey's objects and their positions.

    The first nine are one of each class and clutter kind; the rest are two
    mines (classes in turn) for each clutter object (kinds in turn). Positions are
    uniform in ``spec.object_area_m`` with at least ``min_separation_m`` plus both
    objects' sizes between centres.

    Parameters
    ----------
    spec : SurveySpec
    rng : numpy.random.Generator

    Returns
    -------
    list of dict
        Truth dicts with ``id``, ``class``, ``subtype``, ``x``, ``y`` and ``params``.

    Raises
    ------
    ValueError
        If an object finds no place in 2,000 draws.
    """
    kinds = list(_EVERY_KIND[: spec.n_objects])
    n_mine = n_clutter = 0
    while len(kinds) < spec.n_objects:
        # two mines for each clutter object, classes and kinds in turn
        if (len(kinds) - len(_EVERY_KIND)) % 3 < 2:
            kinds.append((_MINES[n_mine % 3], "mine"))
            n_mine += 1
        else:
            kinds.append(("clutter", CLUTTER_SUBTYPES[n_clutter % len(CLUTTER_SUBTYPES)]))
            n_clutter += 1
    order = rng.permutation(len(kinds))
    objects: list[dict[str, Any]] = []
    placed: list[tuple[float, float, float]] = []
    ax, ay = spec.object_area_m
    for n, k in enumerate(order):
        cls, subtype = kinds[k]
        obj = random_object(cls, subtype, rng)
        reach = make_solid(obj, None).bound_radius
        for _ in range(2000):
            x, y = rng.uniform(-ax, ax), rng.uniform(-ay, ay)
            if all(
                np.hypot(x - px, y - py) >= spec.min_separation_m + reach + pr
                for px, py, pr in placed
            ):
                break
        else:
            msg = (
                f"cannot place {spec.n_objects} objects {spec.min_separation_m} m apart in "
                f"+-{spec.object_area_m} m; lower n_objects or min_separation_m"
            )
            raise ValueError(msg)
        placed.append((x, y, reach))
        obj.update({"id": f"O{n + 1:03d}", "x": float(x), "y": float(y)})
        objects.append(obj)
    return objects


def vary_mines(
    objects: list[dict[str, Any]],
    *,
    faint_mine_fraction: float,
    deep_burial_fraction: float,
    rng: np.random.Generator,
) -> None:
    """Make some mines glass fibre and some deeply buried (``objects`` changed in place).

    Each mine in turn is glass fibre (``params["material"] = "glass_fibre"``, see
    :data:`mlo.sim.scene.MATERIALS`) with chance ``faint_mine_fraction``, then deeply
    buried with chance ``deep_burial_fraction``: ``burial_m`` becomes 0.4-0.7 of the
    radius (of the height for a cone). A fraction of 0 draws nothing.

    Parameters
    ----------
    objects : list of dict
        Truth dicts from :func:`place_objects`.
    faint_mine_fraction, deep_burial_fraction : float
        Chances in [0, 1].
    rng : numpy.random.Generator
    """
    for obj in objects:
        if obj["subtype"] != "mine":
            continue
        p = obj["params"]
        if faint_mine_fraction > 0 and rng.uniform() < faint_mine_fraction:
            p["material"] = "glass_fibre"
        if deep_burial_fraction > 0 and rng.uniform() < deep_burial_fraction:
            ref = (
                p.get("height_m", 0.8 * p["radius_m"]) if obj["class"] == "cone" else p["radius_m"]
            )
            p["burial_m"] = float(ref * rng.uniform(0.4, 0.7))


def _burial(obj: dict[str, Any]) -> tuple[float, float | None]:
    """Burial depth (m) and its fraction of the radius (height for cones, boxes, tyres)."""
    p = obj["params"]
    burial = float(p.get("burial_m", 0.0))
    if obj["class"] in ("sphere", "cylinder") or obj["subtype"] in ("pipe", "log"):
        return burial, burial / float(p["radius_m"])
    if "height_m" in p:
        return burial, burial / float(p["height_m"])
    if obj["class"] == "cone":
        return burial, burial / (0.8 * float(p["radius_m"]))
    return burial, None


def _axis_bearing(obj: dict[str, Any]) -> float:
    p = obj["params"]
    if "orientation_deg" in p and obj["class"] != "sphere":
        return float(p["orientation_deg"])
    return float("nan")


def _swath_area_km2(tracks: list[Track], g_max: float) -> float:
    """Area covered by the union of the swaths (1 m raster)."""
    xy = np.concatenate([t.xy for t in tracks])
    lo = xy.min(axis=0) - g_max - 1
    hi = xy.max(axis=0) + g_max + 1
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 1.0), np.arange(lo[1], hi[1], 1.0))
    covered = np.zeros(gx.shape, dtype=bool)
    for t in tracks:
        step = max(1, t.xy.shape[0] // 200)
        for x, y in t.xy[::step]:
            covered |= np.hypot(gx - x, gy - y) <= g_max
    return float(covered.sum() / 1e6)


def simulate_survey(
    spec: SurveySpec,
    out_dir: str | Path | None,
    *,
    write: bool = True,
    object_masks: bool = False,
) -> SurveyResult:
    """Simulate a survey: render every leg, write ``leg_XX.xtf`` and ``truth.json``.

    Parameters
    ----------
    spec : SurveySpec
        E.g. :func:`default_survey` or :func:`survey_spec`.
    out_dir : str or Path or None
        Folder for the files (created if needed); may be None with ``write=False``.
    write : bool
        Write the files (default). With False the legs and truth are only returned.
    object_masks : bool
        Also return each leg's true object highlight and shadow
        (:attr:`SurveyResult.object_masks`; the legs and truth are unchanged).

    Returns
    -------
    SurveyResult

    Raises
    ------
    ValueError
        If ``write`` is True without ``out_dir``, or the objects cannot be placed.
    """
    if write and out_dir is None:
        msg = "out_dir is required when write=True"
        raise ValueError(msg)
    seeds = np.random.SeedSequence(spec.seed)
    # a fourth stream for the mines' materials and burial: the first three are as before
    s_scene, s_objects, s_legs, s_mines = seeds.spawn(4)
    seabed = build_seabed(spec.seabed, np.random.default_rng(s_scene))
    objects = place_objects(spec, np.random.default_rng(s_objects))
    vary_mines(
        objects,
        faint_mine_fraction=spec.faint_mine_fraction,
        deep_burial_fraction=spec.deep_burial_fraction,
        rng=np.random.default_rng(s_mines),
    )
    scene = Scene.from_objects(seabed, objects)
    grid = LocalGrid(spec.origin_lat, spec.origin_lon)
    plans = lawnmower_plan(spec)
    sonar = spec.sonar
    out = None if out_dir is None else Path(out_dir)
    if write:
        out.mkdir(parents=True, exist_ok=True)
    obj_xy = np.array([[o["x"], o["y"]] for o in objects]).reshape(-1, 2)
    ground_z = seabed.height(obj_xy[:, 0], obj_xy[:, 1]) if objects else np.zeros(0)
    tops = np.array([top_height(s, float(z)) for s, z in zip(scene.solids, ground_z, strict=True)])
    bearings = np.array([_axis_bearing(o) for o in objects])
    survey = _Survey(
        spec=spec,
        scene=scene,
        grid=grid,
        params={"spec": dataclasses.asdict(spec)},
        obj_xy=obj_xy,
        ground_z=ground_z,
        tops=tops,
        bearings=bearings,
        reach=np.array([s.bound_radius for s in scene.solids]),
        object_masks=object_masks,
    )
    legs, paths, tracks, leg_entries, masks = [], [], [], [], []
    views: list[list[dict[str, Any]]] = [[] for _ in objects]
    t0 = np.datetime64(spec.start_time, "ns")
    leg_seeds = s_legs.spawn(len(plans))
    for plan, leg_seed in zip(plans, leg_seeds, strict=True):
        leg = _simulate_leg(survey, plan, np.random.default_rng(leg_seed), t0)
        if leg.mask is not None:
            masks.append(leg.mask)
        legs.append(leg.leg)
        tracks.append(leg.track)
        if write:
            paths.append(write_leg(leg.leg, out / leg.entry["file"]))
        for i, v in enumerate(leg.views):
            views[i].append(v)
        leg_entries.append(leg.entry)
        t0 = leg.time[-1] + np.timedelta64(int(spec.leg_gap_s * 1e3), "ms")
    g_max = float(np.sqrt(sonar.slant_range_max_m**2 - spec.motion.altitude_m**2))
    truth = {
        "seed": int(spec.seed),
        "crs": grid.epsg,
        "area_km2": _swath_area_km2(tracks, g_max),
        "origin": {
            "lat": spec.origin_lat,
            "lon": spec.origin_lon,
            "easting": float(grid.e0),
            "northing": float(grid.n0),
        },
        "sonar": dataclasses.asdict(sonar),
        "provenance": [provenance_record("mlo.sim.simulate_survey", survey.params)],
        "seabed": {
            "family": spec.seabed.family,
            "params": jsonable(dataclasses.asdict(spec.seabed)),
            "relief_counts": dict(seabed.relief_counts),
        },
        "legs": leg_entries,
        "objects": [
            _truth_object(o, grid, float(z), float(top), v)
            for o, z, top, v in zip(objects, ground_z, tops, views, strict=True)
        ],
    }
    truth_path = write_truth(truth, out / "truth.json") if write else None
    return SurveyResult(
        legs=legs,
        truth=truth,
        paths=paths,
        truth_path=truth_path,
        scene=scene,
        tracks=tracks,
        plans=plans,
        object_masks=masks,
    )


@dataclass(frozen=True)
class _Survey:
    """What every leg of :func:`simulate_survey` shares: the scene and the objects' truth."""

    spec: SurveySpec
    scene: Scene
    grid: LocalGrid
    #: Provenance parameters of the survey.
    params: dict[str, Any]
    #: Objects' scene positions (n, 2), seabed heights, top heights and axis bearings.
    obj_xy: np.ndarray
    ground_z: np.ndarray
    tops: np.ndarray
    bearings: np.ndarray
    #: Objects' bounding radii, metres.
    reach: np.ndarray
    #: Whether to return the legs' true object masks.
    object_masks: bool


class _SimLeg(NamedTuple):
    """One rendered leg of :func:`simulate_survey`."""

    leg: xr.Dataset
    track: Track
    #: Ping times (datetime64[ns]).
    time: np.ndarray
    #: True object masks (2, n_pings, n_samples), or None when not asked for.
    mask: np.ndarray | None
    #: Each object's view in this leg (empty without objects).
    views: list[dict[str, Any]]
    #: The leg's entry of truth.json.
    entry: dict[str, Any]


def _simulate_leg(
    survey: _Survey, plan: LegPlan, rng: np.random.Generator, t0: np.datetime64
) -> _SimLeg:
    """Fly and render one leg starting at time ``t0``; its Leg, masks, views and entry."""
    spec, grid, sonar = survey.spec, survey.grid, survey.spec.sonar
    track = simulate_track(plan, spec, rng)
    z_bed = survey.scene.seabed.height(track.xy[:, 0], track.xy[:, 1])
    z_sonar = z_bed + track.altitude_m
    res = render_pings(
        survey.scene,
        np.column_stack([track.xy, z_sonar]),
        track.heading_deg,
        altitude_m=track.altitude_m,
        pitch_deg=track.pitch_deg,
        roll_deg=track.roll_deg,
        spec=sonar,
        rng=rng,
        components=True,  # for the masks and echo ratios; the amplitudes do not change
    )
    bin_m = sonar.slant_range_max_m / sonar.n_samples
    level = mean_seabed_level(res.components["seabed_unoccluded"], smooth_px=1.0 / bin_m)
    hl, sh = render_object_masks(res.components, seabed_mean=level)
    # 3: the object returns, fainter than the seabed level (echo_ratios' fallback)
    faint = res.components["objects"] > 0
    codes = np.where(hl, 1, np.where(sh, 2, np.where(faint, 3, 0))).astype(np.int8)
    mask = np.where(codes == 3, 0, codes).astype(np.int8) if survey.object_masks else None
    intensity = quantise(res.amplitude)
    lon, lat = grid.to_lonlat(track.nav_xy[:, 0], track.nav_xy[:, 1])
    north = grid.grid_north_bearing(track.nav_xy[:, 0], track.nav_xy[:, 1])
    true_north = grid.grid_north_bearing(track.xy[:, 0], track.xy[:, 1])
    time = t0 + np.round(track.time_s * 100).astype(np.int64) * np.timedelta64(10, "ms")
    # values as an XTF file stores them (float32 fields), so a round trip is exact
    f32 = np.float32
    nav = {
        "time": time,
        "lat": lat,
        "lon": lon,
        "heading": np.mod(track.nav_heading_deg + north, 360.0).astype(f32),
        "altitude": track.altitude_m.astype(f32),
        "depth": (spec.water_depth_m - z_sonar).astype(f32),
        "speed": track.speed_m_s.astype(f32),
        "pitch": track.pitch_deg.astype(f32),
        "roll": track.roll_deg.astype(f32),
    }
    leg = make_leg(
        intensity,
        slant_range=res.slant_range,
        nav=nav,
        attrs={
            "frequency_hz": float(sonar.frequency_hz),
            "sound_speed_m_s": float(sonar.sound_speed_m_s),
            "slant_range_max_m": float(sonar.slant_range_max_m),
            "sonar": "mlo.sim",
            "source": f"mlo.sim simulated survey, seed {spec.seed}",
            "leg_id": plan.leg_id,
        },
    )
    stamp(leg, "mlo.sim.simulate_survey", {**survey.params, "leg": dataclasses.asdict(plan)})
    validate_leg(leg)
    views = []
    if survey.obj_xy.shape[0]:
        views = list(
            object_views(
                survey.obj_xy,
                survey.ground_z,
                survey.tops,
                survey.bearings,
                track,
                z_sonar,
                leg_id=plan.leg_id,
                slant_range_max_m=sonar.slant_range_max_m,
                n_samples=sonar.n_samples,
                heading_true_offset_deg=true_north,
            )
        )
        echoes = echo_ratios(
            intensity,
            codes,
            views,
            objects_xy=survey.obj_xy,
            ground_z=survey.ground_z,
            reach_m=survey.reach,
            track=track,
            sonar_z=z_sonar,
            slant_range=res.slant_range,
        )
        for v, (ratio, n_hl) in zip(views, echoes, strict=True):
            v["echo_ratio"] = ratio
            v["highlight_px"] = n_hl
    plan_heading_true = float(
        np.mod(plan.heading_deg + grid.grid_north_bearing(*plan.start_xy)[0], 360.0)
    )
    entry = {
        "leg_id": plan.leg_id,
        "file": f"{plan.leg_id}.xtf",
        "heading_deg": plan_heading_true,
        "n_pings": int(track.xy.shape[0]),
        "start_time": str(time[0]),
        "length_m": plan.length_m,
        "nav_error_rms_m": float(np.sqrt(np.mean((track.nav_xy - track.xy) ** 2))),
    }
    return _SimLeg(leg, track, time, mask, views, entry)


def _truth_object(
    obj: dict[str, Any], grid: LocalGrid, ground_z: float, top: float, views: list[dict]
) -> dict[str, Any]:
    lon, lat = grid.to_lonlat(obj["x"], obj["y"])
    params = dict(obj["params"])
    if "orientation_deg" in params:
        # scene bearings are grid bearings; truth gives true bearings of the axis
        north = float(grid.grid_north_bearing(obj["x"], obj["y"])[0])
        params["orientation_deg"] = float(np.mod(params["orientation_deg"] + north, 180.0))
        params["orientation_grid_deg"] = float(obj["params"]["orientation_deg"])
    burial, burial_fraction = _burial(obj)
    return {
        "id": obj["id"],
        "class": obj["class"],
        "subtype": obj["subtype"],
        "material": params.get("material", "metal"),
        "burial_m": burial,
        "burial_fraction": burial_fraction,
        "lat": float(lat),
        "lon": float(lon),
        "easting": float(obj["x"] + grid.e0),
        "northing": float(obj["y"] + grid.n0),
        "x_m": float(obj["x"]),
        "y_m": float(obj["y"]),
        "seabed_z_m": ground_z,
        "top_height_m": top,
        "params": params,
        "views": views,
    }

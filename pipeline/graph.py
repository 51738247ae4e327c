"""One dask graph per survey: every leg's stages, then association, fusion and the report.

Per leg (one chain of :func:`dask.delayed` tasks each)::

    open (mlo.io.open_leg, the reader of the file's format; lazy)
      ─► preprocess (mlo.preprocess.preprocess, lazy)
      ─► find contacts (the ground-range leg is computed: read and preprocessed, once;
         then mlo.extract.find_contacts: detection + extraction)
      ─► classify, in ``classify.batches_per_leg`` parallel batches (mlo.classify.classify_contacts)
      ─► merge ─► georeference (mlo.geo.Georeferencer)

then one survey task gathers the legs, projects every contact into the survey's
CRS (:func:`mlo.geo.survey_crs`, one reused pyproj Transformer), associates
(:func:`pipeline.associate.associate`) and fuses (:func:`pipeline.fuse.fuse_targets`).
The whole graph is built lazily and computed once; :func:`run_survey` then writes
the outputs (:func:`pipeline.report.write_outputs`) where it runs.

Failures: every per-leg task returns a :class:`LegState`, never raises. A stage
that fails (any :class:`~mlo.errors.MLOError`, or an unexpected exception) records
its error in the state, the later stages of that leg pass it through, and the
other legs complete; the run summary lists each failure with its message.

Cache: while building the graph, each leg's cached results (:mod:`pipeline.cache`)
are looked up; a leg whose classified contacts are cached is loaded instead of
being read and processed again, a leg whose detections are cached is only
re-classified, and so on. Which stages were reused is reported per leg.

Schedulers: the graph runs unchanged on dask's local threaded, process or
synchronous scheduler, on a :class:`distributed.LocalCluster` (``workers=N``) or
on an existing scheduler (``scheduler="tcp://host:port"``). Inside a task, a
stage's own dask arrays (the lazily read leg, detection tiles) are computed by
the worker's default scheduler: the LocalCluster made here sets it to
``"synchronous"`` (parallelism comes from running legs and classification
batches side by side; shipping one leg's blocks round the cluster costs more
than it gains). Its worker processes also run without the malloc setting that
``distributed``'s nanny gives every worker (:func:`local_cluster`,
:data:`UNSET_WORKER_ENVIRON`) and without its statistical profiler: both make the
per-leg stages markedly slower (``python -m benchmarks cluster`` measures it).
Workers of an existing cluster should be started with ``DASK_SCHEDULER=synchronous``
for the same behaviour (without it they hand those computations back to the
cluster, which works but is slower) and with a dask configuration file that sets
``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_`` to ``null`` (the
README shows one).

Stage table: :data:`STAGES` maps every stage to the function that does it
(:func:`stage_functions` builds a table with some entries replaced, e.g. by tests);
the defaults import their ``mlo`` / ``pipeline`` module on first use.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import os
import platform
import time
import traceback
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from types import MappingProxyType
from typing import Any

import dask
import numpy as np

from mlo import __version__
from mlo.contact import SKIP_REASONS, Contact
from mlo.errors import MLOError
from pipeline.cache import StageCache, file_key
from pipeline.config import PipelineConfig
from pipeline.outdir import RunLock, check_out_dir
from pipeline.report import RunSummary, Track, check_output_backends, write_outputs

__all__ = [
    "LOCAL_SCHEDULERS",
    "STAGES",
    "TASK_STAGES",
    "LegState",
    "SurveyGraph",
    "SurveyOutcome",
    "build_graph",
    "build_survey_graph",
    "check_scheduler",
    "expand_inputs",
    "leg_ids",
    "local_cluster",
    "run_survey",
    "stage_functions",
    "task_stages",
]

#: dask's local schedulers accepted by ``run_survey(scheduler=...)``.
LOCAL_SCHEDULERS: tuple[str, ...] = ("threads", "processes", "synchronous")


# ----------------------------------------------------------------------------- default stages


def _open(path: Path, *, leg_id: str, **kw: Any) -> Any:
    from mlo.io import open_leg

    return open_leg(path, leg_id=leg_id, **kw)


def _preprocess(leg: Any, **kw: Any) -> Any:
    from mlo.preprocess import preprocess

    return preprocess(leg, **kw)


def _find_contacts(
    gr_leg: Any, *, detect: Mapping[str, Any], extract: Mapping[str, Any]
) -> tuple[list[Contact], dict[str, int]]:
    from mlo.extract import find_contacts

    contacts, detections = find_contacts(
        gr_leg, detect_params=detect, return_detections=True, **extract
    )
    stats = detections.stats
    skipped = {"empty tiles (prescreen)": int(stats.get("tiles_skipped", 0))}
    skipped.update({k: int(v) for k, v in stats.get("skipped", {}).items()})
    for name, n in stats.get("cfar", {}).get("flagged", {}).items():
        where = f"{name} seabed" if name else "the leg's seabed"
        skipped[f"contacts under the false-alarm threshold of {where}"] = int(n)
    record = detection_record(stats)
    record["contacts_by_seabed"] = dict(Counter(c.seabed or "unknown" for c in contacts))
    return contacts, skipped, record


def detection_record(stats: Mapping[str, Any]) -> dict[str, Any]:
    """What a leg's detection decided about its seabed, for the run summary.

    ``coverage`` (area of data and area excluded per reason, km2: see
    :func:`mlo.detect.coverage.coverage_mask`), ``seabed_km2`` (usable area of each
    seabed class, :mod:`mlo.seabed`) and ``false_alarm_thresholds`` (per
    seabed class: candidates, area, allowed rate, the log-LR threshold and whether
    the leg's own candidates set it: :func:`mlo.extract.cfar.apply_cfar`).
    """
    record: dict[str, Any] = {}
    if "coverage" in stats:
        record["coverage"] = stats["coverage"]
    if "seabed_km2" in stats:
        record["seabed_km2"] = stats["seabed_km2"]
    if "cfar" in stats:
        keys = ("n", "n_texture", "area_km2", "rate_per_km2", "threshold", "adaptive")
        record["false_alarm_thresholds"] = {
            name or "all": {k: th.get(k) for k in keys}
            for name, th in stats["cfar"]["thresholds"].items()
        }
    return record


def _classify(contacts: list[Contact], **kw: Any) -> list[Contact]:
    from mlo.classify import classify_contacts

    return classify_contacts(contacts, **kw)


def _georeference(
    leg: Any, contacts: Sequence[Contact], **kw: Any
) -> tuple[np.ndarray, np.ndarray]:
    from mlo.geo import Georeferencer

    geo = Georeferencer(leg, **kw)
    sides = np.array([c.side for c in contacts], dtype=object)
    pings = np.array([c.ping for c in contacts], dtype=np.float64)
    ranges = np.array([c.position_ground_range_m for c in contacts], dtype=np.float64)
    lon, lat = geo.pixel_to_lonlat(sides, pings, ranges)
    return np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)


def _ping_times(leg: Any, pings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """UTC time and the file's own ping index of a leg at fractional ping indices.

    Both are interpolated linearly between the leg's pings (its ``time`` and
    ``file_ping`` coordinates, the latter the index among the file's sonar pings that
    :func:`mlo.io.open_xtf` records). O(n_pings + n).

    Parameters
    ----------
    leg : xarray.Dataset
        The opened Leg.
    pings : ndarray of float, shape (n,)
        Ping indices in the leg (``Contact.ping``).

    Returns
    -------
    time : ndarray of datetime64[ns], shape (n,)
        NaT outside the leg, for a non-finite ping, or when the leg has no ``time``.
    file_ping : ndarray of float, shape (n,)
        NaN likewise, or when the leg has no ``file_ping`` coordinate.
    """
    pings = np.asarray(pings, dtype=np.float64).reshape(-1)
    n = int(leg.sizes["ping"])
    index = np.arange(n, dtype=np.float64)
    inside = np.isfinite(pings) & (pings >= 0) & (pings <= n - 1)
    times = np.full(pings.shape, np.datetime64("NaT", "ns"))
    file_ping = np.full(pings.shape, np.nan)
    if not inside.any():
        return times, file_ping
    if "time" in leg.variables:
        t = np.asarray(leg["time"].values).astype("datetime64[ns]")
        good = ~np.isnat(t)
        if good.any():
            t0 = t[good][0]
            offset_ns = (t[good] - t0).astype(np.int64).astype(np.float64)
            at = np.interp(pings[inside], index[good], offset_ns)
            times[inside] = t0 + np.round(at).astype(np.int64).astype("timedelta64[ns]")
    if "file_ping" in leg.variables:
        numbers = np.asarray(leg["file_ping"].values, dtype=np.float64)
        file_ping[inside] = np.interp(pings[inside], index, numbers)
    return times, file_ping


def _survey_crs(lon: float, lat: float) -> Any:
    from mlo.geo import survey_crs

    return survey_crs(lon, lat)


def _associate(
    x: np.ndarray,
    y: np.ndarray,
    legs: np.ndarray,
    *,
    gate_m: float | None,
    max_range_m: float,
    **gate_kw: Any,
) -> np.ndarray:
    from pipeline.associate import associate, association_gate

    if gate_m is None:
        gate_m = association_gate(max_range_m=max_range_m, **gate_kw)
    return associate(x, y, legs, gate_m=gate_m)


def _fuse(contacts: list[Contact], labels: np.ndarray, x: np.ndarray, y: np.ndarray, **kw: Any):
    from pipeline.fuse import fuse_targets

    return fuse_targets(contacts, labels, x, y, **kw)


#: Stage name -> function. Signatures:
#: ``open(path, *, leg_id, **io) -> Leg``; ``preprocess(leg, **preprocess) -> GR leg``;
#: ``find_contacts(gr_leg, *, detect, extract) -> (contacts, skipped)``;
#: ``classify(contacts, **kw) -> contacts``; ``georeference(leg, contacts, **geo) -> (lon, lat)``;
#: ``survey_crs(lon, lat) -> CRS``;
#: ``associate(x, y, legs, *, max_range_m, **associate) -> labels``;
#: ``fuse(contacts, labels, x, y, **fuse) -> targets``.
STAGES: Mapping[str, Callable[..., Any]] = MappingProxyType(
    {
        "open": _open,
        "preprocess": _preprocess,
        "find_contacts": _find_contacts,
        "classify": _classify,
        "georeference": _georeference,
        "survey_crs": _survey_crs,
        "associate": _associate,
        "fuse": _fuse,
    }
)


def stage_functions(overrides: Mapping[str, Callable[..., Any]] | None = None) -> dict[str, Any]:
    """The stage table with some entries replaced.

    Raises
    ------
    ValueError
        On a name that is not a stage (listing the valid ones).
    """
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(STAGES))
    if unknown:
        msg = f"unknown stage(s) {unknown}; valid stages: {list(STAGES)}"
        raise ValueError(msg)
    return {**STAGES, **overrides}


# ----------------------------------------------------------------------------- per-leg state


@dataclass
class LegState:
    """A leg on its way through the graph (result or error, never an exception).

    Attributes
    ----------
    leg_id, path : str
    leg, gr_leg : xarray.Dataset or None
        The (lazy) leg and ground-range leg while they are needed.
    contacts : list of Contact or None
    track : Track or None
    n_pings : int
    seconds : dict of str to float
        Time spent per stage.
    skipped : dict of str to int
        Work not done, by reason.
    reused : list of str
        Stages whose result came from the cache.
    error : dict or None
        ``stage``, ``type``, ``message`` (and ``traceback`` for unexpected errors).
    warnings : list of str
        Warnings of the leg's stages (navigation repaired, samples masked, ...), kept
        here because a warning issued in a worker never reaches the user.
    file_hash : str or None
        The file's content key when the run was planned (None when not cached): a
        leg whose file no longer has it when it is read gives no result, so that a
        file replaced during the run never has the other file's results cached
        under its key.
    detection : dict
        What detection decided about the leg's seabed (:func:`detection_record`):
        the area excluded and the false-alarm thresholds.
    notes : tuple of str
        What planning found (cache entries there but not readable): reported with
        the warnings, never cached with the leg's results.
    """

    leg_id: str
    path: str
    leg: Any = None
    gr_leg: Any = None
    contacts: list[Contact] | None = None
    track: Track | None = None
    n_pings: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)
    error: dict[str, str] | None = None
    warnings: list[str] = field(default_factory=list)
    file_hash: str | None = None
    detection: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Whether no stage of this leg has failed."""
        return self.error is None

    def evolve(self, **changes: Any) -> LegState:
        """A shallow copy with some fields changed (tasks never mutate their inputs)."""
        new = dataclasses.replace(self, **changes)
        new.seconds = {**self.seconds, **changes.get("seconds", {})}
        new.skipped = {**self.skipped, **changes.get("skipped", {})}
        new.reused = list(changes.get("reused", self.reused))
        new.warnings = [*self.warnings, *changes.get("warnings", [])]
        return new


def _error_record(stage: str, exc: BaseException) -> dict[str, str]:
    record = {"stage": stage, "type": type(exc).__name__, "message": str(exc)}
    if not isinstance(exc, MLOError):
        record["traceback"] = "".join(traceback.format_exception(exc)[-6:])
    return record


def _add(counts: Mapping[str, int], more: Mapping[str, int]) -> dict[str, int]:
    out = dict(counts)
    for key, value in more.items():
        if value:
            out[key] = out.get(key, 0) + int(value)
    return out


def _timed(state: LegState, stage: str, fn: Callable[[], Any]) -> tuple[Any, LegState]:
    """Run ``fn``; on failure return ``(None, state with the error)``."""
    start = time.perf_counter()
    try:
        value = fn()
    except Exception as exc:  # any failure of one leg is reported, never raised through
        return None, state.evolve(
            error=_error_record(stage, exc),
            seconds={stage: time.perf_counter() - start},
            leg=None,
            gr_leg=None,
        )
    seconds = {stage: state.seconds.get(stage, 0.0) + time.perf_counter() - start}
    return value, state.evolve(seconds=seconds)


def _file_changed(state: LegState, config: PipelineConfig) -> LegState | None:
    """The state failed with a clear error when the file is not the one planned, else None."""
    if state.file_hash is None:
        return None
    try:
        now = file_key(state.path, mode=config.cache.file_hash)
    except OSError as exc:
        now = f"unreadable ({exc})"
    if now == state.file_hash:
        return None
    msg = (
        "the file changed (or was replaced) during the run, after it was planned; "
        "its results are not kept: run again"
    )
    return state.evolve(error=_error_record("verify file", MLOError(msg, path=state.path)))


# ----------------------------------------------------------------------------- per-leg tasks


def _task_open(state: LegState, config: PipelineConfig, stages: Mapping[str, Any]) -> LegState:
    leg, state = _timed(
        state,
        "open",
        lambda: stages["open"](Path(state.path), leg_id=state.leg_id, **config.io.kwargs()),
    )
    if not state.ok:
        return state
    # a custom "open" stage need not record its warnings
    notes = [w for w in str(leg.attrs.get("open_warnings", "")).split("\n") if w]
    return state.evolve(leg=leg, n_pings=int(leg.sizes["ping"]), warnings=notes)


def _task_preprocess(
    state: LegState, config: PipelineConfig, stages: Mapping[str, Any]
) -> LegState:
    if not state.ok:
        return state
    gr, state = _timed(
        state, "preprocess", lambda: stages["preprocess"](state.leg, **config.preprocess.kwargs())
    )
    if not state.ok:
        return state
    return state.evolve(gr_leg=gr)


def _track(gr_leg: Any) -> Track:
    swath = float(np.nanmax(np.asarray(gr_leg["ground_range"].values))) if gr_leg.sizes else 0.0
    return Track.from_leg(gr_leg, swath_m=swath)


def _task_find_contacts(
    state: LegState,
    config: PipelineConfig,
    stages: Mapping[str, Any],
    cache: StageCache,
    key: str,
) -> LegState:
    if not state.ok:
        return state

    # The leg is read and preprocessed here, once: detection and extraction both
    # use the image, and a lazy one would be recomputed by each.
    gr_leg, state = _timed(state, "read and preprocess", state.gr_leg.compute)
    if not state.ok:
        return state
    changed = _file_changed(state, config)  # the samples just read are the planned file's
    if changed is not None:
        return changed.evolve(gr_leg=None)

    def work() -> tuple[list[Contact], dict[str, int], Track, dict[str, Any]]:
        # A stage gives (contacts, skipped) or (contacts, skipped, detection record).
        found = stages["find_contacts"](
            gr_leg, detect=config.detect.kwargs(), extract=config.extract.kwargs()
        )
        contacts, skipped, *rest = found
        return list(contacts), dict(skipped), _track(gr_leg), dict(rest[0] if rest else {})

    value, state = _timed(state, "find_contacts", work)
    if not state.ok:
        return state
    contacts, skipped, track, detection = value
    ids = [c.contact_id for c in contacts]
    if len(set(ids)) != len(ids):
        msg = f"leg {state.leg_id}: contact ids are not unique"
        return state.evolve(error=_error_record("find_contacts", MLOError(msg)), gr_leg=None)
    state = state.evolve(
        contacts=contacts,
        skipped=_add(state.skipped, skipped),
        track=track,
        gr_leg=None,
        detection=detection,
    )
    cache.store("contacts", key, _cacheable(state))
    return state


def _cacheable(state: LegState) -> dict[str, Any]:
    return {
        "contacts": state.contacts,
        "track": state.track,
        "n_pings": state.n_pings,
        "skipped": state.skipped,
        "seconds": state.seconds,
        "warnings": state.warnings,
        "detection": state.detection,
    }


def _task_load(
    state: LegState,
    config: PipelineConfig,
    stages: Mapping[str, Any],
    cache: StageCache,
    stage: str,
    keys: Mapping[str, str],
) -> LegState:
    """Load a cached stage result into the state; recompute it if the entry cannot be read.

    The graph holds this task only where the entry was readable when the run was
    planned. It may still vanish or be spoiled before it is read (``--clear-cache``
    of another run, a disk error, a planted file): the leg is then computed from
    its file as if the entry had never existed, and a warning names the entry and
    the problem.
    """
    start = time.perf_counter()
    changed = _file_changed(state, config)  # the entry is the planned file's: is the file?
    if changed is not None:
        return changed
    value, why = cache.read(stage, keys[stage])
    if value is not None:
        return _loaded(state, stage, value, start)
    # the note is added after the result is stored again: the new entry must not carry it
    note = f"cache entry {cache.path(stage, keys[stage])} could not be loaded ({why}); recomputed"
    found = None
    if stage == "classify":
        contacts, _ = cache.read("contacts", keys["contacts"])
        found = None if contacts is None else _loaded(state, "contacts", contacts, start)
    if found is None:
        opened = _task_preprocess(_task_open(state, config, stages), config, stages)
        found = _task_find_contacts(opened, config, stages, cache, keys["contacts"])
    if stage == "classify":
        batch = _task_classify_batch(found, 0, 1, config, stages)
        found = _task_merge_classified(found, [batch], config, cache, keys["classify"])
    return found.evolve(warnings=[note])


def _loaded(state: LegState, stage: str, value: Mapping[str, Any], start: float) -> LegState:
    return state.evolve(
        contacts=value["contacts"],
        track=value["track"],
        n_pings=value["n_pings"],
        skipped=value["skipped"],
        warnings=[w for w in value["warnings"] if w not in state.warnings],
        detection=value.get("detection", {}),
        reused=[*state.reused, stage],
        seconds={f"load {stage}": time.perf_counter() - start},
    )


def _task_classify_batch(
    state: LegState, index: int, n_batches: int, config: PipelineConfig, stages: Mapping[str, Any]
) -> tuple[list[Contact], dict[str, int], float, dict[str, str] | None]:
    """Classify contacts ``index::n_batches`` of the leg: (contacts, skipped, seconds, error).

    Contacts are classified one at a time so that one contact the classifier
    refuses (e.g. bad geometry) costs only that contact: it keeps no mass, its
    error goes into ``contact.info["classify_error"]`` and it is not fused. A
    :class:`~mlo.errors.ConfigError` (bad parameters: every contact would fail)
    fails the leg instead.
    """
    from mlo.errors import ConfigError

    if not state.ok:
        return [], {}, 0.0, None
    chosen = [
        copy.copy(c)
        for c in state.contacts[index::n_batches]
        if config.classify.classify_false_alarms or c.false_alarm is None
    ]
    kw = {**config.classify.kwargs(), **config.evidence.kwargs()}
    start = time.perf_counter()
    done: list[Contact] = []
    skipped: dict[str, int] = {}
    for contact in chosen:
        try:
            (result,) = stages["classify"]([contact], **kw)
        except ConfigError as exc:
            return [], {}, time.perf_counter() - start, _error_record("classify", exc)
        except Exception as exc:  # one contact's failure is recorded on it; the leg goes on
            contact.info = {**contact.info, "classify_error": _error_record("classify", exc)}
            contact.mass = None
            done.append(contact)
            skipped = _add(skipped, {"contacts not classified (classifier error)": 1})
            continue
        for fit in result.fits.values():
            if fit.skipped:
                # by the fit's code; a stand-in stage that records none, by its message's head
                label = SKIP_REASONS[fit.skip_code] if fit.skip_code else fit.skipped.split(" (")[0]
                skipped = _add(skipped, {f"class searches skipped ({label})": 1})
        # A classifier that records no abandonment counts (a stand-in stage) abandons nothing.
        n_abandoned = sum(result.info.get("classify", {}).get("n_abandoned", {}).values())
        if n_abandoned:
            skipped = _add(skipped, {"candidate shadows abandoned early": int(n_abandoned)})
        done.append(result)
    return done, skipped, time.perf_counter() - start, None


def _task_merge_classified(
    state: LegState,
    batches: list[tuple[list[Contact], dict[str, int], float, dict[str, str] | None]],
    config: PipelineConfig,
    cache: StageCache,
    key: str,
) -> LegState:
    if not state.ok:
        return state
    errors = [b[3] for b in batches if b[3] is not None]
    seconds = {"classify": state.seconds.get("classify", 0.0) + sum(b[2] for b in batches)}
    if errors:
        return state.evolve(error=errors[0], seconds=seconds)
    classified = {c.contact_id: c for b in batches for c in b[0]}
    contacts = [classified.get(c.contact_id, c) for c in state.contacts]
    skipped = state.skipped
    for b in batches:
        skipped = _add(skipped, b[1])
    n_flagged = sum(c.false_alarm is not None for c in state.contacts)
    if n_flagged and not config.classify.classify_false_alarms:
        skipped = _add(skipped, {"false alarms not classified": n_flagged})
    if not state.contacts:
        skipped = _add(skipped, {"legs with no contacts": 1})
    state = state.evolve(contacts=contacts, skipped=skipped, seconds=seconds)
    cache.store("classify", key, _cacheable(state))
    return state


def _task_georeference(
    state: LegState,
    opened: LegState | None,
    config: PipelineConfig,
    stages: Mapping[str, Any],
    cache: StageCache,
    key: str,
) -> LegState:
    if not state.ok:
        return state
    if not state.contacts:
        return state.evolve(leg=None)
    cached = cache.load("georef", key)
    ids = [c.contact_id for c in state.contacts]
    if cached is not None and list(cached["contact_ids"]) == ids:
        lon, lat = cached["lon"], cached["lat"]
        nat = np.full(len(ids), np.datetime64("NaT", "ns"))
        times = np.asarray(cached.get("time", nat)).astype("datetime64[ns]")
        file_ping = np.asarray(cached.get("file_ping", np.full(len(ids), np.nan)))
        state = state.evolve(reused=[*state.reused, "georef"])
    else:
        if opened is None:  # the entry was there at planning: the leg was not opened
            opened = state if state.leg is not None else _task_open(state, config, stages)
        if not opened.ok:
            return state.evolve(error=opened.error, seconds=opened.seconds)
        value, state = _timed(
            state,
            "georeference",
            lambda: (
                stages["georeference"](opened.leg, state.contacts, **config.geo.kwargs()),
                _ping_times(opened.leg, np.array([c.ping for c in state.contacts], dtype=float)),
            ),
        )
        if not state.ok:
            return state
        (lon, lat), (times, file_ping) = value
        cache.store(
            "georef",
            key,
            {"contact_ids": ids, "lon": lon, "lat": lat, "time": times, "file_ping": file_ping},
        )
    contacts = [
        dataclasses.replace(c, lat=float(la), lon=float(lo), time=t, file_ping=float(fp))
        for c, lo, la, t, fp in zip(state.contacts, lon, lat, times, file_ping, strict=True)
    ]
    n_lost = int(np.count_nonzero(~(np.isfinite(lon) & np.isfinite(lat))))
    if n_lost == len(contacts):
        msg = (
            f"georeferencing gave no finite position for any of the leg's {n_lost} contacts "
            "(navigation or [geo] settings out of range?)"
        )
        return state.evolve(error=_error_record("georeference", MLOError(msg, path=state.path)))
    if n_lost:
        note = (
            f"{n_lost} of {len(contacts)} contacts have no finite position after "
            "georeferencing and are not fused"
        )
        return state.evolve(
            contacts=contacts,
            leg=None,
            warnings=[note],
            skipped=_add(state.skipped, {"contacts without a finite position (not fused)": n_lost}),
        )
    return state.evolve(contacts=contacts, leg=None)


# ----------------------------------------------------------------------------- survey task


@dataclass
class SurveyOutcome:
    """What the survey graph computes: per-leg states, contacts, targets, CRS, timings."""

    legs: list[LegState]
    contacts: list[Contact]
    targets: list[Any]
    crs: str | None
    seconds: dict[str, float]


def _coverage(states: list[LegState], transformer: Any, config: PipelineConfig) -> Any:
    """``covering_legs(x, y)`` from the legs' tracks (:func:`pipeline.fuse.swath_coverage`)."""
    from pipeline.fuse import swath_coverage

    tracks = {}
    swaths = []
    for s in states:
        if s.ok and s.track is not None and s.track.lon.size:
            tracks[s.leg_id] = transformer.transform(s.track.lon, s.track.lat)
            swaths.append(s.track.swath_m)
    max_range = config.fuse.coverage_max_range_m
    if max_range is None:
        max_range = min(swaths) if swaths else 0.0
    return swath_coverage(
        tracks, min_range_m=config.fuse.coverage_min_range_m, max_range_m=max_range
    )


def _cluster_map(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
    """``[fn(x) for x in items]``, as tasks of the distributed cluster running this task.

    The survey task's joint fits (:func:`pipeline.fuse.fuse_targets`) are the one
    costly step after the legs are done; on a cluster they are spread over its
    workers (the calling task leaves its worker's thread pool while it waits).
    Elsewhere (threads, processes, synchronous) they run here, one after the other.
    """
    if len(items) < 2:
        return [fn(x) for x in items]
    try:
        from distributed import get_worker, worker_client

        get_worker()
    except (ImportError, ValueError):
        return [fn(x) for x in items]
    with worker_client() as client:
        return _client_map(client, fn, items)


def _client_map(client: Any, fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
    """``[fn(x) for x in items]`` as tasks of ``client``'s cluster, in order.

    An item whose task is lost with its worker (``KilledWorker``) is computed
    here instead: the result is the same, only slower.
    """
    from distributed import wait

    if len(items) < 2:
        return [fn(x) for x in items]
    futures = client.map(fn, items, pure=False)
    wait(futures)
    return [
        f.result() if f.status == "finished" else fn(x) for f, x in zip(futures, items, strict=True)
    ]


def _distinct_contacts(states: list[LegState]) -> list[LegState]:
    """The states, with a leg failed whose contact ids an earlier leg already holds.

    Leg ids are unique (:func:`leg_ids`) and the stages name contacts after their
    leg, so this holds unless a stage names them otherwise; a leg's results are
    then reported lost rather than silently mixed with another's.
    """
    owner: dict[str, str] = {}
    out = []
    for s in states:
        ids = [c.contact_id for c in (s.contacts or [])] if s.ok else []
        clash = sorted({owner[i] for i in ids if i in owner})
        if clash:
            msg = f"contact ids of leg {s.leg_id} are those of leg(s) {clash}: results not used"
            s = s.evolve(error=_error_record("survey", MLOError(msg, path=s.path)))
        else:
            owner.update(dict.fromkeys(ids, s.leg_id))
        out.append(s)
    return out


def _task_survey(
    states: list[LegState],
    config: PipelineConfig,
    stages: Mapping[str, Any],
    joint_map: Callable[[Callable[[Any], Any], list[Any]], list[Any]] = _cluster_map,
) -> SurveyOutcome:
    states = _distinct_contacts(states)
    contacts = [c for s in states if s.ok for c in (s.contacts or [])]
    # Classified views, and (with false_alarms="evidence") unclassified flagged
    # ones, which fuse_targets counts as clutter evidence; a contact the
    # classifier refused is in neither.
    keep_flagged = config.fuse.false_alarms == "evidence"
    fusable = [
        c
        for c in contacts
        if (c.false_alarm is None and c.mass is not None)
        or (c.false_alarm is not None and keep_flagged)
    ]
    seconds: dict[str, float] = {}
    lon = np.array([c.lon for c in fusable], dtype=np.float64)
    lat = np.array([c.lat for c in fusable], dtype=np.float64)
    good = np.isfinite(lon) & np.isfinite(lat)
    fusable = [c for c, g in zip(fusable, good, strict=True) if g]
    lon, lat = lon[good], lat[good]
    if not fusable:
        return SurveyOutcome(states, contacts, [], None, seconds)
    import pyproj

    start = time.perf_counter()
    crs = stages["survey_crs"](lon, lat)  # all positions: a mean longitude is wrong across 180
    transformer = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = transformer.transform(lon, lat)
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    legs = np.array([c.leg_id for c in fusable], dtype=object)
    swaths = [s.track.swath_m for s in states if s.ok and s.track is not None]
    max_range = max(swaths) if swaths else float(np.max([c.ground_range_m for c in fusable]))
    labels = np.asarray(
        stages["associate"](x, y, legs, max_range_m=max_range, **config.associate.kwargs())
    )
    seconds["associate"] = time.perf_counter() - start
    start = time.perf_counter()
    fuse_kw = config.fuse.kwargs()
    if config.fuse.joint_weight is not None:
        fuse_kw["joint_map"] = joint_map
    if config.fuse.missed_views:
        fuse_kw["covering_legs"] = _coverage(states, transformer, config)
    targets = list(stages["fuse"](fusable, labels, x, y, **fuse_kw))
    seconds["fuse"] = time.perf_counter() - start
    crs_name = pyproj.CRS(crs).to_string()
    return SurveyOutcome(states, contacts, targets, crs_name, seconds)


# ----------------------------------------------------------------------------- graph


def expand_inputs(inputs: Iterable[str | os.PathLike]) -> list[Path]:
    """Sonar files from files and folders (a folder gives its legs, recursively, sorted).

    A folder's legs are its files with a suffix of :data:`mlo.io.READERS` (``*.xtf``,
    any case); a file given by name is taken whatever its suffix (reading refuses
    one of no known format, naming it).

    Raises
    ------
    MLOError
        When an input does not exist, or a folder holds no leg, or nothing is given.
    """
    from mlo.io import suffixes

    known = suffixes()
    paths: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in known)
            if not found:
                msg = f"folder holds no {' or '.join(known)} file"
                raise MLOError(msg, path=p)
            paths.extend(found)
        elif p.exists():
            paths.append(p)
        else:
            msg = "no such file or folder"
            raise MLOError(msg, path=p)
    if not paths:
        msg = "no input legs given"
        raise MLOError(msg)
    unique: dict[Path, None] = {}
    for p in paths:
        unique.setdefault(p.resolve(), None)
    return list(unique)


def leg_ids(paths: Sequence[str | os.PathLike]) -> list[str]:
    """The legs' ids: unique by construction, from the paths alone.

    A file whose stem no other input shares is its stem (``leg_00``). Files that
    share a stem are told apart by their paths below the deepest folder they
    share, without the suffix (``x/leg_00`` and ``y/leg_00``; with it where only
    the suffix differs). Should two ids still be equal (names contrived to clash),
    those legs take their absolute paths, which no other id can equal: a stem
    holds no ``/`` and a relative path does not start with one. The ids do not
    depend on the order of the inputs.

    Parameters
    ----------
    paths : sequence of path-like
        Distinct files (as :func:`expand_inputs` gives them).

    Raises
    ------
    ValueError
        When a path is given twice.
    """
    resolved = [Path(p).resolve() for p in paths]
    if len(set(resolved)) != len(resolved):
        msg = "a leg file is given twice"
        raise ValueError(msg)
    by_stem: dict[str, list[int]] = {}
    for i, p in enumerate(resolved):
        by_stem.setdefault(p.stem, []).append(i)
    ids = [p.stem for p in resolved]
    for members in by_stem.values():
        if len(members) == 1:
            continue
        base = Path(os.path.commonpath([resolved[i].parent for i in members]))
        relative = [resolved[i].relative_to(base) for i in members]
        names = [r.with_suffix("").as_posix() for r in relative]
        if len(set(names)) < len(names):  # leg.xtf and leg.XTF in one folder
            names = [r.as_posix() for r in relative]
        for i, name in zip(members, names, strict=True):
            ids[i] = name
    counts = Counter(ids)
    return [p.as_posix() if counts[i] > 1 else i for i, p in zip(ids, resolved, strict=True)]


@dataclass
class _Plan:
    """What the graph will do for one leg, decided from the cache while building it."""

    leg_id: str
    path: Path
    file_hash: str | None
    reuse: str | None  # "classify", "contacts" or None
    notes: tuple[str, ...] = ()  # cache entries found but not readable


@dataclass
class SurveyGraph:
    """The survey's lazy tasks: one final task per leg, and the survey task over them.

    Attributes
    ----------
    legs : list of dask.delayed.Delayed
        Per leg, the task that computes its final :class:`LegState`.
    states : list of LegState
        Per leg, its state before any task ran (id, path): what the leg is
        reported as when its tasks are lost (:func:`run_survey`).
    survey : dask.delayed.Delayed
        Computes to a :class:`SurveyOutcome` from ``legs``.
    config : PipelineConfig
    stages : dict
        The stage table the tasks use.
    token : str
        Makes the task keys of this build unique.
    again : list of callables
        Per leg, builds its tasks afresh under other keys (for a retry):
        ``(final task, first state)``.
    """

    legs: list[Any]
    states: list[LegState]
    survey: Any
    config: PipelineConfig
    stages: dict[str, Any]
    token: str
    again: list[Callable[[], tuple[Any, LegState]]] = field(default_factory=list)


def build_graph(
    paths: Sequence[str | os.PathLike],
    config: PipelineConfig | None = None,
    *,
    cache: StageCache | None = None,
    stages: Mapping[str, Callable[..., Any]] | None = None,
) -> Any:
    """The survey's lazy task graph.

    Parameters
    ----------
    paths : sequence of path-like
        XTF legs (see :func:`expand_inputs` for folders).
    config : PipelineConfig, optional
        Default ``PipelineConfig()``.
    cache : StageCache, optional
        Where cached stage results are looked up and stored; None: no cache.
    stages : mapping, optional
        Replacements for entries of :data:`STAGES`.

    Returns
    -------
    dask.delayed.Delayed
        Computes to a :class:`SurveyOutcome`. Nothing runs until it is computed.
    """
    return build_survey_graph(paths, config, cache=cache, stages=stages).survey


def build_survey_graph(
    paths: Sequence[str | os.PathLike],
    config: PipelineConfig | None = None,
    *,
    cache: StageCache | None = None,
    stages: Mapping[str, Callable[..., Any]] | None = None,
) -> SurveyGraph:
    """The survey's lazy tasks, per leg and for the survey (see :func:`build_graph`)."""
    from dask import delayed

    config = PipelineConfig() if config is None else config
    table = stage_functions(stages)
    cache = StageCache(os.devnull, enabled=False) if cache is None else cache
    paths = [Path(p) for p in paths]
    token = uuid.uuid4().hex[:8]  # task keys unique per build, so a shared cluster never mixes runs
    plans = _plans(paths, config, cache)
    # the position makes the task keys unique whatever the leg ids are
    legs = [
        _leg_graph(plan, f"{plan.leg_id}-{i}-{token}", config, table, cache)
        for i, plan in enumerate(plans)
    ]
    finals = [final for final, _ in legs]
    initial = [state for _, state in legs]
    again = [
        functools.partial(
            _leg_graph, plan, f"{plan.leg_id}-{i}-{token}-again", config, table, cache
        )
        for i, plan in enumerate(plans)
    ]
    survey = delayed(_task_survey, pure=False)(
        finals, config, table, dask_key_name=f"survey-{token}"
    )
    return SurveyGraph(finals, initial, survey, config, table, token, again)


def _leg_graph(
    plan: _Plan,
    name: str,
    config: PipelineConfig,
    table: Mapping[str, Any],
    cache: StageCache,
) -> tuple[Any, LegState]:
    """One leg's chain of tasks, keys ending in ``name``: (its final task, its first state)."""
    from dask import delayed

    state = LegState(plan.leg_id, str(plan.path), file_hash=plan.file_hash, notes=plan.notes)
    # a leg whose file could not be hashed (cache off, unreadable) is not cached
    leg_cache = cache if plan.file_hash is not None else StageCache(os.devnull, enabled=False)
    keys = {
        stage: (
            cache.key(plan.leg_id, plan.file_hash, config.stage_hash(stage))
            if plan.file_hash is not None
            else ""
        )
        for stage in ("contacts", "classify", "georef")
    }
    opened = None
    if plan.reuse == "classify":
        classified = delayed(_task_load, pure=False)(
            state, config, table, leg_cache, "classify", keys, dask_key_name=f"load-{name}"
        )
    else:
        if plan.reuse == "contacts":
            found = delayed(_task_load, pure=False)(
                state, config, table, leg_cache, "contacts", keys, dask_key_name=f"load-{name}"
            )
        else:
            opened = delayed(_task_open, pure=False)(
                state, config, table, dask_key_name=f"open-{name}"
            )
            gr = delayed(_task_preprocess, pure=False)(
                opened, config, table, dask_key_name=f"preprocess-{name}"
            )
            found = delayed(_task_find_contacts, pure=False)(
                gr, config, table, leg_cache, keys["contacts"], dask_key_name=f"contacts-{name}"
            )
        n = config.classify.batches_per_leg
        batches = [
            delayed(_task_classify_batch, pure=False)(
                found, b, n, config, table, dask_key_name=f"classify-{name}-{b}"
            )
            for b in range(n)
        ]
        classified = delayed(_task_merge_classified, pure=False)(
            found, batches, config, leg_cache, keys["classify"], dask_key_name=f"merge-{name}"
        )
    if opened is None and not leg_cache.has("georef", keys["georef"]):
        opened = delayed(_task_open, pure=False)(state, config, table, dask_key_name=f"open-{name}")
    final = delayed(_task_georeference, pure=False)(
        classified, opened, config, table, leg_cache, keys["georef"], dask_key_name=f"georef-{name}"
    )
    return final, state


#: The stage of each per-leg task, by the prefix of its key (``PREFIX-LEG-I-TOKEN``,
#: classification batches ``classify-LEG-I-TOKEN-B``: :func:`_leg_graph`).
TASK_STAGES: Mapping[str, str] = MappingProxyType(
    {
        "open": "open",
        "preprocess": "preprocess",
        "contacts": "find_contacts",
        "classify": "classify",
        "merge": "merge",
        "georef": "georeference",
        "load": "load",
    }
)


def task_stages(legs: Sequence[Any], *, index: int | None = None) -> dict[str, tuple[int, str]]:
    """The leg and stage of every task of the legs' graphs (for progress displays).

    Parameters
    ----------
    legs : sequence of dask.delayed.Delayed
        Per leg, its final task (``SurveyGraph.legs``, or one retry's).
    index : int, optional
        The leg's index when ``legs`` holds one leg's task only.

    Returns
    -------
    dict
        Task key -> (index of its leg in ``legs``, or ``index``; stage name, a value
        of :data:`TASK_STAGES`). O(number of tasks).
    """
    out: dict[str, tuple[int, str]] = {}
    for i, final in enumerate(legs):
        for key in final.__dask_graph__():
            stage = TASK_STAGES.get(str(key).split("-", 1)[0])
            if stage is not None:
                out[key] = (i if index is None else index, stage)
    return out


def _plans(paths: Sequence[Path], config: PipelineConfig, cache: StageCache) -> list[_Plan]:
    plans = []
    for leg_id, path in zip(leg_ids(paths), paths, strict=True):
        file_hash = None
        reuse = None
        if cache.enabled and path.is_file():
            try:
                file_hash = file_key(path, mode=config.cache.file_hash)
            except OSError:
                file_hash = None  # unreadable: the open stage will report why
        notes = []
        if file_hash is not None:
            for stage in ("classify", "contacts"):
                key = cache.key(leg_id, file_hash, config.stage_hash(stage))
                found, why = cache.probe(stage, key)
                if found:
                    reuse = stage
                    break
                if why != "no such entry":  # there, but not readable: say so
                    notes.append(f"cache entry {cache.path(stage, key)} {why}; recomputed")
        plans.append(_Plan(leg_id, path, file_hash, reuse, tuple(notes)))
    return plans


# ----------------------------------------------------------------------------- running


def check_scheduler(workers: int | None, scheduler: Any) -> None:
    """Refuse bad ``workers`` / ``scheduler`` values before any work (ValueError)."""
    if workers is not None and scheduler is not None:
        msg = "give workers (a new LocalCluster) or scheduler (an existing one), not both"
        raise ValueError(msg)
    if workers is not None and workers < 1:
        msg = f"workers must be >= 1, got {workers}"
        raise ValueError(msg)
    if scheduler is None or (isinstance(scheduler, str) and "://" in scheduler):
        return
    if isinstance(scheduler, str):
        if scheduler not in LOCAL_SCHEDULERS:
            msg = (
                f"scheduler must be one of {list(LOCAL_SCHEDULERS)}, a scheduler address "
                f"'tcp://HOST:PORT' or a distributed.Client, got {scheduler!r}"
            )
            raise ValueError(msg)
        return
    from distributed import Client

    if not isinstance(scheduler, Client):
        msg = f"scheduler must be a name, an address or a distributed.Client, got {scheduler!r}"
        raise ValueError(msg)


#: Environment variables that ``distributed``'s nanny sets in every worker process it
#: spawns (``distributed.nanny.pre-spawn-environ``) and that :func:`local_cluster` leaves
#: unset. ``MALLOC_TRIM_THRESHOLD_=65536`` asks glibc to hand freed memory back to the
#: system at once; setting any malloc threshold also turns off glibc's adaptive mmap
#: threshold, so every numpy temporary above 128 KiB is a fresh ``mmap``, page-faulted
#: in and unmapped again. The per-leg stages allocate many such temporaries (``python
#: -m benchmarks cluster`` measures the cost side by side).
UNSET_WORKER_ENVIRON: tuple[str, ...] = ("MALLOC_TRIM_THRESHOLD_",)

# Their values when this module was imported: what the user exported, before any nanny
# of this process wrote its own into os.environ (a nanny sets its pre-spawn variables in
# the process that creates it, and later workers inherit them).
_EXPORTED_ENVIRON: dict[str, str | None] = {k: os.environ.get(k) for k in UNSET_WORKER_ENVIRON}


#: Worker deaths a task of :func:`local_cluster` may be part of before it is given up
#: (``distributed.scheduler.allowed-failures``; distributed's default is 3). None: a
#: task running, or waiting, on a worker that dies fails at once, and
#: :func:`run_survey` itself retries each leg so lost, once and alone on the cluster
#: (:func:`_compute_distributed`): a leg that kills its worker, e.g. by exhausting its
#: memory, then dies alone and is reported failed, while a leg that only shared the
#: worker completes. With the scheduler's own retries a leg waiting beside the culprit
#: on both workers it killed was given up too.
ALLOWED_FAILURES = 0


def local_cluster(
    workers: int, *, trim_memory: bool = False, profile: bool = False, **kwargs: Any
) -> Any:
    """The :class:`distributed.LocalCluster` that ``run_survey(workers=N)`` runs on.

    ``workers`` single-threaded worker processes whose own dask computations run
    synchronously (see the module docstring) and a dashboard on any free port.
    Two of ``distributed``'s defaults for its workers are off, each costing the
    per-leg stages time (``python -m benchmarks cluster`` measures both):
    ``MALLOC_TRIM_THRESHOLD_`` (:data:`UNSET_WORKER_ENVIRON`) and the workers'
    statistical profiler (``distributed.worker.profile``: a look at the running
    task's Python stack every 10 ms, for the dashboard's Profile page).
    Keywords are passed on to ``LocalCluster`` and override these. Use it as a
    context manager, or close it.

    Parameters
    ----------
    workers : int
    trim_memory : bool, default False
        Keep the nanny's :data:`UNSET_WORKER_ENVIRON` (``MALLOC_TRIM_THRESHOLD_``):
        freed memory goes back to the system at once, and the stages run slower.
        False (default): the workers get the value the user exported, if any, else
        glibc's default.
    profile : bool, default False
        Keep the workers' statistical profiler.
    **kwargs
        More ``LocalCluster`` options.
    """
    from distributed import LocalCluster

    options: dict[str, Any] = {
        "n_workers": workers,
        "threads_per_worker": 1,
        "processes": True,
        "dashboard_address": ":0",  # any free port: never clashes with another cluster
        "silence_logs": 40,
        # a leg's own dask arrays are computed inside its task, in the worker:
        # shipping its blocks round the cluster costs more than it gains
        "config": {"scheduler": "synchronous", "distributed.worker.profile.enabled": profile},
    }
    options.update(kwargs)
    # The scheduler (in this process) reads this when LocalCluster() creates it.
    no_retry = dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES})
    if trim_memory:
        with no_retry:
            return LocalCluster(**options)
    # The nanny reads its pre-spawn variables when it is created and the workers
    # inherit os.environ when spawned, both inside LocalCluster(): None drops a
    # variable from the nanny's defaults (distributed.nanny._get_env_variables), and
    # os.environ holds the user's value meanwhile, not one an earlier nanny left.
    saved = {k: os.environ.get(k) for k in UNSET_WORKER_ENVIRON}
    unset = {f"distributed.nanny.pre-spawn-environ.{k}": None for k in UNSET_WORKER_ENVIRON}
    try:
        _set_environ(_EXPORTED_ENVIRON)
        with dask.config.set(unset), no_retry:
            return LocalCluster(**options)
    finally:
        _set_environ(saved)


def _set_environ(values: Mapping[str, str | None]) -> None:
    for k, v in values.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


#: How long ``run_survey(scheduler="tcp://...")`` waits to reach a scheduler.
CONNECT_TIMEOUT_S = 10.0


def _connect(address: str) -> Any:
    """A Client of the scheduler at ``address``, or a clear MLOError within seconds."""
    from distributed import Client

    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        msg = f"cannot reach the dask scheduler at {address} ({reason})"
        raise MLOError(msg) from None


def _compute(
    graph: SurveyGraph, *, workers: int | None, scheduler: Any, progress: bool
) -> tuple[SurveyOutcome, str]:
    """Compute the survey on the chosen scheduler; return (outcome, scheduler description)."""
    if scheduler is not None and not isinstance(scheduler, str):
        from distributed import Client

        if isinstance(scheduler, Client):
            address = scheduler.scheduler.address
            return _compute_distributed(scheduler, graph, progress), f"distributed {address}"
    if isinstance(scheduler, str) and "://" in scheduler:
        with _connect(scheduler) as client:
            return _compute_distributed(client, graph, progress), f"distributed {scheduler}"
    check_scheduler(workers, scheduler)
    if scheduler is None and workers is not None:
        from distributed import Client

        with local_cluster(workers) as cluster, Client(cluster) as client:
            return _compute_distributed(client, graph, progress), f"LocalCluster({workers} workers)"
    name = scheduler or "threads"
    with contextlib.ExitStack() as stack:
        if name == "synchronous":
            # dask.compute(scheduler=...) applies to this graph only: the dask arrays a
            # task computes inside (the lazily read leg, detection tiles) would still
            # go to the default, threaded scheduler. "synchronous" is one thread for all.
            stack.enter_context(dask.config.set(scheduler=name))
        if progress:  # legs and stages by name, time left (pipeline.progress)
            from pipeline.progress import local_progress

            stack.enter_context(local_progress(graph))
        (result,) = dask.compute(graph.survey, scheduler=name)
    return result, f"local {name}"


def _lost_leg(state: LegState, exc: BaseException | None) -> LegState:
    """The state of a leg whose tasks the cluster gave up on (their workers died)."""
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        msg = (
            "the worker process running this leg died, and again when the leg was run "
            "once more, alone (killed, or over its memory limit: is the leg too large "
            "for one worker's share of memory?); the other legs are not affected"
        )
    elif exc is None:
        msg = "the cluster cancelled this leg's tasks"
    else:
        msg = f"the cluster lost this leg's tasks ({type(exc).__name__}: {exc})"
    kind = "Cancelled" if exc is None else type(exc).__name__
    return state.evolve(error={"stage": "worker", "type": kind, "message": msg})


def _compute_distributed(client: Any, graph: SurveyGraph, progress: bool) -> SurveyOutcome:
    """The legs' tasks on the cluster, then the survey step here, over those that completed.

    The legs are computed as futures of their own and each leg's result is brought
    here as soon as all are done, so that a leg whose tasks the cluster gives up on
    (``KilledWorker``: its worker died, e.g. over its memory limit) is reported
    failed while the others complete, and so that a later worker death cannot take
    a finished leg's result with it. Each leg lost so is computed once more, alone
    (the others are done by then), under new task keys: only the leg that kills its
    worker fails. The survey step (association, fusion) runs in this process; its
    joint fits go to the cluster (:func:`_client_map`).
    """
    from distributed import wait

    futures = client.compute(graph.legs)
    with contextlib.ExitStack() as stack:
        tracker = None
        if progress:  # legs and stages by name, time left (pipeline.progress)
            from pipeline.progress import cluster_progress

            tracker, poll = stack.enter_context(cluster_progress(graph, client, futures))
        wait(futures)
        if tracker is not None:
            poll.watch_futures = False  # the legs are reported below, retries included
        states: list[LegState] = []
        for i, future in enumerate(futures):
            if future.status != "finished" and graph.again:  # once more, alone, under new keys
                final = graph.again[i]()[0]
                if tracker is not None:
                    tracker.retry(i, task_stages([final], index=i))
                (future,) = client.compute([final])
                wait([future])
            if future.status == "finished":
                states.append(future.result())
            else:
                exc = future.exception() if future.status == "error" else None
                states.append(_lost_leg(graph.states[i], exc))
            future.release()
            if tracker is not None:
                tracker.leg_finished(i, failed=not states[-1].ok)
        joint_map = functools.partial(_client_map, client)
        if tracker is not None:
            tracker.survey_started()
        outcome = _task_survey(states, graph.config, graph.stages, joint_map=joint_map)
        if tracker is not None:
            tracker.survey_finished()
        return outcome


#: Run-summary wording of the codes of ``Target.info["joint_fit"]["why"]``
#: (:func:`pipeline.fuse.fuse_targets`): why a target was not jointly fitted.
_JOINT_NOT_FITTED = {
    "decision": "decided cylinder or clutter",
    "views": "fewer than two views to fit",
    "aspect": "views from one aspect",
    "failed": "fit failed, see the target's info",
}


def _summarise(outcome: SurveyOutcome, config: PipelineConfig) -> RunSummary:
    legs = []
    failures = []
    stage_seconds: dict[str, float] = {}
    skipped: dict[str, int] = {}
    for s in outcome.legs:
        contacts = s.contacts or []
        legs.append(
            {
                "leg_id": s.leg_id,
                "path": s.path,
                "status": "ok" if s.ok else "failed",
                "n_pings": s.n_pings,
                "n_contacts": len(contacts) if s.ok else 0,
                "n_false_alarms": sum(c.false_alarm is not None for c in contacts) if s.ok else 0,
                "reused": list(s.reused),
                "seconds": dict(s.seconds),
                "skipped": dict(s.skipped),
                "detection": dict(s.detection),
                "error": s.error,
                "warnings": [*s.notes, *s.warnings],
            }
        )
        if not s.ok:
            failures.append({"leg_id": s.leg_id, "path": s.path, **(s.error or {})})
        for stage, sec in s.seconds.items():
            stage_seconds[stage] = stage_seconds.get(stage, 0.0) + sec
        skipped = _add(skipped, s.skipped)
        if s.reused:
            skipped = _add(skipped, {f"leg stages reused from cache ({st})": 1 for st in s.reused})
    stage_seconds.update(outcome.seconds)
    for t in outcome.targets:  # joint fits not made, by reason
        why = (getattr(t, "info", None) or {}).get("joint_fit", {}).get("why")
        if why:
            skipped = _add(skipped, {f"targets not jointly fitted ({_JOINT_NOT_FITTED[why]})": 1})
    return RunSummary(
        legs=legs,
        n_contacts=len(outcome.contacts),
        n_targets=len(outcome.targets),
        stage_seconds=stage_seconds,
        skipped=skipped,
        failures=failures,
        crs=outcome.crs,
        tracks=[s.track for s in outcome.legs if s.ok and s.track is not None],
        provenance={
            "software": "mlo",
            "version": __version__,
            "python": platform.python_version(),
            "dask": dask.__version__,
            "config": config.to_dict(),
        },
    )


def run_survey(
    paths: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    config: PipelineConfig | None = None,
    *,
    workers: int | None = None,
    scheduler: Any = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = False,
    stages: Mapping[str, Callable[..., Any]] | None = None,
) -> RunSummary:
    """Run the whole pipeline on a survey and write its outputs.

    Parameters
    ----------
    paths : sequence of path-like
        Sonar files (a format of :data:`mlo.io.READERS`) or folders of them (:func:`expand_inputs`).
    out_dir : path-like
        Outputs (:mod:`pipeline.report`) and, by default, the cache (``out_dir/.cache``).
    config : PipelineConfig, optional
        Default ``PipelineConfig()``.
    workers : int, optional
        Run on a fresh :class:`distributed.LocalCluster` of this many single-threaded
        worker processes.
    scheduler : str or distributed.Client, optional
        ``"threads"``, ``"processes"``, ``"synchronous"`` (dask's local schedulers),
        an address ``"tcp://HOST:PORT"`` of a running scheduler, or a connected
        Client. With neither ``workers`` nor ``scheduler``: local threads.
        ``"synchronous"`` runs everything in the calling thread, the dask arrays
        the stages compute inside their tasks too (for debugging, and as the
        one-core reference of the benchmarks); with the others those arrays go to
        dask's default (threaded) scheduler.
    cache_dir : path-like, optional
        Cache folder (default ``out_dir/.cache``; disabled by ``config.cache.enabled``).
    progress : bool, default False
        Show the legs' progress on standard output: legs done, each running leg's
        stage, time elapsed and left (:mod:`pipeline.progress`; any scheduler).
    stages : mapping, optional
        Replacements for entries of :data:`STAGES`.

    Returns
    -------
    RunSummary
        Also written to ``out_dir/summary.json``.

    Raises
    ------
    MLOError
        On bad inputs (missing files, empty folders), an output folder that cannot
        be written or that another run is writing to (:class:`pipeline.outdir.RunLock`),
        or a scheduler address that cannot be reached. A leg that fails while
        running does not raise: it is in ``summary.failures``.
    ValueError
        On both ``workers`` and ``scheduler`` given, or an unknown scheduler.

    Examples
    --------
    A small simulated survey of two legs, run in this thread:

    >>> import dataclasses, tempfile
    >>> from pathlib import Path
    >>> from mlo.sim.simulate import simulate_survey, survey_spec
    >>> folder = Path(tempfile.mkdtemp())
    >>> spec = dataclasses.replace(
    ...     survey_spec(seed=5, legs=2, objects=3), line_length_m=36.0, line_spacing_m=20.0,
    ...     object_area_m=(12.0, 10.0), min_separation_m=6.0)
    >>> legs = simulate_survey(spec, folder / "legs").paths
    >>> summary = run_survey(legs, folder / "out", scheduler="synchronous")
    >>> summary.n_legs, summary.n_failed
    (2, 0)
    >>> sorted(n for n in summary.outputs if not n.startswith("snippets/"))
    ... # doctest: +NORMALIZE_WHITESPACE
    ['contacts.csv', 'contacts.nc', 'mosaic.tif', 'mosaic/leg_00.tif', 'mosaic/leg_01.tif',
     'review.html', 'survey.png', 'targets.csv', 'targets.geojson', 'targets.gpkg',
     'targets.kml']
    >>> all(n.endswith(".png") for n in summary.outputs if n.startswith("snippets/"))
    True
    """
    check_scheduler(workers, scheduler)
    check_output_backends()
    config = PipelineConfig() if config is None else config
    out_dir = Path(out_dir)
    legs = expand_inputs(paths)
    # One run per output folder (re-entrant: `mlo run` already holds it); checks the
    # folder can be written before any work.
    with RunLock(out_dir):
        return _run_survey(legs, out_dir, config, workers, scheduler, cache_dir, progress, stages)


def _run_survey(
    legs: list[Path],
    out_dir: Path,
    config: PipelineConfig,
    workers: int | None,
    scheduler: Any,
    cache_dir: str | os.PathLike | None,
    progress: bool,
    stages: Mapping[str, Callable[..., Any]] | None,
) -> RunSummary:
    cache = StageCache(
        out_dir / ".cache" if cache_dir is None else cache_dir, enabled=config.cache.enabled
    )
    if cache.enabled:
        check_out_dir(cache.root, what="cache folder")
    started = datetime.now(UTC)
    wall = time.perf_counter()
    start = time.perf_counter()
    graph = build_survey_graph(legs, config, cache=cache, stages=stages)
    build_seconds = time.perf_counter() - start
    outcome, where = _compute(graph, workers=workers, scheduler=scheduler, progress=progress)
    summary = _summarise(outcome, config)
    summary.stage_seconds = {
        "plan (hash legs, look up cache)": build_seconds,
        **summary.stage_seconds,
    }
    summary.provenance.update(
        {
            "scheduler": where,
            "started": started.isoformat(timespec="seconds"),
            "cache": str(cache.root),
        }
    )
    # the imagery mosaics ([report] mosaic) first, so that summary.json has their time
    from pipeline.mosaic import record_mosaics, write_survey_mosaics

    if progress:  # the display ended with the legs; say what the wait is now
        print(f"writing the outputs into {out_dir} (mosaics, tables, GIS layers, review page)")
    mosaics = write_survey_mosaics(out_dir, summary, config, stages=stage_functions(stages))
    # summary.json covers the run up to writing the outputs; the returned summary adds the writing
    summary.wall_seconds = time.perf_counter() - wall
    start = time.perf_counter()
    write_outputs(
        out_dir,
        outcome.targets,
        outcome.contacts,
        summary,
        dpi=config.report.dpi,
        review=config.report.review,
        review_max_targets=config.report.review_max_targets,
    )
    record_mosaics(out_dir, summary, mosaics)
    summary.stage_seconds["report"] = time.perf_counter() - start
    summary.wall_seconds = time.perf_counter() - wall
    return summary

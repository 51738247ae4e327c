"""Pipeline configuration: one dataclass section per stage, read from TOML.

A configuration file has one table per stage, each optional, each key optional
(an absent key keeps its documented default)::

    [preprocess]
    pixel_size_m = 0.1

    [classify]
    batches_per_leg = 2

    [fuse]
    rule = "yager"

TOML has no null: a key whose default is a value but that may be turned off
(documented "None for none", e.g. ``[fuse] nadir_cot``) takes the string
``"none"`` for None, and :meth:`PipelineConfig.to_toml` writes it so.

The whole configuration is validated when it is made, before any work: unknown
sections, unknown keys (also inside the tables ``[detect] limits`` etc.), values
of the wrong type and values out of range are refused with a
:class:`~mlo.errors.ConfigError` that names the file, the section and the key and
lists the valid keys or values. Where a stage function checks a value itself
(e.g. :func:`mlo.evidence.validate_mass_parameters`, :class:`mlo.detect.SizeLimits`,
:func:`mlo.classify.validate_classify_parameters`), the section runs that same
check (:meth:`Section.check_stage`), so the rules live in one place. Every
number that sizes an allocation or a loop (pixel sizes, tile sizes, pads,
counts, distances) has an upper bound as well as a lower one, documented with
the field. Every section has a stable content hash (:meth:`PipelineConfig.section_hash`)
so that the cache (:mod:`pipeline.cache`) can tell which stages a change affects:
a stage's results are reused exactly when the file and every section it depends
on (:data:`STAGE_DEPENDS`) are unchanged.

Fields marked ``pipeline`` in their metadata steer the orchestration (batch
sizes, hashing); all other fields are passed to the stage's function as keyword
arguments (:meth:`Section.kwargs`), so their names and defaults are the stage
function's own.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from mlo import __version__
from mlo.errors import ConfigError, MLOError

__all__ = [
    "SECTIONS",
    "STAGE_DEPENDS",
    "AssociateConfig",
    "CacheConfig",
    "ClassifyConfig",
    "DetectConfig",
    "EvidenceConfig",
    "ExtractConfig",
    "FuseConfig",
    "GeoConfig",
    "IOConfig",
    "PipelineConfig",
    "PreprocessConfig",
    "ReportConfig",
    "Section",
]


def _pipeline(default: Any, *, hashed: bool = True, **bounds: float) -> Any:
    """A field that steers the pipeline itself and is not a stage-function keyword.

    ``hashed=False`` leaves it out of the section's content hash: for fields that
    change how the work is spread, not its results.
    """
    return field(default=default, metadata={"pipeline": True, "hashed": hashed, **bounds})


def _kw(default: Any, **bounds: float) -> Any:
    """A stage-function keyword with optional bounds ``gt`` / ``ge`` / ``le``."""
    return field(default=default, metadata=dict(bounds))


def _override(**bounds: float) -> Any:
    """A stage-function keyword passed only when set: None keeps the function's own default."""
    return field(default=None, metadata={"omit_none": True, **bounds})


def _added_override(**bounds: float) -> Any:
    """:func:`_override` for a keyword added after results were cached (see :func:`_added_kw`)."""
    return field(default=None, metadata={"omit_none": True, "hash_default": False, **bounds})


def _added_kw(default: Any, **bounds: float) -> Any:
    """A stage-function keyword added after results were cached under this section's hash.

    It is left out of the content hash while at its default (which is what the stage
    did before the key existed), so adding it keeps every cached result valid; any
    other value is hashed.
    """
    return field(default=default, metadata={"hash_default": False, **bounds})


class Section:
    """Mixin of every configuration section: validation, kwargs, dict and hash."""

    #: The section's name in TOML and in :class:`PipelineConfig`.
    name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            problem = _type_problem(value, hints[f.name])
            if problem is None:
                problem = _bound_problem(value, f.metadata)
            if problem is not None:
                self._refuse(f.name, problem)
        self.check_stage()

    def check_stage(self) -> None:
        """Run the stage's own checks of the values (none here; sections override it).

        Called by ``__post_init__`` after the types and bounds are checked; raises
        :class:`~mlo.errors.ConfigError` through :meth:`_stage_check`.
        """

    def _refuse(self, key: str, problem: str) -> typing.NoReturn:
        msg = f"[{self.name}] {key} = {getattr(self, key)!r}: {problem}"
        raise ConfigError(msg)

    def _stage_check(self, key: str, check: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        """``check(*args, **kwargs)``, one of the stage's own checks of ``key``.

        Its error (ValueError, TypeError or an :class:`~mlo.errors.MLOError`) becomes
        a ConfigError naming this section and ``key``.
        """
        try:
            check(*args, **kwargs)
        except MLOError as exc:
            self._refuse(key, exc.problem)
        except (ValueError, TypeError) as exc:
            self._refuse(key, str(exc))

    def _table_check(self, key: str, valid: Iterable[str]) -> dict[str, Any]:
        """The table ``key`` (empty when None), its keys checked against ``valid``."""
        table = dict(getattr(self, key) or {})
        valid = list(valid)
        unknown = sorted(set(table) - set(valid))
        if unknown:
            self._refuse(key, f"unknown key(s) {unknown}; valid keys: {valid}")
        return table

    @classmethod
    def nullable(cls, key: str) -> bool:
        """Whether ``key`` may be None (its annotation admits None)."""
        tp = typing.get_type_hints(cls)[key]
        return typing.get_origin(tp) in (typing.Union, types.UnionType) and type(
            None
        ) in typing.get_args(tp)

    @classmethod
    def valid_keys(cls) -> list[str]:
        """The keys this section accepts, in declaration order."""
        return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (JSON/TOML-able values)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments for this stage's function (pipeline-only fields left out)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
            if not f.metadata.get("pipeline", False)
            and not (f.metadata.get("omit_none", False) and getattr(self, f.name) is None)
        }

    def content_hash(self) -> str:
        """A stable hash of the section's name, values and the software version (hex, 16 chars).

        Fields that only spread the work (``hashed=False``) are left out, so changing
        them reuses cached results, and so are keys added later while at their
        default (:func:`_added_kw`).
        """
        values = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
            if f.metadata.get("hashed", True)
            and (f.metadata.get("hash_default", True) or getattr(self, f.name) != f.default)
        }
        payload = json.dumps(
            {"section": self.name, "values": values, "version": __version__},
            sort_keys=True,
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _type_problem(value: Any, tp: Any) -> str | None:
    """Why ``value`` is not of annotated type ``tp`` (None when it is)."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value in choices and type(value) in {type(c) for c in choices}:
            return None
        return f"must be one of {list(choices)}"
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        problems = [_type_problem(value, a) for a in args]
        if any(p is None for p in problems):
            return None
        return " or ".join(p for p in problems if p)
    if tp is type(None):
        return None if value is None else "must be absent (None)"
    if tp is bool:
        return None if isinstance(value, bool) else "must be a boolean (true/false)"
    if tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        return None if ok else "must be an integer"
    if tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            return "must be finite"
        return None if ok else "must be a number"
    if tp is str:
        return None if isinstance(value, str) else "must be a string"
    if origin is list:
        if not isinstance(value, (list, tuple)):
            return "must be a list"
        (item,) = typing.get_args(tp)
        for v in value:
            problem = _type_problem(v, item)
            if problem is not None:
                return f"every item {problem} (got {v!r})"
        return None
    if tp is dict or typing.get_origin(tp) is dict:
        if not isinstance(value, typing.Mapping):
            return "must be a table of keys"
        if not all(isinstance(k, str) for k in value):
            return "must have string keys"
        return None
    msg = f"unsupported annotation {tp!r} in a config section"
    raise TypeError(msg)


def _bound_problem(value: Any, meta: typing.Mapping[str, Any]) -> str | None:
    if value is None or isinstance(value, (str, bool)):
        return None
    if "gt" in meta and not value > meta["gt"]:
        return f"must be > {meta['gt']}"
    if "ge" in meta and not value >= meta["ge"]:
        return f"must be >= {meta['ge']}"
    if "le" in meta and not value <= meta["le"]:
        return f"must be <= {meta['le']}"
    return None


def _toml_value(value: Any) -> str:
    """A TOML literal (inline table for mappings; JSON's strings and numbers are TOML's)."""
    if isinstance(value, typing.Mapping):
        inner = ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + inner + " }" if inner else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def _keywords(fn: Callable[..., Any]) -> list[str]:
    """The keyword-only parameters of ``fn``, in order."""
    import inspect

    return [
        name
        for name, p in inspect.signature(fn).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    ]


@dataclass(frozen=True)
class IOConfig(Section):
    """Reading legs (:func:`mlo.io.open_xtf`).

    Attributes
    ----------
    block_pings : int, default 1000
        Pings per dask block of the lazily read intensity; bounds the memory of one
        read (2 x block_pings x samples x 4 bytes). In [1, 10,000]: a block of 10,000
        pings of 16,384 samples a side is 1.3 GB, already more than a worker should
        hold for one read.
    nonfinite : {"error", "mask"}, default "error"
        Non-finite samples (possible only with floating-point sample formats):
        ``"error"`` fails the leg (:class:`~mlo.errors.SonarDataError`); ``"mask"``
        keeps them as no data (NaN; inf becomes NaN), counts them in the leg's
        ``nonfinite_samples`` attribute and warns
        (:class:`~mlo.errors.SonarDataWarning`).
    max_leg_bytes : int or None, default 4 GiB (:data:`mlo.io.budget.DEFAULT_MAX_LEG_BYTES`)
        A leg whose working set (its ground-range image, one block being read and
        one being resampled: :func:`mlo.io.budget.leg_working_set_bytes`) would be
        larger is refused before anything is allocated, with its size in the
        message; ``"none"`` for no limit. At least 1 MiB. Not part of the cache
        key: it decides whether a leg is read, not what reading it gives.
    """

    name: ClassVar[str] = "io"
    block_pings: int = _kw(1000, ge=1, le=10_000)
    nonfinite: Literal["error", "mask"] = _added_kw("error")
    # mlo.io.budget.DEFAULT_MAX_LEG_BYTES (a test checks they agree): importing it here
    # would import the reader, xarray and dask with the configuration
    max_leg_bytes: int | None = field(default=4 << 30, metadata={"hashed": False, "ge": 1 << 20})


@dataclass(frozen=True)
class PreprocessConfig(Section):
    """Normalisation and slant-to-ground-range conversion (:func:`mlo.preprocess.preprocess`).

    Attributes
    ----------
    pixel_size_m : float or None, default None
        Ground-range pixel size, metres; None uses the leg's own across-track
        resolution. In [0.005, 5]: no sidescan resolves 5 mm, and the ground-range
        image grows as its inverse (1e-6 m would be a 100 GiB image); over 5 m no
        mine is more than a pixel.
    max_ground_range_m : float or None, default None
        Cut the ground-range image at this range, metres; None keeps the whole swath.
        At most 2,000 m (beyond the longest-range towed sidescans' swath).
    altitude : {"recorded", "bottom_track"}, default "recorded"
        The altitude that masks the water column and maps slant to ground range:
        the leg's recorded one, or one tracked from the first seabed return
        (checked by :func:`mlo.preprocess.validate_preprocess_params`).
    """

    name: ClassVar[str] = "preprocess"
    pixel_size_m: float | None = _kw(None, ge=0.005, le=5.0)
    max_ground_range_m: float | None = _kw(None, le=2000.0)
    altitude: str = _kw("recorded")

    def check_stage(self) -> None:
        """:func:`mlo.preprocess.validate_preprocess_params`, key by key."""
        from mlo.preprocess import validate_preprocess_params

        for key, value in self.kwargs().items():
            self._stage_check(key, validate_preprocess_params, **{key: value})


@dataclass(frozen=True)
class DetectConfig(Section):
    """Detection (:func:`mlo.detect.detect`).

    Attributes
    ----------
    tile_pings, tile_cols : int, default 512 and 512
        Tile size, pixels, in [16, 4096]: the MRF holds about ten float arrays of a
        tile and an offset table per pixel, 1 GB and more for a 4096 x 4096 tile.
    halo_px : int, default 32
        Halo on each side of a tile, pixels, in [0, 256] (a halo is read and
        segmented with every tile; 256 px is 5 m at 2 cm, far more than a shadow).
    use_prescreen : bool, default True
        Skip the MRF on tiles that hold nothing but seabed.
    prescreen_params : table, optional
        Keywords of :func:`mlo.detect.prescreen`, checked by
        :func:`mlo.detect.validate_prescreen_params`.
    segment_params : table, optional
        Keywords of :func:`mlo.detect.segment_full` (``data_window`` and those of
        :func:`mlo.detect.segment_passes`), checked by
        :func:`mlo.detect.validate_segment_params` (which bounds its counts and
        windows).
    limits : table, optional
        Fields of :class:`mlo.detect.SizeLimits` (mine-like sizes, metres, each in
        [0, 50]), also used by extraction.
    background_m : float, default 8.0
        Block size of the MRF's local normalisation, metres, in (0, 50] (at most
        10,000 pixels at the smallest pixel size).
    lookahead_m : float, default 1.5
        Range behind a highlight in which the MRF prior looks for shadow, metres, in
        [0, 5]: the MRF keeps an offset per pixel of it for every tile pixel.
    weak_shadow_ratio : float, default 0.85
        A mine-sized highlight without an MRF shadow is kept when the seabed behind
        it is darker than this ratio of the seabed around.
    strong_highlight_ratio : float, default 3.0
        See :func:`mlo.detect.detect`.
    split_necks : bool, default True
        Cut a highlight too large only because a mine touches a rock at its necks
        (:func:`mlo.detect.find_pairs`).
    thin_pass : bool, default True
        Segment a second time with a data window one pixel deep in range, for
        highlights and shadows too thin for the first pass (:func:`mlo.detect.detect`).
    use_coverage : bool, default True
        Exclude the first-return line (and, with ``coverage_params.max_grazing_deg``
        below 90, the steep near-nadir zone) and far ranges whose echo has faded
        (:func:`mlo.detect.coverage.coverage_mask`); the run summary gives the area
        excluded per leg and reason.
    coverage_params : table, optional
        Keywords of :func:`mlo.detect.coverage.coverage_mask` (``max_grazing_deg``,
        ``min_range_m``, ``max_fade_db``, ``min_snr_db``), checked by
        :func:`mlo.detect.coverage.validate_coverage_params`.
    use_seabed : bool, default True
        Characterise each leg's seabed per tile (:func:`mlo.seabed.seabed_map`): each
        contact's ``seabed`` class and complexity, the classes of the false-alarm
        control, and the ``[fuse] seabed_weight`` evidence.
    seabed_params : table, optional
        Keywords of :func:`mlo.seabed.seabed_map`, checked by
        :func:`mlo.seabed.validate_seabed_params`.
    false_alarms_per_km2 : float or None, default 300
        The false-alarm rate control (:func:`mlo.extract.cfar.apply_cfar`): at most
        this many seabed-texture contacts per km2 of each seabed class are let
        through to classification, by a threshold set from the leg's own candidates
        on that seabed (in (0, 1e6]; None: off, the fixed ``min_log_lr`` alone).
    false_alarms_by_seabed : table, optional
        The same rate for particular seabed classes (:mod:`mlo.seabed`), e.g.
        ``{rough = 100}``.
    cfar_min_population : int, default 30
        Fewest texture candidates of a seabed class in a leg for its own threshold,
        in [3, 1e6].
    cfar_max_objects_per_km2 : float or None, default 2000
        A bound on the density of real objects, for seabed whose texture is heavy
        tailed (rock): at most this many candidates per km2 of a class are taken for
        objects when the texture law is fitted (:func:`mlo.extract.cfar.evidence_thresholds`);
        None: no bound.
    """

    name: ClassVar[str] = "detect"
    tile_pings: int = _kw(512, ge=16, le=4096)
    tile_cols: int = _kw(512, ge=16, le=4096)
    halo_px: int = _kw(32, ge=0, le=256)
    use_prescreen: bool = _kw(True)
    prescreen_params: dict[str, Any] | None = field(default=None)
    segment_params: dict[str, Any] | None = field(default=None)
    limits: dict[str, Any] | None = field(default=None)
    background_m: float = _kw(8.0, gt=0.0, le=50.0)
    lookahead_m: float = _kw(1.5, ge=0.0, le=5.0)
    weak_shadow_ratio: float = _kw(0.85, gt=0.0)
    strong_highlight_ratio: float = _kw(3.0, gt=0.0)
    split_necks: bool = _kw(True)
    thin_pass: bool = _kw(True)
    use_coverage: bool = _kw(True)
    coverage_params: dict[str, Any] | None = field(default=None)
    use_seabed: bool = _kw(True)
    seabed_params: dict[str, Any] | None = field(default=None)
    false_alarms_per_km2: float | None = _kw(300.0, gt=0.0, le=1e6)
    false_alarms_by_seabed: dict[str, Any] | None = field(default=None)
    cfar_min_population: int = _kw(30, ge=3, le=1_000_000)
    cfar_max_objects_per_km2: float | None = _kw(2000.0, gt=0.0, le=1e6)

    def check_stage(self) -> None:
        """The nested tables: their keys, then the detection stage's own checks."""
        from mlo.detect import SizeLimits, prescreen, validate_prescreen_params
        from mlo.detect.coverage import coverage_mask, validate_coverage_params
        from mlo.detect.mrf import DATA_WINDOW, segment_passes, validate_segment_params

        pre = self._table_check("prescreen_params", _keywords(prescreen))
        self._stage_check("prescreen_params", validate_prescreen_params, **pre)
        seg = self._table_check("segment_params", ["data_window", *_keywords(segment_passes)])
        window = seg.pop("data_window", DATA_WINDOW)
        self._stage_check("segment_params", validate_segment_params, (window,), **seg)
        limits = self._table_check("limits", [f.name for f in dataclasses.fields(SizeLimits)])
        self._stage_check("limits", SizeLimits, **limits)
        cov = self._table_check("coverage_params", _keywords(coverage_mask))
        self._stage_check("coverage_params", validate_coverage_params, **cov)
        from mlo.extract.cfar import validate_cfar_params
        from mlo.seabed import seabed_map, validate_seabed_params

        sea = self._table_check("seabed_params", _keywords(seabed_map))
        self._stage_check("seabed_params", validate_seabed_params, **sea)

        self._stage_check(
            "false_alarms_by_seabed",
            validate_cfar_params,
            false_alarms_by_seabed=dict(self.false_alarms_by_seabed or {}),
        )


@dataclass(frozen=True)
class ExtractConfig(Section):
    """Extraction by cooperating snakes (:func:`mlo.extract.extract`).

    Attributes
    ----------
    snippet_along_m, snippet_before_m, snippet_after_m : float, default 8, 3 and 9
        Snippet window, metres: along track (centred) and in range before / after
        the highlight centroid. Each in (0, 20]: a snippet is cut and snaked per
        candidate, and 20 m holds any mine's highlight and shadow.
    snake_params : table, optional
        Keys of :class:`mlo.extract.SnakeParams`, checked by
        :func:`mlo.extract.validate_snake_params` (``max_iter`` at most 1,000).
    pre_snake_margin : float, default 4.0
        A candidate whose mine evidence on its MRF masks is this far (log-likelihood
        ratio) under ``min_log_lr`` skips the snakes and is flagged (``inf``: every
        candidate gets the snakes); see :func:`mlo.extract.extract`.

    The mine-like size limits are those of ``[detect] limits``.
    """

    name: ClassVar[str] = "extract"
    snippet_along_m: float = _kw(8.0, gt=0.0, le=20.0)
    snippet_before_m: float = _kw(3.0, gt=0.0, le=20.0)
    snippet_after_m: float = _kw(9.0, gt=0.0, le=20.0)
    snake_params: dict[str, Any] | None = field(default=None)
    pre_snake_margin: float = _kw(4.0, ge=0.0)

    def check_stage(self) -> None:
        """:func:`mlo.extract.validate_snake_params` (which lists the valid keys)."""
        from mlo.extract import validate_snake_params
        from mlo.extract.contacts import validate_pre_snake_margin

        self._stage_check("snake_params", validate_snake_params, **dict(self.snake_params or {}))
        self._stage_check("pre_snake_margin", validate_pre_snake_margin, self.pre_snake_margin)


@dataclass(frozen=True)
class ClassifyConfig(Section):
    """Shadow-matching classification (:func:`mlo.classify.classify_contact`).

    The search and membership settings are overrides: a key left out (None)
    keeps :func:`mlo.classify.classify_contact`'s own documented default, so the
    classifier's tuning lives in one place. ``mlo run --print-config`` lists only
    the keys that are set. A key that is set is checked by
    :func:`mlo.classify.validate_classify_parameters` (the classifier's own check,
    with the lower bounds); the upper bounds below are the configuration's.

    Attributes
    ----------
    batches_per_leg : int, default 4
        Classification tasks per leg (pipeline only): a leg's contacts are dealt
        round-robin into this many batches, which run in parallel. Not part of
        the cache key (it changes how the work is spread, not its results). In
        [1, 64]: more tasks than a cluster's cores only add scheduling (the graph's
        planning grows faster than linearly with the number of tasks).
    classify_false_alarms : bool, default False
        Also classify contacts that extraction flagged as false alarms (pipeline only).
    haus_expected_m, haus_sigma_m, haus_relative_sigma_m : float, optional
        Hausdorff membership (:func:`mlo.classify.omega_haus`), metres.
    skip_cheap_zero : bool, optional
        Skip a class whose cheap membership factors are already zero (lossless).
    early_abandon : bool, optional
        Early abandonment in the Hausdorff matcher (lossless).
    radius_margin, length_margin : float, optional
        Search-range factors around the initial estimates, at most 10 (the
        synthetic objects, and their height maps, grow with the range searched).
    max_steps : int, optional
        Grid steps per parameter, at most 50 (a two-parameter grid is max_steps**2
        shadow simulations).
    max_sweeps : int, optional
        Coordinate-descent sweeps (cylinder), at most 20.
    crop_margin_m : float, optional
        Margin around the shadow kept for matching, metres, at most 10.
    pad_px : int, optional
        Padding of the synthetic height map, pixels, at most 256 (the map is
        simulated for every candidate; 1e8 asks for gigabytes).
    cone_model : str, optional
        Cone parameterisation (:data:`mlo.classify.CONE_MODELS`).
    refine : bool, optional
        Refine the coarse best fit on a pixel-step grid.
    dimensions : table, optional
        Plausible mine dimensions per class, ``{class: {param: [low, high, ramp]}}``
        (metres): a mission-specific classifier. Every class must be given.
    elongation_table : table, optional
        Highlight-elongation membership per class, ``{class: [low, high, floor]}``.
    clutter_shapes : list of str, optional
        Clutter models to fit as well (:data:`mlo.shapes.CLUTTER_SHAPES`: ``"cuboid"``,
        ``"torus"``, ``"long_cylinder"``, ``"rock"``); unset: none. Not the default:
        on the benchmark surveys they cost more mines than they rejected clutter
        (``python -m benchmarks clutter``, docs/calibration.md).
    clutter_margin_m : float, optional
        How much better a clutter model must fit than the mine shapes before it
        lowers their memberships, metres, at most 10.

    The clutter threshold is ``[evidence] clutter_threshold``.
    """

    name: ClassVar[str] = "classify"
    batches_per_leg: int = _pipeline(4, hashed=False, ge=1, le=64)
    classify_false_alarms: bool = _pipeline(False)
    haus_expected_m: float | None = _override()
    haus_sigma_m: float | None = _override()
    haus_relative_sigma_m: float | None = _override()
    skip_cheap_zero: bool | None = _override()
    early_abandon: bool | None = _override()
    radius_margin: float | None = _override(le=10.0)
    length_margin: float | None = _override(le=10.0)
    max_steps: int | None = _override(le=50)
    max_sweeps: int | None = _override(le=20)
    crop_margin_m: float | None = _override(le=10.0)
    pad_px: int | None = _override(le=256)
    cone_model: str | None = _override()
    refine: bool | None = _override()
    dimensions: dict[str, Any] | None = field(default=None, metadata={"omit_none": True})
    elongation_table: dict[str, Any] | None = field(default=None, metadata={"omit_none": True})
    clutter_shapes: list[str] | None = _added_override()  # noqa: RUF009 (a field(), default None)
    clutter_margin_m: float | None = _added_override(le=10.0)

    def check_stage(self) -> None:
        """:func:`mlo.classify.validate_classify_parameters`, for each key that is set."""
        from mlo.classify import validate_classify_parameters

        for key, value in self.kwargs().items():
            self._stage_check(key, validate_classify_parameters, **{key: value})


@dataclass(frozen=True)
class EvidenceConfig(Section):
    """Masses from memberships (:func:`mlo.evidence.mass_from_memberships`, via classification).

    Attributes
    ----------
    clutter_threshold : float, default 0.18
        The paper's clutter threshold: memberships below it leave mass on clutter;
        in (0, 1] (:func:`mlo.evidence.validate_mass_parameters`).
    """

    name: ClassVar[str] = "evidence"
    clutter_threshold: float = _kw(0.18)

    def check_stage(self) -> None:
        """:func:`mlo.evidence.validate_mass_parameters`."""
        from mlo.evidence import validate_mass_parameters

        for key, value in self.kwargs().items():
            self._stage_check(key, validate_mass_parameters, **{key: value})


@dataclass(frozen=True)
class GeoConfig(Section):
    """Georeferencing contacts (:class:`mlo.geo.Georeferencer`).

    Attributes
    ----------
    layback_m : float, default 0.0
        Distance of the sonar behind the navigation reference point, metres, in
        [-1,000, 1,000] (a mine-hunting tow cable is at most a few hundred metres;
        1e30 puts every contact at infinity).
    heading_source : {"recorded", "course"}, optional
        The direction the beams are perpendicular to: the recorded heading, or the
        smoothed course over ground (unset: the Georeferencer's default).
    heading_offset_deg : float, optional
        Added to the recorded heading (e.g. magnetic declination), degrees, in
        [-180, 180].
    course_window_m : float, optional
        Smoothing length of the course over ground, metres, in (0, 1,000] (the
        smoothing window, in pings, grows with it).
    """

    name: ClassVar[str] = "geo"
    layback_m: float = _kw(0.0, ge=-1000.0, le=1000.0)
    heading_source: Literal["recorded", "course"] | None = _override()
    heading_offset_deg: float | None = _override(ge=-180.0, le=180.0)
    course_window_m: float | None = _override(gt=0.0, le=1000.0)


@dataclass(frozen=True)
class AssociateConfig(Section):
    """Associating contacts across legs (:func:`pipeline.associate.associate`).

    The error terms are checked by :func:`pipeline.associate.association_gate`
    (finite, >= 0, not all zero when the gate is derived; ``p_gate`` in (0, 1));
    the upper bounds are the configuration's.

    Attributes
    ----------
    gate_m : float or None, default None
        Gating distance between two views of one object, metres, in (0, 1,000].
        None derives it from the error terms below and the survey's largest ground
        range with :func:`pipeline.associate.association_gate`.
    nav_sigma_m : float, default 1.5
        Per-axis navigation error of a leg, metres, at most 1,000 (the gate, and the
        neighbourhoods searched, grow with it; 1e300 overflows).
    detection_sigma_m : float, default 0.5
        Per-axis error of a contact's position within its image, metres, at most 100.
    heading_sigma_deg : float, default 0.5
        Heading error, degrees, at most 45.
    p_gate : float, default 0.997
        Probability that two views of one object fall within the gate.
    """

    name: ClassVar[str] = "associate"
    gate_m: float | None = _kw(None, gt=0.0, le=1000.0)
    nav_sigma_m: float = _kw(1.5, le=1000.0)
    detection_sigma_m: float = _kw(0.5, le=100.0)
    heading_sigma_deg: float = _kw(0.5, le=45.0)
    p_gate: float = _kw(0.997)

    def check_stage(self) -> None:
        """:func:`pipeline.associate.association_gate`, key by key, then all together."""
        from pipeline.associate import association_gate

        terms = {k: v for k, v in self.kwargs().items() if k != "gate_m"}
        for key, value in terms.items():
            self._stage_check(key, association_gate, **{key: value})
        if self.gate_m is None:
            self._stage_check("gate_m", association_gate, **terms)


@dataclass(frozen=True)
class FuseConfig(Section):
    """Fusing the views of a target (:func:`pipeline.fuse.fuse_targets`).

    ``rule`` and ``view_sigma_m`` are keywords of :func:`pipeline.fuse.fuse_targets`.
    The keys that are options of an evidence source (the ``options`` of the classes
    of :data:`pipeline.fuse.EVIDENCE_SOURCES`, e.g. ``nadir_cot``) are not: from them
    :meth:`kwargs` makes the ``sources`` keyword (:meth:`sources`). Each key is checked
    by :func:`pipeline.fuse.validate_fuse_options` (the sources' own checks; the
    ranges below in brackets); the upper bounds of the distances are the
    configuration's. A new evidence source is one class in
    :data:`pipeline.fuse.EVIDENCE_SOURCES` and its options as keys here.

    Attributes
    ----------
    rule : {"dempster", "yager", "dubois_prade"}, default "dempster"
        Combination rule.
    discounting : {"range", "grazing", "fit"} or None, default "grazing"
        Per-view reliability discounting (:func:`pipeline.fuse.view_reliability`);
        ``"none"`` in a file for none.
    alpha_min : float, default 0.5
        Floor of the per-view reliabilities when discounting, in [0, 1].
    view_sigma_m : float, default 1.6
        Prior per-axis position error of one view, metres (fused position), in
        (0, 1,000].
    false_alarms : {"evidence", "drop"}, default "evidence"
        What becomes of contacts that extraction flagged as false alarms (pipeline
        only). ``"evidence"``: they are associated and fused like any view, with
        the extractor's verdict as their evidence (``false_alarm_weight`` on
        clutter, :func:`pipeline.fuse.false_alarm_view_mass`), so an object seen
        only as false alarms (a wreck, a rock outcrop) is reported as a clutter
        target. ``"drop"``: they are removed before association, as in the paper
        (they stay in contacts.csv, in no target).
    false_alarm_weight : float, default 0.7
        Mass on clutter of a flagged, unclassified view, in [0, 1).
    missed_views : bool, default False
        Count every leg whose swath covered a target but which has no view of it
        as missed-view evidence (pipeline only; :func:`pipeline.fuse.missed_view_mass`).
    p_detect : float, default 0.5
        Probability that a covering leg yields a classified contact of a mine
        (used with ``missed_views``), in [0, 1).
    coverage_min_range_m : float, default 8.0
        Nearest ground range at which a leg counts as covering a point (the nadir
        gap), metres, in [0, 2,000].
    coverage_max_range_m : float or None, default None
        Farthest such range, metres, in (0, 2,000]; None: the narrowest swath of the
        survey's legs.
    min_height_m : float or None, default 0.3
        Smallest visible height of a plausible mine, metres: lower targets get
        clutter evidence (:func:`pipeline.fuse.low_height_mass`); ``"none"`` for none.
    height_ramp_m : float, default 0.05
        Ramp of that height plausibility, metres.
    height_weight : float, default 0.999
        Mass on clutter of a target far below ``min_height_m``, in [0, 1).
    seabed_weight : float or None, default None
        Seabed context (:class:`pipeline.fuse.SeabedContext`): views on complex
        seabed (rock, boulders) are discounted to ``1 - seabed_weight x complexity``
        and their target gets that much support for clutter, in [0, 1); ``"none"``
        for none (the default: it cost mines on the calibration families).
    truncation_floor : float, default 0.2
        Mine-class reliability of a view whose shadow height is at most 0.4 x its
        target's (:func:`pipeline.fuse.truncation_reliability`): such a view still
        tells mine from clutter but not which mine; 1 turns the discount off.
    nadir_cot : float or None, default 1.0
        Views nearer nadir than this ground range / altitude tell mine from clutter
        but not which mine (:func:`pipeline.fuse.fuse_targets`); ``"none"`` for none.
    joint_weight : float or None, default 0.9
        Weight of the joint-fit evidence for a cylinder seen from several aspects
        (:func:`pipeline.fuse.joint_cylinder_mass`), in [0, 1); ``"none"`` for none.
    joint_min_span_deg : float, default 30.0
        Least spread of a target's view headings (as axes) for a joint fit, in
        [0, 90].
    joint_round_weight : float or None, default 0.9
        Weight of the joint fit's sphere-against-cone evidence
        (:func:`pipeline.fuse.joint_round_mass`), in [0, 1); ``"none"`` for none.
    clutter_fit_weight : float or None, default 0.99
        Weight of the evidence for clutter from clutter models that explain a target's
        shadows better than the mine shapes (:func:`pipeline.fuse.clutter_fit_mass`),
        in [0, 1); ``"none"`` for none. It needs ``[classify] clutter_shapes``: without
        clutter fits it gives nothing.
    clutter_fit_ramps_m : table or None, default None
        ``{model: [full, none]}``: the margin (metres) at which a clutter model gives
        full support and none; unset: :data:`pipeline.fuse.CLUTTER_FIT_RAMPS_M`.
    """

    name: ClassVar[str] = "fuse"
    rule: str = _kw("dempster")
    discounting: str | None = _pipeline("grazing")
    alpha_min: float = _pipeline(0.5)
    view_sigma_m: float = _kw(1.6, gt=0.0, le=1000.0)
    false_alarms: Literal["evidence", "drop"] = _pipeline("evidence")
    false_alarm_weight: float = _pipeline(0.7)
    missed_views: bool = _pipeline(False)
    p_detect: float = _pipeline(0.5)
    coverage_min_range_m: float = _pipeline(8.0, ge=0.0, le=2000.0)
    coverage_max_range_m: float | None = _pipeline(None, gt=0.0, le=2000.0)
    min_height_m: float | None = _pipeline(0.3)
    height_ramp_m: float = _pipeline(0.05)
    height_weight: float = _pipeline(0.999)
    seabed_weight: float | None = _pipeline(None)
    truncation_floor: float = _pipeline(0.2)
    nadir_cot: float | None = _pipeline(1.0)
    joint_weight: float | None = _pipeline(0.9)
    joint_min_span_deg: float = _pipeline(30.0)
    joint_round_weight: float | None = _pipeline(0.9)
    clutter_fit_weight: float | None = _pipeline(0.99)
    clutter_fit_ramps_m: dict[str, Any] | None = field(
        default=None, metadata={"pipeline": True, "hashed": True}
    )

    def check_stage(self) -> None:
        """:func:`pipeline.fuse.validate_fuse_options`, key by key."""
        from pipeline.fuse import validate_fuse_options

        self._stage_check("rule", validate_fuse_options, rule=self.rule)
        for key, value in self._source_options().items():
            self._stage_check(key, validate_fuse_options, **{key: value})

    def _source_options(self) -> dict[str, Any]:
        """The keys that are options of an evidence source, with their values."""
        from pipeline.fuse import EVIDENCE_SOURCES

        options = {key for cls in EVIDENCE_SOURCES.values() for key in cls.options}
        return {key: getattr(self, key) for key in self.valid_keys() if key in options}

    def sources(self) -> tuple[Any, ...]:
        """The evidence sources of fusion (:func:`pipeline.fuse.evidence_sources`) of these keys."""
        from pipeline.fuse import evidence_sources

        return evidence_sources(**self._source_options())

    def kwargs(self) -> dict[str, Any]:
        """``rule``, ``view_sigma_m`` and ``sources`` for :func:`pipeline.fuse.fuse_targets`."""
        return {**super().kwargs(), "sources": self.sources()}


@dataclass(frozen=True)
class ReportConfig(Section):
    """Writing the outputs (:func:`pipeline.report.write_outputs`).

    Attributes
    ----------
    dpi : int, default 120
        Resolution of ``survey.png``.
    mosaic : bool, default True
        Write the georeferenced mosaics of the imagery, ``mosaic.tif`` and
        ``mosaic/<leg>.tif`` (:func:`pipeline.mosaic.write_mosaics`).
    mosaic_pixel_m : float, default 0.2
        Their pixel size, metres, in [0.01, 50] (about twice the ground-range pixel:
        finer leaves holes across track).
    review : bool, default True
        Write the analyst's review page ``review.html`` and the per-view snippet
        pictures ``snippets/<target>_<contact>.png`` (:mod:`pipeline.review_page`).
    review_max_targets : int, default 500
        Most targets given a section (and snippets) on the review page, those of
        highest mine belief first, in [0, 100000]; the page says how many were left out.
    """

    name: ClassVar[str] = "report"
    dpi: int = _kw(120, ge=20, le=600)
    mosaic: bool = _kw(True)
    mosaic_pixel_m: float = _kw(0.2, ge=0.01, le=50.0)
    review: bool = _kw(True)
    review_max_targets: int = _kw(500, ge=0, le=100_000)


@dataclass(frozen=True)
class CacheConfig(Section):
    """The per-leg result cache (:mod:`pipeline.cache`).

    Attributes
    ----------
    enabled : bool, default True
        Reuse stage results of earlier runs.
    file_hash : {"sampled", "full"}, default "sampled"
        How a leg file is identified: ``"sampled"`` hashes its size and 1 MiB from
        its start, its end and 14 evenly spaced places (fast on multi-GB files; a
        same-size edit elsewhere goes unnoticed), ``"full"`` hashes every byte.
    """

    name: ClassVar[str] = "cache"
    enabled: bool = _pipeline(True, hashed=False)
    file_hash: Literal["sampled", "full"] = _pipeline("sampled", hashed=False)


#: Section name -> section class, in pipeline order.
SECTIONS: dict[str, type[Section]] = {
    cls.name: cls
    for cls in (
        IOConfig,
        PreprocessConfig,
        DetectConfig,
        ExtractConfig,
        ClassifyConfig,
        EvidenceConfig,
        GeoConfig,
        AssociateConfig,
        FuseConfig,
        ReportConfig,
        CacheConfig,
    )
}

#: Cached per-leg stage -> the configuration sections its result depends on.
STAGE_DEPENDS: typing.Mapping[str, tuple[str, ...]] = types.MappingProxyType(
    {
        "contacts": ("io", "preprocess", "detect", "extract"),
        "classify": ("io", "preprocess", "detect", "extract", "classify", "evidence"),
        "georef": ("io", "preprocess", "detect", "extract", "geo"),
    }
)


@dataclass(frozen=True)
class PipelineConfig:
    """The whole pipeline's configuration: one section per stage.

    Every section defaults to its documented defaults, so ``PipelineConfig()`` is
    a working configuration.
    """

    io: IOConfig = field(default_factory=IOConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    classify: ClassifyConfig = field(default_factory=ClassifyConfig)
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    geo: GeoConfig = field(default_factory=GeoConfig)
    associate: AssociateConfig = field(default_factory=AssociateConfig)
    fuse: FuseConfig = field(default_factory=FuseConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    cache: CacheConfig = field(default_factory=CacheConfig)

    def __post_init__(self) -> None:
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                msg = f"section '{name}' must be a {cls.__name__}, got {type(getattr(self, name))}"
                raise ConfigError(msg)

    @classmethod
    def from_dict(
        cls, data: typing.Mapping[str, Any], *, path: str | Path | None = None
    ) -> PipelineConfig:
        """Build a configuration from nested mappings ``{section: {key: value}}``.

        Raises
        ------
        ConfigError
            On an unknown section or key (listing the valid ones) or a bad value.
        """
        unknown = sorted(set(data) - set(SECTIONS))
        if unknown:
            msg = f"unknown section(s) {unknown}; valid sections: {list(SECTIONS)}"
            raise ConfigError(msg, path=path)
        sections: dict[str, Section] = {}
        for name, values in data.items():
            section_cls = SECTIONS[name]
            if not isinstance(values, typing.Mapping):
                msg = f"[{name}] must be a table of keys, got {type(values).__name__}"
                raise ConfigError(msg, path=path)
            bad = sorted(set(values) - set(section_cls.valid_keys()))
            if bad:
                valid = section_cls.valid_keys() or "none (the stage uses its module defaults)"
                msg = f"[{name}] unknown key(s) {bad}; valid keys: {valid}"
                raise ConfigError(msg, path=path)
            values = {
                k: None if v == "none" and section_cls.nullable(k) else v for k, v in values.items()
            }
            try:
                sections[name] = section_cls(**values)
            except ConfigError as exc:
                raise ConfigError(exc.problem, path=path) from None
        return cls(**sections)

    @classmethod
    def from_toml(cls, path: str | Path) -> PipelineConfig:
        """Read a TOML configuration file (see the module docstring for its layout)."""
        path = Path(path)
        try:
            with path.open("rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            msg = "configuration file not found"
            raise ConfigError(msg, path=path) from None
        except tomllib.TOMLDecodeError as exc:
            msg = f"not valid TOML: {exc}"
            raise ConfigError(msg, path=path) from None
        return cls.from_dict(data, path=path)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """``{section: {key: value}}`` for every section, defaults included."""
        return {name: getattr(self, name).to_dict() for name in SECTIONS}

    def to_toml(self) -> str:
        """The configuration as TOML text.

        Every key of every section is written. A key whose value is None is written
        as a comment when None is its default (``# key = "none"  (none: the stage's
        own default)``: reading the text back leaves it at its default, None), and as
        ``"none"`` when it is not (so that reading the text back gives None). The text
        reads back through :meth:`from_toml` to an equal configuration.
        """
        lines: list[str] = []
        for name, values in self.to_dict().items():
            lines.append(f"[{name}]")
            defaults = SECTIONS[name]().to_dict()
            for key, value in values.items():
                if value is not None:
                    lines.append(f"{key} = {_toml_value(value)}")
                elif defaults[key] is not None:
                    lines.append(f'{key} = "none"')
                else:
                    lines.append(f'# {key} = "none"  (none: the stage\'s own default)')
            lines.append("")
        return "\n".join(lines)

    def replace(self, **changes: typing.Mapping[str, Any]) -> PipelineConfig:
        """A copy with some keys changed, e.g. ``replace(fuse={"rule": "yager"})``."""
        merged = self.to_dict()
        for name, values in changes.items():
            if name not in merged:
                msg = f"unknown section {name!r}; valid sections: {list(SECTIONS)}"
                raise ConfigError(msg)
            merged[name] = {**merged[name], **dict(values)}
        return PipelineConfig.from_dict(merged)

    def section_hash(self, name: str) -> str:
        """The content hash of one section (see :meth:`Section.content_hash`)."""
        if name not in SECTIONS:
            msg = f"unknown section {name!r}; valid sections: {list(SECTIONS)}"
            raise ConfigError(msg)
        return getattr(self, name).content_hash()

    def stage_hash(self, stage: str) -> str:
        """The hash of every section a cached stage depends on (:data:`STAGE_DEPENDS`)."""
        if stage not in STAGE_DEPENDS:
            msg = f"unknown stage {stage!r}; valid stages: {list(STAGE_DEPENDS)}"
            raise ConfigError(msg)
        parts = [f"{s}:{self.section_hash(s)}" for s in STAGE_DEPENDS[stage]]
        return hashlib.sha256(";".join(parts).encode()).hexdigest()[:16]

"""Contacts from detections: snippets, cooperating snakes, false-alarm removal.

:func:`extract` cuts a fixed-size snippet around each candidate of
:func:`mlo.detect.detect` (``snippet_along_m`` along track centred on the highlight,
``snippet_before_m`` in range before the highlight centroid and ``snippet_after_m``
behind it, on the shadow side, but never past nadir: ``geometry.range0_m >= 0``; a
candidate too large for a mine gets a window that holds all of it), runs the
cooperating snakes (:mod:`mlo.extract.snakes`) from the MRF masks, and builds a
:class:`mlo.contact.Contact`. A contact is flagged, not dropped (``Contact.false_alarm``
= the reason) when

- its shadow snake grows past mine-like size: the along-track extent of the rows on
  which the snake holds a highlight over ``SizeLimits.max_along_m`` (an object's shadow
  spans its highlight's rows; a shadow snake that runs on along a rock's shadow past a
  mine-sized highlight is not judged by that run; with no highlight at all, the
  shadow's own rows are), or a shadow longer than an object of
  ``SizeLimits.max_height_m`` can cast from that altitude and range, or it runs into
  the snippet's edge (uncontrolled growth);
- detection already found it too large for a mine (``Candidate.flag``);
- the evidence that it is a mine and not seabed texture is too weak: one likelihood-
  ratio test (:func:`mine_log_lr`) over its contrast against the seabed in a ring
  around it (so rock texture is the reference) and its sizes, replacing separate
  highlight and shadow contrast thresholds. An echo strengthens the evidence, its
  absence does not erase it: a clear mine-sized shadow passes on its own (a glass-fibre
  casing, far range or burial dims the echo, not the shadow);
- before the snakes, the same evidence measured on the MRF masks alone is already so
  weak (``pre_snake_margin`` under the threshold) that the snakes would not rescue it:
  the snakes are skipped and the contact is flagged "evidence too weak before the
  snakes" with the MRF masks as its masks (:func:`pre_snake_evidence`).

Snippet rows and columns follow mlo/contact.py: rows pings, columns ground range away
from the sonar; pixels outside the leg are NaN.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr
from scipy import ndimage

from mlo.contact import Contact, ContactGeometry
from mlo.detect.candidates import Candidate, SizeLimits, find_pairs, max_shadow_length_m
from mlo.detect.mrf import segment
from mlo.detect.tiles import Detections, detect
from mlo.extract.cfar import CFAR_KEYS, apply_cfar, validate_cfar_params
from mlo.extract.snakes import (
    KERNELS,
    SnakeState,
    cooperating_snakes,
    init_from_masks,
    mask_contour,
    shadow_rows,
    state_masks,
)
from mlo.leg import SIDES
from mlo.provenance import provenance_record
from mlo.seabed import seabed_context

__all__ = [
    "EVIDENCE_FEATURES",
    "EXTRACT_PHASES",
    "PRE_SNAKE_REASON",
    "SHADOW_EVIDENCE_FEATURES",
    "SKIPPED_BEFORE_SNAKES",
    "SnakeParams",
    "extract",
    "extract_view",
    "find_contacts",
    "judge",
    "local_statistics",
    "mine_log_lr",
    "object_column",
    "pre_snake_evidence",
    "shadow_height",
    "skipped_before_snakes",
    "validate_pre_snake_margin",
    "validate_snake_params",
]


class SnakeParams(dict):
    """Defaults of the snake stage (a dict, so it goes into provenance as is).

    How each default was chosen (trials and figures) is in ``docs/calibration.md``.

    Keys
    ----
    smooth : float
        Boundary smoothness weight (default 0.5).
    max_iter : int
        Most descent steps of each of the two descents (default 3: the detection
        benchmark's Pd of 10 or 300 steps in 0.38 x the time of 300).
    shadow_pressure : float
        Balloon force on the shadow snake while it decides the contact (see
        :func:`mlo.extract.cooperating_snakes`; default 0.1). The false-alarm tests
        (size, contrast) judge this result. Small: a larger one inflates shadows into
        a rock's own shadow past mine size.
    shape_pressure : float
        Balloon force of a second descent, from the same initial contours, for the
        reported masks and contours, whose along-track length may not grow past the
        decided one (default 2.0; equal to ``shadow_pressure``: no second descent). The
        false-alarm tests do not use it. 2.0 moves the shadow's edge out to the blurred
        edge's half level (the criterion alone puts it inside), the largest that leaves a
        hard-edged shadow where it is.
    highlight_support : bool
        The snakes' shared row extent grows only by rows whose highlight is likelier
        under the highlight's law than the seabed's (``highlight_support`` of
        :func:`mlo.extract.cooperating_snakes`; default True: the shadow's along-track
        extent is the highlight's, not that of a rock's shadow it runs into).
    shadow_own_rows : bool
        After the shape descent, the reported shadow's along-track extent is decided by
        its own statistics (:func:`mlo.extract.snakes.shadow_rows`: its first and last rows
        grow or shrink by themselves, the highlight held fixed), not by the highlight's
        rows, within the decided extent plus the beam's smearing (``beamwidth_deg``).
        Default True (more mines of the correct class on simulated views). The decision
        (false-alarm tests) does not use it.
    beamwidth_deg : float
        Horizontal beam width (one-way -3 dB, degrees) for that cap: a shadow is at most
        as long along track as its object plus ``R tan(beamwidth)`` at its range ``R``;
        the decided extent (the highlight's) carries that smearing at the highlight's
        near edge, so the cap adds ``(R_far - R_near) tan(beamwidth)`` (the shadow's far
        end and the highlight's near edge). Default 0.8 (the simulator's sonar; common
        sidescans have 0.2 to 1 degree).
    evidence_weights : mapping of str to float
        Weights of the log features of the echo model of :func:`mine_log_lr` (keys:
        ``EVIDENCE_FEATURES``).
    evidence_offset : float
        Its constant term.
    shadow_evidence_weights : mapping of str to float
        Weights of the log features of its shadow model, a mine judged on its shadow
        alone (keys: ``SHADOW_EVIDENCE_FEATURES``; empty: no shadow model).
    shadow_evidence_offset : float
        Its constant term. The weights: the same Gaussian model as the echo model's
        (Fisher's discriminant of the log features, shared covariance), for the shadow
        features alone, on the same calibration recipe (``benchmarks.detect`` legs,
        survey seeds 10-15, flat, rippled and rocky seabeds; 245 mine contacts, 5,918
        texture contacts, every candidate kind). A mine's shadow is line-of-sight
        geometry, the same for a metal or a glass-fibre casing, so metal mines' shadows
        teach it. The ring's Gamma shape is left out: it describes the seabed, not the
        object, and where the snakes leave a mine's echo out of the highlight, the
        echo falls in the ring. The offset puts the shadow model on the echo model's
        scale by false-alarm rate: at ``min_log_lr`` it passes 1 % of those texture
        contacts on the shadow alone (the echo model passes 16 %). On those legs the
        larger of the two ranks mines over texture with an area under the ROC curve
        of 0.949, against 0.915 for the echo model alone; at ``min_log_lr`` 89.8 %
        of the mine contacts pass (88.6 %) and 16.9 % of the texture ones (16.3 %).
    min_log_lr : float
        A contact whose mine log-likelihood ratio is under this is flagged (default
        -5.5: the highest that loses under 2 % of the mines found on every calibration
        seed set). Weights and offset: Fisher's linear discriminant of the log features,
        fitted on simulated legs the benchmark does not use.
    """

    DEFAULTS: Mapping[str, Any] = {
        "smooth": 0.5,
        "max_iter": 3,
        "shadow_pressure": 0.1,
        "shape_pressure": 2.0,
        "highlight_support": True,
        "shadow_own_rows": True,
        "beamwidth_deg": 0.8,
        "evidence_weights": {
            "highlight_ratio_ring": 13.295,
            "shadow_ratio_ring": -2.448,
            "ring_shape": 2.552,
            "shadow_length_m": 2.266,
            "highlight_area_m2": -0.112,
            "along_m": -0.996,
        },
        "evidence_offset": -21.994,
        "shadow_evidence_weights": {
            "shadow_ratio_ring": -0.634,
            "shadow_length_m": 2.837,
            "along_m": -0.605,
            "shadow_height_m": 0.94,
        },
        "shadow_evidence_offset": -7.596,
        "min_log_lr": -5.5,
    }

    def __init__(self, **kw: Any) -> None:
        validate_snake_params(**kw)
        tables = {
            key: dict(kw.get(key, self.DEFAULTS[key]))
            for key in ("evidence_weights", "shadow_evidence_weights")
        }
        super().__init__({**self.DEFAULTS, **kw, **tables})


#: Start of the false-alarm reason of a contact whose snakes :func:`extract` skipped.
PRE_SNAKE_REASON = "evidence too weak before the snakes"
#: Key of :func:`find_contacts`'s ``stats["skipped"]`` counting those contacts.
SKIPPED_BEFORE_SNAKES = "candidates rejected before the snakes"

#: Phases of :func:`extract` and :func:`find_contacts` timed in ``phase_seconds`` and
#: ``Detections.stats["extract_seconds"]``.
PHASE_CONTACT = "snippets, masks, contours"
PHASE_PRE_SNAKE = "pre-snake evidence"
PHASE_SNAKES = "snakes"
PHASE_POST_SNAKE = "post-snake evidence"
PHASE_CFAR = "seabed context, false-alarm control"
EXTRACT_PHASES = (PHASE_CONTACT, PHASE_PRE_SNAKE, PHASE_SNAKES, PHASE_POST_SNAKE, PHASE_CFAR)

#: Default of :func:`extract`'s ``pre_snake_margin`` (log-LR units).
PRE_SNAKE_MARGIN = 4.0


def validate_pre_snake_margin(pre_snake_margin: float = PRE_SNAKE_MARGIN) -> None:
    """Check :func:`extract`'s ``pre_snake_margin``: a number >= 0 (``inf``: no test).

    Parameters
    ----------
    pre_snake_margin : float

    Raises
    ------
    ValueError
        If it is not a number, is NaN or is negative.
    """
    number = isinstance(pre_snake_margin, (int, float, np.integer, np.floating)) and not (
        isinstance(pre_snake_margin, (bool, np.bool_))
    )
    if not (number and pre_snake_margin >= 0):
        msg = (
            "pre_snake_margin must be a number >= 0 (log-likelihood-ratio units; inf "
            f"turns the test off), got {pre_snake_margin!r}"
        )
        raise ValueError(msg)


#: Most descent steps :func:`validate_snake_params` accepts (``max_iter``).
_MAX_SNAKE_ITER = 1000


def validate_snake_params(**kw: Any) -> None:
    """Check keys of :class:`SnakeParams` (its constructor calls this).

    Unknown keys are refused with the valid ones listed; ``max_iter`` must be an
    integer in [1, 1000] (the descents' loop), ``highlight_support`` and
    ``shadow_own_rows`` booleans, the other keys finite numbers (``beamwidth_deg``
    in [0, 90) degrees), ``evidence_weights`` a table of numbers keyed by
    :data:`EVIDENCE_FEATURES`, ``shadow_evidence_weights`` one keyed by
    :data:`SHADOW_EVIDENCE_FEATURES`.

    Parameters
    ----------
    **kw
        Keys of :class:`SnakeParams`.

    Raises
    ------
    ValueError
        Naming the first bad key.
    """
    unknown = sorted(set(kw) - set(SnakeParams.DEFAULTS))
    if unknown:
        msg = f"unknown snake parameter(s) {unknown}; valid: {sorted(SnakeParams.DEFAULTS)}"
        raise ValueError(msg)

    def number(value: Any) -> bool:
        return (
            isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_))
            and bool(np.isfinite(value))
        )

    tables = {
        "evidence_weights": EVIDENCE_FEATURES,
        "shadow_evidence_weights": SHADOW_EVIDENCE_FEATURES,
    }
    for key, value in kw.items():
        default = SnakeParams.DEFAULTS[key]
        if key in tables:
            if not isinstance(value, Mapping):
                msg = f"{key} must be a table {{feature: weight}}, got {value!r}"
                raise ValueError(msg)
            bad = sorted(set(value) - set(tables[key]))
            if bad:
                msg = f"unknown evidence feature(s) {bad} in {key}; valid: {list(tables[key])}"
                raise ValueError(msg)
            if not all(number(w) for w in value.values()):
                msg = f"{key} must be finite numbers, got {dict(value)!r}"
                raise ValueError(msg)
        elif isinstance(default, bool):
            if not isinstance(value, (bool, np.bool_)):
                msg = f"{key} must be a boolean, got {value!r}"
                raise ValueError(msg)
        elif key == "max_iter":
            integer = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
            if not (integer and 1 <= value <= _MAX_SNAKE_ITER):
                msg = f"max_iter must be an integer in [1, {_MAX_SNAKE_ITER}], got {value!r}"
                raise ValueError(msg)
        elif not number(value):
            msg = f"{key} must be a finite number, got {value!r}"
            raise ValueError(msg)
    beam = kw.get("beamwidth_deg", SnakeParams.DEFAULTS["beamwidth_deg"])
    if not 0.0 <= beam < 90.0:
        msg = f"beamwidth_deg must be in [0, 90) degrees, got {beam}"
        raise ValueError(msg)


#: Features of :func:`mine_log_lr` (keys of the sizes :func:`judge` returns).
EVIDENCE_FEATURES = (
    "highlight_ratio_ring",
    "shadow_ratio_ring",
    "ring_shape",
    "shadow_length_m",
    "highlight_area_m2",
    "along_m",
)
#: Features of the shadow model of :func:`mine_log_lr` (a mine judged on its shadow).
SHADOW_EVIDENCE_FEATURES = (
    "shadow_ratio_ring",
    "shadow_length_m",
    "along_m",
    "shadow_height_m",
)
#: Echo features: they enter as ``log(max(x, 1))`` (an echo no brighter than the seabed,
#: or none, NaN, is no evidence either way).
_ECHO_FEATURES = ("highlight_ratio_ring",)
#: Floor of the features before their log (an all-zero shadow has ratio 0).
_FEATURE_FLOOR = 1e-3


def _linear_log_lr(
    sizes: Mapping[str, float], weights: Mapping[str, float], offset: float
) -> float:
    """``offset + sum_k weights[k] * log(feature k)`` (see :func:`mine_log_lr`)."""
    total = float(offset)
    for key, w in weights.items():
        v = float(sizes.get(key, np.nan))
        if key in _ECHO_FEATURES:
            v = max(v, 1.0) if np.isfinite(v) else 1.0
        if not np.isfinite(v):
            return float("nan")
        total += float(w) * float(np.log(max(v, _FEATURE_FLOOR)))
    return total


def mine_log_lr(
    sizes: Mapping[str, float],
    *,
    weights: Mapping[str, float],
    offset: float,
    shadow_weights: Mapping[str, float] | None = None,
    shadow_offset: float = 0.0,
) -> float:
    """Log-likelihood ratio "mine" against "seabed texture" of a contact's measurements.

    The echo model: ``offset + sum_k weights[k] * log(max(sizes[k], 1e-3))``, Fisher's
    linear discriminant, the log-likelihood ratio of two Gaussian laws with a shared
    covariance for the log features. Its features (keys of :func:`judge`'s sizes): the
    highlight's and the shadow's mean over the seabed ring's (:func:`local_statistics`),
    the ring's Gamma shape (smooth seabed: a contrast means more), the shadow's longest
    row (m), the highlight area (m2) and the along-track extent (m). The highlight's
    ratio enters as ``log(max(ratio, 1))``, and an empty highlight (ratio NaN) as 0: an
    echo above the seabed strengthens the evidence, a missing one (a glass-fibre
    casing, far range, burial) is no evidence of seabed, so it adds nothing rather
    than a penalty. NaN if another weighted feature is NaN (no ring: the contrast is
    undefined).

    With ``shadow_weights``, the shadow model too, the same linear form over the
    shadow's features alone (:data:`SHADOW_EVIDENCE_FEATURES`: its darkness against
    the ring, its length, along-track extent and the height of the object casting it,
    :func:`shadow_height`; too tall an object is the range rule's of :func:`judge`),
    and the larger of the two is returned.
    "Mine" is a composite hypothesis, a mine with an echo or one whose echo is lost;
    the generalised likelihood-ratio test takes the likelier of the two. A clear
    mine-sized shadow then passes without its echo, and an echo only ever adds.

    Parameters
    ----------
    sizes : mapping of str to float
        A contact's measurements (keys of :data:`EVIDENCE_FEATURES` among them).
    weights : mapping of str to float
        Weight of each feature's log (echo model).
    offset : float
        Constant term (echo model).
    shadow_weights : mapping of str to float, optional
        Weights of the shadow model; None or empty: the echo model alone.
    shadow_offset : float
        Constant term of the shadow model. Default 0.

    Returns
    -------
    float
        NaN only when every model is NaN.
    """
    echo = _linear_log_lr(sizes, weights, offset)
    if not shadow_weights:
        return echo
    shadow = _linear_log_lr(sizes, shadow_weights, shadow_offset)
    return float(np.fmax(echo, shadow))


def _window(
    centroid_rc: tuple[float, float],
    bbox: tuple[int, int, int, int] | None,
    *,
    pixel_along_m: float,
    pixel_across_m: float,
    along_m: float,
    before_m: float,
    after_m: float,
    margin_px: int,
) -> tuple[int, int, int, int]:
    half = round(along_m / pixel_along_m / 2)
    r = round(centroid_rc[0])
    c = round(centroid_rc[1])
    rows = (r - half, r + half + 1)
    cols = (c - round(before_m / pixel_across_m), c + round(after_m / pixel_across_m) + 1)
    if bbox is not None:
        rows = (min(rows[0], bbox[0] - margin_px), max(rows[1], bbox[1] + margin_px))
        cols = (min(cols[0], bbox[2] - margin_px), max(cols[1], bbox[3] + margin_px))
    return rows[0], rows[1], cols[0], cols[1]


def _cut(image: np.ndarray, win: tuple[int, int, int, int]) -> np.ndarray:
    """``image[r0:r1, c0:c1]`` with NaN where the window leaves the image."""
    r0, r1, c0, c1 = win
    out = np.full((r1 - r0, c1 - c0), np.nan, dtype=np.float32)
    a0, a1 = max(r0, 0), min(r1, image.shape[0])
    b0, b1 = max(c0, 0), min(c1, image.shape[1])
    if a1 > a0 and b1 > b0:
        out[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = image[a0:a1, b0:b1]
    return out


def judge(
    state: SnakeState,
    info: Mapping[str, Any],
    image: np.ndarray,
    geometry: ContactGeometry,
    *,
    limits: SizeLimits,
    evidence_weights: Mapping[str, float] | None = None,
    evidence_offset: float | None = None,
    min_log_lr: float | None = None,
    shadow_evidence_weights: Mapping[str, float] | None = None,
    shadow_evidence_offset: float | None = None,
) -> tuple[str | None, dict[str, float]]:
    """False-alarm reason (or None) and the measurements of a snake result.

    Parameters
    ----------
    state : SnakeState
        The decided contours.
    info : mapping
        From :func:`mlo.extract.cooperating_snakes` (region means).
    image : ndarray, shape (n_rows, n_cols)
        The snippet the snakes ran on.
    geometry : ContactGeometry
    limits : SizeLimits
    evidence_weights, evidence_offset, min_log_lr
        Of :func:`mine_log_lr`; defaults those of :class:`SnakeParams`.
    shadow_evidence_weights, shadow_evidence_offset
        Its shadow model (``shadow_weights``, ``shadow_offset``); defaults those of
        :class:`SnakeParams`.

    Returns
    -------
    reason : str or None
        The fired rules' messages, ``"; "``-joined.
    sizes : dict
        Sizes (m, m2), contrasts, ``log_lr`` (the larger of ``log_lr_echo`` and
        ``log_lr_shadow``, the two models of :func:`mine_log_lr`) and ``reasons`` (list
        of the rules that fired: ``"along"``, ``"range"``, ``"edge"``, ``"evidence"``).
    """
    ev = _evidence_params(
        evidence_weights,
        evidence_offset,
        shadow_evidence_weights,
        shadow_evidence_offset,
    )
    thr = SnakeParams.DEFAULTS["min_log_lr"] if min_log_lr is None else min_log_lr
    shape = image.shape
    hm, sm = state_masks(state, shape)
    rows = state.r1 - state.r0
    r = np.arange(state.r0, state.r1)
    sh_len = (state.s1[r] - state.s0[r]).max() if rows else 0
    far = int(np.median(state.h1[r])) if rows else 0
    rng = geometry.range0_m + far * geometry.pixel_across_m
    lmax = float(max_shadow_length_m(rng, geometry.altitude_m, limits.max_height_m))
    hcols = np.flatnonzero(hm.any(axis=0))
    hrows = r[state.h1[r] > state.h0[r]] if rows else r
    sizes: dict[str, Any] = {
        "along_m": rows * geometry.pixel_along_m,
        "highlight_along_m": float(hrows[-1] - hrows[0] + 1) * geometry.pixel_along_m
        if hrows.size
        else 0.0,
        "shadow_length_m": float(sh_len) * geometry.pixel_across_m,
        "highlight_across_m": float(hcols[-1] - hcols[0] + 1) * geometry.pixel_across_m
        if hcols.size
        else 0.0,
        "max_shadow_length_m": lmax + limits.shadow_margin_m,
        "highlight_area_m2": float(hm.sum()) * geometry.pixel_along_m * geometry.pixel_across_m,
        "shadow_area_m2": float(sm.sum()) * geometry.pixel_along_m * geometry.pixel_across_m,
    }
    sizes.update(local_statistics(image, hm, sm, geometry))
    sizes.update(shadow_height(state, geometry))
    mb = info["mean_background"]
    if np.isfinite(mb) and mb > 0:
        sizes["shadow_ratio"] = float(info["mean_shadow"] / mb)
        sizes["highlight_ratio"] = float(info["mean_highlight"] / mb)
    reasons: list[str] = []
    kinds: list[str] = []
    if sizes["highlight_along_m"] > limits.max_along_m:
        kinds.append("along")
        reasons.append(
            f"shadow snake grew to {sizes['along_m']:.1f} m along track, its highlight to "
            f"{sizes['highlight_along_m']:.1f} m (> {limits.max_along_m:.1f} m)"
        )
    elif not hrows.size and sizes["along_m"] > limits.max_along_m:
        # No echo to span: the shadow's own rows are judged.
        kinds.append("along")
        reasons.append(
            f"shadow snake without a highlight grew to {sizes['along_m']:.1f} m along "
            f"track (> {limits.max_along_m:.1f} m)"
        )
    if sizes["shadow_length_m"] > sizes["max_shadow_length_m"]:
        kinds.append("range")
        reasons.append(
            f"shadow snake grew to {sizes['shadow_length_m']:.1f} m in range "
            f"(> {sizes['max_shadow_length_m']:.1f} m for a {limits.max_height_m:.1f} m object)"
        )
    if rows and (state.r0 == 0 or state.r1 == shape[0] or state.s1[r].max() >= shape[1]):
        kinds.append("edge")
        reasons.append("shadow snake ran into the snippet edge")
    llr = _record_evidence(sizes, ev)
    if not llr >= thr:
        kinds.append("evidence")
        reasons.append(
            f"mine evidence too weak: log likelihood ratio {llr:.2f} < {thr:.2f} (highlight "
            f"{sizes['highlight_ratio_ring']:.2f} x, shadow {sizes['shadow_ratio_ring']:.2f} x "
            "the seabed ring)"
        )
    sizes["reasons"] = kinds
    return ("; ".join(reasons) or None), sizes


def _evidence_params(
    weights: Mapping[str, float] | None,
    offset: float | None,
    shadow_weights: Mapping[str, float] | None,
    shadow_offset: float | None,
) -> dict[str, Any]:
    """The keywords of :func:`mine_log_lr`, None filled from :class:`SnakeParams`."""
    d = SnakeParams.DEFAULTS
    return {
        "weights": d["evidence_weights"] if weights is None else weights,
        "offset": d["evidence_offset"] if offset is None else offset,
        "shadow_weights": d["shadow_evidence_weights"]
        if shadow_weights is None
        else shadow_weights,
        "shadow_offset": d["shadow_evidence_offset"] if shadow_offset is None else shadow_offset,
    }


def _record_evidence(sizes: dict[str, Any], ev: Mapping[str, Any]) -> float:
    """Put ``log_lr``, ``log_lr_echo`` and ``log_lr_shadow`` into ``sizes``; the first."""
    sizes["log_lr_echo"] = _linear_log_lr(sizes, ev["weights"], ev["offset"])
    sizes["log_lr_shadow"] = (
        _linear_log_lr(sizes, ev["shadow_weights"], ev["shadow_offset"])
        if ev["shadow_weights"]
        else float("nan")
    )
    llr = mine_log_lr(sizes, **ev)
    sizes["log_lr"] = llr
    return llr


def _params_evidence(params: Mapping[str, Any]) -> dict[str, Any]:
    """The keywords of :func:`mine_log_lr` from :class:`SnakeParams`."""
    return _evidence_params(
        params["evidence_weights"],
        params["evidence_offset"],
        params["shadow_evidence_weights"],
        params["shadow_evidence_offset"],
    )


def pre_snake_evidence(
    snippet: np.ndarray,
    highlight: np.ndarray,
    shadow: np.ndarray,
    geometry: ContactGeometry,
    *,
    params: Mapping[str, Any] | None = None,
) -> dict[str, float]:
    """The evidence of :func:`mine_log_lr` measured on a candidate's MRF masks alone.

    The features :func:`judge` measures on the snakes' contours, here on the masks the
    snakes would start from: the contrasts against the seabed ring
    (:func:`local_statistics`), the shared along-track extent (rows holding both
    masks, as :func:`mlo.extract.snakes.init_from_masks` takes them), the shadow's
    longest row, the highlight area and the height of the object casting the shadow
    (:func:`shadow_height` of the rows' first shadow pixel and length). Costs one
    distance transform of the snippet, against the snakes' tens of region sweeps.

    Parameters
    ----------
    snippet : ndarray, shape (n_rows, n_cols)
        Intensity, NaN = no data.
    highlight, shadow : ndarray of bool, shape (n_rows, n_cols)
        The candidate's masks in the snippet frame.
    geometry : ContactGeometry
    params : mapping, optional
        Keys of :class:`SnakeParams` (the evidence weights); default its defaults.

    Returns
    -------
    dict of str to float
        The features, with ``log_lr``, ``log_lr_echo`` and ``log_lr_shadow``.
    """
    p = SnakeParams(**dict(params or {})) if not isinstance(params, SnakeParams) else params
    pa, pc = geometry.pixel_along_m, geometry.pixel_across_m
    both = np.flatnonzero(highlight.any(axis=1) & shadow.any(axis=1))
    rows = np.flatnonzero(shadow.any(axis=1))
    sizes: dict[str, Any] = {
        "along_m": float(both[-1] - both[0] + 1) * pa if both.size else 0.0,
        "shadow_length_m": float(shadow.sum(axis=1).max()) * pc if rows.size else 0.0,
        "highlight_area_m2": float(highlight.sum()) * pa * pc,
        "shadow_area_m2": float(shadow.sum()) * pa * pc,
    }
    if rows.size:
        length = shadow[rows].sum(axis=1) * pc
        start = geometry.range0_m + np.argmax(shadow[rows], axis=1) * pc
        h = geometry.altitude_m * length / np.maximum(start + length, 1e-6)
        sizes["shadow_height_m"] = float(np.median(h))
    else:
        sizes["shadow_height_m"] = 0.0
    sizes.update(local_statistics(snippet, highlight, shadow, geometry))
    _record_evidence(sizes, _params_evidence(p))
    return sizes


def local_statistics(
    snippet: np.ndarray,
    highlight: np.ndarray,
    shadow: np.ndarray,
    geometry: ContactGeometry,
    *,
    ring_m: float = 1.5,
) -> dict[str, float]:
    """Contrast of a contact against the seabed in a ring around it.

    The ring is every valid pixel within ``ring_m`` metres of the highlight or shadow
    (distance in metres, along and across pixel sizes), outside both: the seabed the
    contact lies on, rock texture included, rather than the whole snippet.

    Parameters
    ----------
    snippet : ndarray, shape (n_rows, n_cols)
        Intensity (background mean ~1), NaN = no data.
    highlight, shadow : ndarray of bool, shape (n_rows, n_cols)
    geometry : ContactGeometry
        For the pixel sizes.
    ring_m : float
        Ring width, metres. Default 1.5.

    Returns
    -------
    dict
        ``ring_mean``; ``ring_shape`` (method-of-moments Gamma shape ``mean^2 / var``
        of the ring: large for smooth sand, small for rock texture); ``ring_px``;
        ``highlight_ratio_ring`` and ``shadow_ratio_ring`` (region means over the ring
        mean). NaN where undefined (an empty region, fewer than 10 ring pixels).
    """
    valid = np.isfinite(snippet)
    obj = highlight | shadow
    nan = float("nan")
    out = {
        "ring_mean": nan,
        "ring_shape": nan,
        "ring_px": 0.0,
        "highlight_ratio_ring": nan,
        "shadow_ratio_ring": nan,
    }
    if not obj.any():
        return out
    # Every ring pixel lies within ring_m of the object: the distance transform of the
    # object's bounding box grown by the ring (and a pixel) has the same distances
    # there, and its ring pixels come in the same order, for a fraction of the cost.
    sub = _grown_box(obj, ring_m / geometry.pixel_along_m, ring_m / geometry.pixel_across_m)
    dist = ndimage.distance_transform_edt(
        ~obj[sub], sampling=(geometry.pixel_along_m, geometry.pixel_across_m)
    )
    ring = (dist <= ring_m) & ~obj[sub] & valid[sub]
    out["ring_px"] = float(ring.sum())
    if ring.sum() < 10:
        return out
    x = snippet[sub][ring].astype(np.float64)
    mr = float(x.mean())
    var = float(x.var())
    out["ring_mean"] = mr
    out["ring_shape"] = mr * mr / var if var > 0 else nan
    if not mr > 0:
        return out
    hv = snippet[highlight & valid].astype(np.float64)
    sv = snippet[shadow & valid].astype(np.float64)
    mh = float(hv.mean()) if hv.size else nan
    ms = float(sv.mean()) if sv.size else nan
    out["highlight_ratio_ring"] = mh / mr
    out["shadow_ratio_ring"] = ms / mr
    return out


def _grown_box(mask: np.ndarray, grow_rows: float, grow_cols: float) -> tuple[slice, slice]:
    """Slices of ``mask``'s bounding box grown by ``ceil(grow) + 1`` pixels (clipped)."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    dr = math.ceil(grow_rows) + 1
    dc = math.ceil(grow_cols) + 1
    return (
        slice(max(int(rows[0]) - dr, 0), int(rows[-1]) + dr + 1),
        slice(max(int(cols[0]) - dc, 0), int(cols[-1]) + dc + 1),
    )


def shadow_height(state: SnakeState, geometry: ContactGeometry) -> dict[str, float]:
    """Height (m) of the object whose line-of-sight shadow the snake outlines.

    On each row, a shadow of ground length ``L`` starting at ground range ``R`` from a
    sonar at altitude ``A`` is cast by an object of height ``h = A L / (R + L)`` (flat
    seabed). Returns the median and the largest over the contact's rows
    (``shadow_height_m``, ``shadow_height_max_m``); 0 for an empty state.

    Parameters
    ----------
    state : SnakeState
        The snake's contours (the shadow over its own rows).
    geometry : ContactGeometry
        How the snippet was seen (altitude, range of column 0, pixel size).

    Returns
    -------
    dict of str to float
    """
    r = np.arange(state.r0, state.r1)
    if r.size == 0:
        return {"shadow_height_m": 0.0, "shadow_height_max_m": 0.0}
    length = (state.s1[r] - state.s0[r]) * geometry.pixel_across_m
    start = geometry.range0_m + state.s0[r] * geometry.pixel_across_m
    h = geometry.altitude_m * length / np.maximum(start + length, 1e-6)
    return {"shadow_height_m": float(np.median(h)), "shadow_height_max_m": float(h.max())}


def object_column(highlight: np.ndarray, shadow: np.ndarray) -> float:
    """Column of an object's centre: the boundary between its highlight and its shadow.

    An object on the seabed hides the ground just behind its centre (the top of a
    sphere or a lying cylinder, the far base of a cone is seen last), so its shadow
    starts there; its highlight is the near face, shifted nearer still by layover.
    On each row holding both, the boundary is midway between the highlight's last
    pixel and the first shadow pixel beyond it; the median over those rows is
    returned. On simulated legs (survey seeds 10-15, 216 mine views) the highlight
    centroid lies 0.39-0.52 m nearer the sonar than the object's centre (median per
    seabed), this boundary 0.03-0.10 m. Without a highlight (a shadow whose echo is
    lost), the shadow's near edge (the median of its rows' first pixel, less half a
    pixel) is that boundary; NaN without a shadow, or when no row holds both.

    Parameters
    ----------
    highlight, shadow : ndarray of bool, shape (n_rows, n_cols)

    Returns
    -------
    float
        Column (pixels, may be fractional).
    """
    n_cols = highlight.shape[1]
    # Only the columns holding either mask matter; their own numbers are kept, so the
    # result is the whole snippet's.
    used = np.flatnonzero(highlight.any(axis=0) | shadow.any(axis=0))
    if not used.size:
        return float("nan")
    lo, hi = int(used[0]), int(used[-1]) + 1
    highlight, shadow = highlight[:, lo:hi], shadow[:, lo:hi]
    cols = np.arange(lo, hi)
    far_h = np.where(highlight, cols, -1).max(axis=1)
    behind = shadow & (cols[None, :] > far_h[:, None])
    first_s = np.where(behind, cols, n_cols).min(axis=1)
    rows = (far_h >= 0) & (first_s < n_cols)
    if not rows.any():
        on = shadow.any(axis=1)
        if highlight.any() or not on.any():
            return float("nan")
        return float(np.median(np.argmax(shadow[on], axis=1) + lo) - 0.5)
    return float(np.median((far_h[rows] + first_s[rows]) / 2.0))


def _shadow_ranges(state: SnakeState, geometry: ContactGeometry) -> tuple[float, float]:
    """Ground ranges (m) of a state's highlight near edge and shadow far end."""
    a, b = state.shadow_extent()
    near = geometry.range0_m + float(state.h0[state.r0 : state.r1].min()) * geometry.pixel_across_m
    return near, geometry.range0_m + float(state.s1[a:b].max()) * geometry.pixel_across_m


def _snake_contact(
    snippet: np.ndarray,
    hmask0: np.ndarray,
    smask0: np.ndarray,
    geometry: ContactGeometry,
    *,
    limits: SizeLimits,
    params: SnakeParams,
    contact_id: str,
    leg_id: str,
    row0: int,
    ping_offset: float,
    gr_of_col0: float,
    prior_reason: str | None,
    info: dict[str, Any],
    pre_snake_floor: float | None = None,
    kernel: str = "compiled",
    clock: _Clock | None = None,
) -> Contact:
    # ``clock``: adds each phase's wall time up (``extract``'s ``phase_seconds``).
    clock = _Clock(None) if clock is None else clock
    shape = snippet.shape
    gap_px = max(1, round(limits.gap_m / geometry.pixel_across_m))
    state = init_from_masks(hmask0, smask0, gap_px=gap_px)
    initial = state
    reason = prior_reason
    clock.lap(PHASE_CONTACT)
    pre = (
        pre_snake_evidence(snippet, hmask0, smask0, geometry, params=params)
        if pre_snake_floor is not None and state is not None and prior_reason is None
        else None
    )
    clock.lap(PHASE_PRE_SNAKE)
    if state is None:
        hm = np.zeros(shape, dtype=bool)
        sm = np.zeros(shape, dtype=bool)
        reason = reason or "no highlight-shadow pair found"
        snake_info: dict[str, Any] = {}
        sizes: dict[str, float] = {}
    elif pre is not None and pre["log_lr"] < pre_snake_floor:
        # So far under the threshold that the snakes would not rescue it: flagged with
        # its MRF masks, its snakes not run (NaN evidence, no seabed ring, is not this).
        hm, sm = hmask0, smask0
        # Its fate rests on the evidence test ("evidence": the leg's false-alarm
        # control counts it in the seabed's population, where it belongs).
        sizes = {**pre, "reasons": ["evidence"], "skipped_snakes": 1.0}
        reason = (
            f"{PRE_SNAKE_REASON}: log likelihood ratio {pre['log_lr']:.2f} < "
            f"{pre_snake_floor:.2f} on the MRF masks"
        )
        snake_info = {}
    else:

        def descend(start: SnakeState, pressure: float, rows: int | None):
            return cooperating_snakes(
                snippet,
                start,
                gap_px=gap_px,
                smooth=params["smooth"],
                max_iter=params["max_iter"],
                shadow_pressure=pressure,
                highlight_support=params["highlight_support"],
                max_rows=rows,
                kernel=kernel,
            )

        max_rows = round(limits.max_along_m / geometry.pixel_along_m) + 2
        state, snake_info = descend(
            state, params["shadow_pressure"], None if prior_reason else max_rows
        )
        decided = state
        clock.lap(PHASE_SNAKES)
        fa, sizes = judge(
            state,
            snake_info,
            snippet,
            geometry,
            limits=limits,
            evidence_weights=params["evidence_weights"],
            evidence_offset=params["evidence_offset"],
            min_log_lr=params["min_log_lr"],
            shadow_evidence_weights=params["shadow_evidence_weights"],
            shadow_evidence_offset=params["shadow_evidence_offset"],
        )
        reason = "; ".join(r for r in (prior_reason, fa) if r) or None
        clock.lap(PHASE_POST_SNAKE)
        if params["shape_pressure"] != params["shadow_pressure"]:
            # The shape of the decided contact: boundaries pushed into the soft far end
            # of the shadow; the along-track length decided may not grow.
            state, shape_info = descend(initial, params["shape_pressure"], decided.r1 - decided.r0)
            snake_info = {**snake_info, "shape_iterations": shape_info["iterations"]}
            if params["shadow_own_rows"]:
                # A shadow is at most as long along track as its object plus the
                # horizontal beam's smearing R tan(beamwidth) at its range. The decided
                # extent (the highlight's) already carries that smearing at the
                # highlight's range: the margin is its growth from there to the shadow's
                # far end (a few cm; a shadow never runs past its object).
                near, far = _shadow_ranges(state, geometry)
                margin = (far - near) * math.tan(math.radians(params["beamwidth_deg"]))
                state, rows_info = shadow_rows(
                    snippet,
                    state,
                    max_rows=decided.r1 - decided.r0 + round(margin / geometry.pixel_along_m),
                    smooth=params["smooth"],
                    shadow_pressure=params["shape_pressure"],
                    kernel=kernel,
                )
                snake_info = {**snake_info, "shadow_rows_moved": rows_info["rows_moved"]}
        clock.lap(PHASE_SNAKES)
        hm, sm = state_masks(state, shape)
        h0rows = np.flatnonzero(hmask0.any(axis=1))
        sizes["mrf_highlight_along_m"] = (
            float(h0rows[-1] - h0rows[0] + 1) * geometry.pixel_along_m if h0rows.size else 0.0
        )
        sizes["iterations"] = float(snake_info["iterations"])
        if pre is not None:
            sizes["pre_snake_log_lr"] = pre["log_lr"]
    if hm.any():
        rr, cc = np.nonzero(hm)
        cen = (float(rr.mean()), float(cc.mean()))
    elif hmask0.any():
        rr, cc = np.nonzero(hmask0)
        cen = (float(rr.mean()), float(cc.mean()))
    else:
        cen = ((shape[0] - 1) / 2.0, (shape[1] - 1) / 2.0)
    info = {**info, "extract": {"sizes": sizes, **snake_info}}
    obj_col = object_column(hm, sm)
    contact = Contact(
        contact_id=contact_id,
        leg_id=leg_id,
        side=geometry.side,
        ping=ping_offset + cen[0],
        ground_range_m=gr_of_col0 + cen[1] * geometry.pixel_across_m,
        object_ground_range_m=gr_of_col0 + obj_col * geometry.pixel_across_m,
        geometry=geometry,
        snippet=snippet.astype(np.float32),
        highlight_mask=hm,
        shadow_mask=sm,
        highlight_contour=mask_contour(hm),
        shadow_contour=mask_contour(sm),
        row0=row0,
        false_alarm=reason,
        info=info,
        mine_log_lr=float(sizes.get("log_lr", np.nan)),
    )
    clock.lap(PHASE_CONTACT)
    return contact


class _Clock:
    """Adds the wall time since the last lap to ``seconds[phase]`` (nothing if None)."""

    def __init__(self, seconds: dict[str, float] | None) -> None:
        self.seconds = seconds
        self.last = time.perf_counter()

    def lap(self, phase: str) -> None:
        if self.seconds is None:
            return
        now = time.perf_counter()
        self.seconds[phase] = self.seconds.get(phase, 0.0) + now - self.last
        self.last = now


def extract(
    gr_leg: xr.Dataset,
    detections: Detections,
    *,
    snippet_along_m: float = 8.0,
    snippet_before_m: float = 3.0,
    snippet_after_m: float = 9.0,
    limits: SizeLimits | None = None,
    snake_params: Mapping[str, Any] | None = None,
    pre_snake_margin: float = PRE_SNAKE_MARGIN,
    snake_kernel: str = "compiled",
    phase_seconds: dict[str, float] | None = None,
) -> list[Contact]:
    """Cooperating snakes on every candidate; one Contact each (false alarms flagged).

    Parameters
    ----------
    gr_leg : xarray.Dataset
        The ground-range leg the detections came from.
    detections : Detections
        From :func:`mlo.detect.detect`.
    snippet_along_m, snippet_before_m, snippet_after_m : float
        Snippet window: along track (centred), and in range before / after the
        highlight centroid. Defaults 8, 3 and 9 m.
    limits : SizeLimits, optional
        Mine-like size limits; default those of the detection run.
    snake_params : mapping, optional
        Keys of :class:`SnakeParams`.
    pre_snake_margin : float
        A candidate (not flagged by detection) whose evidence on its MRF masks
        (:func:`pre_snake_evidence`) is under ``min_log_lr - pre_snake_margin`` does
        not get the snakes: it becomes a contact flagged :data:`PRE_SNAKE_REASON`,
        with the MRF masks, so that counts, pictures and the flags' tally stay whole
        (a user counting contacts, or looking at one, sees every candidate as before;
        only the snakes' cost is saved). Non-negative; ``inf`` turns the test off.
        Default 4.0: on 27 simulated legs (``benchmarks.detect`` legs of seeds 0-4 on
        flat, rippled and rocky seabeds, and the default survey of seeds 0 and 1),
        6,078 candidates with the snakes run on all of them, no candidate that passed
        after the snakes (1,177, 272 of them on mines) had its evidence before them
        more than 3.2 under the threshold (a mine's, 0.9 over it); 4.0 skips 12 % of
        the candidates (3.5: 19 %, 3.0: 26 % and one that would have passed).
    snake_kernel : {"compiled", "numpy"}
        ``kernel`` of :func:`mlo.extract.cooperating_snakes` and
        :func:`mlo.extract.shadow_rows`: the compiled descent (default) or the numpy
        one, the same contacts bit for bit (kept for the comparison,
        ``tests/mlo/test_snake_kernel.py`` and ``python -m benchmarks detect``).
    phase_seconds : dict, optional
        If given, the wall time of each phase is added to it, seconds: the keys of
        :data:`EXTRACT_PHASES` (``"snippets, masks, contours"``: cutting the snippets,
        the MRF masks, the snakes' initial state, contours and the Contact itself).

    Returns
    -------
    list of Contact
        In the order of ``detections.candidates``; ``contact_id`` is
        ``"<leg_id>-<p|s><index>"``; lat/lon NaN. ``info["detect"]["kind"]`` is the
        candidate's :attr:`~mlo.detect.Candidate.kind`.

    Raises
    ------
    ValueError
        If ``pre_snake_margin`` is not a non-negative number, ``snake_kernel`` is not
        one of :data:`mlo.extract.snakes.KERNELS`, or a snake parameter is invalid.
    """
    validate_pre_snake_margin(pre_snake_margin)
    if snake_kernel not in KERNELS:
        msg = f"snake_kernel must be one of {list(KERNELS)}, got {snake_kernel!r}"
        raise ValueError(msg)
    params = SnakeParams(**dict(snake_params or {}))
    lim = SizeLimits(**detections.params["limits"]) if limits is None else limits
    leg_id = str(gr_leg.attrs.get("leg_id", "leg"))
    pix_al = float(gr_leg.attrs["pixel_along_m"])
    pix_ac = float(gr_leg.attrs["pixel_across_m"])
    gr = np.asarray(gr_leg["ground_range"].values, dtype=np.float64)
    alt = np.asarray(gr_leg["altitude"].values, dtype=np.float64)
    heading = np.asarray(gr_leg["heading"].values, dtype=np.float64)
    record = provenance_record(
        "extract",
        {
            "snippet_along_m": snippet_along_m,
            "snippet_before_m": snippet_before_m,
            "snippet_after_m": snippet_after_m,
            "limits": lim.__dict__,
            "pre_snake_margin": pre_snake_margin,
            **params,
        },
    )
    floor = params["min_log_lr"] - pre_snake_margin if math.isfinite(pre_snake_margin) else None
    det_record = provenance_record("detect", detections.params)
    contacts: list[Contact] = []
    by_side: dict[str, list[Candidate]] = {s: [] for s in SIDES}
    for cand in detections.candidates:
        by_side[cand.side].append(cand)
    for side, cands in by_side.items():
        if not cands:
            continue
        image = np.asarray(gr_leg["intensity"].sel(side=side).values, dtype=np.float32)
        for k, cand in enumerate(cands):
            # Started here: cutting the snippet and its masks counts as contact building.
            clock = _Clock(phase_seconds)
            win = _window(
                cand.centroid_rc,
                cand.bbox if cand.flag else None,
                pixel_along_m=pix_al,
                pixel_across_m=pix_ac,
                along_m=snippet_along_m,
                before_m=snippet_before_m,
                after_m=snippet_after_m,
                margin_px=10,
            )
            # Column 0 of the side image is nadir: a window reaching past it would hold
            # the other side's geometry (and a negative range0_m); it stops at nadir.
            win = (win[0], win[1], max(win[2], 0), max(win[3], 1))
            snippet = _cut(image, win)
            # The candidate's own masks, placed in the snippet frame.
            hm0 = np.zeros(snippet.shape, dtype=bool)
            sm0 = np.zeros(snippet.shape, dtype=bool)
            b = cand.bbox
            rs = slice(max(b[0] - win[0], 0), min(b[1] - win[0], snippet.shape[0]))
            cs = slice(max(b[2] - win[2], 0), min(b[3] - win[2], snippet.shape[1]))
            hsub = cand.highlight_mask[
                rs.start + win[0] - b[0] : rs.stop + win[0] - b[0],
                cs.start + win[2] - b[2] : cs.stop + win[2] - b[2],
            ]
            ssub = cand.shadow_mask[
                rs.start + win[0] - b[0] : rs.stop + win[0] - b[0],
                cs.start + win[2] - b[2] : cs.stop + win[2] - b[2],
            ]
            hm0[rs, cs] = hsub
            sm0[rs, cs] = ssub
            ping_c = int(np.clip(round(cand.centroid_rc[0]), 0, alt.size - 1))
            geometry = ContactGeometry(
                altitude_m=float(alt[ping_c]),
                range0_m=float(gr[0] + win[2] * pix_ac),
                pixel_along_m=pix_al,
                pixel_across_m=pix_ac,
                heading_deg=float(heading[ping_c]),
                side=side,
            )
            contact = _snake_contact(
                snippet,
                hm0,
                sm0,
                geometry,
                limits=lim,
                params=params,
                contact_id=f"{leg_id}-{side[0]}{k:04d}",
                leg_id=leg_id,
                row0=int(win[0]),
                ping_offset=float(win[0]),
                gr_of_col0=geometry.range0_m,
                prior_reason=cand.flag,
                info={
                    "detect": {
                        "bbox": list(cand.bbox),
                        "sizes": cand.sizes,
                        "flag": cand.flag,
                        "kind": cand.kind,
                    }
                },
                pre_snake_floor=floor,
                kernel=snake_kernel,
                clock=clock,
            )
            contact.provenance.extend([det_record, record])
            contacts.append(contact)
    return contacts


def skipped_before_snakes(contacts: list[Contact]) -> dict[str, int]:
    """``{SKIPPED_BEFORE_SNAKES: n}``: contacts whose snakes :func:`extract` skipped.

    Parameters
    ----------
    contacts : list of Contact

    Returns
    -------
    dict of str to int
    """
    n = sum(
        bool((c.info.get("extract", {}).get("sizes") or {}).get("skipped_snakes")) for c in contacts
    )
    return {SKIPPED_BEFORE_SNAKES: int(n)}


def find_contacts(
    gr_leg: xr.Dataset,
    *,
    detect_params: Mapping[str, Any] | None = None,
    return_detections: bool = False,
    **kw: Any,
) -> list[Contact] | tuple[list[Contact], Detections]:
    """Detect and extract in one call: the one per-leg chain.

    ``mlo run`` (the survey graph's ``find_contacts`` stage), ``mlo detect`` and
    the notebooks all find a leg's contacts with this function, so that they
    agree on the same leg with the same parameters.

    Parameters
    ----------
    gr_leg : xarray.Dataset
        A ground-range leg (computed: detection and extraction both read its image).
    detect_params : mapping, optional
        Keyword arguments of :func:`mlo.detect.detect` (the ``[detect]`` section of
        the pipeline's configuration); ``limits`` may be a
        :class:`~mlo.detect.SizeLimits` or a mapping of its fields. The keys of
        :data:`mlo.extract.cfar.CFAR_KEYS` (``false_alarms_per_km2``, ...) set the
        false-alarm control applied after extraction (:func:`mlo.extract.cfar.apply_cfar`,
        per seabed class; its record goes into the detections' ``stats["cfar"]``).
    return_detections : bool, default False
        Also return the :class:`~mlo.detect.Detections` (their ``stats`` and
        ``params``; ``stats["skipped"]`` counts the candidates rejected before the
        snakes, :func:`skipped_before_snakes`; ``stats["extract_seconds"]`` the wall
        time of each phase of :data:`EXTRACT_PHASES`, seconds, beside detection's own
        ``seconds``, ``candidates_seconds``, ``coverage_seconds`` and ``seabed_seconds``).
    **kw
        Keyword arguments of :func:`extract` (the ``[extract]`` section).

    Returns
    -------
    contacts : list of Contact
        As :func:`extract` gives them (false alarms flagged).
    detections : Detections
        Only when ``return_detections`` is True.

    Examples
    --------
    >>> import dataclasses, tempfile
    >>> from pathlib import Path
    >>> from mlo.extract import find_contacts
    >>> from mlo.io import open_leg
    >>> from mlo.preprocess import preprocess
    >>> from mlo.sim.simulate import simulate_survey, survey_spec
    >>> spec = dataclasses.replace(
    ...     survey_spec(legs=1, objects=1), line_length_m=20.0, object_area_m=(6.0, 6.0)
    ... )
    >>> survey = simulate_survey(spec, Path(tempfile.mkdtemp()))
    >>> gr = preprocess(open_leg(survey.paths[0])).load()
    >>> contacts, detections = find_contacts(
    ...     gr, detect_params={"limits": {"max_along_m": 4.0}}, return_detections=True
    ... )
    >>> [(c.contact_id, c.false_alarm is None) for c in contacts][:2]
    [('leg_00-p0000', False), ('leg_00-p0001', True)]
    >>> detections.stats["tiles"] > 0
    True
    """
    detect_params = dict(detect_params or {})
    cfar = {key: detect_params.pop(key) for key in CFAR_KEYS if key in detect_params}
    validate_cfar_params(**cfar)
    if isinstance(detect_params.get("limits"), Mapping):
        detect_params["limits"] = SizeLimits(**detect_params["limits"])
    detections = detect(gr_leg, **detect_params)
    seconds = dict.fromkeys(EXTRACT_PHASES, 0.0)
    contacts = extract(gr_leg, detections, phase_seconds=seconds, **kw)
    detections.stats["skipped"] = skipped_before_snakes(contacts)
    floor = SnakeParams(**dict(kw.get("snake_params") or {}))["min_log_lr"]
    clock = _Clock(seconds)
    detections.stats["cfar"] = apply_cfar(
        contacts, _seabed_areas(contacts, detections, gr_leg), floor=floor, **cfar
    )
    clock.lap(PHASE_CFAR)
    detections.stats["extract_seconds"] = seconds
    return (contacts, detections) if return_detections else contacts


def _seabed_areas(
    contacts: list[Contact], detections: Detections, gr_leg: xr.Dataset
) -> dict[str, float]:
    """Each contact's seabed class and complexity set from the leg's seabed map (in
    place: the tiles around the contact's own, :func:`mlo.seabed.seabed_context`); the
    usable area of each class, km2 (one class ``""`` without a map)."""
    if detections.seabed is not None:
        if contacts:
            names, complexity = seabed_context(
                detections.seabed,
                [c.side for c in contacts],
                [c.ping for c in contacts],
                [c.position_ground_range_m for c in contacts],
            )
            for c, name, value in zip(contacts, names, complexity, strict=True):
                c.seabed, c.seabed_complexity = str(name), float(value)
        return dict(detections.stats["seabed_km2"])
    coverage = detections.stats.get("coverage")
    if coverage is not None:
        return {"": coverage["data_km2"] - coverage["excluded_km2"]["total"]}
    pixel_km2 = float(gr_leg.attrs["pixel_along_m"]) * float(gr_leg.attrs["pixel_across_m"]) / 1e6
    return {"": float(np.isfinite(gr_leg["intensity"].values).sum()) * pixel_km2}


def extract_view(
    snippet: np.ndarray,
    geometry: ContactGeometry,
    *,
    seed_rc: tuple[float, float] | None = None,
    limits: SizeLimits | None = None,
    segment_params: Mapping[str, Any] | None = None,
    snake_params: Mapping[str, Any] | None = None,
    contact_id: str = "view",
    leg_id: str = "view",
) -> Contact:
    """MRF and cooperating snakes on one snippet (e.g. from :func:`mlo.sim.simulate_view`).

    Parameters
    ----------
    snippet : ndarray, shape (n_rows, n_cols)
        Ground-range intensity in the snippet frame of mlo/contact.py; NaN = no data.
    geometry : ContactGeometry
        How the snippet was seen (its ``range0_m``, pixel sizes, altitude, side).
    seed_rc : (float, float), optional
        Where the object is believed to be (row, col); the highlight-shadow pair nearest
        to it is extracted. Default: the snippet centre.
    limits : SizeLimits, optional
    segment_params : mapping, optional
        Keyword arguments of :func:`mlo.detect.segment_full`.
    snake_params : mapping, optional
        Keys of :class:`SnakeParams`.
    contact_id, leg_id : str
        Identifiers for the returned Contact.

    Returns
    -------
    Contact
        With ``row0 = 0`` and ``ping``/``ground_range_m`` in the snippet's own frame;
        ``false_alarm = "no highlight-shadow pair found"`` (empty masks) when the MRF
        finds no candidate (a pair, a highlight with a faint shadow or a mine-sized
        shadow without its echo, :func:`mlo.detect.find_pairs`). Every candidate gets
        the snakes (no test before them).

    Raises
    ------
    ValueError
        If ``snippet`` is not 2-D, or parameters are invalid.
    """
    img = np.asarray(snippet, dtype=np.float32)
    if img.ndim != 2:
        msg = f"extract_view: snippet must be 2-D, got shape {img.shape}"
        raise ValueError(msg)
    lim = SizeLimits() if limits is None else limits
    params = SnakeParams(**dict(snake_params or {}))
    seg = dict(segment_params or {})
    labels = segment(img, **seg)
    cands = find_pairs(
        labels,
        side=geometry.side,
        pixel_along_m=geometry.pixel_along_m,
        pixel_across_m=geometry.pixel_across_m,
        ground_range_m=geometry.ground_range(img.shape[1]),
        altitude_m=np.full(img.shape[0], geometry.altitude_m),
        valid=np.isfinite(img),
        limits=lim,
        image=img,
    )
    seed = ((img.shape[0] - 1) / 2.0, (img.shape[1] - 1) / 2.0) if seed_rc is None else seed_rc
    hm0 = np.zeros(img.shape, dtype=bool)
    sm0 = np.zeros(img.shape, dtype=bool)
    oversize = None
    chosen = None
    if cands:
        d2 = [
            ((c.centroid_rc[0] - seed[0]) * geometry.pixel_along_m) ** 2
            + ((c.centroid_rc[1] - seed[1]) * geometry.pixel_across_m) ** 2
            for c in cands
        ]
        chosen = cands[int(np.argmin(d2))]
        r0, r1, c0, c1 = chosen.bbox
        hm0[r0:r1, c0:c1] = chosen.highlight_mask
        sm0[r0:r1, c0:c1] = chosen.shadow_mask
        oversize = chosen.flag
    contact = _snake_contact(
        img,
        hm0,
        sm0,
        geometry,
        limits=lim,
        params=params,
        contact_id=contact_id,
        leg_id=leg_id,
        row0=0,
        ping_offset=0.0,
        gr_of_col0=geometry.range0_m,
        prior_reason=oversize,
        info={
            "detect": {
                "n_candidates": len(cands),
                "kind": None if chosen is None else chosen.kind,
                "sizes": None if chosen is None else chosen.sizes,
                "oversize": oversize,
            }
        },
    )
    contact.provenance.append(
        provenance_record(
            "extract_view",
            {"seed_rc": seed_rc, "limits": lim.__dict__, "segment_params": seg, **params},
        )
    )
    return contact

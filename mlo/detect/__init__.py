"""Detection: unsupervised MRF segmentation and highlight-shadow candidates.

- :func:`segment` / :func:`segment_full` (:mod:`mlo.detect.mrf`): the 3-label MRF kernel
  on one 2-D image.
- :func:`find_pairs` (:mod:`mlo.detect.candidates`): highlight-shadow pairs of mine-like
  size, limits in metres (:class:`SizeLimits`).
- :func:`detect` (:mod:`mlo.detect.tiles`): a whole ground-range leg, both sides, in
  tiles with halos over dask, with a prescreen.
"""

from mlo.detect.candidates import (
    CANDIDATE_KINDS,
    Candidate,
    SizeLimits,
    find_pairs,
    max_shadow_length_m,
)
from mlo.detect.coverage import coverage_mask
from mlo.detect.mrf import (
    BACKGROUND,
    HIGHLIGHT,
    SHADOW,
    ClassLaw,
    SegmentResult,
    segment,
    segment_full,
    validate_segment_params,
)
from mlo.detect.tiles import Detections, detect, prescreen, validate_prescreen_params

__all__ = [
    "BACKGROUND",
    "CANDIDATE_KINDS",
    "HIGHLIGHT",
    "SHADOW",
    "Candidate",
    "ClassLaw",
    "Detections",
    "SegmentResult",
    "SizeLimits",
    "coverage_mask",
    "detect",
    "find_pairs",
    "max_shadow_length_m",
    "prescreen",
    "segment",
    "segment_full",
    "validate_prescreen_params",
    "validate_segment_params",
]

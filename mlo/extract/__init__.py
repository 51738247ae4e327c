"""Extraction: cooperating statistical snakes, false-alarm removal, Contacts.

- :mod:`mlo.extract.snakes`: the kernel (row-interval contours, three-region Gamma
  criterion of Chesnaud-Réfrégier-Boulet, greedy vectorised descent).
- :mod:`mlo.extract.contacts`: :func:`extract` (detections of a leg -> contacts),
  :func:`find_contacts` (detect + extract), :func:`extract_view` (one snippet).
- :mod:`mlo.extract.cfar`: the false-alarm threshold of each leg's seabed classes from
  its own candidates (:func:`apply_cfar`).
"""

from mlo.extract.cfar import apply_cfar, evidence_thresholds
from mlo.extract.contacts import (
    EVIDENCE_FEATURES,
    EXTRACT_PHASES,
    SHADOW_EVIDENCE_FEATURES,
    SnakeParams,
    extract,
    extract_view,
    find_contacts,
    judge,
    local_statistics,
    mine_log_lr,
    object_column,
    pre_snake_evidence,
    shadow_height,
    validate_snake_params,
)
from mlo.extract.snakes import (
    SnakeState,
    cooperating_snakes,
    init_from_masks,
    mask_contour,
    shadow_rows,
    state_masks,
)

__all__ = [
    "EVIDENCE_FEATURES",
    "EXTRACT_PHASES",
    "SHADOW_EVIDENCE_FEATURES",
    "SnakeParams",
    "SnakeState",
    "apply_cfar",
    "cooperating_snakes",
    "evidence_thresholds",
    "extract",
    "extract_view",
    "find_contacts",
    "init_from_masks",
    "judge",
    "local_statistics",
    "mask_contour",
    "mine_log_lr",
    "object_column",
    "pre_snake_evidence",
    "shadow_height",
    "shadow_rows",
    "state_masks",
    "validate_snake_params",
]

"""The detection benchmark's match of a mine: by a contact on the mine's own echo or shadow."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from benchmarks.detect import MATCH_GATE_M, _Footprints, _score_leg

PIX = 0.1


def _leg(n_pings: int = 60, n_gr: int = 80) -> xr.Dataset:
    gr = (np.arange(n_gr) + 0.5) * PIX
    return xr.Dataset(
        {"intensity": (("side", "ping", "ground_range"), np.ones((2, n_pings, n_gr), np.float32))},
        coords={"side": ["port", "starboard"], "ground_range": gr},
        attrs={"leg_id": "leg_00", "pixel_along_m": PIX, "pixel_across_m": PIX},
    )


def _footprint() -> np.ndarray:
    fp = np.zeros((2, 60, 80), dtype=np.int8)
    fp[1, 20:30, 30:34] = 1  # the mine's echo, starboard
    fp[1, 20:30, 34:44] = 2  # its shadow
    return fp


def _contact(shadow_rc=None, *, side="starboard", ping=25.0, gr_m=3.4, flagged=False, bbox=None):
    """A stand-in for a Contact: a 60 x 80 snippet at the leg's origin."""
    hm = np.zeros((60, 80), dtype=bool)
    sm = np.zeros((60, 80), dtype=bool)
    if shadow_rc is not None:
        (r0, r1), (c0, c1) = shadow_rc
        sm[r0:r1, c0:c1] = True
    return SimpleNamespace(
        side=side,
        row0=0,
        ping=ping,
        position_ground_range_m=gr_m,
        geometry=SimpleNamespace(range0_m=0.5 * PIX),
        highlight_mask=hm,
        shadow_mask=sm,
        false_alarm="mine evidence too weak" if flagged else None,
        info={"detect": {"flag": None, "bbox": bbox or (0, 0, 0, 0)}, "extract": {"sizes": {}}},
    )


VIEW = {"side": "starboard", "ping": 25.0, "ground_range_m": 3.4, "altitude_m": 5.0}


def test_footprints_tell_the_mine_from_a_contact_beside_it():
    fps = _Footprints(_leg(), _footprint())
    side, ids = fps.view_labels(VIEW)
    assert side == 1 and ids.size == 1
    on = _contact(((20, 30), (34, 44)))
    beside = _contact(((20, 30), (50, 60)), gr_m=5.0)  # 1.6 m away, inside the gate
    other_side = _contact(((20, 30), (34, 44)), side="port")
    no_mask = _contact(bbox=(22, 26, 31, 36))  # the snakes kept nothing: the MRF's box
    assert fps.touches(on, side, ids)
    assert not fps.touches(beside, side, ids)
    assert not fps.touches(other_side, side, ids)
    assert fps.touches(no_mask, side, ids)
    true = fps.true_shadow(side, ids)
    assert fps.shadow_iou(on, true) == pytest.approx(1.0)
    # half the true shadow's columns: IoU 0.5
    assert fps.shadow_iou(_contact(((20, 30), (34, 39))), true) == pytest.approx(0.5)
    assert fps.shadow_iou(beside, true) == 0.0


@pytest.mark.parametrize("flag_on", [False, True])
def test_score_leg_counts_only_the_contact_on_the_mine(flag_on):
    truth = {
        "objects": [
            {
                "class": "sphere",
                "views": [{**VIEW, "leg_id": "leg_00", "in_swath": True}],
            }
        ]
    }
    beside = _contact(((20, 30), (50, 60)), gr_m=3.4 + 0.8 * MATCH_GATE_M)
    on = _contact(((20, 30), (34, 44)), flagged=flag_on)
    s = _score_leg(_leg(), [beside, on], truth, _footprint())
    assert s["mines"] == 1 and s["found_before"] == 1 and s["gate_found_before"] == 1
    # removing the contact on the mine loses it, whatever the stone's contact beside it does
    assert s["found_after"] == (0 if flag_on else 1)
    assert s["gate_found_after"] == 1
    # without the footprint the gate alone decides
    gate = _score_leg(_leg(), [beside, on], truth)
    assert gate["found_after"] == 1

"""A candidate is a piece of a larger object only on that object's outline, not in its box."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.detect.candidates import Candidate, _flag_parts


def _small(r: float, c: float) -> Candidate:
    box = (int(r) - 2, int(r) + 3, int(c) - 2, int(c) + 3)
    mask = np.ones((5, 5), dtype=bool)
    return Candidate("port", box, mask, np.zeros_like(mask), (r, c), {})


def _outcrop() -> Candidate:
    """An L-shaped rock, 100 x 100 pixels of box: the arm along rows 0-9 and columns 0-9."""
    highlight = np.zeros((100, 100), dtype=bool)
    highlight[:, :10] = True
    shadow = np.zeros((100, 100), dtype=bool)
    shadow[:10, 10:] = True
    return Candidate(
        "port", (0, 100, 0, 100), highlight, shadow, (50.0, 5.0), {}, flag="too large for a mine"
    )


@pytest.mark.parametrize(
    ("where", "part"),
    [
        ((50.0, 5.0), True),  # on the highlight arm
        ((5.0, 60.0), True),  # on the shadow arm
        ((50.0, 11.0), True),  # within the margin (2 columns) of the arm
        ((60.0, 60.0), False),  # inside the box, on open seabed 50 pixels from the rock
        ((-1.0, 50.0), True),  # just outside the box, within the margin of the shadow arm
    ],
)
def test_a_piece_lies_on_the_outline_grown_by_the_margin(where, part):
    big, small = _outcrop(), _small(*where)
    _flag_parts([big, small], margin_px=(2.0, 2.0))
    assert (small.flag is not None) == part
    if part:
        assert small.flag.startswith("part of a larger object (rows 0-100, columns 0-100)")


def test_a_wreck_hull_encloses_its_interior():
    """Holes of the outline are filled: a piece inside a ring-shaped hull is part of it."""
    ring = np.zeros((40, 40), dtype=bool)
    ring[5:35, 5:35] = True
    ring[10:30, 10:30] = False
    big = Candidate(
        "port", (0, 40, 0, 40), ring, np.zeros_like(ring), (20.0, 7.0), {}, flag="too large"
    )
    inside = _small(20.0, 20.0)
    _flag_parts([big, inside])
    assert inside.flag is not None


def test_split_pieces_and_flagged_candidates_are_left_alone():
    big = _outcrop()
    big.sizes["split_from_group"] = 1.0
    small = _small(50.0, 5.0)
    other = _small(5.0, 60.0)
    other.flag = "shadow touches no data"
    _flag_parts([big, small, other])
    assert small.flag is None and other.flag == "shadow touches no data"

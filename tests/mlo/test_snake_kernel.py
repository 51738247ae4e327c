"""The compiled snake kernel gives the numpy kernel's results, bit for bit (issue 21)."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mlo.extract import (
    cooperating_snakes,
    extract,
    find_contacts,
    init_from_masks,
    shadow_rows,
)
from mlo.extract.snakes import KERNELS, _compiled


def _states_equal(a, b) -> bool:
    same = (a.r0, a.r1, a.sr0, a.sr1) == (b.r0, b.r1, b.sr0, b.sr1)
    return same and all(
        np.array_equal(getattr(a, k), getattr(b, k)) and getattr(a, k).dtype == getattr(b, k).dtype
        for k in ("h0", "h1", "s0", "s1")
    )


def _scene(rng: np.random.Generator):
    """A speckled snippet with a highlight-shadow pair, its masks, maybe holes of no data."""
    n_rows, n_cols = int(rng.integers(20, 170)), int(rng.integers(30, 120))
    img = rng.gamma(rng.uniform(0.5, 5.0), 1.0, (n_rows, n_cols))
    r0 = int(rng.integers(2, n_rows // 2))
    r1 = r0 + int(rng.integers(1, n_rows // 2))
    c, w, length = (
        int(rng.integers(2, n_cols // 2)),
        int(rng.integers(1, 6)),
        int(rng.integers(2, 20)),
    )
    img[r0:r1, c : c + w] *= rng.uniform(1.0, 8.0)
    img[max(r0 - 1, 0) : r1 + 2, c + w : c + w + length] *= rng.uniform(0.05, 0.9)
    if rng.random() < 0.3:
        img[rng.random(img.shape) < 0.05] = np.nan
    hm = np.zeros(img.shape, dtype=bool)
    sm = np.zeros(img.shape, dtype=bool)
    hm[r0:r1, c : c + w] = True
    sm[r0:r1, c + w : min(c + w + length, n_cols)] = True
    return img, hm, sm


@pytest.mark.parametrize("seed", range(4))
def test_compiled_descents_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(40):
        img, hm, sm = _scene(rng)
        state = init_from_masks(hm, sm, gap_px=int(rng.integers(1, 4)))
        if state is None:
            continue
        kw = {
            "gap_px": int(rng.integers(1, 4)),
            "smooth": float(rng.choice([0.0, 0.5, 1.3])),
            "max_iter": int(rng.choice([3, 40])),
            "shadow_pressure": float(rng.choice([0.0, 0.1, 2.0])),
            "highlight_support": bool(rng.random() < 0.7),
            "max_rows": int(rng.integers(3, img.shape[0])) if rng.random() < 0.5 else None,
            "grow_shift": int(rng.integers(0, 3)),
        }
        rows_kw = {
            "max_rows": int(rng.integers(1, img.shape[0])),
            "smooth": kw["smooth"],
            "shadow_pressure": kw["shadow_pressure"],
            "grow_shift": int(rng.integers(0, 3)),
            "taper": int(rng.integers(0, 3)),
            "shrink": bool(rng.random() < 0.8),
        }
        out = {}
        for kernel in KERNELS:
            st, info = cooperating_snakes(img, state, kernel=kernel, **kw)
            st2, info2 = shadow_rows(img, st, kernel=kernel, **rows_kw)
            out[kernel] = (st, info, st2, info2)
        (a, ia, b, ib), (c, ic, d, id_) = out["compiled"], out["numpy"]
        assert _states_equal(a, c)
        assert _states_equal(b, d)
        # Energies and region means too, to the last bit.
        assert repr(ia) == repr(ic)
        assert ib == id_
        checked += 1
    assert checked > 20


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 127, 128, 129, 255, 256, 1000, 4099])
def test_pairwise_sum_is_numpys(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        a = rng.standard_normal(n) * 10 ** rng.uniform(-3, 6, n)
        assert _compiled()._pairwise(a, 0, n) == a.sum()


def test_kernel_is_validated():
    img = np.ones((10, 10))
    hm = np.zeros((10, 10), dtype=bool)
    sm = hm.copy()
    hm[3:6, 2:4] = True
    sm[3:6, 4:7] = True
    state = init_from_masks(hm, sm, gap_px=1)
    with pytest.raises(ValueError, match=r"kernel must be one of \['compiled', 'numpy'\]"):
        cooperating_snakes(img, state, gap_px=1, kernel="fast")
    with pytest.raises(ValueError, match="kernel must be one of"):
        shadow_rows(img, state, max_rows=5, kernel="numba")


def _family_leg(seed: int, family: str):
    from mlo.io import open_leg
    from mlo.preprocess import preprocess
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = dataclasses.replace(
        survey_spec(seed=seed, legs=1, objects=6, family=family),
        line_length_m=40.0,
        object_area_m=(45.0, 12.0),
    )
    with tempfile.TemporaryDirectory() as tmp:
        survey = simulate_survey(spec, Path(tmp))
        return preprocess(open_leg(survey.paths[0])).load()


def _contact_record(c) -> tuple:
    return (
        c.contact_id,
        c.ping,
        c.ground_range_m,
        c.object_ground_range_m,
        c.false_alarm,
        repr(c.mine_log_lr),
        c.seabed,
        repr(c.seabed_complexity),
        c.highlight_mask.tobytes(),
        c.shadow_mask.tobytes(),
        c.highlight_contour.tobytes(),
        c.shadow_contour.tobytes(),
        repr(c.info),
    )


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "family"), [(5, "rock_outcrop"), (6, "rippled")])
def test_find_contacts_same_with_either_kernel(seed, family):
    gr = _family_leg(seed, family)
    runs = {k: find_contacts(gr, snake_kernel=k) for k in KERNELS}
    assert len(runs["compiled"]) > 5
    assert [_contact_record(c) for c in runs["compiled"]] == [
        _contact_record(c) for c in runs["numpy"]
    ]


def test_snake_kernel_is_validated_before_work():
    with pytest.raises(ValueError, match=r"snake_kernel must be one of \['compiled', 'numpy'\]"):
        extract(None, None, snake_kernel="fast")


def test_find_contacts_times_its_phases():
    from mlo.extract import EXTRACT_PHASES
    from tests.mlo.test_detect import make_gr_leg, make_scene

    rng = np.random.default_rng(3)
    port, _, _ = make_scene(rng, shape=(300, 300), objects=((100, 120),))
    stbd, _, _ = make_scene(rng, shape=(300, 300), objects=())
    leg = make_gr_leg(np.stack([port, stbd]), leg_id="T")
    contacts, det = find_contacts(leg, return_detections=True)
    assert contacts
    seconds = det.stats["extract_seconds"]
    assert tuple(seconds) == EXTRACT_PHASES
    assert all(v >= 0.0 for v in seconds.values())
    assert seconds["snakes"] > 0.0
    for key in ("seconds", "coverage_seconds", "candidates_seconds", "seabed_seconds"):
        assert det.stats[key] >= 0.0

"""Known answers of the Pareto front and the default's status (benchmarks/pareto.py)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.pareto import front_status, paired, pareto_front


def test_front_on_one_error_measure():
    t = [1.0, 2.0, 3.0, 2.5]
    e = [0.5, 0.3, 0.1, 0.35]  # the last is slower and worse than the second
    assert pareto_front(t, e).tolist() == [0, 1, 2]
    assert front_status(t, e, 1) == "on the front"
    assert front_status(t, e, 3).startswith("OFF the front: configuration 1 takes 80 %")
    # 3 % slower than a configuration with the same error: within 5 %
    assert front_status([1.0, 1.03], [0.2, 0.2], 1) == "within 5 % of the front"


def test_front_on_several_error_measures():
    t = [1.0, 0.8]
    # the faster configuration has less class error but more parameter error
    e = np.array([[0.40, 0.05], [0.38, 0.06]])
    assert pareto_front(t, e).tolist() == [1, 0]
    assert front_status(t, e, 0) == "on the front"
    assert front_status(t, e[:, 0], 0).startswith("OFF the front: configuration 1")
    # no worse on both: dominated
    e2 = np.array([[0.40, 0.06], [0.38, 0.05]])
    assert front_status(t, e2, 0).startswith("OFF the front: configuration 1 takes 80 %")


def test_paired_sign_test():
    ref = np.array([True] * 50 + [False] * 50)
    same = paired(ref, ref)
    assert (same["better"], same["worse"], same["p"]) == (0, 0, 1.0)
    # 10 views better, none worse: p = 2 / 2**10
    a = ref.copy()
    a[50:60] = True
    r = paired(a, ref)
    assert (r["better"], r["worse"]) == (10, 0)
    assert r["p"] == pytest.approx(2 / 2**10)
    # float scores: differences within 0.02 are ties
    iou = np.array([0.5, 0.6, 0.7])
    r = paired(iou + np.array([0.01, 0.05, -0.05]), iou)
    assert (r["better"], r["worse"]) == (1, 1)

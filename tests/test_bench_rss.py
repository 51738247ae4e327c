"""benchmarks._rss: a spawned worker's peak memory is its own, not its parent's.

Regression: the fuzz benchmark read ``ru_maxrss`` in its worker, which Linux keeps
across exec; near the end of the test suite the pytest process held 1 GB, and the
worker reported that as its own peak (CI: "worker peak RSS 1031 MB").
"""

from __future__ import annotations

import multiprocessing as mp
import sys

import numpy as np
import pytest

from benchmarks._rss import peak_rss_mb


def _child_peak(conn) -> None:
    from benchmarks._rss import peak_rss_mb

    conn.send(peak_rss_mb())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is Linux's")
def test_a_spawned_worker_reports_its_own_peak():
    ballast = np.ones(64 * 2**20)  # 512 MiB resident in this process
    assert peak_rss_mb() > 512
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_child_peak, args=(child,))
    proc.start()
    try:
        assert parent.poll(60)
        child_peak = parent.recv()
    finally:
        proc.join(10)
    del ballast
    # a bare interpreter that imported numpy: tens of MB, far below the parent's 512
    assert 5 < child_peak < 256

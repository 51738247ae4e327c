"""Quick modes of the Pareto and joint-fit benchmarks run end to end (`make bench` smoke)."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_pareto_quick_mode(tmp_path, monkeypatch, capsys):
    from benchmarks import pareto

    monkeypatch.setenv("MLO_BENCH_OUT", str(tmp_path))
    pareto.main(quick=True)
    out = capsys.readouterr().out
    for title in ("A. classification", "B. extraction", "C. detection", "D. skips"):
        assert title in out
    assert "default configuration: A " in out
    # the lossless skips change nothing
    assert "largest mass difference 0.0e+00" in out
    assert "same contacts on every leg: True" in out
    assert (tmp_path / "pareto.png").stat().st_size > 10_000


@pytest.mark.slow
def test_joint_benchmark_quick_mode(capsys):
    """The joint-fit benchmark runs end to end; 'views only' fits nothing, the others do."""
    from benchmarks import joint

    joint.main(quick=True)
    out = capsys.readouterr().out
    assert "views only" in out and "cylinder" in out and "default" in out
    fitted = next(line for line in out.splitlines() if "targets jointly fitted" in line)
    counts = [int(v) for v in fitted.split()[-3:]]
    assert counts[0] == 0 and counts[1] == counts[2] > 0
    assert "default against views only: mines" in out

"""The Pareto benchmark's quick mode runs end to end (the CI smoke test of ``make bench``)."""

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

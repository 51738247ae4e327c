"""mlo.atomic: whole files or none, readable by others under the usual umask."""

from __future__ import annotations

import os
import stat

import pytest

from mlo.atomic import atomic_path, atomic_write


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_an_atomic_file_gets_the_modes_open_gives(tmp_path, umask_022):
    with atomic_write(tmp_path / "a.bin") as f:
        f.write(b"x")
    plain = tmp_path / "plain"
    plain.write_bytes(b"x")
    assert stat.S_IMODE((tmp_path / "a.bin").stat().st_mode) == 0o644
    assert stat.S_IMODE(plain.stat().st_mode) == 0o644


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(path, "w") as f:
        f.write("half")
        raise RuntimeError
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "b.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with pytest.raises(ValueError, match="mode must be one of"), atomic_write(path, "a"):
        pass


def test_outputs_of_every_writer_are_world_readable(tmp_path, umask_022):
    """mlo simulate's legs and truth, the cache: 0600 from mkstemp before 0.5.0."""
    import dataclasses

    from mlo.sim.simulate import simulate_survey, survey_spec
    from pipeline.cache import StageCache

    spec = dataclasses.replace(survey_spec(seed=1, legs=1, objects=1), line_length_m=20.0)
    result = simulate_survey(spec, tmp_path / "sim")
    cache_entry = StageCache(tmp_path / "cache").store("contacts", "k", {"a": 1})
    for path in [*result.paths, result.truth_path, cache_entry]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path

"""pipeline.cache: file keys, entries, and what a re-run reuses after each kind of change."""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess

import numpy as np
import pandas as pd
import pytest

import pipeline.cache as cache_module
from mlo.contact import ClassFit
from pipeline.cache import (
    CACHE_FORMAT,
    SAMPLE_BYTES,
    CacheCodecError,
    StageCache,
    decode,
    encode,
    file_key,
)
from pipeline.config import PipelineConfig
from pipeline.graph import run_survey
from tests.pipeline import _fake_stages as fk

# ----------------------------------------------------------------------------- file keys


def test_file_key_is_content_not_name_or_time(tmp_path):
    a = tmp_path / "a.xtf"
    a.write_bytes(b"x" * 1000)
    b = tmp_path / "b.xtf"
    b.write_bytes(b"x" * 1000)
    os.utime(b, (0, 0))
    assert file_key(a) == file_key(b)
    assert file_key(a, mode="full") == file_key(b, mode="full")
    assert file_key(a) != file_key(a, mode="full")  # the mode is part of the key
    b.write_bytes(b"x" * 999 + b"y")
    assert file_key(a) != file_key(b)
    with pytest.raises(ValueError, match="'sampled', 'full'"):
        file_key(a, mode="quick")


@pytest.fixture(scope="module")
def big_file(tmp_path_factory):
    """A 40 MiB file: large enough to be sampled rather than read whole."""
    path = tmp_path_factory.mktemp("big") / "big.xtf"
    with path.open("wb") as fh:
        fh.write(os.urandom(40 * SAMPLE_BYTES))
    return path


def _flip(path, offset):
    with path.open("r+b") as fh:
        fh.seek(offset)
        byte = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([byte[0] ^ 0xFF]))


def test_sampled_key_sees_the_ends_and_the_size(tmp_path, big_file):
    path = tmp_path / "f.xtf"
    path.write_bytes(big_file.read_bytes())
    base_sampled, base_full = file_key(path), file_key(path, mode="full")
    for offset in (0, path.stat().st_size - 1):  # first and last byte are always sampled
        _flip(path, offset)
        assert file_key(path) != base_sampled
        _flip(path, offset)
    assert file_key(path) == base_sampled
    with path.open("ab") as fh:
        fh.write(b"\0")
    assert file_key(path) != base_sampled
    # the documented limitation: a same-size edit between the samples is seen only by "full"
    path.write_bytes(big_file.read_bytes())
    gap = SAMPLE_BYTES + (path.stat().st_size - SAMPLE_BYTES) // 15 // 2
    _flip(path, gap)
    assert file_key(path) == base_sampled
    assert file_key(path, mode="full") != base_full


# ----------------------------------------------------------------------------- entries


def test_store_and_load(tmp_path):
    cache = StageCache(tmp_path / "c")
    key = StageCache.key("leg", "ab" * 32, "0123456789abcdef")
    assert not cache.has("contacts", key) and cache.load("contacts", key) is None
    cache.store("contacts", key, {"contacts": [1, 2]})
    assert cache.has("contacts", key)
    assert cache.load("contacts", key) == {"contacts": [1, 2]}
    assert cache.load("classify", key) is None  # another stage
    assert [p.name for p in (tmp_path / "c").iterdir()] == [f"contacts-{key}.npz"]  # no temp
    assert cache.clear() == 1 and not cache.has("contacts", key)


def test_an_unreadable_entry_is_a_miss_and_is_removed(tmp_path):
    cache = StageCache(tmp_path)
    key = StageCache.key("leg", "cd" * 32, "0123456789abcdef")
    path = cache.path("contacts", key)
    path.write_bytes(b"PK\x03\x04truncated")
    assert cache.load("contacts", key) is None
    assert not path.exists()


def test_an_entry_of_an_older_release_is_a_miss_when_planning(tmp_path, monkeypatch):
    """0.4.2 planned 'reuse' from the file's existence, then failed the leg on load, run
    after run ('run again to recompute it' did not help)."""
    cache = StageCache(tmp_path)
    key = StageCache.key("leg", "cd" * 32, "0123456789abcdef")
    monkeypatch.setattr(cache_module, "CACHE_FORMAT", CACHE_FORMAT - 1)
    cache.store("contacts", key, 1)
    monkeypatch.undo()
    assert cache.path("contacts", key).exists()
    assert not cache.has("contacts", key)  # a miss ...
    assert not cache.path("contacts", key).exists()  # ... removed, replaced when stored
    assert cache.load("contacts", key) is None


def test_a_stale_entry_is_recomputed_in_a_run(first_run, monkeypatch):
    paths, out = first_run
    monkeypatch.setattr(cache_module, "CACHE_FORMAT", CACHE_FORMAT + 1)  # a newer release
    summary, calls = _run(paths, out)
    assert summary.n_failed == 0 and calls["find_contacts"] == 3
    summary, calls = _run(paths, out)
    assert summary.n_failed == 0 and calls == {}  # and cached again in the new format


def test_a_disabled_cache_stores_nothing(tmp_path):
    cache = StageCache(tmp_path / "c", enabled=False)
    assert cache.store("contacts", "k", 1) is None
    assert cache.load("contacts", "k") is None
    assert not (tmp_path / "c").exists()


# ----------------------------------------------------------------------------- re-runs


def _run(paths, out, config=None, **kw):
    """A run with the stand-in stages, counting their calls (the imagery mosaic, which
    reads the legs again when it is not up to date, is off: tests/pipeline/test_mosaic.py)."""
    fk.CALLS.clear()
    config = (PipelineConfig() if config is None else config).replace(report={"mosaic": False})
    summary = run_survey(paths, out, config, stages=fk.FAKE_LEG_STAGES, **kw)
    return summary, dict(fk.CALLS)


def _reused(summary):
    return {leg["leg_id"]: leg["reused"] for leg in summary.legs}


@pytest.fixture
def first_run(tmp_path):
    paths = fk.survey(tmp_path)
    out = tmp_path / "out"
    summary, calls = _run(paths, out)
    assert calls["find_contacts"] == 3 and calls["classify"] == 9
    assert all(not r for r in _reused(summary).values())
    return paths, out


def test_the_same_run_again_reuses_everything(first_run):
    paths, out = first_run
    before = pd.read_csv(out / "contacts.csv")
    summary, calls = _run(paths, out)
    assert calls == {}, [leg["warnings"] for leg in summary.legs]  # not even opened
    assert set(map(tuple, _reused(summary).values())) == {("classify", "georef")}
    assert summary.skipped["leg stages reused from cache (classify)"] == 3
    assert "reused from cache: leg_00 (classify, georef)" in summary.format()
    pd.testing.assert_frame_equal(pd.read_csv(out / "contacts.csv"), before)
    assert summary.n_targets == 4


def test_a_classification_change_reuses_the_detections(first_run):
    paths, out = first_run
    config = PipelineConfig().replace(evidence={"clutter_threshold": 0.25})
    summary, calls = _run(paths, out, config)
    assert "find_contacts" not in calls and "open" not in calls and "preprocess" not in calls
    assert calls["classify"] == 9
    assert set(map(tuple, _reused(summary).values())) == {("contacts", "georef")}
    contacts = pd.read_csv(out / "contacts.csv")
    assert len(contacts) == 12
    # and then that configuration is cached too
    summary, calls = _run(paths, out, config)
    assert calls == {}


def test_a_preprocessing_change_reruns_every_stage(first_run):
    paths, out = first_run
    config = PipelineConfig().replace(preprocess={"pixel_size_m": 0.3})
    summary, calls = _run(paths, out, config)
    assert calls["open"] == 3 and calls["find_contacts"] == 3 and calls["classify"] == 9
    assert calls["georeference"] == 3
    assert all(not r for r in _reused(summary).values())


def test_a_georeferencing_change_reruns_only_georeferencing(first_run):
    paths, out = first_run
    config = PipelineConfig().replace(geo={"layback_m": 4.0})
    summary, calls = _run(paths, out, config)
    assert calls == {"open": 3, "georeference": 3}  # opened for its navigation only
    assert set(map(tuple, _reused(summary).values())) == {("classify",)}


def test_a_fusion_change_reruns_no_leg_stage(first_run):
    paths, out = first_run
    config = PipelineConfig().replace(fuse={"rule": "yager"}, associate={"gate_m": 3.0})
    summary, calls = _run(paths, out, config)
    assert calls == {}
    assert summary.provenance["config"]["fuse"]["rule"] == "yager"


def test_spreading_the_work_differently_reuses_the_cache(first_run):
    paths, out = first_run
    _, calls = _run(paths, out, PipelineConfig().replace(classify={"batches_per_leg": 1}))
    assert calls == {}


def test_a_changed_file_reruns_only_its_leg(first_run):
    paths, out = first_run
    fk.write_leg(paths[1], [[0.0, 0.0, "cylinder"]])
    summary, calls = _run(paths, out)
    assert calls["find_contacts"] == 1
    assert _reused(summary)["leg_01"] == []
    assert _reused(summary)["leg_00"] == ["classify", "georef"]
    assert summary.n_contacts == 9


def test_a_failed_leg_is_not_cached(tmp_path):
    paths = fk.survey(tmp_path, n_legs=1)
    bad = fk.write_leg(tmp_path / "legs" / "bad.xtf", [], fail="find_contacts")
    _run([*paths, bad], tmp_path / "out")
    summary, calls = _run([*paths, bad], tmp_path / "out")
    assert calls == {"open": 1, "preprocess": 1, "find_contacts": 1}  # tried again
    assert summary.n_failed == 1


def test_disabled_cache_and_explicit_cache_dir(tmp_path):
    paths = fk.survey(tmp_path, n_legs=1)
    off = PipelineConfig().replace(cache={"enabled": False})
    _run(paths, tmp_path / "a", off)
    _, calls = _run(paths, tmp_path / "a", off)
    assert calls["find_contacts"] == 1
    assert not (tmp_path / "a" / ".cache").exists()
    _run(paths, tmp_path / "b", cache_dir=tmp_path / "shared-cache")
    _, calls = _run(paths, tmp_path / "c", cache_dir=tmp_path / "shared-cache")
    assert calls == {}  # another output folder, same cache
    assert not (tmp_path / "b" / ".cache").exists()


def test_a_cache_entry_removed_after_planning_is_recomputed(first_run, monkeypatch):
    """The plan said 'cached'; if the entry vanishes before the task reads it, the leg
    is computed again from what is left (here the detections) and says so."""
    paths, out = first_run
    from pipeline import graph

    real_load = graph._task_load

    def load_after_removal(state, config, stages, cache, stage, keys):
        cache.path(stage, keys[stage]).unlink()
        return real_load(state, config, stages, cache, stage, keys)

    monkeypatch.setattr(graph, "_task_load", load_after_removal)
    summary, calls = _run(paths, out)
    assert summary.n_failed == 0 and calls == {"classify": 9}
    for leg in summary.legs:
        (note,) = [w for w in leg["warnings"] if "could not be loaded" in w]
        assert "classify-" in note and "no such entry" in note and "recomputed" in note
    monkeypatch.undo()
    summary, calls = _run(paths, out)  # stored again: the next run reuses it, with no note
    assert summary.n_failed == 0 and calls == {}
    assert not any("could not be loaded" in w for leg in summary.legs for w in leg["warnings"])


def test_an_unreadable_entry_after_planning_is_recomputed_from_the_file(first_run, monkeypatch):
    """Both entries of a leg spoiled between planning and loading: the leg is read again."""
    paths, out = first_run
    from pipeline import graph

    real_load = graph._task_load

    def load_after_spoiling(state, config, stages, cache, stage, keys):
        for name in ("classify", "contacts"):
            cache.path(name, keys[name]).write_bytes(b"not an entry")
        return real_load(state, config, stages, cache, stage, keys)

    monkeypatch.setattr(graph, "_task_load", load_after_spoiling)
    before = pd.read_csv(out / "targets.csv")
    summary, calls = _run(paths, out)
    assert summary.n_failed == 0
    assert calls["find_contacts"] == 3 and calls["classify"] == 9
    for leg in summary.legs:
        assert any("unreadable, removed" in w for w in leg["warnings"])
    pd.testing.assert_frame_equal(pd.read_csv(out / "targets.csv"), before)


# ----------------------------------------------------------------------------- data, never code


class _Payload:
    """Writes a marker file when unpickled."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (subprocess.call, (["touch", self.marker],))


def test_a_planted_pickle_runs_no_code(first_run, tmp_path):
    """0.4.2 loaded cache entries with pickle: a planted one ran code on the next run."""
    paths, out = first_run
    marker = tmp_path / "pwned"
    entries = sorted((out / ".cache").glob("*.npz"))
    assert entries
    for entry in entries:  # every entry a pickle, or an npz of a pickled object array
        if entry.name.startswith("contacts"):
            entry.write_bytes(pickle.dumps(_Payload(marker)))
        else:
            with entry.open("wb") as fh:
                np.savez(fh, header=np.array([_Payload(marker)], dtype=object))
    summary, calls = _run(paths, out)
    assert not marker.exists()
    assert summary.n_failed == 0 and calls["find_contacts"] == 3  # misses, recomputed
    assert {leg["reused"] == [] for leg in summary.legs} == {True}


def test_the_codec_refuses_types_outside_the_project(tmp_path):
    tree, arrays = encode({"fit": ClassFit(0.1, {"radius_m": 0.3}, 1.0, 1.0, 1.0, 1.0)})
    tree["fit"]["type"] = "subprocess:Popen"
    with pytest.raises(CacheCodecError, match="only dataclasses"):
        decode(tree, arrays)
    tree["fit"]["type"] = "pipeline.graph:run_survey"
    with pytest.raises(CacheCodecError, match="not a dataclass"):
        decode(tree, arrays)
    with pytest.raises(CacheCodecError, match="cannot be cached"):
        encode({"x": object()})
    with pytest.raises(CacheCodecError, match="Python objects"):
        encode(np.array([1, "a"], dtype=object))
    # a value that cannot be cached is simply not stored
    assert StageCache(tmp_path).store("contacts", "k", {1, 2}) is None


def test_the_codec_keeps_types_and_values():
    fit = ClassFit(float("inf"), {"radius_m": 0.3}, 1.0, 0.5, np.float64(0.25), 0.0, 3, None)
    value = {
        "fits": {"cone": fit},
        "tuple": (1, 2.5, "x", None, True),
        "nan": float("nan"),
        "keys": {1: "one", (2, 3): "pair", "$": "dollar"},
        "scalars": [np.float64(1.5), np.int64(-3), np.bool_(True), np.float32(2.0)],
        "arrays": [np.arange(6, dtype=np.float32).reshape(2, 3), np.zeros((0, 2)), np.eye(2) > 0],
    }
    back = decode(*encode(value))
    assert back["fits"]["cone"] == fit and dataclasses.is_dataclass(back["fits"]["cone"])
    assert back["tuple"] == value["tuple"] and type(back["tuple"]) is tuple
    assert np.isnan(back["nan"])
    assert back["keys"] == value["keys"]
    for a, b in zip(back["scalars"], value["scalars"], strict=True):
        assert type(a) is type(b) and a == b
    for a, b in zip(back["arrays"], value["arrays"], strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


def test_an_unreadable_entry_at_planning_is_reported_once(first_run):
    paths, out = first_run
    spoiled = sorted((out / ".cache").glob("classify-*.npz"))[0]
    spoiled.write_bytes(b"not an entry")
    summary, calls = _run(paths, out)
    assert calls == {"classify": 3}  # that leg only, from its detections
    notes = [w for leg in summary.legs for w in leg["warnings"]]
    assert len(notes) == 1 and spoiled.name in notes[0] and "unreadable, removed" in notes[0]
    summary, calls = _run(paths, out)
    assert calls == {} and not [w for leg in summary.legs for w in leg["warnings"]]

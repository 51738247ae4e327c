"""Fuzzed XTF files (truncated, bit-flipped, header-mangled) among good legs.

Fuzzed copies (fixed seed) of the real Scotsman leg and of a small simulated leg:
``open_xtf`` either opens them (a valid Leg with finite intensity) or raises an
:class:`~mlo.errors.MLOError` naming the file, within a time limit, in a worker
process (:class:`benchmarks.fuzz.Runner`); and ``mlo run`` over all of them in one
batch with two good legs reports every bad file in the summary by name while the
good legs still give their targets. Plausible-looking but wrong headers on every
ping (:data:`benchmarks.fuzz.HEADER_CASES`: slant ranges of 10 km to 1e7 m, duplicated
or whole-second times, no altitude, ...) each give a clear error or a repair warning
through preprocessing and detection, in bounded memory. ``python -m benchmarks fuzz``
tries many more.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from benchmarks.fuzz import (
    HEADER_CASES,
    MUTATIONS,
    Runner,
    mutate,
    open_and_read,
    packet_offsets,
    run_header_cases,
)
from pipeline.cli import main
from tests.conftest import small_survey_spec

TIME_LIMIT_S = 20.0


@pytest.fixture(scope="module")
def good_legs(tmp_path_factory):
    """Two short simulated legs over three objects, written as XTF."""
    from mlo.sim.simulate import simulate_survey

    spec = small_survey_spec()
    folder = tmp_path_factory.mktemp("good")
    result = simulate_survey(spec, folder)
    return folder, result


def _fuzzed(folder, sources, rng, per_source):
    paths = []
    for name, data in sources.items():
        for i in range(per_source):
            kind = MUTATIONS[i % len(MUTATIONS)]
            path = folder / f"fz_{name}_{i}_{kind}.xtf"
            path.write_bytes(mutate(data, kind, rng))
            paths.append(path)
    return paths


def test_mutations_change_the_file():
    rng = np.random.default_rng(0)
    data = bytes(range(256)) * 20
    for kind in ("truncate", "bitflip"):
        for _ in range(20):
            out = mutate(data, kind, rng)
            assert out != data
            assert len(out) < len(data) if kind == "truncate" else len(out) == len(data)
    out = mutate(data, "header", rng)
    assert len(out) == len(data)
    with pytest.raises(ValueError, match="truncate"):
        mutate(data, "shuffle", rng)


def test_packet_offsets_of_a_real_leg(good_legs):
    data = (good_legs[0] / "leg_00.xtf").read_bytes()
    offsets = packet_offsets(data)
    assert offsets.size > 10 and offsets[0] == 1024
    assert all(data[o : o + 2] == b"\xce\xfa" for o in offsets[:20])


def test_open_xtf_never_crashes_or_hangs_on_fuzzed_files(good_legs, scotsman_xtf, tmp_path):
    shutil.copy(scotsman_xtf, tmp_path / "scotsman.xtf")  # never touch ../shared
    sources = {
        "scotsman": (tmp_path / "scotsman.xtf").read_bytes(),
        "sim": (good_legs[0] / "leg_00.xtf").read_bytes(),
    }
    paths = _fuzzed(tmp_path, sources, np.random.default_rng(7), per_source=12)
    runner = Runner(timeout_s=TIME_LIMIT_S)
    statuses = []
    try:
        for path in paths:
            status, kind, message, seconds = runner.run(path)
            statuses.append(status)
            assert status in ("ok", "error"), f"{path.name}: {status} {kind}: {message}"
            assert seconds < TIME_LIMIT_S
            if status == "error":
                assert path.name in message, message  # the error names the file
    finally:
        runner.close()
    # every truncated file is refused (a cut never lands exactly on a packet end here)
    truncated = [s for p, s in zip(paths, statuses, strict=True) if "truncate" in p.name]
    assert truncated and all(s == "error" for s in truncated)


def test_open_and_read_in_process_matches(good_legs, tmp_path):
    """The in-process check used by the worker: good file ok, truncated file an error."""
    good = good_legs[0] / "leg_00.xtf"
    assert open_and_read(str(good)) == ("ok", "", "")
    bad = tmp_path / "cut.xtf"
    bad.write_bytes(good.read_bytes()[:5000])
    status, kind, message = open_and_read(str(bad))
    assert status == "error" and kind == "XTFFormatError" and "cut.xtf" in message


def test_mlo_run_with_fuzzed_files_among_good_legs(good_legs, scotsman_xtf, tmp_path):
    folder, _ = good_legs
    legs = tmp_path / "legs"
    shutil.copytree(folder, legs)
    good_ids = {"leg_00", "leg_01"}
    rng = np.random.default_rng(11)
    sim = (legs / "leg_00.xtf").read_bytes()
    real = scotsman_xtf.read_bytes()
    bad = {}
    # simulated leg: one of each mutation; real leg: cut inside its first packets
    # (a whole fuzzed Scotsman leg that still opens would only make the test slow)
    for i, kind in enumerate(MUTATIONS):
        bad[f"fz_sim_{kind}_{i}"] = mutate(sim, kind, rng)
    cut = np.random.default_rng(3).integers(100, 8192, size=2)
    for i, n in enumerate(cut.tolist()):
        bad[f"fz_scotsman_cut_{i}"] = real[:n]
    bad["fz_empty"] = b""
    bad["fz_text"] = b"not an xtf file\n" * 64
    for name, data in bad.items():
        (legs / f"{name}.xtf").write_bytes(data)
    expected = {name: open_and_read(str(legs / f"{name}.xtf"))[0] for name in bad}
    assert all(s in ("ok", "error") for s in expected.values()), expected
    should_fail = {n for n, s in expected.items() if s == "error"}
    assert {"fz_empty", "fz_text", "fz_scotsman_cut_0", "fz_scotsman_cut_1"} <= should_fail

    out = tmp_path / "out"
    code = main(["run", str(legs), "--out", str(out), "--scheduler", "threads", "--no-progress"])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 1  # completed, some legs failed
    assert summary["n_legs"] == len(bad) + 2
    failed = {f["leg_id"]: f for f in summary["failures"]}
    assert should_fail <= set(failed)
    for leg_id, failure in failed.items():
        assert leg_id in bad  # never a good leg
        assert f"{leg_id}.xtf" in failure["message"]  # names the file
        assert failure["type"].endswith("Error") and "traceback" not in failure
    status = {leg["leg_id"]: leg["status"] for leg in summary["legs"]}
    assert all(status[g] == "ok" for g in good_ids)
    contacts = pd.read_csv(out / "contacts.csv")
    targets = pd.read_csv(out / "targets.csv")
    assert summary["n_targets"] > 0 and len(targets) == summary["n_targets"]
    assert good_ids <= set(contacts["leg"].astype(str))


def test_a_file_cut_at_a_packet_boundary_runs(good_legs, tmp_path):
    """A valid XTF file of 12 pings (shorter than the detection halo) is processed.

    Regression: ``detect`` used to hand dask a halo deeper than the leg and the run
    reported dask's ValueError instead of the leg's result.
    """
    folder, _ = good_legs
    data = (folder / "leg_00.xtf").read_bytes()
    offsets = packet_offsets(data)
    legs = tmp_path / "legs"
    legs.mkdir()
    shutil.copy(folder / "leg_01.xtf", legs / "leg_01.xtf")
    (legs / "short.xtf").write_bytes(data[: offsets[12]])  # a valid XTF file of 12 pings
    assert open_and_read(str(legs / "short.xtf"))[0] == "ok"
    out = tmp_path / "out"
    main(["run", str(legs), "--out", str(out), "--scheduler", "threads", "--no-progress"])
    summary = json.loads((out / "summary.json").read_text())
    status = {leg["leg_id"]: leg["status"] for leg in summary["legs"]}
    assert status == {"leg_01": "ok", "short": "ok"}, summary["failures"]
    short = next(leg for leg in summary["legs"] if leg["leg_id"] == "short")
    assert short["n_pings"] == 12


def test_plausible_but_wrong_headers_give_an_error_or_a_warning(good_legs, scotsman_xtf, tmp_path):
    """Regression: a 10 km SlantRange (TimeDelay keeping 30 m of samples) asked for 5 GB."""
    shutil.copy(scotsman_xtf, tmp_path / "scotsman.xtf")  # never touch ../shared
    sources = {
        "scotsman": (tmp_path / "scotsman.xtf").read_bytes(),
        "sim": (good_legs[0] / "leg_00.xtf").read_bytes(),
    }
    runner = Runner(timeout_s=3 * TIME_LIMIT_S)
    try:
        rows = run_header_cases(sources, tmp_path, runner)
    finally:
        runner.close()
    assert len(rows) == 2 * len(HEADER_CASES)
    for src, case, expected, status, message, peak_mb, good in rows:
        assert good, f"{src} {case}: wanted {expected}, got {status}: {message}"
        assert peak_mb < 1024, f"{src} {case}: worker peak RSS {peak_mb:.0f} MB"
        if status == "warning":
            assert "contacts" in message  # preprocessed and searched too

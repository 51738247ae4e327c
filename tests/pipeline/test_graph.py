"""pipeline.graph with stand-in stages: laziness, results, failures per leg, schedulers.

The stand-ins (tests/pipeline/_fake_stages.py) replace the sonar processing so
that the orchestration is tested on its own; the real stages are exercised by
tests/pipeline/test_cli_run.py.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import dask
import numpy as np
import pandas as pd
import pytest

from mlo.errors import MLOError
from pipeline.config import PipelineConfig
from pipeline.graph import STAGES, build_graph, expand_inputs, run_survey, stage_functions
from tests.pipeline import _fake_stages as fk

# Workers of a distributed cluster import the stand-ins by name (the tests
# package is importable from the project root, the workers' working directory).


def _no_cache():
    return PipelineConfig().replace(cache={"enabled": False})


def _check_three_objects(summary, out, n_legs=3, n_failed=0):
    assert summary.n_failed == n_failed
    assert summary.n_contacts == 4 * n_legs
    # three objects and one seen only as false alarms, which is a clutter target
    assert summary.n_targets == 4
    t = pd.read_csv(out / "targets.csv")
    assert sorted(t["decision"]) == ["clutter", "clutter", "cylinder", "sphere"]
    assert (t["n_views"] == n_legs).all()
    for legs in t["legs"]:
        assert sorted(legs.split(";")) == [f"leg_{i:02d}" for i in range(n_legs)]


def test_the_graph_is_lazy_and_computes_once(tmp_path):
    paths = fk.survey(tmp_path)
    fk.CALLS.clear()
    graph = build_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert sum(fk.CALLS.values()) == 0  # building runs nothing
    outcome = dask.compute(graph, scheduler="synchronous")[0]
    assert fk.CALLS["open"] == 3 and fk.CALLS["find_contacts"] == 3
    assert fk.CALLS["classify"] == 9  # false alarms are not classified
    assert len(outcome.targets) == 4
    assert outcome.crs == "EPSG:32630"


def test_run_survey_threads(tmp_path):
    paths = fk.survey(tmp_path)
    summary = run_survey(paths, tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    _check_three_objects(summary, tmp_path / "out")
    assert summary.skipped["false alarms not classified"] == 3
    assert summary.skipped["empty tiles (prescreen)"] == 9
    assert summary.skipped["class searches skipped (cheap factors zero)"] == 21  # 2 + 2 + 3 per leg
    assert {"open", "find_contacts", "classify", "georeference", "associate", "fuse"} <= set(
        summary.stage_seconds
    )
    assert summary.provenance["scheduler"] == "local threads"
    assert summary.provenance["config"]["fuse"]["rule"] == "dempster"


def test_false_alarms_as_evidence_or_dropped(tmp_path):
    paths = fk.survey(tmp_path)
    # "none": no per-view discounting, so the three supports combine as they are
    config = _no_cache().replace(fuse={"false_alarm_weight": 0.5, "discounting": "none"})
    run_survey(paths, tmp_path / "a", config, stages=fk.FAKE_LEG_STAGES)
    t = pd.read_csv(tmp_path / "a" / "targets.csv")
    flagged = t[t["contact_ids"].str.contains("s0003")].iloc[0]
    assert flagged["decision"] == "clutter" and flagged["n_views"] == 3
    assert flagged["bel_clutter"] == pytest.approx(1 - 0.5**3)  # three simple supports
    c = pd.read_csv(tmp_path / "a" / "contacts.csv")
    fa = c[c["false_alarm"].notna()]
    assert fa["bel_clutter"].isna().all()  # no mass of their own: evidence only in fusion
    assert fa["target_id"].notna().all()
    dropped = _no_cache().replace(fuse={"false_alarms": "drop"})
    summary = run_survey(paths, tmp_path / "b", dropped, stages=fk.FAKE_LEG_STAGES)
    assert summary.n_targets == 3
    c = pd.read_csv(tmp_path / "b" / "contacts.csv")
    assert c[c["false_alarm"].notna()]["bel_clutter"].isna().all()
    assert c[c["false_alarm"].notna()]["target_id"].isna().all()


def test_classification_batches_do_not_change_the_result(tmp_path):
    paths = fk.survey(tmp_path)
    outs = []
    for n in (1, 3, 7):
        config = _no_cache().replace(classify={"batches_per_leg": n})
        out = tmp_path / f"out{n}"
        run_survey(paths, out, config, stages=fk.FAKE_LEG_STAGES)
        outs.append(pd.read_csv(out / "contacts.csv"))
    pd.testing.assert_frame_equal(outs[0], outs[1])
    pd.testing.assert_frame_equal(outs[0], outs[2])


def test_stage_parameters_reach_the_stage(tmp_path):
    paths = fk.survey(tmp_path, n_legs=1)
    config = _no_cache().replace(evidence={"clutter_threshold": 0.3}, classify={"max_steps": 5})
    outcome = dask.compute(build_graph(paths, config, stages=fk.FAKE_LEG_STAGES), scheduler="sync")[
        0
    ]
    kw = outcome.contacts[0].info["kw"]
    assert kw["clutter_threshold"] == 0.3 and kw["max_steps"] == 5
    assert "batches_per_leg" not in kw  # pipeline-only fields stay out


@pytest.mark.parametrize(
    ("fail", "stage", "kind"),
    [
        ("open", "open", "SonarDataError"),
        ("find_contacts", "find_contacts", "SonarDataError"),
        ("crash", "find_contacts", "ZeroDivisionError"),
    ],
)
def test_a_failing_leg_is_reported_and_the_others_complete(tmp_path, fail, stage, kind):
    paths = fk.survey(tmp_path)
    bad = fk.write_leg(tmp_path / "legs" / "leg_zz.xtf", [[0, 0, "cylinder"]], fail=fail)
    summary = run_survey([*paths, bad], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    _check_three_objects(summary, tmp_path / "out", n_failed=1)
    assert summary.n_legs == 4
    (failure,) = summary.failures
    assert failure["leg_id"] == "leg_zz" and failure["stage"] == stage and failure["type"] == kind
    if kind == "SonarDataError":
        assert str(bad) in failure["message"]  # the error names the file
        assert "traceback" not in failure
    else:
        assert "ZeroDivisionError" in failure["traceback"]  # unexpected: keep where it happened
    statuses = {leg["leg_id"]: leg["status"] for leg in summary.legs}
    assert statuses == {"leg_00": "ok", "leg_01": "ok", "leg_02": "ok", "leg_zz": "failed"}


def test_a_contact_the_classifier_refuses_costs_only_that_contact(tmp_path):
    paths = fk.survey(tmp_path)
    odd = fk.write_leg(tmp_path / "legs" / "leg_zz.xtf", [[0, 0, "cylinder"], [5, 5, "raise"]])
    summary = run_survey([*paths, odd], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 0
    assert summary.skipped["contacts not classified (classifier error)"] == 1
    t = pd.read_csv(tmp_path / "out" / "targets.csv")
    cyl = t[t["decision"] == "cylinder"].iloc[0]
    assert cyl["n_views"] == 4  # the good contact of leg_zz was fused
    c = pd.read_csv(tmp_path / "out" / "contacts.csv", keep_default_na=False, na_values=[""])
    bad = c[c["contact_id"] == "leg_zz-s0001"].iloc[0]
    assert bad["error"] == "ValueError: classifier failed"
    assert pd.isna(bad["target_id"]) and pd.isna(bad["bel_cylinder"])


def test_bad_classifier_parameters_fail_the_leg(tmp_path):
    paths = fk.survey(tmp_path)
    bad = fk.write_leg(tmp_path / "legs" / "leg_zz.xtf", [[5, 5, "bad_config"]])
    summary = run_survey([*paths, bad], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    _check_three_objects(summary, tmp_path / "out", n_failed=1)
    (failure,) = summary.failures
    assert failure["stage"] == "classify" and failure["type"] == "ConfigError"


def test_a_corrupt_file_among_good_ones(tmp_path):
    paths = fk.survey(tmp_path)
    corrupt = tmp_path / "legs" / "corrupt.xtf"
    corrupt.write_bytes(os.urandom(4096))
    summary = run_survey(
        [tmp_path / "legs"], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES
    )
    assert len(paths) == 3 and summary.n_legs == 4
    _check_three_objects(summary, tmp_path / "out", n_failed=1)
    (failure,) = summary.failures
    assert failure["type"] == "XTFFormatError" and str(corrupt) in failure["message"]


def test_every_leg_failing_still_writes_outputs(tmp_path):
    legs = [fk.write_leg(tmp_path / f"l{i}.xtf", [], fail="open") for i in range(2)]
    summary = run_survey(legs, tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 2 and summary.n_targets == 0
    assert (tmp_path / "out" / "summary.json").exists()


def test_legs_with_no_contacts_are_counted(tmp_path):
    paths = fk.survey(tmp_path, n_legs=2)
    empty = fk.write_leg(tmp_path / "legs" / "empty.xtf", [])
    summary = run_survey([*paths, empty], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 0
    assert summary.skipped["legs with no contacts"] == 1


def test_expand_inputs(tmp_path):
    a = fk.write_leg(tmp_path / "a.XTF", [])
    sub = tmp_path / "sub"
    sub.mkdir()
    b = fk.write_leg(sub / "b.xtf", [])
    (sub / "notes.txt").write_text("not a leg")
    assert expand_inputs([tmp_path]) == [a.resolve(), b.resolve()]
    assert expand_inputs([b, sub]) == [b.resolve()]  # duplicates dropped
    with pytest.raises(MLOError, match="no such file"):
        expand_inputs([tmp_path / "absent.xtf"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(MLOError, match=r"holds no \.xtf"):
        expand_inputs([empty])


def test_legs_are_found_and_opened_by_the_reader_table(tmp_path, monkeypatch):
    import mlo.io.registry as registry

    calls = []

    def open_jsf(path, **kw):
        calls.append((path, kw))
        return "a leg"

    jsf = registry.Reader(name="jsf", suffixes=(".jsf",), open=open_jsf, description="test")
    monkeypatch.setattr(registry, "READERS", {**registry.READERS, "jsf": jsf})
    a = fk.write_leg(tmp_path / "a.xtf", [])
    b = tmp_path / "b.JSF"
    b.write_bytes(b"")
    (tmp_path / "c.txt").write_text("not a leg")
    assert expand_inputs([tmp_path]) == [a.resolve(), b.resolve()]
    assert STAGES["open"](b, leg_id="b", block_pings=5) == "a leg"
    assert calls == [(b, {"leg_id": "b", "block_pings": 5})]
    with pytest.raises(registry.UnknownFormatError, match=r"known formats: xtf \(\.xtf\), jsf"):
        STAGES["open"](tmp_path / "c.txt", leg_id="c")


def test_same_stem_in_two_folders_gives_two_legs(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    objects = [[0.0, 0.0, "sphere"]]
    legs = [fk.write_leg(tmp_path / d / "leg.xtf", objects) for d in ("a", "b")]
    summary = run_survey(legs, tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert [leg["leg_id"] for leg in summary.legs] == ["a/leg", "b/leg"]
    assert summary.n_targets == 1
    assert pd.read_csv(tmp_path / "out" / "targets.csv")["n_views"].tolist() == [2]


def test_bad_scheduler_arguments(tmp_path):
    paths = fk.survey(tmp_path, n_legs=1)
    with pytest.raises(ValueError, match="not both"):
        run_survey(paths, tmp_path / "o", workers=2, scheduler="threads")
    with pytest.raises(ValueError, match="scheduler must be one of"):
        run_survey(paths, tmp_path / "o", scheduler="gpu", stages=fk.FAKE_LEG_STAGES)
    with pytest.raises(ValueError, match="valid stages"):
        stage_functions({"detect": print})
    assert stage_functions()["open"] is STAGES["open"]


@pytest.mark.parametrize("scheduler", ["synchronous", "processes"])
def test_local_schedulers_agree(tmp_path, scheduler):
    paths = fk.survey(tmp_path)
    out = tmp_path / scheduler
    summary = run_survey(paths, out, _no_cache(), scheduler=scheduler, stages=fk.FAKE_LEG_STAGES)
    _check_three_objects(summary, out)
    assert summary.provenance["scheduler"] == f"local {scheduler}"


@pytest.mark.parametrize("scheduler", ["synchronous", "threads"])
def test_synchronous_means_one_thread_for_the_stages_own_dask_arrays_too(tmp_path, scheduler):
    # A stage's own dask arrays (the lazily read leg, detection tiles) are computed
    # inside its task: with "synchronous" in the caller's thread as well; with
    # "threads" on dask's default scheduler, which the run leaves alone.
    import dask.array as da

    seen = set()
    configured = []

    def find_contacts(gr_leg, **kw):
        def where(block):
            seen.add(threading.get_ident())
            return block

        configured.append(dask.config.get("scheduler", None))
        da.ones((8, 8), chunks=2).map_blocks(where).sum().compute()
        return fk.fake_find_contacts(gr_leg, **kw)

    paths = fk.survey(tmp_path, n_legs=1)
    stages = {**fk.FAKE_LEG_STAGES, "find_contacts": find_contacts}
    before = dask.config.get("scheduler", None)
    run_survey(paths, tmp_path / "o", _no_cache(), scheduler=scheduler, stages=stages)
    if scheduler == "synchronous":
        assert configured == ["synchronous"]
        assert seen == {threading.get_ident()}
    else:
        assert configured == [before]
        assert threading.get_ident() not in seen  # the blocks ran on pool threads
    assert dask.config.get("scheduler", None) == before  # the caller's config is restored


def _local_cluster():
    from pipeline.graph import local_cluster

    return local_cluster(2, silence_logs=50)  # mlo run's cluster


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client

    with _local_cluster() as cluster, Client(cluster) as client:
        yield cluster, client


@pytest.mark.slow
def test_distributed_client_and_address_agree(tmp_path, cluster):
    local_cluster, client = cluster
    paths = fk.survey(tmp_path)
    summary = run_survey(
        paths, tmp_path / "a", _no_cache(), scheduler=client, stages=fk.FAKE_LEG_STAGES
    )
    _check_three_objects(summary, tmp_path / "a")
    address = local_cluster.scheduler_address
    summary = run_survey(
        paths, tmp_path / "b", _no_cache(), scheduler=address, stages=fk.FAKE_LEG_STAGES
    )
    _check_three_objects(summary, tmp_path / "b")
    assert summary.provenance["scheduler"] == f"distributed {address}"
    pd.testing.assert_frame_equal(
        pd.read_csv(tmp_path / "a" / "contacts.csv"), pd.read_csv(tmp_path / "b" / "contacts.csv")
    )


def _malloc_trim_threshold():
    return os.environ.get("MALLOC_TRIM_THRESHOLD_")


def _profiler_on():
    return dask.config.get("distributed.worker.profile.enabled")


@pytest.mark.slow
def test_local_cluster_workers_run_without_malloc_trim_and_profiler(monkeypatch):
    """mlo run's workers: glibc's adaptive malloc (unless the user exported a setting of
    their own) and no statistical profiler; distributed's defaults on request."""
    from distributed import Client

    import pipeline.graph as graph

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    monkeypatch.setattr(graph, "_EXPORTED_ENVIRON", {"MALLOC_TRIM_THRESHOLD_": None})
    # distributed's default; its nanny also writes it into this process's environment
    with graph.local_cluster(1, trim_memory=True, profile=True) as c, Client(c) as client:
        assert list(client.run(_malloc_trim_threshold).values()) == ["65536"]
        assert list(client.run(_profiler_on).values()) == [True]
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == "65536"
    # which a later cluster's workers do not inherit
    with graph.local_cluster(2) as c, Client(c) as client:
        assert list(client.run(_malloc_trim_threshold).values()) == [None, None]
        assert list(client.run(_profiler_on).values()) == [False, False]
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == "65536"  # left as it was
    # a value the user exported is theirs to keep
    monkeypatch.setattr(graph, "_EXPORTED_ENVIRON", {"MALLOC_TRIM_THRESHOLD_": "1048576"})
    with graph.local_cluster(1) as c, Client(c) as client:
        assert list(client.run(_malloc_trim_threshold).values()) == ["1048576"]


@pytest.mark.slow
def test_a_worker_killed_mid_run_does_not_stop_the_run(tmp_path, cluster):
    """Kill the worker process running a leg's detection; distributed reruns it elsewhere."""
    _, client = cluster
    log = tmp_path / "calls.log"
    paths = fk.survey(tmp_path, n_legs=2, sleep=2.0, log=log)
    killed: list[int] = []
    errors: list[BaseException] = []

    def kill_a_busy_worker():
        try:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                processing = client.processing()
                busy = [w for w, keys in processing.items() if any("contacts-" in k for k in keys)]
                if busy:
                    time.sleep(0.5)  # let the task start running
                    pids = client.run(os.getpid, workers=busy[:1])
                    pid = next(iter(pids.values()))
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
                time.sleep(0.05)
        except BaseException as exc:  # reported by the test below
            errors.append(exc)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    summary = run_survey(
        paths, tmp_path / "out", _no_cache(), scheduler=client, stages=fk.FAKE_LEG_STAGES
    )
    killer.join()
    assert not errors, errors
    assert killed, "no worker was seen running a detection task"
    assert summary.n_failed == 0
    _check_three_objects(summary, tmp_path / "out", n_legs=2)
    calls = [line.split() for line in log.read_text().splitlines()]
    # two legs, and the killed worker's detection started again in another process
    assert len(calls) == 3
    assert killed[0] in {int(pid) for _, _, pid in calls}
    client.wait_for_workers(2, timeout=30)  # the nanny restarted the killed worker


def test_missed_view_evidence_gets_the_swath_coverage(tmp_path):
    """With fuse.missed_views the fuser gets covering_legs built from the legs' tracks."""
    from pipeline.fuse import fuse_targets

    seen = {}

    def spy_fuse(contacts, labels, x, y, **kw):
        seen.update(kw)
        return fuse_targets(contacts, labels, x, y, **kw)

    paths = fk.survey(tmp_path, n_legs=2)
    config = _no_cache().replace(fuse={"missed_views": True, "coverage_min_range_m": 1.0})
    run_survey(paths, tmp_path / "out", config, stages={**fk.FAKE_LEG_STAGES, "fuse": spy_fuse})
    covering = seen["covering_legs"]
    # the fake tracks run north from (48.0, -4.5); a point 10 m east of their middle is abeam
    import pyproj

    crs = pyproj.CRS.from_epsg(32630)
    to_xy = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = to_xy.transform(-4.5 + 10 / (111_320 * 0.669), 48.0 + 9.5e-5)
    assert covering(np.array([x]), np.array([y])) == [{"leg_00", "leg_01"}]
    assert next(s for s in seen["sources"] if s.name == "missed_views").p_detect == 0.5


@pytest.mark.slow
def test_warnings_of_a_leg_reach_the_summary_from_a_worker(tmp_path, cluster):
    """A warning issued in a worker never reaches the user: the summary carries it."""
    folder = tmp_path / "legs"
    folder.mkdir()
    objects = [[0.0, 0.0, "cylinder"]]
    quiet = fk.write_leg(folder / "quiet.xtf", objects)
    noisy = fk.write_leg(folder / "noisy.xtf", objects, warn="noisy.xtf: navigation repaired")
    out = tmp_path / "out"
    _, client = cluster
    summary = run_survey([quiet, noisy], out, scheduler=client, stages=fk.FAKE_LEG_STAGES)
    assert summary.warnings == [{"leg_id": "noisy", "message": "noisy.xtf: navigation repaired"}]
    assert "warning noisy: noisy.xtf: navigation repaired" in summary.format()
    written = json.loads((out / "summary.json").read_text())
    assert written["warnings"] == summary.warnings
    # a cached re-run has not opened the leg, and still reports its warning
    again = run_survey([quiet, noisy], out, stages=fk.FAKE_LEG_STAGES)
    assert {leg["leg_id"]: leg["reused"] != [] for leg in again.legs} == {
        "quiet": True,
        "noisy": True,
    }
    assert again.warnings == summary.warnings


def square_on_a_worker(x):  # module level and without a leading "_": its task prefix
    return x * x


def test_cluster_map_runs_on_the_cluster_in_order_and_serially_elsewhere():
    """The survey task's joint fits go to the cluster it runs on (pipeline.graph._cluster_map)."""
    from distributed import Client, LocalCluster

    from pipeline.graph import _cluster_map

    assert _cluster_map(square_on_a_worker, [3, 1, 2]) == [9, 1, 4]  # no cluster: here, in order
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        task = client.submit(_cluster_map, square_on_a_worker, list(range(12)), pure=False)
        assert task.result() == [x * x for x in range(12)]
        # the items ran as tasks of their own, not inside the calling task
        prefixes = client.run_on_scheduler(
            lambda dask_scheduler: list(dask_scheduler.task_prefixes)
        )
        assert "square_on_a_worker" in prefixes

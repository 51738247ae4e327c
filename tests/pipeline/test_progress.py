"""pipeline.progress: the tracker of legs and stages, its dask callback, the cluster poll, drawing.

The graphs are the survey graph of stand-in stages (tests/pipeline/_fake_stages.py);
drawing goes to a rich Console on a StringIO that claims to be a terminal.
"""

from __future__ import annotations

import io
import math
import re
import time

import dask
import numpy as np
import pytest
from rich.console import Console

from pipeline.config import PipelineConfig
from pipeline.graph import _compute, build_survey_graph, task_stages
from pipeline.progress import (
    DaskProgress,
    ProgressDisplay,
    SurveyProgress,
    cluster_progress,
    format_seconds,
    local_progress,
    render,
    tracker_for,
)
from tests.pipeline import _fake_stages as fk

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def _no_cache():
    return PipelineConfig().replace(cache={"enabled": False})


def _console():
    return Console(file=io.StringIO(), force_terminal=True, width=120, color_system=None)


def _text(console) -> str:
    return ANSI.sub("", console.file.getvalue())


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _two_legs(clock):
    tasks = {}
    for i in range(2):
        tasks[f"open-leg_{i}"] = (i, "open")
        tasks[f"contacts-leg_{i}"] = (i, "find_contacts")
        for b in range(2):
            tasks[f"classify-leg_{i}-{b}"] = (i, "classify")
        tasks[f"georef-leg_{i}"] = (i, "georeference")
    return SurveyProgress(["leg_0", "leg_1"], tasks, survey_key="survey", clock=clock)


def test_tracker_follows_legs_through_their_stages():
    clock = _Clock()
    tr = _two_legs(clock)
    snap = tr.snapshot()
    assert [leg.status for leg in snap.legs] == ["waiting", "waiting"]
    assert snap.fraction == 0 and snap.seconds_left is None and snap.survey == "waiting"

    tr.task_started("open-leg_0")
    clock.t += 1
    tr.task_finished("open-leg_0")
    tr.task_started("contacts-leg_0")
    tr.task_started("open-leg_1")
    tr.task_started("some-inner-dask-array-task")  # not the survey's: ignored
    snap = tr.snapshot()
    assert snap.legs[0].stages == ("read, find_contacts",)
    assert snap.legs[1].stages == ("open",)
    assert snap.n_done == 0 and snap.seconds_left is None  # no leg finished yet
    assert 0 < snap.fraction < 0.5

    clock.t += 6
    tr.task_finished("contacts-leg_0")
    snap = tr.snapshot()
    assert snap.legs[0].stages == ("read, find_contacts done",)  # between two tasks
    assert snap.legs[0].status == "queued" and snap.queued == (snap.legs[0],)
    tr.task_started("classify-leg_0-0")
    tr.task_started("classify-leg_0-1")
    clock.t += 1
    tr.task_finished("classify-leg_0-0")
    assert tr.snapshot().legs[0].stages == ("classify 1/2",)
    tr.task_finished("classify-leg_0-1")
    tr.task_started("georef-leg_0")
    clock.t += 1
    tr.task_finished("georef-leg_0")

    snap = tr.snapshot()
    assert snap.n_done == 1 and snap.legs[0].status == "done"
    assert snap.legs[0].seconds == pytest.approx(9.0)
    assert snap.legs[1].status == "running"
    # a finite estimate once a leg has finished: leg_1 has 8 of 9 s of work to do
    assert snap.seconds_left is not None and math.isfinite(snap.seconds_left)
    assert snap.seconds_left > 0
    assert 0.5 < snap.fraction < 1

    for key in ("open-leg_1", "contacts-leg_1", "classify-leg_1-0", "classify-leg_1-1"):
        tr.task_finished(key, failed=False)
    tr.task_finished("georef-leg_1", failed=True)  # its LegState holds an error
    tr.task_started("survey")
    snap = tr.snapshot()
    assert snap.n_done == 2 and snap.n_failed == 1 and snap.fraction == 1.0
    assert snap.seconds_left == 0 and snap.survey == "running"
    tr.task_finished("survey")
    assert tr.snapshot().survey == "done"


def test_time_left_follows_the_measured_stage_times():
    """After one leg, the second leg half done (by measured seconds): time left = elapsed."""
    clock = _Clock()
    tasks = {"a-0": (0, "find_contacts"), "b-0": (0, "classify")}
    tasks |= {"a-1": (1, "find_contacts"), "b-1": (1, "classify")}
    tr = SurveyProgress(["l0", "l1"], tasks, clock=clock)
    for key, seconds in (("a-0", 3.0), ("b-0", 3.0), ("a-1", 3.0)):
        tr.task_started(key)
        clock.t += seconds
        tr.task_finished(key)
    snap = tr.snapshot()
    assert snap.fraction == pytest.approx(0.75)  # 1 + 3/6 over two legs
    assert snap.seconds_left == pytest.approx(9.0 * 0.25 / 0.75)


def test_retry_and_cluster_style_events():
    clock = _Clock()
    tr = SurveyProgress(["l0"], {"open-x": (0, "open"), "contacts-x": (0, "find_contacts")})
    tr.executing(["open-x"])
    assert tr.snapshot().legs[0].stages == ("open",)
    tr.executing(["contacts-x", "someone-elses-task"])  # open gone: it finished
    assert tr.snapshot().legs[0].stages == ("read, find_contacts",)
    tr.leg_finished(0, failed=True)  # its worker died
    assert tr.snapshot().n_failed == 1
    tr.retry(0, {"open-x-again": (0, "open"), "contacts-x-again": (0, "find_contacts")})
    snap = tr.snapshot()
    assert snap.n_done == 0 and snap.n_failed == 0 and snap.legs[0].status == "queued"
    tr.leg_finished(0)
    assert tr.snapshot().n_done == 1
    with pytest.raises(ValueError, match="names leg 3; there are 1 legs"):
        SurveyProgress(["l0"], {"k": (3, "open")}, clock=clock)


def test_task_stages_names_every_leg_task(tmp_path):
    paths = fk.survey(tmp_path, n_legs=2)
    graph = build_survey_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
    stages = task_stages(graph.legs)
    assert {i for i, _ in stages.values()} == {0, 1}
    n = _no_cache().classify.batches_per_leg
    per_leg = sorted(s for i, s in stages.values() if i == 0)
    expected = ["classify"] * n + ["find_contacts", "georeference", "merge", "open", "preprocess"]
    assert per_leg == sorted(expected)
    # every task of the survey graph but the survey task itself is a leg's
    assert set(graph.survey.__dask_graph__()) - set(stages) == {graph.survey.key}


class _Recording(SurveyProgress):
    """A tracker that keeps a snapshot after every event."""

    def __init__(self, *args, **kw):
        self.history = []
        super().__init__(*args, **kw)

    def task_finished(self, key, *, failed=False):
        super().task_finished(key, failed=failed)
        self.history.append(self.snapshot())

    def task_started(self, key):
        super().task_started(key)
        self.history.append(self.snapshot())


@pytest.mark.parametrize("scheduler", ["synchronous", "threads"])
def test_the_dask_callback_follows_a_real_survey_graph(tmp_path, scheduler):
    paths = fk.survey(tmp_path, n_legs=3)
    paths.append(fk.write_leg(tmp_path / "legs" / "bad.xtf", [], fail="find_contacts"))
    graph = build_survey_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
    base = tracker_for(graph)
    tr = _Recording(
        [leg.leg_id for leg in base.snapshot().legs],
        task_stages(graph.legs),
        survey_key=graph.survey.key,
    )
    with DaskProgress(tr):
        (outcome,) = dask.compute(graph.survey, scheduler=scheduler)
    assert len(outcome.targets) == 4
    seen = {(leg.leg_id, st) for snap in tr.history for leg in snap.legs for st in leg.stages}
    for leg_id in ("leg_00", "leg_01", "leg_02"):
        for stage in ("open", "read, find_contacts", "georeference"):
            assert (leg_id, stage) in seen
    after_first = [s for s in tr.history if s.n_done >= 1 and s.n_done < s.n_legs]
    assert after_first and all(math.isfinite(s.seconds_left) for s in after_first)
    end = tr.snapshot()
    assert end.n_done == 4 and end.n_failed == 1  # bad.xtf's detection failed
    assert end.fraction == 1.0 and end.survey == "done"


def test_render_names_legs_stages_and_time_left():
    clock = _Clock()
    tr = _two_legs(clock)
    for key in ("open-leg_0", "contacts-leg_0", "classify-leg_0-0", "classify-leg_0-1"):
        tr.task_started(key)
        clock.t += 2
        tr.task_finished(key)
    tr.task_started("georef-leg_0")
    clock.t += 1
    tr.task_finished("georef-leg_0")
    tr.task_started("open-leg_1")
    clock.t += 1
    tr.task_finished("open-leg_1")
    tr.task_started("contacts-leg_1")
    clock.t += 1
    console = _console()
    console.print(render(tr.snapshot()))
    text = _text(console)
    assert "legs 1/2 done · 1 running · 11 s elapsed, ~" in text
    assert re.search(r"leg_1\s+read, find_contacts\s+2 s", text)
    assert "leg_0" not in text  # done legs are counted, not listed
    console = _console()
    console.print(render(tr.snapshot(), final=True, error="KeyboardInterrupt"))
    assert _text(console).strip() == "stopped (KeyboardInterrupt) after 11 s: legs 1/2 done"


def test_render_shows_a_leg_waiting_for_a_worker_as_queued():
    clock = _Clock()
    tr = _two_legs(clock)
    for i in range(2):
        tr.task_started(f"open-leg_{i}")
        clock.t += 1
        tr.task_finished(f"open-leg_{i}")
    tr.task_started("contacts-leg_0")
    console = _console()
    console.print(render(tr.snapshot()))
    text = _text(console)
    assert "legs 0/2 done · 1 running, 1 queued · 2 s elapsed" in text
    assert re.search(r"leg_0\s+read, find_contacts\s+2 s", text)
    assert re.search(r"leg_1\s+queued \(open done\)\s+1 s", text)


@pytest.mark.parametrize(
    ("seconds", "text"), [(0.4, "0 s"), (41.2, "41 s"), (185, "3 min 05 s"), (3720, "1 h 02 min")]
)
def test_format_seconds(seconds, text):
    assert format_seconds(seconds) == text


def test_the_display_draws_live_and_leaves_one_final_line(tmp_path):
    paths = fk.survey(tmp_path, n_legs=3, sleep=0.3)
    graph = build_survey_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
    console = _console()
    with local_progress(graph, console=console, delay_s=0.0, refresh_per_second=20):
        dask.compute(graph.survey, scheduler="synchronous")
    text = _text(console)
    assert "read, find_contacts" in text and "leg_00" in text and "leg_02" in text
    last = text.rstrip().splitlines()[-1]
    assert re.fullmatch(r"legs 3/3 done · associate, fuse done · \d s", last)


def test_a_failed_run_leaves_one_stopped_line_and_a_short_run_nothing():
    tr = SurveyProgress(["l0"], {"open-x": (0, "open")})
    console = _console()
    with pytest.raises(RuntimeError, match="boom"), ProgressDisplay(tr, console=console, delay_s=0):
        tr.task_started("open-x")
        raise RuntimeError("boom")
    lines = [line for line in _text(console).splitlines() if line.strip()]
    assert lines[-1] == "stopped (RuntimeError) after 0 s: legs 0/1 done"
    console = _console()
    with ProgressDisplay(tr, console=console, delay_s=60):  # over before the delay
        pass
    assert console.file.getvalue() == ""
    with pytest.raises(ValueError, match="refresh_per_second must be > 0"):
        ProgressDisplay(tr, refresh_per_second=0)


def _same_outcome(a, b):
    assert [s.leg_id for s in a.legs] == [s.leg_id for s in b.legs]
    assert [c.contact_id for c in a.contacts] == [c.contact_id for c in b.contacts]
    for ca, cb in zip(a.contacts, b.contacts, strict=True):
        assert (ca.lat, ca.lon) == (cb.lat, cb.lon)
        assert (ca.mass is None and cb.mass is None) or np.array_equal(ca.mass, cb.mass)
    assert [t.contact_ids for t in a.targets] == [t.contact_ids for t in b.targets]
    assert [t.mass.tolist() for t in a.targets] == [t.mass.tolist() for t in b.targets]


@pytest.mark.parametrize("scheduler", ["synchronous", "threads"])
def test_results_are_the_same_with_and_without_progress(tmp_path, scheduler, capsys):
    paths = fk.survey(tmp_path, n_legs=3)
    outcomes = []
    for progress in (False, True):
        graph = build_survey_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
        outcome, _ = _compute(graph, workers=None, scheduler=scheduler, progress=progress)
        outcomes.append(outcome)
    _same_outcome(*outcomes)
    capsys.readouterr()


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as c,
    ):
        yield c


def test_the_cluster_poll_follows_the_legs(tmp_path, client):
    from distributed import wait

    paths = fk.survey(tmp_path, n_legs=3, sleep=1.0)
    graph = build_survey_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
    futures = client.compute(graph.legs)
    console = _console()
    snaps = []
    with cluster_progress(
        graph, client, futures, console=console, delay_s=0.0, interval_s=0.05
    ) as (tr, poll):
        while not all(f.done() for f in futures):
            poll()
            snaps.append(tr.snapshot())
            time.sleep(0.05)
        wait(futures)
        poll._last = -math.inf
        poll()
        snap = tr.snapshot()
        assert snap.n_done == 3 and snap.fraction == 1.0
        poll.watch_futures = False
        tr.survey_started()
        tr.survey_finished()
    stages = {st for s in snaps for leg in s.legs for st in leg.stages}
    assert any(st.startswith("read, find_contacts") for st in stages)  # 1 s each: seen executing
    assert "legs 3/3 done · associate, fuse done" in _text(console)
    for f in futures:
        f.release()


def test_cluster_results_are_the_same_with_and_without_progress(tmp_path, client, capsys):
    from pipeline.graph import _compute_distributed

    paths = fk.survey(tmp_path, n_legs=2)
    outcomes = []
    for progress in (False, True):
        graph = build_survey_graph(paths, _no_cache(), stages=fk.FAKE_LEG_STAGES)
        outcomes.append(_compute_distributed(client, graph, progress))
    _same_outcome(*outcomes)
    capsys.readouterr()

"""``mlo run``'s progress display: legs and their stages by name, elapsed time and time left.

What the survey graph's tasks are doing is followed by a :class:`SurveyProgress`
(a tracker, no drawing): each task key of :func:`pipeline.graph.build_survey_graph`
names its leg and stage (:func:`pipeline.graph.task_stages`), so a task that
starts or finishes moves its leg on. Two sources feed it:

- dask's local schedulers (threads, processes, synchronous): :class:`DaskProgress`,
  a :class:`dask.callbacks.Callback` (``_pretask`` / ``_posttask``, called by the
  scheduler in this process);
- a distributed cluster: :func:`cluster_progress` looks at the cluster a few times
  a second, no task stream or scheduler plugin: the keys its workers are executing
  (from the scheduler's record of each worker, else ``Client.processing``) and the
  legs' futures that are done.

:class:`ProgressDisplay` draws it with ``rich`` (:class:`rich.live.Live`) on
standard output, where dask's ``ProgressBar`` drew before, at most
``refresh_per_second`` times a second, only once the run has taken ``delay_s``::

    ━━━━━━╸━━━━━━━━━  41% legs 3/8 done · 2 running, 1 queued · 41 s elapsed, ~58 s left
      leg_04  read, find_contacts            12 s
      leg_05  classify 1/4                    3 s
      leg_06  queued (preprocess done)        2 s

and, when the run ends, one line in its place (``legs 8/8 done (1 failed) · associate,
fuse done · 1 min 32 s``; ``stopped (KeyboardInterrupt) ...`` when it fails).

Time left: the fraction of the legs' work done is the share of each leg's tasks
done, each task weighted by its stage's typical seconds (:data:`STAGE_WEIGHTS`, in
relative units until a leg has finished, then the mean measured seconds of the
stage's tasks); time left is ``elapsed * (1 - done) / done``, given once a leg has
finished. Legs run side by side are so accounted for without knowing how many
run at once. The survey step (association, fusion) after the legs is not estimated.

Nothing here changes what the graph computes: the tracker only reads task keys
and, for a leg's last task, whether its :class:`~pipeline.graph.LegState` failed.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dask.callbacks import Callback

__all__ = [
    "STAGE_LABELS",
    "STAGE_WEIGHTS",
    "DaskProgress",
    "LegSnapshot",
    "ProgressDisplay",
    "ProgressSnapshot",
    "SurveyProgress",
    "cluster_progress",
    "format_seconds",
    "local_progress",
    "render",
]

#: Display name of each stage (the stage names of :func:`pipeline.graph.task_stages`).
STAGE_LABELS: Mapping[str, str] = {
    "open": "open",
    "preprocess": "preprocess",
    "find_contacts": "read, find_contacts",
    "classify": "classify",
    "merge": "merge",
    "georeference": "georeference",
    "load": "load from cache",
}

#: Typical seconds of one task of each stage, in relative units (the Scotsman leg,
#: 460 pings, on one core: reading and detection dominate; opening includes the
#: first imports; a classification batch is one of ``classify.batches_per_leg``).
#: Used until a leg has finished, and for a stage no finished task has measured yet.
STAGE_WEIGHTS: Mapping[str, float] = {
    "open": 1.0,
    "preprocess": 0.2,
    "find_contacts": 6.0,
    "classify": 0.5,
    "merge": 0.02,
    "georeference": 0.5,
    "load": 0.2,
}

_OTHER_WEIGHT = 1.0  # a stage of neither table (a stage added to the graph later)


def format_seconds(seconds: float) -> str:
    """``41 s``, ``3 min 05 s``, ``1 h 02 min``."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


@dataclass
class _Leg:
    leg_id: str
    tasks: dict[str, str]  # key -> stage
    done: set[str] = field(default_factory=set)
    running: dict[str, float] = field(default_factory=dict)  # key -> start time
    started: float | None = None
    finished: float | None = None
    failed: bool = False
    last: str | None = None  # stage of the task that finished last


@dataclass(frozen=True)
class LegSnapshot:
    """One leg at a moment: ``status`` "waiting", "running", "queued" or "done".

    "queued": started, but none of its tasks runs now (its next one waits for a
    worker, or is between two polls of a cluster).

    ``stages`` are the display names of its running stages (classification
    batches as ``classify DONE/ALL``; between two tasks, ``STAGE done`` of the
    last one); ``seconds`` since its first task started
    (None while waiting), to its end once done.
    """

    leg_id: str
    status: str
    stages: tuple[str, ...]
    seconds: float | None
    failed: bool


@dataclass(frozen=True)
class ProgressSnapshot:
    """The whole run at a moment (:meth:`SurveyProgress.snapshot`).

    Attributes
    ----------
    legs : tuple of LegSnapshot
        In the order of the survey's legs.
    elapsed : float
        Seconds since the tracker was created.
    fraction : float
        Share of the legs' work done, 0 to 1 (1 when every leg is done).
    seconds_left : float or None
        Estimated seconds until every leg is done; None until a leg has finished.
    survey : str
        The survey step (association, fusion): "waiting", "running" or "done".
    """

    legs: tuple[LegSnapshot, ...]
    elapsed: float
    fraction: float
    seconds_left: float | None
    survey: str

    @property
    def n_legs(self) -> int:
        """Number of legs."""
        return len(self.legs)

    @property
    def n_done(self) -> int:
        """Legs finished (failed ones included)."""
        return sum(leg.status == "done" for leg in self.legs)

    @property
    def n_failed(self) -> int:
        """Legs finished with an error."""
        return sum(leg.failed for leg in self.legs)

    @property
    def running(self) -> tuple[LegSnapshot, ...]:
        """Legs with a task running."""
        return tuple(leg for leg in self.legs if leg.status == "running")

    @property
    def queued(self) -> tuple[LegSnapshot, ...]:
        """Legs started, not done, with no task running now."""
        return tuple(leg for leg in self.legs if leg.status == "queued")


class SurveyProgress:
    """Where a survey's tasks are: which legs are done, which stage each running leg is in.

    Thread-safe: the scheduler's threads, a polling thread and the drawing thread
    may call it at once. Keys it does not know (a stage's own dask computations,
    other clients' tasks on a shared cluster) are ignored. O(1) per event; a
    snapshot is O(number of tasks).

    Parameters
    ----------
    leg_ids : sequence of str
        The legs, in the survey's order.
    tasks : mapping of str to (int, str)
        Task key -> (index into ``leg_ids``, stage name), as :func:`pipeline.graph.task_stages`.
    survey_key : str, optional
        The key of the survey task (association and fusion).
    clock : callable, default time.monotonic
        Seconds, for tests.

    Raises
    ------
    ValueError
        On a task whose leg index is not one of ``leg_ids``.
    """

    def __init__(
        self,
        leg_ids: Sequence[str],
        tasks: Mapping[str, tuple[int, str]],
        *,
        survey_key: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._lock = threading.Lock()
        self._clock = clock
        self._t0 = clock()
        self._legs = [_Leg(leg_id, {}) for leg_id in leg_ids]
        self._where: dict[str, int] = {}
        self._durations: dict[str, list[float]] = {}
        self._survey_key = survey_key
        self._survey = "waiting"
        self._add(tasks)

    def _add(self, tasks: Mapping[str, tuple[int, str]]) -> None:
        for key, (index, stage) in tasks.items():
            if not 0 <= index < len(self._legs):
                msg = f"task {key!r} names leg {index}; there are {len(self._legs)} legs"
                raise ValueError(msg)
            self._legs[index].tasks[key] = stage
            self._where[key] = index

    # ------------------------------------------------------------------ events

    def task_started(self, key: Any) -> None:
        """A task started running (unknown keys are ignored)."""
        with self._lock:
            now = self._clock()
            if key == self._survey_key:
                self._survey = "running"
                return
            index = self._where.get(key)
            if index is None:
                return
            leg = self._legs[index]
            if key in leg.done or key in leg.running:
                return
            leg.running[key] = now
            if leg.started is None:
                leg.started = now

    def task_finished(self, key: Any, *, failed: bool = False) -> None:
        """A task finished; ``failed``: its leg's result is an error."""
        with self._lock:
            now = self._clock()
            if key == self._survey_key:
                self._survey = "done"
                return
            index = self._where.get(key)
            if index is None:
                return
            leg = self._legs[index]
            start = leg.running.pop(key, None)
            if start is not None and key not in leg.done:
                self._durations.setdefault(leg.tasks[key], []).append(now - start)
            leg.done.add(key)
            leg.last = leg.tasks[key]
            leg.failed = leg.failed or failed
            if leg.started is None:
                leg.started = now
            if leg.finished is None and leg.done >= leg.tasks.keys():
                leg.finished = now

    def executing(self, keys: Sequence[Any]) -> None:
        """The keys running now (a poll): new ones start, known ones no longer there finish."""
        now_running = set(keys)
        with self._lock:
            gone = [
                key
                for leg in self._legs
                if leg.finished is None
                for key in leg.running
                if key not in now_running
            ]
        for key in gone:
            self.task_finished(key)
        for key in now_running:
            self.task_started(key)

    def leg_finished(self, index: int, *, failed: bool = False) -> None:
        """Every task of leg ``index`` is done (its final result is in)."""
        with self._lock:
            now = self._clock()
            leg = self._legs[index]
            for key, start in leg.running.items():
                self._durations.setdefault(leg.tasks[key], []).append(now - start)
            leg.running.clear()
            leg.done = set(leg.tasks)
            leg.failed = failed  # the leg's result: it overrides what its tasks said
            if leg.started is None:
                leg.started = now
            if leg.finished is None:
                leg.finished = now

    def retry(self, index: int, tasks: Mapping[str, tuple[int, str]]) -> None:
        """Leg ``index`` runs again under new keys: it is running again, from its first stage."""
        with self._lock:
            leg = self._legs[index]
            for key in leg.tasks:
                self._where.pop(key, None)
            self._legs[index] = _Leg(leg.leg_id, {}, started=self._clock())
            self._add(tasks)

    def survey_started(self) -> None:
        """The survey step (association, fusion) started."""
        with self._lock:
            self._survey = "running"

    def survey_finished(self) -> None:
        """The survey step finished."""
        with self._lock:
            self._survey = "done"

    # ------------------------------------------------------------------ state

    def _weights(self) -> tuple[dict[str, float], bool]:
        """Weight per stage, and whether in seconds (measured) or relative units."""
        stages = {s for leg in self._legs for s in leg.tasks.values()}
        measured = {s: sum(d) / len(d) for s, d in self._durations.items() if d}
        if not measured or not any(leg.finished is not None for leg in self._legs):
            return {s: STAGE_WEIGHTS.get(s, _OTHER_WEIGHT) for s in stages}, False
        typical = sum(STAGE_WEIGHTS.get(s, _OTHER_WEIGHT) for s in measured)
        scale = sum(measured.values()) / typical if typical > 0 else 1.0
        weights = {s: measured.get(s, STAGE_WEIGHTS.get(s, _OTHER_WEIGHT) * scale) for s in stages}
        return weights, True

    def snapshot(self) -> ProgressSnapshot:
        """The run now (see :class:`ProgressSnapshot`)."""
        with self._lock:
            now = self._clock()
            weights, in_seconds = self._weights()
            legs = []
            done_work = 0.0
            for leg in self._legs:
                total = sum(weights[s] for s in leg.tasks.values())
                if leg.finished is not None:
                    status = "done"
                    seconds = leg.finished - (leg.started if leg.started is not None else now)
                    done_work += 1.0
                elif leg.started is not None:
                    status = "running" if leg.running else "queued"
                    seconds = now - leg.started if leg.started is not None else 0.0
                    work = sum(weights[leg.tasks[k]] for k in leg.done)
                    if in_seconds:  # a running task counts for its time so far, up to 90 %
                        work += sum(
                            min(now - t, 0.9 * weights[leg.tasks[k]])
                            for k, t in leg.running.items()
                        )
                    done_work += min(work / total, 1.0) if total > 0 else 0.0
                else:
                    status, seconds = "waiting", None
                legs.append(
                    LegSnapshot(leg.leg_id, status, self._stage_names(leg), seconds, leg.failed)
                )
            n = len(self._legs)
            fraction = done_work / n if n else 1.0
            elapsed = now - self._t0
            left = None
            if any(leg.finished is not None for leg in self._legs) and fraction > 0:
                left = elapsed * (1.0 - fraction) / fraction
            return ProgressSnapshot(tuple(legs), elapsed, fraction, left, self._survey)

    @staticmethod
    def _stage_names(leg: _Leg) -> tuple[str, ...]:
        names: dict[str, None] = {}
        for key in leg.running:
            stage = leg.tasks[key]
            label = STAGE_LABELS.get(stage, stage)
            if stage == "classify":
                batches = [k for k, s in leg.tasks.items() if s == "classify"]
                if len(batches) > 1:
                    n_done = sum(k in leg.done for k in batches)
                    label = f"classify {n_done}/{len(batches)}"
            names[label] = None
        if not names and leg.last is not None:  # between two tasks (or one not seen yet)
            names[f"{STAGE_LABELS.get(leg.last, leg.last)} done"] = None
        return tuple(names)


# ---------------------------------------------------------------------- drawing

#: Running legs drawn one a line; more are counted on one line.
MAX_LEG_LINES = 8


def render(snap: ProgressSnapshot, *, final: bool = False, error: str | None = None) -> Any:
    """The display of a snapshot, as a rich renderable.

    Parameters
    ----------
    snap : ProgressSnapshot
    final : bool, default False
        The one line left when the run has ended.
    error : str, optional
        Why the run stopped (with ``final``).
    """
    from rich.console import Group
    from rich.progress_bar import ProgressBar
    from rich.table import Table
    from rich.text import Text

    head = f"legs {snap.n_done}/{snap.n_legs} done"
    if snap.n_failed:
        head += f" ({snap.n_failed} failed)"
    if final:
        survey = {"done": " · associate, fuse done", "running": " · in associate, fuse"}
        line = head + survey.get(snap.survey, "") + f" · {format_seconds(snap.elapsed)}"
        if error is not None:
            line = f"stopped ({error}) after {format_seconds(snap.elapsed)}: {head}"
        return Text(line, style="red" if error is not None else "")
    parts = [head]
    running, queued = snap.running, snap.queued
    counts = [f"{len(legs)} {word}" for legs, word in ((running, "running"), (queued, "queued"))]
    if running or queued:
        parts.append(", ".join(c for c in counts if not c.startswith("0 ")))
    if snap.n_done == snap.n_legs and snap.survey == "running":
        parts.append("associate, fuse")
    time_part = f"{format_seconds(snap.elapsed)} elapsed"
    if snap.seconds_left is not None and snap.n_done < snap.n_legs:
        time_part += f", ~{format_seconds(snap.seconds_left)} left"
    parts.append(time_part)
    grid = Table.grid(padding=(0, 1))
    grid.add_column(width=16)
    grid.add_column(justify="right", width=4)
    grid.add_column(no_wrap=True, overflow="ellipsis")
    bar = ProgressBar(total=1.0, completed=snap.fraction, width=16, complete_style="cyan")
    grid.add_row(bar, f"{snap.fraction:.0%}", " · ".join(parts))
    lines: list[Any] = [grid]
    shown = (*running, *queued)
    if shown:
        table = Table.grid(padding=(0, 2))
        table.add_column()  # indent
        table.add_column(style="bold", no_wrap=True)
        table.add_column(no_wrap=True, overflow="ellipsis")
        table.add_column(justify="right", no_wrap=True)
        for leg in shown[:MAX_LEG_LINES]:
            seconds = "" if leg.seconds is None else format_seconds(leg.seconds)
            what = ", ".join(leg.stages)
            if leg.status == "queued":
                what = f"queued ({what})" if what else "queued"
            table.add_row("", leg.leg_id, what, seconds)
        if len(shown) > MAX_LEG_LINES:
            table.add_row("", f"+{len(shown) - MAX_LEG_LINES} more", "", "")
        lines.append(table)
    return Group(*lines)


class ProgressDisplay:
    """Draws a :class:`SurveyProgress` live while the block runs; leaves one line when done.

    A context manager. Nothing is drawn before ``delay_s`` (a short run shows
    nothing, as dask's ``ProgressBar(minimum=...)``); then :class:`rich.live.Live`
    redraws at most ``refresh_per_second`` times a second on ``console``, while
    what the run prints meanwhile (warnings) goes above the display. On leaving
    the block the display is replaced by its final line (:func:`render`), also
    when the block raised, so no partial frame is left behind.

    Parameters
    ----------
    tracker : SurveyProgress
    console : rich.console.Console, optional
        Default: a console on standard output.
    refresh_per_second : float, default 2
        Redraws a second at most (a frame of 50 legs costs some 5 ms of CPU).
    delay_s : float, default 1
    poll : callable, optional
        Called before each redraw (to update the tracker from a cluster); an
        exception it raises stops further calls, never the run.
    """

    def __init__(
        self,
        tracker: SurveyProgress,
        *,
        console: Any = None,
        refresh_per_second: float = 2.0,
        delay_s: float = 1.0,
        poll: Callable[[], None] | None = None,
    ) -> None:
        if not refresh_per_second > 0:
            msg = f"refresh_per_second must be > 0, got {refresh_per_second}"
            raise ValueError(msg)
        self.tracker = tracker
        self._console = console
        self._refresh = float(refresh_per_second)
        self._delay = float(delay_s)
        self._poll = poll
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._live: Any = None
        self._final: Any = None

    def _frame(self) -> Any:
        if self._final is not None:
            return self._final
        if self._poll is not None:
            try:
                self._poll()
            except Exception:  # the display must never stop the run
                self._poll = None
        return render(self.tracker.snapshot())

    def _start(self) -> None:
        if self._stop.wait(self._delay):
            return
        from rich.console import Console
        from rich.live import Live

        with self._lock:
            if self._stop.is_set():
                return
            console = Console() if self._console is None else self._console
            self._live = Live(
                console=console,
                refresh_per_second=self._refresh,
                get_renderable=self._frame,
            )
            self._live.start(refresh=True)

    def __enter__(self) -> ProgressDisplay:
        self._thread = threading.Thread(target=self._start, name="mlo-progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            if self._live is None:
                return
            error = None if exc_type is None else exc_type.__name__
            self._final = render(self.tracker.snapshot(), final=True, error=error)
            self._live.stop()  # draws the final line in place of the display
            self._live = None


class DaskProgress(Callback):
    """Feeds a :class:`SurveyProgress` from dask's local schedulers (a dask callback).

    Use as a context manager around ``dask.compute`` (only the outermost
    computation reports: a stage's own dask arrays, computed inside a task, do not).
    """

    def __init__(self, tracker: SurveyProgress) -> None:
        super().__init__()
        self.tracker = tracker

    def _pretask(self, key: Any, dsk: Any, state: Any) -> None:
        self.tracker.task_started(key)

    def _posttask(self, key: Any, result: Any, dsk: Any, state: Any, worker_id: Any) -> None:
        failed = getattr(result, "error", None) is not None and hasattr(result, "leg_id")
        self.tracker.task_finished(key, failed=failed)


def tracker_for(graph: Any, *, clock: Callable[[], float] = time.monotonic) -> SurveyProgress:
    """A :class:`SurveyProgress` of a :class:`pipeline.graph.SurveyGraph`'s tasks."""
    from pipeline.graph import task_stages

    leg_ids = [s.leg_id for s in graph.states]
    survey_key = getattr(graph.survey, "key", None)
    return SurveyProgress(leg_ids, task_stages(graph.legs), survey_key=survey_key, clock=clock)


@contextlib.contextmanager
def local_progress(
    graph: Any, *, console: Any = None, delay_s: float = 1.0, refresh_per_second: float = 2.0
) -> Iterator[SurveyProgress]:
    """Progress of ``dask.compute(graph.survey)`` on a local scheduler, drawn meanwhile.

    Parameters
    ----------
    graph : pipeline.graph.SurveyGraph
    console, delay_s, refresh_per_second
        As :class:`ProgressDisplay`.

    Yields
    ------
    SurveyProgress
    """
    tracker = tracker_for(graph)
    display = ProgressDisplay(
        tracker, console=console, delay_s=delay_s, refresh_per_second=refresh_per_second
    )
    with display, DaskProgress(tracker):
        yield tracker


def _executing_keys(dask_scheduler: Any) -> list[Any]:
    """The keys the cluster's workers are executing (run on the scheduler)."""
    return [ts.key for ws in dask_scheduler.workers.values() for ts in ws.executing]


class _ClusterPoll:
    """What a cluster is running, into a tracker: at most every ``interval_s``."""

    def __init__(
        self, tracker: SurveyProgress, client: Any, futures: Sequence[Any], interval_s: float
    ) -> None:
        self.tracker = tracker
        self.client = client
        self.futures = list(futures)
        self.interval_s = interval_s
        self.watch_futures = True  # until the caller takes over reporting the legs
        self._last = -float("inf")
        self._from_scheduler = True

    def __call__(self) -> None:
        now = time.monotonic()
        if now - self._last < self.interval_s:
            return
        self._last = now
        if self.watch_futures:
            for i, future in enumerate(self.futures):
                if future.done():
                    self.tracker.leg_finished(i, failed=future.status != "finished")
        self.tracker.executing(self._keys())

    def _keys(self) -> list[Any]:
        if self._from_scheduler:
            try:
                return self.client.run_on_scheduler(_executing_keys)
            except Exception:  # a scheduler that does not run our functions: what it assigned
                self._from_scheduler = False
        return [k for keys in self.client.processing().values() for k in keys]


@contextlib.contextmanager
def cluster_progress(
    graph: Any,
    client: Any,
    futures: Sequence[Any],
    *,
    console: Any = None,
    delay_s: float = 1.0,
    refresh_per_second: float = 2.0,
    interval_s: float = 0.5,
) -> Iterator[tuple[SurveyProgress, _ClusterPoll]]:
    """Progress of the legs' ``futures`` on ``client``'s cluster, drawn meanwhile.

    The cluster is asked what it is executing every ``interval_s`` while drawn;
    the caller reports the legs once it has their results (stop the poll's
    ``watch_futures`` first), their retries and the survey step, on the tracker.

    Yields
    ------
    tracker : SurveyProgress
    poll : the object polling the cluster
    """
    tracker = tracker_for(graph)
    poll = _ClusterPoll(tracker, client, futures, interval_s)
    display = ProgressDisplay(
        tracker,
        console=console,
        delay_s=delay_s,
        refresh_per_second=refresh_per_second,
        poll=poll,
    )
    with display:
        yield tracker, poll

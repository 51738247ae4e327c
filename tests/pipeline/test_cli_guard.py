"""``mlo run`` and ``mlo demo`` refuse bad folders, schedulers and worker counts before any work.

Nothing here runs the pipeline: ``pipeline.graph.run_survey`` (and the demo's
simulation) are replaced by stand-ins that record their arguments, or that fail
the test if they are reached at all. The legs are empty ``.xtf`` files, which is
all :func:`pipeline.graph.expand_inputs` looks at.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pipeline.cli import main

ROOT = Path(__file__).resolve().parents[2]


class _Reached(Exception):
    """Raised by the stand-in run_survey, carrying what it was called with."""

    def __init__(self, kwargs):
        super().__init__("run_survey reached")
        self.kwargs = kwargs


@pytest.fixture
def legs(tmp_path):
    folder = tmp_path / "legs"
    folder.mkdir()
    for name in ("leg_00.xtf", "leg_01.xtf"):
        (folder / name).write_bytes(b"")
    return folder


@pytest.fixture
def no_work(monkeypatch):
    """run_survey records its keywords and stops the run; the demo may not simulate."""
    import pipeline.commands.demo as demo
    import pipeline.graph as graph

    def run_survey(legs, out, config, **kwargs):
        raise _Reached({"legs": legs, "out": out, **kwargs})

    def simulated_survey(*args, **kwargs):
        msg = "the demo simulated before refusing"
        raise AssertionError(msg)

    monkeypatch.setattr(graph, "run_survey", run_survey)
    monkeypatch.setattr(demo, "simulated_survey", simulated_survey)


def _one_error_line(err: str, command: str = "run") -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"mlo {command}: error: ")
    assert "Traceback" not in err
    return lines[0]


# ----------------------------------------------------------------------------- --out, --cache-dir


def _file(tmp_path):
    file = tmp_path / "file.txt"
    file.write_text("")
    return file


@pytest.mark.parametrize(
    ("where", "message"),
    [
        (lambda tmp: _file(tmp), "exists and is not a folder: it cannot be the output folder"),
        (lambda tmp: _file(tmp) / "out", "cannot create the output folder"),
        (lambda tmp: Path("/sys"), "cannot write into the output folder"),
    ],
    ids=["a file", "under a file", "unwritable even for root"],
)
@pytest.mark.parametrize("command", ["run", "demo"])
def test_a_bad_out_exits_2_before_any_work(
    legs, tmp_path, capsys, no_work, where, message, command
):
    out = where(tmp_path)
    if out == Path("/sys") and not Path("/sys").is_dir():  # pragma: no cover - not Linux
        pytest.skip("no /sys here")
    args = [str(legs)] if command == "run" else []
    code = main([command, *args, "--out", str(out), "--scheduler", "synchronous"])
    line = _one_error_line(capsys.readouterr().err, command)
    assert code == 2
    assert line == f"mlo {command}: error: {out}: {message}" or (
        line.startswith(f"mlo {command}: error: {out}: {message} (")
    )


def test_a_bad_cache_dir_exits_2_before_any_work(legs, tmp_path, capsys, no_work):
    cache = _file(tmp_path)
    code = main(["run", str(legs), "--out", str(tmp_path / "o"), "--cache-dir", str(cache)])
    assert code == 2
    line = _one_error_line(capsys.readouterr().err)
    assert (
        line
        == f"mlo run: error: {cache}: exists and is not a folder: it cannot be the cache folder"
    )


def test_the_cache_dir_is_not_checked_without_a_cache(legs, tmp_path, no_work):
    cache = _file(tmp_path)
    argv = ["run", str(legs), "--out", str(tmp_path / "o"), "--cache-dir", str(cache)]
    with pytest.raises(_Reached):
        main([*argv, "--no-cache", "--scheduler", "synchronous"])


def test_the_default_cache_folder_is_checked_too(legs, tmp_path, capsys, no_work):
    out = tmp_path / "o"
    out.mkdir()
    (out / ".cache").write_text("")
    assert main(["run", str(legs), "--out", str(out)]) == 2
    assert "it cannot be the cache folder" in _one_error_line(capsys.readouterr().err)


def test_a_missing_input_creates_no_output_folder(tmp_path, capsys, no_work):
    out = tmp_path / "o"
    assert main(["run", str(tmp_path / "absent.xtf"), "--out", str(out)]) == 2
    assert "absent.xtf: no such file or folder" in _one_error_line(capsys.readouterr().err)
    assert not out.exists()


# ----------------------------------------------------------------------------- --workers


def test_workers_beyond_the_legs_and_cores_are_lowered_with_one_warning(
    legs, tmp_path, capsys, no_work
):
    with pytest.raises(_Reached) as info:
        main(["run", str(legs), "--out", str(tmp_path / "o"), "--workers", "1000"])
    workers = info.value.kwargs["workers"]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert 1 <= workers <= min(2, cores)
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"mlo run: warning: --workers 1000 lowered to {workers} (")
    assert "2 legs" in line or "1 CPU core" in line


def test_a_request_the_machine_can_take_stands_silently(legs, tmp_path, capsys, no_work):
    with pytest.raises(_Reached) as info:
        main(["run", str(legs), "--out", str(tmp_path / "o"), "--workers", "1"])
    assert info.value.kwargs["workers"] == 1
    assert capsys.readouterr().err == ""


def test_without_workers_the_default_is_a_worker_per_leg_and_core(legs, tmp_path, capsys, no_work):
    from pipeline.cores import cpu_cores

    with pytest.raises(_Reached) as info:
        main(["run", str(legs), "--out", str(tmp_path / "o")])
    assert info.value.kwargs["workers"] == max(1, min(cpu_cores(), 2))
    assert info.value.kwargs["scheduler"] is None
    assert capsys.readouterr().err == ""


def test_one_leg_runs_on_local_threads_and_says_so(legs, tmp_path, capsys, no_work):
    """No cluster start-up for one leg unless asked (--workers or --scheduler)."""
    one = sorted(legs.glob("*.xtf"))[0]
    with pytest.raises(_Reached) as info:
        main(["run", str(one), "--out", str(tmp_path / "o")])
    assert info.value.kwargs["workers"] is None and info.value.kwargs["scheduler"] == "threads"
    assert "on scheduler threads (one leg: no cluster to start" in capsys.readouterr().out
    with pytest.raises(_Reached) as info:
        main(["run", str(one), "--out", str(tmp_path / "o"), "--workers", "1"])
    assert info.value.kwargs["workers"] == 1 and info.value.kwargs["scheduler"] is None


@pytest.mark.parametrize(
    ("requested", "n_legs", "cores", "gb", "expected", "reasons"),
    [
        (1000, 1, 2, 64, 1, ["1 leg"]),
        (1000, 50, 8, 64, 8, ["8 CPU cores"]),
        (1000, 2, 2, 64, 2, ["2 CPU cores", "2 legs"]),
        (6, 10, 8, 3.5, 3, ["3.5 GiB of memory available for 1 GiB per worker"]),
        (4, 10, 1, 0.1, 1, ["1 CPU core", "0.1 GiB of memory"]),  # never fewer than one
        (4, 4, 4, 64, 4, None),
        (2, 10, 8, None, 2, None),  # memory unknown: no memory limit
    ],
)
def test_cap_workers(requested, n_legs, cores, gb, expected, reasons, monkeypatch):
    from pipeline.commands import run

    monkeypatch.setattr(run, "_available_memory", lambda: None)
    available = None if gb is None else int(gb * 2**30)
    n, reason = run.cap_workers(requested, n_legs, cores=cores, available_bytes=available)
    assert n == expected
    if reasons is None:
        assert reason is None
    else:
        for part in reasons:
            assert part in reason
        assert len(reason.split(", ")) == len(reasons)


def test_cap_workers_reads_the_machine():
    from pipeline.commands.run import cap_workers

    n, reason = cap_workers(10_000, 10_000)
    assert 1 <= n <= (os.cpu_count() or 1)
    assert reason  # cores or memory, whichever is fewer


# ----------------------------------------------------------------------------- --scheduler


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_exits_2_within_seconds_without_a_traceback(legs, tmp_path):
    """The real console script: a one-line error, not a 30 s wait and an OSError traceback."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.perf_counter()
    argv = ["run", str(legs), "--out", str(tmp_path / "o"), "--scheduler", address]
    done = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *argv],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=60,
    )
    # dask's own connect timeout is 30 s; the probe refuses at once. The bound leaves room
    # for the interpreter's start-up on a loaded machine (19 s measured at load 6 on 2 cores).
    assert time.perf_counter() - start < 25
    assert done.returncode == 2, done.stderr
    line = _one_error_line(done.stderr)
    assert (
        line == f"mlo run: error: cannot reach the dask scheduler at {address} (connection refused)"
    )


def _server(reply: bytes | None):
    """A local TCP server that accepts one connection and sends ``reply`` (None: nothing)."""
    server = socket.create_server(("127.0.0.1", 0))
    conns = []

    def serve():
        conn, _ = server.accept()
        conns.append(conn)
        if reply is not None:
            conn.sendall(reply)
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return server, conns, f"tcp://127.0.0.1:{server.getsockname()[1]}"


@pytest.mark.parametrize(
    ("reply", "why"),
    [
        (None, "it accepted the connection but sent no dask handshake within 0.3 s"),
        (b"", "it accepted the connection and closed it"),
        (b"HTTP/1.0 400 Bad Request\r\n\r\n", "does not speak dask's protocol"),
    ],
    ids=["silent", "closes", "a web server"],
)
def test_a_port_where_no_dask_scheduler_listens_is_refused(reply, why):
    from mlo.errors import MLOError
    from pipeline.commands.run import check_scheduler_reachable

    server, conns, address = _server(reply)
    try:
        with pytest.raises(MLOError, match=f"no dask scheduler answers at {address} \\(") as info:
            check_scheduler_reachable(address, timeout=0.3)
        assert why in str(info.value)
    finally:
        server.close()
        for conn in conns:
            conn.close()


def test_a_running_dask_scheduler_passes_the_probe():
    from distributed import LocalCluster

    from pipeline.commands.run import check_scheduler_reachable

    with LocalCluster(
        n_workers=0, processes=False, protocol="tcp", dashboard_address=":0"
    ) as cluster:
        check_scheduler_reachable(cluster.scheduler_address)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:port", "tcp://:8786", "tcp://host:"])
def test_a_malformed_address_is_a_config_error(address):
    from mlo.errors import ConfigError
    from pipeline.commands.run import check_scheduler_reachable

    with pytest.raises(ConfigError, match="a scheduler address is 'tcp://HOST:PORT'"):
        check_scheduler_reachable(address)


def test_other_protocols_are_not_probed():
    from pipeline.commands.run import check_scheduler_reachable

    check_scheduler_reachable(f"tls://127.0.0.1:{_free_port()}")  # nothing listens: not asked


# ----------------------------------------------------------------------------- the run lock


@pytest.fixture
def held_elsewhere():
    """Hold the RunLock of a folder in another thread (as another run would)."""
    from pipeline.outdir import RunLock

    stop = threading.Event()
    held = threading.Event()
    threads = []

    def hold(out):
        def target():
            with RunLock(out):
                held.set()
                stop.wait(30)

        t = threading.Thread(target=target)
        t.start()
        threads.append(t)
        assert held.wait(30)

    yield hold
    stop.set()
    for t in threads:
        t.join(30)


@pytest.mark.parametrize("command", ["run", "demo"])
def test_a_second_run_into_one_out_exits_2_at_once(
    legs, tmp_path, capsys, no_work, held_elsewhere, command
):
    out = tmp_path / "o"
    held_elsewhere(out)
    args = [str(legs)] if command == "run" else []
    code = main([command, *args, "--out", str(out), "--scheduler", "synchronous"])
    assert code == 2
    line = _one_error_line(capsys.readouterr().err, command)
    assert line.startswith(f"mlo {command}: error: another mlo run (pid {os.getpid()} on ")
    assert line.endswith(f") is writing to {out}; wait for it or choose another --out")


def test_execute_holds_the_lock_while_run_survey_runs(legs, tmp_path, monkeypatch):
    """run_survey may take the same lock again (re-entrant): execute holds it around the call."""
    import pipeline.graph as graph
    from pipeline.outdir import OutDirLockedError, RunLock

    out = tmp_path / "o"
    seen = []

    def run_survey(legs, out, config, **kwargs):
        with RunLock(out):  # nested in the same thread: allowed
            pass
        probe = threading.Thread(target=lambda: seen.append(_refused(out)))
        probe.start()
        probe.join(30)
        raise _Reached(kwargs)

    def _refused(out):
        try:
            with RunLock(out):
                return False
        except OutDirLockedError:
            return True

    monkeypatch.setattr(graph, "run_survey", run_survey)
    with pytest.raises(_Reached):
        main(["run", str(legs), "--out", str(out), "--scheduler", "synchronous"])
    assert seen == [True]
    with RunLock(out):  # released when the run ended, even by an exception
        pass

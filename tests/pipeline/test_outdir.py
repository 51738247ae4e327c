"""pipeline.outdir: the output folder checked before any work, and locked while a run writes."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest

from mlo.errors import MLOError
from pipeline import outdir
from pipeline.outdir import LOCK_FILE, OutDirLockedError, RunLock, check_out_dir

ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- check_out_dir


def test_a_missing_folder_is_created_with_its_parents_and_left_empty(tmp_path):
    out = tmp_path / "a" / "b" / "out"
    assert check_out_dir(out) == out
    assert out.is_dir()
    assert list(out.iterdir()) == []  # the write test removed its file


def test_an_existing_folder_is_accepted_and_its_files_kept(tmp_path):
    (tmp_path / "targets.csv").write_text("x")
    assert check_out_dir(str(tmp_path)) == tmp_path
    assert [p.name for p in tmp_path.iterdir()] == ["targets.csv"]


def test_an_existing_file_is_refused(tmp_path):
    file = tmp_path / "file.txt"
    file.write_text("keep me")
    with pytest.raises(MLOError, match="exists and is not a folder") as info:
        check_out_dir(file)
    assert info.value.path == file
    assert str(info.value).startswith(f"{file}: ")
    assert file.read_text() == "keep me"


def test_a_folder_under_a_file_is_refused(tmp_path):
    file = tmp_path / "file.txt"
    file.write_text("")
    with pytest.raises(MLOError, match="cannot create the output folder") as info:
        check_out_dir(file / "out")
    assert info.value.path == file / "out"


def test_the_message_says_what_the_folder_is_for(tmp_path):
    file = tmp_path / "file.txt"
    file.write_text("")
    with pytest.raises(MLOError, match="it cannot be the cache folder"):
        check_out_dir(file, what="cache folder")


def test_a_folder_nobody_can_write_into_is_refused():
    """/sys: even root cannot create a file there (sysfs), whatever its permission bits say."""
    sysfs = Path("/sys")
    try:
        fd, probe = tempfile.mkstemp(dir=sysfs)
    except OSError:
        pass
    else:  # pragma: no cover - not Linux, or a writable /sys
        os.close(fd)
        os.unlink(probe)
        pytest.skip("/sys is writable here")
    with pytest.raises(MLOError, match=r"cannot write into the output folder \(") as info:
        check_out_dir(sysfs)
    assert info.value.path == sysfs


def test_a_failed_write_test_is_refused_whatever_the_permission_bits(tmp_path, monkeypatch):
    """The check creates a file rather than trusting os.access (which says yes to root)."""

    def refuse(**kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(outdir.tempfile, "mkstemp", refuse)
    monkeypatch.setattr(outdir.os, "access", lambda *a, **k: True)
    with pytest.raises(
        MLOError, match=r"cannot write into the output folder \(Permission denied\)"
    ):
        check_out_dir(tmp_path)


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0,
    reason="root writes into a mode-0555 folder anyway: covered by the /sys and mkstemp tests",
)
def test_a_read_only_folder_is_refused(tmp_path):  # pragma: no cover - only as non-root
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    try:
        with pytest.raises(MLOError, match="cannot write into the output folder"):
            check_out_dir(ro)
        with pytest.raises(MLOError, match="cannot create the output folder"):
            check_out_dir(ro / "out")
    finally:
        ro.chmod(0o755)


# ----------------------------------------------------------------------------- RunLock


def _in_thread(fn):
    """fn() in another thread; its result, or the exception it raised."""
    result = []

    def target():
        try:
            result.append(fn())
        except BaseException as exc:  # handed back to the test
            result.append(exc)

    t = threading.Thread(target=target)
    t.start()
    t.join(timeout=30)
    (value,) = result
    return value


def _try_lock(out):
    with RunLock(out):
        return "acquired"


def test_the_lock_file_names_its_holder_and_is_emptied_after(tmp_path):
    with RunLock(tmp_path) as lock:
        assert lock.held
        holder = json.loads((tmp_path / LOCK_FILE).read_text())
        assert holder["pid"] == os.getpid()
        assert holder["host"] == socket.gethostname()
        assert holder["started"]
    assert not lock.held
    assert (tmp_path / LOCK_FILE).read_text() == ""


def test_a_second_holder_is_refused_at_once_and_told_who_holds_it(tmp_path):
    with RunLock(tmp_path):
        refused = _in_thread(lambda: _try_lock(tmp_path))
    assert isinstance(refused, OutDirLockedError)
    assert isinstance(refused, MLOError)
    message = str(refused)
    assert message.startswith(f"another mlo run (pid {os.getpid()} on {socket.gethostname()}, ")
    assert message.endswith(f") is writing to {tmp_path}; wait for it or choose another --out")
    assert refused.holder["pid"] == os.getpid()
    # released: the next holder gets it
    assert _in_thread(lambda: _try_lock(tmp_path)) == "acquired"


def test_the_lock_is_reentrant_in_one_thread(tmp_path):
    with RunLock(tmp_path):
        with RunLock(tmp_path / ".") as inner:  # the same folder, spelt differently
            assert inner.held
        # leaving the inner one keeps the outer one's lock
        assert isinstance(_in_thread(lambda: _try_lock(tmp_path)), OutDirLockedError)
        assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
    assert _in_thread(lambda: _try_lock(tmp_path)) == "acquired"
    assert outdir._HELD == {}


def test_locks_of_two_folders_are_independent(tmp_path):
    with RunLock(tmp_path / "a"):
        assert _in_thread(lambda: _try_lock(tmp_path / "b")) == "acquired"


def test_one_lock_object_is_not_acquired_twice(tmp_path):
    lock = RunLock(tmp_path)
    with lock, pytest.raises(RuntimeError, match="already held"):
        lock.acquire()
    lock.release()  # not held: a no-op


def test_the_lock_creates_and_checks_the_folder(tmp_path):
    with RunLock(tmp_path / "new" / "out"):
        assert (tmp_path / "new" / "out" / LOCK_FILE).is_file()
    file = tmp_path / "file.txt"
    file.write_text("")
    with pytest.raises(MLOError, match="exists and is not a folder"):
        RunLock(file).acquire()


_HOLDER = """
import sys, time
from pipeline.outdir import RunLock
with RunLock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_another_process_is_refused_and_a_killed_holder_leaves_no_stale_lock(tmp_path):
    child = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert child.stdout.readline() == "held\n"
        with pytest.raises(OutDirLockedError, match=f"another mlo run \\(pid {child.pid} on "):
            RunLock(tmp_path).acquire()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:  # pragma: no cover - the test failed before the kill
            child.kill()
            child.wait()
        child.stdout.close()
    # the kernel released the lock with the process: no stale lock
    assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == child.pid
    with RunLock(tmp_path):
        assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()

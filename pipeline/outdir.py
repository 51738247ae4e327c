"""The output folder of a run: checked before any work, and locked while a run writes to it.

:func:`check_out_dir` creates the folder (or the cache folder) and proves that it
can be written into, so that a wrong ``--out`` fails in a fraction of a second
with a one-line message instead of a traceback after the whole survey was
computed. :class:`RunLock` keeps two runs from writing into one folder at once:
a reader would otherwise see a ``summary.json`` whose hashes belong to another
run's ``survey.png``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import tempfile
import threading
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any

from mlo.errors import MLOError

__all__ = ["LOCK_FILE", "OutDirLockedError", "RunLock", "check_out_dir"]

#: Name of the lock file :class:`RunLock` keeps in the output folder. It stays there
#: (empty) after a run: deleting a lock file while another process may be opening it
#: would let two processes lock two different files of the same name.
LOCK_FILE = ".mlo.lock"

_PROBE_PREFIX = ".mlo-write-test-"

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]
    try:
        import msvcrt
    except ImportError:
        msvcrt = None  # type: ignore[assignment]


def _reason(exc: OSError) -> str:
    """An OSError as a few words: 'Permission denied', 'Read-only file system', ..."""
    return exc.strerror or type(exc).__name__


def check_out_dir(path: str | os.PathLike, *, what: str = "output folder") -> Path:
    """Make sure ``path`` is a folder this process can write into; create it if absent.

    Meant to be called before any work, so that a wrong folder fails at once. The
    test is real: a temporary file is created in the folder and removed again
    (permission bits say nothing for root, a read-only mount or a full quota).

    Parameters
    ----------
    path : path-like
        The folder. Missing parents are created too.
    what : str, default "output folder"
        What the folder is for, used in the error message (e.g. ``"cache folder"``).

    Returns
    -------
    Path
        ``path`` as a Path.

    Raises
    ------
    MLOError
        With ``path`` set: when ``path`` exists and is not a folder, when it cannot
        be created (a parent is a file, no permission, read-only file system), or
        when no file can be created in it.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        msg = f"exists and is not a folder: it cannot be the {what}"
        raise MLOError(msg, path=path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a parent, or path itself since the test above, is a file
        msg = f"cannot create the {what}: a part of the path is a file, not a folder"
        raise MLOError(msg, path=path) from None
    except OSError as exc:
        msg = f"cannot create the {what} ({_reason(exc)})"
        raise MLOError(msg, path=path) from None
    try:
        fd, probe = tempfile.mkstemp(prefix=_PROBE_PREFIX, dir=path)
    except OSError as exc:
        msg = f"cannot write into the {what} ({_reason(exc)})"
        raise MLOError(msg, path=path) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return path


class OutDirLockedError(MLOError):
    """Another run holds the :class:`RunLock` of the output folder.

    Attributes
    ----------
    holder : dict
        What the lock file says of the holder: ``pid``, ``host``, ``started``
        (empty when it could not be read).
    """

    def __init__(self, message: str, *, holder: dict[str, Any], path: Path | None = None) -> None:
        self.holder = dict(holder)
        super().__init__(message, path=path)


# Locks held by this process, per thread: (lock file's real path, thread id) ->
# [file descriptor, depth]. A nested RunLock of the same folder in the same thread
# only counts; another thread (or process) opens the file anew and is refused.
_HELD: dict[tuple[str, int], list[int]] = {}
_HELD_GUARD = threading.Lock()


def _try_lock(fd: int) -> bool:
    """Lock ``fd`` exclusively without waiting; False when someone else holds it."""
    if fcntl is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                return False
            raise
        return True
    if msvcrt is not None:  # pragma: no cover - Windows: lock the first byte
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    return True  # pragma: no cover - no locking primitive at all: do not lock


def _unlock(fd: int) -> None:
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_UN)
    elif msvcrt is not None:  # pragma: no cover - Windows
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)


def _read_holder(path: Path) -> dict[str, Any]:
    try:
        holder = json.loads(path.read_text(encoding="utf-8") or "{}")
    except (OSError, ValueError):  # being written, or locked (Windows), or foreign
        return {}
    return holder if isinstance(holder, dict) else {}


class RunLock:
    """An exclusive lock on an output folder, held while a run writes to it.

    A context manager: ``with RunLock(out_dir): ...``. Entering takes an exclusive,
    non-blocking ``flock`` on ``out_dir/.mlo.lock`` (:data:`LOCK_FILE`) and writes
    the holder's pid, host and start time into it (JSON); leaving empties the file
    and releases the lock. A second run into the same folder is refused at once
    with :class:`OutDirLockedError` naming the holder. The operating system
    releases the lock when the holding process ends, however it ends (even by
    ``kill -9``), so no stale lock is ever left.

    Re-entrant within one thread: a nested ``RunLock`` of the same folder in the
    thread that holds it is a no-op, so both ``mlo run`` and
    :func:`pipeline.graph.run_survey` may take it. Another thread of the same
    process is refused like another process.

    Parameters
    ----------
    out_dir : path-like
        The output folder; created if absent, and checked (:func:`check_out_dir`)
        when the lock is taken.

    Notes
    -----
    ``flock`` may not be honoured across machines on a network file system (NFS,
    some SMB mounts): two runs on two hosts writing into one shared folder may
    then both get the lock. On Windows the lock is ``msvcrt.locking`` on the lock
    file's first byte, and the refusal may not be able to name the holder.
    """

    def __init__(self, out_dir: str | os.PathLike) -> None:
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / LOCK_FILE
        self._key: tuple[str, int] | None = None

    def __repr__(self) -> str:
        return f"RunLock({str(self.out_dir)!r}, held={self.held})"

    @property
    def held(self) -> bool:
        """Whether this object currently holds (or re-entered) the lock."""
        return self._key is not None

    def acquire(self) -> None:
        """Take the lock, or raise at once.

        Raises
        ------
        OutDirLockedError
            When another run (process or thread) holds the lock of the folder.
        MLOError
            When the folder fails :func:`check_out_dir`, or the lock file cannot be
            created or opened.
        RuntimeError
            When this object already holds the lock (use a new RunLock to nest).
        """
        if self._key is not None:
            msg = f"{self!r} is already held; nest a new RunLock instead"
            raise RuntimeError(msg)
        key = (os.path.realpath(self.path), threading.get_ident())
        with _HELD_GUARD:
            if key in _HELD:
                _HELD[key][1] += 1
                self._key = key
                return
            check_out_dir(self.out_dir)
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                msg = f"cannot create the run lock file ({_reason(exc)})"
                raise MLOError(msg, path=self.path) from None
            try:
                locked = _try_lock(fd)
            except BaseException:
                os.close(fd)
                raise
            if not locked:
                os.close(fd)
                holder = _read_holder(self.path)
                raise OutDirLockedError(self._refusal(holder), holder=holder)
            try:
                self._write_holder(fd)
            except BaseException:
                _unlock(fd)
                os.close(fd)
                raise
            _HELD[key] = [fd, 1]
            self._key = key

    def release(self) -> None:
        """Release the lock (or leave one level of nesting); a no-op when not held."""
        if self._key is None:
            return
        with _HELD_GUARD:
            entry = _HELD[self._key]
            entry[1] -= 1
            if entry[1] == 0:
                del _HELD[self._key]
                fd = entry[0]
                try:
                    with contextlib.suppress(OSError):
                        os.ftruncate(fd, 0)
                    _unlock(fd)
                finally:
                    os.close(fd)
            self._key = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()

    def _write_holder(self, fd: int) -> None:
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.now().astimezone().isoformat(sep=" ", timespec="seconds"),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "",
        }
        data = json.dumps(holder).encode("utf-8")
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, data)

    def _refusal(self, holder: dict[str, Any]) -> str:
        if {"pid", "host", "started"} <= set(holder):
            who = (
                f"another mlo run (pid {holder['pid']} on {holder['host']}, "
                f"started {holder['started']})"
            )
        else:
            who = "another mlo run"
        return f"{who} is writing to {self.out_dir}; wait for it or choose another --out"

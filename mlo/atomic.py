"""Atomic file writing: a file is either its old self or complete, never half written.

Every output of the project goes through here (the run's outputs, the cache,
``mlo detect`` / ``mlo classify`` files, simulated legs and their truth): a
temporary file is written in the destination's own folder and renamed over the
destination with :func:`os.replace`, which is atomic on one file system. A
killed process leaves the old file (or none) and at worst a temporary file whose
name starts with ``.`` and ends with ``.tmp``.

Unlike :func:`tempfile.mkstemp` (mode 0600), the temporary file is created with
mode 0666 less the process's umask, as :func:`open` creates files: outputs are
readable by colleagues on a shared server under the usual umask 022 (0644).

This module is the only one that calls :func:`os.replace`.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Literal

__all__ = ["atomic_path", "atomic_write", "move_into_place", "temporary_path"]

#: Suffix of the temporary files (``.<name>.<random>.tmp``).
TMP_SUFFIX = ".tmp"


def temporary_path(path: str | os.PathLike) -> Path:
    """Create an empty, unique temporary file beside ``path`` and return its path.

    Created with ``O_EXCL`` and mode 0666 (the umask applies), named
    ``.<name>.<random hex>.tmp`` in ``path``'s folder, which must exist.
    """
    path = Path(path)
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}{TMP_SUFFIX}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    msg = f"cannot create a temporary file beside {path}"  # pragma: no cover
    raise FileExistsError(msg)  # pragma: no cover


def move_into_place(source: str | os.PathLike, destination: str | os.PathLike) -> Path:
    """Rename ``source`` over ``destination`` atomically (same file system); return it."""
    os.replace(source, destination)
    return Path(destination)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write ``path``'s new content to; moved into place on success.

    For writers that take a file name (``np.savez``, ``DataFrame.to_csv``,
    ``Figure.savefig``, ``Dataset.to_netcdf``). On an exception the temporary file
    is removed and ``path`` is left as it was.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(folder / "a.txt") as tmp:
    ...     _ = tmp.write_text("done")
    >>> (folder / "a.txt").read_text()
    'done'
    """
    tmp = temporary_path(path)
    try:
        yield tmp
        move_into_place(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike,
    mode: Literal["w", "wb"] = "wb",
    *,
    encoding: str | None = None,
) -> Iterator[IO]:
    """An open file whose content replaces ``path`` when the block ends without error.

    Parameters
    ----------
    path : path-like
        The destination; its folder must exist.
    mode : {"wb", "w"}, default "wb"
    encoding : str, optional
        For text mode (default UTF-8).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_write(folder / "b.json", "w") as f:
    ...     _ = f.write("{}")
    >>> (folder / "b.json").read_text()
    '{}'
    """
    if mode not in ("w", "wb"):
        msg = f"mode must be one of ['w', 'wb'], got {mode!r}"
        raise ValueError(msg)
    if mode == "w" and encoding is None:
        encoding = "utf-8"
    with atomic_path(path) as tmp, open(tmp, mode, encoding=encoding) as fh:
        yield fh

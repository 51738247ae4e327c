"""The per-leg result cache: re-running a survey skips what is already done.

A cached result is keyed by

- the leg file's content (:func:`file_key`), and
- the hash of every configuration section the stage depends on
  (:meth:`pipeline.config.PipelineConfig.stage_hash`, :data:`pipeline.config.STAGE_DEPENDS`),
  which includes the software version (a new release invalidates every entry;
  someone changing the package's own code between runs passes ``--no-cache``).

- the leg id (results carry it),

so changing, say, a classification parameter reuses the cached detections and
re-runs only the classification, while changing a preprocessing parameter re-runs
every stage of every leg. Moving or copying the survey keeps its cache valid (the
key is the content, not the path or the modification time).

File identity (``hash`` of :class:`pipeline.config.CacheConfig`):

``"sampled"`` (default)
    SHA-256 of the file size and of 1 MiB at the start, at the end and at 14
    evenly spaced offsets: reads at most 16 MiB whatever the file size, so it costs
    milliseconds on multi-GB legs. An edit that keeps the size and touches none of
    the sampled bytes goes unnoticed; sonar files are written once and never edited
    in place, so this is the default.
``"full"``
    SHA-256 of every byte (about 1 s per GB).

Entries are pickles (protocol 5) written atomically (temporary file in the same
folder, then :func:`os.replace`), so a killed run never leaves a truncated entry;
an entry that cannot be read (older format, corrupt) is treated as missing and
replaced. The cache is meant for a trusted local folder: pickles must not be
loaded from untrusted sources.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any, Literal

__all__ = ["CACHE_FORMAT", "SAMPLE_BYTES", "StageCache", "file_key"]

#: Bumped whenever the layout of cached values changes.
CACHE_FORMAT = 3  # 2: per-leg warnings in the cached state; 3: Contact.object_ground_range_m

#: Bytes read at each sampled offset by ``file_key(..., mode="sampled")``.
SAMPLE_BYTES = 1 << 20
_N_SAMPLES = 16


def file_key(path: str | os.PathLike, *, mode: Literal["sampled", "full"] = "sampled") -> str:
    """The content key of a file (hex SHA-256).

    Parameters
    ----------
    path : path-like
    mode : {"sampled", "full"}, default "sampled"
        See the module docstring.

    Returns
    -------
    str
        64 hex digits.
    """
    if mode not in ("sampled", "full"):
        msg = f"mode must be one of ['sampled', 'full'], got {mode!r}"
        raise ValueError(msg)
    path = Path(path)
    size = path.stat().st_size
    digest = hashlib.sha256(f"{mode}:{size}:".encode())
    with path.open("rb") as fh:
        if mode == "full" or size <= _N_SAMPLES * SAMPLE_BYTES:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        else:
            last = size - SAMPLE_BYTES
            for i in range(_N_SAMPLES):
                fh.seek(last * i // (_N_SAMPLES - 1))
                digest.update(fh.read(SAMPLE_BYTES))
    return digest.hexdigest()


class StageCache:
    """Per-leg stage results under one folder.

    Parameters
    ----------
    root : path-like
        The cache folder (created on first store), e.g. ``out_dir/.cache``.
    enabled : bool, default True
        When False every lookup misses and nothing is stored.

    Notes
    -----
    An entry's file name is ``<stage>-<leg id>-<file key[:20]>-<stage hash>.pkl``. The object
    is small and picklable, so it travels to dask workers (which must see the same
    folder: a shared file system on a cluster).
    """

    def __init__(self, root: str | os.PathLike, *, enabled: bool = True) -> None:
        self.root = Path(root)
        self.enabled = bool(enabled)

    def __repr__(self) -> str:
        return f"StageCache({str(self.root)!r}, enabled={self.enabled})"

    def path(self, stage: str, key: str) -> Path:
        """Where the entry of ``stage`` under ``key`` lives."""
        return self.root / f"{stage}-{key}.pkl"

    @staticmethod
    def key(leg_id: str, file_hash: str, stage_hash: str) -> str:
        """The entry key: leg id, file content key and the stage's configuration hash.

        The leg id is part of the key because results carry it (contact ids): two
        copies of one file under different names are two legs.
        """
        return f"{leg_id}-{file_hash[:20]}-{stage_hash}"

    def has(self, stage: str, key: str) -> bool:
        """Whether an entry exists (it may still fail to load; see :meth:`load`)."""
        return self.enabled and self.path(stage, key).is_file()

    def load(self, stage: str, key: str) -> Any | None:
        """The cached value, or None when absent or unreadable (an unreadable entry is removed)."""
        if not self.enabled:
            return None
        path = self.path(stage, key)
        try:
            with path.open("rb") as fh:
                record = pickle.load(fh)
        except FileNotFoundError:
            return None
        except Exception:  # truncated, foreign or stale pickle: recompute and overwrite
            with contextlib.suppress(OSError):
                path.unlink()
            return None
        if (
            not isinstance(record, dict)
            or record.get("format") != CACHE_FORMAT
            or record.get("stage") != stage
            or record.get("key") != key
        ):
            return None
        return record["value"]

    def store(self, stage: str, key: str, value: Any) -> Path | None:
        """Store ``value`` atomically; return its path (None when the cache is disabled)."""
        if not self.enabled:
            return None
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.path(stage, key)
        record = {"format": CACHE_FORMAT, "stage": stage, "key": key, "value": value}
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=self.root)
        try:
            with os.fdopen(fd, "wb") as fh:
                pickle.dump(record, fh, protocol=5)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        return path

    def clear(self) -> int:
        """Remove every entry; return how many there were."""
        n = 0
        if self.root.is_dir():
            for entry in self.root.glob("*.pkl"):
                entry.unlink()
                n += 1
        return n

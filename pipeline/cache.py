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

Entry format: data, never code
------------------------------
An output folder may sit on a shared survey drive that others can write to, so a
cache entry must not be able to run code when it is read (a pickle can: loading
one calls whatever its ``__reduce__`` names). An entry is a NumPy ``.npz`` archive
read with ``allow_pickle=False``: a JSON header (format, stage, key, the leg's
file key), a JSON tree of the value, and one member per array. The tree holds
JSON's own values, non-finite floats, tuples, dicts with any such keys, NumPy
arrays and scalars of non-object dtypes, and dataclasses defined in the ``mlo``
and ``pipeline`` packages (rebuilt field by field, as pickle rebuilds them,
without calling their ``__init__``); anything else is refused when storing (the
result is then simply not cached) and when loading. The worst a planted or
corrupt entry can do is be read as a wrong result of the right shape for its
key, as a planted output file can.

Entries are written atomically (temporary file in the same folder, then
:func:`os.replace`), so a killed run never leaves a truncated entry. An entry that
cannot be read, is of another format version (an older release's) or belongs to
another key is a miss and is removed, both when a run is planned
(:meth:`StageCache.has`) and when it is loaded.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib
import json
import math
import os
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mlo.atomic import atomic_write

__all__ = [
    "CACHE_FORMAT",
    "SAMPLE_BYTES",
    "CacheCodecError",
    "StageCache",
    "decode",
    "encode",
    "file_key",
]

#: Bumped whenever the layout of cached values changes.
#: 2: per-leg warnings in the cached state; 3: Contact.object_ground_range_m;
#: 4: .npz entries of data only (no pickles), leg ids hashed in the file name;
#: 5: Contact.estimates, mine_log_lr, time, file_ping; ClassFit.factors, skip_code;
#: 6: Contact.seabed, seabed_complexity; the leg's detection record.
CACHE_FORMAT = 6

#: Bytes read at each sampled offset by ``file_key(..., mode="sampled")``.
SAMPLE_BYTES = 1 << 20
_N_SAMPLES = 16

#: Packages whose dataclasses an entry may hold.
_TRUSTED_PACKAGES = ("mlo", "pipeline")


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


# ----------------------------------------------------------------------------- codec


class CacheCodecError(TypeError):
    """A value the cache format cannot hold, or an entry that is not of that format."""


def encode(value: Any) -> tuple[Any, list[np.ndarray]]:
    """A value as a JSON-able tree and the arrays it refers to (see the module docstring).

    Raises
    ------
    CacheCodecError
        On a value of a type the format does not hold.
    """
    arrays: list[np.ndarray] = []
    return _encode(value, arrays), arrays


def _encode(obj: Any, arrays: list[np.ndarray]) -> Any:
    # Exact types, not isinstance: a subclass (an IntEnum, a str subclass) would be
    # read back as its base class, which is not the value that was stored.
    kind = type(obj)
    if obj is None or kind in (bool, str, int):
        return obj
    if kind is float:
        return obj if math.isfinite(obj) else {"$": "float", "v": repr(obj)}
    if kind is list:
        return [_encode(v, arrays) for v in obj]
    if kind is tuple:
        return {"$": "tuple", "v": [_encode(v, arrays) for v in obj]}
    if kind is dict:
        if all(type(k) is str for k in obj) and "$" not in obj:
            return {k: _encode(v, arrays) for k, v in obj.items()}
        return {
            "$": "dict",
            "v": [[_encode(k, arrays), _encode(v, arrays)] for k, v in obj.items()],
        }
    if kind is np.ndarray or isinstance(obj, np.generic):
        array = np.asarray(obj)
        if array.dtype.hasobject:
            msg = "arrays of Python objects cannot be cached"
            raise CacheCodecError(msg)
        arrays.append(array)
        return {"$": "array" if kind is np.ndarray else "scalar", "i": len(arrays) - 1}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        name = f"{kind.__module__}:{kind.__qualname__}"
        _trusted_dataclass(name)  # refuse now what could not be read back
        fields = {f.name: _encode(getattr(obj, f.name), arrays) for f in dataclasses.fields(obj)}
        return {"$": "dataclass", "type": name, "v": fields}
    msg = f"values of type {kind.__module__}.{kind.__qualname__} cannot be cached"
    raise CacheCodecError(msg)


def decode(tree: Any, arrays: Any) -> Any:
    """The value :func:`encode` made ``tree`` and ``arrays`` from.

    ``arrays`` is indexable by position (a list, or a mapping of ``"a<i>"`` members).

    Raises
    ------
    CacheCodecError
        On a tree that :func:`encode` cannot have made, or a dataclass outside
        the ``mlo`` and ``pipeline`` packages.
    """
    return _decode(tree, arrays)


def _decode(tree: Any, arrays: Any) -> Any:
    if tree is None or type(tree) in (bool, str, int, float):
        return tree
    if type(tree) is list:
        return [_decode(v, arrays) for v in tree]
    if type(tree) is not dict:
        msg = f"unexpected {type(tree).__name__} in a cache entry"
        raise CacheCodecError(msg)
    tag = tree.get("$")
    if tag is None:
        return {k: _decode(v, arrays) for k, v in tree.items()}
    if tag == "float":
        value = float(tree["v"])
        if math.isfinite(value):
            msg = f"finite float {value!r} stored as non-finite"
            raise CacheCodecError(msg)
        return value
    if tag == "tuple":
        return tuple(_decode(v, arrays) for v in tree["v"])
    if tag == "dict":
        return {_decode(k, arrays): _decode(v, arrays) for k, v in tree["v"]}
    if tag in ("array", "scalar"):
        array = arrays[tree["i"]] if isinstance(arrays, list) else arrays[f"a{tree['i']}"]
        return array[()] if tag == "scalar" else array
    if tag == "dataclass":
        cls = _trusted_dataclass(tree["type"])
        names = {f.name for f in dataclasses.fields(cls)}
        if set(tree["v"]) != names:
            msg = f"fields of {tree['type']} in the entry are not the class's"
            raise CacheCodecError(msg)
        obj = object.__new__(cls)  # as pickle rebuilds an object: fields set, __init__ not run
        for key, value in tree["v"].items():
            object.__setattr__(obj, key, _decode(value, arrays))
        return obj
    msg = f"unknown tag {tag!r} in a cache entry"
    raise CacheCodecError(msg)


def _trusted_dataclass(name: str) -> type:
    """The dataclass ``module:qualname`` of the ``mlo`` or ``pipeline`` packages."""
    module, _, qualname = str(name).partition(":")
    if module.split(".")[0] not in _TRUSTED_PACKAGES or not qualname:
        msg = f"{name}: only dataclasses of the {list(_TRUSTED_PACKAGES)} packages are cached"
        raise CacheCodecError(msg)
    try:
        obj: Any = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        msg = f"{name}: no such class"
        raise CacheCodecError(msg) from None
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
        msg = f"{name} is not a dataclass"
        raise CacheCodecError(msg)
    return obj


# ----------------------------------------------------------------------------- the cache


def _json_member(value: Any) -> np.ndarray:
    return np.frombuffer(json.dumps(value, allow_nan=False).encode(), dtype=np.uint8)


def _read_json_member(archive: Any, name: str) -> Any:
    member = archive[name]
    if member.dtype != np.uint8 or member.ndim != 1:
        msg = f"member {name} is not JSON text"
        raise CacheCodecError(msg)
    return json.loads(member.tobytes().decode())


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
    An entry's file name is ``<stage>-<key>.npz`` with the key of :meth:`key`. The
    object is small and picklable, so it travels to dask workers (which must see
    the same folder: a shared file system on a cluster).
    """

    def __init__(self, root: str | os.PathLike, *, enabled: bool = True) -> None:
        self.root = Path(root)
        self.enabled = bool(enabled)

    def __repr__(self) -> str:
        return f"StageCache({str(self.root)!r}, enabled={self.enabled})"

    def path(self, stage: str, key: str) -> Path:
        """Where the entry of ``stage`` under ``key`` lives."""
        return self.root / f"{stage}-{key}.npz"

    @staticmethod
    def key(leg_id: str, file_hash: str, stage_hash: str) -> str:
        """The entry key: leg id, file content key and the stage's configuration hash.

        The leg id is part of the key because results carry it (contact ids): two
        copies of one file under different names are two legs. It enters as a hash,
        so a leg id that is a relative path (``a/leg_00``) is still one file name.
        """
        leg = hashlib.sha256(leg_id.encode()).hexdigest()[:12]
        return f"{leg}-{file_hash[:20]}-{stage_hash}"

    def _header(self, archive: Any, stage: str, key: str) -> dict[str, Any]:
        header = _read_json_member(archive, "header")
        if (
            not isinstance(header, dict)
            or header.get("format") != CACHE_FORMAT
            or header.get("stage") != stage
            or header.get("key") != key
        ):
            msg = "entry of another format, stage or key"
            raise CacheCodecError(msg)
        return header

    def _discard(self, path: Path) -> None:
        with contextlib.suppress(OSError):
            path.unlink()

    def _read(self, stage: str, key: str, *, value: bool) -> tuple[bool, Any]:
        """``(True, the value or True for the header only)``, or ``(False, why not)``.

        An entry that cannot be read (truncated, foreign, stale or planted) is
        removed: it is a miss, replaced when the stage's result is stored again.
        """
        if not self.enabled:
            return False, "the cache is off"
        path = self.path(stage, key)
        for attempt in range(2):
            try:
                with path.open("rb") as fh, np.load(fh, allow_pickle=False) as archive:
                    self._header(archive, stage, key)
                    tree = _read_json_member(archive, "tree") if value else None
                    return True, decode(tree, archive) if value else True
            except FileNotFoundError:
                return False, "no such entry"
            except OSError as exc:  # the file system's trouble, not the entry's: kept
                if attempt:
                    return False, f"not readable now, kept ({type(exc).__name__}: {exc})"
            except Exception as exc:  # whatever the file holds, reading it is only ever a miss
                if attempt:
                    self._discard(path)
                    return False, f"unreadable, removed ({type(exc).__name__}: {exc})"
            # once more: a file replaced while it was opened reads whole the second time
        return False, "unreachable"  # pragma: no cover

    def probe(self, stage: str, key: str) -> tuple[bool, str]:
        """``(readable, why not)`` of an entry's header (an unreadable one is removed)."""
        found, why = self._read(stage, key, value=False)
        return found, "" if found else why

    def has(self, stage: str, key: str) -> bool:
        """Whether a readable entry of this format exists (one that is not is removed).

        Reads the entry's header only. The entry may still vanish or change before
        it is loaded; see :meth:`load`.
        """
        return self._read(stage, key, value=False)[0]

    def load(self, stage: str, key: str) -> Any | None:
        """The cached value, or None when absent or unreadable (an unreadable entry is removed)."""
        return self.read(stage, key)[0]

    def read(self, stage: str, key: str) -> tuple[Any | None, str]:
        """``(value, "")``, or ``(None, why)`` when absent or unreadable (then removed).

        ``why`` names the problem ("no such entry", or the error an unreadable
        entry gave), for a caller that reports the miss.
        """
        found, value = self._read(stage, key, value=True)
        return (value, "") if found else (None, value)

    def store(self, stage: str, key: str, value: Any) -> Path | None:
        """Store ``value`` atomically; return its path.

        None when the cache is disabled, when the value holds something the format
        cannot (see the module docstring) or when the entry cannot be written (disk
        full, folder gone): that result is then not cached, and the run goes on.
        """
        if not self.enabled:
            return None
        try:
            tree, arrays = encode(value)
        except CacheCodecError:
            return None
        members = {f"a{i}": a for i, a in enumerate(arrays)}
        members["header"] = _json_member({"format": CACHE_FORMAT, "stage": stage, "key": key})
        members["tree"] = _json_member(tree)
        path = self.path(stage, key)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            with atomic_write(path) as fh:
                np.savez(fh, **members)
        except OSError:
            return None
        return path

    def clear(self) -> int:
        """Remove every entry (and those of older releases); return how many there were."""
        n = 0
        if self.root.is_dir():
            for pattern in ("*.npz", "*.pkl"):
                for entry in self.root.glob(pattern):
                    entry.unlink()
                    n += 1
        return n

"""Fuzzed XTF files: truncated, bit-flipped and header-mangled copies of good legs.

``python -m benchmarks fuzz [--quick]`` makes fuzzed copies (seeded) of the real
Scotsman leg (when ``../shared/data`` is present) and of a small simulated leg
written by :func:`mlo.io.write_xtf`, opens each with :func:`mlo.io.open_xtf` and
reads its intensity, each file in a separate worker process with a time limit, and
prints the counts: files tried, clean opens (the mutation hit nothing the reader
checks, e.g. sample bytes), errors by kind (exception class and the first words of
the problem), crashes (an exception that is not an :class:`~mlo.errors.MLOError`,
or the worker process dying) and hangs (no answer within the time limit).

The mutations (:func:`mutate`):

- ``truncate``: the file cut at a random length (within the file header, a ping
  header or the samples);
- ``bitflip``: 1 to 16 random bits flipped anywhere in the file;
- ``header``: 1 to 8 random bytes overwritten inside the 1024-byte file header
  or inside a ping's 256-byte header (the first ping's or a random ping's), with
  random bytes or extreme values (0x00, 0xff, 0x7f).

The test ``tests/test_fuzz.py`` uses the same functions on a few files and also
feeds fuzzed files to ``mlo run`` in one batch with good legs.
"""

from __future__ import annotations

import multiprocessing as mp
import re
import shutil
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SCOTSMAN = DATA / "scotsman" / "scotsman-iver2.xtf"
MUTATIONS = ("truncate", "bitflip", "header")
#: XTF packet layout: 1024-byte file header, then packets that start with 0xFACE.
FILE_HEADER_BYTES = 1024
PING_HEADER_BYTES = 256


def packet_offsets(data: bytes) -> np.ndarray:
    """Byte offsets of the packets after the file header (their 0xFACE magic number)."""
    arr = np.frombuffer(data, dtype=np.uint8)
    hits = np.flatnonzero((arr[:-1] == 0xCE) & (arr[1:] == 0xFA))
    return hits[hits >= FILE_HEADER_BYTES]


def mutate(data: bytes, kind: str, rng: np.random.Generator) -> bytes:
    """A fuzzed copy of an XTF file's bytes.

    Parameters
    ----------
    data : bytes
        A good XTF file.
    kind : {"truncate", "bitflip", "header"}
        See the module docstring.
    rng : numpy.random.Generator

    Returns
    -------
    bytes
        The mutated file (never equal to ``data`` for "truncate" and "bitflip").
    """
    if kind not in MUTATIONS:
        msg = f"kind must be one of {list(MUTATIONS)}, got {kind!r}"
        raise ValueError(msg)
    buf = bytearray(data)
    if kind == "truncate":
        # half the cuts in the first few packets, where the reader decides most
        if rng.random() < 0.5:
            n = int(rng.integers(0, min(len(buf), 8 * FILE_HEADER_BYTES)))
        else:
            n = int(rng.integers(0, len(buf)))
        return bytes(buf[:n])
    if kind == "bitflip":
        pos = rng.integers(0, len(buf), size=int(rng.integers(1, 17)))
        bits = rng.integers(0, 8, size=pos.size)
        for p, b in zip(pos.tolist(), bits.tolist(), strict=True):
            buf[p] ^= 1 << b
        return bytes(buf)
    offsets = packet_offsets(data)
    where = rng.integers(3)
    if where == 0 or offsets.size == 0:
        start, span = 0, FILE_HEADER_BYTES
    else:
        first = offsets[0] if where == 1 else offsets[int(rng.integers(offsets.size))]
        start, span = int(first), PING_HEADER_BYTES
    pos = start + rng.integers(0, span, size=int(rng.integers(1, 9)))
    pos = pos[pos < len(buf)]
    if rng.random() < 0.5:
        values = rng.integers(0, 256, size=pos.size)
    else:
        values = rng.choice(np.array([0x00, 0xFF, 0x7F]), size=pos.size)
    for p, v in zip(pos.tolist(), values.tolist(), strict=True):
        buf[p] = v
    return bytes(buf)


def simulated_leg_bytes(folder: Path) -> Path:
    """A small simulated leg written as XTF (a 30 m line with two objects)."""
    import dataclasses

    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = dataclasses.replace(
        survey_spec(seed=3, legs=1, objects=2),
        line_length_m=30.0,
        object_area_m=(10.0, 8.0),
        min_separation_m=5.0,
    )
    result = simulate_survey(spec, folder)
    return Path(result.paths[0])


def open_and_read(path: str, *, downstream: bool = False) -> tuple[str, str, str]:
    """Open a file with :func:`mlo.io.open_xtf` and read all its intensity.

    With ``downstream``, a file that opens is also preprocessed and searched for
    contacts (:func:`mlo.preprocess.preprocess`, :func:`mlo.extract.find_contacts`),
    as ``mlo run`` does next: a header value that the reader accepts must not make a
    later stage fail with anything but an :class:`~mlo.errors.MLOError`.

    Returns
    -------
    (status, type, message)
        status "ok" (a valid Leg, finite intensity), "error" (an
        :class:`~mlo.errors.MLOError`) or "crash" (any other exception, message with the
        traceback's last lines; or a returned leg that fails :func:`mlo.leg.validate_leg`
        or has non-finite intensity).
    """
    import warnings

    from mlo.errors import LegValidationError, MLOError
    from mlo.io import open_xtf
    from mlo.leg import validate_leg

    try:
        with warnings.catch_warnings():
            # repair warnings (navigation interpolated, ...) are expected on fuzzed files
            warnings.simplefilter("ignore")
            leg = open_xtf(path)
            values = leg["intensity"].values
        if not np.isfinite(values).all():
            return "crash", "NonFinite", "open_xtf returned non-finite intensity"
        try:
            validate_leg(leg)
        except LegValidationError as exc:  # open_xtf must never return an invalid Leg
            return "crash", "InvalidLeg", str(exc)
        if downstream:
            from mlo.extract import find_contacts
            from mlo.preprocess import preprocess

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                contacts = find_contacts(preprocess(leg).load())
            return "ok", "", f"{len(contacts)} contacts"
        return "ok", "", ""
    except MLOError as exc:
        return "error", type(exc).__name__, str(exc)
    except Exception as exc:  # anything else is a crash: the benchmark counts it
        tb = traceback.format_exc().strip().splitlines()
        return "crash", type(exc).__name__, f"{exc} | " + " | ".join(tb[-3:])


def _worker(conn: Any) -> None:
    while True:
        job = conn.recv()
        if job is None:
            return
        conn.send(open_and_read(job[0], downstream=job[1]))


class Runner:
    """One worker process that opens files; restarted after a hang or a death.

    Parameters
    ----------
    timeout_s : float
        Time limit per file, seconds.
    """

    def __init__(self, *, timeout_s: float = 30.0) -> None:
        self.timeout_s = timeout_s
        self._ctx = mp.get_context("spawn")
        self._proc: Any = None
        self._conn: Any = None

    def _start(self) -> None:
        parent, child = self._ctx.Pipe()
        self._proc = self._ctx.Process(target=_worker, args=(child,), daemon=True)
        self._proc.start()
        self._conn = parent

    def _stop(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()
        self._proc = None

    def run(self, path: Path, *, downstream: bool = False) -> tuple[str, str, str, float]:
        """(status, type, message, seconds) of :func:`open_and_read`; adds "hang" and "crash"
        for a worker that does not answer in time or dies."""
        if self._proc is None or not self._proc.is_alive():
            self._start()
            # the first call also imports the package: not counted against the file
            self._conn.send((str(SCOTSMAN if SCOTSMAN.exists() else path), False))
            if not self._conn.poll(120.0):
                self._stop()
                return "hang", "Startup", "worker did not start", 120.0
            self._conn.recv()
        t0 = time.perf_counter()
        self._conn.send((str(path), downstream))
        try:
            ready = self._conn.poll(self.timeout_s)
            if not ready:
                self._stop()
                return "hang", "Timeout", f"no answer in {self.timeout_s} s", self.timeout_s
            status, kind, message = self._conn.recv()
        except (EOFError, ConnectionError):
            code = self._proc.exitcode if self._proc is not None else None
            self._stop()
            return "crash", "WorkerDied", f"exit code {code}", time.perf_counter() - t0
        return status, kind, message, time.perf_counter() - t0

    def close(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._conn.send(None)
            self._proc.join(5.0)
        self._stop()


def error_kind(kind: str, message: str, path: Path, n_words: int = 5) -> str:
    """Exception class and the first words of the problem (file name removed)."""
    problem = message.replace(f"{path}: ", "").replace(str(path), "<file>")
    problem = re.sub(r"[-+]?\d[\d.,e+-]*", "N", problem)  # numbers differ per file
    return f"{kind}: " + " ".join(problem.split()[:n_words])


def fuzz_files(
    sources: dict[str, bytes], n: int, folder: Path, rng: np.random.Generator
) -> list[tuple[str, str, Path]]:
    """Write ``n`` fuzzed files (round robin over sources and mutations) into ``folder``."""
    out = []
    names = sorted(sources)
    for i in range(n):
        src = names[i % len(names)]
        kind = MUTATIONS[(i // len(names)) % len(MUTATIONS)]
        path = folder / f"fuzz_{i:03d}_{src}_{kind}.xtf"
        path.write_bytes(mutate(sources[src], kind, rng))
        out.append((src, kind, path))
    return out


def short_legs(data: bytes, folder: Path, name: str, cuts: tuple[int, ...]) -> list[str]:
    """Files cut exactly at packet boundaries (valid, short XTF) through open, preprocess, detect.

    Returns one line per cut: the number of packets kept, the pings opened and the
    outcome of :func:`mlo.extract.find_contacts` (contacts, an MLOError, or any other
    exception, which the run summary then reports with a traceback).
    """
    import warnings

    from mlo.errors import MLOError
    from mlo.extract import find_contacts
    from mlo.io import open_xtf
    from mlo.preprocess import preprocess

    offsets = packet_offsets(data)
    lines = []
    for k in cuts:
        if k >= offsets.size:
            continue
        path = folder / f"{name}_cut{k}.xtf"
        path.write_bytes(data[: offsets[k]])
        n_pings, outcome = 0, ""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                leg = open_xtf(path)
                n_pings = leg.sizes["ping"]
                contacts = find_contacts(preprocess(leg).load())
            outcome = f"ok, {len(contacts)} contacts"
        except MLOError as exc:
            outcome = f"clear error {type(exc).__name__}: {str(exc)[:90]}"
        except Exception as exc:  # the gap this section measures
            outcome = f"NOT AN MLOError: {type(exc).__name__}: {str(exc)[:90]}"
        lines.append(f"    {name:10s} {k:4d} packets  {n_pings:4d} pings  {outcome}")
    return lines


def main(quick: bool = False) -> None:
    """Fuzz open_xtf and print the counts (``quick``: 24 files, else 1000)."""
    n = 24 if quick else 1000
    timeout = 30.0
    rng = np.random.default_rng(20261214)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sources = {}
        if SCOTSMAN.exists():
            shutil.copy(SCOTSMAN, folder / "scotsman.xtf")
            sources["scotsman"] = (folder / "scotsman.xtf").read_bytes()
        else:
            print(f"  {SCOTSMAN} absent: simulated leg only")
        sim_dir = folder / "sim"
        sim_dir.mkdir()
        sources["simulated"] = simulated_leg_bytes(sim_dir).read_bytes()
        files = fuzz_files(sources, n, folder, rng)
        cuts = (2, 12, 40) if quick else (1, 2, 5, 12, 31, 33, 40, 80)
        short = [line for k, v in sources.items() for line in short_legs(v, folder, k, cuts)]
        runner = Runner(timeout_s=timeout)
        counts: Counter[str] = Counter()
        kinds: Counter[str] = Counter()
        by_mutation: Counter[tuple[str, str, str]] = Counter()
        crashes, slowest = [], 0.0
        opened: list[tuple[str, Path]] = []
        down: Counter[str] = Counter()
        down_kinds: Counter[str] = Counter()
        t0 = time.perf_counter()
        try:
            for src, mutation, path in files:
                status, kind, message, sec = runner.run(path)
                slowest = max(slowest, sec)
                counts[status] += 1
                by_mutation[(src, mutation, status)] += 1
                if status == "error":
                    kinds[error_kind(kind, message, path)] += 1
                elif status in ("crash", "hang"):
                    crashes.append((path.name, status, kind, message))
                else:
                    opened.append((src, path))
            total = time.perf_counter() - t0
            # files the reader accepted, on through preprocessing and detection
            limit = {"simulated": 2, "scotsman": 1} if quick else {"simulated": 60, "scotsman": 15}
            chosen = [
                p
                for src in sorted(sources)
                for p in [q for s_, q in opened if s_ == src][: limit[src]]
            ]
            runner.timeout_s = 2 * timeout
            for path in chosen:
                status, kind, message, sec = runner.run(path, downstream=True)
                down[status] += 1
                if status == "error":
                    down_kinds[error_kind(kind, message, path)] += 1
                elif status in ("crash", "hang"):
                    crashes.append((path.name, f"downstream {status}", kind, message))
        finally:
            runner.close()
    print(
        f"fuzzed XTF files: {n} tried (made from: {', '.join(sorted(sources))}), "
        f"each opened and read in a worker process, time limit {timeout:.0f} s per file"
    )
    print(
        f"  opened cleanly {counts['ok']} (mutation in sample bytes or unused fields), "
        f"clear errors {counts['error']}, crashes {counts['crash']}, hangs {counts['hang']}; "
        f"slowest file {slowest:.2f} s, total {total:.1f} s"
    )
    print("  by source and mutation (ok / error / crash / hang):")
    for src in sorted(sources):
        for m in MUTATIONS:
            cells = " / ".join(
                str(by_mutation[(src, m, st)]) for st in ("ok", "error", "crash", "hang")
            )
            print(f"    {src:10s} {m:9s} {cells}")
    print("  errors by kind (exception: first words of the problem):")
    for k, v in kinds.most_common():
        print(f"    {v:4d}  {k}")
    print(
        f"  fuzzed files that opened, on through preprocess + find_contacts (time limit "
        f"{2 * timeout:.0f} s): {sum(down.values())} tried, ok {down['ok']}, clear errors "
        f"{down['error']}, crashes {down['crash']}, hangs {down['hang']}"
    )
    for k, v in down_kinds.most_common():
        print(f"    {v:4d}  {k}")
    print(
        "  files cut exactly at a packet boundary (valid short XTF): open, preprocess, "
        "find_contacts"
    )
    for line in short:
        print(line)
    for name, status, kind, message in crashes:
        print(f"  {status.upper()} {name}: {kind}: {message[:300]}")

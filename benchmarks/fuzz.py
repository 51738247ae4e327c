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

Besides the random mutations, :data:`HEADER_CASES` rewrites every ping of each
source with plausible-looking but wrong header values (:func:`header_cases`): slant
ranges of 10 km, 30 km and 1e7 m with a TimeDelay that keeps the samples on the
last few metres (a 2 MB file that once asked preprocessing for 5 GB), the same with
pings slow enough for the range, sample counts larger than the packets, the full
sound speed where XTF stores half, duplicated, whole-second, equal and reversed ping
times, and an altitude of 0 on every ping. Each is opened, preprocessed and searched
for contacts in the worker and must end as its table entry says: a clear error
(``"error"``) or a leg that opens with a repair warning (``"warning"``), never a
crash or a hang, with the worker's peak RSS printed after each.

The test ``tests/test_fuzz.py`` uses the same functions on a few files and also
feeds fuzzed files to ``mlo run`` in one batch with good legs.
"""

from __future__ import annotations

import multiprocessing as mp
import re
import shutil
import struct
import tempfile
import time
import traceback
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._rss import peak_rss_mb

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


def rewrite_pings(data: bytes, *, ping: Any = None, chan: Any = None) -> bytes:
    """A copy of an XTF file's bytes with its sonar ping headers edited in place.

    ``ping(i, header)`` and ``chan(i, c, channel_header)`` are called for the i-th sonar
    ping (and its c-th channel) with numpy records (``mlo.io.xtf.PING_HEADER_DTYPE``,
    ``PING_CHAN_DTYPE``) that write through to the copy.
    """
    import ctypes

    import pyxtf

    from mlo.io.xtf import PING_CHAN_DTYPE, PING_CHAN_SIZE, PING_HEADER_DTYPE

    buf = bytearray(data)
    info_at = pyxtf.XTFFileHeader.ChanInfo.offset
    info_size = ctypes.sizeof(pyxtf.XTFChanInfo)
    bps_at = pyxtf.XTFChanInfo.BytesPerSample.offset
    pos, i = FILE_HEADER_BYTES, 0
    while pos + 14 <= len(buf):
        _magic, kind, _sub, n_chans, n_bytes = struct.unpack_from("<HBBH4xI", buf, pos)
        if n_bytes < 14:
            break
        if kind == 0:  # sonar
            if ping is not None:
                ping(i, np.ndarray((), PING_HEADER_DTYPE, buffer=buf, offset=pos))
            off = pos + PING_HEADER_BYTES
            for c in range(n_chans):
                header = np.ndarray((), PING_CHAN_DTYPE, buffer=buf, offset=off)
                number, n_samples = int(header["ChannelNumber"]), int(header["NumSamples"])
                bps = buf[info_at + number * info_size + bps_at] if number < 6 else 0
                if chan is not None:
                    chan(i, c, header)
                off += PING_CHAN_SIZE + n_samples * bps
            i += 1
        pos += n_bytes
    return bytes(buf)


_TIME_FIELDS = ("Year", "Month", "Day", "Hour", "Minute", "Second", "HSeconds")


def _ping_times(data: bytes) -> np.ndarray:
    """datetime64[ns] of every sonar ping (Year..HSeconds)."""
    fields: list[tuple[int, ...]] = []
    rewrite_pings(data, ping=lambda _i, h: fields.append(tuple(int(h[k]) for k in _TIME_FIELDS)))
    out = []
    for y, mo, d, hh, mi, ss, cs in fields:
        day = np.datetime64(f"{y:04d}-{mo:02d}-{d:02d}", "ns")
        out.append(day + np.timedelta64(((hh * 60 + mi) * 60 + ss) * 100 + cs, "10ms"))
    return np.array(out, dtype="datetime64[ns]")


def _set_time(header: np.ndarray, t: np.datetime64) -> None:
    moment = t.astype("datetime64[us]").item()
    values = (
        moment.year,
        moment.month,
        moment.day,
        moment.hour,
        moment.minute,
        moment.second,
        moment.microsecond // 10_000,
    )
    for name, value in zip(_TIME_FIELDS, values, strict=True):
        header[name] = value


def _far_range(slant_range: float, window_m: float | None):
    """A channel-header edit: SlantRange ``slant_range``, TimeDelay keeping ``window_m``."""

    def chan(_i: int, _c: int, header: np.ndarray) -> None:
        old = float(header["SlantRange"])
        header["SlantRange"] = slant_range
        width = old if window_m is None else window_m
        header["TimeDelay"] = 2.0 * (slant_range - width) / 1500.0

    return chan


def _with_times(times: np.ndarray):
    return lambda i, header: _set_time(header, times[i])


#: name -> (what the headers claim, the outcome required: "error" or "warning").
HEADER_CASES: dict[str, tuple[str, str]] = {
    "range_10km": ("SlantRange 10 km, TimeDelay keeping the recorded window", "error"),
    "range_30km": ("SlantRange 30 km, TimeDelay keeping the recorded window", "error"),
    "range_1e7m": ("SlantRange 1e7 m, TimeDelay keeping the recorded window", "error"),
    "range_10km_no_delay": ("SlantRange 10 km, TimeDelay 0", "error"),
    "range_10km_slow_pings": ("SlantRange 10 km (last 30 m recorded), pings 14 s apart", "error"),
    "samples_huge": ("NumSamples 2**31 on every channel", "error"),
    "sound_full": ("SoundVelocity 1500 (the full speed; XTF stores half)", "warning"),
    "times_duplicated": ("every second ping repeats the time of the one before", "warning"),
    "times_whole_seconds": ("HSeconds 0 on every ping", "warning"),
    "times_equal": ("every ping at the same time", "error"),
    "times_reversed": ("ping times in reverse order", "error"),
    "altitude_zero": ("SensorPrimaryAltitude 0 on every ping", "warning"),
}


def header_cases(data: bytes) -> dict[str, bytes]:
    """The files of :data:`HEADER_CASES` made from one good XTF file's bytes."""
    times = _ping_times(data)
    n = times.size
    pairs = times[np.arange(n) // 2 * 2]
    whole = times.astype("datetime64[s]").astype("datetime64[ns]")
    slow = times[0] + np.arange(n) * np.timedelta64(14, "s")

    def set_field(name: str, value: float):
        def edit(_i: int, header: np.ndarray) -> None:
            header[name] = value

        return edit

    def samples(_i: int, _c: int, header: np.ndarray) -> None:
        header["NumSamples"] = 2**31

    out = {
        "range_10km": rewrite_pings(data, chan=_far_range(1e4, None)),
        "range_30km": rewrite_pings(data, chan=_far_range(3e4, None)),
        "range_1e7m": rewrite_pings(data, chan=_far_range(1e7, None)),
        "range_10km_no_delay": rewrite_pings(
            data, chan=lambda _i, _c, h: h.__setitem__("SlantRange", 1e4)
        ),
        "range_10km_slow_pings": rewrite_pings(
            data, ping=_with_times(slow), chan=_far_range(1e4, 30.0)
        ),
        "samples_huge": rewrite_pings(data, chan=samples),
        "sound_full": rewrite_pings(data, ping=set_field("SoundVelocity", 1500.0)),
        "times_duplicated": rewrite_pings(data, ping=_with_times(pairs)),
        "times_whole_seconds": rewrite_pings(data, ping=_with_times(whole)),
        "times_equal": rewrite_pings(data, ping=_with_times(np.full(n, times[n // 2]))),
        "times_reversed": rewrite_pings(data, ping=_with_times(times[::-1])),
        "altitude_zero": rewrite_pings(data, ping=set_field("SensorPrimaryAltitude", 0.0)),
    }
    assert set(out) == set(HEADER_CASES)
    return out


def run_header_cases(
    sources: dict[str, bytes], folder: Path, runner: Runner
) -> list[tuple[str, str, str, str, str, float, bool]]:
    """Every :data:`HEADER_CASES` file of every source through open, preprocess, detection.

    Returns
    -------
    list of (source, case, expected, status, message, peak RSS MB, as expected)
        ``status`` as :meth:`Runner.run`, with "ok" split into "warning" (the leg
        opened with a repair warning) and "ok"; the peak RSS is the worker's
        high-water mark after the case.
    """
    rows = []
    for src in sorted(sources):
        for case, data in header_cases(sources[src]).items():
            path = folder / f"header_{src}_{case}.xtf"
            path.write_bytes(data)
            status, kind, message, _sec = runner.run(path, downstream=True)
            if status == "ok":
                status = "warning" if "warn:" in message else "ok"
            expected = HEADER_CASES[case][1]
            good = status == expected and (status != "error" or path.name in message)
            text = f"{kind}: {message}" if kind else message
            rows.append((src, case, expected, status, text, runner.last_peak_mb, good))
            path.unlink()
    return rows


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
        status "ok" (a valid Leg, finite intensity; message: its open warnings, each
        prefixed "warn: ", and with ``downstream`` the contacts found), "error" (an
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
        notes = [f"warn: {w}" for w in str(leg.attrs.get("open_warnings", "")).split("\n") if w]
        if downstream:
            from mlo.extract import find_contacts
            from mlo.preprocess import preprocess

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                contacts = find_contacts(preprocess(leg).load())
            notes.append(f"{len(contacts)} contacts")
        return "ok", "", " | ".join(notes)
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
        conn.send((*open_and_read(job[0], downstream=job[1]), peak_rss_mb()))


class Runner:
    """One worker process that opens files; restarted after a hang or a death.

    Parameters
    ----------
    timeout_s : float
        Time limit per file, seconds.

    Attributes
    ----------
    last_peak_mb : float
        The worker's peak RSS (its high-water mark, MB) after the last file; NaN
        when the worker died or hung.
    """

    def __init__(self, *, timeout_s: float = 30.0) -> None:
        self.timeout_s = timeout_s
        self.last_peak_mb = float("nan")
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
        self.last_peak_mb = float("nan")
        self._conn.send((str(path), downstream))
        try:
            ready = self._conn.poll(self.timeout_s)
            if not ready:
                self._stop()
                return "hang", "Timeout", f"no answer in {self.timeout_s} s", self.timeout_s
            status, kind, message, self.last_peak_mb = self._conn.recv()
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


def same_named_legs(sources: dict[str, bytes], folder: Path) -> list[str]:
    """Legs named to clash: ``x/leg_00``, ``y/leg_00`` (other files) and ``z/leg_00-2``.

    Run together (synchronous, no cache) and each alone: every leg keeps its own
    contacts under an id of its own (0.4.2 replaced ``y``'s by ``z``'s, exit 0).
    Returns the lines to print.
    """
    from mlo.errors import MLOWarning
    from pipeline.config import PipelineConfig
    from pipeline.graph import run_survey

    datas = list(sources.values())
    names = ["x/leg_00.xtf", "y/leg_00.xtf", "z/leg_00-2.xtf"]
    legs = []
    for i, name in enumerate(names):
        path = folder / "same_named" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(datas[i % len(datas)])
        legs.append(path)
    config = PipelineConfig().replace(cache={"enabled": False})

    def run(paths: list[Path], out: Path) -> Any:
        with warnings.catch_warnings():  # navigation repairs: in the summary, not here
            warnings.simplefilter("ignore", MLOWarning)
            return run_survey(paths, out, config, scheduler="synchronous")

    together = run(legs, folder / "same_named_out")
    lines = []
    ok = len({leg["leg_id"] for leg in together.legs}) == len(legs)
    for i, (path, leg) in enumerate(zip(legs, together.legs, strict=True)):
        alone = run([path], folder / f"alone_{i}")
        same = leg["n_contacts"] == alone.legs[0]["n_contacts"] and leg["path"] == str(path)
        ok &= same
        lines.append(
            f"    {path.relative_to(folder / 'same_named')!s:16s} id {leg['leg_id']:10s} "
            f"{leg['status']:6s} contacts together {leg['n_contacts']:3d}, alone "
            f"{alone.legs[0]['n_contacts']:3d}{'' if same else '  <-- NOT THE SAME'}"
        )
    head = "as required" if ok else "NOT AS REQUIRED"
    return [f"  legs whose names clash, run together and alone: {head}", *lines]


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
            header_rows = run_header_cases(sources, folder, runner)
            clashing = same_named_legs(sources, folder)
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
    n_good = sum(row[-1] for row in header_rows)
    print(
        f"  plausible-looking wrong headers (every ping rewritten), open + preprocess + "
        f"find_contacts: {len(header_rows)} files, {n_good} as required (a clear error or a "
        f"repair warning), peak worker RSS {max(row[5] for row in header_rows):.0f} MB"
    )
    for src, case, expected, status, message, peak, good in header_rows:
        flag = "" if good else "  <-- NOT AS REQUIRED"
        problem = re.sub(r"\S*header_\w+\.xtf: ", "", message)  # the file's name
        print(
            f"    {src:10s} {case:22s} want {expected:7s} got {status:7s} {peak:6.0f} MB  "
            f"{problem[:120]}{flag}"
        )
    for line in clashing:
        print(line)
    print(
        "  files cut exactly at a packet boundary (valid short XTF): open, preprocess, "
        "find_contacts"
    )
    for line in short:
        print(line)
    for name, status, kind, message in crashes:
        print(f"  {status.upper()} {name}: {kind}: {message[:300]}")

"""Memory and read throughput of :func:`mlo.io.open_xtf` on a large XTF file.

Writes a synthetic two-channel sidescan XTF (>= 2 GiB; ``--quick``: ~100 MB) with
:func:`mlo.io.write_xtf` (pyxtf's packet structures) into a temporary folder, then,
each in its own subprocess so that its peak RSS (``VmHWM``, see :mod:`benchmarks._rss`) is its own:

1. ``write``: the writer, from a dask-backed synthetic leg (block by block);
2. ``mlo``: ``open_xtf`` + :func:`mlo.preprocess.to_ground_range`, the ground-range
   image computed block by block (each block reduced to per-side sums over pings,
   plus every 1000th ping kept as a decimated waterfall), target peak RSS < 1 GiB;
3. ``mlo-read``: ``open_xtf`` and reading every intensity block (no resampling);
4. ``pyxtf-gen``: ``pyxtf.xtf_read_gen`` streaming every packet (nothing kept);
5. ``pyxtf``: a plain ``pyxtf.xtf_read`` of the whole file (everything in memory).

The file is read right after being written, so every reader sees it in the page
cache; the figures are parsing + memory figures, not disk figures. The temporary
folder is deleted at the end.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._rss import peak_rss_mb

ROOT = Path(__file__).resolve().parents[1]
N_SAMPLES = 1024
PING_RATE_HZ = 10.0
SPEED_M_S = 1.5
SLANT_RANGE_M = 30.0
GIB = 1024**3
RSS_TARGET_MB = 1024.0


def synthetic_leg(n_pings: int, *, seed: int = 0, block_pings: int = 2000):
    """A dask-backed Leg of speckled seabed (integer-valued, uint16 range) on a straight line.

    Each block of pings is generated from its own seeded Generator, so any block can be
    computed alone (and the same file comes out whatever the block size of the writer).
    """
    import dask
    import dask.array as da

    from mlo.leg import make_leg

    sr = (np.arange(N_SAMPLES) + 0.5) * SLANT_RANGE_M / N_SAMPLES
    t = np.arange(n_pings) / PING_RATE_HZ
    altitude = 8.0 + 1.5 * np.sin(2 * np.pi * t / 600.0)

    def block(i0: int, n: int) -> np.ndarray:
        rng = np.random.default_rng([seed, i0])
        alt = altitude[i0 : i0 + n, None]
        gain = np.where(sr[None, :] < alt, 0.02, 1.0) * 4000.0 * np.exp(-sr[None, :] / 40.0)
        speckle = rng.gamma(1.0, 1.0, size=(2, n, N_SAMPLES))
        return np.clip(np.rint(speckle * gain), 0, 65535).astype(np.float32)

    blocks = [
        da.from_delayed(
            dask.delayed(block, pure=True)(i0, min(block_pings, n_pings - i0)),
            shape=(2, min(block_pings, n_pings - i0), N_SAMPLES),
            dtype=np.float32,
        )
        for i0 in range(0, n_pings, block_pings)
    ]
    north_m = SPEED_M_S * t
    nav = {
        "time": np.datetime64("2025-05-01T00:00:00", "ns")
        + (t * 1e9).round().astype("timedelta64[ns]"),
        "lat": 48.0 + north_m / 111_200.0,
        "lon": np.full(n_pings, -68.5),
        "heading": np.zeros(n_pings),
        "altitude": altitude,
        "depth": np.full(n_pings, 20.0),
        "speed": np.full(n_pings, SPEED_M_S),
        "pitch": np.zeros(n_pings),
        "roll": np.zeros(n_pings),
    }
    attrs = {
        "frequency_hz": 600_000.0,
        "sound_speed_m_s": 1500.0,
        "slant_range_max_m": SLANT_RANGE_M,
        "sonar": "synthetic",
        "source": "benchmarks.xtf_memory",
        "leg_id": "big",
    }
    return make_leg(da.concatenate(blocks, axis=1), slant_range=sr, nav=nav, attrs=attrs)


# ----------------------------------------------------------------- measured parts (children)


def child_write(path: str, n_pings: str) -> dict:
    from mlo.io import write_xtf

    base = peak_rss_mb()
    start = time.perf_counter()
    write_xtf(synthetic_leg(int(n_pings)), path, block_pings=2000)
    return {"seconds": time.perf_counter() - start, "baseline_mb": base, "maxrss_mb": peak_rss_mb()}


def child_mlo(path: str, block_pings: str) -> dict:
    import dask

    from mlo.io import open_xtf
    from mlo.preprocess import to_ground_range

    base = peak_rss_mb()
    start = time.perf_counter()
    leg = open_xtf(path, block_pings=int(block_pings))
    opened = time.perf_counter()
    gr = to_ground_range(leg)
    blocks = gr["intensity"].data.to_delayed().ravel()
    n_ground = gr.sizes["ground_range"]
    sums = np.zeros((2, n_ground))
    counts = np.zeros((2, n_ground))
    waterfall = []
    offset = 0
    for i in range(0, len(blocks), 2):  # two blocks at a time: one per core
        for img in dask.compute(*blocks[i : i + 2], scheduler="threads", num_workers=2):
            finite = np.isfinite(img)
            sums += np.where(finite, img, 0.0).sum(axis=1)
            counts += finite.sum(axis=1)
            first = (-offset) % 1000
            waterfall.append(img[:, first::1000].copy())  # a view would keep img alive
            offset += img.shape[1]
    end = time.perf_counter()
    profile = sums / np.maximum(counts, 1)
    return {
        "seconds_open": opened - start,
        "seconds": end - start,
        "pings": int(leg.sizes["ping"]),
        "n_ground": int(n_ground),
        "pixel_across_m": float(gr.attrs["pixel_across_m"]),
        "waterfall_rows": int(sum(w.shape[1] for w in waterfall)),
        "profile_mean": float(np.nanmean(profile)),
        "baseline_mb": base,
        "maxrss_mb": peak_rss_mb(),
    }


def child_mlo_read(path: str, block_pings: str) -> dict:
    import dask

    from mlo.io import open_xtf

    base = peak_rss_mb()
    start = time.perf_counter()
    leg = open_xtf(path, block_pings=int(block_pings))
    blocks = leg["intensity"].data.to_delayed().ravel()
    total = 0.0
    for i in range(0, len(blocks), 2):
        for img in dask.compute(*blocks[i : i + 2], scheduler="threads", num_workers=2):
            total += float(img.sum(dtype=np.float64))
    return {
        "seconds": time.perf_counter() - start,
        "pings": int(leg.sizes["ping"]),
        "checksum": total,
        "baseline_mb": base,
        "maxrss_mb": peak_rss_mb(),
    }


def child_pyxtf_gen(path: str) -> dict:
    import pyxtf

    base = peak_rss_mb()
    start = time.perf_counter()
    gen = pyxtf.xtf_read_gen(path)
    next(gen)
    pings = 0
    total = 0.0
    for packet in gen:
        if packet.HeaderType == pyxtf.XTFHeaderType.sonar:
            pings += 1
            total += float(
                packet.data[0].sum(dtype=np.float64) + packet.data[1].sum(dtype=np.float64)
            )
    return {
        "seconds": time.perf_counter() - start,
        "pings": pings,
        "checksum": total,
        "baseline_mb": base,
        "maxrss_mb": peak_rss_mb(),
    }


def child_pyxtf(path: str) -> dict:
    import pyxtf

    base = peak_rss_mb()
    start = time.perf_counter()
    _, packets = pyxtf.xtf_read(path)
    pings = len(packets[pyxtf.XTFHeaderType.sonar])
    return {
        "seconds": time.perf_counter() - start,
        "pings": pings,
        "baseline_mb": base,
        "maxrss_mb": peak_rss_mb(),
    }


def _run_child(name: str, *args: object) -> dict:
    code = (
        "import json, sys\n"
        f"from benchmarks.xtf_memory import child_{name.replace('-', '_')} as f\n"
        "print(json.dumps(f(*sys.argv[1:])))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        msg = f"benchmark child {name!r} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
        raise RuntimeError(msg)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(quick: bool = False) -> None:
    target = 100e6 if quick else 2.0 * GIB
    packet_bytes = 256 + 2 * (64 + 2 * N_SAMPLES)  # ping header + 2 x (channel header + uint16)
    n_pings = int(np.ceil(target / packet_bytes))
    block_pings = 1000
    tmp = Path(tempfile.mkdtemp(prefix="mlo-xtf-memory-"))
    try:
        path = tmp / "big.xtf"
        free = shutil.disk_usage(tmp).free
        if free < 2 * target:
            msg = f"need ~{target / 1e9:.1f} GB free in {tmp}, only {free / 1e9:.1f} GB"
            raise RuntimeError(msg)
        write = _run_child("write", path, n_pings)
        size = path.stat().st_size
        mb = size / 1e6
        print(
            f"file: {n_pings} pings x 2 x {N_SAMPLES} uint16 samples = {size / GIB:.2f} GiB "
            f"({mb:.0f} MB), written in {write['seconds']:.1f} s "
            f"({mb / write['seconds']:.0f} MB/s), "
            f"writer peak RSS {write['maxrss_mb']:.0f} MB"
        )
        rows = [("write_xtf (dask leg -> XTF)", write, n_pings)]
        for name, label in (
            ("mlo", "open_xtf + to_ground_range, block by block"),
            ("mlo-read", "open_xtf, read every block"),
            ("pyxtf-gen", "pyxtf.xtf_read_gen streaming"),
            ("pyxtf", "pyxtf.xtf_read (all in memory)"),
        ):
            args = (path, block_pings) if name.startswith("mlo") else (path,)
            result = _run_child(name, *args)
            rows.append((label, result, result["pings"]))
            if name == "mlo":
                mlo_result = result
        head = ("step", "s", "pings/s", "MB/s", "peak RSS MB", "(base)")
        print("{:46s} {:>7s} {:>9s} {:>7s} {:>12s} {:>7s}".format(*head))
        for label, r, pings in rows:
            print(
                f"{label:46s} {r['seconds']:7.1f} {pings / r['seconds']:9.0f} "
                f"{mb / r['seconds']:7.0f} {r['maxrss_mb']:12.0f} {r['baseline_mb']:7.0f}"
            )
        print(
            f"open_xtf index pass: {mlo_result['seconds_open']:.1f} s; ground range: "
            f"{mlo_result['n_ground']} px of {mlo_result['pixel_across_m']:.3f} m per side; "
            f"decimated waterfall {mlo_result['waterfall_rows']} rows"
        )
        ok = mlo_result["maxrss_mb"] < RSS_TARGET_MB
        print(
            f"peak RSS of open_xtf + ground range: {mlo_result['maxrss_mb']:.0f} MB for a "
            f"{mb:.0f} MB file (target < {RSS_TARGET_MB:.0f} MB): {'OK' if ok else 'FAIL'}"
        )
        if not ok:
            msg = f"peak RSS {mlo_result['maxrss_mb']:.0f} MB exceeds {RSS_TARGET_MB:.0f} MB"
            raise RuntimeError(msg)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

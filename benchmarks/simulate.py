"""Benchmark: ``mlo simulate`` of the default survey (wall time, peak memory).

The command runs in a child process (``python -m pipeline.cli simulate``, i.e. the
``mlo simulate`` console command) so that its peak resident memory is measured
alone. Quick mode simulates 2 of the 6 legs.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main(quick: bool = False) -> None:
    """Time the default survey's simulation and print wall time, memory and sizes."""
    with tempfile.TemporaryDirectory(prefix="mlo-bench-sim-") as tmp:
        out = Path(tmp) / "survey"
        args = ["--out", str(out)] + (["--legs", "2"] if quick else [])
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "pipeline.cli", "simulate", *args],
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise RuntimeError(f"mlo simulate failed:\n{proc.stdout}\n{proc.stderr}")
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        peak_mb = usage.ru_maxrss / 1024
        cpu = usage.ru_utime + usage.ru_stime
        truth = json.loads((out / "truth.json").read_text())
        files = sorted(out.glob("leg_*.xtf"))
        n_pings = sum(leg["n_pings"] for leg in truth["legs"])
        size_mb = sum(f.stat().st_size for f in files) / 1e6
        sonar = truth["sonar"]
        print(proc.stdout.rstrip())
        print(f"legs                 {len(files)}")
        print(f"objects              {len(truth['objects'])}")
        print(f"pings x samples      {n_pings} x {sonar['n_samples']} x 2 sides")
        print(f"XTF written          {size_mb:.1f} MB")
        print(f"wall time            {wall:.1f} s (incl. interpreter start)")
        print(f"CPU time             {cpu:.1f} s (less sensitive to a shared machine's load)")
        print(f"per ping (2 sides)   {1e3 * wall / n_pings:.1f} ms wall")
        print(f"peak memory (RSS)    {peak_mb:.0f} MB")

"""Run the benchmarks: ``python -m benchmarks [--quick] [NAME ...]``.

Every module in this folder with a ``main(quick)`` function is a benchmark; with no
names, all of them run in alphabetical order. ``--quick`` is the CI smoke mode.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import time
import traceback
from pathlib import Path


def _names() -> list[str]:
    here = Path(__file__).parent
    return sorted(m.name for m in pkgutil.iter_modules([str(here)]) if not m.name.startswith("_"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default all: {_names()})")
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke test")
    args = parser.parse_args(argv)
    names = args.names or _names()
    unknown = sorted(set(names) - set(_names()))
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; valid: {_names()}")
    failed = []
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        if not hasattr(module, "main"):
            continue
        print(f"\n=== benchmark {name} ({'quick' if args.quick else 'full'}) ===", flush=True)
        start = time.perf_counter()
        try:
            module.main(quick=args.quick)
        except Exception:  # a failing benchmark is reported; the others still run
            traceback.print_exc()
            failed.append(name)
        print(f"=== {name}: {time.perf_counter() - start:.1f} s ===", flush=True)
    if failed:
        print(f"failed: {failed}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

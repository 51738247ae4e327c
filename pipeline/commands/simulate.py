"""``mlo simulate --out DIR [--seed N] [--legs N] [--objects N]``: a synthetic survey.

Writes ``leg_XX.xtf`` (one per leg, through :func:`mlo.io.write_xtf`) and
``truth.json`` into DIR; with no options it is the built-in default survey
(:func:`mlo.sim.default_survey`) that ``mlo demo`` uses.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

from mlo.sim.families import SEABED_FAMILIES
from mlo.sim.simulate import simulate_survey, survey_spec

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo simulate``."""
    parser.add_argument("--out", type=Path, required=True, help="output folder (created)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: fixed)")
    parser.add_argument(
        "--legs", type=int, default=None, help="number of legs (default 6: 4 lines + 2 cross)"
    )
    parser.add_argument("--objects", type=int, default=None, help="number of objects (default 24)")
    parser.add_argument(
        "--family",
        choices=["random", *sorted(SEABED_FAMILIES)],
        default=None,
        help="seabed family (mlo.sim.families; default: the built-in seabed; 'random': "
        "one drawn from the seed), with glass-fibre and deeply buried mines",
    )


def run(args: argparse.Namespace) -> int:
    """Simulate the survey and print what was written."""
    for name in ("legs", "objects"):
        value = vars(args)[name]
        if value is not None and value < (1 if name == "legs" else 0):
            print(f"mlo simulate: error: --{name} must be >= {1 if name == 'legs' else 0}")
            return 2
    spec = survey_spec(seed=args.seed, legs=args.legs, objects=args.objects, family=args.family)
    start = time.perf_counter()
    result = simulate_survey(spec, args.out)
    elapsed = time.perf_counter() - start
    kinds = Counter(
        o["class"] if o["class"] != "clutter" else f"clutter/{o['subtype']}"
        for o in result.truth["objects"]
    )
    print(
        f"simulated {len(result.legs)} legs, {len(result.truth['objects'])} objects "
        f"(seed {spec.seed}) in {elapsed:.1f} s -> {args.out}"
    )
    for path, leg in zip(result.paths, result.legs, strict=True):
        print(f"  {path.name}: {leg.sizes['ping']} pings x {leg.sizes['sample']} samples x 2 sides")
    print(f"  truth.json: {', '.join(f'{k} {n}' for k, n in sorted(kinds.items()))}")
    print(f"  crs {result.truth['crs']}, swath area {result.truth['area_km2']:.4f} km2")
    family = result.truth.get("seabed", {}).get("family")
    if family:
        print(f"  seabed family {family}")
    return 0

"""``mlo score TRUTH RUN_DIR``: score a run against a simulated survey's truth."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo score``."""
    parser.add_argument("truth", type=Path, help="truth.json written by 'mlo simulate'")
    parser.add_argument(
        "run_dir", type=Path, help="output folder of 'mlo run' or 'mlo demo' (targets.csv, ...)"
    )
    parser.add_argument(
        "--gate-m",
        type=float,
        default=5.0,
        help="largest distance between a target and the object it is matched to (default 5 m)",
    )
    parser.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="also write the full score as JSON"
    )


def run(args: argparse.Namespace) -> int:
    """Print the score table (fused against single view); optionally write it as JSON."""
    from pipeline.evaluate import format_score, score_run

    score = score_run(args.truth, args.run_dir, gate_m=args.gate_m)
    print(format_score(score))
    if args.json is not None:
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps(score, indent=2, allow_nan=True))
        tmp.replace(args.json)
    return 0

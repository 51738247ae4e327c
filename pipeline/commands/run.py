"""``mlo run INPUT... --out DIR``: the whole pipeline on XTF legs.

Exit status: 0 when every leg completed, 1 when some legs failed (the others'
results are written and the failures are listed in ``summary.json``), 2 on bad
arguments or inputs.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from mlo.errors import ConfigError

if TYPE_CHECKING:  # imported lazily at run time, so that 'mlo --help' stays fast
    from pipeline.config import PipelineConfig
    from pipeline.report import RunSummary

__all__ = ["add_arguments", "add_execution_arguments", "config_from_args", "execute", "run"]


def add_execution_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``mlo run`` and ``mlo demo``: config, scheduler, cache, progress."""
    parser.add_argument(
        "--config", type=Path, default=None, metavar="FILE", help="TOML configuration file"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes of a local dask.distributed cluster "
        "(default: one per CPU core, at most one per leg)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a running dask scheduler 'tcp://HOST:PORT', or a local dask scheduler: "
        "'threads', 'processes' or 'synchronous'",
    )
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="where per-leg results are cached (default OUT/.cache)",
    )
    parser.add_argument(
        "--no-cache", action="store_true", help="recompute everything and cache nothing"
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (there is none anyway when the output is not a terminal: "
        "a redrawn bar would flood a log file)",
    )
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the configuration in effect (TOML, defaults included) and exit",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo run``."""
    parser.add_argument(
        "inputs", nargs="+", type=Path, metavar="INPUT", help="XTF files or folders of them"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    add_execution_arguments(parser)


def config_from_args(args: argparse.Namespace) -> PipelineConfig:
    """The PipelineConfig from ``--config`` and ``--no-cache``."""
    from pipeline.config import PipelineConfig

    config = PipelineConfig() if args.config is None else PipelineConfig.from_toml(args.config)
    if args.no_cache:
        config = config.replace(cache={"enabled": False})
    return config


def execute(args: argparse.Namespace, paths: list[Path], out: Path) -> RunSummary:
    """Run the survey as the options say; print and return the RunSummary."""
    from pipeline.graph import check_scheduler, expand_inputs, run_survey

    config = config_from_args(args)
    workers, scheduler = args.workers, args.scheduler
    if workers is not None and workers < 1:
        msg = f"--workers must be >= 1, got {workers}"
        raise ConfigError(msg)
    try:
        check_scheduler(workers, scheduler)
    except ValueError as exc:  # an unknown scheduler name
        raise ConfigError(str(exc)) from None
    legs = expand_inputs(paths)
    if workers is None and scheduler is None:
        workers = max(1, min(os.cpu_count() or 1, len(legs)))
    how = f"{workers} local worker(s)" if scheduler is None else f"scheduler {scheduler}"
    print(f"mlo: {len(legs)} leg(s) -> {out} on {how}", flush=True)
    summary = run_survey(
        legs,
        out,
        config,
        workers=workers,
        scheduler=scheduler,
        cache_dir=args.cache_dir,
        progress=not args.no_progress and sys.stdout.isatty(),
    )
    print(summary.format())
    print(f"outputs in {out}: " + ", ".join(sorted(summary.outputs)) + ", summary.json")
    return summary


def run(args: argparse.Namespace) -> int:
    """Run the pipeline; 0 if every leg completed, 1 if some failed."""
    if args.print_config:
        print(config_from_args(args).to_toml(), end="")
        return 0
    summary = execute(args, list(args.inputs), args.out)
    return 0 if summary.n_failed == 0 else 1

"""``mlo demo``: simulate the built-in survey, run the whole pipeline on it, score it.

Steps: :func:`mlo.sim.simulate_survey` writes the survey's legs as XTF files and
its ``truth.json`` into ``OUT/legs`` (kept and reused by the next demo with the
same survey: the simulation's parameters are recorded in ``OUT/legs/survey.json``);
:func:`pipeline.graph.run_survey` runs the pipeline on those XTF files exactly as
``mlo run`` would; :func:`pipeline.evaluate.score_run` scores the outputs against
the truth, fused targets against single views, and the score goes to
``OUT/score.json``.

The options and ``OUT`` are checked before the simulation, and ``OUT`` is locked
(:class:`pipeline.outdir.RunLock`) from the simulation to the score.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from mlo.atomic import atomic_write
from pipeline.commands.run import (
    add_execution_arguments,
    check_execution_options,
    config_from_args,
    execute,
)
from pipeline.outdir import RunLock

__all__ = ["QUALITY_BARS", "add_arguments", "quality_lines", "run", "simulated_survey"]

#: (label, metric of the fused score, comparison, bar) printed after the score.
#: The bars raise the paper's single-view figures (section 4: over 85 % of mines
#: of the right class, around 95 % of mines "labelled as simply mine", over 50 %
#: of clutter rejected), so the mine / not-mine bar is on the mines called a mine
#: (``mine_call_rate``). The accuracy over mines and clutter together
#: (``mine_not_mine_accuracy``) is printed beside it: it cannot exceed about
#: 0.86 while clutter rejection is at its own bar of 0.70 (the demo survey is
#: ~45 % clutter), so a 0.97 bar on it would make the clutter bar moot.
QUALITY_BARS: tuple[tuple[str, str, str, float], ...] = (
    ("fused correct class of mines", "mine_correct_class_rate_all", ">=", 0.90),
    ("fused mines called a mine", "mine_call_rate", ">=", 0.97),
    ("fused clutter rejection", "clutter_rejection", ">=", 0.70),
    ("fused localisation median (m)", "localisation_median_m", "<=", 1.5),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo demo``."""
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("demo-output"),
        metavar="DIR",
        help="output folder (default ./demo-output); the legs go to DIR/legs",
    )
    parser.add_argument(
        "--seed", type=int, default=None, help="another survey: the built-in one with this seed"
    )
    parser.add_argument(
        "--legs", type=int, default=None, help="number of legs (default: the built-in survey's 6)"
    )
    add_execution_arguments(parser)


def simulated_survey(
    out: Path, *, seed: int | None = None, legs: int | None = None
) -> tuple[list[Path], Path, bool]:
    """The demo survey's XTF files and truth.json in ``out``, simulated unless already there.

    Returns
    -------
    paths : list of Path
    truth_path : Path
    reused : bool
        Whether an earlier simulation of the same survey was reused.
    """
    from mlo.sim.simulate import default_survey, simulate_survey, survey_spec

    spec = default_survey() if seed is None and legs is None else survey_spec(seed=seed, legs=legs)
    record = json.dumps(dataclasses.asdict(spec), sort_keys=True, default=repr)
    marker = out / "survey.json"
    truth_path = out / "truth.json"
    if marker.is_file() and truth_path.is_file() and marker.read_text() == record:
        truth = json.loads(truth_path.read_text())
        paths = [out / leg["file"] for leg in truth["legs"]]
        if all(p.is_file() for p in paths):
            return paths, truth_path, True
    marker.unlink(missing_ok=True)
    result = simulate_survey(spec, out)
    _write_atomic(marker, record)
    return list(result.paths), result.truth_path or truth_path, False


def _write_atomic(path: Path, text: str) -> None:
    with atomic_write(path, "w") as f:
        f.write(text)


def quality_lines(score: dict[str, Any]) -> list[str]:
    """The demo's quality bars, met or not, and fused against single view."""
    fused, single = score["fused"], score["single_view"]
    lines = ["quality bars:"]
    for label, key, op, bar in QUALITY_BARS:
        value = fused.get(key)
        ok = value is not None and (value >= bar if op == ">=" else value <= bar)
        shown = "n/a" if value is None else f"{value:.3f}"
        lines.append(f"  {label:32s} {shown:>7s} (bar {op} {bar:g}) {'met' if ok else 'NOT met'}")
    accuracy = fused.get("mine_not_mine_accuracy")
    shown = "n/a" if accuracy is None else f"{accuracy:.3f}"
    lines.append(f"  {'(mine / not-mine over all objects':32s} {shown:>7s})")
    better = [
        key
        for key in (
            "mine_correct_class_rate_all",
            "mine_call_rate",
            "mine_not_mine_accuracy",
            "clutter_rejection",
        )
        if fused.get(key) is not None and single.get(key) is not None and fused[key] > single[key]
    ]
    lines.append(f"  fused better than single view on: {', '.join(better) or 'none'}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Simulate (or reuse) the survey, run the pipeline, print the score; 0 if every leg ran."""
    if args.print_config:
        print(config_from_args(args).to_toml(), end="")
        return 0
    out: Path = args.out
    check_execution_options(args, out)  # before the simulation, not after it
    with RunLock(out):
        return _simulate_run_score(args, out)


def _simulate_run_score(args: argparse.Namespace, out: Path) -> int:
    """The demo's work, once its options are checked and ``out`` is locked."""
    from pipeline.evaluate import format_score, score_run

    start = time.perf_counter()
    paths, truth_path, reused = simulated_survey(out / "legs", seed=args.seed, legs=args.legs)
    if reused:
        print(f"mlo demo: reusing the simulated survey in {out / 'legs'}")
    else:
        print(
            f"mlo demo: simulated {len(paths)} legs into {out / 'legs'} "
            f"in {time.perf_counter() - start:.1f} s"
        )
    summary = execute(args, paths, out)
    score = score_run(truth_path, out)
    _write_atomic(out / "score.json", json.dumps(score, indent=2, allow_nan=True))
    print()
    print(format_score(score))
    print("\n".join(quality_lines(score)))
    print(f"score written to {out / 'score.json'}")
    return 0 if summary.n_failed == 0 else 1

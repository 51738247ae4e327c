"""Accuracy of the whole pipeline over 25 surveys: what 5 seeds cannot resolve.

The pipeline benchmark scores ``mlo demo``'s built-in survey with 5 seeds. Surveys
differ a lot (the fused correct-class rate varies by about 0.08 from seed to seed), so
5 seeds give its mean to about +-0.04 and their 65 mines a pooled 95 % interval about
0.18 wide. This benchmark runs the same survey, the same way (:func:`run_survey` on a
2-worker cluster, scored by :func:`pipeline.evaluate.score_run`), with the pipeline
benchmark's 5 seeds and 20 more (201-220): about 325 mines and 275 clutter objects.

None of these surveys chose a parameter: the fusion's calibration surveys are seeds
101-112 (see :mod:`pipeline.fuse`), the classifier's and the extraction's were views and
legs of other generators' seeds. Seeds 201-220 were first run on version 0.4.1, after
every default had been set.

Prints what the pipeline benchmark prints (per seed, the spread, the fused confusion,
the pooled rates with Wilson 95 % intervals), for all 25 seeds.

``python -m benchmarks accuracy [--quick]`` (about 13 minutes on 2 cores); quick mode:
two short 2-leg surveys.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks.pipeline import SEEDS as PIPELINE_SEEDS
from benchmarks.pipeline import _quick_spec, _simulate, accuracy, iter_seeds

#: The pipeline benchmark's seeds (the first is the demo's), then 201-220.
SEEDS: tuple[int, ...] = (*PIPELINE_SEEDS, *range(201, 221))


def main(quick: bool = False) -> None:
    with tempfile.TemporaryDirectory(prefix="mlo-bench-accuracy-") as tmp:
        work = Path(tmp)
        if quick:
            surveys = []
            for seed in (1, 2):
                result, sim_s = _simulate(_quick_spec(seed, 2), work / f"quick{seed}")
                surveys.append((seed, result, sim_s))
            accuracy(surveys, work)
            return
        accuracy(iter_seeds(work, SEEDS), work)


if __name__ == "__main__":
    main()

"""Learned detectors beside the oracle in the loop: DoReMi episodes of a few cases (a task and its
options), the same seeds for every detector, and a table of successes with the gap to the oracle.
``bench_grounding`` (the arm's colours) and ``bench_humanoid_loop`` (the humanoid's tasks) use it.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from scipy.stats import binomtest

from doremi_bt.cli_input import positive_seconds
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.runner import RunSpec, make_task, run

TARGET_POINTS = 10  # a learned detector within this many points of the oracle

# case name -> (task, task options)
Cases = Mapping[str, tuple[str, Mapping[str, Any]]]


def _episode(job: tuple[str, RunSpec]) -> tuple[str, str, bool, str | None]:
    case, spec = job
    record = run(spec)
    return case, spec.detector, record.success, record.failure_reason


def loop_table(
    cases: Cases,
    learned: Sequence[str],
    seeds: int,
    workers: int,
    first_seed: int = 0,
    time_limit_s: float | None = None,
    camera_size_px: int | None = None,
) -> str:
    """Run every case with each learned detector and the oracle over ``seeds`` seeds from
    ``first_seed`` (``time_limit_s`` None: each task's own limit; ``camera_size_px`` None: each
    task's own camera); the table and each learned detector's failure reasons, as text."""
    if "oracle" in learned or len(set(learned)) < len(learned):
        raise ConfigError(
            f"learned detectors {list(learned)}: each once, and not the oracle, which runs beside them"
        )
    detectors = (*learned, "oracle")
    chosen = range(first_seed, first_seed + seeds)
    # A detector trained at another image size needs the camera rendered at it: a frame of the
    # task's own size would be resized to the model's, and lose the detail it was trained on.
    camera = {} if camera_size_px is None else {"camera_size_px": camera_size_px}
    options = {c: {**o, **camera} for c, (_, o) in cases.items()}
    for case, (task, _) in cases.items():
        make_task(task, options[case])  # a bad option is an error now, not in every episode
    jobs = [
        (c, RunSpec(task=t, seed=s, detector=d, task_options=options[c], time_limit_s=time_limit_s))
        for c, (t, _) in cases.items()
        for d in detectors
        for s in chosen
    ]
    start = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        results = list(pool.map(_episode, jobs))
    wins = Counter((c, d) for c, d, ok, _ in results if ok)
    reasons = Counter((d, c, r) for c, d, ok, r in results if not ok and d != "oracle")
    took = time.perf_counter() - start
    limit = f", time limit {time_limit_s:g} s" if time_limit_s is not None else ""
    limit += f", camera {camera_size_px} px" if camera_size_px is not None else ""
    lines = [
        f"DoReMi, seeds {chosen[0]}..{chosen[-1]}{limit}; {len(results)} episodes in {took:.0f} s",
        "| case | " + " | ".join(detectors) + f" | gap to the oracle [points] | within {TARGET_POINTS} |",
        "|---|" + "---|" * (len(detectors) + 2),
    ]
    for case in cases:
        oracle = wins[(case, "oracle")]
        gaps = [100 * (oracle - wins[(case, d)]) / seeds for d in learned]
        met = "/".join("yes" if gap <= TARGET_POINTS else "no" for gap in gaps)
        counts = " | ".join(f"{wins[(case, d)]}/{seeds}" for d in detectors)
        lines.append(f"| {case} | {counts} | {'/'.join(f'{g:.0f}' for g in gaps)} | {met} |")
    total = seeds * len(cases)
    for detector in detectors:  # ten seeds a row say little alone: the pooled rate and its interval
        won = sum(wins[(case, detector)] for case in cases)
        interval = binomtest(won, total).proportion_ci(method="wilson")
        lines.append(
            f"  all cases, {detector}: {won}/{total} = {100 * won / total:.0f}% "
            f"(95% Wilson interval {100 * interval.low:.0f}-{100 * interval.high:.0f}%)"
        )
    for (detector, case, reason), count in sorted(reasons.items(), key=str):
        lines.append(f"  {detector} failures, {case}: {count} x {reason}")
    return "\n".join(lines)


def loop_main(cases: Cases, description: str, default_detectors: str) -> None:
    """A script's main: its arguments, the table on stdout; a bad spec is one line and exit 2."""
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--detector",
        default=default_detectors,
        help=f"learned detector specs separated by ';' (a spec may hold commas; default {default_detectors})",
    )
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0, help="the seeds run are first-seed onwards")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=None, help="sim seconds (default: each task's)")
    parser.add_argument(
        "--camera-size-px",
        type=int,
        default=None,
        help="the detector camera's image size [px] (default: each task's): a detector's training size",
    )
    args = parser.parse_args()
    if args.seeds < 1 or args.workers < 1 or args.first_seed < 0:
        parser.error("--seeds and --workers take integers >= 1, --first-seed an integer >= 0")
    detectors = [d.strip() for d in args.detector.split(";") if d.strip()]
    if not detectors:
        parser.error("--detector names no detector")
    try:
        positive_seconds("--time-limit", args.time_limit)
        table = loop_table(
            cases, detectors, args.seeds, args.workers, args.first_seed, args.time_limit, args.camera_size_px
        )
        print(table)
    except DoremiError as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        sys.exit(2)

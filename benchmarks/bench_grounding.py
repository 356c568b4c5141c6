"""Does the learned detector ground stacks it was never shown? DoReMi stacks 4 blocks in orders
made only of held-out colour pairs, in orders with colours the training never showed, and the
default 4-block stack, with the learned detector beside the oracle, over the same seeds.

    .venv/bin/python benchmarks/bench_grounding.py                    # 10 seeds, bundled weights
    .venv/bin/python benchmarks/bench_grounding.py --detector blip2:out/vlm/model --seeds 10
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from doremi_bt.runner import RunSpec, run

# name -> stack task options (bottom block first)
CASES: dict[str, dict[str, Any]] = {
    "held-out pairs only (green,blue,yellow,brown)": {"order": "green,blue,yellow,brown"},
    "unseen colours (orange,red,cyan,blue)": {"order": "orange,red,cyan,blue"},
    "unseen colours (purple,yellow,pink,green)": {"order": "purple,yellow,pink,green"},
    "unseen colours (brown,orange,blue,purple)": {"order": "brown,orange,blue,purple"},
    "default 4 blocks (--blocks 4)": {"blocks": 4},
}
TARGET_POINTS = 10  # the learned detector within this many points of the oracle


def _episode(job: tuple[str, str, dict[str, Any], int]) -> tuple[str, str, bool, str | None]:
    case, detector, options, seed = job
    record = run(RunSpec(task="stack", strategy="doremi", seed=seed, detector=detector, task_options=options))
    return case, detector, record.success, record.failure_reason


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detector", default="vlm", help="the learned detector's spec (default: vlm)")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.seeds < 1 or args.workers < 1:
        parser.error("--seeds and --workers take integers >= 1")
    detectors = (args.detector, "oracle")
    jobs = [(c, d, o, s) for c, o in CASES.items() for d in detectors for s in range(args.seeds)]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_episode, jobs))
    wins = Counter((c, d) for c, d, ok, _ in results if ok)
    reasons = Counter((c, r) for c, d, ok, r in results if not ok and d == args.detector)
    took = time.perf_counter() - start
    print(f"DoReMi, stack, seeds 0..{args.seeds - 1}; {len(results)} episodes in {took:.0f} s")
    print(f"| case | {args.detector} | oracle | gap [points] | within {TARGET_POINTS} |")
    print("|---|---|---|---|---|")
    for case in CASES:
        learned, oracle = wins[(case, args.detector)], wins[(case, "oracle")]
        gap = 100 * (oracle - learned) / args.seeds
        met = "yes" if gap <= TARGET_POINTS else "no"
        print(f"| {case} | {learned}/{args.seeds} | {oracle}/{args.seeds} | {gap:.0f} | {met} |")
    for (case, reason), count in sorted(reasons.items()):
        print(f"  {args.detector} failures, {case}: {count} x {reason}")


if __name__ == "__main__":
    main()

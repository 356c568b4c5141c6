"""Sim speed of whole episodes through the runner (tree, detector, physics; no dumps).

Run: .venv/bin/python benchmarks/bench_episode.py [--task stack] [--strategy doremi] [--episodes 20]
"""

from __future__ import annotations

import argparse
import time

from doremi_bt.runner import RunSpec, run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="stack")
    parser.add_argument("--strategy", default="doremi")
    parser.add_argument("--detector", default="oracle")
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    sim_s = wall_s = 0.0
    successes = 0
    for seed in range(args.episodes):
        start = time.perf_counter()
        record = run(RunSpec(task=args.task, strategy=args.strategy, detector=args.detector, seed=seed))
        wall_s += time.perf_counter() - start
        sim_s += record.exec_time_s
        successes += record.success
    print(
        f"{args.task} / {args.strategy} / {args.detector}: {args.episodes} episodes, {successes} succeeded, "
        f"{sim_s:.1f} sim-s in {wall_s:.2f} wall-s = {sim_s / wall_s:.1f}x real time "
        f"({wall_s / args.episodes * 1000:.0f} ms per episode, world setup included)"
    )


if __name__ == "__main__":
    main()

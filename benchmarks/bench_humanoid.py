"""Humanoid sim speed and fall rate per task, through the runner (tree, oracle, policy, physics).

A fall is the world's "fall" event (torso below 0.65 m); run-ups that fell before time 0 are
redrawn by the world and counted separately.

Run: .venv/bin/python benchmarks/bench_humanoid.py [--episodes 10] [--strategy doremi]
"""

from __future__ import annotations

import argparse
import time

from doremi_bt.runner import RunSpec, build_episode

TASKS = ("obstacle-avoidance", "move-box", "prepare-food")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--strategy", default="doremi")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    for task in args.tasks.split(","):
        sim_s = wall_s = 0.0
        falls = redrawn = successes = 0
        for seed in range(args.episodes):
            start = time.perf_counter()
            episode, _ = build_episode(RunSpec(task=task, strategy=args.strategy, seed=seed))
            try:
                record = episode.run()
                redrawn += episode.world.run_up_attempts - 1
            finally:
                episode.world.close()
            wall_s += time.perf_counter() - start
            sim_s += record.exec_time_s
            successes += record.success
            falls += any(d["kind"] == "fall" for d in record.disturbances)
        print(
            f"{task} / {args.strategy}: {args.episodes} episodes, {successes} succeeded, "
            f"falls {falls}/{args.episodes} ({100 * falls / args.episodes:.0f}%), run-ups redrawn {redrawn}; "
            f"{sim_s:.1f} sim-s in {wall_s:.1f} wall-s = {sim_s / wall_s:.1f} sim-s per wall-s"
        )


if __name__ == "__main__":
    main()

"""Sim speed of a scripted 3-block stack: pick red, place red on brown, pick green, place green on red.

The world steps at its control period (0.05 s, 12 physics substeps at 240 Hz) in DIRECT mode, no
rendering. Prints sim-seconds per wall-second and the sim duration of each pick and place.

    .venv/bin/python benchmarks/bench_arm_sim.py [--episodes 10] [--ik pinocchio|mink]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from robots.arm_world import ArmWorld, ArmWorldConfig
from robots.motions import Motion, PickMotion, PlaceMotion
from robots.predicates import on

SCRIPT = (
    ("pick", "red block", None),
    ("place", "red block", "brown block"),
    ("pick", "green block", None),
    ("place", "green block", "red block"),
)


def scripted_stack(world: ArmWorld) -> list[tuple[str, float]]:
    """Run :data:`SCRIPT` in a reset ``world``: the arm's physics and motions alone (no tree, no
    detector); return each motion's kind and sim duration [s]."""
    durations = []
    for kind, obj, receptacle in SCRIPT:
        motion: Motion = PickMotion(world, obj) if receptacle is None else PlaceMotion(world, obj, receptacle)
        t0 = world.time_s
        while motion.advance() == "running":
            world.step()
        durations.append((kind, world.time_s - t0))
    return durations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--ik", default="pinocchio")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    durations: dict[str, list[float]] = {"pick": [], "place": []}
    sim_total = wall_total = 0.0
    stacked = 0
    with ArmWorld(ArmWorldConfig(ik=args.ik)) as world:
        for episode in range(args.episodes):
            world.reset(np.random.default_rng(args.seed + episode))
            start = time.perf_counter()
            for kind, duration_s in scripted_stack(world):
                durations[kind].append(duration_s)
            wall_total += time.perf_counter() - start
            sim_total += world.time_s
            stacked += on(world, "red block", "brown block") and on(world, "green block", "red block")
    print(f"3-block stack, {args.episodes} episodes, ik={args.ik}, DIRECT, no rendering")
    print(f"  stacked:             {stacked}/{args.episodes}")
    print(f"  episode sim time:    {sim_total / args.episodes:.2f} s (mean)")
    print(f"  sim speed:           {sim_total / wall_total:.1f} sim-s per wall-s")
    for kind, values in durations.items():
        v = np.array(values)
        print(f"  {kind:<5} duration:      mean {v.mean():.2f} s, min {v.min():.2f} s, max {v.max():.2f} s")


if __name__ == "__main__":
    main()

"""Sim speed of whole episodes through the runner (tree, detector, physics; no dumps), as a ratio
to the arm's physics and motions alone, both measured in this run.

Four kinds of episode run in turn, one of each per seed, ``--rounds`` times, so that a machine
whose speed drifts slows all of them alike:

* physics: ``bench_arm_sim``'s scripted 3-block stack (pick and place motions, no tree, no
  detector) on one world of the task's settings (its drops and place noise), then the arm idle
  for the task's ``settle_s``, as an episode ends: the same kinds of physics as the episodes;
  its resets not timed;
* undisturbed physics: the same script on a default world (no drops, no place noise) without the
  settling, the baseline of the earlier figures (a dropped block and a settling tower cost
  pybullet more per step than a clean stack, so this one reads the episodes slower);
* reused: whole episodes (``runner.run``) sharing one ``WorldCache``, as a ``doremi-bt bench``
  worker runs them (world resets timed, the first build too);
* fresh: the same episodes, each building and closing its own world.

Speed is sim seconds per wall second over a round's episodes of a kind; the ratios divide the
whole episodes' speed by each physics' of the same round; the medians over the rounds are printed.
An episode's sim seconds are all the world simulated: the plan's time and the settling after it
(the goal watched with the robot idle, ``settle_s``), which the record keeps apart
(``exec_time_s``, ``settled_s``); the plan's share is printed beside.

Run: .venv/bin/python benchmarks/bench_episode.py [--task stack] [--episodes 12] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from bench_arm_sim import scripted_stack

from doremi_bt.runner import RunSpec, make_task, run
from doremi_bt.world_cache import WorldCache
from robots.arm_world import ArmWorld, ArmWorldConfig


def physics_episode(world: ArmWorld, seed: int, settle_s: float) -> tuple[float, float]:
    """(sim s, wall s) of the scripted stack's motions and physics, then ``settle_s`` with the arm
    idle (the reset not timed)."""
    world.reset(np.random.default_rng(seed))
    start = time.perf_counter()
    scripted_stack(world)
    for _ in range(round(settle_s / world.config.control_dt_s)):
        world.step()
    return world.time_s, time.perf_counter() - start


def whole_episode(
    args: argparse.Namespace, seed: int, worlds: WorldCache | None
) -> tuple[float, float, bool]:
    """(sim s, wall s, success, plan s) of one whole episode, its world's reset or build timed."""
    spec = RunSpec(task=args.task, strategy=args.strategy, detector=args.detector, seed=seed)
    start = time.perf_counter()
    record = run(spec, worlds=worlds)
    wall_s = time.perf_counter() - start
    return record.exec_time_s + record.settled_s, wall_s, record.success, record.exec_time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="stack")
    parser.add_argument("--strategy", default="doremi")
    parser.add_argument("--detector", default="oracle")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.episodes < 1 or args.rounds < 1:
        parser.error("--episodes and --rounds must be >= 1")
    run(RunSpec(task=args.task, seed=10**6))  # warm the imports and file caches, not timed
    task = make_task(args.task, {})
    task_config = getattr(task, "config", None)
    if not isinstance(task_config, ArmWorldConfig):
        parser.error(f"--task {args.task}: accepted: an arm task (the physics baseline is the arm's)")
    # The script's blocks (brown, red, green) in a world with the task's drops, noise and timing.
    like_episodes = ArmWorldConfig(
        drop_prob_per_s=task_config.drop_prob_per_s,
        place_noise_cm=task_config.place_noise_cm,
        ik=task_config.ik,
        motion_time_scale=task_config.motion_time_scale,
    )
    baselines = {"physics": (like_episodes, task.settle_s), "undisturbed": (ArmWorldConfig(), 0.0)}
    names = (*baselines, "reused", "fresh")
    rows: dict[str, list[float]] = {name: [] for name in names}  # sim-s per wall-s, per round
    ratios: dict[tuple[str, str], list[float]] = {(e, b): [] for e in ("reused", "fresh") for b in baselines}
    per_episode: dict[str, list[float]] = {"reused": [], "fresh": []}
    plan_share: list[float] = []  # of the reused episodes' sim seconds: the plan's (not settling)
    successes = 0
    worlds = WorldCache()  # kept across the rounds, as a bench worker keeps it across its jobs
    physics_worlds = {name: ArmWorld(config) for name, (config, _) in baselines.items()}
    try:
        for _ in range(args.rounds):
            sums = {name: [0.0, 0.0] for name in names}  # [sim s, wall s]
            plan_s = 0.0
            successes = 0
            # One episode of each kind in turn: a drift in the machine's speed slows all alike.
            for seed in range(args.seed, args.seed + args.episodes):
                for name in names:
                    if name in baselines:
                        sim_s, wall_s = physics_episode(physics_worlds[name], seed, baselines[name][1])
                    else:
                        kept = worlds if name == "reused" else None
                        sim_s, wall_s, ok, plan = whole_episode(args, seed, kept)
                        successes += ok and name == "reused"
                        plan_s += plan if name == "reused" else 0.0
                    sums[name][0] += sim_s
                    sums[name][1] += wall_s
            for name in names:
                rows[name].append(sums[name][0] / sums[name][1])
            plan_share.append(plan_s / sums["reused"][0])
            for episode_kind, baseline in ratios:
                ratios[episode_kind, baseline].append(rows[episode_kind][-1] / rows[baseline][-1])
            for name in ("reused", "fresh"):
                per_episode[name].append(sums[name][1] / args.episodes * 1000)
    finally:
        worlds.close()
        for world in physics_worlds.values():
            world.close()
    print(
        f"{args.task} / {args.strategy} / {args.detector}: {args.episodes} episodes x {args.rounds} rounds, "
        f"{successes}/{args.episodes} succeeded; medians over the rounds:"
    )
    print(
        f"  physics and motions alone, the task's drops and noise, then settling: "
        f"{statistics.median(rows['physics']):6.1f} sim-s per wall-s"
    )
    print(
        f"  physics and motions alone, undisturbed, no settling:                  "
        f"{statistics.median(rows['undisturbed']):6.1f} sim-s per wall-s"
    )
    for name in ("reused", "fresh"):
        like, clean = ratios[name, "physics"], ratios[name, "undisturbed"]
        print(
            f"  whole episodes, {name + ' world':13}: {statistics.median(rows[name]):6.1f} sim-s per wall-s "
            f"= {statistics.median(like):.2f}x physics ({', '.join(f'{r:.2f}' for r in like)} per round), "
            f"{statistics.median(clean):.2f}x undisturbed physics; "
            f"{statistics.median(per_episode[name]):.0f} ms per episode"
        )
    share = statistics.median(plan_share)
    print(
        f"  of an episode's sim seconds {share:.0%} are the plan's, the rest settling; counting the plan's "
        f"alone, the reused world's ratio to undisturbed physics would read "
        f"{share * statistics.median(ratios['reused', 'undisturbed']):.2f}x"
    )


if __name__ == "__main__":
    main()

"""Tick overhead of a compiled DoReMi tree against an equivalent hand-built py_trees tree.

Both trees run a 5-step plan, 3 constraints a step, at 20 Hz with the detector asked every 0.2 s;
skills finish after 20 ticks, so every step runs. Skills and detector do no work: what is left is
the trees' own cost. Run: .venv/bin/python benchmarks/bench_tick.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import statistics
import time

import py_trees
from py_trees.common import ParallelPolicy, Status

from doremi_bt.clock import SimClock
from doremi_bt.episode import Episode, EpisodeLimits
from doremi_bt.plan import Constraint, Step
from doremi_bt.planner import ScriptedPlanner
from doremi_bt.skill import SkillLeaf, SkillRegistry
from doremi_bt.symbolic import SymbolicWorld
from trees.doremi import DoReMi

STEPS, CONSTRAINTS, SKILL_TICKS, DT_S, PERIOD_S = 5, 3, 20, 0.05, 0.2


class AlwaysYes:
    def detect(self, observation, constraints):
        return [True] * len(constraints)


class Work(SkillLeaf):
    skill = "work"
    template = "Work on the {obj}"

    def start(self) -> None:
        self.ticks = 0

    def update(self) -> Status:
        self.ticks += 1
        return Status.SUCCESS if self.ticks >= SKILL_TICKS else Status.RUNNING


def compiled_episode() -> Episode:
    steps = [
        Step("work", (f"part {i}",), tuple(Constraint(f"The part {i} is ok {j}") for j in range(CONSTRAINTS)))
        for i in range(STEPS)
    ]
    episode = Episode(
        task="work",
        world=SymbolicWorld(control_dt_s=DT_S),
        planner=ScriptedPlanner(steps),
        strategy=DoReMi(SkillRegistry([Work]), detector_period_s=PERIOD_S),
        detector=AlwaysYes(),
        limits=EpisodeLimits(control_dt_s=DT_S, time_limit_s=1000),
    )
    episode.build()
    return episode


class HandSkill(py_trees.behaviour.Behaviour):
    def initialise(self) -> None:
        self.ticks = 0

    def update(self) -> Status:
        self.ticks += 1
        return Status.SUCCESS if self.ticks >= SKILL_TICKS else Status.RUNNING


class HandCondition(py_trees.behaviour.Behaviour):
    """What a user writes by hand: ask the detector every period, RUNNING while it says yes."""

    def __init__(self, name: str, clock: SimClock, detector: AlwaysYes) -> None:
        super().__init__(name)
        self.clock, self.detector, self.last_s, self.ok = clock, detector, None, True

    def update(self) -> Status:
        now = self.clock.now_s
        if self.last_s is None or now - self.last_s >= PERIOD_S - 1e-9:
            self.ok = self.detector.detect(None, [self.name])[0]
            self.last_s = now
        return Status.RUNNING if self.ok else Status.FAILURE


def hand_tree(clock: SimClock) -> py_trees.trees.BehaviourTree:
    detector = AlwaysYes()
    steps = []
    for i in range(STEPS):
        skill = HandSkill(f"work {i}")
        conditions = [HandCondition(f"part {i} ok {j}?", clock, detector) for j in range(CONSTRAINTS)]
        policy = ParallelPolicy.SuccessOnSelected([skill], synchronise=False)
        steps.append(py_trees.composites.Parallel(f"step {i}", policy=policy, children=[skill, *conditions]))
    plan = py_trees.composites.Sequence("plan", memory=True, children=steps)
    root = py_trees.composites.Selector(
        "root", memory=False, children=[plan, py_trees.behaviours.Running("replan")]
    )
    return py_trees.trees.BehaviourTree(root)


def per_tick_us(run_once, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        ticks, seconds = run_once()
        samples.append(seconds / ticks * 1e6)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    total_ticks = STEPS * SKILL_TICKS

    def compiled_tree_only():
        episode = compiled_episode()
        tree, clock = episode.tree, episode.clock
        start = time.perf_counter()
        for _ in range(total_ticks):
            tree.tick()
            clock.advance()
        return total_ticks, time.perf_counter() - start

    def compiled_with_logging():
        episode = compiled_episode()
        start = time.perf_counter()
        for _ in range(total_ticks):
            episode.tick()
            episode.step_world()
        return total_ticks, time.perf_counter() - start

    def hand_built():
        clock = SimClock(DT_S)
        tree = hand_tree(clock)
        start = time.perf_counter()
        for _ in range(total_ticks):
            tree.tick()
            clock.advance()
        return total_ticks, time.perf_counter() - start

    hand = per_tick_us(hand_built, args.repeats)
    compiled = per_tick_us(compiled_tree_only, args.repeats)
    logged = per_tick_us(compiled_with_logging, args.repeats)
    nodes = len(list(compiled_episode().tree.root.iterate()))
    print(
        f"tree: {STEPS} steps x {CONSTRAINTS} constraints ({nodes} nodes), {total_ticks} ticks, "
        f"median of {args.repeats} runs"
    )
    print(f"hand-built py_trees tree     {hand:7.1f} us/tick")
    print(f"compiled DoReMi tree         {compiled:7.1f} us/tick   ratio {compiled / hand:.2f}x")
    print(f"  + episode status logging   {logged:7.1f} us/tick   ratio {logged / hand:.2f}x")


if __name__ == "__main__":
    main()

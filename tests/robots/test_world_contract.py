"""Both pybullet worlds against the framework's World contract (doremi_bt.world)."""

from __future__ import annotations

import numpy as np

from doremi_bt.testing import check_world
from doremi_bt.world import Disturbance, World
from robots import arm_world, humanoid_world
from robots.arm_world import ArmWorld, ArmWorldConfig
from robots.humanoid_world import CONTROL_DT_S, HumanoidWorld, HumanoidWorldConfig, ObjectSpec, PlaceSpec
from robots.oracle import ArmOracle

HUMANOID_SCENE = HumanoidWorldConfig(places=(PlaceSpec("a", (3.0, 0.0)),), objects=(ObjectSpec("box", "a"),))


def test_both_worlds_are_worlds_and_share_one_disturbance_type() -> None:
    with ArmWorld() as arm, HumanoidWorld(HUMANOID_SCENE) as humanoid:
        worlds: tuple[World, World] = (arm, humanoid)  # mypy checks the members' types here
        assert all(isinstance(w, World) for w in worlds)
        assert arm.control_dt_s == ArmWorldConfig().control_dt_s
        assert humanoid.control_dt_s == CONTROL_DT_S
    with ArmWorld(ArmWorldConfig(control_dt_s=0.1)) as slow:
        assert slow.control_dt_s == 0.1
    assert arm_world.Disturbance is humanoid_world.Disturbance is Disturbance


def test_the_arm_world_passes_check_world_and_describes_each_block() -> None:
    passed = check_world(lambda: ArmWorld(ArmWorldConfig(drop_prob_per_s=0.5, place_noise_cm=2.0)))
    assert "close can be called twice" in passed
    with ArmWorld() as w:
        w.reset(np.random.default_rng(0))
        described = [c.text for c in w.describable_constraints()]
        # Each of 3 blocks: held, on each of the 2 others, in the fixture, on the table.
        assert len(described) == 15 and len(set(described)) == 15
        assert "The red block is on the brown block" in described
        assert "The green block is in the fixture" in described
        oracle = ArmOracle()
        truth = oracle.detect(w.observe(), w.describable_constraints())  # every sentence is judgeable
        assert sum(truth) == 3  # a fresh layout: three blocks on the table, nothing else true


def test_the_humanoid_world_passes_check_world() -> None:
    passed = check_world(lambda: HumanoidWorld(HUMANOID_SCENE), steps=3)
    assert "same seed gives the same observations and disturbances" in passed

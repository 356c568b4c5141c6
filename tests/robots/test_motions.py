"""Pick and place motions: they stack, they halt, they fail with reasons, they take many steps."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from robots.arm_world import ArmWorld, ArmWorldConfig
from robots.motions import Motion, PickMotion, PlaceMotion
from robots.predicates import holding, in_fixture, on


@pytest.fixture(scope="module")
def world() -> Iterator[ArmWorld]:
    with ArmWorld() as w:
        yield w


def run(motion: Motion, world: ArmWorld, limit_steps: int = 200) -> tuple[str, int]:
    """Advance to the end; returns (status, control periods used)."""
    for steps in range(limit_steps):
        status = motion.advance()
        if status != "running":
            return status, steps
        world.step()
    raise AssertionError(f"{motion} still running after {limit_steps} steps")


def settle(world: ArmWorld, seconds: float = 0.5) -> None:
    end = world.time_s + seconds
    while world.time_s < end - 1e-9:
        world.step()


@pytest.mark.parametrize("ik", ["pinocchio", "mink"])
def test_pick_then_place_stacks_red_on_brown(ik: str) -> None:
    with ArmWorld(ArmWorldConfig(ik=ik)) as world:
        world.reset(np.random.default_rng(0))
        pick = PickMotion(world, "red block")
        status, pick_steps = run(pick, world)
        assert (status, pick.message) == ("succeeded", "picked red block")
        assert holding(world, "red block")
        place = PlaceMotion(world, "red block", "brown block")
        status, place_steps = run(place, world)
        assert (status, place.message) == ("succeeded", "placed red block on brown block")
        settle(world)
        assert on(world, "red block", "brown block")
        assert not holding(world, "red block") and world.held_object() is None
        assert not on(world, "brown block", "red block")
        # Advances a little at a time, at roughly the paper's pace.
        assert pick_steps >= 10 and place_steps >= 10
        for steps in (pick_steps, place_steps):
            duration_s = steps * world.config.control_dt_s
            assert duration_s >= 1.0, duration_s  # not rushed
            assert duration_s <= 1.8, duration_s  # nor slower than the paper's pace


def test_three_block_stack_and_topple(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(2))
    for motion in (
        PickMotion(world, "red block"),
        PlaceMotion(world, "red block", "brown block"),
        PickMotion(world, "green block"),
        PlaceMotion(world, "green block", "red block"),
    ):
        assert run(motion, world)[0] == "succeeded", motion
    settle(world)
    assert on(world, "red block", "brown block") and on(world, "green block", "red block")
    assert 5.0 <= world.time_s <= 7.5
    world.schedule_knock("brown block", world.time_s + 0.1, "topple")
    settle(world, 1.5)
    assert not on(world, "green block", "red block")
    assert [d.kind for d in world.disturbances] == ["topple"]
    assert "green block" in world.disturbances[0].description


def test_place_on_fixture(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(4))
    assert run(PickMotion(world, "green block"), world)[0] == "succeeded"
    assert not in_fixture(world, "green block")
    assert run(PlaceMotion(world, "green block", "fixture"), world)[0] == "succeeded"
    settle(world)
    assert in_fixture(world, "green block") and on(world, "green block", "fixture")
    assert not on(world, "red block", "fixture")


def test_halt_mid_pick_holds_the_arm(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    pick = PickMotion(world, "red block")
    for _ in range(5):
        assert pick.advance() == "running"
        world.step()
    assert pick.phase == "approach"
    assert np.abs(world.arm_joint_velocities()).max() > 0.1  # moving when halted
    pick.halt()
    pick.halt()  # idempotent
    q_halt = world.arm_joint_positions()
    for _ in range(10):  # 0.5 s
        assert pick.advance() == "failed"
        world.step()
        assert np.abs(world.arm_joint_positions() - q_halt).max() < 1e-3
    assert pick.phase == "halted" and pick.message == "halted while approaching red block"
    assert world.held_object() is None


def test_halt_before_start_and_after_success(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    never = PickMotion(world, "red block")
    never.halt()
    never.halt()
    assert never.advance() == "failed" and never.message == "halted before start"
    pick = PickMotion(world, "red block")
    assert run(pick, world)[0] == "succeeded"
    pick.halt()  # after the end: keeps the status, leaves suction on
    assert pick.status == "succeeded" and world.suction_on and world.held_object() == "red block"


def test_place_with_nothing_held_fails_clearly(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    place = PlaceMotion(world, "red block", "brown block")
    assert place.advance() == "failed"
    assert place.message == "nothing is held; cannot place red block on brown block"


def test_place_of_another_block_and_double_pick_fail(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    assert run(PickMotion(world, "red block"), world)[0] == "succeeded"
    place = PlaceMotion(world, "green block", "brown block")
    assert place.advance() == "failed" and "holding red block, not green block" in place.message
    pick = PickMotion(world, "green block")
    assert pick.advance() == "failed" and "already holding red block" in pick.message
    fixture = PickMotion(world, "fixture")
    assert fixture.advance() == "failed" and "cannot be picked" in fixture.message


def test_picking_a_block_already_held_low_lifts_it_clear(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    first = PickMotion(world, "red block")
    while not (first.phase == "lift" and first.lifted_m > 0.01):
        first.advance()
        world.step()
    first.halt()  # aborted just after the grasp: the block hangs a centimetre above the table
    assert world.held_object() == "red block" and world.bottom_z("red block") < 0.03
    again = PickMotion(world, "red block")
    status, steps = run(again, world)
    assert (status, again.message) == ("succeeded", "picked red block") and steps > 3
    assert world.held_object() == "red block"
    assert abs(world.bottom_z("red block") - 0.10) < 0.01  # the full lift height above the table
    clear = PickMotion(world, "red block")
    assert clear.advance() == "succeeded" and clear.message == "already holding red block"


def test_pick_fails_when_the_block_is_pushed_away_during_descent(world: ArmWorld) -> None:
    world.reset(np.random.default_rng(0))
    pick = PickMotion(world, "red block")
    while pick.phase != "descend":
        pick.advance()
        world.step()
    world.schedule_knock("red block", world.time_s, "push")
    status, _ = run(pick, world)
    assert status == "failed"
    # the cause is named: the block moved away from where the descent aimed (or left the table)
    assert (
        pick.message.startswith("nothing was grasped: red block ") or "instead of red block" in pick.message
    )
    assert "moved" in pick.message or "off the table" in pick.message or "instead" in pick.message


def test_place_noise_is_drawn_recorded_and_physical() -> None:
    with ArmWorld(ArmWorldConfig(place_noise_cm=8.0)) as world:
        offsets = []
        for seed in range(4):
            world.reset(np.random.default_rng(seed))
            assert run(PickMotion(world, "red block"), world)[0] == "succeeded"
            place = PlaceMotion(world, "red block", "brown block")
            run(place, world)
            settle(world)
            (event,) = [d for d in world.disturbances if d.kind == "place_noise"]
            offset = float(np.linalg.norm(place.offset_m))
            assert 0.0 <= offset <= 0.08 and f"{offset * 100:.2f} cm" in event.description
            offsets.append(offset)
            if offset >= 0.03:  # centre beyond the lower block's edge region: it does not stay on
                assert not on(world, "red block", "brown block")
            elif offset <= 0.01:
                assert on(world, "red block", "brown block")
        assert len(set(offsets)) == 4


def test_the_arm_reaches_blocks_out_to_its_stated_reach(world: ArmWorld) -> None:
    # ARM_REACH_M / ARM_MIN_REACH_M are what a pick refuses beyond; inside them the IK must work.
    from robots.arm_config import ARM_MIN_REACH_M, ARM_REACH_M, HOME_Q, TOOL_DOWN_ROTATION
    from robots.ik import Pose

    world.reset(np.random.default_rng(0))
    for bearing in (-1.5, -0.5, 0.0, 0.7, 1.5):
        for radius in (ARM_MIN_REACH_M, ARM_REACH_M):
            for z in (0.03, 0.12, 0.24):  # a table block's descent, its approach, above a 4-block tower
                xyz = np.array([radius * np.cos(bearing), radius * np.sin(bearing), z])
                result = world.ik.solve(Pose(xyz, TOOL_DOWN_ROTATION), HOME_Q.copy())
                assert result.converged and result.position_error_m <= 2e-3, (bearing, radius, z)

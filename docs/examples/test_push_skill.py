"""Tick-level tests of the push skill that use only the fixtures of doremi_bt's pytest plugin
(no conftest): ``task_world`` builds and closes a task's world, ``run_skill`` ticks a leaf to its
end, ``symbolic_episode`` and ``ticks`` drive a whole tree.
Run: .venv/bin/python -m pytest docs/examples/test_push_skill.py"""

import pytest
from py_trees.common import Status

from doremi_bt.errors import ConfigError
from doremi_bt.skill_check import check_skill
from doremi_bt.testing import ScriptedDetector, assert_statuses, node
from skills.push import Push


def test_push_moves_the_block_ten_cm_left(task_world, run_skill):
    world = task_world("stack", drop_prob_per_s=0.0, place_noise_cm=0.0)
    start = world.object_position("red block")
    push = Push("red block", "left")
    ticks = run_skill(push, world)
    assert push.status == Status.SUCCESS, push.feedback_message
    moved = world.object_position("red block") - start
    assert moved[1] > 0.07 and abs(moved[0]) < 0.03  # +y is the robot's left
    assert ticks < 60  # 36 control periods: ~1.8 s


def test_an_aborted_push_holds_the_arm_where_it_is(task_world):
    world = task_world("stack")
    push = Push("red block", "forward")
    push.setup(world=world)
    for _ in range(15):  # mid-way down beside the block
        push.tick_once()
        world.step()
    push.stop(Status.INVALID)  # what a violated constraint does to it
    assert push.motion.status == "failed" and push.motion.message.startswith("halted while")
    still = world.tool_pose().position
    for _ in range(5):
        world.step()
    assert abs(world.tool_pose().position - still).max() < 0.01


def test_push_conforms_and_refuses_an_unknown_direction(task_world):
    world = task_world("stack")
    check_skill(Push, args=("red block", "left"), world=world, step_world=lambda w: w.step(), max_ticks=80)
    with pytest.raises(ConfigError, match="accepted: left, right, forward, back"):
        Push("red block", "up").setup(world=world)


def test_the_plugin_ticks_a_symbolic_tree(symbolic_episode, ticks):
    plan = "(1) Pick the red block, [Constraint: The robot is holding red block],"
    episode = symbolic_episode(
        plan, detector=ScriptedDetector(fail_from_s={"The robot is holding red block": 0.5})
    )
    pick = node(episode, "pick(red block)")
    ticks(episode, 11)  # 11. t=0.50  holding? No -> pick INVALID -> Replan R, plan swapped
    assert pick.status == Status.INVALID
    assert [(v.constraint, v.t_s) for v in episode.violations] == [("The robot is holding red block", 0.5)]
    assert_statuses(episode, {"DoReMi": "R", "Replan": "R"})

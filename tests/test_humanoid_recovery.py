"""Humanoid recovery that does not depend on a tuned seed: a fall is a fact the oracle judges, the
skills sense and the planner answers (get up, or stop naming the fall); a pick waits until a
dropped box is at rest; turns are monitored and turn away from the side the obstacle is on."""

import numpy as np
import pytest
from py_trees.common import Status

from doremi_bt.clock import SimClock
from doremi_bt.errors import PlannerError
from doremi_bt.facts import Fact, parse_fact
from doremi_bt.plan import Constraint, Feedback, Step
from doremi_bt.planner import ExecutedStep, rollout
from doremi_bt.runner import RunSpec, build_episode, run
from robots.humanoid_oracle import HumanoidOracle
from robots.humanoid_world import CONTROL_DT_S, HumanoidWorld, HumanoidWorldConfig, ObjectSpec, PlaceSpec
from skills.humanoid import REST_SPEED_M_S, GoForward, PickUp
from trees.humanoid_planner import STANDING, HumanoidPlanner

COURSE = "Reach the finish line"
MOVE = "Move the box from the sofa to the gray table"
SCENE = HumanoidWorldConfig(
    places=(PlaceSpec("sofa", (12.0, 4.0)), PlaceSpec("gray table", (6.0, -8.0))),
    objects=(ObjectSpec("box", "sofa"),),
    drop_at_s=(0.5, 30.0),
)


@pytest.fixture(scope="module")
def world():
    with HumanoidWorld(SCENE) as w:
        yield w


def tick(world, leaf, max_s, clock=None):
    clock = clock or SimClock(CONTROL_DT_S)
    leaf.setup(world=world, clock=clock)
    for _ in range(round(max_s / CONTROL_DT_S)):
        leaf.tick_once()
        if leaf.status != Status.RUNNING:
            break
        world.step()
        clock.advance(CONTROL_DT_S)
    return leaf.status


def test_the_standing_fact_reads_in_every_form_and_the_oracle_judges_a_fall(world):
    assert parse_fact("The robot is standing") == Fact("standing")
    assert parse_fact("the robot is not standing") == Fact("standing", (), True)
    assert parse_fact("The robot has fallen") == Fact("standing", (), True)
    assert Fact("standing", (), True).sentence() == "the robot is not standing"
    world.reset(np.random.default_rng(0))
    oracle, standing = HumanoidOracle(), [Constraint(STANDING)]
    assert oracle.detect(world, standing) == [True]
    assert STANDING in [c.text for c in world.describable_constraints()]
    x, y, _ = world.torso_position()
    world.set_torso_pose((x, y, 0.3), (0.0, -1.5, 0.0))  # knocked onto its back mid-walk
    leaf = GoForward("5 m")
    assert tick(world, leaf, 2.0) == Status.FAILURE
    assert world.fallen and world.falls == 1
    assert [d.kind for d in world.disturbances if d.kind == "fall"] == ["fall"]
    assert oracle.detect(world, standing) == [False]


def test_a_scheduled_drop_with_nothing_carried_is_skipped_and_the_rest_are_pending(world):
    world.reset(np.random.default_rng(1))
    assert [(d.kind, d.t_s) for d in world.pending_disturbances] == [("drop", 0.5), ("drop", 30.0)]
    world.step(CONTROL_DT_S * 40)  # past 0.5 s with empty hands
    skipped = [d for d in world.disturbances if d.kind == "drop"]
    assert len(skipped) == 1 and not skipped[0].happened and "nothing was carried" in skipped[0].skipped
    assert [d.t_s for d in world.pending_disturbances] == [30.0]


def test_a_pick_right_after_a_drop_waits_until_the_box_is_at_rest(world):
    world.reset(np.random.default_rng(2))
    world.attach("box")
    world.drop_held("knocked out of the hands (test)")
    assert world.object_speed("box") > REST_SPEED_M_S  # still falling
    leaf = PickUp("box")
    waited = []
    leaf.setup(world=world, clock=SimClock(CONTROL_DT_S))
    for _ in range(round(30.0 / CONTROL_DT_S)):
        speed = world.object_speed("box")
        leaf.tick_once()
        if world.held_object() == "box":
            assert speed < REST_SPEED_M_S  # attached only once at rest
            break
        waited.append(speed)
        world.step()
    assert world.held_object() == "box"
    assert max(waited) > REST_SPEED_M_S and len(waited) * CONTROL_DT_S > 0.06


def test_the_planner_gets_up_after_a_fall_and_stops_naming_it_when_it_cannot():
    planner = HumanoidPlanner()
    walk = rollout(planner, COURSE, (), (), 10)[0]
    assert Constraint(STANDING) in walk.constraints
    fell = Feedback("(1) Go to the finish line did not succeed, the robot is not standing")
    history = (ExecutedStep(walk, "failed", (fell,)),)
    plan = rollout(planner, COURSE, history, (fell,), 10)
    assert plan[0] == Step("get up", (), (Constraint(STANDING),))
    assert plan[1].skill == "go to"  # then the walk again
    still_down = Feedback("(2) Get up did not succeed, the robot is not standing")
    tried = (*history, ExecutedStep(plan[0], "failed", (still_down,)))
    with pytest.raises(PlannerError, match=r"fell .*could not get up"):
        planner.next_step(COURSE, tried, (still_down,))
    carrying = rollout(planner, MOVE, (), (), 10)
    assert all(Constraint(STANDING) in s.constraints for s in carrying)


def test_turns_are_monitored_and_turn_away_from_the_obstacle_side():
    planner = HumanoidPlanner()
    walk = rollout(planner, COURSE, (), (), 10)[0]
    for side, away in (("left", "right"), ("right", "left")):
        blocked = Feedback(f"there is an obstacle in front, the obstacle is on the {side}")
        history = (ExecutedStep(walk, "aborted", (blocked,)),)
        turn = rollout(planner, COURSE, history, (blocked,), 10)[0]
        assert (turn.skill, turn.args) == ("turn", (away,))
        assert Constraint(STANDING) in turn.constraints


def test_a_fall_in_an_episode_is_reported_and_ends_it_with_the_fall_as_the_reason():
    # Inner Monologue runs into the obstacle and falls (seed 0); the planner is told and answers.
    spec = RunSpec(
        task="obstacle-avoidance", strategy="inner-monologue", seed=0, task_options={"density": 1.0}
    )
    record = run(spec)
    assert any(d["kind"] == "fall" for d in record.disturbances)
    assert any("Get up" in s for s in record.steps)
    if not record.success:
        assert "fell" in (record.failure_reason or "") and "replanning budget" not in record.failure_reason


def test_doremi_turns_to_the_free_side_the_detector_reports():
    record = run(RunSpec(task="obstacle-avoidance", strategy="doremi", seed=0, task_options={"density": 1.0}))
    assert record.violations[0]["constraint"] == "There is no obstacle in front"
    side = "left" if record.violations[1]["constraint"].endswith("left") else "right"
    away = {"left": "right", "right": "left"}[side]
    assert any(f"Turn {away}" in s for s in record.steps)
    assert record.success, record.failure_reason


def test_a_fall_reaches_the_planner_through_the_detector():
    # No skill reports the fall itself: every step keeps "The robot is standing", which the
    # detector (here the oracle) judges in the failed step's feedback.
    episode, _ = build_episode(RunSpec(task="obstacle-avoidance", seed=0))
    try:
        episode.build()
        knocked = False
        while not episode.tick() and not episode.events.of_kind("replan"):
            world = episode.world
            if not knocked and world.time_s >= 2.0:
                x, y, _ = world.torso_position()
                world.set_torso_pose((x, y, 0.3), (0.0, -1.5, 0.0))  # onto its back mid-walk
                knocked = True
            episode.step_world()
    finally:
        episode.world.close()
    (replan, *_) = episode.events.of_kind("replan")
    assert knocked and replan["reason"] in ("step failed", "violation")
    feedback, *scene = replan["feedback"]
    assert "the robot is not standing" in feedback
    assert [s.startswith("[Scene description:") for s in scene] == [replan["reason"] == "step failed"]
    ended = episode.events.of_kind("skill_ended")
    assert ended and all("sensed" not in e for e in ended)

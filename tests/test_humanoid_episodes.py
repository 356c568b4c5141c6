"""Humanoid episodes through the real tree, planner and oracle: a dropped box is caught within one
detector period and recovered at once by DoReMi, and only after the walk by Inner Monologue; an
obstacle ahead makes DoReMi turn away. Plus the rule planner's recoveries, tick-free."""

import pytest

from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.plan import Constraint, Feedback, Step
from doremi_bt.planner import ExecutedStep, rollout
from doremi_bt.runner import RunSpec, run
from robots.humanoid_world import CONTROL_DT_S
from trees.bench_grids_humanoid import HUMANOID
from trees.humanoid_planner import HumanoidPlanner
from trees.humanoid_tasks import MoveBox, ObstacleAvoidance, PrepareFood

DROP_AT_S = 9.0  # mid-walk from the sofa to the gray table with seed 0 (carrying from ~6 s)
MOVE = "Move the box from the sofa to the gray table"


def move_box(strategy, **options):
    spec = RunSpec(
        task="move-box",
        strategy=strategy,
        seed=0,
        task_options={"drop_prob_per_s": 0.0, "drop_at_s": DROP_AT_S, **options},
    )
    return run(spec)


def test_doremi_catches_a_dropped_box_within_one_detector_period_and_recovers():
    record = move_box("doremi")
    drops = [d for d in record.disturbances if d["kind"] == "drop"]
    assert [d["t_s"] for d in drops] == [pytest.approx(DROP_AT_S, abs=CONTROL_DT_S)]
    violation = record.violations[0]
    assert violation["constraint"] == "The robot is holding the box"
    assert "Go to the gray table" in violation["step"]
    latency = violation["t_s"] - drops[0]["t_s"]
    assert 0.0 < latency <= 0.2 + CONTROL_DT_S + 1e-9  # one detector period Δt (plus a tick)
    # Measured from when ground truth saw "holding" go false: the drop's control period, or the next.
    assert latency - CONTROL_DT_S - 1e-6 <= record.reaction_latencies_s[0] <= latency + 1e-6
    assert record.steps[2].endswith("Go to the gray table: aborted")
    assert "Pick up the box: succeeded" in record.steps[3]
    assert record.success, record.failure_reason


def test_inner_monologue_recovers_only_after_the_walk_ends():
    record = move_box("inner-monologue")
    assert record.success, record.failure_reason
    assert record.aborts == 0 and not record.violations
    assert record.steps[2].endswith("Go to the gray table: succeeded")  # walked on without the box
    assert "Pick up the box" in record.steps[3]
    doremi = move_box("doremi")
    assert record.exec_time_s > doremi.exec_time_s + 10.0


def test_doremi_turns_away_from_an_obstacle_and_saycan_runs_into_it():
    options = {"density": 1.0}
    doremi = run(RunSpec(task="obstacle-avoidance", strategy="doremi", seed=3, task_options=options))
    assert doremi.success, doremi.failure_reason
    assert doremi.violations[0]["constraint"] == "There is no obstacle in front"
    assert any("Turn left: succeeded" in s for s in doremi.steps)
    saycan = run(RunSpec(task="obstacle-avoidance", strategy="saycan", seed=3, task_options=options))
    assert not saycan.success
    assert any(d["kind"] == "collision" for d in saycan.disturbances)


def test_the_same_seed_gives_the_same_episode():
    spec = RunSpec(task="prepare-food", strategy="doremi", seed=5, time_limit_s=12.0)
    first, second = run(spec).to_dict(), run(spec).to_dict()
    assert first == second
    other = run(RunSpec(task="prepare-food", strategy="doremi", seed=6, time_limit_s=12.0)).to_dict()
    assert other != first


def test_planner_answers_an_obstacle_with_turn_sidestep_and_the_line_again():
    planner = HumanoidPlanner()
    task = "Reach the finish line"
    first = rollout(planner, task, (), (), 10)
    assert [(s.skill, s.args) for s in first] == [("go to", ("finish line",))]
    assert first[0].constraints[0].text == "There is no obstacle in front"
    blocked = Feedback("there is an obstacle in front")
    history = (ExecutedStep(first[0], "aborted", (blocked,)),)
    recovery = rollout(planner, task, history, (blocked,), 10)
    assert [(s.skill, s.args) for s in recovery] == [
        ("turn", ("left",)),
        ("go forward", ("3 m",)),
        ("go to", ("finish line",)),
    ]
    again = (
        *history,
        ExecutedStep(recovery[0], "succeeded"),
        ExecutedStep(recovery[1], "aborted", (blocked,)),
    )
    # No side named in the feedback: alternate; turns keep "The robot is standing" like walks.
    assert rollout(planner, task, again, (blocked,), 10)[0] == Step(
        "turn", ("right",), (Constraint("The robot is standing"),)
    )


def test_planner_picks_up_a_dropped_box_and_trusts_a_scene_description():
    planner = HumanoidPlanner()
    plan = rollout(planner, MOVE, (), (), 10)
    assert [s.skill for s in plan] == ["go to", "pick up", "go to", "put down"]
    assert plan[3].constraints[1].text == "The box is on the gray table"
    dropped = Feedback("the robot is not holding box")
    history = (
        ExecutedStep(plan[0], "succeeded"),
        ExecutedStep(plan[1], "succeeded"),
        ExecutedStep(plan[2], "aborted", (dropped,)),
    )
    assert [s.skill for s in rollout(planner, MOVE, history, (dropped,), 10)] == [
        "pick up",
        "go to",
        "put down",
    ]
    scene = Feedback("the box is on the gray table", "Scene description")
    assert rollout(planner, MOVE, (ExecutedStep(plan[0], "succeeded"),), (scene,), 10) == []
    foods = "Prepare a meal: bring the apple, the banana and the bread to the dining table"
    picks = [s.args for s in rollout(planner, foods, (), (), 20) if s.skill == "pick up"]
    assert picks == [("apple",), ("banana",), ("bread",)]
    with pytest.raises(PlannerError, match="accepts"):
        planner.next_step("Dance a waltz", (), ())


def test_task_options_are_validated_and_settings_match_the_paper_labels():
    with pytest.raises(ConfigError, match="density"):
        ObstacleAvoidance(density=1.5)
    with pytest.raises(ConfigError, match="drop_prob_per_s"):
        MoveBox(drop_prob_per_s=-0.1)
    with pytest.raises(ConfigError, match=r"drop_at_s"):
        MoveBox(drop_at_s="soon")
    with pytest.raises(ConfigError, match="foods"):
        PrepareFood(foods=9)
    labels = {(s.task, s.disturbance) for s in HUMANOID.settings}
    assert {(HUMANOID.paper_task[t], d) for t, d in labels} == set(HUMANOID.paper)
    assert HUMANOID.paper_value(HUMANOID.settings[4], "doremi", "sr") == 95.0

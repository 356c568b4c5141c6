"""Every strategy's tree shape, tick by tick, on the symbolic world (20 Hz ticks, Δt = 0.2 s,
picks and places of 1 s). Statuses are written beside each tick as R/S/F/- (INVALID)."""

import pytest
from py_trees.common import Status

from doremi_bt.episode import EpisodeLimits
from doremi_bt.errors import ConfigError
from doremi_bt.registry import STRATEGIES
from doremi_bt.symbolic import SYMBOLIC_SKILLS, SymbolicWorld
from doremi_bt.testing import ScriptedDetector, assert_statuses, make_symbolic_episode, node

PLAN = """
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""
PICK = "pick(red block)"
PLACE = "place(red block, brown block)"
HOLDING = "The robot is holding red block?"
ON = "the red block is on the brown block?"


def test_doremi_aborts_the_skill_on_a_violation_and_swaps_in_a_new_plan(ticks):
    detector = ScriptedDetector(fail_from_s={"The robot is holding red block": 1.5})
    episode = make_symbolic_episode(PLAN, strategy="doremi", detector=detector)
    tree = episode.tree
    ticks(episode, 1)  # 1. t=0.00  DoReMi R [Plan R [(1) R [pick R, holding? R], (2) -], Replan -]
    assert_statuses(
        tree,
        {"DoReMi": "R", "Plan": "R", "(1) Pick the red block": "R", PICK: "R", HOLDING: "R", "Replan": "-"},
    )
    ticks(episode, 20)  # 21. t=1.00  pick S -> (2) starts in the same tick
    assert_statuses(
        tree,
        {
            "(1) Pick the red block": "S",
            PICK: "S",
            "(2) Place the red block on the brown block": "R",
            PLACE: "R",
        },
    )
    old_place, old_holding = node(tree, PLACE), node(tree, HOLDING, 2)
    old_plan = tree.plan
    ticks(episode, 11)  # 32. t=1.55  the violation started at 1.5 s but the next query is at 1.6 s
    assert old_place.status == Status.RUNNING and not episode.violations
    episode.tick()  # 33. t=1.60  holding? F -> (2) F stops place (INVALID) -> Plan F -> Replan R; swap after the tick
    assert old_holding.status == Status.FAILURE
    assert old_place.status == Status.INVALID
    assert old_plan.status == Status.FAILURE
    assert tree.plan is not old_plan
    assert_statuses(tree, {"DoReMi": "R", "Replan": "R", "(3) Place the red block on the brown block": "-"})
    assert [(v.t_s, v.constraint) for v in episode.violations] == [(1.6, "The robot is holding red block")]
    last_call_feedback = episode.planner.calls[-1][2]
    assert [f.render() for f in last_call_feedback] == [
        "[Detector feedback: the robot is not holding red block, the red block is on the brown block]"
    ]
    assert episode.history[1].outcome == "aborted" and episode.history[1].feedback == last_call_feedback
    detector.fail_from_s.clear()
    episode.step_world()
    episode.tick()  # 34. t=1.65  the new plan runs, Replan -
    assert_statuses(tree, {"(3) Place the red block on the brown block": "R", PLACE: "R", "Replan": "-"})
    episode.step_world()
    ticks(episode, 40)  # 54. t=2.65  place S -> Plan S -> DoReMi S
    assert episode.success and episode.replans == 1 and tree.count == 54
    assert_statuses(tree, {"DoReMi": "S", "Plan": "S"})


def test_saycan_runs_open_loop_and_assumes_every_step_succeeds(ticks):
    world = SymbolicWorld()
    world.support["brown block"] = "red block"  # brown sits on red: the pick must fail
    detector = ScriptedDetector()
    red_on_brown = lambda w: w.observe().on("red block", "brown block")  # noqa: E731
    episode = make_symbolic_episode(
        PLAN, strategy="saycan", detector=detector, world=world, goal_check=red_on_brown
    )
    ticks(episode, 1)  # 1. SayCan R [Plan R [Assume (1) R [pick R], Assume (2) -]]
    assert_statuses(episode, {"SayCan": "R", "Plan": "R", "Assume (1) Pick the red block": "R", PICK: "R"})
    ticks(
        episode, 10
    )  # 11. t=0.50 the grasp fails: pick F, Assume (1) S, place starts and fails (not holding)
    assert_statuses(episode, {PICK: "F", "Assume (1) Pick the red block": "S", PLACE: "F", "SayCan": "S"})
    assert episode.finished and not episode.success  # the goal check decides
    assert "goal check failed" in episode.failure_reason
    assert detector.calls == [] and episode.replans == 0


def test_retry_repeats_a_pick_and_place_until_the_success_check_passes(ticks):
    detector = ScriptedDetector({"the red block is on the brown block": [False]})
    episode = make_symbolic_episode(PLAN, strategy="retry", detector=detector)
    check = "Succeeded (2) Place the red block on the brown block?"
    ticks(episode, 41)  # 41. t=2.00 place S, check F (scripted No) -> Retry R (attempt 1 of 3 failed)
    assert_statuses(episode, {PLACE: "S", check: "F", "Retry x3": "R", "CLIPort retry": "R"})
    ticks(episode, 1)  # 42. t=2.05 the attempt restarts from the pick
    assert_statuses(episode, {PICK: "R", check: "-", "Retry x3": "R"})
    ticks(episode, 40)  # 82. t=4.05 second attempt: check S -> Retry S -> done
    assert_statuses(episode, {check: "S", "Retry x3": "S", "CLIPort retry": "S"})
    assert episode.success and len(detector.calls) == 2


def test_retry_is_bounded(ticks):
    detector = ScriptedDetector(default=False)
    episode = make_symbolic_episode(PLAN, strategy="retry", detector=detector, max_attempts=2)
    ticks(episode, 200)
    assert not episode.success and len(detector.calls) == 2
    assert "Succeeded (2) Place the red block on the brown block?" in episode.failure_reason
    with pytest.raises(ConfigError, match="max_attempts"):
        STRATEGIES.get("retry")(SYMBOLIC_SKILLS, max_attempts=0)


def test_inner_monologue_replans_when_each_step_ends(ticks):
    detector = ScriptedDetector()
    episode = make_symbolic_episode(PLAN, strategy="inner-monologue", detector=detector)
    after_pick = "After (1) Pick the red block"
    ticks(episode, 20)  # 20. t=0.95 pick R; nothing asked while a skill runs
    assert_statuses(episode, {PICK: "R", after_pick: "-"})
    assert detector.calls == []
    ticks(episode, 1)  # 21. t=1.00 pick S -> After (1) R: success check + scene description, replan
    assert episode.replans == 1
    feedback = [f.render() for f in episode.planner.calls[-1][2]]
    assert feedback[0] == "[Success detector: the robot is holding red block]"
    assert feedback[1].startswith("[Scene description: ")
    assert_statuses(episode, {"Inner Monologue": "R", PLACE: "-"})
    ticks(episode, 1)  # 22. t=1.05 the new plan's place runs
    assert_statuses(episode, {PLACE: "R"})
    ticks(episode, 30)
    assert episode.success and episode.replans == 2  # one after each step


def test_im_oracle_takes_feedback_from_ground_truth(ticks):
    detector = ScriptedDetector(default=False)  # a useless detector that IM-Oracle never asks
    episode = make_symbolic_episode(PLAN, strategy="im-oracle", detector=detector)
    ticks(episode, 60)
    assert episode.success and detector.calls == []
    sources = {e["source"] for e in episode.events.of_kind("detector_query")}
    assert sources == {"oracle"}


def test_periodic_replans_every_k_seconds_aborting_what_runs(ticks):
    episode = make_symbolic_episode(PLAN, strategy="periodic", period_s=1.5)
    ticks(episode, 30)  # 30. t=1.45 place R, timer R
    assert_statuses(episode, {PLACE: "R", "Every 1.5 s": "R"})
    ticks(episode, 1)  # 31. t=1.50 timer F -> Parallel F stops place (INVALID) -> Replan R
    assert_statuses(episode, {"Periodic replan": "R", "Replan": "R"})
    assert episode.replans == 1 and episode.aborts == 1
    feedback = [f.render() for f in episode.planner.calls[-1][2]]
    assert feedback == ["[Scene description: the robot is holding red block]"]
    ticks(episode, 100)
    assert episode.success


def test_strategy_options_are_validated():
    with pytest.raises(
        ConfigError, match=r"does not take the option\(s\) \['colour'\]; accepted: confirmations"
    ):
        STRATEGIES.get("doremi")(SYMBOLIC_SKILLS, colour="blue")
    with pytest.raises(ConfigError, match="accepted: none"):
        STRATEGIES.get("saycan")(SYMBOLIC_SKILLS, colour="blue")
    with pytest.raises(ConfigError, match="replan period"):
        STRATEGIES.get("periodic")(SYMBOLIC_SKILLS, period_s=0)
    with pytest.raises(ConfigError, match="detector_period_s"):
        STRATEGIES.get("doremi")(SYMBOLIC_SKILLS, detector_period_s=-1)


def test_unknown_strategy_lists_the_known_ones():
    with pytest.raises(KeyError, match="doremi, im-oracle, inner-monologue, periodic, retry, saycan"):
        STRATEGIES.get("yolo")


@pytest.mark.parametrize(
    "strategy", ["doremi", "saycan", "retry", "inner-monologue", "im-oracle", "periodic"]
)
def test_every_strategy_finishes_an_undisturbed_episode(strategy):
    episode = make_symbolic_episode(PLAN, strategy=strategy, limits=EpisodeLimits(time_limit_s=10))
    assert episode.run().success

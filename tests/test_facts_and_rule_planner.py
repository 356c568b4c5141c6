"""Facts behind constraint sentences, and the rule planner's recovery from feedback alone."""

import pytest

from doremi_bt.errors import PlannerError, PlanParseError
from doremi_bt.facts import Fact, negate_sentence, parse_fact, require_fact
from doremi_bt.plan import Feedback, render_step
from doremi_bt.planner import ExecutedStep, rollout
from doremi_bt.rule_planner import RulePlanner

STACK = "Stack blocks in the order of brown, red, and green"


@pytest.mark.parametrize(
    ("text", "fact"),
    [
        ("The robot is holding red block", Fact("holding", ("red block",))),
        ("the robot is not holding the red block", Fact("holding", ("red block",), negated=True)),
        ("The red block is on the brown block", Fact("on", ("red block", "brown block"))),
        ("the red block is not on top of the brown block.", Fact("on", ("red block", "brown block"), True)),
        ("The red block is in the fixture", Fact("in", ("red block", "fixture"))),
        ("The path in front is clear", Fact("path_clear", ())),
    ],
)
def test_parse_fact(text, fact):
    assert parse_fact(text) == fact


def test_negation_round_trips_through_sentences():
    assert negate_sentence("The red block is on the brown block") == "the red block is not on the brown block"
    assert negate_sentence("the robot is not holding red block") == "the robot is holding red block"
    assert negate_sentence("The lid is open") == "the lid is not open"
    assert negate_sentence("There is no obstacle in front") == "there is an obstacle in front"
    assert negate_sentence("there is an obstacle in front") == "there is no obstacle in front"
    assert parse_fact(Fact("on", ("a block", "b block"), True).sentence()) == Fact(
        "on", ("a block", "b block"), True
    )


def test_require_fact_lists_forms():
    with pytest.raises(PlanParseError, match="The robot is holding <obj>"):
        require_fact("the vibes are good")


def plan_texts(history=(), feedback=()):
    steps = rollout(RulePlanner(), STACK, history, feedback, max_steps=20)
    return [render_step(s) for s in steps]


def test_plans_the_papers_stack():
    assert plan_texts() == [
        "Pick the red block, [Constraint: The robot is holding red block],",
        "Place the red block on the brown block, [Constraint: The robot is holding red block, "
        "the red block is on the brown block],",
        "Pick the green block, [Constraint: The robot is holding green block, the red block is on the brown block],",
        "Place the green block on the red block, [Constraint: The robot is holding green block, "
        "the green block is on the red block, the red block is on the brown block],",
    ]


def test_recovers_from_a_drop_using_only_feedback():
    steps = rollout(RulePlanner(), STACK, (), (), 20)
    history = [
        ExecutedStep(steps[0], "succeeded"),
        ExecutedStep(steps[1], "aborted", (Feedback("the robot is not holding red block"),)),
    ]
    assert plan_texts(history)[0].startswith("Pick the red block")


def test_recovers_from_a_collapsed_tower():
    steps = rollout(RulePlanner(), STACK, (), (), 20)
    history = [
        ExecutedStep(steps[0], "succeeded"),
        ExecutedStep(steps[1], "succeeded"),
        ExecutedStep(steps[2], "aborted"),
    ]
    feedback = (Feedback("the red block is not on the brown block, the robot is holding green block"),)
    texts = plan_texts(history, feedback)
    # Put the held green block down, then rebuild from red.
    assert texts[0].startswith("Place the green block on the table")
    assert texts[1].startswith("Pick the red block")
    assert texts[2].startswith("Place the red block on the brown block")


def test_scene_description_is_a_closed_world():
    feedback = (Feedback("the red block is on the brown block", "Scene description"),)
    texts = plan_texts((), feedback)
    assert texts[0].startswith("Pick the green block")


def test_pick_place_instruction():
    steps = rollout(RulePlanner(), "Put the red block in the fixture", (), (), 5)
    assert [render_step(s) for s in steps] == [
        "Pick the red block, [Constraint: The robot is holding red block],",
        "Place the red block on the fixture, [Constraint: The robot is holding red block, "
        "the red block is in the fixture],",
    ]


def test_unknown_instruction_says_what_is_accepted():
    with pytest.raises(PlannerError, match="Stack blocks in the order of"):
        RulePlanner().next_step("make me a sandwich", (), ())


def _stalled(action, outcome):
    return Feedback(f"{action} {outcome} 2 times in a row with nothing changed", "Progress")


def test_a_stalled_pick_puts_down_the_block_last_picked_and_then_picks_again():
    steps = rollout(RulePlanner(), STACK, (), (), 20)  # pick red, place red on brown, pick green, ...
    history = [ExecutedStep(steps[0], "succeeded"), ExecutedStep(steps[1], "succeeded")]
    history += [ExecutedStep(steps[2], "succeeded"), ExecutedStep(steps[3], "aborted")]
    # The tower fell; green is read as not held, but the cup still holds it: picking red fails.
    refused = ExecutedStep(steps[0], "failed")
    said = Feedback("the robot is not holding green block, the red block is not on the brown block")
    # The first failure is retried as it was; the note changes the plan's first step only.
    assert plan_texts([*history, refused], (said,))[0].startswith("Pick the red block")
    texts = plan_texts([*history, refused, refused], (said, _stalled("Pick the red block", "failed")))
    assert texts[0].startswith("Place the green block on the table")
    assert texts[1].startswith("Pick the red block")
    # Nothing picked and not placed since: no guess, the step stays.
    lone = plan_texts([ExecutedStep(steps[0], "failed")] * 2, (_stalled("Pick the red block", "failed"),))
    assert lone[0].startswith("Pick the red block")


def test_a_stalled_pick_puts_down_a_block_whose_pick_the_monitor_cut_off():
    steps = rollout(RulePlanner(), STACK, (), (), 20)  # pick red, place red on brown, pick green, ...
    # The pick of green was aborted after the cup had grasped it; a knock then took red off brown.
    history = [ExecutedStep(steps[0], "succeeded"), ExecutedStep(steps[1], "succeeded")]
    history += [ExecutedStep(steps[2], "aborted")]
    said = Feedback("the robot is not holding green block, the red block is not on the brown block")
    refused = ExecutedStep(steps[0], "failed")  # the cup still holds green: picking red fails
    texts = plan_texts([*history, refused, refused], (said, _stalled("Pick the red block", "failed")))
    assert texts[0].startswith("Place the green block on the table")
    # A place since puts that block down: no guess.
    placed = [*history, ExecutedStep(steps[1], "succeeded"), refused, refused]
    lone = plan_texts(placed, (said, _stalled("Pick the red block", "failed")))
    assert lone[0].startswith("Pick the red block")


def test_a_place_whose_regrasp_fails_too_puts_down_the_block_the_cup_holds():
    steps = rollout(RulePlanner(), STACK, (), (), 20)  # pick red, place red on brown, pick green, ...
    # Green was picked and its place cut off; the detector reads red held (the cup holds green).
    history = [ExecutedStep(steps[0], "succeeded"), ExecutedStep(steps[1], "succeeded")]
    history += [ExecutedStep(steps[2], "succeeded"), ExecutedStep(steps[3], "aborted")]
    said = Feedback("the robot is holding red block, the red block is not on the brown block")
    assert plan_texts(history, (said,))[0].startswith("Place the red block on the brown block")
    place = ExecutedStep(RulePlanner().next_step(STACK, history, (said,)), "failed")
    stalled_place = _stalled("Place the red block on the brown block", "failed")
    history += [place, ExecutedStep(place.step, "failed", (said, stalled_place))]
    assert plan_texts(history, (said,))[0].startswith("Pick the red block")  # the note still holds
    pick = ExecutedStep(RulePlanner().next_step(STACK, history, (said,)), "failed")
    history += [pick, pick]
    texts = plan_texts(history, (said, _stalled("Pick the red block", "failed")))
    assert texts[0].startswith("Place the green block on the table")
    # A step that succeeded since ends what the notes said.
    moved_on = [*history, ExecutedStep(steps[0], "succeeded")]
    assert not plan_texts(moved_on, (said,))[0].startswith("Place the green block on the table")


def test_a_pick_that_keeps_succeeding_is_believed_over_a_detector_reading_the_cup_empty():
    steps = rollout(RulePlanner(), STACK, (), (), 20)
    said = Feedback("the robot is not holding red block")
    history = [ExecutedStep(steps[0], "succeeded", (said,))] * 2
    assert plan_texts(history, (said,))[0].startswith("Pick the red block")
    texts = plan_texts(history, (said, _stalled("Pick the red block", "succeeded")))
    assert texts[0].startswith("Place the red block on the brown block")


def test_a_stalled_place_grasps_the_block_anew():
    steps = rollout(RulePlanner(), STACK, (), (), 20)
    said = Feedback(
        "(2) Place the red block on the brown block did not succeed, the robot is holding red block"
    )
    history = [
        ExecutedStep(steps[0], "succeeded"),
        ExecutedStep(steps[1], "failed"),
        ExecutedStep(steps[1], "failed"),
    ]
    assert plan_texts(history[:2], (said,))[0].startswith("Place the red block on the brown block")
    texts = plan_texts(history, (said, _stalled("Place the red block on the brown block", "failed")))
    assert texts[:2] == plan_texts()[:2]  # pick red, then place it: the plan from the start


def test_a_pile_on_a_block_to_free_is_cleared_from_the_top():
    # Green was set on brown and red on green: brown must be freed, red (the top) first.
    scene = Feedback(
        "the green block is on the brown block, the red block is on the green block", "Scene description"
    )
    texts = [render_step(s) for s in rollout(RulePlanner(), STACK, (), (scene,), 20)]
    assert texts[0].startswith("Pick the red block") and texts[1].startswith(
        "Place the red block on the table"
    )
    assert texts[2].startswith("Pick the green block") and texts[3].startswith(
        "Place the green block on the table"
    )


def test_a_tower_standing_on_the_block_meant_for_its_top_is_taken_down_first():
    # brown, red, green stand on blue, which the goal puts on top: clear blue's pile from the top.
    four = "Stack blocks in the order of brown, red, green, and blue"
    scene = Feedback(
        "the brown block is on the blue block, the red block is on the brown block, "
        "the green block is on the red block",
        "Scene description",
    )
    texts = [render_step(s) for s in rollout(RulePlanner(), four, (), (scene,), 30)]
    picks = [t.split(",")[0] for t in texts if t.startswith("Pick")]
    assert picks[:3] == ["Pick the green block", "Pick the red block", "Pick the brown block"]
    assert texts[-1].startswith("Place the blue block on the green block")

"""The feedback on a step that failed by itself states only what the run's detector says (issue 22):
the suction cup's state reaches the planner only when the detector routes "holding" to it."""

import numpy as np
import pytest

from doremi_bt.fused_detector import FusedDetector
from doremi_bt.plan import Constraint, Step
from doremi_bt.replan import failed_step_feedback
from doremi_bt.testing import BareContext
from robots.arm_world import ArmWorld, ArmWorldConfig
from robots.suction_sensor import SuctionSensor

LABEL = "(2) Place the red block on the brown block"
HOLD = Constraint("The robot is holding red block")
ON = Constraint("The red block is on the brown block")
PLACE = Step("place", ("red block", "brown block"), (HOLD, ON))


class Answers:
    """Answers a fixed value per constraint text and keeps every batch it is asked."""

    def __init__(self, answers):
        self.answers = answers
        self.batches = []

    def detect(self, observation, constraints):
        self.batches.append([c.text for c in constraints])
        return [self.answers[c.text] for c in constraints]


def fail_the_place(context, **ended):
    """The events of a place that fails by itself (``ended``: extra fields of its skill_ended)."""
    context.history.expect({LABEL: PLACE})
    context.emit("skill_started", step=LABEL, skill="place", args=list(PLACE.args))
    context.emit(
        "skill_ended", step=LABEL, skill="place", outcome="failed", message="nothing is held", **ended
    )


def test_the_detector_is_asked_about_every_constraint_of_the_failed_step():
    detector = Answers({HOLD.text: True, ON.text: False})
    context = BareContext(detector)
    fail_the_place(context)
    feedback = failed_step_feedback(context)
    assert detector.batches == [[HOLD.text, ON.text]]  # holding included: no side channel answers it
    assert feedback.text == (
        f"{LABEL} did not succeed, the robot is holding red block, the red block is not on the brown block"
    )
    assert [e["step"] for e in context.events if e["kind"] == "detector_query"] == ["failed step"]


def test_a_recorded_sensed_field_is_not_fed_to_the_planner():
    # An event log written before the suction sensor became a detector still carries "sensed".
    context = BareContext(Answers({HOLD.text: True, ON.text: True}))
    fail_the_place(context, sensed=["the robot is not holding red block"])
    assert "not holding" not in failed_step_feedback(context).text


def test_without_a_detector_the_feedback_names_only_the_failed_step():
    context = BareContext()
    fail_the_place(context)
    assert failed_step_feedback(context).text == f"{LABEL} did not succeed"


@pytest.fixture(scope="module")
def empty_cup_world():
    with ArmWorld(ArmWorldConfig(block_colors=("brown", "red"))) as world:
        world.reset(np.random.default_rng(0))
        assert world.held_object() is None
        yield world


def test_the_suction_cup_speaks_only_through_a_holding_route(empty_cup_world):
    stuck = Answers({HOLD.text: True, ON.text: True})  # a camera that misreads the empty cup
    alone = BareContext(stuck, world=empty_cup_world)
    fail_the_place(alone)
    assert "the robot is holding red block" in failed_step_feedback(alone).text

    routed = FusedDetector({"holding": SuctionSensor()}, default=Answers({ON.text: True}))
    fused = BareContext(routed, world=empty_cup_world)
    fail_the_place(fused)
    assert failed_step_feedback(fused).text == (
        f"{LABEL} did not succeed, the robot is not holding red block, the red block is on the brown block"
    )


@pytest.mark.parametrize("describe", [True, False])
def test_the_replan_node_adds_the_scene_to_a_failed_steps_feedback_unless_told_not_to(describe):
    from doremi_bt.replan import Replan
    from doremi_bt.symbolic import SymbolicOracle, SymbolicWorld

    world = SymbolicWorld(colors=("brown", "red"))
    world.support["red block"] = "brown block"
    context = BareContext(SymbolicOracle(), world=world)
    fail_the_place(context)
    node = Replan(describe_scene_on_failure=describe)
    node.setup(context=context)
    node.tick_once()
    ((feedback, reason, recovery),) = context.replans
    assert reason == "step failed" and recovery
    assert feedback[0].render().startswith(f"[Detector feedback: {LABEL} did not succeed")
    scenes = [f.render() for f in feedback[1:]]
    assert scenes == (["[Scene description: the red block is on the brown block]"] if describe else [])

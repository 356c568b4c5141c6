"""Detectors fused per constraint (issue 22, item 2): routing, order, the AND rule, the spec grammar,
and the arm's suction sensor in an episode."""

import re

import pytest

from doremi_bt import facts
from doremi_bt.detector import NoisyDetector, Verdict
from doremi_bt.errors import ConfigError, DetectorError, DoremiError
from doremi_bt.fused_detector import (
    ROUTE_KEYS,
    AllOf,
    FusedDetector,
    is_fused_spec,
    parse_fused_spec,
)
from doremi_bt.plan import Constraint
from doremi_bt.runner import RunSpec, make_detector, make_task, run

HOLD = Constraint("The robot is holding red block")
ON = Constraint("The red block is on the brown block")
FREE = Constraint("The gripper looks clean")  # outside the fact grammar: the "*" route


class Recording:
    """Answers a fixed value per text and records every batch it is asked."""

    def __init__(self, answers, confirmations=1):
        self.answers = answers
        self.batches = []
        self.confirmations = confirmations

    def detect(self, observation, constraints):
        self.batches.append([c.text for c in constraints])
        return [self.answers[c.text] for c in constraints]


def test_route_keys_are_the_predicates_of_the_fact_grammar():
    assert set(ROUTE_KEYS) == {p for p, _ in facts._PATTERNS} - {"obstacle"}


def test_each_detector_is_asked_once_for_its_share_and_answers_come_back_in_order():
    holding = Recording({HOLD.text: False})
    rest = Recording({ON.text: True, FREE.text: 0.8})
    fused = FusedDetector({"holding": holding}, default=rest)
    verdicts = fused.detect(object(), [ON, HOLD, FREE])
    assert verdicts == [Verdict(True), Verdict(False), Verdict(True, 0.8)]
    assert holding.batches == [[HOLD.text]]
    assert rest.batches == [[ON.text, FREE.text]]


def test_a_detector_with_no_share_is_not_asked():
    holding = Recording({HOLD.text: True})
    rest = Recording({ON.text: True})
    FusedDetector({"holding": holding}, default=rest).detect(object(), [ON])
    assert holding.batches == [] and rest.batches == [[ON.text]]


def test_confirmations_is_the_largest_of_the_members():
    fused = FusedDetector({"holding": Recording({}, 1)}, default=Recording({}, 3))
    assert fused.confirmations == 3


def test_a_constraint_without_route_or_default_names_the_accepted_keys():
    fused = FusedDetector({"holding": Recording({HOLD.text: True})})
    with pytest.raises(DetectorError, match=r"no route for 'The red block is on the brown block'.*\*"):
        fused.detect(object(), [HOLD, ON])


def test_unknown_route_key_is_refused():
    with pytest.raises(ConfigError, match="accepted: holding, on"):
        FusedDetector({"grasp": Recording({})})


def test_all_of_says_yes_only_when_every_member_does():
    a = Recording({HOLD.text: True, ON.text: True, FREE.text: 0.9})
    b = Recording({HOLD.text: False, ON.text: True, FREE.text: 0.6})
    verdicts = AllOf([a, b]).detect(object(), [HOLD, ON, FREE])
    assert [v.satisfied for v in verdicts] == [False, True, True]
    assert verdicts[2].probability == pytest.approx(0.6)
    assert a.batches == b.batches == [[HOLD.text, ON.text, FREE.text]]


def test_all_of_hedges_a_no_only_when_no_member_is_sure_of_it():
    unsure, sure = Verdict(False, 0.3, hedged=True), Verdict(False, 0.02)
    a = Recording({HOLD.text: unsure, ON.text: unsure, FREE.text: True})
    b = Recording({HOLD.text: True, ON.text: sure, FREE.text: unsure})
    verdicts = AllOf([a, b]).detect(object(), [HOLD, ON, FREE])
    assert [(v.satisfied, v.hedged) for v in verdicts] == [(False, True), (False, False), (False, True)]


def test_a_members_error_names_its_route():
    bad = Recording({HOLD.text: "yes"})
    with pytest.raises(DetectorError, match=r"^holding \(Recording\): detector answered 'yes'"):
        FusedDetector({"holding": bad}).detect(object(), [HOLD])


@pytest.mark.parametrize(
    ("spec", "parsed"),
    [
        ("holding=suction,*=oracle", {"holding": ["suction"], "*": ["oracle"]}),
        ("holding=suction;*=vlm", {"holding": ["suction"], "*": ["vlm"]}),
        (
            "holding=suction,*=oracle:tpr=0.9,fpr=0.1",
            {"holding": ["suction"], "*": ["oracle:tpr=0.9,fpr=0.1"]},
        ),
        (
            "*=oracle:tpr=0.9,fpr=0.1,holding=suction",
            {"*": ["oracle:tpr=0.9,fpr=0.1"], "holding": ["suction"]},
        ),
        (
            "holding = suction + oracle , on=timed:2:oracle",
            {"holding": ["suction", "oracle"], "on": ["timed:2:oracle"]},
        ),
    ],
)
def test_fused_spec_grammar(spec, parsed):
    assert is_fused_spec(spec)
    assert parse_fused_spec(spec) == parsed


@pytest.mark.parametrize(
    "spec", ["oracle", "oracle:tpr=0.9,fpr=0.1", "timed:2:oracle", "oracle:prepare_food/before_finetune"]
)
def test_ordinary_specs_are_not_fused(spec):
    assert not is_fused_spec(spec)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("grasp=suction", "'grasp=suction' is not a route"),
        ("holding=suction,holding=oracle", "routes 'holding' twice"),
        ("holding=", "route 'holding' names no detector"),
        ("holding=suction+", "route 'holding' names no detector"),
        ("holding=suction,fpr=0.1", "'fpr=0.1' is not a route"),
        ("holding=suction;", "'' is not a route"),
    ],
)
def test_bad_fused_specs_are_one_line_errors(spec, message):
    with pytest.raises(ConfigError, match=re.escape(message)) as error:
        parse_fused_spec(spec)
    assert "\n" not in str(error.value) and "e.g. 'holding=suction,*=oracle'" in str(error.value)


@pytest.fixture
def arm():
    task = make_task("stack", {})
    import numpy as np

    world = task.make_world(np.random.default_rng(0), gui=False)
    yield task, world
    world.close()


def test_make_detector_builds_the_fused_detector_and_keeps_the_noisy_oracle(arm):
    import numpy as np

    task, world = arm
    rng = np.random.default_rng(0)
    noisy = make_detector("oracle:tpr=0.9,fpr=0.1", task, world, rng)
    assert isinstance(noisy, NoisyDetector) and (noisy.rates.tpr, noisy.rates.fpr) == (0.9, 0.1)
    fused = make_detector("holding=suction,*=oracle:tpr=0.9,fpr=0.1", task, world, rng)
    assert isinstance(fused, FusedDetector)
    assert type(fused.routes["holding"]).__name__ == "SuctionSensor"
    assert isinstance(fused.default, NoisyDetector) and fused.default.rates.fpr == 0.1
    both = make_detector("holding=suction+oracle", task, world, rng)
    assert isinstance(both.routes["holding"], AllOf) and both.default is None
    with pytest.raises(DoremiError, match="unknown detector 'nope'"):
        make_detector("holding=nope", task, world, rng)
    with pytest.raises(ConfigError, match="takes no argument"):
        make_detector("holding=suction:x", task, world, rng)


def test_the_suction_sensor_answers_holding_and_refuses_the_rest(arm):
    import numpy as np

    task, world = arm
    sensor = make_detector("suction", task, world, np.random.default_rng(0))
    observation = world.observe()
    assert sensor.detect(observation, [HOLD, Constraint("The robot is not holding red block")]) == [
        False,
        True,
    ]
    world.attach_to_suction("red block")
    assert sensor.detect(world.observe(), [HOLD]) == [True]
    with pytest.raises(DetectorError, match="answers only 'The robot is holding X'"):
        sensor.detect(observation, [ON])


def test_the_suction_sensor_refuses_a_world_without_a_cup():
    with pytest.raises(ConfigError, match="reads the arm's suction cup"):
        from robots.suction_sensor import make_suction_detector

        make_suction_detector("", world=object())


def test_an_arm_episode_asks_the_suction_sensor_for_holding(monkeypatch):
    from robots import suction_sensor

    asked = []
    judge = suction_sensor.SuctionSensor.judge

    def recording_judge(self, state, fact):
        asked.append(fact.predicate)
        return judge(self, state, fact)

    monkeypatch.setattr(suction_sensor.SuctionSensor, "judge", recording_judge)
    record = run(RunSpec(task="stack", seed=0, detector="holding=suction,*=oracle:tpr=0.9,fpr=0.1"))
    assert record.failure_reason is None or "detector" not in record.failure_reason.lower()
    assert asked and set(asked) == {"holding"}
    assert record.detector_queries > 0


def test_each_constraint_needs_the_confirmations_of_the_detector_it_is_routed_to():
    from doremi_bt.detector import LaggedDetector, detector_confirmations, detector_latency

    cup = Recording({HOLD.text: False})  # answers at once
    camera = Recording({ON.text: False}, confirmations=3)
    fused = FusedDetector({"holding": cup}, default=camera)
    assert detector_confirmations(fused, HOLD) == 1
    assert detector_confirmations(fused, ON) == 3
    assert detector_confirmations(fused) == 3  # without a constraint: the largest
    lagged = FusedDetector({"holding": cup}, default=LaggedDetector(camera, 0.5))
    assert detector_latency(lagged) == 0.5  # the batch arrives with its slowest member's answers
    assert detector_confirmations(LaggedDetector(fused, 0.2), HOLD) == 1  # wrappers look through


def test_in_an_episode_the_cup_aborts_on_its_first_no_while_the_camera_needs_three():
    from doremi_bt.testing import ScriptedDetector, make_symbolic_episode

    plan = """
(1) Pick the red block, [Constraint: The robot is holding red block, the brown block is on the table],
"""

    class Camera(ScriptedDetector):
        confirmations = 3

    def first_violation(fail_text):
        cup = ScriptedDetector(fail_from_s={HOLD.text: 0.6} if fail_text == HOLD.text else {})
        camera = Camera(fail_from_s={fail_text: 0.6} if fail_text != HOLD.text else {})
        episode = make_symbolic_episode(plan, detector=FusedDetector({"holding": cup}, default=camera))
        for _ in range(60):
            if episode.tick():
                break
            episode.step_world()
        return episode.events.of_kind("violation")[0]["t_s"]

    assert first_violation(HOLD.text) == pytest.approx(0.6)  # the cup: one "No" (0.6 s)
    # The camera: three "No" answers, at 0.6, 0.8 and 1.0 s (the pick's success checks once more).
    assert first_violation("the brown block is on the table") == pytest.approx(1.0)


def test_bench_accepts_a_fused_spec_and_checks_each_member():
    from doremi_bt.bench import _check_detector

    _check_detector("holding=suction,*=oracle:tpr=0.9,fpr=0.1")
    with pytest.raises(DoremiError, match="nosuch"):
        _check_detector("holding=suction,*=nosuch")

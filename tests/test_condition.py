"""Constraint conditions: one batched detector call per period, held verdicts, the synchronise
trap, pending and ended constraints, and detectors that misbehave."""

import py_trees
import pytest
from py_trees.common import ParallelPolicy, Status

from doremi_bt.clock import ManualClock
from doremi_bt.condition import ConstraintCondition, StepMonitor
from doremi_bt.detector import Verdict, to_verdicts
from doremi_bt.episode import Episode, EpisodeLimits
from doremi_bt.errors import DetectorError, DoremiError
from doremi_bt.facts import Fact
from doremi_bt.plan import Constraint
from doremi_bt.planner import ScriptedPlanner
from doremi_bt.skill import SkillLeaf, SkillRegistry
from doremi_bt.symbolic import SymbolicWorld
from doremi_bt.testing import BareContext, ScriptedDetector, assert_statuses, make_symbolic_episode, node
from trees.doremi import DoReMi

TWO_STEPS = """
(1) Pick the red block, [Constraint: The robot is holding red block, the brown block is on the table],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""


def test_detector_is_asked_every_period_with_all_constraints_in_one_call(ticks):
    detector = ScriptedDetector()
    episode = make_symbolic_episode(TWO_STEPS, detector=detector)
    ticks(episode, 21)  # t = 0.00 .. 1.00 s: the pick runs for 1 s and succeeds on tick 21
    times = [round(t, 2) for t, _ in detector.calls]
    # Every 0.2 s; at 0.5 s the grasp arms "holding" and asks afresh (off the schedule, which
    # stays put); at 1.0 s the pick's query and then the place's first query.
    assert times == [0.0, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0, 1.0]
    assert detector.calls[0][1] == ["The robot is holding red block", "the brown block is on the table"]
    assert detector.calls[-1][1] == ["The robot is holding red block", "the red block is on the brown block"]
    assert episode.detector_queries == 8


class NaiveCondition(py_trees.behaviour.Behaviour):
    """A condition that returns SUCCESS while its constraint holds: the synchronise trap."""

    def __init__(self, monitor, constraint):
        super().__init__(f"naive {constraint.text}?")
        self.monitor, self.constraint = monitor, constraint

    def update(self):
        return Status.SUCCESS if self.monitor.verdict(self.constraint).satisfied else Status.FAILURE


def _parallel_with(condition_factory, synchronise):
    clock = ManualClock()
    detector = ScriptedDetector()
    constraint = Constraint("The robot is holding red block")
    monitor = StepMonitor([constraint], "(1) Pick the red block")
    skill = py_trees.behaviours.Running("skill")
    condition = condition_factory(monitor, constraint)
    parallel = py_trees.composites.Parallel(
        "step",
        policy=ParallelPolicy.SuccessOnSelected([skill], synchronise=synchronise),
        children=[skill, condition],
    )
    monitor.bind(context=BareContext(detector, clock))
    for _ in range(10):  # 2 s of ticks at 0.2 s
        parallel.tick_once()
        clock.advance(0.2)
    return detector


def test_the_synchronise_trap_and_how_our_conditions_avoid_it():
    # py_trees' default synchronise=True skips a child once it returned SUCCESS: asked once only.
    trapped = _parallel_with(NaiveCondition, synchronise=True)
    assert len(trapped.calls) == 1
    # Our conditions return RUNNING while satisfied and the compiler uses synchronise=False.
    ours = _parallel_with(lambda m, c: ConstraintCondition(c, m), synchronise=False)
    assert len(ours.calls) == 10
    # Even under synchronise=True, a RUNNING condition keeps being ticked.
    assert len(_parallel_with(lambda m, c: ConstraintCondition(c, m), synchronise=True).calls) == 10


def test_verdict_is_held_between_queries():
    clock = ManualClock()
    detector = ScriptedDetector({"c": [True, False]})
    monitor = StepMonitor([Constraint("c")], "step", period_s=0.2)
    monitor.bind(context=BareContext(detector, clock))
    condition = ConstraintCondition(Constraint("c"), monitor)
    for t in (0.0, 0.05, 0.1, 0.15):
        clock.now_s = t
        condition.tick_once()
        assert condition.status == Status.RUNNING  # held "yes" from t = 0
    clock.now_s = 0.2
    condition.tick_once()
    assert condition.status == Status.FAILURE
    assert len(detector.calls) == 2


def test_pending_constraint_of_the_skills_own_effect(ticks):
    # The oracle says "not holding" until the pick grasps at 0.5 s: pending, not violated.
    episode = make_symbolic_episode("(1) Pick the red block, [Constraint: The robot is holding red block],")
    ticks(episode, 5)
    condition = node(episode, "The robot is holding red block?")
    assert condition.status == Status.RUNNING and condition.feedback_message.startswith("pending")
    ticks(episode, 30)
    assert episode.success and not episode.violations


def test_an_effect_is_watched_from_when_the_skill_achieves_it(ticks):
    # The symbolic pick grasps at 0.5 s; from then the detector must see the block held.
    detector = ScriptedDetector(default=False)
    plan = "(1) Pick the red block, [Constraint: The robot is holding red block],"
    episode = make_symbolic_episode(plan, detector=detector, limits=EpisodeLimits(max_replans=0))
    ticks(episode, 40)
    assert [v.t_s for v in episode.violations] == [0.5]  # asked afresh at the grasp, off the schedule
    assert "replanning budget of 0" in episode.failure_reason


class Reach(SkillLeaf):
    """A skill that achieves "holding" but never says when: only the final check applies."""

    skill = "pick"
    template = "Pick the {obj}"

    def start(self):
        self.ticks = 0

    def update(self):
        self.ticks += 1
        return Status.SUCCESS if self.ticks >= 3 else Status.RUNNING

    def achieves(self):
        return frozenset({Fact("holding", (self.args[0],))})


def test_final_check_catches_an_effect_that_never_happened(ticks):
    detector = ScriptedDetector(default=False)
    episode = Episode(
        task="t",
        world=SymbolicWorld(),
        planner=ScriptedPlanner("(1) Pick the red block, [Constraint: The robot is holding red block],"),
        strategy=DoReMi(SkillRegistry([Reach])),
        detector=detector,
        limits=EpisodeLimits(max_replans=0),
    )
    episode.build()
    ticks(episode, 10)  # 1. t=0.00 pending; 3. t=0.10 Reach S -> final check: No -> violation
    assert [v.t_s for v in episode.violations] == [0.1]
    assert [round(t, 2) for t, _ in detector.calls] == [0.0, 0.1]


def test_place_stops_watching_the_grasp_it_releases(ticks):
    episode = make_symbolic_episode(TWO_STEPS)
    ticks(episode, 60)
    assert episode.success and not episode.violations
    assert node(episode, "The robot is holding red block?", 2).feedback_message == "ended by the skill"


class Throwing:
    def detect(self, observation, constraints):
        raise RuntimeError("camera unplugged")


def test_a_detector_that_throws_ends_the_episode_with_a_clear_reason_and_keeps_the_record(ticks):
    episode = make_symbolic_episode(TWO_STEPS, detector=Throwing())
    ticks(episode, 5)
    assert episode.finished and not episode.success
    assert "camera unplugged" in episode.failure_reason
    assert "(1) Pick the red block" in episode.failure_reason
    assert [e["kind"] for e in episode.events.events][:3] == ["plan", "tree", "skill_started"]
    assert node(episode, "pick(red block)").status == Status.INVALID  # halted, robot safe
    record = episode.finalise()
    assert record.failure_reason == episode.failure_reason


@pytest.mark.parametrize(
    ("answers", "message"),
    [
        ([True], "answered 1 time"),
        ([0.3, "yes"], "expected a probability"),
        ([1.5, True], "expected a probability"),
        ("no", "sequence"),
    ],
)
def test_unusable_answers_are_rejected(answers, message):
    with pytest.raises(DetectorError, match=message):
        to_verdicts(answers, [Constraint("a"), Constraint("b")])


def test_probabilities_become_verdicts_at_the_threshold():
    verdicts = to_verdicts([0.7, 0.2], [Constraint("a"), Constraint("b")], threshold=0.5)
    assert verdicts == [Verdict(True, 0.7), Verdict(False, 0.2)]


def test_statuses_helper_reports_the_whole_tree_on_mismatch():
    episode = make_symbolic_episode(TWO_STEPS)
    with pytest.raises(AssertionError, match="DoReMi"):
        assert_statuses(episode, {"Replan": "R"})


def test_confused_oracle_draws_from_the_episode_generator():
    import numpy as np

    from doremi_bt.detector import ConfusionRates, NoisyDetector
    from doremi_bt.symbolic import SymbolicOracle, SymbolicWorld

    world = SymbolicWorld()
    constraints = [Constraint("The red block is on the table")] * 2000 + [
        Constraint("The robot is holding red block")
    ] * 2000
    rates = ConfusionRates.parse("prepare_food/before_finetune")
    assert rates.tpr == pytest.approx(78 / 105) and rates.fpr == pytest.approx(8 / 33)
    answers = NoisyDetector(SymbolicOracle(), rates, np.random.default_rng(1)).detect(
        world.observe(), constraints
    )
    yes_when_true = sum(v.satisfied for v in answers[:2000]) / 2000
    yes_when_false = sum(v.satisfied for v in answers[2000:]) / 2000
    assert yes_when_true == pytest.approx(rates.tpr, abs=0.03)
    assert yes_when_false == pytest.approx(rates.fpr, abs=0.03)
    again = NoisyDetector(SymbolicOracle(), rates, np.random.default_rng(1)).detect(
        world.observe(), constraints
    )
    assert again == answers
    with pytest.raises(DetectorError, match=r"tpr=0\.95"):
        ConfusionRates.parse("accuracy=high")
    with pytest.raises(DetectorError, match="known: obstacle/before_finetune"):
        ConfusionRates.parse("kitchen/after")


def test_confirmations_ride_out_a_single_false_no(ticks):
    # One spurious No at 1.2 s during the place: the paper's rule (1) aborts, 2 confirmations do not.
    script = {"The robot is holding red block": [True] * 8 + [False]}
    strict = make_symbolic_episode(TWO_STEPS, detector=ScriptedDetector(script))
    ticks(strict, 80)
    assert [v.t_s for v in strict.violations] == [1.2]
    patient = make_symbolic_episode(TWO_STEPS, detector=ScriptedDetector(script), confirmations=2)
    ticks(patient, 80)
    assert patient.success and patient.violations == []
    assert "unconfirmed" not in node(patient, "The robot is holding red block?", 2).feedback_message


class PatientDetector(ScriptedDetector):
    confirmations = 2  # as a VLM detector asks for with confirm=2


def test_a_detector_can_ask_for_confirmations_but_a_final_check_takes_one_answer(ticks):
    script = {"The robot is holding red block": [True] * 8 + [False]}
    episode = make_symbolic_episode(TWO_STEPS, detector=PatientDetector(script))
    ticks(episode, 80)
    assert episode.success and episode.violations == []  # the single No at 1.2 s was ridden out
    # The place ends with its block not on the brown block: one No when the skill finishes fails it.
    slid = make_symbolic_episode(
        TWO_STEPS, detector=PatientDetector({"the red block is on the brown block": [False] * 99})
    )
    ticks(slid, 80)
    assert [v.constraint for v in slid.violations][:1] == ["the red block is on the brown block"]
    assert slid.violations[0].t_s == pytest.approx(2.0)  # the place's last tick, not 2 periods later
    with pytest.raises(DoremiError, match="confirmations=0"):
        make_symbolic_episode(TWO_STEPS, detector=type("Bad", (ScriptedDetector,), {"confirmations": 0})())


def test_urgent_constraints_need_one_no_whatever_the_detector_asks(ticks):
    """A task's urgent sentence (the obstacle course's "no obstacle in front") cannot wait for a
    patient detector's agreeing answers; its other constraints still do. Matched by the fact it
    states, so the case and the full stop of the task's wording do not matter."""
    script = {"The robot is holding red block": [True] * 8 + [False]}
    urgent = make_symbolic_episode(
        TWO_STEPS, detector=PatientDetector(script), urgent_constraints=("the robot is holding red block.",)
    )
    assert urgent.confirmations("detector", Constraint("The robot is holding red block")) == 1
    assert urgent.confirmations("detector", Constraint("the brown block is on the table")) == 2
    assert urgent.confirmations("detector") == 2
    ticks(urgent, 80)
    assert [(v.constraint, v.t_s) for v in urgent.violations] == [("The robot is holding red block", 1.2)]


def test_confirmed_violations_are_reported_a_period_later(ticks):
    detector = ScriptedDetector(fail_from_s={"The robot is holding red block": 1.3})
    episode = make_symbolic_episode(TWO_STEPS, detector=detector, confirmations=2)
    ticks(episode, 33)  # 33. t=1.60
    assert [v.t_s for v in episode.violations] == [1.6]  # No at 1.4 and 1.6

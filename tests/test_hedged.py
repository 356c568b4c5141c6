"""Hedged answers: a "No" the detector was unsure of does not overturn a constraint the step
already takes as holding (one the plan states at the step's start, or one the skill reports it
achieved); a sure "No" does, and a constraint the skill has yet to achieve gets no such benefit."""

import pytest

from doremi_bt.detector import Verdict
from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.testing import ScriptedDetector, make_symbolic_episode

TWO_STEPS = """
(1) Pick the red block, [Constraint: The robot is holding red block, the brown block is on the table],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""
UNSURE = Verdict(False, 0.3, hedged=True)
SURE_NO = Verdict(False, 0.02)


def test_a_hedged_no_does_not_overturn_what_the_plan_states_holds(ticks):
    # "the brown block is on the table" is stated by the pick's plan, not achieved by it.
    hedged = make_symbolic_episode(
        TWO_STEPS, detector=ScriptedDetector({"the brown block is on the table": [UNSURE] * 99})
    )
    ticks(hedged, 80)
    assert hedged.success and hedged.violations == []
    sure = make_symbolic_episode(
        TWO_STEPS, detector=ScriptedDetector({"the brown block is on the table": [True, SURE_NO]})
    )
    ticks(sure, 80)
    assert [(v.constraint, v.t_s) for v in sure.violations][:1] == [("the brown block is on the table", 0.2)]


def _place_asks() -> int:
    """How many queries ask "red on brown" in the two steps (the place's, to its final check)."""
    asked = ScriptedDetector()
    make_symbolic_episode(TWO_STEPS, detector=asked).run()
    return sum("the red block is on the brown block" in texts for _, texts in asked.calls)


PENDING_ASKS = 4  # the place's queries before its release (at 80% of its 1 s) achieves it


def test_what_the_skill_reports_achieved_is_established_from_then_on(ticks):
    # The place achieves "red on brown": read hedged from the release on, never Yes, it holds.
    unsure = make_symbolic_episode(
        TWO_STEPS, detector=ScriptedDetector({"the red block is on the brown block": [UNSURE] * 99})
    )
    ticks(unsure, 80)
    assert unsure.success and unsure.violations == []
    # Hedged until the final check, which reads a sure No: the block fell, the place fails.
    script = [UNSURE] * (_place_asks() - 1) + [SURE_NO] * 99
    fell = make_symbolic_episode(
        TWO_STEPS, detector=ScriptedDetector({"the red block is on the brown block": script})
    )
    ticks(fell, 80)
    violation = fell.violations[0]
    assert (violation.constraint, violation.step) == (
        "the red block is on the brown block",
        "(2) Place the red block on the brown block",
    )


def test_a_skill_that_never_reports_it_achieved_gets_no_benefit(ticks):
    from doremi_bt.symbolic import SymbolicPlace

    class SilentPlace(SymbolicPlace):  # a custom leaf that does not say when it has placed
        def achieved_facts(self):
            return frozenset()

    script = {"the red block is on the brown block": [UNSURE] * 99}
    episode = make_symbolic_episode(TWO_STEPS, detector=ScriptedDetector(script), skills=[SilentPlace])
    ticks(episode, 80)
    assert [v.constraint for v in episode.violations][:1] == ["the red block is on the brown block"]


def test_the_replan_hears_a_hedged_no_about_an_established_constraint_as_holding(ticks):
    script = {
        "the brown block is on the table": [UNSURE] * 99,
        "The robot is holding red block": [False] * 99,
    }
    episode = make_symbolic_episode(TWO_STEPS, detector=ScriptedDetector(script))
    ticks(episode, 30)
    violation = episode.events.of_kind("violation")[0]
    assert violation["constraint"] == "The robot is holding red block"
    assert violation["latest"]["the brown block is on the table"] is True


def test_the_replan_hears_a_hold_the_place_released_as_gone_even_on_a_hedged_no(ticks):
    # The place's final check finds red off brown; the cup, released, reads unsure. The planner
    # must hear the block is not held (as a step-end check says), or a scene description built
    # on what the replan heard puts it in the cup.
    script = {
        "the red block is on the brown block": [UNSURE] * (_place_asks() - 1) + [SURE_NO] * 99,
        "The robot is holding red block": [True] * 4 + [UNSURE] * 99,
    }
    episode = make_symbolic_episode(TWO_STEPS, detector=ScriptedDetector(script))
    ticks(episode, 80)
    violation = episode.events.of_kind("violation")[0]
    assert (violation["constraint"], violation["step"]) == (
        "the red block is on the brown block",
        "(2) Place the red block on the brown block",
    )
    assert violation["latest"]["The robot is holding red block"] is False


def test_step_end_checks_judge_hedged_nos_as_the_conditions_do(ticks):
    from doremi_bt.plan import Constraint
    from doremi_bt.skill import taken_as_holding
    from doremi_bt.symbolic import SymbolicPlace

    place = SymbolicPlace("red block", "brown block")
    place.acted = True  # released: it achieved "red on brown" and ended "holding red"
    stated, achieved, ended = (
        Constraint("the brown block is on the table"),
        Constraint("the red block is on the brown block"),
        Constraint("The robot is holding red block"),
    )
    assert taken_as_holding(stated, UNSURE, place) and not taken_as_holding(stated, SURE_NO, place)
    assert taken_as_holding(achieved, UNSURE, place) and not taken_as_holding(achieved, SURE_NO, place)
    assert not taken_as_holding(ended, UNSURE, place)
    not_yet = SymbolicPlace("red block", "brown block")  # not released: "red on brown" not achieved
    assert not taken_as_holding(achieved, UNSURE, not_yet)
    # In the trees: IM's step-end replan and the retry strategy's success check, both unsure of the
    # brown block on the table at every step end, succeed without a recovery.
    for strategy in ("inner-monologue", "retry"):
        episode = make_symbolic_episode(
            TWO_STEPS,
            strategy=strategy,
            detector=ScriptedDetector({"the brown block is on the table": [UNSURE] * 99}),
        )
        ticks(episode, 120)
        assert episode.success and episode.recoveries == 0, strategy


def test_hedged_verdicts_and_the_release_option():
    from doremi_bt.vlm.detector import DetectorOptions, ThresholdedDetector

    assert str(UNSURE) == "hedged no (p=0.30)"
    with pytest.raises(DetectorError, match="only a No can be hedged"):
        Verdict(True, 0.7, hedged=True)
    assert DetectorOptions.parse("release=0.15,threshold=0.5").release == 0.15
    for bad in ("release=0.6", "release=0", "threshold=0.3,release=0.4"):
        with pytest.raises(ConfigError, match=r"release=.*accepted: a probability in"):
            DetectorOptions.parse(bad)
    with pytest.raises(ConfigError, match="is not a number"):
        DetectorOptions.parse("release=low")

    class Fixed:
        def __init__(self, options):
            self.options = options

        def detect(self, observation, constraints):
            return [0.7, 0.3, 0.1]

    three = [None] * 3
    hedging = ThresholdedDetector(Fixed(DetectorOptions(release=0.15)))
    assert hedging.detect(None, three) == [Verdict(True, 0.7), UNSURE, Verdict(False, 0.1)]
    paper = ThresholdedDetector(Fixed(DetectorOptions()))
    assert [v.hedged for v in paper.detect(None, three)] == [False, False, False]

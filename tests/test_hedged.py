"""Hedged answers: a "No" the detector was unsure of does not overturn a constraint the step
already takes as holding (one the plan states at the step's start, or one read "Yes" since the
skill achieved it); a sure "No" does, and a constraint never seen holding gets no such benefit."""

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


def test_what_the_skill_achieves_needs_a_yes_before_a_hedged_no_is_forgiven(ticks):
    # The place achieves "red on brown": read hedged from the release on, never Yes, it fails.
    never_seen = make_symbolic_episode(
        TWO_STEPS, detector=ScriptedDetector({"the red block is on the brown block": [UNSURE] * 99})
    )
    ticks(never_seen, 80)
    assert [v.constraint for v in never_seen.violations][:1] == ["the red block is on the brown block"]
    # One Yes after the release, then hedged Nos up to the final check: it holds.
    asked = ScriptedDetector()
    probe = make_symbolic_episode(TWO_STEPS, detector=asked)
    ticks(probe, 80)
    place_asks = sum("the red block is on the brown block" in texts for _, texts in asked.calls)
    pending_asks = 4  # the place's queries before its release (at 80% of its 1 s) achieves it
    script = [UNSURE] * pending_asks + [True] + [UNSURE] * (place_asks - pending_asks - 1)
    seen = make_symbolic_episode(
        TWO_STEPS, detector=ScriptedDetector({"the red block is on the brown block": script})
    )
    ticks(seen, 80)
    assert seen.success and seen.violations == []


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
    assert not taken_as_holding(achieved, UNSURE, place) and not taken_as_holding(ended, UNSURE, place)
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

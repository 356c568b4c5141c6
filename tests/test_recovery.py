"""Recovery that holds up off the benchmark grid: feedback that states the hold after an aborted
place, no replan loops, success only on a settled goal, honest latencies and false aborts, and
scheduled disturbances that say when they could not happen."""

import pytest
from py_trees.common import Status

from doremi_bt.episode import EpisodeLimits
from doremi_bt.no_progress import NoProgressGuard
from doremi_bt.plan import Constraint, Feedback, Step
from doremi_bt.rule_planner import RulePlanner
from doremi_bt.skill import SkillLeaf
from doremi_bt.symbolic import SymbolicOracle, SymbolicWorld, stacked_in_order
from doremi_bt.testing import make_symbolic_episode
from trees.symbolic_tasks import SymbolicStack

ORDER = ("brown block", "red block", "green block")


def _stack_goal(world):
    return stacked_in_order(world, ORDER)


@pytest.mark.parametrize("knock_s", [1.85, 1.9, 1.95])
def test_a_place_aborted_after_its_release_reports_the_hold_so_the_planner_picks_again(knock_s):
    # The place releases at 1.8 s; the tower is knocked before the place ends at 2.0 s.
    world = SymbolicWorld()
    world.schedule(knock_s, "knock", "brown block")
    episode = make_symbolic_episode(RulePlanner(), world=world, goal_check=_stack_goal)
    record = episode.run()
    (violation, *_), replan = episode.violations, episode.events.of_kind("replan")[0]
    assert violation.step == "(2) Place the red block on the brown block"
    assert "the robot is not holding red block" in replan["feedback"][0]
    assert replan["plan"].splitlines()[0].startswith("(3) Pick the red block")
    assert not any("nothing is held" in s or "not holding" in s for s in record.steps)
    assert record.success


def test_the_same_step_failing_the_same_way_ends_the_episode_naming_the_cause():
    world = SymbolicWorld()
    world.support["red block"] = "brown block"  # brown cannot be picked: red rests on it
    plan = "(1) Pick the brown block, [Constraint: The robot is holding brown block],"
    episode = make_symbolic_episode(plan, world=world)
    record = episode.run()
    assert not record.success
    assert record.failure_reason.startswith("no progress: 'Pick the brown block' failed 3 times in a row")
    assert "cannot pick brown block: red block is on it" in record.failure_reason
    assert record.replans == 2  # the third identical failure is not replanned
    second = episode.events.of_kind("replan")[1]
    assert (
        "[Progress: Pick the brown block failed 2 times in a row with nothing changed]" in second["feedback"]
    )


def test_a_step_that_succeeded_in_between_starts_the_count_anew():
    guard = NoProgressGuard()
    said = (Feedback("the robot is not holding red block"),)
    assert (
        guard.repeats(
            "Place the red block on the brown block", "aborted", said, recovery=True, moved_on=False
        )
        == 1
    )
    assert (
        guard.repeats(
            "Place the red block on the brown block", "aborted", said, recovery=True, moved_on=False
        )
        == 2
    )
    # The pick before the next place succeeded: the world moved on (a drop each time, say).
    assert (
        guard.repeats("Place the red block on the brown block", "aborted", said, recovery=True, moved_on=True)
        == 1
    )
    assert (
        guard.repeats(
            "Place the red block on the brown block", "aborted", said, recovery=False, moved_on=False
        )
        == 0
    )


class _Wave(SkillLeaf):
    """Succeeds at once and changes nothing the detector can see."""

    skill = "wave"
    template = "Wave at the {person}"

    def update(self):
        return Status.SUCCESS


class _AlwaysWave:
    """A planner that answers every report with the same one-step plan, whose success check
    ("holding brown") never passes."""

    def next_step(self, task, history, feedback):
        if history and history[-1].outcome == "planned":
            return None
        return Step("wave", ("robot",), (Constraint("The robot is holding brown block"),))


def test_a_refused_step_end_replan_ends_the_episode_the_fallback_replan_cannot_get_round_it():
    # The step-end check's recovery replan is refused (no progress); before, the tree's fallback
    # Replan node then replanned "periodic" (a routine replan, never refused) once per tick until
    # the time limit: 601 replans in 30 s.
    episode = make_symbolic_episode(
        _AlwaysWave(), strategy="inner-monologue", skills=[_Wave], limits=EpisodeLimits(time_limit_s=30)
    )
    record = episode.run()
    replans = episode.events.of_kind("replan")
    assert not record.success
    assert record.failure_reason.startswith("no progress: 'Wave at the robot' succeeded 3 times in a row")
    assert record.replans == 2 and [r["reason"] for r in replans] == ["step end: success check failed"] * 2
    assert (
        "[Progress: Wave at the robot succeeded 2 times in a row with nothing changed]"
        in replans[1]["feedback"]
    )


def test_a_step_whose_detector_answers_changed_made_progress():
    guard = NoProgressGuard()
    label = "(2) Place the red block on the brown block"
    said = (Feedback("the robot is not holding red block"),)
    for _ in range(3):
        guard.observe({"kind": "skill_started", "step": label})
        guard.observe(
            {"kind": "detector_query", "step": label, "satisfied": {"The robot is holding red block": True}}
        )
        guard.observe(
            {"kind": "detector_query", "step": label, "satisfied": {"The robot is holding red block": False}}
        )
        assert (
            guard.repeats(
                "Place the red block on the brown block", "aborted", said, recovery=True, moved_on=False
            )
            == 1
        )


def test_success_needs_the_goal_to_hold_while_the_world_settles():
    settled = make_symbolic_episode(RulePlanner(), goal_check=_stack_goal).run()
    assert settled.success and settled.settled_s == pytest.approx(1.0)
    assert settled.exec_time_s == pytest.approx(4.0)  # when the plan ended, settling not included

    world = SymbolicWorld()
    world.schedule(4.5, "knock", "red block")  # the tower falls half a second after the plan ends
    task = SymbolicStack(drop_prob_per_s=0.0, slip_prob=0.0)
    falling = make_symbolic_episode(
        RulePlanner(), world=world, goal_check=task.goal_reached, goal_shortfall=task.goal_shortfall
    ).run()
    assert not falling.success
    assert falling.failure_reason.startswith(
        "the goal held when the plan finished at 4.00 s but not 0.50 s later"
    )
    assert "knocked red block, green block over" in falling.failure_reason
    assert falling.failure_reason.endswith(
        ": the red block is not on the brown block, the green block is not on the red block"
    )


def test_no_settling_without_a_goal_check_or_with_settle_s_zero():
    world = SymbolicWorld()
    world.schedule(4.5, "knock", "red block")
    record = make_symbolic_episode(
        RulePlanner(), world=world, goal_check=_stack_goal, limits=EpisodeLimits(settle_s=0.0)
    ).run()
    assert record.success and record.settled_s == 0.0


def test_latency_is_measured_from_the_change_that_made_the_violated_constraint_false():
    # A drop at 1.3 s during the place; Δt = 0.2 s: seen at the next period, 1.4 s.
    world = SymbolicWorld()
    world.schedule(1.3, "drop", "red block")
    episode = make_symbolic_episode(RulePlanner(), world=world, goal_check=_stack_goal)
    record = episode.run()
    assert record.violations[0]["constraint"] == "The robot is holding red block"
    assert record.violations[0]["false_alarm"] is False
    assert record.reaction_latencies_s[0] == pytest.approx(0.1)
    assert record.reaction_latencies_s[0] <= 0.2 + world.control_dt_s
    assert record.false_aborts == 0


def test_a_violation_the_world_does_not_bear_out_is_a_false_abort_without_a_latency():
    class OneMiss(SymbolicOracle):
        """The truth, but "no" on the hold once, 0.2 s into the place, when it is really there."""

        def detect(self, observation, constraints):
            answers = super().detect(observation, constraints)
            if observation.time_s == pytest.approx(1.2):
                return [
                    False if c.text.startswith("The robot is holding") else a
                    for c, a in zip(constraints, answers, strict=True)
                ]
            return answers

    episode = make_symbolic_episode(RulePlanner(), detector=OneMiss(), goal_check=_stack_goal)
    record = episode.run()
    assert record.violations[0]["false_alarm"] is True and "latency_s" not in record.violations[0]
    assert record.false_aborts == 1 and record.aborts == 1 and record.reaction_latencies_s == []
    assert record.success


def test_disturbances_that_cannot_happen_are_recorded_as_skipped():
    world = SymbolicWorld()
    world.schedule(0.2, "drop", "green block")  # nothing is held yet
    world.schedule(15.0, "knock", "brown block")  # after the episode has ended
    record = make_symbolic_episode(RulePlanner(), world=world, goal_check=_stack_goal).run()
    skipped = {d["kind"]: d["skipped"] for d in record.disturbances if d.get("skipped")}
    assert skipped["drop"] == "green block was not held (held: nothing)"
    assert skipped["knock"].startswith("the episode ended at 5.00 s")
    assert record.success  # a skipped disturbance changes nothing


class _HoverMisread(SymbolicOracle):
    """The oracle, but an empty cup over the table reads as holding the red block (the learned
    detector's misread of a cup hovering just above a block)."""

    def judge(self, state, fact):
        if fact.predicate == "holding" and fact.args == ("red block",) and state.held is None:
            return fact.negated is False
        return super().judge(state, fact)


def test_a_place_that_keeps_failing_on_a_misread_hold_is_replaced_by_a_fresh_grasp():
    # Red drops mid-carry; the detector still reads it held, so the place fails at once, again.
    world = SymbolicWorld(colors=("brown", "red"))
    world.schedule(1.3, "drop", "red block")
    task = "Stack blocks in the order of brown and red"
    episode = make_symbolic_episode(
        RulePlanner(),
        world=world,
        task=task,
        detector=_HoverMisread(),
        goal_check=lambda w: stacked_in_order(w, ORDER[:2]),
    )
    record = episode.run()
    labels = [line.split(": ")[0] for line in record.steps]
    fails = [s for s in record.steps if "failed" in s]
    assert len(fails) == 2 and all("Place the red block on the brown block" in s for s in fails)
    regrasp = episode.events.of_kind("replan")[-1]
    assert "[Progress: Place the red block on the brown block failed 2 times" in " ".join(regrasp["feedback"])
    assert regrasp["plan"].splitlines()[0].split(",")[0].endswith("Pick the red block")
    assert record.success, (labels, record.failure_reason)


def test_a_pick_refused_for_another_held_block_hears_the_scene_and_puts_that_block_down():
    world = SymbolicWorld()
    world.held, world.support = "green block", {"brown block": "table", "red block": "table"}
    task = "Stack blocks in the order of brown and red"
    episode = make_symbolic_episode(RulePlanner(), world=world, task=task)
    record = episode.run()
    first = episode.events.of_kind("replan")[0]
    assert first["reason"] == "step failed"
    assert first["feedback"][0].startswith("[Detector feedback: (1) Pick the red block did not succeed")
    assert "the robot is holding green block" in first["feedback"][1]  # the scene, not the step, says so
    assert first["plan"].splitlines()[0].startswith("(2) Place the green block on the table")
    assert record.success and record.replans == 1

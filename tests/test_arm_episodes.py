"""Headless integration: DoReMi episodes on the simulated UR5 tabletop."""

import numpy as np
import pytest
from py_trees.common import Status

from doremi_bt.cli import main
from doremi_bt.detector import Verdict
from doremi_bt.runner import RunSpec, build_episode, run
from doremi_bt.skill_check import check_skill
from robots.arm_world import ArmWorld, ArmWorldConfig
from skills.arm import ARM_SKILLS, VISIBLE_CLEARANCE_M, ArmPick, ArmPlace

QUIET = {"drop_prob_per_s": 0.0, "place_noise_cm": 0.0}


def running_skill(episode):
    return next((leaf for leaf in episode.tree.root.iterate() if getattr(leaf, "engaged", False)), None)


def run_with_trigger(spec, trigger, detector=None):
    """Run an episode, calling ``trigger(episode, skill)`` before every tick; ``detector`` replaces
    the spec's."""
    episode, _ = build_episode(spec)
    try:
        if detector is not None:
            episode.detector = detector
        episode.build()
        while True:
            trigger(episode, running_skill(episode))
            if episode.tick():
                break
            episode.step_world()
        return episode, episode.finalise()
    finally:
        episode.world.close()


def test_a_drop_during_place_is_caught_within_one_period_and_aborts_the_motion():
    drop = {}

    def drop_mid_transport(episode, skill):
        world = episode.world
        transporting = (
            isinstance(skill, ArmPlace) and skill.motion is not None and skill.motion.phase == "move_above"
        )
        if not drop and transporting and world.time_s - skill.started_s >= 0.3:
            world.schedule_drop(world.time_s)
            drop["t_s"] = world.time_s
            drop["skill"] = skill

    _episode, record = run_with_trigger(RunSpec(task="stack", seed=0, task_options=QUIET), drop_mid_transport)
    assert drop, "the place never reached its transport phase"
    violation = record.violations[0]
    assert violation["constraint"] == "The robot is holding red block"
    assert violation["step"] == "(2) Place the red block on the brown block"
    assert 0 < violation["t_s"] - drop["t_s"] <= 0.2 + 1e-9  # within one detector period
    assert record.reaction_latencies_s[0] <= 0.2 + 1e-9
    place = drop["skill"]
    assert place.status == Status.INVALID and place.motion.phase == "halted"
    assert place.motion.message.startswith("halted while moving red block")
    assert record.success and record.replans == 1


def watch_step(step_number, probe):
    """Run the quiet seed-0 stack episode; ``probe(skill)`` on every tick of the numbered step."""
    seen = []

    def watch(episode, skill):
        if skill is not None and skill.motion is not None and skill.step_label.startswith(f"({step_number})"):
            seen.append(probe(skill))

    _episode, record = run_with_trigger(RunSpec(task="stack", seed=0, task_options=QUIET), watch)
    assert record.success
    return seen


def test_a_pick_reports_holding_only_once_the_lift_shows_it():
    seen = watch_step(1, lambda pick: (pick.motion.phase, pick.motion.lifted_m, bool(pick.achieved_facts())))
    lifting = [(lifted, achieved) for phase, lifted, achieved in seen if phase == "lift"]
    assert any(not achieved for _lifted, achieved in lifting), "no tick saw the grasp before the lift showed"
    assert any(achieved for _lifted, achieved in lifting), "the pick never reported holding while lifting"
    for lifted, achieved in lifting:
        assert achieved == (lifted >= VISIBLE_CLEARANCE_M), lifted
    assert all(not achieved for phase, _lifted, achieved in seen if phase not in ("lift", "done"))


def test_a_place_stops_watching_the_hold_once_the_block_nears_its_support():
    seen = watch_step(
        2, lambda place: (place.motion.phase, place.motion.clearance_m, bool(place.ended_facts()))
    )
    descending = [(clearance, ended) for phase, clearance, ended in seen if phase == "descend"]
    assert any(not ended for _clearance, ended in descending) and any(ended for _c, ended in descending)
    for clearance, ended in descending:
        assert ended == (clearance < VISIBLE_CLEARANCE_M), clearance
    assert all(not ended for phase, _clearance, ended in seen if phase == "move_above")
    assert all(ended for phase, _clearance, ended in seen if phase in ("release", "retreat"))


class AlwaysYes:
    """A detector stuck on Yes, as a VLM can be on a frame it misreads."""

    def detect(self, observation, constraints):
        return [Verdict(True, 1.0) for _ in constraints]


def test_a_failed_step_reports_only_what_the_detector_says_not_the_suction_cup():
    def drop_during_the_first_lift(episode, skill):
        lifting = isinstance(skill, ArmPick) and skill.motion is not None and skill.motion.phase == "lift"
        if lifting and skill.motion.lifted_m > 0.05 and not episode.replans and episode.world.held_object():
            episode.world.set_suction(False)  # the block falls; the stuck detector does not see it

    spec = RunSpec(task="stack", seed=0, task_options=QUIET)
    episode, _record = run_with_trigger(spec, drop_during_the_first_lift, detector=AlwaysYes())
    replan = episode.events.of_kind("replan")[0]
    assert replan["reason"] == "step failed"
    failed = [e for e in episode.events.of_kind("skill_ended") if e["outcome"] == "failed"]
    assert failed and all("sensed" not in e for e in failed)  # no side channel from the simulator
    feedback, scene = replan["feedback"]  # the step's constraints, then the whole scene, as the detector sees
    assert scene.startswith("[Scene description: the robot is holding ") and "not holding" not in scene
    assert "(2) Place the red block on the brown block did not succeed" in feedback
    # Wrong, but what the detector said: the cup reaches the planner only through a detector route
    # (--detector holding=suction,*=vlm; tests/test_failed_step_feedback.py).
    assert "the robot is holding red block" in feedback
    assert "not holding" not in feedback
    assert "the red block is on the brown block" in feedback


def knock_tower_during(step_label):
    knocked = {}

    def trigger(episode, skill):
        world = episode.world
        if (
            not knocked
            and skill is not None
            and skill.step_label == step_label
            and world.time_s - skill.started_s >= 0.3
        ):
            world.schedule_knock("brown block", world.time_s, "topple")
            knocked["t_s"] = world.time_s

    return trigger


def test_doremi_recovers_from_a_knocked_tower_that_retry_does_not():
    spec = {"task": "stack", "seed": 1, "task_options": QUIET}
    _doremi_episode, doremi = run_with_trigger(
        RunSpec(**spec, strategy="doremi"), knock_tower_during("(3) Pick the green block")
    )
    assert doremi.success, doremi.failure_reason
    assert doremi.violations[0]["constraint"] == "the red block is on the brown block"
    assert any(d["kind"] == "topple" for d in doremi.disturbances)
    _, retry = run_with_trigger(
        RunSpec(**spec, strategy="retry"), knock_tower_during("(3) Pick the green block")
    )
    assert any(d["kind"] == "topple" for d in retry.disturbances)
    assert not retry.success


def test_same_seed_same_episode():
    spec = RunSpec(task="stack", seed=3, task_options={"drop_prob_per_s": 0.3, "place_noise_cm": 3.0})
    assert run(spec).to_dict() == run(spec).to_dict()


@pytest.mark.parametrize("leaf", list(ARM_SKILLS), ids=lambda leaf: leaf.skill)
def test_arm_skills_conform(leaf):
    with ArmWorld(ArmWorldConfig()) as world:
        world.reset(np.random.default_rng(0))
        args = ("red block",) if leaf.skill == "pick" else ("red block", "brown block")
        passed = check_skill(leaf, args=args, world=world, step_world=lambda w: w.step(), max_ticks=60)
        assert "halts exactly once per activation" in passed


def test_unknown_object_fails_the_episode_before_anything_moves(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text("(1) Pick the purple block, [Constraint: The robot is holding purple block],\n")
    code = main(
        ["run", "stack", "--planner", f"script:{plan}", "--dump-dir", str(tmp_path / "o"), "--no-images"]
    )
    out = capsys.readouterr().out
    assert code == 1
    assert "unknown" in out and "purple block" in out and "red block" in out  # names the known objects


def test_the_oracle_refuses_a_constraint_it_cannot_read(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text("(1) Pick the red block, [Constraint: The vibes are good],\n")
    code = main(
        ["run", "stack", "--planner", f"script:{plan}", "--dump-dir", str(tmp_path / "o"), "--no-images"]
    )
    out = capsys.readouterr().out
    assert code == 1
    assert "cannot read 'The vibes are good'" in out

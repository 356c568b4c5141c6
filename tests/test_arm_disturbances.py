"""Scripted disturbances on the arm: several knock and drop times, the ones that cannot happen
recorded as skipped with their reason, the pending ones listed, and picks that fail naming why."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from py_trees.common import Status

from doremi_bt.cli import main
from doremi_bt.errors import ConfigError
from doremi_bt.events import read_events
from doremi_bt.runner import make_task
from doremi_bt.testing import BareContext, ManualClock, check_world
from doremi_bt.timeline import format_timeline
from robots.arm_config import ARM_REACH_M, BLOCK_HALF_M
from robots.arm_world import ArmWorld, ArmWorldConfig
from robots.motions import PickMotion, PlaceMotion
from skills.arm import ArmPick

QUIET = {"drop_prob_per_s": 0.0, "place_noise_cm": 0.0}
UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def world() -> Iterator[ArmWorld]:
    with ArmWorld() as w:
        yield w


def fresh(world: ArmWorld, seed: int = 0) -> ArmWorld:
    world.reset(np.random.default_rng(seed))
    return world


def step_until(world: ArmWorld, t_s: float) -> None:
    while world.time_s < t_s - 1e-9:
        world.step()


def stack_on(world: ArmWorld, top: str, below: str) -> None:
    """Teleport ``top`` onto ``below`` (at rest)."""
    position = world.object_position(below)
    position[2] += 2 * BLOCK_HALF_M + 1e-4
    world.set_object_pose(top, position, UPRIGHT)


def skipped(world: ArmWorld) -> list[tuple[str, str]]:
    return [(d.kind, d.skipped) for d in world.disturbances if not d.happened]


# ---------------------------------------------------------------- several times, from the task
def test_several_knock_and_drop_times_fire_at_their_times_and_the_rest_are_pending() -> None:
    task = make_task(
        "stack", {**QUIET, "knock_at_s": "0.3,0.6", "knock_kind": "push", "drop_at_s": [0.2, 0.45]}
    )
    assert task.knock_at_s == (0.3, 0.6) and task.drop_at_s == (0.2, 0.45)
    world = task.make_world(np.random.default_rng(1))
    try:
        assert [(d.t_s, d.kind) for d in world.pending_disturbances] == [
            (0.2, "drop"),
            (0.3, "push"),
            (0.45, "drop"),
            (0.6, "push"),
        ]
        world.attach_to_suction("red block")
        step_until(world, 0.35)
        assert [(d.t_s, d.kind) for d in world.pending_disturbances] == [(0.45, "drop"), (0.6, "push")]
        step_until(world, 0.7)
        assert world.pending_disturbances == []
        fired = [(round(d.t_s, 3), d.kind, d.obj, d.skipped) for d in world.disturbances]
        assert fired[0] == (0.2, "drop", "red block", "")
        assert fired[1][:2] == (0.3, "push") and fired[1][3] == ""
        assert fired[2] == (0.45, "drop", "", "nothing was held")  # the first drop emptied the cup
        assert fired[3][:2] == (0.6, "push") and fired[3][3] == ""
    finally:
        world.close()


def test_a_single_number_still_works_and_bad_times_name_what_is_accepted() -> None:
    assert make_task("stack", {"knock_at_s": 4.5}).knock_at_s == (4.5,)
    assert make_task("pick-place", {"drop_at_s": "2"}).drop_at_s == (2.0,)
    for bad in ("3,abc", 99, -1, "", True, "nan"):
        with pytest.raises(ConfigError, match=r"knock_at_s=.*accepted: seconds in \[0, 20\]"):
            make_task("stack", {"knock_at_s": bad})


@pytest.mark.parametrize("flag", [["--knock-at", "3,abc"], ["--knock-at", "99"], ["--drop-at", "-1"]])
def test_the_cli_refuses_bad_times_in_one_line_with_exit_2(flag, tmp_path, capsys) -> None:
    code = main(["run", "stack", *flag, "--no-images", "--dump-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "accepted: seconds" in err


def test_the_world_with_scripted_disturbances_meets_the_world_contract() -> None:
    task = make_task("stack", {"knock_at_s": "0.05,0.1", "drop_at_s": 0.1})
    passed = check_world(lambda: task.make_world(np.random.default_rng(0)), steps=4)
    assert "same seed gives the same observations and disturbances" in passed


# ---------------------------------------------------------------- the knock target
def test_a_knock_without_a_target_hits_the_top_of_the_tallest_tower_when_it_fires(world) -> None:
    fresh(world)
    world.schedule_knock(None, 0.2, "push")
    (pending,) = world.pending_disturbances
    assert pending.obj == "" and "tallest tower" in pending.description
    stack_on(world, "green block", "brown block")  # built after scheduling: the world picks at 0.2 s
    step_until(world, 0.3)
    (push,) = world.disturbances
    assert push.happened and push.kind == "push" and push.obj == "green block"
    assert np.linalg.norm(world.object_velocity("green block")[:2]) > 0.3


def test_a_topple_without_a_target_topples_the_tallest_tower(world) -> None:
    fresh(world)
    stack_on(world, "red block", "brown block")
    world.schedule_knock(None, 0.1, "topple")
    step_until(world, 0.2)
    (topple,) = world.disturbances
    assert topple.happened and topple.obj == "red block" and "brown block" in topple.description


# ---------------------------------------------------------------- skipped, with the reason
def test_a_drop_with_nothing_held_is_recorded_skipped(world) -> None:
    fresh(world)
    world.schedule_drop(0.1)
    step_until(world, 0.2)
    (drop,) = world.disturbances
    assert drop.kind == "drop" and not drop.happened and drop.skipped == "nothing was held"
    assert drop.t_s == pytest.approx(0.1)


def test_a_knock_on_a_held_block_is_recorded_skipped(world) -> None:
    fresh(world)
    world.attach_to_suction("red block")
    world.schedule_knock("red block", 0.1, "push")
    step_until(world, 0.2)
    assert skipped(world) == [("push", "red block is held")]
    assert world.held_object() == "red block"


def test_a_topple_of_a_lone_block_is_recorded_skipped_and_leaves_it_be(world) -> None:
    fresh(world)
    before = world.object_position("red block")
    world.schedule_knock("red block", 0.1, "topple")
    step_until(world, 0.5)
    assert skipped(world) == [("topple", "red block stands alone: nothing to topple")]
    np.testing.assert_allclose(world.object_position("red block"), before, atol=1e-3)


def test_a_topple_with_no_tower_anywhere_is_recorded_skipped(world) -> None:
    fresh(world)
    world.schedule_knock(None, 0.1, "topple")
    step_until(world, 0.2)
    assert skipped(world) == [("topple", "no tower to topple: every block on the table stands alone")]


def test_a_knock_on_a_block_off_the_table_is_recorded_skipped(world) -> None:
    fresh(world)
    world.set_object_pose("green block", np.array([0.5, 0.8, -0.6]), UPRIGHT)  # on the floor
    world.schedule_knock("green block", 0.1, "push")
    step_until(world, 0.2)
    ((kind, why),) = skipped(world)
    assert kind == "push" and why.startswith("green block is off the table (")


def test_a_knock_with_every_block_held_or_gone_says_which(world) -> None:
    with ArmWorld(ArmWorldConfig(block_colors=("red",))) as lone:
        lone.reset(np.random.default_rng(0))
        lone.attach_to_suction("red block")
        lone.schedule_knock(None, 0.1, "push")
        step_until(lone, 0.2)
        assert skipped(lone) == [("push", "no block to knock: red block is held")]


def test_the_timeline_prints_skipped_disturbances_distinctly() -> None:
    events = [
        {
            "kind": "disturbance",
            "t_s": 2.0,
            "what": "drop",
            "obj": "",
            "description": "x",
            "skipped": "nothing was held",
        },
        {
            "kind": "disturbance",
            "t_s": 3.0,
            "what": "push",
            "obj": "red block",
            "description": "red block pushed",
            "skipped": "",
        },
    ]
    lines = format_timeline(events)
    assert lines[0].endswith("skipped: drop at 2.00 s — nothing was held")
    assert lines[1].endswith("world: red block pushed")


def test_a_run_prints_the_skipped_knock_and_records_it(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    main(
        [
            "run",
            "stack",
            "--seed",
            "5",
            "--knock-at",
            "0.5,3",
            "--drop-at",
            "0.2",
            "--no-images",
            "--dump-dir",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert "skipped: drop at 0.20 s — nothing was held" in printed
    assert "skipped: topple at 0.50 s — no tower to topple" in printed
    events = [e for e in read_events(out / "events.jsonl") if e["kind"] == "disturbance" and e.get("skipped")]
    assert [e["what"] for e in events][:2] == ["drop", "topple"]


# ---------------------------------------------------------------- picks and places name their cause
def test_a_pick_of_a_block_out_of_reach_says_how_far_it_is(world) -> None:
    fresh(world)
    world.set_object_pose("red block", np.array([0.95, 0.0, BLOCK_HALF_M]), UPRIGHT)
    pick = PickMotion(world, "red block")
    assert pick.advance() == "failed"
    assert (
        pick.message
        == f"cannot pick red block: red block is out of reach (0.95 m from the base; reach {ARM_REACH_M:.2f} m)"
    )


def test_a_pick_of_a_block_off_the_table_says_so_in_the_skills_feedback(world) -> None:
    fresh(world)
    world.set_object_pose("red block", np.array([0.5, 0.7, -0.6]), UPRIGHT)
    leaf = ArmPick("red block")
    context = BareContext(world=world)
    leaf.setup(world=world, clock=ManualClock(), context=context)
    leaf.tick_once()
    assert leaf.status == Status.FAILURE
    assert leaf.feedback_message == "cannot pick red block: red block is off the table (z = -0.60 m)"
    (ended,) = [e for e in context.events if e["kind"] == "skill_ended"]
    assert ended["outcome"] == "failed" and ended["message"] == leaf.feedback_message


def test_a_place_on_a_receptacle_off_the_table_says_so(world) -> None:
    fresh(world)
    world.attach_to_suction("red block")
    world.set_object_pose("brown block", np.array([0.5, 0.7, -0.6]), UPRIGHT)
    place = PlaceMotion(world, "red block", "brown block")
    assert place.advance() == "failed"
    assert (
        place.message == "cannot place red block on brown block: brown block is off the table (z = -0.60 m)"
    )

"""A world kept and reset gives the same episode, to the byte, as a fresh one (issue 18)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from doremi_bt.runner import RunSpec, make_task, run
from doremi_bt.world_cache import WorldCache

CASES = [  # (task, options): undisturbed, drops, knocks, place noise
    ("stack", {"drop_prob_per_s": 0.0, "place_noise_cm": 0.0}),
    ("stack", {}),  # the task's own drop rate and place noise
    ("stack", {"knock_at_s": "2.0,5.0", "knock_kind": "topple"}),
    ("pick-place", {"drop_at_s": 1.0, "place_noise_cm": 3.0}),
    ("pick-place", {"knock_at_s": 1.5, "drop_prob_per_s": 0.3}),
]


def _record(spec: RunSpec, worlds: WorldCache | None = None) -> str:
    return json.dumps(run(spec, worlds=worlds).to_dict(), sort_keys=True)


@pytest.mark.parametrize(("task", "options"), CASES)
def test_a_reused_world_gives_the_fresh_worlds_record(task: str, options: dict[str, Any]) -> None:
    worlds = WorldCache()
    try:
        # The kept world has run other episodes (another seed, the same seed) before each compared one.
        _record(RunSpec(task=task, seed=7, task_options=options), worlds)
        for seed in (0, 1, 0):
            spec = RunSpec(task=task, seed=seed, task_options=options)
            assert _record(spec, worlds) == _record(spec)
        assert worlds.built == 1 and worlds.reused == 3
    finally:
        worlds.close()


def test_another_world_config_builds_a_new_world_and_closes_the_old() -> None:
    worlds = WorldCache()
    try:
        stack = make_task("stack", {})
        first, kept = worlds.world(stack, np.random.default_rng(0))
        assert kept and worlds.holds(first)
        again, _ = worlds.world(make_task("stack", {}), np.random.default_rng(1))
        assert again is first  # an equal configuration: the same world, reset
        other, _ = worlds.world(make_task("pick-place", {}), np.random.default_rng(0))
        assert other is not first and worlds.holds(other) and not worlds.holds(first)
        with pytest.raises(Exception, match="closed"):
            first.arm_joint_positions()  # type: ignore[attr-defined]
        assert (worlds.built, worlds.reused) == (2, 1)
    finally:
        worlds.close()


def test_a_gui_world_is_not_kept() -> None:
    assert make_task("stack", {}).world_cache_key(gui=True) is None  # type: ignore[attr-defined]


def test_reset_restores_time_arm_suction_and_schedules() -> None:
    task = make_task("pick-place", {"knock_at_s": 1.5, "drop_at_s": 1.0})
    fresh = task.make_world(np.random.default_rng(3))
    used = task.make_world(np.random.default_rng(9))
    try:
        used.set_arm_joint_positions(np.full(6, 0.3))
        used.attach_to_suction("red block")
        for _ in range(10):
            used.step()
        task.reset_world(used, np.random.default_rng(3))  # type: ignore[attr-defined]
        assert used.time_s == fresh.time_s == 0.0 and used.step_index == 0
        assert used.held_object() is None and not used.suction_on
        np.testing.assert_array_equal(used.arm_joint_positions(), fresh.arm_joint_positions())
        for name in used.object_names():
            np.testing.assert_array_equal(used.object_position(name), fresh.object_position(name))
        assert used.pending_disturbances == fresh.pending_disturbances
        assert used.disturbances == []
        np.testing.assert_array_equal(used.render_rgb(), fresh.render_rgb())
    finally:
        fresh.close()
        used.close()


def test_the_camera_renders_once_per_physics_state() -> None:
    world = make_task("stack", {}).make_world(np.random.default_rng(0))
    try:
        first = world.render_rgb()
        assert world.render_rgb() is first and world.observe().rgb is first
        assert not first.flags.writeable  # shared, so read-only
        world.step()
        assert world.render_rgb() is not first
        moved = world.render_rgb()
        world.set_object_pose("red block", np.array([0.5, 0.0, 0.02]), np.array([0.0, 0.0, 0.0, 1.0]))
        assert world.render_rgb() is not moved
    finally:
        world.close()

"""Authoring a skill from the docs alone: the push example runs in ``doremi-bt run`` through an
installed entry point, tasks merge added skills, and the test kit keeps world, clock and tree in
step and finds conditions by step and text."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from py_trees.common import Status

from doremi_bt.plan import Constraint
from doremi_bt.registry import SKILLS
from doremi_bt.runner import make_task
from doremi_bt.skill import SkillConformanceError
from doremi_bt.skill_check import check_skill
from doremi_bt.testing import ScriptedDetector, condition, make_symbolic_episode, step_node, tick_until
from skills.push import PUSH_SKILLS, Push

PUSH_PLAN = """\
(1) Push the red block to the left, [Constraint: The red block is on the table],
(2) Pick the red block, [Constraint: The robot is holding red block],
(3) Place the red block on the brown block, [Constraint: The robot is holding red block],
(4) Pick the green block, [Constraint: The robot is holding green block],
(5) Place the green block on the red block, [Constraint: The robot is holding green block],
"""
PLAN = """\
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block],
"""


def fake_distribution(site: Path) -> None:
    """What ``pip install`` of a package declaring the docs' entry point leaves on sys.path."""
    info = site / "my_push_skill-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-push-skill\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[doremi_bt.skills]\nstack = skills.push:PUSH_SKILLS\n")


def test_an_installed_skill_runs_in_doremi_bt_run(tmp_path):
    fake_distribution(tmp_path / "site")
    (tmp_path / "plan.txt").write_text(PUSH_PLAN)
    cli = Path(sys.executable).with_name("doremi-bt")
    command = [str(cli), "run", "stack", "--planner", "script:plan.txt", "--drop-prob", "0",
               "--place-noise-cm", "0", "--dump-dir", "out", "--no-images"]  # fmt: skip
    done = subprocess.run(
        command, cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "done   (1) Push the red block to the left" in done.stdout
    assert "end: SUCCESS" in done.stdout
    assert "push(red block, left)" in (tmp_path / "out" / "00-start.txt").read_text()


def test_tasks_merge_added_skills_without_subclassing():
    task = make_task("stack", {})
    assert "push" not in task.skills
    assert task.with_skills(PUSH_SKILLS).skills.names() == ["pick", "place", "push"]
    assert "push" not in task.skills  # with_skills copies
    SKILLS.register("stack", [Push])
    try:
        assert "push" in make_task("stack", {}).skills
        assert "push" not in make_task("pick-place", {}).skills
    finally:
        SKILLS.unregister("stack")
    assert "push" not in make_task("stack", {}).skills


class BlockingPush(Push):
    """Runs its whole motion inside one update(): what docs/skills.md forbids."""

    def update(self):
        while (status := super().update()) == Status.RUNNING:
            self.world.step()
        return status


class NoSuperPush(Push):
    def setup(self, **kwargs):  # forgets super().setup(**kwargs)
        self.ready = True


def test_check_skill_passes_the_push_and_rejects_blocking_and_no_super_variants():
    with make_task("stack", {"drop_prob_per_s": 0.0}).make_world(np.random.default_rng(0)) as world:
        report = check_skill(
            Push, args=("red block", "left"), world=world, step_world=lambda w: w.step(), max_ticks=80
        )
        assert "update returns within one control period of sim time" in report
        assert "halts once when its parent aborts it" in report
        with pytest.raises(SkillConformanceError, match="update returns within one control period"):
            check_skill(BlockingPush, args=("red block", "left"), world=world, step_world=lambda w: w.step())
        with pytest.raises(SkillConformanceError, match=r"setup calls super\(\).setup"):
            check_skill(NoSuperPush, args=("red block", "left"), world=world, step_world=lambda w: w.step())


@pytest.mark.parametrize("task", ["stack", "move-box"])
def test_scripted_detector_fail_from_s_fires_on_the_physical_worlds(task):
    world = make_task(task, {}).make_world(np.random.default_rng(0))
    try:
        fail_at_s = world.time_s + 0.3
        detector = ScriptedDetector(fail_from_s={"The robot is standing": fail_at_s})
        constraint = [Constraint("The robot is standing")]
        assert detector.detect(world.observe(), constraint) == [True]
        while world.time_s < fail_at_s - 1e-9:
            world.step()
        assert detector.detect(world.observe(), constraint) == [False]
        assert detector.calls[-1][0] == pytest.approx(world.time_s)
    finally:
        world.close()


def test_tick_until_leaves_world_clock_and_tree_in_step():
    episode = make_symbolic_episode(PLAN)
    count = tick_until(episode, "S", node_name="pick(red block)")
    # Tick k ran at (k - 1) periods; the world and clock have since stepped once more, so the
    # next tick is a period later, not a second tick at the same sim time.
    assert episode.clock.now_s == pytest.approx(count * episode.control_dt_s)
    assert episode.world.time_s == pytest.approx(episode.clock.now_s)


def test_conditions_are_found_by_step_and_text():
    episode = make_symbolic_episode(PLAN)
    first = condition(episode, step=1, text="The robot is holding red block")
    second = condition(episode, step=2, text="the robot is holding red block?")
    assert first is not second and second.monitor.step_label.startswith("(2) ")
    assert step_node(episode, 2).name == "(2) Place the red block on the brown block"
    with pytest.raises(AssertionError, match="its conditions are"):
        condition(episode, step=1, text="The red block is on the table")

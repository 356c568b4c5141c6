"""Tree dumps a person can read: left to right, messages, halted told apart from never ran, a
legend, tick and sim time; and a run clears the earlier run's files from its dump folder."""

import html
import shutil

import pytest

from doremi_bt.cli import main
from doremi_bt.dumps import clear_run_files, dot_text
from doremi_bt.testing import make_symbolic_episode

PLAN = """(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""


def test_dot_is_left_to_right_with_messages_and_a_legend():
    episode = make_symbolic_episode(PLAN)
    episode.tick()
    dot = dot_text(episode.tree.root, caption="start: tick 1, sim time 0.05 s")
    assert "rankdir=LR" in dot
    assert "start: tick 1, sim time 0.05 s" in dot
    assert "never ran" in dot and "halted (ran, then stopped)" in dot
    messages = [n.feedback_message for n in episode.tree.root.iterate() if n.feedback_message]
    assert messages and all(m in dot for m in messages)


def test_a_node_that_ran_and_was_halted_looks_unlike_one_that_never_ran():
    episode = make_symbolic_episode(PLAN)
    episode.tick()
    ran = {n.id for n in episode.tree.root.iterate() if n.status.name != "INVALID"}
    episode.tree.root.stop()  # halts everything: all INVALID now
    dot = dot_text(episode.tree.root, ran=ran)
    halted_lines = [line for line in dot.splitlines() if "[INVALID: halted]" in line]
    assert len(halted_lines) == len(ran) and all("dashed" in line for line in halted_lines)
    never = [line for line in dot.splitlines() if "[INVALID]" in line]
    assert never and not any("dashed" in line for line in never)


def test_a_run_clears_only_its_own_earlier_files(tmp_path):
    for name in ("07-replan-3.png", "07-replan-3.txt", "events.jsonl", "record.json", "view.html"):
        (tmp_path / name).write_text("stale")
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "7-x.png").write_text("not numbered like a dump")
    assert main(["run", "symbolic-stack", "--seed", "0", "--dump-dir", str(tmp_path), "--no-images"]) == 0
    assert not (tmp_path / "07-replan-3.png").exists() and not (tmp_path / "view.html").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "7-x.png").exists()
    assert (tmp_path / "events.jsonl").read_text() != "stale"
    assert clear_run_files(tmp_path / "absent") == []


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz 'dot' is not installed")
def test_default_stack_png_fits_a_screen_and_is_titled(tmp_path):
    imageio = pytest.importorskip("imageio.v3")
    assert main(["run", "stack", "--seed", "0", "--knock-at", "4.5", "--dump-dir", str(tmp_path)]) == 0
    pngs = sorted(tmp_path.glob("[0-9][0-9]-*.png"))  # the tree dumps, not timeline.png
    assert pngs[0].name == "00-start.png" and len(pngs) == 4
    for png in pngs:
        height, width = imageio.imread(png).shape[:2]
        assert width <= 2000, (png.name, width, height)
    svg = html.unescape((tmp_path / "01-before-replan-1.svg").read_text())
    assert "before-replan-1: tick 93, sim time 4.60 s" in svg
    assert "violated: no" in svg and "[INVALID: halted]" in svg

"""The doremi-bt commands and the tree dumps, with good and bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import py_trees
import pytest

from doremi_bt import dumps
from doremi_bt.cli import main
from doremi_bt.dumps import dot_text, write_tree_dumps
from doremi_bt.events import read_events
from doremi_bt.testing import make_symbolic_episode
from doremi_bt.tree import pre_order

PLAN = """(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block: really],
"""


def test_run_json_prints_only_the_record_on_stdout_and_the_timeline_on_stderr(tmp_path, capsys):
    code = main(
        ["run", "symbolic-stack", "--seed", "0", "--dump-dir", str(tmp_path), "--json", "--no-images"]
    )
    captured = capsys.readouterr()
    record = json.loads(captured.out)  # stdout is the JSON and nothing else
    out = captured.err.strip().splitlines()
    assert code == (0 if record["success"] else 1)
    for key in (
        "task",
        "strategy",
        "seed",
        "success",
        "exec_time_s",
        "replans",
        "detector_queries",
        "violations",
        "failure_reason",
    ):
        assert key in record
    assert any("start  (1) Pick the red block" in line for line in out)
    assert any(line.startswith("result: ") for line in out)
    assert (tmp_path / "events.jsonl").is_file() and (tmp_path / "00-start.dot").is_file()


def test_replay_prints_the_tree_at_each_tick(tmp_path, capsys):
    main(["run", "symbolic-stack", "--seed", "0", "--dump-dir", str(tmp_path), "--no-images"])
    capsys.readouterr()
    assert main(["replay", str(tmp_path / "events.jsonl"), "--tick", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("tick 1 at 0.00 s:")
    assert "/_/ (1) Pick the red block [*]" in out and "--> pick(red block) [*]" in out
    main(["replay", str(tmp_path / "events.jsonl"), "--changes"])
    changes = capsys.readouterr().out
    ticks = len([e for e in read_events(tmp_path / "events.jsonl") if e["kind"] == "tick"])
    assert 0 < changes.count("\ntick ") + 1 < ticks


def test_render_compiles_a_plan_file(tmp_path, capsys):
    plan = tmp_path / "stack.txt"
    plan.write_text(PLAN.replace(": really", ""))
    assert main(["render", str(plan), "--out", str(tmp_path / "r"), "--strategy", "doremi"]) == 0
    out = capsys.readouterr().out
    assert "(2) Place the red block on the brown block" in out
    written = {p.suffix for p in (tmp_path / "r").iterdir()}
    assert {".txt", ".dot"} <= written
    if shutil.which("dot"):
        assert {".svg", ".png"} <= written


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "no-such-task"], "unknown task 'no-such-task'; known: "),
        (["run", "symbolic-stack", "--strategy", "yolo"], "unknown strategy 'yolo'; known: doremi"),
        (["run", "symbolic-stack", "--detector", "crystal-ball"], "unknown detector 'crystal-ball'"),
        (["run", "symbolic-stack", "--planner", "script:/nope.txt"], "plan script '/nope.txt' not found"),
        (["run", "symbolic-stack", "--blocks", "1"], "blocks must be an integer in [2, 5]"),
        (["run", "symbolic-stack", "--drop-prob", "7"], "drop_prob_per_s must be in [0, 1]"),
        (["run", "symbolic-stack", "--place-noise-cm", "2"], "does not take the options"),
        (["run", "symbolic-stack", "--strategy-option", "oops"], "KEY=VALUE"),
        (["run", "symbolic-stack", "--period", "0"], "detector_period_s must be > 0"),
        (["render", "/no/plan.txt"], "plan file '/no/plan.txt' not found"),
        (["replay", "/no/events.jsonl"], "event log '/no/events.jsonl' not found"),
    ],
)
def test_bad_input_gets_a_clear_error(argv, message, capsys, tmp_path):
    if argv[0] == "run":
        argv = [*argv, "--dump-dir", str(tmp_path)]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_unparseable_plan_file(tmp_path, capsys):
    plan = tmp_path / "bad.txt"
    plan.write_text("(1) Pick the red block,\n(2) Levitate the brown block,\n")
    assert main(["render", str(plan), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "line 2" in err and "Levitate the brown block" in err and "Pick the {obj}" in err


def test_replay_of_a_file_that_is_not_a_log(tmp_path, capsys):
    log = tmp_path / "x.jsonl"
    log.write_text('{"kind": "tick", "tick": 1, "t_s": 0, "status": "R"}\n')
    assert main(["replay", str(log)]) == 2
    assert "tree snapshot" in capsys.readouterr().err


def test_a_scripted_plan_runs_from_the_command_line(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text(PLAN.replace(": really", ""))
    argv = ["run", "symbolic-stack", "--planner", f"script:{plan}", "--drop-prob", "0", "--slip-prob", "0"]
    code = main([*argv, "--dump-dir", str(tmp_path / "o"), "--no-images"])
    out = capsys.readouterr().out
    assert "start  (2) Place the red block on the brown block" in out
    assert code == 1  # the script stops after two steps: the goal check fails
    assert "goal check failed" in out


def test_console_script_is_installed():
    script = Path(sys.executable).parent / "doremi-bt"
    done = subprocess.run([str(script), "list"], capture_output=True, text=True, check=True)
    assert "strategies: doremi, im-oracle, inner-monologue, periodic, retry, saycan" in done.stdout


def test_every_node_name_is_in_every_dump(tmp_path):
    episode = make_symbolic_episode(PLAN)
    paths = write_tree_dumps(episode.tree.root, tmp_path, "tree")
    text = (tmp_path / "tree.txt").read_text()
    dot = (tmp_path / "tree.dot").read_text()
    for _, behaviour in pre_order(episode.tree.root):
        assert behaviour.name in text
        assert behaviour.name.replace('"', '\\"') in dot
    # A ':' in a name must not become a Graphviz port.
    assert '"the red block is on the brown block: really?' in dot
    if shutil.which("dot"):
        assert tmp_path / "tree.svg" in paths
        assert "the red block is on the brown block: really?" in (tmp_path / "tree.svg").read_text()


def test_dot_shows_statuses(tmp_path):
    episode = make_symbolic_episode(PLAN)
    episode.tick()
    dot = dot_text(episode.tree.root)
    assert "[RUNNING]" in dot and "[INVALID]" in dot


def test_without_graphviz_dumps_fall_back_to_text_and_dot(tmp_path, monkeypatch):
    monkeypatch.setattr(dumps.shutil, "which", lambda name: None)
    root = py_trees.composites.Sequence("root", memory=True, children=[py_trees.behaviours.Success("leaf")])
    paths = write_tree_dumps(root, tmp_path, "t")
    assert sorted(p.suffix for p in paths) == [".dot", ".txt"]
    assert "apt-get install graphviz" in dumps.GRAPHVIZ_HINT


def test_replay_interleaves_events_and_shows_only_what_changed(tmp_path, capsys):
    argv = ["run", "stack", "--seed", "0", "--knock-at", "4.5", "--no-images", "--dump-dir", str(tmp_path)]
    assert main(argv) in (0, 1)
    capsys.readouterr()
    log = str(tmp_path / "events.jsonl")
    assert main(["replay", log]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert main(["replay", log, "--full"]) == 0
    full = capsys.readouterr().out.splitlines()
    assert len(lines) < len(full) / 5
    text = "\n".join(lines)
    assert "! violation: the red block is on the brown block" in text
    assert "detector: the red block is on the brown block? yes -> no" in text
    assert "~ disturbance: tower" in text and "# replan #1 (violation)" in text
    assert "x aborted: (4) Place the green block on the red block" in text
    assert "[* -> ✓]" in text  # a change, shown as old -> new
    # events come in log order, between the ticks: the violation before the replan's snapshot
    assert text.index("! violation") < text.index("before replan-1:") < text.index("= end: ")
    # after the first tick of a tree only changed nodes are listed: no unchanged '[-]' line
    headers = [i for i, line in enumerate(lines) if line.startswith("tick ")]
    second = lines[headers[1] + 1 : headers[2]]
    tree_lines = [line for line in second if not line.startswith("  @ ")]
    assert tree_lines and all(" -> " in line for line in tree_lines)
    assert main(["replay", log, "--tick", "99999"]) == 2

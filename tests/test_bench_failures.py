"""Bench: a `doremi-bt run …` command per failed row that runs its episode again, and the plots
(one colour per strategy, only what ran, n in the legend)."""

import json
import shlex

from doremi_bt.bench import Setting, make_jobs, run_job
from doremi_bt.bench_report import failure_commands, reproduce_command, strategy_colours, write_plots
from doremi_bt.cli import TASK_FLAGS, main
from doremi_bt.registry import BENCHMARKS


def test_the_printed_command_reproduces_the_episode(tmp_path, capsys):
    setting = Setting("symbolic-stack", "p=0.4", {"drop_prob_per_s": 0.4, "slip_prob": 0.3})
    rows = [run_job(job) for job in make_jobs([setting], ["doremi", "saycan"], seeds=1, episodes=2)]
    for row in rows:
        command = reproduce_command(row, TASK_FLAGS)
        assert f"--seed {row['episode_seed']}" in command and "--drop-prob 0.4" in command
        words = shlex.split(command)
        assert words[:3] == ["doremi-bt", "run", "symbolic-stack"]
        code = main([*words[1:], "--json", "--no-images", "--dump-dir", str(tmp_path / "again")])
        record = json.loads(capsys.readouterr().out)
        assert code == (0 if record["success"] else 1)
        assert str(record["success"]) == str(row["success"])
        assert record["exec_time_s"] == row["exec_time_s"] and record["replans"] == row["replans"]


def test_failure_lines_name_the_cell_and_only_failed_rows():
    base = {"task": "stack", "disturbance": "p=0.2", "strategy": "saycan", "seed": "1", "episode": "3"}
    base |= {"episode_seed": "123", "detector": "oracle", "planner": "rule", "planner_model": ""}
    base |= {"config": json.dumps({"task_options": {"knock_at_s": [3.0, 6.5]}, "time_limit_s": None})}
    rows = [{**base, "success": "False", "failure_reason": "timeout"}, {**base, "success": "True"}]
    lines = failure_commands(rows, TASK_FLAGS)
    assert len(lines) == 1
    assert lines[0].startswith("stack p=0.2 saycan seed 1 episode 3 (timeout): doremi-bt run stack")
    assert "--knock-at 3.0,6.5" in lines[0] and "--seed 123" in lines[0]


def test_plots_only_what_ran_in_fixed_colours(tmp_path, monkeypatch):
    grid = BENCHMARKS.get("arm")
    colours = strategy_colours(grid)
    assert len(set(colours.values())) == len(colours)
    setting = next(s for s in grid.settings if s.task == "pick-place")
    jobs = make_jobs([setting], ["saycan"], seeds=1, episodes=1)
    rows = [run_job(job) for job in jobs]
    drawn = []
    import matplotlib.figure

    original = matplotlib.figure.Figure.savefig

    def spy(self, *args, **kwargs):
        drawn.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    paths = write_plots(grid, rows, tmp_path)
    assert [p.name for p in paths] == ["success.png"] + (
        ["time.png"] if "saycan" in grid.timed_strategies else []
    )
    success = drawn[0]
    assert len(success.axes) == 1  # only pick-place's panel
    labels = [t.get_text() for t in success.axes[0].get_legend().get_texts()]
    assert labels[0].startswith(grid.strategy_titles.get("saycan", "saycan")) and "(n=1)" in labels[0]
    assert not any("DoReMi" in label for label in labels)
    line = success.axes[0].get_lines()[0]
    assert matplotlib.colors.to_hex(line.get_color()) == matplotlib.colors.to_hex(colours["saycan"])

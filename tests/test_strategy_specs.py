"""Per-strategy specs in ``doremi-bt bench --strategies``: ``NAME:key=value,...`` columns."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from doremi_bt.bench import Setting, make_jobs, read_rows, run_sweep
from doremi_bt.bench_report import Grid, for_strategies, markdown_table, reproduce_command
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.strategy_spec import parse_strategy_spec, parse_value, split_strategy_specs

SETTING = Setting("symbolic-stack", "plain", {})


def test_values_read_as_the_run_flags_read_them() -> None:
    assert [parse_value(t) for t in ("2", "0.5", "TRUE", "false", "abc")] == [2, 0.5, True, False, "abc"]
    spec = parse_strategy_spec(" doremi : period=1.5 , confirmations=2 ")
    assert (spec.name, dict(spec.options)) == ("doremi", {"period": 1.5, "confirmations": 2})
    assert spec.label == "doremi:confirmations=2,period=1.5"  # canonical: sorted, no spaces
    assert parse_strategy_spec("doremi").label == "doremi"


def test_the_list_splits_into_specs() -> None:
    text = "doremi, doremi:confirmations=2,period=1,inner-monologue"
    assert split_strategy_specs(text) == ["doremi", "doremi:confirmations=2,period=1", "inner-monologue"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("doremi,confirmations=2", "has no ':'"),
        ("confirmations=2", "before any strategy"),
        ("doremi:", "empty option"),
        ("doremi:confirmations", "KEY=VALUE"),
        ("doremi:a=1,a=2", "twice"),
        ("doremi,doremi", "twice"),
        ("doremi:confirmations=2,doremi:confirmations=2", "twice"),
        (",", "names nothing"),
    ],
)
def test_bad_specs_are_one_line_errors(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as caught:
        split_strategy_specs(text)
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize(
    ("strategies", "message"),
    [
        (["nonesuch:confirmations=2"], "nonesuch"),
        (["doremi:nonesuch=2"], "nonesuch"),
        (["doremi:confirmations=0"], "confirmations"),
    ],
)
def test_unknown_strategies_and_options_fail_before_any_episode(strategies: list[str], message: str) -> None:
    with pytest.raises(DoremiError, match=message):
        make_jobs([SETTING], strategies, 1, 1)


def test_specs_are_separate_columns_and_resume(tmp_path: Path) -> None:
    strategies = ["doremi", "doremi:confirmations=2"]
    jobs = make_jobs([SETTING], strategies, 2, 1)
    assert {j.strategy for j in jobs} == set(strategies)
    assert {json.dumps(dict(j.strategy_options)) for j in jobs} == {"{}", '{"confirmations": 2}'}
    assert all(j.spec().strategy == "doremi" for j in jobs)
    path = run_sweep(jobs, tmp_path, workers=1, progress=False)
    rows = read_rows(path)
    assert len(rows) == 4 and not any(r["error"] for r in rows)
    before = path.read_text()
    run_sweep(jobs, tmp_path, workers=1, progress=False)  # resumes: every key is recorded
    assert path.read_text() == before
    grid = Grid(
        name="t",
        title="t",
        settings=[SETTING],
        strategies=("doremi",),
        timed_strategies=("doremi",),
        paper={},
        paper_task={},
        paper_column={},
        strategy_titles={"doremi": "DoReMi"},
    )
    table = markdown_table(for_strategies(grid, strategies), rows)
    assert "SR DoReMi |" in table and "SR DoReMi confirmations=2 |" in table
    assert "time DoReMi confirmations=2 [s]" in table
    # A spec outside the grid still gets its own column, after the grid's.
    assert "SR DoReMi confirmations=2" in markdown_table(grid, rows)
    twice = next(r for r in rows if r["strategy"] == "doremi:confirmations=2")
    command = reproduce_command(twice)
    assert "--strategy doremi " in command and "--strategy-option confirmations=2" in command


def test_shared_strategy_options_yield_to_the_specs() -> None:
    jobs = make_jobs([SETTING], ["doremi:confirmations=3"], 1, 1, strategy_options={"confirmations": 2})
    assert dict(jobs[0].strategy_options) == {"confirmations": 3}

"""The loop benches' table (benchmarks/loop_cases.py): the camera size a detector was trained at."""

from __future__ import annotations

import importlib
import re
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from doremi_bt.errors import ConfigError

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def loop_cases():
    sys.path.insert(0, str(BENCHMARKS))  # the bench scripts import it as a sibling module
    try:
        yield importlib.import_module("loop_cases")  # by name: the worker processes import it so
    finally:
        sys.path.remove(str(BENCHMARKS))


CASES = {"two blocks": ("stack", {"blocks": 2})}
CONFUSED = "oracle:tpr=0.9,fpr=0.1"  # a detector beside the oracle that needs no weights


def test_a_bad_camera_size_is_refused_before_any_episode_runs(loop_cases, monkeypatch):
    ran = []
    monkeypatch.setattr(loop_cases, "run", lambda spec: ran.append(spec))
    monkeypatch.setattr(
        loop_cases, "ProcessPoolExecutor", ThreadPoolExecutor
    )  # in-process: an episode would show
    with pytest.raises(
        ConfigError, match=re.escape("camera_size_px=8 out of range; accepted: integers 16..512")
    ):
        loop_cases.loop_table(CASES, [CONFUSED], seeds=1, workers=1, camera_size_px=8)
    assert ran == []


@pytest.mark.parametrize("learned", [["oracle"], [CONFUSED, CONFUSED]])
def test_the_oracle_or_a_detector_named_twice_is_refused(loop_cases, learned):
    with pytest.raises(ConfigError, match="each once, and not the oracle"):
        loop_cases.loop_table(CASES, learned, seeds=1, workers=1)


def test_a_table_at_another_camera_size_runs_its_episodes_and_says_so(loop_cases):
    table = loop_cases.loop_table(CASES, [CONFUSED], seeds=1, workers=1, camera_size_px=64)
    assert table.splitlines()[0].startswith("DoReMi, seeds 0..0, camera 64 px; 2 episodes")
    row = next(line for line in table.splitlines() if line.startswith("| two blocks |"))
    assert row.split(" | ")[2] == "1/1"  # the oracle's column


def test_without_a_camera_size_each_task_keeps_its_own(loop_cases, monkeypatch):
    seen = []

    def record(job):
        seen.append(job[1].task_options)
        return job[0], job[1].detector, True, None

    monkeypatch.setattr(loop_cases, "_episode", record)
    monkeypatch.setattr(loop_cases, "ProcessPoolExecutor", ThreadPoolExecutor)
    loop_cases.loop_table(CASES, [CONFUSED], seeds=1, workers=1)
    assert seen == [{"blocks": 2}, {"blocks": 2}]
    loop_cases.loop_table(CASES, [CONFUSED], seeds=1, workers=1, camera_size_px=256)
    assert seen[2:] == [{"blocks": 2, "camera_size_px": 256}] * 2

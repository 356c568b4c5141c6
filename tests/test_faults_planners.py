"""Planner fault modes through the public protocol: whatever a planner does wrong, at the first
plan or at a replan, the episode ends with a reason naming the planner and the stage;
record.json and events.jsonl hold it to the end; the command line prints no traceback; a bench
row is a failed episode, not a crash. KeyboardInterrupt still stops the run, recorded first.
And no output of the openai planner holds the API key, whatever the server echoes."""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from doremi_bt import cli
from doremi_bt.bench import Setting, make_jobs, read_rows, run_sweep
from doremi_bt.errors import PlannerError, PlanParseError
from doremi_bt.events import read_events
from doremi_bt.plan import Feedback, Step
from doremi_bt.planner import ExecutedStep, ScriptedPlanner, rollout
from doremi_bt.registry import PLANNERS
from doremi_bt.runner import RunSpec, run
from tests.test_planners_openai import KEY, PLAN, ChatServer
from trees.symbolic_tasks import SymbolicStack

CALM = {"drop_prob_per_s": 0.0, "slip_prob": 0.0}
# The periodic strategy replans every period_s of sim time even when nothing goes wrong.
REPLANS = {"period_s": 0.5}


def _raise(error: BaseException) -> Callable[[], Any]:
    def fault() -> Any:
        raise error

    return fault


# name -> (what the planner does instead of answering, what the failure reason must say)
FAULTS: dict[str, tuple[Callable[[], Any], str]] = {
    "value-error": (_raise(ValueError("bad value 17")), "ValueError: bad value 17"),
    "runtime-error": (_raise(RuntimeError("CUDA out of memory")), "RuntimeError: CUDA out of memory"),
    "key-error": (_raise(KeyError("slot")), "KeyError: 'slot'"),
    "attribute-error": (_raise(AttributeError("no tokenizer")), "AttributeError: no tokenizer"),
    "zero-division": (_raise(ZeroDivisionError("division by zero")), "ZeroDivisionError"),
    "recursion": (_raise(RecursionError("maximum recursion depth")), "RecursionError"),
    "planner-error": (_raise(PlannerError("the server went away")), "the server went away"),
    "parse-error": (_raise(PlanParseError("no step in 'xyz'")), "unparseable step: no step in 'xyz'"),
    "system-exit": (_raise(SystemExit(3)), "it called sys.exit(3)"),
    "system-exit-none": (_raise(SystemExit()), "it called sys.exit(None)"),
    "returns-text": (lambda: "Pick the red block", "returned 'Pick the red block'; expected a Step or None"),
    "returns-number": (lambda: 42, "returned 42; expected a Step or None"),
    "returns-huge": (lambda: "x" * 10_000, "expected a Step or None"),
}
STAGES = ("the first plan", "a replan")


class FaultyPlanner:
    """The task's rule planner until the stage comes; then the fault, at every call."""

    def __init__(self, task: Any, fault: Callable[[], Any], stage: str) -> None:
        self.inner = task.planner()
        self.fault = fault
        self.stage = stage

    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        replanning = any(entry.outcome != "planned" for entry in history) or bool(feedback)
        if self.stage == "the first plan" or replanning:
            result = self.fault()
            return result  # type: ignore[no-any-return]
        return self.inner.next_step(task, history, feedback)


def _factory(argument: str, *, task: Any, model: str | None = None, rng: Any = None) -> FaultyPlanner:
    fault, stage = argument.split("@")
    return FaultyPlanner(task, FAULTS[fault][0] if fault in FAULTS else _interrupt, stage)


def _interrupt() -> Any:
    raise KeyboardInterrupt


@pytest.fixture(autouse=True)
def faulty_planner(monkeypatch):
    PLANNERS.names()  # entry points discovered first: the copy restored afterwards holds them
    monkeypatch.setattr(PLANNERS, "_specs", {**PLANNERS._specs, "faulty": _factory})
    monkeypatch.setattr(PLANNERS, "_loaded", dict(PLANNERS._loaded))


def _spec(fault: str, stage: str, out: Path, **extra: Any) -> RunSpec:
    return RunSpec(
        task="symbolic-stack",
        strategy="periodic",
        strategy_options=REPLANS,
        planner=f"faulty:{fault}@{stage}",
        task_options=CALM,
        dump_dir=out,
        images=False,
        **extra,
    )


def _check_files(out: Path, reason: str) -> None:
    saved = json.loads((out / "record.json").read_text())
    assert saved["failure_reason"] == reason and saved["success"] is False
    events = read_events(out / "events.jsonl")
    ends = [e for e in events if e["kind"] == "episode_end"]
    assert len(ends) == 1 and ends[0]["failure_reason"] == reason and ends[0]["success"] is False


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_faulty_planner_ends_the_episode_with_a_recorded_reason(fault, stage, tmp_path):
    out = tmp_path / "out"
    record = run(_spec(fault, stage, out))
    reason = record.failure_reason or ""
    assert not record.success
    assert "planner FaultyPlanner" in reason and f"at {stage}" in reason, reason
    assert FAULTS[fault][1] in reason, reason
    assert len(reason) < 600  # a huge return value is quoted cut short
    if stage == "a replan":
        assert record.steps and record.ticks > 0  # the episode ran before the replan
    _check_files(out, reason)


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("fault", ["value-error", "system-exit", "returns-text", "planner-error"])
def test_the_command_line_reports_a_planner_fault_without_a_traceback(fault, stage, tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(
        ["run", "symbolic-stack", "--strategy", "periodic", "--strategy-option", "period_s=0.5",
         "--planner", f"faulty:{fault}@{stage}", "--slip-prob", "0", "--drop-prob", "0",
         "--dump-dir", str(out), "--no-images"]
    )  # fmt: skip
    captured = capsys.readouterr()
    assert code == 1  # a failed episode, not a crash (exit 1 with a traceback) nor bad input
    assert "Traceback" not in captured.out + captured.err
    assert "FAILURE (" in captured.out and f"planner FaultyPlanner failed at {stage}" in captured.out
    assert FAULTS[fault][1] in captured.out


@pytest.mark.parametrize("stage", STAGES)
def test_keyboard_interrupt_stops_the_run_and_the_episode_is_recorded_as_interrupted(stage, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run(_spec("interrupt", stage, out))
    saved = json.loads((out / "record.json").read_text())
    assert saved["failure_reason"].startswith("interrupted (KeyboardInterrupt) at ")
    _check_files(out, saved["failure_reason"])
    if stage == "a replan":
        assert saved["steps"] and saved["ticks"] > 0


def test_a_bug_outside_the_planner_is_recorded_as_a_crash_and_raised(tmp_path, monkeypatch):
    from doremi_bt import episode as episode_module

    def broken_step(self):
        raise IndexError("the world lost a block")

    monkeypatch.setattr(episode_module.Episode, "step_world", broken_step)
    out = tmp_path / "out"
    with pytest.raises(IndexError):
        run(RunSpec(task="symbolic-stack", task_options=CALM, dump_dir=out, images=False))
    saved = json.loads((out / "record.json").read_text())
    assert saved["failure_reason"] == "crashed: IndexError: the world lost a block"
    _check_files(out, saved["failure_reason"])
    (error,) = [e for e in read_events(out / "events.jsonl") if e["kind"] == "error"]
    assert "Traceback" in error["traceback"] and "broken_step" in error["traceback"]


def test_a_planner_fault_in_a_sweep_is_a_failed_row_not_a_crash(tmp_path):
    setting = Setting("symbolic-stack", "calm", CALM)
    jobs = make_jobs([setting], ["doremi"], seeds=1, episodes=2, planner="faulty:value-error@the first plan")
    rows = read_rows(run_sweep(jobs, tmp_path, workers=1, progress=False))
    assert len(rows) == 2
    for row in rows:
        assert row["error"] == "" and row["success"] == "False"
        assert "planner FaultyPlanner failed at the first plan" in row["failure_reason"]
        assert "ValueError: bad value 17" in row["failure_reason"]


def test_rollout_names_the_stage_given_or_inferred():
    def broken(*args: Any) -> Step | None:
        raise ValueError("x")

    planner = ScriptedPlanner([])
    planner.next_step = broken  # type: ignore[method-assign]
    with pytest.raises(PlannerError, match=r"planner ScriptedPlanner failed at the first plan \(step 1\)"):
        rollout(planner, "t", (), (), 5)
    history = (ExecutedStep(Step("pick", ("red block",)), "failed"),)
    with pytest.raises(PlannerError, match=r"failed at a replan \(step 2\): ValueError: x"):
        rollout(planner, "t", history, (), 5)
    with pytest.raises(PlannerError, match=r"failed at replan 4"):
        rollout(planner, "t", history, (), 5, stage="replan 4")
    endless = ScriptedPlanner([Step("pick", ("red block",))] * 50)
    with pytest.raises(PlannerError, match=r"did not finish the first plan within 5 steps"):
        rollout(endless, "t", (), (), 5)


def test_keyboard_interrupt_is_not_wrapped_by_rollout():
    planner = ScriptedPlanner([])
    planner.next_step = lambda *args: _interrupt()  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        rollout(planner, "t", (), (), 5)


# -- the API key -------------------------------------------------------------------------------
def _echo_the_key(code: int) -> Callable[[dict[str, Any]], Any]:
    # The body quotes the key, as a proxy that echoes the request's headers would; pad it so
    # that a message cut at 200 characters would cut the key in two.
    def answer(body: dict[str, Any]) -> Any:
        message = "x" * 150 + f" invalid request for key {KEY} (Authorization: Bearer {KEY})"
        return ("status", code, json.dumps({"error": {"message": message, "key": KEY}}))

    return answer


def _plan_then_at_replans(failure: Any) -> Callable[[dict[str, Any]], Any]:
    """The scripted plan step by step; ``failure`` once the prompt holds detector feedback."""

    def answer(body: dict[str, Any]) -> Any:
        asked = body["messages"][1]["content"].split(f"Task: {SymbolicStack().instruction}.")[-1]
        if "Detector feedback" in asked:
            return failure
        number = int(re.findall(r"\((\d+)\)$", asked)[0])
        return f"({number}) {PLAN[number - 1]}"

    return answer


def _leaks(out: Path, *texts: str) -> int:
    files = [p.read_text(errors="replace") for p in out.rglob("*") if p.is_file()]
    return sum(text.count(KEY) + text.count(KEY[:12]) for text in (*files, *texts))


@pytest.mark.parametrize("code", [400, 403, 404, 409, 422])
def test_a_4xx_body_that_echoes_the_key_leaves_no_trace_of_it(code, monkeypatch, tmp_path, capsys, caplog):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    out = tmp_path / "run"
    with ChatServer(_echo_the_key(code)) as server:
        status = cli.main(
            ["run", "symbolic-stack", "--planner", f"openai:{server.url}", "--model", "tiny",
             "--dump-dir", str(out), "--no-images", "--json"]
        )  # fmt: skip
        captured = capsys.readouterr()
        assert status == 1, captured.err
        assert f"HTTP {code}" in captured.out and "REDACTED" in captured.out
        assert _leaks(out, captured.out, captured.err, caplog.text) == 0
        saved = json.loads((out / "record.json").read_text())
        assert "REDACTED" in saved["failure_reason"] and KEY not in saved["failure_reason"]

        setting = Setting("symbolic-stack", "calm", CALM)
        jobs = make_jobs([setting], ["doremi"], 1, 1, planner=f"openai:{server.url}", planner_model="tiny")
        sweep = tmp_path / "sweep"
        (row,) = read_rows(run_sweep(jobs, sweep, workers=1, progress=False))
        assert f"HTTP {code}" in row["failure_reason"] and row["error"] == ""
        assert _leaks(sweep, capsys.readouterr().err) == 0


@pytest.mark.parametrize(
    "failure",
    [
        ("status", 400, json.dumps({"error": {"message": f"bad key {KEY}"}})),
        ("status", 500, json.dumps({"error": {"message": f"boom {KEY}"}})),
        ("status", 429, f"slow down, {KEY}"),
        ("raw", f"<html>{KEY}</html>"),
        ("raw", json.dumps({"id": "x", "object": "chat.completion", "note": KEY})),
        f"Pick the red block, [Constraint: The robot is holding {KEY}]",
        f"I cannot, my key is {KEY}",
    ],
    ids=["400", "500", "429", "not-json", "no-choices", "in-a-constraint", "in-a-reply"],
)
def test_no_reply_mode_puts_the_key_in_a_record_at_a_replan(failure, monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    out = tmp_path / "out"
    with ChatServer(_plan_then_at_replans(failure)) as server:
        record = run(
            RunSpec(
                task="symbolic-stack",
                planner=f"openai:{server.url}",
                planner_model="tiny",
                task_options={"drop_prob_per_s": 0.0, "slip_prob": 1.0},  # the first place slips
                dump_dir=out,
                images=False,
            )
        )
    assert not record.success and "a replan" in (record.failure_reason or ""), record.failure_reason
    assert record.replans == 0 and record.violations  # the violation's replan is what failed
    assert _leaks(out, json.dumps(record.to_dict())) == 0


def _keyed_planner() -> Any:
    from doremi_bt.planners.admissible import admissible_steps
    from doremi_bt.planners.openai_chat import OpenAIPlanner
    from doremi_bt.planners.prompt import PromptTemplate

    task = SymbolicStack()
    actions = task.skills.actions()
    prompt = PromptTemplate.for_task(task.name)
    return OpenAIPlanner("http://127.0.0.1:9/v1", "tiny", prompt, admissible_steps(task, actions), actions)


def test_the_redaction_covers_escaped_forms_and_leaves_other_text(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-a/b+c d")
    text = "a sk-a/b+c d b sk-a%2Fb%2Bc%20d c sk-a%2Fb%2Bc+d d"
    assert _keyed_planner().redact(text) == "a REDACTED b REDACTED c REDACTED d"
    monkeypatch.delenv("OPENAI_API_KEY")
    assert _keyed_planner().redact("no-key-set stays") == "no-key-set stays"

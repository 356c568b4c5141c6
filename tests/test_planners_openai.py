"""The OpenAI-compatible planner against a local HTTP server that speaks /v1/chat/completions:
success, free text, re-prompts, timeouts, 5xx with bounded retries and backoff, malformed replies,
refused keys, an unreachable server, and a whole episode whose files never hold the key."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np
import pytest

from doremi_bt import cli
from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.plan import Feedback, Step
from doremi_bt.planner import ExecutedStep
from doremi_bt.planners.admissible import admissible_steps
from doremi_bt.planners.grounding import GroundingConfig
from doremi_bt.planners.openai_chat import OpenAIPlanner, OpenAIPlannerConfig, make_openai_planner
from doremi_bt.planners.prompt import PromptTemplate
from doremi_bt.runner import RunSpec, run
from trees.symbolic_tasks import SymbolicStack

KEY = "sk-test-5e3f9a17c0ffee-never-log-me"
INSTRUCTION = SymbolicStack().instruction
PLAN = (
    "Pick the red block, [Constraint: The robot is holding red block],",
    "Place the red block on the brown block, [Constraint: The red block is on the brown block],",
    "Pick the green block, [Constraint: The robot is holding green block],",
    "Place the green block on the red block, [Constraint: The green block is on the red block],",
    "Done.",
)

# An answer is a reply text, or ("status", code, body), ("sleep", seconds, then), ("raw", body).
Answer = Any


class ChatServer:
    """A threaded chat-completions server on 127.0.0.1 that answers from a script (or a function
    of the request) and keeps every request it got."""

    def __init__(self, answers: list[Answer] | Callable[[dict[str, Any]], Answer]) -> None:
        self.answers = answers
        self.requests: list[dict[str, Any]] = []
        self.headers: list[Any] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # keep test output quiet
                pass

            def do_GET(self) -> None:
                if self.path.endswith("/models"):
                    self._send(
                        200, json.dumps({"object": "list", "data": [{"id": "tiny", "object": "model"}]})
                    )
                else:
                    self._send(404, json.dumps({"error": {"message": "not found"}}))

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(body)
                server.headers.append(self.headers)  # case-insensitive
                answer = server.next_answer(body)
                while isinstance(answer, tuple) and answer[0] == "sleep":
                    time.sleep(answer[1])
                    answer = answer[2]
                try:
                    if isinstance(answer, tuple) and answer[0] == "status":
                        self._send(answer[1], answer[2])
                    elif isinstance(answer, tuple) and answer[0] == "raw":
                        self._send(200, answer[1])
                    else:
                        self._send(200, json.dumps(completion(answer, body["model"])))
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client timed out and left

            def _send(self, code: int, text: str) -> None:
                data = text.encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def next_answer(self, body: dict[str, Any]) -> Answer:
        if callable(self.answers):
            return self.answers(body)
        if not self.answers:
            return ("status", 500, json.dumps({"error": {"message": "script exhausted"}}))
        return self.answers.pop(0)

    def __enter__(self) -> ChatServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def completion(text: str, model: str) -> dict[str, Any]:
    return {
        "id": "chatcmpl-1",
        "object": "chat.completion",
        "created": 0,
        "model": model,
        "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": text}}],
    }


class ToyEmbedder:
    """Bag-of-words embeddings: deterministic, so these tests check the planner, not MiniLM
    (tests/test_grounding.py checks the real model)."""

    def encode(self, texts):
        rows = []
        for text in texts:
            vector = np.zeros(64)
            for word in re.findall(r"[a-z]+", text.lower()):
                vector[sum(map(ord, word)) % 64] += 1.0
            rows.append(vector / (np.linalg.norm(vector) or 1.0))
        return np.array(rows)


def planner(server: ChatServer, **options: Any) -> tuple[OpenAIPlanner, list[float]]:
    task = SymbolicStack()
    actions = task.skills.actions()
    sleeps: list[float] = []
    settings = {
        "timeout_s": 2.0,
        "max_retries": 2,
        "backoff_initial_s": 0.01,
        "backoff_factor": 3.0,
        **options,
    }
    made = OpenAIPlanner(
        server.url,
        "tiny",
        PromptTemplate.for_task(task.name),
        admissible_steps(task, actions),
        actions,
        OpenAIPlannerConfig(**settings),
        embedder=ToyEmbedder(),
        sleep=sleeps.append,
    )
    return made, sleeps


@pytest.fixture
def key(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    return KEY


def test_a_plan_line_reply_becomes_the_step_and_the_request_is_greedy(key):
    with ChatServer([PLAN[0]]) as server:
        made, sleeps = planner(server)
        step = made.next_step(INSTRUCTION, (), ())
    assert step == Step("pick", ("red block",), ("The robot is holding red block",))
    (request,) = server.requests
    assert request["model"] == "tiny" and request["temperature"] == 0
    prompt = request["messages"][1]["content"]
    assert prompt.startswith("The robot performs manipulation tasks.")
    assert prompt.endswith(f"Task: {INSTRUCTION}.\n(1)")
    assert server.headers[0]["Authorization"] == f"Bearer {key}"
    assert sleeps == [] and made.calls[0].attempts == 1


def test_history_and_feedback_reach_the_prompt_once(key):
    history = (
        ExecutedStep(Step("pick", ("red block",)), "succeeded"),
        ExecutedStep(
            Step("place", ("red block", "brown block")),
            "failed",
            (Feedback("the red block is not on the brown block"),),
        ),
    )
    with ChatServer(["(3) Pick the red block,"]) as server:
        made, _ = planner(server)
        step = made.next_step(INSTRUCTION, history, history[-1].feedback)
    prompt = server.requests[0]["messages"][1]["content"]
    assert prompt.endswith(
        "(1) Pick the red block,\n(2) Place the red block on the brown block, "
        "[Detector feedback: the red block is not on the brown block],\n(3)"
    )
    asked = prompt.split(f"Task: {INSTRUCTION}.")[1]  # after the few-shot example
    assert asked.count("the red block is not on the brown block") == 1
    assert step == Step("pick", ("red block",))


def test_free_text_is_grounded_by_similarity():
    with ChatServer(["Sure! pick up red block, [Constraint: The robot is holding red block]"]) as server:
        made, _ = planner(server)
        step = made.next_step(INSTRUCTION, (), ())
    assert step == Step("pick", ("red block",), ("The robot is holding red block",))


def test_an_ungroundable_reply_is_reprompted_with_the_admissible_steps():
    with ChatServer(["dance a jig", "(1) Pick the green block,"]) as server:
        made, _ = planner(server)
        step = made.next_step(INSTRUCTION, (), ())
    assert step == Step("pick", ("green block",))
    second = server.requests[1]["messages"]
    assert [m["role"] for m in second] == ["system", "user", "assistant", "user"]
    assert second[2]["content"] == "dance a jig"
    assert "Place the red block on the brown block" in second[3]["content"] and "Done" in second[3]["content"]


def test_reprompts_are_bounded_then_the_planner_fails_with_the_reason():
    with ChatServer(["dance a jig"] * 10) as server:
        made, _ = planner(server, grounding=GroundingConfig(max_reprompts=2))
        with pytest.raises(
            PlannerError, match=r"after 3 tries.*dance a jig.*admissible steps: Pick the brown block"
        ):
            made.next_step(INSTRUCTION, (), ())
    assert len(server.requests) == 3


def test_malformed_constraints_are_reprompted():
    with ChatServer(["Pick the red block, [Constraint: The robot is holding red block", PLAN[0]]) as server:
        made, _ = planner(server)
        step = made.next_step(INSTRUCTION, (), ())
    assert step is not None and step.constraints[0].text == "The robot is holding red block"
    assert "unbalanced" in server.requests[1]["messages"][3]["content"]


def test_done_ends_the_plan():
    with ChatServer(["(5) Done."]) as server:
        made, _ = planner(server)
        assert made.next_step(INSTRUCTION, (), ()) is None


def test_5xx_is_retried_with_backoff_then_succeeds():
    error = ("status", 503, json.dumps({"error": {"message": "overloaded"}}))
    with ChatServer([error, error, PLAN[0]]) as server:
        made, sleeps = planner(server)
        assert made.next_step(INSTRUCTION, (), ()) is not None
    assert len(server.requests) == 3
    assert sleeps == pytest.approx([0.01, 0.03])  # backoff_initial_s * backoff_factor**k
    assert made.calls[-1].attempts == 3


def test_5xx_retries_are_bounded():
    error = ("status", 500, json.dumps({"error": {"message": "boom"}}))
    with ChatServer([error] * 10) as server:
        made, sleeps = planner(server, max_retries=2)
        with pytest.raises(PlannerError, match=r"failed 3 times: HTTP 500.*boom"):
            made.next_step(INSTRUCTION, (), ())
    assert len(server.requests) == 3 and len(sleeps) == 2


def test_a_slow_server_times_out_and_is_retried():
    with ChatServer([("sleep", 1.0, PLAN[0]), PLAN[0]]) as server:
        made, sleeps = planner(server, timeout_s=0.2)
        started = time.perf_counter()
        step = made.next_step(INSTRUCTION, (), ())
        took = time.perf_counter() - started
    assert step is not None and len(server.requests) == 2 and len(sleeps) == 1
    assert took < 0.9  # the client gave up on the slow answer instead of waiting for it


def test_timeouts_are_bounded():
    with ChatServer([("sleep", 0.5, PLAN[0])] * 5) as server:
        made, _ = planner(server, timeout_s=0.1, max_retries=1)
        with pytest.raises(PlannerError, match=r"failed 2 times: no answer within 0.1 s"):
            made.next_step(INSTRUCTION, (), ())


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ("this is not json", "malformed reply"),
        (json.dumps({"id": "x", "object": "chat.completion"}), "no 'choices'"),
        (json.dumps(completion("", "tiny")), "no text"),
        (json.dumps({**completion("x", "tiny"), "choices": []}), "no 'choices'"),
    ],
)
def test_malformed_replies_are_retried_then_reported(body, says):
    with ChatServer([("raw", body)] * 5) as server:
        made, _ = planner(server, max_retries=1)
        with pytest.raises(PlannerError, match=re.escape(says)):
            made.next_step(INSTRUCTION, (), ())
    assert len(server.requests) == 2


def test_a_malformed_reply_then_a_good_one_succeeds():
    with ChatServer([("raw", "<html>502 Bad Gateway</html>"), PLAN[0]]) as server:
        made, _ = planner(server)
        assert made.next_step(INSTRUCTION, (), ()) == Step(
            "pick", ("red block",), ("The robot is holding red block",)
        )


def test_a_refused_key_is_not_retried_and_not_quoted(key):
    with ChatServer([("status", 401, json.dumps({"error": {"message": "bad key"}}))] * 5) as server:
        made, _ = planner(server)
        with pytest.raises(PlannerError, match=r"refused the API key.*\$OPENAI_API_KEY") as raised:
            made.next_step(INSTRUCTION, (), ())
    assert len(server.requests) == 1
    assert key not in str(raised.value) and key not in repr(made)


def test_a_4xx_answer_fails_at_once_with_the_body():
    with ChatServer(
        [("status", 400, json.dumps({"error": {"message": "unknown model 'tiny'"}}))] * 5
    ) as server:
        made, _ = planner(server)
        with pytest.raises(PlannerError, match=r"HTTP 400.*unknown model"):
            made.next_step(INSTRUCTION, (), ())
    assert len(server.requests) == 1


def test_bad_settings_get_clear_errors():
    task = SymbolicStack()
    with pytest.raises(ConfigError, match="needs a server URL"):
        make_openai_planner("localhost:11434", task=task, model="tiny")
    with pytest.raises(ConfigError, match="--model NAME"):
        make_openai_planner("http://127.0.0.1:9/v1", task=task, model=None)
    with pytest.raises(ConfigError, match="max_retries"):
        OpenAIPlannerConfig(max_retries=-1)
    with (
        ChatServer([]) as server,
        pytest.raises(ConfigError, match=r"does not serve model 'gpt-x'; it serves: tiny"),
    ):
        make_openai_planner(server.url, task=task, model="gpt-x")


def _closed_port_url() -> str:
    with ChatServer([]) as server:
        url = server.url
    return url  # the server is gone: connections are refused


def test_an_unreachable_server_is_a_clear_cli_error(tmp_path, capsys):
    code = cli.main(
        ["run", "symbolic-stack", "--planner", f"openai:{_closed_port_url()}", "--model", "tiny",
         "--dump-dir", str(tmp_path / "out")]
    )  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert "cannot connect" in err and "failed 4 times" in err
    assert not (tmp_path / "out" / "record.json").exists()


def test_a_failed_setup_keeps_the_previous_runs_log(tmp_path):
    out = tmp_path / "out"
    run(RunSpec(task="symbolic-stack", dump_dir=out, images=False))
    before = (out / "events.jsonl").read_text()
    with pytest.raises(ConfigError):
        run(RunSpec(task="symbolic-stack", planner="openai:not-a-url", planner_model="m", dump_dir=out))
    assert (out / "events.jsonl").read_text() == before


def _scripted_by_step(body: dict[str, Any]) -> str:
    # Answer the plan line the prompt's open "(n)" asks for.
    number = int(re.findall(r"\((\d+)\)$", body["messages"][1]["content"])[0])
    return f"({number}) {PLAN[number - 1]}"


def test_an_episode_runs_and_no_file_or_output_holds_the_key(key, tmp_path, capsys, caplog):
    out = tmp_path / "out"
    with ChatServer(_scripted_by_step) as server:
        record = run(
            RunSpec(
                task="symbolic-stack",
                planner=f"openai:{server.url}",
                planner_model="tiny",
                task_options={"drop_prob_per_s": 0.0, "slip_prob": 0.0},
                dump_dir=out,
                images=False,
            )
        )
    assert record.success, record.failure_reason
    assert len(server.requests) == 5  # four steps and Done
    texts = [p.read_text(errors="replace") for p in out.rglob("*") if p.is_file()]
    assert texts and all(key not in text for text in texts)
    captured = capsys.readouterr()
    assert key not in captured.out + captured.err + caplog.text


def test_a_server_failing_during_the_episode_ends_it_with_the_reason(tmp_path):
    out = tmp_path / "out"
    answers = [
        f"(1) {PLAN[0]}",
        *[("status", 400, json.dumps({"error": {"message": "context too long"}}))] * 10,
    ]
    with ChatServer(answers) as server:
        record = run(
            RunSpec(
                task="symbolic-stack",
                planner=f"openai:{server.url}",
                planner_model="tiny",
                dump_dir=out,
                images=False,
            )
        )
    assert not record.success
    assert "HTTP 400" in (record.failure_reason or "") and "context too long" in record.failure_reason
    saved = json.loads((out / "record.json").read_text())
    assert saved["failure_reason"] == record.failure_reason


def test_a_chat_model_gets_a_system_message_and_the_scene_in_its_prompt():
    with ChatServer([PLAN[0]]) as server:
        made, _ = planner(server)
        made.next_step(INSTRUCTION, (), ())
    system, user = server.requests[0]["messages"][:2]
    assert system["role"] == "system" and "exactly one line" in system["content"]
    assert (
        "Objects in the scene: " in user["content"]
        and "Place the red block on the brown block" in user["content"]
    )

"""``OpenAIPlanner``: any OpenAI-compatible chat endpoint (Ollama, vLLM, llama.cpp server, OpenAI)
plans with the same few-shot prompt and parser as the local planner, at temperature 0.

    OPENAI_API_KEY=... doremi-bt run stack --planner openai:https://api.openai.com/v1 --model gpt-4o
    doremi-bt run stack --planner openai:http://localhost:11434/v1 --model llama3.1:8b

The reply is grounded to an admissible step (exact parse, else sentence similarity, else a
re-prompt listing the admissible steps). Transient failures (timeouts, refused connections,
5xx, 429, malformed replies) are retried a bounded number of times with exponential backoff. The
key is read from an environment variable and never logged, written or put in a message.
"""

from __future__ import annotations

import json
import os
import time
import urllib.parse
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.plan import ActionTemplate, Feedback, Step
from doremi_bt.planner import ExecutedStep
from doremi_bt.planners.admissible import AdmissibleStep, admissible_steps, describe_scene
from doremi_bt.planners.grounding import Embedder, Grounder, GroundingConfig, ground_with_reprompts
from doremi_bt.planners.prompt import SYSTEM_MESSAGE, PromptTemplate

DEFAULT_KEY_ENV = "OPENAI_API_KEY"
# Local servers (Ollama, vLLM, llama.cpp) ignore the key, but the client insists on one.
NO_KEY = "no-key-set"
_BODY_CHARS = 200  # how much of an unusable reply an error quotes
REDACTED = "REDACTED"  # what stands where the key was (plain: a reply must still parse)


@dataclass(frozen=True)
class OpenAIPlannerConfig:
    """Timeouts, retries and backoff: try ``1 + max_retries`` times, sleeping
    ``min(backoff_initial_s * backoff_factor**k, backoff_max_s)`` before retry ``k``."""

    timeout_s: float = 30.0  # [s] per request
    max_retries: int = 3
    backoff_initial_s: float = 0.5
    backoff_factor: float = 2.0
    backoff_max_s: float = 8.0
    max_reply_tokens: int = 128
    key_env: str = DEFAULT_KEY_ENV
    grounding: GroundingConfig = field(default_factory=GroundingConfig)

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise ConfigError(f"timeout_s must be > 0 seconds, got {self.timeout_s!r}")
        if not (isinstance(self.max_retries, int) and self.max_retries >= 0):
            raise ConfigError(f"max_retries must be an integer >= 0, got {self.max_retries!r}")
        if self.backoff_initial_s < 0 or self.backoff_max_s < 0 or self.backoff_factor < 1:
            raise ConfigError(
                "backoff needs backoff_initial_s >= 0, backoff_max_s >= 0 and backoff_factor >= 1; got "
                f"{self.backoff_initial_s!r}, {self.backoff_max_s!r}, {self.backoff_factor!r}"
            )
        if not (isinstance(self.max_reply_tokens, int) and self.max_reply_tokens >= 1):
            raise ConfigError(f"max_reply_tokens must be an integer >= 1, got {self.max_reply_tokens!r}")

    def backoff_s(self, retry: int) -> float:
        return float(min(self.backoff_initial_s * self.backoff_factor**retry, self.backoff_max_s))


@dataclass(frozen=True)
class ChatCall:
    """One completed request: how many tries it took and its latency over all of them [s]."""

    reply: str
    attempts: int
    latency_s: float


class _Transient(Exception):
    """A failure worth retrying; ``reason`` is safe to show (it never holds the key)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def validate_url(url: str) -> str:
    text = url.strip().rstrip("/")
    if not text.startswith(("http://", "https://")):
        raise ConfigError(
            f"the openai planner needs a server URL, got {url!r}; e.g. --planner "
            "openai:http://localhost:11434/v1 (Ollama), openai:http://localhost:8000/v1 (vLLM) "
            "or openai:https://api.openai.com/v1"
        )
    return text


class OpenAIPlanner:
    """Plans through an OpenAI-compatible ``/chat/completions`` endpoint. ``calls`` keeps every
    request's reply, attempts and latency."""

    def __init__(
        self,
        base_url: str,
        model: str,
        prompt: PromptTemplate,
        admissible: Sequence[AdmissibleStep],
        actions: Sequence[ActionTemplate],
        config: OpenAIPlannerConfig | None = None,
        embedder: Embedder | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        import openai

        if not model or not model.strip():
            raise ConfigError(
                "the openai planner needs a model name: --model NAME, e.g. --model llama3.1:8b (Ollama) "
                "or the name the vLLM server was started with"
            )
        self.base_url = validate_url(base_url)
        self.model = model.strip()
        self.prompt = prompt
        self.actions = tuple(actions)
        self.config = config or OpenAIPlannerConfig()
        self.grounder = Grounder(admissible, self.actions, embedder, self.config.grounding)
        self.scene = describe_scene(admissible)
        self.sleep = sleep
        self.calls: list[ChatCall] = []
        self._openai = openai
        key = os.environ.get(self.config.key_env) or ""
        self._secrets = _secret_forms(key)
        # Retries are ours (bounded, with our backoff), so the client's own are off.
        self._client = openai.OpenAI(
            base_url=self.base_url,
            api_key=key or NO_KEY,
            timeout=self.config.timeout_s,
            max_retries=0,
        )

    def redact(self, text: str) -> str:
        """``text`` with every occurrence of the API key (as is, URL- or JSON-escaped) replaced."""
        for secret in self._secrets:
            text = text.replace(secret, REDACTED)
        return text

    # -- the planner protocol ----------------------------------------------------------------------
    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        messages: list[dict[str, str]] = [
            {"role": "system", "content": SYSTEM_MESSAGE},
            {
                "role": "user",
                "content": self.prompt.render(task, history, feedback, self.actions, scene=self.scene),
            },
        ]

        def ask(note: str | None) -> str:
            if note is not None:
                messages.append({"role": "user", "content": note})
            reply = self.complete(messages)
            messages.append({"role": "assistant", "content": reply})
            return reply

        # Nothing that leaves the planner holds the key: replies (hence constraints) and errors
        # are redacted, and an unexpected exception becomes a redacted PlannerError.
        try:
            return ground_with_reprompts(ask, self.grounder).step
        except PlannerError as error:
            raise PlannerError(self.redact(str(error))) from None
        except Exception as error:
            raise PlannerError(self.redact(f"{type(error).__name__}: {error}")) from None

    # -- requests -------------------------------------------------------------------------------
    def complete(self, messages: Sequence[dict[str, str]]) -> str:
        """The reply text to ``messages`` at temperature 0, retrying transient failures."""

        def request() -> str:
            completion = self._client.chat.completions.create(
                model=self.model,
                messages=list(messages),  # type: ignore[arg-type]
                temperature=0,
                max_tokens=self.config.max_reply_tokens,
            )
            return _reply_text(completion)

        return self.redact(self._with_retries(request, "chat completion").reply)

    def check_server(self) -> list[str]:
        """Reach the server once (``GET /models``) so a wrong URL or model fails before the
        episode; return the model names it serves (empty when it does not list them)."""

        def request() -> str:
            try:
                page = self._client.models.list()
            except self._openai.NotFoundError:
                return ""  # some servers do not list models; the first plan call will tell
            return "\n".join(str(getattr(item, "id", "")) for item in getattr(page, "data", []) or [])

        names = [n for n in self._with_retries(request, "model list").reply.splitlines() if n]
        if names and self.model not in names:
            served = ", ".join(names)
            raise ConfigError(
                self.redact(
                    f"server {self.base_url} does not serve model {self.model!r}; it serves: {served}"
                )
            )
        return [self.redact(n) for n in names]

    def _with_retries(self, request: Callable[[], str], what: str) -> ChatCall:
        started = time.perf_counter()
        reasons: list[str] = []
        for attempt in range(self.config.max_retries + 1):
            if attempt:
                self.sleep(self.config.backoff_s(attempt - 1))
            try:
                reply = self._classified(request)
            except _Transient as failure:
                reasons.append(self.redact(failure.reason))
                continue
            except PlannerError as error:
                raise PlannerError(self.redact(str(error))) from None
            call = ChatCall(self.redact(reply), attempt + 1, time.perf_counter() - started)
            if what == "chat completion":
                self.calls.append(call)
            return call
        raise PlannerError(
            self.redact(
                f"{what} from {self.base_url} (model {self.model!r}) failed {len(reasons)} times: "
                f"{'; '.join(reasons)}; check that the server runs and serves that model"
            )
        )

    def _classified(self, request: Callable[[], str]) -> str:
        errors = self._openai

        def _short(text: str) -> str:  # redacted before it is cut, so no part of the key is left
            return _cut(self.redact(text))

        def _body(error: Any) -> str:
            return self.redact(_error_body(error))

        try:
            return request()
        except errors.APITimeoutError:
            raise _Transient(f"no answer within {self.config.timeout_s:g} s") from None
        except errors.APIConnectionError as error:
            raise _Transient(f"cannot connect ({self.redact(_cause(error))})") from None
        except (errors.InternalServerError, errors.RateLimitError) as error:
            raise _Transient(f"HTTP {error.status_code}: {_short(_body(error))}") from None
        except errors.AuthenticationError:
            raise PlannerError(
                f"{self.base_url} refused the API key (HTTP 401); set ${self.config.key_env} to a valid key"
            ) from None
        except errors.APIStatusError as error:
            if error.status_code >= 500:
                raise _Transient(f"HTTP {error.status_code}: {_short(_body(error))}") from None
            raise PlannerError(
                f"{self.base_url} answered HTTP {error.status_code} for model {self.model!r}: "
                f"{_short(_body(error))}"
            ) from None
        except errors.APIResponseValidationError as error:
            raise _Transient(f"malformed reply: {_short(str(error))}") from None
        except _Malformed as error:
            raise _Transient(f"malformed reply: {_short(str(error))}") from None
        except ValueError as error:  # the client found no JSON in the body
            raise _Transient(f"malformed reply, not JSON ({_short(str(error))})") from None

    def __repr__(self) -> str:
        return f"OpenAIPlanner({self.base_url!r}, model={self.model!r}, prompt={self.prompt.source!r})"


class _Malformed(Exception):
    pass


def _reply_text(completion: Any) -> str:
    """The first choice's message text, or ``_Malformed`` saying what is missing (quoting the
    whole reply: it is redacted, then cut short, where it is turned into a message)."""
    if isinstance(completion, str | bytes) or completion is None:
        raise _Malformed(f"expected a chat completion object, got {completion!s}")
    choices = getattr(completion, "choices", None)
    if not choices:
        raise _Malformed(f"no 'choices' in {completion!s}")
    message = getattr(choices[0], "message", None)
    content = getattr(message, "content", None)
    if not isinstance(content, str) or not content.strip():
        raise _Malformed(f"no text in the first choice's message: {choices[0]!s}")
    return content


def _error_body(error: Any) -> str:
    body = getattr(error, "body", None)
    return str(body if body is not None else getattr(error, "message", error))


def _secret_forms(key: str) -> tuple[str, ...]:
    """The ways a server may echo the key: as is, URL-quoted, JSON-escaped (longest first)."""
    if not key or key == NO_KEY:
        return ()
    forms = {key, urllib.parse.quote(key, safe=""), urllib.parse.quote_plus(key), json.dumps(key)[1:-1]}
    return tuple(sorted(forms, key=len, reverse=True))


def _cause(error: BaseException) -> str:
    cause = error.__cause__ or error.__context__
    return f"{type(cause).__name__}: {cause}" if cause is not None else str(error)


def _cut(text: str) -> str:
    return text if len(text) <= _BODY_CHARS else text[:_BODY_CHARS] + "..."


def make_openai_planner(
    argument: str, *, task: Any, model: str | None = None, rng: Any = None
) -> OpenAIPlanner:
    """``--planner openai:URL --model NAME``; checks the server before the episode. Replies are
    asked at temperature 0, so ``rng`` (the episode's planner stream) is not drawn from."""
    actions = task.skills.actions()
    prompt = PromptTemplate.for_task(getattr(task, "name", "") or type(task).__name__.lower())
    planner = OpenAIPlanner(
        validate_url(argument), model or "", prompt, admissible_steps(task, actions), actions
    )
    try:
        planner.check_server()
    except PlannerError as error:
        raise ConfigError(str(error)) from None
    return planner


__all__ = [
    "ChatCall",
    "OpenAIPlanner",
    "OpenAIPlannerConfig",
    "make_openai_planner",
    "validate_url",
]

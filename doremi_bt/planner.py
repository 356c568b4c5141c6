"""The planner protocol: propose the next step (and its constraints) from the task, the history
and the latest detector feedback, or ``None`` when the task is done."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

from doremi_bt.errors import PlannerError, PlanParseError
from doremi_bt.plan import STANDARD_ACTIONS, ActionTemplate, Feedback, PlanLine, Step, parse_plan, render_line

Outcome = Literal["planned", "running", "succeeded", "failed", "aborted"]


@dataclass(frozen=True)
class ExecutedStep:
    """A step in the history the planner sees, with how it went and any feedback on it."""

    step: Step
    outcome: Outcome = "planned"
    feedback: tuple[Feedback, ...] = field(default=())

    def line(self, index: int) -> PlanLine:
        return PlanLine(index, self.step, self.feedback)


@runtime_checkable
class Planner(Protocol):
    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        """The next step to run, or ``None`` when the task is done."""
        ...


def render_history(
    history: Sequence[ExecutedStep], actions: Sequence[ActionTemplate] = STANDARD_ACTIONS
) -> str:
    """The history as the paper's prompt writes it, one numbered line per step."""
    return "\n".join(render_line(entry.line(i), actions) for i, entry in enumerate(history, start=1))


def rollout(
    planner: Planner,
    task: str,
    history: Sequence[ExecutedStep],
    feedback: Sequence[Feedback],
    max_steps: int,
    stage: str | None = None,
) -> list[Step]:
    """The rest of the plan: ask for next steps, assuming each planned one succeeds, until done.

    ``stage`` says what the plan is for in messages ("the first plan", "a replan"; by default
    the first plan when there is no history and no feedback, else a replan). Whatever the
    planner raises becomes a ``PlannerError`` naming the planner and the stage: its own
    ``PlannerError``, a ``PlanParseError``, any other exception, and ``SystemExit`` (a plug-in
    must not end the process). ``KeyboardInterrupt`` is not caught: the user stops the run,
    and the runner records the episode as interrupted. Raises ``PlannerError`` too when the
    planner returns something other than a step or ``None``, or does not say done within
    ``max_steps``.
    """
    if stage is None:
        stage = "a replan" if history or feedback else "the first plan"
    name = planner_name(planner)
    planned: list[ExecutedStep] = list(history)
    steps: list[Step] = []
    for _ in range(max_steps):
        where = f"planner {name} failed at {stage} (step {len(planned) + 1})"
        try:
            step = planner.next_step(task, tuple(planned), tuple(feedback))
        except PlanParseError as error:
            raise PlannerError(f"{where}: it proposed an unparseable step: {error}") from error
        except PlannerError as error:
            raise PlannerError(f"{where}: {error}") from error
        except SystemExit as error:
            raise PlannerError(f"{where}: it called sys.exit({error.code!r})") from error
        except Exception as error:  # a plug-in's bug or a library's error, as a clear outcome
            raise PlannerError(f"{where}: {type(error).__name__}: {error}") from error
        if step is None:
            return steps
        if not isinstance(step, Step):
            raise PlannerError(f"{where}: it returned {_short(repr(step))}; expected a Step or None")
        steps.append(step)
        planned.append(ExecutedStep(step, "planned"))
    raise PlannerError(f"planner {name} did not finish {stage} within {max_steps} steps")


def planner_name(planner: object) -> str:
    """How messages name a planner: its class."""
    return type(planner).__name__


def _short(text: str, limit: int = 200) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


class ScriptedPlanner:
    """A planner that follows a fixed script, for tests and demos.

    The next step is ``script[k]`` where ``k`` counts the history's succeeded and planned steps,
    so after an abort the interrupted step is proposed again. ``recoveries`` maps a feedback text
    to steps inserted the first time that feedback arrives. Every call is kept in ``calls``.
    """

    def __init__(
        self,
        script: Sequence[Step] | str,
        recoveries: dict[str, Sequence[Step]] | None = None,
        actions: Sequence[ActionTemplate] = STANDARD_ACTIONS,
    ) -> None:
        if isinstance(script, str):
            script = [line.step for line in parse_plan(script, actions) if line.step is not None]
        self.script = list(script)
        self.recoveries = {k: list(v) for k, v in (recoveries or {}).items()}
        self.calls: list[tuple[str, tuple[ExecutedStep, ...], tuple[Feedback, ...]]] = []

    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        self.calls.append((task, tuple(history), tuple(feedback)))
        for item in feedback:
            if item.text in self.recoveries:
                self.script[self._done(history) : self._done(history)] = self.recoveries.pop(item.text)
        done = self._done(history)
        return self.script[done] if done < len(self.script) else None

    @staticmethod
    def _done(history: Sequence[ExecutedStep]) -> int:
        return sum(1 for entry in history if entry.outcome in ("succeeded", "planned"))

    def __repr__(self) -> str:
        return f"ScriptedPlanner({len(self.script)} steps, {len(self.calls)} calls)"

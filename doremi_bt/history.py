"""What the planner is told has happened: the executed steps with their outcomes and feedback, and
the violations not yet reported. It is kept by observing the episode's event stream
(``skill_started``, ``skill_ended``, ``violation``), so leaves only emit events."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from doremi_bt.plan import Feedback, Step
from doremi_bt.planner import ExecutedStep, Outcome


@dataclass(frozen=True)
class Violation:
    """A constraint the detector found violated: what, when (sim s) and during which step."""

    constraint: str
    t_s: float
    step: str


class History:
    """The executed steps (``history[i]`` is an ``ExecutedStep``) and the violations seen."""

    def __init__(self) -> None:
        self.steps: list[ExecutedStep] = []
        self.labels: list[str] = []  # the step label of each entry of ``steps``
        self.messages: list[str] = []  # what each entry's skill said when it failed
        self.violations: list[Violation] = []
        self.last_message = ""  # what the last skill that ended said (a failure's cause)
        self._planned: dict[str, Step] = {}
        self._reported = 0  # violations already given to the planner
        self._latest: dict[str, bool] = {}  # last verdicts on the violated steps' other constraints

    # -- what the episode tells it ------------------------------------------------------------
    def expect(self, steps_by_label: Mapping[str, Step]) -> None:
        """The steps a new plan may start, by step label (labels are how skill events name them)."""
        self._planned.update(steps_by_label)

    def observe(self, event: Mapping[str, Any]) -> None:
        kind = event["kind"]
        if kind == "skill_started":
            label = str(event["step"])
            # A leaf the episode did not compile (a bare subtree, a custom strategy's own leaf) is
            # known by its skill and arguments only.
            step = self._planned.get(label) or Step(str(event["skill"]), tuple(event.get("args", ())))
            self.steps.append(ExecutedStep(step, "running"))
            self.labels.append(label)
            self.messages.append("")
        elif kind == "skill_ended":
            outcome = event["outcome"]
            self.last_message = str(event.get("message", ""))
            self._set_outcome(str(event["step"]), outcome, self.last_message if outcome == "failed" else "")
        elif kind == "violation":
            self.violations.append(
                Violation(str(event["constraint"]), float(event["t_s"]), str(event["step"]))
            )
            self._latest.update(event.get("latest", {}))

    def attach_feedback(self, feedback: tuple[Feedback, ...]) -> None:
        """Put a replan's feedback on the step it is about, and mark the violations reported. A
        step that reported success but whose constraint was then found violated (its final check)
        counts as failed."""
        fresh = {v.step for v in self.unreported_violations()}
        self._reported = len(self.violations)
        self._latest = {}
        if not feedback or not self.steps:
            return
        last = self.steps[-1]
        violated = last.outcome == "succeeded" and self.labels[-1] in fresh
        outcome: Outcome = "failed" if violated else last.outcome
        self.steps[-1] = ExecutedStep(last.step, outcome, last.feedback + feedback)

    # -- what leaves read ---------------------------------------------------------------------
    def unreported_violations(self) -> list[Violation]:
        return self.violations[self._reported :]

    @property
    def latest_verdicts(self) -> dict[str, bool]:
        """What the detector last said of the other constraints of the steps that were violated."""
        return dict(self._latest)

    @property
    def last(self) -> ExecutedStep | None:
        return self.steps[-1] if self.steps else None

    @property
    def last_label(self) -> str | None:
        return self.labels[-1] if self.labels else None

    def lines(self) -> list[str]:
        """One per executed step: "(1) Pick the red block: succeeded"; a failure says why:
        "(3) Place the red block on the brown block: failed (nothing is held; ...)"."""
        return [
            f"{label}: {entry.outcome}" + (f" ({message})" if message else "")
            for label, entry, message in zip(self.labels, self.steps, self.messages, strict=True)
        ]

    def __getitem__(self, index: int) -> ExecutedStep:
        return self.steps[index]

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[ExecutedStep]:
        return iter(self.steps)

    def __bool__(self) -> bool:
        return bool(self.steps)

    def __repr__(self) -> str:
        return f"History({len(self.steps)} steps, {len(self.violations)} violations)"

    def _set_outcome(self, label: str, outcome: Outcome, message: str) -> None:
        for i in range(len(self.steps) - 1, -1, -1):
            if self.labels[i] == label and self.steps[i].outcome == "running":
                self.steps[i] = dataclasses.replace(self.steps[i], outcome=outcome)
                self.messages[i] = message
                return

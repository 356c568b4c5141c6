"""The run context: the narrow face of a running episode that a tree's nodes see.

Nodes receive it in ``setup(context=...)``. Through it they ask a detector, emit events, request
a replan and read the history; they never see the ``Episode`` that implements it, so a test can
hand a tree any object with these members.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

from doremi_bt.detector import Verdict
from doremi_bt.errors import DoremiError
from doremi_bt.history import History
from doremi_bt.plan import Constraint, Feedback

SOURCES = ("detector", "oracle")


def query_event(
    source: str,
    purpose: str,
    constraints: Sequence[Constraint],
    verdicts: Sequence[Verdict],
    latency_s: float = 0.0,
    now_s: float = 0.0,
) -> dict[str, Any]:
    """The fields of the ``detector_query`` event a context emits for one detector call; the
    event's time is the frame's, and a lagged detector's answers arrive at ``arrives_s``."""
    pairs = list(zip(constraints, verdicts, strict=True))
    fields: dict[str, Any] = {
        "source": source,
        "step": purpose,
        "answers": {c.text: str(v) for c, v in pairs},
        "satisfied": {c.text: v.satisfied for c, v in pairs},
    }
    if latency_s > 0:
        fields["arrives_s"] = round(now_s + latency_s, 6)
    return fields


class ReplanRefused(DoremiError):
    """The episode will not replan (its replanning budget is spent); the message says why."""


@runtime_checkable
class RunContext(Protocol):
    @property
    def now_s(self) -> float:
        """[s] sim time of the tick being run."""
        ...

    @property
    def history(self) -> History:
        """The executed steps and the violations seen so far (read only)."""
        ...

    def has_source(self, source: str) -> bool:
        """Whether ``source`` ("detector" or "oracle") can be asked."""
        ...

    def ask(
        self, constraints: Sequence[Constraint], source: str = "detector", purpose: str = "(scene)"
    ) -> list[Verdict]:
        """One call of the detector (or the oracle) on the world as it is now, logged as a
        ``detector_query`` event; ``purpose`` names what asked (a step label)."""
        ...

    def confirmations(self, source: str = "detector", constraint: Constraint | None = None) -> int:
        """Consecutive "No" answers that source asks for before a violation counts (of
        ``constraint``, where the source asks differently per constraint)."""
        ...

    def latency_s(self, source: str = "detector") -> float:
        """[s] of sim time before that source's answers about a frame arrive (0: within the tick)."""
        ...

    def scene_constraints(self) -> Sequence[Constraint]:
        """The sentences a scene description states of this world (empty: it describes none)."""
        ...

    def emit(self, kind: str, **fields: Any) -> None:
        """Log an event at the current sim time: ``skill_started``, ``skill_ended``, ``violation``, ..."""
        ...

    def request_replan(
        self,
        feedback: Sequence[Feedback],
        reason: str,
        recovery: bool = True,
        not_before_s: float | None = None,
    ) -> int:
        """Regenerate the plan from the history and ``feedback``; it is swapped in after this tick.
        Returns the replan's number; raises ``ReplanRefused`` when the budget is spent
        (``recovery`` replans count against it, routine ones do not). With ``not_before_s`` later
        than now, the plan's first node waits until then (lagged answers in the feedback)."""
        ...


class ArrivalClock:
    """A run context that notes when the answers asked through it arrive: the latest
    ``now + latency_s(source)`` over its ``ask`` calls (``now`` when none was asked).

    A one-shot node decides on its first tick through one of these, and acts on the decision
    only once ``arrives_s`` has come, as it would with a detector that answers late.
    """

    def __init__(self, context: RunContext) -> None:
        self.context = context
        self.arrives_s = context.now_s

    @property
    def now_s(self) -> float:
        return self.context.now_s

    @property
    def history(self) -> History:
        return self.context.history

    def has_source(self, source: str) -> bool:
        return self.context.has_source(source)

    def ask(
        self, constraints: Sequence[Constraint], source: str = "detector", purpose: str = "(scene)"
    ) -> list[Verdict]:
        verdicts = self.context.ask(constraints, source, purpose)
        if constraints:
            self.arrives_s = max(self.arrives_s, self.context.now_s + self.context.latency_s(source))
        return verdicts

    def confirmations(self, source: str = "detector", constraint: Constraint | None = None) -> int:
        return self.context.confirmations(source, constraint)

    def latency_s(self, source: str = "detector") -> float:
        return self.context.latency_s(source)

    def scene_constraints(self) -> Sequence[Constraint]:
        return self.context.scene_constraints()

    def emit(self, kind: str, **fields: Any) -> None:
        self.context.emit(kind, **fields)

    def request_replan(
        self,
        feedback: Sequence[Feedback],
        reason: str,
        recovery: bool = True,
        not_before_s: float | None = None,
    ) -> int:
        return self.context.request_replan(feedback, reason, recovery, not_before_s)

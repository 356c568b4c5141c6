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
    source: str, purpose: str, constraints: Sequence[Constraint], verdicts: Sequence[Verdict]
) -> dict[str, Any]:
    """The fields of the ``detector_query`` event a context emits for one detector call."""
    pairs = list(zip(constraints, verdicts, strict=True))
    return {
        "source": source,
        "step": purpose,
        "answers": {c.text: str(v) for c, v in pairs},
        "satisfied": {c.text: v.satisfied for c, v in pairs},
    }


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

    def confirmations(self, source: str = "detector") -> int:
        """Consecutive "No" answers that source asks for before a violation counts."""
        ...

    def scene_constraints(self) -> Sequence[Constraint]:
        """The sentences a scene description states of this world (empty: it describes none)."""
        ...

    def emit(self, kind: str, **fields: Any) -> None:
        """Log an event at the current sim time: ``skill_started``, ``skill_ended``, ``violation``, ..."""
        ...

    def request_replan(self, feedback: Sequence[Feedback], reason: str, recovery: bool = True) -> int:
        """Regenerate the plan from the history and ``feedback``; it is swapped in after this tick.
        Returns the replan's number; raises ``ReplanRefused`` when the budget is spent
        (``recovery`` replans count against it, routine ones do not)."""
        ...

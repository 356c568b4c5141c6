"""A one-shot success check: ask the detector, once, whether a finished step's constraints hold.
With a lagged detector it stays RUNNING until the answers about that frame arrive."""

from __future__ import annotations

from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S
from doremi_bt.context import ArrivalClock
from doremi_bt.plan import Constraint
from doremi_bt.replan import ContextNode
from doremi_bt.skill import SkillLeaf, expected_after, taken_as_holding


class SuccessCheck(ContextNode):
    """SUCCESS when the detector judges every constraint satisfied, FAILURE otherwise."""

    def __init__(
        self,
        constraints: tuple[Constraint, ...],
        name: str,
        source: str = "detector",
        skill: SkillLeaf | None = None,
    ) -> None:
        super().__init__(name)
        self.constraints = constraints
        self.source = source
        self.skill = skill
        self._decided: tuple[float, Status, str] | None = None  # (answers arrive at, status, why)

    def initialise(self) -> None:
        self._decided = None

    def update(self) -> Status:
        context = self.run_context()
        if self._decided is None:
            self._decided = self._decide(ArrivalClock(context))
        arrives_s, status, message = self._decided
        if context.now_s < arrives_s - TIME_EPSILON_S:
            self.feedback_message = f"awaiting answers until {arrives_s:.2f} s"
            return Status.RUNNING
        self.feedback_message = message
        return status

    def _decide(self, context: ArrivalClock) -> tuple[float, Status, str]:
        constraints = expected_after(self.constraints, self.skill)
        verdicts = context.ask(constraints, self.source, self.name)
        failed = [
            c.text
            for c, v in zip(constraints, verdicts, strict=True)
            if not taken_as_holding(c, v, self.skill)
        ]
        if failed:
            return context.arrives_s, Status.FAILURE, "not satisfied: " + ", ".join(failed)
        return context.arrives_s, Status.SUCCESS, "satisfied"

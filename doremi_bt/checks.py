"""A one-shot success check: ask the detector, once, whether a finished step's constraints hold."""

from __future__ import annotations

from py_trees.common import Status

from doremi_bt.plan import Constraint
from doremi_bt.replan import ContextNode
from doremi_bt.skill import SkillLeaf, expected_after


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

    def update(self) -> Status:
        constraints = expected_after(self.constraints, self.skill)
        verdicts = self.run_context().ask(constraints, self.source, self.name)
        failed = [c.text for c, v in zip(constraints, verdicts, strict=True) if not v.satisfied]
        if failed:
            self.feedback_message = "not satisfied: " + ", ".join(failed)
            return Status.FAILURE
        self.feedback_message = "satisfied"
        return Status.SUCCESS

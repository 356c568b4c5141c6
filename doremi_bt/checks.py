"""A one-shot success check: ask the detector, once, whether a step's constraints hold."""

from __future__ import annotations

from py_trees.common import Status

from doremi_bt.plan import Constraint
from doremi_bt.replan import EpisodeNode


class SuccessCheck(EpisodeNode):
    """SUCCESS when the detector judges every constraint satisfied, FAILURE otherwise."""

    def __init__(self, constraints: tuple[Constraint, ...], name: str, source: str = "detector") -> None:
        super().__init__(name)
        self.constraints = constraints
        self.source = source

    def update(self) -> Status:
        verdicts = self.running_episode().ask(self.constraints, self.source)
        failed = [c.text for c, v in zip(self.constraints, verdicts, strict=True) if not v.satisfied]
        if failed:
            self.feedback_message = "not satisfied: " + ", ".join(failed)
            return Status.FAILURE
        self.feedback_message = "satisfied"
        return Status.SUCCESS

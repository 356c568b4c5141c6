"""DoReMi: run each skill while a detector checks its constraints every Δt; a violated constraint
aborts the skill at once and the planner is asked again with the violation."""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.behaviour import Behaviour

from doremi_bt.errors import ConfigError
from doremi_bt.plan import Step
from doremi_bt.replan import Replan
from doremi_bt.strategy import Strategy, monitored_skill


class DoReMi(Strategy):
    name = "doremi"
    title = "DoReMi"

    def configure(self, confirmations: int = 1, **options: Any) -> None:
        """``confirmations``: consecutive "No" answers that make a violation (the paper: 1)."""
        super().configure(**options)
        if not (isinstance(confirmations, int) and confirmations >= 1):
            raise ConfigError(f"doremi confirmations must be an integer >= 1, got {confirmations!r}")
        self.confirmations = confirmations

    def step_node(self, step: Step, index: int) -> Behaviour:
        return monitored_skill(
            step, index, self.skills, self.detector_period_s, confirmations=self.confirmations
        )

    def root(self, plan: Behaviour) -> Behaviour:
        return py_trees.composites.Selector("DoReMi", memory=False, children=[plan, Replan()])

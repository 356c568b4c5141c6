"""DoReMi: run each skill while a detector checks its constraints every Δt; a violated constraint
aborts the skill at once and the planner is asked again with the violation."""

from __future__ import annotations

import py_trees
from py_trees.behaviour import Behaviour

from doremi_bt.plan import Step
from doremi_bt.replan import Replan
from doremi_bt.strategy import Strategy, monitored_skill


class DoReMi(Strategy):
    name = "doremi"
    title = "DoReMi"

    def step_node(self, step: Step, index: int) -> Behaviour:
        return monitored_skill(step, index, self.skills, self.detector_period_s)

    def root(self, plan: Behaviour) -> Behaviour:
        return py_trees.composites.Selector("DoReMi", memory=False, children=[plan, Replan()])

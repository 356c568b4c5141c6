"""SayCan: decompose the task into steps and run them in order, assuming every step succeeds."""

from __future__ import annotations

import py_trees
from py_trees.behaviour import Behaviour

from doremi_bt.plan import Step
from doremi_bt.strategy import Strategy, skill_leaf


class SayCan(Strategy):
    name = "saycan"
    title = "SayCan"

    def step_node(self, step: Step, index: int) -> Behaviour:
        leaf = skill_leaf(step, index, self.skills)
        return py_trees.decorators.FailureIsSuccess(name=f"Assume {leaf.step_label}", child=leaf)

    def root(self, plan: Behaviour) -> Behaviour:
        return py_trees.composites.Sequence("SayCan", memory=True, children=[plan])

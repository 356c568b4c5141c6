"""Inner Monologue: when each step finishes, the detector says whether it succeeded and describes
the scene, and the planner replans from that. IM-Oracle takes the same feedback from ground truth."""

from __future__ import annotations

from collections.abc import Sequence

import py_trees
from py_trees.behaviour import Behaviour

from doremi_bt.plan import Step
from doremi_bt.replan import Replan, ReplanAfterStep
from doremi_bt.strategy import Strategy, skill_leaf


class InnerMonologue(Strategy):
    name = "inner-monologue"
    title = "Inner Monologue"
    feedback_source = "detector"

    def plan_tree(self, steps: Sequence[Step], start_index: int = 1) -> Behaviour:
        children: list[Behaviour] = []
        for index, step in enumerate(steps, start=start_index):
            leaf = skill_leaf(step, index, self.skills)
            after = ReplanAfterStep(
                step.constraints, f"After {leaf.step_label}", self.feedback_source, skill=leaf
            )
            children += [leaf, after]
        return py_trees.composites.Sequence(name="Plan", memory=True, children=children)

    def step_node(self, step: Step, index: int) -> Behaviour:
        return self.plan_tree([step], index)

    def root(self, plan: Behaviour) -> Behaviour:
        return py_trees.composites.Selector(
            self.title, memory=False, children=[plan, Replan(source=self.feedback_source)]
        )


class InnerMonologueOracle(InnerMonologue):
    name = "im-oracle"
    title = "IM-Oracle"
    feedback_source = "oracle"

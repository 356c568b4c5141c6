"""Periodic replanning: whatever happens, replan every k seconds from a scene description."""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import ParallelPolicy

from doremi_bt.plan import Step
from doremi_bt.replan import Replan, ReplanTimer
from doremi_bt.strategy import Strategy, skill_leaf


class PeriodicReplan(Strategy):
    name = "periodic"
    title = "Periodic replan"

    def configure(self, period_s: float = 3.0, **options: Any) -> None:
        super().configure(**options)
        self.period_s = float(period_s)
        ReplanTimer(self.period_s)  # validates the period

    def step_node(self, step: Step, index: int) -> Behaviour:
        return skill_leaf(step, index, self.skills)

    def root(self, plan: Behaviour) -> Behaviour:
        # SuccessOnOne, not SuccessOnSelected: the plan child is swapped on every replan.
        running = py_trees.composites.Parallel(
            f"Run plan, replan every {self.period_s:g} s",
            policy=ParallelPolicy.SuccessOnOne(),
            children=[plan, ReplanTimer(self.period_s)],
        )
        return py_trees.composites.Selector(
            self.title, memory=False, children=[running, Replan(describe_scene=True)]
        )

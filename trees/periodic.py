"""Periodic replanning: whatever happens, replan every k seconds from a scene description."""

from __future__ import annotations

import math
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import ParallelPolicy

from doremi_bt.errors import ConfigError
from doremi_bt.plan import Step
from doremi_bt.replan import Replan, ReplanTimer
from doremi_bt.strategy import Strategy, skill_leaf


class PeriodicReplan(Strategy):
    name = "periodic"
    title = "Periodic replan"

    def configure(self, period_s: float = 3.0, **options: Any) -> None:
        super().configure(**options)
        if (
            isinstance(period_s, bool)
            or not isinstance(period_s, (int, float))
            or not (math.isfinite(period_s) and period_s > 0)
        ):
            raise ConfigError(
                f"periodic period_s={period_s!r}: the replan period must be a finite number of "
                f"seconds > 0, e.g. period_s=3"
            )
        self.period_s = float(period_s)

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

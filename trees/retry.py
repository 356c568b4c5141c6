"""CLIPort-style retry: decompose the task into steps and repeat each pick-and-place until the
success detector says it succeeded, a bounded number of times."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour

from doremi_bt.checks import SuccessCheck
from doremi_bt.errors import ConfigError
from doremi_bt.plan import Step
from doremi_bt.strategy import Strategy, skill_leaf, step_label


def retry_units(steps: Sequence[Step]) -> list[list[Step]]:
    """Group a pick with the place of the same object that follows it: CLIPort's one primitive."""
    units: list[list[Step]] = []
    for step in steps:
        previous = units[-1] if units else None
        if (
            previous is not None
            and len(previous) == 1
            and previous[0].skill == "pick"
            and step.skill == "place"
            and step.args[:1] == previous[0].args
        ):
            previous.append(step)
        else:
            units.append([step])
    return units


class Retry(Strategy):
    name = "retry"
    title = "CLIPort (retry)"

    def configure(self, max_attempts: int = 3, **options: Any) -> None:
        super().configure(**options)
        if not (isinstance(max_attempts, int) and max_attempts >= 1):
            raise ConfigError(f"retry max_attempts must be an integer >= 1, got {max_attempts!r}")
        self.max_attempts = max_attempts

    def plan_tree(self, steps: Sequence[Step], start_index: int = 1) -> Behaviour:
        children = []
        index = start_index
        for unit in retry_units(steps):
            leaves = [skill_leaf(step, index + i, self.skills) for i, step in enumerate(unit)]
            last_label = step_label(unit[-1], index + len(unit) - 1, self.skills)
            check = SuccessCheck(unit[-1].constraints, f"Succeeded {last_label}?", skill=leaves[-1])
            attempt = py_trees.composites.Sequence(
                f"Attempt {leaves[0].step_label}", memory=True, children=[*leaves, check]
            )
            children.append(
                py_trees.decorators.Retry(f"Retry x{self.max_attempts}", attempt, self.max_attempts)
            )
            index += len(unit)
        return py_trees.composites.Sequence(name="Plan", memory=True, children=children)

    def step_node(self, step: Step, index: int) -> Behaviour:
        return self.plan_tree([step], index).children[0]

    def root(self, plan: Behaviour) -> Behaviour:
        return py_trees.composites.Sequence("CLIPort retry", memory=True, children=[plan])

"""The episode's behaviour tree: a fixed root above a plan subtree that replanning swaps **between
ticks**, never during one (py_trees issue #421 shows what structural edits mid-tick break)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from doremi_bt.errors import DoremiError

STATUS_LETTER = {Status.RUNNING: "R", Status.SUCCESS: "S", Status.FAILURE: "F", Status.INVALID: "-"}

PlanChangeHandler = Callable[["EpisodeTree", str], None]


def setup_subtree(root: Behaviour, **kwargs: Any) -> None:
    """Call ``setup(**kwargs)`` on every node; unlike ``py_trees.trees.setup`` it installs no signal
    handler, so it works in worker threads and processes."""
    for node in root.iterate():
        node.setup(**kwargs)


def pre_order(root: Behaviour, depth: int = 0) -> list[tuple[int, Behaviour]]:
    """Every node under ``root`` with its depth, parents before children."""
    nodes = [(depth, root)]
    for child in root.children:
        nodes.extend(pre_order(child, depth + 1))
    return nodes


class EpisodeTree:
    """A ``py_trees.trees.BehaviourTree`` whose plan subtree can be replaced between ticks."""

    def __init__(self, root: Behaviour, plan: Behaviour) -> None:
        if plan not in root.iterate():
            raise DoremiError(f"plan subtree {plan.name!r} is not under root {root.name!r}")
        if plan is root:
            raise DoremiError("the plan subtree cannot be the root: keep a fixed root above it")
        self.tree = py_trees.trees.BehaviourTree(root)
        self.plan = plan
        self.pending: tuple[Behaviour, str] | None = None
        self.setup_kwargs: dict[str, Any] = {}
        self.plan_changed: list[PlanChangeHandler] = []

    @property
    def root(self) -> Behaviour:
        return self.tree.root

    @property
    def count(self) -> int:
        return int(self.tree.count)

    def setup(self, **kwargs: Any) -> None:
        self.setup_kwargs = kwargs
        setup_subtree(self.root, **kwargs)

    def request_plan(self, plan: Behaviour, reason: str) -> None:
        """Schedule ``plan`` to replace the current plan subtree once this tick is over."""
        self.pending = (plan, reason)

    def tick(self) -> None:
        tree = self.tree
        if tree.visitors or tree.pre_tick_handlers or tree.post_tick_handlers:
            tree.tick()
        else:  # py_trees' tick walks the whole tree once more for visitors even when it has none
            for _ in tree.root.tick():
                pass
            tree.count += 1
        if self.pending is not None:
            self._swap(*self.pending)

    def _swap(self, plan: Behaviour, reason: str) -> None:
        self.pending = None
        for handler in self.plan_changed:
            handler(self, f"before-{reason}")
        setup_subtree(plan, **self.setup_kwargs)
        if not self.tree.replace_subtree(self.plan.id, plan):
            raise DoremiError(f"plan subtree {self.plan.name!r} is no longer in the tree")
        self.plan = plan
        for handler in self.plan_changed:
            handler(self, reason)

    def __repr__(self) -> str:
        return f"EpisodeTree(root={self.root.name!r}, plan={self.plan.name!r}, ticks={self.count})"

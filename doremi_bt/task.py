"""Tasks: an instruction, the world it runs in, its skills, its goal check and its ground truth."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from doremi_bt import defaults
from doremi_bt.detector import Detector
from doremi_bt.planner import Planner
from doremi_bt.rule_planner import RulePlanner
from doremi_bt.skill import SkillRegistry
from doremi_bt.world import World


class Task:
    """Base of every task. Subclasses validate their options in ``__init__`` and build the world."""

    name: ClassVar[str] = ""
    time_limit_s: float = defaults.TIME_LIMIT_S
    # [s] how long the goal must go on holding after the plan ends (0: reaching it is an event)
    settle_s: float = defaults.SETTLE_S
    skills: SkillRegistry
    instruction: str

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> World:
        """A world reset with ``rng``, the episode's world stream (its only source of randomness)."""
        raise NotImplementedError

    def goal_reached(self, world: Any) -> bool:
        raise NotImplementedError

    def oracle(self, world: Any) -> Detector:
        """The ground-truth detector of this task's world (exact: it draws nothing)."""
        raise NotImplementedError

    def planner(self) -> Planner:
        """The offline default planner."""
        return RulePlanner()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.instruction!r})"

"""Tasks: an instruction, the world it runs in, its skills, its goal check and its ground truth."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from doremi_bt.detector import Detector
from doremi_bt.planner import Planner
from doremi_bt.rule_planner import RulePlanner
from doremi_bt.skill import SkillRegistry


class Task:
    """Base of every task. Subclasses validate their options in ``__init__`` and build the world."""

    name: ClassVar[str] = ""
    time_limit_s: float = 20.0
    skills: SkillRegistry
    instruction: str

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> Any:
        """A world reset with ``rng``, the episode's only source of randomness."""
        raise NotImplementedError

    def goal_reached(self, world: Any) -> bool:
        raise NotImplementedError

    def oracle(self, world: Any, rng: np.random.Generator) -> Detector:
        """The ground-truth detector of this task's world."""
        raise NotImplementedError

    def planner(self) -> Planner:
        """The offline default planner."""
        return RulePlanner()

    def close(self, world: Any) -> None:
        close = getattr(world, "close", None)
        if close is not None:
            close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.instruction!r})"

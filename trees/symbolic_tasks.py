"""Tasks on the symbolic tabletop: the paper's stack-in-order and pick-and-place without physics."""

from __future__ import annotations

from typing import Any

import numpy as np

from doremi_bt.detector import Detector
from doremi_bt.errors import ConfigError
from doremi_bt.facts import Fact
from doremi_bt.symbolic import SYMBOLIC_SKILLS, SymbolicOracle, SymbolicWorld, stacked_in_order
from doremi_bt.task import Task

COLOURS = ("brown", "red", "green", "blue", "yellow")
RECEPTACLES = ("fixture", "table")  # places that only receive blocks
PICK_PLACE_BLOCKS = ("red block", "brown block")


def _probability(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ConfigError(f"{name} must be in [0, 1], got {value!r}")
    return float(value)


class SymbolicStack(Task):
    """Stack blocks in the order of brown, red, and green — held blocks drop, places slip."""

    name = "symbolic-stack"
    skills = SYMBOLIC_SKILLS

    def __init__(self, blocks: int = 3, drop_prob_per_s: float = 0.1, slip_prob: float = 0.2) -> None:
        if not (isinstance(blocks, int) and not isinstance(blocks, bool) and 2 <= blocks <= len(COLOURS)):
            raise ConfigError(f"blocks must be an integer in [2, {len(COLOURS)}], got {blocks!r}")
        self.order = tuple(f"{c} block" for c in COLOURS[:blocks])
        self.drop_prob_per_s = _probability("drop_prob_per_s", drop_prob_per_s)
        self.slip_prob = _probability("slip_prob", slip_prob)
        names = [c for c in COLOURS[:blocks]]
        self.instruction = f"Stack blocks in the order of {', '.join(names[:-1])}, and {names[-1]}"

    @property
    def objects(self) -> tuple[str, ...]:
        """The blocks in the scene, for planners that enumerate steps."""
        return self.order

    @property
    def receptacles(self) -> tuple[str, ...]:
        return RECEPTACLES

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> SymbolicWorld:
        world = SymbolicWorld(
            colors=COLOURS[: len(self.order)], slip_prob=self.slip_prob, drop_prob_per_s=self.drop_prob_per_s
        )
        world.reset(rng)
        return world

    def goal_reached(self, world: Any) -> bool:
        return stacked_in_order(world, self.order)

    def goal_shortfall(self, world: Any) -> list[str]:
        state = world.observe()
        pairs = zip(self.order, self.order[1:], strict=False)
        missing = [Fact("on", (top, below), True) for below, top in pairs if not state.on(top, below)]
        held = [Fact("holding", (state.held,))] if state.held is not None else []
        return [fact.sentence() for fact in (*held, *missing)]

    def oracle(self, world: Any) -> Detector:
        return SymbolicOracle()


class SymbolicPickPlace(Task):
    """Put the red block in the fixture — it may drop on the way."""

    name = "symbolic-pick-place"
    skills = SYMBOLIC_SKILLS
    instruction = "Put the red block in the fixture"

    def __init__(self, drop_prob_per_s: float = 0.2) -> None:
        self.drop_prob_per_s = _probability("drop_prob_per_s", drop_prob_per_s)

    @property
    def objects(self) -> tuple[str, ...]:
        """The blocks in the scene, for planners that enumerate steps."""
        return PICK_PLACE_BLOCKS

    @property
    def receptacles(self) -> tuple[str, ...]:
        return RECEPTACLES

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> SymbolicWorld:
        world = SymbolicWorld(colors=("red", "brown"), drop_prob_per_s=self.drop_prob_per_s)
        world.reset(rng)
        return world

    def goal_reached(self, world: Any) -> bool:
        return bool(world.observe().on("red block", "fixture"))

    def goal_shortfall(self, world: Any) -> list[str]:
        return [] if self.goal_reached(world) else [Fact("in", ("red block", "fixture"), True).sentence()]

    def oracle(self, world: Any) -> Detector:
        return SymbolicOracle()

"""The arm world's ground-truth detector: constraint sentences judged on the simulated state."""

from __future__ import annotations

from typing import Any

from doremi_bt.detector import FactOracle
from doremi_bt.errors import DetectorError
from doremi_bt.facts import Fact
from robots import predicates
from robots.arm_world import ArmObservation, ArmWorld
from robots.motions import TABLE, TABLE_TOP_Z_M


def on_table(world: ArmWorld, block: str) -> bool:
    """``block`` rests on the table top (not held, not on anything)."""
    world.check_name(block)
    return (
        world.held_object() != block and abs(world.bottom_z(block) - TABLE_TOP_Z_M) <= predicates.ON_Z_TOL_M
    )


def evaluate(world: ArmWorld, fact: Fact) -> bool:
    """Truth of ``fact`` in ``world``; names outside the world raise ``UnknownNameError``."""
    if fact.predicate == "holding":
        value = predicates.holding(world, fact.args[0])
    elif fact.predicate in ("on", "in"):
        block, below = fact.args
        value = on_table(world, block) if below == TABLE else predicates.on(world, block, below)
    else:
        raise DetectorError(
            f"the arm oracle cannot judge {fact.predicate!r} facts; it judges holding, on and in"
        )
    return value != fact.negated


class ArmOracle(FactOracle):
    """Answers "The robot is holding red block", "The red block is on the brown block", "The red
    block is in the fixture" from the simulator. A sentence it cannot read is an error, not a Yes."""

    def state_of(self, observation: Any) -> ArmWorld:
        world = observation.world if isinstance(observation, ArmObservation) else observation
        if not isinstance(world, ArmWorld):
            raise DetectorError(
                f"ArmOracle needs an ArmObservation or ArmWorld, got {type(observation).__name__}"
            )
        return world

    def judge(self, state: Any, fact: Fact) -> bool:
        return evaluate(state, fact)

"""The humanoid world's ground-truth detector: constraint sentences judged on the simulated state."""

from __future__ import annotations

from typing import Any

from doremi_bt.detector import FactOracle
from doremi_bt.errors import DetectorError
from doremi_bt.facts import Fact
from robots import humanoid_predicates as predicates
from robots.humanoid_world import HumanoidObservation, HumanoidWorld

JUDGED = ("holding", "on", "in", "at", "path_clear", "standing", "on (obstacle, left | right)")
SIDES = ("left", "right")


def evaluate(world: HumanoidWorld, fact: Fact) -> bool:
    """Truth of ``fact`` in ``world``; names outside the world raise ``UnknownNameError``."""
    if fact.predicate == "holding":
        value = predicates.holding(world, fact.args[0])
    elif fact.predicate == "on" and fact.args[0] == "obstacle" and fact.args[1] in SIDES:
        value = predicates.obstacle_side(world) == fact.args[1]  # "The obstacle is on the left"
    elif fact.predicate in ("on", "in"):
        value = predicates.on(world, *fact.args)
    elif fact.predicate == "at":
        value = predicates.at_place(world, fact.args[0])
    elif fact.predicate == "path_clear":
        value = predicates.path_clear(world)
    elif fact.predicate == "standing":
        value = predicates.standing(world)
    else:
        raise DetectorError(
            f"the humanoid oracle cannot judge {fact.predicate!r} facts; it judges {', '.join(JUDGED)}"
        )
    return value != fact.negated


class HumanoidOracle(FactOracle):
    """Answers "The robot is holding the box", "The box is on the gray table", "The robot is at
    the shelf", "There is no obstacle in front", "The obstacle is on the left" (the side of the
    heading the obstacle in front is on) and "The robot is standing" from the simulator. A
    sentence it cannot read is an error, not a Yes."""

    def state_of(self, observation: Any) -> HumanoidWorld:
        world = observation.world if isinstance(observation, HumanoidObservation) else observation
        if not isinstance(world, HumanoidWorld):
            raise DetectorError(
                "HumanoidOracle needs a HumanoidObservation or HumanoidWorld, "
                f"got {type(observation).__name__}"
            )
        return world

    def judge(self, state: Any, fact: Fact) -> bool:
        return evaluate(state, fact)

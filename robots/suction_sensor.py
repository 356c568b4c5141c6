"""The suction cup's sensor as a detector: it answers "The robot is holding X" and nothing else.

``--detector holding=suction,*=vlm`` trusts the cup for holding and the VLM for the rest
(``doremi_bt.fused_detector``). The answer is the simulated cup's state (``world.held_object()``,
which block the cup's constraint holds), read at the frame the detector is asked about. Any
other constraint is a ``DetectorError``: route it elsewhere. Off unless a detector spec names it.
"""

from __future__ import annotations

from typing import Any

from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.facts import Fact
from robots import predicates
from robots.arm_world import ArmWorld
from robots.oracle import ArmOracle


class SuctionSensor(ArmOracle):
    """Answers "The robot is holding red block" (and its negation) from the suction cup's state;
    it reads the arm world as the oracle does (``ArmOracle.state_of``), and judges only holding."""

    def judge(self, state: Any, fact: Fact) -> bool:
        if fact.predicate != "holding":
            raise DetectorError(
                f"the suction sensor answers only 'The robot is holding X', not a {fact.predicate!r} fact; "
                f"route the rest elsewhere, e.g. --detector 'holding=suction,*=oracle'"
            )
        return predicates.holding(state, fact.args[0]) != fact.negated


def make_suction_detector(
    argument: str, task: Any = None, world: Any = None, rng: Any = None
) -> SuctionSensor:
    """The ``suction`` detector (``--detector holding=suction,*=vlm``); it takes no argument."""
    if argument:
        raise ConfigError(f"detector 'suction' takes no argument, got 'suction:{argument}'")
    if world is not None and not isinstance(world, ArmWorld):
        raise ConfigError(
            f"detector 'suction' reads the arm's suction cup; {type(world).__name__} has none "
            f"(accepted: the arm tasks: stack, pick-place)"
        )
    return SuctionSensor()

"""Scripted knocks on the arm world's blocks: which block a knock hits when it fires, why it
cannot happen (recorded as skipped), and the push or topple itself."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from doremi_bt.world import Disturbance
from robots.arm_config import BLOCK_HALF_M, PUSH_SPEED_M_S, STACK_XY_TOL_M, TOPPLE_SPEED_M_S


class ArmWorld(Protocol):
    """What a knock needs of the arm world (``robots.arm_world.ArmWorld`` hands itself in)."""

    def block_names(self) -> tuple[str, ...]: ...
    def held_object(self) -> str | None: ...
    def off_table(self, name: str) -> str: ...
    def object_position(self, name: str) -> np.ndarray: ...
    def top_z(self, name: str) -> float: ...
    def set_object_velocity(
        self, name: str, linear_m_s: np.ndarray, angular_rad_s: np.ndarray | None = None
    ) -> None: ...
    def record_disturbance(self, kind: str, obj: str, description: str, skipped: str = "") -> None: ...


@dataclass(frozen=True)
class Knock:
    at_s: float
    obj: str | None  # None: the world picks the top of the tallest tower when the knock fires
    kind: str

    def pending(self) -> Disturbance:
        what = self.obj or "the top block of the tallest tower (chosen when it fires)"
        return Disturbance(self.at_s, self.kind, self.obj or "", f"{self.kind} of {what} scheduled")


def unknockable(world: ArmWorld, obj: str) -> str:
    """Why ``obj`` cannot be knocked now ("" when it can)."""
    return f"{obj} is held" if obj == world.held_object() else world.off_table(obj)


def tower_of(world: ArmWorld, obj: str) -> list[str]:
    """``obj`` and the blocks (not held, on the table) stacked in its column, bottom first."""
    xy = world.object_position(obj)[:2]
    members = [
        b
        for b in world.block_names()
        if b == obj
        or (not unknockable(world, b) and np.linalg.norm(world.object_position(b)[:2] - xy) < STACK_XY_TOL_M)
    ]
    return sorted(members, key=lambda b: world.object_position(b)[2])


def knock_target(world: ArmWorld, knock: Knock) -> tuple[str, str]:
    """The block the knock hits and, when it cannot happen, why not."""
    if knock.obj is not None:
        why = unknockable(world, knock.obj)
        if not why and knock.kind == "topple" and len(tower_of(world, knock.obj)) == 1:
            why = f"{knock.obj} stands alone: nothing to topple"
        return knock.obj, why
    free = [b for b in world.block_names() if not unknockable(world, b)]
    if not free:
        return "", "no block to knock: " + "; ".join(unknockable(world, b) for b in world.block_names())
    tallest = max((tower_of(world, b) for b in free), key=lambda t: (len(t), world.top_z(t[-1])))
    if knock.kind == "topple" and len(tallest) == 1:
        return "", "no tower to topple: every block on the table stands alone"
    return tallest[-1], ""


def fire_knock(world: ArmWorld, knock: Knock, rng: np.random.Generator) -> None:
    """Push the target sideways, or tip its whole tower over; record what happened or why not."""
    angle = rng.uniform(0.0, 2 * np.pi)  # drawn even when skipped: later knocks keep their draws
    direction = np.array([np.cos(angle), np.sin(angle), 0.0])
    obj, why = knock_target(world, knock)
    if why:
        world.record_disturbance(knock.kind, obj, f"{knock.kind} of {obj or 'a block'} skipped", why)
        return
    if knock.kind == "push":
        world.set_object_velocity(obj, PUSH_SPEED_M_S * direction)
        world.record_disturbance(
            "push", obj, f"{obj} pushed at {PUSH_SPEED_M_S:.1f} m/s towards {np.degrees(angle):.0f} deg"
        )
        return
    tower = tower_of(world, obj)
    base_z = min(world.object_position(b)[2] for b in tower)
    spin = np.cross([0.0, 0.0, 1.0], direction) * 8.0  # [rad/s] tip the blocks over
    for block in tower:
        level = round((world.object_position(block)[2] - base_z) / (2 * BLOCK_HALF_M))
        world.set_object_velocity(block, TOPPLE_SPEED_M_S * (1 + level) * direction, spin)
    world.record_disturbance("topple", obj, f"tower {tower} toppled towards {np.degrees(angle):.0f} deg")

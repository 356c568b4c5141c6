"""Ground-truth predicates read from the simulated state of an :class:`~robots.arm_world.ArmWorld`.

These are what the oracle detector answers with; a VLM answers the same questions from the image.
"""

from __future__ import annotations

import math

from robots.arm_world import BLOCK_HALF_M, FIXTURE_HALF_M, FIXTURE_NAME, FIXTURE_TOP_Z_M, ArmWorld

__all__ = ["FIXTURE_EDGE_TOL_M", "ON_XY_TOL_M", "ON_Z_TOL_M", "holding", "in_fixture", "on"]

ON_XY_TOL_M = 0.025  # [m] a's centre within this of b's centre in xy (~ half a block width + 5 mm)
ON_Z_TOL_M = 0.008  # [m] |a's bottom - b's top| at most this: resting contact, not hovering
FIXTURE_EDGE_TOL_M = 0.0  # [m] a's centre may be this far outside the fixture plate's edge


def holding(world: ArmWorld, x: str) -> bool:
    """``x`` is attached to the suction cup."""
    return world.held_object() == world.check_name(x)


def in_fixture(world: ArmWorld, a: str) -> bool:
    """Block ``a`` rests directly on the fixture plate (centre over the plate, not held)."""
    world.check_name(a)
    world.check_name(FIXTURE_NAME)
    if not world.is_block(a) or world.held_object() == a:
        return False
    (ax, ay, _), (fx, fy, _) = world.object_xyz(a), world.object_xyz(FIXTURE_NAME)
    if max(abs(ax - fx), abs(ay - fy)) > FIXTURE_HALF_M + FIXTURE_EDGE_TOL_M:
        return False
    return abs(world.bottom_z(a) - FIXTURE_TOP_Z_M) <= ON_Z_TOL_M


def on(world: ArmWorld, a: str, b: str) -> bool:
    """Block ``a`` rests on ``b`` (a block, or ``"fixture"``: then the same as :func:`in_fixture`)."""
    world.check_name(a)
    world.check_name(b)
    if b == FIXTURE_NAME:
        return in_fixture(world, a)
    if a == b or not world.is_block(a) or world.held_object() == a:
        return False
    # pybullet's floats, not arrays: the ground truth asks this every control step.
    ax, ay, az = world.object_xyz(a)
    bx, by, bz = world.object_xyz(b)
    if math.hypot(ax - bx, ay - by) > ON_XY_TOL_M:
        return False
    if az <= bz + BLOCK_HALF_M:  # a's centre must be above b's centre by more than half a block
        return False
    return abs(world.bottom_z(a) - world.top_z(b)) <= ON_Z_TOL_M

"""Ground-truth predicates read from the simulated state of a :class:`~robots.humanoid_world.HumanoidWorld`.

These are what the humanoid oracle answers with; a VLM answers the same questions from the head
camera image.
"""

from __future__ import annotations

import math

import numpy as np

from robots.humanoid_world import OBSTACLE_HALF_M, TABLE_HALF_M, ZONE_HALF_M, HumanoidWorld

__all__ = [
    "AT_PLACE_M",
    "FRONT_HALF_WIDTH_M",
    "FRONT_RANGE_M",
    "ON_Z_TOL_M",
    "at_place",
    "holding",
    "obstacle_in_front",
    "obstacle_side",
    "on",
    "path_clear",
    "standing",
]

AT_PLACE_M = 3.0  # [m] torso within this of a place's centre: at it (the gait circles ~2.5 m wide)
FRONT_RANGE_M = 4.0  # [m] how far ahead "in front" reaches (the head camera sees an obstacle at 3 m)
FRONT_HALF_WIDTH_M = 0.5  # [m] half width of the humanoid's corridor, shoulders plus margin
ON_Z_TOL_M = 0.03  # [m] |object bottom - receptacle top| at most this: resting on it


def holding(world: HumanoidWorld, obj: str) -> bool:
    """``obj`` is in the humanoid's hands."""
    return world.held_object() == world.check_object(obj)


def on(world: HumanoidWorld, obj: str, receptacle: str) -> bool:
    """``obj`` rests on the table top (or inside the floor zone) ``receptacle``, not held."""
    world.check_object(obj)
    place = world.check_place(receptacle)
    if world.held_object() == obj or place.kind == "line":
        return False
    centre = world.position_of(obj)
    half = TABLE_HALF_M if place.kind == "table" else ZONE_HALF_M
    if np.any(np.abs(centre[:2] - np.asarray(place.xy_m)) > half):
        return False
    bottom = centre[2] - world.object_half_extents(obj)[2]
    return bool(abs(bottom - place.top_z_m) <= ON_Z_TOL_M)


def at_place(world: HumanoidWorld, place_name: str) -> bool:
    """The humanoid is at the place: within :data:`AT_PLACE_M` of it, or past a finish line."""
    place = world.check_place(place_name)
    x, y, _ = world.torso_position()
    if place.kind == "line":
        return bool(x >= place.xy_m[0])
    return bool(math.hypot(x - place.xy_m[0], y - place.xy_m[1]) <= AT_PLACE_M)


def standing(world: HumanoidWorld) -> bool:
    """The humanoid is up: it has not fallen, or has got up again (see ``HumanoidWorld.fallen``)."""
    return not world.fallen


def obstacle_in_front(world: HumanoidWorld) -> str | None:
    """The nearest obstacle whose footprint enters the corridor ahead of the torso's heading."""
    nearest = _nearest_in_front(world)
    return nearest[1] if nearest is not None else None


def obstacle_side(world: HumanoidWorld) -> str | None:
    """ "left" or "right": the side of the heading line the centre of the obstacle in front is on
    (None when the path is clear). The free side to turn to is the other one."""
    nearest = _nearest_in_front(world)
    return None if nearest is None else ("left" if nearest[2] >= 0.0 else "right")


def _nearest_in_front(world: HumanoidWorld) -> tuple[float, str, float] | None:
    """(distance ahead, name, sideways offset of the centre, + left) of the obstacle in front."""
    x, y, _ = world.torso_position()
    yaw = world.yaw_rad()
    forward = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-forward[1], forward[0]])
    nearest: tuple[float, str, float] | None = None
    for name, centre, obstacle_yaw in world.obstacles():
        # The obstacle's footprint corners, in the humanoid's heading frame.
        c, s = math.cos(obstacle_yaw), math.sin(obstacle_yaw)
        corners = [
            centre + np.array([c * dx - s * dy, s * dx + c * dy])
            for dx in (-OBSTACLE_HALF_M[0], OBSTACLE_HALF_M[0])
            for dy in (-OBSTACLE_HALF_M[1], OBSTACLE_HALF_M[1])
        ]
        ahead = [float((corner - (x, y)) @ forward) for corner in corners]
        side = [float((corner - (x, y)) @ left) for corner in corners]
        if max(ahead) < 0.0 or min(ahead) > FRONT_RANGE_M:
            continue
        if min(side) > FRONT_HALF_WIDTH_M or max(side) < -FRONT_HALF_WIDTH_M:
            continue
        distance = max(0.0, min(ahead))
        if nearest is None or distance < nearest[0]:
            nearest = (distance, name, float((centre - (x, y)) @ left))
    return nearest


def path_clear(world: HumanoidWorld) -> bool:
    """No obstacle in front (see :func:`obstacle_in_front`)."""
    return obstacle_in_front(world) is None

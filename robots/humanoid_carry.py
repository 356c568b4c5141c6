"""The assistant primitive that carries the humanoid's objects, as the paper did in simulation.

A carried object follows a point in front of the chest kinematically (it does not load the gait),
collides with nothing while carried, and falls under physics when dropped; a put-down sets it on the
first free spot of a receptacle. The world decides when (and whether: pick failures, random drops).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pybullet as p

from robots.humanoid_config import (
    CARRY_OFFSET_M,
    DROP_SPEED_M_S,
    PLACE_SPACING_M,
    PLACE_SPOTS_M,
    ObjectSpec,
    PlaceSpec,
)

__all__ = ["CarriedObject", "CarryAssistant", "Torso"]


@dataclass(frozen=True)
class CarriedObject:
    """An object of the scene: its body and what it was built from."""

    body: int
    spec: ObjectSpec


@dataclass(frozen=True)
class Torso:
    """The humanoid's torso now: what a carried object follows."""

    position_m: np.ndarray  # [m] (x, y, z)
    yaw_rad: float
    velocity_m_s: np.ndarray  # [m/s] (x, y, z)


class CarryAssistant:
    """The objects of one scene and the one in the humanoid's hands (if any)."""

    def __init__(self, cid: int, robot: int, objects: Mapping[str, CarriedObject]) -> None:
        self._cid = cid
        self._robot = robot
        self._objects = objects
        self.held: str | None = None

    def lift(self, name: str, torso: Torso) -> None:
        """Take ``name`` into the hands: it stops colliding and follows the chest from now on."""
        self.held = name
        p.setCollisionFilterGroupMask(self._objects[name].body, -1, 0, 0, physicsClientId=self._cid)
        self.follow(torso)

    def follow(self, torso: Torso) -> None:
        """Move the carried object to its point in front of the chest, at the torso's velocity."""
        if self.held is None:
            return
        x, y, z = torso.position_m
        yaw = torso.yaw_rad
        dx, dy, dz = CARRY_OFFSET_M
        position = (
            x + dx * math.cos(yaw) - dy * math.sin(yaw),
            y + dx * math.sin(yaw) + dy * math.cos(yaw),
            z + dz,
        )
        orientation = p.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=self._cid)
        body = self._objects[self.held].body
        p.resetBasePositionAndOrientation(body, position, orientation, physicsClientId=self._cid)
        p.resetBaseVelocity(body, torso.velocity_m_s.tolist(), (0, 0, 0), physicsClientId=self._cid)

    def speed_of(self, name: str) -> float:
        """[m/s] the object's linear speed (a dropped one is still falling or sliding when > 0)."""
        velocity, _ = p.getBaseVelocity(self._objects[name].body, physicsClientId=self._cid)
        return float(np.linalg.norm(velocity))

    def set_down(self, place: PlaceSpec) -> str:
        """Set the carried object at rest on the first free spot of ``place``; returns its name."""
        assert self.held is not None
        name = self.held
        self._release(name)
        offset = self._free_spot(place, name)
        half_z = self._objects[name].spec.half_extents_m[2]
        position = (place.xy_m[0] + offset[0], place.xy_m[1] + offset[1], place.top_z_m + half_z + 0.002)
        body = self._objects[name].body
        p.resetBasePositionAndOrientation(body, position, (0, 0, 0, 1), physicsClientId=self._cid)
        p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=self._cid)
        return name

    def let_fall(self, torso: Torso) -> str | None:
        """Let go of the carried object, thrown sideways away from the legs; returns its name."""
        name = self.held
        if name is None:
            return None
        self._release(name)
        yaw = torso.yaw_rad
        sideways = DROP_SPEED_M_S * np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        velocity = (torso.velocity_m_s + sideways).tolist()
        p.resetBaseVelocity(self._objects[name].body, velocity, (0, 0, 0), physicsClientId=self._cid)
        return name

    def _release(self, name: str) -> None:
        """Collide with the world again, but never with the humanoid (it must not trip on it)."""
        cid, robot, body = self._cid, self._robot, self._objects[name].body
        p.setCollisionFilterGroupMask(body, -1, 1, -1, physicsClientId=cid)
        for link in range(-1, p.getNumJoints(robot, physicsClientId=cid)):
            p.setCollisionFilterPair(robot, body, link, -1, 0, physicsClientId=cid)
        self.held = None

    def _free_spot(self, place: PlaceSpec, placing: str) -> tuple[float, float]:
        """The first spot of a 3 × 3 grid on the receptacle that no other object occupies."""
        others = [
            np.array(p.getBasePositionAndOrientation(o.body, physicsClientId=self._cid)[0])[:2]
            for name, o in self._objects.items()
            if name != placing
        ]
        for dx, dy in PLACE_SPOTS_M:
            spot = np.array([place.xy_m[0] + dx, place.xy_m[1] + dy])
            if all(np.linalg.norm(spot - other) > PLACE_SPACING_M for other in others):
                return (dx, dy)
        return (0.0, 0.0)

"""Building one humanoid scene: the policy's physics settings, an endless ground, the humanoid
(``humanoid_symmetric.xml``) with its motors freed, the places, the objects, and obstacles.

Kept apart from :class:`~robots.humanoid_world.HumanoidWorld` so that its ``reset`` reads as a
short sequence; the calls run in the order they always did, so body ids and contacts are unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data  # type: ignore[import-untyped]

from doremi_bt.errors import WorldError
from robots.humanoid_config import (
    CAMERA_FOV_DEG,
    CAMERA_PITCH_DEG,
    CONTACT_ERP,
    CONTROL_DT_S,
    GRAVITY_M_S2,
    GROUND_FRICTION,
    GROUND_RESTITUTION,
    GROUND_RGBA,
    GROUND_VISUAL_HALF_M,
    OBSTACLE_HALF_M,
    OBSTACLE_RGBA,
    PHYSICS_SUBSTEPS,
    PLACE_LOOKS,
    PLACE_RGBA,
    SOLVER_ITERATIONS,
    TABLE_HALF_M,
    TABLE_HEIGHT_M,
    ZONE_HALF_M,
    ObjectSpec,
    PlaceSpec,
)
from robots.locomotion import ACTION_DIM, JOINT_NAMES
from robots.pybullet_world import CameraView

__all__ = [
    "HumanoidBody",
    "configure_physics",
    "head_camera_view",
    "load_humanoid",
    "make_ground",
    "make_object",
    "make_obstacle",
    "make_place",
]


@dataclass(frozen=True)
class HumanoidBody:
    """The loaded humanoid, as pybullet numbered it: what the policy drives and reads."""

    robot: int = -1
    joints: tuple[int, ...] = ()  # the policy's joints, in JOINT_NAMES order
    lower_rad: np.ndarray = field(default_factory=lambda: np.zeros(ACTION_DIM))  # joint limits
    upper_rad: np.ndarray = field(default_factory=lambda: np.zeros(ACTION_DIM))
    feet: tuple[int, ...] = ()  # right foot, left foot (links)
    start_position: tuple[float, ...] = (0.0, 0.0, 1.4)  # [m] the torso as the file places it
    start_orientation: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)


def configure_physics(cid: int) -> None:
    """The policy's training physics: one ``stepSimulation`` is a control period of 4 substeps."""
    p.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=cid)
    p.setDefaultContactERP(CONTACT_ERP, physicsClientId=cid)
    p.setPhysicsEngineParameter(
        fixedTimeStep=CONTROL_DT_S,
        numSolverIterations=SOLVER_ITERATIONS,
        numSubSteps=PHYSICS_SUBSTEPS,
        deterministicOverlappingPairs=1,
        physicsClientId=cid,
    )


def make_ground(cid: int) -> int:
    """An infinite plane: pybullet_data's plane.urdf ends 100 m out, where a runner falls off."""
    ground_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    ground_look = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=GROUND_VISUAL_HALF_M,
        rgbaColor=GROUND_RGBA,
        visualFramePosition=(0.0, 0.0, -GROUND_VISUAL_HALF_M[2]),
        physicsClientId=cid,
    )
    ground = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=ground_shape,
        baseVisualShapeIndex=ground_look,
        basePosition=(0.0, 0.0, 0.0),
        physicsClientId=cid,
    )
    p.changeDynamics(
        ground, -1, lateralFriction=GROUND_FRICTION, restitution=GROUND_RESTITUTION, physicsClientId=cid
    )
    return int(ground)


def load_humanoid(cid: int) -> HumanoidBody:
    """Load ``humanoid_symmetric.xml`` with self-collision and every motor freed for torques."""
    flags = p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
    path = Path(pybullet_data.getDataPath()) / "mjcf" / "humanoid_symmetric.xml"
    (robot,) = p.loadMJCF(str(path), flags=flags, physicsClientId=cid)
    by_joint: dict[str, tuple[int, float, float]] = {}
    by_link: dict[str, int] = {}
    for j in range(p.getNumJoints(robot, physicsClientId=cid)):
        info = p.getJointInfo(robot, j, physicsClientId=cid)
        by_joint[info[1].decode()] = (j, info[8], info[9])
        by_link[info[12].decode()] = j
        # Free every motor (pybullet's default velocity motors would fight the torques).
        p.setJointMotorControl2(
            robot, j, p.POSITION_CONTROL, positionGain=0.1, velocityGain=0.1, force=0, physicsClientId=cid
        )
    missing = [n for n in JOINT_NAMES if n not in by_joint]
    if missing:
        raise WorldError(f"humanoid_symmetric.xml lacks the joints {missing} the policy drives")
    position, orientation = p.getBasePositionAndOrientation(robot, physicsClientId=cid)
    return HumanoidBody(
        robot=int(robot),
        joints=tuple(by_joint[n][0] for n in JOINT_NAMES),
        lower_rad=np.array([by_joint[n][1] for n in JOINT_NAMES]),
        upper_rad=np.array([by_joint[n][2] for n in JOINT_NAMES]),
        feet=(by_link["right_foot"], by_link["left_foot"]),
        start_position=tuple(position),
        start_orientation=tuple(orientation),
    )


def make_place(cid: int, robot: int, place: PlaceSpec) -> int:
    """A table (a solid box), a floor zone or the finish line (only seen, never touched)."""
    x, y = place.xy_m
    if place.kind == "table":
        half = (TABLE_HALF_M, TABLE_HALF_M, TABLE_HEIGHT_M / 2)
        centre = (x, y, TABLE_HEIGHT_M / 2)
    elif place.kind == "zone":
        half = (ZONE_HALF_M, ZONE_HALF_M, 0.005)
        centre = (x, y, 0.005)
    else:
        half = (0.05, 30.0, 0.005)
        centre = (x, y, 0.005)
    vis = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=half,
        rgbaColor=PLACE_LOOKS.get(place.name, PLACE_RGBA[place.kind]),
        physicsClientId=cid,
    )
    col = (
        p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        if place.kind == "table"
        else -1
    )
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=centre,
        physicsClientId=cid,
    )
    if col >= 0:  # objects rest on tables; the running humanoid passes through them
        _never_touch_humanoid(cid, robot, body)
    return int(body)


def make_object(cid: int, robot: int, spec: ObjectSpec, place: PlaceSpec) -> int:
    """A box resting on ``place`` (at its offset from the place's centre)."""
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=spec.half_extents_m, physicsClientId=cid)
    vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=spec.half_extents_m, rgbaColor=spec.rgba, physicsClientId=cid
    )
    position = (
        place.xy_m[0] + spec.offset_xy_m[0],
        place.xy_m[1] + spec.offset_xy_m[1],
        place.top_z_m + spec.half_extents_m[2] + 0.001,
    )
    body = p.createMultiBody(
        baseMass=spec.mass_kg,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=position,
        physicsClientId=cid,
    )
    p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=cid)
    # Objects never trip the humanoid: the assistant primitive handles them.
    _never_touch_humanoid(cid, robot, body)
    return int(body)


def make_obstacle(cid: int, centre_xy_m: np.ndarray, yaw_rad: float) -> int:
    """A fixed wall standing on the floor, which the humanoid collides with."""
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=OBSTACLE_HALF_M, physicsClientId=cid)
    vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=OBSTACLE_HALF_M, rgbaColor=OBSTACLE_RGBA, physicsClientId=cid
    )
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=(float(centre_xy_m[0]), float(centre_xy_m[1]), OBSTACLE_HALF_M[2]),
        baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw_rad), physicsClientId=cid),
        physicsClientId=cid,
    )
    return int(body)


def _never_touch_humanoid(cid: int, robot: int, body: int) -> None:
    for link in range(-1, p.getNumJoints(robot, physicsClientId=cid)):
        p.setCollisionFilterPair(robot, body, link, -1, 0, physicsClientId=cid)


def head_camera_view(torso_m: np.ndarray, yaw_rad: float, size_px: int) -> CameraView:
    """The first-person head camera of a torso at ``torso_m`` facing ``yaw_rad``."""
    x, y, z = torso_m
    pitch = math.radians(CAMERA_PITCH_DEG)
    eye = (x + 0.12 * math.cos(yaw_rad), y + 0.12 * math.sin(yaw_rad), z + 0.25)
    look = (
        eye[0] + math.cos(yaw_rad) * math.cos(pitch),
        eye[1] + math.sin(yaw_rad) * math.cos(pitch),
        eye[2] + math.sin(pitch),
    )
    return CameraView(eye, look, CAMERA_FOV_DEG, 0.1, 30.0, size_px)

"""Building one tabletop scene: the physics settings, a random non-overlapping layout, and the
pybullet bodies (floor, table, UR5, fixture, blocks) with the arm at :data:`HOME_Q`.

Kept apart from :class:`~robots.arm_world.ArmWorld` so that its ``reset`` reads as a short
sequence; the calls run in the order they always did, so body ids and contacts are unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data  # type: ignore[import-untyped]

from doremi_bt.errors import WorldError
from robots.arm_config import (
    ARM_RGBA,
    BLOCK_COLORS,
    BLOCK_HALF_M,
    BLOCK_MASS_KG,
    FIXTURE_HALF_M,
    FIXTURE_NAME,
    FIXTURE_RGBA,
    FIXTURE_THICKNESS_M,
    FRICTION,
    GRAVITY_M_S2,
    HOME_Q,
    LAYOUT_X_M,
    LAYOUT_Y_M,
    MIN_BLOCK_SPACING_M,
    PHYSICS_HZ,
    SOLVER_ITERATIONS,
    TABLE_CENTRE_X_M,
    TABLE_TOP_IN_URDF_M,
    TOOL_RGBA,
)
from robots.assets import TOOL_FRAME, RobotAssets

__all__ = ["ArmScene", "Layout", "build_scene", "configure_physics", "sample_layout"]

# Object name -> (x, y) [m] for the fixture, (x, y, yaw) [m, m, rad] for a block.
Layout = dict[str, tuple[float, ...]]


@dataclass(frozen=True)
class ArmScene:
    """The bodies of one tabletop scene, as pybullet numbered them."""

    robot: int = -1
    tip: int = -1  # the suction-tip link
    joints: tuple[int, ...] = tuple(range(6))  # the six arm joints, base to wrist
    bodies: dict[str, int] = field(default_factory=dict)  # object name -> body (blocks, fixture)
    body_to_block: dict[int, str] = field(default_factory=dict)


def configure_physics(cid: int) -> None:
    """240 Hz, pybullet's 50 solver iterations, contact pairs in a fixed order (reproducible)."""
    p.setPhysicsEngineParameter(
        fixedTimeStep=1.0 / PHYSICS_HZ,
        numSolverIterations=SOLVER_ITERATIONS,
        deterministicOverlappingPairs=1,
        physicsClientId=cid,
    )
    p.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=cid)


def sample_layout(rng: np.random.Generator, block_names: Sequence[str], fixture: bool) -> Layout:
    """Non-overlapping positions: the fixture (x, y) first, then each block (x, y, yaw)."""
    placed: list[tuple[float, float, float]] = []  # (x, y, keep-out radius)
    layout: Layout = {}
    block_radius = BLOCK_HALF_M * np.sqrt(2)
    if fixture:
        margin = FIXTURE_HALF_M
        fx = rng.uniform(LAYOUT_X_M[0] + margin, LAYOUT_X_M[1] - margin)
        fy = rng.uniform(LAYOUT_Y_M[0] + margin, LAYOUT_Y_M[1] - margin)
        layout[FIXTURE_NAME] = (float(fx), float(fy))
        placed.append((fx, fy, FIXTURE_HALF_M * np.sqrt(2)))
    for name in block_names:
        for _ in range(1000):
            x = rng.uniform(LAYOUT_X_M[0] + BLOCK_HALF_M, LAYOUT_X_M[1] - BLOCK_HALF_M)
            y = rng.uniform(LAYOUT_Y_M[0] + BLOCK_HALF_M, LAYOUT_Y_M[1] - BLOCK_HALF_M)
            ok = True
            for px, py, radius in placed:
                need = MIN_BLOCK_SPACING_M if radius == block_radius else radius + block_radius + 0.02
                if np.hypot(x - px, y - py) < need:
                    ok = False
                    break
            if ok:
                yaw = rng.uniform(-np.pi / 4, np.pi / 4)
                layout[name] = (float(x), float(y), float(yaw))
                placed.append((x, y, block_radius))
                break
        else:
            raise WorldError(f"could not place {name} without overlap in x∈{LAYOUT_X_M}, y∈{LAYOUT_Y_M}")
    return layout


def build_scene(
    cid: int, assets: RobotAssets, block_names: Sequence[str], block_colors: Sequence[str], layout: Layout
) -> ArmScene:
    """Load the floor, the table and the UR5, then the fixture (if in ``layout``) and the blocks."""
    data_path = Path(pybullet_data.getDataPath())
    p.loadURDF(
        str(data_path / "plane.urdf"),
        basePosition=(0, 0, -TABLE_TOP_IN_URDF_M),
        physicsClientId=cid,
    )
    table = p.loadURDF(
        str(data_path / "table" / "table.urdf"),
        basePosition=(TABLE_CENTRE_X_M, 0, -TABLE_TOP_IN_URDF_M),
        useFixedBase=True,
        physicsClientId=cid,
    )
    robot = p.loadURDF(str(assets.urdf_path), basePosition=(0, 0, 0), useFixedBase=True, physicsClientId=cid)
    tip, joints = _find_joints(cid, robot, assets)
    bodies: dict[str, int] = {}
    if FIXTURE_NAME in layout:
        bodies[FIXTURE_NAME] = _make_fixture(cid, layout[FIXTURE_NAME])
    block_half = (BLOCK_HALF_M,) * 3
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=block_half, physicsClientId=cid)
    for name, color in zip(block_names, block_colors, strict=True):
        x, y, yaw = layout[name]
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=block_half, rgbaColor=BLOCK_COLORS[color], physicsClientId=cid
        )
        body = p.createMultiBody(
            baseMass=BLOCK_MASS_KG,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=(x, y, BLOCK_HALF_M),
            baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=cid),
            physicsClientId=cid,
        )
        p.changeDynamics(body, -1, lateralFriction=FRICTION, physicsClientId=cid)
        bodies[name] = body
    p.changeDynamics(table, -1, lateralFriction=FRICTION, physicsClientId=cid)
    for link in range(-1, p.getNumJoints(robot, physicsClientId=cid)):
        rgba = TOOL_RGBA if link == tip else ARM_RGBA
        p.changeVisualShape(robot, link, rgbaColor=rgba, physicsClientId=cid)
    p.changeDynamics(robot, tip, lateralFriction=FRICTION, physicsClientId=cid)
    for j, q in zip(joints, HOME_Q, strict=True):
        p.resetJointState(robot, j, float(q), 0.0, physicsClientId=cid)
    body_to_block = {bodies[name]: name for name in block_names}
    return ArmScene(robot, tip, joints, bodies, body_to_block)


def place_layout(cid: int, scene: ArmScene, layout: Layout) -> None:
    """Move the scene's fixture and blocks, at rest, to ``layout`` (a kept scene's new episode)."""
    for name, body in scene.bodies.items():
        if name == FIXTURE_NAME:
            x, y = layout[name]
            position, yaw = (x, y, FIXTURE_THICKNESS_M / 2), 0.0
        else:
            x, y, yaw = layout[name]
            position = (x, y, BLOCK_HALF_M)
        orientation = p.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=cid)
        p.resetBasePositionAndOrientation(body, position, orientation, physicsClientId=cid)
        p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=cid)


def _find_joints(cid: int, robot: int, assets: RobotAssets) -> tuple[int, tuple[int, ...]]:
    """The suction-tip link and the six arm joints (in the assets' order) of the loaded UR5."""
    tip = -1
    by_name: dict[str, int] = {}
    for j in range(p.getNumJoints(robot, physicsClientId=cid)):
        info = p.getJointInfo(robot, j, physicsClientId=cid)
        by_name[info[1].decode()] = j
        if info[12].decode() == TOOL_FRAME:
            tip = j
    if tip < 0:
        raise WorldError(f"tool link {TOOL_FRAME!r} missing from {assets.urdf_path}")
    return tip, tuple(by_name[n] for n in assets.joint_names)


def _make_fixture(cid: int, xy_m: tuple[float, ...]) -> int:
    """The fixed square plate blocks are placed into."""
    fx, fy = xy_m
    half = (FIXTURE_HALF_M, FIXTURE_HALF_M, FIXTURE_THICKNESS_M / 2)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=FIXTURE_RGBA, physicsClientId=cid)
    fixture = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=(fx, fy, FIXTURE_THICKNESS_M / 2),
        physicsClientId=cid,
    )
    p.changeDynamics(fixture, -1, lateralFriction=FRICTION, physicsClientId=cid)
    return int(fixture)

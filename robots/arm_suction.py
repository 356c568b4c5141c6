"""The UR5's suction cup: it grabs a block its tip touches with a fixed constraint (Ravens' model,
50 N at most) and lets go when switched off or when the block drops."""

from __future__ import annotations

import pybullet as p

from robots.arm_config import SUCTION_MAX_FORCE_N
from robots.arm_scene_builder import ArmScene

__all__ = ["SuctionCup"]


class SuctionCup:
    """The cup of one scene: whether it is on, and the block it holds (if any)."""

    def __init__(self, cid: int, scene: ArmScene) -> None:
        self._cid = cid
        self._scene = scene
        self.on = False
        self.held: str | None = None  # the block attached to the cup
        self._constraint: int | None = None

    def try_attach(self) -> None:
        """Grab the block touching the tip most deeply, if any touches it."""
        scene = self._scene
        contacts = p.getContactPoints(bodyA=scene.robot, linkIndexA=scene.tip, physicsClientId=self._cid)
        best: tuple[float, int] | None = None
        for contact in contacts:
            body = contact[2]
            if body in scene.body_to_block and (best is None or contact[8] < best[0]):
                best = (contact[8], body)
        if best is None:
            return
        self.attach(best[1])

    def attach(self, body: int) -> None:
        """Fix ``body`` to the suction tip where it is now (the cup's constraint, 50 N at most)."""
        cid, robot, tip_link = self._cid, self._scene.robot, self._scene.tip
        tip = p.getLinkState(robot, tip_link, computeForwardKinematics=True, physicsClientId=cid)
        block_pos, block_orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        inv_pos, inv_orn = p.invertTransform(tip[4], tip[5], physicsClientId=cid)
        rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, block_pos, block_orn, physicsClientId=cid)
        self._constraint = p.createConstraint(
            parentBodyUniqueId=robot,
            parentLinkIndex=tip_link,
            childBodyUniqueId=body,
            childLinkIndex=-1,
            jointType=p.JOINT_FIXED,
            jointAxis=(0, 0, 0),
            parentFramePosition=rel_pos,
            childFramePosition=(0, 0, 0),
            parentFrameOrientation=rel_orn,
            childFrameOrientation=(0, 0, 0, 1),
            physicsClientId=cid,
        )
        p.changeConstraint(self._constraint, maxForce=SUCTION_MAX_FORCE_N, physicsClientId=cid)
        # The cup sits flush on the block: let the constraint alone hold it (no contact fight).
        p.setCollisionFilterPair(robot, body, tip_link, -1, 0, physicsClientId=cid)
        self.held = self._scene.body_to_block[body]

    def release(self) -> None:
        """Let go of the held block (if any) and let the tip collide with it again."""
        if self._constraint is not None:
            p.removeConstraint(self._constraint, physicsClientId=self._cid)
            assert self.held is not None
            body = self._scene.bodies[self.held]
            p.setCollisionFilterPair(
                self._scene.robot, body, self._scene.tip, -1, 1, physicsClientId=self._cid
            )
        self._constraint = None
        self.held = None

"""Arm skills: pick and place leaves that advance the UR5's motions one control period a tick."""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from doremi_bt.facts import Fact
from doremi_bt.skill import SkillLeaf, SkillRegistry
from robots.motions import TABLE, Motion, PickMotion, PlaceMotion

# [m] how far a held block must be off its support for the camera to tell held from resting (~6 px)
VISIBLE_CLEARANCE_M = 0.03
_MOTION_STATUS = {"running": Status.RUNNING, "succeeded": Status.SUCCESS, "failed": Status.FAILURE}


class _ArmSkill(SkillLeaf):
    motion: Motion | None = None

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        for name in self.args:  # an unknown object fails when the plan is compiled, not mid-run
            if name != TABLE:
                self.world.check_name(name)

    def update(self) -> Status:
        assert self.motion is not None
        status = self.motion.advance()
        self.feedback_message = self.motion.message
        return _MOTION_STATUS[status]

    def halt(self, new_status: Status) -> None:
        if self.motion is not None:
            self.motion.halt()  # hold the arm where it is; a finished motion holds already

    def sensed_facts(self) -> frozenset[Fact]:
        # The suction cup knows whether it holds a block, and the arm which one it picked.
        held = self.world.held_object()
        blocks = [name for name in self.args if name != TABLE and self.world.is_block(name)]
        facts = {Fact("holding", (name,), negated=name != held) for name in blocks}
        if held is not None:
            facts.add(Fact("holding", (held,)))
        return frozenset(facts)


class ArmPick(_ArmSkill):
    """Approach the block, descend until the suction grabs it, lift."""

    skill = "pick"
    template = "Pick the {obj}"

    def start(self) -> None:
        self.motion = PickMotion(self.world, self.args[0])

    def achieves(self) -> frozenset[Fact]:
        return frozenset({Fact("holding", (self.args[0],))})

    def achieved_facts(self) -> frozenset[Fact]:
        # A camera cannot tell a grasp from a touch: the hold is claimed once the lift shows it.
        motion = self.motion
        grasped = isinstance(motion, PickMotion) and (
            motion.phase == "done" or (motion.phase == "lift" and motion.lifted_m >= VISIBLE_CLEARANCE_M)
        )
        return self.achieves() if grasped else frozenset()


class ArmPlace(_ArmSkill):
    """Carry the held block above the receptacle, lower it, release, retreat."""

    skill = "place"
    template = "Place the {obj} on the {receptacle}"

    def start(self) -> None:
        self.motion = PlaceMotion(self.world, *self.args)

    def achieves(self) -> frozenset[Fact]:
        block, receptacle = self.args
        return frozenset({Fact("on", (block, receptacle)), Fact("in", (block, receptacle))})

    def achieved_facts(self) -> frozenset[Fact]:
        # After the release the block has settled; the camera sees it resting once the cup is clear.
        motion = self.motion
        placed = isinstance(motion, PlaceMotion) and (
            motion.phase == "done" or motion.retreated_m >= VISIBLE_CLEARANCE_M
        )
        return self.achieves() if placed else frozenset()

    def ended_facts(self) -> frozenset[Fact]:
        # The hold ends at the release; the camera loses sight of it as the block nears its support.
        motion = self.motion
        released = isinstance(motion, PlaceMotion) and (
            motion.phase in ("release", "retreat", "done") or motion.clearance_m < VISIBLE_CLEARANCE_M
        )
        return frozenset({Fact("holding", (self.args[0],))}) if released else frozenset()


ARM_SKILLS = SkillRegistry([ArmPick, ArmPlace], name="arm skills")

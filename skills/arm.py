"""Arm skills: pick and place leaves that advance the UR5's motions one control period a tick.

:class:`ArmSkill` is the base of a new arm skill: ``make_motion()`` returns the motion to run (a
:class:`robots.motions.Motion`, e.g. a :class:`robots.arm_motions.MotionSequence` of building
blocks), built in ``start()``; ``update()`` advances it one control period and reports its
message; ``halt()`` holds the arm where it is. What the suction cup holds is the detector's to
say (``--detector holding=suction,*=vlm`` routes it to the cup's sensor, robots/suction_sensor.py).
"""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from doremi_bt.facts import Fact
from doremi_bt.skill import SkillLeaf, SkillRegistry
from robots.motions import TABLE, Motion, PickMotion, PlaceMotion

# [m] how far a held block must be off its support for the camera to tell held from resting (~6 px)
VISIBLE_CLEARANCE_M = 0.03
_MOTION_STATUS = {"running": Status.RUNNING, "succeeded": Status.SUCCESS, "failed": Status.FAILURE}


class ArmSkill(SkillLeaf):
    """An arm skill that runs one motion: override :meth:`make_motion` (or ``start``)."""

    motion: Motion | None = None
    object_args: tuple[int, ...] | None = None  # which arguments name objects (None: all but "table")

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        for index, name in enumerate(self.args):  # an unknown object fails when compiled, not mid-run
            if name != TABLE and (self.object_args is None or index in self.object_args):
                self.world.check_name(name)

    def make_motion(self) -> Motion:
        """The motion this activation runs, built from the world as it is now."""
        raise NotImplementedError(f"{type(self).__name__} must implement make_motion() or start()")

    def start(self) -> None:
        self.motion = self.make_motion()

    def update(self) -> Status:
        assert self.motion is not None
        status = self.motion.advance()
        self.feedback_message = self.motion.message
        return _MOTION_STATUS[status]

    def halt(self, new_status: Status) -> None:
        if self.motion is not None:
            self.motion.halt()  # hold the arm where it is; a finished motion holds already


_ArmSkill = ArmSkill  # the name this had while private


class ArmPick(ArmSkill):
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


class ArmPlace(ArmSkill):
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

"""The worked example of docs/skills.md: push a block 10 cm along the table with the tool's tip."""

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.skill import SkillRegistry
from robots.arm_config import BLOCK_HALF_M
from robots.arm_motions import MotionSequence, MoveBy, MoveTool
from skills.arm import ArmSkill

DIRECTIONS = {"left": (0, 1), "right": (0, -1), "forward": (1, 0), "back": (-1, 0)}  # base frame
PUSH_M = 0.10  # [m] how far the block is pushed
UP = np.array([0.0, 0.0, 1.0])


class Push(ArmSkill):
    """Lower the tool beside the block, on the side away from ``direction``, and sweep it along."""

    skill = "push"
    template = "Push the {obj} to the {direction}"
    object_args = (0,)  # the direction is not an object

    def setup(self, **kwargs):
        super().setup(**kwargs)
        if self.args[1] not in DIRECTIONS:
            raise ConfigError(f"push direction {self.args[1]!r} unknown; accepted: {', '.join(DIRECTIONS)}")

    def make_motion(self):
        obj, way = self.args[0], np.array([*DIRECTIONS[self.args[1]], 0.0])
        start = self.world.object_position(obj) - way * (BLOCK_HALF_M + 0.02)  # 2 cm behind its face
        start[2] = BLOCK_HALF_M  # the tip at the block's mid-height
        return MotionSequence(
            self.world,
            [
                MoveTool(self.world, start + 0.08 * UP, f"above the far side of {obj}"),
                MoveTool(self.world, start, f"down beside {obj}", 0.3),
                MoveBy(self.world, way * PUSH_M, f"pushing {obj} to the {self.args[1]}", 0.5),
                MoveBy(self.world, 0.08 * UP, "lifting clear"),
            ],
        )


PUSH_SKILLS = SkillRegistry([Push], name="push")  # what a task merges (docs/skills.md)

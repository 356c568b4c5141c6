"""Authoring a skill leaf: a symbolic "wipe" skill, checked against the contract and run in a
DoReMi tree with its own constraint. Run: .venv/bin/python docs/examples/custom_skill.py"""

from py_trees.common import Status

from doremi_bt.episode import Episode
from doremi_bt.facts import Fact
from doremi_bt.planner import ScriptedPlanner
from doremi_bt.skill import SkillLeaf, SkillRegistry
from doremi_bt.skill_check import check_skill
from doremi_bt.symbolic import SYMBOLIC_SKILLS, SymbolicWorld
from doremi_bt.testing import ScriptedDetector, tick_until
from trees.doremi import DoReMi


class Wipe(SkillLeaf):
    """Wipe a block clean: 10 control periods of scrubbing."""

    skill = "wipe"
    template = "Wipe the {obj}"  # how plans write it: "(1) Wipe the red block, [Constraint: ...],"

    def start(self) -> None:  # becomes active: reset progress, never block
        self.strokes = 0

    def update(self) -> Status:  # one control period
        self.world.check_object(self.args[0])  # an unknown block is a clear error
        self.strokes += 1
        self.feedback_message = f"stroke {self.strokes}/10"
        return Status.SUCCESS if self.strokes >= 10 else Status.RUNNING

    def halt(self, new_status: Status) -> None:  # called once per activation, however it ends
        self.feedback_message = f"stopped ({new_status.name})"

    def achieves(self) -> frozenset[Fact]:  # none of its constraints is pending
        return frozenset()


print(check_skill(Wipe, args=("red block",), world=SymbolicWorld(), step_world=lambda w: w.step(0.05)))

skills = SkillRegistry([*SYMBOLIC_SKILLS, Wipe], name="my skills")
plan = "(1) Wipe the red block, [Constraint: The red block is on the table],"
detector = ScriptedDetector({"The red block is on the table": [True, True, False]})
episode = Episode(
    task="Clean the red block",
    world=SymbolicWorld(),
    planner=ScriptedPlanner(plan, actions=skills.actions()),
    strategy=DoReMi(skills),
    detector=detector,
)
episode.build()
ticks = tick_until(episode, Status.FAILURE, node_name="The red block is on the table?")
print(f"violation after {ticks} ticks at t = {episode.violations[0].t_s:.2f} s; replans = {episode.replans}")
assert ticks == 9 and episode.violations[0].t_s == 0.4  # the third query, at 0.4 s

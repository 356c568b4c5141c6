"""docs/skills.md's worked example end to end: the push skill (skills/push.py) checked against
the contract, added to the stack task without subclassing, run by ``doremi-bt run`` with a plan
that uses it, and its tree dump. Run: .venv/bin/python docs/examples/push_skill.py"""

from pathlib import Path

import numpy as np

from doremi_bt.cli import main
from doremi_bt.registry import SKILLS
from doremi_bt.runner import make_task
from doremi_bt.skill_check import check_skill
from skills.push import PUSH_SKILLS, Push

# 1. The contract: built without a world, ticked in a selector on the arm world, aborted from outside.
with make_task("stack", {}).make_world(np.random.default_rng(0)) as world:
    print(
        check_skill(
            Push, args=("red block", "left"), world=world, step_world=lambda w: w.step(), max_ticks=80
        )
    )

# 2. Registration: an installed package declares the entry point (see docs/skills.md); in-process:
SKILLS.register("stack", PUSH_SKILLS)

# 3. A plan that uses it, run as `doremi-bt run stack --planner script:plan.txt` would.
Path("plan.txt").write_text(
    "(1) Push the red block to the left, [Constraint: The red block is on the table],\n"
    "(2) Pick the red block, [Constraint: The robot is holding red block],\n"
    "(3) Place the red block on the brown block, [Constraint: The robot is holding red block],\n"
    "(4) Pick the green block, [Constraint: The robot is holding green block],\n"
    "(5) Place the green block on the red block, [Constraint: The robot is holding green block],\n"
)
code = main(["run", "stack", "--planner", "script:plan.txt", "--drop-prob", "0", "--place-noise-cm", "0",
             "--dump-dir", "out", "--no-images"])  # fmt: skip
SKILLS.unregister("stack")

# 4. Its dump: the tree as it started, the push step's Parallel beside its condition.
print(Path("out/00-start.txt").read_text())
assert code == 0 and "push(red block, left)" in Path("out/00-start.txt").read_text()

"""Quick start: a three-step plan, compiled with DoReMi, ticked with a scripted detector that
reports a violation from tick 31 (t = 1.5 s) on: the block slips out of the gripper while it is
carried. Run: .venv/bin/python docs/examples/quickstart.py"""

import py_trees
from py_trees.common import Status

from doremi_bt.dumps import write_tree_dumps
from doremi_bt.testing import ScriptedDetector, assert_statuses, make_symbolic_episode

PLAN = """
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
(3) Pick the green block, [Constraint: The robot is holding green block, the red block is on the brown block],
"""

# From t = 1.5 s the detector answers No to "The robot is holding red block".
detector = ScriptedDetector(fail_from_s={"The robot is holding red block": 1.5})
episode = make_symbolic_episode(PLAN, strategy="doremi", detector=detector)
tree = episode.tree
write_tree_dumps(tree.root, "out/quickstart", "0-start")

# Tick at 20 Hz until the replan node runs. The detector is asked every 0.2 s, so the violation
# that starts at 1.5 s is seen at the next query, at 1.6 s.
while episode.replans == 0:
    episode.tick()
    episode.step_world()

print(f"violation seen at t = {episode.violations[0].t_s:.2f} s: {episode.violations[0].constraint!r}")
write_tree_dumps(tree.root, "out/quickstart", "1-after-replan")
# The place was aborted (INVALID) and the new plan waits to be ticked.
assert_statuses(tree, {"DoReMi": "R", "Replan": "R"})
assert episode.history[1].outcome == "aborted"
feedback = episode.planner.calls[-1][2]
print("planner was called with:", " ".join(f.render() for f in feedback))
print(py_trees.display.unicode_tree(tree.root, show_status=True))

# Clear the scripted violation and run to the end.
detector.fail_from_s.clear()
record = episode.run()
print(f"success={record.success} in {record.exec_time_s:.2f} s, replans={record.replans}")
assert record.success and tree.root.status == Status.SUCCESS

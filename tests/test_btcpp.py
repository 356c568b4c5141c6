"""The BehaviorTree.CPP export, against the real engine (``behaviortreepy``): every strategy's
exported tree loads, and ticking it with leaves that replay what the py_trees leaves returned
gives the same root status as py_trees on every tick of an episode with failures and replans."""

import xml.etree.ElementTree as ET
from collections import defaultdict

import py_trees
import pytest
from py_trees.common import Status
from py_trees.visitors import VisitorBase

from doremi_bt.btcpp import LEAF_MODELS, BtcppExportError, btcpp_leaves, to_btcpp_xml
from doremi_bt.detector import LaggedDetector
from doremi_bt.symbolic import SymbolicWorld
from doremi_bt.testing import ScriptedDetector, make_symbolic_episode

bt = pytest.importorskip("behaviortreepy")

PLAN = """
(1) Pick the red block, [Constraint: The robot is holding red block],
(2) Place the red block on the brown block, [Constraint: The robot is holding red block, the red block is on the brown block],
"""
HOLDING = "The robot is holding red block"
ON = "the red block is on the brown block"
TO_BTCPP = {
    Status.RUNNING: bt.NodeStatus.RUNNING,
    Status.SUCCESS: bt.NodeStatus.SUCCESS,
    Status.FAILURE: bt.NodeStatus.FAILURE,
}


def brown_on_red() -> SymbolicWorld:
    world = SymbolicWorld()
    world.support["brown block"] = "red block"  # the pick of red must fail
    return world


# case: make_symbolic_episode keyword arguments (built afresh: detectors and worlds keep state)
CASES = {
    "doremi": lambda: dict(detector=ScriptedDetector(fail_from_s={HOLDING: 1.5})),
    # The pick succeeds at 1.0 s and its final check says No on that same tick: the step fails.
    "doremi-final-check": lambda: dict(
        strategy="doremi", detector=ScriptedDetector(fail_from_s={HOLDING: 1.0})
    ),
    "saycan": lambda: dict(world=brown_on_red(), detector=ScriptedDetector()),
    "retry": lambda: dict(detector=ScriptedDetector({ON: [False]})),
    "retry-bounded": lambda: dict(strategy="retry", detector=ScriptedDetector(default=False), max_attempts=2),
    "inner-monologue": lambda: dict(world=brown_on_red(), detector=ScriptedDetector({HOLDING: [False]})),
    "im-oracle": lambda: dict(world=brown_on_red(), detector=ScriptedDetector()),
    "periodic": lambda: dict(detector=ScriptedDetector(fail_from_s={HOLDING: 1.2}), period_s=1.5),
    # A lagged detector: steps wait for their final answers, new plans start with AwaitAnswers.
    "doremi-lagged": lambda: dict(
        strategy="doremi", detector=LaggedDetector(ScriptedDetector(fail_from_s={HOLDING: 0.7}), 0.3)
    ),
    "inner-monologue-lagged": lambda: dict(
        strategy="inner-monologue",
        world=brown_on_red(),
        detector=LaggedDetector(ScriptedDetector({HOLDING: [False]}), 0.4),
    ),
}


class LeafStatuses(VisitorBase):  # type: ignore[misc]
    """What each leaf returned on this tick, in order (a node is visited right after its tick)."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.returned: dict[int, list[Status]] = defaultdict(list)

    def initialise(self) -> None:
        self.returned = defaultdict(list)

    def run(self, behaviour):
        if not behaviour.children:
            self.returned[id(behaviour)].append(behaviour.status)


class Replay:
    """A BT.CPP tree of one plan whose leaves return what their py_trees leaf returned this tick."""

    def __init__(self, root):
        self.leaves = btcpp_leaves(root)
        self.returned: dict[int, list[Status]] = {}
        self.unmatched: list[str] = []
        factory = bt.BehaviorTreeFactory()
        for node_type, (kind, _) in LEAF_MODELS.items():
            if kind == "Condition":
                factory.register_simple_condition(node_type, self.play)
            else:
                factory.register_simple_stateful_action(node_type, self.play, self.play)
        self.tree = factory.create_tree_from_text(loadable(to_btcpp_xml(root)))

    def play(self, node):
        leaf = self.leaves[int(node.name())]
        played = self.returned.get(id(leaf), [])
        if not played:
            self.unmatched.append(leaf.name)  # BT.CPP ticked a leaf that py_trees did not
            return bt.NodeStatus.FAILURE
        return TO_BTCPP[played.pop(0)]

    def tick(self, returned):
        self.returned = {key: list(statuses) for key, statuses in returned.items()}
        return self.tree.tick_once()


def loadable(xml: str) -> str:
    """The exported XML with each custom leaf's ports dropped and its name set to its index:
    behaviortreepy's simple nodes declare no ports, and BT.CPP refuses undeclared ones."""
    document = ET.fromstring(xml)
    custom = [e for e in document.iter() if e.tag in LEAF_MODELS and e.get("name") is not None]
    for index, element in enumerate(custom):
        element.attrib = {"name": str(index)}
    return ET.tostring(document, encoding="unicode")


@pytest.mark.parametrize("case", sorted(CASES))
def test_btcpp_replay_gives_py_trees_root_status_tick_for_tick(case):
    options = CASES[case]()
    strategy = options.pop("strategy", case)
    episode = make_symbolic_episode(PLAN, strategy=strategy, **options)
    recorder = LeafStatuses()
    episode.tree.tree.visitors.append(recorder)
    replay, plan, statuses, plans, leaf_statuses = None, None, [], 0, set()
    for _ in range(600):
        if episode.tree.plan is not plan:  # a replan swapped the subtree: export it afresh
            plan, plans = episode.tree.plan, plans + 1
            replay = Replay(episode.tree.root)
        finished = episode.tick()
        btcpp_status = replay.tick(recorder.returned)
        assert replay.unmatched == [], f"tick {episode.tree.count}: BT.CPP ticked {replay.unmatched}"
        assert btcpp_status.name == episode.tree.root.status.name, f"tick {episode.tree.count}"
        statuses.append(btcpp_status.name)
        leaf_statuses.update(s for returned in recorder.returned.values() for s in returned)
        if finished:
            break
        episode.step_world()
    assert episode.finished
    assert {"RUNNING"} < set(statuses)  # the run ended with a verdict, not by the loop's bound
    assert Status.FAILURE in leaf_statuses, "a leaf must fail somewhere, or the replay proves little"
    if case in (
        "doremi",
        "inner-monologue",
        "periodic",
        "im-oracle",
        "doremi-lagged",
        "inner-monologue-lagged",
    ):
        assert plans > 1  # the equivalence also held across replans


def test_btcpp_xml_declares_every_leaf_with_its_ports_for_groot2():
    root = make_symbolic_episode(PLAN, strategy="doremi").tree.root
    document = ET.fromstring(to_btcpp_xml(root))
    assert document.tag == "root" and document.get("BTCPP_format") == "4"
    tree = document.find("BehaviorTree")
    assert tree.get("ID") == "DoReMi"
    declared = {e.get("ID"): (e.tag, [p.get("name") for p in e]) for e in document.find("TreeNodesModel")}
    assert declared == {
        "Skill": ("Action", ["skill", "args", "step"]),
        "ConstraintHolds": ("Condition", ["constraint", "step"]),
        "Replan": ("Action", ["source", "describe_scene", "describe_scene_on_failure"]),
    }
    for element in tree.iter():
        if element.tag in declared:
            assert set(element.attrib) == {"name", *declared[element.tag][1]}
    fallback = tree.find("ReactiveFallback")
    assert fallback.get("name") == "DoReMi"
    place = fallback.find("Sequence").findall("Parallel")[1]
    # The step succeeds when all do (the skill, then each constraint's final check); any failure ends it.
    assert (place.get("success_count"), place.get("failure_count")) == ("3", "1")
    assert [c.tag for c in place] == ["Skill", "ConstraintHolds", "ConstraintHolds"]
    assert place[1].attrib == {
        "name": "The robot is holding red block?",
        "constraint": "The robot is holding red block",
        "step": "(2) Place the red block on the brown block",
    }
    assert place[0].get("skill") == "place" and place[0].get("args") == "red block, brown block"


def test_btcpp_export_refuses_a_parallel_with_no_equivalent():
    both_succeed = py_trees.composites.Parallel(
        "Two skills",
        policy=py_trees.common.ParallelPolicy.SuccessOnOne(),
        children=[py_trees.behaviours.Success("a"), py_trees.behaviours.Success("b")],
    )
    with pytest.raises(BtcppExportError, match="Two skills"):
        to_btcpp_xml(both_succeed)


@pytest.mark.parametrize("strategy", ["doremi", "inner-monologue", "retry"])
def test_render_writes_btcpp_xml_from_the_command_line(strategy, tmp_path, capsys):
    from doremi_bt.cli import main

    plan = tmp_path / "plan.txt"
    plan.write_text(
        "(1) Pick the red block, [Constraint: The robot is holding red block],\n", encoding="utf-8"
    )
    argv = ["render", str(plan), "--format", "btcpp", "--strategy", strategy, "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    xml = (tmp_path / "out" / "plan.xml").read_text(encoding="utf-8")
    assert xml.startswith('<root BTCPP_format="4"') and '"The robot is holding red block' in xml
    tree_id = strategy.replace("-", "_")
    assert f'<BehaviorTree ID="{tree_id}">' in xml

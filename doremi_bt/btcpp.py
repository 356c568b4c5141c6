"""Export a compiled tree as BehaviorTree.CPP v4 XML, which Groot2 opens and BT.CPP runs.

Each py_trees node becomes the BT.CPP node that returns the same status on the same tick:

* ``Sequence`` → ``Sequence`` (memory) / ``ReactiveSequence``; ``Selector`` → ``Fallback`` /
  ``ReactiveFallback``; ``FailureIsSuccess`` → ``ForceSuccess``; ``Inverter`` → ``Inverter``.
* ``Parallel`` → ``Parallel`` with ``failure_count="1"`` (py_trees fails on any child's failure).
  A step's ``SuccessOnAll`` Parallel keeps its order (the skill, then its conditions) with
  ``success_count`` = all children: both engines skip a child that has succeeded, and the step
  succeeds once the skill and every condition's final check have. For the other policies BT.CPP
  decides after *each* child while py_trees ticks them all first, so the children that never
  succeed on their own (constraint conditions, the replan timer) go first and the child whose
  success ends the Parallel goes last.
* ``Retry`` → ``RetryUntilSuccessful`` around a Fallback that, after a failed attempt, stays
  RUNNING for one tick (py_trees restarts the attempt on the next tick; BT.CPP would restart it
  within the same tick) unless that was the last attempt, counted on the blackboard.
* Leaves become the node types of ``LEAF_MODELS``, declared in ``<TreeNodesModel>`` with the step
  label, skill and constraint text as input ports.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import ParallelPolicy

from doremi_bt.checks import SuccessCheck
from doremi_bt.condition import ConstraintCondition
from doremi_bt.errors import DoremiError
from doremi_bt.plan import Constraint
from doremi_bt.replan import AwaitAnswers, Replan, ReplanAfterStep, ReplanTimer
from doremi_bt.skill import SkillLeaf

# BT.CPP node type: (Action or Condition, its input ports).
LEAF_MODELS: dict[str, tuple[str, tuple[str, ...]]] = {
    "Skill": ("Action", ("skill", "args", "step")),
    "ConstraintHolds": ("Condition", ("constraint", "step")),
    "SuccessCheck": ("Condition", ("constraints", "step", "source")),
    "ReplanAfterStep": ("Action", ("constraints", "step", "source")),
    "Replan": ("Action", ("source", "describe_scene", "describe_scene_on_failure")),
    "ReplanTimer": ("Action", ("period_s",)),
    "AwaitAnswers": ("Action", ("until_s",)),
}

# Leaves that only ever return RUNNING or FAILURE: they may sit before the deciding Parallel child.
NEVER_SUCCEED = (ConstraintCondition, ReplanTimer)


# What an empty py_trees composite returns at once (a plan left with no step is an empty Sequence).
EMPTY_CONTROL = {
    "Sequence": "AlwaysSuccess",
    "ReactiveSequence": "AlwaysSuccess",
    "Fallback": "AlwaysFailure",
    "ReactiveFallback": "AlwaysFailure",
}


class BtcppExportError(DoremiError):
    """A py_trees shape with no tick-for-tick equivalent in BehaviorTree.CPP."""


def _texts(constraints: Iterable[Constraint]) -> str:
    return "; ".join(c.text for c in constraints)


def _step_of(skill: SkillLeaf | None) -> str:
    return skill.step_label if skill is not None else ""


def leaf_ports(leaf: Behaviour) -> tuple[str, dict[str, str]]:
    """The BT.CPP node type of a leaf and the values of its ports."""
    if isinstance(leaf, SkillLeaf):
        return "Skill", {"skill": leaf.skill, "args": ", ".join(leaf.args), "step": leaf.step_label}
    if isinstance(leaf, ConstraintCondition):
        return "ConstraintHolds", {"constraint": leaf.constraint.text, "step": leaf.monitor.step_label}
    if isinstance(leaf, SuccessCheck):
        ports = {"constraints": _texts(leaf.constraints), "step": _step_of(leaf.skill)}
        return "SuccessCheck", {**ports, "source": leaf.source}
    if isinstance(leaf, ReplanAfterStep):
        ports = {"constraints": _texts(leaf.constraints), "step": _step_of(leaf.skill)}
        return "ReplanAfterStep", {**ports, "source": leaf.source}
    if isinstance(leaf, Replan):
        return "Replan", {
            "source": leaf.source,
            "describe_scene": str(leaf.describe_scene).lower(),
            "describe_scene_on_failure": str(leaf.describe_scene_on_failure).lower(),
        }
    if isinstance(leaf, ReplanTimer):
        return "ReplanTimer", {"period_s": f"{leaf.period_s:g}"}
    if isinstance(leaf, AwaitAnswers):
        return "AwaitAnswers", {"until_s": f"{leaf.until_s:.6g}"}
    raise BtcppExportError(f"no BT.CPP node type for leaf {leaf.name!r} ({type(leaf).__name__})")


def _parallel_children(node: py_trees.composites.Parallel) -> tuple[int, list[Behaviour]]:
    """``success_count`` and the children in BT.CPP order (see the module docstring)."""
    policy = node.policy
    children = list(node.children)
    if isinstance(policy, ParallelPolicy.SuccessOnAll):
        return len(children), children
    if isinstance(policy, ParallelPolicy.SuccessOnSelected):
        deciding = [c for c in children if c in policy.children]
    elif isinstance(policy, ParallelPolicy.SuccessOnOne):
        deciding = [c for c in children if not isinstance(c, NEVER_SUCCEED)]
    else:
        raise BtcppExportError(f"parallel {node.name!r}: unknown policy {type(policy).__name__}")
    others = [c for c in children if c not in deciding]
    if len(deciding) != 1 or not all(isinstance(c, NEVER_SUCCEED) for c in others):
        # BT.CPP counts any child's success; py_trees only the selected ones'.
        raise BtcppExportError(
            f"parallel {node.name!r}: exportable only with one child that can succeed, beside "
            f"children that never do; got {[c.name for c in children]}"
        )
    return 1, others + deciding


class _Exporter:
    def __init__(self) -> None:
        self.leaves: list[tuple[ET.Element, Behaviour]] = []
        self.used_types: set[str] = set()
        self.retries = 0

    def element(self, node: Behaviour) -> ET.Element:
        if isinstance(node, py_trees.composites.Parallel):
            success_count, children = _parallel_children(node)
            attributes = {"success_count": str(success_count), "failure_count": "1"}
            return self.control("Parallel", node.name, children, **attributes)
        if isinstance(node, py_trees.composites.Sequence):
            return self.control("Sequence" if node.memory else "ReactiveSequence", node.name, node.children)
        if isinstance(node, py_trees.composites.Selector):
            return self.control("Fallback" if node.memory else "ReactiveFallback", node.name, node.children)
        if isinstance(node, py_trees.decorators.FailureIsSuccess):
            return self.control("ForceSuccess", node.name, node.children)
        if isinstance(node, py_trees.decorators.Inverter):
            return self.control("Inverter", node.name, node.children)
        if isinstance(node, py_trees.decorators.Retry):
            return self.retry(node)
        if node.children:
            raise BtcppExportError(f"no BT.CPP node for {node.name!r} ({type(node).__name__})")
        node_type, ports = leaf_ports(node)
        self.used_types.add(node_type)
        leaf = ET.Element(node_type, {"name": node.name, **ports})
        self.leaves.append((leaf, node))
        return leaf

    def control(self, tag: str, name: str, children: Iterable[Behaviour], **attributes: str) -> ET.Element:
        element = ET.Element(tag, {"name": name, **attributes})
        element.extend(self.element(child) for child in children)
        if not len(element) and tag in EMPTY_CONTROL:
            # BT.CPP refuses a childless control node; py_trees' empty one ends at once.
            ET.SubElement(element, EMPTY_CONTROL[tag])
        return element

    def retry(self, node: py_trees.decorators.Retry) -> ET.Element:
        self.retries += 1
        failures, yielded = f"retry{self.retries}_failures", f"retry{self.retries}_yielded"
        attempts = node.num_failures
        # One tick of RUNNING after a failed attempt, as py_trees' Retry gives before restarting it.
        wait_one_tick = ET.Element("KeepRunningUntilFailure", {"name": "Restart on the next tick"})
        once = ET.SubElement(wait_one_tick, "Sequence")
        ET.SubElement(once, "ScriptCondition", {"code": f"{yielded} == 0"})
        ET.SubElement(once, "Script", {"code": f"{yielded} := 1"})
        on_failure = ET.Element("Sequence", {"name": "Attempt failed"})
        ET.SubElement(on_failure, "Script", {"code": f"{failures} += 1; {yielded} := 0"})
        ET.SubElement(on_failure, "ScriptCondition", {"code": f"{failures} < {attempts}"})
        on_failure.append(wait_one_tick)
        attempt_or_wait = ET.Element("Fallback")
        attempt_or_wait.extend([self.element(node.decorated), on_failure])
        retry = ET.Element("RetryUntilSuccessful", {"num_attempts": str(attempts)})
        retry.append(attempt_or_wait)
        outer = ET.Element("Sequence", {"name": node.name})
        ET.SubElement(outer, "Script", {"code": f"{failures} := 0"})
        outer.append(retry)
        return outer

    def nodes_model(self) -> ET.Element:
        model = ET.Element("TreeNodesModel")
        for node_type in sorted(self.used_types):
            kind, ports = LEAF_MODELS[node_type]
            declared = ET.SubElement(model, kind, {"ID": node_type})
            for port in ports:
                ET.SubElement(declared, "input_port", {"name": port})
        return model


def _export(root: Behaviour, tree_id: str) -> tuple[ET.Element, _Exporter]:
    exporter = _Exporter()
    document = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": tree_id})
    tree = ET.SubElement(document, "BehaviorTree", {"ID": tree_id})
    tree.append(exporter.element(root))
    document.append(exporter.nodes_model())
    return document, exporter


def to_btcpp_xml(root: Behaviour, tree_id: str = "DoReMi") -> str:
    """The tree under ``root`` as BehaviorTree.CPP v4 XML (``<root BTCPP_format="4">``)."""
    document, _ = _export(root, tree_id)
    ET.indent(document)
    return ET.tostring(document, encoding="unicode") + "\n"


def btcpp_leaves(root: Behaviour) -> list[Behaviour]:
    """The py_trees leaves in the order their nodes appear in ``to_btcpp_xml(root)``."""
    _, exporter = _export(root, "tree")
    return [leaf for _, leaf in exporter.leaves]

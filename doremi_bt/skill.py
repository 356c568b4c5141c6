"""Skill leaves: the authoring API for robot skills, their registry, and a conformance check.

A skill leaf reads like any py_trees behaviour:

* the constructor takes only the step's arguments, so a tree can be built and rendered offline;
* ``setup(world=..., clock=..., context=...)`` hands it the world, the sim clock and the run
  context it reports its start and end to (``doremi_bt.context.RunContext``; optional);
* ``start()`` runs when it becomes active, ``update()`` advances **one control period** and
  returns RUNNING, SUCCESS or FAILURE, and never blocks;
* ``halt(new_status)`` leaves the robot safe. The base class calls it exactly once per activation,
  however often py_trees calls ``terminate()`` (py_trees issue #439).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from string import Formatter
from typing import Any, ClassVar

import py_trees
from py_trees.common import Status

from doremi_bt.clock import Clock
from doremi_bt.context import RunContext
from doremi_bt.detector import Verdict
from doremi_bt.errors import DoremiError, UnknownNameError, WorldError
from doremi_bt.facts import Fact, parse_fact
from doremi_bt.plan import ActionTemplate, Constraint, Step

OUTCOMES = {Status.SUCCESS: "succeeded", Status.FAILURE: "failed"}  # any other end: "aborted"


class SkillLeaf(py_trees.behaviour.Behaviour):  # type: ignore[misc]
    """Base class of every skill. Subclasses set ``skill`` and ``template`` and implement ``update``."""

    skill: ClassVar[str] = ""
    template: ClassVar[str] = ""

    def __init__(self, *args: str, step: Step | None = None, name: str | None = None) -> None:
        self.args = tuple(args)
        self.step = step if step is not None else Step(self.skill, self.args)
        super().__init__(name or f"{self.skill}({', '.join(self.args)})")
        # The compiler names the step this leaf runs, e.g. "(2) Place the red block on the brown block".
        self.step_label = self.name
        self.world: Any = None
        self.clock: Clock | None = None
        self.context: RunContext | None = None
        self.started_s: float | None = None
        self._engaged = False

    # -- py_trees hooks (the base class owns these) ------------------------------------------
    def setup(self, **kwargs: Any) -> None:
        world = kwargs.get("world")
        if world is None:
            raise WorldError(f"skill {self.name!r} needs a world: call setup(world=..., clock=...)")
        self.world = world
        self.clock = kwargs.get("clock")
        self.context = kwargs.get("context")

    def initialise(self) -> None:
        if self.world is None:
            raise WorldError(
                f"skill {self.name!r} was ticked before setup(world=...); if {type(self).__name__} "
                "overrides setup(), it must call super().setup(**kwargs)"
            )
        self._engaged = True
        self.started_s = self.clock.now_s if self.clock is not None else None
        if self.context is not None:
            self.context.emit("skill_started", step=self.step_label, skill=self.skill, args=list(self.args))
        self.start()

    def terminate(self, new_status: Status) -> None:
        if not self._engaged:
            return
        self._engaged = False
        self.halt(new_status)
        if self.context is not None:
            self.context.emit("skill_ended", **self._ending(new_status))

    def _ending(self, new_status: Status) -> dict[str, Any]:
        """The ``skill_ended`` event: the outcome and the skill's message. What the robot's state
        is after a failure is the detector's to say (the replan asks it), not the skill's."""
        outcome = OUTCOMES.get(new_status, "aborted")
        fields: dict[str, Any] = {"step": self.step_label, "skill": self.skill, "outcome": outcome}
        if self.feedback_message:
            fields["message"] = self.feedback_message
        return fields

    # -- authoring hooks ----------------------------------------------------------------------
    def start(self) -> None:
        """Begin the skill (plan a motion, reset counters). Must not block."""

    def update(self) -> Status:
        raise NotImplementedError(f"{type(self).__name__} must implement update()")

    def halt(self, new_status: Status) -> None:
        """Leave the robot safe: called once when the skill ends, succeeds, fails or is aborted."""

    def achieves(self) -> frozenset[Fact]:
        """Facts this skill makes true; a constraint stating one is pending until achieved."""
        return frozenset()

    def achieved_facts(self) -> frozenset[Fact]:
        """Facts of ``achieves()`` the skill has made true so far (a pick, once it has grasped).
        By default none until the skill succeeds: such constraints get only the final check."""
        return self.achieves() if self.status == Status.SUCCESS else frozenset()

    def ended_facts(self) -> frozenset[Fact]:
        """Facts this skill has deliberately ended so far (a place releases what it held)."""
        return frozenset()

    @property
    def engaged(self) -> bool:
        """True between ``start()`` and ``halt()``."""
        return self._engaged

    def __repr__(self) -> str:
        return f"{type(self).__name__}{self.args!r}[{self.status.name}]"


def expected_after(constraints: tuple[Constraint, ...], skill: SkillLeaf | None) -> tuple[Constraint, ...]:
    """The constraints that should hold once ``skill`` is over: all but those it ended on purpose
    (after a place, "The robot is holding red block" no longer should)."""
    if skill is None:
        return constraints
    ended = skill.ended_facts()
    return tuple(c for c in constraints if parse_fact(c.text) not in ended)


def yet_to_achieve(fact: Fact | None, skill: SkillLeaf | None) -> bool:
    """``skill`` sets out to make ``fact`` true and has not reported it done: a constraint stating
    it is *pending*."""
    return skill is not None and fact in skill.achieves() and fact not in skill.achieved_facts()


def is_established(fact: Fact | None, skill: SkillLeaf | None) -> bool:
    """``skill`` has not ended ``fact`` and is not yet to achieve it: the plan stated it holds, or
    the skill reports it achieved (docs/detectors.md "Hedged answers")."""
    ended = skill is not None and fact in skill.ended_facts()
    return not ended and not yet_to_achieve(fact, skill)


def holds_on(verdict: Verdict, established: bool) -> bool:
    """The one rule for an answer: a Yes holds, a sure No does not, and a hedged No holds only for
    an established constraint."""
    return verdict.satisfied or (verdict.hedged and established)


def taken_as_holding(constraint: Constraint, verdict: Verdict, skill: SkillLeaf | None) -> bool:
    """How a step judges one constraint on one answer, while its skill runs and at its end
    (``holds_on`` with ``is_established``). The constraint conditions, what a replan hears of them
    and the baselines' step-end checks all judge by this."""
    return holds_on(verdict, is_established(parse_fact(constraint.text), skill))


def template_slots(template: str) -> tuple[str, ...]:
    return tuple(name for _, name, _, _ in Formatter().parse(template) if name)


class SkillRegistry:
    """Skill leaves by name: ``registry.make(step)`` builds the leaf a plan step asks for."""

    def __init__(self, leaves: Sequence[type[SkillLeaf]] = (), name: str = "skills") -> None:
        self.name = name
        self._leaves: dict[str, type[SkillLeaf]] = {}
        for leaf in leaves:
            self.register(leaf)

    def register(self, leaf: type[SkillLeaf]) -> type[SkillLeaf]:
        """Add a leaf class (usable as a decorator); its ``skill`` names it in plans."""
        if not (isinstance(leaf, type) and issubclass(leaf, SkillLeaf)):
            raise DoremiError(f"only SkillLeaf subclasses can be registered, got {leaf!r}")
        if not leaf.skill or not leaf.template:
            raise DoremiError(f"{leaf.__name__} must set class attributes 'skill' and 'template'")
        self._leaves[leaf.skill] = leaf
        return leaf

    def get(self, skill: str) -> type[SkillLeaf]:
        try:
            return self._leaves[skill]
        except KeyError:
            raise UnknownNameError(
                f"unknown skill {skill!r} in {self.name}; known skills: {', '.join(self.names()) or '(none)'}"
            ) from None

    def make(self, step: Step) -> SkillLeaf:
        leaf = self.get(step.skill)
        slots = template_slots(leaf.template)
        if len(step.args) != len(slots):
            raise UnknownNameError(
                f"skill {step.skill!r} takes {len(slots)} argument(s) {slots} as in {leaf.template!r}; "
                f"got {step.args}"
            )
        return leaf(*step.args, step=step)

    def names(self) -> list[str]:
        return sorted(self._leaves)

    def merged(self, *added: Any, name: str | None = None) -> SkillRegistry:
        """A new registry: these skills, then ``added`` ones (registries, leaf classes or lists of
        them); an added skill of the same name replaces the earlier one."""
        leaves: list[type[SkillLeaf]] = list(self)
        for item in added:
            if isinstance(item, SkillRegistry):
                leaves += list(item)
            elif isinstance(item, type):
                leaves.append(item)
            elif isinstance(item, (list, tuple)):
                leaves += list(item)
            else:
                raise DoremiError(f"cannot add {item!r} to {self.name}: give a SkillRegistry or leaf classes")
        extra = [item.name if isinstance(item, SkillRegistry) else "" for item in added]
        return SkillRegistry(leaves, name=name or " + ".join([self.name, *(e for e in extra if e)]))

    def actions(self) -> tuple[ActionTemplate, ...]:
        """The action phrases the plan parser accepts for these skills."""
        return tuple(ActionTemplate(leaf.skill, leaf.template) for leaf in self._leaves.values())

    def __iter__(self) -> Iterator[type[SkillLeaf]]:
        return iter(self._leaves.values())

    def __contains__(self, skill: object) -> bool:
        return skill in self._leaves

    def __repr__(self) -> str:
        return f"SkillRegistry({self.name!r}: {', '.join(self.names())})"


class SkillConformanceError(DoremiError):
    """A skill leaf that breaks the authoring contract; the message lists every broken rule."""


__all__ = [
    "OUTCOMES",
    "SkillConformanceError",
    "SkillLeaf",
    "SkillRegistry",
    "expected_after",
    "template_slots",
]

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
            raise WorldError(f"skill {self.name!r} was ticked before setup(world=...)")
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
        """The ``skill_ended`` event: the outcome, the skill's message, and on a failure what the
        robot's own sensors state (the replan's feedback gives those)."""
        outcome = OUTCOMES.get(new_status, "aborted")
        fields: dict[str, Any] = {"step": self.step_label, "skill": self.skill, "outcome": outcome}
        if self.feedback_message:
            fields["message"] = self.feedback_message
        if outcome == "failed":
            fields["sensed"] = sorted(fact.sentence() for fact in self.sensed_facts())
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

    def sensed_facts(self) -> frozenset[Fact]:
        """Facts the robot's own sensors state now (a suction cup holding nothing). When the skill
        fails, the replan's feedback gives these in place of the detector's view of them."""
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


VALID_STATUSES = (Status.RUNNING, Status.SUCCESS, Status.FAILURE)


def check_skill(
    leaf_cls: type[SkillLeaf],
    *,
    args: Sequence[str] | None = None,
    world: Any = None,
    clock: Any = None,
    max_ticks: int = 50,
    step_world: Any = None,
) -> list[str]:
    """Check a skill leaf class against the authoring contract; return the checks that passed.

    Without a world it checks what needs none: the constructor, renderings and a double
    ``terminate(INVALID)``. With ``world`` (and ``step_world(world)`` to advance it one control
    period, if it needs stepping) it also ticks the leaf and checks every status it returns, that
    ``halt`` runs exactly once however often it is terminated, and that it survives a restart.
    """
    problems: list[str] = []
    passed: list[str] = []
    slots = template_slots(leaf_cls.template)
    sample = tuple(args) if args is not None else tuple(f"sample {s}" for s in slots)

    def check(label: str, ok: bool, detail: str = "") -> None:
        (passed if ok else problems).append(label + ("" if ok or not detail else f": {detail}"))

    check("declares skill and template", bool(leaf_cls.skill and leaf_cls.template))
    try:
        leaf = leaf_cls(*sample)
    except Exception as error:  # the contract under test: the constructor must not need a world
        raise SkillConformanceError(
            f"{leaf_cls.__name__}({sample}) failed without a world: {error!r}"
        ) from error
    check("constructs without a world", True)
    text = py_trees.display.unicode_tree(leaf)
    dot = py_trees.display.dot_tree(leaf).to_string()
    check("renders in text and dot", leaf.name in text and leaf.name in dot, f"name {leaf.name!r} missing")
    try:
        leaf.stop(Status.INVALID)
        leaf.stop(Status.INVALID)
        check("survives terminate(INVALID) twice before setup", True)
    except Exception as error:
        check("survives terminate(INVALID) twice before setup", False, repr(error))

    if world is not None:
        _check_ticking(leaf_cls, sample, world, clock, max_ticks, step_world, check)
    if problems:
        raise SkillConformanceError(f"{leaf_cls.__name__} breaks the skill contract: " + "; ".join(problems))
    return passed


def _check_ticking(
    leaf_cls: type[SkillLeaf],
    sample: tuple[str, ...],
    world: Any,
    clock: Any,
    max_ticks: int,
    step_world: Any,
    check: Any,
) -> None:
    leaf = leaf_cls(*sample)
    halts: list[Status] = []
    original_halt = leaf.halt

    def counting_halt(new_status: Status) -> None:
        halts.append(new_status)
        original_halt(new_status)

    leaf.halt = counting_halt  # type: ignore[method-assign]
    leaf.setup(world=world, clock=clock)
    statuses = []
    for _ in range(max_ticks):
        leaf.tick_once()
        statuses.append(leaf.status)
        if leaf.status != Status.RUNNING:
            break
        if step_world is not None:
            step_world(world)
    bad = [s for s in statuses if s not in VALID_STATUSES]
    check("returns only RUNNING, SUCCESS or FAILURE", not bad, f"returned {bad}")
    leaf.stop(Status.INVALID)
    leaf.stop(Status.INVALID)
    check("halts exactly once per activation", len(halts) == 1, f"halt ran {len(halts)} time(s)")
    leaf.tick_once()
    check("restarts after being stopped", leaf.status in VALID_STATUSES, f"returned {leaf.status}")
    leaf.stop(Status.INVALID)

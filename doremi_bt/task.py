"""Tasks: an instruction, the world it runs in, its skills, its goal check and its ground truth.

A task's ``skills`` are its own registry (the class attribute ``skills = ...``) merged with the
skills added to it without subclassing: installed packages' ``doremi_bt.skills`` entry points
named after the task, ``doremi_bt.registry.SKILLS.register(task_name, registry)``, and
``task.with_skills(registry)``."""

from __future__ import annotations

import copy
from typing import Any, ClassVar

import numpy as np

from doremi_bt import defaults
from doremi_bt.detector import Detector
from doremi_bt.errors import DoremiError
from doremi_bt.planner import Planner
from doremi_bt.registry import SKILLS
from doremi_bt.rule_planner import RulePlanner
from doremi_bt.skill import SkillRegistry
from doremi_bt.world import World


class _MergedSkills:
    """``Task.skills``: the task's own registry merged with the skills added to it by name (entry
    points, ``SKILLS.register``) and, on an instance, by ``with_skills``; an added skill of the same
    name replaces the task's. Read on the class too (``ArmStack.skills.actions()``)."""

    def __get__(self, task: Task | None, owner: type[Task]) -> SkillRegistry:
        own = (task.__dict__.get("_instance_skills") if task is not None else None) or owner._own_skills
        if own is None:
            raise DoremiError(f"{owner.__name__} must set skills = SkillRegistry([...])")
        extra = task.__dict__.get("_extra_skills", ()) if task is not None else ()
        added = [*SKILLS.for_task(owner.name), *extra]
        return own.merged(*added) if added else own

    def __set__(self, task: Task, registry: SkillRegistry) -> None:
        task.__dict__["_instance_skills"] = registry


class Task:
    """Base of every task. Subclasses validate their options in ``__init__`` and build the world."""

    name: ClassVar[str] = ""
    # The world its scenes come from, as ``--world`` names it ("arm", "humanoid"): which bundled
    # detector sees them (a vocabulary cannot tell: the humanoid's includes the arm's words).
    world_name: ClassVar[str] = ""
    # Constraints whose violation does harm within a detector period or two (an obstacle the robot
    # is running into): the episode calls them violated on the first No, whatever confirmations
    # its detector asks for (3 agreeing Nos cost 0.4 s, and at a run's speed that is a collision).
    urgent_constraints: ClassVar[tuple[str, ...]] = ()
    time_limit_s: float = defaults.TIME_LIMIT_S
    # [s] how long the goal must go on holding after the plan ends (0: reaching it is an event)
    settle_s: float = defaults.SETTLE_S
    instruction: str
    _own_skills: ClassVar[SkillRegistry | None] = None

    skills = _MergedSkills()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("skills")
        if isinstance(own, SkillRegistry):  # ``skills = ARM_SKILLS`` in a subclass: its own skills,
            cls._own_skills = own
            delattr(cls, "skills")  # and the merging descriptor above stays the one that answers

    def with_skills(self, *skills: Any) -> Task:
        """A copy of this task with ``skills`` (registries or leaf classes) added to its own."""
        task = copy.copy(self)
        task.__dict__["_extra_skills"] = [*self.__dict__.get("_extra_skills", ()), *skills]
        return task

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> World:
        """A world reset with ``rng``, the episode's world stream (its only source of randomness)."""
        raise NotImplementedError

    def goal_reached(self, world: Any) -> bool:
        raise NotImplementedError

    def goal_shortfall(self, world: Any) -> list[str]:
        """What of the goal does not hold now, in words, for failure reasons ("the green block is
        not on the red block"); empty when it all holds, or when the task cannot say."""
        return []

    def oracle(self, world: Any) -> Detector:
        """The ground-truth detector of this task's world (exact: it draws nothing)."""
        raise NotImplementedError

    def planner(self) -> Planner:
        """The offline default planner."""
        return RulePlanner()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.instruction!r})"

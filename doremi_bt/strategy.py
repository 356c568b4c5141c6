"""Strategies are tree shapes: how a plan's steps become a subtree, and what root sits above it.

The shapes themselves (DoReMi, SayCan, retry, Inner Monologue, periodic) live in ``trees/``;
this module holds the base class and the building blocks they share.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import ParallelPolicy

from doremi_bt.condition import ConstraintCondition, StepMonitor
from doremi_bt.defaults import DETECTOR_PERIOD_S
from doremi_bt.errors import ConfigError
from doremi_bt.plan import Step, render_action
from doremi_bt.skill import SkillLeaf, SkillRegistry


def step_label(step: Step, index: int, skills: SkillRegistry) -> str:
    """The name a step's node carries in dumps: "(2) Place the red block on the brown block"."""
    return f"({index}) {render_action(step, skills.actions())}"


def skill_leaf(step: Step, index: int, skills: SkillRegistry) -> SkillLeaf:
    leaf = skills.make(step)
    leaf.step_label = step_label(step, index, skills)
    return leaf


def monitored_skill(
    step: Step,
    index: int,
    skills: SkillRegistry,
    period_s: float,
    detector_key: str = "detector",
    confirmations: int = 1,
) -> Behaviour:
    """The DoReMi step: a Parallel ticking the skill beside one condition per constraint.

    It fails as soon as any condition fails, which stops the skill with INVALID, and succeeds when
    the skill has succeeded and every condition's final check has (``SuccessOnAll``: a condition
    returns SUCCESS only then, so until then every child is ticked on every tick). With a lagged
    detector the step waits there for verdicts on frames from the skill's success on.
    """
    skill = skill_leaf(step, index, skills)
    if not step.constraints:
        return skill
    monitor = StepMonitor(step.constraints, skill.step_label, period_s, detector_key)
    monitor.skill = skill
    conditions = [ConstraintCondition(c, monitor, confirmations=confirmations) for c in step.constraints]
    return py_trees.composites.Parallel(
        name=skill.step_label,
        policy=ParallelPolicy.SuccessOnAll(synchronise=True),
        children=[skill, *conditions],
    )


class Strategy:
    """Base of every tree shape. Subclasses set ``name`` and ``title`` and build steps and the root."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""

    def __init__(
        self, skills: SkillRegistry, detector_period_s: float = DETECTOR_PERIOD_S, **options: Any
    ) -> None:
        if (
            isinstance(detector_period_s, bool)
            or not isinstance(detector_period_s, (int, float))
            or not (math.isfinite(detector_period_s) and detector_period_s > 0)
        ):
            # inf would never ask the detector: every check silently gone.
            raise ConfigError(
                f"detector_period_s must be > 0 s, got {detector_period_s!r}; accepted: a finite number "
                f"of seconds > 0, e.g. 0.2"
            )
        self.skills = skills
        self.detector_period_s = detector_period_s
        self.configure(**options)

    def configure(self, **options: Any) -> None:
        """Take strategy options; the base accepts none, a subclass names its own."""
        if options:
            named = (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
            parameters = inspect.signature(self.configure).parameters.values()
            accepted = [p.name for p in parameters if p.kind in named]
            raise ConfigError(
                f"strategy {self.name!r} does not take the option(s) {sorted(options)}; "
                f"accepted: {', '.join(accepted) or 'none'}"
            )

    def step_node(self, step: Step, index: int) -> Behaviour:
        raise NotImplementedError

    def plan_tree(self, steps: Sequence[Step], start_index: int = 1) -> Behaviour:
        """The plan subtree: its steps in order."""
        children = [self.step_node(step, i) for i, step in enumerate(steps, start=start_index)]
        return py_trees.composites.Sequence(name="Plan", memory=True, children=children)

    def root(self, plan: Behaviour) -> Behaviour:
        raise NotImplementedError

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(skills={self.skills.name!r}, detector_period_s={self.detector_period_s})"
        )

"""Replanning nodes: they build the planner's feedback from the run context's history and ask it
for a regenerated plan, which is swapped in after the current tick.

Feedback asked of a lagged detector (``RunContext.latency_s``) is about the frame of the tick the
node decided on; the new plan then starts with ``AwaitAnswers``, so the robot acts on it only
once those answers would have arrived."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import py_trees
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S, Clock
from doremi_bt.context import SOURCES, ArrivalClock, ReplanRefused, RunContext
from doremi_bt.detector import Verdict
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.facts import sentence_key
from doremi_bt.feedback import (
    scene_feedback,
    step_failure_feedback,
    step_state_feedback,
    success_check_feedback,
    violation_feedback,
)
from doremi_bt.plan import Constraint, Feedback
from doremi_bt.scene import consistent_scene
from doremi_bt.skill import SkillLeaf, expected_after, taken_as_holding

JUDGED_HOLDING = Verdict(True, 1.0)  # outranks any reading of the object's other places


class ContextNode(py_trees.behaviour.Behaviour):  # type: ignore[misc]
    """A framework node that needs the run context, handed in ``setup(context=...)``."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.context: RunContext | None = None

    def setup(self, **kwargs: Any) -> None:
        self.context = kwargs.get("context")

    def run_context(self) -> RunContext:
        if self.context is None:
            raise DoremiError(f"{self.name!r} needs a run context: set the tree up with setup(context=...)")
        return self.context

    def replan(
        self, feedback: list[Feedback], reason: str, recovery: bool, not_before_s: float | None = None
    ) -> Status:
        """Ask for a new plan: RUNNING while it is swapped in, FAILURE when it is refused; with
        ``not_before_s`` the plan waits until then (the feedback's answers arrive)."""
        try:
            number = self.run_context().request_replan(
                feedback, reason, recovery=recovery, not_before_s=not_before_s
            )
        except ReplanRefused as refusal:
            self.feedback_message = str(refusal)
            return Status.FAILURE
        self.feedback_message = f"replan #{number} ({reason})"
        return Status.RUNNING


def describe_scene(
    context: RunContext, source: str, judged: Iterable[tuple[str, bool]] = ()
) -> Feedback | None:
    """What the detector sees, as the facts it judges true among the world's describable ones,
    each object in one place (``doremi_bt.scene``: the likeliest of its places read true).

    ``judged``: ``(sentence, holds)`` the node has already told the planner (a step's constraint
    taken as holding on a hedged No). A sentence judged holding holds in the description too and
    places its object, so the two never disagree ("holding red" beside "red on the table" had
    Inner Monologue's planner pick the held block again, once a tick, to the time limit)."""
    constraints = list(context.scene_constraints())
    if not constraints:
        return None
    holding = {sentence_key(text) for text, held in judged if held}
    verdicts = context.ask(constraints, source)
    seen = [
        (c, JUDGED_HOLDING if sentence_key(c.text) in holding else v)
        for c, v in zip(constraints, verdicts, strict=True)
    ]
    return scene_feedback(consistent_scene(seen))


def failed_step_feedback(context: RunContext) -> Feedback:
    """Feedback on the step that failed by itself: which one, and what the detector sees now of
    its constraints. Only the run's detector speaks here, so the suction cup's state reaches the
    planner only where the detector routes "holding" to it (``--detector holding=suction,*=vlm``)."""
    history = context.history
    last = history.last
    constraints = list(last.step.constraints) if last is not None else []
    seen: list[tuple[Constraint, bool]] = []
    if constraints and context.has_source("detector"):
        verdicts = context.ask(constraints, "detector", "failed step")
        seen = [(c, v.satisfied) for c, v in zip(constraints, verdicts, strict=True)]
    return step_failure_feedback(history.last_label or "(no step)", seen)


def interrupted_step_feedback(context: RunContext) -> Feedback | None:
    """What the detector sees now of the constraints of a step that was cut off (a periodic replan),
    so the planner knows, e.g., whether the block it was carrying is still held."""
    last = context.history.last
    if last is None or last.outcome != "aborted" or not context.has_source("detector"):
        return None
    constraints = list(last.step.constraints)
    verdicts = context.ask(constraints, "detector", "interrupted step")
    return step_state_feedback((c, v.satisfied) for c, v in zip(constraints, verdicts, strict=True))


class Replan(ContextNode):
    """Ticked when the plan subtree has failed: report why to the planner and swap in a new plan.

    The feedback is the violated constraints ("[Detector feedback: the red block is not on the
    brown block]"), else the failed step, else (a periodic timer ran out) nothing; with
    ``describe_scene`` a scene description from the detector follows. A step that failed by itself
    gets one too (``describe_scene_on_failure``): its failure says the belief is wrong somewhere,
    often outside the step's own constraints (a pick refused because another block is held).
    """

    def __init__(
        self,
        name: str = "Replan",
        describe_scene: bool = False,
        source: str = "detector",
        describe_scene_on_failure: bool = True,
    ) -> None:
        super().__init__(name)
        if source not in SOURCES:
            raise ConfigError(f"feedback source must be one of {SOURCES}, got {source!r}")
        self.describe_scene = describe_scene
        self.describe_scene_on_failure = describe_scene_on_failure
        self.source = source

    def update(self) -> Status:
        context = ArrivalClock(self.run_context())
        history = context.history
        violated = [v.constraint for v in history.unreported_violations()]
        found = violation_feedback(violated, history.latest_verdicts) if violated else None
        feedback = [found] if found is not None else []
        reason = "violation" if feedback else ""
        last = history.last
        if not feedback and last is not None and last.outcome == "failed":
            reason = "step failed"
            feedback.append(failed_step_feedback(context))
        look = self.describe_scene or (self.describe_scene_on_failure and reason == "step failed")
        judged = history.latest_verdicts.items() if violated else ()
        scene = describe_scene(context, self.source, judged) if look else None
        if not reason:
            reason = "periodic"
            # Without a scene description the planner must still hear what the cut-off step left.
            interrupted = interrupted_step_feedback(context) if scene is None else None
            if interrupted is not None:
                feedback.append(interrupted)
        if scene is not None:
            feedback.append(scene)
        return self.replan(feedback, reason, recovery=reason != "periodic", not_before_s=context.arrives_s)


class ReplanAfterStep(ContextNode):
    """Inner Monologue's step end: ask the success detector and describe the scene, then replan.

    ``source`` picks the detector: "detector" (the practical system) or "oracle" (IM-Oracle).
    """

    def __init__(
        self,
        constraints: tuple[Constraint, ...],
        name: str,
        source: str = "detector",
        skill: SkillLeaf | None = None,
    ) -> None:
        super().__init__(name)
        if source not in SOURCES:
            raise ConfigError(f"feedback source must be one of {SOURCES}, got {source!r}")
        self.constraints = constraints
        self.source = source
        self.skill = skill

    def update(self) -> Status:
        context = ArrivalClock(self.run_context())
        # Success is judged on what should hold after the step; the feedback states every
        # constraint, those the skill ended on purpose too (a place: whether the hold is gone).
        expected = expected_after(self.constraints, self.skill)
        verdicts = context.ask(self.constraints, self.source, self.name)
        checked = [
            (c, taken_as_holding(c, v, self.skill)) for c, v in zip(self.constraints, verdicts, strict=True)
        ]
        feedback = [f for f in (success_check_feedback(checked),) if f is not None]
        scene = describe_scene(context, self.source, ((c.text, held) for c, held in checked))
        if scene is not None:
            feedback.append(scene)
        failed = any(not held for c, held in checked if c in expected)
        reason = "step end: success check failed" if failed else "step end"
        status = self.replan(feedback, reason, recovery=failed, not_before_s=context.arrives_s)
        if status == Status.RUNNING:
            self.feedback_message = "replanning after the step"
        return status


class ReplanTimer(py_trees.behaviour.Behaviour):  # type: ignore[misc]
    """RUNNING for ``period_s`` of sim time after it starts, then FAILURE, to force a replan."""

    def __init__(self, period_s: float, name: str | None = None) -> None:
        if not period_s > 0:
            raise ConfigError(f"replan period must be > 0 s, got {period_s!r}")
        super().__init__(name or f"Every {period_s:g} s")
        self.period_s = period_s
        self.clock: Clock | None = None
        self.started_s = 0.0

    def setup(self, **kwargs: Any) -> None:
        self.clock = kwargs.get("clock")

    def initialise(self) -> None:
        if self.clock is None:
            raise DoremiError(f"{self.name!r} needs setup(clock=...)")
        self.started_s = self.clock.now_s

    def update(self) -> Status:
        assert self.clock is not None
        if self.clock.now_s - self.started_s >= self.period_s - TIME_EPSILON_S:
            self.feedback_message = "time to replan"
            return Status.FAILURE
        return Status.RUNNING


class AwaitAnswers(ContextNode):
    """RUNNING until ``until_s`` of sim time, then SUCCESS: a plan's first node while the detector
    answers that its feedback came from are still on their way."""

    def __init__(self, until_s: float, name: str | None = None) -> None:
        super().__init__(name or f"Await the detector's answers until {until_s:.2f} s")
        self.until_s = until_s

    def update(self) -> Status:
        if self.run_context().now_s >= self.until_s - TIME_EPSILON_S:
            self.feedback_message = "answers arrived"
            return Status.SUCCESS
        self.feedback_message = f"awaiting answers until {self.until_s:.2f} s"
        return Status.RUNNING

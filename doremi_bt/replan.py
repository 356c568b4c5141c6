"""Replanning nodes: they call the planner again with feedback and have the episode swap the
regenerated plan subtree in after the current tick."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import py_trees
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S, Clock
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.facts import as_clause, negate_sentence
from doremi_bt.plan import Constraint, Feedback
from doremi_bt.skill import SkillLeaf, expected_after

if TYPE_CHECKING:
    from doremi_bt.episode import Episode


class EpisodeNode(py_trees.behaviour.Behaviour):  # type: ignore[misc]
    """A framework node that needs the running episode, handed in ``setup(episode=...)``."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.episode: Episode | None = None

    def setup(self, **kwargs: Any) -> None:
        self.episode = kwargs.get("episode")

    def running_episode(self) -> Episode:
        if self.episode is None:
            raise DoremiError(f"{self.name!r} needs an episode: set the tree up with setup(episode=...)")
        return self.episode


class Replan(EpisodeNode):
    """Ticked when the plan subtree has failed: report why to the planner and swap in a new plan.

    The feedback is the violated constraints ("[Detector feedback: the red block is not on the
    brown block]"), else the failed step, else (a periodic timer ran out) nothing but, with
    ``describe_scene``, a scene description from the detector.
    """

    def __init__(self, name: str = "Replan", describe_scene: bool = False, source: str = "detector") -> None:
        super().__init__(name)
        self.describe_scene = describe_scene
        self.source = source

    def update(self) -> Status:
        episode = self.running_episode()
        feedback = list(episode.violation_feedback())
        reason = "violation" if feedback else ""
        last = episode.history[-1] if episode.history else None
        if not feedback and last is not None and last.outcome == "failed":
            reason = "step failed"
            feedback.append(episode.step_failure_feedback())
        if not reason:
            reason = "periodic"
        if self.describe_scene:
            scene = episode.scene_description(self.source)
            if scene is not None:
                feedback.append(scene)
        if not episode.replan(feedback, reason, recovery=reason != "periodic"):
            self.feedback_message = episode.failure_reason or "replanning refused"
            return Status.FAILURE
        self.feedback_message = f"replan #{episode.replans} ({reason})"
        return Status.RUNNING


class ReplanAfterStep(EpisodeNode):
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
        if source not in ("detector", "oracle"):
            raise ConfigError(f"feedback source must be 'detector' or 'oracle', got {source!r}")
        self.constraints = constraints
        self.source = source
        self.skill = skill

    def update(self) -> Status:
        episode = self.running_episode()
        constraints = expected_after(self.constraints, self.skill)
        verdicts = episode.ask(constraints, self.source, self.name)
        failed = [c for c, v in zip(constraints, verdicts, strict=True) if not v.satisfied]
        feedback: list[Feedback] = []
        if constraints:
            texts = [negate_sentence(c.text) if c in failed else as_clause(c.text) for c in constraints]
            feedback.append(Feedback(", ".join(texts), "Success detector"))
        scene = episode.scene_description(self.source)
        if scene is not None:
            feedback.append(scene)
        if not episode.replan(
            feedback, "step end" if not failed else "step end: success check failed", recovery=bool(failed)
        ):
            self.feedback_message = episode.failure_reason or "replanning refused"
            return Status.FAILURE
        self.feedback_message = "replanning after the step"
        return Status.RUNNING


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

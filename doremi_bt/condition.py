"""Constraint-condition leaves: watch a step's constraints through a detector while its skill runs.

All condition leaves of one step share a ``StepMonitor``, which asks the detector about **all** of
the step's constraints in one call, at most once per period (Δt, default 0.2 s of sim time), and
holds the last verdicts between queries.

A condition returns RUNNING while its constraint holds and FAILURE when it is violated, so the
``Parallel`` above it aborts the skill. Constraints that state what the skill itself achieves
(``SkillLeaf.achieves()``: "The robot is holding red block" for a pick) are *pending* until the
skill reports it has done so (``SkillLeaf.achieved_facts()``: the pick has grasped), then watched,
and checked once more when the skill reports success. Pending on the skill's word rather than on a
first "Yes" keeps one false positive of a noisy detector from arming the constraint early.
Constraints the skill ends on purpose (a place releasing its block) stop being watched from then.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import py_trees
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S
from doremi_bt.context import SOURCES, RunContext
from doremi_bt.defaults import DETECTOR_PERIOD_S
from doremi_bt.detector import Verdict
from doremi_bt.errors import DoremiError
from doremi_bt.facts import parse_fact
from doremi_bt.history import Violation
from doremi_bt.plan import Constraint
from doremi_bt.skill import SkillLeaf


class StepMonitor:
    """Asks the detector about every constraint of one step, in one call, once per period."""

    def __init__(
        self,
        constraints: Sequence[Constraint],
        step_label: str,
        period_s: float = DETECTOR_PERIOD_S,
        detector_key: str = "detector",
    ) -> None:
        if not period_s > 0:
            raise DoremiError(f"detector period must be > 0 s, got {period_s!r}")
        if detector_key not in SOURCES:
            raise DoremiError(f"detector_key must be one of {SOURCES}, got {detector_key!r}")
        self.constraints = tuple(constraints)
        self.step_label = step_label
        self.period_s = period_s
        self.detector_key = detector_key
        self.skill: SkillLeaf | None = None
        self.context: RunContext | None = None
        self.queries = 0
        self.last_query_s: float | None = None
        self.next_due_s: float | None = None  # [s] sim time of the next periodic query
        self.verdicts: dict[Constraint, Verdict] = {}
        self.detector_confirmations = 1

    def bind(self, **kwargs: Any) -> None:
        context = kwargs.get("context")
        if not isinstance(context, RunContext):
            raise DoremiError(
                f"constraint monitor of {self.step_label!r} needs setup(context=...) with a RunContext "
                f"(doremi_bt.context); got {type(context).__name__} among {sorted(kwargs)}"
            )
        if not context.has_source(self.detector_key):
            raise DoremiError(
                f"constraint monitor of {self.step_label!r} needs a {self.detector_key}; the run has none"
            )
        self.context = context
        # A detector that misreads single frames may ask for agreeing "No" answers before a
        # violation counts (``confirmations``, e.g. the bundled VLM's 3).
        self.detector_confirmations = context.confirmations(self.detector_key)

    @property
    def now_s(self) -> float:
        if self.context is None:
            raise DoremiError(f"constraint monitor of {self.step_label!r} was ticked before setup()")
        return self.context.now_s

    def verdict(self, constraint: Constraint, *, final: bool = False) -> Verdict:
        """The latest verdict on ``constraint``, asking the detector when a period is due.

        ``final`` asks now even between periods (a skill just finished, or just achieved what a
        constraint states), unless the detector was asked at this very instant. Such extra
        queries leave the periodic schedule where it was.
        """
        now = self.now_s
        if self.next_due_s is None or now >= self.next_due_s - TIME_EPSILON_S:
            self._query(now)
            start = now if self.next_due_s is None else self.next_due_s
            periods = int((now - start + TIME_EPSILON_S) // self.period_s) + 1
            self.next_due_s = start + periods * self.period_s
        elif final and self.last_query_s is not None and abs(now - self.last_query_s) > TIME_EPSILON_S:
            self._query(now)
        return self.verdicts[constraint]

    def _query(self, now: float) -> None:
        assert self.context is not None
        verdicts = self.context.ask(self.constraints, self.detector_key, self.step_label)
        self.queries += 1
        self.last_query_s = now
        self.verdicts = dict(zip(self.constraints, verdicts, strict=True))

    def __repr__(self) -> str:
        return (
            f"StepMonitor({self.step_label!r}, {len(self.constraints)} constraints, period_s={self.period_s})"
        )


class ConstraintCondition(py_trees.behaviour.Behaviour):  # type: ignore[misc]
    """RUNNING while its constraint holds, FAILURE (and a recorded violation) when it does not."""

    def __init__(
        self, constraint: Constraint, monitor: StepMonitor, name: str | None = None, confirmations: int = 1
    ) -> None:
        if not (isinstance(confirmations, int) and confirmations >= 1):
            raise DoremiError(f"confirmations must be an integer >= 1, got {confirmations!r}")
        super().__init__(name or f"{constraint.text}?")
        self.constraint = constraint
        self.monitor = monitor
        self.fact = parse_fact(constraint.text)
        # Consecutive "No" answers needed to call a violation: 1 is the paper; 2 rides out a noisy
        # detector's single false negative at the cost of one more period of reaction time. The
        # detector may ask for more; a final check (the skill has just succeeded) takes one answer.
        self.confirmations = confirmations
        self.violation: Violation | None = None
        self._was_pending = False
        self._noes: list[float] = []  # [s] times of the consecutive No answers seen

    def setup(self, **kwargs: Any) -> None:
        self.monitor.bind(**kwargs)

    def initialise(self) -> None:
        self.violation = None
        self._was_pending = self._pending(self.monitor.skill)
        self._noes = []

    def _pending(self, skill: SkillLeaf | None) -> bool:
        """The skill has yet to achieve what this constraint states."""
        if skill is None or self.fact is None or self.fact not in skill.achieves():
            return False
        return self.fact not in skill.achieved_facts()

    def update(self) -> Status:
        skill = self.monitor.skill
        if skill is not None:
            if skill.status == Status.FAILURE:
                self.feedback_message = "skill failed by itself"
                return Status.RUNNING
            if self.fact is not None and self.fact in skill.ended_facts():
                self.feedback_message = "ended by the skill"
                return Status.RUNNING
        final = skill is not None and skill.status == Status.SUCCESS
        pending = self._pending(skill)
        # Just achieved: the held verdict predates it, so ask afresh.
        armed_now = self._was_pending and not pending
        self._was_pending = pending
        verdict = self.monitor.verdict(self.constraint, final=final or armed_now)
        if verdict.satisfied:
            self._noes = []
            self.feedback_message = f"holds: {verdict}"
            return Status.RUNNING
        if pending and not final:
            self.feedback_message = f"pending: {verdict}"
            return Status.RUNNING
        answered_s = self.monitor.last_query_s
        if answered_s is not None and answered_s not in self._noes:
            self._noes.append(answered_s)
        needed = max(self.confirmations, self.monitor.detector_confirmations)
        if len(self._noes) < needed and not final:
            self.feedback_message = f"unconfirmed ({len(self._noes)}/{needed}): {verdict}"
            return Status.RUNNING
        self.violation = Violation(self.constraint.text, self.monitor.now_s, self.monitor.step_label)
        self.feedback_message = f"violated: {verdict}"
        assert self.monitor.context is not None
        # Every constraint's latest verdict, those the skill ended on purpose too: after a place
        # released its block, "the robot is not holding red block" is what the planner must hear.
        latest = {c.text: v.satisfied for c, v in self.monitor.verdicts.items()}
        self.monitor.context.emit(
            "violation", step=self.violation.step, constraint=self.violation.constraint, latest=latest
        )
        return Status.FAILURE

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

A constraint is *established* from the step's start when the step did not set out to achieve it
(the plan states it holds: a lower pair of the tower while the next block is placed), and
otherwise from the moment the skill reports it achieved. A hedged "No" (``Verdict.hedged``: the
detector was unsure) does not overturn an established constraint, in the watch or in the final
check; a sure "No" does (``doremi_bt.skill.taken_as_holding``, which the replan's view of the
step and the baselines' step-end checks share). The skill's report counts as evidence: with the
bundled VLM, a block that really fell read sure at the place's end every time it was measured,
while a third of the misreads of a block placed right were unsure (docs/detectors.md, "Hedged
answers").

A detector may answer late (``RunContext.latency_s``: a VLM at 1 Hz, a cloud model): a verdict
then carries the time of the frame it judges, at most one query is awaited per step, and a
condition never acts on a verdict about a frame from before its watch began (the step's start,
the moment its constraint was achieved, the skill's success for the final check). When the skill
succeeds, each condition returns SUCCESS once a verdict on a frame from that moment on says its
constraint holds, so the step (a ``SuccessOnAll`` Parallel) waits for the final answers.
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
from doremi_bt.skill import SkillLeaf, holds_on, taken_as_holding, yet_to_achieve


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
        self.last_query_s: float | None = None  # [s] frame time of the latest query asked
        self.next_due_s: float | None = None  # [s] sim time of the next periodic query
        self.verdicts: dict[Constraint, Verdict] = {}  # the latest answers that have arrived
        self.verdicts_frame_s: float | None = None  # [s] the frame those answers judge
        self.detector_confirmations: dict[Constraint, int] = dict.fromkeys(self.constraints, 1)
        self.latency_s = 0.0
        # A query asked but not answered yet: (frame time, arrival time, its verdicts).
        self._in_flight: tuple[float, float, dict[Constraint, Verdict]] | None = None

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
        self.detector_confirmations = {
            c: context.confirmations(self.detector_key, c) for c in self.constraints
        }
        self.latency_s = context.latency_s(self.detector_key)

    @property
    def now_s(self) -> float:
        if self.context is None:
            raise DoremiError(f"constraint monitor of {self.step_label!r} was ticked before setup()")
        return self.context.now_s

    def verdict(
        self,
        constraint: Constraint,
        *,
        since_s: float | None = None,
        want_s: float | None = None,
    ) -> Verdict | None:
        """The latest verdict on ``constraint`` about a frame from ``since_s`` on (its frame time is
        ``verdicts_frame_s``), or ``None`` while none has arrived; the detector is asked when a
        period is due and nothing is in flight.

        With ``want_s`` (a skill just finished, or just achieved what a constraint states) it is
        also asked between periods when neither the arrived answers nor the one in flight judge a
        frame from ``want_s`` on; the query in flight is then dropped (cancelled, so one at most is
        awaited), since its older frame cannot answer what is wanted. Such extra queries leave the
        periodic schedule where it was. Once the skill has succeeded the periodic queries stop: the
        final check needs one frame from that moment on, and ``want_s`` asks for it.
        """
        want_s = since_s if want_s is None else want_s
        now = self.now_s
        self._receive(now)
        due = self.next_due_s is None or now >= self.next_due_s - TIME_EPSILON_S
        periodic = self.skill is None or self.skill.status != Status.SUCCESS
        if periodic and due and self._in_flight is None:
            self._query(now)
            start = now if self.next_due_s is None else self.next_due_s
            periods = int((now - start + TIME_EPSILON_S) // self.period_s) + 1
            self.next_due_s = start + periods * self.period_s
        elif want_s is not None and not self._judges_since(want_s) and not self._in_flight_judges(want_s):
            self._query(now)
        self._receive(now)
        if not self.verdicts or not self._judges_since(since_s):
            return None
        return self.verdicts[constraint]

    def _in_flight_judges(self, since_s: float) -> bool:
        return self._in_flight is not None and self._in_flight[0] >= since_s - TIME_EPSILON_S

    def _judges_since(self, since_s: float | None) -> bool:
        if since_s is None:
            return True
        return self.verdicts_frame_s is not None and self.verdicts_frame_s >= since_s - TIME_EPSILON_S

    def _query(self, now: float) -> None:
        assert self.context is not None
        verdicts = self.context.ask(self.constraints, self.detector_key, self.step_label)
        self.queries += 1
        self.last_query_s = now
        self._in_flight = (now, now + self.latency_s, dict(zip(self.constraints, verdicts, strict=True)))

    def believed(self, constraint: Constraint) -> bool:
        """Whether the step takes ``constraint`` as holding on its latest answer (what a replan
        hears): ``taken_as_holding``."""
        return taken_as_holding(constraint, self.verdicts[constraint], self.skill)

    def _receive(self, now: float) -> None:
        """Hand over the answers in flight once their arrival time has come."""
        if self._in_flight is not None and now >= self._in_flight[1] - TIME_EPSILON_S:
            self.verdicts_frame_s, _, self.verdicts = self._in_flight
            self._in_flight = None

    def __repr__(self) -> str:
        return (
            f"StepMonitor({self.step_label!r}, {len(self.constraints)} constraints, period_s={self.period_s})"
        )


class ConstraintCondition(py_trees.behaviour.Behaviour):  # type: ignore[misc]
    """RUNNING while its constraint holds, FAILURE (and a recorded violation) when it does not;
    SUCCESS once the skill has succeeded and a verdict from then on says the constraint holds."""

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
        self._noes: list[float] = []  # [s] frame times of the consecutive No answers seen
        self._since_s = 0.0  # [s] the watch began: older frames say nothing about it
        self._final_since_s: float | None = None  # [s] the skill succeeded: the final check's frames

    def setup(self, **kwargs: Any) -> None:
        self.monitor.bind(**kwargs)

    def initialise(self) -> None:
        self.violation = None
        self._was_pending = yet_to_achieve(self.fact, self.monitor.skill)
        self._noes = []
        self._since_s = self.monitor.now_s
        self._final_since_s = None

    def update(self) -> Status:
        skill = self.monitor.skill
        now = self.monitor.now_s
        if skill is not None:
            if skill.status == Status.FAILURE:
                self.feedback_message = "skill failed by itself"
                return Status.RUNNING
            if self.fact is not None and self.fact in skill.ended_facts():
                self.feedback_message = "ended by the skill"
                return Status.SUCCESS if skill.status == Status.SUCCESS else Status.RUNNING
        pending = yet_to_achieve(self.fact, skill)
        if self._was_pending and not pending:
            self._since_s = now  # just achieved: the verdicts so far predate it
        self._was_pending = pending
        if skill is not None and skill.status == Status.SUCCESS and self._final_since_s is None:
            self._final_since_s = now  # the final check needs a frame from the skill's success on
        want_s = self._final_since_s if self._final_since_s is not None else self._since_s
        verdict = self.monitor.verdict(self.constraint, since_s=self._since_s, want_s=want_s)
        if verdict is None:
            self.feedback_message = f"awaiting a verdict on a frame from {self._since_s:.2f} s on"
            return Status.RUNNING
        frame_s = self.monitor.verdicts_frame_s
        assert frame_s is not None
        # A verdict about a frame from the skill's success on is the final check: one answer decides.
        final = self._final_since_s is not None and frame_s >= self._final_since_s - TIME_EPSILON_S
        # Not ended (that returned above), so established exactly when no longer pending.
        if holds_on(verdict, established=not pending):
            self._noes = []
            if self._final_since_s is not None and not final:
                self.feedback_message = f"awaiting the final verdict (held at {frame_s:.2f} s: {verdict})"
                return Status.RUNNING
            self.feedback_message = f"holds: {verdict}"
            return Status.SUCCESS if final else Status.RUNNING
        if pending and not final:
            self.feedback_message = f"pending: {verdict}"
            return Status.RUNNING
        if frame_s not in self._noes:
            self._noes.append(frame_s)
        needed = max(self.confirmations, self.monitor.detector_confirmations[self.constraint])
        if len(self._noes) < needed and not final:
            self.feedback_message = f"unconfirmed ({len(self._noes)}/{needed}): {verdict}"
            return Status.RUNNING
        self.violation = Violation(self.constraint.text, self.monitor.now_s, self.monitor.step_label)
        self.feedback_message = f"violated: {verdict}"
        assert self.monitor.context is not None
        # Every constraint's latest verdict, those the skill ended on purpose too: after a place
        # released its block, "the robot is not holding red block" is what the planner must hear.
        latest = {c.text: self.monitor.believed(c) for c in self.monitor.verdicts}
        self.monitor.context.emit(
            "violation", step=self.violation.step, constraint=self.violation.constraint, latest=latest
        )
        return Status.FAILURE

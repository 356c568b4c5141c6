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
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import py_trees
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S, Clock
from doremi_bt.detector import Detector, Verdict, to_verdicts
from doremi_bt.errors import DetectorError, DoremiError
from doremi_bt.facts import parse_fact
from doremi_bt.plan import Constraint

if TYPE_CHECKING:
    from doremi_bt.episode import Episode
    from doremi_bt.skill import SkillLeaf

DEFAULT_PERIOD_S = 0.2


@dataclass(frozen=True)
class Violation:
    """A constraint the detector found violated: what, when (sim s) and during which step."""

    constraint: str
    t_s: float
    step: str


def ask_detector(
    detector: Detector, world: Any, constraints: Sequence[Constraint], purpose: str, now_s: float
) -> list[Verdict]:
    """One detector call on the world's current observation; whatever goes wrong becomes a
    ``DetectorError`` that names the detector, what it was asked for, and when."""
    observation = world.observe() if hasattr(world, "observe") else world
    try:
        return to_verdicts(detector.detect(observation, constraints), constraints)
    except DetectorError as error:
        raise DetectorError(f"{error} (while checking {purpose!r} at t={now_s:.2f} s)") from error
    except Exception as error:  # any detector bug becomes a clear, attributable error
        raise DetectorError(
            f"detector {type(detector).__name__} raised {error!r} while checking {purpose!r} "
            f"at t={now_s:.2f} s on {[c.text for c in constraints]}"
        ) from error


class StepMonitor:
    """Asks the detector about every constraint of one step, in one call, once per period."""

    def __init__(
        self,
        constraints: Sequence[Constraint],
        step_label: str,
        period_s: float = DEFAULT_PERIOD_S,
        detector_key: str = "detector",
    ) -> None:
        if not period_s > 0:
            raise DoremiError(f"detector period must be > 0 s, got {period_s!r}")
        self.constraints = tuple(constraints)
        self.step_label = step_label
        self.period_s = period_s
        self.detector_key = detector_key
        self.skill: SkillLeaf | None = None
        self.detector: Detector | None = None
        self.world: Any = None
        self.clock: Clock | None = None
        self.episode: Episode | None = None
        self.queries = 0
        self.last_query_s: float | None = None
        self.next_due_s: float | None = None  # [s] sim time of the next periodic query
        self.verdicts: dict[Constraint, Verdict] = {}
        self.detector_confirmations = 1

    def bind(self, **kwargs: Any) -> None:
        detector = kwargs.get(self.detector_key)
        clock = kwargs.get("clock")
        if detector is None or clock is None:
            raise DoremiError(
                f"constraint monitor of {self.step_label!r} needs setup({self.detector_key}=..., clock=...); "
                f"got {sorted(kwargs)}"
            )
        self.detector, self.clock = detector, clock
        # A detector that misreads single frames may ask for agreeing "No" answers before a
        # violation counts (``confirmations``, e.g. the bundled VLM's 3).
        asked = getattr(detector, "confirmations", 1)
        if not (isinstance(asked, int) and asked >= 1):
            raise DoremiError(
                f"detector {type(detector).__name__} asks for confirmations={asked!r}; "
                "accepted: an integer >= 1"
            )
        self.detector_confirmations = asked
        self.world = kwargs.get("world")
        self.episode = kwargs.get("episode")

    def verdict(self, constraint: Constraint, *, final: bool = False) -> Verdict:
        """The latest verdict on ``constraint``, asking the detector when a period is due.

        ``final`` asks now even between periods (a skill just finished, or just achieved what a
        constraint states), unless the detector was asked at this very instant. Such extra
        queries leave the periodic schedule where it was.
        """
        if self.clock is None or self.detector is None:
            raise DoremiError(f"constraint monitor of {self.step_label!r} was ticked before setup()")
        now = self.clock.now_s
        if self.next_due_s is None or now >= self.next_due_s - TIME_EPSILON_S:
            self._query(now)
            start = now if self.next_due_s is None else self.next_due_s
            periods = int((now - start + TIME_EPSILON_S) // self.period_s) + 1
            self.next_due_s = start + periods * self.period_s
        elif final and self.last_query_s is not None and abs(now - self.last_query_s) > TIME_EPSILON_S:
            self._query(now)
        return self.verdicts[constraint]

    def _query(self, now: float) -> None:
        assert self.detector is not None
        verdicts = ask_detector(self.detector, self.world, self.constraints, self.step_label, now)
        self.queries += 1
        self.last_query_s = now
        self.verdicts = dict(zip(self.constraints, verdicts, strict=True))
        if self.episode is not None:
            self.episode.record_query(self.step_label, self.constraints, verdicts, self.detector_key)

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
        assert self.monitor.clock is not None
        self.violation = Violation(self.constraint.text, self.monitor.clock.now_s, self.monitor.step_label)
        self.feedback_message = f"violated: {verdict}"
        if self.monitor.episode is not None:
            ended = skill.ended_facts() if skill is not None else frozenset()  # no longer meant to hold
            verdicts = self.monitor.verdicts.items()
            context = {c.text: v.satisfied for c, v in verdicts if parse_fact(c.text) not in ended}
            self.monitor.episode.record_violation(self.violation, context)
        return Status.FAILURE

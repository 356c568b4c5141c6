"""An episode: the task, world, planner, detector and tree of one run, and the loop that runs it.

``Episode.build()`` plans and compiles the tree; ``Episode.tick()`` ticks it once and
``Episode.step_world()`` advances the world and the clock by one control period, so a test can
drive an episode tick by tick. ``Episode.run()`` does both until the episode ends.

The episode is the tree's ``RunContext`` (``doremi_bt.context``): nodes ask the detector, emit
events and request replans through it. What they emit is observed by the ``History`` (what the
planner is told) and the ``RecordBuilder`` (the figures).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from doremi_bt import defaults
from doremi_bt.clock import TIME_EPSILON_S, Clock, SimClock
from doremi_bt.context import SOURCES, ReplanRefused, query_event
from doremi_bt.detector import Detector, Verdict, ask_detector, detector_confirmations, detector_latency
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.events import EventLog
from doremi_bt.facts import sentence_key
from doremi_bt.history import History, Violation
from doremi_bt.no_progress import NoProgressGuard, progress_note
from doremi_bt.plan import Constraint, Feedback, Step, render_action, render_plan
from doremi_bt.planner import Planner, rollout
from doremi_bt.record import EpisodeRecord, RecordBuilder
from doremi_bt.replan import AwaitAnswers
from doremi_bt.skill import SkillLeaf
from doremi_bt.strategy import Strategy, step_label
from doremi_bt.tree import STATUS_LETTER, EpisodeTree, pre_order
from doremi_bt.truth import Judgement, TruthWatch
from doremi_bt.world import Disturbance, World, require_world

# Keyed by identity: an Enum member's __hash__ is Python code, and this runs every tick.
_LETTER_OF_STATUS_ID = {id(status): letter for status, letter in STATUS_LETTER.items()}

__all__ = ["Episode", "EpisodeLimits", "EpisodeRecord"]


@dataclass(frozen=True)
class EpisodeLimits:
    """Bounds of one episode: control period (None: the world's), time limit, replanning budget,
    and how long the goal must go on holding after the plan ends (``settle_s``, the robot idle)."""

    control_dt_s: float | None = None
    time_limit_s: float = defaults.TIME_LIMIT_S
    max_replans: int = defaults.MAX_REPLANS
    max_plan_steps: int = defaults.MAX_PLAN_STEPS
    settle_s: float = defaults.SETTLE_S
    max_repeats: int = defaults.MAX_REPEATS  # a step failing the same way, nothing changed

    def __post_init__(self) -> None:
        if self.control_dt_s is not None and not 0 < self.control_dt_s <= 1.0:
            raise ConfigError(f"control_dt_s must be in (0, 1] s, got {self.control_dt_s!r}")
        if not self.time_limit_s > 0:
            raise ConfigError(f"time_limit_s must be > 0 s, got {self.time_limit_s!r}")
        if not (isinstance(self.max_replans, int) and self.max_replans >= 0):
            raise ConfigError(f"max_replans must be an integer >= 0, got {self.max_replans!r}")
        if not (isinstance(self.max_plan_steps, int) and self.max_plan_steps >= 1):
            raise ConfigError(f"max_plan_steps must be an integer >= 1, got {self.max_plan_steps!r}")
        if not (isinstance(self.max_repeats, int) and self.max_repeats >= 1):
            raise ConfigError(f"max_repeats must be an integer >= 1, got {self.max_repeats!r}")
        if not 0 <= self.settle_s <= 60:
            raise ConfigError(f"settle_s must be in [0, 60] s, got {self.settle_s!r}")


class Episode:
    """One run of a task under a strategy; the run context every node of its tree is set up with."""

    def __init__(
        self,
        *,
        task: str,
        world: World,
        planner: Planner,
        strategy: Strategy,
        detector: Detector | None = None,
        oracle: Detector | None = None,
        clock: Clock | None = None,
        limits: EpisodeLimits | None = None,
        events: EventLog | None = None,
        seed: int | None = None,
        task_name: str | None = None,
        goal_check: Callable[[World], bool] | None = None,
        goal_shortfall: Callable[[World], Sequence[str]] | None = None,
        urgent_constraints: Sequence[str] = (),
    ) -> None:
        require_world(world)
        self.task = task
        # The task's ``urgent_constraints``: one "No" makes their violation, from any detector.
        self.urgent = frozenset(sentence_key(text) for text in urgent_constraints)
        self.world = world
        self.planner = planner
        self.strategy = strategy
        self.detector = detector
        self.oracle = oracle
        limits = limits or EpisodeLimits()
        if limits.control_dt_s is None:
            limits = dataclasses.replace(limits, control_dt_s=world.control_dt_s)
        assert limits.control_dt_s is not None
        self.limits = limits
        self.control_dt_s: float = limits.control_dt_s
        self.clock: Clock = clock if clock is not None else SimClock(self.control_dt_s)
        self.events = events if events is not None else EventLog()
        self.seed = seed
        self.goal_check = goal_check
        self.goal_shortfall = goal_shortfall  # what of the goal is missing, for failure reasons
        self.history = History()
        self.recorder = RecordBuilder(task_name or task, strategy.name, seed)
        self.no_progress = NoProgressGuard()
        self._replanned_at = 0  # history entries before the last replan
        self.recoveries = 0  # recovery replans, against the budget
        self.failure_reason: str | None = None
        self.finished = False
        self.success = False
        self.tree: EpisodeTree | None = None
        self._seen_disturbances = 0
        self._nodes: list[Behaviour] = []
        self._plan_done_s: float | None = None  # [s] when the tree succeeded; the goal then settles
        self._pending_recorded = False
        # The current plan's steps by label, and those done: the truth watch follows only the
        # constraints of steps still ahead (a done step's constraint can no longer be violated).
        self._plan_ahead: dict[str, Step] = {}
        self._done_labels: set[str] = set()
        # Ground truth beside the detector, for the latency and false-abort figures.
        self.truth = TruthWatch(oracle, world) if oracle is not None else None
        self._last_judgement: tuple[float, Judgement | None] | None = None

    # -- the figures, as the record builder keeps them ------------------------------------------
    @property
    def replans(self) -> int:
        return self.recorder.record.replans

    @property
    def aborts(self) -> int:
        return self.recorder.record.aborts

    @property
    def detector_queries(self) -> int:
        return self.recorder.record.detector_queries

    @property
    def violations(self) -> list[Violation]:
        return self.history.violations

    # -- building and running -----------------------------------------------------------------
    def setup_kwargs(self) -> dict[str, Any]:
        return {"world": self.world, "clock": self.clock, "context": self}

    def build(self) -> EpisodeTree:
        """Plan, compile and set up the tree (the planner is asked for the whole first plan)."""
        steps = self._plan(())
        plan = self._compile(steps, 1)
        self.tree = EpisodeTree(self.strategy.root(plan), plan)
        self.tree.plan_changed.append(lambda tree, reason: self._log_tree(reason))
        self.tree.setup(**self.setup_kwargs())
        self.emit("plan", reason="start", plan=render_plan(steps, 1, self.strategy.skills.actions()))
        self._log_tree("start")
        return self.tree

    def tick(self) -> bool:
        """Tick the tree once; return True when the episode has ended."""
        if self.tree is None:
            self.build()
        assert self.tree is not None
        if self.finished:
            return True
        if self._plan_done_s is not None:
            self._check_settled()
            return self.finished
        try:
            self.tree.tick()
        except DoremiError as error:
            self.fail(str(error))
            self._halt_tree()
            return True
        self.emit("tick", tick=self.tree.count, status=self._status_string())
        root = self.tree.root.status
        if root == Status.SUCCESS:
            self._succeed()
        elif root == Status.FAILURE:
            self.fail(self.failure_reason or f"the tree failed at {self._failing_node()}")
        elif self.clock.now_s + self.control_dt_s > self.limits.time_limit_s + TIME_EPSILON_S:
            self.fail(f"time limit of {self.limits.time_limit_s:g} s reached")
            self._halt_tree()
        return self.finished

    def step_world(self) -> None:
        """Advance the world and the clock by one control period."""
        self.world.step(self.control_dt_s)
        self.clock.advance(self.control_dt_s)
        self._flush_disturbances()
        if self.truth is not None:
            ahead = [s for label, s in self._plan_ahead.items() if label not in self._done_labels]
            self.truth.update([c for step in ahead for c in step.constraints], self.clock.now_s)

    def run(self) -> EpisodeRecord:
        while not self.tick():
            try:
                self.step_world()
            except DoremiError as error:
                self.fail(f"the world failed: {error}")
                self._halt_tree()
                break
        return self.finalise()

    def finalise(self) -> EpisodeRecord:
        ticks = self.tree.count if self.tree is not None else 0
        self._flush_disturbances()
        if self.finished and not self._pending_recorded:
            self._pending_recorded = True
            ended = f"the episode ended at {self.clock.now_s:.2f} s, before it was due"
            for due in self.world.pending_disturbances:
                self._emit_disturbance(dataclasses.replace(due, skipped=ended))
        return self.recorder.finish(
            exec_time_s=self.clock.now_s if self._plan_done_s is None else self._plan_done_s,
            ticks=ticks,
            steps=self.history.lines(),
            failure_reason=self.failure_reason,
        )

    @property
    def record(self) -> EpisodeRecord:
        return self.recorder.record

    # -- the run context ------------------------------------------------------------------------
    @property
    def now_s(self) -> float:
        return self.clock.now_s

    def emit(self, kind: str, **fields: Any) -> None:
        if kind != "disturbance":
            # A world may record one mid-tick (a slip as a place releases): log it first.
            self._flush_disturbances()
        fields.setdefault("t_s", round(self.clock.now_s, 6))
        if kind == "violation":
            fields.update(self._judge(str(fields["constraint"])))
        elif kind == "skill_ended" and fields.get("outcome") == "aborted":
            fields.update(self._abort_figures())
        elif kind == "skill_ended" and fields.get("outcome") == "succeeded":
            self._done_labels.add(str(fields["step"]))
        event = {"kind": kind, **fields}
        self.history.observe(event)
        self.recorder.observe(event)
        self.no_progress.observe(event)
        event.pop("kind")
        self.events.emit(kind, **event)

    def has_source(self, source: str) -> bool:
        return self._source(source, required=False) is not None

    def confirmations(self, source: str = "detector", constraint: Constraint | None = None) -> int:
        detector = self._source(source)
        assert detector is not None
        if constraint is not None and sentence_key(constraint.text) in self.urgent:
            return 1
        return detector_confirmations(detector, constraint)

    def latency_s(self, source: str = "detector") -> float:
        detector = self._source(source)
        assert detector is not None
        return detector_latency(detector)

    def ask(
        self, constraints: Sequence[Constraint], source: str = "detector", purpose: str = "(scene)"
    ) -> list[Verdict]:
        """Ask a detector ("detector" or "oracle") about constraints on the world as it is now."""
        detector = self._source(source)
        assert detector is not None
        if not constraints:
            return []
        now = self.clock.now_s
        verdicts = ask_detector(detector, self.world.observe(), constraints, purpose, now)
        fields = query_event(source, purpose, constraints, verdicts, detector_latency(detector), now)
        self.emit("detector_query", **fields)
        return verdicts

    def scene_constraints(self) -> Sequence[Constraint]:
        return self.world.describable_constraints()

    def request_replan(
        self,
        feedback: Sequence[Feedback],
        reason: str,
        recovery: bool = True,
        not_before_s: float | None = None,
    ) -> int:
        assert self.tree is not None
        if self.failure_reason is not None:  # refused for good: a fallback Replan cannot get round it
            raise ReplanRefused(self.failure_reason)
        given = tuple(feedback)
        if recovery and self.recoveries >= self.limits.max_replans:
            said = "; ".join(f.text for f in given)
            self._refuse(
                f"replanning budget of {self.limits.max_replans} replans exhausted "
                f"({reason}{': ' + said if said else ''})"
            )
        feedback = given + self._no_progress_note(given, recovery)
        if recovery:
            self.recoveries += 1
        self.history.attach_feedback(feedback)
        self._replanned_at = len(self.history)
        steps = self._plan(feedback)
        number = self.replans + 1
        start = len(self.history) + 1
        self.tree.request_plan(self._compile(steps, start, not_before_s), f"replan-{number}")
        self.emit(
            "replan",
            number=number,
            reason=reason,
            feedback=[f.render() for f in feedback],
            plan=render_plan(steps, start, self.strategy.skills.actions()) if steps else "(done)",
        )
        return number

    # -- internals ------------------------------------------------------------------------------
    def _refuse(self, reason: str) -> NoReturn:
        self.failure_reason = reason
        raise ReplanRefused(reason)

    def _no_progress_note(self, feedback: tuple[Feedback, ...], recovery: bool) -> tuple[Feedback, ...]:
        """Tell the planner of a step failing again the same way; refuse after ``max_repeats`` in a row."""
        last = self.history.last
        if last is None:
            return ()
        action = render_action(last.step, self.strategy.skills.actions())
        since = self.history.steps[self._replanned_at :]
        moved_on = any(entry.outcome == "succeeded" for entry in since[:-1])
        repeats = self.no_progress.repeats(
            action, last.outcome, feedback, recovery=recovery, moved_on=moved_on
        )
        if repeats >= self.limits.max_repeats:
            said = "; ".join(f.text for f in feedback) or "no feedback"
            message = self.history.last_message if last.outcome == "failed" else ""
            self._refuse(
                f"no progress: {action!r} {last.outcome} {repeats} times in a row with the same report "
                f"({said})" + (f"; the skill said: {message}" if message else "")
            )
        if repeats < 2:
            return ()
        return (progress_note(action, last.outcome, repeats),)

    def _judge(self, constraint: str) -> dict[str, Any]:
        """What the world says of a violation: its latency from the change that made the constraint
        false, or a false alarm; nothing without an oracle or for a sentence it cannot read."""
        judgement = self.truth.judge(Constraint(constraint), self.clock.now_s) if self.truth else None
        self._last_judgement = (self.clock.now_s, judgement)
        if judgement is None:
            return {}
        if judgement.false_alarm:
            return {"false_alarm": True}
        return {"false_alarm": False, "latency_s": judgement.latency_s}

    def _abort_figures(self) -> dict[str, Any]:
        """A violation's abort at this instant: its reaction latency, or a false abort (the world says)."""
        if self._last_judgement is None:
            return {}
        at_s, judgement = self._last_judgement
        if abs(at_s - self.clock.now_s) > TIME_EPSILON_S or judgement is None:
            return {}
        if judgement.false_alarm:
            return {"false_abort": True}
        return {"reaction_latency_s": judgement.latency_s}

    def _flush_disturbances(self) -> None:
        disturbances = self.world.disturbances
        fresh = disturbances[self._seen_disturbances :]
        self._seen_disturbances = len(disturbances)
        for disturbance in fresh:
            self._emit_disturbance(disturbance)

    def _emit_disturbance(self, disturbance: Disturbance) -> None:
        fields = dataclasses.asdict(disturbance)
        fields["what"] = fields.pop("kind")  # "kind" names the event
        fields["t_s"] = round(disturbance.t_s, 6)
        if not disturbance.skipped:
            del fields["skipped"]
        self.emit("disturbance", **fields)

    def _source(self, source: str, required: bool = True) -> Detector | None:
        if source not in SOURCES:
            raise ConfigError(f"detector source must be one of {SOURCES}, got {source!r}")
        detector = self.oracle if source == "oracle" else self.detector
        if detector is None and required:
            raise ConfigError(f"this episode has no {source}; pass {source}=... to Episode")
        return detector

    def _plan(self, feedback: tuple[Feedback, ...]) -> list[Step]:
        history = tuple(self.history)
        return rollout(self.planner, self.task, history, feedback, self.limits.max_plan_steps)

    def _compile(self, steps: Sequence[Step], start: int, not_before_s: float | None = None) -> Behaviour:
        """The plan subtree; its steps' constraints are watched in the world until each is done.
        With ``not_before_s`` later than now it first waits until then (``AwaitAnswers``)."""
        skills = self.strategy.skills
        self._plan_ahead = {step_label(s, i, skills): s for i, s in enumerate(steps, start=start)}
        self._done_labels = set()
        self.history.expect(self._plan_ahead)
        plan = self.strategy.plan_tree(steps, start_index=start)
        if not_before_s is not None and not_before_s > self.clock.now_s + TIME_EPSILON_S:
            if not isinstance(plan, py_trees.composites.Sequence) or not plan.memory:
                raise DoremiError(
                    f"strategy {self.strategy.name!r} built a plan that is not a Sequence with memory; "
                    f"a lagged detector's wait cannot go first in it"
                )
            plan.insert_child(AwaitAnswers(not_before_s), 0)
        return plan

    def _succeed(self) -> None:
        """The plan has finished: with a goal check, the goal must hold now and go on holding for
        ``settle_s`` with the robot idle (a tower already falling is no success)."""
        if self.goal_check is None:
            self._end_successfully(settled_s=0.0)
            return
        if not self.goal_check(self.world):
            self.fail("the plan finished but the task's goal check failed" + self._shortfall())
            return
        self._plan_done_s = self.clock.now_s
        if self.limits.settle_s <= TIME_EPSILON_S:
            self._end_successfully(settled_s=0.0)
        else:
            self.emit("settling", until_s=round(self._plan_done_s + self.limits.settle_s, 6))

    def _check_settled(self) -> None:
        assert self._plan_done_s is not None and self.goal_check is not None
        waited = self.clock.now_s - self._plan_done_s
        if not self.goal_check(self.world):
            since = self._plan_done_s - TIME_EPSILON_S
            changes = [d.description for d in self.world.disturbances if d.happened and d.t_s >= since]
            self.fail(
                f"the goal held when the plan finished at {self._plan_done_s:.2f} s but not {waited:.2f} s "
                "later, the robot idle" + (f" ({'; '.join(changes)})" if changes else "") + self._shortfall()
            )
        elif waited >= self.limits.settle_s - TIME_EPSILON_S:
            self._end_successfully(settled_s=round(waited, 6))

    def _shortfall(self) -> str:
        missing = list(self.goal_shortfall(self.world)) if self.goal_shortfall is not None else []
        return f": {', '.join(missing)}" if missing else ""

    def _end_successfully(self, settled_s: float) -> None:
        self.finished = True
        self.success = True
        self.emit("episode_end", success=True, settled_s=settled_s)

    def fail(self, reason: str) -> None:
        self.finished = True
        self.success = False
        self.failure_reason = reason
        self.emit("episode_end", success=False, failure_reason=reason)

    def _halt_tree(self) -> None:
        if self.tree is not None:
            try:
                # Leaves first: after an exception mid-tick, parents' statuses may be stale, so
                # stopping the root alone would not reach a running skill.
                for _, node in reversed(pre_order(self.tree.root)):
                    if node.status == Status.RUNNING or (isinstance(node, SkillLeaf) and node.engaged):
                        node.stop(Status.INVALID)
                self.tree.root.stop(Status.INVALID)
            except Exception as error:  # the episode has already failed; keep the first reason
                self.emit("error", message=f"while stopping the tree: {error!r}")

    def _failing_node(self) -> str:
        """The leaf that failed the tree, and what it said (a skill's cause, a check's verdict)."""
        assert self.tree is not None
        failed = [n for _, n in pre_order(self.tree.root) if n.status == Status.FAILURE and not n.children]
        if not failed:
            return repr(self.tree.root.name)
        said = failed[0].feedback_message
        return repr(failed[0].name) + (f" ({said})" if said else "")

    def _status_string(self) -> str:
        # The node list only changes when the plan is swapped; _log_tree refreshes it then.
        return "".join([_LETTER_OF_STATUS_ID[id(node.status)] for node in self._nodes])

    def _log_tree(self, reason: str) -> None:
        assert self.tree is not None
        ordered = pre_order(self.tree.root)
        self._nodes = [node for _, node in ordered]
        nodes = [
            {
                "name": node.name,
                "type": type(node).__name__,
                "depth": depth,
                "status": STATUS_LETTER[node.status],
            }
            for depth, node in ordered
        ]
        self.emit("tree", reason=reason, tick=self.tree.count, nodes=nodes)

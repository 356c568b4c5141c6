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
from typing import Any

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from doremi_bt import defaults
from doremi_bt.clock import TIME_EPSILON_S, Clock, SimClock
from doremi_bt.context import SOURCES, ReplanRefused
from doremi_bt.detector import Detector, Verdict, ask_detector, detector_confirmations
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.events import EventLog
from doremi_bt.history import History, Violation
from doremi_bt.plan import Constraint, Feedback, Step, render_plan
from doremi_bt.planner import Planner, rollout
from doremi_bt.record import EpisodeRecord, RecordBuilder
from doremi_bt.skill import SkillLeaf
from doremi_bt.strategy import Strategy, step_label
from doremi_bt.tree import STATUS_LETTER, EpisodeTree, pre_order
from doremi_bt.world import World, require_world

__all__ = ["Episode", "EpisodeLimits", "EpisodeRecord"]


@dataclass(frozen=True)
class EpisodeLimits:
    """Bounds of one episode: control period (None: the world's), time limit and replanning budget."""

    control_dt_s: float | None = None
    time_limit_s: float = defaults.TIME_LIMIT_S
    max_replans: int = defaults.MAX_REPLANS
    max_plan_steps: int = defaults.MAX_PLAN_STEPS

    def __post_init__(self) -> None:
        if self.control_dt_s is not None and not 0 < self.control_dt_s <= 1.0:
            raise ConfigError(f"control_dt_s must be in (0, 1] s, got {self.control_dt_s!r}")
        if not self.time_limit_s > 0:
            raise ConfigError(f"time_limit_s must be > 0 s, got {self.time_limit_s!r}")
        if not (isinstance(self.max_replans, int) and self.max_replans >= 0):
            raise ConfigError(f"max_replans must be an integer >= 0, got {self.max_replans!r}")
        if not (isinstance(self.max_plan_steps, int) and self.max_plan_steps >= 1):
            raise ConfigError(f"max_plan_steps must be an integer >= 1, got {self.max_plan_steps!r}")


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
    ) -> None:
        require_world(world)
        self.task = task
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
        self.history = History()
        self.recorder = RecordBuilder(task_name or task, strategy.name, seed)
        self.recoveries = 0  # recovery replans, against the budget
        self.failure_reason: str | None = None
        self.finished = False
        self.success = False
        self.tree: EpisodeTree | None = None
        self._seen_disturbances = 0
        self._nodes: list[Behaviour] = []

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
        return self.recorder.finish(
            exec_time_s=self.clock.now_s,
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
        event = {"kind": kind, **fields}
        self.history.observe(event)
        self.recorder.observe(event)
        event.pop("kind")
        self.events.emit(kind, **event)

    def has_source(self, source: str) -> bool:
        return self._source(source, required=False) is not None

    def confirmations(self, source: str = "detector") -> int:
        detector = self._source(source)
        assert detector is not None
        return detector_confirmations(detector)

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
        self.emit(
            "detector_query",
            source=source,
            step=purpose,
            answers={c.text: str(v) for c, v in zip(constraints, verdicts, strict=True)},
            satisfied={c.text: v.satisfied for c, v in zip(constraints, verdicts, strict=True)},
        )
        return verdicts

    def scene_constraints(self) -> Sequence[Constraint]:
        return self.world.describable_constraints()

    def request_replan(self, feedback: Sequence[Feedback], reason: str, recovery: bool = True) -> int:
        assert self.tree is not None
        if recovery:
            if self.recoveries >= self.limits.max_replans:
                self.failure_reason = (
                    f"replanning budget of {self.limits.max_replans} replans exhausted ({reason})"
                )
                raise ReplanRefused(self.failure_reason)
            self.recoveries += 1
        self.history.attach_feedback(tuple(feedback))
        steps = self._plan(tuple(feedback))
        number = self.replans + 1
        start = len(self.history) + 1
        self.tree.request_plan(self._compile(steps, start), f"replan-{number}")
        self.emit(
            "replan",
            number=number,
            reason=reason,
            feedback=[f.render() for f in feedback],
            plan=render_plan(steps, start, self.strategy.skills.actions()) if steps else "(done)",
        )
        return number

    # -- internals ------------------------------------------------------------------------------
    def _flush_disturbances(self) -> None:
        disturbances = self.world.disturbances
        fresh = disturbances[self._seen_disturbances :]
        self._seen_disturbances = len(disturbances)
        for disturbance in fresh:
            fields = dataclasses.asdict(disturbance)
            fields["what"] = fields.pop("kind")
            fields["t_s"] = round(disturbance.t_s, 6)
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

    def _compile(self, steps: Sequence[Step], start: int) -> Behaviour:
        skills = self.strategy.skills
        self.history.expect({step_label(s, i, skills): s for i, s in enumerate(steps, start=start)})
        return self.strategy.plan_tree(steps, start_index=start)

    def _succeed(self) -> None:
        if self.goal_check is not None and not self.goal_check(self.world):
            self.fail("the plan finished but the task's goal check failed")
            return
        self.finished = True
        self.success = True
        self.emit("episode_end", success=True)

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
        assert self.tree is not None
        failed = [n for _, n in pre_order(self.tree.root) if n.status == Status.FAILURE and not n.children]
        return repr(failed[0].name) if failed else repr(self.tree.root.name)

    def _status_string(self) -> str:
        # The node list only changes when the plan is swapped; _log_tree refreshes it then.
        return "".join([STATUS_LETTER[node.status] for node in self._nodes])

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

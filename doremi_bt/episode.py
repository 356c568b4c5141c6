"""An episode: the task, world, planner, detector and tree of one run, and its record.

``Episode.build()`` plans and compiles the tree; ``Episode.tick()`` ticks it once and
``Episode.step_world()`` advances the world and the clock by one control period, so a test can
drive an episode tick by tick. ``Episode.run()`` does both until the episode ends.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S, Clock, SimClock
from doremi_bt.condition import Violation, ask_detector
from doremi_bt.detector import Detector, Verdict
from doremi_bt.errors import ConfigError, DoremiError
from doremi_bt.events import EventLog
from doremi_bt.facts import Fact, as_clause, negate_sentence, parse_fact
from doremi_bt.plan import Constraint, Feedback, Step, render_plan
from doremi_bt.planner import ExecutedStep, Outcome, Planner, rollout
from doremi_bt.skill import SkillLeaf
from doremi_bt.strategy import Strategy
from doremi_bt.tree import EpisodeTree

STATUS_LETTER = {Status.RUNNING: "R", Status.SUCCESS: "S", Status.FAILURE: "F", Status.INVALID: "-"}


@dataclass(frozen=True)
class EpisodeLimits:
    """Bounds of one episode: control period, time limit and replanning budget."""

    control_dt_s: float = 0.05
    time_limit_s: float = 20.0
    max_replans: int = 10
    max_plan_steps: int = 30

    def __post_init__(self) -> None:
        if not 0 < self.control_dt_s <= 1.0:
            raise ConfigError(f"control_dt_s must be in (0, 1] s, got {self.control_dt_s!r}")
        if not self.time_limit_s > 0:
            raise ConfigError(f"time_limit_s must be > 0 s, got {self.time_limit_s!r}")
        if not (isinstance(self.max_replans, int) and self.max_replans >= 0):
            raise ConfigError(f"max_replans must be an integer >= 0, got {self.max_replans!r}")
        if not (isinstance(self.max_plan_steps, int) and self.max_plan_steps >= 1):
            raise ConfigError(f"max_plan_steps must be an integer >= 1, got {self.max_plan_steps!r}")


@dataclass
class EpisodeRecord:
    """What happened: the figures the benchmark tabulates and the CLI prints."""

    task: str
    strategy: str
    seed: int | None
    success: bool = False
    exec_time_s: float = 0.0
    replans: int = 0
    detector_queries: int = 0
    violations: list[dict[str, Any]] = field(default_factory=list)
    reaction_latencies_s: list[float] = field(default_factory=list)
    aborts: int = 0
    ticks: int = 0
    failure_reason: str | None = None
    steps: list[str] = field(default_factory=list)
    disturbances: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _as_dict(item: Any) -> dict[str, Any]:
    fields = (
        dataclasses.asdict(item)
        if dataclasses.is_dataclass(item) and not isinstance(item, type)
        else dict(item)
    )
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in fields.items()}


def _positive_fact(sentence: str) -> Fact | None:
    fact = parse_fact(sentence)
    return fact.positive() if fact is not None else None


def pre_order(root: Behaviour, depth: int = 0) -> list[tuple[int, Behaviour]]:
    nodes = [(depth, root)]
    for child in root.children:
        nodes.extend(pre_order(child, depth + 1))
    return nodes


class Episode:
    """One run of a task under a strategy; the context every node of its tree is set up with."""

    def __init__(
        self,
        *,
        task: str,
        world: Any,
        planner: Planner,
        strategy: Strategy,
        detector: Detector | None = None,
        oracle: Detector | None = None,
        clock: Clock | None = None,
        limits: EpisodeLimits | None = None,
        events: EventLog | None = None,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
        task_name: str | None = None,
        goal_check: Callable[[Any], bool] | None = None,
    ) -> None:
        self.task = task
        self.world = world
        self.planner = planner
        self.strategy = strategy
        self.detector = detector
        self.oracle = oracle
        self.limits = limits or EpisodeLimits()
        self.clock: Clock = clock if clock is not None else SimClock(self.limits.control_dt_s)
        self.events = events if events is not None else EventLog()
        self.seed = seed
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.goal_check = goal_check
        self.history: list[ExecutedStep] = []
        self._history_labels: list[str] = []
        self.violations: list[Violation] = []
        self._reported_violations = 0
        self._violations_at_replan = 0
        self._violation_context: dict[str, bool] = {}
        self._sensed_at_failure: frozenset[Fact] = frozenset()  # from the last failed skill
        self._seen_disturbances = 0
        self._nodes: list[Behaviour] = []
        self.replans = 0
        self.recoveries = 0
        self.detector_queries = 0
        self.aborts = 0
        self.reaction_latencies_s: list[float] = []
        self.failure_reason: str | None = None
        self.finished = False
        self.success = False
        self.tree: EpisodeTree | None = None
        self.record = EpisodeRecord(task_name or task, strategy.name, seed)

    # -- building and running -----------------------------------------------------------------
    def setup_kwargs(self) -> dict[str, Any]:
        return {
            "world": self.world,
            "clock": self.clock,
            "detector": self.detector,
            "oracle": self.oracle,
            "episode": self,
        }

    def build(self) -> EpisodeTree:
        """Plan, compile and set up the tree (the planner is asked for the whole first plan)."""
        steps = self._plan(())
        plan = self.strategy.plan_tree(steps, start_index=1)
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
        elif self.clock.now_s + self.limits.control_dt_s > self.limits.time_limit_s + TIME_EPSILON_S:
            self.fail(f"time limit of {self.limits.time_limit_s:g} s reached")
            self._halt_tree()
        return self.finished

    def step_world(self) -> None:
        """Advance the world and the clock by one control period."""
        step = getattr(self.world, "step", None)
        if step is not None:
            step(self.limits.control_dt_s)
        self.clock.advance(self.limits.control_dt_s)
        disturbances = getattr(self.world, "disturbances", ())
        for disturbance in disturbances[self._seen_disturbances :]:
            fields = _as_dict(disturbance)
            fields["what"] = fields.pop("kind", None)
            self.emit("disturbance", **fields)
        self._seen_disturbances = len(disturbances)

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
        record = self.record
        record.success = self.success
        record.exec_time_s = round(self.clock.now_s, 6)
        record.replans = self.replans
        record.detector_queries = self.detector_queries
        record.violations = [
            {"t_s": round(v.t_s, 6), "step": v.step, "constraint": v.constraint} for v in self.violations
        ]
        record.reaction_latencies_s = [round(x, 6) for x in self.reaction_latencies_s]
        record.aborts = self.aborts
        record.ticks = self.tree.count if self.tree is not None else 0
        record.failure_reason = self.failure_reason
        record.steps = [
            f"{label}: {entry.outcome}"
            for label, entry in zip(self._history_labels, self.history, strict=True)
        ]
        record.disturbances = [_as_dict(d) for d in getattr(self.world, "disturbances", ())]
        return record

    # -- callbacks from the tree's nodes --------------------------------------------------------
    def emit(self, kind: str, **fields: Any) -> None:
        fields.setdefault("t_s", round(self.clock.now_s, 6))
        self.events.emit(kind, **fields)

    def skill_started(self, leaf: SkillLeaf) -> None:
        self.history.append(ExecutedStep(leaf.step, "running"))
        self._history_labels.append(leaf.step_label)
        self.emit("skill_started", step=leaf.step_label, skill=leaf.name)

    def skill_ended(self, leaf: SkillLeaf, status: Status) -> None:
        outcomes: dict[Status, Outcome] = {Status.SUCCESS: "succeeded", Status.FAILURE: "failed"}
        outcome = outcomes.get(status, "aborted")
        self._set_outcome(leaf.step_label, outcome)
        self._sensed_at_failure = leaf.sensed_facts() if outcome == "failed" else frozenset()
        fields: dict[str, Any] = {"step": leaf.step_label, "skill": leaf.name, "outcome": outcome}
        if leaf.feedback_message:
            fields["message"] = leaf.feedback_message
        if outcome == "aborted":
            self.aborts += 1
            latency = self._reaction_latency()
            if latency is not None:
                self.reaction_latencies_s.append(latency)
                fields["reaction_latency_s"] = round(latency, 6)
        self.emit("skill_ended", **fields)

    def record_query(
        self, step: str, constraints: Sequence[Constraint], verdicts: Sequence[Verdict], source: str
    ) -> None:
        if source == "detector":
            self.detector_queries += 1
        self.emit(
            "detector_query",
            source=source,
            step=step,
            answers={c.text: str(v) for c, v in zip(constraints, verdicts, strict=True)},
            satisfied={c.text: v.satisfied for c, v in zip(constraints, verdicts, strict=True)},
        )

    def record_violation(self, violation: Violation, context: dict[str, bool] | None = None) -> None:
        """Keep a violation; ``context`` holds the latest verdict on each of the step's constraints."""
        self.violations.append(violation)
        self._violation_context.update(context or {})
        self.emit("violation", step=violation.step, constraint=violation.constraint)

    def note_failure(self, reason: str) -> None:
        """Give the reason a node is about to fail the tree with."""
        self.failure_reason = reason

    # -- replanning -----------------------------------------------------------------------------
    def violation_feedback(self) -> tuple[Feedback, ...]:
        """Feedback for violations not yet reported: "[Detector feedback: the red block is not on
        the brown block, the robot is holding green block]" — the violations first, then what the
        detector last said of the step's other constraints."""
        fresh = self.violations[self._reported_violations :]
        self._reported_violations = len(self.violations)
        violated = {v.constraint for v in fresh}
        texts = [negate_sentence(text) for text in dict.fromkeys(v.constraint for v in fresh)]
        for text, satisfied in self._violation_context.items():
            if text not in violated:
                texts.append(as_clause(text) if satisfied else negate_sentence(text))
        self._violation_context = {}
        return (Feedback(", ".join(dict.fromkeys(texts))),) if texts else ()

    def ask(
        self, constraints: Sequence[Constraint], source: str = "detector", purpose: str = "(scene)"
    ) -> list[Verdict]:
        """Ask a detector ("detector" or "oracle") about constraints now, outside any step monitor."""
        detector = self.oracle if source == "oracle" else self.detector
        if detector is None:
            raise ConfigError(f"this episode has no {source}; pass {source}=... to Episode")
        if not constraints:
            return []
        verdicts = ask_detector(detector, self.world, constraints, purpose, self.clock.now_s)
        self.record_query(purpose, constraints, verdicts, source)
        return verdicts

    def scene_description(self, source: str = "detector") -> Feedback | None:
        """What the detector sees, as the facts it judges true among the world's describable ones."""
        describe = getattr(self.world, "describable_constraints", None)
        if describe is None:
            return None
        constraints = list(describe())
        verdicts = self.ask(constraints, source)
        seen = [as_clause(c.text) for c, v in zip(constraints, verdicts, strict=True) if v.satisfied]
        return Feedback(", ".join(seen) if seen else "nothing of note", "Scene description")

    def replan(self, feedback: Sequence[Feedback], reason: str, recovery: bool = True) -> bool:
        """Regenerate the plan from the history and ``feedback`` and swap it in after this tick.

        ``recovery`` replans (after a violation or failure) count against ``max_replans``; routine
        ones (Inner Monologue's step ends, periodic) do not. Returns False (and sets
        ``failure_reason``) when the budget is spent.
        """
        assert self.tree is not None
        if recovery:
            if self.recoveries >= self.limits.max_replans:
                self.note_failure(
                    f"replanning budget of {self.limits.max_replans} replans exhausted ({reason})"
                )
                return False
            self.recoveries += 1
        self._attach_feedback(tuple(feedback))
        steps = self._plan(tuple(feedback))
        self.replans += 1
        start = len(self.history) + 1
        plan = self.strategy.plan_tree(steps, start_index=start)
        self.tree.request_plan(plan, f"replan-{self.replans}")
        self.emit(
            "replan",
            number=self.replans,
            reason=reason,
            feedback=[f.render() for f in feedback],
            plan=render_plan(steps, start, self.strategy.skills.actions()) if steps else "(done)",
        )
        return True

    def step_failure_feedback(self) -> Feedback:
        """Feedback on a step that failed by itself: which one, what the robot's own sensors state
        (``SkillLeaf.sensed_facts``), and what the detector sees of its other constraints now."""
        label = self._history_labels[-1] if self._history_labels else "(no step)"
        sensed = {fact.positive(): fact for fact in self._sensed_at_failure}
        # the robot's own sensors first: what the detector adds about where blocks rest comes after
        texts = [f"{label} did not succeed", *sorted(fact.sentence() for fact in sensed.values())]
        constraints = self.history[-1].step.constraints if self.history else ()
        unsensed = [c for c in constraints if _positive_fact(c.text) not in sensed]
        if unsensed and self.detector is not None:
            for constraint, verdict in zip(unsensed, self.ask(unsensed), strict=True):
                text = constraint.text
                texts.append(as_clause(text) if verdict.satisfied else negate_sentence(text))
        return Feedback(", ".join(texts))

    def _plan(self, feedback: tuple[Feedback, ...]) -> list[Step]:
        history = tuple(self.history)
        return rollout(self.planner, self.task, history, feedback, self.limits.max_plan_steps)

    def _attach_feedback(self, feedback: tuple[Feedback, ...]) -> None:
        """Put the feedback on the step it is about; a step that reported success but whose
        constraint was then found violated (its final check) counts as failed."""
        fresh = {v.step for v in self.violations[self._violations_at_replan :]}
        self._violations_at_replan = len(self.violations)
        if not feedback or not self.history:
            return
        last = self.history[-1]
        violated = last.outcome == "succeeded" and self._history_labels[-1] in fresh
        outcome: Outcome = "failed" if violated else last.outcome
        self.history[-1] = ExecutedStep(last.step, outcome, last.feedback + feedback)

    # -- internals ------------------------------------------------------------------------------
    def _set_outcome(self, label: str, outcome: Outcome) -> None:
        for i in range(len(self.history) - 1, -1, -1):
            if self._history_labels[i] == label and self.history[i].outcome == "running":
                self.history[i] = dataclasses.replace(self.history[i], outcome=outcome)
                return

    def _reaction_latency(self) -> float | None:
        """Time from the world event behind the latest violation to now (the abort)."""
        if not self.violations:
            return None
        detected = self.violations[-1].t_s
        if abs(detected - self.clock.now_s) > TIME_EPSILON_S:
            return None
        events = [d for d in getattr(self.world, "disturbances", ()) if getattr(d, "t_s", None) is not None]
        before = [d.t_s for d in events if d.t_s <= detected + TIME_EPSILON_S]
        return self.clock.now_s - max(before) if before else None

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

"""The episode record, built by an observer of the event stream (as BehaviorTree.CPP's loggers
observe a tree's status changes): the loop only emits events, and the figures follow from them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from doremi_bt.plan import unconstrained_steps


@dataclass
class EpisodeRecord:
    """What happened: the figures the benchmark tabulates and the CLI prints."""

    task: str
    strategy: str
    seed: int | None
    success: bool = False
    exec_time_s: float = 0.0  # [s] when the plan ended (the settling time is not included)
    settled_s: float = 0.0  # [s] how long the goal was seen to go on holding after that
    replans: int = 0
    detector_queries: int = 0
    violations: list[dict[str, Any]] = field(default_factory=list)
    # [s] per abort: from the world change that made the violated constraint false to the abort
    reaction_latencies_s: list[float] = field(default_factory=list)
    aborts: int = 0
    false_aborts: int = 0  # aborts on a violation the world did not bear out (the constraint held)
    ticks: int = 0
    failure_reason: str | None = None
    steps: list[str] = field(default_factory=list)
    disturbances: list[dict[str, Any]] = field(default_factory=list)
    # Steps planned without a constraint ("(1) Pick the red block"): nothing watched them.
    unconstrained_steps: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class RecordBuilder:
    """Keeps an ``EpisodeRecord`` up to date from the events it observes. The episode judges each
    violation against ground truth before it emits it (``latency_s`` or ``false_alarm``) and marks
    the abort it causes (``reaction_latency_s`` or ``false_abort``)."""

    def __init__(self, task: str, strategy: str, seed: int | None) -> None:
        self.record = EpisodeRecord(task, strategy, seed)

    def observe(self, event: dict[str, Any]) -> None:
        record, kind = self.record, event["kind"]
        if kind in ("plan", "replan"):
            for label in unconstrained_steps(str(event.get("plan", ""))):
                if label not in record.unconstrained_steps:
                    record.unconstrained_steps.append(label)
        if kind == "detector_query" and event.get("source") == "detector":
            record.detector_queries += 1
        elif kind == "violation":
            judged: dict[str, Any] = {k: event[k] for k in ("false_alarm", "latency_s") if k in event}
            record.violations.append(
                {"t_s": event["t_s"], "step": event["step"], "constraint": event["constraint"], **judged}
            )
        elif kind == "disturbance":
            fields = {k: v for k, v in event.items() if k not in ("kind", "what")}
            record.disturbances.append({"t_s": fields.pop("t_s"), "kind": event["what"], **fields})
        elif kind == "skill_ended" and event["outcome"] == "aborted":
            record.aborts += 1
            if "reaction_latency_s" in event:
                record.reaction_latencies_s.append(float(event["reaction_latency_s"]))
            if event.get("false_abort"):
                record.false_aborts += 1
        elif kind == "replan":
            record.replans += 1
        elif kind == "episode_end":
            record.success = bool(event["success"])
            record.failure_reason = event.get("failure_reason")
            record.settled_s = float(event.get("settled_s", 0.0))

    def finish(
        self, *, exec_time_s: float, ticks: int, steps: list[str], failure_reason: str | None
    ) -> EpisodeRecord:
        """The record as it stands; ``failure_reason`` is the episode's, for one that has not ended."""
        if failure_reason is not None:
            self.record.failure_reason = failure_reason
        self.record.exec_time_s = round(exec_time_s, 6)
        self.record.ticks = ticks
        self.record.steps = steps
        return self.record

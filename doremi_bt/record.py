"""The episode record, built by an observer of the event stream (as BehaviorTree.CPP's loggers
observe a tree's status changes): the loop only emits events, and the figures follow from them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from doremi_bt.clock import TIME_EPSILON_S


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


class RecordBuilder:
    """Keeps an ``EpisodeRecord`` up to date from the events it observes.

    It also measures each abort's reaction latency (from the world event behind the violation
    that caused it) and writes it onto the ``skill_ended`` event, so the log carries it too.
    """

    def __init__(self, task: str, strategy: str, seed: int | None) -> None:
        self.record = EpisodeRecord(task, strategy, seed)
        self._disturbance_times: list[float] = []

    def observe(self, event: dict[str, Any]) -> None:
        record, kind = self.record, event["kind"]
        if kind == "detector_query" and event.get("source") == "detector":
            record.detector_queries += 1
        elif kind == "violation":
            record.violations.append(
                {"t_s": event["t_s"], "step": event["step"], "constraint": event["constraint"]}
            )
        elif kind == "disturbance":
            fields = {k: v for k, v in event.items() if k not in ("kind", "what")}
            record.disturbances.append({"t_s": fields.pop("t_s"), "kind": event["what"], **fields})
            self._disturbance_times.append(float(event["t_s"]))
        elif kind == "skill_ended" and event["outcome"] == "aborted":
            record.aborts += 1
            latency = self._reaction_latency(float(event["t_s"]))
            if latency is not None:
                record.reaction_latencies_s.append(latency)
                event["reaction_latency_s"] = latency
        elif kind == "replan":
            record.replans += 1
        elif kind == "episode_end":
            record.success = bool(event["success"])
            record.failure_reason = event.get("failure_reason")

    def _reaction_latency(self, now_s: float) -> float | None:
        """Time from the latest world event before the violation to ``now_s``, when the abort
        comes from a violation called at this instant."""
        violations = self.record.violations
        if not violations or abs(float(violations[-1]["t_s"]) - now_s) > TIME_EPSILON_S:
            return None
        before = [t for t in self._disturbance_times if t <= now_s + TIME_EPSILON_S]
        return round(now_s - max(before), 6) if before else None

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


"""A readable timeline of an episode from its event log: steps, the detector verdicts that
mattered (the first on each constraint of a step, and every change), world disturbances (and the
scheduled ones that could not happen, as "skipped: ... — why"), aborts, replans and the result.
A step planned without constraints is marked: nothing watches it while it runs."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from doremi_bt.plan import unconstrained_steps

UNMONITORED = "  [no constraints: not monitored]"


def _row(t_s: float, text: str) -> str:
    return f"{t_s:7.2f} s  {text}"


def format_timeline(events: Iterable[dict[str, Any]]) -> list[str]:
    lines: list[str] = []
    last_verdict: dict[tuple[str, str], bool] = {}
    unmonitored: set[str] = set()
    for event in events:
        kind, t = event["kind"], float(event.get("t_s", 0.0))
        if kind in ("plan", "replan"):
            unmonitored = set(unconstrained_steps(str(event.get("plan", ""))))
        if kind == "plan":
            lines.append(_row(t, "plan:"))
            lines.extend(_plan_lines(str(event["plan"])))
        elif kind == "skill_started":
            mark = UNMONITORED if event["step"] in unmonitored else ""
            lines.append(_row(t, f"start  {event['step']}{mark}"))
        elif kind == "skill_ended":
            outcome = event["outcome"]
            text = {"succeeded": "done  ", "failed": "FAILED", "aborted": "ABORT "}[
                outcome
            ] + f" {event['step']}"
            if outcome == "failed" and event.get("message"):
                text += f" ({event['message']})"
            if "reaction_latency_s" in event:
                text += f"  [reaction {event['reaction_latency_s']:.2f} s after the constraint became false]"
            if event.get("false_abort"):
                text += "  [false abort: in the world the constraint held]"
            lines.append(_row(t, text))
        elif kind == "detector_query":
            for constraint, satisfied in event["satisfied"].items():
                key = (event["step"], constraint)
                if last_verdict.get(key) != satisfied:
                    source = "oracle" if event.get("source") == "oracle" else "detector"
                    lines.append(_row(t, f"{source}: {constraint!r} -> {event['answers'][constraint]}"))
                last_verdict[key] = satisfied
        elif kind == "violation":
            truth = " (a false alarm: it held)" if event.get("false_alarm") else ""
            lines.append(_row(t, f"VIOLATED {event['constraint']!r} during {event['step']}{truth}"))
        elif kind == "disturbance" and event.get("skipped"):
            what = event.get("what", "disturbance")
            lines.append(_row(t, f"skipped: {what} at {t:.2f} s — {event['skipped']}"))
        elif kind == "disturbance":
            lines.append(_row(t, f"world: {event['description']}"))
        elif kind == "replan":
            lines.append(
                _row(t, f"replan #{event['number']} ({event['reason']}) {' '.join(event['feedback'])}")
            )
            lines.extend(_plan_lines(str(event["plan"])))
        elif kind == "settling":
            until = float(event["until_s"])
            lines.append(_row(t, f"plan done; the goal must hold, the robot idle, until {until:.2f} s"))
        elif kind == "error":
            lines.append(_row(t, f"error: {event['message']}"))
        elif kind == "episode_end":
            result = "SUCCESS" if event["success"] else f"FAILURE: {event.get('failure_reason')}"
            lines.append(_row(t, f"end: {result}"))
    return lines


def _plan_lines(plan: str) -> list[str]:
    marked = set(unconstrained_steps(plan))
    lines = []
    for line in plan.splitlines():
        label = line.strip().split(", [", 1)[0].rstrip(",.").strip()
        lines.append(f"             {line}" + (UNMONITORED if label in marked else ""))
    return lines

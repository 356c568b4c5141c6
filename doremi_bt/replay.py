"""Replay an event log: the tree as it stood at each logged tick, drawn from the log alone."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from doremi_bt.errors import DoremiError

TYPE_SYMBOLS = {"Sequence": "{-}", "Selector": "[o]", "Parallel": "/_/"}
STATUS_SYMBOLS = {"R": "*", "S": "✓", "F": "✕", "-": "-"}


def render_snapshot(nodes: list[dict[str, Any]], statuses: str) -> list[str]:
    if len(statuses) != len(nodes):
        raise DoremiError(f"log is inconsistent: {len(statuses)} statuses for a tree of {len(nodes)} nodes")
    lines = []
    for node, status in zip(nodes, statuses, strict=True):
        symbol = TYPE_SYMBOLS.get(node["type"], "-->")
        lines.append(
            f"{'    ' * node['depth']}{symbol} {node['name']} [{STATUS_SYMBOLS.get(status, status)}]"
        )
    return lines


def replay_lines(
    events: Iterable[dict[str, Any]],
    ticks: set[int] | None = None,
    changes_only: bool = False,
    full: bool = False,
) -> list[str]:
    """Text for a log. By default (and with ``changes_only``) the events in order, interleaved with
    the tree: whole at the first tick of each tree, then at each later tick only the nodes whose
    status changed (``[* -> ✓]``); the events are detector verdict changes, violations,
    disturbances, skill aborts and failures, replans and the end. With ``full`` the whole tree at
    every tick; with ``ticks`` the whole tree at those ticks only. A log that is not an
    ``events.jsonl`` of 'doremi-bt run' (a record lacking a field, a wrong type) is a
    ``DoremiError`` naming the record, never a ``KeyError``."""
    at = [0]  # the record being read, for the error message
    try:
        if ticks is not None or full:
            return _replay(events, ticks, False, at)
        return _replay_changes(events, at)
    except (KeyError, TypeError, AttributeError, ValueError, IndexError) as error:
        what = f"field {error}" if isinstance(error, KeyError) else f"value ({error})"
        raise DoremiError(
            f"log is not an events.jsonl from 'doremi-bt run': record {at[0]} lacks a usable {what}; "
            f"accepted: the event log 'doremi-bt run' writes as DUMP_DIR/events.jsonl"
        ) from None


def _yes_no(satisfied: bool) -> str:
    return "yes" if satisfied else "no"


def event_line(event: dict[str, Any], verdicts: dict[str, bool]) -> list[str]:
    """The lines for one non-tree event (none for one that is not shown); ``verdicts`` holds the
    detector's last answer per constraint and is updated, so only changes are shown."""
    kind, when = event["kind"], f"{float(event.get('t_s', 0.0)):.2f} s"
    if kind == "detector_query" and event.get("source") == "detector":
        lines = []
        for constraint, satisfied in event["satisfied"].items():
            before = verdicts.get(constraint)
            if before is None or before != bool(satisfied):
                was = "" if before is None else f"{_yes_no(before)} -> "
                lines.append(f"  @ {when} detector: {constraint}? {was}{_yes_no(bool(satisfied))}")
            verdicts[constraint] = bool(satisfied)
        return lines
    if kind == "violation":
        text = f"! violation: {event['constraint']} (during {event['step']})"
    elif kind == "disturbance":
        what = event.get("what") or "disturbance"
        text = (
            f"~ disturbance skipped: {what} ({event['skipped']})"
            if event.get("skipped")
            else f"~ disturbance: {event.get('description', what)}"
        )
    elif kind == "skill_ended" and event.get("outcome") in ("aborted", "failed"):
        message = f" ({event['message']})" if event.get("message") else ""
        text = f"x {event['outcome']}: {event['step']}{message}"
    elif kind == "replan":
        text = f"# replan #{event['number']} ({event['reason']})"
    elif kind == "episode_end":
        text = "= end: " + ("SUCCESS" if event["success"] else f"FAILURE ({event.get('failure_reason')})")
    else:
        return []
    return [f"  @ {when} {text}"]


def _replay_changes(events: Iterable[dict[str, Any]], at: list[int]) -> list[str]:
    nodes: list[dict[str, Any]] | None = None
    previous = ""
    verdicts: dict[str, bool] = {}
    lines: list[str] = []
    for number, event in enumerate(events, start=1):
        at[0] = number
        kind = event["kind"]
        if kind == "tree":
            if event["reason"].startswith("before-"):
                lines.append(f"tick {event['tick']} at {event['t_s']:.2f} s, before {event['reason'][7:]}:")
                lines += render_snapshot(event["nodes"], "".join(n["status"] for n in event["nodes"]))
            nodes = event["nodes"]
            previous = ""
        elif kind == "tick":
            if nodes is None:
                raise DoremiError(
                    "log has a tick before any tree snapshot; is it an events.jsonl from 'doremi-bt run'?"
                )
            status = event["status"]
            if status == previous:
                continue
            header = f"tick {event['tick']} at {event['t_s']:.2f} s:"
            if not previous:
                lines += [header, *render_snapshot(nodes, status)]
            else:
                render_snapshot(nodes, status)  # checks the length
                lines.append(header)
                for node, old, new in zip(nodes, previous, status, strict=True):
                    if old != new:
                        symbol = TYPE_SYMBOLS.get(node["type"], "-->")
                        arrow = f"{STATUS_SYMBOLS.get(old, old)} -> {STATUS_SYMBOLS.get(new, new)}"
                        lines.append(f"{'    ' * node['depth']}{symbol} {node['name']} [{arrow}]")
            previous = status
        else:
            lines += event_line(event, verdicts)
    if nodes is None:
        raise DoremiError("no tree snapshot in the log; is it an events.jsonl from 'doremi-bt run'?")
    return lines


def _replay(
    events: Iterable[dict[str, Any]], ticks: set[int] | None, changes_only: bool, at: list[int]
) -> list[str]:
    nodes: list[dict[str, Any]] | None = None
    previous = ""
    lines: list[str] = []
    for number, event in enumerate(events, start=1):
        at[0] = number
        if event["kind"] == "tree":
            if event["reason"].startswith("before-") and (ticks is None or event["tick"] in ticks):
                lines.append(f"tick {event['tick']} at {event['t_s']:.2f} s, before {event['reason'][7:]}:")
                lines += render_snapshot(event["nodes"], "".join(n["status"] for n in event["nodes"]))
            nodes = event["nodes"]
            previous = ""
        elif event["kind"] == "tick":
            if nodes is None:
                raise DoremiError(
                    "log has a tick before any tree snapshot; is it an events.jsonl from 'doremi-bt run'?"
                )
            status = event["status"]
            wanted = ticks is None or event["tick"] in ticks
            if wanted and (not changes_only or status != previous):
                lines.append(f"tick {event['tick']} at {event['t_s']:.2f} s:")
                lines += render_snapshot(nodes, status)
            previous = status
    if nodes is None:
        raise DoremiError("no tree snapshot in the log; is it an events.jsonl from 'doremi-bt run'?")
    return lines

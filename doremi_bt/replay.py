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
    events: Iterable[dict[str, Any]], ticks: set[int] | None = None, changes_only: bool = False
) -> list[str]:
    """Text for each tick (or only ``ticks``, or only ticks where a status changed). A log that
    is not an ``events.jsonl`` of 'doremi-bt run' (a record lacking a field, a wrong type) is a
    ``DoremiError`` naming the record, never a ``KeyError``."""
    at = [0]  # the record being read, for the error message
    try:
        return _replay(events, ticks, changes_only, at)
    except (KeyError, TypeError, AttributeError, ValueError, IndexError) as error:
        what = f"field {error}" if isinstance(error, KeyError) else f"value ({error})"
        raise DoremiError(
            f"log is not an events.jsonl from 'doremi-bt run': record {at[0]} lacks a usable {what}; "
            f"accepted: the event log 'doremi-bt run' writes as DUMP_DIR/events.jsonl"
        ) from None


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

"""``doremi-bt view RUN_DIR``: one self-contained HTML page (inline script and style, no network)
to step through an episode: a slider over the ticks; the tree with its statuses at that tick
(halted nodes told apart from those that never ran); the detector's camera frame, when the run kept
frames (``run --frames``); one lane per constraint with the detector's answers; disturbances,
violations, aborts and replans as markers; and the plan in force. Drawn from ``events.jsonl``
(and ``frames.jsonl``) alone."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from doremi_bt.errors import DoremiError
from doremi_bt.events import not_a_run_log, read_run_events
from doremi_bt.frames import FRAMES_FILE, read_frames
from doremi_bt.viewer_page import PAGE

VIEW_FILE = "view.html"
HALTED = "H"  # the letter for a node that ran under this tree and is now INVALID
LANE_GAP_S = 1.0  # [s] a query's bar reaches the next query on its constraint, if it comes this soon


def _halted_marked(statuses: Sequence[str]) -> list[str]:
    """Each tick's status letters with ``H`` for a node that ran at an earlier tick of the same
    tree and is now INVALID ('-')."""
    marked = []
    ran: set[int] = set()
    for status in statuses:
        ran.update(i for i, letter in enumerate(status) if letter != "-")
        marked.append("".join(HALTED if c == "-" and i in ran else c for i, c in enumerate(status)))
    return marked


def _marker(event: dict[str, Any]) -> dict[str, Any] | None:
    """A marker for the lanes (kind, time, text), or None for an event that is not one."""
    kind, t_s = event["kind"], float(event.get("t_s", 0.0))
    if kind == "violation":
        text = f"violated: {event['constraint']} (during {event['step']})"
    elif kind == "disturbance":
        text = (
            f"skipped: {event.get('what')} — {event['skipped']}"
            if event.get("skipped")
            else event["description"]
        )
    elif kind == "skill_ended" and event.get("outcome") in ("aborted", "failed"):
        kind = "abort" if event["outcome"] == "aborted" else "failure"
        text = f"{event['outcome']}: {event['step']}" + (
            f" ({event['message']})" if event.get("message") else ""
        )
    elif kind == "replan":
        text = f"replan #{event['number']} ({event['reason']})"
    elif kind == "episode_end":
        text = "end: " + ("SUCCESS" if event["success"] else f"FAILURE ({event.get('failure_reason')})")
    else:
        return None
    return {"kind": kind, "t_s": t_s, "text": str(text)}


def _lanes(events: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Per constraint, the detector's answers in time order, each a bar up to the next answer."""
    lanes: dict[str, list[dict[str, Any]]] = {}
    for event in events:
        if event["kind"] != "detector_query" or event.get("source") != "detector":
            continue
        for constraint, satisfied in event["satisfied"].items():
            lanes.setdefault(constraint, []).append(
                {
                    "t_s": float(event["t_s"]),
                    "answer": str(event["answers"].get(constraint, satisfied)),
                    "ok": bool(satisfied),
                    "step": str(event["step"]),
                }
            )
    for answers in lanes.values():
        for this, following in zip(answers, [*answers[1:], None], strict=True):
            gap = following["t_s"] - this["t_s"] if following else LANE_GAP_S / 4
            this["until_s"] = this["t_s"] + (gap if 0 < gap <= LANE_GAP_S else LANE_GAP_S / 4)
    return lanes


def episode_view_data(
    events: Sequence[dict[str, Any]], frames: Sequence[dict[str, Any]] = ()
) -> dict[str, Any]:
    """What the page shows, as JSON-ready data: trees, ticks (status letters, ``H`` for halted),
    lanes, markers, plans and frames."""
    trees: list[dict[str, Any]] = []
    ticks: list[dict[str, Any]] = []
    plans: list[dict[str, Any]] = []
    markers = [m for m in map(_marker, events) if m is not None]
    for event in events:
        kind = event["kind"]
        if kind == "tree":
            nodes = [{"name": n["name"], "type": n["type"], "depth": n["depth"]} for n in event["nodes"]]
            before = str(event["reason"]).startswith("before-")
            if not (before and trees and trees[-1]["nodes"] == nodes):
                trees.append({"reason": event["reason"], "nodes": nodes})
            if before:  # the tree as the replan found it: a moment of its own on the slider
                status = "".join(n["status"] for n in event["nodes"])
                for plan in plans:  # a new plan is in force only after that moment
                    plan["tick"] = (
                        max(plan["tick"], len(ticks) + 1) if plan["tick"] == len(ticks) else plan["tick"]
                    )
                ticks.append(
                    {
                        "tick": event["tick"],
                        "t_s": float(event["t_s"]),
                        "status": status,
                        "tree": len(trees) - 1,
                        "note": f"before {event['reason'][7:]}",
                    }
                )
        elif kind == "tick":
            if not trees:
                raise DoremiError(
                    "log has a tick before any tree snapshot; is it an events.jsonl from 'doremi-bt run'?"
                )
            if len(event["status"]) != len(trees[-1]["nodes"]):
                raise DoremiError(
                    f"log is inconsistent at tick {event['tick']}: statuses do not match its tree"
                )
            ticks.append(
                {
                    "tick": event["tick"],
                    "t_s": float(event["t_s"]),
                    "status": event["status"],
                    "tree": len(trees) - 1,
                }
            )
        elif kind in ("plan", "replan"):
            plans.append({"t_s": float(event["t_s"]), "text": str(event["plan"]), "tick": len(ticks)})
    if not ticks:
        raise DoremiError("no ticks in the log; accepted: the events.jsonl 'doremi-bt run' writes")
    for tree_index in range(len(trees)):
        mine = [t for t in ticks if t["tree"] == tree_index]
        for tick, marked in zip(mine, _halted_marked([t["status"] for t in mine]), strict=True):
            tick["status"] = marked
    end_s = max([ticks[-1]["t_s"]] + [m["t_s"] for m in markers]) or 1.0
    return {
        "trees": trees,
        "ticks": ticks,
        "plans": plans,
        "markers": markers,
        "lanes": _lanes(events),
        "frames": [
            {"t_s": float(f["t_s"]), "src": "data:image/jpeg;base64," + f["jpeg_base64"]} for f in frames
        ],
        "end_s": end_s,
    }


def write_viewer(run_dir: str | Path) -> Path:
    """Write ``RUN_DIR/view.html`` from the run's ``events.jsonl`` (and ``frames.jsonl``)."""
    folder = Path(run_dir)
    events = read_run_events(folder)
    try:
        data = episode_view_data(events, read_frames(folder / FRAMES_FILE))
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise not_a_run_log(folder, error) from None
    # '</' inside the inline JSON would end the script element early.
    blob = json.dumps(data).replace("</", "<\\/")
    page = PAGE.replace("__TITLE__", html.escape(str(folder.resolve().name))).replace("__DATA__", blob)
    target = folder / VIEW_FILE
    target.write_text(page, encoding="utf-8")
    return target

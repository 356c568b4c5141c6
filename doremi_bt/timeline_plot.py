"""``timeline.png``: an episode over sim time, drawn from its ``events.jsonl`` with matplotlib.

Rows from the top: the skills as bars (coloured by outcome), one row per constraint with the
detector's answers (green yes, red no), and a row of markers: violations (red ✕), disturbances
(orange ▼; a skipped one hollow grey), aborts and failures (purple). Replans are blue vertical
lines across every row. Drawn from the log alone; ``doremi-bt run`` writes it at the end of a run
and ``doremi-bt view`` beside ``view.html``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from doremi_bt.errors import DoremiError
from doremi_bt.events import not_a_run_log, read_run_events

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

TIMELINE_FILE = "timeline.png"
OUTCOME_COLOURS = {
    "succeeded": "#4caf50",
    "failed": "#e53935",
    "aborted": "#fb8c00",
    "running": "#42a5f5",  # never ended in the log (a killed run)
}
OTHER_OUTCOME = "#9e9e9e"
YES, NO = "#43a047", "#e53935"
REPLAN_COLOUR = "#1e88e5"
ANSWER_GAP_S = 1.0  # [s] an answer's bar reaches the next answer on its constraint, if this soon
MAX_LABEL = 48  # characters of a constraint's row label


def _skill_bars(events: Sequence[dict[str, Any]], end_s: float) -> list[tuple[str, float, float, str]]:
    """(step, start, end, outcome) per skill run, in order."""
    bars: list[tuple[str, float, float, str]] = []
    open_: dict[str, float] = {}
    for event in events:
        if event["kind"] == "skill_started":
            open_[str(event["step"])] = float(event.get("t_s", 0.0))
        elif event["kind"] == "skill_ended":
            step = str(event["step"])
            start = open_.pop(step, float(event.get("t_s", 0.0)))
            bars.append((step, start, float(event.get("t_s", start)), str(event.get("outcome", "?"))))
    bars += [(step, start, end_s, "running") for step, start in open_.items()]
    return bars


def _answers(events: Sequence[dict[str, Any]]) -> dict[str, list[tuple[float, bool]]]:
    """Per constraint, the detector's verdicts (time, satisfied) in order (oracle checks left out)."""
    lanes: dict[str, list[tuple[float, bool]]] = {}
    for event in events:
        if event["kind"] == "detector_query" and event.get("source") == "detector":
            for constraint, satisfied in event["satisfied"].items():
                lanes.setdefault(str(constraint), []).append((float(event["t_s"]), bool(satisfied)))
    return lanes


def _short(text: str) -> str:
    return text if len(text) <= MAX_LABEL else text[: MAX_LABEL - 1] + "…"


def timeline_figure(events: Sequence[dict[str, Any]], title: str = "") -> Figure:
    """The timeline as a matplotlib figure (not yet saved); its artists carry ``gid``s
    (``skill:<outcome>``, ``answer:yes|no``, ``violation``, ``disturbance``,
    ``disturbance:skipped``, ``abort``, ``failure``, ``replan``) so a test can find what was drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    times = [float(e["t_s"]) for e in events if isinstance(e.get("t_s"), int | float)]
    if not times:
        raise DoremiError("no timed events in the log; accepted: the events.jsonl 'doremi-bt run' writes")
    end_s = max(max(times), 1e-3)
    bars = _skill_bars(events, end_s)
    lanes = _answers(events)
    steps = list(dict.fromkeys(step for step, *_ in bars))
    rows = [*(f"skill {_short(s)}" for s in steps), *(_short(c) for c in lanes), "events"]
    figure = Figure(figsize=(11, 1.2 + 0.32 * len(rows)))
    axis = figure.add_subplot()
    y_of = {label: len(rows) - 1 - i for i, label in enumerate(rows)}

    for step, start, end, outcome in bars:
        y = y_of[f"skill {_short(step)}"]
        colour = OUTCOME_COLOURS.get(outcome, OTHER_OUTCOME)
        axis.barh(
            y, max(end - start, end_s / 400), left=start, height=0.6, color=colour, gid=f"skill:{outcome}"
        )
    for constraint, answers in lanes.items():
        y = y_of[_short(constraint)]
        for (t_s, ok), following in zip(answers, [*answers[1:], None], strict=True):
            gap = following[0] - t_s if following else ANSWER_GAP_S / 4
            width = gap if 0 < gap <= ANSWER_GAP_S else ANSWER_GAP_S / 4
            axis.barh(
                y, width, left=t_s, height=0.5, color=YES if ok else NO, gid=f"answer:{'yes' if ok else 'no'}"
            )
    y = y_of["events"]
    for event in events:
        kind, t_s = event["kind"], float(event.get("t_s", 0.0))
        if kind == "violation":
            axis.plot([t_s], [y], marker="X", color=NO, markersize=11, linestyle="", gid="violation")
        elif kind == "disturbance" and event.get("skipped"):
            axis.plot(
                [t_s],
                [y],
                marker="v",
                markerfacecolor="none",
                markeredgecolor="#757575",
                markersize=9,
                linestyle="",
                gid="disturbance:skipped",
            )
        elif kind == "disturbance":
            axis.plot([t_s], [y], marker="v", color="#fb8c00", markersize=9, linestyle="", gid="disturbance")
        elif kind == "skill_ended" and event.get("outcome") in ("aborted", "failed"):
            gid = "abort" if event["outcome"] == "aborted" else "failure"
            axis.plot([t_s], [y], marker="s", color="#8e24aa", markersize=7, linestyle="", gid=gid)
        elif kind == "replan":
            axis.axvline(t_s, color=REPLAN_COLOUR, linewidth=1.5, linestyle="--", gid="replan")
            axis.text(
                t_s, len(rows) - 0.45, f" replan #{event.get('number', '?')}", color=REPLAN_COLOUR, fontsize=8
            )

    axis.set_yticks(range(len(rows)), list(reversed(rows)), fontsize=8)
    axis.set_ylim(-0.7, len(rows) - 0.2)
    axis.set_xlim(0, end_s * 1.02)
    axis.set_xlabel("sim time [s]")
    axis.grid(axis="x", alpha=0.3)
    ending = next((e for e in reversed(events) if e["kind"] == "episode_end"), None)
    result = ""
    if ending is not None:
        result = "SUCCESS" if ending.get("success") else f"FAILURE ({ending.get('failure_reason')})"
    axis.set_title(" · ".join(part for part in (title, result) if part), fontsize=10)
    handles: list[Artist] = [
        Patch(color=OUTCOME_COLOURS[o], label=f"skill {o}") for o in ("succeeded", "aborted", "failed")
    ]
    handles += [
        Patch(color=YES, label="detector: yes"),
        Patch(color=NO, label="detector: no"),
        Line2D([], [], marker="X", color=NO, linestyle="", label="violation"),
        Line2D([], [], marker="v", color="#fb8c00", linestyle="", label="disturbance"),
        Line2D(
            [],
            [],
            marker="v",
            markerfacecolor="none",
            markeredgecolor="#757575",
            linestyle="",
            label="skipped",
        ),
        Line2D([], [], marker="s", color="#8e24aa", linestyle="", label="abort / failure"),
        Line2D([], [], color=REPLAN_COLOUR, linestyle="--", label="replan"),
    ]
    axis.legend(
        handles=handles,
        fontsize=7,
        ncol=len(handles),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.35 if len(rows) < 6 else -0.12),
        frameon=False,
    )
    figure.tight_layout()
    return figure


def write_timeline(run_dir: str | Path) -> Path:
    """Write ``RUN_DIR/timeline.png`` from ``RUN_DIR/events.jsonl``."""
    folder = Path(run_dir)
    events = read_run_events(folder)
    try:
        figure = timeline_figure(events, title=folder.resolve().name)
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise not_a_run_log(folder, error) from None
    target = folder / TIMELINE_FILE
    figure.savefig(target, dpi=100, bbox_inches="tight")
    return target

"""No-progress detection: the same step failing again with nothing changed in what the detector
reports is recognised, told to the planner, and after ``max_repeats`` ends the episode.

A recovery replan repeats an earlier one when the step that failed, how it ended and the feedback
on it are the same, no step has succeeded since, and the detector's answers did not change while
the step ran (a drop seen as "holding: yes" then "no" is a change: the world moved). It reads only
what a real robot has (the plan and the detector's answers), never the simulator.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from doremi_bt.plan import Feedback

_STEP_INDEX = re.compile(r"\(\d+\)\s*")  # "(12) Pick the red block" names the same step as "(3) ..."
PROGRESS_SOURCE = "Progress"
_NOTE = re.compile(r"^(?P<action>.+) (?P<outcome>\w+) (?P<repeats>\d+) times in a row with nothing changed$")


def progress_note(action: str, outcome: str, repeats: int) -> Feedback:
    """What the planner is told of a step ending the same way again: "[Progress: Place the red
    block on the table failed 2 times in a row with nothing changed]"."""
    return Feedback(f"{action} {outcome} {repeats} times in a row with nothing changed", PROGRESS_SOURCE)


def stalled_actions(feedback: Sequence[Feedback], outcome: str = "failed") -> set[str]:
    """The actions the feedback's progress notes say ended as ``outcome`` again with nothing
    changed ("Place the red block on the table"); a planner reads them to try something else."""
    notes = (_NOTE.match(item.text) for item in feedback if item.source == PROGRESS_SOURCE)
    return {note["action"] for note in notes if note is not None and note["outcome"] == outcome}


class NoProgressGuard:
    """Counts recovery replans that repeat one another; an observer of the episode's events."""

    def __init__(self) -> None:
        self._repeats: Counter[tuple[str, ...]] = Counter()
        self._answers: dict[str, set[tuple[tuple[str, bool], ...]]] = {}  # per running step label
        self._progress = False  # since the last replan: a step succeeded, or the answers changed

    def observe(self, event: Mapping[str, Any]) -> None:
        kind = event["kind"]
        if kind == "skill_started":
            self._answers[str(event["step"])] = set()
        elif kind == "detector_query" and event.get("step") in self._answers:
            answers = self._answers[str(event["step"])]
            answers.add(tuple(sorted(event["satisfied"].items())))
            if len(answers) > 1:
                self._progress = True
        elif kind == "skill_ended":
            self._answers.pop(str(event["step"]), None)

    def repeats(
        self, action: str, outcome: str, feedback: Sequence[Feedback], *, recovery: bool, moved_on: bool
    ) -> int:
        """How many times in a row (this one included) the step ``action`` has ended as ``outcome``
        with this ``feedback`` and nothing changed. ``moved_on``: another step succeeded since the
        last replan. A routine replan, or one after progress, starts the count anew (0)."""
        progressed, self._progress = self._progress or moved_on, False
        if progressed or not recovery:
            self._repeats.clear()
        if not recovery:
            return 0
        key = (action, outcome, *(_STEP_INDEX.sub("", item.render()) for item in feedback))
        self._repeats[key] += 1
        return self._repeats[key]

"""Ground truth beside the detector, for honest figures: when each watched constraint last became
false in the world, so a violation's reaction latency is measured from the change that made *that*
constraint false, and a violation the world does not bear out is counted as a false abort.

The episode asks the oracle (the simulator's ground truth) about the constraints of the running
steps after every control period. These calls are bookkeeping, not detector queries: they are not
logged as queries and no node sees them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from doremi_bt.detector import Detector, ask_detector
from doremi_bt.errors import DetectorError
from doremi_bt.plan import Constraint
from doremi_bt.world import World


@dataclass(frozen=True)
class Judgement:
    """What the world says of a violation: a true one and how long ago it became false, or a
    false alarm (the constraint held)."""

    false_alarm: bool
    latency_s: float | None = None  # [s] from the world change to the violation; None on a false alarm


class TruthWatch:
    """Follows the truth of the constraints it is told to watch."""

    def __init__(self, oracle: Detector, world: World) -> None:
        self.oracle = oracle
        self.world = world
        self._holds: dict[str, bool] = {}
        self._false_since: dict[str, float] = {}  # [s] when each constraint last went false
        self._unjudged: set[str] = set()  # sentences the oracle cannot read (a VLM-only wording)
        self._asked_s: dict[str, float] = {}  # [s] when each was last asked: once per instant

    def update(self, constraints: Sequence[Constraint], now_s: float) -> None:
        """Ask the oracle about ``constraints`` now and note those that just became false."""
        watched = [
            c
            for c in dict.fromkeys(constraints)
            if c.text not in self._unjudged and self._asked_s.get(c.text) != now_s
        ]
        if not watched:
            return
        observation = self.world.observe()
        try:
            verdicts = ask_detector(self.oracle, observation, watched, "(ground truth)", now_s)
        except DetectorError:  # find the sentence it cannot read, and stop asking about it
            for constraint in watched:
                try:
                    ask_detector(self.oracle, observation, [constraint], "(ground truth)", now_s)
                except DetectorError:
                    self._unjudged.add(constraint.text)
            self.update(watched, now_s)
            return
        for constraint, verdict in zip(watched, verdicts, strict=True):
            text = constraint.text
            if not verdict.satisfied and self._holds.get(text, True):
                self._false_since[text] = now_s
            self._holds[text] = verdict.satisfied
            self._asked_s[text] = now_s

    def judge(self, constraint: Constraint, now_s: float) -> Judgement | None:
        """A violation of ``constraint`` called at ``now_s`` (None: the oracle cannot judge it)."""
        self.update([constraint], now_s)
        if constraint.text not in self._holds:
            return None
        if self._holds[constraint.text]:
            return Judgement(false_alarm=True)
        return Judgement(false_alarm=False, latency_s=round(now_s - self._false_since[constraint.text], 6))

"""The detector protocol: answer a batch of constraint texts about one observation.

A detector returns one answer per constraint, in order: a probability that it holds (a float in
[0, 1], as a VLM scoring Yes against No gives) or a verdict (a bool, as an oracle gives).
``to_verdicts`` normalises both into ``Verdict``s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from doremi_bt.errors import DetectorError
from doremi_bt.plan import Constraint

Answer = float | bool


@dataclass(frozen=True)
class Verdict:
    """Whether a constraint holds, with the detector's probability when it gave one."""

    satisfied: bool
    probability: float | None = None

    def __str__(self) -> str:
        word = "yes" if self.satisfied else "no"
        return word if self.probability is None else f"{word} (p={self.probability:.2f})"


@runtime_checkable
class Detector(Protocol):
    """Judges constraints on an observation (an image, a simulator state, ...)."""

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> Sequence[Answer | Verdict]: ...


def to_verdicts(
    answers: Sequence[Answer | Verdict], constraints: Sequence[Constraint], threshold: float = 0.5
) -> list[Verdict]:
    """Normalise a detector's answers, rejecting a wrong count or a value that is not an answer."""
    if isinstance(answers, (str, bytes)) or not isinstance(answers, Sequence):
        raise DetectorError(
            f"detector returned {type(answers).__name__}; expected a sequence of one probability "
            f"(float in [0, 1]) or verdict (bool) per constraint"
        )
    if len(answers) != len(constraints):
        raise DetectorError(
            f"detector answered {len(answers)} time(s) for {len(constraints)} constraint(s) "
            f"{[c.text for c in constraints]}; expected one answer per constraint"
        )
    verdicts = []
    for answer, constraint in zip(answers, constraints, strict=True):
        if isinstance(answer, Verdict):
            verdicts.append(answer)
        elif isinstance(answer, bool):
            verdicts.append(Verdict(answer))
        elif isinstance(answer, (int, float)) and not math.isnan(answer) and 0.0 <= answer <= 1.0:
            verdicts.append(Verdict(float(answer) >= threshold, float(answer)))
        else:
            raise DetectorError(
                f"detector answered {answer!r} for {constraint.text!r}; expected a probability in [0, 1] "
                f"or a bool"
            )
    return verdicts

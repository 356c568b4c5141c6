"""The feedback text the planner reads: every "X" / "not X" clause is made here, by ``state_clause``.

violation_feedback(["The red block is on the brown block"], {"The robot is holding green block": True})
-> Feedback("the red block is not on the brown block, the robot is holding green block")
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from doremi_bt.facts import as_clause, negate_sentence
from doremi_bt.plan import Constraint, Feedback


def state_clause(sentence: str, satisfied: bool) -> str:
    """ "the red block is on the brown block" when it holds, else "the red block is not on ..."."""
    return as_clause(sentence) if satisfied else negate_sentence(sentence)


def _joined(clauses: Iterable[str], source: str = "Detector feedback") -> Feedback | None:
    unique = list(dict.fromkeys(clauses))
    return Feedback(", ".join(unique), source) if unique else None


def violation_feedback(violated: Sequence[str], latest: Mapping[str, bool]) -> Feedback | None:
    """The violated constraints first, then what the detector last said of the step's others."""
    clauses = [state_clause(text, False) for text in violated]
    clauses += [state_clause(text, held) for text, held in latest.items() if text not in violated]
    return _joined(clauses)


def step_failure_feedback(label: str, seen: Iterable[tuple[Constraint, bool]]) -> Feedback:
    """A step that failed by itself: which one, and what the detector sees of its constraints now."""
    clauses = [f"{label} did not succeed"]
    clauses += [state_clause(constraint.text, held) for constraint, held in seen]
    feedback = _joined(clauses)
    assert feedback is not None  # the label is always there
    return feedback


def step_state_feedback(seen: Iterable[tuple[Constraint, bool]]) -> Feedback | None:
    """What the detector sees of an interrupted step's constraints (a periodic replan cut it off)."""
    return _joined(state_clause(c.text, held) for c, held in seen)


def success_check_feedback(checked: Iterable[tuple[Constraint, bool]]) -> Feedback | None:
    """Inner Monologue's success detector at a step's end."""
    return _joined((state_clause(c.text, held) for c, held in checked), "Success detector")


def scene_feedback(seen: Iterable[tuple[Constraint, bool]]) -> Feedback:
    """A scene description: the describable facts the detector judges true."""
    clauses = [as_clause(c.text) for c, held in seen if held]
    return Feedback(", ".join(clauses) if clauses else "nothing of note", "Scene description")

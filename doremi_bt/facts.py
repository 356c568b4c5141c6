"""Facts: the predicate behind a constraint sentence ("The red block is on the brown block").

Oracles evaluate facts on a simulator's state, skills declare the facts they achieve or end, and
rule planners read detector feedback back into facts. Sentences outside this small grammar are
still valid constraints (a VLM can judge any text); they just have no ``Fact``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from doremi_bt.errors import PlanParseError

_ARTICLE = r"(?:the\s+|a\s+|an\s+)?"
_NAME = r"([a-z0-9][a-z0-9 _-]*?)"
# A name before " is ...": words without the word "is", so the sentence splits at its first "is"
# and matching stays linear in the text (a name that may hold "is" backtracks quadratically).
_SUBJECT = r"([a-z0-9][a-z0-9_-]*(?: (?!is(?: |$))[a-z0-9_-]+)*?)"
_PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("holding", re.compile(rf"^{_ARTICLE}robot\s+is\s+(not\s+)?holding\s+{_ARTICLE}{_NAME}$")),
    ("on", re.compile(rf"^{_ARTICLE}{_SUBJECT}\s+is\s+(not\s+)?on\s+(?:top\s+of\s+)?{_ARTICLE}{_NAME}$")),
    ("in", re.compile(rf"^{_ARTICLE}{_SUBJECT}\s+is\s+(not\s+)?in(?:side)?\s+{_ARTICLE}{_NAME}$")),
    ("at", re.compile(rf"^{_ARTICLE}robot\s+is\s+(not\s+)?at\s+{_ARTICLE}{_NAME}$")),
    ("path_clear", re.compile(rf"^{_ARTICLE}path\s+in\s+front\s+is\s+(not\s+)?clear$")),
    # Upright (a humanoid that has not fallen): "is standing", "is not standing"; "has fallen" negates.
    ("standing", re.compile(rf"^{_ARTICLE}robot\s+(?:is\s+(not\s+)?(?:standing|upright)|(has\s+fallen))$")),
    # The paper's wording of the same fact: "no obstacle in front" holds, "an obstacle" violates it.
    (
        "obstacle",
        re.compile(
            r"^there\s+is\s+(no|an?)\s+obstacles?\s+(?:in\s+(?:the\s+)?front|ahead)(?:\s+of\s+the\s+robot)?$"
        ),
    ),
)
FACT_FORMS = (
    "The robot is holding <obj>",
    "The <a> is on the <b>",
    "The <a> is in the <b>",
    "The robot is at the <place>",
    "The path in front is clear",
    "There is no obstacle in front",
    "The robot is standing",
)


@dataclass(frozen=True)
class Fact:
    """A ground predicate, e.g. ``Fact("on", ("red block", "brown block"))``; ``negated`` flips it."""

    predicate: str
    args: tuple[str, ...] = ()
    negated: bool = False

    def positive(self) -> Fact:
        return Fact(self.predicate, self.args)

    def negate(self) -> Fact:
        return Fact(self.predicate, self.args, not self.negated)

    def sentence(self) -> str:
        """The fact in the planner's words, lower case: "the red block is not on the brown block"."""
        neg = "not " if self.negated else ""
        if self.predicate == "holding":
            return f"the robot is {neg}holding {self.args[0]}"
        if self.predicate in ("on", "in"):
            return f"the {self.args[0]} is {neg}{self.predicate} the {self.args[1]}"
        if self.predicate == "at":
            return f"the robot is {neg}at the {self.args[0]}"
        if self.predicate == "path_clear":
            return "there is an obstacle in front" if self.negated else "there is no obstacle in front"
        if self.predicate == "standing":
            return f"the robot is {neg}standing"
        return f"{neg}{self.predicate}({', '.join(self.args)})"


def sentence_key(sentence: str) -> Fact | str:
    """What a sentence states, to compare two: its fact where the grammar reads it (so "There is
    no obstacle in front." and "there is no obstacle in front" match), else its lower-cased words."""
    return parse_fact(sentence) or " ".join(sentence.strip().rstrip(".").lower().split())


@lru_cache(maxsize=4096)  # a Fact is frozen; the loop reads the same few sentences every step
def parse_fact(sentence: str) -> Fact | None:
    """The fact a sentence states, or ``None`` when it is outside the grammar."""
    text = " ".join(sentence.strip().rstrip(".").lower().split())
    for predicate, pattern in _PATTERNS:
        found = pattern.match(text)
        if found is None:
            continue
        groups = found.groups()
        if predicate in ("holding", "at"):
            return Fact(predicate, (groups[1].strip(),), negated=groups[0] is not None)
        if predicate == "path_clear":
            return Fact(predicate, (), negated=groups[0] is not None)
        if predicate == "standing":
            return Fact(predicate, (), negated=groups[0] is not None or groups[1] is not None)
        if predicate == "obstacle":
            return Fact("path_clear", (), negated=groups[0] != "no")
        return Fact(predicate, (groups[0].strip(), groups[2].strip()), negated=groups[1] is not None)
    return None


def require_fact(sentence: str) -> Fact:
    """Like ``parse_fact`` but raise when the sentence is outside the grammar."""
    fact = parse_fact(sentence)
    if fact is None:
        raise PlanParseError(f"cannot read {sentence!r} as a fact; accepted forms: {', '.join(FACT_FORMS)}")
    return fact


def as_clause(sentence: str) -> str:
    """A constraint as part of a feedback sentence: first letter lower-cased."""
    text = sentence.strip()
    return text[:1].lower() + text[1:]


def negate_sentence(sentence: str) -> str:
    """The violation text for a constraint: "the red block is not on the brown block"."""
    fact = parse_fact(sentence)
    if fact is not None:
        return fact.negate().sentence()
    lowered = as_clause(sentence)
    if " is not " in lowered:
        return lowered.replace(" is not ", " is ", 1)
    if " is " in lowered:
        return lowered.replace(" is ", " is not ", 1)
    return f"not ({lowered})"

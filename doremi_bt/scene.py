"""A scene description that can be true: each object in one place at a time.

A detector answers each describable sentence on its own, so it can read "the red block is on the
brown block" and "the red block is on the green block" both Yes, or a block both held and on the
table. No world holds both, and a planner told both acts on the wrong one (Inner Monologue's rule
planner unstacks a correctly placed block again at every step end). Of the sentences read true
that place the same object (held, on something, in something), only the most probable is kept;
then, as the robot holds one thing at a time, only the most probable "holding" left.
"""

from __future__ import annotations

from collections.abc import Iterable

from doremi_bt.detector import Verdict
from doremi_bt.facts import parse_fact
from doremi_bt.plan import Constraint

LOCATING = ("holding", "on", "in")  # predicates whose first argument is where an object is


def located_object(constraint: Constraint) -> str | None:
    """The object whose place the sentence states ("red block" of "The red block is on the
    table"), or None when it states none (a path, the robot standing, a negated fact)."""
    located = _location(constraint)
    return located[0] if located is not None else None


def _location(constraint: Constraint) -> tuple[str, str] | None:
    """(object, predicate) of a sentence that places an object, else None."""
    fact = parse_fact(constraint.text)
    if fact is None or fact.negated or fact.predicate not in LOCATING or not fact.args:
        return None
    return fact.args[0].lower(), fact.predicate


def _all_but_likeliest(pairs: list[tuple[Constraint, Verdict]], indices: list[int]) -> set[int]:
    likeliest = max(indices, key=lambda i: pairs[i][1].probability or 0.0)  # the first of a tie
    return {i for i in indices if i != likeliest}


def consistent_scene(seen: Iterable[tuple[Constraint, Verdict]]) -> list[tuple[Constraint, bool]]:
    """``(sentence, holds)`` per sentence, in order, with at most one place per object and one
    object held: among an object's sentences read true, the one of highest probability holds and
    the rest are dropped to False; then among the "holding" sentences still true, likewise.
    Verdicts without a probability (an oracle's) are taken as they are: a detector that gives none
    gives no way to choose."""
    pairs = list(seen)
    places: dict[str, list[int]] = {}  # object -> indices of its places read true, with a probability
    holdings: list[int] = []  # the "holding" ones among them
    for index, (constraint, verdict) in enumerate(pairs):
        located = _location(constraint)
        if located is not None and verdict.satisfied and verdict.probability is not None:
            places.setdefault(located[0], []).append(index)
            if located[1] == "holding":
                holdings.append(index)
    dropped: set[int] = set()
    for indices in places.values():
        dropped |= _all_but_likeliest(pairs, indices)
    held = [i for i in holdings if i not in dropped]
    if held:
        dropped |= _all_but_likeliest(pairs, held)
    return [
        (constraint, verdict.satisfied and i not in dropped) for i, (constraint, verdict) in enumerate(pairs)
    ]

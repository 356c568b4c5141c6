"""Detectors fused per constraint: each constraint goes to the detector for its fact's predicate.

``--detector holding=suction,*=vlm`` asks the suction cup's sensor whether the robot holds a
block and the VLM everything else. ``FusedDetector`` splits a step's batch by predicate
(``doremi_bt.facts.parse_fact(text).predicate``; a sentence outside the fact grammar goes to
``*``), asks each detector once for its share, and puts the answers back in the batch's order.
``AllOf`` is the combination rule where two detectors answer the same kind
(``holding=suction+vlm``): the constraint holds only when every member says it holds.

The spec grammar (``parse_fused_spec``):

* A spec is **fused** when it holds an ``=`` and no ``:`` comes before its first ``=``
  (``holding=suction``). ``oracle:tpr=0.9,fpr=0.1`` has its first ``=`` after a ``:``: it is an
  ordinary spec (the oracle with a confusion argument), exactly as before.
* Routes are separated by ``;`` or ``,``. A ``,``-separated piece that does not begin with
  ``KEY=`` (``KEY`` a route key) continues the previous route's detector argument, so
  ``holding=suction,*=oracle:tpr=0.9,fpr=0.1`` is two routes, the second ``oracle:tpr=0.9,fpr=0.1``.
* A route key is a fact predicate (``ROUTE_KEYS``) or ``*`` (every other constraint, sentences
  outside the fact grammar included); each key at most once.
* A route's value is one detector spec, or several joined by ``+`` (all must say yes).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from doremi_bt.detector import (
    Detector,
    Verdict,
    detector_confirmations,
    detector_latency,
    detector_name,
    to_verdicts,
)
from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.facts import parse_fact
from doremi_bt.plan import Constraint

# The predicates ``parse_fact`` yields ("There is no obstacle in front" reads as path_clear).
ROUTE_KEYS = ("holding", "on", "in", "at", "path_clear", "standing")
DEFAULT_KEY = "*"
ACCEPTED_KEYS = (*ROUTE_KEYS, DEFAULT_KEY)


def route_key(constraint: Constraint) -> str:
    """The route a constraint takes: its fact's predicate, or ``*`` outside the fact grammar."""
    fact = parse_fact(constraint.text)
    return fact.predicate if fact is not None else DEFAULT_KEY


class AllOf:
    """Several detectors answering the same constraints: a constraint holds when all say it holds.

    Each member is asked once per call, in order. The probability is the smallest of the members'
    when every member gave one (so it crosses 0.5 exactly when the verdict does), else none.
    """

    def __init__(self, members: Sequence[Detector]) -> None:
        if len(members) < 2:
            raise ConfigError(f"AllOf needs two detectors or more, got {len(members)}")
        self.members: tuple[Detector, ...] = tuple(members)

    @property
    def confirmations(self) -> int:
        return max(detector_confirmations(member) for member in self.members)

    @property
    def latency_s(self) -> float:
        return max(detector_latency(member) for member in self.members)

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[Verdict]:
        answers = [_ask(member, observation, constraints, detector_name(member)) for member in self.members]
        combined = []
        for verdicts in zip(*answers, strict=True):
            probabilities = [v.probability for v in verdicts]
            satisfied = all(v.satisfied for v in verdicts)
            hedged = not satisfied and all(v.satisfied or v.hedged for v in verdicts)  # no sure No
            if all(p is not None for p in probabilities):
                lowest = min(p for p in probabilities if p is not None)
                combined.append(Verdict(satisfied, lowest, hedged=hedged))
            else:
                combined.append(Verdict(satisfied, hedged=hedged))
        return combined

    def __repr__(self) -> str:
        return f"AllOf({', '.join(repr(m) for m in self.members)})"


class FusedDetector:
    """Routes each constraint to ``routes[predicate]``, or to ``default`` for any other one.

    One ``detect`` call asks each routed detector at most once (with its share of the batch, in
    the batch's order) and answers in the batch's order. A constraint with no route and no
    default is a ``DetectorError`` naming the accepted keys. A constraint needs as many
    consecutive "No" answers as the detector it is routed to asks for (``confirmations_for``);
    ``confirmations`` is the largest of the members'. The batch's answers arrive with the slowest
    member's (``latency_s``, the largest).
    """

    def __init__(self, routes: Mapping[str, Detector], default: Detector | None = None) -> None:
        unknown = sorted(set(routes) - set(ROUTE_KEYS))
        if unknown:
            raise ConfigError(
                f"fused detector: unknown route key(s) {unknown}; accepted: {', '.join(ACCEPTED_KEYS)}"
            )
        if not routes and default is None:
            raise ConfigError("fused detector needs at least one route or a default ('*')")
        self.routes: dict[str, Detector] = dict(routes)
        self.default: Detector | None = default

    def members(self) -> list[Detector]:
        return [*self.routes.values(), *([self.default] if self.default is not None else [])]

    @property
    def confirmations(self) -> int:
        return max(detector_confirmations(member) for member in self.members())

    def confirmations_for(self, constraint: Constraint) -> int:
        key = self._route(constraint)
        member = self.default if key == DEFAULT_KEY else self.routes[key]
        assert member is not None  # _route gives "*" only with a default
        return detector_confirmations(member, constraint)

    @property
    def latency_s(self) -> float:
        return max(detector_latency(member) for member in self.members())

    def _route(self, constraint: Constraint) -> str:
        key = route_key(constraint)
        if key in self.routes:
            return key
        if self.default is not None:
            return DEFAULT_KEY
        accepted = ", ".join(self.routes)
        raise DetectorError(
            f"fused detector has no route for {constraint.text!r} (its kind: {key!r}); "
            f"routes: {accepted}; add '*=DETECTOR' for the rest (accepted keys: {', '.join(ACCEPTED_KEYS)})"
        )

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[Verdict]:
        shares: dict[str, list[int]] = {}
        for index, constraint in enumerate(constraints):
            shares.setdefault(self._route(constraint), []).append(index)
        answers: list[Verdict | None] = [None] * len(constraints)
        for key, indices in shares.items():
            detector = self.default if key == DEFAULT_KEY else self.routes[key]
            assert detector is not None  # _route gives "*" only with a default
            share = [constraints[i] for i in indices]
            for i, verdict in zip(indices, _ask(detector, observation, share, key), strict=True):
                answers[i] = verdict
        return [answer for answer in answers if answer is not None]

    def __repr__(self) -> str:
        parts = [f"{key}={detector!r}" for key, detector in self.routes.items()]
        if self.default is not None:
            parts.append(f"*={self.default!r}")
        return f"FusedDetector({', '.join(parts)})"


def _ask(
    detector: Detector, observation: Any, constraints: Sequence[Constraint], label: str
) -> list[Verdict]:
    """One member's answers as verdicts; its errors name the member."""
    try:
        return to_verdicts(detector.detect(observation, constraints), constraints)
    except DetectorError as error:
        raise DetectorError(f"{label} ({detector_name(detector)}): {error}") from error


def is_fused_spec(spec: str) -> bool:
    """``holding=suction,*=vlm`` is fused; ``oracle:tpr=0.9,fpr=0.1`` (``:`` before ``=``) is not."""
    head, sep, _ = spec.partition("=")
    return bool(sep) and ":" not in head


def parse_fused_spec(spec: str) -> dict[str, list[str]]:
    """``"holding=suction+vlm,*=oracle:tpr=0.9,fpr=0.1"`` ->
    ``{"holding": ["suction", "vlm"], "*": ["oracle:tpr=0.9,fpr=0.1"]}`` (see the module doc)."""
    example = "e.g. 'holding=suction,*=oracle' or 'holding=suction+vlm;*=vlm'"
    routes: dict[str, str] = {}
    last: str | None = None
    for group in spec.split(";"):
        for position, piece in enumerate(group.split(",")):
            key, sep, value = piece.partition("=")
            key = key.strip()
            if sep and key in ACCEPTED_KEYS:
                if key in routes:
                    raise ConfigError(
                        f"detector spec {spec!r} routes {key!r} twice; join detectors with '+' "
                        f"(both must say yes), {example}"
                    )
                routes[key] = value.strip()
                last = key
            elif position > 0 and last is not None and ":" in routes[last] and piece.strip():
                routes[last] = f"{routes[last]},{piece.strip()}"  # "oracle:tpr=0.9" + "fpr=0.1"
            else:
                raise ConfigError(
                    f"detector spec {spec!r}: {piece.strip()!r} is not a route 'KIND=DETECTOR'; "
                    f"accepted kinds: {', '.join(ACCEPTED_KEYS)}; {example}"
                )
    parsed: dict[str, list[str]] = {}
    for key, value in routes.items():
        members = [member.strip() for member in value.split("+")]
        if not all(members):
            raise ConfigError(f"detector spec {spec!r}: route {key!r} names no detector; {example}")
        parsed[key] = members
    return parsed


def build_fused_detector(spec: str, make: Callable[[str], Detector]) -> FusedDetector:
    """The ``FusedDetector`` of a fused spec; ``make`` builds one member from its sub-spec."""
    routes: dict[str, Detector] = {}
    default: Detector | None = None
    for key, members in parse_fused_spec(spec).items():
        built = [make(member) for member in members]
        detector: Detector = built[0] if len(built) == 1 else AllOf(built)
        if key == DEFAULT_KEY:
            default = detector
        else:
            routes[key] = detector
    return FusedDetector(routes, default)

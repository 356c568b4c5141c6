"""The plan model and the planner text format of the DoReMi paper's appendix.

A plan line reads::

    (3) Pick the green block, [Constraint: The robot is holding green block, the red block is on
    the brown block], [Detector feedback: the red block is not on the brown block],

``parse_line`` turns such text into a ``PlanLine`` and ``render_line`` writes it back; the two
round-trip. The action phrase ("Pick the green block") is matched against ``ActionTemplate``s,
which map it to a skill name and its arguments.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from string import Formatter

from doremi_bt.errors import PlanParseError

EXPECTED_FORM = (
    "(N) <action>, [Constraint: <constraint>, <constraint>, ...], [Detector feedback: <text>],"
    "  e.g. '(1) Pick the red block, [Constraint: The robot is holding red block],'"
)
# Characters that delimit the format and so cannot appear inside its fields.
_RESERVED = frozenset("[]\n\r")
FEEDBACK_SOURCES = ("Detector feedback", "Success detector", "Scene description", "Progress")
DONE_WORDS = ("done", "finished", "task complete")


def _check_field(kind: str, text: str, *, allow_comma: bool) -> str:
    stripped = text.strip()
    if not stripped:
        raise PlanParseError(f"empty {kind}; expected the form {EXPECTED_FORM}")
    bad = sorted(c for c in set(stripped) if c in _RESERVED or (c == "," and not allow_comma))
    if bad:
        raise PlanParseError(
            f"{kind} {stripped!r} contains {''.join(bad)!r}, which the plan format reserves "
            f"(',' separates constraints, '[' and ']' delimit fields)"
        )
    return stripped


@dataclass(frozen=True)
class Constraint:
    """A condition that must hold while a step runs, in the planner's own words."""

    text: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "text", _check_field("constraint", self.text, allow_comma=False))

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Step:
    """One planned skill call: ``Step("place", ("red block", "brown block"), (Constraint(...),))``."""

    skill: str
    args: tuple[str, ...] = ()
    constraints: tuple[Constraint, ...] = ()

    def __post_init__(self) -> None:
        if not self.skill or not self.skill.strip():
            raise PlanParseError("a step needs a skill name, e.g. Step('pick', ('red block',))")
        object.__setattr__(self, "args", tuple(self.args))
        for arg in self.args:
            _check_field(f"argument of {self.skill}", arg, allow_comma=False)
        object.__setattr__(
            self,
            "constraints",
            tuple(c if isinstance(c, Constraint) else Constraint(c) for c in self.constraints),
        )


@dataclass(frozen=True)
class Feedback:
    """Text the framework adds to a plan line for the planner, e.g. a detected violation."""

    text: str
    source: str = "Detector feedback"

    def __post_init__(self) -> None:
        if self.source not in FEEDBACK_SOURCES:
            raise PlanParseError(f"unknown feedback source {self.source!r}; accepted: {FEEDBACK_SOURCES}")
        object.__setattr__(self, "text", _check_field("feedback", self.text, allow_comma=True))

    def render(self) -> str:
        return f"[{self.source}: {self.text}]"


@dataclass(frozen=True)
class PlanLine:
    """A numbered line of planner text: a step (``None`` for "Done") and any feedback on it."""

    index: int | None
    step: Step | None
    feedback: tuple[Feedback, ...] = field(default=())

    @property
    def done(self) -> bool:
        return self.step is None


class ActionTemplate:
    """Maps an action phrase such as ``"Place the {obj} on the {receptacle}"`` to a skill and args."""

    def __init__(self, skill: str, pattern: str) -> None:
        self.skill = skill
        self.pattern = pattern
        self.slots = tuple(name for _, name, _, _ in Formatter().parse(pattern) if name)
        parts = []
        for literal, name, _, _ in Formatter().parse(pattern):
            parts.append(r"\s+".join(re.escape(word) for word in literal.split(" ")))
            if name:
                parts.append(rf"(?P<{name}>[^,\[\]]+?)")
        self._regex = re.compile("^" + "".join(parts) + "$", re.IGNORECASE)

    def match(self, phrase: str) -> tuple[str, ...] | None:
        found = self._regex.match(phrase.strip())
        if found is None:
            return None
        return tuple(found.group(slot).strip() for slot in self.slots)

    def render(self, args: Sequence[str]) -> str:
        if len(args) != len(self.slots):
            raise PlanParseError(
                f"skill {self.skill!r} takes {len(self.slots)} argument(s) {self.slots} "
                f"as in {self.pattern!r}; got {tuple(args)}"
            )
        return self.pattern.format(**dict(zip(self.slots, args, strict=True)))

    def __repr__(self) -> str:
        return f"ActionTemplate({self.skill!r}, {self.pattern!r})"


# The arm vocabulary of the paper; skill registries bring their own templates.
STANDARD_ACTIONS = (
    ActionTemplate("pick", "Pick the {obj}"),
    ActionTemplate("place", "Place the {obj} on the {receptacle}"),
)

_INDEX = re.compile(r"^\s*\((\d+)\)\s*")


def _expected(actions: Sequence[ActionTemplate]) -> str:
    forms = ", ".join(repr(a.pattern) for a in actions)
    return f"expected the form {EXPECTED_FORM}; accepted actions: {forms}, 'Done'"


def parse_action(
    phrase: str, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS
) -> tuple[str, tuple[str, ...]]:
    """Return ``(skill, args)`` for an action phrase, trying each template in order."""
    for template in actions:
        args = template.match(phrase)
        if args is not None:
            return template.skill, args
    raise PlanParseError(f"unknown action {phrase.strip()!r}; {_expected(actions)}")


def parse_line(text: str, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS) -> PlanLine:
    """Parse one line of planner text into a ``PlanLine``."""
    source = text.strip()
    if not source:
        raise PlanParseError(f"empty plan line; {_expected(actions)}")
    index_match = _INDEX.match(source)
    index = int(index_match.group(1)) if index_match else None
    body = source[index_match.end() :] if index_match else source
    bracket = body.find("[")
    action = (body if bracket < 0 else body[:bracket]).strip().rstrip(",.").strip()
    rest = "" if bracket < 0 else body[bracket:]
    if "]" in action:
        raise PlanParseError(f"unbalanced ']' in {source!r}; {_expected(actions)}")

    constraints: list[Constraint] = []
    feedback: list[Feedback] = []
    position = 0
    while position < len(rest):
        char = rest[position]
        if char in ", .\t":
            position += 1
            continue
        if char != "[":
            raise PlanParseError(f"unexpected text {rest[position:]!r} in {source!r}; {_expected(actions)}")
        close = rest.find("]", position)
        nested = rest.find("[", position + 1)
        if close < 0 or (0 <= nested < close):
            raise PlanParseError(f"unbalanced '[' in {source!r}; {_expected(actions)}")
        label, colon, content = rest[position + 1 : close].partition(":")
        if not colon:
            raise PlanParseError(
                f"field {rest[position : close + 1]!r} in {source!r} has no 'label:'; {_expected(actions)}"
            )
        _add_field(label.strip(), content, source, constraints, feedback, actions)
        position = close + 1

    if not action:
        raise PlanParseError(f"no action in {source!r}; {_expected(actions)}")
    if action.lower() in DONE_WORDS:
        if constraints:
            raise PlanParseError(f"'Done' takes no constraints: {source!r}")
        return PlanLine(index, None, tuple(feedback))
    skill, args = parse_action(action, actions)
    return PlanLine(index, Step(skill, args, tuple(constraints)), tuple(feedback))


def _add_field(
    label: str,
    content: str,
    source: str,
    constraints: list[Constraint],
    feedback: list[Feedback],
    actions: Sequence[ActionTemplate],
) -> None:
    if label.lower() in ("constraint", "constraints"):
        texts = [t for t in content.split(",")]
        if any(not t.strip() for t in texts):
            raise PlanParseError(f"empty constraint in {source!r}; {_expected(actions)}")
        constraints.extend(Constraint(t) for t in texts)
        return
    for known in FEEDBACK_SOURCES:
        if label.lower() == known.lower():
            feedback.append(Feedback(content, known))
            return
    accepted = ("Constraint", *FEEDBACK_SOURCES)
    raise PlanParseError(f"unknown field label {label!r} in {source!r}; accepted labels: {accepted}")


def parse_plan(text: str, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS) -> list[PlanLine]:
    """Parse several lines (one step per line; blank lines and '#' comments are skipped).

    Parsing stops at a "Done" line, which is kept as the last element.
    """
    lines: list[PlanLine] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        try:
            line = parse_line(raw, actions)
        except PlanParseError as error:
            raise PlanParseError(f"line {number}: {error}") from None
        lines.append(line)
        if line.done:
            break
    if not lines:
        raise PlanParseError(f"the plan text holds no steps; {_expected(actions)}")
    return lines


def render_action(step: Step, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS) -> str:
    for template in actions:
        if template.skill == step.skill:
            return template.render(step.args)
    known = ", ".join(sorted({a.skill for a in actions}))
    raise PlanParseError(f"no action template for skill {step.skill!r}; known skills: {known}")


def render_line(line: PlanLine, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS) -> str:
    """Write a ``PlanLine`` in the paper's format (the inverse of ``parse_line``)."""
    parts = [f"({line.index})"] if line.index is not None else []
    if line.step is None:
        parts.append("Done")
        body = " ".join(parts)
    else:
        parts.append(render_action(line.step, actions))
        body = " ".join(parts)
        if line.step.constraints:
            body += ", [Constraint: " + ", ".join(c.text for c in line.step.constraints) + "]"
    for item in line.feedback:
        body += ", " + item.render()
    return body + ("." if line.step is None else ",")


def render_step(
    step: Step, index: int | None = None, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS
) -> str:
    return render_line(PlanLine(index, step), actions)


def render_plan(
    steps: Iterable[Step], start: int = 1, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS
) -> str:
    return "\n".join(render_step(step, i, actions) for i, step in enumerate(steps, start=start))

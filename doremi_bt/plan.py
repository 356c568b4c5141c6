"""The plan model and the planner text format of the DoReMi paper's appendix.

A plan line reads::

    (3) Pick the green block, [Constraint: The robot is holding green block, the red block is on
    the brown block], [Detector feedback: the red block is not on the brown block],

``parse_line`` turns such text into a ``PlanLine`` and ``render_line`` writes it back; the two
round-trip: a field that would not read back the same (a line break of any kind, a reserved
character, an argument that repeats a template's words) is refused when the step is made or
rendered. The action phrase ("Pick the green block") is matched against ``ActionTemplate``s,
which map it to a skill name and its arguments. Parsing takes time linear in the text: no
backtracking regular expression sees planner text.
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
# Every character ``str.splitlines`` breaks a line at: a field holding one would split its line.
LINE_BREAKS = frozenset("\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029")
# Characters that delimit the format and so cannot appear inside its fields.
_RESERVED = frozenset("[]") | LINE_BREAKS
MAX_INDEX_DIGITS = 9  # step numbers up to 999,999,999
_SHOWN_CHARS = 160  # longer text is cut in error messages


def shown(text: str) -> str:
    """``repr(text)``, cut to a readable length for an error message."""
    if len(text) <= _SHOWN_CHARS:
        return repr(text)
    return f"{text[: _SHOWN_CHARS // 2]!r}... ({len(text)} characters)"


FEEDBACK_SOURCES = ("Detector feedback", "Success detector", "Scene description", "Progress")
DONE_WORDS = ("done", "finished", "task complete")


def _check_field(kind: str, text: object, *, allow_comma: bool) -> str:
    if not isinstance(text, str):
        raise PlanParseError(f"{kind} must be text (str), got {type(text).__name__} {text!r}")
    stripped = text.strip()
    if not stripped:
        raise PlanParseError(f"empty {kind}; expected the form {EXPECTED_FORM}")
    bad = sorted(c for c in set(stripped) if c in _RESERVED or (c == "," and not allow_comma))
    if bad:
        raise PlanParseError(
            f"{kind} {shown(stripped)} contains {''.join(bad)!r}, which the plan format reserves "
            f"(',' separates constraints, '[' and ']' delimit fields, and no line break of any "
            f"kind may split a line)"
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
        if not isinstance(self.skill, str) or not self.skill.strip():
            raise PlanParseError("a step needs a skill name, e.g. Step('pick', ('red block',))")
        if isinstance(self.args, str):
            raise PlanParseError(f"a step's args are a tuple of names, e.g. ({self.args!r},), not a str")
        args = []
        for arg in self.args:
            # Names are read back with single spaces between words: store them so.
            text = " ".join(_check_field(f"argument of {self.skill}", arg, allow_comma=False).split())
            if text.endswith("."):
                raise PlanParseError(
                    f"argument {shown(text)} of {self.skill} ends with '.', which the plan format "
                    f"reads as the end of the line; accepted: a name without a trailing '.'"
                )
            args.append(text)
        object.__setattr__(self, "args", tuple(args))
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

    def __post_init__(self) -> None:
        index = self.index
        if index is not None and not (
            isinstance(index, int) and not isinstance(index, bool) and 0 <= index < 10**MAX_INDEX_DIGITS
        ):
            raise PlanParseError(
                f"step number {index!r} is not usable; accepted: None or an integer in "
                f"[0, {10**MAX_INDEX_DIGITS - 1}]"
            )
        object.__setattr__(self, "feedback", tuple(self.feedback))

    @property
    def done(self) -> bool:
        return self.step is None


class ActionTemplate:
    """Maps an action phrase such as ``"Place the {obj} on the {receptacle}"`` to a skill and args.

    The phrase is matched word by word (case and spacing do not matter): the template's words
    must appear as written, and each slot takes one or more words up to the first occurrence of
    the words that follow it, so matching takes time linear in the phrase. Each slot must stand
    apart from the words around it, as in the examples; ``match`` returns the slots' names with
    single spaces between their words.
    """

    def __init__(self, skill: str, pattern: str) -> None:
        self.skill = skill
        self.pattern = pattern
        self.slots = tuple(name for _, name, _, _ in Formatter().parse(pattern) if name)
        # _runs[i] are the words before slot i (the last run: after the last slot), lower case.
        self._runs: list[tuple[str, ...]] = []
        pieces = list(Formatter().parse(pattern))
        for number, (literal, name, _, _) in enumerate(pieces):
            self._runs.append(tuple(word.lower() for word in literal.split()))
            if name is None:
                continue
            after = pieces[number + 1][0] if number + 1 < len(pieces) else ""
            apart_before = (number == 0 and not literal) or literal[-1:].isspace()
            apart_after = number + 1 == len(pieces) or after[:1].isspace()
            if not (name and apart_before and apart_after):
                raise PlanParseError(
                    f"action template {pattern!r}: each slot needs a name and spaces around it, "
                    f"e.g. 'Place the {{obj}} on the {{receptacle}}'"
                )
        if len(self._runs) == len(self.slots):
            self._runs.append(())

    def match(self, phrase: str) -> tuple[str, ...] | None:
        words = list(_WORD.finditer(phrase))
        tokens = [found.group().lower() for found in words]
        if not self.slots:
            return () if tuple(tokens) == self._runs[0] else None
        first, last = self._runs[0], self._runs[-1]
        end = len(tokens) - len(last)
        if end <= len(first) or tuple(tokens[: len(first)]) != first or tuple(tokens[end:]) != last:
            return None
        position = len(first)
        bounds = []
        for run in self._runs[1:-1]:  # the words between two slots
            found = _find_run(tokens, run, position + 1, end - len(run) - 1)
            if found < 0:
                return None
            bounds.append((position, found))
            position = found + len(run)
        if position >= end:
            return None
        bounds.append((position, end))
        args = []
        for start, stop in bounds:
            text = " ".join(phrase[words[start].start() : words[stop - 1].end()].split())
            if "," in text or "[" in text or "]" in text:
                return None
            args.append(text)
        return tuple(args)

    def render(self, args: Sequence[str]) -> str:
        if len(args) != len(self.slots):
            raise PlanParseError(
                f"skill {self.skill!r} takes {len(self.slots)} argument(s) {self.slots} "
                f"as in {self.pattern!r}; got {tuple(args)}"
            )
        return self.pattern.format(**dict(zip(self.slots, args, strict=True)))

    def __repr__(self) -> str:
        return f"ActionTemplate({self.skill!r}, {self.pattern!r})"


_WORD = re.compile(r"\S+")


def _find_run(tokens: Sequence[str], run: tuple[str, ...], start: int, last_start: int) -> int:
    """The first index >= ``start`` and <= ``last_start`` where ``run`` begins in ``tokens``, or -1."""
    width = len(run)
    for at in range(start, last_start + 1):
        if tokens[at] == run[0] and tuple(tokens[at : at + width]) == run:
            return at
    return -1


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
    raise PlanParseError(f"unknown action {shown(phrase.strip())}; {_expected(actions)}")


def parse_line(text: str, actions: Sequence[ActionTemplate] = STANDARD_ACTIONS) -> PlanLine:
    """Parse one line of planner text into a ``PlanLine``."""
    source = text.strip()
    if not source:
        raise PlanParseError(f"empty plan line; {_expected(actions)}")
    index_match = _INDEX.match(source)
    if index_match and len(index_match.group(1)) > MAX_INDEX_DIGITS:
        raise PlanParseError(
            f"step number ({index_match.group(1)[:12]}...) has {len(index_match.group(1))} digits; "
            f"accepted: at most {MAX_INDEX_DIGITS} digits; {_expected(actions)}"
        )
    index = int(index_match.group(1)) if index_match else None
    body = source[index_match.end() :] if index_match else source
    bracket = body.find("[")
    action = (body if bracket < 0 else body[:bracket]).strip().rstrip(",.").strip()
    rest = "" if bracket < 0 else body[bracket:]
    if "]" in action:
        raise PlanParseError(f"unbalanced ']' in {shown(source)}; {_expected(actions)}")

    constraints: list[Constraint] = []
    feedback: list[Feedback] = []
    position = 0
    while position < len(rest):
        char = rest[position]
        if char in ", .\t":
            position += 1
            continue
        if char != "[":
            raise PlanParseError(
                f"unexpected text {shown(rest[position:])} in {shown(source)}; {_expected(actions)}"
            )
        close = rest.find("]", position)
        nested = rest.find("[", position + 1)
        if close < 0 or (0 <= nested < close):
            raise PlanParseError(f"unbalanced '[' in {shown(source)}; {_expected(actions)}")
        label, colon, content = rest[position + 1 : close].partition(":")
        if not colon:
            raise PlanParseError(
                f"field {shown(rest[position : close + 1])} in {shown(source)} has no 'label:'; "
                f"{_expected(actions)}"
            )
        _add_field(label.strip(), content, source, constraints, feedback, actions)
        position = close + 1

    if not action:
        raise PlanParseError(f"no action in {shown(source)}; {_expected(actions)}")
    if " ".join(action.lower().split()) in DONE_WORDS:
        if constraints:
            raise PlanParseError(f"'Done' takes no constraints: {shown(source)}")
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
            raise PlanParseError(f"empty constraint in {shown(source)}; {_expected(actions)}")
        constraints.extend(Constraint(t) for t in texts)
        return
    for known in FEEDBACK_SOURCES:
        if label.lower() == known.lower():
            feedback.append(Feedback(content, known))
            return
    accepted = ("Constraint", *FEEDBACK_SOURCES)
    raise PlanParseError(
        f"unknown field label {shown(label)} in {shown(source)}; accepted labels: {accepted}"
    )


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
    """The step's action phrase; refused when it would not read back as the same step (an
    argument holding the words between a template's slots, such as " on the ")."""
    for template in actions:
        if template.skill == step.skill:
            phrase = template.render(step.args)
            try:
                read_back: tuple[str, tuple[str, ...]] | None = parse_action(phrase, actions)
            except PlanParseError:
                read_back = None
            if read_back != (step.skill, step.args) or " ".join(phrase.lower().split()) in DONE_WORDS:
                raise PlanParseError(
                    f"step {step.skill}{step.args} would be written {shown(phrase)}, which reads back "
                    f"as {read_back}; an argument must not contain the words of an action template "
                    f"(such as ' on the '): accepted forms: {', '.join(a.pattern for a in actions)}"
                )
            return phrase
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


def unconstrained_steps(plan_text: str) -> list[str]:
    """The steps of a rendered plan that carry no constraint, as "(n) <action>": nothing watches
    them while they run (the timeline and the record say so)."""
    found = []
    for raw in plan_text.splitlines():
        line = raw.strip()
        if not line.startswith("(") or "[Constraint:" in line:
            continue
        label = line.split(", [", 1)[0].rstrip(",.").strip()
        action = " ".join(label.split(")", 1)[-1].lower().split())
        if action and action not in DONE_WORDS:
            found.append(label)
    return found

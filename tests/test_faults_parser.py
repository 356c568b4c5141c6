"""Fault injection on the text and answer paths: pathological plan text (linear time, only
PlanParseError), huge step numbers, fields that would not read back, detector answers that are
not answers, a detector that hangs, and language-model steps without constraints."""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from doremi_bt.detector import TimedDetector, Verdict, ask_detector, to_verdicts
from doremi_bt.errors import ConfigError, DetectorError, PlanParseError
from doremi_bt.facts import parse_fact
from doremi_bt.plan import (
    LINE_BREAKS,
    Constraint,
    Feedback,
    PlanLine,
    Step,
    parse_line,
    parse_plan,
    render_line,
    unconstrained_steps,
)
from doremi_bt.planners.admissible import admissible_steps, expected_constraints
from doremi_bt.planners.grounding import Grounder, GroundingConfig
from doremi_bt.symbolic import SYMBOLIC_SKILLS

HANG_S = 20.0  # a guard against hangs only (the inputs ran for more than 20 s); no speed is asserted
N = 30_000


def _finishes(call) -> None:
    """Run ``call`` and fail if it has not returned within ``HANG_S`` (a hang, not a slow machine)."""
    errors: list[BaseException] = []

    def run() -> None:
        try:
            call()
        except BaseException as error:  # handed back to the test's thread
            errors.append(error)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(HANG_S)
    assert not worker.is_alive(), f"did not return within {HANG_S:g} s"
    if errors:
        raise errors[0]


def _lines_run(call) -> int:
    """Python lines executed by ``call``: a deterministic measure of the parser's work."""
    count = 0

    def tracer(frame, event, arg):
        nonlocal count
        if event == "line":
            count += 1
        return tracer

    sys.settrace(tracer)
    try:
        call()
    finally:
        sys.settrace(None)
    return count


def _pathological() -> list[str]:
    """Inputs that made the regex parser backtrack (the issue's) and their relatives."""
    return [
        "Place the" + " " * 1000 + "a on the" + " " * 1000 + ",x",
        "Pick the" + " " * N + ",x",
        "Place the " + "a on the " * (N // 9) + ",x",
        "Place the " + "on the " * (N // 7),
        "Pick the " + "red block " * (N // 10) + "]",
        "(1) Pick the red block, " + "[" * N,
        "(1) Pick the red block, " + "[Constraint: a]" * (N // 15),
        "(1) Pick the red block, [Constraint: " + "a, " * (N // 3) + "]",
        "(1) Pick the red block, [Constraint: " + "a is on " * (N // 8) + "x!]",
        "(" * N + "1) Pick the red block,",
        "(" + "9" * 5000 + ") Pick the red block,",
        "(" + "9" * N + " Pick the red block,",
        " \t" * N + "Pick the red block" + " ," * N,
        "Pick" + "\u2028the" * N,
        "Done" + " ." * N,
    ]


@pytest.mark.parametrize("text", _pathological(), ids=lambda t: f"{t[:24]!r}..{len(t)}")
def test_pathological_lines_end_and_fail_only_with_plan_parse_errors(text):
    def parse() -> None:
        try:
            parse_line(text)
        except PlanParseError as error:
            assert len(str(error)) < 2000  # a long input is cut in the message

    _finishes(parse)


def test_parsing_work_is_linear_in_the_text():
    def work(n: int) -> int:
        text = "Place the " + "a on the " * n + ",x"

        def parse() -> None:
            with pytest.raises(PlanParseError):
                parse_line(text)

        return _lines_run(parse)

    small, large = work(250), work(2_000)
    assert large < 8 * small * 2  # 8x the text: about 8x the work, far below 64x (quadratic)


@pytest.mark.parametrize(
    "sentence",
    [
        "a is on " * (N // 8) + "x!",
        "the " + "a " * N + "is on the " + "b " * N + "!",
        "a" + " is" * N + " on b!",
    ],
    ids=["repeated", "long-names", "many-is"],
)
def test_fact_grammar_does_not_hang(sentence):
    def parse() -> None:
        assert parse_fact(sentence) is None

    _finishes(parse)


_TOKENS = [
    "Pick",
    "Place",
    "the",
    "on",
    " ",
    "  ",
    "\t",
    ",",
    ".",
    "[",
    "]",
    "(",
    ")",
    "9",
    "12",
    "Constraint:",
    "Detector feedback:",
    "is",
    "a",
    "red block",
    "Done",
    "\u2028",
    "\x85",
]


@given(st.lists(st.sampled_from(_TOKENS), max_size=400).map(" ".join))
@settings(max_examples=300, deadline=None)
def test_token_soup_raises_only_plan_parse_errors(text):
    try:
        line = parse_line(text)
    except PlanParseError:
        line = None
    if line is not None:
        assert parse_line(render_line(line)) == line


# -- item 8: step numbers -------------------------------------------------------------------------
def test_huge_step_numbers_are_plan_parse_errors():
    with pytest.raises(PlanParseError, match="5000 digits; accepted: at most 9 digits"):
        parse_line("(" + "9" * 5000 + ") Pick the red block,")
    with pytest.raises(PlanParseError, match="line 1"):
        parse_plan("(" + "9" * 5000 + ") Pick the red block,")
    assert parse_line("(999999999) Pick the red block,").index == 999_999_999
    for bad in (10**9, -1, True, "3"):
        with pytest.raises(PlanParseError, match="step number"):
            PlanLine(bad, None)  # type: ignore[arg-type]


# -- item 12: every field reads back, or is refused ---------------------------------------------
@pytest.mark.parametrize("char", sorted(LINE_BREAKS))
def test_line_breaks_of_every_kind_are_refused_in_every_field(char):
    assert len(f"a{char}b".splitlines()) == 2  # the parser would split the line there
    for make in (
        lambda: Constraint(f"the red{char}block is on the table"),
        lambda: Feedback(f"the red block{char}is not held"),
        lambda: Step("pick", (f"red{char}block",)),
    ):
        with pytest.raises(PlanParseError, match="reserves"):
            make()


@pytest.mark.parametrize(
    ("step", "message"),
    [
        (Step("place", ("red block on the table", "brown block")), "must not contain the words"),
        (Step("place", ("red on the block", "table")), "must not contain the words"),
    ],
)
def test_arguments_that_would_not_read_back_are_refused_when_rendered(step, message):
    with pytest.raises(PlanParseError, match=message):
        render_line(PlanLine(1, step))


def test_trailing_dots_and_spacing_in_arguments():
    with pytest.raises(PlanParseError, match=r"ends with '\.'"):
        Step("pick", ("red block.",))
    assert Step("pick", ("  red \t block ",)).args == ("red block",)  # the form the parser reads
    with pytest.raises(PlanParseError, match="tuple of names"):
        Step("pick", "red block")  # type: ignore[arg-type]
    with pytest.raises(PlanParseError, match="must be text"):
        Constraint(7)  # type: ignore[arg-type]
    # The last argument may hold the words between slots: it takes the rest of the phrase.
    step = Step("place", ("red block", "brown block on the table"))
    assert parse_line(render_line(PlanLine(1, step))).step == step


_FIELD = st.lists(
    st.sampled_from(list("abc .,:[]-'") + sorted(LINE_BREAKS) + [" on the ", "\t", "Done", "is"]),
    min_size=1,
    max_size=12,
).map("".join)


@given(_FIELD, _FIELD, st.lists(_FIELD, max_size=3), st.lists(_FIELD, max_size=2))
@settings(max_examples=400, deadline=None)
def test_any_line_that_can_be_made_and_rendered_reads_back_the_same(obj, below, texts, notes):
    try:
        line = PlanLine(
            4,
            Step("place", (obj, below), tuple(Constraint(t) for t in texts)),
            tuple(Feedback(n) for n in notes),
        )
        text = render_line(line)
    except PlanParseError:
        return  # refused, with the project's error: never a silent change
    assert parse_line(text) == line
    assert parse_plan(text)[0] == line


# -- item 9: detector answers -----------------------------------------------------------------------
C2 = [Constraint("The robot is holding red block"), Constraint("the red block is on the table")]


class Answering:
    def __init__(self, answers):
        self.answers = answers

    def detect(self, observation, constraints):
        return self.answers() if callable(self.answers) else self.answers


@pytest.mark.parametrize(
    ("answers", "message"),
    [
        (lambda: [Verdict("no"), True], "satisfied must be a bool"),  # type: ignore[arg-type]
        (lambda: [Verdict(True, 7.5), True], r"probability=7.5\): accepted"),
        (lambda: [Verdict(True, float("nan")), True], "accepted: None or a probability"),
        ([float("nan"), True], "expected a probability"),
        ([float("inf"), True], "expected a probability"),
        ([-0.1, True], "expected a probability"),
        (["yes", True], "expected a probability"),
        ([None, True], "expected a probability"),
        ([np.array([0.5]), True], "expected a probability"),
        ([True], "answered 1 time"),
        ("yes", "sequence"),
    ],
)
def test_detector_fault_modes_are_detector_errors_naming_the_detector(answers, message):
    with pytest.raises(DetectorError, match=message) as error:
        ask_detector(Answering(answers), None, C2, "(1) Pick the red block", 1.25)
    assert "Answering" in str(error.value) and "t=1.25 s" in str(error.value)


def test_numpy_answers_are_the_numbers_and_bools_they_are():
    verdicts = to_verdicts([np.float32(0.75), np.bool_(False)], C2)
    assert verdicts == [Verdict(True, 0.75), Verdict(False)]
    assert to_verdicts([np.float64(0.25), np.int64(1)], C2) == [Verdict(False, 0.25), Verdict(True, 1.0)]
    assert to_verdicts(np.array([0.9, 0.1], dtype=np.float32), C2)[0].satisfied is True
    verdict = Verdict(np.bool_(True), np.float32(0.5))  # type: ignore[arg-type]
    assert verdict.satisfied is True and type(verdict.probability) is float
    assert str(to_verdicts([Verdict(False, 0.2), True], C2)[0]) == "no (p=0.20)"


def test_a_hanging_detector_is_timed_out_with_a_clear_error():
    release = threading.Event()

    class Hangs:
        confirmations = 3
        calls = 0

        def detect(self, observation, constraints):
            Hangs.calls += 1
            if Hangs.calls > 1:
                release.wait(30)
            return [True] * len(constraints)

    timed = TimedDetector(Hangs(), 0.2)
    assert timed.confirmations == 3
    assert ask_detector(timed, None, C2, "(1) Pick the red block", 0.0) == [Verdict(True), Verdict(True)]
    with pytest.raises(DetectorError, match=r"Hangs did not answer within its 0.2 s budget"):
        _finishes(lambda: ask_detector(timed, None, C2, "(1) Pick the red block", 0.2))
    with pytest.raises(DetectorError, match="still busy"):
        ask_detector(timed, None, C2, "(1) Pick the red block", 0.4)
    release.set()


def test_timed_detector_passes_errors_through_and_checks_its_budget():
    def boom():
        raise RuntimeError("camera unplugged")

    with pytest.raises(DetectorError, match="camera unplugged"):
        ask_detector(TimedDetector(Answering(boom), 1.0), None, C2, "x", 0.0)
    for bad in (0, -1, float("inf"), float("nan"), "2", True):
        with pytest.raises(ConfigError, match="detector timeout"):
            TimedDetector(Answering([True, True]), bad)  # type: ignore[arg-type]


# -- item 14: steps without constraints ----------------------------------------------------------------
class NoEmbedder:
    def encode(self, texts):
        raise AssertionError("the exact stage grounds these")


def _grounder(**config):
    from trees.symbolic_tasks import SymbolicStack

    task = SymbolicStack()
    return Grounder(
        admissible_steps(task, SYMBOLIC_SKILLS.actions()),
        SYMBOLIC_SKILLS.actions(),
        NoEmbedder(),
        GroundingConfig(**config),
        skills=SYMBOLIC_SKILLS,
    )


def test_a_reply_without_constraints_is_said_to_be_unmonitored():
    grounding = _grounder().ground("Pick the red block,")
    assert grounding.constraints_from == "none" and grounding.unmonitored
    given_constraints = _grounder().ground("Pick the red block, [Constraint: The robot is holding red block]")
    assert given_constraints.constraints_from == "reply" and not given_constraints.unmonitored


def test_the_skills_expected_facts_can_stand_in_for_missing_constraints():
    grounder = _grounder(expected_constraints=True)
    pick = grounder.ground("Pick the red block,")
    assert pick.constraints_from == "skill"
    assert pick.step is not None and pick.step.constraints == (Constraint("The robot is holding red block"),)
    place = grounder.ground("Place the red block on the brown block")
    assert place.step is not None
    assert place.step.constraints == (Constraint("The red block is on the brown block"),)
    assert expected_constraints(Step("pick", ("red block",)), SYMBOLIC_SKILLS)[0].text.startswith("The robot")
    with pytest.raises(ConfigError, match="needs the task's skills"):
        Grounder(
            grounder.admissible,
            SYMBOLIC_SKILLS.actions(),
            NoEmbedder(),
            GroundingConfig(expected_constraints=True),
        )


def test_unconstrained_steps_are_read_from_a_rendered_plan():
    plan = (
        "(1) Pick the red block,\n(2) Place the red block on the brown block, [Constraint: x],\n"
        "(3) Pick the green block, [Detector feedback: y],\n(4) Done."
    )
    assert unconstrained_steps(plan) == ["(1) Pick the red block", "(3) Pick the green block"]
    assert unconstrained_steps("(done)") == []

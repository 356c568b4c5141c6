"""The plan text format: the paper's examples, round trips and bad input."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from doremi_bt.errors import DoremiError, PlanParseError
from doremi_bt.plan import (
    STANDARD_ACTIONS,
    Constraint,
    Feedback,
    PlanLine,
    Step,
    parse_line,
    parse_plan,
    render_line,
    render_plan,
)

PAPER_LINE_3 = "(3) Pick the green block, [Constraint: The robot is holding green block, the red block is on the brown block],"
PAPER_LINE_4 = (
    "(4) Place the green block on the red block, [Constraint: The red block is on the brown block, "
    "the green block is on the red block], [Detector feedback: the red block is not on the brown block],"
)


def test_parses_the_papers_lines():
    line = parse_line(PAPER_LINE_3)
    assert line.index == 3
    assert line.step == Step(
        "pick",
        ("green block",),
        (Constraint("The robot is holding green block"), Constraint("the red block is on the brown block")),
    )
    line = parse_line(PAPER_LINE_4)
    assert line.step is not None and line.step.skill == "place"
    assert line.step.args == ("green block", "red block")
    assert line.feedback == (Feedback("the red block is not on the brown block"),)


def test_renders_back_exactly():
    assert render_line(parse_line(PAPER_LINE_3)) == PAPER_LINE_3
    assert render_line(parse_line(PAPER_LINE_4)) == PAPER_LINE_4


def test_tolerates_spacing_case_and_missing_index():
    line = parse_line("  pick   the red block ,[constraints:  The robot is holding red block ]")
    assert line.index is None
    assert line.step == Step("pick", ("red block",), (Constraint("The robot is holding red block"),))


def test_plan_stops_at_done_and_skips_comments():
    lines = parse_plan("# my plan\n(1) Pick the red block,\n\n(2) Done.\n(3) Pick the green block,")
    assert [line.done for line in lines] == [False, True]


@pytest.mark.parametrize(
    ("text", "quoted"),
    [
        ("(1) Grab the red cube, [Constraint: The robot is holding red cube]", "Grab the red cube"),
        ("(1) Pick the red block, [Constraint: The robot is holding red block", "[Constraint"),
        ("(1) Pick the red block, [Constraint: ]", "[Constraint: ]"),
        ("(1) Pick the red block, [Mood: happy]", "Mood"),
        ("(1) Pick the red block, oops [Constraint: x]", "oops"),
        ("(1) , [Constraint: x]", "(1) , [Constraint: x]"),
        ("", "empty"),
    ],
)
def test_bad_lines_quote_the_text_and_show_the_form(text, quoted):
    with pytest.raises(PlanParseError) as error:
        parse_line(text)
    message = str(error.value)
    assert quoted in message
    assert "expected" in message or "accepted" in message


def test_unknown_action_lists_accepted_actions():
    with pytest.raises(PlanParseError, match=r"Pick the \{obj\}"):
        parse_line("(1) Juggle the red block,")


def test_fields_reject_reserved_characters():
    with pytest.raises(PlanParseError, match="reserves"):
        Constraint("the red block, the blue block")
    with pytest.raises(PlanParseError, match="reserves"):
        Step("pick", ("red [block]",))
    with pytest.raises(PlanParseError, match="unknown feedback source"):
        Feedback("x", "Gut feeling")


def test_wrong_argument_count_is_reported():
    with pytest.raises(PlanParseError, match="takes 2 argument"):
        render_plan([Step("place", ("red block",))])


def test_plan_errors_name_the_line():
    with pytest.raises(PlanParseError, match="line 2"):
        parse_plan("(1) Pick the red block,\n(2) Fly to the moon,")


# Words that cannot occur in object names without making the action phrase ambiguous.
_KEYWORDS = {"the", "on", "pick", "place", "done", "finished", "task", "complete"}
word = st.text(alphabet="abcdefghijklmnopqrstuvwxyz", min_size=1, max_size=8).filter(
    lambda w: w not in _KEYWORDS
)
name = st.lists(word, min_size=1, max_size=3).map(" ".join)
sentence = (
    st.lists(
        st.text(alphabet="abcdefghijklmnopqrstuvwxyzABC .'-", min_size=1, max_size=12), min_size=1, max_size=4
    )
    .map(" ".join)
    .filter(
        lambda s: s.strip() and not s.strip().startswith(".") and "  " not in s.strip() and s == s.strip()
    )
)
constraints = st.lists(sentence.map(Constraint), max_size=4).map(tuple)
step = st.one_of(
    st.builds(lambda a, c: Step("pick", (a,), c), name, constraints),
    st.builds(lambda a, b, c: Step("place", (a, b), c), name, name, constraints),
)
feedback = st.lists(
    st.builds(
        Feedback, sentence, st.sampled_from(["Detector feedback", "Success detector", "Scene description"])
    ),
    max_size=2,
).map(tuple)


@given(st.integers(min_value=1, max_value=999), step, feedback)
@settings(max_examples=300)
def test_round_trip(index, planned, notes):
    line = PlanLine(index, planned, notes)
    text = render_line(line)
    assert parse_line(text) == line
    assert render_line(parse_line(text)) == text


@given(st.lists(step, min_size=1, max_size=6))
def test_plan_round_trip(steps):
    lines = parse_plan(render_plan(steps))
    assert [line.step for line in lines] == steps
    assert [line.index for line in lines] == list(range(1, len(steps) + 1))


@given(st.text(max_size=200))
@settings(max_examples=500)
def test_garbage_raises_only_plan_parse_errors(text):
    try:
        line = parse_line(text, STANDARD_ACTIONS)
    except PlanParseError as error:
        assert str(error)
        return
    except DoremiError as error:  # pragma: no cover - would be a bug
        raise AssertionError(f"wrong error type for {text!r}: {error!r}") from error
    # Whatever parses must render to text that parses to the same line.
    assert parse_line(render_line(line)) == line

"""Admissible steps, prompt files, and grounding free text with the bundled MiniLM model."""

from __future__ import annotations

import pytest

from doremi_bt.errors import ConfigError, PlannerError
from doremi_bt.plan import Feedback, Step, parse_line
from doremi_bt.planner import ExecutedStep
from doremi_bt.planners.admissible import admissible_steps
from doremi_bt.planners.grounding import Grounder, GroundingConfig, GroundingError, ground_with_reprompts
from doremi_bt.planners.prompt import BUNDLED_DIR, PromptTemplate, find_prompt_file
from doremi_bt.runner import make_task
from trees.arm_tasks import ArmPickPlace, ArmStack
from trees.symbolic_tasks import SymbolicStack


@pytest.fixture(scope="module")
def grounder():
    task = SymbolicStack()
    return Grounder(admissible_steps(task), task.skills.actions())


# -- admissible steps ---------------------------------------------------------------------------
def test_admissible_steps_fill_every_template_with_the_scene():
    phrases = [a.phrase for a in admissible_steps(SymbolicStack())]
    # 3 picks; each of 3 blocks placed on 2 other blocks, the fixture or the table; Done.
    assert len(phrases) == 3 + 3 * 4 + 1 == len(set(phrases))
    assert "Pick the red block" in phrases and "Place the red block on the table" in phrases
    assert "Place the red block on the red block" not in phrases
    assert phrases[-1] == "Done"
    arm = [a.phrase for a in admissible_steps(ArmPickPlace())]
    assert arm == [
        "Pick the red block",
        "Place the red block on the fixture",
        "Place the red block on the table",
        "Done",
    ]
    assert len(admissible_steps(ArmStack(blocks=4))) == 4 + 4 * 5 + 1


def test_a_task_without_names_gets_a_clear_error():
    class Bare:
        skills = SymbolicStack.skills

    with pytest.raises(PlannerError, match=r"names nothing for the slot \{obj\}.*'objects'"):
        admissible_steps(Bare())


# -- prompt files -------------------------------------------------------------------------------
@pytest.mark.parametrize("path", sorted(BUNDLED_DIR.glob("*.txt")), ids=lambda p: p.name)
def test_every_bundled_example_line_is_in_the_plan_format(path):
    template = PromptTemplate.from_file(path)
    examples = [line for line in template.text.splitlines() if line.startswith("(")]
    assert examples, "a prompt needs worked examples"
    actions = make_task(path.stem, {}).skills.actions()  # a file is named after the task it plans
    for line in examples:
        parse_line(line, actions)


def test_prompts_are_found_per_task_and_overridable(tmp_path, monkeypatch):
    assert find_prompt_file("stack") == BUNDLED_DIR / "stack.txt"
    assert find_prompt_file("symbolic-stack") == BUNDLED_DIR / "stack.txt"
    assert find_prompt_file("symbolic-pick-place") == BUNDLED_DIR / "pick-place.txt"
    with pytest.raises(
        ConfigError, match=r"no prompt file for task 'make-coffee'; available: move-box, obstacle-avoidance"
    ):
        find_prompt_file("make-coffee")
    (tmp_path / "stack.txt").write_text("# mine\nMy words. Task: {task}.\n{history}\n")
    monkeypatch.setenv("DOREMI_PROMPTS", str(tmp_path))
    mine = PromptTemplate.for_task("symbolic-stack")
    assert mine.source == str(tmp_path / "stack.txt")
    assert mine.render("Stack it", (), ()) == "My words. Task: Stack it.\n(1)"


def test_a_prompt_renders_history_feedback_and_a_note():
    template = PromptTemplate("Task: {task}.\n{history}")
    violated = Feedback("the red block is not on the brown block")
    history = (
        ExecutedStep(
            Step("pick", ("red block",), ("The robot is holding red block",)), "failed", (violated,)
        ),
    )
    assert template.render("Do it.", history, (violated,)) == (
        "Task: Do it.\n(1) Pick the red block, [Constraint: The robot is holding red block], "
        "[Detector feedback: the red block is not on the brown block],\n(2)"
    )
    scene = Feedback("the red block is on the table", "Scene description")
    assert template.render("Do it", (), (scene,), note="(hint)") == (
        "Task: Do it.\n[Scene description: the red block is on the table],\n(hint)\n(1)"
    )


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("Task: {task}", "{history}"),
        ("{history} Task: {task}", "must end with {history}"),
        ("{task}{task}{history}", "{task}"),
    ],
)
def test_bad_prompts_are_refused(text, says):
    with pytest.raises(ConfigError, match=rf"prompt \(inline\).*{__import__('re').escape(says)}"):
        PromptTemplate(text)


# -- grounding ----------------------------------------------------------------------------------
def test_exact_replies_parse_without_the_model(grounder):
    found = grounder.ground("(3) Pick the red block, [Constraint: The robot is holding red block],")
    assert (found.method, found.step) == (
        "exact",
        Step("pick", ("red block",), ("The robot is holding red block",)),
    )
    assert grounder.ground("  pick  the RED block.").step == Step("pick", ("red block",))
    assert grounder.ground("Done.").step is None


@pytest.mark.parametrize(
    ("reply", "step"),
    [
        ("grab the red cube", Step("pick", ("red block",))),
        ("pick up the green block", Step("pick", ("green block",))),
        ("put the red block into the fixture", Step("place", ("red block", "fixture"))),
        ("set the green block down on the table", Step("place", ("green block", "table"))),
        ("all done", None),
    ],
)
def test_paraphrases_are_grounded_by_minilm(grounder, reply, step):
    found = grounder.ground(reply)
    assert found.method == "similarity" and found.step == step
    assert found.similarity is not None and found.similarity >= GroundingConfig().min_similarity


def test_constraints_survive_similarity_grounding(grounder):
    found = grounder.ground("grab the red cube, [Constraint: The robot is holding red block]")
    assert found.step == Step("pick", ("red block",), ("The robot is holding red block",))


@pytest.mark.parametrize(
    ("reply", "why"),
    [
        ("dance a jig", "similarity"),
        ("Pick the blue block", "margin"),  # not in the scene: near every pick alike
        # MiniLM barely sees word order: red-on-brown and brown-on-red tie, so re-prompt, never guess.
        ("put the red block onto the brown one", "margin 0.0"),
        ("", "holds no step"),
        ("grab the red cube, [Constraint: holding], [Mood: happy]", "do not parse"),
    ],
)
def test_replies_that_do_not_ground_say_why(grounder, reply, why):
    with pytest.raises(GroundingError, match=why):
        grounder.ground(reply)


def test_reprompts_are_bounded_and_carry_the_admissible_list(grounder):
    notes = []

    def ask(note):
        notes.append(note)
        return "dance a jig" if len(notes) < 3 else "Pick the green block"

    assert ground_with_reprompts(ask, grounder).step == Step("pick", ("green block",))
    assert notes[0] is None and "Place the green block on the red block" in notes[1]
    stubborn = Grounder(
        grounder.admissible, grounder.actions, grounder.embedder, GroundingConfig(max_reprompts=1)
    )
    with pytest.raises(PlannerError, match=r"no admissible step after 2 tries"):
        ground_with_reprompts(lambda note: "dance a jig", stubborn)


def test_bad_thresholds_are_refused():
    with pytest.raises(ConfigError, match="min_similarity"):
        GroundingConfig(min_similarity=1.5)
    with pytest.raises(ConfigError, match="max_reprompts"):
        GroundingConfig(max_reprompts=-1)

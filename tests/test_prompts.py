"""The bundled prompts a real language model gets: every task has one, none holds the answer to
the task it asks, and each states the scene's objects and the steps the robot can take."""

import pytest

from doremi_bt.plan import render_action
from doremi_bt.planner import rollout
from doremi_bt.planners.admissible import admissible_steps, describe_scene
from doremi_bt.planners.prompt import PromptTemplate, find_prompt_file
from doremi_bt.registry import TASKS
from doremi_bt.runner import make_task


@pytest.mark.parametrize("name", TASKS.names())
def test_every_task_has_a_prompt_that_does_not_hold_its_own_plan(name):
    task = make_task(name, {})
    prompt = PromptTemplate.from_file(find_prompt_file(name))
    text = prompt.render(task.instruction, (), (), task.skills.actions())
    plan = rollout(task.planner(), task.instruction, (), (), 30)
    actions = {render_action(step, task.skills.actions()) for step in plan}
    assert plan and not [a for a in actions if a in text], f"{name}'s prompt holds its own steps"
    assert f"Task: {task.instruction.rstrip('.')}." in text


@pytest.mark.parametrize("name", ["stack", "pick-place", "move-box", "prepare-food", "obstacle-avoidance"])
def test_the_prompt_names_the_scene_and_the_admissible_steps(name):
    task = make_task(name, {})
    admissible = admissible_steps(task)
    text = PromptTemplate.for_task(name).render(task.instruction, (), (), scene=describe_scene(admissible))
    assert "Objects in the scene: " in text and "Steps the robot can take: " in text
    named = next(a for a in admissible if a.step is not None)
    assert named.phrase in text and named.step.args[0] in text
    assert text.index("Steps the robot can take") < text.index(f"Task: {task.instruction.rstrip('.')}")


def test_a_prompt_without_a_scene_placeholder_still_works_and_one_with_two_is_refused():
    plain = PromptTemplate("Examples. Task: {task}.\n{history}")
    assert plain.render("Do it", (), (), scene="Objects in the scene: x.") == "Examples. Task: Do it.\n(1)"
    with pytest.raises(Exception, match=r"\{scene\}"):
        PromptTemplate("{scene} {scene} Task: {task}.\n{history}")

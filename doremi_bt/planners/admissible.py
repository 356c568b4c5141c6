"""The admissible next steps of a task: every skill template filled with the scene's names, and Done.

A language model planner chooses among these (the paper scores each one and takes the most
probable), and free text from a chat model is grounded to one of them. Names come from the task:
``task.objects`` (things a skill acts on, e.g. "red block") and ``task.receptacles`` (places that
only receive, e.g. "table", "fixture"). A task with other slot names gives ``task.slot_values``,
a mapping from slot name to its names.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from doremi_bt.errors import DoremiError, PlannerError
from doremi_bt.plan import ActionTemplate, Constraint, Step
from doremi_bt.planners.prompt import scene_text

DONE_PHRASE = "Done"
# Slots that take a movable object; every other known slot also accepts receptacles.
OBJECT_SLOTS = ("obj", "object", "block", "item")


@dataclass(frozen=True)
class AdmissibleStep:
    """One step a planner may choose: its phrase ("Pick the red block") and its ``Step`` (``None``
    for Done)."""

    phrase: str
    step: Step | None

    @property
    def done(self) -> bool:
        return self.step is None

    def continuation(self) -> str:
        """The text after "(n)" in the plan format: " Pick the red block," or " Done."."""
        return f" {self.phrase}{'.' if self.done else ','}"


def slot_values(task: Any, slots: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """The names each slot accepts, read from the task's ``slot_values``, ``objects`` and
    ``receptacles``."""
    given: Mapping[str, Sequence[str]] = getattr(task, "slot_values", None) or {}
    objects = tuple(getattr(task, "objects", None) or ())
    receptacles = tuple(getattr(task, "receptacles", None) or ())
    values: dict[str, tuple[str, ...]] = {}
    for slot in slots:
        if slot in given:  # given empty on purpose: no step of that template (a course has no objects)
            values[slot] = tuple(given[slot])
            continue
        if slot in OBJECT_SLOTS:
            values[slot] = objects
        elif slot == "receptacle":
            values[slot] = objects + tuple(r for r in receptacles if r not in objects)
        else:
            values[slot] = ()
        if not values[slot]:
            raise PlannerError(
                f"task {type(task).__name__} names nothing for the slot {{{slot}}}; a language-model "
                f"planner needs the scene's names: give the task 'objects' (for {list(OBJECT_SLOTS)}), "
                f"'receptacles' (added for {{receptacle}}) or 'slot_values' (a mapping slot -> names)"
            )
    return values


def describe_scene(admissible: Sequence[AdmissibleStep]) -> str:
    """The prompt's ``{scene}``: the names the admissible steps use, and the steps' phrases."""
    names = dict.fromkeys(arg for a in admissible if a.step is not None for arg in a.step.args)
    return scene_text(list(names), [a.phrase for a in admissible])


def admissible_steps(
    task: Any, actions: Sequence[ActionTemplate] | None = None
) -> tuple[AdmissibleStep, ...]:
    """Every template filled with the task's names (no name twice in one step), then Done."""
    templates = tuple(actions) if actions is not None else task.skills.actions()
    found: list[AdmissibleStep] = []
    for template in templates:
        values = slot_values(task, template.slots)
        for args in itertools.product(*(values[slot] for slot in template.slots)):
            if len(set(args)) != len(args):
                continue
            found.append(AdmissibleStep(template.render(args), Step(template.skill, tuple(args))))
    found.append(AdmissibleStep(DONE_PHRASE, None))
    return tuple(found)


# When a skill achieves one of several facts over the same names ("on" or "in" its receptacle),
# its expected fact is the first of these that it declares.
_PREFERRED = ("holding", "on", "in", "at", "standing", "path_clear")


def expected_constraints(step: Step, skills: Any) -> tuple[Constraint, ...]:
    """The skill's own expected facts as the step's constraints: what its leaf says it achieves
    (``SkillLeaf.achieves()``; a pick, "The robot is holding red block"), one fact per set of
    names. A language-model planner may give these to a step whose reply has no constraints, so
    the step is still monitored (``GroundingConfig(expected_constraints=True)``)."""
    try:
        facts = skills.make(step).achieves()
    except DoremiError as error:
        raise PlannerError(f"cannot read the expected facts of {step.skill}{step.args}: {error}") from None
    chosen: dict[tuple[str, ...], Any] = {}
    rank = {name: number for number, name in enumerate(_PREFERRED)}
    for fact in sorted(facts, key=lambda f: (rank.get(f.predicate, len(rank)), f.predicate, f.args)):
        chosen.setdefault(fact.args, fact)
    sentences = [fact.sentence() for fact in chosen.values()]
    return tuple(Constraint(text[:1].upper() + text[1:]) for text in sentences)

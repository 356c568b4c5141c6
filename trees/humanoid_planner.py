"""The offline planner for the humanoid tasks: reach a finish line, move a box, collect foods.

Like the tabletop rule planner it reads only what a language model would see — the instruction,
the history and the feedback — never the simulator. Constraints follow the paper: navigation
keeps "There is no obstacle in front" (obstacle course) or "The robot is holding the box" (while
carrying); a pick states "The robot is holding the X"; a put-down adds "The X is on the Y".
Every navigation step, turns included, also keeps "The robot is standing". An obstacle in front
is answered by turning to the free side (away from the side the detector said the obstacle is on;
alternately left and right when it did not say), a short sidestep, and heading for the finish line
again. A fall ("the robot is not standing") is answered by "Get up"; a robot still down after a
get-up ends the plan with a PlannerError naming the fall.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from doremi_bt.errors import PlannerError
from doremi_bt.facts import Fact, parse_fact
from doremi_bt.plan import Constraint, Feedback, Step
from doremi_bt.planner import ExecutedStep

INSTRUCTION_FORMS = (
    "Reach the finish line",
    "Move the box from the sofa to the gray table",
    "Bring the apple, the banana and the bread to the dining table",
)
SIDESTEP = "3 m"
NO_OBSTACLE = "There is no obstacle in front"
STANDING = "The robot is standing"
# Walks keep these too: the one the detector finds violated says which side the obstacle is on.
NOT_ON_SIDE = ("The obstacle is not on the left", "The obstacle is not on the right")
AWAY = {"left": "right", "right": "left"}
FLOOR = "floor"  # where a dropped object is believed to be: the pick skill finds it
_REACH = re.compile(r"^(?:reach|go\s+to|run\s+to)\s+the\s+(finish\s+line)\.?$", re.IGNORECASE)
_MOVE = re.compile(
    r"^(?:move|carry|take)\s+the\s+(.+?)\s+from\s+the\s+(.+?)\s+to\s+the\s+(.+?)\.?$", re.IGNORECASE
)
_BRING = re.compile(
    r"^(?:[^:]*:\s*)?(?:bring|put|collect|take)\s+(.+?)\s+(?:to|on|onto)\s+the\s+(.+?)\.?$", re.IGNORECASE
)


@dataclass(frozen=True)
class HumanoidGoal:
    """What the instruction asks: reach a line, or objects (with their start place) to deliver."""

    finish: str | None = None
    deliveries: tuple[tuple[str, str], ...] = ()  # (object, destination)
    origins: dict[str, str] = field(default_factory=dict)  # object -> where the instruction says it is


def parse_instruction(task: str) -> HumanoidGoal:
    text = " ".join(task.strip().split())
    if match := _REACH.match(text):
        return HumanoidGoal(finish=" ".join(match.group(1).lower().split()))
    if match := _MOVE.match(text):
        obj, origin, destination = (g.strip() for g in match.groups())
        return HumanoidGoal(deliveries=((obj, destination),), origins={obj: origin})
    if match := _BRING.match(text):
        items = [
            re.sub(r"^(?:the|a|an)\s+", "", part.strip(), flags=re.IGNORECASE)
            for part in re.split(r",|\band\b", match.group(1))
        ]
        objects = [item for item in items if item]
        if not objects or len(set(objects)) != len(objects):
            raise PlannerError(f"the instruction {task!r} must list different objects, got {objects}")
        destination = match.group(2).strip()
        return HumanoidGoal(deliveries=tuple((obj, destination) for obj in objects))
    raise PlannerError(
        f"the humanoid planner cannot read the task {task!r}; it accepts: {'; '.join(INSTRUCTION_FORMS)}"
    )


@dataclass
class CarryBelief:
    """Where the planner thinks each object is, what is held and where the robot last arrived."""

    location: dict[str, str]
    held: str | None = None
    robot_at: str | None = None

    def apply_step(self, step: Step) -> None:
        if step.skill == "go to":
            self.robot_at = step.args[0]
        elif step.skill == "pick up":  # the pick runs to the object, wherever it lies
            self.held = step.args[0]
            self.location.pop(step.args[0], None)
            self.robot_at = None
        elif step.skill == "put down":
            self.held = None
            self.location[step.args[0]] = step.args[1]
        else:  # go forward, turn: somewhere new
            self.robot_at = None

    def apply_fact(self, fact: Fact) -> None:
        if fact.predicate == "holding":
            (obj,) = fact.args
            if fact.negated and self.held == obj:
                self.held = None
                self.location[obj] = FLOOR
            elif not fact.negated:
                self.held = obj
                self.location.pop(obj, None)
        elif fact.predicate in ("on", "in"):
            obj, below = fact.args
            if fact.negated and self.location.get(obj) == below:
                self.location[obj] = FLOOR
            elif not fact.negated:
                self.location[obj] = below
                if self.held == obj:
                    self.held = None
        elif fact.predicate == "at" and fact.negated and self.robot_at == fact.args[0]:
            self.robot_at = None


def _constraint(text: str) -> Constraint:
    return Constraint(text[0].upper() + text[1:])


def _holding(obj: str) -> Constraint:
    return _constraint(f"The robot is holding the {obj}")


def _facts(feedback: Sequence[Feedback]) -> list[tuple[str, Fact]]:
    return [
        (item.source, fact)
        for item in feedback
        for fact in (parse_fact(part) for part in item.text.split(","))
        if fact is not None
    ]


def _blocked(feedback: Sequence[Feedback]) -> bool:
    return any(fact == Fact("path_clear", (), True) for _, fact in _facts(feedback))


def _obstacle_side(feedback: Sequence[Feedback]) -> str | None:
    """The side the feedback last said the obstacle is on ("the obstacle is on the left")."""
    sides = [f.args[1] for _, f in _facts(feedback) if f in (Fact("on", ("obstacle", side)) for side in AWAY)]
    return sides[-1] if sides else None


def _fall(history: Sequence[ExecutedStep], feedback: Sequence[Feedback]) -> tuple[bool, str | None, bool]:
    """(down now, the step during which it was reported down, a get-up has already been tried)."""
    down, during, tried = False, None, False
    done = [e for e in history if e.outcome != "planned"]
    now = ExecutedStep(Step("(feedback)"), "running", tuple(feedback))  # before the planned steps
    for entry in (*done, now, *history[len(done) :]):
        if entry.step.skill == "get up" and entry.outcome in ("succeeded", "planned"):
            down, tried = False, False
        elif entry.step.skill == "get up":
            tried = True
        for _, fact in _facts(entry.feedback):
            if fact.predicate == "standing":
                if fact.negated and not down:
                    during = entry.step.skill + (" " + ", ".join(entry.step.args) if entry.step.args else "")
                down = fact.negated
    return down, during, tried


def _with_standing(step: Step) -> Step:
    return Step(step.skill, step.args, (*step.constraints, Constraint(STANDING)))


class HumanoidPlanner:
    """Plans the humanoid tasks step by step from the instruction, history and feedback."""

    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        goal = parse_instruction(task)
        down, during, tried = _fall(history, feedback)
        if down and tried:
            raise PlannerError(f"the robot fell (during {during!r}) and could not get up")
        if down:
            return Step("get up", (), (Constraint(STANDING),))
        history = [e for e in history if e.step.skill != "get up"]
        step = (
            self._course(goal.finish, history, feedback)
            if goal.finish
            else self._carry(goal, history, feedback)
        )
        return _with_standing(step) if step is not None else None

    # -- obstacle course -----------------------------------------------------------------------
    @staticmethod
    def _course(line: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]) -> Step | None:
        keep_clear = tuple(Constraint(text) for text in (NO_OBSTACLE, *NOT_ON_SIDE))
        # History indices after which an obstacle was reported (the latest feedback is also
        # attached to the last executed step, so a set counts it once).
        reported: dict[int, str | None] = {}  # index -> the side the obstacle was said to be on
        pending = list(feedback)
        for i, entry in enumerate(history):
            if entry.outcome == "planned" and pending:
                if _blocked(pending):
                    reported[i - 1] = _obstacle_side(pending) or reported.get(i - 1)
                pending = []
            if _blocked(entry.feedback):
                reported[i] = _obstacle_side(entry.feedback) or reported.get(i)
        if pending and _blocked(pending):
            reported[len(history) - 1] = _obstacle_side(pending) or reported.get(len(history) - 1)
        blocks = sorted(reported)
        start = blocks[-1] + 1 if blocks else 0
        done_since = [e.step for e in history[start:] if e.outcome in ("succeeded", "planned")]
        if any(s.skill == "go to" and s.args == (line,) for s in done_since):
            return None
        if not blocks:
            return Step("go to", (line,), keep_clear)
        side = reported[blocks[-1]]
        direction = AWAY[side] if side else "left" if len(blocks) % 2 == 1 else "right"
        recovery = [
            Step("turn", (direction,)),
            Step("go forward", (SIDESTEP,), keep_clear),
            Step("go to", (line,), keep_clear),
        ]
        return recovery[len(done_since)] if len(done_since) < len(recovery) else None

    # -- carrying -------------------------------------------------------------------------------
    @staticmethod
    def belief(
        goal: HumanoidGoal, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> CarryBelief:
        objects = [obj for obj, _ in goal.deliveries]
        belief = CarryBelief({obj: goal.origins.get(obj, FLOOR) for obj in objects})
        pending = list(feedback)
        for entry in history:
            if entry.outcome == "planned" and pending:
                _apply_feedback(belief, objects, pending)
                pending = []
            if entry.outcome in ("succeeded", "planned"):
                belief.apply_step(entry.step)
            _apply_feedback(belief, objects, entry.feedback)
        _apply_feedback(belief, objects, pending)
        return belief

    def _carry(
        self, goal: HumanoidGoal, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        belief = self.belief(goal, history, feedback)
        destinations = dict(goal.deliveries)
        for obj, destination in goal.deliveries:
            if belief.location.get(obj) == destination and belief.held != obj:
                continue
            held = belief.held
            if held is not None and held != obj:
                target = destinations.get(held, destination)
                return self._deliver(held, target, belief)
            if held == obj:
                return self._deliver(obj, destination, belief)
            origin = goal.origins.get(obj)
            if origin is not None and belief.location.get(obj) == origin and belief.robot_at != origin:
                return Step("go to", (origin,))
            return Step("pick up", (obj,), (_holding(obj),))
        return None

    @staticmethod
    def _deliver(obj: str, destination: str, belief: CarryBelief) -> Step:
        if belief.robot_at != destination:
            return Step("go to", (destination,), (_holding(obj),))
        on = _constraint(f"The {obj} is on the {destination}")
        return Step("put down", (obj, destination), (_holding(obj), on))

    def __repr__(self) -> str:
        return "HumanoidPlanner()"


def _apply_feedback(belief: CarryBelief, objects: Sequence[str], feedback: Sequence[Feedback]) -> None:
    for source, fact in _facts(feedback):
        del source
        belief.apply_fact(fact)
    for item in feedback:
        if item.source != "Scene description":
            continue
        # A scene description lists everything the detector judged true: a closed world.
        stated = {f.args[0] for _, f in _facts([item]) if f.predicate in ("on", "in") and not f.negated}
        held = [f.args[0] for _, f in _facts([item]) if f.predicate == "holding" and not f.negated]
        belief.held = held[0] if held else None
        for obj in objects:
            if obj not in stated and obj != belief.held:
                belief.location[obj] = FLOOR

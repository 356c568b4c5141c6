"""The offline default planner for tabletop tasks: stack in order, and pick-and-place.

It plans only from what a language model would see — the instruction, the history and the
feedback — never from the simulator. It keeps a belief of where each block rests (all on the
table at first), applies each step's expected effect, and corrects the belief with the facts the
feedback states. Constraints follow the paper: a pick keeps "The robot is holding X", a place adds
"the X is on the Y", and both keep the part of the tower already built. A pile in the way is
cleared from its top (a pick lands on the topmost block).

A step a progress note says ended the same way again with nothing changed is not proposed a
third time (a note on any step since the last that succeeded); what the belief got wrong is what
is held (the detector misreads the cup):
- a place that keeps failing: the cup is empty (one hovering over a block looks like holding it),
  so the block is picked anew; that moves the arm, and a pick of a block already held succeeds;
  if that pick keeps failing too, the cup holds another block, put down as for a pick;
- a pick that keeps failing: the cup holds another block, taken to be the one a pick last tried
  to grasp (one cut off by the monitor too) and no place put down since, which is put on the table;
- a pick that keeps succeeding while the detector reads the cup empty: the block is held, as the
  pick says, and the plan goes on from there.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from doremi_bt.errors import PlannerError
from doremi_bt.facts import Fact, parse_fact
from doremi_bt.no_progress import stalled_actions
from doremi_bt.plan import Constraint, Feedback, Step, render_action
from doremi_bt.planner import ExecutedStep

TABLE = "table"
INSTRUCTION_FORMS = (
    "Stack blocks in the order of brown, red, and green",
    "Put the red block in the fixture",
)
_STACK = re.compile(r"^stack\s+(?:the\s+)?blocks\s+in\s+the\s+order\s+of\s+(.+?)\.?$", re.IGNORECASE)
_PUT = re.compile(r"^(?:put|place)\s+the\s+(.+?)\s+(?:in|on|into)\s+the\s+(.+?)\.?$", re.IGNORECASE)


@dataclass
class Belief:
    """Where the planner thinks each block is: ``support[block]`` and what is held."""

    blocks: tuple[str, ...] = ()
    support: dict[str, str] = field(default_factory=dict)
    held: str | None = None

    def above(self, obj: str) -> list[str]:
        return sorted(b for b, s in self.support.items() if s == obj)

    def top_of(self, obj: str) -> str:
        """The block at the top of the pile on ``obj`` (``obj`` itself when nothing rests on it):
        a pile is cleared from the top, as a pick lands on the topmost block."""
        seen = {obj}
        while (upper := self.above(obj)) and upper[0] not in seen:  # a loop of misread "on"s ends
            obj = upper[0]
            seen.add(obj)
        return obj

    def apply_step(self, step: Step) -> None:
        if step.skill == "pick" and step.args:
            self.held = step.args[0]
            self.support.pop(step.args[0], None)
        elif step.skill == "place" and len(step.args) == 2:
            self.held = None
            self.support[step.args[0]] = step.args[1]

    def apply_fact(self, fact: Fact) -> None:
        if fact.predicate == "holding":
            (obj,) = fact.args
            if fact.negated and self.held == obj:
                self.held = None
                self.support[obj] = TABLE
            elif not fact.negated:
                self.held = obj
                self.support.pop(obj, None)
        elif fact.predicate in ("on", "in"):
            obj, below = fact.args
            if fact.negated and self.support.get(obj) == below:
                self.support[obj] = TABLE
            elif not fact.negated:
                self.support[obj] = below
                if self.held == obj:
                    self.held = None


def parse_instruction(task: str) -> list[tuple[str, str]]:
    """The goal as (block, support) pairs, bottom up: the stack's base rests on the table."""
    text = " ".join(task.strip().split())
    stack = _STACK.match(text)
    if stack:
        names = [n.strip() for n in re.split(r",|\band\b", stack.group(1)) if n.strip()]
        blocks = [n if n.endswith("block") else f"{n} block" for n in names]
        if len(blocks) < 2 or len(set(blocks)) != len(blocks):
            raise PlannerError(f"a stack needs two or more different blocks, got {blocks} from {task!r}")
        return list(zip(blocks[1:], blocks[:-1], strict=True))
    put = _PUT.match(text)
    if put:
        return [(put.group(1).strip(), put.group(2).strip())]
    raise PlannerError(
        f"the rule planner cannot read the task {task!r}; it accepts: {'; '.join(INSTRUCTION_FORMS)}"
    )


def _sentence(fact: Fact, first: bool) -> Constraint:
    text = fact.sentence()
    return Constraint(text[0].upper() + text[1:] if first else text)


class RulePlanner:
    """Plans tabletop tasks step by step from the instruction, history and feedback."""

    def next_step(
        self, task: str, history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Step | None:
        goal = parse_instruction(task)
        belief = self.belief(goal, history, feedback)
        # Only the step after the executed ones answers the notes: a rollout's later steps are
        # planned for a world in which this one worked.
        in_rollout = any(e.outcome == "planned" for e in history)
        # A note stays true until a step succeeds: a place that stalled and then a pick that failed
        # once leave the place as stalled as it was.
        failing = set() if in_rollout else stalled_actions([*_since_success(history), *feedback], "failed")
        succeeding = set() if in_rollout else stalled_actions(feedback, "succeeded")
        for block in belief.blocks:
            if render_action(self._pick(block, [])) in succeeding:
                belief.apply_fact(Fact("holding", (block,)))
        planned = self._step(goal, belief)
        if planned is None:
            return None
        step, built = planned
        if render_action(step) in failing:
            return self._instead_of_stalled(step, built, history, failing)
        return step

    @classmethod
    def _step(cls, goal: list[tuple[str, str]], belief: Belief) -> tuple[Step, list[Fact]] | None:
        """The next step by the belief alone, with the built part of the tower it keeps."""
        base = goal[0][1]
        if belief.support.get(base) in belief.blocks:
            # The tower's base rests on another of its blocks: its pile comes down first, or the
            # levels built on it are taken off and rebuilt in turn without end.
            if belief.held is not None:
                return cls._place(belief.held, TABLE, []), []
            return cls._pick(belief.top_of(base), []), []
        for level, (obj, below) in enumerate(goal):
            if belief.support.get(obj) == below:
                continue
            built = [Fact("on", g) for g in goal[:level] if belief.support.get(g[0]) == g[1]]
            blockers = belief.above(obj) + (belief.above(below) if below in belief.blocks else [])
            if belief.held is not None and (belief.held != obj or blockers):
                return cls._place(belief.held, TABLE, built), built
            if blockers:
                return cls._pick(belief.top_of(blockers[0]), built), built
            if belief.held == obj:
                return cls._place(obj, below, built), built
            return cls._pick(obj, built), built
        return None

    @classmethod
    def _instead_of_stalled(
        cls, step: Step, built: list[Fact], history: Sequence[ExecutedStep], failing: set[str]
    ) -> Step:
        """What to do instead of a step that failed again with nothing changed (module doc)."""
        if step.skill == "place":
            regrasp = cls._pick(step.args[0], built)
            if render_action(regrasp) not in failing:
                return regrasp
            # Neither placed nor picked: the cup holds another block, as for a stalled pick.
        held = _last_picked(history, other_than=step.args[0])
        return cls._place(held, TABLE, built) if held is not None else step

    @staticmethod
    def belief(
        goal: list[tuple[str, str]], history: Sequence[ExecutedStep], feedback: Sequence[Feedback]
    ) -> Belief:
        blocks = tuple(sorted({name for pair in goal for name in pair if name.endswith("block")}))
        belief = Belief(blocks, {b: TABLE for b in blocks})
        # The latest feedback describes the world when it was given: after the executed steps,
        # before any step a rollout has only planned.
        pending = list(feedback)
        for entry in history:
            if entry.outcome == "planned" and pending:
                _apply_feedback(belief, pending)
                pending = []
            if entry.outcome in ("succeeded", "planned"):
                belief.apply_step(entry.step)
            _apply_feedback(belief, entry.feedback)
        _apply_feedback(belief, pending)
        return belief

    @staticmethod
    def _pick(obj: str, built: list[Fact]) -> Step:
        facts = [Fact("holding", (obj,)), *built]
        return Step("pick", (obj,), tuple(_sentence(f, i == 0) for i, f in enumerate(facts)))

    @staticmethod
    def _place(obj: str, below: str, built: list[Fact]) -> Step:
        placed = [] if below == TABLE else [Fact("in" if below == "fixture" else "on", (obj, below))]
        facts = [Fact("holding", (obj,)), *placed, *built]
        return Step("place", (obj, below), tuple(_sentence(f, i == 0) for i, f in enumerate(facts)))

    def __repr__(self) -> str:
        return "RulePlanner()"


def _since_success(history: Sequence[ExecutedStep]) -> list[Feedback]:
    """The feedback given on the steps after the last one that succeeded."""
    since: list[Feedback] = []
    for entry in reversed(history):
        if entry.outcome == "succeeded":
            break
        since[:0] = entry.feedback
    return since


def _last_picked(history: Sequence[ExecutedStep], other_than: str) -> str | None:
    """The block, other than ``other_than``, that a pick last tried to grasp and no place has
    put down since, if any. A pick cut off or judged failed counts: the cup may have grasped the
    block before the monitor stopped it (a misread "holding"), and a cup already holding it is
    what refuses the pick of another block."""
    for entry in reversed(history):
        if not entry.step.args or entry.outcome in ("planned", "running"):
            continue
        if entry.step.skill == "place" and entry.outcome == "succeeded":
            return None
        if entry.step.skill == "pick" and entry.step.args[0] != other_than:
            return entry.step.args[0]
    return None


def _apply_feedback(belief: Belief, feedback: Sequence[Feedback]) -> None:
    for item in feedback:
        facts = [parse_fact(part) for part in item.text.split(",")]
        if item.source == "Scene description":
            # A scene description lists everything the detector judged true: a closed world.
            belief.support = {b: TABLE for b in belief.blocks}
            belief.held = None
        for fact in facts:
            if fact is not None:
                belief.apply_fact(fact)

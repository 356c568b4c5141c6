"""The tick-level test kit: scripted detector and planner, a manual clock, a symbolic world, and
helpers to tick a tree and assert every node's status after each tick.

    plan = "(1) Pick the red block, [Constraint: The robot is holding red block],"
    detector = ScriptedDetector({"The robot is holding red block": [True, False]})
    episode = make_symbolic_episode(plan, detector=detector)
    tick_until(episode, Status.FAILURE, node_name="The robot is holding red block?")
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S, ManualClock, SimClock
from doremi_bt.condition import ConstraintCondition
from doremi_bt.context import ReplanRefused, query_event
from doremi_bt.detector import Verdict, ask_detector, detector_confirmations, detector_latency
from doremi_bt.episode import Episode, EpisodeLimits
from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.history import History
from doremi_bt.plan import Constraint, Feedback
from doremi_bt.planner import Planner, ScriptedPlanner
from doremi_bt.registry import STRATEGIES
from doremi_bt.skill import SkillLeaf, SkillRegistry
from doremi_bt.symbolic import SYMBOLIC_SKILLS, SymbolicOracle, SymbolicWorld
from doremi_bt.tree import EpisodeTree, pre_order
from doremi_bt.world import Observation
from doremi_bt.world_check import WorldConformanceError, check_world

__all__ = [
    "BareContext",
    "ManualClock",
    "ScriptedDetector",
    "ScriptedPlanner",
    "SimClock",
    "SymbolicOracle",
    "SymbolicWorld",
    "WorldConformanceError",
    "assert_statuses",
    "check_world",
    "condition",
    "make_symbolic_episode",
    "node",
    "run_skill",
    "run_ticks",
    "statuses",
    "step_node",
    "tick_until",
]

LETTERS = {
    "R": Status.RUNNING,
    "S": Status.SUCCESS,
    "F": Status.FAILURE,
    "I": Status.INVALID,
    "-": Status.INVALID,
}


def _key(text: str) -> str:
    return " ".join(text.lower().split())


class ScriptedDetector:
    """Answers from a script: ``{"The robot is holding red block": [True, True, False]}`` says No the
    third time that constraint is asked (matched ignoring case); afterwards, and for unscripted
    constraints, ``default``. ``fail_from_s={"...": 1.5}`` says No from 1.5 s of sim time on (the
    observation's ``time_s``, which every ``doremi_bt.world.Observation`` has), whatever the
    script says.
    Every call is kept in ``calls`` as ``(time or None, [constraint texts])``."""

    def __init__(
        self,
        script: Mapping[str, Sequence[bool | float]] | None = None,
        default: bool = True,
        fail_from_s: Mapping[str, float] | None = None,
    ) -> None:
        self.script = {_key(text): list(answers) for text, answers in (script or {}).items()}
        self.default = default
        self.fail_from_s = {_key(text): t for text, t in (fail_from_s or {}).items()}
        self.calls: list[tuple[float | None, list[str]]] = []
        self.asked: dict[str, int] = {}

    def detect(self, observation: Any, constraints: Sequence[Constraint]) -> list[bool | float]:
        t_s = observation.time_s if isinstance(observation, Observation) else None
        if t_s is None and self.fail_from_s:
            raise DetectorError(
                "ScriptedDetector(fail_from_s=...) needs an observation with time_s; "
                f"got {type(observation).__name__}"
            )
        self.calls.append((t_s, [c.text for c in constraints]))
        answers: list[bool | float] = []
        for constraint in constraints:
            key = _key(constraint.text)
            count = self.asked.get(key, 0)
            self.asked[key] = count + 1
            script = self.script.get(key, [])
            answer = script[count] if count < len(script) else self.default
            if key in self.fail_from_s and t_s is not None and t_s >= self.fail_from_s[key] - TIME_EPSILON_S:
                answer = False
            answers.append(answer)
        return answers

    def __repr__(self) -> str:
        return f"ScriptedDetector({len(self.script)} scripted constraints, {len(self.calls)} calls)"


@dataclass(frozen=True)
class TimeOnly:
    """The observation a ``BareContext`` without a world shows its detector: just the time."""

    time_s: float


class BareContext:
    """A ``RunContext`` without an episode, to tick a subtree by hand:

        context = BareContext(ScriptedDetector(), ManualClock())
        setup_subtree(parallel, context=context, clock=context.clock)

    Detector calls see ``world.observe()`` (or only the time, without a world); events are kept
    in ``events``; a replan request is kept in ``replans`` and refused once ``max_replans`` are
    spent."""

    def __init__(
        self,
        detector: Any = None,
        clock: Any = None,
        *,
        world: Any = None,
        oracle: Any = None,
        max_replans: int = 10,
    ) -> None:
        self.detectors = {"detector": detector, "oracle": oracle}
        self.clock = clock if clock is not None else ManualClock()
        self.world = world
        self.max_replans = max_replans
        self.events: list[dict[str, Any]] = []
        self.replans: list[tuple[tuple[Feedback, ...], str, bool]] = []
        self._history = History()

    @property
    def now_s(self) -> float:
        return float(self.clock.now_s)

    @property
    def history(self) -> History:
        return self._history

    def has_source(self, source: str) -> bool:
        return self.detectors.get(source) is not None

    def ask(
        self, constraints: Sequence[Constraint], source: str = "detector", purpose: str = "(scene)"
    ) -> list[Verdict]:
        detector = self._detector(source)
        if not constraints:
            return []
        observation = self.world.observe() if self.world is not None else TimeOnly(self.now_s)
        verdicts = ask_detector(detector, observation, constraints, purpose, self.now_s)
        latency = detector_latency(detector)
        self.emit(
            "detector_query", **query_event(source, purpose, constraints, verdicts, latency, self.now_s)
        )
        return verdicts

    def confirmations(self, source: str = "detector", constraint: Constraint | None = None) -> int:
        return detector_confirmations(self._detector(source), constraint)

    def latency_s(self, source: str = "detector") -> float:
        return detector_latency(self._detector(source))

    def _detector(self, source: str) -> Any:
        detector = self.detectors.get(source)
        if detector is None:
            raise ConfigError(
                f"this BareContext has no {source!r}; accepted sources: detector=..., oracle=..."
            )
        return detector

    def scene_constraints(self) -> Sequence[Constraint]:
        return self.world.describable_constraints() if self.world is not None else ()

    def emit(self, kind: str, **fields: Any) -> None:
        fields.setdefault("t_s", round(self.now_s, 6))
        event = {"kind": kind, **fields}
        self._history.observe(event)
        self.events.append(event)

    def request_replan(
        self,
        feedback: Sequence[Feedback],
        reason: str,
        recovery: bool = True,
        not_before_s: float | None = None,
    ) -> int:
        if recovery and sum(1 for _, _, r in self.replans if r) >= self.max_replans:
            raise ReplanRefused(f"replanning budget of {self.max_replans} replans exhausted ({reason})")
        self.replans.append((tuple(feedback), reason, recovery))
        self._history.attach_feedback(tuple(feedback))
        return len(self.replans)

    def __repr__(self) -> str:
        return f"BareContext({len(self.events)} events, {len(self.replans)} replans)"


def make_symbolic_episode(
    plan: str | Planner,
    *,
    strategy: str = "doremi",
    detector: Any = None,
    world: SymbolicWorld | None = None,
    task: str = "Stack blocks in the order of brown, red, and green",
    limits: EpisodeLimits | None = None,
    goal_check: Callable[[Any], bool] | None = None,
    goal_shortfall: Callable[[Any], Sequence[str]] | None = None,
    skills: SkillRegistry | Sequence[type[SkillLeaf]] = (),
    urgent_constraints: Sequence[str] = (),
    **strategy_options: Any,
) -> Episode:
    """An episode on the symbolic world, built and set up, ready to tick. ``plan`` is plan text
    (run by a ``ScriptedPlanner``) or any planner; ``skills`` (a registry or leaf classes) join the
    symbolic pick and place; ``urgent_constraints`` as a task's (one "No" makes their violation)."""
    registry = SYMBOLIC_SKILLS.merged(skills) if skills else SYMBOLIC_SKILLS
    planner = ScriptedPlanner(plan, actions=registry.actions()) if isinstance(plan, str) else plan
    shape = STRATEGIES.get(strategy)(registry, **strategy_options)
    oracle = SymbolicOracle()
    episode = Episode(
        task=task,
        world=world if world is not None else SymbolicWorld(),
        planner=planner,
        strategy=shape,
        detector=detector if detector is not None else oracle,
        oracle=oracle,
        limits=limits,
        goal_check=goal_check,
        goal_shortfall=goal_shortfall,
        urgent_constraints=urgent_constraints,
    )
    episode.build()
    return episode


def _root(tree: Behaviour | EpisodeTree | Episode | py_trees.trees.BehaviourTree) -> Behaviour:
    if isinstance(tree, Episode):
        if tree.tree is None:
            tree.build()
        assert tree.tree is not None
        return tree.tree.root
    if isinstance(tree, (EpisodeTree, py_trees.trees.BehaviourTree)):
        return tree.root
    return tree


def statuses(tree: Any) -> dict[str, Status]:
    """Every node's status by name; a repeated name gets " #2", " #3", ..."""
    result: dict[str, Status] = {}
    for _, behaviour in pre_order(_root(tree)):
        name = behaviour.name
        count = 2
        while name in result:
            name = f"{behaviour.name} #{count}"
            count += 1
        result[name] = behaviour.status
    return result


def node(tree: Any, name: str, occurrence: int = 1) -> Behaviour:
    """The node called ``name`` (the ``occurrence``-th in pre-order, as ``statuses`` counts them)."""
    found = [behaviour for _, behaviour in pre_order(_root(tree)) if behaviour.name == name]
    if len(found) >= occurrence:
        return found[occurrence - 1]
    names = ", ".join(repr(b.name) for _, b in pre_order(_root(tree)))
    raise AssertionError(f"no node named {name!r}; the tree has {names}")


def assert_statuses(tree: Any, expected: Mapping[str, Status | str]) -> None:
    """Assert the status of each named node ("R", "S", "F", "I"/"-" or a Status); on a mismatch the
    message prints the whole tree with its statuses."""
    actual = statuses(tree)
    wrong = []
    for name, want in expected.items():
        status = LETTERS[want] if isinstance(want, str) else want
        if name not in actual:
            wrong.append(f"{name!r}: no such node")
        elif actual[name] != status:
            wrong.append(f"{name!r}: expected {status.name}, got {actual[name].name}")
    if wrong:
        text = py_trees.display.unicode_tree(_root(tree), show_status=True)
        raise AssertionError("; ".join(wrong) + "\n" + text)


def tick_until(
    tree: Any,
    status: Status | str,
    *,
    node_name: str | None = None,
    max_ticks: int = 1000,
    step_world: bool = True,
) -> int:
    """Tick (and, for an ``Episode``, step its world) until the root, or ``node_name``, has
    ``status``; return the number of ticks taken. A node that reaches the status on the tick its
    plan is swapped out counts. Fails with the tree printed after ``max_ticks``.

    An episode's world and clock are stepped after every tick, the last one included (unless the
    episode ended or ``step_world=False``), so world, clock and tree stay in step: the next
    ``episode.tick()`` is at a new sim time, as in ``Episode.run``."""
    want = LETTERS[status] if isinstance(status, str) else status
    seen_before_swap: list[Status] = []

    def watch_swap(episode_tree: EpisodeTree, reason: str) -> None:
        if reason.startswith("before-") and node_name is not None:
            found = [b for _, b in pre_order(episode_tree.root) if b.name == node_name]
            seen_before_swap.extend(b.status for b in found)

    episode_tree = tree.tree if isinstance(tree, Episode) else tree if isinstance(tree, EpisodeTree) else None
    if episode_tree is not None:
        episode_tree.plan_changed.append(watch_swap)
    try:
        for count in range(1, max_ticks + 1):
            ended = False
            if isinstance(tree, Episode):
                ended = tree.tick()
            elif isinstance(tree, Behaviour):
                tree.tick_once()
            else:
                tree.tick()
            target = node(tree, node_name) if node_name is not None else _root(tree)
            reached = target.status == want or want in seen_before_swap
            if isinstance(tree, Episode) and step_world and not ended:
                tree.step_world()
            if reached:
                return count
            if ended:
                break
    finally:
        if episode_tree is not None:
            episode_tree.plan_changed.remove(watch_swap)
    text = py_trees.display.unicode_tree(_root(tree), show_status=True)
    raise AssertionError(f"{node_name or 'root'} did not reach {want.name} within {max_ticks} ticks\n{text}")


def run_ticks(episode: Any, count: int) -> int:
    """Tick and step the world ``count`` times, stopping early if the episode ends; return the
    ticks done. A bare tree (no episode) is just ticked. This is the plugin's ``ticks`` fixture."""
    for done in range(1, count + 1):
        if isinstance(episode, Episode):
            if episode.tick():
                return done
            episode.step_world()
        elif isinstance(episode, Behaviour):
            episode.tick_once()
        else:
            episode.tick()
    return count


def step_node(tree: Any, step: int) -> Behaviour:
    """The node of plan step ``step`` (its label starts "(step) "): a DoReMi step's Parallel, or
    the skill leaf of a step without constraints. The current plan's, so after a replan the new one."""
    prefix = f"({step}) "
    for _, behaviour in pre_order(_root(tree)):
        if behaviour.name.startswith(prefix) or getattr(behaviour, "step_label", "").startswith(prefix):
            return behaviour
    labels = sorted({b.name for _, b in pre_order(_root(tree)) if b.name.startswith("(")})
    raise AssertionError(f"no step ({step}) in the tree; its steps are {labels}")


def condition(tree: Any, *, step: int, text: str) -> ConstraintCondition:
    """The condition leaf watching constraint ``text`` (case and a final "?" ignored) in plan step
    ``step``: ``condition(episode, step=2, text="The robot is holding red block")``."""
    want = _key(text.rstrip("?"))
    prefix = f"({step}) "
    found = [
        b
        for _, b in pre_order(_root(tree))
        if isinstance(b, ConstraintCondition) and b.monitor.step_label.startswith(prefix)
    ]
    for leaf in found:
        if _key(leaf.constraint.text) == want:
            return leaf
    known = [leaf.constraint.text for leaf in found]
    raise AssertionError(f"step ({step}) has no condition {text!r}; its conditions are {known}")


def run_skill(
    leaf: SkillLeaf,
    world: Any,
    *,
    clock: Any = None,
    context: Any = None,
    max_ticks: int = 1000,
) -> int:
    """Set ``leaf`` up on ``world`` (unless it is already) and tick it, stepping the world after
    every tick, until it ends; return the ticks taken. A leaf still running after ``max_ticks``
    fails the test with its last message."""
    if leaf.world is None:
        leaf.setup(world=world, clock=clock, context=context)
    for count in range(1, max_ticks + 1):
        leaf.tick_once()
        world.step()
        if leaf.status != Status.RUNNING:
            return count
    raise AssertionError(f"{leaf.name} still running after {max_ticks} ticks: {leaf.feedback_message}")

"""A small symbolic tabletop: blocks on each other, on the table or in a fixture, and a gripper.

It lets users test trees without physics: skills take sim time to run (a pick grasps halfway
through, a place releases near its end), disturbances (a drop, a knock) fire at scheduled times,
and ``SymbolicOracle`` answers constraint sentences from the true state.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from py_trees.common import Status

from doremi_bt.clock import TIME_EPSILON_S
from doremi_bt.defaults import CONTROL_DT_S
from doremi_bt.detector import FactOracle
from doremi_bt.errors import ConfigError, DetectorError, UnknownNameError, WorldError
from doremi_bt.facts import Fact
from doremi_bt.plan import Constraint
from doremi_bt.skill import SkillLeaf, SkillRegistry
from doremi_bt.world import Disturbance

TABLE = "table"
FIXTURE = "fixture"


@dataclass(frozen=True)
class SymbolicState:
    """What the oracle sees: the holder and the support of every block at ``time_s``."""

    time_s: float
    held: str | None
    support: tuple[tuple[str, str], ...]

    def on(self, block: str, below: str) -> bool:
        return (block, below) in self.support


@dataclass
class SymbolicWorld:
    """Blocks named "<colour> block" on the table; ``schedule(t_s, "drop" | "knock", obj)`` disturbs."""

    colors: Sequence[str] = ("brown", "red", "green")
    slip_prob: float = 0.0  # chance that a place slips and the block lands on the table
    drop_prob_per_s: float = 0.0  # a held block drops with this probability per second
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    control_dt_s: float = CONTROL_DT_S  # [s]
    time_s: float = 0.0
    held: str | None = None
    support: dict[str, str] = field(default_factory=dict)
    disturbances: list[Disturbance] = field(default_factory=list)
    scheduled: list[tuple[float, str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not 0.0 <= self.slip_prob <= 1.0:
            raise ConfigError(f"slip_prob must be in [0, 1], got {self.slip_prob!r}")
        if not 0.0 <= self.drop_prob_per_s <= 1.0:
            raise ConfigError(f"drop_prob_per_s must be in [0, 1], got {self.drop_prob_per_s!r}")
        if not self.colors:
            raise ConfigError("a symbolic world needs at least one block colour")
        if not 0 < self.control_dt_s <= 1.0:
            raise ConfigError(f"control_dt_s must be in (0, 1] s, got {self.control_dt_s!r}")
        self.blocks = tuple(f"{c} block" for c in self.colors)
        self.support = {b: TABLE for b in self.blocks}
        self._drop_rng, self._slip_rng = self.rng.spawn(2)

    # -- the World contract (doremi_bt.world) -----------------------------------------------------
    def reset(self, rng: np.random.Generator) -> None:
        """Start afresh; drops and slips draw from their own streams of ``rng``."""
        self.rng = rng
        self._drop_rng, self._slip_rng = rng.spawn(2)
        self.time_s = 0.0
        self.held = None
        self.support = {b: TABLE for b in self.blocks}
        self.disturbances.clear()

    def step(self, dt_s: float | None = None) -> None:
        dt_s = self.control_dt_s if dt_s is None else dt_s
        if not dt_s > 0:
            raise WorldError(f"step needs dt_s > 0 s, got {dt_s!r}")
        self.time_s += dt_s
        if (
            self.held is not None
            and self.drop_prob_per_s > 0
            and self._drop_rng.random() < self.drop_prob_per_s * dt_s
        ):
            self.scheduled.append((self.time_s, "drop", self.held))
        due = [s for s in self.scheduled if s[0] <= self.time_s + 1e-9]
        for event in due:
            self.scheduled.remove(event)
            self._disturb(event[1], event[2])

    @property
    def pending_disturbances(self) -> list[Disturbance]:
        return [
            Disturbance(t_s, kind, obj, f"{kind} of {obj} scheduled")
            for t_s, kind, obj in sorted(self.scheduled)
        ]

    def observe(self) -> SymbolicState:
        return SymbolicState(self.time_s, self.held, tuple(sorted(self.support.items())))

    def close(self) -> None:
        """Nothing to release: a symbolic world holds no resources."""

    def describable_constraints(self) -> list[Constraint]:
        sentences = [f"The robot is holding {b}" for b in self.blocks]
        sentences += [
            f"The {a} is on the {b}" for a in self.blocks for b in (*self.blocks, FIXTURE) if a != b
        ]
        return [Constraint(s) for s in sentences]

    # -- state changes -----------------------------------------------------------------------------
    def schedule(self, t_s: float, kind: str, obj: str) -> None:
        if kind not in ("drop", "knock"):
            raise ConfigError(f"unknown disturbance {kind!r}; accepted: 'drop', 'knock'")
        self.check_object(obj)
        self.scheduled.append((t_s, kind, obj))

    def check_object(self, name: str, receptacle: bool = False) -> str:
        known = (*self.blocks, FIXTURE, TABLE) if receptacle else self.blocks
        if name not in known:
            raise UnknownNameError(f"unknown object {name!r}; known: {', '.join(known)}")
        return name

    def above(self, block: str) -> list[str]:
        """Blocks resting on ``block``."""
        return [b for b, s in self.support.items() if s == block]

    def attach(self, block: str) -> None:
        if self.held is not None:
            raise WorldError(f"cannot pick {block}: already holding {self.held}")
        if self.above(block):
            raise WorldError(f"cannot pick {block}: {', '.join(self.above(block))} is on it")
        self.held = block
        del self.support[block]

    def release(self, block: str, receptacle: str) -> None:
        if self.held != block:
            raise WorldError(f"cannot place {block}: holding {self.held or 'nothing'}")
        self.held = None
        slipped = self.slip_prob > 0 and self._slip_rng.random() < self.slip_prob
        if receptacle in self.blocks and (receptacle == block or self.above(receptacle)):
            slipped = True
        self.support[block] = TABLE if slipped else receptacle
        if slipped and receptacle != TABLE:
            self.disturbances.append(
                Disturbance(self.time_s, "slip", block, f"{block} slipped off the {receptacle}")
            )

    def _skip(self, kind: str, obj: str, why: str) -> None:
        self.disturbances.append(Disturbance(self.time_s, kind, obj, f"{kind} of {obj} skipped", why))

    def _disturb(self, kind: str, obj: str) -> None:
        if kind == "drop":
            if self.held != obj:
                self._skip(kind, obj, f"{obj} was not held (held: {self.held or 'nothing'})")
                return
            self.held = None
            self.support[obj] = TABLE
            self.disturbances.append(Disturbance(self.time_s, "drop", obj, f"{obj} dropped"))
            return
        if self.held == obj:
            self._skip(kind, obj, f"{obj} was held")
            return
        toppled = [obj]  # the knocked block and everything resting on it
        for block in toppled:
            toppled += [a for a in self.above(block) if a not in toppled]
        for block in toppled:
            self.support[block] = TABLE
        self.disturbances.append(Disturbance(self.time_s, "knock", obj, f"knocked {', '.join(toppled)} over"))


def evaluate(fact: Fact, state: SymbolicState) -> bool:
    """Truth of a fact on a symbolic state."""
    if fact.predicate == "holding":
        value = state.held == fact.args[0]
    elif fact.predicate in ("on", "in"):
        value = state.on(*fact.args)
    else:
        raise DetectorError(f"the symbolic world cannot judge {fact.predicate!r} facts")
    return value != fact.negated


class SymbolicOracle(FactOracle):
    """Ground truth on a ``SymbolicState``."""

    def state_of(self, observation: Any) -> SymbolicState:
        if not isinstance(observation, SymbolicState):
            raise DetectorError(f"SymbolicOracle needs a SymbolicState, got {type(observation).__name__}")
        return observation

    def judge(self, state: Any, fact: Fact) -> bool:
        return evaluate(fact, state)


class _SymbolicSkill(SkillLeaf):
    duration_s = 1.0

    def start(self) -> None:
        self.t0_s = self.world.time_s
        self.acted = False

    def elapsed_s(self) -> float:
        return float(self.world.time_s - self.t0_s) + TIME_EPSILON_S  # absorb float drift of summed periods


class SymbolicPick(_SymbolicSkill):
    """Pick a block: grasp halfway through, then lift; fails if the grasp is impossible."""

    skill = "pick"
    template = "Pick the {obj}"

    def achieves(self) -> frozenset[Fact]:
        return frozenset({Fact("holding", (self.args[0],))})

    def achieved_facts(self) -> frozenset[Fact]:
        return self.achieves() if getattr(self, "acted", False) else frozenset()

    def update(self) -> Status:
        block = self.world.check_object(self.args[0])
        if not self.acted and self.elapsed_s() >= self.duration_s / 2:
            self.acted = True
            try:
                self.world.attach(block)
            except WorldError as error:
                self.feedback_message = str(error)
                return Status.FAILURE
        if self.elapsed_s() < self.duration_s:
            self.feedback_message = "lifting" if self.acted else "approaching"
            return Status.RUNNING
        if self.world.held != block:
            self.feedback_message = f"lost {block}"
            return Status.FAILURE
        return Status.SUCCESS


class SymbolicPlace(_SymbolicSkill):
    """Place the held block on a receptacle: release at 80% of the motion, then retreat."""

    skill = "place"
    template = "Place the {obj} on the {receptacle}"

    def achieves(self) -> frozenset[Fact]:
        block, receptacle = self.args
        return frozenset({Fact("on", (block, receptacle)), Fact("in", (block, receptacle))})

    def achieved_facts(self) -> frozenset[Fact]:
        return self.achieves() if getattr(self, "acted", False) else frozenset()

    def ended_facts(self) -> frozenset[Fact]:
        return frozenset({Fact("holding", (self.args[0],))}) if getattr(self, "acted", False) else frozenset()

    def start(self) -> None:
        super().start()
        self.holding_at_start = self.world.held == self.args[0]

    def update(self) -> Status:
        # Like a real arm, the motion is blind: it checks the gripper once, at the start.
        block = self.world.check_object(self.args[0])
        receptacle = self.world.check_object(self.args[1], receptacle=True)
        if not self.holding_at_start:
            self.feedback_message = f"not holding {block}"
            return Status.FAILURE
        if not self.acted and self.elapsed_s() >= 0.8 * self.duration_s:
            self.acted = True
            if self.world.held == block:
                self.world.release(block, receptacle)
        if self.elapsed_s() < self.duration_s:
            self.feedback_message = "retreating" if self.acted else "moving"
            return Status.RUNNING
        return Status.SUCCESS


SYMBOLIC_SKILLS = SkillRegistry([SymbolicPick, SymbolicPlace], name="symbolic skills")


def stacked_in_order(world: SymbolicWorld, order: Sequence[str]) -> bool:
    """Goal check: each block of ``order`` rests on the one before it."""
    state = world.observe()
    return state.held is None and all(state.on(a, b) for b, a in itertools.pairwise(order))

"""The paper's arm tasks on the pybullet tabletop: pick-and-place into the fixture, and stacking
blocks in a given order. Goal checks read the simulated state; each has a 20 s limit.

``timing`` picks the arm's speed: ``"fast"`` (the default, the motions' own speed limits) or
``"paper"``, which stretches every arm segment by the task's ``PAPER_TIME_SCALE`` so that an
undisturbed episode takes the paper's time (pick-place 2.7 s, 3-block stack 7.2 s); the benchmark
grids use ``"paper"``, so that the 20 s limit binds as it did in the paper."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

from doremi_bt.detector import Detector
from doremi_bt.errors import ConfigError
from doremi_bt.facts import Fact
from doremi_bt.task import Task
from robots import predicates
from robots.arm_world import BLOCK_COLORS, CAMERA_SIZE_PX, ArmWorld, ArmWorldConfig
from robots.oracle import ArmOracle
from skills.arm import ARM_SKILLS

KNOCK_KINDS = ("push", "topple")
TIMINGS = ("fast", "paper")
Times = float | str | Sequence[float] | None  # a time [s], comma-separated times, or a sequence


def scripted_times(name: str, value: Times, limit_s: float) -> tuple[float, ...]:
    """The times [s] of ``value`` (a number, "3.0,6.5", or a sequence), sorted, each in [0, limit_s];
    else a ``ConfigError`` naming what is accepted."""
    accepted = f"accepted: seconds in [0, {limit_s:g}], one or comma-separated, e.g. 3.0 or '3.0,6.5'"
    if value is None:
        return ()
    parts: Sequence[Any] = (
        value.split(",") if isinstance(value, str) else value if isinstance(value, Sequence) else [value]
    )
    try:
        if any(isinstance(t, bool) for t in parts):
            raise TypeError
        times = tuple(float(t) for t in parts)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r}: {accepted}") from None
    outside = [t for t in times if not 0.0 <= t <= limit_s]  # nan included
    if not times or outside:
        what = f"{outside[0]:g} s is outside the episode (0 to {limit_s:g} s)" if outside else "no time given"
        raise ConfigError(f"{name}={value!r}: {what}; {accepted}")
    return tuple(sorted(times))


def _number(name: str, value: Any, accepted: str) -> float:
    """``value`` as a float, or a ``ConfigError`` naming what ``name`` accepts."""
    try:
        if isinstance(value, bool):
            raise TypeError
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r} is not a number; accepted: {accepted}") from None


class _ArmTask(Task):
    skills = ARM_SKILLS
    world_name = "arm"
    PAPER_TIME_SCALE = 1.0  # motion_time_scale of timing="paper", calibrated per task

    def __init__(
        self,
        colors: tuple[str, ...],
        drop_prob_per_s: float,
        place_noise_cm: float,
        ik: str,
        camera_size_px: int,
        knock_at_s: Times,
        knock_kind: str,
        drop_at_s: Times,
        timing: str,
    ) -> None:
        if not isinstance(timing, str) or timing not in TIMINGS:
            raise ConfigError(f"timing={timing!r} unknown; accepted: {list(TIMINGS)}")
        self.timing = timing
        # ArmWorldConfig validates the world's values; build one now so bad input fails early.
        self.config = ArmWorldConfig(
            block_colors=colors,
            drop_prob_per_s=_number("drop_prob_per_s", drop_prob_per_s, "a probability per second in [0, 1]"),
            place_noise_cm=_number("place_noise_cm", place_noise_cm, "centimetres in [0, 10]"),
            ik=ik,
            camera_size_px=camera_size_px,
            motion_time_scale=self.PAPER_TIME_SCALE if timing == "paper" else 1.0,
        )
        if not isinstance(knock_kind, str) or knock_kind not in KNOCK_KINDS:
            raise ConfigError(f"knock_kind={knock_kind!r} unknown; accepted: {list(KNOCK_KINDS)}")
        self.knock_at_s = scripted_times("knock_at_s", knock_at_s, self.time_limit_s)
        self.knock_kind = knock_kind
        self.drop_at_s = scripted_times("drop_at_s", drop_at_s, self.time_limit_s)

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> ArmWorld:
        config = self.config if not gui else ArmWorldConfig(**{**self.config.__dict__, "gui": True})
        world = ArmWorld(config)
        self.reset_world(world, rng)
        return world

    def world_cache_key(self, gui: bool = False) -> Hashable | None:
        """What this task's world is built from (``doremi_bt.world_cache``): its configuration;
        a GUI world is never reused (its window belongs to one run)."""
        return None if gui else ("arm", self.config)

    def reset_world(self, world: ArmWorld, rng: np.random.Generator) -> None:
        """Start an episode in ``world`` (fresh or kept): a new scene from ``rng``, then the
        task's scripted knocks and drops (a reset clears every earlier schedule)."""
        if world.config != self.config:
            raise ConfigError(f"reset_world: the world was built for {world.config!r}, not {self.config!r}")
        world.reset(rng)
        for at_s in self.knock_at_s:  # the world picks the block when the knock fires
            world.schedule_knock(None, at_s, self.knock_kind)
        for at_s in self.drop_at_s:
            world.schedule_drop(at_s)

    @property
    def objects(self) -> tuple[str, ...]:
        """The blocks in the scene, for planners that enumerate steps."""
        return tuple(f"{c} block" for c in self.config.block_colors)

    @property
    def receptacles(self) -> tuple[str, ...]:
        """Places that only receive blocks (the place skill accepts the table)."""
        return ("fixture", "table") if self.config.fixture else ("table",)

    def oracle(self, world: Any) -> Detector:
        return ArmOracle()


class ArmStack(_ArmTask):
    """Stack blocks in the order of brown, red, and green."""

    name = "stack"
    # 3 blocks undisturbed (DoReMi, oracle, 12 seeds): 5.3 s at the motions' speed limits, 7.2 s
    # (the paper's) at this scale; 2 and 4 blocks use the same scale.
    PAPER_TIME_SCALE = 1.3

    def __init__(
        self,
        blocks: int = 3,
        order: str | None = None,
        drop_prob_per_s: float = 0.1,
        place_noise_cm: float = 2.0,
        ik: str = "pinocchio",
        camera_size_px: int = CAMERA_SIZE_PX,
        knock_at_s: Times = None,
        knock_kind: str = "topple",
        drop_at_s: Times = None,
        timing: str = "fast",
    ) -> None:
        if order is None and not (
            isinstance(blocks, int) and not isinstance(blocks, bool) and 2 <= blocks <= 4
        ):
            raise ConfigError(f"blocks={blocks!r}: a stack takes 2 to 4 blocks")
        if order is not None and not isinstance(order, str):
            raise ConfigError(
                f"order={order!r}: accepted: 2 to 4 colours, bottom first, comma-separated, e.g. "
                f"'blue,red,green'; colours: {', '.join(BLOCK_COLORS)}"
            )
        colors = tuple(c.strip() for c in order.split(",")) if order else tuple(BLOCK_COLORS)[:blocks]
        if not 2 <= len(colors) <= 4:
            raise ConfigError(f"a stack takes 2 to 4 blocks, got {len(colors)} ({', '.join(colors)})")
        super().__init__(
            colors,
            drop_prob_per_s,
            place_noise_cm,
            ik,
            camera_size_px,
            knock_at_s,
            knock_kind,
            drop_at_s,
            timing,
        )
        self.order = tuple(f"{c} block" for c in colors)
        self.instruction = f"Stack blocks in the order of {', '.join(colors[:-1])}, and {colors[-1]}"

    def goal_reached(self, world: Any) -> bool:
        tower = zip(self.order, self.order[1:], strict=False)
        return world.held_object() is None and all(predicates.on(world, top, below) for below, top in tower)

    def goal_shortfall(self, world: Any) -> list[str]:
        pairs = zip(self.order, self.order[1:], strict=False)
        missing = [
            Fact("on", (top, below), True) for below, top in pairs if not predicates.on(world, top, below)
        ]
        return _held(world) + [fact.sentence() for fact in missing]


class ArmPickPlace(_ArmTask):
    """Put the red block in the fixture."""

    name = "pick-place"
    # Undisturbed (DoReMi, oracle, 8 seeds): 2.7 s at the motions' speed limits, already the paper's.
    PAPER_TIME_SCALE = 1.0

    def __init__(
        self,
        color: str = "red",
        drop_prob_per_s: float = 0.0,
        place_noise_cm: float = 0.0,
        ik: str = "pinocchio",
        camera_size_px: int = CAMERA_SIZE_PX,
        knock_at_s: Times = None,
        knock_kind: str = "push",
        drop_at_s: Times = None,
        timing: str = "fast",
    ) -> None:
        super().__init__(
            (color,),
            drop_prob_per_s,
            place_noise_cm,
            ik,
            camera_size_px,
            knock_at_s,
            knock_kind,
            drop_at_s,
            timing,
        )
        self.block = f"{color} block"
        self.instruction = f"Put the {self.block} in the fixture"

    def goal_reached(self, world: Any) -> bool:
        return world.held_object() is None and predicates.in_fixture(world, self.block)

    def goal_shortfall(self, world: Any) -> list[str]:
        outside = (
            [] if predicates.in_fixture(world, self.block) else [Fact("in", (self.block, "fixture"), True)]
        )
        return _held(world) + [fact.sentence() for fact in outside]


def _held(world: ArmWorld) -> list[str]:
    held = world.held_object()
    return [Fact("holding", (held,)).sentence()] if held is not None else []

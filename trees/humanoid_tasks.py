"""The paper's humanoid tasks on the running humanoid: an obstacle course, moving a box, and
collecting foods. Layouts and disturbances are drawn from the episode's generator.

Distances are sized so that the disturbances act about as long as in the paper: its SayCan
column implies ~22-25 s of carrying in move-box (success 61% at p = 0.02 is exp(-0.02·25)), so
the box travels ~55 m at the policy's ~2.7 m/s; the obstacle course has one obstacle slot, so a
plan that never looks ahead succeeds with probability 1 - d, as the paper's SayCan column does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from doremi_bt.detector import Detector
from doremi_bt.errors import ConfigError
from doremi_bt.facts import Fact
from doremi_bt.planner import Planner
from doremi_bt.task import Task
from robots import humanoid_predicates as predicates
from robots.humanoid_config import CAMERA_SIZE_PX
from robots.humanoid_oracle import HumanoidOracle
from robots.humanoid_world import HumanoidWorld, HumanoidWorldConfig, ObjectSpec, PlaceSpec
from skills.humanoid import DIRECTIONS, HUMANOID_SKILLS
from trees.humanoid_planner import NO_OBSTACLE, HumanoidPlanner

# Each food its own colour, clear of the others, of the white robot and of the places
# (robots.humanoid_config.PLACE_LOOKS): a camera must tell them apart. Drawn as they are (a white
# milk, a red tomato beside a red apple), a learned detector read "holding the milk" at 0.2-0.7
# and confused the pairs.
FOODS: dict[str, tuple[float, float, float, float]] = {
    "apple": (0.85, 0.1, 0.1, 1.0),
    "banana": (0.95, 0.85, 0.2, 1.0),
    "orange": (1.0, 0.55, 0.0, 1.0),
    "bread": (0.75, 0.55, 0.3, 1.0),
    "milk": (0.15, 0.4, 0.95, 1.0),  # a blue carton
    "cheese": (0.95, 0.45, 0.7, 1.0),  # in pink wax
    "carrot": (0.6, 0.1, 0.8, 1.0),  # a purple carrot
    "tomato": (0.25, 0.75, 0.2, 1.0),  # a green tomato
}
STANDS = ("counter", "fridge", "shelf", "cabinet")
WALK_DISTANCES = ("1 m", "2 m", "3 m", "5 m")  # what "Go forward {distance}" is offered with
FOOD_HALF_M = (0.07, 0.07, 0.07)
BOX_HALF_M = (0.15, 0.15, 0.12)


def _probability(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ConfigError(f"{name} must be in [0, 1], got {value!r}")
    return float(value)


def _times(name: str, value: float | str | tuple[float, ...] | None, limit_s: float) -> tuple[float, ...]:
    """A scripted time or comma-separated times [s] within the episode's limit."""
    if value is None:
        return ()
    parts = value.split(",") if isinstance(value, str) else value if isinstance(value, tuple) else (value,)
    try:
        times = tuple(float(t) for t in parts)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r}: accepted: seconds, e.g. 12 or '12,30'") from None
    if any(not 0.0 <= t <= limit_s for t in times):
        raise ConfigError(f"{name}={value!r}: every time must be in [0, {limit_s:g}] s")
    return times


def _polar(
    rng: np.random.Generator,
    origin: tuple[float, float],
    distance_m: tuple[float, float],
    bearing_rad: tuple[float, float],
) -> tuple[float, float]:
    distance = rng.uniform(*distance_m)
    bearing = rng.uniform(*bearing_rad)
    return (origin[0] + distance * math.cos(bearing), origin[1] + distance * math.sin(bearing))


class _HumanoidTask(Task):
    skills = HUMANOID_SKILLS
    world_name = "humanoid"

    def __init__(self, camera_size_px: int, policy: str) -> None:
        self.camera_size_px = camera_size_px
        self.policy = policy

    def world_config(self, rng: np.random.Generator) -> HumanoidWorldConfig:
        raise NotImplementedError

    # The names a language-model planner's admissible steps are built from (``slot_values``).
    places: tuple[str, ...] = ()
    objects: tuple[str, ...] = ()
    receptacles: tuple[str, ...] = ()

    @property
    def slot_values(self) -> dict[str, tuple[str, ...]]:
        return {
            "distance": WALK_DISTANCES,
            "direction": DIRECTIONS,
            "place": self.places,
            "obj": self.objects,
            "receptacle": self.receptacles,
        }

    def make_world(self, rng: np.random.Generator, gui: bool = False) -> HumanoidWorld:
        config = self.world_config(rng)
        if gui:
            config = HumanoidWorldConfig(**{**config.__dict__, "gui": True})
        world = HumanoidWorld(config)
        world.reset(rng)
        return world

    def oracle(self, world: Any) -> Detector:
        return HumanoidOracle()

    def planner(self) -> Planner:
        return HumanoidPlanner()

    def _check_config(self) -> None:
        HumanoidWorldConfig(camera_size_px=self.camera_size_px)  # validates early


class ObstacleAvoidance(_HumanoidTask):
    """Reach the finish line; an obstacle appears ahead with probability ``density`` per slot."""

    name = "obstacle-avoidance"
    urgent_constraints = (NO_OBSTACLE,)
    time_limit_s = 60.0
    places = ("finish line",)
    settle_s = 0.0  # crossing the line is an event: the robot cannot stand still on it

    def __init__(
        self,
        density: float = 0.3,
        obstacle_slots: int = 1,
        course_length_m: float = 50.0,
        camera_size_px: int = CAMERA_SIZE_PX,
        policy: str = "roboschool",
    ) -> None:
        super().__init__(camera_size_px, policy)
        self.density = _probability("density", density)
        if not (
            isinstance(obstacle_slots, int)
            and not isinstance(obstacle_slots, bool)
            and 1 <= obstacle_slots <= 5
        ):
            raise ConfigError(f"obstacle_slots must be an integer in [1, 5], got {obstacle_slots!r}")
        if (
            isinstance(course_length_m, bool)
            or not isinstance(course_length_m, (int, float))
            or not (30.0 <= course_length_m <= 120.0)
        ):
            raise ConfigError(f"course_length_m must be in [30, 120] m, got {course_length_m!r}")
        self.obstacle_slots = obstacle_slots
        self.course_length_m = float(course_length_m)
        self.instruction = "Reach the finish line"
        self._check_config()

    def world_config(self, rng: np.random.Generator) -> HumanoidWorldConfig:
        # Slots share the course between 10 m after the start and 10 m before the line.
        span = (self.course_length_m - 20.0) / self.obstacle_slots
        triggers = []
        for slot in range(self.obstacle_slots):
            at_x = 10.0 + span * slot + rng.uniform(0.2, 0.8) * span
            if rng.random() < self.density:
                triggers.append(float(at_x))
        return HumanoidWorldConfig(
            places=(PlaceSpec("finish line", (self.course_length_m, 0.0), "line"),),
            obstacle_at_x_m=tuple(triggers),
            camera_size_px=self.camera_size_px,
            policy=self.policy,
        )

    def goal_reached(self, world: Any) -> bool:
        return predicates.at_place(world, "finish line") and not world.collisions() and not world.fallen

    def goal_shortfall(self, world: Any) -> list[str]:
        said = (
            []
            if predicates.at_place(world, "finish line")
            else [Fact("at", ("finish line",), True).sentence()]
        )
        said += [f"the robot collided with the {name}" for name in world.collisions()]
        return said + (["the robot is not standing"] if world.fallen else [])


class MoveBox(_HumanoidTask):
    """Move the box from the sofa to the gray table; the carried box drops with p per second."""

    name = "move-box"
    places = ("sofa", "gray table")
    objects = ("box",)
    receptacles = ("sofa", "gray table")
    time_limit_s = 120.0

    def __init__(
        self,
        drop_prob_per_s: float = 0.02,
        drop_at_s: float | str | None = None,
        camera_size_px: int = CAMERA_SIZE_PX,
        policy: str = "roboschool",
    ) -> None:
        super().__init__(camera_size_px, policy)
        self.drop_prob_per_s = _probability("drop_prob_per_s", drop_prob_per_s)
        self.drop_at_s = _times("drop_at_s", drop_at_s, self.time_limit_s)
        self.instruction = "Move the box from the sofa to the gray table"
        self._check_config()

    def world_config(self, rng: np.random.Generator) -> HumanoidWorldConfig:
        sofa = _polar(rng, (0.0, 0.0), (10.0, 14.0), (-0.7, 0.7))
        heading = math.atan2(sofa[1], sofa[0])
        table = _polar(rng, sofa, (50.0, 60.0), (heading - 1.0, heading + 1.0))
        return HumanoidWorldConfig(
            places=(PlaceSpec("sofa", sofa), PlaceSpec("gray table", table)),
            objects=(ObjectSpec("box", "sofa", BOX_HALF_M, (0.6, 0.4, 0.2, 1.0), 2.0),),
            drop_prob_per_s=self.drop_prob_per_s,
            drop_at_s=self.drop_at_s,
            camera_size_px=self.camera_size_px,
            policy=self.policy,
        )

    def goal_reached(self, world: Any) -> bool:
        return predicates.on(world, "box", "gray table")

    def goal_shortfall(self, world: Any) -> list[str]:
        return [] if self.goal_reached(world) else [Fact("on", ("box", "gray table"), True).sentence()]


class PrepareFood(_HumanoidTask):
    """Bring 2-5 foods from stands at random places to the dining table; picks miss with p1 and
    carried foods drop with p per second."""

    name = "prepare-food"
    places = ("dining table", *STANDS)
    objects = tuple(FOODS)
    receptacles = ("dining table", *STANDS)
    PER_FOOD_S = 25.0  # [s] of time limit per requested food
    LAYOUTS = ("wide", "paper")
    TABLE_DISTANCE_M = (5.0, 8.0)  # [m] dining table from the start ("wide" layout)
    STAND_DISTANCE_M = (8.0, 13.0)  # [m] each stand from the dining table ("wide" layout)
    # layout="paper" scales both distances by this, so that undisturbed episodes (p = 0, p1 = 0.1,
    # DoReMi, oracle) take the paper's 27.6 s on average instead of ~40 s.
    PAPER_LAYOUT_SCALE = 0.52

    def __init__(
        self,
        foods: int | None = None,
        pick_fail_prob: float = 0.1,
        drop_prob_per_s: float = 0.02,
        distractors: int = 2,
        drop_at_s: float | str | None = None,
        camera_size_px: int = CAMERA_SIZE_PX,
        policy: str = "roboschool",
        layout: str = "wide",
    ) -> None:
        super().__init__(camera_size_px, policy)
        if not isinstance(layout, str) or layout not in self.LAYOUTS:
            raise ConfigError(f"layout={layout!r} unknown; accepted: {list(self.LAYOUTS)}")
        self.layout = layout
        if foods is not None and not (isinstance(foods, int) and 2 <= foods <= 5):
            raise ConfigError(
                f"foods must be an integer in [2, 5] (or None: drawn per episode), got {foods!r}"
            )
        if not (isinstance(distractors, int) and 0 <= distractors <= len(FOODS) - 5):
            raise ConfigError(f"distractors must be an integer in [0, {len(FOODS) - 5}], got {distractors!r}")
        self.foods = foods
        self.distractors = distractors
        self.pick_fail_prob = _probability("pick_fail_prob", pick_fail_prob)
        self.drop_prob_per_s = _probability("drop_prob_per_s", drop_prob_per_s)
        self.time_limit_s = 20.0 + self.PER_FOOD_S * 5
        self.drop_at_s = _times("drop_at_s", drop_at_s, self.time_limit_s)
        self.requested: tuple[str, ...] = ()
        self.instruction = "Prepare a meal: bring the apple and the bread to the dining table"
        self._check_config()

    def world_config(self, rng: np.random.Generator) -> HumanoidWorldConfig:
        count = self.foods if self.foods is not None else int(rng.integers(2, 6))
        chosen = [str(n) for n in rng.permutation(list(FOODS))[: count + self.distractors]]
        self.requested = tuple(chosen[:count])
        self.instruction = "Prepare a meal: bring " + _listing(self.requested) + " to the dining table"
        self.time_limit_s = 20.0 + self.PER_FOOD_S * count
        scale = self.PAPER_LAYOUT_SCALE if self.layout == "paper" else 1.0
        table_m = (scale * self.TABLE_DISTANCE_M[0], scale * self.TABLE_DISTANCE_M[1])
        stand_m = (scale * self.STAND_DISTANCE_M[0], scale * self.STAND_DISTANCE_M[1])
        table = _polar(rng, (0.0, 0.0), table_m, (-0.5, 0.5))
        stands = [PlaceSpec("dining table", table)]
        for k, name in enumerate(STANDS):
            bearing = 2 * math.pi * k / len(STANDS) + rng.uniform(-0.5, 0.5)
            stands.append(PlaceSpec(name, _polar(rng, table, stand_m, (bearing, bearing))))
        objects = []
        slots: dict[str, int] = {}
        for food in chosen:
            stand = STANDS[int(rng.integers(len(STANDS)))]
            slot = slots.get(stand, 0)
            slots[stand] = slot + 1
            offset = (0.2 * ((slot % 3) - 1), 0.2 * ((slot // 3) - 0.5))
            objects.append(ObjectSpec(food, stand, FOOD_HALF_M, FOODS[food], 0.3, offset))
        return HumanoidWorldConfig(
            places=tuple(stands),
            objects=tuple(objects),
            drop_prob_per_s=self.drop_prob_per_s,
            pick_fail_prob=self.pick_fail_prob,
            drop_at_s=self.drop_at_s,
            camera_size_px=self.camera_size_px,
            policy=self.policy,
        )

    def goal_reached(self, world: Any) -> bool:
        return all(predicates.on(world, food, "dining table") for food in self.requested)

    def goal_shortfall(self, world: Any) -> list[str]:
        missing = [f for f in self.requested if not predicates.on(world, f, "dining table")]
        return [Fact("on", (food, "dining table"), True).sentence() for food in missing]


def _listing(foods: tuple[str, ...]) -> str:
    named = [f"the {food}" for food in foods]
    return named[0] if len(named) == 1 else ", ".join(named[:-1]) + " and " + named[-1]

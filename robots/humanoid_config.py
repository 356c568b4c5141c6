"""The humanoid world's constants and scene specs: :class:`PlaceSpec`, :class:`ObjectSpec` and
:class:`HumanoidWorldConfig`, shared by the scene builder and the world.

Physics follows the locomotion policy's training set-up: one control period of 0.0165 s is one
``stepSimulation`` call of 4 substeps, 5 solver iterations, contact ERP 0.9, ground friction 0.8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from doremi_bt.errors import ConfigError
from doremi_bt.world import Disturbance
from robots.locomotion import LocomotionPolicy

CONTROL_DT_S = 0.0165  # [s] the policy's control period
PHYSICS_SUBSTEPS = 4
SOLVER_ITERATIONS = 5
CONTACT_ERP = 0.9
GROUND_FRICTION = 0.8
GROUND_RESTITUTION = 0.5
GRAVITY_M_S2 = 9.8
INITIAL_JOINT_NOISE_RAD = 0.1  # [rad] uniform start offset of every joint, as in training
RUN_UP_S = 1.5  # [s] the gait starts before the episode's time 0
RUN_UP_ATTEMPTS = 5
FALL_Z_M = 0.65  # [m] torso below this height: the humanoid has fallen
STAND_Z_M = 0.8  # [m] a fallen torso back above this height: the humanoid is standing again
CARRY_OFFSET_M = (0.35, 0.0, -0.15)  # [m] carried object's centre in the torso's yaw frame
DROP_SPEED_M_S = 0.5  # [m/s] sideways speed a dropped object gets, away from the legs
TABLE_HEIGHT_M = 0.7  # [m]
TABLE_HALF_M = 0.4  # [m] half side of a square table top
ZONE_HALF_M = 0.9  # [m] half side of a square floor zone
OBSTACLE_HALF_M = (0.3, 0.8, 0.75)  # [m] half extents (depth, width, height) of an obstacle
OBSTACLE_AHEAD_M = 3.0  # [m] an obstacle appears this far ahead of the torso
# What the detector says of an obstacle in front: the side of the heading its centre is on.
OBSTACLE_SIDE_SENTENCES = ("The obstacle is on the left", "The obstacle is on the right")
CAMERA_SIZE_PX = 128  # [px] the learned detector's input size: its scene sets are rendered at it
CAMERA_FOV_DEG = 70.0
CAMERA_PITCH_DEG = -15.0  # the head camera looks slightly down
PLACE_KINDS = ("table", "zone", "line")
DISTURBANCE_KINDS = ("drop", "pick_failure", "obstacle", "collision", "fall")

PLACE_RGBA = {"table": (0.55, 0.45, 0.35, 1.0), "zone": (0.6, 0.6, 0.65, 1.0), "line": (0.9, 0.9, 0.9, 1.0)}
# The tasks' named receptacles each look their own, so that "on the sofa" and "on the gray table"
# differ in the image (one brown for all capped a detector's "on the table" at 85%: the box is
# brown too); unnamed places keep their kind's colour. Colours stay clear of the box, the foods
# and the ground.
PLACE_LOOKS: dict[str, tuple[float, float, float, float]] = {
    "gray table": (0.62, 0.62, 0.64, 1.0),
    "sofa": (0.25, 0.3, 0.6, 1.0),
    "dining table": (0.4, 0.26, 0.16, 1.0),
    "counter": (0.8, 0.78, 0.7, 1.0),
    "fridge": (0.55, 0.7, 0.85, 1.0),
    "shelf": (0.45, 0.3, 0.5, 1.0),
    "cabinet": (0.2, 0.2, 0.22, 1.0),
}
OBSTACLE_RGBA = (0.85, 0.25, 0.1, 1.0)
GROUND_RGBA = (0.45, 0.5, 0.45, 1.0)
PLACE_SPACING_M = 0.22  # [m] put-down spots on a receptacle, centre first
PLACE_SPOTS_M = tuple(
    (PLACE_SPACING_M * i, PLACE_SPACING_M * j)
    for i, j in sorted(
        ((i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)), key=lambda ij: (abs(ij[0]) + abs(ij[1]), ij)
    )
)
GROUND_VISUAL_HALF_M = (200.0, 200.0, 0.01)


@dataclass(frozen=True)
class PlaceSpec:
    """A named place: a ``table`` (receptacle, 0.7 m high), a ``zone`` on the floor, or the finish
    ``line`` x = ``xy_m[0]`` (reached by crossing it)."""

    name: str
    xy_m: tuple[float, float]
    kind: str = "table"

    def __post_init__(self) -> None:
        if self.kind not in PLACE_KINDS:
            raise ConfigError(f"place {self.name!r}: kind {self.kind!r} unknown; accepted: {PLACE_KINDS}")
        if not all(math.isfinite(v) for v in self.xy_m):
            raise ConfigError(f"place {self.name!r}: position {self.xy_m!r} must be finite [m]")

    @property
    def top_z_m(self) -> float:
        return TABLE_HEIGHT_M if self.kind == "table" else 0.0


@dataclass(frozen=True)
class ObjectSpec:
    """A small object (the box, a food) resting on place ``on`` at the start."""

    name: str
    on: str
    half_extents_m: tuple[float, float, float] = (0.15, 0.15, 0.12)
    rgba: tuple[float, float, float, float] = (0.6, 0.4, 0.2, 1.0)
    mass_kg: float = 1.0
    offset_xy_m: tuple[float, float] = (0.0, 0.0)  # [m] from the place's centre

    def __post_init__(self) -> None:
        if not all(0.01 <= h <= 0.5 for h in self.half_extents_m):
            raise ConfigError(
                f"object {self.name!r}: half extents {self.half_extents_m} out of [0.01, 0.5] m"
            )
        if not self.mass_kg > 0:
            raise ConfigError(f"object {self.name!r}: mass {self.mass_kg!r} must be > 0 kg")


@dataclass(frozen=True)
class HumanoidWorldConfig:
    """One humanoid scene and its disturbances. Validated on construction (:class:`ConfigError`)."""

    places: tuple[PlaceSpec, ...] = ()
    objects: tuple[ObjectSpec, ...] = ()
    drop_prob_per_s: float = 0.0  # [1/s] chance per second that a carried object falls
    pick_fail_prob: float = 0.0  # chance that an assisted pick misses
    drop_at_s: tuple[float, ...] = ()  # [s] scripted drops of whatever is carried
    obstacle_at_x_m: tuple[float, ...] = ()  # [m] an obstacle appears ahead when the torso passes x
    camera_size_px: int = CAMERA_SIZE_PX
    policy: str | LocomotionPolicy = "roboschool"
    gui: bool = False

    def __post_init__(self) -> None:
        names = [s.name for s in self.places] + [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise ConfigError(f"place and object names must be unique, got {names}")
        place_names = {s.name for s in self.places}
        for obj in self.objects:
            if obj.on not in place_names:
                raise ConfigError(
                    f"object {obj.name!r} rests on unknown place {obj.on!r}; places: {sorted(place_names)}"
                )
        for name, value in (
            ("drop_prob_per_s", self.drop_prob_per_s),
            ("pick_fail_prob", self.pick_fail_prob),
        ):
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name}={value!r} out of range; accepted: [0, 1]")
        if any(not t >= 0 for t in self.drop_at_s):
            raise ConfigError(f"drop_at_s={self.drop_at_s!r}: accepted: times >= 0 s")
        if not isinstance(self.camera_size_px, int) or not 16 <= self.camera_size_px <= 512:
            raise ConfigError(f"camera_size_px={self.camera_size_px!r}; accepted: integers 16..512")


@dataclass
class Schedule:
    """The scripted events still to come in an episode: obstacles by the torso's x, drops by time."""

    obstacle_x_m: list[float] = field(default_factory=list)  # [m] spawn one when the torso passes x
    drops_s: list[float] = field(default_factory=list)  # [s] drop whatever is carried at t

    def due_drops(self, time_s: float) -> int:
        """Remove the drops due by ``time_s``; how many were."""
        due = [t for t in self.drops_s if t <= time_s + 1e-9]
        del self.drops_s[: len(due)]
        return len(due)

    def due_obstacles(self, x_m: float) -> int:
        """Remove the obstacle triggers passed at ``x_m``; how many were."""
        due = [x for x in self.obstacle_x_m if x <= x_m]
        del self.obstacle_x_m[: len(due)]
        return len(due)

    def pending(self, now_s: float) -> list[Disturbance]:
        """What is still to come: drops with the time they are due, obstacles (due by position,
        not time) at ``now_s``."""
        drops = [Disturbance(t, "drop", "(carried)", f"scripted drop at {t:g} s") for t in self.drops_s]
        obstacles = [
            Disturbance(
                round(now_s, 6), "obstacle", "(ahead)", f"an obstacle once the torso passes x = {x:g} m"
            )
            for x in self.obstacle_x_m
        ]
        return drops + obstacles

"""Humanoid world: ``humanoid_symmetric.xml`` running on a trained policy, with places, carried
objects and obstacles that appear ahead, in pybullet.

Frames: world frame, ground plane z = 0, the humanoid starts at the origin facing +x. Physics
follows the policy's training set-up: one control period of 0.0165 s is one ``stepSimulation``
call of 4 substeps, 5 solver iterations, contact ERP 0.9, ground friction 0.8. Every random draw
(initial joints, obstacles, drops, pick failures) comes from the generator given to
:meth:`HumanoidWorld.reset`; every pybullet call passes this world's ``physicsClientId``.

The policy cannot stand still, so the humanoid is always running somewhere: skills set a
:class:`~robots.locomotion.WalkCommand` each period, and when none is active the world keeps the
last *orbit* (a slow circle around a fixed point), the gait this world calls safe.

Objects are carried by an assistant primitive, as the paper did in simulation: a carried object
follows a point in front of the chest kinematically (it does not load the gait) and falls under
physics when dropped. Tables are receptacles for objects but do not collide with the humanoid,
which must keep running around them while it picks or puts down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import pybullet_data  # type: ignore[import-untyped]

from doremi_bt.errors import ConfigError, UnknownNameError, WorldError
from doremi_bt.plan import Constraint
from robots.locomotion import (
    ACTION_DIM,
    JOINT_NAMES,
    JOINT_POWER,
    TORQUE_SCALE,
    HumanoidState,
    LocomotionPolicy,
    WalkCommand,
    load_policy,
)
from robots.pybullet_world import CameraObservation, PybulletWorld

__all__ = [
    "CONTROL_DT_S",
    "DISTURBANCE_KINDS",
    "FALL_Z_M",
    "PLACE_KINDS",
    "Disturbance",
    "HumanoidObservation",
    "HumanoidWorld",
    "HumanoidWorldConfig",
    "ObjectSpec",
    "PlaceSpec",
]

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
CARRY_OFFSET_M = (0.35, 0.0, -0.15)  # [m] carried object's centre in the torso's yaw frame
DROP_SPEED_M_S = 0.5  # [m/s] sideways speed a dropped object gets, away from the legs
TABLE_HEIGHT_M = 0.7  # [m]
TABLE_HALF_M = 0.4  # [m] half side of a square table top
ZONE_HALF_M = 0.9  # [m] half side of a square floor zone
OBSTACLE_HALF_M = (0.3, 0.8, 0.75)  # [m] half extents (depth, width, height) of an obstacle
OBSTACLE_AHEAD_M = 3.0  # [m] an obstacle appears this far ahead of the torso
CAMERA_SIZE_PX = 64
CAMERA_FOV_DEG = 70.0
CAMERA_PITCH_DEG = -15.0  # the head camera looks slightly down
# The safe gait: pure pursuit of a point leading the humanoid around a circle. Measured here (5
# seeds each, 12 s): radius 1.5 m, lead 1.2 rad at full speed kept 5/5 up within 1.2-2.5 m of the
# centre; the slowed gait (slowdown 1.5) fell in 2 of 5 orbits, so orbits and turns run at full speed.
ORBIT_RADIUS_M = 1.5  # [m]
ORBIT_LEAD_RAD = 1.2  # [rad]
ORBIT_SLOWDOWN = 1.0
PLACE_KINDS = ("table", "zone", "line")
DISTURBANCE_KINDS = ("drop", "pick_failure", "obstacle", "collision", "fall")

PLACE_RGBA = {"table": (0.55, 0.45, 0.35, 1.0), "zone": (0.6, 0.6, 0.65, 1.0), "line": (0.9, 0.9, 0.9, 1.0)}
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


@dataclass(frozen=True)
class Disturbance:
    """A world event the framework did not ask for (for reaction-latency measurements)."""

    t_s: float  # [s] sim time at which it happened
    kind: str  # one of DISTURBANCE_KINDS
    obj: str  # the object (or obstacle, or "humanoid") it happened to
    description: str


@dataclass
class _Body:
    body: int
    spec: ObjectSpec


@dataclass
class _Obstacle:
    name: str
    body: int
    centre_m: np.ndarray
    yaw_rad: float
    hit: bool = False


@dataclass
class _Orbit:
    centre_m: np.ndarray
    radius_m: float
    direction: float  # +1 counter-clockwise


@dataclass
class _Pending:
    obstacle_x_m: list[float] = field(default_factory=list)
    drops_s: list[float] = field(default_factory=list)


class HumanoidObservation(CameraObservation):
    """What the world looks like now; ``.rgb`` renders the head camera on first access."""


class HumanoidWorld(PybulletWorld):
    """The humanoid, its places, objects and obstacles. Call :meth:`reset` before anything else."""

    control_dt_s = CONTROL_DT_S

    def __init__(self, config: HumanoidWorldConfig | None = None) -> None:
        self.config = config or HumanoidWorldConfig()
        self.policy: LocomotionPolicy = load_policy(self.config.policy)
        self._data_path = Path(pybullet_data.getDataPath())
        self._cid = p.connect(p.GUI if self.config.gui else p.DIRECT)
        if self._cid < 0:
            raise WorldError("pybullet could not connect (GUI needs a display; use gui=False)")
        self._connected = True
        self._places = {s.name: s for s in self.config.places}
        self.disturbances: list[Disturbance] = []
        self._rng: np.random.Generator | None = None
        self._objects: dict[str, _Body] = {}
        self._obstacles: list[_Obstacle] = []
        self._robot = -1
        self._ground = -1
        self._joints: list[int] = []
        self._feet: list[int] = []
        self._lower = np.zeros(ACTION_DIM)
        self._upper = np.zeros(ACTION_DIM)
        self._torques = np.asarray(JOINT_POWER, dtype=float) * TORQUE_SCALE
        self._feet_contact = (0.0, 0.0)
        self._command = WalkCommand((1000.0, 0.0))
        self._orbit: _Orbit | None = None
        self._held: str | None = None
        self._fallen = False
        self._step_index = 0
        self.run_up_attempts = 0
        self._start_position: tuple[float, ...] = (0.0, 0.0, 1.4)
        self._start_orientation: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
        self._pending = _Pending()

    # ------------------------------------------------------------------ lifecycle
    def __repr__(self) -> str:
        if self._rng is None:
            return f"HumanoidWorld(places={list(self._places)}, not reset)"
        x, y, _ = self.torso_position()
        return (
            f"HumanoidWorld(t={self.time_s:.2f} s, torso at ({x:.1f}, {y:.1f}) m, "
            f"holding={self._held!r}, fallen={self._fallen})"
        )

    def reset(self, rng: np.random.Generator) -> None:
        """Rebuild the scene; the humanoid stands at the origin facing +x with noisy joints."""
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"reset needs a numpy.random.Generator, got {type(rng).__name__}")
        self._require_connected()
        self._rng = rng
        cid = self._cid
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=cid)
        p.setDefaultContactERP(CONTACT_ERP, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=CONTROL_DT_S,
            numSolverIterations=SOLVER_ITERATIONS,
            numSubSteps=PHYSICS_SUBSTEPS,
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        if self.config.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
        # An infinite plane: pybullet_data's plane.urdf ends 100 m out, where a runner falls off.
        ground_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        ground_look = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=GROUND_VISUAL_HALF_M,
            rgbaColor=GROUND_RGBA,
            visualFramePosition=(0.0, 0.0, -GROUND_VISUAL_HALF_M[2]),
            physicsClientId=cid,
        )
        self._ground = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=ground_shape,
            baseVisualShapeIndex=ground_look,
            basePosition=(0.0, 0.0, 0.0),
            physicsClientId=cid,
        )
        p.changeDynamics(
            self._ground,
            -1,
            lateralFriction=GROUND_FRICTION,
            restitution=GROUND_RESTITUTION,
            physicsClientId=cid,
        )
        self._load_humanoid(rng)
        self._place_bodies: dict[str, int] = {}
        for place in self.config.places:
            self._place_bodies[place.name] = self._make_place(place)
        self._objects = {}
        for spec in self.config.objects:
            self._objects[spec.name] = _Body(self._make_object(spec), spec)
        self._obstacles = []
        self._held = None
        self._orbit = None
        self._pending = _Pending()
        self.disturbances = []
        self._run_up(rng)
        # Sim time starts after the run-up.
        self._step_index = 0
        self.disturbances = []
        self._pending = _Pending(sorted(self.config.obstacle_at_x_m), sorted(self.config.drop_at_s))
        if self.config.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)

    def _load_humanoid(self, rng: np.random.Generator) -> None:
        cid = self._cid
        flags = p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
        (self._robot,) = p.loadMJCF(
            str(self._data_path / "mjcf" / "humanoid_symmetric.xml"), flags=flags, physicsClientId=cid
        )
        by_joint: dict[str, tuple[int, float, float]] = {}
        by_link: dict[str, int] = {}
        for j in range(p.getNumJoints(self._robot, physicsClientId=cid)):
            info = p.getJointInfo(self._robot, j, physicsClientId=cid)
            by_joint[info[1].decode()] = (j, info[8], info[9])
            by_link[info[12].decode()] = j
            # Free every motor (pybullet's default velocity motors would fight the torques).
            p.setJointMotorControl2(
                self._robot,
                j,
                p.POSITION_CONTROL,
                positionGain=0.1,
                velocityGain=0.1,
                force=0,
                physicsClientId=cid,
            )
        missing = [n for n in JOINT_NAMES if n not in by_joint]
        if missing:
            raise WorldError(f"humanoid_symmetric.xml lacks the joints {missing} the policy drives")
        self._joints = [by_joint[n][0] for n in JOINT_NAMES]
        self._lower = np.array([by_joint[n][1] for n in JOINT_NAMES])
        self._upper = np.array([by_joint[n][2] for n in JOINT_NAMES])
        self._feet = [by_link["right_foot"], by_link["left_foot"]]
        self._start_position, self._start_orientation = p.getBasePositionAndOrientation(
            self._robot, physicsClientId=cid
        )

    def _run_up(self, rng: np.random.Generator) -> None:
        """Start the gait: noisy joints, then run straight ahead for :data:`RUN_UP_S`.

        The policy cannot stand still, so an episode starts with the humanoid already running.
        A run-up that ends in a fall (~5% of draws here) is redrawn from the same generator.
        """
        cid = self._cid
        for attempt in range(1, RUN_UP_ATTEMPTS + 1):
            p.resetBasePositionAndOrientation(
                self._robot, self._start_position, self._start_orientation, physicsClientId=cid
            )
            p.resetBaseVelocity(self._robot, (0, 0, 0), (0, 0, 0), physicsClientId=cid)
            for j in self._joints:
                noise = rng.uniform(-INITIAL_JOINT_NOISE_RAD, INITIAL_JOINT_NOISE_RAD)
                p.resetJointState(self._robot, j, noise, 0.0, physicsClientId=cid)
            self._feet_contact = (0.0, 0.0)
            self._fallen = False
            for _ in range(round(RUN_UP_S / CONTROL_DT_S)):
                self.walk_towards((1000.0, 0.0))
                self._step_once(rng)
            if not self._fallen:
                self.run_up_attempts = attempt
                return
        raise WorldError(f"the humanoid fell in each of {RUN_UP_ATTEMPTS} run-ups; check the policy")

    def _make_place(self, place: PlaceSpec) -> int:
        cid = self._cid
        x, y = place.xy_m
        if place.kind == "table":
            half = (TABLE_HALF_M, TABLE_HALF_M, TABLE_HEIGHT_M / 2)
            centre = (x, y, TABLE_HEIGHT_M / 2)
        elif place.kind == "zone":
            half = (ZONE_HALF_M, ZONE_HALF_M, 0.005)
            centre = (x, y, 0.005)
        else:
            half = (0.05, 30.0, 0.005)
            centre = (x, y, 0.005)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=PLACE_RGBA[place.kind], physicsClientId=cid
        )
        col = (
            p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            if place.kind == "table"
            else -1
        )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=centre,
            physicsClientId=cid,
        )
        if col >= 0:  # objects rest on tables; the running humanoid passes through them
            for link in range(-1, p.getNumJoints(self._robot, physicsClientId=cid)):
                p.setCollisionFilterPair(self._robot, body, link, -1, 0, physicsClientId=cid)
        return int(body)

    def _make_object(self, spec: ObjectSpec) -> int:
        cid = self._cid
        place = self._places[spec.on]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=spec.half_extents_m, physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=spec.half_extents_m, rgbaColor=spec.rgba, physicsClientId=cid
        )
        position = (
            place.xy_m[0] + spec.offset_xy_m[0],
            place.xy_m[1] + spec.offset_xy_m[1],
            place.top_z_m + spec.half_extents_m[2] + 0.001,
        )
        body = p.createMultiBody(
            baseMass=spec.mass_kg,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=position,
            physicsClientId=cid,
        )
        p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=cid)
        # Objects never trip the humanoid: the assistant primitive handles them.
        for link in range(-1, p.getNumJoints(self._robot, physicsClientId=cid)):
            p.setCollisionFilterPair(self._robot, body, link, -1, 0, physicsClientId=cid)
        return int(body)

    # ------------------------------------------------------------------ stepping
    @property
    def time_s(self) -> float:
        """Sim time since the last reset [s]."""
        return self._step_index * CONTROL_DT_S

    @property
    def step_index(self) -> int:
        return self._step_index

    def step(self, dt_s: float | None = None) -> None:
        """Advance ``dt_s`` of sim time (default one control period; a multiple of 0.0165 s)."""
        rng = self._require_reset()
        count = 1
        if dt_s is not None:
            ratio = dt_s / CONTROL_DT_S
            count = round(ratio)
            if count < 1 or abs(ratio - count) > 1e-6:
                raise ConfigError(f"step(dt_s={dt_s!r}): accepted: a positive multiple of {CONTROL_DT_S} s")
        for _ in range(count):
            self._step_once(rng)

    def _step_once(self, rng: np.random.Generator) -> None:
        cid = self._cid
        if self._orbit is not None:
            self._command = self._orbit_command(self._orbit)
        action = np.asarray(self.policy.act(self.state(), self._command), dtype=float)
        if action.shape != (ACTION_DIM,):
            raise WorldError(f"the locomotion policy returned shape {action.shape}; expected ({ACTION_DIM},)")
        torques = self._torques * np.clip(action, -1.0, 1.0)
        if self._fallen:
            torques = np.zeros(ACTION_DIM)  # a fallen humanoid lies still
        p.setJointMotorControlArray(
            self._robot, self._joints, p.TORQUE_CONTROL, forces=torques.tolist(), physicsClientId=cid
        )
        # A carried object may fall: one draw per control step, probability p·dt.
        drop_chance = self.config.drop_prob_per_s * CONTROL_DT_S
        if self._held is not None and drop_chance > 0.0 and rng.random() < drop_chance:
            self.drop_held("slipped from the hands")
        while self._pending.drops_s and self._pending.drops_s[0] <= self.time_s + 1e-9:
            self._pending.drops_s.pop(0)
            if self._held is not None:
                self.drop_held("knocked out of the hands (scripted)")
        p.stepSimulation(physicsClientId=cid)
        self._step_index += 1
        self._feet_contact = tuple(  # type: ignore[assignment]
            1.0 if p.getContactPoints(self._robot, self._ground, linkIndexA=f, physicsClientId=cid) else 0.0
            for f in self._feet
        )
        if self._held is not None:
            self._carry(self._held)
        self._check_events()

    def _check_events(self) -> None:
        cid = self._cid
        x, y, z = self.torso_position()
        if not self._fallen and z < FALL_Z_M:
            self._fallen = True
            self._record("fall", "humanoid", f"the humanoid fell at ({x:.1f}, {y:.1f}) m")
            if self._held is not None:
                self.drop_held("fell with the humanoid")
        while self._pending.obstacle_x_m and x >= self._pending.obstacle_x_m[0]:
            self._pending.obstacle_x_m.pop(0)
            self._spawn_obstacle()
        for obstacle in self._obstacles:
            if not obstacle.hit and p.getContactPoints(self._robot, obstacle.body, physicsClientId=cid):
                obstacle.hit = True
                self._record("collision", obstacle.name, f"the humanoid ran into {obstacle.name}")

    def _spawn_obstacle(self) -> None:
        cid = self._cid
        x, y, _ = self.torso_position()
        yaw = self.yaw_rad()
        centre = np.array([x + OBSTACLE_AHEAD_M * math.cos(yaw), y + OBSTACLE_AHEAD_M * math.sin(yaw)])
        name = f"obstacle {len(self._obstacles) + 1}"
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=OBSTACLE_HALF_M, physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=OBSTACLE_HALF_M, rgbaColor=OBSTACLE_RGBA, physicsClientId=cid
        )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=(float(centre[0]), float(centre[1]), OBSTACLE_HALF_M[2]),
            baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=cid),
            physicsClientId=cid,
        )
        self._obstacles.append(_Obstacle(name, int(body), centre, yaw))
        self._record(
            "obstacle",
            name,
            f"{name} appeared {OBSTACLE_AHEAD_M:.0f} m ahead at ({centre[0]:.1f}, {centre[1]:.1f}) m",
        )

    # ------------------------------------------------------------------ humanoid state
    def state(self) -> HumanoidState:
        """The measured state a locomotion policy reads."""
        self._require_reset()
        cid = self._cid
        position, orientation = p.getBasePositionAndOrientation(self._robot, physicsClientId=cid)
        velocity, _ = p.getBaseVelocity(self._robot, physicsClientId=cid)
        joints = p.getJointStates(self._robot, self._joints, physicsClientId=cid)
        return HumanoidState(
            torso_position_m=tuple(position),  # type: ignore[arg-type]
            torso_rpy_rad=tuple(p.getEulerFromQuaternion(orientation, physicsClientId=cid)),  # type: ignore[arg-type]
            torso_velocity_m_s=tuple(velocity),  # type: ignore[arg-type]
            joint_positions_rad=np.array([s[0] for s in joints]),
            joint_velocities_rad_s=np.array([s[1] for s in joints]),
            joint_lower_rad=self._lower,
            joint_upper_rad=self._upper,
            feet_contact=self._feet_contact,
        )

    def torso_position(self) -> np.ndarray:
        self._require_reset()
        position, _ = p.getBasePositionAndOrientation(self._robot, physicsClientId=self._cid)
        return np.array(position)

    def yaw_rad(self) -> float:
        self._require_reset()
        _, orientation = p.getBasePositionAndOrientation(self._robot, physicsClientId=self._cid)
        return float(p.getEulerFromQuaternion(orientation, physicsClientId=self._cid)[2])

    def torso_velocity(self) -> np.ndarray:
        self._require_reset()
        velocity, _ = p.getBaseVelocity(self._robot, physicsClientId=self._cid)
        return np.array(velocity)

    @property
    def fallen(self) -> bool:
        """Whether the torso has dropped below :data:`FALL_Z_M` since the reset."""
        return self._fallen

    def set_joint_state(self, positions_rad: np.ndarray, velocities_rad_s: np.ndarray) -> None:
        """Put the policy's 17 joints at given positions and speeds (for tests of the observation)."""
        self._require_reset()
        for j, q, qd in zip(self._joints, positions_rad, velocities_rad_s, strict=True):
            p.resetJointState(self._robot, j, float(q), float(qd), physicsClientId=self._cid)

    def set_torso_pose(
        self,
        position_m: tuple[float, float, float],
        rpy_rad: tuple[float, float, float],
        velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Place the torso (for tests and demos)."""
        self._require_reset()
        cid = self._cid
        orientation = p.getQuaternionFromEuler(rpy_rad, physicsClientId=cid)
        p.resetBasePositionAndOrientation(self._robot, position_m, orientation, physicsClientId=cid)
        p.resetBaseVelocity(self._robot, linearVelocity=velocity_m_s, physicsClientId=cid)

    # ------------------------------------------------------------------ commands
    @property
    def command(self) -> WalkCommand:
        return self._command

    def walk_towards(self, target_xy_m: tuple[float, float] | np.ndarray, slowdown: float = 1.0) -> None:
        """Run towards a point for the next control period (skills call this every tick)."""
        self._orbit = None
        self._command = WalkCommand((float(target_xy_m[0]), float(target_xy_m[1])), slowdown)

    def orbit(self, centre_xy_m: tuple[float, float] | np.ndarray, radius_m: float = 1.5) -> None:
        """Circle slowly around a point until another command: the safe gait (it cannot stand still)."""
        if not 0.5 <= radius_m <= 10.0:
            raise ConfigError(f"orbit radius {radius_m!r} out of range; accepted: [0.5, 10] m")
        centre = np.array([float(centre_xy_m[0]), float(centre_xy_m[1])])
        x, y, _ = self.torso_position()
        yaw = self.yaw_rad()
        # Circle the way the humanoid is already turning towards: keep the centre on its inside.
        to_centre = centre - np.array([x, y])
        side = math.cos(yaw) * to_centre[1] - math.sin(yaw) * to_centre[0]
        self._orbit = _Orbit(centre, radius_m, 1.0 if side >= 0 else -1.0)
        self._command = self._orbit_command(self._orbit)

    def hold_gait(self) -> None:
        """The safe gait after a skill: orbit a point beside the humanoid, so it circles on the spot."""
        x, y, _ = self.torso_position()
        yaw = self.yaw_rad()
        radius = ORBIT_RADIUS_M
        centre = (x - radius * math.sin(yaw), y + radius * math.cos(yaw))  # to its left
        self.orbit(centre, radius)

    def _orbit_command(self, orbit: _Orbit) -> WalkCommand:
        x, y, _ = self.torso_position()
        offset = np.array([x, y]) - orbit.centre_m
        angle = math.atan2(offset[1], offset[0]) + orbit.direction * ORBIT_LEAD_RAD
        target = orbit.centre_m + orbit.radius_m * np.array([math.cos(angle), math.sin(angle)])
        return WalkCommand((float(target[0]), float(target[1])), ORBIT_SLOWDOWN)

    # ------------------------------------------------------------------ carrying
    def held_object(self) -> str | None:
        return self._held

    def distance_to(self, name: str) -> float:
        """Horizontal distance [m] from the torso to an object or place (a line: to x = line)."""
        x, y, _ = self.torso_position()
        if name in self._places and self._places[name].kind == "line":
            return max(0.0, float(self._places[name].xy_m[0] - x))
        target = self.position_of(name)
        return float(math.hypot(target[0] - x, target[1] - y))

    def attach(self, name: str) -> bool:
        """The assistant pick: attach ``name`` to the hands, or miss with ``pick_fail_prob``."""
        rng = self._require_reset()
        self.check_object(name)
        if self._held is not None:
            raise WorldError(f"cannot pick {name!r}: already holding {self._held!r}")
        if rng.random() < self.config.pick_fail_prob:
            self._record("pick_failure", name, f"the pick of {name} missed")
            return False
        self._held = name
        body = self._objects[name].body
        p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=self._cid)
        self._carry(name)
        return True

    def place_held(self, receptacle: str) -> str:
        """The assistant put-down: set the carried object on a free spot of ``receptacle``."""
        self._require_reset()
        place = self.check_place(receptacle)
        if self._held is None:
            raise WorldError(f"cannot put anything on {receptacle!r}: the hands are empty")
        name = self._held
        spec = self._objects[name].spec
        self._release(name)
        offset = self._free_spot(place, name)
        position = (
            place.xy_m[0] + offset[0],
            place.xy_m[1] + offset[1],
            place.top_z_m + spec.half_extents_m[2] + 0.002,
        )
        cid = self._cid
        p.resetBasePositionAndOrientation(
            self._objects[name].body, position, (0, 0, 0, 1), physicsClientId=cid
        )
        p.resetBaseVelocity(self._objects[name].body, (0, 0, 0), (0, 0, 0), physicsClientId=cid)
        return name

    def _free_spot(self, place: PlaceSpec, placing: str) -> tuple[float, float]:
        """The first spot of a 3 × 3 grid on the receptacle that no other object occupies."""
        others = [self.position_of(o)[:2] for o in self._objects if o != placing]
        for dx, dy in PLACE_SPOTS_M:
            spot = np.array([place.xy_m[0] + dx, place.xy_m[1] + dy])
            if all(np.linalg.norm(spot - other) > PLACE_SPACING_M for other in others):
                return (dx, dy)
        return (0.0, 0.0)

    def drop_held(self, reason: str = "dropped") -> None:
        """Let go of the carried object: it falls to the floor beside the humanoid."""
        name = self._held
        if name is None:
            return
        self._release(name)
        yaw = self.yaw_rad()
        velocity = self.torso_velocity()
        sideways = DROP_SPEED_M_S * np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        p.resetBaseVelocity(
            self._objects[name].body, (velocity + sideways).tolist(), (0, 0, 0), physicsClientId=self._cid
        )
        self._record("drop", name, f"{name} {reason}")

    def _release(self, name: str) -> None:
        body = self._objects[name].body
        p.setCollisionFilterGroupMask(body, -1, 1, -1, physicsClientId=self._cid)
        for link in range(-1, p.getNumJoints(self._robot, physicsClientId=self._cid)):
            p.setCollisionFilterPair(self._robot, body, link, -1, 0, physicsClientId=self._cid)
        self._held = None

    def _carry(self, name: str) -> None:
        x, y, z = self.torso_position()
        yaw = self.yaw_rad()
        dx, dy, dz = CARRY_OFFSET_M
        position = (
            x + dx * math.cos(yaw) - dy * math.sin(yaw),
            y + dx * math.sin(yaw) + dy * math.cos(yaw),
            z + dz,
        )
        orientation = p.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=self._cid)
        body = self._objects[name].body
        p.resetBasePositionAndOrientation(body, position, orientation, physicsClientId=self._cid)
        p.resetBaseVelocity(body, self.torso_velocity().tolist(), (0, 0, 0), physicsClientId=self._cid)

    # ------------------------------------------------------------------ names and positions
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._objects) if self._rng is not None else tuple(o.name for o in self.config.objects)

    def place_names(self) -> tuple[str, ...]:
        return tuple(self._places)

    def place(self, name: str) -> PlaceSpec:
        return self.check_place(name)

    def check_object(self, name: str) -> str:
        if name not in self.object_names():
            raise UnknownNameError(f"unknown object {name!r}; known objects: {list(self.object_names())}")
        return name

    def check_place(self, name: str) -> PlaceSpec:
        if name not in self._places:
            raise UnknownNameError(f"unknown place {name!r}; known places: {list(self._places)}")
        return self._places[name]

    def check_name(self, name: str) -> str:
        """``name`` if it is an object or a place of this world, else :class:`UnknownNameError`."""
        if name not in self._places and name not in self.object_names():
            raise UnknownNameError(
                f"unknown name {name!r}; objects: {list(self.object_names())}, places: {list(self._places)}"
            )
        return name

    def position_of(self, name: str) -> np.ndarray:
        """Centre of an object, or of a place at its top [m]."""
        self._require_reset()
        if name in self._places:
            place = self._places[name]
            return np.array([place.xy_m[0], place.xy_m[1], place.top_z_m])
        body = self._objects[self.check_object(name)].body
        position, _ = p.getBasePositionAndOrientation(body, physicsClientId=self._cid)
        return np.array(position)

    def object_half_extents(self, name: str) -> tuple[float, float, float]:
        return self._objects[self.check_object(name)].spec.half_extents_m

    def obstacles(self) -> list[tuple[str, np.ndarray, float]]:
        """Obstacles so far: (name, centre xy [m], yaw [rad])."""
        return [(o.name, o.centre_m.copy(), o.yaw_rad) for o in self._obstacles]

    def collisions(self) -> list[str]:
        """Obstacles the humanoid has touched."""
        return [o.name for o in self._obstacles if o.hit]

    def describable_constraints(self) -> list[Constraint]:
        """Sentences a scene description may state: what is held, where objects are, the path."""
        sentences = [f"The robot is holding the {o}" for o in self.object_names()]
        receptacles = [s.name for s in self.config.places if s.kind != "line"]
        sentences += [f"The {o} is on the {r}" for o in self.object_names() for r in receptacles]
        if self._obstacles or self._pending.obstacle_x_m:
            sentences.append("There is no obstacle in front")
        return [Constraint(s) for s in sentences]

    # ------------------------------------------------------------------ camera
    def render_rgb(self) -> np.ndarray:
        """First-person head camera, (H, W, 3) uint8, TinyRenderer."""
        self._require_reset()
        cid = self._cid
        size = self.config.camera_size_px
        x, y, z = self.torso_position()
        yaw = self.yaw_rad()
        pitch = math.radians(CAMERA_PITCH_DEG)
        eye = (x + 0.12 * math.cos(yaw), y + 0.12 * math.sin(yaw), z + 0.25)
        look = (
            eye[0] + math.cos(yaw) * math.cos(pitch),
            eye[1] + math.sin(yaw) * math.cos(pitch),
            eye[2] + math.sin(pitch),
        )
        view = p.computeViewMatrix(eye, look, (0, 0, 1), physicsClientId=cid)
        projection = p.computeProjectionMatrixFOV(CAMERA_FOV_DEG, 1.0, 0.1, 30.0, physicsClientId=cid)
        _, _, rgba, _, _ = p.getCameraImage(
            size,
            size,
            view,
            projection,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=cid,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()

    def observe(self) -> HumanoidObservation:
        self._require_reset()
        return HumanoidObservation(self)

    # ------------------------------------------------------------------ helpers
    def _record(self, kind: str, obj: str, description: str) -> None:
        self.disturbances.append(Disturbance(round(self.time_s, 6), kind, obj, description))

    def _require_connected(self) -> None:
        if not self._connected:
            raise WorldError("this HumanoidWorld is closed; create a new one")

    def _require_reset(self) -> np.random.Generator:
        self._require_connected()
        if self._rng is None:
            raise WorldError("call HumanoidWorld.reset(rng) before using the world")
        return self._rng

    def info(self) -> dict[str, Any]:
        x, y, z = self.torso_position()
        return {"t_s": self.time_s, "torso_m": (x, y, z), "held": self._held, "fallen": self._fallen}

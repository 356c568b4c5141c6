"""Humanoid world: ``humanoid_symmetric.xml`` running on a trained policy, with places, carried
objects and obstacles that appear ahead, in pybullet.

Frames: world frame, ground plane z = 0, the humanoid starts at the origin facing +x. Physics
follows the policy's training set-up: one control period of 0.0165 s is one ``stepSimulation``
call of 4 substeps, 5 solver iterations, contact ERP 0.9, ground friction 0.8. Every random draw
comes from the generator given to :meth:`HumanoidWorld.reset`, through one stream per kind
(initial joints, drops, pick failures); every pybullet call passes this world's ``physicsClientId``.

The policy cannot stand still, so the humanoid is always running somewhere: skills set a
:class:`~robots.locomotion.WalkCommand` each period, and when none is active the world keeps the
last *orbit* (a slow circle around a fixed point), the gait this world calls safe.

Objects are carried by an assistant primitive, as the paper did in simulation: a carried object
follows a point in front of the chest kinematically (it does not load the gait) and falls under
physics when dropped. Tables are receptacles for objects but do not collide with the humanoid,
which must keep running around them while it picks or puts down.

The constants and scene specs live in :mod:`robots.humanoid_config`, the scene building in
:mod:`robots.humanoid_scene_builder`, the cameras and the observation in
:mod:`robots.humanoid_views`; they are re-exported here for the code that imports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p

from doremi_bt.errors import ConfigError, UnknownNameError, WorldError
from doremi_bt.plan import Constraint
from doremi_bt.world import Disturbance
from robots.humanoid_carry import CarriedObject, CarryAssistant, Torso
from robots.humanoid_config import (
    CONTROL_DT_S,
    DISTURBANCE_KINDS,
    FALL_Z_M,
    INITIAL_JOINT_NOISE_RAD,
    OBSTACLE_AHEAD_M,
    OBSTACLE_HALF_M,
    OBSTACLE_SIDE_SENTENCES,
    PLACE_KINDS,
    RUN_UP_ATTEMPTS,
    RUN_UP_S,
    STAND_Z_M,
    TABLE_HALF_M,
    ZONE_HALF_M,
    HumanoidWorldConfig,
    ObjectSpec,
    PlaceSpec,
    Schedule,
)
from robots.humanoid_gait import Orbit
from robots.humanoid_scene_builder import (
    HumanoidBody,
    configure_physics,
    load_humanoid,
    make_ground,
    make_object,
    make_obstacle,
    make_place,
)
from robots.humanoid_views import HumanoidCameras, HumanoidObservation
from robots.locomotion import (
    ACTION_DIM,
    JOINT_POWER,
    TORQUE_SCALE,
    HumanoidState,
    LocomotionPolicy,
    WalkCommand,
)
from robots.policy_loading import load_policy
from robots.pybullet_world import PybulletWorld

__all__ = [
    "CONTROL_DT_S",
    "DISTURBANCE_KINDS",
    "FALL_Z_M",
    "OBSTACLE_HALF_M",
    "PLACE_KINDS",
    "TABLE_HALF_M",
    "ZONE_HALF_M",
    "Disturbance",
    "HumanoidObservation",
    "HumanoidWorld",
    "HumanoidWorldConfig",
    "ObjectSpec",
    "PlaceSpec",
]


@dataclass(frozen=True)
class _HumanoidStreams:
    """One generator per kind of draw, spawned in this order (see :mod:`robots.random_streams`)."""

    joint_noise: np.random.Generator  # the start offsets of every run-up attempt
    drops: np.random.Generator  # carried-object drops, one draw per control period while carrying
    pick_failures: np.random.Generator


@dataclass
class _Obstacle:
    name: str
    body: int
    centre_m: np.ndarray
    yaw_rad: float
    hit: bool = False


class HumanoidWorld(HumanoidCameras, PybulletWorld[_HumanoidStreams]):
    """The humanoid, its places, objects and obstacles. Call :meth:`reset` before anything else."""

    control_dt_s: float = CONTROL_DT_S

    def __init__(self, config: HumanoidWorldConfig | None = None) -> None:
        self.config = config or HumanoidWorldConfig()
        self.policy: LocomotionPolicy = load_policy(self.config.policy)
        super().__init__(self.config.gui)
        self._places = {s.name: s for s in self.config.places}
        self._objects: dict[str, CarriedObject] = {}
        self._body = HumanoidBody()
        self._ground = -1
        self._torques = np.asarray(JOINT_POWER, dtype=float) * TORQUE_SCALE
        self._feet_contact = (0.0, 0.0)
        self._command = WalkCommand((1000.0, 0.0))
        self._fallen = False
        self.falls = 0  # falls since the episode's time 0 (the humanoid may get up again)
        self.run_up_attempts = 0
        self._start_episode(Schedule())

    def _start_episode(self, pending: Schedule) -> None:
        """Time zero: nothing carried, no obstacle yet, no disturbance; ``pending`` events to come."""
        self.disturbances: list[Disturbance] = []
        self._step_index = 0
        self._obstacles: list[_Obstacle] = []
        self._orbit: Orbit | None = None
        self._carrier = CarryAssistant(self._cid, self._body.robot, self._objects)
        self._pending = pending
        self.falls = 0
        self._forget_views()

    # ------------------------------------------------------------------ lifecycle
    def __repr__(self) -> str:
        if not self._is_reset:
            return f"HumanoidWorld(places={list(self._places)}, not reset)"
        x, y, _ = self.torso_position()
        return (
            f"HumanoidWorld(t={self.time_s:.2f} s, torso at ({x:.1f}, {y:.1f}) m, "
            f"holding={self._carrier.held!r}, fallen={self._fallen})"
        )

    def reset(self, rng: np.random.Generator) -> None:
        """Rebuild the scene; the humanoid starts at the origin facing +x with noisy joints, running."""
        streams = self._spawn_streams(rng, _HumanoidStreams)
        cid = self._cid
        with self._rebuilding():
            configure_physics(cid)
            self._ground = make_ground(cid)
            self._body = load_humanoid(cid)
            robot = self._body.robot
            for place in self.config.places:
                make_place(cid, robot, place)
            self._objects = {
                spec.name: CarriedObject(make_object(cid, robot, spec, self._places[spec.on]), spec)
                for spec in self.config.objects
            }
            self._start_episode(Schedule())
            self._run_up(streams)
            # Sim time starts after the run-up; so do the scheduled obstacles and drops.
            self._start_episode(Schedule(sorted(self.config.obstacle_at_x_m), sorted(self.config.drop_at_s)))

    def _run_up(self, streams: _HumanoidStreams) -> None:
        """Start the gait: noisy joints, then run straight ahead for :data:`RUN_UP_S`.

        The policy cannot stand still, so an episode starts with the humanoid already running.
        A run-up that ends in a fall (~5% of draws here) is redrawn from the same stream.
        """
        cid = self._cid
        for attempt in range(1, RUN_UP_ATTEMPTS + 1):
            p.resetBasePositionAndOrientation(
                self._body.robot, self._body.start_position, self._body.start_orientation, physicsClientId=cid
            )
            p.resetBaseVelocity(self._body.robot, (0, 0, 0), (0, 0, 0), physicsClientId=cid)
            for j in self._body.joints:
                noise = streams.joint_noise.uniform(-INITIAL_JOINT_NOISE_RAD, INITIAL_JOINT_NOISE_RAD)
                p.resetJointState(self._body.robot, j, noise, 0.0, physicsClientId=cid)
            self._feet_contact = (0.0, 0.0)
            self._fallen = False
            self.falls = 0
            for _ in range(round(RUN_UP_S / CONTROL_DT_S)):
                self.walk_towards((1000.0, 0.0))
                self._step_once(streams.drops)
            if not self.falls:
                self.run_up_attempts = attempt
                return
        raise WorldError(f"the humanoid fell in each of {RUN_UP_ATTEMPTS} run-ups; check the policy")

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
        streams = self._require_reset()
        count = 1
        if dt_s is not None:
            ratio = dt_s / CONTROL_DT_S
            count = round(ratio)
            if count < 1 or abs(ratio - count) > 1e-6:
                raise ConfigError(f"step(dt_s={dt_s!r}): accepted: a positive multiple of {CONTROL_DT_S} s")
        for _ in range(count):
            self._step_once(streams.drops)

    def _step_once(self, drops: np.random.Generator) -> None:
        cid = self._cid
        if self._orbit is not None:
            self._command = self._orbit.command(self.torso_position()[:2])
        action = np.asarray(self.policy.act(self.state(), self._command), dtype=float)
        if action.shape != (ACTION_DIM,):
            raise WorldError(f"the locomotion policy returned shape {action.shape}; expected ({ACTION_DIM},)")
        # A fallen humanoid keeps acting: the policy was trained to get up after a fall.
        torques = self._torques * np.clip(action, -1.0, 1.0)
        p.setJointMotorControlArray(
            self._body.robot,
            self._body.joints,
            p.TORQUE_CONTROL,
            forces=torques.tolist(),
            physicsClientId=cid,
        )
        # A carried object may fall: one draw per control step, probability p·dt.
        drop_chance = self.config.drop_prob_per_s * CONTROL_DT_S
        if self._carrier.held is not None and drop_chance > 0.0 and drops.random() < drop_chance:
            self.drop_held("slipped from the hands")
        for _ in range(self._pending.due_drops(self.time_s)):
            if self._carrier.held is not None:
                self.drop_held("knocked out of the hands (scripted)")
            else:
                self._record("drop", "(carried)", "scripted drop", "nothing was carried")
        p.stepSimulation(physicsClientId=cid)
        self._step_index += 1
        self._forget_views()
        self._feet_contact = tuple(  # type: ignore[assignment]
            1.0
            if p.getContactPoints(self._body.robot, self._ground, linkIndexA=f, physicsClientId=cid)
            else 0.0
            for f in self._body.feet
        )
        if self._carrier.held is not None:
            self._carrier.follow(self._torso())
        self._check_events()

    def _check_events(self) -> None:
        cid = self._cid
        x, y, z = self.torso_position()
        if not self._fallen and z < FALL_Z_M:
            self._fallen = True
            self.falls += 1
            self._record("fall", "humanoid", f"the humanoid fell at ({x:.1f}, {y:.1f}) m")
            if self._carrier.held is not None:
                self.drop_held("fell with the humanoid")
        elif self._fallen and z > STAND_Z_M:
            self._fallen = False  # up again (not a disturbance: the plan asked for it)
        for _ in range(self._pending.due_obstacles(x)):
            self._spawn_obstacle()
        for obstacle in self._obstacles:
            if not obstacle.hit and p.getContactPoints(self._body.robot, obstacle.body, physicsClientId=cid):
                obstacle.hit = True
                self._record("collision", obstacle.name, f"the humanoid ran into {obstacle.name}")

    def _spawn_obstacle(self) -> None:
        x, y, _ = self.torso_position()
        yaw = self.yaw_rad()
        centre = np.array([x + OBSTACLE_AHEAD_M * math.cos(yaw), y + OBSTACLE_AHEAD_M * math.sin(yaw)])
        name = f"obstacle {len(self._obstacles) + 1}"
        body = make_obstacle(self._cid, centre, yaw)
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
        position, orientation = p.getBasePositionAndOrientation(self._body.robot, physicsClientId=cid)
        velocity, _ = p.getBaseVelocity(self._body.robot, physicsClientId=cid)
        joints = p.getJointStates(self._body.robot, self._body.joints, physicsClientId=cid)
        return HumanoidState(
            torso_position_m=tuple(position),  # type: ignore[arg-type]
            torso_rpy_rad=tuple(p.getEulerFromQuaternion(orientation, physicsClientId=cid)),  # type: ignore[arg-type]
            torso_velocity_m_s=tuple(velocity),  # type: ignore[arg-type]
            joint_positions_rad=np.array([s[0] for s in joints]),
            joint_velocities_rad_s=np.array([s[1] for s in joints]),
            joint_lower_rad=self._body.lower_rad,
            joint_upper_rad=self._body.upper_rad,
            feet_contact=self._feet_contact,
        )

    def torso_position(self) -> np.ndarray:
        self._require_reset()
        position, _ = p.getBasePositionAndOrientation(self._body.robot, physicsClientId=self._cid)
        return np.array(position)

    def yaw_rad(self) -> float:
        self._require_reset()
        _, orientation = p.getBasePositionAndOrientation(self._body.robot, physicsClientId=self._cid)
        return float(p.getEulerFromQuaternion(orientation, physicsClientId=self._cid)[2])

    def torso_velocity(self) -> np.ndarray:
        self._require_reset()
        velocity, _ = p.getBaseVelocity(self._body.robot, physicsClientId=self._cid)
        return np.array(velocity)

    @property
    def fallen(self) -> bool:
        """Whether the humanoid is down now: its torso dropped below :data:`FALL_Z_M` and has not
        come back above :data:`STAND_Z_M` since (``falls`` counts the falls)."""
        return self._fallen

    @property
    def pending_disturbances(self) -> list[Disturbance]:
        """The scripted drops still to come (``t_s`` when due) and the obstacles not yet passed
        (``t_s`` now: they are due by position, not time)."""
        return self._pending.pending(self.time_s)

    def set_joint_state(self, positions_rad: np.ndarray, velocities_rad_s: np.ndarray) -> None:
        """Put the policy's 17 joints at given positions and speeds (for tests of the observation)."""
        self._require_reset()
        for j, q, qd in zip(self._body.joints, positions_rad, velocities_rad_s, strict=True):
            p.resetJointState(self._body.robot, j, float(q), float(qd), physicsClientId=self._cid)
        self._forget_views()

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
        p.resetBasePositionAndOrientation(self._body.robot, position_m, orientation, physicsClientId=cid)
        p.resetBaseVelocity(self._body.robot, linearVelocity=velocity_m_s, physicsClientId=cid)
        self._forget_views()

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
        centre = np.array([float(centre_xy_m[0]), float(centre_xy_m[1])])
        self._orbit = Orbit.around(centre, radius_m, self.torso_position()[:2], self.yaw_rad())
        self._command = self._orbit.command(self.torso_position()[:2])

    def hold_gait(self) -> None:
        """The safe gait after a skill: orbit a point beside the humanoid, so it circles on the spot."""
        self._orbit = Orbit.beside(self.torso_position()[:2], self.yaw_rad())
        self._command = self._orbit.command(self.torso_position()[:2])

    # ------------------------------------------------------------------ carrying
    def held_object(self) -> str | None:
        return self._carrier.held

    def distance_to(self, name: str) -> float:
        """Horizontal distance [m] from the torso to an object or place (a line: to x = line)."""
        x, y, _ = self.torso_position()
        if name in self._places and self._places[name].kind == "line":
            return max(0.0, float(self._places[name].xy_m[0] - x))
        target = self.position_of(name)
        return float(math.hypot(target[0] - x, target[1] - y))

    def object_speed(self, name: str) -> float:
        """[m/s] how fast ``name`` moves (0 at rest; a carried one moves with the torso)."""
        return self._carrier.speed_of(self.check_object(name))

    def attach(self, name: str) -> bool:
        """The assistant pick: attach ``name`` to the hands, or miss with ``pick_fail_prob``."""
        pick_failures = self._require_reset().pick_failures
        self.check_object(name)
        if self._carrier.held is not None:
            raise WorldError(f"cannot pick {name!r}: already holding {self._carrier.held!r}")
        if pick_failures.random() < self.config.pick_fail_prob:
            self._record("pick_failure", name, f"the pick of {name} missed")
            return False
        self._carrier.lift(name, self._torso())
        self._forget_views()
        return True

    def place_held(self, receptacle: str) -> str:
        """The assistant put-down: set the carried object on a free spot of ``receptacle``."""
        self._require_reset()
        place = self.check_place(receptacle)
        if self._carrier.held is None:
            raise WorldError(f"cannot put anything on {receptacle!r}: the hands are empty")
        self._forget_views()  # the object is set down below, before anything renders again
        return self._carrier.set_down(place)

    def drop_held(self, reason: str = "dropped") -> None:
        """Let go of the carried object: it falls to the floor beside the humanoid."""
        name = self._carrier.let_fall(self._torso())
        self._forget_views()
        if name is not None:
            self._record("drop", name, f"{name} {reason}")

    def _torso(self) -> Torso:
        return Torso(self.torso_position(), self.yaw_rad(), self.torso_velocity())

    # ------------------------------------------------------------------ names and positions
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._objects) if self._is_reset else tuple(o.name for o in self.config.objects)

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
        sentences = ["The robot is standing"]
        sentences += [f"The robot is holding the {o}" for o in self.object_names()]
        receptacles = [s.name for s in self.config.places if s.kind != "line"]
        sentences += [f"The {o} is on the {r}" for o in self.object_names() for r in receptacles]
        if self._obstacles or self._pending.obstacle_x_m:
            sentences += ["There is no obstacle in front", *OBSTACLE_SIDE_SENTENCES]
        return [Constraint(s) for s in sentences]

    # ------------------------------------------------------------------ helpers
    def _record(self, kind: str, obj: str, description: str, skipped: str = "") -> None:
        self.disturbances.append(Disturbance(round(self.time_s, 6), kind, obj, description, skipped))

    def info(self) -> dict[str, Any]:
        x, y, z = self.torso_position()
        return {"t_s": self.time_s, "torso_m": (x, y, z), "held": self._carrier.held, "fallen": self._fallen}

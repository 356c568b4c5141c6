"""Tabletop world: a UR5 with a suction tool, coloured 4 cm blocks and a fixture, in pybullet.

Frames: everything is in the robot-base frame; the table top is the plane z = 0 and the robot base
sits on it at the origin. Physics runs at 240 Hz; :meth:`ArmWorld.step` advances one control
period (``control_dt_s``, 12 substeps by default). Every random draw comes from the generator given
to :meth:`ArmWorld.reset`, through one stream per kind (layout, drops, knocks, place noise); every
pybullet call passes this world's ``physicsClientId``.

The constants and :class:`ArmWorldConfig` live in :mod:`robots.arm_config`, the scene building in
:mod:`robots.arm_scene_builder`, the camera and the blocks' colours in :mod:`robots.arm_camera`;
the constants are re-exported here for the code that imports them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from doremi_bt.errors import ConfigError, UnknownNameError, WorldError
from doremi_bt.plan import Constraint
from doremi_bt.world import Disturbance
from robots.arm_camera import ArmCamera
from robots.arm_config import (
    ARM_FORCES_N_M,
    ARM_POSITION_GAIN,
    ARM_VELOCITY_GAIN,
    BLOCK_COLORS,
    BLOCK_HALF_M,
    CAMERA_EYE_M,
    CAMERA_FOV_DEG,
    CAMERA_SIZE_PX,
    CAMERA_TARGET_M,
    DISTURBANCE_KINDS,
    FIXTURE_HALF_M,
    FIXTURE_NAME,
    FIXTURE_TOP_Z_M,
    HOME_Q,
    KNOCK_KINDS,
    LAYOUT_X_M,
    LAYOUT_Y_M,
    PHYSICS_HZ,
    TABLE_TOP_Z_M,
    TABLE_X_M,
    TABLE_Y_M,
    TOOL_DOWN_ROTATION,
    WORKSPACE_X_M,
    WORKSPACE_Y_M,
    ArmWorldConfig,
)
from robots.arm_knocks import Knock, fire_knock, tower_of
from robots.arm_scene_builder import (
    ArmScene,
    build_scene,
    configure_physics,
    place_layout,
    sample_layout,
)
from robots.arm_suction import SuctionCup
from robots.assets import ur5_assets
from robots.ik import IKSolver, Pose, make_ik
from robots.pybullet_world import CameraObservation, CameraView, PybulletWorld

__all__ = [  # the constants are re-exported for the code that imports them from here
    "BLOCK_COLORS",
    "BLOCK_HALF_M",
    "CAMERA_SIZE_PX",
    "DISTURBANCE_KINDS",
    "FIXTURE_HALF_M",
    "FIXTURE_NAME",
    "FIXTURE_TOP_Z_M",
    "HOME_Q",
    "KNOCK_KINDS",
    "LAYOUT_X_M",
    "LAYOUT_Y_M",
    "PHYSICS_HZ",
    "TOOL_DOWN_ROTATION",
    "WORKSPACE_X_M",
    "WORKSPACE_Y_M",
    "ArmObservation",
    "ArmWorld",
    "ArmWorldConfig",
    "Disturbance",
]


@dataclass(frozen=True)
class _ArmStreams:
    """One generator per kind of draw, spawned in this order (see :mod:`robots.random_streams`)."""

    layout: np.random.Generator
    drops: np.random.Generator  # held-block drops, one draw per control step while holding
    knocks: np.random.Generator  # push and topple directions
    place_noise: np.random.Generator


class ArmObservation(CameraObservation):
    """What the world looks like now; ``.rgb`` renders the third-person camera on first access."""


class ArmWorld(ArmCamera, PybulletWorld[_ArmStreams]):
    """UR5 + suction tabletop world. Call :meth:`reset` before anything else."""

    def __init__(self, config: ArmWorldConfig | None = None) -> None:
        self.config = config or ArmWorldConfig()
        self.ik: IKSolver = make_ik(self.config.ik)
        self._assets = ur5_assets()
        super().__init__(self.config.gui)
        self._block_names: tuple[str, ...] = tuple(f"{c} block" for c in self.config.block_colors)
        self._object_names = self._block_names + ((FIXTURE_NAME,) if self.config.fixture else ())
        self._known = frozenset(self._object_names)
        self._scene = ArmScene()
        self._built_state: int | None = None  # pybullet's saved state of the built scene
        self._camera = CameraView(
            CAMERA_EYE_M, CAMERA_TARGET_M, CAMERA_FOV_DEG, 0.05, 5.0, self.config.camera_size_px
        )
        self._start_episode()

    def _start_episode(self) -> None:
        """Time zero, arm at home, nothing held, scheduled, or disturbed yet."""
        self.disturbances: list[Disturbance] = []
        self._sub_count = 0  # physics steps since reset
        self._step_index = 0  # control steps since reset
        self._changed()  # nothing measured or rendered before survives a reset
        self._suction = SuctionCup(self._cid, self._scene)
        self._knocks: list[Knock] = []
        self._drops: list[float] = []  # [s] scripted drop times
        self._q_target = HOME_Q.copy()
        self._qd_target = np.zeros(6)

    def _changed(self) -> None:
        """The physics state changed (a sub-step, a teleport, a reset): forget what was measured
        and rendered of the old one. Between changes, poses are read and the camera rendered once
        however many ask (the tree's conditions, the ground truth, the detector, the frame log)."""
        self._tool_pose: Pose | None = None
        self._poses: dict[str, Pose] = {}
        self._bases: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {}  # see _base
        self._rgb: np.ndarray | None = None  # read-only: shared by every asker of this state

    # ------------------------------------------------------------------ lifecycle
    def __repr__(self) -> str:
        state = f"t={self.time_s:.2f} s, holding={self._suction.held!r}" if self._is_reset else "not reset"
        return f"ArmWorld(blocks={list(self._block_names)}, ik={self.config.ik!r}, {state})"

    def close(self) -> None:
        """Disconnect (idempotent); nothing measured before answers for a closed world."""
        super().close()
        self._changed()

    @property
    def control_dt_s(self) -> float:
        """[s] one control period: what :meth:`step` advances by default."""
        return self.config.control_dt_s

    def reset(self, rng: np.random.Generator) -> None:
        """A new scene with a random layout drawn from ``rng``; arm at :data:`HOME_Q`.

        The first reset builds the scene and keeps its state; a later one restores that state and
        moves the objects to the new layout. Both end in the same state, to the byte (a built
        scene is moved to its layout too), and restoring skips the URDF loads that were a tenth of
        a reused world's episode."""
        streams = self._spawn_streams(rng, _ArmStreams)
        layout = sample_layout(streams.layout, self._block_names, self.config.fixture)
        cid = self._cid
        if self._built_state is None:
            with self._rebuilding():
                configure_physics(cid)
                colours = self.config.block_colors
                self._scene = build_scene(cid, self._assets, self._block_names, colours, layout)
            self._built_state = p.saveState(physicsClientId=cid)
        else:
            self._suction.release()  # its constraint is not part of the saved state
            self._paint_named_colours()
            p.restoreState(stateId=self._built_state, physicsClientId=cid)
        place_layout(cid, self._scene, layout)
        self._start_episode()

    def describable_constraints(self) -> tuple[Constraint, ...]:
        """What a scene description states of each block (Inner Monologue's "Scene: ..."): whether
        it is held, on which other block, in the fixture, on the table; a detector answers each."""
        blocks = self._block_names
        sentences = [f"The robot is holding {b}" for b in blocks]
        sentences += [f"The {a} is on the {b}" for a in blocks for b in blocks if a != b]
        if self.config.fixture:
            sentences += [f"The {b} is in the {FIXTURE_NAME}" for b in blocks]
        sentences += [f"The {b} is on the table" for b in blocks]
        return tuple(Constraint(s) for s in sentences)

    # ------------------------------------------------------------------ stepping
    @property
    def time_s(self) -> float:
        """Sim time since the last reset [s]."""
        return self._sub_count / PHYSICS_HZ

    @property
    def step_index(self) -> int:
        """Number of :meth:`step` calls since the last reset."""
        return self._step_index

    def step(self, dt_s: float | None = None) -> None:
        """Advance ``dt_s`` (default one control period; a multiple of 1/240 s)."""
        streams = self._require_reset()
        if dt_s is None:
            n_sub = self.config.substeps
            dt_s = self.config.control_dt_s
        else:
            n_float = dt_s * PHYSICS_HZ
            n_sub = round(n_float)
            if n_sub < 1 or abs(n_float - n_sub) > 1e-6:
                raise ConfigError(f"step(dt_s={dt_s!r}): accepted: a positive multiple of 1/{PHYSICS_HZ} s")
        cid, robot = self._cid, self._scene.robot
        p.setJointMotorControlArray(
            robot,
            self._scene.joints,
            p.POSITION_CONTROL,
            targetPositions=self._q_target.tolist(),
            targetVelocities=self._qd_target.tolist(),
            forces=ARM_FORCES_N_M,
            positionGains=(ARM_POSITION_GAIN,) * 6,
            velocityGains=(ARM_VELOCITY_GAIN,) * 6,
            physicsClientId=cid,
        )
        # A held block may fall: one draw per control step, probability p·dt.
        if (
            self._suction.held is not None
            and self.config.drop_prob_per_s > 0.0
            and streams.drops.random() < self.config.drop_prob_per_s * dt_s
        ):
            self._drop_held()
        while self._drops and self._drops[0] <= self.time_s + 1e-9:
            self._drops.pop(0)
            if self._suction.held is None:
                self.record_disturbance(
                    "drop", "", "scripted drop of the held block skipped", "nothing was held"
                )
            else:
                self._drop_held()
        for _ in range(n_sub):
            while self._knocks and self._knocks[0].at_s <= self.time_s + 1e-9:
                fire_knock(self, self._knocks.pop(0), streams.knocks)
            p.stepSimulation(physicsClientId=cid)
            self._sub_count += 1
            self._changed()  # a knock due mid-step reads the poses of this sub-step
            if self._suction.on and self._suction.held is None:
                self._suction.try_attach()
        self._step_index += 1

    # ------------------------------------------------------------------ arm
    def arm_joint_positions(self) -> np.ndarray:
        """Measured joint positions [rad], shape (6,)."""
        self._require_reset()
        states = p.getJointStates(self._scene.robot, self._scene.joints, physicsClientId=self._cid)
        return np.array([s[0] for s in states])

    def arm_joint_velocities(self) -> np.ndarray:
        """Measured joint velocities [rad/s], shape (6,)."""
        self._require_reset()
        states = p.getJointStates(self._scene.robot, self._scene.joints, physicsClientId=self._cid)
        return np.array([s[1] for s in states])

    def set_arm_targets(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Joint position targets [rad] (and feed-forward velocities [rad/s]) for the next step."""
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise ConfigError(f"arm targets need 6 joint positions [rad], got shape {q.shape}")
        self._q_target = np.clip(q, self.ik.lower, self.ik.upper)
        self._qd_target = np.zeros(6) if qd is None else np.asarray(qd, dtype=float).copy()

    def set_arm_joint_positions(self, q: np.ndarray) -> None:
        """Teleport the arm to joint positions [rad] (at rest) and hold them there."""
        self._require_reset()
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise ConfigError(f"set_arm_joint_positions needs 6 joint positions [rad], got shape {q.shape}")
        q = np.clip(q, self.ik.lower, self.ik.upper)
        for j, value in zip(self._scene.joints, q, strict=True):
            p.resetJointState(self._scene.robot, j, float(value), 0.0, physicsClientId=self._cid)
        self._changed()
        self.set_arm_targets(q)

    def hold_arm(self) -> None:
        """Stop where the arm is now: hold the measured joint positions, zero velocity."""
        self.set_arm_targets(self.arm_joint_positions())

    @property
    def arm_targets(self) -> np.ndarray:
        return self._q_target.copy()

    def tool_pose(self) -> Pose:
        """Measured pose of the suction tip (a Pose: read-only arrays, safe to share)."""
        self._require_reset()
        if self._tool_pose is None:
            state = p.getLinkState(
                self._scene.robot, self._scene.tip, computeForwardKinematics=True, physicsClientId=self._cid
            )
            self._tool_pose = Pose(np.array(state[4]), np.array(state[5]))
        return self._tool_pose

    # ------------------------------------------------------------------ suction
    @property
    def suction_on(self) -> bool:
        return self._suction.on

    def set_suction(self, on: bool) -> None:
        """Switch the suction on (grabs the first block the tip touches) or off (releases)."""
        self._require_reset()
        self._suction.on = bool(on)
        if not on:
            self._suction.release()
        elif self._suction.held is None:
            self._suction.try_attach()

    def held_object(self) -> str | None:
        """Name of the block attached to the suction cup, if any."""
        return self._suction.held

    def attach_to_suction(self, name: str) -> None:
        """Attach block ``name`` to the suction cup where it is now (builds dataset scenes directly).

        The block keeps its pose relative to the tip; place it under the tip first. Suction is
        switched on, as after a pick.
        """
        self._require_reset()
        if not self.is_block(name):
            raise WorldError(f"only blocks can be attached, not {name!r}; blocks: {list(self._block_names)}")
        self._suction.release()
        self._suction.attach(self._scene.bodies[name])
        self._suction.on = True

    def schedule_drop(self, at_s: float) -> None:
        """Drop whatever is held at sim time ``at_s`` (a scripted drop); recorded skipped if nothing is."""
        if not at_s >= 0:
            raise ConfigError(f"schedule_drop(at_s={at_s!r}): accepted: a time >= 0 s")
        self._drops = sorted([*self._drops, float(at_s)])

    def _drop_held(self) -> None:
        held = self._suction.held
        if held is None:
            return
        self._suction.release()
        self._suction.on = False  # the cup lost its seal; it would re-grab the falling block
        self.record_disturbance("drop", held, f"{held} dropped from the suction cup")

    # ------------------------------------------------------------------ objects
    def object_names(self) -> tuple[str, ...]:
        """Blocks (``"<colour> block"``) and, when configured, ``"fixture"``."""
        return self._object_names

    def block_names(self) -> tuple[str, ...]:
        return self._block_names

    def check_name(self, name: str) -> str:
        """Return ``name`` if the world knows it, else raise :class:`UnknownNameError`."""
        if name not in self._known:
            raise UnknownNameError(f"unknown object {name!r}; known objects: {list(self.object_names())}")
        return name

    def is_block(self, name: str) -> bool:
        return self.check_name(name) in self._block_names

    def _body(self, name: str) -> int:
        self.check_name(name)
        self._require_reset()
        return self._scene.bodies[name]

    def object_position(self, name: str) -> np.ndarray:
        """Centre of the object [m] (the fixture: centre of its plate); a copy, the caller's."""
        return self.object_pose(name).position.copy()

    def _base(self, name: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(centre, row-major rotation matrix) as pybullet's floats, read once per physics state."""
        base = self._bases.get(name)
        if base is None:
            pos, orn = p.getBasePositionAndOrientation(self._body(name), physicsClientId=self._cid)
            base = self._bases[name] = (pos, p.getMatrixFromQuaternion(orn))
        return base

    def object_pose(self, name: str) -> Pose:
        """Measured pose (a Pose: read-only arrays, safe to share), once per physics state."""
        pose = self._poses.get(name)
        if pose is None:
            pos, matrix = self._base(name)
            pose = self._poses[name] = Pose(np.array(pos), np.reshape(matrix, (3, 3)))
        return pose

    def object_xyz(self, name: str) -> tuple[float, ...]:
        """Centre of the object [m] as floats: what the ground truth reads every control step."""
        return self._base(name)[0]

    def _half_height(self, name: str) -> float:
        """Half a block's vertical extent in its pose [m] (its rotation's bottom row, in floats)."""
        matrix = self._base(name)[1]
        return BLOCK_HALF_M * (abs(matrix[6]) + abs(matrix[7]) + abs(matrix[8]))

    def set_object_pose(self, name: str, position_m: np.ndarray, orientation_xyzw: np.ndarray) -> None:
        """Teleport an object (at rest) to a pose; for building dataset scenes without physics."""
        body = self._body(name)
        position = np.asarray(position_m, dtype=float).reshape(-1)
        orientation = np.asarray(orientation_xyzw, dtype=float).reshape(-1)
        if position.shape != (3,) or orientation.shape != (4,):
            raise ConfigError(
                f"set_object_pose({name!r}): accepted: a position of 3 values [m] and a quaternion "
                f"(x, y, z, w); got shapes {position.shape} and {orientation.shape}"
            )
        p.resetBasePositionAndOrientation(
            body, position.tolist(), orientation.tolist(), physicsClientId=self._cid
        )
        p.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=self._cid)
        self._changed()

    def object_velocity(self, name: str) -> np.ndarray:
        """Linear velocity [m/s]."""
        lin, _ = p.getBaseVelocity(self._body(name), physicsClientId=self._cid)
        return np.array(lin)

    def set_object_velocity(
        self, name: str, linear_m_s: np.ndarray, angular_rad_s: np.ndarray | None = None
    ) -> None:
        """Set an object's linear velocity (a knock), and its angular velocity when given."""
        spin = {} if angular_rad_s is None else {"angularVelocity": np.asarray(angular_rad_s).tolist()}
        linear = np.asarray(linear_m_s).tolist()
        p.resetBaseVelocity(self._body(name), linearVelocity=linear, physicsClientId=self._cid, **spin)

    def top_z(self, name: str) -> float:
        """Height of the object's highest point [m] (exact for a tilted block)."""
        if not self.is_block(name):
            return FIXTURE_TOP_Z_M
        return self.object_xyz(name)[2] + self._half_height(name)

    def bottom_z(self, name: str) -> float:
        """Height of the object's lowest point [m]."""
        if not self.is_block(name):
            return 0.0
        return self.object_xyz(name)[2] - self._half_height(name)

    # ------------------------------------------------------------------ disturbances
    def schedule_knock(self, obj: str | None, at_s: float, kind: str = "push") -> None:
        """Push ``obj`` sideways, or topple the tower it is part of, at sim time ``at_s``; ``obj``
        None: the top block of the tallest tower when the knock fires. A knock that cannot happen
        then (the block is held, off the table, or a topple of a lone block) is recorded skipped."""
        self._require_reset()
        if kind not in KNOCK_KINDS:
            raise ConfigError(f"knock kind {kind!r} unknown; accepted: {list(KNOCK_KINDS)}")
        if obj is not None and not self.is_block(obj):
            raise WorldError(f"only blocks can be knocked, not {obj!r}; blocks: {list(self._block_names)}")
        if not at_s >= 0.0:
            raise ConfigError(f"knock time at_s={at_s!r}: accepted: a time >= 0 s")
        self._knocks.append(Knock(float(at_s), obj, kind))
        self._knocks.sort(key=lambda k: k.at_s)

    @property
    def pending_disturbances(self) -> list[Disturbance]:
        """Scripted drops and knocks not yet due, in order of their due times (``t_s``)."""
        drops = [Disturbance(t, "drop", "", "scripted drop of the held block scheduled") for t in self._drops]
        return sorted([*drops, *(k.pending() for k in self._knocks)], key=lambda d: d.t_s)

    def off_table(self, name: str) -> str:
        """Why block ``name`` is off the table (below its top, or beyond its edges); "" if it is not."""
        if not self.is_block(name) or self._suction.held == name:
            return ""
        x, y, z = self.object_position(name)
        if z < TABLE_TOP_Z_M:
            return f"{name} is off the table (z = {z:.2f} m)"
        if not (TABLE_X_M[0] <= x <= TABLE_X_M[1] and TABLE_Y_M[0] <= y <= TABLE_Y_M[1]):
            return f"{name} is off the table (x = {x:.2f} m, y = {y:.2f} m, beyond its edge)"
        return ""

    def tower_of(self, obj: str) -> list[str]:
        """``obj`` and the blocks (not held, on the table) stacked in its column, bottom first."""
        return tower_of(self, obj)

    def sample_place_offset(self, obj: str, receptacle: str) -> np.ndarray:
        """Draw the place-noise offset [m] (x, y) for placing ``obj`` on ``receptacle``; recorded."""
        rng = self._require_reset().place_noise
        if self.config.place_noise_cm <= 0.0:
            return np.zeros(2)
        radius_m = rng.uniform(0.0, self.config.place_noise_cm) / 100.0
        angle = rng.uniform(0.0, 2 * np.pi)
        offset = radius_m * np.array([np.cos(angle), np.sin(angle)])
        self.record_disturbance(
            "place_noise",
            obj,
            f"place of {obj} on {receptacle} offset by {radius_m * 100:.2f} cm "
            f"towards {np.degrees(angle):.0f} deg",
        )
        return offset

    def record_disturbance(self, kind: str, obj: str, description: str, skipped: str = "") -> None:
        self.disturbances.append(Disturbance(self.time_s, kind, obj, description, skipped))

    def observe(self) -> ArmObservation:
        self._require_reset()
        return ArmObservation(self)

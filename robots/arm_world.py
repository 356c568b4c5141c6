"""Tabletop world: a UR5 with a suction tool, coloured 4 cm blocks and a fixture, in pybullet.

Frames: everything is in the robot-base frame; the table top is the plane z = 0 and the robot base
sits on it at the origin. Physics runs at 240 Hz; :meth:`ArmWorld.step` advances one control
period (``control_dt_s``, 12 substeps by default). Every random draw (layout, drops, pushes, place
noise) comes from the generator given to :meth:`ArmWorld.reset`; every pybullet call passes this
world's ``physicsClientId``.

Facts reused from Ravens (re-implemented): 240 Hz, 4 cm blocks of 10 g, friction 1.0, workspace
x ∈ [0.25, 0.75] m, y ∈ [-0.5, 0.5] m, suction as a fixed constraint with max force 50 N.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data  # type: ignore[import-untyped]

from doremi_bt.errors import ConfigError, UnknownNameError, WorldError
from robots.assets import TOOL_FRAME, ur5_assets
from robots.ik import IK_BACKENDS, IKSolver, Pose, make_ik
from robots.pybullet_world import CameraObservation, PybulletWorld

__all__ = [
    "BLOCK_COLORS",
    "BLOCK_HALF_M",
    "DISTURBANCE_KINDS",
    "FIXTURE_HALF_M",
    "FIXTURE_NAME",
    "FIXTURE_TOP_Z_M",
    "HOME_Q",
    "KNOCK_KINDS",
    "PHYSICS_HZ",
    "TOOL_DOWN_ROTATION",
    "WORKSPACE_X_M",
    "WORKSPACE_Y_M",
    "ArmObservation",
    "ArmWorld",
    "ArmWorldConfig",
    "Disturbance",
]

PHYSICS_HZ = 240  # [Hz]
GRAVITY_M_S2 = 9.81  # [m/s²]
SOLVER_ITERATIONS = 50  # pybullet's default (20 would run only ~6% faster)
BLOCK_HALF_M = 0.02  # [m] half edge of the cubic blocks
BLOCK_MASS_KG = 0.01  # [kg]
FRICTION = 1.0  # lateral friction of blocks, tool and fixture
SUCTION_MAX_FORCE_N = 50.0  # [N]
WORKSPACE_X_M = (0.25, 0.75)  # [m] relative to the robot base (Ravens)
WORKSPACE_Y_M = (-0.5, 0.5)  # [m]
LAYOUT_X_M = (0.35, 0.65)  # [m] where random layouts put things: comfortably reachable, on camera
LAYOUT_Y_M = (-0.3, 0.3)  # [m]
MIN_BLOCK_SPACING_M = 0.09  # [m] between block centres in a random layout
FIXTURE_HALF_M = 0.06  # [m] half side of the square fixture plate
FIXTURE_THICKNESS_M = 0.01  # [m]
FIXTURE_TOP_Z_M = FIXTURE_THICKNESS_M  # [m]
FIXTURE_NAME = "fixture"
TABLE_TOP_IN_URDF_M = 0.625  # [m] top of pybullet_data's table.urdf above its origin
TABLE_CENTRE_X_M = 0.35  # [m] the 1.5 m x 1.0 m table spans x ∈ [-0.4, 1.1], y ∈ [-0.5, 0.5]
PUSH_SPEED_M_S = 1.0  # [m/s] lateral speed a push gives a block
TOPPLE_SPEED_M_S = 0.6  # [m/s] speed of the bottom block of a toppled tower; +this per level above
STACK_XY_TOL_M = 0.03  # [m] blocks whose centres are this close in xy count as one tower
ARM_FORCES_N_M = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)  # [N·m] UR5 joint efforts from the URDF
ARM_POSITION_GAIN = 0.2
ARM_VELOCITY_GAIN = 1.0

# Arm pose at reset: tool tip at ~(0.487, 0.109, 0.352) m, pointing straight down.
HOME_Q = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
HOME_Q.setflags(write=False)
# Tool orientation at HOME_Q (z axis down); motions keep it for every waypoint.
TOOL_DOWN_ROTATION = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
TOOL_DOWN_ROTATION.setflags(write=False)

BLOCK_COLORS: dict[str, tuple[float, float, float, float]] = {
    "brown": (0.55, 0.35, 0.17, 1.0),
    "red": (0.85, 0.12, 0.10, 1.0),
    "green": (0.15, 0.65, 0.20, 1.0),
    "blue": (0.12, 0.30, 0.85, 1.0),
    "yellow": (0.95, 0.85, 0.10, 1.0),
}
FIXTURE_RGBA = (0.75, 0.75, 0.78, 1.0)
ARM_RGBA = (0.55, 0.62, 0.72, 1.0)
TOOL_RGBA = (0.25, 0.25, 0.28, 1.0)
KNOCK_KINDS: tuple[str, ...] = ("push", "topple")
DISTURBANCE_KINDS: tuple[str, ...] = ("drop", "push", "topple", "place_noise")

# Third-person camera facing the robot across the table, framed on the layout area so that the
# blocks (and a held block up to ~0.25 m above them) fill as much of the detector's image as fits.
CAMERA_EYE_M = (1.00, 0.0, 0.80)  # [m]
CAMERA_TARGET_M = (0.50, 0.0, 0.03)  # [m]
CAMERA_FOV_DEG = 46.0
CAMERA_SIZE_PX = 128  # [px] the detector camera's default size: a 4 cm block spans ~8 px


@dataclass(frozen=True)
class ArmWorldConfig:
    """Settings of one tabletop world. Validated on construction (:class:`ConfigError`)."""

    block_colors: tuple[str, ...] = ("brown", "red", "green")
    drop_prob_per_s: float = 0.0  # [1/s] chance per second that a held block falls, in [0, 1]
    place_noise_cm: float = 0.0  # [cm] largest place-target offset, in [0, 10]
    camera_size_px: int = CAMERA_SIZE_PX  # [px] square camera image, 16..512
    ik: str = "pinocchio"  # IK back-end, one of IK_BACKENDS
    gui: bool = False  # pybullet GUI instead of DIRECT
    control_dt_s: float = 0.05  # [s] control period, a multiple of 1/240 s
    fixture: bool = True  # place the fixture plate on the table

    def __post_init__(self) -> None:
        colors = tuple(self.block_colors)
        object.__setattr__(self, "block_colors", colors)
        if not 1 <= len(colors) <= len(BLOCK_COLORS):
            raise ConfigError(
                f"block_colors={colors!r}: need 1 to {len(BLOCK_COLORS)} blocks, got {len(colors)}"
            )
        unknown = [c for c in colors if c not in BLOCK_COLORS]
        if unknown:
            raise ConfigError(
                f"block_colors={colors!r}: unknown colour(s) {unknown}; accepted: {list(BLOCK_COLORS)}"
            )
        if len(set(colors)) != len(colors):
            raise ConfigError(f"block_colors={colors!r}: each colour at most once")
        if not 0.0 <= self.drop_prob_per_s <= 1.0:
            raise ConfigError(
                f"drop_prob_per_s={self.drop_prob_per_s!r} out of range; accepted: [0, 1] per second"
            )
        if not 0.0 <= self.place_noise_cm <= 10.0:
            raise ConfigError(f"place_noise_cm={self.place_noise_cm!r} out of range; accepted: [0, 10] cm")
        if not isinstance(self.camera_size_px, int) or not 16 <= self.camera_size_px <= 512:
            raise ConfigError(
                f"camera_size_px={self.camera_size_px!r} out of range; accepted: integers 16..512"
            )
        if self.ik not in IK_BACKENDS:
            raise ConfigError(f"ik={self.ik!r} unknown; accepted: {list(IK_BACKENDS)}")
        substeps = self.control_dt_s * PHYSICS_HZ
        if not (0.0 < self.control_dt_s <= 1.0 and abs(substeps - round(substeps)) < 1e-6):
            raise ConfigError(
                f"control_dt_s={self.control_dt_s!r} not accepted; accepted: a multiple of 1/{PHYSICS_HZ} s "
                f"in (0, 1] s, e.g. 0.05 (12 substeps)"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_dt_s * PHYSICS_HZ)


@dataclass(frozen=True)
class Disturbance:
    """A world event the framework did not ask for (for reaction-latency measurements)."""

    t_s: float  # [s] sim time at which it fired
    kind: str  # one of DISTURBANCE_KINDS
    obj: str  # the object it happened to
    description: str


@dataclass(frozen=True)
class _Knock:
    at_s: float
    obj: str
    kind: str


class ArmObservation(CameraObservation):
    """What the world looks like now; ``.rgb`` renders the third-person camera on first access."""


class ArmWorld(PybulletWorld):
    """UR5 + suction tabletop world. Call :meth:`reset` before anything else."""

    def __init__(self, config: ArmWorldConfig | None = None) -> None:
        self.config = config or ArmWorldConfig()
        self.ik: IKSolver = make_ik(self.config.ik)
        self._assets = ur5_assets()
        self._data_path = Path(pybullet_data.getDataPath())
        self._cid = p.connect(p.GUI if self.config.gui else p.DIRECT)
        if self._cid < 0:
            raise WorldError("pybullet could not connect (GUI needs a display; use gui=False)")
        self._connected = True
        self.disturbances: list[Disturbance] = []
        self._rng: np.random.Generator | None = None
        self._names: dict[str, int] = {}
        self._block_names: tuple[str, ...] = tuple(f"{c} block" for c in self.config.block_colors)
        self._body_to_block: dict[int, str] = {}
        self._robot = -1
        self._tip = -1
        self._joints = list(range(6))
        self._sub_count = 0  # physics steps since reset
        self._step_index = 0  # control steps since reset
        self._tool_pose: Pose | None = None  # measured once per physics state (several askers a tick)
        self._suction_on = False
        self._held: str | None = None
        self._constraint: int | None = None
        self._knocks: list[_Knock] = []
        self._drops: list[float] = []  # [s] scripted drop times
        self._q_target = HOME_Q.copy()
        self._qd_target = np.zeros(6)

    # ------------------------------------------------------------------ lifecycle
    def __repr__(self) -> str:
        state = f"t={self.time_s:.2f} s, holding={self._held!r}" if self._rng is not None else "not reset"
        return f"ArmWorld(blocks={list(self._block_names)}, ik={self.config.ik!r}, {state})"

    def reset(self, rng: np.random.Generator) -> None:
        """Rebuild the scene with a random layout drawn from ``rng``; arm at :data:`HOME_Q`."""
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"reset needs a numpy.random.Generator, got {type(rng).__name__}")
        self._require_connected()
        self._rng = rng
        cid = self._cid
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / PHYSICS_HZ,
            numSolverIterations=SOLVER_ITERATIONS,
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        p.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=cid)
        if self.config.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
        p.loadURDF(
            str(self._data_path / "plane.urdf"),
            basePosition=(0, 0, -TABLE_TOP_IN_URDF_M),
            physicsClientId=cid,
        )
        table = p.loadURDF(
            str(self._data_path / "table" / "table.urdf"),
            basePosition=(TABLE_CENTRE_X_M, 0, -TABLE_TOP_IN_URDF_M),
            useFixedBase=True,
            physicsClientId=cid,
        )
        self._robot = p.loadURDF(
            str(self._assets.urdf_path), basePosition=(0, 0, 0), useFixedBase=True, physicsClientId=cid
        )
        self._find_joints()
        self._names = {}
        self._body_to_block = {}
        layout = self._sample_layout(rng)
        if self.config.fixture:
            fx, fy = layout.pop(FIXTURE_NAME)
            half = (FIXTURE_HALF_M, FIXTURE_HALF_M, FIXTURE_THICKNESS_M / 2)
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, rgbaColor=FIXTURE_RGBA, physicsClientId=cid
            )
            fixture = p.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=(fx, fy, FIXTURE_THICKNESS_M / 2),
                physicsClientId=cid,
            )
            p.changeDynamics(fixture, -1, lateralFriction=FRICTION, physicsClientId=cid)
            self._names[FIXTURE_NAME] = fixture
        block_half = (BLOCK_HALF_M,) * 3
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=block_half, physicsClientId=cid)
        for name, color in zip(self._block_names, self.config.block_colors, strict=True):
            x, y, yaw = layout[name]
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=block_half, rgbaColor=BLOCK_COLORS[color], physicsClientId=cid
            )
            body = p.createMultiBody(
                baseMass=BLOCK_MASS_KG,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=(x, y, BLOCK_HALF_M),
                baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=cid),
                physicsClientId=cid,
            )
            p.changeDynamics(body, -1, lateralFriction=FRICTION, physicsClientId=cid)
            self._names[name] = body
            self._body_to_block[body] = name
        p.changeDynamics(table, -1, lateralFriction=FRICTION, physicsClientId=cid)
        for link in range(-1, p.getNumJoints(self._robot, physicsClientId=cid)):
            rgba = TOOL_RGBA if link == self._tip else ARM_RGBA
            p.changeVisualShape(self._robot, link, rgbaColor=rgba, physicsClientId=cid)
        p.changeDynamics(self._robot, self._tip, lateralFriction=FRICTION, physicsClientId=cid)
        for j, q in zip(self._joints, HOME_Q, strict=True):
            p.resetJointState(self._robot, j, float(q), 0.0, physicsClientId=cid)
        self._q_target = HOME_Q.copy()
        self._qd_target = np.zeros(6)
        self._sub_count = 0
        self._step_index = 0
        self._tool_pose = None
        self._suction_on = False
        self._held = None
        self._constraint = None
        self._knocks = []
        self._drops = []
        self.disturbances = []
        if self.config.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)

    def _find_joints(self) -> None:
        cid = self._cid
        by_name: dict[str, int] = {}
        for j in range(p.getNumJoints(self._robot, physicsClientId=cid)):
            info = p.getJointInfo(self._robot, j, physicsClientId=cid)
            by_name[info[1].decode()] = j
            if info[12].decode() == TOOL_FRAME:
                self._tip = j
        self._joints = [by_name[n] for n in self._assets.joint_names]
        if self._tip < 0:
            raise WorldError(f"tool link {TOOL_FRAME!r} missing from {self._assets.urdf_path}")

    def _sample_layout(self, rng: np.random.Generator) -> dict[str, tuple[float, ...]]:
        """Non-overlapping positions: the fixture (x, y) first, then each block (x, y, yaw)."""
        placed: list[tuple[float, float, float]] = []  # (x, y, keep-out radius)
        layout: dict[str, tuple[float, ...]] = {}
        block_radius = BLOCK_HALF_M * np.sqrt(2)
        if self.config.fixture:
            margin = FIXTURE_HALF_M
            fx = rng.uniform(LAYOUT_X_M[0] + margin, LAYOUT_X_M[1] - margin)
            fy = rng.uniform(LAYOUT_Y_M[0] + margin, LAYOUT_Y_M[1] - margin)
            layout[FIXTURE_NAME] = (float(fx), float(fy))
            placed.append((fx, fy, FIXTURE_HALF_M * np.sqrt(2)))
        for name in self._block_names:
            for _ in range(1000):
                x = rng.uniform(LAYOUT_X_M[0] + BLOCK_HALF_M, LAYOUT_X_M[1] - BLOCK_HALF_M)
                y = rng.uniform(LAYOUT_Y_M[0] + BLOCK_HALF_M, LAYOUT_Y_M[1] - BLOCK_HALF_M)
                ok = True
                for px, py, radius in placed:
                    need = MIN_BLOCK_SPACING_M if radius == block_radius else radius + block_radius + 0.02
                    if np.hypot(x - px, y - py) < need:
                        ok = False
                        break
                if ok:
                    yaw = rng.uniform(-np.pi / 4, np.pi / 4)
                    layout[name] = (float(x), float(y), float(yaw))
                    placed.append((x, y, block_radius))
                    break
            else:
                raise WorldError(f"could not place {name} without overlap in x∈{LAYOUT_X_M}, y∈{LAYOUT_Y_M}")
        return layout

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
        rng = self._require_reset()
        if dt_s is None:
            n_sub = self.config.substeps
            dt_s = self.config.control_dt_s
        else:
            n_float = dt_s * PHYSICS_HZ
            n_sub = round(n_float)
            if n_sub < 1 or abs(n_float - n_sub) > 1e-6:
                raise ConfigError(f"step(dt_s={dt_s!r}): accepted: a positive multiple of 1/{PHYSICS_HZ} s")
        cid, robot = self._cid, self._robot
        p.setJointMotorControlArray(
            robot,
            self._joints,
            p.POSITION_CONTROL,
            targetPositions=self._q_target.tolist(),
            targetVelocities=self._qd_target.tolist(),
            forces=ARM_FORCES_N_M,
            positionGains=(ARM_POSITION_GAIN,) * 6,
            velocityGains=(ARM_VELOCITY_GAIN,) * 6,
            physicsClientId=cid,
        )
        # A held block may fall: one draw per control step, probability p·dt.
        held = self._held
        if (
            held is not None
            and self.config.drop_prob_per_s > 0.0
            and rng.random() < self.config.drop_prob_per_s * dt_s
        ):
            self._drop_held()
        while self._drops and self._drops[0] <= self.time_s + 1e-9:
            self._drops.pop(0)
            if self._held is not None:
                self._drop_held()
        for _ in range(n_sub):
            while self._knocks and self._knocks[0].at_s <= self.time_s + 1e-9:
                self._fire(self._knocks.pop(0), rng)
            p.stepSimulation(physicsClientId=cid)
            self._sub_count += 1
            if self._suction_on and self._held is None:
                self._try_attach()
        self._tool_pose = None  # after the sub-steps: nothing measured mid-step outlives them
        self._step_index += 1

    # ------------------------------------------------------------------ arm
    def arm_joint_positions(self) -> np.ndarray:
        """Measured joint positions [rad], shape (6,)."""
        self._require_reset()
        states = p.getJointStates(self._robot, self._joints, physicsClientId=self._cid)
        return np.array([s[0] for s in states])

    def arm_joint_velocities(self) -> np.ndarray:
        """Measured joint velocities [rad/s], shape (6,)."""
        self._require_reset()
        states = p.getJointStates(self._robot, self._joints, physicsClientId=self._cid)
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
        for j, value in zip(self._joints, q, strict=True):
            p.resetJointState(self._robot, j, float(value), 0.0, physicsClientId=self._cid)
        self._tool_pose = None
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
                self._robot, self._tip, computeForwardKinematics=True, physicsClientId=self._cid
            )
            self._tool_pose = Pose(np.array(state[4]), np.array(state[5]))
        return self._tool_pose

    # ------------------------------------------------------------------ suction
    @property
    def suction_on(self) -> bool:
        return self._suction_on

    def set_suction(self, on: bool) -> None:
        """Switch the suction on (grabs the first block the tip touches) or off (releases)."""
        self._require_reset()
        self._suction_on = bool(on)
        if not on:
            self._release()
        elif self._held is None:
            self._try_attach()

    def held_object(self) -> str | None:
        """Name of the block attached to the suction cup, if any."""
        return self._held

    def _try_attach(self) -> None:
        contacts = p.getContactPoints(bodyA=self._robot, linkIndexA=self._tip, physicsClientId=self._cid)
        best: tuple[float, int] | None = None
        for contact in contacts:
            body = contact[2]
            if body in self._body_to_block and (best is None or contact[8] < best[0]):
                best = (contact[8], body)
        if best is None:
            return
        self._attach_body(best[1])

    def _attach_body(self, body: int) -> None:
        """Fix ``body`` to the suction tip where it is now (the cup's constraint, 50 N at most)."""
        cid = self._cid
        tip = p.getLinkState(self._robot, self._tip, computeForwardKinematics=True, physicsClientId=cid)
        block_pos, block_orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        inv_pos, inv_orn = p.invertTransform(tip[4], tip[5], physicsClientId=cid)
        rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, block_pos, block_orn, physicsClientId=cid)
        self._constraint = p.createConstraint(
            parentBodyUniqueId=self._robot,
            parentLinkIndex=self._tip,
            childBodyUniqueId=body,
            childLinkIndex=-1,
            jointType=p.JOINT_FIXED,
            jointAxis=(0, 0, 0),
            parentFramePosition=rel_pos,
            childFramePosition=(0, 0, 0),
            parentFrameOrientation=rel_orn,
            childFrameOrientation=(0, 0, 0, 1),
            physicsClientId=cid,
        )
        p.changeConstraint(self._constraint, maxForce=SUCTION_MAX_FORCE_N, physicsClientId=cid)
        # The cup sits flush on the block: let the constraint alone hold it (no contact fight).
        p.setCollisionFilterPair(self._robot, body, self._tip, -1, 0, physicsClientId=cid)
        self._held = self._body_to_block[body]

    def attach_to_suction(self, name: str) -> None:
        """Attach block ``name`` to the suction cup where it is now (builds dataset scenes directly).

        The block keeps its pose relative to the tip; place it under the tip first. Suction is
        switched on, as after a pick.
        """
        self._require_reset()
        if not self.is_block(name):
            raise WorldError(f"only blocks can be attached, not {name!r}; blocks: {list(self._block_names)}")
        self._release()
        self._attach_body(self._names[name])
        self._suction_on = True

    def schedule_drop(self, at_s: float) -> None:
        """Drop whatever is held at sim time ``at_s`` (a scripted drop, for tests and demos)."""
        if not at_s >= 0:
            raise ConfigError(f"schedule_drop(at_s={at_s!r}): accepted: a time >= 0 s")
        self._drops = sorted([*self._drops, float(at_s)])

    def _drop_held(self) -> None:
        held = self._held
        if held is None:
            return
        self._release()
        self._suction_on = False  # the cup lost its seal; it would re-grab the falling block
        self._record("drop", held, f"{held} dropped from the suction cup")

    def _release(self) -> None:
        if self._constraint is not None:
            p.removeConstraint(self._constraint, physicsClientId=self._cid)
            assert self._held is not None
            body = self._names[self._held]
            p.setCollisionFilterPair(self._robot, body, self._tip, -1, 1, physicsClientId=self._cid)
        self._constraint = None
        self._held = None

    # ------------------------------------------------------------------ objects
    def object_names(self) -> tuple[str, ...]:
        """Blocks (``"<colour> block"``) and, when configured, ``"fixture"``."""
        return self._block_names + ((FIXTURE_NAME,) if self.config.fixture else ())

    def block_names(self) -> tuple[str, ...]:
        return self._block_names

    def check_name(self, name: str) -> str:
        """Return ``name`` if the world knows it, else raise :class:`UnknownNameError`."""
        if name not in self.object_names():
            raise UnknownNameError(f"unknown object {name!r}; known objects: {list(self.object_names())}")
        return name

    def is_block(self, name: str) -> bool:
        return self.check_name(name) in self._block_names

    def _body(self, name: str) -> int:
        self.check_name(name)
        self._require_reset()
        return self._names[name]

    def object_position(self, name: str) -> np.ndarray:
        """Centre of the object [m] (the fixture: centre of its plate)."""
        pos, _ = p.getBasePositionAndOrientation(self._body(name), physicsClientId=self._cid)
        return np.array(pos)

    def object_pose(self, name: str) -> Pose:
        pos, orn = p.getBasePositionAndOrientation(self._body(name), physicsClientId=self._cid)
        return Pose(np.array(pos), np.array(orn))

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

    def object_velocity(self, name: str) -> np.ndarray:
        """Linear velocity [m/s]."""
        lin, _ = p.getBaseVelocity(self._body(name), physicsClientId=self._cid)
        return np.array(lin)

    def top_z(self, name: str) -> float:
        """Height of the object's highest point [m] (exact for a tilted block)."""
        if not self.is_block(name):
            return FIXTURE_TOP_Z_M
        pose = self.object_pose(name)
        return float(pose.position[2] + BLOCK_HALF_M * np.abs(pose.rotation[2]).sum())

    def bottom_z(self, name: str) -> float:
        """Height of the object's lowest point [m]."""
        if not self.is_block(name):
            return 0.0
        pose = self.object_pose(name)
        return float(pose.position[2] - BLOCK_HALF_M * np.abs(pose.rotation[2]).sum())

    def in_contact(self, a: str, b: str) -> bool:
        """Whether the two objects touch (contact points of the last physics step)."""
        return bool(p.getContactPoints(self._body(a), self._body(b), physicsClientId=self._cid))

    # ------------------------------------------------------------------ disturbances
    def schedule_knock(self, obj: str, at_s: float, kind: str = "push") -> None:
        """Push ``obj`` sideways, or topple the tower it is part of, at sim time ``at_s``."""
        self._require_reset()
        if kind not in KNOCK_KINDS:
            raise ConfigError(f"knock kind {kind!r} unknown; accepted: {list(KNOCK_KINDS)}")
        if not self.is_block(obj):
            raise WorldError(f"only blocks can be knocked, not {obj!r}; blocks: {list(self._block_names)}")
        if not at_s >= 0.0:
            raise ConfigError(f"knock time at_s={at_s!r}: accepted: a time >= 0 s")
        self._knocks.append(_Knock(float(at_s), obj, kind))
        self._knocks.sort(key=lambda k: k.at_s)

    def _fire(self, knock: _Knock, rng: np.random.Generator) -> None:
        cid = self._cid
        angle = rng.uniform(0.0, 2 * np.pi)
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        if knock.kind == "push":
            velocity = PUSH_SPEED_M_S * direction
            p.resetBaseVelocity(self._names[knock.obj], linearVelocity=velocity.tolist(), physicsClientId=cid)
            self._record(
                "push",
                knock.obj,
                f"{knock.obj} pushed at {PUSH_SPEED_M_S:.1f} m/s towards {np.degrees(angle):.0f} deg",
            )
            return
        tower = self._tower_of(knock.obj)
        base_z = min(self.object_position(b)[2] for b in tower)
        spin = np.cross([0.0, 0.0, 1.0], direction) * 8.0  # [rad/s] tip the blocks over
        for block in tower:
            level = round((self.object_position(block)[2] - base_z) / (2 * BLOCK_HALF_M))
            velocity = TOPPLE_SPEED_M_S * (1 + level) * direction
            p.resetBaseVelocity(
                self._names[block],
                linearVelocity=velocity.tolist(),
                angularVelocity=spin.tolist(),
                physicsClientId=cid,
            )
        self._record("topple", knock.obj, f"tower {tower} toppled towards {np.degrees(angle):.0f} deg")

    def _tower_of(self, obj: str) -> list[str]:
        """``obj`` and the blocks (not held) stacked in the same column, bottom first."""
        xy = self.object_position(obj)[:2]
        members = [
            b
            for b in self._block_names
            if b != self._held and np.linalg.norm(self.object_position(b)[:2] - xy) < STACK_XY_TOL_M
        ]
        if obj not in members:
            members.append(obj)
        return sorted(members, key=lambda b: self.object_position(b)[2])

    def sample_place_offset(self, obj: str, receptacle: str) -> np.ndarray:
        """Draw the place-noise offset [m] (x, y) for placing ``obj`` on ``receptacle``; recorded."""
        rng = self._require_reset()
        if self.config.place_noise_cm <= 0.0:
            return np.zeros(2)
        radius_m = rng.uniform(0.0, self.config.place_noise_cm) / 100.0
        angle = rng.uniform(0.0, 2 * np.pi)
        offset = radius_m * np.array([np.cos(angle), np.sin(angle)])
        self._record(
            "place_noise",
            obj,
            f"place of {obj} on {receptacle} offset by {radius_m * 100:.2f} cm "
            f"towards {np.degrees(angle):.0f} deg",
        )
        return offset

    def _record(self, kind: str, obj: str, description: str) -> None:
        self.disturbances.append(Disturbance(self.time_s, kind, obj, description))

    # ------------------------------------------------------------------ camera
    def render_rgb(self) -> np.ndarray:
        """Third-person camera image, (H, W, 3) uint8, TinyRenderer."""
        self._require_reset()
        size = self.config.camera_size_px
        cid = self._cid
        view = p.computeViewMatrix(CAMERA_EYE_M, CAMERA_TARGET_M, (0, 0, 1), physicsClientId=cid)
        proj = p.computeProjectionMatrixFOV(CAMERA_FOV_DEG, 1.0, 0.05, 5.0, physicsClientId=cid)
        _, _, rgba, _, _ = p.getCameraImage(
            size,
            size,
            view,
            proj,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=cid,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()

    def render_object_mask(self) -> np.ndarray:
        """Which object each camera pixel shows: (H, W) int16, an index into :meth:`object_names`, or -1.

        Same camera as :meth:`render_rgb`; -1 is the table, the floor, the robot or the sky.
        """
        self._require_reset()
        size = self.config.camera_size_px
        cid = self._cid
        view = p.computeViewMatrix(CAMERA_EYE_M, CAMERA_TARGET_M, (0, 0, 1), physicsClientId=cid)
        proj = p.computeProjectionMatrixFOV(CAMERA_FOV_DEG, 1.0, 0.05, 5.0, physicsClientId=cid)
        _, _, _, _, segmentation = p.getCameraImage(
            size, size, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
        )
        bodies = np.asarray(segmentation, dtype=np.int64).reshape(size, size) & ((1 << 24) - 1)
        mask = np.full((size, size), -1, dtype=np.int16)
        for index, name in enumerate(self.object_names()):
            mask[bodies == self._names[name]] = index
        return mask

    def observe(self) -> ArmObservation:
        self._require_reset()
        return ArmObservation(self)

    # ------------------------------------------------------------------ helpers
    def _require_connected(self) -> None:
        if not self._connected:
            raise WorldError("this ArmWorld is closed; create a new one")

    def _require_reset(self) -> np.random.Generator:
        self._require_connected()
        if self._rng is None:
            raise WorldError("call ArmWorld.reset(rng) before using the world")
        return self._rng

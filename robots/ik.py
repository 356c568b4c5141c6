"""Inverse kinematics for the UR5 suction tool: one small interface, two back-ends.

- :class:`PinocchioIK` — damped least squares on the Pinocchio model of the processed URDF, the step
  clamped to the joint limits after every iteration.
- :class:`MinkIK` — mink's QP formulation (``FrameTask`` + ``ConfigurationLimit``) on the MuJoCo model
  of the same robot, solved with daqp.

Both solve for the ``suction_tip`` frame in the robot-base frame, and both retry from a few
deterministic perturbations of ``q_init`` when the first descent stalls (no global random state).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from doremi_bt.errors import ConfigError
from robots.assets import ur5_assets

__all__ = [
    "IK_BACKENDS",
    "IKResult",
    "IKSolver",
    "MinkIK",
    "PinocchioIK",
    "Pose",
    "make_ik",
    "quat_xyzw_to_matrix",
    "rotation_angle_rad",
]

IK_BACKENDS: tuple[str, ...] = ("pinocchio", "mink")

POSITION_TOL_M = 1e-4  # [m] convergence threshold on the tool position error
ORIENTATION_TOL_RAD = 1e-3  # [rad] convergence threshold on the tool orientation error
MAX_STEP_RAD = 0.4  # [rad] largest joint change of one iteration (keeps the linearisation honest)
RESTART_SCALE_RAD = 0.3  # [rad] std of the joint perturbation of each restart


def quat_xyzw_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion given as (x, y, z, w), pybullet's order."""
    x, y, z, w = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_angle_rad(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle of the rotation taking ``r_a`` to ``r_b`` [rad]."""
    cos = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


@dataclass(frozen=True, eq=False)
class Pose:
    """A frame in the robot-base frame.

    ``position`` in metres; ``rotation`` a 3x3 matrix, or a quaternion (x, y, z, w) that is
    converted to the matrix on construction. Both arrays are stored read-only.
    """

    position: np.ndarray  # [m], shape (3,)
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))  # 3x3, or (x, y, z, w)

    def __post_init__(self) -> None:
        position = np.array(self.position, dtype=float).reshape(-1)
        if position.shape != (3,):
            raise ConfigError(f"Pose.position must have 3 values [m], got shape {position.shape}")
        rotation = np.array(self.rotation, dtype=float)
        if rotation.shape == (4,):
            rotation = quat_xyzw_to_matrix(rotation)
        if rotation.shape != (3, 3):
            raise ConfigError(
                f"Pose.rotation must be a 3x3 matrix or a quaternion (x, y, z, w), got shape {rotation.shape}"
            )
        position.setflags(write=False)
        rotation.setflags(write=False)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "rotation", rotation)

    def __repr__(self) -> str:
        x, y, z = self.position
        tool_z = self.rotation[:, 2]
        return (
            f"Pose(position=[{x:.4f}, {y:.4f}, {z:.4f}] m, "
            f"z_axis=[{tool_z[0]:.3f}, {tool_z[1]:.3f}, {tool_z[2]:.3f}])"
        )

    def distance_to(self, other: Pose) -> tuple[float, float]:
        """(position distance [m], rotation angle [rad]) between the two frames."""
        return (
            float(np.linalg.norm(self.position - other.position)),
            rotation_angle_rad(self.rotation, other.rotation),
        )


@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of one IK solve. ``q`` is the best configuration found, even when not converged."""

    q: np.ndarray  # [rad], shape (6,)
    position_error_m: float  # [m]
    orientation_error_rad: float  # [rad]
    iterations: int  # total over all restarts
    converged: bool

    def __repr__(self) -> str:
        return (
            f"IKResult(converged={self.converged}, position_error={self.position_error_m * 1e3:.3f} mm, "
            f"orientation_error={np.degrees(self.orientation_error_rad):.3f} deg, "
            f"iterations={self.iterations})"
        )


@runtime_checkable
class IKSolver(Protocol):
    """What motions need from an IK back-end."""

    name: str
    lower: np.ndarray  # [rad] joint lower limits
    upper: np.ndarray  # [rad] joint upper limits

    def solve(self, target: Pose, q_init: np.ndarray) -> IKResult: ...

    def forward_kinematics(self, q: np.ndarray) -> Pose: ...


class _IterativeIK:
    """Shared loop: descend from ``q_init``, then from deterministic perturbations of it."""

    name = "base"
    lower: np.ndarray
    upper: np.ndarray

    def __init__(
        self,
        max_iterations: int = 100,
        restarts: int = 4,
        position_tol_m: float = POSITION_TOL_M,
        orientation_tol_rad: float = ORIENTATION_TOL_RAD,
    ) -> None:
        if max_iterations < 1 or restarts < 0:
            raise ConfigError(
                f"max_iterations must be >= 1 and restarts >= 0, got {max_iterations} and {restarts}"
            )
        self.max_iterations = max_iterations
        self.restarts = restarts
        self.position_tol_m = position_tol_m
        self.orientation_tol_rad = orientation_tol_rad

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(max_iterations={self.max_iterations}, restarts={self.restarts}, "
            f"position_tol={self.position_tol_m * 1e3:.2f} mm, "
            f"orientation_tol={np.degrees(self.orientation_tol_rad):.3f} deg)"
        )

    def _descend(self, target: Pose, q0: np.ndarray) -> tuple[np.ndarray, float, float, int, bool]:
        raise NotImplementedError

    def solve(self, target: Pose, q_init: np.ndarray) -> IKResult:
        q_init = np.clip(np.asarray(q_init, dtype=float), self.lower, self.upper)
        best: tuple[np.ndarray, float, float] | None = None
        total = 0
        rng: np.random.Generator | None = None
        for attempt in range(self.restarts + 1):
            if attempt == 0:
                q0 = q_init
            else:
                rng = rng or np.random.default_rng(attempt)  # local and fixed: same call, same answer
                q0 = np.clip(
                    q_init + rng.normal(0.0, RESTART_SCALE_RAD * attempt, q_init.shape),
                    self.lower,
                    self.upper,
                )
            q, pos_err, rot_err, iters, ok = self._descend(target, q0)
            total += iters
            if best is None or pos_err + 0.1 * rot_err < best[1] + 0.1 * best[2]:
                best = (q, pos_err, rot_err)
            if ok:
                return IKResult(q, pos_err, rot_err, total, True)
        assert best is not None
        return IKResult(best[0], best[1], best[2], total, False)


class PinocchioIK(_IterativeIK):
    """Damped least squares on the Pinocchio model; the joint limits clamp every iteration."""

    name = "pinocchio"

    def __init__(
        self,
        urdf_path: Path | None = None,
        tool_frame: str | None = None,
        damping: float = 1e-4,
        **kwargs: float,
    ) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        import pinocchio as pin

        assets = ur5_assets()
        self._pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf_path or assets.urdf_path))
        self.data = self.model.createData()
        frame = tool_frame or assets.tool_frame
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ConfigError(f"tool frame {frame!r} not in the model; available frames: {names}")
        self.frame_id = self.model.getFrameId(frame)
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.damping = damping

    def forward_kinematics(self, q: np.ndarray) -> Pose:
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        placement = self.data.oMf[self.frame_id]
        return Pose(placement.translation.copy(), placement.rotation.copy())

    def _descend(self, target: Pose, q0: np.ndarray) -> tuple[np.ndarray, float, float, int, bool]:
        pin = self._pin
        model, data, fid = self.model, self.data, self.frame_id
        q = q0.copy()
        eye6 = np.eye(6)
        pos_err = rot_err = np.inf
        for it in range(1, self.max_iterations + 1):
            pin.framesForwardKinematics(model, data, q)
            placement = data.oMf[fid]
            e_pos = target.position - placement.translation
            e_rot = pin.log3(target.rotation @ placement.rotation.T)  # world-frame rotation error
            pos_err = float(np.linalg.norm(e_pos))
            rot_err = float(np.linalg.norm(e_rot))
            if pos_err <= self.position_tol_m and rot_err <= self.orientation_tol_rad:
                return q, pos_err, rot_err, it - 1, True
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            err = np.concatenate([e_pos, e_rot])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + self.damping * eye6, err)
            largest = np.max(np.abs(dq))
            if largest > MAX_STEP_RAD:
                dq *= MAX_STEP_RAD / largest
            q = np.clip(q + dq, self.lower, self.upper)
        pin.framesForwardKinematics(model, data, q)
        placement = data.oMf[fid]
        pos_err = float(np.linalg.norm(target.position - placement.translation))
        rot_err = rotation_angle_rad(placement.rotation, target.rotation)
        ok = pos_err <= self.position_tol_m and rot_err <= self.orientation_tol_rad
        return q, pos_err, rot_err, self.max_iterations, ok


class MinkIK(_IterativeIK):
    """mink ``FrameTask`` on the ``suction_tip`` site with ``ConfigurationLimit``, solved by daqp."""

    name = "mink"

    def __init__(
        self,
        mjcf_path: Path | None = None,
        tool_frame: str | None = None,
        damping: float = 1e-6,
        **kwargs: float,
    ) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        import mink
        import mujoco

        assets = ur5_assets()
        self._mink = mink
        self.model = mujoco.MjModel.from_xml_path(str(mjcf_path or assets.mjcf_path))
        self.tool_frame = tool_frame or assets.tool_frame
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, self.tool_frame) < 0:
            names = [self.model.site(i).name for i in range(self.model.nsite)]
            raise ConfigError(
                f"tool site {self.tool_frame!r} not in the MuJoCo model; available sites: {names}"
            )
        self.configuration = mink.Configuration(self.model)
        self.task = mink.FrameTask(self.tool_frame, "site", position_cost=1.0, orientation_cost=1.0)
        self.limits = [mink.ConfigurationLimit(self.model, gain=0.95)]
        self.lower = self.model.jnt_range[:, 0].astype(float).copy()
        self.upper = self.model.jnt_range[:, 1].astype(float).copy()
        self.damping = damping

    def forward_kinematics(self, q: np.ndarray) -> Pose:
        self.configuration.update(np.asarray(q, dtype=float))
        transform = self.configuration.get_transform_frame_to_world(self.tool_frame, "site")
        return Pose(transform.translation().copy(), transform.rotation().as_matrix().copy())

    def _errors(self, target: Pose) -> tuple[float, float]:
        transform = self.configuration.get_transform_frame_to_world(self.tool_frame, "site")
        pos_err = float(np.linalg.norm(transform.translation() - target.position))
        rot_err = rotation_angle_rad(transform.rotation().as_matrix(), target.rotation)
        return pos_err, rot_err

    def _descend(self, target: Pose, q0: np.ndarray) -> tuple[np.ndarray, float, float, int, bool]:
        mink = self._mink
        config = self.configuration
        # Stay strictly inside the limits: ConfigurationLimit needs a feasible start.
        margin = 1e-9
        config.update(np.clip(q0, self.lower + margin, self.upper - margin))
        self.task.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(target.rotation), target.position)
        )
        pos_err = rot_err = np.inf
        for it in range(1, self.max_iterations + 1):
            pos_err, rot_err = self._errors(target)
            if pos_err <= self.position_tol_m and rot_err <= self.orientation_tol_rad:
                return config.q.copy(), pos_err, rot_err, it - 1, True
            velocity = mink.solve_ik(
                config, [self.task], 1.0, solver="daqp", damping=self.damping, limits=self.limits
            )
            largest = np.max(np.abs(velocity))
            if largest > MAX_STEP_RAD:
                velocity *= MAX_STEP_RAD / largest
            config.integrate_inplace(velocity, 1.0)
        pos_err, rot_err = self._errors(target)
        ok = pos_err <= self.position_tol_m and rot_err <= self.orientation_tol_rad
        return config.q.copy(), pos_err, rot_err, self.max_iterations, ok


def make_ik(name: str, **kwargs: float) -> IKSolver:
    """Build the IK back-end called ``name`` (one of :data:`IK_BACKENDS`)."""
    if name == "pinocchio":
        return PinocchioIK(**kwargs)  # type: ignore[arg-type]
    if name == "mink":
        return MinkIK(**kwargs)  # type: ignore[arg-type]
    raise ConfigError(f"unknown IK back-end {name!r}; accepted: {', '.join(repr(n) for n in IK_BACKENDS)}")

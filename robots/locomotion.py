"""Locomotion policies for the humanoid: a protocol, the roboschool running policy, user policies.

A :class:`LocomotionPolicy` maps the humanoid's measured state and a :class:`WalkCommand` (where to
run, how fast) to 17 joint actions in [-1, 1]; the world turns them into torques. The default is
the trained running policy for ``pybullet_data/mjcf/humanoid_symmetric.xml`` that the pybullet
wheel ships (roboschool, MIT licence) as numpy literals in an example script. Its weights are read
from the installed file at load time with ``ast`` (only the ``np.array(...)`` literals are
evaluated; the script is never imported or run) into a torch module.

A user's policy plugs in through :class:`TorchPolicy` (any ``torch.nn.Module`` or TorchScript file,
with its own observation builder) or by implementing the protocol directly; skills only talk to
the world, so they do not change.

torch is the ``humanoid`` extra, not a base dependency: the torch classes live in
:mod:`robots.torch_policy`, which :func:`robots.policy_loading.load_policy` imports when a policy
is built, so the symbolic world and the arm run without it and the humanoid says which extra to
install.
"""

from __future__ import annotations

import ast
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from doremi_bt.errors import ConfigError, DoremiError

__all__ = [
    "ACTION_DIM",
    "JOINT_NAMES",
    "JOINT_POWER",
    "OBSERVATION_DIM",
    "POLICY_SCRIPT",
    "TORQUE_SCALE",
    "HumanoidState",
    "LocomotionPolicy",
    "WalkCommand",
    "installed_policy_file",
    "read_policy_weights",
    "roboschool_observation",
]

POLICY_SCRIPT = "pybullet_envs/examples/enjoy_TF_HumanoidFlagrunHarderBulletEnv_v1_2017jul.py"
# The policy's joint order (its action and observation layout), with each joint's motor power.
JOINT_NAMES: tuple[str, ...] = (
    "abdomen_z",
    "abdomen_y",
    "abdomen_x",
    "right_hip_x",
    "right_hip_z",
    "right_hip_y",
    "right_knee",
    "left_hip_x",
    "left_hip_z",
    "left_hip_y",
    "left_knee",
    "right_shoulder1",
    "right_shoulder2",
    "right_elbow",
    "left_shoulder1",
    "left_shoulder2",
    "left_elbow",
)
JOINT_POWER: tuple[float, ...] = (
    100,
    100,
    100,
    100,
    100,
    300,
    200,
    100,
    100,
    300,
    200,
    75,
    75,
    75,
    75,
    75,
    75,
)
TORQUE_SCALE = 0.41  # [N·m] per unit of power and action: torque = 0.41 · power · action
OBSERVATION_DIM = 44
ACTION_DIM = len(JOINT_NAMES)
INITIAL_TORSO_Z_M = 0.8  # [m] the reference subtracts this from the torso height
VELOCITY_SCALE = 0.3  # observation = 0.3 · torso velocity [m/s] in the yaw frame
JOINT_SPEED_SCALE = 0.1  # observation = 0.1 · joint speed [rad/s]
OBSERVATION_CLIP = 5.0
WEIGHT_NAMES = (
    "weights_dense1_w",
    "weights_dense1_b",
    "weights_dense2_w",
    "weights_dense2_b",
    "weights_final_w",
    "weights_final_b",
)
WEIGHT_SHAPES = {
    "weights_dense1_w": (OBSERVATION_DIM, 256),
    "weights_dense1_b": (256,),
    "weights_dense2_w": (256, 128),
    "weights_dense2_b": (128,),
    "weights_final_w": (128, ACTION_DIM),
    "weights_final_b": (ACTION_DIM,),
}


class PolicyError(DoremiError):
    """A locomotion policy that cannot be loaded or returns unusable actions."""


@dataclass(frozen=True)
class HumanoidState:
    """What a locomotion policy may read: the measured state after the last control step."""

    torso_position_m: tuple[float, float, float]
    torso_rpy_rad: tuple[float, float, float]  # roll, pitch, yaw
    torso_velocity_m_s: tuple[float, float, float]  # world frame
    joint_positions_rad: np.ndarray  # (17,) in JOINT_NAMES order
    joint_velocities_rad_s: np.ndarray  # (17,)
    joint_lower_rad: np.ndarray  # (17,)
    joint_upper_rad: np.ndarray  # (17,)
    feet_contact: tuple[float, float]  # right, left: 1.0 when the foot touched the ground

    @property
    def yaw_rad(self) -> float:
        return self.torso_rpy_rad[2]


@dataclass(frozen=True)
class WalkCommand:
    """Run towards ``target_xy_m``; ``slowdown`` >= 1 overstates the measured forward speed to the
    roboschool policy (1.5 slows it from ~2.7 to ~1.7 m/s). A velocity policy reads the same
    target as a heading and ``slowdown`` as a speed divisor."""

    target_xy_m: tuple[float, float]
    slowdown: float = 1.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in self.target_xy_m):
            raise ConfigError(f"walk target {self.target_xy_m!r} must be finite [m]")
        if not 1.0 <= self.slowdown <= 3.0:
            raise ConfigError(f"walk slowdown {self.slowdown!r} out of range; accepted: [1, 3]")


@runtime_checkable
class LocomotionPolicy(Protocol):
    """Joint actions in [-1, 1], shape (17,) in :data:`JOINT_NAMES` order, for a state and a command."""

    def act(self, state: HumanoidState, command: WalkCommand) -> np.ndarray: ...


def roboschool_observation(state: HumanoidState, command: WalkCommand) -> np.ndarray:
    """The 44-D observation the roboschool running policy was trained on.

    [0] torso z - 0.8; [1, 2] sin, cos of the target's bearing relative to yaw; [3:6] 0.3 ×
    torso velocity in the yaw frame (the forward part times ``slowdown``); [6, 7] roll, pitch;
    [8:42] per joint: position scaled to -1..1 between its limits, 0.1 × speed; [42, 43] right/left
    foot contact. Clipped to ±5. The true torso position is used (the original averages all parts,
    the floor included, into x and y).
    """
    x, y, z = state.torso_position_m
    roll, pitch, yaw = state.torso_rpy_rad
    bearing = math.atan2(command.target_xy_m[1] - y, command.target_xy_m[0] - x) - yaw
    cos_y, sin_y = math.cos(-yaw), math.sin(-yaw)
    vx_w, vy_w, vz_w = state.torso_velocity_m_s
    vx = cos_y * vx_w - sin_y * vy_w
    vy = sin_y * vx_w + cos_y * vy_w
    middle = 0.5 * (state.joint_lower_rad + state.joint_upper_rad)
    span = state.joint_upper_rad - state.joint_lower_rad
    joints = np.empty(2 * ACTION_DIM)
    joints[0::2] = 2.0 * (state.joint_positions_rad - middle) / span
    joints[1::2] = JOINT_SPEED_SCALE * state.joint_velocities_rad_s
    head = [
        z - INITIAL_TORSO_Z_M,
        math.sin(bearing),
        math.cos(bearing),
        VELOCITY_SCALE * vx * command.slowdown,
        VELOCITY_SCALE * vy,
        VELOCITY_SCALE * vz_w,
        roll,
        pitch,
    ]
    observation = np.concatenate([head, joints, state.feet_contact])
    clipped: np.ndarray = np.clip(observation, -OBSERVATION_CLIP, OBSERVATION_CLIP).astype(np.float32)
    return clipped


def installed_policy_file() -> Path:
    """The example script inside the installed pybullet wheel that holds the policy weights."""
    import pybullet_data  # type: ignore[import-untyped]

    site = Path(pybullet_data.getDataPath()).parent
    path = site / POLICY_SCRIPT
    if not path.is_file():
        raise PolicyError(
            f"the roboschool policy file {POLICY_SCRIPT} is not in the installed pybullet wheel "
            f"(looked in {site}); install pybullet 3.2.x or pass your own policy"
        )
    return path


@functools.lru_cache(maxsize=4)
def read_policy_weights(path: Path | None = None) -> dict[str, np.ndarray]:
    """The ``weights_*`` arrays of the policy script, evaluated as literals only (``ast``)."""
    source_path = path or installed_policy_file()
    tree = ast.parse(source_path.read_text(encoding="utf-8"), filename=str(source_path))
    weights: dict[str, np.ndarray] = {}
    for node in tree.body:
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1):
            continue
        target = node.targets[0]
        if not (isinstance(target, ast.Name) and target.id in WEIGHT_SHAPES):
            continue
        call = node.value
        if not (isinstance(call, ast.Call) and len(call.args) == 1):
            raise PolicyError(f"{source_path}: {target.id} is not an np.array(<literal>) call")
        array = np.asarray(ast.literal_eval(call.args[0]), dtype=np.float32)
        if array.shape != WEIGHT_SHAPES[target.id]:
            raise PolicyError(
                f"{source_path}: {target.id} has shape {array.shape}; expected {WEIGHT_SHAPES[target.id]}"
            )
        weights[target.id] = array
    missing = [name for name in WEIGHT_NAMES if name not in weights]
    if missing:
        raise PolicyError(f"{source_path} lacks the policy arrays {missing}")
    return weights


# What a TorchPolicy feeds its module: (state, command) -> observation vector.
ObservationBuilder = Callable[[HumanoidState, WalkCommand], np.ndarray]

"""The tabletop world's constants and :class:`ArmWorldConfig`: sizes, physics settings, layout
bounds and the camera, shared by the scene builder, the world and the motions.

Facts reused from Ravens (re-implemented): 240 Hz, 4 cm blocks of 10 g, friction 1.0, workspace
x ∈ [0.25, 0.75] m, y ∈ [-0.5, 0.5] m, suction as a fixed constraint with max force 50 N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.vlm.colours import FIXTURE_RGB, NAMED_COLOURS
from robots.ik import IK_BACKENDS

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
TABLE_X_M = (TABLE_CENTRE_X_M - 0.75, TABLE_CENTRE_X_M + 0.75)  # [m] the table top's extent
TABLE_Y_M = (-0.5, 0.5)  # [m]
TABLE_TOP_Z_M = 0.0  # [m] the table top is the world's z = 0
# [m] horizontal distance from the base axis at which the tool, pointing down, reaches a block:
# IK from HOME_Q converges out to ~0.89 m at the approach height of a block on the table, ~0.85 m
# above a 4-block tower, and in to ~0.11 m (tests/robots/test_motions.py holds the bounds).
ARM_REACH_M = 0.85
ARM_MIN_REACH_M = 0.12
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

# The blocks are drawn in the detector's named colours (orange, purple, pink and cyan are
# colours its training images never show: stacks of them test grounding, not memorised pairs).
BLOCK_COLORS: dict[str, tuple[float, float, float, float]] = {
    word: (*rgb, 1.0) for word, rgb in NAMED_COLOURS.items()
}
FIXTURE_RGBA = (*FIXTURE_RGB, 1.0)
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
MOTION_TIME_SCALE_MIN = 0.25  # accepted range of ArmWorldConfig.motion_time_scale
MOTION_TIME_SCALE_MAX = 4.0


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
    # Stretches every planned arm segment (descents, lifts, transfers) by this factor, in
    # [MOTION_TIME_SCALE_MIN, MOTION_TIME_SCALE_MAX]; 1 is the speed limits of robots.motions. The
    # tasks' ``timing="paper"`` sets it so that undisturbed episodes take the paper's times.
    motion_time_scale: float = 1.0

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
        scale = self.motion_time_scale
        if (
            isinstance(scale, bool)
            or not isinstance(scale, int | float)
            or not (MOTION_TIME_SCALE_MIN <= scale <= MOTION_TIME_SCALE_MAX)
        ):
            raise ConfigError(
                f"motion_time_scale={scale!r} out of range; accepted: a number in "
                f"[{MOTION_TIME_SCALE_MIN:g}, {MOTION_TIME_SCALE_MAX:g}] (1 = the motions' speed limits)"
            )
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

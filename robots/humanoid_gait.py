"""The humanoid's safe gait: the policy cannot stand still, so between skills it orbits a point.

An orbit is pure pursuit of a point leading the humanoid around a circle, re-aimed every control
period from where the torso is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from doremi_bt.errors import ConfigError
from robots.locomotion import WalkCommand

__all__ = ["ORBIT_RADIUS_M", "Orbit"]

# The safe gait: pure pursuit of a point leading the humanoid around a circle. Measured here (5
# seeds each, 12 s): radius 1.5 m, lead 1.2 rad at full speed kept 5/5 up within 1.2-2.5 m of the
# centre; the slowed gait (slowdown 1.5) fell in 2 of 5 orbits, so orbits and turns run at full speed.
ORBIT_RADIUS_M = 1.5  # [m]
ORBIT_LEAD_RAD = 1.2  # [rad]
ORBIT_SLOWDOWN = 1.0


@dataclass(frozen=True)
class Orbit:
    """A circle the humanoid runs around until another command."""

    centre_m: np.ndarray  # [m] (x, y)
    radius_m: float  # [m]
    direction: float  # +1 counter-clockwise, -1 clockwise

    @classmethod
    def around(
        cls, centre_xy_m: np.ndarray, radius_m: float, torso_xy_m: np.ndarray, yaw_rad: float
    ) -> Orbit:
        """Circle the way the humanoid is already turning towards: keep the centre on its inside."""
        if not 0.5 <= radius_m <= 10.0:
            raise ConfigError(f"orbit radius {radius_m!r} out of range; accepted: [0.5, 10] m")
        to_centre = centre_xy_m - torso_xy_m
        side = math.cos(yaw_rad) * to_centre[1] - math.sin(yaw_rad) * to_centre[0]
        return cls(centre_xy_m, radius_m, 1.0 if side >= 0 else -1.0)

    @staticmethod
    def beside(torso_xy_m: np.ndarray, yaw_rad: float) -> Orbit:
        """The orbit after a skill: around a point to the humanoid's left, so it circles on the spot."""
        radius = ORBIT_RADIUS_M
        x, y = torso_xy_m
        centre = np.array([x - radius * math.sin(yaw_rad), y + radius * math.cos(yaw_rad)])
        return Orbit.around(centre, radius, torso_xy_m, yaw_rad)

    def command(self, torso_xy_m: np.ndarray) -> WalkCommand:
        """Where to run this control period: the point ``ORBIT_LEAD_RAD`` ahead on the circle."""
        offset = torso_xy_m - self.centre_m
        angle = math.atan2(offset[1], offset[0]) + self.direction * ORBIT_LEAD_RAD
        target = self.centre_m + self.radius_m * np.array([math.cos(angle), math.sin(angle)])
        return WalkCommand((float(target[0]), float(target[1])), ORBIT_SLOWDOWN)

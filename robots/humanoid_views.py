"""The humanoid's two cameras, which sentence each one answers, and the observation that serves them.

- ``head``: the first-person head camera, for the obstacle course's "There is no obstacle in
  front" and "The obstacle is not on the left / right";
- ``chase``: a third-person view from behind the robot's left shoulder, looking down past the
  chest (the head camera cannot see the hands), for "The robot is holding the X", "The X is on
  the Y" and "The robot is standing". For "The X is on the Y" it is turned to face the place Y
  (:func:`facing_yaw`), as a robot turns its head to check: a put-down ends with the robot
  running on past the table, which is then beside the camera, out of the view of one that
  follows the heading (measured: 107-128° off the heading at each of 8 put-downs' final checks).

:func:`question_what` is the one classification of a sentence: the scene sets build their
question kinds ``"<task>:<what>"`` from it (``robots.humanoid_scene_questions``) and the
observation picks the image of a constraint with it (:meth:`HumanoidObservation.image_for`), so a
detector is shown the camera its training images of that sentence came from.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from doremi_bt.errors import ConfigError, WorldError
from doremi_bt.facts import Fact, parse_fact
from robots.humanoid_scene_builder import head_camera_view
from robots.pybullet_world import CameraObservation, CameraView

__all__ = [
    "CAMERAS",
    "CAMERA_OF_WHAT",
    "HumanoidCameras",
    "HumanoidObservation",
    "camera_of_sentence",
    "camera_view_now",
    "question_what",
]

CAMERAS: tuple[str, ...] = ("head", "chase")
# What a question is about -> the camera that shows it.
CAMERA_OF_WHAT: dict[str, str] = {
    "obstacle": "head",  # "There is no obstacle in front"
    "obstacle_side": "head",  # "The obstacle is not on the left / right"
    "holding": "chase",
    "on_table": "chase",
    "standing": "chase",
}
CHASE_BACK_M = 2.2  # [m] the chase camera behind the torso
# Well to the left, so the robot stands beside a table it faces, not over it: from 35° (and 0.9 m
# up) the body hid the table top, and a box on it looked like a box held (never read as on it).
CHASE_SIDE_RAD = math.radians(70.0)
CHASE_UP_M = 1.2  # [m] above the torso
CHASE_FOV_DEG = 60.0


def question_what(fact: Fact | None) -> str | None:
    """What a parsed sentence is about (a key of :data:`CAMERA_OF_WHAT`), negated or not; None when
    it is none of them."""
    if fact is None:
        return None
    if fact.predicate == "standing":
        return "standing"
    if fact.predicate == "path_clear":
        return "obstacle"
    if fact.predicate == "on" and fact.args[0] == "obstacle":
        return "obstacle_side"
    if fact.predicate == "holding":
        return "holding"
    if fact.predicate == "on":
        return "on_table"
    return None


def camera_of_sentence(sentence: str) -> str:
    """The camera that answers ``sentence``: ``head`` for the obstacle sentences, ``chase`` for the others."""
    return CAMERA_OF_WHAT.get(question_what(parse_fact(sentence)) or "", "chase")


def facing_yaw(world: Any, sentence: str) -> float:
    """The yaw the chase camera follows for ``sentence``: towards the place an "X is on the Y"
    sentence names (where the world has that place), the robot's heading otherwise."""
    fact = parse_fact(sentence)
    if fact is not None and question_what(fact) == "on_table" and fact.args[1] in world.place_names():
        x, y, _ = world.torso_position()
        px, py, _ = world.position_of(fact.args[1])
        return math.atan2(py - y, px - x)
    return float(world.yaw_rad())


def camera_view_now(torso_m: np.ndarray, yaw_rad: float, camera: str, size_px: int) -> CameraView:
    """The ``head`` or ``chase`` view of a robot whose torso is at ``torso_m`` facing ``yaw_rad``."""
    if camera == "head":
        return head_camera_view(torso_m, yaw_rad, size_px)
    if camera != "chase":
        raise ConfigError(f"camera={camera!r}; accepted: one of {list(CAMERAS)}")
    back = yaw_rad + math.pi - CHASE_SIDE_RAD  # behind, to the robot's left
    eye = (
        float(torso_m[0] + CHASE_BACK_M * math.cos(back)),
        float(torso_m[1] + CHASE_BACK_M * math.sin(back)),
        float(torso_m[2] + CHASE_UP_M),
    )
    target = (float(torso_m[0] + math.cos(yaw_rad)), float(torso_m[1] + math.sin(yaw_rad)), 0.55)
    return CameraView(eye, target, CHASE_FOV_DEG, 0.1, 30.0, size_px)


class HumanoidCameras:
    """Mixed into ``HumanoidWorld``: its cameras, each rendered at most once per physics state.

    The world calls :meth:`_forget_views` whenever the state changes (a step, a reset, a teleport,
    a pick or put-down); code that moves bodies with pybullet directly renders its own views."""

    _views: dict[str, np.ndarray]

    def _forget_views(self) -> None:
        self._views = {}

    def camera_image(self, camera: str, facing: str | None = None) -> np.ndarray:
        """The ``head`` or ``chase`` image now, (H, W, 3) uint8, TinyRenderer; read-only (copy it
        to draw on it), shared by every asker of this state. ``facing``: a sentence whose
        :func:`facing_yaw` the chase camera follows (None: the heading)."""
        world = cast(Any, self)  # a HumanoidWorld: this class only lends it its cameras
        world._require_reset()
        yaw = facing_yaw(world, facing) if facing is not None and camera == "chase" else world.yaw_rad()
        key = camera if yaw == world.yaw_rad() else f"{camera}@{yaw:.6f}"
        if key not in self._views:
            view = camera_view_now(world.torso_position(), yaw, camera, world.config.camera_size_px)
            image = world._render_view_rgb(view)
            image.setflags(write=False)
            self._views[key] = image
        return self._views[key]

    def render_rgb(self) -> np.ndarray:
        """First-person head camera (see :meth:`camera_image`)."""
        return self.camera_image("head")

    def observe(self) -> HumanoidObservation:
        cast(Any, self)._require_reset()
        return HumanoidObservation(self)


class HumanoidObservation(CameraObservation):
    """What the world looks like now; ``.rgb`` renders the head camera on first access, and
    :meth:`image_for` the camera that answers a given constraint."""

    def image_for(self, constraint_text: str) -> np.ndarray:
        """The head image for the obstacle sentences, the chase image for the others (as the
        scene sets render them); stale after the world stepped on, like :attr:`rgb`."""
        camera = camera_of_sentence(constraint_text)
        if camera == "head":
            return self.rgb
        if self.world.step_index != self._step_index:
            raise WorldError(
                f"observation from t={self.time_s:.3f} s is stale (world now at "
                f"t={self.world.time_s:.3f} s); read images before stepping the world, "
                "or call observe() again"
            )
        image: np.ndarray = self.world.camera_image(camera, facing=constraint_text)
        return image

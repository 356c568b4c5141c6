"""The humanoid's cameras, which sentence each one answers, and the observation that serves them.

- ``head``: the first-person head camera looking ahead, for the obstacle course's "There is no
  obstacle in front" and "The obstacle is not on the left / right";
- ``hands``: the head looking down at the point in front of the chest where a carried object
  rides, for "The robot is holding the X";
- ``place``: the head turned to the place Y and zoomed so that its top fills the view whatever
  the distance (a pan-tilt-zoom head), for "The X is on the Y";
- ``chase``: a third-person view from behind the robot's left shoulder, for "The robot is
  standing".

The hands and place views replaced the chase camera for the object sentences: at 128 px it showed
a food as 3-4 px, beside the robot's body or the table's edge, and the detector read a food's
"holding" right 85% and its "on the Y" 83% of the time. A place view follows the place, not the
heading: a put-down ends with the robot running on past the table (107-128° off the heading at
each of 8 put-downs' final checks).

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
from robots.humanoid_config import CARRY_OFFSET_M, TABLE_HALF_M, ZONE_HALF_M
from robots.humanoid_scene_builder import head_camera_view
from robots.pybullet_world import CameraObservation, CameraView

__all__ = [
    "CAMERAS",
    "CAMERA_OF_WHAT",
    "HumanoidCameras",
    "HumanoidObservation",
    "camera_of_sentence",
    "camera_view_now",
    "place_half_m",
    "place_of_sentence",
    "question_what",
    "view_of_sentence",
    "world_view",
]

CAMERAS: tuple[str, ...] = ("head", "hands", "place", "chase")
# What a question is about -> the camera that shows it.
CAMERA_OF_WHAT: dict[str, str] = {
    "obstacle": "head",  # "There is no obstacle in front"
    "obstacle_side": "head",  # "The obstacle is not on the left / right"
    "holding": "hands",
    "on_table": "place",
    "standing": "chase",
}
HANDS_FOV_DEG = 60.0  # the load 0.46 m from the eye fills about a quarter of the view
PLACE_MARGIN = 1.1  # the place view spans this many times the place's half side either way
PLACE_FOV_DEG = (3.0, 100.0)  # [deg] the zoom's range: a place beyond 27 m looks smaller
CHASE_BACK_M = 2.2  # [m] the chase camera behind the torso
# Well to the left (chosen while this camera also answered "on"): from 35° and 0.9 m up the body
# hid the table top it faced.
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
    """The camera that answers ``sentence`` (:data:`CAMERA_OF_WHAT`; ``chase`` for any other)."""
    return CAMERA_OF_WHAT.get(question_what(parse_fact(sentence)) or "", "chase")


def place_of_sentence(sentence: str) -> str | None:
    """The place Y of an "X is on the Y" sentence (the place camera's aim); None for the others."""
    fact = parse_fact(sentence)
    return fact.args[1] if fact is not None and question_what(fact) == "on_table" else None


def _eye(torso_m: np.ndarray, toward_rad: float) -> tuple[float, float, float]:
    """The head's eye, as :func:`head_camera_view` places it, turned towards ``toward_rad``."""
    x, y, z = torso_m
    return (float(x + 0.12 * math.cos(toward_rad)), float(y + 0.12 * math.sin(toward_rad)), float(z + 0.25))


def _place_view(torso_m: np.ndarray, place_m: np.ndarray, place_half_m: float, size_px: int) -> CameraView:
    toward = math.atan2(place_m[1] - torso_m[1], place_m[0] - torso_m[0])
    eye = _eye(torso_m, toward)
    distance = max(float(np.linalg.norm(place_m - np.array(eye))), 0.2)
    fov = math.degrees(2.0 * math.atan(PLACE_MARGIN * place_half_m / distance))
    fov = min(max(fov, PLACE_FOV_DEG[0]), PLACE_FOV_DEG[1])
    target = (float(place_m[0]), float(place_m[1]), float(place_m[2]))
    # The near plane moves out with the place (depth precision on far tables); from 1.5 m away it
    # clips a carried load, which then no longer covers the bottom of the view.
    return CameraView(eye, target, fov, max(0.05, 0.3 * distance), max(30.0, distance + 5.0), size_px)


def camera_view_now(
    torso_m: np.ndarray,
    yaw_rad: float,
    camera: str,
    size_px: int,
    place_m: np.ndarray | None = None,
    place_half_m: float = TABLE_HALF_M,
) -> CameraView:
    """The view of ``camera`` (:data:`CAMERAS`) of a robot whose torso is at ``torso_m`` facing
    ``yaw_rad``; the ``place`` camera aims at ``place_m`` (a place's top centre, half side
    ``place_half_m``)."""
    if camera == "head":
        return head_camera_view(torso_m, yaw_rad, size_px)
    if camera == "hands":
        dx, dy, dz = CARRY_OFFSET_M  # where humanoid_carry holds a load, in the yaw frame
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        x, y, z = torso_m
        load = (float(x + dx * c - dy * s), float(y + dx * s + dy * c), float(z + dz))
        return CameraView(_eye(torso_m, yaw_rad), load, HANDS_FOV_DEG, 0.05, 30.0, size_px)
    if camera == "place":
        if place_m is None:
            raise ConfigError("the place camera needs a place to aim at (place_m)")
        return _place_view(torso_m, np.asarray(place_m, dtype=float), place_half_m, size_px)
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


def place_half_m(kind: str) -> float:
    """[m] half side of a place of ``kind`` (a table top, a floor zone; a line's half width)."""
    return {"table": TABLE_HALF_M, "zone": ZONE_HALF_M}.get(kind, 0.05)


def world_view(world: Any, camera: str, size_px: int, place: str | None = None) -> CameraView:
    """The ``camera`` view of ``world`` now; the ``place`` camera aims at the place named ``place``."""
    place_m, half = None, TABLE_HALF_M
    if camera == "place":
        if place is None:
            raise ConfigError("the place camera needs a place to aim at; accepted: one of the world's places")
        spec = world.check_place(place)
        place_m, half = world.position_of(spec.name), place_half_m(spec.kind)
    return camera_view_now(world.torso_position(), world.yaw_rad(), camera, size_px, place_m, half)


def view_of_sentence(world: Any, sentence: str) -> tuple[str, str | None]:
    """(camera, place aimed at) of the image that answers ``sentence`` in ``world``: a sentence
    about a place the world lacks is shown the chase view, as no camera can aim at it."""
    fact = parse_fact(sentence)  # once: the loop asks this on every query
    camera = CAMERA_OF_WHAT.get(question_what(fact) or "", "chase")
    if camera != "place" or fact is None:
        return camera, None
    place = fact.args[1]
    return (camera, place) if place in world.place_names() else ("chase", None)


class HumanoidCameras:
    """Mixed into ``HumanoidWorld``: its cameras, each rendered at most once per physics state.

    The world calls :meth:`_forget_views` whenever the state changes (a step, a reset, a teleport,
    a pick or put-down); code that moves bodies with pybullet directly renders its own views."""

    _views: dict[str, np.ndarray]

    def _forget_views(self) -> None:
        self._views = {}

    def camera_image(self, camera: str, place: str | None = None) -> np.ndarray:
        """The ``camera`` image now (:data:`CAMERAS`; the ``place`` camera aimed at ``place``),
        (H, W, 3) uint8, TinyRenderer; read-only (copy it to draw on it), shared by every asker
        of this state."""
        world = cast(Any, self)  # a HumanoidWorld: this class only lends it its cameras
        world._require_reset()
        key = f"{camera}@{place}" if camera == "place" else camera
        if key not in self._views:
            view = world_view(world, camera, world.config.camera_size_px, place)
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
        """The image of the camera that answers the constraint (:func:`view_of_sentence`, as the
        scene sets render them); stale after the world stepped on, like :attr:`rgb`."""
        camera, place = view_of_sentence(self.world, constraint_text)
        if camera == "head":
            return self.rgb
        if self.world.step_index != self._step_index:
            raise WorldError(
                f"observation from t={self.time_s:.3f} s is stale (world now at "
                f"t={self.world.time_s:.3f} s); read images before stepping the world, "
                "or call observe() again"
            )
        image: np.ndarray = self.world.camera_image(camera, place)
        return image

"""The humanoid's cameras: which image answers which constraint, and one render per physics state."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("torch")

from doremi_bt.errors import ConfigError, WorldError
from robots.humanoid_scene_questions import (
    CAMERA_OF_KIND,
    COURSE,
    MOVE_BOX,
    PREPARE_FOOD,
    kind_of,
    sentences_of,
)
from robots.humanoid_views import (
    CAMERA_OF_WHAT,
    camera_of_sentence,
    camera_view_now,
    facing_yaw,
    question_what,
)
from robots.humanoid_world import (
    HumanoidObservation,
    HumanoidWorld,
    HumanoidWorldConfig,
    ObjectSpec,
    PlaceSpec,
)
from trees.humanoid_planner import NO_OBSTACLE, NOT_ON_SIDE, STANDING

SCENE = HumanoidWorldConfig(
    places=(PlaceSpec("sofa", (3.0, 1.0)), PlaceSpec("gray table", (4.0, -2.0))),
    objects=(ObjectSpec("box", "sofa"),),
    camera_size_px=32,
)


@pytest.fixture(scope="module")
def world() -> Iterator[HumanoidWorld]:
    with HumanoidWorld(SCENE) as w:
        w.reset(np.random.default_rng(0))
        yield w


def test_obstacle_sentences_use_the_head_camera_the_others_the_chase_camera() -> None:
    for sentence in (NO_OBSTACLE, *NOT_ON_SIDE, "There is an obstacle in front"):
        assert camera_of_sentence(sentence) == "head", sentence
    for sentence in (
        STANDING,
        "The robot is holding the box",
        "The robot is not holding the apple",
        "The box is on the gray table",
        "the apple is on the dining table.",
        "Something no parser reads",
    ):
        assert camera_of_sentence(sentence) == "chase", sentence


def test_the_scene_sets_kinds_and_the_observation_share_one_classification() -> None:
    """Every sentence a scene set asks is shown, at detection time, the camera its images came from."""
    asked = sentences_of(COURSE, []) + [
        pair for task in (MOVE_BOX, PREPARE_FOOD) for pair in sentences_of(task, ["box", "apple", "orange"])
    ]
    for kind, sentence in asked:
        task = kind.split(":")[0]
        assert kind_of(task, sentence) == kind
        assert CAMERA_OF_KIND[kind] == camera_of_sentence(sentence)
    for task in (COURSE, MOVE_BOX, PREPARE_FOOD):
        assert CAMERA_OF_KIND[kind_of(task, STANDING)] == camera_of_sentence(STANDING) == "chase"
    assert set(CAMERA_OF_WHAT) == {kind.split(":")[1] for kind in CAMERA_OF_KIND}
    assert question_what(None) is None


def test_image_for_returns_the_head_image_or_the_chase_image(world: HumanoidWorld) -> None:
    observation = world.observe()
    assert isinstance(observation, HumanoidObservation)
    head = observation.image_for(NO_OBSTACLE)
    assert head is observation.rgb  # .rgb stays the head camera
    chase = observation.image_for("The robot is holding the box")
    assert chase.shape == head.shape == (32, 32, 3) and chase.dtype == np.uint8
    assert not np.array_equal(chase, head)
    assert observation.image_for("The robot is standing") is chase
    # "on the Y" turns the chase camera to face Y (a put-down ends with the robot past the table)
    on_table = observation.image_for("The box is on the gray table")
    assert on_table is observation.image_for("the box is on the gray table.")  # rendered once
    x, y, _ = world.torso_position()
    tx, ty, _ = world.position_of("gray table")
    view = camera_view_now(world.torso_position(), math.atan2(ty - y, tx - x), "chase", 32)
    assert np.array_equal(on_table, world._render_view_rgb(view))
    assert facing_yaw(world, "The box is on the sofa") != facing_yaw(world, "The box is on the gray table")
    assert facing_yaw(world, "The robot is holding the box") == world.yaw_rad()


def test_each_camera_renders_once_per_physics_state(
    world: HumanoidWorld, monkeypatch: pytest.MonkeyPatch
) -> None:
    world.step()
    renders: list[object] = []
    real = world._render_view_rgb
    monkeypatch.setattr(world, "_render_view_rgb", lambda view: renders.append(view) or real(view))
    first = world.observe()
    head, chase = first.image_for(NO_OBSTACLE), first.image_for(STANDING)
    second = world.observe()
    assert second.image_for(NO_OBSTACLE) is head and second.image_for(STANDING) is chase
    assert world.render_rgb() is head and world.camera_image("chase") is chase
    assert len(renders) == 2
    assert not head.flags.writeable and not chase.flags.writeable  # shared: copy to draw on it
    world.step()
    assert world.camera_image("chase") is not chase and len(renders) == 3
    moved = world.camera_image("head")
    x, y, z = world.torso_position()
    world.set_torso_pose((x + 0.5, y, z), (0.0, 0.0, world.yaw_rad()))  # a teleport changes the state too
    assert world.camera_image("head") is not moved and len(renders) == 5


def test_a_stale_observation_refuses_to_render(world: HumanoidWorld) -> None:
    observation = world.observe()
    world.step()
    with pytest.raises(WorldError, match="stale"):
        observation.image_for("The robot is holding the box")
    with pytest.raises(WorldError, match="stale"):
        observation.image_for(NO_OBSTACLE)


def test_an_unknown_camera_is_a_config_error(world: HumanoidWorld) -> None:
    with pytest.raises(ConfigError, match="accepted: one of \\['head', 'chase'\\]"):
        world.camera_image("ceiling")

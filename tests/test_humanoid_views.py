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
    place_of_sentence,
    question_what,
    view_of_sentence,
    world_view,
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


def test_each_kind_of_sentence_has_its_camera() -> None:
    for sentence in (NO_OBSTACLE, *NOT_ON_SIDE, "There is an obstacle in front"):
        assert camera_of_sentence(sentence) == "head", sentence
    for sentence in ("The robot is holding the box", "The robot is not holding the apple"):
        assert camera_of_sentence(sentence) == "hands", sentence
    for sentence, place in (
        ("The box is on the gray table", "gray table"),
        ("the apple is on the dining table.", "dining table"),
        ("The apple is not on the counter", "counter"),
    ):
        assert camera_of_sentence(sentence) == "place" and place_of_sentence(sentence) == place
    for sentence in (STANDING, "Something no parser reads"):
        assert camera_of_sentence(sentence) == "chase" and place_of_sentence(sentence) is None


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


def test_image_for_returns_each_sentences_camera_image(world: HumanoidWorld) -> None:
    observation = world.observe()
    assert isinstance(observation, HumanoidObservation)
    head = observation.image_for(NO_OBSTACLE)
    assert head is observation.rgb  # .rgb stays the head camera
    hands = observation.image_for("The robot is holding the box")
    chase = observation.image_for(STANDING)
    assert hands.shape == chase.shape == head.shape == (32, 32, 3) and hands.dtype == np.uint8
    assert not np.array_equal(hands, head) and not np.array_equal(chase, hands)
    # "on the Y" aims the place camera at Y (a put-down ends with the robot past the table)
    on_table = observation.image_for("The box is on the gray table")
    assert on_table is observation.image_for("the box is on the gray table.")  # rendered once
    assert np.array_equal(on_table, world._render_view_rgb(world_view(world, "place", 32, "gray table")))
    assert not np.array_equal(on_table, observation.image_for("The box is on the sofa"))
    # a place the world lacks: no camera can aim at it, so the chase view answers
    assert view_of_sentence(world, "The box is on the moon") == ("chase", None)
    assert observation.image_for("The box is on the moon") is chase


def test_the_place_view_is_aimed_at_the_place_and_zooms_with_distance() -> None:
    place = np.array([4.0, 0.0, 0.7])
    near = camera_view_now(np.array([3.0, 0.0, 1.2]), 0.0, "place", 32, place)
    far = camera_view_now(np.array([-6.0, 0.0, 1.2]), math.pi, "place", 32, place)  # facing away
    assert near.target_m == far.target_m == (4.0, 0.0, 0.7)
    assert far.fov_deg < near.fov_deg and far.far_m > 10.0
    assert far.eye_m[0] > -6.0  # the head turns to the place, whatever the heading
    with pytest.raises(ConfigError, match="needs a place"):
        camera_view_now(np.zeros(3), 0.0, "place", 32)


def test_the_hands_view_looks_at_the_carried_load(world: HumanoidWorld) -> None:
    view = world_view(world, "hands", 32)
    x, y, z = world.torso_position()
    assert view.target_m[2] < view.eye_m[2] < z + 0.3  # down, from the head
    assert math.dist(view.target_m[:2], (x, y)) == pytest.approx(0.35, abs=1e-6)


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
    with pytest.raises(ConfigError, match="accepted: one of \\['head', 'hands', 'place', 'chase'\\]"):
        world.camera_image("ceiling")
    with pytest.raises(ConfigError, match="needs a place"):
        world.camera_image("place")


def test_the_hands_view_shows_the_held_load_large_and_the_place_view_what_lies_on_it() -> None:
    with HumanoidWorld(SCENE) as world:
        world.reset(np.random.default_rng(1))
        box = world._objects["box"].body  # no public body ids
        on_sofa = world._render_view_body_ids(world_view(world, "place", 32, "sofa"))
        assert (on_sofa == box).sum() >= 4  # the box, where it starts, on the sofa's view
        assert (world._render_view_body_ids(world_view(world, "hands", 32)) == box).sum() == 0
        assert world.attach("box")
        held = world._render_view_body_ids(world_view(world, "hands", 32))
        assert (held == box).mean() > 0.1  # the load fills a good part of the hands view
